//! The renderings of a [`DepthEvaluation`] (`kitti-prep depth-eval`): the
//! seed paper's table per class as text, one JSON object, and the
//! per-object table as CSV and Parquet.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use serde_json::{json, Map, Value};

use crate::eval::depth_eval::{CountedObjects, DepthEvaluation, DepthMatching, ObjectRow};
use crate::tables::ColumnType;

/// Where the predicted depths came from, for the text header.
#[derive(Debug, Clone, Copy)]
pub enum DepthSource<'a> {
    /// A result folder, paired by this rule.
    Results(&'a Path, DepthMatching),
    /// A per-object depth table.
    Depths(&'a Path),
}

impl std::fmt::Display for DepthSource<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DepthSource::Results(dir, m) => {
                write!(f, "results {}, paired by {}", dir.display(), m.describe())
            }
            DepthSource::Depths(file) => write!(f, "depths {}", file.display()),
        }
    }
}

/// `{"<class>": {"<lo>-<hi>": {"count", "matched", "silog", "abs_rel",
/// "sq_rel", "irmse"}}}`, metrics null without pairs.
pub fn to_json(e: &DepthEvaluation) -> Value {
    let mut root = Map::new();
    for c in &e.classes {
        let mut per_range = Map::new();
        for (r, f) in e.ranges.iter().zip(&c.ranges) {
            let m = f.errors;
            per_range.insert(
                r.key(),
                json!({
                    "count": f.count,
                    "matched": f.matched,
                    "silog": m.map(|m| metric_json(m.silog)),
                    "abs_rel": m.map(|m| metric_json(m.abs_rel)),
                    "sq_rel": m.map(|m| metric_json(m.sq_rel)),
                    "irmse": m.map(|m| metric_json(m.irmse)),
                }),
            );
        }
        root.insert(c.class.name().to_string(), Value::Object(per_range));
    }
    Value::Object(root)
}

/// The text report: a header naming the frames, the split, the source of
/// the depths and the counted objects, then the paper's table per class
/// (Depth Range, Num., Matched, SILog, absRel, sqRel, iRMSE) and the units.
pub fn to_text(
    e: &DepthEvaluation,
    frames: usize,
    split: &str,
    source: DepthSource,
    objects: CountedObjects,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "kitti-prep depth-eval: {frames} frames (split {split}), {source}; objects: {}",
        objects.describe()
    );
    for c in &e.classes {
        let _ = writeln!(
            s,
            "\n{}: {} objects, {} paired",
            c.class.name(),
            c.objects,
            c.paired
        );
        let _ = writeln!(
            s,
            "{:<12}{:>8}{:>9}{:>9}{:>9}{:>9}{:>9}",
            "Depth Range", "Num.", "Matched", "SILog", "absRel", "sqRel", "iRMSE"
        );
        for (r, f) in e.ranges.iter().zip(&c.ranges) {
            let _ = write!(
                s,
                "{:<12}{:>8}{:>9}",
                format!("{}m", r.key()),
                f.count,
                f.matched
            );
            match f.errors {
                Some(m) => {
                    let _ = writeln!(
                        s,
                        "{:>9}{:>9}{:>9}{:>9}",
                        cell(m.silog),
                        cell(m.abs_rel),
                        cell(m.sq_rel),
                        cell(m.irmse)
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

/// The CSV bytes of the per-object table (`ids[r.frame]` names a row's
/// frame), header first.
pub fn rows_csv(ids: &[String], rows: &[ObjectRow]) -> anyhow::Result<Vec<u8>> {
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
    w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Writes depth_objects.csv and depth_objects.parquet into `dir` (created
/// if needed).
pub fn write_rows(dir: &Path, ids: &[String], rows: &[ObjectRow]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let csv = rows_csv(ids, rows)?;
    let csv_path = dir.join("depth_objects.csv");
    crate::io::write_atomic(&csv_path, &csv)
        .with_context(|| format!("{}: cannot write", csv_path.display()))?;
    crate::tables::write_csv_as_parquet(&csv, &OBJECT_COLUMNS, &dir.join("depth_objects.parquet"))
}

/// A metric in the text table: two decimals, the exponent form where that
/// would not fit the column (depths of 1e300 give an absRel of 1e301), and
/// `inf` where the sums overflow.
fn cell(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e6 {
        format!("{v:.2}")
    } else if v.is_finite() {
        format!("{v:.2e}")
    } else {
        format!("{v}")
    }
}

/// A metric in the JSON: a number, or the string `"inf"` (`"NaN"`) where
/// it overflowed, since JSON has no infinity and `null` means "no pairs".
fn metric_json(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        json!(format!("{v}"))
    }
}
