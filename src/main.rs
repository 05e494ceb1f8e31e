use std::process::ExitCode;

use clap::Parser;

/// Runs before `main`, so before Rust's runtime reopens a closed standard
/// output on `/dev/null` and hides it (`kitti_prep::io::stdout_closed`).
#[cfg(target_os = "linux")]
#[used]
#[link_section = ".init_array"]
static RECORD_STDOUT: extern "C" fn() = kitti_prep::io::record_stdout_at_start;

fn main() -> ExitCode {
    let cli = kitti_prep::cli::Cli::parse();
    kitti_prep::cli::run_to_exit_code(cli.command)
}
