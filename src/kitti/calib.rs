//! KITTI object calibration files (`calib/NNNNNN.txt`), parsed by key.

use crate::geometry::projection::{Camera, Divisor};
use crate::kitti::label::parse_finite;
use crate::kitti::profile::CalibrationForm;
use crate::problem::LineProblem;

/// The keys of an object-detection calib and their value counts.
pub const KNOWN_KEYS: [(&str, usize); 7] = [
    ("P0", 12),
    ("P1", 12),
    ("P2", 12),
    ("P3", 12),
    ("R0_rect", 9),
    ("Tr_velo_to_cam", 12),
    ("Tr_imu_to_velo", 12),
];

/// Keys whose absence is an error: without `P2` no box can be projected.
pub const REQUIRED_KEYS: [&str; 1] = ["P2"];

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Calib {
    /// Row-major 3x4 projection matrices of cameras 0..3.
    pub p: [Option<[f64; 12]>; 4],
    pub r0_rect: Option<[f64; 9]>,
    pub tr_velo_to_cam: Option<[f64; 12]>,
    pub tr_imu_to_velo: Option<[f64; 12]>,
}

impl Calib {
    /// The left colour camera, the one `label_2` boxes are drawn in.
    pub fn camera(&self, divisor: Divisor) -> Option<Camera> {
        self.p[2]
            .as_ref()
            .map(|p| Camera::from_row_major(p, divisor))
    }

    /// Position of P2's projection centre in the rectified camera-0 frame is
    /// `-offset`: `P2 = K [I | offset]` with `offset = K^-1 P2[:, 3]`. KITTI's
    /// labels live in the camera-0 frame, so `x + offset.x`, `z + offset.z`
    /// are coordinates relative to the colour camera.
    pub fn p2_offset(&self) -> Option<[f64; 3]> {
        let p = self.p[2]?;
        let tz = p[11];
        let ty = (p[7] - p[6] * tz) / p[5];
        let tx = (p[3] - p[1] * ty - p[2] * tz) / p[0];
        Some([tx, ty, tz])
    }
}

/// Parses a calib file. Returns the calib when `P2` could be read, and every
/// problem found, each with its line and key.
/// The largest magnitude accepted in P2: KITTI's focal lengths are about
/// 700 px and its translations under 50 px m; 1e6 leaves room for any
/// camera while keeping projections far from overflow.
pub const MAX_P2_ENTRY: f64 = 1e6;

pub fn parse_calib(bytes: &[u8]) -> (Option<Calib>, Vec<LineProblem>) {
    parse_calib_as(bytes, CalibrationForm::KittiObject)
}

/// [`parse_calib`] for a profile's calibration form: under
/// [`CalibrationForm::P2Only`] a missing optional key is no warning and
/// a key outside KITTI's is kept in the file and ignored.
pub fn parse_calib_as(bytes: &[u8], form: CalibrationForm) -> (Option<Calib>, Vec<LineProblem>) {
    let p2_only = form == CalibrationForm::P2Only;
    let mut problems = Vec::new();
    let mut calib = Calib::default();
    let mut seen: Vec<&'static str> = Vec::new();
    if bytes.contains(&0) {
        problems.push(LineProblem::error(
            "binary_file",
            None,
            None,
            "file holds NUL bytes: this is not a text calib file",
        ));
        return (None, problems);
    }
    let bytes = match bytes.strip_prefix(super::label::UTF8_BOM) {
        Some(rest) => {
            // As for label files: the mark would become part of the first key.
            problems.push(LineProblem::error(
                "encoding",
                Some(1),
                None,
                "file starts with a UTF-8 byte-order mark (bytes EF BB BF), which KITTI loaders \
                 read as part of the first key; save the file without it",
            ));
            rest
        }
        None => bytes,
    };
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line = Some(i + 1);
        let Ok(text) = std::str::from_utf8(raw) else {
            problems.push(LineProblem::error(
                "encoding",
                line,
                None,
                "line is not UTF-8 text",
            ));
            continue;
        };
        let text = text.trim();
        if text.is_empty() {
            continue;
        }
        let Some((key, rest)) = text.split_once(':') else {
            let first = text.split_whitespace().next().unwrap_or("");
            let msg = if matches!(first, "R_rect" | "Tr_velo_cam" | "Tr_imu_velo") {
                format!(
                    "'{first}' without a colon: this is a KITTI *tracking* calibration; \
                     object-detection calibs name these R0_rect: and Tr_velo_to_cam:"
                )
            } else {
                format!("line has no 'KEY:' prefix (starts with '{first}')")
            };
            problems.push(LineProblem::error("calib_format", line, Some(first), msg));
            continue;
        };
        let key = key.trim();
        let Some(&(name, count)) = KNOWN_KEYS.iter().find(|(k, _)| *k == key) else {
            if p2_only {
                continue;
            }
            let msg = if key.starts_with("P_rect_")
                || key.starts_with("calib_time")
                || key.starts_with("S_rect_")
            {
                format!("key '{key}': this is a KITTI *raw* calib_cam_to_cam.txt, not an object-detection calib")
            } else {
                format!("unknown calib key '{key}'")
            };
            problems.push(LineProblem::warning("calib_key", line, Some(key), msg));
            continue;
        };
        if seen.contains(&name) {
            problems.push(LineProblem::error(
                "calib_key",
                line,
                Some(name),
                format!("key {name} appears twice"),
            ));
            continue;
        }
        seen.push(name);
        let mut values = Vec::with_capacity(count);
        let mut bad = false;
        for tok in rest.split_whitespace() {
            match parse_finite(tok) {
                Ok(v) => values.push(v),
                Err(msg) => {
                    problems.push(LineProblem::error("number", line, Some(name), msg));
                    bad = true;
                    break;
                }
            }
        }
        if bad {
            continue;
        }
        if values.len() != count {
            problems.push(LineProblem::error(
                "calib_values",
                line,
                Some(name),
                format!("{} values, expected {count}", values.len()),
            ));
            continue;
        }
        match name {
            "P0" | "P1" | "P2" | "P3" => {
                let idx = (name.as_bytes()[1] - b'0') as usize;
                calib.p[idx] = Some(values.try_into().unwrap());
            }
            "R0_rect" => calib.r0_rect = Some(values.try_into().unwrap()),
            "Tr_velo_to_cam" => calib.tr_velo_to_cam = Some(values.try_into().unwrap()),
            _ => calib.tr_imu_to_velo = Some(values.try_into().unwrap()),
        }
    }
    for (key, _) in KNOWN_KEYS {
        if !seen.contains(&key) && !problems.iter().any(|p| p.field.as_deref() == Some(key)) {
            if REQUIRED_KEYS.contains(&key) {
                problems.push(LineProblem::error(
                    "calib_key",
                    None,
                    Some(key),
                    format!("required key {key} is missing"),
                ));
            } else if !p2_only {
                problems.push(LineProblem::warning(
                    "calib_key",
                    None,
                    Some(key),
                    format!("key {key} is missing"),
                ));
            }
        }
    }
    if let Some(p) = calib.p[2] {
        // SeaBird's KITTI-360 calibs (P2-only) flip the y axis in P2: fv < 0.
        let fv_ok = if p2_only { p[5] != 0.0 } else { p[5] > 0.0 };
        if !(p[0] > 0.0 && fv_ok) || p[8] != 0.0 || p[9] != 0.0 || p[10] != 1.0 {
            problems.push(LineProblem::error(
                "calib_values",
                None,
                Some("P2"),
                "P2 is not a KITTI camera matrix (needs fu > 0, fv > 0 and a third row 0 0 1 t)",
            ));
            calib.p[2] = None;
        } else if let Some(v) = p.iter().find(|v| v.abs() > MAX_P2_ENTRY) {
            // 1e308 parses as a finite number, then every projection
            // overflows to infinity.
            problems.push(LineProblem::error(
                "calib_values",
                None,
                Some("P2"),
                format!(
                    "P2 holds {v:e}: no camera matrix in pixels and metres has an entry beyond {MAX_P2_ENTRY:e}"
                ),
            ));
            calib.p[2] = None;
        }
    }
    let usable = calib.p[2].is_some();
    (usable.then_some(calib), problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CALIB_000000: &str = include_str!("../../fixtures/kitti/training/calib/000000.txt");

    #[test]
    fn a_byte_order_mark_and_huge_p2_entries_are_errors() {
        let with_bom = [b"\xef\xbb\xbf".as_slice(), CALIB_000000.as_bytes()].concat();
        let (c, problems) = parse_calib(&with_bom);
        assert!(c.is_some(), "the values are still read");
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert_eq!((problems[0].check, problems[0].line), ("encoding", Some(1)));
        let huge = CALIB_000000.replacen("P2: 7.070493000000e+02", "P2: 1e308", 1);
        assert_ne!(huge, CALIB_000000, "the fixture's P2 starts as expected");
        let (c, problems) = parse_calib(huge.as_bytes());
        assert!(c.is_none());
        assert!(
            problems
                .iter()
                .any(|p| p.field.as_deref() == Some("P2") && p.message.contains("1e308")),
            "{problems:?}"
        );
    }

    #[test]
    fn parses_a_real_calib() {
        let (c, problems) = parse_calib(CALIB_000000.as_bytes());
        assert!(problems.is_empty(), "{problems:?}");
        let c = c.unwrap();
        let p2 = c.p[2].unwrap();
        assert_eq!(p2[0], 707.0493);
        assert_eq!(p2[11], 4.981016e-03);
        let [tx, _, tz] = c.p2_offset().unwrap();
        assert!((tx - 45.75831 / 707.0493 + 604.0814 * 4.981016e-03 / 707.0493).abs() < 1e-12);
        assert_eq!(tz, 4.981016e-03);
    }

    #[test]
    fn key_order_does_not_matter() {
        let reversed: String = CALIB_000000
            .lines()
            .rev()
            .map(|l| format!("{l}\r\n"))
            .collect();
        let (c, problems) = parse_calib(reversed.as_bytes());
        assert!(problems.is_empty());
        assert_eq!(c, parse_calib(CALIB_000000.as_bytes()).0);
    }

    #[test]
    fn tracking_calibs_are_named() {
        let text = "P2: 7.2e+02 0 6.0e+02 4.4e+01 0 7.2e+02 1.7e+02 0.2 0 0 1 0.002\nR_rect 1 0 0 0 1 0 0 0 1\nTr_velo_cam 0 -1 0 0 0 0 -1 0 1 0 0 0\n";
        let (_, problems) = parse_calib(text.as_bytes());
        assert!(problems
            .iter()
            .any(|p| p.line == Some(2) && p.message.contains("tracking")));
    }

    #[test]
    fn short_matrix_and_missing_p2_are_errors() {
        let text = "P2: 1 2 3\n";
        let (c, problems) = parse_calib(text.as_bytes());
        assert!(c.is_none());
        let e = problems.iter().find(|p| p.check == "calib_values").unwrap();
        assert_eq!((e.line, e.field.as_deref()), (Some(1), Some("P2")));
        let (c, problems) = parse_calib(b"P0: 1 0 0 0 0 1 0 0 0 0 1 0\n");
        assert!(c.is_none());
        assert!(problems
            .iter()
            .any(|p| p.message.contains("required key P2")));
    }
}
