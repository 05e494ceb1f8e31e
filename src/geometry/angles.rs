//! Heading angles: rotation_y, the observation angle alpha, and MonoDLE's
//! 12-bin heading encoding.

use std::f64::consts::{PI, TAU};

/// Number of heading bins (MonoDLE, GUPNet, CenterNet's MultiBin with 12).
pub const HEADING_BINS: usize = 12;
const BIN_WIDTH: f64 = TAU / HEADING_BINS as f64;

/// Wraps an angle into `[-pi, pi)`.
pub fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// Smallest absolute difference between two angles, in `[0, pi]`.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// Observation angle from rotation_y and the ray to the object's position:
/// `alpha = ry - atan2(x, z)`.
pub fn alpha_from_ry(ry: f64, x: f64, z: f64) -> f64 {
    wrap_angle(ry - x.atan2(z))
}

/// rotation_y from alpha and the ray to the object's position.
pub fn ry_from_alpha(alpha: f64, x: f64, z: f64) -> f64 {
    wrap_angle(alpha + x.atan2(z))
}

/// rotation_y from alpha and the ray through an image column `u`, as a
/// decoder knows it before the depth: `ry = alpha + atan2(u - cu, fu)`.
pub fn ry_from_alpha_at_pixel(alpha: f64, u: f64, cu: f64, fu: f64) -> f64 {
    wrap_angle(alpha + (u - cu).atan2(fu))
}

/// Encodes an angle as (bin, residual) in MonoDLE's layout: bin `k` is
/// centred on `k * pi/6`, so bin 0 spans `[-pi/12, pi/12)`.
pub fn heading_bin(angle: f64) -> (usize, f64) {
    let a = angle.rem_euclid(TAU);
    let shifted = (a + BIN_WIDTH / 2.0).rem_euclid(TAU);
    let bin = ((shifted / BIN_WIDTH).floor() as usize).min(HEADING_BINS - 1);
    let residual = shifted - (bin as f64 * BIN_WIDTH + BIN_WIDTH / 2.0);
    (bin, residual)
}

/// Decodes (bin, residual) back to an angle in `[-pi, pi)`.
pub fn heading_from_bin(bin: usize, residual: f64) -> f64 {
    wrap_angle(bin as f64 * BIN_WIDTH + residual)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn heading_bin_vectors_from_the_conventions_doc() {
        let cases = [(0.0, 0, 0.0), (-0.2, 0, -0.2), (PI, 6, 0.0), (-PI, 6, 0.0)];
        for (angle, bin, residual) in cases {
            let (b, r) = heading_bin(angle);
            assert_eq!(b, bin, "angle {angle}");
            assert!(close(r, residual), "angle {angle}: residual {r}");
        }
    }

    #[test]
    fn heading_bins_round_trip_and_stay_in_range() {
        for k in -700..=700 {
            let angle = k as f64 * 0.009;
            let (b, r) = heading_bin(angle);
            assert!(b < HEADING_BINS);
            assert!((-BIN_WIDTH / 2.0 - 1e-12..BIN_WIDTH / 2.0 + 1e-12).contains(&r));
            assert!(angle_diff(heading_from_bin(b, r), angle) < 1e-9);
        }
    }

    #[test]
    fn alpha_and_ry_convert_both_ways() {
        // Straight ahead the ray angle is 0; 45 degrees to the right it is pi/4.
        assert!(close(alpha_from_ry(0.3, 0.0, 10.0), 0.3));
        assert!(close(alpha_from_ry(0.0, 10.0, 10.0), -PI / 4.0));
        for (ry, x, z) in [(1.2, -5.0, 12.0), (-3.0, 3.0, 4.0), (3.1, 20.0, 2.0)] {
            assert!(angle_diff(ry_from_alpha(alpha_from_ry(ry, x, z), x, z), ry) < 1e-12);
        }
    }

    #[test]
    fn pixel_ray_matches_position_ray_for_a_pinhole() {
        let (fu, cu, x, z) = (700.0, 600.0, 4.0, 16.0);
        let u = cu + fu * x / z;
        assert!(close(
            ry_from_alpha_at_pixel(0.5, u, cu, fu),
            ry_from_alpha(0.5, x, z)
        ));
    }

    #[test]
    fn wrap_angle_lands_in_half_open_range() {
        assert!(close(wrap_angle(PI), -PI));
        assert!(close(wrap_angle(3.0 * PI / 2.0), -PI / 2.0));
        assert!(close(wrap_angle(-0.1), -0.1));
    }
}
