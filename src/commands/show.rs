//! `kitti-prep show`: draw frames with their labels, the repaired boxes and
//! the training targets, one PNG per frame, so a user can see whether a box
//! was repaired well, which objects the targets skip and where the heatmap
//! peaks sit.
//!
//! The geometry comes from the same code as the other commands: the
//! projected box from `fix-boxes`' [`fix_object`], skip reasons, centres
//! and heatmaps from the target encoders with `kitti-prep targets`'
//! default options. Drawing is done by the pure helpers in [`crate::draw`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::{Args, Parser, ValueEnum};
use image::{Rgb, RgbImage};
use rayon::prelude::*;

use super::fix_boxes::fix_object;
use super::frame::load_frame;
use super::targets::{target_config, TargetsArgs};
use super::Outcome;
use crate::cli::ImageSizeArgs;
use crate::draw::bev::BevView;
use crate::draw::raster::{
    draw_line, draw_ring, fill_convex_polygon, fill_disc, fill_rect, hatch_rect, heat_colour,
    overlay_heat, stroke_line, stroke_polyline, stroke_rect, Colour, Stroke,
};
use crate::draw::text::{draw_label, draw_text, label_size, measure, overlap_area, place_label};
use crate::geometry::iou::iou_2d;
use crate::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};
use crate::geometry::wireframe::{footprint, project_wireframe, EdgeKind};
use crate::geometry::{Camera, Rect};
use crate::io::{same_dir, write_atomic};
use crate::kitti::label::{parse_labels, ScoreField};
use crate::kitti::{Calib, Dataset, ImageSizeSource, Label, LabelFile};
use crate::problem::Severity;
use crate::targets::encode::{
    draw_gaussian, encode_frame, heatmap_channel, AffineResize, ObjectTarget, SkipReason,
    TargetConfig,
};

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
    #[arg(long, value_name = "DIR")]
    pub labels: Option<PathBuf>,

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

    #[command(flatten)]
    pub sizes: ImageSizeArgs,
}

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

// The palette: bright, saturated colours that stay apart on KITTI's grey
// streets and on the blank canvas, each named in the legend.
pub const ANNOTATED: Colour = Rgb([255, 215, 0]);
pub const PROJECTED: Colour = Rgb([0, 200, 255]);
pub const WIREFRAME: Colour = Rgb([60, 255, 60]);
pub const FRONT: Colour = Rgb([255, 60, 60]);
pub const CENTER: Colour = Rgb([255, 255, 255]);
pub const SECOND: Colour = Rgb([255, 0, 255]);
pub const SKIP_TEXT: Colour = Rgb([255, 150, 40]);
pub const OUTLINE: Colour = Rgb([0, 0, 0]);
pub const TEXT: Colour = Rgb([235, 235, 235]);
pub const DIM_TEXT: Colour = Rgb([165, 165, 175]);
pub const PANEL: Colour = Rgb([28, 28, 32]);
pub const BEV_BACKGROUND: Colour = Rgb([16, 16, 20]);
pub const GRID: Colour = Rgb([58, 58, 68]);
pub const DONTCARE_HATCH: Colour = Rgb([210, 210, 210]);
/// The plain canvas of a frame without its image.
pub const CANVAS: Colour = Rgb([60, 60, 66]);

// Line widths in pixels. The projected box is wider than the annotated one
// and drawn below it; the second set's 2D boxes are thinner and drawn on
// top (1 px where equal to the projected box), its wireframes below the
// ground truth's, so coinciding lines show as one colour inside another.
pub const ANNOTATED_WIDTH: f64 = 2.0;
pub const PROJECTED_WIDTH: f64 = 3.0;
pub const WIREFRAME_WIDTH: f64 = 2.0;
pub const SECOND_WIDTH: f64 = 1.5;
/// Dash and gap of skipped objects, pixels.
pub const DASH: (f64, f64) = (8.0, 5.0);
/// Radius of the centre dot; its black outline adds 1.5 px.
pub const CENTER_RADIUS: f64 = 4.0;
/// Side of the bird's-eye-view panel, pixels.
pub const BEV_SIZE: u32 = 560;

const LABEL_FONT: f32 = 14.0;
const LABEL_PAD: f64 = 2.0;

/// `kitti-prep targets` with its default options, parsed by clap so the
/// two commands cannot drift apart.
#[derive(Debug, Parser)]
#[command(name = "targets")]
struct DefaultTargets {
    #[command(flatten)]
    args: TargetsArgs,
}

/// The encoder configuration of `kitti-prep targets` with default flags.
pub fn default_target_config() -> TargetConfig {
    let d = DefaultTargets::try_parse_from(["targets", ".", "--split", "-", "--out", "."])
        .expect("the targets defaults parse");
    target_config(&d.args).expect("the targets defaults are consistent")
}

/// What is drawn, for every frame.
#[derive(Debug, Clone)]
pub struct ShowOptions {
    pub layers: Vec<Layer>,
    pub bev: bool,
    pub targets: TargetConfig,
    /// The name of the second label set in the legend.
    pub second_name: Option<String>,
}

impl ShowOptions {
    fn has(&self, l: Layer) -> bool {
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
}

/// What a frame's picture shows, for the summary line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameSummary {
    pub objects: usize,
    pub kept: usize,
    pub skipped: BTreeMap<&'static str, usize>,
    pub dontcare: usize,
    pub second: Option<usize>,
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
        if let Some(n) = self.second {
            write!(f, "; second set {}", plural(n, "object", "objects"))?;
        }
        Ok(())
    }
}

/// One ground-truth object as drawn.
struct GtObject<'a> {
    line: usize,
    label: &'a Label,
    target: &'a ObjectTarget,
    /// The projected 2D box (fix-boxes' rounding), `None` when kept as
    /// annotated.
    projected: Option<Rect>,
}

impl GtObject<'_> {
    fn skipped(&self) -> Option<SkipReason> {
        self.target.skip
    }
    fn has_box(&self) -> bool {
        let l = self.label;
        l.h > 0.0 && l.w > 0.0 && l.l > 0.0
    }
}

/// One object of the second label set as drawn.
struct SecondObject<'a> {
    label: &'a Label,
    /// The ground-truth line with the same class and 3D box (a repaired
    /// folder from fix-boxes changes only 2D boxes): then only the 2D box
    /// is drawn, the rest would hide the ground truth's.
    same_as: Option<usize>,
}

/// Whether two labels describe the same object in 3D.
fn same_3d(a: &Label, b: &Label) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() < 1e-6;
    a.class_name == b.class_name
        && close(a.h, b.h)
        && close(a.w, b.w)
        && close(a.l, b.l)
        && close(a.x, b.x)
        && close(a.y, b.y)
        && close(a.z, b.z)
        && close(a.ry, b.ry)
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

fn stroke(colour: Colour, width: f64, dashed: bool) -> Stroke {
    Stroke::solid(colour, width).dashed_if(dashed, DASH)
}

fn union(a: &Rect, b: &Rect) -> Rect {
    Rect::new(
        a.x1.min(b.x1),
        a.y1.min(b.y1),
        a.x2.max(b.x2),
        a.y2.max(b.y2),
    )
}

fn draw_wireframe(
    img: &mut RgbImage,
    label: &Label,
    cam: &Camera,
    colour: Colour,
    front: Colour,
    width: f64,
    dashed: bool,
) {
    let edges = project_wireframe(&label.box3d(), cam, DEFAULT_NEAR_PLANE);
    // Rear edges first, so the front face is on top where they cross.
    for e in edges.iter().filter(|e| e.kind == EdgeKind::Edge) {
        stroke_line(img, e.a, e.b, &stroke(colour, width, dashed));
    }
    for e in edges.iter().filter(|e| e.kind != EdgeKind::Edge) {
        let w = if e.kind == EdgeKind::Front {
            width
        } else {
            (width * 0.75).max(1.0)
        };
        stroke_line(img, e.a, e.b, &stroke(front, w, dashed));
    }
}

/// The centre marker: a white dot with a black outline for an object with
/// a target, a ring for a skipped one.
fn draw_center(img: &mut RgbImage, c: (f64, f64), colour: Colour, hollow: bool) {
    let (x, y) = c;
    if !(x.is_finite() && y.is_finite()) {
        return;
    }
    if hollow {
        draw_ring(img, x, y, CENTER_RADIUS - 2.0, CENTER_RADIUS + 1.5, OUTLINE);
        draw_ring(img, x, y, CENTER_RADIUS - 1.0, CENTER_RADIUS + 0.5, colour);
    } else {
        fill_disc(img, x, y, CENTER_RADIUS + 1.5, OUTLINE);
        fill_disc(img, x, y, CENTER_RADIUS, colour);
    }
}

/// The targets' heatmaps of a frame, max over the class channels, at output
/// resolution.
fn max_heatmap(
    targets: &[ObjectTarget],
    objects: &[(usize, &Label)],
    cfg: &TargetConfig,
) -> Vec<f32> {
    let (w, h) = cfg.output_size();
    let n = w * h;
    let mut heat = vec![0f32; cfg.classes.len() * n];
    for (t, (_, label)) in targets.iter().zip(objects) {
        if let Some(ch) = heatmap_channel(t, label.class, cfg) {
            draw_gaussian(
                &mut heat[ch * n..(ch + 1) * n],
                w,
                h,
                t.cell.0 as usize,
                t.cell.1 as usize,
                t.radius,
            );
        }
    }
    (0..n)
        .map(|i| {
            (0..cfg.classes.len())
                .map(|c| heat[c * n + i])
                .fold(0.0, f32::max)
        })
        .collect()
}

fn depth_text(z: f64) -> String {
    format!("{z:.1} m")
}

/// Draws one frame: the annotated image, the legend panel below it and
/// with `--bev` the bird's-eye view beside the legend.
pub fn render(input: &FrameInput, opts: &ShowOptions) -> (RgbImage, FrameSummary) {
    let cam = input
        .calib
        .camera(Divisor::Homogeneous)
        .expect("parse_calib returns calibs with P2");
    let size = input.image.dimensions();
    let objects: Vec<(usize, &Label)> = input.labels.objects().collect();
    let targets = encode_frame(&objects, &cam, &input.calib, size, &opts.targets);
    let mut gt = Vec::new();
    let mut dontcare = Vec::new();
    let mut summary = FrameSummary::default();
    for ((line, label), target) in objects.iter().zip(&targets) {
        if label.is_dontcare() {
            dontcare.push(label.bbox);
            continue;
        }
        let (projected, _, _) = fix_object(label, &cam, size, ClipMode::Hull, DEFAULT_NEAR_PLANE);
        summary.objects += 1;
        match target.skip {
            None => summary.kept += 1,
            Some(r) => *summary.skipped.entry(r.as_str()).or_default() += 1,
        }
        gt.push(GtObject {
            line: *line,
            label,
            target,
            projected,
        });
    }
    summary.dontcare = dontcare.len();
    let second: Vec<SecondObject> = input
        .second
        .as_ref()
        .map(|f| {
            f.objects()
                .filter(|(_, l)| !l.is_dontcare())
                .map(|(_, label)| SecondObject {
                    label,
                    same_as: gt.iter().find(|o| same_3d(o.label, label)).map(|o| o.line),
                })
                .collect()
        })
        .unwrap_or_default();
    summary.second = input.second.as_ref().map(|_| second.len());

    let mut img = input.image.clone();
    if opts.has(Layer::Heatmap) {
        let heat = max_heatmap(&targets, &objects, &opts.targets);
        let (ow, oh) = opts.targets.output_size();
        let affine = AffineResize::new(size, opts.targets.input);
        let stride = opts.targets.stride as f64;
        overlay_heat(&mut img, |x, y| {
            // The cell a pixel falls in, as the encoder assigns centres.
            let (u, v) = affine.apply(x as f64, y as f64);
            let (c, r) = ((u / stride).floor(), (v / stride).floor());
            if c >= 0.0 && r >= 0.0 && (c as usize) < ow && (r as usize) < oh {
                heat[r as usize * ow + c as usize]
            } else {
                0.0
            }
        });
    }
    for b in &dontcare {
        fill_rect(&mut img, b.x1, b.y1, b.x2, b.y2, OUTLINE, 0.35);
        hatch_rect(&mut img, b.x1, b.y1, b.x2, b.y2, 7, DONTCARE_HATCH, 0.55);
        stroke_rect(
            &mut img,
            b.x1,
            b.y1,
            b.x2,
            b.y2,
            &Stroke::solid(DONTCARE_HATCH, 1.0),
        );
    }
    if opts.has(Layer::ThreeD) {
        // The second set's wireframes below the ground truth's: they mostly
        // overlap, and the ground truth is what the picture is about.
        for o in second.iter().filter(|o| o.same_as.is_none()) {
            let l = o.label;
            if l.h > 0.0 && l.w > 0.0 && l.l > 0.0 {
                draw_wireframe(&mut img, l, &cam, SECOND, SECOND, SECOND_WIDTH, false);
            }
        }
        for o in gt.iter().filter(|o| o.has_box()) {
            draw_wireframe(
                &mut img,
                o.label,
                &cam,
                WIREFRAME,
                FRONT,
                WIREFRAME_WIDTH,
                o.skipped().is_some(),
            );
        }
    }
    if opts.has(Layer::Projected) {
        for o in &gt {
            if let Some(r) = o.projected {
                stroke_rect(
                    &mut img,
                    r.x1,
                    r.y1,
                    r.x2,
                    r.y2,
                    &stroke(PROJECTED, PROJECTED_WIDTH, o.skipped().is_some()),
                );
            }
        }
    }
    if opts.has(Layer::Annotated) {
        for o in &gt {
            let b = o.label.bbox;
            stroke_rect(
                &mut img,
                b.x1,
                b.y1,
                b.x2,
                b.y2,
                &stroke(ANNOTATED, ANNOTATED_WIDTH, o.skipped().is_some()),
            );
        }
    }
    for o in &second {
        let l = o.label;
        if opts.has(Layer::Annotated) || opts.has(Layer::Projected) {
            let b = l.bbox;
            // A repaired box equal to the projected one is drawn as a thin
            // core inside the wider projected line, so both stay visible.
            let on_projected = opts.has(Layer::Projected)
                && o.same_as
                    .and_then(|line| gt.iter().find(|g| g.line == line))
                    .and_then(|g| g.projected)
                    .is_some_and(|p| p.max_edge_shift(&b) < 0.5);
            let width = if on_projected { 1.0 } else { SECOND_WIDTH };
            stroke_rect(
                &mut img,
                b.x1,
                b.y1,
                b.x2,
                b.y2,
                &Stroke::solid(SECOND, width),
            );
        }
    }
    if opts.has(Layer::Center) {
        for o in &gt {
            draw_center(&mut img, o.target.center_3d, CENTER, o.skipped().is_some());
        }
        for l in second
            .iter()
            .filter(|o| o.same_as.is_none())
            .map(|o| o.label)
        {
            if l.z > DEFAULT_NEAR_PLANE {
                let [u, v] = cam.project(&l.box3d().centre());
                fill_disc(&mut img, u, v, CENTER_RADIUS, OUTLINE);
                fill_disc(&mut img, u, v, CENTER_RADIUS - 1.5, SECOND);
            }
        }
    }

    // Labels last, placed so they neither cover each other nor the boxes'
    // corners.
    let bounds = (size.0 as f64, size.1 as f64);
    let anchor = |o: &GtObject| union(&o.label.bbox, &o.projected.unwrap_or(o.label.bbox));
    // Every box is kept clear, then every label placed.
    let mut taken: Vec<Rect> = gt.iter().map(anchor).collect();
    let mut labels: Vec<Rect> = Vec::new();
    taken.extend(
        second
            .iter()
            .filter(|o| o.same_as.is_none())
            .map(|o| o.label.bbox),
    );
    for o in &gt {
        let head = format!(
            "#{} {} {}",
            o.line,
            o.label.class_name,
            depth_text(o.label.z)
        );
        let reason = o.skipped().map(|r| format!(" skip: {}", r.as_str()));
        let mut spans: Vec<(&str, Colour)> = vec![(head.as_str(), TEXT)];
        if let Some(r) = &reason {
            spans.push((r.as_str(), SKIP_TEXT));
        }
        let wh = label_size(&spans, LABEL_FONT, LABEL_PAD);
        let r = place_label(wh, &anchor(o), bounds, &taken, false, 3.0);
        draw_label(
            &mut img, r.x1, r.y1, &spans, LABEL_FONT, LABEL_PAD, OUTLINE, 0.7,
        );
        taken.push(r);
        labels.push(r);
    }
    for l in second
        .iter()
        .filter(|o| o.same_as.is_none())
        .map(|o| o.label)
    {
        // Short (the score of a detection), and left out where it would
        // cover another label: class and depth are in the object list.
        let text = match l.score {
            Some(s) => format!("{s:.2}"),
            None => format!("{} {}", l.class_name, depth_text(l.z)),
        };
        let spans = [(text.as_str(), SECOND)];
        let wh = label_size(&spans, LABEL_FONT, LABEL_PAD);
        let r = place_label(wh, &l.bbox, bounds, &taken, true, 3.0);
        if labels.iter().any(|p| overlap_area(&r, p) > 0.0) {
            continue;
        }
        draw_label(
            &mut img, r.x1, r.y1, &spans, LABEL_FONT, LABEL_PAD, OUTLINE, 0.7,
        );
        taken.push(r);
        labels.push(r);
    }

    let info = info_for(input, opts, &gt, &second, &summary);
    let out = if opts.bev {
        let bev = render_bev(&gt, &second, &cam, size.0);
        let info_w = (size.0.max(BEV_SIZE + 420) - BEV_SIZE).max(420);
        let panel = draw_info(info_w, Some(BEV_SIZE), &info);
        let mut out = RgbImage::from_pixel(BEV_SIZE + info_w, size.1 + BEV_SIZE, PANEL);
        image::imageops::replace(&mut out, &img, 0, 0);
        image::imageops::replace(&mut out, &bev, 0, size.1 as i64);
        image::imageops::replace(&mut out, &panel, BEV_SIZE as i64, size.1 as i64);
        out
    } else {
        let panel = draw_info(size.0.max(420), None, &info);
        let mut out = RgbImage::from_pixel(panel.width(), size.1 + panel.height(), PANEL);
        image::imageops::replace(&mut out, &img, 0, 0);
        image::imageops::replace(&mut out, &panel, 0, size.1 as i64);
        out
    };
    (out, summary)
}

/// A legend entry's sample.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Line(Stroke),
    Wireframe,
    Dot,
    Ring,
    DontCare,
    Heat,
}

/// The text of the panel below the image.
struct Info {
    header: Vec<(String, Colour)>,
    summary: Vec<(String, Colour)>,
    legend: Vec<(Swatch, String)>,
    /// One line per ground-truth object, then one per second-set object.
    lines: Vec<Line>,
    second_lines: Vec<Line>,
}

type Line = Vec<(String, Colour)>;

fn info_for(
    input: &FrameInput,
    opts: &ShowOptions,
    gt: &[GtObject],
    second: &[SecondObject],
    s: &FrameSummary,
) -> Info {
    let (w, h) = input.image.dimensions();
    let mut header = vec![(format!("frame {}", input.id), TEXT)];
    match input.canvas {
        None => header.push((format!("   {w}x{h} image"), DIM_TEXT)),
        Some(src) => header.push((
            format!("   no image: blank {w}x{h} canvas (size: {})", src.as_str()),
            SKIP_TEXT,
        )),
    }
    let summary = vec![(s.to_string(), DIM_TEXT)];
    let mut legend = Vec::new();
    if opts.has(Layer::Annotated) {
        legend.push((
            Swatch::Line(Stroke::solid(ANNOTATED, ANNOTATED_WIDTH)),
            "annotated 2D box".into(),
        ));
    }
    if opts.has(Layer::Projected) {
        legend.push((
            Swatch::Line(Stroke::solid(PROJECTED, PROJECTED_WIDTH)),
            "projected box (fix-boxes' repair)".into(),
        ));
    }
    if opts.has(Layer::ThreeD) {
        legend.push((Swatch::Wireframe, "3D box, front face red".into()));
    }
    if opts.has(Layer::Center) {
        legend.push((Swatch::Dot, "projected 3D centre".into()));
        legend.push((Swatch::Ring, "centre of a skipped object".into()));
    }
    legend.push((
        Swatch::Line(stroke(TEXT, 2.0, true)),
        "dashed: skipped by targets (reason in orange)".into(),
    ));
    legend.push((Swatch::DontCare, "DontCare region".into()));
    if let Some(name) = &opts.second_name {
        legend.push((
            Swatch::Line(Stroke::solid(SECOND, 2.0)),
            format!("second set: {name} (2D box only where its 3D box is the ground truth's)"),
        ));
    }
    if opts.has(Layer::Heatmap) {
        legend.push((
            Swatch::Heat,
            "targets heatmap, 0 to 1 (max over classes)".into(),
        ));
    }
    let mut lines = Vec::new();
    let mut second_lines = Vec::new();
    if opts.bev {
        for o in gt {
            let l = o.label;
            let mut line = vec![(
                format!(
                    "#{} {}  z {:.2} m  trunc {:.2} occ {}  {}",
                    o.line,
                    l.class_name,
                    l.z,
                    l.truncated,
                    l.occluded,
                    o.target.difficulty.as_str()
                ),
                TEXT,
            )];
            match (o.target.skip, o.target.slot) {
                (Some(r), _) => line.push((format!("  skip: {}", r.as_str()), SKIP_TEXT)),
                (None, Some(slot)) => line.push((format!("  target slot {slot}"), DIM_TEXT)),
                (None, None) => {}
            }
            lines.push(line);
        }
        for o in second {
            let l = o.label;
            let text = match o
                .same_as
                .and_then(|line| gt.iter().find(|g| g.line == line))
            {
                Some(g) => format!(
                    "second: #{} same 3D box; 2D box {:.1} px from annotated (IoU {:.3})",
                    g.line,
                    l.bbox.max_edge_shift(&g.label.bbox),
                    iou_2d(&l.bbox, &g.label.bbox)
                ),
                None => {
                    let score = l
                        .score
                        .map(|s| format!("  score {s:.2}"))
                        .unwrap_or_default();
                    format!("second: {} {:.2} m{score}", l.class_name, l.z)
                }
            };
            second_lines.push(vec![(text, SECOND)]);
        }
    }
    Info {
        header,
        summary,
        legend,
        lines,
        second_lines,
    }
}

const SWATCH_W: f64 = 34.0;
const SWATCH_H: f64 = 14.0;

fn draw_swatch(img: &mut RgbImage, x: f64, y: f64, s: Swatch) {
    let (x2, y2, ym) = (x + SWATCH_W - 1.0, y + SWATCH_H - 1.0, y + SWATCH_H / 2.0);
    match s {
        Swatch::Line(st) => stroke_line(img, [x + 1.0, ym], [x2 - 1.0, ym], &st),
        Swatch::Wireframe => {
            // A box in perspective: rear face, front face, joining edges.
            let (d, w) = (6.0, 20.0);
            let rear = [
                [x + d, y],
                [x + d + w, y],
                [x + d + w, y2 - d],
                [x + d, y2 - d],
            ];
            let front = [[x, y + d], [x + w, y + d], [x + w, y2], [x, y2]];
            stroke_polyline(img, &rear, true, &Stroke::solid(WIREFRAME, 1.5));
            for k in 0..4 {
                stroke_line(img, rear[k], front[k], &Stroke::solid(WIREFRAME, 1.5));
            }
            stroke_polyline(img, &front, true, &Stroke::solid(FRONT, 1.5));
            stroke_line(img, front[0], front[2], &Stroke::solid(FRONT, 1.0));
            stroke_line(img, front[1], front[3], &Stroke::solid(FRONT, 1.0));
        }
        Swatch::Dot => draw_center(img, (x + SWATCH_W / 2.0, ym), CENTER, false),
        Swatch::Ring => draw_center(img, (x + SWATCH_W / 2.0, ym), CENTER, true),
        Swatch::DontCare => {
            fill_rect(img, x, y, x2, y2, Rgb([90, 90, 96]), 1.0);
            fill_rect(img, x, y, x2, y2, OUTLINE, 0.35);
            hatch_rect(img, x, y, x2, y2, 7, DONTCARE_HATCH, 0.55);
            stroke_rect(img, x, y, x2, y2, &Stroke::solid(DONTCARE_HATCH, 1.0));
        }
        Swatch::Heat => {
            // The overlay's ramp from 0 to 1 over a neutral grey.
            fill_rect(img, x, y, x2, y2, Rgb([90, 90, 96]), 1.0);
            for i in 0..SWATCH_W as i64 {
                let v = i as f32 / (SWATCH_W as f32 - 1.0);
                let alpha = crate::draw::raster::HEAT_ALPHA * v.sqrt();
                let xi = x + i as f64;
                fill_rect(img, xi, y, xi, y2, heat_colour(v), alpha);
            }
        }
    }
}

fn spans_of(v: &[(String, Colour)]) -> Vec<(&str, Colour)> {
    v.iter().map(|(s, c)| (s.as_str(), *c)).collect()
}

/// The legend panel: a header line, the legend entries flowed into rows,
/// then the object lines (cut to `height` when it is given).
fn draw_info(width: u32, height: Option<u32>, info: &Info) -> RgbImage {
    const PAD: f64 = 10.0;
    const HEADER: f32 = 16.0;
    const LEGEND: f32 = 14.0;
    const LINE: f32 = 13.0;
    let row_h = 22.0;
    let line_h = 17.0;
    let avail = width as f64 - 2.0 * PAD;
    // Flow the legend entries into rows.
    let mut placed = Vec::new();
    let (mut x, mut row) = (0.0, 0usize);
    for (i, (_, text)) in info.legend.iter().enumerate() {
        let w = SWATCH_W + 6.0 + measure(text, LEGEND).width + 22.0;
        if x > 0.0 && x + w > avail {
            x = 0.0;
            row += 1;
        }
        placed.push((i, x, row));
        x += w;
    }
    let rows = if info.legend.is_empty() { 0 } else { row + 1 };
    let header_h = 46.0;
    let legend_top = PAD + header_h;
    let lines_top = legend_top + rows as f64 * row_h + 8.0;
    let n_lines = info.lines.len() + info.second_lines.len();
    let natural = lines_top + n_lines as f64 * line_h + PAD;
    let h = height.unwrap_or(natural.ceil() as u32);
    let mut img = RgbImage::from_pixel(width, h, PANEL);
    let mut cx = PAD;
    for (t, c) in &info.header {
        cx += draw_text(&mut img, cx, PAD, t, HEADER, *c);
    }
    let mut cx = PAD;
    for (t, c) in &info.summary {
        cx += draw_text(&mut img, cx, PAD + 21.0, t, LEGEND, *c);
    }
    for (i, x, row) in placed {
        let (swatch, text) = &info.legend[i];
        let y = legend_top + row as f64 * row_h;
        draw_swatch(&mut img, PAD + x, y + 2.0, *swatch);
        draw_text(&mut img, PAD + x + SWATCH_W + 6.0, y, text, LEGEND, TEXT);
    }
    let fit = ((h as f64 - PAD - lines_top) / line_h).floor().max(0.0) as usize;
    let width_of = |lines: &[Line]| {
        lines
            .iter()
            .map(|l| l.iter().map(|(t, _)| measure(t, LINE).width).sum::<f64>())
            .fold(0.0, f64::max)
    };
    // The second set in a column of its own when the lines do not fit
    // below each other and the two columns fit side by side.
    let col2 = PAD + width_of(&info.lines) + 24.0;
    let two = n_lines > fit
        && !info.second_lines.is_empty()
        && col2 + width_of(&info.second_lines) <= width as f64 - PAD;
    let mut draw_column = |x: f64, lines: Vec<&Line>| {
        let shown = if lines.len() > fit {
            fit.saturating_sub(1)
        } else {
            lines.len()
        };
        for (k, line) in lines.iter().take(shown).enumerate() {
            let y = lines_top + k as f64 * line_h;
            let mut cx = x;
            for (t, c) in spans_of(line) {
                cx += draw_text(&mut img, cx, y, t, LINE, c);
            }
        }
        if shown < lines.len() {
            let y = lines_top + shown as f64 * line_h;
            let more = format!("... and {} more", lines.len() - shown);
            draw_text(&mut img, x, y, &more, LINE, DIM_TEXT);
        }
    };
    if two {
        draw_column(PAD, info.lines.iter().collect());
        draw_column(col2, info.second_lines.iter().collect());
    } else {
        draw_column(PAD, info.lines.iter().chain(&info.second_lines).collect());
    }
    img
}

/// The bird's-eye-view panel: grid, field of view, camera and the
/// footprints of both label sets.
fn render_bev(gt: &[GtObject], second: &[SecondObject], cam: &Camera, image_w: u32) -> RgbImage {
    let valid = |l: &Label| l.h > 0.0 && l.w > 0.0 && l.l > 0.0;
    let gt_fp: Vec<(&GtObject, [[f64; 2]; 4])> = gt
        .iter()
        .filter(|o| o.has_box())
        .map(|o| (o, footprint(&o.label.box3d())))
        .collect();
    let second_fp: Vec<[[f64; 2]; 4]> = second
        .iter()
        .filter(|o| o.same_as.is_none() && valid(o.label))
        .map(|o| footprint(&o.label.box3d()))
        .collect();
    let points: Vec<[f64; 2]> = gt_fp
        .iter()
        .flat_map(|(_, f)| f.iter().copied())
        .chain(second_fp.iter().flatten().copied())
        .collect();
    let view = BevView::fit(&points, BEV_SIZE);
    let mut img = RgbImage::from_pixel(BEV_SIZE, BEV_SIZE, BEV_BACKGROUND);
    let s = BEV_SIZE as f64;
    let (xs, zs) = view.grid();
    for &x in &xs {
        let [px, _] = view.to_px(x, 0.0);
        let c = if x == 0.0 { Rgb([90, 90, 104]) } else { GRID };
        draw_line(&mut img, [px, 0.0], [px, s], c, 1.0);
    }
    for &z in &zs {
        let [_, py] = view.to_px(0.0, z);
        let c = if z == 0.0 { Rgb([90, 90, 104]) } else { GRID };
        draw_line(&mut img, [0.0, py], [s, py], c, 1.0);
    }
    // Field of view: the rays through the image's left and right edges.
    let far = view.range * 2.0;
    for u in [-0.5, image_w as f64 - 0.5] {
        let dir = (u - cam.cu()) / cam.fu();
        let o = view.to_px(0.0, 0.0);
        let e = view.to_px(dir * far, far);
        stroke_line(
            &mut img,
            o,
            e,
            &Stroke::solid(Rgb([120, 120, 135]), 1.0).dashed_if(true, (6.0, 6.0)),
        );
    }
    let [cx, cy] = view.to_px(0.0, 0.0);
    fill_convex_polygon(
        &mut img,
        &[[cx, cy - 9.0], [cx + 6.0, cy + 4.0], [cx - 6.0, cy + 4.0]],
        TEXT,
        1.0,
    );
    // Grid labels: z along the left edge, x along the bottom.
    for &z in zs.iter().filter(|z| **z > 0.0) {
        let [_, py] = view.to_px(0.0, z);
        draw_text(
            &mut img,
            4.0,
            py - 15.0,
            &format!("{z:.0} m"),
            12.0,
            DIM_TEXT,
        );
    }
    for &x in xs.iter().filter(|x| **x != 0.0) {
        let [px, _] = view.to_px(x, 0.0);
        let t = format!("{x:.0}");
        let w = measure(&t, 12.0).width;
        if px - w / 2.0 >= 2.0 && px + w / 2.0 <= s - 2.0 {
            draw_text(&mut img, px - w / 2.0, s - 16.0, &t, 12.0, DIM_TEXT);
        }
    }
    for (o, f) in &gt_fp {
        let poly: Vec<[f64; 2]> = f.iter().map(|p| view.to_px(p[0], p[1])).collect();
        let dashed = o.skipped().is_some();
        fill_convex_polygon(&mut img, &poly, WIREFRAME, if dashed { 0.12 } else { 0.3 });
        stroke_polyline(&mut img, &poly, true, &stroke(WIREFRAME, 2.0, dashed));
        stroke_line(&mut img, poly[0], poly[1], &stroke(FRONT, 3.0, dashed));
    }
    for f in &second_fp {
        let poly: Vec<[f64; 2]> = f.iter().map(|p| view.to_px(p[0], p[1])).collect();
        stroke_polyline(&mut img, &poly, true, &Stroke::solid(SECOND, SECOND_WIDTH));
        stroke_line(&mut img, poly[0], poly[1], &Stroke::solid(SECOND, 3.0));
    }
    // Line numbers beside the ground-truth footprints.
    for (o, f) in &gt_fp {
        let poly: Vec<[f64; 2]> = f.iter().map(|p| view.to_px(p[0], p[1])).collect();
        let right = poly.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
        let mid = poly.iter().map(|p| p[1]).sum::<f64>() / 4.0;
        draw_text(
            &mut img,
            right + 4.0,
            mid - 8.0,
            &format!("#{}", o.line),
            12.0,
            TEXT,
        );
    }
    let title = format!(
        "bird's-eye view: x right, z forward, grid {:.0} m",
        view.grid_step()
    );
    fill_rect(
        &mut img,
        0.0,
        0.0,
        measure(&title, 13.0).width + 12.0,
        21.0,
        BEV_BACKGROUND,
        0.85,
    );
    draw_text(&mut img, 6.0, 4.0, &title, 13.0, TEXT);
    img
}

/// Encodes a PNG in memory. The default compression level: `Best` made
/// files 0.2% smaller at 2.8 times the CPU time (measured in docs/show.md).
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, String> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut buf = Vec::new();
    PngEncoder::new_with_quality(&mut buf, CompressionType::Default, FilterType::Adaptive)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())?;
    Ok(buf)
}

/// Why `id` cannot name a frame, if it cannot.
fn check_id(id: &str) -> Result<(), String> {
    if id.is_empty() || id.starts_with('.') || id.contains(['/', '\\']) {
        return Err(format!(
            "frame '{id}': not a frame id (a file stem such as 000042)"
        ));
    }
    for ext in [".png", ".txt"] {
        if let Some(stem) = id.strip_suffix(ext) {
            return Err(format!(
                "frame '{id}': not a frame id; did you mean '{stem}'?"
            ));
        }
    }
    Ok(())
}

/// Reads one frame; `Err` holds its located errors. Warnings go to stderr.
fn read_frame(
    ds: &Dataset,
    id: &str,
    sizes: &crate::kitti::ImageSizes,
    second_dir: Option<&Path>,
) -> Result<FrameInput, Vec<String>> {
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
    let mut errors = Vec::new();
    for p in &frame.problems {
        if p.severity == Severity::Error {
            errors.push(p.to_string());
        } else {
            eprintln!("{p}");
        }
    }
    let second = second_dir.map(|dir| {
        let path = dir.join(format!("{id}.txt"));
        match crate::io::read_small(&path) {
            Ok(bytes) => {
                let f = parse_labels(bytes, ScoreField::Optional);
                for p in &f.problems {
                    let p = p.clone().in_file(&path, Some(id));
                    if p.severity == Severity::Error {
                        errors.push(p.to_string());
                    } else {
                        eprintln!("{p}");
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
    let (Some(labels), Some(calib), Some((size, source)), true) =
        (frame.labels, frame.calib, frame.size, errors.is_empty())
    else {
        return Err(errors);
    };
    let (image, canvas) = if source == ImageSizeSource::Png {
        let path = ds.image_path(id);
        let bytes = std::fs::read(&path).map_err(|e| vec![format!("{}: {e}", path.display())])?;
        let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
            .map_err(|e| vec![format!("{}: cannot decode the PNG: {e}", path.display())])?;
        (img.to_rgb8(), None)
    } else {
        (RgbImage::from_pixel(size.0, size.1, CANVAS), Some(source))
    };
    Ok(FrameInput {
        id: id.to_string(),
        image,
        canvas,
        labels,
        calib,
        second: second.flatten(),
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

pub fn run(args: &ShowArgs) -> Result<Outcome, String> {
    let ds = Dataset::open(&args.root)?;
    let mut ids: Vec<String> = args.frames.clone();
    if let Some(spec) = &args.split {
        ids.extend(ds.split(Some(spec))?.ids);
    }
    if ids.is_empty() {
        return Err("no frames to draw: give FRAME ids or --split".into());
    }
    // A frame listed twice is drawn once.
    let mut seen = std::collections::HashSet::new();
    ids.retain(|id| seen.insert(id.clone()));
    if let Some(dir) = &args.labels {
        if !dir.is_dir() {
            return Err(format!("--labels {}: not a directory", dir.display()));
        }
    }
    let inputs = [&ds.label_dir, &ds.calib_dir, &ds.image_dir]
        .into_iter()
        .chain(args.labels.as_ref());
    for input in inputs {
        if same_dir(&args.out, input) {
            return Err(format!(
                "--out {} is the input folder {}: show never writes into its inputs",
                args.out.display(),
                input.display()
            ));
        }
    }
    if args.boxes.is_empty() {
        return Err("--boxes is empty".into());
    }
    let sizes = args.sizes.load()?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("{}: cannot create: {e}", args.out.display()))?;
    let opts = ShowOptions {
        layers: args.boxes.clone(),
        bev: args.bev,
        targets: default_target_config(),
        second_name: args.labels.as_ref().map(|d| {
            d.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| d.display().to_string())
        }),
    };
    type Drawn = (String, Option<((u32, u32), ImageSizeSource)>);
    let results: Vec<Result<Drawn, Vec<String>>> = ids
        .par_iter()
        .map(|id| {
            let input = read_frame(&ds, id, &sizes, args.labels.as_deref())?;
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
        eprintln!("{note}");
    }
    let mut failed = 0;
    for r in &results {
        match r {
            Ok((line, _)) => println!("{line}"),
            Err(errors) => {
                failed += 1;
                for e in errors {
                    eprintln!("{e}");
                }
            }
        }
    }
    if failed > 0 {
        let rest = if failed == ids.len() {
            "nothing was written".to_string()
        } else {
            format!("the others were written to {}", args.out.display())
        };
        eprintln!(
            "kitti-prep: {failed} of {} frames could not be drawn (see above); {rest}",
            ids.len()
        );
        Ok(Outcome::DataErrors)
    } else {
        Ok(Outcome::Success)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::calib::parse_calib;
    use crate::kitti::ObjectClass;

    #[test]
    fn the_default_target_config_is_that_of_kitti_prep_targets() {
        let c = default_target_config();
        assert_eq!(c.input, (1280, 384));
        assert_eq!(c.stride, 4);
        assert_eq!(
            c.classes,
            vec![
                ObjectClass::Pedestrian,
                ObjectClass::Car,
                ObjectClass::Cyclist
            ]
        );
        assert_eq!(c.depth_range, (2.0, 65.0));
        assert!(c.skip_unknown_difficulty);
        assert!(c.merged.is_empty());
    }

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

    /// A car on a pure pinhole camera, drawn on a blank canvas: the
    /// annotated corners, the projected box's corners and the centre carry
    /// their colours where the hand computation puts them.
    #[test]
    fn a_car_on_a_pinhole_canvas() {
        let calib = parse_calib(b"P2: 700 0 600 0 0 700 180 0 0 0 1 0\n")
            .0
            .unwrap();
        let labels = parse_labels(
            b"Car 0.00 0 0.00 500.3 150.6 700.2 250.4 1.50 1.60 4.00 0.00 1.75 20.00 0.00\n"
                .to_vec(),
            ScoreField::Optional,
        );
        let input = FrameInput {
            id: "x".into(),
            image: RgbImage::from_pixel(1242, 375, CANVAS),
            canvas: Some(ImageSizeSource::Default),
            labels,
            calib,
            second: None,
        };
        let px =
            |img: &RgbImage, x: f64, y: f64| *img.get_pixel(x.round() as u32, y.round() as u32);
        let only = |l: Layer| ShowOptions {
            layers: vec![l],
            bev: false,
            targets: default_target_config(),
            second_name: None,
        };
        let (img, summary) = render(&input, &only(Layer::Annotated));
        assert_eq!((summary.objects, summary.kept), (1, 1));
        for (x, y) in [
            (500.3, 150.6),
            (700.2, 150.6),
            (700.2, 250.4),
            (500.3, 250.4),
        ] {
            assert_eq!(px(&img, x, y), ANNOTATED, "({x}, {y})");
        }
        assert_eq!(px(&img, 600.0, 200.0), CANVAS);
        // The projected box: ry = 0, x extent +-2 m, near face z = 19.2,
        // far top edge at z = 20.8 (as in the encoder's hand test).
        let (u1, u2) = (600.0 - 1400.0 / 19.2, 600.0 + 1400.0 / 19.2);
        let (v1, v2) = (180.0 + 175.0 / 20.8, 180.0 + 1225.0 / 19.2);
        let (img, _) = render(&input, &only(Layer::Projected));
        for (x, y) in [(u1, v1), (u2, v1), (u2, v2), (u1, v2)] {
            assert_eq!(px(&img, x, y), PROJECTED, "({x}, {y})");
        }
        // The centre (0, 1.0, 20) projects to (600, 215).
        let (img, _) = render(&input, &only(Layer::Center));
        assert_eq!(px(&img, 600.0, 215.0), CENTER);
        assert_eq!(px(&img, 600.0 + CENTER_RADIUS + 1.0, 215.0), OUTLINE);
        // The wireframe's front face (x = +2 m) is red, the rear green.
        let (img, _) = render(&input, &only(Layer::ThreeD));
        assert_eq!(px(&img, u2, 180.0 + 1225.0 / 19.2), FRONT);
        assert_eq!(
            px(&img, 600.0 - 1400.0 / 20.8, 180.0 + 1225.0 / 20.8),
            WIREFRAME
        );
        // The legend panel sits below the image.
        assert!(img.height() > 375 && img.width() == 1242);
    }
}
