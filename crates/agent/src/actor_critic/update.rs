//! One actor-critic update with DDPG's, TD3's and SAC's mechanisms as switches.
//!
//! Why one path: with `twin_critics`, `smoothing`, `policy_delay` and the actor kind taken
//! from [`Mechanisms`], DDPG, TD3 and SAC are the same six steps, so an ablation changes one
//! switch and nothing else. One gradient step:
//!
//! 1. sample a minibatch (the shared replay sampler, n-step returns);
//! 2. next actions: the target actor's `tanh(f(s′))`, plus clipped noise `clip(σ·N, ±c)` and
//!    clipped to the box with smoothing (TD3); SAC: a sample `a′ ~ π(·|s′)` of the online
//!    actor with its `log π(a′|s′)` (SAC keeps no target actor);
//! 3. bootstrap `B = min_i Q′_i(s′, a′)` over the target critics (one critic: `Q′`), SAC
//!    `− α log π(a′|s′)`; target `y = R + γᵐ (1 − terminated) B`;
//! 4. each critic: one MSE step toward `y`;
//! 5. every `policy_delay` critic steps: the actor ascends `Q_1(s, π(s))` (deterministic; TD3
//!    uses the first critic, as the paper) or descends `α log π(a|s) − min_i Q_i(s, a)` with
//!    `a` reparameterised (SAC); with a learned temperature, `log α` descends
//!    `−log α · mean(log π + H̄)`, so α grows while the entropy is below the target;
//! 6. at the same cadence, Polyak `θ′ ← τθ + (1 − τ)θ′` of every target network.
//!
//! All randomness of an update (sampling, smoothing noise, SAC's ε) comes from the one
//! generator passed in, in that order, so an update is a function of the learner state and
//! the generator's position.

use super::config::{ContinuousConfig, Mechanisms, PolicyKind};
use super::nets::{Actor, ActorKind, Critic, Trainable, flatten_like};
use crate::error::AgentError;
use crate::seeding::derive_seed;
use nn::adam::Adam;
use nn::init::standard_normal;
use nn::mlp::polyak_update;
use nn::tensors::{TensorReader, TensorWriter};
use rand::Rng;
use replay::continuous::ContinuousReplay;
use replay::continuous::check_action;
use replay::replay::Minibatch;

/// What one gradient step measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContinuousUpdateStats {
    /// Mean over the critics of their MSE loss (before the step).
    pub critic_loss: f32,
    /// Mean `Q_1(s, a)` of the batch's stored actions.
    pub mean_q: f32,
    /// Gradient norm of the first critic before clipping.
    pub critic_grad_norm: f32,
    /// The actor's loss when this step updated it (`−mean Q_1(s, π(s))`; SAC
    /// `mean(α log π − min Q)`).
    pub actor_loss: Option<f32>,
    /// α used in this step's targets (0 for deterministic actors).
    pub alpha: f32,
    /// SAC: `−mean log π(a|s)` of the actor's samples on the batch (the entropy estimate the
    /// temperature is driven by).
    pub entropy: Option<f32>,
    /// Critic gradient steps so far, this one included.
    pub gradient_step: u64,
}

/// The learner's view of one transition (see the spec's continuous record).
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousAudit {
    /// Each online critic's `Q_i(s, a)` of the taken action (`online_q` is the first).
    pub q: Vec<f32>,
    /// The next action the bootstrap used (TD3: the smoothed target action; SAC: a sample).
    pub next_action: Vec<f32>,
    /// `B`: the smaller target critic at `next_action` (one critic: that critic), SAC minus
    /// `α log π(next_action|s′)`.
    pub bootstrap: f32,
    /// `y = r + γ (1 − terminated) B`.
    pub target: f32,
    /// `y − Q_1(s, a)`.
    pub td_error: f32,
}

/// Scratch for the bootstrap of `n` next observations.
#[derive(Debug, Clone)]
pub(super) struct BootstrapScratch {
    next_actions: Vec<f32>,
    next_log_probs: Vec<f32>,
    eps: Vec<f32>,
    q_next: Vec<Vec<f32>>,
    bootstrap: Vec<f32>,
}

impl BootstrapScratch {
    fn new(n: usize, action_dim: usize, n_critics: usize) -> Self {
        Self {
            next_actions: vec![0.0; n * action_dim],
            next_log_probs: vec![0.0; n],
            eps: vec![0.0; n * action_dim],
            q_next: vec![vec![0.0; n]; n_critics],
            bootstrap: vec![0.0; n],
        }
    }
}

/// DDPG, TD3 or SAC (see the module docs).
#[derive(Debug, Clone)]
pub struct ActorCritic {
    pub(super) config: ContinuousConfig,
    pub(super) mech: Mechanisms,
    pub(super) obs_dim: usize,
    pub(super) action_dim: usize,
    pub(super) actor: Actor,
    pub(super) actor_target: Option<Actor>,
    pub(super) critics: Vec<Critic>,
    pub(super) critic_targets: Vec<Critic>,
    pub(super) log_alpha: f32,
    pub(super) alpha_adam: Adam,
    pub(super) batch: Minibatch,
    pub(super) actions: Vec<f32>,
    pub(super) boot: BootstrapScratch,
    pub(super) targets: Vec<f32>,
    pub(super) td_errors: Vec<Vec<f32>>,
    pub(super) pi_actions: Vec<f32>,
    pub(super) pi_log_probs: Vec<f32>,
    pub(super) pi_eps: Vec<f32>,
    pub(super) q_pi: Vec<Vec<f32>>,
    pub(super) weights: Vec<Vec<f32>>,
    pub(super) dq_da: Vec<f32>,
    pub(super) dl_da: Vec<f32>,
    pub(super) dl_dlogp: Vec<f32>,
    pub(super) gradient_steps: u64,
}

fn nonzero(what: &str, n: usize) -> Result<(), AgentError> {
    if n == 0 { Err(AgentError::shape(format!("{what} (must be > 0)"), 1, 0)) } else { Ok(()) }
}

impl ActorCritic {
    /// A learner with fresh networks drawn from `init_seed` (one derived stream per network);
    /// each target starts as a copy of its online network.
    pub fn new(
        config: &ContinuousConfig,
        obs_dim: usize,
        action_dim: usize,
        init_seed: u64,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        nonzero("obs_dim", obs_dim)?;
        nonzero("action_dim", action_dim)?;
        if !config.obs_scale.is_empty() && config.obs_scale.len() != obs_dim {
            return Err(AgentError::shape(
                "obs_scale (one multiplier per observation value)",
                obs_dim,
                config.obs_scale.len(),
            ));
        }
        let mech = config.mechanisms(action_dim);
        let (b, eps, scale) = (config.batch_size, config.adam_eps as f32, &config.obs_scale[..]);
        let kind = match mech.policy {
            PolicyKind::Deterministic { .. } => ActorKind::Deterministic,
            PolicyKind::Gaussian { log_std_min, log_std_max, .. } => {
                ActorKind::Gaussian { log_std_min, log_std_max }
            }
        };
        let actor_lr = config.actor_lr as f32;
        let actor = Actor::new(
            kind,
            obs_dim,
            action_dim,
            &config.actor_hidden,
            actor_lr,
            eps,
            b,
            scale,
            derive_seed(init_seed, 0),
        );
        let actor_target = (kind == ActorKind::Deterministic).then(|| actor.clone());
        let n_critics = if mech.twin_critics { 2 } else { 1 };
        let critics: Vec<Critic> = (0..n_critics)
            .map(|i| {
                Critic::with_trunk(
                    obs_dim,
                    action_dim,
                    &config.critic_hidden,
                    config.critic_lr as f32,
                    eps,
                    b,
                    scale,
                    derive_seed(init_seed, 1 + i as u64),
                    nn::mlp::TrunkOptions { layer_norm: config.layer_norm, noisy_sigma0: None },
                )
            })
            .collect();
        let (log_alpha, alpha_lr) = match mech.policy {
            PolicyKind::Gaussian { alpha, alpha_lr, .. } => (alpha.ln(), alpha_lr),
            PolicyKind::Deterministic { .. } => (f32::NEG_INFINITY, 1e-3),
        };
        Ok(Self {
            critic_targets: critics.clone(),
            critics,
            log_alpha,
            alpha_adam: Adam::new(1, alpha_lr, eps),
            batch: Minibatch::new(b, obs_dim),
            actions: vec![0.0; b * action_dim],
            boot: BootstrapScratch::new(b, action_dim, n_critics),
            targets: vec![0.0; b],
            td_errors: vec![vec![0.0; b]; n_critics],
            pi_actions: vec![0.0; b * action_dim],
            pi_log_probs: vec![0.0; b],
            pi_eps: vec![0.0; b * action_dim],
            q_pi: vec![vec![0.0; b]; n_critics],
            weights: vec![vec![0.0; b]; n_critics],
            dq_da: vec![0.0; b * action_dim],
            dl_da: vec![0.0; b * action_dim],
            dl_dlogp: vec![0.0; b],
            gradient_steps: 0,
            config: config.clone(),
            mech,
            obs_dim,
            action_dim,
            actor,
            actor_target,
        })
    }

    /// The config.
    pub fn config(&self) -> &ContinuousConfig {
        &self.config
    }

    /// The resolved switches.
    pub fn mechanisms(&self) -> Mechanisms {
        self.mech
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// The online actor.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The online actor, mutable.
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.actor
    }

    /// The online critics (one or two).
    pub fn critics(&self) -> &[Critic] {
        &self.critics
    }

    /// The online critics, mutable.
    pub fn critics_mut(&mut self) -> &mut [Critic] {
        &mut self.critics
    }

    /// The entropy temperature α (0 for deterministic actors).
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Critic gradient steps taken.
    pub fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }

    /// TD errors `y − Q_1(s, a)` of the last update's minibatch.
    pub fn last_td_errors(&self) -> &[f32] {
        &self.td_errors[0]
    }

    /// The last update's minibatch, its stored actions (`batch × action_dim`) and targets `y`.
    pub fn last_batch(&self) -> (&Minibatch, &[f32], &[f32]) {
        (&self.batch, &self.actions, &self.targets)
    }

    fn check_obs(&self, what: &str, obs: &[f32], n: usize) -> Result<(), AgentError> {
        if obs.len() != n * self.obs_dim {
            return Err(AgentError::shape(what, n * self.obs_dim, obs.len()));
        }
        Ok(())
    }

    /// The deterministic action for one observation: `tanh(f(s))`; SAC: the mean action
    /// `tanh(μ(s))`. What evaluation uses.
    pub fn greedy_action(&mut self, obs: &[f32]) -> Result<Vec<f32>, AgentError> {
        self.check_obs("greedy_action obs", obs, 1)?;
        let mut a = vec![0.0; self.action_dim];
        self.actor.mean_action(obs, 1, &mut a);
        Ok(a)
    }

    /// The collecting action for one observation into `out`: the deterministic action plus
    /// `N(0, σ²)` exploration noise, clipped to the box; SAC: a sample of the policy.
    pub fn explore_action<R: Rng>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        out: &mut [f32],
    ) -> Result<(), AgentError> {
        self.check_obs("explore_action obs", obs, 1)?;
        if out.len() != self.action_dim {
            return Err(AgentError::shape("explore_action out", self.action_dim, out.len()));
        }
        explore_with(&mut self.actor, self.mech.policy, obs, rng, out);
        Ok(())
    }

    /// True when the buffer holds a transition to sample.
    pub fn can_update(&self, replay: &ContinuousReplay) -> bool {
        !replay.is_empty()
    }

    /// One gradient step (see the module docs). Call only when [`ActorCritic::can_update`].
    pub fn update<R: Rng>(&mut self, replay: &ContinuousReplay, rng: &mut R) -> ContinuousUpdateStats {
        let b = self.config.batch_size;
        let k = self.action_dim;
        // 1. Minibatch.
        replay.sample_into(rng, self.config.n_step, self.config.gamma, &mut self.batch, &mut self.actions);
        // 2–3. Bootstrap and targets.
        let alpha = self.alpha_in_targets();
        bootstrap(
            &mut self.actor,
            self.actor_target.as_mut(),
            &mut self.critic_targets,
            &self.mech,
            alpha,
            &self.batch.next_obs,
            b,
            rng,
            &mut self.boot,
        );
        for i in 0..b {
            let cont = self.batch.discounts[i] * (1.0 - self.batch.terminated[i]);
            self.targets[i] = self.batch.rewards[i] + cont * self.boot.bootstrap[i];
        }
        // 4. Critic steps.
        let (clip, critic_lr) = (self.config.max_grad_norm as f32, self.config.critic_lr as f32);
        let mut stats = ContinuousUpdateStats { alpha, ..ContinuousUpdateStats::default() };
        let n_critics = self.critics.len();
        for (i, (critic, td)) in self.critics.iter_mut().zip(&mut self.td_errors).enumerate() {
            let (loss, mean_q, norm) =
                critic.fit(&self.batch.obs, &self.actions, &self.targets, td, critic_lr, clip);
            stats.critic_loss += loss / n_critics as f32;
            if i == 0 {
                stats.mean_q = mean_q;
                stats.critic_grad_norm = norm;
            }
        }
        self.gradient_steps += 1;
        stats.gradient_step = self.gradient_steps;
        if !self.gradient_steps.is_multiple_of(self.mech.policy_delay) {
            return stats;
        }
        // 5. Actor (and temperature) step.
        let inv_b = 1.0 / b as f32;
        let actor_lr = self.config.actor_lr as f32;
        match self.mech.policy {
            PolicyKind::Deterministic { .. } => {
                self.actor.mean_action(&self.batch.obs, b, &mut self.pi_actions);
                let critic = &mut self.critics[0];
                critic.values(&self.batch.obs, &self.pi_actions, b, &mut self.q_pi[0]);
                self.weights[0].fill(-inv_b);
                critic.action_gradient(&self.weights[0], &mut self.dl_da);
                self.actor.backward_deterministic(b, &self.dl_da);
                self.actor.step(actor_lr, clip);
                stats.actor_loss = Some(-mean(&self.q_pi[0]));
            }
            PolicyKind::Gaussian { learn_alpha, target_entropy, .. } => {
                for e in &mut self.pi_eps {
                    *e = standard_normal(rng);
                }
                self.actor.sample(
                    &self.batch.obs,
                    b,
                    &self.pi_eps,
                    &mut self.pi_actions,
                    &mut self.pi_log_probs,
                );
                for (critic, q) in self.critics.iter_mut().zip(&mut self.q_pi) {
                    critic.values(&self.batch.obs, &self.pi_actions, b, q);
                }
                // ∂(−min_i Q_i)/∂a flows into the smaller critic of each row (ties: the first).
                let mut loss = 0.0f64;
                for r in 0..b {
                    let pick = if n_critics == 2 && self.q_pi[1][r] < self.q_pi[0][r] { 1 } else { 0 };
                    for (c, w) in self.weights.iter_mut().enumerate() {
                        w[r] = if c == pick { -inv_b } else { 0.0 };
                    }
                    loss += f64::from(alpha * self.pi_log_probs[r] - self.q_pi[pick][r]);
                }
                self.dl_da.fill(0.0);
                for (critic, w) in self.critics.iter_mut().zip(&self.weights) {
                    critic.action_gradient(w, &mut self.dq_da);
                    for (g, &x) in self.dl_da.iter_mut().zip(&self.dq_da) {
                        *g += x;
                    }
                }
                self.dl_dlogp.fill(alpha * inv_b);
                self.actor.backward_gaussian(b, &self.pi_eps, &self.dl_da, &self.dl_dlogp);
                self.actor.step(actor_lr, clip);
                let mean_log_prob = mean(&self.pi_log_probs);
                stats.actor_loss = Some((loss / b as f64) as f32);
                stats.entropy = Some(-mean_log_prob);
                if learn_alpha {
                    // J(log α) = −log α · mean(log π + H̄): its gradient is −mean(log π + H̄).
                    let grad = -(mean_log_prob + target_entropy);
                    let mut p = [self.log_alpha];
                    self.alpha_adam.step(&mut p, &[grad]);
                    self.log_alpha = p[0];
                }
            }
        }
        // 6. Targets.
        let tau = self.config.tau as f32;
        for (t, o) in self.critic_targets.iter_mut().zip(&self.critics) {
            polyak_update(t.net_mut().mlp.params_mut(), o.net().mlp.params(), tau);
        }
        if let Some(t) = self.actor_target.as_mut() {
            polyak_update(t.net_mut().mlp.params_mut(), self.actor.net().mlp.params(), tau);
        }
        debug_assert_eq!(self.pi_actions.len(), b * k);
        stats
    }

    /// α as the targets use it: `exp(log α)` for SAC, 0 for deterministic actors.
    fn alpha_in_targets(&self) -> f32 {
        match self.mech.policy {
            PolicyKind::Gaussian { .. } => self.log_alpha.exp(),
            PolicyKind::Deterministic { .. } => 0.0,
        }
    }

    /// Each online critic's `Q_i(s, a)` for `n` rows (`obs` `n × obs_dim`, `actions`
    /// `n × action_dim`); a wrong length or a non-finite action is an error naming it.
    pub fn critic_values(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        n: usize,
    ) -> Result<Vec<Vec<f32>>, AgentError> {
        self.check_obs("critic_values obs", obs, n)?;
        if actions.len() != n * self.action_dim {
            return Err(AgentError::shape("critic_values actions", n * self.action_dim, actions.len()));
        }
        for row in actions.chunks_exact(self.action_dim) {
            check_action("critic_values", row, self.action_dim)?;
        }
        Ok(self
            .critics
            .iter_mut()
            .map(|c| {
                let mut q = vec![0.0; n];
                c.values(obs, actions, n, &mut q);
                q
            })
            .collect())
    }

    /// For one-step transitions, everything the update would compute, by the very bootstrap
    /// function it uses (with its randomness — smoothing noise, SAC's next-action sample —
    /// drawn from `rng`): critic values, next action, `B`, `y`, `y − Q_1`. For audit records.
    #[allow(clippy::too_many_arguments)]
    pub fn audit<R: Rng>(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rewards: &[f32],
        next_obs: &[f32],
        terminated: &[bool],
        rng: &mut R,
    ) -> Result<Vec<ContinuousAudit>, AgentError> {
        let n = rewards.len();
        self.check_obs("audit next_obs", next_obs, n)?;
        if terminated.len() != n {
            return Err(AgentError::shape("audit terminated", n, terminated.len()));
        }
        let q = self.critic_values(obs, actions, n)?;
        let mut scratch = BootstrapScratch::new(n, self.action_dim, self.critics.len());
        let alpha = self.alpha_in_targets();
        bootstrap(
            &mut self.actor,
            self.actor_target.as_mut(),
            &mut self.critic_targets,
            &self.mech,
            alpha,
            next_obs,
            n,
            rng,
            &mut scratch,
        );
        let (k, gamma) = (self.action_dim, self.config.gamma as f32);
        Ok((0..n)
            .map(|i| {
                let boot = scratch.bootstrap[i];
                let target = rewards[i] + if terminated[i] { 0.0 } else { gamma * boot };
                ContinuousAudit {
                    q: q.iter().map(|qc| qc[i]).collect(),
                    next_action: scratch.next_actions[i * k..(i + 1) * k].to_vec(),
                    bootstrap: boot,
                    target,
                    td_error: target - q[0][i],
                }
            })
            .collect())
    }

    /// `(prefix, network)` of every network in file order: `actor/`, `actor_target/` (deterministic
    /// actors), `critic0/`, `critic1/` (twins), `critic0_target/`, …
    fn networks(&self) -> Vec<(String, &Trainable)> {
        let mut out = vec![("actor/".to_string(), self.actor.net())];
        if let Some(t) = &self.actor_target {
            out.push(("actor_target/".to_string(), t.net()));
        }
        for (i, c) in self.critics.iter().enumerate() {
            out.push((format!("critic{i}/"), c.net()));
        }
        for (i, c) in self.critic_targets.iter().enumerate() {
            out.push((format!("critic{i}_target/"), c.net()));
        }
        out
    }

    fn networks_mut(&mut self) -> Vec<(String, &mut Trainable)> {
        let mut out = vec![("actor/".to_string(), self.actor.net_mut())];
        if let Some(t) = self.actor_target.as_mut() {
            out.push(("actor_target/".to_string(), t.net_mut()));
        }
        for (i, c) in self.critics.iter_mut().enumerate() {
            out.push((format!("critic{i}/"), c.net_mut()));
        }
        for (i, c) in self.critic_targets.iter_mut().enumerate() {
            out.push((format!("critic{i}_target/"), c.net_mut()));
        }
        out
    }

    /// Writes every network's parameters and `log_alpha` (SAC).
    pub(crate) fn write_networks(&self, w: &mut TensorWriter) {
        for (prefix, net) in self.networks() {
            w.named(&prefix, &net.parameters(""));
        }
        if matches!(self.mech.policy, PolicyKind::Gaussian { .. }) {
            w.f32("log_alpha", vec![1], &[self.log_alpha]);
        }
    }

    /// Reads what [`ActorCritic::write_networks`] wrote; a missing or misshapen tensor is an
    /// error naming it.
    pub(crate) fn read_networks(&mut self, r: &TensorReader<'_>) -> Result<(), AgentError> {
        let gaussian = matches!(self.mech.policy, PolicyKind::Gaussian { .. });
        for (prefix, net) in self.networks_mut() {
            let tensors = r.named_like(&prefix, &net.parameters(""))?;
            let flat = flatten_like(&net.mlp, &tensors)?;
            net.mlp.params_mut().copy_from_slice(&flat);
        }
        if gaussian {
            self.log_alpha = r.f32("log_alpha", &[1])?[0];
        }
        Ok(())
    }

    /// Writes the online networks' Adam moments (`optim/actor/…`, `optim/critic0/…`) and the
    /// temperature's; returns the step counts in that order (the temperature's last).
    pub(crate) fn write_optimizers(&self, w: &mut TensorWriter) -> Vec<u64> {
        let mut steps = Vec::new();
        for (prefix, net) in self.networks().into_iter().filter(|(p, _)| !p.contains("_target")) {
            w.named(&format!("optim/{prefix}"), &net.optimizer_tensors(""));
            steps.push(net.adam.step_count());
        }
        w.f32("optim/log_alpha/adam_m", vec![1], self.alpha_adam.first_moment());
        w.f32("optim/log_alpha/adam_v", vec![1], self.alpha_adam.second_moment());
        steps.push(self.alpha_adam.step_count());
        steps
    }

    /// Reads what [`ActorCritic::write_optimizers`] wrote, with its step counts.
    pub(crate) fn read_optimizers(&mut self, r: &TensorReader<'_>, steps: &[u64]) -> Result<(), AgentError> {
        let mut nets: Vec<(String, &mut Trainable)> =
            self.networks_mut().into_iter().filter(|(p, _)| !p.contains("_target")).collect();
        if steps.len() != nets.len() + 1 {
            return Err(AgentError::Metadata(format!(
                "{} optimizer step counts, expected {}",
                steps.len(),
                nets.len() + 1
            )));
        }
        for ((prefix, net), &step) in nets.iter_mut().zip(steps) {
            let like = net.optimizer_tensors("");
            let tensors = r.named_like(&format!("optim/{prefix}"), &like)?;
            let half = tensors.len() / 2;
            let m = flatten_like(&net.mlp, &tensors[..half])?;
            let v = flatten_like(&net.mlp, &tensors[half..])?;
            if !net.adam.set_state(step, &m, &v) {
                return Err(AgentError::Metadata(format!(
                    "optim/{prefix}: Adam moments have the wrong length"
                )));
            }
        }
        let m = r.f32("optim/log_alpha/adam_m", &[1])?;
        let v = r.f32("optim/log_alpha/adam_v", &[1])?;
        self.alpha_adam.set_state(steps[steps.len() - 1], &m, &v);
        Ok(())
    }

    pub(crate) fn set_gradient_steps(&mut self, n: u64) {
        self.gradient_steps = n;
    }

    /// FLOPs (GEMM only) of `policy_delay` consecutive updates, the cycle after which the
    /// work repeats: target actor (or SAC actor) forward on s′, target critic forwards, critic
    /// forward + backward per critic, then once per cycle the actor forward on s, the critic
    /// forwards on (s, π(s)) and input gradients (TD3: the first critic; SAC: each), the actor
    /// backward.
    pub fn cycle_flops(&self) -> u64 {
        let b = self.config.batch_size;
        let actor = &self.actor.net().mlp;
        let critic = &self.critics[0].net().mlp;
        let n = self.critics.len() as u64;
        let per_update =
            actor.forward_flops(b) + n * (2 * critic.forward_flops(b) + critic.backward_flops(b));
        let actor_critics = match self.mech.policy {
            PolicyKind::Deterministic { .. } => 1,
            PolicyKind::Gaussian { .. } => n,
        };
        let actor_part = actor.forward_flops(b)
            + actor_critics * (critic.forward_flops(b) + critic.input_gradient_flops(b))
            + actor.backward_flops(b);
        self.mech.policy_delay * per_update + actor_part
    }
}

/// The collecting action of `actor` under `policy` for one checked observation (one home for
/// the learner and its pipelined copy).
pub(super) fn explore_with<R: Rng>(
    actor: &mut Actor,
    policy: PolicyKind,
    obs: &[f32],
    rng: &mut R,
    out: &mut [f32],
) {
    match policy {
        PolicyKind::Deterministic { exploration_noise } => {
            actor.mean_action(obs, 1, out);
            for a in out.iter_mut() {
                *a = (*a + exploration_noise * standard_normal(rng)).clamp(-1.0, 1.0);
            }
        }
        PolicyKind::Gaussian { .. } => {
            let eps: Vec<f32> = (0..actor.action_dim()).map(|_| standard_normal(rng)).collect();
            let mut lp = [0.0];
            actor.sample(obs, 1, &eps, out, &mut lp);
        }
    }
}

/// What the pipelined collector acts with: a copy of the online actor.
#[derive(Debug, Clone)]
pub struct ContinuousActing {
    pub(super) actor: Actor,
    pub(super) policy: PolicyKind,
}

fn mean(x: &[f32]) -> f32 {
    (x.iter().map(|&v| f64::from(v)).sum::<f64>() / x.len().max(1) as f64) as f32
}

/// Steps 2–3 of the update for `n` next observations: next actions and `B` into `s`.
#[allow(clippy::too_many_arguments)]
fn bootstrap<R: Rng>(
    actor: &mut Actor,
    actor_target: Option<&mut Actor>,
    critic_targets: &mut [Critic],
    mech: &Mechanisms,
    alpha: f32,
    next_obs: &[f32],
    n: usize,
    rng: &mut R,
    s: &mut BootstrapScratch,
) {
    match (mech.policy, actor_target) {
        (PolicyKind::Deterministic { .. }, Some(target)) => {
            target.mean_action(next_obs, n, &mut s.next_actions);
            if let Some((sigma, clip)) = mech.smoothing {
                for a in &mut s.next_actions {
                    let noise = (sigma * standard_normal(rng)).clamp(-clip, clip);
                    *a = (*a + noise).clamp(-1.0, 1.0);
                }
            }
            s.next_log_probs.fill(0.0);
        }
        _ => {
            for e in &mut s.eps {
                *e = standard_normal(rng);
            }
            actor.sample(next_obs, n, &s.eps, &mut s.next_actions, &mut s.next_log_probs);
        }
    }
    for (critic, q) in critic_targets.iter_mut().zip(&mut s.q_next) {
        critic.values(next_obs, &s.next_actions, n, q);
    }
    for i in 0..n {
        let q_min = s.q_next.iter().map(|q| q[i]).fold(f32::INFINITY, f32::min);
        s.bootstrap[i] = q_min - alpha * s.next_log_probs[i];
    }
}

/// The greedy actor as a policy (training-time evaluation): the deterministic action, SAC's
/// mean action. An observation of the wrong length is an error, not a panic.
impl gym::Policy for ActorCritic {
    fn act(&mut self, obs: &[f32]) -> Result<gym::Action, String> {
        self.greedy_action(obs).map(gym::Action::Vector).map_err(|e| e.to_string())
    }

    fn name(&self) -> &str {
        self.config.algorithm.name()
    }
}
