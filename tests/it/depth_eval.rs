//! `kitti-prep depth-eval` (depth errors per range), `eval --depth-ranges`
//! and `eval --oracle`, run as a binary on hand-made frames and on the
//! shared val split.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::common::{fixture_dataset, run, shared_kitti};

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() < 1e-9, "{what}: {a} != {b}");
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// A label line: class, 2D box, 3D size and position (rotation and alpha
/// 0, not truncated, not occluded).
fn line(class: &str, bbox: [f64; 4], hwl: [f64; 3], xyz: [f64; 3]) -> String {
    format!(
        "{class} 0.00 0 0.00 {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} 0.00",
        bbox[0], bbox[1], bbox[2], bbox[3], hwl[0], hwl[1], hwl[2], xyz[0], xyz[1], xyz[2]
    )
}

/// One frame (000003's calibration) with four cars: three counted at z = 5,
/// 12 and 25 m, and one at 8 m only 20 px tall (MonoDLE's loader, hence
/// the default object set, leaves it out), plus a pedestrian; and its
/// results: the first two cars found at 5.5 and 10.8 m (boxes as the
/// labels'), the third only by a box of 2D IoU 0.4, the short car at 9 m.
fn small_dataset(root: &Path) -> (PathBuf, PathBuf) {
    fixture_dataset(root, &["000003"]);
    let labels = root.join("training/label_2");
    let a = [100.0, 150.0, 200.0, 200.0];
    let b = [300.0, 150.0, 400.0, 200.0];
    let c = [500.0, 150.0, 600.0, 200.0];
    let short = [700.0, 150.0, 800.0, 170.0];
    let hwl = [1.5, 1.6, 4.0];
    let gt = [
        line("Car", a, hwl, [-5.0, 1.7, 5.0]),
        line("Car", b, hwl, [-1.0, 1.7, 12.0]),
        line("Car", c, hwl, [1.0, 1.7, 25.0]),
        line("Car", short, hwl, [4.0, 1.7, 8.0]),
        line(
            "Pedestrian",
            [900.0, 150.0, 920.0, 200.0],
            [1.7, 0.6, 0.8],
            [6.0, 1.7, 9.0],
        ),
    ];
    std::fs::write(labels.join("000003.txt"), gt.join("\n") + "\n").unwrap();
    let pred = root.join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    // Box of IoU 0.4 with c: [500, 600] x [150, 200] against [500, 540] x
    // [150, 200] is 40 / 100.
    let c_weak = [500.0, 150.0, 540.0, 200.0];
    let dets = [
        line("Car", a, hwl, [-5.0, 1.7, 5.5]) + " 0.9",
        line("Car", b, hwl, [-1.0, 1.7, 10.8]) + " 0.8",
        line("Car", c_weak, hwl, [1.0, 1.7, 25.0]) + " 0.7",
        line("Car", short, hwl, [4.0, 1.7, 9.0]) + " 0.6",
    ];
    std::fs::write(pred.join("000003.txt"), dets.join("\n") + "\n").unwrap();
    (labels, pred)
}

#[test]
fn hand_computed_metrics_and_unpaired_objects_count_only_in_count() {
    let dir = tempfile::tempdir().unwrap();
    let (labels, pred) = small_dataset(dir.path());
    let r = run([
        "depth-eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--ranges",
        "0-10,0-20,0-30",
        "--format",
        "json",
    ]);
    r.expect_code(0);
    let v = r.json();
    let car = &v["Car"];
    // 0-10: the car at 5 m, predicted 5.5: absRel 10 %, sqRel 1 %, SILog 0
    // (one value), iRMSE |1000/5.5 - 1000/5| 1/km.
    let r10 = &car["0-10"];
    assert_eq!(
        (r10["count"].as_u64(), r10["matched"].as_u64()),
        (Some(1), Some(1))
    );
    close(num(&r10["abs_rel"]), 10.0, "absRel 0-10");
    close(num(&r10["sq_rel"]), 1.0, "sqRel 0-10");
    close(num(&r10["silog"]), 0.0, "SILog 0-10");
    close(num(&r10["irmse"]), 200.0 - 1000.0 / 5.5, "iRMSE 0-10");
    // 0-20 and 0-30: the cars at 5 and 12 m (5.5 and 10.8: +10 %, -10 %);
    // the car at 25 m counts in 0-30 but is unpaired (IoU 0.4).
    let d = [1.1f64.ln(), 0.9f64.ln()];
    let mean = (d[0] + d[1]) / 2.0;
    let silog = 100.0 * (((d[0] - mean).powi(2) + (d[1] - mean).powi(2)) / 2.0).sqrt();
    let inv: [f64; 2] = [1000.0 / 5.5 - 200.0, 1000.0 / 10.8 - 1000.0 / 12.0];
    let irmse = ((inv[0] * inv[0] + inv[1] * inv[1]) / 2.0).sqrt();
    for (key, count) in [("0-20", 2), ("0-30", 3)] {
        let e = &car[key];
        assert_eq!(e["count"].as_u64(), Some(count), "{key}");
        assert_eq!(e["matched"].as_u64(), Some(2), "{key}");
        close(num(&e["abs_rel"]), 10.0, key);
        close(num(&e["sq_rel"]), 1.0, key);
        close(num(&e["silog"]), silog, key);
        close(num(&e["irmse"]), irmse, key);
    }
    // No pedestrian detection: counted, no metrics.
    let ped = &v["Pedestrian"]["0-10"];
    assert_eq!(
        (ped["count"].as_u64(), ped["matched"].as_u64()),
        (Some(1), Some(0))
    );
    assert!(ped["silog"].is_null() && ped["abs_rel"].is_null());

    // Every car object: the short one (8 m, predicted 9) joins 0-10.
    let r = run([
        "depth-eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--classes",
        "car",
        "--objects",
        "all",
        "--ranges",
        "0-10",
        "--format",
        "json",
    ]);
    r.expect_code(0);
    let e = &r.json()["Car"]["0-10"];
    assert_eq!(
        (e["count"].as_u64(), e["matched"].as_u64()),
        (Some(2), Some(2))
    );
    close(
        num(&e["abs_rel"]),
        100.0 * (0.1 + 0.125) / 2.0,
        "absRel with all objects",
    );

    // The text table has the paper's layout, and --out writes the rows.
    let out = dir.path().join("rows");
    let r = run([
        "depth-eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--classes",
        "Car",
        "--ranges",
        "0-10,0-20,0-30",
        "--out",
        out.to_str().unwrap(),
    ]);
    r.expect_code(0);
    assert!(r.stdout.contains("Depth Range"), "{}", r.stdout);
    let row10 = r.stdout.lines().find(|l| l.starts_with("0-10m")).unwrap();
    let cells: Vec<&str> = row10.split_whitespace().collect();
    assert_eq!(cells[..5], ["0-10m", "1", "1", "0.00", "10.00"]);
    let csv = std::fs::read_to_string(out.join("depth_objects.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "frame,class,line,z_gt,det_line,fit,z_pred,depth_error"
    );
    assert_eq!(lines.len(), 4, "{csv}");
    assert!(
        lines[1].starts_with("000003,Car,1,5,1,1,5.5,0.5"),
        "{}",
        lines[1]
    );
    assert!(lines[3].starts_with("000003,Car,3,25,,,,"), "{}", lines[3]);
    assert!(out.join("depth_objects.parquet").is_file());
}

#[test]
fn centre_matching_pairs_by_the_projected_centre() {
    let dir = tempfile::tempdir().unwrap();
    fixture_dataset(dir.path(), &["000003"]);
    let labels = dir.path().join("training/label_2");
    // Frame 000003's car (13.22 m), and a detection at 14 m whose 2D box
    // misses it entirely but whose 3D centre projects into its box.
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(
        pred.join("000003.txt"),
        "Car 0.00 0 1.55 0.00 0.00 20.00 20.00 1.57 1.73 4.15 1.00 1.75 14.00 1.62 0.9\n",
    )
    .unwrap();
    let go = |matching: &str| {
        let r = run([
            "depth-eval",
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--classes",
            "Car",
            "--ranges",
            "0-40",
            "--match",
            matching,
            "--format",
            "json",
        ]);
        r.expect_code(0);
        r.json()["Car"]["0-40"].clone()
    };
    assert_eq!(go("iou2d")["matched"].as_u64(), Some(0));
    let e = go("centre");
    assert_eq!(e["matched"].as_u64(), Some(1));
    close(num(&e["abs_rel"]), 100.0 * (14.0 - 13.22) / 13.22, "absRel");
}

#[test]
fn pred_depths_rows_replace_detections_and_bad_rows_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (labels, _) = small_dataset(dir.path());
    let table = dir.path().join("depths.csv");
    std::fs::write(
        &table,
        "frame,line,class,z_gt,z_pred\n000003,1,Car,5,5.5\n000003,3,Car,25,20\n",
    )
    .unwrap();
    let args = |t: &Path| {
        vec![
            "depth-eval".to_string(),
            "--gt".into(),
            labels.to_str().unwrap().into(),
            "--pred-depths".into(),
            t.to_str().unwrap().into(),
            "--classes".into(),
            "Car".into(),
            "--ranges".into(),
            "0-30".into(),
            "--format".into(),
            "json".into(),
        ]
    };
    let r = run(args(&table));
    r.expect_code(0);
    let e = &r.json()["Car"]["0-30"];
    assert_eq!(
        (e["count"].as_u64(), e["matched"].as_u64()),
        (Some(3), Some(2))
    );
    close(num(&e["abs_rel"]), 100.0 * (0.1 + 0.2) / 2.0, "absRel");

    // A row whose line holds another class, a bad number: named, exit 1.
    std::fs::write(
        &table,
        "frame,line,class,z_gt,z_pred\n000003,5,Car,9,9\n000003,1,Car,5,x\n000003,2,Car,12,12\n",
    )
    .unwrap();
    let r = run(args(&table));
    r.expect_code(1);
    let t = table.display().to_string();
    assert!(
        r.stderr
            .contains(&format!("{t}:2: error[depth_table]: field line:")),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("Pedestrian"), "{}", r.stderr);
    assert!(
        r.stderr
            .contains(&format!("{t}:3: error[depth_table]: field z_pred:")),
        "{}",
        r.stderr
    );
    assert_eq!(r.json()["Car"]["0-30"]["matched"].as_u64(), Some(1));

    // Neither source, or both: a usage error.
    run(["depth-eval", "--gt", labels.to_str().unwrap()]).expect_code(2);
    let bad_range = run([
        "depth-eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred-depths",
        table.to_str().unwrap(),
        "--ranges",
        "30-10",
    ]);
    bad_range.expect_code(2);
    assert!(bad_range.stderr.contains("lo < hi"), "{}", bad_range.stderr);
}

/// The val split's ids.
fn val_ids(root: &Path) -> Vec<String> {
    std::fs::read_to_string(root.join("ImageSets/val.txt"))
        .unwrap()
        .split_whitespace()
        .map(str::to_owned)
        .collect()
}

/// P2 of a calib file, row-major.
fn p2_of(calib: &Path) -> [f64; 12] {
    let text = std::fs::read_to_string(calib).unwrap();
    let values: Vec<f64> = text
        .lines()
        .find_map(|l| l.strip_prefix("P2:"))
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    values.try_into().unwrap()
}

/// The val labels of cars as detections (score 1), each line's 15 fields
/// first passed through `change(fields, p2)`.
fn val_cars_as_predictions(root: &Path, out: &Path, change: &dyn Fn(&mut [f64; 15], &[f64; 12])) {
    std::fs::create_dir_all(out).unwrap();
    for id in val_ids(root) {
        let text =
            std::fs::read_to_string(root.join(format!("training/label_2/{id}.txt"))).unwrap();
        let p2 = p2_of(&root.join(format!("training/calib/{id}.txt")));
        let mut written = String::new();
        for l in text.lines() {
            let t: Vec<&str> = l.split_whitespace().collect();
            if t.first() != Some(&"Car") {
                continue;
            }
            let mut f = [0.0; 15];
            for (k, v) in t[1..].iter().enumerate() {
                f[k + 1] = v.parse().unwrap();
            }
            change(&mut f, &p2);
            let fields: Vec<String> = f[1..].iter().map(|v| format!("{v:.6}")).collect();
            written.push_str(&format!("Car {} 1.0\n", fields.join(" ")));
        }
        std::fs::write(out.join(format!("{id}.txt")), written).unwrap();
    }
}

#[test]
fn shared_val_car_counts_are_the_papers_and_exact_or_scaled_depths_give_closed_forms() {
    let Some(root) = shared_kitti("depth-eval on the shared val split") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let labels = root.join("training/label_2");
    let exact = dir.path().join("exact");
    val_cars_as_predictions(&root, &exact, &|_, _| {});
    // z is field 13 of the 15 (0: type).
    let scaled = dir.path().join("scaled");
    val_cars_as_predictions(&root, &scaled, &|f, _| f[13] *= 1.1);
    let go = |pred: &Path| {
        let r = run([
            "depth-eval",
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--split",
            "val",
            "--classes",
            "Car",
            "--format",
            "json",
        ]);
        r.expect_code(0);
        r.json()
    };
    // The seed paper's Num. column: 867, 4236, 7379, 9797 of 11,178 val cars.
    let e = go(&exact);
    let counts = [
        ("0-10", 867),
        ("0-20", 4236),
        ("0-30", 7379),
        ("0-40", 9797),
    ];
    for (key, n) in counts {
        let r = &e["Car"][key];
        assert_eq!(r["count"].as_u64(), Some(n), "{key}");
        assert_eq!(r["matched"].as_u64(), Some(n), "{key}");
        for m in ["silog", "abs_rel", "sq_rel", "irmse"] {
            assert_eq!(num(&r[m]), 0.0, "{key} {m}");
        }
    }
    let s = go(&scaled);
    for (key, n) in counts {
        let r = &s["Car"][key];
        assert_eq!(r["matched"].as_u64(), Some(n), "{key}");
        assert!(num(&r["silog"]).abs() < 1e-9, "{key}: SILog {}", r["silog"]);
        // z is written with 6 decimals: 1.1 z to within 5e-7 m.
        assert!(
            (num(&r["abs_rel"]) - 10.0).abs() < 1e-5,
            "{key}: {}",
            r["abs_rel"]
        );
        assert!(
            (num(&r["sq_rel"]) - 1.0).abs() < 1e-5,
            "{key}: {}",
            r["sq_rel"]
        );
    }
    // The total: every counted car of the val split.
    let r = run([
        "depth-eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        exact.to_str().unwrap(),
        "--split",
        "val",
        "--classes",
        "Car",
    ]);
    r.expect_code(0);
    assert!(
        r.stdout.contains("Car: 11178 objects, 11178 paired"),
        "{}",
        r.stdout
    );
}

/// 3D AP|R40 (and BEV) of Car at IoU 0.7 for every difficulty, plain and
/// with each oracle.
fn car_3d(v: &Value, metric: &str) -> Vec<f64> {
    v["Car"][metric]["0.7"]["ap40"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect()
}

#[test]
fn shared_val_oracles_undo_what_was_perturbed() {
    let Some(root) = shared_kitti("eval --oracle on the shared val split") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let labels = root.join("training/label_2");
    // Centres moved along their viewing ray (through P2's camera centre)
    // to 1.1 times their depth: the 2D boxes and projections stay.
    let on_ray = dir.path().join("on_ray");
    val_cars_as_predictions(&root, &on_ray, &|f, p| {
        let tz = p[11];
        let ty = (p[7] - p[6] * tz) / p[5];
        let tx = (p[3] - p[1] * ty - p[2] * tz) / p[0];
        let eye = [-tx, -ty, -tz];
        let (h, x, y, z) = (f[8], f[11], f[12], f[13]);
        let c = [x, y - h / 2.0, z];
        let s = (1.1 * z - eye[2]) / (z - eye[2]);
        let moved: Vec<f64> = (0..3).map(|k| eye[k] + s * (c[k] - eye[k])).collect();
        f[11] = moved[0];
        f[12] = moved[1] + h / 2.0;
        f[13] = moved[2];
    });
    // Dimensions perturbed (h, w, l are fields 8, 9, 10).
    let dims = dir.path().join("dims");
    val_cars_as_predictions(&root, &dims, &|f, _| {
        f[8] *= 1.15;
        f[9] *= 0.85;
        f[10] *= 1.2;
    });
    // Heading perturbed (alpha field 3, rotation_y field 14).
    let heading = dir.path().join("heading");
    val_cars_as_predictions(&root, &heading, &|f, _| {
        f[3] += 0.5;
        f[14] += 0.5;
    });
    let go = |pred: &Path, oracle: &str| {
        let r = run([
            "eval",
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--split",
            "val",
            "--classes",
            "Car",
            "--oracle",
            oracle,
            "--format",
            "json",
        ]);
        r.expect_code(0);
        r.json()
    };
    let all_100 = |v: &[f64], what: &str| {
        for x in v {
            assert!((x - 100.0).abs() < 1e-9, "{what}: {v:?}");
        }
    };
    let below = |v: &[f64], limit: f64, what: &str| {
        assert!(v.iter().all(|&x| x < limit), "{what}: {v:?}");
    };
    let v = go(&on_ray, "depth,location,dims");
    below(&car_3d(&v, "3d"), 50.0, "on the ray, plain");
    all_100(
        &car_3d(&v["oracle"]["depth"], "3d"),
        "on the ray, oracle depth 3D",
    );
    all_100(
        &car_3d(&v["oracle"]["depth"], "bev"),
        "on the ray, oracle depth BEV",
    );
    all_100(
        &car_3d(&v["oracle"]["location"], "3d"),
        "on the ray, oracle location",
    );
    below(
        &car_3d(&v["oracle"]["dims"], "3d"),
        50.0,
        "on the ray, oracle dims",
    );
    // The 2D boxes, scores and alphas are the detections' own: 2D and AOS
    // stay those of the plain run.
    for o in ["depth", "location", "dims"] {
        for m in ["2d", "aos"] {
            assert_eq!(v["oracle"][o]["Car"][m], v["Car"][m], "{o} {m}");
        }
    }
    let v = go(&dims, "dims,depth");
    below(&car_3d(&v, "3d"), 90.0, "dims, plain");
    all_100(&car_3d(&v["oracle"]["dims"], "3d"), "dims, oracle dims");
    below(
        &car_3d(&v["oracle"]["depth"], "3d"),
        90.0,
        "dims, oracle depth",
    );
    let v = go(&heading, "heading");
    below(&car_3d(&v, "3d"), 90.0, "heading, plain");
    all_100(
        &car_3d(&v["oracle"]["heading"], "3d"),
        "heading, oracle heading",
    );
    all_100(
        &car_3d(&v["oracle"]["heading"], "aos"),
        "heading, oracle heading AOS",
    );
}

#[test]
fn depth_ranges_overlap_and_follow_the_bins_rule() {
    let Some(root) = shared_kitti("eval --depth-ranges on the shared val split") else {
        return;
    };
    let labels = root.join("training/label_2");
    let pred = root.join("predictions/pointgnn_car_val");
    let r = run([
        "eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--split",
        "val",
        "--classes",
        "Car",
        "--depth-ranges",
        "0-15,0-30,0-1000",
        "--depth-bins",
        "0,15,30",
        "--format",
        "json",
    ]);
    r.expect_code(0);
    let v = r.json();
    let keys: Vec<&String> = v["by_range"].as_object().unwrap().keys().collect();
    assert_eq!(keys.len(), 3);
    // The range (0, 15] is the bin (0, 15]: the same rule.
    assert_eq!(v["by_range"]["0-15"], v["by_depth"]["0-15"]);
    // Every val object lies within 1000 m: that range is the plain run.
    assert_eq!(v["by_range"]["0-1000"]["Car"], v["Car"]);
    // More of the near objects are found: within 15 m scores above within
    // 30 m, which scores above the 15-30 m bin alone (3D, moderate).
    let moderate = |x: &Value| num(&x["Car"]["3d"]["0.7"]["ap40"][1]);
    assert!(moderate(&v["by_range"]["0-30"]) > moderate(&v["by_depth"]["15-30"]));
    assert!(moderate(&v["by_range"]["0-15"]) > moderate(&v["by_range"]["0-30"]));
    let text = run([
        "eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--split",
        "val",
        "--classes",
        "Car",
        "--depth-ranges",
        "0-15",
    ]);
    text.expect_code(0);
    assert!(
        text.stdout.contains("==== depth range (0, 15] m ===="),
        "{}",
        text.stdout
    );
    let bad = run([
        "eval",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--depth-ranges",
        "0-15,0-15",
    ]);
    bad.expect_code(2);
    assert!(bad.stderr.contains("given twice"), "{}", bad.stderr);
}

/// The library's depth evaluation, called without clap on frames read here
/// (labels, results, calibrations), gives the JSON of `kitti-prep
/// depth-eval` on the shared val split and the real detector's results,
/// for the default configuration and for centre matching over the devkit's
/// objects in other ranges; and its text report is the command's.
#[test]
fn the_library_depth_evaluation_is_the_commands() {
    use kitti_prep::eval::depth_eval::{
        evaluate_depths, pair_frames, CountedObjects, DepthEvalConfig, DepthFrame, DepthMatching,
    };
    use kitti_prep::eval::depth_metrics::ZRange;
    use kitti_prep::eval::depth_report::{to_json, to_text, DepthSource};
    use kitti_prep::eval::{detections_of, GroundTruth};
    use kitti_prep::geometry::projection::Divisor;
    use kitti_prep::kitti::calib::parse_calib;
    use kitti_prep::kitti::label::{parse_labels, ScoreField};
    use kitti_prep::kitti::ObjectClass;

    let Some(root) = shared_kitti("the library's depth-eval on the shared val split") else {
        return;
    };
    let labels = root.join("training/label_2");
    let pred = root.join("predictions/pointgnn_car_val");
    let ids = val_ids(&root);
    struct Read {
        gt: Vec<GroundTruth>,
        lines: Vec<usize>,
        dets: Vec<kitti_prep::eval::Detection>,
        det_lines: Vec<usize>,
        cam: kitti_prep::geometry::Camera,
    }
    let read: Vec<Read> = ids
        .iter()
        .map(|id| {
            let f = parse_labels(
                std::fs::read(labels.join(format!("{id}.txt"))).unwrap(),
                ScoreField::Optional,
            );
            let (mut gt, mut lines) = (Vec::new(), Vec::new());
            for (n, l) in f.objects() {
                if let Some(g) = GroundTruth::from_label(l) {
                    gt.push(g);
                    lines.push(n);
                }
            }
            let r = match std::fs::read(pred.join(format!("{id}.txt"))) {
                Ok(bytes) => parse_labels(bytes, ScoreField::Required),
                Err(_) => parse_labels(Vec::new(), ScoreField::Required),
            };
            let (dets, det_lines, problems) = detections_of(&r);
            assert!(problems.is_empty(), "{id}: {problems:?}");
            let calib = std::fs::read(root.join(format!("training/calib/{id}.txt"))).unwrap();
            let cam = parse_calib(&calib)
                .0
                .unwrap()
                .camera(Divisor::Homogeneous)
                .unwrap();
            Read {
                gt,
                lines,
                dets,
                det_lines,
                cam,
            }
        })
        .collect();
    let frames: Vec<DepthFrame> = read
        .iter()
        .map(|r| DepthFrame {
            ground_truth: &r.gt,
            lines: &r.lines,
            detections: &r.dets,
            detection_lines: &r.det_lines,
            camera: Some(&r.cam),
        })
        .collect();
    let cli = |extra: &[&str]| {
        let mut args = vec![
            "depth-eval",
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--split",
            "val",
        ];
        args.extend_from_slice(extra);
        let r = run(args);
        r.expect_code(0);
        r
    };

    let default = DepthEvalConfig::default();
    let e = evaluate_depths(&default, pair_frames(&default, &frames));
    assert!(e.classes[0].paired > 1000, "{:?}", e.classes[0]);
    // Compared as printed: serde_json parses floats to within an ulp, not
    // exactly, so parsed documents could differ where the bytes do not.
    let printed = |v: &Value| serde_json::to_string_pretty(v).unwrap() + "\n";
    assert_eq!(printed(&to_json(&e)), cli(&["--format", "json"]).stdout);
    let text = to_text(
        &e,
        ids.len(),
        "val",
        DepthSource::Results(&pred, default.matching),
        default.objects,
    );
    assert_eq!(text, cli(&[]).stdout);

    let centre = DepthEvalConfig::new(
        &[ObjectClass::CAR, ObjectClass::PEDESTRIAN],
        &[ZRange { lo: 0.0, hi: 15.0 }, ZRange { lo: 5.5, hi: 70.0 }],
        DepthMatching::Centre,
        CountedObjects::Devkit,
    )
    .unwrap();
    let e = evaluate_depths(&centre, pair_frames(&centre, &frames));
    let want = cli(&[
        "--match",
        "centre",
        "--objects",
        "devkit",
        "--classes",
        "Car,Pedestrian",
        "--ranges",
        "0-15,5.5-70",
        "--format",
        "json",
    ])
    .stdout;
    assert_eq!(printed(&to_json(&e)), want);
    let want: Value = serde_json::from_str(&want).unwrap();
    assert!(want["Car"]["5.5-70"]["matched"].as_u64().unwrap() > 1000);
}
