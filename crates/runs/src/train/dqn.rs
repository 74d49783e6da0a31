//! DQN's part of a training run: its trainer, its update statistics (`losses/td_loss`,
//! `losses/q_values`, `losses/grad_norm`, `charts/epsilon`), its training conditions, and the
//! training audit log (`train-audit-from-STEP.mcap`: rows of sampled minibatches).

use crate::AgentConfigExt;
use std::path::{Path, PathBuf};

use agent::{AgentError, DqnConfig, DqnTrainer, TrainEvent};
use rundir::RunMeta;
use serde_json::json;
use task::ActionSet;

use super::options::TrainOptions;
use super::run::{
    DynTaskEnv, Episodes, EvalSummary, JsonMap, Observed, TrainingRun, ended_in_success, greedy_eval,
    insert_td_error_quantiles, mean, task_env,
};
use crate::{AgentConfig, Progress, RunsError};

/// `run.json`'s `trainer` for DQN runs (the actor-critics': `pushbench td3`, …).
pub const TRAINER: &str = "pushbench dqn";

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
                pixels_hash: None,
                next_pixels_hash: None,
            }
        })
        .collect()
}

/// The frames a learner observes (`observation = "pixels"`), as the task renders them.
pub fn pixel_config(settings: Option<agent::config::PixelSettings>) -> Option<task::pixels::PixelConfig> {
    settings.map(|p| task::pixels::PixelConfig { width: p.width, height: p.height, frames: p.frames })
}

/// The observation length a learner's runs see: push-v1's state vector, or the
/// proprioception and the stacked frames of its `[pixels]`.
pub fn observed_obs_dim(pixels: Option<agent::config::PixelSettings>) -> usize {
    match pixel_config(pixels) {
        None => task::obs::OBS_DIM,
        Some(p) => task::pixels::proprio_dim() + p.stacked_len(),
    }
}

/// The DQN run the driver trains.
pub(crate) struct DqnRun {
    trainer: DqnTrainer,
    config: DqnConfig,
    env: Box<DynTaskEnv>,
    eval_env: Box<DynTaskEnv>,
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
    type Trainer = DqnTrainer;
    type Config = DqnConfig;

    fn trainer_name(_config: &DqnConfig) -> String {
        TRAINER.into()
    }
    fn set_total_timesteps(config: &mut DqnConfig, total: u64) -> Result<(), AgentError> {
        config.total_timesteps = total;
        config.validate()
    }
    fn config_toml(config: &DqnConfig) -> Result<String, AgentError> {
        config.to_toml_string()
    }
    fn describe_conditions(config: &DqnConfig) -> String {
        agent::conditions::describe(config.training_conditions.as_deref())
    }
    fn action_set(config: &DqnConfig, name: Option<&str>) -> Result<ActionSet, RunsError> {
        AgentConfig::Dqn(config.clone()).action_set(name, "train")
    }
    fn new_trainer(config: &DqnConfig, actions: ActionSet, seed: u64) -> Result<DqnTrainer, AgentError> {
        let trainer =
            DqnTrainer::new(config, observed_obs_dim(config.pixel_settings()), actions.len(), seed)?;
        crate::conditions::check(config)?;
        Ok(trainer)
    }
    fn observe(config: &DqnConfig, actions: ActionSet, opts: &TrainOptions) -> Result<Observed, RunsError> {
        match pixel_config(config.pixel_settings()) {
            None => Ok(Observed::default()),
            Some(pixels) => Ok(task_env(opts, actions, Some(pixels))?.1),
        }
    }
    fn restart_trainer(config: &DqnConfig, meta: &RunMeta) -> Result<DqnTrainer, RunsError> {
        let n = crate::discrete_action_set(&meta.action_set, "train")?.len();
        Ok(DqnTrainer::new(config, observed_obs_dim(config.pixel_settings()), n, meta.seed)?)
    }
    fn open(
        trainer: DqnTrainer,
        meta: &RunMeta,
        dir: &Path,
        opts: &TrainOptions,
        progress: &mut dyn Progress,
    ) -> Result<Self, RunsError> {
        let actions = crate::discrete_action_set(&meta.action_set, "train")?;
        let schedule = crate::conditions::TrainingSchedule::new(trainer.config(), meta.seed);
        if trainer.config().training_conditions.is_some() {
            progress.note(&format!("training conditions: {}", meta.training_conditions));
        }
        let pixels = pixel_config(trainer.config().pixel_settings());
        let (env, observed) = task_env(opts, actions, pixels)?;
        let (eval_env, _) = task_env(opts, actions, pixels)?;
        if observed.renderer != meta.renderer {
            return Err(RunsError::RendererChanged {
                dir: dir.to_path_buf(),
                recorded: meta.renderer.clone().unwrap_or_else(|| "none (a state run)".into()),
                now: observed.renderer.unwrap_or_else(|| "none".into()),
            });
        }
        let run_name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        Ok(DqnRun {
            config: trainer.config().clone(),
            audit_path: dir.join(format!("train-audit-from-{:09}.mcap", trainer.progress().env_steps)),
            trainer,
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
        })
    }

    fn trainer(&self) -> &DqnTrainer {
        &self.trainer
    }
    fn total_timesteps(&self) -> u64 {
        self.config.total_timesteps
    }
    fn component_names(&self) -> Vec<String> {
        self.schedule.component_names()
    }
    fn advance(&mut self, boundary: u64, episodes: &mut Episodes) -> Result<(), RunsError> {
        let mut audit_error: Option<audit::AuditError> = None;
        let Self {
            trainer,
            config,
            env,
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
                                ..audit::OptionalFields::NONE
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
            TrainEvent::EpisodeEnd(ep) => episodes.push(&ep, ended_in_success(&ep)),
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
        greedy_eval(&mut policy, &mut *self.eval_env, seeds)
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
