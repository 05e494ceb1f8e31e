//! `kitti-prep fix-boxes`: replace the annotated 2D boxes by the 2D boxes
//! of the projected 3D boxes (the seed paper's Sec. 3.4), written as a
//! drop-in `label_2` folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use rayon::prelude::*;

use anyhow::Context as _;

use super::args::{DatasetArgs, ImageSizeArgs, ProjectionArgs};
use super::Outcome;
use crate::errln;
use crate::geometry::iou::iou_2d;
use crate::geometry::projection::ClipMode;
use crate::geometry::Rect;
use crate::io::{check_output, remove_stale_temp_files, write_atomic, write_stdout, OutputKind};
use crate::kitti::difficulty::{truncation_level, TRUNCATION_LEVELS};
use crate::kitti::frame::{dataset_inputs, load_frame, FrameParts};
use crate::kitti::label::{format_coord, rewrite_boxes};
use crate::kitti::repair::{fix_box, BoxFix, FixConfig, FixStatus};
use crate::kitti::{Dataset, ImageSizes};
use crate::problem::{Problem, Severity};

/// Replace misaligned 2D annotations by the 2D boxes of the projected 3D
/// boxes, written as a drop-in label_2 folder.
///
/// Only the four box fields of object lines change (two decimals); every
/// other byte, DontCare lines included, is copied as read. Exit status 1
/// when some frames could not be rewritten (the others are still written).
#[derive(Debug, Clone, Args)]
pub struct FixBoxesArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Output folder for the rewritten label files (created if needed;
    /// never one of the input folders).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Split to rewrite: a name (reads ImageSets/NAME.txt) or a file of
    /// ids. Default: every frame in label_2/.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// How the projected box is fitted into the image.
    #[arg(long, value_enum, default_value_t = ClipMode::Hull)]
    pub clip: ClipMode,

    /// Write one CSV row per object: frame, line, class, truncation,
    /// occlusion, depth, annotated box, new box, IoU, clip status (never
    /// into one of the input folders).
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,

    /// Print no summary table.
    #[arg(long, short)]
    pub quiet: bool,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,

    #[command(flatten)]
    pub projection: ProjectionArgs,
}

/// What happened to one object line.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectFix {
    pub frame: String,
    pub line: usize,
    pub class: String,
    pub truncated: f64,
    pub occluded: i32,
    pub depth: f64,
    pub annotated: Rect,
    /// The box as written (rounded to two decimals), `None` when kept.
    pub new: Option<Rect>,
    pub status: FixStatus,
    pub near_clipped: bool,
}

impl ObjectFix {
    pub fn iou(&self) -> Option<f64> {
        self.new.map(|n| iou_2d(&self.annotated, &n))
    }
}

impl From<&FixBoxesArgs> for FixConfig {
    fn from(args: &FixBoxesArgs) -> Self {
        FixConfig {
            divisor: args.projection.projection,
            clip: args.clip,
            near: args.projection.near,
        }
    }
}

/// One frame's fixes and the objects kept as annotated because their
/// labels are invalid.
type FrameFixes = (Vec<ObjectFix>, Vec<Problem>);

/// Repairs the boxes of frame `id` and writes its label file into
/// `out_dir`; `Err` holds why the frame could not be read or written.
fn fix_frame(
    ds: &Dataset,
    id: &str,
    sizes: &ImageSizes,
    config: &FixConfig,
    out_dir: &Path,
    copied: &std::sync::atomic::AtomicUsize,
) -> Result<FrameFixes, Vec<Problem>> {
    let frame = load_frame(ds, id, sizes);
    let parts = match frame.parts() {
        Ok(parts) => parts,
        Err(mut problems) => {
            // A frame that cannot be fixed (a line of an unknown class, a
            // missing calib) still belongs in the drop-in folder: its label
            // file is copied unchanged.
            if let Some(labels) = &frame.labels {
                let out = out_dir.join(format!("{id}.txt"));
                match write_atomic(&out, &labels.bytes) {
                    Ok(()) => {
                        copied.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        problems.push(Problem::new(
                            Severity::Warning,
                            "copied_unchanged",
                            Some(&out),
                            "the frame could not be fixed (the errors above): its label file is copied unchanged",
                        ));
                    }
                    Err(e) => problems.push(Problem::new(
                        Severity::Error,
                        "io",
                        Some(&out),
                        format!("cannot write: {e}"),
                    )),
                }
            }
            return Err(problems);
        }
    };
    let FrameParts {
        labels,
        calib,
        size,
        ..
    } = parts;
    let invalid = parts.invalid_objects(ds, id);
    let cam = calib
        .camera(config.divisor)
        .expect("parse_calib returns calibs with P2");
    let mut fixes = Vec::new();
    let mut boxes = Vec::new();
    for (line, label) in labels.objects().filter(|(_, l)| !l.is_dontcare()) {
        let fix = if !invalid.iter().any(|p| p.line == Some(line)) {
            fix_box(label, &cam, size, config.clip, config.near)
        } else {
            BoxFix {
                rect: None,
                status: FixStatus::KeptInvalidLabel,
                near_clipped: false,
            }
        };
        if let Some(r) = fix.rect {
            boxes.push((line, r));
        }
        fixes.push(ObjectFix {
            frame: id.to_string(),
            line,
            class: label.class_name.clone(),
            truncated: label.truncated,
            occluded: label.occluded,
            depth: label.z,
            annotated: label.bbox,
            new: fix.rect,
            status: fix.status,
            near_clipped: fix.near_clipped,
        });
    }
    let out = out_dir.join(format!("{id}.txt"));
    write_atomic(&out, &rewrite_boxes(labels, &boxes)).map_err(|e| {
        vec![Problem::new(
            Severity::Error,
            "io",
            Some(&out),
            format!("cannot write: {e}"),
        )]
    })?;
    Ok((fixes, invalid))
}

pub fn run(args: &FixBoxesArgs) -> anyhow::Result<Outcome> {
    let config = FixConfig::from(args);
    let (ds, split) =
        Dataset::open_split(&args.root, args.dataset.profile()?, args.split.as_deref())?;
    let inputs = dataset_inputs(&ds, &split, args.sizes.image_sizes.as_deref());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    if let Some(report) = &args.report {
        check_output("--report", report, OutputKind::File, &inputs)?;
    }
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    // Temporary files of a killed earlier run.
    remove_stale_temp_files(&args.out);

    let copied = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<FrameFixes, Vec<Problem>>> = split
        .ids
        .par_iter()
        .map(|id| fix_frame(&ds, id, &sizes, &config, &args.out, &copied))
        .collect();

    let mut fixes = Vec::new();
    let mut failed = 0;
    let mut invalid = 0;
    for r in results {
        match r {
            Ok((f, problems)) => {
                fixes.extend(f);
                for p in problems {
                    invalid += 1;
                    errln!("{p} (kept as annotated: kept_invalid_label)");
                }
            }
            Err(problems) => {
                failed += 1;
                for p in problems {
                    errln!("{p}");
                }
            }
        }
    }
    if let Some(path) = &args.report {
        write_report(path, &fixes)?;
    }
    if !args.quiet {
        let mut out = summary(&fixes);
        let _ = writeln!(
            out,
            "\nwrote {} of {} frames to {}{}",
            split.ids.len() - failed,
            split.ids.len(),
            args.out.display(),
            if failed > 0 {
                let copied = copied.load(std::sync::atomic::Ordering::Relaxed);
                format!(
                    "; {failed} frames failed (see above): {copied} of them copied unchanged, {} not written",
                    failed - copied
                )
            } else {
                String::new()
            }
        );
        write_stdout(&out)?;
    } else if failed > 0 {
        errln!(
            "kitti-prep: {failed} of {} frames failed: {} copied unchanged, the others not written",
            split.ids.len(),
            copied.load(std::sync::atomic::Ordering::Relaxed)
        );
    }
    Ok(if failed == 0 && invalid == 0 {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}

fn write_report(path: &Path, fixes: &[ObjectFix]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let err = |e: csv::Error| anyhow::anyhow!("{}: {e}", path.display());
    w.write_record([
        "frame",
        "line",
        "class",
        "truncated",
        "occluded",
        "depth",
        "ann_x1",
        "ann_y1",
        "ann_x2",
        "ann_y2",
        "new_x1",
        "new_y1",
        "new_x2",
        "new_y2",
        "iou",
        "status",
        "near_clipped",
    ])
    .map_err(err)?;
    for f in fixes {
        let a = f.annotated;
        let n = f.new.unwrap_or(a);
        let mut rec: Vec<String> = vec![
            f.frame.clone(),
            f.line.to_string(),
            f.class.clone(),
            f.truncated.to_string(),
            f.occluded.to_string(),
            f.depth.to_string(),
        ];
        rec.extend(
            [a.x1, a.y1, a.x2, a.y2, n.x1, n.y1, n.x2, n.y2]
                .iter()
                .map(|v| format_coord(*v)),
        );
        rec.push(f.iou().map(|v| format!("{v:.4}")).unwrap_or_default());
        rec.push(f.status.as_str().to_string());
        rec.push(f.near_clipped.to_string());
        w.write_record(&rec).map_err(err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    write_atomic(path, &bytes).with_context(|| format!("{}: cannot write", path.display()))
}

/// Depth bins of the summary, in metres.
pub const DEPTH_BINS: [(f64, f64, &str); 5] = [
    (f64::NEG_INFINITY, 10.0, "0-10 m"),
    (10.0, 20.0, "10-20 m"),
    (20.0, 30.0, "20-30 m"),
    (30.0, 40.0, "30-40 m"),
    (40.0, f64::INFINITY, "40+ m"),
];

/// Edge shift beyond which an object counts as moved.
pub const MOVED_PX: f64 = 2.0;

#[derive(Debug, Default, Clone, Copy)]
struct Acc {
    n: usize,
    iou: f64,
    moved: usize,
}

impl Acc {
    fn add(&mut self, f: &ObjectFix) {
        if let (Some(iou), Some(new)) = (f.iou(), f.new) {
            self.n += 1;
            self.iou += iou;
            self.moved += usize::from(new.max_edge_shift(&f.annotated) > MOVED_PX);
        }
    }
}

/// The summary table: mean IoU of annotated and new boxes and the share of
/// objects moved by more than 2 px, by depth bin and by truncation level.
pub fn summary(fixes: &[ObjectFix]) -> String {
    let mut by_depth = [Acc::default(); 5];
    let mut by_trunc = [Acc::default(); 5];
    let mut all = Acc::default();
    let mut kept: std::collections::BTreeMap<&str, usize> = Default::default();
    for f in fixes {
        if f.new.is_none() {
            *kept.entry(f.status.as_str()).or_default() += 1;
            continue;
        }
        all.add(f);
        by_depth[DEPTH_BINS
            .iter()
            .position(|(lo, hi, _)| f.depth >= *lo && f.depth < *hi)
            .unwrap_or(4)]
        .add(f);
        by_trunc[truncation_level(f.truncated)].add(f);
    }
    let mut s = String::new();
    let row = |s: &mut String, name: &str, a: &Acc| {
        if a.n == 0 {
            let _ = writeln!(s, "| {name} | 0 | - | - |");
        } else {
            let _ = writeln!(
                s,
                "| {name} | {} | {:.3} | {:.1}% |",
                a.n,
                a.iou / a.n as f64,
                100.0 * a.moved as f64 / a.n as f64
            );
        }
    };
    let _ = writeln!(
        s,
        "| depth | objects | mean IoU | moved > {MOVED_PX} px |\n|---|---:|---:|---:|"
    );
    for (acc, (_, _, name)) in by_depth.iter().zip(DEPTH_BINS) {
        row(&mut s, name, acc);
    }
    row(&mut s, "all", &all);
    let _ = writeln!(
        s,
        "\n| truncation | objects | mean IoU | moved > {MOVED_PX} px |\n|---|---:|---:|---:|"
    );
    for (acc, (_, name)) in by_trunc.iter().zip(TRUNCATION_LEVELS) {
        row(&mut s, name, acc);
    }
    if !kept.is_empty() {
        let _ = writeln!(s, "\n| kept as annotated | objects |\n|---|---:|");
        for (reason, n) in kept {
            let _ = writeln!(s, "| {reason} | {n} |");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: FixBoxesArgs,
    }

    #[test]
    fn the_flags_defaults_are_the_librarys() {
        let cli = Cli::try_parse_from(["fix-boxes", ".", "--out", "o"]).unwrap();
        assert_eq!(FixConfig::from(&cli.args), FixConfig::default());
        let cli = Cli::try_parse_from(["fix-boxes", ".", "--out", "o", "--clip", "clamp"]).unwrap();
        assert_eq!(FixConfig::from(&cli.args).clip, ClipMode::Clamp);
    }
}
