//! A whole `targets` run as a library function: [`write_targets`] reads a
//! split, encodes every usable frame (or its augmented copies) straight
//! into memory-mapped `.npy` arrays, writes the object table and the
//! manifest, and swaps the finished folder into place. `kitti-prep
//! targets` is its flags and this call; the trainer's tests build their
//! fixtures with it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rayon::prelude::*;

use crate::errln;
use crate::geometry::augment::{AugmentSampler, MIRROR_CONVENTION};
use crate::io::{check_output, write_atomic, OutputKind, StagingDir};
use crate::kitti::frame::{dataset_inputs, load_frame, LoadedFrame};
use crate::kitti::{Dataset, ImageSizes};
use crate::outcome::Outcome;
use crate::targets::arrays::{array_specs, encode_into, ArraySpec, FrameInput};
use crate::targets::augment::seeded_samples;
use crate::targets::encode::{ObjectTarget, SampleSpec, TargetConfig};
use crate::targets::manifest::{
    self, ArrayRecord, AugmentRecord, FailedFrame, Manifest, SampleRecord, TargetOptions,
};
use crate::targets::npy::NpyWriter;
use crate::targets::objects::{objects_csv, FrameObjects, OBJECT_COLUMNS};
use crate::targets::settings::TargetsJob;

/// One encoded sample: the index of its frame among the usable ones, its
/// copy number and how it is taken.
type Sample = (usize, u64, SampleSpec);

/// The usable frames of a split, the failed ones, and how many objects of
/// the usable ones are invalid (encoded as skipped, each reported).
struct ReadSplit {
    frames: Vec<LoadedFrame>,
    failed: Vec<FailedFrame>,
    invalid: usize,
}

/// Writes the targets of `job`: `job.out/SPLIT/` with the arrays,
/// `objects.csv`, `objects.parquet` and `manifest.json`. Frames that
/// cannot be read are reported on stderr, listed in the manifest and left
/// out; [`Outcome::DataErrors`] when there were any (or invalid objects).
pub fn write_targets(job: &TargetsJob) -> anyhow::Result<Outcome> {
    if cfg!(not(feature = "tables")) {
        return Err(crate::features::missing(
            "tables",
            "polars",
            "kitti-prep targets (its objects.parquet)",
        ));
    }
    let cfg = job.encoder()?;
    let (ds, split) = Dataset::open_split(&job.root, cfg.profile, Some(&job.split))?;
    let inputs = dataset_inputs(&ds, &split, job.image_sizes.as_deref());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &job.out, OutputKind::Dir, &inputs)?;
    let sizes = ImageSizes::load(job.image_size, job.image_sizes.as_deref())?;
    std::fs::create_dir_all(&job.out)
        .with_context(|| format!("{}: cannot create", job.out.display()))?;
    // The run is built beside DIR/SPLIT and swapped in whole at the end.
    let staging = StagingDir::new(&job.out, &split.name)?;

    let read = read_split(&ds, &split.ids, &sizes);
    if read.frames.is_empty() {
        // Nothing to publish: the previous run in DIR/SPLIT, if any, stays.
        // A data error like any failed frame (exit 1), but there is no run
        // to publish.
        errln!(
            "kitti-prep: every frame of split {} failed ({} frames, the errors above): nothing written to {}",
            split.name,
            read.failed.len(),
            job.out.display()
        );
        return Ok(Outcome::DataErrors);
    }
    let specs: Vec<&ArraySpec> = array_specs(job.maps, job.augment.is_some()).collect();
    check_disk(job, &cfg, &specs, read.frames.len())?;
    let samples = samples_of(job, &cfg, &read.frames);
    let encoded = encode_arrays(
        staging.path(),
        &cfg,
        &specs,
        &read.frames,
        &samples,
        job.batch,
    )?;

    let csv_path = staging.path().join("objects.csv");
    let csv_bytes = objects_csv(&samples_objects(&read.frames, &samples, &encoded))
        .with_context(|| csv_path.display().to_string())?;
    write_atomic(&csv_path, &csv_bytes).with_context(|| csv_path.display().to_string())?;
    crate::tables::write_csv_as_parquet(
        &csv_bytes,
        &OBJECT_COLUMNS,
        &staging.path().join("objects.parquet"),
    )?;

    let manifest = manifest_of(job, &cfg, &specs, &split.name, &read, &samples, &encoded);
    let manifest_path = staging.path().join("manifest.json");
    let json = serde_json::to_vec_pretty(&manifest)?;
    write_atomic(&manifest_path, &json).with_context(|| manifest_path.display().to_string())?;
    let published = staging.target().to_path_buf();
    staging.publish()?;
    let kept = manifest.skipped.get("kept").copied().unwrap_or(0);
    let samples_note = match &job.augment {
        Some(a) => format!(
            " x {} augmented samples = {} samples",
            a.copies,
            samples.len()
        ),
        None => String::new(),
    };
    errln!(
        "targets: {} frames{samples_note} ({} failed), {} objects in slots, written to {}",
        read.frames.len(),
        manifest.failed_frames.len(),
        kept,
        published.display()
    );
    Ok(if manifest.failed_frames.is_empty() && read.invalid == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

/// Pass 1: reads every frame (small), so the arrays can be sized to the
/// frames that can be encoded. Problems go to stderr.
fn read_split(ds: &Dataset, ids: &[String], sizes: &ImageSizes) -> ReadSplit {
    let loaded: Vec<LoadedFrame> = ids.par_iter().map(|id| load_frame(ds, id, sizes)).collect();
    let mut read = ReadSplit {
        frames: Vec::new(),
        failed: Vec::new(),
        invalid: 0,
    };
    for f in loaded {
        match f.parts() {
            Err(problems) => {
                let errors: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
                for e in &errors {
                    errln!("{e}");
                }
                read.failed.push(FailedFrame {
                    frame: f.id.clone(),
                    problems: errors,
                });
            }
            Ok(parts) => {
                // Objects with an error of validate: encoded with the skip
                // reason invalid_label, each reported here.
                for p in parts.invalid_objects(ds, &f.id) {
                    read.invalid += 1;
                    errln!("{p} (no target: skipped as invalid_label)");
                }
                read.frames.push(f);
            }
        }
    }
    read
}

/// The arrays' size, checked against the free space before a sample is
/// drawn (a typo in --augment must not fill the disk).
fn check_disk(
    job: &TargetsJob,
    cfg: &TargetConfig,
    specs: &[&ArraySpec],
    frames: usize,
) -> anyhow::Result<()> {
    let copies = job.augment.map_or(1, |a| a.copies);
    let per_sample: u64 = specs
        .iter()
        .map(|s| (s.frame_shape(cfg).iter().product::<usize>() * s.dtype.size()) as u64)
        .sum();
    let bytes = (frames as u64)
        .saturating_mul(copies)
        .saturating_mul(per_sample);
    crate::limits::fits_on_disk(&job.out, bytes, "the targets' arrays")
}

/// Every sample as (its frame, its copy, how it is taken): the frames
/// themselves, or the seeded augmented copies of each.
fn samples_of(job: &TargetsJob, cfg: &TargetConfig, frames: &[LoadedFrame]) -> Vec<Sample> {
    let Some(a) = job.augment else {
        return (0..frames.len())
            .map(|i| (i, 0, SampleSpec::plain(cfg.input)))
            .collect();
    };
    let sampler = AugmentSampler::default();
    frames
        .iter()
        .enumerate()
        .flat_map(|(i, f)| {
            let size = f.parts().expect("usable frames only").size;
            seeded_samples(&sampler, a.seed, &f.id, size, cfg.input, a.copies)
                .into_iter()
                .enumerate()
                .map(move |(k, augment)| {
                    (
                        i,
                        k as u64,
                        SampleSpec {
                            augment,
                            convention: a.convention,
                        },
                    )
                })
        })
        .collect()
}

/// The shape of an array over `n` samples.
fn shape_of(spec: &ArraySpec, cfg: &TargetConfig, n: usize) -> Vec<usize> {
    let mut shape = vec![n];
    shape.extend(spec.frame_shape(cfg));
    shape
}

/// Pass 2: encodes the samples slab by slab straight into the memory maps
/// of `dir/NAME.npy`; returns every sample's encoded objects.
fn encode_arrays(
    dir: &Path,
    cfg: &TargetConfig,
    specs: &[&ArraySpec],
    frames: &[LoadedFrame],
    samples: &[Sample],
    batch: usize,
) -> anyhow::Result<Vec<Vec<ObjectTarget>>> {
    let n = samples.len();
    let mut writers = Vec::with_capacity(specs.len());
    for s in specs {
        let path = dir.join(format!("{}.npy", s.name));
        writers.push(
            NpyWriter::create(&path, s.dtype, &shape_of(s, cfg, n))
                .with_context(|| path.display().to_string())?,
        );
    }
    let progress = indicatif::ProgressBar::new(n as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames {elapsed}")
            .unwrap()
            .progress_chars("=> "),
    );
    progress.set_prefix("targets");
    let mut encoded: Vec<Vec<ObjectTarget>> = Vec::with_capacity(n);
    let batch = batch.max(1);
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
                let parts = frames[*i].parts().expect("usable frames only");
                encode_into(FrameInput::from(parts), sample, cfg, specs, &mut slabs)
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
    Ok(encoded)
}

/// The object-table rows of the encoded samples.
fn samples_objects<'a>(
    frames: &'a [LoadedFrame],
    samples: &[Sample],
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

/// The run's `manifest.json`.
fn manifest_of(
    job: &TargetsJob,
    cfg: &TargetConfig,
    specs: &[&ArraySpec],
    split: &str,
    read: &ReadSplit,
    samples: &[Sample],
    encoded: &[Vec<ObjectTarget>],
) -> Manifest {
    let mut skipped = BTreeMap::new();
    for t in encoded.iter().flatten() {
        *skipped
            .entry(t.skip.map_or("kept", |s| s.as_str()).to_string())
            .or_insert(0) += 1;
    }
    let (out_w, out_h) = cfg.output_size();
    let class_names: Vec<String> = cfg.classes.iter().map(|c| c.name().to_string()).collect();
    let frame_id = |i: usize| read.frames[i].id.clone();
    Manifest {
        schema: manifest::SCHEMA.into(),
        tool: "kitti-prep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        root: job.root.clone(),
        split: split.to_string(),
        options: TargetOptions {
            boxes: cfg.boxes,
            cell_rounding: cfg.cell_rounding.name().into(),
            center: cfg.center,
            classes: class_names.clone(),
            clip: cfg.clip,
            dataset: cfg.profile.spec(),
            depth_range: [cfg.depth_range.0, cfg.depth_range.1],
            difficulty_height: "y2 - y1 + 1".into(),
            image_size: job.image_size.map(|s| [s.0, s.1]),
            image_sizes: job.image_sizes.clone(),
            keep_unknown_difficulty: !cfg.skip_unknown_difficulty,
            maps: job.maps,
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
        frames: samples.iter().map(|(i, ..)| frame_id(*i)).collect(),
        failed_frames: read.failed.clone(),
        arrays: specs
            .iter()
            .map(|s| ArrayRecord {
                name: s.name.into(),
                file: format!("{}.npy", s.name),
                dtype: s.dtype.name().into(),
                shape: shape_of(s, cfg, samples.len()),
                meaning: s.meaning.into(),
            })
            .collect(),
        objects_csv: "objects.csv".into(),
        objects_parquet: "objects.parquet".into(),
        skipped,
        augment: job.augment.map(|a| AugmentRecord {
            copies: a.copies,
            seed: a.seed,
            depth_convention: a.convention,
            sampler: AugmentSampler::default(),
            mirror: MIRROR_CONVENTION.into(),
            array: "augment.npy".into(),
            samples: samples
                .iter()
                .map(|(i, copy, s)| SampleRecord {
                    frame: frame_id(*i),
                    copy: *copy,
                    flip: s.augment.flip,
                    scale: s.augment.scale,
                    shift: [s.augment.shift.0, s.augment.shift.1],
                })
                .collect(),
        }),
    }
}
