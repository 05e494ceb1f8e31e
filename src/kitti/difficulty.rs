//! The KITTI devkit's difficulty levels.

use super::Label;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Difficulty {
    Easy,
    Moderate,
    Hard,
    Unknown,
}

impl Difficulty {
    pub fn as_str(&self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Moderate => "moderate",
            Difficulty::Hard => "hard",
            Difficulty::Unknown => "unknown",
        }
    }
}

/// (min 2D height px, max occlusion, max truncation) of easy, moderate, hard.
pub const LIMITS: [(f64, i32, f64); 3] = [(40.0, 0, 0.15), (25.0, 1, 0.3), (25.0, 2, 0.5)];

/// How the 2D height of a box is compared with a level's minimum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeightRule {
    /// `y2 - y1 > min`, as the official devkit drops boxes whose height is
    /// at most the minimum (so a 40.00 px box is not easy).
    Devkit,
    /// `y2 - y1 + 1 >= min`, as MonoDLE's `get_kitti_obj_level` does.
    PlusOne,
}

/// The easiest level whose three limits the object meets.
pub fn difficulty(label: &Label, rule: HeightRule) -> Difficulty {
    let height = label.bbox.y2 - label.bbox.y1;
    let tall_enough = |min_h: f64| match rule {
        HeightRule::Devkit => height > min_h,
        HeightRule::PlusOne => height + 1.0 >= min_h,
    };
    let levels = [Difficulty::Easy, Difficulty::Moderate, Difficulty::Hard];
    for (level, (min_h, max_occ, max_trunc)) in levels.into_iter().zip(LIMITS) {
        if tall_enough(min_h) && label.occluded <= max_occ && label.truncated <= max_trunc {
            return level;
        }
    }
    Difficulty::Unknown
}

/// Truncation levels bounded by the devkit's limits: `0`, `(0, 0.15]`,
/// `(0.15, 0.3]`, `(0.3, 0.5]`, `> 0.5`.
pub const TRUNCATION_LEVELS: [(f64, &str); 5] = [
    (0.0, "0"),
    (0.15, "(0, 0.15]"),
    (0.3, "(0.15, 0.3]"),
    (0.5, "(0.3, 0.5]"),
    (f64::INFINITY, "> 0.5"),
];

/// Index into [`TRUNCATION_LEVELS`] of a truncation value.
pub fn truncation_level(truncated: f64) -> usize {
    TRUNCATION_LEVELS
        .iter()
        .position(|(hi, _)| truncated <= *hi)
        .unwrap_or(TRUNCATION_LEVELS.len() - 1)
}

/// Depths (m) outside which MonoDLE's training loader drops an object.
pub const MONODLE_DEPTH_RANGE: (f64, f64) = (2.0, 65.0);

/// Whether MonoDLE's training loader keeps an object of a wanted class: a
/// known difficulty by its `y2 - y1 + 1` height and a depth within
/// [`MONODLE_DEPTH_RANGE`] (shared/docs/conventions.md, section 6).
pub fn monodle_keeps(label: &Label) -> bool {
    let (near, far) = MONODLE_DEPTH_RANGE;
    difficulty(label, HeightRule::PlusOne) != Difficulty::Unknown
        && label.z >= near
        && label.z <= far
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::label::{parse_labels, ScoreField};

    fn label(trunc: f64, occ: i32, height: f64) -> Label {
        let line = format!(
            "Car {trunc} {occ} 0 100 100 200 {} 1.5 1.6 4 0 1.6 20 0",
            100.0 + height
        );
        let f = parse_labels(line.into_bytes(), ScoreField::Optional);
        let label = f.objects().next().unwrap().1.clone();
        label
    }

    #[test]
    fn devkit_levels_at_their_bounds() {
        use Difficulty::*;
        let devkit = |t, o, h| difficulty(&label(t, o, h), HeightRule::Devkit);
        let monodle = |t, o, h| difficulty(&label(t, o, h), HeightRule::PlusOne);
        assert_eq!(devkit(0.15, 0, 40.5), Easy);
        assert_eq!(devkit(0.16, 0, 40.5), Moderate);
        // The devkit needs more than 40 px; MonoDLE's y2 - y1 + 1 >= 40 less.
        assert_eq!(devkit(0.0, 0, 40.0), Moderate);
        assert_eq!(monodle(0.0, 0, 39.0), Easy);
        assert_eq!(devkit(0.3, 1, 25.5), Moderate);
        assert_eq!(devkit(0.5, 2, 25.5), Hard);
        assert_eq!(devkit(0.51, 2, 25.5), Unknown);
        assert_eq!(devkit(0.0, 3, 100.0), Unknown);
        assert_eq!(devkit(0.0, 0, 24.5), Unknown);
        // MonoDLE's +1 makes that 24.5 px box 25.5 px: moderate.
        assert_eq!(monodle(0.0, 0, 24.5), Moderate);
    }

    #[test]
    fn truncation_levels_use_the_devkit_limits() {
        assert_eq!(truncation_level(0.0), 0);
        assert_eq!(truncation_level(0.01), 1);
        assert_eq!(truncation_level(0.15), 1);
        assert_eq!(truncation_level(0.3), 2);
        assert_eq!(truncation_level(0.5), 3);
        assert_eq!(truncation_level(0.99), 4);
    }

    #[test]
    fn monodle_counts_rows_and_cuts_depth() {
        // 24.5 px by y2 - y1 is unknown for the devkit, 25.5 rows for MonoDLE.
        assert!(monodle_keeps(&label(0.0, 0, 24.5)));
        assert!(!monodle_keeps(&label(0.0, 0, 23.5)));
        assert!(!monodle_keeps(&label(0.0, 3, 100.0)));
        let mut far = label(0.0, 0, 100.0);
        far.z = 65.1;
        assert!(!monodle_keeps(&far));
        far.z = 1.9;
        assert!(!monodle_keeps(&far));
        far.z = 65.0;
        assert!(monodle_keeps(&far));
    }
}
