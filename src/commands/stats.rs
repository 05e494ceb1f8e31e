//! `kitti-prep stats`: the seed paper's depth statistics, the misalignment
//! of annotated and projected boxes and the error of the paper's depth
//! formulas, as Markdown or JSON, CSV and Parquet tables and PNG plots.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use polars::prelude::PolarsError;
use rayon::prelude::*;

use anyhow::Context as _;

use super::args::{DatasetArgs, ImageSizeArgs, ProjectionArgs, ReportFormat};
use super::Outcome;
use crate::errln;
use crate::geometry::binning::Rounding;
use crate::geometry::projection::ClipMode;
use crate::io::{check_output, write_stdout, OutputKind};
use crate::kitti::frame::{dataset_inputs, load_frame, FrameParts};
use crate::kitti::{Dataset, ImageSizes, ObjectClass};
use crate::problem::Problem;
use crate::stats::objects::{frame_records, FrameRecord, ObjectRecord};
use crate::stats::report::{compute_tables, json_report, markdown_report, RunInfo, StatsConfig};
use crate::stats::{BoxSource, SpreadHeight, StatsOptions};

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

    /// Classes of tables 2-5 and the plots, comma-separated (case does not
    /// matter for KITTI's names). Default: the profile's evaluated classes
    /// (kitti: Car,Pedestrian,Cyclist). The dataset summary (table 1)
    /// always counts every class.
    #[arg(
        long,
        value_name = "CLASS,...",
        value_parser = crate::kitti::label::parse_class_option,
        value_delimiter = ',',
        conflicts_with = "all_classes"
    )]
    pub classes: Option<Vec<ObjectClass>>,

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
    #[arg(long, value_enum, default_value_t = ClipMode::Hull)]
    pub clip: ClipMode,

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
    pub dataset: DatasetArgs,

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

impl StatsArgs {
    /// The library's configuration of these flags, checked.
    pub fn config(&self) -> anyhow::Result<StatsConfig> {
        let profile = self.dataset.profile()?;
        let chosen = self
            .classes
            .clone()
            .unwrap_or_else(|| profile.evaluated_classes());
        profile.check_classes(&chosen).map_err(anyhow::Error::msg)?;
        // An empty list means every class.
        let classes: Vec<String> = if self.all_classes {
            Vec::new()
        } else {
            let mut names: Vec<String> = Vec::new();
            for c in &chosen {
                if !names.iter().any(|n| n == c.name()) {
                    names.push(c.name().to_string());
                }
            }
            names
        };
        let config = StatsConfig {
            options: StatsOptions {
                divisor: self.projection.projection,
                clip: self.clip,
                near: self.projection.near,
                spread_height: SpreadHeight {
                    source: self.spread_box.into(),
                    rounding: self.spread_rounding.into(),
                    count_rows: self.spread_count_rows,
                },
                depth_bin_m: self.depth_bin,
                coarse_bin_m: self.coarse_bin,
                levels: profile.difficulty,
            },
            classes,
            print_spread: self.print_spread.clone(),
            spread_heights_m: self.spread_heights.clone(),
            spread_top: self.spread_top,
            plots: !self.no_plots,
            profile,
        };
        config.check()?;
        Ok(config)
    }
}

/// The frames of a split as read: one record per frame and per object,
/// the frames that could not be read and the objects left out (both
/// reported on stderr).
struct ReadFrames {
    frames: Vec<FrameRecord>,
    records: Vec<ObjectRecord>,
    failed: usize,
    invalid: usize,
}

fn read_frames(
    ds: &Dataset,
    ids: &[String],
    sizes: &ImageSizes,
    opts: &StatsOptions,
) -> ReadFrames {
    type FrameResult = Result<(FrameRecord, Vec<ObjectRecord>, Vec<Problem>), Vec<Problem>>;
    let results: Vec<FrameResult> = ids
        .par_iter()
        .map(|id| {
            let frame = load_frame(ds, id, sizes);
            let invalid = frame
                .parts()
                .map(|p| p.invalid_objects(ds, id))
                .unwrap_or_default();
            let FrameParts {
                labels,
                calib,
                size,
                size_source: source,
            } = frame.parts()?;
            let records = frame_records(id, labels, calib, size, opts);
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
    let mut out = ReadFrames {
        frames: Vec::new(),
        records: Vec::new(),
        failed: 0,
        invalid: 0,
    };
    for r in results {
        match r {
            Ok((f, rs, problems)) => {
                out.frames.push(f);
                out.records.extend(rs);
                for p in problems {
                    out.invalid += 1;
                    errln!("{p} (left out of the tables)");
                }
            }
            Err(problems) => {
                out.failed += 1;
                for p in problems {
                    errln!("{p}");
                }
            }
        }
    }
    out
}

pub fn run(args: &StatsArgs) -> anyhow::Result<Outcome> {
    let config = args.config()?;
    let (ds, split) = Dataset::open_split(&args.root, config.profile, args.split.as_deref())?;
    let inputs = dataset_inputs(&ds, &split, args.sizes.image_sizes.as_deref());
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;

    let read = read_frames(&ds, &split.ids, &sizes, &config.options);
    let pe = |e: PolarsError| anyhow::anyhow!("stats: {e}");
    let t = compute_tables(&read.records, &read.frames, split.ids.len(), &config).map_err(pe)?;
    t.write_files(&args.out)?;
    let layouts = t.paper_layouts(&config).map_err(pe)?;
    let written = t.write_plots(&args.out, &config)?;
    let info = RunInfo {
        root: &args.root,
        split: &split.name,
        frames_in_split: split.ids.len(),
        frames_failed: read.failed,
        out: &args.out,
    };
    match args.format {
        ReportFormat::Json => {
            let doc = json_report(&info, &config, &t.tables, &layouts, &written);
            write_stdout(&(serde_json::to_string_pretty(&doc)? + "\n"))?;
        }
        ReportFormat::Text => {
            let text = markdown_report(&info, &config, &t.tables, &layouts).map_err(pe)?;
            write_stdout(&text)?;
        }
    }
    if read.failed > 0 {
        errln!(
            "kitti-prep: {} of {} frames could not be read and are not in the tables",
            read.failed,
            split.ids.len()
        );
    }
    Ok(if read.failed == 0 && read.invalid == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}
