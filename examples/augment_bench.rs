//! Times one augmented sample per frame on one core, as a trainer draws it:
//! the seeded draw, the transform and every target array (the slabs of a
//! `targets --augment` run, without maps) of each train frame; then, on the
//! frames that have a PNG, the image too (decode, warp to the input,
//! normalise).
//!
//! cargo run --release --example augment_bench -- ROOT SPLIT [SIZES_TABLE]

use std::time::Instant;

use kitti_prep::geometry::augment::{AugmentSampler, DepthConvention};
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::dataset::parse_size_table;
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::{Calib, Dataset, ImageSizes, LabelFile};
use kitti_prep::targets::arrays::{array_specs, encode_into, FrameInput};
use kitti_prep::targets::augment::sample_rng;
use kitti_prep::targets::encode::{SampleSpec, TargetConfig};
use kitti_prep::targets::image::{read_rgb, warp_normalise};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::open(std::path::Path::new(&args[1])).expect("dataset root");
    let split = ds.split(Some(&args[2])).expect("split");
    let mut sizes = ImageSizes::default();
    if let Some(table) = args.get(3) {
        sizes.table =
            parse_size_table(&std::fs::read_to_string(table).unwrap(), table.as_ref()).unwrap();
    }
    let frames: Vec<(String, LabelFile, Calib, (u32, u32))> = split
        .ids
        .iter()
        .map(|id| {
            let calib = parse_calib(&std::fs::read(ds.calib_path(id)).unwrap())
                .0
                .unwrap();
            let labels = parse_labels(
                std::fs::read(ds.label_path(id)).unwrap(),
                ScoreField::Optional,
            );
            let (size, _) = sizes.size_of(&ds, id).unwrap();
            (id.clone(), labels, calib, size)
        })
        .collect();
    let cfg = TargetConfig::default();
    let sampler = AugmentSampler::default();
    let specs: Vec<_> = array_specs(false, true).collect();
    let mut bufs: Vec<Vec<u8>> = specs
        .iter()
        .map(|s| vec![0u8; s.frame_shape(&cfg).iter().product::<usize>() * s.dtype.size()])
        .collect();
    let mut sample_of =
        |epoch: u64, (id, labels, calib, size): &(String, LabelFile, Calib, (u32, u32))| {
            let sample = SampleSpec {
                augment: sampler.sample(&mut sample_rng(0, id, epoch), *size, cfg.input),
                convention: DepthConvention::Geometric,
            };
            for b in bufs.iter_mut() {
                b.fill(0);
            }
            let mut slabs: Vec<&mut [u8]> = bufs.iter_mut().map(|b| b.as_mut_slice()).collect();
            let input = FrameInput {
                labels,
                calib,
                size: *size,
            };
            encode_into(input, &sample, &cfg, &specs, &mut slabs).len()
        };
    let mut best = f64::INFINITY;
    let mut objects = 0;
    for epoch in 0..5 {
        let t0 = Instant::now();
        objects = frames.iter().map(|f| sample_of(epoch, f)).sum::<usize>();
        best = best.min(t0.elapsed().as_secs_f64());
    }
    println!(
        "targets of one augmented sample, {} frames ({objects} label lines), one core: best {:.3} s, {:.4} ms a frame",
        frames.len(),
        best,
        best * 1e3 / frames.len() as f64
    );
    // With the image: the frames that have a PNG.
    let with_png: Vec<_> = frames
        .iter()
        .filter(|f| ds.image_path(&f.0).is_file())
        .collect();
    if with_png.is_empty() {
        return;
    }
    let (w, h) = cfg.input;
    let best_of = |mut f: Box<dyn FnMut(u64) + '_>| {
        let mut best = f64::INFINITY;
        for epoch in 0..5 {
            let t0 = Instant::now();
            f(epoch);
            best = best.min(t0.elapsed().as_secs_f64());
        }
        best * 1e3 / with_png.len() as f64
    };
    let decode = best_of(Box::new(|_| {
        for f in &with_png {
            read_rgb(&ds.image_path(&f.0)).unwrap();
        }
    }));
    let decoded: Vec<_> = with_png
        .iter()
        .map(|f| read_rgb(&ds.image_path(&f.0)).unwrap())
        .collect();
    let warp = best_of(Box::new(|epoch| {
        for (f, (iw, ih, rgb)) in with_png.iter().zip(&decoded) {
            let t = SampleSpec {
                augment: sampler.sample(&mut sample_rng(0, &f.0, epoch), f.3, cfg.input),
                convention: DepthConvention::Geometric,
            }
            .transform(f.3);
            std::hint::black_box(warp_normalise(*iw, *ih, rgb, &t));
        }
    }));
    let whole = best_of(Box::new(|epoch| {
        for f in &with_png {
            let (iw, ih, rgb) = read_rgb(&ds.image_path(&f.0)).unwrap();
            let t = SampleSpec {
                augment: sampler.sample(&mut sample_rng(0, &f.0, epoch), f.3, cfg.input),
                convention: DepthConvention::Geometric,
            }
            .transform(f.3);
            std::hint::black_box(warp_normalise(iw, ih, &rgb, &t));
            sample_of(epoch, f);
        }
    }));
    println!(
        "with the image, {} frames, one core, best of 5: PNG decode {decode:.2} ms, warp to {w}x{h} + normalise {warp:.2} ms, the whole sample (decode, warp, normalise, targets) {whole:.2} ms a frame",
        with_png.len(),
    );
}
