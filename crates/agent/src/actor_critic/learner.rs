//! The actor-critic as a [`Learner`] of the one training loop: its config's loop settings and
//! preflight, its state file's sections, and the trainer over it.
//!
//! Why a file of its own: this is where the update and the checkpoint meet, so each of them
//! stays free of the other.

use super::checkpoint::{CONTINUOUS_STATE_FORMAT, checkpoint_bytes};
use super::config::ContinuousConfig;
use super::update::{ActorCritic, ContinuousActing, ContinuousUpdateStats, explore_with};
use crate::error::AgentError;
use crate::learner::{BoxActions, Learner, LearnerConfig, LearnerState, LoopSettings};
use crate::trainer::{TrainEvent, Trainer};
use nn::tensors::{TensorReader, TensorWriter};
use replay::continuous::ContinuousReplay;
use replay::replay::Minibatch;

/// The one training loop ([`crate::Trainer`]) over an actor-critic.
pub type ContinuousTrainer = Trainer<ActorCritic>;
/// What [`ContinuousTrainer::run_until`] reports as it goes.
pub type ContinuousEvent<'a, I = ()> = TrainEvent<'a, ActorCritic, I>;

impl LearnerConfig for ContinuousConfig {
    type Learner = ActorCritic;
    fn settings(&self) -> LoopSettings {
        self.common().settings()
    }
    fn replay_capacity(&self) -> usize {
        self.replay.capacity
    }
    fn preflight(&self, obs_dim: usize, action_dim: usize) -> Result<(), AgentError> {
        self.validate()?;
        self.check_memory(obs_dim, action_dim, crate::learner::available_memory())
    }
    fn to_toml(&self) -> Result<String, AgentError> {
        self.to_toml_string()
    }
    fn from_toml(text: &str) -> Result<Self, AgentError> {
        Self::from_toml_str(text)
    }
}

impl Learner for ActorCritic {
    type Space = BoxActions;
    type Config = ContinuousConfig;
    type Acting = ContinuousActing;
    type Stats = ContinuousUpdateStats;
    /// The minibatch, its stored actions and targets ([`ActorCritic::last_batch`]).
    type View<'a> = (&'a Minibatch, &'a [f32], &'a [f32]);
    const STATE_FORMAT: &'static str = CONTINUOUS_STATE_FORMAT;

    fn create(
        config: &ContinuousConfig,
        obs_dim: usize,
        action_dim: usize,
        init_seed: u64,
    ) -> Result<Self, AgentError> {
        Self::new(config, obs_dim, action_dim, init_seed)
    }
    fn config(&self) -> &ContinuousConfig {
        &self.config
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_size(&self) -> usize {
        self.action_dim
    }
    fn explore(
        &mut self,
        _env_steps: u64,
        rng: &mut rand_chacha::ChaCha8Rng,
        obs: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<(), AgentError> {
        self.explore_action(obs, rng, out)
    }
    fn acting(&self) -> ContinuousActing {
        ContinuousActing { actor: self.actor.clone(), policy: self.mech.policy }
    }
    fn sync_acting(&self, acting: &mut ContinuousActing) {
        acting.actor.net_mut().mlp.params_mut().copy_from_slice(self.actor.net().mlp.params());
    }
    fn explore_acting(
        acting: &mut ContinuousActing,
        _env_steps: u64,
        rng: &mut rand_chacha::ChaCha8Rng,
        obs: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<(), AgentError> {
        explore_with(&mut acting.actor, acting.policy, obs, rng, out);
        Ok(())
    }
    fn can_update(&self, replay: &ContinuousReplay) -> bool {
        ActorCritic::can_update(self, replay)
    }
    fn update<F: FnOnce()>(
        &mut self,
        replay: &ContinuousReplay,
        rng: &mut rand_chacha::ChaCha8Rng,
        after_forward: F,
    ) -> ContinuousUpdateStats {
        // No phase here is shared with a helper first: the collector may step at once.
        after_forward();
        ActorCritic::update(self, replay, rng)
    }
    fn last_td_errors(&self) -> &[f32] {
        &self.td_errors[0]
    }
    fn last_view(&self) -> Self::View<'_> {
        self.last_batch()
    }
    fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        checkpoint_bytes(self)
    }
    fn write_state(&self, _replay: &ContinuousReplay, w: &mut TensorWriter) -> LearnerState {
        self.write_networks(w);
        let adam_steps = self.write_optimizers(w);
        LearnerState {
            gradient_steps: self.gradient_steps,
            adam_steps: Some(adam_steps),
            ..Default::default()
        }
    }
    fn read_state(
        &mut self,
        r: &TensorReader<'_>,
        state: LearnerState,
        _replay: &ContinuousReplay,
    ) -> Result<(), AgentError> {
        self.read_networks(r)?;
        let steps = state.adam_steps.ok_or_else(|| AgentError::Metadata("no `adam_steps`".into()))?;
        self.read_optimizers(r, &steps)?;
        self.set_gradient_steps(state.gradient_steps);
        Ok(())
    }
}
