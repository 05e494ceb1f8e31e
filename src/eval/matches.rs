//! Object by object: which detection took which ground-truth object, as
//! the devkit's pass 2 decides at the lowest score threshold of the curve.
//!
//! The lowest threshold is the lowest true-positive score of pass 1: the
//! devkit's threshold list always ends with it (its recall-step rule keeps
//! the last score, [`super::curve::recall_thresholds`]), and so does every
//! list of [`super::curve::RecallPoints`]. Detections scoring below it are
//! never counted by any point of the curve. When there is no true positive
//! at all, every detection is taken as active.
//!
//! The assignment is [`super::matching::assign_at_threshold`], the same
//! function whose decisions [`super::matching::count_at_threshold`] counts,
//! so the rows agree with the curve's counts at that threshold.

use rayon::prelude::*;

use super::matching::{assign_at_threshold, DetectionOutcome};
use super::*;

/// Whose row it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    GroundTruth,
    Detection,
}

impl Role {
    pub fn key(self) -> &'static str {
        match self {
            Role::GroundTruth => "gt",
            Role::Detection => "det",
        }
    }
}

/// What the devkit makes of an object or detection at the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// A true positive (for an object: found).
    Tp,
    /// A detection matched to nothing and outside every DontCare region.
    Fp,
    /// An object that counts and that no detection took.
    Fn,
    /// Neither a hit nor a miss nor a false positive: an object too hard
    /// for the difficulty (or outside the depth bin), one taken by a
    /// detection too small for the difficulty, a detection too small, one
    /// matched to an ignored object (too hard, or of the neighbour class
    /// such as Van for Car), or one inside a DontCare region.
    Ignored,
    /// A detection scoring below the threshold: not counted.
    BelowThreshold,
}

impl Status {
    pub fn key(self) -> &'static str {
        match self {
            Status::Tp => "tp",
            Status::Fp => "fp",
            Status::Fn => "fn",
            Status::Ignored => "ignored",
            Status::BelowThreshold => "below_threshold",
        }
    }
}

/// Which score threshold the assignment is made at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchThreshold {
    /// The lowest of the curve (the lowest true-positive score over the
    /// frames given): the devkit's.
    CurveEnd,
    /// Every detection active. For one frame drawn on its own, which
    /// cannot know the split's lowest true-positive score (over a whole
    /// split usually near the lowest score of all).
    AllActive,
}

/// One row: an object of the class, or a detection of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectMatch {
    /// The frame's index in the evaluated frames.
    pub frame: usize,
    pub role: Role,
    /// The index in the frame's ground truth (role gt) or detections (role
    /// det).
    pub index: usize,
    /// The counterpart: a detection for an object, an object (of the class
    /// or of its neighbour class) for a detection.
    pub partner: Option<usize>,
    /// The overlap with the partner.
    pub iou: Option<f64>,
    pub status: Status,
}

/// The rows of one class and overlap kind.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchSet {
    pub class: ObjectClass,
    pub kind: OverlapKind,
    /// The IoU threshold: the class's first (the official one by default).
    pub iou: f64,
    /// The score threshold (`None`: every detection active, for
    /// [`MatchThreshold::AllActive`] or when there is no true positive).
    pub threshold: Option<f64>,
    /// By frame, then the frame's objects, then its detections, file
    /// order.
    pub rows: Vec<ObjectMatch>,
}

/// Per class and overlap kind of `kinds`, at the class's first IoU
/// threshold and moderate difficulty (with `options.depth` and
/// `options.difficulty` as [`evaluate`] takes them): every object and
/// detection of the class with the devkit's assignment at `at`.
pub fn object_matches(
    frames: &[Frame],
    classes: &[ClassSpec],
    options: Options,
    kinds: &[OverlapKind],
    at: MatchThreshold,
) -> Vec<MatchSet> {
    let prepared: Vec<Prepared> = frames.par_iter().map(|f| prepare(f, classes)).collect();
    let jobs: Vec<(&ClassSpec, OverlapKind)> = classes
        .iter()
        .flat_map(|spec| kinds.iter().map(move |&k| (spec, k)))
        .collect();
    let slices: Vec<Slice> = classes
        .par_iter()
        .map(|spec| {
            Slice::build(
                frames,
                &prepared,
                spec,
                Difficulty::Moderate,
                options.depth,
                options.difficulty,
            )
        })
        .collect();
    jobs.par_iter()
        .map(|&(spec, kind)| {
            let c = classes
                .iter()
                .position(|s| s.class == spec.class)
                .expect("a listed class");
            match_set(frames, &slices[c], spec, kind, at)
        })
        .collect()
}

fn match_set(
    frames: &[Frame],
    slice: &Slice,
    spec: &ClassSpec,
    kind: OverlapKind,
    at: MatchThreshold,
) -> MatchSet {
    let iou = spec.ious[0];
    let threshold = match at {
        MatchThreshold::CurveEnd => slice
            .true_positive_scores(kind, iou)
            .into_iter()
            .min_by(f64::total_cmp),
        MatchThreshold::AllActive => None,
    };
    let mut rows = Vec::new();
    for span in &slice.spans {
        let view = slice.view(span, kind);
        let a = assign_at_threshold(&view, iou, threshold.unwrap_or(f64::NEG_INFINITY));
        let frame = &frames[span.frame];
        let nd = view.n_det();
        let overlap = |g: usize, d: usize| view.overlap[g * nd + d];
        let gt_src = &slice.gt_source[span.gt.0..span.gt.1];
        let det_src = &slice.det_source[span.det.0..span.det.1];
        for (g, &src) in gt_src.iter().enumerate() {
            if frame.ground_truth[src].class != spec.class {
                continue;
            }
            let partner = a.gt_partner[g];
            let status = match partner {
                _ if view.gt_ignored[g] => Status::Ignored,
                Some(d) if view.det_ignored[d] => Status::Ignored,
                Some(_) => Status::Tp,
                None => Status::Fn,
            };
            rows.push(ObjectMatch {
                frame: span.frame,
                role: Role::GroundTruth,
                index: src,
                partner: partner.map(|d| det_src[d]),
                iou: partner.map(|d| overlap(g, d)),
                status,
            });
        }
        for (d, &src) in det_src.iter().enumerate() {
            if frame.detections[src].class != Some(spec.class) {
                continue;
            }
            let outcome = a.detections[d];
            let partner = match outcome {
                DetectionOutcome::Matched(g) => Some(g),
                _ => None,
            };
            let status = match outcome {
                DetectionOutcome::Inactive => Status::BelowThreshold,
                _ if view.det_ignored[d] => Status::Ignored,
                DetectionOutcome::Matched(g) if view.gt_ignored[g] => Status::Ignored,
                DetectionOutcome::Matched(_) => Status::Tp,
                DetectionOutcome::InDontCare => Status::Ignored,
                DetectionOutcome::Unmatched => Status::Fp,
            };
            rows.push(ObjectMatch {
                frame: span.frame,
                role: Role::Detection,
                index: src,
                partner: partner.map(|g| gt_src[g]),
                iou: partner.map(|g| overlap(g, d)),
                status,
            });
        }
    }
    MatchSet {
        class: spec.class,
        kind,
        iou,
        threshold,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{random_frames, specs};
    use super::*;
    use crate::rng::Rng;

    /// The rows' statuses add up to the moderate curve's counts at its
    /// last threshold, for every class and overlap kind.
    #[test]
    fn rows_add_up_to_the_curve_at_its_lowest_threshold() {
        let frames = random_frames(&mut Rng::from_state(8), 400);
        let classes = specs();
        let e = evaluate(&frames, &classes, Options::default());
        let sets = object_matches(
            &frames,
            &classes,
            Options::default(),
            &OverlapKind::ALL,
            MatchThreshold::CurveEnd,
        );
        assert_eq!(sets.len(), 9);
        let mut checked = 0;
        for set in &sets {
            let c = e
                .classes
                .iter()
                .find(|c| c.spec.class == set.class)
                .unwrap();
            let metric = match set.kind {
                OverlapKind::Image => Metric::TwoD,
                OverlapKind::Bev => Metric::Bev,
                OverlapKind::Box3d => Metric::ThreeD,
            };
            let curve = c
                .curve(metric, 0, Difficulty::Moderate, Sampling::R40)
                .unwrap();
            let count = |role: Role, status: Status| {
                let n = set
                    .rows
                    .iter()
                    .filter(|r| r.role == role && r.status == status);
                n.count() as u64
            };
            let tp = count(Role::Detection, Status::Tp);
            assert_eq!(tp, count(Role::GroundTruth, Status::Tp));
            match curve.counts.last() {
                Some(last) => {
                    assert_eq!(set.threshold, curve.thresholds.last().copied());
                    assert_eq!(
                        (
                            tp,
                            count(Role::Detection, Status::Fp),
                            count(Role::GroundTruth, Status::Fn)
                        ),
                        (last.tp, last.fp, last.fn_),
                        "{:?} {:?}",
                        set.class,
                        set.kind
                    );
                    checked += 1;
                }
                None => assert_eq!(tp, 0),
            }
            // Every object and detection of the class has one row.
            let n_gt: usize = frames
                .iter()
                .map(|f| {
                    f.ground_truth
                        .iter()
                        .filter(|g| g.class == set.class)
                        .count()
                })
                .sum();
            assert_eq!(
                set.rows
                    .iter()
                    .filter(|r| r.role == Role::GroundTruth)
                    .count(),
                n_gt
            );
            assert_eq!(
                set.rows
                    .iter()
                    .filter(|r| r.role == Role::Detection)
                    .count(),
                c.n_detections
            );
            // A true positive's partner points back at it.
            for r in set.rows.iter().filter(|r| r.status == Status::Tp) {
                let back = set
                    .rows
                    .iter()
                    .find(|o| o.frame == r.frame && o.role != r.role && Some(o.index) == r.partner);
                assert_eq!(back.unwrap().partner, Some(r.index));
                assert!(r.iou.unwrap() > set.iou);
            }
        }
        assert!(checked >= 6, "{checked}");
    }
}
