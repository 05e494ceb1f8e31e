//! The statistics behind `kitti-prep stats`: an object table (labels,
//! calibs and projected boxes) as a polars DataFrame, the five tables
//! grouped from it, their Markdown / JSON / CSV / Parquet forms and the
//! PNG plots ([`report`]: the command's configuration and its whole
//! report). The math lives in `crate::geometry`; this module only
//! assembles and groups.

pub mod objects;
#[cfg(feature = "plots")]
pub mod plots;
pub mod render;
pub mod report;
pub mod spread;
pub mod tables;

use crate::geometry::binning::Rounding;
use crate::geometry::projection::{ClipMode, Divisor, DEFAULT_NEAR_PLANE};
pub use crate::kitti::repair::BoxSource;

/// How table 3 turns a box into an integer height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpreadHeight {
    /// Which 2D box the height `h` is measured on.
    pub source: BoxSource,
    pub rounding: Rounding,
    /// Count pixel rows (`y2 - y1 + 1`) instead of the extent.
    pub count_rows: bool,
}

impl SpreadHeight {
    /// A short description for table headings, e.g. `floor(y2 - y1) of
    /// the annotated box`.
    pub fn describe(&self) -> String {
        let extent = if self.count_rows {
            "y2 - y1 + 1"
        } else {
            "y2 - y1"
        };
        let f = match self.rounding {
            Rounding::Floor => "floor",
            Rounding::Nearest => "round",
            Rounding::Ceil => "ceil",
        };
        format!("{f}({extent}) of the {} box", self.source.as_str())
    }
}

/// The paper's reading: `floor(y2 - y1)` of the annotated box.
impl Default for SpreadHeight {
    fn default() -> Self {
        SpreadHeight {
            source: BoxSource::Annotated,
            rounding: Rounding::default(),
            count_rows: false,
        }
    }
}

/// Everything the tables depend on besides the data.
#[derive(Debug, Clone, PartialEq)]
pub struct StatsOptions {
    pub divisor: Divisor,
    pub clip: ClipMode,
    pub near: f64,
    pub spread_height: SpreadHeight,
    /// Bin width of the depth histogram (table 2), metres.
    pub depth_bin_m: f64,
    /// Bin width of tables 4 and 5, metres.
    pub coarse_bin_m: f64,
    /// The difficulty levels of the objects' `difficulty` (the profile's).
    pub levels: crate::kitti::profile::DifficultyRule,
}

impl Default for StatsOptions {
    fn default() -> Self {
        StatsOptions {
            divisor: Divisor::Homogeneous,
            clip: ClipMode::Hull,
            near: DEFAULT_NEAR_PLANE,
            spread_height: SpreadHeight::default(),
            depth_bin_m: 5.0,
            coarse_bin_m: 10.0,
            levels: crate::kitti::profile::KITTI_DIFFICULTY,
        }
    }
}
