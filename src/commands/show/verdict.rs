//! `show --pred`: what the devkit makes of each detection of a frame and
//! which objects it misses, from the assignment `eval --matches` reports
//! (its `2d` rows: the 2D overlap at each class's official IoU, moderate
//! difficulty) with every detection active: one frame cannot know the
//! split's lowest true-positive score, which over a whole split is usually
//! near the lowest score of all.

use std::collections::HashMap;

use crate::eval::matches::{object_matches, MatchThreshold, Role, Status};
use crate::eval::{detections_of, ClassSpec, Frame, GroundTruth, Options, OverlapKind};
use crate::kitti::profile::DatasetProfile;
use crate::kitti::LabelFile;

/// The assignment of one frame, by label line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Verdict {
    /// Per line of the result file: the detection's status (`None` for a
    /// class the devkit does not evaluate).
    pub detections: HashMap<usize, Status>,
    /// Lines of the label file whose object no detection took (false
    /// negatives).
    pub missed: Vec<usize>,
}

impl Verdict {
    /// The devkit's assignment of `results` to `labels` for the three
    /// evaluated classes, every detection active.
    pub fn of(labels: &LabelFile, results: &LabelFile, profile: &DatasetProfile) -> Verdict {
        let mut gt_lines = Vec::new();
        let mut ground_truth = Vec::new();
        for (n, l) in labels.objects() {
            if let Some(g) = GroundTruth::from_label(l) {
                ground_truth.push(g);
                gt_lines.push(n);
            }
        }
        let (detections, det_lines, _) = detections_of(results);
        let frame = Frame {
            ground_truth,
            detections,
        };
        let specs: Vec<ClassSpec> = profile
            .evaluated_classes()
            .iter()
            .filter_map(|&c| ClassSpec::of_profile(profile, c))
            .collect();
        let sets = object_matches(
            std::slice::from_ref(&frame),
            &specs,
            Options::default(),
            &[OverlapKind::Image],
            MatchThreshold::AllActive,
        );
        let mut v = Verdict::default();
        for row in sets.iter().flat_map(|s| &s.rows) {
            match row.role {
                Role::Detection => {
                    v.detections.insert(det_lines[row.index], row.status);
                }
                Role::GroundTruth if row.status == Status::Fn => {
                    v.missed.push(gt_lines[row.index]);
                }
                Role::GroundTruth => {}
            }
        }
        v.missed.sort_unstable();
        v
    }

    /// How many detections have `status`.
    pub fn count(&self, status: Status) -> usize {
        self.detections.values().filter(|&&s| s == status).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::label::{parse_labels, ScoreField};

    #[test]
    fn a_found_car_a_false_positive_and_a_missed_car() {
        let labels = parse_labels(
            b"Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n\
              Car 0.00 0 -1.67 657.39 190.13 700.07 223.39 1.41 1.58 4.36 3.18 2.27 34.38 -1.58\n"
                .to_vec(),
            ScoreField::Optional,
        );
        let results = parse_labels(
            b"Car -1 -1 0.0 100.00 180.00 160.00 230.00 1.50 1.60 3.90 -9.00 1.70 25.00 0.00 0.95\n\
              car -1 -1 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62 0.9\n\
              Van -1 -1 0.0 300.00 180.00 360.00 230.00 1.50 1.60 3.90 -5.00 1.70 25.00 0.00 0.5\n"
                .to_vec(),
            ScoreField::Required,
        );
        let v = Verdict::of(
            &labels,
            &results,
            crate::kitti::profile::DatasetProfile::kitti(),
        );
        // Line 2 (lower-case `car`, as the devkit reads it) finds the car of
        // line 1; line 1 scores higher and overlaps nothing; the Van is not
        // an evaluated class; the car of label line 2 is missed.
        assert_eq!(v.detections.get(&1), Some(&Status::Fp));
        assert_eq!(v.detections.get(&2), Some(&Status::Tp));
        assert_eq!(v.detections.get(&3), None);
        assert_eq!(v.missed, vec![2]);
        assert_eq!((v.count(Status::Tp), v.count(Status::Fp)), (1, 1));
    }
}
