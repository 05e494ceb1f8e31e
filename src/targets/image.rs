//! Network input images: the PNG decoded to 8-bit RGB, warped by the same
//! map as the targets (bilinear, black outside the image), then MonoDLE's
//! normalisation (ImageNet mean and std on [0, 1] RGB), channel-major.
//! `kitti-train` and the Python package's `Dataset` both build their
//! inputs here.

use std::path::Path;

/// ImageNet RGB mean and std, as MonoDLE normalises.
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Reads a PNG as 8-bit RGB: (width, height, row-major RGB bytes).
pub fn read_rgb(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    use anyhow::Context as _;
    let img = image::open(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let rgb = img.to_rgb8();
    Ok((rgb.width(), rgb.height(), rgb.into_raw()))
}

/// Warps an RGB image into a `dst` canvas and normalises it: `[3, H, W]`
/// channel-major f32. `to_source` maps a network-input pixel to an image
/// pixel (the inverse of the targets' map); output pixel centres
/// `(x + 0.5, y + 0.5)` go through it and are sampled bilinearly between
/// source pixel centres; points outside the image are black (0 before
/// normalisation), as PIL's affine transform leaves them.
pub fn warp_normalise(
    width: u32,
    height: u32,
    rgb: &[u8],
    dst: (u32, u32),
    to_source: impl Fn(f64, f64) -> (f64, f64),
) -> Vec<f32> {
    let (dw, dh) = (dst.0 as usize, dst.1 as usize);
    let (w, h) = (width as i64, height as i64);
    let plane = dw * dh;
    let mut out = vec![0f32; 3 * plane];
    let px = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            rgb[((y * w + x) * 3) as usize + c] as f32
        }
    };
    for y in 0..dh {
        for x in 0..dw {
            let (u, v) = to_source(x as f64 + 0.5, y as f64 + 0.5);
            let (fu, fv) = (u - 0.5, v - 0.5);
            let (x0, y0) = (fu.floor() as i64, fv.floor() as i64);
            let (ax, ay) = ((fu - x0 as f64) as f32, (fv - y0 as f64) as f32);
            for c in 0..3 {
                let top = px(x0, y0, c) * (1.0 - ax) + px(x0 + 1, y0, c) * ax;
                let bottom = px(x0, y0 + 1, c) * (1.0 - ax) + px(x0 + 1, y0 + 1, c) * ax;
                let value = (top * (1.0 - ay) + bottom * ay) / 255.0;
                out[c * plane + y * dw + x] = (value - MEAN[c]) / STD[c];
            }
        }
    }
    out
}
