//! The critic Q(s, a) and the two actors on the shared [`Mlp`] backend.
//!
//! Why these shapes: the critic takes the action as input (`[obs · scale, a] → hidden → 1`),
//! so the actor's objective can be differentiated through it: [`Critic::action_gradient`]
//! backpropagates to the input and keeps the action columns. The deterministic actor is
//! `a = tanh(f(s))`, bounded to the box by construction. SAC's actor outputs `μ` and a raw
//! `r` per action dimension; `log σ = lo + ½(hi − lo)(tanh r + 1)` stays in `[lo, hi]` smoothly
//! (a hard clamp would zero the gradient outside), `u = μ + σ ε` (reparameterised with
//! `ε ~ N(0, I)`), `a = tanh u`, and
//! `log π(a|s) = Σ_j [−½ε_j² − log σ_j − ½ log 2π − log(1 − tanh² u_j)]` with
//! `log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u))`, finite for every `u` (the naive form
//! is `log 0` once `tanh u` rounds to ±1).
//!
//! The formulas' derivatives live next to them ([`squashed_gaussian_backward`]), and the
//! gradient tests check them against f64 finite differences.

use crate::error::AgentError;
use crate::nets::qnet::NamedTensor;
use nn::adam::{Adam, clip_by_global_norm};
use nn::loss::Loss;
use nn::mlp::{Activations, Mlp};

/// `½ log 2π`.
const HALF_LOG_TAU: f32 = 0.918_938_5;

/// `log(1 − tanh² u)`, stable for large |u|: `2 (log 2 − u − softplus(−2u))`, with
/// `softplus(x) = max(x, 0) + log1p(e^{−|x|})`.
pub fn log_one_minus_tanh_sq(u: f32) -> f32 {
    let x = -2.0 * u;
    let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
    2.0 * (std::f32::consts::LN_2 - u - softplus)
}

/// `(log σ, d log σ / d r)` of the smooth squashing of a raw output `r` into `[lo, hi]`.
pub fn squash_log_std(r: f32, lo: f32, hi: f32) -> (f32, f32) {
    let t = r.tanh();
    (lo + 0.5 * (hi - lo) * (t + 1.0), 0.5 * (hi - lo) * (1.0 - t * t))
}

/// One sampled dimension of the squashed Gaussian: `(a, u, σ, log π contribution)` from the
/// mean `mu`, the raw log-σ output `r` and the noise `eps`.
pub fn squashed_gaussian(mu: f32, r: f32, eps: f32, lo: f32, hi: f32) -> (f32, f32, f32, f32) {
    let (log_std, _) = squash_log_std(r, lo, hi);
    let std = log_std.exp();
    let u = mu + std * eps;
    let log_prob = -0.5 * eps * eps - log_std - HALF_LOG_TAU - log_one_minus_tanh_sq(u);
    (u.tanh(), u, std, log_prob)
}

/// Gradient of a loss `L(a, log π)` with respect to `(μ, r)` of one dimension, given
/// `g_a = ∂L/∂a` and `g_logp = ∂L/∂log π` (ε held fixed: the reparameterisation):
/// `∂L/∂u = g_a (1 − a²) + 2 g_logp tanh u`, `∂L/∂μ = ∂L/∂u`,
/// `∂L/∂r = (∂L/∂u · σ ε − g_logp) · d log σ/d r`.
#[allow(clippy::too_many_arguments)]
pub fn squashed_gaussian_backward(
    mu: f32,
    r: f32,
    eps: f32,
    lo: f32,
    hi: f32,
    g_a: f32,
    g_logp: f32,
) -> (f32, f32) {
    let (log_std, dls_dr) = squash_log_std(r, lo, hi);
    let std = log_std.exp();
    let a = (mu + std * eps).tanh();
    let g_u = g_a * (1.0 - a * a) + 2.0 * g_logp * a;
    (g_u, (g_u * std * eps - g_logp) * dls_dr)
}

/// `obs` rows with `scale` applied per feature, into `out` (`scale` empty: a copy).
fn scaled_rows(obs: &[f32], scale: &[f32], width: usize, out: &mut Vec<f32>) {
    out.clear();
    if scale.is_empty() {
        out.extend_from_slice(obs);
    } else {
        out.extend(obs.chunks_exact(width).flat_map(|row| row.iter().zip(scale).map(|(x, s)| x * s)));
    }
}

/// An MLP with its optimizer, gradient and activation buffers (what actor and critic share).
#[derive(Debug, Clone)]
pub struct Trainable {
    /// The network.
    pub mlp: Mlp,
    /// Its optimizer.
    pub adam: Adam,
    grads: Vec<f32>,
    acts: Activations,
    input: Vec<f32>,
}

impl Trainable {
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_in: usize,
        hidden: &[usize],
        n_out: usize,
        lr: f32,
        eps: f32,
        batch: usize,
        seed: u64,
        trunk: nn::mlp::TrunkOptions,
    ) -> Self {
        let mlp = Mlp::with_options(n_in, hidden, n_out, seed, trunk);
        let n = mlp.params().len();
        Self {
            acts: Activations::new(mlp.sizes(), batch.max(1)),
            adam: Adam::new(n, lr, eps),
            grads: vec![0.0; n],
            input: Vec::with_capacity(batch * n_in),
            mlp,
        }
    }

    fn forward(&mut self, batch: usize) {
        self.mlp.forward_cached(&self.input, batch, &mut self.acts);
    }

    fn output(&self, batch: usize) -> &[f32] {
        let n = self.mlp.sizes()[self.mlp.sizes().len() - 1];
        &self.acts.output()[..batch * n]
    }

    /// Backward from the output gradient `d` (`batch × n_out`) after [`Trainable::forward`]:
    /// parameter gradients into the internal buffer.
    fn backward(&mut self, batch: usize, d: &[f32]) {
        self.acts.output_grad_mut()[..d.len()].copy_from_slice(d);
        self.mlp.backward(&self.input, batch, &mut self.acts, &mut self.grads);
    }

    /// Clip and one Adam step with learning rate `lr`; returns the norm before clipping.
    fn step(&mut self, lr: f32, max_grad_norm: f32) -> f32 {
        let norm = clip_by_global_norm(&mut self.grads, max_grad_norm);
        self.adam.lr = lr;
        self.adam.step(self.mlp.params_mut(), &self.grads);
        norm
    }

    /// The gradient of the last backward pass.
    pub fn grads(&self) -> &[f32] {
        &self.grads
    }

    /// Parameters as named tensors with `prefix`.
    pub fn parameters(&self, prefix: &str) -> Vec<NamedTensor> {
        export(&self.mlp, self.mlp.params(), prefix)
    }

    /// Adam moments as named tensors (`{prefix}adam_m/…`, `{prefix}adam_v/…`).
    pub fn optimizer_tensors(&self, prefix: &str) -> Vec<NamedTensor> {
        let mut t = export(&self.mlp, self.adam.first_moment(), &format!("{prefix}adam_m/"));
        t.extend(export(&self.mlp, self.adam.second_moment(), &format!("{prefix}adam_v/")));
        t
    }
}

/// The tensors of `values` (laid out as `mlp`'s parameters), names prefixed.
pub(crate) fn export(mlp: &Mlp, values: &[f32], prefix: &str) -> Vec<NamedTensor> {
    mlp.tensor_layout()
        .into_iter()
        .map(|(name, shape, range)| NamedTensor {
            name: format!("{prefix}{name}"),
            shape,
            data: values[range].to_vec(),
        })
        .collect()
}

/// Concatenates tensors laid out like `mlp`'s parameters into one flat vector, checking shapes.
pub(crate) fn flatten_like(mlp: &Mlp, tensors: &[NamedTensor]) -> Result<Vec<f32>, AgentError> {
    let layout = mlp.tensor_layout();
    if tensors.len() != layout.len() {
        return Err(AgentError::Metadata(format!(
            "expected {} tensors, got {}",
            layout.len(),
            tensors.len()
        )));
    }
    let mut flat = Vec::with_capacity(mlp.params().len());
    for ((_, shape, _), t) in layout.iter().zip(tensors) {
        if &t.shape != shape || t.data.len() != shape.iter().product::<usize>() {
            return Err(AgentError::TensorMismatch {
                tensor: t.name.clone(),
                expected: format!("shape {shape:?}"),
                found: format!("shape {:?} with {} values", t.shape, t.data.len()),
            });
        }
        flat.extend_from_slice(&t.data);
    }
    Ok(flat)
}

/// A critic `Q(s, a)`: input `[obs · obs_scale, action]`, ReLU hidden layers, one linear output.
#[derive(Debug, Clone)]
pub struct Critic {
    net: Trainable,
    obs_dim: usize,
    action_dim: usize,
    obs_scale: Vec<f32>,
    scratch: Vec<f32>,
    q: Vec<f32>,
}

impl Critic {
    /// A fresh critic (PyTorch-style init from `seed`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        obs_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        lr: f32,
        adam_eps: f32,
        batch_capacity: usize,
        obs_scale: &[f32],
        seed: u64,
    ) -> Self {
        let trunk = nn::mlp::TrunkOptions::default();
        Self::with_trunk(obs_dim, action_dim, hidden, lr, adam_eps, batch_capacity, obs_scale, seed, trunk)
    }

    /// [`Critic::new`] with LayerNorm (`trunk.layer_norm`) after each hidden layer.
    #[allow(clippy::too_many_arguments)]
    pub fn with_trunk(
        obs_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        lr: f32,
        adam_eps: f32,
        batch_capacity: usize,
        obs_scale: &[f32],
        seed: u64,
        trunk: nn::mlp::TrunkOptions,
    ) -> Self {
        Self {
            net: Trainable::new(obs_dim + action_dim, hidden, 1, lr, adam_eps, batch_capacity, seed, trunk),
            obs_dim,
            action_dim,
            obs_scale: obs_scale.to_vec(),
            scratch: Vec::new(),
            q: Vec::new(),
        }
    }

    /// The network, optimizer and gradient.
    pub fn net(&self) -> &Trainable {
        &self.net
    }

    /// The network, mutable (tests perturb it; loading sets it).
    pub fn net_mut(&mut self) -> &mut Trainable {
        &mut self.net
    }

    /// The fixed observation multipliers (empty: none).
    pub fn obs_scale(&self) -> &[f32] {
        &self.obs_scale
    }

    fn build_input(&mut self, obs: &[f32], actions: &[f32], batch: usize) {
        let (d, k) = (self.obs_dim, self.action_dim);
        assert_eq!(obs.len(), batch * d, "critic: obs length");
        assert_eq!(actions.len(), batch * k, "critic: actions length");
        scaled_rows(obs, &self.obs_scale, d, &mut self.scratch);
        let input = &mut self.net.input;
        input.clear();
        for (o, a) in self.scratch.chunks_exact(d).zip(actions.chunks_exact(k)) {
            input.extend_from_slice(o);
            input.extend_from_slice(a);
        }
    }

    /// `Q(s_b, a_b)` for `batch` rows into `out`; the forward pass stays cached for
    /// [`Critic::action_gradient`].
    pub fn values(&mut self, obs: &[f32], actions: &[f32], batch: usize, out: &mut [f32]) {
        self.build_input(obs, actions, batch);
        self.net.forward(batch);
        out.copy_from_slice(self.net.output(batch));
    }

    /// After [`Critic::values`] on a batch: `∂(Σ_b w_b Q(s_b, a_b)) / ∂a_b` into `out`
    /// (`batch × action_dim`).
    pub fn action_gradient(&mut self, weights: &[f32], out: &mut [f32]) {
        let batch = weights.len();
        let (d, k) = (self.obs_dim, self.action_dim);
        assert_eq!(out.len(), batch * k, "critic: action gradient length");
        self.net.acts.output_grad_mut()[..batch].copy_from_slice(weights);
        self.scratch.resize(batch * (d + k), 0.0);
        self.net.mlp.input_gradient(batch, &mut self.net.acts, &mut self.scratch);
        for (row, g) in self.scratch.chunks_exact(d + k).zip(out.chunks_exact_mut(k)) {
            g.copy_from_slice(&row[d..]);
        }
    }

    /// MSE loss `mean_b (Q(s_b, a_b) − y_b)²` and its parameter gradient (no step); writes
    /// `y − Q` into `td_errors`. Returns `(loss, mean Q)`.
    pub fn loss_and_gradient(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        targets: &[f32],
        td_errors: &mut [f32],
    ) -> (f32, f32) {
        let batch = targets.len();
        self.q.resize(batch, 0.0);
        let mut q = std::mem::take(&mut self.q);
        self.values(obs, actions, batch, &mut q);
        let inv = 1.0 / batch as f32;
        let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
        let mut d = std::mem::take(&mut self.scratch);
        d.clear();
        for ((&qb, &y), td) in q.iter().zip(targets).zip(td_errors.iter_mut()) {
            let x = qb - y;
            *td = -x;
            loss += Loss::Mse.value(f64::from(x));
            q_sum += f64::from(qb);
            d.push(Loss::Mse.derivative(x) * inv);
        }
        self.net.backward(batch, &d);
        self.scratch = d;
        self.q = q;
        ((loss / batch as f64) as f32, (q_sum / batch as f64) as f32)
    }

    /// One regression step toward `targets` (MSE, clip, Adam). Returns `(loss, mean Q, norm)`.
    pub fn fit(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        targets: &[f32],
        td_errors: &mut [f32],
        lr: f32,
        max_grad_norm: f32,
    ) -> (f32, f32, f32) {
        let (loss, mean_q) = self.loss_and_gradient(obs, actions, targets, td_errors);
        (loss, mean_q, self.net.step(lr, max_grad_norm))
    }
}

/// Which actor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActorKind {
    /// `a = tanh(f(s))`.
    Deterministic,
    /// The tanh-squashed Gaussian with log σ in `[log_std_min, log_std_max]`.
    Gaussian {
        /// Lower bound of log σ.
        log_std_min: f32,
        /// Upper bound of log σ.
        log_std_max: f32,
    },
}

/// An actor on observations (scaled by `obs_scale`): deterministic (`action_dim` outputs) or
/// squashed Gaussian (`2 · action_dim` outputs: μ then raw log σ per row).
#[derive(Debug, Clone)]
pub struct Actor {
    net: Trainable,
    kind: ActorKind,
    obs_dim: usize,
    action_dim: usize,
    obs_scale: Vec<f32>,
    d_out: Vec<f32>,
}

impl Actor {
    /// A fresh actor (PyTorch-style init from `seed`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kind: ActorKind,
        obs_dim: usize,
        action_dim: usize,
        hidden: &[usize],
        lr: f32,
        adam_eps: f32,
        batch_capacity: usize,
        obs_scale: &[f32],
        seed: u64,
    ) -> Self {
        let n_out = match kind {
            ActorKind::Deterministic => action_dim,
            ActorKind::Gaussian { .. } => 2 * action_dim,
        };
        Self {
            net: Trainable::new(
                obs_dim,
                hidden,
                n_out,
                lr,
                adam_eps,
                batch_capacity,
                seed,
                nn::mlp::TrunkOptions::default(),
            ),
            kind,
            obs_dim,
            action_dim,
            obs_scale: obs_scale.to_vec(),
            d_out: Vec::new(),
        }
    }

    /// Which actor.
    pub fn kind(&self) -> ActorKind {
        self.kind
    }

    /// Action length.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The network, optimizer and gradient.
    pub fn net(&self) -> &Trainable {
        &self.net
    }

    /// The network, mutable.
    pub fn net_mut(&mut self) -> &mut Trainable {
        &mut self.net
    }

    fn forward(&mut self, obs: &[f32], batch: usize) {
        assert_eq!(obs.len(), batch * self.obs_dim, "actor: obs length");
        scaled_rows(obs, &self.obs_scale, self.obs_dim, &mut self.net.input);
        self.net.forward(batch);
    }

    /// The deterministic action: `tanh(f(s))`, or `tanh(μ(s))` (SAC's mean action), `batch`
    /// rows into `out`; the forward pass stays cached.
    pub fn mean_action(&mut self, obs: &[f32], batch: usize, out: &mut [f32]) {
        self.forward(obs, batch);
        let k = self.action_dim;
        let width = self.net.mlp.sizes()[self.net.mlp.sizes().len() - 1];
        for (row, a) in self.net.output(batch).chunks_exact(width).zip(out.chunks_exact_mut(k)) {
            for (x, &raw) in a.iter_mut().zip(&row[..k]) {
                *x = raw.tanh();
            }
        }
    }

    /// Squashed-Gaussian samples with noise `eps` (`batch × action_dim`): actions into
    /// `actions`, `log π(a|s)` per row into `log_probs`. The forward pass stays cached for
    /// [`Actor::backward_step`]. Panics on a deterministic actor (a learner bug, not input).
    pub fn sample(
        &mut self,
        obs: &[f32],
        batch: usize,
        eps: &[f32],
        actions: &mut [f32],
        log_probs: &mut [f32],
    ) {
        let ActorKind::Gaussian { log_std_min: lo, log_std_max: hi } = self.kind else {
            panic!("sample on a deterministic actor");
        };
        self.forward(obs, batch);
        let k = self.action_dim;
        let out = self.net.output(batch);
        for b in 0..batch {
            let row = &out[b * 2 * k..(b + 1) * 2 * k];
            let mut lp = 0.0;
            for j in 0..k {
                let (a, _, _, l) = squashed_gaussian(row[j], row[k + j], eps[b * k + j], lo, hi);
                actions[b * k + j] = a;
                lp += l;
            }
            log_probs[b] = lp;
        }
    }

    /// Deterministic actor, after [`Actor::mean_action`] on the same batch: the parameter
    /// gradient of a loss whose gradient with respect to the actions is `dl_da`, through the
    /// tanh (`∂L/∂f = ∂L/∂a · (1 − a²)`), without a step.
    pub fn backward_deterministic(&mut self, batch: usize, dl_da: &[f32]) {
        let k = self.action_dim;
        let mut d = std::mem::take(&mut self.d_out);
        d.clear();
        d.extend(self.net.output(batch).iter().zip(dl_da).map(|(&raw, &g)| {
            let a = raw.tanh();
            g * (1.0 - a * a)
        }));
        debug_assert_eq!(d.len(), batch * k);
        self.net.backward(batch, &d);
        self.d_out = d;
    }

    /// Gaussian actor, after [`Actor::sample`] with the same `eps`: the parameter gradient of a
    /// loss with `∂L/∂a = dl_da` (`batch × action_dim`) and `∂L/∂log π = dl_dlogp` (per row),
    /// through the squashing and the log-probability correction, without a step.
    pub fn backward_gaussian(&mut self, batch: usize, eps: &[f32], dl_da: &[f32], dl_dlogp: &[f32]) {
        let ActorKind::Gaussian { log_std_min: lo, log_std_max: hi } = self.kind else {
            panic!("backward_gaussian on a deterministic actor");
        };
        let k = self.action_dim;
        let mut d = std::mem::take(&mut self.d_out);
        d.resize(batch * 2 * k, 0.0);
        let out = self.net.output(batch);
        for b in 0..batch {
            for j in 0..k {
                let (mu, r) = (out[b * 2 * k + j], out[b * 2 * k + k + j]);
                let (g_mu, g_r) =
                    squashed_gaussian_backward(mu, r, eps[b * k + j], lo, hi, dl_da[b * k + j], dl_dlogp[b]);
                d[b * 2 * k + j] = g_mu;
                d[b * 2 * k + k + j] = g_r;
            }
        }
        self.net.backward(batch, &d);
        self.d_out = d;
    }

    /// Clip and one Adam step on the last backward's gradient; returns the norm before clipping.
    pub fn step(&mut self, lr: f32, max_grad_norm: f32) -> f32 {
        self.net.step(lr, max_grad_norm)
    }
}
