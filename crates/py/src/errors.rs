//! Rust errors and panics as the Python exceptions a caller expects.
//!
//! Why one home: a Rust panic must never abort the interpreter, so every entry point of the
//! extension runs inside [`guarded`]; bad input is `ValueError`, a state error `RuntimeError`.

use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use task::TaskError;

/// Runs `f`, turning a Rust panic into a `RuntimeError` that says where it happened.
pub(crate) fn guarded<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result,
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".into());
            Err(PyRuntimeError::new_err(format!(
                "pushbench internal error in {what} (a Rust panic): {message}"
            )))
        }
    }
}

/// Maps a task error to the Python exception a caller expects for it.
pub(crate) fn task_err(e: TaskError) -> PyErr {
    let message = e.to_string();
    match e {
        TaskError::ActionOutOfRange { .. }
        | TaskError::ActionKind { .. }
        | TaskError::ActionLength { .. }
        | TaskError::NonFiniteAction { .. }
        | TaskError::InvalidCondition { .. }
        | TaskError::Pixels(_)
        | TaskError::UnknownActionSet(_) => PyValueError::new_err(message),
        TaskError::NotReset | TaskError::EpisodeOver(_) => PyRuntimeError::new_err(message),
        TaskError::Sim(sim_err) => sim_err_to_py(sim_err),
    }
}

pub(crate) fn sim_err_to_py(e: sim::SimError) -> PyErr {
    let message = e.to_string();
    match e {
        sim::SimError::Load { .. }
        | sim::SimError::MissingElement { .. }
        | sim::SimError::BadElement { .. }
        | sim::SimError::InvalidParameter { .. }
        | sim::SimError::FrameSize { .. } => PyValueError::new_err(message),
        sim::SimError::MujocoVersion { .. } | sim::SimError::Render(_) => PyRuntimeError::new_err(message),
    }
}
