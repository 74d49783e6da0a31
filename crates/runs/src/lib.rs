//! The drivers behind `pushbench train`, `eval` and `sweep`, as a library: one front end is the
//! binary (clap, progress bars, messages), another a Python package.
//!
//! Why a crate of its own: what a run does (which files, in which order, what a resumed run
//! writes again) must not depend on who started it. The binary converts its arguments into
//! the option structs here and calls one function; every other caller does the same.
//!
//! - [`train()`]: DQN on push-v1 into a run directory, resumable ([`TrainTarget`],
//!   [`TrainOptions`]).
//! - [`evaluate()`] / [`evaluate_with()`]: one greedy pass over a panel, metrics and the audit
//!   log from the same pass ([`PolicySpec`], [`EvalOptions`], [`EvalRequest`]).
//! - [`run_sweep()`] / [`run_cell()`]: ablation grids, locally as child processes of the
//!   `pushbench` binary or as a Slurm job array ([`SweepOptions`], [`CellOptions`]).
//!
//! Progress goes to a [`Progress`] (the binary draws bars; [`Silent`] draws nothing);
//! cancellation is an `&AtomicBool` that the drivers poll (set it from a signal handler).

mod error;
mod evaluation;
pub mod gemm_threads;
mod progress;
mod sweep;
mod train;

pub use error::{RunsError, error_chain};
pub use evaluation::{
    BatchedRequest, DqnValues, EvalOptions, EvalRequest, PolicySpec, VideoJob, VideoRecorder, evaluate,
    evaluate_batched, evaluate_with,
};
pub use progress::{Finish, Progress, Silent, Unit};
pub use sweep::{Cell, CellOptions, Sweep, SweepOptions, SweepOutcome, build_report, run_cell, run_sweep};
pub use train::{NewRun, TrainOptions, TrainTarget, greedy_eval, train};

/// The git commit of the working tree the process runs in, `+dirty` if it has changes
/// (`unknown` outside a repository): the provenance every run directory records.
pub fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(c) if !c.is_empty() => {
            let dirty =
                run(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}+dirty") } else { c }
        }
        _ => "unknown".into(),
    }
}
