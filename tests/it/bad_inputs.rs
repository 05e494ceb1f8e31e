//! The bad-input corpus in `fixtures/bad/`: every case gets its expected
//! problem (check, file, line, field, message) and exit code from both
//! `validate` and `fix-boxes`, and nothing panics. The expectations are the
//! table in `fixtures/bad/README.md`, read here, so the documentation and
//! the test cannot disagree.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::common::{self, assert_only_boxes_changed, fixture_dataset, repo, run};
use serde_json::Value;

/// The frame every component case replaces, and the clean one beside it.
const CASE_FRAME: &str = "000001";
const CLEAN_FRAME: &str = "000000";

/// One row of the README table: one problem a case must report.
#[derive(Debug, Clone)]
struct Row {
    file: String,
    flags: Vec<String>,
    /// Path relative to the dataset root (or, for `sizes/`, to
    /// `fixtures/bad/`) and the line, if any.
    at: Option<(String, Option<usize>)>,
    field: Option<String>,
    /// `None` for a valid file; `Some(("usage", ""))` for a usage error.
    severity_check: Option<(String, String)>,
    fragment: String,
    validate: i32,
    fix_boxes: i32,
}

fn bad_dir() -> PathBuf {
    repo().join("fixtures/bad")
}

fn cell(s: &str) -> String {
    s.trim().trim_matches('`').to_string()
}

fn rows() -> Vec<Row> {
    let text = std::fs::read_to_string(bad_dir().join("README.md")).unwrap();
    let mut rows = Vec::new();
    for line in text.lines() {
        if !line.starts_with("| `") {
            continue;
        }
        let cells: Vec<&str> = line.trim().trim_matches('|').split('|').collect();
        assert_eq!(
            cells.len(),
            9,
            "README row with {} cells: {line}",
            cells.len()
        );
        let c: Vec<String> = cells.iter().map(|s| cell(s)).collect();
        let at = (!c[3].is_empty()).then(|| match c[3].rsplit_once(':') {
            Some((f, n)) if n.bytes().all(|b| b.is_ascii_digit()) => {
                (f.to_string(), Some(n.parse().unwrap()))
            }
            _ => (c[3].clone(), None),
        });
        let severity_check = match c[5].as_str() {
            "none" => None,
            "usage" => Some(("usage".to_string(), String::new())),
            sc => {
                let (sev, rest) = sc
                    .split_once('[')
                    .unwrap_or_else(|| panic!("bad check cell {sc:?}"));
                Some((sev.to_string(), rest.trim_end_matches(']').to_string()))
            }
        };
        rows.push(Row {
            file: c[0].clone(),
            flags: c[2].split_whitespace().map(str::to_owned).collect(),
            at,
            field: (!c[4].is_empty()).then(|| c[4].clone()),
            severity_check,
            fragment: c[6].clone(),
            validate: c[7]
                .parse()
                .unwrap_or_else(|_| panic!("exit code {:?}", c[7])),
            fix_boxes: c[8]
                .parse()
                .unwrap_or_else(|_| panic!("exit code {:?}", c[8])),
        });
    }
    rows
}

/// The cases: rows grouped by file, in table order.
fn cases() -> Vec<(String, Vec<Row>)> {
    let mut order = Vec::new();
    let mut by_file: BTreeMap<String, Vec<Row>> = BTreeMap::new();
    for r in rows() {
        if !by_file.contains_key(&r.file) {
            order.push(r.file.clone());
        }
        by_file.entry(r.file.clone()).or_default().push(r);
    }
    order
        .into_iter()
        .map(|f| {
            let rows = by_file.remove(&f).unwrap();
            (f, rows)
        })
        .collect()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// A file replacing one of frame 000001's (label_2, calib, image_2).
    Component,
    /// A folder that becomes ImageSets/.
    Splits,
    /// A table given as --image-sizes.
    SizeTable,
}

/// Builds the dataset of one case under `tmp`; returns its root, the extra
/// arguments and the case kind.
fn build(case: &str, tmp: &Path) -> (PathBuf, Vec<String>, Kind) {
    let root = tmp.join("ds");
    fixture_dataset(&root, &[CLEAN_FRAME, CASE_FRAME]);
    let src = bad_dir().join(case);
    let (component, _) = case.split_once('/').unwrap();
    let training = root.join("training");
    match component {
        "label_2" | "calib" | "image_2" => {
            let ext = if component == "image_2" { "png" } else { "txt" };
            let dst = training.join(component).join(format!("{CASE_FRAME}.{ext}"));
            std::fs::remove_file(&dst).unwrap();
            std::fs::copy(&src, &dst).unwrap();
            (root, vec![], Kind::Component)
        }
        "ImageSets" => {
            let sets = root.join("ImageSets");
            std::fs::create_dir(&sets).unwrap();
            for e in std::fs::read_dir(&src).unwrap() {
                let p = e.unwrap().path();
                std::fs::copy(&p, sets.join(p.file_name().unwrap())).unwrap();
            }
            (root, vec![], Kind::Splits)
        }
        "sizes" => (
            root,
            vec!["--image-sizes".into(), src.display().to_string()],
            Kind::SizeTable,
        ),
        other => panic!("case {case}: unknown folder {other}"),
    }
}

fn field_str<'a>(p: &'a Value, key: &str) -> Option<&'a str> {
    p.get(key).and_then(Value::as_str)
}

/// Whether JSON problem `p` is the one `row` describes.
fn matches(p: &Value, row: &Row) -> bool {
    let (sev, check) = row.severity_check.as_ref().unwrap();
    let (at, line) = row.at.as_ref().expect("a problem row names where");
    field_str(p, "severity") == Some(sev.as_str())
        && field_str(p, "check") == Some(check.as_str())
        && field_str(p, "file").is_some_and(|f| Path::new(f).ends_with(at))
        && p["line"].as_u64().map(|n| n as usize) == *line
        && field_str(p, "field") == row.field.as_deref()
        && field_str(p, "message").is_some_and(|m| m.contains(&row.fragment))
}

/// The text report's rendering of a row: `FILE[:LINE]: severity[check]: [field F: ]`.
fn text_prefix(row: &Row) -> String {
    let (sev, check) = row.severity_check.as_ref().unwrap();
    let (at, line) = row.at.as_ref().unwrap();
    let mut s = at.clone();
    if let Some(n) = line {
        s += &format!(":{n}");
    }
    s += &format!(": {sev}[{check}]: ");
    if let Some(f) = &row.field {
        s += &format!("field {f}: ");
    }
    s
}

fn check_case(case: &str, rows: &[Row]) -> Result<(), String> {
    let first = &rows[0];
    for r in rows {
        if r.flags != first.flags || r.validate != first.validate || r.fix_boxes != first.fix_boxes
        {
            return Err("rows of one case disagree on flags or exit codes".into());
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let (root, mut extra, kind) = build(case, tmp.path());
    extra.extend(first.flags.iter().cloned());
    let root_s = root.display().to_string();
    let out = tmp.path().join("out");
    let out_s = out.display().to_string();

    // validate, JSON.
    let mut args = vec!["validate".to_string(), root_s.clone()];
    args.extend(extra.iter().cloned());
    let json_args: Vec<String> = args
        .iter()
        .cloned()
        .chain(["--format".into(), "json".into()])
        .collect();
    let v = run(&json_args);
    if v.code != first.validate {
        return Err(format!(
            "validate exited {} instead of {}\n{}{}",
            v.code, first.validate, v.stdout, v.stderr
        ));
    }
    let usage = first
        .severity_check
        .as_ref()
        .is_some_and(|(s, _)| s == "usage");
    if usage {
        for r in rows {
            let (at, line) = r.at.as_ref().unwrap();
            let want = format!(
                "{at}:{}: field {}: {}",
                line.unwrap(),
                r.field.as_deref().unwrap(),
                r.fragment
            );
            if !v.stderr.contains(&want) {
                return Err(format!("stderr lacks {want:?}:\n{}", v.stderr));
            }
        }
    } else {
        let report = v.json();
        let problems = report["problems"].as_array().unwrap();
        if report["passed"].as_bool() != Some(first.validate == 0) {
            return Err(format!(
                "passed = {} with exit {}",
                report["passed"], v.code
            ));
        }
        let valid = first.severity_check.is_none();
        if valid && !problems.is_empty() {
            return Err(format!(
                "a valid input reported problems: {}",
                serde_json::to_string_pretty(problems).unwrap()
            ));
        }
        for r in rows.iter().filter(|r| r.severity_check.is_some()) {
            if !problems.iter().any(|p| matches(p, r)) {
                return Err(format!(
                    "no problem matches row {r:?}; got:\n{}",
                    serde_json::to_string_pretty(problems).unwrap()
                ));
            }
        }
        if kind == Kind::Component {
            // Nothing spills onto the clean frame or the dataset as a whole.
            if let Some(p) = problems
                .iter()
                .find(|p| field_str(p, "frame") != Some(CASE_FRAME))
            {
                return Err(format!("problem outside frame {CASE_FRAME}: {p}"));
            }
        }

        // validate, text.
        let mut text_args = args.clone();
        text_args.extend(["--max-warnings".into(), "0".into()]);
        let t = run(&text_args);
        if t.code != first.validate {
            return Err(format!("text validate exited {}", t.code));
        }
        for r in rows.iter().filter(|r| r.severity_check.is_some()) {
            let prefix = text_prefix(r);
            let found = t
                .stdout
                .lines()
                .any(|l| l.contains(&prefix) && l.contains(&r.fragment));
            if !found {
                return Err(format!(
                    "text report lacks a line with {prefix:?} and {:?}:\n{}",
                    r.fragment, t.stdout
                ));
            }
        }

        // validate --strict fails on warnings only.
        if first.validate == 0 {
            let has_warning = rows.iter().any(|r| {
                r.severity_check
                    .as_ref()
                    .is_some_and(|(s, _)| s == "warning")
            });
            let mut strict_args = args.clone();
            strict_args.push("--strict".into());
            let s = run(&strict_args);
            let want = i32::from(has_warning);
            if s.code != want {
                return Err(format!(
                    "validate --strict exited {} instead of {want}",
                    s.code
                ));
            }
        }
    }

    // fix-boxes.
    let mut fix_args = vec![
        "fix-boxes".to_string(),
        root_s,
        "--out".into(),
        out_s,
        "--quiet".into(),
    ];
    fix_args.extend(extra.iter().cloned());
    let f = run(&fix_args);
    if f.code != first.fix_boxes {
        return Err(format!(
            "fix-boxes exited {} instead of {}\n{}{}",
            f.code, first.fix_boxes, f.stdout, f.stderr
        ));
    }
    if f.code == 1 {
        let named = rows.iter().any(|r| {
            r.severity_check.as_ref().is_some_and(|(s, _)| s == "error")
                && f.stderr.contains(&text_prefix(r))
        });
        if !named {
            return Err(format!(
                "fix-boxes failed without naming the problem:\n{}",
                f.stderr
            ));
        }
    }
    if kind == Kind::Component {
        let written = |id: &str| out.join(format!("{id}.txt")).is_file();
        if !written(CLEAN_FRAME) {
            return Err("fix-boxes lost the clean frame".into());
        }
        // A frame with invalid object lines is written, those lines kept
        // as they are; one that cannot be fixed (an unreadable calib or
        // image, a bad label line) is copied unchanged, so the drop-in
        // folder still holds it, and fix-boxes says so.
        let invalid_lines = f.stderr.contains("(kept as annotated: kept_invalid_label)");
        let copied = f.stderr.contains("its label file is copied unchanged");
        if copied && f.code != 1 {
            return Err(format!("a frame copied unchanged with exit {}", f.code));
        }
        if written(CASE_FRAME) != (f.code == 0 || invalid_lines || copied) {
            return Err(format!(
                "frame {CASE_FRAME} written = {} with exit {}",
                written(CASE_FRAME),
                f.code
            ));
        }
        if written(CASE_FRAME) && case.starts_with("label_2/") {
            let input = std::fs::read(bad_dir().join(case)).unwrap();
            let output = std::fs::read(out.join(format!("{CASE_FRAME}.txt"))).unwrap();
            if copied {
                if input != output {
                    return Err("the frame copied unchanged changed".into());
                }
            } else {
                assert_only_boxes_changed(&input, &output, case);
            }
        }
    }
    if out.is_dir() {
        if let Some(tmp_file) = common::dir_names(&out)
            .into_iter()
            .find(|n| n.starts_with('.'))
        {
            return Err(format!("fix-boxes left {tmp_file} behind"));
        }
    }
    Ok(())
}

#[test]
fn every_bad_case_reports_its_problem_and_exit_code() {
    let cases = cases();
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|(case, rows)| {
            check_case(case, rows)
                .err()
                .map(|e| format!("=== {case}: {e}"))
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

#[test]
fn the_corpus_is_big_enough_and_the_table_lists_every_file() {
    let cases = cases();
    let broken = cases
        .iter()
        .filter(|(_, rows)| rows[0].severity_check.is_some())
        .count();
    assert!(broken >= 30, "only {broken} broken cases");

    // Every file under fixtures/bad/ belongs to a case of the table.
    let listed: Vec<PathBuf> = cases.iter().map(|(f, _)| bad_dir().join(f)).collect();
    for (path, _) in common::snapshot(&bad_dir()) {
        // submissions/ is submit's corpus, checked by tests/it/submit.rs.
        if path.file_name().unwrap() == "README.md"
            || path.starts_with(bad_dir().join("submissions"))
        {
            continue;
        }
        assert!(
            listed.iter().any(|l| path.starts_with(l)),
            "{} is not in fixtures/bad/README.md",
            path.display()
        );
    }
    for l in &listed {
        assert!(
            l.exists(),
            "README lists {} which does not exist",
            l.display()
        );
    }
}
