//! `kitti-prep validate`: check every label, calib and image of a dataset.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use clap::Args;
use rayon::prelude::*;
use serde::Serialize;

use std::fmt::Write as _;

use super::args::{DatasetArgs, ImageSizeArgs, ProjectionArgs, ReportFormat};
use super::result_dir::{check_result_dir, expected_ids, Expected, KnownSizes};
use super::Outcome;
use crate::geometry::projection::Divisor;
use crate::io::write_stdout;
use crate::kitti::checks::{check_object, ObjectChecks};
use crate::kitti::frame::load_frame;
use crate::kitti::label::ReadNotes;
use crate::kitti::{Dataset, ImageSizeSource, Split};
use crate::problem::{Problem, Severity};

/// Check every frame of a KITTI dataset and report each problem with its
/// file, line and field.
///
/// Exit status: 0 when no errors were found, 1 when errors were (or, with
/// --strict, warnings), 2 when the command could not run.
#[derive(Debug, Clone, Args)]
pub struct ValidateArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/). With --results, optional: the
    /// frames whose results are expected (its split) and their image sizes.
    #[arg(required_unless_present = "results")]
    pub root: Option<PathBuf>,

    /// Split to check: a name (reads ImageSets/NAME.txt) or a file of ids.
    /// Default: every frame in label_2/. With --results, the ids the result
    /// folder must hold (a file of ids when there is no ROOT); default: the
    /// NNNNNN.txt files present.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Check a folder of detector result files (the label format with a
    /// score) instead of the dataset, by the rules `submit` and `eval` read
    /// them with (docs/submit.md): the file set, every line (errors: field
    /// count, non-numbers, NaN, unknown classes, inverted boxes,
    /// non-positive sizes), and the warnings (small boxes, boxes outside a
    /// known image, AOS off, angles, classes, scores).
    #[arg(long, value_name = "DIR")]
    pub results: Option<PathBuf>,

    /// Report format on stdout.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,

    /// Fail (exit 1) on warnings too.
    #[arg(long)]
    pub strict: bool,

    /// Largest accepted difference, in radians, between alpha and
    /// rotation_y - atan2(x, z).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "RAD",
        default_value_t = 0.2
    )]
    pub alpha_tolerance: f64,

    /// Warn when the IoU of an untruncated, unoccluded object's annotated
    /// box and its projected 3D box is below this.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "IOU",
        default_value_t = 0.5
    )]
    pub min_iou: f64,

    /// Treat frames without an image_2 PNG as errors.
    #[arg(long)]
    pub require_images: bool,

    /// In text output, print at most this many warnings per check (0: all).
    /// Errors are always printed; JSON always lists everything.
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub max_warnings: usize,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,

    #[command(flatten)]
    pub projection: ProjectionArgs,
}

#[derive(Debug, Default, Serialize, Clone, Copy)]
pub struct Counts {
    pub errors: usize,
    pub warnings: usize,
}

/// The JSON report (`--format json`), schema `kitti-prep/validate/1`.
#[derive(Debug, Serialize)]
pub struct Report {
    pub schema: &'static str,
    pub version: &'static str,
    /// The dataset root, or the result folder with --results.
    pub root: PathBuf,
    /// With --results: `frames` counts result files and `objects` detections.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub results: bool,
    pub split: String,
    pub frames: usize,
    pub objects: usize,
    pub image_sizes: BTreeMap<&'static str, usize>,
    pub passed: bool,
    pub strict: bool,
    pub totals: Counts,
    pub by_check: BTreeMap<&'static str, Counts>,
    pub problems: Vec<Problem>,
    /// What was read and ignored (`--results`: lines of classes the
    /// benchmark does not evaluate).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

impl From<&ValidateArgs> for ObjectChecks {
    fn from(args: &ValidateArgs) -> Self {
        ObjectChecks {
            alpha_tolerance: args.alpha_tolerance,
            min_iou: args.min_iou,
            near: args.projection.near,
        }
    }
}

pub fn run(args: &ValidateArgs) -> anyhow::Result<Outcome> {
    if let Some(dir) = &args.results {
        return run_results(args, dir);
    }
    let root = args
        .root
        .as_ref()
        .expect("clap requires ROOT without --results");
    let checks = ObjectChecks::from(args);
    let divisor: Divisor = args.projection.projection;
    let (ds, split) = Dataset::open_split(root, args.dataset.profile()?, args.split.as_deref())?;
    let sizes = args.sizes.load()?;

    let mut problems = check_layout(&ds, &split);

    let per_frame: Vec<FrameCheck> = split
        .ids
        .par_iter()
        .map(|id| {
            let mut frame = load_frame(&ds, id, &sizes);
            let mut objects = 0;
            if let (Some(labels), Some(((w, h), _))) = (&frame.labels, frame.size) {
                let camera = frame.calib.as_ref().and_then(|c| c.camera(divisor));
                let path = ds.label_path(id);
                for (line, label) in labels.objects() {
                    objects += 1;
                    frame.problems.extend(
                        check_object(label, line, (w, h), camera.as_ref(), &checks)
                            .into_iter()
                            .map(|p| p.in_file(&path, Some(id))),
                    );
                }
            }
            if args.require_images && frame.size.is_some_and(|(_, s)| !s.is_image_file()) {
                let mut p = Problem::new(
                    Severity::Error,
                    "image_missing",
                    Some(&ds.image_path(id)),
                    "image does not exist",
                );
                p.frame = Some(id.clone());
                frame.problems.push(p);
            }
            let notes = frame
                .labels
                .as_ref()
                .map(|l| l.notes.clone())
                .unwrap_or_default();
            (frame.problems, objects, frame.size.map(|s| s.1), notes)
        })
        .collect();

    let mut image_sizes: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut objects = 0;
    let mut read_notes = ReadNotes::default();
    for (ps, n, src, notes) in per_frame {
        problems.extend(ps);
        objects += n;
        read_notes.add(&notes);
        if let Some(src) = src {
            *image_sizes.entry(src.as_str()).or_default() += 1;
        }
    }
    let defaulted = image_sizes.get("default").copied().unwrap_or(0);
    if defaulted > 0 {
        let (w, h) = ds.profile.default_image_size;
        problems.push(Problem::new(
            Severity::Warning,
            "image_size_default",
            None,
            format!(
                "{defaulted} frames have no PNG and no size from --image-size/--image-sizes: assumed {w}x{h}; \
                 box bounds and projected boxes of other recording days may be off{}",
                jpg_note(&ds)
            ),
        ));
    }

    let (by_check, totals) = count_by_check(&problems);
    let passed = totals.errors == 0 && !(args.strict && totals.warnings > 0);
    let report = Report {
        schema: "kitti-prep/validate/1",
        version: env!("CARGO_PKG_VERSION"),
        root: root.clone(),
        results: false,
        split: split.name.clone(),
        frames: split.ids.len(),
        objects,
        image_sizes,
        passed,
        strict: args.strict,
        totals,
        by_check,
        problems,
        notes: read_notes.describe(ds.profile),
    };
    write_report(&report, args)
}

/// One frame's problems, objects, image-size source and what the
/// profile's label rules changed.
type FrameCheck = (Vec<Problem>, usize, Option<ImageSizeSource>, ReadNotes);

/// `validate --results DIR`: the result folder checked as `submit` checks
/// it, reported as the dataset is.
fn run_results(args: &ValidateArgs, dir: &Path) -> anyhow::Result<Outcome> {
    if !dir.is_dir() {
        anyhow::bail!("--results {} is not a folder", dir.display());
    }
    let mut sizes = KnownSizes {
        images: None,
        sizes: args.sizes.load()?,
    };
    let (expected, split_name) = match (&args.root, &args.split) {
        (Some(root), split) => {
            let ds = Dataset::open_as(root, args.dataset.profile()?)?;
            let split = ds.split(split.as_deref())?;
            sizes.images = Some(ds.image_dir.clone());
            (Expected::Ids(split.ids.into_iter().collect()), split.name)
        }
        (None, Some(file)) => {
            let file = PathBuf::from(file);
            (
                Expected::Ids(expected_ids(&file)?),
                file.display().to_string(),
            )
        }
        (None, None) => (Expected::Present, "the files present".to_string()),
    };
    let folder = check_result_dir(dir, &expected, &sizes)?;
    if folder.files.is_empty() && matches!(expected, Expected::Present) {
        anyhow::bail!(
            "--results {}: no result file (NNNNNN.txt) in the folder",
            dir.display()
        );
    }
    let (by_check, totals) = count_by_check(&folder.problems);
    let passed = totals.errors == 0 && !(args.strict && totals.warnings > 0);
    let report = Report {
        schema: "kitti-prep/validate/1",
        version: env!("CARGO_PKG_VERSION"),
        root: dir.to_path_buf(),
        results: true,
        split: split_name,
        frames: folder.files.len(),
        objects: folder.detections,
        image_sizes: BTreeMap::new(),
        passed,
        strict: args.strict,
        totals,
        by_check,
        problems: folder.problems,
        notes: folder.notes,
    };
    write_report(&report, args)
}

fn write_report(report: &Report, args: &ValidateArgs) -> anyhow::Result<Outcome> {
    let text = match args.format {
        ReportFormat::Json => serde_json::to_string_pretty(report)? + "\n",
        ReportFormat::Text => text_report(report, args.max_warnings),
    };
    write_stdout(&text)?;
    Ok(if report.passed {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

/// What to add to the "no PNG" warning when the image folder holds JPEG
/// images: sizes are read from PNG headers only.
fn jpg_note(ds: &Dataset) -> String {
    if crate::kitti::png::is_jpeg_ext(&ds.profile.layout.image_ext) {
        return String::new();
    }
    let image_dir = &ds.image_dir;
    let jpgs = ["jpg", "jpeg", "JPG", "JPEG"]
        .iter()
        .map(|e| crate::kitti::dataset::list_stems(image_dir, e).len())
        .sum::<usize>();
    if jpgs == 0 {
        return String::new();
    }
    format!(
        " ({} holds {jpgs} .jpg images: profile {} reads .{} images; \
         give a profile whose images are .jpg (--dataset), --image-sizes, or convert the images to PNG)",
        image_dir.display(),
        ds.profile.name,
        ds.profile.layout.image_ext
    )
}

/// Errors and warnings by check, and in total.
fn count_by_check(problems: &[Problem]) -> (BTreeMap<&'static str, Counts>, Counts) {
    let mut by_check: BTreeMap<&'static str, Counts> = BTreeMap::new();
    let mut totals = Counts::default();
    for p in problems {
        let c = by_check.entry(p.check).or_default();
        match p.severity {
            Severity::Error => {
                c.errors += 1;
                totals.errors += 1;
            }
            Severity::Warning => {
                c.warnings += 1;
                totals.warnings += 1;
            }
        }
    }
    (by_check, totals)
}

/// Dataset-level checks: folders exist, split ids have files, the standard
/// splits are consistent (train and val disjoint, trainval their union).
fn check_layout(ds: &Dataset, split: &Split) -> Vec<Problem> {
    let mut out = Vec::new();
    for dir in [&ds.label_dir, &ds.calib_dir] {
        if !dir.is_dir() {
            out.push(Problem::new(
                Severity::Error,
                "layout",
                Some(dir),
                "folder does not exist",
            ));
        }
    }
    if !ds.image_dir.is_dir() {
        out.push(Problem::new(
            Severity::Warning,
            "layout",
            Some(&ds.image_dir),
            "folder does not exist: image sizes fall back",
        ));
    }
    let mut seen = HashSet::new();
    for id in &split.ids {
        if !seen.insert(id.as_str()) {
            out.push(Problem::new(
                Severity::Warning,
                "split",
                split.file.as_deref(),
                format!("frame {id} is listed twice"),
            ));
        }
    }
    let Some(sets) = &ds.imagesets_dir else {
        return out;
    };
    let read = |name: &str| -> Option<(PathBuf, Vec<String>)> {
        let p = sets.join(format!("{name}.txt"));
        let text = std::fs::read_to_string(&p).ok()?;
        Some((p, text.split_whitespace().map(str::to_owned).collect()))
    };
    let on_disk: HashSet<String> = ds.frame_ids_on_disk().into_iter().collect();
    let (train, val, trainval) = (read("train"), read("val"), read("trainval"));
    for (path, list) in [&train, &val, &trainval].into_iter().flatten() {
        let missing: Vec<&String> = list.iter().filter(|id| !on_disk.contains(*id)).collect();
        if let Some(first) = missing.first() {
            out.push(Problem::new(
                Severity::Error,
                "split",
                Some(path),
                format!("{} ids have no label file (first: {first})", missing.len()),
            ));
        }
    }
    if let (Some((tp, t)), Some((_, v))) = (&train, &val) {
        let t: HashSet<&String> = t.iter().collect();
        let both: Vec<&String> = v.iter().filter(|id| t.contains(id)).collect();
        if let Some(first) = both.first() {
            out.push(Problem::new(
                Severity::Error,
                "split",
                Some(tp),
                format!("train and val share {} frames (first: {first})", both.len()),
            ));
        }
        if let Some((tvp, tv)) = &trainval {
            let union: HashSet<&String> = t.iter().copied().chain(v.iter()).collect();
            let tv: HashSet<&String> = tv.iter().collect();
            if union != tv {
                out.push(Problem::new(
                    Severity::Warning,
                    "split",
                    Some(tvp),
                    "trainval is not the union of train and val",
                ));
            }
        }
    }
    out
}

/// The text report: every error and the first warnings of each check, a
/// summary line and the table of checks.
fn text_report(report: &Report, max_warnings: usize) -> String {
    let mut out = String::new();
    let mut shown: BTreeMap<&str, usize> = BTreeMap::new();
    let mut sorted: Vec<&Problem> = report.problems.iter().collect();
    sorted.sort_by(|a, b| (a.severity, &a.file, a.line).cmp(&(b.severity, &b.file, b.line)));
    for p in sorted {
        if p.severity == Severity::Warning {
            let n = shown.entry(p.check).or_default();
            *n += 1;
            if max_warnings > 0 && *n > max_warnings {
                continue;
            }
        }
        let _ = writeln!(out, "{p}");
    }
    for n in &report.notes {
        let _ = writeln!(out, "note: {n}");
    }
    let sizes: Vec<String> = report
        .image_sizes
        .iter()
        .map(|(k, v)| format!("{v} from {k}"))
        .collect();
    out.push('\n');
    if report.results {
        let _ = writeln!(
            out,
            "validated {} result files ({} detections) of split '{}' in {}",
            report.frames,
            report.objects,
            report.split,
            report.root.display(),
        );
    } else {
        let _ = writeln!(
            out,
            "validated {} frames ({} objects) of split '{}' in {}; image sizes: {}",
            report.frames,
            report.objects,
            report.split,
            report.root.display(),
            if sizes.is_empty() {
                "none".into()
            } else {
                sizes.join(", ")
            }
        );
    }
    if !report.by_check.is_empty() {
        out.push('\n');
        let _ = writeln!(out, "| check | errors | warnings |");
        let _ = writeln!(out, "|---|---:|---:|");
        for (check, c) in &report.by_check {
            let _ = writeln!(out, "| {check} | {} | {} |", c.errors, c.warnings);
        }
        let _ = writeln!(
            out,
            "| **total** | {} | {} |",
            report.totals.errors, report.totals.warnings
        );
    }
    let hidden: usize = shown.values().map(|n| n.saturating_sub(max_warnings)).sum();
    if max_warnings > 0 && hidden > 0 {
        let _ = writeln!(out, "\n({hidden} more warnings not shown: --max-warnings 0 or --format json lists them all)");
    }
    let _ = writeln!(
        out,
        "\n{}: {} errors, {} warnings{}",
        if report.passed { "PASSED" } else { "FAILED" },
        report.totals.errors,
        report.totals.warnings,
        if report.strict {
            " (strict: warnings fail)"
        } else {
            ""
        }
    );
    out
}
