//! One module per subcommand. Each has its clap `Args` struct and a `run`
//! that wires the formats and the geometry together and returns an
//! [`Outcome`]; none of them does math of its own.

pub mod eval;
pub mod fix_boxes;
pub mod frame;
pub mod show;
pub mod stats;
pub mod targets;
pub mod validate;

use std::process::ExitCode;

use crate::cli::Command;

/// How a run ended, mapped onto the process exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// 0: everything checked or written.
    Success,
    /// 1: problems in the data (some frames failed, or errors were found).
    DataErrors,
    /// 2: the command itself could not run (bad flags, missing root, ...).
    Usage,
}

impl From<Outcome> for ExitCode {
    fn from(o: Outcome) -> Self {
        ExitCode::from(match o {
            Outcome::Success => 0,
            Outcome::DataErrors => 1,
            Outcome::Usage => 2,
        })
    }
}

/// Runs a subcommand; an `Err` is a usage error, printed here.
pub fn run(command: Command) -> ExitCode {
    let result = match command {
        Command::Validate(args) => validate::run(&args),
        Command::FixBoxes(args) => fix_boxes::run(&args),
        Command::Stats(args) => stats::run(&args),
        Command::Targets(args) => targets::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Show(args) => show::run(&args),
    };
    match result {
        Ok(outcome) => outcome.into(),
        Err(msg) => {
            eprintln!("kitti-prep: error: {msg}");
            Outcome::Usage.into()
        }
    }
}
