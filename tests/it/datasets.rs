//! The dataset profiles end to end: each built-in profile's fixture root
//! (fixtures/datasets, derived from KITTI frames the way each converter
//! writes them) through every command; KITTI frames written in each
//! profile's dialect at full precision and read back; a root read under
//! the wrong profile; profile files; the Rope3D demo frame against the
//! toolkit's own projection.

use std::path::{Path, PathBuf};

use kitti_prep::geometry::angles::alpha_from_ry;
use kitti_prep::geometry::ground::{parse_denorm, GroundPlane};
use kitti_prep::geometry::Box3d;
use kitti_prep::kitti::frame::load_frame;
use kitti_prep::kitti::profile::DatasetProfile;
use kitti_prep::kitti::{Dataset, ImageSizes, Label};

use crate::common::{fixtures, repo, run};

/// Each built-in profile but KITTI's, with its fixture root.
pub fn roots() -> Vec<(&'static str, PathBuf)> {
    let d = repo().join("fixtures/datasets");
    vec![
        ("nuscenes", d.join("nuscenes/mini_train")),
        ("waymo", d.join("waymo/validation")),
        ("kitti360", d.join("kitti360")),
        ("rope3d", d.join("rope3d")),
        ("dair-v2x", d.join("dair-v2x")),
    ]
}

#[test]
fn every_profile_validates_its_fixture_root_and_says_what_it_read_differently() {
    for (name, root) in roots() {
        let r = run(os(&[
            &"validate",
            &root,
            &"--dataset",
            &name,
            &"--format",
            &"json",
        ]));
        let report = r.json();
        assert_eq!(
            report["totals"]["errors"], 0,
            "{name}: {}\n{}",
            r.stdout, r.stderr
        );
        assert!(report["frames"].as_u64().unwrap() >= 3, "{name}");
        let notes: Vec<String> = report["notes"]
            .as_array()
            .map(|a| a.iter().map(|n| n.as_str().unwrap().to_string()).collect())
            .unwrap_or_default();
        let said = |what: &str| notes.iter().any(|n| n.contains(what));
        match name {
            "nuscenes" => assert!(said("alpha -10 (not annotated) read as"), "{notes:?}"),
            "waymo" => assert!(said("alpha -10"), "{notes:?}"),
            "rope3d" => {
                assert!(said("rows with a 2D box only"), "{notes:?}");
                assert!(said("wrapped"), "{notes:?}");
            }
            "dair-v2x" => assert!(said("wrapped"), "{notes:?}"),
            _ => assert!(notes.is_empty(), "{name}: {notes:?}"),
        }
    }
}

fn os(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<std::ffi::OsString> {
    args.iter().map(|a| a.as_ref().to_owned()).collect()
}

#[test]
fn every_command_runs_under_every_profile() {
    for (name, root) in roots() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path();
        let profile = DatasetProfile::resolve(name).unwrap();
        let ds = Dataset::open_as(&root, profile).unwrap();
        let ids = ds.frame_ids_on_disk();
        let split = t.join("split.txt");
        std::fs::write(&split, ids.join("\n") + "\n").unwrap();
        let d: &[&dyn AsRef<std::ffi::OsStr>] = &[&"--dataset", &name];
        let with = |args: &[&dyn AsRef<std::ffi::OsStr>]| {
            let mut v = os(args);
            v.extend(os(d));
            v
        };
        // targets, plain and augmented: every object of a class encoded or
        // skipped for a reason, no frame lost.
        let r = run(with(&[
            &"targets",
            &root,
            &"--split",
            &split,
            &"--out",
            &t.join("targets"),
        ]));
        r.expect_code(0);
        let manifest: serde_json::Value =
            serde_json::from_slice(&std::fs::read(t.join("targets/split/manifest.json")).unwrap())
                .unwrap();
        assert_eq!(
            manifest["frames"].as_array().unwrap().len(),
            ids.len(),
            "{name}"
        );
        assert_eq!(manifest["options"]["dataset"], name, "{name}");
        assert_eq!(
            manifest["classes"].as_array().unwrap().len(),
            profile.heatmap_classes.len()
        );
        let objects = std::fs::read_to_string(t.join("targets/split/objects.csv")).unwrap();
        if name == "waymo" {
            // DEVIANT's rule: the far cars of the fixture (60 lidar points,
            // at most 100) keep their heatmap peak, no regression slot.
            assert!(objects.contains("few_lidar_points"), "{objects}");
        } else {
            assert!(!objects.contains("few_lidar_points"), "{name}");
        }
        if name == "rope3d" {
            assert!(objects.contains("2d_only"), "{objects}");
        }
        run(with(&[
            &"targets",
            &root,
            &"--split",
            &split,
            &"--out",
            &t.join("augmented"),
            &"--augment",
            &"2",
        ]))
        .expect_code(0);
        run(with(&[&"fix-boxes", &root, &"--out", &t.join("fixed")])).expect_code(0);
        assert_eq!(
            std::fs::read_dir(t.join("fixed")).unwrap().count(),
            ids.len(),
            "{name}: fix-boxes writes every frame"
        );
        run(with(&[
            &"stats",
            &root,
            &"--out",
            &t.join("stats"),
            &"--no-plots",
        ]))
        .expect_code(0);
        let preds = t.join("preds");
        crate::common::labels_as_results(&ds.label_dir, &preds);
        let r = run(with(&[
            &"eval",
            &"--gt",
            &ds.label_dir,
            &"--pred",
            &preds,
            &"--format",
            &"json",
            &"--recall-points",
            &"exact",
        ]));
        r.expect_code(0);
        let doc = r.json();
        // A profile with more metrics than KITTI's (nuscenes) has one key
        // each.
        let report = if doc.get("kitti").is_some() {
            doc["kitti"].clone()
        } else {
            doc
        };
        // Labels as predictions find every evaluated object: 2D AP 100 at
        // the official IoU wherever the class has objects (exact recall
        // points: a handful of objects of equal score).
        let mut scored = 0;
        for e in &profile.evaluated {
            let c = &report[e.class.name()];
            if c.is_null() {
                continue;
            }
            let iou = format!("{}", e.ious[0]);
            let ap = &c["2d"][&iou]["ap40"];
            if let Some(h) = ap.get(2).and_then(|v| v.as_f64()) {
                assert!((h - 100.0).abs() < 1e-9, "{name} {}: {ap}", e.class);
                scored += 1;
            }
        }
        assert!(scored > 0, "{name}: no class scored: {report}");
        run(with(&[
            &"depth-eval",
            &"--gt",
            &ds.label_dir,
            &"--pred",
            &preds,
        ]))
        .expect_code(0);
        run(with(&[
            &"show",
            &root,
            &ids[0],
            &"--out",
            &t.join("show"),
            &"--pred",
            &preds,
        ]))
        .expect_code(0);
        assert!(t.join("show").read_dir().unwrap().count() > 0);
        run(with(&[&"check-aug", &root, &"--copies", &"3"])).expect_code(0);
        run(with(&[
            &"cache-images",
            &root,
            &"--split",
            &split,
            &"--out",
            &t.join("cache.bin"),
        ]))
        .expect_code(0);
    }
}

#[test]
fn a_root_under_the_wrong_profile_gets_one_message_naming_its_profile() {
    for (name, root) in roots() {
        let r = run(os(&[&"validate", &root]));
        assert_eq!(r.code, 2, "{name}: {}\n{}", r.stdout, r.stderr);
        let lines: Vec<&str> = r.stderr.lines().collect();
        assert_eq!(
            lines.len(),
            1,
            "{name}: one message, not one per line: {}",
            r.stderr
        );
        assert!(
            r.stderr.contains(&format!("--dataset {name}")),
            "{name}: {}",
            r.stderr
        );
        // The same for a command that does more than read.
        let tmp = tempfile::tempdir().unwrap();
        let r = run(os(&[&"stats", &root, &"--out", &tmp.path(), &"--no-plots"]));
        assert_eq!(r.code, 2, "{name}: {}", r.stderr);
        assert!(
            r.stderr.contains(&format!("--dataset {name}")),
            "{}",
            r.stderr
        );
    }
}

/// KITTI's labels of the fixture frames written in `profile`'s dialect at
/// full precision: its folders and extensions, class names, alpha mark,
/// wrapped angles, 16th field, dimension order and calibration form.
fn write_dialect(profile: &DatasetProfile, root: &Path, ids: &[&str]) {
    let src = fixtures().join("training");
    let l = &profile.layout;
    let dir = |d: &str| {
        let p = root.join(d);
        std::fs::create_dir_all(&p).unwrap();
        p
    };
    for id in ids {
        let text = std::fs::read_to_string(src.join(format!("label_2/{id}.txt"))).unwrap();
        let mut out = String::new();
        for line in text.lines() {
            let mut t: Vec<String> = line.split_whitespace().map(str::to_string).collect();
            if t[0] == "DontCare" {
                if profile.dont_care.is_none() {
                    continue;
                }
                out.push_str(&t.join(" "));
                out.push('\n');
                continue;
            }
            let class = kitti_prep::kitti::ObjectClass::from_name(&t[0]).unwrap();
            // The profile's name for the class, as its files write it.
            let Some(c) = profile.classes.iter().find(|c| c.class == class) else {
                continue;
            };
            t[0] = if profile.labels.ignore_case {
                c.class.name().to_lowercase()
            } else {
                c.class.name().to_string()
            };
            if profile.labels.truncation_states {
                assert_eq!(t[1], "0.00", "frames with untruncated objects only");
                t[1] = "0".into();
            }
            if let Some(mark) = profile.labels.alpha_unknown {
                t[3] = mark.to_string();
            }
            if profile.labels.wrap_angles {
                let ry: f64 = t[14].parse().unwrap();
                t[14] = (ry + 2.0 * std::f64::consts::PI).to_string();
            }
            if profile.labels.length_before_width {
                t.swap(9, 10);
            }
            match profile.labels.extra_field {
                kitti_prep::kitti::profile::ExtraField::LidarPoints => t.push("123".into()),
                kitti_prep::kitti::profile::ExtraField::Score => {}
            }
            out.push_str(&t.join(" "));
            out.push('\n');
        }
        std::fs::write(dir(&l.label_dir).join(format!("{id}.{}", l.text_ext)), out).unwrap();
        let calib = std::fs::read_to_string(src.join(format!("calib/{id}.txt"))).unwrap();
        let calib = match profile.calibration {
            kitti_prep::kitti::profile::CalibrationForm::P2Only => calib
                .lines()
                .filter(|l| l.starts_with("P2:"))
                .map(|l| format!("{l}\nExtra_key: 1 2 3\n"))
                .collect(),
            kitti_prep::kitti::profile::CalibrationForm::KittiObject => calib,
        };
        std::fs::write(
            dir(&l.calib_dir).join(format!("{id}.{}", l.text_ext)),
            calib,
        )
        .unwrap();
        if let Some(g) = &profile.ground_dir {
            std::fs::write(dir(g).join(format!("{id}.{}", l.text_ext)), "0 -1 0 1.65\n").unwrap();
        }
        // PNG data under the profile's extension (read by content).
        std::fs::copy(
            src.join(format!("image_2/{id}.png")),
            dir(&l.image_dir).join(format!("{id}.{}", l.image_ext)),
        )
        .unwrap();
    }
}

/// KITTI's reading of a label, with alpha as `rotation_y - atan2(x, z)`
/// where the profile recomputes it.
fn expected(l: &Label, profile: &DatasetProfile) -> (Box3d, f64) {
    let alpha = if profile.labels.alpha_unknown.is_some() {
        alpha_from_ry(l.ry, l.x, l.z)
    } else {
        l.alpha
    };
    (l.box3d(), alpha)
}

#[test]
fn kitti_frames_in_every_dialect_read_back_as_the_same_boxes_and_targets() {
    // Frames whose objects are all untruncated (Rope3D and DAIR-V2X write
    // truncation states, which keep no fraction).
    let ids = ["000001", "000004"];
    let kitti = Dataset::open(&fixtures()).unwrap();
    let sizes = ImageSizes::default();
    for profile in DatasetProfile::built_ins().into_iter().skip(1) {
        let tmp = tempfile::tempdir().unwrap();
        write_dialect(profile, tmp.path(), &ids);
        let (ds, split) = Dataset::open_split(tmp.path(), profile, None).unwrap();
        assert_eq!(split.ids, ids, "{}", profile.name);
        for id in ids {
            let theirs = load_frame(&ds, id, &sizes);
            assert!(
                !theirs.has_errors(),
                "{}: {id}: {:?}",
                profile.name,
                theirs.errors()
            );
            let ours = load_frame(&kitti, id, &sizes);
            let a: Vec<&Label> = ours
                .labels
                .as_ref()
                .unwrap()
                .objects()
                .map(|(_, l)| l)
                .filter(|l| !l.is_dontcare())
                .filter(|l| profile.classes.iter().any(|c| Some(c.class) == l.class))
                .collect();
            let b: Vec<&Label> = theirs
                .labels
                .as_ref()
                .unwrap()
                .objects()
                .map(|(_, l)| l)
                .filter(|l| !l.is_dontcare())
                .collect();
            assert_eq!(a.len(), b.len(), "{}: {id}", profile.name);
            for (x, y) in a.iter().zip(&b) {
                let (want, alpha) = expected(x, profile);
                let got = y.box3d();
                for (u, v) in [
                    (want.h, got.h),
                    (want.w, got.w),
                    (want.l, got.l),
                    (want.x, got.x),
                    (want.y, got.y),
                    (want.z, got.z),
                    (want.ry, got.ry),
                    (alpha, y.alpha),
                ] {
                    assert!((u - v).abs() < 1e-6, "{}: {id}: {u} vs {v}", profile.name);
                }
                assert_eq!(x.class, y.class);
            }
            // The same targets: the encoder sees the same objects.
            let cfg = kitti_prep::targets::encode::TargetConfig::of_profile(profile);
            let encode = |f: &kitti_prep::kitti::frame::LoadedFrame,
                          keep: &dyn Fn(&Label) -> bool| {
                let p = f.parts().unwrap();
                let cam = p
                    .calib
                    .camera(kitti_prep::geometry::projection::Divisor::Homogeneous)
                    .unwrap();
                let objects: Vec<(usize, &Label)> =
                    p.labels.objects().filter(|(_, l)| keep(l)).collect();
                kitti_prep::targets::encode::encode_frame(&objects, &cam, p.calib, p.size, &cfg)
                    .into_iter()
                    .map(|t| (t.class_id, t.skip, t.cell, t.depth, t.size_3d, t.rotation_y))
                    .collect::<Vec<_>>()
            };
            let in_profile = |l: &Label| {
                !l.is_dontcare() && profile.classes.iter().any(|c| Some(c.class) == l.class)
            };
            let mine = encode(&ours, &in_profile);
            let read = encode(&theirs, &|l: &Label| !l.is_dontcare());
            assert_eq!(mine.len(), read.len(), "{}", profile.name);
            for (m, r) in mine.iter().zip(&read) {
                assert_eq!((m.0, m.1, m.2), (r.0, r.1, r.2), "{}: {id}", profile.name);
                assert!((m.3 - r.3).abs() < 1e-6 && (m.5 - r.5).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn profile_files_change_what_they_name_and_bad_ones_name_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    // A custom camera: KITTI's conventions, .jpg images of 1280x720.
    let file = tmp.path().join("camera.toml");
    std::fs::write(
        &file,
        "name = \"my-camera\"\nimage_size = [1280, 720]\n[layout]\nimage_ext = \"jpg\"\n",
    )
    .unwrap();
    let p = DatasetProfile::resolve(file.to_str().unwrap()).unwrap();
    assert_eq!(p.default_image_size, (1280, 720));
    assert_eq!(p.spec().unwrap(), file.display().to_string());
    // Unknown key, bad value: exit 2 and the key named.
    for (text, key) in [
        ("name = \"x\"\n[labels]\nwrap_angle = true\n", "wrap_angle"),
        ("name = \"x\"\nimage_size = [0, 10]\n", "image_size"),
    ] {
        std::fs::write(&file, text).unwrap();
        let r = run(os(&[&"validate", &fixtures(), &"--dataset", &file]));
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(r.stderr.contains(key), "{}", r.stderr);
        assert!(r.stderr.contains("camera.toml"), "{}", r.stderr);
    }
    let r = run(os(&[&"validate", &fixtures(), &"--dataset", &"nuscene"]));
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("built in: kitti, nuscenes"),
        "{}",
        r.stderr
    );
}

#[test]
fn the_profiles_of_docs_datasets_md_read_and_do_what_they_say() {
    let doc = std::fs::read_to_string(repo().join("docs/datasets.md")).unwrap();
    let blocks: Vec<&str> = doc
        .split("```toml\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .collect();
    assert!(
        blocks.len() >= 3,
        "docs/datasets.md shows three profile files"
    );
    let format = kitti_prep::kitti::profile_file::Format::Toml;
    let camera = kitti_prep::kitti::profile_file::parse_profile(blocks[0], format).unwrap();
    assert_eq!(camera.default_image_size, (1280, 720));
    let own = kitti_prep::kitti::profile_file::parse_profile(blocks[1], format).unwrap();
    // Its own vocabulary: classes KITTI does not have, evaluated.
    assert!(own.classes.iter().any(|c| c.class.rank() >= 9));
    assert!(own.evaluated.iter().all(|e| e.class.rank() >= 9));
    // KITTI's classes at other thresholds keep the devkit's neighbours
    // only when the file names them again, as the doc's third block does.
    let ious = kitti_prep::kitti::profile_file::parse_profile(blocks[2], format).unwrap();
    let kitti = kitti_prep::kitti::profile::DatasetProfile::kitti();
    let neighbours = |p: &kitti_prep::kitti::profile::DatasetProfile| {
        p.evaluated.iter().map(|e| e.neighbour).collect::<Vec<_>>()
    };
    assert_eq!(neighbours(&ious), neighbours(kitti));
    assert_eq!(ious.evaluated[0].ious, [0.5, 0.7]);
    // A custom 1280x720 camera with f = 1000 beside a KITTI frame: each
    // frame's own size and calib are followed.
    let tmp = tempfile::tempdir().unwrap();
    crate::common::fixture_dataset(tmp.path(), &["000001"]);
    let t = tmp.path().join("training");
    let calib = "P2: 1000 0 640 0 0 1000 360 0 0 0 1 0\n";
    std::fs::write(t.join("calib/cam0001.txt"), calib).unwrap();
    std::fs::write(
        t.join("label_2/cam0001.txt"),
        "Car 0.00 0 -0.10 540.00 310.00 740.00 420.00 1.50 1.60 3.90 0.00 1.60 12.00 -0.10\n",
    )
    .unwrap();
    let file = tmp.path().join("camera.toml");
    std::fs::write(&file, blocks[0]).unwrap();
    let sizes = tmp.path().join("sizes.tsv");
    std::fs::write(&sizes, "frame width height\ncam0001 1280 720\n").unwrap();
    let r = run(os(&[
        &"validate",
        &tmp.path(),
        &"--dataset",
        &file,
        &"--image-sizes",
        &sizes,
        &"--format",
        &"json",
    ]));
    let report = r.json();
    assert_eq!(report["totals"]["errors"], 0, "{}", r.stdout);
    assert_eq!(report["frames"], 2);
}

#[test]
fn rope3d_demo_corners_match_the_toolkit() {
    let root = repo().join("fixtures/datasets/rope3d/training");
    let demo = "148711_yz2n151d20211124air_420_1637216135_1637217683_60_obstacle";
    let toolkit: serde_json::Value = serde_json::from_slice(
        &std::fs::read(repo().join("fixtures/datasets/rope3d/toolkit_corners.json")).unwrap(),
    )
    .unwrap();
    // The toolkit's plane is the file's (our reading of it is checked in
    // geometry::ground's tests).
    let plane: GroundPlane =
        parse_denorm(&std::fs::read_to_string(root.join(format!("denorm/{demo}.txt"))).unwrap())
            .unwrap();
    assert!(!plane.is_level());
    let profile = DatasetProfile::built_in("rope3d").unwrap();
    let ds = Dataset::open_as(&root, profile).unwrap();
    let frame = load_frame(&ds, demo, &ImageSizes::default());
    assert!(!frame.has_errors(), "{:?}", frame.errors());
    let p2 = frame.calib.as_ref().unwrap().p[2].unwrap();
    let labels = frame.labels.as_ref().unwrap();
    let mut checked = 0;
    for o in toolkit["objects"].as_array().unwrap() {
        let line = o["line"].as_u64().unwrap() as usize;
        let (_, l) = labels.objects().find(|(n, _)| *n == line).unwrap();
        // The frame is read levelled: the KITTI corners of its levelled
        // box, projected with its levelled P2, are where the toolkit puts
        // the corners of the box standing on the plane. (The toolkit takes
        // ry as written, unwrapped; ours is wrapped: the same heading.)
        let corners = kitti_prep::geometry::box_corners(&l.box3d());
        for (k, c) in corners.iter().enumerate() {
            let w = p2[8] * c.x + p2[9] * c.y + p2[10] * c.z + p2[11];
            let u = (p2[0] * c.x + p2[1] * c.y + p2[2] * c.z + p2[3]) / w;
            let v = (p2[4] * c.x + p2[5] * c.y + p2[6] * c.z + p2[7]) / w;
            let fl = &o["ground_float_uv"][k];
            let (fu, fv) = (fl[0].as_f64().unwrap(), fl[1].as_f64().unwrap());
            assert!(
                (u - fu).abs() < 1e-3 && (v - fv).abs() < 1e-3,
                "line {line} corner {k}: ({u}, {v}) vs the toolkit's ({fu}, {fv})"
            );
            // The toolkit truncates to integers: within 1 px of those.
            let int = &o["ground"][k];
            assert!((u - int[0].as_f64().unwrap()).abs() < 1.0);
            assert!((v - int[1].as_f64().unwrap()).abs() < 1.0);
        }
        checked += 1;
    }
    assert_eq!(checked, 44);
}

#[test]
fn normalize_writes_a_kitti_root_that_validates_under_kitti() {
    for (name, root) in roots() {
        let before = crate::common::snapshot(&root);
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("kitti");
        let r = run(os(&[
            &"normalize",
            &root,
            &"--dataset",
            &name,
            &"--out",
            &out,
        ]));
        r.expect_code(0);
        assert_eq!(
            crate::common::snapshot(&root),
            before,
            "{name}: inputs unchanged"
        );
        let map: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("normalize.json")).unwrap()).unwrap();
        let changes = &map["changes"];
        assert!(changes["frames"].as_u64().unwrap() >= 3, "{name}");
        // Read back as KITTI: no error, no note, the same frames.
        let v = run(os(&[&"validate", &out, &"--format", &"json"]));
        let report = v.json();
        assert_eq!(report["totals"]["errors"], 0, "{name}: {}", v.stdout);
        assert_eq!(report["frames"], changes["frames"], "{name}");
        match name {
            "nuscenes" => {
                assert!(changes["alpha_recomputed"].as_u64().unwrap() > 0);
                assert!(
                    changes["classes"]["truck -> Truck"].as_u64().is_some(),
                    "{changes}"
                );
                assert!(changes["extra_fields_dropped"].as_u64().unwrap() > 0);
            }
            "kitti360" => assert!(changes["calibs_completed"].as_u64().unwrap() > 0),
            "rope3d" | "dair-v2x" => {
                assert!(
                    changes["images_converted"].as_u64().unwrap() > 0,
                    "{changes}"
                );
                let roadside = &map["roadside"];
                assert!(roadside["objects"].as_u64().unwrap() > 0, "{map}");
                assert!(
                    r.stderr.contains("a level-camera reader misplaces"),
                    "{}",
                    r.stderr
                );
            }
            _ => {}
        }
        if name == "rope3d" {
            // The demo frame's camera looks down at 12 degrees: a
            // level-camera reader misses by many pixels.
            assert!(map["roadside"]["corner_error_px"]["max"].as_f64().unwrap() > 20.0);
            assert!(changes["two_d_only_as_dontcare"].as_u64().unwrap() > 0);
        }
    }
}

#[test]
fn normalize_refuses_an_output_inside_its_input() {
    let (name, root) = roots().remove(0);
    let r = run(os(&[
        &"normalize",
        &root,
        &"--dataset",
        &name,
        &"--out",
        &root.join("label_2/x"),
    ]));
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("--out"), "{}", r.stderr);
}

/// The IoU of each 3D object's annotated box with its projected 3D box on
/// the Rope3D demo frame, read under `profile`.
fn demo_ious(profile: &'static DatasetProfile) -> Vec<f64> {
    use kitti_prep::geometry::iou::iou_2d;
    use kitti_prep::geometry::projection::{project_box, ClipMode, Divisor};
    let root = repo().join("fixtures/datasets/rope3d/training");
    let demo = "148711_yz2n151d20211124air_420_1637216135_1637217683_60_obstacle";
    let ds = Dataset::open_as(&root, profile).unwrap();
    let frame = load_frame(&ds, demo, &ImageSizes::default());
    let p = frame.parts().unwrap();
    let cam = p.calib.camera(Divisor::Homogeneous).unwrap();
    let mut ious: Vec<f64> = p
        .labels
        .objects()
        .filter(|(_, l)| !l.two_d_only && l.box3d().has_volume())
        .filter_map(|(_, l)| {
            let r = project_box(&l.box3d(), &cam, p.size.0, p.size.1, ClipMode::Hull, 0.1).rect?;
            Some(iou_2d(&r, &l.bbox))
        })
        .collect();
    ious.sort_by(f64::total_cmp);
    ious
}

#[test]
fn rope3d_boxes_stand_on_the_ground_plane_in_every_command() {
    // The annotated 2D boxes of the demo frame are the projections of its
    // boxes standing on its ground plane: projected as the frame is read
    // (levelled), they match closely; a level-camera reading of the same
    // files (the plane ignored) misses.
    let on_ground = demo_ious(DatasetProfile::built_in("rope3d").unwrap());
    let text = "name = \"rope3d-level\"\nbase = \"rope3d\"\nground_dir = \"\"\n";
    let level: &'static DatasetProfile = Box::leak(Box::new(
        kitti_prep::kitti::profile_file::parse_profile(
            text,
            kitti_prep::kitti::profile_file::Format::Toml,
        )
        .unwrap(),
    ));
    let level = demo_ious(level);
    let median = |v: &[f64]| v[v.len() / 2];
    assert_eq!(on_ground.len(), level.len());
    assert!(median(&on_ground) > 0.98, "{on_ground:?}");
    assert!(on_ground[0] > 0.8, "{on_ground:?}");
    assert!(median(&level) < 0.93, "{level:?}");
    assert!(level[0] < 0.6, "{level:?}");
    // validate agrees: no misalignment warning on the plane, many without.
    let root = repo().join("fixtures/datasets/rope3d");
    let r = run(os(&[
        &"validate",
        &root,
        &"--dataset",
        &"rope3d",
        &"--format",
        &"json",
    ]));
    let misaligned = r.json()["by_check"]["misaligned"]["warnings"]
        .as_u64()
        .unwrap_or(0);
    assert_eq!(misaligned, 0, "{}", r.stdout);
}
