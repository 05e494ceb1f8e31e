//! The fix-boxes repair of one label: the 2D box of its projected 3D box,
//! rounded to the two decimals KITTI writes, or why the annotated box is
//! kept. `fix-boxes` writes it, `show` draws it, one rule for both.

use serde::{Deserialize, Serialize};

use crate::geometry::projection::{project_box, Camera, ClipMode, ProjectionStatus};
use crate::geometry::Rect;
use crate::kitti::label::format_coord;
use crate::kitti::Label;

/// What a fix-boxes run does to each box: the projection, the fit into
/// the image and the near plane (`fix-boxes --projection --clip --near`;
/// `Default` is fix-boxes without flags).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixConfig {
    pub divisor: crate::geometry::projection::Divisor,
    pub clip: ClipMode,
    pub near: f64,
}

impl Default for FixConfig {
    fn default() -> Self {
        FixConfig {
            divisor: crate::geometry::projection::Divisor::Homogeneous,
            clip: ClipMode::Hull,
            near: crate::geometry::projection::DEFAULT_NEAR_PLANE,
        }
    }
}

/// Which 2D box of an object a computation takes: the annotated one, or
/// the box of the projected 3D box (the repair below, or its unrounded
/// fit in `targets`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoxSource {
    /// The 2D box of the projected 3D box.
    Projected,
    /// The annotated 2D box of the label.
    Annotated,
}

crate::value_names!(BoxSource {
    "projected" => BoxSource::Projected;
    "annotated" => BoxSource::Annotated;
});

impl BoxSource {
    pub fn as_str(&self) -> &'static str {
        match self {
            BoxSource::Projected => "projected",
            BoxSource::Annotated => "annotated",
        }
    }
}

/// What the repair did with one object line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FixStatus {
    /// A new box was fitted; the projection's status says how.
    Fitted(ProjectionStatus),
    /// A dimension is not positive: there is no 3D box to project.
    KeptInvalidBox,
    /// The line has an error of `validate` (a value out of range, ...):
    /// it is not rewritten (see `kitti::checks::object_errors`).
    KeptInvalidLabel,
    /// Every corner is behind the near plane.
    KeptBehindCamera,
    /// Nothing of the projected box is inside the image.
    KeptOutsideImage,
}

impl FixStatus {
    /// The name in fix-boxes' report and summary.
    pub fn as_str(&self) -> &'static str {
        match self {
            FixStatus::Fitted(status) => status.as_str(),
            FixStatus::KeptInvalidBox => "kept_invalid_box",
            FixStatus::KeptInvalidLabel => "kept_invalid_label",
            FixStatus::KeptBehindCamera => "kept_behind_camera",
            FixStatus::KeptOutsideImage => "kept_outside_image",
        }
    }
}

/// The repair of one object line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxFix {
    /// The new box as written (two decimals), `None` when the annotated
    /// box is kept.
    pub rect: Option<Rect>,
    pub status: FixStatus,
    /// Whether the 3D box crossed the near plane and was cut there.
    pub near_clipped: bool,
}

/// A coordinate as it reads back from the label file: rounded to two
/// decimals exactly as [`format_coord`] writes it.
fn as_written(v: f64) -> f64 {
    format_coord(v)
        .parse()
        .expect("format_coord writes a number")
}

/// The new 2D box of `label`: its 3D box projected with `cam`, near-plane
/// clipped at `near` metres and fitted into the `image` (width, height) by
/// `mode`.
pub fn fix_box(
    label: &Label,
    cam: &Camera,
    image: (u32, u32),
    mode: ClipMode,
    near: f64,
) -> BoxFix {
    let b = label.box3d();
    if !b.has_volume() {
        return BoxFix {
            rect: None,
            status: FixStatus::KeptInvalidBox,
            near_clipped: false,
        };
    }
    let pb = project_box(&b, cam, image.0, image.1, mode, near);
    let (rect, status) = match (pb.rect, pb.status) {
        (Some(r), status) => (
            Some(Rect::new(
                as_written(r.x1),
                as_written(r.y1),
                as_written(r.x2),
                as_written(r.y2),
            )),
            FixStatus::Fitted(status),
        ),
        (None, ProjectionStatus::BehindCamera) => (None, FixStatus::KeptBehindCamera),
        (None, _) => (None, FixStatus::KeptOutsideImage),
    };
    BoxFix {
        rect,
        status,
        near_clipped: pb.near_clipped,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::projection::Divisor;
    use crate::kitti::label::{parse_labels, ScoreField};

    fn label(line: &str) -> Label {
        let f = parse_labels(line.as_bytes().to_vec(), ScoreField::Optional);
        let label = f.objects().next().expect("a parsable line").1.clone();
        label
    }

    fn camera() -> Camera {
        // KITTI 000000's P2.
        Camera::from_row_major(
            &[
                7.070493e2,
                0.0,
                6.040814e2,
                4.575831e1,
                0.0,
                7.070493e2,
                1.805066e2,
                -3.454157e-1,
                0.0,
                0.0,
                1.0,
                4.981016e-3,
            ],
            Divisor::Homogeneous,
        )
    }

    #[test]
    fn a_visible_car_gets_a_box_rounded_as_written() {
        let l = label("Car 0 0 0 1 1 2 2 1.5 1.6 3.9 1.0 1.7 20.0 0.0");
        let fix = fix_box(&l, &camera(), (1242, 375), ClipMode::Hull, 0.1);
        let r = fix.rect.expect("a box");
        assert_eq!(fix.status, FixStatus::Fitted(ProjectionStatus::Inside));
        assert!(!fix.near_clipped);
        for v in [r.x1, r.y1, r.x2, r.y2] {
            assert_eq!(format_coord(v).parse::<f64>().unwrap(), v);
        }
        // The box contains the projected bottom centre.
        let [u, v] = camera().project(&l.box3d().bottom_centre());
        assert!(r.x1 < u && u < r.x2 && r.y1 < v && v <= r.y2 + 0.01);
    }

    #[test]
    fn boxes_without_volume_or_visibility_are_kept_with_their_reason() {
        let cam = camera();
        let flat = label("Car 0 0 0 1 1 2 2 -1 1.6 3.9 1.0 1.7 20.0 0.0");
        let behind = label("Car 0 0 0 1 1 2 2 1.5 1.6 3.9 1.0 1.7 -20.0 0.0");
        let aside = label("Car 0 0 0 1 1 2 2 1.5 1.6 3.9 80.0 1.7 5.0 0.0");
        let status = |l: &Label| fix_box(l, &cam, (1242, 375), ClipMode::Hull, 0.1);
        assert_eq!(status(&flat).status.as_str(), "kept_invalid_box");
        assert_eq!(status(&behind).status.as_str(), "kept_behind_camera");
        assert_eq!(status(&aside).status.as_str(), "kept_outside_image");
        assert!(status(&aside).rect.is_none());
    }
}
