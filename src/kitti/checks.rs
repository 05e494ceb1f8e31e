//! The per-object checks of `validate`: value ranges, box order and
//! bounds, depth, alpha against rotation_y, and the misalignment of the
//! annotated box with the projected 3D box. Pure: problems come back
//! with their line and field, and the caller places them in their file.
//!
//! The errors among them also decide which objects the other commands may
//! use ([`object_errors`]): `targets`, `fix-boxes`, `stats` and `show` skip
//! an object `validate` calls an error, with its reason.

use crate::geometry::angles::{alpha_from_ry, angle_diff};
use crate::geometry::box_corners;
use crate::geometry::iou::iou_2d;
use crate::geometry::projection::{project_box, Camera, ClipMode, ProjectionStatus};
use crate::geometry::Rect;
use crate::kitti::Label;
use crate::limits::num;
use crate::problem::LineProblem;

/// Per-object thresholds.
#[derive(Debug, Clone, Copy)]
pub struct ObjectChecks {
    pub alpha_tolerance: f64,
    pub min_iou: f64,
    pub near: f64,
}

impl Default for ObjectChecks {
    /// `validate`'s defaults.
    fn default() -> Self {
        ObjectChecks {
            alpha_tolerance: 0.2,
            min_iou: 0.5,
            near: crate::geometry::projection::DEFAULT_NEAR_PLANE,
        }
    }
}

/// Bounds slack: the canvas bound is W - 1 in the annotations but W in some
/// tools, so a box up to a pixel past W - 1 is a warning, not an error (and
/// not even a warning for a detection, `kitti::results`).
pub const BOUND_SLACK: f64 = 1.0;
/// KITTI writes angles with two decimals, so |angle| may exceed pi by 0.005.
const ANGLE_SLACK: f64 = 0.01;

/// The errors of one object line (no warnings): what makes an object
/// unusable for every command. Empty for a usable object. The thresholds
/// of [`ObjectChecks`] only decide warnings, so none are needed here.
pub fn object_errors(label: &Label, line: usize, image: (u32, u32)) -> Vec<LineProblem> {
    let mut errors = check_object(label, line, image, None, &ObjectChecks::default());
    errors.retain(|p| p.severity == crate::problem::Severity::Error);
    errors
}

/// The edges of a 2D box outside the image, as `(field, value, largest
/// value, distance outside)`. KITTI's boxes are in pixel indices, so the
/// image spans `[0, width - 1] x [0, height - 1]`: that is where the
/// annotators' boxes are clipped. `validate` (labels) and the result-file
/// rules (`kitti::results`) both apply it.
pub fn outside_image(
    b: &Rect,
    image: (u32, u32),
) -> impl Iterator<Item = (&'static str, f64, f64, f64)> {
    let (w, h) = (image.0 as f64 - 1.0, image.1 as f64 - 1.0);
    [
        ("x1", b.x1, w),
        ("y1", b.y1, h),
        ("x2", b.x2, w),
        ("y2", b.y2, h),
    ]
    .into_iter()
    .filter_map(|(name, v, max)| {
        let over = (0.0 - v).max(v - max);
        (over > 0.0).then_some((name, v, max, over))
    })
}

/// Checks one object line against the ranges and the geometry. Pure: the
/// caller places the problems in their file.
pub fn check_object(
    label: &Label,
    line: usize,
    image: (u32, u32),
    camera: Option<&Camera>,
    checks: &ObjectChecks,
) -> Vec<LineProblem> {
    let mut out = Vec::new();
    let l = Some(line);
    let pi = std::f64::consts::PI + ANGLE_SLACK;
    let b = &label.bbox;
    if b.x1 > b.x2 {
        out.push(LineProblem::error(
            "box_order",
            l,
            Some("x1"),
            format!("x1 = {} is right of x2 = {}", num(b.x1), num(b.x2)),
        ));
    }
    if b.y1 > b.y2 {
        out.push(LineProblem::error(
            "box_order",
            l,
            Some("y1"),
            format!("y1 = {} is below y2 = {}", num(b.y1), num(b.y2)),
        ));
    }
    for (name, v, max, over) in outside_image(b, image) {
        let msg = format!(
            "{} is outside the image [0, {max}] ({}x{})",
            num(v),
            image.0,
            image.1
        );
        out.push(if over <= BOUND_SLACK {
            LineProblem::warning("box_bounds", l, Some(name), msg)
        } else {
            LineProblem::error("box_bounds", l, Some(name), msg)
        });
    }
    if label.is_dontcare() {
        return out;
    }
    if label.truncation_state {
        if ![0.0, 1.0, 2.0].contains(&label.truncated) {
            out.push(LineProblem::error(
                "range",
                l,
                Some("truncated"),
                format!(
                    "{} is not a truncation state 0, 1 or 2 (the profile writes states, not fractions)",
                    num(label.truncated)
                ),
            ));
        }
    } else if !(0.0..=1.0).contains(&label.truncated) {
        out.push(LineProblem::error(
            "range",
            l,
            Some("truncated"),
            format!(
                "{} is outside [0, 1] (-1 is only for DontCare)",
                num(label.truncated)
            ),
        ));
    }
    if !(0..=3).contains(&label.occluded) {
        out.push(LineProblem::error(
            "range",
            l,
            Some("occluded"),
            format!(
                "{} is not 0, 1, 2 or 3 (-1 is only for DontCare)",
                label.occluded
            ),
        ));
    }
    if label.two_d_only {
        // Its profile allows rows with a 2D box only: there is no 3D box
        // to check.
        return out;
    }
    for (name, v) in [("alpha", label.alpha), ("rotation_y", label.ry)] {
        if v.abs() > pi {
            out.push(LineProblem::error(
                "range",
                l,
                Some(name),
                format!("{} is outside [-pi, pi] (-10 is only for DontCare)", num(v)),
            ));
        }
    }
    let dims_ok = label.box3d().has_volume();
    for (name, v) in [("h", label.h), ("w", label.w), ("l", label.l)] {
        if v <= 0.0 {
            out.push(LineProblem::error(
                "range",
                l,
                Some(name),
                format!(
                    "dimension {} is not positive (-1 is only for DontCare)",
                    num(v)
                ),
            ));
        }
    }
    if label.z <= 0.0 {
        // KITTI has real, truncated objects whose bottom centre lies behind
        // the camera plane while the box reaches in front of it.
        let reaches_front = dims_ok && box_corners(&label.box3d()).iter().any(|c| c.z > 0.0);
        if reaches_front {
            out.push(LineProblem::warning(
                "depth",
                l,
                Some("z"),
                format!(
                    "z = {} is behind the camera plane; the box still reaches in front of it",
                    num(label.z)
                ),
            ));
        } else {
            out.push(LineProblem::error(
                "depth",
                l,
                Some("z"),
                format!(
                    "z = {} puts the whole object behind the camera",
                    num(label.z)
                ),
            ));
        }
    } else if label.alpha.abs() <= pi {
        let expected = alpha_from_ry(label.ry, label.x, label.z);
        let diff = angle_diff(label.alpha, expected);
        if diff > checks.alpha_tolerance {
            out.push(LineProblem::warning(
                "alpha",
                l,
                Some("alpha"),
                format!(
                    "alpha = {} but rotation_y - atan2(x, z) = {expected:.3} (difference {diff:.3} rad > {})",
                    label.alpha, checks.alpha_tolerance
                ),
            ));
        }
    }
    if let (Some(cam), true) = (camera, dims_ok) {
        if label.truncated == 0.0 && label.occluded == 0 && label.z > 0.0 {
            let projected = project_box(
                &label.box3d(),
                cam,
                image.0,
                image.1,
                ClipMode::Hull,
                checks.near,
            );
            if let Some(r) = projected.rect {
                let iou = iou_2d(b, &r);
                if iou < checks.min_iou {
                    out.push(LineProblem::warning(
                        "misaligned",
                        l,
                        Some("x1..y2"),
                        format!(
                            "annotated box and projected 3D box overlap with IoU {iou:.3} < {} (projected: {:.2} {:.2} {:.2} {:.2})",
                            checks.min_iou, r.x1, r.y1, r.x2, r.y2
                        ),
                    ));
                }
            } else if projected.status == ProjectionStatus::OutsideImage {
                // No overlap at all: IoU 0, the worst misalignment there is.
                out.push(LineProblem::warning(
                    "misaligned",
                    l,
                    Some("x1..y2"),
                    "the projected 3D box lies entirely outside the image (IoU 0 with the annotated box)",
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::label::{parse_labels, ScoreField};
    use crate::problem::Severity;

    const CHECKS: ObjectChecks = ObjectChecks {
        alpha_tolerance: 0.2,
        min_iou: 0.5,
        near: 0.1,
    };

    fn check(line: &str) -> Vec<(&'static str, Severity, Option<String>)> {
        let f = parse_labels(line.as_bytes().to_vec(), ScoreField::Optional);
        let (n, label) = f.objects().next().expect("parsable line");
        check_object(label, n, (1242, 375), None, &CHECKS)
            .into_iter()
            .map(|p| (p.check, p.severity, p.field))
            .collect()
    }

    #[test]
    fn a_real_label_and_a_dontcare_line_are_clean() {
        assert!(check("Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01").is_empty());
        assert!(check(
            "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10"
        )
        .is_empty());
    }

    #[test]
    fn sentinels_on_real_objects_are_range_errors() {
        let got = check("Car -1 -1 -10 503.89 169.71 590.61 190.13 -1 1 1 0 1 10 0");
        let fields: Vec<_> = got.iter().map(|g| g.2.clone().unwrap()).collect();
        assert_eq!(fields, vec!["truncated", "occluded", "alpha", "h"]);
    }

    #[test]
    fn box_order_and_bounds() {
        let got = check("Car 0 0 0 600 200 500 100 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(got.iter().filter(|g| g.0 == "box_order").count(), 2);
        let got = check("Car 0 0 0 -5 100 1241.5 200 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(got[0], ("box_bounds", Severity::Error, Some("x1".into())));
        assert_eq!(got[1], ("box_bounds", Severity::Warning, Some("x2".into())));
    }

    #[test]
    fn depth_behind_camera_is_an_error_unless_the_box_reaches_in_front() {
        let got = check("Car 0 0 0 1 1 2 2 1.5 1.6 4 0 1.6 -5 0");
        assert_eq!(got, vec![("depth", Severity::Error, Some("z".into()))]);
        // KITTI 000301 line 2: a truck crossing the camera plane.
        let got = check(
            "Truck 1.00 0 -0.04 25.62 0.00 401.93 374.00 4.05 2.50 16.44 -3.53 1.58 -0.16 -1.58",
        );
        assert_eq!(got, vec![("depth", Severity::Warning, Some("z".into()))]);
    }

    #[test]
    fn object_errors_are_the_errors_of_validate_only() {
        let errors = |line: &str| {
            let f = parse_labels(line.as_bytes().to_vec(), ScoreField::Optional);
            let (n, label) = f.objects().next().expect("parsable line");
            object_errors(label, n, (1242, 375))
                .into_iter()
                .map(|p| p.field.unwrap_or_default())
                .collect::<Vec<_>>()
        };
        // One range error per checked field: occluded -1, truncated -0.5, alpha 7,
        // rotation_y -9.
        assert_eq!(
            errors("Car -0.5 -1 7 600 150 700 250 1.5 1.6 4 0 1.6 20 -9"),
            ["truncated", "occluded", "alpha", "rotation_y"]
        );
        // A warning (alpha off by 1 rad) is not an error.
        assert!(errors("Car 0 0 1.0 600 150 700 250 1.5 1.6 4 0 1.6 20 0").is_empty());
        assert!(errors("Car 0 0 0 600 150 700 250 1.5 1.6 4 0 1.6 20 0").is_empty());
    }

    #[test]
    fn inconsistent_alpha_is_a_warning() {
        // Straight ahead alpha equals rotation_y; 1.0 vs 0.0 is far off.
        let got = check("Car 0 0 1.0 600 150 700 250 1.5 1.6 4 0 1.6 20 0");
        assert_eq!(
            got,
            vec![("alpha", Severity::Warning, Some("alpha".into()))]
        );
    }
}
