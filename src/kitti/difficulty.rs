//! The official devkit's difficulty levels and the truncation levels they
//! imply, plus the training filter of MonoDLE (which the seed paper builds
//! on).

/// Minimum 2D box height (px), maximum occlusion and maximum truncation of
/// easy, moderate and hard, from the devkit's `evaluate_object.cpp`.
pub const MIN_HEIGHT: [f64; 3] = [40.0, 25.0, 25.0];
pub const MAX_OCCLUSION: [i32; 3] = [0, 1, 2];
pub const MAX_TRUNCATION: [f64; 3] = [0.15, 0.3, 0.5];

/// The easiest devkit level an object counts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Difficulty {
    Easy,
    Moderate,
    Hard,
    /// Too small, too occluded or too truncated for every level: the devkit
    /// ignores it (neither a true nor a false positive).
    Unknown,
}

impl Difficulty {
    pub const ALL: [Difficulty; 4] = [
        Difficulty::Easy,
        Difficulty::Moderate,
        Difficulty::Hard,
        Difficulty::Unknown,
    ];

    /// The devkit's test, for the annotated box height `y2 - y1` (not
    /// `+ 1`): level `i` keeps an object when
    /// `height >= MIN_HEIGHT[i]`, `occluded <= MAX_OCCLUSION[i]` and
    /// `truncated <= MAX_TRUNCATION[i]`.
    pub fn of(height: f64, occluded: i32, truncated: f64) -> Difficulty {
        let levels = [Difficulty::Easy, Difficulty::Moderate, Difficulty::Hard];
        (0..3)
            .find(|&i| {
                height >= MIN_HEIGHT[i]
                    && occluded <= MAX_OCCLUSION[i]
                    && truncated <= MAX_TRUNCATION[i]
            })
            .map(|i| levels[i])
            .unwrap_or(Difficulty::Unknown)
    }

    pub fn as_str(&self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Moderate => "moderate",
            Difficulty::Hard => "hard",
            Difficulty::Unknown => "unknown",
        }
    }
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

/// Whether MonoDLE's training loader keeps an object of a wanted class: it
/// drops unknown difficulty measured with `y2 - y1 + 1` (the row count) and
/// depths outside `[2, 65]` m (see shared/docs/conventions.md, section 6).
pub fn monodle_keeps(y1: f64, y2: f64, occluded: i32, truncated: f64, z: f64) -> bool {
    let rows = y2 - y1 + 1.0;
    rows >= MIN_HEIGHT[2]
        && occluded <= MAX_OCCLUSION[2]
        && truncated <= MAX_TRUNCATION[2]
        && (2.0..=65.0).contains(&z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_by_hand() {
        assert_eq!(Difficulty::of(40.0, 0, 0.15), Difficulty::Easy);
        assert_eq!(Difficulty::of(39.99, 0, 0.0), Difficulty::Moderate);
        assert_eq!(Difficulty::of(60.0, 1, 0.0), Difficulty::Moderate);
        assert_eq!(Difficulty::of(60.0, 0, 0.16), Difficulty::Moderate);
        assert_eq!(Difficulty::of(25.0, 2, 0.5), Difficulty::Hard);
        assert_eq!(Difficulty::of(24.9, 0, 0.0), Difficulty::Unknown);
        assert_eq!(Difficulty::of(100.0, 3, 0.0), Difficulty::Unknown);
        assert_eq!(Difficulty::of(100.0, 0, 0.51), Difficulty::Unknown);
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
        // 24 px tall by y2 - y1 but 25 rows: kept by MonoDLE, unknown for
        // the devkit.
        assert!(monodle_keeps(100.0, 124.0, 0, 0.0, 30.0));
        assert_eq!(Difficulty::of(24.0, 0, 0.0), Difficulty::Unknown);
        assert!(!monodle_keeps(100.0, 123.5, 0, 0.0, 30.0));
        assert!(!monodle_keeps(100.0, 200.0, 0, 0.0, 1.9));
        assert!(!monodle_keeps(100.0, 200.0, 0, 0.0, 65.1));
        assert!(!monodle_keeps(100.0, 200.0, 3, 0.0, 30.0));
    }
}
