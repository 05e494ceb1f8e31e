//! `kitti-prep targets`: heatmaps, per-object regression targets and the
//! paper's geometric depth maps, as `.npy` arrays plus an object table.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde::Serialize;

use super::frame::{load_frame, LoadedFrame};
use super::Outcome;
use crate::cli::{ClipArg, ImageSizeArgs};
use crate::geometry::projection::{Camera, Divisor};
use crate::io::write_atomic;
use crate::kitti::{Dataset, ObjectClass};
use crate::targets::encode::{
    dense_maps, draw_gaussian, encode_frame, heatmap_channel, AffineResize, BoxSource, CenterMode,
    MeanSizes, ObjectTarget, TargetConfig,
};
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

    /// Heatmap channels in order (channel i = class i).
    #[arg(long, value_delimiter = ',', default_value = "Pedestrian,Car,Cyclist", value_parser = parse_class)]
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
pub enum CenterArg {
    #[value(name = "3d")]
    ThreeD,
    #[value(name = "2d")]
    TwoD,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
pub enum BoxesArg {
    Projected,
    Annotated,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
pub enum MeanSizeArg {
    Monodle,
    Gupnet,
}

fn parse_class(s: &str) -> Result<ObjectClass, String> {
    ObjectClass::from_name(s.trim()).ok_or_else(|| format!("'{s}' is not a KITTI class"))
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

/// One array of the output: its name, element type, shape after the frame
/// axis, and what it holds (written into the manifest).
pub struct ArraySpec {
    pub name: &'static str,
    pub dtype: Dtype,
    pub frame_shape: Vec<usize>,
    pub meaning: &'static str,
}

fn array_specs(cfg: &TargetConfig, maps: bool) -> Vec<ArraySpec> {
    let (w, h) = cfg.output_size();
    let m = cfg.max_objects;
    let c = cfg.classes.len();
    let a = |name, dtype, frame_shape: Vec<usize>, meaning| ArraySpec {
        name,
        dtype,
        frame_shape,
        meaning,
    };
    let mut v = vec![
        a(
            "heatmap",
            Dtype::F32,
            vec![c, h, w],
            "class heatmaps at output resolution, Gaussian peaks of 1 at the heatmap centres",
        ),
        a(
            "indices",
            Dtype::I64,
            vec![m],
            "heatmap cell of each slot: row * W_out + col",
        ),
        a(
            "mask",
            Dtype::U8,
            vec![m],
            "1 where the slot holds an object",
        ),
        a(
            "cls_ids",
            Dtype::I64,
            vec![m],
            "class id (heatmap channel) of each slot",
        ),
        a(
            "offset_2d",
            Dtype::F32,
            vec![m, 2],
            "2D box centre minus the heatmap cell, output cells (x, y)",
        ),
        a(
            "size_2d",
            Dtype::F32,
            vec![m, 2],
            "2D box width and height, output cells",
        ),
        a(
            "box_2d",
            Dtype::F32,
            vec![m, 4],
            "2D ground-truth box x1, y1, x2, y2, output cells",
        ),
        a(
            "offset_3d",
            Dtype::F32,
            vec![m, 2],
            "projected 3D centre minus the heatmap cell, output cells (x, y)",
        ),
        a(
            "depth",
            Dtype::F32,
            vec![m],
            "labelled depth z of the bottom centre, metres",
        ),
        a("size_3d", Dtype::F32, vec![m, 3], "3D size h, w, l, metres"),
        a(
            "size_3d_residual",
            Dtype::F32,
            vec![m, 3],
            "3D size minus the class mean size (h, w, l)",
        ),
        a(
            "heading_bin",
            Dtype::I64,
            vec![m],
            "alpha's bin of 12 (bin k centred on k pi/6)",
        ),
        a(
            "heading_res",
            Dtype::F32,
            vec![m],
            "alpha minus its bin centre, radians",
        ),
        a(
            "rotation_y",
            Dtype::F32,
            vec![m],
            "rotation_y of the label, radians",
        ),
        a("alpha", Dtype::F32, vec![m], "alpha of the label, radians"),
        a(
            "dz_max",
            Dtype::F32,
            vec![m],
            "(l |sin ry| + w |cos ry|) / 2, metres",
        ),
        a(
            "tan_beta",
            Dtype::F32,
            vec![m],
            "(v_bottom - c_v) / f_v of the projected bottom centre",
        ),
        a(
            "box_h",
            Dtype::F32,
            vec![m],
            "height of the 2D ground-truth box, image pixels (the h of Eq. 1)",
        ),
        a(
            "depth_eq1",
            Dtype::F32,
            vec![m],
            "geometric depth by the paper's Eq. 1 (full), metres",
        ),
        a(
            "depth_v1",
            Dtype::F32,
            vec![m],
            "geometric depth by Eq. 3 (v1), metres",
        ),
        a(
            "depth_v2",
            Dtype::F32,
            vec![m],
            "geometric depth by Eq. 2 (v2, f_v H / h), metres",
        ),
        a(
            "depth_exact",
            Dtype::F32,
            vec![m],
            "geometric depth by the exact case-aware solution, metres",
        ),
        a(
            "geo_case",
            Dtype::U8,
            vec![m],
            "0 top below camera, 1 top above camera, 2 bottom above camera",
        ),
        a(
            "calib",
            Dtype::F32,
            vec![3, 4],
            "P2 of the frame (original image pixels)",
        ),
        a(
            "affine",
            Dtype::F32,
            vec![2, 3],
            "image pixel to network input pixel: [[s, 0, tx], [0, s, ty]]",
        ),
        a(
            "image_size",
            Dtype::I64,
            vec![2],
            "original image width, height",
        ),
        a("num_objects", Dtype::I64, vec![], "slots used"),
    ];
    if maps {
        v.extend([
            a(
                "depth_map",
                Dtype::F32,
                vec![h, w],
                "Eq. 1 depth of the object owning each cell, 0 where none",
            ),
            a(
                "dz_map",
                Dtype::F32,
                vec![h, w],
                "dz_max of the object owning each cell, 0 where none",
            ),
            a(
                "xyz_map",
                Dtype::F32,
                vec![3, h, w],
                "cell centre back-projected at depth_map: x, y, z in metres",
            ),
            a(
                "object_map",
                Dtype::I16,
                vec![h, w],
                "slot + 1 of the object owning each cell (nearest wins), 0 where none",
            ),
            a(
                "map_mask",
                Dtype::U8,
                vec![h, w],
                "1 where a cell is covered by an object",
            ),
        ]);
    }
    v
}

fn case_code(t: &ObjectTarget) -> u8 {
    use crate::geometry::depth::GeometricCase::*;
    match t.geometry.case {
        TopBelowCamera => 0,
        TopAboveCamera => 1,
        BottomAboveCamera => 2,
    }
}

/// Fills one frame's slabs (in `array_specs` order) and returns its
/// encoded objects.
fn encode_into(
    frame: &LoadedFrame,
    cfg: &TargetConfig,
    cam: &Camera,
    maps: bool,
    slabs: &mut [&mut [u8]],
) -> Vec<ObjectTarget> {
    let labels = frame.labels.as_ref().expect("frames with labels only");
    let calib = frame.calib.as_ref().expect("frames with calibs only");
    let (size, _) = frame.size.expect("frames with sizes only");
    let objects: Vec<_> = labels.objects().collect();
    let targets = encode_frame(&objects, cam, calib, size, cfg);
    let (w, h) = cfg.output_size();
    let m = cfg.max_objects;
    let mut heat = vec![0f32; cfg.classes.len() * w * h];
    for (t, (_, label)) in targets.iter().zip(&objects) {
        if let Some(ch) = heatmap_channel(t, label.class, cfg) {
            draw_gaussian(
                &mut heat[ch * w * h..(ch + 1) * w * h],
                w,
                h,
                t.cell.0 as usize,
                t.cell.1 as usize,
                t.radius,
            );
        }
    }
    let kept: Vec<(&ObjectTarget, f64, f64)> = targets
        .iter()
        .zip(&objects)
        .filter(|(t, _)| t.slot.is_some())
        .map(|(t, (_, l))| (t, l.ry, l.alpha))
        .collect();
    let per = |n: usize, get: &dyn Fn(&ObjectTarget, f64, f64) -> Vec<f64>| -> Vec<f32> {
        let mut v = vec![0f32; m * n];
        for (t, ry, alpha) in &kept {
            let s = t.slot.unwrap();
            for (k, x) in get(t, *ry, *alpha).into_iter().enumerate() {
                v[s * n + k] = x as f32;
            }
        }
        v
    };
    let ints = |get: &dyn Fn(&ObjectTarget) -> i64| -> Vec<i64> {
        let mut v = vec![0i64; m];
        for (t, _, _) in &kept {
            v[t.slot.unwrap()] = get(t);
        }
        v
    };
    let mut mask = vec![0u8; m];
    let mut cases = vec![0u8; m];
    for (t, _, _) in &kept {
        mask[t.slot.unwrap()] = 1;
        cases[t.slot.unwrap()] = case_code(t);
    }
    let affine = AffineResize::new(size, cfg.input);
    let s = cfg.stride as f64;
    let p2: Vec<f32> = calib.p[2].unwrap().iter().map(|v| *v as f32).collect();
    let aff: Vec<f32> = affine
        .matrix()
        .iter()
        .flatten()
        .map(|v| *v as f32)
        .collect();
    let mut i = 0;
    let mut put = |data: &dyn Fn(&mut [u8])| {
        data(slabs[i]);
        i += 1;
    };
    put(&|o| heat.put_le_sparse(o, w));
    put(&|o| ints(&|t| t.index).put_le(o));
    put(&|o| mask.put_le(o));
    put(&|o| ints(&|t| t.class_id.unwrap() as i64).put_le(o));
    put(&|o| per(2, &|t, _, _| vec![t.offset_2d.0, t.offset_2d.1]).put_le(o));
    put(&|o| per(2, &|t, _, _| vec![t.size_2d.0, t.size_2d.1]).put_le(o));
    put(&|o| {
        per(4, &|t, _, _| {
            let (x1, y1) = affine.apply(t.box_2d.x1, t.box_2d.y1);
            let (x2, y2) = affine.apply(t.box_2d.x2, t.box_2d.y2);
            vec![x1 / s, y1 / s, x2 / s, y2 / s]
        })
        .put_le(o)
    });
    put(&|o| per(2, &|t, _, _| vec![t.offset_3d.0, t.offset_3d.1]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.depth]).put_le(o));
    put(&|o| per(3, &|t, _, _| t.size_3d.to_vec()).put_le(o));
    put(&|o| per(3, &|t, _, _| t.size_3d_residual.to_vec()).put_le(o));
    put(&|o| ints(&|t| t.heading_bin as i64).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.heading_res]).put_le(o));
    put(&|o| per(1, &|_, ry, _| vec![ry]).put_le(o));
    put(&|o| per(1, &|_, _, a| vec![a]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.dz_max]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.tan_beta]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.box_h]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.depth_eq1]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.depth_v1]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.depth_v2]).put_le(o));
    put(&|o| per(1, &|t, _, _| vec![t.geometry.depth_exact]).put_le(o));
    put(&|o| cases.put_le(o));
    put(&|o| p2.put_le(o));
    put(&|o| aff.put_le(o));
    put(&|o| [size.0 as i64, size.1 as i64].put_le(o));
    put(&|o| [kept.len() as i64].put_le(o));
    if maps {
        let dm = dense_maps(&targets, cam, size, cfg);
        put(&|o| dm.depth.put_le_sparse(o, w));
        put(&|o| dm.dz_max.put_le_sparse(o, w));
        put(&|o| dm.xyz.put_le_sparse(o, w));
        put(&|o| dm.object.put_le_sparse(o, w));
        put(&|o| dm.mask.put_le_sparse(o, w));
    }
    targets
}

/// The manifest's record of one array.
#[derive(Debug, Serialize)]
struct ArrayRecord {
    name: &'static str,
    file: String,
    dtype: &'static str,
    shape: Vec<usize>,
    meaning: &'static str,
}

#[derive(Debug, Serialize)]
struct FailedFrame {
    frame: String,
    problems: Vec<String>,
}

#[derive(Debug, Serialize)]
struct Manifest<'a> {
    schema: &'static str,
    tool: &'static str,
    version: &'static str,
    root: &'a Path,
    split: &'a str,
    options: serde_json::Value,
    output_size: [usize; 2],
    classes: Vec<&'static str>,
    frames: Vec<&'a str>,
    failed_frames: Vec<FailedFrame>,
    arrays: Vec<ArrayRecord>,
    objects_csv: &'static str,
    objects_parquet: &'static str,
    skipped: std::collections::BTreeMap<&'static str, usize>,
}

/// The encoder configuration of a `targets` run; `Err` for flags that
/// contradict each other. `kitti-prep show` uses it with the defaults.
pub fn target_config(args: &TargetsArgs) -> Result<TargetConfig, String> {
    if args.stride == 0
        || args.resolution.0 % args.stride != 0
        || args.resolution.1 % args.stride != 0
    {
        return Err(format!(
            "--resolution {}x{} is not a multiple of --stride {}",
            args.resolution.0, args.resolution.1, args.stride
        ));
    }
    if args.classes.is_empty() {
        return Err("--classes is empty".into());
    }
    let car = args.classes.iter().position(|c| *c == ObjectClass::Car);
    let merged = match (args.merge_classes, car) {
        (false, _) => vec![],
        (true, Some(ch)) => vec![(ObjectClass::Van, ch), (ObjectClass::Truck, ch)],
        (true, None) => return Err("--merge-classes needs Car among --classes".into()),
    };
    Ok(TargetConfig {
        input: args.resolution,
        stride: args.stride,
        classes: args.classes.clone(),
        merged,
        center: match args.center {
            CenterArg::ThreeD => CenterMode::Projected3d,
            CenterArg::TwoD => CenterMode::Box2d,
        },
        boxes: match args.boxes {
            BoxesArg::Projected => BoxSource::Projected,
            BoxesArg::Annotated => BoxSource::Annotated,
        },
        max_objects: args.max_objects,
        depth_range: args.depth_range,
        mean_sizes: match args.mean_size {
            MeanSizeArg::Monodle => MeanSizes::Monodle,
            MeanSizeArg::Gupnet => MeanSizes::Gupnet,
        },
        skip_unknown_difficulty: !args.keep_unknown_difficulty,
        clip: args.clip.into(),
        near: args.near,
    })
}

pub fn run(args: &TargetsArgs) -> Result<Outcome, String> {
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(Some(&args.split))?;
    let sizes = args.sizes.load()?;
    let cfg = target_config(args)?;
    let out_dir = args.out.join(&split.name);
    std::fs::create_dir_all(&out_dir)
        .map_err(|e| format!("{}: cannot create: {e}", out_dir.display()))?;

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
                eprintln!("{e}");
            }
            failed.push(FailedFrame {
                frame: f.id.clone(),
                problems: errors,
            });
        } else {
            frames.push(f);
        }
    }

    let specs = array_specs(&cfg, args.maps);
    let n = frames.len();
    let mut writers = Vec::with_capacity(specs.len());
    for s in &specs {
        let mut shape = vec![n];
        shape.extend(&s.frame_shape);
        let path = out_dir.join(format!("{}.npy", s.name));
        writers.push(
            NpyWriter::create(&path, s.dtype, &shape)
                .map_err(|e| format!("{}: {e}", path.display()))?,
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
                encode_into(frame, &cfg, &cam, args.maps, &mut slabs)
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
        w.finish().map_err(|e| format!("{}: {e}", path.display()))?;
    }

    let csv_bytes = objects_csv(&frames, &encoded).map_err(|e| e.to_string())?;
    let csv_path = out_dir.join("objects.csv");
    write_atomic(&csv_path, &csv_bytes).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    write_objects_parquet(&csv_bytes, &out_dir.join("objects.parquet"))?;

    let mut skipped = std::collections::BTreeMap::new();
    for t in encoded.iter().flatten() {
        *skipped
            .entry(t.skip.map(|s| s.as_str()).unwrap_or("kept"))
            .or_insert(0) += 1;
    }
    let manifest = Manifest {
        schema: "kitti-prep/targets/1",
        tool: "kitti-prep",
        version: env!("CARGO_PKG_VERSION"),
        root: &args.root,
        split: &split.name,
        options: serde_json::json!({
            "resolution": [args.resolution.0, args.resolution.1],
            "stride": args.stride,
            "classes": args.classes.iter().map(|c| c.name()).collect::<Vec<_>>(),
            "center": args.center,
            "boxes": args.boxes,
            "max_objects": args.max_objects,
            "depth_range": [args.depth_range.0, args.depth_range.1],
            "mean_size": args.mean_size,
            "merge_classes": args.merge_classes,
            "keep_unknown_difficulty": args.keep_unknown_difficulty,
            "maps": args.maps,
            "clip": format!("{:?}", args.clip).to_lowercase(),
            "near": args.near,
            "projection": "homogeneous",
            "image_size": args.sizes.image_size.map(|s| [s.0, s.1]),
            "image_sizes": args.sizes.image_sizes,
            "cell_rounding": "floor",
            "difficulty_height": "y2 - y1 + 1",
        }),
        output_size: {
            let (w, h) = cfg.output_size();
            [w, h]
        },
        classes: args.classes.iter().map(|c| c.name()).collect(),
        frames: frames.iter().map(|f| f.id.as_str()).collect(),
        failed_frames: failed,
        arrays: specs
            .iter()
            .map(|s| {
                let mut shape = vec![n];
                shape.extend(&s.frame_shape);
                ArrayRecord {
                    name: s.name,
                    file: format!("{}.npy", s.name),
                    dtype: s.dtype.name(),
                    shape,
                    meaning: s.meaning,
                }
            })
            .collect(),
        objects_csv: "objects.csv",
        objects_parquet: "objects.parquet",
        skipped,
    };
    let json = serde_json::to_vec_pretty(&manifest).map_err(|e| e.to_string())?;
    write_atomic(&out_dir.join("manifest.json"), &json).map_err(|e| e.to_string())?;
    let kept = manifest.skipped.get("kept").copied().unwrap_or(0);
    eprintln!(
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
fn write_objects_parquet(csv_bytes: &[u8], path: &Path) -> Result<(), String> {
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
        .map_err(|e| format!("objects table: {e}"))?;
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
                t.difficulty.as_str().into(),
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
