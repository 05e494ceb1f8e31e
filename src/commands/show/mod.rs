//! `kitti-prep show`: draw frames with their labels, the repaired boxes and
//! the training targets, one PNG per frame, so a user can see whether a box
//! was repaired well, which objects the targets skip and where the heatmap
//! peaks sit.
//!
//! The geometry comes from the library, as the other commands use it: the
//! projected box from the fix-boxes repair ([`fix_box`]), skip reasons,
//! centres and heatmaps from the target encoders with
//! [`TargetConfig::default`] (`kitti-prep targets` without flags). The
//! drawing is split by part: [`options`] (what is drawn and what was read,
//! the summary), [`objects`] (a frame's objects as drawn), [`scene`] (one
//! frame), [`legend`] (the panel below it), [`bev`] (bird's-eye view),
//! [`marks`] (strokes and centre markers shared by these) and [`palette`]
//! (colours and sizes), over the pure helpers in [`crate::draw`]. Each
//! depends only on the ones named before it (and on [`palette`]), so
//! the parts import one another one way.
//!
//! [`fix_box`]: crate::kitti::repair::fix_box
//! [`TargetConfig::default`]: crate::targets::encode::TargetConfig

pub mod bev;
pub mod legend;
pub mod marks;
pub mod objects;
pub mod options;
pub mod palette;
pub mod scene;
pub mod verdict;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use image::RgbImage;
use rayon::prelude::*;

use super::args::{parse_augment_spec, AugmentSpec, DatasetArgs, ImageSizeArgs};
use super::Outcome;
use crate::errln;
use crate::geometry::augment::DepthConvention;
use crate::io::{check_output, write_atomic, write_stdout, OutputKind};
use crate::kitti::dataset::check_frame_id;
use crate::kitti::frame::load_frame;
use crate::kitti::label::{parse_labels_as, ScoreField};
use crate::kitti::{Dataset, ImageSizeSource};
use crate::problem::Severity;
use crate::targets::encode::{SampleSpec, TargetConfig};
pub use options::{FrameInput, FrameSummary, Layer, ShowOptions, MAX_DRAWN_OBJECTS};
pub use palette::*;
pub use scene::render;
use verdict::Verdict;

/// Draw frames with their labels, repaired boxes and training targets, one
/// PNG per frame.
///
/// Over the frame's image (a blank canvas of the frame's size when
/// image_2/FRAME.png is absent): the annotated and the projected 2D box,
/// the 3D box with its front face marked, the projected 3D centre, class and
/// depth, DontCare regions shaded, and the objects `kitti-prep targets`
/// skips (with its default options) drawn dashed with the reason. A legend
/// below the image names every colour. Exit status 1 when some frames
/// could not be drawn (the others are still written).
#[derive(Debug, Clone, Args)]
pub struct ShowArgs {
    /// Dataset root: a folder with label_2/, calib/, image_2/, or one
    /// holding training/ (and ImageSets/).
    pub root: PathBuf,

    /// Frame ids to draw (file stems, such as 000042).
    #[arg(value_name = "FRAME")]
    pub frames: Vec<String>,

    /// Output folder: one FRAME.png per frame (created if needed; never an
    /// input folder).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Also draw every frame of a split: a name (reads ImageSets/NAME.txt)
    /// or a file of ids.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// A second label set drawn beside the ground truth in magenta: a
    /// folder of FRAME.txt files, such as fix-boxes' output or a detector's
    /// results (a 16th field is shown as the score).
    #[arg(long, value_name = "DIR", conflicts_with = "pred")]
    pub labels: Option<PathBuf>,

    /// Detector results (a folder of FRAME.txt result files, the format of
    /// `kitti-prep eval --pred`) drawn in the colours of the devkit's
    /// assignment, as `eval --matches` reports it for metric 2d (each
    /// class's official IoU, moderate difficulty) with every detection
    /// active: true positives green, false positives red, detections not
    /// counted grey, and an orange outline around each missed object.
    /// A frame without a result file has no detections.
    #[arg(long, value_name = "DIR")]
    pub pred: Option<PathBuf>,

    /// What to draw, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        value_name = "LAYERS",
        default_value = "annotated,projected,3d,center"
    )]
    pub boxes: Vec<Layer>,

    /// Add a bird's-eye-view panel (x right, z forward, metre grid) with
    /// the objects' footprints, and a list of the objects.
    #[arg(long)]
    pub bev: bool,

    /// Draw each frame as this augmented training sample, from the same
    /// transform `targets --augment` and `kitti-train` use:
    /// `flip,scale=S,shift=X,Y` (any part; scale is the crop size over the
    /// image size, shift the crop centre's offset in pixels). The picture
    /// is the network input (1280x384) with the transformed boxes, centres
    /// and heatmap.
    #[arg(long, value_name = "SPEC", value_parser = parse_augment_spec)]
    pub augment: Option<AugmentSpec>,

    /// Depth convention of --augment: `geometric` mirrors the 3D boxes with
    /// the image and draws them with the transformed calibration;
    /// `monodle` leaves them (and projects them with the image-space
    /// mirror).
    #[arg(long, value_enum, default_value_t = DepthConvention::Geometric, requires = "augment")]
    pub depth_convention: DepthConvention,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

/// Encodes a PNG in memory. The default compression level: `Best` made
/// files 0.2% smaller at 2.8 times the CPU time (measured in docs/show.md).
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut buf = Vec::new();
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Adaptive)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )?;
    Ok(buf)
}

/// Why `id` cannot name a frame, if it cannot.
fn check_id(id: &str) -> Result<(), String> {
    check_frame_id(id).map_err(|why| format!("frame {why}"))
}

/// The largest blank canvas `show` draws: 100 megapixels (a KITTI image has
/// half a megapixel).
pub const MAX_CANVAS_PIXELS: u64 = 100_000_000;

/// Reads one frame; `Err` holds its located errors. Warnings go to stderr.
/// `serve` reads its frame pictures with it.
pub fn read_frame(
    ds: &Dataset,
    id: &str,
    sizes: &crate::kitti::ImageSizes,
    second_dir: Option<&Path>,
    pred_dir: Option<&Path>,
    data_errors: &std::sync::atomic::AtomicUsize,
) -> Result<FrameInput, Vec<String>> {
    use std::sync::atomic::Ordering;
    check_id(id).map_err(|e| vec![e])?;
    let (label_path, calib_path) = (ds.label_path(id), ds.calib_path(id));
    if !label_path.exists() && !calib_path.exists() {
        return Err(vec![format!(
            "frame '{id}': no such frame in {} (neither {} nor {} exists)",
            ds.data_dir.display(),
            label_path.display(),
            calib_path.display()
        )]);
    }
    let frame = load_frame(ds, id, sizes);
    // Objects no command may use (validate's errors): drawn dashed, each
    // error printed, and the run exits 1, as targets and stats do.
    if let Ok(parts) = frame.parts() {
        for p in parts.invalid_objects(ds, id) {
            errln!("{p} (drawn as skip: invalid_label)");
            data_errors.fetch_add(1, Ordering::Relaxed);
        }
    }
    let mut errors = Vec::new();
    for p in &frame.problems {
        if p.severity == Severity::Error {
            errors.push(p.to_string());
        } else {
            errln!("{p}");
        }
    }
    let second = second_dir.map(|dir| {
        let path = dir.join(format!("{id}.txt"));
        match crate::io::read_small(&path) {
            Ok(bytes) => {
                let f = parse_labels_as(bytes, ScoreField::Optional, ds.profile);
                for p in &f.problems {
                    let p = p.clone().in_file(&path, Some(id));
                    if p.severity == Severity::Error {
                        errors.push(p.to_string());
                    } else {
                        errln!("{p}");
                    }
                }
                Some(f)
            }
            Err(e) => {
                errors.push(format!(
                    "{}: second label file (--labels): {}",
                    path.display(),
                    if e.kind() == std::io::ErrorKind::NotFound {
                        "does not exist".to_string()
                    } else {
                        e.to_string()
                    }
                ));
                None
            }
        }
    });
    let results = pred_dir.map(|dir| {
        let path = dir.join(format!("{id}.txt"));
        let bytes = match crate::io::read_small(&path) {
            Ok(bytes) => bytes,
            // As in eval: a frame without a result file has no detections.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => {
                errors.push(format!("{}: result file (--pred): {e}", path.display()));
                Vec::new()
            }
        };
        // eval's line rules (one function for both): a line eval rejects
        // (a bad field count, an empty 2D box, a non-positive size) is
        // reported and not drawn; the rest of the file is.
        let mut f = parse_labels_as(bytes, ScoreField::Required, ds.profile);
        let read = crate::eval::files::result_lines(&f, &ds.profile.evaluated_classes());
        for line in &mut f.lines {
            if read.rejected.contains(&line.number) {
                line.content = crate::kitti::label::LineContent::Invalid;
            }
        }
        let problems = read.problems;
        for p in problems {
            let p = p.in_file(&path, Some(id));
            if p.severity == Severity::Error {
                errln!("{p} (line not drawn)");
                data_errors.fetch_add(1, Ordering::Relaxed);
            } else {
                errln!("{p}");
            }
        }
        f
    });
    let (Some(labels), Some(calib), Some((size, source)), true) =
        (frame.labels, frame.calib, frame.size, errors.is_empty())
    else {
        return Err(errors);
    };
    let verdict = results
        .as_ref()
        .map(|r| Verdict::of(&labels, r, ds.profile));
    let (image, canvas) = if source.is_image_file() {
        let path = ds.image_path(id);
        let bytes = std::fs::read(&path).map_err(|e| vec![format!("{}: {e}", path.display())])?;
        // The kind the size was read from (by content, not by name).
        let (format, kind) = if source == ImageSizeSource::Jpeg {
            (image::ImageFormat::Jpeg, "JPEG")
        } else {
            (image::ImageFormat::Png, "PNG")
        };
        let img = image::load_from_memory_with_format(&bytes, format)
            .map_err(|e| vec![format!("{}: cannot decode the {kind}: {e}", path.display())])?;
        (img.to_rgb8(), None)
    } else {
        // The size comes from --image-size or a table: a typo there must
        // not become a 30 GB canvas.
        if u64::from(size.0) * u64::from(size.1) > MAX_CANVAS_PIXELS {
            return Err(vec![format!(
                "frame {id}: a blank {}x{} canvas (size from {}) is too large to draw (more than {} megapixels)",
                size.0,
                size.1,
                size_source(source),
                MAX_CANVAS_PIXELS / 1_000_000
            )]);
        }
        (RgbImage::from_pixel(size.0, size.1, CANVAS), Some(source))
    };
    Ok(FrameInput {
        id: id.to_string(),
        image,
        canvas,
        labels,
        calib,
        second: second.flatten().or(results),
        verdict,
    })
}

fn size_source(src: ImageSizeSource) -> &'static str {
    match src {
        ImageSizeSource::Table => "--image-sizes",
        ImageSizeSource::Flag => "--image-size",
        _ => "the default; give --image-size or --image-sizes",
    }
}

/// One note for the frames drawn on a blank canvas: the frame itself when
/// there is one, else a count with the first ids and where sizes came from.
fn canvas_note(ds: &Dataset, canvases: &[(&str, (u32, u32), ImageSizeSource)]) -> Option<String> {
    match canvases {
        [] => None,
        [(id, (w, h), src)] => Some(format!(
            "{}: no image: drawn on a blank {w}x{h} canvas (size from {})",
            ds.image_path(id).display(),
            size_source(*src)
        )),
        _ => {
            let first: Vec<&str> = canvases.iter().take(3).map(|c| c.0).collect();
            let mut by_source: BTreeMap<ImageSizeSource, usize> = BTreeMap::new();
            for c in canvases {
                *by_source.entry(c.2).or_default() += 1;
            }
            let sources: Vec<String> = by_source
                .iter()
                .map(|(s, n)| format!("{n} from {}", size_source(*s)))
                .collect();
            Some(format!(
                "{}: no image for {} frames ({}{}): drawn on blank canvases of their sizes ({})",
                ds.image_dir.display(),
                canvases.len(),
                first.join(", "),
                if canvases.len() > 3 { ", ..." } else { "" },
                sources.join("; ")
            ))
        }
    }
}

pub fn run(args: &ShowArgs) -> anyhow::Result<Outcome> {
    let ds = Dataset::open_as(&args.root, args.dataset.profile()?)?;
    let mut ids: Vec<String> = args.frames.clone();
    let mut split_file = None;
    if let Some(spec) = &args.split {
        let split = ds.split(Some(spec))?;
        split_file = split.file;
        ids.extend(split.ids);
    }
    if ids.is_empty() {
        anyhow::bail!("no frames to draw: give FRAME ids or --split");
    }
    // A frame listed twice is drawn once.
    let mut seen = std::collections::HashSet::new();
    ids.retain(|id| seen.insert(id.clone()));
    if let Some(guess) = ds.dialect_guess(&ids) {
        anyhow::bail!("{}: {}", ds.label_dir.display(), guess.message(ds.profile));
    }
    for (flag, dir) in [("--labels", &args.labels), ("--pred", &args.pred)] {
        if let Some(dir) = dir {
            if !dir.is_dir() {
                anyhow::bail!("{flag} {}: not a directory", dir.display());
            }
        }
    }
    let mut inputs = vec![
        ds.label_dir.clone(),
        ds.calib_dir.clone(),
        ds.image_dir.clone(),
    ];
    inputs.extend(split_file);
    inputs.extend(args.labels.clone());
    inputs.extend(args.pred.clone());
    inputs.extend(args.sizes.image_sizes.clone());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_output("--out", &args.out, OutputKind::Dir, &inputs)?;
    if args.boxes.is_empty() {
        anyhow::bail!("--boxes is empty");
    }
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let opts = ShowOptions {
        layers: args.boxes.clone(),
        bev: args.bev,
        targets: TargetConfig::of_profile(ds.profile),
        sample: args.augment.map(|spec| SampleSpec {
            augment: spec.augment(TargetConfig::default().input),
            convention: args.depth_convention,
        }),
        second_name: args.labels.as_ref().or(args.pred.as_ref()).map(|d| {
            d.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| d.display().to_string())
        }),
    };
    type Drawn = (String, Option<((u32, u32), ImageSizeSource)>);
    let data_errors = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Drawn, Vec<String>>> = ids
        .par_iter()
        .map(|id| {
            let input = read_frame(
                &ds,
                id,
                &sizes,
                args.labels.as_deref(),
                args.pred.as_deref(),
                &data_errors,
            )?;
            let canvas = input.canvas.map(|src| (input.image.dimensions(), src));
            let (img, summary) = render(&input, &opts);
            let path = args.out.join(format!("{id}.png"));
            let bytes = encode_png(&img).map_err(|e| vec![format!("{}: {e}", path.display())])?;
            write_atomic(&path, &bytes)
                .map_err(|e| vec![format!("{}: cannot write: {e}", path.display())])?;
            Ok((format!("{id}: {} ({summary})", path.display()), canvas))
        })
        .collect();
    let canvases: Vec<(&str, (u32, u32), ImageSizeSource)> = ids
        .iter()
        .zip(&results)
        .filter_map(|(id, r)| match r {
            Ok((_, Some((size, src)))) => Some((id.as_str(), *size, *src)),
            _ => None,
        })
        .collect();
    if let Some(note) = canvas_note(&ds, &canvases) {
        errln!("{note}");
    }
    let mut failed = 0;
    let mut drawn = String::new();
    for r in &results {
        match r {
            Ok((line, _)) => {
                drawn.push_str(line);
                drawn.push('\n');
            }
            Err(errors) => {
                failed += 1;
                for e in errors {
                    errln!("{e}");
                }
            }
        }
    }
    write_stdout(&drawn)?;
    if failed > 0 {
        let rest = if failed == ids.len() {
            "nothing was written".to_string()
        } else {
            format!("the others were written to {}", args.out.display())
        };
        errln!(
            "kitti-prep: {failed} of {} frames could not be drawn (see above); {rest}",
            ids.len()
        );
        Ok(Outcome::DataErrors)
    } else if data_errors.into_inner() > 0 {
        Ok(Outcome::DataErrors)
    } else {
        Ok(Outcome::Success)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_without_images_get_one_note() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("label_2")).unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        assert_eq!(canvas_note(&ds, &[]), None);
        let one = canvas_note(&ds, &[("000007", (1242, 375), ImageSizeSource::Default)]).unwrap();
        assert!(one.ends_with("000007.png: no image: drawn on a blank 1242x375 canvas (size from the default; give --image-size or --image-sizes)"), "{one}");
        let many = canvas_note(
            &ds,
            &[
                ("000001", (1242, 375), ImageSizeSource::Table),
                ("000002", (1224, 370), ImageSizeSource::Table),
                ("000003", (1242, 375), ImageSizeSource::Flag),
                ("000004", (1242, 375), ImageSizeSource::Table),
            ],
        )
        .unwrap();
        assert!(
            many.contains("no image for 4 frames (000001, 000002, 000003, ...)")
                && many.contains("3 from --image-sizes; 1 from --image-size"),
            "{many}"
        );
    }

    #[test]
    fn frame_ids_must_be_file_stems() {
        assert!(check_id("000042").is_ok());
        assert!(check_id("../000042")
            .unwrap_err()
            .contains("not a frame id"));
        assert!(check_id("").is_err());
        assert!(check_id(".hidden").is_err());
        assert!(check_id("000042.png")
            .unwrap_err()
            .contains("did you mean '000042'"));
    }
}
