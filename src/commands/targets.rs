//! `kitti-prep targets`: heatmaps, per-object regression targets and the
//! paper's geometric depth maps, as `.npy` arrays plus an object table.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use rayon::prelude::*;

use super::args::{ClipArg, DepthConventionArg, ImageSizeArgs};
use super::Outcome;
use crate::errln;
use crate::geometry::augment::{AugmentSampler, MIRROR_CONVENTION};
use crate::geometry::projection::Divisor;
use crate::io::{check_output, write_atomic, OutputKind, StagingDir};
use crate::kitti::frame::{dataset_inputs, load_frame, LoadedFrame};
use crate::kitti::{Dataset, ObjectClass};
use crate::targets::arrays::{array_specs, encode_into, ArraySpec, FrameInput};
use crate::targets::augment::seeded_samples;
use crate::targets::encode::{
    BoxSource, CellRounding, CenterMode, MeanSizes, ObjectTarget, SampleSpec, TargetConfig,
};
use crate::targets::manifest::{
    self, ArrayRecord, AugmentRecord, FailedFrame, Manifest, SampleRecord, TargetOptions,
};
use crate::targets::npy::NpyWriter;
use crate::targets::objects::{objects_csv, FrameObjects, OBJECT_COLUMNS};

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

    /// Keep objects with lo <= z <= hi, in metres, written `lo-hi` as every
    /// range flag (the `MIN,MAX` form of earlier versions is still read,
    /// with a deprecation note).
    #[arg(long, value_name = "LO-HI", default_value = "2-65", value_parser = parse_depth_range)]
    pub depth_range: (f64, f64),

    /// Class mean sizes for the 3D size residuals.
    #[arg(long, value_enum, default_value_t = MeanSizeArg::Monodle)]
    pub mean_size: MeanSizeArg,

    /// How a heatmap centre becomes its cell: floor (a centre left of or
    /// above the map is outside it) or truncate (toward zero, as MonoDLE:
    /// centres in (-1, 0) land on cell 0 and are kept).
    #[arg(long, value_enum, default_value_t = CellRoundingArg::Floor)]
    pub cell_rounding: CellRoundingArg,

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
    #[arg(long, allow_negative_numbers = true, value_name = "METRES", default_value_t = crate::geometry::projection::DEFAULT_NEAR_PLANE)]
    pub near: f64,

    /// Write N augmented samples of every frame instead of the frame as it
    /// is: MonoDLE's flip and crop, drawn by a generator seeded with --seed
    /// and the frame id. Sample i * N + k is copy k of the i-th frame; the
    /// parameters are in augment.npy and the manifest. 0: no augmentation.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub augment: u64,

    /// Seed of --augment.
    #[arg(
        long,
        allow_negative_numbers = true,
        default_value_t = 0,
        requires = "augment"
    )]
    pub seed: u64,

    /// Depth target and calibration of augmented samples.
    #[arg(long, value_enum, default_value_t = DepthConventionArg::Geometric, requires = "augment")]
    pub depth_convention: DepthConventionArg,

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
pub enum CellRoundingArg {
    Floor,
    Truncate,
}

impl From<CellRoundingArg> for CellRounding {
    fn from(r: CellRoundingArg) -> Self {
        match r {
            CellRoundingArg::Floor => CellRounding::Floor,
            CellRoundingArg::Truncate => CellRounding::Truncate,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MeanSizeArg {
    /// MonoDLE's table (`meanshape: True`; its Car length 3.526 m).
    Monodle,
    /// GUPNet's table (Car length 3.883 m).
    Gupnet,
    /// No mean: the residual is the size itself, as MonoDLE's shipped
    /// config (`meanshape: False`) trains.
    None,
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
            MeanSizeArg::None => MeanSizes::None,
        }
    }
}

/// `--depth-range`: the one range syntax `lo-hi`
/// ([`parse_range`](super::args::parse_range)); the `MIN,MAX` of earlier
/// versions is still read, with a one-line deprecation note.
fn parse_depth_range(s: &str) -> Result<(f64, f64), String> {
    match s.split_once(',') {
        Some((lo, hi)) => {
            crate::errln!(
                "note: --depth-range {s}: MIN,MAX is deprecated, write {}-{}",
                lo.trim(),
                hi.trim()
            );
            super::args::parse_range(&format!("{}-{}", lo.trim(), hi.trim()))
        }
        None => super::args::parse_range(s),
    }
}

/// The encoder configuration of a `targets` run, checked once; `Err` for
/// flags that contradict each other.
impl TryFrom<&TargetsArgs> for TargetConfig {
    type Error = anyhow::Error;

    fn try_from(args: &TargetsArgs) -> anyhow::Result<TargetConfig> {
        crate::limits::at_most("--augment", args.augment, crate::limits::MAX_AUGMENT_COPIES)?;
        crate::limits::at_most(
            "--max-objects",
            args.max_objects as u64,
            crate::limits::MAX_OBJECT_SLOTS,
        )?;
        let (w, h) = args.resolution;
        crate::limits::at_most(
            "--resolution width",
            w.into(),
            crate::limits::MAX_RESOLUTION,
        )?;
        crate::limits::at_most(
            "--resolution height",
            h.into(),
            crate::limits::MAX_RESOLUTION,
        )?;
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
        let car = args.classes.iter().position(|c| *c == ObjectClass::CAR);
        let merged = match (args.merge_classes, car) {
            (false, _) => vec![],
            (true, Some(ch)) => vec![(ObjectClass::VAN, ch), (ObjectClass::TRUCK, ch)],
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
            cell_rounding: args.cell_rounding.into(),
        })
    }
}

pub fn run(args: &TargetsArgs) -> anyhow::Result<Outcome> {
    if cfg!(not(feature = "tables")) {
        return Err(crate::features::missing(
            "tables",
            "polars",
            "kitti-prep targets (its objects.parquet)",
        ));
    }
    let cfg = TargetConfig::try_from(args)?;
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(Some(&args.split))?;
    let inputs = dataset_inputs(&ds, &split, args.sizes.image_sizes.as_deref());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    // The run is built beside DIR/SPLIT and swapped in whole at the end.
    let staging = StagingDir::new(&args.out, &split.name)?;
    let out_dir = staging.path().to_path_buf();

    // Pass 1: read every frame (small), so the arrays can be sized to the
    // frames that can be encoded.
    let loaded: Vec<LoadedFrame> = split
        .ids
        .par_iter()
        .map(|id| load_frame(&ds, id, &sizes))
        .collect();
    let mut failed = Vec::new();
    let mut frames = Vec::new();
    // Objects with an error of validate: encoded with the skip reason
    // invalid_label, each reported here.
    let mut invalid = 0usize;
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
            let parts = f.parts().expect("checked above");
            for p in parts.invalid_objects(&ds, &f.id) {
                invalid += 1;
                errln!("{p} (no target: skipped as invalid_label)");
            }
            frames.push(f);
        }
    }

    if frames.is_empty() {
        // Nothing to publish: the previous run in DIR/SPLIT, if any, stays.
        // A data error like any failed frame (exit 1), but there is no run
        // to publish.
        errln!(
            "kitti-prep: every frame of split {} failed ({} frames, the errors above): nothing written to {}",
            split.name,
            failed.len(),
            args.out.display()
        );
        return Ok(Outcome::DataErrors);
    }
    let augmenting = args.augment > 0;
    let specs: Vec<&ArraySpec> = array_specs(args.maps, augmenting).collect();
    // The arrays' size, checked against the free space before a sample is
    // drawn (a typo in --augment must not fill the disk).
    let copies = if augmenting { args.augment } else { 1 };
    let per_sample: u64 = specs
        .iter()
        .map(|s| (s.frame_shape(&cfg).iter().product::<usize>() * s.dtype.size()) as u64)
        .sum();
    let bytes = (frames.len() as u64)
        .saturating_mul(copies)
        .saturating_mul(per_sample);
    crate::limits::fits_on_disk(&args.out, bytes, "the targets' arrays")?;
    // Every sample as (its frame, how it is taken): the frames themselves,
    // or --augment seeded copies of each.
    let samples: Vec<(usize, u64, SampleSpec)> = if augmenting {
        let sampler = AugmentSampler::default();
        let convention = args.depth_convention.into();
        frames
            .iter()
            .enumerate()
            .flat_map(|(i, f)| {
                let size = f.parts().expect("usable frames only").size;
                seeded_samples(&sampler, args.seed, &f.id, size, cfg.input, args.augment)
                    .into_iter()
                    .enumerate()
                    .map(move |(k, augment)| {
                        (
                            i,
                            k as u64,
                            SampleSpec {
                                augment,
                                convention,
                            },
                        )
                    })
            })
            .collect()
    } else {
        (0..frames.len())
            .map(|i| (i, 0, SampleSpec::plain(cfg.input)))
            .collect()
    };
    let n = samples.len();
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
            .zip(&samples[start..end])
            .map(|(mut slabs, (i, _, sample))| {
                let frame = &frames[*i];
                let cam = frame
                    .calib
                    .as_ref()
                    .unwrap()
                    .camera(Divisor::Homogeneous)
                    .unwrap();
                let parts = frame.parts().expect("usable frames only");
                let input = FrameInput {
                    labels: parts.labels,
                    calib: parts.calib,
                    size: parts.size,
                    cam: &cam,
                };
                encode_into(input, sample, &cfg, &specs, &mut slabs)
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
    let csv_bytes = objects_csv(&samples_objects(&frames, &samples, &encoded))
        .with_context(|| csv_path.display().to_string())?;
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
            cell_rounding: cfg.cell_rounding.name().into(),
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
        frames: samples
            .iter()
            .map(|(i, ..)| frames[*i].id.clone())
            .collect(),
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
        augment: augmenting.then(|| AugmentRecord {
            copies: args.augment,
            seed: args.seed,
            depth_convention: args.depth_convention.into(),
            sampler: AugmentSampler::default(),
            mirror: MIRROR_CONVENTION.into(),
            array: "augment.npy".into(),
            samples: samples
                .iter()
                .map(|(i, copy, s)| SampleRecord {
                    frame: frames[*i].id.clone(),
                    copy: *copy,
                    flip: s.augment.flip,
                    scale: s.augment.scale,
                    shift: [s.augment.shift.0, s.augment.shift.1],
                })
                .collect(),
        }),
    };
    let manifest_path = out_dir.join("manifest.json");
    let json = serde_json::to_vec_pretty(&manifest)?;
    write_atomic(&manifest_path, &json).with_context(|| manifest_path.display().to_string())?;
    let published = staging.target().to_path_buf();
    staging.publish()?;
    let kept = manifest.skipped.get("kept").copied().unwrap_or(0);
    let samples_note = if augmenting {
        format!(" x {} augmented samples = {n} samples", args.augment)
    } else {
        String::new()
    };
    errln!(
        "targets: {} frames{samples_note} ({} failed), {} objects in slots, written to {}",
        frames.len(),
        manifest.failed_frames.len(),
        kept,
        published.display()
    );
    Ok(if manifest.failed_frames.is_empty() && invalid == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

/// The object-table rows of the encoded samples.
fn samples_objects<'a>(
    frames: &'a [LoadedFrame],
    samples: &[(usize, u64, SampleSpec)],
    encoded: &'a [Vec<ObjectTarget>],
) -> Vec<FrameObjects<'a>> {
    samples
        .iter()
        .zip(encoded)
        .map(|((i, ..), targets)| {
            let frame = &frames[*i];
            let parts = frame.parts().expect("usable frames only");
            FrameObjects {
                id: &frame.id,
                labels: parts.labels,
                size: parts.size,
                targets,
            }
        })
        .collect()
}

/// The object table as Parquet: the CSV read back by polars, so both files
/// hold the same rows and columns (ids stay strings, empty fields nulls).
fn write_objects_parquet(csv_bytes: &[u8], path: &Path) -> anyhow::Result<()> {
    crate::features::write_csv_as_parquet(csv_bytes, &OBJECT_COLUMNS, path)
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
        assert_eq!(merged.classes, vec![ObjectClass::CAR, ObjectClass::CYCLIST]);
        assert_eq!(
            merged.merged,
            vec![(ObjectClass::VAN, 0), (ObjectClass::TRUCK, 0)]
        );
    }
}
