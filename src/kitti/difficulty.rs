//! The KITTI devkit's difficulty levels: one [`Difficulty`] for the
//! labels' level (`targets`, `stats`) and for the evaluator's filters
//! (`eval`). An object too small, occluded or truncated even for hard has
//! no level: `None`.

use super::Label;
use crate::geometry::Rect;
use crate::kitti::profile::{DifficultyRule, KITTI_DIFFICULTY};

/// Easy, moderate, hard, in the devkit's order (its JSON and text outputs
/// list them in this order too). The levels are nested: an easy object
/// counts for moderate and hard too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Difficulty {
    Easy,
    Moderate,
    Hard,
}

impl Difficulty {
    pub const ALL: [Difficulty; 3] = [Difficulty::Easy, Difficulty::Moderate, Difficulty::Hard];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Moderate => "moderate",
            Difficulty::Hard => "hard",
        }
    }

    /// Smallest 2D box height in pixels under KITTI's levels (40 / 25 /
    /// 25).
    pub fn min_height(self) -> f64 {
        self.min_height_in(&KITTI_DIFFICULTY)
    }

    /// Smallest 2D box height in pixels under `rule`.
    pub fn min_height_in(self, rule: &DifficultyRule) -> f64 {
        rule.levels[self.index()].0
    }

    /// Largest occlusion state (KITTI: 0 / 1 / 2).
    pub fn max_occlusion_in(self, rule: &DifficultyRule) -> i32 {
        rule.levels[self.index()].1
    }

    /// Largest truncation (KITTI: 0.15 / 0.3 / 0.5).
    pub fn max_truncation_in(self, rule: &DifficultyRule) -> f64 {
        rule.levels[self.index()].2
    }

    /// Whether a ground-truth object of the evaluated class is too hard for
    /// this level: it is then neither a true positive nor a miss, though a
    /// detection may still be matched to it. The devkit drops boxes whose
    /// height `y2 - y1` is *at most* the minimum, so a 40.00 px box is not
    /// easy ([`HeightRule::Devkit`]).
    pub fn excludes_ground_truth(self, truncation: f64, occlusion: i32, bbox: &Rect) -> bool {
        self.excludes_ground_truth_in(&KITTI_DIFFICULTY, truncation, occlusion, bbox)
    }

    /// [`Difficulty::excludes_ground_truth`] under `rule`'s limits.
    pub fn excludes_ground_truth_in(
        self,
        rule: &DifficultyRule,
        truncation: f64,
        occlusion: i32,
        bbox: &Rect,
    ) -> bool {
        occlusion > self.max_occlusion_in(rule)
            || truncation > self.max_truncation_in(rule)
            || bbox.height() <= self.min_height_in(rule)
    }

    /// Whether a detection is too small to be judged at this level, whatever
    /// its class. The devkit truncates `|y1 - y2|` to whole pixels before
    /// comparing, so a 39.9 px detection counts as 39 px.
    pub fn detection_too_small(self, bbox: &Rect) -> bool {
        self.detection_too_small_in(&KITTI_DIFFICULTY, bbox)
    }

    /// [`Difficulty::detection_too_small`] under `rule`'s heights.
    pub fn detection_too_small_in(self, rule: &DifficultyRule, bbox: &Rect) -> bool {
        (bbox.y1 - bbox.y2).abs().trunc() < self.min_height_in(rule)
    }
}

/// The name of an optional level, `unknown` for none (the object tables'
/// `difficulty` column).
pub fn difficulty_name(d: Option<Difficulty>) -> &'static str {
    d.map_or("unknown", Difficulty::name)
}

/// How the 2D height of a box is compared with a level's minimum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeightRule {
    /// `y2 - y1 > min`, as the official devkit drops boxes whose height is
    /// at most the minimum (so a 40.00 px box is not easy).
    Devkit,
    /// `y2 - y1 + 1 >= min`, as MonoDLE's `get_kitti_obj_level` does.
    PlusOne,
}

/// The easiest level whose three limits a box meets, `None` when it meets
/// none.
pub fn difficulty_of(
    truncation: f64,
    occlusion: i32,
    bbox: &Rect,
    rule: HeightRule,
) -> Option<Difficulty> {
    difficulty_of_in(&KITTI_DIFFICULTY, truncation, occlusion, bbox, rule)
}

/// [`difficulty_of`] under `levels`' limits (a profile's).
pub fn difficulty_of_in(
    levels: &DifficultyRule,
    truncation: f64,
    occlusion: i32,
    bbox: &Rect,
    rule: HeightRule,
) -> Option<Difficulty> {
    let height = bbox.y2 - bbox.y1;
    let tall_enough = |min_h: f64| match rule {
        HeightRule::Devkit => height > min_h,
        HeightRule::PlusOne => height + 1.0 >= min_h,
    };
    Difficulty::ALL.into_iter().find(|d| {
        tall_enough(d.min_height_in(levels))
            && occlusion <= d.max_occlusion_in(levels)
            && truncation <= d.max_truncation_in(levels)
    })
}

/// The level of a label's annotated box under KITTI's levels.
pub fn difficulty(label: &Label, rule: HeightRule) -> Option<Difficulty> {
    difficulty_of(label.truncated, label.occluded, &label.bbox, rule)
}

/// The level of a label's annotated box under `levels` (a profile's).
pub fn difficulty_in(
    levels: &DifficultyRule,
    label: &Label,
    rule: HeightRule,
) -> Option<Difficulty> {
    difficulty_of_in(levels, label.truncated, label.occluded, &label.bbox, rule)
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
    monodle_keeps_values(label.truncated, label.occluded, &label.bbox, label.z)
}

/// [`monodle_keeps`] from the fields it reads.
pub fn monodle_keeps_values(truncation: f64, occlusion: i32, bbox: &Rect, z: f64) -> bool {
    let (near, far) = MONODLE_DEPTH_RANGE;
    difficulty_of(truncation, occlusion, bbox, HeightRule::PlusOne).is_some()
        && z >= near
        && z <= far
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
        assert_eq!(devkit(0.15, 0, 40.5), Some(Easy));
        assert_eq!(devkit(0.16, 0, 40.5), Some(Moderate));
        // The devkit needs more than 40 px; MonoDLE's y2 - y1 + 1 >= 40 less.
        assert_eq!(devkit(0.0, 0, 40.0), Some(Moderate));
        assert_eq!(monodle(0.0, 0, 39.0), Some(Easy));
        assert_eq!(devkit(0.3, 1, 25.5), Some(Moderate));
        assert_eq!(devkit(0.5, 2, 25.5), Some(Hard));
        assert_eq!(devkit(0.51, 2, 25.5), None);
        assert_eq!(devkit(0.0, 3, 100.0), None);
        assert_eq!(devkit(0.0, 0, 24.5), None);
        // MonoDLE's +1 makes that 24.5 px box 25.5 px: moderate.
        assert_eq!(monodle(0.0, 0, 24.5), Some(Moderate));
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

    /// The evaluator's reading: the devkit's height rule.
    fn devkit_of(truncation: f64, occlusion: i32, bbox: &Rect) -> Option<Difficulty> {
        difficulty_of(truncation, occlusion, bbox, HeightRule::Devkit)
    }

    /// The filter the evaluator applies agrees with the level.
    #[test]
    fn excludes_ground_truth_is_the_complement_of_the_devkit_level() {
        for &(t, o) in &[
            (0.0, 0),
            (0.15, 0),
            (0.2, 1),
            (0.3, 1),
            (0.5, 2),
            (0.6, 0),
            (0.0, 3),
        ] {
            for h in [20.0, 25.0, 25.5, 39.0, 40.0, 40.01, 60.0] {
                let b = tall(h);
                let level = devkit_of(t, o, &b);
                for d in Difficulty::ALL {
                    let counts = level.is_some_and(|l| l <= d);
                    assert_eq!(
                        !d.excludes_ground_truth(t, o, &b),
                        counts,
                        "{t} {o} {h} {d:?}"
                    );
                }
            }
        }
    }

    fn tall(h: f64) -> Rect {
        Rect::new(100.0, 200.0, 150.0, 200.0 + h)
    }

    #[test]
    fn levels_follow_height_occlusion_and_truncation() {
        assert_eq!(devkit_of(0.0, 0, &tall(60.0)), Some(Difficulty::Easy));
        assert_eq!(devkit_of(0.2, 0, &tall(60.0)), Some(Difficulty::Moderate));
        assert_eq!(devkit_of(0.0, 1, &tall(60.0)), Some(Difficulty::Moderate));
        assert_eq!(devkit_of(0.0, 0, &tall(30.0)), Some(Difficulty::Moderate));
        assert_eq!(devkit_of(0.4, 0, &tall(60.0)), Some(Difficulty::Hard));
        assert_eq!(devkit_of(0.0, 2, &tall(60.0)), Some(Difficulty::Hard));
        assert_eq!(devkit_of(0.6, 0, &tall(60.0)), None);
        assert_eq!(devkit_of(0.0, 3, &tall(60.0)), None);
        assert_eq!(devkit_of(0.0, 0, &tall(20.0)), None);
    }

    #[test]
    fn the_height_bound_itself_is_excluded_and_truncation_bounds_are_included() {
        assert_eq!(devkit_of(0.0, 0, &tall(40.0)), Some(Difficulty::Moderate));
        assert_eq!(devkit_of(0.0, 0, &tall(40.01)), Some(Difficulty::Easy));
        assert_eq!(devkit_of(0.0, 0, &tall(25.0)), None);
        assert_eq!(devkit_of(0.15, 0, &tall(60.0)), Some(Difficulty::Easy));
        assert_eq!(devkit_of(0.5, 2, &tall(60.0)), Some(Difficulty::Hard));
    }

    #[test]
    fn detection_heights_are_truncated_to_whole_pixels() {
        assert!(Difficulty::Easy.detection_too_small(&tall(39.99)));
        assert!(!Difficulty::Easy.detection_too_small(&tall(40.0)));
        assert!(!Difficulty::Moderate.detection_too_small(&tall(39.99)));
        assert!(Difficulty::Hard.detection_too_small(&tall(24.9)));
        // Upside-down boxes are measured by their absolute height.
        assert!(!Difficulty::Hard.detection_too_small(&Rect::new(0.0, 100.0, 10.0, 50.0)));
    }
}
