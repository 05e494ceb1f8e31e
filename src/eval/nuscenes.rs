//! The nuScenes detection metrics (mAP, TP errors, NDS) on KITTI-format
//! frames, as nuscenes-devkit 1.2.0 computes them
//! (`python-sdk/nuscenes/eval/detection/algo.py`: `accumulate`, `calc_ap`,
//! `calc_tp`; `data_classes.py`: `DetectionMetrics`; `evaluate.py`; the
//! `detection_cvpr_2019` config; `eval/common/utils.py`: `center_distance`,
//! `scale_iou`, `yaw_diff`, `cummean`). Pure: frames in, figures out.
//!
//! KITTI-format boxes are in the camera frame: the ground plane is x-z, a
//! box's centre is its bottom centre raised by h/2, and the distance of
//! the class ranges is measured from the camera (no ego pose is given).
//! The files hold neither velocities nor attributes: the devkit's
//! `velocity_l2` and `attr_acc` are then NaN for every match, its
//! `cummean` makes an all-NaN error curve all ones, so `vel_err` and
//! `attr_err` are 1 for every class that has them and their TP scores 0,
//! and NDS is computed with them so, exactly as the devkit computes it.
//! Not applied: the devkit's filters on lidar points per box and on bike
//! racks (they need the nuScenes database).

use serde::Serialize;
use std::collections::BTreeMap;

use crate::eval::Frame;
use crate::geometry::Box3d;
use crate::kitti::ObjectClass;

/// The detection classes of the `detection_cvpr_2019` config with their
/// class ranges (metres).
pub const CLASS_RANGES: [(&str, f64); 10] = [
    ("car", 50.0),
    ("truck", 50.0),
    ("bus", 50.0),
    ("trailer", 50.0),
    ("construction_vehicle", 50.0),
    ("pedestrian", 40.0),
    ("motorcycle", 40.0),
    ("bicycle", 40.0),
    ("traffic_cone", 30.0),
    ("barrier", 30.0),
];
/// Matching thresholds on the centre distance, metres.
pub const DIST_THS: [f64; 4] = [0.5, 1.0, 2.0, 4.0];
/// The threshold the TP errors are taken at.
pub const DIST_TH_TP: f64 = 2.0;
pub const MIN_RECALL: f64 = 0.1;
pub const MIN_PRECISION: f64 = 0.1;
pub const MEAN_AP_WEIGHT: f64 = 5.0;
/// At most this many detections per frame (the devkit refuses more).
pub const MAX_BOXES_PER_SAMPLE: usize = 500;
/// The recall axis: 101 points from 0 to 1.
const NELEM: usize = 101;
/// The TP metrics in the devkit's order.
pub const TP_METRICS: [&str; 5] = [
    "trans_err",
    "scale_err",
    "orient_err",
    "vel_err",
    "attr_err",
];

/// A box as the metric sees it: ground-plane centre, size, yaw, score.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NuBox {
    /// Centre on the ground plane (camera x, z).
    centre: [f64; 2],
    /// w, l, h.
    size: [f64; 3],
    yaw: f64,
    score: f64,
}

impl NuBox {
    fn of(b: &Box3d, score: f64) -> NuBox {
        NuBox {
            centre: [b.x, b.z],
            size: [b.w, b.l, b.h],
            yaw: b.ry,
            score,
        }
    }

    /// Distance from the camera on the ground plane (the devkit's
    /// `ego_dist`, here from the camera).
    fn dist(&self) -> f64 {
        self.centre[0].hypot(self.centre[1])
    }
}

fn center_distance(a: &NuBox, b: &NuBox) -> f64 {
    (a.centre[0] - b.centre[0]).hypot(a.centre[1] - b.centre[1])
}

fn scale_iou(a: &NuBox, b: &NuBox) -> f64 {
    let inter: f64 = (0..3).map(|k| a.size[k].min(b.size[k])).product();
    let va: f64 = a.size.iter().product();
    let vb: f64 = b.size.iter().product();
    inter / (va + vb - inter)
}

/// `abs(angle_diff(gt, pred, period))` of the devkit.
fn yaw_diff(gt: f64, pred: f64, period: f64) -> f64 {
    let mut diff = (gt - pred + period / 2.0).rem_euclid(period) - period / 2.0;
    if diff > std::f64::consts::PI {
        diff -= 2.0 * std::f64::consts::PI;
    }
    diff.abs()
}

/// numpy's `interp(x, xp, fp, left, right)`: `xp` non-decreasing; the
/// segment of `x` is the last `j` with `xp[j] <= x`.
fn interp(x: f64, xp: &[f64], fp: &[f64], left: f64, right: f64) -> f64 {
    let n = xp.len();
    if x > xp[n - 1] {
        return right;
    }
    if x < xp[0] {
        return left;
    }
    let j = xp.partition_point(|v| *v <= x) - 1;
    if j == n - 1 || xp[j] == x {
        return fp[j];
    }
    let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    slope * (x - xp[j]) + fp[j]
}

/// The devkit's NaN-aware cumulative mean: all NaN gives ones.
fn cummean(x: &[f64]) -> Vec<f64> {
    if x.iter().all(|v| v.is_nan()) {
        return vec![1.0; x.len()];
    }
    let (mut sum, mut count) = (0.0, 0usize);
    x.iter()
        .map(|v| {
            if !v.is_nan() {
                sum += v;
                count += 1;
            }
            if count == 0 {
                0.0
            } else {
                sum / count as f64
            }
        })
        .collect()
}

/// One class at one threshold: the devkit's `DetectionMetricData`.
#[derive(Debug, Clone, PartialEq)]
struct MetricData {
    precision: Vec<f64>,
    confidence: Vec<f64>,
    /// Per TP metric, on the recall axis.
    errors: [Vec<f64>; 5],
}

impl MetricData {
    fn no_predictions() -> MetricData {
        MetricData {
            precision: vec![0.0; NELEM],
            confidence: vec![0.0; NELEM],
            errors: std::array::from_fn(|_| vec![1.0; NELEM]),
        }
    }

    fn max_recall_ind(&self) -> usize {
        self.confidence.iter().rposition(|c| *c != 0.0).unwrap_or(0)
    }
}

/// `accumulate`: greedy matching by descending score (ties: the later
/// detection first, as the devkit's reversed sort), each to the nearest
/// free ground truth of the class in its frame, a match when nearer than
/// `dist_th`.
fn accumulate(gt: &[Vec<NuBox>], pred: &[Vec<NuBox>], dist_th: f64, period: f64) -> MetricData {
    let npos: usize = gt.iter().map(Vec::len).sum();
    if npos == 0 {
        return MetricData::no_predictions();
    }
    // The detections in frame order (the devkit's `pred_boxes.all`), as
    // (frame, index in frame).
    let flat: Vec<(usize, usize)> = pred
        .iter()
        .enumerate()
        .flat_map(|(f, boxes)| (0..boxes.len()).map(move |k| (f, k)))
        .collect();
    // sorted((score, index)) reversed: descending score, then descending
    // index.
    let mut order: Vec<usize> = (0..flat.len()).collect();
    let score = |i: usize| pred[flat[i].0][flat[i].1].score;
    order.sort_by(|&a, &b| score(b).total_cmp(&score(a)).then(b.cmp(&a)));
    let mut taken: Vec<Vec<bool>> = gt.iter().map(|g| vec![false; g.len()]).collect();
    let (mut tp, mut fp) = (Vec::new(), Vec::new());
    let mut conf = Vec::new();
    let mut errs: [Vec<f64>; 5] = std::array::from_fn(|_| Vec::new());
    let mut match_conf = Vec::new();
    for &i in &order {
        let (f, k) = flat[i];
        let p = &pred[f][k];
        let score = p.score;
        let mut min_dist = f64::INFINITY;
        let mut best = None;
        for (g, gb) in gt[f].iter().enumerate() {
            if !taken[f][g] {
                let d = center_distance(gb, p);
                if d < min_dist {
                    min_dist = d;
                    best = Some(g);
                }
            }
        }
        conf.push(score);
        match best.filter(|_| min_dist < dist_th) {
            Some(g) => {
                taken[f][g] = true;
                tp.push(1.0);
                fp.push(0.0);
                let gb = &gt[f][g];
                errs[0].push(center_distance(gb, p));
                errs[1].push(1.0 - scale_iou(gb, p));
                errs[2].push(yaw_diff(gb.yaw, p.yaw, period));
                // No velocities and no attributes in KITTI-format files.
                errs[3].push(f64::NAN);
                errs[4].push(f64::NAN);
                match_conf.push(score);
            }
            None => {
                tp.push(0.0);
                fp.push(1.0);
            }
        }
    }
    if match_conf.is_empty() {
        return MetricData::no_predictions();
    }
    let mut acc = (0.0, 0.0);
    let (mut prec, mut rec) = (Vec::with_capacity(tp.len()), Vec::with_capacity(tp.len()));
    for (t, f) in tp.iter().zip(&fp) {
        acc = (acc.0 + t, acc.1 + f);
        prec.push(acc.0 / (acc.1 + acc.0));
        rec.push(acc.0 / npos as f64);
    }
    let axis: Vec<f64> = (0..NELEM).map(|i| i as f64 / (NELEM - 1) as f64).collect();
    let precision: Vec<f64> = axis
        .iter()
        .map(|&r| interp(r, &rec, &prec, prec[0], 0.0))
        .collect();
    let confidence: Vec<f64> = axis
        .iter()
        .map(|&r| interp(r, &rec, &conf, conf[0], 0.0))
        .collect();
    // Each error's running mean, re-sampled at the interpolated
    // confidences (ascending for numpy, then reversed back).
    let mc_rev: Vec<f64> = match_conf.iter().rev().copied().collect();
    let errors = errs.map(|e| {
        let m: Vec<f64> = cummean(&e).into_iter().rev().collect();
        let (left, right) = (m[0], m[m.len() - 1]);
        let mut out: Vec<f64> = confidence
            .iter()
            .rev()
            .map(|&c| interp(c, &mc_rev, &m, left, right))
            .collect();
        out.reverse();
        out
    });
    MetricData {
        precision,
        confidence,
        errors,
    }
}

fn round_index(x: f64) -> usize {
    // Python's round (half to even) of 100 * min_recall, + 1.
    (100.0 * x).round_ties_even() as usize + 1
}

/// `calc_ap`.
fn calc_ap(md: &MetricData) -> f64 {
    let p = &md.precision[round_index(MIN_RECALL)..];
    let mean = p.iter().map(|v| (v - MIN_PRECISION).max(0.0)).sum::<f64>() / p.len() as f64;
    mean / (1.0 - MIN_PRECISION)
}

/// `calc_tp`.
fn calc_tp(md: &MetricData, metric: usize) -> f64 {
    let first = round_index(MIN_RECALL);
    let last = md.max_recall_ind();
    if last < first {
        return 1.0;
    }
    let v = &md.errors[metric][first..=last];
    v.iter().sum::<f64>() / v.len() as f64
}

/// The devkit's `metrics_summary.json` figures (less its timing and
/// config): APs as fractions by class and threshold (`"0.5"`..`"4.0"`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NuScenesMetrics {
    pub label_aps: BTreeMap<String, BTreeMap<String, f64>>,
    pub mean_dist_aps: BTreeMap<String, f64>,
    pub mean_ap: f64,
    /// NaN (JSON null) where the devkit sets NaN: traffic cones' attribute,
    /// velocity and orientation, barriers' attribute and velocity.
    pub label_tp_errors: BTreeMap<String, BTreeMap<String, Option<f64>>>,
    pub tp_errors: BTreeMap<String, f64>,
    pub tp_scores: BTreeMap<String, f64>,
    pub nd_score: f64,
    /// TP metrics the files cannot give (velocity, attributes): their
    /// errors are the devkit's 1 for missing values.
    pub absent: Vec<&'static str>,
    /// Where distances are measured from.
    pub distances_from: &'static str,
}

/// A threshold as the devkit's JSON keys write it.
fn key(th: f64) -> String {
    format!("{th:.1}")
}

/// The nuScenes metrics of `frames`; `name_of` gives a class's nuScenes
/// detection name (`None`: not one of the ten). Frames with more than
/// [`MAX_BOXES_PER_SAMPLE`] detections are an error, as in the devkit.
pub fn evaluate(
    frames: &[Frame],
    name_of: &dyn Fn(ObjectClass) -> Option<String>,
) -> Result<NuScenesMetrics, String> {
    if let Some((i, f)) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| f.detections.len() > MAX_BOXES_PER_SAMPLE)
    {
        return Err(format!(
            "frame {i} has {} detections: the nuScenes evaluation takes at most {MAX_BOXES_PER_SAMPLE} per frame",
            f.detections.len()
        ));
    }
    let mut label_aps = BTreeMap::new();
    let mut mean_dist_aps = BTreeMap::new();
    let mut label_tp_errors = BTreeMap::new();
    for (name, range) in CLASS_RANGES {
        let within = |b: &NuBox| b.dist() < range;
        let of_class = |c: Option<ObjectClass>| c.and_then(name_of).is_some_and(|n| n == name);
        let gt: Vec<Vec<NuBox>> = frames
            .iter()
            .map(|f| {
                f.ground_truth
                    .iter()
                    .filter(|g| of_class(Some(g.class)))
                    .map(|g| NuBox::of(&centre_box(&g.box3d), 0.0))
                    .filter(within)
                    .collect()
            })
            .collect();
        let pred: Vec<Vec<NuBox>> = frames
            .iter()
            .map(|f| {
                f.detections
                    .iter()
                    .filter(|d| of_class(d.class))
                    .map(|d| NuBox::of(&centre_box(&d.box3d), d.score))
                    .filter(within)
                    .collect()
            })
            .collect();
        let period = if name == "barrier" {
            std::f64::consts::PI
        } else {
            2.0 * std::f64::consts::PI
        };
        let mut aps = BTreeMap::new();
        let mut tp_md = None;
        for th in DIST_THS {
            let md = accumulate(&gt, &pred, th, period);
            aps.insert(key(th), calc_ap(&md));
            if th == DIST_TH_TP {
                tp_md = Some(md);
            }
        }
        let md = tp_md.expect("the TP threshold is one of the thresholds");
        let mut tps = BTreeMap::new();
        for (m, metric) in TP_METRICS.iter().enumerate() {
            let undefined = (name == "traffic_cone"
                && matches!(*metric, "attr_err" | "vel_err" | "orient_err"))
                || (name == "barrier" && matches!(*metric, "attr_err" | "vel_err"));
            tps.insert(metric.to_string(), (!undefined).then(|| calc_tp(&md, m)));
        }
        mean_dist_aps.insert(
            name.to_string(),
            aps.values().sum::<f64>() / aps.len() as f64,
        );
        label_aps.insert(name.to_string(), aps);
        label_tp_errors.insert(name.to_string(), tps);
    }
    let mean_ap = mean_dist_aps.values().sum::<f64>() / mean_dist_aps.len() as f64;
    let mut tp_errors = BTreeMap::new();
    let mut tp_scores = BTreeMap::new();
    for metric in TP_METRICS {
        let vals: Vec<f64> = label_tp_errors.values().filter_map(|m| m[metric]).collect();
        let err = vals.iter().sum::<f64>() / vals.len() as f64;
        tp_errors.insert(metric.to_string(), err);
        tp_scores.insert(metric.to_string(), (1.0 - err).max(0.0));
    }
    let nd_score = (MEAN_AP_WEIGHT * mean_ap + tp_scores.values().sum::<f64>())
        / (MEAN_AP_WEIGHT + tp_scores.len() as f64);
    Ok(NuScenesMetrics {
        label_aps,
        mean_dist_aps,
        mean_ap,
        label_tp_errors,
        tp_errors,
        tp_scores,
        nd_score,
        absent: vec!["vel_err", "attr_err"],
        distances_from: "the camera (KITTI-format boxes carry no ego pose)",
    })
}

/// A KITTI box with its centre (bottom centre raised by h/2) as its
/// location.
fn centre_box(b: &Box3d) -> Box3d {
    Box3d {
        y: b.y - b.h / 2.0,
        ..*b
    }
}

/// The nuScenes detection name of a class: its name in lower case when
/// that is one of the ten (the nuscenes profile's vocabulary; KITTI's Car
/// and Pedestrian), else none.
pub fn detection_name(class: ObjectClass) -> Option<String> {
    let lower = class.name().to_ascii_lowercase();
    CLASS_RANGES
        .iter()
        .any(|(n, _)| *n == lower)
        .then_some(lower)
}

/// The devkit's printed summary (`nuscenes/eval/detection/evaluate.py`).
pub fn render(m: &NuScenesMetrics) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "mAP: {:.4}", m.mean_ap);
    for (label, metric) in [
        ("mATE", "trans_err"),
        ("mASE", "scale_err"),
        ("mAOE", "orient_err"),
        ("mAVE", "vel_err"),
        ("mAAE", "attr_err"),
    ] {
        let _ = writeln!(s, "{label}: {:.4}", m.tp_errors[metric]);
    }
    let _ = writeln!(s, "NDS: {:.4}", m.nd_score);
    let _ = writeln!(
        s,
        "(velocity and attributes are not in KITTI-format files: their errors are 1; distances from {})",
        m.distances_from
    );
    let _ = writeln!(s, "\nPer-class results:");
    let _ = writeln!(s, "Object Class\tAP\tATE\tASE\tAOE\tAVE\tAAE");
    for (name, _) in CLASS_RANGES {
        let tp = &m.label_tp_errors[name];
        let f = |k: &str| tp[k].map_or("nan".to_string(), |v| format!("{v:.3}"));
        let _ = writeln!(
            s,
            "{name}\t{:.3}\t{}\t{}\t{}\t{}\t{}",
            m.mean_dist_aps[name],
            f("trans_err"),
            f("scale_err"),
            f("orient_err"),
            f("vel_err"),
            f("attr_err")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{Detection, GroundTruth};
    use crate::geometry::Rect;

    fn car_at(x: f64, z: f64) -> Box3d {
        Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x,
            y: 1.6,
            z,
            ry: 0.3,
        }
    }

    fn gt(b: Box3d) -> GroundTruth {
        GroundTruth {
            class: ObjectClass::CAR,
            lidar_points: None,
            bbox: Rect::new(0.0, 0.0, 10.0, 10.0),
            alpha: 0.0,
            truncation: 0.0,
            occlusion: 0,
            box3d: b,
        }
    }

    fn det(b: Box3d, score: f64) -> Detection {
        Detection {
            class: Some(ObjectClass::CAR),
            bbox: Rect::new(0.0, 0.0, 10.0, 10.0),
            alpha: 0.0,
            box3d: b,
            score,
        }
    }

    fn run(frames: &[Frame]) -> NuScenesMetrics {
        evaluate(frames, &detection_name).unwrap()
    }

    #[test]
    fn one_car_found_exactly_gives_ap_1_and_zero_errors() {
        let f = Frame {
            ground_truth: vec![gt(car_at(2.0, 20.0))],
            detections: vec![det(car_at(2.0, 20.0), 0.9)],
        };
        let m = run(&[f]);
        for th in ["0.5", "1.0", "2.0", "4.0"] {
            assert!((m.label_aps["car"][th] - 1.0).abs() < 1e-12, "{th}");
        }
        // Nine classes without objects: AP 0; mAP = 1/10.
        assert!((m.mean_ap - 0.1).abs() < 1e-12);
        let car = &m.label_tp_errors["car"];
        assert_eq!(car["trans_err"], Some(0.0));
        assert_eq!(car["scale_err"], Some(0.0));
        assert_eq!(car["orient_err"], Some(0.0));
        assert_eq!(car["vel_err"], Some(1.0));
        // Classes without objects have TP errors 1 (calc_tp's rule):
        // mATE = 9/10 over the ten classes, cones and barriers included.
        assert!((m.tp_errors["trans_err"] - 0.9).abs() < 1e-12);
        // NDS = (5 mAP + sum of max(0, 1 - mTP)) / 10.
        let expected = (5.0 * 0.1 + 0.1 + 0.1 + (1.0 - m.tp_errors["orient_err"])) / 10.0;
        assert!((m.nd_score - expected).abs() < 1e-12, "{}", m.nd_score);
    }

    #[test]
    fn a_shift_moves_the_translation_error_by_the_shift_and_thresholds_cut() {
        // 0.7 m off: a miss at 0.5 m, a match at 1, 2 and 4 m with
        // trans_err 0.7.
        let f = Frame {
            ground_truth: vec![gt(car_at(2.0, 20.0))],
            detections: vec![det(car_at(2.7, 20.0), 0.9)],
        };
        let m = run(&[f]);
        assert_eq!(m.label_aps["car"]["0.5"], 0.0);
        assert!((m.label_aps["car"]["1.0"] - 1.0).abs() < 1e-12);
        assert!((m.label_tp_errors["car"]["trans_err"].unwrap() - 0.7).abs() < 1e-12);
        // A size 10 % larger in every dimension: scale_err 1 - 1/1.331.
        let big = Box3d {
            w: 1.76,
            l: 4.4,
            h: 1.65,
            ..car_at(2.0, 20.0)
        };
        let m = run(&[Frame {
            ground_truth: vec![gt(car_at(2.0, 20.0))],
            detections: vec![det(
                Box3d {
                    y: 1.6 + 0.075,
                    ..big
                },
                0.9,
            )],
        }]);
        let e = m.label_tp_errors["car"]["scale_err"].unwrap();
        assert!((e - (1.0 - 1.0 / 1.331)).abs() < 1e-9, "{e}");
    }

    #[test]
    fn a_miss_a_duplicate_and_a_far_object() {
        // Two cars, one found, a duplicate of it (a false positive), and a
        // car at 60 m: outside the class range, in neither count.
        let f = Frame {
            ground_truth: vec![
                gt(car_at(2.0, 20.0)),
                gt(car_at(-3.0, 30.0)),
                gt(car_at(0.0, 60.0)),
            ],
            detections: vec![
                det(car_at(2.0, 20.0), 0.9),
                det(car_at(2.1, 20.0), 0.8),
                det(car_at(0.0, 60.0), 0.95),
            ],
        };
        let m = run(&[f]);
        // Recall 0.5 at precision 1, then 0.5 at 0.5; AP is the mean over
        // the recall points 0.11..1 of max(0, precision - 0.1), over 0.9:
        // precision 1 at recall 0..0.49, 0.5 at recall 0.50 (numpy's interp
        // takes the last of equal recalls), 0 beyond.
        let ap = m.label_aps["car"]["2.0"];
        let expected = (39.0 * 0.9 + 0.4) / 90.0 / 0.9;
        assert!((ap - expected).abs() < 1e-12, "{ap} vs {expected}");
    }

    #[test]
    fn yaw_difference_and_interp_follow_the_devkit() {
        assert!((yaw_diff(0.1, -0.1, 2.0 * std::f64::consts::PI) - 0.2).abs() < 1e-12);
        assert!(
            (yaw_diff(3.0, -3.0, 2.0 * std::f64::consts::PI) - (2.0 * std::f64::consts::PI - 6.0))
                .abs()
                < 1e-12
        );
        // A barrier seen backwards has no orientation error.
        assert!(yaw_diff(1.0, 1.0 + std::f64::consts::PI, std::f64::consts::PI) < 1e-12);
        let xp = [0.0, 0.5, 0.5, 1.0];
        let fp = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(interp(0.5, &xp, &fp, 1.0, 0.0), 3.0);
        assert_eq!(interp(0.25, &xp, &fp, 1.0, 0.0), 1.5);
        assert_eq!(interp(1.5, &xp, &fp, 1.0, 0.0), 0.0);
        assert_eq!(cummean(&[f64::NAN, f64::NAN]), vec![1.0, 1.0]);
        assert_eq!(cummean(&[f64::NAN, 2.0, 4.0]), vec![0.0, 2.0, 3.0]);
    }
}
