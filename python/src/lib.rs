//! `kitti_prep._native`: the Rust half of the Python package `kitti_prep`.
//!
//! Thin on purpose: every rule and formula is the library's, reached the way
//! the CLI reaches it (the same parsers, `fix_box`, `encode_frame` and its
//! array table, `evaluate_split`). Keyword options become the library's
//! own configurations (`EvalConfig`, `TargetSettings`) with the library's
//! names for their values (`Named::from_name`), so an option means and
//! checks the same here as on the command line. The Python layer
//! (`kitti_prep/__init__.py`) checks arguments, names the arrays as MonoDLE
//! does and carries the documentation.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use numpy::prelude::*;
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyFileNotFoundError, PyIndexError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use kitti_prep::eval::config::{EvalConfig, MetricKind};
use kitti_prep::eval::oracle::OracleField;
use kitti_prep::eval::report::write_curves;
use kitti_prep::eval::run::{evaluate_split, Predictions};
use kitti_prep::geometry::augment::{AugmentSampler, DepthConvention};
use kitti_prep::geometry::binning::parse_range;
use kitti_prep::geometry::projection::{Camera, ClipMode, Divisor};
use kitti_prep::geometry::Rect;
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::checks::object_errors;
use kitti_prep::kitti::dataset::parse_size;
use kitti_prep::kitti::frame::load_frame;
use kitti_prep::kitti::label::{parse_labels, parse_labels_as, LabelFile, ScoreField};
use kitti_prep::kitti::profile::DatasetProfile;
use kitti_prep::kitti::repair::{fix_box, BoxFix, FixStatus};
use kitti_prep::kitti::{Dataset, ImageSizes, Label, ObjectClass};
use kitti_prep::names::Named;
use kitti_prep::problem::{Problem, Severity};
use kitti_prep::targets::arrays::{array_specs, encode_frame, ArraySpec, FrameInput};
use kitti_prep::targets::augment::seeded_samples;
use kitti_prep::targets::encode::{Augment, SampleSpec, TargetConfig};
use kitti_prep::targets::image::{read_rgb, warp_normalise};
use kitti_prep::targets::image_cache::ImageCache;
use kitti_prep::targets::settings::TargetSettings;

/// Columns of a label matrix, in file order without the type: what the
/// Python layer stacks from a `read_label` dict (a 15th column, the score,
/// for detections).
const LABEL_COLUMNS: usize = 14;

/// At most this many problems are spelled out in one exception.
const SHOWN_PROBLEMS: usize = 20;

fn value_error(e: anyhow::Error) -> PyErr {
    PyValueError::new_err(format!("{e:#}"))
}

fn not_found(path: &Path, what: &str) -> PyErr {
    PyFileNotFoundError::new_err((
        2i32,
        format!("{what} does not exist"),
        path.display().to_string(),
    ))
}

fn read_file(path: &Path, what: &str) -> PyResult<Vec<u8>> {
    std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            not_found(path, what)
        } else {
            PyOSError::new_err(format!("{}: cannot read {what}: {e}", path.display()))
        }
    })
}

/// One message for a list of problems: the first [`SHOWN_PROBLEMS`] as the
/// CLI prints them (`file:line: error[check]: field F: message`).
fn joined(problems: &[&Problem]) -> String {
    let mut lines: Vec<String> = problems
        .iter()
        .take(SHOWN_PROBLEMS)
        .map(|p| p.to_string())
        .collect();
    if problems.len() > SHOWN_PROBLEMS {
        lines.push(format!("... and {} more", problems.len() - SHOWN_PROBLEMS));
    }
    lines.join("\n")
}

/// `ValueError` when any problem is an error; the warnings otherwise.
fn raise_errors(problems: &[Problem]) -> PyResult<Vec<String>> {
    let errors: Vec<&Problem> = problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .collect();
    if !errors.is_empty() {
        return Err(PyValueError::new_err(joined(&errors)));
    }
    Ok(problems.iter().map(|p| p.to_string()).collect())
}

fn array2<'py>(py: Python<'py>, v: Vec<f64>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let rows = v.len() / cols;
    Ok(PyArray1::from_vec(py, v).reshape([rows, cols])?.into_any())
}

/// The objects of a label file as named arrays (one row per object line).
fn labels_dict<'py>(py: Python<'py>, objects: &[(usize, &Label)]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let col =
        |f: &dyn Fn(&Label) -> f64| -> Vec<f64> { objects.iter().map(|(_, l)| f(l)).collect() };
    let flat = |f: &dyn Fn(&Label) -> Vec<f64>| -> Vec<f64> {
        objects.iter().flat_map(|(_, l)| f(l)).collect()
    };
    let types: Vec<String> = objects.iter().map(|(_, l)| l.class_name.clone()).collect();
    d.set_item("type", types)?;
    d.set_item("truncated", PyArray1::from_vec(py, col(&|l| l.truncated)))?;
    let occluded: Vec<i64> = objects.iter().map(|(_, l)| l.occluded as i64).collect();
    d.set_item("occluded", PyArray1::from_vec(py, occluded))?;
    d.set_item("alpha", PyArray1::from_vec(py, col(&|l| l.alpha)))?;
    let bbox = flat(&|l| vec![l.bbox.x1, l.bbox.y1, l.bbox.x2, l.bbox.y2]);
    d.set_item("bbox", array2(py, bbox, 4)?)?;
    d.set_item("dimensions", array2(py, flat(&|l| vec![l.h, l.w, l.l]), 3)?)?;
    d.set_item("location", array2(py, flat(&|l| vec![l.x, l.y, l.z]), 3)?)?;
    d.set_item("rotation_y", PyArray1::from_vec(py, col(&|l| l.ry)))?;
    let score = col(&|l| l.score.unwrap_or(f64::NAN));
    d.set_item("score", PyArray1::from_vec(py, score))?;
    let lines: Vec<i64> = objects.iter().map(|(n, _)| *n as i64).collect();
    d.set_item("line", PyArray1::from_vec(py, lines))?;
    Ok(d)
}

/// Reads a label (or result) file with the parser of every command; with
/// `image_size`, also the per-object errors of `validate` that make
/// `targets` and `fix-boxes` skip an object. Errors raise `ValueError`;
/// warnings are returned.
#[pyfunction]
#[pyo3(signature = (path, results=false, image_size=None))]
fn read_label<'py>(
    py: Python<'py>,
    path: PathBuf,
    results: bool,
    image_size: Option<(u32, u32)>,
) -> PyResult<(Bound<'py, PyDict>, Vec<String>)> {
    let what = if results { "result file" } else { "label file" };
    let bytes = read_file(&path, what)?;
    let score = if results {
        ScoreField::Required
    } else {
        ScoreField::Optional
    };
    let f = parse_labels(bytes, score);
    let mut problems: Vec<Problem> = f
        .problems
        .iter()
        .cloned()
        .map(|p| p.in_file(&path, None))
        .collect();
    if let Some(size) = image_size {
        for (line, l) in f.objects().filter(|(_, l)| !l.is_dontcare()) {
            problems.extend(
                object_errors(l, line, size)
                    .into_iter()
                    .map(|p| p.in_file(&path, None)),
            );
        }
    }
    let warnings = raise_errors(&problems)?;
    let objects: Vec<(usize, &Label)> = f.objects().collect();
    Ok((labels_dict(py, &objects)?, warnings))
}

/// Reads a calibration file: every matrix present, by its KITTI name
/// (`P0`..`P3` 3x4, `R0_rect` 3x3, `Tr_velo_to_cam`, `Tr_imu_to_velo` 3x4).
#[pyfunction]
fn read_calib(py: Python<'_>, path: PathBuf) -> PyResult<(Bound<'_, PyDict>, Vec<String>)> {
    let bytes = read_file(&path, "calib file")?;
    let (calib, problems) = parse_calib(&bytes);
    let problems: Vec<Problem> = problems
        .into_iter()
        .map(|p| p.in_file(&path, None))
        .collect();
    let warnings = raise_errors(&problems)?;
    let Some(calib) = calib else {
        return Err(PyValueError::new_err(format!(
            "{}: error[calib_key]: field P2: no usable P2",
            path.display()
        )));
    };
    let d = PyDict::new(py);
    for (k, p) in calib.p.iter().enumerate() {
        if let Some(p) = p {
            d.set_item(format!("P{k}"), array2(py, p.to_vec(), 4)?)?;
        }
    }
    if let Some(r) = calib.r0_rect {
        d.set_item("R0_rect", array2(py, r.to_vec(), 3)?)?;
    }
    if let Some(t) = calib.tr_velo_to_cam {
        d.set_item("Tr_velo_to_cam", array2(py, t.to_vec(), 4)?)?;
    }
    if let Some(t) = calib.tr_imu_to_velo {
        d.set_item("Tr_imu_to_velo", array2(py, t.to_vec(), 4)?)?;
    }
    Ok((d, warnings))
}

/// Labels from the Python layer's matrix (`LABEL_COLUMNS` columns in file
/// order, a score column after them when `with_score`).
fn labels_from(
    types: &[String],
    values: &PyReadonlyArray2<f64>,
    with_score: bool,
) -> PyResult<Vec<Label>> {
    let cols = LABEL_COLUMNS + usize::from(with_score);
    let shape = values.shape();
    if shape[1] != cols || shape[0] != types.len() {
        return Err(PyValueError::new_err(format!(
            "label matrix of shape {shape:?} for {} types: expected ({}, {cols})",
            types.len(),
            types.len()
        )));
    }
    let v = values.as_slice()?;
    Ok(types
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let r = &v[i * cols..(i + 1) * cols];
            Label {
                class_name: name.clone(),
                class: ObjectClass::from_name(name),
                truncated: r[0],
                occluded: r[1] as i32,
                alpha: r[2],
                bbox: Rect::new(r[3], r[4], r[5], r[6]),
                h: r[7],
                w: r[8],
                l: r[9],
                x: r[10],
                y: r[11],
                z: r[12],
                ry: r[13],
                score: with_score.then(|| r[14]),
                lidar_points: None,
                two_d_only: false,
                truncation_state: false,
            }
        })
        .collect())
}

fn camera(p2: &[f64], projection: &str) -> PyResult<Camera> {
    let p2: [f64; 12] = p2
        .try_into()
        .map_err(|_| PyValueError::new_err("P2 must hold 12 values (3x4)"))?;
    let divisor = Divisor::from_name("projection", projection).map_err(PyValueError::new_err)?;
    Ok(Camera::from_row_major(&p2, divisor))
}

/// The fix-boxes repair of every object: `fix_box`, with fix-boxes' rule
/// that DontCare lines and lines with an error of `validate` keep their
/// annotated box.
#[pyfunction]
#[pyo3(signature = (types, values, lines, p2, image_size, clip, near, projection))]
#[allow(clippy::too_many_arguments)]
fn projected_boxes<'py>(
    py: Python<'py>,
    types: Vec<String>,
    values: PyReadonlyArray2<'py, f64>,
    lines: Vec<usize>,
    p2: Vec<f64>,
    image_size: (u32, u32),
    clip: &str,
    near: f64,
    projection: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let labels = labels_from(&types, &values, false)?;
    let cam = camera(&p2, projection)?;
    let clip = ClipMode::from_name("clip", clip).map_err(PyValueError::new_err)?;
    let (mut boxes, mut fitted, mut status, mut near_clipped) = (vec![], vec![], vec![], vec![]);
    for (k, l) in labels.iter().enumerate() {
        let line = lines.get(k).copied().unwrap_or(k + 1);
        let fix = if l.is_dontcare() {
            None
        } else if !object_errors(l, line, image_size).is_empty() {
            Some(BoxFix {
                rect: None,
                status: FixStatus::KeptInvalidLabel,
                near_clipped: false,
            })
        } else {
            Some(fix_box(l, &cam, image_size, clip, near))
        };
        let r = fix.and_then(|f| f.rect).unwrap_or(l.bbox);
        boxes.extend([r.x1, r.y1, r.x2, r.y2]);
        fitted.push(fix.is_some_and(|f| f.rect.is_some()));
        status.push(fix.map_or("dontcare", |f| f.status.as_str()));
        near_clipped.push(fix.is_some_and(|f| f.near_clipped));
    }
    let d = PyDict::new(py);
    d.set_item("boxes", array2(py, boxes, 4)?)?;
    d.set_item("fitted", PyArray1::from_vec(py, fitted))?;
    d.set_item("status", status)?;
    d.set_item("near_clipped", PyArray1::from_vec(py, near_clipped))?;
    Ok(d)
}

/// Keyword options from Python, taken by name; a key left over at the end
/// is not an option (`TypeError`, as Python's own for an unknown keyword).
struct Options<'py> {
    what: &'static str,
    given: Vec<(String, Bound<'py, PyAny>)>,
    known: Vec<&'static str>,
}

impl<'py> Options<'py> {
    fn new(what: &'static str, dict: &Bound<'py, PyDict>) -> PyResult<Self> {
        let mut given = Vec::with_capacity(dict.len());
        for (k, v) in dict.iter() {
            given.push((k.extract::<String>()?, v));
        }
        Ok(Options {
            what,
            given,
            known: Vec::new(),
        })
    }

    /// The value of `key`; `None` when absent or `None`.
    fn raw(&mut self, key: &'static str) -> Option<Bound<'py, PyAny>> {
        self.known.push(key);
        let i = self.given.iter().position(|(k, _)| k == key)?;
        let (_, v) = self.given.remove(i);
        (!v.is_none()).then_some(v)
    }

    fn wrong_type(&self, key: &str, expected: &str) -> PyErr {
        PyTypeError::new_err(format!("{}(): {key} must be {expected}", self.what))
    }

    fn string(&mut self, key: &'static str) -> PyResult<Option<String>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => v
                .extract::<String>()
                .map(Some)
                .map_err(|_| self.wrong_type(key, "a string")),
        }
    }

    /// A string, or a sequence of strings.
    fn strings(&mut self, key: &'static str) -> PyResult<Option<Vec<String>>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => match v.extract::<String>() {
                Ok(one) => Ok(Some(vec![one])),
                Err(_) => v
                    .extract::<Vec<String>>()
                    .map(Some)
                    .map_err(|_| self.wrong_type(key, "a string or a sequence of strings")),
            },
        }
    }

    fn floats(&mut self, key: &'static str) -> PyResult<Option<Vec<f64>>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => v
                .extract::<Vec<f64>>()
                .map(Some)
                .map_err(|_| self.wrong_type(key, "a sequence of numbers")),
        }
    }

    fn float(&mut self, key: &'static str) -> PyResult<Option<f64>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => v
                .extract::<f64>()
                .map(Some)
                .map_err(|_| self.wrong_type(key, "a number")),
        }
    }

    fn count(&mut self, key: &'static str) -> PyResult<Option<u64>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => v
                .extract::<u64>()
                .map(Some)
                .map_err(|_| self.wrong_type(key, "a non-negative integer")),
        }
    }

    fn flag(&mut self, key: &'static str) -> PyResult<bool> {
        match self.raw(key) {
            None => Ok(false),
            Some(v) => v
                .extract::<bool>()
                .map_err(|_| self.wrong_type(key, "True or False")),
        }
    }

    fn path(&mut self, key: &'static str) -> PyResult<Option<PathBuf>> {
        match self.raw(key) {
            None => Ok(None),
            Some(v) => v
                .extract::<PathBuf>()
                .map(Some)
                .map_err(|_| self.wrong_type(key, "a path")),
        }
    }

    /// A value of a named library type (`"hull"`, `"3d"`, ...).
    fn named<T: Named>(&mut self, key: &'static str) -> PyResult<Option<T>> {
        self.string(key)?
            .map(|s| T::from_name(key, &s).map_err(PyValueError::new_err))
            .transpose()
    }

    /// `(width, height)` or `"WxH"`, read as the CLI reads `WxH`.
    fn size(&mut self, key: &'static str) -> PyResult<Option<(u32, u32)>> {
        let Some(v) = self.raw(key) else {
            return Ok(None);
        };
        let text = match v.extract::<String>() {
            Ok(s) => s,
            Err(_) => {
                let pair = v.extract::<(u64, u64)>().ok().or_else(|| {
                    let v = v.extract::<Vec<u64>>().ok()?;
                    (v.len() == 2).then(|| (v[0], v[1]))
                });
                let (w, h) =
                    pair.ok_or_else(|| self.wrong_type(key, "(width, height) or 'WxH'"))?;
                format!("{w}x{h}")
            }
        };
        parse_size(&text)
            .map(Some)
            .map_err(|e| PyValueError::new_err(format!("{key}: {e}")))
    }

    /// Ranges `(lo, hi)` or `"lo-hi"`, read as the CLI reads `lo-hi`.
    fn ranges(&mut self, key: &'static str) -> PyResult<Option<Vec<(f64, f64)>>> {
        let Some(v) = self.raw(key) else {
            return Ok(None);
        };
        let texts: Vec<String> = if let Ok(one) = v.extract::<String>() {
            vec![one]
        } else if let Ok(pair) = v.extract::<(f64, f64)>() {
            vec![format!("{}-{}", pair.0, pair.1)]
        } else if let Some(pair) = v.extract::<Vec<f64>>().ok().filter(|p| p.len() == 2) {
            vec![format!("{}-{}", pair[0], pair[1])]
        } else if let Ok(many) = v.extract::<Vec<String>>() {
            many
        } else if let Ok(pairs) = v.extract::<Vec<(f64, f64)>>() {
            pairs.iter().map(|(lo, hi)| format!("{lo}-{hi}")).collect()
        } else {
            return Err(self.wrong_type(key, "'lo-hi', (lo, hi) or a sequence of them"));
        };
        texts
            .iter()
            .map(|t| parse_range(t).map_err(|e| PyValueError::new_err(format!("{key}: {e}"))))
            .collect::<PyResult<Vec<_>>>()
            .map(Some)
    }

    fn classes(&mut self, key: &'static str) -> PyResult<Option<Vec<ObjectClass>>> {
        self.strings(key)?
            .map(|names| {
                names
                    .iter()
                    .map(|n| {
                        kitti_prep::kitti::label::parse_class_option(n)
                            .map_err(|e| PyValueError::new_err(format!("{key}: {e}")))
                    })
                    .collect::<PyResult<Vec<_>>>()
            })
            .transpose()
    }

    /// Refuses the keys no getter asked for.
    fn finish(self) -> PyResult<()> {
        let Some((key, _)) = self.given.first() else {
            return Ok(());
        };
        let mut known = self.known.clone();
        known.sort_unstable();
        Err(PyTypeError::new_err(format!(
            "{}() got an unexpected keyword argument '{key}'; options: {}",
            self.what,
            known.join(", ")
        )))
    }
}

/// `dataset=`: a built-in profile's name or a profile file, as
/// `--dataset`; KITTI's when absent.
fn dataset_profile(options: &mut Options) -> PyResult<&'static DatasetProfile> {
    match options.string("dataset")? {
        None => Ok(DatasetProfile::kitti()),
        Some(spec) => DatasetProfile::resolve(&spec).map_err(value_error),
    }
}

/// The evaluation the options ask for: `kitti-prep eval`'s flags of the
/// same names (underscores for dashes), checked by the library when it
/// runs.
fn eval_config(gt: PathBuf, options: &mut Options) -> PyResult<EvalConfig> {
    let profile = dataset_profile(options)?;
    let mut c = EvalConfig::new(gt).with_profile(profile);
    c.split = options.string("split")?;
    if let Some(classes) = options.classes("classes")? {
        c.classes = classes;
    }
    if let Some(v) = options.named("r11")? {
        c.r11 = v;
    }
    if let Some(v) = options.named("recall_points")? {
        c.recall_points = v;
    }
    c.depth_bins = options.floats("depth_bins")?.unwrap_or_default();
    // The profile's benchmark ranges unless others are given, as `eval`.
    c.depth_ranges = options
        .ranges("depth_ranges")?
        .unwrap_or_else(|| profile.distance_ranges.clone());
    if let Some(v) = options.named("depth_filter")? {
        c.depth_filter = v;
    }
    c.iou = options.floats("iou")?.unwrap_or_default();
    if let Some(v) = options.named("difficulty")? {
        c.difficulty = v;
    }
    if let Some(names) = options.strings("oracle")? {
        c.oracle = names
            .iter()
            .map(|n| OracleField::from_name("oracle", n).map_err(PyValueError::new_err))
            .collect::<PyResult<_>>()?;
    }
    if let Some(names) = options.strings("metric")? {
        c.metrics = names
            .iter()
            .map(|n| MetricKind::from_name("metric", n).map_err(PyValueError::new_err))
            .collect::<PyResult<_>>()?;
        c.metrics.dedup();
    }
    c.calib = options.path("calib")?;
    c.roi_masks = options.path("roi_mask")?;
    c.out = options.path("out")?;
    Ok(c)
}

type EvalOutput = (String, Vec<String>, Vec<String>, usize);

fn run_eval(py: Python<'_>, config: &EvalConfig, preds: Predictions) -> PyResult<EvalOutput> {
    py.detach(|| -> anyhow::Result<EvalOutput> {
        let report = evaluate_split(config, preds)?;
        if let Some(dir) = &config.out {
            write_curves(&report.evaluation, dir)?;
        }
        let (errors, warnings): (Vec<&Problem>, Vec<&Problem>) = report
            .problems
            .iter()
            .partition(|p| p.severity == Severity::Error);
        Ok((
            serde_json::to_string(&report.json())?,
            errors.iter().map(|p| p.to_string()).collect(),
            warnings.iter().map(|p| p.to_string()).collect(),
            report.missing,
        ))
    })
    .map_err(value_error)
}

/// `kitti-prep eval --gt GT --pred PRED --format json` with the options
/// as its flags: (the JSON document, the errors and the warnings of the
/// files read, frames without a result file).
#[pyfunction]
fn evaluate(
    py: Python<'_>,
    gt: PathBuf,
    pred: PathBuf,
    options: &Bound<'_, PyDict>,
) -> PyResult<EvalOutput> {
    let mut opts = Options::new("evaluate", options)?;
    let config = eval_config(gt, &mut opts)?;
    opts.finish()?;
    run_eval(py, &config, Predictions::Dir(&pred))
}

/// One result line for a row of the Python layer's matrix: the row's
/// values written back in the label format (shortest round-trip decimals,
/// so the parser reads back exactly these numbers), for the parser and the
/// result-line rules of a result file to read.
fn result_line(id: &str, row: usize, class: &str, values: &[f64]) -> PyResult<String> {
    if class.is_empty() || class.chars().any(char::is_whitespace) {
        return Err(PyValueError::new_err(format!(
            "predictions of frame {id}, row {row}: field type: '{class}' is not a class name"
        )));
    }
    let mut line = class.to_string();
    for (k, v) in values.iter().enumerate() {
        line.push(' ');
        if k == 1 {
            // occluded: an integer field that no evaluation reads of a
            // detection; any value is taken, as documented.
            line.push_str(&(if v.is_finite() { *v as i64 } else { 0 }).to_string());
        } else {
            line.push_str(&v.to_string());
        }
    }
    line.push('\n');
    Ok(line)
}

/// As [`evaluate`], with the detections given per frame id: (types, an
/// `N x 15` label matrix whose last column is the score). Each frame's
/// rows are read as the lines of its result file, by the same parser and
/// result-line rules (problems named `predictions of frame ID:ROW`).
#[pyfunction]
fn evaluate_arrays<'py>(
    py: Python<'py>,
    gt: PathBuf,
    predictions: HashMap<String, (Vec<String>, PyReadonlyArray2<'py, f64>)>,
    options: &Bound<'py, PyDict>,
) -> PyResult<EvalOutput> {
    let mut opts = Options::new("evaluate_arrays", options)?;
    let mut config = eval_config(gt, &mut opts)?;
    opts.finish()?;
    // Rope3D's scores read result folders (the files as its toolkit reads
    // them): by default, arrays get the profile's other metrics.
    if !options.contains("metric")? {
        config.metrics.retain(|m| *m != MetricKind::Rope3d);
        if config.metrics.is_empty() {
            config.metrics.push(MetricKind::Kitti);
        }
    }
    let cols = LABEL_COLUMNS + 1;
    let mut files: HashMap<String, LabelFile> = HashMap::with_capacity(predictions.len());
    for (id, (types, values)) in &predictions {
        let shape = values.shape();
        if shape[1] != cols || shape[0] != types.len() {
            return Err(PyValueError::new_err(format!(
                "predictions of frame {id}: label matrix of shape {shape:?} for {} types: expected ({}, {cols})",
                types.len(),
                types.len()
            )));
        }
        let v = values.as_slice()?;
        let mut text = String::new();
        for (row, class) in types.iter().enumerate() {
            text.push_str(&result_line(
                id,
                row,
                class,
                &v[row * cols..(row + 1) * cols],
            )?);
        }
        files.insert(
            id.clone(),
            parse_labels_as(text.into_bytes(), ScoreField::Required, config.profile),
        );
    }
    run_eval(py, &config, Predictions::Parsed(&files))
}

/// What the encoder options ask for: `kitti-prep targets`' flags of the
/// same names (underscores for dashes) as the library's
/// [`TargetSettings`], with `maps`, `image_size` and `image_sizes`.
type TargetOptions = (TargetSettings, bool, Option<(u32, u32)>, Option<PathBuf>);

fn target_options(o: &mut Options) -> PyResult<TargetOptions> {
    let profile = dataset_profile(o)?;
    let mut s = TargetSettings {
        classes: profile.heatmap_classes.clone(),
        profile,
        ..TargetSettings::default()
    };
    if let Some(v) = o.size("resolution")? {
        s.resolution = v;
    }
    if let Some(v) = o.count("stride")? {
        s.stride = u32::try_from(v).map_err(|_| PyValueError::new_err("stride: too large"))?;
    }
    if let Some(v) = o.classes("classes")? {
        s.classes = v;
    }
    if let Some(v) = o.named("center")? {
        s.center = v;
    }
    if let Some(v) = o.named("boxes")? {
        s.boxes = v;
    }
    if let Some(v) = o.count("max_objects")? {
        s.max_objects = usize::try_from(v).unwrap_or(usize::MAX);
    }
    if let Some(v) = o.ranges("depth_range")? {
        let [range] = v.as_slice() else {
            return Err(PyValueError::new_err("depth_range: one range (lo, hi)"));
        };
        s.depth_range = *range;
    }
    if let Some(v) = o.named("mean_size")? {
        s.mean_size = v;
    }
    if let Some(v) = o.named("cell_rounding")? {
        s.cell_rounding = v;
    }
    s.merge_classes = o.flag("merge_classes")?;
    s.keep_unknown_difficulty = o.flag("keep_unknown_difficulty")?;
    if let Some(v) = o.named("clip")? {
        s.clip = v;
    }
    if let Some(v) = o.float("near")? {
        s.near = v;
    }
    let maps = o.flag("maps")?;
    let image_size = o.size("image_size")?;
    let image_sizes = o.path("image_sizes")?;
    Ok((s, maps, image_size, image_sizes))
}

/// Why a sample could not be built.
enum SampleError {
    NotFound(PathBuf, &'static str),
    Invalid(String),
}

/// One sample: the normalised image (when loaded) and one little-endian
/// slab per array of the table.
struct Sample {
    image: Option<Vec<f32>>,
    slabs: Vec<Vec<u8>>,
}

/// The targets of `kitti-prep targets` frame by frame, with the network
/// input image: the native half of `kitti_prep.Dataset`.
#[pyclass(frozen, module = "kitti_prep._native")]
struct NativeDataset {
    ds: Dataset,
    ids: Vec<String>,
    sizes: ImageSizes,
    cfg: TargetConfig,
    specs: Vec<&'static ArraySpec>,
    load_images: bool,
    convention: DepthConvention,
    /// Decoded images (`kitti-prep cache-images`), read instead of the PNGs.
    cache: Option<ImageCache>,
}

/// How an item is augmented.
#[derive(Debug, Clone, Copy)]
enum Augmentation {
    /// The plain resize of `kitti-prep targets`.
    None,
    /// Copy `copy` of `kitti-prep targets --augment N --seed seed` (the
    /// library's seeded MonoDLE sampler, keyed by the frame id).
    Seeded { seed: u64, copy: u64 },
    /// These parameters.
    Params {
        flip: bool,
        scale: f64,
        shift: (f64, f64),
    },
}

impl NativeDataset {
    fn sample(&self, id: &str, size: (u32, u32), how: Augmentation) -> SampleSpec {
        let output = self.cfg.input;
        let augment = match how {
            Augmentation::None => Augment::none(output),
            Augmentation::Seeded { seed, copy } => {
                let all =
                    seeded_samples(&AugmentSampler::default(), seed, id, size, output, copy + 1);
                all[copy as usize]
            }
            Augmentation::Params { flip, scale, shift } => Augment {
                flip,
                scale,
                shift,
                output,
            },
        };
        SampleSpec {
            augment,
            convention: self.convention,
        }
    }

    fn build(&self, id: &str, how: Augmentation) -> Result<Sample, SampleError> {
        let frame = load_frame(&self.ds, id, &self.sizes);
        let parts = frame.parts().map_err(|problems| {
            if let Some(p) = problems.iter().find(|p| p.check == "missing_file") {
                let what = if p.message.starts_with("calib") {
                    "calib file"
                } else {
                    "label file"
                };
                return SampleError::NotFound(p.file.clone().unwrap_or_default(), what);
            }
            SampleError::Invalid(joined(&problems.iter().collect::<Vec<_>>()))
        })?;
        let sample = self.sample(id, parts.size, how);
        let (slabs, _) = encode_frame(FrameInput::from(parts), &sample, &self.cfg, &self.specs);
        let image = if self.load_images {
            let path = self.ds.image_path(id);
            if !self.ds.pngs.contains(id) {
                return Err(SampleError::NotFound(path, "image"));
            }
            let invalid = |e: anyhow::Error| SampleError::Invalid(format!("{e:#}"));
            match &self.cache {
                Some(cache) => {
                    let (w, h, rgb) = cache.rgb(id, &path).map_err(invalid)?;
                    Some(warp_normalise(w, h, rgb, &sample.transform((w, h))))
                }
                None => {
                    let (w, h, rgb) = read_rgb(&path).map_err(invalid)?;
                    Some(warp_normalise(w, h, &rgb, &sample.transform((w, h))))
                }
            }
        } else {
            None
        };
        Ok(Sample { image, slabs })
    }
}

type ArrayEntry<'py> = (
    &'static str,
    &'static str,
    Vec<usize>,
    Bound<'py, PyArray1<u8>>,
);

#[pymethods]
impl NativeDataset {
    /// The frames of `split` of the dataset at `root`, encoded with the
    /// options of `kitti-prep targets` of the same names
    /// ([`target_options`]). `image_cache`: a file of `kitti-prep
    /// cache-images` holding the split's decoded images.
    #[new]
    #[pyo3(signature = (root, split, options, load_images, convention, image_cache=None))]
    fn new(
        root: PathBuf,
        split: String,
        options: &Bound<'_, PyDict>,
        load_images: bool,
        convention: &str,
        image_cache: Option<PathBuf>,
    ) -> PyResult<Self> {
        let convention =
            DepthConvention::from_name("depth", convention).map_err(PyValueError::new_err)?;
        let mut opts = Options::new("Dataset", options)?;
        let (settings, maps, image_size, image_sizes) = target_options(&mut opts)?;
        opts.finish()?;
        let cfg = settings.encoder().map_err(value_error)?;
        if !root.exists() {
            return Err(not_found(&root, "dataset root"));
        }
        let (ds, split) =
            Dataset::open_split(&root, settings.profile, Some(&split)).map_err(value_error)?;
        if let Some(t) = &image_sizes {
            if !t.exists() {
                return Err(not_found(t, "image size table"));
            }
        }
        let sizes = ImageSizes::load(image_size, image_sizes.as_deref()).map_err(value_error)?;
        let cache = match image_cache {
            None => None,
            Some(path) => {
                if !path.exists() {
                    return Err(not_found(&path, "image cache"));
                }
                let cache = ImageCache::open(&path).map_err(value_error)?;
                // Every frame of the split must be in it, from the PNG
                // this dataset would decode: refused now rather than at
                // the first item.
                for id in &split.ids {
                    let png = ds.image_path(id);
                    if ds.pngs.contains(id) {
                        cache.check(id, &png).map_err(value_error)?;
                    } else if !cache.contains(id) {
                        return Err(PyValueError::new_err(format!(
                            "{}: frame {id} is not in the image cache",
                            path.display()
                        )));
                    }
                }
                Some(cache)
            }
        };
        Ok(NativeDataset {
            ds,
            ids: split.ids,
            sizes,
            cfg,
            specs: array_specs(maps, true).collect(),
            load_images,
            convention,
            cache,
        })
    }

    fn __len__(&self) -> usize {
        self.ids.len()
    }

    /// Frame ids in item order.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.ids.clone()
    }

    /// Heatmap channel names in order.
    #[getter]
    fn classes(&self) -> Vec<&'static str> {
        self.cfg.classes.iter().map(|c| c.name()).collect()
    }

    /// (width, height) of the heatmap.
    #[getter]
    fn output_size(&self) -> (usize, usize) {
        self.cfg.output_size()
    }

    /// Mean 3D size (h, w, l, metres) per heatmap channel: what `size_3d`
    /// is the residual to (the `mean_size` option).
    #[getter]
    fn mean_sizes(&self) -> Vec<[f64; 3]> {
        self.cfg
            .classes
            .iter()
            .map(|c| self.cfg.mean_sizes.of(*c))
            .collect()
    }

    /// Network input pixels per output cell.
    #[getter]
    fn stride(&self) -> u32 {
        self.cfg.stride
    }

    /// Item `i`: (image `[3, H, W]` float32 or None, the arrays of the
    /// table as (name, dtype, shape, bytes), the frame id). The sample is
    /// built with the GIL released. Augmentation: `params` (flip, scale,
    /// shift); else with `seed`, copy `copy` of `targets --augment --seed
    /// seed`; else none.
    #[pyo3(signature = (i, seed=None, copy=0, params=None))]
    fn get<'py>(
        &self,
        py: Python<'py>,
        i: usize,
        seed: Option<u64>,
        copy: u64,
        params: Option<(bool, f64, (f64, f64))>,
    ) -> PyResult<(Option<Bound<'py, PyAny>>, Vec<ArrayEntry<'py>>, String)> {
        let id = self
            .ids
            .get(i)
            .ok_or_else(|| {
                PyIndexError::new_err(format!(
                    "index {i} out of range for {} frames",
                    self.ids.len()
                ))
            })?
            .clone();
        let how = match (params, seed) {
            (Some((flip, scale, shift)), _) => {
                if !(scale.is_finite() && scale > 0.0 && shift.0.is_finite() && shift.1.is_finite())
                {
                    return Err(PyValueError::new_err(format!(
                        "augment: scale must be positive and finite, shift finite (got scale {scale}, shift {shift:?})"
                    )));
                }
                Augmentation::Params { flip, scale, shift }
            }
            (None, Some(seed)) => Augmentation::Seeded { seed, copy },
            (None, None) => Augmentation::None,
        };
        let sample = py.detach(|| self.build(&id, how)).map_err(|e| match e {
            SampleError::NotFound(path, what) => not_found(&path, what),
            SampleError::Invalid(msg) => PyValueError::new_err(msg),
        })?;
        let image = match sample.image {
            Some(v) => {
                let (w, h) = (self.cfg.input.0 as usize, self.cfg.input.1 as usize);
                Some(PyArray1::from_vec(py, v).reshape([3, h, w])?.into_any())
            }
            None => None,
        };
        let arrays = self
            .specs
            .iter()
            .zip(sample.slabs)
            .map(|(s, bytes)| {
                (
                    s.name,
                    s.dtype.name(),
                    s.frame_shape(&self.cfg),
                    PyArray1::from_vec(py, bytes),
                )
            })
            .collect();
        Ok((image, arrays, id))
    }
}

/// `kitti-prep cache-images ROOT --split SPLIT --out OUT [--force]`: the
/// split's decoded images into one cache file, by the library's
/// `cache_split`; returns (frames, file bytes).
#[pyfunction]
#[pyo3(signature = (root, split, out, force=false, dataset=None))]
fn cache_images(
    py: Python<'_>,
    root: PathBuf,
    split: Option<String>,
    out: PathBuf,
    force: bool,
    dataset: Option<String>,
) -> PyResult<(usize, u64)> {
    if !root.exists() {
        return Err(not_found(&root, "dataset root"));
    }
    let profile = match dataset {
        None => DatasetProfile::kitti(),
        Some(spec) => DatasetProfile::resolve(&spec).map_err(value_error)?,
    };
    py.detach(|| {
        kitti_prep::targets::image_cache::cache_split(
            &root,
            profile,
            split.as_deref(),
            &out,
            force,
            &|_| {},
        )
    })
    .map(|s| (s.frames, s.file_bytes))
    .map_err(value_error)
}

#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_label, m)?)?;
    m.add_function(wrap_pyfunction!(read_calib, m)?)?;
    m.add_function(wrap_pyfunction!(projected_boxes, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(cache_images, m)?)?;
    m.add_class::<NativeDataset>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
