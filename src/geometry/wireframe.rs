//! A 3D box as lines to draw: its 12 edges cut at the near plane and
//! projected, the front face marked, and its footprint on the ground.

use nalgebra::Vector3;

use super::box3d::{box_corners, Box3d, BOX_EDGES};
use super::projection::Camera;

/// The front face's corners in drawing order (the `+l/2` side the heading
/// points to).
pub const FRONT_FACE: [usize; 4] = [0, 1, 5, 4];

/// The front face's diagonals, drawn as a cross to mark it.
pub const FRONT_DIAGONALS: [(usize, usize); 2] = [(0, 5), (1, 4)];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeKind {
    /// An edge that is not on the front face.
    Edge,
    /// An edge of the front face.
    Front,
    /// A diagonal of the front face.
    FrontDiagonal,
}

/// One line of a projected wireframe, in image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedEdge {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub kind: EdgeKind,
}

/// The part of segment `a`-`b` with `z >= near`, `None` when it is wholly
/// behind the near plane.
pub fn clip_to_near(
    a: Vector3<f64>,
    b: Vector3<f64>,
    near: f64,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    match (a.z >= near, b.z >= near) {
        (true, true) => Some((a, b)),
        (false, false) => None,
        (a_in, _) => {
            let t = (near - a.z) / (b.z - a.z);
            let mut q = a + (b - a) * t;
            q.z = near;
            Some(if a_in { (a, q) } else { (q, b) })
        }
    }
}

fn is_front(i: usize, j: usize) -> bool {
    FRONT_FACE.contains(&i) && FRONT_FACE.contains(&j)
}

/// The box's edges and front diagonals, each cut at the near plane (so a
/// box crossing the camera plane is drawn up to it, never mirrored) and
/// projected. Edges wholly behind the near plane are left out.
pub fn project_wireframe(b: &Box3d, cam: &Camera, near: f64) -> Vec<ProjectedEdge> {
    let corners = box_corners(b);
    let edges = BOX_EDGES.iter().map(|&(i, j)| {
        let kind = if is_front(i, j) {
            EdgeKind::Front
        } else {
            EdgeKind::Edge
        };
        (i, j, kind)
    });
    let diagonals = FRONT_DIAGONALS
        .iter()
        .map(|&(i, j)| (i, j, EdgeKind::FrontDiagonal));
    edges
        .chain(diagonals)
        .filter_map(|(i, j, kind)| {
            let (p, q) = clip_to_near(corners[i], corners[j], near)?;
            Some(ProjectedEdge {
                a: cam.project(&p),
                b: cam.project(&q),
                kind,
            })
        })
        .collect()
}

/// The ground footprint `(x, z)` of corners 0..3; the side from corner 0
/// to corner 1 is the front.
pub fn footprint(b: &Box3d) -> [[f64; 2]; 4] {
    let c = box_corners(b);
    std::array::from_fn(|i| [c[i].x, c[i].z])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::projection::Divisor;

    fn pinhole() -> Camera {
        Camera::from_row_major(
            &[
                700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 180.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            Divisor::Homogeneous,
        )
    }

    fn car(z: f64) -> Box3d {
        Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 0.0,
            y: 1.75,
            z,
            ry: 0.0,
        }
    }

    #[test]
    fn a_box_in_front_has_12_edges_4_on_the_front_and_2_diagonals() {
        let e = project_wireframe(&car(20.0), &pinhole(), 0.1);
        assert_eq!(e.len(), 14);
        let count = |k| e.iter().filter(|x| x.kind == k).count();
        assert_eq!(count(EdgeKind::Front), 4);
        assert_eq!(count(EdgeKind::FrontDiagonal), 2);
        assert_eq!(count(EdgeKind::Edge), 8);
        // ry = 0: the front (+l/2) side is at x = +2 m. Its bottom edge runs
        // from corner 0 (2, 1.75, 20.8) to corner 1 (2, 1.75, 19.2).
        let front_bottom = e[0];
        assert_eq!(front_bottom.kind, EdgeKind::Front);
        let u = |x: f64, z: f64| 600.0 + 700.0 * x / z;
        let v = |y: f64, z: f64| 180.0 + 700.0 * y / z;
        assert!((front_bottom.a[0] - u(2.0, 20.8)).abs() < 1e-9);
        assert!((front_bottom.a[1] - v(1.75, 20.8)).abs() < 1e-9);
        assert!((front_bottom.b[0] - u(2.0, 19.2)).abs() < 1e-9);
        // Every front line lies right of every rear corner.
        for x in e.iter().filter(|x| x.kind != EdgeKind::Edge) {
            assert!(x.a[0] > 600.0 && x.b[0] > 600.0);
        }
    }

    #[test]
    fn edges_crossing_the_near_plane_are_cut_there() {
        let (a, b) = (Vector3::new(0.0, 0.0, -1.0), Vector3::new(2.0, 0.0, 3.0));
        let (p, q) = clip_to_near(a, b, 1.0).unwrap();
        // z goes from -1 to 3: it crosses z = 1 halfway.
        assert!((p - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-12);
        assert_eq!(q, b);
        let (p, q) = clip_to_near(b, a, 1.0).unwrap();
        assert_eq!(p, b);
        assert!((q - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-12);
        assert!(clip_to_near(a, a, 1.0).is_none());

        // A car at z = 1 heading towards the camera (ry = pi/2 points the
        // length along -z): its front face (z = -1) is behind the near
        // plane and dropped with its diagonals, the rear face (z = 3) is
        // kept, the four edges along z are cut at z = 0.1.
        let c = Box3d {
            ry: std::f64::consts::FRAC_PI_2,
            ..car(1.0)
        };
        let e = project_wireframe(&c, &pinhole(), 0.1);
        assert_eq!(e.len(), 8);
        assert!(e.iter().all(|x| x.kind == EdgeKind::Edge));
        for x in &e {
            assert!(x.a.iter().chain(&x.b).all(|v| v.is_finite()));
        }
        // The cut ends project from z = 0.1: far out, but on the correct
        // side (bottom points below the image centre row).
        assert!(e.iter().any(|x| x.a[1] > 180.0 + 700.0 * 1.75 / 0.1 - 1e-6));
    }

    #[test]
    fn footprint_is_the_bottom_face_with_the_front_first() {
        let f = footprint(&car(20.0));
        assert_eq!(f[0], [2.0, 20.8]);
        assert_eq!(f[1], [2.0, 19.2]);
        assert_eq!(f[2], [-2.0, 19.2]);
        assert_eq!(f[3], [-2.0, 20.8]);
    }
}
