//! Training: DQN on push-v1 into a self-describing run directory, resumable.
//!
//! Run directory (file names and types in `rundir`):
//! - `config.toml` — the whole agent config; `run.json` — seed, action set, spec/MuJoCo
//!   versions, commit; `status.json` — running / complete / interrupted.
//! - `metrics.jsonl` — one JSON object per log interval, CleanRL-style names, deterministic
//!   (no wall-clock values: a resumed run writes the same bytes); `timing.jsonl` — `charts/SPS`.
//! - `checkpoints/step-NNNNNNNNN.safetensors` + `.json` sidecar (config, versions, commit, step,
//!   sha256) and `checkpoints/latest.json`.
//! - `trainer_state.safetensors` + `trainer_state.json`: everything resume needs (networks,
//!   Adam moments, replay, RNGs, counters) and the byte length of the logs at that point.
//!
//! The number of threads the Q-network's matrix products use is a process setting, not an
//! option here: see [`crate::gemm_threads`].

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use agent::{DqnConfig, TrainEvent, Trainer};
use gym::{Env, Policy, Step};
use rundir::{CHECKPOINT_FORMAT, CheckpointMeta, RUN_FORMAT, RunMeta, RunState, TrainerStateMeta};
use serde_json::json;
use task::{ActionSet, Condition, EndReason, PushEnv, StepInfo, TaskError};

use crate::error::io;
use crate::{AgentConfig, Finish, Progress, RunsError, Unit};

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
        }
    }
}

/// How each episode of a [`Tracked`] env ended, oldest first; the trainer's episode-end event
/// takes the front (with the pipelined collector several episodes may end before their events
/// arrive).
pub(crate) type Ends = std::sync::Arc<std::sync::Mutex<std::collections::VecDeque<EndReason>>>;

/// An env that remembers how its episodes ended (the trainers only see terminated/truncated,
/// and a run's success rate needs the task's end reason): [`PushEnv`] for DQN,
/// [`crate::continuous::PushBoxEnv`] for the actor-critics.
#[derive(Debug)]
pub(crate) struct Tracked<E> {
    pub(crate) env: E,
    pub(crate) ends: Ends,
}

impl<E> Tracked<E> {
    /// `env`, recording into a fresh queue (clone [`Tracked::ends`] to read it).
    pub(crate) fn new(env: E) -> Self {
        Self { env, ends: Ends::default() }
    }

    /// Records `step`'s end reason, if it ended the episode; passes the step on.
    pub(crate) fn record(&self, step: Step<StepInfo>) -> Step<StepInfo> {
        if let Some(end) = step.info.end {
            self.ends.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push_back(end);
        }
        step
    }
}

/// Whether the oldest unclaimed episode of `ends` was a success (claims it).
pub(crate) fn claim_success(ends: &Ends) -> bool {
    ends.lock().unwrap_or_else(std::sync::PoisonError::into_inner).pop_front() == Some(EndReason::Success)
}

impl Env for Tracked<PushEnv> {
    type Condition = Condition;
    type Info = StepInfo;
    type Error = TaskError;
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn n_actions(&self) -> usize {
        self.env.n_actions()
    }
    fn reset(&mut self, seed: u64, c: &Condition) -> Result<Vec<f32>, TaskError> {
        self.env.reset(seed, c)
    }
    fn step(&mut self, a: usize) -> Result<Step<StepInfo>, TaskError> {
        let s = self.env.step(a)?;
        Ok(self.record(s))
    }
}

/// One greedy policy on its own evaluation env: what [`tuning_eval`] rolls out.
pub(crate) trait GreedyRollout {
    /// What acting or stepping can fail with.
    type Error;
    /// Starts episode `seed` (env and policy); returns the first observation.
    fn reset(&mut self, seed: u64, condition: &Condition) -> Result<Vec<f32>, Self::Error>;
    /// The policy's action for `obs`, applied.
    fn act_and_step(&mut self, obs: &[f32]) -> Result<Step<StepInfo>, Self::Error>;
}

struct DiscreteRollout<'a> {
    policy: &'a mut dyn Policy,
    env: &'a mut PushEnv,
}

impl GreedyRollout for DiscreteRollout<'_> {
    type Error = TaskError;
    fn reset(&mut self, seed: u64, condition: &Condition) -> Result<Vec<f32>, TaskError> {
        let o = self.env.reset(seed, condition)?;
        self.policy.reset(seed);
        Ok(o)
    }
    fn act_and_step(&mut self, obs: &[f32]) -> Result<Step<StepInfo>, TaskError> {
        self.env.step(self.policy.act(obs))
    }
}

/// A periodic greedy evaluation's result: success rate, mean return, mean length.
pub(crate) type EvalSummary = (f64, f64, f64);

/// Greedy success of `rollout` on the tuning panel's nominal seeds `2000..2000+n`
/// ([`eval::TUNING_SEED_START`], panels/tune.toml), which no published panel uses: what a run
/// reports while it trains, and what tuning looks at, never touches the seeds it is published
/// on. Any learner, discrete or continuous.
pub(crate) fn tuning_eval<R: GreedyRollout>(rollout: &mut R, n: u64) -> Result<EvalSummary, R::Error> {
    let cond = Condition::nominal();
    let (mut wins, mut ret, mut len) = (0u64, 0.0, 0u64);
    let start = eval::TUNING_SEED_START;
    for seed in start..start + n {
        let mut o = rollout.reset(seed, &cond)?;
        loop {
            let s = rollout.act_and_step(&o)?;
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

/// [`tuning_eval`] of a discrete greedy `policy` on `env`. Returns (success rate, mean return,
/// mean length).
pub fn greedy_eval(policy: &mut dyn Policy, env: &mut PushEnv, n: u64) -> Result<(f64, f64, f64), TaskError> {
    tuning_eval(&mut DiscreteRollout { policy, env }, n)
}

/// Audit records of the first `rows` rows of a sampled minibatch. Values are recomputed in f64
/// from the f32 quantities the learner used (its own δ agrees to f32 rounding), so each record
/// passes `pushbench audit --verify` on its own fields.
fn replay_records(
    run: &str,
    schedule: &crate::conditions::TrainingSchedule,
    view: &agent::UpdateView<'_>,
    replay: &agent::replay::ReplayBuffer,
    rows: usize,
    epsilon: f64,
    actions: ActionSet,
) -> Vec<audit::TransitionRecord> {
    let d = view.batch.obs.len() / view.batch.actions.len().max(1);
    let a = view.n_actions;
    (0..rows.min(view.batch.actions.len()))
        .map(|i| {
            let idx = view.batch.indices[i];
            let [episode, step, component] = replay.tag(idx);
            // The label names the drawn values; the component is the one replay kept at
            // collection time, and they agree unless the episode ↔ condition link broke.
            let drawn = schedule.drawn(u64::from(episode));
            let label = if drawn.component == component {
                drawn.label
            } else {
                format!("{} (tag {component} ≠ drawn component {})", drawn.label, drawn.component)
            };
            let (_, truncated) = replay.flags(idx);
            let action = view.batch.actions[i];
            let terminated = view.batch.terminated[i] != 0.0;
            let q_all: Option<Vec<f64>> =
                view.q_values.map(|q| q[i * a..(i + 1) * a].iter().map(|&v| f64::from(v)).collect());
            let online_q = q_all.as_ref().map(|q| q[action]);
            let gamma = f64::from(view.batch.discounts[i]);
            let next_value = f64::from(view.bootstrap[i]);
            let reward = f64::from(view.batch.rewards[i]);
            let bootstrap = gamma * if terminated { 0.0 } else { 1.0 } * next_value;
            let target_y = reward + bootstrap;
            audit::TransitionRecord {
                run: run.to_string(),
                episode: u64::from(episode),
                step,
                seed: agent::seeding::episode_seed(schedule.seed(), u64::from(episode)),
                source: format!("replay: {label}"),
                condition: label,
                obs_hash: audit::obs_hash(&view.batch.obs[i * d..(i + 1) * d]),
                next_obs_hash: audit::obs_hash(&view.batch.next_obs[i * d..(i + 1) * d]),
                action_id: Some(action as u32),
                action_name: Some(actions.get(action).map(|x| x.name).unwrap_or("?").into()),
                action: None,
                critic_q: None,
                bootstrap_next_action: None,
                reward,
                terms: None,
                terminated,
                truncated: truncated && !terminated,
                gamma: Some(gamma),
                online_q,
                greedy_action: q_all
                    .as_ref()
                    .map(|q| (0..a).fold(0, |b, j| if q[j] > q[b] { j } else { b }) as u32),
                q_all,
                next_value: Some(next_value),
                bootstrap_action: Some(view.bootstrap_action(i) as u32),
                bootstrap_source: Some(view.bootstrap_source.into()),
                bootstrap: Some(bootstrap),
                target_y: Some(target_y),
                td_error: online_q.map(|q| target_y - q),
                epsilon,
                priority: view.priorities.map(|p| f64::from(p[i])),
                importance_weight: view.importance_weights.map(|w| f64::from(w[i])),
                value_std: None,
            }
        })
        .collect()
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
    pub(crate) fn push(&mut self, ep: &agent::EpisodeSummary, success: bool) {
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

    fn recent_success_rate(&self) -> f64 {
        self.recent.iter().filter(|x| **x).count() as f64 / self.recent.len().max(1) as f64
    }

    /// Moves the interval's episodes into `line` (`charts/…`, and `train/NAME/…` per
    /// training-condition component, named by `component_names`).
    fn take_into(&mut self, line: &mut JsonMap, component_names: &[String]) {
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

/// What the run directory needs of a learner's trainer (DQN's [`Trainer`], the
/// actor-critics' `ContinuousTrainer`): both have these methods under these names.
pub(crate) trait RunTrainer: Sized {
    /// Counters now.
    fn progress(&self) -> agent::trainer::Progress;
    /// The networks as a checkpoint.
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, agent::AgentError>;
    /// Everything resume needs.
    fn state_bytes(&self) -> Result<Vec<u8>, agent::AgentError>;
    /// The whole config, as checkpoint sidecars record it.
    fn config_toml(&self) -> Result<String, agent::AgentError>;
    /// The trainer [`RunTrainer::state_bytes`] saved into `path`.
    fn load_state(path: &Path) -> Result<Self, agent::AgentError>;
}

macro_rules! run_trainer {
    ($($t:ty),*) => {$(
        impl RunTrainer for $t {
            fn progress(&self) -> agent::trainer::Progress {
                <$t>::progress(self)
            }
            fn checkpoint_bytes(&self) -> Result<Vec<u8>, agent::AgentError> {
                <$t>::checkpoint_bytes(self)
            }
            fn state_bytes(&self) -> Result<Vec<u8>, agent::AgentError> {
                <$t>::state_bytes(self)
            }
            fn config_toml(&self) -> Result<String, agent::AgentError> {
                self.config().to_toml_string()
            }
            fn load_state(path: &Path) -> Result<Self, agent::AgentError> {
                <$t>::load_state(path)
            }
        }
    )*};
}
run_trainer!(Trainer, agent::continuous::ContinuousTrainer);

/// What the training loop ([`drive`]) needs of one learner's run: DQN here, the actor-critics
/// in [`crate::train_continuous`]. Everything else — boundaries, logs, evaluations,
/// checkpoints, the resumable state, status, cancellation — is the loop's, the same for both.
pub(crate) trait TrainingRun {
    /// Its trainer.
    type Trainer: RunTrainer;
    /// The trainer.
    fn trainer(&self) -> &Self::Trainer;
    /// The run's env-step budget.
    fn total_timesteps(&self) -> u64;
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

/// `metrics.jsonl` and `timing.jsonl`, open for appending.
pub(crate) struct RunLogs {
    metrics_path: PathBuf,
    timing_path: PathBuf,
    metrics: std::fs::File,
    timing: std::fs::File,
}

impl RunLogs {
    fn open(dir: &Path) -> Result<Self, RunsError> {
        let open_append = |path: &Path| -> Result<std::fs::File, RunsError> {
            std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(io("opening", path))
        };
        let metrics_path = dir.join(rundir::METRICS_FILE);
        let timing_path = dir.join(rundir::TIMING_FILE);
        Ok(Self {
            metrics: open_append(&metrics_path)?,
            timing: open_append(&timing_path)?,
            metrics_path,
            timing_path,
        })
    }

    fn metrics_line(&mut self, line: &serde_json::Value) -> Result<(), RunsError> {
        writeln!(self.metrics, "{line}").map_err(io("writing", &self.metrics_path))
    }

    fn timing_line(&mut self, line: &serde_json::Value) -> Result<(), RunsError> {
        writeln!(self.timing, "{line}").map_err(io("writing", &self.timing_path))
    }

    /// Syncs both logs; returns their lengths (metrics, timing).
    fn sync(&mut self) -> Result<(u64, u64), RunsError> {
        let len = |f: &mut std::fs::File, path: &Path| -> Result<u64, RunsError> {
            f.sync_all().map_err(io("syncing", path))?;
            Ok(f.metadata().map_err(io("reading the length of", path))?.len())
        };
        Ok((len(&mut self.metrics, &self.metrics_path)?, len(&mut self.timing, &self.timing_path)?))
    }
}

/// Trains `target` per `opts`; returns the run directory. Any learner: the config file (a new
/// run's, or a resumed run's `config.toml`) says which ([`AgentConfig`]). Stops at the next
/// step boundary when `cancel` is set (status `interrupted`, resumable).
pub fn train(
    target: &TrainTarget,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let config = match target {
        TrainTarget::New(new) => AgentConfig::from_toml_file(&new.config)?,
        TrainTarget::Resume(dir) => {
            // A directory without a run is refused naming run.json, before its config.
            RunMeta::read(dir)?;
            AgentConfig::from_toml_file(&dir.join(rundir::CONFIG_FILE))?
        }
    };
    match config {
        AgentConfig::Dqn(config) => train_dqn(target, config, opts, progress, cancel),
        AgentConfig::Continuous(config) => {
            crate::train_continuous::train_continuous(target, config, opts, progress, cancel)
        }
    }
}

/// The DQN run [`drive`] trains.
struct DqnRun {
    trainer: Trainer,
    config: DqnConfig,
    env: Tracked<PushEnv>,
    ends: Ends,
    eval_env: PushEnv,
    schedule: crate::conditions::TrainingSchedule,
    actions: ActionSet,
    audit_every: u64,
    audit_rows: usize,
    run_name: String,
    audit_path: PathBuf,
    audit_log: Option<audit::AuditWriter>,
    losses: Vec<f64>,
    qs: Vec<f64>,
    grad_norms: Vec<f64>,
    abs_td: Vec<f32>,
}

impl TrainingRun for DqnRun {
    type Trainer = Trainer;
    fn trainer(&self) -> &Trainer {
        &self.trainer
    }
    fn total_timesteps(&self) -> u64 {
        self.config.total_timesteps
    }
    fn advance(&mut self, boundary: u64, episodes: &mut Episodes) -> Result<(), RunsError> {
        let mut audit_error: Option<audit::AuditError> = None;
        let Self {
            trainer,
            config,
            env,
            ends,
            schedule,
            actions,
            audit_every,
            audit_rows,
            run_name,
            audit_path,
            audit_log,
            losses,
            qs,
            grad_norms,
            abs_td,
            ..
        } = self;
        trainer.run_until_scheduled(env, schedule, boundary, |ev| match ev {
            TrainEvent::Update { stats, td_errors, view, replay, env_steps } => {
                if *audit_every > 0
                    && stats.gradient_step.is_multiple_of(*audit_every)
                    && audit_error.is_none()
                {
                    let records = replay_records(
                        run_name,
                        schedule,
                        &view,
                        replay,
                        *audit_rows,
                        config.epsilon_at(env_steps),
                        *actions,
                    );
                    let mut write = || -> Result<(), audit::AuditError> {
                        if audit_log.is_none() {
                            let mut meta = std::collections::BTreeMap::new();
                            meta.insert("spec_version".to_string(), task::SPEC_VERSION.to_string());
                            meta.insert("mujoco_version".to_string(), sim::MUJOCO_VERSION.to_string());
                            meta.insert("run".to_string(), run_name.clone());
                            meta.insert("source".to_string(), "sampled replay minibatches".to_string());
                            let optional = audit::OptionalFields {
                                prioritized: config.replay.kind == agent::ReplayKind::Prioritized,
                                value_spread: false,
                            };
                            *audit_log =
                                Some(audit::AuditWriter::create_declaring(&*audit_path, &meta, optional)?);
                        }
                        let w = audit_log.as_mut().expect("opened above");
                        for r in &records {
                            w.write_transition(r, stats.gradient_step * audit::STEP_NS)?;
                        }
                        Ok(())
                    };
                    if let Err(e) = write() {
                        audit_error = Some(e);
                    }
                }
                losses.push(f64::from(stats.loss));
                qs.push(f64::from(stats.mean_q));
                grad_norms.push(f64::from(stats.grad_norm));
                abs_td.extend(td_errors.iter().map(|d| d.abs()));
            }
            TrainEvent::EpisodeEnd(ep) => episodes.push(&ep, claim_success(ends)),
        })?;
        match audit_error {
            Some(source) => Err(RunsError::TrainAudit { source }),
            None => Ok(()),
        }
    }
    fn take_update_stats(&mut self, line: &mut JsonMap) -> String {
        let losses = std::mem::take(&mut self.losses);
        let qs = std::mem::take(&mut self.qs);
        let grad_norms = std::mem::take(&mut self.grad_norms);
        let abs_td = std::mem::take(&mut self.abs_td);
        line.insert("charts/epsilon".into(), json!(self.trainer.epsilon()));
        if let Some(v) = mean(&losses) {
            line.insert("losses/td_loss".into(), json!(v));
            line.insert("losses/q_values".into(), json!(mean(&qs)));
            line.insert("losses/grad_norm".into(), json!(mean(&grad_norms)));
            insert_td_error_quantiles(line, &abs_td);
        }
        format!(
            "ε {:.3} · loss {}",
            self.trainer.epsilon(),
            mean(&losses).map(|l| format!("{l:.4}")).unwrap_or_else(|| "-".into())
        )
    }
    fn greedy_eval(&mut self, seeds: u64) -> Result<EvalSummary, RunsError> {
        let mut policy = self.trainer.greedy_policy();
        Ok(greedy_eval(&mut policy, &mut self.eval_env, seeds)?)
    }
    fn training_conditions(&self) -> String {
        agent::conditions::describe(self.trainer.config().training_conditions.as_deref())
    }
    fn finish(&mut self) -> Result<(), RunsError> {
        if let Some(w) = self.audit_log.take() {
            w.finish().map_err(|source| RunsError::AuditFinish { path: self.audit_path.clone(), source })?;
        }
        Ok(())
    }
}

/// Loads `opts.scene`.
pub(crate) fn load_scene(opts: &TrainOptions) -> Result<sim::Sim, RunsError> {
    sim::Sim::load(&opts.scene).map_err(|source| RunsError::Scene { path: opts.scene.clone(), source })
}

fn train_dqn(
    target: &TrainTarget,
    config: DqnConfig,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let (dir, trainer, run_meta) = match target {
        TrainTarget::Resume(dir) => {
            let (trainer, meta) = open_for_resume(dir, opts, progress, |meta| {
                let n = crate::discrete_action_set(&meta.action_set, "train")?.len();
                Ok(Trainer::new(&config, task::obs::OBS_DIM, n, meta.seed)?)
            })?;
            (dir.clone(), trainer, meta)
        }
        TrainTarget::New(new) => create_run(new, config, opts)?,
    };
    let actions = crate::discrete_action_set(&run_meta.action_set, "train")?;
    let schedule = crate::conditions::TrainingSchedule::new(trainer.config(), run_meta.seed);
    let component_names = schedule.component_names();
    if trainer.config().training_conditions.is_some() {
        progress.note(&format!("training conditions: {}", run_meta.training_conditions));
    }
    let env = Tracked::new(PushEnv::with_scene(load_scene(opts)?, actions)?);
    let eval_env = PushEnv::with_scene(load_scene(opts)?, actions)?;
    let run_name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut run = DqnRun {
        config: trainer.config().clone(),
        audit_path: dir.join(format!("train-audit-from-{:09}.mcap", trainer.progress().env_steps)),
        trainer,
        ends: env.ends.clone(),
        env,
        eval_env,
        schedule,
        actions,
        audit_every: opts.audit_every,
        audit_rows: opts.audit_rows,
        run_name,
        audit_log: None,
        losses: Vec::new(),
        qs: Vec::new(),
        grad_norms: Vec::new(),
        abs_td: Vec::new(),
    };
    drive(dir, &mut run, &run_meta, &component_names, opts, progress, cancel)
}

/// The training loop of every learner: chunks up to the next log / evaluation / checkpoint
/// boundary, a metrics line (deterministic) and a timing line per log interval, a greedy
/// evaluation on the nominal tuning seeds, a checkpoint and the resumable state, status.json
/// along the way; `interrupted` (resumable) when `cancel` is set.
pub(crate) fn drive<R: TrainingRun>(
    dir: PathBuf,
    run: &mut R,
    meta: &RunMeta,
    component_names: &[String],
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let total = run.total_timesteps();
    let mut logs = RunLogs::open(&dir)?;
    progress.begin(Unit::Steps, total, run.env_steps());
    rundir::write_status(&dir, RunState::Running, run.env_steps(), total)?;

    let mut episodes = Episodes::default();
    let mut last_eval = None;
    let started = std::time::Instant::now();
    let mut window_start = (started, run.env_steps());
    while !run.trainer().progress().finished && run.env_steps() < total {
        if cancel.load(Ordering::SeqCst) {
            progress.finish(Finish::Abandon);
            rundir::write_status(&dir, RunState::Interrupted, run.env_steps(), total)?;
            return Err(RunsError::TrainInterrupted { step: run.env_steps(), dir });
        }
        let now = run.env_steps();
        let next_multiple = |every: u64| now.checked_div(every).map_or(total, |k| (k + 1) * every);
        let boundary = next_multiple(opts.log_every)
            .min(next_multiple(opts.eval_every))
            .min(next_multiple(opts.checkpoint_every))
            .min(total);
        run.advance(boundary, &mut episodes)?;
        let step = run.env_steps();
        let at = |every: u64| every > 0 && step.is_multiple_of(every);

        // A checkpoint closes the log interval too: the saved state then holds no half-counted
        // interval (which a resumed run could not count again), so resuming writes the same lines.
        if at(opts.log_every) || at(opts.checkpoint_every) || step == total {
            let mut line = JsonMap::new();
            line.insert("global_step".into(), json!(step));
            let learner = run.take_update_stats(&mut line);
            episodes.take_into(&mut line, component_names);
            logs.metrics_line(&serde_json::Value::Object(line))?;
            let secs = window_start.0.elapsed().as_secs_f64();
            let sps = (step - window_start.1) as f64 / secs.max(1e-9);
            logs.timing_line(&json!({"global_step": step, "charts/SPS": sps}))?;
            window_start = (std::time::Instant::now(), step);
            progress.set_message(&format!(
                "SPS {sps:.0} · {learner} · train success(100 ep) {:.2}{}",
                episodes.recent_success_rate(),
                last_eval.map(|e: f64| format!(" · eval {e:.2}")).unwrap_or_default()
            ));
        }
        if at(opts.eval_every) || step == total {
            let (rate, ret, len) = run.greedy_eval(opts.eval_seeds)?;
            last_eval = Some(rate);
            logs.metrics_line(&json!({"global_step": step, "eval/success_rate": rate,
                "eval/episodic_return": ret, "eval/episodic_length": len, "eval/seeds": opts.eval_seeds}))?;
            progress.note(&format!(
                "step {step:>7}: greedy success {rate:.2} on {} nominal tuning seeds (return {ret:.3}, {len:.1} actions)",
                opts.eval_seeds
            ));
        }
        progress.set_position(step);
        if at(opts.checkpoint_every) || step == total {
            save(&dir, run, meta, &mut logs)?;
        }
    }
    progress.finish(Finish::Keep);
    run.finish()?;
    rundir::write_status(&dir, RunState::Complete, run.env_steps(), total)?;
    progress.note(&format!(
        "trained {} steps in {:.1} s → {}",
        run.env_steps(),
        started.elapsed().as_secs_f64(),
        dir.display()
    ));
    Ok(dir)
}

/// The scene `opts` names, as run directories record it.
pub fn scene_record(scene: &Path) -> Result<rundir::SceneRecord, RunsError> {
    let id = sim::SceneIdentity::of(scene)
        .map_err(|source| RunsError::Scene { path: scene.to_path_buf(), source })?;
    Ok(rundir::SceneRecord {
        path: scene.display().to_string(),
        task: id.task_label(task::SPEC_VERSION),
        sha256: id.sha256,
    })
}

/// `run.json`'s `trainer` for DQN runs this driver trains (the actor-critics': `pushbench td3`, …).
pub const TRAINER: &str = "pushbench dqn";

/// A new run into a directory that already holds one is refused.
pub(crate) fn refuse_existing_run(dir: &Path) -> Result<(), RunsError> {
    if dir.join(rundir::RUN_FILE).exists() {
        return Err(RunsError::RunExists { dir: dir.to_path_buf() });
    }
    Ok(())
}

/// What a new run directory records of its learner.
pub(crate) struct RunRecord<'a> {
    pub(crate) actions: ActionSet,
    pub(crate) trainer: String,
    pub(crate) training_conditions: String,
    pub(crate) config_toml: &'a str,
}

/// Creates `new.out`: `checkpoints/`, `config.toml`, `run.json`, empty logs. Call it after
/// everything that can refuse the run was checked (nothing is left behind by a refusal).
pub(crate) fn create_run_dir(
    new: &NewRun,
    opts: &TrainOptions,
    record: RunRecord<'_>,
) -> Result<RunMeta, RunsError> {
    let dir = &new.out;
    let scene = scene_record(&opts.scene)?;
    let checkpoints = dir.join(rundir::CHECKPOINTS_DIR);
    std::fs::create_dir_all(&checkpoints).map_err(io("creating", dir))?;
    let meta = RunMeta {
        format: RUN_FORMAT.into(),
        spec_version: task::SPEC_VERSION.into(),
        mujoco_version: sim::check_mujoco_version()?.into(),
        commit: crate::git_commit(),
        seed: new.seed,
        action_set: record.actions.name().into(),
        config_source: new.config.display().to_string(),
        scene: Some(scene),
        trainer: record.trainer,
        training_conditions: record.training_conditions,
    };
    rundir::write_atomic(&dir.join(rundir::CONFIG_FILE), record.config_toml.as_bytes())?;
    meta.write(dir)?;
    for f in [rundir::METRICS_FILE, rundir::TIMING_FILE] {
        rundir::write_atomic(&dir.join(f), b"")?;
    }
    Ok(meta)
}

fn create_run(
    new: &NewRun,
    mut config: DqnConfig,
    opts: &TrainOptions,
) -> Result<(PathBuf, Trainer, RunMeta), RunsError> {
    if let Some(t) = new.total_timesteps {
        config.total_timesteps = t;
        config.validate().map_err(|source| RunsError::TotalTimesteps { source })?;
    }
    let actions = AgentConfig::Dqn(config.clone()).action_set(new.action_set.as_deref(), "train")?;
    refuse_existing_run(&new.out)?;
    // Everything that can refuse the run is checked before the directory exists: a config
    // whose replay cannot fit in memory, a scene that cannot be read, leave nothing behind.
    config
        .check_memory(task::obs::OBS_DIM, agent::config::available_memory())
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    crate::conditions::check(&config)
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    let meta = create_run_dir(
        new,
        opts,
        RunRecord {
            actions,
            trainer: TRAINER.into(),
            training_conditions: agent::conditions::describe(config.training_conditions.as_deref()),
            config_toml: &config.to_toml_string()?,
        },
    )?;
    let trainer = Trainer::new(&config, task::obs::OBS_DIM, actions.len(), new.seed)?;
    Ok((new.out.clone(), trainer, meta))
}

/// Opens run `dir` to continue it: its scene must be the one it started on; its trainer is
/// loaded from the saved state (its step checked against `trainer_state.json`), or — interrupted before the first save — `fresh` from the run's
/// own config; logs written after the saved state are cut off (the resumed run writes them
/// again).
pub(crate) fn open_for_resume<T: RunTrainer>(
    dir: &Path,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    fresh: impl FnOnce(&RunMeta) -> Result<T, RunsError>,
) -> Result<(T, RunMeta), RunsError> {
    let meta = RunMeta::read(dir)?;
    // A run continues on the scene it started on, or not at all.
    if let Some(recorded) = &meta.scene {
        let now = scene_record(&opts.scene)?;
        if now.sha256 != recorded.sha256 {
            return Err(RunsError::SceneChanged {
                dir: dir.to_path_buf(),
                recorded: format!("{} (sha256 {})", recorded.path, recorded.sha256),
                given: format!("{} (sha256 {})", now.path, now.sha256),
            });
        }
    }
    let state_path = dir.join(rundir::TRAINER_STATE_FILE);
    let (trainer, state) = if state_path.exists() {
        let state = rundir::read_trainer_state_meta(dir)?;
        let trainer = T::load_state(&state_path)
            .map_err(|source| RunsError::LoadState { path: state_path.clone(), source })?;
        if trainer.progress().env_steps != state.env_steps {
            return Err(RunsError::StateMismatch {
                dir: dir.to_path_buf(),
                meta_step: state.env_steps,
                state_step: trainer.progress().env_steps,
            });
        }
        (trainer, state)
    } else {
        // Interrupted before the first save: start over from the run's own config.
        (fresh(&meta)?, TrainerStateMeta { env_steps: 0, metrics_len: 0, timing_len: 0 })
    };
    // Logs written after the saved state are discarded: the resumed run writes them again.
    for (name, len) in [(rundir::METRICS_FILE, state.metrics_len), (rundir::TIMING_FILE, state.timing_len)] {
        let path = dir.join(name);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io("opening", &path))?;
        f.set_len(len).map_err(io("truncating to the saved state", &path))?;
    }
    progress.note(&format!("resuming {} from step {}", dir.display(), trainer.progress().env_steps));
    Ok((trainer, meta))
}

/// A checkpoint (with its sidecar and latest.json), then the resumable state and the logs'
/// lengths at it.
fn save<R: TrainingRun>(dir: &Path, run: &R, meta: &RunMeta, logs: &mut RunLogs) -> Result<(), RunsError> {
    let step = run.env_steps();
    let trainer = run.trainer();
    let bytes = trainer.checkpoint_bytes()?;
    let side = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        spec_version: meta.spec_version.clone(),
        mujoco_version: meta.mujoco_version.clone(),
        commit: meta.commit.clone(),
        seed: meta.seed,
        step,
        action_set: meta.action_set.clone(),
        sha256: rundir::sha256_hex(&bytes),
        config_toml: trainer.config_toml()?,
        scene: meta.scene.clone(),
        training_conditions: run.training_conditions(),
    };
    rundir::write_checkpoint(dir, &bytes, &side)?;
    let (metrics_len, timing_len) = logs.sync()?;
    let state = TrainerStateMeta { env_steps: step, metrics_len, timing_len };
    rundir::write_atomic(&dir.join(rundir::TRAINER_STATE_FILE), &trainer.state_bytes()?)?;
    rundir::write_json(&dir.join(rundir::TRAINER_STATE_META_FILE), &state)?;
    rundir::write_status(dir, RunState::Running, step, run.total_timesteps())?;
    Ok(())
}
