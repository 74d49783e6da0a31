//! Run directories: the format lives in the `rundir` crate; this module keeps what is not the
//! format (the commit of the working tree) until the drivers move into `runs`.

use std::path::Path;

pub use ::rundir::{is_complete, write_atomic};
pub use runs::git_commit;

/// Writes `status.json` in `dir`.
pub fn write_status(dir: &Path, state: &str, progress: u64, total: u64) -> Result<(), ::rundir::RunDirError> {
    let state = match state {
        "complete" => ::rundir::RunState::Complete,
        "interrupted" => ::rundir::RunState::Interrupted,
        _ => ::rundir::RunState::Running,
    };
    ::rundir::write_status(dir, state, progress, total)
}
