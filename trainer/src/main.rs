use std::process::ExitCode;

use clap::Parser;
use kitti_train::{Cli, Command};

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

fn main() -> ExitCode {
    keep_freed_memory();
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
