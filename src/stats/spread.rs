//! Table 3 in the seed paper's layout (supplementary table "Depth values on
//! the training set"): for a few 2D heights `h`, the max, min and
//! difference of depth at a few 3D heights `H`, plus an "avg." column.
//!
//! The "avg." column is the group whose `H` is the class's mean 3D height
//! to the centimetre (1.526 m -> 1.53 m for KITTI cars): that is the reading
//! under which the paper's avg. values come out of the data exactly.

use polars::prelude::*;
use serde_json::{json, Value};

use crate::geometry::binning::centimetres;

/// Depth range of one `(h, H)` group.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub count: u32,
    pub max: f64,
    pub min: f64,
    pub diff: f64,
}

/// One class's table in the paper's layout.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperLayout {
    pub class: String,
    /// The class's mean `H` in centimetres: the "avg." column.
    pub avg_cm: Option<i64>,
    pub heights_cm: Vec<i64>,
    /// Per `h`: the avg. cell, then one cell per `heights_cm`.
    pub rows: Vec<(i64, Vec<Option<Range>>)>,
}

/// Looks the cells up in the spread table (see `tables::spread_same_h_big_h`)
/// and the class means (`tables::class_mean_height`).
pub fn paper_layout(
    spread: &DataFrame,
    means: &DataFrame,
    class: &str,
    hs: &[i64],
    heights_cm: &[i64],
) -> PolarsResult<PaperLayout> {
    let (mc, mh) = (
        means.column("class")?.str()?,
        means.column("H_avg_cm")?.i64()?,
    );
    let avg_cm = (0..means.height())
        .find(|&i| mc.get(i) == Some(class))
        .and_then(|i| mh.get(i));
    let c = spread.column("class")?.str()?;
    let h = spread.column("h_px")?.i64()?;
    let big_h = spread.column("H_m")?.f64()?;
    let n = spread.column("count")?.idx()?;
    let lo = spread.column("depth_min")?.f64()?;
    let hi = spread.column("depth_max")?.f64()?;
    let d = spread.column("depth_diff")?.f64()?;
    let find = |hv: i64, cm: i64| -> Option<Range> {
        (0..spread.height())
            .find(|&i| {
                c.get(i) == Some(class)
                    && h.get(i) == Some(hv)
                    && big_h.get(i).map(centimetres) == Some(cm)
            })
            .map(|i| Range {
                count: n.get(i).unwrap_or(0),
                max: hi.get(i).unwrap_or(f64::NAN),
                min: lo.get(i).unwrap_or(f64::NAN),
                diff: d.get(i).unwrap_or(f64::NAN),
            })
    };
    let rows = hs
        .iter()
        .map(|&hv| {
            let mut cells = vec![avg_cm.and_then(|cm| find(hv, cm))];
            cells.extend(heights_cm.iter().map(|&cm| find(hv, cm)));
            (hv, cells)
        })
        .collect();
    Ok(PaperLayout {
        class: class.to_string(),
        avg_cm,
        heights_cm: heights_cm.to_vec(),
        rows,
    })
}

fn metres(cm: i64) -> String {
    format!("{:.2}m", cm as f64 / 100.0)
}

impl PaperLayout {
    /// Markdown in the paper's layout: rows `h` x {max, min, diff.}.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let avg = match self.avg_cm {
            Some(cm) => format!("avg. ({})", metres(cm)),
            None => "avg.".into(),
        };
        s.push_str(&format!("| h | depth | {avg} |"));
        for cm in &self.heights_cm {
            s.push_str(&format!(" {} |", metres(*cm)));
        }
        s.push_str("\n|---:|---|");
        s.push_str(&"---:|".repeat(self.heights_cm.len() + 1));
        s.push('\n');
        for (h, cells) in &self.rows {
            for (k, what) in ["max", "min", "diff."].iter().enumerate() {
                let lead = if k == 0 { h.to_string() } else { String::new() };
                s.push_str(&format!("| {lead} | {what} |"));
                for c in cells {
                    let v = c.map(|r| [r.max, r.min, r.diff][k]);
                    match v {
                        Some(v) => s.push_str(&format!(" {v:.2} |")),
                        None => s.push_str(" - |"),
                    }
                }
                s.push('\n');
            }
            s.push_str("| | objects |");
            for c in cells {
                s.push_str(&format!(" {} |", c.map_or(0, |r| r.count)));
            }
            s.push('\n');
        }
        s
    }

    pub fn json(&self) -> Value {
        let cell = |c: &Option<Range>| match c {
            Some(r) => json!({"count": r.count, "max": r.max, "min": r.min, "diff": r.diff}),
            None => Value::Null,
        };
        json!({
            "class": self.class,
            "avg_H_m": self.avg_cm.map(|c| c as f64 / 100.0),
            "H_m": self.heights_cm.iter().map(|c| *c as f64 / 100.0).collect::<Vec<_>>(),
            "rows": self.rows.iter().map(|(h, cells)| json!({
                "h_px": h,
                "avg": cell(&cells[0]),
                "by_H": cells[1..].iter().map(cell).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        })
    }
}
