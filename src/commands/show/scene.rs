//! One frame's drawing: the objects of both label sets over the image (or
//! a blank canvas), with the legend panel below and, with `--bev`, the
//! bird's-eye view beside it.

use image::RgbImage;

use super::bev::render_bev;
use super::legend::{draw_info, info_for, Info};
use super::marks::{draw_center, stroke};
use super::objects::{frame_objects, FrameObjects, GtObject, SecondObject};
use super::options::{FrameInput, FrameSummary, Layer, ShowOptions};
use super::palette::*;
use crate::draw::place::LabelPlacer;
use crate::draw::raster::{
    fill_disc, fill_rect, hatch_rect, overlay_heat, stroke_line, stroke_rect, Colour, Stroke,
};
use crate::draw::text::{draw_label, label_size};
use crate::geometry::projection::{Divisor, DEFAULT_NEAR_PLANE};
use crate::geometry::wireframe::{project_wireframe, EdgeKind};
use crate::geometry::{Camera, Rect};
use crate::kitti::Label;
use crate::targets::augment::{augment_frame, target_in_sample, transform_label_file, warp_rgb8};
use crate::targets::encode::{
    encode_frame, encode_sample, heatmaps, ImageTransform, ObjectTarget, TargetConfig,
};

pub(super) fn union(a: &Rect, b: &Rect) -> Rect {
    Rect::new(
        a.x1.min(b.x1),
        a.y1.min(b.y1),
        a.x2.max(b.x2),
        a.y2.max(b.y2),
    )
}

pub(super) fn draw_wireframe(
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

/// The targets' heatmaps of a frame, max over the class channels, at output
/// resolution.
pub(super) fn max_heatmap(
    targets: &[ObjectTarget],
    objects: &[(usize, &Label)],
    cfg: &TargetConfig,
) -> Vec<f32> {
    let (w, h) = cfg.output_size();
    let n = w * h;
    let heat = heatmaps(targets, objects, cfg);
    (0..n)
        .map(|i| {
            (0..cfg.classes.len())
                .map(|c| heat[c * n + i])
                .fold(0.0, f32::max)
        })
        .collect()
}

pub(super) fn depth_text(z: f64) -> String {
    format!("{z:.1} m")
}

/// Draws one frame: the annotated image, the legend panel below it and
/// with `--bev` the bird's-eye view beside the legend. With
/// `opts.sample`, the frame as that augmented sample: the warped image,
/// the transformed labels and the calibration of the transformed image
/// ([`augment_frame`]), and the targets [`encode_sample`] gives the frame.
pub fn render(input: &FrameInput, opts: &ShowOptions) -> (RgbImage, FrameSummary) {
    let Some(sample) = &opts.sample else {
        return render_frame(input, opts, None);
    };
    let cam = input
        .calib
        .camera(Divisor::Homogeneous)
        .expect("parse_calib returns calibs with P2");
    let size = input.image.dimensions();
    let objects: Vec<(usize, &Label)> = input.labels.objects().collect();
    let t = sample.transform(size);
    let targets: Vec<ObjectTarget> =
        encode_sample(&objects, &cam, &input.calib, size, &opts.targets, sample)
            .iter()
            .map(|o| target_in_sample(o, &t))
            .collect();
    let p2 = input.calib.p[2].expect("parse_calib returns calibs with P2");
    let moved = augment_frame(&objects, &p2, size, sample);
    let (w, h) = sample.augment.output;
    let warped = warp_rgb8(size.0, size.1, input.image.as_raw(), &t);
    let mirror = sample.mirrors_3d();
    let sample_input = FrameInput {
        id: input.id.clone(),
        image: RgbImage::from_raw(w, h, warped).expect("the warp fills the canvas"),
        canvas: input.canvas,
        labels: transform_label_file(&input.labels, &t, mirror),
        calib: moved.calib,
        second: input
            .second
            .as_ref()
            .map(|f| transform_label_file(f, &t, mirror)),
        // Keyed by line numbers, which the transform keeps.
        verdict: input.verdict.clone(),
    };
    render_frame(&sample_input, opts, Some(targets))
}

/// [`render`] of a frame, or of a sample's frame with the targets of the
/// sample (`targets`, in the sample's pixels).
fn render_frame(
    input: &FrameInput,
    opts: &ShowOptions,
    targets: Option<Vec<ObjectTarget>>,
) -> (RgbImage, FrameSummary) {
    let cam = input
        .calib
        .camera(Divisor::Homogeneous)
        .expect("parse_calib returns calibs with P2");
    let size = input.image.dimensions();
    let objects: Vec<(usize, &Label)> = input.labels.objects().collect();
    let targets =
        targets.unwrap_or_else(|| encode_frame(&objects, &cam, &input.calib, size, &opts.targets));
    let FrameObjects {
        gt,
        second,
        dontcare,
        summary,
    } = frame_objects(input, &objects, &targets, &cam);
    let mut img = input.image.clone();
    if opts.has(Layer::Heatmap) {
        draw_heatmap(&mut img, &targets, &objects, &opts.targets);
    }
    draw_dontcare(&mut img, &dontcare);
    draw_boxes(&mut img, opts, &gt, &second, &cam);
    draw_labels(&mut img, &gt, &second);
    let info = info_for(input, opts, &gt, &second, &summary);
    (compose(img, opts, &info, &gt, &second, &cam), summary)
}

/// The targets' heatmap (max over the classes) over the image, each pixel
/// coloured by the output cell it falls in.
fn draw_heatmap(
    img: &mut RgbImage,
    targets: &[ObjectTarget],
    objects: &[(usize, &Label)],
    cfg: &TargetConfig,
) {
    let size = img.dimensions();
    let heat = max_heatmap(targets, objects, cfg);
    let (ow, oh) = cfg.output_size();
    let affine = ImageTransform::resize(size, cfg.input);
    let stride = cfg.stride as f64;
    overlay_heat(img, |x, y| {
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

/// DontCare regions: shaded and hatched.
fn draw_dontcare(img: &mut RgbImage, dontcare: &[Rect]) {
    for b in dontcare {
        fill_rect(img, b.x1, b.y1, b.x2, b.y2, OUTLINE, 0.35);
        hatch_rect(img, b.x1, b.y1, b.x2, b.y2, 7, DONTCARE_HATCH, 0.55);
        stroke_rect(
            img,
            b.x1,
            b.y1,
            b.x2,
            b.y2,
            &Stroke::solid(DONTCARE_HATCH, 1.0),
        );
    }
}

/// The boxes of the layers: wireframes (the second set's below the ground
/// truth's), projected and annotated 2D boxes, the second set's 2D boxes,
/// the missed objects' outlines and the centres.
fn draw_boxes(
    img: &mut RgbImage,
    opts: &ShowOptions,
    gt: &[GtObject],
    second: &[SecondObject],
    cam: &Camera,
) {
    if opts.has(Layer::ThreeD) {
        // The second set's wireframes below the ground truth's: they mostly
        // overlap, and the ground truth is what the picture is about.
        for o in second.iter().filter(|o| o.same_as.is_none()) {
            let l = o.label;
            if l.box3d().has_volume() {
                draw_wireframe(img, l, cam, o.colour, o.colour, SECOND_WIDTH, false);
            }
        }
        for o in gt.iter().filter(|o| o.has_box()) {
            draw_wireframe(
                img,
                o.label,
                cam,
                WIREFRAME,
                FRONT,
                WIREFRAME_WIDTH,
                o.skipped().is_some(),
            );
        }
    }
    if opts.has(Layer::Projected) {
        for o in gt {
            if let Some(r) = o.projected {
                stroke_rect(
                    img,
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
        for o in gt {
            let b = o.label.bbox;
            stroke_rect(
                img,
                b.x1,
                b.y1,
                b.x2,
                b.y2,
                &stroke(ANNOTATED, ANNOTATED_WIDTH, o.skipped().is_some()),
            );
        }
    }
    for o in second {
        let l = o.label;
        if opts.has(Layer::Annotated) || opts.has(Layer::Projected) {
            let b = l.bbox;
            // A repaired box equal to the projected one is drawn as a thin
            // core inside the wider projected line, so both stay visible.
            let on_projected = opts.has(Layer::Projected)
                && o.same_as
                    .and_then(|k| gt[k].projected)
                    .is_some_and(|p| p.max_edge_shift(&b) < 0.5);
            let width = if on_projected { 1.0 } else { SECOND_WIDTH };
            stroke_rect(img, b.x1, b.y1, b.x2, b.y2, &Stroke::solid(o.colour, width));
        }
    }
    // Missed objects: an outline just outside the annotated box.
    for o in gt.iter().filter(|o| o.missed) {
        let (b, g) = (o.label.bbox, MISSED_GAP);
        stroke_rect(
            img,
            b.x1 - g,
            b.y1 - g,
            b.x2 + g,
            b.y2 + g,
            &Stroke::solid(MISSED, MISSED_WIDTH),
        );
    }
    if opts.has(Layer::Center) {
        for o in gt {
            draw_center(img, o.target.center_3d, CENTER, o.skipped().is_some());
        }
        for o in second.iter().filter(|o| o.same_as.is_none()) {
            let l = o.label;
            if l.z > DEFAULT_NEAR_PLANE {
                let [u, v] = cam.project(&l.box3d().centre());
                fill_disc(img, u, v, CENTER_RADIUS, OUTLINE);
                fill_disc(img, u, v, CENTER_RADIUS - 1.5, o.colour);
            }
        }
    }
}

/// The labels, last, placed so they neither cover each other nor the
/// boxes' corners: class, depth and skip reason of every ground-truth
/// object, the score (or class and depth) of the second set's objects
/// where it fits.
fn draw_labels(img: &mut RgbImage, gt: &[GtObject], second: &[SecondObject]) {
    let size = img.dimensions();
    let bounds = (size.0 as f64, size.1 as f64);
    let anchor = |o: &GtObject| union(&o.label.bbox, &o.projected.unwrap_or(o.label.bbox));
    // Every box is kept clear, then every label placed (the placer makes
    // the choices of `place_label` over these rects, without scanning them
    // all for each label).
    let boxes: Vec<Rect> = gt
        .iter()
        .map(anchor)
        .chain(
            second
                .iter()
                .filter(|o| o.same_as.is_none())
                .map(|o| o.label.bbox),
        )
        .collect();
    let mut placer = LabelPlacer::new(bounds, boxes);
    for o in gt {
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
        if o.missed {
            spans.push((" missed", MISSED));
        }
        let wh = label_size(&spans, LABEL_FONT, LABEL_PAD);
        let r = placer.place(wh, &anchor(o), false, 3.0);
        draw_label(img, r.x1, r.y1, &spans, LABEL_FONT, LABEL_PAD, OUTLINE, 0.7);
        placer.add_label(r);
    }
    for o in second.iter().filter(|o| o.same_as.is_none()) {
        let l = o.label;
        // Short (the score of a detection), and left out where it would
        // cover another label: class and depth are in the object list.
        let text = match l.score {
            Some(s) => format!("{s:.2}"),
            None => format!("{} {}", l.class_name, depth_text(l.z)),
        };
        let spans = [(text.as_str(), o.colour)];
        let wh = label_size(&spans, LABEL_FONT, LABEL_PAD);
        let r = placer.place(wh, &l.bbox, true, 3.0);
        if placer.overlaps_label(&r) {
            continue;
        }
        draw_label(img, r.x1, r.y1, &spans, LABEL_FONT, LABEL_PAD, OUTLINE, 0.7);
        placer.add_label(r);
    }
}

/// The picture: the drawn image with the legend panel below it, and with
/// `--bev` the bird's-eye view beside the panel.
fn compose(
    img: RgbImage,
    opts: &ShowOptions,
    info: &Info,
    gt: &[GtObject],
    second: &[SecondObject],
    cam: &Camera,
) -> RgbImage {
    let size = img.dimensions();
    if opts.bev {
        let bev = render_bev(gt, second, cam, size.0);
        let info_w = (size.0.max(BEV_SIZE + 420) - BEV_SIZE).max(420);
        let panel = draw_info(info_w, Some(BEV_SIZE), info);
        let mut out = RgbImage::from_pixel(BEV_SIZE + info_w, size.1 + BEV_SIZE, PANEL);
        image::imageops::replace(&mut out, &img, 0, 0);
        image::imageops::replace(&mut out, &bev, 0, size.1 as i64);
        image::imageops::replace(&mut out, &panel, BEV_SIZE as i64, size.1 as i64);
        out
    } else {
        let panel = draw_info(size.0.max(420), None, info);
        let mut out = RgbImage::from_pixel(panel.width(), size.1 + panel.height(), PANEL);
        image::imageops::replace(&mut out, &img, 0, 0);
        image::imageops::replace(&mut out, &panel, 0, size.1 as i64);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::objects::{same_3d, Same3dIndex};
    use super::super::options::MAX_DRAWN_OBJECTS;
    use super::*;
    use crate::kitti::calib::parse_calib;
    use crate::kitti::label::{parse_labels, ScoreField};
    use crate::kitti::ImageSizeSource;
    use crate::targets::encode::SampleSpec;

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
            verdict: None,
        };
        let px =
            |img: &RgbImage, x: f64, y: f64| *img.get_pixel(x.round() as u32, y.round() as u32);
        let only = |l: Layer| ShowOptions {
            layers: vec![l],
            bev: false,
            targets: TargetConfig::default(),
            sample: None,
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

    /// `--augment flip` on a 1280x384 canvas (the resize is the identity):
    /// the centre, the annotated box and the heatmap peak move to `W - u`,
    /// the picture has the input's size, and the plain render is untouched.
    #[test]
    fn a_flipped_sample_draws_everything_mirrored() {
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
            image: RgbImage::from_pixel(1280, 384, CANVAS),
            canvas: Some(ImageSizeSource::Default),
            labels,
            calib,
            second: None,
            verdict: None,
        };
        let px =
            |img: &RgbImage, x: f64, y: f64| *img.get_pixel(x.round() as u32, y.round() as u32);
        let flipped = |l: Layer| ShowOptions {
            layers: vec![l],
            bev: false,
            targets: TargetConfig::default(),
            sample: Some(SampleSpec {
                augment: crate::geometry::augment::Augment {
                    flip: true,
                    ..crate::geometry::augment::Augment::none((1280, 384))
                },
                convention: crate::geometry::augment::DepthConvention::Geometric,
            }),
            second_name: None,
        };
        // The centre (600, 215) is drawn at (1280 - 600, 215).
        let (img, summary) = render(&input, &flipped(Layer::Center));
        assert_eq!((summary.objects, summary.kept), (1, 1));
        assert_eq!(px(&img, 680.0, 215.0), CENTER);
        assert_eq!(px(&img, 600.0, 215.0), CANVAS);
        // The annotated box x1..x2 = 500.3..700.2 becomes 579.8..779.7.
        let (img, _) = render(&input, &flipped(Layer::Annotated));
        assert_eq!(px(&img, 1280.0 - 700.2, 150.6), ANNOTATED);
        assert_eq!(px(&img, 1280.0 - 500.3, 250.4), ANNOTATED);
        // The projected (mirrored) 3D box through the mirrored P2 lands on
        // the mirror of the frame's projected box.
        let (img, _) = render(&input, &flipped(Layer::Projected));
        let (u1, v1) = (600.0 - 1400.0 / 19.2, 180.0 + 175.0 / 20.8);
        assert_eq!(px(&img, 1280.0 - u1, v1), PROJECTED);
        let plain = ShowOptions {
            sample: None,
            ..flipped(Layer::Center)
        };
        assert_eq!(px(&render(&input, &plain).0, 600.0, 215.0), CENTER);
    }

    /// Label lines of `n` random cars (deterministic), the first `copies`
    /// of each `period` lines repeated.
    fn random_cars(seed: u64, n: usize) -> Vec<String> {
        let mut state = seed | 1;
        let mut next = move |lo: f64, hi: f64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
        };
        (0..n)
            .map(|_| {
                let (x1, y1) = (next(0.0, 1200.0), next(100.0, 330.0));
                let (x2, y2) = (x1 + next(10.0, 200.0), y1 + next(10.0, 120.0));
                format!(
                    "Car {:.2} {} {:.2} {x1:.2} {y1:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}",
                    next(0.0, 0.5),
                    next(0.0, 2.99) as u32,
                    next(-3.0, 3.0),
                    x2.min(1241.0),
                    y2.min(374.0),
                    next(1.3, 1.8),
                    next(1.5, 2.0),
                    next(3.2, 4.8),
                    next(-20.0, 20.0),
                    next(1.0, 2.5),
                    next(5.0, 70.0),
                    next(-3.1, 3.1)
                )
            })
            .collect()
    }

    /// The index finds the first ground-truth label with the same class
    /// and 3D box, as the scan over all of them does, also for values next
    /// to bucket edges and for near misses.
    #[test]
    fn same_3d_index_finds_the_first_match() {
        let mut gt_lines = random_cars(7, 300);
        // Values on and just off bucket edges, repeated boxes, other classes.
        for k in 0..40 {
            let edge = (k as f64 - 0.3718) / 1024.0;
            gt_lines.push(format!(
                "Car 0 0 0 1 1 50 50 {edge} 1.6 4 {edge} 1.5 {:.7} 0.1",
                20.0 + edge
            ));
        }
        gt_lines.push(gt_lines[3].clone());
        gt_lines.push(gt_lines[3].replacen("Car", "Van", 1));
        let gt_text = gt_lines.join("\n") + "\n";
        let gt = parse_labels(gt_text.into_bytes(), ScoreField::Optional);
        let gt: Vec<&Label> = gt.objects().map(|(_, l)| l).collect();
        let index = Same3dIndex::new(gt.iter().copied());
        // Each ground-truth box moved by amounts around the 1e-6 tolerance.
        let mut found = 0;
        for (k, g) in gt.iter().enumerate() {
            for shift in [0.0, 4e-7, -9e-7, 1.1e-6, -3e-6] {
                let mut l = (*g).clone();
                match k % 4 {
                    0 => l.h += shift,
                    1 => l.z += shift,
                    2 => l.ry += shift,
                    _ => l.x += shift,
                }
                let want = gt.iter().position(|o| same_3d(o, &l));
                assert_eq!(index.find(&l), want, "object {k} shifted by {shift}");
                found += want.is_some() as usize;
            }
        }
        assert!(found >= 3 * gt.len(), "{found}");
    }

    /// Past [`MAX_DRAWN_OBJECTS`] objects a frame's image part is the one
    /// of its first objects alone, and the summary counts them all and
    /// says that the frame was cut.
    #[test]
    fn crowded_frames_draw_their_first_objects() {
        let calib = parse_calib(b"P2: 700 0 600 0 0 700 180 0 0 0 1 0\n")
            .0
            .unwrap();
        let lines = random_cars(9, MAX_DRAWN_OBJECTS + 300);
        let input = |n: usize| FrameInput {
            id: "crowded".into(),
            image: RgbImage::from_pixel(1242, 375, CANVAS),
            canvas: Some(ImageSizeSource::Default),
            labels: parse_labels(
                (lines[..n].join("\n") + "\n").into_bytes(),
                ScoreField::Optional,
            ),
            calib: calib.clone(),
            second: None,
            verdict: None,
        };
        let opts = ShowOptions {
            layers: vec![Layer::Annotated, Layer::ThreeD, Layer::Center],
            bev: false,
            targets: TargetConfig::default(),
            sample: None,
            second_name: None,
        };
        let (all, summary) = render(&input(lines.len()), &opts);
        let (first, first_summary) = render(&input(MAX_DRAWN_OBJECTS), &opts);
        assert_eq!(summary.objects, MAX_DRAWN_OBJECTS + 300);
        assert_eq!(summary.drawn, Some((MAX_DRAWN_OBJECTS, None)));
        assert_eq!(first_summary.drawn, None);
        assert!(summary
            .to_string()
            .contains("crowded frame: drew the first 1000"));
        let image_part =
            |img: &RgbImage| image::imageops::crop_imm(img, 0, 0, 1242, 375).to_image();
        assert!(image_part(&all) == image_part(&first));
        // The cut is real: one more object changes the picture.
        let (fewer, _) = render(&input(MAX_DRAWN_OBJECTS - 1), &opts);
        assert!(image_part(&fewer) != image_part(&first));
    }

    /// A frame of 20,000 objects and 4,000 in a second set draws, counts
    /// them all and draws the first [`MAX_DRAWN_OBJECTS`] of each set (no
    /// timing asserted here: this frame took minutes before the spatial
    /// label index and the cap).
    #[test]
    fn a_frame_of_twenty_thousand_objects_draws() {
        let calib = parse_calib(b"P2: 700 0 600 0 0 700 180 0 0 0 1 0\n")
            .0
            .unwrap();
        let lines = random_cars(42, 20_000);
        // Every fifth object again in the second set, half of them with
        // the ground truth's 3D box.
        let second: Vec<String> = lines
            .iter()
            .step_by(5)
            .enumerate()
            .map(|(k, l)| {
                if k % 2 == 0 {
                    format!("{l} 0.5")
                } else {
                    format!("{} 0.25", l.replacen("Car", "Van", 1))
                }
            })
            .collect();
        let labels = parse_labels((lines.join("\n") + "\n").into_bytes(), ScoreField::Optional);
        let second = parse_labels(
            (second.join("\n") + "\n").into_bytes(),
            ScoreField::Optional,
        );
        let input = FrameInput {
            id: "crowded".into(),
            image: RgbImage::from_pixel(1242, 375, CANVAS),
            canvas: Some(ImageSizeSource::Default),
            labels,
            calib,
            second: Some(second),
            verdict: None,
        };
        let opts = ShowOptions {
            layers: vec![Layer::Annotated],
            bev: false,
            targets: TargetConfig::default(),
            sample: None,
            second_name: Some("second".into()),
        };
        let (img, summary) = render(&input, &opts);
        assert_eq!(summary.objects, 20_000);
        assert_eq!(summary.second, Some(4_000));
        assert_eq!(
            summary.drawn,
            Some((MAX_DRAWN_OBJECTS, Some(MAX_DRAWN_OBJECTS)))
        );
        assert_eq!(img.width(), 1242);
        assert!(img.height() > 375);
    }
}
