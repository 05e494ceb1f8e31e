//! `kitti-prep targets`: heatmaps, per-object regression targets and the
//! paper's geometric depth maps, as `.npy` arrays plus an object table.

use std::path::PathBuf;

use clap::Args;

use super::args::{DatasetArgs, ImageSizeArgs};
use super::Outcome;
use crate::geometry::augment::DepthConvention;
use crate::geometry::projection::ClipMode;
use crate::kitti::repair::BoxSource;
use crate::kitti::ObjectClass;
use crate::targets::build::write_targets;
use crate::targets::encode::{CellRounding, CenterMode, MeanSizes};
use crate::targets::settings::{AugmentCopies, TargetSettings, TargetsJob};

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
    /// matter for KITTI's names. Default: the profile's (kitti:
    /// Pedestrian,Car,Cyclist).
    #[arg(
        long,
        value_name = "CLASS,...",
        value_parser = crate::kitti::label::parse_class_option,
        value_delimiter = ','
    )]
    pub classes: Option<Vec<ObjectClass>>,

    /// Heatmap centre: the projected 3D centre or the 2D box centre.
    #[arg(long, value_enum, default_value_t = CenterMode::Projected3d)]
    pub center: CenterMode,

    /// 2D ground truth: the projected 3D box (as fix-boxes writes it) or the
    /// annotated box.
    #[arg(long, value_enum, default_value_t = BoxSource::Projected)]
    pub boxes: BoxSource,

    /// Regression slots per frame.
    #[arg(long, default_value_t = 50)]
    pub max_objects: usize,

    /// Keep objects with lo <= z <= hi, in metres, written `lo-hi` as every
    /// range flag (the `MIN,MAX` form of earlier versions is still read,
    /// with a deprecation note).
    #[arg(long, value_name = "LO-HI", default_value = "2-65", value_parser = parse_depth_range)]
    pub depth_range: (f64, f64),

    /// Class mean sizes for the 3D size residuals.
    #[arg(long, value_enum, default_value_t = MeanSizes::Monodle)]
    pub mean_size: MeanSizes,

    /// How a heatmap centre becomes its cell: floor (a centre left of or
    /// above the map is outside it) or truncate (toward zero, as MonoDLE:
    /// centres in (-1, 0) land on cell 0 and are kept).
    #[arg(long, value_enum, default_value_t = CellRounding::Floor)]
    pub cell_rounding: CellRounding,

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
    #[arg(long, value_enum, default_value_t = ClipMode::Hull)]
    pub clip: ClipMode,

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
    #[arg(long, value_enum, default_value_t = DepthConvention::Geometric, requires = "augment")]
    pub depth_convention: DepthConvention,

    /// Frames encoded per memory-mapped slab (bounds the writer's memory).
    #[arg(long, default_value_t = 64, hide = true)]
    pub batch: usize,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

/// `--depth-range`: the one range syntax `lo-hi`
/// ([`parse_range`](crate::geometry::binning::parse_range)); the `MIN,MAX` of earlier
/// versions is still read, with a one-line deprecation note.
fn parse_depth_range(s: &str) -> Result<(f64, f64), String> {
    match s.split_once(',') {
        Some((lo, hi)) => {
            crate::errln!(
                "note: --depth-range {s}: MIN,MAX is deprecated, write {}-{}",
                lo.trim(),
                hi.trim()
            );
            crate::geometry::binning::parse_range(&format!("{}-{}", lo.trim(), hi.trim()))
        }
        None => crate::geometry::binning::parse_range(s),
    }
}

impl TargetsArgs {
    /// The run these flags ask for (checked by the library when it runs).
    pub fn job(&self) -> anyhow::Result<TargetsJob> {
        let profile = self.dataset.profile()?;
        Ok(TargetsJob {
            root: self.root.clone(),
            split: self.split.clone(),
            out: self.out.clone(),
            settings: TargetSettings {
                resolution: self.resolution,
                stride: self.stride,
                classes: self
                    .classes
                    .clone()
                    .unwrap_or_else(|| profile.heatmap_classes.clone()),
                center: self.center,
                boxes: self.boxes,
                max_objects: self.max_objects,
                depth_range: self.depth_range,
                mean_size: self.mean_size,
                cell_rounding: self.cell_rounding,
                merge_classes: self.merge_classes,
                keep_unknown_difficulty: self.keep_unknown_difficulty,
                clip: self.clip,
                near: self.near,
                profile,
            },
            maps: self.maps,
            augment: (self.augment > 0).then_some(AugmentCopies {
                copies: self.augment,
                seed: self.seed,
                convention: self.depth_convention,
            }),
            image_size: self.sizes.image_size,
            image_sizes: self.sizes.image_sizes.clone(),
            batch: self.batch,
        })
    }
}

pub fn run(args: &TargetsArgs) -> anyhow::Result<Outcome> {
    write_targets(&args.job()?)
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

    /// The flags' defaults are the library's.
    #[test]
    fn the_default_flags_are_the_default_job() {
        assert_eq!(
            parsed(&[]).job().unwrap(),
            TargetsJob::new(".", "train", ".")
        );
    }

    #[test]
    fn flags_become_the_job() {
        let job = parsed(&[
            "--merge-classes",
            "--classes",
            "car,cyclist",
            "--center",
            "2d",
            "--clip",
            "clamp",
            "--augment",
            "3",
            "--seed",
            "7",
            "--depth-range",
            "1-40",
        ])
        .job()
        .unwrap();
        assert_eq!(
            job.settings.classes,
            vec![ObjectClass::CAR, ObjectClass::CYCLIST]
        );
        assert!(job.settings.merge_classes);
        assert_eq!(job.settings.center, CenterMode::Box2d);
        assert_eq!(job.settings.clip, ClipMode::Clamp);
        assert_eq!(job.settings.depth_range, (1.0, 40.0));
        assert_eq!(
            job.augment,
            Some(AugmentCopies {
                copies: 3,
                seed: 7,
                convention: DepthConvention::Geometric
            })
        );
        assert_eq!(parsed(&["--augment", "0"]).job().unwrap().augment, None);
    }
}
