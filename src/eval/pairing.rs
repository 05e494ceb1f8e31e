//! One-to-one pairing of a frame's ground-truth objects with its
//! detections, outside the devkit's matching: the greedy assignment that
//! `depth-eval` reads the predicted depths from and `eval --oracle` copies
//! the ground truth's fields along.
//!
//! Greedy by affinity over the whole frame: the best pair of all is taken,
//! then the best among the objects and detections still free, and so on;
//! ties go to the lower object index, then the lower detection index, so
//! the result does not depend on sort stability.

use crate::geometry::Camera;
use crate::kitti::ObjectClass;

use super::overlap::{image_overlap, Normalise};
use super::{Detection, GroundTruth};

/// The 2D IoU a pair needs in [`iou_pairs`] by default (`--match iou2d`).
pub const MIN_PAIR_IOU: f64 = 0.5;

/// For every object, the detection paired with it. `affinity(g, d)`: how
/// well detection `d` fits object `g`, higher is better, `None` when the
/// pair is not allowed.
pub fn greedy_pairs(
    n_gt: usize,
    n_det: usize,
    affinity: impl Fn(usize, usize) -> Option<f64>,
) -> Vec<Option<usize>> {
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for g in 0..n_gt {
        for d in 0..n_det {
            if let Some(a) = affinity(g, d) {
                candidates.push((a, g, d));
            }
        }
    }
    candidates.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut of_gt = vec![None; n_gt];
    let mut det_used = vec![false; n_det];
    for (_, g, d) in candidates {
        if of_gt[g].is_none() && !det_used[d] {
            of_gt[g] = Some(d);
            det_used[d] = true;
        }
    }
    of_gt
}

/// Objects of `classes` paired with same-class detections by 2D IoU (at
/// least `min_iou`), greedy by IoU. Objects of other classes stay
/// unpaired.
pub fn iou_pairs(
    gt: &[GroundTruth],
    det: &[Detection],
    classes: &[ObjectClass],
    min_iou: f64,
) -> Vec<Option<usize>> {
    greedy_pairs(gt.len(), det.len(), |g, d| {
        let (o, x) = (&gt[g], &det[d]);
        if !classes.contains(&o.class) || x.class != Some(o.class) {
            return None;
        }
        let iou = image_overlap(&x.bbox, &o.bbox, Normalise::Union);
        (iou >= min_iou).then_some(iou)
    })
}

/// Objects of `classes` paired with the same-class detection whose
/// projected 3D centre lies within the object's 2D box and is nearest to
/// the object's own projected 3D centre (`--match centre`), greedy by that
/// distance. Boxes centred at or behind the camera plane take no part.
pub fn centre_pairs(
    gt: &[GroundTruth],
    det: &[Detection],
    classes: &[ObjectClass],
    cam: &Camera,
) -> Vec<Option<usize>> {
    let project = |b: &crate::geometry::Box3d| {
        let c = b.centre();
        (c.z > 0.0).then(|| cam.project(&c))
    };
    let gt_centres: Vec<Option<[f64; 2]>> = gt.iter().map(|g| project(&g.box3d)).collect();
    let det_centres: Vec<Option<[f64; 2]>> = det.iter().map(|d| project(&d.box3d)).collect();
    greedy_pairs(gt.len(), det.len(), |g, d| {
        let (o, x) = (&gt[g], &det[d]);
        if !classes.contains(&o.class) || x.class != Some(o.class) {
            return None;
        }
        let (own, [u, v]) = (gt_centres[g]?, det_centres[d]?);
        let b = &o.bbox;
        let inside = u >= b.x1 && u <= b.x2 && v >= b.y1 && v <= b.y2;
        inside.then(|| -((u - own[0]).powi(2) + (v - own[1]).powi(2)).sqrt())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::projection::Divisor;
    use crate::geometry::{Box3d, Rect};

    fn gt(class: ObjectClass, bbox: Rect, z: f64) -> GroundTruth {
        GroundTruth {
            class,
            lidar_points: None,
            bbox,
            alpha: 0.0,
            truncation: 0.0,
            occlusion: 0,
            box3d: Box3d {
                h: 1.5,
                w: 1.6,
                l: 4.0,
                x: 0.0,
                y: 1.7,
                z,
                ry: 0.0,
            },
        }
    }

    fn det(class: ObjectClass, bbox: Rect, z: f64) -> Detection {
        let g = gt(class, bbox, z);
        Detection {
            class: Some(class),
            bbox: g.bbox,
            alpha: 0.0,
            box3d: g.box3d,
            score: 1.0,
        }
    }

    #[test]
    fn greedy_takes_the_best_pair_first_and_uses_each_detection_once() {
        // Object 0 fits detection 0 (0.6) and 1 (0.9); object 1 fits only
        // detection 1 (0.8). Greedy: (0, 1) at 0.9 first, then object 1 has
        // nothing left, object 0 is done.
        let table = [[Some(0.6), Some(0.9)], [None, Some(0.8)]];
        let pairs = greedy_pairs(2, 2, |g, d| table[g][d]);
        assert_eq!(pairs, vec![Some(1), None]);
    }

    #[test]
    fn ties_go_to_the_lower_indices() {
        let pairs = greedy_pairs(2, 2, |_, _| Some(0.7));
        assert_eq!(pairs, vec![Some(0), Some(1)]);
    }

    #[test]
    fn iou_pairs_need_the_class_and_half_the_union() {
        let a = Rect::new(0.0, 0.0, 100.0, 100.0);
        // IoU of [0,100] with [0,50] x [0,100]: 0.5 exactly (kept); with
        // [0,40]: 0.4 (not kept).
        let half = Rect::new(0.0, 0.0, 50.0, 100.0);
        let less = Rect::new(0.0, 0.0, 40.0, 100.0);
        let g = [gt(ObjectClass::CAR, a, 10.0)];
        let classes = [ObjectClass::CAR];
        assert_eq!(
            iou_pairs(&g, &[det(ObjectClass::CAR, half, 10.0)], &classes, 0.5),
            vec![Some(0)]
        );
        assert_eq!(
            iou_pairs(&g, &[det(ObjectClass::CAR, less, 10.0)], &classes, 0.5),
            vec![None]
        );
        assert_eq!(
            iou_pairs(&g, &[det(ObjectClass::PEDESTRIAN, a, 10.0)], &classes, 0.5),
            vec![None]
        );
        assert_eq!(
            iou_pairs(&g, &[det(ObjectClass::CAR, a, 10.0)], &[], 0.5),
            vec![None]
        );
    }

    #[test]
    fn centre_pairs_take_the_nearest_projected_centre_inside_the_box() {
        let p = [
            700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 180.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let cam = Camera::from_row_major(&p, Divisor::Homogeneous);
        // The object's centre (0, 0.95, 20) projects to (600, 213.25).
        let g = [gt(
            ObjectClass::CAR,
            Rect::new(560.0, 180.0, 640.0, 240.0),
            20.0,
        )];
        let mut near = det(ObjectClass::CAR, Rect::new(0.0, 0.0, 1.0, 1.0), 20.0);
        near.box3d.x = 0.2; // u = 607
        let mut nearer = near.clone();
        nearer.box3d.x = 0.1; // u = 603.5
        let mut outside = near.clone();
        outside.box3d.x = 3.0; // u = 705, outside the box
        let classes = [ObjectClass::CAR];
        let dets = [near.clone(), nearer, outside.clone()];
        assert_eq!(centre_pairs(&g, &dets, &classes, &cam), vec![Some(1)]);
        assert_eq!(centre_pairs(&g, &[outside], &classes, &cam), vec![None]);
    }
}
