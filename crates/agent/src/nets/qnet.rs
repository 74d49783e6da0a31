//! The Q-network interface the learner talks to.
//!
//! Why a trait: the learner ([`crate::dqn::Dqn`]) only needs "Q-values of a batch", "one TD
//! regression step", "copy / Polyak from another net" and "named tensors for checkpoints". A GPU
//! backend implements these and the learner, trainer and checkpoint code stay unchanged.

use crate::error::AgentError;
use nn::loss::Loss;

pub use nn::tensors::NamedTensor;

/// One TD step's minibatch as the network trains on it.
#[derive(Debug, Clone, Copy)]
pub struct TdBatch<'a> {
    /// `batch × obs_dim` observations.
    pub obs: &'a [f32],
    /// The actions taken.
    pub actions: &'a [usize],
    /// The scalar TD targets `y` (for distributional values, the target distribution's mean
    /// before projection: the TD error is defined on the mean).
    pub targets: &'a [f32],
    /// Per-sample loss weights (prioritized replay's importance weights); `None`: all 1.
    pub weights: Option<&'a [f32]>,
    /// Distributional values: each row's target probabilities on the support (`batch × K`).
    pub target_probs: Option<&'a [f32]>,
}

impl<'a> TdBatch<'a> {
    /// An unweighted batch of scalar targets.
    pub fn scalar(obs: &'a [f32], actions: &'a [usize], targets: &'a [f32]) -> Self {
        Self { obs, actions, targets, weights: None, target_probs: None }
    }
}

/// How the TD regression step computes its loss and clips the gradient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdSettings {
    /// Loss on `Q(s, a) − y`.
    pub loss: Loss,
    /// Global-norm clip (`inf` = off).
    pub max_grad_norm: f32,
    /// Optimizer learning rate for this step (the config's schedule, [`crate::DqnConfig::lr_at`]).
    pub lr: f32,
}

/// What one TD regression step measured (before the parameter update).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TdStepStats {
    /// Mean loss over the batch.
    pub loss: f32,
    /// Mean of `Q(s, a)` over the batch (taken actions).
    pub mean_q: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// A Q-function `obs → Q(obs, ·)` trainable by TD regression.
pub trait QNetwork {
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Number of actions (output width).
    fn n_actions(&self) -> usize;
    /// Q-values of `batch` row-major observations into `q` (`batch × n_actions`, row-major).
    fn forward(&mut self, obs: &[f32], batch: usize, q: &mut [f32]);
    /// Q-values the last `td_step` computed for its batch, before its optimizer step
    /// (`batch × n_actions`), when the backend keeps them; for audit records.
    fn last_td_q_values(&self) -> Option<&[f32]> {
        None
    }
    /// One gradient step of the head's TD loss (scalar: `loss(Q(obs_i, action_i) − target_i)`;
    /// distributional: cross-entropy to the target probabilities), weighted per sample and
    /// averaged over the batch: forward, backward, clip, optimizer step. Writes the TD error
    /// `y − Q(s, a)` (before the step) per row into `td_errors`.
    fn td_step(&mut self, batch: &TdBatch<'_>, settings: &TdSettings, td_errors: &mut [f32]) -> TdStepStats;
    /// [`QNetwork::td_step`]'s forward pass over `obs` and `other.forward(other_obs, batch,
    /// other_q)`, side by side when the backend can (the DQN update's online pass over `s` and
    /// its bootstrap pass over `s'`); [`QNetwork::td_step_after_forward`] then finishes the step
    /// on the same `obs`. The same values as `other.forward`, then `td_step`. The default runs
    /// `other.forward` only and leaves the forward pass to `td_step_after_forward`.
    fn forward_pair(
        &mut self,
        obs: &[f32],
        batch: usize,
        other: &mut Self,
        other_obs: &[f32],
        other_q: &mut [f32],
    ) where
        Self: Sized,
    {
        let _ = obs;
        other.forward(other_obs, batch, other_q);
    }
    /// [`QNetwork::td_step`] after [`QNetwork::forward_pair`] on the same `obs` (the default:
    /// `td_step` itself, forward pass included).
    fn td_step_after_forward(
        &mut self,
        batch: &TdBatch<'_>,
        settings: &TdSettings,
        td_errors: &mut [f32],
    ) -> TdStepStats {
        self.td_step(batch, settings, td_errors)
    }
    /// Distributional values: the support and the probabilities of the last forward pass
    /// (`batch × n_actions × K`, action-major per row); `None` for scalar values.
    fn distribution(&self) -> Option<(&crate::nets::distributional::Support, &[f32])> {
        None
    }
    /// Noisy nets: draws new noise from `seed` for every noisy layer (no-op without noise).
    fn resample_noise(&mut self, seed: u64) {
        let _ = seed;
    }
    /// Noisy nets: zero noise, so the passes use the mean weights (greedy evaluation).
    fn use_mean_weights(&mut self) {}
    /// Copies `other`'s parameters (not its optimizer state).
    fn copy_from(&mut self, other: &Self);
    /// `self ← τ·other + (1 − τ)·self`, parameter-wise.
    fn polyak_from(&mut self, other: &Self, tau: f32);
    /// Parameters by path, in a fixed order.
    fn parameters(&self) -> Vec<NamedTensor>;
    /// Replaces the parameters; names and shapes must be those of [`QNetwork::parameters`].
    fn set_parameters(&mut self, tensors: &[NamedTensor]) -> Result<(), AgentError>;
    /// Optimizer state: its step count and tensors named by path (`adam_m/hidden0/weight`).
    fn optimizer_state(&self) -> (u64, Vec<NamedTensor>);
    /// Replaces the optimizer state (as returned by [`QNetwork::optimizer_state`]).
    fn set_optimizer_state(&mut self, step: u64, tensors: &[NamedTensor]) -> Result<(), AgentError>;
}

/// Index of the largest value; ties go to the lowest index (as `torch.argmax` on CPU).
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = i;
        }
    }
    best
}
