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
use kitti_prep::geometry::augment::{Augment, AugmentSampler, DepthConvention};
use kitti_prep::kitti::frame::load_frame;
use kitti_prep::kitti::{Calib, Dataset, ImageSizes, LabelFile};
use kitti_prep::targets::arrays::{encode_frame, ArraySpec, FrameInput, ARRAYS};
use kitti_prep::targets::augment::sample_rng;
use kitti_prep::targets::encode::{SampleSpec, TargetConfig};
use kitti_prep::targets::image_cache::ImageCache as ImageFile;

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
    /// Decoded images (`kitti-prep cache-images`), read instead of the PNGs.
    image_cache: Option<ImageFile>,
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
        let profile = options
            .profile()
            .map_err(|e| anyhow!("{}: {e}", mpath.display()))?;
        let mean_sizes = manifest
            .classes
            .iter()
            .map(|c| {
                profile
                    .class_named(c)
                    .map(|k| mean.of_in(profile, k).map(|v| v as f32))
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
            image_cache: None,
        })
    }

    /// Reads the images from a `kitti-prep cache-images` file from now on.
    /// Every frame of the set must be in it, from the PNG that would be
    /// decoded otherwise (same size in bytes and modification time);
    /// [`rgb`](Self::rgb) checks that again at every read.
    pub fn use_image_cache(&mut self, path: &Path) -> anyhow::Result<()> {
        let cache = ImageFile::open(path)?;
        for id in &self.manifest.frames {
            cache.check(id, &self.images.path(id))?;
        }
        self.image_cache = Some(cache);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.manifest.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Pixels of the largest image of the set (`image_size`).
    pub fn largest_image_pixels(&self) -> usize {
        (0..self.len())
            .map(|i| {
                let s = self.i64s("image_size", i);
                (s[0] * s[1]).max(0) as usize
            })
            .max()
            .unwrap_or(0)
    }

    fn f32s(&self, name: &str, i: usize) -> Vec<f32> {
        self.arrays[name].frame_f32(i)
    }

    fn i64s(&self, name: &str, i: usize) -> Vec<i64> {
        self.arrays[name].frame_i64(i)
    }

    /// The decoded RGB of frame `i`'s PNG, checked against the size the
    /// targets were built for.
    pub fn rgb(&self, i: usize) -> anyhow::Result<(u32, u32, Vec<u8>)> {
        let id = &self.manifest.frames[i];
        let path = self.images.path(id);
        let (w, h, rgb) = match &self.image_cache {
            Some(cache) => {
                let (w, h, px) = cache.rgb(id, &path)?;
                (w, h, px.to_vec())
            }
            None => read_rgb(&path)?,
        };
        let size = self.i64s("image_size", i);
        if (w as i64, h as i64) != (size[0], size[1]) {
            bail!(
                "{}: {w}x{h} pixels, the targets were built for {}x{}",
                path.display(),
                size[0],
                size[1]
            );
        }
        Ok((w, h, rgb))
    }

    /// The augmentation sample `i` was written with (`targets --augment`),
    /// or none.
    pub fn written_augment(&self, i: usize) -> Augment {
        match &self.manifest.augment {
            Some(rec) => {
                let s = &rec.samples[i];
                Augment {
                    flip: s.flip,
                    scale: s.scale,
                    shift: (s.shift[0], s.shift[1]),
                    output: self.input,
                }
            }
            None => Augment::none(self.input),
        }
    }

    /// The network input of sample `i` as written: its PNG through the
    /// library's transform of the sample.
    pub fn image(&self, i: usize) -> anyhow::Result<Vec<f32>> {
        let (w, h, rgb) = self.rgb(i)?;
        Ok(warp_normalise(
            w,
            h,
            &rgb,
            &self.written_augment(i).transform((w, h)),
        ))
    }

    /// The arrays a training step reads, of sample `i` as written.
    fn written_arrays(&self, i: usize) -> SampleArrays {
        SampleArrays {
            f32s: NEEDED
                .iter()
                .filter(|(_, d)| *d != Dtype::I64)
                .map(|(name, _)| (*name, self.f32s(name, i)))
                .collect(),
            i64s: NEEDED
                .iter()
                .filter(|(_, d)| *d == Dtype::I64)
                .map(|(name, _)| (*name, self.i64s(name, i)))
                .collect(),
        }
    }

    /// Images, cameras and targets of samples `ids`, on `device`: as
    /// written, or, with `augment` (the augmenter and the epoch), each drawn
    /// afresh and encoded by the library.
    pub fn batch(
        &self,
        ids: &[usize],
        cache: &ImageCache,
        augment: Option<(&Augmenter, u64)>,
        device: &Device,
        dtype: DType,
    ) -> anyhow::Result<(Tensor, CameraBatch, BatchTargets)> {
        let b = ids.len();
        let (w, h) = (self.input.0 as usize, self.input.1 as usize);
        let samples: Vec<(Vec<f32>, SampleArrays)> = ids
            .par_iter()
            .map(|&i| match augment {
                None => Ok((cache.get(i, || self.image(i))?, self.written_arrays(i))),
                Some((aug, epoch)) => {
                    let (iw, ih, rgb) = cache.get_rgb(i, || self.rgb(i))?;
                    let sample = aug.sample_of(self, i, epoch);
                    let t = sample.transform((iw, ih));
                    Ok((warp_normalise(iw, ih, &rgb, &t), aug.arrays(i, &sample)))
                }
            })
            .collect::<anyhow::Result<_>>()?;
        let imgs: Vec<&[f32]> = samples.iter().map(|s| s.0.as_slice()).collect();
        let images = Tensor::from_vec(imgs.concat(), (b, 3, h, w), device)
            .and_then(|t| t.to_dtype(dtype))?;
        let arrays: Vec<&SampleArrays> = samples.iter().map(|s| &s.1).collect();
        let p2: Vec<Vec<f32>> = arrays.iter().map(|a| a.f32s["calib"].clone()).collect();
        let aff: Vec<Vec<f32>> = arrays.iter().map(|a| a.f32s["affine"].clone()).collect();
        let cams = CameraBatch::new(&p2, &aff, device, dtype)?;
        let m = self.max_objects;
        let cat_f = |name: &str| -> Vec<f32> {
            arrays
                .iter()
                .flat_map(|a| a.f32s[name].iter().copied())
                .collect()
        };
        let cat_u = |name: &str| -> Vec<u32> {
            arrays
                .iter()
                .flat_map(|a| a.i64s[name].iter().copied())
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

/// The arrays a training step reads of one sample, by name (`mask` as
/// floats, like every non-integer array).
pub struct SampleArrays {
    pub f32s: HashMap<&'static str, Vec<f32>>,
    pub i64s: HashMap<&'static str, Vec<i64>>,
}

/// On-the-fly augmentation: every sample drawn afresh (MonoDLE's flip and
/// crop, the `geometric` convention, seeded by the seed, the frame id and
/// the epoch) and encoded by the library's one code path
/// ([`encode_frame`]) from the frame's labels and calib, with the options
/// the targets were written with.
pub struct Augmenter {
    /// Per frame index: labels, calib, image size.
    frames: Vec<(LabelFile, Calib, (u32, u32))>,
    cfg: TargetConfig,
    sampler: AugmentSampler,
    seed: u64,
    specs: Vec<&'static ArraySpec>,
}

impl Augmenter {
    /// Reads the labels and calibs of the set's frames under `root` (a
    /// dataset root); every frame must be readable.
    pub fn open(set: &TargetSet, root: &Path, seed: u64) -> anyhow::Result<Augmenter> {
        if set.manifest.augment.is_some() {
            bail!(
                "{}: the targets are augmented already (targets --augment); train them with --no-augment",
                set.dir.display()
            );
        }
        let cfg = set
            .manifest
            .options
            .config()
            .map_err(|e| anyhow!("{}/manifest.json: {e}", set.dir.display()))?;
        // The frames are read under the profile the targets were written
        // with.
        let ds = Dataset::open_as(root, cfg.profile).with_context(|| {
            format!("--augment reads labels and calibs from {}", root.display())
        })?;
        let table = (0..set.len())
            .map(|i| {
                let s = set.i64s("image_size", i);
                (set.manifest.frames[i].clone(), (s[0] as u32, s[1] as u32))
            })
            .collect();
        let sizes = ImageSizes { table, flag: None };
        let frames = set
            .manifest
            .frames
            .par_iter()
            .map(|id| {
                let f = load_frame(&ds, id, &sizes);
                let parts = f.parts().map_err(|problems| {
                    let text: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
                    anyhow!("frame {id}: {}", text.join("; "))
                })?;
                Ok((parts.labels.clone(), parts.calib.clone(), parts.size))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let specs = ARRAYS
            .iter()
            .filter(|a| NEEDED.iter().any(|(n, _)| *n == a.name))
            .collect();
        Ok(Augmenter {
            frames,
            cfg,
            sampler: AugmentSampler::default(),
            seed,
            specs,
        })
    }

    /// The sample of frame `i` in `epoch`.
    pub fn sample_of(&self, set: &TargetSet, i: usize, epoch: u64) -> SampleSpec {
        let size = self.frames[i].2;
        let mut rng = sample_rng(self.seed, &set.manifest.frames[i], epoch);
        SampleSpec {
            augment: self.sampler.sample(&mut rng, size, self.cfg.input),
            convention: DepthConvention::Geometric,
        }
    }

    /// The arrays of `sample` of frame `i`, encoded by the library.
    pub fn arrays(&self, i: usize, sample: &SampleSpec) -> SampleArrays {
        let (labels, calib, size) = &self.frames[i];
        let input = FrameInput {
            labels,
            calib,
            size: *size,
        };
        let (bufs, _) = encode_frame(input, sample, &self.cfg, &self.specs);
        let mut out = SampleArrays {
            f32s: HashMap::new(),
            i64s: HashMap::new(),
        };
        for (spec, buf) in self.specs.iter().zip(&bufs) {
            match spec.dtype {
                Dtype::F32 => {
                    let v = buf
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect();
                    out.f32s.insert(spec.name, v);
                }
                Dtype::I64 => {
                    let v = buf
                        .chunks_exact(8)
                        .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")))
                        .collect();
                    out.i64s.insert(spec.name, v);
                }
                Dtype::U8 => {
                    out.f32s
                        .insert(spec.name, buf.iter().map(|v| *v as f32).collect());
                }
                other => unreachable!("no training array is {other:?}"),
            }
        }
        out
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

/// Decoded images kept in memory while they fit a budget: the resized
/// inputs when samples are read as written, the decoded RGB when they are
/// augmented on the fly (every epoch warps them anew).
pub struct ImageCache {
    slots: Vec<std::sync::OnceLock<Vec<f32>>>,
    rgb: Vec<std::sync::OnceLock<(u32, u32, Vec<u8>)>>,
    capacity: usize,
}

impl ImageCache {
    /// Caches all `n` frames when they take at most `budget_bytes`
    /// (`frame_bytes` each).
    pub fn new(n: usize, frame_bytes: usize, budget_bytes: usize) -> ImageCache {
        let fits = n * frame_bytes <= budget_bytes;
        ImageCache {
            slots: (0..n).map(|_| std::sync::OnceLock::new()).collect(),
            rgb: (0..n).map(|_| std::sync::OnceLock::new()).collect(),
            capacity: if fits { n } else { 0 },
        }
    }

    fn get_rgb(
        &self,
        i: usize,
        load: impl FnOnce() -> anyhow::Result<(u32, u32, Vec<u8>)>,
    ) -> anyhow::Result<(u32, u32, Vec<u8>)> {
        if self.capacity == 0 {
            return load();
        }
        if let Some(v) = self.rgb[i].get() {
            return Ok(v.clone());
        }
        let v = load()?;
        let _ = self.rgb[i].set(v.clone());
        Ok(v)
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
    use kitti_prep::geometry::projection::Divisor;
    use kitti_prep::targets::build::write_targets;
    use kitti_prep::targets::settings::TargetsJob;

    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/kitti")
    }

    /// Targets of the six fixture frames at 160x48, written by the library.
    fn make_targets(out: &Path) -> PathBuf {
        let mut job = TargetsJob::new(fixtures(), "trainval", out);
        job.settings.resolution = (160, 48);
        write_targets(&job).unwrap();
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
        let cache = ImageCache::new(set.len(), 4 * 3 * 160 * 48, 1 << 30);
        let (images, cams, t) = set
            .batch(&[3, 0], &cache, None, &Device::Cpu, DType::F32)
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
            .batch(&[3, 0], &cache, None, &Device::Cpu, DType::F32)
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

    /// A flipped sample's targets, encoded on the fly, decode back to the
    /// mirrored 3D boxes: the centre through the sample's affine and its
    /// (mirrored) calib at the depth target lands on `(-x, y - h/2, z)`,
    /// and alpha with the ray gives `pi - ry`.
    #[test]
    fn a_flipped_samples_targets_decode_to_the_mirrored_boxes() {
        use kitti_prep::geometry::angles::{angle_diff, heading_from_bin, ry_from_alpha};
        use kitti_prep::geometry::augment::mirror_angle;
        use kitti_prep::geometry::Camera;
        let tmp = tempfile::tempdir().unwrap();
        make_targets(tmp.path());
        let set = TargetSet::open(tmp.path(), &fixtures()).unwrap();
        let aug = Augmenter::open(&set, &fixtures(), 0).unwrap();
        assert_eq!(aug.cfg.input, (160, 48));
        let mut decoded = 0;
        for i in 0..set.len() {
            let (labels, _, size) = &aug.frames[i];
            for scale in [1.0, 0.8] {
                let sample = SampleSpec {
                    augment: Augment {
                        flip: true,
                        scale,
                        shift: (size.0 as f64 * 0.05, 0.0),
                        output: set.input,
                    },
                    convention: DepthConvention::Geometric,
                };
                let a = aug.arrays(i, &sample);
                let p: Vec<f64> = a.f32s["calib"].iter().map(|v| *v as f64).collect();
                let cam = Camera::from_row_major(&p.try_into().unwrap(), Divisor::Homogeneous);
                let m = &a.f32s["affine"];
                let (s, tx, ty) = (m[0] as f64, m[2] as f64, m[5] as f64);
                let kept: Vec<_> = {
                    let cfg = &aug.cfg;
                    let objects: Vec<_> = labels.objects().collect();
                    let calib = &aug.frames[i].1;
                    let frame_cam = calib.camera(Divisor::Homogeneous).unwrap();
                    kitti_prep::targets::encode::encode_sample(
                        &objects, &frame_cam, calib, *size, cfg, &sample,
                    )
                    .into_iter()
                    .zip(objects)
                    .filter(|(t, _)| t.slot.is_some())
                    .map(|(t, (_, l))| (t.slot.unwrap(), l.clone()))
                    .collect()
                };
                for (slot, label) in kept {
                    let idx = a.i64s["indices"][slot];
                    let (c, r) = ((idx % 40) as f64, (idx / 40) as f64);
                    let x = (c + a.f32s["offset_3d"][slot * 2] as f64) * 4.0;
                    let y = (r + a.f32s["offset_3d"][slot * 2 + 1] as f64) * 4.0;
                    let z = a.f32s["depth"][slot] as f64;
                    let centre = cam.back_project((x - tx) / s, (y - ty) / s, z);
                    assert!(
                        (centre.x + label.x).abs() < 2e-3,
                        "{} vs {}",
                        centre.x,
                        -label.x
                    );
                    assert!((centre.y - (label.y - label.h / 2.0)).abs() < 2e-3);
                    assert!((z - label.z).abs() < 1e-4);
                    let alpha = heading_from_bin(
                        a.i64s["heading_bin"][slot] as usize,
                        a.f32s["heading_res"][slot] as f64,
                    );
                    let ry = ry_from_alpha(alpha, centre.x, centre.z);
                    // alpha is written with 2 decimals in the labels.
                    assert!(angle_diff(ry, mirror_angle(label.ry)) < 0.02, "{ry}");
                    decoded += 1;
                }
            }
        }
        assert!(decoded >= 10, "{decoded}");
        // A batch of augmented samples is drawn per epoch and seeded.
        let cache = ImageCache::new(set.len(), 3 * 1242 * 375, 1 << 30);
        let draw = |epoch| {
            set.batch(
                &[3, 0],
                &cache,
                Some((&aug, epoch)),
                &Device::Cpu,
                DType::F32,
            )
            .unwrap()
        };
        let (a, _, ta) = draw(1);
        let (b, _, tb) = draw(1);
        let diff = |x: &Tensor, y: &Tensor| -> f32 {
            (x - y)
                .unwrap()
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar()
                .unwrap()
        };
        assert_eq!(diff(&a, &b), 0.0);
        assert_eq!(diff(&ta.heatmap, &tb.heatmap), 0.0);
        let epochs_differ = (2..8).any(|e| diff(&a, &draw(e).0) > 0.0);
        assert!(epochs_differ);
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
