//! What an evaluation prints and writes: the devkit-style text tables,
//! the JSON document, the precision-recall curves (CSV and PNG) and the
//! `--matches` table, each rendered from the evaluation it shows.

use std::path::Path;

use anyhow::Context as _;
#[cfg(feature = "plots")]
use image::ImageEncoder;
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use crate::eval::bootstrap::{per_figure, spread, Bootstrap, FigureKey, Interval};
use crate::eval::config::{bin_key, Section};
use crate::eval::curve::{R11Source, RecallPoints, Sampling};
use crate::eval::files::LoadedTruth;
use crate::eval::matches::{object_matches, MatchSet, MatchThreshold, Role};
use crate::eval::oracle::OracleField;
use crate::eval::run::{OracleRun, Run};
use crate::eval::{
    ClassResult, ClassSpec, Difficulty, DifficultyRules, Evaluation, Frame, Metric, Options,
    OverlapKind,
};
use crate::tables::ColumnType;

impl crate::eval::run::EvalReport {
    /// The document of `--format json` for one run: [`to_json`] of the
    /// evaluation, with `"by_depth"` and `"by_range"` when there are
    /// sections and `"oracle"` with `--oracle`.
    pub fn json(&self) -> Value {
        let evaluations: Vec<Evaluation> = std::iter::once(self.evaluation.clone())
            .chain(self.by_section.iter().cloned())
            .collect();
        let mut doc = with_sections(&self.sections, &|i| to_json(&evaluations[i]));
        add_oracles(&mut doc, &self.sections, &self.oracles);
        if self.metrics == [crate::eval::config::MetricKind::Kitti] {
            return doc;
        }
        // One key per metric, as `eval --metric` writes it.
        let mut top = serde_json::Map::new();
        if self
            .metrics
            .contains(&crate::eval::config::MetricKind::Kitti)
        {
            top.insert("kitti".into(), doc);
        }
        for (name, v) in self.benchmarks.json_entries() {
            top.insert(name.into(), v);
        }
        Value::Object(top)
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

/// The plain object of `--format json` with `by_depth` and `by_range`
/// added: `of(0)` is the plain evaluation's object, `of(i + 1)` that of
/// `sections[i]`.
pub(crate) fn with_sections(sections: &[Section], of: &dyn Fn(usize) -> Value) -> Value {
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

/// `"oracle": {"<field>": <the usual object>}` added to a run's document.
pub(crate) fn add_oracles(doc: &mut Value, sections: &[Section], oracles: &[OracleRun]) {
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

/// Where `--matches` writes, by the file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchesFormat {
    Csv,
    Parquet,
}

pub fn matches_format(path: &Path) -> anyhow::Result<MatchesFormat> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("csv") => Ok(MatchesFormat::Csv),
        Some(e) if e.eq_ignore_ascii_case("parquet") => Ok(MatchesFormat::Parquet),
        _ => anyhow::bail!(
            "--matches {}: the file name must end in .csv or .parquet",
            path.display()
        ),
    }
}

/// `--matches`: the rows of every class and metric of one run, CSV or
/// Parquet, written atomically.
pub fn write_matches(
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
        MatchesFormat::Parquet => crate::tables::write_csv_as_parquet(&csv, &MATCH_COLUMNS, path),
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
pub struct Report<'a> {
    pub runs: &'a [Run],
    pub sections: &'a [Section],
    pub boot: Option<&'a Bootstrap>,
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

    /// The document of `--format json`.
    pub fn json(&self) -> Value {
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

    /// The text report: each run's tables, by distance, with oracles and
    /// the bootstrap, then the summary of several runs.
    pub fn text(&self, split: &str, sweep: bool) -> String {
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

/// Whether a class has anything to evaluate: objects that count towards
/// recall or detections. One with neither has no AP (the devkit evaluates
/// a class only when it has detections), so it is left out of the tables
/// and the JSON instead of printed as AP 0.
fn is_evaluated(c: &ClassResult) -> bool {
    c.n_detections > 0 || c.n_objects.iter().any(|&n| n > 0)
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
        if !is_evaluated(c) {
            continue;
        }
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
        if !is_evaluated(c) {
            let _ = writeln!(
                s,
                "\n{name}: no objects and no detections in the split: not evaluated"
            );
            continue;
        }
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
