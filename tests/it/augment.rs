//! The augmentation's consistency over the whole shared dataset (all 7481
//! frames, 8 seeded transforms each, the depth conventions in turn): the
//! transformed 3D boxes projected with the transformed P2 land on the
//! transformed 2D geometry to 1e-3 px. And `check-aug` on the fixtures.

use rayon::prelude::*;

use kitti_prep::commands::args::ImageSizeArgs;
use kitti_prep::geometry::augment::{AugmentSampler, DepthConvention};
use kitti_prep::geometry::projection::Divisor;
use kitti_prep::kitti::frame::load_frame;
use kitti_prep::kitti::Dataset;
use kitti_prep::targets::augment::{sample_consistency, seeded_samples};
use kitti_prep::targets::encode::{SampleSpec, TargetConfig};

use crate::common::{run, shared_kitti};

const TOLERANCE_PX: f64 = 1e-3;

#[test]
fn every_shared_frame_stays_consistent_under_seeded_transforms() {
    let Some(root) = shared_kitti("the augmentation consistency check") else {
        return;
    };
    let ds = Dataset::open(&root).unwrap();
    let split = ds.split(None).unwrap();
    assert_eq!(split.ids.len(), 7481);
    let sizes = ImageSizeArgs {
        image_size: None,
        image_sizes: Some(root.join("image_sizes_derived.tsv")),
    }
    .load()
    .unwrap();
    let cfg = TargetConfig::default();
    // Always crop (and flip half the time), so every sample moves.
    let sampler = AugmentSampler {
        crop: 1.0,
        ..Default::default()
    };
    let results: Vec<(usize, usize, f64, Option<String>)> = split
        .ids
        .par_iter()
        .map(|id| {
            let f = load_frame(&ds, id, &sizes);
            let parts = f.parts().unwrap_or_else(|e| panic!("{id}: {e:?}"));
            let cam = parts.calib.camera(Divisor::Homogeneous).unwrap();
            let labels: Vec<_> = parts.labels.objects().collect();
            let (mut objects, mut flips, mut worst, mut bad) = (0, 0, 0.0f64, None);
            let augments = seeded_samples(&sampler, 12, id, parts.size, cfg.input, 8);
            for (k, augment) in augments.into_iter().enumerate() {
                flips += augment.flip as usize;
                // The conventions take turns (the check costs 50 s in a
                // debug build as it is).
                let convention = [DepthConvention::Geometric, DepthConvention::Monodle][k % 2];
                {
                    let sample = SampleSpec {
                        augment,
                        convention,
                    };
                    for c in
                        sample_consistency(&labels, &cam, parts.calib, parts.size, &cfg, &sample)
                    {
                        objects += 1;
                        worst = worst.max(c.worst());
                        if c.worst() > TOLERANCE_PX && bad.is_none() {
                            bad = Some(format!("{id} line {}: {sample:?}: {c:?}", c.line));
                        }
                    }
                }
            }
            (objects, flips, worst, bad)
        })
        .collect();
    let objects: usize = results.iter().map(|r| r.0).sum();
    let flips: usize = results.iter().map(|r| r.1).sum();
    let worst = results.iter().map(|r| r.2).fold(0.0, f64::max);
    let bad: Vec<&String> = results.iter().filter_map(|r| r.3.as_ref()).collect();
    eprintln!("{objects} objects checked, {flips} flipped samples, worst {worst:e} px");
    assert!(
        bad.is_empty(),
        "{} frames off, first: {}",
        bad.len(),
        bad[0]
    );
    // Every non-DontCare object with a volume of 7481 frames, 8 samples;
    // about half the samples flipped.
    assert!(objects > 7481 * 8, "{objects}");
    assert!(
        (flips as f64 / (7481.0 * 8.0) - 0.5).abs() < 0.02,
        "{flips}"
    );
}

#[test]
fn check_aug_passes_on_the_fixtures_and_names_its_counts() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/kitti");
    let r = run(["check-aug", fixtures.to_str().unwrap(), "--copies", "4"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stdout.contains("check-aug: 6 frames, 24 samples"),
        "{}",
        r.stdout
    );
    // A tolerance no float arithmetic meets: every object is reported, at
    // its label line, and the exit status says so.
    let r = run([
        "check-aug",
        fixtures.to_str().unwrap(),
        "--augment",
        "flip,scale=0.8,shift=30,-5",
        "--tolerance",
        "0",
    ]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(
        r.stdout
            .contains("label_2/000000.txt:1: error[augment_consistency]"),
        "{}",
        r.stdout
    );
}
