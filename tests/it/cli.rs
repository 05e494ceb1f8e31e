//! The command line as a user meets it: exit codes, usage errors, the JSON
//! report's schema, image-size fallbacks and the help text.

use std::collections::BTreeMap;
use std::path::Path;

use crate::common::{self, fixture_dataset, fixture_ids, fixtures, run};
use clap::CommandFactory;
use serde_json::Value;

fn fixtures_s() -> String {
    fixtures().display().to_string()
}

/// A copy of the six fixture frames under `tmp/ds`.
fn six_frames(tmp: &Path) -> std::path::PathBuf {
    let root = tmp.join("ds");
    let ids = fixture_ids();
    let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
    fixture_dataset(&root, &ids);
    root
}

/// Replaces line `n` (1-based) of a label file by `f(line)`.
fn edit_line(path: &Path, n: usize, f: impl Fn(&str) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    lines[n - 1] = f(&lines[n - 1]);
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

/// Swaps tokens `a` and `b` of a line.
fn swap(line: &str, a: usize, b: usize) -> String {
    let mut t: Vec<&str> = line.split(' ').collect();
    t.swap(a, b);
    t.join(" ")
}

/// Sets token `i` of a line.
fn set(line: &str, i: usize, value: &str) -> String {
    let mut t: Vec<&str> = line.split(' ').collect();
    t[i] = value;
    t.join(" ")
}

fn label(root: &Path, id: &str) -> std::path::PathBuf {
    root.join("training/label_2").join(format!("{id}.txt"))
}

#[test]
fn clean_fixtures_pass_in_text_and_json() {
    let t = run(["validate", &fixtures_s()]);
    t.expect_code(0);
    assert!(
        t.stdout.contains("PASSED: 0 errors, 0 warnings"),
        "{}",
        t.stdout
    );
    let j = run(["validate", &fixtures_s(), "--format", "json"]);
    j.expect_code(0);
    let r = j.json();
    assert_eq!(r["passed"], true);
    assert_eq!(r["problems"].as_array().unwrap().len(), 0);
    assert_eq!(r["frames"], 6);
    let s = run(["validate", &fixtures_s(), "--strict"]);
    s.expect_code(0);
}

#[test]
fn exit_codes_errors_warnings_and_strict() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    let root_s = root.display().to_string();
    // A warning only: alpha of 000002's Car with its sign flipped.
    edit_line(&label(&root, "000002"), 2, |l| set(l, 3, "1.67"));
    let w = run(["validate", &root_s]);
    w.expect_code(0);
    assert!(w.stdout.contains("warning[alpha]"), "{}", w.stdout);
    assert!(
        w.stdout.contains("PASSED: 0 errors, 1 warnings"),
        "{}",
        w.stdout
    );
    let s = run(["validate", &root_s, "--strict"]);
    s.expect_code(1);
    assert!(
        s.stdout.contains("FAILED") && s.stdout.contains("strict"),
        "{}",
        s.stdout
    );
    // A looser tolerance accepts it.
    run(["validate", &root_s, "--strict", "--alpha-tolerance", "4"]).expect_code(0);
    // An error: x1 > x2.
    edit_line(&label(&root, "000004"), 1, |l| swap(l, 4, 6));
    let e = run(["validate", &root_s]);
    e.expect_code(1);
    assert!(
        e.stdout
            .contains("label_2/000004.txt:1: error[box_order]: field x1: "),
        "{}",
        e.stdout
    );
}

#[test]
fn usage_errors_exit_2_with_a_message() {
    let fx = fixtures_s();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out").display().to_string();
    let missing = tmp.path().join("no/such/root").display().to_string();
    let not_dataset = fixtures().join("ImageSets").display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["validate", &missing], "no/such/root"),
        (vec!["validate", &not_dataset], "not a KITTI object dataset"),
        (vec!["validate", &fx, "--split", "nosuch"], "split 'nosuch'"),
        (
            vec!["validate", &fx, "--split", "nosuch"],
            "train, trainval, val",
        ),
        (
            vec!["validate", &fx, "--image-size", "1242"],
            "--image-size",
        ),
        (vec!["validate", &fx, "--image-size", "12x"], "--image-size"),
        (vec!["validate", &fx, "--image-size", "0x375"], "positive"),
        (
            vec!["validate", &fx, "--image-size", "widexhigh"],
            "--image-size",
        ),
        (
            vec!["validate", &fx, "--image-sizes", &missing],
            "no/such/root",
        ),
        (vec!["validate", &fx, "--format", "xml"], "--format"),
        (vec!["validate", &fx, "--min-iou", "half"], "--min-iou"),
        (vec!["validate", &fx, "--no-such-flag"], "--no-such-flag"),
        (vec!["validate"], "<ROOT>"),
        (vec!["frobnicate"], "frobnicate"),
        (vec![], "Usage"),
        (vec!["fix-boxes", &fx], "--out"),
        (vec!["fix-boxes", &missing, "--out", &out], "no/such/root"),
        (
            vec!["fix-boxes", &fx, "--out", &out, "--split", "nosuch"],
            "split 'nosuch'",
        ),
        (
            vec!["fix-boxes", &fx, "--out", &out, "--clip", "round"],
            "--clip",
        ),
        (
            vec!["fix-boxes", &fx, "--out", &out, "--image-size", "x"],
            "--image-size",
        ),
        (
            vec!["fix-boxes", &fx, "--out", &out, "--projection", "z"],
            "--projection",
        ),
    ];
    for (args, fragment) in cases {
        let r = run(&args);
        r.expect_code(2);
        assert!(
            r.stderr.contains(fragment),
            "`{}`: stderr lacks {fragment:?}:\n{}",
            r.command,
            r.stderr
        );
        assert!(r.stdout.is_empty() || args.is_empty(), "{}", r.stdout);
    }
    // None of the failed fix-boxes runs created the output folder's files.
    assert!(!Path::new(&out).exists() || common::dir_names(Path::new(&out)).is_empty());
}

#[test]
fn splits_by_name_by_file_and_the_training_folder_as_root() {
    let v = run([
        "validate",
        &fixtures_s(),
        "--split",
        "val",
        "--format",
        "json",
    ]);
    v.expect_code(0);
    let r = v.json();
    assert_eq!(
        (r["split"].as_str(), r["frames"].as_u64()),
        (Some("val"), Some(4))
    );
    let file = fixtures().join("ImageSets/train.txt").display().to_string();
    let t = run([
        "validate",
        &fixtures_s(),
        "--split",
        &file,
        "--format",
        "json",
    ]);
    t.expect_code(0);
    assert_eq!(t.json()["frames"], 2);
    // Pointing at training/ itself finds ../ImageSets.
    let training = fixtures().join("training").display().to_string();
    let tr = run([
        "validate", &training, "--split", "trainval", "--format", "json",
    ]);
    tr.expect_code(0);
    assert_eq!(tr.json()["frames"], 6);
}

#[test]
fn missing_files_and_image_size_fallbacks() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    let root_s = root.display().to_string();
    std::fs::remove_dir_all(root.join("training/image_2")).unwrap();
    // No images: a layout warning, and one warning counting the frames
    // that got the default size.
    let d = run(["validate", &root_s, "--format", "json"]);
    d.expect_code(0);
    let r = d.json();
    assert_eq!(r["image_sizes"]["default"], 6);
    let problems = r["problems"].as_array().unwrap();
    let default: Vec<&Value> = problems
        .iter()
        .filter(|p| p["check"] == "image_size_default")
        .collect();
    assert_eq!(default.len(), 1, "{problems:?}");
    assert!(default[0]["message"]
        .as_str()
        .unwrap()
        .starts_with("6 frames"));
    assert!(problems
        .iter()
        .any(|p| p["check"] == "layout" && p["severity"] == "warning"));
    // --image-size replaces the default: no such warning.
    let f = run([
        "validate",
        &root_s,
        "--image-size",
        "1242x375",
        "--format",
        "json",
    ]);
    f.expect_code(0);
    let r = f.json();
    assert_eq!(r["image_sizes"]["flag"], 6);
    assert!(!r["problems"]
        .as_array()
        .unwrap()
        .iter()
        .any(|p| p["check"] == "image_size_default"));
    // A size table row wins over --image-size.
    let table = tmp.path().join("sizes.tsv");
    std::fs::write(&table, "# frame width height\n000000 1224 370\n").unwrap();
    let table_s = table.display().to_string();
    let t = run([
        "validate",
        &root_s,
        "--image-sizes",
        &table_s,
        "--image-size",
        "1242x375",
        "--format",
        "json",
    ]);
    t.expect_code(0);
    let r = t.json();
    assert_eq!(
        (
            r["image_sizes"]["table"].as_u64(),
            r["image_sizes"]["flag"].as_u64()
        ),
        (Some(1), Some(5))
    );
    // With a wrong size the boxes no longer fit: 000001's truck reaches x
    // 629.75, outside a 600 px wide image.
    let small = run(["validate", &root_s, "--image-size", "600x375"]);
    small.expect_code(1);
    assert!(small.stdout.contains("000001.txt:1: error[box_bounds]: field x2: 629.75 is outside the image [0, 599] (600x375)"), "{}", small.stdout);
    // --require-images makes a missing PNG an error.
    let req = run([
        "validate",
        &root_s,
        "--image-size",
        "1242x375",
        "--require-images",
    ]);
    req.expect_code(1);
    assert!(
        req.stdout.contains("error[image_missing]"),
        "{}",
        req.stdout
    );

    // A frame whose calib is missing, and one whose label is missing.
    std::fs::remove_file(root.join("training/calib/000003.txt")).unwrap();
    std::fs::remove_file(label(&root, "000004")).unwrap();
    std::fs::create_dir(root.join("ImageSets")).unwrap();
    std::fs::write(root.join("ImageSets/val.txt"), "000003\n000004\n000005\n").unwrap();
    let m = run([
        "validate",
        &root_s,
        "--split",
        "val",
        "--image-size",
        "1242x375",
    ]);
    m.expect_code(1);
    assert!(
        m.stdout
            .contains("calib/000003.txt: error[missing_file]: calib file does not exist"),
        "{}",
        m.stdout
    );
    assert!(
        m.stdout
            .contains("label_2/000004.txt: error[missing_file]: label file does not exist"),
        "{}",
        m.stdout
    );
}

#[test]
fn json_report_schema() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    let root_s = root.display().to_string();
    edit_line(&label(&root, "000002"), 2, |l| swap(l, 4, 6)); // error
    edit_line(&label(&root, "000004"), 1, |l| set(l, 3, "-1.96")); // warning
    std::fs::write(root.join("training/calib/000005.txt"), "P0: 1 2 3\n").unwrap(); // errors
    edit_line(&label(&root, "000005"), 1, |l| set(l, 2, "7")); // error
    let j = run(["validate", &root_s, "--format", "json"]);
    j.expect_code(1);
    let r = j.json();
    let obj = r.as_object().unwrap();
    for key in [
        "schema",
        "version",
        "root",
        "split",
        "frames",
        "objects",
        "image_sizes",
        "passed",
        "strict",
        "totals",
        "by_check",
        "problems",
    ] {
        assert!(obj.contains_key(key), "JSON report lacks {key}: {r}");
    }
    assert_eq!(r["schema"], "kitti-prep/validate/1");
    assert_eq!(r["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(r["root"], root_s.as_str());
    assert_eq!(r["split"], "all");
    assert_eq!(r["frames"], 6);
    // Every non-blank line of the labels is an object (DontCare included).
    let lines: usize = fixture_ids()
        .iter()
        .map(|id| {
            std::fs::read_to_string(label(&root, id))
                .unwrap()
                .lines()
                .filter(|l| !l.trim().is_empty())
                .count()
        })
        .sum();
    assert_eq!(r["objects"].as_u64(), Some(lines as u64));
    assert_eq!(r["image_sizes"], serde_json::json!({"png": 6}));
    assert_eq!(
        (r["passed"].as_bool(), r["strict"].as_bool()),
        (Some(false), Some(false))
    );

    let problems = r["problems"].as_array().unwrap();
    let mut by_check: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for p in problems {
        let p = p.as_object().unwrap();
        let severity = p["severity"].as_str().unwrap();
        assert!(severity == "error" || severity == "warning", "{p:?}");
        assert!(!p["check"].as_str().unwrap().is_empty());
        assert!(p["file"].is_string() || p["file"].is_null());
        assert!(p["line"].is_u64() || p["line"].is_null());
        assert!(p["field"].is_string() || p["field"].is_null());
        assert!(p["frame"].is_string() || p["frame"].is_null());
        assert!(!p["message"].as_str().unwrap().is_empty());
        let c = by_check
            .entry(p["check"].as_str().unwrap().into())
            .or_default();
        if severity == "error" {
            c.0 += 1;
        } else {
            c.1 += 1;
        }
    }
    let (errors, warnings) = by_check
        .values()
        .fold((0, 0), |(e, w), (a, b)| (e + a, w + b));
    assert_eq!(
        r["totals"],
        serde_json::json!({"errors": errors, "warnings": warnings})
    );
    let reported: BTreeMap<String, (u64, u64)> = r["by_check"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                (
                    v["errors"].as_u64().unwrap(),
                    v["warnings"].as_u64().unwrap(),
                ),
            )
        })
        .collect();
    assert_eq!(reported, by_check);

    let find = |check: &str, file_end: &str, line: Option<u64>, field: Option<&str>| {
        problems.iter().any(|p| {
            p["check"] == check
                && p["file"].as_str().is_some_and(|f| f.ends_with(file_end))
                && p["line"].as_u64() == line
                && p["field"].as_str() == field
        })
    };
    assert!(
        find("box_order", "label_2/000002.txt", Some(2), Some("x1")),
        "{problems:?}"
    );
    assert!(
        find("alpha", "label_2/000004.txt", Some(1), Some("alpha")),
        "{problems:?}"
    );
    assert!(
        find("calib_values", "calib/000005.txt", Some(1), Some("P0")),
        "{problems:?}"
    );
    assert!(
        find("calib_key", "calib/000005.txt", None, Some("P2")),
        "{problems:?}"
    );
    // The frame whose calib is unusable still has its labels checked.
    assert!(
        find("range", "label_2/000005.txt", Some(1), Some("occluded")),
        "{problems:?}"
    );
    assert_eq!(errors, 4, "{problems:?}");
}

/// Long flags of a subcommand, from the same clap definition the binary
/// uses, with their help text.
fn declared_flags(sub: &str) -> Vec<(String, String)> {
    let cmd = kitti_prep::cli::Cli::command();
    let sub = cmd.find_subcommand(sub).unwrap();
    sub.get_arguments()
        .filter_map(|a| {
            let long = a.get_long()?;
            let help = a
                .get_long_help()
                .or(a.get_help())
                .map(|h| h.to_string())
                .unwrap_or_default();
            Some((format!("--{long}"), help))
        })
        .collect()
}

#[test]
fn help_lists_and_documents_every_flag() {
    let top = run(["--help"]);
    top.expect_code(0);
    for sub in ["validate", "fix-boxes"] {
        assert!(top.stdout.contains(sub), "{}", top.stdout);
    }
    let required: [(&str, &[&str]); 2] = [
        (
            "validate",
            &[
                "--split",
                "--format",
                "--strict",
                "--alpha-tolerance",
                "--min-iou",
                "--require-images",
                "--max-warnings",
                "--results",
                "--image-size",
                "--image-sizes",
                "--projection",
                "--near",
            ],
        ),
        (
            "fix-boxes",
            &[
                "--out",
                "--split",
                "--clip",
                "--report",
                "--quiet",
                "--image-size",
                "--image-sizes",
                "--projection",
                "--near",
            ],
        ),
    ];
    for (sub, flags) in required {
        let help = run([sub, "--help"]);
        help.expect_code(0);
        let declared = declared_flags(sub);
        for flag in flags {
            assert!(
                declared.iter().any(|(f, _)| f == flag),
                "{sub} has no {flag}"
            );
        }
        for (flag, doc) in &declared {
            // `--image-size` is a prefix of `--image-sizes`: match whole words.
            let listed = help
                .stdout
                .split(|c: char| c.is_whitespace() || c == ',')
                .any(|w| w == flag);
            assert!(
                listed,
                "`{sub} --help` does not list {flag}:\n{}",
                help.stdout
            );
            if flag != "--help" {
                assert!(doc.len() > 10, "{sub} {flag} has no doc comment");
            }
        }
        // ROOT is optional for `validate --results`.
        let root = if sub == "validate" {
            "[ROOT]"
        } else {
            "<ROOT>"
        };
        assert!(help.stdout.contains(root), "{}", help.stdout);
    }
}

/// Runs kitti-prep with standard output sent to `stdout`, standard error
/// captured; returns the exit code and standard error.
fn run_with_stdout(args: &[&str], stdout: std::process::Stdio) -> (Option<i32>, String) {
    let out = std::process::Command::new(crate::common::BIN)
        .args(args)
        .stdout(stdout)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("kitti-prep starts");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A reader that went away (`kitti-prep validate ... | head`) ends the run
/// quietly with 0, for every command that prints a report; a full disk is
/// an error that names what failed, exit 2. Neither panics.
#[test]
fn a_closed_pipe_exits_quietly_and_a_full_disk_exits_2() {
    let fixtures = crate::common::fixtures();
    let root = fixtures.to_str().unwrap();
    let out = tempfile::tempdir().unwrap();
    let dir = |name: &str| out.path().join(name).to_str().unwrap().to_string();
    let gt = fixtures.join("training/label_2");
    let gt = gt.to_str().unwrap();
    let commands: Vec<Vec<String>> = vec![
        vec![
            "validate".into(),
            root.into(),
            "--format".into(),
            "json".into(),
        ],
        vec!["validate".into(), root.into()],
        vec!["fix-boxes".into(), root.into(), "--out".into(), dir("fix")],
        vec![
            "stats".into(),
            root.into(),
            "--out".into(),
            dir("stats"),
            "--no-plots".into(),
        ],
        vec![
            "eval".into(),
            "--gt".into(),
            gt.into(),
            "--pred".into(),
            gt.into(),
        ],
        vec![
            "show".into(),
            root.into(),
            "000000".into(),
            "--out".into(),
            dir("show"),
        ],
    ];
    for args in &commands {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        // A pipe whose read end is closed before the first write.
        let mut child = std::process::Command::new(crate::common::BIN)
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("kitti-prep starts");
        drop(child.stdout.take());
        let done = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(
            done.status.code(),
            Some(0),
            "{args:?} into a closed pipe: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");

        let full = std::fs::File::create("/dev/full").unwrap();
        let (code, stderr) = run_with_stdout(&args, full.into());
        assert_eq!(code, Some(2), "{args:?} into /dev/full: {stderr}");
        assert!(
            stderr.contains("cannot write to standard output: No space left on device"),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// The one output guard, for every command and every output flag: an
/// output that is, lies inside, or contains an input (also through a
/// symlink) is refused with exit 2 and nothing in the dataset changes.
#[test]
fn no_output_flag_can_point_into_an_input() {
    use crate::common::{fixture_dataset, snapshot};
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    fixture_dataset(&root, &["000000", "000001"]);
    let sets = root.join("ImageSets");
    std::fs::create_dir_all(&sets).unwrap();
    std::fs::write(sets.join("trainval.txt"), "000000\n000001\n").unwrap();
    let sizes = tmp.path().join("sizes.tsv");
    std::fs::write(&sizes, "frame width height\n000000 1242 375\n").unwrap();
    let link = tmp.path().join("labels_link");
    std::os::unix::fs::symlink(root.join("training/label_2"), &link).unwrap();
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (r, labels, calib, images) = (
        s(&root),
        s(&root.join("training/label_2")),
        s(&root.join("training/calib")),
        s(&root.join("training/image_2")),
    );
    let split = s(&sets.join("trainval.txt"));
    let sizes_s = s(&sizes);
    let common = ["--split", "trainval", "--image-sizes", sizes_s.as_str()];
    let with = |cmd: &[&str], flag: &str, target: &str| -> Vec<String> {
        let mut v: Vec<String> = cmd.iter().map(|a| a.to_string()).collect();
        v.extend(common.iter().map(|a| a.to_string()));
        v.extend([flag.to_string(), target.to_string()]);
        v
    };
    let out_dir = s(&tmp.path().join("out"));
    let mut cases: Vec<Vec<String>> = Vec::new();
    for target in [
        labels.clone(),
        format!("{labels}/new"),
        s(&link.join("new")),
        s(&root.join("training")),
        calib.clone(),
        images.clone(),
        r.clone(),
    ] {
        cases.push(with(&["fix-boxes", &r], "--out", &target));
        cases.push(with(&["stats", &r, "--no-plots"], "--out", &target));
        cases.push(with(
            &["targets", &r, "--resolution", "320x96"],
            "--out",
            &target,
        ));
        cases.push(with(&["show", &r, "000000"], "--out", &target));
    }
    for target in [
        split.clone(),
        sizes_s.clone(),
        format!("{labels}/report.csv"),
        s(&link.join("000000.txt")),
    ] {
        cases.push(with(
            &["fix-boxes", &r, "--out", &out_dir],
            "--report",
            &target,
        ));
    }
    // eval reads a ground-truth and a result folder (and the split).
    for target in [labels.clone(), format!("{labels}/pr"), s(&link)] {
        cases.push(vec![
            "eval".into(),
            "--gt".into(),
            labels.clone(),
            "--pred".into(),
            calib.clone(),
            "--out".into(),
            target,
        ]);
    }
    cases.push(vec![
        "eval".into(),
        "--gt".into(),
        labels.clone(),
        "--pred".into(),
        s(&tmp.path().join("preds")),
        "--out".into(),
        s(&tmp.path().join("preds/pr")),
    ]);
    std::fs::create_dir_all(tmp.path().join("preds")).unwrap();
    // show's second label set is an input too.
    cases.push(vec![
        "show".into(),
        r.clone(),
        "000000".into(),
        "--labels".into(),
        s(&tmp.path().join("preds")),
        "--out".into(),
        s(&tmp.path().join("preds")),
    ]);
    let before = (snapshot(&root), snapshot(&tmp.path().join("preds")));
    for args in &cases {
        let run = crate::common::run(args);
        run.expect_code(2);
        assert!(
            run.stderr.contains("never writes into its inputs"),
            "{args:?}: {}",
            run.stderr
        );
    }
    let after = (snapshot(&root), snapshot(&tmp.path().join("preds")));
    assert!(before == after, "an input changed");
    assert!(
        !tmp.path().join("out").exists(),
        "a refused run created --out"
    );
}

/// Frame ids come from split files and become file names: one that is a
/// path is refused where the split is read, naming the file and line, for
/// every command; `show`'s positional frames follow the same rule.
#[test]
fn frame_ids_that_are_paths_are_refused_with_their_line() {
    use crate::common::fixture_dataset;
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    fixture_dataset(&root, &["000000"]);
    let split = tmp.path().join("evil.txt");
    for (i, bad) in ["../../X", "/etc/passwd", "000000.txt"].iter().enumerate() {
        std::fs::write(&split, format!("000000\n{bad}\n")).unwrap();
        let (r, sp) = (root.to_str().unwrap(), split.to_str().unwrap());
        let out = tmp.path().join(format!("out{i}"));
        let out = out.to_str().unwrap();
        for args in [
            vec!["validate", r, "--split", sp],
            vec!["fix-boxes", r, "--split", sp, "--out", out],
            vec!["targets", r, "--split", sp, "--out", out],
            vec!["stats", r, "--split", sp, "--out", out, "--no-plots"],
            vec!["show", r, "--split", sp, "--out", out],
        ] {
            let run = crate::common::run(&args);
            run.expect_code(2);
            let want = format!("evil.txt:2: field frame: '{bad}' is not a frame id");
            assert!(run.stderr.contains(&want), "{args:?}: {}", run.stderr);
        }
        let run = crate::common::run(["show", r, bad, "--out", out]);
        assert_eq!(run.code, 1, "{}", run.stderr);
        assert!(run.stderr.contains("is not a frame id"), "{}", run.stderr);
    }
    // A split given as a path that does not exist is not looked up as a
    // name, and an empty split is refused.
    let r = root.to_str().unwrap();
    let run = crate::common::run(["validate", r, "--split", "/missing.txt"]);
    run.expect_code(2);
    assert!(
        run.stderr.contains("split file /missing.txt: no such file"),
        "{}",
        run.stderr
    );
    std::fs::write(&split, "\n\n").unwrap();
    let run = crate::common::run(["validate", r, "--split", split.to_str().unwrap()]);
    run.expect_code(2);
    assert!(run.stderr.contains("lists no frames"), "{}", run.stderr);
}

/// One value never loses a split: a 16th field of 1e20 and z = 1e20 used
/// to make the object table's type inference fail (no manifest, no
/// parquet). Objects with an error of validate (here: occluded -1,
/// truncated -0.5, alpha 7, rotation_y -9) get no slot in targets and are
/// left out of stats, each reported, exit 1; the other frames are written.
#[test]
fn extreme_values_and_invalid_objects_keep_the_other_frames() {
    use crate::common::fixture_dataset;
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("kitti");
    let ids = ["000000", "000001", "000002"];
    fixture_dataset(&root, &ids);
    let sets = root.join("ImageSets");
    std::fs::create_dir_all(&sets).unwrap();
    std::fs::write(sets.join("trainval.txt"), ids.join("\n")).unwrap();
    let label = |id: &str| root.join(format!("training/label_2/{id}.txt"));
    // 000001: a car far away with a score column of 1e20.
    let mut text = std::fs::read_to_string(label("000001")).unwrap();
    text += "Car 0.00 0 0.00 100.00 100.00 150.00 140.00 1.50 1.60 3.90 1.00 1.70 100000000000000000000 0.00 100000000000000000000\n";
    std::fs::write(label("000001"), &text).unwrap();
    // 000002: the range errors of kitti::checks's unit test on one more car.
    let mut text = std::fs::read_to_string(label("000002")).unwrap();
    text += "Car -0.50 -1 7.00 600.00 150.00 700.00 250.00 1.50 1.60 4.00 0.00 1.60 20.00 -9.00\n";
    std::fs::write(label("000002"), &text).unwrap();
    let (r, out) = (root.to_str().unwrap(), tmp.path().join("t"));
    let run = crate::common::run([
        "targets",
        r,
        "--split",
        "trainval",
        "--resolution",
        "320x96",
        "--out",
        out.to_str().unwrap(),
    ]);
    run.expect_code(1);
    for field in ["truncated", "occluded", "alpha", "rotation_y"] {
        let want = format!(
            "000002.txt:{}: error[range]: field {field}",
            text.lines().count()
        );
        assert!(run.stderr.contains(&want), "lacks {want:?}: {}", run.stderr);
    }
    let dir = out.join("trainval");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["frames"], serde_json::json!(ids));
    assert_eq!(manifest["skipped"]["invalid_label"], 1);
    assert!(dir.join("objects.parquet").is_file());
    let csv = std::fs::read_to_string(dir.join("objects.csv")).unwrap();
    assert!(
        csv.contains(",100000000000000000000\n"),
        "the score is kept"
    );
    assert!(csv.contains(",invalid_label,"));
    // No staging folder is left beside the published run.
    let names = crate::common::dir_names(&out);
    assert_eq!(names, ["trainval"], "{names:?}");

    let stats = tmp.path().join("s");
    let run = crate::common::run([
        "stats",
        r,
        "--split",
        "trainval",
        "--no-plots",
        "--format",
        "json",
        "--out",
        stats.to_str().unwrap(),
    ]);
    run.expect_code(1);
    assert!(
        run.stderr.contains("(left out of the tables)"),
        "{}",
        run.stderr
    );
    assert!(stats.join("objects.parquet").is_file());
}
