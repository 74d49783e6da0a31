//! The DQN learner: one gradient step reads top to bottom like CleanRL's `dqn.py`.
//!
//! Why one struct: the update needs the online net, the target net, the minibatch buffers and
//! the gradient-step counter together; the trainer decides *when* to call it, this module *what*
//! one update is. Everything is preallocated at construction (no allocation per update). The
//! matrix products may use several threads (matrixmultiply splits the rows of each product, so
//! every sum keeps its order), and the network's products and elementwise passes run as two
//! fixed parts that a helper thread may take ([`nn::parallel`]): results do not depend on the
//! thread count or on who helped (tested).
//!
//! Target-network synchronisation:
//! - `target.kind = "hard"`: copy every `period` **environment** steps ([`Dqn::after_env_step`],
//!   SB3's `target_update_interval`), independently of how many gradient steps happened.
//! - `target.kind = "polyak"`: `θ⁻ ← τθ + (1 − τ)θ⁻` after every gradient step (in [`Dqn::update`]).
//! - `target.kind = "none"`: targets bootstrap from the online net itself.

use super::policy::GreedyPolicy;
use crate::dqn::bellman::{double_bootstrap, max_bootstrap};
use crate::dqn::config::{DqnConfig, TargetConfig};
use crate::error::AgentError;
use crate::nets::distributional::Support;
use crate::nets::mlp::{MlpQNetwork, MlpSpec};
use crate::nets::qnet::{QNetwork, TdBatch, TdSettings, argmax};
use crate::seeding::derive_seed;
use nn::mlp::TrunkOptions;
use rand::Rng;
use replay::prioritized::PrioritizedReplay;
use replay::replay::{Minibatch, ReplayBuffer};

/// What one gradient step measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Mean TD loss of the minibatch (before the step).
    pub loss: f32,
    /// Mean `Q(s, a)` of the taken actions.
    pub mean_q: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// Gradient steps done so far, this one included.
    pub gradient_step: u64,
}

/// The DQN learner over any [`QNetwork`].
#[derive(Debug, Clone)]
pub struct Dqn<Q: QNetwork = MlpQNetwork> {
    pub(super) config: DqnConfig,
    pub(super) online: Q,
    pub(super) target: Option<Q>,
    pub(super) batch: Minibatch,
    pub(super) q_next_online: Vec<f32>,
    pub(super) q_next_target: Vec<f32>,
    pub(super) bootstrap: Vec<f32>,
    pub(super) targets: Vec<f32>,
    pub(super) td_errors: Vec<f32>,
    pub(super) gradient_steps: u64,
    /// Environment steps taken so far (from [`Dqn::after_env_step`]): the learning-rate clock.
    pub(super) env_steps: u64,
    /// Prioritized replay's sampler beside the trainer's buffer, and the batch's importance
    /// weights (`None`: uniform replay).
    pub(super) prioritized: Option<PrioritizedReplay>,
    pub(super) importance_weights: Vec<f32>,
    pub(super) priorities: Vec<f32>,
    /// Distributional values: the support, the bootstrap's actions and the batch's target
    /// probabilities (`batch × K`).
    pub(super) support: Option<Support>,
    pub(super) target_probs: Vec<f32>,
    /// Noisy nets: the seed every gradient step's noise derives from ([`noise_seed`]).
    pub(super) noise_seed: Option<u64>,
    /// DrQ: the observations' layout and the shift's padding (`pixels.random_shift > 0`).
    pub(super) random_shift: Option<(gym::ObsLayout, usize)>,
    /// Q-values of the last exploring action (scratch).
    pub(super) acting_q: Vec<f32>,
}

/// Stream tag of noisy nets' noise, derived from the learner's initialisation seed.
pub const STREAM_NOISE: u64 = 7;

/// The noise seed of network `which` (0 online, 1 target) at gradient step `step` (0: before
/// the first update): one function of the run's seed and the step, so a resumed run draws the
/// same noise.
pub fn noise_seed(base: u64, step: u64, which: u64) -> u64 {
    derive_seed(base, step.wrapping_mul(2).wrapping_add(which))
}

/// The last update's minibatch and what the learner computed from it (see [`Dqn::last_update`]).
#[derive(Debug, Clone, Copy)]
pub struct UpdateView<'a> {
    /// The sampled minibatch (observations, actions, n-step rewards, flags, discounts γᵐ,
    /// buffer indices).
    pub batch: &'a Minibatch,
    /// `Q_online(s, ·)` before the optimizer step (`batch × n_actions`), if the backend keeps it.
    pub q_values: Option<&'a [f32]>,
    /// `Q_online(s', ·)` (filled only with double-Q).
    pub q_next_online: &'a [f32],
    /// `Q(s', ·)` of the network that supplied the bootstrap (target, or online without one).
    pub q_next_target: &'a [f32],
    /// `B(s')` per row.
    pub bootstrap: &'a [f32],
    /// `y` per row.
    pub targets: &'a [f32],
    /// `y − Q(s, a)` per row.
    pub td_errors: &'a [f32],
    /// Prioritized replay: each row's importance weight (divided by the batch's largest).
    pub importance_weights: Option<&'a [f32]>,
    /// Prioritized replay: the priority `|δ| + ε` this update gave each row.
    pub priorities: Option<&'a [f32]>,
    /// Whether B used the online argmax.
    pub double_q: bool,
    /// Number of actions.
    pub n_actions: usize,
    /// Which network supplied B: `"target"` or `"online"`.
    pub bootstrap_source: &'static str,
}

impl UpdateView<'_> {
    /// The action B chose for row `i`.
    pub fn bootstrap_action(&self, i: usize) -> usize {
        let a = self.n_actions;
        let row = if self.double_q {
            &self.q_next_online[i * a..(i + 1) * a]
        } else {
            &self.q_next_target[i * a..(i + 1) * a]
        };
        crate::nets::qnet::argmax(row)
    }
}

/// Construction parameters of the default MLP network from a config.
pub fn mlp_spec(config: &DqnConfig, obs_dim: usize, n_actions: usize) -> MlpSpec {
    MlpSpec {
        obs_dim,
        hidden: config.hidden.clone(),
        n_actions,
        lr: config.lr as f32,
        adam_eps: config.adam_eps as f32,
        batch_capacity: config.batch_size,
        input_scale: config.obs_scale.clone(),
        trunk: TrunkOptions {
            layer_norm: config.layer_norm,
            noisy_sigma0: config.noisy_sigma0().map(|s| s as f32),
        },
        head: config.head,
        support: config.support().map(|s| Support::new(&s)),
        encoder: config
            .pixel_settings()
            .map(|p| crate::nets::mlp::EncoderSpec { image: p.image(), layers: p.conv }),
    }
}

impl Dqn<MlpQNetwork> {
    /// A learner with a fresh MLP initialised from `init_seed`; the target starts as a copy.
    pub fn new(
        config: &DqnConfig,
        obs_dim: usize,
        n_actions: usize,
        init_seed: u64,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        if obs_dim == 0 {
            return Err(AgentError::shape("obs_dim (must be > 0)", 1, 0));
        }
        if n_actions == 0 {
            return Err(AgentError::shape("n_actions (must be > 0)", 1, 0));
        }
        let vector = crate::learner::LearnerConfig::obs_layout(config, obs_dim).vector;
        if !config.obs_scale.is_empty() && config.obs_scale.len() != vector {
            let what = if config.image().is_some() {
                "obs_scale (one multiplier per proprioception value)"
            } else {
                "obs_scale (one multiplier per observation value)"
            };
            return Err(AgentError::shape(what, vector, config.obs_scale.len()));
        }
        let online = MlpQNetwork::with_encoder(&mlp_spec(config, obs_dim, n_actions), init_seed)?;
        let target = online.clone();
        let mut dqn = Self::from_networks(config, online, target);
        if config.noisy_sigma0().is_some() {
            dqn.noise_seed = Some(derive_seed(init_seed, STREAM_NOISE));
            dqn.resample_acting_noise();
        }
        Ok(dqn)
    }
}

impl<Q: QNetwork> Dqn<Q> {
    /// A learner over given networks (`target` is dropped when `target.kind = "none"`).
    pub fn from_networks(config: &DqnConfig, online: Q, mut target: Q) -> Self {
        target.copy_from(&online);
        let target = (config.target != TargetConfig::None).then_some(target);
        let (b, d, a) = (config.batch_size, online.obs_dim(), online.n_actions());
        Self {
            config: config.clone(),
            batch: Minibatch::new(b, d),
            q_next_online: vec![0.0; b * a],
            q_next_target: vec![0.0; b * a],
            bootstrap: vec![0.0; b],
            targets: vec![0.0; b],
            td_errors: vec![0.0; b],
            gradient_steps: 0,
            env_steps: 0,
            prioritized: config.prioritized().map(|p| {
                PrioritizedReplay::new(config.buffer_capacity(), p.alpha, p.priority_eps)
                    .expect("validated config: alpha ≥ 0, priority_eps > 0, capacity ≥ 1")
            }),
            importance_weights: vec![1.0; b],
            priorities: vec![0.0; b],
            target_probs: vec![0.0; b * online.distribution().map_or(0, |(s, _)| s.len())],
            support: online.distribution().map(|(s, _)| s.clone()),
            noise_seed: None,
            random_shift: config
                .pixel_settings()
                .filter(|p| p.random_shift > 0)
                .map(|p| (crate::learner::LearnerConfig::obs_layout(config, d), p.random_shift)),
            acting_q: vec![0.0; a],
            online,
            target,
        }
    }

    /// The online network's noise for acting after `gradient_steps` updates: the noise the last
    /// update trained with (step 0: its own draw). No-op without noisy nets.
    fn resample_acting_noise(&mut self) {
        if let Some(base) = self.noise_seed {
            self.online.resample_noise(noise_seed(base, self.gradient_steps, 0));
        }
    }

    /// Prioritized replay's sampler (`None` with uniform replay).
    pub fn prioritized(&self) -> Option<&PrioritizedReplay> {
        self.prioritized.as_ref()
    }

    /// Replaces the prioritized sampler (a resumed run's, restored beside its buffer).
    pub fn set_prioritized(&mut self, per: PrioritizedReplay) {
        self.prioritized = Some(per);
    }

    /// Both networks with zero noise, so they act and bootstrap with the mean weights (greedy
    /// evaluation of a noisy learner). No-op without noisy nets.
    pub fn use_mean_weights(&mut self) {
        self.online.use_mean_weights();
        if let Some(t) = self.target.as_mut() {
            t.use_mean_weights();
        }
    }

    /// The config the learner was built with.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// The online network.
    pub fn online(&self) -> &Q {
        &self.online
    }

    /// The online network, mutable.
    pub fn online_mut(&mut self) -> &mut Q {
        &mut self.online
    }

    /// The target network (`None` when `target.kind = "none"`).
    pub fn target(&self) -> Option<&Q> {
        self.target.as_ref()
    }

    /// The target network, mutable.
    pub fn target_mut(&mut self) -> Option<&mut Q> {
        self.target.as_mut()
    }

    /// Gradient steps taken.
    pub fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }

    pub(crate) fn set_gradient_steps(&mut self, n: u64) {
        self.gradient_steps = n;
        self.resample_acting_noise();
    }

    /// Everything the last [`Dqn::update`] computed, row by row, for audit records.
    pub fn last_update(&self) -> UpdateView<'_> {
        let a = self.online.n_actions();
        let n = self.batch.actions.len();
        UpdateView {
            batch: &self.batch,
            q_values: self.online.last_td_q_values().map(|q| &q[..(n * a).min(q.len())]),
            q_next_online: &self.q_next_online,
            q_next_target: &self.q_next_target,
            bootstrap: &self.bootstrap,
            targets: &self.targets,
            td_errors: &self.td_errors,
            importance_weights: self.prioritized.as_ref().map(|_| &self.importance_weights[..n]),
            priorities: self.prioritized.as_ref().map(|_| &self.priorities[..n]),
            double_q: self.config.double_q && self.target.is_some(),
            n_actions: a,
            bootstrap_source: if self.target.is_some() { "target" } else { "online" },
        }
    }

    /// TD errors `y − Q(s, a)` of the last update's minibatch (for p50/p95/p99 logging).
    pub fn last_td_errors(&self) -> &[f32] {
        &self.td_errors
    }

    /// True when the buffer can provide a minibatch (any transition with replay; a full
    /// `batch_size` FIFO without).
    pub fn can_update(&self, replay: &ReplayBuffer) -> bool {
        if self.config.replay.enabled { !replay.is_empty() } else { replay.len() >= self.config.batch_size }
    }

    /// One DQN gradient step. Call only when [`Dqn::can_update`].
    pub fn update<R: Rng>(&mut self, replay: &ReplayBuffer, rng: &mut R) -> UpdateStats {
        self.update_with(replay, rng, || {})
    }

    /// [`Dqn::update`], calling `after_forward` once the step's forward passes are done (the
    /// pipelined collector helps with those first, then steps the environment).
    pub fn update_with<R: Rng>(
        &mut self,
        replay: &ReplayBuffer,
        rng: &mut R,
        after_forward: impl FnOnce(),
    ) -> UpdateStats {
        let (gamma, n_step) = (self.config.gamma, self.config.n_step);
        // 0. Noisy nets: this step's noise for both networks, from the run's seed and the step.
        if let Some(base) = self.noise_seed {
            let step = self.gradient_steps + 1;
            self.online.resample_noise(noise_seed(base, step, 0));
            if let Some(t) = self.target.as_mut() {
                t.resample_noise(noise_seed(base, step, 1));
            }
        }
        // 1. Sample a minibatch: by priority, uniform with replacement, or the most recent batch
        // without replay.
        if let Some(per) = self.prioritized.as_mut() {
            per.sync(replay);
            let beta = self.config.beta_at(self.env_steps).expect("prioritized replay has a β");
            per.sample_into(replay, rng, n_step, gamma, beta, &mut self.batch, &mut self.importance_weights);
        } else if self.config.replay.enabled {
            replay.sample_into(rng, n_step, gamma, &mut self.batch);
        } else {
            replay.recent_into(n_step, gamma, &mut self.batch);
        }
        // 1b. DrQ: each image of s, then each of s', shifted at random (the replay stream).
        if let Some((layout, pad)) = self.random_shift {
            let image = layout.image.expect("random shifts are set for image observations");
            nn::encoder::random_shift(&mut self.batch.obs, layout.vector, image, pad, rng);
            nn::encoder::random_shift(&mut self.batch.next_obs, layout.vector, image, pad, rng);
        }
        // 2. Bootstrap value B(s') of each next observation, without gradient. With a target
        // network and the plain max, its pass over s' runs beside the online pass over s.
        let paired = match (self.target.as_mut(), self.config.double_q) {
            (Some(target), false) => {
                let n = self.bootstrap.len();
                self.online.forward_pair(
                    &self.batch.obs,
                    n,
                    target,
                    &self.batch.next_obs,
                    &mut self.q_next_target,
                );
                max_bootstraps(&self.q_next_target, self.online.n_actions(), &mut self.bootstrap);
                true
            }
            _ => {
                bootstrap_values(
                    &mut self.online,
                    self.target.as_mut(),
                    self.config.double_q,
                    &self.batch.next_obs,
                    &mut self.q_next_online,
                    &mut self.q_next_target,
                    &mut self.bootstrap,
                );
                false
            }
        };
        after_forward();
        // 3. TD target y = R + γᵐ · (1 − terminated) · B(s') (on the mean for distributional
        // values), and their target distributions.
        td_targets(&self.batch, &self.bootstrap, &mut self.targets);
        self.distributional_targets();
        // 4. Loss on Q(s, a) − y (or the cross-entropy to the target distribution), weighted,
        // backward, global-norm clip, Adam step.
        let settings = TdSettings {
            loss: self.config.loss,
            max_grad_norm: self.config.max_grad_norm as f32,
            lr: self.config.lr_at(self.env_steps) as f32,
        };
        let td = TdBatch {
            obs: &self.batch.obs,
            actions: &self.batch.actions,
            targets: &self.targets,
            weights: self.prioritized.as_ref().map(|_| &self.importance_weights[..]),
            target_probs: self.support.as_ref().map(|_| &self.target_probs[..]),
        };
        let step = if paired {
            self.online.td_step_after_forward(&td, &settings, &mut self.td_errors)
        } else {
            self.online.td_step(&td, &settings, &mut self.td_errors)
        };
        self.gradient_steps += 1;
        // New priorities |δ| + ε; a row whose δ is not finite keeps its priority.
        if let Some(per) = self.prioritized.as_mut() {
            let rows = self.batch.indices.iter().zip(&self.td_errors).zip(self.priorities.iter_mut());
            for ((&i, &delta), p) in rows {
                if delta.is_finite() {
                    per.update_priorities(&[i], &[delta]).expect("an index of the sampled batch, a finite δ");
                }
                *p = (f64::from(delta.abs()) + per.priority_eps()) as f32;
            }
        }
        // 5. Sync the target: Polyak here, every gradient step (hard copies: `after_env_step`).
        if let (TargetConfig::Polyak { tau }, Some(target)) = (&self.config.target, self.target.as_mut()) {
            target.polyak_from(&self.online, *tau as f32);
        }
        UpdateStats {
            loss: step.loss,
            mean_q: step.mean_q,
            grad_norm: step.grad_norm,
            gradient_step: self.gradient_steps,
        }
    }

    /// The target distribution of every row after the bootstrap and `targets`: C51 projects
    /// `R + γ' z` of the bootstrap network's distribution at the bootstrap action; HL-Gauss
    /// spreads a Gaussian around the scalar target. No-op for scalar values.
    fn distributional_targets(&mut self) {
        let Some(support) = &self.support else {
            return;
        };
        let (a, k) = (self.online.n_actions(), support.len());
        if support.kind == crate::dqn::config::ValueKind::HlGauss {
            for (y, m) in self.targets.iter().zip(self.target_probs.chunks_exact_mut(k)) {
                support.hl_gauss_target(*y, m);
            }
            return;
        }
        let double_q = self.config.double_q && self.target.is_some();
        let eval = self.target.as_ref().unwrap_or(&self.online);
        let (_, next_probs) = eval.distribution().expect("a distributional network");
        for (i, m) in self.target_probs.chunks_exact_mut(k).enumerate() {
            let chooser = if double_q { &self.q_next_online } else { &self.q_next_target };
            let a_star = argmax(&chooser[i * a..(i + 1) * a]);
            let next = &next_probs[(i * a + a_star) * k..(i * a + a_star + 1) * k];
            let discount = if self.batch.terminated[i] != 0.0 { 0.0 } else { self.batch.discounts[i] };
            support.project(next, self.batch.rewards[i], discount, m);
        }
    }

    /// Advances the learner's clock to `env_steps` (steps taken so far), which sets the learning
    /// rate of the next updates, and does the hard target sync, counted in environment steps:
    /// copies online → target when `env_steps` is a multiple of `target.period`.
    pub fn after_env_step(&mut self, env_steps: u64) {
        self.env_steps = env_steps;
        if let (TargetConfig::Hard { period }, Some(target)) = (&self.config.target, self.target.as_mut())
            && env_steps.is_multiple_of(*period)
        {
            target.copy_from(&self.online);
        }
    }

    /// Copies online → target now (no-op without a target network).
    pub fn sync_target(&mut self) {
        if let Some(t) = self.target.as_mut() {
            t.copy_from(&self.online);
        }
    }

    /// Greedy action for one observation (ties → lowest index).
    pub fn greedy_action(&mut self, obs: &[f32]) -> usize {
        let mut q = vec![0.0; self.online.n_actions()];
        self.online.forward(obs, 1, &mut q);
        argmax(&q)
    }

    /// `B(s′)` for each of `n` next observations (`next_obs` is `n × obs_dim`), computed by the
    /// very function the update uses, with the action that supplied it (`a*`: the online argmax
    /// with double-Q, the target's argmax otherwise). The evaluator's values come from here, so
    /// a checkpoint is scored with the bootstrap it was trained with.
    pub fn bootstrap_with_actions(&mut self, next_obs: &[f32], n: usize) -> Vec<(f32, usize)> {
        let a = self.online.n_actions();
        let (mut q_online, mut q_eval, mut boot) = (vec![0.0; n * a], vec![0.0; n * a], vec![0.0; n]);
        bootstrap_values(
            &mut self.online,
            self.target.as_mut(),
            self.config.double_q,
            next_obs,
            &mut q_online,
            &mut q_eval,
            &mut boot,
        );
        let chooser = if self.config.double_q { &q_online } else { &q_eval };
        (0..n).map(|i| (boot[i], argmax(&chooser[i * a..(i + 1) * a]))).collect()
    }

    /// Recomputes, for given one-step transitions, everything the update would use: the online
    /// `Q(s, ·)` and `Q(s, a)`, the bootstrap `B(s')` (from the target net; double-Q:
    /// `Q_target(s', argmax Q_online(s', ·))`, plain: `max Q_target(s', ·)`), the target
    /// `y = r + γ (1 − terminated) B(s')` and the TD error `y − Q(s, a)`. For auditing.
    pub fn audit(&mut self, batch: &TransitionBatch<'_>) -> Result<Vec<TransitionAudit>, AgentError> {
        let (d, a) = (self.online.obs_dim(), self.online.n_actions());
        let n = batch.actions.len();
        let expect = |what: &str, expected: usize, got: usize| {
            if expected == got { Ok(()) } else { Err(AgentError::shape(what, expected, got)) }
        };
        expect("audit obs", n * d, batch.obs.len())?;
        expect("audit next_obs", n * d, batch.next_obs.len())?;
        expect("audit rewards", n, batch.rewards.len())?;
        expect("audit terminated", n, batch.terminated.len())?;
        if let Some(&bad) = batch.actions.iter().find(|&&x| x >= a) {
            return Err(AgentError::ActionOutOfRange { action: bad, n_actions: a });
        }
        let mb = Minibatch {
            obs: batch.obs.to_vec(),
            actions: batch.actions.to_vec(),
            rewards: batch.rewards.to_vec(),
            next_obs: batch.next_obs.to_vec(),
            terminated: batch.terminated.iter().map(|&t| if t { 1.0 } else { 0.0 }).collect(),
            discounts: vec![self.config.gamma as f32; n],
            indices: (0..n).collect(),
        };
        let (mut qo, mut qt) = (vec![0.0; n * a], vec![0.0; n * a]);
        let mut boot = vec![0.0; n];
        bootstrap_values(
            &mut self.online,
            self.target.as_mut(),
            self.config.double_q,
            &mb.next_obs,
            &mut qo,
            &mut qt,
            &mut boot,
        );
        let mut y = vec![0.0; n];
        td_targets(&mb, &boot, &mut y);
        let mut q = vec![0.0; n * a];
        self.online.forward(&mb.obs, n, &mut q);
        Ok((0..n)
            .map(|i| {
                let q_values = q[i * a..(i + 1) * a].to_vec();
                let q_sa = q_values[mb.actions[i]];
                TransitionAudit { q_sa, q_values, bootstrap: boot[i], target: y[i], td_error: y[i] - q_sa }
            })
            .collect())
    }
}

/// One-step transitions to audit, row-major.
#[derive(Debug, Clone, Copy)]
pub struct TransitionBatch<'a> {
    /// Observations `n × obs_dim`.
    pub obs: &'a [f32],
    /// Actions taken.
    pub actions: &'a [usize],
    /// Rewards.
    pub rewards: &'a [f32],
    /// Next observations `n × obs_dim` (the true final observation at an episode end).
    pub next_obs: &'a [f32],
    /// Termination flags (a truncated transition has `false`: it bootstraps).
    pub terminated: &'a [bool],
}

/// The learner's view of one transition.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionAudit {
    /// Online `Q(s, a)`.
    pub q_sa: f32,
    /// Online `Q(s, ·)`.
    pub q_values: Vec<f32>,
    /// `B(s')` (0-weighted in the target when terminated, but reported as computed).
    pub bootstrap: f32,
    /// `y = r + γ (1 − terminated) B(s')`.
    pub target: f32,
    /// `y − Q(s, a)`.
    pub td_error: f32,
}

/// `B(s')` for every row of `next_obs`: plain `max_a Q_eval(s', a)` or double-Q
/// `Q_eval(s', argmax_a Q_online(s', a))`, where `Q_eval` is the target net when there is one
/// and the online net otherwise.
fn bootstrap_values<Q: QNetwork>(
    online: &mut Q,
    target: Option<&mut Q>,
    double_q: bool,
    next_obs: &[f32],
    q_online: &mut [f32],
    q_eval: &mut [f32],
    out: &mut [f32],
) {
    let (a, n) = (online.n_actions(), out.len());
    match target {
        Some(t) => t.forward(next_obs, n, q_eval),
        None => online.forward(next_obs, n, q_eval),
    }
    if double_q {
        online.forward(next_obs, n, q_online);
        for (i, b) in out.iter_mut().enumerate() {
            *b = double_bootstrap(&q_online[i * a..(i + 1) * a], &q_eval[i * a..(i + 1) * a]);
        }
    } else {
        max_bootstraps(q_eval, a, out);
    }
}

/// `out[i] = max_a q[i, a]` for each row of `q` (`n_actions` wide).
fn max_bootstraps(q: &[f32], n_actions: usize, out: &mut [f32]) {
    for (b, row) in out.iter_mut().zip(q.chunks_exact(n_actions)) {
        *b = max_bootstrap(row);
    }
}

/// `y_i = R_i + γᵐ_i · (1 − terminated_i) · B_i`.
fn td_targets(batch: &Minibatch, bootstrap: &[f32], targets: &mut [f32]) {
    for (i, y) in targets.iter_mut().enumerate() {
        // Termination ends the return (no bootstrap); truncation (a time limit) keeps the
        // bootstrap: the replay sets `terminated` only for true terminal states.
        *y = gym::td_target(batch.rewards[i], batch.discounts[i], batch.terminated[i] != 0.0, bootstrap[i]);
    }
}

impl<Q: QNetwork + Clone> Dqn<Q> {
    /// A greedy policy over a copy of the online network.
    /// Noisy nets act with the mean weights here: greedy evaluation is of the mean network.
    pub fn greedy_policy(&self) -> GreedyPolicy<Q> {
        let mut net = self.online.clone();
        net.use_mean_weights();
        GreedyPolicy::new(net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use replay::replay::ReplayBuffer;

    fn small_config() -> DqnConfig {
        DqnConfig { hidden: vec![8], batch_size: 4, gamma: 0.9, ..DqnConfig::default() }
    }

    #[test]
    fn truncated_transition_bootstraps_terminated_does_not() {
        let mut dqn = Dqn::new(&small_config(), 2, 3, 7).unwrap();
        let (obs, next) = ([0.5f32, -0.5], [1.0f32, 2.0]);
        let audits = dqn
            .audit(&TransitionBatch {
                obs: &[obs, obs].concat(),
                actions: &[1, 1],
                rewards: &[0.25, 0.25],
                next_obs: &[next, next].concat(),
                terminated: &[false, true],
            })
            .unwrap();
        let (truncated, terminated) = (&audits[0], &audits[1]);
        // Same network, same s': the same bootstrap value, used only without termination.
        assert_eq!(truncated.bootstrap, terminated.bootstrap);
        assert!(truncated.bootstrap.abs() > 1e-3, "a non-trivial bootstrap to tell them apart");
        assert_eq!(terminated.target, 0.25);
        assert!((truncated.target - (0.25 + 0.9 * truncated.bootstrap)).abs() < 1e-6);
        // And the bootstrap is max over the target net's Q(s', ·).
        let mut q = [0.0f32; 3];
        dqn.target_mut().unwrap().forward(&next, 1, &mut q);
        assert_eq!(truncated.bootstrap, max_bootstrap(&q));
    }

    #[test]
    fn replay_truncation_and_termination_give_different_update_targets() {
        // The same transition stored once ending by truncation, once by termination.
        let mut targets = Vec::new();
        for terminated in [false, true] {
            let mut dqn = Dqn::new(&small_config(), 2, 3, 7).unwrap();
            let mut replay = ReplayBuffer::new(8, 2);
            replay.push(&[0.5, -0.5], 1, 0.25, &[1.0, 2.0], terminated, !terminated).unwrap();
            dqn.update(&replay, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
            targets.push(dqn.targets[0]);
            assert!(dqn.targets.iter().all(|&y| y == dqn.targets[0]), "one stored transition");
        }
        assert_eq!(targets[1], 0.25);
        assert!((targets[0] - 0.25).abs() > 1e-3, "truncated target includes γ·B(s'): {targets:?}");
    }

    use rand::SeedableRng;

    #[test]
    fn hard_sync_counts_env_steps() {
        let config = DqnConfig { target: TargetConfig::Hard { period: 5 }, ..small_config() };
        let mut dqn = Dqn::new(&config, 2, 3, 1).unwrap();
        let mut replay = ReplayBuffer::new(8, 2);
        replay.push(&[0.0, 1.0], 0, 1.0, &[1.0, 0.0], false, false).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        dqn.update(&replay, &mut rng);
        let before = dqn.target().unwrap().parameters();
        dqn.after_env_step(4);
        assert_eq!(dqn.target().unwrap().parameters(), before, "no copy at step 4");
        dqn.after_env_step(5);
        assert_eq!(dqn.target().unwrap().parameters(), dqn.online().parameters(), "copy at step 5");
    }

    #[test]
    fn double_q_audit_uses_online_argmax() {
        let config = DqnConfig { double_q: true, ..small_config() };
        let mut dqn = Dqn::new(&config, 2, 3, 3).unwrap();
        // Make online and target differ.
        let spec = mlp_spec(&config, 2, 3);
        *dqn.target_mut().unwrap() = MlpQNetwork::new(&spec, 99);
        let next = [0.3f32, 0.7];
        let (mut qo, mut qt) = ([0.0f32; 3], [0.0f32; 3]);
        dqn.online_mut().forward(&next, 1, &mut qo);
        dqn.target_mut().unwrap().forward(&next, 1, &mut qt);
        let audit = dqn
            .audit(&TransitionBatch {
                obs: &next,
                actions: &[0],
                rewards: &[0.0],
                next_obs: &next,
                terminated: &[false],
            })
            .unwrap();
        assert_eq!(audit[0].bootstrap, qt[argmax(&qo)]);
        assert_eq!(audit[0].q_values, qo.to_vec());
    }
}
