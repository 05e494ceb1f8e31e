//! `kitti-prep check-aug`: checks, on a dataset, that the augmentation
//! keeps the 3D labels, the calibration and the image consistent: for
//! every frame and seeded (or given) transforms, the transformed 3D boxes
//! projected with the transformed P2 against the frame's 2D geometry taken
//! through the image transform ([`sample_consistency`]).

use std::path::PathBuf;

use clap::Args;
use rayon::prelude::*;

use super::args::{parse_augment_spec, AugmentSpec, DatasetArgs, ImageSizeArgs};
use super::Outcome;
use crate::errln;
use crate::geometry::augment::AugmentSampler;
use crate::geometry::augment::DepthConvention;
use crate::geometry::projection::Divisor;
use crate::io::write_stdout;
use crate::kitti::frame::load_frame;
use crate::kitti::Dataset;
use crate::problem::{Problem, Severity};
use crate::targets::augment::{sample_consistency, seeded_samples};
use crate::targets::encode::{SampleSpec, TargetConfig};

/// Check that kitti-prep's augmentation (flip, crop, scale) keeps labels,
/// calibration and image consistent on a dataset.
///
/// For every frame and each of --copies seeded transforms (MonoDLE's
/// sampler, as `targets --augment` and `kitti-train fit` draw them) or the
/// one given by --augment, the transformed 3D box corners and centre are
/// projected with the P2 of the transformed image and compared with the
/// frame's projections taken through the image transform, and with the
/// heatmap centre the targets encode. Every object further off than
/// --tolerance pixels is reported at its label line. Exit status 1 when
/// some object is (or some frame cannot be read), 0 otherwise.
#[derive(Debug, Clone, Args)]
pub struct CheckAugArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Split to check: a name (reads ImageSets/NAME.txt) or a file of ids.
    /// Default: every frame in label_2/.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Seeded transforms per frame.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub copies: u64,

    /// Seed of the transforms.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0)]
    pub seed: u64,

    /// Check this one transform instead of seeded ones:
    /// `flip,scale=S,shift=X,Y` (any part).
    #[arg(long, value_name = "SPEC", value_parser = parse_augment_spec)]
    pub augment: Option<AugmentSpec>,

    /// Depth convention of the samples.
    #[arg(long, value_enum, default_value_t = DepthConvention::Geometric)]
    pub depth_convention: DepthConvention,

    /// Largest accepted distance, in network-input pixels.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "PX",
        default_value_t = 1e-3
    )]
    pub tolerance: f64,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

pub fn run(args: &CheckAugArgs) -> anyhow::Result<Outcome> {
    crate::limits::at_most("--copies", args.copies, crate::limits::MAX_CHECK_COPIES)?;
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        anyhow::bail!(
            "--tolerance {}: not a distance in pixels (a finite number >= 0)",
            args.tolerance
        );
    }
    let (ds, split) =
        Dataset::open_split(&args.root, args.dataset.profile()?, args.split.as_deref())?;
    let cfg = TargetConfig::of_profile(ds.profile);
    if split.ids.is_empty() {
        anyhow::bail!(
            "{}: no frames to check (label_2/ holds no label file)",
            args.root.display()
        );
    }
    let sizes = args.sizes.load()?;
    let sampler = AugmentSampler::default();
    let convention = args.depth_convention;
    // Per frame: (its problems, samples checked, objects checked, worst px).
    let per_frame: Vec<(Vec<Problem>, usize, usize, f64)> = split
        .ids
        .par_iter()
        .map(|id| {
            let f = load_frame(&ds, id, &sizes);
            let Ok(parts) = f.parts() else {
                return (f.errors(), 0, 0, 0.0);
            };
            let cam = parts
                .calib
                .camera(Divisor::Homogeneous)
                .expect("usable frames have P2");
            let labels: Vec<_> = parts.labels.objects().collect();
            let augments = match &args.augment {
                Some(spec) => vec![spec.augment(cfg.input)],
                None => seeded_samples(&sampler, args.seed, id, parts.size, cfg.input, args.copies),
            };
            let (mut problems, mut objects, mut worst) = (Vec::new(), 0, 0.0f64);
            for (k, augment) in augments.iter().enumerate() {
                let sample = SampleSpec {
                    augment: *augment,
                    convention,
                };
                let checked =
                    sample_consistency(&labels, &cam, parts.calib, parts.size, &cfg, &sample);
                objects += checked.len();
                for c in checked {
                    worst = worst.max(c.worst());
                    if c.worst() > args.tolerance {
                        let mut p = Problem::new(
                            Severity::Error,
                            "augment_consistency",
                            Some(&ds.label_path(id)),
                            format!(
                                "sample {k} (flip {}, scale {:.4}, shift {:.2},{:.2}): the \
                                 transformed 3D box lands {:.3e} px from the transformed image \
                                 (corners {:.3e}, bounds {:.3e}, centre {:.3e}, heatmap centre \
                                 {:.3e})",
                                augment.flip,
                                augment.scale,
                                augment.shift.0,
                                augment.shift.1,
                                c.worst(),
                                c.corners,
                                c.bounds,
                                c.centre,
                                c.target_centre
                            ),
                        );
                        p.line = Some(c.line);
                        p.frame = Some(id.clone());
                        problems.push(p);
                    }
                }
            }
            (problems, augments.len(), objects, worst)
        })
        .collect();
    let mut text = String::new();
    let (mut samples, mut objects, mut worst, mut bad) = (0, 0, 0.0f64, 0);
    for (problems, s, o, w) in &per_frame {
        samples += s;
        objects += o;
        worst = worst.max(*w);
        for p in problems {
            bad += 1;
            text.push_str(&format!("{p}\n"));
        }
    }
    text.push_str(&format!(
        "check-aug: {} frames, {samples} samples, {objects} objects checked, worst {worst:.3e} px \
         (tolerance {:e}), {bad} problems\n",
        split.ids.len(),
        args.tolerance
    ));
    write_stdout(&text)?;
    if bad > 0 {
        errln!("check-aug: {bad} problems");
    }
    Ok(if bad == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}
