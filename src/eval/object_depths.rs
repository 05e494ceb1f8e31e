//! The per-object depth table that `kitti-train predict --depth-at-gt`
//! writes and `kitti-prep depth-eval --pred-depths` reads: one CSV row per
//! ground-truth object, `frame,line,class,z_gt,z_pred`, where `line` is the
//! object's 1-based line in its label file (the key depth-eval joins on),
//! `z_gt` the label's z (written for reading the file by eye, and checked
//! on reading against the labels) and `z_pred` the network's depth at the
//! object's heatmap cell.
//!
//! Pure: rows to bytes and bytes to rows with their problems.

use crate::kitti::dataset::check_frame_id;
use crate::kitti::label::parse_finite;
use crate::kitti::ObjectClass;
use crate::problem::LineProblem;

/// The header row, in order.
pub const COLUMNS: [&str; 5] = ["frame", "line", "class", "z_gt", "z_pred"];

/// One object's predicted depth.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectDepth {
    pub frame: String,
    /// 1-based line of the object in the frame's label file.
    pub line: usize,
    pub class: ObjectClass,
    pub z_gt: f64,
    pub z_pred: f64,
}

/// The CSV bytes of `rows`, header first.
pub fn to_csv(rows: &[ObjectDepth]) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(COLUMNS)?;
    for r in rows {
        w.write_record([
            r.frame.clone(),
            r.line.to_string(),
            r.class.name().to_string(),
            format!("{}", r.z_gt),
            format!("{}", r.z_pred),
        ])?;
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

/// The rows of a table written by [`to_csv`] (any column order, extra
/// columns ignored), each with its line in the file (the header is line
/// 1), and a problem for every row that cannot be read, with its line and
/// field. A frame and line given twice is an error on the second row.
pub fn parse_csv(bytes: &[u8]) -> (Vec<(usize, ObjectDepth)>, Vec<LineProblem>) {
    let mut rows = Vec::new();
    let mut problems = Vec::new();
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let header = match r.headers() {
        Ok(h) => h.clone(),
        Err(e) => {
            problems.push(LineProblem::error(
                "depth_table",
                Some(1),
                None,
                format!("cannot read the header: {e}"),
            ));
            return (rows, problems);
        }
    };
    let mut index = [0usize; 5];
    for (k, name) in COLUMNS.iter().enumerate() {
        match header.iter().position(|h| h == *name) {
            Some(i) => index[k] = i,
            None => {
                problems.push(LineProblem::error(
                    "depth_table",
                    Some(1),
                    Some(name),
                    format!(
                        "column '{name}' is missing (the header must name {})",
                        COLUMNS.join(", ")
                    ),
                ));
            }
        }
    }
    if !problems.is_empty() {
        return (rows, problems);
    }
    let mut seen = std::collections::HashSet::new();
    for (k, record) in r.records().enumerate() {
        let line = k + 2;
        let record = match record {
            Ok(rec) => rec,
            Err(e) => {
                problems.push(LineProblem::error(
                    "depth_table",
                    Some(line),
                    None,
                    e.to_string(),
                ));
                continue;
            }
        };
        let field = |c: usize| record.get(index[c]).unwrap_or("");
        let bad = |c: usize, msg: String| {
            LineProblem::error("depth_table", Some(line), Some(COLUMNS[c]), msg)
        };
        let row = (|| {
            let frame = field(0).to_string();
            check_frame_id(&frame).map_err(|m| bad(0, m))?;
            let obj_line: usize = field(1)
                .parse()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| bad(1, format!("'{}' is not a line number", field(1))))?;
            let class = ObjectClass::from_name(field(2))
                .ok_or_else(|| bad(2, format!("'{}' is not a KITTI class", field(2))))?;
            let z_gt = parse_finite(field(3)).map_err(|m| bad(3, m))?;
            let z_pred = parse_finite(field(4)).map_err(|m| bad(4, m))?;
            if !seen.insert((frame.clone(), obj_line)) {
                return Err(bad(
                    1,
                    format!("frame {frame} line {obj_line} is given twice"),
                ));
            }
            Ok(ObjectDepth {
                frame,
                line: obj_line,
                class,
                z_gt,
                z_pred,
            })
        })();
        match row {
            Ok(r) => rows.push((line, r)),
            Err(p) => problems.push(p),
        }
    }
    (rows, problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip() {
        let rows = vec![
            ObjectDepth {
                frame: "000001".into(),
                line: 3,
                class: ObjectClass::CAR,
                z_gt: 12.5,
                z_pred: 13.0625,
            },
            ObjectDepth {
                frame: "000007".into(),
                line: 1,
                class: ObjectClass::PEDESTRIAN,
                z_gt: 8.0,
                z_pred: 7.75,
            },
        ];
        let bytes = to_csv(&rows).unwrap();
        assert!(bytes.starts_with(b"frame,line,class,z_gt,z_pred\n"));
        let (back, problems) = parse_csv(&bytes);
        assert!(problems.is_empty(), "{problems:?}");
        assert_eq!(back, vec![(2, rows[0].clone()), (3, rows[1].clone())]);
    }

    #[test]
    fn bad_rows_name_their_line_and_field() {
        let text = "z_pred,frame,line,class,z_gt\n\
                    10,000001,2,Car,9.5\n\
                    abc,000001,3,Car,9.5\n\
                    10,000001,0,Car,9.5\n\
                    10,000001,4,Truckk,9.5\n\
                    10,a/b,4,Car,9.5\n\
                    11,000001,2,Car,9.5\n";
        let (rows, problems) = parse_csv(text.as_bytes());
        assert_eq!(rows.len(), 1);
        assert_eq!((rows[0].0, rows[0].1.z_pred), (2, 10.0));
        let at: Vec<(Option<usize>, Option<&str>)> = problems
            .iter()
            .map(|p| (p.line, p.field.as_deref()))
            .collect();
        assert_eq!(
            at,
            vec![
                (Some(3), Some("z_pred")),
                (Some(4), Some("line")),
                (Some(5), Some("class")),
                (Some(6), Some("frame")),
                (Some(7), Some("line")),
            ]
        );
        let (_, p) = parse_csv(b"frame,line,class,z_gt\n");
        assert_eq!(p[0].field.as_deref(), Some("z_pred"));
    }
}
