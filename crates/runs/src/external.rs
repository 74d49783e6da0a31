//! Run directories for policies that pushbench did not train: the scripted reference, or an
//! agent trained by another program (Stable-Baselines3 through the Python package) and
//! evaluated by pushbench's evaluator. The report reads them like any run: one home for what
//! such a directory holds, so every front end writes the same thing.

use std::path::{Path, PathBuf};

use rundir::{RunMeta, RunState};
use serde_json::json;

use crate::RunsError;

/// What a run made elsewhere records about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalRun {
    /// The report's variant label (`sb3-dqn`, `scripted`).
    pub variant: String,
    /// Its seed (the trainer's seed; 0 for a policy without one).
    pub seed: u64,
    /// What trained it (`stable-baselines3 2.9.2 DQN`, `scripted reference`).
    pub trainer: String,
    /// The action set it acts in.
    pub action_set: task::ActionSet,
    /// The scene it trained on.
    pub scene: PathBuf,
    /// Its hyperparameters as TOML, written to `config.toml` (`None`: no config).
    pub config_toml: Option<String>,
    /// Its learning curve, `(env steps, greedy success on the tuning seeds)`, written to
    /// `metrics.jsonl` as `eval/success_rate` lines (may be empty).
    pub curve: Vec<(u64, f64)>,
    /// The conditions it trained under, in words (`nominal` for the Gymnasium env's default).
    pub training_conditions: String,
}

/// Writes `dir/run.json`, `config.toml` (if any), `metrics.jsonl` and a complete
/// `status.json` for `run`. The evaluation goes into `dir/eval/` (`rundir::EVAL_DIR`) through
/// [`crate::evaluate`] / [`crate::evaluate_batched`].
pub fn record_external_run(dir: &Path, run: &ExternalRun) -> Result<(), RunsError> {
    std::fs::create_dir_all(dir).map_err(crate::error::io("creating", dir))?;
    let meta = RunMeta {
        format: rundir::RUN_FORMAT.into(),
        spec_version: task::SPEC_VERSION.into(),
        mujoco_version: sim::check_mujoco_version()?.into(),
        commit: crate::git_commit(),
        seed: run.seed,
        action_set: run.action_set.name().into(),
        config_source: run.variant.clone(),
        scene: Some(crate::train::scene_record(&run.scene)?),
        trainer: run.trainer.clone(),
        training_conditions: run.training_conditions.clone(),
        observation: None,
        renderer: None,
    };
    if let Some(toml) = &run.config_toml {
        rundir::write_atomic(&dir.join(rundir::CONFIG_FILE), toml.as_bytes())?;
    }
    let mut lines = String::new();
    for (step, success) in &run.curve {
        lines.push_str(&json!({"global_step": step, "eval/success_rate": success}).to_string());
        lines.push('\n');
    }
    rundir::write_atomic(&dir.join(rundir::METRICS_FILE), lines.as_bytes())?;
    meta.write(dir)?;
    let last = run.curve.last().map_or(0, |(s, _)| *s);
    rundir::write_status(dir, RunState::Complete, last, last)?;
    Ok(())
}
