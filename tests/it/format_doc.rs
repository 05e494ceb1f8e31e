//! docs/formats.md, "Format versions", read as the list of expectations of
//! the format tests, and the key lists each format version was released
//! with. Shared by `tests/it/formats.rs` and
//! `trainer/tests/it/formats.rs` (which includes this file by path; each
//! uses part of it).
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

/// One `### TITLE` section of "Format versions".
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Section {
    pub title: String,
    pub version: String,
    /// `columns:` (a CSV header, compared in order) rather than `keys:`
    /// (JSON keys, compared as sets).
    pub ordered: bool,
    pub keys: Vec<String>,
    /// `with FLAG also: ...`: what only a run with FLAG writes.
    pub extra: BTreeMap<String, Vec<String>>,
}

/// What the commands wrote for one section.
#[derive(Debug, Default, Clone)]
pub struct Observed {
    /// The version the file carries, for the formats that carry one.
    pub version: Option<String>,
    pub keys: Vec<String>,
    pub extra: BTreeMap<String, Vec<String>>,
}

/// The key lists of every released format version: (section title,
/// version, [`fingerprint`]). Append a row for a new version (or a new
/// section); never edit a row: a row that no longer matches the document
/// means keys changed without a new version.
pub const PINNED: &[(&str, &str, u64)] = &[
    // 0.1.0 (2026-12-18); the numbers given 2026-12-22.
    (
        "targets: `manifest.json`",
        "kitti-prep/targets/1",
        0x7c77db6153cbf785,
    ),
    (
        "targets: `manifest.json` `options`",
        "kitti-prep/targets/1",
        0xe85d0ad74989400d,
    ),
    (
        "targets: `manifest.json` `arrays[]`",
        "kitti-prep/targets/1",
        0xedd21d6623835a36,
    ),
    (
        "targets: `manifest.json` `augment`",
        "kitti-prep/targets/1",
        0x95d920d9b34a348d,
    ),
    (
        "targets: `manifest.json` `augment.samples[]`",
        "kitti-prep/targets/1",
        0xc29ad55af2e84b98,
    ),
    (
        "targets: the arrays (`arrays[].name`, a `NAME.npy` each)",
        "kitti-prep/targets/1",
        0x8847e90b52f8a4ad,
    ),
    (
        "targets: `objects.csv`",
        "kitti-prep/targets/1",
        0xddf0a04b1dad24f1,
    ),
    (
        "validate: `--format json`",
        "kitti-prep/validate/1",
        0x76a12ced55d80e4a,
    ),
    (
        "validate: `--format json` `problems[]`",
        "kitti-prep/validate/1",
        0x480b9c2e4b88e6ec,
    ),
    (
        "fix-boxes: `--report`",
        "kitti-prep/fix-boxes-report/1",
        0x1fb59d7033e6f278,
    ),
    (
        "eval: `--format json` beside the classes",
        "kitti-prep/eval-json/1",
        0x6c2d8cd11ab3e826,
    ),
    (
        "eval: `--format json` a class",
        "kitti-prep/eval-json/1",
        0x4da68c6ad7fdafbb,
    ),
    (
        "eval: `--format json` an IoU threshold",
        "kitti-prep/eval-json/1",
        0x74f870cc0e9e9512,
    ),
    (
        "eval: `--format json` with several `--pred`",
        "kitti-prep/eval-json/1",
        0xe1e7d6dc411193e9,
    ),
    (
        "eval: `--matches`",
        "kitti-prep/eval-matches/1",
        0x9adb183046c33ae5,
    ),
    (
        "depth-eval: `--format json` a depth range",
        "kitti-prep/depth-eval-json/1",
        0x3dd91a25b3d56537,
    ),
    (
        "depth-eval: `depth_objects.csv`",
        "kitti-prep/depth-objects/1",
        0xd91a2bd96a08a2d4,
    ),
    (
        "stats: `class_difficulty.csv`",
        "kitti-prep/stats-tables/1",
        0x979db9218d652577,
    ),
    (
        "stats: `depth_bins.csv`",
        "kitti-prep/stats-tables/1",
        0x102a9e45a7c0ef10,
    ),
    (
        "stats: `depth_percentiles.csv`",
        "kitti-prep/stats-tables/1",
        0x9bd2b429b89aaf86,
    ),
    (
        "stats: `formula_cases.csv`",
        "kitti-prep/stats-tables/1",
        0x7a842ab712d34952,
    ),
    (
        "stats: `formula_error.csv`",
        "kitti-prep/stats-tables/1",
        0xa571a0cb94a2987c,
    ),
    (
        "stats: `misalignment.csv`",
        "kitti-prep/stats-tables/1",
        0xc991043f1325a801,
    ),
    (
        "stats: `spread_same_h_H.csv`",
        "kitti-prep/stats-tables/1",
        0x521ff511880340dc,
    ),
    (
        "stats: `summary.csv`",
        "kitti-prep/stats-tables/1",
        0xed4a75ea525a0364,
    ),
    (
        "stats: `--format json`",
        "kitti-prep/stats-json/1",
        0x140aa892a34567f1,
    ),
    (
        "stats: `--format json` `tables`",
        "kitti-prep/stats-json/1",
        0xcd00e5a478697ade,
    ),
    (
        "kitti-train: `model.safetensors` metadata",
        "kitti-train/checkpoint/1",
        0x8daf65bf9fca9a47,
    ),
    (
        "kitti-train: `checkpoints/epoch_NNNN.safetensors` metadata",
        "kitti-train/checkpoint/1",
        0xc9d6b893ad0cc73f,
    ),
    (
        "kitti-train: `best.safetensors` metadata",
        "kitti-train/checkpoint/1",
        0xd6591fcd4b97b85b,
    ),
    (
        "kitti-train: `kitti-train/config` metadata",
        "kitti-train/checkpoint/1",
        0xec6cd180d00de25c,
    ),
    (
        "kitti-train: `log.csv`",
        "kitti-train/log/1",
        0x50569fe3d25a21d1,
    ),
    (
        "kitti-train: `predict --depth-at-gt`",
        "kitti-train/depth-at-gt/1",
        0xe03be8d938b35465,
    ),
    // 2026-12-22: kitti-prep/targets/2 (`options.dataset`, the profile).
    (
        "targets: `manifest.json`",
        "kitti-prep/targets/2",
        0x6e139fe6f373fd36,
    ),
    (
        "targets: `manifest.json` `options`",
        "kitti-prep/targets/2",
        0xfe62de070e13b8f8,
    ),
    (
        "targets: `manifest.json` `arrays[]`",
        "kitti-prep/targets/2",
        0xa3f8b94c837a1675,
    ),
    (
        "targets: `manifest.json` `augment`",
        "kitti-prep/targets/2",
        0x913b3db31ab5842a,
    ),
    (
        "targets: `manifest.json` `augment.samples[]`",
        "kitti-prep/targets/2",
        0x47f1fb76c652b1d7,
    ),
    (
        "targets: the arrays (`arrays[].name`, a `NAME.npy` each)",
        "kitti-prep/targets/2",
        0xbf3cbe7870c235f8,
    ),
    (
        "targets: `objects.csv`",
        "kitti-prep/targets/2",
        0x55c74ca36e92682,
    ),
];

/// The text between `` ` `` pairs, in order.
fn backticked(s: &str) -> Vec<String> {
    s.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The sections of docs/formats.md's "Format versions".
pub fn read_sections(doc: &Path) -> Vec<Section> {
    let text = std::fs::read_to_string(doc).unwrap_or_else(|e| panic!("{}: {e}", doc.display()));
    let start = text
        .find("\n## Format versions\n")
        .unwrap_or_else(|| panic!("{}: no \"## Format versions\" section", doc.display()));
    let body = &text[start + 1..];
    let body = &body[..body[3..].find("\n## ").map_or(body.len(), |i| i + 3)];
    let mut sections: Vec<Section> = Vec::new();
    for line in body.lines() {
        if let Some(title) = line.strip_prefix("### ") {
            sections.push(Section {
                title: title.trim().to_string(),
                version: String::new(),
                ordered: false,
                keys: Vec::new(),
                extra: BTreeMap::new(),
            });
            continue;
        }
        let Some(section) = sections.last_mut() else {
            continue;
        };
        if let Some(rest) = line.strip_prefix("- version: ") {
            let v = backticked(rest);
            assert!(!v.is_empty(), "{}: no `version` in {line:?}", section.title);
            section.version = v[0].clone();
        } else if let Some(rest) = line.strip_prefix("- keys: ") {
            section.keys = backticked(rest);
        } else if let Some(rest) = line.strip_prefix("- columns: ") {
            section.ordered = true;
            section.keys = backticked(rest);
        } else if let Some(rest) = line.strip_prefix("- with ") {
            let (flag, keys) = rest
                .split_once(" also: ")
                .unwrap_or_else(|| panic!("{}: {line:?} has no \" also: \"", section.title));
            let flag = backticked(flag);
            assert_eq!(flag.len(), 1, "{}: {line:?}", section.title);
            section.extra.insert(flag[0].clone(), backticked(keys));
        }
    }
    for s in &sections {
        assert!(!s.version.is_empty(), "{}: no \"- version:\" line", s.title);
    }
    assert!(
        !sections.is_empty(),
        "{}: no sections in \"Format versions\"",
        doc.display()
    );
    sections
}

/// FNV-1a (64 bits) of a section's version and key lists: what [`PINNED`]
/// records.
pub fn fingerprint(s: &Section) -> u64 {
    let mut text = format!(
        "{}\n{}\n",
        s.version,
        if s.ordered { "columns" } else { "keys" }
    );
    let mut keys = s.keys.clone();
    if !s.ordered {
        keys.sort();
    }
    text += &keys.join("\n");
    for (flag, extra) in &s.extra {
        let mut extra = extra.clone();
        if !s.ordered {
            extra.sort();
        }
        text += &format!("\n{flag}: {}", extra.join(" "));
    }
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// `keys` as compared: in order for CSV columns, sorted for JSON keys.
fn normalised(keys: &[String], ordered: bool) -> Vec<String> {
    let mut keys = keys.to_vec();
    if !ordered {
        keys.sort();
    }
    keys
}

fn difference(documented: &[String], written: &[String]) -> String {
    let missing: Vec<_> = documented.iter().filter(|k| !written.contains(k)).collect();
    let new: Vec<_> = written.iter().filter(|k| !documented.contains(k)).collect();
    format!("documented {documented:?}, written {written:?} (not written: {missing:?}; not documented: {new:?})")
}

/// Every disagreement between the document's `sections`, what the
/// commands wrote (`observed`, by section title), [`PINNED`] and the
/// changelog's text.
pub fn disagreements(
    sections: &[Section],
    observed: &BTreeMap<String, Observed>,
    changelog: &str,
) -> Vec<String> {
    let mut out = Vec::new();
    for title in observed.keys() {
        if !sections.iter().any(|s| &s.title == title) {
            out.push(format!(
                "{title}: written but not documented in docs/formats.md, \"Format versions\""
            ));
        }
    }
    for s in sections {
        let Some(seen) = observed.get(&s.title) else {
            out.push(format!(
                "{}: documented in docs/formats.md but no command wrote it",
                s.title
            ));
            continue;
        };
        if let Some(v) = &seen.version {
            if *v != s.version {
                out.push(format!(
                    "{}: the file says version {v}, docs/formats.md {}",
                    s.title, s.version
                ));
            }
        }
        let (doc, written) = (
            normalised(&s.keys, s.ordered),
            normalised(&seen.keys, s.ordered),
        );
        if doc != written {
            out.push(format!("{}: {}", s.title, difference(&doc, &written)));
        }
        let flags: std::collections::BTreeSet<&String> =
            s.extra.keys().chain(seen.extra.keys()).collect();
        for flag in flags {
            let doc = normalised(s.extra.get(flag).map_or(&[][..], |v| v), s.ordered);
            let written = normalised(seen.extra.get(flag).map_or(&[][..], |v| v), s.ordered);
            if doc != written {
                out.push(format!(
                    "{}: with {flag}: {}",
                    s.title,
                    difference(&doc, &written)
                ));
            }
        }
        let print = fingerprint(s);
        match PINNED
            .iter()
            .find(|(t, v, _)| *t == s.title && *v == s.version)
        {
            None => out.push(format!(
                "{}: version {} has no pinned key list: a new version (or format) needs a line in \
                 CHANGELOG.md and the row (\"{}\", \"{}\", {print:#x}) in PINNED \
                 (tests/it/format_doc.rs)",
                s.title, s.version, s.title, s.version
            )),
            Some((_, _, pinned)) if *pinned != print => out.push(format!(
                "{}: the keys documented for {} are not the ones that version was released with \
                 (pinned {pinned:#x}, now {print:#x}): a change of keys needs a new version, a line \
                 in CHANGELOG.md and a new PINNED row",
                s.title, s.version
            )),
            Some(_) => {}
        }
        if !changelog.contains(&s.version) {
            out.push(format!(
                "{}: CHANGELOG.md does not name version {}",
                s.title, s.version
            ));
        }
    }
    out
}

/// The keys of a JSON object, in the file's order (`None` for a value
/// that is not an object).
pub fn json_keys(v: &serde_json::Value) -> Option<Vec<String>> {
    v.as_object().map(|m| m.keys().cloned().collect())
}

/// Records what the runs of one section wrote: `runs` are (flag, keys)
/// with `""` for the plain run, `None` where that run has no such part.
/// The keys are those of the first run that has the part; a later run's
/// extra keys go under its flag.
pub fn observe(version: Option<&str>, runs: &[(&str, Option<Vec<String>>)]) -> Observed {
    let mut obs = Observed {
        version: version.map(str::to_string),
        ..Observed::default()
    };
    let mut base: Option<&Vec<String>> = None;
    for (flag, keys) in runs {
        let Some(keys) = keys else { continue };
        match base {
            None => {
                obs.keys = keys.clone();
                base = Some(keys);
            }
            Some(b) => {
                let extra: Vec<String> = keys.iter().filter(|k| !b.contains(k)).cloned().collect();
                let gone: Vec<String> = b
                    .iter()
                    .filter(|k| !keys.contains(k))
                    .map(|k| format!("(without {k})"))
                    .collect();
                if !extra.is_empty() || !gone.is_empty() {
                    obs.extra
                        .insert((*flag).to_string(), extra.into_iter().chain(gone).collect());
                }
            }
        }
    }
    obs
}
