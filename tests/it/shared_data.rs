//! The full shared KITTI training set (`../shared/kitti`, all 7481
//! frames): `validate` passes and `fix-boxes` rewrites every frame touching
//! only box tokens. Skipped, with a note, where the data is absent (failed
//! instead with `KITTI_PREP_REQUIRE_SHARED=1`, as in CI).

use crate::common::{assert_only_boxes_changed, dir_names, run, shared_kitti};

fn label_ids(root: &std::path::Path) -> Vec<String> {
    dir_names(&root.join("training/label_2"))
        .into_iter()
        .filter_map(|n| n.strip_suffix(".txt").map(str::to_owned))
        .collect()
}

#[test]
fn validate_passes_on_all_shared_frames() {
    let Some(root) = shared_kitti("validate on the full data") else {
        return;
    };
    let sizes = root.join("image_sizes_derived.tsv");
    let (root_s, sizes_s) = (root.display().to_string(), sizes.display().to_string());
    let t = run(["validate", &root_s, "--image-sizes", &sizes_s]);
    t.expect_code(0);
    assert!(
        t.stdout.contains("| check | errors | warnings |"),
        "{}",
        t.stdout
    );
    assert!(t.stdout.contains("PASSED: 0 errors"), "{}", t.stdout);

    let j = run([
        "validate",
        &root_s,
        "--image-sizes",
        &sizes_s,
        "--format",
        "json",
    ]);
    j.expect_code(0);
    let r = j.json();
    let ids = label_ids(&root);
    let objects: usize = ids
        .iter()
        .map(|id| {
            let text =
                std::fs::read_to_string(root.join("training/label_2").join(format!("{id}.txt")))
                    .unwrap();
            text.lines().filter(|l| !l.trim().is_empty()).count()
        })
        .sum();
    assert_eq!(r["frames"].as_u64(), Some(ids.len() as u64));
    assert_eq!(r["objects"].as_u64(), Some(objects as u64));
    assert_eq!(r["totals"]["errors"], 0);
    // Every frame's size came from a PNG or the table, none defaulted.
    let png = dir_names(&root.join("training/image_2")).len() as u64;
    assert_eq!(r["image_sizes"]["png"].as_u64(), Some(png));
    assert_eq!(
        r["image_sizes"]["table"].as_u64(),
        Some(ids.len() as u64 - png)
    );
    assert!(r["image_sizes"].get("default").is_none());
}

#[test]
fn fix_boxes_rewrites_all_shared_frames_touching_only_boxes() {
    let Some(root) = shared_kitti("fix-boxes on the full data") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("label_2");
    let sizes = root.join("image_sizes_derived.tsv");
    let r = run([
        "fix-boxes",
        &root.display().to_string(),
        "--out",
        &out.display().to_string(),
        "--image-sizes",
        &sizes.display().to_string(),
    ]);
    r.expect_code(0);
    let ids = label_ids(&root);
    assert!(
        r.stdout
            .contains(&format!("wrote {0} of {0} frames", ids.len())),
        "{}",
        r.stdout
    );
    let expected: Vec<String> = ids.iter().map(|id| format!("{id}.txt")).collect();
    assert_eq!(
        dir_names(&out),
        expected,
        "one file per frame, nothing else"
    );
    let mut changed = 0;
    for id in &ids {
        let name = format!("{id}.txt");
        let input = std::fs::read(root.join("training/label_2").join(&name)).unwrap();
        let output = std::fs::read(out.join(&name)).unwrap();
        changed += assert_only_boxes_changed(&input, &output, &name);
    }
    assert!(changed > 0);
}
