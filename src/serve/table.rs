//! The object table of `kitti-prep serve`: one row per ground-truth object
//! of the split and one per detection of each prediction folder, with the
//! values every column filters and sorts on. The rows are filled by the
//! command from the library's rules (the repair, the targets' skip reasons,
//! eval's assignment); this module only holds and reads them.

use crate::eval::matches::Status;
use crate::geometry::Rect;
use crate::kitti::difficulty::Difficulty;

/// The metrics whose assignment the table holds, in the order of
/// [`ObjectRow::matches`]: the overlap kinds of `eval --matches`.
pub const METRICS: [&str; 3] = ["2d", "bev", "3d"];

/// What eval's assignment says of one row for one metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchInfo {
    pub status: Status,
    /// The overlap with the partner.
    pub iou: Option<f64>,
    /// The partner's line (a detection's for an object, an object's for a
    /// detection).
    pub partner_line: Option<usize>,
    /// The detection's z minus the object's, when paired.
    pub depth_error: Option<f64>,
    /// The paired detection's score (for a ground-truth row).
    pub partner_score: Option<f64>,
}

/// The assignment of one row for each metric of [`METRICS`]; `None`: the
/// class is not evaluated.
pub type Matches = [Option<MatchInfo>; 3];

/// One object or detection.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRow {
    /// 0 for the ground truth, `k + 1` for prediction folder `k`.
    pub source: usize,
    /// The frame's index in [`ObjectTable::frames`].
    pub frame: usize,
    /// The line in the label or result file (1-based).
    pub line: usize,
    pub class: String,
    /// Ground truth only; `None` there: unknown (too hard even for hard).
    pub difficulty: Option<Difficulty>,
    /// The label's z, metres.
    pub depth: f64,
    pub occlusion: Option<i32>,
    pub truncation: Option<f64>,
    /// The 2D box as written in the file.
    pub bbox: Rect,
    /// The fix-boxes repair (ground truth only): its status name, and the
    /// IoU and largest edge shift of the projected box against the
    /// annotated one when a box was fitted.
    pub repair: Option<&'static str>,
    pub repair_iou: Option<f64>,
    pub repair_shift: Option<f64>,
    /// The projected box (for the frame view).
    pub projected: Option<Rect>,
    /// `kept` or the targets' skip reason (ground truth only; `None` when
    /// the frame could not be encoded).
    pub target: Option<&'static str>,
    /// A detection's score.
    pub score: Option<f64>,
    /// The assignment: one entry for a detection (its own folder's), one
    /// per prediction folder for a ground-truth object.
    pub matches: Vec<Matches>,
}

/// Every row, the split's frames and the names of the sources.
#[derive(Debug, Clone, Default)]
pub struct ObjectTable {
    /// The split's frame ids, in the split's order.
    pub frames: Vec<String>,
    /// `gt`, then one name per prediction folder.
    pub sources: Vec<String>,
    /// By source, then frame, then line.
    pub rows: Vec<ObjectRow>,
}

/// A column's kind: what its filter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A number: the filter is a range `lo-hi` (`lo <= v < hi`, `inf`
    /// allowed).
    Num,
    /// A name: the filter is a set `a,b,c`.
    Set,
}

/// One column of the table.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    pub name: &'static str,
    pub kind: Kind,
    pub doc: &'static str,
}

/// The columns, in the table's order.
pub const COLUMNS: [Column; 19] = [
    col("source", Kind::Set, "gt, or the prediction folder's name"),
    col("frame", Kind::Set, "frame id"),
    col("line", Kind::Num, "line in the label or result file"),
    col(
        "class",
        Kind::Set,
        "class as written (detections: as eval reads it)",
    ),
    col(
        "difficulty",
        Kind::Set,
        "easy, moderate, hard, unknown (ground truth)",
    ),
    col("depth", Kind::Num, "z of the 3D box, metres"),
    col("occlusion", Kind::Num, "occlusion state 0-3 (ground truth)"),
    col("truncation", Kind::Num, "truncation 0-1 (ground truth)"),
    col("height", Kind::Num, "2D box height y2 - y1, px"),
    col(
        "repair",
        Kind::Set,
        "fix-boxes' status of the projected box",
    ),
    col(
        "repair_iou",
        Kind::Num,
        "IoU of the projected and the annotated box",
    ),
    col(
        "repair_shift",
        Kind::Num,
        "largest edge shift projected vs annotated, px",
    ),
    col("target", Kind::Set, "kept, or why targets skips the object"),
    col("score", Kind::Num, "detection score"),
    col(
        "status",
        Kind::Set,
        "eval's assignment: tp, fp, fn, ignored, below_threshold, not_evaluated",
    ),
    col("iou", Kind::Num, "overlap with the partner (metric's kind)"),
    col(
        "depth_error",
        Kind::Num,
        "detection z minus object z, metres",
    ),
    col("partner", Kind::Num, "the partner's line"),
    col(
        "partner_score",
        Kind::Num,
        "the score of the detection that took the object",
    ),
];

const fn col(name: &'static str, kind: Kind, doc: &'static str) -> Column {
    Column { name, kind, doc }
}

/// The index of a column by name.
pub fn column_index(name: &str) -> Option<usize> {
    COLUMNS.iter().position(|c| c.name == name)
}

/// A cell's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value<'a> {
    Num(f64),
    Text(&'a str),
    Null,
}

/// Which assignment the match columns read: the metric (index into
/// [`METRICS`]) and, for ground-truth rows, the prediction folder (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct View {
    pub metric: usize,
    pub against: usize,
}

/// The status name of a match (`not_evaluated` for a class eval does not
/// evaluate).
pub fn status_name(m: Option<&MatchInfo>) -> &'static str {
    m.map_or("not_evaluated", |m| m.status.key())
}

impl ObjectRow {
    /// The assignment the view reads, `None` when there is none to read
    /// (no prediction folder), `Some(None)` for a class not evaluated.
    pub fn match_of(&self, view: View) -> Option<Option<&MatchInfo>> {
        let k = if self.source == 0 { view.against } else { 0 };
        self.matches.get(k).map(|m| m[view.metric].as_ref())
    }

    /// The value of column `c` under `view`.
    pub fn value<'a>(&'a self, c: usize, table: &'a ObjectTable, view: View) -> Value<'a> {
        let num = |v: Option<f64>| v.map_or(Value::Null, Value::Num);
        let text = |v: Option<&'a str>| v.map_or(Value::Null, Value::Text);
        let m = self.match_of(view);
        let info = m.flatten();
        match COLUMNS[c].name {
            "source" => Value::Text(&table.sources[self.source]),
            "frame" => Value::Text(&table.frames[self.frame]),
            "line" => Value::Num(self.line as f64),
            "class" => Value::Text(&self.class),
            "difficulty" if self.source == 0 => {
                Value::Text(crate::kitti::difficulty::difficulty_name(self.difficulty))
            }
            "difficulty" => Value::Null,
            "depth" => Value::Num(self.depth),
            "occlusion" => num(self.occlusion.map(f64::from)),
            "truncation" => num(self.truncation),
            "height" => Value::Num(self.bbox.height()),
            "repair" => text(self.repair),
            "repair_iou" => num(self.repair_iou),
            "repair_shift" => num(self.repair_shift),
            "target" => text(self.target),
            "score" => num(self.score),
            "status" => text(m.map(status_name)),
            "iou" => num(info.and_then(|i| i.iou)),
            "depth_error" => num(info.and_then(|i| i.depth_error)),
            "partner" => num(info.and_then(|i| i.partner_line).map(|l| l as f64)),
            "partner_score" => num(info.and_then(|i| i.partner_score)),
            other => unreachable!("column {other} has no value"),
        }
    }
}

impl ObjectTable {
    /// The rows of one frame (every source), in table order.
    pub fn rows_of_frame(&self, frame: usize) -> impl Iterator<Item = (usize, &ObjectRow)> {
        self.rows
            .iter()
            .enumerate()
            .filter(move |(_, r)| r.frame == frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_has_a_value() {
        let table = ObjectTable {
            frames: vec!["000001".into()],
            sources: vec!["gt".into()],
            rows: vec![ObjectRow {
                source: 0,
                frame: 0,
                line: 3,
                class: "Car".into(),
                difficulty: None,
                depth: 12.5,
                occlusion: Some(1),
                truncation: Some(0.0),
                bbox: Rect::new(10.0, 20.0, 50.0, 60.5),
                repair: None,
                repair_iou: None,
                repair_shift: None,
                projected: None,
                target: Some("kept"),
                score: None,
                matches: Vec::new(),
            }],
        };
        let r = &table.rows[0];
        let v = |name: &str| r.value(column_index(name).unwrap(), &table, View::default());
        assert_eq!(v("difficulty"), Value::Text("unknown"));
        assert_eq!(v("height"), Value::Num(40.5));
        assert_eq!(v("frame"), Value::Text("000001"));
        // No prediction folder: no status at all.
        assert_eq!(v("status"), Value::Null);
        for c in 0..COLUMNS.len() {
            let _ = r.value(c, &table, View::default());
        }
    }
}
