//! Reading the label and result folders of the evaluations
//! (`eval`, `depth-eval`) frame by frame, every problem placed in its file
//! and line: one rule for both, so they see the same objects and
//! detections.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::eval::{detections_of, Detection, GroundTruth};
use crate::geometry::ground::GroundPlane;
use crate::kitti::calib::parse_calib_as;
use crate::kitti::dataset::Split;
use crate::kitti::label::{parse_labels_as, ScoreField};
use crate::kitti::profile::DatasetProfile;
use crate::kitti::results::result_line_errors;
use crate::kitti::{Dataset, Label, LabelFile, ObjectClass};
use crate::problem::{Problem, Severity};

/// Where named splits are looked up for a label folder: an `ImageSets`
/// folder beside it or one level higher (`training/label_2` ->
/// `ImageSets` next to `training`).
pub fn imagesets_for(gt: &Path, profile: &DatasetProfile) -> Option<PathBuf> {
    let parent = gt.parent()?;
    let sets = &profile.layout.imagesets_dir;
    let mut candidates = vec![parent.join(sets)];
    if let Some(grand) = parent.parent() {
        candidates.push(grand.join(sets));
    }
    candidates.into_iter().find(|p| p.is_dir())
}

/// One frame's ground truth as read: the objects with their line numbers.
pub struct LoadedTruth {
    /// Under a profile with ground planes, in the frame's levelled camera
    /// frame (`geometry::ground`), as its detections are compared.
    pub ground_truth: Vec<GroundTruth>,
    pub lines: Vec<usize>,
    pub problems: Vec<Problem>,
    /// The frame's ground plane, under a profile with them.
    pub plane: Option<GroundPlane>,
}

impl LoadedTruth {
    /// The frame's detections as its ground truth is compared: in its
    /// levelled camera frame where it has a tilted ground plane, so that
    /// the BEV and 3D overlaps are taken on that plane.
    pub fn level_detections(&self, mut detections: Vec<Detection>) -> Vec<Detection> {
        if let Some(plane) = self.plane.filter(|p| !p.is_level()) {
            for d in &mut detections {
                d.box3d = plane.level_box(&d.box3d);
            }
        }
        detections
    }
}

/// One frame's detections from one result folder, with line numbers.
#[derive(Default)]
pub struct LoadedResults {
    pub detections: Vec<Detection>,
    pub lines: Vec<usize>,
    pub problems: Vec<Problem>,
    pub missing: bool,
    /// Lines of a KITTI class not evaluated (DontCare, or a class not
    /// among the evaluated ones), by class name: kept among the detections
    /// (no class evaluates them; their alpha of -10 still switches AOS off,
    /// as in the devkit) but not checked by the line rules.
    pub not_evaluated: Vec<(ObjectClass, usize)>,
}

fn read_labels(
    path: &Path,
    score: ScoreField,
    profile: &DatasetProfile,
) -> Result<Option<LabelFile>, String> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(parse_labels_as(bytes, score, profile))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("cannot read: {e}")),
    }
}

fn error(path: &Path, id: &str, check: &'static str, msg: impl Into<String>) -> Problem {
    let mut p = Problem::new(Severity::Error, check, Some(path), msg);
    p.frame = Some(id.to_string());
    p
}

/// One frame's ground truth from the label folder `gt_dir`, read under
/// `profile`'s label rules.
pub fn load_truth(gt_dir: &Path, id: &str, profile: &DatasetProfile) -> LoadedTruth {
    let mut out = LoadedTruth {
        ground_truth: Vec::new(),
        lines: Vec::new(),
        problems: Vec::new(),
        plane: None,
    };
    if let Some(dir) = &profile.ground_dir {
        let data_dir = gt_dir.parent().unwrap_or(Path::new("."));
        let path = data_dir
            .join(dir)
            .join(format!("{id}.{}", profile.layout.text_ext));
        match crate::kitti::frame::read_ground(&path) {
            Ok(p) => out.plane = Some(p),
            Err(msg) => out.problems.push(error(&path, id, "ground_plane", msg)),
        }
    }
    let gt_path = gt_dir.join(format!("{id}.{}", profile.layout.text_ext));
    match read_labels(&gt_path, ScoreField::Optional, profile) {
        Ok(Some(f)) => {
            // Class names compared ignoring case, as the devkit compares
            // ground truth (strcasecmp) and as result files are read.
            let (folded, problems) = crate::kitti::results::fold_class_case(&f);
            out.problems = problems
                .into_iter()
                .map(|p| p.in_file(&gt_path, Some(id)))
                .collect();
            for (n, l) in f.objects() {
                let class = l
                    .class
                    .or_else(|| folded.iter().find(|(m, _)| *m == n).map(|&(_, c)| c));
                let Some(class) = class else { continue };
                let g = GroundTruth::from_label(&Label {
                    class: Some(class),
                    ..l.clone()
                })
                .map(|mut g| {
                    if let Some(plane) = out.plane.filter(|p| !p.is_level()) {
                        g.box3d = plane.level_box(&g.box3d);
                    }
                    g
                });
                out.ground_truth.extend(g);
                out.lines.push(n);
            }
        }
        Ok(None) => out.problems.push(error(
            &gt_path,
            id,
            "missing_file",
            "label file does not exist",
        )),
        Err(msg) => out.problems.push(error(&gt_path, id, "missing_file", msg)),
    }
    out
}

/// One frame's result file; `evaluated`: the classes evaluated, whose
/// lines the line rules check (other classes' lines are read and ignored,
/// as the devkit ignores them).
pub fn load_results(
    pred_dir: &Path,
    id: &str,
    evaluated: &[ObjectClass],
    profile: &DatasetProfile,
) -> LoadedResults {
    let pred_path = pred_dir.join(format!("{id}.txt"));
    match read_labels(&pred_path, ScoreField::Required, profile) {
        Ok(Some(f)) => results_of(&f, &pred_path, id, evaluated),
        Ok(None) => LoadedResults {
            missing: true,
            ..LoadedResults::default()
        },
        Err(msg) => LoadedResults {
            problems: vec![error(&pred_path, id, "missing_file", msg)],
            ..LoadedResults::default()
        },
    }
}

/// The detections eval scores of one parsed result file, its problems
/// placed in `file`: [`result_lines`].
pub fn results_of(
    f: &LabelFile,
    file: &Path,
    id: &str,
    evaluated: &[ObjectClass],
) -> LoadedResults {
    let lines = result_lines(f, evaluated);
    LoadedResults {
        detections: lines.detections,
        lines: lines.lines,
        problems: lines
            .problems
            .into_iter()
            .map(|p| p.in_file(file, Some(id)))
            .collect(),
        missing: false,
        not_evaluated: lines.not_evaluated,
    }
}

/// What the evaluation takes of a parsed result file, before its problems
/// are placed in a file.
pub struct ResultLines {
    /// The detections scored, in file order, and their lines.
    pub detections: Vec<Detection>,
    pub lines: Vec<usize>,
    /// The lines left out (each with an error among `problems`).
    pub rejected: Vec<usize>,
    pub problems: Vec<crate::problem::LineProblem>,
    /// As [`LoadedResults::not_evaluated`].
    pub not_evaluated: Vec<(ObjectClass, usize)>,
}

/// The result-line rules, once for `eval`, `show --pred`, `serve` and the
/// Python package's `evaluate_arrays`: class names compared ignoring case
/// as the devkit does; the rules `submit` applies (kitti::results: an
/// empty 2D box or a non-positive size is an error and the line is left
/// out, as the parser's bad lines are) on the lines of evaluated classes;
/// lines of other classes (DontCare among them) kept but not checked.
pub fn result_lines(f: &LabelFile, evaluated: &[ObjectClass]) -> ResultLines {
    let (detections, lines, mut problems) = detections_of(f);
    let mut line_errors = result_line_errors(f);
    let mut out = ResultLines {
        detections: Vec::new(),
        lines: Vec::new(),
        rejected: Vec::new(),
        problems: Vec::new(),
        not_evaluated: Vec::new(),
    };
    let mut ignored_lines = Vec::new();
    for (d, n) in detections.into_iter().zip(lines) {
        match d.class {
            Some(c) if !evaluated.contains(&c) => {
                ignored_lines.push(n);
                match out.not_evaluated.iter_mut().find(|(k, _)| *k == c) {
                    Some((_, count)) => *count += 1,
                    None => out.not_evaluated.push((c, 1)),
                }
            }
            _ if line_errors.iter().any(|p| p.line == Some(n)) => {
                out.rejected.push(n);
                continue;
            }
            _ => {}
        }
        out.detections.push(d);
        out.lines.push(n);
    }
    line_errors.retain(|p| !p.line.is_some_and(|n| ignored_lines.contains(&n)));
    problems.extend(line_errors);
    out.problems = problems;
    out
}

/// At most this many result files outside the split are named one by one;
/// the rest are counted in one more line.
const OUTSIDE_SPLIT_NAMED: usize = 10;

/// The result files (`*.txt`) in `pred_dir` for frames not in the split,
/// as warnings: they are not evaluated, so a misnamed file (`1.txt` for
/// `000001.txt`) or results against the wrong split do not pass unnoticed.
/// Not errors: evaluating a subset of a result folder (val results on a
/// smaller split) is ordinary, and the figures are those of the split.
pub fn results_outside_split(pred_dir: &Path, split: &Split) -> anyhow::Result<Vec<Problem>> {
    let ids: std::collections::HashSet<&str> = split.ids.iter().map(String::as_str).collect();
    let mut outside: Vec<PathBuf> = Vec::new();
    let entries = std::fs::read_dir(pred_dir)
        .with_context(|| format!("--pred {}: cannot list", pred_dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("--pred {}: cannot list", pred_dir.display()))?;
        let path = entry.path();
        let stem = path.file_stem().and_then(|s| s.to_str());
        let is_txt = path.extension().is_some_and(|e| e == "txt");
        // The listing's own file type: no stat per file (a split has
        // thousands), and a link to a result file still counts.
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        if is_txt && !is_dir && !stem.is_some_and(|s| ids.contains(s)) {
            outside.push(path);
        }
    }
    outside.sort();
    let mut problems: Vec<Problem> = outside
        .iter()
        .take(OUTSIDE_SPLIT_NAMED)
        .map(|path| {
            let stem = path.file_stem().unwrap_or_default().to_string_lossy();
            Problem::new(
                Severity::Warning,
                "frame",
                Some(path),
                format!(
                    "frame '{stem}' is not in split {}: this result file is not evaluated",
                    split.name
                ),
            )
        })
        .collect();
    if outside.len() > OUTSIDE_SPLIT_NAMED {
        problems.push(Problem::new(
            Severity::Warning,
            "frame",
            Some(pred_dir),
            format!(
                "{} more result files are for frames not in split {} (not evaluated)",
                outside.len() - OUTSIDE_SPLIT_NAMED,
                split.name
            ),
        ));
    }
    Ok(problems)
}

/// The dataset a label folder belongs to, for its splits and calibrations:
/// `calib/` beside the label folder unless `calib_dir` says otherwise, and
/// named splits found by [`imagesets_for`]. Evaluation never reads images.
pub fn label_dataset(
    gt: &Path,
    calib_dir: Option<&Path>,
    profile: &'static DatasetProfile,
) -> Dataset {
    let data_dir = gt.parent().unwrap_or(Path::new(".")).to_path_buf();
    Dataset {
        profile,
        label_dir: gt.to_path_buf(),
        calib_dir: calib_dir
            .map(Path::to_path_buf)
            .unwrap_or_else(|| data_dir.join(&profile.layout.calib_dir)),
        image_dir: data_dir.join(&profile.layout.image_dir),
        imagesets_dir: imagesets_for(gt, profile),
        data_dir,
        pngs: Default::default(),
    }
}

/// One frame's P2 (row-major 3x4), or the problem that keeps it from
/// being read (a missing file, a calib without a usable P2), placed in the
/// calib file.
pub fn load_p2(ds: &Dataset, id: &str) -> Result<[f64; 12], Vec<Problem>> {
    let path = ds.calib_path(id);
    let bytes = std::fs::read(&path).map_err(|e| {
        vec![error(
            &path,
            id,
            "missing_file",
            format!("cannot read: {e}"),
        )]
    })?;
    let (calib, problems) = parse_calib_as(&bytes, ds.profile.calibration);
    match calib.and_then(|c| c.p[2]) {
        Some(p2) => Ok(p2),
        None => {
            let mut errors: Vec<Problem> = problems
                .into_iter()
                .filter(|p| p.severity == Severity::Error)
                .map(|p| p.in_file(&path, Some(id)))
                .collect();
            if errors.is_empty() {
                errors.push(error(&path, id, "calib", "no usable P2"));
            }
            Err(errors)
        }
    }
}
