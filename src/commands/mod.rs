//! One module per subcommand. Each has its clap `Args` struct, turns it into
//! a typed configuration once, and its `run` wires the formats and the
//! library's rules together and returns an [`Outcome`]. A command never
//! imports another command: what two of them share lives in [`args`] (flag
//! groups), [`result_dir`] (a result folder as the KITTI server reads it)
//! or the library.

pub mod args;
pub mod cache_images;
pub mod check_aug;
pub mod depth_eval;
pub mod disabled;
pub mod eval;
pub mod fix_boxes;
pub mod normalize;
pub mod result_dir;
#[cfg(all(feature = "tables", feature = "plots"))]
pub mod serve;
pub mod show;
#[cfg(all(feature = "tables", feature = "plots"))]
pub mod stats;
pub mod submit;
pub mod targets;
pub mod validate;

pub use crate::outcome::{is_broken_pipe, Outcome, EXIT_ERROR};
