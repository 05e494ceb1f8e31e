//! Dumps the targets of fixed augmentations of every frame of a split as
//! JSON lines, for the comparison with MonoDLE's `__getitem__` (see
//! docs/targets.md): `monodle` convention, annotated boxes (MonoDLE's
//! default), MonoDLE's classes. Each transform is given as
//! `flip,scale,fx,fy` with the shift as fractions of the image size.
//!
//! cargo run --example augment_dump -- ROOT SPLIT SIZES_TABLE OUT.jsonl T1 [T2 ...]

use std::io::Write as _;

use kitti_prep::geometry::augment::{Augment, DepthConvention};
use kitti_prep::geometry::projection::Divisor;
use kitti_prep::kitti::calib::parse_calib;
use kitti_prep::kitti::dataset::parse_size_table;
use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::{Dataset, ImageSizes};
use kitti_prep::targets::encode::{encode_sample, BoxSource, SampleSpec, TargetConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::open(std::path::Path::new(&args[1])).expect("dataset root");
    let split = ds.split(Some(&args[2])).expect("split");
    let sizes = ImageSizes {
        table: parse_size_table(
            &std::fs::read_to_string(&args[3]).unwrap(),
            args[3].as_ref(),
        )
        .unwrap(),
        flag: None,
    };
    let transforms: Vec<[f64; 4]> = args[5..]
        .iter()
        .map(|t| {
            let v: Vec<f64> = t.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    let cfg = TargetConfig {
        boxes: BoxSource::Annotated,
        ..TargetConfig::default()
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(&args[4]).unwrap());
    for id in &split.ids {
        let calib = parse_calib(&std::fs::read(ds.calib_path(id)).unwrap())
            .0
            .unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let by_depth = calib.camera(Divisor::Depth).unwrap();
        let labels = parse_labels(
            std::fs::read(ds.label_path(id)).unwrap(),
            ScoreField::Optional,
        );
        let objects: Vec<_> = labels.objects().collect();
        let (size, _) = sizes.size_of(&ds, id).unwrap();
        for (k, t) in transforms.iter().enumerate() {
            let sample = SampleSpec {
                augment: Augment {
                    flip: t[0] != 0.0,
                    scale: t[1],
                    shift: (t[2] * size.0 as f64, t[3] * size.1 as f64),
                    output: cfg.input,
                },
                convention: DepthConvention::Monodle,
            };
            let tr = sample.transform(size);
            let targets = encode_sample(&objects, &cam, &calib, size, &cfg, &sample);
            let kept: Vec<serde_json::Value> = targets
                .iter()
                .zip(&objects)
                .filter(|(t, _)| t.slot.is_some())
                .map(|(t, (_, l))| {
                    // The centre divided by z, as MonoDLE projects it.
                    let [u, v] = by_depth.project(&l.box3d().centre());
                    let (x, y) = tr.apply(u, v);
                    serde_json::json!({
                        "line": t.line,
                        "cls": t.class_id,
                        "cell": [t.cell.0, t.cell.1],
                        "offset_2d": [t.offset_2d.0, t.offset_2d.1],
                        "size_2d": [t.size_2d.0, t.size_2d.1],
                        "offset_3d": [t.offset_3d.0, t.offset_3d.1],
                        "depth": t.depth,
                        "heading_bin": t.heading_bin,
                        "heading_res": t.heading_res,
                        "mask_3d": t.mask_3d as u8,
                        "center_3d_by_depth": [x / 4.0, y / 4.0],
                    })
                })
                .collect();
            let row = serde_json::json!({"frame": id, "transform": k, "size": [size.0, size.1], "kept": kept});
            writeln!(out, "{row}").unwrap();
        }
    }
}
