//! Text with the embedded DejaVu Sans ([`crate::plot::FONT_TTF`], no system
//! fonts), label boxes behind it, and the placement of labels beside the
//! boxes they name so that they do not cover each other.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;
use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, Glyph, GlyphId, Outline, OutlinedGlyph, PxScale, ScaleFont};
use image::RgbImage;

use super::raster::{blend_channel, fill_rect, Colour};
use crate::geometry::Rect;

fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(crate::plot::FONT_TTF).expect("the embedded font is a valid TTF")
    })
}

/// The extent of a line of text at a pixel size: `size` is the distance
/// from the font's ascent to its descent line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextExtent {
    /// Sum of the advances (with kerning).
    pub width: f64,
    /// From the top of the line to the baseline.
    pub ascent: f64,
    /// Ascent plus descent: the line's height.
    pub height: f64,
}

/// The extent of `text` at `size` pixels.
pub fn measure(text: &str, size: f32) -> TextExtent {
    let f = font().as_scaled(PxScale::from(size));
    let mut width = 0.0f32;
    let mut prev = None;
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            width += f.kern(p, id);
        }
        width += f.h_advance(id);
        prev = Some(id);
    }
    TextExtent {
        width: width as f64,
        ascent: f.ascent() as f64,
        height: (f.ascent() - f.descent()) as f64,
    }
}

/// Draws `text` with its line's top-left corner at `(x, top)`, blending
/// each pixel by the glyph's coverage. Returns the advance width.
pub fn draw_text(
    img: &mut RgbImage,
    x: f64,
    top: f64,
    text: &str,
    size: f32,
    colour: Colour,
) -> f64 {
    let f = font().as_scaled(PxScale::from(size));
    let baseline = top as f32 + f.ascent();
    let mut caret = x as f32;
    let mut prev = None;
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            caret += f.kern(p, id);
        }
        let glyph = id.with_scale_and_position(PxScale::from(size), point(caret, baseline));
        GLYPHS.with(|cache| {
            if let Some(g) = cache.borrow_mut().pixels(glyph) {
                blit(img, g.min, g.w, &g.coverage, colour);
            }
        });
        caret += f.h_advance(id);
        prev = Some(id);
    }
    caret as f64 - x
}

/// `put_blend` of each pixel of a glyph's coverage (`w` wide, its corner
/// at `min`) with `colour`, pixel by pixel as `ab_glyph` reports them.
fn blit(img: &mut RgbImage, min: (i64, i64), w: usize, coverage: &[f32], colour: Colour) {
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    let buf: &mut [u8] = img;
    for (gy, row) in coverage.chunks(w).enumerate() {
        let y = min.1 + gy as i64;
        if y < 0 || y >= ih {
            continue;
        }
        for (gx, &c) in row.iter().enumerate() {
            let x = min.0 + gx as i64;
            // A blend with opacity 0 leaves the pixel as it is, one with
            // opacity 1 (or more) gives `colour` exactly.
            if c <= 0.0 || x < 0 || x >= iw {
                continue;
            }
            let i = (y * iw + x) as usize * 3;
            let px = &mut buf[i..i + 3];
            if c >= 1.0 {
                px.copy_from_slice(&colour.0);
            } else {
                let a = c.clamp(0.0, 1.0);
                for (v, s) in px.iter_mut().zip(colour.0) {
                    *v = blend_channel(*v, s, a);
                }
            }
        }
    }
}

thread_local! {
    static GLYPHS: RefCell<GlyphCache> = RefCell::new(GlyphCache::default());
}

/// What `ab_glyph` draws for a glyph depends only on its outline, its
/// scale, where its position falls in its pixel box (`position -
/// px_bounds.min`, as `OutlinedGlyph::draw` computes it) and the box's
/// size: the coverage is kept by these, bit for bit, and reused for every
/// glyph with the same ones (labels repeat the same few glyphs at the
/// same subpixel offsets).
#[derive(Default)]
struct GlyphCache {
    outlines: HashMap<GlyphId, Option<Rc<Outline>>>,
    coverage: HashMap<[u32; 7], Rc<[f32]>>,
}

/// A glyph as drawn: its pixel box's corner and width, and the coverage of
/// the box's pixels row by row.
struct GlyphPixels {
    min: (i64, i64),
    w: usize,
    coverage: Rc<[f32]>,
}

impl GlyphCache {
    /// The pixels of a glyph (`None` for glyphs without an outline).
    fn pixels(&mut self, glyph: Glyph) -> Option<GlyphPixels> {
        let outline = self
            .outlines
            .entry(glyph.id)
            .or_insert_with(|| font().outline(glyph.id).map(Rc::new))
            .clone()?;
        let scale = font().as_scaled(glyph.scale).scale_factor();
        let b = outline.px_bounds(scale, glyph.position);
        let offset = glyph.position - b.min;
        let (w, h) = (b.width() as usize, b.height() as usize);
        let key = [
            glyph.id.0 as u32,
            scale.horizontal.to_bits(),
            scale.vertical.to_bits(),
            offset.x.to_bits(),
            offset.y.to_bits(),
            w as u32,
            h as u32,
        ];
        if self.coverage.len() >= 1 << 14 {
            self.coverage.clear();
        }
        let coverage = self
            .coverage
            .entry(key)
            .or_insert_with(|| {
                let mut c = vec![0.0f32; w * h];
                OutlinedGlyph::new(glyph, (*outline).clone(), scale).draw(|x, y, v| {
                    c[y as usize * w + x as usize] = v;
                });
                c.into()
            })
            .clone();
        Some(GlyphPixels {
            min: (b.min.x as i64, b.min.y as i64),
            w: w.max(1),
            coverage,
        })
    }
}

/// Pieces of one line of text in their own colours.
pub type Spans<'a> = [(&'a str, Colour)];

/// The width of a line made of `spans`.
pub fn spans_width(spans: &Spans, size: f32) -> f64 {
    spans.iter().map(|(t, _)| measure(t, size).width).sum()
}

/// The box a label of `spans` occupies with `pad` pixels around the text.
pub fn label_size(spans: &Spans, size: f32, pad: f64) -> (f64, f64) {
    (
        spans_width(spans, size).ceil() + 2.0 * pad,
        measure("Ag", size).height.ceil() + 2.0 * pad,
    )
}

/// Draws a label: a translucent `background` box (`bg_alpha`) of
/// [`label_size`] at `(x, y)` and the spans inside it.
#[allow(clippy::too_many_arguments)]
pub fn draw_label(
    img: &mut RgbImage,
    x: f64,
    y: f64,
    spans: &Spans,
    size: f32,
    pad: f64,
    background: Colour,
    bg_alpha: f32,
) -> Rect {
    let (w, h) = label_size(spans, size, pad);
    let r = Rect::new(x, y, x + w - 1.0, y + h - 1.0);
    fill_rect(img, r.x1, r.y1, r.x2, r.y2, background, bg_alpha);
    let mut caret = x + pad;
    for (t, c) in spans {
        caret += draw_text(img, caret, y + pad, t, size, *c);
    }
    r
}

/// The number of pixels two pixel rectangles (inclusive bounds) share.
pub fn overlap_area(a: &Rect, b: &Rect) -> f64 {
    let w = (a.x2.min(b.x2) - a.x1.max(b.x1) + 1.0).max(0.0);
    let h = (a.y2.min(b.y2) - a.y1.max(b.y1) + 1.0).max(0.0);
    w * h
}

/// The six places [`place_label`] tries, in order: each with whether it
/// fits in the image before it is clamped into it, and the clamped,
/// rounded rectangle. A label of integral `size` gets integral corners.
pub fn label_candidates(
    size: (f64, f64),
    anchor: &Rect,
    bounds: (f64, f64),
    below_first: bool,
    gap: f64,
) -> [(bool, Rect); 6] {
    let (w, h) = size;
    let above = anchor.y1 - gap - h;
    let below = anchor.y2 + gap + 1.0;
    let (first, second) = if below_first {
        (below, above)
    } else {
        (above, below)
    };
    let candidates = [
        (anchor.x1, first),
        (anchor.x1, second),
        (anchor.x2 - w + 1.0, first),
        (anchor.x2 - w + 1.0, second),
        (anchor.x2 + gap + 1.0, anchor.y1),
        (anchor.x1 - gap - w, anchor.y1),
    ];
    let max_x = (bounds.0 - w).max(0.0);
    let max_y = (bounds.1 - h).max(0.0);
    candidates.map(|(x, y)| {
        let fits = y >= 0.0 && y <= max_y;
        let (x, y) = (x.clamp(0.0, max_x).round(), y.clamp(0.0, max_y).round());
        (fits, Rect::new(x, y, x + w - 1.0, y + h - 1.0))
    })
}

/// The cost [`place_label`] gives a place: the pixels it shares with
/// `taken`, summed in `taken`'s order, plus 10^9 when it does not fit.
pub fn placement_cost(r: &Rect, fits: bool, taken: &[Rect]) -> f64 {
    taken.iter().map(|t| overlap_area(r, t)).sum::<f64>() + if fits { 0.0 } else { 1e9 }
}

/// Where a label of `size = (w, h)` goes for the box `anchor` in an image
/// of `bounds = (W, H)`: above the box's left edge, else below it, else
/// right-aligned above or below, else beside the box's top right or left;
/// the first place that fits in the image and overlaps none of `taken`
/// (labels and boxes to keep clear) wins, else the one that overlaps least.
/// `below_first` tries below before above. Labels keep `gap` pixels from
/// the box so its corners stay visible.
///
/// This scans all of `taken` for each place; for many labels
/// [`super::place::LabelPlacer`] makes the same choices through indexes.
pub fn place_label(
    size: (f64, f64),
    anchor: &Rect,
    bounds: (f64, f64),
    taken: &[Rect],
    below_first: bool,
    gap: f64,
) -> Rect {
    let mut best: Option<(f64, Rect)> = None;
    for (fits, r) in label_candidates(size, anchor, bounds, below_first, gap) {
        let cost = placement_cost(&r, fits, taken);
        if cost == 0.0 {
            return r;
        }
        match &best {
            Some((c, _)) if *c <= cost => {}
            _ => best = Some((cost, r)),
        }
    }
    best.expect("six candidates").1
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    #[test]
    fn text_width_grows_with_the_text_and_the_size() {
        let a = measure("Car", 14.0);
        let b = measure("Car 13.2 m", 14.0);
        assert!(a.width > 10.0 && b.width > a.width + 20.0, "{a:?} {b:?}");
        let big = measure("Car", 28.0);
        assert!((big.width - 2.0 * a.width).abs() < 1.0);
        assert!((a.height - 14.0).abs() < 0.5, "{a:?}");
        assert_eq!(measure("", 14.0).width, 0.0);
    }

    #[test]
    fn drawn_text_stays_inside_its_measured_line() {
        let mut img = RgbImage::new(120, 40);
        let white = Rgb([255, 255, 255]);
        let (x, top, size) = (10.0, 8.0, 16.0);
        let advance = draw_text(&mut img, x, top, "Hello 42", size, white);
        let e = measure("Hello 42", size);
        assert!((advance - e.width).abs() < 1e-3);
        let inked: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] > 0)
            .map(|(x, y, _)| (x, y))
            .collect();
        assert!(inked.len() > 80, "{} inked pixels", inked.len());
        // Some pixels are fully covered: the glyph stems.
        assert!(img.pixels().any(|p| *p == white));
        for &(px, py) in &inked {
            assert!(
                px as f64 >= x - 1.0 && (px as f64) <= x + e.width + 1.0,
                "x {px}"
            );
            assert!(
                py as f64 >= top - 1.0 && (py as f64) <= top + e.height + 1.0,
                "y {py}"
            );
        }
        // Capital H starts at the left: ink near x in the upper half.
        assert!(inked
            .iter()
            .any(|&(px, py)| px <= 13 && (py as f64) < top + e.ascent / 2.0 + 2.0));
    }

    /// `draw_text` as it was before the glyph cache: each glyph outlined
    /// and drawn by `ab_glyph`, each pixel blended.
    fn draw_text_uncached(
        img: &mut RgbImage,
        x: f64,
        top: f64,
        text: &str,
        size: f32,
        colour: Colour,
    ) {
        let f = font().as_scaled(PxScale::from(size));
        let baseline = top as f32 + f.ascent();
        let mut caret = x as f32;
        let mut prev = None;
        for ch in text.chars() {
            let id = f.glyph_id(ch);
            if let Some(p) = prev {
                caret += f.kern(p, id);
            }
            let glyph = id.with_scale_and_position(PxScale::from(size), point(caret, baseline));
            if let Some(outline) = font().outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, coverage| {
                    super::super::raster::put_blend(
                        img,
                        b.min.x as i64 + gx as i64,
                        b.min.y as i64 + gy as i64,
                        colour,
                        coverage,
                    );
                });
            }
            caret += f.h_advance(id);
            prev = Some(id);
        }
    }

    #[test]
    fn cached_glyphs_draw_exactly_what_ab_glyph_draws() {
        let background = RgbImage::from_fn(260, 60, |x, y| {
            Rgb([
                (x * 7 % 256) as u8,
                (y * 11 % 256) as u8,
                ((x + y) * 5 % 256) as u8,
            ])
        });
        let texts = [
            "#12 Car 13.2 m",
            " skip: truncated",
            "0.87",
            "Pedestrian 4.0 m",
            "AVWgy",
        ];
        for k in 0..120 {
            let x = -6.0 + k as f64 * 2.137;
            let top = -4.0 + (k % 13) as f64 * 3.71;
            let size = [14.0, 13.0, 12.0, 16.0, 14.0][k % 5];
            let colour = Rgb([255, (k * 40 % 256) as u8, 40]);
            // Twice at each place: the second draw comes from the cache.
            for _ in 0..2 {
                let mut got = background.clone();
                let mut want = background.clone();
                draw_text(&mut got, x, top, texts[k % 5], size, colour);
                draw_text_uncached(&mut want, x, top, texts[k % 5], size, colour);
                assert!(got == want, "text {k} at ({x}, {top})");
            }
        }
    }

    #[test]
    fn a_label_is_a_background_box_with_the_text_inside() {
        let mut img = RgbImage::from_pixel(100, 30, Rgb([200, 200, 200]));
        let spans = [("Car ", Rgb([255, 255, 255])), ("skip", Rgb([255, 150, 0]))];
        let r = draw_label(&mut img, 5.0, 4.0, &spans, 12.0, 2.0, Rgb([0, 0, 0]), 1.0);
        let (w, h) = label_size(&spans, 12.0, 2.0);
        assert_eq!(
            (r.x1, r.y1, r.x2, r.y2),
            (5.0, 4.0, 5.0 + w - 1.0, 4.0 + h - 1.0)
        );
        // Corners of the box are background; outside is untouched.
        assert_eq!(*img.get_pixel(5, 4), Rgb([0, 0, 0]));
        assert_eq!(*img.get_pixel(4, 4), Rgb([200, 200, 200]));
        // Both colours inked.
        assert!(img.pixels().any(|p| p.0[0] > 150 && p.0[2] > 150));
        assert!(img
            .pixels()
            .any(|p| p.0[0] > 150 && p.0[1] > 50 && p.0[2] < 30));
    }

    #[test]
    fn labels_go_above_then_below_and_avoid_each_other() {
        let bounds = (200.0, 100.0);
        let anchor = Rect::new(50.0, 40.0, 90.0, 70.0);
        let size = (30.0, 10.0);
        let a = place_label(size, &anchor, bounds, &[], false, 2.0);
        // Above: bottom edge gap pixels above the box's top.
        assert_eq!((a.x1, a.y1, a.y2), (50.0, 28.0, 37.0));
        // Taken: the next label goes below.
        let b = place_label(size, &anchor, bounds, &[a], false, 2.0);
        assert_eq!((b.x1, b.y1), (50.0, 73.0));
        // Both taken: beside the box, right of its top edge.
        let c = place_label(size, &anchor, bounds, &[a, b], false, 2.0);
        assert_eq!((c.x1, c.y1), (93.0, 40.0));
        // Everything taken: the least overlap, right-aligned above (it
        // shares 19 of a's 30 columns).
        let all = [a, b, c, Rect::new(0.0, 0.0, 49.0, 99.0)];
        let d = place_label(size, &anchor, bounds, &all, false, 2.0);
        assert_eq!((d.x1, d.y1), (61.0, 28.0));
        // below_first swaps the order.
        let d = place_label(size, &anchor, bounds, &[], true, 2.0);
        assert_eq!(d.y1, 73.0);
        // Other boxes in `taken` are kept clear too.
        let other = Rect::new(40.0, 20.0, 70.0, 38.0);
        let e = place_label(size, &anchor, bounds, &[other], false, 2.0);
        assert_eq!(e.y1, 73.0);
        // A box at the top edge: the label goes below, never off the image.
        let top = Rect::new(150.0, 0.0, 199.0, 20.0);
        let f = place_label((60.0, 10.0), &top, bounds, &[], false, 2.0);
        assert_eq!(f.y1, 23.0);
        assert!(f.x2 <= 199.0);
    }
}
