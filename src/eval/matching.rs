//! Matching detections to ground truth within one frame, for one class,
//! difficulty, overlap kind and IoU threshold, with the devkit's rules.
//!
//! The objects taking part have been filtered already (by the `Slice` of
//! each class in the parent module): ground truth of the class or of its
//! neighbour class, and detections of the class or too small for the
//! difficulty.
//! Everything else plays no part in the devkit's matching.
//!
//! Two passes, as in the devkit:
//! 1. [`true_positive_scores`]: each object takes the highest-scoring
//!    detection that overlaps it by more than the threshold; the scores of
//!    those that count give the recall thresholds.
//! 2. [`count_at_threshold`]: with the detections scoring below a threshold
//!    left out, each object takes the *most overlapping* detection (one of
//!    normal size if any overlaps enough), then the unmatched detections are
//!    false positives unless they lie in a DontCare region.

use super::curve::Counts;

/// One frame's objects for one evaluation, borrowed from flat arrays.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Per object: `true` when it is ignored (neighbour class, or too hard
    /// for the difficulty): matching it is neither a hit nor a miss.
    pub gt_ignored: &'a [bool],
    pub gt_alpha: &'a [f64],
    /// Per detection: `true` when it is too small for the difficulty.
    pub det_ignored: &'a [bool],
    pub det_score: &'a [f64],
    pub det_alpha: &'a [f64],
    /// `overlap[g * n_det + d]`: IoU of object `g` and detection `d`.
    pub overlap: &'a [f64],
    /// `dontcare[r * n_det + d]`: share of detection `d` inside DontCare
    /// region `r`.
    pub dontcare: &'a [f64],
}

impl FrameView<'_> {
    pub fn n_gt(&self) -> usize {
        self.gt_ignored.len()
    }

    pub fn n_det(&self) -> usize {
        self.det_ignored.len()
    }

    /// Objects that count towards recall.
    pub fn n_valid_gt(&self) -> usize {
        self.gt_ignored.iter().filter(|&&i| !i).count()
    }
}

/// Pass 1: appends the scores of the true positives to `out`. `assigned`
/// is scratch space.
pub fn true_positive_scores(
    f: &FrameView,
    min_overlap: f64,
    assigned: &mut Vec<bool>,
    out: &mut Vec<f64>,
) {
    let nd = f.n_det();
    assigned.clear();
    assigned.resize(nd, false);
    for g in 0..f.n_gt() {
        let row = &f.overlap[g * nd..(g + 1) * nd];
        let mut best: Option<usize> = None;
        for d in 0..nd {
            if assigned[d] || row[d] <= min_overlap {
                continue;
            }
            if best.map_or(true, |b| f.det_score[d] > f.det_score[b]) {
                best = Some(d);
            }
        }
        if let Some(d) = best {
            assigned[d] = true;
            if !f.gt_ignored[g] && !f.det_ignored[d] {
                out.push(f.det_score[d]);
            }
        }
    }
}

/// Pass 2: true positives, false positives, misses and orientation
/// similarity with the detections scoring below `threshold` left out.
/// The counts of the assignment [`assign_at_threshold`] makes.
pub fn count_at_threshold(
    f: &FrameView,
    min_overlap: f64,
    threshold: f64,
    with_orientation: bool,
    assigned: &mut Vec<bool>,
) -> Counts {
    let mut c = Counts::default();
    // Summed in object order, so the similarity is the same number
    // whichever caller asks.
    assign(
        f,
        min_overlap,
        threshold,
        assigned,
        |g, chosen| match chosen {
            None => {
                if !f.gt_ignored[g] {
                    c.fn_ += 1;
                }
            }
            Some(d) => {
                if !f.gt_ignored[g] && !f.det_ignored[d] {
                    c.tp += 1;
                    if with_orientation {
                        c.similarity += (1.0 + (f.gt_alpha[g] - f.det_alpha[d]).cos()) / 2.0;
                    }
                }
            }
        },
    );
    // `assigned` now marks the matched detections and the unmatched ones
    // inside a DontCare region: the rest of the active normal-size ones are
    // false positives.
    c.fp = (0..f.n_det())
        .filter(|&d| !assigned[d] && !f.det_ignored[d] && f.det_score[d] >= threshold)
        .count() as u64;
    c
}

/// What pass 2 decided for one detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectionOutcome {
    /// Scoring below the threshold: not counted at all.
    Inactive,
    /// Taken by this object (an index into the frame view's objects).
    Matched(usize),
    /// Unmatched, but inside a DontCare region (and of normal size): not a
    /// false positive.
    InDontCare,
    /// Unmatched: a false positive unless it is too small for the
    /// difficulty.
    Unmatched,
}

/// Pass 2's assignment at one threshold, for reporting it object by object.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Assignment {
    /// Per object, the detection it takes.
    pub gt_partner: Vec<Option<usize>>,
    /// Per detection.
    pub detections: Vec<DetectionOutcome>,
}

/// Pass 2's assignment with the detections scoring below `threshold` left
/// out: the decisions [`count_at_threshold`] counts.
pub fn assign_at_threshold(f: &FrameView, min_overlap: f64, threshold: f64) -> Assignment {
    let mut gt_partner = vec![None; f.n_gt()];
    let mut assigned = Vec::new();
    assign(f, min_overlap, threshold, &mut assigned, |g, d| {
        gt_partner[g] = d;
    });
    let mut detections: Vec<DetectionOutcome> = (0..f.n_det())
        .map(|d| {
            if f.det_score[d] < threshold {
                DetectionOutcome::Inactive
            } else if assigned[d] {
                DetectionOutcome::InDontCare
            } else {
                DetectionOutcome::Unmatched
            }
        })
        .collect();
    for (g, d) in gt_partner.iter().enumerate() {
        if let Some(d) = *d {
            detections[d] = DetectionOutcome::Matched(g);
        }
    }
    Assignment {
        gt_partner,
        detections,
    }
}

/// The matching of pass 2, written once: each object in turn takes the
/// most overlapping free active detection (one of normal size if any
/// overlaps enough) and `taken(g, chosen)` is told; then the active
/// normal-size detections left unmatched inside a DontCare region are
/// marked too. On return `assigned[d]` is true for the matched detections
/// and those in a DontCare region.
fn assign(
    f: &FrameView,
    min_overlap: f64,
    threshold: f64,
    assigned: &mut Vec<bool>,
    mut taken: impl FnMut(usize, Option<usize>),
) {
    let nd = f.n_det();
    assigned.clear();
    assigned.resize(nd, false);
    let active = |d: usize| f.det_score[d] >= threshold;
    for g in 0..f.n_gt() {
        let row = &f.overlap[g * nd..(g + 1) * nd];
        let mut chosen: Option<usize> = None;
        let mut chosen_is_small = false;
        let mut best_overlap = 0.0f64;
        for d in 0..nd {
            if assigned[d] || !active(d) || row[d] <= min_overlap {
                continue;
            }
            if !f.det_ignored[d] {
                // A normal-size detection replaces a small one whatever the
                // overlaps; otherwise the larger overlap wins.
                if row[d] > best_overlap || chosen_is_small {
                    best_overlap = row[d];
                    chosen = Some(d);
                    chosen_is_small = false;
                }
            } else if chosen.is_none() {
                chosen = Some(d);
                chosen_is_small = true;
            }
        }
        if let Some(d) = chosen {
            assigned[d] = true;
        }
        taken(g, chosen);
    }
    // Unmatched detections inside a DontCare region are not false positives.
    let n_regions = f.dontcare.len().checked_div(nd).unwrap_or(0);
    for r in 0..n_regions {
        let row = &f.dontcare[r * nd..(r + 1) * nd];
        for d in 0..nd {
            if !assigned[d] && !f.det_ignored[d] && active(d) && row[d] > min_overlap {
                assigned[d] = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame with every detection of normal size and alpha 0.
    struct Frame {
        gt_ignored: Vec<bool>,
        det_ignored: Vec<bool>,
        score: Vec<f64>,
        overlap: Vec<f64>,
        dontcare: Vec<f64>,
        alpha0: Vec<f64>,
        det_alpha: Vec<f64>,
    }

    impl Frame {
        fn new(n_gt: usize, score: &[f64], overlap: &[f64]) -> Frame {
            Frame {
                gt_ignored: vec![false; n_gt],
                det_ignored: vec![false; score.len()],
                score: score.to_vec(),
                overlap: overlap.to_vec(),
                dontcare: vec![],
                alpha0: vec![0.0; n_gt],
                det_alpha: vec![0.0; score.len()],
            }
        }

        fn view(&self) -> FrameView<'_> {
            FrameView {
                gt_ignored: &self.gt_ignored,
                gt_alpha: &self.alpha0,
                det_ignored: &self.det_ignored,
                det_score: &self.score,
                det_alpha: &self.det_alpha,
                overlap: &self.overlap,
                dontcare: &self.dontcare,
            }
        }

        fn pass1(&self, min: f64) -> Vec<f64> {
            let mut out = vec![];
            true_positive_scores(&self.view(), min, &mut vec![], &mut out);
            out
        }

        fn pass2(&self, min: f64, t: f64) -> (u64, u64, u64) {
            let c = count_at_threshold(&self.view(), min, t, false, &mut vec![]);
            (c.tp, c.fp, c.fn_)
        }
    }

    #[test]
    fn pass_one_takes_the_highest_score_pass_two_the_largest_overlap() {
        // One object, two detections: d0 overlaps 0.9 with score 1,
        // d1 overlaps 0.75 with score 5.
        let f = Frame::new(1, &[1.0, 5.0], &[0.9, 0.75]);
        assert_eq!(f.pass1(0.7), vec![5.0]);
        // At threshold 1 both are active: d0 (larger overlap) is the hit and
        // d1 a false positive.
        assert_eq!(f.pass2(0.7, 1.0), (1, 1, 0));
        // At threshold 5 only d1 is active.
        assert_eq!(f.pass2(0.7, 5.0), (1, 0, 0));
        // Overlap must exceed the threshold strictly.
        assert!(f.pass1(0.9).is_empty());
        assert_eq!(f.pass2(0.9, 0.0), (0, 2, 1));
    }

    #[test]
    fn ignored_objects_absorb_detections_without_counting() {
        let mut f = Frame::new(2, &[3.0, 2.0], &[0.8, 0.0, 0.0, 0.8]);
        f.gt_ignored[1] = true;
        assert_eq!(f.pass1(0.5), vec![3.0]);
        // d1 sits on the ignored object: neither a hit nor a false positive.
        assert_eq!(f.pass2(0.5, 0.0), (1, 0, 0));
        // Without the detection the ignored object is not a miss either.
        assert_eq!(f.pass2(0.5, 2.5), (1, 0, 0));
        assert_eq!(f.pass2(0.5, 10.0), (0, 0, 1));
    }

    #[test]
    fn small_detections_are_used_only_when_nothing_else_fits() {
        // d0 small with overlap 0.95, d1 normal with overlap 0.6.
        let mut f = Frame::new(1, &[2.0, 1.0], &[0.95, 0.6]);
        f.det_ignored[0] = true;
        // Pass 1 takes the higher score (the small one): no true positive.
        assert!(f.pass1(0.5).is_empty());
        // Pass 2 prefers the normal-size detection despite its overlap.
        assert_eq!(f.pass2(0.5, 0.0), (1, 0, 0));
        // With d1 below the threshold the small one matches: the object is
        // not counted as a miss, and small detections are never FPs.
        assert_eq!(f.pass2(0.5, 1.5), (0, 0, 0));
        // A small detection alone and unmatched is not a false positive.
        let mut g = Frame::new(0, &[1.0], &[]);
        g.det_ignored[0] = true;
        assert_eq!(g.pass2(0.5, 0.0), (0, 0, 0));
    }

    #[test]
    fn dontcare_regions_remove_false_positives() {
        let mut f = Frame::new(0, &[1.0, 1.0], &[]);
        // Region 0 covers d0 by 0.8 and d1 by 0.2.
        f.dontcare = vec![0.8, 0.2];
        assert_eq!(f.pass2(0.5, 0.0), (0, 1, 0));
        assert_eq!(f.pass2(0.1, 0.0), (0, 0, 0));
    }

    #[test]
    fn a_detection_is_matched_at_most_once() {
        // Two objects both overlapped by the single detection.
        let f = Frame::new(2, &[1.0], &[0.8, 0.9]);
        assert_eq!(f.pass1(0.5), vec![1.0]);
        assert_eq!(f.pass2(0.5, 0.0), (1, 0, 1));
    }

    #[test]
    fn orientation_similarity_of_true_positives() {
        let mut f = Frame::new(2, &[1.0, 1.0, 1.0], &[0.9, 0.0, 0.0, 0.0, 0.9, 0.0]);
        f.alpha0 = vec![0.0, 1.0];
        f.det_alpha = vec![std::f64::consts::PI, 1.0, 0.3];
        let c = count_at_threshold(&f.view(), 0.5, 0.0, true, &mut vec![]);
        // Opposite heading scores 0, exact heading 1; d2 is an FP.
        assert_eq!((c.tp, c.fp), (2, 1));
        assert!((c.similarity - 1.0).abs() < 1e-15);
    }
}
