//! End to end on the six fixture frames at 320x96: `kitti-prep targets`
//! (the library's command, in process), `kitti-train fit` (every loss term
//! goes down, the total by at least half), `kitti-train predict`, then 2D
//! AP|R40 of the cars on the same frames (an overfitting check that
//! targets, trainer and decoder agree), from kitti-prep's evaluator
//! (`kitti_prep::eval`, as `kitti-prep eval` calls it) and from the small
//! independent computation below. The same fit validates on the frames
//! every 40 epochs (`--val-split`): each logged AP must be what
//! `kitti-prep eval` gives for `kitti-train predict`'s files of that
//! epoch's checkpoint, and best.safetensors the best epoch's weights.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use kitti_prep::eval::curve::{RecallPoints, Sampling};
use kitti_prep::eval::Difficulty;
use kitti_prep::eval::{evaluate, ClassSpec, Detection, Frame, GroundTruth, Metric, Options};
use kitti_prep::kitti::label::{parse_labels, LabelFile, ScoreField};
use kitti_prep::kitti::{Dataset, ObjectClass};
use kitti_prep::outcome::Outcome;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The targets of `split` of `root` at `resolution`, written by the
/// library's `targets` run (`kitti-prep targets ROOT --split SPLIT
/// --resolution WxH --out OUT`); it must succeed.
fn write_targets(root: &Path, split: &str, resolution: (u32, u32), out: &Path) {
    let mut job = kitti_prep::targets::settings::TargetsJob::new(root, split, out);
    job.settings.resolution = resolution;
    let outcome = kitti_prep::targets::build::write_targets(&job)
        .unwrap_or_else(|e| panic!("targets {job:?}: {e:#}"));
    assert_eq!(outcome, Outcome::Success, "targets {job:?}");
}

/// A label or result file, which must read without an error (what
/// `kitti-prep eval` would report and exit 1 for).
fn read_labels(path: &Path, score: ScoreField) -> LabelFile {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let file = parse_labels(bytes, score);
    assert!(
        !file.has_errors(),
        "{}: {:?}",
        path.display(),
        file.problems
    );
    file
}

/// Car 2D AP|R40 at IoU 0.7 (easy, moderate, hard) of the result files in
/// `results` against `labels` over the frames `ids`, from kitti-prep's
/// evaluator with the given recall sampling: the frames built as
/// `kitti-prep eval` builds them, then `kitti_prep::eval::evaluate` with
/// the command's options (`--classes Car --recall-points ...`, default
/// `--r11`), read where `--format json` puts `["Car"]["2d"]["0.7"]["ap40"]`.
fn car_2d_ap40(
    labels: &Path,
    results: &Path,
    ids: &[String],
    recall_points: RecallPoints,
) -> Vec<f64> {
    let frames: Vec<Frame> = ids
        .iter()
        .map(|id| {
            let gt = read_labels(&labels.join(format!("{id}.txt")), ScoreField::Optional);
            let res = read_labels(&results.join(format!("{id}.txt")), ScoreField::Required);
            Frame {
                ground_truth: gt
                    .objects()
                    .filter_map(|(_, l)| GroundTruth::from_label(l))
                    .collect(),
                detections: res
                    .objects()
                    .map(|(_, l)| Detection::from_label(l))
                    .collect(),
            }
        })
        .collect();
    let spec = ClassSpec::of(ObjectClass::CAR).unwrap();
    assert_eq!(spec.ious[0], 0.7);
    let options = Options {
        recall_points,
        ..Options::default()
    };
    let evaluation = evaluate(&frames, &[spec], options);
    assert_eq!(evaluation.frames, ids.len());
    let [car] = evaluation.classes.as_slice() else {
        panic!("one class evaluated, got {}", evaluation.classes.len())
    };
    assert_eq!(car.spec.class, ObjectClass::CAR);
    Difficulty::ALL
        .iter()
        .map(|&d| {
            car.ap(Metric::TwoD, 0, d, Sampling::R40)
                .unwrap_or_else(|| panic!("no Car 2D AP|R40 for {d:?}"))
        })
        .collect()
}

/// `--cuda` when `KITTI_TRAIN_CUDA=1` (a `--features cuda` build on a
/// machine with a GPU), so the same test checks the GPU path.
fn device_flags() -> Vec<&'static str> {
    match std::env::var("KITTI_TRAIN_CUDA").as_deref() {
        Ok("1") => vec!["--cuda"],
        _ => Vec::new(),
    }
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
                Some(ObjectClass::CAR) => {
                    let moderate = b[3] - b[1] >= 25.0 && l.occluded <= 1 && l.truncated <= 0.3;
                    positives += moderate as usize;
                    g.push((b, moderate));
                }
                Some(ObjectClass::VAN) => g.push((b, false)),
                Some(ObjectClass::DONT_CARE) => dc.push(b),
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
            if d.class == Some(ObjectClass::CAR) {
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

/// log.csv: the header and every row, an empty field (no validation at
/// that step) as NaN.
fn read_log(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| {
            let row: Vec<f64> = l
                .split(',')
                .map(|v| {
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.parse::<f64>().unwrap()
                    }
                })
                .collect();
            assert_eq!(row.len(), header.len(), "{l}");
            row
        })
        .collect();
    (header, rows)
}

/// `kitti-prep eval --gt LABELS --pred RESULTS --split trainval --classes
/// Car --recall-points exact --format json`, parsed by kitti-prep's own CLI
/// and evaluated by the function the command's JSON comes from: Car 2D, BEV
/// and 3D AP|R40 moderate at IoU 0.7, read where the JSON puts them.
fn eval_command_car_moderate(labels: &Path, results: &Path) -> [f64; 3] {
    let argv: Vec<OsString> = vec![
        "kitti-prep".into(),
        "eval".into(),
        "--gt".into(),
        labels.into(),
        "--pred".into(),
        results.into(),
        "--split".into(),
        "trainval".into(),
        "--classes".into(),
        "Car".into(),
        "--recall-points".into(),
        "exact".into(),
        "--format".into(),
        "json".into(),
    ];
    let cli = kitti_prep::cli::Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{e}"));
    let kitti_prep::cli::Command::Eval(args) = cli.command else {
        panic!("not the eval command")
    };
    let report = kitti_prep::eval::run::evaluate_split(
        &args.config().unwrap(),
        kitti_prep::eval::run::Predictions::Dir(results),
    )
    .unwrap();
    assert_eq!(report.errors(), 0, "{:?}", report.problems);
    let doc = report.json();
    ["2d", "bev", "3d"].map(|m| {
        doc["Car"][m]["0.7"]["ap40"][1]
            .as_f64()
            .unwrap_or_else(|| panic!("no Car {m} AP|R40 moderate in {doc}"))
    })
}

/// The `kitti-train/epoch` metadata of a checkpoint.
fn checkpoint_epoch(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    meta.metadata().as_ref().unwrap()["kitti-train/epoch"]
        .parse()
        .unwrap()
}

#[test]
fn overfits_the_fixture_frames_and_detects_their_cars() {
    let root = repo_root();
    let fixtures = root.join("fixtures/kitti");
    let tmp = tempfile::tempdir().unwrap();
    let targets = tmp.path().join("targets");
    write_targets(&fixtures, "trainval", (320, 96), &targets);

    let train = env!("CARGO_BIN_EXE_kitti-train");
    let out = tmp.path().join("run");
    let steps = 160;
    let summary = run(Command::new(train)
        .arg("fit")
        .args(device_flags())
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
            "40",
            // The fixture frames are memorised as they are: no flip or crop.
            "--no-augment",
            // Validation on the same frames, read off the whole curve.
            "--val-split",
            "trainval",
            "--eval-every",
            "40",
            "--val-recall-points",
            "exact",
        ]));
    eprintln!("{summary}");
    for f in [
        "log.csv",
        "loss.png",
        "model.safetensors",
        "best.safetensors",
        "checkpoints/epoch_0040.safetensors",
        "checkpoints/epoch_0080.safetensors",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Each checkpoint records the split of its targets, which
    // `kitti-prep submit --trained-on` reads.
    for f in ["model.safetensors", "checkpoints/epoch_0080.safetensors"] {
        let bytes = std::fs::read(out.join(f)).unwrap();
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let split = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("kitti-train/split"));
        assert_eq!(split.map(String::as_str), Some("trainval"), "{f}");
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
    let depths = tmp.path().join("depth_at_gt.csv");
    run(Command::new(train)
        .arg("predict")
        .args(device_flags())
        .arg("--ckpt")
        .arg(out.join("model.safetensors"))
        .arg("--root")
        .arg(&fixtures)
        .args(["--split", "trainval", "--out"])
        .arg(&pred)
        .arg("--depth-at-gt")
        .arg(&depths));
    let ids: Vec<String> = (0..6).map(|i| format!("{i:06}")).collect();
    let labels = fixtures.join("training/label_2");
    depths_at_gt_are_the_memorised_depths(&labels, &pred, &ids, &depths);
    let ap = car_ap40_2d(&labels, &pred, &ids);
    eprintln!("Car 2D AP|R40 moderate (test's computation): {ap:.2}");
    assert!(ap > 50.0, "Car 2D AP|R40 {ap:.2}");

    // The project's evaluator. Read off the whole curve (--recall-points
    // exact) it must also give more than 50. With the devkit's own recall
    // sampling, three moderate cars cap AP|R40 at 5.0 even for perfect
    // detections, so there the predictions must reach what the labels
    // themselves reach as predictions.
    let split = Dataset::open(&fixtures)
        .and_then(|ds| ds.split(Some("trainval")))
        .unwrap();
    assert_eq!(split.ids, ids, "the fixtures' trainval split");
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
    let car_2d = |dir: &Path, recall_points| car_2d_ap40(&labels, dir, &split.ids, recall_points);
    let exact = car_2d(&pred, RecallPoints::Exact);
    eprintln!(
        "kitti-prep's evaluator, exact recall points, Car 2D AP|R40 (easy, moderate, hard): {exact:?}"
    );
    assert!(
        exact[1] > 50.0,
        "kitti-prep's evaluator: Car 2D AP|R40 moderate {exact:?}"
    );
    let (ours, ceiling) = (
        car_2d(&pred, RecallPoints::Devkit),
        car_2d(&perfect, RecallPoints::Devkit),
    );
    eprintln!("kitti-prep's evaluator (devkit sampling) Car 2D AP|R40: {ours:?}, labels as predictions {ceiling:?}");
    assert!(ceiling[1] > 0.0);
    for k in 0..3 {
        assert!(
            ours[k] >= ceiling[k] - 1e-6,
            "kitti-prep's evaluator: {ours:?} below the labels' own {ceiling:?}"
        );
    }

    // Validation while training: one evaluation per 40 epochs, on the last
    // step row of the epoch (one step an epoch here), equal to what
    // `kitti-prep eval` gives for `predict`'s files of that epoch's
    // checkpoint.
    let val_cols: Vec<usize> = [
        "val_car_2d_r40_mod",
        "val_car_bev_r40_mod",
        "val_car_3d_r40_mod",
    ]
    .iter()
    .map(|c| header.iter().position(|h| h == c).unwrap())
    .collect();
    let epoch_col = header.iter().position(|h| h == "epoch").unwrap();
    let evaluated: Vec<&Vec<f64>> = rows.iter().filter(|r| !r[val_cols[0]].is_nan()).collect();
    let epochs: Vec<usize> = evaluated
        .iter()
        .map(|r| r[epoch_col] as usize + 1)
        .collect();
    assert_eq!(epochs, vec![40, 80, 120, 160]);
    let mut best = (f64::NEG_INFINITY, 0);
    for (row, &epoch) in evaluated.iter().zip(&epochs) {
        let logged: Vec<f64> = val_cols.iter().map(|&c| row[c]).collect();
        let ckpt = out.join(format!("checkpoints/epoch_{epoch:04}.safetensors"));
        let pred_e = tmp.path().join(format!("pred_{epoch}"));
        run(Command::new(train)
            .arg("predict")
            .args(device_flags())
            .arg("--ckpt")
            .arg(&ckpt)
            .arg("--root")
            .arg(&fixtures)
            .args(["--split", "trainval", "--out"])
            .arg(&pred_e));
        let evaluated_files = eval_command_car_moderate(&labels, &pred_e);
        eprintln!("epoch {epoch}: logged Car 2D/BEV/3D AP|R40 mod {logged:?}, eval of predict's files {evaluated_files:?}");
        assert_eq!(
            logged,
            evaluated_files.to_vec(),
            "epoch {epoch}: the validation logged is not eval's figure for the checkpoint"
        );
        if logged[2] > best.0 {
            best = (logged[2], epoch);
        }
    }
    // The last evaluation is of the final weights, which detect the cars.
    let last = evaluated.last().unwrap();
    assert_eq!(last[val_cols[0]], exact[1]);
    assert!(last[val_cols[0]] > 50.0, "{:?}", last);
    // best.safetensors: the first epoch with the highest 3D AP.
    assert_eq!(checkpoint_epoch(&out.join("best.safetensors")), best.1);
    let best_pred = tmp.path().join("pred_best");
    run(Command::new(train)
        .arg("predict")
        .args(device_flags())
        .arg("--ckpt")
        .arg(out.join("best.safetensors"))
        .arg("--root")
        .arg(&fixtures)
        .args(["--split", "trainval", "--out"])
        .arg(&best_pred));
    assert_eq!(eval_command_car_moderate(&labels, &best_pred)[2], best.0);
}

/// `predict --depth-at-gt`: one row per fixture car (every one has its
/// projected centre on the map), keyed by its label line, with the label's
/// z; for each car the targets trained (MonoDLE's kept objects), the
/// memorised network's detection on it (2D IoU above 0.5) was decoded from
/// the same cell, so its z (written with 2 decimals) is the row's depth;
/// and `kitti-prep depth-eval --pred-depths` reads the file without a
/// problem.
fn depths_at_gt_are_the_memorised_depths(
    labels: &Path,
    results: &Path,
    ids: &[String],
    depths: &Path,
) {
    use kitti_prep::eval::object_depths::parse_csv;
    use kitti_prep::kitti::difficulty::monodle_keeps;
    let (rows, problems) = parse_csv(&std::fs::read(depths).unwrap());
    assert!(problems.is_empty(), "{problems:?}");
    let (mut cars, mut trained, mut rel) = (0, 0, 0.0);
    for id in ids {
        let file = read_labels(&labels.join(format!("{id}.txt")), ScoreField::Optional);
        let dets = read_labels(&results.join(format!("{id}.txt")), ScoreField::Required);
        for (line, l) in file.objects() {
            if l.class != Some(ObjectClass::CAR) {
                continue;
            }
            let (_, r) = rows
                .iter()
                .find(|(_, r)| &r.frame == id && r.line == line)
                .unwrap_or_else(|| panic!("no depth row for frame {id} line {line}"));
            assert_eq!((r.class, r.z_gt), (ObjectClass::CAR, l.z));
            cars += 1;
            eprintln!(
                "frame {id} line {line}: z {} depth at its cell {:.3} (trained: {})",
                l.z,
                r.z_pred,
                monodle_keeps(l)
            );
            if !monodle_keeps(l) {
                continue;
            }
            trained += 1;
            rel += (r.z_pred - l.z).abs() / l.z;
            let b = [l.bbox.x1, l.bbox.y1, l.bbox.x2, l.bbox.y2];
            let on_it = dets
                .objects()
                .map(|(_, d)| d)
                .filter(|d| d.class == Some(ObjectClass::CAR))
                .max_by(|a, c| {
                    let iou_of = |d: &kitti_prep::kitti::Label| {
                        iou([d.bbox.x1, d.bbox.y1, d.bbox.x2, d.bbox.y2], b)
                    };
                    iou_of(a).total_cmp(&iou_of(c))
                })
                .unwrap_or_else(|| panic!("frame {id}: no car detection"));
            assert!(
                iou(
                    [on_it.bbox.x1, on_it.bbox.y1, on_it.bbox.x2, on_it.bbox.y2],
                    b
                ) > 0.5,
                "frame {id} line {line}: no detection on the car"
            );
            assert!(
                (on_it.z - r.z_pred).abs() <= 0.005 + 1e-9,
                "frame {id} line {line}: detection z {} but depth at the cell {}",
                on_it.z,
                r.z_pred
            );
        }
    }
    assert!(cars >= 3 && trained >= 2, "{cars} cars, {trained} trained");
    eprintln!(
        "depth at the trained cars' cells: absRel {:.1} % over {trained} cars",
        100.0 * rel / trained as f64
    );
    let argv = [
        "kitti-prep".as_ref(),
        "depth-eval".as_ref(),
        "--gt".as_ref(),
        labels.as_os_str(),
        "--pred-depths".as_ref(),
        depths.as_os_str(),
        "--split".as_ref(),
        "trainval".as_ref(),
        "--format".as_ref(),
        "json".as_ref(),
    ];
    let cli = kitti_prep::cli::Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{e}"));
    let outcome = kitti_prep::cli::run(cli.command).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(outcome, Outcome::Success);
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
        .args(device_flags())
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
