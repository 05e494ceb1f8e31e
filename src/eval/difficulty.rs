//! The KITTI difficulty levels and the two filters built on them: which
//! ground-truth objects count for a level, and which detections are too
//! small to be judged at that level.

use crate::geometry::Rect;
use crate::kitti::difficulty::LIMITS;

/// Easy, moderate, hard, in the devkit's order (its JSON and text outputs
/// list them in this order too).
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

    /// Smallest 2D box height in pixels (40 / 25 / 25).
    pub fn min_height(self) -> f64 {
        LIMITS[self.index()].0
    }

    /// Largest occlusion state (0 / 1 / 2).
    pub fn max_occlusion(self) -> i32 {
        LIMITS[self.index()].1
    }

    /// Largest truncation (0.15 / 0.3 / 0.5).
    pub fn max_truncation(self) -> f64 {
        LIMITS[self.index()].2
    }

    /// Whether a ground-truth object of the evaluated class is too hard for
    /// this level: it is then neither a true positive nor a miss, though a
    /// detection may still be matched to it. The devkit drops boxes whose
    /// height `y2 - y1` is *at most* the minimum, so a 40.00 px box is not
    /// easy.
    pub fn excludes_ground_truth(self, truncation: f64, occlusion: i32, bbox: &Rect) -> bool {
        occlusion > self.max_occlusion()
            || truncation > self.max_truncation()
            || bbox.height() <= self.min_height()
    }

    /// Whether a detection is too small to be judged at this level, whatever
    /// its class. The devkit truncates `|y1 - y2|` to whole pixels before
    /// comparing, so a 39.9 px detection counts as 39 px.
    pub fn detection_too_small(self, bbox: &Rect) -> bool {
        (bbox.y1 - bbox.y2).abs().trunc() < self.min_height()
    }
}

/// The easiest level an object qualifies for (`None`: too small, occluded
/// or truncated even for hard). The levels are nested, so an easy object
/// counts for moderate and hard too.
pub fn difficulty_of(truncation: f64, occlusion: i32, bbox: &Rect) -> Option<Difficulty> {
    Difficulty::ALL
        .into_iter()
        .find(|d| !d.excludes_ground_truth(truncation, occlusion, bbox))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tall(h: f64) -> Rect {
        Rect::new(100.0, 200.0, 150.0, 200.0 + h)
    }

    #[test]
    fn levels_follow_height_occlusion_and_truncation() {
        assert_eq!(difficulty_of(0.0, 0, &tall(60.0)), Some(Difficulty::Easy));
        assert_eq!(
            difficulty_of(0.2, 0, &tall(60.0)),
            Some(Difficulty::Moderate)
        );
        assert_eq!(
            difficulty_of(0.0, 1, &tall(60.0)),
            Some(Difficulty::Moderate)
        );
        assert_eq!(
            difficulty_of(0.0, 0, &tall(30.0)),
            Some(Difficulty::Moderate)
        );
        assert_eq!(difficulty_of(0.4, 0, &tall(60.0)), Some(Difficulty::Hard));
        assert_eq!(difficulty_of(0.0, 2, &tall(60.0)), Some(Difficulty::Hard));
        assert_eq!(difficulty_of(0.6, 0, &tall(60.0)), None);
        assert_eq!(difficulty_of(0.0, 3, &tall(60.0)), None);
        assert_eq!(difficulty_of(0.0, 0, &tall(20.0)), None);
    }

    #[test]
    fn the_height_bound_itself_is_excluded_and_truncation_bounds_are_included() {
        assert_eq!(
            difficulty_of(0.0, 0, &tall(40.0)),
            Some(Difficulty::Moderate)
        );
        assert_eq!(difficulty_of(0.0, 0, &tall(40.01)), Some(Difficulty::Easy));
        assert_eq!(difficulty_of(0.0, 0, &tall(25.0)), None);
        assert_eq!(difficulty_of(0.15, 0, &tall(60.0)), Some(Difficulty::Easy));
        assert_eq!(difficulty_of(0.5, 2, &tall(60.0)), Some(Difficulty::Hard));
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
