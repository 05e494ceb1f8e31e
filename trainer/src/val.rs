//! Validation while training (`fit --val-split`): the network in evaluation
//! mode on a split's images, decoded exactly as `predict` writes its result
//! files, and scored in process by the library's `eval` (no subprocess, no
//! files).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use candle_core::Device;
use kitti_prep::eval::config::EvalConfig;
use kitti_prep::eval::curve::{RecallPoints, Sampling};
use kitti_prep::eval::run::{evaluate_split, Predictions};
use kitti_prep::eval::{detections_of, Detection, Difficulty, Evaluation, Metric};
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::{Dataset, ObjectClass};

use crate::model::Network;
use crate::predict::{forward_frame, result_text};

/// Car AP|R40 at moderate difficulty and the official IoU (0.7) of one
/// evaluation, in percent; NaN where the evaluator gives none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValScores {
    pub car_2d: f64,
    pub car_bev: f64,
    pub car_3d: f64,
}

impl ValScores {
    /// The `log.csv` columns, in the order of [`ValScores::values`].
    pub const COLUMNS: [&'static str; 3] = [
        "val_car_2d_r40_mod",
        "val_car_bev_r40_mod",
        "val_car_3d_r40_mod",
    ];
    /// Their panel titles in the plot.
    pub const TITLES: [&'static str; 3] = [
        "val Car 2D AP|R40 mod",
        "val Car BEV AP|R40 mod",
        "val Car 3D AP|R40 mod",
    ];

    pub fn values(&self) -> [f64; 3] {
        [self.car_2d, self.car_bev, self.car_3d]
    }

    /// The figures of `e` (evaluated with Car among its classes).
    fn of(e: &Evaluation) -> ValScores {
        let car = e.classes.iter().find(|c| c.spec.class == ObjectClass::CAR);
        let ap = |m: Metric| {
            car.and_then(|c| c.ap(m, 0, Difficulty::Moderate, Sampling::R40))
                .unwrap_or(f64::NAN)
        };
        ValScores {
            car_2d: ap(Metric::TwoD),
            car_bev: ap(Metric::Bev),
            car_3d: ap(Metric::ThreeD),
        }
    }
}

/// A validation split: its frames, where their images and calibs are, and
/// the `eval` command line that scores them.
pub struct Validator {
    ds: Dataset,
    split_name: String,
    ids: Vec<String>,
    eval: EvalConfig,
    top_k: usize,
    threshold: f64,
}

impl Validator {
    /// The split `split` of the dataset at `root`, scored against `gt`
    /// (default: the root's `label_2`) as `kitti-prep eval --gt GT --split
    /// SPLIT_FILE --classes Car --recall-points R` would score the result
    /// files `predict` writes. The ground truth is read once here, so a
    /// label error stops the run before it trains.
    pub fn open(
        root: &Path,
        split: &str,
        gt: Option<&Path>,
        recall_points: RecallPoints,
    ) -> anyhow::Result<Validator> {
        let ds = Dataset::open(root).context("--val-root")?;
        let resolved = ds.split(Some(split)).context("--val-split")?;
        let Some(file) = resolved.file.clone() else {
            bail!("--val-split {split}: not a split file or name");
        };
        if resolved.ids.is_empty() {
            bail!("--val-split {split}: no frames");
        }
        let gt: PathBuf = gt.map(Path::to_path_buf).unwrap_or(ds.label_dir.clone());
        let file = file
            .to_str()
            .with_context(|| format!("--val-split {}: the path is not UTF-8", file.display()))?;
        let eval = EvalConfig {
            split: Some(file.to_string()),
            classes: vec![ObjectClass::CAR],
            recall_points,
            ..EvalConfig::new(gt)
        };
        let v = Validator {
            ds,
            split_name: resolved.name,
            ids: resolved.ids,
            eval,
            top_k: crate::predict::DEFAULT_TOP_K,
            threshold: crate::predict::DEFAULT_THRESHOLD,
        };
        let report = evaluate_split(&v.eval, Predictions::Given(&HashMap::new()))?;
        if report.errors() > 0 {
            let first: Vec<String> = report
                .problems
                .iter()
                .take(5)
                .map(|p| p.to_string())
                .collect();
            bail!(
                "--val-gt {}: {} errors in the ground truth, first: {}",
                v.eval.gt.display(),
                report.errors(),
                first.join("; ")
            );
        }
        Ok(v)
    }

    /// The split's name (the stem of its file).
    pub fn split_name(&self) -> &str {
        &self.split_name
    }

    /// Frames of the split.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Runs `net` (evaluation mode, running statistics) on every frame,
    /// decodes each as `predict` writes it (the result text is parsed back
    /// as `eval` reads a result file, so the figures are those of `eval` on
    /// `predict`'s files for the same weights) and evaluates.
    pub fn evaluate(&self, net: &Network, device: &Device) -> anyhow::Result<ValScores> {
        let mut by_frame: HashMap<String, Vec<Detection>> = HashMap::new();
        for id in &self.ids {
            let frame = forward_frame(net, &self.ds, id, device)
                .with_context(|| format!("validation frame {id}"))?;
            let text = result_text(net, &frame, self.top_k, self.threshold)?;
            let (detections, _, problems) =
                detections_of(&parse_labels(text.into_bytes(), ScoreField::Required));
            if let Some(p) = problems.first() {
                bail!(
                    "validation frame {id}: result line {} does not read back: {} ({})",
                    p.line.unwrap_or(0),
                    p.message,
                    p.field.as_deref().unwrap_or("-")
                );
            }
            by_frame.insert(id.clone(), detections);
        }
        let report = evaluate_split(&self.eval, Predictions::Given(&by_frame))?;
        Ok(ValScores::of(&report.evaluation))
    }
}
