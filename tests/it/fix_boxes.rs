//! `fix-boxes` on the fixture dataset: what it writes, what it leaves
//! alone, its report, its refusals and its failure modes.

use std::path::{Path, PathBuf};

use crate::common::{
    self, assert_only_boxes_changed, dir_names, fixture_dataset, fixture_ids, fixtures, run,
    snapshot, token_spans, BOX,
};

const REPORT_HEADER: [&str; 17] = [
    "frame",
    "line",
    "class",
    "truncated",
    "occluded",
    "depth",
    "ann_x1",
    "ann_y1",
    "ann_x2",
    "ann_y2",
    "new_x1",
    "new_y1",
    "new_x2",
    "new_y2",
    "iou",
    "status",
    "near_clipped",
];

const STATUSES: [&str; 5] = [
    "inside",
    "clipped_to_image",
    "kept_outside_image",
    "kept_behind_camera",
    "kept_invalid_box",
];

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn six_frames(tmp: &Path) -> PathBuf {
    let root = tmp.join("ds");
    let ids = fixture_ids();
    let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
    fixture_dataset(&root, &ids);
    root
}

fn label_path(root: &Path, id: &str) -> PathBuf {
    root.join("training/label_2").join(format!("{id}.txt"))
}

/// The tokens of every line of a file, as strings.
fn token_lines(bytes: &[u8]) -> Vec<Vec<String>> {
    common::lines_with_ends(bytes)
        .into_iter()
        .map(|l| {
            token_spans(l)
                .into_iter()
                .map(|(a, b)| String::from_utf8_lossy(&l[a..b]).into_owned())
                .collect()
        })
        .collect()
}

fn read_report(path: &Path) -> Vec<csv::StringRecord> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    assert_eq!(header, REPORT_HEADER, "report columns");
    r.records().map(Result::unwrap).collect()
}

/// P2 of a calib file, row-major.
fn p2(calib: &Path) -> [f64; 12] {
    let text = std::fs::read_to_string(calib).unwrap();
    let line = text.lines().find(|l| l.starts_with("P2:")).unwrap();
    let v: Vec<f64> = line[3..]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    v.try_into().unwrap()
}

/// Bounds of the 8 projected corners (the devkit's corner order and
/// rotation), dividing by the homogeneous coordinate: for a box wholly in
/// front of the camera and inside the image this is the fixed box.
fn projected_bounds(p: &[f64; 12], t: &[f64]) -> [f64; 4] {
    let (h, w, l, x, y, z, ry) = (t[8], t[9], t[10], t[11], t[12], t[13], t[14]);
    let (c, sn) = (ry.cos(), ry.sin());
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (dx, dz) in [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)] {
        for dy in [0.0, -h] {
            let (ox, oz) = (dx * l / 2.0, dz * w / 2.0);
            let q = [c * ox + sn * oz + x, dy + y, -sn * ox + c * oz + z, 1.0];
            let row = |r: usize| (0..4).map(|k| p[4 * r + k] * q[k]).sum::<f64>();
            let (u, v) = (row(0) / row(2), row(1) / row(2));
            b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
    }
    b
}

fn iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    inter / union
}

fn num(r: &csv::StringRecord, col: &str) -> f64 {
    let i = REPORT_HEADER.iter().position(|c| *c == col).unwrap();
    r[i].parse()
        .unwrap_or_else(|_| panic!("column {col}: {:?}", &r[i]))
}

fn col<'a>(r: &'a csv::StringRecord, col: &str) -> &'a str {
    &r[REPORT_HEADER.iter().position(|c| *c == col).unwrap()]
}

#[test]
fn rewrites_every_fixture_frame_changing_only_box_tokens() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let report = tmp.path().join("report.csv");
    let before = snapshot(&fixtures());
    let r = run([
        "fix-boxes",
        &s(&fixtures()),
        "--out",
        &s(&out),
        "--report",
        &s(&report),
    ]);
    r.expect_code(0);
    assert_eq!(
        snapshot(&fixtures()),
        before,
        "fix-boxes modified its input"
    );
    assert!(r.stdout.contains("wrote 6 of 6 frames"), "{}", r.stdout);
    for table in [
        "| depth | objects | mean IoU | moved > 2 px |",
        "| truncation |",
        "| 0-10 m |",
        "| 40+ m |",
    ] {
        assert!(
            r.stdout.contains(table),
            "summary lacks {table:?}:\n{}",
            r.stdout
        );
    }

    let ids = fixture_ids();
    let expected: Vec<String> = ids.iter().map(|id| format!("{id}.txt")).collect();
    assert_eq!(
        dir_names(&out),
        expected,
        "exactly one file per frame, no temp files"
    );
    let mut changed = 0;
    for id in &ids {
        let input = std::fs::read(label_path(&fixtures(), id)).unwrap();
        let output = std::fs::read(out.join(format!("{id}.txt"))).unwrap();
        changed += assert_only_boxes_changed(&input, &output, id);
    }
    assert!(changed > 0, "no box changed: nothing was fixed");

    // One report row per non-DontCare object, in file order.
    let rows = read_report(&report);
    let mut objects = Vec::new();
    for id in &ids {
        let input = std::fs::read(label_path(&fixtures(), id)).unwrap();
        for (n, toks) in token_lines(&input).into_iter().enumerate() {
            if !toks.is_empty() && toks[0] != "DontCare" {
                objects.push((id.clone(), n + 1, toks));
            }
        }
    }
    assert_eq!(rows.len(), objects.len());
    for (row, (id, line, toks)) in rows.iter().zip(&objects) {
        assert_eq!(
            (col(row, "frame"), col(row, "line")),
            (id.as_str(), line.to_string().as_str())
        );
        assert_eq!(col(row, "class"), toks[0]);
        let t: Vec<f64> = toks[1..].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(num(row, "truncated"), t[0]);
        assert_eq!(num(row, "occluded"), t[1]);
        assert_eq!(num(row, "depth"), t[12]);
        let ann = [
            num(row, "ann_x1"),
            num(row, "ann_y1"),
            num(row, "ann_x2"),
            num(row, "ann_y2"),
        ];
        assert_eq!(ann, [t[3], t[4], t[5], t[6]]);
        // The new box in the report is the one written to the file.
        let output = std::fs::read(out.join(format!("{id}.txt"))).unwrap();
        let written = &token_lines(&output)[line - 1];
        for (k, c) in ["new_x1", "new_y1", "new_x2", "new_y2"].iter().enumerate() {
            assert_eq!(col(row, c), written[BOX + k], "{id}:{line} {c}");
        }
        let new = [
            num(row, "new_x1"),
            num(row, "new_y1"),
            num(row, "new_x2"),
            num(row, "new_y2"),
        ];
        assert!(
            (num(row, "iou") - iou(ann, new)).abs() < 1e-4,
            "{id}:{line} iou"
        );
        assert!(
            STATUSES.contains(&col(row, "status")),
            "{:?}",
            col(row, "status")
        );
        assert!(["true", "false"].contains(&col(row, "near_clipped")));
        // Every fixture object lies inside its image: the fixed box is the
        // bounds of the projected corners, computed here independently.
        assert_eq!(col(row, "status"), "inside", "{id}:{line}");
        let p = p2(&fixtures().join("training/calib").join(format!("{id}.txt")));
        let mut all = vec![0.0];
        all.extend(&t);
        let b = projected_bounds(&p, &all);
        for k in 0..4 {
            assert!(
                (b[k] - new[k]).abs() <= 0.005 + 1e-9,
                "{id}:{line}: {b:?} vs {new:?}"
            );
        }
    }
}

#[test]
fn quiet_prints_nothing_and_a_rerun_replaces_the_output() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("000002.txt"), "stale\n").unwrap();
    let args = ["fix-boxes", &s(&fixtures()), "--out", &s(&out), "--quiet"];
    let first = run(args);
    first.expect_code(0);
    assert!(first.stdout.is_empty(), "{}", first.stdout);
    let once = snapshot(&out);
    run(args).expect_code(0);
    assert_eq!(snapshot(&out), once, "a rerun writes the same bytes");
    assert_ne!(std::fs::read(out.join("000002.txt")).unwrap(), b"stale\n");
    assert_eq!(dir_names(&out).len(), 6);
}

#[test]
fn refuses_to_write_into_its_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    let before = snapshot(&root);
    let training = root.join("training");
    let variants = [
        training.join("label_2"),
        PathBuf::from(format!("{}/", s(&training.join("label_2")))),
        training.join("../training/label_2"),
        training.join("calib"),
        training.join("image_2"),
    ];
    for out in variants {
        let r = run(["fix-boxes", &s(&root), "--out", &s(&out)]);
        r.expect_code(2);
        assert!(
            r.stderr.contains("never writes into its inputs"),
            "{}",
            r.stderr
        );
    }
    for report in [
        training.join("label_2/000000.txt"),
        training.join("label_2/report.csv"),
        training.join("calib/report.csv"),
    ] {
        let out = tmp.path().join("out");
        let r = run([
            "fix-boxes",
            &s(&root),
            "--out",
            &s(&out),
            "--report",
            &s(&report),
        ]);
        r.expect_code(2);
        assert!(r.stderr.contains("--report"), "{}", r.stderr);
    }
    assert_eq!(snapshot(&root), before, "input changed");
}

#[test]
fn a_broken_frame_is_reported_and_the_others_are_written() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    let bad_label = label_path(&root, "000003");
    let text = std::fs::read_to_string(&bad_label).unwrap();
    std::fs::write(&bad_label, text.replacen(" 1.57 ", " abc ", 1)).unwrap();
    std::fs::write(
        root.join("training/calib/000005.txt"),
        "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n",
    )
    .unwrap();
    let before = snapshot(&root);
    let out = tmp.path().join("out");
    let report = tmp.path().join("r.csv");
    let r = run([
        "fix-boxes",
        &s(&root),
        "--out",
        &s(&out),
        "--report",
        &s(&report),
    ]);
    r.expect_code(1);
    assert_eq!(snapshot(&root), before);
    assert!(
        r.stderr
            .contains("label_2/000003.txt:1: error[number]: field h: 'abc' is not a number"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr
            .contains("calib/000005.txt: error[calib_key]: field P2: required key P2 is missing"),
        "{}",
        r.stderr
    );
    assert!(r.stdout.contains("wrote 4 of 6 frames"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains("2 frames failed (see above): 2 of them copied unchanged, 0 not written"),
        "{}",
        r.stdout
    );
    // The drop-in folder holds every frame: the two that could not be
    // fixed as they are.
    assert_eq!(
        dir_names(&out),
        [
            "000000.txt",
            "000001.txt",
            "000002.txt",
            "000003.txt",
            "000004.txt",
            "000005.txt"
        ]
    );
    for id in ["000003", "000005"] {
        assert_eq!(
            std::fs::read(out.join(format!("{id}.txt"))).unwrap(),
            std::fs::read(label_path(&root, id)).unwrap(),
            "{id}"
        );
    }
    let frames: Vec<String> = read_report(&report)
        .iter()
        .map(|row| col(row, "frame").to_owned())
        .collect();
    assert!(
        !frames.iter().any(|f| f == "000003" || f == "000005"),
        "{frames:?}"
    );
    assert_eq!(frames.len(), 1 + 3 + 2 + 2);
    // --quiet still says that frames failed.
    let q = run(["fix-boxes", &s(&root), "--out", &s(&out), "--quiet"]);
    q.expect_code(1);
    assert!(q.stderr.contains("2 of 6 frames failed"), "{}", q.stderr);
}

/// A frame listed twice in a split is written by two threads at once; they
/// once shared a temp file and one rename failed. The race is timing
/// dependent: 500 copies made it fail about 5 runs in 6 before the fix.
#[test]
fn a_frame_listed_many_times_is_written_without_races() {
    let tmp = tempfile::tempdir().unwrap();
    let split = tmp.path().join("many.txt");
    std::fs::write(&split, "000001\n".repeat(500) + "000004\n").unwrap();
    let out = tmp.path().join("out");
    let r = run([
        "fix-boxes",
        &s(&fixtures()),
        "--out",
        &s(&out),
        "--split",
        &s(&split),
        "-q",
    ]);
    r.expect_code(0);
    assert_eq!(
        dir_names(&out),
        ["000001.txt", "000004.txt"],
        "temp files left behind?"
    );
}

#[test]
fn objects_that_cannot_be_fixed_are_kept_and_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    // 000003: its Car, plus one far right of the view, and two lines with
    // an error of validate (wholly behind the camera, no size), which no
    // command uses: kept as they are, reported, exit 1.
    let path = label_path(&root, "000003");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text += "Car 0.00 0 0.77 387.63 181.54 423.81 203.12 1.67 1.87 3.69 60.00 2.39 58.49 1.57\n";
    text += "Van 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 -58.49 1.57\n";
    text += "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 0.00 1.87 3.69 -16.53 2.39 58.49 1.57\n";
    std::fs::write(&path, &text).unwrap();
    let out = tmp.path().join("out");
    let report = tmp.path().join("r.csv");
    let r = run([
        "fix-boxes",
        &s(&root),
        "--out",
        &s(&out),
        "--report",
        &s(&report),
    ]);
    r.expect_code(1);
    for (line, check) in [(5, "error[depth]: field z"), (6, "error[range]: field h")] {
        let want = format!("000003.txt:{line}: {check}");
        assert!(
            r.stderr.contains(&want) && r.stderr.contains("kept_invalid_label"),
            "stderr lacks {want:?}:\n{}",
            r.stderr
        );
    }
    let rows = read_report(&report);
    let status: Vec<(&str, &str)> = rows
        .iter()
        .filter(|row| col(row, "frame") == "000003")
        .map(|row| (col(row, "line"), col(row, "status")))
        .collect();
    assert_eq!(
        status,
        [
            ("1", "inside"),
            ("4", "kept_outside_image"),
            ("5", "kept_invalid_label"),
            ("6", "kept_invalid_label"),
        ]
    );
    for row in rows
        .iter()
        .filter(|row| col(row, "status").starts_with("kept"))
    {
        assert_eq!(col(row, "iou"), "", "a kept box has no IoU");
    }
    let output = std::fs::read(out.join("000003.txt")).unwrap();
    let (a, b) = (
        common::lines_with_ends(text.as_bytes()),
        common::lines_with_ends(&output),
    );
    for n in 3..6 {
        assert_eq!(a[n], b[n], "kept line {} must be unchanged", n + 1);
    }
    for kept in ["kept_outside_image | 1", "kept_invalid_label | 2"] {
        assert!(
            r.stdout.contains(kept),
            "summary lacks {kept:?}:\n{}",
            r.stdout
        );
    }
}

#[test]
fn clip_modes_differ_only_where_the_box_leaves_the_image() {
    let tmp = tempfile::tempdir().unwrap();
    let root = six_frames(tmp.path());
    // A car close by on the left, its projection crossing the left edge.
    let path = label_path(&root, "000003");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text += "Car 0.50 0 2.10 0.00 160.00 180.00 300.00 1.50 1.70 4.20 -6.50 1.70 7.00 1.57\n";
    std::fs::write(&path, &text).unwrap();
    let mut boxes = Vec::new();
    for mode in ["hull", "clamp", "none"] {
        let out = tmp.path().join(mode);
        let report = tmp.path().join(format!("{mode}.csv"));
        run([
            "fix-boxes",
            &s(&root),
            "--out",
            &s(&out),
            "--report",
            &s(&report),
            "--clip",
            mode,
        ])
        .expect_code(0);
        let rows = read_report(&report);
        let get = |row: &csv::StringRecord| {
            [
                num(row, "new_x1"),
                num(row, "new_y1"),
                num(row, "new_x2"),
                num(row, "new_y2"),
            ]
        };
        let edge = rows
            .iter()
            .find(|row| col(row, "frame") == "000003" && col(row, "line") == "4")
            .unwrap();
        assert_eq!(col(edge, "status"), "clipped_to_image", "{mode}");
        let inside: Vec<[f64; 4]> = rows
            .iter()
            .filter(|row| col(row, "status") == "inside")
            .map(get)
            .collect();
        let input = std::fs::read(&path).unwrap();
        let output = std::fs::read(out.join("000003.txt")).unwrap();
        assert_only_boxes_changed(&input, &output, mode);
        boxes.push((get(edge), inside));
    }
    let (hull, clamp, none) = (&boxes[0], &boxes[1], &boxes[2]);
    // Boxes inside the image are the same whatever the mode.
    assert_eq!(hull.1, clamp.1);
    assert_eq!(hull.1, none.1);
    // The crossing box: unclipped it starts left of the image; clamped it
    // starts at 0; the clipped outline is never larger than the clamp.
    assert!(none.0[0] < 0.0, "{:?}", none.0);
    assert_eq!(clamp.0[0], 0.0);
    assert!(hull.0[0] >= 0.0);
    for k in 0..2 {
        assert!(hull.0[k] >= clamp.0[k] - 1e-9 && hull.0[k + 2] <= clamp.0[k + 2] + 1e-9);
    }
    assert_eq!(none.0[2], clamp.0[2], "the right edge is inside the image");
}
