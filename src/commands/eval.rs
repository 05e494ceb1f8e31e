//! `kitti-prep eval`: KITTI AP of detector results against labels, with
//! the official devkit's rules (see `crate::eval` for the math and
//! `docs/eval.md` for the agreement with the devkit).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
#[cfg(feature = "plots")]
use image::ImageEncoder;
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use super::args::{parse_range, range_key, ReportFormat};
use super::results::{
    label_dataset, load_p2, load_results, load_truth, results_outside_split, LoadedResults,
    LoadedTruth,
};
use super::Outcome;
use crate::errln;
use crate::eval::bootstrap::{
    bootstrap, per_figure, spread, Bootstrap, FigureKey, Interval, Resampler,
};
use crate::eval::curve::{R11Source, RecallPoints, Sampling};
use crate::eval::matches::{object_matches, MatchSet, MatchThreshold, Role};
use crate::eval::oracle::{substitute, OracleField};
use crate::eval::{
    evaluate_each, evaluate_each_3d_changed, ClassResult, ClassSpec, DepthRange, Detection,
    Difficulty, DifficultyRules, Evaluation, Frame, Metric, Options, OverlapKind,
};
use crate::io::{refuse_overlap, write_stdout};
use crate::kitti::dataset::Split;
use crate::kitti::{Dataset, ObjectClass};
use crate::problem::{Problem, Severity};
use crate::targets::objects::ColumnType;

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
    /// no detections; a file for a frame outside the split is a warning (not evaluated).
    /// Several runs (seeds, checkpoints): `--pred A --pred B` or `--pred
    /// A,B`; each is reported, then the mean, sample standard deviation,
    /// minimum and maximum of every figure (JSON: `{"runs": [{"name",
    /// "result"}], "summary": {"mean", "std", "min", "max"}}`).
    #[arg(
        long,
        value_name = "RESULT_DIR",
        required = true,
        value_delimiter = ',',
        num_args = 1..
    )]
    pub pred: Vec<PathBuf>,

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

    /// Also evaluate in depth ranges that may overlap: `lo-hi` in metres,
    /// comma-separated (`0-15,0-30` gives CaDDN's cumulative "15m" and
    /// "30m"; `--depth-bins 0,15,30` gives the disjoint bins instead). Each
    /// range (lo, hi] has the rule of --depth-bins: a ground-truth object
    /// whose label z is outside it is ignored. JSON gets `"by_range":
    /// {"0-15": {<class>: ...}, ...}`, text one table per range.
    #[arg(long, value_name = "RANGES", value_delimiter = ',', num_args = 1.., value_parser = parse_range)]
    pub depth_ranges: Vec<(f64, f64)>,

    /// With --depth-bins or --depth-ranges, which side the bin filters:
    /// `gt`, ground truth only (the rule of DEVIANT's per-distance
    /// devkits), or `both`, detections whose z is outside the bin are also
    /// left out (CLOCs' rule).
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

    /// Frame-level bootstrap with N resamples: the split's frames drawn
    /// with replacement N times, every figure recomputed on each, its 95%
    /// interval the 2.5th and 97.5th percentiles (linear interpolation,
    /// numpy's default). With two result folders, also the paired
    /// bootstrap of the difference (second minus first, the same resampled
    /// frames for both) and the share of resamples where the second is
    /// better. JSON: `"bootstrap": {"n", "seed", "ci95": {"lo", "hi"}}` per
    /// run, `"paired": {"diff", "ci95", "p_second_better"}`.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub bootstrap: Option<u32>,

    /// Seed of the bootstrap's resamples: the same seed gives the same
    /// figures, to the byte, whatever the number of threads.
    #[arg(long, value_name = "S", default_value_t = 0, requires = "bootstrap")]
    pub seed: u64,

    /// Also write one row per ground-truth object and per detection of the
    /// evaluated classes, for 2D, BEV and 3D at each class's first IoU
    /// threshold (the official one) and moderate difficulty, with the
    /// devkit's assignment at the lowest score threshold of the curve (the
    /// lowest true-positive score): frame, class, metric, role, line,
    /// partner_line, iou, score, gt_z, det_z, depth_error and status (tp,
    /// fp, fn, ignored, below_threshold). FILE ends in .csv or .parquet.
    #[arg(long, value_name = "FILE")]
    pub matches: Option<PathBuf>,

    /// Error analysis, comma-separated: `depth`, `dims`, `heading`,
    /// `location`. Each gives its own evaluation beside the plain one, where
    /// every detection paired one-to-one with a ground-truth object of its
    /// class (highest 2D IoU, at least 0.5, greedy) takes that field from
    /// it: `depth` slides the 3D centre along its viewing ray (through P2's
    /// camera centre, so its projection stays) to the object's z; `dims`
    /// takes h, w, l; `heading` rotation_y and alpha; `location` x, y, z.
    /// Unpaired detections stay as they are. JSON gets `"oracle": {"depth":
    /// <the usual object>, ...}`, text one set of tables each and a summary
    /// (3D and BEV AP|R40 at the official IoU). One --pred, no --bootstrap.
    #[arg(long, value_enum, value_name = "FIELDS", value_delimiter = ',', num_args = 1..)]
    pub oracle: Vec<OracleArg>,

    /// Calibration folder (NNNNNN.txt) for `--oracle depth`; default
    /// `calib/` beside LABEL_DIR.
    #[arg(long, value_name = "DIR")]
    pub calib: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OracleArg {
    Depth,
    Dims,
    Heading,
    Location,
}

impl From<OracleArg> for OracleField {
    fn from(a: OracleArg) -> Self {
        match a {
            OracleArg::Depth => OracleField::Depth,
            OracleArg::Dims => OracleField::Dims,
            OracleArg::Heading => OracleField::Heading,
            OracleArg::Location => OracleField::Location,
        }
    }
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

/// The ranges `(lo, hi]` of `--depth-ranges`, in the order given.
fn depth_ranges(ranges: &[(f64, f64)], filter: DepthFilterArg) -> anyhow::Result<Vec<DepthRange>> {
    let mut out: Vec<DepthRange> = Vec::new();
    for &(lo, hi) in ranges {
        let r = DepthRange {
            lo,
            hi,
            filter_detections: filter == DepthFilterArg::Both,
        };
        if out.contains(&r) {
            anyhow::bail!("--depth-ranges: {} given twice", bin_key(&r));
        }
        out.push(r);
    }
    Ok(out)
}

/// Which group of evaluations by distance a range belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SectionKind {
    /// `--depth-bins`: JSON `by_depth`.
    Bin,
    /// `--depth-ranges`: JSON `by_range`.
    Range,
}

/// One evaluation by distance beside the plain one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    pub kind: SectionKind,
    pub range: DepthRange,
}

impl Section {
    fn group(&self) -> &'static str {
        match self.kind {
            SectionKind::Bin => "by_depth",
            SectionKind::Range => "by_range",
        }
    }

    fn heading(&self) -> String {
        let b = &self.range;
        format!(
            "\n==== depth {}({}, {}] m{} ====\n",
            match self.kind {
                SectionKind::Bin => "",
                SectionKind::Range => "range ",
            },
            b.lo,
            b.hi,
            if b.filter_detections {
                ", detections filtered too"
            } else {
                ""
            }
        )
    }
}

/// The plain object of `--format json` with `by_depth` and `by_range`
/// added: `of(0)` is the plain evaluation's object, `of(i + 1)` that of
/// `sections[i]`.
fn with_sections(sections: &[Section], of: &dyn Fn(usize) -> Value) -> Value {
    let mut doc = of(0);
    for group in ["by_depth", "by_range"] {
        let entries: Map<String, Value> = sections
            .iter()
            .enumerate()
            .filter(|(_, s)| s.group() == group)
            .map(|(i, s)| (bin_key(&s.range), of(i + 1)))
            .collect();
        if !entries.is_empty() {
            doc.as_object_mut()
                .expect("an object")
                .insert(group.into(), Value::Object(entries));
        }
    }
    doc
}

/// The JSON key of a bin: `lo-hi`, integers written without a fraction.
pub fn bin_key(r: &DepthRange) -> String {
    range_key(r.lo, r.hi)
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

/// One result folder's frames and what was reported reading them.
struct Run {
    dir: PathBuf,
    frames: Vec<Frame>,
    /// Per frame, the line of each detection.
    det_lines: Vec<Vec<usize>>,
    /// Plain evaluation, then one per section (bin, range).
    evaluations: Vec<Evaluation>,
    /// Those of `--oracle`, each laid out as `evaluations`.
    oracles: Vec<OracleRun>,
    /// Frames without a result file (counted as without detections).
    missing: usize,
}

/// Where `--matches` writes, by the file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MatchesFormat {
    Csv,
    Parquet,
}

fn matches_format(path: &Path) -> anyhow::Result<MatchesFormat> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("csv") => Ok(MatchesFormat::Csv),
        Some(e) if e.eq_ignore_ascii_case("parquet") => Ok(MatchesFormat::Parquet),
        _ => anyhow::bail!(
            "--matches {}: the file name must end in .csv or .parquet",
            path.display()
        ),
    }
}

pub fn run(args: &EvalArgs) -> anyhow::Result<Outcome> {
    let matches_format = args.matches.as_deref().map(matches_format).transpose()?;
    let several = args.pred.len() > 1;
    if several {
        for (flag, given) in [
            ("--out", args.out.is_some()),
            ("--matches", args.matches.is_some()),
        ] {
            if given {
                anyhow::bail!("{flag} writes one run's results: give a single --pred");
            }
        }
        for (k, p) in args.pred.iter().enumerate() {
            if args.pred[..k].contains(p) {
                anyhow::bail!("--pred {}: given twice", p.display());
            }
        }
    }
    if !args.oracle.is_empty() && (several || args.bootstrap.is_some()) {
        anyhow::bail!("--oracle evaluates one run: give a single --pred and no --bootstrap");
    }
    let pred_dirs: Vec<&Path> = args.pred.iter().map(PathBuf::as_path).collect();
    let setup = setup(args, &pred_dirs)?;
    let (specs, options, option_sets, split) = (
        &setup.specs,
        setup.options,
        &setup.option_sets,
        &setup.split,
    );
    let mut inputs = vec![args.gt.as_path()];
    inputs.extend(args.pred.iter().map(PathBuf::as_path));
    inputs.extend(split.file.as_deref());
    if let Some(out) = &args.out {
        refuse_overlap("--out", out, &inputs)?;
    }
    if let Some(m) = &args.matches {
        refuse_overlap("--matches", m, &inputs)?;
    }

    let truth: Vec<LoadedTruth> = split
        .ids
        .par_iter()
        .map(|id| load_truth(&args.gt, id))
        .collect();
    let mut errors = 0;
    let mut report = |problems: &[Problem]| {
        for p in problems {
            errors += usize::from(p.severity == Severity::Error);
            errln!("{p}");
        }
    };
    for t in &truth {
        report(&t.problems);
    }
    let mut runs: Vec<Run> = Vec::with_capacity(args.pred.len());
    for dir in &args.pred {
        let (run, problems) = load_run(dir, &setup, &truth)?;
        if run.missing > 0 {
            errln!(
                "note: {} of {} frames have no result file in {}: counted as frames without detections",
                run.missing,
                run.frames.len(),
                dir.display()
            );
        }
        if !run.evaluations[0].orientation_valid {
            let which = if several {
                format!("{}: ", dir.display())
            } else {
                String::new()
            };
            errln!(
                "note: {which}some detections have alpha = -10 (no orientation): AOS is not computed"
            );
        }
        report(&problems);
        runs.push(run);
    }
    let boot = args.bootstrap.map(|n| {
        let sets: Vec<Resampler> = runs
            .iter()
            .map(|r| Resampler::new(&r.frames, specs, option_sets))
            .collect();
        bootstrap(&sets, n as usize, args.seed)
    });

    let doc = Report {
        runs: &runs,
        sections: &setup.sections,
        boot: boot.as_ref(),
    };
    let text = match args.format {
        ReportFormat::Json => serde_json::to_string_pretty(&doc.json())? + "\n",
        ReportFormat::Text => doc.text(&split.name, setup.sweep),
    };
    write_stdout(&text)?;
    if let Some(dir) = &args.out {
        write_curves(&runs[0].evaluations[0], dir)?;
    }
    if let (Some(path), Some(format)) = (&args.matches, matches_format) {
        write_matches(path, format, &split.ids, &truth, &runs[0], specs, options)?;
    }
    if errors > 0 {
        errln!(
            "kitti-prep eval: {errors} errors: the lines and files named above were left out, so these figures are not the devkit's"
        );
        Ok(Outcome::DataErrors)
    } else {
        Ok(Outcome::Success)
    }
}

/// What every evaluation of one `eval` command line shares: the classes
/// with their thresholds, the options (plain, then one per depth bin) and
/// the split, checked.
struct Setup {
    specs: Vec<ClassSpec>,
    options: Options,
    /// `options`, then one per section of `sections`.
    option_sets: Vec<Options>,
    /// The bins of `--depth-bins`, then the ranges of `--depth-ranges`.
    sections: Vec<Section>,
    split: Split,
    /// `--iou` was given (tables titled by threshold only).
    sweep: bool,
    /// `--oracle`'s fields, each once, in the order given.
    oracles: Vec<OracleField>,
    /// The label folder's dataset (splits, calibrations).
    dataset: Dataset,
}

fn setup(args: &EvalArgs, pred_dirs: &[&Path]) -> anyhow::Result<Setup> {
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
    let sweep = !args.iou.is_empty();
    let options = Options {
        r11: args.r11.into(),
        recall_points: args.recall_points.into(),
        depth: None,
        difficulty: args.difficulty.into(),
    };
    let bins = depth_bins(&args.depth_bins, args.depth_filter)?;
    let ranges = depth_ranges(&args.depth_ranges, args.depth_filter)?;
    let sections: Vec<Section> = bins
        .into_iter()
        .map(|range| Section {
            kind: SectionKind::Bin,
            range,
        })
        .chain(ranges.into_iter().map(|range| Section {
            kind: SectionKind::Range,
            range,
        }))
        .collect();
    let mut oracles: Vec<OracleField> = Vec::new();
    for &o in &args.oracle {
        if !oracles.contains(&o.into()) {
            oracles.push(o.into());
        }
    }
    if !args.gt.is_dir() {
        anyhow::bail!("--gt {}: not a directory", args.gt.display());
    }
    for dir in pred_dirs {
        if !dir.is_dir() {
            anyhow::bail!("--pred {}: not a directory", dir.display());
        }
    }
    let dataset = label_dataset(&args.gt, args.calib.as_deref());
    if oracles.contains(&OracleField::Depth) && !dataset.calib_dir.is_dir() {
        anyhow::bail!(
            "--oracle depth needs the calibrations: {} is not a directory (give --calib DIR)",
            dataset.calib_dir.display()
        );
    }
    let split = dataset.split(args.split.as_deref())?;
    if split.ids.is_empty() {
        anyhow::bail!("split '{}' has no frames", split.name);
    }
    let option_sets: Vec<Options> = std::iter::once(options)
        .chain(sections.iter().map(|s| Options {
            depth: Some(s.range),
            ..options
        }))
        .collect();
    Ok(Setup {
        specs,
        options,
        option_sets,
        sections,
        split,
        sweep,
        oracles,
        dataset,
    })
}

/// Where the detections of an evaluation come from.
#[derive(Debug, Clone, Copy)]
pub enum Predictions<'a> {
    /// A result folder: one `NNNNNN.txt` per frame, a missing file meaning
    /// no detections.
    Dir(&'a Path),
    /// Detections given per frame id (the Python package's
    /// `evaluate_arrays`); a frame absent from the map has no detections.
    Given(&'a std::collections::HashMap<String, Vec<Detection>>),
}

/// The evaluations of one `--oracle` field: plain, then one per section.
pub type OracleRun = (OracleField, Vec<Evaluation>);

/// One evaluation as `eval` computes it before it prints: the evaluation,
/// one per `--depth-bins` bin and `--depth-ranges` range, those of
/// `--oracle`, and the problems of the files read.
#[derive(Debug, Clone)]
pub struct EvalReport {
    pub split: Split,
    pub sections: Vec<Section>,
    pub evaluation: Evaluation,
    /// One evaluation per section of `sections`.
    pub by_section: Vec<Evaluation>,
    pub oracles: Vec<OracleRun>,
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

    /// The document of `--format json` for one run: [`to_json`] of the
    /// evaluation, with `"by_depth"` and `"by_range"` when there are
    /// sections and `"oracle"` with `--oracle`.
    pub fn json(&self) -> Value {
        let evaluations: Vec<Evaluation> = std::iter::once(self.evaluation.clone())
            .chain(self.by_section.iter().cloned())
            .collect();
        let mut doc = with_sections(&self.sections, &|i| to_json(&evaluations[i]));
        add_oracles(&mut doc, &self.sections, &self.oracles);
        doc
    }
}

/// `"oracle": {"<field>": <the usual object>}` added to a run's document.
fn add_oracles(doc: &mut Value, sections: &[Section], oracles: &[OracleRun]) {
    if oracles.is_empty() {
        return;
    }
    let entries: Map<String, Value> = oracles
        .iter()
        .map(|(field, evaluations)| {
            (
                field.key().to_string(),
                with_sections(sections, &|i| to_json(&evaluations[i])),
            )
        })
        .collect();
    doc.as_object_mut()
        .expect("an object")
        .insert("oracle".into(), Value::Object(entries));
}

/// Reads the ground truth of `args.gt` and the detections of `preds` over
/// the split and evaluates them as `eval` does for one run (`args.pred` is
/// not read); prints and writes nothing (`--format`, `--out`,
/// `--matches` and `--bootstrap` are left to the caller).
pub fn evaluate_split(args: &EvalArgs, preds: Predictions) -> anyhow::Result<EvalReport> {
    let dirs: Vec<&Path> = match preds {
        Predictions::Dir(d) => vec![d],
        Predictions::Given(_) => Vec::new(),
    };
    let setup = setup(args, &dirs)?;
    let truth: Vec<LoadedTruth> = setup
        .split
        .ids
        .par_iter()
        .map(|id| load_truth(&args.gt, id))
        .collect();
    let mut problems: Vec<Problem> = truth.iter().flat_map(|t| t.problems.clone()).collect();
    let (mut evaluations, oracles, missing) = match preds {
        Predictions::Dir(dir) => {
            let (run, run_problems) = load_run(dir, &setup, &truth)?;
            problems.extend(run_problems);
            (run.evaluations, run.oracles, run.missing)
        }
        Predictions::Given(by_frame) => {
            let frames: Vec<Frame> = setup
                .split
                .ids
                .iter()
                .zip(&truth)
                .map(|(id, t)| Frame {
                    ground_truth: t.ground_truth.clone(),
                    detections: by_frame.get(id).cloned().unwrap_or_default(),
                })
                .collect();
            let evaluations = evaluate_each(&frames, &setup.specs, &setup.option_sets);
            let (oracles, oracle_problems) = oracle_runs(&frames, &setup, &evaluations);
            problems.extend(oracle_problems);
            (evaluations, oracles, 0)
        }
    };
    let by_section = evaluations.split_off(1);
    let evaluation = evaluations.pop().expect("the plain run");
    Ok(EvalReport {
        split: setup.split,
        sections: setup.sections,
        evaluation,
        by_section,
        oracles,
        problems,
        missing,
    })
}

/// The evaluations of every `--oracle` field over `frames`, and the
/// problems of the calibrations read (`depth` only; a frame whose P2
/// cannot be read keeps its detections' depths).
fn oracle_runs(
    frames: &[Frame],
    setup: &Setup,
    plain: &[Evaluation],
) -> (Vec<OracleRun>, Vec<Problem>) {
    if setup.oracles.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut problems = Vec::new();
    let eyes: Vec<Option<[f64; 3]>> = if setup.oracles.contains(&OracleField::Depth) {
        let read: Vec<Result<[f64; 12], Vec<Problem>>> = setup
            .split
            .ids
            .par_iter()
            .map(|id| load_p2(&setup.dataset, id))
            .collect();
        read.into_iter()
            .map(|r| match r {
                Ok(p2) => {
                    let calib = crate::kitti::Calib {
                        p: [None, None, Some(p2), None],
                        ..Default::default()
                    };
                    calib.p2_offset().map(|o| o.map(|v| -v))
                }
                Err(p) => {
                    problems.extend(p);
                    None
                }
            })
            .collect()
    } else {
        vec![None; frames.len()]
    };
    let classes: Vec<ObjectClass> = setup.specs.iter().map(|s| s.class).collect();
    let z_filters = setup.sections.iter().any(|s| s.range.filter_detections);
    // The oracles are independent evaluations: run side by side, so that
    // each one's serial parts overlap the others' parallel ones.
    let runs = setup
        .oracles
        .par_iter()
        .map(|&field| {
            let changed: Vec<Frame> = frames
                .par_iter()
                .zip(&eyes)
                .map(|(f, &eye)| Frame {
                    ground_truth: f.ground_truth.clone(),
                    detections: substitute(f, &classes, field, eye),
                })
                .collect();
            // Only heading changes alpha; the others leave the 2D boxes,
            // scores and alphas, so the 2D and AOS curves are the plain
            // ones, unless a section drops detections by their z
            // (`--depth-filter both`), which depth and location move.
            let moves_z = matches!(field, OracleField::Depth | OracleField::Location);
            let evaluations = if field == OracleField::Heading || (moves_z && z_filters) {
                evaluate_each(&changed, &setup.specs, &setup.option_sets)
            } else {
                evaluate_each_3d_changed(&changed, &setup.specs, &setup.option_sets, plain)
            };
            (field, evaluations)
        })
        .collect();
    (runs, problems)
}

/// Reads one result folder for the split's frames and evaluates it: the
/// run, and the problems found (its lines, its files outside the split).
fn load_run(
    dir: &Path,
    setup: &Setup,
    truth: &[LoadedTruth],
) -> anyhow::Result<(Run, Vec<Problem>)> {
    let split = &setup.split;
    let loaded: Vec<LoadedResults> = split
        .ids
        .par_iter()
        .map(|id| load_results(dir, id))
        .collect();
    let mut problems = Vec::new();
    let mut missing = 0;
    let mut frames = Vec::with_capacity(loaded.len());
    let mut det_lines = Vec::with_capacity(loaded.len());
    for (l, t) in loaded.into_iter().zip(truth) {
        problems.extend(l.problems);
        missing += usize::from(l.missing);
        frames.push(Frame {
            ground_truth: t.ground_truth.clone(),
            detections: l.detections,
        });
        det_lines.push(l.lines);
    }
    problems.extend(results_outside_split(dir, split)?);
    let evaluations = evaluate_each(&frames, &setup.specs, &setup.option_sets);
    let (oracles, oracle_problems) = oracle_runs(&frames, setup, &evaluations);
    problems.extend(oracle_problems);
    let run = Run {
        dir: dir.to_path_buf(),
        frames,
        det_lines,
        evaluations,
        oracles,
        missing,
    };
    Ok((run, problems))
}

/// `--matches`: the rows of every class and metric of one run, CSV or
/// Parquet, written atomically.
fn write_matches(
    path: &Path,
    format: MatchesFormat,
    ids: &[String],
    truth: &[LoadedTruth],
    run: &Run,
    specs: &[ClassSpec],
    options: Options,
) -> anyhow::Result<()> {
    let sets = object_matches(
        &run.frames,
        specs,
        options,
        &MATCHED_KINDS,
        MatchThreshold::CurveEnd,
    );
    let table = MatchesTable {
        ids,
        frames: &run.frames,
        gt_lines: &truth.iter().map(|t| t.lines.as_slice()).collect::<Vec<_>>(),
        det_lines: &run.det_lines,
    };
    let csv = table
        .csv(&sets)
        .map_err(|e| anyhow::anyhow!("--matches: {e}"))?;
    match format {
        MatchesFormat::Csv => crate::io::write_atomic(path, &csv)
            .with_context(|| format!("{}: cannot write", path.display())),
        MatchesFormat::Parquet => crate::features::write_csv_as_parquet(&csv, &MATCH_COLUMNS, path),
    }
}

/// The overlap kinds of `--matches`: the 2D, bird's-eye-view and 3D
/// metrics (AOS shares the 2D matching).
const MATCHED_KINDS: [OverlapKind; 3] = OverlapKind::ALL;

fn metric_of(kind: OverlapKind) -> Metric {
    match kind {
        OverlapKind::Image => Metric::TwoD,
        OverlapKind::Bev => Metric::Bev,
        OverlapKind::Box3d => Metric::ThreeD,
    }
}

/// Columns of `--matches`, in order, with their types (the Parquet file is
/// the CSV read back with these types).
pub const MATCH_COLUMNS: [(&str, ColumnType); 12] = [
    ("frame", ColumnType::Text),
    ("class", ColumnType::Text),
    ("metric", ColumnType::Text),
    ("role", ColumnType::Text),
    ("line", ColumnType::Int),
    ("partner_line", ColumnType::Int),
    ("iou", ColumnType::Float),
    ("score", ColumnType::Float),
    ("gt_z", ColumnType::Float),
    ("det_z", ColumnType::Float),
    ("depth_error", ColumnType::Float),
    ("status", ColumnType::Text),
];

/// What the rows of `--matches` are written from.
struct MatchesTable<'a> {
    ids: &'a [String],
    frames: &'a [Frame],
    gt_lines: &'a [&'a [usize]],
    det_lines: &'a [Vec<usize>],
}

impl MatchesTable<'_> {
    fn csv(&self, sets: &[MatchSet]) -> Result<Vec<u8>, csv::Error> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(MATCH_COLUMNS.map(|c| c.0))?;
        let num = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
        let int = |v: Option<usize>| v.map(|v| v.to_string()).unwrap_or_default();
        for set in sets {
            for r in &set.rows {
                let f = &self.frames[r.frame];
                let (line, partner_line, gt, det) = match r.role {
                    Role::GroundTruth => (
                        self.gt_lines[r.frame][r.index],
                        r.partner.map(|d| self.det_lines[r.frame][d]),
                        Some(&f.ground_truth[r.index]),
                        r.partner.map(|d| &f.detections[d]),
                    ),
                    Role::Detection => (
                        self.det_lines[r.frame][r.index],
                        r.partner.map(|g| self.gt_lines[r.frame][g]),
                        r.partner.map(|g| &f.ground_truth[g]),
                        Some(&f.detections[r.index]),
                    ),
                };
                let gt_z = gt.map(|g| g.box3d.z);
                let det_z = det.map(|d| d.box3d.z);
                w.write_record([
                    self.ids[r.frame].clone(),
                    set.class.name().to_string(),
                    metric_of(set.kind).key().to_string(),
                    r.role.key().to_string(),
                    line.to_string(),
                    int(partner_line),
                    num(r.iou),
                    num(det.map(|d| d.score)),
                    num(gt_z),
                    num(det_z),
                    num(gt_z.zip(det_z).map(|(g, d)| d - g)),
                    r.status.key().to_string(),
                ])?;
            }
        }
        w.into_inner().map_err(|e| e.into_error().into())
    }
}

/// The report of one or more runs, with the bootstrap if asked for.
struct Report<'a> {
    runs: &'a [Run],
    sections: &'a [Section],
    boot: Option<&'a Bootstrap>,
}

/// The figures of a run's evaluations one after the other (as the
/// bootstrap holds them), and where each evaluation's start.
fn offsets(evaluations: &[Evaluation]) -> Vec<usize> {
    let mut at = 0;
    evaluations
        .iter()
        .map(|e| {
            let start = at;
            at += e.figure_keys().len();
            start
        })
        .collect()
}

impl Report<'_> {
    fn shape(&self) -> &[Evaluation] {
        &self.runs[0].evaluations
    }

    /// Every run's figures, flat.
    fn observed(&self) -> Vec<Vec<Option<f64>>> {
        self.runs
            .iter()
            .map(|r| r.evaluations.iter().flat_map(Evaluation::figures).collect())
            .collect()
    }

    /// The usual object (classes, `by_depth`) with the `k`-th flat figure
    /// `value(k)`.
    fn nested(&self, value: &dyn Fn(usize) -> Option<f64>) -> Value {
        let evaluations = self.shape();
        let at = offsets(evaluations);
        let of = |i: usize| {
            let e = &evaluations[i];
            let keys = e.figure_keys();
            figures_json(e, |k| {
                let pos = keys.iter().position(|x| x == k).expect("a key of e");
                value(at[i] + pos)
            })
        };
        with_sections(self.sections, &of)
    }

    fn intervals(&self, ci: &[Option<Interval>]) -> Value {
        json!({
            "lo": self.nested(&|k| ci[k].map(|i| i.lo)),
            "hi": self.nested(&|k| ci[k].map(|i| i.hi)),
        })
    }

    fn run_json(&self, r: usize) -> Value {
        let figures: Vec<Option<f64>> = self.runs[r]
            .evaluations
            .iter()
            .flat_map(Evaluation::figures)
            .collect();
        let mut doc = self.nested(&|k| figures[k]);
        add_oracles(&mut doc, self.sections, &self.runs[r].oracles);
        if let Some(b) = self.boot {
            doc.as_object_mut().expect("an object").insert(
                "bootstrap".into(),
                json!({"n": b.n, "seed": b.seed, "ci95": self.intervals(&b.ci95[r])}),
            );
        }
        doc
    }

    fn json(&self) -> Value {
        if self.runs.len() == 1 {
            return self.run_json(0);
        }
        let runs: Vec<Value> = (0..self.runs.len())
            .map(|r| json!({"name": self.runs[r].dir.display().to_string(), "result": self.run_json(r)}))
            .collect();
        let spreads = per_figure(&self.observed(), spread);
        let summary = json!({
            "mean": self.nested(&|k| spreads[k].map(|s| s.mean)),
            "std": self.nested(&|k| spreads[k].map(|s| s.std)),
            "min": self.nested(&|k| spreads[k].map(|s| s.min)),
            "max": self.nested(&|k| spreads[k].map(|s| s.max)),
        });
        let mut doc = json!({"runs": runs, "summary": summary});
        if let Some(p) = self.boot.and_then(|b| b.paired.as_ref()) {
            doc.as_object_mut().expect("an object").insert(
                "paired".into(),
                json!({
                    "first": self.runs[0].dir.display().to_string(),
                    "second": self.runs[1].dir.display().to_string(),
                    "diff": self.nested(&|k| p.diff[k]),
                    "ci95": self.intervals(&p.ci95),
                    "p_second_better": self.nested(&|k| p.p_second_better[k]),
                }),
            );
        }
        doc
    }

    /// One table per class and IoU for every evaluation (by depth bin
    /// after the first), cells from `cell(k)` for the `k`-th flat figure.
    fn tables(
        &self,
        s: &mut String,
        sweep: bool,
        width: usize,
        cell: &dyn Fn(usize) -> Option<String>,
    ) {
        let evaluations = self.shape();
        let at = offsets(evaluations);
        for (i, e) in evaluations.iter().enumerate() {
            if i > 0 {
                s.push_str(&self.sections[i - 1].heading());
            }
            let keys = e.figure_keys();
            class_tables(s, e, sweep, false, width, &|k| {
                cell(at[i] + keys.iter().position(|x| x == k).expect("a key of e"))
            });
        }
    }

    fn text(&self, split: &str, sweep: bool) -> String {
        let mut s = String::new();
        for (r, run) in self.runs.iter().enumerate() {
            if r > 0 {
                s.push('\n');
            }
            s.push_str(&to_text(&run.evaluations[0], split, &run.dir, sweep));
            for (b, e) in self.sections.iter().zip(&run.evaluations[1..]) {
                s.push_str(&b.heading());
                s.push_str(&to_text(e, split, &run.dir, sweep));
            }
            for (field, evaluations) in &run.oracles {
                for (i, e) in evaluations.iter().enumerate() {
                    s.push_str(&format!(
                        "\n==== oracle {}{}: paired detections take the ground truth's {} ====\n",
                        field.key(),
                        match i {
                            0 => String::new(),
                            _ => format!(
                                ", {}",
                                self.sections[i - 1]
                                    .heading()
                                    .trim()
                                    .trim_matches('=')
                                    .trim()
                            ),
                        },
                        oracle_what(*field)
                    ));
                    s.push_str(&to_text(e, split, &run.dir, sweep));
                }
            }
            if !run.oracles.is_empty() {
                s.push_str(&error_analysis(&run.evaluations[0], &run.oracles));
            }
            if let Some(b) = self.boot {
                s.push_str(&format!(
                    "\n==== bootstrap of {}: 95% percentile intervals over {} resamples of the frames (seed {}) ====\n",
                    run.dir.display(),
                    b.n,
                    b.seed
                ));
                let ci = &b.ci95[r];
                self.tables(&mut s, sweep, 18, &|k| {
                    ci[k].map(|i| format!("[{:.2}, {:.2}]", i.lo, i.hi))
                });
            }
        }
        if self.runs.len() > 1 {
            let spreads = per_figure(&self.observed(), spread);
            s.push_str(&format!(
                "\n==== summary of {} runs: mean \u{b1} sample standard deviation ====\n",
                self.runs.len()
            ));
            self.tables(&mut s, sweep, 20, &|k| {
                spreads[k].map(|v| format!("{:.4} \u{b1} {:.4}", v.mean, v.std))
            });
            s.push_str(&format!(
                "\n==== summary of {} runs: minimum \u{2013} maximum ====\n",
                self.runs.len()
            ));
            self.tables(&mut s, sweep, 20, &|k| {
                spreads[k].map(|v| format!("{:.4} \u{2013} {:.4}", v.min, v.max))
            });
        }
        if let Some(p) = self.boot.and_then(|b| b.paired.as_ref()) {
            s.push_str(&format!(
                "\n==== paired bootstrap: {} minus {}, its 95% interval, and the share of resamples where the second is better ====\n",
                self.runs[1].dir.display(),
                self.runs[0].dir.display()
            ));
            self.tables(&mut s, sweep, 32, &|k| {
                let (d, i, b) = (p.diff[k]?, p.ci95[k]?, p.p_second_better[k]?);
                Some(format!("{d:+.2} [{:+.2}, {:+.2}] {b:.3}", i.lo, i.hi))
            });
        }
        s
    }
}

/// What an oracle field replaces, in words.
fn oracle_what(field: OracleField) -> &'static str {
    match field {
        OracleField::Depth => "depth (the 3D centre moved along its viewing ray)",
        OracleField::Dims => "dimensions h, w, l",
        OracleField::Heading => "rotation_y and alpha",
        OracleField::Location => "location x, y, z",
    }
}

/// The seed paper's error-analysis table: per class, 3D and BEV AP|R40 at
/// the first IoU threshold (the official one), easy / moderate / hard, for
/// the plain run and each oracle.
fn error_analysis(plain: &Evaluation, oracles: &[OracleRun]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n==== error analysis: AP|R40 with ground-truth fields substituted ===="
    );
    for (c, class) in plain.classes.iter().enumerate() {
        let iou = iou_key(class.spec.ious[0]);
        let _ = write!(s, "\n{:<16}", format!("{} @{iou}", class.spec.class.name()));
        for metric in ["3D", "BEV"] {
            for d in levels(plain) {
                let level = match (levels(plain).len(), d) {
                    (1, _) => "all",
                    (_, Difficulty::Easy) => "easy",
                    (_, Difficulty::Moderate) => "mod.",
                    (_, Difficulty::Hard) => "hard",
                };
                let _ = write!(s, "{:>10}", format!("{metric} {level}"));
            }
        }
        s.push('\n');
        let row = |s: &mut String, name: &str, e: &Evaluation| {
            let _ = write!(s, "{name:<16}");
            for metric in [Metric::ThreeD, Metric::Bev] {
                for &d in levels(e) {
                    let v = e.classes[c].ap(metric, 0, d, Sampling::R40);
                    let _ = write!(s, "{:>10}", v.map_or("-".into(), |v| format!("{v:.2}")));
                }
            }
            s.push('\n');
        };
        row(&mut s, "baseline", plain);
        for (field, evaluations) in oracles {
            row(&mut s, &format!("w/ gt {}", field.key()), &evaluations[0]);
        }
    }
    s
}

/// The IoU threshold as written in the JSON keys and the text ("0.7").
fn iou_key(iou: f64) -> String {
    format!("{iou}")
}

/// `{"<class>": {"<metric>": {"<iou>": {"ap40": [e, m, h], "ap11": [e, m, h]}}}}`;
/// AOS entries are `null` when orientation was not evaluated.
pub fn to_json(e: &Evaluation) -> Value {
    figures_json(e, |k| e.figure(k))
}

/// The nested object of [`to_json`] with any value per figure (a mean, an
/// interval's end); a list is `null` when some of its values are.
fn figures_json(e: &Evaluation, value: impl Fn(&FigureKey) -> Option<f64>) -> Value {
    let mut root = Map::new();
    for (class, c) in e.classes.iter().enumerate() {
        let mut metrics = Map::new();
        for metric in Metric::ALL {
            let mut by_iou = Map::new();
            for (iou, &threshold) in c.spec.ious.iter().enumerate() {
                let aps = |sampling: Sampling| -> Value {
                    let v: Option<Vec<f64>> = levels(e)
                        .iter()
                        .map(|&difficulty| {
                            value(&FigureKey {
                                class,
                                metric,
                                iou,
                                sampling,
                                difficulty,
                            })
                        })
                        .collect();
                    json!(v)
                };
                by_iou.insert(
                    iou_key(threshold),
                    json!({"ap40": aps(Sampling::R40), "ap11": aps(Sampling::R11)}),
                );
            }
            metrics.insert(metric.key().to_string(), Value::Object(by_iou));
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
    class_tables(&mut s, e, sweep, true, 10, &|k| {
        e.figure(k).map(|v| format!("{v:.4}"))
    });
    s
}

/// The tables of [`to_text`] with any cell text per figure, right-aligned
/// in `width` columns (`-` for none); `counts`: each class's line of
/// detections and objects first.
fn class_tables(
    s: &mut String,
    e: &Evaluation,
    sweep: bool,
    counts: bool,
    width: usize,
    cell: &dyn Fn(&FigureKey) -> Option<String>,
) {
    use std::fmt::Write;
    for (class, c) in e.classes.iter().enumerate() {
        let name = c.spec.class.name();
        if counts {
            let _ = writeln!(
                s,
                "\n{name}: {} detections; objects easy {}, moderate {}, hard {}",
                c.n_detections, c.n_objects[0], c.n_objects[1], c.n_objects[2]
            );
        }
        for (iou, &threshold) in c.spec.ious.iter().enumerate() {
            let title = if sweep {
                format!("{name} AP@{}", iou_key(threshold))
            } else {
                let which = if iou == 0 { "official" } else { "loose" };
                format!("{name} AP@{} ({which})", iou_key(threshold))
            };
            let _ = write!(s, "\n{title:<34}");
            for d in levels(e) {
                let heading = if levels(e).len() == 1 {
                    "all"
                } else {
                    d.name()
                };
                let _ = write!(s, "{heading:>width$}");
            }
            s.push('\n');
            for metric in [Metric::TwoD, Metric::Aos, Metric::Bev, Metric::ThreeD] {
                let label = format!("{}_{}", name.to_lowercase(), metric.devkit_suffix());
                for sampling in Sampling::ALL {
                    let _ = write!(s, "{label:<26} AP|{}:", sampling.name());
                    for &difficulty in levels(e) {
                        let key = FigureKey {
                            class,
                            metric,
                            iou,
                            sampling,
                            difficulty,
                        };
                        let text = cell(&key).unwrap_or_else(|| "-".to_string());
                        let _ = write!(s, "{text:>width$}");
                    }
                    s.push('\n');
                }
            }
        }
    }
}

/// Writes `pr_<class>_<metric>.csv` and `.png` for every class and metric
/// (the `.png` only with the `plots` feature: the Python package writes the
/// CSV files).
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
            write_curve_png(dir, &stem, c, m)
        })
        .collect::<Result<Vec<()>, String>>()
        .map_err(anyhow::Error::msg)?;
    Ok(())
}

#[cfg(feature = "plots")]
fn write_curve_png(dir: &Path, stem: &str, c: &ClassResult, m: Metric) -> Result<(), String> {
    let png_path = dir.join(format!("{stem}.png"));
    let png = render_curves(c, m)?;
    crate::io::write_atomic(&png_path, &png).map_err(|e| format!("{}: {e}", png_path.display()))
}

/// Without the `plots` feature the curves are the CSV files only.
#[cfg(not(feature = "plots"))]
fn write_curve_png(_: &Path, _: &str, _: &ClassResult, _: Metric) -> Result<(), String> {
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
#[cfg(feature = "plots")]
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
