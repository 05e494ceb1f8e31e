//! `kitti-prep depth-eval`: the errors of predicted object depths against
//! the labels' depths in cumulative depth ranges (the seed paper's
//! supplementary depth table), with the KITTI depth benchmark's metrics
//! (`crate::eval::depth_metrics`; `docs/depth_eval.md`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use super::args::{parse_range, range_key, ReportFormat};
use super::results::{
    label_dataset, load_p2, load_results, load_truth, results_outside_split, LoadedTruth,
};
use super::Outcome;
use crate::errln;
use crate::eval::depth_metrics::{depth_errors, DepthErrors, ZRange};
use crate::eval::object_depths::parse_csv;
use crate::eval::overlap::{image_overlap, Normalise};
use crate::eval::pairing::{centre_pairs, iou_pairs, MIN_PAIR_IOU};
use crate::eval::GroundTruth;
use crate::geometry::projection::Divisor;
use crate::geometry::Camera;
use crate::io::{refuse_overlap, write_stdout};
use crate::kitti::difficulty::{difficulty_of, monodle_keeps_values, HeightRule};
use crate::kitti::ObjectClass;
use crate::problem::{Problem, Severity};
use crate::targets::objects::ColumnType;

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

    /// Classes to evaluate, comma-separated (KITTI class names, case does
    /// not matter).
    #[arg(
        long,
        value_name = "LIST",
        value_enum,
        ignore_case = true,
        value_delimiter = ',',
        default_value = "Car,Pedestrian,Cyclist"
    )]
    pub classes: Vec<ObjectClass>,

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectsArg {
    Monodle,
    Devkit,
    All,
}

impl ObjectsArg {
    fn keeps(self, g: &GroundTruth) -> bool {
        match self {
            ObjectsArg::Monodle => {
                monodle_keeps_values(g.truncation, g.occlusion, &g.bbox, g.box3d.z)
            }
            ObjectsArg::Devkit => {
                difficulty_of(g.truncation, g.occlusion, &g.bbox, HeightRule::Devkit).is_some()
            }
            ObjectsArg::All => true,
        }
    }

    fn describe(self) -> &'static str {
        match self {
            ObjectsArg::Monodle => "MonoDLE's (known difficulty by y2 - y1 + 1, 2 <= z <= 65)",
            ObjectsArg::Devkit => "the devkit's difficulty levels",
            ObjectsArg::All => "all",
        }
    }
}

/// One counted object and its prediction.
#[derive(Debug, Clone, PartialEq)]
struct ObjectRow {
    frame: usize,
    class: ObjectClass,
    line: usize,
    z_gt: f64,
    /// The paired prediction: its line in the result file (none for
    /// --pred-depths), how well it fits (the 2D IoU, or the pixel distance
    /// of the centres), and its z.
    det_line: Option<usize>,
    fit: Option<f64>,
    z_pred: Option<f64>,
}

/// The figures of one class in one range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RangeFigures {
    count: usize,
    matched: usize,
    errors: Option<DepthErrors>,
}

fn figures(rows: &[&ObjectRow], range: ZRange) -> RangeFigures {
    let inside: Vec<&&ObjectRow> = rows.iter().filter(|r| range.contains(r.z_gt)).collect();
    let pairs: Vec<(f64, f64)> = inside
        .iter()
        .filter_map(|r| r.z_pred.map(|p| (p, r.z_gt)))
        .collect();
    RangeFigures {
        count: inside.len(),
        matched: pairs.len(),
        errors: depth_errors(&pairs),
    }
}

/// The classes of `--classes`, each once, DontCare refused.
fn classes_of(given: &[ObjectClass]) -> anyhow::Result<Vec<ObjectClass>> {
    let mut out = Vec::new();
    for &c in given {
        if c == ObjectClass::DontCare {
            anyhow::bail!("--classes: DontCare marks regions, not objects with a depth");
        }
        if !out.contains(&c) {
            out.push(c);
        }
    }
    Ok(out)
}

pub fn run(args: &DepthEvalArgs) -> anyhow::Result<Outcome> {
    let classes = classes_of(&args.classes)?;
    let mut ranges: Vec<ZRange> = Vec::new();
    for &(lo, hi) in &args.ranges {
        let r = ZRange { lo, hi };
        if ranges.contains(&r) {
            anyhow::bail!("--ranges: {} given twice", range_key(lo, hi));
        }
        ranges.push(r);
    }
    if !args.gt.is_dir() {
        anyhow::bail!("--gt {}: not a directory", args.gt.display());
    }
    if let Some(dir) = &args.pred {
        if !dir.is_dir() {
            anyhow::bail!("--pred {}: not a directory", dir.display());
        }
    }
    let ds = label_dataset(&args.gt, args.calib.as_deref());
    let centre = args.matching == MatchArg::Centre && args.pred.is_some();
    if centre && !ds.calib_dir.is_dir() {
        anyhow::bail!(
            "--match centre needs the calibrations: {} is not a directory (give --calib DIR)",
            ds.calib_dir.display()
        );
    }
    let split = ds.split(args.split.as_deref())?;
    let mut inputs: Vec<&Path> = vec![args.gt.as_path()];
    inputs.extend(args.pred.as_deref());
    inputs.extend(args.pred_depths.as_deref());
    inputs.extend(split.file.as_deref());
    if let Some(out) = &args.out {
        refuse_overlap("--out", out, &inputs)?;
    }

    let truth: Vec<LoadedTruth> = split
        .ids
        .par_iter()
        .map(|id| load_truth(&args.gt, id))
        .collect();
    let mut problems: Vec<Problem> = truth.iter().flat_map(|t| t.problems.clone()).collect();
    let counted = |t: &LoadedTruth, i: usize| {
        let g = &t.ground_truth[i];
        classes.contains(&g.class) && args.objects.keeps(g)
    };
    let mut rows: Vec<ObjectRow> = Vec::new();
    if let Some(dir) = &args.pred {
        let per_frame: Vec<(Vec<ObjectRow>, Vec<Problem>)> = split
            .ids
            .par_iter()
            .zip(&truth)
            .enumerate()
            .map(|(f, (id, t))| {
                let loaded = load_results(dir, id);
                let mut problems = loaded.problems;
                let cam = if centre {
                    match load_p2(&ds, id) {
                        Ok(p2) => Some(Camera::from_row_major(&p2, Divisor::Homogeneous)),
                        Err(p) => {
                            problems.extend(p);
                            None
                        }
                    }
                } else {
                    None
                };
                let pairs = match (&cam, centre) {
                    (Some(cam), _) => {
                        centre_pairs(&t.ground_truth, &loaded.detections, &classes, cam)
                    }
                    (None, true) => vec![None; t.ground_truth.len()],
                    (None, false) => {
                        iou_pairs(&t.ground_truth, &loaded.detections, &classes, MIN_PAIR_IOU)
                    }
                };
                let rows = (0..t.ground_truth.len())
                    .filter(|&i| counted(t, i))
                    .map(|i| {
                        let g = &t.ground_truth[i];
                        let d = pairs[i].map(|d| &loaded.detections[d]);
                        let fit = d.map(|d| match &cam {
                            Some(cam) => {
                                let a = cam.project(&g.box3d.centre());
                                let b = cam.project(&d.box3d.centre());
                                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                            }
                            None => image_overlap(&d.bbox, &g.bbox, Normalise::Union),
                        });
                        ObjectRow {
                            frame: f,
                            class: g.class,
                            line: t.lines[i],
                            z_gt: g.box3d.z,
                            det_line: pairs[i].map(|d| loaded.lines[d]),
                            fit,
                            z_pred: d.map(|d| d.box3d.z),
                        }
                    })
                    .collect();
                (rows, problems)
            })
            .collect();
        for (r, p) in per_frame {
            rows.extend(r);
            problems.extend(p);
        }
        problems.extend(results_outside_split(dir, &split)?);
    } else if let Some(file) = &args.pred_depths {
        let (r, p) = rows_from_depths(file, &split.ids, &truth, &counted)?;
        rows = r;
        problems.extend(p);
    }
    // A depth at or behind the camera has no logarithm: such a pairing
    // counts as none.
    let mut non_positive = 0;
    for r in &mut rows {
        if r.z_pred.is_some_and(|z| z <= 0.0) {
            r.z_pred = None;
            non_positive += 1;
        }
    }
    let mut errors = 0;
    for p in &problems {
        errors += usize::from(p.severity == Severity::Error);
        errln!("{p}");
    }
    if non_positive > 0 {
        errln!(
            "note: {non_positive} predicted depths are at or behind the camera (z <= 0): counted as unpaired"
        );
    }

    let by_class: Vec<(ObjectClass, Vec<RangeFigures>, usize, usize)> = classes
        .iter()
        .map(|&c| {
            let of_class: Vec<&ObjectRow> = rows.iter().filter(|r| r.class == c).collect();
            let paired = of_class.iter().filter(|r| r.z_pred.is_some()).count();
            let figs = ranges.iter().map(|&r| figures(&of_class, r)).collect();
            (c, figs, of_class.len(), paired)
        })
        .collect();
    let source = match (&args.pred, &args.pred_depths) {
        (Some(d), _) => format!(
            "results {}, paired by {}",
            d.display(),
            match args.matching {
                MatchArg::Iou2d => "2D IoU >= 0.5",
                MatchArg::Centre => "projected 3D centre in the 2D box",
            }
        ),
        (None, Some(f)) => format!("depths {}", f.display()),
        (None, None) => unreachable!("clap requires --pred or --pred-depths"),
    };
    let text = match args.format {
        ReportFormat::Json => serde_json::to_string_pretty(&to_json(&ranges, &by_class))? + "\n",
        ReportFormat::Text => {
            use std::fmt::Write;
            let mut s = String::new();
            let _ = writeln!(
                s,
                "kitti-prep depth-eval: {} frames (split {}), {source}; objects: {}",
                split.ids.len(),
                split.name,
                args.objects.describe()
            );
            for (c, figs, n, paired) in &by_class {
                let _ = writeln!(s, "\n{}: {n} objects, {paired} paired", c.name());
                let _ = writeln!(
                    s,
                    "{:<12}{:>8}{:>9}{:>9}{:>9}{:>9}{:>9}",
                    "Depth Range", "Num.", "Matched", "SILog", "absRel", "sqRel", "iRMSE"
                );
                for (r, f) in ranges.iter().zip(figs) {
                    let _ = write!(
                        s,
                        "{:<12}{:>8}{:>9}",
                        format!("{}m", range_key(r.lo, r.hi)),
                        f.count,
                        f.matched
                    );
                    match f.errors {
                        Some(e) => {
                            let _ = writeln!(
                                s,
                                "{:>9.2}{:>9.2}{:>9.2}{:>9.2}",
                                e.silog, e.abs_rel, e.sq_rel, e.irmse
                            );
                        }
                        None => {
                            let _ = writeln!(s, "{:>9}{:>9}{:>9}{:>9}", "-", "-", "-", "-");
                        }
                    }
                }
            }
            s.push_str("\nSILog in log(m) x 100, absRel and sqRel in percent, iRMSE in 1/km\n");
            s
        }
    };
    write_stdout(&text)?;
    if let Some(dir) = &args.out {
        write_rows(dir, &split.ids, &rows)?;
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

/// The counted objects with the depths of a `--pred-depths` table, and
/// the problems of its rows (placed in the table): a row naming a frame
/// outside the split is left out quietly (a table of the whole val split
/// read for a smaller one); one naming a line that is no object of its
/// class, or whose z_gt is not the label's z, is an error (the table was
/// written from other labels).
fn rows_from_depths(
    file: &Path,
    ids: &[String],
    truth: &[LoadedTruth],
    counted: &dyn Fn(&LoadedTruth, usize) -> bool,
) -> anyhow::Result<(Vec<ObjectRow>, Vec<Problem>)> {
    let bytes = std::fs::read(file)
        .with_context(|| format!("--pred-depths {}: cannot read", file.display()))?;
    let (table, line_problems) = parse_csv(&bytes);
    let mut problems: Vec<Problem> = line_problems
        .into_iter()
        .map(|p| p.in_file(file, None))
        .collect();
    let frame_of: HashMap<&str, usize> = ids
        .iter()
        .enumerate()
        .map(|(f, id)| (id.as_str(), f))
        .collect();
    let mut given: HashMap<(usize, usize), f64> = HashMap::new();
    for (row_line, r) in &table {
        let Some(&f) = frame_of.get(r.frame.as_str()) else {
            continue;
        };
        let t = &truth[f];
        let at = t.lines.iter().position(|&l| l == r.line);
        let bad = |msg: String| {
            let mut p = Problem::new(Severity::Error, "depth_table", Some(file), msg);
            p.frame = Some(r.frame.clone());
            p.line = Some(*row_line);
            p.field = Some("line".into());
            p
        };
        match at {
            None => problems.push(bad(format!(
                "frame {} line {}: no object on that line of the labels",
                r.frame, r.line
            ))),
            Some(i) if t.ground_truth[i].class != r.class => problems.push(bad(format!(
                "frame {} line {}: the labels have a {} there, the table a {}",
                r.frame,
                r.line,
                t.ground_truth[i].class.name(),
                r.class.name()
            ))),
            Some(i) if (t.ground_truth[i].box3d.z - r.z_gt).abs() > 1e-6 => {
                problems.push(bad(format!(
                    "frame {} line {}: z_gt {} is not the label's z {}",
                    r.frame, r.line, r.z_gt, t.ground_truth[i].box3d.z
                )))
            }
            Some(_) => {
                given.insert((f, r.line), r.z_pred);
            }
        }
    }
    let mut rows = Vec::new();
    for (f, t) in truth.iter().enumerate() {
        for i in 0..t.ground_truth.len() {
            if !counted(t, i) {
                continue;
            }
            let g = &t.ground_truth[i];
            rows.push(ObjectRow {
                frame: f,
                class: g.class,
                line: t.lines[i],
                z_gt: g.box3d.z,
                det_line: None,
                fit: None,
                z_pred: given.get(&(f, t.lines[i])).copied(),
            });
        }
    }
    Ok((rows, problems))
}

/// `{"<class>": {"<lo>-<hi>": {"count", "matched", "silog", "abs_rel",
/// "sq_rel", "irmse"}}}`.
fn to_json(
    ranges: &[ZRange],
    by_class: &[(ObjectClass, Vec<RangeFigures>, usize, usize)],
) -> Value {
    let mut root = Map::new();
    for (c, figs, _, _) in by_class {
        let mut per_range = Map::new();
        for (r, f) in ranges.iter().zip(figs) {
            let e = f.errors;
            per_range.insert(
                range_key(r.lo, r.hi),
                json!({
                    "count": f.count,
                    "matched": f.matched,
                    "silog": e.map(|e| e.silog),
                    "abs_rel": e.map(|e| e.abs_rel),
                    "sq_rel": e.map(|e| e.sq_rel),
                    "irmse": e.map(|e| e.irmse),
                }),
            );
        }
        root.insert(c.name().to_string(), Value::Object(per_range));
    }
    Value::Object(root)
}

/// Columns of `depth_objects.csv` / `.parquet`, in order, with their types.
pub const OBJECT_COLUMNS: [(&str, ColumnType); 8] = [
    ("frame", ColumnType::Text),
    ("class", ColumnType::Text),
    ("line", ColumnType::Int),
    ("z_gt", ColumnType::Float),
    ("det_line", ColumnType::Int),
    ("fit", ColumnType::Float),
    ("z_pred", ColumnType::Float),
    ("depth_error", ColumnType::Float),
];

fn write_rows(dir: &Path, ids: &[String], rows: &[ObjectRow]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(OBJECT_COLUMNS.map(|c| c.0))?;
    let num = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    for r in rows {
        w.write_record([
            ids[r.frame].clone(),
            r.class.name().to_string(),
            r.line.to_string(),
            format!("{}", r.z_gt),
            r.det_line.map(|l| l.to_string()).unwrap_or_default(),
            num(r.fit),
            num(r.z_pred),
            num(r.z_pred.map(|z| z - r.z_gt)),
        ])?;
    }
    let csv = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    let csv_path = dir.join("depth_objects.csv");
    crate::io::write_atomic(&csv_path, &csv)
        .with_context(|| format!("{}: cannot write", csv_path.display()))?;
    crate::features::write_csv_as_parquet(&csv, &OBJECT_COLUMNS, &dir.join("depth_objects.parquet"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(z_gt: f64, z_pred: Option<f64>) -> ObjectRow {
        ObjectRow {
            frame: 0,
            class: ObjectClass::Car,
            line: 1,
            z_gt,
            det_line: None,
            fit: None,
            z_pred,
        }
    }

    #[test]
    fn unpaired_objects_count_but_stay_out_of_the_metrics() {
        let rows = [row(5.0, Some(5.5)), row(8.0, None), row(15.0, Some(15.0))];
        let refs: Vec<&ObjectRow> = rows.iter().collect();
        let f = figures(&refs, ZRange { lo: 0.0, hi: 10.0 });
        assert_eq!((f.count, f.matched), (2, 1));
        let e = f.errors.unwrap();
        assert!((e.abs_rel - 10.0).abs() < 1e-12);
        let f = figures(&refs, ZRange { lo: 0.0, hi: 20.0 });
        assert_eq!((f.count, f.matched), (3, 2));
        assert!((f.errors.unwrap().abs_rel - 5.0).abs() < 1e-12);
        let f = figures(&refs, ZRange { lo: 20.0, hi: 30.0 });
        assert_eq!((f.count, f.matched, f.errors), (0, 0, None));
    }
}
