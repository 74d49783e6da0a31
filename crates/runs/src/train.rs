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
use crate::{Finish, Progress, RunsError, Unit};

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

/// PushEnv that remembers how its episodes ended (the trainer only sees terminated/truncated).
#[derive(Debug)]
struct Tracked {
    env: PushEnv,
    /// How each episode ended, oldest first; the trainer's episode-end event takes the front
    /// (with the pipelined collector several episodes may end before their events arrive).
    ends: std::sync::Arc<std::sync::Mutex<std::collections::VecDeque<EndReason>>>,
}

impl Env for Tracked {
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
        if let Some(end) = s.info.end {
            self.ends.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push_back(end);
        }
        Ok(s)
    }
}

/// Greedy success on the tuning panel's nominal seeds `2000..2000+n`
/// ([`eval::TUNING_SEED_START`], panels/tune.toml), which no published panel uses: what a run
/// reports while it trains, and what tuning looks at, never touches the seeds it is published
/// on. Returns (success rate, mean return, mean length).
pub fn greedy_eval(policy: &mut dyn Policy, env: &mut PushEnv, n: u64) -> Result<(f64, f64, f64), TaskError> {
    let cond = Condition::nominal();
    let (mut wins, mut ret, mut len) = (0u64, 0.0, 0u64);
    let start = eval::TUNING_SEED_START;
    for seed in start..start + n {
        let mut o = env.reset(seed, &cond)?;
        policy.reset(seed);
        loop {
            let s = env.step(policy.act(&o))?;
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
                action_id: action as u32,
                action_name: actions.get(action).map(|x| x.name).unwrap_or("?").into(),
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
            }
        })
        .collect()
}

/// Accumulates one log interval.
#[derive(Debug, Default)]
struct Window {
    losses: Vec<f64>,
    qs: Vec<f64>,
    grad_norms: Vec<f64>,
    abs_td: Vec<f32>,
    returns: Vec<f64>,
    lengths: Vec<f64>,
    successes: u64,
    /// Per training-condition component: (returns, successes).
    by_condition: std::collections::BTreeMap<u32, (Vec<f64>, u64)>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Trains `target` per `opts`; returns the run directory. Stops at the next step boundary
/// when `cancel` is set (status `interrupted`, resumable).
pub fn train(
    target: &TrainTarget,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let (dir, mut trainer, run_meta) = match target {
        TrainTarget::Resume(dir) => open_for_resume(dir, opts, progress)?,
        TrainTarget::New(new) => create_run(new, opts)?,
    };
    let actions = crate::discrete_action_set(&run_meta.action_set, "train")?;
    let total = trainer.config().total_timesteps;
    let schedule = crate::conditions::TrainingSchedule::new(trainer.config(), run_meta.seed);
    let component_names = schedule.component_names();
    if trainer.config().training_conditions.is_some() {
        progress.note(&format!("training conditions: {}", run_meta.training_conditions));
    }
    let ends = std::sync::Arc::new(std::sync::Mutex::new(std::collections::VecDeque::new()));
    let load = || {
        sim::Sim::load(&opts.scene).map_err(|source| RunsError::Scene { path: opts.scene.clone(), source })
    };
    let mut env = Tracked { env: PushEnv::with_scene(load()?, actions)?, ends: ends.clone() };
    let mut eval_env = PushEnv::with_scene(load()?, actions)?;

    let metrics_path = dir.join(rundir::METRICS_FILE);
    let timing_path = dir.join(rundir::TIMING_FILE);
    let open_append = |path: &Path| -> Result<std::fs::File, RunsError> {
        std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(io("opening", path))
    };
    let mut metrics = open_append(&metrics_path)?;
    let mut timing = open_append(&timing_path)?;

    progress.begin(Unit::Steps, total, trainer.progress().env_steps);
    rundir::write_status(&dir, RunState::Running, trainer.progress().env_steps, total)?;

    let mut window = Window::default();
    let run_name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let config = trainer.config().clone();
    let mut audit_log: Option<audit::AuditWriter> = None;
    let mut audit_error: Option<audit::AuditError> = None;
    let audit_path = dir.join(format!("train-audit-from-{:09}.mcap", trainer.progress().env_steps));
    let mut recent: std::collections::VecDeque<bool> = Default::default();
    let mut last_eval = None;
    let started = std::time::Instant::now();
    let mut window_start = (started, trainer.progress().env_steps);
    while !trainer.progress().finished && trainer.progress().env_steps < total {
        if cancel.load(Ordering::SeqCst) {
            progress.finish(Finish::Abandon);
            rundir::write_status(&dir, RunState::Interrupted, trainer.progress().env_steps, total)?;
            return Err(RunsError::TrainInterrupted { step: trainer.progress().env_steps, dir });
        }
        let now = trainer.progress().env_steps;
        let next_multiple = |every: u64| now.checked_div(every).map_or(total, |k| (k + 1) * every);
        let boundary = next_multiple(opts.log_every)
            .min(next_multiple(opts.eval_every))
            .min(next_multiple(opts.checkpoint_every))
            .min(total);
        trainer.run_until_scheduled(&mut env, &schedule, boundary, |ev| match ev {
            TrainEvent::Update { stats, td_errors, view, replay, env_steps } => {
                if opts.audit_every > 0
                    && stats.gradient_step.is_multiple_of(opts.audit_every)
                    && audit_error.is_none()
                {
                    let records = replay_records(
                        &run_name,
                        &schedule,
                        &view,
                        replay,
                        opts.audit_rows,
                        config.epsilon_at(env_steps),
                        actions,
                    );
                    let mut write = || -> Result<(), audit::AuditError> {
                        if audit_log.is_none() {
                            let mut meta = std::collections::BTreeMap::new();
                            meta.insert("spec_version".to_string(), task::SPEC_VERSION.to_string());
                            meta.insert("mujoco_version".to_string(), sim::MUJOCO_VERSION.to_string());
                            meta.insert("run".to_string(), run_name.clone());
                            meta.insert("source".to_string(), "sampled replay minibatches".to_string());
                            audit_log = Some(audit::AuditWriter::create(&audit_path, &meta)?);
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
                window.losses.push(f64::from(stats.loss));
                window.qs.push(f64::from(stats.mean_q));
                window.grad_norms.push(f64::from(stats.grad_norm));
                window.abs_td.extend(td_errors.iter().map(|d| d.abs()));
            }
            TrainEvent::EpisodeEnd(ep) => {
                window.returns.push(ep.episode_return);
                window.lengths.push(ep.length as f64);
                let end = ends.lock().unwrap_or_else(std::sync::PoisonError::into_inner).pop_front();
                let ok = end == Some(EndReason::Success);
                window.successes += u64::from(ok);
                let group = window.by_condition.entry(ep.condition).or_default();
                group.0.push(ep.episode_return);
                group.1 += u64::from(ok);
                recent.push_back(ok);
                if recent.len() > 100 {
                    recent.pop_front();
                }
            }
        })?;
        if let Some(source) = audit_error.take() {
            return Err(RunsError::TrainAudit { source });
        }
        let step = trainer.progress().env_steps;
        let at = |every: u64| every > 0 && step.is_multiple_of(every);

        if at(opts.log_every) || step == total {
            let w = std::mem::take(&mut window);
            let mut abs_td: Vec<f64> = w.abs_td.iter().map(|&d| f64::from(d)).collect();
            abs_td.sort_by(f64::total_cmp);
            let mut line = json!({"global_step": step, "charts/epsilon": trainer.epsilon()});
            let m = line.as_object_mut().expect("object");
            if let Some(v) = mean(&w.losses) {
                m.insert("losses/td_loss".into(), json!(v));
                m.insert("losses/q_values".into(), json!(mean(&w.qs)));
                m.insert("losses/grad_norm".into(), json!(mean(&w.grad_norms)));
                for (name, q) in [("p50", 0.5), ("p95", 0.95), ("p99", 0.99)] {
                    m.insert(
                        format!("train/td_error_{name}"),
                        json!(eval::stats::quantile_sorted(&abs_td, q)),
                    );
                }
            }
            if let Some(v) = mean(&w.returns) {
                m.insert("charts/episodic_return".into(), json!(v));
                m.insert("charts/episodic_length".into(), json!(mean(&w.lengths)));
                m.insert("charts/success_rate".into(), json!(w.successes as f64 / w.returns.len() as f64));
                m.insert("charts/episodes".into(), json!(w.returns.len()));
                // The same per training condition (its component name; `nominal` without
                // [[training_conditions]]).
                for (component, (returns, wins)) in &w.by_condition {
                    let name = component_names.get(*component as usize).map_or("?", String::as_str);
                    m.insert(format!("train/{name}/episodic_return"), json!(mean(returns)));
                    m.insert(
                        format!("train/{name}/success_rate"),
                        json!(*wins as f64 / returns.len() as f64),
                    );
                    m.insert(format!("train/{name}/episodes"), json!(returns.len()));
                }
            }
            writeln!(metrics, "{line}").map_err(io("writing", &metrics_path))?;
            let secs = window_start.0.elapsed().as_secs_f64();
            let sps = (step - window_start.1) as f64 / secs.max(1e-9);
            writeln!(timing, "{}", json!({"global_step": step, "charts/SPS": sps}))
                .map_err(io("writing", &timing_path))?;
            window_start = (std::time::Instant::now(), step);
            let recent_rate = recent.iter().filter(|x| **x).count() as f64 / recent.len().max(1) as f64;
            progress.set_message(&format!(
                "SPS {sps:.0} · ε {:.3} · loss {} · train success(100 ep) {recent_rate:.2}{}",
                trainer.epsilon(),
                mean(&w.losses).map(|l| format!("{l:.4}")).unwrap_or_else(|| "-".into()),
                last_eval.map(|e: f64| format!(" · eval {e:.2}")).unwrap_or_default()
            ));
        }
        if at(opts.eval_every) || step == total {
            let mut policy = trainer.greedy_policy();
            let (rate, ret, len) = greedy_eval(&mut policy, &mut eval_env, opts.eval_seeds)?;
            last_eval = Some(rate);
            writeln!(
                metrics,
                "{}",
                json!({"global_step": step, "eval/success_rate": rate, "eval/episodic_return": ret,
                       "eval/episodic_length": len, "eval/seeds": opts.eval_seeds})
            )
            .map_err(io("writing", &metrics_path))?;
            progress.note(&format!(
                "step {step:>7}: greedy success {rate:.2} on {} nominal tuning seeds (return {ret:.3}, {len:.1} actions)",
                opts.eval_seeds
            ));
        }
        progress.set_position(step);
        if at(opts.checkpoint_every) || step == total {
            save(&dir, &trainer, &run_meta, &mut metrics, &mut timing)?;
        }
    }
    progress.finish(Finish::Keep);
    if let Some(w) = audit_log.take() {
        w.finish().map_err(|source| RunsError::AuditFinish { path: audit_path.clone(), source })?;
    }
    rundir::write_status(&dir, RunState::Complete, trainer.progress().env_steps, total)?;
    progress.note(&format!(
        "trained {} steps in {:.1} s → {}",
        trainer.progress().env_steps,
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

/// `run.json`'s `trainer` for runs this driver trains.
pub const TRAINER: &str = "pushbench dqn";

fn create_run(new: &NewRun, opts: &TrainOptions) -> Result<(PathBuf, Trainer, RunMeta), RunsError> {
    let dir = new.out.clone();
    let mut config = DqnConfig::from_toml_file(&new.config)
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    if let Some(t) = new.total_timesteps {
        config.total_timesteps = t;
        config.validate().map_err(|source| RunsError::TotalTimesteps { source })?;
    }
    let actions = match &new.action_set {
        Some(name) => crate::discrete_action_set(name, "train")?,
        None => ActionSet::Planar9,
    };
    if dir.join(rundir::RUN_FILE).exists() {
        return Err(RunsError::RunExists { dir });
    }
    // Everything that can refuse the run is checked before the directory exists: a config
    // whose replay cannot fit in memory, a scene that cannot be read, leave nothing behind.
    config
        .check_memory(task::obs::OBS_DIM, agent::config::available_memory())
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    crate::conditions::check(&config)
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    let scene = scene_record(&opts.scene)?;
    let checkpoints = dir.join(rundir::CHECKPOINTS_DIR);
    std::fs::create_dir_all(&checkpoints).map_err(io("creating", &dir))?;
    let meta = RunMeta {
        format: RUN_FORMAT.into(),
        spec_version: task::SPEC_VERSION.into(),
        mujoco_version: sim::check_mujoco_version()?.into(),
        commit: crate::git_commit(),
        seed: new.seed,
        action_set: actions.name().into(),
        config_source: new.config.display().to_string(),
        scene: Some(scene),
        trainer: TRAINER.into(),
        training_conditions: agent::conditions::describe(config.training_conditions.as_deref()),
    };
    rundir::write_atomic(&dir.join(rundir::CONFIG_FILE), config.to_toml_string()?.as_bytes())?;
    meta.write(&dir)?;
    for f in [rundir::METRICS_FILE, rundir::TIMING_FILE] {
        rundir::write_atomic(&dir.join(f), b"")?;
    }
    let trainer = Trainer::new(&config, task::obs::OBS_DIM, actions.len(), new.seed)?;
    Ok((dir, trainer, meta))
}

fn open_for_resume(
    dir: &Path,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
) -> Result<(PathBuf, Trainer, RunMeta), RunsError> {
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
        let trainer = Trainer::load_state(&state_path)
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
        let config_path = dir.join(rundir::CONFIG_FILE);
        let text = std::fs::read_to_string(&config_path).map_err(io("reading", &config_path))?;
        let config = DqnConfig::from_toml_str(&text)
            .map_err(|source| RunsError::Config { path: config_path, source })?;
        let n = crate::discrete_action_set(&meta.action_set, "train")?.len();
        (
            Trainer::new(&config, task::obs::OBS_DIM, n, meta.seed)?,
            TrainerStateMeta { env_steps: 0, metrics_len: 0, timing_len: 0 },
        )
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
    Ok((dir.to_path_buf(), trainer, meta))
}

fn save(
    dir: &Path,
    trainer: &Trainer,
    meta: &RunMeta,
    metrics: &mut std::fs::File,
    timing: &mut std::fs::File,
) -> Result<(), RunsError> {
    let step = trainer.progress().env_steps;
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
        config_toml: trainer.config().to_toml_string()?,
        scene: meta.scene.clone(),
        training_conditions: agent::conditions::describe(trainer.config().training_conditions.as_deref()),
    };
    rundir::write_checkpoint(dir, &bytes, &side)?;
    let metrics_path = dir.join(rundir::METRICS_FILE);
    let timing_path = dir.join(rundir::TIMING_FILE);
    metrics.sync_all().map_err(io("syncing", &metrics_path))?;
    timing.sync_all().map_err(io("syncing", &timing_path))?;
    let state = TrainerStateMeta {
        env_steps: step,
        metrics_len: metrics.metadata().map_err(io("reading the length of", &metrics_path))?.len(),
        timing_len: timing.metadata().map_err(io("reading the length of", &timing_path))?.len(),
    };
    rundir::write_atomic(&dir.join(rundir::TRAINER_STATE_FILE), &trainer.state_bytes()?)?;
    rundir::write_json(&dir.join(rundir::TRAINER_STATE_META_FILE), &state)?;
    rundir::write_status(dir, RunState::Running, step, trainer.config().total_timesteps)?;
    Ok(())
}
