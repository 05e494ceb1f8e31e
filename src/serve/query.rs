//! A view of the object table as the URL's query string gives it: filters
//! on any column (`depth=40-inf`, `class=Car,Van`), the sort
//! (`sort=-score`), the page (`page=0&size=100`) and the assignment the
//! match columns read (`metric=2d`, `vs=FOLDER`). The same query string is
//! the page's URL and the JSON API's, so a view can be sent as a link.

use std::cmp::Ordering;
use std::collections::BTreeMap;

use serde_json::{json, Map, Value as Json};

use super::table::{column_index, Kind, ObjectTable, Value, View, COLUMNS, METRICS};

/// The default page size.
pub const DEFAULT_PAGE_SIZE: usize = 100;
/// The largest page size the API answers.
pub const MAX_PAGE_SIZE: usize = 1000;

/// One column's filter.
#[derive(Debug, Clone, PartialEq)]
pub enum Filter {
    /// `lo <= v < hi` (`hi` infinite: `lo <= v`).
    Range(f64, f64),
    /// The value is one of these names.
    Set(Vec<String>),
}

impl Filter {
    fn keeps(&self, v: Value) -> bool {
        match (self, v) {
            (Filter::Range(lo, hi), Value::Num(x)) => x >= *lo && x < *hi,
            (Filter::Set(names), Value::Text(t)) => names.iter().any(|n| n == t),
            (Filter::Set(names), Value::Num(x)) => names.iter().any(|n| n.parse() == Ok(x)),
            _ => false,
        }
    }
}

/// A parsed query string.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// By column index.
    pub filters: Vec<(usize, Filter)>,
    /// Column and descending.
    pub sort: Option<(usize, bool)>,
    pub page: usize,
    pub size: usize,
    pub view: View,
}

impl Default for Query {
    fn default() -> Self {
        Query {
            filters: Vec::new(),
            sort: None,
            page: 0,
            size: DEFAULT_PAGE_SIZE,
            view: View::default(),
        }
    }
}

/// A range `lo-hi`: two numbers (`inf`, `-inf` allowed) around a `-`; a
/// leading minus belongs to `lo`.
pub fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let num = |t: &str| -> Option<f64> {
        match t.trim() {
            "inf" | "+inf" => Some(f64::INFINITY),
            "-inf" => Some(f64::NEG_INFINITY),
            t => t.parse::<f64>().ok().filter(|v| v.is_finite()),
        }
    };
    let bytes = s.as_bytes();
    for (i, &b) in bytes.iter().enumerate().skip(1) {
        if b == b'-' && !matches!(bytes[i - 1], b'e' | b'E' | b'-') {
            if let (Some(lo), Some(hi)) = (num(&s[..i]), num(&s[i + 1..])) {
                if lo > hi {
                    return Err(format!("'{s}': the range's start is above its end"));
                }
                return Ok((lo, hi));
            }
        }
    }
    Err(format!(
        "'{s}' is not a range lo-hi (numbers or inf, e.g. 40-inf or -1.5-0.5)"
    ))
}

/// Parses a query string (already split into decoded pairs) against the
/// table: unknown parameters, values that do not parse and page sizes out
/// of `1..=MAX_PAGE_SIZE` are errors (the API answers them with 400).
pub fn parse_query(
    pairs: impl IntoIterator<Item = (String, String)>,
    table: &ObjectTable,
) -> Result<Query, String> {
    let mut q = Query::default();
    for (key, value) in pairs {
        if value.is_empty() {
            continue;
        }
        match key.as_str() {
            "sort" => {
                let (name, desc) = match value.strip_prefix('-') {
                    Some(n) => (n, true),
                    None => (value.as_str(), false),
                };
                let c = column_index(name).ok_or_else(|| format!("sort: no column '{name}'"))?;
                q.sort = Some((c, desc));
            }
            "page" => {
                q.page = value
                    .parse()
                    .map_err(|_| format!("page: '{value}' is not a page number"))?
            }
            "size" => {
                let n: usize = value
                    .parse()
                    .map_err(|_| format!("size: '{value}' is not a page size"))?;
                if !(1..=MAX_PAGE_SIZE).contains(&n) {
                    return Err(format!(
                        "size: {n} is out of range (1 to {MAX_PAGE_SIZE} rows a page)"
                    ));
                }
                q.size = n;
            }
            "metric" => {
                q.view.metric = METRICS
                    .iter()
                    .position(|m| *m == value)
                    .ok_or_else(|| format!("metric: '{value}' is none of {}", METRICS.join(", ")))?
            }
            "vs" => {
                q.view.against = table
                    .sources
                    .iter()
                    .skip(1)
                    .position(|s| *s == value)
                    .ok_or_else(|| format!("vs: no prediction folder '{value}'"))?
            }
            // Parameters of the pages (the frame view's), not of the table.
            "at" | "obj" | "pred" | "bev" | "augment" | "boxes" | "tab" => {}
            name => {
                let c = column_index(name).ok_or_else(|| format!("no column '{name}'"))?;
                let filter = match COLUMNS[c].kind {
                    Kind::Num => {
                        let (lo, hi) = parse_range(&value).map_err(|e| format!("{name}: {e}"))?;
                        Filter::Range(lo, hi)
                    }
                    Kind::Set => Filter::Set(
                        value
                            .split(',')
                            .map(|s| s.trim().to_string())
                            .filter(|s| !s.is_empty())
                            .collect(),
                    ),
                };
                q.filters.retain(|(k, _)| *k != c);
                q.filters.push((c, filter));
            }
        }
    }
    Ok(q)
}

/// Compares two cells: numbers by value, names as text, empty cells last
/// whichever the direction.
fn compare(a: Value, b: Value, desc: bool) -> Ordering {
    let o = match (a, b) {
        (Value::Null, Value::Null) => return Ordering::Equal,
        (Value::Null, _) => return Ordering::Greater,
        (_, Value::Null) => return Ordering::Less,
        (Value::Num(x), Value::Num(y)) => x.total_cmp(&y),
        (Value::Text(x), Value::Text(y)) => x.cmp(y),
        (Value::Num(_), Value::Text(_)) => Ordering::Less,
        (Value::Text(_), Value::Num(_)) => Ordering::Greater,
    };
    if desc {
        o.reverse()
    } else {
        o
    }
}

/// The rows the filters keep, in the query's order (table order when
/// there is no sort, and among equal values).
pub fn select(table: &ObjectTable, q: &Query) -> Vec<usize> {
    use rayon::prelude::*;
    let mut keep: Vec<usize> = (0..table.rows.len())
        .into_par_iter()
        .filter(|&i| {
            let r = &table.rows[i];
            q.filters
                .iter()
                .all(|(c, f)| f.keeps(r.value(*c, table, q.view)))
        })
        .collect();
    if let Some((c, desc)) = q.sort {
        // Each row's key read once, then a stable sort of (key, row).
        let mut keyed: Vec<(Value, usize)> = keep
            .par_iter()
            .map(|&i| (table.rows[i].value(c, table, q.view), i))
            .collect();
        keyed.par_sort_by(|a, b| compare(a.0, b.0, desc));
        keep = keyed.into_iter().map(|(_, i)| i).collect();
    }
    keep
}

/// A cell as JSON.
pub fn cell_json(v: Value) -> Json {
    match v {
        Value::Num(x) if x.is_finite() => json!(x),
        Value::Num(_) | Value::Null => Json::Null,
        Value::Text(t) => json!(t),
    }
}

/// One row as a JSON object of every column, with its index (`id`).
pub fn row_json(table: &ObjectTable, i: usize, view: View) -> Json {
    let r = &table.rows[i];
    let mut m = Map::new();
    m.insert("id".into(), json!(i));
    for (c, col) in COLUMNS.iter().enumerate() {
        m.insert(col.name.into(), cell_json(r.value(c, table, view)));
    }
    let b = &r.bbox;
    m.insert("bbox".into(), json!([b.x1, b.y1, b.x2, b.y2]));
    if let Some(p) = &r.projected {
        m.insert("projected".into(), json!([p.x1, p.y1, p.x2, p.y2]));
    }
    Json::Object(m)
}

/// Counts of the selected rows by source, class and status.
pub fn counts_json(table: &ObjectTable, selected: &[usize], view: View) -> Json {
    let mut by: [BTreeMap<String, usize>; 3] = Default::default();
    for (k, name) in ["source", "class", "status"].iter().enumerate() {
        let c = column_index(name).expect("a column");
        for &i in selected {
            let key = match table.rows[i].value(c, table, view) {
                Value::Text(t) => t.to_string(),
                _ => "-".to_string(),
            };
            *by[k].entry(key).or_default() += 1;
        }
    }
    let [source, class, status] = by;
    json!({"total": selected.len(), "source": source, "class": class, "status": status})
}

/// The API's answer for a query: the page of rows and the counts of the
/// whole filtered set.
pub fn page_json(table: &ObjectTable, q: &Query) -> Json {
    let selected = select(table, q);
    let start = q.page.saturating_mul(q.size).min(selected.len());
    let end = (start + q.size).min(selected.len());
    let rows: Vec<Json> = selected[start..end]
        .iter()
        .map(|&i| row_json(table, i, q.view))
        .collect();
    json!({
        "page": q.page,
        "size": q.size,
        "pages": selected.len().div_ceil(q.size),
        "offset": start,
        "counts": counts_json(table, &selected, q.view),
        "rows": rows,
    })
}

#[cfg(test)]
mod tests {
    use super::super::table::ObjectRow;
    use super::*;
    use crate::geometry::Rect;

    fn row(frame: usize, line: usize, class: &str, depth: f64, score: Option<f64>) -> ObjectRow {
        ObjectRow {
            source: usize::from(score.is_some()),
            frame,
            line,
            class: class.into(),
            difficulty: None,
            depth,
            occlusion: None,
            truncation: None,
            bbox: Rect::new(0.0, 0.0, 10.0, 30.0),
            repair: None,
            repair_iou: None,
            repair_shift: None,
            projected: None,
            target: None,
            score,
            matches: Vec::new(),
        }
    }

    fn table() -> ObjectTable {
        ObjectTable {
            frames: vec!["000000".into(), "000001".into()],
            sources: vec!["gt".into(), "det".into()],
            rows: vec![
                row(0, 1, "Car", 10.0, None),
                row(0, 2, "Van", 45.0, None),
                row(1, 1, "Car", 40.0, None),
                row(1, 1, "Car", 41.0, Some(0.9)),
                row(1, 2, "Pedestrian", 70.0, Some(0.2)),
            ],
        }
    }

    fn q(s: &str, t: &ObjectTable) -> Result<Query, String> {
        parse_query(form_urlencoded::parse(s.as_bytes()).into_owned(), t)
    }

    #[test]
    fn ranges_are_half_open_and_take_negative_numbers() {
        assert_eq!(parse_range("40-inf"), Ok((40.0, f64::INFINITY)));
        assert_eq!(parse_range("-1.5-0.5"), Ok((-1.5, 0.5)));
        assert_eq!(parse_range("-5--3"), Ok((-5.0, -3.0)));
        assert_eq!(parse_range("1e-3-2"), Ok((0.001, 2.0)));
        assert!(parse_range("5-3").unwrap_err().contains("above its end"));
        assert!(parse_range("abc").is_err());
        let t = table();
        assert_eq!(select(&t, &q("depth=40-45", &t).unwrap()), vec![2, 3]);
        assert_eq!(
            select(&t, &q("depth=40-inf", &t).unwrap()),
            vec![1, 2, 3, 4]
        );
    }

    #[test]
    fn sets_sort_and_pages() {
        let t = table();
        let query = q("class=Car,Van&sort=-depth&size=2&page=1", &t).unwrap();
        assert_eq!(select(&t, &query), vec![1, 3, 2, 0]);
        let page = page_json(&t, &query);
        assert_eq!(page["counts"]["total"], 4);
        assert_eq!(page["counts"]["class"]["Car"], 3);
        assert_eq!(page["pages"], 2);
        let ids: Vec<u64> = page["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["id"].as_u64().unwrap())
            .collect();
        assert_eq!(ids, vec![2, 0]);
        // Empty cells sort last either way.
        let by_score = select(&t, &q("sort=score", &t).unwrap());
        assert_eq!(&by_score[..2], &[4, 3]);
        let by_score = select(&t, &q("sort=-score", &t).unwrap());
        assert_eq!(&by_score[..2], &[3, 4]);
    }

    #[test]
    fn bad_queries_are_errors() {
        let t = table();
        assert!(q("size=1001", &t).unwrap_err().contains("out of range"));
        assert!(q("size=0", &t).is_err());
        assert!(q("colour=red", &t).unwrap_err().contains("no column"));
        assert!(q("depth=far", &t).unwrap_err().starts_with("depth:"));
        assert!(q("sort=-nothing", &t).is_err());
        assert!(q("vs=other", &t).is_err());
        assert!(q("vs=det&metric=3d", &t).is_ok());
        assert!(q("size=1000", &t).is_ok());
    }
}
