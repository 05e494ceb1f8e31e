//! The arguments of a command that this build leaves out (a Cargo feature
//! it needs is off): whatever follows the command's name, so that the
//! command still parses and its run says which feature is missing instead
//! of clap's "unrecognized subcommand".

use std::ffi::OsString;

use clap::Args;

#[derive(Debug, Clone, Args)]
pub struct DisabledArgs {
    /// The command's arguments (not read).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    pub args: Vec<OsString>,
}
