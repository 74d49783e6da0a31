//! What to train and how: the option structs every front end fills (defaults are the command
//! line's).

use std::path::{Path, PathBuf};

/// Which run to train.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainTarget {
    /// Create a run directory.
    New(NewRun),
    /// Continue the run in this directory from its last saved state (it uses its own
    /// `config.toml`, seed and action set).
    Resume(PathBuf),
}

impl TrainTarget {
    /// A new run of `config` with `seed` into `dir`, or the resumption of the run `dir` already
    /// holds (it has a `run.json`).
    pub fn new_or_resume(dir: &Path, config: &Path, seed: u64) -> Self {
        if dir.join(rundir::RUN_FILE).exists() {
            TrainTarget::Resume(dir.to_path_buf())
        } else {
            TrainTarget::New(NewRun { seed, ..NewRun::new(config, dir) })
        }
    }
}

/// A run to create.
#[derive(Debug, Clone, PartialEq)]
pub struct NewRun {
    /// Agent config (TOML).
    pub config: PathBuf,
    /// Run directory to create (refused if it already holds a run).
    pub out: PathBuf,
    /// Run seed (network init, exploration, replay sampling, training episode seeds).
    pub seed: u64,
    /// Action set name; `None`: the config's natural set (`planar-9` for DQN, `planar-box` for
    /// the actor-critics: [`crate::AgentConfig::natural_action_set`]).
    pub action_set: Option<String>,
    /// Overrides the config's `total_timesteps`.
    pub total_timesteps: Option<u64>,
}

impl NewRun {
    /// `config` into `out` with seed 0, the config's natural action set, its own step count.
    pub fn new(config: &Path, out: &Path) -> Self {
        Self {
            config: config.to_path_buf(),
            out: out.to_path_buf(),
            seed: 0,
            action_set: None,
            total_timesteps: None,
        }
    }
}

/// How a run is trained (the defaults are the command line's).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Greedy evaluation on nominal seeds every this many env steps (0 = only at the end).
    pub eval_every: u64,
    /// Number of nominal tuning seeds (2000, 2001, …: panels/tune.toml, never a published
    /// panel's) in each periodic greedy evaluation.
    pub eval_seeds: u64,
    /// Save a checkpoint and the resumable state every this many env steps.
    pub checkpoint_every: u64,
    /// Write a metrics line every this many env steps.
    pub log_every: u64,
    /// MJCF scene.
    pub scene: PathBuf,
    /// Every this many gradient steps, write rows of the sampled minibatch to the training
    /// audit log `train-audit-from-STEP.mcap` (0 = off).
    pub audit_every: u64,
    /// Rows of each audited minibatch written to the log.
    pub audit_rows: usize,
    /// Mirror the logs' scalars into `tensorboard/` as a TensorBoard event file
    /// ([`crate::tensorboard`]).
    pub tensorboard: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            eval_every: 25_000,
            eval_seeds: 50,
            checkpoint_every: 25_000,
            log_every: 1_000,
            scene: PathBuf::from(sim::DEFAULT_SCENE),
            audit_every: 1000,
            audit_rows: 16,
            tensorboard: true,
        }
    }
}
