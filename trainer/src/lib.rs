//! kitti-train: the bundled reference trainer for kitti-prep's targets, a
//! compact implementation of the seed paper's geometry-guided monocular 3D
//! detector in candle (see `docs/trainer.md`).
//!
//! - [`npy`], [`data`], [`image`]: reading the targets and the images.
//! - [`nn`], [`model`], [`geometry`]: the layers, the network and the
//!   differentiable geometric depth.
//! - [`loss`], [`optim`]: the training objective and Adam.
//! - [`decode`]: heatmap peaks to KITTI detections.
//! - [`val`]: validation while training (predict and `eval` in process).
//! - [`device`]: the CPU or the CUDA GPU a command runs on.
//! - [`fit`], [`predict`]: the two subcommands; [`Cli`] parses them (and
//!   documents the exit codes), [`run`] runs one, [`exit_code`] maps its
//!   result onto the exit status, and [`markdown_reference`] renders their
//!   help as `docs/trainer-cli.md`.

pub mod ckpt;
pub mod data;
pub mod decode;
pub mod device;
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
pub mod val;

use clap::{Parser, Subcommand};
use kitti_prep::outcome::{is_broken_pipe, Outcome, EXIT_ERROR};

/// The bundled reference trainer of kitti-prep: the seed paper's
/// geometry-guided monocular 3D detector, trained on `kitti-prep targets`
/// and written out as KITTI result files for `kitti-prep eval`.
///
/// The exit codes, in one place ([`run`] gives the outcome, [`exit_code`]
/// maps it):
///
/// | code | meaning |
/// |---:|---|
/// | 0 | success: the run folder or every result file written; also a closed stdout pipe |
/// | 1 | `predict` only: some frames could not be read (each reported on stderr); the others were written |
/// | 2 | the command could not run: bad flags, unreadable targets, images or checkpoint, an output refused, an I/O error; one line `kitti-train: error: ...` names the file and the cause |
///
/// clap's own usage errors also exit 2.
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

/// Runs a subcommand. An `Err` is an error that stopped it (usage, I/O,
/// unreadable inputs); frames `predict` could not read are
/// [`Outcome::DataErrors`].
pub fn run(command: Command) -> anyhow::Result<Outcome> {
    match command {
        Command::Fit(args) => fit::run(&args).map(|()| Outcome::Success),
        Command::Predict(args) => predict::run(&args).map(|summary| {
            if summary.failed > 0 {
                Outcome::DataErrors
            } else {
                Outcome::Success
            }
        }),
    }
}

/// The process exit code of a run (the table is on [`Cli`]): the outcome's
/// code; 0, quietly, for a closed standard output pipe; otherwise 2, after
/// printing the error and its causes once on standard error as
/// `kitti-train: error: {err:#}`.
pub fn exit_code(result: anyhow::Result<Outcome>) -> u8 {
    match result {
        Ok(outcome) => outcome.exit_code(),
        Err(err) if is_broken_pipe(&err) => Outcome::Success.exit_code(),
        Err(err) => {
            kitti_prep::errln!("kitti-train: error: {err:#}");
            EXIT_ERROR
        }
    }
}

/// The CLI reference in Markdown, rendered from the same clap definitions
/// as `--help`, so `docs/trainer-cli.md` cannot drift from the binary (a
/// test compares them; `KITTI_PREP_UPDATE_DOCS=1` rewrites it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    kitti_prep::reference::render_reference(
        Cli::command(),
        "# kitti-train command-line reference\n\n\
         Generated from the clap definitions in `trainer/src/` (the same text as `--help`);\n\
         do not edit by hand: run `KITTI_PREP_UPDATE_DOCS=1 cargo test -p kitti-train --test it docs`.\n\n",
    )
}
