//! kitti-train's output formats against docs/formats.md, "Format
//! versions" (its `kitti-train:` sections): one short `fit` on the fixture
//! frames, plainly and with `--val-split`, then `predict --depth-at-gt`; the
//! metadata keys of each checkpoint, the keys of the model configuration
//! and the columns of `log.csv` and of the depth table must be the
//! documented ones, pinned for their
//! version and named in CHANGELOG.md (the checks of the root package's
//! `tests/it/formats.rs`, from the same file).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use kitti_prep::outcome::Outcome;

#[path = "../../../tests/it/format_doc.rs"]
mod format_doc;

use format_doc::{disagreements, json_keys, observe, read_sections};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The metadata of a safetensors file, by key.
fn metadata(path: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    meta.metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect()
}

fn csv_header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect()
}

#[test]
fn checkpoints_and_the_log_have_their_documented_version_and_keys() {
    let root = repo_root();
    let fixtures = root.join("fixtures/kitti");
    let tmp = tempfile::tempdir().unwrap();
    let targets = tmp.path().join("targets");
    let mut job = kitti_prep::targets::settings::TargetsJob::new(&fixtures, "trainval", &targets);
    job.settings.resolution = (320, 96);
    assert_eq!(
        kitti_prep::targets::build::write_targets(&job).unwrap(),
        Outcome::Success
    );

    // Two epochs of one step each, a checkpoint after each; the second
    // run validates after each epoch.
    let fit = |out: &Path, extra: &[&str]| {
        let status = Command::new(env!("CARGO_BIN_EXE_kitti-train"))
            .arg("fit")
            .arg("--targets")
            .arg(targets.join("trainval"))
            .arg("--images")
            .arg(&fixtures)
            .arg("--out")
            .arg(out)
            .args(["--epochs", "2", "--batch", "6", "--width", "2"])
            .args(["--no-augment", "--save-every", "1"])
            .args(extra)
            .output()
            .expect("kitti-train starts");
        assert!(
            status.status.success(),
            "kitti-train fit {extra:?}: {}",
            String::from_utf8_lossy(&status.stderr)
        );
    };
    let plain = tmp.path().join("plain");
    let validated = tmp.path().join("validated");
    fit(&plain, &[]);
    fit(
        &validated,
        &["--val-split", "trainval", "--eval-every", "1"],
    );
    let depths = tmp.path().join("depths.csv");
    let predict = Command::new(env!("CARGO_BIN_EXE_kitti-train"))
        .arg("predict")
        .arg("--ckpt")
        .arg(plain.join("model.safetensors"))
        .arg("--root")
        .arg(&fixtures)
        .args(["--split", "trainval", "--out"])
        .arg(tmp.path().join("pred"))
        .arg("--depth-at-gt")
        .arg(&depths)
        .output()
        .expect("kitti-train starts");
    assert!(
        predict.status.success(),
        "kitti-train predict: {}",
        String::from_utf8_lossy(&predict.stderr)
    );

    let keys = |path: &Path| -> Option<Vec<String>> {
        path.is_file()
            .then(|| metadata(path).into_keys().collect::<Vec<_>>())
    };
    let model = metadata(&plain.join("model.safetensors"));
    let version = model.get("kitti-train/format").cloned();
    let v = version.as_deref();
    let mut obs = BTreeMap::new();
    for (title, file) in [
        (
            "kitti-train: `model.safetensors` metadata",
            "model.safetensors",
        ),
        (
            "kitti-train: `checkpoints/epoch_NNNN.safetensors` metadata",
            "checkpoints/epoch_0002.safetensors",
        ),
        (
            "kitti-train: `best.safetensors` metadata",
            "best.safetensors",
        ),
    ] {
        obs.insert(
            title.to_string(),
            observe(
                v,
                &[
                    ("", keys(&plain.join(file))),
                    ("--val-split", keys(&validated.join(file))),
                ],
            ),
        );
        if let Some(meta) = keys(&validated.join(file)) {
            let m = metadata(&validated.join(file));
            assert!(meta.contains(&"kitti-train/format".to_string()), "{file}");
            assert_eq!(m.get("kitti-train/format"), version.as_ref(), "{file}");
        }
    }
    let config: serde_json::Value =
        serde_json::from_str(&model["kitti-train/config"]).expect("the config is JSON");
    obs.insert(
        "kitti-train: `kitti-train/config` metadata".to_string(),
        observe(v, &[("", json_keys(&config))]),
    );
    obs.insert(
        "kitti-train: `log.csv`".to_string(),
        observe(
            None,
            &[
                ("", Some(csv_header(&plain.join("log.csv")))),
                ("--val-split", Some(csv_header(&validated.join("log.csv")))),
            ],
        ),
    );

    obs.insert(
        "kitti-train: `predict --depth-at-gt`".to_string(),
        observe(None, &[("", Some(csv_header(&depths)))]),
    );

    let sections: Vec<_> = read_sections(&root.join("docs/formats.md"))
        .into_iter()
        .filter(|s| s.title.starts_with("kitti-train:"))
        .collect();
    let changelog = std::fs::read_to_string(root.join("CHANGELOG.md")).unwrap();
    let problems = disagreements(&sections, &obs, &changelog);
    assert!(
        problems.is_empty(),
        "kitti-train's output formats disagree with docs/formats.md, \"Format versions\":\n{}",
        problems.join("\n")
    );
}
