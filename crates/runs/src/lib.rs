//! The drivers behind `pushbench train`, `eval` and `sweep`, as a library: one front end is the
//! binary (clap, progress bars, messages), another a Python package.
//!
//! Why a crate of its own: what a run does (which files, in which order, what a resumed run
//! writes again) must not depend on who started it. The binary converts its arguments into
//! the option structs here and calls one function; every other caller does the same.
//!
//! - [`train()`]: DQN, DDPG, TD3 or SAC on push-v1 into a run directory, resumable
//!   ([`TrainTarget`], [`TrainOptions`]).
//! - [`evaluate()`] / [`evaluate_with()`]: one greedy pass over a panel, metrics and the audit
//!   log from the same pass ([`PolicySpec`], [`EvalOptions`], [`EvalRequest`]).
//! - [`run_sweep()`] / [`run_cell()`]: ablation grids, locally as child processes of the
//!   `pushbench` binary or as a Slurm job array ([`SweepOptions`], [`CellOptions`]).
//!
//! Progress goes to a [`Progress`] (the binary draws bars; [`Silent`] draws nothing);
//! cancellation is an `&AtomicBool` that the drivers poll (set it from a signal handler).

pub mod agent_config;
pub mod bench;
pub mod conditions;
mod error;
mod evaluation;
pub mod export;
mod external;
pub mod gemm_threads;
mod progress;
pub mod replay;
mod sweep;
pub mod tensorboard;
mod train;

pub use agent_config::{ActionSpaceKind, AgentConfig, AgentConfigExt};
pub use error::{RunsError, error_chain};
pub use evaluation::{
    BatchedRequest, DqnValues, EvalOptions, EvalRequest, PolicySpec, VideoJob, VideoRecorder, evaluate,
    evaluate_batched, evaluate_with,
};
pub use external::{ExternalRun, record_external_run};
pub use progress::{Finish, Progress, Silent, Unit};
pub use sweep::{
    Cell, CellOptions, CellTiming, ReportOptions, StaleCell, Sweep, SweepOptions, SweepOutcome, SweepTiming,
    TIMING_FILE, Variant, WorkSource, build_report, build_report_with, prepare_report, run_cell, run_sweep,
    write_report,
};
/// The discrete action set named `name`, for `what` (`train`, `eval`, …): an unknown name is
/// the task's error, a continuous set ([`task::ActionSet::PlanarBox`]) a
/// [`RunsError::ContinuousActionSet`].
pub fn discrete_action_set(name: &str, what: &'static str) -> Result<task::ActionSet, RunsError> {
    let set = task::ActionSet::from_name(name)?;
    if set.is_continuous() {
        return Err(RunsError::ContinuousActionSet { name: name.to_string(), what });
    }
    Ok(set)
}

pub use train::{
    NewRun, TRAINER, TrainOptions, TrainTarget, continuous_trainer_name, greedy_eval, observed_obs_dim,
    pixel_config, scene_record, train,
};

/// The git commit this library was built from, `+dirty` if tracked files differed from it at
/// build time (`unknown` outside a checkout): the provenance every run directory records. Set
/// by build.rs, so it names the code that runs, whatever directory the binary is started in.
pub const BUILD_COMMIT: &str = env!("PUSHBENCH_BUILD_COMMIT");

/// [`BUILD_COMMIT`], as the drivers record it.
pub fn git_commit() -> String {
    BUILD_COMMIT.to_string()
}
