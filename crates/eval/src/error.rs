//! Errors of panels and evaluation, naming the file, condition and field at fault.

use std::path::PathBuf;

/// Everything the evaluator refuses or fails at.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A panel file could not be read.
    #[error("cannot read panel {path}: {source}")]
    PanelIo {
        /// Panel file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A panel file is malformed or holds an impossible value.
    #[error("panel {path}: {message}")]
    Panel {
        /// Panel file (or `<string>` when parsed from text).
        path: PathBuf,
        /// What is wrong, naming the condition and field where there is one.
        message: String,
    },
    /// The environment failed.
    #[error(transparent)]
    Task(#[from] task::TaskError),
    /// Writing results failed.
    #[error("writing {path}: {source}")]
    Output {
        /// File being written.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An output file could not be written in place (`rundir::write_atomic`; names the file).
    #[error(transparent)]
    Write(#[from] rundir::RunDirError),
    /// The audit sink refused a record.
    #[error("audit log: {0}")]
    Audit(String),
    /// The evaluation was interrupted (Ctrl-C) before every episode ran.
    #[error("evaluation interrupted after {done} of {total} episodes; results are incomplete")]
    Interrupted {
        /// Episodes finished.
        done: usize,
        /// Episodes in the panel.
        total: usize,
    },
    /// A batch policy answered wrongly (wrong shape, an action out of range, a non-finite value)
    /// or raised.
    #[error("policy failed on {episodes}: {message}")]
    Policy {
        /// Which episodes of the panel were in the batch (or the one at fault).
        episodes: String,
        /// What was wrong.
        message: String,
    },
    /// An environment worker thread panicked (a bug: reported, never an abort).
    #[error("an evaluation worker panicked")]
    WorkerPanic,
}
