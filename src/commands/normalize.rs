//! `kitti-prep normalize`: a plain KITTI root from a root of any profile.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use rayon::prelude::*;

use super::args::{DatasetArgs, ImageSizeArgs};
use super::Outcome;
use crate::errln;
use crate::geometry::ground::parse_denorm;
use crate::geometry::projection::Divisor;
use crate::io::{check_output, OutputKind, StagingDir};
use crate::kitti::frame::{dataset_inputs, load_frame_as, Levelling};
use crate::kitti::normalize::{
    level_reader_error, normalize_calib, normalize_labels, y_axis_up, Changes,
};
use crate::kitti::{Dataset, ImageSizes};

/// Write a plain KITTI root from a root of any profile (--dataset), for
/// codebases that read only KITTI: training/{label_2,calib,image_2} with
/// the ids kept, KITTI class names (each class's `kitti` of the profile;
/// names outside the vocabulary and 2D-only rows as DontCare regions),
/// alpha as read (recomputed where the profile marks it unannotated),
/// angles wrapped into [-pi, pi], truncation states as the fractions 0,
/// 0.3, 0.5, dimensions as h w l, 15 fields, full calibration files
/// (missing P0/P1/P3 as P2, R0_rect identity, other lines kept), PNG
/// images, the split files, and normalize.json: the map of what changed.
///
/// Roadside boxes (a profile with ground planes) are written as read: a
/// level-camera reader misplaces them, and normalize.json and stderr say by
/// how much on this root. Exit status 1 when some frames could not be
/// read (the others are written).
#[derive(Debug, Clone, Args)]
pub struct NormalizeArgs {
    /// Dataset root laid out as its profile says.
    pub root: PathBuf,

    /// The KITTI root to write (created; an existing one is replaced whole
    /// at the end, never one of the inputs).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Split to write: a name (ImageSets/NAME.txt) or a file of ids.
    /// Default: every frame.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

/// What one frame gave: its changes and the level-reader corner errors of
/// its roadside boxes, or the problems that kept it out.
type FrameResult = Result<(Changes, Vec<f64>), Vec<String>>;

/// One frame written into `out`.
fn write_frame(ds: &Dataset, id: &str, sizes: &ImageSizes, out: &Path) -> FrameResult {
    // As written: the boxes go out in the files' camera frame.
    let frame = load_frame_as(ds, id, sizes, Levelling::AsWritten);
    let errors: Vec<String> = frame
        .problems
        .iter()
        .filter(|p| p.severity == crate::problem::Severity::Error)
        .map(|p| p.to_string())
        .collect();
    let (Some(labels), Some(calib), true) = (&frame.labels, &frame.calib, errors.is_empty()) else {
        return Err(errors);
    };
    let io =
        |e: std::io::Error, path: &Path| vec![format!("{}: cannot write: {e}", path.display())];
    let (text, mut changes) = normalize_labels(labels, ds.profile, y_axis_up(calib));
    let label_out = out.join(format!("training/label_2/{id}.txt"));
    std::fs::write(&label_out, text).map_err(|e| io(e, &label_out))?;
    let raw = crate::io::read_small(&ds.calib_path(id)).unwrap_or_default();
    let (calib_text, added) = normalize_calib(calib, &raw);
    changes.calibs_completed += usize::from(added);
    let calib_out = out.join(format!("training/calib/{id}.txt"));
    std::fs::write(&calib_out, calib_text).map_err(|e| io(e, &calib_out))?;
    let image = ds.image_path(id);
    if ds.pngs.contains(id) {
        let image_out = out.join(format!("training/image_2/{id}.png"));
        let bytes = std::fs::read(&image).map_err(|e| vec![format!("{}: {e}", image.display())])?;
        if bytes.starts_with(b"\x89PNG") {
            std::fs::write(&image_out, bytes).map_err(|e| io(e, &image_out))?;
        } else {
            let img = image::load_from_memory(&bytes)
                .map_err(|e| vec![format!("{}: cannot decode: {e}", image.display())])?;
            img.to_rgb8()
                .save_with_format(&image_out, image::ImageFormat::Png)
                .map_err(|e| vec![format!("{}: cannot write: {e}", image_out.display())])?;
            changes.images_converted += 1;
        }
    }
    // Roadside: how far a level-camera reader puts each box's corners.
    let mut misplaced = Vec::new();
    if let Some(ground) = ds.ground_path(id) {
        let plane = std::fs::read_to_string(&ground)
            .map_err(|e| {
                vec![format!(
                    "{}: cannot read the ground plane: {e}",
                    ground.display()
                )]
            })
            .and_then(|t| {
                parse_denorm(&t).map_err(|e| vec![format!("{}: {e}", ground.display())])
            })?;
        if let Some(cam) = calib.camera(Divisor::Homogeneous) {
            for (_, l) in labels.objects() {
                if l.class.is_some() && !l.two_d_only && !l.is_dontcare() && l.box3d().has_volume()
                {
                    misplaced.extend(level_reader_error(&l.box3d(), &plane, &cam));
                }
            }
        }
    }
    Ok((changes, misplaced))
}

pub fn run(args: &NormalizeArgs) -> anyhow::Result<Outcome> {
    let (ds, split) =
        Dataset::open_split(&args.root, args.dataset.profile()?, args.split.as_deref())?;
    let mut inputs = dataset_inputs(&ds, &split, args.sizes.image_sizes.as_deref());
    inputs.extend(ds.imagesets_dir.clone());
    if let Some(g) = &ds.profile.ground_dir {
        inputs.push(ds.data_dir.join(g));
    }
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    let sizes = args.sizes.load()?;
    let parent = match args.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("{}: cannot create", parent.display()))?;
    let name = args
        .out
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| anyhow::anyhow!("--out {}: not a folder name", args.out.display()))?;
    let staging = StagingDir::new(&parent, name)?;
    let out = staging.path().to_path_buf();
    for d in ["training/label_2", "training/calib", "training/image_2"] {
        std::fs::create_dir_all(out.join(d))
            .with_context(|| format!("{}: cannot create", out.join(d).display()))?;
    }
    let results: Vec<(String, FrameResult)> = split
        .ids
        .par_iter()
        .map(|id| (id.clone(), write_frame(&ds, id, &sizes, &out)))
        .collect();
    let mut changes = Changes::default();
    let mut misplaced: Vec<f64> = Vec::new();
    let mut failed = Vec::new();
    for (id, r) in results {
        match r {
            Ok((c, m)) => {
                changes.add(&c);
                misplaced.extend(m);
            }
            Err(problems) => {
                for p in &problems {
                    errln!("{p}");
                }
                failed.push(id);
            }
        }
    }
    if let Some(sets) = &ds.imagesets_dir {
        let to = out.join("ImageSets");
        std::fs::create_dir_all(&to).with_context(|| format!("{}: cannot create", to.display()))?;
        for entry in std::fs::read_dir(sets)
            .with_context(|| format!("{}: cannot list", sets.display()))?
            .flatten()
        {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "txt") && path.is_file() {
                std::fs::copy(&path, to.join(entry.file_name()))
                    .with_context(|| format!("{}: cannot copy", path.display()))?;
            }
        }
    }
    misplaced.sort_by(f64::total_cmp);
    let roadside = (!misplaced.is_empty()).then(|| {
        let median = misplaced[misplaced.len() / 2];
        let max = misplaced[misplaced.len() - 1];
        serde_json::json!({
            "note": "boxes are written as read: they stand on each frame's ground plane (denorm), which a level-camera reader ignores",
            "objects": misplaced.len(),
            "corner_error_px": {"median": median, "max": max},
        })
    });
    if let Some(r) = &roadside {
        errln!(
            "note: {}: boxes stand on ground planes; a level-camera reader misplaces their corners by {:.1} px (median) and up to {:.1} px on this root",
            ds.profile.name,
            r["corner_error_px"]["median"].as_f64().unwrap_or(0.0),
            r["corner_error_px"]["max"].as_f64().unwrap_or(0.0)
        );
    }
    let map = serde_json::json!({
        "schema": "kitti-prep/normalize/1",
        "version": env!("CARGO_PKG_VERSION"),
        "source": args.root,
        "dataset": ds.profile.name,
        "split": split.name,
        "frames_failed": failed,
        "changes": changes,
        "roadside": roadside,
    });
    std::fs::write(
        out.join("normalize.json"),
        serde_json::to_string_pretty(&map)? + "\n",
    )
    .with_context(|| format!("{}: cannot write normalize.json", out.display()))?;
    staging.publish()?;
    errln!(
        "wrote {} of {} frames to {} (normalize.json: what changed)",
        split.ids.len() - failed.len(),
        split.ids.len(),
        args.out.display()
    );
    Ok(if failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::DataErrors
    })
}
