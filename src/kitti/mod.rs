//! The KITTI object-detection file formats: labels, calibrations, PNG
//! headers and the dataset layout with its splits. Parsers take bytes and
//! return values plus located problems; only `dataset` touches the disk.

pub mod calib;
pub mod checks;
pub mod dataset;
pub mod dialect;
pub mod difficulty;
pub mod frame;
pub mod label;
pub mod normalize;
pub mod png;
pub mod profile;
pub mod profile_file;
pub mod repair;
pub mod results;

pub use calib::Calib;
pub use dataset::{Dataset, ImageSizeSource, ImageSizes, Split};
pub use label::{Label, LabelFile, ObjectClass};
