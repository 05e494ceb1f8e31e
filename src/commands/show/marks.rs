//! Marks shared by the frame, its legend and the bird's-eye view: the
//! (dashed) stroke of a box and the centre marker.

use image::RgbImage;

use super::palette::*;
use crate::draw::raster::{draw_ring, fill_disc, Colour, Stroke};

pub(super) fn stroke(colour: Colour, width: f64, dashed: bool) -> Stroke {
    Stroke::solid(colour, width).dashed_if(dashed, DASH)
}

/// The centre marker: a white dot with a black outline for an object with
/// a target, a ring for a skipped one.
pub(super) fn draw_center(img: &mut RgbImage, c: (f64, f64), colour: Colour, hollow: bool) {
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
