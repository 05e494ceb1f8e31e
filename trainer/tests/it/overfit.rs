//! End to end on the six fixture frames at 320x96: `kitti-prep targets`,
//! `kitti-train fit` (every loss term goes down, the total by at least
//! half), `kitti-train predict`, then 2D AP|R40 of the cars on the same
//! frames (an overfitting check that targets, trainer and decoder agree),
//! from `kitti-prep eval` and from the small independent computation below.

use std::path::{Path, PathBuf};
use std::process::Command;

use kitti_prep::kitti::label::{parse_labels, ScoreField};
use kitti_prep::kitti::ObjectClass;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The kitti-prep binary of this build profile, built if missing.
fn kitti_prep_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
    let bin = profile_dir.join(format!("kitti-prep{}", std::env::consts::EXE_SUFFIX));
    if !bin.is_file() {
        let profile = profile_dir
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let status = Command::new(env!("CARGO"))
            .current_dir(repo_root())
            .args([
                "build",
                "-p",
                "kitti-prep",
                "--bin",
                "kitti-prep",
                "--profile",
            ])
            .arg(if profile == "debug" { "dev" } else { &profile })
            .arg("--target-dir")
            .arg(profile_dir.parent().unwrap())
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building kitti-prep failed");
    }
    bin
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().expect("the command starts");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{stderr}",
        out.status
    );
    String::from_utf8_lossy(&out.stdout).into_owned() + &stderr
}

fn iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let i = iw * ih;
    i / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i)
}

/// 2D AP|R40 of Car at moderate difficulty, IoU 0.7, with the devkit's
/// rules in small: moderate ground truth (height >= 25 px, occlusion <= 1,
/// truncation <= 0.3) counts; other cars and vans are neither hits nor
/// misses; detections under 25 px or mostly inside DontCare are ignored.
fn car_ap40_2d(labels: &Path, results: &Path, ids: &[String]) -> f64 {
    let mut dets: Vec<(f64, usize, [f64; 4])> = Vec::new();
    let mut gts: Vec<Vec<([f64; 4], bool)>> = Vec::new();
    let mut dontcare: Vec<Vec<[f64; 4]>> = Vec::new();
    let mut positives = 0;
    for (f, id) in ids.iter().enumerate() {
        let gt = parse_labels(
            std::fs::read(labels.join(format!("{id}.txt"))).unwrap(),
            ScoreField::Optional,
        );
        let (mut g, mut dc) = (Vec::new(), Vec::new());
        for (_, l) in gt.objects() {
            let b = [l.bbox.x1, l.bbox.y1, l.bbox.x2, l.bbox.y2];
            match l.class {
                Some(ObjectClass::Car) => {
                    let moderate = b[3] - b[1] >= 25.0 && l.occluded <= 1 && l.truncated <= 0.3;
                    positives += moderate as usize;
                    g.push((b, moderate));
                }
                Some(ObjectClass::Van) => g.push((b, false)),
                Some(ObjectClass::DontCare) => dc.push(b),
                _ => {}
            }
        }
        gts.push(g);
        dontcare.push(dc);
        let res = parse_labels(
            std::fs::read(results.join(format!("{id}.txt"))).unwrap(),
            ScoreField::Required,
        );
        assert!(res.problems.is_empty(), "{id}: {:?}", res.problems);
        for (_, d) in res.objects() {
            if d.class == Some(ObjectClass::Car) {
                dets.push((
                    d.score.unwrap(),
                    f,
                    [d.bbox.x1, d.bbox.y1, d.bbox.x2, d.bbox.y2],
                ));
            }
        }
    }
    assert!(positives > 0);
    dets.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut used: Vec<Vec<bool>> = gts.iter().map(|g| vec![false; g.len()]).collect();
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut curve = Vec::new();
    for (_, f, b) in dets {
        let best = gts[f]
            .iter()
            .enumerate()
            .filter(|(k, _)| !used[f][*k])
            .map(|(k, (g, counts))| (iou(b, *g), k, *counts))
            .filter(|(o, _, _)| *o >= 0.7)
            .max_by(|x, y| x.0.total_cmp(&y.0));
        match best {
            Some((_, k, true)) => {
                used[f][k] = true;
                tp += 1;
            }
            Some((_, k, false)) => used[f][k] = true,
            None => {
                let area = (b[2] - b[0]) * (b[3] - b[1]);
                let in_dontcare = dontcare[f].iter().any(|d| {
                    let iw = (b[2].min(d[2]) - b[0].max(d[0])).max(0.0);
                    let ih = (b[3].min(d[3]) - b[1].max(d[1])).max(0.0);
                    iw * ih > 0.5 * area
                });
                if b[3] - b[1] >= 25.0 && !in_dontcare {
                    fp += 1;
                }
            }
        }
        curve.push((
            tp as f64 / positives as f64,
            tp as f64 / (tp + fp).max(1) as f64,
        ));
    }
    let ap: f64 = (1..=40)
        .map(|k| {
            let r = k as f64 / 40.0;
            curve
                .iter()
                .filter(|(rec, _)| *rec >= r - 1e-12)
                .map(|(_, p)| *p)
                .fold(0.0, f64::max)
        })
        .sum::<f64>()
        / 40.0;
    100.0 * ap
}

fn read_log(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn overfits_the_fixture_frames_and_detects_their_cars() {
    let root = repo_root();
    let fixtures = root.join("fixtures/kitti");
    let tmp = tempfile::tempdir().unwrap();
    let targets = tmp.path().join("targets");
    run(Command::new(kitti_prep_bin())
        .args(["targets"])
        .arg(&fixtures)
        .args(["--split", "trainval", "--resolution", "320x96", "--out"])
        .arg(&targets));

    let train = env!("CARGO_BIN_EXE_kitti-train");
    let out = tmp.path().join("run");
    let steps = 160;
    let summary = run(Command::new(train)
        .arg("fit")
        .arg("--targets")
        .arg(targets.join("trainval"))
        .arg("--images")
        .arg(&fixtures)
        .arg("--out")
        .arg(&out)
        .args([
            "--epochs",
            &steps.to_string(),
            "--batch",
            "6",
            "--width",
            "8",
        ])
        .args([
            "--lr",
            "2e-3",
            "--lr-steps",
            "120",
            "--geo-warmup",
            "20",
            "--save-every",
            "80",
        ]));
    eprintln!("{summary}");
    for f in [
        "log.csv",
        "loss.png",
        "model.safetensors",
        "checkpoints/epoch_0080.safetensors",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // Every term of the loss goes down; the total by at least half (means
    // over the first and the last 10 steps).
    let (header, rows) = read_log(&out.join("log.csv"));
    assert_eq!(rows.len(), steps);
    let mean = |col: usize, r: std::ops::Range<usize>| {
        rows[r.clone()].iter().map(|x| x[col]).sum::<f64>() / r.len() as f64
    };
    for name in [
        "total",
        "heatmap",
        "offset_2d",
        "size_2d",
        "offset_3d",
        "size_3d",
        "heading",
        "depth",
    ] {
        let col = header.iter().position(|h| h == name).unwrap();
        let (first, last) = (mean(col, 0..10), mean(col, steps - 10..steps));
        eprintln!("{name}: {first:.4} -> {last:.4}");
        assert!(last < first, "{name} did not go down: {first} -> {last}");
        if name == "total" {
            assert!(
                last <= 0.5 * first,
                "total loss fell less than half: {first} -> {last}"
            );
        }
    }

    let pred = tmp.path().join("pred");
    run(Command::new(train)
        .arg("predict")
        .arg("--ckpt")
        .arg(out.join("model.safetensors"))
        .arg("--root")
        .arg(&fixtures)
        .args(["--split", "trainval", "--out"])
        .arg(&pred));
    let ids: Vec<String> = (0..6).map(|i| format!("{i:06}")).collect();
    let labels = fixtures.join("training/label_2");
    let ap = car_ap40_2d(&labels, &pred, &ids);
    eprintln!("Car 2D AP|R40 moderate (test's computation): {ap:.2}");
    assert!(ap > 50.0, "Car 2D AP|R40 {ap:.2}");

    // The project's evaluator. Read off the whole curve (--recall-points
    // exact) it must also give more than 50. With the devkit's own recall
    // sampling, three moderate cars cap AP|R40 at 5.0 even for perfect
    // detections, so there the predictions must reach what the labels
    // themselves reach as predictions.
    let prep = kitti_prep_bin();
    let perfect = tmp.path().join("labels_as_predictions");
    std::fs::create_dir_all(&perfect).unwrap();
    for id in &ids {
        let text = std::fs::read_to_string(labels.join(format!("{id}.txt"))).unwrap();
        let lines: String = text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with("DontCare"))
            .map(|l| format!("{} 1.0\n", l.trim_end()))
            .collect();
        std::fs::write(perfect.join(format!("{id}.txt")), lines).unwrap();
    }
    let car_2d = |dir: &Path, recall_points: &str| -> Vec<f64> {
        let json = run(Command::new(&prep)
            .arg("eval")
            .arg("--gt")
            .arg(&labels)
            .arg("--pred")
            .arg(dir)
            .args([
                "--split",
                "trainval",
                "--classes",
                "Car",
                "--format",
                "json",
                "--recall-points",
                recall_points,
            ]));
        let (start, end) = (json.find('{').unwrap(), json.rfind('}').unwrap());
        let v: serde_json::Value = serde_json::from_str(&json[start..=end]).unwrap();
        v["Car"]["2d"]["0.7"]["ap40"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let exact = car_2d(&pred, "exact");
    eprintln!(
        "kitti-prep eval --recall-points exact, Car 2D AP|R40 (easy, moderate, hard): {exact:?}"
    );
    assert!(
        exact[1] > 50.0,
        "kitti-prep eval: Car 2D AP|R40 moderate {exact:?}"
    );
    let (ours, ceiling) = (car_2d(&pred, "devkit"), car_2d(&perfect, "devkit"));
    eprintln!("kitti-prep eval (devkit sampling) Car 2D AP|R40: {ours:?}, labels as predictions {ceiling:?}");
    assert!(ceiling[1] > 0.0);
    for k in 0..3 {
        assert!(
            ours[k] >= ceiling[k] - 1e-6,
            "kitti-prep eval: {ours:?} below the labels' own {ceiling:?}"
        );
    }
}

#[test]
fn bad_inputs_stop_with_a_message_naming_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    let train = env!("CARGO_BIN_EXE_kitti-train");
    let out = Command::new(train)
        .arg("fit")
        .arg("--targets")
        .arg(tmp.path())
        .arg("--images")
        .arg(tmp.path())
        .arg("--out")
        .arg(tmp.path().join("run"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no manifest.json"), "{err}");
    let ckpt = tmp.path().join("bad.safetensors");
    std::fs::write(&ckpt, b"not a checkpoint").unwrap();
    let out = Command::new(train)
        .arg("predict")
        .arg("--ckpt")
        .arg(&ckpt)
        .arg("--root")
        .arg(repo_root().join("fixtures/kitti"))
        .args(["--split", "trainval", "--out"])
        .arg(tmp.path().join("pred"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.safetensors"), "{err}");
}
