//! Argument groups shared by several subcommands, declared once: `cli`
//! and the commands both use them, and each converts into the library's
//! own type (`ClipArg` into [`ClipMode`], ...), so no command reaches into
//! another for a flag.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};

use crate::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};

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
    /// The size table read and the fallback size, as one lookup.
    pub fn load(&self) -> anyhow::Result<crate::kitti::ImageSizes> {
        let table = match &self.image_sizes {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("{}: cannot read", path.display()))?;
                crate::kitti::dataset::parse_size_table(&text, path).map_err(anyhow::Error::msg)?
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
    /// What projected coordinates are divided by: `homogeneous` (`Z + P2[2,3]`,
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
