//! `kitti-prep depth-eval`: the errors of predicted object depths against
//! the labels' depths in cumulative depth ranges (the seed paper's
//! supplementary depth table), with the KITTI depth benchmark's metrics
//! (`crate::eval::depth_metrics`; `docs/depth_eval.md`).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use rayon::prelude::*;

use super::args::{DatasetArgs, ReportFormat};
use super::Outcome;
use crate::errln;
use crate::eval::depth_eval::{
    evaluate_depths, pair_frames, rows_from_depth_table, CountedObjects, DepthEvalConfig,
    DepthFrame, DepthMatching,
};
use crate::eval::depth_metrics::ZRange;
use crate::eval::depth_report::{to_json, to_text, write_rows, DepthSource};
use crate::eval::files::{
    label_dataset, load_p2, load_results, load_truth, results_outside_split, LoadedResults,
    LoadedTruth,
};
use crate::geometry::binning::parse_range;
use crate::geometry::projection::Divisor;
use crate::geometry::Camera;
use crate::io::{check_output, write_stdout, OutputKind};
use crate::kitti::{Dataset, ObjectClass};
use crate::problem::{Problem, Severity};

/// Errors of predicted object depths in depth ranges: for the
/// ground-truth objects of each class, the z of the detection paired with
/// each (or the network's depth at its heatmap cell, --pred-depths) against
/// the label's z, as SILog, absRel, sqRel and iRMSE with the definitions
/// and units of the KITTI depth-prediction benchmark.
///
/// Exit status: 0 when every file was read, 1 when some lines could not be
/// read (reported with file and line and left out), 2 when the command
/// could not run.
#[derive(Debug, Clone, Args)]
pub struct DepthEvalArgs {
    /// Ground-truth label folder (NNNNNN.txt label files, e.g.
    /// training/label_2).
    #[arg(long, value_name = "LABEL_DIR")]
    pub gt: PathBuf,

    /// Result folder (one NNNNNN.txt per frame, label lines with a score):
    /// each object's predicted depth is the z of the detection paired with
    /// it (--match).
    #[arg(
        long,
        value_name = "RESULT_DIR",
        required_unless_present = "pred_depths",
        conflicts_with = "pred_depths"
    )]
    pub pred: Option<PathBuf>,

    /// Per-object depths in place of detections: the CSV that `kitti-train
    /// predict --depth-at-gt` writes (frame, line, class, z_gt, z_pred; line
    /// is the object's line in its label file). Objects without a row count
    /// as unpaired.
    #[arg(long, value_name = "FILE")]
    pub pred_depths: Option<PathBuf>,

    /// Frames to evaluate: a file of frame ids, or a split name looked up as
    /// NAME.txt in an ImageSets folder next to the ground truth. Default:
    /// every label file in LABEL_DIR.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Classes to evaluate, comma-separated (case does not matter for
    /// KITTI's names). Default: the profile's evaluated classes (kitti:
    /// Car, Pedestrian, Cyclist).
    #[arg(
        long,
        value_name = "LIST",
        value_parser = crate::kitti::label::parse_class_option,
        value_delimiter = ','
    )]
    pub classes: Option<Vec<ObjectClass>>,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    /// Depth ranges `lo-hi` in metres, comma-separated; an object is in a
    /// range when lo <= z < hi (label z). The default is the seed paper's
    /// table.
    #[arg(
        long,
        value_name = "RANGES",
        value_delimiter = ',',
        num_args = 1..,
        value_parser = parse_range,
        default_value = "0-10,0-20,0-30,0-40"
    )]
    pub ranges: Vec<(f64, f64)>,

    /// How a detection is paired with an object: `iou2d`, the same-class
    /// detection with the highest 2D IoU (at least 0.5), each detection used
    /// once, greedy by IoU; `centre`, the same-class detection whose
    /// projected 3D centre lies within the object's 2D box, nearest to the
    /// object's projected 3D centre, greedy by distance (needs the
    /// calibrations).
    #[arg(long = "match", value_enum, default_value_t = MatchArg::Iou2d)]
    pub matching: MatchArg,

    /// Which ground-truth objects count: `monodle`, those MonoDLE's loader
    /// keeps (a known difficulty by its `y2 - y1 + 1` height, occlusion <=
    /// 2, truncation <= 0.5, and 2 <= z <= 65 m: on val 11,178 cars, the
    /// seed paper's count); `devkit`, those of a devkit difficulty (2D
    /// height above 25 px, occlusion <= 2, truncation <= 0.5); `all`, every
    /// object of the class.
    #[arg(long, value_enum, default_value_t = ObjectsArg::Monodle)]
    pub objects: ObjectsArg,

    /// Report format on stdout: the paper's table per class, or one JSON
    /// object `{"<class>": {"<lo>-<hi>": {"count", "matched", "silog",
    /// "abs_rel", "sq_rel", "irmse"}}}` (metrics null without pairs).
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,

    /// Also write one row per counted object into DIR (created if needed):
    /// depth_objects.csv and depth_objects.parquet.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Calibration folder (NNNNNN.txt) for `--match centre`; default
    /// `calib/` beside LABEL_DIR.
    #[arg(long, value_name = "DIR")]
    pub calib: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatchArg {
    #[value(name = "iou2d")]
    Iou2d,
    Centre,
}

impl From<MatchArg> for DepthMatching {
    fn from(m: MatchArg) -> Self {
        match m {
            MatchArg::Iou2d => DepthMatching::Iou2d,
            MatchArg::Centre => DepthMatching::Centre,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectsArg {
    Monodle,
    Devkit,
    All,
}

impl From<ObjectsArg> for CountedObjects {
    fn from(o: ObjectsArg) -> Self {
        match o {
            ObjectsArg::Monodle => CountedObjects::Monodle,
            ObjectsArg::Devkit => CountedObjects::Devkit,
            ObjectsArg::All => CountedObjects::All,
        }
    }
}

impl TryFrom<&DepthEvalArgs> for DepthEvalConfig {
    type Error = anyhow::Error;

    fn try_from(args: &DepthEvalArgs) -> anyhow::Result<Self> {
        let ranges: Vec<ZRange> = args
            .ranges
            .iter()
            .map(|&(lo, hi)| ZRange { lo, hi })
            .collect();
        let profile = args.dataset.profile()?;
        let classes = args
            .classes
            .clone()
            .unwrap_or_else(|| profile.evaluated_classes());
        profile
            .check_classes(&classes)
            .map_err(anyhow::Error::msg)?;
        let mut config =
            DepthEvalConfig::new(&classes, &ranges, args.matching.into(), args.objects.into())?;
        config.levels = profile.difficulty;
        Ok(config)
    }
}

/// One frame's files as read: the ground truth, and with --pred its
/// results and (for `--match centre`) its camera.
struct ReadFrame {
    truth: LoadedTruth,
    results: Option<LoadedResults>,
    camera: Option<Camera>,
    problems: Vec<Problem>,
}

impl ReadFrame {
    fn view(&self) -> DepthFrame<'_> {
        let (detections, detection_lines) = match &self.results {
            Some(r) => (r.detections.as_slice(), r.lines.as_slice()),
            None => (&[][..], &[][..]),
        };
        DepthFrame {
            ground_truth: &self.truth.ground_truth,
            lines: &self.truth.lines,
            detections,
            detection_lines,
            camera: self.camera.as_ref(),
        }
    }
}

/// Reads the frames of `ids`: labels always, results and calibrations
/// with --pred (calibrations for `--match centre` only).
fn read_frames(
    args: &DepthEvalArgs,
    ds: &Dataset,
    ids: &[String],
    centre: bool,
    classes: &[ObjectClass],
) -> Vec<ReadFrame> {
    ids.par_iter()
        .map(|id| {
            let truth = load_truth(&args.gt, id, ds.profile);
            let mut problems = Vec::new();
            let results = args.pred.as_deref().map(|dir| {
                let mut loaded = load_results(dir, id, classes, ds.profile);
                problems.append(&mut loaded.problems);
                loaded.detections = truth.level_detections(std::mem::take(&mut loaded.detections));
                loaded
            });
            let camera = if centre {
                match load_p2(ds, id) {
                    Ok(p2) => Some(Camera::from_row_major(&p2, Divisor::Homogeneous)),
                    Err(p) => {
                        problems.extend(p);
                        None
                    }
                }
            } else {
                None
            };
            ReadFrame {
                truth,
                results,
                camera,
                problems,
            }
        })
        .collect()
}

pub fn run(args: &DepthEvalArgs) -> anyhow::Result<Outcome> {
    let config = DepthEvalConfig::try_from(args)?;
    if !args.gt.is_dir() {
        anyhow::bail!("--gt {}: not a directory", args.gt.display());
    }
    if let Some(dir) = &args.pred {
        if !dir.is_dir() {
            anyhow::bail!("--pred {}: not a directory", dir.display());
        }
    }
    let ds = label_dataset(&args.gt, args.calib.as_deref(), args.dataset.profile()?);
    let centre = config.matching == DepthMatching::Centre && args.pred.is_some();
    if centre && !ds.calib_dir.is_dir() {
        anyhow::bail!(
            "--match centre needs the calibrations: {} is not a directory (give --calib DIR)",
            ds.calib_dir.display()
        );
    }
    let split = ds.split(args.split.as_deref())?;
    if split.ids.is_empty() {
        anyhow::bail!(
            "--gt {}: no frames to evaluate (no label file in the folder)",
            args.gt.display()
        );
    }
    if let Some(guess) = ds.dialect_guess(&split.ids) {
        anyhow::bail!("--gt {}: {}", args.gt.display(), guess.message(ds.profile));
    }
    let mut inputs: Vec<&Path> = vec![args.gt.as_path()];
    inputs.extend(args.pred.as_deref());
    inputs.extend(args.pred_depths.as_deref());
    inputs.extend(split.file.as_deref());
    inputs.push(ds.calib_dir.as_path());
    if let Some(out) = &args.out {
        check_output("--out", out, OutputKind::Dir, &inputs)?;
    }

    let read = read_frames(args, &ds, &split.ids, centre, &config.classes);
    let frames: Vec<DepthFrame> = read.iter().map(ReadFrame::view).collect();
    let mut problems: Vec<Problem> = read.iter().flat_map(|f| f.truth.problems.clone()).collect();
    let (rows, source) = match (&args.pred, &args.pred_depths) {
        (Some(dir), _) => {
            problems.extend(read.iter().flat_map(|f| f.problems.clone()));
            problems.extend(results_outside_split(dir, &split)?);
            (
                pair_frames(&config, &frames),
                DepthSource::Results(dir, config.matching),
            )
        }
        (None, Some(file)) => {
            let bytes = std::fs::read(file)
                .with_context(|| format!("--pred-depths {}: cannot read", file.display()))?;
            let (rows, p) = rows_from_depth_table(&config, file, &bytes, &split.ids, &frames);
            problems.extend(p);
            (rows, DepthSource::Depths(file))
        }
        (None, None) => unreachable!("clap requires --pred or --pred-depths"),
    };
    let evaluation = evaluate_depths(&config, rows);
    let mut errors = 0;
    for p in &problems {
        errors += usize::from(p.severity == Severity::Error);
        errln!("{p}");
    }
    if evaluation.non_positive > 0 {
        errln!(
            "note: {} predicted depths are at or behind the camera (z <= 0): counted as unpaired",
            evaluation.non_positive
        );
    }
    let text = match args.format {
        ReportFormat::Json => serde_json::to_string_pretty(&to_json(&evaluation))? + "\n",
        ReportFormat::Text => to_text(
            &evaluation,
            split.ids.len(),
            &split.name,
            source,
            config.objects,
        ),
    };
    write_stdout(&text)?;
    if let Some(dir) = &args.out {
        write_rows(dir, &split.ids, &evaluation.rows)?;
    }
    if errors > 0 {
        errln!(
            "kitti-prep depth-eval: {errors} errors: the lines and files named above were left out"
        );
        Ok(Outcome::DataErrors)
    } else {
        Ok(Outcome::Success)
    }
}
