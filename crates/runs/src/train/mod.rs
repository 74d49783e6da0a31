//! Training: any learner on push-v1 into a self-describing run directory, resumable. This is
//! the driver; [`dqn`] and [`actor_critic`] are what differs per learner (imports run one way:
//! the driver uses them, they use [`run`]).
//!
//! Run directory (file names and types in `rundir`):
//! - `config.toml` — the whole agent config; `run.json` — seed, action set, spec/MuJoCo
//!   versions, commit; `status.json` — running / complete / interrupted.
//! - `metrics.jsonl` — one JSON object per log interval, CleanRL-style names, deterministic
//!   (no wall-clock values: a resumed run writes the same bytes); `timing.jsonl` — `charts/SPS`.
//! - `checkpoints/step-NNNNNNNNN.safetensors` + `.json` sidecar (config, versions, commit, step,
//!   sha256) and `checkpoints/latest.json`.
//! - `tensorboard/`: the logs' scalars as a TensorBoard event file (unless
//!   [`TrainOptions::tensorboard`] is off; [`crate::tensorboard`]).
//! - `trainer_state.safetensors` + `trainer_state.json`: everything resume needs (networks,
//!   Adam moments, replay, RNGs, counters) and the byte length of the logs at that point.
//!
//! The number of threads the Q-network's matrix products use is a process setting, not an
//! option here: see [`crate::gemm_threads`].

mod actor_critic;
mod dqn;
mod options;
mod run;

use crate::AgentConfigExt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use rundir::{CHECKPOINT_FORMAT, CheckpointMeta, RUN_FORMAT, RunMeta, RunState, TrainerStateMeta};
use serde_json::json;
use task::ActionSet;

use crate::error::io;
use crate::{AgentConfig, Finish, Progress, RunsError, Unit};
use run::{Episodes, JsonMap, RunTrainer, TrainingRun};

pub use actor_critic::trainer_name as continuous_trainer_name;
pub use dqn::TRAINER;
pub use dqn::{observed_obs_dim, pixel_config};
pub use options::{NewRun, TrainOptions, TrainTarget};
pub use run::{DynTaskEnv, greedy_eval};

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
        AgentConfig::Dqn(config) => train_run::<dqn::DqnRun>(target, config, opts, progress, cancel),
        AgentConfig::ActorCritic(config) => {
            train_run::<actor_critic::ActorCriticRun>(target, config, opts, progress, cancel)
        }
    }
}

/// [`train`] of learner run `R`: the run directory created (or opened to resume), then driven.
fn train_run<R: TrainingRun>(
    target: &TrainTarget,
    config: R::Config,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let (dir, trainer, meta) = match target {
        TrainTarget::Resume(dir) => {
            let (trainer, meta) =
                open_for_resume(dir, opts, progress, |meta| R::restart_trainer(&config, meta))?;
            (dir.clone(), trainer, meta)
        }
        TrainTarget::New(new) => {
            let (trainer, meta) = create_run::<R>(new, config, opts)?;
            (new.out.clone(), trainer, meta)
        }
    };
    let mut run = R::open(trainer, &meta, &dir, opts, progress)?;
    drive(dir, &mut run, &meta, opts, progress, cancel)
}

/// A new run of `config`: everything that can refuse it is checked before the directory
/// exists (a config whose replay cannot fit in memory, a scene that cannot be read), so a
/// refusal leaves nothing behind.
fn create_run<R: TrainingRun>(
    new: &NewRun,
    mut config: R::Config,
    opts: &TrainOptions,
) -> Result<(R::Trainer, RunMeta), RunsError> {
    if let Some(t) = new.total_timesteps {
        R::set_total_timesteps(&mut config, t).map_err(|source| RunsError::TotalTimesteps { source })?;
    }
    let actions = R::action_set(&config, new.action_set.as_deref())?;
    refuse_existing_run(&new.out)?;
    let trainer = R::new_trainer(&config, actions, new.seed)
        .map_err(|source| RunsError::Config { path: new.config.clone(), source })?;
    // A pixel run's renderer is made once here, so no GL context or a frame it cannot hold
    // refuses the run before its directory exists.
    let observed = R::observe(&config, actions, opts)?;
    let meta = create_run_dir(
        new,
        opts,
        RunRecord {
            actions,
            observed,
            trainer: R::trainer_name(&config),
            training_conditions: R::describe_conditions(&config),
            config_toml: &R::config_toml(&config)?,
        },
    )?;
    Ok((trainer, meta))
}

/// The training loop of every learner: chunks up to the next log / evaluation / checkpoint
/// boundary, a metrics line (deterministic) and a timing line per log interval, a greedy
/// evaluation on the nominal tuning seeds, a checkpoint and the resumable state, status.json
/// along the way; `interrupted` (resumable) when `cancel` is set.
fn drive<R: TrainingRun>(
    dir: PathBuf,
    run: &mut R,
    meta: &RunMeta,
    opts: &TrainOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, RunsError> {
    let total = run.total_timesteps();
    let mut logs = RunLogs::open(&dir, opts.tensorboard)?;
    progress.begin(Unit::Steps, total, run.env_steps());
    rundir::write_status(&dir, RunState::Running, run.env_steps(), total)?;

    // The pipelined collector re-syncs its acting copy where a chunk ends, so an interval that
    // ends chunks inside a round (not a multiple of train_freq) is part of what the bytes
    // depend on: say so rather than let two runs of one config differ unexplained.
    let settings = run.trainer().settings();
    if settings.collector == agent::Collector::Pipelined {
        let odd: Vec<String> = [
            ("--log-every", opts.log_every),
            ("--eval-every", opts.eval_every),
            ("--checkpoint-every", opts.checkpoint_every),
        ]
        .into_iter()
        .filter(|&(_, every)| every > 0 && !every.is_multiple_of(settings.train_freq))
        .map(|(flag, every)| format!("{flag} {every}"))
        .collect();
        if !odd.is_empty() {
            progress.note(&format!(
                "warning: {} not a multiple of train_freq {} with the pipelined collector: this run's bytes depend on these intervals (use multiples of {} for bytes that depend only on the config and seed)",
                odd.join(", "),
                settings.train_freq,
                settings.train_freq
            ));
        }
    }
    let component_names = run.component_names();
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
            episodes.take_into(&mut line, &component_names);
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

/// A new run into a directory that already holds one is refused.
fn refuse_existing_run(dir: &Path) -> Result<(), RunsError> {
    if dir.join(rundir::RUN_FILE).exists() {
        return Err(RunsError::RunExists { dir: dir.to_path_buf() });
    }
    Ok(())
}

/// What a new run directory records of its learner.
struct RunRecord<'a> {
    actions: ActionSet,
    observed: run::Observed,
    trainer: String,
    training_conditions: String,
    config_toml: &'a str,
}

/// Creates `new.out`: `checkpoints/`, `config.toml`, `run.json`, empty logs. Call it after
/// everything that can refuse the run was checked (nothing is left behind by a refusal).
fn create_run_dir(new: &NewRun, opts: &TrainOptions, record: RunRecord<'_>) -> Result<RunMeta, RunsError> {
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
        observation: record.observed.observation,
        renderer: record.observed.renderer,
    };
    rundir::write_atomic(&dir.join(rundir::CONFIG_FILE), record.config_toml.as_bytes())?;
    meta.write(dir)?;
    for f in [rundir::METRICS_FILE, rundir::TIMING_FILE] {
        rundir::write_atomic(&dir.join(f), b"")?;
    }
    Ok(meta)
}

/// Opens run `dir` to continue it: its scene must be the one it started on; its trainer is
/// loaded from the saved state (its step checked against `trainer_state.json`), or — interrupted before the first save — `fresh` from the run's
/// own config; logs written after the saved state are cut off (the resumed run writes them
/// again).
fn open_for_resume<T: RunTrainer>(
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

/// `metrics.jsonl` and `timing.jsonl`, open for appending, and the event file that mirrors them.
struct RunLogs {
    metrics_path: PathBuf,
    timing_path: PathBuf,
    metrics: std::fs::File,
    timing: std::fs::File,
    board: Option<crate::tensorboard::TrainBoard>,
}

impl RunLogs {
    fn open(dir: &Path, tensorboard: bool) -> Result<Self, RunsError> {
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
            board: tensorboard.then(|| crate::tensorboard::TrainBoard::open(dir)).transpose()?,
        })
    }

    fn metrics_line(&mut self, line: &serde_json::Value) -> Result<(), RunsError> {
        writeln!(self.metrics, "{line}").map_err(io("writing", &self.metrics_path))?;
        self.board.as_mut().map_or(Ok(()), |b| b.line(line))
    }

    fn timing_line(&mut self, line: &serde_json::Value) -> Result<(), RunsError> {
        writeln!(self.timing, "{line}").map_err(io("writing", &self.timing_path))?;
        self.board.as_mut().map_or(Ok(()), |b| b.line(line))
    }

    /// Syncs both logs (and the event file); returns their lengths (metrics, timing).
    fn sync(&mut self) -> Result<(u64, u64), RunsError> {
        if let Some(b) = self.board.as_mut() {
            b.sync()?;
        }
        let len = |f: &mut std::fs::File, path: &Path| -> Result<u64, RunsError> {
            f.sync_all().map_err(io("syncing", path))?;
            Ok(f.metadata().map_err(io("reading the length of", path))?.len())
        };
        Ok((len(&mut self.metrics, &self.metrics_path)?, len(&mut self.timing, &self.timing_path)?))
    }
}
