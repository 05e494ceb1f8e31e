//! Argument groups shared by several subcommands, declared once: `cli`
//! and the commands both use them, so no command reaches into another for
//! a flag. Option values are the library's own types (`ClipMode`,
//! `Divisor`, ...), named once beside each type (`crate::names`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::geometry::augment::Augment;
use crate::geometry::projection::{Divisor, DEFAULT_NEAR_PLANE};

/// `--dataset`: whose conventions the files follow.
#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// The dataset's conventions (folders, extensions, classes, label
    /// rules, calibration form, evaluation defaults): a built-in profile
    /// (kitti, nuscenes, waymo, kitti360, rope3d, dair-v2x) or a profile
    /// file (.toml or .json); docs/datasets.md.
    #[arg(long, value_name = "NAME|FILE", default_value = "kitti")]
    pub dataset: String,
}

impl DatasetArgs {
    /// The profile named or read.
    pub fn profile(&self) -> anyhow::Result<&'static crate::kitti::profile::DatasetProfile> {
        crate::kitti::profile::DatasetProfile::resolve(&self.dataset)
    }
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
    /// The size table read and the fallback size, as one lookup.
    pub fn load(&self) -> anyhow::Result<crate::kitti::ImageSizes> {
        crate::kitti::ImageSizes::load(self.image_size, self.image_sizes.as_deref())
    }
}

/// How 3D boxes are projected.
#[derive(Debug, Clone, Args)]
pub struct ProjectionArgs {
    /// What projected coordinates are divided by: `homogeneous` (`Z + P2[2,3]`,
    /// the true pinhole projection of P2) or `depth` (Z, as MonoDLE does).
    #[arg(long, value_enum, default_value_t = Divisor::Homogeneous)]
    pub projection: Divisor,

    /// Near plane in metres: box edges crossing it are cut there before
    /// projecting.
    #[arg(long, allow_negative_numbers = true, value_name = "METRES", default_value_t = DEFAULT_NEAR_PLANE)]
    pub near: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReportFormat {
    Text,
    Json,
}

/// One augmentation written out, as `--augment` of `show` and `check-aug`
/// read it: comma-separated `flip`, `scale=S` (crop size over image size)
/// and `shift=X,Y` (crop centre shift in pixels), any of them, in any order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AugmentSpec {
    pub flip: bool,
    pub scale: Option<f64>,
    pub shift: Option<(f64, f64)>,
}

impl AugmentSpec {
    /// The augmentation into a network input of `output` pixels.
    pub fn augment(&self, output: (u32, u32)) -> Augment {
        Augment {
            flip: self.flip,
            scale: self.scale.unwrap_or(1.0),
            shift: self.shift.unwrap_or((0.0, 0.0)),
            output,
        }
    }
}

/// Parses [`AugmentSpec`] (`flip,scale=1.2,shift=40,-10`).
/// The largest scale of an `--augment` spec.
pub const MAX_SCALE: f64 = 100.0;
/// The largest shift of an `--augment` spec, in pixels either way.
pub const MAX_SHIFT_PX: f64 = 10_000.0;

pub fn parse_augment_spec(s: &str) -> Result<AugmentSpec, String> {
    let number = |t: &str, what: &str| -> Result<f64, String> {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("'{s}': {what} '{t}' is not a number"))
    };
    let mut spec = AugmentSpec::default();
    let mut tokens = s.split(',').map(str::trim);
    let twice = |what: &str| format!("'{s}': {what} given twice");
    let shift = |t: &str, what: &str| -> Result<f64, String> {
        let v = number(t, what)?;
        if v.abs() > MAX_SHIFT_PX {
            return Err(format!(
                "'{s}': {what} {} is beyond {MAX_SHIFT_PX} pixels",
                crate::limits::num(v)
            ));
        }
        Ok(v)
    };
    while let Some(t) = tokens.next() {
        if t == "flip" {
            if spec.flip {
                return Err(twice("flip"));
            }
            spec.flip = true;
        } else if let Some(v) = t.strip_prefix("scale=") {
            let v = number(v, "scale")?;
            if !(v > 0.0 && v <= MAX_SCALE) {
                return Err(format!(
                    "'{s}': scale {} is not in (0, {MAX_SCALE}]",
                    crate::limits::num(v)
                ));
            }
            if spec.scale.is_some() {
                return Err(twice("scale"));
            }
            spec.scale = Some(v);
        } else if let Some(x) = t.strip_prefix("shift=") {
            let y = tokens
                .next()
                .ok_or_else(|| format!("'{s}': shift needs X,Y (pixels)"))?;
            if spec.shift.is_some() {
                return Err(twice("shift"));
            }
            spec.shift = Some((shift(x, "shift x")?, shift(y, "shift y")?));
        } else {
            return Err(format!("'{s}': '{t}' is none of flip, scale=S, shift=X,Y"));
        }
    }
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn augment_specs_parse_and_bad_ones_are_named() {
        let s = parse_augment_spec("flip,scale=1.2,shift=40,-10").unwrap();
        assert_eq!(
            s,
            AugmentSpec {
                flip: true,
                scale: Some(1.2),
                shift: Some((40.0, -10.0))
            }
        );
        assert_eq!(
            parse_augment_spec("flip").unwrap().augment((8, 4)).scale,
            1.0
        );
        assert!(parse_augment_spec("flop").unwrap_err().contains("'flop'"));
        assert!(parse_augment_spec("shift=4").unwrap_err().contains("X,Y"));
        assert!(parse_augment_spec("scale=0")
            .unwrap_err()
            .contains("scale 0 is not in (0, 100]"));
        assert!(parse_augment_spec("scale=1.2,scale=0.8")
            .unwrap_err()
            .contains("scale given twice"));
        assert!(parse_augment_spec("shift=1e300,1")
            .unwrap_err()
            .contains("shift x 1e300 is beyond 10000 pixels"));
        assert!(parse_augment_spec("scale=x").unwrap_err().contains("'x'"));
    }
}
