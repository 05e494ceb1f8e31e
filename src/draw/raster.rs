//! Rasterising onto an [`RgbImage`]: thick and dashed line segments
//! (clipped first, so end points far outside the image cost nothing),
//! rectangle outlines, translucent fills, hatching, convex polygons, discs
//! and rings, and a heat overlay.
//!
//! Lines and discs are drawn opaque and without anti-aliasing: a pixel is
//! painted when its centre lies within half the line width of the segment.
//! That keeps every painted pixel exactly the stroke's colour (the
//! integration tests read colours back at known corners) and stays crisp on
//! a 1242x375 image.

use image::{Rgb, RgbImage};

pub type Colour = Rgb<u8>;

/// How a line is drawn: colour, width in pixels and an optional dash
/// pattern `(dash, gap)` in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    pub colour: Colour,
    pub width: f64,
    pub dash: Option<(f64, f64)>,
}

impl Stroke {
    pub fn solid(colour: Colour, width: f64) -> Self {
        Stroke {
            colour,
            width,
            dash: None,
        }
    }

    /// The same stroke dashed with `pattern` when `dashed`.
    pub fn dashed_if(self, dashed: bool, pattern: (f64, f64)) -> Self {
        Stroke {
            dash: dashed.then_some(pattern),
            ..self
        }
    }
}

/// `src` over `dst` with opacity `alpha` (clamped to [0, 1]), per channel
/// `round(dst (1 - alpha) + src alpha)`.
pub fn blend(dst: Colour, src: Colour, alpha: f32) -> Colour {
    let a = alpha.clamp(0.0, 1.0);
    Rgb(std::array::from_fn(|k| {
        blend_channel(dst.0[k], src.0[k], a)
    }))
}

/// One channel of [`blend`], `a` already clamped.
#[inline]
pub(super) fn blend_channel(dst: u8, src: u8, a: f32) -> u8 {
    round_half_away(dst as f32 * (1.0 - a) + src as f32 * a) as u8
}

/// `v.round()` (halves away from zero) without the libm call for the
/// values blends give: `as u8` of the two agrees for every `f32` (checked
/// over all 2^32 bit patterns; only the sign of a zero can differ).
#[inline]
fn round_half_away(v: f32) -> f32 {
    if (0.0..8_388_608.0).contains(&v) {
        // Below 2^23 the truncation is exact, and so is `v - t`.
        // (Added rather than branched on: the branch is unpredictable.)
        let t = v as i32 as f32;
        t + (v - t >= 0.5) as u8 as f32
    } else {
        v.round()
    }
}

/// Paints pixel `(x, y)` if it is inside the image.
pub fn put(img: &mut RgbImage, x: i64, y: i64, colour: Colour) {
    if x >= 0 && y >= 0 && (x as u64) < img.width() as u64 && (y as u64) < img.height() as u64 {
        img.put_pixel(x as u32, y as u32, colour);
    }
}

/// Blends `colour` into pixel `(x, y)` with opacity `alpha`, if inside.
pub fn put_blend(img: &mut RgbImage, x: i64, y: i64, colour: Colour, alpha: f32) {
    if x >= 0 && y >= 0 && (x as u64) < img.width() as u64 && (y as u64) < img.height() as u64 {
        let p = img.get_pixel_mut(x as u32, y as u32);
        *p = blend(*p, colour, alpha);
    }
}

/// The part of segment `a`-`b` inside the rectangle `[min, max]`
/// (Liang-Barsky), `None` when it misses it or is not finite.
pub fn clip_segment(
    a: [f64; 2],
    b: [f64; 2],
    min: [f64; 2],
    max: [f64; 2],
) -> Option<([f64; 2], [f64; 2])> {
    if !(a.iter().chain(&b).all(|v| v.is_finite())) {
        return None;
    }
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        // Inside means p t <= q for both sides of axis k.
        for (p, q) in [(-d[k], a[k] - min[k]), (d[k], max[k] - a[k])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
    }
    (t0 <= t1).then(|| {
        (
            [a[0] + t0 * d[0], a[1] + t0 * d[1]],
            [a[0] + t1 * d[0], a[1] + t1 * d[1]],
        )
    })
}

/// Distance from `p` to the segment `a`-`b`.
pub fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    segment_distance_squared(p, a, b).sqrt()
}

/// The square of [`segment_distance`], before its `sqrt`.
#[inline]
fn segment_distance_squared(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a[0] + t * d[0], a[1] + t * d[1]);
    (p[0] - qx).powi(2) + (p[1] - qy).powi(2)
}

/// The largest `x` with `x.sqrt() <= r`, for `r >= 0` finite.
fn sqrt_at_most(r: f64) -> f64 {
    // Positive finite doubles order as their bits.
    let up = |x: f64| f64::from_bits(x.to_bits() + 1);
    let down = |x: f64| f64::from_bits(x.to_bits() - 1);
    let mut x = r * r;
    while x > 0.0 && x.sqrt() > r {
        x = down(x);
    }
    while x.is_finite() && up(x).sqrt() <= r {
        x = up(x);
    }
    x
}

/// Paints every pixel whose centre lies within `width / 2` of the segment
/// (at least half a pixel, so thin lines stay connected).
pub fn draw_line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], colour: Colour, width: f64) {
    let r = (width / 2.0).max(0.5);
    let margin = r + 2.0;
    let max = [
        img.width() as f64 - 1.0 + margin,
        img.height() as f64 - 1.0 + margin,
    ];
    let Some((a, b)) = clip_segment(a, b, [-margin, -margin], max) else {
        return;
    };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    // Walk the major axis; at each step the pixels within r of the segment
    // lie within r / cos(45 deg) < 1.5 r of the segment's minor coordinate.
    let horizontal = dx.abs() >= dy.abs();
    let (a_major, b_major, d_major) = if horizontal {
        (a[0], b[0], dx)
    } else {
        (a[1], b[1], dy)
    };
    let lo = (a_major.min(b_major) - r).floor() as i64;
    let hi = (a_major.max(b_major) + r).ceil() as i64;
    let span = 1.5 * r + 1.0;
    // The pixels tested are the ones the walk always tested; the distance
    // test is skipped where its outcome is certain. A pixel `|m - c|` off
    // the line (`c` its minor coordinate at the step, unclamped) along the
    // minor axis is `|m - c| / k` from the line, `k = len / |d_major|`
    // (1 to sqrt 2), and exactly that far from the segment when the foot
    // of its perpendicular lies on the segment. The test rounds far less
    // than 1e-6 pixels (its coordinates are clipped near the image), so
    // pixels beyond `(r + 1e-6) k` fail it, and pixels within
    // `(r - 1e-6) k` whose foot is certainly on the segment pass it.
    let (a_minor, d_minor) = if horizontal { (a[1], dy) } else { (a[0], dx) };
    let len = (dx * dx + dy * dy).sqrt();
    let k = len / d_major.abs();
    let line = d_major != 0.0 && k.is_finite();
    let (outer, inner) = ((r + 1e-6) * k, (r - 1e-6) * k);
    // How far the foot's parameter can be from the step's.
    let foot = (outer + 1.0) * d_minor.abs() / (len * len);
    // `sqrt` is correctly rounded, so monotone: `d2.sqrt() <= r` holds
    // exactly for `d2 <= r2_max`, the largest such `d2`.
    let r2_max = sqrt_at_most(r);
    for s in lo..=hi {
        let t_line = if d_major != 0.0 {
            (s as f64 - a_major) / d_major
        } else {
            0.0
        };
        let t = t_line.clamp(0.0, 1.0);
        let c = a_minor + t * d_minor;
        let c_line = a_minor + t_line * d_minor;
        let sure = line && inner > 0.0 && t_line - foot > 1e-9 && t_line + foot < 1.0 - 1e-9;
        let (sure_lo, sure_hi) = if sure {
            (ceil_i64(c_line - inner), floor_i64(c_line + inner))
        } else {
            (1, 0)
        };
        for m in floor_i64(c - span)..=ceil_i64(c + span) {
            let (x, y) = if horizontal { (s, m) } else { (m, s) };
            let inside = if m >= sure_lo && m <= sure_hi {
                true
            } else if line && (m as f64 - c_line).abs() > outer {
                false
            } else {
                segment_distance_squared([x as f64, y as f64], a, b) <= r2_max
            };
            if inside {
                put(img, x, y, colour);
            }
        }
    }
}

/// `v.floor() as i64` without the libm call.
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// `v.ceil() as i64` without the libm call.
#[inline]
fn ceil_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) < v {
        t.saturating_add(1)
    } else {
        t
    }
}

/// The dashes of segment `a`-`b`: pieces of length `dash` every
/// `dash + gap`, starting with a dash at `a` (so corners of dashed
/// outlines are always drawn).
pub fn dash_segments(a: [f64; 2], b: [f64; 2], dash: f64, gap: f64) -> Vec<([f64; 2], [f64; 2])> {
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    // NaN lengths and patterns fall back to the whole segment too.
    let usable = len > 0.0 && dash > 0.0 && gap >= 0.0;
    if !usable {
        return vec![(a, b)];
    }
    let at = |s: f64| {
        let t = s / len;
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    };
    let mut out = Vec::new();
    let mut s = 0.0;
    while s < len {
        out.push((at(s), at((s + dash).min(len))));
        s += dash + gap;
    }
    out
}

/// A segment with a [`Stroke`]: solid, or dashed from `a` on.
pub fn stroke_line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], stroke: &Stroke) {
    match stroke.dash {
        None => draw_line(img, a, b, stroke.colour, stroke.width),
        Some((dash, gap)) => {
            // Clip before dashing: an edge projected from near the camera
            // plane can be millions of pixels long.
            let m = stroke.width + dash + gap;
            let max = [img.width() as f64 + m, img.height() as f64 + m];
            let starts_inside = a[0] >= -m && a[1] >= -m && a[0] <= max[0] && a[1] <= max[1];
            let (a, b) = if starts_inside {
                (a, b)
            } else {
                match clip_segment(a, b, [-m, -m], max) {
                    Some(s) => s,
                    None => return,
                }
            };
            for (p, q) in dash_segments(a, b, dash, gap) {
                draw_line(img, p, q, stroke.colour, stroke.width);
            }
        }
    }
}

/// A polyline through `points`, closed back to the first when `closed`.
pub fn stroke_polyline(img: &mut RgbImage, points: &[[f64; 2]], closed: bool, stroke: &Stroke) {
    if points.len() == 1 {
        stroke_line(img, points[0], points[0], stroke);
    }
    for w in points.windows(2) {
        stroke_line(img, w[0], w[1], stroke);
    }
    if closed && points.len() > 2 {
        stroke_line(img, points[points.len() - 1], points[0], stroke);
    }
}

/// The outline of the rectangle with corners `(x1, y1)` and `(x2, y2)`.
pub fn stroke_rect(img: &mut RgbImage, x1: f64, y1: f64, x2: f64, y2: f64, stroke: &Stroke) {
    stroke_polyline(img, &[[x1, y1], [x2, y1], [x2, y2], [x1, y2]], true, stroke);
}

/// Pixel index range `ceil(lo)..=floor(hi)` clamped to `0..n`: the pixels
/// whose centres lie in `[lo, hi]`.
fn centre_range(lo: f64, hi: f64, n: u32) -> std::ops::RangeInclusive<i64> {
    let a = lo.ceil().max(0.0);
    let b = hi.floor().min(n as f64 - 1.0);
    if a.is_nan() || b.is_nan() || a > b {
        #[allow(clippy::reversed_empty_ranges)]
        return 1..=0;
    }
    a as i64..=b as i64
}

/// Blends `colour` with opacity `alpha` into every pixel whose centre lies
/// in `[x1, x2] x [y1, y2]`.
pub fn fill_rect(
    img: &mut RgbImage,
    x1: f64,
    y1: f64,
    x2: f64,
    y2: f64,
    colour: Colour,
    alpha: f32,
) {
    let (w, h) = img.dimensions();
    let (xs, ys) = (centre_range(x1, x2, w), centre_range(y1, y2, h));
    if xs.is_empty() || ys.is_empty() {
        return;
    }
    // Each channel's result depends only on the pixel's value there: a
    // table of the 256 blends is the same as blending pixel by pixel.
    let a = alpha.clamp(0.0, 1.0);
    let table: [[u8; 256]; 3] =
        std::array::from_fn(|k| std::array::from_fn(|d| blend_channel(d as u8, colour.0[k], a)));
    let (x0, x1) = (*xs.start() as usize, *xs.end() as usize);
    let stride = w as usize * 3;
    let buf: &mut [u8] = img;
    for y in ys {
        let row = &mut buf[y as usize * stride..][x0 * 3..(x1 + 1) * 3];
        for px in row.chunks_exact_mut(3) {
            for (v, t) in px.iter_mut().zip(&table) {
                *v = t[*v as usize];
            }
        }
    }
}

/// Diagonal hatching inside `[x1, x2] x [y1, y2]`: pixels on the lines
/// `x + y = k * spacing`, two pixels thick, blended with `alpha`.
#[allow(clippy::too_many_arguments)]
pub fn hatch_rect(
    img: &mut RgbImage,
    x1: f64,
    y1: f64,
    x2: f64,
    y2: f64,
    spacing: i64,
    colour: Colour,
    alpha: f32,
) {
    let (w, h) = img.dimensions();
    let spacing = spacing.max(2);
    for y in centre_range(y1, y2, h) {
        for x in centre_range(x1, x2, w) {
            if (x + y).rem_euclid(spacing) < 2 {
                put_blend(img, x, y, colour, alpha);
            }
        }
    }
}

/// Whether `p` lies inside or on the convex polygon `poly` (either
/// orientation).
pub fn in_convex_polygon(p: [f64; 2], poly: &[[f64; 2]]) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let (mut pos, mut neg) = (false, false);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        pos |= cross > 1e-12;
        neg |= cross < -1e-12;
        if pos && neg {
            return false;
        }
    }
    true
}

/// Blends `colour` into every pixel whose centre lies in the convex polygon.
pub fn fill_convex_polygon(img: &mut RgbImage, poly: &[[f64; 2]], colour: Colour, alpha: f32) {
    let Some(first) = poly.first() else { return };
    let (mut x1, mut y1, mut x2, mut y2) = (first[0], first[1], first[0], first[1]);
    for p in poly {
        x1 = x1.min(p[0]);
        y1 = y1.min(p[1]);
        x2 = x2.max(p[0]);
        y2 = y2.max(p[1]);
    }
    let (w, h) = img.dimensions();
    for y in centre_range(y1, y2, h) {
        for x in centre_range(x1, x2, w) {
            if in_convex_polygon([x as f64, y as f64], poly) {
                put_blend(img, x, y, colour, alpha);
            }
        }
    }
}

/// Paints the pixels whose centres lie at a distance in `[r_in, r_out]`
/// from `(cx, cy)`: a disc when `r_in` is 0, a ring otherwise.
pub fn draw_ring(img: &mut RgbImage, cx: f64, cy: f64, r_in: f64, r_out: f64, colour: Colour) {
    let (w, h) = img.dimensions();
    for y in centre_range(cy - r_out, cy + r_out, h) {
        for x in centre_range(cx - r_out, cx + r_out, w) {
            let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
            if d >= r_in && d <= r_out {
                put(img, x, y, colour);
            }
        }
    }
}

/// A filled disc of radius `r`.
pub fn fill_disc(img: &mut RgbImage, cx: f64, cy: f64, r: f64, colour: Colour) {
    draw_ring(img, cx, cy, 0.0, r, colour);
}

/// Opacity of the heat overlay at value 1; a value `v` is drawn with
/// opacity `HEAT_ALPHA * sqrt(v)`, so the Gaussians' tails stay visible.
pub const HEAT_ALPHA: f32 = 0.85;

/// Colour of heat value `v` in [0, 1]: red at 0 to yellow at 1.
pub fn heat_colour(v: f32) -> Colour {
    let v = v.clamp(0.0, 1.0);
    Rgb([255, (255.0 * v).round() as u8, 0])
}

/// Blends the heat value `value_at(x, y)` of every pixel over the image:
/// colour [`heat_colour`], opacity [`HEAT_ALPHA`] times the value's square
/// root.
pub fn overlay_heat(img: &mut RgbImage, value_at: impl Fn(u32, u32) -> f32) {
    let (w, h) = img.dimensions();
    for y in 0..h {
        for x in 0..w {
            let v = value_at(x, y);
            if v > 0.0 {
                let p = img.get_pixel_mut(x, y);
                *p = blend(*p, heat_colour(v), HEAT_ALPHA * v.min(1.0).sqrt());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLACK: Colour = Rgb([0, 0, 0]);
    const RED: Colour = Rgb([255, 0, 0]);

    fn canvas(w: u32, h: u32) -> RgbImage {
        RgbImage::from_pixel(w, h, BLACK)
    }

    fn painted(img: &RgbImage, c: Colour) -> Vec<(u32, u32)> {
        img.enumerate_pixels()
            .filter(|(_, _, p)| **p == c)
            .map(|(x, y, _)| (x, y))
            .collect()
    }

    #[test]
    fn blend_is_a_rounded_weighted_mean() {
        assert_eq!(
            blend(Rgb([0, 100, 255]), Rgb([255, 0, 0]), 0.0),
            Rgb([0, 100, 255])
        );
        assert_eq!(
            blend(Rgb([0, 100, 255]), Rgb([255, 0, 0]), 1.0),
            Rgb([255, 0, 0])
        );
        // 100 * 0.75 + 200 * 0.25 = 125; 0 * 0.75 + 255 * 0.25 = 63.75 -> 64.
        assert_eq!(
            blend(Rgb([100, 0, 10]), Rgb([200, 255, 10]), 0.25),
            Rgb([125, 64, 10])
        );
        // Out-of-range opacities are clamped.
        assert_eq!(blend(BLACK, RED, 7.0), RED);
    }

    #[test]
    fn clip_segment_by_hand() {
        let (min, max) = ([0.0, 0.0], [10.0, 10.0]);
        // Inside: unchanged.
        assert_eq!(
            clip_segment([1.0, 1.0], [9.0, 2.0], min, max),
            Some(([1.0, 1.0], [9.0, 2.0]))
        );
        // Crossing both vertical sides of the square along y = 5.
        assert_eq!(
            clip_segment([-10.0, 5.0], [20.0, 5.0], min, max),
            Some(([0.0, 5.0], [10.0, 5.0]))
        );
        // The diagonal from (-5, -5) to (15, 15) is cut to the square's
        // diagonal.
        let (a, b) = clip_segment([-5.0, -5.0], [15.0, 15.0], min, max).unwrap();
        assert!((a[0]).abs() < 1e-12 && (a[1]).abs() < 1e-12);
        assert!((b[0] - 10.0).abs() < 1e-12 && (b[1] - 10.0).abs() < 1e-12);
        // Entirely outside, and passing beside a corner.
        assert_eq!(clip_segment([11.0, 0.0], [20.0, 10.0], min, max), None);
        assert_eq!(clip_segment([8.5, 12.0], [12.0, 8.5], min, max), None);
        // Not finite.
        assert_eq!(clip_segment([f64::NAN, 0.0], [1.0, 1.0], min, max), None);
        // Huge coordinates from a point near the camera plane.
        let (a, _) = clip_segment([5.0, 5.0], [5.0e9, 5.0], min, max).unwrap();
        assert_eq!(a, [5.0, 5.0]);
    }

    #[test]
    fn the_squared_bound_is_the_sqrt_test() {
        for r in [0.5, 0.75, 1.0, 1.125, 1.5, 2.0, 0.1, 0.3, 1.7] {
            let x = sqrt_at_most(r);
            assert!(x.sqrt() <= r, "{r}");
            assert!(f64::from_bits(x.to_bits() + 1).sqrt() > r, "{r}");
        }
        // Exactly the pixels the distance test accepts.
        for k in 0..2000 {
            let v = 0.9 + k as f64 * 1e-4;
            assert_eq!(v.sqrt() <= 1.0, v <= sqrt_at_most(1.0), "{v}");
        }
    }

    #[test]
    fn fast_floor_and_ceil() {
        for v in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999,
            -2.999,
            1e15 + 0.5,
            -7.25,
            1e300,
            -1e300,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            4503599627370495.5,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
            assert_eq!(ceil_i64(v), v.ceil() as i64, "{v}");
        }
    }

    /// The lines drawn with the shortcuts cover the pixels the distance
    /// test alone does, for many widths, slopes and lengths.
    #[test]
    fn lines_paint_the_pixels_the_distance_test_accepts() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..300 {
            let (w, h) = (90u32, 60u32);
            let a = [next() * 120.0 - 15.0, next() * 80.0 - 10.0];
            let b = if case % 10 == 0 {
                // Axis-aligned and degenerate ones too.
                [a[0] + (case % 3) as f64 * 17.0, a[1]]
            } else {
                [next() * 120.0 - 15.0, next() * 80.0 - 10.0]
            };
            let width = [1.0, 1.5, 2.0, 3.0, 0.5, 2.5][case % 6];
            let mut img = canvas(w, h);
            draw_line(&mut img, a, b, RED, width);
            let r = (width / 2.0).max(0.5);
            for y in 0..h {
                for x in 0..w {
                    let want = segment_distance([x as f64, y as f64], a, b) <= r;
                    assert_eq!(*img.get_pixel(x, y) == RED, want, "case {case} ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn the_fast_rounding_is_f32_round() {
        // Every value a blend can give around each half, and some more;
        // `as u8` of both agrees for all 2^32 patterns (checked once).
        for k in 0..=256u32 {
            let half = k as f32 + 0.5;
            let mut v = half;
            for _ in 0..64 {
                v = f32::from_bits(v.to_bits() - 1);
            }
            for _ in 0..128 {
                assert_eq!(round_half_away(v) as u8, v.round() as u8, "{v}");
                assert_eq!(round_half_away(v), v.round(), "{v}");
                v = f32::from_bits(v.to_bits() + 1);
            }
        }
        for v in [-1.5f32, -0.2, f32::NAN, 1e9, 8_388_607.5, f32::INFINITY] {
            assert_eq!(round_half_away(v) as u8, v.round() as u8, "{v}");
        }
    }

    #[test]
    fn a_fill_is_the_same_as_blending_each_pixel() {
        let mut img = RgbImage::from_fn(40, 30, |x, y| {
            Rgb([(x * 6) as u8, (y * 8) as u8, (x * y) as u8])
        });
        let mut want = img.clone();
        for alpha in [0.0, 0.35, 0.7, 1.0, 1.5] {
            fill_rect(&mut img, 3.4, -2.0, 37.5, 20.2, Rgb([200, 10, 99]), alpha);
            for y in 0..=20 {
                for x in 4..=37 {
                    let p = want.get_pixel_mut(x, y);
                    *p = blend(*p, Rgb([200, 10, 99]), alpha);
                }
            }
            assert_eq!(img, want, "{alpha}");
        }
    }

    #[test]
    fn segment_distance_by_hand() {
        let (a, b) = ([0.0, 0.0], [10.0, 0.0]);
        assert_eq!(segment_distance([5.0, 3.0], a, b), 3.0);
        // Beyond an end the distance is to the end point: 3-4-5.
        assert_eq!(segment_distance([13.0, 4.0], a, b), 5.0);
        assert_eq!(segment_distance([1.0, 1.0], a, a), 2f64.sqrt());
    }

    #[test]
    fn a_horizontal_line_of_width_two_covers_pixel_centres_within_one() {
        let mut img = canvas(20, 10);
        draw_line(&mut img, [2.0, 4.5], [12.0, 4.5], RED, 2.0);
        // Rows 4 and 5 (centres 0.5 from the line), columns 2..=12 plus the
        // round caps reaching one pixel further at the line's height.
        let p = painted(&img, RED);
        for x in 2..=12 {
            assert!(p.contains(&(x, 4)) && p.contains(&(x, 5)), "column {x}");
        }
        assert!(!p.iter().any(|&(_, y)| y == 3 || y == 6), "{p:?}");
        assert!(!p.iter().any(|&(x, _)| x == 0 || x >= 14), "{p:?}");
        // Every painted pixel is within one pixel of the segment.
        for &(x, y) in &p {
            assert!(segment_distance([x as f64, y as f64], [2.0, 4.5], [12.0, 4.5]) <= 1.0);
        }
    }

    #[test]
    fn a_thin_diagonal_line_is_connected_and_hits_its_end_pixels() {
        let mut img = canvas(40, 40);
        let (a, b) = ([3.2, 5.7], [31.6, 22.1]);
        draw_line(&mut img, a, b, RED, 1.0);
        let p = painted(&img, RED);
        assert!(p.contains(&(3, 6)) && p.contains(&(32, 22)), "{p:?}");
        // One painted pixel in every column of the major axis.
        for x in 4..=31 {
            assert!(p.iter().any(|&(px, _)| px == x), "gap at column {x}");
        }
        for &(x, y) in &p {
            assert!(segment_distance([x as f64, y as f64], a, b) <= 0.5);
        }
    }

    #[test]
    fn lines_far_outside_the_image_are_clipped_not_walked() {
        let mut img = canvas(30, 20);
        // From inside to a point a billion pixels away, and one wholly
        // outside: both return at once.
        draw_line(&mut img, [10.0, 10.0], [1.0e9, 10.0], RED, 3.0);
        draw_line(&mut img, [-1.0e9, -5.0e8], [-1.0e9, 5.0e8], RED, 3.0);
        let p = painted(&img, RED);
        assert!(p.contains(&(29, 10)) && p.contains(&(10, 11)));
        assert!(!p.iter().any(|&(x, _)| x < 9));
    }

    #[test]
    fn dashes_start_at_the_first_point_and_leave_gaps() {
        let d = dash_segments([0.0, 0.0], [20.0, 0.0], 6.0, 4.0);
        assert_eq!(
            d,
            vec![([0.0, 0.0], [6.0, 0.0]), ([10.0, 0.0], [16.0, 0.0]),]
        );
        // The last dash is cut at the end point.
        let d = dash_segments([0.0, 0.0], [0.0, 13.0], 6.0, 4.0);
        assert_eq!(d.last().unwrap().1, [0.0, 13.0]);
        // Degenerate input: the segment itself.
        assert_eq!(dash_segments([1.0, 1.0], [1.0, 1.0], 6.0, 4.0).len(), 1);

        let mut img = canvas(40, 5);
        let s = Stroke::solid(RED, 1.0).dashed_if(true, (6.0, 4.0));
        stroke_line(&mut img, [0.0, 2.0], [39.0, 2.0], &s);
        let row: Vec<bool> = (0..40).map(|x| *img.get_pixel(x, 2) == RED).collect();
        assert!(row[0] && row[6] && !row[7] && !row[9] && row[10] && row[16] && !row[17]);
        let on = row.iter().filter(|b| **b).count();
        assert!((20..=30).contains(&on), "{on} of 40 painted");
    }

    #[test]
    fn rectangle_outline_corners_land_on_rounded_pixels() {
        let mut img = canvas(50, 40);
        let (x1, y1, x2, y2) = (5.4, 7.6, 30.2, 25.5);
        stroke_rect(&mut img, x1, y1, x2, y2, &Stroke::solid(RED, 2.0));
        for (x, y) in [(x1, y1), (x2, y1), (x2, y2), (x1, y2)] {
            let (px, py) = (f64::round(x) as u32, f64::round(y) as u32);
            assert_eq!(*img.get_pixel(px, py), RED, "corner ({x}, {y})");
        }
        // The inside stays untouched.
        assert_eq!(*img.get_pixel(18, 16), BLACK);
        // Dashed outlines still have their corners.
        let mut img = canvas(50, 40);
        let s = Stroke::solid(RED, 2.0).dashed_if(true, (8.0, 5.0));
        stroke_rect(&mut img, x1, y1, x2, y2, &s);
        for (x, y) in [(x1, y1), (x2, y1), (x2, y2), (x1, y2)] {
            assert_eq!(*img.get_pixel(x.round() as u32, y.round() as u32), RED);
        }
    }

    #[test]
    fn fills_cover_pixel_centres_inside() {
        let mut img = canvas(10, 10);
        fill_rect(&mut img, 1.5, 2.0, 4.0, 3.2, Rgb([200, 100, 0]), 0.5);
        let p = painted(&img, Rgb([100, 50, 0]));
        assert_eq!(p, vec![(2, 2), (3, 2), (4, 2), (2, 3), (3, 3), (4, 3)]);
        // Entirely outside: nothing, no panic.
        fill_rect(&mut img, 20.0, 20.0, 30.0, 30.0, RED, 1.0);
        fill_rect(&mut img, -5.0, -5.0, -1.0, -1.0, RED, 1.0);
        assert!(painted(&img, RED).is_empty());

        let mut img = canvas(12, 12);
        hatch_rect(&mut img, 0.0, 0.0, 11.0, 11.0, 6, RED, 1.0);
        for (x, y) in painted(&img, RED) {
            assert!((x + y) % 6 < 2);
        }
        assert_eq!(*img.get_pixel(3, 3), RED);
        assert_eq!(*img.get_pixel(3, 5), BLACK);
    }

    #[test]
    fn convex_polygons_either_orientation() {
        let square = [[1.0, 1.0], [5.0, 1.0], [5.0, 5.0], [1.0, 5.0]];
        let mut reversed = square;
        reversed.reverse();
        for poly in [square, reversed] {
            assert!(in_convex_polygon([3.0, 3.0], &poly));
            assert!(in_convex_polygon([1.0, 3.0], &poly));
            assert!(!in_convex_polygon([0.0, 3.0], &poly));
        }
        // A diamond: its pixel centres satisfy |x - 5| + |y - 5| <= 3.
        let mut img = canvas(11, 11);
        let diamond = [[5.0, 2.0], [8.0, 5.0], [5.0, 8.0], [2.0, 5.0]];
        fill_convex_polygon(&mut img, &diamond, RED, 1.0);
        for (x, y, p) in img.enumerate_pixels() {
            let inside = (x as i64 - 5).abs() + (y as i64 - 5).abs() <= 3;
            assert_eq!(*p == RED, inside, "({x}, {y})");
        }
    }

    #[test]
    fn discs_and_rings() {
        let mut img = canvas(21, 21);
        fill_disc(&mut img, 10.0, 10.0, 3.0, RED);
        // Pixel centres within 3: 29 of them (x^2 + y^2 <= 9).
        assert_eq!(painted(&img, RED).len(), 29);
        let mut img = canvas(21, 21);
        draw_ring(&mut img, 10.0, 10.0, 2.5, 4.0, RED);
        assert_eq!(*img.get_pixel(10, 10), BLACK);
        assert_eq!(*img.get_pixel(14, 10), RED);
        assert_eq!(*img.get_pixel(12, 10), BLACK);
    }

    #[test]
    fn heat_overlay_scales_opacity_with_the_value() {
        assert_eq!(heat_colour(0.0), Rgb([255, 0, 0]));
        assert_eq!(heat_colour(1.0), Rgb([255, 255, 0]));
        let mut img = RgbImage::from_pixel(3, 1, Rgb([0, 0, 200]));
        overlay_heat(&mut img, |x, _| [0.0, 0.5, 1.0][x as usize]);
        assert_eq!(*img.get_pixel(0, 0), Rgb([0, 0, 200]));
        assert_eq!(
            *img.get_pixel(1, 0),
            blend(
                Rgb([0, 0, 200]),
                heat_colour(0.5),
                HEAT_ALPHA * 0.5f32.sqrt()
            )
        );
        assert_eq!(
            *img.get_pixel(2, 0),
            blend(Rgb([0, 0, 200]), Rgb([255, 255, 0]), HEAT_ALPHA)
        );
    }
}
