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
}
