//! kitti-train: the bundled reference trainer for kitti-prep's targets, a
//! compact implementation of the seed paper's geometry-guided monocular 3D
//! detector in candle (see `docs/trainer.md`).
//!
//! - [`npy`], [`data`], [`image`]: reading the targets and the images.
//! - [`nn`], [`model`], [`geometry`]: the layers, the network and the
//!   differentiable geometric depth.
//! - [`loss`], [`optim`]: the training objective and Adam.
//! - [`decode`]: heatmap peaks to KITTI detections.
//! - [`fit`], [`predict`]: the two subcommands; [`Cli`] parses them and
//!   [`markdown_reference`] renders their help as `docs/trainer-cli.md`.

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

/// The CLI reference in Markdown, rendered from the same clap definitions
/// as `--help`, so `docs/trainer-cli.md` cannot drift from the binary (a
/// test compares them; `KITTI_PREP_UPDATE_DOCS=1` rewrites it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    let mut cmd = Cli::command().term_width(100);
    cmd.build();
    let mut out = String::from(
        "# kitti-train command-line reference\n\n\
         Generated from the clap definitions in `trainer/src/` (the same text as `--help`);\n\
         do not edit by hand: run `KITTI_PREP_UPDATE_DOCS=1 cargo test -p kitti-train --test it docs`.\n\n",
    );
    out.push_str("## kitti-train\n\n```text\n");
    out.push_str(&cmd.render_long_help().to_string());
    out.push_str("```\n");
    for sub in cmd.get_subcommands_mut() {
        let name = sub.get_name().to_string();
        if name == "help" {
            continue;
        }
        out.push_str(&format!("\n## kitti-train {name}\n\n```text\n"));
        out.push_str(&sub.render_long_help().to_string());
        out.push_str("```\n");
    }
    out
}
