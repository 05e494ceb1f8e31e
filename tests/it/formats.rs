//! The output formats against docs/formats.md, "Format versions": every
//! command that writes a versioned format runs on the fixtures (plainly and
//! with each flag that adds keys), and its version and keys or columns must
//! be the documented ones, pinned for that version (`format_doc::PINNED`)
//! and named in CHANGELOG.md. The `kitti-train:` sections are checked by
//! `trainer/tests/it/formats.rs`. Also: the licence files the manifests
//! declare.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::Value;

use crate::common::{fixtures, repo, BIN};
use crate::format_doc::{disagreements, json_keys, observe, read_sections, Observed};

/// Runs kitti-prep; it must exit 0. Returns standard output.
fn run(args: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(args)
        .output()
        .expect("kitti-prep starts");
    assert!(
        out.status.success(),
        "kitti-prep {args:?} exited {}:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

fn json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

fn read_json(path: &Path) -> Value {
    json(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
}

/// The header line of a CSV file.
fn csv_header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let first = text.lines().next().unwrap_or("");
    first.split(',').map(|c| c.trim().to_string()).collect()
}

/// The keys shared by every element of a JSON array (`None` for an empty
/// or absent array); elements with other keys fail the test.
fn element_keys(v: &Value, what: &str) -> Option<Vec<String>> {
    let items = v.as_array()?;
    let first = json_keys(items.first()?)?;
    for item in items {
        assert_eq!(
            json_keys(item).as_ref(),
            Some(&first),
            "{what}: elements with different keys"
        );
    }
    Some(first)
}

fn s(x: &str) -> String {
    x.to_string()
}

/// One part of each run's document: (flag, keys) for [`observe`].
fn per_run<'a>(
    runs: &'a [(&'a str, Value)],
    part: impl Fn(&Value) -> Option<Vec<String>>,
) -> Vec<(&'a str, Option<Vec<String>>)> {
    runs.iter().map(|(flag, doc)| (*flag, part(doc))).collect()
}

/// What `targets` writes, plainly, with `--augment 1` and with `--maps`.
fn observe_targets(tmp: &Path, obs: &mut BTreeMap<String, Observed>) {
    let root = fixtures();
    // A profile other than kitti's (a file with KITTI's conventions):
    // the manifest names it.
    let profile = tmp.join("profile.toml");
    std::fs::write(&profile, "name = \"kitti-copy\"\n").unwrap();
    let runs: Vec<(&str, Vec<&str>)> = vec![
        ("", vec![]),
        ("--augment", vec!["--augment", "1"]),
        ("--maps", vec!["--maps"]),
        ("--dataset", vec!["--dataset", profile.to_str().unwrap()]),
    ];
    let mut manifests = Vec::new();
    let mut headers = Vec::new();
    for (i, (flag, extra)) in runs.iter().enumerate() {
        let out = tmp.join(format!("targets{i}"));
        let mut args = vec![
            "targets",
            root.to_str().unwrap(),
            "--split",
            "trainval",
            "--resolution",
            "320x96",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        run(&args);
        let run_dir = out.join("trainval");
        manifests.push((*flag, read_json(&run_dir.join("manifest.json"))));
        headers.push((*flag, Some(csv_header(&run_dir.join("objects.csv")))));
    }
    let version = manifests[0].1["schema"].as_str().map(str::to_string);
    let v = version.as_deref();
    let parts = |f: &dyn Fn(&Value) -> Option<Vec<String>>| per_run(&manifests, f);
    obs.insert(
        s("targets: `manifest.json`"),
        observe(v, &parts(&|m| json_keys(m))),
    );
    obs.insert(
        s("targets: `manifest.json` `options`"),
        observe(v, &parts(&|m| json_keys(&m["options"]))),
    );
    obs.insert(
        s("targets: `manifest.json` `arrays[]`"),
        observe(v, &parts(&|m| element_keys(&m["arrays"], "arrays"))),
    );
    obs.insert(
        s("targets: `manifest.json` `augment`"),
        observe(v, &parts(&|m| json_keys(&m["augment"]))),
    );
    obs.insert(
        s("targets: `manifest.json` `augment.samples[]`"),
        observe(
            v,
            &parts(&|m| element_keys(&m["augment"]["samples"], "augment.samples")),
        ),
    );
    obs.insert(
        s("targets: the arrays (`arrays[].name`, a `NAME.npy` each)"),
        observe(
            v,
            &parts(&|m| {
                m["arrays"].as_array().map(|a| {
                    a.iter()
                        .map(|r| r["name"].as_str().unwrap_or("?").to_string())
                        .collect()
                })
            }),
        ),
    );
    obs.insert(s("targets: `objects.csv`"), observe(v, &headers));
}

/// What `validate --format json` writes for a dataset and for a result
/// folder (`--results`).
fn observe_validate(obs: &mut BTreeMap<String, Observed>) {
    let sub = repo().join("fixtures/bad/submissions");
    let split = sub.join("split.txt");
    let plain = json(&run(&[
        "validate",
        fixtures().to_str().unwrap(),
        "--format",
        "json",
    ]));
    let results = json(&run(&[
        "validate",
        "--results",
        sub.join("intact").to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--format",
        "json",
    ]));
    let version = plain["schema"].as_str().map(str::to_string);
    assert_eq!(plain["schema"], results["schema"]);
    let both = |f: &dyn Fn(&Value) -> Option<Vec<String>>| {
        vec![("", f(&plain)), ("--results", f(&results))]
    };
    obs.insert(
        s("validate: `--format json`"),
        observe(version.as_deref(), &both(&|m| json_keys(m))),
    );
    obs.insert(
        s("validate: `--format json` `problems[]`"),
        observe(
            version.as_deref(),
            &both(&|m| element_keys(&m["problems"], "problems")),
        ),
    );
}

fn observe_fix_boxes(tmp: &Path, obs: &mut BTreeMap<String, Observed>) {
    let report = tmp.join("fix-boxes.csv");
    run(&[
        "fix-boxes",
        fixtures().to_str().unwrap(),
        "--out",
        tmp.join("fixed").to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
        "-q",
    ]);
    obs.insert(
        s("fix-boxes: `--report`"),
        observe(None, &[("", Some(csv_header(&report)))]),
    );
}

/// A class's entry: an object with a `2d` key.
fn is_class(v: &Value) -> bool {
    v.get("2d").is_some()
}

/// What `eval --format json` writes for one run (plainly and with each
/// flag that adds a key), for two runs, and `--matches`.
fn observe_eval(tmp: &Path, obs: &mut BTreeMap<String, Observed>) {
    let sub = repo().join("fixtures/bad/submissions");
    let gt = fixtures().join("training/label_2");
    let calib = fixtures().join("training/calib");
    let split = sub.join("split.txt");
    let (intact, crlf) = (sub.join("intact"), sub.join("crlf"));
    let matches = tmp.join("matches.csv");
    let common = [
        "eval",
        "--gt",
        gt.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--format",
        "json",
    ];
    let eval = |extra: &[&str]| {
        let mut args = common.to_vec();
        args.extend(extra);
        json(&run(&args))
    };
    let one = intact.to_str().unwrap();
    let runs: Vec<(&str, Value)> = vec![
        (
            "",
            eval(&["--pred", one, "--matches", matches.to_str().unwrap()]),
        ),
        (
            "--depth-bins",
            eval(&["--pred", one, "--depth-bins", "0,20,40"]),
        ),
        (
            "--depth-ranges",
            eval(&["--pred", one, "--depth-ranges", "0-15,0-30"]),
        ),
        (
            "--oracle",
            eval(&[
                "--pred",
                one,
                "--oracle",
                "depth",
                "--calib",
                calib.to_str().unwrap(),
            ]),
        ),
        ("--bootstrap", eval(&["--pred", one, "--bootstrap", "5"])),
    ];
    let parts = |f: &dyn Fn(&Value) -> Option<Vec<String>>| per_run(&runs, f);
    let beside = |m: &Value| {
        m.as_object().map(|o| {
            o.iter()
                .filter(|(_, v)| !is_class(v))
                .map(|(k, _)| k.clone())
                .collect()
        })
    };
    obs.insert(
        s("eval: `--format json` beside the classes"),
        observe(None, &parts(&beside)),
    );
    obs.insert(
        s("eval: `--format json` a class"),
        observe(None, &parts(&|m| json_keys(&m["Car"]))),
    );
    let threshold = |m: &Value| {
        let metric = m["Car"]["2d"].as_object()?;
        json_keys(metric.values().next()?)
    };
    obs.insert(
        s("eval: `--format json` an IoU threshold"),
        observe(None, &parts(&threshold)),
    );
    let two = [
        "--pred",
        intact.to_str().unwrap(),
        "--pred",
        crlf.to_str().unwrap(),
    ];
    let several = [
        ("", json_keys(&eval(&two))),
        (
            "--bootstrap",
            json_keys(&eval(&[&two[..], &["--bootstrap", "5"][..]].concat())),
        ),
    ];
    obs.insert(
        s("eval: `--format json` with several `--pred`"),
        observe(None, &several),
    );
    obs.insert(
        s("eval: `--matches`"),
        observe(None, &[("", Some(csv_header(&matches)))]),
    );
}

fn observe_depth_eval(tmp: &Path, obs: &mut BTreeMap<String, Observed>) {
    let sub = repo().join("fixtures/bad/submissions");
    let out = tmp.join("depth-eval");
    let doc = json(&run(&[
        "depth-eval",
        "--gt",
        fixtures().join("training/label_2").to_str().unwrap(),
        "--pred",
        sub.join("intact").to_str().unwrap(),
        "--split",
        sub.join("split.txt").to_str().unwrap(),
        "--format",
        "json",
        "--out",
        out.to_str().unwrap(),
    ]));
    let range = doc["Car"]
        .as_object()
        .and_then(|ranges| ranges.values().next())
        .and_then(json_keys);
    obs.insert(
        s("depth-eval: `--format json` a depth range"),
        observe(None, &[("", range)]),
    );
    obs.insert(
        s("depth-eval: `depth_objects.csv`"),
        observe(
            None,
            &[("", Some(csv_header(&out.join("depth_objects.csv"))))],
        ),
    );
}

/// Every CSV table `stats` writes, by file name.
fn observe_stats(tmp: &Path, obs: &mut BTreeMap<String, Observed>) {
    let out = tmp.join("stats");
    let doc = json(&run(&[
        "stats",
        repo().join("fixtures/stats").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--image-size",
        "1242x375",
        "--no-plots",
        "--format",
        "json",
    ]));
    obs.insert(
        s("stats: `--format json`"),
        observe(None, &[("", json_keys(&doc))]),
    );
    obs.insert(
        s("stats: `--format json` `tables`"),
        observe(None, &[("", json_keys(&doc["tables"]))]),
    );
    let mut n = 0;
    for entry in std::fs::read_dir(&out).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "csv") {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            obs.insert(
                format!("stats: `{name}`"),
                observe(None, &[("", Some(csv_header(&path)))]),
            );
            n += 1;
        }
    }
    assert!(n > 0, "stats wrote no CSV table");
}

#[test]
fn every_output_format_has_its_documented_version_and_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let mut obs = BTreeMap::new();
    observe_targets(tmp.path(), &mut obs);
    observe_validate(&mut obs);
    observe_fix_boxes(tmp.path(), &mut obs);
    observe_eval(tmp.path(), &mut obs);
    observe_depth_eval(tmp.path(), &mut obs);
    observe_stats(tmp.path(), &mut obs);
    let sections: Vec<_> = read_sections(&repo().join("docs/formats.md"))
        .into_iter()
        .filter(|s| !s.title.starts_with("kitti-train:"))
        .collect();
    let changelog = std::fs::read_to_string(repo().join("CHANGELOG.md")).unwrap();
    let problems = disagreements(&sections, &obs, &changelog);
    assert!(
        problems.is_empty(),
        "the output formats disagree with docs/formats.md, \"Format versions\":\n{}",
        problems.join("\n")
    );
}

/// The checks themselves: a key written but not documented, a version
/// the file does not carry, keys changed under a pinned version, a
/// version the changelog does not name.
#[test]
fn the_format_check_fails_on_each_kind_of_disagreement() {
    let sections = read_sections(&repo().join("docs/formats.md"));
    let s = sections
        .iter()
        .find(|s| s.title == "validate: `--format json`")
        .expect("validate's section")
        .clone();
    let changelog = std::fs::read_to_string(repo().join("CHANGELOG.md")).unwrap();
    let good = Observed {
        version: Some(s.version.clone()),
        keys: s.keys.clone(),
        extra: s.extra.clone(),
    };
    let one = |sec: &crate::format_doc::Section, o: &Observed, log: &str| {
        disagreements(
            std::slice::from_ref(sec),
            &BTreeMap::from([(sec.title.clone(), o.clone())]),
            log,
        )
    };
    assert_eq!(one(&s, &good, &changelog), Vec::<String>::new());

    let mut new_key = good.clone();
    new_key.keys.push("elapsed".into());
    let p = one(&s, &new_key, &changelog);
    assert!(p.len() == 1 && p[0].contains("\"elapsed\""), "{p:?}");

    let mut old_file = good.clone();
    old_file.version = Some("kitti-prep/validate/0".into());
    let p = one(&s, &old_file, &changelog);
    assert!(
        p.len() == 1 && p[0].contains("kitti-prep/validate/0"),
        "{p:?}"
    );

    // The document and the output agree on a new key, but the version is
    // the released one: its pinned key list no longer matches.
    let mut doc = s.clone();
    doc.keys.push("elapsed".into());
    let p = one(&doc, &new_key, &changelog);
    assert!(p.len() == 1 && p[0].contains("released with"), "{p:?}");

    // A new version, documented and written, but neither pinned nor in the
    // changelog.
    doc.version = "kitti-prep/validate/2".into();
    new_key.version = Some(doc.version.clone());
    let p = one(&doc, &new_key, &changelog);
    assert_eq!(p.len(), 2, "{p:?}");
    assert!(p[0].contains("no pinned key list") && p[1].contains("CHANGELOG.md"));
}

/// `MIT OR Apache-2.0` in every manifest, both texts at the root, the
/// Python package's copies identical to them, every fixture folder in
/// fixtures/README.md, the font's licence beside it.
#[test]
fn licence_files_match_the_manifests() {
    let root = repo();
    let read =
        |p: &str| std::fs::read_to_string(root.join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    for manifest in ["Cargo.toml", "trainer/Cargo.toml", "python/Cargo.toml"] {
        assert!(
            read(manifest)
                .lines()
                .any(|l| l == "license = \"MIT OR Apache-2.0\""),
            "{manifest}: license is not MIT OR Apache-2.0"
        );
    }
    let pyproject = read("python/pyproject.toml");
    assert!(pyproject
        .lines()
        .any(|l| l == "license = \"MIT OR Apache-2.0\""));
    assert!(
        pyproject
            .lines()
            .any(|l| l == "license-files = [\"LICENSE-MIT\", \"LICENSE-APACHE\"]"),
        "python/pyproject.toml: license-files"
    );
    let include = read("Cargo.toml");
    let include = include
        .lines()
        .find(|l| l.starts_with("include = "))
        .expect("Cargo.toml: include");
    assert!(include.contains("\"/LICENSE-MIT\"") && include.contains("\"/LICENSE-APACHE\""));

    let mit = read("LICENSE-MIT");
    assert!(mit.starts_with("MIT License\n"));
    assert!(mit.contains("Copyright (c) 2026 The kitti-prep developers"));
    assert!(mit.contains("THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND"));
    let apache = read("LICENSE-APACHE");
    assert!(apache.contains("Apache License\n                           Version 2.0, January 2004"));
    assert!(apache.contains("END OF TERMS AND CONDITIONS"));
    for file in ["LICENSE-MIT", "LICENSE-APACHE"] {
        assert!(
            read(&format!("python/{file}")) == read(file),
            "python/{file} is not a copy of {file}: copy it again (docs/python.md)"
        );
    }

    let fixtures_readme = read("fixtures/README.md");
    for entry in std::fs::read_dir(root.join("fixtures")).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_dir() {
            let name = format!("`{}/`", entry.file_name().to_string_lossy());
            assert!(
                fixtures_readme.contains(&name),
                "fixtures/README.md does not say where {name} came from"
            );
        }
    }
    assert!(read("assets/fonts/LICENSE-DejaVu.txt").contains("Bitstream Vera"));
}
