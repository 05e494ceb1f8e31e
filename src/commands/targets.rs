//! `kitti-prep targets`: heatmaps, per-object regression targets and the
//! paper's geometric depth maps, as `.npy` arrays plus an object table.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use rayon::prelude::*;

use anyhow::Context as _;

use super::args::{ClipArg, ImageSizeArgs};
use super::frame::{load_frame, LoadedFrame};
use super::Outcome;
use crate::errln;
use crate::geometry::projection::{Camera, Divisor};
use crate::io::write_atomic;
use crate::kitti::difficulty::difficulty_name;
use crate::kitti::{Dataset, Label, ObjectClass};
use crate::targets::encode::{
    dense_maps, encode_frame, heatmaps, AffineResize, BoxSource, CenterMode, DenseMaps, MeanSizes,
    ObjectTarget, TargetConfig,
};
use crate::targets::manifest::{self, ArrayRecord, FailedFrame, Manifest, TargetOptions};
use crate::targets::npy::{Dtype, NpyWriter, PutLe};

/// Build CenterNet/MonoDLE-style training targets with the paper's changes
/// (projected 3D centres, projected 2D boxes) and geometric depth.
///
/// Writes DIR/SPLIT/manifest.json, one .npy file per array (frame index as
/// leading axis) and objects.csv with one row per label line. Frames that
/// cannot be read are reported and left out; the others are written.
#[derive(Debug, Clone, Args)]
pub struct TargetsArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Split: a name (reads ImageSets/NAME.txt) or a file of ids.
    #[arg(long, value_name = "SPLIT")]
    pub split: String,

    /// Output folder; the split's files go to DIR/SPLIT/.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Network input size after MonoDLE's affine resize (isotropic scale by
    /// the width, centred).
    #[arg(long, value_name = "WxH", default_value = "1280x384", value_parser = crate::kitti::dataset::parse_size)]
    pub resolution: (u32, u32),

    /// Output stride of the heatmap.
    #[arg(long, default_value_t = 4)]
    pub stride: u32,

    /// Heatmap channels in order (channel i = class i); case does not
    /// matter.
    #[arg(
        long,
        value_enum,
        ignore_case = true,
        value_delimiter = ',',
        default_value = "Pedestrian,Car,Cyclist"
    )]
    pub classes: Vec<ObjectClass>,

    /// Heatmap centre: the projected 3D centre or the 2D box centre.
    #[arg(long, value_enum, default_value_t = CenterArg::ThreeD)]
    pub center: CenterArg,

    /// 2D ground truth: the projected 3D box (as fix-boxes writes it) or the
    /// annotated box.
    #[arg(long, value_enum, default_value_t = BoxesArg::Projected)]
    pub boxes: BoxesArg,

    /// Regression slots per frame.
    #[arg(long, default_value_t = 50)]
    pub max_objects: usize,

    /// Keep objects with MIN <= z <= MAX (metres).
    #[arg(long, value_name = "MIN,MAX", default_value = "2,65", value_parser = parse_range)]
    pub depth_range: (f64, f64),

    /// Class mean sizes for the 3D size residuals.
    #[arg(long, value_enum, default_value_t = MeanSizeArg::Monodle)]
    pub mean_size: MeanSizeArg,

    /// Also draw Van and Truck on the Car channel (heatmap only, no slot).
    #[arg(long)]
    pub merge_classes: bool,

    /// Keep objects of unknown difficulty (MonoDLE skips them).
    #[arg(long)]
    pub keep_unknown_difficulty: bool,

    /// Also write the dense maps: Eq. 1 depth, dz_max, back-projected
    /// [x, y, z] and the owning object per output cell.
    #[arg(long)]
    pub maps: bool,

    /// How projected boxes are fitted into the image.
    #[arg(long, value_enum, default_value_t = ClipArg::Hull)]
    pub clip: ClipArg,

    /// Near plane in metres for boxes crossing the camera plane.
    #[arg(long, value_name = "METRES", default_value_t = crate::geometry::projection::DEFAULT_NEAR_PLANE)]
    pub near: f64,

    /// Frames encoded per memory-mapped slab (bounds the writer's memory).
    #[arg(long, default_value_t = 64, hide = true)]
    pub batch: usize,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CenterArg {
    #[value(name = "3d")]
    ThreeD,
    #[value(name = "2d")]
    TwoD,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BoxesArg {
    Projected,
    Annotated,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MeanSizeArg {
    Monodle,
    Gupnet,
}

impl From<CenterArg> for CenterMode {
    fn from(c: CenterArg) -> Self {
        match c {
            CenterArg::ThreeD => CenterMode::Projected3d,
            CenterArg::TwoD => CenterMode::Box2d,
        }
    }
}

impl From<BoxesArg> for BoxSource {
    fn from(b: BoxesArg) -> Self {
        match b {
            BoxesArg::Projected => BoxSource::Projected,
            BoxesArg::Annotated => BoxSource::Annotated,
        }
    }
}

impl From<MeanSizeArg> for MeanSizes {
    fn from(m: MeanSizeArg) -> Self {
        match m {
            MeanSizeArg::Monodle => MeanSizes::Monodle,
            MeanSizeArg::Gupnet => MeanSizes::Gupnet,
        }
    }
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("'{s}' is not MIN,MAX"))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': MIN is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': MAX is not a number"))?;
    if a > b {
        return Err(format!("'{s}': MIN is above MAX"));
    }
    Ok((a, b))
}

/// The encoder configuration of a `targets` run, checked once; `Err` for
/// flags that contradict each other.
impl TryFrom<&TargetsArgs> for TargetConfig {
    type Error = anyhow::Error;

    fn try_from(args: &TargetsArgs) -> anyhow::Result<TargetConfig> {
        if args.stride == 0
            || args.resolution.0 % args.stride != 0
            || args.resolution.1 % args.stride != 0
        {
            anyhow::bail!(
                "--resolution {}x{} is not a multiple of --stride {}",
                args.resolution.0,
                args.resolution.1,
                args.stride
            );
        }
        if args.classes.is_empty() {
            anyhow::bail!("--classes is empty");
        }
        let car = args.classes.iter().position(|c| *c == ObjectClass::Car);
        let merged = match (args.merge_classes, car) {
            (false, _) => vec![],
            (true, Some(ch)) => vec![(ObjectClass::Van, ch), (ObjectClass::Truck, ch)],
            (true, None) => anyhow::bail!("--merge-classes needs Car among --classes"),
        };
        Ok(TargetConfig {
            input: args.resolution,
            stride: args.stride,
            classes: args.classes.clone(),
            merged,
            center: args.center.into(),
            boxes: args.boxes.into(),
            max_objects: args.max_objects,
            depth_range: args.depth_range,
            mean_sizes: args.mean_size.into(),
            skip_unknown_difficulty: !args.keep_unknown_difficulty,
            clip: args.clip.into(),
            near: args.near,
        })
    }
}

/// One frame's targets, as every array row reads them.
struct FrameArrays<'a> {
    /// The objects with a slot, with their labels.
    kept: Vec<(&'a ObjectTarget, &'a Label)>,
    heat: Vec<f32>,
    maps: Option<DenseMaps>,
    calib: &'a crate::kitti::Calib,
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
enum Dim {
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
struct ArraySpec {
    name: &'static str,
    dtype: Dtype,
    shape: &'static [Dim],
    meaning: &'static str,
    /// Only with `--maps`.
    dense: bool,
    fill: fn(&FrameArrays, &mut [u8]),
}

impl ArraySpec {
    fn frame_shape(&self, cfg: &TargetConfig) -> Vec<usize> {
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
const ARRAYS: &[ArraySpec] = &[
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
fn array_specs(maps: bool) -> impl Iterator<Item = &'static ArraySpec> {
    ARRAYS.iter().filter(move |s| maps || !s.dense)
}

/// Encodes one frame and fills its slab of every array in `specs`
/// (`slabs[i]` belongs to `specs[i]`); returns its encoded objects.
fn encode_into(
    frame: &LoadedFrame,
    cfg: &TargetConfig,
    cam: &Camera,
    specs: &[&ArraySpec],
    slabs: &mut [&mut [u8]],
) -> Vec<ObjectTarget> {
    let parts = frame.parts().expect("usable frames only");
    let objects: Vec<_> = parts.labels.objects().collect();
    let targets = encode_frame(&objects, cam, parts.calib, parts.size, cfg);
    let with_maps = specs.iter().any(|s| s.dense);
    let arrays = FrameArrays {
        kept: targets
            .iter()
            .zip(&objects)
            .filter(|(t, _)| t.slot.is_some())
            .map(|(t, (_, l))| (t, *l))
            .collect(),
        heat: heatmaps(&targets, &objects, cfg),
        maps: with_maps.then(|| dense_maps(&targets, cam, parts.size, cfg)),
        calib: parts.calib,
        size: parts.size,
        affine: AffineResize::new(parts.size, cfg.input),
        cfg,
    };
    for (spec, slab) in specs.iter().zip(slabs.iter_mut()) {
        (spec.fill)(&arrays, slab);
    }
    drop(arrays);
    targets
}

pub fn run(args: &TargetsArgs) -> anyhow::Result<Outcome> {
    let cfg = TargetConfig::try_from(args)?;
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(Some(&args.split))?;
    let sizes = args.sizes.load()?;
    let out_dir = args.out.join(&split.name);
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("{}: cannot create", out_dir.display()))?;

    // Pass 1: read every frame (small), so the arrays can be sized to the
    // frames that can be encoded.
    let loaded: Vec<LoadedFrame> = split
        .ids
        .par_iter()
        .map(|id| load_frame(&ds, id, &sizes))
        .collect();
    let mut failed = Vec::new();
    let mut frames = Vec::new();
    for f in loaded {
        if let Err(problems) = f.parts() {
            let errors: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
            for e in &errors {
                errln!("{e}");
            }
            failed.push(FailedFrame {
                frame: f.id.clone(),
                problems: errors,
            });
        } else {
            frames.push(f);
        }
    }

    let specs: Vec<&ArraySpec> = array_specs(args.maps).collect();
    let n = frames.len();
    let shape_of = |s: &ArraySpec| {
        let mut shape = vec![n];
        shape.extend(s.frame_shape(&cfg));
        shape
    };
    let mut writers = Vec::with_capacity(specs.len());
    for s in &specs {
        let path = out_dir.join(format!("{}.npy", s.name));
        writers.push(
            NpyWriter::create(&path, s.dtype, &shape_of(s))
                .with_context(|| path.display().to_string())?,
        );
    }

    // Pass 2: encode slab by slab straight into the memory maps.
    let progress = indicatif::ProgressBar::new(n as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames {elapsed}")
            .unwrap()
            .progress_chars("=> "),
    );
    progress.set_prefix("targets");
    let mut encoded: Vec<Vec<ObjectTarget>> = Vec::with_capacity(n);
    let batch = args.batch.max(1);
    for start in (0..n).step_by(batch) {
        let end = (start + batch).min(n);
        let mut per_frame: Vec<Vec<&mut [u8]>> = (start..end)
            .map(|_| Vec::with_capacity(specs.len()))
            .collect();
        for w in writers.iter_mut() {
            for (k, slab) in w.slabs(start, end).into_iter().enumerate() {
                per_frame[k].push(slab);
            }
        }
        let chunk: Vec<Vec<ObjectTarget>> = per_frame
            .into_par_iter()
            .zip(&frames[start..end])
            .map(|(mut slabs, frame)| {
                let cam = frame
                    .calib
                    .as_ref()
                    .unwrap()
                    .camera(Divisor::Homogeneous)
                    .unwrap();
                encode_into(frame, &cfg, &cam, &specs, &mut slabs)
            })
            .collect();
        encoded.extend(chunk);
        for w in writers.iter_mut() {
            w.release(start, end);
        }
        progress.set_position(end as u64);
    }
    progress.finish_and_clear();
    for w in writers {
        let path = w.path.clone();
        w.finish().with_context(|| path.display().to_string())?;
    }

    let csv_path = out_dir.join("objects.csv");
    let csv_bytes =
        objects_csv(&frames, &encoded).with_context(|| csv_path.display().to_string())?;
    write_atomic(&csv_path, &csv_bytes).with_context(|| csv_path.display().to_string())?;
    write_objects_parquet(&csv_bytes, &out_dir.join("objects.parquet"))?;

    let mut skipped = std::collections::BTreeMap::new();
    for t in encoded.iter().flatten() {
        *skipped
            .entry(t.skip.map_or("kept", |s| s.as_str()).to_string())
            .or_insert(0) += 1;
    }
    let (out_w, out_h) = cfg.output_size();
    let class_names: Vec<String> = cfg.classes.iter().map(|c| c.name().to_string()).collect();
    let manifest = Manifest {
        schema: manifest::SCHEMA.into(),
        tool: "kitti-prep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        root: args.root.clone(),
        split: split.name.clone(),
        options: TargetOptions {
            boxes: cfg.boxes,
            cell_rounding: "floor".into(),
            center: cfg.center,
            classes: class_names.clone(),
            clip: cfg.clip,
            depth_range: [cfg.depth_range.0, cfg.depth_range.1],
            difficulty_height: "y2 - y1 + 1".into(),
            image_size: args.sizes.image_size.map(|s| [s.0, s.1]),
            image_sizes: args.sizes.image_sizes.clone(),
            keep_unknown_difficulty: !cfg.skip_unknown_difficulty,
            maps: args.maps,
            max_objects: cfg.max_objects,
            mean_size: cfg.mean_sizes,
            merge_classes: !cfg.merged.is_empty(),
            near: cfg.near,
            projection: "homogeneous".into(),
            resolution: [cfg.input.0, cfg.input.1],
            stride: cfg.stride,
        },
        output_size: [out_w, out_h],
        classes: class_names,
        frames: frames.iter().map(|f| f.id.clone()).collect(),
        failed_frames: failed,
        arrays: specs
            .iter()
            .map(|s| ArrayRecord {
                name: s.name.into(),
                file: format!("{}.npy", s.name),
                dtype: s.dtype.name().into(),
                shape: shape_of(s),
                meaning: s.meaning.into(),
            })
            .collect(),
        objects_csv: "objects.csv".into(),
        objects_parquet: "objects.parquet".into(),
        skipped,
    };
    let manifest_path = out_dir.join("manifest.json");
    let json = serde_json::to_vec_pretty(&manifest)?;
    write_atomic(&manifest_path, &json).with_context(|| manifest_path.display().to_string())?;
    let kept = manifest.skipped.get("kept").copied().unwrap_or(0);
    errln!(
        "targets: {} frames ({} failed), {} objects in slots, written to {}",
        n,
        manifest.failed_frames.len(),
        kept,
        out_dir.display()
    );
    Ok(if manifest.failed_frames.is_empty() {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

/// The object table as Parquet: the CSV read back by polars, so both files
/// hold the same rows and columns (ids stay strings, empty fields nulls).
fn write_objects_parquet(csv_bytes: &[u8], path: &Path) -> anyhow::Result<()> {
    use polars::prelude::*;
    let text_columns = [
        "frame",
        "class",
        "skip_reason",
        "difficulty",
        "box_status",
        "geo_case",
    ];
    let schema = Schema::from_iter(text_columns.map(|c| Field::new(c.into(), DataType::String)));
    let df = CsvReadOptions::default()
        .with_has_header(true)
        .with_infer_schema_length(None)
        .with_schema_overwrite(Some(Arc::new(schema)))
        .into_reader_with_file_handle(std::io::Cursor::new(csv_bytes.to_vec()))
        .finish()
        .map_err(|e| anyhow::anyhow!("objects table: {e}"))?;
    crate::stats::render::write_parquet(&df, path)
}

/// Columns of objects.csv, in order.
pub const OBJECT_COLUMNS: [&str; 58] = [
    "frame_index",
    "frame",
    "line",
    "class",
    "class_id",
    "slot",
    "skip_reason",
    "difficulty",
    "truncated",
    "occluded",
    "alpha",
    "x1",
    "y1",
    "x2",
    "y2",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "rotation_y",
    "box_x1",
    "box_y1",
    "box_x2",
    "box_y2",
    "box_status",
    "center_2d_u",
    "center_2d_v",
    "center_3d_u",
    "center_3d_v",
    "cell_col",
    "cell_row",
    "index",
    "radius",
    "offset_2d_x",
    "offset_2d_y",
    "size_2d_w",
    "size_2d_h",
    "offset_3d_x",
    "offset_3d_y",
    "depth",
    "size_3d_res_h",
    "size_3d_res_w",
    "size_3d_res_l",
    "heading_bin",
    "heading_res",
    "dz_max",
    "tan_beta",
    "box_h",
    "depth_eq1",
    "depth_v1",
    "depth_v2",
    "depth_exact",
    "geo_case",
    "image_w",
    "image_h",
    "score",
];

fn objects_csv(
    frames: &[LoadedFrame],
    encoded: &[Vec<ObjectTarget>],
) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(OBJECT_COLUMNS)?;
    let f6 = |v: f64| {
        if v.is_finite() {
            format!("{v:.6}")
        } else {
            String::new()
        }
    };
    for (fi, (frame, targets)) in frames.iter().zip(encoded).enumerate() {
        let objects: Vec<_> = frame.labels.as_ref().unwrap().objects().collect();
        let (size, _) = frame.size.unwrap();
        for (t, (_, l)) in targets.iter().zip(objects) {
            let g = &t.geometry;
            let rec: Vec<String> = vec![
                fi.to_string(),
                frame.id.clone(),
                t.line.to_string(),
                l.class_name.clone(),
                t.class_id
                    .map(|c| c.to_string())
                    .unwrap_or_else(|| "-1".into()),
                t.slot.map(|s| s.to_string()).unwrap_or_else(|| "-1".into()),
                t.skip.map(|s| s.as_str().to_string()).unwrap_or_default(),
                difficulty_name(t.difficulty).into(),
                l.truncated.to_string(),
                l.occluded.to_string(),
                l.alpha.to_string(),
                l.bbox.x1.to_string(),
                l.bbox.y1.to_string(),
                l.bbox.x2.to_string(),
                l.bbox.y2.to_string(),
                l.h.to_string(),
                l.w.to_string(),
                l.l.to_string(),
                l.x.to_string(),
                l.y.to_string(),
                l.z.to_string(),
                l.ry.to_string(),
                f6(t.box_2d.x1),
                f6(t.box_2d.y1),
                f6(t.box_2d.x2),
                f6(t.box_2d.y2),
                t.box_status.into(),
                f6(t.center_2d.0),
                f6(t.center_2d.1),
                f6(t.center_3d.0),
                f6(t.center_3d.1),
                t.cell.0.to_string(),
                t.cell.1.to_string(),
                t.index.to_string(),
                t.radius.to_string(),
                f6(t.offset_2d.0),
                f6(t.offset_2d.1),
                f6(t.size_2d.0),
                f6(t.size_2d.1),
                f6(t.offset_3d.0),
                f6(t.offset_3d.1),
                f6(t.depth),
                f6(t.size_3d_residual[0]),
                f6(t.size_3d_residual[1]),
                f6(t.size_3d_residual[2]),
                t.heading_bin.to_string(),
                f6(t.heading_res),
                f6(g.dz_max),
                f6(g.tan_beta),
                f6(g.box_h),
                f6(g.depth_eq1),
                f6(g.depth_v1),
                f6(g.depth_v2),
                f6(g.depth_exact),
                g.case.as_str().into(),
                size.0.to_string(),
                size.1.to_string(),
                l.score.map(|s| s.to_string()).unwrap_or_default(),
            ];
            w.write_record(&rec)?;
        }
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: TargetsArgs,
    }

    fn parsed(flags: &[&str]) -> TargetsArgs {
        let mut argv = vec!["targets", ".", "--split", "train", "--out", "."];
        argv.extend(flags);
        Cli::try_parse_from(argv).expect("flags parse").args
    }

    /// `show` draws with `TargetConfig::default()`: it must be what
    /// `targets` does without flags.
    #[test]
    fn the_default_config_is_that_of_targets_without_flags() {
        let from_flags = TargetConfig::try_from(&parsed(&[])).unwrap();
        assert_eq!(from_flags, TargetConfig::default());
    }

    #[test]
    fn contradicting_flags_are_refused() {
        let err = |flags: &[&str]| {
            TargetConfig::try_from(&parsed(flags))
                .unwrap_err()
                .to_string()
        };
        assert!(err(&["--resolution", "1282x384"]).contains("not a multiple of --stride 4"));
        assert!(err(&["--classes", "Pedestrian", "--merge-classes"]).contains("needs Car"));
        let merged =
            TargetConfig::try_from(&parsed(&["--merge-classes", "--classes", "car,cyclist"]))
                .unwrap();
        assert_eq!(merged.classes, vec![ObjectClass::Car, ObjectClass::Cyclist]);
        assert_eq!(
            merged.merged,
            vec![(ObjectClass::Van, 0), (ObjectClass::Truck, 0)]
        );
    }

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
