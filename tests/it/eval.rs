//! `kitti-prep eval` run as a binary on fixtures, on the shared val split
//! and on bad result files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

use crate::common::{fixture_ids, shared_kitti};

const BIN: &str = env!("CARGO_BIN_EXE_kitti-prep");
const FIXTURE_LABELS: &str = "fixtures/kitti/training/label_2";

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("eval")
        .args(args)
        .output()
        .expect("binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json_of(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(o)))
}

/// Every (class, metric, iou, sampling) array of the JSON report.
fn all_values(v: &Value) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    for (class, metrics) in v.as_object().unwrap() {
        for (metric, ious) in metrics.as_object().unwrap() {
            for (iou, aps) in ious.as_object().unwrap() {
                for (field, arr) in aps.as_object().unwrap() {
                    for (d, x) in arr.as_array().unwrap().iter().enumerate() {
                        out.push((
                            format!("{class} {metric} {iou} {field} {d}"),
                            x.as_f64().unwrap(),
                        ));
                    }
                }
            }
        }
    }
    out
}

/// Writes every label line of the listed classes as a detection with
/// score 1, moved by `shift` metres in x, y and z.
fn labels_as_predictions(labels: &Path, ids: &[String], out: &Path, shift: f64) {
    std::fs::create_dir_all(out).unwrap();
    for id in ids {
        let text = std::fs::read_to_string(labels.join(format!("{id}.txt"))).unwrap();
        let mut written = String::new();
        for line in text.lines() {
            let t: Vec<&str> = line.split_whitespace().collect();
            if t.len() != 15 || !matches!(t[0], "Car" | "Pedestrian" | "Cyclist") {
                continue;
            }
            let mut fields: Vec<String> = t.iter().map(|s| s.to_string()).collect();
            // x, y, z are fields 11..14.
            for f in &mut fields[11..14] {
                let v: f64 = f.parse().unwrap();
                *f = format!("{:.4}", v + shift);
            }
            written.push_str(&fields.join(" "));
            written.push_str(" 1.0\n");
        }
        std::fs::write(out.join(format!("{id}.txt")), written).unwrap();
    }
}

fn split_ids(file: &Path) -> Vec<String> {
    std::fs::read_to_string(file)
        .unwrap()
        .split_whitespace()
        .map(str::to_owned)
        .collect()
}

#[test]
fn shared_val_labels_as_predictions_give_100_also_with_a_1cm_shift() {
    let Some(root) = shared_kitti("eval on the shared val split") else {
        return;
    };
    let labels = root.join("training/label_2");
    let ids = split_ids(&root.join("ImageSets/val.txt"));
    let dir = tempfile::tempdir().unwrap();
    for (name, shift) in [("exact", 0.0), ("shift", 0.01)] {
        let pred = dir.path().join(name);
        labels_as_predictions(&labels, &ids, &pred, shift);
        let o = run(&[
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--split",
            "val",
            "--format",
            "json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let values = all_values(&json_of(&o));
        // 3 classes x 4 metrics x 2 IoUs x 2 samplings x 3 difficulties.
        assert_eq!(values.len(), 144);
        for (what, v) in values {
            assert!((v - 100.0).abs() < 1e-9, "{name}: {what} = {v}");
        }
    }
}

/// The six fixture frames' labels as detections (score 0), in a temporary
/// folder.
fn fixture_labels_as_predictions() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    labels_as_predictions(Path::new(FIXTURE_LABELS), &fixture_ids(), dir.path(), 0.0);
    dir
}

/// The fixture frames with their own labels as detections. There are few
/// objects (Car: 1 easy, 3 moderate, 3 hard), so the devkit's recall
/// sampling caps AP: with n objects all found at one score, the thresholds
/// list has n entries of precision 1. AP|R40 = (n - 1) / 40 (step 0 is left
/// out); AP|R11, steps 0, 4, ..., 40 of that curve, = 1 / 11 (only step 0
/// is reached); the 11-step variant, with its own n thresholds, n / 11.
#[test]
fn fixture_labels_as_predictions_match_the_hand_computed_sampling() {
    let dir = fixture_labels_as_predictions();
    let pred = dir.path().to_str().unwrap();
    let eval_json = |extra: &[&str]| {
        let mut args = vec!["--gt", FIXTURE_LABELS, "--pred", pred, "--format", "json"];
        args.extend_from_slice(extra);
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        json_of(&o)
    };
    let v = eval_json(&["--r11", "variant-11-steps"]);
    for metric in ["2d", "bev", "3d", "aos"] {
        for iou in ["0.7", "0.5"] {
            let car = &v["Car"][metric][iou];
            let r40: Vec<f64> = car["ap40"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let r11: Vec<f64> = car["ap11"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let expect40 = [0.0, 2.0 / 40.0 * 100.0, 2.0 / 40.0 * 100.0];
            let expect11 = [100.0 / 11.0, 300.0 / 11.0, 300.0 / 11.0];
            for d in 0..3 {
                assert!(
                    (r40[d] - expect40[d]).abs() < 1e-9,
                    "{metric} {iou} {d}: {}",
                    r40[d]
                );
                assert!(
                    (r11[d] - expect11[d]).abs() < 1e-9,
                    "{metric} {iou} {d}: {}",
                    r11[d]
                );
            }
        }
    }
    // By default (--r11 r40-steps), AP|R11 is the mean of steps 0, 4, ...,
    // 40 of the 41-step curve: only step 0 is reached, for every difficulty.
    let steps = eval_json(&[]);
    assert_eq!(steps, eval_json(&["--r11", "r40-steps"]));
    for d in 0..3 {
        let r11 = steps["Car"]["3d"]["0.7"]["ap11"][d].as_f64().unwrap();
        assert!((r11 - 100.0 / 11.0).abs() < 1e-9, "{d}: {r11}");
        assert_eq!(
            steps["Car"]["3d"]["0.7"]["ap40"][d],
            v["Car"]["3d"]["0.7"]["ap40"][d]
        );
    }
    // Read off the whole curve (--recall-points exact), the same perfect
    // detections are not capped: 100 for every Car figure, whatever --r11.
    for r11 in ["variant-11-steps", "r40-steps"] {
        let exact = eval_json(&["--recall-points", "exact", "--r11", r11]);
        let car = all_values(&serde_json::json!({"Car": exact["Car"].clone()}));
        assert_eq!(car.len(), 4 * 2 * 2 * 3);
        for (name, ap) in car {
            assert!((ap - 100.0).abs() < 1e-9, "{name}: {ap}");
        }
    }
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        pred,
        "--recall-points",
        "exact",
        "--classes",
        "car",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("--recall-points exact"), "{text}");
    assert!(
        text.lines().any(|l| l.starts_with("car_detection ")
            && l.contains("AP|R40:")
            && l.contains("100.0000")),
        "{text}"
    );

    // JSON shape: classes, metrics and the IoU keys as written.
    let classes: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(classes.len(), 3);
    for (class, ious) in [
        ("Car", ["0.7", "0.5"]),
        ("Pedestrian", ["0.5", "0.25"]),
        ("Cyclist", ["0.5", "0.25"]),
    ] {
        for metric in ["2d", "bev", "3d", "aos"] {
            let m = v[class][metric].as_object().unwrap();
            assert_eq!(m.len(), 2, "{class} {metric}");
            for iou in ious {
                assert_eq!(m[iou]["ap40"].as_array().unwrap().len(), 3);
                assert_eq!(m[iou]["ap11"].as_array().unwrap().len(), 3);
            }
        }
    }
}

fn write(dir: &Path, id: &str, text: &str) {
    std::fs::write(dir.join(format!("{id}.txt")), text).unwrap();
}

const CAR_3: &str =
    "Car -1 -1 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62";
const CAR_2: &str =
    "Car -1 -1 -1.67 657.39 190.13 700.07 223.39 1.41 1.58 4.36 3.18 2.27 34.38 -1.58";
const CAR_4: &str =
    "Car -1 -1 1.96 280.38 185.10 344.90 215.59 1.49 1.76 4.01 -15.71 2.16 38.26 1.57";
const PED_5: &str =
    "Pedestrian -1 -1 1.94 330.06 178.74 360.77 238.64 1.87 0.96 0.65 -8.50 2.07 23.02 1.59";
const FALSE_4: &str =
    "Car -1 -1 0.0 700.00 180.00 760.00 230.00 1.50 1.60 3.90 4.00 1.70 25.00 0.00";

/// Clean result files, and the same detections written the way real
/// detectors write them: blank lines, trailing spaces, CRLF, a final blank
/// line, a missing file for a frame without detections, lower-case class
/// names, unnormalised scores in another scale (same order).
#[test]
fn result_file_quirks_give_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean");
    let quirky = dir.path().join("quirky");
    std::fs::create_dir_all(&clean).unwrap();
    std::fs::create_dir_all(&quirky).unwrap();
    for id in ["000000", "000001"] {
        write(&clean, id, "");
    }
    write(&clean, "000002", &format!("{CAR_2} 0.5\n"));
    write(&clean, "000003", &format!("{CAR_3} 0.9\n"));
    write(&clean, "000004", &format!("{CAR_4} 0.7\n{FALSE_4} 0.8\n"));
    write(&clean, "000005", &format!("{PED_5} 0.6\n"));

    write(&quirky, "000000", "\n");
    // 000001 missing.
    write(
        &quirky,
        "000002",
        &format!("\n{}  5.0   \n\n", CAR_2.replace("Car", "car")),
    );
    write(&quirky, "000003", &format!("{CAR_3}\t9.0\r\n\r\n"));
    write(&quirky, "000004", &format!("{FALSE_4} 8.0 \n{CAR_4} 7.0"));
    write(&quirky, "000005", &format!("  {PED_5} 6.0\n\n\n"));

    let args = |p: &Path| -> Output {
        run(&[
            "--gt",
            FIXTURE_LABELS,
            "--pred",
            p.to_str().unwrap(),
            "--format",
            "json",
        ])
    };
    let a = args(&clean);
    let b = args(&quirky);
    assert!(a.status.success(), "{}", stderr(&a));
    assert!(b.status.success(), "{}", stderr(&b));
    assert!(
        stderr(&b).contains("1 of 6 frames have no result file"),
        "{}",
        stderr(&b)
    );
    let (va, vb) = (json_of(&a), json_of(&b));
    assert_eq!(va, vb);
    // Not a trivial report: some car figures are positive, and below 100.
    let car: Vec<f64> = all_values(&va)
        .into_iter()
        .filter(|(k, _)| k.starts_with("Car 2d 0.7"))
        .map(|(_, v)| v)
        .collect();
    assert!(
        car.iter().any(|&v| v > 0.0) && car.iter().all(|&v| v < 100.0),
        "{car:?}"
    );
}

#[test]
fn bad_result_lines_are_errors_naming_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "000002", &format!("{CAR_2} 0.5\n{CAR_2}\n"));
    write(
        dir.path(),
        "000003",
        &format!("\n{} 0.9\n", CAR_3.replace("614.24", "61x.24")),
    );
    write(
        dir.path(),
        "000004",
        &format!("{CAR_4} 0.7\nBus 0 0 0 1 2 3 4 1 1 1 0 1 10 0 0.3\n"),
    );
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        dir.path().to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    let p2 = dir.path().join("000002.txt");
    let p3 = dir.path().join("000003.txt");
    let p4 = dir.path().join("000004.txt");
    assert!(err.contains(&format!("{}:2:", p2.display())), "{err}");
    assert!(err.contains("score"), "{err}");
    assert!(err.contains(&format!("{}:2:", p3.display())), "{err}");
    assert!(err.contains("field x1"), "{err}");
    assert!(err.contains(&format!("{}:2:", p4.display())), "{err}");
    assert!(err.contains("unknown class 'Bus'"), "{err}");
    // The other lines were still evaluated and the report printed.
    let v = json_of(&o);
    assert!(v["Car"]["2d"]["0.7"]["ap11"][1].as_f64().unwrap() > 0.0);
}

#[test]
fn usage_errors_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().to_str().unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &["--gt", "no/such/dir", "--pred", pred],
            "--gt no/such/dir: not a directory",
        ),
        (
            &["--gt", FIXTURE_LABELS, "--pred", "no/such/dir"],
            "--pred no/such/dir: not a directory",
        ),
        (
            &[
                "--gt",
                FIXTURE_LABELS,
                "--pred",
                pred,
                "--classes",
                "Car,Van",
            ],
            "'Van' is not an evaluated class",
        ),
        (
            &["--gt", FIXTURE_LABELS, "--pred", pred, "--split", "nosuch"],
            "named splits: train, trainval, val",
        ),
    ];
    for (args, message) in cases {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn named_split_text_report_and_curve_files() {
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    write(&pred, "000002", &format!("{CAR_2} 0.5\n"));
    write(&pred, "000004", &format!("{CAR_4} 0.7\n"));
    let out: PathBuf = dir.path().join("curves");
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        pred.to_str().unwrap(),
        "--split",
        "val",
        "--classes",
        "car,Pedestrian",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("4 frames (split val)"), "{text}");
    for name in [
        "car_detection ",
        "car_orientation ",
        "car_detection_ground ",
        "car_detection_3d ",
    ] {
        assert_eq!(text.matches(name).count(), 4, "{name}: {text}");
    }
    assert!(text.contains("Car AP@0.7 (official)") && text.contains("Pedestrian AP@0.25 (loose)"));
    assert!(!text.contains("Cyclist"));
    // Frames 000001 and 000005 of val have no result file.
    assert!(
        stderr(&o).contains("2 of 4 frames have no result file"),
        "{}",
        stderr(&o)
    );
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut expected = Vec::new();
    for class in ["car", "pedestrian"] {
        for metric in ["2d", "3d", "aos", "bev"] {
            expected.push(format!("pr_{class}_{metric}.csv"));
            expected.push(format!("pr_{class}_{metric}.png"));
        }
    }
    expected.sort();
    assert_eq!(files, expected);
    let csv = std::fs::read_to_string(out.join("pr_car_3d.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "iou,sampling,difficulty,step,nominal_recall,score_threshold,tp,fp,fn,recall,value,interpolated"
    );
    // 2 IoUs x (41 + 11) steps x 3 difficulties.
    assert_eq!(lines.count(), 2 * 52 * 3);
    let png = std::fs::read(out.join("pr_car_bev.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

/// `--depth-bins`: one nested result per bin under `by_depth`, keyed
/// `lo-hi`; labels as predictions give 100 in every bin; bad edges are a
/// usage error.
#[test]
fn depth_bins_nest_per_bin_and_refuse_bad_edges() {
    let dir = fixture_labels_as_predictions();
    let pred = dir.path().to_str().unwrap();
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        pred,
        "--format",
        "json",
        "--recall-points",
        "exact",
        "--depth-bins",
        "0,15,30,80.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json_of(&o);
    let bins = v["by_depth"].as_object().unwrap();
    assert_eq!(
        bins.keys().collect::<Vec<_>>(),
        ["0-15", "15-30", "30-80.5"]
    );
    for (key, result) in bins {
        for (name, ap) in all_values(result) {
            assert!(
                ap.is_nan() || (ap - 100.0).abs() < 1e-9 || ap == 0.0,
                "{key} {name}: {ap}"
            );
        }
    }
    for bad in ["30,15", "10", "0,nan"] {
        let o = run(&["--gt", FIXTURE_LABELS, "--pred", pred, "--depth-bins", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
    }
}

/// `--iou`: every metric of every class at each listed threshold, keyed as
/// written; AP cannot grow with the threshold; the sweep and the bins
/// combine.
#[test]
fn an_iou_sweep_keys_each_threshold_and_is_monotone() {
    let dir = fixture_labels_as_predictions();
    let pred = dir.path().to_str().unwrap();
    let ious = ["0.1", "0.3", "0.5", "0.7", "0.9"];
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        pred,
        "--format",
        "json",
        "--iou",
        &ious.join(","),
        "--depth-bins",
        "0,20,80",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json_of(&o);
    for doc in [&v, &v["by_depth"]["0-20"], &v["by_depth"]["20-80"]] {
        for metric in ["2d", "bev", "3d", "aos"] {
            let by_iou = doc["Car"][metric].as_object().unwrap();
            assert_eq!(by_iou.keys().cloned().collect::<Vec<_>>(), ious);
            let ap = |iou: &str, d: usize| by_iou[iou]["ap40"][d].as_f64().unwrap();
            for d in 0..3 {
                for w in ious.windows(2) {
                    assert!(ap(w[0], d) >= ap(w[1], d) - 1e-9, "{metric} {w:?} {d}");
                }
            }
        }
    }
    // The labels themselves overlap their own boxes fully.
    assert_eq!(v["Car"]["3d"]["0.9"], v["Car"]["3d"]["0.1"]);
    let o = run(&["--gt", FIXTURE_LABELS, "--pred", pred, "--iou", "0,0.5"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `--difficulty`: `none` gives one level (lists of one value) holding
/// every object, `height` keeps the occluded and truncated objects the
/// devkit's levels drop; labels as predictions give 100 in every mode.
#[test]
fn difficulty_modes_for_labels_without_occlusion_or_truncation() {
    let dir = fixture_labels_as_predictions();
    let pred = dir.path().to_str().unwrap();
    let eval_text = |mode: &str| {
        let o = run(&[
            "--gt",
            FIXTURE_LABELS,
            "--pred",
            pred,
            "--recall-points",
            "exact",
            "--classes",
            "Car",
            "--difficulty",
            mode,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let objects = |text: &str| -> Vec<usize> {
        let line = text.lines().find(|l| l.starts_with("Car:")).unwrap();
        line.split(|c: char| !c.is_ascii_digit())
            .filter(|t| !t.is_empty())
            .map(|t| t.parse().unwrap())
            .skip(1)
            .collect()
    };
    let (kitti, height, none) = (eval_text("kitti"), eval_text("height"), eval_text("none"));
    let (k, h, n) = (objects(&kitti), objects(&height), objects(&none));
    for d in 0..3 {
        assert!(k[d] <= h[d] && h[d] <= n[d], "{k:?} {h:?} {n:?}");
    }
    assert_eq!(n[0], n[2], "none: one level");
    assert!(none.contains("      all\n"), "{none}");
    let o = run(&[
        "--gt",
        FIXTURE_LABELS,
        "--pred",
        pred,
        "--recall-points",
        "exact",
        "--classes",
        "Car",
        "--difficulty",
        "none",
        "--format",
        "json",
    ]);
    let v = json_of(&o);
    for metric in ["2d", "bev", "3d"] {
        for iou in ["0.7", "0.5"] {
            assert_eq!(v["Car"][metric][iou]["ap40"], serde_json::json!([100.0]));
            assert_eq!(v["Car"][metric][iou]["ap11"], serde_json::json!([100.0]));
        }
    }
}

/// The clean result files of [`result_file_quirks_give_the_same_numbers`]:
/// three found cars, a false positive (frame 000004, line 2) and a found
/// pedestrian.
fn write_clean_results(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for id in ["000000", "000001"] {
        write(dir, id, "");
    }
    write(dir, "000002", &format!("{CAR_2} 0.5\n"));
    write(dir, "000003", &format!("{CAR_3} 0.9\n"));
    write(dir, "000004", &format!("{CAR_4} 0.7\n{FALSE_4} 0.8\n"));
    write(dir, "000005", &format!("{PED_5} 0.6\n"));
}

/// Another run on the same frames: the false positive scores highest and
/// one car is missed.
fn write_other_results(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    write(dir, "000002", &format!("{CAR_2} 0.5\n"));
    write(dir, "000003", &format!("{CAR_3} 0.4\n"));
    write(dir, "000004", &format!("{FALSE_4} 0.95\n"));
    write(dir, "000005", &format!("{PED_5} 0.6\n"));
}

fn eval_args<'a>(pred: &'a [&'a str], extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["--gt", FIXTURE_LABELS];
    for p in pred {
        args.extend(["--pred", *p]);
    }
    args.extend_from_slice(extra);
    args
}

/// `--pred A --pred B` (or `--pred A,B`): each run's usual result under
/// `runs`, then the mean, sample standard deviation, minimum and maximum of
/// every figure, recomputed here from the runs.
#[test]
fn several_runs_report_each_and_their_spread() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    write_clean_results(&a);
    write_other_results(&b);
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let json = ["--format", "json"];
    let single_a = run(&eval_args(&[a], &json));
    let single_b = run(&eval_args(&[b], &json));
    let both = run(&eval_args(&[a, b], &json));
    assert!(both.status.success(), "{}", stderr(&both));
    let comma = format!("{a},{b}");
    let both_comma = run(&eval_args(&[&comma], &json));
    assert_eq!(both.stdout, both_comma.stdout);
    let v = json_of(&both);
    assert_eq!(v["runs"][0]["name"], a);
    assert_eq!(v["runs"][1]["name"], b);
    assert_eq!(v["runs"][0]["result"], json_of(&single_a));
    assert_eq!(v["runs"][1]["result"], json_of(&single_b));
    let (va, vb) = (
        all_values(&json_of(&single_a)),
        all_values(&json_of(&single_b)),
    );
    let stat = |name: &str| all_values(&v["summary"][name]);
    let (mean, std, min, max) = (stat("mean"), stat("std"), stat("min"), stat("max"));
    assert_eq!(mean.len(), va.len());
    let mut differ = 0;
    for k in 0..va.len() {
        let (x, y) = (va[k].1, vb[k].1);
        assert_eq!(mean[k].0, va[k].0);
        assert!((mean[k].1 - (x + y) / 2.0).abs() < 1e-9, "{}", va[k].0);
        // n - 1 = 1: the sample deviation of two values is |x - y| / sqrt 2.
        assert!((std[k].1 - (x - y).abs() / 2f64.sqrt()).abs() < 1e-9);
        assert_eq!((min[k].1, max[k].1), (x.min(y), x.max(y)));
        differ += usize::from(x != y);
    }
    assert!(differ > 10, "{differ}");

    let text = run(&eval_args(&[a, b], &["--classes", "Car"]));
    assert!(text.status.success(), "{}", stderr(&text));
    let t = stdout(&text);
    assert_eq!(t.matches("kitti-prep eval: 6 frames").count(), 2, "{t}");
    assert!(t.contains(&format!("results {a}")) && t.contains(&format!("results {b}")));
    assert!(t.contains("==== summary of 2 runs: mean \u{b1} sample standard deviation"));
    assert!(t.contains("==== summary of 2 runs: minimum \u{2013} maximum"));
    // A single run's text is the plain report, nothing more.
    let one = stdout(&run(&eval_args(&[a], &["--classes", "Car"])));
    assert!(t.starts_with(&one), "{t}");
    assert!(!one.contains("===="));

    for (extra, message) in [
        (vec!["--out", "curves"], "--out writes one run's results"),
        (
            vec!["--matches", "m.csv"],
            "--matches writes one run's results",
        ),
    ] {
        let o = run(&eval_args(&[a, b], &extra));
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(message), "{}", stderr(&o));
    }
    let o = run(&eval_args(&[a, a], &[]));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("given twice"), "{}", stderr(&o));
}

/// `--bootstrap N --seed S`: the same seed gives the same bytes, whatever
/// the thread count; another seed other intervals; a run paired with a copy
/// of itself differs by exactly 0 and is never better.
#[test]
fn bootstrap_intervals_are_seeded_and_paired() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, copy) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("copy"),
    );
    write_clean_results(&a);
    write_other_results(&b);
    write_clean_results(&copy);
    let (a, b, copy) = (
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        copy.to_str().unwrap(),
    );
    let boot = |pred: &[&str], seed: &str, threads: &str| {
        let o = Command::new(BIN)
            .arg("eval")
            .args(eval_args(
                pred,
                &["--format", "json", "--bootstrap", "200", "--seed", seed],
            ))
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        o.stdout
    };
    let first = boot(&[a, b], "5", "1");
    assert_eq!(first, boot(&[a, b], "5", "3"));
    assert_ne!(first, boot(&[a, b], "6", "1"));
    let v: Value = serde_json::from_slice(&first).unwrap();
    let run_a = &v["runs"][0]["result"];
    assert_eq!(run_a["bootstrap"]["n"], 200);
    assert_eq!(run_a["bootstrap"]["seed"], 5);
    let lo = all_values(&run_a["bootstrap"]["ci95"]["lo"]);
    let hi = all_values(&run_a["bootstrap"]["ci95"]["hi"]);
    assert_eq!(
        lo.len(),
        all_values(&json_of(&run(&eval_args(&[a], &["--format", "json"])))).len()
    );
    assert!(lo.iter().zip(&hi).all(|(l, h)| l.1 <= h.1));
    assert!(lo.iter().zip(&hi).any(|(l, h)| l.1 < h.1));
    let paired = &v["paired"];
    assert_eq!(
        (paired["first"].as_str(), paired["second"].as_str()),
        (Some(a), Some(b))
    );
    for (_, p) in all_values(&paired["p_second_better"]) {
        // A share of the 200 resamples.
        assert!((0.0..=1.0).contains(&p) && (p * 200.0 - (p * 200.0).round()).abs() < 1e-9);
    }
    // The observed difference is second minus first.
    let figures = |r: usize| {
        let mut result = v["runs"][r]["result"].clone();
        result.as_object_mut().unwrap().remove("bootstrap");
        all_values(&result)
    };
    let (fa, fb) = (figures(0), figures(1));
    let diff = all_values(&paired["diff"]);
    assert_eq!(diff.len(), fa.len());
    for (k, (name, d)) in diff.iter().enumerate() {
        assert_eq!((name, name), (&fa[k].0, &fb[k].0));
        assert!((d - (fb[k].1 - fa[k].1)).abs() < 1e-9, "{name}");
    }

    let same: Value = serde_json::from_slice(&boot(&[a, copy], "5", "2")).unwrap();
    for part in ["diff", "p_second_better"] {
        assert!(all_values(&same["paired"][part])
            .iter()
            .all(|(_, x)| *x == 0.0));
    }
    for end in ["lo", "hi"] {
        let ends = all_values(&same["paired"]["ci95"][end]);
        assert!(ends.iter().all(|(_, x)| *x == 0.0), "{end}");
    }
    // Text: one interval table per run, then the paired table.
    let o = run(&eval_args(
        &[a, b],
        &["--bootstrap", "50", "--classes", "Car"],
    ));
    let t = stdout(&o);
    assert_eq!(
        t.matches("95% percentile intervals over 50 resamples")
            .count(),
        2,
        "{t}"
    );
    assert!(
        t.contains(&format!("==== paired bootstrap: {b} minus {a}")),
        "{t}"
    );
    let o = run(&eval_args(&[a], &["--seed", "3"]));
    assert_eq!(o.status.code(), Some(2), "--seed needs --bootstrap");
    let o = run(&eval_args(&[a], &["--bootstrap", "0"]));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// Parses a CSV into rows of fields (no quoting in these files).
fn csv_rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

/// The true positives of the moderate AP|R40 curve at the official IoU at
/// its last threshold, from the `--out` curve file.
fn curve_tp_at_last_threshold(curves: &Path, class: &str, metric: &str, iou: &str) -> Option<u64> {
    let text = std::fs::read_to_string(curves.join(format!("pr_{class}_{metric}.csv"))).unwrap();
    csv_rows(&text)
        .into_iter()
        .rfind(|r| r[0] == iou && r[1] == "R40" && r[2] == "moderate" && !r[5].is_empty())
        .map(|r| r[6].parse().unwrap())
}

/// The `tp` rows of `--matches` per class and metric are the curve's true
/// positives at its last (lowest) threshold; the rows carry file line
/// numbers, partners, overlaps and depths; the Parquet file holds the same
/// rows with typed columns.
#[test]
fn matches_rows_are_the_curves_true_positives() {
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().join("pred");
    write_clean_results(&pred);
    let (curves, matches) = (dir.path().join("curves"), dir.path().join("m.csv"));
    let o = run(&eval_args(
        &[pred.to_str().unwrap()],
        &[
            "--out",
            curves.to_str().unwrap(),
            "--matches",
            matches.to_str().unwrap(),
        ],
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = csv_rows(&std::fs::read_to_string(&matches).unwrap());
    assert_eq!(
        rows[0].join(","),
        "frame,class,metric,role,line,partner_line,iou,score,gt_z,det_z,depth_error,status"
    );
    let mut checked = 0;
    for (class, iou) in [("Car", "0.7"), ("Pedestrian", "0.5"), ("Cyclist", "0.5")] {
        for metric in ["2d", "bev", "3d"] {
            let count = |role: &str, status: &str| {
                rows.iter()
                    .filter(|r| r[1] == class && r[2] == metric && r[3] == role && r[11] == status)
                    .count() as u64
            };
            let tp = count("det", "tp");
            assert_eq!(tp, count("gt", "tp"), "{class} {metric}");
            let curve = curve_tp_at_last_threshold(&curves, &class.to_lowercase(), metric, iou);
            assert_eq!(tp, curve.unwrap_or(0), "{class} {metric}");
            checked += usize::from(tp > 0);
        }
    }
    assert!(checked >= 4, "{checked}");
    let find = |frame: &str, metric: &str, role: &str, line: &str| {
        rows.iter()
            .find(|r| {
                r[0] == frame && r[1] == "Car" && r[2] == metric && r[3] == role && r[4] == line
            })
            .unwrap_or_else(|| panic!("{frame} {metric} {role} {line}"))
            .clone()
    };
    // Frame 000004: the car of line 1 found by the detection of line 1
    // (score 0.7, z 38.26 both), the detection of line 2 a false positive,
    // the car of line 2 (21 px high) too small for moderate.
    let det = find("000004", "2d", "det", "1");
    assert_eq!(
        (det[5].as_str(), det[7].as_str(), det[11].as_str()),
        ("1", "0.7", "tp")
    );
    assert!(det[6].parse::<f64>().unwrap() > 0.99, "{det:?}");
    assert_eq!(
        (det[8].as_str(), det[9].as_str(), det[10].as_str()),
        ("38.26", "38.26", "0")
    );
    let fp = find("000004", "3d", "det", "2");
    assert_eq!(
        (fp[5].as_str(), fp[6].as_str(), fp[11].as_str()),
        ("", "", "fp")
    );
    assert_eq!(find("000004", "bev", "gt", "2")[11], "ignored");
    // Frame 000002's label line 1 is Misc: the car is line 2.
    assert_eq!(find("000002", "2d", "gt", "2")[11], "tp");

    let parquet = dir.path().join("m.parquet");
    let o = run(&eval_args(
        &[pred.to_str().unwrap()],
        &["--matches", parquet.to_str().unwrap()],
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    use polars::prelude::*;
    let df = ParquetReader::new(std::fs::File::open(&parquet).unwrap())
        .finish()
        .unwrap();
    assert_eq!(df.height(), rows.len() - 1);
    let dtype = |c: &str| df.column(c).unwrap().dtype().clone();
    assert_eq!(dtype("frame"), DataType::String);
    assert_eq!(dtype("line"), DataType::Int64);
    assert_eq!(dtype("partner_line"), DataType::Int64);
    assert_eq!(dtype("iou"), DataType::Float64);
    assert!(df.column("partner_line").unwrap().null_count() > 0);
}

/// On the shared val split with real detections, for every metric of Car.
#[test]
fn shared_val_matches_agree_with_the_curves() {
    let Some(root) = shared_kitti("matches on the shared val split") else {
        return;
    };
    let pred = root.join("predictions/pointgnn_car_val");
    if !pred.is_dir() {
        eprintln!("skipped: no {}", pred.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (curves, matches) = (dir.path().join("curves"), dir.path().join("m.csv"));
    let o = run(&[
        "--gt",
        root.join("training/label_2").to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--split",
        "val",
        "--classes",
        "Car",
        "--out",
        curves.to_str().unwrap(),
        "--matches",
        matches.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = csv_rows(&std::fs::read_to_string(&matches).unwrap());
    for metric in ["2d", "bev", "3d"] {
        let tp = rows
            .iter()
            .filter(|r| r[2] == metric && r[3] == "det" && r[11] == "tp")
            .count() as u64;
        assert!(tp > 1000, "{metric}: {tp}");
        assert_eq!(
            Some(tp),
            curve_tp_at_last_threshold(&curves, "car", metric, "0.7"),
            "{metric}"
        );
    }
}

/// `--matches` names a .csv or .parquet file outside the inputs, checked
/// before anything is read or printed.
#[test]
fn matches_refuses_other_names_and_input_folders() {
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().join("pred");
    write_clean_results(&pred);
    let p = pred.to_str().unwrap();
    let inside = pred.join("m.csv");
    for (file, message) in [
        ("m.txt", "must end in .csv or .parquet"),
        ("m", "must end in .csv or .parquet"),
        (inside.to_str().unwrap(), "never writes into its inputs"),
    ] {
        let o = run(&eval_args(&[p], &["--matches", file]));
        assert_eq!(o.status.code(), Some(2), "{file}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{file}: {}", stderr(&o));
        assert!(o.stdout.is_empty());
    }
    assert!(!inside.exists());
}

/// Bad result folders: a 15-field line, a score that is
/// not a number, an unknown class (errors), and files for frames outside
/// the split (warnings); each named with its file (and line), the rest
/// evaluated, exit 1; with
/// several runs each run's problems name that run's files.
#[test]
fn bad_result_folders_name_each_run_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let (good, bad) = (dir.path().join("good"), dir.path().join("bad"));
    write_clean_results(&good);
    for id in ["000000", "000003"] {
        std::fs::remove_file(good.join(format!("{id}.txt"))).unwrap();
    }
    std::fs::create_dir_all(&bad).unwrap();
    write(&bad, "000002", &format!("{CAR_2}\n{CAR_2} 0.5\n"));
    write(&bad, "000004", &format!("{CAR_4} 0.7\n{FALSE_4} 0.8x\n"));
    write(
        &bad,
        "000005",
        &format!("{}\n", PED_5.replace("Pedestrian", "Walker") + " 0.6"),
    );
    // Frame 000003 is in train, not val; "1" is not a frame id of val.
    write(&bad, "000003", &format!("{CAR_3} 0.9\n"));
    write(&bad, "1", &format!("{CAR_3} 0.9\n"));
    let o = run(&eval_args(
        &[good.to_str().unwrap(), bad.to_str().unwrap()],
        &["--split", "val", "--format", "json"],
    ));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    let at = |id: &str| bad.join(format!("{id}.txt")).display().to_string();
    for (place, fragment) in [
        (
            format!("{}:1:", at("000002")),
            "16 (15 label fields and a score)",
        ),
        (format!("{}:2:", at("000004")), "'0.8x' is not a number"),
        (format!("{}:1:", at("000005")), "unknown class 'Walker'"),
        (at("000003"), "frame '000003' is not in split val"),
        (at("1"), "frame '1' is not in split val"),
    ] {
        let line = err
            .lines()
            .find(|l| l.starts_with(&place) && l.contains(fragment))
            .unwrap_or_else(|| panic!("{place} {fragment}:\n{err}"));
        // Files outside the split are warnings (not evaluated, figures
        // unaffected); bad lines are errors.
        let severity = if fragment.contains("is not in split") {
            "warning"
        } else {
            "error"
        };
        assert!(line.contains(severity), "{line}");
    }
    // The good run has no problem of its own.
    assert!(!err.contains(good.to_str().unwrap()), "{err}");
    // Both runs were still evaluated: the bad run's other lines count.
    let v = json_of(&o);
    let car = |r: usize| {
        v["runs"][r]["result"]["Car"]["2d"]["0.7"]["ap40"][1]
            .as_f64()
            .unwrap()
    };
    assert!(car(0) > 0.0 && car(1) > 0.0, "{} {}", car(0), car(1));
}

/// `kitti-prep eval --gt GT --pred PRED` and `extra`, through the common
/// runner (a failed expectation prints the whole command).
fn eval_with(gt: &Path, pred: &Path, extra: &[&str]) -> crate::common::Run {
    let mut args: Vec<std::ffi::OsString> = vec![
        "eval".into(),
        "--gt".into(),
        gt.into(),
        "--pred".into(),
        pred.into(),
    ];
    args.extend(extra.iter().map(std::ffi::OsString::from));
    crate::common::run(args)
}

/// `--metric nuscenes`: labels as predictions give the metric's maximum
/// for the classes they hold, JSON has one key per metric, and the KITTI
/// figures under `kitti` are those of a KITTI-only run.
#[test]
fn metric_nuscenes_beside_kitti_from_one_run() {
    let gt = crate::common::repo().join("fixtures/datasets/nuscenes/mini_train/label_2");
    let tmp = tempfile::tempdir().unwrap();
    let pred = tmp.path().join("pred");
    crate::common::labels_as_results(&gt, &pred);
    let both = eval_with(&gt, &pred, &["--dataset", "nuscenes", "--format", "json"]);
    both.expect_code(0);
    let doc = both.json();
    let n = &doc["nuscenes"];
    // The only car within 50 m is found exactly: AP 1 at every threshold,
    // translation, scale and orientation errors 0; velocity and
    // attributes absent (errors 1).
    for th in ["0.5", "1.0", "2.0", "4.0"] {
        assert!(
            (n["label_aps"]["car"][th].as_f64().unwrap() - 1.0).abs() < 1e-12,
            "{n}"
        );
    }
    assert_eq!(n["label_tp_errors"]["car"]["trans_err"], 0.0);
    assert_eq!(n["label_tp_errors"]["car"]["vel_err"], 1.0);
    assert!(n["label_tp_errors"]["traffic_cone"]["orient_err"].is_null());
    assert_eq!(n["absent"], serde_json::json!(["vel_err", "attr_err"]));
    let kitti_only = eval_with(
        &gt,
        &pred,
        &[
            "--dataset",
            "nuscenes",
            "--metric",
            "kitti",
            "--format",
            "json",
        ],
    );
    assert_eq!(doc["kitti"], kitti_only.json());
    // A misspelt metric is a usage error naming the choices.
    let bad = eval_with(&gt, &pred, &["--metric", "nuscene"]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("nuscenes"), "{}", bad.stderr);
}

/// `--metric waymo-let` on the Waymo fixture: labels as predictions give
/// LET-AP, APL and APH 1 for the types they hold (the official code's
/// single-precision sum gives 1.0000001) and 0 for a type without ground
/// truth; every prediction moved 5 % farther along its line of sight keeps
/// LET-AP 1 (the alignment forgives depth) but has longitudinal affinity
/// 1 - 0.05 / 0.1 = 0.5, so LET-APL 0.5.
#[test]
fn metric_waymo_let_forgives_depth_in_ap_and_weighs_it_in_apl() {
    let root = crate::common::repo().join("fixtures/datasets/waymo/validation");
    let gt = root.join("label");
    let tmp = tempfile::tempdir().unwrap();
    let exact = tmp.path().join("exact");
    let farther = tmp.path().join("farther");
    // The labels' 16th field is lidar points: a score in its place.
    crate::common::labels_as_results(&gt, &exact);
    std::fs::create_dir_all(&farther).unwrap();
    for e in std::fs::read_dir(&exact).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut moved = String::new();
        for l in text.lines() {
            let mut f: Vec<String> = l.split_whitespace().map(String::from).collect();
            let v: Vec<f64> = f[8..14].iter().map(|s| s.parse().unwrap()).collect();
            let (h, x, y, z) = (v[0], v[3], v[4], v[5]);
            // Scale the box centre (bottom centre raised by h/2).
            let k = 1.05;
            f[11] = format!("{}", x * k);
            f[12] = format!("{}", (y - h / 2.0) * k + h / 2.0);
            f[13] = format!("{}", z * k);
            moved.push_str(&(f.join(" ") + "\n"));
        }
        std::fs::write(farther.join(p.file_name().unwrap()), moved).unwrap();
    }
    let eval = |pred: &Path, format: &str| {
        let r = eval_with(
            &gt,
            pred,
            &[
                "--dataset",
                "waymo",
                "--metric",
                "waymo-let",
                "--format",
                format,
            ],
        );
        r.expect_code(0);
        r
    };
    let near = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-6;
    let doc = eval(&exact, "json").json();
    assert!(doc.get("kitti").is_none(), "only the metric asked for");
    let b = &doc["waymo-let"]["breakdowns"];
    for t in ["VEHICLE", "CYCLIST"] {
        for f in ["let_map", "let_mapl", "let_maph"] {
            let v = &b[format!("OBJECT_TYPE_TYPE_{t}_LEVEL_2")][f];
            assert!(near(v, 1.0), "{t} {f}: {v}");
        }
    }
    assert_eq!(b["OBJECT_TYPE_TYPE_PEDESTRIAN_LEVEL_2"]["let_map"], 0.0);
    assert!(doc["waymo-let"]["levels_from"]
        .as_str()
        .unwrap()
        .contains("lidar points"));
    let moved = eval(&farther, "json").json();
    let v = &moved["waymo-let"]["breakdowns"]["OBJECT_TYPE_TYPE_VEHICLE_LEVEL_2"];
    assert!(near(&v["let_map"], 1.0), "{v}");
    assert!(near(&v["let_maph"], 1.0), "{v}");
    assert!((v["let_mapl"].as_f64().unwrap() - 0.5).abs() < 1e-4, "{v}");
    // Text: one line per breakdown as the official tool prints them.
    let text = eval(&exact, "text").stdout;
    assert!(
        text.contains("OBJECT_TYPE_TYPE_VEHICLE_LEVEL_2: [LET-mAPL 1.0000] [LET-mAP 1.0000] [LET-mAPH 1.0000]"),
        "{text}"
    );
}

/// `--metric rope3d` on the Rope3D fixture (the real demo frame and four
/// derived frames): labels as results pair every object with itself, so
/// every score is 1 and AGD4 0; a mask folder whose one mask is black
/// everywhere leaves nothing to score (the ROI filter), one that is white
/// everywhere changes nothing; a profile without a denorm folder is an
/// error naming the need.
#[test]
fn metric_rope3d_scores_and_its_roi_masks() {
    let root = crate::common::repo().join("fixtures/datasets/rope3d/training");
    let gt = root.join("label_2");
    let tmp = tempfile::tempdir().unwrap();
    // Result lines carry a score (the toolkit reads none); the demo
    // frame's 2D-only rows (a zero 3D box) are not results.
    let pred = tmp.path().join("pred");
    crate::common::labels_as_results(&gt, &pred);
    let run = |extra: &[&str]| {
        let mut args = vec![
            "--dataset",
            "rope3d",
            "--metric",
            "rope3d",
            "--format",
            "json",
        ];
        args.extend_from_slice(extra);
        eval_with(&gt, &pred, &args)
    };
    let r = run(&[]);
    r.expect_code(0);
    let doc = r.json();
    let classes = doc["rope3d"]["classes"].as_array().unwrap();
    let car = classes.iter().find(|c| c["class"] == "car").unwrap();
    assert!(car["matched"].as_u64().unwrap() >= 10, "{car}");
    for f in ["acs", "aos", "aas", "ags", "added"] {
        assert_eq!(car["all"][f], 1.0, "{f}: {car}");
    }
    assert_eq!(car["all"]["agd4_mean"], 0.0);
    // Masks: named by the first number of each frame's P2 line.
    let masks = |name: &str, white: bool| {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for e in std::fs::read_dir(root.join("calib")).unwrap() {
            let text = std::fs::read_to_string(e.unwrap().path()).unwrap();
            let fx = text.split_whitespace().nth(1).unwrap().to_string();
            let v = if white { 255 } else { 0 };
            let img = image::RgbImage::from_pixel(1920, 1080, image::Rgb([v, v, v]));
            img.save_with_format(dir.join(format!("{fx}_mask.jpg")), image::ImageFormat::Png)
                .unwrap();
        }
        dir
    };
    let black = masks("black", false);
    let r = run(&["--roi-mask", black.to_str().unwrap()]);
    r.expect_code(0);
    let classes = r.json()["rope3d"]["classes"].as_array().unwrap().clone();
    assert!(classes.iter().all(|c| c["matched"] == 0), "{classes:?}");
    let white = masks("white", true);
    let r = run(&["--roi-mask", white.to_str().unwrap()]);
    r.expect_code(0);
    let car_white = r.json()["rope3d"]["classes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == "car")
        .cloned()
        .unwrap();
    // Only boxes centred below row 200 are kept, as the toolkit's filter.
    assert!(car_white["matched"].as_u64().unwrap() <= car["matched"].as_u64().unwrap());
    assert!(car_white["matched"].as_u64().unwrap() > 0, "{car_white}");
    // The nuscenes profile has no denorm folder.
    let nusc = crate::common::repo().join("fixtures/datasets/nuscenes/mini_train/label_2");
    let r = eval_with(
        &nusc,
        &nusc,
        &["--dataset", "nuscenes", "--metric", "rope3d"],
    );
    assert_ne!(r.code, 0);
    assert!(r.stderr.contains("denorm"), "{}", r.stderr);
}
