//! kitti-prep: read, check and repair KITTI 3D object data, and build
//! training targets for monocular 3D detectors.
//!
//! - [`geometry`]: pure math (boxes, projection, clipping, angles, depth).
//! - [`kitti`]: the KITTI file formats and dataset layout.
//! - [`commands`]: one module per subcommand, each a thin layer over both.
//! - [`draw`]: pure rasterising and text helpers for `kitti-prep show`.

pub mod cli;
pub mod commands;
pub mod draw;
pub mod geometry;
pub mod io;
pub mod kitti;
pub mod plot;
pub mod problem;
pub mod targets;
