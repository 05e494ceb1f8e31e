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

/// The committed corpus `fixtures/bad/submissions/` (frames 000000..000002,
/// the fixture labels as detections, each case with one thing broken; its
/// README says what the devkit does with each): every folder with the exit
/// code of `submit` and the problems it must report. `validate --results`
/// reads each the same way (one rule set): the same exit code and the same
/// problems. Every folder there is in this table.
#[test]
fn committed_broken_submissions() {
    let corpus = crate::common::repo().join("fixtures/bad/submissions");
    let split = corpus.join("split.txt");
    let cases: [(&str, i32, &[&str]); 10] = [
        ("intact", 0, &["intact: warning[small_box]"]),
        ("fifteen_fields", 1, &["000001.txt:2: error[field_count]"]),
        ("nan_score", 1, &["000002.txt:1: error[number]: field score"]),
        (
            "lowercase_class",
            0,
            &["000001.txt:1: warning[class_case]: field type"],
        ),
        ("crlf", 0, &["000001.txt: warning[line_ending]"]),
        (
            "nested",
            1,
            &[
                "nested: error[missing_file]: 3 expected files missing: 000000.txt, 000001.txt, 000002.txt",
                "nested: error[subfolder]: 1 subfolders (the server wants the files at the zip's root): data",
            ],
        ),
        (
            "missing_file",
            1,
            &["missing_file: error[missing_file]: 1 expected files missing: 000002.txt"],
        ),
        (
            "extra_file",
            1,
            &["extra_file: error[extra_file]: 2 files that are not an expected NNNNNN.txt: 000003.txt, notes.md"],
        ),
        ("box_order", 1, &["000002.txt:1: error[box_order]: field x2"]),
        (
            "alpha_off",
            0,
            &[
                "000001.txt:1: warning[alpha_off]: field alpha",
                "alpha_off: warning[alpha_off]: alpha = -10 in 1 file (first 000001.txt)",
            ],
        ),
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
        let dir = corpus.join(case);
        let out = tmp.path().join(format!("{case}.zip"));
        let r = run([
            "submit".as_ref(),
            dir.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--split".as_ref(),
            split.as_os_str(),
            "--format".as_ref(),
            "json".as_ref(),
        ]);
        r.expect_code(code);
        let submitted: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        let problems: Vec<String> = submitted["problems"]
            .as_array()
            .unwrap()
            .iter()
            .map(problem_line)
            .collect();
        for w in wanted {
            assert!(
                problems.iter().any(|p| p.contains(w)),
                "{case}: no '{w}' in {problems:#?}"
            );
        }
        assert_eq!(out.exists(), code == 0, "{case}: zip written or not");
        assert_eq!(submitted["written"], code == 0, "{case}");

        let v = run([
            "validate".as_ref(),
            "--results".as_ref(),
            dir.as_os_str(),
            "--split".as_ref(),
            split.as_os_str(),
            "--format".as_ref(),
            "json".as_ref(),
        ]);
        v.expect_code(code);
        let validated: serde_json::Value = serde_json::from_str(&v.stdout).unwrap();
        assert_eq!(validated["problems"], submitted["problems"], "{case}");
        assert_eq!(validated["results"], true);
    }
}

/// A problem of the JSON report as the text report prints it, without the
/// folder's path: `FILE_NAME:LINE: severity[check]: field F: message`.
fn problem_line(p: &serde_json::Value) -> String {
    let file = p["file"].as_str().unwrap_or("");
    let name = Path::new(file)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned());
    let mut s = name.unwrap_or_default();
    if let Some(line) = p["line"].as_u64() {
        s.push_str(&format!(":{line}"));
    }
    s.push_str(&format!(
        ": {}[{}]: ",
        p["severity"].as_str().unwrap(),
        p["check"].as_str().unwrap()
    ));
    if let Some(field) = p["field"].as_str() {
        s.push_str(&format!("field {field}: "));
    }
    s.push_str(p["message"].as_str().unwrap());
    s
}

/// Boxes outside the image are a folder warning where the image size is
/// known (the fixture PNGs, or --image-size), and not checked otherwise.
#[test]
fn boxes_outside_a_known_image_are_one_folder_warning() {
    let corpus = crate::common::repo().join("fixtures/bad/submissions");
    let tmp = tempfile::tempdir().unwrap();
    let results = tmp.path().join("results");
    std::fs::create_dir(&results).unwrap();
    for id in ["000000", "000001", "000002"] {
        std::fs::copy(
            corpus.join(format!("intact/{id}.txt")),
            results.join(format!("{id}.txt")),
        )
        .unwrap();
    }
    // Frame 000002 (1242 px wide): its Car reaches x2 = 1250.
    let text = std::fs::read_to_string(results.join("000002.txt")).unwrap();
    std::fs::write(
        results.join("000002.txt"),
        text.replace("700.07", "1250.00"),
    )
    .unwrap();
    let split = corpus.join("split.txt");
    let images = crate::common::fixtures().join("training/image_2");
    let submit = |extra: &[&str]| {
        let out = tmp.path().join("out.zip");
        let mut args: Vec<std::ffi::OsString> = vec![
            "submit".into(),
            results.clone().into(),
            "--out".into(),
            out.into(),
            "--force".into(),
            "--split".into(),
            split.clone().into(),
        ];
        args.extend(extra.iter().map(Into::into));
        let r = run(args);
        r.expect_code(0);
        r.stderr
    };
    let warned = "warning[box_outside_image]: 2D box more than 1 px outside the image in 1 line of 1 file (first 000002.txt:1)";
    assert!(!submit(&[]).contains("box_outside_image"));
    let with_pngs = submit(&["--images", images.to_str().unwrap()]);
    assert!(with_pngs.contains(warned), "{with_pngs}");
    let with_size = submit(&["--image-size", "1242x375"]);
    assert!(with_size.contains(warned), "{with_size}");
    // A wider image holds the box.
    assert!(!submit(&["--image-size", "1300x375"]).contains("box_outside_image"));
}

/// Writes a safetensors file holding no tensors and the given metadata,
/// as the format lays it out: the header's length (u64, little-endian),
/// then the header.
fn safetensors_with(path: &Path, metadata: serde_json::Value) {
    let header = serde_json::json!({ "__metadata__": metadata }).to_string();
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend(header.as_bytes());
    std::fs::write(path, bytes).unwrap();
}

/// `--trained-on` reads the split from a targets manifest or a kitti-train
/// checkpoint's metadata: `train` is a warning, `trainval` none, a file
/// that does not record it a warning of its own.
#[test]
fn trained_on_reads_manifests_and_checkpoints() {
    let corpus = crate::common::repo().join("fixtures/bad/submissions");
    let tmp = tempfile::tempdir().unwrap();
    let submit = |trained_on: &Path| {
        run([
            "submit".as_ref(),
            corpus.join("intact").as_os_str(),
            "--out".as_ref(),
            tmp.path().join("out.zip").as_os_str(),
            "--force".as_ref(),
            "--split".as_ref(),
            corpus.join("split.txt").as_os_str(),
            "--trained-on".as_ref(),
            trained_on.as_os_str(),
        ])
    };
    let manifest = tmp.path().join("targets");
    std::fs::create_dir(&manifest).unwrap();
    std::fs::write(manifest.join("manifest.json"), r#"{"split": "train"}"#).unwrap();
    let cases = [
        (
            "train.safetensors",
            Some(serde_json::json!({"kitti-train/split": "train"})),
            Some("trained_on_train"),
        ),
        (
            "trainval.safetensors",
            Some(serde_json::json!({"kitti-train/split": "trainval"})),
            None,
        ),
        (
            "old.safetensors",
            Some(serde_json::json!({"kitti-train/step": "10"})),
            Some("trained_on_unknown"),
        ),
        // A targets folder: its manifest.json.
        ("targets", None, Some("trained_on_train")),
    ];
    for (name, meta, warning) in cases {
        let path = tmp.path().join(name);
        if let Some(meta) = meta {
            safetensors_with(&path, meta);
        }
        let r = submit(&path);
        r.expect_code(0);
        for check in ["trained_on_train", "trained_on_unknown"] {
            assert_eq!(
                r.stderr.contains(&format!("warning[{check}]")),
                warning == Some(check),
                "{name}: {}",
                r.stderr
            );
        }
    }
    // Not a checkpoint: exit 2, naming the file.
    let junk = tmp.path().join("junk.safetensors");
    std::fs::write(&junk, b"abc").unwrap();
    let r = submit(&junk);
    r.expect_code(2);
    assert!(
        r.stderr
            .contains("junk.safetensors: not a safetensors checkpoint"),
        "{}",
        r.stderr
    );
}
