//! Waymo's camera-only detection metrics, LET-3D-AP, LET-3D-APL and
//! LET-3D-APH (Hung et al., "LET-3D-AP: Longitudinal Error Tolerant 3D
//! Average Precision for Camera-Only 3D Detection", 2022), on KITTI-format
//! frames, as waymo-open-dataset computes them (waymo-research/
//! waymo-open-dataset at 99a4cb3, `src/waymo_open_dataset/metrics/`:
//! `iou.cc` `ComputeLongitudinalAffinity`, `AlignedPredictionBox`,
//! `ComputeLetIoU`; `matcher.cc` the LET `Matcher::Create` and
//! `HungarianMatcher::Match`; `detection_metrics.cc`
//! `ComputeDetectionMeasurementFromMatchingResult`, `ToDetectionMetrics`;
//! `metrics_utils.cc` `ComputeHeadingAccuracy`, `ComputeMeanAveragePrecision`,
//! `BuildSubsets`; `breakdown_generator.cc` the OBJECT_TYPE and RANGE
//! breakdowns; the camera-only challenge's configuration in
//! `tools/compute_detection_let_metrics_main.cc` `GetConfig`). Pure: frames
//! in, figures out.
//!
//! The challenge's configuration, kept: Hungarian matching on the LET-IoU
//! times the longitudinal affinity (quantized to 1e-6), IoU thresholds 0.5
//! (vehicle) and 0.3 (pedestrian, cyclist) on 3D boxes, 101 score cutoffs
//! 0, 0.01, .., 0.99, 1, range-aligned predictions, a longitudinal
//! tolerance of 10 % of the range and at least 0.5 m, recall steps of 0.05.
//! Changed for KITTI-format files: the sensor is the camera at the origin
//! (the challenge's is the front camera at (1.43, 0, 2.18) m in the vehicle
//! frame; these boxes are already relative to the camera), and the breakdowns
//! are OBJECT_TYPE and RANGE ([0, 30), [30, 50), [50, inf) m from the
//! camera) at LEVEL_1 and LEVEL_2 (the challenge reports LEVEL_2; there is
//! one camera, so no CAMERA breakdown). The official code keeps IoUs,
//! affinities, sums and precisions in single precision: so does this one,
//! so that the figures agree to the last digits.

use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

use crate::eval::overlap::{footprint_intersection, Solid};
use crate::geometry::Box3d;
use crate::kitti::ObjectClass;

/// The object types the camera-only challenge evaluates (Waymo's TYPE_SIGN
/// is not a camera target).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum WaymoType {
    Vehicle,
    Pedestrian,
    Cyclist,
}

impl WaymoType {
    pub const ALL: [WaymoType; 3] = [
        WaymoType::Vehicle,
        WaymoType::Pedestrian,
        WaymoType::Cyclist,
    ];

    /// The name in Waymo's breakdown names (`Label::Type_Name`).
    pub fn name(self) -> &'static str {
        match self {
            WaymoType::Vehicle => "TYPE_VEHICLE",
            WaymoType::Pedestrian => "TYPE_PEDESTRIAN",
            WaymoType::Cyclist => "TYPE_CYCLIST",
        }
    }

    /// `GetConfig`'s IoU thresholds.
    pub fn iou_threshold(self) -> f32 {
        match self {
            WaymoType::Vehicle => 0.5,
            WaymoType::Pedestrian | WaymoType::Cyclist => 0.3,
        }
    }

    /// The type of a class by its name, case-insensitively: Car (or
    /// Vehicle), Pedestrian, Cyclist; other classes are not evaluated.
    pub fn of_class(class: ObjectClass) -> Option<WaymoType> {
        match class.name().to_ascii_lowercase().as_str() {
            "car" | "vehicle" => Some(WaymoType::Vehicle),
            "pedestrian" => Some(WaymoType::Pedestrian),
            "cyclist" => Some(WaymoType::Cyclist),
            _ => None,
        }
    }
}

/// Waymo's detection difficulty of a ground-truth object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    L1,
    L2,
}

impl Level {
    pub const ALL: [Level; 2] = [Level::L1, Level::L2];

    pub fn name(self) -> &'static str {
        match self {
            Level::L1 => "LEVEL_1",
            Level::L2 => "LEVEL_2",
        }
    }

    /// The challenge's rule from the lidar points in the box
    /// (`compute_detection_let_metrics_main.cc`): none, the object is not
    /// a target (`None`); at most 5, LEVEL_2; more, LEVEL_1.
    pub fn of_lidar_points(points: f64) -> Option<Level> {
        const LEVEL_2_MAX_POINTS: f64 = 5.0;
        if points <= 0.0 {
            None
        } else if points <= LEVEL_2_MAX_POINTS {
            Some(Level::L2)
        } else {
            Some(Level::L1)
        }
    }
}

/// `GetConfig`'s LET settings.
pub const LONGITUDINAL_TOLERANCE_PERCENTAGE: f64 = 0.1;
pub const MIN_LONGITUDINAL_TOLERANCE_M: f64 = 0.5;
/// The proto's default `desired_recall_delta`.
pub const RECALL_DELTA: f32 = 0.05;
/// `BreakdownGeneratorRange`'s edges, metres from the sensor.
pub const RANGE_EDGES: [f64; 2] = [30.0, 50.0];
pub const RANGE_NAMES: [&str; 3] = ["[0, 30)", "[30, 50)", "[50, +inf)"];
/// Score cutoffs 0, 0.01, .., 0.99 and 1.
const NUM_CUTOFFS: usize = 101;
/// iou.cc's constants.
const EPSILON: f64 = 1e-6;
const MIN_BOX_DIM: f64 = 1e-2;
const MAX_BOX_DIM: f64 = 1e6;
/// matcher.h `kMaxIoU`: matching weights are `round(weight * 1e6)`.
const WEIGHT_SCALE: f32 = 1e6;

/// An object as the metric sees it, in the camera frame (x right, y down,
/// z forward). The camera-to-vehicle map (x, y, z) -> (z, -x, -y) is a
/// rotation, so every quantity the metric takes (ranges, dot products,
/// footprint overlaps, heading differences) is the same in either frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LetObject {
    pub kind: WaymoType,
    /// The box centre: KITTI's bottom centre raised by h/2.
    pub centre: [f64; 3],
    pub h: f64,
    pub w: f64,
    pub l: f64,
    /// KITTI's rotation_y; Waymo's heading is `-ry - pi/2`.
    pub ry: f64,
    /// Predictions' confidence (Waymo keeps scores in single precision).
    pub score: f32,
    /// Ground truth's difficulty (predictions: unused).
    pub level: Level,
}

impl LetObject {
    /// An object of a KITTI box (bottom centre).
    pub fn of_box(kind: WaymoType, b: &Box3d, score: f64, level: Level) -> LetObject {
        LetObject {
            kind,
            centre: [b.x, b.y - b.h / 2.0, b.z],
            h: b.h,
            w: b.w,
            l: b.l,
            ry: b.ry,
            score: score as f32,
            level,
        }
    }

    fn range(&self) -> f64 {
        norm(self.centre)
    }

    /// `BreakdownGeneratorRange::Shard`'s bucket.
    fn range_bucket(&self) -> usize {
        let r = self.range();
        if r < RANGE_EDGES[0] {
            0
        } else if r < RANGE_EDGES[1] {
            1
        } else {
            2
        }
    }

    fn heading(&self) -> f64 {
        -self.ry - std::f64::consts::FRAC_PI_2
    }

    fn solid_at(&self, centre: [f64; 3]) -> Solid {
        Solid::new(&Box3d {
            h: self.h,
            w: self.w,
            l: self.l,
            x: centre[0],
            y: centre[1] + self.h / 2.0,
            z: centre[2],
            ry: self.ry,
        })
    }
}

/// One frame's objects.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LetFrame {
    pub ground_truth: Vec<LetObject>,
    pub detections: Vec<LetObject>,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// `ComputeLongitudinalAffinity`: 1 minus the error along the line of
/// sight over the tolerance, clamped to [0, 1].
pub fn longitudinal_affinity(pred: &LetObject, gt: &LetObject) -> f32 {
    let gt_range = norm(gt.centre).max(EPSILON);
    let pd_range = norm(pred.centre).max(EPSILON);
    let cos = dot(pred.centre, gt.centre) / gt_range / pd_range;
    // The official code keeps the tolerance in single precision.
    let tolerance = (LONGITUDINAL_TOLERANCE_PERCENTAGE * gt_range).max(MIN_LONGITUDINAL_TOLERANCE_M)
        as f32 as f64;
    let range_error = ((pd_range * cos - gt_range) / tolerance).abs();
    (1.0 - range_error).clamp(0.0, 1.0) as f32
}

/// `AlignedPredictionBox` (TYPE_RANGE_ALIGNED): the prediction's centre
/// moved along its line of sight to the point nearest the ground truth's
/// centre.
pub fn aligned_centre(pred: &LetObject, gt: &LetObject) -> [f64; 3] {
    let m = dot(gt.centre, pred.centre) / dot(pred.centre, pred.centre).max(EPSILON);
    pred.centre.map(|c| c * m)
}

/// `ComputeLetIoU` on 3D boxes: the 3D IoU of the aligned prediction and
/// the ground truth, with iou.cc's guards on tiny and huge boxes.
pub fn let_iou(pred: &LetObject, gt: &LetObject) -> f32 {
    let dims = [pred.l, pred.w, pred.h, gt.l, gt.w, gt.h];
    if dims.iter().any(|&d| d >= MAX_BOX_DIM) || dims.iter().any(|&d| d <= MIN_BOX_DIM) {
        return 0.0;
    }
    let p = pred.solid_at(aligned_centre(pred, gt));
    let g = gt.solid_at(gt.centre);
    // Closed vertical ranges (y down: top = y - h, bottom = y).
    let (lo, hi) = (p.y_top.max(g.y_top), p.y_bottom.min(g.y_bottom));
    if lo > hi {
        return 0.0;
    }
    let inter = footprint_intersection(&p, &g) * (hi - lo);
    let union = p.volume + g.volume - inter;
    if union <= EPSILON {
        return 0.0;
    }
    (inter / union).clamp(0.0, 1.0) as f32
}

/// metrics_utils.cc `WrapToRange(-pi, pi, a)`.
fn normalize_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let (x, y) = (a + PI, 2.0 * PI);
    let modulo = x - (x * (1.0 / y)).trunc() * y;
    let shifted = y + modulo;
    let positive = if modulo >= 0.0 {
        modulo
    } else if shifted >= y {
        0.0
    } else {
        shifted
    };
    positive - PI
}

/// `ComputeHeadingAccuracy`: 1 - |heading error| / pi.
pub fn heading_accuracy(pred: &LetObject, gt: &LetObject) -> f32 {
    use std::f64::consts::PI;
    let pd = normalize_angle(pred.heading()) as f32;
    let g = normalize_angle(gt.heading()) as f32;
    let mut diff = (pd - g).abs() as f64;
    if diff > PI {
        diff = 2.0 * PI - diff;
    }
    (1.0 - diff / PI).clamp(0.0, 1.0) as f32
}

/// A maximum-weight assignment of a square matrix (`n` x `n`, row-major,
/// rows predictions): the column of each row. Waymo's matcher uses the
/// Hungarian method; any maximum-weight assignment gives the same figures
/// unless two assignments tie.
fn max_weight_assignment(n: usize, weight: &[i64]) -> Vec<usize> {
    // Shortest augmenting paths with potentials on costs -weight
    // (1-based, column 0 a sentinel).
    let cost = |i: usize, j: usize| -weight[(i - 1) * n + (j - 1)];
    let mut u = vec![0i64; n + 1];
    let mut v = vec![0i64; n + 1];
    let mut row_of = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        row_of[0] = i;
        let mut j0 = 0;
        let mut min_to = vec![i64::MAX; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = row_of[j0];
            let mut delta = i64::MAX;
            let mut j1 = 0;
            for j in 1..=n {
                if !used[j] {
                    let reduced = cost(i0, j) - u[i0] - v[j];
                    if reduced < min_to[j] {
                        min_to[j] = reduced;
                        way[j] = j0;
                    }
                    if min_to[j] < delta {
                        delta = min_to[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[row_of[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_to[j] -= delta;
                }
            }
            j0 = j1;
            if row_of[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            row_of[j0] = row_of[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut col_of = vec![0usize; n];
    for j in 1..=n {
        if row_of[j] > 0 {
            col_of[row_of[j] - 1] = j - 1;
        }
    }
    col_of
}

/// The pair tables of one frame and type: predictions x ground truth.
struct Pairs {
    n_gt: usize,
    iou: Vec<f32>,
    affinity: Vec<f32>,
}

impl Pairs {
    fn new(preds: &[&LetObject], gts: &[&LetObject]) -> Pairs {
        let mut iou = Vec::with_capacity(preds.len() * gts.len());
        let mut affinity = Vec::with_capacity(preds.len() * gts.len());
        for p in preds {
            for g in gts {
                iou.push(let_iou(p, g));
                affinity.push(longitudinal_affinity(p, g));
            }
        }
        Pairs {
            n_gt: gts.len(),
            iou,
            affinity,
        }
    }

    /// The LET matcher's `CanMatch`: some longitudinal affinity and the
    /// type's IoU.
    fn can_match(&self, p: usize, g: usize, threshold: f32) -> bool {
        let k = p * self.n_gt + g;
        self.affinity[k] != 0.0 && self.iou[k] >= threshold
    }

    /// The LET matcher's weight: IoU times affinity, quantized.
    fn weight(&self, p: usize, g: usize) -> i64 {
        let k = p * self.n_gt + g;
        (self.iou[k] * self.affinity[k] * WEIGHT_SCALE).round() as i64
    }
}

/// `HungarianMatcher::Match` on subsets (indices into the frame's
/// predictions and ground truth of one type): each prediction's ground
/// truth (a position in `gts`), if matched.
fn hungarian_match(
    pairs: &Pairs,
    preds: &[usize],
    gts: &[usize],
    threshold: f32,
) -> Vec<Option<usize>> {
    if preds.is_empty() || gts.is_empty() {
        return vec![None; preds.len()];
    }
    let n = preds.len().max(gts.len());
    let mut weight = vec![0i64; n * n];
    for (i, &p) in preds.iter().enumerate() {
        for (j, &g) in gts.iter().enumerate() {
            if pairs.can_match(p, g, threshold) {
                weight[i * n + j] = pairs.weight(p, g);
            }
        }
    }
    let col_of = max_weight_assignment(n, &weight);
    preds
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let j = col_of[i];
            // An assignment to a padding column, or to a pair that cannot
            // match (all weights 0), is no match.
            (j < gts.len() && pairs.can_match(p, gts[j], threshold)).then_some(j)
        })
        .collect()
}

/// A `DetectionMeasurement`'s counts and sums.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Measurement {
    tps: u64,
    fps: u64,
    fns: u64,
    /// Sums over frames of each frame's single-precision sum.
    sum_ha: f64,
    sum_la: f64,
}

impl Measurement {
    fn add(&mut self, o: &Measurement) {
        self.tps += o.tps;
        self.fps += o.fps;
        self.fns += o.fns;
        self.sum_ha += o.sum_ha;
        self.sum_la += o.sum_la;
    }
}

/// Shards: per type, the whole type (OBJECT_TYPE) then its three range
/// buckets (RANGE).
const SHARDS_PER_TYPE: usize = 4;
const NUM_SHARDS: usize = 3 * SHARDS_PER_TYPE;

/// measurements[shard][level][cutoff].
type Table = Vec<[[Measurement; NUM_CUTOFFS]; 2]>;

fn empty_table() -> Table {
    vec![[[Measurement::default(); NUM_CUTOFFS]; 2]; NUM_SHARDS]
}

fn cutoffs() -> [f32; NUM_CUTOFFS] {
    std::array::from_fn(|i| {
        if i + 1 == NUM_CUTOFFS {
            1.0
        } else {
            (i as f64 * 0.01) as f32
        }
    })
}

/// One frame's measurements added into `table`.
fn measure_frame(frame: &LetFrame, table: &mut Table) {
    let cutoffs = cutoffs();
    for (t, kind) in WaymoType::ALL.into_iter().enumerate() {
        let gts: Vec<&LetObject> = frame
            .ground_truth
            .iter()
            .filter(|o| o.kind == kind)
            .collect();
        let preds: Vec<&LetObject> = frame.detections.iter().filter(|o| o.kind == kind).collect();
        if gts.is_empty() && preds.is_empty() {
            continue;
        }
        let pairs = Pairs::new(&preds, &gts);
        let threshold = kind.iou_threshold();
        for s in 0..SHARDS_PER_TYPE {
            // Shard 0: the whole type; 1..=3: range bucket s - 1, of the
            // ground truth's and the predictions' own centres alike.
            let in_shard = |o: &LetObject| s == 0 || o.range_bucket() == s - 1;
            let gt_sub: Vec<usize> = (0..gts.len()).filter(|&j| in_shard(gts[j])).collect();
            let pred_sub: Vec<usize> = (0..preds.len()).filter(|&i| in_shard(preds[i])).collect();
            let mut last: Option<(usize, [Measurement; 2])> = None;
            for (c, &cutoff) in cutoffs.iter().enumerate() {
                let kept: Vec<usize> = pred_sub
                    .iter()
                    .copied()
                    .filter(|&i| preds[i].score >= cutoff)
                    .collect();
                // Subsets only shrink as the cutoff rises: the same size is
                // the same subset, and the same matching.
                let m = match last {
                    Some((n, m)) if n == kept.len() => m,
                    _ => {
                        let matches = hungarian_match(&pairs, &kept, &gt_sub, threshold);
                        let m = Level::ALL.map(|level| {
                            measurement(&pairs, &preds, &gts, &kept, &gt_sub, &matches, level)
                        });
                        last = Some((kept.len(), m));
                        m
                    }
                };
                for (l, ml) in m.iter().enumerate() {
                    table[t * SHARDS_PER_TYPE + s][l][c].add(ml);
                }
            }
        }
    }
}

/// `ComputeDetectionMeasurementFromMatchingResult` for one level.
fn measurement(
    pairs: &Pairs,
    preds: &[&LetObject],
    gts: &[&LetObject],
    kept: &[usize],
    gt_sub: &[usize],
    matches: &[Option<usize>],
    level: Level,
) -> Measurement {
    let mut m = Measurement::default();
    let (mut sum_ha, mut sum_la) = (0f32, 0f32);
    let mut matched = vec![false; gt_sub.len()];
    for (&p, matched_to) in kept.iter().zip(matches) {
        match matched_to {
            Some(j) => {
                let g = gt_sub[*j];
                matched[*j] = true;
                sum_ha += heading_accuracy(preds[p], gts[g]);
                sum_la += pairs.affinity[p * pairs.n_gt + g];
                m.tps += 1;
            }
            None => m.fps += 1,
        }
    }
    m.fns = gt_sub
        .iter()
        .zip(&matched)
        .filter(|(&g, &hit)| !hit && gts[g].level <= level)
        .count() as u64;
    m.sum_ha = sum_ha as f64;
    m.sum_la = sum_la as f64;
    m
}

/// `ComputeMeanAveragePrecision`, in single precision as written.
fn mean_average_precision(precisions: &[f32], recalls: &[f32], delta: f32) -> f32 {
    if precisions.is_empty() {
        return 0.0;
    }
    // Recalls are non-negative, so their bit patterns sort as they do.
    let mut best: BTreeMap<u32, f32> = BTreeMap::new();
    best.insert(0f32.to_bits(), 1.0);
    for (&p, &r) in precisions.iter().zip(recalls) {
        let e = best.entry(r.to_bits()).or_insert(0.0);
        *e = e.max(p);
    }
    const ERROR: f32 = 1e-6;
    let mut curve: Vec<(f32, f32)> = Vec::new();
    let mut last_recall = 0f32;
    let mut max_precision = 0f32;
    for (&bits, &p) in best.iter().rev() {
        let r = f32::from_bits(bits);
        while last_recall - r > delta + ERROR {
            last_recall -= delta;
            curve.push((max_precision, last_recall));
        }
        max_precision = max_precision.max(p);
        curve.push((max_precision, r));
        last_recall = r;
    }
    // The (recall 0, precision 1) entry is made up: it takes the
    // precision of the lowest real recall.
    let n = curve.len();
    if n >= 2 {
        curve[n - 1].0 = curve[n - 2].0;
    }
    let mut ap = 0f32;
    for w in curve.windows(2) {
        ap = (ap as f64 + 0.5 * (w[0].1 - w[1].1) as f64 * (w[0].0 + w[1].0) as f64) as f32;
    }
    ap
}

/// One breakdown's figures, as fractions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LetAp {
    pub let_map: f64,
    /// Longitudinal-affinity weighted (the challenge's ranking figure).
    pub let_mapl: f64,
    /// Heading-accuracy weighted.
    pub let_maph: f64,
}

/// `ToDetectionMetrics` of one breakdown's measurements.
fn to_metrics(ms: &[Measurement; NUM_CUTOFFS]) -> LetAp {
    let mut p = Vec::with_capacity(NUM_CUTOFFS);
    let mut p_ha = Vec::with_capacity(NUM_CUTOFFS);
    let mut p_la = Vec::with_capacity(NUM_CUTOFFS);
    let mut recall = Vec::with_capacity(NUM_CUTOFFS);
    for m in ms {
        let tp_fp = (m.tps + m.fps) as f32;
        let (mut a, mut b, mut c) = if m.tps + m.fps == 0 {
            (0.0, 0.0, 0.0)
        } else {
            (
                m.tps as f32 / tp_fp,
                m.sum_ha as f32 / tp_fp,
                m.sum_la as f32 / tp_fp,
            )
        };
        let r = if m.tps + m.fns == 0 {
            0.0
        } else {
            m.tps as f32 / (m.tps + m.fns) as f32
        };
        if r == 0.0 {
            (a, b, c) = (1.0, 1.0, 1.0);
        }
        p.push(a);
        p_ha.push(b);
        p_la.push(c);
        recall.push(r);
    }
    LetAp {
        let_map: mean_average_precision(&p, &recall, RECALL_DELTA) as f64,
        let_mapl: mean_average_precision(&p_la, &recall, RECALL_DELTA) as f64,
        let_maph: mean_average_precision(&p_ha, &recall, RECALL_DELTA) as f64,
    }
}

/// The metric's figures: each breakdown under Waymo's name (e.g.
/// `OBJECT_TYPE_TYPE_VEHICLE_LEVEL_2`, `RANGE_TYPE_VEHICLE_[0, 30)_LEVEL_2`),
/// and the mean of the three types per level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LetMetrics {
    pub breakdowns: BTreeMap<String, LetAp>,
    /// Mean over vehicle, pedestrian and cyclist of OBJECT_TYPE, by level.
    pub mean: BTreeMap<String, LetAp>,
    /// Where ranges and lines of sight start.
    pub sensor: &'static str,
    /// How ground truth got its level.
    pub levels_from: String,
    /// Detections scored below 0 or above 1, and all detections: the
    /// cutoffs span [0, 1], so a detector scoring in logits has most of
    /// its detections in the last cutoff (as in the official code).
    pub scores_outside_0_1: usize,
    pub detections: usize,
}

/// The breakdown names in Waymo's order (`GetBreakdownNamesFromConfig`):
/// OBJECT_TYPE by type then level, then RANGE by type, bucket and level.
pub fn breakdown_names() -> Vec<(usize, Level, String)> {
    let mut names = Vec::new();
    for (t, kind) in WaymoType::ALL.into_iter().enumerate() {
        for level in Level::ALL {
            names.push((
                t * SHARDS_PER_TYPE,
                level,
                format!("OBJECT_TYPE_{}_{}", kind.name(), level.name()),
            ));
        }
    }
    for (t, kind) in WaymoType::ALL.into_iter().enumerate() {
        for (b, range) in RANGE_NAMES.iter().enumerate() {
            for level in Level::ALL {
                names.push((
                    t * SHARDS_PER_TYPE + 1 + b,
                    level,
                    format!("RANGE_{}_{range}_{}", kind.name(), level.name()),
                ));
            }
        }
    }
    names
}

/// Waymo's LET metrics of `frames`; `levels_from` says how the ground
/// truth's levels were set (reported as is).
pub fn evaluate(frames: &[LetFrame], levels_from: &str) -> LetMetrics {
    // Frames in fixed chunks, each summed in order, then the chunks in
    // order: the same figures on every run and thread count.
    const CHUNK: usize = 64;
    let partial: Vec<Table> = frames
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut table = empty_table();
            for f in chunk {
                measure_frame(f, &mut table);
            }
            table
        })
        .collect();
    let mut table = empty_table();
    for part in &partial {
        for (shard, levels) in table.iter_mut().zip(part) {
            for (a, b) in shard.iter_mut().zip(levels) {
                for (x, y) in a.iter_mut().zip(b) {
                    x.add(y);
                }
            }
        }
    }
    let mut breakdowns = BTreeMap::new();
    for (shard, level, name) in breakdown_names() {
        let l = Level::ALL
            .iter()
            .position(|&x| x == level)
            .expect("a level");
        breakdowns.insert(name, to_metrics(&table[shard][l]));
    }
    let mut mean = BTreeMap::new();
    for level in Level::ALL {
        let per_type: Vec<LetAp> = WaymoType::ALL
            .iter()
            .map(|k| breakdowns[&format!("OBJECT_TYPE_{}_{}", k.name(), level.name())])
            .collect();
        let avg =
            |f: &dyn Fn(&LetAp) -> f64| per_type.iter().map(f).sum::<f64>() / per_type.len() as f64;
        mean.insert(
            level.name().to_string(),
            LetAp {
                let_map: avg(&|a| a.let_map),
                let_mapl: avg(&|a| a.let_mapl),
                let_maph: avg(&|a| a.let_maph),
            },
        );
    }
    let scores = frames.iter().flat_map(|f| &f.detections).map(|d| d.score);
    LetMetrics {
        breakdowns,
        mean,
        sensor: "the camera, at the origin of the KITTI-format boxes",
        levels_from: levels_from.to_string(),
        scores_outside_0_1: scores.clone().filter(|s| !(0.0..=1.0).contains(s)).count(),
        detections: scores.count(),
    }
}

/// The figures as `compute_detection_let_metrics_main` prints them, one
/// breakdown a line, then the means.
pub fn render(m: &LetMetrics) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    for (_, _, name) in breakdown_names() {
        let a = &m.breakdowns[&name];
        let _ = writeln!(
            s,
            "{name}: [LET-mAPL {:.4}] [LET-mAP {:.4}] [LET-mAPH {:.4}]",
            a.let_mapl, a.let_map, a.let_maph
        );
    }
    for (level, a) in &m.mean {
        let _ = writeln!(
            s,
            "mean of the 3 types, {level}: [LET-mAPL {:.4}] [LET-mAP {:.4}] [LET-mAPH {:.4}]",
            a.let_mapl, a.let_map, a.let_maph
        );
    }
    let _ = writeln!(
        s,
        "(sensor: {}; ground-truth levels: {})",
        m.sensor, m.levels_from
    );
    if m.scores_outside_0_1 > 0 {
        let _ = writeln!(
            s,
            "note: {} of {} detection scores are outside [0, 1]: the score cutoffs are 0, 0.01, ..., 1, so every score of 1 or more falls in the last one",
            m.scores_outside_0_1, m.detections
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(kind: WaymoType, x: f64, z: f64, score: f32) -> LetObject {
        LetObject {
            kind,
            centre: [x, 0.8, z],
            h: 1.6,
            w: 1.8,
            l: 4.0,
            ry: 0.3,
            score,
            level: Level::L1,
        }
    }

    /// The official code's single-precision trapezoid sum gives
    /// 1.0000001 for a perfect curve, and so does this one.
    fn assert_near(got: impl Into<f64>, want: f64) {
        let got = got.into();
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    fn one(gt: Vec<LetObject>, det: Vec<LetObject>) -> LetMetrics {
        evaluate(
            &[LetFrame {
                ground_truth: gt,
                detections: det,
            }],
            "test",
        )
    }

    fn vehicle(m: &LetMetrics, level: &str) -> LetAp {
        m.breakdowns[&format!("OBJECT_TYPE_TYPE_VEHICLE_{level}")]
    }

    #[test]
    fn labels_as_predictions_give_one() {
        let g = obj(WaymoType::Vehicle, 2.0, 20.0, 0.0);
        let m = one(vec![g], vec![LetObject { score: 0.9, ..g }]);
        let a = vehicle(&m, "LEVEL_2");
        for v in [a.let_map, a.let_mapl, a.let_maph] {
            assert_near(v, 1.0);
        }
        // The object is 20.1 m away: only the first range bucket has it.
        let near = m.breakdowns["RANGE_TYPE_VEHICLE_[0, 30)_LEVEL_2"];
        assert_near(near.let_map, 1.0);
        assert_eq!(
            m.breakdowns["RANGE_TYPE_VEHICLE_[30, 50)_LEVEL_2"].let_map,
            0.0
        );
    }

    #[test]
    fn a_depth_error_is_tolerated_by_ap_and_weighted_by_apl() {
        // 20 m away, 1 m too far along the line of sight: LET-IoU 1 after
        // alignment, affinity 1 - 1 / max(0.1 * 20, 0.5) = 0.5.
        let g = obj(WaymoType::Vehicle, 0.0, 20.0, 0.0);
        let gt_range = norm(g.centre);
        let scale = (gt_range + 1.0) / gt_range;
        let p = LetObject {
            centre: g.centre.map(|c| c * scale),
            score: 0.9,
            ..g
        };
        assert!((let_iou(&p, &g) - 1.0).abs() < 1e-6);
        let expected = 1.0 - 1.0 / (0.1 * gt_range);
        assert!((longitudinal_affinity(&p, &g) as f64 - expected).abs() < 1e-6);
        let a = vehicle(&one(vec![g], vec![p]), "LEVEL_2");
        assert_near(a.let_map, 1.0);
        // Precision at every recall up to 1 is the mean affinity.
        assert!((a.let_mapl - expected).abs() < 1e-6, "{a:?}");
    }

    #[test]
    fn scores_outside_the_cutoffs_are_counted_and_said() {
        let g = obj(WaymoType::Vehicle, 2.0, 20.0, 0.0);
        let m = one(
            vec![g],
            vec![LetObject { score: 7.5, ..g }, LetObject { score: 0.5, ..g }],
        );
        assert_eq!((m.scores_outside_0_1, m.detections), (1, 2));
        assert!(render(&m).contains("1 of 2 detection scores are outside [0, 1]"));
        let m = one(vec![g], vec![LetObject { score: 1.0, ..g }]);
        assert_eq!(m.scores_outside_0_1, 0);
        assert!(!render(&m).contains("note:"));
    }

    #[test]
    fn a_far_depth_error_beyond_the_tolerance_is_a_miss() {
        let g = obj(WaymoType::Vehicle, 0.0, 20.0, 0.0);
        let p = LetObject {
            centre: g.centre.map(|c| c * 1.2),
            score: 0.9,
            ..g
        };
        assert_eq!(longitudinal_affinity(&p, &g), 0.0);
        assert_eq!(vehicle(&one(vec![g], vec![p]), "LEVEL_2").let_map, 0.0);
    }

    #[test]
    fn heading_error_weights_aph_by_one_minus_error_over_pi() {
        let g = obj(WaymoType::Vehicle, 2.0, 20.0, 0.0);
        let p = LetObject {
            ry: g.ry + 0.1,
            score: 0.9,
            ..g
        };
        let ha = heading_accuracy(&p, &g) as f64;
        assert!((ha - (1.0 - 0.1 / std::f64::consts::PI)).abs() < 1e-6);
        let a = vehicle(&one(vec![g], vec![p]), "LEVEL_2");
        assert_near(a.let_map, 1.0);
        assert!((a.let_maph - ha).abs() < 1e-6);
        // A box turned by pi overlaps fully but has heading accuracy 0.
        let flipped = LetObject {
            ry: g.ry + std::f64::consts::PI,
            score: 0.9,
            ..g
        };
        assert!(heading_accuracy(&flipped, &g) < 1e-6);
    }

    #[test]
    fn a_miss_halves_recall_and_a_duplicate_is_a_false_positive() {
        let a = obj(WaymoType::Vehicle, -3.0, 15.0, 0.0);
        let b = obj(WaymoType::Vehicle, 4.0, 25.0, 0.0);
        // Only `a` found: recall 0.5 at precision 1, so AP 0.5.
        let m = one(vec![a, b], vec![LetObject { score: 0.8, ..a }]);
        assert!((vehicle(&m, "LEVEL_2").let_map - 0.5).abs() < 1e-6);
        // `a` twice, the copy with the lower score: at cutoffs above the
        // copy's score precision 1, recall 1; below, precision 1/2.
        let m = one(
            vec![a],
            vec![LetObject { score: 0.8, ..a }, LetObject { score: 0.3, ..a }],
        );
        assert_near(vehicle(&m, "LEVEL_2").let_map, 1.0);
        // With the copy scored higher than the match nothing changes
        // either (the matcher keeps the best pair whatever the scores),
        // but a lone false positive above the true one halves precision.
        let fp = obj(WaymoType::Vehicle, 10.0, 40.0, 0.95);
        let m = one(vec![a], vec![LetObject { score: 0.8, ..a }, fp]);
        // Cutoffs <= 0.8: recall 1 at precision 1/2; above: recall 0.
        assert!((vehicle(&m, "LEVEL_2").let_map - 0.5).abs() < 1e-6);
    }

    #[test]
    fn level_2_ground_truth_is_not_missed_at_level_1() {
        let easy = obj(WaymoType::Vehicle, -3.0, 15.0, 0.0);
        let hard = LetObject {
            level: Level::L2,
            ..obj(WaymoType::Vehicle, 4.0, 25.0, 0.0)
        };
        let m = one(vec![easy, hard], vec![LetObject { score: 0.8, ..easy }]);
        assert_near(vehicle(&m, "LEVEL_1").let_map, 1.0);
        assert!((vehicle(&m, "LEVEL_2").let_map - 0.5).abs() < 1e-6);
        assert_eq!(Level::of_lidar_points(0.0), None);
        assert_eq!(Level::of_lidar_points(5.0), Some(Level::L2));
        assert_eq!(Level::of_lidar_points(6.0), Some(Level::L1));
    }

    #[test]
    fn types_and_thresholds_are_per_class() {
        let g = LetObject {
            h: 1.7,
            w: 0.6,
            l: 0.8,
            ry: 0.0,
            ..obj(WaymoType::Pedestrian, 1.0, 12.0, 0.0)
        };
        // Shifted 0.35 m sideways (across the line of sight, which LET
        // does not forgive): IoU about 0.45 * 0.6 / (0.96 - 0.27) = 0.39,
        // a match at pedestrians' 0.3, not at vehicles' 0.5.
        let p = LetObject {
            centre: [g.centre[0] + 0.35, g.centre[1], g.centre[2]],
            score: 0.9,
            ..g
        };
        let iou = let_iou(&p, &g) as f64;
        assert!(iou > 0.3 && iou < 0.5, "{iou}");
        let m = one(vec![g], vec![p]);
        assert_near(
            m.breakdowns["OBJECT_TYPE_TYPE_PEDESTRIAN_LEVEL_2"].let_map,
            1.0,
        );
        let as_vehicles = one(
            vec![LetObject {
                kind: WaymoType::Vehicle,
                ..g
            }],
            vec![LetObject {
                kind: WaymoType::Vehicle,
                ..p
            }],
        );
        assert_eq!(vehicle(&as_vehicles, "LEVEL_2").let_map, 0.0);
        // A cyclist prediction never matches a pedestrian.
        let m = one(
            vec![g],
            vec![LetObject {
                kind: WaymoType::Cyclist,
                ..p
            }],
        );
        assert_eq!(
            m.breakdowns["OBJECT_TYPE_TYPE_PEDESTRIAN_LEVEL_2"].let_map,
            0.0
        );
    }

    #[test]
    fn assignment_maximises_the_total_weight() {
        // Greedy on row 0 would take column 0 (9) and leave 1 + 0; the
        // best total is 8 + 7 = 15.
        let w = [9, 8, 7, 0];
        assert_eq!(max_weight_assignment(2, &w), vec![1, 0]);
        let w = [1, 2, 3, 2, 4, 6, 3, 6, 9];
        let cols = max_weight_assignment(3, &w);
        let total: i64 = cols.iter().enumerate().map(|(i, &j)| w[i * 3 + j]).sum();
        assert_eq!(total, 14);
    }

    #[test]
    fn average_precision_integrates_the_interpolated_curve() {
        // One point, recall 1 at precision 1: area 1.
        assert_near(mean_average_precision(&[1.0], &[1.0], 0.05), 1.0);
        // Recall 0.5 at precision 1, then recall 1 at precision 0.5.
        let ap = mean_average_precision(&[1.0, 0.5], &[0.5, 1.0], 0.05) as f64;
        // Descending recall: (0.5, 1.0), steps down to 0.55 at 0.5, (1, 0.5),
        // steps 0.45 .. 0.05 at 1, (1, 0) rewritten to 1.
        let expected = 0.45 * 0.5 + 0.05 * 0.75 + 0.5 * 1.0;
        assert!((ap - expected).abs() < 1e-5, "{ap} vs {expected}");
    }
}
