//! docs/trainer-cli.md is generated from the trainer's clap definitions;
//! this test fails when it is out of date (rewrite it with
//! KITTI_PREP_UPDATE_DOCS=1).

#[test]
fn trainer_cli_reference_is_up_to_date() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/trainer-cli.md");
    let expected = kitti_train::markdown_reference();
    if std::env::var_os("KITTI_PREP_UPDATE_DOCS").is_some() {
        std::fs::write(&path, &expected).unwrap();
    }
    let actual = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        actual == expected,
        "docs/trainer-cli.md is out of date: run \
         `KITTI_PREP_UPDATE_DOCS=1 cargo test -p kitti-train --test it docs`"
    );
}

/// The reference is the binary's own help: the same text `kitti-train
/// fit --help` prints at 100 columns.
#[test]
fn trainer_cli_reference_is_the_binarys_help() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kitti-train"))
        .args(["fit", "--help"])
        .env("COLUMNS", "100")
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(help.contains("--targets"), "{help}");
    let reference = kitti_train::markdown_reference();
    let section = reference
        .split("\n## kitti-train fit\n\n```text\n")
        .nth(1)
        .and_then(|s| s.split("```\n").next())
        .expect("a kitti-train fit section");
    assert_eq!(section, help);
}
