//! Errors of predicted object depths against the labels' depths, with the
//! definitions and units of the KITTI depth-prediction benchmark (its
//! devkit's `depthError` in `cpp/evaluate_depth.cpp`; the sources are
//! cited in `docs/depth_eval.md`), and the cumulative depth ranges
//! `[lo, hi)` of `kitti-prep depth-eval`.
//!
//! Pure: pairs of depths in, four numbers out.

/// The four errors of one set of (predicted, ground-truth) depth pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthErrors {
    /// Scale-invariant logarithmic error, `100 * sqrt(mean(d^2) -
    /// mean(d)^2)` with `d = ln z_pred - ln z_gt` (the benchmark's
    /// "log(m) * 100").
    pub silog: f64,
    /// `100 * mean(|z_pred - z_gt| / z_gt)`, percent.
    pub abs_rel: f64,
    /// `100 * mean((z_pred - z_gt)^2 / z_gt^2)`, percent: the devkit
    /// divides the squared error by the squared ground truth (Eigen's
    /// `sq_rel` divides by `z_gt` once and is not this).
    pub sq_rel: f64,
    /// `sqrt(mean((1000 / z_pred - 1000 / z_gt)^2))`, 1/km (depths in
    /// metres).
    pub irmse: f64,
}

/// The errors of `pairs` = `(z_pred, z_gt)` in metres, `None` when there
/// are none. Depths must be positive (the caller leaves out predictions at
/// or behind the camera: their logarithm and inverse have no meaning).
///
/// The log differences' variance is computed about their mean (two
/// passes) rather than as `mean(d^2) - mean(d)^2`: the same number, without
/// the cancellation that leaves a spurious error of about 1e-6 when every
/// prediction is the ground truth times one factor.
pub fn depth_errors(pairs: &[(f64, f64)]) -> Option<DepthErrors> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let log_diff = |&(p, g): &(f64, f64)| p.ln() - g.ln();
    let mean_d = pairs.iter().map(log_diff).sum::<f64>() / n;
    let var_d = pairs
        .iter()
        .map(|x| (log_diff(x) - mean_d).powi(2))
        .sum::<f64>()
        / n;
    let abs_rel = pairs.iter().map(|&(p, g)| (p - g).abs() / g).sum::<f64>() / n;
    let sq_rel = pairs
        .iter()
        .map(|&(p, g)| ((p - g) / g).powi(2))
        .sum::<f64>()
        / n;
    let inv_sq = pairs
        .iter()
        .map(|&(p, g)| (1000.0 / p - 1000.0 / g).powi(2))
        .sum::<f64>()
        / n;
    Some(DepthErrors {
        silog: 100.0 * var_d.sqrt(),
        abs_rel: 100.0 * abs_rel,
        sq_rel: 100.0 * sq_rel,
        irmse: inv_sq.sqrt(),
    })
}

/// A depth range `[lo, hi)` of the label z, metres: the rule that gives
/// the seed paper's `Num.` column (`docs/depth_eval.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZRange {
    pub lo: f64,
    pub hi: f64,
}

impl ZRange {
    pub fn contains(&self, z: f64) -> bool {
        z >= self.lo && z < self.hi
    }

    /// The range's key in JSON and text: `lo-hi`, integers written without
    /// a fraction (`0-15`, `2.5-40`).
    pub fn key(&self) -> String {
        crate::geometry::binning::range_key(self.lo, self.hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} != {b}");
    }

    #[test]
    fn hand_computed_errors_of_three_objects() {
        // (pred, gt): (11, 10), (18, 20), (40, 40).
        let e = depth_errors(&[(11.0, 10.0), (18.0, 20.0), (40.0, 40.0)]).unwrap();
        // absRel: (0.1 + 0.1 + 0) / 3 = 1/15.
        close(e.abs_rel, 100.0 / 15.0);
        // sqRel: (0.01 + 0.01 + 0) / 3.
        close(e.sq_rel, 100.0 * 0.02 / 3.0);
        // iRMSE: inverse errors 1000/11 - 100, 1000/18 - 50, 0 (1/km).
        let a: f64 = 1000.0 / 11.0 - 100.0;
        let b: f64 = 1000.0 / 18.0 - 50.0;
        close(e.irmse, ((a * a + b * b) / 3.0).sqrt());
        // SILog: d = ln 1.1, ln 0.9, 0.
        let d = [1.1f64.ln(), 0.9f64.ln(), 0.0];
        let m2 = d.iter().map(|x| x * x).sum::<f64>() / 3.0;
        let m = d.iter().sum::<f64>() / 3.0;
        close(e.silog, 100.0 * (m2 - m * m).sqrt());
    }

    #[test]
    fn a_single_pair_by_hand() {
        // pred 12, gt 10: absRel 20 %, sqRel 4 %, iRMSE |1000/12 - 100|,
        // SILog 0 (one value has no spread).
        let e = depth_errors(&[(12.0, 10.0)]).unwrap();
        close(e.abs_rel, 20.0);
        close(e.sq_rel, 4.0);
        close(e.irmse, 100.0 - 1000.0 / 12.0);
        close(e.silog, 0.0);
    }

    #[test]
    fn exact_predictions_give_zero_and_a_common_factor_only_moves_the_relative_errors() {
        let gt = [3.0, 7.5, 12.25, 33.0, 61.0];
        let exact: Vec<(f64, f64)> = gt.iter().map(|&g| (g, g)).collect();
        let e = depth_errors(&exact).unwrap();
        assert_eq!(
            (e.silog, e.abs_rel, e.sq_rel, e.irmse),
            (0.0, 0.0, 0.0, 0.0)
        );
        let scaled: Vec<(f64, f64)> = gt.iter().map(|&g| (1.1 * g, g)).collect();
        let e = depth_errors(&scaled).unwrap();
        assert!(e.silog.abs() < 1e-9, "{}", e.silog);
        close(e.abs_rel, 10.0);
        close(e.sq_rel, 1.0);
    }

    #[test]
    fn no_pairs_no_errors() {
        assert_eq!(depth_errors(&[]), None);
    }

    #[test]
    fn ranges_hold_their_lower_bound_not_their_upper() {
        let r = ZRange { lo: 0.0, hi: 10.0 };
        assert!(r.contains(0.0) && r.contains(9.999));
        assert!(!r.contains(10.0) && !r.contains(-0.01));
    }
}
