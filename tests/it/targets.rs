//! `kitti-prep targets` on the fixture frames: files, shapes and values,
//! read back here and, when numpy is available, by real numpy.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::shared_kitti;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kitti-prep"))
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Header dict and data of a `.npy` file.
fn read_npy(path: &Path) -> (String, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = String::from_utf8(bytes[10..10 + len].to_vec()).unwrap();
    assert_eq!(
        (10 + len) % 64,
        0,
        "data of {} is not 64-byte aligned",
        path.display()
    );
    (header, bytes[10 + len..].to_vec())
}

fn run_targets(out: &Path, extra: &[&str]) -> std::process::Output {
    let out = bin()
        .arg("targets")
        .arg(repo().join("fixtures/kitti"))
        .args(["--split", "trainval", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn fixture_targets_have_the_documented_arrays_and_values() {
    let dir = tempfile::tempdir().unwrap();
    run_targets(dir.path(), &["--maps"]);
    let split = dir.path().join("trainval");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(split.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["frames"].as_array().unwrap().len(), 6);
    assert_eq!(manifest["output_size"], serde_json::json!([320, 96]));
    for rec in manifest["arrays"].as_array().unwrap() {
        let (header, data) = read_npy(&split.join(rec["file"].as_str().unwrap()));
        let shape: Vec<u64> = rec["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let size: u64 = shape.iter().product();
        let elem = match rec["dtype"].as_str().unwrap() {
            "float32" => 4,
            "int64" => 8,
            "int16" => 2,
            "uint8" => 1,
            other => panic!("dtype {other}"),
        };
        assert_eq!(data.len() as u64, size * elem, "{}", rec["name"]);
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        assert!(header.contains(&dims.join(", ")), "{header} vs {dims:?}");
    }
    // objects.parquet is there, a Parquet file (magic bytes at both ends).
    let parquet = std::fs::read(split.join("objects.parquet")).unwrap();
    assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
    // The heatmap peaks at 1 on each kept object's cell (objects.csv).
    let (_, heat) = read_npy(&split.join("heatmap.npy"));
    let heat: Vec<f32> = heat
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut rdr = csv::Reader::from_path(split.join("objects.csv")).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let mut kept = 0;
    let mut rows = 0;
    for rec in rdr.records() {
        let rec = rec.unwrap();
        rows += 1;
        if rec[col("slot")].parse::<i64>().unwrap() < 0 {
            assert!(!rec[col("skip_reason")].is_empty());
            continue;
        }
        kept += 1;
        let (f, c) = (
            rec[col("frame_index")].parse::<usize>().unwrap(),
            rec[col("class_id")].parse::<usize>().unwrap(),
        );
        let (x, y) = (
            rec[col("cell_col")].parse::<usize>().unwrap(),
            rec[col("cell_row")].parse::<usize>().unwrap(),
        );
        assert_eq!(heat[((f * 3 + c) * 96 + y) * 320 + x], 1.0);
    }
    // One row per non-blank label line of the six frames.
    let lines: usize = (0..6)
        .map(|i| {
            let text = std::fs::read_to_string(
                repo().join(format!("fixtures/kitti/training/label_2/00000{i}.txt")),
            )
            .unwrap();
            text.lines().filter(|l| !l.trim().is_empty()).count()
        })
        .sum();
    assert_eq!(rows, lines);
    assert!(kept >= 5, "kept {kept}");
}

#[test]
fn a_broken_frame_is_reported_and_the_others_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("kitti");
    for sub in ["label_2", "calib"] {
        std::fs::create_dir_all(root.join("training").join(sub)).unwrap();
        for id in ["000000", "000001"] {
            std::fs::copy(
                repo().join(format!("fixtures/kitti/training/{sub}/{id}.txt")),
                root.join(format!("training/{sub}/{id}.txt")),
            )
            .unwrap();
        }
    }
    std::fs::write(root.join("training/calib/000001.txt"), "P2: 1 2 3\n").unwrap();
    std::fs::write(dir.path().join("ids.txt"), "000000\n000001\n").unwrap();
    let out = bin()
        .arg("targets")
        .arg(&root)
        .arg("--split")
        .arg(dir.path().join("ids.txt"))
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("000001.txt:1") && stderr.contains("P2"),
        "{stderr}"
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out/ids/manifest.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["frames"], serde_json::json!(["000000"]));
    assert_eq!(manifest["failed_frames"][0]["frame"], "000001");
}

#[test]
fn bad_options_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        vec!["--resolution", "1281x384"],
        vec!["--classes", "Car,Bus"],
        vec!["--depth-range", "65,2"],
        vec!["--merge-classes", "--classes", "Pedestrian"],
    ] {
        let out = bin()
            .arg("targets")
            .arg(repo().join("fixtures/kitti"))
            .args(["--split", "trainval", "--out"])
            .arg(dir.path())
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// Real numpy reads the files (the check script is tests/python/check_targets.py).
/// CI sets KITTI_PREP_PYTHON to a virtualenv with numpy and
/// KITTI_PREP_REQUIRE_NUMPY=1 so that this test cannot silently skip there.
#[test]
fn numpy_reads_the_targets() {
    let python = std::env::var("KITTI_PREP_PYTHON").unwrap_or_else(|_| "python3".into());
    let has_numpy = Command::new(&python)
        .args(["-c", "import numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !has_numpy {
        assert!(
            std::env::var_os("KITTI_PREP_REQUIRE_NUMPY").is_none(),
            "{python} has no numpy"
        );
        eprintln!("skipping: {python} has no numpy (set KITTI_PREP_PYTHON)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    run_targets(dir.path(), &["--maps"]);
    let out = Command::new(&python)
        .arg(repo().join("tests/python/check_targets.py"))
        .arg(dir.path().join("trainval"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "numpy check failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
}

/// On the full shared train split the default targets keep exactly the
/// objects MonoDLE's own dataset code keeps (shared/docs/conventions.md,
/// section 6: 2113 Pedestrian, 11011 Car, 597 Cyclist; 3571 skipped for
/// unknown difficulty, 6 for z > 65; four pairs share a heatmap cell).
#[test]
fn shared_train_split_matches_monodle_kept_objects() {
    let Some(root) = shared_kitti("the targets of the shared train split") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = bin()
        .arg("targets")
        .arg(&root)
        .args(["--split", "train", "--out"])
        .arg(dir.path())
        .arg("--image-sizes")
        .arg(root.join("image_sizes_derived.tsv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut rdr = csv::Reader::from_path(dir.path().join("train/objects.csv")).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let mut kept = std::collections::BTreeMap::new();
    let mut skipped = std::collections::BTreeMap::new();
    let mut cells = std::collections::HashMap::new();
    for rec in rdr.records() {
        let rec = rec.unwrap();
        if rec[col("slot")] == *"-1" {
            *skipped
                .entry(rec[col("skip_reason")].to_string())
                .or_insert(0) += 1;
        } else {
            *kept.entry(rec[col("class")].to_string()).or_insert(0) += 1;
            let key = (
                rec[col("frame")].to_string(),
                rec[col("class_id")].to_string(),
                rec[col("index")].to_string(),
            );
            *cells.entry(key).or_insert(0) += 1;
        }
    }
    let k = |c: &str| kept.get(c).copied().unwrap_or(0);
    assert_eq!(
        (k("Pedestrian"), k("Car"), k("Cyclist")),
        (2113, 11011, 597)
    );
    assert_eq!(skipped.get("unknown_difficulty"), Some(&3571));
    assert_eq!(skipped.get("depth_range"), Some(&6));
    assert_eq!(skipped.get("max_objects"), None);
    let mut shared: Vec<String> = cells
        .into_iter()
        .filter(|(_, n)| *n > 1)
        .map(|(k, _)| k.0)
        .collect();
    shared.sort();
    assert_eq!(shared, ["000462", "004229", "006467", "006627"]);
}

/// The f32 values of a `.npy` file.
fn read_f32(path: &Path) -> Vec<f32> {
    let (_, data) = read_npy(path);
    data.chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn read_i64(path: &Path) -> Vec<i64> {
    let (_, data) = read_npy(path);
    data.chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

/// `--augment 4`: four samples per frame with their parameters, and the
/// geometric convention's files decode back to the (mirrored) 3D centres:
/// cell + offset_3d through the sample's affine and calib at its depth.
#[test]
fn augmented_samples_carry_their_parameters_and_decode_to_mirrored_centres() {
    let dir = tempfile::tempdir().unwrap();
    run_targets(dir.path(), &["--augment", "4", "--seed", "3"]);
    let split = dir.path().join("trainval");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(split.join("manifest.json")).unwrap()).unwrap();
    let frames = manifest["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 24);
    assert_eq!(frames[4], "000001");
    let aug = &manifest["augment"];
    assert_eq!(aug["copies"], 4);
    assert_eq!(aug["depth_convention"], "geometric");
    let params = read_f32(&split.join("augment.npy"));
    let samples = aug["samples"].as_array().unwrap();
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(s["copy"], (i % 4) as u64);
        assert_eq!(params[i * 4], s["flip"].as_bool().unwrap() as u8 as f32);
        assert_eq!(params[i * 4 + 1], s["scale"].as_f64().unwrap() as f32);
    }
    assert!(samples.iter().any(|s| s["flip"] == true));
    assert!(samples.iter().any(|s| s["scale"] != 1.0));
    let (calib, affine) = (
        read_f32(&split.join("calib.npy")),
        read_f32(&split.join("affine.npy")),
    );
    let (indices, depth, off3) = (
        read_i64(&split.join("indices.npy")),
        read_f32(&split.join("depth.npy")),
        read_f32(&split.join("offset_3d.npy")),
    );
    let mut rows = csv::Reader::from_path(split.join("objects.csv")).unwrap();
    let headers = rows.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let mut decoded = 0;
    for row in rows.records() {
        let row = row.unwrap();
        let Ok(slot) = row[col("slot")].parse::<usize>() else {
            continue;
        };
        let i: usize = row[col("frame_index")].parse().unwrap();
        let field = |name: &str| row[col(name)].parse::<f64>().unwrap();
        let flip = params[i * 4] == 1.0;
        let k = i * 50 + slot;
        let (cx, cy) = (
            (indices[k] % 320) as f64 + off3[k * 2] as f64,
            (indices[k] / 320) as f64 + off3[k * 2 + 1] as f64,
        );
        // Input pixel -> pixel of calib's image (affine [[s, 0, tx], [0, s, ty]]).
        let a = &affine[i * 6..i * 6 + 6];
        let (s, tx, ty) = (a[0] as f64, a[2] as f64, a[5] as f64);
        assert!(s > 0.0, "the geometric convention's affine never mirrors");
        let (u, v) = ((cx * 4.0 - tx) / s, (cy * 4.0 - ty) / s);
        let p: Vec<f64> = calib[i * 12..i * 12 + 12]
            .iter()
            .map(|v| *v as f64)
            .collect();
        let z = depth[k] as f64;
        // Back-project: u (z + p23) = fu x + cu z + p03, v likewise.
        let x = (u * (z + p[11]) - p[2] * z - p[3]) / p[0];
        let y = (v * (z + p[11]) - p[6] * z - p[7]) / p[5];
        let want_x = if flip { -field("x") } else { field("x") };
        let want_y = field("y") - field("h") / 2.0;
        assert!((z - field("z")).abs() < 1e-4, "row {i}: depth {z}");
        assert!(
            (x - want_x).abs() < 2e-3,
            "sample {i} (flip {flip}): x {x} vs {want_x}"
        );
        assert!((y - want_y).abs() < 2e-3, "sample {i}: y {y} vs {want_y}");
        decoded += 1;
    }
    assert!(decoded >= 15, "{decoded}");
    // Under monodle: depth times the scale, mask_3d off on crops.
    let dir = tempfile::tempdir().unwrap();
    run_targets(
        dir.path(),
        &[
            "--augment",
            "4",
            "--seed",
            "3",
            "--depth-convention",
            "monodle",
        ],
    );
    let split_m = dir.path().join("trainval");
    let depth_m = read_f32(&split_m.join("depth.npy"));
    let (_, mask_3d) = read_npy(&split_m.join("mask_3d.npy"));
    let (_, mask) = read_npy(&split_m.join("mask.npy"));
    for (i, s) in samples.iter().enumerate() {
        let scale = s["scale"].as_f64().unwrap();
        let crop = scale != 1.0 || s["shift"] != serde_json::json!([0.0, 0.0]);
        for slot in 0..50 {
            let k = i * 50 + slot;
            if mask[k] == 1 {
                assert_eq!(mask_3d[k], !crop as u8);
                assert!((depth_m[k] as f64 - depth[k] as f64 * scale).abs() < 1e-4);
            }
        }
    }
}

/// A plain run has no trace of the augmentation (its files are those of
/// before the augmentation existed).
#[test]
fn a_plain_run_writes_no_augmentation_arrays_or_keys() {
    let dir = tempfile::tempdir().unwrap();
    run_targets(dir.path(), &[]);
    let split = dir.path().join("trainval");
    let text = std::fs::read_to_string(split.join("manifest.json")).unwrap();
    assert!(!text.contains("augment"), "{text}");
    assert!(!split.join("augment.npy").exists() && !split.join("mask_3d.npy").exists());
}
