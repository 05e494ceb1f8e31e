//! Which profile a root's files look like: a root of one dialect read
//! under another profile gets one message that names the right profile,
//! not an error on every line.
//!
//! The rule: a sample of the split's label files is parsed under the
//! profile given and under every built-in one. When the given profile
//! calls most sampled lines errors and another reads them with (almost)
//! none, the files are that one's.

use crate::kitti::checks::{check_object, ObjectChecks};
use crate::kitti::label::{parse_labels_as, LineContent, ScoreField};
use crate::kitti::profile::DatasetProfile;
use crate::problem::Severity;

/// |angle| beyond this is outside `[-pi, pi]` (KITTI writes two decimals).
const PI_SLACK: f64 = std::f64::consts::PI + 0.01;

/// Label files read for the guess (the split's first ones).
pub const SAMPLE_FILES: usize = 32;

/// The fewest erroneous lines that can make a guess: a file or two with
/// a typo is the user's error to see line by line, not a dialect.
const MIN_ERROR_LINES: usize = 3;

/// The profiles the files read cleanly under, and why they do not read
/// under the one given.
#[derive(Debug, Clone)]
pub struct DialectGuess {
    /// The best, first of those that read the sample equally well.
    pub profile: &'static DatasetProfile,
    /// The others that read it as well (Rope3D's and DAIR-V2X's dialects
    /// differ in what a sample may not show).
    pub also: Vec<&'static DatasetProfile>,
    /// What the sample shows, for the message ("16 fields and lower-case
    /// class names").
    pub signs: Vec<String>,
    /// Sampled object lines, and those the given profile calls errors.
    pub lines: usize,
    pub error_lines: usize,
}

impl DialectGuess {
    /// The one message: what the files show and the flag to give.
    pub fn message(&self, given: &DatasetProfile) -> String {
        let others: String = self
            .also
            .iter()
            .map(|p| format!(" (or --dataset {})", p.name))
            .collect();
        format!(
            "the label files do not follow profile {} ({} of {} sampled lines are errors under it){}: they read cleanly under profile {}: try --dataset {}{others}",
            given.name,
            self.error_lines,
            self.lines,
            if self.signs.is_empty() {
                String::new()
            } else {
                format!("; they have {}", self.signs.join(", "))
            },
            self.profile.name,
            self.profile.name
        )
    }
}

/// Lines of `bytes` with an error under `profile`: parse errors and the
/// value ranges of `validate`'s object checks (image bounds aside), and
/// the object lines read.
fn error_lines(bytes: &[u8], profile: &DatasetProfile) -> (usize, usize) {
    let file = parse_labels_as(bytes.to_vec(), ScoreField::Optional, profile);
    let mut bad: Vec<usize> = file
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .filter_map(|p| p.line)
        .collect();
    let mut lines = 0;
    for l in &file.lines {
        match &l.content {
            LineContent::Object { label, .. } => {
                lines += 1;
                if label.is_dontcare() {
                    continue;
                }
                let errors = check_object(
                    label,
                    l.number,
                    (1 << 20, 1 << 20),
                    None,
                    &ObjectChecks::default(),
                );
                if errors.iter().any(|p| p.severity == Severity::Error) {
                    bad.push(l.number);
                }
            }
            LineContent::Invalid => lines += 1,
            LineContent::Blank => {}
        }
    }
    bad.sort_unstable();
    bad.dedup();
    (bad.len(), lines)
}

/// What a sample shows that KITTI's rules do not allow, in words.
fn signs(files: &[Vec<u8>]) -> Vec<String> {
    let (mut sixteen, mut lower, mut alpha_mark, mut wide_angle, mut no_3d, mut states) =
        (0, 0, 0, 0, 0, 0);
    for bytes in files {
        for line in String::from_utf8_lossy(bytes).lines() {
            let t: Vec<&str> = line.split_whitespace().collect();
            if t.len() < 15 {
                continue;
            }
            let v = |i: usize| t[i].parse::<f64>().unwrap_or(0.0);
            if t[0].eq_ignore_ascii_case("dontcare") {
                continue;
            }
            sixteen += usize::from(t.len() == 16);
            lower += usize::from(t[0].chars().next().is_some_and(|c| c.is_ascii_lowercase()));
            alpha_mark += usize::from(v(3) == -10.0);
            wide_angle +=
                usize::from(v(14).abs() > PI_SLACK || (v(3).abs() > PI_SLACK && v(3) != -10.0));
            no_3d += usize::from(v(8) <= 0.0 && v(9) <= 0.0 && v(10) <= 0.0);
            states += usize::from(v(1) == 2.0);
        }
    }
    let mut out = Vec::new();
    let mut say = |n: usize, what: &str| {
        if n > 0 {
            out.push(format!("{what} ({n} lines)"));
        }
    };
    say(sixteen, "16 fields");
    say(lower, "lower-case class names");
    say(alpha_mark, "alpha -10 on objects");
    say(wide_angle, "angles beyond [-pi, pi]");
    say(no_3d, "rows with no 3D box");
    say(states, "truncated 2 (a state, not a fraction)");
    out
}

/// The profile label files (their bytes) look like, when `given` reads
/// them badly and a built-in one reads them cleanly; `None` otherwise
/// (also when nothing could be read). [`crate::kitti::Dataset::dialect_guess`]
/// samples a split's files.
pub fn guess_from(files: &[Vec<u8>], given: &DatasetProfile) -> Option<DialectGuess> {
    let count = |p: &DatasetProfile| {
        files
            .iter()
            .map(|b| error_lines(b, p))
            .fold((0, 0), |(e, n), (e2, n2)| (e + e2, n + n2))
    };
    let (errors, lines) = count(given);
    if errors < MIN_ERROR_LINES || errors * 4 < lines {
        return None;
    }
    let scored: Vec<(usize, &'static DatasetProfile)> = DatasetProfile::built_ins()
        .into_iter()
        .filter(|p| p.name != given.name)
        .map(|p| (count(p).0, p))
        .collect();
    let least = scored.iter().map(|(e, _)| *e).min()?;
    // "Cleanly": at most a tenth of the given profile's errors.
    if least * 10 > errors {
        return None;
    }
    let mut best = scored
        .into_iter()
        .filter(|(e, _)| *e == least)
        .map(|(_, p)| p);
    Some(DialectGuess {
        profile: best.next()?,
        also: best.collect(),
        signs: signs(files),
        lines,
        error_lines: errors,
    })
}

/// The built-in profile whose folders a root has, when `given`'s are
/// missing (`label/` and `image/` of the Waymo export): for the message
/// of a root that does not open.
pub fn layout_guess(
    root: &std::path::Path,
    given: &DatasetProfile,
) -> Option<&'static DatasetProfile> {
    DatasetProfile::built_ins().into_iter().find(|p| {
        p.layout != given.layout
            && [root.to_path_buf(), root.join(&p.layout.training_dir)]
                .iter()
                .any(|d| {
                    d.join(&p.layout.label_dir).is_dir() && d.join(&p.layout.calib_dir).is_dir()
                })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const KITTI_LINE: &str =
        "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59\n";

    fn nuscenes_file() -> Vec<u8> {
        // export_kitti.py's form: lower-case name, truncated 0, occluded 0,
        // alpha -10, a 16th score field.
        "car 0.00 0 -10.00 587.01 173.33 614.12 200.12 1.7 1.67 3.64 -0.65 1.71 46.70 -1.59 0.0000\n\
         pedestrian 0.00 0 -10.00 687.01 163.33 704.12 210.12 1.8 0.67 0.84 2.65 1.71 26.70 0.59 0.0000\n\
         car 0.00 0 -10.00 387.01 173.33 414.12 200.12 1.5 1.67 3.64 -8.65 1.71 36.70 1.59 0.0000\n"
            .as_bytes()
            .to_vec()
    }

    #[test]
    fn a_nuscenes_export_under_kitti_names_nuscenes_once() {
        let g = guess_from(&[nuscenes_file()], DatasetProfile::kitti()).expect("a guess");
        assert_eq!(g.profile.name, "nuscenes");
        assert_eq!((g.error_lines, g.lines), (3, 3));
        let m = g.message(DatasetProfile::kitti());
        assert!(m.contains("try --dataset nuscenes"), "{m}");
        assert!(m.contains("16 fields (3 lines)"), "{m}");
        assert!(m.contains("lower-case class names"), "{m}");
        assert!(m.contains("alpha -10 on objects"), "{m}");
    }

    #[test]
    fn clean_kitti_files_and_a_few_typos_make_no_guess() {
        let clean = KITTI_LINE.repeat(5).into_bytes();
        assert!(guess_from(&[clean], DatasetProfile::kitti()).is_none());
        // Two bad lines of ten: the user's errors, shown line by line.
        let mut typos = KITTI_LINE.repeat(8);
        typos.push_str(&KITTI_LINE.replace("Car", "car").repeat(2));
        assert!(guess_from(&[typos.into_bytes()], DatasetProfile::kitti()).is_none());
    }

    #[test]
    fn the_right_profile_makes_no_guess() {
        let nuscenes = DatasetProfile::built_in("nuscenes").unwrap();
        assert!(guess_from(&[nuscenes_file()], nuscenes).is_none());
    }
}
