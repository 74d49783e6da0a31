//! DDPG's, TD3's and SAC's part of a training run (`agent::continuous` on push-v1's
//! `planar-box`): the trainer (training conditions and collectors as DQN's), its update statistics
//! (`losses/qf_loss`, `losses/actor_loss`, `losses/q_values`; SAC adds `losses/alpha` and
//! `losses/entropy`), and the greedy actor the evaluations roll out (the deterministic actor;
//! SAC's mean action). Everything else a run does is the driver's ([`super`]).
//!
//! The training audit log (`--audit-every`) is DQN's: its records are DQN's transitions
//! (action ids, per-action Q values). A continuous run writes none and says so once.

use crate::AgentConfigExt;
use std::path::Path;

use agent::AgentError;
use agent::continuous::{ContinuousConfig, ContinuousEvent, ContinuousTrainer};
use rundir::RunMeta;
use serde_json::json;
use task::{ActionSet, PushEnv};

use super::options::TrainOptions;
use super::run::{
    Episodes, EvalSummary, JsonMap, TrainingRun, ended_in_success, greedy_eval, insert_td_error_quantiles,
    load_scene, mean,
};
use crate::conditions::TrainingSchedule;
use crate::{AgentConfig, Progress, RunsError};

/// `run.json`'s `trainer` for a run of `config` (`pushbench td3`, …).
pub fn trainer_name(config: &ContinuousConfig) -> String {
    format!("pushbench {}", config.algorithm.name())
}

/// The actor-critic run the driver trains.
pub(crate) struct ActorCriticRun {
    trainer: ContinuousTrainer,
    env: PushEnv,
    eval_env: PushEnv,
    /// Which condition each training episode resets under.
    schedule: TrainingSchedule,
    critic_losses: Vec<f64>,
    qs: Vec<f64>,
    actor_losses: Vec<f64>,
    alphas: Vec<f64>,
    entropies: Vec<f64>,
    abs_td: Vec<f32>,
}

impl TrainingRun for ActorCriticRun {
    type Trainer = ContinuousTrainer;
    type Config = ContinuousConfig;

    fn trainer_name(config: &ContinuousConfig) -> String {
        trainer_name(config)
    }
    fn set_total_timesteps(config: &mut ContinuousConfig, total: u64) -> Result<(), AgentError> {
        config.total_timesteps = total;
        config.validate()
    }
    fn config_toml(config: &ContinuousConfig) -> Result<String, AgentError> {
        config.to_toml_string()
    }
    fn describe_conditions(config: &ContinuousConfig) -> String {
        agent::conditions::describe(config.training_conditions.as_deref())
    }
    fn action_set(config: &ContinuousConfig, name: Option<&str>) -> Result<ActionSet, RunsError> {
        AgentConfig::ActorCritic(config.clone()).action_set(name, "train")
    }
    fn new_trainer(
        config: &ContinuousConfig,
        _actions: ActionSet,
        seed: u64,
    ) -> Result<ContinuousTrainer, AgentError> {
        let trainer = ContinuousTrainer::new(config, task::obs::OBS_DIM, task::BOX_DIM, seed)?;
        crate::conditions::check_list(config.training_conditions.as_deref())?;
        Ok(trainer)
    }
    fn restart_trainer(config: &ContinuousConfig, meta: &RunMeta) -> Result<ContinuousTrainer, RunsError> {
        Ok(ContinuousTrainer::new(config, task::obs::OBS_DIM, task::BOX_DIM, meta.seed)?)
    }
    fn open(
        trainer: ContinuousTrainer,
        meta: &RunMeta,
        _dir: &Path,
        opts: &TrainOptions,
        progress: &mut dyn Progress,
    ) -> Result<Self, RunsError> {
        // The run's own set, checked again: a run.json edited to a discrete set is refused.
        AgentConfig::ActorCritic(trainer.config().clone()).action_set(Some(&meta.action_set), "train")?;
        if opts.audit_every > 0 {
            progress.note(&format!(
                "the training audit log (--audit-every) is written for DQN runs only; this {} run writes none",
                trainer.config().algorithm.name()
            ));
        }
        let conditions = trainer.config().training_conditions.as_deref();
        let schedule = TrainingSchedule::of(conditions, meta.seed);
        if conditions.is_some() {
            progress.note(&format!("training conditions: {}", meta.training_conditions));
        }
        let env = PushEnv::with_scene(load_scene(opts)?, ActionSet::PlanarBox)?;
        let eval_env = PushEnv::with_scene(load_scene(opts)?, ActionSet::PlanarBox)?;
        Ok(ActorCriticRun {
            trainer,
            env,
            eval_env,
            schedule,
            critic_losses: Vec::new(),
            qs: Vec::new(),
            actor_losses: Vec::new(),
            alphas: Vec::new(),
            entropies: Vec::new(),
            abs_td: Vec::new(),
        })
    }

    fn trainer(&self) -> &ContinuousTrainer {
        &self.trainer
    }
    fn total_timesteps(&self) -> u64 {
        self.trainer.config().total_timesteps
    }
    fn component_names(&self) -> Vec<String> {
        self.schedule.component_names()
    }
    fn advance(&mut self, boundary: u64, episodes: &mut Episodes) -> Result<(), RunsError> {
        let Self {
            trainer, env, schedule, critic_losses, qs, actor_losses, alphas, entropies, abs_td, ..
        } = self;
        trainer.run_until_scheduled(env, schedule, boundary, |ev| match ev {
            ContinuousEvent::Update { stats, td_errors, .. } => {
                critic_losses.push(f64::from(stats.critic_loss));
                qs.push(f64::from(stats.mean_q));
                actor_losses.extend(stats.actor_loss.map(f64::from));
                alphas.push(f64::from(stats.alpha));
                entropies.extend(stats.entropy.map(f64::from));
                abs_td.extend(td_errors.iter().map(|d| d.abs()));
            }
            ContinuousEvent::EpisodeEnd(ep) => episodes.push(&ep, ended_in_success(&ep)),
        })?;
        Ok(())
    }
    fn take_update_stats(&mut self, line: &mut JsonMap) -> String {
        let critic_losses = std::mem::take(&mut self.critic_losses);
        let qs = std::mem::take(&mut self.qs);
        let actor_losses = std::mem::take(&mut self.actor_losses);
        let alphas = std::mem::take(&mut self.alphas);
        let entropies = std::mem::take(&mut self.entropies);
        let abs_td = std::mem::take(&mut self.abs_td);
        let stochastic = self.trainer.config().algorithm == agent::continuous::Algorithm::Sac;
        if let Some(v) = mean(&critic_losses) {
            line.insert("losses/qf_loss".into(), json!(v));
            line.insert("losses/q_values".into(), json!(mean(&qs)));
            if let Some(a) = mean(&actor_losses) {
                line.insert("losses/actor_loss".into(), json!(a));
            }
            if stochastic {
                line.insert("losses/alpha".into(), json!(mean(&alphas)));
                if let Some(h) = mean(&entropies) {
                    line.insert("losses/entropy".into(), json!(h));
                }
            }
            insert_td_error_quantiles(line, &abs_td);
        }
        let fmt = |v: Option<f64>| v.map(|l| format!("{l:.4}")).unwrap_or_else(|| "-".into());
        let alpha = if stochastic { format!(" · α {}", fmt(mean(&alphas))) } else { String::new() };
        format!("qf loss {} · actor loss {}{alpha}", fmt(mean(&critic_losses)), fmt(mean(&actor_losses)))
    }
    fn greedy_eval(&mut self, seeds: u64) -> Result<EvalSummary, RunsError> {
        // A copy: acting uses the learner's scratch buffers, and the trainer's bytes must not
        // depend on when the run was evaluated.
        let mut learner = self.trainer.learner().clone();
        greedy_eval(&mut learner, &mut self.eval_env, seeds)
    }
    fn training_conditions(&self) -> String {
        agent::conditions::describe(self.trainer.config().training_conditions.as_deref())
    }
}
