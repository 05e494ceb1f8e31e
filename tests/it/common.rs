//! Shared helpers of the integration tests: run the real binary, build
//! datasets in temporary folders, compare label files token by token, find
//! the shared KITTI data.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

pub const BIN: &str = env!("CARGO_BIN_EXE_kitti-prep");

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The committed fixture dataset (frames 000000..000005 with images).
pub fn fixtures() -> PathBuf {
    repo().join("fixtures/kitti")
}

/// The shared KITTI root, `../shared/kitti` beside the repository, when it
/// holds `training/label_2`. Otherwise the test that asked skips: a note
/// `skipping <what>` on stderr and `None`. With `KITTI_PREP_REQUIRE_SHARED`
/// set (CI sets it to 1) a missing root fails the test instead, so that
/// the full-data tests cannot skip silently there.
pub fn shared_kitti(what: &str) -> Option<PathBuf> {
    let root = repo().join("../shared/kitti");
    if root.join("training/label_2").is_dir() {
        return Some(root);
    }
    let required =
        std::env::var_os("KITTI_PREP_REQUIRE_SHARED").is_some_and(|v| !v.is_empty() && v != "0");
    assert!(
        !required,
        "KITTI_PREP_REQUIRE_SHARED is set but {} has no training/label_2: \
         the shared KITTI data is required for {what}",
        root.display()
    );
    eprintln!(
        "note: {} not found, skipping {what} (set KITTI_PREP_REQUIRE_SHARED=1 to fail instead)",
        root.join("training/label_2").display()
    );
    None
}

/// The frame ids of the fixture dataset.
pub fn fixture_ids() -> Vec<String> {
    (0..6).map(|i| format!("{i:06}")).collect()
}

/// What a run of the binary left behind.
#[derive(Debug)]
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
    pub command: String,
}

impl Run {
    /// Fails with the whole output unless the exit code is `code`.
    pub fn expect_code(&self, code: i32) -> &Self {
        assert_eq!(
            self.code, code,
            "`{}` exited {} instead of {code}\n--- stdout\n{}\n--- stderr\n{}",
            self.command, self.code, self.stdout, self.stderr
        );
        self
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.stdout).unwrap_or_else(|e| {
            panic!(
                "`{}` did not print JSON ({e}):\n{}",
                self.command, self.stdout
            )
        })
    }
}

/// Runs kitti-prep with `args` and checks that it did not panic.
pub fn run<I, S>(args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let args: Vec<_> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let out = Command::new(BIN)
        .args(&args)
        .output()
        .expect("kitti-prep runs");
    let command = std::iter::once("kitti-prep".to_string())
        .chain(args.iter().map(|a| a.to_string_lossy().into_owned()))
        .collect::<Vec<_>>()
        .join(" ");
    let run = Run {
        // A signal (no code) is never an expected outcome.
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        command,
    };
    assert!(
        !run.stderr.contains("panicked") && !run.stdout.contains("panicked"),
        "`{}` panicked:\n{}",
        run.command,
        run.stderr
    );
    run
}

/// A file of the fixture dataset, hard-linked when possible (the PNGs are
/// large and never written), else copied.
pub fn link_or_copy(from: &Path, to: &Path) {
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to).unwrap_or_else(|e| panic!("copy {}: {e}", from.display()));
    }
}

/// Builds `root/training/{label_2,calib,image_2}` from fixture frames
/// `ids`: labels and calibs copied (tests may edit them), images linked.
pub fn fixture_dataset(root: &Path, ids: &[&str]) {
    let src = fixtures().join("training");
    let dst = root.join("training");
    for dir in ["label_2", "calib", "image_2"] {
        std::fs::create_dir_all(dst.join(dir)).unwrap();
    }
    for id in ids {
        for dir in ["label_2", "calib"] {
            let name = format!("{id}.txt");
            std::fs::copy(src.join(dir).join(&name), dst.join(dir).join(&name)).unwrap();
        }
        let png = format!("{id}.png");
        link_or_copy(
            &src.join("image_2").join(&png),
            &dst.join("image_2").join(&png),
        );
    }
}

/// Every file under `dir` (recursively) with its bytes, sorted by path.
pub fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

/// Names of the entries of `dir`, sorted (hidden files included).
pub fn dir_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The lines of a file, each with its terminator (`\n`; a `\r` before it
/// stays part of the line's content).
pub fn lines_with_ends(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'\n' {
            out.push(&bytes[start..=i]);
            start = i + 1;
        }
    }
    if start < bytes.len() {
        out.push(&bytes[start..]);
    }
    out
}

/// Byte spans of the whitespace-separated tokens of a line.
pub fn token_spans(line: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, &b) in line.iter().enumerate() {
        let ws = b.is_ascii_whitespace() || b == b'\x0b';
        match (ws, start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, line.len()));
    }
    spans
}

/// `-?digits.dd`: a coordinate as fix-boxes writes it.
pub fn is_two_decimals(token: &str) -> bool {
    let t = token.strip_prefix('-').unwrap_or(token);
    let Some((int, frac)) = t.split_once('.') else {
        return false;
    };
    !int.is_empty()
        && int.bytes().all(|b| b.is_ascii_digit())
        && frac.len() == 2
        && frac.bytes().all(|b| b.is_ascii_digit())
        && token != "-0.00"
}

/// Index of the first 2D box token (`x1 y1 x2 y2`) in a label line.
pub const BOX: usize = 4;

/// Checks a fix-boxes output file against its input: the same lines with
/// the same terminators; DontCare, blank and non-object lines byte for
/// byte; in object lines every byte outside the four box tokens identical
/// and each box token written with two decimals. Returns how many box
/// tokens differ from the input.
pub fn assert_only_boxes_changed(input: &[u8], output: &[u8], what: &str) -> usize {
    let (a, b) = (lines_with_ends(input), lines_with_ends(output));
    assert_eq!(a.len(), b.len(), "{what}: line count changed");
    let mut changed = 0;
    for (n, (la, lb)) in a.iter().zip(&b).enumerate() {
        let ctx = format!("{what}:{}", n + 1);
        let ta = token_spans(la);
        let first = ta.first().map(|&(s, e)| &la[s..e]);
        let is_object = (ta.len() == 15 || ta.len() == 16) && first != Some(b"DontCare".as_slice());
        if !is_object {
            assert_eq!(
                la,
                lb,
                "{ctx}: line must be byte-identical:\n  in:  {:?}\n  out: {:?}",
                String::from_utf8_lossy(la),
                String::from_utf8_lossy(lb)
            );
            continue;
        }
        let tb = token_spans(lb);
        assert_eq!(ta.len(), tb.len(), "{ctx}: token count changed");
        // The input line with its box tokens replaced by the output's must
        // be the output line, byte for byte: nothing else moved.
        let mut expected = Vec::new();
        let mut copied = 0;
        for k in BOX..BOX + 4 {
            let (s, e) = ta[k];
            expected.extend_from_slice(&la[copied..s]);
            let (os, oe) = tb[k];
            let token = std::str::from_utf8(&lb[os..oe]).unwrap();
            assert!(
                is_two_decimals(token),
                "{ctx}: box token {token:?} not written with two decimals"
            );
            expected.extend_from_slice(token.as_bytes());
            if la[s..e] != lb[os..oe] {
                changed += 1;
            }
            copied = e;
        }
        expected.extend_from_slice(&la[copied..]);
        assert_eq!(
            expected.as_slice(),
            *lb,
            "{ctx}: bytes outside the box tokens changed:\n  in:  {:?}\n  out: {:?}",
            String::from_utf8_lossy(la),
            String::from_utf8_lossy(lb)
        );
    }
    changed
}

/// A result folder of a label folder's lines with score 0.9 (every
/// `.txt`), for `eval`: the 16th field of a ground-truth line is not a
/// score everywhere (Waymo's lidar points), so it is replaced, and a
/// 2D-only row (no 3D box) is no detection.
pub fn labels_as_results(label_dir: &Path, out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    let mut files: Vec<PathBuf> = std::fs::read_dir(label_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "txt"))
        .collect();
    files.sort();
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = String::new();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let n = line.split_whitespace().count();
            let fields: Vec<&str> = line.split_whitespace().take(15).collect();
            assert!(n >= 15, "{line}");
            if fields[8..11]
                .iter()
                .all(|v| v.parse::<f64>().unwrap() <= 0.0)
            {
                continue;
            }
            lines.push_str(&fields.join(" "));
            lines.push_str(" 0.9\n");
        }
        std::fs::write(out.join(path.file_name().unwrap()), lines).unwrap();
    }
}
