//! KITTI object-detection evaluation with the official devkit's semantics
//! (`evaluate_object.cpp`), written from its description, not its code.
//!
//! Pure: frames of ground truth and detections in, precision-recall curves
//! and average precisions out. Reading files is `commands::eval`'s job.
//!
//! - difficulty levels and their height filters: [`crate::kitti::difficulty`].
//! - [`overlap`]: 2D, bird's-eye-view and 3D overlaps.
//! - [`matching`]: the devkit's per-frame matching.
//! - [`curve`]: recall thresholds, interpolation, AP|R40 and AP|R11.
//! - [`bootstrap`]: frame-level bootstrap intervals, paired differences and
//!   the spread of several runs.
//! - [`matches`](mod@matches): the assignment object by object (`--matches`, `show
//!   --pred`).
//! - [`pairing`]: one-to-one greedy pairing of objects and detections
//!   (`depth-eval`, `--oracle`); [`oracle`]: the ground-truth
//!   substitution of `--oracle`.
//! - [`depth_metrics`]: SILog, absRel, sqRel and iRMSE of object depths;
//!   [`object_depths`]: the per-object depth rows of `kitti-train predict
//!   --depth-at-gt`; [`depth_eval`]: `depth-eval`'s configuration, pairing
//!   and figures per class and range, [`depth_report`]: their text, JSON,
//!   CSV and Parquet.
//!
//! How the work is organised for speed, without changing any result: the
//! overlaps of every frame are computed once and shared by all difficulties
//! and thresholds; the recall thresholds of one frame that leave the same
//! detections active are counted once; and the 54 evaluations (3 classes x
//! 3 difficulties x 3 overlap kinds x 2 IoU thresholds) run in parallel.

pub mod bootstrap;
pub mod config;
pub mod curve;
pub mod depth_eval;
pub mod depth_metrics;
pub mod depth_report;
pub mod files;
pub mod matches;
pub mod matching;
pub mod nuscenes;
pub mod object_depths;
pub mod oracle;
pub mod overlap;
pub mod pairing;
pub mod report;
pub mod rope3d;
pub mod run;
pub mod waymo_let;

use rayon::prelude::*;

use crate::geometry::{Box3d, Rect};
pub use crate::kitti::difficulty::Difficulty;
use crate::kitti::{Label, LabelFile, ObjectClass};
use crate::problem::LineProblem;
use curve::{
    first_reaching, interpolate, recall_thresholds, Counts, R11Source, RecallPoints, Sampling,
};
use matching::{count_at_threshold, true_positive_scores, FrameView};
use overlap::{
    bev_overlap_from, box3d_overlap_from, footprint_intersection, image_overlap, Normalise, Solid,
};

/// A ground-truth object (a label line).
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    pub class: ObjectClass,
    pub bbox: Rect,
    pub alpha: f64,
    pub truncation: f64,
    pub occlusion: i32,
    pub box3d: Box3d,
    /// Lidar points in the box, where the profile's 16th field holds them
    /// (Waymo's difficulty levels).
    pub lidar_points: Option<f64>,
}

impl GroundTruth {
    /// `None` for a line whose type is not a KITTI class.
    pub fn from_label(l: &Label) -> Option<GroundTruth> {
        if l.two_d_only {
            // No 3D box to match: 2D-only rows are for 2D uses.
            return None;
        }
        Some(GroundTruth {
            class: l.class?,
            bbox: l.bbox,
            alpha: l.alpha,
            truncation: l.truncated,
            occlusion: l.occluded,
            box3d: l.box3d(),
            lidar_points: l.lidar_points,
        })
    }
}

/// A detection (a result line).
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// `None`: a type that is not a KITTI class, which no class evaluates
    /// (it still counts for the detection-height rule, as in the devkit).
    pub class: Option<ObjectClass>,
    pub bbox: Rect,
    pub alpha: f64,
    pub box3d: Box3d,
    pub score: f64,
}

impl Detection {
    /// A label line used as a detection; a missing score reads as 0.
    pub fn from_label(l: &Label) -> Detection {
        Detection {
            class: l.class,
            bbox: l.bbox,
            alpha: l.alpha,
            box3d: l.box3d(),
            score: l.score.unwrap_or(0.0),
        }
    }
}

/// A result file's detections with their line numbers, and its problems.
/// Class names are read as the devkit reads them
/// ([`crate::kitti::results::devkit_class`]): `car` is a Car; any other
/// unknown type stays an error (a typo would silently score 0).
pub fn detections_of(f: &LabelFile) -> (Vec<Detection>, Vec<usize>, Vec<LineProblem>) {
    let (case_fixed, problems) = crate::kitti::results::fold_class_case(f);
    let mut detections = Vec::new();
    let mut lines = Vec::new();
    for (n, l) in f.objects() {
        let mut d = Detection::from_label(l);
        if let Some((_, c)) = case_fixed.iter().find(|(m, _)| *m == n) {
            d.class = Some(*c);
        }
        detections.push(d);
        lines.push(n);
    }
    (detections, lines, problems)
}

/// One frame: its ground truth and detections, in file order (the matching
/// is greedy, so the order matters as it does in the devkit).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    pub ground_truth: Vec<GroundTruth>,
    pub detections: Vec<Detection>,
}

/// A class the devkit evaluates, its neighbour class and its IoU thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassSpec {
    pub class: ObjectClass,
    /// Ground truth of this class is ignored rather than missed.
    pub neighbour: Option<ObjectClass>,
    /// The thresholds to evaluate at: by default the official one, then
    /// the loose one papers also report ([`ClassSpec::with_ious`] for a
    /// sweep).
    pub ious: Vec<f64>,
    /// The profile's difficulty levels (KITTI's: the devkit's limits).
    pub levels: crate::kitti::profile::DifficultyRule,
    /// The profile's class of regions to ignore (KITTI's DontCare).
    pub dont_care: Option<ObjectClass>,
}

impl ClassSpec {
    /// The KITTI profile's evaluation of `class` (Car 0.7 / 0.5, neighbour
    /// Van; Pedestrian 0.5 / 0.25, neighbour Person_sitting; Cyclist 0.5 /
    /// 0.25); `None` for other classes.
    pub fn of(class: ObjectClass) -> Option<ClassSpec> {
        ClassSpec::of_profile(crate::kitti::profile::DatasetProfile::kitti(), class)
    }

    /// The evaluation of `class` under `profile` (thresholds, neighbour),
    /// `None` for a class the profile does not evaluate.
    pub fn of_profile(
        profile: &crate::kitti::profile::DatasetProfile,
        class: ObjectClass,
    ) -> Option<ClassSpec> {
        profile
            .evaluated
            .iter()
            .find(|e| e.class == class)
            .map(|e| ClassSpec {
                class,
                neighbour: e.neighbour,
                ious: e.ious.to_vec(),
                levels: profile.difficulty,
                dont_care: profile.dont_care,
            })
    }

    /// The same class at other IoU thresholds (`--iou`), in the order given.
    pub fn with_ious(mut self, ious: &[f64]) -> ClassSpec {
        self.ious = ious.to_vec();
        self
    }
}

/// How a detection and an object are compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OverlapKind {
    Image,
    Bev,
    Box3d,
}

impl OverlapKind {
    pub const ALL: [OverlapKind; 3] = [OverlapKind::Image, OverlapKind::Bev, OverlapKind::Box3d];

    fn index(self) -> usize {
        self as usize
    }
}

/// A reported metric: the three overlaps and the orientation score, which
/// comes with the 2D matching.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Metric {
    TwoD,
    Bev,
    ThreeD,
    Aos,
}

impl Metric {
    pub const ALL: [Metric; 4] = [Metric::TwoD, Metric::Bev, Metric::ThreeD, Metric::Aos];

    /// The key in the JSON output.
    pub fn key(self) -> &'static str {
        match self {
            Metric::TwoD => "2d",
            Metric::Bev => "bev",
            Metric::ThreeD => "3d",
            Metric::Aos => "aos",
        }
    }

    /// The devkit's name for its result files (`car_detection_3d`, ...).
    pub fn devkit_suffix(self) -> &'static str {
        match self {
            Metric::TwoD => "detection",
            Metric::Bev => "detection_ground",
            Metric::ThreeD => "detection_3d",
            Metric::Aos => "orientation",
        }
    }

    pub fn overlap(self) -> OverlapKind {
        match self {
            Metric::TwoD | Metric::Aos => OverlapKind::Image,
            Metric::Bev => OverlapKind::Bev,
            Metric::ThreeD => OverlapKind::Box3d,
        }
    }
}

/// One precision-recall curve (one class, overlap, IoU, difficulty and
/// sampling).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub sampling: Sampling,
    /// Score thresholds, highest first; at most `sampling.points()`.
    pub thresholds: Vec<f64>,
    /// Totals at each threshold.
    pub counts: Vec<Counts>,
    /// Interpolated precision at the `points` recall steps.
    pub precision: Vec<f64>,
    /// Interpolated orientation similarity (2D overlap only, when every
    /// detection has a valid alpha).
    pub orientation: Option<Vec<f64>>,
}

impl Curve {
    /// The curve from its thresholds and the counts at each.
    pub fn new(
        sampling: Sampling,
        thresholds: Vec<f64>,
        counts: Vec<Counts>,
        orientation: bool,
    ) -> Curve {
        let points = sampling.points();
        let precision = interpolate(
            &counts.iter().map(Counts::precision).collect::<Vec<_>>(),
            points,
        );
        let orientation = orientation.then(|| {
            interpolate(
                &counts
                    .iter()
                    .map(Counts::orientation_similarity)
                    .collect::<Vec<_>>(),
                points,
            )
        });
        Curve {
            sampling,
            thresholds,
            counts,
            precision,
            orientation,
        }
    }

    /// The curve read off every threshold ([`RecallPoints::Exact`]):
    /// `thresholds` are all true-positive scores, highest first, with their
    /// `counts`. Step k keeps the first threshold that reaches recall
    /// k / (points - 1), with its counts; its interpolated precision is the
    /// best precision at that threshold or any lower one, which is the best
    /// precision at any recall of at least k / (points - 1).
    pub fn exact(
        sampling: Sampling,
        thresholds: &[f64],
        counts: &[Counts],
        n_objects: usize,
        orientation: bool,
    ) -> Curve {
        let points = sampling.points();
        let tp: Vec<u64> = counts.iter().map(|c| c.tp).collect();
        let steps = first_reaching(&tp, n_objects, points);
        let at_steps = |raw: Vec<f64>| {
            let best = interpolate(&raw, raw.len());
            let mut out = vec![0.0; points];
            for (k, &j) in steps.iter().enumerate() {
                out[k] = best[j];
            }
            out
        };
        let precision = at_steps(counts.iter().map(Counts::precision).collect());
        let orientation = orientation
            .then(|| at_steps(counts.iter().map(Counts::orientation_similarity).collect()));
        Curve {
            sampling,
            thresholds: steps.iter().map(|&j| thresholds[j]).collect(),
            counts: steps.iter().map(|&j| counts[j]).collect(),
            precision,
            orientation,
        }
    }

    /// An R11 curve made of steps 0, 4, ..., 40 of this R40 curve.
    pub fn every_fourth_step(&self) -> Curve {
        let fourth = |v: &[f64]| v.iter().step_by(4).copied().collect::<Vec<f64>>();
        Curve {
            sampling: Sampling::R11,
            thresholds: fourth(&self.thresholds),
            counts: self.counts.iter().step_by(4).copied().collect(),
            precision: fourth(&self.precision),
            orientation: self.orientation.as_deref().map(fourth),
        }
    }

    /// Average precision in percent.
    pub fn ap(&self) -> f64 {
        self.sampling.average(&self.precision)
    }

    /// Average orientation similarity in percent.
    pub fn aos(&self) -> Option<f64> {
        self.orientation.as_ref().map(|o| self.sampling.average(o))
    }
}

/// Curves of one class, overlap kind and IoU threshold, per difficulty
/// (easy, moderate, hard) and sampling (R40, R11).
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapResult {
    pub kind: OverlapKind,
    pub iou: f64,
    pub curves: [[Curve; 2]; 3],
}

/// Everything computed for one class.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassResult {
    pub spec: ClassSpec,
    /// Objects that count towards recall, per difficulty.
    pub n_objects: [usize; 3],
    /// Detections of the class over all frames.
    pub n_detections: usize,
    pub results: Vec<OverlapResult>,
}

impl ClassResult {
    /// The curve for a metric, IoU (0: official, 1: loose), difficulty and
    /// sampling.
    pub fn curve(
        &self,
        metric: Metric,
        iou_index: usize,
        d: Difficulty,
        s: Sampling,
    ) -> Option<&Curve> {
        let r = self
            .results
            .iter()
            .find(|r| r.kind == metric.overlap() && r.iou == self.spec.ious[iou_index])?;
        Some(&r.curves[d.index()][sampling_index(s)])
    }

    /// AP (or AOS for [`Metric::Aos`]) in percent; `None` for AOS when some
    /// detection has no valid alpha.
    pub fn ap(&self, metric: Metric, iou_index: usize, d: Difficulty, s: Sampling) -> Option<f64> {
        let c = self.curve(metric, iou_index, d, s)?;
        match metric {
            Metric::Aos => c.aos(),
            _ => Some(c.ap()),
        }
    }
}

fn sampling_index(s: Sampling) -> usize {
    match s {
        Sampling::R40 => 0,
        Sampling::R11 => 1,
    }
}

/// How the precision-recall curves are sampled, and which objects count.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Options {
    /// Where AP|R11 comes from (with [`RecallPoints::Devkit`] only).
    pub r11: R11Source,
    pub recall_points: RecallPoints,
    /// Evaluate one depth bin only (`None`: every depth).
    pub depth: Option<DepthRange>,
    /// Which rules make the difficulty levels.
    pub difficulty: DifficultyRules,
}

/// Which rules of the devkit's difficulty levels apply (`--difficulty`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DifficultyRules {
    /// Height, occlusion and truncation, as the devkit.
    #[default]
    Kitti,
    /// The minimum 2D height of each level only (for labels without
    /// occlusion and truncation, or with other scales of them).
    Height,
    /// No rule: one level with every object of the class and every
    /// detection; the three levels are then the same.
    None,
}

crate::value_names!(DifficultyRules {
    "kitti" => DifficultyRules::Kitti;
    "height" => DifficultyRules::Height;
    "none" => DifficultyRules::None;
});

/// A depth bin `(lo, hi]` of the label z (metres). A ground-truth object of
/// the evaluated class outside it is ignored exactly as one too hard for
/// the difficulty is (neither a miss, nor does a detection matched to it
/// become a false positive), the rule of DEVIANT's per-distance copies of
/// the devkit. With `filter_detections` (CLOCs' rule) detections whose z
/// is outside the bin are also left out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    pub lo: f64,
    pub hi: f64,
    pub filter_detections: bool,
}

impl DepthRange {
    pub fn contains(&self, z: f64) -> bool {
        z > self.lo && z <= self.hi
    }
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub frames: usize,
    pub options: Options,
    /// False when some detection has alpha = -10 (the devkit's "no
    /// orientation" value): AOS is then not computed, for any class.
    pub orientation_valid: bool,
    pub classes: Vec<ClassResult>,
}

/// The detection-height rule applies to detections of every class, so the
/// largest minimum height decides which other-class detections can matter.
const MAX_MIN_HEIGHT: Difficulty = Difficulty::Easy;

/// One frame's overlaps between the objects and detections that can take
/// part in any of the evaluated classes.
struct Prepared {
    /// Indices into the frame's ground truth, file order.
    gt: Vec<usize>,
    /// Indices into the frame's detections, file order.
    det: Vec<usize>,
    /// Per overlap kind, `gt.len() x det.len()` IoUs.
    overlap: [Vec<f64>; 3],
    /// Per overlap kind, `n_dontcare x det.len()` shares of the detection.
    dontcare: [Vec<f64>; 3],
    n_dontcare: usize,
}

fn prepare(frame: &Frame, specs: &[ClassSpec]) -> Prepared {
    let takes_part_gt =
        |c: ObjectClass| specs.iter().any(|s| s.class == c || s.neighbour == Some(c));
    let gt: Vec<usize> = (0..frame.ground_truth.len())
        .filter(|&i| takes_part_gt(frame.ground_truth[i].class))
        .collect();
    let det: Vec<usize> = (0..frame.detections.len())
        .filter(|&j| {
            let d = &frame.detections[j];
            d.class.is_some_and(|c| specs.iter().any(|s| s.class == c))
                || specs
                    .iter()
                    .any(|s| MAX_MIN_HEIGHT.detection_too_small_in(&s.levels, &d.bbox))
        })
        .collect();
    // Every spec of one evaluation comes from one profile.
    let dont_care = specs.first().and_then(|s| s.dont_care);
    let dontcare: Vec<&GroundTruth> = frame
        .ground_truth
        .iter()
        .filter(|g| Some(g.class) == dont_care)
        .collect();
    let det_solids: Vec<Solid> = det
        .iter()
        .map(|&j| Solid::new(&frame.detections[j].box3d))
        .collect();
    let nd = det.len();
    let mut overlap: [Vec<f64>; 3] = Default::default();
    for o in overlap.iter_mut() {
        o.reserve(gt.len() * nd);
    }
    for &i in &gt {
        let g = &frame.ground_truth[i];
        let gs = Solid::new(&g.box3d);
        for (k, &j) in det.iter().enumerate() {
            let d = &frame.detections[j];
            let ds = &det_solids[k];
            let inter = footprint_intersection(ds, &gs);
            overlap[0].push(image_overlap(&d.bbox, &g.bbox, Normalise::Union));
            overlap[1].push(bev_overlap_from(inter, ds, &gs, Normalise::Union));
            overlap[2].push(box3d_overlap_from(inter, ds, &gs, Normalise::Union));
        }
    }
    let mut dc: [Vec<f64>; 3] = Default::default();
    for g in &dontcare {
        let gs = Solid::new(&g.box3d);
        for (k, &j) in det.iter().enumerate() {
            let d = &frame.detections[j];
            let ds = &det_solids[k];
            let inter = footprint_intersection(ds, &gs);
            dc[0].push(image_overlap(&d.bbox, &g.bbox, Normalise::Detection));
            dc[1].push(bev_overlap_from(inter, ds, &gs, Normalise::Detection));
            dc[2].push(box3d_overlap_from(inter, ds, &gs, Normalise::Detection));
        }
    }
    Prepared {
        gt,
        det,
        overlap,
        dontcare: dc,
        n_dontcare: dontcare.len(),
    }
}

/// Where one frame's entries sit in the flat arrays of a [`Slice`].
#[derive(Debug, Clone, Copy)]
struct Span {
    /// The frame's index in the evaluated frames.
    frame: usize,
    gt: (usize, usize),
    det: (usize, usize),
    overlap: usize,
    dontcare: (usize, usize),
}

/// The objects and overlaps of every frame for one class and difficulty.
#[derive(Default)]
struct Slice {
    spans: Vec<Span>,
    gt_ignored: Vec<bool>,
    gt_alpha: Vec<f64>,
    det_ignored: Vec<bool>,
    det_score: Vec<f64>,
    det_alpha: Vec<f64>,
    overlap: [Vec<f64>; 3],
    dontcare: [Vec<f64>; 3],
    n_valid: usize,
    /// Per entry, its index in the frame's ground truth / detections (for
    /// reporting matches object by object).
    gt_source: Vec<usize>,
    det_source: Vec<usize>,
}

impl Slice {
    fn build(
        frames: &[Frame],
        prepared: &[Prepared],
        spec: &ClassSpec,
        d: Difficulty,
        depth: Option<DepthRange>,
        rules: DifficultyRules,
    ) -> Slice {
        let outside = |z: f64| depth.is_some_and(|r| !r.contains(z));
        let rules_exclude = |g: &GroundTruth| match rules {
            DifficultyRules::Kitti => {
                d.excludes_ground_truth_in(&spec.levels, g.truncation, g.occlusion, &g.bbox)
            }
            DifficultyRules::Height => g.bbox.height() <= d.min_height_in(&spec.levels),
            DifficultyRules::None => false,
        };
        let drop_detection = |z: f64| depth.is_some_and(|r| r.filter_detections && !r.contains(z));
        let mut s = Slice::default();
        let mut gt_keep = Vec::new();
        let mut det_keep = Vec::new();
        for (f, (frame, p)) in frames.iter().zip(prepared).enumerate() {
            gt_keep.clear();
            det_keep.clear();
            let gt0 = s.gt_ignored.len();
            for (k, &i) in p.gt.iter().enumerate() {
                let g = &frame.ground_truth[i];
                let ignored = if g.class == spec.class {
                    rules_exclude(g) || outside(g.box3d.z)
                } else if spec.neighbour == Some(g.class) {
                    true
                } else {
                    continue;
                };
                gt_keep.push(k);
                s.gt_source.push(i);
                s.gt_ignored.push(ignored);
                s.gt_alpha.push(g.alpha);
                s.n_valid += usize::from(!ignored);
            }
            let det0 = s.det_ignored.len();
            for (k, &j) in p.det.iter().enumerate() {
                let det = &frame.detections[j];
                if drop_detection(det.box3d.z) {
                    continue;
                }
                let too_small = match rules {
                    DifficultyRules::Kitti | DifficultyRules::Height => {
                        d.detection_too_small_in(&spec.levels, &det.bbox)
                    }
                    DifficultyRules::None => false,
                };
                let ignored = if too_small {
                    true
                } else if det.class == Some(spec.class) {
                    false
                } else {
                    continue;
                };
                det_keep.push(k);
                s.det_source.push(j);
                s.det_ignored.push(ignored);
                s.det_score.push(det.score);
                s.det_alpha.push(det.alpha);
            }
            if gt_keep.is_empty() && det_keep.is_empty() {
                continue;
            }
            let nd_all = p.det.len();
            let overlap0 = s.overlap[0].len();
            let dontcare0 = s.dontcare[0].len();
            for kind in 0..3 {
                for &g in &gt_keep {
                    let row = &p.overlap[kind][g * nd_all..(g + 1) * nd_all];
                    s.overlap[kind].extend(det_keep.iter().map(|&k| row[k]));
                }
                for r in 0..p.n_dontcare {
                    let row = &p.dontcare[kind][r * nd_all..(r + 1) * nd_all];
                    s.dontcare[kind].extend(det_keep.iter().map(|&k| row[k]));
                }
            }
            s.spans.push(Span {
                frame: f,
                gt: (gt0, s.gt_ignored.len()),
                det: (det0, s.det_ignored.len()),
                overlap: overlap0,
                dontcare: (dontcare0, s.dontcare[0].len()),
            });
        }
        s
    }

    fn view(&self, span: &Span, kind: OverlapKind) -> FrameView<'_> {
        let (g0, g1) = span.gt;
        let (d0, d1) = span.det;
        let n = (g1 - g0) * (d1 - d0);
        let k = kind.index();
        FrameView {
            gt_ignored: &self.gt_ignored[g0..g1],
            gt_alpha: &self.gt_alpha[g0..g1],
            det_ignored: &self.det_ignored[d0..d1],
            det_score: &self.det_score[d0..d1],
            det_alpha: &self.det_alpha[d0..d1],
            overlap: &self.overlap[k][span.overlap..span.overlap + n],
            dontcare: &self.dontcare[k][span.dontcare.0..span.dontcare.1],
        }
    }

    /// Pass 1 over every frame: the true positives' scores.
    fn true_positive_scores(&self, kind: OverlapKind, min_overlap: f64) -> Vec<f64> {
        let mut assigned = Vec::new();
        let mut scores = Vec::new();
        for span in &self.spans {
            true_positive_scores(
                &self.view(span, kind),
                min_overlap,
                &mut assigned,
                &mut scores,
            );
        }
        scores
    }

    /// Both passes for one overlap kind and IoU threshold.
    fn curves(
        &self,
        kind: OverlapKind,
        min_overlap: f64,
        orientation: bool,
        options: Options,
    ) -> [Curve; 2] {
        let mut scores = self.true_positive_scores(kind, min_overlap);
        curves_from(&mut scores, self.n_valid, orientation, options, |t| {
            self.count_all(kind, min_overlap, t, orientation)
        })
    }

    /// Pass 2 at every threshold. A frame's counts only change where a
    /// threshold passes one of its scores, so each run of thresholds that
    /// keeps the same detections is counted once and added to the run
    /// through difference arrays.
    fn count_all(
        &self,
        kind: OverlapKind,
        min_overlap: f64,
        thresholds: &[f64],
        orientation: bool,
    ) -> Vec<Counts> {
        let mut tally = Tally::new(thresholds.len());
        let mut assigned = Vec::new();
        let mut sorted = Vec::new();
        let mut never = Vec::new();
        let mut sub = SubView::default();
        for span in &self.spans {
            let full = self.view(span, kind);
            sub.select(&full, min_overlap);
            sub.never_matched_scores(&full, &mut never);
            let view = sub.view(&full);
            sorted.clear();
            sorted.extend_from_slice(view.det_score);
            sorted.sort_unstable_by(|a, b| b.total_cmp(a));
            tally.add_frame(thresholds, &never, &sorted, |k, _| {
                count_at_threshold(
                    &view,
                    min_overlap,
                    thresholds[k],
                    orientation,
                    &mut assigned,
                )
            });
        }
        tally.totals()
    }
}

/// The two curves (R40, R11) from pass 1's true-positive scores, the
/// objects that count and pass 2 (`count`: the totals at each of a list of
/// thresholds, highest first), sampled as `options` say.
fn curves_from(
    scores: &mut [f64],
    n_valid: usize,
    orientation: bool,
    options: Options,
    count: impl Fn(&[f64]) -> Vec<Counts>,
) -> [Curve; 2] {
    if options.recall_points == RecallPoints::Exact {
        scores.sort_unstable_by(|a, b| b.total_cmp(a));
        let mut thresholds = scores.to_vec();
        thresholds.dedup();
        let counts = count(&thresholds);
        let curve = |s| Curve::exact(s, &thresholds, &counts, n_valid, orientation);
        return [curve(Sampling::R40), curve(Sampling::R11)];
    }
    let r11 = options.r11;
    let t40 = recall_thresholds(scores, n_valid, Sampling::R40.points());
    let t11 = match r11 {
        R11Source::ElevenStepVariant => recall_thresholds(scores, n_valid, Sampling::R11.points()),
        R11Source::R40Steps => Vec::new(),
    };
    // One counting pass over both threshold lists; equal thresholds
    // leave the same detections active, so they share their counts.
    let mut all: Vec<f64> = t40.iter().chain(&t11).copied().collect();
    all.sort_unstable_by(|a, b| b.total_cmp(a));
    all.dedup();
    let counts = count(&all);
    let at = |t: &f64| counts[all.partition_point(|a| a > t)];
    let curve = |sampling: Sampling, thresholds: Vec<f64>| {
        let counts: Vec<Counts> = thresholds.iter().map(at).collect();
        Curve::new(sampling, thresholds, counts, orientation)
    };
    let r40 = curve(Sampling::R40, t40);
    let r11 = match r11 {
        R11Source::ElevenStepVariant => curve(Sampling::R11, t11),
        R11Source::R40Steps => r40.every_fourth_step(),
    };
    [r40, r11]
}

/// Pass 2's totals at every threshold (highest first), summed frame by
/// frame through difference arrays.
struct Tally {
    dtp: Vec<i64>,
    dfp: Vec<i64>,
    dfn: Vec<i64>,
    dsim: Vec<f64>,
}

impl Tally {
    fn new(n: usize) -> Tally {
        Tally {
            dtp: vec![0; n + 1],
            dfp: vec![0; n + 1],
            dfn: vec![0; n + 1],
            dsim: vec![0.0; n + 1],
        }
    }

    /// Adds one frame. `never`: the scores of its normal-size detections
    /// that overlap no object and no DontCare region by more than the
    /// threshold, so are never matched: each is a false positive from the
    /// first threshold it passes on. `sorted`: the scores of the others,
    /// highest first. `counts_at(k, active)`: the frame's counts at
    /// threshold `k`, where the first `active` of `sorted` take part; it is
    /// asked once per run of thresholds that keep the same detections.
    fn add_frame(
        &mut self,
        thresholds: &[f64],
        never: &[f64],
        sorted: &[f64],
        mut counts_at: impl FnMut(usize, usize) -> Counts,
    ) {
        let n = thresholds.len();
        for &score in never {
            let from = thresholds.partition_point(|&t| t > score);
            self.dfp[from] += 1;
            self.dfp[n] -= 1;
        }
        let mut k = 0;
        while k < n {
            let active = sorted.iter().take_while(|&&s| s >= thresholds[k]).count();
            // The run ends at the first threshold that lets the next
            // detection in (thresholds are sorted highest first).
            let end = match sorted.get(active) {
                Some(&next) => k + 1 + thresholds[k + 1..].partition_point(|&t| t > next),
                None => n,
            };
            let c = counts_at(k, active);
            self.dtp[k] += c.tp as i64;
            self.dtp[end] -= c.tp as i64;
            self.dfp[k] += c.fp as i64;
            self.dfp[end] -= c.fp as i64;
            self.dfn[k] += c.fn_ as i64;
            self.dfn[end] -= c.fn_ as i64;
            self.dsim[k] += c.similarity;
            self.dsim[end] -= c.similarity;
            k = end;
        }
    }

    fn totals(self) -> Vec<Counts> {
        let n = self.dtp.len() - 1;
        let mut out = Vec::with_capacity(n);
        let (mut tp, mut fp, mut fn_, mut sim) = (0i64, 0i64, 0i64, 0f64);
        for k in 0..n {
            tp += self.dtp[k];
            fp += self.dfp[k];
            fn_ += self.dfn[k];
            sim += self.dsim[k];
            out.push(Counts {
                tp: tp as u64,
                fp: fp as u64,
                fn_: fn_ as u64,
                similarity: sim,
            });
        }
        out
    }
}

/// The part of a frame's view that matching can change: the detections
/// overlapping some object or DontCare region by more than the threshold.
#[derive(Default)]
struct SubView {
    keeps: Vec<bool>,
    all_kept: bool,
    det_ignored: Vec<bool>,
    det_score: Vec<f64>,
    det_alpha: Vec<f64>,
    overlap: Vec<f64>,
    dontcare: Vec<f64>,
}

impl SubView {
    fn select(&mut self, f: &FrameView, min_overlap: f64) {
        let nd = f.n_det();
        self.keeps.clear();
        self.keeps.extend((0..nd).map(|d| {
            f.overlap
                .iter()
                .skip(d)
                .step_by(nd)
                .any(|&o| o > min_overlap)
                || f.dontcare
                    .iter()
                    .skip(d)
                    .step_by(nd)
                    .any(|&o| o > min_overlap)
        }));
        self.all_kept = self.keeps.iter().all(|&k| k);
    }

    /// The scores of the normal-size detections [`SubView::select`] left
    /// out: they are never matched, so each is a false positive wherever
    /// it is active.
    fn never_matched_scores(&self, f: &FrameView, out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            f.det_score
                .iter()
                .enumerate()
                .filter(|&(d, _)| !self.keeps[d] && !f.det_ignored[d])
                .map(|(_, &s)| s),
        );
    }

    /// The frame restricted to the kept detections (the frame itself when
    /// all are kept).
    fn view<'a>(&'a mut self, f: &FrameView<'a>) -> FrameView<'a> {
        if self.all_kept {
            return *f;
        }
        let nd = f.n_det();
        let keeps = &self.keeps;
        let pick = |v: &[f64], out: &mut Vec<f64>| {
            out.clear();
            for row in v.chunks(nd.max(1)) {
                out.extend(row.iter().zip(keeps).filter(|(_, &k)| k).map(|(&o, _)| o));
            }
        };
        pick(f.overlap, &mut self.overlap);
        pick(f.dontcare, &mut self.dontcare);
        let kept = |v: &[f64], out: &mut Vec<f64>| {
            out.clear();
            out.extend(v.iter().zip(keeps).filter(|(_, &k)| k).map(|(&x, _)| x));
        };
        kept(f.det_score, &mut self.det_score);
        kept(f.det_alpha, &mut self.det_alpha);
        self.det_ignored.clear();
        self.det_ignored.extend(
            f.det_ignored
                .iter()
                .zip(keeps)
                .filter(|(_, &k)| k)
                .map(|(&x, _)| x),
        );
        FrameView {
            gt_ignored: f.gt_ignored,
            gt_alpha: f.gt_alpha,
            det_ignored: &self.det_ignored,
            det_score: &self.det_score,
            det_alpha: &self.det_alpha,
            overlap: &self.overlap,
            dontcare: &self.dontcare,
        }
    }
}

/// Evaluates `frames` for `classes` with every overlap kind, both IoU
/// thresholds, all difficulties and both samplings, sampled as `options`
/// say.
pub fn evaluate(frames: &[Frame], classes: &[ClassSpec], options: Options) -> Evaluation {
    let prepared: Vec<Prepared> = frames.par_iter().map(|f| prepare(f, classes)).collect();
    evaluate_prepared(frames, &prepared, classes, options, None)
}

/// [`evaluate`] once per option set (one per depth bin, say), the frames'
/// overlaps computed once for all.
pub fn evaluate_each(frames: &[Frame], classes: &[ClassSpec], runs: &[Options]) -> Vec<Evaluation> {
    let prepared: Vec<Prepared> = frames.par_iter().map(|f| prepare(f, classes)).collect();
    runs.iter()
        .map(|&options| evaluate_prepared(frames, &prepared, classes, options, None))
        .collect()
}

/// [`evaluate_each`] for frames whose detections differ from those of
/// `same_2d` (evaluated with the same classes and option sets) only in
/// their 3D boxes: the 2D boxes, classes, scores and alphas are the same
/// (and the z too where an option set drops detections by depth), so the
/// 2D and AOS curves are those of `same_2d` and are taken from it rather
/// than recomputed (`eval --oracle depth`, `dims`, `location`).
pub fn evaluate_each_3d_changed(
    frames: &[Frame],
    classes: &[ClassSpec],
    runs: &[Options],
    same_2d: &[Evaluation],
) -> Vec<Evaluation> {
    assert_eq!(runs.len(), same_2d.len(), "one evaluation per option set");
    let prepared: Vec<Prepared> = frames.par_iter().map(|f| prepare(f, classes)).collect();
    runs.iter()
        .zip(same_2d)
        .map(|(&options, e)| evaluate_prepared(frames, &prepared, classes, options, Some(e)))
        .collect()
}

/// One evaluation; with `image_from`, the curves of the 2D overlap kind
/// are copied from that evaluation of the same classes and options.
fn evaluate_prepared(
    frames: &[Frame],
    prepared: &[Prepared],
    classes: &[ClassSpec],
    options: Options,
    image_from: Option<&Evaluation>,
) -> Evaluation {
    let orientation_valid = frames
        .iter()
        .flat_map(|f| &f.detections)
        .all(|d| d.alpha != -10.0);
    let slices = build_slices(frames, prepared, classes, options);
    let jobs = curve_jobs(classes);
    let mut curves: Vec<Option<[Curve; 2]>> = jobs
        .par_iter()
        .map(|&(s, kind, iou)| {
            let spec = &classes[s / 3];
            let orientation = orientation_valid && kind == OverlapKind::Image;
            if let (OverlapKind::Image, Some(e)) = (kind, image_from) {
                let r = e.classes[s / 3]
                    .results
                    .iter()
                    .find(|r| r.kind == kind && r.iou == spec.ious[iou])
                    .expect("the same classes and thresholds");
                return Some(r.curves[s % 3].clone());
            }
            Some(slices[s].curves(kind, spec.ious[iou], orientation, options))
        })
        .collect();
    let n_detections = classes
        .iter()
        .map(|spec| {
            frames
                .iter()
                .flat_map(|f| &f.detections)
                .filter(|d| d.class == Some(spec.class))
                .count()
        })
        .collect::<Vec<_>>();
    assemble(
        classes,
        &jobs,
        &mut curves,
        |s| slices[s].n_valid,
        &n_detections,
        Evaluation {
            frames: frames.len(),
            options,
            orientation_valid,
            classes: Vec::new(),
        },
    )
}

/// The slices of every class and difficulty: slice `3 * c + d` is class
/// `c` at difficulty `d`.
fn build_slices(
    frames: &[Frame],
    prepared: &[Prepared],
    classes: &[ClassSpec],
    options: Options,
) -> Vec<Slice> {
    let slice_keys: Vec<(usize, Difficulty)> = (0..classes.len())
        .flat_map(|c| Difficulty::ALL.map(|d| (c, d)))
        .collect();
    slice_keys
        .par_iter()
        .map(|&(c, d)| {
            Slice::build(
                frames,
                prepared,
                &classes[c],
                d,
                options.depth,
                options.difficulty,
            )
        })
        .collect()
}

/// The curves to compute: (slice, overlap kind, IoU index).
fn curve_jobs(classes: &[ClassSpec]) -> Vec<(usize, OverlapKind, usize)> {
    (0..classes.len() * 3)
        .flat_map(|s| OverlapKind::ALL.map(|k| (s, k)))
        .flat_map(|(s, k)| (0..classes[s / 3].ious.len()).map(move |i| (s, k, i)))
        .collect()
}

/// The evaluation from the curves of every job (taken out of `curves`),
/// the objects that count per slice and the detections per class.
fn assemble(
    classes: &[ClassSpec],
    jobs: &[(usize, OverlapKind, usize)],
    curves: &mut [Option<[Curve; 2]>],
    n_valid: impl Fn(usize) -> usize,
    n_detections: &[usize],
    mut out: Evaluation,
) -> Evaluation {
    let mut take = |s: usize, kind: OverlapKind, iou: usize| {
        let i = jobs
            .iter()
            .position(|&j| j == (s, kind, iou))
            .expect("every job was run");
        curves[i].take().expect("each curve is taken once")
    };
    out.classes = classes
        .iter()
        .enumerate()
        .map(|(c, spec)| {
            let slice_of = |d: Difficulty| 3 * c + d.index();
            let mut results = Vec::new();
            for kind in OverlapKind::ALL {
                for iou in 0..spec.ious.len() {
                    let per_difficulty = Difficulty::ALL.map(|d| take(slice_of(d), kind, iou));
                    results.push(OverlapResult {
                        kind,
                        iou: spec.ious[iou],
                        curves: per_difficulty,
                    });
                }
            }
            ClassResult {
                spec: spec.clone(),
                n_objects: Difficulty::ALL.map(|d| n_valid(slice_of(d))),
                n_detections: n_detections[c],
                results,
            }
        })
        .collect();
    out
}

#[cfg(test)]
mod tests;
