//! What `show` draws and what it was given: the layers, the options of
//! every frame, one frame's inputs, and the summary line of a drawn frame.

use std::collections::BTreeMap;

use clap::ValueEnum;
use image::RgbImage;

use super::verdict::Verdict;
use crate::kitti::{Calib, ImageSizeSource, LabelFile};
use crate::targets::encode::{SampleSpec, TargetConfig};

/// A layer of `--boxes`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Layer {
    /// The 2D boxes as annotated (for --labels: as in that file).
    Annotated,
    /// The 2D box of the projected 3D box, as fix-boxes writes it.
    Projected,
    /// The 3D box as a wireframe, its front face red with a cross.
    #[value(name = "3d")]
    ThreeD,
    /// The projected 3D centre (the targets' heatmap centre).
    Center,
    /// The targets' heatmaps (max over classes), scaled to the image.
    Heatmap,
}

/// What is drawn, for every frame.
#[derive(Debug, Clone)]
pub struct ShowOptions {
    pub layers: Vec<Layer>,
    pub bev: bool,
    pub targets: TargetConfig,
    /// Draw this augmented sample of each frame instead of the frame.
    pub sample: Option<SampleSpec>,
    /// The name of the second label set in the legend.
    pub second_name: Option<String>,
}

impl ShowOptions {
    pub(super) fn has(&self, l: Layer) -> bool {
        self.layers.contains(&l)
    }
}

/// Everything read for one frame.
#[derive(Debug, Clone)]
pub struct FrameInput {
    pub id: String,
    /// The image, or the plain canvas of the frame's size.
    pub image: RgbImage,
    /// Where the canvas size came from when there is no image.
    pub canvas: Option<ImageSizeSource>,
    pub labels: LabelFile,
    pub calib: Calib,
    pub second: Option<LabelFile>,
    /// With `--pred` (then `second` holds the results): the devkit's
    /// verdict on them.
    pub verdict: Option<Verdict>,
}

/// At most this many objects of each label set are drawn in a frame (the
/// first ones in file order); the summary still counts them all. A KITTI
/// frame has at most 24 label lines, so only synthetic or broken files
/// reach it: 10^5 labels on a 1242x375 image cover it many times over, and
/// drawing them would take seconds for an unreadable picture.
pub const MAX_DRAWN_OBJECTS: usize = 1000;

/// What a frame's picture shows, for the summary line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameSummary {
    pub objects: usize,
    pub kept: usize,
    pub skipped: BTreeMap<&'static str, usize>,
    pub dontcare: usize,
    pub second: Option<usize>,
    /// The objects drawn when [`MAX_DRAWN_OBJECTS`] cut a label set (of
    /// the ground truth, of the second set), `None` when all were drawn.
    pub drawn: Option<(usize, Option<usize>)>,
    /// With `--pred`: true positives, false positives, missed objects.
    pub verdict: Option<(usize, usize, usize)>,
}

impl std::fmt::Display for FrameSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let skipped: usize = self.skipped.values().sum();
        write!(
            f,
            "{}: {} kept, {} skipped",
            plural(self.objects, "object", "objects"),
            self.kept,
            skipped
        )?;
        if skipped > 0 {
            let parts: Vec<String> = self
                .skipped
                .iter()
                .map(|(r, n)| format!("{r} {n}"))
                .collect();
            write!(f, " ({})", parts.join(", "))?;
        }
        write!(f, "; {} DontCare", self.dontcare)?;
        match (self.second, self.verdict) {
            (Some(n), Some((tp, fp, missed))) => write!(
                f,
                "; {}: {tp} true positive, {fp} false positive, {missed} missed",
                plural(n, "detection", "detections")
            )?,
            (Some(n), None) => write!(f, "; second set {}", plural(n, "object", "objects"))?,
            _ => {}
        }
        if let Some((gt, second)) = self.drawn {
            write!(f, "; crowded frame: drew the first {gt}")?;
            if let Some(n) = second {
                write!(f, " and {n} of the second set")?;
            }
            write!(f, " (at most {MAX_DRAWN_OBJECTS} per set)")?;
        }
        Ok(())
    }
}

pub(super) fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}
