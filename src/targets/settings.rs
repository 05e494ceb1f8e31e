//! What a user chooses about the targets, as plain values with the
//! defaults of `kitti-prep targets`, and the one place they are checked:
//! [`TargetSettings::encoder`] turns them into the encoder's
//! [`TargetConfig`]. The command builds a [`TargetSettings`] from its flags,
//! the Python package from its keyword arguments, so both refuse the same
//! values with the same messages (which name the options by their flags).

use std::path::PathBuf;

use crate::geometry::augment::DepthConvention;
use crate::geometry::projection::{ClipMode, DEFAULT_NEAR_PLANE};
use crate::kitti::difficulty::MONODLE_DEPTH_RANGE;
use crate::kitti::profile::DatasetProfile;
use crate::kitti::repair::BoxSource;
use crate::kitti::ObjectClass;
use crate::limits::{at_most, MAX_AUGMENT_COPIES, MAX_OBJECT_SLOTS, MAX_RESOLUTION};
use crate::targets::encode::{merged_onto_car, CellRounding, CenterMode, MeanSizes, TargetConfig};

/// The encoder's options (`targets` flags of the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSettings {
    /// Network input `(width, height)` (`--resolution`).
    pub resolution: (u32, u32),
    pub stride: u32,
    /// Heatmap channels in order (`--classes`).
    pub classes: Vec<ObjectClass>,
    pub center: CenterMode,
    pub boxes: BoxSource,
    pub max_objects: usize,
    /// Objects with `lo <= z <= hi` are kept, metres.
    pub depth_range: (f64, f64),
    pub mean_size: MeanSizes,
    pub cell_rounding: CellRounding,
    /// Also draw Van and Truck on the Car channel.
    pub merge_classes: bool,
    pub keep_unknown_difficulty: bool,
    pub clip: ClipMode,
    /// Near plane in metres.
    pub near: f64,
    /// The dataset's conventions (`--dataset`): the classes `classes`
    /// may name, mean sizes, difficulty levels.
    pub profile: &'static DatasetProfile,
}

impl Default for TargetSettings {
    /// What `kitti-prep targets` does without flags.
    fn default() -> Self {
        TargetSettings {
            resolution: (1280, 384),
            stride: 4,
            classes: vec![
                ObjectClass::PEDESTRIAN,
                ObjectClass::CAR,
                ObjectClass::CYCLIST,
            ],
            center: CenterMode::Projected3d,
            boxes: BoxSource::Projected,
            max_objects: 50,
            depth_range: MONODLE_DEPTH_RANGE,
            mean_size: MeanSizes::Monodle,
            cell_rounding: CellRounding::Floor,
            merge_classes: false,
            keep_unknown_difficulty: false,
            clip: ClipMode::Hull,
            near: DEFAULT_NEAR_PLANE,
            profile: DatasetProfile::kitti(),
        }
    }
}

impl TargetSettings {
    /// The encoder configuration, checked: counts bounded, the resolution a
    /// multiple of the stride, classes given, `merge_classes` only with Car.
    pub fn encoder(&self) -> anyhow::Result<TargetConfig> {
        at_most("--max-objects", self.max_objects as u64, MAX_OBJECT_SLOTS)?;
        let (w, h) = self.resolution;
        at_most("--resolution width", w.into(), MAX_RESOLUTION)?;
        at_most("--resolution height", h.into(), MAX_RESOLUTION)?;
        if self.stride == 0 || w % self.stride != 0 || h % self.stride != 0 {
            anyhow::bail!(
                "--resolution {w}x{h} is not a multiple of --stride {}",
                self.stride
            );
        }
        if self.classes.is_empty() {
            anyhow::bail!("--classes is empty");
        }
        let profile = self.profile;
        profile
            .check_classes(&self.classes)
            .map_err(anyhow::Error::msg)?;
        let merged = match (self.merge_classes, merged_onto_car(profile, &self.classes)) {
            (false, _) => vec![],
            (true, Some(m)) => m,
            (true, None) => anyhow::bail!("--merge-classes needs Car among --classes"),
        };
        Ok(TargetConfig {
            input: self.resolution,
            stride: self.stride,
            classes: self.classes.clone(),
            merged,
            center: self.center,
            boxes: self.boxes,
            max_objects: self.max_objects,
            depth_range: self.depth_range,
            mean_sizes: self.mean_size,
            skip_unknown_difficulty: !self.keep_unknown_difficulty,
            clip: self.clip,
            near: self.near,
            cell_rounding: self.cell_rounding,
            profile,
        })
    }
}

/// Seeded augmented copies of every frame (`--augment N --seed S
/// --depth-convention C`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentCopies {
    /// Copies per frame, at least 1 and at most
    /// [`MAX_AUGMENT_COPIES`].
    pub copies: u64,
    pub seed: u64,
    pub convention: DepthConvention,
}

/// A whole `targets` run: which frames, where to, and how.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetsJob {
    /// The dataset root.
    pub root: PathBuf,
    /// A split name (`ImageSets/NAME.txt`) or a file of ids.
    pub split: String,
    /// The split's files go to `out/SPLIT/`.
    pub out: PathBuf,
    pub settings: TargetSettings,
    /// Also write the dense maps.
    pub maps: bool,
    /// `None`: every frame once, as it is.
    pub augment: Option<AugmentCopies>,
    /// `--image-size`: the size of frames without a PNG.
    pub image_size: Option<(u32, u32)>,
    /// `--image-sizes`: a table of sizes by frame id.
    pub image_sizes: Option<PathBuf>,
    /// Frames encoded per memory-mapped slab (bounds the writer's memory);
    /// 0 counts as 1.
    pub batch: usize,
}

impl TargetsJob {
    /// A run of `split` of `root` into `out` with the defaults of
    /// `kitti-prep targets`.
    pub fn new(root: impl Into<PathBuf>, split: &str, out: impl Into<PathBuf>) -> TargetsJob {
        TargetsJob {
            root: root.into(),
            split: split.to_string(),
            out: out.into(),
            settings: TargetSettings::default(),
            maps: false,
            augment: None,
            image_size: None,
            image_sizes: None,
            batch: 64,
        }
    }

    /// The encoder configuration, with every count of the job bounded.
    pub fn encoder(&self) -> anyhow::Result<TargetConfig> {
        if let Some(a) = &self.augment {
            at_most("--augment", a.copies, MAX_AUGMENT_COPIES)?;
        }
        self.settings.encoder()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `show` draws with `TargetConfig::default()`: it must be what the
    /// default settings give.
    #[test]
    fn the_default_settings_give_the_default_encoder() {
        assert_eq!(
            TargetSettings::default().encoder().unwrap(),
            TargetConfig::default()
        );
    }

    #[test]
    fn contradicting_settings_are_refused_naming_the_flags() {
        let err = |f: &dyn Fn(&mut TargetSettings)| {
            let mut s = TargetSettings::default();
            f(&mut s);
            s.encoder().unwrap_err().to_string()
        };
        assert_eq!(
            err(&|s| s.resolution = (1282, 384)),
            "--resolution 1282x384 is not a multiple of --stride 4"
        );
        assert!(err(&|s| s.stride = 0).contains("--stride 0"));
        assert_eq!(err(&|s| s.classes.clear()), "--classes is empty");
        assert!(err(&|s| {
            s.classes = vec![ObjectClass::PEDESTRIAN];
            s.merge_classes = true;
        })
        .contains("needs Car"));
        assert!(err(&|s| s.max_objects = 10_001).contains("--max-objects"));
        assert!(err(&|s| s.resolution = (8196, 384)).contains("--resolution width"));
        let mut merged = TargetSettings {
            classes: vec![ObjectClass::CAR, ObjectClass::CYCLIST],
            merge_classes: true,
            ..TargetSettings::default()
        };
        assert_eq!(
            merged.encoder().unwrap().merged,
            vec![(ObjectClass::VAN, 0), (ObjectClass::TRUCK, 0)]
        );
        merged.merge_classes = false;
        assert!(merged.encoder().unwrap().merged.is_empty());
    }

    #[test]
    fn a_job_bounds_its_augmented_copies() {
        let mut job = TargetsJob::new("root", "train", "out");
        job.augment = Some(AugmentCopies {
            copies: MAX_AUGMENT_COPIES + 1,
            seed: 0,
            convention: DepthConvention::Geometric,
        });
        assert!(job.encoder().unwrap_err().to_string().contains("--augment"));
        job.augment.as_mut().unwrap().copies = MAX_AUGMENT_COPIES;
        assert!(job.encoder().is_ok());
    }
}
