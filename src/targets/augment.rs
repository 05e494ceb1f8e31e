//! Applying one sample ([`SampleSpec`]: an augmentation and a depth
//! convention) to a frame: the transformed labels, the calibration of the
//! transformed image, the warped image, and the consistency check that ties
//! them together. The targets of the sample are
//! [`encode_sample`]; everything here and
//! there goes through the one [`ImageTransform`]. Pure: values in, values
//! out.

use nalgebra::Vector3;

use super::encode::{encode_sample, ImageTransform, ObjectTarget, SampleSpec, TargetConfig};
use crate::geometry::augment::{mirror_angle, sample_generator, Augment, AugmentSampler};
use crate::geometry::box3d::box_corners;
use crate::geometry::projection::{near_clipped_vertices, Camera, Divisor};
use crate::geometry::Rect;
use crate::kitti::label::LineContent;
use crate::kitti::{Calib, Label, LabelFile};
use crate::rng::Rng;

/// The generator of copy `copy` of frame `id` under `seed`: keyed by the
/// frame id (FNV-1a), so a frame gets the same augmentations in any split,
/// order or thread count.
pub fn sample_rng(seed: u64, id: &str, copy: u64) -> Rng {
    let key = id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    sample_generator(seed, key, copy)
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

/// Per-channel levels applied to the warped values: channel `c` of a
/// pixel is written as `value * gain[c] + offset[c]`, `value` in `[0, 255]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levels {
    pub gain: [f32; 3],
    pub offset: [f32; 3],
}

impl Levels {
    /// The warped values as they are, in `[0, 255]`.
    pub const IDENTITY: Levels = Levels {
        gain: [1.0; 3],
        offset: [0.0; 3],
    };
}

/// Warps an 8-bit RGB image (row-major, `width x height`) into the
/// network input of `t`, bilinear: every input pixel centre `(x + 0.5,
/// y + 0.5)` is mapped back into the image and sampled between source pixel
/// centres, black (0) outside the image, as PIL's affine transform leaves
/// it. Returns `[3, H_out, W_out]` channel-major f32 with `levels` applied
/// (with [`Levels::IDENTITY`], values in `[0, 255]`).
///
/// The transform is a scale, a shift and a mirror, with no rotation or
/// shear, so an input column always reads the same two source columns and
/// an input row the same two source rows: both are worked out once per
/// axis (`RowTaps`, `ColumnTaps`), and each input row is the blend of
/// its two source rows (one pass over contiguous bytes) sampled at its
/// columns, written straight into the three planes.
pub fn warp_planes(
    width: u32,
    height: u32,
    rgb: &[u8],
    t: &ImageTransform,
    levels: &Levels,
) -> Vec<f32> {
    let (dw, dh) = (t.dst.0 as usize, t.dst.1 as usize);
    let (sw, sh) = (width as usize, height as usize);
    assert_eq!(rgb.len(), sw * sh * 3, "RGB bytes");
    // Image u of input column x (the mirror included), image v of input row y.
    let columns = ColumnTaps::new(dw, sw, |x| t.invert(x + 0.5, 0.0).0);
    let rows = RowTaps::new(dh, sh, |y| t.invert(0.0, y + 0.5).1);
    let mut planes = vec![0f32; 3 * dw * dh];
    let (red, rest) = planes.split_at_mut(dw * dh);
    let (green, blue) = rest.split_at_mut(dw * dh);
    // One blended source row, interleaved RGB, with a black pixel before
    // and after it (padded pixel p is source pixel p - 1).
    let mut blended = vec![0f32; (sw + 2) * 3];
    let Levels { gain, offset } = *levels;
    let output_rows = red
        .chunks_exact_mut(dw)
        .zip(green.chunks_exact_mut(dw))
        .zip(blue.chunks_exact_mut(dw));
    for (((red, green), blue), &(top, bottom)) in output_rows.zip(&rows.taps) {
        let upper = &rgb[top.index * sw * 3..][..sw * 3];
        let lower = &rgb[bottom.index * sw * 3..][..sw * 3];
        for ((b, u), l) in blended[3..3 + sw * 3].iter_mut().zip(upper).zip(lower) {
            *b = *u as f32 * top.weight + *l as f32 * bottom.weight;
        }
        let outputs = red.iter_mut().zip(green.iter_mut()).zip(blue.iter_mut());
        let taps = columns.start.iter().zip(&columns.left).zip(&columns.right);
        for (((r, g), b), ((&start, &wl), &wr)) in outputs.zip(taps) {
            let pair = &blended[start as usize * 3..][..6];
            *r = (pair[0] * wl + pair[3] * wr) * gain[0] + offset[0];
            *g = (pair[1] * wl + pair[4] * wr) * gain[1] + offset[1];
            *b = (pair[2] * wl + pair[5] * wr) * gain[2] + offset[2];
        }
    }
    planes
}

/// Where an output coordinate samples on one axis: `f = source - 0.5` in
/// units of source pixels, between pixel `floor(f)` and the next, the
/// second with weight `f - floor(f)`.
fn neighbours(source: f64) -> (i64, f32) {
    let f = source - 0.5;
    let first = f.floor();
    (first as i64, (f - first) as f32)
}

/// One source row of a bilinear sample: its index (clamped into the
/// image) and its weight (0 when the row lies outside the image).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tap {
    index: usize,
    weight: f32,
}

/// The two source rows of every output row.
struct RowTaps {
    taps: Vec<(Tap, Tap)>,
}

impl RowTaps {
    /// `source(o)`: the source coordinate (pixel centres at `i + 0.5`) of
    /// output row `o`'s centre; `len`: the source height.
    fn new(outputs: usize, len: usize, source: impl Fn(f64) -> f64) -> RowTaps {
        // A row outside reads a row inside with weight 0, which adds 0.
        let tap = |i: i64, weight: f32| match usize::try_from(i) {
            Ok(index) if index < len => Tap { index, weight },
            _ => Tap {
                index: 0,
                weight: 0.0,
            },
        };
        let taps = (0..outputs)
            .map(|o| {
                let (first, a) = neighbours(source(o as f64));
                (tap(first, 1.0 - a), tap(first + 1, a))
            })
            .collect();
        RowTaps { taps }
    }
}

/// The two source columns of every output column, in pixels of the padded
/// row of [`warp_planes`] (a black pixel on either side): output `x` is
/// `left[x] * padded[start[x]] + right[x] * padded[start[x] + 1]`.
struct ColumnTaps {
    start: Vec<u32>,
    left: Vec<f32>,
    right: Vec<f32>,
}

impl ColumnTaps {
    /// As [`RowTaps::new`], `len` the source width.
    fn new(outputs: usize, len: usize, source: impl Fn(f64) -> f64) -> ColumnTaps {
        let mut taps = ColumnTaps {
            start: Vec::with_capacity(outputs),
            left: Vec::with_capacity(outputs),
            right: Vec::with_capacity(outputs),
        };
        for o in 0..outputs {
            let (first, a) = neighbours(source(o as f64));
            // A neighbour just off either edge reads the black padding; one
            // farther off has both neighbours outside: weights 0.
            let (start, wl, wr) = if (-1..len as i64).contains(&first) {
                ((first + 1) as u32, 1.0 - a, a)
            } else {
                (0, 0.0, 0.0)
            };
            taps.start.push(start);
            taps.left.push(wl);
            taps.right.push(wr);
        }
        taps
    }
}

/// [`warp_planes`] into 8-bit RGB (rounded), row-major.
pub fn warp_rgb8(width: u32, height: u32, rgb: &[u8], t: &ImageTransform) -> Vec<u8> {
    let planes = warp_planes(width, height, rgb, t, &Levels::IDENTITY);
    let plane = t.dst.0 as usize * t.dst.1 as usize;
    let (red, rest) = planes.split_at(plane);
    let (green, blue) = rest.split_at(plane);
    let mut out = Vec::with_capacity(plane * 3);
    for ((r, g), b) in red.iter().zip(green).zip(blue) {
        out.extend([r, g, b].map(|v| v.round().clamp(0.0, 255.0) as u8));
    }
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
        let planes = warp_planes(4, 2, &grey, &t, &Levels::IDENTITY);
        let first = [planes[0], planes[4], planes[8]];
        assert!((first[0] - 25.0).abs() < 1e-4, "{first:?}");
    }

    /// The warp as first written: each input pixel mapped back on its own
    /// and its four neighbours read with black outside the image.
    fn warp_per_pixel(width: u32, height: u32, rgb: &[u8], t: &ImageTransform) -> Vec<[f32; 3]> {
        let (w, h) = (width as i64, height as i64);
        let px = |x: i64, y: i64, c: usize| -> f32 {
            if x < 0 || y < 0 || x >= w || y >= h {
                0.0
            } else {
                rgb[((y * w + x) * 3) as usize + c] as f32
            }
        };
        let mut out = Vec::new();
        for y in 0..t.dst.1 {
            for x in 0..t.dst.0 {
                let (u, v) = t.invert(x as f64 + 0.5, y as f64 + 0.5);
                let (fu, fv) = (u - 0.5, v - 0.5);
                let (x0, y0) = (fu.floor() as i64, fv.floor() as i64);
                let (ax, ay) = ((fu - x0 as f64) as f32, (fv - y0 as f64) as f32);
                let mut p = [0f32; 3];
                for (c, o) in p.iter_mut().enumerate() {
                    let top = px(x0, y0, c) * (1.0 - ax) + px(x0 + 1, y0, c) * ax;
                    let bottom = px(x0, y0 + 1, c) * (1.0 - ax) + px(x0 + 1, y0 + 1, c) * ax;
                    *o = top * (1.0 - ay) + bottom * ay;
                }
                out.push(p);
            }
        }
        out
    }

    #[test]
    fn the_separable_warp_gives_the_per_pixel_warps_values() {
        // Small images so that sampled crops run off every edge; flips,
        // crops and odd sizes from the sampler, plus extreme hand-made ones.
        let mut rng = Rng::new(12);
        let sampler = AugmentSampler::default();
        let mut cases = Vec::new();
        for k in 0..60u32 {
            let src = (7 + k % 13, 3 + k % 7);
            let dst = (5 + k % 11, 2 + k % 5);
            cases.push((src, sampler.sample(&mut rng, src, dst).transform(src)));
        }
        let far = Augment {
            flip: true,
            scale: 0.6,
            shift: (5.0, -2.0),
            ..Augment::none((9, 4))
        };
        cases.push(((12, 5), far.transform((12, 5))));
        for (src, t) in cases {
            let rgb: Vec<u8> = (0..src.0 * src.1 * 3)
                .map(|i| (i.wrapping_mul(2_654_435_761) >> 7) as u8)
                .collect();
            let planes = warp_planes(src.0, src.1, &rgb, &t, &Levels::IDENTITY);
            let plane = (t.dst.0 * t.dst.1) as usize;
            let got: Vec<[f32; 3]> = (0..plane)
                .map(|i| [planes[i], planes[plane + i], planes[2 * plane + i]])
                .collect();
            let want = warp_per_pixel(src.0, src.1, &rgb, &t);
            assert_eq!(got.len(), want.len());
            // The blend runs rows first, the reference columns first: the
            // same weights, rounded in another order (f32 on [0, 255]).
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                for c in 0..3 {
                    assert!(
                        (g[c] - w[c]).abs() < 1e-3,
                        "{src:?} {t:?} pixel {i}: {g:?} {w:?}"
                    );
                }
            }
            // Each case covers pixels inside the image, not only black.
            assert!(want.iter().flatten().any(|v| *v > 1.0), "{src:?} {t:?}");
        }
    }
}
