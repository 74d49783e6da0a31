//! The seam between the one training loop ([`crate::trainer::Trainer`]) and a learner.
//!
//! Why a trait: DQN and the actor-critics train the same way — rounds of environment steps,
//! updates on multiples of `train_freq`, the sequential or pipelined collector, training
//! conditions, the memory preflight, byte-exact save and resume — and differ only in how they
//! act, how they update and which tensors their state holds. [`Learner`] is that difference.
//! [`ActionKind`] is the part that depends only on the kind of [`gym::ActionSpace`] (an index
//! of a discrete space, a vector of a box): uniform random actions, the replay buffer's action
//! column, the in-progress episode's actions in the state file. The loop steps any
//! [`gym::Env`] whose space is of its learner's kind.
//!
//! Invariants an implementation keeps: exploration draws only from the generator the loop
//! passes to [`Learner::explore`], an update's randomness only from the replay generator, so a
//! run's bytes stay a function of config and seed; an [`Learner::Acting`] synced from the
//! learner acts exactly as the learner would.

use crate::error::AgentError;
use gym::{ActionRef, ImageShape, ObsLayout};
use nn::tensors::{TensorReader, TensorWriter};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use replay::continuous::{ContinuousReplay, check_action};
use replay::frames::FrameSnapshot;
use replay::prioritized::PrioritizedMeta;
use replay::replay::{ReplayBuffer, ReplaySnapshot, TAG_LEN, Tag};
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// How the training loop schedules collection against learning (the `collector` key).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Collector {
    /// One thread: each round's `train_freq` environment steps, then its gradient steps, each
    /// round acting with the parameters of every update before it.
    #[default]
    Sequential,
    /// Two threads: round r's gradient steps run while round r + 1's environment steps are
    /// collected, acting with the parameters from before round r's updates (one round of policy
    /// lag); the new transitions enter replay after both finish, so round r's updates sample
    /// exactly what the sequential loop's would. Same config and seed → same bytes, whatever
    /// the thread timing.
    Pipelined,
}

impl Collector {
    /// `true` for the default.
    pub fn is_sequential(&self) -> bool {
        *self == Collector::Sequential
    }
}

/// `MemAvailable` of `/proc/meminfo` in bytes (Linux); `None` where it cannot be read.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// What the loop reads of a config.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopSettings {
    /// Environment steps of the run.
    pub total_timesteps: u64,
    /// Uniformly random actions and no updates before this many steps.
    pub learning_starts: u64,
    /// A round ends on every multiple of this many steps.
    pub train_freq: u64,
    /// Gradient steps per training round.
    pub gradient_steps: u64,
    /// Sequential or pipelined collection.
    pub collector: Collector,
}

/// The keys every learner's config spells out for the loop and its update, read once for
/// their checks and for the loop's settings (each config keeps its own defaults and TOML
/// layout, so its files keep their bytes).
#[derive(Debug, Clone, Copy)]
pub struct CommonKeys<'a> {
    /// `total_timesteps`.
    pub total_timesteps: u64,
    /// `gamma`.
    pub gamma: f64,
    /// `adam_eps`.
    pub adam_eps: f64,
    /// `batch_size`.
    pub batch_size: usize,
    /// `learning_starts`.
    pub learning_starts: u64,
    /// `train_freq`.
    pub train_freq: u64,
    /// `gradient_steps`.
    pub gradient_steps: u64,
    /// `n_step`.
    pub n_step: u32,
    /// `max_grad_norm`.
    pub max_grad_norm: f64,
    /// `obs_scale`.
    pub obs_scale: &'a [f32],
    /// `collector`.
    pub collector: Collector,
    /// `[[training_conditions]]`.
    pub training_conditions: Option<&'a [crate::conditions::TrainingCondition]>,
}

/// The defaults the learners' configs share: 300k environment steps, Adam ε 1e-8 (torch's),
/// batches of 256, two hidden layers of 256.
pub fn default_total_timesteps() -> u64 {
    300_000
}
/// See [`default_total_timesteps`].
pub fn default_adam_eps() -> f64 {
    1e-8
}
/// See [`default_total_timesteps`].
pub fn default_batch_size() -> usize {
    256
}
/// See [`default_total_timesteps`].
pub fn default_hidden() -> Vec<usize> {
    vec![256, 256]
}

/// A config's [`CommonKeys`], read from the fields of the same names (the one list of them);
/// `gradient_steps` is given, as the configs store it in different widths.
#[macro_export]
#[doc(hidden)]
macro_rules! common_keys {
    ($config:expr, $gradient_steps:expr) => {
        $crate::learner::CommonKeys {
            total_timesteps: $config.total_timesteps,
            gamma: $config.gamma,
            adam_eps: $config.adam_eps,
            batch_size: $config.batch_size,
            learning_starts: $config.learning_starts,
            train_freq: $config.train_freq,
            gradient_steps: $gradient_steps,
            n_step: $config.n_step,
            max_grad_norm: $config.max_grad_norm,
            obs_scale: &$config.obs_scale,
            collector: $config.collector,
            training_conditions: $config.training_conditions.as_deref(),
        }
    };
}

impl CommonKeys<'_> {
    /// Refuses a value out of its range, naming the key as spelled in TOML.
    pub fn validate(&self) -> Result<(), AgentError> {
        let require = crate::error::require;
        require(self.total_timesteps > 0, "total_timesteps", "must be > 0")?;
        require((0.0..=1.0).contains(&self.gamma), "gamma", "must be in [0, 1]")?;
        require(self.adam_eps.is_finite() && self.adam_eps > 0.0, "adam_eps", "must be finite and > 0")?;
        require(self.batch_size > 0, "batch_size", "must be > 0")?;
        require(
            self.obs_scale.iter().all(|s| s.is_finite() && *s > 0.0),
            "obs_scale",
            "every multiplier must be finite and > 0",
        )?;
        require(
            self.max_grad_norm > 0.0 && !self.max_grad_norm.is_nan(),
            "max_grad_norm",
            "must be > 0 (inf disables clipping)",
        )?;
        require(self.train_freq > 0, "train_freq", "must be > 0")?;
        require(self.gradient_steps > 0, "gradient_steps", "must be > 0")?;
        require(self.n_step > 0, "n_step", "must be >= 1")?;
        if let Some(c) = self.training_conditions {
            crate::conditions::validate(c)?;
        }
        Ok(())
    }

    /// What the loop reads of them.
    pub fn settings(&self) -> LoopSettings {
        LoopSettings {
            total_timesteps: self.total_timesteps,
            learning_starts: self.learning_starts,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            collector: self.collector,
        }
    }
}

/// A learner's config, as the loop and the state file need it.
pub trait LearnerConfig: Clone + Debug + Send + Sync + Sized {
    /// The learner it configures (so `Trainer::new(&config, …)` needs no type annotation).
    type Learner: Learner<Config = Self>;
    /// The loop's settings.
    fn settings(&self) -> LoopSettings;
    /// Transitions the replay buffer holds.
    fn replay_capacity(&self) -> usize;
    /// Refuses, before anything is allocated, a config that is invalid or whose replay cannot
    /// fit in the available memory.
    fn preflight(&self, obs_dim: usize, action_size: usize) -> Result<(), AgentError>;
    /// The whole config as TOML (state files and checkpoints keep it).
    fn to_toml(&self) -> Result<String, AgentError>;
    /// Parses what [`LearnerConfig::to_toml`] wrote.
    fn from_toml(text: &str) -> Result<Self, AgentError>;
    /// The image its observations end with (`observation = "pixels"`); `None`: a vector.
    fn image(&self) -> Option<ImageShape> {
        None
    }
    /// What an observation row of `obs_dim` values holds under this config.
    fn obs_layout(&self, obs_dim: usize) -> ObsLayout {
        match self.image() {
            None => ObsLayout::flat(obs_dim),
            Some(image) => {
                ObsLayout { vector: obs_dim.saturating_sub(image.stacked_len()), image: Some(image) }
            }
        }
    }
}

/// The replay buffer of a learner.
pub type LearnerReplay<L> = <<L as Learner>::Space as ActionKind>::Replay;
/// One owned action of a learner.
pub type Action<L> = <<L as Learner>::Space as ActionKind>::Owned;

/// A learner the loop trains (see the module docs). DQN: [`crate::Dqn`]; DDPG, TD3 and SAC:
/// [`crate::ActorCritic`].
pub trait Learner: Clone + Debug + Send + Sized {
    /// Its actions.
    type Space: ActionKind;
    /// Its config.
    type Config: LearnerConfig;
    /// What the pipelined collector acts with: a copy of the acting part, synced each round.
    type Acting: Clone + Debug + Send;
    /// What one update measured.
    type Stats: Copy + Debug;
    /// The last update's minibatch and what was computed from it (audit records).
    type View<'a>: Debug
    where
        Self: 'a;
    /// Format tag of its trainer-state files.
    const STATE_FORMAT: &'static str;

    /// Fresh networks drawn from `init_seed`.
    fn create(
        config: &Self::Config,
        obs_dim: usize,
        action_size: usize,
        init_seed: u64,
    ) -> Result<Self, AgentError>;
    /// The config it was built with.
    fn config(&self) -> &Self::Config;
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Number of actions, or the action vector's length.
    fn action_size(&self) -> usize;

    /// The collecting action for `obs` after `env_steps` steps (the loop draws uniform actions
    /// itself before `learning_starts`).
    fn explore(
        &mut self,
        env_steps: u64,
        rng: &mut ChaCha8Rng,
        obs: &[f32],
        out: &mut Action<Self>,
    ) -> Result<(), AgentError>;
    /// A copy of the acting part for the pipelined collector.
    fn acting(&self) -> Self::Acting;
    /// Brings `acting` to the learner's current parameters.
    fn sync_acting(&self, acting: &mut Self::Acting);
    /// [`Learner::explore`] with a synced copy.
    fn explore_acting(
        acting: &mut Self::Acting,
        env_steps: u64,
        rng: &mut ChaCha8Rng,
        obs: &[f32],
        out: &mut Action<Self>,
    ) -> Result<(), AgentError>;

    /// Called after each stored environment step with the step count (DQN's hard target sync).
    fn after_env_step(&mut self, _env_steps: u64) {}
    /// True when `replay` can provide a minibatch.
    fn can_update(&self, replay: &LearnerReplay<Self>) -> bool;
    /// One gradient step; `after_forward` is called once, when a helper may stop helping with
    /// the forward passes (the pipelined collector then steps the environment).
    fn update<F: FnOnce()>(
        &mut self,
        replay: &LearnerReplay<Self>,
        rng: &mut ChaCha8Rng,
        after_forward: F,
    ) -> Self::Stats;
    /// TD errors `y − Q(s, a)` of the last update's minibatch.
    fn last_td_errors(&self) -> &[f32];
    /// The last update's minibatch and values.
    fn last_view(&self) -> Self::View<'_>;
    /// Gradient steps taken.
    fn gradient_steps(&self) -> u64;

    /// The networks as a checkpoint (same weights, same bytes).
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError>;
    /// Writes its networks and optimizer state (and anything beside `replay` it keeps) into
    /// a trainer-state file; returns its part of the metadata.
    fn write_state(&self, replay: &LearnerReplay<Self>, w: &mut TensorWriter) -> LearnerState;
    /// Reads what [`Learner::write_state`] wrote into a freshly created learner.
    fn read_state(
        &mut self,
        r: &TensorReader<'_>,
        state: LearnerState,
        replay: &LearnerReplay<Self>,
    ) -> Result<(), AgentError>;
}

/// A learner's part of a trainer-state file's metadata (the loop places each key).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LearnerState {
    /// Gradient steps taken.
    pub gradient_steps: u64,
    /// One optimizer's step count (DQN's `adam_step`).
    pub adam_step: Option<u64>,
    /// Several optimizers' step counts (the actor-critics' `adam_steps`).
    pub adam_steps: Option<Vec<u64>>,
    /// Prioritized replay's sampler state.
    pub prioritized: Option<PrioritizedMeta>,
}

/// The action count or length in a state file, under the key each kind has always used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSize {
    /// Discrete actions.
    NActions(usize),
    /// A box of actions.
    ActionDim(usize),
}

/// The in-progress episode's actions in a state file's metadata.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoggedActions {
    /// The action indices themselves.
    Actions(Vec<u32>),
    /// Their count (the vectors are the `episode/actions` tensor).
    Steps(usize),
}

/// One environment step as the replay stores it: `obs --action--> next_obs`, tagged with its
/// provenance (training episode, step in it, training condition).
#[derive(Debug, Clone, Copy)]
pub struct StoredStep<'a, A> {
    /// The observation acted on.
    pub obs: &'a [f32],
    /// The action taken.
    pub action: &'a A,
    /// Its reward.
    pub reward: f64,
    /// The observation after it.
    pub next_obs: &'a [f32],
    /// The MDP ended.
    pub terminated: bool,
    /// A time limit cut the episode.
    pub truncated: bool,
    /// Its provenance.
    pub tag: Tag,
}

/// What depends only on the action type (see the module docs). `size` is the number of
/// actions or the vector's length.
pub trait ActionKind: 'static {
    /// One action, owned.
    type Owned: Clone + Debug + Send;
    /// The replay buffer with this action column.
    type Replay: Clone + Debug + Send + Sync;
    /// The in-progress episode's actions.
    type Log: Clone + Debug + Default + Send;
    /// What the size is called in errors (`n_actions`, `action_dim`).
    const SIZE_NAME: &'static str;

    /// The size of `space` (its `n` or `dim`), or an error when it is the other kind.
    fn size_of(space: gym::ActionSpace) -> Result<usize, AgentError>;

    /// A zero action.
    fn zero(size: usize) -> Self::Owned;
    /// The action as [`gym::Env::step`] takes it.
    fn as_action(a: &Self::Owned) -> ActionRef<'_>;
    /// A uniformly random action into `out`.
    fn random(rng: &mut ChaCha8Rng, size: usize, out: &mut Self::Owned);
    /// Refuses an action the environment must not be given.
    fn check(a: &Self::Owned, size: usize) -> Result<(), AgentError>;

    /// Appends `a` to an episode's actions.
    fn log_push(log: &mut Self::Log, a: &Self::Owned);
    /// Steps in an episode's actions.
    fn log_steps(log: &Self::Log, size: usize) -> usize;
    /// Action `i` of an episode.
    fn log_action(log: &Self::Log, i: usize, size: usize) -> ActionRef<'_>;
    /// Writes an episode's actions (tensors into `w`, the rest returned for the metadata).
    fn write_log(log: &Self::Log, size: usize, w: &mut TensorWriter) -> LoggedActions;
    /// Reads what [`ActionKind::write_log`] wrote.
    fn read_log(r: &TensorReader<'_>, logged: LoggedActions, size: usize) -> Result<Self::Log, AgentError>;
    /// `size` as the metadata records it.
    fn size_meta(size: usize) -> ActionSize;
    /// The size the metadata records (an error if it is the other kind's).
    fn size_from_meta(meta: ActionSize) -> Result<usize, AgentError>;

    /// An empty buffer for observations of `layout`.
    fn new_replay(capacity: usize, layout: ObsLayout, size: usize) -> Self::Replay;
    /// Stores one transition, tagged.
    fn push(replay: &mut Self::Replay, step: StoredStep<'_, Self::Owned>) -> Result<(), AgentError>;
    /// Writes the buffer (oldest first); returns `(head, len)`.
    fn write_replay(replay: &Self::Replay, w: &mut TensorWriter) -> (usize, usize);
    /// Reads what [`ActionKind::write_replay`] wrote, at the same buffer indices.
    fn read_replay(
        r: &TensorReader<'_>,
        capacity: usize,
        layout: ObsLayout,
        size: usize,
        head: usize,
        len: usize,
    ) -> Result<Self::Replay, AgentError>;
}

/// The shared buffer's tensors but the action column (one home for both spaces).
fn write_snapshot(w: &mut TensorWriter, snap: &ReplaySnapshot, d: usize) {
    let len = snap.rewards.len();
    w.f32("replay/obs", vec![len, d], &snap.obs);
    w.f32("replay/rewards", vec![len], &snap.rewards);
    w.u8("replay/terminated", vec![len], &snap.terminated);
    w.u8("replay/truncated", vec![len], &snap.truncated);
    w.f32("replay/final_obs", vec![snap.final_obs.len() / d.max(1), d], &snap.final_obs);
    w.f32("replay/tail_next_obs", vec![d], &snap.tail_next_obs);
    w.u32("replay/tags", vec![snap.tags.len()], &snap.tags);
    if let Some(frames) = &snap.frames {
        w.u8("replay/frames", vec![frames.frames.len()], &frames.frames);
        w.u8("replay/frame_starts", vec![frames.starts.len()], &frames.starts);
        w.u8("replay/final_frames", vec![frames.finals.len()], &frames.finals);
        w.u8("replay/tail_frame", vec![frames.tail.len()], &frames.tail);
    }
}

/// Reads what [`write_snapshot`] wrote, with `actions` for the action column; `layout` says
/// whether frames are stored (their lengths are checked when the buffer is rebuilt).
fn read_snapshot(
    r: &TensorReader<'_>,
    layout: ObsLayout,
    len: usize,
    actions: Vec<u32>,
) -> Result<ReplaySnapshot, AgentError> {
    let d = if layout.image.is_some() { layout.vector } else { layout.len() };
    let frames = match layout.image {
        None => None,
        Some(_) => {
            let bytes = |name: &str| r.u8_any(name);
            Some(FrameSnapshot {
                frames: bytes("replay/frames")?,
                starts: bytes("replay/frame_starts")?,
                finals: bytes("replay/final_frames")?,
                tail: bytes("replay/tail_frame")?,
            })
        }
    };
    Ok(ReplaySnapshot {
        frames,
        obs: r.f32("replay/obs", &[len, d])?,
        actions,
        rewards: r.f32("replay/rewards", &[len])?,
        terminated: r.u8("replay/terminated", len)?,
        truncated: r.u8("replay/truncated", len)?,
        final_obs: r.f32_rows("replay/final_obs", d)?,
        tail_next_obs: r.f32("replay/tail_next_obs", &[d])?,
        // State files from before training conditions hold (episode, step) pairs.
        tags: r.u32("replay/tags", TAG_LEN * len).or_else(|_| r.u32("replay/tags", 2 * len))?,
    })
}

/// A discrete [`gym::ActionSpace`]'s actions: an index in `0..n_actions`.
#[derive(Debug, Clone, Copy)]
pub struct DiscreteActions;

impl ActionKind for DiscreteActions {
    type Owned = usize;
    type Replay = ReplayBuffer;
    type Log = Vec<usize>;
    const SIZE_NAME: &'static str = "n_actions";

    fn size_of(space: gym::ActionSpace) -> Result<usize, AgentError> {
        match space {
            gym::ActionSpace::Discrete { n } => Ok(n),
            other => Err(AgentError::ActionSpace { expected: "a discrete space", got: other.to_string() }),
        }
    }
    fn zero(_size: usize) -> usize {
        0
    }
    fn as_action(a: &usize) -> ActionRef<'_> {
        ActionRef::Index(*a)
    }
    fn random(rng: &mut ChaCha8Rng, size: usize, out: &mut usize) {
        *out = rng.random_range(0..size);
    }
    fn check(a: &usize, size: usize) -> Result<(), AgentError> {
        debug_assert!(*a < size);
        Ok(())
    }
    fn log_push(log: &mut Vec<usize>, a: &usize) {
        log.push(*a);
    }
    fn log_steps(log: &Vec<usize>, _size: usize) -> usize {
        log.len()
    }
    fn log_action(log: &Vec<usize>, i: usize, _size: usize) -> ActionRef<'_> {
        ActionRef::Index(log[i])
    }
    fn write_log(log: &Vec<usize>, _size: usize, _w: &mut TensorWriter) -> LoggedActions {
        LoggedActions::Actions(log.iter().map(|&a| a as u32).collect())
    }
    fn read_log(
        _r: &TensorReader<'_>,
        logged: LoggedActions,
        _size: usize,
    ) -> Result<Vec<usize>, AgentError> {
        match logged {
            LoggedActions::Actions(a) => Ok(a.into_iter().map(|a| a as usize).collect()),
            LoggedActions::Steps(_) => Err(AgentError::Metadata("episode: no `actions`".into())),
        }
    }
    fn size_meta(size: usize) -> ActionSize {
        ActionSize::NActions(size)
    }
    fn size_from_meta(meta: ActionSize) -> Result<usize, AgentError> {
        match meta {
            ActionSize::NActions(n) => Ok(n),
            ActionSize::ActionDim(_) => Err(AgentError::Metadata("no `n_actions`".into())),
        }
    }
    fn new_replay(capacity: usize, layout: ObsLayout, _size: usize) -> ReplayBuffer {
        ReplayBuffer::with_layout(capacity, layout)
    }
    fn push(replay: &mut ReplayBuffer, s: StoredStep<'_, usize>) -> Result<(), AgentError> {
        replay.push(s.obs, *s.action, s.reward, s.next_obs, s.terminated, s.truncated)?;
        // Provenance for audit records of sampled batches: (training episode, step in it, its
        // training condition).
        replay.tag_newest(s.tag);
        Ok(())
    }
    fn write_replay(replay: &ReplayBuffer, w: &mut TensorWriter) -> (usize, usize) {
        let snap = replay.snapshot();
        let len = snap.actions.len();
        // The stored rows' width: the observation, or its vector part with an image.
        write_snapshot(w, &snap, snap.tail_next_obs.len());
        w.u32("replay/actions", vec![len], &snap.actions);
        (replay.head(), len)
    }
    fn read_replay(
        r: &TensorReader<'_>,
        capacity: usize,
        layout: ObsLayout,
        _size: usize,
        head: usize,
        len: usize,
    ) -> Result<ReplayBuffer, AgentError> {
        let snap = read_snapshot(r, layout, len, r.u32("replay/actions", len)?)?;
        Ok(ReplayBuffer::from_snapshot_with(capacity, layout, head, &snap)?)
    }
}

/// A box [`gym::ActionSpace`]'s actions: `size` values in `[−1, 1]`.
#[derive(Debug, Clone, Copy)]
pub struct BoxActions;

impl ActionKind for BoxActions {
    type Owned = Vec<f32>;
    type Replay = ContinuousReplay;
    type Log = Vec<f32>;
    const SIZE_NAME: &'static str = "action_dim";

    fn size_of(space: gym::ActionSpace) -> Result<usize, AgentError> {
        match space {
            gym::ActionSpace::Box { dim, low, high } if (low, high) == (-1.0, 1.0) => Ok(dim),
            other => Err(AgentError::ActionSpace { expected: "a box in [-1, 1]", got: other.to_string() }),
        }
    }
    fn zero(size: usize) -> Vec<f32> {
        vec![0.0; size]
    }
    fn as_action(a: &Vec<f32>) -> ActionRef<'_> {
        ActionRef::Vector(a)
    }
    fn random(rng: &mut ChaCha8Rng, _size: usize, out: &mut Vec<f32>) {
        for a in out.iter_mut() {
            *a = rng.random_range(-1.0f32..=1.0);
        }
    }
    fn check(a: &Vec<f32>, size: usize) -> Result<(), AgentError> {
        Ok(check_action("trainer", a, size)?)
    }
    fn log_push(log: &mut Vec<f32>, a: &Vec<f32>) {
        log.extend_from_slice(a);
    }
    fn log_steps(log: &Vec<f32>, size: usize) -> usize {
        log.len() / size
    }
    fn log_action(log: &Vec<f32>, i: usize, size: usize) -> ActionRef<'_> {
        ActionRef::Vector(&log[i * size..(i + 1) * size])
    }
    fn write_log(log: &Vec<f32>, size: usize, w: &mut TensorWriter) -> LoggedActions {
        let steps = log.len() / size;
        w.f32("episode/actions", vec![steps, size], log);
        LoggedActions::Steps(steps)
    }
    fn read_log(r: &TensorReader<'_>, logged: LoggedActions, size: usize) -> Result<Vec<f32>, AgentError> {
        match logged {
            LoggedActions::Steps(steps) => Ok(r.f32("episode/actions", &[steps, size])?),
            LoggedActions::Actions(_) => Err(AgentError::Metadata("episode: no `steps`".into())),
        }
    }
    fn size_meta(size: usize) -> ActionSize {
        ActionSize::ActionDim(size)
    }
    fn size_from_meta(meta: ActionSize) -> Result<usize, AgentError> {
        match meta {
            ActionSize::ActionDim(k) => Ok(k),
            ActionSize::NActions(_) => Err(AgentError::Metadata("no `action_dim`".into())),
        }
    }
    fn new_replay(capacity: usize, layout: ObsLayout, size: usize) -> ContinuousReplay {
        // The actor-critics' configs declare no image (their preflight refuses pixels).
        ContinuousReplay::new(capacity, layout.len(), size)
    }
    fn push(replay: &mut ContinuousReplay, s: StoredStep<'_, Vec<f32>>) -> Result<(), AgentError> {
        replay.push(s.obs, s.action, s.reward, s.next_obs, s.terminated, s.truncated)?;
        replay.tag_newest(s.tag);
        Ok(())
    }
    fn write_replay(replay: &ContinuousReplay, w: &mut TensorWriter) -> (usize, usize) {
        let (snap, actions) = replay.snapshot();
        let len = snap.actions.len();
        write_snapshot(w, &snap, replay.inner().obs_dim());
        w.f32("replay/continuous_actions", vec![len, replay.action_dim()], &actions);
        (replay.head(), len)
    }
    fn read_replay(
        r: &TensorReader<'_>,
        capacity: usize,
        layout: ObsLayout,
        size: usize,
        head: usize,
        len: usize,
    ) -> Result<ContinuousReplay, AgentError> {
        let snap = read_snapshot(r, layout, len, vec![0; len])?;
        let actions = r.f32("replay/continuous_actions", &[len, size])?;
        Ok(ContinuousReplay::from_snapshot(capacity, layout.len(), size, head, &snap, &actions)?)
    }
}
