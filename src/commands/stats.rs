//! `kitti-prep stats`: the seed paper's depth statistics, the misalignment
//! of annotated and projected boxes and the error of the paper's depth
//! formulas, as Markdown or JSON, CSV and Parquet tables and PNG plots.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use polars::prelude::*;
use rayon::prelude::*;
use serde_json::{json, Value};

use anyhow::Context as _;

use super::args::{ClipArg, ImageSizeArgs, ProjectionArgs, ReportFormat};
use super::frame::{dataset_inputs, load_frame, FrameParts};
use super::Outcome;
use crate::errln;
use crate::geometry::binning::{centimetres, Rounding};
use crate::io::{check_output, write_stdout, OutputKind};
use crate::kitti::{Dataset, ObjectClass};
use crate::problem::Problem;
use crate::stats::objects::{frame_records, frame_table, object_table, FrameRecord};
use crate::stats::render::{json_rows, markdown, write_parquet, write_table, FloatStyle};
use crate::stats::spread::paper_layout;
use crate::stats::{plots, tables, BoxSource, SpreadHeight, StatsOptions};

/// Depth statistics, 2D/3D box misalignment and depth-formula error tables
/// (the seed paper's analyses), with plots.
///
/// Prints the tables as Markdown (or JSON) and writes each as CSV and
/// Parquet into --out, with objects.parquet (one row per object) and PNG
/// plots. Exit status 1 when some frames could not be read (the tables
/// cover the others).
#[derive(Debug, Clone, Args)]
pub struct StatsArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Split to analyse: a name (reads ImageSets/NAME.txt) or a file of
    /// ids. Default: every frame in label_2/.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Classes of tables 2-5 and the plots, comma-separated KITTI names
    /// (case does not matter). The dataset summary (table 1) always counts
    /// every class.
    #[arg(
        long,
        value_name = "CLASS,...",
        value_enum,
        ignore_case = true,
        value_delimiter = ',',
        default_value = "Car,Pedestrian,Cyclist",
        conflicts_with = "all_classes"
    )]
    pub classes: Vec<ObjectClass>,

    /// Tables 2-5 and the plots for every class but DontCare, in place of
    /// --classes.
    #[arg(long)]
    pub all_classes: bool,

    /// Output folder for the CSV, Parquet and PNG files (created if needed;
    /// never one of the input folders).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// What is printed on stdout: Markdown tables or one JSON document.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,

    /// How the projected box is fitted into the image (tables 4 and 5).
    #[arg(long, value_enum, default_value_t = ClipArg::Hull)]
    pub clip: ClipArg,

    /// Table 3: which 2D box the height h is measured on. `annotated`
    /// (the label's box) reproduces the paper's table; `projected` uses the
    /// box of the projected 3D box.
    #[arg(long, value_enum, default_value_t = SpreadBoxArg::Annotated)]
    pub spread_box: SpreadBoxArg,

    /// Table 3: how the fractional height becomes an integer h. `floor`
    /// (the default, an int() cast) reproduces the paper's table.
    #[arg(long, value_enum, default_value_t = RoundingArg::Floor)]
    pub spread_rounding: RoundingArg,

    /// Table 3: measure h as the pixel-row count y2 - y1 + 1 (MonoDLE's
    /// height) instead of the extent y2 - y1.
    #[arg(long)]
    pub spread_count_rows: bool,

    /// Also print table 3 in the paper's layout for these 2D heights (px),
    /// e.g. `30,35`: max, min and diff. of depth per 3D height, with the
    /// "avg." column at the class's mean H.
    #[arg(long, value_name = "H_PX,...", value_delimiter = ',')]
    pub print_spread: Vec<i64>,

    /// The 3D heights (m) that --print-spread shows as columns.
    #[arg(
        long,
        value_name = "METRES,...",
        value_delimiter = ',',
        default_value = "1.49,1.50,1.51,1.52"
    )]
    pub spread_heights: Vec<f64>,

    /// Width of the depth bins of table 2 and the plots, metres.
    #[arg(long, value_name = "METRES", default_value_t = 5.0)]
    pub depth_bin: f64,

    /// Width of the depth bins of tables 4 and 5, metres.
    #[arg(long, value_name = "METRES", default_value_t = 10.0)]
    pub coarse_bin: f64,

    /// Rows of table 3 printed on stdout per class (the largest depth
    /// spreads); the CSV and Parquet files always hold every group.
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub spread_top: usize,

    /// Write no PNG plots.
    #[arg(long)]
    pub no_plots: bool,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,

    #[command(flatten)]
    pub projection: ProjectionArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpreadBoxArg {
    /// The annotated 2D box of the label.
    Annotated,
    /// The 2D box of the projected 3D box (fitted by --clip).
    Projected,
}

impl From<SpreadBoxArg> for BoxSource {
    fn from(b: SpreadBoxArg) -> Self {
        match b {
            SpreadBoxArg::Annotated => BoxSource::Annotated,
            SpreadBoxArg::Projected => BoxSource::Projected,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RoundingArg {
    /// Towards minus infinity (an int() cast).
    Floor,
    /// To the nearest integer, halves away from zero.
    Round,
    /// Towards plus infinity.
    Ceil,
}

impl From<RoundingArg> for Rounding {
    fn from(r: RoundingArg) -> Self {
        match r {
            RoundingArg::Floor => Rounding::Floor,
            RoundingArg::Round => Rounding::Nearest,
            RoundingArg::Ceil => Rounding::Ceil,
        }
    }
}

/// The tables of one run, in output order: file stem, title, frame.
struct Tables {
    list: Vec<(&'static str, &'static str, DataFrame)>,
}

impl Tables {
    fn get(&self, name: &str) -> &DataFrame {
        &self.list.iter().find(|t| t.0 == name).expect("table").2
    }
}

pub fn run(args: &StatsArgs) -> anyhow::Result<Outcome> {
    // An empty list means every class.
    let classes: Vec<String> = if args.all_classes {
        Vec::new()
    } else {
        let mut names: Vec<String> = Vec::new();
        for c in &args.classes {
            if !names.iter().any(|n| n == c.name()) {
                names.push(c.name().to_string());
            }
        }
        names
    };
    for (flag, v) in [
        ("--depth-bin", args.depth_bin),
        ("--coarse-bin", args.coarse_bin),
    ] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{flag} must be a positive number of metres, got {v}");
        }
    }
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(args.split.as_deref())?;
    let inputs = dataset_inputs(&ds, &split, &args.sizes);
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let opts = StatsOptions {
        divisor: args.projection.projection.into(),
        clip: args.clip.into(),
        near: args.projection.near,
        spread_height: SpreadHeight {
            source: args.spread_box.into(),
            rounding: args.spread_rounding.into(),
            count_rows: args.spread_count_rows,
        },
        depth_bin_m: args.depth_bin,
        coarse_bin_m: args.coarse_bin,
    };

    type FrameResult = Result<
        (
            FrameRecord,
            Vec<crate::stats::objects::ObjectRecord>,
            Vec<Problem>,
        ),
        Vec<Problem>,
    >;
    let results: Vec<FrameResult> = split
        .ids
        .par_iter()
        .map(|id| {
            let frame = load_frame(&ds, id, &sizes);
            let invalid = frame
                .parts()
                .map(|p| p.invalid_objects(&ds, id))
                .unwrap_or_default();
            let FrameParts {
                labels,
                calib,
                size,
                size_source: source,
            } = frame.parts()?;
            let records = frame_records(id, labels, calib, size, &opts);
            let dontcare = labels.objects().filter(|(_, l)| l.is_dontcare()).count();
            Ok((
                FrameRecord {
                    frame: id.clone(),
                    objects: records.len(),
                    dontcare,
                    image: size,
                    size_source: source.as_str(),
                },
                records,
                invalid,
            ))
        })
        .collect();
    let mut frames = Vec::new();
    let mut records = Vec::new();
    let mut failed = 0usize;
    let mut invalid = 0usize;
    for r in results {
        match r {
            Ok((f, rs, problems)) => {
                frames.push(f);
                records.extend(rs);
                for p in problems {
                    invalid += 1;
                    errln!("{p} (left out of the tables)");
                }
            }
            Err(problems) => {
                failed += 1;
                for p in problems {
                    errln!("{p}");
                }
            }
        }
    }

    let pe = |e: PolarsError| anyhow::anyhow!("stats: {e}");
    let objects = object_table(&records, &classes, &opts).map_err(pe)?;
    let frames_df = frame_table(&frames).map_err(pe)?;
    let selected = tables::where_true(&objects, "selected").map_err(pe)?;
    let t = Tables {
        list: vec![
            (
                "summary",
                "1. Dataset summary",
                tables::dataset_summary(&frames_df, &objects, split.ids.len()).map_err(pe)?,
            ),
            (
                "class_difficulty",
                "1. Objects per class and devkit difficulty",
                tables::class_difficulty(&objects).map_err(pe)?,
            ),
            (
                "depth_bins",
                "2. Depth distribution per class",
                tables::depth_bins(&selected, opts.depth_bin_m).map_err(pe)?,
            ),
            (
                "depth_percentiles",
                "2. Depth percentiles per class",
                tables::depth_percentiles(&selected).map_err(pe)?,
            ),
            (
                "spread_same_h_H",
                "3. Depth spread of objects with the same h and H",
                tables::spread_same_h_big_h(&selected).map_err(pe)?,
            ),
            (
                "misalignment",
                "4. Annotated against projected 2D boxes",
                tables::misalignment(&selected).map_err(pe)?,
            ),
            (
                "formula_error",
                "5. Depth formula error against the labelled z",
                tables::formula_error(&selected).map_err(pe)?,
            ),
            (
                "formula_cases",
                "5. Objects per geometric case",
                tables::formula_cases(&selected).map_err(pe)?,
            ),
        ],
    };
    for (name, _, df) in &t.list {
        write_table(df, &args.out, name)?;
    }
    write_parquet(&objects, &args.out.join("objects.parquet"))?;

    let means = tables::class_mean_height(&selected).map_err(pe)?;
    let heights_cm: Vec<i64> = args
        .spread_heights
        .iter()
        .map(|m| centimetres(*m))
        .collect();
    let spread_classes: Vec<String> = if classes.is_empty() {
        means
            .column("class")
            .and_then(|c| c.str().cloned())
            .map_err(pe)?
            .iter()
            .flatten()
            .map(str::to_owned)
            .collect()
    } else {
        classes.clone()
    };
    let layouts = if args.print_spread.is_empty() {
        Vec::new()
    } else {
        spread_classes
            .iter()
            .map(|c| {
                paper_layout(
                    t.get("spread_same_h_H"),
                    &means,
                    c,
                    &args.print_spread,
                    &heights_cm,
                )
            })
            .collect::<PolarsResult<Vec<_>>>()
            .map_err(pe)?
    };

    let mut written: Vec<PathBuf> = Vec::new();
    if !args.no_plots {
        let p = |n: &str| args.out.join(n);
        plots::depth_histogram(
            &p("depth_histogram.png"),
            t.get("depth_bins"),
            opts.depth_bin_m,
        )
        .map_err(anyhow::Error::msg)?;
        written.push(p("depth_histogram.png"));
        plots::formula_error_vs_depth(
            &p("formula_error_vs_depth.png"),
            &selected,
            opts.depth_bin_m,
        )
        .map_err(anyhow::Error::msg)?;
        written.push(p("formula_error_vs_depth.png"));
        plots::iou_vs_depth(
            &p("misalignment_iou_vs_depth.png"),
            &selected,
            opts.depth_bin_m,
        )
        .map_err(anyhow::Error::msg)?;
        written.push(p("misalignment_iou_vs_depth.png"));
        if classes.is_empty() || classes.iter().any(|c| c == "Car") {
            plots::h_vs_z(
                &p("h_vs_z_car.png"),
                &selected,
                "Car",
                &opts.spread_height.describe(),
            )
            .map_err(anyhow::Error::msg)?;
            written.push(p("h_vs_z_car.png"));
        }
    }

    let class_list = if classes.is_empty() {
        "all".to_string()
    } else {
        classes.join(",")
    };
    match args.format {
        ReportFormat::Json => {
            let mut tabs = serde_json::Map::new();
            for (name, _, df) in &t.list {
                tabs.insert(name.to_string(), json_rows(df));
            }
            let doc = json!({
                "root": args.root.display().to_string(),
                "split": split.name,
                "frames_in_split": split.ids.len(),
                "frames_failed": failed,
                "classes": class_list,
                "h_definition": opts.spread_height.describe(),
                "out": args.out.display().to_string(),
                "tables": Value::Object(tabs),
                "paper_spread": layouts.iter().map(|l| l.json()).collect::<Vec<_>>(),
                "plots": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            });
            write_stdout(&(serde_json::to_string_pretty(&doc)? + "\n"))?;
        }
        ReportFormat::Text => {
            let text = markdown_report(args, &split.name, &class_list, &opts, &t, &layouts, failed)
                .map_err(pe)?;
            write_stdout(&text)?;
        }
    }
    if failed > 0 {
        errln!(
            "kitti-prep: {failed} of {} frames could not be read and are not in the tables",
            split.ids.len()
        );
    }
    Ok(if failed == 0 && invalid == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

fn markdown_report(
    args: &StatsArgs,
    split: &str,
    classes: &str,
    opts: &StatsOptions,
    t: &Tables,
    layouts: &[crate::stats::spread::PaperLayout],
    failed: usize,
) -> PolarsResult<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# kitti-prep stats: {}, split {split}, classes {classes}\n",
        args.root.display()
    );
    if failed > 0 {
        let _ = writeln!(s, "{failed} frames could not be read (see stderr).\n");
    }
    let section = |s: &mut String, title: &str, body: String| {
        let _ = writeln!(s, "## {title}\n\n{body}");
    };
    let int_style = FloatStyle {
        decimals: 2,
        integral_as_int: true,
    };
    section(
        &mut s,
        "1. Dataset summary",
        markdown(t.get("summary"), int_style),
    );
    section(
        &mut s,
        "1. Objects per class and devkit difficulty",
        markdown(t.get("class_difficulty"), FloatStyle::fixed(0)),
    );
    section(
        &mut s,
        &format!("2. Objects per {} m depth bin", opts.depth_bin_m),
        markdown(&depth_bins_wide(t.get("depth_bins"))?, FloatStyle::fixed(0)),
    );
    section(
        &mut s,
        "2. Depth percentiles (m) and shares",
        markdown(t.get("depth_percentiles"), FloatStyle::fixed(2)),
    );
    let spread = t.get("spread_same_h_H");
    let mut body = format!(
        "h = {}; H as labelled (cm). {} groups; the {} largest depth spreads per class \
         (all groups in spread_same_h_H.csv):\n\n",
        opts.spread_height.describe(),
        spread.height(),
        args.spread_top
    );
    body.push_str(&markdown(
        &top_spreads(spread, args.spread_top)?,
        FloatStyle::fixed(2),
    ));
    for l in layouts {
        let _ = write!(
            body,
            "\n{} in the paper's layout (depth in m; avg. = the group at the class's mean H):\n\n{}",
            l.class,
            l.markdown()
        );
    }
    section(
        &mut s,
        "3. Depth spread of objects with the same h and H",
        body,
    );
    section(
        &mut s,
        "4. Annotated against projected 2D boxes (shift = projected - annotated, px)",
        markdown(t.get("misalignment"), FloatStyle::fixed(3)),
    );
    section(
        &mut s,
        "5. Depth formula |error| against the labelled z (m): median / mean / p95",
        markdown(
            &formula_error_wide(t.get("formula_error"))?,
            FloatStyle::fixed(3),
        ),
    );
    section(
        &mut s,
        "5. Objects per geometric case (median |error|, m)",
        markdown(t.get("formula_cases"), FloatStyle::fixed(3)),
    );
    let _ = writeln!(
        s,
        "Tables written to {} (CSV and Parquet).",
        args.out.display()
    );
    Ok(s)
}

/// Table 2a with one column per class.
fn depth_bins_wide(bins: &DataFrame) -> PolarsResult<DataFrame> {
    let c = bins.column("class")?.str()?;
    let from = bins.column("depth_from")?.f64()?;
    let to = bins.column("depth_to")?.f64()?;
    let n = bins.column("count")?.idx()?;
    let mut classes: Vec<String> = Vec::new();
    let mut edges: Vec<(f64, f64)> = Vec::new();
    for i in 0..bins.height() {
        let cl = c.get(i).unwrap_or("").to_string();
        if !classes.contains(&cl) {
            classes.push(cl);
        }
        let e = (from.get(i).unwrap_or(0.0), to.get(i).unwrap_or(0.0));
        if !edges.contains(&e) {
            edges.push(e);
        }
    }
    edges.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut cols = vec![Column::new(
        "depth (m)".into(),
        edges
            .iter()
            .map(|(a, b)| format!("{a}-{b}"))
            .collect::<Vec<_>>(),
    )];
    for cl in &classes {
        let v: Vec<u64> = edges
            .iter()
            .map(|e| {
                (0..bins.height())
                    .find(|&i| c.get(i) == Some(cl.as_str()) && from.get(i) == Some(e.0))
                    .and_then(|i| n.get(i))
                    .unwrap_or(0) as u64
            })
            .collect();
        cols.push(Column::new(cl.as_str().into(), v));
    }
    DataFrame::new(edges.len(), cols)
}

/// The `n` largest depth spreads of each class, classes in table order.
fn top_spreads(spread: &DataFrame, n: usize) -> PolarsResult<DataFrame> {
    let c = spread.column("class")?.str()?;
    let mut order: Vec<&str> = Vec::new();
    for cl in c.iter().flatten() {
        if !order.contains(&cl) {
            order.push(cl);
        }
    }
    let rank: Vec<u32> = c
        .iter()
        .map(|cl| order.iter().position(|o| Some(*o) == cl).unwrap_or(0) as u32)
        .collect();
    let mut ranked = spread.clone();
    ranked.with_column(Column::new("rank".into(), rank))?;
    let sorted = ranked.sort(
        ["rank", "depth_diff"],
        SortMultipleOptions::default()
            .with_order_descending_multi([false, true])
            .with_maintain_order(true),
    )?;
    let r = sorted.column("rank")?.u32()?;
    let mut keep = Vec::with_capacity(sorted.height());
    let (mut last, mut k) = (None, 0);
    for v in r.iter() {
        if v != last {
            last = v;
            k = 0;
        }
        keep.push(k < n);
        k += 1;
    }
    sorted
        .filter(&BooleanChunked::from_slice("keep".into(), &keep))?
        .drop("rank")
}

/// Table 5a with one `median / mean / p95` column per variant.
fn formula_error_wide(long: &DataFrame) -> PolarsResult<DataFrame> {
    let c = long.column("class")?.str()?;
    let d = long.column("depth")?.str()?;
    let b = long.column("boxes")?.str()?;
    let v = long.column("variant")?.str()?;
    let n = long.column("count")?.idx()?;
    let med = long.column("median")?.f64()?;
    let mean = long.column("mean")?.f64()?;
    let p95 = long.column("p95")?.f64()?;
    let mut keys: Vec<(String, String, String)> = Vec::new();
    let mut counts: Vec<u64> = Vec::new();
    let mut cells: Vec<[String; 4]> = Vec::new();
    for i in 0..long.height() {
        let key = (
            c.get(i).unwrap_or("").to_string(),
            d.get(i).unwrap_or("").to_string(),
            b.get(i).unwrap_or("").to_string(),
        );
        let row = match keys.iter().position(|k| *k == key) {
            Some(r) => r,
            None => {
                keys.push(key);
                counts.push(0);
                cells.push(Default::default());
                keys.len() - 1
            }
        };
        let vi = tables::VARIANTS
            .iter()
            .position(|(name, _)| Some(*name) == v.get(i))
            .unwrap_or(0);
        if vi == 3 {
            counts[row] = n.get(i).unwrap_or(0) as u64;
        }
        let f = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.3}"));
        cells[row][vi] = format!("{} / {} / {}", f(med.get(i)), f(mean.get(i)), f(p95.get(i)));
    }
    let mut cols = vec![
        Column::new(
            "class".into(),
            keys.iter().map(|k| k.0.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "depth (m)".into(),
            keys.iter().map(|k| k.1.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "boxes".into(),
            keys.iter().map(|k| k.2.clone()).collect::<Vec<_>>(),
        ),
        Column::new("objects".into(), counts),
    ];
    for (k, (name, _)) in tables::VARIANTS.iter().enumerate() {
        cols.push(Column::new(
            (*name).into(),
            cells.iter().map(|c| c[k].clone()).collect::<Vec<_>>(),
        ));
    }
    DataFrame::new(keys.len(), cols)
}
