//! The target arrays of `kitti-prep targets`, declared once as rows of
//! [`ARRAYS`]: name, element type, shape after the frame axis, meaning (for
//! the manifest) and how one frame fills its slab. The table order is the
//! file order; nothing else ties a row to its data. Pure: slabs of bytes
//! in, no files.

use super::encode::{
    dense_maps, encode_sample, heatmaps, DenseMaps, ImageTransform, ObjectTarget, SampleSpec,
    TargetConfig, TARGET_PROJECTION,
};
use super::npy::{Dtype, PutLe};
use crate::geometry::augment::SampleCalibration;
use crate::kitti::frame::FrameParts;
use crate::kitti::{Calib, Label, LabelFile};

/// One sample's targets, as every array row reads them.
pub struct FrameArrays<'a> {
    /// The objects with a slot, with their labels.
    kept: Vec<(&'a ObjectTarget, &'a Label)>,
    heat: Vec<f32>,
    maps: Option<DenseMaps>,
    size: (u32, u32),
    sample: &'a SampleSpec,
    transform: ImageTransform,
    calibration: SampleCalibration,
    cfg: &'a TargetConfig,
}

impl FrameArrays<'_> {
    /// A `[max_objects, N]` float array: `get` of every object in its slot,
    /// zeros in the free slots.
    fn slots<const N: usize>(&self, get: impl Fn(&ObjectTarget, &Label) -> [f64; N]) -> Vec<f32> {
        let mut v = vec![0f32; self.cfg.max_objects * N];
        for (t, l) in &self.kept {
            let s = t.slot.expect("kept objects have slots");
            for (k, x) in get(t, l).into_iter().enumerate() {
                v[s * N + k] = x as f32;
            }
        }
        v
    }

    /// A `[max_objects]` integer array, as [`FrameArrays::slots`].
    fn slot_ints<T: Copy + Default>(&self, get: impl Fn(&ObjectTarget) -> T) -> Vec<T> {
        let mut v = vec![T::default(); self.cfg.max_objects];
        for (t, _) in &self.kept {
            v[t.slot.expect("kept objects have slots")] = get(t);
        }
        v
    }

    fn out_w(&self) -> usize {
        self.cfg.output_size().0
    }

    fn maps(&self) -> &DenseMaps {
        self.maps
            .as_ref()
            .expect("map arrays are written with --maps only")
    }
}

/// Where an array's per-frame shape comes from.
#[derive(Debug, Clone, Copy)]
pub enum Dim {
    /// A fixed length.
    N(usize),
    /// `max_objects`.
    Slots,
    /// The number of heatmap channels.
    Classes,
    /// The output height, the output width.
    OutH,
    OutW,
}

/// Which runs write an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayGroup {
    /// Every run.
    Base,
    /// Runs with `--augment` only.
    Augment,
    /// Runs with `--maps` only (the dense maps).
    Maps,
}

/// One array of the output, declared once: its name, element type, shape
/// after the frame axis, meaning (written into the manifest) and how a
/// frame fills it. The table order is the file order; nothing else ties
/// a row to its data.
pub struct ArraySpec {
    pub name: &'static str,
    pub dtype: Dtype,
    pub shape: &'static [Dim],
    pub meaning: &'static str,
    pub group: ArrayGroup,
    pub fill: fn(&FrameArrays, &mut [u8]),
}

impl ArraySpec {
    /// The shape after the frame axis for `cfg`.
    pub fn frame_shape(&self, cfg: &TargetConfig) -> Vec<usize> {
        let (w, h) = cfg.output_size();
        self.shape
            .iter()
            .map(|d| match d {
                Dim::N(n) => *n,
                Dim::Slots => cfg.max_objects,
                Dim::Classes => cfg.classes.len(),
                Dim::OutH => h,
                Dim::OutW => w,
            })
            .collect()
    }
}

use Dim::{Classes, OutH, OutW, Slots, N};

/// Every array `targets` writes. The meanings are those of a plain run
/// (they are in every manifest, which a plain run keeps byte for byte);
/// what they are on augmented samples is in docs/targets.md.
pub const ARRAYS: &[ArraySpec] = &[
    ArraySpec {
        name: "heatmap",
        dtype: Dtype::F32,
        shape: &[Classes, OutH, OutW],
        meaning: "class heatmaps at output resolution, Gaussian peaks of 1 at the heatmap centres",
        group: ArrayGroup::Base,
        fill: |f, o| f.heat.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "indices",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "heatmap cell of each slot: row * W_out + col",
        group: ArrayGroup::Base,
        fill: |f, o| f.slot_ints(|t| t.index).put_le(o),
    },
    ArraySpec {
        name: "mask",
        dtype: Dtype::U8,
        shape: &[Slots],
        meaning: "1 where the slot holds an object",
        group: ArrayGroup::Base,
        fill: |f, o| f.slot_ints(|_| 1u8).put_le(o),
    },
    ArraySpec {
        name: "cls_ids",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "class id (heatmap channel) of each slot",
        group: ArrayGroup::Base,
        fill: |f, o| {
            f.slot_ints(|t| t.class_id.expect("kept objects have a class") as i64)
                .put_le(o)
        },
    },
    ArraySpec {
        name: "offset_2d",
        dtype: Dtype::F32,
        shape: &[Slots, N(2)],
        meaning: "2D box centre minus the heatmap cell, output cells (x, y)",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.offset_2d.0, t.offset_2d.1]).put_le(o),
    },
    ArraySpec {
        name: "size_2d",
        dtype: Dtype::F32,
        shape: &[Slots, N(2)],
        meaning: "2D box width and height, output cells",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.size_2d.0, t.size_2d.1]).put_le(o),
    },
    ArraySpec {
        name: "box_2d",
        dtype: Dtype::F32,
        shape: &[Slots, N(4)],
        meaning: "2D ground-truth box x1, y1, x2, y2, output cells",
        group: ArrayGroup::Base,
        fill: |f, o| {
            let s = f.cfg.stride as f64;
            f.slots(|t, _| {
                let b = f.transform.apply_rect(&t.box_2d);
                [b.x1 / s, b.y1 / s, b.x2 / s, b.y2 / s]
            })
            .put_le(o)
        },
    },
    ArraySpec {
        name: "offset_3d",
        dtype: Dtype::F32,
        shape: &[Slots, N(2)],
        meaning: "projected 3D centre minus the heatmap cell, output cells (x, y)",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.offset_3d.0, t.offset_3d.1]).put_le(o),
    },
    ArraySpec {
        name: "depth",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "labelled depth z of the bottom centre, metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.depth]).put_le(o),
    },
    ArraySpec {
        name: "size_3d",
        dtype: Dtype::F32,
        shape: &[Slots, N(3)],
        meaning: "3D size h, w, l, metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| t.size_3d).put_le(o),
    },
    ArraySpec {
        name: "size_3d_residual",
        dtype: Dtype::F32,
        shape: &[Slots, N(3)],
        meaning: "3D size minus the class mean size (h, w, l)",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| t.size_3d_residual).put_le(o),
    },
    ArraySpec {
        name: "heading_bin",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "alpha's bin of 12 (bin k centred on k pi/6)",
        group: ArrayGroup::Base,
        fill: |f, o| f.slot_ints(|t| t.heading_bin as i64).put_le(o),
    },
    ArraySpec {
        name: "heading_res",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "alpha minus its bin centre, radians",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.heading_res]).put_le(o),
    },
    ArraySpec {
        name: "rotation_y",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "rotation_y of the label, radians",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.rotation_y]).put_le(o),
    },
    ArraySpec {
        name: "alpha",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "alpha of the label, radians",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.alpha]).put_le(o),
    },
    ArraySpec {
        name: "dz_max",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "(l |sin ry| + w |cos ry|) / 2, metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.dz_max]).put_le(o),
    },
    ArraySpec {
        name: "tan_beta",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "(v_bottom - c_v) / f_v of the projected bottom centre",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.tan_beta]).put_le(o),
    },
    ArraySpec {
        name: "box_h",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "height of the 2D ground-truth box, image pixels (the h of Eq. 1)",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.box_h]).put_le(o),
    },
    ArraySpec {
        name: "depth_eq1",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by the paper's Eq. 1 (full), metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_eq1]).put_le(o),
    },
    ArraySpec {
        name: "depth_v1",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by Eq. 3 (v1), metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_v1]).put_le(o),
    },
    ArraySpec {
        name: "depth_v2",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by Eq. 2 (v2, f_v H / h), metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_v2]).put_le(o),
    },
    ArraySpec {
        name: "depth_exact",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by the exact case-aware solution, metres",
        group: ArrayGroup::Base,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_exact]).put_le(o),
    },
    ArraySpec {
        name: "geo_case",
        dtype: Dtype::U8,
        shape: &[Slots],
        meaning: "0 top below camera, 1 top above camera, 2 bottom above camera",
        group: ArrayGroup::Base,
        fill: |f, o| f.slot_ints(|t| t.geometry.case.code()).put_le(o),
    },
    ArraySpec {
        name: "calib",
        dtype: Dtype::F32,
        shape: &[N(3), N(4)],
        meaning: "P2 of the frame (original image pixels)",
        group: ArrayGroup::Base,
        fill: |f, o| f.calibration.calib.map(|v| v as f32).put_le(o),
    },
    ArraySpec {
        name: "affine",
        dtype: Dtype::F32,
        shape: &[N(2), N(3)],
        meaning: "image pixel to network input pixel: [[s, 0, tx], [0, s, ty]]",
        group: ArrayGroup::Base,
        fill: |f, o| {
            let m: Vec<f32> = f
                .calibration
                .affine
                .iter()
                .flatten()
                .map(|v| *v as f32)
                .collect();
            m.put_le(o)
        },
    },
    ArraySpec {
        name: "image_size",
        dtype: Dtype::I64,
        shape: &[N(2)],
        meaning: "original image width, height",
        group: ArrayGroup::Base,
        fill: |f, o| [f.size.0 as i64, f.size.1 as i64].put_le(o),
    },
    ArraySpec {
        name: "num_objects",
        dtype: Dtype::I64,
        shape: &[],
        meaning: "slots used",
        group: ArrayGroup::Base,
        fill: |f, o| [f.kept.len() as i64].put_le(o),
    },
    ArraySpec {
        name: "mask_3d",
        dtype: Dtype::U8,
        shape: &[Slots],
        meaning:
            "1 where the slot's 3D terms are trained (0 on crops under --depth-convention monodle)",
        group: ArrayGroup::Augment,
        fill: |f, o| f.slot_ints(|t| t.mask_3d as u8).put_le(o),
    },
    ArraySpec {
        name: "augment",
        dtype: Dtype::F32,
        shape: &[N(4)],
        meaning: "the sample's augmentation: flip (0 or 1), scale, shift x, shift y (pixels)",
        group: ArrayGroup::Augment,
        fill: |f, o| {
            let a = &f.sample.augment;
            [
                a.flip as u8 as f32,
                a.scale as f32,
                a.shift.0 as f32,
                a.shift.1 as f32,
            ]
            .put_le(o)
        },
    },
    ArraySpec {
        name: "depth_map",
        dtype: Dtype::F32,
        shape: &[OutH, OutW],
        meaning: "Eq. 1 depth of the object owning each cell, 0 where none",
        group: ArrayGroup::Maps,
        fill: |f, o| f.maps().depth.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "dz_map",
        dtype: Dtype::F32,
        shape: &[OutH, OutW],
        meaning: "dz_max of the object owning each cell, 0 where none",
        group: ArrayGroup::Maps,
        fill: |f, o| f.maps().dz_max.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "xyz_map",
        dtype: Dtype::F32,
        shape: &[N(3), OutH, OutW],
        meaning: "cell centre back-projected at depth_map: x, y, z in metres",
        group: ArrayGroup::Maps,
        fill: |f, o| f.maps().xyz.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "object_map",
        dtype: Dtype::I16,
        shape: &[OutH, OutW],
        meaning: "slot + 1 of the object owning each cell (nearest wins), 0 where none",
        group: ArrayGroup::Maps,
        fill: |f, o| f.maps().object.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "map_mask",
        dtype: Dtype::U8,
        shape: &[OutH, OutW],
        meaning: "1 where a cell is covered by an object",
        group: ArrayGroup::Maps,
        fill: |f, o| f.maps().mask.put_le_sparse(o, f.out_w()),
    },
];

/// The arrays of a run: the base arrays, the augmentation's with
/// `augment`, the dense maps with `maps`.
pub fn array_specs(maps: bool, augment: bool) -> impl Iterator<Item = &'static ArraySpec> {
    ARRAYS.iter().filter(move |s| match s.group {
        ArrayGroup::Base => true,
        ArrayGroup::Augment => augment,
        ArrayGroup::Maps => maps,
    })
}

/// What a frame is encoded from: a usable frame's labels, calibration and
/// image size ([`FrameParts`], which decides what a usable frame is).
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    pub labels: &'a LabelFile,
    pub calib: &'a Calib,
    pub size: (u32, u32),
}

impl<'a> From<FrameParts<'a>> for FrameInput<'a> {
    fn from(parts: FrameParts<'a>) -> Self {
        FrameInput {
            labels: parts.labels,
            calib: parts.calib,
            size: parts.size,
        }
    }
}

/// Encodes one sample of a frame and fills its slab of every array in
/// `specs` (`slabs[i]` belongs to `specs[i]`); returns its encoded objects.
/// The frame is projected with [`TARGET_PROJECTION`], as the manifest
/// records.
pub fn encode_into(
    frame: FrameInput,
    sample: &SampleSpec,
    cfg: &TargetConfig,
    specs: &[&ArraySpec],
    slabs: &mut [&mut [u8]],
) -> Vec<ObjectTarget> {
    let cam = frame
        .calib
        .camera(TARGET_PROJECTION)
        .expect("usable frames have P2");
    let objects: Vec<_> = frame.labels.objects().collect();
    let size = frame.size;
    let targets = encode_sample(&objects, &cam, frame.calib, size, cfg, sample);
    let with_maps = specs.iter().any(|s| s.group == ArrayGroup::Maps);
    let transform = sample.transform(size);
    let p2 = frame.calib.p[2].expect("usable frames have P2");
    let arrays = FrameArrays {
        kept: targets
            .iter()
            .zip(&objects)
            .filter(|(t, _)| t.slot.is_some())
            .map(|(t, (_, l))| (t, *l))
            .collect(),
        heat: heatmaps(&targets, &objects, cfg),
        maps: with_maps.then(|| dense_maps(&targets, &cam, &transform, sample.mirrors_3d(), cfg)),
        size,
        sample,
        transform,
        calibration: sample.calibration(&p2, size),
        cfg,
    };
    for (spec, slab) in specs.iter().zip(slabs.iter_mut()) {
        (spec.fill)(&arrays, slab);
    }
    drop(arrays);
    targets
}

/// [`encode_into`] into fresh buffers: one little-endian slab per array of
/// `specs`, in order, and the encoded objects (what the Python package and
/// the trainer's on-the-fly augmentation hand on per sample).
pub fn encode_frame(
    frame: FrameInput,
    sample: &SampleSpec,
    cfg: &TargetConfig,
    specs: &[&ArraySpec],
) -> (Vec<Vec<u8>>, Vec<ObjectTarget>) {
    let mut bufs: Vec<Vec<u8>> = specs
        .iter()
        .map(|s| vec![0u8; s.frame_shape(cfg).iter().product::<usize>() * s.dtype.size()])
        .collect();
    let mut slabs: Vec<&mut [u8]> = bufs.iter_mut().map(Vec::as_mut_slice).collect();
    let targets = encode_into(frame, sample, cfg, specs, &mut slabs);
    (bufs, targets)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every array is declared once; names are unique and the groups come
    /// in order (base, augmentation, dense maps), so a plain run writes a
    /// prefix of the table, in the order it always had.
    #[test]
    fn the_array_table_has_unique_names_and_groups_in_order() {
        let names: Vec<&str> = ARRAYS.iter().map(|a| a.name).collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
        let rank = |g: ArrayGroup| match g {
            ArrayGroup::Base => 0,
            ArrayGroup::Augment => 1,
            ArrayGroup::Maps => 2,
        };
        assert!(ARRAYS
            .windows(2)
            .all(|w| rank(w[0].group) <= rank(w[1].group)));
        let base = ARRAYS
            .iter()
            .filter(|a| a.group == ArrayGroup::Base)
            .count();
        assert_eq!(array_specs(false, false).count(), base);
        assert!(array_specs(false, false)
            .zip(ARRAYS)
            .all(|(a, b)| a.name == b.name));
        assert_eq!(array_specs(true, true).count(), ARRAYS.len());
        assert_eq!(array_specs(true, false).count(), ARRAYS.len() - 2);
    }
}
