//! `kitti-prep submit` run as a binary on generated result folders: a good
//! submission of 7518 files zips, unzips to the same bytes and gives the
//! same zip twice; broken ones exit 1, name the file and write nothing.

use std::io::Read as _;
use std::path::Path;

use crate::common::run;

/// One result line; `k` varies boxes and scores so files differ.
fn line(k: usize) -> String {
    let x1 = 10.0 + (k % 50) as f64 * 10.0;
    let class = ["Car", "Pedestrian", "Cyclist"][k % 3];
    format!(
        "{class} -1 -1 0.30 {x1:.2} 150.00 {:.2} 210.00 1.50 1.60 3.90 1.00 1.70 20.00 0.40 {:.4}\n",
        x1 + 60.0,
        (k % 97) as f64 / 97.0
    )
}

/// Writes `n` frames with `per_frame` detections into `dir`.
fn write_results(dir: &Path, n: usize, per_frame: usize) {
    std::fs::create_dir_all(dir).unwrap();
    for i in 0..n {
        let text: String = (0..per_frame).map(|j| line(i * per_frame + j)).collect();
        std::fs::write(dir.join(format!("{i:06}.txt")), text).unwrap();
    }
}

/// A split file of frames 000000..n-1.
fn split_file(root: &Path, n: usize) -> std::path::PathBuf {
    let path = root.join("split.txt");
    let text: String = (0..n).map(|i| format!("{i:06}\n")).collect();
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn good_submission_round_trips_and_is_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 7518, 20);
    let a = tmp.path().join("a.zip");
    let b = tmp.path().join("b.zip");
    let start = std::time::Instant::now();
    let r = run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        a.as_os_str(),
    ]);
    eprintln!(
        "submit of 7518 x 20 took {:?} (debug build)",
        start.elapsed()
    );
    r.expect_code(0);
    assert!(r.stdout.contains("7518 files"), "{}", r.stdout);
    run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        b.as_os_str(),
        "--format".as_ref(),
        "json".as_ref(),
    ])
    .expect_code(0);
    let za = std::fs::read(&a).unwrap();
    assert_eq!(
        za,
        std::fs::read(&b).unwrap(),
        "two runs gave different zips"
    );

    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(za)).unwrap();
    assert_eq!(archive.len(), 7518);
    let mut prev = String::new();
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).unwrap();
        let name = entry.name().to_string();
        assert!(name > prev, "entries not sorted: {prev} then {name}");
        assert!(!name.contains('/'), "{name} not at the root");
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).unwrap();
        assert_eq!(bytes, std::fs::read(results.join(&name)).unwrap(), "{name}");
        prev = name;
    }
}

#[test]
fn existing_zip_is_kept_without_force() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 3, 2);
    let split = split_file(tmp.path(), 3);
    let out = tmp.path().join("out.zip");
    std::fs::write(&out, b"old").unwrap();
    let args = |force: bool| {
        let mut a = vec![
            "submit".into(),
            results.clone().into_os_string(),
            "--out".into(),
            out.clone().into_os_string(),
            "--split".into(),
            split.clone().into_os_string(),
        ];
        if force {
            a.push("--force".into());
        }
        a
    };
    let r = run(args(false));
    r.expect_code(2);
    assert!(r.stderr.contains("--force"), "{}", r.stderr);
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    run(args(true)).expect_code(0);
    assert!(std::fs::read(&out).unwrap().starts_with(b"PK"));
}

/// Runs submit on a 3-frame folder broken by `breakit`; expects exit 1, no
/// zip and each of `wanted` in stderr.
fn broken(breakit: impl FnOnce(&Path), wanted: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 3, 2);
    breakit(&results);
    let split = split_file(tmp.path(), 3);
    let out = tmp.path().join("out.zip");
    let r = run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ]);
    r.expect_code(1);
    for w in wanted {
        assert!(r.stderr.contains(w), "no '{w}' in:\n{}", r.stderr);
    }
    assert!(r.stdout.contains("not written"), "{}", r.stdout);
    assert!(!out.exists(), "a zip was written despite errors");
}

#[test]
fn fifteen_fields_is_an_error_naming_file_and_line() {
    broken(
        |d| {
            let mut text = line(0);
            text.push_str("Car -1 -1 0.3 10 150 70 210 1.5 1.6 3.9 1 1.7 20 0.4\n");
            std::fs::write(d.join("000001.txt"), text).unwrap();
        },
        &["000001.txt:2: error[field_count]", "15 fields"],
    );
}

#[test]
fn nan_score_and_lowercase_class_are_errors() {
    broken(
        |d| {
            std::fs::write(d.join("000000.txt"), line(0).replace("Car", "car")).unwrap();
            let nan = line(1).rsplit_once(' ').unwrap().0.to_string() + " nan\n";
            std::fs::write(d.join("000002.txt"), nan).unwrap();
        },
        &[
            "000000.txt:1: error[class]: field type",
            "000002.txt:1: error[number]: field score",
        ],
    );
}

#[test]
fn missing_file_is_named() {
    broken(
        |d| std::fs::remove_file(d.join("000001.txt")).unwrap(),
        &["error[missing_file]", "000001.txt"],
    );
}

#[test]
fn extra_file_is_named() {
    broken(
        |d| std::fs::write(d.join("000003.txt"), line(0)).unwrap(),
        &["error[extra_file]", "000003.txt"],
    );
}

#[test]
fn subfolder_is_named() {
    broken(
        |d| std::fs::create_dir(d.join("nested")).unwrap(),
        &["error[subfolder]", "nested"],
    );
}

#[test]
fn strict_turns_warnings_into_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 3, 2);
    // A 10 px high box: a warning, not an error.
    std::fs::write(
        results.join("000000.txt"),
        line(0).replace("150.00", "200.00"),
    )
    .unwrap();
    let split = split_file(tmp.path(), 3);
    let out = tmp.path().join("out.zip");
    let base: [&std::ffi::OsStr; 6] = [
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ];
    let mut strict = base.to_vec();
    strict.push("--strict".as_ref());
    let r = run(strict);
    r.expect_code(1);
    assert!(r.stderr.contains("warning[small_box]"), "{}", r.stderr);
    assert!(!out.exists());
    run(base).expect_code(0);
    assert!(out.exists());
}

/// One rule set: a line with x1 >= x2 is an error for `submit` (no zip)
/// and for `eval` (exit 1, the file, line and field named, the line left
/// out), through `kitti::results::line_errors`.
#[test]
fn eval_and_submit_reject_the_same_inverted_box() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 3, 2);
    // Line 2 of 000001.txt: x1 = 300 >= x2 = 200.
    let bad =
        "Car -1 -1 0.30 300.00 150.00 200.00 210.00 1.50 1.60 3.90 1.00 1.70 20.00 0.40 0.5\n";
    std::fs::write(results.join("000001.txt"), line(2) + bad).unwrap();
    let split = split_file(tmp.path(), 3);
    let file = results.join("000001.txt");
    let wanted = format!("{}:2: error[box_order]: field x2", file.display());

    let out = tmp.path().join("out.zip");
    let s = run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ]);
    s.expect_code(1);
    assert!(
        s.stderr
            .contains("000001.txt:2: error[box_order]: field x2"),
        "{}",
        s.stderr
    );
    assert!(!out.exists());

    let gt = crate::common::fixtures().join("training/label_2");
    let e = run([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        "--pred".as_ref(),
        results.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ]);
    e.expect_code(1);
    assert!(
        e.stderr.contains(&wanted),
        "no '{wanted}' in:\n{}",
        e.stderr
    );

    // Without the bad line both accept the folder.
    std::fs::write(results.join("000001.txt"), line(2)).unwrap();
    run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ])
    .expect_code(0);
    run([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        "--pred".as_ref(),
        results.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ])
    .expect_code(0);
}

/// Small boxes are common in real results (half the files of a val run):
/// one warning for the folder with the counts and the first file:line, not
/// one per file.
#[test]
fn small_boxes_are_one_folder_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    write_results(&results, 3, 2);
    let small = |k: usize| line(k).replace("150.00", "200.00");
    std::fs::write(results.join("000000.txt"), small(0) + &small(1)).unwrap();
    std::fs::write(results.join("000002.txt"), line(4) + &small(5)).unwrap();
    let split = split_file(tmp.path(), 3);
    let out = tmp.path().join("out.zip");
    let r = run([
        "submit".as_ref(),
        results.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--split".as_ref(),
        split.as_os_str(),
    ]);
    r.expect_code(0);
    assert_eq!(
        r.stderr.matches("warning[small_box]").count(),
        1,
        "{}",
        r.stderr
    );
    let wanted = format!(
        "{}: warning[small_box]: 2D height under 25 px in 3 lines of 2 files (first 000000.txt:1)",
        results.display()
    );
    assert!(
        r.stderr.contains(&wanted),
        "no '{wanted}' in:\n{}",
        r.stderr
    );
}

/// The committed corpus `fixtures/bad/submissions/`: each folder with its
/// exit code and the problem it must report, with `--split` its
/// `split.txt`. Every folder there is in this table.
#[test]
fn committed_broken_submissions() {
    let corpus = crate::common::repo().join("fixtures/bad/submissions");
    let split = corpus.join("split.txt");
    let cases: [(&str, i32, &str); 4] = [
        ("fifteen_fields", 1, "000001.txt:2: error[field_count]"),
        ("nan_score", 1, "000002.txt:1: error[number]: field score"),
        (
            "lowercase_class",
            1,
            "000000.txt:1: error[class]: field type",
        ),
        ("crlf", 0, "000001.txt: warning[line_ending]"),
    ];
    let mut folders: Vec<String> = std::fs::read_dir(&corpus)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    folders.sort();
    let mut named: Vec<String> = cases.iter().map(|c| c.0.to_string()).collect();
    named.sort();
    assert_eq!(
        folders, named,
        "fixtures/bad/submissions and the table differ"
    );
    let tmp = tempfile::tempdir().unwrap();
    for (case, code, wanted) in cases {
        let out = tmp.path().join(format!("{case}.zip"));
        let r = run([
            "submit".as_ref(),
            corpus.join(case).as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--split".as_ref(),
            split.as_os_str(),
        ]);
        r.expect_code(code);
        assert!(
            r.stderr.contains(wanted),
            "{case}: no '{wanted}' in:\n{}",
            r.stderr
        );
        assert_eq!(out.exists(), code == 0, "{case}: zip written or not");
    }
}
