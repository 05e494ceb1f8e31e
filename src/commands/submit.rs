//! `kitti-prep submit`: check a result folder against the rules of the
//! KITTI benchmark's devkit and pack it into the zip the server takes.
//! The line rules are the library's (`crate::kitti::results`); this module
//! checks the file set, gathers the problems and writes the zip.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use serde_json::json;

use super::args::{ImageSizeArgs, ReportFormat};
use super::result_dir::{check_result_dir, expected_ids, Expected, KnownSizes};
use super::Outcome;
use crate::errln;
use crate::io::{check_output, read_small, write_atomic, write_stdout, OutputKind};
use crate::problem::{Problem, Severity};

/// The frames of the KITTI object test set, 000000 to 007517.
pub const TEST_FRAMES: usize = 7518;

/// Check detector results for the KITTI object benchmark and pack them into
/// a zip for upload.
///
/// Always KITTI's server format, so no --dataset: results of another
/// dataset's classes go to that benchmark's own server (normalize a root
/// to KITTI first for KITTI's).
///
/// Errors (exit 1, nothing written): the files are not exactly one
/// NNNNNN.txt per test frame (000000..007517, or the ids of --split), with
/// the missing and extra ones named; a subfolder; a line the devkit would
/// drop or misread (not 16 fields, a non-number, NaN or inf, a type that is
/// not a KITTI class in any case, x1 >= x2 or y1 >= y2, a 3D size
/// that is not positive), with file, line and field.
///
/// Warnings (exit 0, or 1 with --strict): 2D boxes under 25 px high; boxes
/// outside the image (where its size is known: --images, --image-sizes,
/// --image-size); alpha = -10 (AOS off); alpha or rotation_y outside [-pi,
/// pi]; class names in another case than KITTI's (the devkit reads `car`
/// as Car); classes the benchmark does not evaluate; a benchmark class
/// never detected; more than 100 detections in a frame; all scores equal;
/// CRLF line endings; a model trained on `train` only (--trained-on).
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

    /// The targets manifest (manifest.json, or its folder) or the
    /// kitti-train checkpoint (.safetensors) of the model: a warning when
    /// it was trained on `train` only (a test submission is usually
    /// trained on trainval), or when the file does not say.
    #[arg(long, value_name = "MANIFEST_OR_CKPT")]
    pub trained_on: Option<PathBuf>,

    /// The test images (a folder of NNNNNN.png, e.g. testing/image_2): their
    /// sizes, read from the PNG headers, decide which boxes lie outside the
    /// image. Frames without a PNG use --image-sizes or --image-size; where
    /// no size is known, that check is skipped.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,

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

/// The split a `--trained-on` file says the model was trained on: the
/// `split` of a targets manifest (the file, or its folder), or the
/// `kitti-train/split` metadata of a kitti-train checkpoint. `Ok(None)`
/// when the file does not record it.
fn trained_split(path: &Path) -> anyhow::Result<Option<String>> {
    let file = if path.is_dir() {
        path.join("manifest.json")
    } else {
        path.to_path_buf()
    };
    if file.extension().is_some_and(|e| e == "safetensors") {
        let metadata = safetensors_metadata(&file)?;
        return Ok(metadata
            .get(CHECKPOINT_SPLIT_KEY)
            .and_then(|s| s.as_str())
            .map(str::to_owned));
    }
    let bytes = read_small(&file).with_context(|| format!("cannot read {}", file.display()))?;
    let value: serde_json::Value = serde_json::from_slice(&bytes).with_context(|| {
        format!(
            "{}: not JSON; --trained-on takes a targets manifest (manifest.json or its folder) \
             or a kitti-train checkpoint (.safetensors)",
            file.display()
        )
    })?;
    Ok(value
        .get("split")
        .and_then(|s| s.as_str())
        .map(str::to_owned))
}

/// The metadata key under which `kitti-train fit` records the split of its
/// targets in a checkpoint.
pub const CHECKPOINT_SPLIT_KEY: &str = "kitti-train/split";

/// The `__metadata__` table of a safetensors file. The format begins with
/// the header's length as a little-endian u64, then the header, a JSON
/// object; only those bytes are read, not the tensors.
fn safetensors_metadata(file: &Path) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    use std::io::Read as _;
    let not = |why: &str| format!("{}: not a safetensors checkpoint ({why})", file.display());
    let mut f =
        std::fs::File::open(file).with_context(|| format!("cannot read {}", file.display()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .with_context(|| not("shorter than 8 bytes"))?;
    let len = u64::from_le_bytes(len);
    // The format caps the header at 100 MB.
    anyhow::ensure!(len <= 100_000_000, not("header length over 100 MB"));
    let mut header = vec![0u8; len as usize];
    f.read_exact(&mut header)
        .with_context(|| not("header cut short"))?;
    let value: serde_json::Value =
        serde_json::from_slice(&header).with_context(|| not("header is not JSON"))?;
    Ok(value
        .get("__metadata__")
        .and_then(|m| m.as_object())
        .cloned()
        .unwrap_or_default())
}

/// Without the `submit` feature: an error naming it.
#[cfg(not(feature = "submit"))]
pub fn build_zip(_files: &[(String, &[u8])]) -> anyhow::Result<Vec<u8>> {
    Err(crate::features::missing(
        "submit",
        "zip",
        "the submission zip",
    ))
}

/// Builds the zip in memory: `files` (name, bytes) in the order given,
/// deflated, each with the same timestamp and mode.
#[cfg(feature = "submit")]
pub fn build_zip(files: &[(String, &[u8])]) -> anyhow::Result<Vec<u8>> {
    use std::io::Write as _;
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
    if cfg!(not(feature = "submit")) {
        return Err(crate::features::missing(
            "submit",
            "zip",
            "kitti-prep submit",
        ));
    }
    let dir = &args.result_dir;
    if !dir.is_dir() {
        anyhow::bail!("{} is not a folder", dir.display());
    }
    let mut inputs: Vec<&Path> = vec![dir.as_path()];
    inputs.extend(args.split.as_deref());
    inputs.extend(args.trained_on.as_deref());
    inputs.extend(args.images.as_deref());
    inputs.extend(args.sizes.image_sizes.as_deref());
    check_output("--out", &args.out, OutputKind::File, &inputs)?;
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "--out {} exists; it is kept (pass --force to replace it)",
            args.out.display()
        );
    }
    let expected = match &args.split {
        Some(file) => expected_ids(file)?,
        None => (0..TEST_FRAMES).map(|i| format!("{i:06}")).collect(),
    };
    let trained = match &args.trained_on {
        Some(path) => Some(trained_split(path)?),
        None => None,
    };
    let sizes = KnownSizes {
        images: args.images.clone(),
        sizes: args.sizes.load()?,
    };

    let mut folder = check_result_dir(dir, &Expected::Ids(expected), &sizes)?;
    if let (Some(path), Some(split)) = (&args.trained_on, &trained) {
        let warning = |check, message: &str| {
            Problem::new(Severity::Warning, check, Some(path), message.to_string())
        };
        match split.as_deref() {
            Some("train") => folder.problems.push(warning(
                "trained_on_train",
                "the model was trained on `train` only; test submissions are usually trained \
                 on trainval",
            )),
            Some(_) => {}
            None => folder.problems.push(warning(
                "trained_on_unknown",
                "the file does not record the split the model was trained on",
            )),
        }
    }

    let (errors, warnings) = (folder.errors(), folder.warnings());
    let refused = errors > 0 || (args.strict && warnings > 0);
    let mut zip_bytes = None;
    if !refused {
        let files: Vec<(String, &[u8])> = folder
            .files
            .iter()
            .map(|f| (format!("{}.txt", f.id), f.check.file.bytes.as_slice()))
            .collect();
        let bytes = build_zip(&files)?;
        write_atomic(&args.out, &bytes)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
        zip_bytes = Some(bytes.len());
    }

    let (files, detections) = (folder.files.len(), folder.detections);
    match args.format {
        ReportFormat::Text => {
            for p in &folder.problems {
                errln!("{p}");
            }
            for n in &folder.notes {
                errln!("note: {n}");
            }
            let summary = match zip_bytes {
                Some(n) => format!(
                    "wrote {}: {files} files, {detections} detections, {n} bytes \
                     ({errors} errors, {warnings} warnings)\n",
                    args.out.display(),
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
                "files": files,
                "detections": detections,
                "zip_bytes": zip_bytes,
                "errors": errors,
                "warnings": warnings,
                "problems": folder.problems,
                "notes": folder.notes,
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
