//! Training data: the targets `kitti-prep targets` wrote (manifest.json and
//! one `.npy` per array, frame index as leading axis) and the images they
//! were built from, assembled into batches.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context as _};
use candle_core::{DType, Device, Tensor};
use rayon::prelude::*;

use crate::image::{read_rgb, warp_normalise};
use crate::loss::BatchTargets;
use crate::model::CameraBatch;
use crate::npy::{Dtype, NpyArray};
use kitti_prep::targets::encode::ImageTransform;

pub use kitti_prep::targets::manifest::{ArrayRecord, Manifest};

/// The arrays a training step reads, with their expected dtypes.
const NEEDED: [(&str, Dtype); 13] = [
    ("heatmap", Dtype::F32),
    ("indices", Dtype::I64),
    ("mask", Dtype::U8),
    ("offset_2d", Dtype::F32),
    ("size_2d", Dtype::F32),
    ("offset_3d", Dtype::F32),
    ("size_3d_residual", Dtype::F32),
    ("heading_bin", Dtype::I64),
    ("heading_res", Dtype::F32),
    ("depth", Dtype::F32),
    ("calib", Dtype::F32),
    ("affine", Dtype::F32),
    ("image_size", Dtype::I64),
];

/// A split's targets, memory-mapped, and where its images are.
pub struct TargetSet {
    pub dir: PathBuf,
    pub manifest: Manifest,
    arrays: HashMap<&'static str, NpyArray>,
    pub input: (u32, u32),
    pub stride: u32,
    pub max_objects: usize,
    /// `(h, w, l)` per heatmap channel, from the manifest's `mean_size`.
    pub mean_sizes: Vec<[f32; 3]>,
    images: ImageSource,
}

/// Finds the folder holding manifest.json: DIR itself, or its only
/// subfolder that has one (DIR as given to `kitti-prep targets --out`).
fn manifest_dir(dir: &Path) -> anyhow::Result<PathBuf> {
    if dir.join("manifest.json").is_file() {
        return Ok(dir.to_path_buf());
    }
    let subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("manifest.json").is_file())
        .collect();
    match subs.as_slice() {
        [one] => Ok(one.clone()),
        [] => bail!(
            "{}: no manifest.json here or in a subfolder (run `kitti-prep targets` first)",
            dir.display()
        ),
        _ => bail!(
            "{}: several splits ({}); pass the split's folder",
            dir.display(),
            subs.iter()
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

impl TargetSet {
    pub fn open(dir: &Path, images: &Path) -> anyhow::Result<TargetSet> {
        let dir = manifest_dir(dir)?;
        let mpath = dir.join("manifest.json");
        let text = std::fs::read_to_string(&mpath)
            .with_context(|| format!("{}: cannot read", mpath.display()))?;
        let manifest: Manifest = serde_json::from_str(&text)
            .with_context(|| format!("{}: cannot parse", mpath.display()))?;
        if !manifest.schema.starts_with("kitti-prep/targets/") {
            bail!(
                "{}: schema '{}' is not kitti-prep targets",
                mpath.display(),
                manifest.schema
            );
        }
        let options = &manifest.options;
        let input = (options.resolution[0], options.resolution[1]);
        let stride = options.stride;
        let max_objects = options.max_objects;
        let mean = options.mean_size;
        let mean_sizes = manifest
            .classes
            .iter()
            .map(|c| {
                kitti_prep::kitti::ObjectClass::from_name(c)
                    .map(|k| mean.of(k).map(|v| v as f32))
                    .ok_or_else(|| anyhow!("{}: class '{c}' unknown", mpath.display()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n = manifest.frames.len();
        let mut arrays = HashMap::new();
        for (name, dtype) in NEEDED {
            let rec = manifest
                .arrays
                .iter()
                .find(|a| a.name == name)
                .with_context(|| format!("{}: no array '{name}'", mpath.display()))?;
            let a = NpyArray::open(&dir.join(&rec.file))?;
            if a.header.dtype != dtype || rec.dtype != dtype.name() {
                bail!(
                    "{}: dtype {} (manifest {}), expected {}",
                    a.path.display(),
                    a.header.dtype.name(),
                    rec.dtype,
                    dtype.name()
                );
            }
            if a.header.shape != rec.shape || a.frames() != n {
                bail!(
                    "{}: shape {:?}, the manifest says {:?} for {n} frames",
                    a.path.display(),
                    a.header.shape,
                    rec.shape
                );
            }
            arrays.insert(name, a);
        }
        let (ow, oh) = (manifest.output_size[0], manifest.output_size[1]);
        if ow * stride as usize != input.0 as usize || oh * stride as usize != input.1 as usize {
            bail!(
                "{}: output_size {ow}x{oh} is not resolution / stride",
                mpath.display()
            );
        }
        let images = ImageSource::find(images, manifest.frames.first().map(String::as_str))?;
        Ok(TargetSet {
            dir,
            manifest,
            arrays,
            input,
            stride,
            max_objects,
            mean_sizes,
            images,
        })
    }

    pub fn len(&self) -> usize {
        self.manifest.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn f32s(&self, name: &str, i: usize) -> Vec<f32> {
        self.arrays[name].frame_f32(i)
    }

    fn i64s(&self, name: &str, i: usize) -> Vec<i64> {
        self.arrays[name].frame_i64(i)
    }

    /// The network input of frame `i`: its PNG through the frame's affine.
    pub fn image(&self, i: usize) -> anyhow::Result<Vec<f32>> {
        let id = &self.manifest.frames[i];
        let path = self.images.path(id);
        let (w, h, rgb) = read_rgb(&path)?;
        let size = self.i64s("image_size", i);
        if (w as i64, h as i64) != (size[0], size[1]) {
            bail!(
                "{}: {w}x{h} pixels, the targets were built for {}x{}",
                path.display(),
                size[0],
                size[1]
            );
        }
        Ok(warp_normalise(
            w,
            h,
            &rgb,
            &ImageTransform::resize((w, h), self.input),
        ))
    }

    /// Images, cameras and targets of frames `ids`, on `device`.
    pub fn batch(
        &self,
        ids: &[usize],
        cache: &ImageCache,
        device: &Device,
        dtype: DType,
    ) -> anyhow::Result<(Tensor, CameraBatch, BatchTargets)> {
        let b = ids.len();
        let (w, h) = (self.input.0 as usize, self.input.1 as usize);
        let imgs: Vec<Vec<f32>> = ids
            .par_iter()
            .map(|&i| cache.get(i, || self.image(i)))
            .collect::<anyhow::Result<_>>()?;
        let images = Tensor::from_vec(imgs.concat(), (b, 3, h, w), device)
            .and_then(|t| t.to_dtype(dtype))?;
        let p2: Vec<Vec<f32>> = ids.iter().map(|&i| self.f32s("calib", i)).collect();
        let aff: Vec<Vec<f32>> = ids.iter().map(|&i| self.f32s("affine", i)).collect();
        let cams = CameraBatch::new(&p2, &aff, device, dtype)?;
        let m = self.max_objects;
        let cat_f =
            |name: &str| -> Vec<f32> { ids.iter().flat_map(|&i| self.f32s(name, i)).collect() };
        let cat_u = |name: &str| -> Vec<u32> {
            ids.iter()
                .flat_map(|&i| self.i64s(name, i))
                .map(|v| v.max(0) as u32)
                .collect()
        };
        let ft = |v: Vec<f32>, shape: &[usize]| {
            Tensor::from_vec(v, shape, device).and_then(|t| t.to_dtype(dtype))
        };
        let ut = |v: Vec<u32>| Tensor::from_vec(v, (b, m), device);
        let (oh, ow) = (self.manifest.output_size[1], self.manifest.output_size[0]);
        let c = self.manifest.classes.len();
        let targets = BatchTargets {
            heatmap: ft(cat_f("heatmap"), &[b, c, oh, ow])?,
            indices: ut(cat_u("indices"))?,
            mask: ft(cat_f("mask"), &[b, m])?,
            offset_2d: ft(cat_f("offset_2d"), &[b, m, 2])?,
            size_2d: ft(cat_f("size_2d"), &[b, m, 2])?,
            offset_3d: ft(cat_f("offset_3d"), &[b, m, 2])?,
            size_3d: ft(cat_f("size_3d_residual"), &[b, m, 3])?,
            heading_bin: ut(cat_u("heading_bin"))?,
            heading_res: ft(cat_f("heading_res"), &[b, m])?,
            depth: ft(cat_f("depth"), &[b, m])?,
        };
        Ok((images, cams, targets))
    }
}

/// Where a frame's PNG is: DIR/ID.png, DIR/image_2/ID.png or
/// DIR/training/image_2/ID.png, settled on the first frame.
pub struct ImageSource {
    dir: PathBuf,
}

impl ImageSource {
    pub fn find(dir: &Path, first: Option<&str>) -> anyhow::Result<ImageSource> {
        let candidates = [
            dir.to_path_buf(),
            dir.join("image_2"),
            dir.join("training").join("image_2"),
        ];
        let Some(id) = first else {
            return Ok(ImageSource {
                dir: dir.to_path_buf(),
            });
        };
        candidates
            .iter()
            .find(|d| d.join(format!("{id}.png")).is_file())
            .map(|d| ImageSource { dir: d.clone() })
            .with_context(|| {
                format!(
                    "{}: no image for frame {id} (looked for {id}.png in it, in image_2/ and in training/image_2/)",
                    dir.display()
                )
            })
    }

    pub fn path(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.png"))
    }
}

/// Decoded, resized input images kept in memory while they fit a budget.
pub struct ImageCache {
    slots: Vec<std::sync::OnceLock<Vec<f32>>>,
    capacity: usize,
}

impl ImageCache {
    /// Caches all `n` frames when they take at most `budget_bytes`.
    pub fn new(n: usize, frame_floats: usize, budget_bytes: usize) -> ImageCache {
        let fits = n * frame_floats * 4 <= budget_bytes;
        ImageCache {
            slots: (0..n).map(|_| std::sync::OnceLock::new()).collect(),
            capacity: if fits { n } else { 0 },
        }
    }

    fn get(
        &self,
        i: usize,
        load: impl FnOnce() -> anyhow::Result<Vec<f32>>,
    ) -> anyhow::Result<Vec<f32>> {
        if self.capacity == 0 {
            return load();
        }
        if let Some(v) = self.slots[i].get() {
            return Ok(v.clone());
        }
        let v = load()?;
        let _ = self.slots[i].set(v.clone());
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/kitti")
    }

    /// Targets of the six fixture frames at 160x48, written by the library.
    fn make_targets(out: &Path) -> PathBuf {
        let cli = kitti_prep::cli::Cli::try_parse_from([
            "kitti-prep",
            "targets",
            fixtures().to_str().unwrap(),
            "--split",
            "trainval",
            "--resolution",
            "160x48",
            "--out",
            out.to_str().unwrap(),
        ])
        .unwrap();
        let kitti_prep::cli::Command::Targets(args) = cli.command else {
            unreachable!()
        };
        kitti_prep::commands::targets::run(&args).unwrap();
        out.join("trainval")
    }

    #[test]
    fn reads_the_targets_and_images_into_batches() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = make_targets(tmp.path());
        // The parent folder works too: it holds one split.
        let set = TargetSet::open(tmp.path(), &fixtures()).unwrap();
        assert_eq!(set.dir, dir);
        assert_eq!((set.len(), set.input, set.stride), (6, (160, 48), 4));
        assert_eq!(set.manifest.classes, vec!["Pedestrian", "Car", "Cyclist"]);
        // MonoDLE's Car mean size (its 3.526 m length) by default.
        assert!((set.mean_sizes[1][2] - 3.5258832).abs() < 1e-5);
        let cache = ImageCache::new(set.len(), 3 * 160 * 48, 1 << 30);
        let (images, cams, t) = set
            .batch(&[3, 0], &cache, &Device::Cpu, DType::F32)
            .unwrap();
        assert_eq!(images.dims(), &[2, 3, 48, 160]);
        assert_eq!(t.heatmap.dims(), &[2, 3, 12, 40]);
        assert_eq!(t.indices.dims(), &[2, 50]);
        // Frame 000003 has one car in slot 0, its depth from the label.
        let mask: Vec<Vec<f32>> = t.mask.to_vec2().unwrap();
        assert_eq!(mask[0][0], 1.0);
        assert_eq!(mask[0][1], 0.0);
        let depth: Vec<Vec<f32>> = t.depth.to_vec2().unwrap();
        assert!((depth[0][0] - 13.22).abs() < 1e-5);
        let fu: Vec<f32> = cams.fu.flatten_all().unwrap().to_vec1().unwrap();
        assert!((fu[0] - 721.5377).abs() < 1e-3);
        // Normalised pixels: the image is inside the canvas, not black.
        let px: Vec<f32> = images.flatten_all().unwrap().to_vec1().unwrap();
        let mean = px.iter().sum::<f32>() / px.len() as f32;
        assert!(mean.abs() < 3.0 && px.iter().any(|v| *v > 0.5));
        // A second read comes from the cache and is identical.
        let (again, _, _) = set
            .batch(&[3, 0], &cache, &Device::Cpu, DType::F32)
            .unwrap();
        let d: f32 = (images - again)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert_eq!(d, 0.0);
    }

    #[test]
    fn inconsistent_targets_are_refused_with_the_file_named() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = make_targets(tmp.path());
        let mpath = dir.join("manifest.json");
        let text = std::fs::read_to_string(&mpath).unwrap();
        // The manifest claims another dtype for depth.npy.
        let changed = text.replacen("\"float32\",\n      \"shape\": [\n        6,\n        50\n      ],\n      \"meaning\": \"labelled depth", "\"int64\",\n      \"shape\": [\n        6,\n        50\n      ],\n      \"meaning\": \"labelled depth", 1);
        assert_ne!(changed, text);
        std::fs::write(&mpath, changed).unwrap();
        let err = TargetSet::open(&dir, &fixtures()).err().unwrap();
        let err = format!("{err:#}");
        assert!(err.contains("depth.npy"), "{err}");
        std::fs::write(&mpath, &text).unwrap();
        // No images where they are looked for.
        let err = TargetSet::open(&dir, tmp.path()).err().unwrap();
        let err = format!("{err:#}");
        assert!(err.contains("no image for frame 000000"), "{err}");
        // A truncated array.
        let p = dir.join("heatmap.npy");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let err = TargetSet::open(&dir, &fixtures()).err().unwrap();
        let err = format!("{err:#}");
        assert!(err.contains("heatmap.npy"), "{err}");
    }
}
