//! The second hostile-input round, as tests: outputs that would land on an
//! input or replace a FIFO or a device node, counts that would exhaust
//! memory or disk, result folders read as the devkit reads them (labels
//! used as predictions, DontCare lines, class case), and the checks and
//! messages that used to lie. Inputs are compared byte for byte after
//! every refused run.

use std::path::{Path, PathBuf};

use crate::common::{fixture_dataset, fixtures, run, shared_kitti, snapshot};

fn s(p: &Path) -> &std::ffi::OsStr {
    p.as_os_str()
}

/// The label files of `ids` in `gt` as a result folder: every line with a
/// score appended (DontCare lines kept or dropped).
fn labels_as_predictions(gt: &Path, ids: &[String], out: &Path, dontcare: bool) {
    std::fs::create_dir_all(out).unwrap();
    for id in ids {
        let text = std::fs::read_to_string(gt.join(format!("{id}.txt"))).unwrap();
        let lines: String = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .filter(|l| dontcare || !l.starts_with("DontCare"))
            .map(|l| format!("{} 1.0\n", l.trim_end()))
            .collect();
        std::fs::write(out.join(format!("{id}.txt")), lines).unwrap();
    }
}

fn split_ids(file: &Path) -> Vec<String> {
    std::fs::read_to_string(file)
        .unwrap()
        .split_whitespace()
        .map(str::to_string)
        .collect()
}

/// Car's AP|R40 (easy, moderate, hard) of one metric at IoU 0.7.
fn car_ap40(v: &serde_json::Value, metric: &str) -> Vec<Option<f64>> {
    v["Car"][metric]["0.7"]["ap40"]
        .as_array()
        .map(|a| a.iter().map(|x| x.as_f64()).collect())
        .unwrap_or_default()
}

fn eval_json(gt: &Path, pred: &Path, split: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "eval".as_ref(),
        "--gt".as_ref(),
        s(gt),
        "--pred".as_ref(),
        s(pred),
        "--split".as_ref(),
        split.as_ref(),
        "--format".as_ref(),
        "json".as_ref(),
    ];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let r = run(&args);
    r.expect_code(0);
    assert!(!r.stderr.contains("error["), "{}", r.stderr);
    (r.json(), r.stderr)
}

#[test]
fn labels_as_predictions_score_100_and_their_dontcare_lines_switch_aos_off() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = fixtures().join("training/label_2");
    let ids = split_ids(&fixtures().join("ImageSets/trainval.txt"));
    let with = tmp.path().join("with_dontcare");
    let without = tmp.path().join("without_dontcare");
    labels_as_predictions(&gt, &ids, &with, true);
    labels_as_predictions(&gt, &ids, &without, false);
    let exact = ["--recall-points", "exact"];

    let (v, stderr) = eval_json(&gt, &with, "trainval", &exact);
    for metric in ["2d", "bev", "3d"] {
        assert_eq!(car_ap40(&v, metric)[1], Some(100.0), "{metric}: {v}");
    }
    // The DontCare lines carry alpha -10: AOS off, as the devkit does.
    assert_eq!(v["Car"]["aos"]["0.7"]["ap40"], serde_json::Value::Null);
    assert!(stderr.contains("AOS is not computed"), "{stderr}");
    // One note for the lines of classes not evaluated, no error per line.
    let notes: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("classes not evaluated"))
        .collect();
    assert_eq!(notes.len(), 1, "{stderr}");
    assert!(notes[0].contains("DontCare 15"), "{stderr}");

    let (v, stderr) = eval_json(&gt, &without, "trainval", &exact);
    for metric in ["2d", "aos", "bev", "3d"] {
        assert_eq!(car_ap40(&v, metric)[1], Some(100.0), "{metric}: {v}");
    }
    assert!(!stderr.contains("AOS is not computed"), "{stderr}");

    // submit reads the folder as eval does: DontCare lines are no error.
    let split = tmp.path().join("split.txt");
    std::fs::write(&split, ids.join("\n") + "\n").unwrap();
    let zip = tmp.path().join("sub.zip");
    let r = run([
        "submit".as_ref(),
        s(&with),
        "--split".as_ref(),
        s(&split),
        "--images".as_ref(),
        s(&fixtures().join("training/image_2")),
        "--out".as_ref(),
        s(&zip),
    ]);
    r.expect_code(0);
    assert!(zip.is_file());
    assert!(!r.stderr.contains("error["), "{}", r.stderr);
    assert!(r.stderr.contains("note: ") && r.stderr.contains("read and ignored"));
    assert!(r.stderr.contains("warning[alpha_off]"), "{}", r.stderr);
}

#[test]
fn labels_as_predictions_on_the_shared_val_split_score_100() {
    let Some(root) = shared_kitti("labels as predictions on val") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let gt = root.join("training/label_2");
    let ids = split_ids(&root.join("ImageSets/val.txt"));
    let with = tmp.path().join("with_dontcare");
    let without = tmp.path().join("without_dontcare");
    labels_as_predictions(&gt, &ids, &with, true);
    labels_as_predictions(&gt, &ids, &without, false);
    let (v, stderr) = eval_json(&gt, &with, "val", &[]);
    for metric in ["2d", "bev", "3d"] {
        for (d, ap) in car_ap40(&v, metric).into_iter().enumerate() {
            assert_eq!(ap, Some(100.0), "{metric} difficulty {d}");
        }
    }
    assert_eq!(v["Car"]["aos"]["0.7"]["ap40"], serde_json::Value::Null);
    assert!(stderr.contains("AOS is not computed"), "{stderr}");
    let (v, _) = eval_json(&gt, &without, "val", &[]);
    for metric in ["2d", "aos", "bev", "3d"] {
        assert_eq!(car_ap40(&v, metric)[1], Some(100.0), "{metric}");
    }
}

#[test]
fn ground_truth_class_case_is_folded_as_in_the_results() {
    let tmp = tempfile::tempdir().unwrap();
    let ids = split_ids(&fixtures().join("ImageSets/trainval.txt"));
    let gt = tmp.path().join("label_2");
    std::fs::create_dir_all(&gt).unwrap();
    for id in &ids {
        let text = std::fs::read_to_string(fixtures().join(format!("training/label_2/{id}.txt")))
            .unwrap()
            .replace("Car ", "car ");
        std::fs::write(gt.join(format!("{id}.txt")), text).unwrap();
    }
    let split = tmp.path().join("split.txt");
    std::fs::write(&split, ids.join("\n") + "\n").unwrap();
    let pred = tmp.path().join("pred");
    labels_as_predictions(&fixtures().join("training/label_2"), &ids, &pred, false);
    let (v, _) = eval_json(
        &gt,
        &pred,
        split.to_str().unwrap(),
        &["--recall-points", "exact"],
    );
    assert_eq!(car_ap40(&v, "3d")[1], Some(100.0), "{v}");
}

#[test]
fn a_class_without_objects_or_detections_is_not_evaluated() {
    let tmp = tempfile::tempdir().unwrap();
    let (gt, pred) = (tmp.path().join("gt"), tmp.path().join("pred"));
    std::fs::create_dir_all(&gt).unwrap();
    let car = "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59";
    std::fs::write(gt.join("000000.txt"), format!("{car}\n")).unwrap();
    labels_as_predictions(&gt, &["000000".into()], &pred, true);
    let split = tmp.path().join("split.txt");
    std::fs::write(&split, "000000\n").unwrap();
    let args = |format: &str| {
        vec![
            "eval".to_string(),
            "--gt".into(),
            gt.display().to_string(),
            "--pred".into(),
            pred.display().to_string(),
            "--split".into(),
            split.display().to_string(),
            "--classes".into(),
            "Car,Pedestrian".into(),
            "--format".into(),
            format.into(),
        ]
    };
    let r = run(args("json"));
    r.expect_code(0);
    let v = r.json();
    assert!(
        v.get("Car").is_some() && v.get("Pedestrian").is_none(),
        "{v}"
    );
    let r = run(args("text"));
    r.expect_code(0);
    assert!(
        r.stdout
            .contains("Pedestrian: no objects and no detections in the split: not evaluated"),
        "{}",
        r.stdout
    );
    assert!(!r.stdout.contains("pedestrian_detection"), "{}", r.stdout);
}

#[test]
fn submit_never_replaces_an_input_a_fifo_or_a_device_node() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    let ids: Vec<String> = (0..6).map(|i| format!("{i:06}")).collect();
    let id_refs: Vec<&str> = ids.iter().map(String::as_str).collect();
    fixture_dataset(&root, &id_refs);
    let pred = tmp.path().join("pred");
    labels_as_predictions(&root.join("training/label_2"), &ids, &pred, false);
    let split = tmp.path().join("s.txt");
    std::fs::write(&split, ids.join("\n") + "\n").unwrap();
    let sizes = tmp.path().join("sizes.tsv");
    std::fs::write(&sizes, "frame width height\n000000 1242 375\n").unwrap();
    let fifo = tmp.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    // A link to a device node: were it replaced, only the link would go.
    let device = tmp.path().join("null_link");
    std::os::unix::fs::symlink("/dev/null", &device).unwrap();
    let images = root.join("training/image_2");
    let before = (
        snapshot(&root),
        snapshot(&pred),
        std::fs::read(&split).unwrap(),
    );
    let submit = |out: &Path, extra: &[&std::ffi::OsStr]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "submit".as_ref(),
            s(&pred),
            "--split".as_ref(),
            s(&split),
            "--force".as_ref(),
            "--out".as_ref(),
            s(out),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let cases: Vec<(PathBuf, Vec<&std::ffi::OsStr>, &str)> = vec![
        (split.clone(), vec![], "is the input"),
        (
            sizes.clone(),
            vec!["--image-sizes".as_ref(), s(&sizes)],
            "is the input",
        ),
        (
            images.join("000000.png"),
            vec!["--images".as_ref(), s(&images)],
            "is inside the input",
        ),
        (pred.join("x.zip"), vec![], "is inside the input"),
        (fifo.clone(), vec![], "is a FIFO"),
        (device.clone(), vec![], "is a device node"),
        (tmp.path().to_path_buf(), vec![], "contains the input"),
    ];
    for (out, extra, needle) in &cases {
        let r = submit(out, extra);
        r.expect_code(2);
        assert!(r.stderr.contains(needle), "{needle}: {}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    }
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(std::fs::symlink_metadata(&device)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(
        before,
        (
            snapshot(&root),
            snapshot(&pred),
            std::fs::read(&split).unwrap()
        )
    );
}

#[test]
fn an_output_of_the_wrong_kind_is_refused_before_any_table_is_printed() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("existing.txt");
    std::fs::write(&file, "keep").unwrap();
    let f = fixtures();
    let gt = f.join("training/label_2");
    let pred = tmp.path().join("pred");
    labels_as_predictions(&gt, &crate::common::fixture_ids(), &pred, false);
    let runs = [
        run([
            "eval".as_ref(),
            "--gt".as_ref(),
            s(&gt),
            "--pred".as_ref(),
            s(&pred),
            "--out".as_ref(),
            s(&file),
        ]),
        run([
            "depth-eval".as_ref(),
            "--gt".as_ref(),
            s(&gt),
            "--pred".as_ref(),
            s(&pred),
            "--out".as_ref(),
            s(&file),
        ]),
        run([
            "show".as_ref(),
            s(&f),
            "000000".as_ref(),
            "--out".as_ref(),
            s(&file),
        ]),
    ];
    for r in &runs {
        r.expect_code(2);
        assert!(r.stdout.is_empty(), "{}", r.stdout);
        assert!(r.stderr.contains("is a file, not a folder"), "{}", r.stderr);
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
}

#[test]
fn counts_beyond_their_limits_stop_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let f = fixtures();
    let out = tmp.path().join("t");
    let r = run([
        "targets".as_ref(),
        s(&f),
        "--split".as_ref(),
        "trainval".as_ref(),
        "--out".as_ref(),
        s(&out),
        "--augment".as_ref(),
        "4294967296".as_ref(),
    ]);
    r.expect_code(2);
    assert!(
        r.stderr
            .contains("--augment 4294967296 is above the limit of 1000"),
        "{}",
        r.stderr
    );
    assert!(!out.exists());
    let gt = f.join("training/label_2");
    let pred = tmp.path().join("pred");
    labels_as_predictions(&gt, &crate::common::fixture_ids(), &pred, false);
    let r = run([
        "eval".as_ref(),
        "--gt".as_ref(),
        s(&gt),
        "--pred".as_ref(),
        s(&pred),
        "--bootstrap".as_ref(),
        "1000000000".as_ref(),
    ]);
    r.expect_code(2);
    assert!(
        r.stderr.contains("above the limit of 100000"),
        "{}",
        r.stderr
    );
    assert!(r.stdout.is_empty());
    let r = run([
        "check-aug".as_ref(),
        s(&f),
        "--copies".as_ref(),
        "4294967296".as_ref(),
    ]);
    r.expect_code(2);
    assert!(r
        .stderr
        .contains("--copies 4294967296 is above the limit of 1000"));
    let r = run([
        "targets".as_ref(),
        s(&f),
        "--split".as_ref(),
        "trainval".as_ref(),
        "--out".as_ref(),
        s(&out),
        "--resolution".as_ref(),
        "1000000x384".as_ref(),
        "--stride".as_ref(),
        "1".as_ref(),
    ]);
    r.expect_code(2);
    assert!(r.stderr.contains("above the limit of 8192"), "{}", r.stderr);
}

#[test]
fn checks_that_could_be_switched_off_or_lie_now_refuse_or_warn() {
    let tmp = tempfile::tempdir().unwrap();
    let f = fixtures();
    let check_aug = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec!["check-aug".into(), f.clone().into()];
        args.extend(extra.iter().map(|a| a.into()));
        run(&args)
    };
    for (flags, needle) in [
        (
            &["--tolerance", "nan"][..],
            "--tolerance NaN: not a distance",
        ),
        (&["--tolerance", "-1"][..], "not a distance"),
        (
            &["--augment", "scale=1.2,scale=0.8"][..],
            "scale given twice",
        ),
        (&["--augment", "flip,flip"][..], "flip given twice"),
        (
            &["--augment", "shift=1e300,1e300"][..],
            "shift x 1e300 is beyond 10000 pixels",
        ),
    ] {
        let r = check_aug(flags);
        r.expect_code(2);
        assert!(r.stderr.contains(needle), "{flags:?}: {}", r.stderr);
        assert!(!r.stderr.contains("label_2"), "{}", r.stderr);
    }
    // An empty root has nothing to check.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(empty.join("training/label_2")).unwrap();
    std::fs::create_dir_all(empty.join("training/calib")).unwrap();
    let r = run(["check-aug".as_ref(), s(&empty)]);
    r.expect_code(2);
    assert!(r.stderr.contains("no frames to check"), "{}", r.stderr);
    // validate --results and depth-eval on empty folders.
    let r = run([
        "validate".as_ref(),
        "--results".as_ref(),
        s(&empty.join("training/label_2")),
    ]);
    r.expect_code(2);
    assert!(r.stderr.contains("no result file"), "{}", r.stderr);
    let r = run([
        "depth-eval".as_ref(),
        "--gt".as_ref(),
        s(&empty.join("training/label_2")),
        "--pred".as_ref(),
        s(&empty.join("training/calib")),
    ]);
    r.expect_code(2);
    assert!(r.stderr.contains("no frames to evaluate"), "{}", r.stderr);

    // eval's thresholds and negative values.
    let gt = f.join("training/label_2");
    let pred = tmp.path().join("pred");
    labels_as_predictions(&gt, &crate::common::fixture_ids(), &pred, false);
    let eval = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec![
            "eval".into(),
            "--gt".into(),
            gt.clone().into(),
            "--pred".into(),
            pred.clone().into(),
        ];
        args.extend(extra.iter().map(|a| a.into()));
        run(&args)
    };
    for (flags, needle) in [
        (&["--iou", "1"][..], "--iou: 1 is not an overlap in (0, 1)"),
        (&["--iou", "-0.5"][..], "--iou: -0.5 is not an overlap"),
        (&["--iou", "0.7,0.7"][..], "--iou: 0.7 given twice"),
        (&["--iou", "1e300"][..], "--iou: 1e300 is not"),
        (
            &["--bootstrap", "10", "--seed", "-1"][..],
            "invalid value '-1' for '--seed",
        ),
    ] {
        let r = eval(flags);
        r.expect_code(2);
        assert!(r.stderr.contains(needle), "{flags:?}: {}", r.stderr);
        assert!(!r.stderr.contains("unexpected argument"), "{}", r.stderr);
    }
    // A frame listed twice is counted twice, with a warning.
    let split = tmp.path().join("dup.txt");
    std::fs::write(&split, "000000\n000001\n000000\n").unwrap();
    let r = eval(&["--split", split.to_str().unwrap()]);
    r.expect_code(0);
    assert!(
        r.stderr
            .contains("1 frames listed more than once (the first '000000')"),
        "{}",
        r.stderr
    );
    // A split file with a byte-order mark.
    let bom = tmp.path().join("bom.txt");
    std::fs::write(&bom, "\u{feff}000001\n").unwrap();
    let r = eval(&["--split", bom.to_str().unwrap()]);
    r.expect_code(2);
    assert!(r.stderr.contains("byte-order mark"), "{}", r.stderr);
    assert!(!r.stderr.contains("\u{feff}"), "{}", r.stderr);
}

#[test]
fn show_reports_invalid_labels_and_draws_what_eval_reads_of_a_result_file() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    fixture_dataset(&root, &["000000", "000001"]);
    // An invalid label (occluded -1) is drawn and reported, exit 1.
    let label = root.join("training/label_2/000001.txt");
    let text = std::fs::read_to_string(&label).unwrap();
    let first = text.lines().next().unwrap();
    let mut tokens: Vec<&str> = first.split(' ').collect();
    tokens[2] = "-1";
    std::fs::write(&label, text.replacen(first, &tokens.join(" "), 1)).unwrap();
    let out = tmp.path().join("png");
    let r = run([
        "show".as_ref(),
        s(&root),
        "000001".as_ref(),
        "--out".as_ref(),
        s(&out),
    ]);
    r.expect_code(1);
    assert!(r.stderr.contains("000001.txt:1: error["), "{}", r.stderr);
    assert!(out.join("000001.png").is_file());

    // --pred: a 15-field line and an empty box drop only those lines.
    let pred = tmp.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    let good = "Car -1 -1 0.5 100.0 120.0 200.0 180.0 1.5 1.6 3.9 1.0 1.7 20.0 0.4 0.9";
    let fifteen = "Car -1 -1 0.5 100.0 120.0 200.0 180.0 1.5 1.6 3.9 1.0 1.7 20.0 0.4";
    let empty_box = "Car -1 -1 0.5 300.0 120.0 200.0 180.0 1.5 1.6 3.9 1.0 1.7 20.0 0.4 0.9";
    std::fs::write(
        pred.join("000000.txt"),
        format!("{good}\n{fifteen}\n{empty_box}\n"),
    )
    .unwrap();
    let out2 = tmp.path().join("png2");
    let r = run([
        "show".as_ref(),
        s(&root),
        "000000".as_ref(),
        "--pred".as_ref(),
        s(&pred),
        "--out".as_ref(),
        s(&out2),
    ]);
    r.expect_code(1);
    assert!(
        r.stderr.contains("000000.txt:2: error[field_count]"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("000000.txt:3: error[box_order]"),
        "{}",
        r.stderr
    );
    assert!(out2.join("000000.png").is_file(), "{}", r.stderr);
}

#[test]
fn runs_that_would_publish_nothing_or_lose_frames_say_so() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    fixture_dataset(&root, &["000000", "000001"]);
    // targets: every frame failing publishes no run.
    for id in ["000000", "000001"] {
        std::fs::remove_file(root.join(format!("training/calib/{id}.txt"))).unwrap();
        std::fs::write(root.join(format!("training/calib/{id}.txt")), "nonsense\n").unwrap();
    }
    let split = tmp.path().join("s.txt");
    std::fs::write(&split, "000000\n000001\n").unwrap();
    let out = tmp.path().join("t");
    let r = run([
        "targets".as_ref(),
        s(&root),
        "--split".as_ref(),
        s(&split),
        "--out".as_ref(),
        s(&out),
    ]);
    r.expect_code(1);
    assert!(r.stderr.contains("every frame of split"), "{}", r.stderr);
    assert!(
        crate::common::dir_names(&out).is_empty(),
        "{:?}",
        crate::common::dir_names(&out)
    );

    // fix-boxes: a frame with an unknown class is copied unchanged.
    let root2 = tmp.path().join("kitti2");
    fixture_dataset(&root2, &["000000", "000001"]);
    let label = root2.join("training/label_2/000001.txt");
    let original = std::fs::read_to_string(&label).unwrap();
    let class = original.split(' ').next().unwrap();
    let text = original.replacen(class, "Automobile", 1);
    std::fs::write(&label, &text).unwrap();
    let fixed = tmp.path().join("fixed");
    let r = run([
        "fix-boxes".as_ref(),
        s(&root2),
        "--split".as_ref(),
        s(&split),
        "--out".as_ref(),
        s(&fixed),
    ]);
    r.expect_code(1);
    assert_eq!(
        std::fs::read_to_string(fixed.join("000001.txt")).unwrap(),
        text
    );
    assert!(fixed.join("000000.txt").is_file());
    assert!(r.stderr.contains("copied unchanged"), "{}", r.stderr);

    // A result file whose name holds a newline stays on one line.
    let results = tmp.path().join("results");
    std::fs::create_dir_all(&results).unwrap();
    std::fs::write(results.join("a\nb.txt"), "x\n").unwrap();
    std::fs::write(results.join("000000.txt"), "").unwrap();
    let r = run(["validate".as_ref(), "--results".as_ref(), s(&results)]);
    let line = r
        .stdout
        .lines()
        .find(|l| l.contains("extra_file"))
        .unwrap_or_else(|| panic!("{}", r.stdout));
    assert!(line.contains("a\\nb.txt"), "{line}");

    // Standard output closed: exit 2, not 0 with the report lost.
    let status = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "'{}' validate '{}' >&-",
            crate::common::BIN,
            fixtures().display()
        ))
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&status.stderr).contains("standard output is closed"));
}

#[test]
fn depth_eval_prints_huge_errors_readably_and_reports_rows_outside_the_split() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = tmp.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    let car = "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 15.00 -1.59";
    std::fs::write(gt.join("000000.txt"), format!("{car}\n")).unwrap();
    let pred = tmp.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(
        pred.join("000000.txt"),
        format!("{} 0.9\n", car.replace(" 15.00 ", " 1e300 ")),
    )
    .unwrap();
    let split = tmp.path().join("s.txt");
    std::fs::write(&split, "000000\n").unwrap();
    let depth_eval = |format: &str| {
        run([
            "depth-eval".as_ref(),
            "--gt".as_ref(),
            s(&gt),
            "--pred".as_ref(),
            s(&pred),
            "--split".as_ref(),
            s(&split),
            "--classes".as_ref(),
            "Car".as_ref(),
            "--format".as_ref(),
            format.as_ref(),
        ])
    };
    let r = depth_eval("text");
    r.expect_code(0);
    assert!(r.stdout.lines().all(|l| l.len() < 200), "{}", r.stdout);
    assert!(r.stdout.contains("inf"), "{}", r.stdout);
    let r = depth_eval("json");
    r.expect_code(0);
    let v = r.json();
    let cell = v["Car"]
        .as_object()
        .unwrap()
        .values()
        .find(|c| c["matched"].as_u64() == Some(1))
        .unwrap_or_else(|| panic!("{v}"))
        .clone();
    assert_eq!(cell["sq_rel"], serde_json::json!("inf"), "{v}");
    assert!(cell["abs_rel"].as_f64().unwrap() > 1e300, "{v}");

    // --pred-depths rows of frames outside the split.
    let table = tmp.path().join("depths.csv");
    std::fs::write(
        &table,
        "frame,line,class,z_gt,z_pred\n000000,1,Car,15,14\n000009,1,Car,10,11\n",
    )
    .unwrap();
    let r = run([
        "depth-eval".as_ref(),
        "--gt".as_ref(),
        s(&gt),
        "--pred-depths".as_ref(),
        s(&table),
        "--split".as_ref(),
        s(&split),
    ]);
    assert!(
        r.stderr.contains(
            "1 rows are of frames not in the split (the first, line 3, of frame '000009')"
        ),
        "{}",
        r.stderr
    );
}

#[test]
fn a_root_of_jpg_images_is_named_as_such() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    fixture_dataset(&root, &["000000"]);
    let png = root.join("training/image_2/000000.png");
    std::fs::remove_file(&png).unwrap();
    std::fs::write(root.join("training/image_2/000000.jpg"), b"not really").unwrap();
    let r = run(["validate".as_ref(), s(&root)]);
    assert!(r.stdout.contains("holds 1 .jpg images"), "{}", r.stdout);
}
