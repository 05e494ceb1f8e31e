//! Error analysis with ground-truth substitution (`eval --oracle`), as
//! CenterNet's and the seed paper's "w/ gt Depth", "w/ gt Dim" tables:
//! each detection paired one-to-one with an object of its class (2D IoU at
//! least 0.5, greedy: [`super::pairing::iou_pairs`]) takes one field from
//! that object; unpaired detections stay as they are. The AP is then
//! recomputed as usual.

use super::pairing::{iou_pairs, MIN_PAIR_IOU};
use super::{Detection, Frame};
use crate::kitti::ObjectClass;

/// What a paired detection takes from its object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OracleField {
    /// The depth: the 3D centre slides along its viewing ray through the
    /// colour camera's centre to the object's z, so its projection in the
    /// image stays where it was.
    Depth,
    /// h, w and l.
    Dims,
    /// rotation_y and alpha.
    Heading,
    /// x, y and z.
    Location,
}

crate::value_names!(OracleField {
    "depth" => OracleField::Depth;
    "dims" => OracleField::Dims;
    "heading" => OracleField::Heading;
    "location" => OracleField::Location;
});

impl OracleField {
    pub const ALL: [OracleField; 4] = [
        OracleField::Depth,
        OracleField::Dims,
        OracleField::Heading,
        OracleField::Location,
    ];

    /// The name in `--oracle` and in the JSON.
    pub fn key(self) -> &'static str {
        match self {
            OracleField::Depth => "depth",
            OracleField::Dims => "dims",
            OracleField::Heading => "heading",
            OracleField::Location => "location",
        }
    }
}

/// `point` (camera-0 rectified coordinates) moved along the ray from
/// `eye` through it until its z is `z`; `None` when the point is not in
/// front of the eye (no ray forward to slide along).
pub fn slide_along_ray(point: [f64; 3], eye: [f64; 3], z: f64) -> Option<[f64; 3]> {
    let dz = point[2] - eye[2];
    if dz <= 0.0 || z <= eye[2] {
        return None;
    }
    let s = (z - eye[2]) / dz;
    Some([
        eye[0] + s * (point[0] - eye[0]),
        eye[1] + s * (point[1] - eye[1]),
        // Exactly the object's depth, whatever the rounding of s.
        z,
    ])
}

/// The detections of `frame` with `field` taken from their paired objects.
/// `eye`: the colour camera's centre in the labels' frame (`-offset` of
/// [`crate::kitti::Calib::p2_offset`]); needed for [`OracleField::Depth`]
/// only (without it the depth is left as it is).
pub fn substitute(
    frame: &Frame,
    classes: &[ObjectClass],
    field: OracleField,
    eye: Option<[f64; 3]>,
) -> Vec<Detection> {
    let pairs = iou_pairs(
        &frame.ground_truth,
        &frame.detections,
        classes,
        MIN_PAIR_IOU,
    );
    let mut out = frame.detections.clone();
    for (g, d) in pairs.iter().enumerate() {
        let Some(d) = *d else { continue };
        let truth = &frame.ground_truth[g];
        let det = &mut out[d];
        let t = &truth.box3d;
        let b = &mut det.box3d;
        match field {
            OracleField::Dims => {
                b.h = t.h;
                b.w = t.w;
                b.l = t.l;
            }
            OracleField::Heading => {
                b.ry = t.ry;
                det.alpha = truth.alpha;
            }
            OracleField::Location => {
                b.x = t.x;
                b.y = t.y;
                b.z = t.z;
            }
            OracleField::Depth => {
                let Some(eye) = eye else { continue };
                let c = b.centre();
                if let Some([x, y, z]) = slide_along_ray([c.x, c.y, c.z], eye, t.z) {
                    b.x = x;
                    // The label's y is the bottom face, h/2 below the centre.
                    b.y = y + b.h / 2.0;
                    b.z = z;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::GroundTruth;
    use crate::geometry::projection::Divisor;
    use crate::geometry::{Box3d, Camera, Rect};
    use nalgebra::Vector3;

    const P2: [f64; 12] = [
        721.5377,
        0.0,
        609.5593,
        44.85728,
        0.0,
        721.5377,
        172.854,
        0.2163791,
        0.0,
        0.0,
        1.0,
        0.002745884,
    ];

    fn eye() -> [f64; 3] {
        let calib = crate::kitti::Calib {
            p: [None, None, Some(P2), None],
            ..Default::default()
        };
        calib.p2_offset().unwrap().map(|v| -v)
    }

    #[test]
    fn sliding_along_the_ray_keeps_the_projection() {
        let cam = Camera::from_row_major(&P2, Divisor::Homogeneous);
        let p = [2.5, 1.1, 23.0];
        let q = slide_along_ray(p, eye(), 20.0).unwrap();
        assert_eq!(q[2], 20.0);
        let a = cam.project(&Vector3::new(p[0], p[1], p[2]));
        let b = cam.project(&Vector3::new(q[0], q[1], q[2]));
        assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
        // Along the ray: the eye, p and q are collinear.
        let e = eye();
        let u = [p[0] - e[0], p[1] - e[1], p[2] - e[2]];
        let v = [q[0] - e[0], q[1] - e[1], q[2] - e[2]];
        let cross = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        assert!(cross.iter().all(|c| c.abs() < 1e-9));
        assert_eq!(slide_along_ray([0.0, 0.0, -1.0], e, 10.0), None);
    }

    fn frame() -> Frame {
        let truth = GroundTruth {
            class: ObjectClass::CAR,
            lidar_points: None,
            bbox: Rect::new(500.0, 150.0, 700.0, 250.0),
            alpha: -0.4,
            truncation: 0.0,
            occlusion: 0,
            box3d: Box3d {
                h: 1.5,
                w: 1.6,
                l: 4.0,
                x: 3.0,
                y: 1.75,
                z: 20.0,
                ry: -0.25,
            },
        };
        let paired = Detection {
            class: Some(ObjectClass::CAR),
            bbox: Rect::new(505.0, 152.0, 702.0, 251.0),
            alpha: 0.3,
            box3d: Box3d {
                h: 1.4,
                w: 1.7,
                l: 3.6,
                x: 3.4,
                y: 1.9,
                z: 23.0,
                ry: 0.5,
            },
            score: 0.9,
        };
        let mut far = paired.clone();
        far.bbox = Rect::new(0.0, 0.0, 50.0, 50.0);
        Frame {
            ground_truth: vec![truth],
            detections: vec![paired, far],
        }
    }

    #[test]
    fn each_field_comes_from_the_paired_object_and_unpaired_detections_stay() {
        let f = frame();
        let classes = [ObjectClass::CAR];
        let t = f.ground_truth[0].box3d;
        let d = f.detections[0].box3d;
        let dims = substitute(&f, &classes, OracleField::Dims, None);
        assert_eq!(
            (dims[0].box3d.h, dims[0].box3d.w, dims[0].box3d.l),
            (t.h, t.w, t.l)
        );
        assert_eq!((dims[0].box3d.x, dims[0].box3d.z), (d.x, d.z));
        assert_eq!(dims[1], f.detections[1]);
        let heading = substitute(&f, &classes, OracleField::Heading, None);
        assert_eq!((heading[0].box3d.ry, heading[0].alpha), (t.ry, -0.4));
        let loc = substitute(&f, &classes, OracleField::Location, None);
        assert_eq!(
            (loc[0].box3d.x, loc[0].box3d.y, loc[0].box3d.z),
            (t.x, t.y, t.z)
        );
        assert_eq!(loc[0].box3d.h, d.h);
        let depth = substitute(&f, &classes, OracleField::Depth, Some(eye()));
        let b = depth[0].box3d;
        assert_eq!(b.z, t.z);
        // The centre's projection is unchanged; h, ry stay the detection's.
        let cam = Camera::from_row_major(&P2, Divisor::Homogeneous);
        let (before, after) = (cam.project(&d.centre()), cam.project(&b.centre()));
        assert!((before[0] - after[0]).abs() < 1e-9 && (before[1] - after[1]).abs() < 1e-9);
        assert_eq!((b.h, b.ry), (d.h, d.ry));
        assert_eq!(depth[1], f.detections[1]);
        // Another class pairs with nothing.
        assert_eq!(substitute(&f, &[], OracleField::Dims, None), f.detections);
    }
}
