//! The bird's-eye-view panel (x right, z forward, metre grid).

use image::{Rgb, RgbImage};

use super::palette::*;
use crate::draw::bev::BevView;
use crate::draw::raster::{
    draw_line, fill_convex_polygon, fill_rect, stroke_line, stroke_polyline, Stroke,
};
use crate::draw::text::{draw_text, measure};

use super::marks::stroke;
use super::objects::{GtObject, SecondObject};
use crate::geometry::wireframe::footprint;
use crate::geometry::Camera;

/// The bird's-eye-view panel: grid, field of view, camera and the
/// footprints of both label sets.
pub(super) fn render_bev(
    gt: &[GtObject],
    second: &[SecondObject],
    cam: &Camera,
    image_w: u32,
) -> RgbImage {
    let gt_fp: Vec<(&GtObject, [[f64; 2]; 4])> = gt
        .iter()
        .filter(|o| o.has_box())
        .map(|o| (o, footprint(&o.label.box3d())))
        .collect();
    let second_fp: Vec<(&SecondObject, [[f64; 2]; 4])> = second
        .iter()
        .filter(|o| o.same_as.is_none() && o.label.box3d().has_volume())
        .map(|o| (o, footprint(&o.label.box3d())))
        .collect();
    let points: Vec<[f64; 2]> = gt_fp
        .iter()
        .flat_map(|(_, f)| f.iter().copied())
        .chain(second_fp.iter().flat_map(|(_, f)| f.iter().copied()))
        .collect();
    let view = BevView::fit(&points, BEV_SIZE);
    let mut img = RgbImage::from_pixel(BEV_SIZE, BEV_SIZE, BEV_BACKGROUND);
    draw_grid(&mut img, &view, cam, image_w);
    for (o, f) in &gt_fp {
        let poly: Vec<[f64; 2]> = f.iter().map(|p| view.to_px(p[0], p[1])).collect();
        let dashed = o.skipped().is_some();
        fill_convex_polygon(&mut img, &poly, WIREFRAME, if dashed { 0.12 } else { 0.3 });
        stroke_polyline(&mut img, &poly, true, &stroke(WIREFRAME, 2.0, dashed));
        stroke_line(&mut img, poly[0], poly[1], &stroke(FRONT, 3.0, dashed));
    }
    for (o, f) in &second_fp {
        let poly: Vec<[f64; 2]> = f.iter().map(|p| view.to_px(p[0], p[1])).collect();
        stroke_polyline(
            &mut img,
            &poly,
            true,
            &Stroke::solid(o.colour, SECOND_WIDTH),
        );
        stroke_line(&mut img, poly[0], poly[1], &Stroke::solid(o.colour, 3.0));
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

/// The grid with its labels (z along the left edge, x along the bottom),
/// the field of view through the image's left and right edges, and the
/// camera.
fn draw_grid(img: &mut RgbImage, view: &BevView, cam: &Camera, image_w: u32) {
    let s = BEV_SIZE as f64;
    let (xs, zs) = view.grid();
    for &x in &xs {
        let [px, _] = view.to_px(x, 0.0);
        let c = if x == 0.0 { Rgb([90, 90, 104]) } else { GRID };
        draw_line(img, [px, 0.0], [px, s], c, 1.0);
    }
    for &z in &zs {
        let [_, py] = view.to_px(0.0, z);
        let c = if z == 0.0 { Rgb([90, 90, 104]) } else { GRID };
        draw_line(img, [0.0, py], [s, py], c, 1.0);
    }
    // Field of view: the rays through the image's left and right edges.
    let far = view.range * 2.0;
    for u in [-0.5, image_w as f64 - 0.5] {
        let dir = (u - cam.cu()) / cam.fu();
        let o = view.to_px(0.0, 0.0);
        let e = view.to_px(dir * far, far);
        stroke_line(
            img,
            o,
            e,
            &Stroke::solid(Rgb([120, 120, 135]), 1.0).dashed_if(true, (6.0, 6.0)),
        );
    }
    let [cx, cy] = view.to_px(0.0, 0.0);
    fill_convex_polygon(
        img,
        &[[cx, cy - 9.0], [cx + 6.0, cy + 4.0], [cx - 6.0, cy + 4.0]],
        TEXT,
        1.0,
    );
    // Grid labels: z along the left edge, x along the bottom.
    for &z in zs.iter().filter(|z| **z > 0.0) {
        let [_, py] = view.to_px(0.0, z);
        draw_text(img, 4.0, py - 15.0, &format!("{z:.0} m"), 12.0, DIM_TEXT);
    }
    for &x in xs.iter().filter(|x| **x != 0.0) {
        let [px, _] = view.to_px(x, 0.0);
        let t = format!("{x:.0}");
        let w = measure(&t, 12.0).width;
        if px - w / 2.0 >= 2.0 && px + w / 2.0 <= s - 2.0 {
            draw_text(img, px - w / 2.0, s - 16.0, &t, 12.0, DIM_TEXT);
        }
    }
}
