//! The report of `kitti-prep stats` from the object table: its
//! configuration ([`StatsConfig`], the command's defaults and checks), the
//! tables in output order ([`Tables`]), their files, the plots, the
//! paper's spread layouts, and the Markdown and JSON documents printed on
//! stdout.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde_json::{json, Value};

use crate::geometry::binning::centimetres;
use crate::stats::objects::{frame_table, object_table, FrameRecord, ObjectRecord};
#[cfg(feature = "plots")]
use crate::stats::plots;
use crate::stats::render::{json_rows, markdown, write_table, FloatStyle};
use crate::stats::spread::{paper_layout, PaperLayout};
use crate::stats::{tables, StatsOptions};
use crate::tables::write_parquet;

/// What `kitti-prep stats` computes and prints besides the data.
/// `Default` is the command without flags.
#[derive(Debug, Clone, PartialEq)]
pub struct StatsConfig {
    pub options: StatsOptions,
    /// Classes of tables 2-5 and the plots, each once, in order; empty:
    /// every class.
    pub classes: Vec<String>,
    /// 2D heights (px) whose table 3 is also printed in the paper's layout.
    pub print_spread: Vec<i64>,
    /// The 3D heights (m) of the paper's layout's columns.
    pub spread_heights_m: Vec<f64>,
    /// Rows of table 3 printed per class.
    pub spread_top: usize,
    /// Write the PNG plots.
    pub plots: bool,
    /// The dataset's conventions (`--dataset`), read once.
    pub profile: &'static crate::kitti::profile::DatasetProfile,
}

impl Default for StatsConfig {
    fn default() -> Self {
        StatsConfig {
            options: StatsOptions::default(),
            classes: ["Car", "Pedestrian", "Cyclist"].map(String::from).to_vec(),
            print_spread: Vec::new(),
            spread_heights_m: vec![1.49, 1.50, 1.51, 1.52],
            spread_top: 10,
            plots: true,
            profile: crate::kitti::profile::DatasetProfile::kitti(),
        }
    }
}

impl StatsConfig {
    /// Refuses bin widths that are not positive numbers of metres (the
    /// messages name the command's flags).
    pub fn check(&self) -> anyhow::Result<()> {
        for (flag, v) in [
            ("--depth-bin", self.options.depth_bin_m),
            ("--coarse-bin", self.options.coarse_bin_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("{flag} must be a positive number of metres, got {v}");
            }
        }
        Ok(())
    }

    /// The classes as the report names them: comma-separated, or `all`.
    pub fn class_list(&self) -> String {
        if self.classes.is_empty() {
            "all".to_string()
        } else {
            self.classes.join(",")
        }
    }
}

/// What the report says about the run: the dataset root, the split, its
/// frame count, the frames that could not be read and the output folder.
#[derive(Debug, Clone)]
pub struct RunInfo<'a> {
    pub root: &'a Path,
    pub split: &'a str,
    pub frames_in_split: usize,
    pub frames_failed: usize,
    pub out: &'a Path,
}

/// The tables of one run, in output order: file stem, title, frame.
pub struct Tables {
    pub list: Vec<(&'static str, &'static str, DataFrame)>,
}

impl Tables {
    /// The table of this file stem.
    pub fn get(&self, name: &str) -> &DataFrame {
        &self.list.iter().find(|t| t.0 == name).expect("table").2
    }
}

/// The object table, its selected rows (the configuration's classes) and
/// the tables grouped from them.
pub struct StatsTables {
    pub objects: DataFrame,
    pub selected: DataFrame,
    pub tables: Tables,
}

/// Tables 1-5 of `records` (the objects) and `frames` (one record per
/// frame read; `frames_in_split` counts the split's frames).
pub fn compute_tables(
    records: &[ObjectRecord],
    frames: &[FrameRecord],
    frames_in_split: usize,
    config: &StatsConfig,
) -> PolarsResult<StatsTables> {
    let opts = &config.options;
    let objects = object_table(records, &config.classes, opts)?;
    let frames_df = frame_table(frames)?;
    let selected = tables::where_true(&objects, "selected")?;
    let tables = Tables {
        list: vec![
            (
                "summary",
                "1. Dataset summary",
                tables::dataset_summary(&frames_df, &objects, frames_in_split)?,
            ),
            (
                "class_difficulty",
                "1. Objects per class and devkit difficulty",
                tables::class_difficulty(&objects)?,
            ),
            (
                "depth_bins",
                "2. Depth distribution per class",
                tables::depth_bins(&selected, opts.depth_bin_m)?,
            ),
            (
                "depth_percentiles",
                "2. Depth percentiles per class",
                tables::depth_percentiles(&selected)?,
            ),
            (
                "spread_same_h_H",
                "3. Depth spread of objects with the same h and H",
                tables::spread_same_h_big_h(&selected)?,
            ),
            (
                "misalignment",
                "4. Annotated against projected 2D boxes",
                tables::misalignment(&selected)?,
            ),
            (
                "formula_error",
                "5. Depth formula error against the labelled z",
                tables::formula_error(&selected)?,
            ),
            (
                "formula_cases",
                "5. Objects per geometric case",
                tables::formula_cases(&selected)?,
            ),
        ],
    };
    Ok(StatsTables {
        objects,
        selected,
        tables,
    })
}

impl StatsTables {
    /// Writes every table as CSV and Parquet into `out`, and
    /// objects.parquet.
    pub fn write_files(&self, out: &Path) -> anyhow::Result<()> {
        for (name, _, df) in &self.tables.list {
            write_table(df, out, name)?;
        }
        write_parquet(&self.objects, &out.join("objects.parquet"))
    }

    /// Table 3 in the paper's layout for each class (every class of the
    /// means table when the configuration names none), empty without
    /// `print_spread`.
    pub fn paper_layouts(&self, config: &StatsConfig) -> PolarsResult<Vec<PaperLayout>> {
        let means = tables::class_mean_height(&self.selected)?;
        let heights_cm: Vec<i64> = config
            .spread_heights_m
            .iter()
            .map(|m| centimetres(*m))
            .collect();
        let spread_classes: Vec<String> = if config.classes.is_empty() {
            means
                .column("class")
                .and_then(|c| c.str().cloned())?
                .iter()
                .flatten()
                .map(str::to_owned)
                .collect()
        } else {
            config.classes.clone()
        };
        if config.print_spread.is_empty() {
            return Ok(Vec::new());
        }
        spread_classes
            .iter()
            .map(|c| {
                paper_layout(
                    self.tables.get("spread_same_h_H"),
                    &means,
                    c,
                    &config.print_spread,
                    &heights_cm,
                )
            })
            .collect()
    }

    /// Writes the PNG plots into `out` (none unless `config.plots`); the
    /// paths written, in order.
    #[cfg(feature = "plots")]
    pub fn write_plots(&self, out: &Path, config: &StatsConfig) -> anyhow::Result<Vec<PathBuf>> {
        let mut written: Vec<PathBuf> = Vec::new();
        if !config.plots {
            return Ok(written);
        }
        let opts = &config.options;
        let selected = &self.selected;
        let p = |n: &str| out.join(n);
        plots::depth_histogram(
            &p("depth_histogram.png"),
            self.tables.get("depth_bins"),
            opts.depth_bin_m,
        )
        .map_err(anyhow::Error::msg)?;
        written.push(p("depth_histogram.png"));
        plots::formula_error_vs_depth(&p("formula_error_vs_depth.png"), selected, opts.depth_bin_m)
            .map_err(anyhow::Error::msg)?;
        written.push(p("formula_error_vs_depth.png"));
        plots::iou_vs_depth(
            &p("misalignment_iou_vs_depth.png"),
            selected,
            opts.depth_bin_m,
        )
        .map_err(anyhow::Error::msg)?;
        written.push(p("misalignment_iou_vs_depth.png"));
        if config.classes.is_empty() || config.classes.iter().any(|c| c == "Car") {
            plots::h_vs_z(
                &p("h_vs_z_car.png"),
                selected,
                "Car",
                &opts.spread_height.describe(),
            )
            .map_err(anyhow::Error::msg)?;
            written.push(p("h_vs_z_car.png"));
        }
        Ok(written)
    }
}

/// The JSON document printed on stdout with `--format json`.
pub fn json_report(
    run: &RunInfo,
    config: &StatsConfig,
    t: &Tables,
    layouts: &[PaperLayout],
    plots: &[PathBuf],
) -> Value {
    let mut tabs = serde_json::Map::new();
    for (name, _, df) in &t.list {
        tabs.insert(name.to_string(), json_rows(df));
    }
    json!({
        "root": run.root.display().to_string(),
        "split": run.split,
        "frames_in_split": run.frames_in_split,
        "frames_failed": run.frames_failed,
        "classes": config.class_list(),
        "h_definition": config.options.spread_height.describe(),
        "out": run.out.display().to_string(),
        "tables": Value::Object(tabs),
        "paper_spread": layouts.iter().map(|l| l.json()).collect::<Vec<_>>(),
        "plots": plots.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    })
}

/// The Markdown report printed on stdout: tables 1-5 (table 3 cut to the
/// `spread_top` largest spreads per class, with the paper's layouts after
/// it) and where the files went.
pub fn markdown_report(
    run: &RunInfo,
    config: &StatsConfig,
    t: &Tables,
    layouts: &[PaperLayout],
) -> PolarsResult<String> {
    let opts = &config.options;
    let failed = run.frames_failed;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# kitti-prep stats: {}, split {}, classes {}\n",
        run.root.display(),
        run.split,
        config.class_list()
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
        config.spread_top
    );
    body.push_str(&markdown(
        &top_spreads(spread, config.spread_top)?,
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
        run.out.display()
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
