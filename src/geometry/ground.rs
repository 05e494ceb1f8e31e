//! Boxes standing on a ground plane that is not the camera's x-z plane:
//! roadside cameras (Rope3D, DAIR-V2X) look down at the road, and each
//! frame's `denorm` file gives the plane `a x + b y + c z + d = 0` in
//! camera coordinates (x right, y down, z forward).
//!
//! A box's up axis is the plane's normal, as the Rope3D toolkit's
//! `project_3d_ground` builds it (show_tools/show_2d3d_box.py,
//! liyingying0113/rope3d-dataset-tools@8885982, docs/datasets.md): the
//! ground frame has z along the normal (up), x along the camera's x axis
//! projected onto the plane, y = z × x; rotation_y gives the heading
//! `(cos ry, 0, -sin ry)` in camera coordinates, whose angle in the
//! ground's x-y plane is the box's yaw on the ground.
//!
//! Here that is written as a *levelled camera frame* `L`: the camera frame
//! rotated so that its y axis points down along the normal. Its axes in
//! camera coordinates are the columns of [`GroundPlane::levelling`]:
//! `x_L = x_g`, `y_L = -z_g`, `z_L = y_g`. In `L` a box is a KITTI box
//! (bottom centre, `h w l`, yaw about the vertical) with yaw
//! [`GroundPlane::levelled_yaw`], so its corners in camera coordinates are
//! `C + R_L · R_y(ry_L) · corner`, in [`crate::geometry::box_corners`]'
//! order. With a level camera (`n = (0, -1, 0)`) `R_L` is the identity and
//! `ry_L = ry`: the KITTI box.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::box3d::Box3d;

/// A ground plane in camera coordinates with its normal pointing up (away
/// from the ground, toward the camera side: `b < 0` for a camera above
/// the road) and of unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    /// `(a, b, c)`, unit length, `b <= 0`.
    pub normal: [f64; 3],
    /// `d`: the camera's height above the plane when the normal points up.
    pub d: f64,
}

impl GroundPlane {
    /// The plane of a `denorm` line `a b c d`: normalised, and turned so
    /// that its normal points up (`b < 0`), as the Rope3D toolkit's
    /// evaluation does when `b > 0`. `Err` for a normal of zero length or
    /// one nearly parallel to the camera's x axis (no levelled frame).
    pub fn from_denorm(v: [f64; 4]) -> Result<GroundPlane, String> {
        if v.iter().any(|x| !x.is_finite()) {
            return Err(format!("{v:?} holds a value that is not a finite number"));
        }
        let n = Vector3::new(v[0], v[1], v[2]);
        let len = n.norm();
        if len < 1e-9 {
            return Err("the normal (a, b, c) has length 0".into());
        }
        let sign = if v[1] > 0.0 { -1.0 } else { 1.0 };
        let n = n * (sign / len);
        if n.x.abs() > 0.999 {
            return Err(format!(
                "the normal ({:.3}, {:.3}, {:.3}) is the camera's x axis: no ground frame",
                n.x, n.y, n.z
            ));
        }
        Ok(GroundPlane {
            normal: [n.x, n.y, n.z],
            d: v[3] * sign / len,
        })
    }

    /// The level camera's plane: normal `(0, -1, 0)`, `height` metres
    /// below the camera.
    pub fn level(height: f64) -> GroundPlane {
        GroundPlane {
            normal: [0.0, -1.0, 0.0],
            d: height,
        }
    }

    /// `R_L`: the levelled frame's axes (columns) in camera coordinates;
    /// a point `p_L` of the levelled frame is `R_L p_L` in the camera's.
    pub fn levelling(&self) -> Matrix3<f64> {
        let up = Vector3::from(self.normal);
        let ex = Vector3::x();
        let x_g = (ex - up * ex.dot(&up)).normalize();
        let y_g = up.cross(&x_g).normalize();
        Matrix3::from_columns(&[x_g, -up, y_g])
    }

    /// rotation_y in the levelled frame: the heading `(cos ry, 0, -sin ry)`
    /// taken into `L` and projected onto its x-z plane (the toolkit's
    /// ground yaw, negated: KITTI's yaw turns about y-down).
    pub fn levelled_yaw(&self, ry: f64) -> f64 {
        let heading = Vector3::new(ry.cos(), 0.0, -ry.sin());
        let h = self.levelling().transpose() * heading;
        (-h.z).atan2(h.x)
    }

    /// The 8 corners of a box standing on this plane, in camera
    /// coordinates and [`crate::geometry::box_corners`]' order (0-3 the
    /// bottom, 4-7 above them). `b`: the label's bottom centre, sizes and
    /// rotation_y, in camera coordinates.
    pub fn box_corners(&self, b: &Box3d) -> [Vector3<f64>; 8] {
        let r = self.levelling();
        let local = crate::geometry::box_corners(&Box3d {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            ry: self.levelled_yaw(b.ry),
            ..*b
        });
        let c = Vector3::new(b.x, b.y, b.z);
        local.map(|p| c + r * p)
    }

    /// The box in the levelled frame: its bottom centre `R_L^T C` and yaw
    /// [`GroundPlane::levelled_yaw`]; KITTI's corners of it, taken back by
    /// `R_L`, are [`GroundPlane::box_corners`].
    pub fn level_box(&self, b: &Box3d) -> Box3d {
        let c = self.levelling().transpose() * Vector3::new(b.x, b.y, b.z);
        Box3d {
            x: c.x,
            y: c.y,
            z: c.z,
            ry: self.levelled_yaw(b.ry),
            ..*b
        }
    }

    /// A camera's 3x4 matrix (row-major) for points of the levelled frame:
    /// `P · [R_L 0; 0 1]`, which projects a levelled point where `P`
    /// projects the camera-frame point.
    pub fn level_projection(&self, p: &[f64; 12]) -> [f64; 12] {
        let r = self.levelling();
        let mut out = *p;
        for row in 0..3 {
            for col in 0..3 {
                out[row * 4 + col] = (0..3).map(|k| p[row * 4 + k] * r[(k, col)]).sum();
            }
        }
        out
    }

    /// Whether the plane is the level camera's (its normal within 1e-9 of
    /// `(0, -1, 0)`): nothing to level.
    pub fn is_level(&self) -> bool {
        (self.normal[0].abs() + (self.normal[1] + 1.0).abs() + self.normal[2].abs()) < 1e-9
    }

    /// Signed height of a camera-frame point above the plane.
    pub fn height_of(&self, p: &Vector3<f64>) -> f64 {
        Vector3::from(self.normal).dot(p) + self.d
    }
}

/// Reads a `denorm` file: one line of four numbers. `Err` says what is
/// wrong, for the caller to place in the file.
pub fn parse_denorm(text: &str) -> Result<GroundPlane, String> {
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let [line] = lines.as_slice() else {
        return Err(format!(
            "{} lines, expected one line 'a b c d'",
            lines.len()
        ));
    };
    let values: Vec<f64> = line
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let Ok(v) = <[f64; 4]>::try_from(values.as_slice()) else {
        return Err(format!("{} values, expected 4 (a b c d)", values.len()));
    };
    GroundPlane::from_denorm(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    fn car() -> Box3d {
        Box3d {
            h: 1.5,
            w: 1.6,
            l: 3.9,
            x: 2.0,
            y: 1.7,
            z: 20.0,
            ry: 0.7,
        }
    }

    #[test]
    fn a_level_plane_gives_the_kitti_box() {
        let g = GroundPlane::level(1.65);
        assert!((g.levelling() - Matrix3::identity()).norm() < 1e-12);
        for ry in [-3.0, -1.2, 0.0, 0.7, 2.9] {
            assert!((g.levelled_yaw(ry) - ry).abs() < 1e-12, "{ry}");
        }
        let kitti = crate::geometry::box_corners(&car());
        for (a, b) in g.box_corners(&car()).iter().zip(&kitti) {
            assert!(close(a, b));
        }
    }

    #[test]
    fn the_box_stands_on_the_plane_and_its_edges_follow_the_normal() {
        // The Rope3D demo frame's plane (show_tools/data_demo/denorm).
        let g =
            GroundPlane::from_denorm([-0.01091203, -0.9771157, -0.2124285, 7.0043797493]).unwrap();
        let b = car();
        let c = g.box_corners(&b);
        let bottom = Vector3::new(b.x, b.y, b.z);
        let up = Vector3::from(g.normal);
        for k in 0..4 {
            // Bottom corners in the plane through the bottom centre
            // parallel to the ground; each top corner h along the normal.
            assert!((up.dot(&(c[k] - bottom))).abs() < 1e-9, "{k}");
            assert!(close(&(c[k + 4] - c[k]), &(up * b.h)), "{k}");
        }
        // Length and width are kept, and the box is a rectangle.
        assert!(((c[0] - c[3]).norm() - b.l).abs() < 1e-9);
        assert!(((c[0] - c[1]).norm() - b.w).abs() < 1e-9);
        assert!((c[0] - c[3]).dot(&(c[0] - c[1])).abs() < 1e-9);
        // The front (corners 0, 1) lies along the heading projected on
        // the ground.
        let heading = Vector3::new(b.ry.cos(), 0.0, -b.ry.sin());
        let on_ground = (heading - up * heading.dot(&up)).normalize();
        assert!(close(&(c[0] - c[3]).normalize(), &on_ground));
    }

    #[test]
    fn the_levelled_box_and_camera_project_where_the_ground_box_does() {
        let g =
            GroundPlane::from_denorm([-0.01091203, -0.9771157, -0.2124285, 7.0043797493]).unwrap();
        let p = [
            2763.18, 0.0, 970.57, 0.0, 0.0, 2946.6, 550.71, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let b = car();
        let levelled = g.level_box(&b);
        let lp = g.level_projection(&p);
        let project = |m: &[f64; 12], c: &Vector3<f64>| {
            let w = m[8] * c.x + m[9] * c.y + m[10] * c.z + m[11];
            [
                (m[0] * c.x + m[1] * c.y + m[2] * c.z + m[3]) / w,
                (m[4] * c.x + m[5] * c.y + m[6] * c.z + m[7]) / w,
            ]
        };
        let on_ground = g.box_corners(&b);
        let kitti = crate::geometry::box_corners(&levelled);
        for (a, l) in on_ground.iter().zip(&kitti) {
            let (pa, pl) = (project(&p, a), project(&lp, l));
            assert!((pa[0] - pl[0]).abs() < 1e-9 && (pa[1] - pl[1]).abs() < 1e-9);
        }
        // In the levelled frame the box stands level: its bottom corners
        // share the bottom centre's y.
        for corner in &kitti[..4] {
            assert!((corner.y - levelled.y).abs() < 1e-9);
        }
        assert!(!g.is_level() && GroundPlane::level(1.65).is_level());
    }

    /// What the paper's Eq. 1 (depth = f H / h) measures under a camera
    /// pitched down by theta: a box standing on the ground, its vertical
    /// edges along the ground normal, projects a height of about
    /// `f H cos(theta) / z` near the principal point, so `f H / h` is the
    /// camera depth divided by `cos(theta)` (docs/targets.md).
    #[test]
    fn eq1_under_a_pitched_camera_reads_the_depth_over_cos_theta() {
        for theta_deg in [0.0f64, 5.0, 12.0, 20.0] {
            let t = theta_deg.to_radians();
            // Normal up in a camera pitched down by theta: (0, -cos, -sin).
            let g = GroundPlane::from_denorm([0.0, -t.cos(), -t.sin(), 7.0]).unwrap();
            let f = 2000.0;
            let (h_box, z) = (0.5, 60.0);
            // A thin post standing on the ground straight ahead: its bottom
            // on the optical axis at depth z.
            let post = Box3d {
                h: h_box,
                w: 0.01,
                l: 0.01,
                x: 0.0,
                y: 0.0,
                z,
                ry: 0.0,
            };
            let c = g.box_corners(&post);
            let v = |p: &Vector3<f64>| f * p.y / p.z;
            let h_px = (v(&c[0]) - v(&c[4])).abs();
            let eq1 = f * h_box / h_px;
            let expected = z / t.cos();
            assert!(
                (eq1 - expected).abs() / expected < 0.01,
                "{theta_deg} deg: f H / h = {eq1}, z / cos = {expected}"
            );
        }
    }

    #[test]
    fn a_downward_normal_is_turned_up_and_bad_planes_are_refused() {
        let g = GroundPlane::from_denorm([0.0, 2.0, 0.0, -14.0]).unwrap();
        assert_eq!(g.normal, [0.0, -1.0, 0.0]);
        assert!((g.d - 7.0).abs() < 1e-12);
        assert!(g.height_of(&Vector3::new(0.0, 7.0, 10.0)).abs() < 1e-12);
        assert!(GroundPlane::from_denorm([0.0, 0.0, 0.0, 1.0]).is_err());
        assert!(GroundPlane::from_denorm([1.0, 0.0, 0.0, 1.0]).is_err());
        assert!(parse_denorm("0 -1 0\n").unwrap_err().contains("3 values"));
        assert!(parse_denorm("0 -1 0 x").unwrap_err().contains("'x'"));
        assert!(parse_denorm("0 -1 0 1\n0 -1 0 1\n").is_err());
        assert_eq!(parse_denorm("0 -1 0 1.5").unwrap(), GroundPlane::level(1.5));
    }
}
