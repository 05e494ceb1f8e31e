//! 2D helpers: axis-aligned rectangles, convex hulls and polygon clipping.

/// An axis-aligned rectangle `[x1, x2] x [y1, y2]` in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x1: f64,
    pub y1: f64,
    pub x2: f64,
    pub y2: f64,
}

impl Rect {
    pub fn new(x1: f64, y1: f64, x2: f64, y2: f64) -> Self {
        Rect { x1, y1, x2, y2 }
    }

    pub fn width(&self) -> f64 {
        self.x2 - self.x1
    }

    pub fn height(&self) -> f64 {
        self.y2 - self.y1
    }

    pub fn area(&self) -> f64 {
        self.width().max(0.0) * self.height().max(0.0)
    }

    /// The bounding rectangle of a set of points, `None` when it is empty.
    pub fn bounding(points: &[[f64; 2]]) -> Option<Rect> {
        let first = points.first()?;
        let mut r = Rect::new(first[0], first[1], first[0], first[1]);
        for p in &points[1..] {
            r.x1 = r.x1.min(p[0]);
            r.x2 = r.x2.max(p[0]);
            r.y1 = r.y1.min(p[1]);
            r.y2 = r.y2.max(p[1]);
        }
        Some(r)
    }

    /// This rectangle clamped into `bounds`; `None` when they do not meet.
    pub fn clamp_to(&self, bounds: &Rect) -> Option<Rect> {
        let r = Rect::new(
            self.x1.max(bounds.x1),
            self.y1.max(bounds.y1),
            self.x2.min(bounds.x2),
            self.y2.min(bounds.y2),
        );
        (r.x1 <= r.x2 && r.y1 <= r.y2).then_some(r)
    }

    /// Largest absolute shift of any of the four edges between two boxes.
    pub fn max_edge_shift(&self, other: &Rect) -> f64 {
        (self.x1 - other.x1)
            .abs()
            .max((self.y1 - other.y1).abs())
            .max((self.x2 - other.x2).abs())
            .max((self.y2 - other.y2).abs())
    }

    /// Signed shift of each edge from `self` to `to`, as
    /// `[x1, y1, x2, y2]` of `to` minus those of `self`.
    pub fn edge_shifts(&self, to: &Rect) -> [f64; 4] {
        [
            to.x1 - self.x1,
            to.y1 - self.y1,
            to.x2 - self.x2,
            to.y2 - self.y2,
        ]
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull by Andrew's monotone chain, counter-clockwise in a y-up frame
/// (clockwise on screen), without collinear points.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Clips a convex polygon against an axis-aligned rectangle
/// (Sutherland-Hodgman); the result may be empty.
pub fn clip_polygon_to_rect(polygon: &[[f64; 2]], r: &Rect) -> Vec<[f64; 2]> {
    // Each clip edge as "keep where sign * (coord - bound) >= 0".
    let planes: [(usize, f64, f64); 4] = [
        (0, r.x1, 1.0),
        (0, r.x2, -1.0),
        (1, r.y1, 1.0),
        (1, r.y2, -1.0),
    ];
    let mut out: Vec<[f64; 2]> = polygon.to_vec();
    for (axis, bound, sign) in planes {
        if out.is_empty() {
            break;
        }
        let input = std::mem::take(&mut out);
        let inside = |p: &[f64; 2]| sign * (p[axis] - bound) >= 0.0;
        for i in 0..input.len() {
            let cur = input[i];
            let prev = input[(i + input.len() - 1) % input.len()];
            let (cin, pin) = (inside(&cur), inside(&prev));
            if cin != pin {
                let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
                let mut q = [
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ];
                q[axis] = bound; // exact on the clip line despite rounding
                out.push(q);
            }
            if cin {
                out.push(cur);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_shifts_are_signed_and_per_edge() {
        let annotated = Rect::new(100.0, 50.0, 200.0, 120.0);
        let projected = Rect::new(97.5, 52.0, 204.0, 120.0);
        assert_eq!(annotated.edge_shifts(&projected), [-2.5, 2.0, 4.0, 0.0]);
        assert_eq!(projected.edge_shifts(&annotated), [2.5, -2.0, -4.0, 0.0]);
        assert_eq!(annotated.max_edge_shift(&projected), 4.0);
    }

    #[test]
    fn hull_drops_interior_and_collinear_points() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        for corner in [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]] {
            assert!(h.contains(&corner));
        }
    }

    #[test]
    fn clipping_a_diamond_to_a_square_gives_an_octagon_with_its_bounds() {
        let diamond = [[5.0, -1.0], [11.0, 5.0], [5.0, 11.0], [-1.0, 5.0]];
        let clipped = clip_polygon_to_rect(&diamond, &Rect::new(0.0, 0.0, 10.0, 10.0));
        assert_eq!(clipped.len(), 8);
        let b = Rect::bounding(&clipped).unwrap();
        assert_eq!(b, Rect::new(0.0, 0.0, 10.0, 10.0));
    }

    #[test]
    fn hull_clipping_is_tighter_than_clamping_for_a_polygon_cutting_a_corner() {
        // A triangle that only touches the image near its top-left corner.
        let tri = [[-10.0, -10.0], [14.0, -10.0], [-10.0, 14.0]];
        let img = Rect::new(0.0, 0.0, 100.0, 100.0);
        let hull = Rect::bounding(&clip_polygon_to_rect(&tri, &img)).unwrap();
        let clamp = Rect::bounding(&tri).unwrap().clamp_to(&img).unwrap();
        assert_eq!(hull, Rect::new(0.0, 0.0, 4.0, 4.0));
        assert_eq!(clamp, Rect::new(0.0, 0.0, 14.0, 14.0));
    }

    #[test]
    fn polygon_outside_the_rect_clips_to_nothing() {
        let sq = [[20.0, 20.0], [30.0, 20.0], [30.0, 30.0], [20.0, 30.0]];
        assert!(clip_polygon_to_rect(&sq, &Rect::new(0.0, 0.0, 10.0, 10.0)).is_empty());
        assert!(Rect::new(20.0, 20.0, 30.0, 30.0)
            .clamp_to(&Rect::new(0.0, 0.0, 10.0, 10.0))
            .is_none());
    }
}
