use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = kitti_prep::cli::Cli::parse();
    kitti_prep::cli::run_to_exit_code(cli.command)
}
