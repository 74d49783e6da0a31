//! DQN as a [`Learner`] of the one training loop: its config's loop settings and preflight, its
//! state file's sections, and the trainer's DQN accessors.
//!
//! Why a file of its own: this is where the update, the acting copy and the checkpoint meet, so
//! each of them stays free of the others.

use super::checkpoint::{checkpoint_bytes, read_network_tensors, write_network_tensors};
use super::config::DqnConfig;
use super::policy::GreedyPolicy;
use super::update::{Dqn, UpdateStats, UpdateView};
use crate::error::AgentError;
use crate::learner::{Learner, LearnerConfig, LearnerState};
use crate::nets::mlp::MlpQNetwork;
use crate::nets::qnet::{QNetwork, argmax};
use crate::trainer::Trainer;
use nn::tensors::{TensorReader, TensorWriter};
use rand::Rng;
use replay::prioritized::PrioritizedReplay;
use replay::replay::ReplayBuffer;

/// Format tag of a DQN trainer-state file (the value is what published state files carry).
pub const DQN_STATE_FORMAT: &str = "pushbench-dqn-trainer-state-v1";

/// The one training loop over DQN.
pub type DqnTrainer = Trainer<Dqn>;
/// What [`DqnTrainer::run_until`] reports as it goes.
pub type DqnEvent<'a, I = ()> = crate::trainer::TrainEvent<'a, Dqn, I>;

/// What the pipelined collector acts with: a copy of the online network and the ε schedule.
#[derive(Debug, Clone)]
pub struct DqnActing<Q: QNetwork = MlpQNetwork> {
    net: Q,
    q: Vec<f32>,
    config: DqnConfig,
}

/// ε-greedy on `net` after `env_steps` steps: uniform with probability ε, else the argmax.
fn epsilon_greedy<Q: QNetwork>(
    config: &DqnConfig,
    env_steps: u64,
    rng: &mut rand_chacha::ChaCha8Rng,
    net: &mut Q,
    q: &mut [f32],
    obs: &[f32],
) -> usize {
    if rng.random::<f64>() < config.epsilon_at(env_steps) {
        rng.random_range(0..q.len())
    } else {
        net.forward(obs, 1, q);
        argmax(q)
    }
}

impl LearnerConfig for DqnConfig {
    type Learner = Dqn<MlpQNetwork>;
    fn settings(&self) -> crate::learner::LoopSettings {
        self.common().settings()
    }
    fn replay_capacity(&self) -> usize {
        self.buffer_capacity()
    }
    fn preflight(&self, obs_dim: usize, _n_actions: usize) -> Result<(), AgentError> {
        self.check_memory(obs_dim, crate::learner::available_memory())
    }
    fn image(&self) -> Option<gym::ImageShape> {
        DqnConfig::image(self)
    }
    fn to_toml(&self) -> Result<String, AgentError> {
        self.to_toml_string()
    }
    fn from_toml(text: &str) -> Result<Self, AgentError> {
        Self::from_toml_str(text)
    }
}

impl Learner for Dqn<MlpQNetwork> {
    type Space = crate::learner::DiscreteActions;
    type Config = DqnConfig;
    type Acting = DqnActing;
    type Stats = UpdateStats;
    type View<'a> = UpdateView<'a>;
    const STATE_FORMAT: &'static str = DQN_STATE_FORMAT;

    fn create(
        config: &DqnConfig,
        obs_dim: usize,
        n_actions: usize,
        init_seed: u64,
    ) -> Result<Self, AgentError> {
        Self::new(config, obs_dim, n_actions, init_seed)
    }
    fn config(&self) -> &DqnConfig {
        &self.config
    }
    fn obs_dim(&self) -> usize {
        self.online.obs_dim()
    }
    fn action_size(&self) -> usize {
        self.online.n_actions()
    }
    fn explore(
        &mut self,
        env_steps: u64,
        rng: &mut rand_chacha::ChaCha8Rng,
        obs: &[f32],
        out: &mut usize,
    ) -> Result<(), AgentError> {
        *out = epsilon_greedy(&self.config, env_steps, rng, &mut self.online, &mut self.acting_q, obs);
        Ok(())
    }
    fn acting(&self) -> DqnActing {
        DqnActing { net: self.online.clone(), q: self.acting_q.clone(), config: self.config.clone() }
    }
    fn sync_acting(&self, acting: &mut DqnActing) {
        acting.net.copy_from(&self.online);
    }
    fn explore_acting(
        acting: &mut DqnActing,
        env_steps: u64,
        rng: &mut rand_chacha::ChaCha8Rng,
        obs: &[f32],
        out: &mut usize,
    ) -> Result<(), AgentError> {
        *out = epsilon_greedy(&acting.config, env_steps, rng, &mut acting.net, &mut acting.q, obs);
        Ok(())
    }
    fn after_env_step(&mut self, env_steps: u64) {
        Dqn::after_env_step(self, env_steps);
    }
    fn can_update(&self, replay: &ReplayBuffer) -> bool {
        Dqn::can_update(self, replay)
    }
    fn update<F: FnOnce()>(
        &mut self,
        replay: &ReplayBuffer,
        rng: &mut rand_chacha::ChaCha8Rng,
        after_forward: F,
    ) -> UpdateStats {
        self.update_with(replay, rng, after_forward)
    }
    fn last_td_errors(&self) -> &[f32] {
        &self.td_errors
    }
    fn last_view(&self) -> UpdateView<'_> {
        self.last_update()
    }
    fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }
    fn checkpoint_bytes(&self) -> Result<Vec<u8>, AgentError> {
        checkpoint_bytes(self)
    }
    fn write_state(&self, replay: &ReplayBuffer, w: &mut TensorWriter) -> LearnerState {
        write_network_tensors(w, self);
        let (adam_step, moments) = self.online.optimizer_state();
        w.named("optim/", &moments);
        let prioritized = self.prioritized.as_ref().map(|per| per.state(replay));
        if let Some(state) = &prioritized {
            w.u32(replay::prioritized::LEAF_TENSOR, vec![state.leaf_bits.len()], &state.leaf_bits);
        }
        LearnerState {
            gradient_steps: self.gradient_steps,
            adam_step: Some(adam_step),
            adam_steps: None,
            prioritized: prioritized.map(|s| s.meta),
        }
    }
    fn read_state(
        &mut self,
        r: &TensorReader<'_>,
        state: LearnerState,
        replay: &ReplayBuffer,
    ) -> Result<(), AgentError> {
        read_network_tensors(r, self)?;
        let (_, like) = self.online.optimizer_state();
        let moments = r.named_like("optim/", &like)?;
        let adam_step = state.adam_step.ok_or_else(|| AgentError::Metadata("no `adam_step`".into()))?;
        self.online.set_optimizer_state(adam_step, &moments)?;
        self.set_gradient_steps(state.gradient_steps);
        if let Some(p) = self.config.prioritized() {
            let saved = state.prioritized.ok_or_else(|| {
                AgentError::Metadata("prioritized replay: the state has no sampler state".into())
            })?;
            let leaf_bits = r.u32(replay::prioritized::LEAF_TENSOR, 2 * replay.len())?;
            let per_state = replay::prioritized::PrioritizedState { meta: saved, leaf_bits };
            self.set_prioritized(PrioritizedReplay::from_state(p.alpha, p.priority_eps, replay, &per_state)?);
        }
        Ok(())
    }
}

impl Trainer<Dqn> {
    /// The learner.
    pub fn dqn(&self) -> &Dqn {
        self.learner()
    }

    /// The learner, mutable (tests and audits).
    pub fn dqn_mut(&mut self) -> &mut Dqn {
        self.learner_mut()
    }

    /// ε that the next ε-greedy step uses.
    pub fn epsilon(&self) -> f64 {
        self.config().epsilon_at(self.progress().env_steps)
    }

    /// A greedy policy over a copy of the current online network (for evaluation).
    pub fn greedy_policy(&self) -> GreedyPolicy {
        self.learner().greedy_policy()
    }
}
