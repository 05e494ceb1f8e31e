//! `kitti-train predict`: runs a checkpoint on a split's images and writes
//! KITTI result files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context as _};
use candle_core::{DType, Device, Tensor};
use clap::Args;
use kitti_prep::eval::object_depths::{to_csv, ObjectDepth};
use kitti_prep::geometry::projection::Divisor;
use kitti_prep::geometry::Camera;
use kitti_prep::io::{check_output, non_empty_dir, OutputKind};
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::{Calib, Dataset, Label, ObjectClass};
use kitti_prep::problem::Severity;
use kitti_prep::targets::encode::{encode_frame, TargetConfig};

use crate::decode::{decode, result_line, FrameMaps};
use crate::image::{read_rgb, warp_normalise, Affine};
use crate::model::{CameraBatch, ModelConfig, Network, Outputs};
use crate::nn::Builder;

/// Lowest heatmap score kept by default (MonoDLE's).
pub const DEFAULT_THRESHOLD: f64 = 0.2;
/// Most detections per frame by default.
pub const DEFAULT_TOP_K: usize = 50;

/// Detect objects with a trained checkpoint and write one KITTI result file
/// per frame (label format with a 16th field, the score).
///
/// Peaks are the cells that are the maximum of their 3x3 neighbourhood;
/// the best --top-k above --threshold become detections. A frame that
/// cannot be read is reported and left out; the others are written (exit
/// status 1 when some failed).
#[derive(Debug, Clone, Args)]
pub struct PredictArgs {
    /// Checkpoint written by `kitti-train fit` (model.safetensors or
    /// checkpoints/epoch_NNNN.safetensors).
    #[arg(long, value_name = "FILE")]
    pub ckpt: PathBuf,

    /// Dataset root: a folder with image_2/ and calib/, or one holding
    /// training/ (and ImageSets/).
    #[arg(long, value_name = "ROOT")]
    pub root: PathBuf,

    /// Split: a name (reads ImageSets/NAME.txt) or a file of ids.
    #[arg(long, value_name = "SPLIT")]
    pub split: String,

    /// Folder for the result files NNNNNN.txt (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Write into an --out folder that already holds files (result files
    /// of the split's frames are replaced, others left as they are).
    #[arg(long)]
    pub force: bool,

    /// Lowest heatmap score kept.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f64,

    /// Most detections per frame.
    #[arg(long, default_value_t = DEFAULT_TOP_K)]
    pub top_k: usize,

    /// Also write the network's raw outputs of every frame into DIR
    /// (created): DIR/NNNNNN.safetensors with the normalised input image
    /// (`input`, [1, 3, H, W]), the frame's `p2` [3, 4] and `affine` [2, 3]
    /// (image pixel to input pixel), and every output map at stride 4 (`heatmap`
    /// logits, `offset_2d`, `size_2d`, `offset_3d`, `size_3d`, `heading`,
    /// `depth`, `log_sigma`, and `geo_depth` with the geometry module), for
    /// debugging and for comparing with another implementation of the
    /// network (`benches/trainer_torch.py`).
    #[arg(long, value_name = "DIR")]
    pub save_maps: Option<PathBuf>,

    /// Run on the first CUDA GPU (needs a build with `--features cuda`).
    #[arg(long)]
    pub cuda: bool,

    /// Also write the network's depth at each ground-truth object's heatmap
    /// cell into FILE (CSV, written once all frames are done): one row per
    /// label object of the network's classes whose cell lies on the output
    /// map, `frame,line,class,z_gt,z_pred`, the cell being that of the
    /// object's projected 3D centre as `kitti-prep targets` places it by
    /// default (pinhole projection with P2, the resize to the input, floor
    /// of the centre in output cells). `kitti-prep depth-eval --pred-depths
    /// FILE` reads it. Needs ROOT's label_2.
    #[arg(long, value_name = "FILE")]
    pub depth_at_gt: Option<PathBuf>,
}

/// The network's depth at the heatmap cell of every label object of
/// `config`'s classes in frame `id` whose cell lies on the `out_w` x
/// `out_h` map (`depth`: the depth channel, row-major).
#[allow(clippy::too_many_arguments)]
fn depths_at_labels(
    ds: &Dataset,
    id: &str,
    calib: &Calib,
    cam: &Camera,
    image: (u32, u32),
    config: &ModelConfig,
    (out_w, out_h): (usize, usize),
    depth: &[f32],
) -> anyhow::Result<Vec<ObjectDepth>> {
    let path = ds.label_path(id);
    let bytes = std::fs::read(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    let file = parse_labels(bytes, ScoreField::Optional);
    if let Some(p) = file.problems.iter().find(|p| p.severity == Severity::Error) {
        bail!("{}", p.clone().in_file(&path, Some(id)));
    }
    let classes: Vec<ObjectClass> = config
        .classes
        .iter()
        .filter_map(|n| ObjectClass::from_name(n))
        .collect();
    let cfg = TargetConfig {
        input: config.input,
        stride: config.stride,
        classes: classes.clone(),
        ..Default::default()
    };
    let labels: Vec<(usize, &Label)> = file.objects().collect();
    let by_line: std::collections::HashMap<usize, &Label> = labels.iter().copied().collect();
    let mut rows: Vec<ObjectDepth> = encode_frame(&labels, cam, calib, image, &cfg)
        .iter()
        .filter_map(|t| {
            let label = by_line[&t.line];
            let class = label.class.filter(|c| classes.contains(c))?;
            let (col, row) = t.cell;
            // A centre at or behind the camera has no cell.
            let on_map = col >= 0 && row >= 0 && (col as usize) < out_w && (row as usize) < out_h;
            (label.z > 0.0 && on_map).then(|| ObjectDepth {
                frame: id.to_string(),
                line: t.line,
                class,
                z_gt: label.z,
                z_pred: depth[row as usize * out_w + col as usize] as f64,
            })
        })
        .collect();
    rows.sort_by_key(|r| r.line);
    Ok(rows)
}

/// Frames written and frames that failed.
pub struct PredictSummary {
    pub written: usize,
    pub failed: usize,
}

/// One frame through the network: its input, the outputs and what decoding
/// needs to map them back to the image.
pub struct FrameForward {
    /// The normalised input, `[1, 3, H, W]`.
    pub input: Tensor,
    /// The frame's P2 (`[3, 4]`) and the affine resize, image pixel to
    /// input pixel (`[2, 3]`), as the network saw them.
    pub p2: Tensor,
    pub affine_matrix: Tensor,
    pub outputs: Outputs,
    affine: Affine,
    calib: Calib,
    camera: kitti_prep::geometry::projection::Camera,
    image_size: (u32, u32),
}

impl FrameForward {
    /// Every output map by name (and the input), as `--save-maps` writes
    /// them.
    pub fn named_maps(&self) -> Vec<(&'static str, &Tensor)> {
        let o = &self.outputs;
        let mut maps = vec![
            ("input", &self.input),
            ("p2", &self.p2),
            ("affine", &self.affine_matrix),
            ("heatmap", &o.heatmap),
            ("offset_2d", &o.offset_2d),
            ("size_2d", &o.size_2d),
            ("offset_3d", &o.offset_3d),
            ("size_3d", &o.size_3d),
            ("heading", &o.heading),
            ("depth", &o.depth),
            ("log_sigma", &o.log_sigma),
        ];
        if let Some(g) = &o.geo_depth {
            maps.push(("geo_depth", g));
        }
        maps
    }
}

/// Reads frame `id` of `ds` (PNG and P2), resizes it to the network's
/// input as the targets do and runs the network with its running
/// batch-norm statistics.
pub fn forward_frame(
    net: &Network,
    ds: &Dataset,
    id: &str,
    device: &Device,
) -> anyhow::Result<FrameForward> {
    let config = &net.config;
    let calib_path = ds.calib_path(id);
    let bytes = std::fs::read(&calib_path)
        .with_context(|| format!("{}: cannot read", calib_path.display()))?;
    let (calib, problems) = parse_calib(&bytes);
    let calib = calib.ok_or_else(|| {
        let why: Vec<String> = problems
            .into_iter()
            .map(|p| p.in_file(&calib_path, Some(id)).to_string())
            .collect();
        anyhow!("no usable P2: {}", why.join("; "))
    })?;
    let p2 = calib.p[2].expect("a parsed calib has P2");
    let camera = calib.camera(Divisor::Homogeneous).expect("P2 present");
    let (w, h, rgb) = read_rgb(&ds.image_path(id))?;
    let affine = Affine::for_sizes((w, h), config.input);
    let pixels = warp_normalise(
        w,
        h,
        &rgb,
        &kitti_prep::targets::encode::ImageTransform::resize((w, h), config.input),
    );
    let (iw, ih) = (config.input.0 as usize, config.input.1 as usize);
    let input = Tensor::from_vec(pixels, (1, 3, ih, iw), device)?;
    let p2f: Vec<f32> = p2.iter().map(|v| *v as f32).collect();
    let aff = vec![
        affine.s as f32,
        0.0,
        affine.tx as f32,
        0.0,
        affine.s as f32,
        affine.ty as f32,
    ];
    let p2_tensor = Tensor::from_vec(p2f.clone(), (3, 4), device)?;
    let affine_matrix = Tensor::from_vec(aff.clone(), (2, 3), device)?;
    let cams = CameraBatch::new(&[p2f], &[aff], device, DType::F32)?;
    let outputs = net.forward(&input, &cams, 1.0, false)?;
    Ok(FrameForward {
        input,
        p2: p2_tensor,
        affine_matrix,
        outputs,
        affine,
        calib,
        camera,
        image_size: (w, h),
    })
}

/// The KITTI result file of one frame's forward pass: the detections
/// decoded from its maps, one line each (what `predict` writes).
pub fn result_text(
    net: &Network,
    frame: &FrameForward,
    top_k: usize,
    threshold: f64,
) -> anyhow::Result<String> {
    let config = &net.config;
    let o = &frame.outputs;
    let v = |t: &Tensor| -> candle_core::Result<Vec<f32>> {
        t.squeeze(0)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1::<f32>())
    };
    let heat = v(&candle_nn::ops::sigmoid(&o.heatmap)?)?;
    let (off2, size2, off3, size3, heading, depth) = (
        v(&o.offset_2d)?,
        v(&o.size_2d)?,
        v(&o.offset_3d)?,
        v(&o.size_3d)?,
        v(&o.heading)?,
        v(&o.depth)?,
    );
    let (_, _, oh, ow) = o.heatmap.dims4()?;
    let maps = FrameMaps {
        width: ow,
        height: oh,
        heatmap: &heat,
        offset_2d: &off2,
        size_2d: &size2,
        offset_3d: &off3,
        size_3d: &size3,
        heading: &heading,
        depth: &depth,
    };
    let dets = decode(
        &maps,
        config.classes.len(),
        &config.mean_sizes,
        config.stride as f64,
        &frame.affine,
        &frame.camera,
        frame.image_size,
        top_k,
        threshold,
    );
    let mut text = String::new();
    for d in &dets {
        text.push_str(&result_line(d, &config.classes[d.class]));
        text.push('\n');
    }
    Ok(text)
}

/// Loads a checkpoint written by `fit` onto `device`: the network with
/// every weight and running statistic.
pub fn load_network(ckpt: &Path, device: &Device) -> anyhow::Result<Network> {
    let (config, tensors) = crate::ckpt::load(ckpt, device)?;
    let builder = Builder::new(0, device, DType::F32);
    let net = Network::new(&builder, config)?;
    builder
        .store
        .borrow()
        .load(&tensors)
        .with_context(|| ckpt.display().to_string())?;
    Ok(net)
}

pub fn run(args: &PredictArgs) -> anyhow::Result<PredictSummary> {
    kitti_prep::limits::at_most("--top-k", args.top_k as u64, kitti_prep::limits::MAX_TOP_K)?;
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(Some(&args.split))?;
    // Every output checked against every input (and against each other)
    // before anything is written.
    let mut inputs: Vec<&Path> = vec![
        args.ckpt.as_path(),
        ds.label_dir.as_path(),
        ds.calib_dir.as_path(),
        ds.image_dir.as_path(),
    ];
    inputs.extend(split.file.as_deref());
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    if non_empty_dir(&args.out) && !args.force {
        bail!(
            "--out {} already holds files (an earlier run?); it is kept (pass --force to write into it)",
            args.out.display()
        );
    }
    inputs.push(args.out.as_path());
    if let Some(dir) = &args.save_maps {
        check_output("--save-maps", dir, OutputKind::Dir, &inputs)?;
    }
    inputs.extend(args.save_maps.as_deref());
    if let Some(file) = &args.depth_at_gt {
        check_output("--depth-at-gt", file, OutputKind::File, &inputs)?;
    }
    let device = crate::device::device(args.cuda)?;
    let net = load_network(&args.ckpt, &device)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    if let Some(dir) = &args.save_maps {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let started = Instant::now();
    let (mut written, mut failed, mut detections) = (0, 0, 0);
    let mut depth_rows: Vec<ObjectDepth> = Vec::new();
    let progress = indicatif::ProgressBar::new(split.ids.len() as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} frames {elapsed}")
            .unwrap()
            .progress_chars("=> "),
    );
    progress.set_prefix("predict");
    for id in &split.ids {
        progress.inc(1);
        // A frame that cannot be read is a data error: reported, counted
        // and skipped.
        let frame = forward_frame(&net, &ds, id, &device).and_then(|f| {
            let text = result_text(&net, &f, args.top_k, args.threshold)?;
            let rows = match &args.depth_at_gt {
                Some(_) => {
                    let (_, _, oh, ow) = f.outputs.depth.dims4()?;
                    let depth = f.outputs.depth.flatten_all()?.to_vec1::<f32>()?;
                    let (calib, cam) = (&f.calib, &f.camera);
                    depths_at_labels(
                        &ds,
                        id,
                        calib,
                        cam,
                        f.image_size,
                        &net.config,
                        (ow, oh),
                        &depth,
                    )?
                }
                None => Vec::new(),
            };
            Ok((f, text, rows))
        });
        match frame {
            Ok((f, text, rows)) => {
                depth_rows.extend(rows);
                detections += text.lines().count();
                let path = args.out.join(format!("{id}.txt"));
                kitti_prep::io::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("{}: cannot write", path.display()))?;
                if let Some(dir) = &args.save_maps {
                    save_maps(&dir.join(format!("{id}.safetensors")), &f)?;
                }
                written += 1;
            }
            Err(err) => {
                progress.suspend(|| kitti_prep::errln!("frame {id}: {err:#}"));
                failed += 1;
            }
        }
    }
    progress.finish_and_clear();
    if let Some(path) = &args.depth_at_gt {
        let csv = to_csv(&depth_rows).map_err(|e| anyhow!("--depth-at-gt: {e}"))?;
        kitti_prep::io::write_atomic(path, &csv)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        kitti_prep::errln!(
            "predict: {} ground-truth depths written to {}",
            depth_rows.len(),
            path.display()
        );
    }
    let secs = started.elapsed().as_secs_f64();
    kitti_prep::errln!(
        "predict: {written} frames written ({failed} failed), {detections} detections, {:.2} images/s, results in {}",
        written as f64 / secs.max(1e-9),
        args.out.display()
    );
    Ok(PredictSummary { written, failed })
}

/// Writes one frame's input and output maps as a safetensors file,
/// atomically.
fn save_maps(path: &Path, frame: &FrameForward) -> anyhow::Result<()> {
    let maps = frame.named_maps();
    let bytes = safetensors::tensor::serialize(maps, None)
        .with_context(|| format!("{}: cannot serialise the maps", path.display()))?;
    kitti_prep::io::write_atomic(path, &bytes)
        .with_context(|| format!("{}: cannot write", path.display()))
}
