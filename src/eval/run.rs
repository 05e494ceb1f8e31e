//! One evaluation run end to end: the label and result folders of a split
//! read ([`crate::eval::files`]), the frames evaluated (plain, by distance,
//! with oracles), nothing printed or written.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::eval::config::MetricKind;
use crate::eval::config::{EvalConfig, Section, Setup};
use crate::eval::files::{
    load_p2, load_results, load_truth, results_of, results_outside_split, LoadedResults,
    LoadedTruth,
};
use crate::eval::nuscenes::NuScenesMetrics;
use crate::eval::oracle::{substitute, OracleField};
use crate::eval::{evaluate_each, evaluate_each_3d_changed, Detection, Evaluation, Frame};
use crate::kitti::dataset::Split;
use crate::kitti::{LabelFile, ObjectClass};
use crate::problem::{Problem, Severity};

/// One result folder's frames and what was reported reading them.
pub struct Run {
    pub dir: PathBuf,
    pub frames: Vec<Frame>,
    /// Per frame, the line of each detection.
    pub det_lines: Vec<Vec<usize>>,
    /// Plain evaluation, then one per section (bin, range).
    pub evaluations: Vec<Evaluation>,
    /// Those of `--oracle`, each laid out as `evaluations`.
    pub oracles: Vec<OracleRun>,
    /// Frames without a result file (counted as without detections).
    pub missing: usize,
    /// Lines of classes not evaluated, by class, over the split's files.
    pub not_evaluated: Vec<(ObjectClass, usize)>,
}

/// Where the detections of an evaluation come from.
#[derive(Debug, Clone, Copy)]
pub enum Predictions<'a> {
    /// A result folder: one `NNNNNN.txt` per frame, a missing file meaning
    /// no detections.
    Dir(&'a Path),
    /// Result files given parsed, per frame id (the Python package's
    /// `evaluate_arrays` renders its rows as result lines): read by the
    /// rules of a result folder ([`result_lines`](crate::eval::files::result_lines)),
    /// their problems placed in `predictions of frame ID`. A frame absent from the
    /// map has no detections.
    Parsed(&'a std::collections::HashMap<String, LabelFile>),
    /// Detections computed in-process (the trainer's validation), taken as
    /// they are; a frame absent from the map has no detections.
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
    /// The metrics asked for (`EvalConfig::metrics`).
    pub metrics: Vec<MetricKind>,
    /// nuScenes' figures, when asked for.
    pub nuscenes: Option<NuScenesMetrics>,
}

impl EvalReport {
    /// The errors among [`EvalReport::problems`].
    pub fn errors(&self) -> usize {
        self.problems
            .iter()
            .filter(|p| p.severity == Severity::Error)
            .count()
    }
}

/// Reads the ground truth of `config.gt` and the detections of `preds`
/// over the split and evaluates them as `eval` does for one run; prints
/// and writes nothing (`--format`, `--out`,
/// `--matches` and `--bootstrap` are left to the caller).
pub fn evaluate_split(config: &EvalConfig, preds: Predictions) -> anyhow::Result<EvalReport> {
    let dirs: Vec<&Path> = match preds {
        Predictions::Dir(d) => vec![d],
        Predictions::Given(_) | Predictions::Parsed(_) => Vec::new(),
    };
    let setup = config.setup(&dirs)?;
    let truth: Vec<LoadedTruth> = setup
        .split
        .ids
        .par_iter()
        .map(|id| load_truth(&config.gt, id, config.profile))
        .collect();
    let mut problems: Vec<Problem> = truth.iter().flat_map(|t| t.problems.clone()).collect();
    let nuscenes_of = |frames: &[Frame]| nuscenes_metrics(config, frames);
    let (mut evaluations, oracles, missing, nuscenes) = match preds {
        Predictions::Dir(dir) => {
            let (run, run_problems) = load_run(dir, &setup, &truth)?;
            problems.extend(run_problems);
            let n = nuscenes_of(&run.frames)?;
            (run.evaluations, run.oracles, run.missing, n)
        }
        Predictions::Parsed(by_frame) => {
            let (run, run_problems) = parsed_run(by_frame, &setup, &truth);
            problems.extend(run_problems);
            let n = nuscenes_of(&run.frames)?;
            (run.evaluations, run.oracles, run.missing, n)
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
            let n = nuscenes_of(&frames)?;
            (evaluations, oracles, 0, n)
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
        metrics: config.metrics.clone(),
        nuscenes,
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

/// nuScenes' figures of a run's frames when `config` asks for them
/// (`--metric nuscenes`), `None` otherwise: `eval`'s and
/// [`evaluate_split`]'s one rule.
pub fn nuscenes_metrics(
    config: &EvalConfig,
    frames: &[Frame],
) -> anyhow::Result<Option<NuScenesMetrics>> {
    if !config.metrics.contains(&MetricKind::Nuscenes) {
        return Ok(None);
    }
    crate::eval::nuscenes::evaluate(frames, &crate::eval::nuscenes::detection_name)
        .map(Some)
        .map_err(anyhow::Error::msg)
}

/// Reads one result folder for the split's frames and evaluates it: the
/// run, and the problems found (its lines, its files outside the split).
pub fn load_run(
    dir: &Path,
    setup: &Setup,
    truth: &[LoadedTruth],
) -> anyhow::Result<(Run, Vec<Problem>)> {
    let evaluated: Vec<ObjectClass> = setup.specs.iter().map(|s| s.class).collect();
    let loaded: Vec<LoadedResults> = setup
        .split
        .ids
        .par_iter()
        .map(|id| load_results(dir, id, &evaluated, setup.dataset.profile))
        .collect();
    let (run, mut problems) = assemble_run(dir, loaded, setup, truth);
    problems.extend(results_outside_split(dir, &setup.split)?);
    Ok((run, problems))
}

/// [`load_run`] of result files given parsed by frame id.
fn parsed_run(
    by_frame: &std::collections::HashMap<String, LabelFile>,
    setup: &Setup,
    truth: &[LoadedTruth],
) -> (Run, Vec<Problem>) {
    let evaluated: Vec<ObjectClass> = setup.specs.iter().map(|s| s.class).collect();
    let loaded: Vec<LoadedResults> = setup
        .split
        .ids
        .par_iter()
        .map(|id| match by_frame.get(id) {
            Some(f) => results_of(
                f,
                Path::new(&format!("predictions of frame {id}")),
                id,
                &evaluated,
            ),
            None => LoadedResults::default(),
        })
        .collect();
    assemble_run(Path::new("predictions"), loaded, setup, truth)
}

/// The run of the detections read for every frame of the split.
fn assemble_run(
    dir: &Path,
    loaded: Vec<LoadedResults>,
    setup: &Setup,
    truth: &[LoadedTruth],
) -> (Run, Vec<Problem>) {
    let mut problems = Vec::new();
    let mut missing = 0;
    let mut not_evaluated: Vec<(ObjectClass, usize)> = Vec::new();
    let mut frames = Vec::with_capacity(loaded.len());
    let mut det_lines = Vec::with_capacity(loaded.len());
    for (l, t) in loaded.into_iter().zip(truth) {
        problems.extend(l.problems);
        missing += usize::from(l.missing);
        for (c, n) in l.not_evaluated {
            match not_evaluated.iter_mut().find(|(k, _)| *k == c) {
                Some((_, m)) => *m += n,
                None => not_evaluated.push((c, n)),
            }
        }
        frames.push(Frame {
            ground_truth: t.ground_truth.clone(),
            detections: t.level_detections(l.detections),
        });
        det_lines.push(l.lines);
    }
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
        not_evaluated,
    };
    (run, problems)
}
