//! Applying one sample ([`SampleSpec`]: an augmentation and a depth
//! convention) to a frame: the transformed labels, the calibration of the
//! transformed image, the warped image, and the consistency check that ties
//! them together. The targets of the sample are
//! [`encode_sample`](super::encode::encode_sample); everything here and
//! there goes through the one [`ImageTransform`]. Pure: values in, values
//! out.

use nalgebra::Vector3;

use super::encode::{encode_sample, ImageTransform, ObjectTarget, SampleSpec, TargetConfig};
use crate::geometry::augment::{mirror_angle, Augment, AugmentSampler, Rng};
use crate::geometry::box3d::box_corners;
use crate::geometry::projection::{near_clipped_vertices, Camera, Divisor};
use crate::geometry::Rect;
use crate::kitti::label::LineContent;
use crate::kitti::{Calib, Label, LabelFile};

/// The generator of copy `copy` of frame `id` under `seed`: keyed by the
/// frame id (FNV-1a), so a frame gets the same augmentations in any split,
/// order or thread count.
pub fn sample_rng(seed: u64, id: &str, copy: u64) -> Rng {
    let key = id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    Rng::for_sample(seed, key, copy)
}

/// The `copies` samples `targets --augment`, `check-aug` and the trainer
/// draw for frame `id` of `size` pixels: MonoDLE's sampler, seeded.
pub fn seeded_samples(
    sampler: &AugmentSampler,
    seed: u64,
    id: &str,
    size: (u32, u32),
    output: (u32, u32),
    copies: u64,
) -> Vec<Augment> {
    (0..copies)
        .map(|k| sampler.sample(&mut sample_rng(seed, id, k), size, output))
        .collect()
}

/// A label as the sample sees it: the 2D box in network-input pixels (the
/// mirror reorders its edges), alpha and rotation_y `pi - a` on a flip,
/// and, when the sample mirrors the 3D world (a flip under `geometric`),
/// `x -> -x`. Under `monodle` the location is left as it is, as MonoDLE
/// does (its flipped `ry` then disagrees with the unmirrored `x`; it only
/// trains alpha).
pub fn transform_label(label: &Label, t: &ImageTransform, mirror_3d: bool) -> Label {
    let mut out = label.clone();
    out.bbox = t.apply_rect(&label.bbox);
    if t.flip {
        out.alpha = mirror_angle(label.alpha);
        out.ry = mirror_angle(label.ry);
    }
    if mirror_3d {
        out.x = -label.x;
    }
    out
}

/// A frame as one of its samples: labels with their line numbers, and a
/// calibration whose P2 projects the sample's 3D labels onto the network
/// input (`affine * calib` of [`SampleCalibration`]; the other matrices of
/// the calib file do not describe the sample and are left out).
///
/// [`SampleCalibration`]: crate::geometry::augment::SampleCalibration
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentedFrame {
    pub labels: Vec<(usize, Label)>,
    pub calib: Calib,
    /// The network input size.
    pub size: (u32, u32),
}

/// The sample `sample` of a frame with `labels`, `p2` and an image of
/// `size` pixels.
pub fn augment_frame(
    labels: &[(usize, &Label)],
    p2: &[f64; 12],
    size: (u32, u32),
    sample: &SampleSpec,
) -> AugmentedFrame {
    let t = sample.transform(size);
    let mirror_3d = sample.mirrors_3d();
    let mut calib = Calib::default();
    calib.p[2] = Some(sample.calibration(p2, size).input_p2());
    AugmentedFrame {
        labels: labels
            .iter()
            .map(|(line, l)| (*line, transform_label(l, &t, mirror_3d)))
            .collect(),
        calib,
        size: sample.augment.output,
    }
}

/// The label file as the sample sees it: every object line's label through
/// [`transform_label`], everything else (bytes, line numbers, problems)
/// as it was.
pub fn transform_label_file(file: &LabelFile, t: &ImageTransform, mirror_3d: bool) -> LabelFile {
    let mut out = file.clone();
    for line in &mut out.lines {
        if let LineContent::Object { label, .. } = &mut line.content {
            *label = transform_label(label, t, mirror_3d);
        }
    }
    out
}

/// An encoded object with its frame-pixel positions (2D box, centres)
/// taken into the sample's pixels, for drawing on the warped image.
pub fn target_in_sample(target: &ObjectTarget, t: &ImageTransform) -> ObjectTarget {
    let mut out = target.clone();
    out.box_2d = t.apply_rect(&target.box_2d);
    out.center_2d = t.apply(target.center_2d.0, target.center_2d.1);
    out.center_3d = t.apply(target.center_3d.0, target.center_3d.1);
    out
}

/// Warps an 8-bit RGB image (row-major, `width x height`) into the
/// network input of `t`, bilinear: every input pixel centre `(x + 0.5,
/// y + 0.5)` is mapped back into the image and sampled between source pixel
/// centres, black (0) outside the image, as PIL's affine transform leaves
/// it. `put(i, rgb)` receives pixel `i = y * W_out + x` with channel values
/// in `[0, 255]`.
pub fn warp_bilinear(
    width: u32,
    height: u32,
    rgb: &[u8],
    t: &ImageTransform,
    mut put: impl FnMut(usize, [f32; 3]),
) {
    let (dw, dh) = (t.dst.0 as usize, t.dst.1 as usize);
    let (w, h) = (width as i64, height as i64);
    let px = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            rgb[((y * w + x) * 3) as usize + c] as f32
        }
    };
    for y in 0..dh {
        for x in 0..dw {
            let (u, v) = t.invert(x as f64 + 0.5, y as f64 + 0.5);
            let (fu, fv) = (u - 0.5, v - 0.5);
            let (x0, y0) = (fu.floor() as i64, fv.floor() as i64);
            let (ax, ay) = ((fu - x0 as f64) as f32, (fv - y0 as f64) as f32);
            let mut out = [0f32; 3];
            for (c, o) in out.iter_mut().enumerate() {
                let top = px(x0, y0, c) * (1.0 - ax) + px(x0 + 1, y0, c) * ax;
                let bottom = px(x0, y0 + 1, c) * (1.0 - ax) + px(x0 + 1, y0 + 1, c) * ax;
                *o = top * (1.0 - ay) + bottom * ay;
            }
            put(y * dw + x, out);
        }
    }
}

/// [`warp_bilinear`] into 8-bit RGB (rounded), row-major.
pub fn warp_rgb8(width: u32, height: u32, rgb: &[u8], t: &ImageTransform) -> Vec<u8> {
    let mut out = vec![0u8; t.dst.0 as usize * t.dst.1 as usize * 3];
    warp_bilinear(width, height, rgb, t, |i, p| {
        for c in 0..3 {
            out[i * 3 + c] = p[c].round().clamp(0.0, 255.0) as u8;
        }
    });
    out
}

/// How far the sample's 3D geometry lands from its 2D geometry, in
/// network-input pixels, for one object: the transformed 3D corners and
/// centre projected with the sample's calibration against the frame's
/// projections taken through the image transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectConsistency {
    pub line: usize,
    /// Largest distance over the (near-clipped) corners.
    pub corners: f64,
    /// Largest edge shift of the bounds of the projected corners.
    pub bounds: f64,
    /// The projected 3D centre.
    pub centre: f64,
    /// The encoder's heatmap centre (`(cell + offset_3d) * stride`) against
    /// the sample's projected centre; NaN for objects without a slot.
    pub target_centre: f64,
}

impl ObjectConsistency {
    /// The largest of the four distances (NaN ignored).
    pub fn worst(&self) -> f64 {
        [self.corners, self.bounds, self.centre, self.target_centre]
            .into_iter()
            .filter(|d| !d.is_nan())
            .fold(0.0, f64::max)
    }
}

/// The consistency of one sample of a frame: for every object with a
/// volume in front of the camera, [`ObjectConsistency`]. `cam` is the
/// frame's P2 (homogeneous projection), as the encoder projects.
pub fn sample_consistency(
    labels: &[(usize, &Label)],
    cam: &Camera,
    calib: &Calib,
    size: (u32, u32),
    cfg: &TargetConfig,
    sample: &SampleSpec,
) -> Vec<ObjectConsistency> {
    let p2 = calib.p[2].expect("usable frames have P2");
    let t = sample.transform(size);
    let frame = augment_frame(labels, &p2, size, sample);
    let input_p2 = frame.calib.p[2].expect("set by augment_frame");
    let input = Camera::from_row_major(&input_p2, Divisor::Homogeneous);
    let targets: Vec<ObjectTarget> = encode_sample(labels, cam, calib, size, cfg, sample);
    let stride = cfg.stride as f64;
    let dist = |a: [f64; 2], b: (f64, f64)| (a[0] - b.0).hypot(a[1] - b.1);
    let mut out = Vec::new();
    for (((line, label), (_, moved)), target) in labels.iter().zip(&frame.labels).zip(&targets) {
        if label.is_dontcare() || !label.box3d().has_volume() {
            continue;
        }
        // The 3D box of the sample: the transformed label's under
        // `geometric`; under `monodle` the frame's own (MonoDLE leaves the
        // location, and the input camera carries the mirror).
        let sample_box = if sample.mirrors_3d() || !sample.augment.flip {
            moved.box3d()
        } else {
            label.box3d()
        };
        let (before, _) = near_clipped_vertices(&box_corners(&label.box3d()), cfg.near);
        let (after, _) = near_clipped_vertices(&box_corners(&sample_box), cfg.near);
        if before.is_empty() || before.len() != after.len() {
            continue;
        }
        // The mirror maps the corner set onto itself in another order; match
        // each corner to its mirror image.
        let image_of = |c: &Vector3<f64>| {
            if sample.mirrors_3d() {
                Vector3::new(-c.x, c.y, c.z)
            } else {
                *c
            }
        };
        let mut corners = 0.0f64;
        let mut want_pts = Vec::with_capacity(before.len());
        let mut got_pts = Vec::with_capacity(before.len());
        for c in &before {
            let [u, v] = cam.project(c);
            let want = t.apply(u, v);
            let got = input.project(&image_of(c));
            corners = corners.max(dist(got, want));
            want_pts.push([want.0, want.1]);
        }
        for c in &after {
            got_pts.push(input.project(c));
        }
        let bounds = match (Rect::bounding(&want_pts), Rect::bounding(&got_pts)) {
            (Some(a), Some(b)) => a.max_edge_shift(&b),
            _ => f64::NAN,
        };
        let centre_3d = sample_box.centre();
        let got_centre = input.project(&centre_3d);
        let [u, v] = cam.project(&label.box3d().centre());
        let centre = dist(got_centre, t.apply(u, v));
        let target_centre = if target.slot.is_some() {
            dist(
                got_centre,
                (
                    (target.cell.0 as f64 + target.offset_3d.0) * stride,
                    (target.cell.1 as f64 + target.offset_3d.1) * stride,
                ),
            )
        } else {
            f64::NAN
        };
        out.push(ObjectConsistency {
            line: *line,
            corners,
            bounds,
            centre,
            target_centre,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::augment::DepthConvention;
    use crate::geometry::depth::box_geometry;
    use crate::kitti::calib::parse_calib;
    use crate::kitti::label::{parse_labels, ScoreField};
    use crate::targets::encode::{encode_frame, SkipReason};

    const CALIB: &str = include_str!("../../fixtures/kitti/training/calib/000000.txt");
    const LABELS: &str = "Car 0.00 0 -1.67 657.39 190.13 700.07 223.39 1.41 1.58 4.36 3.18 2.27 34.38 -1.58\n\
                          Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n\
                          Pedestrian 0.00 0 0.21 423.17 173.67 433.17 224.03 1.60 0.38 0.30 -5.41 1.65 24.39 -0.01\n\
                          Cyclist 0.00 1 -2.28 1090.0 160.0 1150.0 260.0 1.70 0.60 1.80 10.9 1.66 17.0 -1.7\n\
                          DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n";
    const SIZE: (u32, u32) = (1242, 375);

    fn frame() -> (Calib, Camera, crate::kitti::LabelFile) {
        let (calib, _) = parse_calib(CALIB.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        (
            calib,
            cam,
            parse_labels(LABELS.as_bytes().to_vec(), ScoreField::Optional),
        )
    }

    fn augments(n: usize) -> Vec<Augment> {
        let s = AugmentSampler {
            crop: 1.0,
            ..Default::default()
        };
        let mut rng = Rng::new(9);
        (0..n)
            .map(|_| s.sample(&mut rng, SIZE, (1280, 384)))
            .collect()
    }

    #[test]
    fn a_plain_sample_is_the_frame() {
        let (calib, cam, f) = frame();
        let labels: Vec<_> = f.objects().collect();
        let cfg = TargetConfig::default();
        let plain = encode_frame(&labels, &cam, &calib, SIZE, &cfg);
        for convention in [DepthConvention::Geometric, DepthConvention::Monodle] {
            let sample = SampleSpec {
                augment: Augment::none(cfg.input),
                convention,
            };
            // Debug strings: DontCare's NaN centres compare equal there.
            assert_eq!(
                format!(
                    "{:?}",
                    encode_sample(&labels, &cam, &calib, SIZE, &cfg, &sample)
                ),
                format!("{plain:?}")
            );
        }
    }

    #[test]
    fn flipping_twice_gives_back_the_labels() {
        let (_, _, f) = frame();
        let t = Augment {
            flip: true,
            ..Augment::none(SIZE)
        }
        .transform(SIZE);
        for (_, l) in f.objects() {
            let back = transform_label(&transform_label(l, &t, true), &t, true);
            // W - (W - u) is u up to one rounding of W - u.
            assert!(back.bbox.max_edge_shift(&l.bbox) < 1e-9);
            assert_eq!(back.x, l.x);
            assert!((back.alpha - l.alpha).abs() < 1e-12 || l.is_dontcare());
            assert!((back.ry - l.ry).abs() < 1e-12 || l.is_dontcare());
        }
    }

    #[test]
    fn the_sample_geometry_agrees_with_the_transformed_image() {
        let (calib, cam, f) = frame();
        let labels: Vec<_> = f.objects().collect();
        let cfg = TargetConfig::default();
        for convention in [DepthConvention::Geometric, DepthConvention::Monodle] {
            for augment in augments(100) {
                let sample = SampleSpec {
                    augment,
                    convention,
                };
                let checked = sample_consistency(&labels, &cam, &calib, SIZE, &cfg, &sample);
                assert_eq!(checked.len(), 4);
                for c in checked {
                    assert!(c.worst() < 1e-9, "{sample:?}: {c:?}");
                }
            }
        }
    }

    /// Under `geometric`, Eq. 1 on the sample's box height and the sample's
    /// calibration gives back the frame's depth.
    #[test]
    fn eq1_is_invariant_under_the_geometric_convention() {
        let (calib, cam, f) = frame();
        let labels: Vec<_> = f.objects().collect();
        let p2 = calib.p[2].unwrap();
        for augment in augments(100) {
            let sample = SampleSpec {
                augment,
                convention: DepthConvention::Geometric,
            };
            let t = sample.transform(SIZE);
            let moved = augment_frame(&labels, &p2, SIZE, &sample);
            let input = moved.calib.camera(Divisor::Homogeneous).unwrap();
            let offset = moved.calib.p2_offset().unwrap();
            for ((_, l), (_, m)) in labels.iter().zip(&moved.labels) {
                if l.is_dontcare() {
                    continue;
                }
                let before = box_geometry(&l.box3d(), &cam, calib.p2_offset().unwrap(), 60.0);
                let h = t.apply_rect(&Rect::new(0.0, 100.0, 1.0, 160.0)).height();
                let after = box_geometry(&m.box3d(), &input, offset, h);
                let (a, b) = (before.depths.full.unwrap(), after.depths.full.unwrap());
                assert!((a - b).abs() < 1e-9 * a, "{augment:?}: {a} vs {b}");
                assert_eq!(before.case, after.case);
                assert!((before.tan_beta - after.tan_beta).abs() < 1e-12);
                assert!((before.dz_max - after.dz_max).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn monodle_scales_the_depth_and_masks_3d_on_crops() {
        let (calib, cam, f) = frame();
        let labels: Vec<_> = f.objects().collect();
        let cfg = TargetConfig::default();
        let augment = Augment {
            flip: true,
            scale: 0.8,
            shift: (0.0, 0.0),
            output: cfg.input,
        };
        let monodle = SampleSpec {
            augment,
            convention: DepthConvention::Monodle,
        };
        let geometric = SampleSpec {
            convention: DepthConvention::Geometric,
            ..monodle
        };
        let m = encode_sample(&labels, &cam, &calib, SIZE, &cfg, &monodle);
        let g = encode_sample(&labels, &cam, &calib, SIZE, &cfg, &geometric);
        for ((a, b), (_, l)) in m.iter().zip(&g).zip(&labels) {
            assert_eq!(a.slot, b.slot);
            if l.is_dontcare() {
                continue;
            }
            assert_eq!(
                (a.cell, a.offset_3d, a.heading_bin),
                (b.cell, b.offset_3d, b.heading_bin)
            );
            if a.slot.is_some() {
                assert!(!a.mask_3d && b.mask_3d);
                assert_eq!(a.depth, l.z * 0.8);
                assert_eq!(b.depth, l.z);
                assert!((a.alpha - mirror_angle(l.alpha)).abs() < 1e-12);
            }
        }
        // A flip alone is no crop: MonoDLE keeps the 3D loss.
        let flip_only = SampleSpec {
            augment: Augment {
                flip: true,
                ..Augment::none(cfg.input)
            },
            convention: DepthConvention::Monodle,
        };
        let m = encode_sample(&labels, &cam, &calib, SIZE, &cfg, &flip_only);
        assert!(m.iter().filter(|t| t.slot.is_some()).all(|t| t.mask_3d));
    }

    #[test]
    fn a_transform_that_moves_everything_out_gives_an_empty_sample() {
        let (calib, cam, f) = frame();
        let labels: Vec<_> = f.objects().collect();
        let cfg = TargetConfig::default();
        let sample = SampleSpec {
            augment: Augment {
                flip: false,
                scale: 0.1,
                shift: (5000.0, 5000.0),
                output: cfg.input,
            },
            convention: DepthConvention::Geometric,
        };
        let t = encode_sample(&labels, &cam, &calib, SIZE, &cfg, &sample);
        assert_eq!(t.len(), labels.len());
        assert!(t.iter().all(|t| t.slot.is_none()));
        assert!(t
            .iter()
            .filter(|t| t.class_id.is_some())
            .all(|t| t.skip == Some(SkipReason::CenterOutside)));
        let heat = crate::targets::encode::heatmaps(&t, &labels, &cfg);
        assert!(heat.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn the_warp_mirrors_pixels_and_resizes_as_before() {
        // 4x1 ramp, flipped into the same size: the pixels reversed.
        let rgb: Vec<u8> = [10u8, 20, 30, 40]
            .iter()
            .flat_map(|v| [*v, *v, *v])
            .collect();
        let t = Augment {
            flip: true,
            ..Augment::none((4, 1))
        }
        .transform((4, 1));
        let out = warp_rgb8(4, 1, &rgb, &t);
        assert_eq!(
            out.iter().step_by(3).copied().collect::<Vec<_>>(),
            [40, 30, 20, 10]
        );
        // Halving by the width: the output pixel centre 0.5 maps to u = 1.0,
        // halfway between the first two pixel centres; rows above and below
        // the scaled image are black.
        let t = ImageTransform::resize((4, 2), (2, 2));
        let grey: Vec<u8> = [0u8, 100, 200, 250, 0, 100, 200, 250]
            .iter()
            .flat_map(|v| [*v, *v, *v])
            .collect();
        let mut first = [0f32; 3];
        warp_bilinear(4, 2, &grey, &t, |i, p| {
            if i == 0 {
                first = p;
            }
        });
        assert!((first[0] - 25.0).abs() < 1e-4, "{first:?}");
    }
}
