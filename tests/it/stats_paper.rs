//! Table 3 of `kitti-prep stats` against the seed paper's supplementary
//! table "Depth values on the training set (in meter)"
//! (shared/seeds/000_d9b02bbb308016fd.txt, label `tb: analysis_loc_error`):
//! cars of KITTI train+val with the same 2D box height h and the same 3D
//! height H. Runs on ../shared/kitti (skipped when it is absent, unless
//! `KITTI_PREP_REQUIRE_SHARED=1`).

use std::process::Command;

use serde_json::Value;

use crate::common::shared_kitti;

/// (max, min, diff.) of one cell of the paper's table, in metres.
type Cell = (f64, f64, f64);

/// The paper's table, transcribed: for h = 30 and 35 px, the (max, min,
/// diff.) depth of the "avg." column and of H = 1.49, 1.50, 1.51, 1.52 m.
const PAPER: [(i64, [Cell; 5]); 2] = [
    (
        30,
        [
            (39.51, 37.69, 1.82),
            (40.23, 36.53, 3.70),
            (40.39, 36.53, 3.86),
            (42.23, 37.21, 5.02),
            (39.47, 37.25, 2.22),
        ],
    ),
    (
        35,
        [
            (34.04, 32.99, 1.05),
            (34.68, 31.72, 2.96),
            (35.69, 31.77, 3.92),
            (34.12, 32.05, 2.07),
            (36.40, 31.75, 4.65),
        ],
    ),
];

fn run_cars(extra: &[&str]) -> Option<Value> {
    let root = shared_kitti("the paper's depth-spread table")?;
    let out = tempfile::tempdir().unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_kitti-prep"));
    cmd.arg("stats")
        .arg(&root)
        .args(["--split", "trainval", "--classes", "Car", "--image-sizes"])
        .arg(root.join("image_sizes_derived.tsv"));
    cmd.args([
        "--print-spread",
        "30,35",
        "--format",
        "json",
        "--no-plots",
        "--out",
    ])
    .arg(out.path())
    .args(extra);
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "stats failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some(serde_json::from_slice(&o.stdout).unwrap())
}

/// (max, min, diff) of the avg. cell and the four H cells of row `h`.
fn cells(doc: &Value, h: i64) -> Vec<Option<Cell>> {
    let layout = &doc["paper_spread"][0];
    assert_eq!(layout["class"], "Car");
    let row = layout["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["h_px"] == h)
        .unwrap();
    let cell = |c: &Value| {
        (!c.is_null()).then(|| {
            (
                c["max"].as_f64().unwrap(),
                c["min"].as_f64().unwrap(),
                c["diff"].as_f64().unwrap(),
            )
        })
    };
    std::iter::once(cell(&row["avg"]))
        .chain(row["by_H"].as_array().unwrap().iter().map(cell))
        .collect()
}

fn matches_paper(doc: &Value) -> bool {
    PAPER.iter().all(|(h, expected)| {
        cells(doc, *h).iter().zip(expected).all(|(got, want)| {
            got.is_some_and(|g| {
                (g.0 - want.0).abs() < 1e-9
                    && (g.1 - want.1).abs() < 1e-9
                    && (g.2 - want.2).abs() < 1e-9
            })
        })
    })
}

#[test]
fn default_h_reproduces_the_papers_table_exactly() {
    let Some(doc) = run_cars(&[]) else { return };
    // The avg. column is the group at the cars' mean H, 1.526 m -> 1.53 m.
    assert_eq!(doc["paper_spread"][0]["avg_H_m"], 1.53);
    assert_eq!(doc["h_definition"], "floor(y2 - y1) of the annotated box",);
    for (h, expected) in PAPER {
        let got = cells(&doc, h);
        for (k, (g, w)) in got.iter().zip(expected).enumerate() {
            let g = g.unwrap_or_else(|| panic!("h = {h}, column {k}: no such group"));
            assert!(
                (g.0 - w.0).abs() < 1e-9 && (g.1 - w.1).abs() < 1e-9 && (g.2 - w.2).abs() < 1e-9,
                "h = {h}, column {k}: got max/min/diff {g:?}, the paper has {w:?}"
            );
        }
    }
    // The same numbers are rows of the full table.
    let rows = doc["tables"]["spread_same_h_H"].as_array().unwrap();
    let row = rows
        .iter()
        .find(|r| r["h_px"] == 30 && r["H_m"] == 1.51)
        .unwrap();
    assert_eq!(row["depth_max"], 42.23);
    assert_eq!(row["depth_min"], 37.21);
    assert_eq!(row["depth_diff"], 5.02);
}

#[test]
fn rounded_heights_do_not_reproduce_it() {
    let Some(doc) = run_cars(&["--spread-rounding", "round"]) else {
        return;
    };
    assert!(!matches_paper(&doc));
}
