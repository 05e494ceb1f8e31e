//! The command line, declared once with clap's derive: every flag's doc
//! comment is its help text, and `docs/cli.md` is generated from the same.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};

/// Turn the raw KITTI 3D object dataset into clean, verified training data
/// for monocular 3D detectors.
#[derive(Debug, Parser)]
#[command(name = "kitti-prep", version, about, long_about = None, max_term_width = 100)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Validate(crate::commands::validate::ValidateArgs),
    FixBoxes(crate::commands::fix_boxes::FixBoxesArgs),
    Stats(crate::commands::stats::StatsArgs),
    Targets(crate::commands::targets::TargetsArgs),
    Eval(crate::commands::eval::EvalArgs),
    Show(crate::commands::show::ShowArgs),
}

/// Where image sizes come from when a frame's PNG is absent.
#[derive(Debug, Clone, Args, Default)]
pub struct ImageSizeArgs {
    /// Image size for frames without a PNG, as WIDTHxHEIGHT (e.g. 1242x375).
    /// A row of --image-sizes for the frame takes precedence.
    #[arg(long, value_name = "WxH", value_parser = crate::kitti::dataset::parse_size)]
    pub image_size: Option<(u32, u32)>,

    /// Table of per-frame image sizes (columns named by a header such as
    /// `# frame ... width height`, e.g. image_sizes_derived.tsv), used for
    /// frames without a PNG.
    #[arg(long, value_name = "FILE")]
    pub image_sizes: Option<PathBuf>,
}

impl ImageSizeArgs {
    pub fn load(&self) -> Result<crate::kitti::ImageSizes, String> {
        let table = match &self.image_sizes {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                crate::kitti::dataset::parse_size_table(&text, path)?
            }
            None => Default::default(),
        };
        Ok(crate::kitti::ImageSizes {
            table,
            flag: self.image_size,
        })
    }
}

/// How 3D boxes are projected.
#[derive(Debug, Clone, Args)]
pub struct ProjectionArgs {
    /// What projected coordinates are divided by: `homogeneous` (Z + P2[2,3],
    /// the true pinhole projection of P2) or `depth` (Z, as MonoDLE does).
    #[arg(long, value_enum, default_value_t = DivisorArg::Homogeneous)]
    pub projection: DivisorArg,

    /// Near plane in metres: box edges crossing it are cut there before
    /// projecting.
    #[arg(long, value_name = "METRES", default_value_t = DEFAULT_NEAR_PLANE)]
    pub near: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DivisorArg {
    Homogeneous,
    Depth,
}

impl From<DivisorArg> for Divisor {
    fn from(d: DivisorArg) -> Self {
        match d {
            DivisorArg::Homogeneous => Divisor::Homogeneous,
            DivisorArg::Depth => Divisor::Depth,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClipArg {
    /// The projected outline clipped to the image, then its bounds.
    Hull,
    /// The bounds of the projected corners, clamped to the image.
    Clamp,
    /// The bounds of the projected corners, unclipped.
    None,
}

impl From<ClipArg> for ClipMode {
    fn from(c: ClipArg) -> Self {
        match c {
            ClipArg::Hull => ClipMode::Hull,
            ClipArg::Clamp => ClipMode::Clamp,
            ClipArg::None => ClipMode::None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReportFormat {
    Text,
    Json,
}

/// The CLI reference in Markdown, rendered from the same clap definitions
/// as `--help`, so `docs/cli.md` cannot drift from the binary (a test
/// compares them; `KITTI_PREP_UPDATE_DOCS=1 cargo test` rewrites it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    let mut cmd = Cli::command().term_width(100);
    cmd.build();
    let mut out = String::from(
        "# Command-line reference\n\n\
         Generated from the clap definitions in `src/` (the same text as `--help`);\n\
         do not edit by hand: run `KITTI_PREP_UPDATE_DOCS=1 cargo test --test it docs`.\n\n",
    );
    out.push_str("## kitti-prep\n\n```text\n");
    out.push_str(&cmd.render_long_help().to_string());
    out.push_str("```\n");
    for sub in cmd.get_subcommands_mut() {
        let name = sub.get_name().to_string();
        if name == "help" {
            continue;
        }
        out.push_str(&format!("\n## kitti-prep {name}\n\n```text\n"));
        out.push_str(&sub.render_long_help().to_string());
        out.push_str("```\n");
    }
    out
}
