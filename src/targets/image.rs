//! Network input images: the PNG decoded to 8-bit RGB, warped by the
//! sample's image transform ([`warp_planes`]: MonoDLE's resize, with the
//! flip and crop of an augmented sample), then MonoDLE's normalisation
//! (ImageNet mean and std on [0, 1] RGB), channel-major. `kitti-train` and
//! the Python package's `Dataset` both build their inputs here.

use std::path::Path;

use super::augment::{warp_planes, Levels};
use super::encode::ImageTransform;

/// ImageNet RGB mean and std, as MonoDLE normalises.
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Reads a PNG or JPEG as 8-bit RGB: (width, height, row-major RGB
/// bytes). The decoder follows the file's first bytes, not its name.
pub fn read_rgb(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    use anyhow::Context as _;
    let img = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(anyhow::Error::from)
        .and_then(|r| r.decode().map_err(anyhow::Error::from))
        .with_context(|| format!("{}: cannot read", path.display()))?;
    // into_rgb8 hands over an RGB PNG's buffer without a copy.
    let rgb = img.into_rgb8();
    Ok((rgb.width(), rgb.height(), rgb.into_raw()))
}

/// Warps an RGB image into the network input of `t` and normalises it:
/// `[3, H, W]` channel-major f32, `(v / 255 - MEAN) / STD` as one multiply
/// and add per value.
pub fn warp_normalise(width: u32, height: u32, rgb: &[u8], t: &ImageTransform) -> Vec<f32> {
    let levels = Levels {
        gain: std::array::from_fn(|c| 1.0 / (255.0 * STD[c])),
        offset: std::array::from_fn(|c| -MEAN[c] / STD[c]),
    };
    warp_planes(width, height, rgb, t, &levels)
}
