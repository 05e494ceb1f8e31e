//! `kitti-prep cache-images`: decodes the PNGs of a split once into one
//! memory-mappable file ([`crate::targets::image_cache`]) that
//! `kitti_prep.Dataset(image_cache=...)` and `kitti-train fit
//! --image-cache` read instead of decoding every epoch.

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use super::args::{DatasetArgs, ReportFormat};
use super::Outcome;
use crate::errln;
use crate::io::write_stdout;
use crate::targets::image_cache::cache_split;

/// Decode the images of a split once into one memory-mappable cache file.
///
/// FILE holds every frame's 8-bit RGB pixels (H x W x 3, 1.4 MB a KITTI
/// frame: about 5.2 GB for the 3712-frame train split), a frame table and
/// a manifest with each PNG's size in bytes and modification time.
/// `kitti_prep.Dataset(..., image_cache=FILE)` and `kitti-train fit
/// --image-cache FILE` then read the pixels from it instead of decoding the
/// PNGs every epoch, and refuse a frame whose PNG has changed since (another
/// size or mtime) rather than serve it stale. The layout is in
/// docs/formats.md. The file is written beside FILE and renamed into place
/// when complete; an existing FILE is kept unless --force. Every frame of
/// the split needs its PNG (exit 2 naming the first one missing).
#[derive(Debug, Clone, Args)]
pub struct CacheImagesArgs {
    /// Dataset root: a folder with image_2/, or one holding training/ (and
    /// ImageSets/).
    pub root: PathBuf,

    /// Split to cache: a name (reads ImageSets/NAME.txt) or a file of ids.
    /// Default: every frame in label_2/.
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,

    /// The cache file to write (outside the image folder).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,

    /// Replace FILE when it exists.
    #[arg(long)]
    pub force: bool,

    #[command(flatten)]
    pub dataset: DatasetArgs,

    /// Summary on standard output: text, or json (`{"out", "frames",
    /// "pixel_bytes", "file_bytes", "bytes_per_frame"}`).
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,
}

pub fn run(args: &CacheImagesArgs) -> anyhow::Result<Outcome> {
    let progress = indicatif::ProgressBar::new(0);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos} frames {elapsed}")
            .unwrap()
            .progress_chars("=> "),
    );
    progress.set_prefix("cache-images");
    let summary = cache_split(
        &args.root,
        args.dataset.profile()?,
        args.split.as_deref(),
        &args.out,
        args.force,
        &|done| progress.set_position(done as u64),
    )?;
    progress.finish_and_clear();
    let per_frame = summary.file_bytes / summary.frames.max(1) as u64;
    match args.format {
        ReportFormat::Json => write_stdout(&format!(
            "{}\n",
            json!({
                "out": args.out.display().to_string(),
                "frames": summary.frames,
                "pixel_bytes": summary.pixel_bytes,
                "file_bytes": summary.file_bytes,
                "bytes_per_frame": per_frame,
            })
        ))?,
        ReportFormat::Text => errln!(
            "cache-images: {} frames of split '{}' decoded into {} ({:.1} MB, {:.2} MB a frame)",
            summary.frames,
            summary.split,
            args.out.display(),
            summary.file_bytes as f64 / 1e6,
            per_frame as f64 / 1e6
        ),
    }
    Ok(Outcome::Success)
}
