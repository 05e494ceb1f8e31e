//! How kitti-train ends when it cannot run: exit 2 with one line naming
//! the file, never a panic; and a closed standard output pipe exits 0.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use anyhow::Context as _;
use kitti_prep::outcome::Outcome;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/kitti")
}

fn train(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kitti-train"))
        .args(args)
        .output()
        .expect("kitti-train starts")
}

/// Exit 2, nothing on stdout, and exactly one stderr line, the error, which
/// contains `needle`.
fn assert_stopped(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(out.stdout.is_empty(), "{:?}", out.stdout);
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("kitti-train: error: "), "{err}");
    assert!(lines[0].contains(needle), "{needle:?} not in {err}");
}

#[test]
fn missing_inputs_and_bad_flags_exit_2_with_one_line_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("missing");
    let fixtures = fixtures();

    // A checkpoint that does not exist: named, with the cause; nothing is
    // created.
    let ckpt = missing.join("model.safetensors");
    let pred = tmp.path().join("pred");
    let out = train(&[
        "predict".as_ref(),
        "--ckpt".as_ref(),
        ckpt.as_os_str(),
        "--root".as_ref(),
        fixtures.as_os_str(),
        "--split".as_ref(),
        "trainval".as_ref(),
        "--out".as_ref(),
        pred.as_os_str(),
    ]);
    assert_stopped(&out, &format!("{}: cannot read: ", ckpt.display()));
    assert!(!pred.exists());

    // A targets folder that does not exist.
    let run = tmp.path().join("run");
    let fit = |extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "fit".as_ref(),
            "--targets".as_ref(),
            missing.as_os_str(),
            "--images".as_ref(),
            fixtures.as_os_str(),
            "--out".as_ref(),
            run.as_os_str(),
        ];
        args.extend(extra.iter().map(|a| std::ffi::OsStr::new(*a)));
        train(&args)
    };
    assert_stopped(&fit(&[]), &format!("{}: cannot read: ", missing.display()));
    assert!(!run.exists());

    // A usage error is found before any file is read.
    assert_stopped(
        &fit(&["--batch", "0"]),
        "kitti-train: error: --batch and --epochs must be at least 1",
    );
}

/// A frame `predict` cannot read is a data error: reported on stderr with
/// its file, left out, and the run goes on and exits 1. The checkpoint is
/// an untrained network saved by the library (no training needed).
#[test]
fn predict_leaves_out_an_unreadable_frame_and_exits_1() {
    use kitti_train::model::{GeoMode, ModelConfig, Network};
    let tmp = tempfile::tempdir().unwrap();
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
    let ckpt = tmp.path().join("model.safetensors");
    kitti_train::ckpt::save(&ckpt, &builder.store.borrow(), &config, &[]).unwrap();

    // The fixtures' images, calibrations and split, less one image.
    let root = tmp.path().join("kitti");
    for dir in ["ImageSets", "training/calib", "training/image_2"] {
        std::fs::create_dir_all(root.join(dir)).unwrap();
        for entry in std::fs::read_dir(fixtures().join(dir)).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(entry.path(), root.join(dir).join(entry.file_name())).unwrap();
        }
    }
    let gone = root.join("training/image_2/000002.png");
    std::fs::remove_file(&gone).unwrap();

    let pred = tmp.path().join("pred");
    let out = train(&[
        "predict".as_ref(),
        "--ckpt".as_ref(),
        ckpt.as_os_str(),
        "--root".as_ref(),
        root.as_os_str(),
        "--split".as_ref(),
        "trainval".as_ref(),
        "--out".as_ref(),
        pred.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("kitti-train: error"),
        "{err}"
    );
    assert!(
        err.contains(&format!("frame 000002: {}: cannot read: ", gone.display())),
        "{err}"
    );
    assert!(err.contains("5 frames written (1 failed)"), "{err}");
    for i in 0..6 {
        let result = pred.join(format!("{i:06}.txt"));
        assert_eq!(result.is_file(), i != 2, "{}", result.display());
    }
}

/// No kitti-train command writes to standard output (progress and
/// summaries go to stderr), so a closed pipe is checked where `main` maps
/// errors: a real `EPIPE`, wrapped the way `kitti_prep::io::write_stdout`
/// wraps it, exits 0; any other error exits 2; the outcomes keep their
/// codes.
#[test]
fn a_closed_stdout_pipe_exits_0_and_other_errors_2() {
    // A write into a pipe whose reader has exited: the child never reads
    // its stdin. Rust ignores SIGPIPE, so the write fails with EPIPE once
    // no process holds the read end (a process another test forks at the
    // same moment may hold it until it execs: write until the error).
    let mut child = Command::new(env!("CARGO_BIN_EXE_kitti-train"))
        .arg("--version")
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    assert!(child.wait().unwrap().success());
    let epipe = loop {
        if let Err(e) = stdin.write(&[b'x'; 4096]) {
            break e;
        }
    };
    assert_eq!(epipe.kind(), std::io::ErrorKind::BrokenPipe);

    let closed: anyhow::Result<Outcome> = Err(epipe).context("cannot write to standard output");
    assert!(kitti_prep::outcome::is_broken_pipe(
        closed.as_ref().unwrap_err()
    ));
    assert_eq!(kitti_train::exit_code(closed), 0);

    let other: anyhow::Result<Outcome> =
        Err(std::io::Error::other("disk full")).context("out/000000.txt: cannot write");
    assert_eq!(kitti_train::exit_code(other), 2);
    assert_eq!(kitti_train::exit_code(Ok(Outcome::Success)), 0);
    assert_eq!(kitti_train::exit_code(Ok(Outcome::DataErrors)), 1);
}

/// The only stdout kitti-train writes is clap's help and version: with the
/// pipe closed before it writes, it still exits 0 without a panic.
#[test]
fn help_into_a_closed_pipe_exits_0_without_a_panic() {
    for flag in ["--help", "--version"] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_kitti-train"))
            .arg(flag)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{flag}: {err}");
        assert!(!err.contains("panicked"), "{flag}: {err}");
    }
}
