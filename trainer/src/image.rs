//! Network input images: the PNG decoded, warped by the library's one image
//! transform (MonoDLE's resize, with the sample's flip and crop when it is
//! augmented; bilinear, black outside the image), then MonoDLE's
//! normalisation: the library's [`kitti_prep::targets::image`].

use kitti_prep::targets::encode::ImageTransform;
pub use kitti_prep::targets::image::{read_rgb, warp_normalise, MEAN, STD};

/// `[[s, 0, tx], [0, s, ty]]`: image pixel to network-input pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    pub s: f64,
    pub tx: f64,
    pub ty: f64,
}

impl Affine {
    /// From the 6 row-major values of an `affine.npy` frame.
    pub fn from_row_major(m: &[f32]) -> Affine {
        Affine {
            s: m[0] as f64,
            tx: m[2] as f64,
            ty: m[5] as f64,
        }
    }

    /// The resize `kitti-prep targets` uses for an image of `src` pixels.
    pub fn for_sizes(src: (u32, u32), dst: (u32, u32)) -> Affine {
        let m = ImageTransform::resize(src, dst).matrix();
        Affine {
            s: m[0][0],
            tx: m[0][2],
            ty: m[1][2],
        }
    }

    pub fn apply(&self, u: f64, v: f64) -> (f64, f64) {
        (self.s * u + self.tx, self.s * v + self.ty)
    }

    pub fn invert(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.tx) / self.s, (y - self.ty) / self.s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_resize_keeps_pixels_and_normalises() {
        // 2x2 image, identity affine: every output pixel is its source pixel.
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255];
        let a = Affine::for_sizes((2, 2), (2, 2));
        assert_eq!((a.s, a.tx, a.ty), (1.0, 0.0, 0.0));
        let out = warp_normalise(2, 2, &rgb, &ImageTransform::resize((2, 2), (2, 2)));
        let red_of_first = out[0];
        assert!((red_of_first - (1.0 - MEAN[0]) / STD[0]).abs() < 1e-6);
        // Green plane, second pixel is 255.
        assert!((out[4 + 1] - (1.0 - MEAN[1]) / STD[1]).abs() < 1e-6);
        assert!((out[4] - (0.0 - MEAN[1]) / STD[1]).abs() < 1e-6);
    }

    #[test]
    fn halving_averages_and_padding_is_black() {
        // 4x2 grey ramp scaled to 2x1 by the width; the height 2 * 0.5 = 1
        // fills the 2x2 canvas's middle, rows above and below are black.
        let vals = [0u8, 100, 200, 250, 0, 100, 200, 250];
        let rgb: Vec<u8> = vals.iter().flat_map(|v| [*v, *v, *v]).collect();
        let a = Affine::for_sizes((4, 2), (2, 2));
        assert_eq!(a.s, 0.5);
        let out = warp_normalise(4, 2, &rgb, &ImageTransform::resize((4, 2), (2, 2)));
        let grey = |i: usize| out[i] * STD[0] + MEAN[0];
        // Output (0, y): centre maps to u = 1.0, halfway between 0 and 100;
        // rows 0 and 1 straddle the image vertically (v = -0.5..2.5 range).
        assert!(
            (grey(0) * 255.0 - 50.0 * 0.5).abs() < 1e-3,
            "{}",
            grey(0) * 255.0
        );
        assert!(
            (grey(1) * 255.0 - 225.0 * 0.5).abs() < 1e-3,
            "{}",
            grey(1) * 255.0
        );
        // The inverse of the affine maps back.
        let (u, v) = a.invert(a.apply(3.0, 1.5).0, a.apply(3.0, 1.5).1);
        assert!((u - 3.0).abs() < 1e-12 && (v - 1.5).abs() < 1e-12);
    }
}
