//! The training loop for any [`gym::Env`], steppable in chunks and resumable bit-for-bit.
//!
//! Why a struct and not a function: the CLI draws progress bars, evaluates and checkpoints
//! between chunks ([`Trainer::run_until`]), and a run interrupted and resumed must end with the
//! same bytes as one that never stopped. So the trainer owns every piece of state: learner,
//! replay, each RNG stream, the counters (the ε schedule is a function of the env-step counter)
//! and the in-progress episode.
//!
//! Per environment step, in SB3's order: pick an action (uniformly random before
//! `learning_starts`, then ε-greedy), step, store the transition, count the step, hard-sync the
//! target on its period, and — when more than `learning_starts` steps were taken and the count is
//! a multiple of `train_freq` — do `gradient_steps` updates.
//!
//! Threads: each [`Trainer::run_until`] call leads a [`crate::parallel::Crew`]: the update's split
//! phases may be taken up by the pipelined collector's thread (once its round's steps are done)
//! and by [`Trainer::set_update_helpers`] threads. None of them changes a byte.
//!
//! Resume across an episode: a generic environment cannot be snapshotted, so the state keeps the
//! in-progress episode's reset seed and actions; the first [`Trainer::run_until`] after
//! [`Trainer::from_state_bytes`] replays them and checks that the observation matches the saved
//! one (so the environment must be deterministic given its seed and the same condition).
//!
//! State file: safetensors with the networks (`q/…`, `target/…`), Adam moments
//! (`optim/adam_m/…`, `optim/adam_v/…`), replay arrays (`replay/…`, oldest first) and the current
//! observation (`episode/obs`); counters, RNG positions, the config (TOML) and the episode's
//! actions are the JSON value of the single `pushbench` metadata key.

use crate::checkpoint::{
    TensorReader, TensorWriter, checkpoint_bytes, read_network_tensors, write_network_tensors,
};
use crate::conditions::ConditionSchedule;
use crate::config::{Collector, DqnConfig};
use crate::dqn::{Dqn, GreedyPolicy, UpdateStats};
use crate::error::AgentError;
use crate::mlp::MlpQNetwork;
use crate::parallel::{Backoff, Crew, SetOnDrop};
use crate::qnet::{QNetwork, argmax};
use crate::replay::{ReplayBuffer, ReplaySnapshot};
use crate::seeding::{
    RngState, STREAM_EXPLORE, STREAM_INIT, STREAM_REPLAY, derive_seed, episode_seed, stream_rng,
};
use gym::Env;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Format tag of trainer-state files.
pub const TRAINER_STATE_FORMAT: &str = "pushbench-dqn-trainer-state-v1";

/// A finished training episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSummary {
    /// 0-based index among training episodes.
    pub index: u64,
    /// Its reset seed.
    pub seed: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps.
    pub length: u64,
    /// Ended by termination (else by truncation).
    pub terminated: bool,
    /// Env-step counter at its end.
    pub env_steps: u64,
    /// Its training condition's tag (what the [`ConditionSchedule`] returned for it).
    pub condition: u32,
}

/// What [`Trainer::run_until`] reports to its callback as it goes.
#[derive(Debug)]
pub enum TrainEvent<'a> {
    /// An episode ended.
    EpisodeEnd(EpisodeSummary),
    /// A gradient step was done.
    Update {
        /// Its statistics.
        stats: UpdateStats,
        /// TD errors `y − Q(s, a)` of its minibatch.
        td_errors: &'a [f32],
        /// Env-step counter at the update.
        env_steps: u64,
        /// The minibatch and what the learner computed from it.
        view: crate::dqn::UpdateView<'a>,
        /// The buffer it was sampled from (for the rows' tags).
        replay: &'a ReplayBuffer,
    },
}

/// Counters after a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Env steps taken in total.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Gradient steps taken.
    pub gradient_steps: u64,
    /// `env_steps == total_timesteps`.
    pub finished: bool,
}

#[derive(Debug, Clone, PartialEq)]
struct EpisodeInProgress {
    seed: u64,
    condition: u32,
    obs: Vec<f32>,
    actions: Vec<u32>,
    episode_return: f64,
}

/// DQN training state and loop.
#[derive(Debug, Clone)]
pub struct Trainer<Q: QNetwork = MlpQNetwork> {
    config: DqnConfig,
    seed: u64,
    dqn: Dqn<Q>,
    replay: ReplayBuffer,
    explore_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    env_steps: u64,
    episodes: u64,
    episode: Option<EpisodeInProgress>,
    needs_env_replay: bool,
    q: Vec<f32>,
    /// Pipelined collector: the round that ended at `env_steps` still owes its gradient steps
    /// (they run beside the next round's collection).
    pending_update: bool,
    /// Pipelined collector: the network the collector acts with (a copy of the online one).
    acting: Option<Q>,
    /// Threads that do nothing but take parts of the update's phases (see
    /// [`Trainer::set_update_helpers`]); not part of the state: the bytes do not depend on it.
    update_helpers: usize,
}

#[derive(Debug, Serialize, Deserialize)]
struct EpisodeMeta {
    seed: u64,
    episode_return_bits: u64,
    actions: Vec<u32>,
}

#[derive(Debug, Serialize, Deserialize)]
struct TrainerMeta {
    format: String,
    config_toml: String,
    seed: u64,
    obs_dim: usize,
    n_actions: usize,
    env_steps: u64,
    episodes: u64,
    gradient_steps: u64,
    adam_step: u64,
    explore_rng: RngState,
    replay_rng: RngState,
    replay_head: usize,
    replay_len: usize,
    episode: Option<EpisodeMeta>,
    /// Pipelined collector only: the last round's gradient steps are still to run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pending_update: bool,
    /// Prioritized replay: the sampler's state besides its leaves (tensor
    /// [`crate::prioritized::LEAF_TENSOR`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    prioritized: Option<crate::prioritized::PrioritizedMeta>,
}

fn env_err<E: std::error::Error + Send + Sync + 'static>(e: E) -> AgentError {
    AgentError::Env(Box::new(e))
}

impl Trainer<MlpQNetwork> {
    /// A fresh run: networks initialised from `seed`, empty replay, step 0.
    /// Refuses (typed, before allocating) a replay that cannot fit in the available memory.
    pub fn new(config: &DqnConfig, obs_dim: usize, n_actions: usize, seed: u64) -> Result<Self, AgentError> {
        config.check_memory(obs_dim, crate::config::available_memory())?;
        let dqn = Dqn::new(config, obs_dim, n_actions, derive_seed(seed, STREAM_INIT))?;
        Ok(Self::with_learner(dqn, seed))
    }

    /// [`Trainer::new`] with the sizes taken from `env`.
    pub fn for_env<E: Env>(config: &DqnConfig, env: &E, seed: u64) -> Result<Self, AgentError> {
        Self::new(config, env.obs_dim(), env.n_actions(), seed)
    }

    /// Rebuilds a trainer from [`Trainer::state_bytes`]; the next [`Trainer::run_until`]
    /// replays the in-progress episode on the environment first.
    pub fn from_state_bytes(bytes: &[u8]) -> Result<Self, AgentError> {
        let r = TensorReader::open(bytes)?;
        let meta: TrainerMeta =
            serde_json::from_str(r.metadata()).map_err(|e| AgentError::Metadata(e.to_string()))?;
        if meta.format != TRAINER_STATE_FORMAT {
            return Err(AgentError::Metadata(format!(
                "format `{}`, expected `{TRAINER_STATE_FORMAT}`",
                meta.format
            )));
        }
        let config = DqnConfig::from_toml_str(&meta.config_toml)?;
        let (d, n_actions) = (meta.obs_dim, meta.n_actions);
        // The initialisation seed of the run (its draws are overwritten by the saved tensors, but
        // the noise of noisy nets derives from it).
        let mut dqn = Dqn::new(&config, d, n_actions, derive_seed(meta.seed, STREAM_INIT))?;
        read_network_tensors(&r, &mut dqn)?;
        let (_, like) = dqn.online().optimizer_state();
        let moments = r.named_like("optim/", &like)?;
        dqn.online_mut().set_optimizer_state(meta.adam_step, &moments)?;
        dqn.set_gradient_steps(meta.gradient_steps);
        let len = meta.replay_len;
        let snap = ReplaySnapshot {
            obs: r.f32("replay/obs", &[len, d])?,
            actions: r.u32("replay/actions", len)?,
            rewards: r.f32("replay/rewards", &[len])?,
            terminated: r.u8("replay/terminated", len)?,
            truncated: r.u8("replay/truncated", len)?,
            final_obs: r.f32_rows("replay/final_obs", d)?,
            tail_next_obs: r.f32("replay/tail_next_obs", &[d])?,
            // State files from before training conditions hold (episode, step) pairs.
            tags: r
                .u32("replay/tags", crate::replay::TAG_LEN * len)
                .or_else(|_| r.u32("replay/tags", 2 * len))?,
        };
        let replay = ReplayBuffer::from_snapshot(config.buffer_capacity(), d, meta.replay_head, &snap)?;
        if let Some(p) = config.prioritized() {
            let saved = meta.prioritized.ok_or_else(|| {
                AgentError::Metadata("prioritized replay: the state has no sampler state".into())
            })?;
            let leaf_bits = r.u32(crate::prioritized::LEAF_TENSOR, 2 * len)?;
            let state = crate::prioritized::PrioritizedState { meta: saved, leaf_bits };
            dqn.set_prioritized(crate::prioritized::PrioritizedReplay::from_state(
                p.alpha,
                p.priority_eps,
                &replay,
                &state,
            )?);
        }
        let episode = match meta.episode {
            None => None,
            Some(e) => Some(EpisodeInProgress {
                seed: e.seed,
                // Re-derived from the schedule when the episode is replayed on resume.
                condition: 0,
                obs: r.f32("episode/obs", &[d])?,
                actions: e.actions,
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
            q: vec![0.0; n_actions],
            pending_update: meta.pending_update,
            acting: None,
            update_helpers: 0,
            config,
            dqn,
        })
    }

    /// [`Trainer::from_state_bytes`] from a file.
    pub fn load_state(path: impl AsRef<std::path::Path>) -> Result<Self, AgentError> {
        Self::from_state_bytes(&crate::checkpoint::read_file(path)?)
    }
}

impl<Q: QNetwork> Trainer<Q> {
    /// A fresh run around a given learner.
    pub fn with_learner(dqn: Dqn<Q>, seed: u64) -> Self {
        let config = dqn.config().clone();
        let d = dqn.online().obs_dim();
        let n_actions = dqn.online().n_actions();
        Self {
            replay: ReplayBuffer::new(config.buffer_capacity(), d),
            explore_rng: stream_rng(seed, STREAM_EXPLORE),
            replay_rng: stream_rng(seed, STREAM_REPLAY),
            env_steps: 0,
            episodes: 0,
            episode: None,
            needs_env_replay: false,
            q: vec![0.0; n_actions],
            pending_update: false,
            acting: None,
            update_helpers: 0,
            config,
            seed,
            dqn,
        }
    }

    /// Starts `n` threads (for each [`Trainer::run_until`] call) that only take parts of the
    /// update's products and elementwise passes ([`crate::parallel`]); 0 (the default): none.
    /// The pipelined collector's thread helps anyway once its round's steps are done, so this is
    /// for the sequential collector on an otherwise idle core (a helper spins between updates).
    /// The trained bytes are the same for any `n` (tested).
    pub fn set_update_helpers(&mut self, n: usize) {
        self.update_helpers = n;
    }

    /// The learner.
    pub fn dqn(&self) -> &Dqn<Q> {
        &self.dqn
    }

    /// The learner, mutable (tests and audits).
    pub fn dqn_mut(&mut self) -> &mut Dqn<Q> {
        &mut self.dqn
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The config.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// The run seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Counters now.
    pub fn progress(&self) -> Progress {
        Progress {
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps: self.dqn.gradient_steps(),
            finished: self.env_steps >= self.config.total_timesteps,
        }
    }

    /// Steps taken so far in the unfinished training episode (0 between episodes).
    pub fn episode_steps(&self) -> usize {
        self.episode.as_ref().map_or(0, |e| e.actions.len())
    }

    /// ε that the next ε-greedy step uses.
    pub fn epsilon(&self) -> f64 {
        self.config.epsilon_at(self.env_steps)
    }

    /// The online and target networks as a checkpoint (see [`crate::checkpoint`]).
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        checkpoint_bytes(&self.dqn)
    }

    fn select_action(&mut self, obs: &[f32]) -> usize {
        select_action(
            &self.config,
            self.env_steps,
            &mut self.explore_rng,
            self.dqn.online_mut(),
            &mut self.q,
            obs,
        )
    }

    fn check_env<E: Env>(&self, env: &E) -> Result<(), AgentError> {
        let (d, n) = (self.dqn.online().obs_dim(), self.q.len());
        if env.obs_dim() != d {
            return Err(AgentError::shape("env obs_dim", d, env.obs_dim()));
        }
        if env.n_actions() != n {
            return Err(AgentError::shape("env n_actions", n, env.n_actions()));
        }
        Ok(())
    }

    /// Brings `env` to the saved in-progress episode's state by replaying its actions under the
    /// condition the schedule gives that episode.
    fn replay_episode<E: Env>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
    ) -> Result<(), AgentError> {
        let Some(ep) = &mut self.episode else {
            return Ok(());
        };
        let (condition, tag) = conditions.episode_condition(self.episodes)?;
        ep.condition = tag;
        let mut obs = env.reset(ep.seed, &condition).map_err(env_err)?;
        for (k, &a) in ep.actions.iter().enumerate() {
            let step = env.step(a as usize).map_err(env_err)?;
            if step.done() {
                return Err(AgentError::EnvReplayMismatch { step: k + 1 });
            }
            obs = step.obs;
        }
        if obs.iter().zip(&ep.obs).any(|(a, b)| a.to_bits() != b.to_bits()) || obs.len() != ep.obs.len() {
            return Err(AgentError::EnvReplayMismatch { step: ep.actions.len() });
        }
        self.needs_env_replay = false;
        Ok(())
    }

    /// Runs environment steps until `min(step_limit, total_timesteps)` steps were taken in total,
    /// every training episode under `condition`, reporting episodes and updates to `on_event`.
    /// Pass the same `condition` on every call ([`Trainer::run_until_scheduled`] for a
    /// distribution of conditions).
    pub fn run_until<E, F>(
        &mut self,
        env: &mut E,
        condition: &E::Condition,
        step_limit: u64,
        on_event: F,
    ) -> Result<Progress, AgentError>
    where
        E: Env + Send,
        E::Condition: Clone + Sync,
        Q: Clone + Send,
        F: FnMut(TrainEvent<'_>),
    {
        self.run_until_scheduled(env, &crate::conditions::Always(condition), step_limit, on_event)
    }

    /// [`Trainer::run_until`] with training episode `i` reset under
    /// `conditions.episode_condition(i)`; pass the same schedule on every call (a resumed run
    /// too: an episode's condition is a function of its index, so replaying the in-progress
    /// episode gets the same one).
    pub fn run_until_scheduled<E, F>(
        &mut self,
        env: &mut E,
        conditions: &(dyn ConditionSchedule<E::Condition> + Sync),
        step_limit: u64,
        on_event: F,
    ) -> Result<Progress, AgentError>
    where
        E: Env + Send,
        Q: Clone + Send,
        F: FnMut(TrainEvent<'_>),
    {
        self.check_env(env)?;
        if self.needs_env_replay {
            self.replay_episode(env, conditions)?;
        }
        // This thread leads the update's split phases; helpers (dedicated ones, and the
        // pipelined collector between its rounds' steps) may take parts of them.
        let crew = Crew::new();
        std::thread::scope(|scope| {
            let _release = crew.release_on_drop();
            for _ in 0..self.update_helpers {
                scope.spawn(|| crew.help());
            }
            crew.lead(|| match self.config.collector {
                Collector::Sequential => self.run_sequential(env, conditions, step_limit, on_event),
                Collector::Pipelined => self.run_pipelined(env, conditions, step_limit, on_event, &crew),
            })
        })
    }

    /// The sequential loop: per step act, step, store, count, sync the target on its period,
    /// and train on multiples of `train_freq`.
    fn run_sequential<E, F>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        step_limit: u64,
        mut on_event: F,
    ) -> Result<Progress, AgentError>
    where
        E: Env,
        F: FnMut(TrainEvent<'_>),
    {
        let limit = step_limit.min(self.config.total_timesteps);
        let n_actions = self.q.len();
        while self.env_steps < limit {
            let obs_dim = self.replay.obs_dim();
            let mut ep = match self.episode.take() {
                Some(ep) => ep,
                None => EpisodeInProgress::start(env, conditions, self.seed, self.episodes, obs_dim)?,
            };
            let action = self.select_action(&ep.obs);
            debug_assert!(action < n_actions);
            let step = step_checked(env, action, obs_dim)?;
            self.replay.push(&ep.obs, action, step.reward, &step.obs, step.terminated, step.truncated)?;
            // Provenance for audit records of sampled batches: (training episode, step in it,
            // its training condition).
            self.replay.tag_newest([self.episodes as u32, ep.actions.len() as u32, ep.condition]);
            self.env_steps += 1;
            self.dqn.after_env_step(self.env_steps);
            ep.episode_return += step.reward;
            ep.actions.push(action as u32);
            if step.done() {
                on_event(TrainEvent::EpisodeEnd(EpisodeSummary {
                    index: self.episodes,
                    seed: ep.seed,
                    episode_return: ep.episode_return,
                    length: ep.actions.len() as u64,
                    terminated: step.terminated,
                    env_steps: self.env_steps,
                    condition: ep.condition,
                }));
                self.episodes += 1;
            } else {
                ep.obs = step.obs;
                self.episode = Some(ep);
            }
            if round_trains(&self.config, self.env_steps, &self.dqn, &self.replay) {
                for _ in 0..self.config.gradient_steps {
                    let stats = self.dqn.update(&self.replay, &mut self.replay_rng);
                    on_event(TrainEvent::Update {
                        stats,
                        td_errors: self.dqn.last_td_errors(),
                        env_steps: self.env_steps,
                        view: self.dqn.last_update(),
                        replay: &self.replay,
                    });
                }
            }
        }
        Ok(self.progress())
    }

    /// The round's `gradient_steps` updates, each reported to `on_event`; `after_forward` is
    /// called once the first update's forward passes are done.
    fn train_round<F: FnMut(TrainEvent<'_>)>(
        dqn: &mut Dqn<Q>,
        replay: &ReplayBuffer,
        replay_rng: &mut ChaCha8Rng,
        gradient_steps: u32,
        env_steps: u64,
        on_event: &mut F,
        after_forward: impl FnOnce(),
    ) {
        let mut after_forward = Some(after_forward);
        for _ in 0..gradient_steps {
            let stats = dqn.update_with(replay, replay_rng, || after_forward.take().map_or((), |f| f()));
            on_event(TrainEvent::Update {
                stats,
                td_errors: dqn.last_td_errors(),
                env_steps,
                view: dqn.last_update(),
                replay,
            });
        }
    }

    /// The pipelined loop ([`Collector::Pipelined`]): round by round (up to the next multiple of
    /// `train_freq`), a collector thread (one for the whole call) collects the round's steps with
    /// a copy of the online network taken at the round's start, while this thread runs the
    /// previous round's updates (reporting them); then the collected transitions enter replay in
    /// order, the target follows its env-step period, and the episode ends are reported. The
    /// collector first helps with the update's forward passes (the online pass over `s` and
    /// the target's over `s'` run side by side, one per core), then collects its steps while
    /// this thread runs the backward pass, then helps with what is left (`crew`, led by this
    /// thread). Every value depends only on the config, the seed and the environment, never on
    /// which thread finished first or ran which part.
    fn run_pipelined<E, F>(
        &mut self,
        env: &mut E,
        conditions: &(dyn ConditionSchedule<E::Condition> + Sync),
        step_limit: u64,
        mut on_event: F,
        crew: &Crew,
    ) -> Result<Progress, AgentError>
    where
        E: Env + Send,
        Q: Clone + Send,
        F: FnMut(TrainEvent<'_>),
    {
        let limit = step_limit.min(self.config.total_timesteps);
        let train_freq = self.config.train_freq;
        let gradient_steps = self.config.gradient_steps;
        let obs_dim = self.replay.obs_dim();
        let acting = Mutex::new(match self.acting.take() {
            Some(a) => a,
            None => self.dqn.online().clone(),
        });
        let handoff = Handoff::default();
        let mut collector = Collection {
            config: &self.config,
            seed: self.seed,
            explore_rng: &mut self.explore_rng,
            acting: &acting,
            q: &mut self.q,
            episode: &mut self.episode,
            episodes: self.episodes,
            env_steps: self.env_steps,
            obs_dim,
            steps: Vec::new(),
        };
        let (dqn, replay, replay_rng) = (&mut self.dqn, &mut self.replay, &mut self.replay_rng);
        let (env_steps, episodes, pending_update) =
            (&mut self.env_steps, &mut self.episodes, &mut self.pending_update);
        let config = &self.config;
        let result = std::thread::scope(|scope| -> Result<(), AgentError> {
            // Ends the collector however this thread leaves the scope (error or panic too).
            let _quit = SetOnDrop(&handoff.quit);
            let worker = scope.spawn(|| collector.serve(env, conditions, &handoff, crew));
            let mut round = 0;
            while *env_steps < limit {
                round += 1;
                let round_end = ((*env_steps / train_freq + 1) * train_freq).min(limit);
                acting.lock().expect("collector alive").copy_from(dqn.online());
                let trains = std::mem::take(pending_update) && gradient_steps > 0;
                *handoff.order.lock().expect("collector alive") = Some(RoundOrder {
                    end: round_end,
                    episodes: *episodes,
                    env_steps: *env_steps,
                    help_first: trains,
                });
                handoff.posted.store(round, Ordering::Release);
                if trains {
                    let forward_done = || handoff.forward_done.store(round, Ordering::Release);
                    Self::train_round(
                        dqn,
                        replay,
                        replay_rng,
                        gradient_steps,
                        *env_steps,
                        &mut on_event,
                        forward_done,
                    );
                }
                let returned = || handoff.returned.load(Ordering::Acquire) >= round;
                Backoff::until(|| returned() || worker.is_finished());
                let result =
                    if returned() { handoff.result.lock().ok().and_then(|mut r| r.take()) } else { None };
                let steps = match result {
                    Some(Ok(collected)) => collected?,
                    Some(Err(panic)) => std::panic::resume_unwind(panic),
                    // The collector ended without a result (it cannot, short of a bug): say so.
                    None => panic!("the pipelined collector thread stopped before returning round {round}"),
                };
                for c in steps {
                    replay.push(&c.obs, c.action, c.reward, &c.next_obs, c.terminated, c.truncated)?;
                    replay.tag_newest(c.tag);
                    *env_steps += 1;
                    dqn.after_env_step(*env_steps);
                    if let Some(end) = c.ended {
                        on_event(TrainEvent::EpisodeEnd(end));
                        *episodes += 1;
                    }
                }
                *pending_update = round_trains(config, *env_steps, dqn, replay);
            }
            Ok(())
        });
        self.acting = acting.into_inner().ok();
        result?;
        if self.pending_update && self.env_steps >= self.config.total_timesteps {
            // The last round has no next round to overlap with.
            self.pending_update = false;
            Self::train_round(
                &mut self.dqn,
                &self.replay,
                &mut self.replay_rng,
                gradient_steps,
                self.env_steps,
                &mut on_event,
                || {},
            );
        }
        Ok(self.progress())
    }

    /// Everything needed to continue this run exactly (see the module docs for the layout).
    pub fn state_bytes(&self) -> Result<Vec<u8>, AgentError> {
        let d = self.replay.obs_dim();
        let mut w = TensorWriter::default();
        write_network_tensors(&mut w, &self.dqn);
        let (adam_step, moments) = self.dqn.online().optimizer_state();
        w.named("optim/", &moments);
        let snap = self.replay.snapshot();
        let len = snap.actions.len();
        w.f32("replay/obs", vec![len, d], &snap.obs);
        w.u32("replay/actions", vec![len], &snap.actions);
        w.f32("replay/rewards", vec![len], &snap.rewards);
        w.u8("replay/terminated", vec![len], &snap.terminated);
        w.u8("replay/truncated", vec![len], &snap.truncated);
        w.f32("replay/final_obs", vec![snap.final_obs.len() / d.max(1), d], &snap.final_obs);
        w.f32("replay/tail_next_obs", vec![d], &snap.tail_next_obs);
        w.u32("replay/tags", vec![snap.tags.len()], &snap.tags);
        if let Some(ep) = &self.episode {
            w.f32("episode/obs", vec![d], &ep.obs);
        }
        let prioritized = self.dqn.prioritized().map(|per| per.state(&self.replay));
        if let Some(state) = &prioritized {
            w.u32(crate::prioritized::LEAF_TENSOR, vec![state.leaf_bits.len()], &state.leaf_bits);
        }
        let meta = TrainerMeta {
            format: TRAINER_STATE_FORMAT.to_string(),
            config_toml: self.config.to_toml_string()?,
            seed: self.seed,
            obs_dim: d,
            n_actions: self.q.len(),
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps: self.dqn.gradient_steps(),
            adam_step,
            explore_rng: RngState::capture(&self.explore_rng),
            replay_rng: RngState::capture(&self.replay_rng),
            replay_head: self.replay.head(),
            replay_len: len,
            episode: self.episode.as_ref().map(|e| EpisodeMeta {
                seed: e.seed,
                episode_return_bits: e.episode_return.to_bits(),
                actions: e.actions.clone(),
            }),
            pending_update: self.pending_update,
            prioritized: prioritized.map(|s| s.meta),
        };
        w.finish(serde_json::to_string(&meta).map_err(|e| AgentError::Metadata(e.to_string()))?)
    }

    /// [`Trainer::state_bytes`] into a file.
    pub fn save_state(&self, path: impl AsRef<std::path::Path>) -> Result<(), AgentError> {
        crate::checkpoint::write_file(path, &self.state_bytes()?)
    }
}

impl EpisodeInProgress {
    /// Resets `env` for training episode `index` of run `run_seed`, under the condition the
    /// schedule gives it (one home for both loops).
    fn start<E: Env>(
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        run_seed: u64,
        index: u64,
        obs_dim: usize,
    ) -> Result<Self, AgentError> {
        let seed = episode_seed(run_seed, index);
        let (condition, tag) = conditions.episode_condition(index)?;
        let obs = env.reset(seed, &condition).map_err(env_err)?;
        if obs.len() != obs_dim {
            return Err(AgentError::shape("reset observation", obs_dim, obs.len()));
        }
        Ok(Self { seed, condition: tag, obs, actions: Vec::new(), episode_return: 0.0 })
    }
}

/// `true` when the round that ended at `env_steps` trains (`learning_starts` passed, a multiple
/// of `train_freq`, enough transitions): one home for both loops.
fn round_trains<Q: QNetwork>(
    config: &DqnConfig,
    env_steps: u64,
    dqn: &Dqn<Q>,
    replay: &ReplayBuffer,
) -> bool {
    env_steps > config.learning_starts
        && env_steps.is_multiple_of(config.train_freq)
        && dqn.can_update(replay)
}

/// `env.step(action)`, its observation's length checked.
fn step_checked<E: Env>(
    env: &mut E,
    action: usize,
    obs_dim: usize,
) -> Result<gym::Step<E::Info>, AgentError> {
    let step = env.step(action).map_err(env_err)?;
    if step.obs.len() != obs_dim {
        return Err(AgentError::shape("step observation", obs_dim, step.obs.len()));
    }
    Ok(step)
}

/// The action for `obs` after `env_steps` steps: uniform before `learning_starts`, then
/// ε-greedy on `net` (one home for both loops).
fn select_action<Q: QNetwork>(
    config: &DqnConfig,
    env_steps: u64,
    rng: &mut ChaCha8Rng,
    net: &mut Q,
    q: &mut [f32],
    obs: &[f32],
) -> usize {
    let n = q.len();
    if env_steps < config.learning_starts {
        return rng.random_range(0..n);
    }
    let epsilon = config.epsilon_at(env_steps);
    if rng.random::<f64>() < epsilon {
        rng.random_range(0..n)
    } else {
        net.forward(obs, 1, q);
        argmax(q)
    }
}

/// One collected transition of the pipelined loop, waiting for the round's updates to finish.
struct Collected {
    obs: Vec<f32>,
    action: usize,
    reward: f64,
    next_obs: Vec<f32>,
    terminated: bool,
    truncated: bool,
    tag: crate::replay::Tag,
    ended: Option<EpisodeSummary>,
}

/// A round the pipelined loop's collector is to collect: up to `end` steps in total, starting
/// after `env_steps` steps and `episodes` episodes.
struct RoundOrder {
    end: u64,
    episodes: u64,
    env_steps: u64,
    /// The loop runs an update beside this round: help with its forward passes before stepping.
    help_first: bool,
}

/// A round's transitions, an environment error, or the collector's panic.
type RoundResult = std::thread::Result<Result<Vec<Collected>, AgentError>>;

/// Between the pipelined loop and its collector thread. Rounds are numbered from 1; each
/// counter holds the last round that reached that point, so waits are on atomics (spinning,
/// then yielding: a round is ≈ 1 ms) and the mutexes are never contended.
#[derive(Default)]
struct Handoff {
    order: Mutex<Option<RoundOrder>>,
    result: Mutex<Option<RoundResult>>,
    /// Rounds ordered by the loop.
    posted: AtomicU64,
    /// Rounds whose result the collector has stored.
    returned: AtomicU64,
    /// Rounds whose first update has finished its forward passes.
    forward_done: AtomicU64,
    /// The loop is done (or failed): the collector returns.
    quit: AtomicBool,
}

/// What the pipelined loop's collector thread owns for the loop's duration.
struct Collection<'a, Q> {
    config: &'a DqnConfig,
    seed: u64,
    explore_rng: &'a mut ChaCha8Rng,
    /// The network it acts with; the loop refreshes it from the online one between rounds.
    acting: &'a Mutex<Q>,
    q: &'a mut Vec<f32>,
    episode: &'a mut Option<EpisodeInProgress>,
    /// Episodes finished before this round.
    episodes: u64,
    /// Env steps taken before this round.
    env_steps: u64,
    obs_dim: usize,
    steps: Vec<Collected>,
}

impl<Q: QNetwork> Collection<'_, Q> {
    /// The collector thread: for each round the loop posts, collect it, hand its result back,
    /// then help with the loop's split phases until it posts the next; return when it quits.
    fn serve<E: Env>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        handoff: &Handoff,
        crew: &Crew,
    ) {
        let mut round = 0;
        loop {
            Backoff::until(|| {
                handoff.posted.load(Ordering::Acquire) > round || handoff.quit.load(Ordering::Acquire)
            });
            if handoff.posted.load(Ordering::Acquire) <= round {
                return; // quit, no round pending
            }
            round += 1;
            let order =
                handoff.order.lock().ok().and_then(|mut o| o.take()).expect("a posted round has an order");
            self.episodes = order.episodes;
            self.env_steps = order.env_steps;
            if order.help_first {
                // The update's forward passes first (one network per core, see
                // `Mlp::forward_cached_pair`), then this round's steps while the learner runs
                // the backward pass; it helps with the rest once they are done.
                crew.help_until(|| {
                    handoff.forward_done.load(Ordering::Acquire) >= round
                        || handoff.quit.load(Ordering::Acquire)
                });
            }
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.run(env, conditions, order.end).map(|()| std::mem::take(&mut self.steps))
            }));
            let failed = !matches!(result, Ok(Ok(_)));
            if let Ok(mut slot) = handoff.result.lock() {
                *slot = Some(result);
            }
            handoff.returned.store(round, Ordering::Release);
            if failed {
                return;
            }
            // Until the next round is posted: the rest of this round's updates, and the copy of
            // the online network into `acting` that precedes the next post.
            crew.help_until(|| {
                handoff.posted.load(Ordering::Acquire) > round || handoff.quit.load(Ordering::Acquire)
            });
        }
    }

    /// Steps `env` until `round_end` steps were taken in total, as the sequential loop would,
    /// acting with `acting`.
    fn run<E: Env>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        round_end: u64,
    ) -> Result<(), AgentError> {
        let mut steps = self.env_steps;
        let mut episodes = self.episodes;
        while steps < round_end {
            let mut ep = match self.episode.take() {
                Some(ep) => ep,
                None => EpisodeInProgress::start(env, conditions, self.seed, episodes, self.obs_dim)?,
            };
            let action = {
                let mut acting = self.acting.lock().expect("the loop does not panic holding it");
                select_action(self.config, steps, self.explore_rng, &mut *acting, self.q, &ep.obs)
            };
            let step = step_checked(env, action, self.obs_dim)?;
            steps += 1;
            let tag = [episodes as u32, ep.actions.len() as u32, ep.condition];
            ep.episode_return += step.reward;
            ep.actions.push(action as u32);
            let ended = step.done().then_some(EpisodeSummary {
                index: episodes,
                seed: ep.seed,
                episode_return: ep.episode_return,
                length: ep.actions.len() as u64,
                terminated: step.terminated,
                env_steps: steps,
                condition: ep.condition,
            });
            let obs = std::mem::take(&mut ep.obs);
            if ended.is_some() {
                episodes += 1;
            } else {
                ep.obs = step.obs.clone();
                *self.episode = Some(ep);
            }
            self.steps.push(Collected {
                obs,
                action,
                reward: step.reward,
                next_obs: step.obs,
                terminated: step.terminated,
                truncated: step.truncated,
                tag,
                ended,
            });
        }
        Ok(())
    }
}

impl<Q: QNetwork + Clone> Trainer<Q> {
    /// A greedy policy over a copy of the current online network (for evaluation).
    pub fn greedy_policy(&self) -> GreedyPolicy<Q> {
        self.dqn.greedy_policy()
    }
}
