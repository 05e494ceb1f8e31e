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
use crate::eval::rope3d::Rope3dScores;
use crate::eval::waymo_let::LetMetrics;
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
    /// The other benchmarks' figures asked for.
    pub benchmarks: BenchmarkMetrics,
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
    let (mut evaluations, oracles, missing, benchmarks) = match preds {
        Predictions::Dir(dir) => {
            let (run, run_problems) = load_run(dir, &setup, &truth)?;
            problems.extend(run_problems);
            let b = benchmark_metrics(config, &setup, &run.frames, Some(dir))?;
            (run.evaluations, run.oracles, run.missing, b)
        }
        Predictions::Parsed(by_frame) => {
            let (run, run_problems) = parsed_run(by_frame, &setup, &truth);
            problems.extend(run_problems);
            let b = benchmark_metrics(config, &setup, &run.frames, None)?;
            (run.evaluations, run.oracles, run.missing, b)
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
            let b = benchmark_metrics(config, &setup, &frames, None)?;
            (evaluations, oracles, 0, b)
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
        benchmarks,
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

/// The benchmark metrics beside KITTI's that `--metric` asks for, each
/// `None` when not asked for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BenchmarkMetrics {
    pub nuscenes: Option<NuScenesMetrics>,
    pub waymo_let: Option<LetMetrics>,
    pub rope3d: Option<Rope3dScores>,
}

impl BenchmarkMetrics {
    /// Each metric's JSON under its `--metric` name.
    pub fn json_entries(&self) -> Vec<(&'static str, serde_json::Value)> {
        let mut out = Vec::new();
        let to_json =
            |v: serde_json::Result<serde_json::Value>| v.unwrap_or(serde_json::Value::Null);
        if let Some(m) = &self.nuscenes {
            out.push(("nuscenes", to_json(serde_json::to_value(m))));
        }
        if let Some(m) = &self.waymo_let {
            out.push(("waymo-let", to_json(serde_json::to_value(m))));
        }
        if let Some(m) = &self.rope3d {
            out.push(("rope3d", to_json(serde_json::to_value(m))));
        }
        out
    }

    /// Each metric's text as its benchmark prints it, under a heading
    /// naming `run` (a result folder).
    pub fn text(&self, run: &str) -> String {
        let mut t = String::new();
        if let Some(m) = &self.nuscenes {
            t.push_str(&format!("\n==== nuScenes detection metrics: {run} ====\n"));
            t.push_str(&crate::eval::nuscenes::render(m));
        }
        if let Some(m) = &self.waymo_let {
            t.push_str(&format!(
                "\n==== Waymo camera-only LET metrics: {run} ====\n"
            ));
            t.push_str(&crate::eval::waymo_let::render(m));
        }
        if let Some(m) = &self.rope3d {
            t.push_str(&format!("\n==== Rope3D similarity scores: {run} ====\n"));
            t.push_str(&crate::eval::rope3d::render(m));
        }
        t
    }
}

/// The benchmark metrics `config` asks for, of a run's `frames` (read from
/// the result folder `dir`, when there is one): `eval`'s and
/// [`evaluate_split`]'s one rule.
pub fn benchmark_metrics(
    config: &EvalConfig,
    setup: &Setup,
    frames: &[Frame],
    dir: Option<&Path>,
) -> anyhow::Result<BenchmarkMetrics> {
    let wants = |m: MetricKind| config.metrics.contains(&m);
    // Independent of each other: side by side, so that each one's serial
    // parts overlap the others' parallel ones.
    let nuscenes = || -> anyhow::Result<Option<NuScenesMetrics>> {
        if !wants(MetricKind::Nuscenes) {
            return Ok(None);
        }
        crate::eval::nuscenes::evaluate(frames, &crate::eval::nuscenes::detection_name)
            .map(Some)
            .map_err(anyhow::Error::msg)
    };
    let waymo_let = || {
        wants(MetricKind::WaymoLet).then(|| {
            let (let_frames, levels_from) = waymo_let_frames(config, frames);
            crate::eval::waymo_let::evaluate(&let_frames, &levels_from)
        })
    };
    let rope3d = || -> anyhow::Result<Option<Rope3dScores>> {
        if !wants(MetricKind::Rope3d) {
            return Ok(None);
        }
        rope3d_scores(config, setup, dir).map(Some)
    };
    let (nuscenes, (waymo_let, rope3d)) = rayon::join(nuscenes, || rayon::join(waymo_let, rope3d));
    Ok(BenchmarkMetrics {
        nuscenes: nuscenes?,
        waymo_let,
        rope3d: rope3d?,
    })
}

/// Rope3D's scores of the result folder `dir`: read from the files as its
/// toolkit reads them (the boxes in the file's camera frame, rotation_y as
/// written, the frame's denorm plane), not from the levelled frames the
/// other metrics take.
fn rope3d_scores(
    config: &EvalConfig,
    setup: &Setup,
    dir: Option<&Path>,
) -> anyhow::Result<Rope3dScores> {
    use anyhow::Context as _;
    let dir = dir.context(
        "--metric rope3d reads result folders as Rope3D's toolkit does: give the detections as a folder",
    )?;
    let ds = &setup.dataset;
    let Some(ground) = ds.ground_path("x") else {
        anyhow::bail!(
            "--metric rope3d needs each frame's denorm plane: the profile '{}' has no ground-plane folder (the rope3d and dair-v2x profiles do)",
            config.profile.name
        );
    };
    let parent = |p: PathBuf| p.parent().map(Path::to_path_buf).unwrap_or_default();
    let denorm_dir = parent(ground);
    let calib_dir = config
        .calib
        .clone()
        .unwrap_or_else(|| parent(ds.calib_path("x")));
    let frames = crate::eval::rope3d::load_frames(
        &config.gt,
        dir,
        &calib_dir,
        &denorm_dir,
        &setup.split.ids,
        config.roi_masks.as_deref(),
    )?;
    Ok(crate::eval::rope3d::evaluate(
        &frames,
        crate::eval::rope3d::DEFAULT_IOU_THRESH,
    ))
}

/// The frames as Waymo's LET metric takes them: Car (or Vehicle),
/// Pedestrian and Cyclist; ground truth's levels from its lidar points
/// where the profile's 16th field holds them (Waymo's rule), else LEVEL_1
/// for what the profile's moderate level keeps and LEVEL_2 for the rest.
fn waymo_let_frames(
    config: &EvalConfig,
    frames: &[Frame],
) -> (Vec<crate::eval::waymo_let::LetFrame>, String) {
    use crate::eval::waymo_let::{LetFrame, LetObject, Level, WaymoType};
    use crate::kitti::difficulty::Difficulty;
    let levels = &config.profile.difficulty;
    let mut by_points = false;
    let out = frames
        .iter()
        .map(|f| LetFrame {
            ground_truth: f
                .ground_truth
                .iter()
                .filter_map(|g| {
                    let kind = WaymoType::of_class(g.class)?;
                    let level = match g.lidar_points {
                        Some(points) => {
                            by_points = true;
                            Level::of_lidar_points(points)?
                        }
                        None if Difficulty::Moderate.excludes_ground_truth_in(
                            levels,
                            g.truncation,
                            g.occlusion,
                            &g.bbox,
                        ) =>
                        {
                            Level::L2
                        }
                        None => Level::L1,
                    };
                    Some(LetObject::of_box(kind, &g.box3d, 0.0, level))
                })
                .collect(),
            detections: f
                .detections
                .iter()
                .filter_map(|d| {
                    let kind = WaymoType::of_class(d.class?)?;
                    Some(LetObject::of_box(kind, &d.box3d, d.score, Level::L1))
                })
                .collect(),
        })
        .collect();
    let levels_from = if by_points {
        "the lidar points in the box (none: not a target; 1-5: LEVEL_2; more: LEVEL_1)"
    } else {
        "the profile's moderate level (kept: LEVEL_1; the rest: LEVEL_2)"
    };
    (out, levels_from.to_string())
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
