//! The one image transform of kitti-prep: MonoDLE's affine resize to the
//! network input, with the training augmentation (horizontal flip, crop
//! and scale) as explicit parameters, the seeded sampler of those
//! parameters, and the calibration of the transformed image. Pure math.
//!
//! Pixel convention of the mirror (named [`MIRROR_CONVENTION`]): image
//! coordinates are continuous, pixel `i` covering `[i, i + 1)`, as the
//! bilinear warp samples them, so mirroring an image of width `W` maps `u`
//! to `W - u` (MonoDLE's `x1' = W - x2`). A double flip is the identity.
//!
//! Order of the operations, as MonoDLE applies them: the image is mirrored
//! first, then cropped around `(W/2 + shift_x, H/2 + shift_y)` of the
//! mirrored image with a crop `scale` times the image, and that crop is
//! scaled isotropically by the width into the `output` canvas.

use std::f64::consts::PI;

use super::angles::wrap_angle;
use super::clip2d::Rect;
use crate::rng::Rng;

/// The mirror's pixel convention, as written into manifests.
pub const MIRROR_CONVENTION: &str = "W - u (continuous pixel coordinates)";

/// One augmentation, as explicit parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Augment {
    /// Mirror the image left-right (before the crop).
    pub flip: bool,
    /// Crop size over image size (MonoDLE's `aug_scale`): below 1 zooms in.
    pub scale: f64,
    /// Crop centre minus image centre, in pixels of the (mirrored) image.
    pub shift: (f64, f64),
    /// Network input width and height.
    pub output: (u32, u32),
}

impl Augment {
    /// No augmentation: the plain resize of `kitti-prep targets`.
    pub fn none(output: (u32, u32)) -> Augment {
        Augment {
            flip: false,
            scale: 1.0,
            shift: (0.0, 0.0),
            output,
        }
    }

    /// Whether the sample is cropped (MonoDLE's `random_crop_flag`: any
    /// scale or shift, even one that happens to be the identity).
    pub fn is_crop(&self) -> bool {
        self.scale != 1.0 || self.shift != (0.0, 0.0)
    }

    /// The image transform for an image of `image` pixels.
    pub fn transform(&self, image: (u32, u32)) -> ImageTransform {
        let (w, h) = (image.0 as f64, image.1 as f64);
        ImageTransform {
            src: image,
            dst: self.output,
            flip: self.flip,
            scale: self.output.0 as f64 / (w * self.scale),
            centre: (w / 2.0 + self.shift.0, h / 2.0 + self.shift.1),
        }
    }
}

/// Image pixel to network-input pixel: the optional mirror `u -> W - u`,
/// then `(s (u - cx) + W_out / 2, s (v - cy) + H_out / 2)`. Without
/// augmentation `s = W_out / W` and `(cx, cy) = (W/2, H/2)`: MonoDLE's
/// resize (isotropic by the width, image centre to input centre).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageTransform {
    pub src: (u32, u32),
    pub dst: (u32, u32),
    pub flip: bool,
    /// Input pixels per image pixel.
    pub scale: f64,
    /// The point of the (mirrored) image mapped to the input centre.
    pub centre: (f64, f64),
}

impl ImageTransform {
    /// The un-augmented resize of an image of `src` pixels into `dst`.
    pub fn resize(src: (u32, u32), dst: (u32, u32)) -> ImageTransform {
        Augment::none(dst).transform(src)
    }

    /// `u` in the mirrored image when the transform flips.
    pub fn mirror_u(&self, u: f64) -> f64 {
        if self.flip {
            self.src.0 as f64 - u
        } else {
            u
        }
    }

    /// Image pixel to network-input pixel.
    pub fn apply(&self, u: f64, v: f64) -> (f64, f64) {
        let u = self.mirror_u(u);
        (
            self.scale * (u - self.centre.0) + self.dst.0 as f64 / 2.0,
            self.scale * (v - self.centre.1) + self.dst.1 as f64 / 2.0,
        )
    }

    /// Network-input pixel back to image pixel.
    pub fn invert(&self, x: f64, y: f64) -> (f64, f64) {
        let u = (x - self.dst.0 as f64 / 2.0) / self.scale + self.centre.0;
        let v = (y - self.dst.1 as f64 / 2.0) / self.scale + self.centre.1;
        (self.mirror_u(u), v)
    }

    /// A rectangle of image pixels in input pixels (a mirror swaps its
    /// left and right edges, so the result is ordered again).
    pub fn apply_rect(&self, r: &Rect) -> Rect {
        let (a, y1) = self.apply(r.x1, r.y1);
        let (b, y2) = self.apply(r.x2, r.y2);
        Rect::new(a.min(b), y1, a.max(b), y2)
    }

    /// The 2x3 matrix of the crop and scale alone, from pixels of the
    /// (mirrored) image: `[[s, 0, tx], [0, s, ty]]`.
    pub fn crop_matrix(&self) -> [[f64; 3]; 2] {
        let tx = self.scale * (0.0 - self.centre.0) + self.dst.0 as f64 / 2.0;
        let ty = self.scale * (0.0 - self.centre.1) + self.dst.1 as f64 / 2.0;
        [[self.scale, 0.0, tx], [0.0, self.scale, ty]]
    }

    /// The 2x3 matrix of [`ImageTransform::apply`] from pixels of the
    /// original image, the mirror included (then its first entry is `-s`).
    pub fn matrix(&self) -> [[f64; 3]; 2] {
        let (tx, ty) = self.apply(0.0, 0.0);
        let sx = if self.flip { -self.scale } else { self.scale };
        [[sx, 0.0, tx], [0.0, self.scale, ty]]
    }
}

/// The observation angle or rotation_y of a mirrored object: `pi - a`,
/// wrapped to `[-pi, pi)` (MonoDLE wraps into `[-pi, pi]`; the heading bins
/// do not see the difference).
pub fn mirror_angle(a: f64) -> f64 {
    wrap_angle(PI - a)
}

/// The P2 of the mirrored image for the mirrored world `x -> -x` (label
/// frame): `F P2 M` with `F` the image mirror `u -> W - u` and `M` the
/// 3D mirror. For KITTI's `P2 = [[fu, 0, cu, a], [0, fv, cv, b], [0, 0, 1,
/// c]]` this is `cu -> W - cu` and `a -> W c - a`: `P2[0,3]` is negated and,
/// because P2's projection centre is `c` metres off the label frame,
/// shifted by `W c` (3.4 px m on KITTI, a third of a pixel at 10 m).
pub fn mirror_p2(p: &[f64; 12], width: u32) -> [f64; 12] {
    let w = width as f64;
    let mut out = [0.0; 12];
    for col in 0..4 {
        // F: row 0 becomes W * row 2 - row 0; M: column 0 changes sign.
        let sign = if col == 0 { -1.0 } else { 1.0 };
        out[col] = sign * (w * p[8 + col] - p[col]);
        out[4 + col] = sign * p[4 + col];
        out[8 + col] = sign * p[8 + col];
    }
    out
}

/// `A P` for a 2x3 affine `A` of the image plane and a 3x4 projection `P`
/// (row-major): the projection into the transformed image.
pub fn affine_p2(a: &[[f64; 3]; 2], p: &[f64; 12]) -> [f64; 12] {
    let mut out = [0.0; 12];
    for col in 0..4 {
        for (row, a_row) in a.iter().enumerate() {
            out[row * 4 + col] = a_row[0] * p[col] + a_row[1] * p[4 + col] + a_row[2] * p[8 + col];
        }
        out[8 + col] = p[8 + col];
    }
    out
}

/// What the depth target and the calibration of an augmented sample are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthConvention {
    /// MonoDLE's (and GUPNet's): depth target `z * scale`, no 3D loss on
    /// crops (`mask_3d` 0), the projected centre mirrored in the image,
    /// 3D location and calibration left as they are.
    Monodle,
    /// Metric: `z` unchanged, the 3D location mirrored with the image, and
    /// the calibration of the transformed image, which carries the flip and
    /// the scale, so Eq. 1 on the transformed box gives back the same `z`.
    #[default]
    Geometric,
}

crate::value_names!(DepthConvention {
    "monodle" => DepthConvention::Monodle,
        help = "z * scale, no 3D loss on crops, calibration unchanged (MonoDLE, GUPNet)";
    "geometric" => DepthConvention::Geometric,
        help = "Metric z, the 3D location mirrored with a flip, the calibration of the transformed image (the paper's geometry module)";
});

impl DepthConvention {
    pub fn as_str(&self) -> &'static str {
        match self {
            DepthConvention::Monodle => "monodle",
            DepthConvention::Geometric => "geometric",
        }
    }
}

/// One sample of a frame: the augmentation and the depth convention its
/// targets follow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleSpec {
    pub augment: Augment,
    pub convention: DepthConvention,
}

impl SampleSpec {
    /// The frame as it is (the plain resize into `output`).
    pub fn plain(output: (u32, u32)) -> SampleSpec {
        SampleSpec {
            augment: Augment::none(output),
            convention: DepthConvention::Geometric,
        }
    }

    pub fn transform(&self, image: (u32, u32)) -> ImageTransform {
        self.augment.transform(image)
    }

    /// What the depth target is the label's z times: the crop scale under
    /// `monodle`, 1 under `geometric`.
    pub fn depth_factor(&self) -> f64 {
        match self.convention {
            DepthConvention::Monodle => self.augment.scale,
            DepthConvention::Geometric => 1.0,
        }
    }

    /// Whether the 3D terms are trained (MonoDLE's `mask_3d`: not on crops).
    pub fn mask_3d(&self) -> bool {
        match self.convention {
            DepthConvention::Monodle => !self.augment.is_crop(),
            DepthConvention::Geometric => true,
        }
    }

    /// Whether the sample's 3D world is the mirror of the frame's.
    pub fn mirrors_3d(&self) -> bool {
        self.augment.flip && self.convention == DepthConvention::Geometric
    }

    /// The calibration the sample carries, for a frame of `image` pixels.
    pub fn calibration(&self, p2: &[f64; 12], image: (u32, u32)) -> SampleCalibration {
        SampleCalibration::of(p2, &self.transform(image), self.convention)
    }
}

/// The calibration a sample carries: `calib` (3x4, row-major) and the
/// `affine` from the image `calib` projects into to the network input, so
/// that `affine * calib` ([`SampleCalibration::input_p2`]) projects the
/// sample's 3D labels onto the network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleCalibration {
    pub calib: [f64; 12],
    pub affine: [[f64; 3]; 2],
}

impl SampleCalibration {
    /// `geometric`: P2 of the mirrored image ([`mirror_p2`]) and the crop
    /// alone (`s > 0`). `monodle`: P2 unchanged, and the affine of the
    /// original image, the mirror included (`-s` in its first entry).
    /// Without augmentation both are P2 and the resize.
    pub fn of(p2: &[f64; 12], t: &ImageTransform, convention: DepthConvention) -> Self {
        match convention {
            DepthConvention::Geometric if t.flip => SampleCalibration {
                calib: mirror_p2(p2, t.src.0),
                affine: t.crop_matrix(),
            },
            DepthConvention::Geometric => SampleCalibration {
                calib: *p2,
                affine: t.crop_matrix(),
            },
            DepthConvention::Monodle => SampleCalibration {
                calib: *p2,
                affine: t.matrix(),
            },
        }
    }

    /// The projection into network-input pixels.
    pub fn input_p2(&self) -> [f64; 12] {
        affine_p2(&self.affine, &self.calib)
    }
}

/// The generator of one sample: copy `copy` of the frame numbered `frame`
/// under `seed`, independent of the order samples are drawn in.
pub fn sample_generator(seed: u64, frame: u64, copy: u64) -> Rng {
    let mut a = Rng::new(seed);
    let mut b = Rng::new(a.next_u64() ^ frame);
    Rng::new(b.next_u64() ^ copy.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// The distributions augmentations are drawn from; `Default` is MonoDLE's
/// (`random_flip 0.5, random_crop 0.5, scale 0.4, shift 0.1`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AugmentSampler {
    /// Probability of a flip.
    pub flip: f64,
    /// Probability of a crop.
    pub crop: f64,
    /// `scale = clip(N(0,1) * scale_sigma + 1, 1 - scale_sigma, 1 + scale_sigma)`.
    pub scale_sigma: f64,
    /// `shift = size * clip(N(0,1) * shift_sigma, -2 shift_sigma, 2 shift_sigma)`.
    pub shift_sigma: f64,
}

impl Default for AugmentSampler {
    fn default() -> Self {
        AugmentSampler {
            flip: 0.5,
            crop: 0.5,
            scale_sigma: 0.4,
            shift_sigma: 0.1,
        }
    }
}

impl AugmentSampler {
    /// No augmentation ever (probabilities 0).
    pub fn off() -> Self {
        AugmentSampler {
            flip: 0.0,
            crop: 0.0,
            ..Default::default()
        }
    }

    /// One augmentation for an image of `image` pixels, in MonoDLE's draw
    /// order: flip, crop, scale, shift x, shift y.
    pub fn sample(&self, rng: &mut Rng, image: (u32, u32), output: (u32, u32)) -> Augment {
        let mut a = Augment::none(output);
        a.flip = rng.uniform() < self.flip;
        if rng.uniform() < self.crop {
            let s = self.scale_sigma;
            a.scale = (rng.normal() * s + 1.0).clamp(1.0 - s, 1.0 + s);
            let d = self.shift_sigma;
            let mut shift = || (rng.normal() * d).clamp(-2.0 * d, 2.0 * d);
            a.shift = (image.0 as f64 * shift(), image.1 as f64 * shift());
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::box3d::{box_corners, Box3d};
    use crate::geometry::projection::{Camera, Divisor};
    use nalgebra::Vector3;

    use crate::geometry::projection::tests::P2_000000 as P2;
    const IMAGE: (u32, u32) = (1242, 375);
    const OUT: (u32, u32) = (1280, 384);

    fn some_augments() -> Vec<Augment> {
        let mut rng = Rng::new(11);
        let sampler = AugmentSampler {
            flip: 0.5,
            crop: 1.0,
            ..Default::default()
        };
        (0..200)
            .map(|_| sampler.sample(&mut rng, IMAGE, OUT))
            .collect()
    }

    #[test]
    fn without_augmentation_it_is_monodles_resize() {
        let t = ImageTransform::resize(IMAGE, OUT);
        assert_eq!(t.apply(621.0, 187.5), (640.0, 192.0));
        assert_eq!(t.scale, 1280.0 / 1242.0);
        let (u, v) = t.invert(t.apply(100.0, 50.0).0, t.apply(100.0, 50.0).1);
        assert!((u - 100.0).abs() < 1e-9 && (v - 50.0).abs() < 1e-9);
        assert_eq!(t.matrix(), t.crop_matrix());
        assert!(!Augment::none(OUT).is_crop());
    }

    #[test]
    fn a_double_flip_is_the_identity() {
        let t = Augment {
            flip: true,
            ..Augment::none(IMAGE)
        }
        .transform(IMAGE);
        // Same size in and out, no crop: the mirror alone.
        for u in [0.0, 0.5, 10.25, 621.0, 1241.5, 1242.0] {
            assert_eq!(t.apply(u, 7.0), (1242.0 - u, 7.0));
            assert_eq!(t.mirror_u(t.mirror_u(u)), u);
            let (x, y) = t.apply(u, 7.0);
            assert_eq!(t.apply(x, y), (u, 7.0));
        }
        // Pixel i's centre i + 0.5 goes to pixel W - 1 - i's centre.
        assert_eq!(t.apply(0.5, 0.0).0, 1241.5);
        for a in [-3.0, -1.2, 0.0, 0.4, 3.1] {
            assert!((mirror_angle(mirror_angle(a)) - a).abs() < 1e-12);
        }
        let twice = mirror_p2(&mirror_p2(&P2, IMAGE.0), IMAGE.0);
        for k in 0..12 {
            assert!((twice[k] - P2[k]).abs() < 1e-12, "{k}");
        }
    }

    #[test]
    fn mirror_p2_mirrors_cu_and_negates_p03_up_to_the_centre_offset() {
        let m = mirror_p2(&P2, IMAGE.0);
        assert_eq!(m[0], P2[0]);
        assert!((m[2] - (1242.0 - P2[2])).abs() < 1e-12);
        assert!((m[3] - (-P2[3] + 1242.0 * P2[11])).abs() < 1e-12);
        assert_eq!(&m[4..], &P2[4..]);
    }

    /// Projecting the mirrored 3D corners with `input_p2` equals applying
    /// the transform to the projected corners, for random transforms.
    #[test]
    fn projection_commutes_with_the_transform() {
        let cam = Camera::from_row_major(&P2, Divisor::Homogeneous);
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 3.9,
            x: -4.2,
            y: 1.7,
            z: 14.0,
            ry: 0.7,
        };
        let corners = box_corners(&b);
        for convention in [DepthConvention::Geometric, DepthConvention::Monodle] {
            for aug in some_augments() {
                let t = aug.transform(IMAGE);
                let sc = SampleCalibration::of(&P2, &t, convention);
                let input = Camera::from_row_major(&sc.input_p2(), Divisor::Homogeneous);
                let mirror_3d = convention == DepthConvention::Geometric && aug.flip;
                for c in &corners {
                    let [u, v] = cam.project(c);
                    let want = t.apply(u, v);
                    let c2 = if mirror_3d {
                        Vector3::new(-c.x, c.y, c.z)
                    } else {
                        *c
                    };
                    let got = input.project(&c2);
                    assert!(
                        (got[0] - want.0).abs() < 1e-9 && (got[1] - want.1).abs() < 1e-9,
                        "{aug:?} {convention:?}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_sampler_draws_monodles_distributions_within_their_clamps() {
        let mut rng = Rng::new(5);
        let s = AugmentSampler::default();
        let n = 20_000;
        let draws: Vec<Augment> = (0..n).map(|_| s.sample(&mut rng, IMAGE, OUT)).collect();
        let flips = draws.iter().filter(|a| a.flip).count() as f64 / n as f64;
        let crops: Vec<&Augment> = draws.iter().filter(|a| a.is_crop()).collect();
        let crop_rate = crops.len() as f64 / n as f64;
        assert!((flips - 0.5).abs() < 0.02, "{flips}");
        assert!((crop_rate - 0.5).abs() < 0.02, "{crop_rate}");
        let (mut at_low, mut at_high) = (0, 0);
        for a in &crops {
            assert!((0.6..=1.4).contains(&a.scale), "{}", a.scale);
            assert!(a.shift.0.abs() <= 0.2 * 1242.0 + 1e-9);
            assert!(a.shift.1.abs() <= 0.2 * 375.0 + 1e-9);
            at_low += (a.scale == 0.6) as usize;
            at_high += (a.scale == 1.4) as usize;
        }
        // P(N(0,1) * 0.4 < -0.4) = P(z < -1) = 15.9%: the clamps are hit.
        let low = at_low as f64 / crops.len() as f64;
        assert!((low - 0.1587).abs() < 0.02, "{low}");
        assert!((at_high as f64 / crops.len() as f64 - 0.1587).abs() < 0.02);
        // The shift's clamp at 2 sigma: 2.3% on each side.
        let edge =
            crops.iter().filter(|a| a.shift.0 == 0.2 * 1242.0).count() as f64 / crops.len() as f64;
        assert!((edge - 0.0228).abs() < 0.01, "{edge}");
        // Un-cropped samples are exactly the resize.
        assert!(draws
            .iter()
            .filter(|a| !a.is_crop())
            .all(|a| a.scale == 1.0 && a.shift == (0.0, 0.0)));
        // Seeded: the same seed draws the same, per sample.
        let a = s.sample(&mut sample_generator(3, 42, 1), IMAGE, OUT);
        let b = s.sample(&mut sample_generator(3, 42, 1), IMAGE, OUT);
        assert_eq!(a, b);
        let others: Vec<Augment> = (0..8)
            .map(|k| s.sample(&mut sample_generator(3, 42, k), IMAGE, OUT))
            .collect();
        assert!(others.windows(2).any(|w| w[0] != w[1]));
        assert_eq!(
            AugmentSampler::off().sample(&mut rng, IMAGE, OUT),
            Augment::none(OUT)
        );
    }

    #[test]
    fn rect_transform_orders_a_mirrored_box() {
        let t = Augment {
            flip: true,
            scale: 0.8,
            shift: (40.0, -10.0),
            output: OUT,
        }
        .transform(IMAGE);
        let r = t.apply_rect(&Rect::new(100.0, 50.0, 300.0, 120.0));
        assert!(r.x1 < r.x2 && r.y1 < r.y2);
        let s = 1280.0 / (1242.0 * 0.8);
        assert!((r.width() - 200.0 * s).abs() < 1e-9);
        // x1' comes from x2 = 300: W - 300 = 942 in the mirrored image.
        assert!((r.x1 - (s * (942.0 - 661.0) + 640.0)).abs() < 1e-9);
    }
}
