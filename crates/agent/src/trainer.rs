//! The training loop of every learner ([`Learner`]): steppable in chunks, resumable bit for bit.
//!
//! Why a struct and not a function: the driver draws progress bars, evaluates and checkpoints
//! between chunks ([`Trainer::run_until`]), and a run interrupted and resumed must end with the
//! same bytes as one that never stopped. So the trainer owns every piece of state: learner,
//! replay, each RNG stream, the counters (DQN's ε schedule is a function of the env-step counter)
//! and the in-progress episode.
//!
//! Per environment step, in SB3's order: pick an action (uniformly random before
//! `learning_starts`, then the learner's exploring action), step, store the transition, count
//! the step (DQN hard-syncs its target on its period), and — when more than `learning_starts`
//! steps were taken and the count is a multiple of `train_freq` — do `gradient_steps` updates.
//!
//! Streams: exploration (random actions, ε, exploration noise, SAC's collecting samples) from
//! [`STREAM_EXPLORE`], replay sampling and every update's noise from [`STREAM_REPLAY`],
//! networks from [`STREAM_INIT`]; episode seeds from [`episode_seed`].
//!
//! Threads: each [`Trainer::run_until`] call leads a [`nn::parallel::Crew`]: the update's split
//! phases may be taken up by the pipelined collector's thread (once its round's steps are done)
//! and by [`Trainer::set_update_helpers`] threads. None of them changes a byte.
//!
//! Resume across an episode: a generic environment cannot be snapshotted, so the state keeps the
//! in-progress episode's reset seed and actions; the first [`Trainer::run_until`] after
//! [`Trainer::from_state_bytes`] replays them and checks that the observation matches the saved
//! one (so the environment must be deterministic given its seed and the same condition).
//!
//! State file: safetensors with the learner's networks and optimizer moments
//! ([`Learner::write_state`]), the replay arrays (`replay/…`, oldest first, the action column
//! per [`ActionKind`]) and the current observation (`episode/obs`); counters, RNG positions,
//! the config (TOML) and the episode's actions are the JSON value of the single `pushbench`
//! metadata key.

use crate::conditions::ConditionSchedule;
use crate::error::AgentError;
use crate::learner::{
    Action, ActionKind, ActionSize, Collector, Learner, LearnerConfig, LearnerReplay, LearnerState,
    LoggedActions, LoopSettings, StoredStep,
};
use crate::seeding::{
    RngState, STREAM_EXPLORE, STREAM_INIT, STREAM_REPLAY, derive_seed, episode_seed, stream_rng,
};
use nn::parallel::{Backoff, Crew, SetOnDrop};
use nn::tensors::{TensorReader, TensorWriter};
use rand_chacha::ChaCha8Rng;
use replay::prioritized::PrioritizedMeta;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// A finished training episode, with the info of the step that ended it (`I`: the env's
/// [`gym::Env::Info`]; push-v1's says how the task ended it, success or otherwise).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary<I = ()> {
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
    /// The info of its last step.
    pub last_info: I,
}

/// What [`Trainer::run_until`] reports to its callback as it goes.
#[derive(Debug)]
pub enum TrainEvent<'a, L: Learner + 'a, I = ()> {
    /// An episode ended.
    EpisodeEnd(EpisodeSummary<I>),
    /// A gradient step was done.
    Update {
        /// Its statistics.
        stats: L::Stats,
        /// TD errors `y − Q(s, a)` of its minibatch.
        td_errors: &'a [f32],
        /// Env-step counter at the update.
        env_steps: u64,
        /// The minibatch and what the learner computed from it.
        view: L::View<'a>,
        /// The buffer it was sampled from (for the rows' tags).
        replay: &'a LearnerReplay<L>,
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

#[derive(Debug, Clone)]
struct EpisodeInProgress<S: ActionKind> {
    seed: u64,
    condition: u32,
    obs: Vec<f32>,
    actions: S::Log,
    episode_return: f64,
}

/// Training state and loop of learner `L` (DQN by default).
#[derive(Debug, Clone)]
pub struct Trainer<L: Learner> {
    config: L::Config,
    seed: u64,
    learner: L,
    replay: LearnerReplay<L>,
    explore_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    env_steps: u64,
    episodes: u64,
    episode: Option<EpisodeInProgress<L::Space>>,
    needs_env_replay: bool,
    action: Action<L>,
    /// Pipelined collector: the round that ended at `env_steps` still owes its gradient steps
    /// (they run beside the next round's collection).
    pending_update: bool,
    /// Pipelined collector: what the collector acts with (a copy of the learner's acting part).
    acting: Option<L::Acting>,
    /// Threads that do nothing but take parts of the update's phases (see
    /// [`Trainer::set_update_helpers`]); not part of the state: the bytes do not depend on it.
    update_helpers: usize,
}

#[derive(Debug, Serialize, Deserialize)]
struct EpisodeMeta {
    seed: u64,
    episode_return_bits: u64,
    #[serde(flatten)]
    actions: LoggedActions,
}

/// The state file's metadata: the loop's keys with the learner's and the action space's in
/// their places (the order is part of the bytes).
#[derive(Debug, Serialize, Deserialize)]
struct StateMeta {
    format: String,
    config_toml: String,
    seed: u64,
    obs_dim: usize,
    #[serde(flatten)]
    action_size: ActionSize,
    env_steps: u64,
    episodes: u64,
    gradient_steps: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    adam_step: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    adam_steps: Option<Vec<u64>>,
    explore_rng: RngState,
    replay_rng: RngState,
    replay_head: usize,
    replay_len: usize,
    episode: Option<EpisodeMeta>,
    /// Pipelined collector only: the last round's gradient steps are still to run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pending_update: bool,
    /// Prioritized replay: the sampler's state besides its leaves (tensor
    /// [`replay::prioritized::LEAF_TENSOR`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    prioritized: Option<PrioritizedMeta>,
}

fn env_err<E: std::error::Error + Send + Sync + 'static>(e: E) -> AgentError {
    AgentError::Env(Box::new(e))
}

fn meta_err(e: serde_json::Error) -> AgentError {
    AgentError::Metadata(e.to_string())
}

impl<L: Learner> Trainer<L> {
    /// A fresh run: networks initialised from `seed`, empty replay, step 0.
    /// Refuses (typed, before allocating) an invalid config or a replay that cannot fit in the
    /// available memory.
    pub fn new<C>(config: &C, obs_dim: usize, action_size: usize, seed: u64) -> Result<Self, AgentError>
    where
        C: LearnerConfig<Learner = L>,
        L: Learner<Config = C>,
    {
        config.preflight(obs_dim, action_size)?;
        let learner = L::create(config, obs_dim, action_size, derive_seed(seed, STREAM_INIT))?;
        Ok(Self::with_learner(learner, seed))
    }

    /// [`Trainer::new`] with the sizes taken from `env`.
    pub fn for_env<C, E>(config: &C, env: &E, seed: u64) -> Result<Self, AgentError>
    where
        C: LearnerConfig<Learner = L>,
        L: Learner<Config = C>,
        E: gym::Env,
    {
        Self::new(config, env.obs_dim(), L::Space::size_of(env.action_space())?, seed)
    }

    /// A fresh run around a given learner.
    pub fn with_learner(learner: L, seed: u64) -> Self {
        let config = learner.config().clone();
        let (d, size) = (learner.obs_dim(), learner.action_size());
        Self {
            replay: L::Space::new_replay(config.replay_capacity(), config.obs_layout(d), size),
            explore_rng: stream_rng(seed, STREAM_EXPLORE),
            replay_rng: stream_rng(seed, STREAM_REPLAY),
            env_steps: 0,
            episodes: 0,
            episode: None,
            needs_env_replay: false,
            action: L::Space::zero(size),
            pending_update: false,
            acting: None,
            update_helpers: 0,
            config,
            seed,
            learner,
        }
    }

    /// Rebuilds a trainer from [`Trainer::state_bytes`]; the next [`Trainer::run_until`]
    /// replays the in-progress episode on the environment first.
    pub fn from_state_bytes(bytes: &[u8]) -> Result<Self, AgentError> {
        let r = TensorReader::open(bytes)?;
        let meta: StateMeta = serde_json::from_str(r.metadata()).map_err(meta_err)?;
        if meta.format != L::STATE_FORMAT {
            return Err(AgentError::Metadata(format!(
                "format `{}`, expected `{}`",
                meta.format,
                L::STATE_FORMAT
            )));
        }
        let config = L::Config::from_toml(&meta.config_toml)?;
        let (d, size) = (meta.obs_dim, L::Space::size_from_meta(meta.action_size)?);
        // The run's initialisation seed (its draws are overwritten by the saved tensors, but
        // the noise of noisy nets derives from it).
        let mut learner = L::create(&config, d, size, derive_seed(meta.seed, STREAM_INIT))?;
        let replay = L::Space::read_replay(
            &r,
            config.replay_capacity(),
            config.obs_layout(d),
            size,
            meta.replay_head,
            meta.replay_len,
        )?;
        let state = LearnerState {
            gradient_steps: meta.gradient_steps,
            adam_step: meta.adam_step,
            adam_steps: meta.adam_steps,
            prioritized: meta.prioritized,
        };
        learner.read_state(&r, state, &replay)?;
        let episode = match meta.episode {
            None => None,
            Some(e) => Some(EpisodeInProgress {
                seed: e.seed,
                // Re-derived from the schedule when the episode is replayed on resume.
                condition: 0,
                obs: r.f32("episode/obs", &[d])?,
                actions: L::Space::read_log(&r, e.actions, size)?,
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
            action: L::Space::zero(size),
            pending_update: meta.pending_update,
            acting: None,
            update_helpers: 0,
            config,
            learner,
        })
    }

    /// [`Trainer::from_state_bytes`] from a file.
    pub fn load_state(path: impl AsRef<std::path::Path>) -> Result<Self, AgentError> {
        Self::from_state_bytes(&read_file(path)?)
    }

    /// Starts `n` threads (for each [`Trainer::run_until`] call) that only take parts of the
    /// update's products and elementwise passes ([`nn::parallel`]); 0 (the default): none.
    /// The pipelined collector's thread helps anyway once its round's steps are done, so this is
    /// for the sequential collector on an otherwise idle core (a helper spins between updates).
    /// The trained bytes are the same for any `n` (tested).
    pub fn set_update_helpers(&mut self, n: usize) {
        self.update_helpers = n;
    }

    /// The learner.
    pub fn learner(&self) -> &L {
        &self.learner
    }

    /// The learner, mutable (tests and audits).
    pub fn learner_mut(&mut self) -> &mut L {
        &mut self.learner
    }

    /// The replay buffer.
    pub fn replay(&self) -> &LearnerReplay<L> {
        &self.replay
    }

    /// The config.
    pub fn config(&self) -> &L::Config {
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
            gradient_steps: self.learner.gradient_steps(),
            finished: self.env_steps >= self.config.settings().total_timesteps,
        }
    }

    /// Steps taken so far in the unfinished training episode (0 between episodes).
    pub fn episode_steps(&self) -> usize {
        let size = self.learner.action_size();
        self.episode.as_ref().map_or(0, |e| L::Space::log_steps(&e.actions, size))
    }

    /// The networks as a checkpoint ([`Learner::checkpoint_bytes`]).
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        self.learner.checkpoint_bytes()
    }

    fn check_env<E: gym::Env>(&self, env: &E) -> Result<(), AgentError> {
        let (d, size) = (self.learner.obs_dim(), self.learner.action_size());
        if env.obs_dim() != d {
            return Err(AgentError::shape("env obs_dim", d, env.obs_dim()));
        }
        let (want, got) = (self.config.obs_layout(d), env.obs_layout());
        if want != got {
            return Err(AgentError::ObservationLayout { learner: want.to_string(), env: got.to_string() });
        }
        let env_size = L::Space::size_of(env.action_space())?;
        if env_size != size {
            return Err(AgentError::shape(format!("env {}", L::Space::SIZE_NAME), size, env_size));
        }
        Ok(())
    }

    /// Brings `env` to the saved in-progress episode's state by replaying its actions under the
    /// condition the schedule gives that episode.
    fn replay_episode<E: gym::Env>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
    ) -> Result<(), AgentError> {
        let size = self.learner.action_size();
        let Some(ep) = &mut self.episode else {
            return Ok(());
        };
        let (condition, tag) = conditions.episode_condition(self.episodes)?;
        ep.condition = tag;
        let mut obs = env.reset(ep.seed, &condition).map_err(env_err)?;
        let steps = L::Space::log_steps(&ep.actions, size);
        for k in 0..steps {
            let step = env.step(L::Space::log_action(&ep.actions, k, size)).map_err(env_err)?;
            if step.done() {
                return Err(AgentError::EnvReplayMismatch { step: k + 1 });
            }
            obs = step.obs;
        }
        if obs.len() != ep.obs.len() || obs.iter().zip(&ep.obs).any(|(a, b)| a.to_bits() != b.to_bits()) {
            return Err(AgentError::EnvReplayMismatch { step: steps });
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
        E: gym::Env + Send,
        E::Condition: Clone + Sync,
        F: FnMut(TrainEvent<'_, L, E::Info>),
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
        E: gym::Env + Send,
        F: FnMut(TrainEvent<'_, L, E::Info>),
    {
        self.check_env(env)?;
        if self.needs_env_replay {
            self.replay_episode(env, conditions)?;
        }
        let settings = self.config.settings();
        // This thread leads the update's split phases; helpers (dedicated ones, and the
        // pipelined collector between its rounds' steps) may take parts of them.
        let crew = Crew::new();
        std::thread::scope(|scope| {
            let _release = crew.release_on_drop();
            for _ in 0..self.update_helpers {
                scope.spawn(|| crew.help());
            }
            crew.lead(|| match settings.collector {
                Collector::Sequential => {
                    self.run_sequential(env, conditions, &settings, step_limit, on_event)
                }
                Collector::Pipelined => {
                    self.run_pipelined(env, conditions, &settings, step_limit, on_event, &crew)
                }
            })
        })
    }

    /// The sequential loop: per step act, step, store, count, and train on multiples of
    /// `train_freq`.
    fn run_sequential<E, F>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        settings: &LoopSettings,
        step_limit: u64,
        mut on_event: F,
    ) -> Result<Progress, AgentError>
    where
        E: gym::Env,
        F: FnMut(TrainEvent<'_, L, E::Info>),
    {
        let limit = step_limit.min(settings.total_timesteps);
        let (obs_dim, size) = (self.learner.obs_dim(), self.learner.action_size());
        while self.env_steps < limit {
            let mut ep = match self.episode.take() {
                Some(ep) => ep,
                None => EpisodeInProgress::start(env, conditions, self.seed, self.episodes, obs_dim)?,
            };
            if self.env_steps < settings.learning_starts {
                L::Space::random(&mut self.explore_rng, size, &mut self.action);
            } else {
                self.learner.explore(self.env_steps, &mut self.explore_rng, &ep.obs, &mut self.action)?;
            }
            L::Space::check(&self.action, size)?;
            let step = step_checked(env, L::Space::as_action(&self.action), obs_dim)?;
            let tag = [self.episodes as u32, L::Space::log_steps(&ep.actions, size) as u32, ep.condition];
            let stored = StoredStep {
                obs: &ep.obs,
                action: &self.action,
                reward: step.reward,
                next_obs: &step.obs,
                terminated: step.terminated,
                truncated: step.truncated,
                tag,
            };
            L::Space::push(&mut self.replay, stored)?;
            self.env_steps += 1;
            self.learner.after_env_step(self.env_steps);
            ep.episode_return += step.reward;
            L::Space::log_push(&mut ep.actions, &self.action);
            if step.done() {
                on_event(TrainEvent::EpisodeEnd(EpisodeSummary {
                    index: self.episodes,
                    seed: ep.seed,
                    episode_return: ep.episode_return,
                    length: L::Space::log_steps(&ep.actions, size) as u64,
                    terminated: step.terminated,
                    env_steps: self.env_steps,
                    condition: ep.condition,
                    last_info: step.info.clone(),
                }));
                self.episodes += 1;
            } else {
                ep.obs = step.obs;
                self.episode = Some(ep);
            }
            if round_trains(settings, self.env_steps, &self.learner, &self.replay) {
                Self::train_round(
                    &mut self.learner,
                    &self.replay,
                    &mut self.replay_rng,
                    settings.gradient_steps,
                    self.env_steps,
                    &mut on_event,
                    || {},
                );
            }
        }
        Ok(self.progress())
    }

    /// The round's `gradient_steps` updates, each reported to `on_event`; `after_forward` is
    /// called once the first update's forward passes are done.
    fn train_round<I, F: FnMut(TrainEvent<'_, L, I>)>(
        learner: &mut L,
        replay: &LearnerReplay<L>,
        replay_rng: &mut ChaCha8Rng,
        gradient_steps: u64,
        env_steps: u64,
        on_event: &mut F,
        after_forward: impl FnOnce(),
    ) {
        let mut after_forward = Some(after_forward);
        for _ in 0..gradient_steps {
            let stats = learner.update(replay, replay_rng, || after_forward.take().map_or((), |f| f()));
            on_event(TrainEvent::Update {
                stats,
                td_errors: learner.last_td_errors(),
                env_steps,
                view: learner.last_view(),
                replay,
            });
        }
    }

    /// The pipelined loop ([`Collector::Pipelined`]): round by round (up to the next multiple of
    /// `train_freq`), a collector thread (one for the whole call) collects the round's steps with
    /// a copy of the acting part taken at the round's start, while this thread runs the
    /// previous round's updates (reporting them); then the collected transitions enter replay in
    /// order, the learner counts them, and the episode ends are reported. The collector first
    /// helps with the update's forward passes (DQN: the online pass over `s` and the target's
    /// over `s'` run side by side, one per core), then collects its steps while this thread runs
    /// the rest of the update, then helps with what is left (`crew`, led by this thread). Every
    /// value depends only on the config, the seed and the environment, never on which thread
    /// finished first or ran which part.
    fn run_pipelined<E, F>(
        &mut self,
        env: &mut E,
        conditions: &(dyn ConditionSchedule<E::Condition> + Sync),
        settings: &LoopSettings,
        step_limit: u64,
        mut on_event: F,
        crew: &Crew,
    ) -> Result<Progress, AgentError>
    where
        E: gym::Env + Send,
        F: FnMut(TrainEvent<'_, L, E::Info>),
    {
        let limit = step_limit.min(settings.total_timesteps);
        let (train_freq, gradient_steps) = (settings.train_freq, settings.gradient_steps);
        let acting = Mutex::new(match self.acting.take() {
            Some(a) => a,
            None => self.learner.acting(),
        });
        let handoff = Handoff::default();
        let mut collector = Collection::<L, E::Info> {
            settings: *settings,
            seed: self.seed,
            explore_rng: &mut self.explore_rng,
            acting: &acting,
            action: &mut self.action,
            episode: &mut self.episode,
            episodes: self.episodes,
            env_steps: self.env_steps,
            obs_dim: self.learner.obs_dim(),
            size: self.learner.action_size(),
            steps: Vec::new(),
        };
        let (learner, replay, replay_rng) = (&mut self.learner, &mut self.replay, &mut self.replay_rng);
        let (env_steps, episodes, pending_update) =
            (&mut self.env_steps, &mut self.episodes, &mut self.pending_update);
        let result = std::thread::scope(|scope| -> Result<(), AgentError> {
            // Ends the collector however this thread leaves the scope (error or panic too).
            let _quit = SetOnDrop(&handoff.quit);
            let worker = scope.spawn(|| collector.serve(env, conditions, &handoff, crew));
            let mut round = 0;
            while *env_steps < limit {
                round += 1;
                let round_end = ((*env_steps / train_freq + 1) * train_freq).min(limit);
                learner.sync_acting(&mut acting.lock().expect("collector alive"));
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
                        learner,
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
                    let stored = StoredStep {
                        obs: &c.obs,
                        action: &c.action,
                        reward: c.reward,
                        next_obs: &c.next_obs,
                        terminated: c.terminated,
                        truncated: c.truncated,
                        tag: c.tag,
                    };
                    L::Space::push(replay, stored)?;
                    *env_steps += 1;
                    learner.after_env_step(*env_steps);
                    if let Some(end) = c.ended {
                        on_event(TrainEvent::EpisodeEnd(end));
                        *episodes += 1;
                    }
                }
                *pending_update = round_trains(settings, *env_steps, learner, replay);
            }
            Ok(())
        });
        self.acting = acting.into_inner().ok();
        result?;
        if self.pending_update && self.env_steps >= settings.total_timesteps {
            // The last round has no next round to overlap with.
            self.pending_update = false;
            Self::train_round(
                &mut self.learner,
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
        let (d, size) = (self.learner.obs_dim(), self.learner.action_size());
        let mut w = TensorWriter::default();
        let learner = self.learner.write_state(&self.replay, &mut w);
        let (replay_head, replay_len) = L::Space::write_replay(&self.replay, &mut w);
        let episode = self.episode.as_ref().map(|e| {
            w.f32("episode/obs", vec![d], &e.obs);
            EpisodeMeta {
                seed: e.seed,
                episode_return_bits: e.episode_return.to_bits(),
                actions: L::Space::write_log(&e.actions, size, &mut w),
            }
        });
        let meta = StateMeta {
            format: L::STATE_FORMAT.to_string(),
            config_toml: self.config.to_toml()?,
            seed: self.seed,
            obs_dim: d,
            action_size: L::Space::size_meta(size),
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps: learner.gradient_steps,
            adam_step: learner.adam_step,
            adam_steps: learner.adam_steps,
            explore_rng: RngState::capture(&self.explore_rng),
            replay_rng: RngState::capture(&self.replay_rng),
            replay_head,
            replay_len,
            episode,
            pending_update: self.pending_update,
            prioritized: learner.prioritized,
        };
        Ok(w.finish(serde_json::to_string(&meta).map_err(meta_err)?)?)
    }

    /// [`Trainer::state_bytes`] into a file.
    pub fn save_state(&self, path: impl AsRef<std::path::Path>) -> Result<(), AgentError> {
        write_file(path, &self.state_bytes()?)
    }
}

/// Writes `bytes` to `path` with `rundir::write_atomic` (a temporary file beside it, synced,
/// renamed into place): a save cut short leaves the previous file, never half of a new one.
pub fn write_file(path: impl AsRef<std::path::Path>, bytes: &[u8]) -> Result<(), AgentError> {
    Ok(rundir::write_atomic(path.as_ref(), bytes)?)
}

/// Reads `path`, with the path in the error.
pub fn read_file(path: impl AsRef<std::path::Path>) -> Result<Vec<u8>, AgentError> {
    let path = path.as_ref();
    std::fs::read(path).map_err(|source| AgentError::Io { path: path.display().to_string(), source })
}

impl<S: ActionKind> EpisodeInProgress<S> {
    /// Resets `env` for training episode `index` of run `run_seed`, under the condition the
    /// schedule gives it (one home for both collectors).
    fn start<E: gym::Env>(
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
        Ok(Self { seed, condition: tag, obs, actions: S::Log::default(), episode_return: 0.0 })
    }
}

/// `true` when the round that ended at `env_steps` trains (`learning_starts` passed, a multiple
/// of `train_freq`, enough transitions): one home for both collectors.
fn round_trains<L: Learner>(
    settings: &LoopSettings,
    env_steps: u64,
    learner: &L,
    replay: &LearnerReplay<L>,
) -> bool {
    env_steps > settings.learning_starts
        && env_steps.is_multiple_of(settings.train_freq)
        && learner.can_update(replay)
}

/// `env.step(action)`, its observation's length checked.
fn step_checked<E: gym::Env>(
    env: &mut E,
    action: gym::ActionRef<'_>,
    obs_dim: usize,
) -> Result<gym::Step<E::Info>, AgentError> {
    let step = env.step(action).map_err(env_err)?;
    if step.obs.len() != obs_dim {
        return Err(AgentError::shape("step observation", obs_dim, step.obs.len()));
    }
    Ok(step)
}

/// One collected transition of the pipelined loop, waiting for the round's updates to finish.
struct Collected<S: ActionKind, I> {
    obs: Vec<f32>,
    action: S::Owned,
    reward: f64,
    next_obs: Vec<f32>,
    terminated: bool,
    truncated: bool,
    tag: replay::replay::Tag,
    ended: Option<EpisodeSummary<I>>,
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
type RoundResult<S, I> = std::thread::Result<Result<Vec<Collected<S, I>>, AgentError>>;

/// Between the pipelined loop and its collector thread. Rounds are numbered from 1; each
/// counter holds the last round that reached that point, so waits are on atomics (spinning,
/// then yielding: a round is short) and the mutexes are never contended.
struct Handoff<S: ActionKind, I> {
    order: Mutex<Option<RoundOrder>>,
    result: Mutex<Option<RoundResult<S, I>>>,
    /// Rounds ordered by the loop.
    posted: AtomicU64,
    /// Rounds whose result the collector has stored.
    returned: AtomicU64,
    /// Rounds whose first update has finished its forward passes.
    forward_done: AtomicU64,
    /// The loop is done (or failed): the collector returns.
    quit: AtomicBool,
}

impl<S: ActionKind, I> Default for Handoff<S, I> {
    fn default() -> Self {
        Self {
            order: Mutex::default(),
            result: Mutex::default(),
            posted: AtomicU64::default(),
            returned: AtomicU64::default(),
            forward_done: AtomicU64::default(),
            quit: AtomicBool::default(),
        }
    }
}

/// What the pipelined loop's collector thread owns for the loop's duration.
struct Collection<'a, L: Learner, I> {
    settings: LoopSettings,
    seed: u64,
    explore_rng: &'a mut ChaCha8Rng,
    /// What it acts with; the loop syncs it with the learner between rounds.
    acting: &'a Mutex<L::Acting>,
    action: &'a mut Action<L>,
    episode: &'a mut Option<EpisodeInProgress<L::Space>>,
    /// Episodes finished before this round.
    episodes: u64,
    /// Env steps taken before this round.
    env_steps: u64,
    obs_dim: usize,
    size: usize,
    steps: Vec<Collected<L::Space, I>>,
}

impl<L: Learner, I: Clone> Collection<'_, L, I> {
    /// The collector thread: for each round the loop posts, collect it, hand its result back,
    /// then help with the loop's split phases until it posts the next; return when it quits.
    fn serve<E: gym::Env<Info = I>>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        handoff: &Handoff<L::Space, I>,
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
                // The update's forward passes first (DQN: one network per core, see
                // `Mlp::forward_cached_pair`), then this round's steps while the learner runs
                // the rest; it helps with what is left once they are done.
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
            // Until the next round is posted: the rest of this round's updates, and the sync of
            // `acting` that precedes the next post.
            crew.help_until(|| {
                handoff.posted.load(Ordering::Acquire) > round || handoff.quit.load(Ordering::Acquire)
            });
        }
    }

    /// Steps `env` until `round_end` steps were taken in total, as the sequential loop would,
    /// acting with `acting`.
    fn run<E: gym::Env<Info = I>>(
        &mut self,
        env: &mut E,
        conditions: &dyn ConditionSchedule<E::Condition>,
        round_end: u64,
    ) -> Result<(), AgentError> {
        let mut steps = self.env_steps;
        let mut episodes = self.episodes;
        let size = self.size;
        while steps < round_end {
            let mut ep = match self.episode.take() {
                Some(ep) => ep,
                None => EpisodeInProgress::start(env, conditions, self.seed, episodes, self.obs_dim)?,
            };
            if steps < self.settings.learning_starts {
                L::Space::random(self.explore_rng, size, self.action);
            } else {
                let mut acting = self.acting.lock().expect("the loop does not panic holding it");
                L::explore_acting(&mut acting, steps, self.explore_rng, &ep.obs, self.action)?;
            }
            L::Space::check(self.action, size)?;
            let step = step_checked(env, L::Space::as_action(self.action), self.obs_dim)?;
            steps += 1;
            let tag = [episodes as u32, L::Space::log_steps(&ep.actions, size) as u32, ep.condition];
            ep.episode_return += step.reward;
            L::Space::log_push(&mut ep.actions, self.action);
            let ended = step.done().then_some(EpisodeSummary {
                index: episodes,
                seed: ep.seed,
                episode_return: ep.episode_return,
                length: L::Space::log_steps(&ep.actions, size) as u64,
                terminated: step.terminated,
                env_steps: steps,
                condition: ep.condition,
                last_info: step.info.clone(),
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
                action: self.action.clone(),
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
