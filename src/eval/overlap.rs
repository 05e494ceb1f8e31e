//! The three overlaps the KITTI devkit evaluates: 2D boxes in the image,
//! rotated footprints in the bird's-eye view (the x-z plane) and 3D boxes.
//!
//! Each comes normalised two ways, as in the devkit: by the union (the
//! IoU used to match detections to objects) or by the detection's own size
//! (used to decide whether a detection lies inside a DontCare region).
//!
//! The 3D overlap is the devkit's: the footprint intersection times the
//! overlap of the vertical extents `[y - h, y]`, divided by
//! `h w l` of both boxes minus that intersection.

use crate::geometry::iou::iou_2d;
use crate::geometry::{box_corners, Box3d, Rect};

/// What an intersection is divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalise {
    /// Intersection over union.
    Union,
    /// Intersection over the detection's own area or volume.
    Detection,
}

/// Overlap of two image boxes. Boxes that only touch (or are empty) give 0.
pub fn image_overlap(det: &Rect, other: &Rect, normalise: Normalise) -> f64 {
    match normalise {
        // For a positive intersection both boxes have positive extents, so
        // the clamped areas of iou_2d are the devkit's plain products.
        Normalise::Union => iou_2d(det, other),
        Normalise::Detection => {
            let iw = det.x2.min(other.x2) - det.x1.max(other.x1);
            let ih = det.y2.min(other.y2) - det.y1.max(other.y1);
            if iw <= 0.0 || ih <= 0.0 {
                return 0.0;
            }
            iw * ih / ((det.x2 - det.x1) * (det.y2 - det.y1))
        }
    }
}

/// A 3D box prepared for overlap tests: its footprint in the x-z plane,
/// a bounding circle for a quick rejection, and its vertical extent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    /// Bottom-face corners as `[x, z]`, in [`box_corners`] order.
    pub footprint: [[f64; 2]; 4],
    pub centre: [f64; 2],
    /// Half the footprint's diagonal.
    pub radius: f64,
    /// `l * w`, the footprint area as the devkit computes it.
    pub area: f64,
    /// Bottom (`y`, the larger value: y points down) and top (`y - h`).
    pub y_bottom: f64,
    pub y_top: f64,
    /// `h * w * l`.
    pub volume: f64,
}

impl Solid {
    pub fn new(b: &Box3d) -> Solid {
        let c = box_corners(b);
        Solid {
            footprint: std::array::from_fn(|i| [c[i].x, c[i].z]),
            centre: [b.x, b.z],
            radius: 0.5 * b.l.hypot(b.w),
            area: b.l * b.w,
            y_bottom: b.y,
            y_top: b.y - b.h,
            volume: b.h * b.w * b.l,
        }
    }
}

/// Most vertices two convex quadrilaterals' intersection can have, with
/// room for the one extra vertex each clipping step may add.
const MAX_VERTICES: usize = 12;

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Signed area by the shoelace formula (positive when counter-clockwise in
/// a right-handed x-y frame).
pub fn signed_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum::<f64>()
        / 2.0
}

/// Area of the intersection of two convex quadrilaterals, by clipping the
/// first against each edge of the second (Sutherland-Hodgman). Either
/// winding order is accepted; degenerate quads give 0.
pub fn convex_quad_intersection(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    let orientation = signed_area(b).signum();
    if orientation == 0.0 || signed_area(a) == 0.0 {
        return 0.0;
    }
    let mut poly = [[0.0f64; 2]; MAX_VERTICES];
    let mut next = [[0.0f64; 2]; MAX_VERTICES];
    poly[..4].copy_from_slice(a);
    let mut n = 4;
    for e in 0..4 {
        let (p, q) = (b[e], b[(e + 1) % 4]);
        let side = |r: [f64; 2]| orientation * cross(p, q, r);
        let mut m = 0;
        for i in 0..n {
            let cur = poly[i];
            let prev = poly[(i + n - 1) % n];
            let (dc, dp) = (side(cur), side(prev));
            if (dc >= 0.0) != (dp >= 0.0) {
                let t = dp / (dp - dc);
                next[m] = [
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ];
                m += 1;
            }
            if dc >= 0.0 {
                next[m] = cur;
                m += 1;
            }
        }
        if m < 3 {
            return 0.0;
        }
        std::mem::swap(&mut poly, &mut next);
        n = m;
    }
    signed_area(&poly[..n]).abs()
}

/// Footprint intersection area, 0 without computing it when the bounding
/// circles are apart.
pub fn footprint_intersection(a: &Solid, b: &Solid) -> f64 {
    let (dx, dz) = (a.centre[0] - b.centre[0], a.centre[1] - b.centre[1]);
    let reach = a.radius + b.radius;
    if dx * dx + dz * dz >= reach * reach {
        return 0.0;
    }
    convex_quad_intersection(&a.footprint, &b.footprint)
}

/// Bird's-eye-view overlap given the footprint intersection `inter`.
pub fn bev_overlap_from(inter: f64, det: &Solid, other: &Solid, normalise: Normalise) -> f64 {
    if inter <= 0.0 {
        return 0.0;
    }
    match normalise {
        Normalise::Union => inter / (det.area + other.area - inter),
        Normalise::Detection => inter / det.area,
    }
}

/// 3D overlap given the footprint intersection `inter`.
pub fn box3d_overlap_from(inter: f64, det: &Solid, other: &Solid, normalise: Normalise) -> f64 {
    if inter <= 0.0 {
        return 0.0;
    }
    let dy = det.y_bottom.min(other.y_bottom) - det.y_top.max(other.y_top);
    let inter_vol = inter * dy.max(0.0);
    if inter_vol <= 0.0 {
        return 0.0;
    }
    match normalise {
        Normalise::Union => inter_vol / (det.volume + other.volume - inter_vol),
        Normalise::Detection => inter_vol / det.volume,
    }
}

/// Bird's-eye-view overlap of two 3D boxes.
pub fn bev_overlap(det: &Solid, other: &Solid, normalise: Normalise) -> f64 {
    bev_overlap_from(footprint_intersection(det, other), det, other, normalise)
}

/// 3D overlap of two 3D boxes.
pub fn box3d_overlap(det: &Solid, other: &Solid, normalise: Normalise) -> f64 {
    box3d_overlap_from(footprint_intersection(det, other), det, other, normalise)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn car(x: f64, y: f64, z: f64, ry: f64) -> Box3d {
        Box3d {
            h: 1.5,
            w: 1.6,
            l: 3.9,
            x,
            y,
            z,
            ry,
        }
    }

    fn square(x: f64, z: f64, side: f64, ry: f64) -> Solid {
        Solid::new(&Box3d {
            h: 2.0,
            w: side,
            l: side,
            x,
            y: 1.0,
            z,
            ry,
        })
    }

    const EPS: f64 = 1e-12;

    #[test]
    fn identical_boxes_overlap_fully_in_every_metric() {
        let r = Rect::new(100.0, 150.0, 300.0, 260.0);
        assert_eq!(image_overlap(&r, &r, Normalise::Union), 1.0);
        assert_eq!(image_overlap(&r, &r, Normalise::Detection), 1.0);
        for ry in [0.0, 0.3, -1.2, FRAC_PI_2, PI, -2.9] {
            let s = Solid::new(&car(2.0, 1.7, 25.0, ry));
            for n in [Normalise::Union, Normalise::Detection] {
                assert!((bev_overlap(&s, &s, n) - 1.0).abs() < EPS, "ry {ry}");
                assert!((box3d_overlap(&s, &s, n) - 1.0).abs() < EPS, "ry {ry}");
            }
        }
    }

    #[test]
    fn disjoint_boxes_do_not_overlap() {
        let a = Rect::new(0.0, 0.0, 10.0, 10.0);
        let touching = Rect::new(10.0, 0.0, 20.0, 10.0);
        assert_eq!(image_overlap(&a, &touching, Normalise::Union), 0.0);
        assert_eq!(image_overlap(&a, &touching, Normalise::Detection), 0.0);
        let s = Solid::new(&car(0.0, 1.7, 20.0, 0.3));
        let far = Solid::new(&car(10.0, 1.7, 20.0, 0.3));
        let above = Solid::new(&car(0.0, -0.5, 20.0, 0.3));
        assert_eq!(bev_overlap(&s, &far, Normalise::Union), 0.0);
        assert_eq!(box3d_overlap(&s, &far, Normalise::Union), 0.0);
        // Same footprint, vertically apart: full BEV overlap, no 3D overlap.
        assert!((bev_overlap(&s, &above, Normalise::Union) - 1.0).abs() < EPS);
        assert_eq!(box3d_overlap(&s, &above, Normalise::Union), 0.0);
        // Touching edges within the bounding circles: exact zero area.
        let a = square(0.0, 0.0, 2.0, 0.0);
        let b = square(2.0, 0.0, 2.0, 0.0);
        assert!(bev_overlap(&a, &b, Normalise::Union).abs() < EPS);
    }

    #[test]
    fn a_square_footprint_rotated_by_ninety_degrees_is_the_same_box() {
        let a = square(3.0, 30.0, 1.8, 0.4);
        let b = square(3.0, 30.0, 1.8, 0.4 + FRAC_PI_2);
        assert!((bev_overlap(&a, &b, Normalise::Union) - 1.0).abs() < EPS);
        assert!((box3d_overlap(&a, &b, Normalise::Union) - 1.0).abs() < EPS);
        // A box with w != l turned by 90 degrees is not.
        let c = Solid::new(&car(0.0, 1.7, 20.0, 0.0));
        let d = Solid::new(&car(0.0, 1.7, 20.0, FRAC_PI_2));
        // Footprints 3.9 x 1.6 crossed: intersection 1.6 x 1.6.
        let inter = 1.6 * 1.6;
        let expected = inter / (2.0 * 3.9 * 1.6 - inter);
        assert!((bev_overlap(&c, &d, Normalise::Union) - expected).abs() < EPS);
    }

    #[test]
    fn partial_image_overlap_by_hand() {
        // a = [0,10]x[0,20] and b = [5,25]x[10,20] share a 5x10 region.
        let a = Rect::new(0.0, 0.0, 10.0, 20.0);
        let b = Rect::new(5.0, 10.0, 25.0, 20.0);
        let union = 200.0 + 200.0 - 50.0;
        assert!((image_overlap(&a, &b, Normalise::Union) - 50.0 / union).abs() < EPS);
        // Normalised by the detection (first argument) only.
        assert!((image_overlap(&a, &b, Normalise::Detection) - 0.25).abs() < EPS);
        assert!((image_overlap(&b, &a, Normalise::Detection) - 0.25).abs() < EPS);
        let small = Rect::new(2.0, 2.0, 4.0, 4.0);
        assert!((image_overlap(&small, &a, Normalise::Detection) - 1.0).abs() < EPS);
    }

    #[test]
    fn partial_bev_overlap_by_hand() {
        // Two 2x2 squares, one shifted by 1 along x: intersection 1x2.
        let a = square(0.0, 10.0, 2.0, 0.0);
        let b = square(1.0, 10.0, 2.0, 0.0);
        assert!((bev_overlap(&a, &b, Normalise::Union) - 2.0 / 6.0).abs() < EPS);
        assert!((bev_overlap(&a, &b, Normalise::Detection) - 0.5).abs() < EPS);
        // A 2x2 square and the same square turned by 45 degrees: the
        // intersection is a regular octagon of inradius 1, area 8 (sqrt 2 - 1).
        let c = square(0.0, 10.0, 2.0, FRAC_PI_4);
        let octagon = 8.0 * (2f64.sqrt() - 1.0);
        assert!((footprint_intersection(&a, &c) - octagon).abs() < EPS);
        assert!((bev_overlap(&a, &c, Normalise::Union) - octagon / (8.0 - octagon)).abs() < EPS);
        // A 4x4 square with one corner at the centre of another 4x4 square
        // covers a quarter of it however it is turned about that corner.
        let big = square(0.0, 0.0, 4.0, 0.0);
        for k in 0..12 {
            let t = k as f64 * 0.13;
            let (u, v) = (
                [t.cos() * 4.0, t.sin() * 4.0],
                [-t.sin() * 4.0, t.cos() * 4.0],
            );
            let turned = [[0.0, 0.0], u, [u[0] + v[0], u[1] + v[1]], v];
            let got = convex_quad_intersection(&big.footprint, &turned);
            assert!((got - 4.0).abs() < 1e-9, "turn {t}: {got}");
        }
    }

    #[test]
    fn partial_3d_overlap_by_hand() {
        // Same footprint (3.9 x 1.6), heights 1.5 and 1.5 offset by 0.5 in y:
        // vertical overlap 1.0.
        let a = Solid::new(&car(0.0, 1.7, 20.0, 0.2));
        let b = Solid::new(&car(0.0, 1.2, 20.0, 0.2));
        let base = 3.9 * 1.6;
        let inter = base * 1.0;
        let vol = base * 1.5;
        assert!(
            (box3d_overlap(&a, &b, Normalise::Union) - inter / (2.0 * vol - inter)).abs() < EPS
        );
        assert!((box3d_overlap(&a, &b, Normalise::Detection) - 1.0 / 1.5).abs() < EPS);
        // Shifted by 1 m along the length (ry = 0 puts l along x) and 0.5 m
        // vertically: footprint 2.9 x 1.6, height 1.0.
        let c = Solid::new(&car(0.0, 1.7, 20.0, 0.0));
        let d = Solid::new(&car(1.0, 1.2, 20.0, 0.0));
        let inter = 2.9 * 1.6 * 1.0;
        assert!(
            (box3d_overlap(&c, &d, Normalise::Union) - inter / (2.0 * vol - inter)).abs() < EPS
        );
        // BEV ignores the vertical offset.
        let bev_inter = 2.9 * 1.6;
        assert!(
            (bev_overlap(&c, &d, Normalise::Union) - bev_inter / (2.0 * base - bev_inter)).abs()
                < EPS
        );
    }

    #[test]
    fn winding_order_does_not_matter() {
        let a = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        let b = [[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]];
        let mut ar = a;
        ar.reverse();
        let mut br = b;
        br.reverse();
        for (p, q) in [(a, b), (ar, b), (a, br), (ar, br)] {
            assert!((convex_quad_intersection(&p, &q) - 1.0).abs() < EPS);
        }
        let flat = [[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [0.0, 0.0]];
        assert_eq!(convex_quad_intersection(&flat, &b), 0.0);
    }

    #[test]
    fn a_rotated_box_shifted_by_a_centimetre_by_hand() {
        // Shifting a rotated rectangle by s keeps a rectangle of sides
        // l - |s . u_l| and w - |s . u_w|, with u_l = (cos ry, -sin ry) and
        // u_w = (sin ry, cos ry) the length and width axes in x-z.
        let ry: f64 = 0.7;
        let a = Solid::new(&car(2.0, 1.7, 25.0, ry));
        let b = Solid::new(&car(2.01, 1.71, 25.01, ry));
        let (s, c) = ry.sin_cos();
        let along_l = (0.01 * c - 0.01 * s).abs();
        let along_w = (0.01 * s + 0.01 * c).abs();
        let inter = (3.9 - along_l) * (1.6 - along_w);
        let base = 3.9 * 1.6;
        assert!((footprint_intersection(&a, &b) - inter).abs() < 1e-12);
        let bev = inter / (2.0 * base - inter);
        assert!((bev_overlap(&a, &b, Normalise::Union) - bev).abs() < EPS);
        // Heights [0.2, 1.7] and [0.21, 1.71] share 1.49 m.
        let inter3 = inter * 1.49;
        let iou3 = inter3 / (2.0 * base * 1.5 - inter3);
        assert!((box3d_overlap(&a, &b, Normalise::Union) - iou3).abs() < 1e-12);
        assert!(iou3 > 0.96 && iou3 < 0.97, "{iou3}");
    }
}
