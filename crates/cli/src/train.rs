//! `pushbench train`: any of the four learners — DQN, DDPG, TD3, SAC (the config's `algorithm`
//! says which) — on push-v1 into a self-describing run directory, resumable. The driver is
//! `runs::train`; this module is its command line.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Agent config (TOML): DQN (configs/dqn.toml) or DDPG/TD3/SAC (configs/td3.toml, …; its
    /// `algorithm` key). Required for a new run; a resumed run uses its own config.toml.
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Run seed (network init, exploration, replay sampling, training episode seeds).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory to create.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory from its last saved state.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Override the config's total_timesteps.
    #[arg(long)]
    pub total_timesteps: Option<u64>,
    /// Greedy evaluation on nominal seeds every this many env steps (0 = only at the end).
    #[arg(long, default_value_t = 25_000)]
    pub eval_every: u64,
    /// Number of nominal tuning seeds (2000, 2001, …; panels/tune.toml, never a published
    /// panel's) in each periodic greedy evaluation.
    #[arg(long, default_value_t = 50)]
    pub eval_seeds: u64,
    /// Save a checkpoint and the resumable state every this many env steps.
    #[arg(long, default_value_t = 25_000)]
    pub checkpoint_every: u64,
    /// Write a metrics line every this many env steps.
    #[arg(long, default_value_t = 1_000)]
    pub log_every: u64,
    /// Action set (default: the config's own — planar-9 for DQN, planar-box for DDPG, TD3
    /// and SAC; a learner on a set of the other kind is refused).
    #[arg(long)]
    pub action_set: Option<String>,
    /// MJCF scene.
    #[arg(long, default_value = sim::DEFAULT_SCENE)]
    pub scene: PathBuf,
    /// Every this many gradient steps, write rows of the sampled minibatch to the training
    /// audit log `train-audit-from-STEP.mcap` (0 = off). DQN runs only: an actor-critic run
    /// writes none (and says so).
    #[arg(long, default_value_t = 1000)]
    pub audit_every: u64,
    /// Rows of each audited minibatch written to the log.
    #[arg(long, default_value_t = 16)]
    pub audit_rows: usize,
    /// Threads for the networks' matrix products (default 1; MATMUL_NUM_THREADS, if set,
    /// wins). The trained bytes are the same for any count. One, because a second product
    /// thread made the [256, 256] update no faster on 2 cores (it waits as long as it saves),
    /// and the pipelined collector (`collector = "pipelined"`) wants the second core for the
    /// environment.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write no TensorBoard event files (by default RUN/tensorboard/ mirrors metrics.jsonl and
    /// timing.jsonl: `tensorboard --logdir runs`).
    #[arg(long)]
    pub no_tensorboard: bool,
}

impl TrainArgs {
    /// The library's description of the run these arguments ask for.
    pub fn target(&self) -> runs::TrainTarget {
        match (&self.resume, &self.config, &self.out) {
            (Some(dir), _, _) => runs::TrainTarget::Resume(dir.clone()),
            (None, Some(config), Some(out)) => runs::TrainTarget::New(runs::NewRun {
                seed: self.seed,
                action_set: self.action_set.clone(),
                total_timesteps: self.total_timesteps,
                ..runs::NewRun::new(config, out)
            }),
            _ => unreachable!("clap requires --config and --out without --resume"),
        }
    }

    /// The library's training options.
    pub fn options(&self) -> runs::TrainOptions {
        runs::TrainOptions {
            eval_every: self.eval_every,
            eval_seeds: self.eval_seeds,
            checkpoint_every: self.checkpoint_every,
            log_every: self.log_every,
            scene: self.scene.clone(),
            audit_every: self.audit_every,
            audit_rows: self.audit_rows,
            tensorboard: !self.no_tensorboard,
        }
    }
}

/// Runs training per `args`; returns the run directory.
pub fn run(args: &TrainArgs, interrupted: &AtomicBool) -> Result<PathBuf> {
    Ok(runs::train(&args.target(), &args.options(), &mut crate::progress::Bars::default(), interrupted)?)
}
