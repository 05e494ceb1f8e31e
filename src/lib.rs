//! kitti-prep: read, check and repair KITTI 3D object data, and build
//! training targets for monocular 3D detectors.
//!
//! - [`geometry`]: pure math (boxes, projection, clipping, angles, depth).
//! - [`kitti`]: the KITTI file formats and dataset layout, and a dataset's
//!   conventions ([`kitti::profile::DatasetProfile`]).
//! - [`names`]: the names of option values, for clap and for callers without it.
//! - [`targets`]: pure target encoders and the `.npy` writer.
//! - [`stats`]: the object table and the statistics tables (polars; the
//!   `tables` feature); [`tables`]: typed Parquet tables.
//! - [`eval`]: KITTI AP with the official devkit's semantics (pure).
//! - [`rng`]: the one seeded generator (SplitMix64).
//! - [`draw`], [`plot`]: rasterising, text and charts with the embedded font.
//! - [`outcome`]: exit codes and the closed-pipe rule of both binaries;
//!   [`reference`](mod@reference): the Markdown CLI reference from clap definitions.
//! - [`serve`]: the object table, filters and pages of `kitti-prep serve`.
//! - [`commands`]: one module per subcommand, each a thin layer over these.
//!
//! Cargo features (all on by default, off in the Python package):
//! `tables` (polars: `stats`, Parquet outputs), `plots` (plotters: PNG
//! charts), `submit` (zip: `submit`'s archive). Without one, what needs it
//! fails with an error naming the feature ([`features`]).

pub mod cli;
pub mod commands;
pub mod draw;
pub mod eval;
pub mod features;
pub mod geometry;
pub mod io;
pub mod kitti;
pub mod limits;
pub mod names;
pub mod outcome;
pub mod plot;
pub mod problem;
pub mod reference;
pub mod rng;
pub mod serve;
#[cfg(feature = "tables")]
pub mod stats;
pub mod tables;
pub mod targets;
