//! The command line, declared once with clap's derive: every flag's doc
//! comment is its help text, and `docs/cli.md` is generated from the same.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::outcome::{is_broken_pipe, Outcome, EXIT_ERROR};
use crate::reference::render_reference;

/// Turn the raw KITTI 3D object dataset into clean, verified training data
/// for monocular 3D detectors.
#[derive(Debug, Parser)]
#[command(name = "kitti-prep", version, about, long_about = None, max_term_width = 100)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Validate(crate::commands::validate::ValidateArgs),
    FixBoxes(crate::commands::fix_boxes::FixBoxesArgs),
    #[cfg(all(feature = "tables", feature = "plots"))]
    Stats(crate::commands::stats::StatsArgs),
    /// The statistics tables and plots: not in this build (it needs the
    /// `tables` and `plots` features; `cargo build` has them by default).
    #[cfg(not(all(feature = "tables", feature = "plots")))]
    Stats(crate::commands::disabled::DisabledArgs),
    Targets(crate::commands::targets::TargetsArgs),
    Eval(crate::commands::eval::EvalArgs),
    DepthEval(crate::commands::depth_eval::DepthEvalArgs),
    Show(crate::commands::show::ShowArgs),
    CheckAug(crate::commands::check_aug::CheckAugArgs),
    Submit(crate::commands::submit::SubmitArgs),
    #[cfg(all(feature = "tables", feature = "plots"))]
    Serve(crate::commands::serve::ServeArgs),
    /// The dataset browser: not in this build (it needs the `tables` and
    /// `plots` features; `cargo build` has them by default).
    #[cfg(not(all(feature = "tables", feature = "plots")))]
    Serve(crate::commands::disabled::DisabledArgs),
    CacheImages(crate::commands::cache_images::CacheImagesArgs),
    Normalize(crate::commands::normalize::NormalizeArgs),
}

/// Runs a subcommand. An `Err` is an error that stopped the command
/// (usage, I/O); `main` prints it with its context.
pub fn run(command: Command) -> anyhow::Result<Outcome> {
    use crate::commands::{
        check_aug, depth_eval, eval, fix_boxes, show, submit, targets, validate,
    };
    match command {
        Command::Validate(args) => validate::run(&args),
        Command::FixBoxes(args) => fix_boxes::run(&args),
        #[cfg(all(feature = "tables", feature = "plots"))]
        Command::Stats(args) => crate::commands::stats::run(&args),
        #[cfg(not(all(feature = "tables", feature = "plots")))]
        Command::Stats(_) => Err(crate::features::missing(
            "tables` and `plots",
            "polars, plotters",
            "kitti-prep stats",
        )),
        Command::Targets(args) => targets::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::DepthEval(args) => depth_eval::run(&args),
        Command::Show(args) => show::run(&args),
        Command::CheckAug(args) => check_aug::run(&args),
        Command::Submit(args) => submit::run(&args),
        #[cfg(all(feature = "tables", feature = "plots"))]
        Command::Serve(args) => crate::commands::serve::run(&args),
        #[cfg(not(all(feature = "tables", feature = "plots")))]
        Command::Serve(_) => Err(crate::features::missing(
            "tables` and `plots",
            "polars, plotters",
            "kitti-prep serve",
        )),
        Command::CacheImages(args) => crate::commands::cache_images::run(&args),
        Command::Normalize(args) => crate::commands::normalize::run(&args),
    }
}

/// Runs a command and maps its result onto the process exit code: the
/// outcome's code, 0 for a closed pipe, 2 with one line naming the error
/// (and its causes) for anything else.
pub fn run_to_exit_code(command: Command) -> ExitCode {
    // Rust's standard output swallows writes to a closed descriptor
    // (`kitti-prep validate R >&-`): the report would be lost in silence.
    if crate::io::stdout_closed() {
        crate::errln!("kitti-prep: error: standard output is closed: the report would be lost");
        return ExitCode::from(EXIT_ERROR);
    }
    match run(command) {
        Ok(outcome) => outcome.into(),
        Err(err) if is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            crate::errln!("kitti-prep: error: {err:#}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// The CLI reference in Markdown, rendered from the same clap definitions
/// as `--help`, so `docs/cli.md` cannot drift from the binary (a test
/// compares them; `KITTI_PREP_UPDATE_DOCS=1 cargo test` rewrites it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    render_reference(
        Cli::command(),
        "# Command-line reference\n\n\
         Generated from the clap definitions in `src/` (the same text as `--help`);\n\
         do not edit by hand: run `KITTI_PREP_UPDATE_DOCS=1 cargo test --test it docs`.\n\n",
    )
}
