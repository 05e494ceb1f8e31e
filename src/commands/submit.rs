//! `kitti-prep submit`: check a result folder against the rules of the
//! KITTI benchmark's devkit and pack it into the zip the server takes.
//! The line rules are the library's (`crate::kitti::results`); this module
//! checks the file set, gathers the problems and writes the zip.

use std::collections::BTreeSet;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use rayon::prelude::*;
use serde_json::json;

use super::args::ReportFormat;
use super::Outcome;
use crate::errln;
use crate::io::{read_small, refuse_overlap, write_atomic, write_stdout};
use crate::kitti::dataset::split_ids;
use crate::kitti::results::{check_result_file, BENCHMARK_CLASSES, MIN_HEIGHT_PX};
use crate::problem::{Problem, Severity};

/// The frames of the KITTI object test set, 000000 to 007517.
pub const TEST_FRAMES: usize = 7518;

/// Check detector results for the KITTI object benchmark and pack them into
/// a zip for upload.
///
/// Errors (exit 1, nothing written): the files are not exactly one
/// NNNNNN.txt per test frame (000000..007517, or the ids of --split), with
/// the missing and extra ones named; a subfolder; a line the devkit would
/// drop or misread (not 16 fields, a non-number, NaN or inf, a type that is
/// not a KITTI class spelled as KITTI does, x1 >= x2 or y1 >= y2, a 3D size
/// that is not positive), with file, line and field.
///
/// Warnings (exit 0, or 1 with --strict): 2D boxes under 25 px high; alpha
/// = -10 (AOS off); alpha or rotation_y outside [-pi, pi]; classes the
/// benchmark does not evaluate; a benchmark class never detected; more than
/// 100 detections in a frame; all scores equal; CRLF line endings; a model
/// trained on `train` only (--trained-on).
///
/// The zip holds the files at its root, sorted, deflated, with a fixed
/// timestamp (1980-01-01) and mode, so the same folder always gives the
/// same bytes; it is written to a temporary file and renamed.
#[derive(Debug, Clone, Args)]
pub struct SubmitArgs {
    /// Result folder: one NNNNNN.txt per test frame in the label format
    /// with a 16th field, the score.
    #[arg(value_name = "RESULT_DIR")]
    pub result_dir: PathBuf,

    /// The zip to write. An existing file is kept (exit 2) unless --force.
    #[arg(long, value_name = "FILE.zip")]
    pub out: PathBuf,

    /// A file of frame ids the folder must hold exactly, in place of the
    /// 7518 test frames (000000..007517).
    #[arg(long, value_name = "FILE")]
    pub split: Option<PathBuf>,

    /// The targets manifest (manifest.json, or its folder) or a JSON
    /// checkpoint record the model was trained from: a warning when its
    /// `split` is `train` (a test submission is usually trained on
    /// trainval).
    #[arg(long, value_name = "MANIFEST_OR_CKPT")]
    pub trained_on: Option<PathBuf>,

    /// Treat warnings as errors: exit 1 and write nothing.
    #[arg(long)]
    pub strict: bool,

    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,

    /// Report format on stdout: a summary, or one JSON object
    /// `{"written", "out", "files", "detections", "zip_bytes", "errors",
    /// "warnings", "problems": [...]}`.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,
}

/// What the folder holds, read once.
struct Listing {
    /// `(id, path)` of the expected files present, sorted by id.
    present: Vec<(String, PathBuf)>,
    problems: Vec<Problem>,
}

/// Lists `dir` against the expected ids: missing and extra files and
/// subfolders become errors naming them.
fn list_results(dir: &Path, expected: &BTreeSet<String>) -> anyhow::Result<Listing> {
    let mut present = Vec::new();
    let mut extra = Vec::new();
    let mut subfolders = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        let meta =
            std::fs::metadata(&path).with_context(|| format!("cannot read {}", path.display()))?;
        if meta.is_dir() {
            subfolders.push(name);
            continue;
        }
        match name.strip_suffix(".txt") {
            Some(id) if expected.contains(id) => present.push((id.to_string(), path)),
            _ => extra.push(name),
        }
    }
    present.sort();
    extra.sort();
    subfolders.sort();
    let have: BTreeSet<&str> = present.iter().map(|(id, _)| id.as_str()).collect();
    let missing: Vec<String> = expected
        .iter()
        .filter(|id| !have.contains(id.as_str()))
        .map(|id| format!("{id}.txt"))
        .collect();
    let mut problems = Vec::new();
    let mut named = |check: &'static str, what: &str, names: &[String]| {
        if names.is_empty() {
            return;
        }
        const SHOWN: usize = 20;
        let mut list = names
            .iter()
            .take(SHOWN)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        if names.len() > SHOWN {
            list.push_str(&format!(", and {} more", names.len() - SHOWN));
        }
        problems.push(Problem::new(
            Severity::Error,
            check,
            Some(dir),
            format!("{} {what}: {list}", names.len()),
        ));
    };
    named("missing_file", "expected files missing", &missing);
    named(
        "extra_file",
        "files that are not an expected NNNNNN.txt",
        &extra,
    );
    named(
        "subfolder",
        "subfolders (the server wants the files at the zip's root)",
        &subfolders,
    );
    Ok(Listing { present, problems })
}

/// The split a `--trained-on` file says the model was trained on.
fn trained_split(path: &Path) -> anyhow::Result<Option<String>> {
    let file = if path.is_dir() {
        path.join("manifest.json")
    } else {
        path.to_path_buf()
    };
    let bytes = read_small(&file).with_context(|| format!("cannot read {}", file.display()))?;
    let value: serde_json::Value = serde_json::from_slice(&bytes).with_context(|| {
        format!(
            "{}: not JSON; --trained-on takes a targets manifest or a JSON checkpoint record",
            file.display()
        )
    })?;
    Ok(value
        .get("split")
        .and_then(|s| s.as_str())
        .map(str::to_owned))
}

/// Builds the zip in memory: `files` (name, bytes) in the order given,
/// deflated, each with the same timestamp and mode.
pub fn build_zip(files: &[(String, &[u8])]) -> anyhow::Result<Vec<u8>> {
    use zip::write::SimpleFileOptions;
    let options = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .compression_level(Some(6))
        .last_modified_time(zip::DateTime::default())
        .unix_permissions(0o644);
    let mut writer = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, bytes) in files {
        writer
            .start_file(name.as_str(), options)
            .with_context(|| format!("cannot add {name} to the zip"))?;
        writer
            .write_all(bytes)
            .with_context(|| format!("cannot add {name} to the zip"))?;
    }
    Ok(writer
        .finish()
        .context("cannot finish the zip")?
        .into_inner())
}

pub fn run(args: &SubmitArgs) -> anyhow::Result<Outcome> {
    let dir = &args.result_dir;
    if !dir.is_dir() {
        anyhow::bail!("{} is not a folder", dir.display());
    }
    refuse_overlap("--out", &args.out, &[dir])?;
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "--out {} exists; it is kept (pass --force to replace it)",
            args.out.display()
        );
    }
    let expected: BTreeSet<String> = match &args.split {
        Some(file) => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read --split {}", file.display()))?;
            split_ids(&text, file)?.into_iter().collect()
        }
        None => (0..TEST_FRAMES).map(|i| format!("{i:06}")).collect(),
    };
    let trained = match &args.trained_on {
        Some(path) => trained_split(path)?,
        None => None,
    };

    let listing = list_results(dir, &expected)?;
    let mut problems = listing.problems;
    let checked: Vec<_> = listing
        .present
        .par_iter()
        .map(|(id, path)| {
            let bytes =
                read_small(path).with_context(|| format!("cannot read {}", path.display()))?;
            Ok((id, path, check_result_file(bytes)))
        })
        .collect::<anyhow::Result<_>>()?;

    let mut detections = 0;
    let mut detected = [false; 3];
    let mut score_range: Option<(f64, f64)> = None;
    let mut alpha_off_files = Vec::new();
    // small_box: lines, files, and the first file:line.
    let mut small = (0, 0, None::<String>);
    for (id, path, check) in &checked {
        detections += check.detections;
        for (d, c) in detected.iter_mut().zip(check.detected) {
            *d |= c;
        }
        if let Some((lo, hi)) = check.score_range {
            score_range = Some(match score_range {
                None => (lo, hi),
                Some((a, b)) => (a.min(lo), b.max(hi)),
            });
        }
        if check.alpha_off > 0 {
            alpha_off_files.push(format!("{id}.txt"));
        }
        if let Some(line) = check.first_small_box {
            small.0 += check.small_boxes;
            small.1 += 1;
            small.2.get_or_insert_with(|| format!("{id}.txt:{line}"));
        }
        problems.extend(
            check
                .problems
                .iter()
                .cloned()
                .map(|p| p.in_file(path, Some(id))),
        );
    }
    let whole = |check: &'static str, message: String| {
        Problem::new(Severity::Warning, check, Some(dir), message)
    };
    if !alpha_off_files.is_empty() {
        problems.push(whole(
            "alpha_off",
            format!(
                "alpha = -10 in {} files (first {}): the benchmark reports no AOS",
                alpha_off_files.len(),
                alpha_off_files[0]
            ),
        ));
    }
    if let (lines, files, Some(first)) = small {
        problems.push(whole(
            "small_box",
            format!(
                "2D height under {MIN_HEIGHT_PX} px in {lines} {} of {files} {} (first {first}): \
                 never matched by the devkit",
                if lines == 1 { "line" } else { "lines" },
                if files == 1 { "file" } else { "files" },
            ),
        ));
    }
    if !checked.is_empty() {
        for (class, found) in BENCHMARK_CLASSES.iter().zip(detected) {
            if !found {
                problems.push(whole(
                    "class_never_detected",
                    format!(
                        "no {} detection in any file: the devkit does not evaluate the class",
                        class.name()
                    ),
                ));
            }
        }
    }
    if let Some((lo, hi)) = score_range {
        if detections > 1 && lo == hi {
            problems.push(whole(
                "equal_scores",
                format!(
                    "all {detections} scores are {lo}: the precision-recall curve has one point"
                ),
            ));
        }
    }
    if trained.as_deref() == Some("train") {
        let path = args.trained_on.as_deref().expect("set with trained");
        problems.push(Problem::new(
            Severity::Warning,
            "trained_on_train",
            Some(path),
            "the model was trained on `train` only; test submissions are usually trained on \
             trainval",
        ));
    }

    let errors = problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .count();
    let warnings = problems.len() - errors;
    let refused = errors > 0 || (args.strict && warnings > 0);

    let mut zip_bytes = None;
    if !refused {
        let files: Vec<(String, &[u8])> = checked
            .iter()
            .map(|(id, _, c)| (format!("{id}.txt"), c.file.bytes.as_slice()))
            .collect();
        let bytes = build_zip(&files)?;
        write_atomic(&args.out, &bytes)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
        zip_bytes = Some(bytes.len());
    }

    match args.format {
        ReportFormat::Text => {
            for p in &problems {
                errln!("{p}");
            }
            let summary = match zip_bytes {
                Some(n) => format!(
                    "wrote {}: {} files, {detections} detections, {n} bytes ({errors} errors, {warnings} warnings)\n",
                    args.out.display(),
                    checked.len(),
                ),
                None => format!(
                    "not written: {errors} errors, {warnings} warnings{}\n",
                    if errors == 0 { " (--strict)" } else { "" }
                ),
            };
            write_stdout(&summary)?;
        }
        ReportFormat::Json => {
            let report = json!({
                "written": zip_bytes.is_some(),
                "out": args.out,
                "files": checked.len(),
                "detections": detections,
                "zip_bytes": zip_bytes,
                "errors": errors,
                "warnings": warnings,
                "problems": problems,
            });
            write_stdout(&format!("{report}\n"))?;
        }
    }
    Ok(if refused {
        Outcome::DataErrors
    } else {
        Outcome::Success
    })
}
