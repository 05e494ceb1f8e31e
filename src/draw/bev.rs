//! The bird's-eye view: a square panel looking down on the camera's x-z
//! plane, x to the right and z (forward) up, with the same scale on both
//! axes so footprints keep their shape.

/// A square window `[x_min, x_min + range] x [z_min, z_min + range]` in
/// metres drawn on `size x size` pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevView {
    pub x_min: f64,
    pub z_min: f64,
    pub range: f64,
    pub size: u32,
}

/// Smallest and largest side of the window, metres.
pub const MIN_RANGE: f64 = 30.0;
pub const MAX_RANGE: f64 = 120.0;
/// Space kept around the farthest object, metres.
pub const MARGIN: f64 = 3.0;

impl BevView {
    /// The window, centred on x = 0 with the camera near the bottom (5% of
    /// the range below it), that holds every point `(x, z)` with `MARGIN`
    /// metres to spare, in steps of 10 m, between `MIN_RANGE` and
    /// `MAX_RANGE` (points beyond are clipped by the panel).
    pub fn fit(points: &[[f64; 2]], size: u32) -> BevView {
        let mut need = MIN_RANGE;
        for p in points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
        {
            // The top edge is at 0.95 range, the side edges at range / 2.
            need = need
                .max((p[1] + MARGIN) / 0.95)
                .max(2.0 * (p[0].abs() + MARGIN));
        }
        let range = ((need / 10.0).ceil() * 10.0).min(MAX_RANGE);
        BevView {
            x_min: -range / 2.0,
            z_min: -range / 20.0,
            range,
            size,
        }
    }

    /// Pixels per metre.
    pub fn scale(&self) -> f64 {
        self.size as f64 / self.range
    }

    /// Panel pixel of the ground point `(x, z)`.
    pub fn to_px(&self, x: f64, z: f64) -> [f64; 2] {
        let s = self.scale();
        [(x - self.x_min) * s, (self.z_min + self.range - z) * s]
    }

    /// Grid spacing: 5 m up to a 40 m window, 10 m beyond.
    pub fn grid_step(&self) -> f64 {
        if self.range <= 40.0 {
            5.0
        } else {
            10.0
        }
    }

    /// The multiples of the grid step inside `[lo, lo + range]`.
    fn lines(&self, lo: f64) -> Vec<f64> {
        let step = self.grid_step();
        let first = (lo / step).ceil() as i64;
        let last = ((lo + self.range) / step).floor() as i64;
        (first..=last).map(|k| k as f64 * step).collect()
    }

    /// Grid line positions: x values (vertical lines) and z values
    /// (horizontal lines), in metres.
    pub fn grid(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lines(self.x_min), self.lines(self.z_min))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_scene_gets_the_smallest_window() {
        let v = BevView::fit(&[], 600);
        assert_eq!(v.range, 30.0);
        assert_eq!((v.x_min, v.z_min), (-15.0, -1.5));
        assert_eq!(v.scale(), 20.0);
        // The camera sits on the bottom centre, 5% up.
        assert_eq!(v.to_px(0.0, 0.0), [300.0, 570.0]);
        // x right, z up.
        assert_eq!(v.to_px(5.0, 10.0), [400.0, 370.0]);
        assert_eq!(v.to_px(-15.0, 28.5), [0.0, 0.0]);
    }

    #[test]
    fn the_window_grows_in_10_m_steps_to_hold_far_and_wide_objects() {
        // z = 69.44 (+3 m margin) needs 72.44 / 0.95 = 76.3 -> 80 m.
        assert_eq!(BevView::fit(&[[0.47, 69.44]], 560).range, 80.0);
        // |x| = 16.53 needs 2 * 19.53 = 39.06 -> 40 m.
        assert_eq!(BevView::fit(&[[-16.53, 20.0]], 560).range, 40.0);
        // Capped.
        assert_eq!(BevView::fit(&[[0.0, 500.0]], 560).range, MAX_RANGE);
        // Non-finite points are ignored.
        assert_eq!(BevView::fit(&[[f64::NAN, 1e9]], 560).range, 30.0);
    }

    #[test]
    fn grid_lines_are_multiples_of_the_step_inside_the_window() {
        let v = BevView::fit(&[[0.0, 50.0]], 600);
        assert_eq!(v.range, 60.0);
        assert_eq!(v.grid_step(), 10.0);
        let (xs, zs) = v.grid();
        assert_eq!(xs, vec![-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]);
        assert_eq!(zs, vec![0.0, 10.0, 20.0, 30.0, 40.0, 50.0]);
        let small = BevView::fit(&[], 600);
        assert_eq!(small.grid().1, vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0]);
    }
}
