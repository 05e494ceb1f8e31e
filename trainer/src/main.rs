//! The `kitti-train` binary: parses the command line, runs the command and
//! exits with its code (0, 1 or 2; the table is on `kitti_train::Cli`).

use std::process::ExitCode;

use clap::Parser;
use kitti_train::Cli;

/// Keeps freed memory in the process. Every tensor op allocates a fresh
/// output, often tens of MiB; glibc serves such blocks with mmap and hands
/// them back on free, so the next step faults every page in again (at
/// 1280x384 that was a third of the run time, in the kernel). With mmap
/// only above 1 GiB and no trimming, freed blocks are reused.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    extern "C" {
        fn mallopt(param: i32, value: i32) -> i32;
    }
    const M_TRIM_THRESHOLD: i32 = -1;
    const M_MMAP_THRESHOLD: i32 = -3;
    // SAFETY: mallopt only sets allocator parameters; it is called once,
    // before any other thread exists.
    unsafe {
        mallopt(M_MMAP_THRESHOLD, 1 << 30);
        mallopt(M_TRIM_THRESHOLD, i32::MAX);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}

/// Parses the command line, runs the command and exits with its code (the
/// table is on `kitti_train::Cli`).
fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    ExitCode::from(kitti_train::exit_code(kitti_train::run(cli.command)))
}
