//! `kitti-prep eval`: KITTI AP of detector results against labels, with
//! the official devkit's rules. The flags become an [`EvalConfig`] once;
//! reading, evaluating and rendering are the library's (`crate::eval`:
//! [`files`](crate::eval::files), [`run`](crate::eval::run),
//! [`report`](crate::eval::report)); `docs/eval.md` has the agreement with
//! the devkit.

use std::path::{Path, PathBuf};

use clap::Args;
use rayon::prelude::*;

use super::args::{DatasetArgs, ReportFormat};
use super::Outcome;
use crate::errln;
use crate::eval::bootstrap::{bootstrap, Resampler};
use crate::eval::config::MetricKind;
use crate::eval::config::{DepthFilter, EvalConfig};
use crate::eval::curve::{R11Source, RecallPoints};
use crate::eval::files::{load_truth, LoadedTruth};
use crate::eval::oracle::OracleField;
use crate::eval::report::{matches_format, write_curves, write_matches, Report};
use crate::eval::run::{benchmark_metrics, load_run, BenchmarkMetrics, Run};
use crate::eval::DifficultyRules;
use crate::geometry::binning::parse_range;
use crate::io::write_stdout;
use crate::kitti::dataset::Split;
use crate::kitti::ObjectClass;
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

    /// Classes to evaluate, comma-separated: classes the profile evaluates
    /// (kitti: Car, Pedestrian, Cyclist; case does not matter for KITTI's
    /// names). Default: all of them.
    #[arg(
        long,
        value_name = "LIST",
        value_parser = crate::kitti::label::parse_class_option,
        value_delimiter = ','
    )]
    pub classes: Option<Vec<ObjectClass>>,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    /// The benchmarks' figures, comma-separated, from files read once:
    /// `kitti` (AP|R40, AP|R11), `nuscenes` (mAP, TP errors, NDS as
    /// nuscenes-devkit computes them), `waymo-let` (camera-only LET-3D-AP,
    /// APL, APH as waymo-open-dataset computes them), `rope3d` (ACS, AOS,
    /// AAS, AGS as Rope3D's eval_tools compute them); docs/eval.md. JSON
    /// with more than `kitti` has one key per metric. Default: the
    /// profile's (kitti: kitti; nuscenes: kitti,nuscenes; waymo:
    /// kitti,waymo-let; rope3d: kitti,rope3d).
    #[arg(long, value_enum, value_name = "METRICS", value_delimiter = ',')]
    pub metric: Option<Vec<MetricKind>>,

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
    #[arg(long, value_enum, default_value_t = R11Source::R40Steps)]
    pub r11: R11Source,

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
    #[arg(long, value_enum, default_value_t = RecallPoints::Devkit)]
    pub recall_points: RecallPoints,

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
    #[arg(long, value_enum, default_value_t = DepthFilter::Gt)]
    pub depth_filter: DepthFilter,

    /// IoU thresholds to evaluate every metric of every class at,
    /// comma-separated (e.g. `0.1,0.3,0.5,0.7`), in place of the two
    /// default ones (official and loose). JSON keys are the thresholds as
    /// written (`"0.7"`).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST", value_delimiter = ',', num_args = 1..)]
    pub iou: Vec<f64>,

    /// Which rules make the difficulty levels: `kitti` (height, occlusion
    /// and truncation, as the devkit), `height` (only the minimum 2D
    /// height of each level: 40 / 25 / 25 px, for labels whose occlusion
    /// and truncation are missing or on another scale, e.g. KITTI-360), or
    /// `none` (one level with every object of the class and every
    /// detection, e.g. for nuScenes-style labels converted to KITTI files;
    /// JSON lists then hold one value).
    #[arg(long, value_enum, default_value_t = DifficultyRules::Kitti)]
    pub difficulty: DifficultyRules,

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
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "S",
        default_value_t = 0,
        requires = "bootstrap"
    )]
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
    pub oracle: Vec<OracleField>,

    /// Calibration folder (NNNNNN.txt) for `--oracle depth` and
    /// `--roi-mask`; default `calib/` beside LABEL_DIR.
    #[arg(long, value_name = "DIR")]
    pub calib: Option<PathBuf>,

    /// Rope3D's region-of-interest masks for `--metric rope3d` (its
    /// eval_tools/mask/ folder): a frame's mask is the file whose name
    /// starts with the first number of its calibration's P2 line, and
    /// ground truth and results whose 2D box centre is not white in it (or
    /// above row 200) are left out, as its roi_filter.py does. Default: no
    /// ROI filter.
    #[arg(long, value_name = "DIR")]
    pub roi_mask: Option<PathBuf>,
}

impl EvalArgs {
    /// The evaluation these flags ask for (`--pred`, `--format`, `--out`,
    /// `--matches` and `--bootstrap` are the command's own).
    pub fn config(&self) -> anyhow::Result<EvalConfig> {
        let profile = self.dataset.profile()?;
        Ok(EvalConfig {
            gt: self.gt.clone(),
            split: self.split.clone(),
            classes: self
                .classes
                .clone()
                .unwrap_or_else(|| profile.evaluated_classes()),
            r11: self.r11,
            recall_points: self.recall_points,
            depth_bins: self.depth_bins.clone(),
            // The profile's benchmark ranges unless others are given.
            depth_ranges: if self.depth_ranges.is_empty() {
                profile.distance_ranges.clone()
            } else {
                self.depth_ranges.clone()
            },
            depth_filter: self.depth_filter,
            iou: self.iou.clone(),
            difficulty: self.difficulty,
            oracle: self.oracle.clone(),
            calib: self.calib.clone(),
            out: self.out.clone(),
            matches: self.matches.clone(),
            profile,
            metrics: match &self.metric {
                Some(m) => {
                    let mut once = Vec::new();
                    for k in m {
                        if !once.contains(k) {
                            once.push(*k);
                        }
                    }
                    once
                }
                None => crate::eval::config::default_metrics(profile),
            },
            roi_masks: self.roi_mask.clone(),
        })
    }
}

pub fn run(args: &EvalArgs) -> anyhow::Result<Outcome> {
    if let Some(n) = args.bootstrap {
        crate::limits::at_most("--bootstrap", n.into(), crate::limits::MAX_BOOTSTRAP)?;
    }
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
    let config = args.config()?;
    let setup = config.setup(&pred_dirs)?;
    if let Some(w) = duplicate_frames_warning(&setup.split) {
        errln!("{w}");
    }
    let (specs, options, option_sets, split) = (
        &setup.specs,
        setup.options,
        &setup.option_sets,
        &setup.split,
    );

    let truth: Vec<LoadedTruth> = split
        .ids
        .par_iter()
        .map(|id| load_truth(&args.gt, id, config.profile))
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
        if let Some(note) = not_evaluated_note(dir, &run.not_evaluated) {
            errln!("{note}");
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
    let benchmarks: Vec<BenchmarkMetrics> = runs
        .iter()
        .map(|r| benchmark_metrics(&config, &setup, &r.frames, Some(&r.dir)))
        .collect::<anyhow::Result<_>>()?;
    let kitti = config.metrics.contains(&MetricKind::Kitti);
    let text = match args.format {
        ReportFormat::Json if config.metrics == [MetricKind::Kitti] => {
            serde_json::to_string_pretty(&doc.json())? + "\n"
        }
        ReportFormat::Json => {
            let mut top = serde_json::Map::new();
            if kitti {
                top.insert("kitti".into(), doc.json());
            }
            // One key per metric; with several result folders, each key
            // holds a list in the folders' order.
            let per_run: Vec<Vec<(&str, serde_json::Value)>> =
                benchmarks.iter().map(|b| b.json_entries()).collect();
            for (k, (name, _)) in per_run[0].iter().enumerate() {
                let v = if several {
                    serde_json::Value::Array(per_run.iter().map(|r| r[k].1.clone()).collect())
                } else {
                    per_run[0][k].1.clone()
                };
                top.insert((*name).into(), v);
            }
            serde_json::to_string_pretty(&serde_json::Value::Object(top))? + "\n"
        }
        ReportFormat::Text => {
            let mut t = if kitti {
                doc.text(&split.name, setup.sweep)
            } else {
                String::new()
            };
            for (r, b) in runs.iter().zip(&benchmarks) {
                t.push_str(&b.text(&r.dir.display().to_string()));
            }
            t
        }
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

/// The note on the lines of classes not evaluated (read and ignored, as
/// the devkit ignores them), one per result folder.
fn not_evaluated_note(dir: &Path, counts: &[(ObjectClass, usize)]) -> Option<String> {
    if counts.is_empty() {
        return None;
    }
    let total: usize = counts.iter().map(|(_, n)| n).sum();
    let by_class: Vec<String> = counts
        .iter()
        .map(|(c, n)| format!("{} {n}", c.name()))
        .collect();
    Some(format!(
        "note: {}: {total} lines of classes not evaluated ({}): read and ignored, as the devkit ignores them",
        dir.display(),
        by_class.join(", ")
    ))
}

/// The warning on a split that lists a frame more than once (each copy is
/// evaluated, so the frame weighs twice), as `validate` gives it.
fn duplicate_frames_warning(split: &Split) -> Option<String> {
    let mut seen = std::collections::HashSet::new();
    let dups: Vec<&String> = split.ids.iter().filter(|id| !seen.insert(*id)).collect();
    let first = dups.first()?;
    Some(format!(
        "warning: split {}: {} frames listed more than once (the first '{first}'): each copy is evaluated",
        split.name,
        dups.len()
    ))
}
