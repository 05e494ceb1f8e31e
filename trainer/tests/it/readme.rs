//! The README's "End to end on the fixture data" recipe, run as written:
//! its shell lines are read out of README.md (so the two cannot drift),
//! the build and PATH lines replaced by this build's binaries and `W` by a
//! temporary folder, and the final `kitti-prep eval` must print Car 2D
//! AP|R40 100, as the README says.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The lines of the README's recipe block (continuations joined).
fn recipe() -> Vec<String> {
    let text = std::fs::read_to_string(repo_root().join("README.md")).unwrap();
    let section = text
        .split("## End to end on the fixture data")
        .nth(1)
        .expect("the README has the end-to-end section");
    let block = section
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .expect("a sh block in the section");
    block
        .replace("\\\n", " ")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect()
}

#[test]
fn the_readme_end_to_end_recipe_gives_car_2d_ap_100() {
    let lines = recipe();
    assert!(lines[0].starts_with("cargo build"), "{lines:?}");
    assert!(lines[1].starts_with("export PATH="), "{lines:?}");
    assert!(lines[2].starts_with("W="), "{lines:?}");
    let train = PathBuf::from(env!("CARGO_BIN_EXE_kitti-train"));
    let bin_dir = train.parent().unwrap().to_path_buf();
    assert!(
        bin_dir.join("kitti-prep").is_file(),
        "{} is missing: build the workspace (cargo test --workspace builds it)",
        bin_dir.join("kitti-prep").display()
    );
    let tmp = tempfile::tempdir().unwrap();
    let mut script = String::from("set -e\n");
    script.push_str(&format!("W='{}'\n", tmp.path().join("e2e").display()));
    for line in &lines[3..] {
        script.push_str(line);
        script.push('\n');
    }
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("sh")
        .arg("-c")
        .arg(&script)
        .current_dir(repo_root())
        .env("PATH", path)
        .output()
        .expect("sh runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{script}\n--- stdout\n{stdout}\n--- stderr\n{stderr}"
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("car_detection ") && l.contains("AP|R40:"))
        .unwrap_or_else(|| panic!("no Car 2D AP|R40 line:\n{stdout}"));
    let values: Vec<&str> = line.split(':').nth(1).unwrap().split_whitespace().collect();
    assert_eq!(values, ["100.0000"; 3], "{line}\n{stdout}");
}
