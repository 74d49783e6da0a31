//! What every learner's run shares, and what it provides to the driver ([`TrainingRun`]).
//!
//! Why a module of its own: the driver ([`super`]) uses the learners' parts ([`super::dqn`],
//! [`super::actor_critic`]) and both use this, so imports run one way.

use std::path::Path;

use agent::AgentError;
use gym::Policy;
use rundir::RunMeta;
use serde_json::json;
use task::pixels::{PixelConfig, PixelPushEnv};
use task::{ActionSet, Condition, EndReason, PushEnv, StepInfo, TaskError};

use super::options::TrainOptions;
use crate::{Progress, RunsError};

/// Whether the task ended a training episode with [`EndReason::Success`] (its last step's info
/// says how it ended).
pub(crate) fn ended_in_success(ep: &agent::EpisodeSummary<StepInfo>) -> bool {
    ep.last_info.end == Some(EndReason::Success)
}

/// A periodic greedy evaluation's result: success rate, mean return, mean length.
pub(crate) type EvalSummary = (f64, f64, f64);

/// Greedy success of `policy` on `env` over the tuning panel's nominal seeds `2000..2000+n`
/// ([`eval::TUNING_SEED_START`], panels/tune.toml), which no published panel uses: what a run
/// reports while it trains, and what tuning looks at, never touches the seeds it is published
/// on. Any learner, discrete or continuous: returns (success rate, mean return, mean length).
pub fn greedy_eval(policy: &mut dyn Policy, env: &mut DynTaskEnv, n: u64) -> Result<EvalSummary, RunsError> {
    let cond = Condition::nominal();
    let (mut wins, mut ret, mut len) = (0u64, 0.0, 0u64);
    let start = eval::TUNING_SEED_START;
    for seed in start..start + n {
        let mut o = env.reset(seed, &cond)?;
        policy.reset(seed);
        loop {
            let action = policy.act(&o).map_err(|message| eval::EvalError::Policy {
                episodes: format!("tuning seed {seed}"),
                message,
            })?;
            let s = env.step(action.as_ref())?;
            ret += s.reward;
            len += 1;
            if let Some(end) = s.info.end {
                wins += u64::from(end == EndReason::Success);
                break;
            }
            o = s.obs;
        }
    }
    let k = n.max(1) as f64;
    Ok((wins as f64 / k, ret / k, len as f64 / k))
}

/// The episodes of one log interval.
#[derive(Debug, Default)]
struct EpisodeWindow {
    returns: Vec<f64>,
    lengths: Vec<f64>,
    successes: u64,
    /// Per training-condition component: (returns, successes).
    by_condition: std::collections::BTreeMap<u32, (Vec<f64>, u64)>,
}

/// Finished training episodes: this log interval's, and the success of the last 100 (the
/// progress message's rate).
#[derive(Debug, Default)]
pub(crate) struct Episodes {
    window: EpisodeWindow,
    recent: std::collections::VecDeque<bool>,
}

impl Episodes {
    /// Adds a finished episode (`success`: the task ended it with [`EndReason::Success`]).
    pub(crate) fn push(&mut self, ep: &agent::EpisodeSummary<StepInfo>, success: bool) {
        let w = &mut self.window;
        w.returns.push(ep.episode_return);
        w.lengths.push(ep.length as f64);
        w.successes += u64::from(success);
        let group = w.by_condition.entry(ep.condition).or_default();
        group.0.push(ep.episode_return);
        group.1 += u64::from(success);
        self.recent.push_back(success);
        if self.recent.len() > 100 {
            self.recent.pop_front();
        }
    }

    pub(crate) fn recent_success_rate(&self) -> f64 {
        self.recent.iter().filter(|x| **x).count() as f64 / self.recent.len().max(1) as f64
    }

    /// Moves the interval's episodes into `line` (`charts/…`, and `train/NAME/…` per
    /// training-condition component, named by `component_names`).
    pub(crate) fn take_into(&mut self, line: &mut JsonMap, component_names: &[String]) {
        let w = std::mem::take(&mut self.window);
        let Some(v) = mean(&w.returns) else { return };
        line.insert("charts/episodic_return".into(), json!(v));
        line.insert("charts/episodic_length".into(), json!(mean(&w.lengths)));
        line.insert("charts/success_rate".into(), json!(w.successes as f64 / w.returns.len() as f64));
        line.insert("charts/episodes".into(), json!(w.returns.len()));
        // The same per training condition (its component name; `nominal` without
        // [[training_conditions]]).
        for (component, (returns, wins)) in &w.by_condition {
            let name = component_names.get(*component as usize).map_or("?", String::as_str);
            line.insert(format!("train/{name}/episodic_return"), json!(mean(returns)));
            line.insert(format!("train/{name}/success_rate"), json!(*wins as f64 / returns.len() as f64));
            line.insert(format!("train/{name}/episodes"), json!(returns.len()));
        }
    }
}

/// A metrics line under construction.
pub(crate) type JsonMap = serde_json::Map<String, serde_json::Value>;

pub(crate) fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// `train/td_error_p50`, `_p95`, `_p99`: quantiles of the interval's |TD errors|.
pub(crate) fn insert_td_error_quantiles(line: &mut JsonMap, abs_td: &[f32]) {
    let mut abs_td: Vec<f64> = abs_td.iter().map(|&d| f64::from(d)).collect();
    abs_td.sort_by(f64::total_cmp);
    for (name, q) in [("p50", 0.5), ("p95", 0.95), ("p99", 0.99)] {
        line.insert(format!("train/td_error_{name}"), json!(eval::stats::quantile_sorted(&abs_td, q)));
    }
}

/// What the run directory needs of a learner's trainer: [`agent::Trainer`] over any learner.
pub(crate) trait RunTrainer: Sized {
    /// Counters now.
    fn progress(&self) -> agent::trainer::Progress;
    /// The networks as a checkpoint.
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError>;
    /// Everything resume needs.
    fn state_bytes(&self) -> Result<Vec<u8>, AgentError>;
    /// The whole config, as checkpoint sidecars record it.
    fn config_toml(&self) -> Result<String, AgentError>;
    /// The loop's settings (collector, `train_freq`, …).
    fn settings(&self) -> agent::learner::LoopSettings;
    /// The trainer [`RunTrainer::state_bytes`] saved into `path`.
    fn load_state(path: &Path) -> Result<Self, AgentError>;
}

impl<L: agent::Learner> RunTrainer for agent::Trainer<L> {
    fn progress(&self) -> agent::trainer::Progress {
        agent::Trainer::<L>::progress(self)
    }
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        agent::Trainer::<L>::checkpoint_bytes(self)
    }
    fn state_bytes(&self) -> Result<Vec<u8>, AgentError> {
        agent::Trainer::<L>::state_bytes(self)
    }
    fn config_toml(&self) -> Result<String, AgentError> {
        agent::LearnerConfig::to_toml(self.config())
    }
    fn settings(&self) -> agent::learner::LoopSettings {
        agent::LearnerConfig::settings(self.config())
    }
    fn load_state(path: &Path) -> Result<Self, AgentError> {
        agent::Trainer::<L>::load_state(path)
    }
}

/// What the driver ([`super::train`]) needs of one learner's run: DQN ([`super::dqn`]) and
/// the actor-critics ([`super::actor_critic`]). Everything else — creating or resuming the
/// run directory, boundaries, logs, evaluations, checkpoints, the resumable state, status,
/// cancellation — is the driver's, the same for both.
pub(crate) trait TrainingRun: Sized {
    /// Its trainer.
    type Trainer: RunTrainer;
    /// Its config.
    type Config;

    /// `run.json`'s `trainer` for a run of `config`.
    fn trainer_name(config: &Self::Config) -> String;
    /// `config` with `total_timesteps` replaced, validated again.
    fn set_total_timesteps(config: &mut Self::Config, total: u64) -> Result<(), AgentError>;
    /// The whole config as the run directory keeps it.
    fn config_toml(config: &Self::Config) -> Result<String, AgentError>;
    /// The training-condition distribution of `config` in one line.
    fn describe_conditions(config: &Self::Config) -> String;
    /// The action set a new run acts in (`name`, or the config's natural one), if it can.
    fn action_set(config: &Self::Config, name: Option<&str>) -> Result<ActionSet, RunsError>;
    /// A new run's trainer; refuses (typed, before the run directory exists) a config that
    /// cannot run, its replay too large for the memory included.
    fn new_trainer(config: &Self::Config, actions: ActionSet, seed: u64)
    -> Result<Self::Trainer, AgentError>;
    /// What a new run of `config` observes (`run.json`'s `observation` and `renderer`),
    /// checked by making its environment once: state runs observe the vector.
    fn observe(
        config: &Self::Config,
        actions: ActionSet,
        opts: &TrainOptions,
    ) -> Result<Observed, RunsError> {
        let _ = (config, actions, opts);
        Ok(Observed::default())
    }
    /// The trainer of a run resumed before its first save, from its own config and `run.json`.
    fn restart_trainer(config: &Self::Config, meta: &RunMeta) -> Result<Self::Trainer, RunsError>;
    /// The run around `trainer` in `dir`: its environments (on the run's own action set, checked
    /// again) and statistics.
    fn open(
        trainer: Self::Trainer,
        meta: &RunMeta,
        dir: &Path,
        opts: &TrainOptions,
        progress: &mut dyn Progress,
    ) -> Result<Self, RunsError>;

    /// The trainer.
    fn trainer(&self) -> &Self::Trainer;
    /// The run's env-step budget.
    fn total_timesteps(&self) -> u64;
    /// Names of the training-condition components, in tag order (metrics are grouped by them).
    fn component_names(&self) -> Vec<String>;
    /// Trains until `boundary` env steps, adding each finished episode to `episodes` and each
    /// update to the run's own interval statistics.
    fn advance(&mut self, boundary: u64, episodes: &mut Episodes) -> Result<(), RunsError>;
    /// Moves the interval's update statistics into `line`; returns the learner's part of the
    /// progress message (`ε 0.050 · loss 0.0123`).
    fn take_update_stats(&mut self, line: &mut JsonMap) -> String;
    /// Greedy evaluation on `seeds` nominal tuning seeds ([`tuning_eval`]).
    fn greedy_eval(&mut self, seeds: u64) -> Result<EvalSummary, RunsError>;
    /// The training-condition distribution in one line (`agent::conditions::describe`).
    fn training_conditions(&self) -> String;
    /// Training reached its budget (close what the run keeps open).
    fn finish(&mut self) -> Result<(), RunsError> {
        Ok(())
    }
    /// Env steps taken.
    fn env_steps(&self) -> u64 {
        self.trainer().progress().env_steps
    }
}

/// push-v1 in either observation mode, behind one type.
pub type DynTaskEnv = dyn gym::Env<Condition = Condition, Info = StepInfo, Error = TaskError> + Send;

/// What a run observes, as `run.json` records it ([`rundir::RunMeta::observation`],
/// [`rundir::RunMeta::renderer`]); both `None` for the state vector.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Observed {
    pub observation: Option<String>,
    pub renderer: Option<String>,
}

/// push-v1 on `opts.scene` with `actions`, observed through `pixels`' frames when given, with
/// what it observes. A pixel environment's renderer names itself, or the run is refused:
/// the renderer is part of an image result's identity.
pub(crate) fn task_env(
    opts: &TrainOptions,
    actions: ActionSet,
    pixels: Option<PixelConfig>,
) -> Result<(Box<DynTaskEnv>, Observed), RunsError> {
    let env = PushEnv::with_scene(load_scene(opts)?, actions)?;
    let Some(pixels) = pixels else {
        return Ok((Box::new(env), Observed::default()));
    };
    let mut env = PixelPushEnv::new(env, pixels)?;
    let renderer = env.gl_identity().ok_or_else(|| {
        RunsError::from(TaskError::Pixels(
            "the renderer's GL vendor and renderer strings cannot be read".into(),
        ))
    })?;
    let observed = Observed { observation: Some(pixels.label()), renderer: Some(renderer) };
    Ok((Box::new(env), observed))
}

/// Loads `opts.scene`.
pub(crate) fn load_scene(opts: &TrainOptions) -> Result<sim::Sim, RunsError> {
    sim::Sim::load(&opts.scene).map_err(|source| RunsError::Scene { path: opts.scene.clone(), source })
}
