//! The DQN learner: one gradient step reads top to bottom like CleanRL's `dqn.py`.
//!
//! Why one struct: the update needs the online net, the target net, the minibatch buffers and
//! the gradient-step counter together; the trainer decides *when* to call it, this module *what*
//! one update is. Everything is preallocated at construction (no allocation per update). The
//! matrix products may use several threads (matrixmultiply splits the rows of each product, so
//! every sum keeps its order), and the network's products and elementwise passes run as two
//! fixed parts that a helper thread may take ([`crate::parallel`]): results do not depend on the
//! thread count or on who helped (tested).
//!
//! Target-network synchronisation:
//! - `target.kind = "hard"`: copy every `period` **environment** steps ([`Dqn::after_env_step`],
//!   SB3's `target_update_interval`), independently of how many gradient steps happened.
//! - `target.kind = "polyak"`: `θ⁻ ← τθ + (1 − τ)θ⁻` after every gradient step (in [`Dqn::update`]).
//! - `target.kind = "none"`: targets bootstrap from the online net itself.

use crate::bellman::{double_bootstrap, max_bootstrap};
use crate::config::{DqnConfig, TargetConfig};
use crate::error::AgentError;
use crate::mlp::{MlpQNetwork, MlpSpec};
use crate::qnet::{QNetwork, TdSettings, argmax};
use crate::replay::{Minibatch, ReplayBuffer};
use rand::Rng;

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
    config: DqnConfig,
    online: Q,
    target: Option<Q>,
    batch: Minibatch,
    q_next_online: Vec<f32>,
    q_next_target: Vec<f32>,
    bootstrap: Vec<f32>,
    targets: Vec<f32>,
    td_errors: Vec<f32>,
    gradient_steps: u64,
    /// Environment steps taken so far (from [`Dqn::after_env_step`]): the learning-rate clock.
    env_steps: u64,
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
        crate::qnet::argmax(row)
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
        if !config.obs_scale.is_empty() && config.obs_scale.len() != obs_dim {
            return Err(AgentError::shape(
                "obs_scale (one multiplier per observation value)",
                obs_dim,
                config.obs_scale.len(),
            ));
        }
        let online = MlpQNetwork::new(&mlp_spec(config, obs_dim, n_actions), init_seed);
        let target = online.clone();
        Ok(Self::from_networks(config, online, target))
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
            online,
            target,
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
        // 1. Sample a minibatch: uniform with replacement, or the most recent batch without replay.
        if self.config.replay.enabled {
            replay.sample_into(rng, n_step, gamma, &mut self.batch);
        } else {
            replay.recent_into(n_step, gamma, &mut self.batch);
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
        // 3. TD target y = R + γᵐ · (1 − terminated) · B(s').
        td_targets(&self.batch, &self.bootstrap, &mut self.targets);
        // 4. Loss on Q(s, a) − y, backward, global-norm clip, Adam step.
        let settings = TdSettings {
            loss: self.config.loss,
            max_grad_norm: self.config.max_grad_norm as f32,
            lr: self.config.lr_at(self.env_steps) as f32,
        };
        let (obs, actions) = (&self.batch.obs, &self.batch.actions);
        let step = if paired {
            self.online.td_step_after_forward(obs, actions, &self.targets, &settings, &mut self.td_errors)
        } else {
            self.online.td_step(obs, actions, &self.targets, &settings, &mut self.td_errors)
        };
        self.gradient_steps += 1;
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

/// Greedy evaluation policy over a Q-network.
#[derive(Debug, Clone)]
pub struct GreedyPolicy<Q: QNetwork = MlpQNetwork> {
    net: Q,
    q: Vec<f32>,
}

impl<Q: QNetwork> GreedyPolicy<Q> {
    /// Acts greedily with `net`.
    pub fn new(net: Q) -> Self {
        let q = vec![0.0; net.n_actions()];
        Self { net, q }
    }

    /// Q-values of the last observation acted on.
    pub fn last_q_values(&self) -> &[f32] {
        &self.q
    }

    /// The network.
    pub fn network(&self) -> &Q {
        &self.net
    }
}

impl<Q: QNetwork + Clone> Dqn<Q> {
    /// A greedy policy over a copy of the online network.
    pub fn greedy_policy(&self) -> GreedyPolicy<Q> {
        GreedyPolicy::new(self.online.clone())
    }
}

impl<Q: QNetwork> gym::Policy for GreedyPolicy<Q> {
    /// `argmax_a Q(obs, a)`. The observation must have the network's length (it is a
    /// programming error otherwise, checked by an assert).
    fn act(&mut self, obs: &[f32]) -> usize {
        self.net.forward(obs, 1, &mut self.q);
        argmax(&self.q)
    }

    fn name(&self) -> &str {
        "dqn"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::ReplayBuffer;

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
