//! Run directories: the format lives in the `rundir` crate; this module keeps what is not the
//! format (the commit of the working tree) until the drivers move into `runs`.

use std::path::Path;

pub use ::rundir::{is_complete, load_checkpoint, write_atomic};
pub use runs::git_commit;

/// Parses `argv` (after the subcommand name) into the clap struct `A`, so programmatic callers
/// get exactly the command line's defaults. `argv` is built by the caller and always valid.
pub fn args_from<A: clap::Args + clap::FromArgMatches>(name: &'static str, argv: &[std::ffi::OsString]) -> A {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let matches = cmd.try_get_matches_from(argv).unwrap_or_else(|e| panic!("internal {name} arguments: {e}"));
    A::from_arg_matches(&matches).unwrap_or_else(|e| panic!("internal {name} arguments: {e}"))
}

/// Writes `status.json` in `dir`.
pub fn write_status(dir: &Path, state: &str, progress: u64, total: u64) -> Result<(), ::rundir::RunDirError> {
    let state = match state {
        "complete" => ::rundir::RunState::Complete,
        "interrupted" => ::rundir::RunState::Interrupted,
        _ => ::rundir::RunState::Running,
    };
    ::rundir::write_status(dir, state, progress, total)
}
