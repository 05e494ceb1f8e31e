//! What an evaluation is asked to compute, as a plain value: the classes,
//! how recall is sampled, the evaluations by distance, the IoU thresholds,
//! the difficulty rules and the oracles. `kitti-prep eval` builds one from
//! its flags, the trainer and the Python package build one directly; the
//! checks ([`EvalConfig::setup`]) are written once, here.

use std::path::{Path, PathBuf};

use crate::eval::curve::{R11Source, RecallPoints};
use crate::eval::files::label_dataset;
use crate::eval::oracle::OracleField;
use crate::eval::{ClassSpec, DepthRange, DifficultyRules, Options};
use crate::geometry::binning::range_key;
use crate::io::{check_output, OutputKind};
use crate::kitti::dataset::Split;
use crate::kitti::profile::DatasetProfile;
use crate::kitti::{Dataset, ObjectClass};

/// Which side an evaluation by distance filters (`--depth-filter`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthFilter {
    /// Ground truth only (the rule of DEVIANT's per-distance devkits).
    #[default]
    Gt,
    /// Detections whose z is outside the bin are left out too (CLOCs').
    Both,
}

crate::value_names!(DepthFilter {
    "gt" => DepthFilter::Gt;
    "both" => DepthFilter::Both;
});

/// A benchmark's figures `eval` computes (`--metric`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetricKind {
    /// KITTI's AP|R40 and AP|R11 (2D, BEV, 3D, AOS), the devkit's.
    Kitti,
    /// nuScenes' mAP, TP errors and NDS, nuscenes-devkit's
    /// (`eval::nuscenes`).
    Nuscenes,
    /// Waymo's camera-only LET-3D-AP, -APL and -APH, waymo-open-dataset's
    /// (`eval::waymo_let`).
    WaymoLet,
    /// Rope3D's similarity scores (ACS, AOS, AAS, AGS, AGD4),
    /// rope3d-dataset-tools' `eval_tools` (`eval::rope3d`).
    Rope3d,
}

crate::value_names!(MetricKind {
    "kitti" => MetricKind::Kitti, help = "KITTI's AP (the devkit's evaluate_object.cpp)";
    "nuscenes" => MetricKind::Nuscenes, help = "nuScenes' mAP, TP errors and NDS (nuscenes-devkit 1.2.0's detection eval; docs/eval.md)";
    "waymo-let" => MetricKind::WaymoLet, help = "Waymo's camera-only LET-3D-AP, APL and APH (waymo-open-dataset's metrics; docs/eval.md)";
    "rope3d" => MetricKind::Rope3d, help = "Rope3D's ACS, AOS, AAS, AGS and AGD4 (rope3d-dataset-tools' eval_tools; docs/eval.md)";
});

/// One evaluation's configuration; [`EvalConfig::new`] gives `eval`'s
/// defaults (the flags' defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// The ground-truth label folder (`--gt`).
    pub gt: PathBuf,
    /// A split file or name (`--split`); `None`: every label file.
    pub split: Option<String>,
    /// The evaluated classes (`--classes`), each a class the profile
    /// evaluates.
    pub classes: Vec<ObjectClass>,
    pub r11: R11Source,
    pub recall_points: RecallPoints,
    /// `--depth-bins`: bin edges in metres.
    pub depth_bins: Vec<f64>,
    /// `--depth-ranges`: `(lo, hi]` ranges that may overlap.
    pub depth_ranges: Vec<(f64, f64)>,
    pub depth_filter: DepthFilter,
    /// `--iou`: thresholds in place of each class's official and loose ones.
    pub iou: Vec<f64>,
    pub difficulty: DifficultyRules,
    /// `--oracle`: the ground-truth substitutions to evaluate beside the
    /// plain run.
    pub oracle: Vec<OracleField>,
    /// `--calib`: the calibrations for `--oracle depth` (default `calib/`
    /// beside `gt`).
    pub calib: Option<PathBuf>,
    /// Where the run's curves go (`--out`), checked with the inputs before
    /// any file is read; `None`: nowhere.
    pub out: Option<PathBuf>,
    /// Where the run's `--matches` table goes, checked likewise.
    pub matches: Option<PathBuf>,
    /// The dataset's conventions (`--dataset`): label rules, evaluated
    /// classes and their thresholds, difficulty levels.
    pub profile: &'static DatasetProfile,
    /// The benchmarks' figures to compute (`--metric`), each once.
    pub metrics: Vec<MetricKind>,
    /// `--roi-mask`: the folder of Rope3D's region-of-interest masks for
    /// `--metric rope3d`; `None`: no ROI filter.
    pub roi_masks: Option<PathBuf>,
}

impl EvalConfig {
    /// `eval`'s defaults for the labels in `gt`: every label file, the
    /// KITTI profile's evaluated classes, the devkit's sampling and
    /// difficulty rules, no sections, no oracle.
    pub fn new(gt: impl Into<PathBuf>) -> EvalConfig {
        EvalConfig {
            gt: gt.into(),
            split: None,
            classes: DatasetProfile::kitti().evaluated_classes(),
            r11: R11Source::R40Steps,
            recall_points: RecallPoints::Devkit,
            depth_bins: Vec::new(),
            depth_ranges: Vec::new(),
            depth_filter: DepthFilter::Gt,
            iou: Vec::new(),
            difficulty: DifficultyRules::Kitti,
            oracle: Vec::new(),
            calib: None,
            out: None,
            matches: None,
            profile: DatasetProfile::kitti(),
            metrics: vec![MetricKind::Kitti],
            roi_masks: None,
        }
    }

    /// `self` under `profile`, with its evaluated classes.
    pub fn with_profile(mut self, profile: &'static DatasetProfile) -> EvalConfig {
        self.profile = profile;
        self.classes = profile.evaluated_classes();
        self.metrics = default_metrics(profile);
        self
    }
}

/// A profile's benchmark metrics (`metrics` of its file), KITTI's when
/// it names none or none known.
pub fn default_metrics(profile: &DatasetProfile) -> Vec<MetricKind> {
    use crate::names::Named as _;
    let named: Vec<MetricKind> = profile
        .metrics
        .iter()
        .filter_map(|n| MetricKind::from_name("metrics", n).ok())
        .collect();
    if named.is_empty() {
        vec![MetricKind::Kitti]
    } else {
        named
    }
}

/// The bins `(lo, hi]` of `--depth-bins`, checked.
pub(crate) fn depth_bins(edges: &[f64], filter: DepthFilter) -> anyhow::Result<Vec<DepthRange>> {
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
            filter_detections: filter == DepthFilter::Both,
        })
        .collect())
}

/// The ranges `(lo, hi]` of `--depth-ranges`, in the order given.
pub(crate) fn depth_ranges(
    ranges: &[(f64, f64)],
    filter: DepthFilter,
) -> anyhow::Result<Vec<DepthRange>> {
    let mut out: Vec<DepthRange> = Vec::new();
    for &(lo, hi) in ranges {
        let r = DepthRange {
            lo,
            hi,
            filter_detections: filter == DepthFilter::Both,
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
    pub fn group(&self) -> &'static str {
        match self.kind {
            SectionKind::Bin => "by_depth",
            SectionKind::Range => "by_range",
        }
    }

    pub fn heading(&self) -> String {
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

/// The JSON key of a bin: `lo-hi`, integers written without a fraction.
pub fn bin_key(r: &DepthRange) -> String {
    range_key(r.lo, r.hi)
}

/// The evaluated classes of `--classes`, each once, in the order given.
pub fn class_specs(
    classes: &[ObjectClass],
    profile: &DatasetProfile,
) -> anyhow::Result<Vec<ClassSpec>> {
    let mut out: Vec<ClassSpec> = Vec::new();
    for &class in classes {
        let Some(spec) = ClassSpec::of_profile(profile, class) else {
            let names: Vec<&str> = profile
                .evaluated_classes()
                .iter()
                .map(|c| c.name())
                .collect();
            anyhow::bail!(
                "--classes: '{}' is not an evaluated class ({}){}",
                class.name(),
                names.join(", "),
                if profile.is_kitti() {
                    String::new()
                } else {
                    format!(" of profile {}", profile.name)
                }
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

/// What every evaluation of one `eval` command line shares: the classes
/// with their thresholds, the options (plain, then one per depth bin) and
/// the split, checked.
pub struct Setup {
    pub specs: Vec<ClassSpec>,
    pub options: Options,
    /// `options`, then one per section of `sections`.
    pub option_sets: Vec<Options>,
    /// The bins of `--depth-bins`, then the ranges of `--depth-ranges`.
    pub sections: Vec<Section>,
    pub split: Split,
    /// `--iou` was given (tables titled by threshold only).
    pub sweep: bool,
    /// `--oracle`'s fields, each once, in the order given.
    pub oracles: Vec<OracleField>,
    /// The label folder's dataset (splits, calibrations).
    pub dataset: Dataset,
}

impl EvalConfig {
    /// The configuration checked (classes, thresholds, bins and ranges,
    /// the folders, the split): what every evaluation of it shares. The
    /// messages name the `eval` flag of each field.
    pub fn setup(&self, pred_dirs: &[&Path]) -> anyhow::Result<Setup> {
        let mut specs = class_specs(&self.classes, self.profile)?;
        if !self.iou.is_empty() {
            let mut ious: Vec<f64> = Vec::new();
            for &iou in &self.iou {
                // The devkit counts a match when the overlap is strictly above
                // the threshold, so at 1 nothing can match.
                if !(iou > 0.0 && iou < 1.0) {
                    anyhow::bail!(
                        "--iou: {} is not an overlap in (0, 1) (a match needs an overlap above it)",
                        crate::limits::num(iou)
                    );
                }
                if ious.contains(&iou) {
                    anyhow::bail!("--iou: {} given twice", crate::limits::num(iou));
                }
                ious.push(iou);
            }
            specs = specs.into_iter().map(|s| s.with_ious(&ious)).collect();
        }
        let sweep = !self.iou.is_empty();
        let options = Options {
            r11: self.r11,
            recall_points: self.recall_points,
            depth: None,
            difficulty: self.difficulty,
        };
        let bins = depth_bins(&self.depth_bins, self.depth_filter)?;
        let ranges = depth_ranges(&self.depth_ranges, self.depth_filter)?;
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
        for &o in &self.oracle {
            if !oracles.contains(&o) {
                oracles.push(o);
            }
        }
        if !self.gt.is_dir() {
            anyhow::bail!("--gt {}: not a directory", self.gt.display());
        }
        for dir in pred_dirs {
            if !dir.is_dir() {
                anyhow::bail!("--pred {}: not a directory", dir.display());
            }
        }
        let dataset = label_dataset(&self.gt, self.calib.as_deref(), self.profile);
        if oracles.contains(&OracleField::Depth) && !dataset.calib_dir.is_dir() {
            anyhow::bail!(
                "--oracle depth needs the calibrations: {} is not a directory (give --calib DIR)",
                dataset.calib_dir.display()
            );
        }
        let split = dataset.split(self.split.as_deref())?;
        if split.ids.is_empty() {
            anyhow::bail!("split '{}' has no frames", split.name);
        }
        if let Some(guess) = dataset.dialect_guess(&split.ids) {
            anyhow::bail!(
                "--gt {}: {}",
                self.gt.display(),
                guess.message(self.profile)
            );
        }
        // The outputs, checked before any file is read (`evaluate_split`,
        // the Python package's `evaluate`, comes through here too).
        let mut inputs = vec![self.gt.as_path(), dataset.calib_dir.as_path()];
        inputs.extend(pred_dirs.iter().copied());
        inputs.extend(split.file.as_deref());
        if let Some(out) = &self.out {
            check_output("--out", out, OutputKind::Dir, &inputs)?;
        }
        if let Some(m) = &self.matches {
            check_output("--matches", m, OutputKind::File, &inputs)?;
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
}

#[cfg(test)]
mod metric_name_tests {
    use super::MetricKind;
    use crate::names::Named as _;

    #[test]
    fn profile_files_take_exactly_the_metric_names() {
        let names: Vec<&str> = MetricKind::NAMES.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, crate::kitti::profile_file::METRIC_NAMES);
    }
}
