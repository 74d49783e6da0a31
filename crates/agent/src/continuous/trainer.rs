//! The training loop for any [`ContinuousEnv`], steppable in chunks and resumable bit for bit.
//!
//! Why it mirrors [`crate::Trainer`]: the CLI drives both the same way (chunks, checkpoints,
//! save/resume), and the same guarantees hold — same config + seed → same bytes; a run saved
//! and resumed ends with the bytes of one that never stopped. Per environment step, in SB3's
//! order: pick an action (uniform in the box before `learning_starts`, then the learner's
//! exploring action), step, store, count, and when more than `learning_starts` steps were taken
//! and the count is a multiple of `train_freq`, do `gradient_steps` updates.
//!
//! Streams: exploration (random actions, exploration noise, SAC's collecting samples) from
//! [`STREAM_EXPLORE`], replay sampling and every update's noise from [`STREAM_REPLAY`],
//! networks from [`STREAM_INIT`]; episode seeds from [`episode_seed`].
//!
//! Resume across an episode: as for DQN, the state keeps the in-progress episode's reset seed
//! and actions (`episode/actions`, exact f32), and the first [`ContinuousTrainer::run_until`]
//! after a load replays them and checks the observation.
//!
//! State file: safetensors with the networks (`actor/…`, `actor_target/…`, `critic0/…`,
//! `critic0_target/…`, `log_alpha`), Adam moments (`optim/…`), replay (`replay/…` as DQN's, plus
//! `replay/continuous_actions`), `episode/obs` and `episode/actions`; counters, RNG positions
//! and the config in the single `pushbench` metadata key.

use super::config::ContinuousConfig;
use super::learner::{ActorCritic, ContinuousUpdateStats};
use super::replay::ContinuousReplay;
use super::{ContinuousEnv, check_action};
use crate::checkpoint::{TensorReader, TensorWriter};
use crate::error::AgentError;
use crate::replay::ReplaySnapshot;
use crate::seeding::{
    RngState, STREAM_EXPLORE, STREAM_INIT, STREAM_REPLAY, derive_seed, episode_seed, stream_rng,
};
use crate::trainer::{EpisodeSummary, Progress};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Format tag of continuous trainer-state files.
pub const CONTINUOUS_STATE_FORMAT: &str = "pushbench-continuous-trainer-state-v1";
/// Format tag of continuous network checkpoints.
pub const CONTINUOUS_CHECKPOINT_FORMAT: &str = "pushbench-continuous-checkpoint-v1";

/// What [`ContinuousTrainer::run_until`] reports as it goes.
#[derive(Debug)]
pub enum ContinuousEvent<'a> {
    /// An episode ended (`condition` is 0: one condition per call).
    EpisodeEnd(EpisodeSummary),
    /// A gradient step was done.
    Update {
        /// Its statistics.
        stats: ContinuousUpdateStats,
        /// TD errors `y − Q_1(s, a)` of its minibatch.
        td_errors: &'a [f32],
        /// Env-step counter at the update.
        env_steps: u64,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct EpisodeInProgress {
    seed: u64,
    obs: Vec<f32>,
    actions: Vec<f32>,
    episode_return: f64,
}

#[derive(Debug, Serialize, Deserialize)]
struct EpisodeMeta {
    seed: u64,
    episode_return_bits: u64,
    steps: usize,
}

#[derive(Debug, Serialize, Deserialize)]
struct StateMeta {
    format: String,
    config_toml: String,
    seed: u64,
    obs_dim: usize,
    action_dim: usize,
    env_steps: u64,
    episodes: u64,
    gradient_steps: u64,
    adam_steps: Vec<u64>,
    explore_rng: RngState,
    replay_rng: RngState,
    replay_head: usize,
    replay_len: usize,
    episode: Option<EpisodeMeta>,
}

/// What a continuous checkpoint's metadata says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousCheckpointInfo {
    /// Always [`CONTINUOUS_CHECKPOINT_FORMAT`].
    pub format: String,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// The training config, as TOML.
    pub config_toml: String,
}

fn env_err<E: std::error::Error + Send + Sync + 'static>(e: E) -> AgentError {
    AgentError::Env(Box::new(e))
}

fn meta_err(e: serde_json::Error) -> AgentError {
    AgentError::Metadata(e.to_string())
}

/// DDPG / TD3 / SAC training state and loop.
#[derive(Debug, Clone)]
pub struct ContinuousTrainer {
    config: ContinuousConfig,
    seed: u64,
    learner: ActorCritic,
    replay: ContinuousReplay,
    explore_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    env_steps: u64,
    episodes: u64,
    episode: Option<EpisodeInProgress>,
    needs_env_replay: bool,
    action: Vec<f32>,
}

impl ContinuousTrainer {
    /// A fresh run: networks from `seed`, empty replay, step 0. Refuses (before allocating) a
    /// replay that cannot fit in the available memory.
    pub fn new(
        config: &ContinuousConfig,
        obs_dim: usize,
        action_dim: usize,
        seed: u64,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        if let (Some(available), needed) =
            (crate::config::available_memory(), config.peak_memory_bytes(obs_dim, action_dim))
            && needed.is_none_or(|n| n > available)
        {
            return Err(AgentError::InsufficientMemory {
                field: "replay.capacity".into(),
                needed: needed.map_or_else(|| "more than 18 EB".into(), |n| format!("{n} B")),
                available: format!("{available} B"),
                detail: format!(
                    "{} transitions of {obs_dim} f32 observations and {action_dim} f32 actions, held 3× at a save",
                    config.replay.capacity
                ),
            });
        }
        let learner = ActorCritic::new(config, obs_dim, action_dim, derive_seed(seed, STREAM_INIT))?;
        Ok(Self {
            replay: ContinuousReplay::new(config.replay.capacity, obs_dim, action_dim),
            explore_rng: stream_rng(seed, STREAM_EXPLORE),
            replay_rng: stream_rng(seed, STREAM_REPLAY),
            env_steps: 0,
            episodes: 0,
            episode: None,
            needs_env_replay: false,
            action: vec![0.0; action_dim],
            config: config.clone(),
            seed,
            learner,
        })
    }

    /// [`ContinuousTrainer::new`] with the sizes taken from `env`.
    pub fn for_env<E: ContinuousEnv>(
        config: &ContinuousConfig,
        env: &E,
        seed: u64,
    ) -> Result<Self, AgentError> {
        Self::new(config, env.obs_dim(), env.action_dim(), seed)
    }

    /// The learner.
    pub fn learner(&self) -> &ActorCritic {
        &self.learner
    }

    /// The learner, mutable (tests and audits).
    pub fn learner_mut(&mut self) -> &mut ActorCritic {
        &mut self.learner
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ContinuousReplay {
        &self.replay
    }

    /// The config.
    pub fn config(&self) -> &ContinuousConfig {
        &self.config
    }

    /// Counters now.
    pub fn progress(&self) -> Progress {
        Progress {
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps: self.learner.gradient_steps(),
            finished: self.env_steps >= self.config.total_timesteps,
        }
    }

    /// Steps taken so far in the unfinished training episode (0 between episodes).
    pub fn episode_steps(&self) -> usize {
        self.episode.as_ref().map_or(0, |e| e.actions.len() / self.learner.action_dim())
    }

    fn check_env<E: ContinuousEnv>(&self, env: &E) -> Result<(), AgentError> {
        if env.obs_dim() != self.learner.obs_dim() {
            return Err(AgentError::shape("env obs_dim", self.learner.obs_dim(), env.obs_dim()));
        }
        if env.action_dim() != self.learner.action_dim() {
            return Err(AgentError::shape("env action_dim", self.learner.action_dim(), env.action_dim()));
        }
        Ok(())
    }

    fn replay_episode<E: ContinuousEnv>(
        &mut self,
        env: &mut E,
        condition: &E::Condition,
    ) -> Result<(), AgentError> {
        let Some(ep) = &self.episode else {
            return Ok(());
        };
        let k = self.learner.action_dim();
        let mut obs = env.reset(ep.seed, condition).map_err(env_err)?;
        for (i, a) in ep.actions.chunks_exact(k).enumerate() {
            let step = env.step(a).map_err(env_err)?;
            if step.done() {
                return Err(AgentError::EnvReplayMismatch { step: i + 1 });
            }
            obs = step.obs;
        }
        if obs.len() != ep.obs.len() || obs.iter().zip(&ep.obs).any(|(a, b)| a.to_bits() != b.to_bits()) {
            return Err(AgentError::EnvReplayMismatch { step: ep.actions.len() / k });
        }
        self.needs_env_replay = false;
        Ok(())
    }

    /// Runs environment steps until `min(step_limit, total_timesteps)` were taken in total,
    /// every episode under `condition` (pass the same one on every call), reporting to
    /// `on_event`.
    pub fn run_until<E, F>(
        &mut self,
        env: &mut E,
        condition: &E::Condition,
        step_limit: u64,
        mut on_event: F,
    ) -> Result<Progress, AgentError>
    where
        E: ContinuousEnv,
        F: FnMut(ContinuousEvent<'_>),
    {
        self.check_env(env)?;
        if self.needs_env_replay {
            self.replay_episode(env, condition)?;
        }
        let limit = step_limit.min(self.config.total_timesteps);
        let (d, k) = (self.learner.obs_dim(), self.learner.action_dim());
        while self.env_steps < limit {
            if self.episode.is_none() {
                let seed = episode_seed(self.seed, self.episodes);
                let obs = env.reset(seed, condition).map_err(env_err)?;
                if obs.len() != d {
                    return Err(AgentError::shape("reset observation", d, obs.len()));
                }
                self.episode =
                    Some(EpisodeInProgress { seed, obs, actions: Vec::new(), episode_return: 0.0 });
            }
            let mut ep = self.episode.take().expect("episode started above");
            if self.env_steps < self.config.learning_starts {
                for a in &mut self.action {
                    *a = self.explore_rng.random_range(-1.0f32..=1.0);
                }
            } else {
                self.learner.explore_action(&ep.obs, &mut self.explore_rng, &mut self.action)?;
            }
            check_action("trainer", &self.action, k)?;
            let step = env.step(&self.action).map_err(env_err)?;
            if step.obs.len() != d {
                return Err(AgentError::shape("step observation", d, step.obs.len()));
            }
            self.replay.push(
                &ep.obs,
                &self.action,
                step.reward,
                &step.obs,
                step.terminated,
                step.truncated,
            )?;
            self.replay.tag_newest([self.episodes as u32, (ep.actions.len() / k) as u32, 0]);
            self.env_steps += 1;
            ep.episode_return += step.reward;
            ep.actions.extend_from_slice(&self.action);
            if step.done() {
                on_event(ContinuousEvent::EpisodeEnd(EpisodeSummary {
                    index: self.episodes,
                    seed: ep.seed,
                    episode_return: ep.episode_return,
                    length: (ep.actions.len() / k) as u64,
                    terminated: step.terminated,
                    env_steps: self.env_steps,
                    condition: 0,
                }));
                self.episodes += 1;
            } else {
                ep.obs = step.obs;
                self.episode = Some(ep);
            }
            if self.env_steps > self.config.learning_starts
                && self.env_steps.is_multiple_of(self.config.train_freq)
                && self.learner.can_update(&self.replay)
            {
                for _ in 0..self.config.gradient_steps {
                    let stats = self.learner.update(&self.replay, &mut self.replay_rng);
                    on_event(ContinuousEvent::Update {
                        stats,
                        td_errors: self.learner.last_td_errors(),
                        env_steps: self.env_steps,
                    });
                }
            }
        }
        Ok(self.progress())
    }

    /// The networks (and `log_alpha`) as a checkpoint: same weights, same bytes.
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        checkpoint_bytes(&self.learner)
    }

    /// Everything needed to continue this run exactly (layout in the module docs).
    pub fn state_bytes(&self) -> Result<Vec<u8>, AgentError> {
        let (d, k) = (self.learner.obs_dim(), self.learner.action_dim());
        let mut w = TensorWriter::default();
        self.learner.write_networks(&mut w);
        let adam_steps = self.learner.write_optimizers(&mut w);
        let (snap, actions) = self.replay.snapshot();
        let len = snap.actions.len();
        w.f32("replay/obs", vec![len, d], &snap.obs);
        w.f32("replay/continuous_actions", vec![len, k], &actions);
        w.f32("replay/rewards", vec![len], &snap.rewards);
        w.u8("replay/terminated", vec![len], &snap.terminated);
        w.u8("replay/truncated", vec![len], &snap.truncated);
        w.f32("replay/final_obs", vec![snap.final_obs.len() / d, d], &snap.final_obs);
        w.f32("replay/tail_next_obs", vec![d], &snap.tail_next_obs);
        w.u32("replay/tags", vec![snap.tags.len()], &snap.tags);
        if let Some(ep) = &self.episode {
            w.f32("episode/obs", vec![d], &ep.obs);
            w.f32("episode/actions", vec![ep.actions.len() / k, k], &ep.actions);
        }
        let meta = StateMeta {
            format: CONTINUOUS_STATE_FORMAT.to_string(),
            config_toml: self.config.to_toml_string()?,
            seed: self.seed,
            obs_dim: d,
            action_dim: k,
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps: self.learner.gradient_steps(),
            adam_steps,
            explore_rng: RngState::capture(&self.explore_rng),
            replay_rng: RngState::capture(&self.replay_rng),
            replay_head: self.replay.head(),
            replay_len: len,
            episode: self.episode.as_ref().map(|e| EpisodeMeta {
                seed: e.seed,
                episode_return_bits: e.episode_return.to_bits(),
                steps: e.actions.len() / k,
            }),
        };
        w.finish(serde_json::to_string(&meta).map_err(meta_err)?)
    }

    /// Rebuilds a trainer from [`ContinuousTrainer::state_bytes`]; the next run replays the
    /// in-progress episode on the environment first.
    pub fn from_state_bytes(bytes: &[u8]) -> Result<Self, AgentError> {
        let r = TensorReader::open(bytes)?;
        let meta: StateMeta = serde_json::from_str(r.metadata()).map_err(meta_err)?;
        if meta.format != CONTINUOUS_STATE_FORMAT {
            return Err(AgentError::Metadata(format!(
                "format `{}`, expected `{CONTINUOUS_STATE_FORMAT}`",
                meta.format
            )));
        }
        let config = ContinuousConfig::from_toml_str(&meta.config_toml)?;
        let (d, k) = (meta.obs_dim, meta.action_dim);
        let mut learner = ActorCritic::new(&config, d, k, 0)?;
        learner.read_networks(&r)?;
        learner.read_optimizers(&r, &meta.adam_steps)?;
        learner.set_gradient_steps(meta.gradient_steps);
        let len = meta.replay_len;
        let snap = ReplaySnapshot {
            obs: r.f32("replay/obs", &[len, d])?,
            actions: vec![0; len],
            rewards: r.f32("replay/rewards", &[len])?,
            terminated: r.u8("replay/terminated", len)?,
            truncated: r.u8("replay/truncated", len)?,
            final_obs: r.f32_rows("replay/final_obs", d)?,
            tail_next_obs: r.f32("replay/tail_next_obs", &[d])?,
            tags: r.u32("replay/tags", crate::replay::TAG_LEN * len)?,
        };
        let actions = r.f32("replay/continuous_actions", &[len, k])?;
        let replay =
            ContinuousReplay::from_snapshot(config.replay.capacity, d, k, meta.replay_head, &snap, &actions)?;
        let episode = match meta.episode {
            None => None,
            Some(e) => Some(EpisodeInProgress {
                seed: e.seed,
                obs: r.f32("episode/obs", &[d])?,
                actions: r.f32("episode/actions", &[e.steps, k])?,
                episode_return: f64::from_bits(e.episode_return_bits),
            }),
        };
        Ok(Self {
            seed: meta.seed,
            explore_rng: meta.explore_rng.restore()?,
            replay_rng: meta.replay_rng.restore()?,
            env_steps: meta.env_steps,
            episodes: meta.episodes,
            needs_env_replay: episode.is_some(),
            episode,
            replay,
            action: vec![0.0; k],
            config,
            learner,
        })
    }

    /// [`ContinuousTrainer::state_bytes`] into a file.
    pub fn save_state(&self, path: impl AsRef<std::path::Path>) -> Result<(), AgentError> {
        crate::checkpoint::write_file(path, &self.state_bytes()?)
    }

    /// [`ContinuousTrainer::from_state_bytes`] from a file.
    pub fn load_state(path: impl AsRef<std::path::Path>) -> Result<Self, AgentError> {
        Self::from_state_bytes(&crate::checkpoint::read_file(path)?)
    }
}

/// A learner's networks as safetensors bytes (deterministic: same weights, same bytes).
pub fn checkpoint_bytes(learner: &ActorCritic) -> Result<Vec<u8>, AgentError> {
    let info = ContinuousCheckpointInfo {
        format: CONTINUOUS_CHECKPOINT_FORMAT.to_string(),
        obs_dim: learner.obs_dim(),
        action_dim: learner.action_dim(),
        config_toml: learner.config().to_toml_string()?,
    };
    let mut w = TensorWriter::default();
    learner.write_networks(&mut w);
    w.finish(serde_json::to_string(&info).map_err(meta_err)?)
}

/// Reads a continuous checkpoint's metadata (a DQN checkpoint is refused naming both formats).
pub fn checkpoint_info(bytes: &[u8]) -> Result<ContinuousCheckpointInfo, AgentError> {
    let r = TensorReader::open(bytes)?;
    let value: serde_json::Value = serde_json::from_str(r.metadata()).map_err(meta_err)?;
    let format = value.get("format").and_then(|f| f.as_str()).unwrap_or("").to_string();
    if format != CONTINUOUS_CHECKPOINT_FORMAT {
        return Err(AgentError::Metadata(format!(
            "format `{format}`, expected `{CONTINUOUS_CHECKPOINT_FORMAT}`"
        )));
    }
    serde_json::from_value(value).map_err(meta_err)
}

/// The deterministic actor of a checkpoint (SAC: the mean action), for evaluation.
#[derive(Debug, Clone)]
pub struct ContinuousPolicy {
    learner: ActorCritic,
}

impl ContinuousPolicy {
    /// The action for `obs` (`action_dim` values in [−1, 1]); a wrong length is an error.
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>, AgentError> {
        self.learner.greedy_action(obs)
    }

    /// The learner behind it (critic values for audit records).
    pub fn learner_mut(&mut self) -> &mut ActorCritic {
        &mut self.learner
    }
}

/// A [`ContinuousPolicy`] shaped by the checkpoint's own metadata.
pub fn load_continuous_policy(bytes: &[u8]) -> Result<ContinuousPolicy, AgentError> {
    let info = checkpoint_info(bytes)?;
    let config = ContinuousConfig::from_toml_str(&info.config_toml)?;
    let mut learner = ActorCritic::new(&config, info.obs_dim, info.action_dim, 0)?;
    learner.read_networks(&TensorReader::open(bytes)?)?;
    Ok(ContinuousPolicy { learner })
}
