//! Times only the per-object projection loop of `fix-boxes` (no file I/O),
//! for the comparison with `benches/fix_boxes_reference.py --project-only`.
//!
//! cargo run --release --example projection_bench -- ROOT [SIZES_TABLE]

use std::time::Instant;

use kitti_prep::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::dataset::parse_size_table;
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::repair::fix_box;
use kitti_prep::kitti::{Dataset, ImageSizes, Label};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::open(std::path::Path::new(&args[1])).expect("dataset root");
    let mut sizes = ImageSizes::default();
    if let Some(table) = args.get(2) {
        sizes.table =
            parse_size_table(&std::fs::read_to_string(table).unwrap(), table.as_ref()).unwrap();
    }
    let mut jobs: Vec<(kitti_prep::geometry::Camera, (u32, u32), Label)> = Vec::new();
    for id in ds.frame_ids_on_disk() {
        let calib = parse_calib(&std::fs::read(ds.calib_path(&id)).unwrap())
            .0
            .unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let (size, _) = sizes.size_of(&ds, &id).unwrap();
        let labels = parse_labels(
            std::fs::read(ds.label_path(&id)).unwrap(),
            ScoreField::Optional,
        );
        for (_, l) in labels.objects().filter(|(_, l)| !l.is_dontcare()) {
            jobs.push((cam, size, l.clone()));
        }
    }
    let mut best = f64::INFINITY;
    let mut boxes = 0;
    for _ in 0..5 {
        let t0 = Instant::now();
        boxes = jobs
            .iter()
            .filter(|(cam, size, l)| {
                fix_box(l, cam, *size, ClipMode::Hull, DEFAULT_NEAR_PLANE)
                    .rect
                    .is_some()
            })
            .count();
        best = best.min(t0.elapsed().as_secs_f64());
    }
    eprintln!(
        "projected {} objects ({boxes} boxes) in {:.4} s (best of 5, one thread)",
        jobs.len(),
        best
    );
}
