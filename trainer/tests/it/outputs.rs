//! kitti-train's outputs go through kitti-prep's one output guard: no
//! `--out` (or `--save-maps`, `--depth-at-gt`) on, inside or around an
//! input, resolved through symlinks; an existing run folder is kept unless
//! `--force`; counts bounded before the work. Every refusal is exit 2 with
//! one line, and the inputs are unchanged byte for byte.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/kitti")
}

fn train(args: &[&OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kitti-train"))
        .args(args)
        .output()
        .expect("kitti-train starts")
}

/// Every file under `dir` with its bytes, sorted by path.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn assert_refused(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(needle), "{needle:?} not in {err}");
}

/// A copy of the fixture dataset (labels and calibs copied, images
/// copied) and an untrained checkpoint of the library.
fn dataset_and_checkpoint(tmp: &Path) -> (PathBuf, PathBuf) {
    use kitti_train::model::{GeoMode, ModelConfig, Network};
    let root = tmp.join("kitti");
    for dir in [
        "ImageSets",
        "training/calib",
        "training/image_2",
        "training/label_2",
    ] {
        std::fs::create_dir_all(root.join(dir)).unwrap();
        for entry in std::fs::read_dir(fixtures().join(dir)).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(entry.path(), root.join(dir).join(entry.file_name())).unwrap();
        }
    }
    let config = ModelConfig {
        width: 2,
        geo: GeoMode::Full,
        classes: vec!["Car".into()],
        mean_sizes: vec![[1.5, 1.6, 3.9]],
        input: (160, 48),
        stride: 4,
    };
    let builder =
        kitti_train::nn::Builder::new(0, &candle_core::Device::Cpu, candle_core::DType::F32);
    Network::new(&builder, config.clone()).unwrap();
    let ckpt = tmp.join("ckpt/model.safetensors");
    std::fs::create_dir_all(ckpt.parent().unwrap()).unwrap();
    kitti_train::ckpt::save(&ckpt, &builder.store.borrow(), &config, &[]).unwrap();
    (root, ckpt)
}

#[test]
fn predict_never_writes_on_inside_or_around_an_input() {
    let tmp = tempfile::tempdir().unwrap();
    let (root, ckpt) = dataset_and_checkpoint(tmp.path());
    let link = tmp.path().join("labels_link");
    std::os::unix::fs::symlink(root.join("training/label_2"), &link).unwrap();
    let before = (snapshot(&root), snapshot(ckpt.parent().unwrap()));
    let predict = |extra: &[&OsStr]| {
        let mut args: Vec<&OsStr> = vec![
            "predict".as_ref(),
            "--ckpt".as_ref(),
            ckpt.as_os_str(),
            "--root".as_ref(),
            root.as_os_str(),
            "--split".as_ref(),
            "trainval".as_ref(),
        ];
        args.extend_from_slice(extra);
        train(&args)
    };
    let labels = root.join("training/label_2");
    let calib_inside = root.join("training/calib/new");
    let split = root.join("ImageSets/trainval.txt");
    for (out, how) in [
        (labels.as_path(), "is the input"),
        (link.as_path(), "is the input"),
        (calib_inside.as_path(), "is inside the input"),
        (root.join("training").as_path(), "contains the input"),
        (ckpt.parent().unwrap(), "contains the input"),
        (split.as_path(), "is the input"),
    ] {
        assert_refused(
            &predict(&["--out".as_ref(), out.as_os_str()]),
            &format!("--out {} {how}", out.display()),
        );
    }
    // The other outputs are checked against the inputs and --out.
    let pred = tmp.path().join("pred");
    assert_refused(
        &predict(&[
            "--out".as_ref(),
            pred.as_os_str(),
            "--save-maps".as_ref(),
            pred.join("maps").as_os_str(),
        ]),
        "--save-maps",
    );
    assert_refused(
        &predict(&[
            "--out".as_ref(),
            pred.as_os_str(),
            "--depth-at-gt".as_ref(),
            split.as_os_str(),
        ]),
        "--depth-at-gt",
    );
    assert!(!pred.exists());
    // A count beyond its limit is refused before the work.
    assert_refused(
        &predict(&[
            "--out".as_ref(),
            pred.as_os_str(),
            "--top-k".as_ref(),
            "4294967296".as_ref(),
        ]),
        "--top-k 4294967296 is above the limit of 1000",
    );
    assert_eq!(before, (snapshot(&root), snapshot(ckpt.parent().unwrap())));

    // A folder holding files is kept unless --force.
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(pred.join("notes.txt"), "mine").unwrap();
    assert_refused(
        &predict(&["--out".as_ref(), pred.as_os_str()]),
        "already holds files",
    );
    assert_eq!(std::fs::read(pred.join("notes.txt")).unwrap(), b"mine");
    let out = predict(&["--out".as_ref(), pred.as_os_str(), "--force".as_ref()]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(pred.join("000000.txt").is_file());
    assert_eq!(before, (snapshot(&root), snapshot(ckpt.parent().unwrap())));
}

#[test]
fn fit_never_writes_into_its_inputs_and_keeps_an_earlier_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (root, _) = dataset_and_checkpoint(tmp.path());
    let targets = tmp.path().join("targets");
    let mut job = kitti_prep::targets::settings::TargetsJob::new(&root, "trainval", &targets);
    job.settings.resolution = (160, 48);
    kitti_prep::targets::build::write_targets(&job).unwrap();
    let before = (snapshot(&root), snapshot(&targets));
    let fit = |out: &Path, extra: &[&str]| {
        let mut args: Vec<&OsStr> = vec![
            "fit".as_ref(),
            "--targets".as_ref(),
            targets.as_os_str(),
            "--images".as_ref(),
            root.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--no-augment".as_ref(),
            "--width".as_ref(),
            "2".as_ref(),
            "--max-steps".as_ref(),
            "1".as_ref(),
            "--batch".as_ref(),
            "6".as_ref(),
        ];
        args.extend(extra.iter().map(OsStr::new));
        train(&args)
    };
    for (dir, how) in [
        ("training/label_2", "is the input"),
        ("training/image_2", "is the input"),
        ("training/calib", "is the input"),
        ("training/label_2/run", "is inside the input"),
        ("training", "contains the input"),
    ] {
        let out = root.join(dir);
        assert_refused(&fit(&out, &[]), &format!("--out {} {how}", out.display()));
    }
    assert_refused(
        &fit(&targets.join("trainval/run"), &[]),
        "is inside the input",
    );
    let run = tmp.path().join("run");
    assert_refused(
        &fit(&run, &["--eval-every", "0", "--val-split", "trainval"]),
        "--eval-every must be at least 1",
    );
    assert!(!run.exists());
    assert_eq!(before, (snapshot(&root), snapshot(&targets)));

    // A first run is written; a second into the same folder is refused
    // and leaves the first as it was; --force trains into it.
    let out = fit(&run, &[]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let first = snapshot(&run);
    assert!(first.iter().any(|(p, _)| p.ends_with("model.safetensors")));
    assert_refused(&fit(&run, &[]), "already holds files");
    assert_eq!(snapshot(&run), first);
    let out = fit(&run, &["--force", "--seed", "1"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_ne!(snapshot(&run), first);
    assert_eq!(before, (snapshot(&root), snapshot(&targets)));
}
