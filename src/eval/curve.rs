//! From matched detections to average precision, as the devkit does it:
//! pick score thresholds that sample the recall axis, count true and false
//! positives at each, interpolate precision with a running maximum and
//! average it.

/// The recall sampling: 41 points (AP|R40, the official metric since 2019)
/// or 11 points (AP|R11, the original one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Sampling {
    R40,
    R11,
}

impl Sampling {
    pub const ALL: [Sampling; 2] = [Sampling::R40, Sampling::R11];

    /// Number of recall steps, 0 included.
    pub fn points(self) -> usize {
        match self {
            Sampling::R40 => 41,
            Sampling::R11 => 11,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Sampling::R40 => "R40",
            Sampling::R11 => "R11",
        }
    }

    /// Average over the interpolated values, in percent. AP|R40 leaves out
    /// the point at recall 0 (40 points); AP|R11 averages all 11.
    pub fn average(self, interpolated: &[f64]) -> f64 {
        let skip = match self {
            Sampling::R40 => 1,
            Sampling::R11 => 0,
        };
        let used = &interpolated[skip..];
        used.iter().sum::<f64>() / used.len() as f64 * 100.0
    }
}

/// Where AP|R11 comes from.
///
/// The official evaluator samples 41 recall steps (`N_SAMPLE_PTS = 41` in
/// the devkit's `evaluate_object.cpp` and in its 2016-2017 derivatives);
/// AP|R11 is the mean of the precisions at steps 0, 4, ..., 40 of that
/// curve, as `get_mAP` of kitti-object-eval-python (vendored by OpenPCDet,
/// mmdetection3d, MonoDLE, GUPNet) computes it: [`R11Source::R40Steps`],
/// the default. The other source is a variant for comparison only, which
/// no public devkit shipped. The two disagree by up to 1/11 (9.1 points):
/// 11-step sampling always gives the last true positive a step, which on
/// the 11-step grid is the step at recall 1, while on the 41-step grid it
/// usually falls before step 40.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum R11Source {
    /// Steps 0, 4, ..., 40 of the 41-step curve (recall 0, 0.1, ..., 1):
    /// the AP|R11 of the devkit and of every paper.
    #[default]
    R40Steps,
    /// A variant: the devkit rebuilt with 11 recall steps
    /// (`N_SAMPLE_PTS = 11`), its own 11 score thresholds.
    ElevenStepVariant,
}

crate::value_names!(R11Source {
    "r40-steps" => R11Source::R40Steps;
    "variant-11-steps" => R11Source::ElevenStepVariant;
});

/// Which score thresholds sample the recall axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecallPoints {
    /// The devkit's: at most one threshold per recall step, picked while
    /// walking down the sorted true-positive scores ([`recall_thresholds`]).
    /// With fewer objects than steps the list ends early and caps the AP:
    /// 3 objects, all found with no false positive, give AP|R40 = 5.
    #[default]
    Devkit,
    /// Every true positive's score is a threshold, and the precision at
    /// recall step r is the best precision of any threshold whose recall is
    /// at least r: the definition of AP|R40 (Simonelli et al., 2019) read
    /// off the whole curve. Small sets are not capped. It is mostly below
    /// the devkit's figure, which credits the last true positive with a
    /// recall step of its own even when its recall falls short of that
    /// step (up to 1/40 of AP|R40, 1/11 of AP|R11; docs/eval.md).
    Exact,
}

// `--recall-points` of `eval` and `kitti-train fit --val-recall-points`:
// one parser for both binaries.
crate::value_names!(RecallPoints {
    "devkit" => RecallPoints::Devkit;
    "exact" => RecallPoints::Exact;
});

/// For each recall step `k` (of `points`, step 0 at recall 0) that some
/// threshold reaches, the index of the first such threshold. `tp` holds the
/// true positives at each threshold, highest threshold first (so it never
/// decreases); recall `tp / n_objects >= k / (points - 1)` is compared in
/// integers, so no rounding decides whether a step is reached. The result
/// is as long as the reached prefix of the steps.
pub fn first_reaching(tp: &[u64], n_objects: usize, points: usize) -> Vec<usize> {
    let steps = (points - 1) as u64;
    let n = n_objects as u64;
    let mut out = Vec::with_capacity(points);
    let mut j = 0;
    for k in 0..points as u64 {
        while j < tp.len() && tp[j] * steps < k * n {
            j += 1;
        }
        if j == tp.len() {
            break;
        }
        out.push(j);
    }
    out
}

/// Score thresholds for `points` recall steps, from the scores of the true
/// positives (sorted here, highest first) and the number of objects.
///
/// Walking down the sorted scores, a score becomes a threshold when the
/// recall it reaches is at least as close to the next recall step as the
/// recall one more detection would reach; each threshold advances the step
/// by `1 / (points - 1)`. The last score always becomes a threshold. This
/// is the devkit's rule, floating-point accumulation of the step included,
/// so the list can be shorter than `points` (the missing entries count as
/// precision 0).
pub fn recall_thresholds(scores: &mut [f64], n_objects: usize, points: usize) -> Vec<f64> {
    scores.sort_unstable_by(|a, b| b.total_cmp(a));
    let n = n_objects as f64;
    let step = 1.0 / (points as f64 - 1.0);
    let mut thresholds = Vec::with_capacity(points);
    let mut target = 0.0f64;
    for (i, &s) in scores.iter().enumerate() {
        let last = i + 1 == scores.len();
        let left = (i + 1) as f64 / n;
        let right = if last { left } else { (i + 2) as f64 / n };
        if !last && (right - target) < (target - left) {
            continue;
        }
        thresholds.push(s);
        target += step;
    }
    thresholds
}

/// Totals over all frames at one score threshold.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counts {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    /// Sum of `(1 + cos(delta alpha)) / 2` over the true positives.
    pub similarity: f64,
}

impl Counts {
    pub fn recall(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fn_) as f64)
    }

    pub fn precision(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fp) as f64)
    }

    /// Mean orientation similarity over the detections kept (false
    /// positives count 0).
    pub fn orientation_similarity(&self) -> f64 {
        ratio(self.similarity, (self.tp + self.fp) as f64)
    }
}

/// `a / b`, 0 for an empty denominator (the devkit would produce NaN; the
/// case needs every detection above a threshold to sit on ignored objects).
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        0.0
    }
}

/// `points` values: `raw` padded with zeros, each replaced by the maximum
/// of itself and everything after it.
pub fn interpolate(raw: &[f64], points: usize) -> Vec<f64> {
    let mut out = vec![0.0; points];
    let n = raw.len().min(points);
    out[..n].copy_from_slice(&raw[..n]);
    let mut best = 0.0f64;
    for v in out.iter_mut().rev() {
        best = best.max(*v);
        *v = best;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_detections_give_one_threshold_per_step() {
        // 80 objects, 80 true positives with distinct scores: 41 steps of
        // 2 objects each, starting at the first detection.
        let mut scores: Vec<f64> = (0..80).map(|i| i as f64).collect();
        let t = recall_thresholds(&mut scores, 80, 41);
        assert_eq!(t.len(), 41);
        assert_eq!(t[0], 79.0);
        assert_eq!(*t.last().unwrap(), 0.0);
        // Recall after each threshold is near its step.
        for (k, th) in t.iter().enumerate().skip(1).take(39) {
            let recall = (80.0 - th) / 80.0;
            assert!(
                (recall - k as f64 / 40.0).abs() <= 1.0 / 80.0,
                "{k}: {recall}"
            );
        }
    }

    #[test]
    fn few_true_positives_give_a_short_list() {
        // 10 objects, 3 found: recall jumps by 0.1 per detection, so each
        // detection is a threshold and the list stops at 3.
        let mut scores = vec![0.2, 0.9, 0.5];
        assert_eq!(recall_thresholds(&mut scores, 10, 41), vec![0.9, 0.5, 0.2]);
        let mut none: Vec<f64> = vec![];
        assert!(recall_thresholds(&mut none, 10, 41).is_empty());
    }

    #[test]
    fn eleven_points_skip_scores_between_steps() {
        // 100 objects all found: steps of 0.1 = every 10th detection.
        let mut scores: Vec<f64> = (0..100).map(|i| 100.0 - i as f64).collect();
        let t = recall_thresholds(&mut scores, 100, 11);
        assert_eq!(t.len(), 11);
        // The first is the top score (recall 0.01 is the closest to step 0).
        assert_eq!(t[0], 100.0);
        // Step 0.1 is reached by the 10th detection (recall 0.10).
        assert_eq!(t[1], 91.0);
        assert_eq!(t[10], 1.0);
    }

    #[test]
    fn first_reaching_compares_recall_in_integers() {
        // 3 objects: recall 1/3, 2/3, 1 after each threshold. On 41 steps,
        // steps 1..=13 (up to 0.325) are reached by the first threshold,
        // 14..=26 (0.35 .. 0.65) by the second, 27..=40 by the third.
        let f = first_reaching(&[1, 2, 3], 3, 41);
        assert_eq!(f.len(), 41);
        assert_eq!(f[0], 0);
        assert_eq!(f[13], 0);
        assert_eq!(f[14], 1);
        assert_eq!(f[26], 1);
        assert_eq!(f[27], 2);
        assert_eq!(f[40], 2);
        // 40 objects, 20 found: recall 0.5 exactly is step 20, which a
        // float k / 40 comparison could miss; step 21 is not reached.
        let tp: Vec<u64> = (1..=20).collect();
        let f = first_reaching(&tp, 40, 41);
        assert_eq!(f.len(), 21);
        assert_eq!(f[20], 19);
        assert_eq!(f[1], 0);
        // A threshold with no true positive yet only serves step 0.
        assert_eq!(
            first_reaching(&[0, 0, 1], 1, 11),
            vec![0; 1].into_iter().chain([2; 10]).collect::<Vec<_>>()
        );
        assert!(first_reaching(&[], 5, 41).is_empty());
    }

    #[test]
    fn interpolation_is_a_running_maximum_from_the_right() {
        let v = interpolate(&[0.5, 0.9, 0.4, 0.6], 6);
        assert_eq!(v, vec![0.9, 0.9, 0.6, 0.6, 0.0, 0.0]);
    }

    #[test]
    fn averages_by_sampling() {
        let ones = vec![1.0; 41];
        assert!((Sampling::R40.average(&ones) - 100.0).abs() < 1e-12);
        // R40 leaves out recall 0: a curve that is 1 only there averages 0.
        let mut first = vec![0.0; 41];
        first[0] = 1.0;
        assert_eq!(Sampling::R40.average(&first), 0.0);
        let mut first11 = vec![0.0; 11];
        first11[0] = 1.0;
        assert!((Sampling::R11.average(&first11) - 100.0 / 11.0).abs() < 1e-12);
    }

    #[test]
    fn ratios_with_empty_denominators_are_zero() {
        let c = Counts::default();
        assert_eq!(
            (c.recall(), c.precision(), c.orientation_similarity()),
            (0.0, 0.0, 0.0)
        );
        let c = Counts {
            tp: 3,
            fp: 1,
            fn_: 7,
            similarity: 2.5,
        };
        assert_eq!((c.recall(), c.precision()), (0.3, 0.75));
        assert_eq!(c.orientation_similarity(), 0.625);
    }
}
