//! One module per subcommand. Each has its clap `Args` struct, turns it into
//! a typed configuration once, and its `run` wires the formats and the
//! library's rules together and returns an [`Outcome`]. A command never
//! imports another command: what two of them share lives in [`args`] (flag
//! groups), [`frame`] (reading one frame), [`results`] (reading label and
//! result folders for evaluation) or the library.

pub mod args;
pub mod cache_images;
pub mod check_aug;
pub mod depth_eval;
pub mod disabled;
pub mod eval;
pub mod fix_boxes;
pub mod frame;
pub mod result_dir;
pub mod results;
pub mod show;
#[cfg(all(feature = "tables", feature = "plots"))]
pub mod stats;
pub mod submit;
pub mod targets;
pub mod validate;

use std::process::ExitCode;

/// How a run ended. The exit codes, in one place:
///
/// | code | meaning |
/// |---:|---|
/// | 0 | success: everything checked or written; also a closed stdout pipe (`kitti-prep validate ... \| head`) |
/// | 1 | problems in the data: errors found (`validate`), or some frames or lines could not be used; the others were still processed and written |
/// | 2 | the command could not run: bad flags, a missing root, an output refused, an I/O error (a full disk, an unwritable folder) |
///
/// clap's own usage errors also exit 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// 0: everything checked or written.
    Success,
    /// 1: problems in the data (some frames failed, or errors were found).
    DataErrors,
}

impl Outcome {
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Success => 0,
            Outcome::DataErrors => 1,
        }
    }
}

/// The exit code of a run that could not run at all.
pub const EXIT_ERROR: u8 = 2;

impl From<Outcome> for ExitCode {
    fn from(o: Outcome) -> Self {
        ExitCode::from(o.exit_code())
    }
}

/// Whether an error is a closed pipe on the way out (standard output's
/// reader went away): the run ends quietly with 0, as ripgrep does.
pub fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
