//! `kitti-prep serve`: a local web app over a split and any number of
//! prediction folders: the object table (filtered, sorted, paged, the view
//! kept in the URL), the frame view (show's drawing, the bird's-eye view,
//! the augmentation preview) and the summaries (stats' tables, eval's
//! tables and curves), each figure linked to the objects behind it.
//!
//! Every value comes from the library's rules: the repair
//! ([`fix_box`]), the targets' skip reasons ([`encode_frame`] with
//! `targets`' defaults), eval's assignment ([`object_matches`] at the
//! curve's end, as `eval --matches`), and the frame's picture from
//! `show`'s renderer ([`super::show::render`]), called, not copied.
//! Inputs are read once at start (the frame pictures on request) and never
//! written. The HTTP layer is `tiny_http`; the page, script and style are
//! compiled in ([`crate::serve::assets`]).
//!
//! A `--dataset PROFILE` flag (the dataset conventions) comes with the
//! conventions type; until then the KITTI conventions apply.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use clap::Args;
use rayon::prelude::*;
use serde_json::{json, Value as Json};

use super::args::{parse_augment_spec, DatasetArgs, ImageSizeArgs};
use super::show::{encode_png, read_frame, Layer, ShowOptions};
use super::Outcome;
use crate::errln;
use crate::eval::config::class_specs;
use crate::eval::files::{load_results, load_truth, results_outside_split};
use crate::eval::matches::{object_matches, MatchThreshold, Role};
use crate::eval::report::{render_curves, to_json, to_text};
use crate::eval::{evaluate, Evaluation, Frame, Metric, Options, OverlapKind};
use crate::geometry::iou::iou_2d;
use crate::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};
use crate::kitti::frame::load_frame;
use crate::kitti::repair::fix_box;
use crate::kitti::{Dataset, ImageSizes, Label};
use crate::problem::{Problem, Severity};
use crate::serve::assets;
use crate::serve::query::{page_json, parse_query, row_json, select, Query};
use crate::serve::table::{MatchInfo, ObjectRow, ObjectTable, COLUMNS, METRICS};
use crate::targets::encode::{encode_frame, SampleSpec, TargetConfig};

/// Browse a split and detectors' results in the web browser: the object
/// table with filters on every column, the frame view, the summaries.
///
/// Serves a local web app (bound to 127.0.0.1 unless --host says
/// otherwise) over the split's labels and each --pred folder's
/// detections, with eval's assignment (metric 2d, bev or 3d, each class's
/// official IoU, moderate, at the curve's lowest threshold, as `eval
/// --matches`). Reads everything once at start and writes nothing. Prints
/// the address on the first line of standard output; Ctrl-C stops it (exit
/// 0). A file that cannot be read is listed on the page with its place.
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// A result folder (FRAME.txt files with a score, as `eval --pred`);
    /// repeat for several detectors, shown side by side.
    #[arg(long, value_name = "DIR")]
    pub pred: Vec<PathBuf>,

    /// The frames: a split name (ImageSets/NAME.txt) or a file of ids.
    /// Default: every label file.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// The port to listen on (0: any free port; the first line printed
    /// says which).
    #[arg(long, value_name = "N", default_value_t = 8000)]
    pub port: u16,

    /// The address to listen on. Anything but a loopback address makes
    /// the data readable by whoever reaches the machine.
    #[arg(long, value_name = "HOST", default_value = "127.0.0.1")]
    pub host: String,

    /// Stop after answering N requests (for scripts and tests).
    #[arg(long, value_name = "N")]
    pub max_requests: Option<usize>,

    /// Stop after SECS seconds (for scripts and tests).
    #[arg(long, value_name = "SECS")]
    pub stop_after: Option<f64>,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

/// Everything the server answers from.
pub struct State {
    pub ds: Dataset,
    pub split_name: String,
    pub sizes: ImageSizes,
    pub table: ObjectTable,
    /// Frame id to its index in `table.frames`.
    pub frame_index: HashMap<String, usize>,
    /// Per frame: the image size, when it could be read.
    pub frame_sizes: Vec<Option<(u32, u32)>>,
    /// Every problem found reading the inputs, located.
    pub problems: Vec<Problem>,
    pub pred_dirs: Vec<PathBuf>,
    /// Per prediction folder: eval's evaluation of the split.
    pub evaluations: Vec<Evaluation>,
    /// stats' tables of the split, as JSON (name, title, rows).
    pub stats: Json,
}

/// The name a source is shown by: the folder's name, made unique.
fn source_names(dirs: &[PathBuf]) -> Vec<String> {
    let mut names = vec!["gt".to_string()];
    for d in dirs {
        let base = d
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| d.display().to_string());
        let mut name = base.clone();
        let mut k = 2;
        while names.contains(&name) {
            name = format!("{base}_{k}");
            k += 1;
        }
        names.push(name);
    }
    names
}

/// What one frame gives the table.
struct FrameRows {
    rows: Vec<ObjectRow>,
    size: Option<(u32, u32)>,
    /// stats' records of the frame.
    records: Vec<crate::stats::objects::ObjectRecord>,
    problems: Vec<Problem>,
}

/// One frame's ground-truth rows (with the repair and the targets when the
/// frame can be encoded) and stats' records.
fn frame_rows(ds: &Dataset, sizes: &ImageSizes, id: &str, frame: usize) -> FrameRows {
    let loaded = load_frame(ds, id, sizes);
    let mut problems = loaded.problems.clone();
    let mut rows = Vec::new();
    let mut records = Vec::new();
    let size = loaded.size.map(|s| s.0);
    let Some(labels) = &loaded.labels else {
        return FrameRows {
            rows,
            size,
            records,
            problems,
        };
    };
    let parts = loaded.parts().ok();
    let cam = parts.and_then(|p| p.calib.camera(Divisor::Homogeneous));
    let objects: Vec<(usize, &Label)> = labels.objects().collect();
    let targets = match (parts, &cam) {
        (Some(p), Some(cam)) => {
            problems.extend(p.invalid_objects(ds, id));
            records = crate::stats::objects::frame_records(
                id,
                p.labels,
                p.calib,
                p.size,
                &crate::stats::StatsOptions {
                    levels: ds.profile.difficulty,
                    ..crate::stats::StatsOptions::default()
                },
            );
            Some(encode_frame(
                &objects,
                cam,
                p.calib,
                p.size,
                &TargetConfig::of_profile(ds.profile),
            ))
        }
        _ => None,
    };
    for (k, (line, label)) in objects.iter().enumerate() {
        if label.is_dontcare() {
            continue;
        }
        let fix = match (&cam, size) {
            (Some(cam), Some(size)) => Some(fix_box(
                label,
                cam,
                size,
                ClipMode::Hull,
                DEFAULT_NEAR_PLANE,
            )),
            _ => None,
        };
        let projected = fix.and_then(|f| f.rect);
        rows.push(ObjectRow {
            source: 0,
            frame,
            line: *line,
            class: label.class_name.clone(),
            difficulty: crate::kitti::difficulty::difficulty_in(
                &ds.profile.difficulty,
                label,
                crate::kitti::difficulty::HeightRule::Devkit,
            ),
            depth: label.z,
            occlusion: Some(label.occluded),
            truncation: Some(label.truncated),
            bbox: label.bbox,
            repair: fix.map(|f| f.status.as_str()),
            repair_iou: projected.map(|p| iou_2d(&p, &label.bbox)),
            repair_shift: projected.map(|p| p.max_edge_shift(&label.bbox)),
            projected,
            target: targets
                .as_ref()
                .map(|t| t[k].skip.map_or("kept", |r| r.as_str())),
            score: None,
            matches: Vec::new(),
        });
    }
    FrameRows {
        rows,
        size,
        records,
        problems,
    }
}

/// Reads the split, every prediction folder, and builds the table.
pub fn load(args: &ServeArgs) -> anyhow::Result<State> {
    let (ds, split) =
        Dataset::open_split(&args.root, args.dataset.profile()?, args.split.as_deref())?;
    if split.ids.is_empty() {
        anyhow::bail!("split '{}' has no frames", split.name);
    }
    for dir in &args.pred {
        if !dir.is_dir() {
            anyhow::bail!("--pred {}: not a directory", dir.display());
        }
    }
    let sizes = args.sizes.load()?;
    let ids = &split.ids;
    let mut frame_index = HashMap::new();
    for (k, id) in ids.iter().enumerate() {
        frame_index.entry(id.clone()).or_insert(k);
    }
    let per_frame: Vec<_> = ids
        .par_iter()
        .enumerate()
        .map(|(k, id)| frame_rows(&ds, &sizes, id, k))
        .collect();
    let mut table = ObjectTable {
        frames: ids.clone(),
        sources: source_names(&args.pred),
        rows: Vec::new(),
    };
    let mut problems = Vec::new();
    let mut frame_sizes = Vec::with_capacity(ids.len());
    let mut records = Vec::new();
    // Per frame: the row of each ground-truth line.
    let mut gt_rows: Vec<HashMap<usize, usize>> = Vec::with_capacity(ids.len());
    for f in per_frame {
        let mut by_line = HashMap::new();
        for r in f.rows {
            by_line.insert(r.line, table.rows.len());
            table.rows.push(r);
        }
        gt_rows.push(by_line);
        frame_sizes.push(f.size);
        records.extend(f.records);
        problems.extend(f.problems);
    }
    for r in &mut table.rows {
        r.matches = vec![[None; 3]; args.pred.len()];
    }

    // eval's reading of the same labels (its own rules: lines of unknown
    // type left out), then each folder's assignment.
    let truth: Vec<_> = ids
        .par_iter()
        .map(|id| load_truth(&ds.label_dir, id, ds.profile))
        .collect();
    let eval_classes = ds.profile.evaluated_classes();
    let specs = class_specs(&eval_classes, ds.profile)?;
    let mut evaluations = Vec::new();
    for (k, dir) in args.pred.iter().enumerate() {
        let source = k + 1;
        let loaded: Vec<_> = ids
            .par_iter()
            .map(|id| load_results(dir, id, &eval_classes, ds.profile))
            .collect();
        let mut frames = Vec::with_capacity(ids.len());
        let mut det_rows: Vec<Vec<usize>> = Vec::with_capacity(ids.len());
        for (f, (l, t)) in loaded.into_iter().zip(&truth).enumerate() {
            problems.extend(l.problems);
            let detections = t.level_detections(l.detections);
            let mut rows_here = Vec::with_capacity(detections.len());
            for (d, &line) in detections.iter().zip(&l.lines) {
                rows_here.push(table.rows.len());
                table.rows.push(ObjectRow {
                    source,
                    frame: f,
                    line,
                    class: d.class.map_or("unknown", |c| c.name()).to_string(),
                    difficulty: None,
                    depth: d.box3d.z,
                    occlusion: None,
                    truncation: None,
                    bbox: d.bbox,
                    repair: None,
                    repair_iou: None,
                    repair_shift: None,
                    projected: None,
                    target: None,
                    score: Some(d.score),
                    matches: vec![[None; 3]],
                });
            }
            det_rows.push(rows_here);
            frames.push(Frame {
                ground_truth: t.ground_truth.clone(),
                detections,
            });
        }
        problems.extend(results_outside_split(dir, &split)?);
        let sets = object_matches(
            &frames,
            &specs,
            Options::default(),
            &OverlapKind::ALL,
            MatchThreshold::CurveEnd,
        );
        for set in &sets {
            let m = OverlapKind::ALL
                .iter()
                .position(|&o| o == set.kind)
                .expect("a kind");
            for r in &set.rows {
                let f = &frames[r.frame];
                let gt_line = |g: usize| truth[r.frame].lines[g];
                let (gt, det) = match r.role {
                    Role::GroundTruth => (Some(r.index), r.partner),
                    Role::Detection => (r.partner, Some(r.index)),
                };
                let depth_error = gt
                    .zip(det)
                    .map(|(g, d)| f.detections[d].box3d.z - f.ground_truth[g].box3d.z);
                match r.role {
                    Role::GroundTruth => {
                        let Some(&row) = gt_rows[r.frame].get(&gt_line(r.index)) else {
                            continue;
                        };
                        let partner_line = r.partner.map(|d| table.rows[det_rows[r.frame][d]].line);
                        table.rows[row].matches[k][m] = Some(MatchInfo {
                            status: r.status,
                            iou: r.iou,
                            partner_line,
                            depth_error,
                            partner_score: r.partner.map(|d| f.detections[d].score),
                        });
                    }
                    Role::Detection => {
                        let row = det_rows[r.frame][r.index];
                        table.rows[row].matches[0][m] = Some(MatchInfo {
                            status: r.status,
                            iou: r.iou,
                            partner_line: r.partner.map(gt_line),
                            depth_error,
                            partner_score: None,
                        });
                    }
                }
            }
        }
        evaluations.push(evaluate(&frames, &specs, Options::default()));
    }
    let stats =
        stats_tables(&records, ds.profile).unwrap_or_else(|e| json!({"error": e.to_string()}));
    Ok(State {
        ds,
        split_name: split.name,
        sizes,
        table,
        frame_index,
        frame_sizes,
        problems,
        pred_dirs: args.pred.clone(),
        evaluations,
        stats,
    })
}

/// stats' tables of the split (its default options and classes).
fn stats_tables(
    records: &[crate::stats::objects::ObjectRecord],
    profile: &crate::kitti::profile::DatasetProfile,
) -> anyhow::Result<Json> {
    use crate::stats::render::json_rows;
    use crate::stats::tables;
    let opts = crate::stats::StatsOptions {
        levels: profile.difficulty,
        ..crate::stats::StatsOptions::default()
    };
    let classes: Vec<String> = profile
        .evaluated_classes()
        .iter()
        .map(|c| c.name().to_string())
        .collect();
    let pe = |e: polars::prelude::PolarsError| anyhow::anyhow!("stats: {e}");
    let objects = crate::stats::objects::object_table(records, &classes, &opts).map_err(pe)?;
    let selected = tables::where_true(&objects, "selected").map_err(pe)?;
    let list = [
        (
            "class_difficulty",
            "Objects per class and devkit difficulty",
            tables::class_difficulty(&objects).map_err(pe)?,
        ),
        (
            "depth_bins",
            "Depth distribution per class",
            tables::depth_bins(&selected, opts.depth_bin_m).map_err(pe)?,
        ),
        (
            "misalignment",
            "Annotated against projected 2D boxes",
            tables::misalignment(&selected).map_err(pe)?,
        ),
        (
            "formula_error",
            "Depth formula error against the labelled z",
            tables::formula_error(&selected).map_err(pe)?,
        ),
    ];
    Ok(Json::Array(
        list.iter()
            .map(|(name, title, df)| json!({"name": name, "title": title, "rows": json_rows(df)}))
            .collect(),
    ))
}

/// An answer: status, content type, body.
pub struct Reply {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
}

impl Reply {
    fn new(status: u16, content_type: &'static str, body: impl Into<Vec<u8>>) -> Reply {
        Reply {
            status,
            content_type,
            body: body.into(),
        }
    }

    fn json(v: &Json) -> Reply {
        Reply::new(200, "application/json", v.to_string())
    }

    fn error(status: u16, msg: impl std::fmt::Display) -> Reply {
        Reply::new(
            status,
            "application/json",
            json!({"error": msg.to_string()}).to_string(),
        )
    }

    fn not_found(path: &str) -> Reply {
        Reply::error(404, format!("{path}: not found"))
    }
}

/// The decoded query pairs of a query string.
fn pairs(qs: &str) -> Vec<(String, String)> {
    form_urlencoded::parse(qs.as_bytes()).into_owned().collect()
}

fn param<'a>(pairs: &'a [(String, String)], key: &str) -> Option<&'a str> {
    pairs
        .iter()
        .rev()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
}

/// Answers one request: `method` and the URL as the request line gives it
/// (path and query string, percent-encoded).
pub fn route(state: &State, method: &str, url: &str) -> Reply {
    if method != "GET" && method != "HEAD" {
        return Reply::error(405, format!("{method}: only GET is served"));
    }
    let (raw_path, qs) = url.split_once('?').unwrap_or((url, ""));
    let Ok(path) = percent_encoding::percent_decode_str(raw_path).decode_utf8() else {
        return Reply::not_found(raw_path);
    };
    let path = path.as_ref();
    let q = pairs(qs);
    let frame_of = |id: &str| state.frame_index.get(id).copied();
    match path {
        "/" | "/summary" | "/problems" => {
            Reply::new(200, "text/html; charset=utf-8", assets::INDEX_HTML)
        }
        "/static/app.js" => Reply::new(200, "text/javascript; charset=utf-8", assets::APP_JS),
        "/static/style.css" => Reply::new(200, "text/css; charset=utf-8", assets::STYLE_CSS),
        "/api/meta" => Reply::json(&meta_json(state)),
        "/api/objects" => match parse_query(q, &state.table) {
            Ok(query) => Reply::json(&page_json(&state.table, &query)),
            Err(e) => Reply::error(400, e),
        },
        "/api/nav" => match parse_query(q.clone(), &state.table) {
            Ok(query) => Reply::json(&nav_json(state, &query, param(&q, "at"))),
            Err(e) => Reply::error(400, e),
        },
        "/api/summary" => Reply::json(&summary_json(state)),
        "/api/problems" => Reply::json(&problems_json(state, None)),
        _ => {
            if let Some(id) = path.strip_prefix("/frame/") {
                return match frame_of(id) {
                    Some(_) => Reply::new(200, "text/html; charset=utf-8", assets::INDEX_HTML),
                    None => Reply::not_found(path),
                };
            }
            if let Some(id) = path.strip_prefix("/api/frame/") {
                return match (frame_of(id), parse_query(q, &state.table)) {
                    (None, _) => Reply::not_found(path),
                    (_, Err(e)) => Reply::error(400, e),
                    (Some(f), Ok(query)) => Reply::json(&frame_json(state, f, &query)),
                };
            }
            if let Some(id) = path
                .strip_prefix("/img/frame/")
                .and_then(|p| p.strip_suffix(".png"))
            {
                return match frame_of(id) {
                    None => Reply::not_found(path),
                    Some(f) => frame_png(state, f, &q),
                };
            }
            if let Some(rest) = path.strip_prefix("/img/pr/") {
                return pr_png(state, rest).unwrap_or_else(|| Reply::not_found(path));
            }
            Reply::not_found(path)
        }
    }
}

fn meta_json(state: &State) -> Json {
    let t = &state.table;
    let columns: Vec<Json> = COLUMNS
        .iter()
        .map(|c| {
            json!({"name": c.name, "kind": match c.kind {
                crate::serve::table::Kind::Num => "num",
                crate::serve::table::Kind::Set => "set",
            }, "doc": c.doc})
        })
        .collect();
    let errors = state
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .count();
    json!({
        "root": state.ds.data_dir.display().to_string(),
        "split": state.split_name,
        "frames": t.frames.len(),
        "rows": t.rows.len(),
        "sources": t.sources,
        "metrics": METRICS,
        "columns": columns,
        "problems": state.problems.len(),
        "errors": errors,
        "max_page_size": crate::serve::query::MAX_PAGE_SIZE,
    })
}

fn problems_json(state: &State, frame: Option<&str>) -> Json {
    let list: Vec<Json> = state
        .problems
        .iter()
        .filter(|p| frame.is_none() || p.frame.as_deref() == frame)
        .map(|p| json!({"severity": p.severity.as_str(), "frame": p.frame, "text": p.to_string()}))
        .collect();
    Json::Array(list)
}

/// The selected row at position `at` of the filtered set, with its
/// neighbours' positions.
fn nav_json(state: &State, q: &Query, at: Option<&str>) -> Json {
    let selected = select(&state.table, q);
    let at: usize = at.and_then(|a| a.parse().ok()).unwrap_or(0);
    let Some(&row) = selected.get(at) else {
        return json!({"total": selected.len(), "at": at, "row": null});
    };
    let frame_at = |k: usize| {
        selected
            .get(k)
            .map(|&i| &state.table.frames[state.table.rows[i].frame])
    };
    json!({
        "total": selected.len(),
        "at": at,
        "row": row_json(&state.table, row, q.view),
        "prev": at.checked_sub(1).map(|k| json!({"at": k, "frame": frame_at(k)})),
        "next": (at + 1 < selected.len()).then(|| json!({"at": at + 1, "frame": frame_at(at + 1)})),
    })
}

fn frame_json(state: &State, f: usize, q: &Query) -> Json {
    let t = &state.table;
    let rows: Vec<Json> = t
        .rows_of_frame(f)
        .map(|(i, _)| row_json(t, i, q.view))
        .collect();
    let id = &t.frames[f];
    json!({
        "id": id,
        "index": f,
        "size": state.frame_sizes[f],
        "image": state.ds.pngs.contains(id.as_str()),
        "sources": t.sources,
        "rows": rows,
        "problems": problems_json(state, Some(id)),
    })
}

/// The show options of a frame request: `pred=K` (a prediction folder, as
/// `show --pred`), `bev=1`, `augment=SPEC` (`show --augment`), `boxes=`
/// (`show --boxes`). `Err`: a parameter that does not parse.
fn show_options(
    state: &State,
    q: &[(String, String)],
) -> Result<(ShowOptions, Option<usize>), String> {
    let pred = match param(q, "pred") {
        None | Some("") => None,
        Some(name) => Some(
            state
                .table
                .sources
                .iter()
                .skip(1)
                .position(|s| s == name)
                .ok_or_else(|| format!("pred: no prediction folder '{name}'"))?,
        ),
    };
    let layers = match param(q, "boxes") {
        None | Some("") => vec![
            Layer::Annotated,
            Layer::Projected,
            Layer::ThreeD,
            Layer::Center,
        ],
        Some(list) => list
            .split(',')
            .map(|s| <Layer as clap::ValueEnum>::from_str(s, true))
            .collect::<Result<Vec<Layer>, String>>()
            .map_err(|e| format!("boxes: {e}"))?,
    };
    let sample = match param(q, "augment") {
        None | Some("") => None,
        Some(spec) => {
            let spec = parse_augment_spec(spec).map_err(|e| format!("augment: {e}"))?;
            Some(SampleSpec {
                augment: spec.augment(TargetConfig::default().input),
                convention: crate::geometry::augment::DepthConvention::Geometric,
            })
        }
    };
    // As `show` names the second set: the folder's name.
    let second_name = pred.map(|k| {
        let d = &state.pred_dirs[k];
        d.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| d.display().to_string())
    });
    Ok((
        ShowOptions {
            layers,
            bev: matches!(param(q, "bev"), Some("1") | Some("true")),
            targets: TargetConfig::of_profile(state.ds.profile),
            sample,
            second_name,
        },
        pred,
    ))
}

/// show's picture of a frame.
fn frame_png(state: &State, f: usize, q: &[(String, String)]) -> Reply {
    let (opts, pred) = match show_options(state, q) {
        Ok(o) => o,
        Err(e) => return Reply::error(400, e),
    };
    let id = &state.table.frames[f];
    let pred_dir = pred.map(|k| state.pred_dirs[k].as_path());
    // The count of data errors is show's exit status; the page shows the
    // frame's problems itself.
    let data_errors = std::sync::atomic::AtomicUsize::new(0);
    match read_frame(&state.ds, id, &state.sizes, None, pred_dir, &data_errors) {
        Ok(input) => {
            let (img, _) = super::show::render(&input, &opts);
            match encode_png(&img) {
                Ok(png) => Reply::new(200, "image/png", png),
                Err(e) => Reply::error(500, format!("frame {id}: {e}")),
            }
        }
        Err(errors) => Reply::error(422, errors.join("\n")),
    }
}

/// `/img/pr/K/CLASS/METRIC.png`: eval's precision-recall plot.
fn pr_png(state: &State, rest: &str) -> Option<Reply> {
    let rest = rest.strip_suffix(".png")?;
    let mut parts = rest.split('/');
    let (k, class, metric) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() {
        return None;
    }
    let e = state.evaluations.get(k.parse::<usize>().ok()?)?;
    let c = e.classes.iter().find(|c| c.spec.class.name() == class)?;
    let m = Metric::ALL.into_iter().find(|m| m.key() == metric)?;
    Some(match render_curves(c, m) {
        Ok(png) => Reply::new(200, "image/png", png),
        Err(e) => Reply::error(500, e),
    })
}

fn summary_json(state: &State) -> Json {
    let t = &state.table;
    let count =
        |qs: String| -> usize { parse_query(pairs(&qs), t).map_or(0, |q| select(t, &q).len()) };
    let evals: Vec<Json> = state
        .evaluations
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let name = &t.sources[k + 1];
            let classes: Vec<Json> = e
                .classes
                .iter()
                .map(|c| {
                    let class = c.spec.class.name();
                    let metrics: Vec<Json> = METRICS
                        .iter()
                        .map(|m| {
                            let det = |s: &str| format!("source={name}&class={class}&metric={m}&status={s}");
                            let tp = det("tp");
                            let fp = det("fp");
                            let fn_ = format!("source=gt&vs={name}&class={class}&metric={m}&status=fn");
                            let metric = Metric::ALL
                                .into_iter()
                                .find(|x| x.key() == *m)
                                .expect("a metric");
                            let ap = c.ap(
                                metric,
                                0,
                                crate::kitti::difficulty::Difficulty::Moderate,
                                crate::eval::curve::Sampling::R40,
                            );
                            json!({
                                "metric": m,
                                "ap40_moderate": ap,
                                "tp": {"count": count(tp.clone()), "query": tp},
                                "fp": {"count": count(fp.clone()), "query": fp},
                                "fn": {"count": count(fn_.clone()), "query": fn_},
                            })
                        })
                        .collect();
                    json!({"class": class, "detections": c.n_detections, "objects": c.n_objects, "metrics": metrics})
                })
                .collect();
            json!({
                "index": k,
                "source": name,
                "dir": state.pred_dirs[k].display().to_string(),
                "text": to_text(e, &state.split_name, &state.pred_dirs[k], false),
                "ap": to_json(e),
                "classes": classes,
            })
        })
        .collect();
    json!({"split": state.split_name, "frames": t.frames.len(), "stats": state.stats, "eval": evals})
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// How many threads answer requests (a browser asks for a frame's pictures
/// side by side).
const WORKERS: usize = 4;

pub fn run(args: &ServeArgs) -> anyhow::Result<Outcome> {
    if let Some(s) = args.stop_after {
        if !(s.is_finite() && s > 0.0) {
            anyhow::bail!("--stop-after must be a positive number of seconds, got {s}");
        }
    }
    if args.max_requests == Some(0) {
        anyhow::bail!("--max-requests must be at least 1");
    }
    let addr = format!("{}:{}", args.host, args.port);
    // Listen first: a port taken is known before the data is read.
    let server = listen(&addr)?;
    let started = Instant::now();
    let state = load(args)?;
    let errors = state
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .count();
    for p in state.problems.iter().take(20) {
        errln!("{p}");
    }
    if state.problems.len() > 20 {
        errln!(
            "... and {} more problems (listed on the page)",
            state.problems.len() - 20
        );
    }
    let local = server
        .server_addr()
        .to_ip()
        .map_or(addr.clone(), |a| a.to_string());
    let n_gt = state.table.rows.iter().filter(|r| r.source == 0).count();
    crate::io::write_stdout(&format!(
        "kitti-prep serve: http://{local}/ ({} frames of split {}, {n_gt} objects, {} detections, {errors} errors; read in {:.2} s; Ctrl-C stops)\n",
        state.table.frames.len(),
        state.split_name,
        state.table.rows.len() - n_gt,
        started.elapsed().as_secs_f64()
    ))?;
    // SAFETY: the handler only stores to an atomic, which is
    // async-signal-safe.
    unsafe {
        let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    let served = AtomicUsize::new(0);
    let deadline = args
        .stop_after
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    std::thread::scope(|s| {
        for _ in 0..WORKERS {
            s.spawn(|| {
                while !STOP.load(Ordering::SeqCst) {
                    if deadline.is_some_and(|d| Instant::now() >= d) {
                        STOP.store(true, Ordering::SeqCst);
                        break;
                    }
                    let req = match server.recv_timeout(Duration::from_millis(100)) {
                        Ok(Some(req)) => req,
                        Ok(None) => continue,
                        Err(e) => {
                            errln!("kitti-prep serve: {e}");
                            continue;
                        }
                    };
                    answer(&state, req);
                    let n = served.fetch_add(1, Ordering::SeqCst) + 1;
                    if args.max_requests.is_some_and(|m| n >= m) {
                        STOP.store(true, Ordering::SeqCst);
                    }
                }
            });
        }
    });
    errln!(
        "kitti-prep serve: stopped after {} requests",
        served.load(Ordering::SeqCst)
    );
    Ok(Outcome::Success)
}

/// The server on `addr`, its sockets without Nagle's delay: tiny_http
/// writes a reply's headers and its body in two writes, and with Nagle the
/// body waited for the browser's delayed ACK of the headers, 40 ms on every
/// reply over a kilobyte (Linux passes the option on to accepted sockets).
fn listen(addr: &str) -> anyhow::Result<tiny_http::Server> {
    let cannot = |e: &dyn std::fmt::Display| {
        let hint = if e.to_string().contains("in use") {
            " (another server has the port: give --port N, or --port 0 for any free one)"
        } else {
            ""
        };
        anyhow::anyhow!("{addr}: cannot listen: {e}{hint}")
    };
    let listener = std::net::TcpListener::bind(addr).map_err(|e| cannot(&e))?;
    let on: libc::c_int = 1;
    // SAFETY: a valid socket descriptor owned by `listener`, and a c_int
    // option of the size given.
    let rc = unsafe {
        use std::os::fd::AsRawFd as _;
        libc::setsockopt(
            listener.as_raw_fd(),
            libc::IPPROTO_TCP,
            libc::TCP_NODELAY,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        // Slower replies, not wrong ones.
        errln!(
            "kitti-prep serve: note: TCP_NODELAY not set: {}",
            std::io::Error::last_os_error()
        );
    }
    tiny_http::Server::from_listener(listener, None).map_err(|e| cannot(&e))
}

fn answer(state: &State, req: tiny_http::Request) {
    let reply = route(state, req.method().as_str(), req.url());
    let header = |k: &str, v: &str| {
        tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("an ASCII header")
    };
    let head = req.method() == &tiny_http::Method::Head;
    let body = if head { Vec::new() } else { reply.body };
    let resp = tiny_http::Response::from_data(body)
        .with_status_code(reply.status)
        .with_header(header("Content-Type", reply.content_type))
        .with_header(header("X-Content-Type-Options", "nosniff"))
        .with_header(header("Cache-Control", "no-store"));
    // A browser that went away is no error of ours.
    let _ = req.respond(resp);
}
