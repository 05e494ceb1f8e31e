//! Projection of points and 3D boxes into the image with a KITTI `P2`.

use nalgebra::{Matrix3x4, Vector3, Vector4};

use super::box3d::{box_corners, Box3d, BOX_EDGES};
use super::clip2d::{clip_polygon_to_rect, convex_hull, Rect};

/// Default near plane in metres: corners in front of it are projected, box
/// edges crossing it are cut there. 10 cm keeps the division well away from
/// zero while losing nothing a camera could see.
pub const DEFAULT_NEAR_PLANE: f64 = 0.1;

/// What the projected coordinates are divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Divisor {
    /// The homogeneous third coordinate `Z + P2[2,3]`: the true pinhole
    /// projection of `P2` (mmdetection3d, MonoFlex, box-corner code).
    #[default]
    Homogeneous,
    /// The point's own depth `Z` (MonoDLE, GUPNet, OpenPCDet centres); off by
    /// a fraction of a pixel for near objects because `P2[2,3] != 0`.
    Depth,
}

crate::value_names!(Divisor {
    "homogeneous" => Divisor::Homogeneous;
    "depth" => Divisor::Depth;
});

/// A camera as KITTI's `P2` describes it, with the projection convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub p: Matrix3x4<f64>,
    pub divisor: Divisor,
}

impl Camera {
    pub fn new(p: Matrix3x4<f64>, divisor: Divisor) -> Self {
        Camera { p, divisor }
    }

    /// From the 12 row-major values of a `P` line.
    pub fn from_row_major(values: &[f64; 12], divisor: Divisor) -> Self {
        Camera::new(Matrix3x4::from_row_slice(values), divisor)
    }

    /// Whether the camera is `K [I | t]` with `fv > 0` (KITTI's form): the
    /// form the geometric depth formulas and `fu`/`fv`/`cu`/`cv` assume.
    pub fn is_upright(&self) -> bool {
        self.p[(2, 0)] == 0.0
            && self.p[(2, 1)] == 0.0
            && self.p[(1, 0)] == 0.0
            && self.p[(1, 1)] > 0.0
    }

    pub fn fu(&self) -> f64 {
        self.p[(0, 0)]
    }
    pub fn fv(&self) -> f64 {
        self.p[(1, 1)]
    }
    pub fn cu(&self) -> f64 {
        self.p[(0, 2)]
    }
    pub fn cv(&self) -> f64 {
        self.p[(1, 2)]
    }

    /// Pixel coordinates of a camera-frame point in front of the camera.
    pub fn project(&self, point: &Vector3<f64>) -> [f64; 2] {
        let q = self.p * Vector4::new(point.x, point.y, point.z, 1.0);
        let d = match self.divisor {
            Divisor::Homogeneous => q.z,
            Divisor::Depth => point.z,
        };
        [q.x / d, q.y / d]
    }

    /// The camera-frame point at depth `z` whose projection is `(u, v)`: the
    /// inverse of [`Camera::project`] for a known depth.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        // With the depth known, u * d = P[0] . (X, Y, Z, 1) and
        // v * d = P[1] . (X, Y, Z, 1) are linear in X and Y.
        let p = &self.p;
        let (a, b, c, d, e, f) = match self.divisor {
            Divisor::Homogeneous => (
                p[(0, 0)] - u * p[(2, 0)],
                p[(0, 1)] - u * p[(2, 1)],
                u * (p[(2, 2)] * z + p[(2, 3)]) - p[(0, 2)] * z - p[(0, 3)],
                p[(1, 0)] - v * p[(2, 0)],
                p[(1, 1)] - v * p[(2, 1)],
                v * (p[(2, 2)] * z + p[(2, 3)]) - p[(1, 2)] * z - p[(1, 3)],
            ),
            Divisor::Depth => (
                p[(0, 0)],
                p[(0, 1)],
                u * z - p[(0, 2)] * z - p[(0, 3)],
                p[(1, 0)],
                p[(1, 1)],
                v * z - p[(1, 2)] * z - p[(1, 3)],
            ),
        };
        let det = a * e - b * d;
        Vector3::new((c * e - b * f) / det, (a * f - c * d) / det, z)
    }
}

/// How the 2D box of a projected 3D box is fitted into the image (named
/// `hull`, `clamp`, `none` in files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClipMode {
    /// The projected outline (convex hull) clipped to the image rectangle,
    /// then its bounds: what a camera sees of the box.
    #[default]
    Hull,
    /// The bounds of the projected corners, clamped to the image.
    Clamp,
    /// The bounds of the projected corners, unclipped (may leave the image).
    None,
}

crate::value_names!(ClipMode {
    "hull" => ClipMode::Hull, help = "The projected outline clipped to the image, then its bounds";
    "clamp" => ClipMode::Clamp, help = "The bounds of the projected corners, clamped to the image";
    "none" => ClipMode::None, help = "The bounds of the projected corners, unclipped";
});

/// Where a projected box ended up relative to the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProjectionStatus {
    /// Wholly inside the image: no clipping was needed.
    Inside,
    /// Partly outside the image and cut to it (or, with `ClipMode::None`,
    /// reported but left extending outside).
    ClippedToImage,
    /// Nothing of the box is visible inside the image.
    OutsideImage,
    /// Every corner is behind the near plane.
    BehindCamera,
}

impl ProjectionStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            ProjectionStatus::Inside => "inside",
            ProjectionStatus::ClippedToImage => "clipped_to_image",
            ProjectionStatus::OutsideImage => "outside_image",
            ProjectionStatus::BehindCamera => "behind_camera",
        }
    }
}

/// The 2D result of projecting a 3D box.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedBox {
    /// The fitted 2D box, `None` when nothing of the box is in the image.
    pub rect: Option<Rect>,
    /// Bounds of the projected (near-clipped) corners before any image clip.
    pub unclipped: Option<Rect>,
    pub status: ProjectionStatus,
    /// Whether the box crossed the near plane and was cut there.
    pub near_clipped: bool,
}

/// The image rectangle in KITTI's annotation convention: pixel centres from
/// 0 to `W - 1`, the bound the annotated 2D boxes were clipped to.
pub fn image_rect(width: u32, height: u32) -> Rect {
    Rect::new(0.0, 0.0, width as f64 - 1.0, height as f64 - 1.0)
}

/// The vertices of the box after cutting it with the half space `z >= near`:
/// corners in front of the plane plus the points where edges cross it.
/// Dropping the corners behind the camera instead (mmdetection3d) shrinks
/// the box of a near object; projecting them (MonoDLE) mirrors them.
pub fn near_clipped_vertices(corners: &[Vector3<f64>; 8], near: f64) -> (Vec<Vector3<f64>>, bool) {
    let mut out: Vec<Vector3<f64>> = corners.iter().filter(|c| c.z >= near).copied().collect();
    let clipped = out.len() < 8;
    if clipped && !out.is_empty() {
        for &(a, b) in &BOX_EDGES {
            let (pa, pb) = (corners[a], corners[b]);
            if (pa.z >= near) != (pb.z >= near) {
                let t = (near - pa.z) / (pb.z - pa.z);
                let mut q = pa + (pb - pa) * t;
                q.z = near;
                out.push(q);
            }
        }
    }
    (out, clipped)
}

/// Projects a 3D box and fits its 2D box into a `width x height` image.
pub fn project_box(
    b: &Box3d,
    cam: &Camera,
    width: u32,
    height: u32,
    mode: ClipMode,
    near: f64,
) -> ProjectedBox {
    let corners = box_corners(b);
    let (vertices, near_clipped) = near_clipped_vertices(&corners, near);
    if vertices.is_empty() {
        return ProjectedBox {
            rect: None,
            unclipped: None,
            status: ProjectionStatus::BehindCamera,
            near_clipped,
        };
    }
    let pts: Vec<[f64; 2]> = vertices.iter().map(|v| cam.project(v)).collect();
    let unclipped = Rect::bounding(&pts);
    let img = image_rect(width, height);
    let ub = unclipped.expect("non-empty vertex set");
    let inside = ub.x1 >= img.x1 && ub.y1 >= img.y1 && ub.x2 <= img.x2 && ub.y2 <= img.y2;
    let fitted = if inside {
        Some(ub)
    } else {
        match mode {
            ClipMode::Hull => Rect::bounding(&clip_polygon_to_rect(&convex_hull(&pts), &img)),
            ClipMode::Clamp => ub.clamp_to(&img),
            ClipMode::None => ub.clamp_to(&img).map(|_| ub),
        }
    };
    // A box that only grazes an image edge leaves no pixels.
    match fitted.filter(|r| r.width() > 0.0 && r.height() > 0.0) {
        Some(rect) => ProjectedBox {
            rect: Some(rect),
            unclipped,
            status: if inside {
                ProjectionStatus::Inside
            } else {
                ProjectionStatus::ClippedToImage
            },
            near_clipped,
        },
        None => ProjectedBox {
            rect: None,
            unclipped,
            status: ProjectionStatus::OutsideImage,
            near_clipped,
        },
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// P2 of KITTI frame 000000 (recording day 2011_09_28), the tests'
    /// calibration across the geometry modules.
    pub(crate) const P2_000000: [f64; 12] = [
        7.070493e+02,
        0.0,
        6.040814e+02,
        4.575831e+01,
        0.0,
        7.070493e+02,
        1.805066e+02,
        -3.454157e-01,
        0.0,
        0.0,
        1.0,
        4.981016e-03,
    ];

    fn pinhole(f: f64, cu: f64, cv: f64) -> Camera {
        Camera::from_row_major(
            &[f, 0.0, cu, 0.0, 0.0, f, cv, 0.0, 0.0, 0.0, 1.0, 0.0],
            Divisor::Homogeneous,
        )
    }

    #[test]
    fn projection_of_a_known_point_by_hand() {
        let cam = Camera::from_row_major(&P2_000000, Divisor::Homogeneous);
        let p = Vector3::new(1.84, 1.47 - 1.89 / 2.0, 8.41);
        // u = (fu X + cu Z + p03) / (Z + p23), computed by hand.
        let w = 8.41 + 4.981016e-03;
        let u = (707.0493 * 1.84 + 604.0814 * 8.41 + 45.75831) / w;
        let v = (707.0493 * (1.47 - 0.945) + 180.5066 * 8.41 - 0.3454157) / w;
        let [pu, pv] = cam.project(&p);
        assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9);
        assert!((pu - 763.763).abs() < 1e-3, "u = {pu}");
        // The MonoDLE convention divides by Z and lands a little further out.
        let [du, _] = Camera {
            divisor: Divisor::Depth,
            ..cam
        }
        .project(&p);
        assert!((du - (707.0493 * 1.84 + 604.0814 * 8.41 + 45.75831) / 8.41).abs() < 1e-9);
        assert!(du > pu);
    }

    #[test]
    fn back_projection_inverts_projection_in_both_conventions() {
        for divisor in [Divisor::Homogeneous, Divisor::Depth] {
            let cam = Camera::from_row_major(&P2_000000, divisor);
            let p = Vector3::new(-3.2, 1.1, 17.5);
            let [u, v] = cam.project(&p);
            assert!((cam.back_project(u, v, p.z) - p).norm() < 1e-9);
        }
    }

    #[test]
    fn a_box_inside_the_image_is_the_bounds_of_its_corners() {
        let cam = pinhole(700.0, 600.0, 180.0);
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 0.0,
            y: 1.6,
            z: 20.0,
            ry: 0.0,
        };
        let pb = project_box(&b, &cam, 1242, 375, ClipMode::Hull, DEFAULT_NEAR_PLANE);
        assert_eq!(pb.status, ProjectionStatus::Inside);
        let r = pb.rect.unwrap();
        // ry = 0: x extent +-2 m, nearest face at z = 19.2.
        assert!((r.x1 - (600.0 - 700.0 * 2.0 / 19.2)).abs() < 1e-9);
        assert!((r.x2 - (600.0 + 700.0 * 2.0 / 19.2)).abs() < 1e-9);
        assert!((r.y2 - (180.0 + 700.0 * 1.6 / 19.2)).abs() < 1e-9);
        assert!((r.y1 - (180.0 + 700.0 * 0.1 / 20.8)).abs() < 1e-9);
    }

    /// A truck beside the camera whose box crosses the camera plane, as in
    /// KITTI frame 000301 (line 2): z = -0.16, 16.44 m long, heading along z.
    fn crossing_truck() -> Box3d {
        Box3d {
            h: 4.05,
            w: 2.5,
            l: 16.44,
            x: -3.53,
            y: 1.58,
            z: -0.16,
            ry: -1.58,
        }
    }

    #[test]
    fn a_box_crossing_the_camera_plane_is_cut_at_the_near_plane() {
        let cam = Camera::from_row_major(&P2_000000, Divisor::Homogeneous);
        let b = crossing_truck();
        let pb = project_box(&b, &cam, 1242, 375, ClipMode::Hull, DEFAULT_NEAR_PLANE);
        assert!(pb.near_clipped);
        assert_eq!(pb.status, ProjectionStatus::ClippedToImage);
        let r = pb.rect.unwrap();
        // The annotation is 25.62 0.00 401.93 375.00 (on a 1242x375 image);
        // the left side of the truck reaches the image's left edge and it
        // spans the full image height.
        assert_eq!((r.x1, r.y1, r.y2), (0.0, 0.0, 374.0));
        assert!((r.x2 - 401.93).abs() < 2.0, "x2 = {}", r.x2);

        // Naive 1 (mmdetection3d, MonoCon): drop corners behind the camera.
        let corners = box_corners(&b);
        let front: Vec<[f64; 2]> = corners
            .iter()
            .filter(|c| c.z > 0.0)
            .map(|c| cam.project(c))
            .collect();
        let dropped = Rect::bounding(&front)
            .unwrap()
            .clamp_to(&image_rect(1242, 375))
            .unwrap();
        // Only the far end survives: the box loses its left 183 px and its
        // bottom 55 px.
        assert!(dropped.x1 > 150.0, "naive drop x1 = {}", dropped.x1);
        assert!(dropped.y2 < 330.0, "naive drop y2 = {}", dropped.y2);

        // Naive 2 (MonoDLE, OpenPCDet): project every corner anyway; the
        // ones behind the camera land mirrored, at nonsense coordinates.
        let all: Vec<[f64; 2]> = corners.iter().map(|c| cam.project(c)).collect();
        let raw = Rect::bounding(&all).unwrap();
        // The corners behind the camera are mirrored to the right half of
        // the image, far from the truck on the left.
        assert!(raw.x2 > 900.0, "naive all: {raw:?}");
    }

    #[test]
    fn a_box_entirely_behind_the_camera_has_no_2d_box() {
        let cam = pinhole(700.0, 600.0, 180.0);
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 0.0,
            y: 1.6,
            z: -10.0,
            ry: 0.3,
        };
        let pb = project_box(&b, &cam, 1242, 375, ClipMode::Hull, DEFAULT_NEAR_PLANE);
        assert_eq!(pb.status, ProjectionStatus::BehindCamera);
        assert!(pb.rect.is_none());
    }

    #[test]
    fn a_box_beside_the_image_is_outside() {
        let cam = pinhole(700.0, 600.0, 180.0);
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 40.0,
            y: 1.6,
            z: 5.0,
            ry: 0.0,
        };
        let pb = project_box(&b, &cam, 1242, 375, ClipMode::Clamp, DEFAULT_NEAR_PLANE);
        assert_eq!(pb.status, ProjectionStatus::OutsideImage);
        assert!(pb.unclipped.unwrap().x1 > 1241.0);
    }

    #[test]
    fn clip_modes_differ_for_a_truncated_box() {
        let cam = pinhole(700.0, 600.0, 180.0);
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 8.0,
            y: 1.6,
            z: 6.0,
            ry: 0.8,
        };
        let hull = project_box(&b, &cam, 1242, 375, ClipMode::Hull, DEFAULT_NEAR_PLANE)
            .rect
            .unwrap();
        let clamp = project_box(&b, &cam, 1242, 375, ClipMode::Clamp, DEFAULT_NEAR_PLANE)
            .rect
            .unwrap();
        let none = project_box(&b, &cam, 1242, 375, ClipMode::None, DEFAULT_NEAR_PLANE)
            .rect
            .unwrap();
        assert!(none.x2 > 1241.0);
        assert_eq!(clamp.x2, 1241.0);
        // The hull can only be tighter than the clamped bounds.
        assert!(hull.x1 >= clamp.x1 && hull.y1 >= clamp.y1 - 1e-9 && hull.y2 <= clamp.y2 + 1e-9);
    }
}
