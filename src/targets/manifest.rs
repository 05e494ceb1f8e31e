//! `manifest.json` of a `kitti-prep targets` run, as one typed schema that
//! `targets` writes and `kitti-train` reads (schema `kitti-prep/targets/2`;
//! version 1 had no `options.dataset` and reads the same).
//! Field order is the file's key order.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::encode::{
    merged_onto_car, BoxSource, CellRounding, CenterMode, MeanSizes, TargetConfig,
};
use crate::geometry::augment::{AugmentSampler, DepthConvention};
use crate::geometry::projection::ClipMode;
use crate::kitti::profile::DatasetProfile;

/// The schema name written into every manifest.
pub const SCHEMA: &str = "kitti-prep/targets/2";

/// The whole manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub schema: String,
    pub tool: String,
    pub version: String,
    /// The dataset root as given on the command line.
    pub root: PathBuf,
    pub split: String,
    pub options: TargetOptions,
    /// Heatmap width and height in cells.
    pub output_size: [usize; 2],
    /// Heatmap channel names in order.
    pub classes: Vec<String>,
    /// Frame ids in array order (frame index `i` is `frames[i]`).
    pub frames: Vec<String>,
    pub failed_frames: Vec<FailedFrame>,
    pub arrays: Vec<ArrayRecord>,
    pub objects_csv: String,
    pub objects_parquet: String,
    /// Objects per skip reason (`kept`: objects with a slot).
    pub skipped: BTreeMap<String, usize>,
    /// With `--augment` only (absent from a plain run's manifest): how the
    /// samples were drawn, and each one's parameters. `frames[i]` is then
    /// the frame of sample `i`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentRecord>,
}

/// The augmentation of a `targets --augment` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AugmentRecord {
    /// Samples per frame: sample `i * copies + k` is copy `k` of a frame.
    pub copies: u64,
    pub seed: u64,
    pub depth_convention: DepthConvention,
    /// The distributions the samples were drawn from.
    pub sampler: AugmentSampler,
    /// The mirror's pixel convention.
    pub mirror: String,
    /// The array with the same parameters per sample.
    pub array: String,
    pub samples: Vec<SampleRecord>,
}

/// One sample's augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    pub frame: String,
    pub copy: u64,
    pub flip: bool,
    /// Crop size over image size.
    pub scale: f64,
    /// Crop centre minus image centre, pixels.
    pub shift: [f64; 2],
}

/// The options of the run (keys in alphabetical order, as written since
/// the first schema version).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetOptions {
    pub boxes: BoxSource,
    /// How a centre is assigned its heatmap cell.
    pub cell_rounding: String,
    pub center: CenterMode,
    pub classes: Vec<String>,
    pub clip: ClipMode,
    /// `--dataset`, when not KITTI's (a built-in name or the profile
    /// file as given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<String>,
    pub depth_range: [f64; 2],
    /// The height rule of the difficulty levels.
    pub difficulty_height: String,
    /// `--image-size`, when given.
    pub image_size: Option<[u32; 2]>,
    /// `--image-sizes`, when given.
    pub image_sizes: Option<PathBuf>,
    pub keep_unknown_difficulty: bool,
    pub maps: bool,
    pub max_objects: usize,
    pub mean_size: MeanSizes,
    pub merge_classes: bool,
    pub near: f64,
    /// What projected coordinates are divided by.
    pub projection: String,
    /// Network input width and height.
    pub resolution: [u32; 2],
    pub stride: u32,
}

/// A frame left out, with its errors as printed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedFrame {
    pub frame: String,
    pub problems: Vec<String>,
}

/// One `.npy` file of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArrayRecord {
    pub name: String,
    pub file: String,
    /// numpy's name of the element type (`float32`, ...).
    pub dtype: String,
    /// Full shape, frame axis first.
    pub shape: Vec<usize>,
    pub meaning: String,
}

impl TargetOptions {
    /// The encoder configuration these options were written with, so a
    /// reader (kitti-train's on-the-fly augmentation) re-encodes exactly as
    /// the run did; `Err` names an option it cannot read back.
    pub fn config(&self) -> Result<TargetConfig, String> {
        let profile = self.profile()?;
        let classes = self
            .classes
            .iter()
            .map(|c| {
                profile
                    .class_named(c)
                    .ok_or_else(|| format!("options.classes: '{c}' unknown"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let merged = match (self.merge_classes, merged_onto_car(profile, &classes)) {
            (false, _) => vec![],
            (true, Some(m)) => m,
            (true, None) => {
                return Err("options.merge_classes without Car among the classes".into())
            }
        };
        Ok(TargetConfig {
            input: (self.resolution[0], self.resolution[1]),
            stride: self.stride,
            classes,
            merged,
            center: self.center,
            boxes: self.boxes,
            max_objects: self.max_objects,
            depth_range: (self.depth_range[0], self.depth_range[1]),
            mean_sizes: self.mean_size,
            skip_unknown_difficulty: !self.keep_unknown_difficulty,
            clip: self.clip,
            near: self.near,
            cell_rounding: CellRounding::from_name(&self.cell_rounding).ok_or_else(|| {
                format!("options.cell_rounding: '{}' unknown", self.cell_rounding)
            })?,
            profile,
        })
    }

    /// The profile the run was written under (`options.dataset`, KITTI's
    /// when absent).
    pub fn profile(&self) -> Result<&'static DatasetProfile, String> {
        match &self.dataset {
            None => Ok(DatasetProfile::kitti()),
            Some(spec) => {
                DatasetProfile::resolve(spec).map_err(|e| format!("options.dataset: {e}"))
            }
        }
    }
}

impl Manifest {
    /// The record of array `name`.
    pub fn array(&self, name: &str) -> Option<&ArrayRecord> {
        self.arrays.iter().find(|a| a.name == name)
    }
}
