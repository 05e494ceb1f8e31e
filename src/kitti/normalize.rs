//! A frame of any profile written as plain KITTI (`kitti-prep normalize`),
//! for codebases that read only KITTI: classes mapped onto KITTI's, alpha
//! as read (recomputed where the profile marks it), angles wrapped,
//! truncation states as fractions, dimensions in KITTI's order, 15 fields,
//! 2D-only rows and classes without a KITTI counterpart as DontCare
//! regions, and full KITTI calibration files. Pure: bytes in, text and
//! counts out; the command does the files.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::geometry::ground::GroundPlane;
use crate::geometry::projection::Camera;
use crate::geometry::{box_corners, Box3d};
use crate::kitti::calib::KNOWN_KEYS;
use crate::kitti::label::{LabelFile, LineContent};
use crate::kitti::profile::DatasetProfile;
use crate::kitti::{Calib, ObjectClass};

/// What normalizing changed, summed over the frames (the `normalize.json`
/// map).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Changes {
    pub frames: usize,
    pub objects: usize,
    /// `"written -> KITTI"` for every name that changed, with its count.
    pub classes: BTreeMap<String, usize>,
    /// Names outside the vocabulary, written as DontCare regions.
    pub unknown_as_dontcare: BTreeMap<String, usize>,
    /// 2D-only rows written as DontCare regions.
    pub two_d_only_as_dontcare: usize,
    pub alpha_recomputed: usize,
    pub angles_wrapped: usize,
    /// Truncation states written as the fractions 0, 0.3 and 0.5 (the
    /// KITTI limits of easy, moderate and hard).
    pub truncation_states: usize,
    pub dimensions_reordered: usize,
    /// 16th fields left out (a score or lidar points in ground truth).
    pub extra_fields_dropped: usize,
    /// Calibration files completed with KITTI's keys.
    pub calibs_completed: usize,
    /// Images re-encoded as PNG.
    pub images_converted: usize,
    /// Frames whose camera's y axis pointed up (P2's fv < 0, SeaBird's
    /// KITTI-360 calibs), written with KITTI's y axis down.
    pub y_axis_flipped: usize,
}

impl Changes {
    pub fn add(&mut self, o: &Changes) {
        let merge = |a: &mut BTreeMap<String, usize>, b: &BTreeMap<String, usize>| {
            for (k, v) in b {
                *a.entry(k.clone()).or_default() += v;
            }
        };
        self.frames += o.frames;
        self.objects += o.objects;
        merge(&mut self.classes, &o.classes);
        merge(&mut self.unknown_as_dontcare, &o.unknown_as_dontcare);
        self.two_d_only_as_dontcare += o.two_d_only_as_dontcare;
        self.alpha_recomputed += o.alpha_recomputed;
        self.angles_wrapped += o.angles_wrapped;
        self.truncation_states += o.truncation_states;
        self.dimensions_reordered += o.dimensions_reordered;
        self.extra_fields_dropped += o.extra_fields_dropped;
        self.calibs_completed += o.calibs_completed;
        self.images_converted += o.images_converted;
        self.y_axis_flipped += o.y_axis_flipped;
    }
}

/// A number as written back: the shortest decimal that reads back as the
/// same `f64`, never `-0`.
fn num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        v.to_string()
    }
}

/// KITTI's DontCare line of a 2D box.
fn dont_care_line(b: &crate::geometry::Rect) -> String {
    format!(
        "DontCare -1 -1 -10 {} {} {} {} -1 -1 -1 -1000 -1000 -1000 -10",
        num(b.x1),
        num(b.y1),
        num(b.x2),
        num(b.y2)
    )
}

/// A truncation state as the fraction at its KITTI level's limit.
fn state_fraction(t: f64) -> f64 {
    match t {
        t if t <= 0.0 => 0.0,
        t if t <= 1.0 => 0.3,
        _ => 0.5,
    }
}

/// Whether a calibration's camera has its y axis up (fv < 0): KITTI
/// readers need it down.
pub fn y_axis_up(calib: &Calib) -> bool {
    calib.p[2].is_some_and(|p| p[5] < 0.0)
}

/// The label file of a frame as KITTI writes it, and what changed. Lines
/// the reader could not parse are left out (the reader reported them).
/// `flip_y`: the frame's y axis points up ([`y_axis_up`]); the bottom
/// centre is written in KITTI's y-down frame (`y' = h - y`: the label's y
/// is then the top).
pub fn normalize_labels(
    file: &LabelFile,
    profile: &DatasetProfile,
    flip_y: bool,
) -> (String, Changes) {
    let mut c = Changes {
        frames: 1,
        y_axis_flipped: usize::from(flip_y),
        ..Changes::default()
    };
    c.alpha_recomputed = file.notes.alpha_recomputed;
    c.angles_wrapped = file.notes.ry_wrapped;
    let mut out = String::new();
    for line in &file.lines {
        let LineContent::Object { label: l, .. } = &line.content else {
            continue;
        };
        c.objects += 1;
        c.extra_fields_dropped += usize::from(l.score.is_some() || l.lidar_points.is_some());
        let kitti = l
            .class
            .and_then(|k| profile.class(k))
            .map(|conv| conv.kitti);
        let text = match kitti {
            _ if l.two_d_only => {
                c.two_d_only_as_dontcare += 1;
                dont_care_line(&l.bbox)
            }
            None => {
                *c.unknown_as_dontcare
                    .entry(l.class_name.clone())
                    .or_default() += 1;
                dont_care_line(&l.bbox)
            }
            Some(k) if k == ObjectClass::DONT_CARE => {
                if l.class != Some(ObjectClass::DONT_CARE) || l.class_name != k.name() {
                    *c.classes
                        .entry(format!("{} -> {}", l.class_name, k.name()))
                        .or_default() += 1;
                }
                dont_care_line(&l.bbox)
            }
            Some(k) => {
                if l.class_name != k.name() {
                    *c.classes
                        .entry(format!("{} -> {}", l.class_name, k.name()))
                        .or_default() += 1;
                }
                let truncated = if l.truncation_state {
                    c.truncation_states += 1;
                    state_fraction(l.truncated)
                } else {
                    l.truncated
                };
                c.dimensions_reordered += usize::from(profile.labels.length_before_width);
                let y = if flip_y { l.h - l.y } else { l.y };
                let b = &l.bbox;
                format!(
                    "{} {} {} {} {} {} {} {} {} {} {} {} {} {} {}",
                    k.name(),
                    num(truncated),
                    l.occluded,
                    num(l.alpha),
                    num(b.x1),
                    num(b.y1),
                    num(b.x2),
                    num(b.y2),
                    num(l.h),
                    num(l.w),
                    num(l.l),
                    num(l.x),
                    num(y),
                    num(l.z),
                    num(l.ry)
                )
            }
        };
        out.push_str(&text);
        out.push('\n');
    }
    (out, c)
}

/// A full KITTI calibration file: `P0`..`P3` (a missing one as P2),
/// `R0_rect` (identity when missing), `Tr_velo_to_cam` and
/// `Tr_imu_to_velo` (`[I|0]` when missing), then the file's other lines as
/// they were. `true` when something was added.
pub fn normalize_calib(calib: &Calib, raw: &[u8]) -> (String, bool) {
    let eye34 = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let eye33 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    // A y-up camera: `P diag(1, -1, 1, 1)` projects the y-down points
    // where `P` projected the y-up ones.
    let flip = y_axis_up(calib);
    let flipped = |p: [f64; 12]| -> [f64; 12] {
        let mut q = p;
        if flip {
            for r in 0..3 {
                q[r * 4 + 1] = -q[r * 4 + 1];
            }
        }
        q
    };
    let calib = &Calib {
        p: calib.p.map(|p| p.map(flipped)),
        ..calib.clone()
    };
    let p2 = calib.p[2].unwrap_or(eye34);
    let mut added = false;
    let mut take = |v: Option<&[f64]>, default: &[f64]| -> Vec<f64> {
        match v {
            Some(v) => v.to_vec(),
            None => {
                added = true;
                default.to_vec()
            }
        }
    };
    let rows: Vec<(&str, Vec<f64>)> = vec![
        ("P0", take(calib.p[0].as_ref().map(|v| &v[..]), &p2)),
        ("P1", take(calib.p[1].as_ref().map(|v| &v[..]), &p2)),
        ("P2", p2.to_vec()),
        ("P3", take(calib.p[3].as_ref().map(|v| &v[..]), &p2)),
        (
            "R0_rect",
            take(calib.r0_rect.as_ref().map(|v| &v[..]), &eye33),
        ),
        (
            "Tr_velo_to_cam",
            take(calib.tr_velo_to_cam.as_ref().map(|v| &v[..]), &eye34),
        ),
        (
            "Tr_imu_to_velo",
            take(calib.tr_imu_to_velo.as_ref().map(|v| &v[..]), &eye34),
        ),
    ];
    let mut out = String::new();
    for (key, values) in rows {
        out.push_str(key);
        out.push(':');
        for v in values {
            out.push_str(&format!(" {v:.12e}"));
        }
        out.push('\n');
    }
    // Lines of other keys (KITTI-360's World2Rect) are kept as written.
    for line in String::from_utf8_lossy(raw).lines() {
        let key = line.split(':').next().unwrap_or("").trim();
        if line.contains(':') && !KNOWN_KEYS.iter().any(|(k, _)| *k == key) {
            out.push_str(line.trim_end());
            out.push('\n');
        }
    }
    (out, added)
}

/// How far a level-camera reader puts a roadside box's corners from where
/// they are: the largest image distance (pixels) between the corners
/// built on the camera's x-z plane and on the frame's ground plane,
/// projected with `cam`; `None` when a corner is not in front of it.
pub fn level_reader_error(b: &Box3d, plane: &GroundPlane, cam: &Camera) -> Option<f64> {
    let level = box_corners(b);
    let ground = plane.box_corners(b);
    let mut worst: f64 = 0.0;
    for (a, g) in level.iter().zip(&ground) {
        if a.z <= 0.1 || g.z <= 0.1 {
            return None;
        }
        let (pa, pg) = (cam.project(a), cam.project(g));
        worst = worst.max(((pa[0] - pg[0]).powi(2) + (pa[1] - pg[1]).powi(2)).sqrt());
    }
    Some(worst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::label::{parse_labels_as, ScoreField};

    #[test]
    fn a_y_up_frame_is_written_y_down_and_projects_to_the_same_pixels() {
        let p = DatasetProfile::built_in("kitti360").unwrap();
        let raw = b"P2: 700 0 600 0 0 -700 180 0 0 0 1 0\n";
        let (calib, _) = crate::kitti::calib::parse_calib_as(raw, p.calibration);
        let calib = calib.unwrap();
        assert!(y_axis_up(&calib));
        // A car whose top is 0.2 m above the y-up camera axis.
        let f = parse_labels_as(
            b"Car 0.00 0 0.1 500 150 600 250 1.5 1.6 3.9 1 0.2 15 0.3\n".to_vec(),
            ScoreField::Optional,
            p,
        );
        let (text, c) = normalize_labels(&f, p, true);
        assert_eq!(c.y_axis_flipped, 1);
        let (calib_text, _) = normalize_calib(&calib, raw);
        let (kitti_calib, problems) = crate::kitti::calib::parse_calib(calib_text.as_bytes());
        assert!(problems
            .iter()
            .all(|p| p.severity != crate::problem::Severity::Error));
        let kitti_labels =
            crate::kitti::label::parse_labels(text.into_bytes(), ScoreField::Optional);
        let (_, k) = kitti_labels.objects().next().unwrap();
        assert!((k.y - 1.3).abs() < 1e-12, "{}", k.y);
        let up = Camera::from_row_major(
            &calib.p[2].unwrap(),
            crate::geometry::projection::Divisor::Homogeneous,
        );
        let down = kitti_calib
            .unwrap()
            .camera(crate::geometry::projection::Divisor::Homogeneous)
            .unwrap();
        let (_, l) = f.objects().next().unwrap();
        // The same 8 pixels (the y-up frame's "bottom" corners are the
        // top ones).
        let theirs: Vec<[f64; 2]> = box_corners(&k.box3d())
            .iter()
            .map(|c| down.project(c))
            .collect();
        for a in box_corners(&l.box3d()) {
            let pa = up.project(&a);
            assert!(
                theirs
                    .iter()
                    .any(|pb| (pa[0] - pb[0]).abs() < 1e-9 && (pa[1] - pb[1]).abs() < 1e-9),
                "{pa:?} not among {theirs:?}"
            );
        }
    }

    #[test]
    fn a_nuscenes_line_becomes_a_kitti_line() {
        let p = DatasetProfile::built_in("nuscenes").unwrap();
        let f = parse_labels_as(
            b"bus 0.00 0 -10.00 10 20 110 220 3.2 2.5 11 1 1.7 20 0.5 0.0000\n\
              barrier 0.00 0 -10.00 10 20 30 40 1 0.5 2 1 1.7 20 0.5 0.0000\n"
                .to_vec(),
            ScoreField::Optional,
            p,
        );
        let (text, c) = normalize_labels(&f, p, false);
        let lines: Vec<&str> = text.lines().collect();
        let t: Vec<&str> = lines[0].split_whitespace().collect();
        assert_eq!(t.len(), 15);
        assert_eq!(t[0], "Truck");
        let alpha: f64 = t[3].parse().unwrap();
        assert!((alpha - (0.5 - 1f64.atan2(20.0))).abs() < 1e-12);
        assert_eq!(&t[8..], ["3.2", "2.5", "11", "1", "1.7", "20", "0.5"]);
        assert!(lines[1].starts_with("DontCare -1 -1 -10 10 20 30 40 -1"));
        assert_eq!(c.classes["bus -> Truck"], 1);
        assert_eq!(c.classes["barrier -> DontCare"], 1);
        assert_eq!((c.alpha_recomputed, c.extra_fields_dropped), (2, 2));
    }

    #[test]
    fn roadside_states_dimensions_and_two_d_rows() {
        let p = DatasetProfile::built_in("dair-v2x").unwrap();
        let f = parse_labels_as(
            b"Car 2 1 4.0 10 20 110 220 1.5 4.2 1.8 1 1.7 20 4.5\n\
              Forklift 0 0 0 10 20 30 40 1 1 1 1 1 10 0\n"
                .to_vec(),
            ScoreField::Optional,
            p,
        );
        let (text, c) = normalize_labels(&f, p, false);
        let t: Vec<&str> = text.lines().next().unwrap().split_whitespace().collect();
        assert_eq!(t[1], "0.5");
        // h l w in the file, h w l written.
        assert_eq!(&t[8..11], ["1.5", "1.8", "4.2"]);
        let ry: f64 = t[14].parse().unwrap();
        assert!((ry - (4.5 - std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(c.unknown_as_dontcare["Forklift"], 1);
        assert_eq!(c.truncation_states, 1);
    }

    #[test]
    fn a_p2_only_calib_is_completed_and_other_keys_kept() {
        let raw = b"P2: 1000 0 640 0 0 1000 360 0 0 0 1 0\nWorld2Rect: 1 0 0 0 0 1 0 0 0 0 1 0\n";
        let (calib, _) = crate::kitti::calib::parse_calib_as(
            raw,
            crate::kitti::profile::CalibrationForm::P2Only,
        );
        let (text, added) = normalize_calib(&calib.unwrap(), raw);
        assert!(added);
        let (back, problems) = crate::kitti::calib::parse_calib(text.as_bytes());
        let back = back.unwrap();
        assert_eq!(back.p[0], back.p[2]);
        assert_eq!(back.r0_rect.unwrap()[4], 1.0);
        // World2Rect is kept: KITTI's reader warns of it, nothing else.
        assert!(problems
            .iter()
            .all(|p| p.field.as_deref() == Some("World2Rect")));
        assert!(text.ends_with("World2Rect: 1 0 0 0 0 1 0 0 0 0 1 0\n"));
    }
}
