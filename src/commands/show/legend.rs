//! The panel below the image: header, summary, the colour legend and one
//! line per object.

use image::{Rgb, RgbImage};

use super::palette::*;
use crate::draw::raster::{
    fill_rect, hatch_rect, heat_colour, stroke_line, stroke_polyline, stroke_rect, Colour, Stroke,
};
use crate::draw::text::{draw_text, measure};

use super::marks::{draw_center, stroke};
use super::objects::{GtObject, SecondObject};
use super::options::{FrameInput, FrameSummary, Layer, ShowOptions};
use crate::geometry::iou::iou_2d;
use crate::kitti::difficulty::difficulty_name;

/// A legend entry's sample.
#[derive(Debug, Clone, Copy)]
pub(super) enum Swatch {
    Line(Stroke),
    Wireframe,
    Dot,
    Ring,
    DontCare,
    Heat,
}

/// The text of the panel below the image.
pub(super) struct Info {
    pub(super) header: Vec<(String, Colour)>,
    pub(super) summary: Vec<(String, Colour)>,
    pub(super) legend: Vec<(Swatch, String)>,
    /// One line per ground-truth object, then one per second-set object.
    pub(super) lines: Vec<Line>,
    pub(super) second_lines: Vec<Line>,
}

pub(super) type Line = Vec<(String, Colour)>;

pub(super) fn info_for(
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
    let legend = legend_entries(input, opts);
    let (lines, second_lines) = if opts.bev {
        object_lines(input, gt, second)
    } else {
        (Vec::new(), Vec::new())
    };
    Info {
        header,
        summary,
        legend,
        lines,
        second_lines,
    }
}

/// The legend: one entry per drawn layer, the dashed and DontCare
/// entries, the second set's (or the verdict's) colours and the heatmap.
fn legend_entries(input: &FrameInput, opts: &ShowOptions) -> Vec<(Swatch, String)> {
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
    match (&opts.second_name, &input.verdict) {
        (Some(name), Some(_)) => {
            legend.push((
                Swatch::Line(Stroke::solid(TRUE_POSITIVE, 2.0)),
                format!("{name}: true positive (2D, official IoU, moderate)"),
            ));
            legend.push((
                Swatch::Line(Stroke::solid(FALSE_POSITIVE, 2.0)),
                "false positive".into(),
            ));
            legend.push((
                Swatch::Line(Stroke::solid(NOT_COUNTED, 2.0)),
                "not counted (too small, in DontCare, on an ignored object, other class)".into(),
            ));
            legend.push((
                Swatch::Line(Stroke::solid(MISSED, MISSED_WIDTH)),
                "missed object (outside its box)".into(),
            ));
        }
        (Some(name), None) => legend.push((
            Swatch::Line(Stroke::solid(SECOND, 2.0)),
            format!("second set: {name} (2D box only where its 3D box is the ground truth's)"),
        )),
        (None, _) => {}
    }
    if opts.has(Layer::Heatmap) {
        legend.push((
            Swatch::Heat,
            "targets heatmap, 0 to 1 (max over classes)".into(),
        ));
    }
    legend
}

/// The object lines of the `--bev` panel: one per ground-truth object
/// (line, class, depth, truncation, occlusion, difficulty, the target slot
/// or skip reason), then one per second-set object.
fn object_lines(
    input: &FrameInput,
    gt: &[GtObject],
    second: &[SecondObject],
) -> (Vec<Line>, Vec<Line>) {
    let mut lines = Vec::new();
    let mut second_lines = Vec::new();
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
                difficulty_name(o.target.difficulty)
            ),
            TEXT,
        )];
        match (o.target.skip, o.target.slot) {
            (Some(r), _) => line.push((format!("  skip: {}", r.as_str()), SKIP_TEXT)),
            (None, Some(slot)) => line.push((format!("  target slot {slot}"), DIM_TEXT)),
            (None, None) => {}
        }
        if o.missed {
            line.push(("  missed".into(), MISSED));
        }
        lines.push(line);
    }
    for o in second {
        let l = o.label;
        let text = match o.same_as.map(|k| &gt[k]) {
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
        let text = match (&input.verdict, o.status) {
            (Some(_), Some(s)) => format!("{text}  {}", s.key()),
            (Some(_), None) => format!("{text}  not evaluated"),
            (None, _) => text,
        };
        second_lines.push(vec![(text, o.colour)]);
    }
    (lines, second_lines)
}

pub(super) const SWATCH_W: f64 = 34.0;
pub(super) const SWATCH_H: f64 = 14.0;

pub(super) fn draw_swatch(img: &mut RgbImage, x: f64, y: f64, s: Swatch) {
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

pub(super) fn spans_of(v: &[(String, Colour)]) -> Vec<(&str, Colour)> {
    v.iter().map(|(s, c)| (s.as_str(), *c)).collect()
}

/// The legend panel: a header line, the legend entries flowed into rows,
/// then the object lines (cut to `height` when it is given).
pub(super) fn draw_info(width: u32, height: Option<u32>, info: &Info) -> RgbImage {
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
