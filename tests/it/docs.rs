//! docs/cli.md is generated from the clap definitions; this test fails when
//! it is out of date (rewrite it with KITTI_PREP_UPDATE_DOCS=1).

#[test]
fn cli_reference_is_up_to_date() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cli.md");
    let expected = kitti_prep::cli::markdown_reference();
    if std::env::var_os("KITTI_PREP_UPDATE_DOCS").is_some() {
        std::fs::write(&path, &expected).unwrap();
    }
    let actual = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        actual == expected,
        "docs/cli.md is out of date: run `KITTI_PREP_UPDATE_DOCS=1 cargo test --test it docs`"
    );
}
