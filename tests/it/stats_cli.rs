//! `kitti-prep stats` on the hand-made fixture fixtures/stats (see its
//! README for the objects): every expected number below was worked out by
//! hand from the label lines and the pinhole f = 700, c = (600, 180).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const FIXTURE: &str = "fixtures/stats";

fn stats(root: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kitti-prep"))
        .arg("stats")
        .arg(root)
        .args(["--image-size", "1242x375", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn json_run(extra: &[&str]) -> (Value, tempfile::TempDir) {
    let out = tempfile::tempdir().unwrap();
    let mut args = vec!["--split", "trainval", "--format", "json", "--no-plots"];
    args.extend_from_slice(extra);
    let o = stats(Path::new(FIXTURE), out.path(), &args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (serde_json::from_slice(&o.stdout).unwrap(), out)
}

fn rows<'a>(doc: &'a Value, table: &str) -> &'a Vec<Value> {
    doc["tables"][table].as_array().unwrap()
}

fn find(rows: &[Value], pred: impl Fn(&Value) -> bool) -> &Value {
    rows.iter().find(|r| pred(r)).expect("row")
}

fn close(v: &Value, want: f64, tol: f64) -> bool {
    (v.as_f64().unwrap() - want).abs() <= tol
}

#[test]
fn summary_and_difficulty_by_hand() {
    let (doc, _out) = json_run(&[]);
    let summary = rows(&doc, "summary");
    let value = |section: &str, name: &str| {
        find(summary, |r| r["section"] == section && r["name"] == name)["value"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(value("frames", "loaded"), 3.0);
    assert_eq!(value("frames", "failed"), 0.0);
    assert_eq!(value("objects", "objects (not DontCare)"), 6.0);
    assert_eq!(value("objects", "DontCare regions"), 1.0);
    // 3, 3 and 0 objects.
    assert_eq!(value("objects per frame", "mean"), 2.0);
    assert_eq!(value("objects per frame", "median"), 3.0);
    assert_eq!(value("objects per frame", "min"), 0.0);
    assert_eq!(value("objects per frame", "frames without objects"), 1.0);
    assert_eq!(value("image size", "1242x375"), 3.0);
    assert_eq!(value("image size from", "flag"), 3.0);

    let d = rows(&doc, "class_difficulty");
    let counts = |class: &str| {
        let r = find(d, |r| r["class"] == class);
        ["objects", "easy", "moderate", "hard", "unknown"].map(|k| r[k].as_u64().unwrap())
    };
    // Cars: 55 px unoccluded (easy), 55 px occluded 1 (moderate), truncated
    // 0.4 (hard), occluded 3 (unknown).
    assert_eq!(counts("Car"), [4, 1, 1, 1, 1]);
    assert_eq!(counts("Pedestrian"), [1, 1, 0, 0, 0]);
    // 40.92 px, unoccluded: easy.
    assert_eq!(counts("Cyclist"), [1, 1, 0, 0, 0]);
    assert_eq!(counts("all"), [6, 3, 1, 1, 1]);
    // Classes in KITTI order, the total last.
    let order: Vec<&str> = d.iter().map(|r| r["class"].as_str().unwrap()).collect();
    assert_eq!(order, ["Car", "Pedestrian", "Cyclist", "all"]);
}

#[test]
fn depth_tables_by_hand() {
    let (doc, _out) = json_run(&[]);
    let bins = rows(&doc, "depth_bins");
    let car: Vec<(f64, u64)> = bins
        .iter()
        .filter(|r| r["class"] == "Car")
        .map(|r| {
            (
                r["depth_from"].as_f64().unwrap(),
                r["count"].as_u64().unwrap(),
            )
        })
        .collect();
    // z = 12, 20, 21.5, 47.5.
    assert_eq!(car, [(10.0, 1), (20.0, 2), (45.0, 1)]);
    let r = find(bins, |r| r["class"] == "Car" && r["depth_from"] == 20.0);
    assert_eq!(r["depth_to"], 25.0);
    assert!(close(&r["share"], 0.5, 1e-12));

    let p = rows(&doc, "depth_percentiles");
    let all = find(p, |r| r["class"] == "Car" && r["subset"] == "all");
    // Linear interpolation between order statistics of 12, 20, 21.5, 47.5.
    for (k, want) in [
        ("count", 4.0),
        ("mean", 25.25),
        ("min", 12.0),
        ("p05", 13.2),
        ("p25", 18.0),
        ("median", 20.75),
        ("p75", 28.0),
        ("p95", 43.6),
        ("max", 47.5),
        ("within_40m", 0.75),
        ("beyond_45m", 0.25),
    ] {
        assert!(close(&all[k], want, 1e-9), "{k}: {}", all[k]);
    }
    // MonoDLE drops the car occluded 3: 12, 20, 21.5 remain.
    let kept = find(p, |r| r["class"] == "Car" && r["subset"] == "monodle_kept");
    assert_eq!(kept["count"], 3);
    assert!(close(&kept["median"], 20.0, 1e-12));
    assert!(close(&kept["mean"], 53.5 / 3.0, 1e-12));
    assert!(close(&kept["within_40m"], 1.0, 1e-12));
}

#[test]
fn spread_table_by_hand_and_in_the_papers_layout() {
    let (doc, out) = json_run(&["--print-spread", "55", "--spread-heights", "1.49,1.50"]);
    let csv = std::fs::read_to_string(out.path().join("spread_same_h_H.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines,
        [
            "class,h_px,H_m,count,depth_min,depth_max,depth_diff",
            // floor(205.01 - 182.15) = 22, floor(241.98 - 186.73) = 55,
            // floor(241.51 - 185.92) = 55, floor(286.25 - 190.94) = 95.
            "Car,22,1.5,1,47.5,47.5,0.0",
            "Car,55,1.5,2,20.0,21.5,1.5",
            "Car,95,1.5,1,12.0,12.0,0.0",
            "Pedestrian,129,1.8,1,10.0,10.0,0.0",
            "Cyclist,40,1.7,1,30.0,30.0,0.0",
        ]
    );
    let car = &doc["paper_spread"][0];
    assert_eq!(car["class"], "Car");
    assert_eq!(car["avg_H_m"], 1.5);
    let row = &car["rows"][0];
    assert_eq!(row["h_px"], 55);
    assert_eq!(row["avg"]["max"], 21.5);
    assert_eq!(row["avg"]["min"], 20.0);
    assert_eq!(row["avg"]["diff"], 1.5);
    assert!(row["by_H"][0].is_null(), "no car is 1.49 m tall");
    assert_eq!(row["by_H"][1]["count"], 2);
}

#[test]
fn spread_height_alternatives_regroup_the_cars() {
    // Rounded, 55.25 stays 55 but 55.59 becomes 56.
    let (doc, _out) = json_run(&["--spread-rounding", "round"]);
    let t = rows(&doc, "spread_same_h_H");
    let car: Vec<(i64, u64)> = t
        .iter()
        .filter(|r| r["class"] == "Car")
        .map(|r| (r["h_px"].as_i64().unwrap(), r["count"].as_u64().unwrap()))
        .collect();
    assert_eq!(car, [(23, 1), (55, 1), (56, 1), (95, 1)]);
    // Counting rows adds one to every floor.
    let (doc, _out) = json_run(&["--spread-count-rows"]);
    let hs: Vec<i64> = rows(&doc, "spread_same_h_H")
        .iter()
        .filter(|r| r["class"] == "Car")
        .map(|r| r["h_px"].as_i64().unwrap())
        .collect();
    assert_eq!(hs, [23, 56, 96]);
    // The projected boxes: 55.248, 55.593, 95.312 (cut at x = 1241, its
    // height untouched), 22.863 px.
    let (doc, _out) = json_run(&["--spread-box", "projected"]);
    let hs: Vec<i64> = rows(&doc, "spread_same_h_H")
        .iter()
        .filter(|r| r["class"] == "Car")
        .map(|r| r["h_px"].as_i64().unwrap())
        .collect();
    assert_eq!(hs, [22, 55, 95]);
}

#[test]
fn misalignment_by_hand() {
    let (doc, _out) = json_run(&[]);
    let m = rows(&doc, "misalignment");
    // 20-30 m: the car whose annotation is its projection, and the one
    // moved 10 px right: IoU (511.13 - 444.05) / (521.13 - 434.05) of
    // heights 55.59 = 0.7703; x1 shifts 527.0833 - 527.08 and
    // 434.0465 - 444.05.
    let r = find(m, |r| {
        r["by"] == "depth" && r["class"] == "Car" && r["level"] == "20-30"
    });
    assert_eq!(r["count"], 2);
    assert!(close(&r["iou_mean"], (1.0 + 0.770_292) / 2.0, 2e-4));
    assert!(close(&r["x1_mean"], (0.0033 - 10.0035) / 2.0, 1e-4));
    assert!(close(&r["y2_mean"], 0.0, 5e-3));
    // The truncated car (0.4): its projection cut at the image edge
    // matches its annotation.
    let r = find(m, |r| {
        r["by"] == "truncation" && r["class"] == "Car" && r["level"] == "(0.3, 0.5]"
    });
    assert_eq!(r["count"], 1);
    assert!(close(&r["iou_mean"], 1.0, 1e-3));
    let r = find(m, |r| {
        r["by"] == "truncation" && r["class"] == "Car" && r["level"] == "0"
    });
    assert_eq!(r["count"], 3);
}

#[test]
fn formula_errors_and_cases_by_hand() {
    let (doc, _out) = json_run(&[]);
    let e = rows(&doc, "formula_error");
    let get = |class: &str, depth: &str, boxes: &str, variant: &str| {
        find(e, |r| {
            r["class"] == class
                && r["depth"] == depth
                && r["boxes"] == boxes
                && r["variant"] == variant
        })
    };
    // The exact variant inverts the projection of every uncut box.
    for class in ["Car", "Pedestrian", "Cyclist"] {
        let r = get(class, "all", "unclipped", "exact");
        assert!(r["p95"].as_f64().unwrap() < 1e-9, "{class}: {r}");
    }
    assert_eq!(get("Car", "all", "unclipped", "exact")["count"], 3);
    assert_eq!(get("Car", "all", "clipped", "exact")["count"], 1);
    // Eq. 2 for the first car: 700 * 1.5 / (241.9792 - 186.7308) = 19.005 m
    // against z = 20. It is the only unclipped car at 20-30 m besides the
    // moved one, whose projection is the same shape.
    let v2 = get("Car", "20-30", "unclipped", "eq2_v2");
    assert_eq!(v2["count"], 2);
    assert!(v2["median"].as_f64().unwrap() > 0.9);
    // Eq. 1 is exact for cars (top below the camera) but not for the
    // pedestrian, whose top (y - H = -0.1 m) is above the camera.
    assert!(
        get("Car", "all", "unclipped", "eq1_full")["p95"]
            .as_f64()
            .unwrap()
            < 1e-9
    );
    assert!(
        get("Pedestrian", "all", "unclipped", "eq1_full")["median"]
            .as_f64()
            .unwrap()
            > 0.01
    );

    let c = rows(&doc, "formula_cases");
    let car = find(c, |r| r["class"] == "Car");
    assert_eq!(car["case"], "top_below_camera");
    assert_eq!(car["count"], 4);
    assert_eq!(car["with_estimates"], 4);
    assert_eq!(car["unclipped"], 3);
    for class in ["Pedestrian", "Cyclist"] {
        let r = find(c, |r| r["class"] == class);
        assert_eq!(r["case"], "top_above_camera");
        assert_eq!(r["count"], 1);
    }
    assert_eq!(c.len(), 3);
}

#[test]
fn writes_every_table_as_csv_and_parquet_and_the_plots() {
    let out = tempfile::tempdir().unwrap();
    let o = stats(Path::new(FIXTURE), out.path(), &["--split", "trainval"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    for heading in [
        "## 1. Dataset summary",
        "## 2. Depth percentiles",
        "## 3. Depth spread",
        "## 4. Annotated against projected",
        "## 5. Depth formula |error|",
        "## 5. Objects per geometric case",
    ] {
        assert!(text.contains(heading), "missing {heading} in\n{text}");
    }
    assert!(text.contains("| Car | 4 | 1 | 1 | 1 | 1 |"), "{text}");
    for name in [
        "summary",
        "class_difficulty",
        "depth_bins",
        "depth_percentiles",
        "spread_same_h_H",
        "misalignment",
        "formula_error",
        "formula_cases",
    ] {
        let csv = out.path().join(format!("{name}.csv"));
        assert!(
            std::fs::read_to_string(&csv).unwrap().lines().count() > 1,
            "{name}"
        );
        let pq = std::fs::read(out.path().join(format!("{name}.parquet"))).unwrap();
        assert_eq!(&pq[..4], b"PAR1", "{name}.parquet");
        assert_eq!(&pq[pq.len() - 4..], b"PAR1");
    }
    assert_eq!(
        &std::fs::read(out.path().join("objects.parquet")).unwrap()[..4],
        b"PAR1"
    );
    for png in [
        "depth_histogram.png",
        "formula_error_vs_depth.png",
        "misalignment_iou_vs_depth.png",
        "h_vs_z_car.png",
    ] {
        let bytes = std::fs::read(out.path().join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    // No temporary files left behind.
    let leftovers: Vec<PathBuf> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(".tmp."))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_broken_frame_is_reported_and_the_others_still_counted() {
    let data = tempfile::tempdir().unwrap();
    let root = data.path().join("kitti");
    for sub in ["training/label_2", "training/calib", "ImageSets"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    for id in ["000000", "000001", "000002"] {
        for sub in ["label_2", "calib"] {
            std::fs::copy(
                Path::new(FIXTURE).join(format!("training/{sub}/{id}.txt")),
                root.join(format!("training/{sub}/{id}.txt")),
            )
            .unwrap();
        }
    }
    // Line 2 of 000001 gets a bad z.
    let p = root.join("training/label_2/000001.txt");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("47.50", "4x.50");
    std::fs::write(&p, text).unwrap();
    let out = data.path().join("out");
    let o = stats(&root, &out, &["--format", "json"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("000001.txt:2"), "{err}");
    assert!(err.contains("z"), "{err}");
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["frames_failed"], 1);
    let d = rows(&doc, "class_difficulty");
    assert_eq!(find(d, |r| r["class"] == "all")["objects"], 3);
    assert!(out.join("spread_same_h_H.parquet").is_file());
}

#[test]
fn usage_errors_exit_2() {
    let out = tempfile::tempdir().unwrap();
    let o = stats(Path::new(FIXTURE), out.path(), &["--classes", "Car,Bus"]);
    assert_eq!(o.status.code(), Some(2));
    // Any class name parses; the profile's vocabulary decides, and the
    // message lists it.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("'Bus' is not a class of profile kitti") && err.contains("Person_sitting"),
        "{err}"
    );
    // Case does not matter.
    let o = stats(
        Path::new(FIXTURE),
        out.path(),
        &["--classes", "car,CYCLIST", "--no-plots"],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = stats(Path::new(FIXTURE), out.path(), &["--depth-bin", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = stats(
        Path::new(FIXTURE),
        Path::new("fixtures/stats/training/label_2"),
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
}
