//! The target arrays of `kitti-prep targets`, declared once as rows of
//! [`ARRAYS`]: name, element type, shape after the frame axis, meaning (for
//! the manifest) and how one frame fills its slab. The table order is the
//! file order; nothing else ties a row to its data. Pure: slabs of bytes
//! in, no files.

use super::encode::{
    dense_maps, encode_frame, heatmaps, AffineResize, DenseMaps, ObjectTarget, TargetConfig,
};
use super::npy::{Dtype, PutLe};
use crate::geometry::projection::Camera;
use crate::kitti::{Calib, Label, LabelFile};

/// One frame's targets, as every array row reads them.
pub struct FrameArrays<'a> {
    /// The objects with a slot, with their labels.
    kept: Vec<(&'a ObjectTarget, &'a Label)>,
    heat: Vec<f32>,
    maps: Option<DenseMaps>,
    calib: &'a Calib,
    size: (u32, u32),
    affine: AffineResize,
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

/// One array of the output, declared once: its name, element type, shape
/// after the frame axis, meaning (written into the manifest) and how a
/// frame fills it. The table order is the file order; nothing else ties
/// a row to its data.
pub struct ArraySpec {
    pub name: &'static str,
    pub dtype: Dtype,
    pub shape: &'static [Dim],
    pub meaning: &'static str,
    /// Only with `--maps`.
    pub dense: bool,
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

/// Every array `targets` writes.
pub const ARRAYS: &[ArraySpec] = &[
    ArraySpec {
        name: "heatmap",
        dtype: Dtype::F32,
        shape: &[Classes, OutH, OutW],
        meaning: "class heatmaps at output resolution, Gaussian peaks of 1 at the heatmap centres",
        dense: false,
        fill: |f, o| f.heat.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "indices",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "heatmap cell of each slot: row * W_out + col",
        dense: false,
        fill: |f, o| f.slot_ints(|t| t.index).put_le(o),
    },
    ArraySpec {
        name: "mask",
        dtype: Dtype::U8,
        shape: &[Slots],
        meaning: "1 where the slot holds an object",
        dense: false,
        fill: |f, o| f.slot_ints(|_| 1u8).put_le(o),
    },
    ArraySpec {
        name: "cls_ids",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "class id (heatmap channel) of each slot",
        dense: false,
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
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.offset_2d.0, t.offset_2d.1]).put_le(o),
    },
    ArraySpec {
        name: "size_2d",
        dtype: Dtype::F32,
        shape: &[Slots, N(2)],
        meaning: "2D box width and height, output cells",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.size_2d.0, t.size_2d.1]).put_le(o),
    },
    ArraySpec {
        name: "box_2d",
        dtype: Dtype::F32,
        shape: &[Slots, N(4)],
        meaning: "2D ground-truth box x1, y1, x2, y2, output cells",
        dense: false,
        fill: |f, o| {
            let s = f.cfg.stride as f64;
            f.slots(|t, _| {
                let (x1, y1) = f.affine.apply(t.box_2d.x1, t.box_2d.y1);
                let (x2, y2) = f.affine.apply(t.box_2d.x2, t.box_2d.y2);
                [x1 / s, y1 / s, x2 / s, y2 / s]
            })
            .put_le(o)
        },
    },
    ArraySpec {
        name: "offset_3d",
        dtype: Dtype::F32,
        shape: &[Slots, N(2)],
        meaning: "projected 3D centre minus the heatmap cell, output cells (x, y)",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.offset_3d.0, t.offset_3d.1]).put_le(o),
    },
    ArraySpec {
        name: "depth",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "labelled depth z of the bottom centre, metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.depth]).put_le(o),
    },
    ArraySpec {
        name: "size_3d",
        dtype: Dtype::F32,
        shape: &[Slots, N(3)],
        meaning: "3D size h, w, l, metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| t.size_3d).put_le(o),
    },
    ArraySpec {
        name: "size_3d_residual",
        dtype: Dtype::F32,
        shape: &[Slots, N(3)],
        meaning: "3D size minus the class mean size (h, w, l)",
        dense: false,
        fill: |f, o| f.slots(|t, _| t.size_3d_residual).put_le(o),
    },
    ArraySpec {
        name: "heading_bin",
        dtype: Dtype::I64,
        shape: &[Slots],
        meaning: "alpha's bin of 12 (bin k centred on k pi/6)",
        dense: false,
        fill: |f, o| f.slot_ints(|t| t.heading_bin as i64).put_le(o),
    },
    ArraySpec {
        name: "heading_res",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "alpha minus its bin centre, radians",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.heading_res]).put_le(o),
    },
    ArraySpec {
        name: "rotation_y",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "rotation_y of the label, radians",
        dense: false,
        fill: |f, o| f.slots(|_, l| [l.ry]).put_le(o),
    },
    ArraySpec {
        name: "alpha",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "alpha of the label, radians",
        dense: false,
        fill: |f, o| f.slots(|_, l| [l.alpha]).put_le(o),
    },
    ArraySpec {
        name: "dz_max",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "(l |sin ry| + w |cos ry|) / 2, metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.dz_max]).put_le(o),
    },
    ArraySpec {
        name: "tan_beta",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "(v_bottom - c_v) / f_v of the projected bottom centre",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.tan_beta]).put_le(o),
    },
    ArraySpec {
        name: "box_h",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "height of the 2D ground-truth box, image pixels (the h of Eq. 1)",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.box_h]).put_le(o),
    },
    ArraySpec {
        name: "depth_eq1",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by the paper's Eq. 1 (full), metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_eq1]).put_le(o),
    },
    ArraySpec {
        name: "depth_v1",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by Eq. 3 (v1), metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_v1]).put_le(o),
    },
    ArraySpec {
        name: "depth_v2",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by Eq. 2 (v2, f_v H / h), metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_v2]).put_le(o),
    },
    ArraySpec {
        name: "depth_exact",
        dtype: Dtype::F32,
        shape: &[Slots],
        meaning: "geometric depth by the exact case-aware solution, metres",
        dense: false,
        fill: |f, o| f.slots(|t, _| [t.geometry.depth_exact]).put_le(o),
    },
    ArraySpec {
        name: "geo_case",
        dtype: Dtype::U8,
        shape: &[Slots],
        meaning: "0 top below camera, 1 top above camera, 2 bottom above camera",
        dense: false,
        fill: |f, o| f.slot_ints(|t| t.geometry.case.code()).put_le(o),
    },
    ArraySpec {
        name: "calib",
        dtype: Dtype::F32,
        shape: &[N(3), N(4)],
        meaning: "P2 of the frame (original image pixels)",
        dense: false,
        fill: |f, o| {
            let p2 = f.calib.p[2].expect("usable frames have P2");
            p2.map(|v| v as f32).put_le(o)
        },
    },
    ArraySpec {
        name: "affine",
        dtype: Dtype::F32,
        shape: &[N(2), N(3)],
        meaning: "image pixel to network input pixel: [[s, 0, tx], [0, s, ty]]",
        dense: false,
        fill: |f, o| {
            let m: Vec<f32> = f
                .affine
                .matrix()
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
        dense: false,
        fill: |f, o| [f.size.0 as i64, f.size.1 as i64].put_le(o),
    },
    ArraySpec {
        name: "num_objects",
        dtype: Dtype::I64,
        shape: &[],
        meaning: "slots used",
        dense: false,
        fill: |f, o| [f.kept.len() as i64].put_le(o),
    },
    ArraySpec {
        name: "depth_map",
        dtype: Dtype::F32,
        shape: &[OutH, OutW],
        meaning: "Eq. 1 depth of the object owning each cell, 0 where none",
        dense: true,
        fill: |f, o| f.maps().depth.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "dz_map",
        dtype: Dtype::F32,
        shape: &[OutH, OutW],
        meaning: "dz_max of the object owning each cell, 0 where none",
        dense: true,
        fill: |f, o| f.maps().dz_max.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "xyz_map",
        dtype: Dtype::F32,
        shape: &[N(3), OutH, OutW],
        meaning: "cell centre back-projected at depth_map: x, y, z in metres",
        dense: true,
        fill: |f, o| f.maps().xyz.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "object_map",
        dtype: Dtype::I16,
        shape: &[OutH, OutW],
        meaning: "slot + 1 of the object owning each cell (nearest wins), 0 where none",
        dense: true,
        fill: |f, o| f.maps().object.put_le_sparse(o, f.out_w()),
    },
    ArraySpec {
        name: "map_mask",
        dtype: Dtype::U8,
        shape: &[OutH, OutW],
        meaning: "1 where a cell is covered by an object",
        dense: true,
        fill: |f, o| f.maps().mask.put_le_sparse(o, f.out_w()),
    },
];

/// The arrays of a run: all, or all but the dense maps.
pub fn array_specs(maps: bool) -> impl Iterator<Item = &'static ArraySpec> {
    ARRAYS.iter().filter(move |s| maps || !s.dense)
}

/// Encodes one frame and fills its slab of every array in `specs`
/// (`slabs[i]` belongs to `specs[i]`); returns its encoded objects.
pub fn encode_into(
    labels: &LabelFile,
    calib: &Calib,
    size: (u32, u32),
    cfg: &TargetConfig,
    cam: &Camera,
    specs: &[&ArraySpec],
    slabs: &mut [&mut [u8]],
) -> Vec<ObjectTarget> {
    let objects: Vec<_> = labels.objects().collect();
    let targets = encode_frame(&objects, cam, calib, size, cfg);
    let with_maps = specs.iter().any(|s| s.dense);
    let arrays = FrameArrays {
        kept: targets
            .iter()
            .zip(&objects)
            .filter(|(t, _)| t.slot.is_some())
            .map(|(t, (_, l))| (t, *l))
            .collect(),
        heat: heatmaps(&targets, &objects, cfg),
        maps: with_maps.then(|| dense_maps(&targets, cam, size, cfg)),
        calib,
        size,
        affine: AffineResize::new(size, cfg.input),
        cfg,
    };
    for (spec, slab) in specs.iter().zip(slabs.iter_mut()) {
        (spec.fill)(&arrays, slab);
    }
    drop(arrays);
    targets
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every array is declared once; names are unique and the dense maps
    /// come last, so a run without --maps writes a prefix of the table.
    #[test]
    fn the_array_table_has_unique_names_and_maps_last() {
        let names: Vec<&str> = ARRAYS.iter().map(|a| a.name).collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
        let first_dense = ARRAYS.iter().position(|a| a.dense).unwrap();
        assert!(ARRAYS[first_dense..].iter().all(|a| a.dense));
        assert_eq!(array_specs(false).count(), first_dense);
        assert_eq!(array_specs(true).count(), ARRAYS.len());
    }
}
