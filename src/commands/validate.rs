//! `kitti-prep validate`: check every label, calib and image of a dataset.

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;

use clap::Args;
use rayon::prelude::*;
use serde::Serialize;

use super::frame::load_frame;
use super::Outcome;
use crate::cli::{ImageSizeArgs, ProjectionArgs, ReportFormat};
use crate::geometry::angles::{alpha_from_ry, angle_diff};
use crate::geometry::box_corners;
use crate::geometry::iou::iou_2d;
use crate::geometry::projection::{project_box, Camera, ClipMode, Divisor, ProjectionStatus};
use crate::kitti::{Dataset, ImageSizeSource, Label, Split};
use crate::problem::{LineProblem, Problem, Severity};

/// Check every frame of a KITTI dataset and report each problem with its
/// file, line and field.
///
/// Exit status: 0 when no errors were found, 1 when errors were (or, with
/// --strict, warnings), 2 when the command could not run.
#[derive(Debug, Clone, Args)]
pub struct ValidateArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Split to check: a name (reads ImageSets/NAME.txt) or a file of ids.
    /// Default: every frame in label_2/.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// Report format on stdout.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,

    /// Fail (exit 1) on warnings too.
    #[arg(long)]
    pub strict: bool,

    /// Largest accepted difference, in radians, between alpha and
    /// rotation_y - atan2(x, z).
    #[arg(long, value_name = "RAD", default_value_t = 0.2)]
    pub alpha_tolerance: f64,

    /// Warn when the IoU of an untruncated, unoccluded object's annotated
    /// box and its projected 3D box is below this.
    #[arg(long, value_name = "IOU", default_value_t = 0.5)]
    pub min_iou: f64,

    /// Treat frames without an image_2 PNG as errors.
    #[arg(long)]
    pub require_images: bool,

    /// In text output, print at most this many warnings per check (0: all).
    /// Errors are always printed; JSON always lists everything.
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub max_warnings: usize,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,

    #[command(flatten)]
    pub projection: ProjectionArgs,
}

/// Per-object thresholds.
#[derive(Debug, Clone, Copy)]
pub struct ObjectChecks {
    pub alpha_tolerance: f64,
    pub min_iou: f64,
    pub near: f64,
}

/// Bounds slack: the canvas bound is W - 1 in the annotations but W in some
/// tools, so a box up to a pixel past W - 1 is a warning, not an error.
const BOUND_SLACK: f64 = 1.0;
/// KITTI writes angles with two decimals, so |angle| may exceed pi by 0.005.
const ANGLE_SLACK: f64 = 0.01;

/// Checks one object line against the ranges and the geometry. Pure: the
/// caller places the problems in their file.
pub fn check_object(
    label: &Label,
    line: usize,
    image: (u32, u32),
    camera: Option<&Camera>,
    checks: &ObjectChecks,
) -> Vec<LineProblem> {
    let mut out = Vec::new();
    let l = Some(line);
    let pi = std::f64::consts::PI + ANGLE_SLACK;
    let b = &label.bbox;
    let (w, h) = (image.0 as f64 - 1.0, image.1 as f64 - 1.0);
    if b.x1 > b.x2 {
        out.push(LineProblem::error(
            "box_order",
            l,
            Some("x1"),
            format!("x1 = {} is right of x2 = {}", b.x1, b.x2),
        ));
    }
    if b.y1 > b.y2 {
        out.push(LineProblem::error(
            "box_order",
            l,
            Some("y1"),
            format!("y1 = {} is below y2 = {}", b.y1, b.y2),
        ));
    }
    for (name, v, max) in [
        ("x1", b.x1, w),
        ("y1", b.y1, h),
        ("x2", b.x2, w),
        ("y2", b.y2, h),
    ] {
        let over = (0.0 - v).max(v - max);
        if over > 0.0 {
            let msg = format!(
                "{v} is outside the image [0, {max}] ({}x{})",
                image.0, image.1
            );
            out.push(if over <= BOUND_SLACK {
                LineProblem::warning("box_bounds", l, Some(name), msg)
            } else {
                LineProblem::error("box_bounds", l, Some(name), msg)
            });
        }
    }
    if label.is_dontcare() {
        return out;
    }
    if !(0.0..=1.0).contains(&label.truncated) {
        out.push(LineProblem::error(
            "range",
            l,
            Some("truncated"),
            format!(
                "{} is outside [0, 1] (-1 is only for DontCare)",
                label.truncated
            ),
        ));
    }
    if !(0..=3).contains(&label.occluded) {
        out.push(LineProblem::error(
            "range",
            l,
            Some("occluded"),
            format!(
                "{} is not 0, 1, 2 or 3 (-1 is only for DontCare)",
                label.occluded
            ),
        ));
    }
    for (name, v) in [("alpha", label.alpha), ("rotation_y", label.ry)] {
        if v.abs() > pi {
            out.push(LineProblem::error(
                "range",
                l,
                Some(name),
                format!("{v} is outside [-pi, pi] (-10 is only for DontCare)"),
            ));
        }
    }
    let mut dims_ok = true;
    for (name, v) in [("h", label.h), ("w", label.w), ("l", label.l)] {
        if v <= 0.0 {
            dims_ok = false;
            out.push(LineProblem::error(
                "range",
                l,
                Some(name),
                format!("dimension {v} is not positive (-1 is only for DontCare)"),
            ));
        }
    }
    if label.z <= 0.0 {
        // KITTI has real, truncated objects whose bottom centre lies behind
        // the camera plane while the box reaches in front of it.
        let reaches_front = dims_ok && box_corners(&label.box3d()).iter().any(|c| c.z > 0.0);
        if reaches_front {
            out.push(LineProblem::warning(
                "depth",
                l,
                Some("z"),
                format!(
                    "z = {} is behind the camera plane; the box still reaches in front of it",
                    label.z
                ),
            ));
        } else {
            out.push(LineProblem::error(
                "depth",
                l,
                Some("z"),
                format!("z = {} puts the whole object behind the camera", label.z),
            ));
        }
    } else if label.alpha.abs() <= pi {
        let expected = alpha_from_ry(label.ry, label.x, label.z);
        let diff = angle_diff(label.alpha, expected);
        if diff > checks.alpha_tolerance {
            out.push(LineProblem::warning(
                "alpha",
                l,
                Some("alpha"),
                format!(
                    "alpha = {} but rotation_y - atan2(x, z) = {expected:.3} (difference {diff:.3} rad > {})",
                    label.alpha, checks.alpha_tolerance
                ),
            ));
        }
    }
    if let (Some(cam), true) = (camera, dims_ok) {
        if label.truncated == 0.0 && label.occluded == 0 && label.z > 0.0 {
            let projected = project_box(
                &label.box3d(),
                cam,
                image.0,
                image.1,
                ClipMode::Hull,
                checks.near,
            );
            if let Some(r) = projected.rect {
                let iou = iou_2d(b, &r);
                if iou < checks.min_iou {
                    out.push(LineProblem::warning(
                        "misaligned",
                        l,
                        Some("x1..y2"),
                        format!(
                            "annotated box and projected 3D box overlap with IoU {iou:.3} < {} (projected: {:.2} {:.2} {:.2} {:.2})",
                            checks.min_iou, r.x1, r.y1, r.x2, r.y2
                        ),
                    ));
                }
            } else if projected.status == ProjectionStatus::OutsideImage {
                // No overlap at all: IoU 0, the worst misalignment there is.
                out.push(LineProblem::warning(
                    "misaligned",
                    l,
                    Some("x1..y2"),
                    "the projected 3D box lies entirely outside the image (IoU 0 with the annotated box)",
                ));
            }
        }
    }
    out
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
    pub root: PathBuf,
    pub split: String,
    pub frames: usize,
    pub objects: usize,
    pub image_sizes: BTreeMap<&'static str, usize>,
    pub passed: bool,
    pub strict: bool,
    pub totals: Counts,
    pub by_check: BTreeMap<&'static str, Counts>,
    pub problems: Vec<Problem>,
}

pub fn run(args: &ValidateArgs) -> Result<Outcome, String> {
    let ds = Dataset::open(&args.root)?;
    let split = ds.split(args.split.as_deref())?;
    let sizes = args.sizes.load()?;
    let divisor: Divisor = args.projection.projection.into();
    let checks = ObjectChecks {
        alpha_tolerance: args.alpha_tolerance,
        min_iou: args.min_iou,
        near: args.projection.near,
    };

    let mut problems = check_layout(&ds, &split);

    let per_frame: Vec<(Vec<Problem>, usize, Option<ImageSizeSource>)> = split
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
            if args.require_images && frame.size.is_some_and(|(_, s)| s != ImageSizeSource::Png) {
                let mut p = Problem::new(
                    Severity::Error,
                    "image_missing",
                    Some(&ds.image_path(id)),
                    "image does not exist",
                );
                p.frame = Some(id.clone());
                frame.problems.push(p);
            }
            (frame.problems, objects, frame.size.map(|s| s.1))
        })
        .collect();

    let mut image_sizes: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut objects = 0;
    for (ps, n, src) in per_frame {
        problems.extend(ps);
        objects += n;
        if let Some(src) = src {
            *image_sizes.entry(src.as_str()).or_default() += 1;
        }
    }
    let defaulted = image_sizes.get("default").copied().unwrap_or(0);
    if defaulted > 0 {
        let (w, h) = crate::kitti::dataset::DEFAULT_IMAGE_SIZE;
        problems.push(Problem::new(
            Severity::Warning,
            "image_size_default",
            None,
            format!(
                "{defaulted} frames have no PNG and no size from --image-size/--image-sizes: assumed {w}x{h}; \
                 box bounds and projected boxes of other recording days may be off"
            ),
        ));
    }

    let mut by_check: BTreeMap<&'static str, Counts> = BTreeMap::new();
    let mut totals = Counts::default();
    for p in &problems {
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
    let passed = totals.errors == 0 && !(args.strict && totals.warnings > 0);
    let report = Report {
        schema: "kitti-prep/validate/1",
        version: env!("CARGO_PKG_VERSION"),
        root: args.root.clone(),
        split: split.name.clone(),
        frames: split.ids.len(),
        objects,
        image_sizes,
        passed,
        strict: args.strict,
        totals,
        by_check,
        problems,
    };
    match args.format {
        ReportFormat::Json => {
            println!(
                "{}",
                serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
            );
        }
        ReportFormat::Text => print_text(&report, args.max_warnings),
    }
    Ok(if passed {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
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

fn print_text(report: &Report, max_warnings: usize) {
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
        println!("{p}");
    }
    let sizes: Vec<String> = report
        .image_sizes
        .iter()
        .map(|(k, v)| format!("{v} from {k}"))
        .collect();
    println!();
    println!(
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
    if !report.by_check.is_empty() {
        println!();
        println!("| check | errors | warnings |");
        println!("|---|---:|---:|");
        for (check, c) in &report.by_check {
            println!("| {check} | {} | {} |", c.errors, c.warnings);
        }
        println!(
            "| **total** | {} | {} |",
            report.totals.errors, report.totals.warnings
        );
    }
    let hidden: usize = shown.values().map(|n| n.saturating_sub(max_warnings)).sum();
    if max_warnings > 0 && hidden > 0 {
        println!("\n({hidden} more warnings not shown: --max-warnings 0 or --format json lists them all)");
    }
    println!(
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::label::{parse_labels, ScoreField};

    const CHECKS: ObjectChecks = ObjectChecks {
        alpha_tolerance: 0.2,
        min_iou: 0.5,
        near: 0.1,
    };

    fn check(line: &str) -> Vec<(&'static str, Severity, Option<String>)> {
        let f = parse_labels(line.as_bytes().to_vec(), ScoreField::Optional);
        let (n, label) = f.objects().next().expect("parsable line");
        check_object(label, n, (1242, 375), None, &CHECKS)
            .into_iter()
            .map(|p| (p.check, p.severity, p.field))
            .collect()
    }

    #[test]
    fn a_real_label_and_a_dontcare_line_are_clean() {
        assert!(check("Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01").is_empty());
        assert!(check(
            "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10"
        )
        .is_empty());
    }

    #[test]
    fn sentinels_on_real_objects_are_range_errors() {
        let got = check("Car -1 -1 -10 503.89 169.71 590.61 190.13 -1 1 1 0 1 10 0");
        let fields: Vec<_> = got.iter().map(|g| g.2.clone().unwrap()).collect();
        assert_eq!(fields, vec!["truncated", "occluded", "alpha", "h"]);
    }

    #[test]
    fn box_order_and_bounds() {
        let got = check("Car 0 0 0 600 200 500 100 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(got.iter().filter(|g| g.0 == "box_order").count(), 2);
        let got = check("Car 0 0 0 -5 100 1241.5 200 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(got[0], ("box_bounds", Severity::Error, Some("x1".into())));
        assert_eq!(got[1], ("box_bounds", Severity::Warning, Some("x2".into())));
    }

    #[test]
    fn depth_behind_camera_is_an_error_unless_the_box_reaches_in_front() {
        let got = check("Car 0 0 0 1 1 2 2 1.5 1.6 4 0 1.6 -5 0");
        assert_eq!(got, vec![("depth", Severity::Error, Some("z".into()))]);
        // KITTI 000301 line 2: a truck crossing the camera plane.
        let got = check(
            "Truck 1.00 0 -0.04 25.62 0.00 401.93 374.00 4.05 2.50 16.44 -3.53 1.58 -0.16 -1.58",
        );
        assert_eq!(got, vec![("depth", Severity::Warning, Some("z".into()))]);
    }

    #[test]
    fn inconsistent_alpha_is_a_warning() {
        // Straight ahead alpha equals rotation_y; 1.0 vs 0.0 is far off.
        let got = check("Car 0 0 1.0 600 150 700 250 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(
            got,
            vec![("alpha", Severity::Warning, Some("alpha".into()))]
        );
    }
}
