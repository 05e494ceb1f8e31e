use std::process::ExitCode;

use clap::Parser;
use kitti_train::{Cli, Command};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fit(args) => kitti_train::fit::run(&args).map(|_| 0),
        Command::Predict(args) => kitti_train::predict::run(&args).map(|s| u8::from(s.failed > 0)),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(msg) => {
            eprintln!("kitti-train: error: {msg}");
            ExitCode::from(2)
        }
    }
}
