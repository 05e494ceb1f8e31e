//! `kitti-prep eval`: KITTI AP of detector results against labels, with
//! the official devkit's rules (see `crate::eval` for the math and
//! `docs/eval.md` for the agreement with the devkit).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use image::ImageEncoder;
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use super::args::ReportFormat;
use super::Outcome;
use crate::errln;
use crate::eval::curve::{R11Source, RecallPoints, Sampling};
use crate::eval::{
    evaluate_each, ClassResult, ClassSpec, DepthRange, Detection, Difficulty, DifficultyRules,
    Evaluation, Frame, GroundTruth, Metric, Options,
};
use crate::io::{refuse_overlap, write_stdout};
use crate::kitti::label::{parse_labels, ScoreField};
use crate::kitti::{Dataset, LabelFile, ObjectClass};
use crate::problem::{Problem, Severity};

/// Compute KITTI AP of detector results: 2D, bird's-eye view, 3D and AOS,
/// easy / moderate / hard, AP|R40 and AP|R11, at the official IoU
/// thresholds (Car 0.7, Pedestrian and Cyclist 0.5) and the loose ones
/// (0.5 / 0.25), with the official devkit's rules.
///
/// Exit status: 0 when every file was read, 1 when some result or label
/// lines could not be read (they are reported with file and line, left out,
/// and the AP of the rest is still printed), 2 when the command could not
/// run.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// Ground-truth label folder (NNNNNN.txt label files, e.g.
    /// training/label_2).
    #[arg(long, value_name = "LABEL_DIR")]
    pub gt: PathBuf,

    /// Result folder: one NNNNNN.txt per frame in the label format with a
    /// 16th field, the score (any real number). A frame without a file has
    /// no detections.
    #[arg(long, value_name = "RESULT_DIR")]
    pub pred: PathBuf,

    /// Frames to evaluate: a file of frame ids, or a split name looked up as
    /// NAME.txt in an ImageSets folder next to the ground truth (in
    /// LABEL_DIR/.. or LABEL_DIR/../..). Default: every label file in
    /// LABEL_DIR.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Classes to evaluate, comma-separated (any of Car, Pedestrian,
    /// Cyclist; case does not matter).
    #[arg(
        long,
        value_name = "LIST",
        value_enum,
        ignore_case = true,
        value_delimiter = ',',
        default_value = "Car,Pedestrian,Cyclist"
    )]
    pub classes: Vec<ObjectClass>,

    /// Report format on stdout: the devkit-style summary, or one JSON object
    /// `{"<class>": {"<metric>": {"<iou>": {"ap40": [e, m, h], "ap11": [e, m,
    /// h]}}}}` with metric 2d, bev, 3d or aos.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,

    /// Where AP|R11 comes from: `r40-steps`, the precisions at steps 0, 4,
    /// ..., 40 of the devkit's 41-step curve (its own 41 score thresholds),
    /// which is the AP|R11 of the official evaluator and of every paper
    /// (kitti-object-eval-python, OpenPCDet, mmdetection3d, MonoDLE); or
    /// `variant-11-steps`, a variant for comparison only: the devkit rebuilt
    /// with 11 recall steps and its own 11 thresholds, which no public
    /// devkit shipped. They differ by up to 9.1 points (one step in 11)
    /// when the highest recall lies between about 0.9 and 0.975.
    #[arg(long, value_enum, default_value_t = R11Arg::R40Steps)]
    pub r11: R11Arg,

    /// Which score thresholds sample the recall axis: `devkit`, the
    /// devkit's own (what papers report; at most one per recall step, so a
    /// class with fewer objects than steps is capped: 3 objects, all found,
    /// give AP|R40 = 5), or `exact`, every true positive's score, the
    /// precision at each recall step being the best at any recall at least
    /// as high (the definition of AP|R40, for small sets such as overfitting
    /// checks). On the full val split `exact` came out 2.3 points below to
    /// 0.3 above `devkit` on AP|R40 (8.4 below to 3.0 above on AP|R11),
    /// mostly below because the devkit gives the last true positive a recall
    /// step of its own. With `exact`, AP|R11 is read off the same curve and
    /// `--r11` has no effect.
    #[arg(long, value_enum, default_value_t = RecallPointsArg::Devkit)]
    pub recall_points: RecallPointsArg,

    /// Also write the precision-recall curves into DIR (created if needed):
    /// `pr_<class>_<metric>.csv` with every sampled point and a
    /// `pr_<class>_<metric>.png` plot, for metric 2d, bev, 3d and aos.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Also evaluate by distance: bin edges in metres, comma-separated and
    /// increasing (`0,15,30,45,60` gives four bins). In the bin (lo, hi], a
    /// ground-truth object whose label z is outside it is ignored as one
    /// too hard for the difficulty is: neither a miss, nor is a detection
    /// matched to it a false positive. JSON gets `"by_depth": {"0-15":
    /// {<class>: ...}, ...}`, text one table per bin.
    #[arg(long, value_name = "EDGES", value_delimiter = ',', num_args = 1..)]
    pub depth_bins: Vec<f64>,

    /// With --depth-bins, which side the bin filters: `gt`, ground truth
    /// only (the rule of DEVIANT's per-distance devkits), or `both`,
    /// detections whose z is outside the bin are also left out (CLOCs'
    /// rule).
    #[arg(long, value_enum, default_value_t = DepthFilterArg::Gt)]
    pub depth_filter: DepthFilterArg,

    /// IoU thresholds to evaluate every metric of every class at,
    /// comma-separated (e.g. `0.1,0.3,0.5,0.7`), in place of the two
    /// default ones (official and loose). JSON keys are the thresholds as
    /// written (`"0.7"`).
    #[arg(long, value_name = "LIST", value_delimiter = ',', num_args = 1..)]
    pub iou: Vec<f64>,

    /// Which rules make the difficulty levels: `kitti` (height, occlusion
    /// and truncation, as the devkit), `height` (only the minimum 2D
    /// height of each level: 40 / 25 / 25 px, for labels whose occlusion
    /// and truncation are missing or on another scale, e.g. KITTI-360), or
    /// `none` (one level with every object of the class and every
    /// detection, e.g. for nuScenes-style labels converted to KITTI files;
    /// JSON lists then hold one value).
    #[arg(long, value_enum, default_value_t = DifficultyArg::Kitti)]
    pub difficulty: DifficultyArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DifficultyArg {
    Kitti,
    Height,
    None,
}

impl From<DifficultyArg> for DifficultyRules {
    fn from(d: DifficultyArg) -> Self {
        match d {
            DifficultyArg::Kitti => DifficultyRules::Kitti,
            DifficultyArg::Height => DifficultyRules::Height,
            DifficultyArg::None => DifficultyRules::None,
        }
    }
}

/// The levels reported: easy, moderate, hard, or the one level of
/// `--difficulty none`.
fn levels(e: &Evaluation) -> &'static [Difficulty] {
    if e.options.difficulty == DifficultyRules::None {
        &Difficulty::ALL[..1]
    } else {
        &Difficulty::ALL
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DepthFilterArg {
    Gt,
    Both,
}

/// The bins `(lo, hi]` of `--depth-bins`, checked.
fn depth_bins(edges: &[f64], filter: DepthFilterArg) -> anyhow::Result<Vec<DepthRange>> {
    if edges.len() == 1 {
        anyhow::bail!("--depth-bins: give at least two edges (one bin), e.g. 0,30");
    }
    for w in edges.windows(2) {
        if !(w[0].is_finite() && w[1].is_finite() && w[0] < w[1]) {
            anyhow::bail!(
                "--depth-bins: edges must be finite and increasing, got {} then {}",
                w[0],
                w[1]
            );
        }
    }
    Ok(edges
        .windows(2)
        .map(|w| DepthRange {
            lo: w[0],
            hi: w[1],
            filter_detections: filter == DepthFilterArg::Both,
        })
        .collect())
}

/// The JSON key of a bin: `lo-hi`, integers written without a fraction.
pub fn bin_key(r: &DepthRange) -> String {
    let num = |v: f64| {
        if v.fract() == 0.0 && v.abs() < 1e15 {
            format!("{v:.0}")
        } else {
            format!("{v}")
        }
    };
    format!("{}-{}", num(r.lo), num(r.hi))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum R11Arg {
    R40Steps,
    #[value(name = "variant-11-steps")]
    ElevenStepVariant,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RecallPointsArg {
    Devkit,
    Exact,
}

impl From<RecallPointsArg> for RecallPoints {
    fn from(a: RecallPointsArg) -> Self {
        match a {
            RecallPointsArg::Devkit => RecallPoints::Devkit,
            RecallPointsArg::Exact => RecallPoints::Exact,
        }
    }
}

impl From<R11Arg> for R11Source {
    fn from(a: R11Arg) -> Self {
        match a {
            R11Arg::ElevenStepVariant => R11Source::ElevenStepVariant,
            R11Arg::R40Steps => R11Source::R40Steps,
        }
    }
}

/// Where named splits are looked up for a label folder: an `ImageSets`
/// folder beside it or one level higher (`training/label_2` ->
/// `ImageSets` next to `training`).
pub fn imagesets_for(gt: &Path) -> Option<PathBuf> {
    let parent = gt.parent()?;
    let mut candidates = vec![parent.join("ImageSets")];
    if let Some(grand) = parent.parent() {
        candidates.push(grand.join("ImageSets"));
    }
    candidates.into_iter().find(|p| p.is_dir())
}

/// The evaluated classes of `--classes`, each once, in the order given.
pub fn class_specs(classes: &[ObjectClass]) -> anyhow::Result<Vec<ClassSpec>> {
    let mut out: Vec<ClassSpec> = Vec::new();
    for &class in classes {
        let Some(spec) = ClassSpec::of(class) else {
            anyhow::bail!(
                "--classes: '{}' is not an evaluated class (Car, Pedestrian, Cyclist)",
                class.name()
            );
        };
        if !out.iter().any(|s| s.class == spec.class) {
            out.push(spec);
        }
    }
    if out.is_empty() {
        anyhow::bail!("--classes: no class given");
    }
    Ok(out)
}

/// One frame as read, with its problems.
struct LoadedFrame {
    frame: Frame,
    problems: Vec<Problem>,
    result_missing: bool,
}

fn read_labels(path: &Path, score: ScoreField) -> Result<Option<LabelFile>, String> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(parse_labels(bytes, score))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("cannot read: {e}")),
    }
}

fn error(path: &Path, id: &str, check: &'static str, msg: impl Into<String>) -> Problem {
    let mut p = Problem::new(Severity::Error, check, Some(path), msg);
    p.frame = Some(id.to_string());
    p
}

fn load(gt_dir: &Path, preds: Predictions, id: &str) -> LoadedFrame {
    let mut problems = Vec::new();
    let mut frame = Frame::default();
    let gt_path = gt_dir.join(format!("{id}.txt"));
    match read_labels(&gt_path, ScoreField::Optional) {
        Ok(Some(f)) => {
            problems.extend(
                f.problems
                    .iter()
                    .cloned()
                    .map(|p| p.in_file(&gt_path, Some(id))),
            );
            frame.ground_truth = f
                .objects()
                .filter_map(|(_, l)| GroundTruth::from_label(l))
                .collect();
        }
        Ok(None) => problems.push(error(
            &gt_path,
            id,
            "missing_file",
            "label file does not exist",
        )),
        Err(msg) => problems.push(error(&gt_path, id, "missing_file", msg)),
    }
    let pred_dir = match preds {
        Predictions::Dir(dir) => dir,
        Predictions::Given(by_frame) => {
            frame.detections = by_frame.get(id).cloned().unwrap_or_default();
            return LoadedFrame {
                frame,
                problems,
                result_missing: false,
            };
        }
    };
    let pred_path = pred_dir.join(format!("{id}.txt"));
    let mut result_missing = false;
    match read_labels(&pred_path, ScoreField::Required) {
        Ok(Some(f)) => {
            // The devkit compares class names ignoring case; any other
            // unknown type stays an error (a typo would silently score 0).
            let case_fixed: Vec<(usize, ObjectClass)> = f
                .objects()
                .filter(|(_, l)| l.class.is_none())
                .filter_map(|(n, l)| {
                    ObjectClass::ALL
                        .iter()
                        .find(|c| c.name().eq_ignore_ascii_case(&l.class_name))
                        .map(|&c| (n, c))
                })
                .collect();
            problems.extend(
                f.problems
                    .iter()
                    .filter(|p| {
                        !(p.check == "class" && case_fixed.iter().any(|(n, _)| Some(*n) == p.line))
                    })
                    .cloned()
                    .map(|p| p.in_file(&pred_path, Some(id))),
            );
            frame.detections = f
                .objects()
                .map(|(n, l)| {
                    let mut d = Detection::from_label(l);
                    if let Some((_, c)) = case_fixed.iter().find(|(m, _)| *m == n) {
                        d.class = Some(*c);
                    }
                    d
                })
                .collect();
        }
        Ok(None) => result_missing = true,
        Err(msg) => problems.push(error(&pred_path, id, "missing_file", msg)),
    }
    LoadedFrame {
        frame,
        problems,
        result_missing,
    }
}

/// Where the detections of an evaluation come from.
#[derive(Debug, Clone, Copy)]
pub enum Predictions<'a> {
    /// A result folder (`--pred`): one `NNNNNN.txt` per frame, a missing
    /// file meaning no detections.
    Dir(&'a Path),
    /// Detections given per frame id (the Python package's
    /// `evaluate_arrays`); a frame absent from the map has no detections.
    Given(&'a std::collections::HashMap<String, Vec<Detection>>),
}

/// Everything an `eval` run computes before it prints: the evaluation, one
/// per `--depth-bins` bin, and the problems of the files read.
#[derive(Debug, Clone)]
pub struct EvalReport {
    pub split: crate::kitti::Split,
    pub bins: Vec<DepthRange>,
    pub evaluation: Evaluation,
    /// One evaluation per bin of `bins`.
    pub by_depth: Vec<Evaluation>,
    /// Every problem of the label and result files, in frame order.
    pub problems: Vec<Problem>,
    /// Frames without a result file (counted as without detections).
    pub missing: usize,
}

impl EvalReport {
    /// The errors among [`EvalReport::problems`].
    pub fn errors(&self) -> usize {
        self.problems
            .iter()
            .filter(|p| p.severity == Severity::Error)
            .count()
    }

    /// The document of `--format json`: [`to_json`] of the evaluation, with
    /// `"by_depth"` when there are bins.
    pub fn json(&self) -> Value {
        let mut doc = to_json(&self.evaluation);
        if !self.by_depth.is_empty() {
            let bins: Map<String, Value> = self
                .bins
                .iter()
                .zip(&self.by_depth)
                .map(|(b, e)| (bin_key(b), to_json(e)))
                .collect();
            doc.as_object_mut()
                .expect("an object")
                .insert("by_depth".into(), Value::Object(bins));
        }
        doc
    }
}

/// Reads the ground truth of `args.gt` (and the results of `preds`) over the
/// split and evaluates them as `eval` does; prints nothing and writes
/// nothing (`--format` and `--out` are left to the caller).
pub fn evaluate_split(args: &EvalArgs, preds: Predictions) -> anyhow::Result<EvalReport> {
    let mut specs = class_specs(&args.classes)?;
    if !args.iou.is_empty() {
        let mut ious: Vec<f64> = Vec::new();
        for &iou in &args.iou {
            if !(iou > 0.0 && iou <= 1.0) {
                anyhow::bail!("--iou: {iou} is not an overlap in (0, 1]");
            }
            if !ious.contains(&iou) {
                ious.push(iou);
            }
        }
        specs = specs.into_iter().map(|s| s.with_ious(&ious)).collect();
    }
    let options = Options {
        r11: args.r11.into(),
        recall_points: args.recall_points.into(),
        depth: None,
        difficulty: args.difficulty.into(),
    };
    let bins = depth_bins(&args.depth_bins, args.depth_filter)?;
    let mut dirs = vec![("--gt", args.gt.as_path())];
    if let Predictions::Dir(pred) = preds {
        dirs.push(("--pred", pred));
    }
    for (flag, dir) in dirs {
        if !dir.is_dir() {
            anyhow::bail!("{flag} {}: not a directory", dir.display());
        }
    }
    let data_dir = args.gt.parent().unwrap_or(Path::new(".")).to_path_buf();
    let ds = Dataset {
        label_dir: args.gt.clone(),
        calib_dir: data_dir.join("calib"),
        image_dir: data_dir.join("image_2"),
        imagesets_dir: imagesets_for(&args.gt),
        data_dir,
        // Evaluation never reads images.
        pngs: Default::default(),
    };
    let split = ds.split(args.split.as_deref())?;
    if split.ids.is_empty() {
        anyhow::bail!("split '{}' has no frames", split.name);
    }
    if let Some(out) = &args.out {
        let mut inputs = vec![args.gt.as_path()];
        if let Predictions::Dir(pred) = preds {
            inputs.push(pred);
        }
        inputs.extend(split.file.as_deref());
        refuse_overlap("--out", out, &inputs)?;
    }

    let loaded: Vec<LoadedFrame> = split
        .ids
        .par_iter()
        .map(|id| load(&args.gt, preds, id))
        .collect();
    let mut problems = Vec::new();
    let mut missing = 0;
    let mut frames = Vec::with_capacity(loaded.len());
    for l in loaded {
        problems.extend(l.problems);
        missing += usize::from(l.result_missing);
        frames.push(l.frame);
    }
    let runs: Vec<Options> = std::iter::once(options)
        .chain(bins.iter().map(|&b| Options {
            depth: Some(b),
            ..options
        }))
        .collect();
    let mut evaluations = evaluate_each(&frames, &specs, &runs);
    let by_depth = evaluations.split_off(1);
    let evaluation = evaluations.pop().expect("the plain run");
    Ok(EvalReport {
        split,
        bins,
        evaluation,
        by_depth,
        problems,
        missing,
    })
}

pub fn run(args: &EvalArgs) -> anyhow::Result<Outcome> {
    let report = evaluate_split(args, Predictions::Dir(&args.pred))?;
    let errors = report.errors();
    for p in &report.problems {
        errln!("{p}");
    }
    if report.missing > 0 {
        errln!(
            "note: {} of {} frames have no result file in {}: counted as frames without detections",
            report.missing,
            report.evaluation.frames,
            args.pred.display()
        );
    }
    let sweep = !args.iou.is_empty();
    let (evaluation, split) = (&report.evaluation, &report.split);
    if !evaluation.orientation_valid {
        errln!("note: some detections have alpha = -10 (no orientation): AOS is not computed");
    }
    let text = match args.format {
        ReportFormat::Json => serde_json::to_string_pretty(&report.json())? + "\n",
        ReportFormat::Text => {
            let mut text = to_text(evaluation, &split.name, &args.pred, sweep);
            for (b, e) in report.bins.iter().zip(&report.by_depth) {
                text.push_str(&format!(
                    "\n==== depth ({}, {}] m{} ====\n",
                    b.lo,
                    b.hi,
                    if b.filter_detections {
                        ", detections filtered too"
                    } else {
                        ""
                    }
                ));
                text.push_str(&to_text(e, &split.name, &args.pred, sweep));
            }
            text
        }
    };
    write_stdout(&text)?;
    if let Some(dir) = &args.out {
        write_curves(evaluation, dir)?;
    }
    if errors > 0 {
        errln!(
            "kitti-prep eval: {errors} errors: the lines named above were left out, so these figures are not the devkit's"
        );
        Ok(Outcome::DataErrors)
    } else {
        Ok(Outcome::Success)
    }
}

/// The IoU threshold as written in the JSON keys and the text ("0.7").
fn iou_key(iou: f64) -> String {
    format!("{iou}")
}

/// `{"<class>": {"<metric>": {"<iou>": {"ap40": [e, m, h], "ap11": [e, m, h]}}}}`;
/// AOS entries are `null` when orientation was not evaluated.
pub fn to_json(e: &Evaluation) -> Value {
    let mut root = Map::new();
    for c in &e.classes {
        let mut metrics = Map::new();
        for m in Metric::ALL {
            let mut by_iou = Map::new();
            for (k, &iou) in c.spec.ious.iter().enumerate() {
                let aps = |s: Sampling| -> Value {
                    let v: Option<Vec<f64>> = levels(e).iter().map(|&d| c.ap(m, k, d, s)).collect();
                    json!(v)
                };
                by_iou.insert(
                    iou_key(iou),
                    json!({"ap40": aps(Sampling::R40), "ap11": aps(Sampling::R11)}),
                );
            }
            metrics.insert(m.key().to_string(), Value::Object(by_iou));
        }
        root.insert(c.spec.class.name().to_string(), Value::Object(metrics));
    }
    Value::Object(root)
}

/// The summary: per class and IoU, one line per devkit result file name
/// (`car_detection`, `car_orientation`, `car_detection_ground`,
/// `car_detection_3d`) and sampling, with easy / moderate / hard.
/// With `sweep` (`--iou`), the tables are titled by threshold only.
pub fn to_text(e: &Evaluation, split: &str, pred: &Path, sweep: bool) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "kitti-prep eval: {} frames (split {split}), results {}",
        e.frames,
        pred.display()
    );
    if e.options.recall_points == RecallPoints::Exact {
        let _ = writeln!(
            s,
            "recall points: every true positive's score, AP read off the whole curve (--recall-points exact)"
        );
    } else if e.options.r11 == R11Source::ElevenStepVariant {
        let _ = writeln!(
            s,
            "AP|R11: the 11-step variant (--r11 variant-11-steps), not what the devkit and papers report"
        );
    }
    for c in &e.classes {
        let name = c.spec.class.name();
        let _ = writeln!(
            s,
            "\n{name}: {} detections; objects easy {}, moderate {}, hard {}",
            c.n_detections, c.n_objects[0], c.n_objects[1], c.n_objects[2]
        );
        for (k, &iou) in c.spec.ious.iter().enumerate() {
            let title = if sweep {
                format!("{name} AP@{}", iou_key(iou))
            } else {
                let which = if k == 0 { "official" } else { "loose" };
                format!("{name} AP@{} ({which})", iou_key(iou))
            };
            let _ = write!(s, "\n{title:<34}");
            for d in levels(e) {
                let heading = if levels(e).len() == 1 {
                    "all"
                } else {
                    d.name()
                };
                let _ = write!(s, "{heading:>10}");
            }
            s.push('\n');
            for m in [Metric::TwoD, Metric::Aos, Metric::Bev, Metric::ThreeD] {
                let label = format!("{}_{}", name.to_lowercase(), m.devkit_suffix());
                for sampling in Sampling::ALL {
                    let _ = write!(s, "{label:<26} AP|{}:", sampling.name());
                    for &d in levels(e) {
                        match c.ap(m, k, d, sampling) {
                            Some(v) => {
                                let _ = write!(s, "{v:>10.4}");
                            }
                            None => {
                                let _ = write!(s, "{:>10}", "-");
                            }
                        }
                    }
                    s.push('\n');
                }
            }
        }
    }
    s
}

/// Writes `pr_<class>_<metric>.csv` and `.png` for every class and metric.
pub fn write_curves(e: &Evaluation, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let jobs: Vec<(&ClassResult, Metric)> = e
        .classes
        .iter()
        .flat_map(|c| Metric::ALL.map(|m| (c, m)))
        .filter(|(_, m)| *m != Metric::Aos || e.orientation_valid)
        .collect();
    jobs.par_iter()
        .map(|&(c, m)| {
            let stem = format!("pr_{}_{}", c.spec.class.name().to_lowercase(), m.key());
            let csv_path = dir.join(format!("{stem}.csv"));
            crate::io::write_atomic(&csv_path, &curves_csv(c, m)?)
                .map_err(|e| format!("{}: {e}", csv_path.display()))?;
            let png_path = dir.join(format!("{stem}.png"));
            let png = render_curves(c, m)?;
            crate::io::write_atomic(&png_path, &png)
                .map_err(|e| format!("{}: {e}", png_path.display()))
        })
        .collect::<Result<Vec<()>, String>>()
        .map_err(anyhow::Error::msg)?;
    Ok(())
}

/// Every sampled point: the score threshold, the counts at it, the raw
/// precision (orientation similarity for AOS) and the interpolated value
/// the AP averages. Steps past the last threshold have only the latter (0).
pub fn curves_csv(c: &ClassResult, m: Metric) -> Result<Vec<u8>, String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let header = [
        "iou",
        "sampling",
        "difficulty",
        "step",
        "nominal_recall",
        "score_threshold",
        "tp",
        "fp",
        "fn",
        "recall",
        "value",
        "interpolated",
    ];
    w.write_record(header).map_err(|e| e.to_string())?;
    for (k, &iou) in c.spec.ious.iter().enumerate() {
        for s in Sampling::ALL {
            for d in Difficulty::ALL {
                let Some(curve) = c.curve(m, k, d, s) else {
                    continue;
                };
                let interpolated = match m {
                    Metric::Aos => curve.orientation.clone().unwrap_or_default(),
                    _ => curve.precision.clone(),
                };
                let points = s.points();
                for (step, interp) in interpolated.iter().enumerate().take(points) {
                    let nominal = step as f64 / (points - 1) as f64;
                    let mut row = vec![
                        iou_key(iou),
                        s.name().to_string(),
                        d.name().to_string(),
                        step.to_string(),
                        format!("{nominal:.4}"),
                    ];
                    match (curve.thresholds.get(step), curve.counts.get(step)) {
                        (Some(t), Some(n)) => {
                            let value = match m {
                                Metric::Aos => n.orientation_similarity(),
                                _ => n.precision(),
                            };
                            row.extend([
                                format!("{t}"),
                                n.tp.to_string(),
                                n.fp.to_string(),
                                n.fn_.to_string(),
                                format!("{:.6}", n.recall()),
                                format!("{value:.6}"),
                            ]);
                        }
                        _ => row.extend(std::iter::repeat(String::new()).take(6)),
                    }
                    row.push(format!("{interp:.6}"));
                    w.write_record(&row).map_err(|e| e.to_string())?;
                }
            }
        }
    }
    w.into_inner().map_err(|e| e.to_string())
}

/// The interpolated curves of one class and metric as a PNG: recall steps
/// on x, precision (orientation similarity for AOS) on y; R40 curves per
/// difficulty, solid at the official IoU and dashed at the loose one.
pub fn render_curves(c: &ClassResult, m: Metric) -> Result<Vec<u8>, String> {
    use plotters::prelude::*;
    crate::plot::register_fonts();
    let font = crate::plot::FONT_FAMILY;
    let (w, h) = (640u32, 480u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err =
        |e: &dyn std::fmt::Display| format!("plotting {} {}: {e}", c.spec.class.name(), m.key());
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let what = match m {
            Metric::TwoD => "2D",
            Metric::Bev => "bird's-eye view",
            Metric::ThreeD => "3D",
            Metric::Aos => "orientation (AOS)",
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{} {what}, R40", c.spec.class.name()), (font, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..1f64, 0f64..1.02f64)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("recall")
            .y_desc(if m == Metric::Aos {
                "orientation similarity"
            } else {
                "precision"
            })
            .label_style((font, 14))
            .draw()
            .map_err(|e| err(&e))?;
        let colours = [
            RGBColor(0x1f, 0x77, 0xb4),
            RGBColor(0xff, 0x7f, 0x0e),
            RGBColor(0x2c, 0xa0, 0x2c),
        ];
        for (k, &iou) in c.spec.ious.iter().enumerate() {
            for d in Difficulty::ALL {
                let Some(curve) = c.curve(m, k, d, Sampling::R40) else {
                    continue;
                };
                let values = match m {
                    Metric::Aos => curve.orientation.clone().unwrap_or_default(),
                    _ => curve.precision.clone(),
                };
                let n = values.len().max(2) - 1;
                let points: Vec<(f64, f64)> = values
                    .iter()
                    .enumerate()
                    .map(|(i, &v)| (i as f64 / n as f64, v))
                    .collect();
                // Loose-IoU curves dashed and lighter, so the legend tells them apart.
                let colour: RGBAColor = colours[d.index()].mix(if k == 0 { 1.0 } else { 0.55 });
                let ap = c.ap(m, k, d, Sampling::R40).unwrap_or(0.0);
                let label = format!("{} @{} ({ap:.2})", d.name(), iou_key(iou));
                let style = colour.stroke_width(2);
                let series = if k == 0 {
                    chart.draw_series(LineSeries::new(points, style))
                } else {
                    chart.draw_series(DashedLineSeries::new(points, 6, 4, style))
                }
                .map_err(|e| err(&e))?;
                series.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((font, 14))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(&e))?;
    Ok(png)
}
