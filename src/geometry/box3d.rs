//! 3D boxes in rectified camera coordinates (x right, y down, z forward).

use nalgebra::Vector3;

/// A KITTI 3D box in the rectified reference camera frame (x right, y
/// down, z forward, metres): `(x, y, z)` is the centre of the *bottom*
/// face, `h, w, l` the height (along -y), width and length, `ry` the
/// rotation around the camera's y axis (0: the length points along +x).
///
/// Its corners ([`box_corners`]) at `ry = 0`, drawn with x to the right,
/// -y (up) up and z (forward) into the page:
///
/// ```text
///             7 -------- 4        bottom face (at y):    0 1 2 3
///            /|         /|        top face (at y - h):   4 5 6 7
///           6 -------- 5 |        front face (+l/2, x+): 0 1 5 4
///           | |        | |        corner i + 4 is above corner i
///           | 3 -------|-0        z = +w/2: 0 3 4 7
///           |/         |/
///           2 -------- 1
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Box3d {
    pub h: f64,
    pub w: f64,
    pub l: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub ry: f64,
}

impl Box3d {
    /// Whether every dimension is positive: only such a box has corners to
    /// project. Labels with a sentinel (-1) or zero size fail this.
    pub fn has_volume(&self) -> bool {
        self.h > 0.0 && self.w > 0.0 && self.l > 0.0
    }

    /// Centre of the box volume: KITTI labels give the bottom-face centre.
    pub fn centre(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y - self.h / 2.0, self.z)
    }

    /// Bottom-face centre, the point the label's `x y z` fields name.
    pub fn bottom_centre(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }
}

/// The box's 12 edges as pairs of corner indices into [`box_corners`]:
/// the bottom face, the top face, then the four vertical edges.
pub const BOX_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 0),
    (4, 5),
    (5, 6),
    (6, 7),
    (7, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// The 8 corners in camera coordinates, in the order MonoDLE, GUPNet,
/// OpenPCDet and MonoFlex share: corners 0..3 are the bottom face and
/// corner `i + 4` sits straight above corner `i`. Corners 0, 1, 4, 5 form the
/// front face (the `+l/2` side the heading points to).
pub fn box_corners(b: &Box3d) -> [Vector3<f64>; 8] {
    let (hl, hw) = (b.l / 2.0, b.w / 2.0);
    let xs = [hl, hl, -hl, -hl, hl, hl, -hl, -hl];
    let ys = [0.0, 0.0, 0.0, 0.0, -b.h, -b.h, -b.h, -b.h];
    let zs = [hw, -hw, -hw, hw, hw, -hw, -hw, hw];
    let (s, c) = b.ry.sin_cos();
    std::array::from_fn(|i| {
        // R(ry) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        Vector3::new(
            c * xs[i] + s * zs[i] + b.x,
            ys[i] + b.y,
            -s * xs[i] + c * zs[i] + b.z,
        )
    })
}

/// Largest z-distance of a corner from the bottom centre, the paper's
/// `Δz_max`: the rotated footprint's half extent along the optical axis.
pub fn dz_max(l: f64, w: f64, ry: f64) -> f64 {
    (l * ry.sin().abs() + w * ry.cos().abs()) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(ry: f64) -> Box3d {
        Box3d {
            h: 1.5,
            w: 1.6,
            l: 3.9,
            x: 1.0,
            y: 1.7,
            z: 20.0,
            ry,
        }
    }

    #[test]
    fn corners_of_an_unrotated_box_are_the_axis_aligned_extents() {
        let c = box_corners(&car(0.0));
        // ry = 0: length along +x, width along z.
        assert!((c[0] - Vector3::new(1.0 + 1.95, 1.7, 20.8)).norm() < 1e-12);
        assert!((c[6] - Vector3::new(1.0 - 1.95, 1.7 - 1.5, 19.2)).norm() < 1e-12);
        for i in 0..4 {
            assert!((c[i + 4] - c[i] - Vector3::new(0.0, -1.5, 0.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn rotation_by_half_pi_points_the_length_along_minus_z() {
        // R(pi/2) maps object +x to camera -z.
        let c = box_corners(&car(std::f64::consts::FRAC_PI_2));
        assert!((c[0] - Vector3::new(1.0 + 0.8, 1.7, 20.0 - 1.95)).norm() < 1e-12);
    }

    #[test]
    fn dz_max_matches_the_corners_for_many_headings() {
        for k in -40..=40 {
            let ry = k as f64 * 0.0785;
            let b = car(ry);
            let from_corners = box_corners(&b)
                .iter()
                .map(|p| (p.z - b.z).abs())
                .fold(0.0, f64::max);
            assert!(
                (from_corners - dz_max(b.l, b.w, ry)).abs() < 1e-12,
                "ry={ry}: corners {from_corners} vs closed form {}",
                dz_max(b.l, b.w, ry)
            );
        }
    }

    #[test]
    fn corners_keep_edge_lengths() {
        let c = box_corners(&car(0.7));
        assert!(((c[0] - c[3]).norm() - 3.9).abs() < 1e-12);
        assert!(((c[0] - c[1]).norm() - 1.6).abs() < 1e-12);
        assert!(((c[0] - c[4]).norm() - 1.5).abs() < 1e-12);
    }
}
