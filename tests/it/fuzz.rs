//! Seeded mutation fuzzing of the parsers and of every subcommand, on the
//! fixture dataset and the bad-input corpus (`fixtures/kitti`,
//! `fixtures/bad`). Stable Rust, no fuzzing crate: a SplitMix64 generator
//! picks a seed file and one to three mutation operators per case, so a
//! case is a pure function of (seed, kind, index) and reproduces alone.
//!
//! - `fuzz_parsers`: label, calib, split, size-table and PNG-header parsers
//!   in process, under `catch_unwind`: no panic, and each parser's own
//!   invariants (a label rewrite with no boxes gives back the input bytes,
//!   a rewrite of every box changes nothing but the box tokens, an accepted
//!   P2 is a camera matrix, accepted split ids are the file's tokens, ...).
//! - `fuzz_commands`: a temporary copy of the fixture frames where ONE input
//!   is mutated (frame 000001's label, calib or PNG, a split file, an image
//!   size table or `--image-size`), then `validate`, `fix-boxes`, `targets`,
//!   `stats`, `eval` and (every few cases) `show` as subprocesses: exit code
//!   0, 1 or 2, no panic, no signal, no hang (killed after a timeout), every
//!   error line names a file, the inputs byte-identical afterwards, and no
//!   good frame lost (fix-boxes writes the untouched frames exactly as in a
//!   clean run, targets lists them in `frames`, stats and show read them).
//!
//! Bounded by `KITTI_PREP_FUZZ_CASES` (`PARSER,COMMAND`, or `PARSER` alone
//! for PARSER/10 command cases) and seeded by `KITTI_PREP_FUZZ_SEED`; see
//! docs/fuzz.md for the operators, the other variables and what the
//! campaigns found.

use std::collections::{BTreeMap, BTreeSet};
use std::ffi::OsString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use kitti_prep::geometry::Rect;
use kitti_prep::kitti::calib::{parse_calib, MAX_P2_ENTRY};
use kitti_prep::kitti::dataset::{check_frame_id, parse_size, parse_size_table, split_ids};
use kitti_prep::kitti::label::{
    format_coord, parse_labels, rewrite_boxes, LineContent, ScoreField, BOX_FIELD,
};
use kitti_prep::kitti::png::png_size;
use kitti_prep::problem::Severity;

use crate::common::{fixture_ids, fixtures, is_two_decimals, lines_with_ends, repo, token_spans};

// ---------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------

const DEFAULT_SEED: u64 = 1;
/// Sized so that the module stays well under two minutes in the debug
/// build on two shared cores (docs/fuzz.md has the measured times).
const DEFAULT_PARSER_CASES: usize = 3000;
const DEFAULT_COMMAND_CASES: usize = 48;
/// `show` decodes and encodes a full-size PNG: it runs on every
/// `SHOW_EVERY`-th command case only.
const SHOW_EVERY: usize = 6;
/// Most lines `line_flood` adds in parser cases, in command cases, and in
/// command cases that run show.
const PARSER_FLOOD_MAX: usize = 20_000;
const FLOOD_MAX: usize = 5_000;
const SHOW_FLOOD_MAX: usize = 1_500;
/// A command running longer than this is a hang.
const DEFAULT_TIMEOUT_S: u64 = 30;
/// Address-space limit of every command: a runaway allocation aborts the
/// command (a failure the harness reports) instead of taking the machine.
const MEMORY_LIMIT_BYTES: u64 = 4 << 30;
/// The frame a command case mutates; the others must come through.
const CASE_FRAME: &str = "000001";
/// Largest canvas (pixels) `show` is given outside `KITTI_PREP_FUZZ_KNOWN`
/// (known bug 1 in docs/fuzz.md: a larger blank canvas aborts or panics).
const SHOW_MAX_CANVAS_PIXELS: u64 = 50_000_000;

#[derive(Debug, Clone)]
struct Config {
    seed: u64,
    parser_cases: usize,
    command_cases: usize,
    only: Option<usize>,
    known: bool,
    verbose: bool,
    timeout: Duration,
}

fn env_str(name: &str) -> Option<String> {
    std::env::var(name).ok().filter(|v| !v.trim().is_empty())
}

fn env_num<T: std::str::FromStr>(name: &str, value: &str) -> T {
    value
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("{name}={value:?} is not a number"))
}

fn config() -> Config {
    let seed = env_str("KITTI_PREP_FUZZ_SEED")
        .map(|v| env_num("KITTI_PREP_FUZZ_SEED", &v))
        .unwrap_or(DEFAULT_SEED);
    let (parser_cases, command_cases) = match env_str("KITTI_PREP_FUZZ_CASES") {
        None => (DEFAULT_PARSER_CASES, DEFAULT_COMMAND_CASES),
        Some(v) => match v.split_once(',') {
            Some((p, c)) => (
                env_num("KITTI_PREP_FUZZ_CASES", p),
                env_num("KITTI_PREP_FUZZ_CASES", c),
            ),
            None => {
                let p: usize = env_num("KITTI_PREP_FUZZ_CASES", &v);
                (p, p.div_ceil(10))
            }
        },
    };
    Config {
        seed,
        parser_cases,
        command_cases,
        only: env_str("KITTI_PREP_FUZZ_ONLY").map(|v| env_num("KITTI_PREP_FUZZ_ONLY", &v)),
        known: env_str("KITTI_PREP_FUZZ_KNOWN").map_or(true, |v| v != "0"),
        verbose: env_str("KITTI_PREP_FUZZ_VERBOSE").is_some_and(|v| v != "0"),
        timeout: Duration::from_secs(
            env_str("KITTI_PREP_FUZZ_TIMEOUT")
                .map(|v| env_num("KITTI_PREP_FUZZ_TIMEOUT", &v))
                .unwrap_or(DEFAULT_TIMEOUT_S),
        ),
    }
}

impl Config {
    fn cases(&self, n: usize) -> Vec<usize> {
        match self.only {
            Some(i) => vec![i],
            None => (0..n).collect(),
        }
    }

    fn repro(&self, test: &str, index: usize) -> String {
        format!(
            "KITTI_PREP_FUZZ_SEED={} KITTI_PREP_FUZZ_ONLY={index}{} \
             cargo test -p kitti-prep --test it fuzz::{test} -- --nocapture",
            self.seed,
            if self.known {
                " KITTI_PREP_FUZZ_KNOWN=1"
            } else {
                ""
            }
        )
    }
}

// ---------------------------------------------------------------------------
// Random numbers
// ---------------------------------------------------------------------------

/// SplitMix64: tiny, fast and good enough to pick mutations.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    /// The generator of one case: its own stream, so that case `index`
    /// reproduces without running the ones before it.
    fn for_case(seed: u64, stream: u64, index: usize) -> Rng {
        let mut r = Rng(seed
            ^ stream.wrapping_mul(0xA076_1D64_78BD_642F)
            ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        r.next();
        r
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        assert!(n > 0);
        (self.next() % n as u64) as usize
    }

    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.below(hi - lo + 1)
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// An index drawn with the given weights.
    fn weighted(&mut self, weights: &[usize]) -> usize {
        let mut r = self.below(weights.iter().sum());
        for (i, &w) in weights.iter().enumerate() {
            if r < w {
                return i;
            }
            r -= w;
        }
        unreachable!()
    }
}

// ---------------------------------------------------------------------------
// Corpus
// ---------------------------------------------------------------------------

struct Corpus {
    labels: Vec<(String, Vec<u8>)>,
    /// Result files (labels with a 16th score field): the fixture labels
    /// without DontCare lines, a score appended.
    results: Vec<(String, Vec<u8>)>,
    calibs: Vec<(String, Vec<u8>)>,
    splits: Vec<(String, Vec<u8>)>,
    sizes: Vec<(String, Vec<u8>)>,
    pngs: Vec<(String, Vec<u8>)>,
}

fn files_in(dir: &Path, ext: &str) -> Vec<(String, Vec<u8>)> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let name = p
                .strip_prefix(repo())
                .unwrap_or(&p)
                .to_string_lossy()
                .into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect()
}

/// A result file from a label file: object lines with a score, no DontCare.
fn result_file(label: &[u8]) -> Vec<u8> {
    let text = String::from_utf8_lossy(label);
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.starts_with("DontCare") {
            continue;
        }
        out.push_str(&format!("{line} {:.2}\n", 0.95 - 0.1 * i as f64));
    }
    out.into_bytes()
}

fn corpus() -> &'static Corpus {
    static CORPUS: OnceLock<Corpus> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let kitti = fixtures();
        let bad = repo().join("fixtures/bad");
        let mut labels = files_in(&kitti.join("training/label_2"), "txt");
        let results = labels
            .iter()
            .map(|(n, b)| (format!("{n} (as results)"), result_file(b)))
            .collect();
        labels.extend(files_in(&bad.join("label_2"), "txt"));
        let mut calibs = files_in(&kitti.join("training/calib"), "txt");
        calibs.extend(files_in(&bad.join("calib"), "txt"));
        let mut splits = files_in(&kitti.join("ImageSets"), "txt");
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(bad.join("ImageSets"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        dirs.sort();
        for d in dirs {
            splits.extend(files_in(&d, "txt"));
        }
        let mut pngs = files_in(&kitti.join("training/image_2"), "png");
        pngs.extend(files_in(&bad.join("image_2"), "png"));
        // A clean size table of the fixture frames in both layouts (a bare
        // `frame width height` and image_sizes_derived.tsv's header).
        let mut plain = String::from("# frame\twidth\theight\n");
        let mut derived = String::from("# frame\tdate\tdrive\traw_frame\twidth\theight\n");
        for (name, bytes) in &pngs[..6] {
            let id = Path::new(name).file_stem().unwrap().to_string_lossy();
            let (w, h) = png_size(&bytes[..24]).unwrap();
            plain.push_str(&format!("{id}\t{w}\t{h}\n"));
            derived.push_str(&format!("{id}\t2011_09_26\tdrive\t{id}\t{w}\t{h}\n"));
        }
        let mut sizes = vec![
            ("(fixture sizes)".to_string(), plain.into_bytes()),
            (
                "(fixture sizes, derived layout)".to_string(),
                derived.into_bytes(),
            ),
        ];
        sizes.extend(files_in(&bad.join("sizes"), "tsv"));
        Corpus {
            labels,
            results,
            calibs,
            splits,
            sizes,
            pngs,
        }
    })
}

// ---------------------------------------------------------------------------
// Mutation operators
// ---------------------------------------------------------------------------

/// What an operator may use besides its input.
struct Ctx<'a> {
    /// Files of the same kind, for splicing lines in.
    corpus: &'a [(String, Vec<u8>)],
    /// Most lines `line_flood` may add.
    flood_max: usize,
}

type Op = fn(&mut Rng, &mut Vec<u8>, &Ctx);

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\x0b' | b'\x0c')
}

/// `[start, end)` of every line, without its `\n`.
fn line_ranges(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            out.push((start, i));
            start = i + 1;
        }
    }
    if start < b.len() || out.is_empty() {
        out.push((start, b.len()));
    }
    out
}

/// Absolute token spans of `b[s..e]`.
fn spans_in(b: &[u8], s: usize, e: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = s;
    while i < e {
        while i < e && is_ws(b[i]) {
            i += 1;
        }
        let t = i;
        while i < e && !is_ws(b[i]) {
            i += 1;
        }
        if i > t {
            out.push((t, i));
        }
    }
    out
}

/// Token spans of the lines with at least `min` tokens.
fn lines_with_tokens(b: &[u8], min: usize) -> Vec<Vec<(usize, usize)>> {
    line_ranges(b)
        .into_iter()
        .map(|(s, e)| spans_in(b, s, e))
        .filter(|t| t.len() >= min && !t.is_empty())
        .collect()
}

fn replace(b: &mut Vec<u8>, (s, e): (usize, usize), with: &[u8]) {
    b.splice(s..e, with.iter().copied());
}

const EXTREMES: &[&str] = &[
    "1e20",
    "-1e20",
    "1e308",
    "-1e308",
    "1.8e308",
    "-1.8e308",
    "1e-300",
    "5e-324",
    "-5e-324",
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "-0",
    "-0.0",
    "0",
    "1",
    "-1",
    "-10",
    "-1000",
    "18446744073709551616",
    "-9223372036854775809",
    "4294967296",
    "2147483647",
    "-2147483648",
    "1e6",
    "1000001",
    "",
    "e5",
    "1e",
    "1e+",
    ".",
    "-",
    "+",
    "+1.5",
    ".5",
    "5.",
    "0x1A",
    "1_000",
    "1,5",
    "\u{663}",
    "\u{221e}",
    "\u{feff}1",
    "1\u{a0}2",
    "99999999999999999999999999999999999999999999999999",
    "0.00000000000000000000000000000000000000000000001",
];

/// An extreme token, now and then a very long one.
fn extreme(rng: &mut Rng) -> Vec<u8> {
    if rng.chance(12) {
        let n = rng.range(300, 20_000);
        return match rng.below(4) {
            0 => "9".repeat(n),
            1 => "a".repeat(n),
            2 => format!("1{}", "0".repeat(n)),
            _ => format!("0.{}1", "0".repeat(n)),
        }
        .into_bytes();
    }
    rng.pick(EXTREMES).as_bytes().to_vec()
}

fn op_byte_flip(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    const SPECIAL: &[u8] = b" \n\r\t.-+e09x\0\x7f\x80\xff";
    for _ in 0..rng.range(1, 8) {
        if b.is_empty() {
            b.push(*rng.pick(SPECIAL));
            continue;
        }
        let i = rng.below(b.len());
        b[i] = match rng.below(3) {
            0 => b[i] ^ (1 << rng.below(8)),
            1 => *rng.pick(SPECIAL),
            _ => rng.next() as u8,
        };
    }
}

fn op_extreme_token(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let toks = spans_in(b, 0, b.len());
    if toks.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let t = *rng.pick(&toks);
    let with = extreme(rng);
    replace(b, t, &with);
}

/// An extreme value in one numeric field (1..) of a line, keeping the type.
fn op_extreme_field(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 2);
    if lines.is_empty() {
        return op_extreme_token(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let t = line[rng.range(1, line.len() - 1)];
    let with = extreme(rng);
    replace(b, t, &with);
}

fn op_field_insert(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let at = line[rng.below(line.len())].1;
    let tok = if rng.chance(50) {
        format!("{:.2}", rng.below(2000) as f64 / 7.0).into_bytes()
    } else {
        extreme(rng)
    };
    let mut with = vec![b' '];
    with.extend(tok);
    replace(b, (at, at), &with);
}

fn op_field_delete(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let k = rng.below(line.len());
    let (s, e) = line[k];
    let s = if k > 0 { line[k - 1].1 } else { s };
    replace(b, (s, e), b"");
}

/// A line made exactly 14, 15, 16 or 17 fields long.
fn op_field_count(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let line = rng.pick(&lines).clone();
    let want = *rng.pick(&[14usize, 15, 16, 17]);
    let n = line.len();
    if want < n {
        replace(b, (line[want - 1].1, line[n - 1].1), b"");
    } else {
        let pad: Vec<u8> = (n..want).flat_map(|_| b" 0.50".iter().copied()).collect();
        let at = line[n - 1].1;
        replace(b, (at, at), &pad);
    }
}

/// The byte offset after the `\n` of line `k`, or the end.
fn after_line(b: &[u8], k: usize) -> usize {
    let (_, e) = line_ranges(b)[k];
    (e + 1).min(b.len())
}

fn line_bytes(b: &[u8], k: usize) -> Vec<u8> {
    let (s, e) = line_ranges(b)[k];
    let mut v = b[s..e].to_vec();
    v.push(b'\n');
    v
}

fn op_line_dup(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let k = rng.below(line_ranges(b).len());
    let line = line_bytes(b, k);
    let times = rng.range(1, 3);
    let at = after_line(b, k);
    let mut with = Vec::new();
    if at == b.len() && !b.ends_with(b"\n") && !b.is_empty() {
        with.push(b'\n');
    }
    for _ in 0..times {
        with.extend_from_slice(&line);
    }
    replace(b, (at, at), &with);
}

/// Thousands of copies of one line.
fn op_line_flood(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let k = rng.below(line_ranges(b).len());
    let line = line_bytes(b, k);
    let times = rng.range(1000.min(ctx.flood_max), ctx.flood_max);
    let mut with = Vec::with_capacity(line.len() * times);
    if !b.ends_with(b"\n") && !b.is_empty() {
        with.push(b'\n');
    }
    for _ in 0..times {
        with.extend_from_slice(&line);
    }
    b.extend(with);
}

fn op_line_delete(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let ranges = line_ranges(b);
    let k = rng.below(ranges.len());
    let (s, _) = ranges[k];
    let e = after_line(b, k);
    replace(b, (s, e), b"");
}

/// The file cut at a random byte (an interrupted copy).
fn op_truncate(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    if !b.is_empty() {
        let at = rng.below(b.len());
        b.truncate(at);
    }
}

fn op_line_ends(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let lf: Vec<u8> = String::from_utf8_lossy(b)
        .replace("\r\n", "\n")
        .into_bytes();
    let lf = if std::str::from_utf8(b).is_ok() {
        lf
    } else {
        b.clone()
    };
    *b = match rng.below(6) {
        0 => lf
            .iter()
            .flat_map(|&c| {
                if c == b'\n' {
                    vec![b'\r', b'\n']
                } else {
                    vec![c]
                }
            })
            .collect(),
        1 => lf,
        2 => lf
            .iter()
            .map(|&c| if c == b'\n' { b'\r' } else { c })
            .collect(),
        3 => {
            let mut v = lf;
            while v.ends_with(b"\n") || v.ends_with(b"\r") {
                v.pop();
            }
            v
        }
        4 => {
            let mut v = lf;
            let at = after_line(&v, rng.below(line_ranges(&v).len()));
            let blank = *rng.pick(&[b"\n".as_slice(), b"\n\n\n", b"  \t\n", b"\r\n"]);
            replace(&mut v, (at, at), blank);
            v
        }
        _ => {
            let mut v = b.clone();
            if !v.is_empty() {
                let at = rng.below(v.len());
                replace(&mut v, (at, at), b"\r");
            }
            v
        }
    };
}

fn op_whitespace(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let with = *rng.pick(&[
        b"\t".as_slice(),
        b"  ",
        b" \t ",
        b"\x0b",
        b"\x0c",
        "\u{a0}".as_bytes(),
        "\u{3000}".as_bytes(),
    ]);
    let every = rng.chance(50);
    let spaces: Vec<usize> = (0..b.len()).filter(|&i| b[i] == b' ').collect();
    if spaces.is_empty() {
        let mut v = with.to_vec();
        v.append(b);
        *b = v;
        return;
    }
    let chosen: Vec<usize> = if every {
        spaces
    } else {
        vec![*rng.pick(&spaces)]
    };
    for &i in chosen.iter().rev() {
        replace(b, (i, i + 1), with);
    }
}

fn op_bom(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    match rng.below(4) {
        0 => {
            let mut v = b"\xef\xbb\xbf".to_vec();
            v.append(b);
            *b = v;
        }
        1 => {
            // UTF-16 LE with its mark, as PowerShell's `>` writes.
            let text = String::from_utf8_lossy(b).into_owned();
            let mut v = vec![0xff, 0xfe];
            for u in text.encode_utf16() {
                v.extend_from_slice(&u.to_le_bytes());
            }
            *b = v;
        }
        2 => {
            let text = String::from_utf8_lossy(b).into_owned();
            let mut v = vec![0xfe, 0xff];
            for u in text.encode_utf16() {
                v.extend_from_slice(&u.to_be_bytes());
            }
            *b = v;
        }
        _ => {
            let at = line_ranges(b)[rng.below(line_ranges(b).len())].0;
            replace(b, (at, at), b"\xef\xbb\xbf");
        }
    }
}

fn op_nul(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    for _ in 0..rng.range(1, 3) {
        let at = rng.below(b.len() + 1);
        replace(b, (at, at), b"\0");
    }
}

fn op_non_utf8(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let with: Vec<u8> = match rng.below(4) {
        0 => vec![0x80 | rng.next() as u8],
        1 => b"\xc0\xaf".to_vec(),
        2 => b"\xed\xa0\x80".to_vec(),
        _ => b"Stra\xdfe".to_vec(),
    };
    let at = rng.below(b.len() + 1);
    replace(b, (at, at), &with);
}

fn op_splice(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let (_, other) = rng.pick(ctx.corpus);
    let k = rng.below(line_ranges(other).len());
    let line = line_bytes(other, k);
    let at = after_line(b, rng.below(line_ranges(b).len()));
    let mut with = Vec::new();
    if at == b.len() && !b.is_empty() && !b.ends_with(b"\n") {
        with.push(b'\n');
    }
    with.extend(line);
    replace(b, (at, at), &with);
}

fn op_empty(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    *b = rng
        .pick(&[b"".as_slice(), b" ", b"\n", b"\n\n\n", b"\r\n", b"\t \t\n"])
        .to_vec();
}

/// One very long line, often without a final newline.
fn op_huge_line(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let n = rng.range(1_000, 100_000);
    let unit = *rng.pick(&[b"9".as_slice(), b"a", b" ", b"1.0 ", b"Car "]);
    if !b.is_empty() && !b.ends_with(b"\n") {
        b.push(b'\n');
    }
    for _ in 0..n / unit.len() {
        b.extend_from_slice(unit);
    }
    if rng.chance(30) {
        b.push(b'\n');
    }
}

/// A numeric token written another way.
fn op_number_format(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let toks: Vec<(usize, usize)> = spans_in(b, 0, b.len())
        .into_iter()
        .filter(|&(s, e)| std::str::from_utf8(&b[s..e]).is_ok_and(|t| t.parse::<f64>().is_ok()))
        .collect();
    if toks.is_empty() {
        return op_extreme_token(rng, b, ctx);
    }
    let t = *rng.pick(&toks);
    let tok = String::from_utf8_lossy(&b[t.0..t.1]).into_owned();
    let with = match rng.below(8) {
        0 => format!("{tok}e0"),
        1 => format!("+{tok}"),
        2 => format!("{}{tok}", "0".repeat(rng.range(1, 60))),
        3 => format!("{tok}{}", "0".repeat(rng.range(1, 60))),
        4 => tok.replace('.', ","),
        5 => format!("{tok}f"),
        6 => format!("-{tok}"),
        _ => format!("{tok}{}1", "0".repeat(rng.range(300, 2000))),
    };
    replace(b, t, with.as_bytes());
}

const CLASSES: &[&str] = &[
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "Tram",
    "Misc",
    "DontCare",
    "car",
    "CAR",
    "dontcare",
    "Person sitting",
    "Bus",
    "Pedestrain",
    "Cyclist\u{200b}",
    "Ca r",
    "0",
    "Car,",
    "Stra\u{df}enbahn",
    "\u{feff}Car",
    "-1",
];

fn op_class_name(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let t = rng.pick(&lines)[0];
    let with = rng.pick(CLASSES).as_bytes().to_vec();
    replace(b, t, &with);
}

/// `x1`/`x2` or `y1`/`y2` of a line swapped.
fn op_swap_box(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, BOX_FIELD + 4);
    if lines.is_empty() {
        return op_field_insert(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let k = BOX_FIELD + rng.below(2);
    let (a, c) = (line[k], line[k + 2]);
    let (ta, tc) = (b[a.0..a.1].to_vec(), b[c.0..c.1].to_vec());
    replace(b, c, &ta);
    replace(b, a, &tc);
}

/// h, w or l of a line negated.
fn op_negative_size(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 11);
    if lines.is_empty() {
        return op_field_insert(rng, b, ctx);
    }
    let t = rng.pick(&lines)[rng.range(8, 10)];
    if b[t.0] == b'-' {
        replace(b, (t.0, t.0 + 1), b"");
    } else {
        replace(b, (t.0, t.0), b"-");
    }
}

/// DontCare's sentinels on an object, or a DontCare with an object's values.
fn op_dontcare(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 15);
    if lines.is_empty() {
        return op_class_name(rng, b, ctx);
    }
    let line = rng.pick(&lines).clone();
    if rng.chance(50) {
        replace(b, line[0], b"DontCare");
    } else {
        let sentinels = ["-1", "-1", "-10"];
        let tail = ["-1", "-1", "-1", "-1000", "-1000", "-1000", "-10"];
        for (k, v) in (8..15).zip(tail).rev() {
            replace(b, line[k], v.as_bytes());
        }
        for (k, v) in (1..4).zip(sentinels).rev() {
            replace(b, line[k], v.as_bytes());
        }
    }
}

/// An object made valid but extreme: its position or size scaled by a
/// huge or tiny factor, a degenerate 2D box, a depth at the near plane, an
/// angle at +-pi, or the object at the camera centre.
fn op_object_scale(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 15);
    if lines.is_empty() {
        return op_extreme_field(rng, b, ctx);
    }
    let line = rng.pick(&lines).clone();
    let tok = |b: &[u8], k: usize| -> f64 {
        std::str::from_utf8(&b[line[k].0..line[k].1])
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(1.0)
    };
    let factor: f64 = *rng.pick(&[1e-300, 1e-12, 1e-3, 1e3, 1e6, 1e12, 1e20, 1e150, 1e300]);
    let mut set: Vec<(usize, String)> = match rng.below(7) {
        // x, y, z scaled together: the object projects to the same place.
        0 => (11..14)
            .map(|k| (k, format!("{}", tok(b, k) * factor)))
            .collect(),
        1 => (8..11)
            .map(|k| (k, format!("{}", tok(b, k) * factor)))
            .collect(),
        2 => {
            let (k, j) = if rng.chance(50) { (4, 6) } else { (5, 7) };
            vec![(
                j,
                String::from_utf8_lossy(&b[line[k].0..line[k].1]).into_owned(),
            )]
        }
        3 => vec![(
            13,
            rng.pick(&[
                "0.1",
                "0.1000001",
                "0.05",
                "1e-9",
                "5e-324",
                "2",
                "65",
                "65.0001",
            ])
            .to_string(),
        )],
        4 => {
            let a = rng
                .pick(&["3.14159265", "-3.14159265", "3.1416", "0"])
                .to_string();
            vec![(3, a.clone()), (14, a)]
        }
        5 => vec![(11, "0".into()), (12, "0".into()), (13, "0".into())],
        _ => vec![
            (4, "0".into()),
            (5, "0".into()),
            (6, rng.pick(&["1241", "1241.99", "0", "1e-300"]).to_string()),
            (7, rng.pick(&["374", "0", "1e-300"]).to_string()),
        ],
    };
    set.sort_by_key(|(k, _)| std::cmp::Reverse(*k));
    for (k, v) in set {
        replace(b, line[k], v.as_bytes());
    }
}

/// Calib: a key renamed, its colon lost, or another known key.
fn op_key_change(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let t = rng.pick(&lines)[0];
    let with = *rng.pick(&[
        "P0:",
        "P1:",
        "P2:",
        "P3:",
        "R0_rect:",
        "Tr_velo_to_cam:",
        "Tr_imu_to_velo:",
        "p2:",
        "P2",
        "P2::",
        "P 2:",
        "P4:",
        "P_rect_02:",
        "R_rect",
        "Tr_velo_cam",
        ":",
        "",
        "P2:P2:",
        "\u{feff}P2:",
        "P2:1e308",
    ]);
    replace(b, t, with.as_bytes());
}

/// Calib: a matrix given 0, 9, 11, 12 or 13 values.
fn op_value_count(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    op_field_count_to(rng, b, ctx, &[1, 10, 12, 13, 14]);
}

fn op_field_count_to(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx, counts: &[usize]) {
    let lines = lines_with_tokens(b, 1);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let line = rng.pick(&lines).clone();
    let want = *rng.pick(counts);
    let n = line.len();
    if want < n {
        replace(b, (line[want - 1].1, line[n - 1].1), b"");
    } else {
        let pad: Vec<u8> = (n..want).flat_map(|_| b" 1.0".iter().copied()).collect();
        let at = line[n - 1].1;
        replace(b, (at, at), &pad);
    }
}

/// Calib: a P2 that is not a camera (zeros, a tiny or negative focal
/// length, a wrong third row, entries past the accepted magnitude).
fn op_p2_special(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 13);
    let p2: Vec<&Vec<(usize, usize)>> = lines
        .iter()
        .filter(|l| &b[l[0].0..l[0].1] == b"P2:")
        .collect();
    let Some(line) = p2.first().map(|l| (*l).clone()) else {
        return op_extreme_token(rng, b, ctx);
    };
    let values: Vec<String> = match rng.below(7) {
        0 => vec!["0".into(); 12],
        1 => {
            let mut v: Vec<String> = line[1..13]
                .iter()
                .map(|&(s, e)| String::from_utf8_lossy(&b[s..e]).into_owned())
                .collect();
            let k = *rng.pick(&[0usize, 5]);
            v[k] = rng
                .pick(&["1e-300", "5e-324", "1e-9", "-721.5", "0"])
                .to_string();
            v
        }
        2 => {
            let mut v: Vec<String> = line[1..13]
                .iter()
                .map(|&(s, e)| String::from_utf8_lossy(&b[s..e]).into_owned())
                .collect();
            let k = rng.range(8, 10);
            v[k] = rng.pick(&["0.5", "1", "-1", "1e-12"]).to_string();
            v
        }
        3 => {
            let mut v: Vec<String> = line[1..13]
                .iter()
                .map(|&(s, e)| String::from_utf8_lossy(&b[s..e]).into_owned())
                .collect();
            let k = rng.below(12);
            v[k] = rng
                .pick(&["1e6", "1000000.0001", "-1e6", "1e300", "1e7"])
                .to_string();
            v
        }
        4 => {
            // A pure pinhole P2 with a huge principal point.
            let c = rng.pick(&["1e5", "-1e5", "999999", "0"]).to_string();
            vec![
                "721.5".into(),
                "0".into(),
                c.clone(),
                "0".into(),
                "0".into(),
                "721.5".into(),
                c,
                "0".into(),
                "0".into(),
                "0".into(),
                "1".into(),
                "0".into(),
            ]
        }
        5 => {
            // A huge translation column: the camera far from camera 0.
            let mut v: Vec<String> = line[1..13]
                .iter()
                .map(|&(s, e)| String::from_utf8_lossy(&b[s..e]).into_owned())
                .collect();
            let k = *rng.pick(&[3usize, 7, 11]);
            v[k] = rng.pick(&["1e6", "-1e6", "-999999", "500000"]).to_string();
            v
        }
        _ => {
            let mut v: Vec<String> = line[1..13]
                .iter()
                .map(|&(s, e)| String::from_utf8_lossy(&b[s..e]).into_owned())
                .collect();
            v[11] = rng.pick(&["-1", "-100", "1e5", "-0.5"]).to_string();
            v
        }
    };
    let with = values.join(" ");
    replace(b, (line[1].0, line[12].1), with.as_bytes());
}

const BAD_IDS: &[&str] = &[
    "../../X",
    "/etc/passwd",
    "..",
    ".",
    "./000001",
    ".hidden",
    "a\\b",
    "000001/",
    "C:\\x",
    "999999",
    "000006",
    "1",
    "0000001",
    "000001.txt",
    "000001.png",
    "000001.TXT",
    "000\u{1}001",
    "\u{7f}",
    "\u{feff}000001",
    "00000\u{ff11}",
    "\u{e9}",
    "-h",
    "--help",
    "*",
    "000001;rm",
    "$HOME",
];

/// Split: an id that is a path, an unknown frame, a file name, a control
/// character, a very long name, or a duplicate.
fn op_split_id(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let id: Vec<u8> = match rng.below(4) {
        0 => {
            let n = *rng.pick(&[255usize, 256, 1000, 4096, 100_000]);
            "0".repeat(n).into_bytes()
        }
        1 => {
            let ranges = line_ranges(b);
            let (s, e) = ranges[rng.below(ranges.len())];
            b[s..e].to_vec()
        }
        _ => rng.pick(BAD_IDS).as_bytes().to_vec(),
    };
    let lines = lines_with_tokens(b, 1);
    if !lines.is_empty() && rng.chance(50) {
        let t = *rng.pick(&lines).first().unwrap();
        replace(b, t, &id);
    } else {
        let at = after_line(b, rng.below(line_ranges(b).len()));
        let mut with = Vec::new();
        if at == b.len() && !b.is_empty() && !b.ends_with(b"\n") {
            with.push(b'\n');
        }
        with.extend(id);
        with.push(b'\n');
        replace(b, (at, at), &with);
    }
}

/// Split: ids joined on one line, by spaces or tabs.
fn op_split_join(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let sep = *rng.pick(&[b" ".as_slice(), b"\t", b"  ", b",", b";"]);
    let out: Vec<u8> = b
        .iter()
        .flat_map(|&c| if c == b'\n' { sep.to_vec() } else { vec![c] })
        .collect();
    *b = out;
}

const SIZE_TOKENS: &[&str] = &[
    "1",
    "2",
    "375",
    "1242",
    "1241",
    "376",
    "370",
    "1224",
    "0",
    "-1",
    "-0",
    "+375",
    "375.0",
    "1e3",
    "0x4da",
    "4294967296",
    "",
    "nan",
    "1242px",
    "\u{663}",
    "00375",
];

/// Size table: a width or height replaced (no huge values: see
/// `op_huge_size`).
fn op_size_token(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 2);
    if lines.is_empty() {
        return op_byte_flip(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let t = line[rng.range(1, line.len() - 1)];
    let with = rng.pick(SIZE_TOKENS).as_bytes().to_vec();
    replace(b, t, &with);
}

/// Size table: a huge width or height, which `show` cannot draw a blank
/// canvas of (known bug 1 in docs/fuzz.md; the other commands are fuzzed
/// with it).
fn op_huge_size(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    let lines = lines_with_tokens(b, 3);
    if lines.is_empty() {
        return op_size_token(rng, b, ctx);
    }
    let line = rng.pick(&lines);
    let n = line.len();
    let with = rng.pick(&["40000", "65535", "100000", "2147483647", "4294967295"]);
    let t = line[n - 1 - rng.below(2)];
    replace(b, t, with.as_bytes());
}

/// Size table: its header dropped, renamed, reordered or repeated.
fn op_size_header(rng: &mut Rng, b: &mut Vec<u8>, _: &Ctx) {
    let header = *rng.pick(&[
        b"".as_slice(),
        b"# frame\twidth\theight\n",
        b"frame width height\n",
        b"# id height width\n",
        b"# Frame\tWidth\tHeight\n",
        b"# width\theight\n",
        b"# frame\tdate\tdrive\traw_frame\twidth\theight\n",
        b"#\n",
        b"# a comment\n",
    ]);
    let ranges = line_ranges(b);
    let first_is_header = b.first() == Some(&b'#');
    if first_is_header && rng.chance(60) {
        let e = after_line(b, 0);
        replace(b, (0, e), header);
    } else {
        let at = after_line(b, rng.below(ranges.len()));
        replace(b, (at, at), header);
    }
}

/// PNG: the IHDR width or height set to an extreme value.
fn op_ihdr_size(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    if b.len() < 24 {
        return op_byte_flip(rng, b, ctx);
    }
    let random = rng.next() as u32;
    let v: u32 = *rng.pick(&[
        0,
        1,
        2,
        375,
        1242,
        65_535,
        65_536,
        i32::MAX as u32,
        1 << 31,
        u32::MAX,
        random,
    ]);
    let at = 16 + 4 * rng.below(2);
    b[at..at + 4].copy_from_slice(&v.to_be_bytes());
}

/// PNG: byte flips in the signature and IHDR chunk.
fn op_png_header(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    if b.len() < 33 {
        return op_byte_flip(rng, b, ctx);
    }
    for _ in 0..rng.range(1, 3) {
        let i = rng.below(33);
        b[i] = match rng.below(3) {
            0 => b[i] ^ (1 << rng.below(8)),
            1 => 0,
            _ => rng.next() as u8,
        };
    }
}

/// PNG: a different chunk type first, or the file cut in its header.
fn op_png_chunk(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    if b.len() < 16 {
        return op_byte_flip(rng, b, ctx);
    }
    if rng.chance(50) {
        let t = *rng.pick(&[b"IDAT", b"ihdr", b"IEND", b"\0\0\0\0"]);
        b[12..16].copy_from_slice(t);
    } else {
        b.truncate(rng.below(40));
    }
}

/// PNG: flips in the compressed image data (the header stays readable).
fn op_png_data(rng: &mut Rng, b: &mut Vec<u8>, ctx: &Ctx) {
    if b.len() < 100 {
        return op_byte_flip(rng, b, ctx);
    }
    for _ in 0..rng.range(1, 16) {
        let i = rng.range(33, b.len() - 1);
        b[i] ^= 1 << rng.below(8);
    }
    if rng.chance(30) {
        let at = rng.range(33, b.len() - 1);
        b.truncate(at);
    }
}

/// The operators of each file kind, by name.
const TEXT_OPS: &[(&str, Op)] = &[
    ("byte_flip", op_byte_flip),
    ("extreme_token", op_extreme_token),
    ("field_insert", op_field_insert),
    ("field_delete", op_field_delete),
    ("line_dup", op_line_dup),
    ("line_flood", op_line_flood),
    ("line_delete", op_line_delete),
    ("truncate", op_truncate),
    ("line_ends", op_line_ends),
    ("whitespace", op_whitespace),
    ("bom", op_bom),
    ("nul", op_nul),
    ("non_utf8", op_non_utf8),
    ("splice", op_splice),
    ("empty", op_empty),
    ("huge_line", op_huge_line),
];

const LABEL_OPS: &[(&str, Op)] = &[
    ("extreme_field", op_extreme_field),
    ("field_count", op_field_count),
    ("number_format", op_number_format),
    ("class_name", op_class_name),
    ("swap_box", op_swap_box),
    ("negative_size", op_negative_size),
    ("dontcare", op_dontcare),
    ("object_scale", op_object_scale),
    ("object_scale", op_object_scale),
];

const CALIB_OPS: &[(&str, Op)] = &[
    ("extreme_field", op_extreme_field),
    ("number_format", op_number_format),
    ("key_change", op_key_change),
    ("value_count", op_value_count),
    ("p2_special", op_p2_special),
];

const SPLIT_OPS: &[(&str, Op)] = &[
    ("split_id", op_split_id),
    ("split_id", op_split_id),
    ("split_join", op_split_join),
];

const SIZES_OPS: &[(&str, Op)] = &[
    ("size_token", op_size_token),
    ("size_token", op_size_token),
    ("huge_size", op_huge_size),
    ("size_header", op_size_header),
];

const PNG_OPS: &[(&str, Op)] = &[
    ("ihdr_size", op_ihdr_size),
    ("png_header", op_png_header),
    ("png_chunk", op_png_chunk),
    ("png_data", op_png_data),
    ("byte_flip", op_byte_flip),
    ("truncate", op_truncate),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Label,
    Result,
    Calib,
    Split,
    Sizes,
    SizeFlag,
    Png,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Label => "label",
            Kind::Result => "result",
            Kind::Calib => "calib",
            Kind::Split => "split",
            Kind::Sizes => "sizes",
            Kind::SizeFlag => "size_flag",
            Kind::Png => "png",
        }
    }

    fn seeds(self) -> &'static [(String, Vec<u8>)] {
        let c = corpus();
        match self {
            Kind::Label => &c.labels,
            Kind::Result => &c.results,
            Kind::Calib => &c.calibs,
            Kind::Split => &c.splits,
            Kind::Sizes | Kind::SizeFlag => &c.sizes,
            Kind::Png => &c.pngs,
        }
    }

    /// The kind's own operators, then (text kinds) the shared ones.
    fn ops(self) -> Vec<(&'static str, Op)> {
        let own: &[(&str, Op)] = match self {
            Kind::Label | Kind::Result => LABEL_OPS,
            Kind::Calib => CALIB_OPS,
            Kind::Split => SPLIT_OPS,
            Kind::Sizes | Kind::SizeFlag => SIZES_OPS,
            Kind::Png => return PNG_OPS.to_vec(),
        };
        // The kind's own operators weigh as much as all shared ones.
        let mut ops = Vec::new();
        for _ in 0..TEXT_OPS.len().div_ceil(own.len()) {
            ops.extend_from_slice(own);
        }
        ops.extend_from_slice(TEXT_OPS);
        ops
    }
}

/// A mutated input: the seed it came from, the operators applied, and the
/// bytes.
#[derive(Debug, Clone)]
struct Mutant {
    seed_file: String,
    ops: Vec<&'static str>,
    bytes: Vec<u8>,
}

fn mutate(rng: &mut Rng, kind: Kind, flood_max: usize) -> Mutant {
    let seeds = kind.seeds();
    let (seed_file, bytes) = rng.pick(seeds);
    let mut bytes = bytes.clone();
    let ops = kind.ops();
    let ctx = Ctx {
        corpus: seeds,
        flood_max,
    };
    let n = 1 + rng.weighted(&[50, 30, 20]);
    let mut names = Vec::new();
    for _ in 0..n {
        let (name, op) = *rng.pick(&ops);
        op(rng, &mut bytes, &ctx);
        names.push(name);
    }
    Mutant {
        seed_file: seed_file.clone(),
        ops: names,
        bytes,
    }
}

/// A readable excerpt of a mutated file for a failure message.
fn preview(bytes: &[u8]) -> String {
    const MAX: usize = 600;
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(MAX)]);
    let more = if bytes.len() > MAX {
        format!(" ... ({} bytes in all)", bytes.len())
    } else {
        String::new()
    };
    format!("\"{}\"{more}", head.escape_debug())
}

/// Where failing cases are kept for reproduction.
fn failure_dir(cfg: &Config) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-failures/seed-{}", cfg.seed))
}

// ---------------------------------------------------------------------------
// Parser checks
// ---------------------------------------------------------------------------

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(non-string panic)".into())
}

/// Runs `f`, turning a panic into an error naming `what`.
fn no_panic<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(f))
        .map_err(|p| format!("{what} panicked: {}", panic_message(&*p)))
}

/// The bytes outside the four box tokens of every line are unchanged, and
/// each changed box token is written with two decimals (what fix-boxes
/// promises, whatever its input).
fn only_box_tokens_changed(input: &[u8], output: &[u8]) -> Result<(), String> {
    let (a, b) = (lines_with_ends(input), lines_with_ends(output));
    if a.len() != b.len() {
        return Err(format!("{} lines became {}", a.len(), b.len()));
    }
    for (n, (la, lb)) in a.iter().zip(&b).enumerate() {
        if la == lb {
            continue;
        }
        let (ta, tb) = (token_spans(la), token_spans(lb));
        if ta.len() != tb.len() || ta.len() < BOX_FIELD + 4 {
            return Err(format!(
                "line {}: tokens changed: {:?} -> {:?}",
                n + 1,
                String::from_utf8_lossy(la),
                String::from_utf8_lossy(lb)
            ));
        }
        let mut copied = 0;
        let mut rebuilt = Vec::new();
        for k in BOX_FIELD..BOX_FIELD + 4 {
            let (s, e) = ta[k];
            let (os, oe) = tb[k];
            rebuilt.extend_from_slice(&la[copied..s]);
            rebuilt.extend_from_slice(&lb[os..oe]);
            if la[s..e] != lb[os..oe] {
                let tok = String::from_utf8_lossy(&lb[os..oe]);
                if !is_two_decimals(&tok) {
                    return Err(format!(
                        "line {}: box token {tok:?} not written with two decimals",
                        n + 1
                    ));
                }
            }
            copied = e;
        }
        rebuilt.extend_from_slice(&la[copied..]);
        if rebuilt != *lb {
            return Err(format!(
                "line {}: bytes outside the box tokens changed: {:?} -> {:?}",
                n + 1,
                String::from_utf8_lossy(la),
                String::from_utf8_lossy(lb)
            ));
        }
    }
    Ok(())
}

fn check_labels(bytes: &[u8]) -> Result<(), String> {
    for score in [ScoreField::Optional, ScoreField::Required] {
        let what = format!("parse_labels(.., {score:?})");
        let file = no_panic(&what, || parse_labels(bytes.to_vec(), score))?;
        if file.bytes != bytes {
            return Err(format!("{what}: LabelFile::bytes differ from the input"));
        }
        // Lines tile the file in order; object spans lie in their line.
        let mut prev_end = 0;
        for (i, line) in file.lines.iter().enumerate() {
            let ok = line.number == i + 1
                && line.start >= prev_end
                && line.start <= line.end
                && line.end <= bytes.len();
            if !ok {
                return Err(format!("{what}: line {} has a bad range {line:?}", i + 1));
            }
            prev_end = line.end;
            if let LineContent::Object { spans, label } = &line.content {
                let count_ok = match score {
                    ScoreField::Optional => spans.len() == 15 || spans.len() == 16,
                    ScoreField::Required => spans.len() == 16,
                };
                let inside = spans
                    .windows(2)
                    .all(|w| w[0].1 <= w[1].0 && w[0].0 < w[0].1)
                    && spans.first().is_some_and(|s| s.0 >= line.start)
                    && spans.last().is_some_and(|s| s.1 <= line.end && s.0 < s.1);
                if !count_ok || !inside {
                    return Err(format!("{what}: line {} has bad spans {spans:?}", i + 1));
                }
                let values = [
                    label.truncated,
                    label.alpha,
                    label.bbox.x1,
                    label.bbox.y1,
                    label.bbox.x2,
                    label.bbox.y2,
                    label.h,
                    label.w,
                    label.l,
                    label.x,
                    label.y,
                    label.z,
                    label.ry,
                    label.score.unwrap_or(0.0),
                ];
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(format!(
                        "{what}: line {} was read with a non-finite value: {label:?}",
                        i + 1
                    ));
                }
            }
        }
        if let Some(p) = file.problems.iter().find(|p| {
            p.line
                .is_some_and(|l| l == 0 || l > file.lines.len().max(1))
        }) {
            return Err(format!(
                "{what}: problem on a line that does not exist: {p:?}"
            ));
        }
        // No boxes: the bytes come back as read.
        let same = no_panic("rewrite_boxes(.., &[])", || rewrite_boxes(&file, &[]))?;
        if same != bytes {
            return Err(format!(
                "rewrite_boxes(.., &[]) changed the file: {}",
                preview(&same)
            ));
        }
        // Every box replaced: only the box tokens change, and the file
        // parses back to the same lines, problems and objects.
        let boxes: Vec<(usize, Rect)> = file
            .objects()
            .enumerate()
            .map(|(k, (n, _))| {
                let k = k as f64;
                (n, Rect::new(1.005 * k, -0.004, 1e5 - k, 123.456))
            })
            .collect();
        let out = no_panic("rewrite_boxes(.., all boxes)", || {
            rewrite_boxes(&file, &boxes)
        })?;
        only_box_tokens_changed(bytes, &out)
            .map_err(|e| format!("rewrite_boxes(.., all boxes): {e}"))?;
        let again = no_panic(&format!("{what} of the rewritten file"), || {
            parse_labels(out.clone(), score)
        })?;
        if again.problems != file.problems || again.lines.len() != file.lines.len() {
            return Err(format!(
                "{what}: the file with its boxes rewritten parses differently:\n  before: {:?}\n  after:  {:?}",
                file.problems, again.problems
            ));
        }
        let before: Vec<_> = file.objects().collect();
        let after: Vec<_> = again.objects().collect();
        if before.len() != after.len() {
            return Err(format!(
                "{what}: {} objects became {} after rewriting their boxes",
                before.len(),
                after.len()
            ));
        }
        for ((n, a), ((m, b), (_, rect))) in before.iter().zip(after.iter().zip(&boxes)) {
            let want = [rect.x1, rect.y1, rect.x2, rect.y2]
                .map(|v| format_coord(v).parse::<f64>().unwrap());
            let got = [b.bbox.x1, b.bbox.y1, b.bbox.x2, b.bbox.y2];
            let mut b_same = (*b).clone();
            b_same.bbox = a.bbox;
            if n != m || want != got || b_same != **a {
                return Err(format!(
                    "{what}: line {n} after rewriting its box: {a:?} became {b:?}"
                ));
            }
        }
    }
    Ok(())
}

fn check_calib(bytes: &[u8]) -> Result<(), String> {
    let (calib, problems) = no_panic("parse_calib", || parse_calib(bytes))?;
    let lines = bytes.split(|&b| b == b'\n').count();
    if let Some(p) = problems
        .iter()
        .find(|p| p.line.is_some_and(|l| l == 0 || l > lines))
    {
        return Err(format!(
            "parse_calib: problem on a line that does not exist: {p:?}"
        ));
    }
    match calib {
        None => {
            if !problems.iter().any(|p| p.severity == Severity::Error) {
                return Err(format!(
                    "parse_calib gave no calib and no error: {problems:?}"
                ));
            }
        }
        Some(c) => {
            let Some(p) = c.p[2] else {
                return Err("parse_calib gave a calib without P2".into());
            };
            let camera = p[0] > 0.0 && p[5] > 0.0 && p[8] == 0.0 && p[9] == 0.0 && p[10] == 1.0;
            let bounded = p.iter().all(|v| v.is_finite() && v.abs() <= MAX_P2_ENTRY);
            if !camera || !bounded {
                return Err(format!("parse_calib accepted P2 = {p:?}"));
            }
            for (k, m) in c.p.iter().enumerate() {
                if m.is_some_and(|m| m.iter().any(|v| !v.is_finite())) {
                    return Err(format!("parse_calib accepted a non-finite P{k}"));
                }
            }
            no_panic("Calib::p2_offset", || c.p2_offset())?;
        }
    }
    Ok(())
}

fn check_split(bytes: &[u8]) -> Result<(), String> {
    let file = Path::new("ImageSets/fuzz.txt");
    // The commands refuse a split file that is not UTF-8 before parsing;
    // the parser still gets the lossy text.
    let text = String::from_utf8_lossy(bytes);
    match no_panic("split_ids", || split_ids(&text, file))? {
        Ok(ids) => {
            let tokens: Vec<&str> = text.split_whitespace().collect();
            if ids != tokens {
                return Err(format!("split_ids gave {ids:?} for the tokens {tokens:?}"));
            }
            if let Some(bad) = ids.iter().find(|id| check_frame_id(id).is_err()) {
                return Err(format!("split_ids accepted {bad:?}"));
            }
        }
        Err(e) => {
            let e = e.to_string();
            if !e.starts_with("ImageSets/fuzz.txt") {
                return Err(format!("split_ids error does not name the file: {e}"));
            }
        }
    }
    Ok(())
}

fn check_sizes(bytes: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(bytes);
    match no_panic("parse_size_table", || {
        parse_size_table(&text, Path::new("sizes/fuzz.tsv"))
    })? {
        Ok(table) => {
            if let Some(row) = table.iter().find(|(_, &(w, h))| w == 0 || h == 0) {
                return Err(format!("parse_size_table accepted {row:?}"));
            }
        }
        Err(e) => {
            if !e.starts_with("sizes/fuzz.tsv:") {
                return Err(format!(
                    "parse_size_table error does not name the file: {e}"
                ));
            }
        }
    }
    // The first line as a `--image-size` value.
    let first = text.lines().next().unwrap_or("");
    if let Ok((w, h)) = no_panic("parse_size", || parse_size(first))? {
        if w == 0 || h == 0 {
            return Err(format!("parse_size({first:?}) accepted {w}x{h}"));
        }
    }
    Ok(())
}

fn check_png(bytes: &[u8]) -> Result<(), String> {
    for n in [bytes.len().min(24), bytes.len().min(64), bytes.len()] {
        let head = &bytes[..n];
        if let Ok((w, h)) = no_panic("png_size", || png_size(head))? {
            let ok = head.len() >= 24
                && head.starts_with(b"\x89PNG\r\n\x1a\n")
                && (1..=i32::MAX as u32).contains(&w)
                && (1..=i32::MAX as u32).contains(&h);
            if !ok {
                return Err(format!(
                    "png_size accepted {w}x{h} from {:?}",
                    &head[..n.min(24)]
                ));
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Command checks
// ---------------------------------------------------------------------------

/// How a command run ended.
#[derive(Debug)]
struct Outcome {
    command: String,
    /// `None`: killed by a signal (or by the harness after the timeout).
    code: Option<i32>,
    signal: Option<i32>,
    timed_out: bool,
    elapsed: Duration,
    stdout: String,
    stderr: String,
}

/// Runs `program args` with stdout and stderr into files under `logs`, an
/// address-space limit, and a timeout after which it is killed.
fn run_bounded(
    program: &Path,
    args: &[OsString],
    logs: &Path,
    name: &str,
    timeout: Duration,
) -> Outcome {
    use std::os::unix::process::{CommandExt, ExitStatusExt};
    let out_path = logs.join(format!("{name}.stdout"));
    let err_path = logs.join(format!("{name}.stderr"));
    let mut cmd = Command::new(program);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .env("RUST_BACKTRACE", "0")
        // Few threads and malloc arenas: their reserved address space
        // counts against the limit below on a many-core machine.
        .env("RAYON_NUM_THREADS", "2")
        .env("POLARS_MAX_THREADS", "2")
        .env("MALLOC_ARENA_MAX", "2");
    // SAFETY: setrlimit is async-signal-safe and touches no memory of the
    // parent.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: MEMORY_LIMIT_BYTES as libc::rlim_t,
                rlim_max: MEMORY_LIMIT_BYTES as libc::rlim_t,
            };
            libc::setrlimit(libc::RLIMIT_AS, &lim);
            Ok(())
        });
    }
    let command = std::iter::once(program.display().to_string())
        .chain(args.iter().map(|a| a.to_string_lossy().into_owned()))
        .collect::<Vec<_>>()
        .join(" ");
    let start = Instant::now();
    let mut child = cmd
        .spawn()
        .unwrap_or_else(|e| panic!("{command}: cannot start: {e}"));
    let mut timed_out = false;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > timeout {
            timed_out = true;
            let _ = child.kill();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let read =
        |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned();
    Outcome {
        command,
        code: status.code(),
        signal: status.signal(),
        timed_out,
        elapsed: start.elapsed(),
        stdout: read(&out_path),
        stderr: read(&err_path),
    }
}

/// No hang, no crash, no panic, exit 0, 1 or 2, and every error line on
/// stderr names a file (or, for a bad argument, the flag).
fn check_outcome(o: &Outcome) -> Vec<String> {
    let mut failures = Vec::new();
    if o.timed_out {
        failures.push(format!(
            "hang: still running after {:.1} s, killed",
            o.elapsed.as_secs_f64()
        ));
    } else if let Some(sig) = o.signal {
        failures.push(format!("crash: killed by signal {sig}"));
    } else if !matches!(o.code, Some(0..=2)) {
        failures.push(format!("exit code {:?} (101 is a panic)", o.code));
    }
    if o.stderr.contains("panicked") || o.stdout.contains("panicked") {
        failures.push("printed \"panicked\"".into());
    }
    for line in o.stderr.lines() {
        let is_error = line.contains("error[") || line.contains("error:");
        let names_file = line.contains('/') || line.contains(".txt");
        let names_flag = line.contains("'--") || line.contains("<WxH>");
        if is_error && !names_file && !names_flag {
            failures.push(format!("error line names no file: {line:?}"));
        }
    }
    failures
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    crate::common::snapshot(dir).into_iter().collect()
}

/// Files added, removed or changed between two snapshots.
fn snapshot_diff(
    before: &BTreeMap<PathBuf, Vec<u8>>,
    after: &BTreeMap<PathBuf, Vec<u8>>,
) -> Vec<String> {
    let mut out = Vec::new();
    for (p, b) in before {
        match after.get(p) {
            None => out.push(format!("input removed: {}", p.display())),
            Some(a) if a != b => out.push(format!("input changed: {}", p.display())),
            _ => {}
        }
    }
    for p in after.keys().filter(|p| !before.contains_key(*p)) {
        out.push(format!("file written into the input: {}", p.display()));
    }
    out
}

/// A mutated input of a command case.
#[derive(Debug, Clone)]
struct CommandCase {
    index: usize,
    kind: Kind,
    mutant: Mutant,
    /// The split file mutated (`train`, `val`, `trainval`), for split cases.
    split: Option<&'static str>,
    /// The result file of frame 000001 given to eval, mutated in label
    /// and result cases.
    pred: Option<Mutant>,
    show: bool,
}

fn command_case(cfg: &Config, index: usize) -> CommandCase {
    let mut rng = Rng::for_case(cfg.seed, 2, index);
    let kinds = [
        Kind::Label,
        Kind::Result,
        Kind::Calib,
        Kind::Split,
        Kind::Sizes,
        Kind::SizeFlag,
        Kind::Png,
    ];
    let kind = kinds[rng.weighted(&[35, 8, 25, 12, 8, 4, 8])];
    // The image size matters to show's canvas: sizes cases always run it.
    let show = index % SHOW_EVERY == SHOW_EVERY - 1 || matches!(kind, Kind::Sizes | Kind::SizeFlag);
    // show draws about 2 ms per object in the debug build (docs/fuzz.md):
    // fewer flooded lines where it runs, so that the timeout means a hang.
    let flood = if show { SHOW_FLOOD_MAX } else { FLOOD_MAX };
    let mutant = match kind {
        // A `--image-size` value: the first line of a mutated table, or a
        // value written by hand.
        Kind::SizeFlag => {
            let mut m = mutate(&mut rng, Kind::Sizes, flood);
            let value = *rng.pick(&[
                "",
                "1242x375",
                "1x1",
                "0x375",
                "1242x0",
                "-1x375",
                "1242X375",
                " 1242 x 375 ",
                "1242x",
                "x375",
                "1242x375x1",
                "4294967296x1",
                "1e3x375",
                "\u{ff11}242x375",
                "100000x100000",
                "4294967295x4294967295",
            ]);
            let bytes = if value.is_empty() {
                String::from_utf8_lossy(&m.bytes)
                    .lines()
                    .last()
                    .unwrap_or("")
                    .replace('\t', "x")
                    .into_bytes()
            } else {
                m.ops = vec!["size_flag"];
                value.as_bytes().to_vec()
            };
            // A command-line argument cannot hold NUL.
            m.bytes = bytes.into_iter().filter(|&b| b != 0).collect();
            m
        }
        _ => mutate(&mut rng, kind, flood),
    };
    let split = (kind == Kind::Split).then(|| *rng.pick(&["train", "val", "trainval"]));
    let pred = match kind {
        Kind::Label => Some(mutate(&mut rng, Kind::Result, flood)),
        Kind::Result => Some(mutant.clone()),
        _ => None,
    };
    CommandCase {
        index,
        kind,
        mutant,
        split,
        pred,
        show,
    }
}

/// The temporary dataset of a case: `ds/` (training/, ImageSets/), `pred/`
/// (eval's results), `out/` (every command's output), `logs/`.
struct CaseFiles {
    ds: PathBuf,
    pred: PathBuf,
    out: PathBuf,
    logs: PathBuf,
}

fn build_dataset(dir: &Path) -> CaseFiles {
    let files = CaseFiles {
        ds: dir.join("ds"),
        pred: dir.join("pred"),
        out: dir.join("out"),
        logs: dir.join("logs"),
    };
    crate::common::fixture_dataset(
        &files.ds,
        &fixture_ids().iter().map(String::as_str).collect::<Vec<_>>(),
    );
    std::fs::create_dir_all(files.ds.join("ImageSets")).unwrap();
    for (name, bytes) in files_in(&fixtures().join("ImageSets"), "txt") {
        let file = Path::new(&name).file_name().unwrap().to_owned();
        std::fs::write(files.ds.join("ImageSets").join(file), bytes).unwrap();
    }
    for d in [&files.pred, &files.out, &files.logs] {
        std::fs::create_dir_all(d).unwrap();
    }
    for (name, bytes) in &corpus().results[..6] {
        let stem = Path::new(name.split(' ').next().unwrap())
            .file_name()
            .unwrap()
            .to_owned();
        std::fs::write(files.pred.join(stem), bytes).unwrap();
    }
    files
}

/// Replaces a file that may be a hard link to a fixture: the link is
/// removed first, so the fixture itself is never written.
fn write_fresh(path: &Path, bytes: &[u8]) {
    let _ = std::fs::remove_file(path);
    std::fs::write(path, bytes).unwrap();
}

/// What a case's mutation means for the commands.
struct Expect {
    /// Frames whose inputs were not touched and that the commands run on:
    /// each must come through.
    good: Vec<String>,
    /// Frames the commands run on.
    run: Vec<String>,
    /// The exit code every command must give when the mutated input makes
    /// the whole command unusable (a bad split file or size table): 2; or
    /// `Some(false)`: the command must not exit 2 (one bad frame never
    /// stops a run).
    usage_error: Option<bool>,
    /// The in-process parser reports an error for the mutated frame:
    /// validate must exit 1 and name the file.
    frame_error: Option<&'static str>,
    /// Commands not run on this input outside `KITTI_PREP_FUZZ_KNOWN`
    /// because it hits a known bug (docs/fuzz.md), with the bug's number.
    skip: Vec<(&'static str, &'static str)>,
}

/// Known bug 2 (docs/fuzz.md): an object (with z > 0) whose projected 3D
/// centre lies beyond about 1e15 pixels (a huge x, y or h, a tiny positive
/// z) overflows the i64 heatmap index in `targets` and `show`.
fn centre_overflows(labels: &[u8]) -> bool {
    static CAMERA: OnceLock<kitti_prep::geometry::Camera> = OnceLock::new();
    let cam = CAMERA.get_or_init(|| {
        let bytes = std::fs::read(fixtures().join("training/calib/000001.txt")).unwrap();
        let calib = parse_calib(&bytes).0.unwrap();
        calib
            .camera(kitti_prep::geometry::projection::Divisor::Homogeneous)
            .unwrap()
    });
    let file = parse_labels(labels.to_vec(), ScoreField::Optional);
    for (_, l) in file.objects() {
        let [u, v] = cam.project(&l.box3d().centre());
        if l.z > 0.0 && !(u.abs() < 1e15 && v.abs() < 1e15) {
            return true;
        }
    }
    false
}

fn expectations(cfg: &Config, case: &CommandCase) -> Expect {
    let all = fixture_ids();
    let others: Vec<String> = all.iter().filter(|i| *i != CASE_FRAME).cloned().collect();
    let bytes = &case.mutant.bytes;
    let mut e = Expect {
        good: others,
        run: all.clone(),
        usage_error: Some(false),
        frame_error: None,
        skip: Vec::new(),
    };
    match case.kind {
        Kind::Label => {
            let f = parse_labels(bytes.clone(), ScoreField::Optional);
            if f.has_errors() {
                e.frame_error = Some("training/label_2/000001.txt");
            }
            if !cfg.known && centre_overflows(bytes) {
                e.skip.push(("targets", "known bug 2"));
                e.skip.push(("show", "known bug 2"));
            }
        }
        Kind::Result => e.good = all.clone(),
        Kind::Calib => {
            let (_, problems) = parse_calib(bytes);
            if problems.iter().any(|p| p.severity == Severity::Error) {
                e.frame_error = Some("training/calib/000001.txt");
            }
        }
        Kind::Png => {
            let head = &bytes[..bytes.len().min(24)];
            if png_size(head).is_err() {
                e.frame_error = Some("training/image_2/000001.png");
            }
        }
        Kind::Split => {
            let ids = std::str::from_utf8(bytes)
                .ok()
                .and_then(|t| split_ids(t, Path::new("x")).ok());
            match ids {
                None => {
                    e.usage_error = Some(true);
                    e.good.clear();
                    e.run.clear();
                }
                Some(ids) => {
                    // Ids that are not frames on disk, very long ones
                    // included, are errors of the run, not usage errors.
                    e.good = ids.iter().filter(|i| all.contains(i)).cloned().collect();
                    e.good.sort();
                    e.good.dedup();
                    e.run = ids;
                }
            }
        }
        Kind::Sizes | Kind::SizeFlag => {
            let size = if case.kind == Kind::Sizes {
                parse_size_table(&String::from_utf8_lossy(bytes), Path::new("t"))
                    .map(|t| t.get(CASE_FRAME).copied().unwrap_or((1242, 375)))
            } else {
                parse_size(&String::from_utf8_lossy(bytes))
            };
            // A table that is not UTF-8 cannot be read at all.
            let size = if case.kind == Kind::Sizes && std::str::from_utf8(bytes).is_err() {
                Err(String::new())
            } else {
                size
            };
            match size {
                Err(_) => {
                    e.usage_error = Some(true);
                    e.good.clear();
                }
                Ok((w, h)) => {
                    if !cfg.known && w as u64 * h as u64 > SHOW_MAX_CANVAS_PIXELS {
                        e.skip.push(("show", "known bug 1"));
                    }
                }
            }
        }
    }
    e
}

fn os(parts: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
    parts.iter().map(|p| p.as_ref().to_owned()).collect()
}

/// A command's exit code (`None`: a signal), or the known bug it was
/// skipped for.
type CommandResult = (&'static str, Result<Option<i32>, &'static str>);

/// Runs one command case; returns its failures (empty: passed) and the
/// exit code of each command.
fn run_command_case(
    cfg: &Config,
    case: &CommandCase,
    dir: &Path,
    clean: &Clean,
) -> (Vec<String>, Vec<CommandResult>) {
    let f = build_dataset(dir);
    let training = f.ds.join("training");
    let mut size_args: Vec<OsString> = Vec::new();
    match case.kind {
        Kind::Label | Kind::Result => {
            if case.kind == Kind::Label {
                write_fresh(&training.join("label_2/000001.txt"), &case.mutant.bytes);
            }
            write_fresh(
                &f.pred.join("000001.txt"),
                &case.pred.as_ref().unwrap().bytes,
            );
        }
        Kind::Calib => write_fresh(&training.join("calib/000001.txt"), &case.mutant.bytes),
        Kind::Png => write_fresh(&training.join("image_2/000001.png"), &case.mutant.bytes),
        Kind::Split => write_fresh(
            &f.ds.join(format!("ImageSets/{}.txt", case.split.unwrap())),
            &case.mutant.bytes,
        ),
        Kind::Sizes => {
            std::fs::remove_file(training.join("image_2/000001.png")).unwrap();
            let table = f.ds.join("sizes.tsv");
            write_fresh(&table, &case.mutant.bytes);
            size_args = os(&[&"--image-sizes", &table]);
        }
        Kind::SizeFlag => {
            std::fs::remove_file(training.join("image_2/000001.png")).unwrap();
            let mut a = OsString::from("--image-size=");
            a.push(String::from_utf8_lossy(&case.mutant.bytes).as_ref());
            size_args = vec![a];
        }
    }
    let expect = expectations(cfg, case);
    let split_name = case.split.unwrap_or("trainval");
    let split_args: Vec<OsString> = match case.split {
        Some(s) => os(&[&"--split", &s]),
        None => Vec::new(),
    };
    let before = snapshot(&f.ds);
    let pred_before = snapshot(&f.pred);

    let mut commands: Vec<(&'static str, Vec<OsString>)> = Vec::new();
    let mut v = os(&[&"validate", &f.ds, &"--format", &"json"]);
    v.extend(split_args.clone());
    v.extend(size_args.clone());
    commands.push(("validate", v));
    let fb_out = f.out.join("fix-boxes");
    let mut v = os(&[&"fix-boxes", &f.ds, &"--out", &fb_out, &"--quiet"]);
    if case.index % 2 == 0 {
        v.extend(os(&[&"--report", &f.out.join("fix-boxes-report.csv")]));
    }
    v.extend(split_args.clone());
    v.extend(size_args.clone());
    commands.push(("fix-boxes", v));
    let tg_out = f.out.join("targets");
    let mut v = os(&[
        &"targets",
        &f.ds,
        &"--split",
        &split_name,
        &"--resolution",
        &"320x96",
        &"--maps",
        &"--out",
        &tg_out,
    ]);
    v.extend(size_args.clone());
    commands.push(("targets", v));
    let st_out = f.out.join("stats");
    let mut v = os(&[&"stats", &f.ds, &"--no-plots", &"--out", &st_out]);
    v.extend(split_args.clone());
    v.extend(size_args.clone());
    commands.push(("stats", v));
    // Every eval case reads the same label and result folders.
    let eval_base = os(&[
        &"eval",
        &"--gt",
        &training.join("label_2"),
        &"--pred",
        &f.pred,
    ]);
    let mut v = eval_base.clone();
    v.extend(os(&[&"--format", &"json"]));
    v.extend(split_args.clone());
    commands.push(("eval", v));
    let sh_out = f.out.join("show");
    if case.show {
        let mut v = os(&[&"show", &f.ds, &"--out", &sh_out]);
        if case.split.is_some() {
            v.extend(split_args.clone());
        } else {
            v.extend(os(&[&"000000", &CASE_FRAME]));
        }
        match case.index % 4 {
            3 => v.extend(os(&[&"--bev", &"--labels", &f.pred])),
            1 => v.extend(os(&[&"--pred", &f.pred, &"--augment", &"flip,scale=1.2"])),
            _ => {}
        }
        v.extend(size_args.clone());
        commands.push(("show", v));
    }
    // The commands added since the first campaign, on the same mutated
    // inputs: only the universal checks (no hang, crash or panic, exit 0-2,
    // errors naming their file) and the inputs' checksums apply to them.
    let split_file = f.ds.join(format!("ImageSets/{split_name}.txt"));
    let mut v = os(&[
        &"submit",
        &f.pred,
        &"--split",
        &split_file,
        &"--images",
        &training.join("image_2"),
        &"--force",
        &"--out",
        &f.out.join("submission.zip"),
    ]);
    v.extend(size_args.clone());
    commands.push(("submit", v));
    let mut v = os(&[
        &"validate",
        &f.ds,
        &"--results",
        &f.pred,
        &"--format",
        &"json",
    ]);
    v.extend(split_args.clone());
    v.extend(size_args.clone());
    commands.push(("validate --results", v));
    let mut v = os(&[
        &"depth-eval",
        &"--gt",
        &training.join("label_2"),
        &"--pred",
        &f.pred,
        &"--out",
        &f.out.join("depth-eval"),
    ]);
    if case.index % 2 == 0 {
        v.extend(os(&[&"--match", &"centre"]));
    }
    v.extend(split_args.clone());
    commands.push(("depth-eval", v));
    let mut v = os(&[&"normalize", &f.ds, &"--out", &f.out.join("normalize")]);
    v.extend(split_args.clone());
    v.extend(size_args.clone());
    commands.push(("normalize", v));
    // The other benchmarks' metrics on the same files (rope3d needs a
    // denorm folder, which a KITTI root has not: its error is checked in
    // tests/it/eval.rs).
    let mut v = eval_base.clone();
    v.extend(os(&[
        &"--metric",
        &"kitti,nuscenes,waymo-let",
        &"--format",
        &"json",
    ]));
    v.extend(split_args.clone());
    commands.push(("eval --metric", v));
    if case.index % 3 == 0 {
        let mut v = eval_base.clone();
        v.extend(os(&[&"--depth-ranges", &"0-30,0-60"]));
        // --oracle and --bootstrap exclude each other: alternate them.
        if case.index % 2 == 0 {
            v.extend(os(&[
                &"--bootstrap",
                &"20",
                &"--seed",
                &case.index.to_string(),
                &"--matches",
                &f.out.join("matches.csv"),
            ]));
        } else {
            v.extend(os(&[
                &"--oracle",
                &"dims,depth",
                &"--matches",
                &f.out.join("matches.parquet"),
                &"--out",
                &f.out.join("eval-curves"),
            ]));
        }
        v.extend(split_args.clone());
        commands.push(("eval (options)", v));
    }
    if case.index % 2 == 1 {
        let mut v = os(&[&"check-aug", &f.ds, &"--copies", &"2"]);
        v.extend(split_args.clone());
        v.extend(size_args.clone());
        commands.push(("check-aug", v));
    }
    if case.index % 4 == 1 {
        let mut v = os(&[
            &"targets",
            &f.ds,
            &"--split",
            &split_name,
            &"--resolution",
            &"160x48",
            &"--augment",
            &"2",
            &"--out",
            &f.out.join("targets-augment"),
        ]);
        v.extend(size_args.clone());
        commands.push(("targets --augment", v));
    }

    let bin = Path::new(env!("CARGO_BIN_EXE_kitti-prep"));
    let mut failures = Vec::new();
    let mut codes = Vec::new();
    let mut same_verdict = None;
    for (name, args) in &commands {
        if let Some((_, bug)) = expect.skip.iter().find(|(c, _)| c == name) {
            codes.push((*name, Err(*bug)));
            continue;
        }
        let log_name = name.replace([' ', '(', ')'], "_");
        let o = run_bounded(bin, args, &f.logs, &log_name, cfg.timeout);
        codes.push((*name, Ok(o.code)));
        let mut fail: Vec<String> = check_outcome(&o);
        if NEWER_COMMANDS.contains(name) {
            for e in fail {
                failures.push(format!(
                    "{name}: {e}\n    command: {}\n    exit {:?}, {:.2} s; stderr (first 800 bytes): {}",
                    o.command,
                    o.code,
                    o.elapsed.as_secs_f64(),
                    preview(&o.stderr.as_bytes()[..o.stderr.len().min(800)])
                ));
            }
            continue;
        }
        let ran = matches!(o.code, Some(0 | 1));
        // Eval reads the split and the labels, never the calibs, images or
        // size tables.
        let usage = if *name == "eval" && matches!(case.kind, Kind::Sizes | Kind::SizeFlag) {
            Some(false)
        } else {
            expect.usage_error
        };
        match (usage, o.code) {
            (Some(true), Some(c)) if c != 2 => fail.push(format!(
                "exit {c}: the mutated split or size input is unusable, expected exit 2"
            )),
            (Some(false), Some(2)) => {
                fail.push("exit 2: one mutated frame stopped the whole run".into())
            }
            _ => {}
        }
        if *name == "validate" && ran {
            fail.extend(check_validate(&o, &expect, case));
            same_verdict = verdict(&o, case);
        }
        // fix-boxes, targets and stats refuse exactly what validate calls
        // an error: the same exit code (one frame mutated, no split).
        if let (Some(want), Some(got), true) = (
            same_verdict,
            o.code,
            matches!(*name, "fix-boxes" | "targets" | "stats"),
        ) {
            if want != got {
                fail.push(format!(
                    "exit {got}, but validate's verdict on the same input is exit {want}"
                ));
            }
        }
        if *name == "fix-boxes" && ran {
            fail.extend(check_fix_boxes(&o, &expect, &f, &fb_out, &clean.fix_boxes));
        }
        if *name == "targets" && ran {
            fail.extend(check_targets(
                &o,
                &expect,
                case,
                &tg_out.join(split_name),
                clean,
            ));
        }
        if *name == "stats" && ran {
            if !st_out.join("objects.parquet").is_file() {
                fail.push("stats wrote no objects.parquet".into());
            }
            fail.extend(check_failed_count(&o, case, "could not be read"));
        }
        if *name == "eval" && ran {
            match serde_json::from_str::<serde_json::Value>(&o.stdout) {
                Err(e) => fail.push(format!("eval printed no JSON report: {e}")),
                Ok(v) => fail.extend(ap_out_of_range(&v, "")),
            }
        }
        if *name == "show" && ran {
            for id in &expect.good {
                let png = sh_out.join(format!("{id}.png"));
                let ok = std::fs::read(&png).is_ok_and(|b| b.starts_with(b"\x89PNG"));
                let drawn = case.split.is_some() || id == "000000";
                if drawn && !ok {
                    fail.push(format!("good frame lost: show wrote no {}", png.display()));
                }
            }
            fail.extend(check_failed_count(&o, case, "could not be drawn"));
        }
        for e in fail {
            failures.push(format!(
                "{name}: {e}\n    command: {}\n    exit {:?}, {:.2} s; stderr (first 800 bytes): {}",
                o.command,
                o.code,
                o.elapsed.as_secs_f64(),
                preview(&o.stderr.as_bytes()[..o.stderr.len().min(800)])
            ));
        }
    }
    for d in snapshot_diff(&before, &snapshot(&f.ds))
        .into_iter()
        .chain(snapshot_diff(&pred_before, &snapshot(&f.pred)))
    {
        failures.push(format!("after all commands: {d}"));
    }
    (failures, codes)
}

/// The commands of the second campaign (see docs/fuzz.md), checked only
/// for the universal properties and the inputs' checksums.
const NEWER_COMMANDS: &[&str] = &[
    "submit",
    "validate --results",
    "depth-eval",
    "eval (options)",
    "eval --metric",
    "check-aug",
    "targets --augment",
];

/// The exit code fix-boxes, targets and stats must give where validate's
/// verdict applies to them (one frame mutated, no split, no usage error):
/// validate's own, except that errors on DontCare lines are validate's
/// alone (finding 3 in docs/fuzz.md: the other commands never use a
/// DontCare line, `FrameParts::invalid_objects`).
fn verdict(o: &Outcome, case: &CommandCase) -> Option<i32> {
    if case.split.is_some() || matches!(case.kind, Kind::Result) {
        return None;
    }
    let report: serde_json::Value = serde_json::from_str(&o.stdout).ok()?;
    let labels = match case.kind {
        Kind::Label => parse_labels(case.mutant.bytes.clone(), ScoreField::Optional),
        _ => parse_labels(
            std::fs::read(fixtures().join("training/label_2/000001.txt")).unwrap(),
            ScoreField::Optional,
        ),
    };
    let dontcare_line = |line: u64| {
        labels
            .objects()
            .any(|(n, l)| n as u64 == line && l.is_dontcare())
    };
    let counts = report["problems"]
        .as_array()?
        .iter()
        .filter(|p| p["severity"] == "error")
        .any(|p| {
            let in_label = p["file"]
                .as_str()
                .is_some_and(|f| f.ends_with("training/label_2/000001.txt"));
            !(in_label && p["line"].as_u64().is_some_and(dontcare_line))
        });
    Some(if counts { 1 } else { 0 })
}

fn check_validate(o: &Outcome, expect: &Expect, case: &CommandCase) -> Vec<String> {
    let mut fail = Vec::new();
    let report: serde_json::Value = match serde_json::from_str(&o.stdout) {
        Ok(v) => v,
        Err(e) => return vec![format!("validate --format json printed no JSON: {e}")],
    };
    let problems = report["problems"].as_array().cloned().unwrap_or_default();
    let errors: Vec<&serde_json::Value> = problems
        .iter()
        .filter(|p| p["severity"] == "error")
        .collect();
    if let Some(file) = expect.frame_error {
        if o.code != Some(1) {
            fail.push(format!(
                "the parser finds an error in {file} but validate exited {:?}",
                o.code
            ));
        }
        if !errors
            .iter()
            .any(|p| p["file"].as_str().is_some_and(|f| f.ends_with(file)))
        {
            fail.push(format!("validate reports no error in {file}"));
        }
    }
    // One mutated frame: no error may name another frame's files.
    if case.split.is_none() && !matches!(case.kind, Kind::Result) {
        for p in &errors {
            let file = p["file"].as_str().unwrap_or("");
            for id in &expect.good {
                let names = ["label_2", "calib", "image_2"]
                    .iter()
                    .any(|d| file.contains(&format!("{d}/{id}.")));
                if names {
                    fail.push(format!("error reported for the untouched frame {id}: {p}"));
                }
            }
        }
    }
    fail
}

fn check_fix_boxes(
    o: &Outcome,
    expect: &Expect,
    f: &CaseFiles,
    out: &Path,
    clean: &BTreeMap<String, Vec<u8>>,
) -> Vec<String> {
    let mut fail = Vec::new();
    for id in &expect.good {
        let path = out.join(format!("{id}.txt"));
        match std::fs::read(&path) {
            Err(_) => fail.push(format!("good frame lost: {} not written", path.display())),
            Ok(b) if Some(&b) != clean.get(id) => fail.push(format!(
                "good frame {id} written differently from a clean run: {}",
                preview(&b)
            )),
            Ok(_) => {}
        }
    }
    if o.code == Some(0) {
        for id in &expect.run {
            if check_frame_id(id).is_ok()
                && fixture_ids().contains(id)
                && !out.join(format!("{id}.txt")).is_file()
            {
                fail.push(format!("exit 0 but frame {id} was not written"));
            }
        }
    }
    // Whatever was written of a mutated frame changed only box tokens.
    let input = f.ds.join("training/label_2/000001.txt");
    if let (Ok(a), Ok(b)) = (std::fs::read(&input), std::fs::read(out.join("000001.txt"))) {
        if let Err(e) = only_box_tokens_changed(&a, &b) {
            fail.push(format!("fix-boxes output of 000001: {e}"));
        }
    }
    fail
}

/// Per array, per frame id: that frame's slab of the array.
type Slabs = BTreeMap<String, BTreeMap<String, Vec<u8>>>;

/// Arrays where NaN means "undefined" (docs/targets.md: the geometric
/// depths of objects whose case has no solution).
const NAN_ALLOWED: &[&str] = &["depth_eq1", "depth_v1", "depth_v2", "depth_exact"];

/// Reads a targets run: its manifest, every array cut into per-frame
/// slabs, and a note for each float32 array holding a non-finite value
/// (or a heatmap value outside [0, 1]).
fn read_targets(dir: &Path) -> Result<(serde_json::Value, Slabs, Vec<String>), String> {
    let path = dir.join("manifest.json");
    let manifest: serde_json::Value = std::fs::read(&path)
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
        .map_err(|e| format!("no readable {}: {e}", path.display()))?;
    let frames: Vec<String> = manifest["frames"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default();
    let mut slabs = Slabs::new();
    let mut bad = Vec::new();
    for rec in manifest["arrays"].as_array().cloned().unwrap_or_default() {
        let name = rec["name"].as_str().unwrap_or("?").to_string();
        let file = dir.join(rec["file"].as_str().unwrap_or("?"));
        let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            return Err(format!("{}: not a .npy file", file.display()));
        }
        let header = 10 + u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let data = &bytes[header.min(bytes.len())..];
        let n = rec["shape"][0].as_u64().unwrap_or(0) as usize;
        if n != frames.len() {
            return Err(format!(
                "{}: {n} frames in the array, {} in the manifest",
                file.display(),
                frames.len()
            ));
        }
        if n == 0 {
            continue;
        }
        let slab = data.len() / n;
        if rec["dtype"] == "float32" && !NAN_ALLOWED.contains(&name.as_str()) {
            let first = data.chunks_exact(4).position(|c| {
                let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                !v.is_finite() || (name == "heatmap" && !(0.0..=1.0).contains(&v))
            });
            if let Some(i) = first {
                let c = &data[4 * i..4 * i + 4];
                let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                bad.push(format!(
                    "{name} holds {v} (frame {}, element {})",
                    frames[4 * i / slab],
                    (4 * i % slab) / 4
                ));
            }
        }
        let per_frame = slabs.entry(name).or_default();
        for (k, id) in frames.iter().enumerate() {
            per_frame
                .entry(id.clone())
                .or_insert_with(|| data[k * slab..(k + 1) * slab].to_vec());
        }
    }
    Ok((manifest, slabs, bad))
}

fn check_targets(
    o: &Outcome,
    expect: &Expect,
    case: &CommandCase,
    dir: &Path,
    clean: &Clean,
) -> Vec<String> {
    // A split none of whose frames can be read publishes no run (exit 1),
    // which is right only when the case has no good frame in the split.
    if o.code == Some(1) && o.stderr.contains("every frame of split") {
        let split_ids: Vec<String> = case
            .split
            .map(|_| {
                String::from_utf8_lossy(&case.mutant.bytes)
                    .split_whitespace()
                    .map(str::to_string)
                    .collect()
            })
            .unwrap_or_default();
        let lost: Vec<&String> = expect
            .good
            .iter()
            .filter(|g| case.split.is_none() || split_ids.contains(g))
            .collect();
        return if dir.exists() {
            vec![format!(
                "every frame failed, yet {} was published",
                dir.display()
            )]
        } else if !lost.is_empty() {
            vec![format!("every frame failed, though {lost:?} are good")]
        } else {
            Vec::new()
        };
    }
    let (manifest, slabs, bad) = match read_targets(dir) {
        Ok(t) => t,
        Err(e) => return vec![e],
    };
    let frames: BTreeSet<&str> = manifest["frames"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
        .unwrap_or_default();
    let failed: Vec<&str> = manifest["failed_frames"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v["frame"].as_str()).collect())
        .unwrap_or_default();
    let mut fail: Vec<String> = bad
        .into_iter()
        .map(|b| format!("non-finite training target: {b}"))
        .collect();
    for id in &expect.good {
        if !frames.contains(id.as_str()) {
            fail.push(format!(
                "good frame lost: {id} not in {}'s frames",
                dir.join("manifest.json").display()
            ));
            continue;
        }
        for (array, per_frame) in &clean.targets {
            if slabs.get(array).and_then(|s| s.get(id)) != per_frame.get(id) {
                fail.push(format!(
                    "good frame {id}: array {array} differs from a clean run"
                ));
            }
        }
    }
    if case.split.is_none() {
        if let Some(id) = failed.iter().find(|id| **id != CASE_FRAME) {
            fail.push(format!("untouched frame {id} in failed_frames"));
        }
    }
    if o.code == Some(0) && !failed.is_empty() {
        fail.push(format!("exit 0 with failed_frames {failed:?}"));
    }
    fail
}

/// Every AP in an eval report is a number in [0, 100] (or null).
fn ap_out_of_range(v: &serde_json::Value, at: &str) -> Vec<String> {
    match v {
        serde_json::Value::Object(m) => m
            .iter()
            .flat_map(|(k, v)| ap_out_of_range(v, &format!("{at}/{k}")))
            .collect(),
        serde_json::Value::Array(a) => a.iter().flat_map(|v| ap_out_of_range(v, at)).collect(),
        serde_json::Value::Number(n) if n.as_f64().is_some_and(|x| (0.0..=100.0).contains(&x)) => {
            Vec::new()
        }
        serde_json::Value::Null => Vec::new(),
        other => vec![format!("eval report {at} = {other}, not an AP in [0, 100]")],
    }
}

/// `kitti-prep: K of N frames <what>`: at most the one mutated frame, when
/// one frame was mutated.
fn check_failed_count(o: &Outcome, case: &CommandCase, what: &str) -> Vec<String> {
    if case.split.is_some() {
        return Vec::new();
    }
    for line in o.stderr.lines() {
        if let Some(rest) = line.strip_prefix("kitti-prep: ") {
            if rest.contains(what) {
                let k: usize = rest
                    .split_whitespace()
                    .next()
                    .and_then(|t| t.parse().ok())
                    .unwrap_or(0);
                if k > 1 {
                    return vec![format!("good frames lost: {line:?}")];
                }
            }
        }
    }
    Vec::new()
}

/// The outputs of a clean run, to compare the untouched frames with.
struct Clean {
    /// fix-boxes' file of each frame.
    fix_boxes: BTreeMap<String, Vec<u8>>,
    /// targets' arrays, per frame.
    targets: Slabs,
}

fn clean_run(base: &Path, cfg: &Config) -> Clean {
    let f = build_dataset(&base.join("clean"));
    let bin = Path::new(env!("CARGO_BIN_EXE_kitti-prep"));
    let fb = f.out.join("fix-boxes");
    let o = run_bounded(
        bin,
        &os(&[&"fix-boxes", &f.ds, &"--out", &fb, &"--quiet"]),
        &f.logs,
        "fix-boxes",
        cfg.timeout,
    );
    assert_eq!(
        o.code,
        Some(0),
        "fix-boxes on the clean fixtures: {}",
        o.stderr
    );
    let tg = f.out.join("targets");
    let o = run_bounded(
        bin,
        &os(&[
            &"targets",
            &f.ds,
            &"--split",
            &"trainval",
            &"--resolution",
            &"320x96",
            &"--maps",
            &"--out",
            &tg,
        ]),
        &f.logs,
        "targets",
        cfg.timeout,
    );
    assert_eq!(
        o.code,
        Some(0),
        "targets on the clean fixtures: {}",
        o.stderr
    );
    let (_, targets, bad) = read_targets(&tg.join("trainval")).unwrap();
    assert!(bad.is_empty(), "clean targets: {bad:?}");
    let fix_boxes = fixture_ids()
        .into_iter()
        .map(|id| {
            let b = std::fs::read(fb.join(format!("{id}.txt"))).unwrap();
            (id, b)
        })
        .collect();
    std::fs::remove_dir_all(base.join("clean")).unwrap();
    Clean { fix_boxes, targets }
}

// ---------------------------------------------------------------------------
// The tests
// ---------------------------------------------------------------------------

/// Counts for the summary line, by kind and by operator.
#[derive(Default)]
struct Tally {
    kinds: BTreeMap<&'static str, usize>,
    seconds: BTreeMap<&'static str, f64>,
    ops: BTreeMap<&'static str, usize>,
    codes: BTreeMap<String, usize>,
}

impl Tally {
    fn add(&mut self, kind: Kind, m: &Mutant, took: Duration) {
        *self.kinds.entry(kind.name()).or_default() += 1;
        *self.seconds.entry(kind.name()).or_default() += took.as_secs_f64();
        for op in &m.ops {
            *self.ops.entry(op).or_default() += 1;
        }
    }

    fn print(&self, what: &str, n: usize, elapsed: Duration) {
        eprintln!(
            "fuzz: {what}: {n} cases in {:.1} s\n  kinds (cases, seconds): {:?}\n  operators: {:?}{}",
            elapsed.as_secs_f64(),
            self.kinds
                .iter()
                .map(|(k, n)| (*k, *n, format!("{:.1}", self.seconds[k])))
                .collect::<Vec<_>>(),
            self.ops,
            if self.codes.is_empty() {
                String::new()
            } else {
                format!("\n  exit codes: {:?}", self.codes)
            }
        );
    }
}

#[test]
fn fuzz_parsers() {
    let cfg = config();
    let start = Instant::now();
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    let cases = cfg.cases(cfg.parser_cases);
    for &index in &cases {
        let mut rng = Rng::for_case(cfg.seed, 1, index);
        let kinds = [
            Kind::Label,
            Kind::Result,
            Kind::Calib,
            Kind::Split,
            Kind::Sizes,
            Kind::Png,
        ];
        let kind = kinds[rng.weighted(&[35, 10, 25, 10, 10, 10])];
        let t = Instant::now();
        let m = mutate(&mut rng, kind, PARSER_FLOOD_MAX);
        let result = match kind {
            Kind::Label | Kind::Result => check_labels(&m.bytes),
            Kind::Calib => check_calib(&m.bytes),
            Kind::Split => check_split(&m.bytes),
            Kind::Sizes | Kind::SizeFlag => check_sizes(&m.bytes),
            Kind::Png => check_png(&m.bytes),
        };
        tally.add(kind, &m, t.elapsed());
        if let Err(e) = result {
            let dir = failure_dir(&cfg);
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("parser-{index}-{}.bin", kind.name()));
            std::fs::write(&path, &m.bytes).unwrap();
            failures.push(format!(
                "parser case {index} ({}: {} with {:?}): {e}\n    input: {} = {}\n    rerun: {}",
                kind.name(),
                m.seed_file,
                m.ops,
                path.display(),
                preview(&m.bytes),
                cfg.repro("fuzz_parsers", index)
            ));
        }
    }
    tally.print(
        &format!("parsers, seed {}", cfg.seed),
        cases.len(),
        start.elapsed(),
    );
    assert!(
        failures.is_empty(),
        "{} of {} parser cases failed (seed {}):\n{}",
        failures.len(),
        cases.len(),
        cfg.seed,
        failures.join("\n")
    );
}

#[test]
fn fuzz_commands() {
    let cfg = config();
    let start = Instant::now();
    let base = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "fuzz-commands-{}-{}",
        cfg.seed,
        std::process::id()
    ));
    std::fs::create_dir_all(&base).unwrap();
    let clean = clean_run(&base, &cfg);
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    let mut slowest = (Duration::ZERO, 0);
    let cases = cfg.cases(cfg.command_cases);
    for &index in &cases {
        let case = command_case(&cfg, index);
        let dir = base.join(format!("case-{index}"));
        let t = Instant::now();
        let (fails, codes) = run_command_case(&cfg, &case, &dir, &clean);
        tally.add(case.kind, &case.mutant, t.elapsed());
        if t.elapsed() > slowest.0 {
            slowest = (t.elapsed(), index);
        }
        if cfg.verbose {
            eprintln!(
                "fuzz: command case {index}: {} {} {:?}: {codes:?}",
                case.kind.name(),
                case.mutant.seed_file,
                case.mutant.ops
            );
        }
        for (name, code) in codes {
            let code = match code {
                Ok(Some(c)) => c.to_string(),
                Ok(None) => "signal".into(),
                Err(bug) => format!("skipped ({bug})"),
            };
            *tally.codes.entry(format!("{name}={code}")).or_default() += 1;
        }
        if fails.is_empty() {
            std::fs::remove_dir_all(&dir).unwrap();
            continue;
        }
        let keep = failure_dir(&cfg).join(format!("command-{index}"));
        let _ = std::fs::remove_dir_all(&keep);
        std::fs::create_dir_all(keep.parent().unwrap()).unwrap();
        let kept = std::fs::rename(&dir, &keep).is_ok();
        failures.push(format!(
            "command case {index} ({}: {} with {:?}{}): {} failures\n  {}\n  mutated input: {}\n  case folder: {}\n  rerun: {}",
            case.kind.name(),
            case.mutant.seed_file,
            case.mutant.ops,
            case.split.map(|s| format!(", ImageSets/{s}.txt")).unwrap_or_default(),
            fails.len(),
            fails.join("\n  "),
            preview(&case.mutant.bytes),
            if kept { keep.display().to_string() } else { dir.display().to_string() },
            cfg.repro("fuzz_commands", index)
        ));
    }
    let _ = std::fs::remove_dir_all(&base);
    tally.print(
        &format!("commands, seed {}", cfg.seed),
        cases.len(),
        start.elapsed(),
    );
    eprintln!(
        "  slowest case: {} ({:.1} s)",
        slowest.1,
        slowest.0.as_secs_f64()
    );
    assert!(
        failures.is_empty(),
        "{} of {} command cases failed (seed {}):\n{}",
        failures.len(),
        cases.len(),
        cfg.seed,
        failures.join("\n")
    );
}

/// The harness can fail: a changed input, a file written into the input,
/// a lost frame, a panic, an error line without a file, a hang and a
/// parser panic are each detected.
#[test]
fn fuzz_harness_detects_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let f = build_dataset(tmp.path());
    // A changed input file and a file written into the input.
    let before = snapshot(&f.ds);
    let label = f.ds.join("training/label_2/000003.txt");
    let mut bytes = std::fs::read(&label).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&label, &bytes).unwrap();
    std::fs::write(f.ds.join("training/label_2/stray.txt"), b"x").unwrap();
    let diff = snapshot_diff(&before, &snapshot(&f.ds));
    assert_eq!(diff.len(), 2, "{diff:?}");
    assert!(
        diff[0].contains("changed") && diff[0].contains("000003.txt"),
        "{diff:?}"
    );
    assert!(diff[1].contains("written into the input"), "{diff:?}");

    // A lost and a changed good frame of fix-boxes.
    let cfg = Config {
        seed: 0,
        parser_cases: 0,
        command_cases: 0,
        only: None,
        known: false,
        verbose: false,
        timeout: Duration::from_secs(1),
    };
    let clean: BTreeMap<String, Vec<u8>> = fixture_ids()
        .into_iter()
        .map(|id| {
            (
                id,
                b"Car 0 0 0 1.00 2.00 3.00 4.00 1 1 1 0 1 10 0\n".to_vec(),
            )
        })
        .collect();
    let out = f.out.join("fix-boxes");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("000000.txt"), &clean["000000"]).unwrap();
    std::fs::write(out.join("000004.txt"), b"changed\n").unwrap();
    let expect = Expect {
        good: vec!["000000".into(), "000002".into(), "000004".into()],
        run: fixture_ids(),
        usage_error: Some(false),
        frame_error: None,
        skip: Vec::new(),
    };
    let ok = Outcome {
        command: "test".into(),
        code: Some(1),
        signal: None,
        timed_out: false,
        elapsed: Duration::ZERO,
        stdout: String::new(),
        stderr: String::new(),
    };
    let fails = check_fix_boxes(&ok, &expect, &f, &out, &clean);
    assert_eq!(fails.len(), 2, "{fails:?}");
    assert!(fails[0].contains("good frame lost") && fails[0].contains("000002.txt"));
    assert!(fails[1].contains("000004 written differently"));

    // A panic, a crash and an error line that names no file.
    let panicked = Outcome {
        code: Some(101),
        stderr: "thread 'main' panicked at src/x.rs:1:1:\nboom\nerror: something went wrong\n"
            .into(),
        ..ok
    };
    let fails = check_outcome(&panicked);
    assert_eq!(fails.len(), 3, "{fails:?}");
    let crashed = Outcome {
        code: None,
        signal: Some(6),
        stderr: String::new(),
        ..panicked
    };
    assert!(check_outcome(&crashed)[0].contains("signal 6"));

    // A hang: killed after the timeout, reported.
    let t = Instant::now();
    let hang = run_bounded(
        Path::new("sleep"),
        &os(&[&"30"]),
        &f.logs,
        "sleep",
        Duration::from_millis(300),
    );
    assert!(t.elapsed() < Duration::from_secs(10));
    assert!(check_outcome(&hang)[0].starts_with("hang"), "{hang:?}");

    // A parser panic is caught and reported; a rewrite that touches more
    // than the box tokens is caught.
    let caught = no_panic("a parser", || -> usize { panic!("index out of bounds") });
    assert_eq!(
        caught.unwrap_err(),
        "a parser panicked: index out of bounds"
    );
    let line =
        b"Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n";
    let boxes_only =
        b"Car 0.00 0 1.85 1.00 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n";
    let more = b"Car 0.00 0 1.85 1.00 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.5\n";
    assert!(only_box_tokens_changed(line, boxes_only).is_ok());
    assert!(only_box_tokens_changed(line, more).is_err());

    // The generator is deterministic per case.
    let a = command_case(&cfg, 7);
    let b = command_case(&cfg, 7);
    assert_eq!(a.mutant.bytes, b.mutant.bytes);
    assert_eq!(a.kind, b.kind);
}

/// Known bug 1 (docs/fuzz.md): `show` on a frame without a PNG whose size
/// (from `--image-size` or `--image-sizes`) is huge allocates the whole
/// blank canvas: 100000x100000 aborts ("memory allocation of 30000000000
/// bytes failed", or the OOM killer without a memory limit), 4294967295 x
/// 4294967295 panics in the image crate ("Buffer length in
/// `ImageBuffer::new` overflows usize"). The correct behaviour: the frame
/// is refused with an error naming it (exit 1) and the other frames are
/// still drawn. Un-ignore (and run the campaign with
/// `KITTI_PREP_FUZZ_KNOWN=1`) once it is fixed.
#[test]
fn show_refuses_a_huge_blank_canvas() {
    let tmp = tempfile::tempdir().unwrap();
    let f = build_dataset(tmp.path());
    std::fs::remove_file(f.ds.join("training/image_2/000001.png")).unwrap();
    let bin = Path::new(env!("CARGO_BIN_EXE_kitti-prep"));
    for size in ["100000x100000", "4294967295x4294967295"] {
        let out = f.out.join(size);
        let o = run_bounded(
            bin,
            &os(&[
                &"show",
                &f.ds,
                &"000000",
                &"000001",
                &"--out",
                &out,
                &format!("--image-size={size}"),
            ]),
            &f.logs,
            "show",
            Duration::from_secs(60),
        );
        let fails = check_outcome(&o);
        assert!(fails.is_empty(), "{size}: {fails:?}\n{}", o.stderr);
        assert_eq!(o.code, Some(1), "{size}: {}", o.stderr);
        assert!(o.stderr.contains("000001"), "{size}: {}", o.stderr);
        assert!(
            out.join("000000.png").is_file(),
            "{size}: frame 000000 lost"
        );
    }
}

/// Known bug 2 (docs/fuzz.md): a label line that validate accepts (exit 0)
/// but whose projected 3D centre is astronomically far (here x = 1e20 m;
/// also h = 1e20 or z = 1e-20) makes `targets` and `show` panic in a debug
/// build, "attempt to add with overflow" at src/targets/encode.rs (the
/// heatmap index `cell.1 * out_w + cell.0` of a saturated `i64` cell); a
/// release build wraps and writes a meaningless `index` into objects.csv.
/// The correct behaviour: no panic, the object skipped (center_outside or
/// invalid_label), the frame's other objects and the other frames kept.
/// Un-ignore (and run the campaign with `KITTI_PREP_FUZZ_KNOWN=1`) once it
/// is fixed.
#[test]
fn targets_and_show_survive_a_far_away_object() {
    let tmp = tempfile::tempdir().unwrap();
    let f = build_dataset(tmp.path());
    let far =
        b"Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1e20 1.47 8.41 0.01\n";
    write_fresh(&f.ds.join("training/label_2/000001.txt"), far);
    assert!(centre_overflows(far));
    let bin = Path::new(env!("CARGO_BIN_EXE_kitti-prep"));
    let tg = f.out.join("targets");
    let sh = f.out.join("show");
    for (name, args) in [
        (
            "targets",
            os(&[&"targets", &f.ds, &"--split", &"trainval", &"--out", &tg]),
        ),
        ("show", os(&[&"show", &f.ds, &"000001", &"--out", &sh])),
    ] {
        let o = run_bounded(bin, &args, &f.logs, name, Duration::from_secs(60));
        let fails = check_outcome(&o);
        assert!(fails.is_empty(), "{name}: {fails:?}\n{}", o.stderr);
        assert!(matches!(o.code, Some(0 | 1)), "{name}: {}", o.stderr);
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tg.join("trainval/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["frames"].as_array().unwrap().len(), 6);
    assert!(sh.join("000001.png").is_file());
}
