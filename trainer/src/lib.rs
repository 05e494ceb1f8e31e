//! kitti-train: the bundled reference trainer for kitti-prep's targets, a
//! compact implementation of the seed paper's geometry-guided monocular 3D
//! detector in candle (see `docs/trainer.md`).
//!
//! - [`npy`], [`data`], [`image`]: reading the targets and the images.
//! - [`nn`], [`model`], [`geometry`]: the layers, the network and the
//!   differentiable geometric depth.
//! - [`loss`], [`optim`]: the training objective and Adam.
//! - [`decode`]: heatmap peaks to KITTI detections.
//! - [`fit`], [`predict`]: the two subcommands.

pub mod ckpt;
pub mod data;
pub mod decode;
pub mod fit;
pub mod geometry;
pub mod image;
pub mod loss;
pub mod model;
pub mod nn;
pub mod npy;
pub mod ops;
pub mod optim;
pub mod plot;
pub mod predict;
pub mod rng;

use clap::{Parser, Subcommand};

/// The bundled reference trainer of kitti-prep: the seed paper's
/// geometry-guided monocular 3D detector, trained on `kitti-prep targets`
/// and written out as KITTI result files for `kitti-prep eval`.
#[derive(Debug, Parser)]
#[command(name = "kitti-train", version, about, long_about = None, max_term_width = 100)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Fit(fit::FitArgs),
    Predict(predict::PredictArgs),
}
