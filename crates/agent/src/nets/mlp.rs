use crate::error::AgentError;
use crate::nets::head::{HeadBuffers, HeadSpec};
use crate::nets::qnet::{NamedTensor, QNetwork, TdBatch, TdSettings, TdStepStats};
use nn::adam::{Adam, clip_coefficient, global_norm};
use nn::encoder::{ConvLayer, PixelEncoder};
use nn::mlp::{Activations, Mlp, PairedForward, TrunkOptions, polyak_update};

/// The stream of a network's seed its pixel encoder is drawn from (the MLP's draws stay
/// those of the seed itself).
const ENCODER_STREAM: u64 = 0x0065_6e63_6f64_6572;

/// Construction parameters of an [`MlpQNetwork`].
#[derive(Debug, Clone, PartialEq)]
pub struct MlpSpec {
    /// Observation length.
    pub obs_dim: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Number of actions.
    pub n_actions: usize,
    /// Adam learning rate.
    pub lr: f32,
    /// Adam ε.
    pub adam_eps: f32,
    /// Largest batch the update will see (buffers are preallocated for it).
    pub batch_capacity: usize,
    /// Fixed per-feature input multipliers (empty: none).
    pub input_scale: Vec<f32>,
    /// LayerNorm and noisy layers.
    pub trunk: TrunkOptions,
    /// The output head: `q` or `dueling`.
    pub head: crate::dqn::config::HeadKind,
    /// The values' support (C51, HL-Gauss); `None`: scalar values.
    pub support: Option<crate::nets::distributional::Support>,
    /// Image observations: the convolutions in front of the MLP ([`nn::encoder`]); the
    /// vector part is `obs_dim` minus the stacked image, and `input_scale` applies to it alone.
    pub encoder: Option<EncoderSpec>,
}

/// The pixel encoder of an [`MlpSpec`].
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderSpec {
    /// The stacked frames.
    pub image: gym::ImageShape,
    /// Its convolutions.
    pub layers: Vec<ConvLayer>,
}

impl MlpSpec {
    /// The plain network: ReLU MLP, one scalar Q per action, no LayerNorm or noise.
    pub fn plain(obs_dim: usize, hidden: Vec<usize>, n_actions: usize, batch_capacity: usize) -> Self {
        Self {
            obs_dim,
            hidden,
            n_actions,
            lr: 1e-3,
            adam_eps: 1e-8,
            batch_capacity,
            input_scale: Vec::new(),
            trunk: TrunkOptions::default(),
            head: crate::dqn::config::HeadKind::Q,
            support: None,
            encoder: None,
        }
    }
}

/// An [`Mlp`] with its Adam state and preallocated buffers: the CPU [`QNetwork`].
#[derive(Debug, Clone)]
pub struct MlpQNetwork {
    mlp: Mlp,
    adam: Adam,
    grads: Vec<f32>,
    acts: Activations,
    /// Fixed input multipliers (empty: identity) and the buffer holding scaled inputs.
    input_scale: Vec<f32>,
    scaled: Vec<f32>,
    /// The head over the MLP's output and its buffers (unused by the plain head).
    head: HeadSpec,
    head_bufs: HeadBuffers,
    /// Image observations: the encoder in front of the MLP, its optimizer and gradient, and
    /// the MLP's input gradient it backpropagates (see [`nn::encoder`]).
    encoder: Option<EncoderState>,
}

#[derive(Debug, Clone)]
struct EncoderState {
    net: PixelEncoder,
    adam: Adam,
    grads: Vec<f32>,
    mlp_input_grad: Vec<f32>,
}

/// The rows the MLP receives for `obs`: the encoder's output, `obs` scaled per feature (both
/// into `buf`), or `obs` itself.
fn mlp_input<'a>(
    encoder: &mut Option<EncoderState>,
    obs: &'a [f32],
    batch: usize,
    scale: &[f32],
    buf: &'a mut Vec<f32>,
) -> &'a [f32] {
    match encoder {
        Some(e) => {
            e.net.forward(obs, batch, scale, buf);
            buf
        }
        None => scale_input(obs, scale, buf),
    }
}

/// `obs` with `scale` applied per feature (into `buf`), or `obs` itself when there is no scale.
fn scale_input<'a>(obs: &'a [f32], scale: &[f32], buf: &'a mut Vec<f32>) -> &'a [f32] {
    if scale.is_empty() {
        return obs;
    }
    buf.clear();
    buf.extend(obs.chunks_exact(scale.len()).flat_map(|row| row.iter().zip(scale).map(|(x, s)| x * s)));
    buf
}

impl MlpQNetwork {
    /// A freshly initialised network (see [`Mlp::new`] for the init) of a spec without a pixel
    /// encoder, or with one that fits its observation ([`MlpQNetwork::with_encoder`] says when
    /// not; code that builds from a file uses that).
    pub fn new(spec: &MlpSpec, seed: u64) -> Self {
        Self::with_encoder(spec, seed).expect("an MlpSpec without an encoder always builds")
    }

    /// [`MlpQNetwork::new`], with the pixel encoder of `spec.encoder` drawn from its own stream
    /// of `seed` (refused when its layers do not fit the image or the observation is too short).
    pub fn with_encoder(spec: &MlpSpec, seed: u64) -> Result<Self, AgentError> {
        let head = HeadSpec { kind: spec.head, n_actions: spec.n_actions, support: spec.support.clone() };
        let encoder = match &spec.encoder {
            None => None,
            Some(e) => {
                let vector = spec.obs_dim.checked_sub(e.image.stacked_len()).ok_or_else(|| {
                    AgentError::shape(
                        "obs_dim (the vector and the stacked image)",
                        e.image.stacked_len(),
                        spec.obs_dim,
                    )
                })?;
                let net = PixelEncoder::new(
                    vector,
                    e.image,
                    &e.layers,
                    nn::seed::derive_seed(seed, ENCODER_STREAM),
                )?;
                let n = net.params().len();
                Some(EncoderState {
                    adam: Adam::new(n, spec.lr, spec.adam_eps),
                    grads: vec![0.0; n],
                    mlp_input_grad: Vec::new(),
                    net,
                })
            }
        };
        let mlp_in = encoder.as_ref().map_or(spec.obs_dim, |e| e.net.output_dim());
        let mlp = Mlp::with_options(mlp_in, &spec.hidden, head.raw_width(), seed, spec.trunk);
        let n = mlp.params().len();
        let acts = Activations::new(mlp.sizes(), spec.batch_capacity.max(1));
        Ok(Self {
            adam: Adam::new(n, spec.lr, spec.adam_eps),
            grads: vec![0.0; n],
            acts,
            mlp,
            input_scale: spec.input_scale.clone(),
            scaled: Vec::new(),
            head,
            head_bufs: HeadBuffers::default(),
            encoder,
        })
    }

    /// The pixel encoder, for image observations.
    pub fn encoder(&self) -> Option<&PixelEncoder> {
        self.encoder.as_ref().map(|e| &e.net)
    }

    /// The encoder's gradient of the last backward pass (`None` without an encoder).
    pub fn encoder_gradient(&self) -> Option<&[f32]> {
        self.encoder.as_ref().map(|e| e.grads.as_slice())
    }

    /// FLOPs of one update's passes beyond the MLP's own: the encoder's forward pass over `s`
    /// and (for the bootstrap) over `s'`, its backward pass, and the MLP's input gradient at
    /// its first layer that feeds it; 0 without an encoder.
    pub fn encoder_update_flops(&self, batch: usize) -> u64 {
        let first = self.mlp.layers()[0];
        let input_gradient = 2 * (batch * first.fan_in * first.fan_out) as u64;
        self.encoder().map_or(0, |e| 2 * e.forward_flops(batch) + e.backward_flops(batch) + input_gradient)
    }

    /// The output head.
    pub fn head(&self) -> &HeadSpec {
        &self.head
    }

    /// The MLP's parameters changed: refresh what is derived from them (noisy layers' effective
    /// weights).
    fn parameters_changed(&mut self) {
        self.mlp.refresh_effective();
    }

    /// Q-values of the last forward pass over `batch` rows (the MLP's output for the plain
    /// head, after the head's forward pass otherwise).
    fn q_after_forward(&mut self, batch: usize) -> &[f32] {
        let n = batch * self.head.n_actions;
        if self.head.is_plain() {
            return &self.acts.output()[..n];
        }
        self.head.forward(self.acts.output(), batch, &mut self.head_bufs);
        &self.head_bufs.q[..n]
    }

    /// The underlying MLP.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// The underlying MLP, mutable.
    pub fn mlp_mut(&mut self) -> &mut Mlp {
        &mut self.mlp
    }

    /// The optimizer.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Mean loss and its gradient (into the internal buffer, returned) without an optimizer
    /// step; also writes the TD errors `y − Q(s, a)` into `td_errors`. Used by [`QNetwork::td_step`] and by the
    /// gradient checks.
    pub fn loss_and_gradient(
        &mut self,
        obs: &[f32],
        actions: &[usize],
        targets: &[f32],
        loss: nn::loss::Loss,
        td_errors: &mut [f32],
    ) -> (f32, f32, &[f32]) {
        self.batch_loss_and_gradient(&TdBatch::scalar(obs, actions, targets), loss, td_errors)
    }

    /// [`MlpQNetwork::loss_and_gradient`] of any [`TdBatch`] (weights, target probabilities).
    pub fn batch_loss_and_gradient(
        &mut self,
        batch: &TdBatch<'_>,
        loss: nn::loss::Loss,
        td_errors: &mut [f32],
    ) -> (f32, f32, &[f32]) {
        self.training_forward(batch.obs, batch.actions.len());
        self.loss_and_gradient_after_forward(batch, loss, td_errors)
    }

    /// The forward pass a TD step backpropagates through: `obs` scaled (into `scaled`), every
    /// layer's output kept in `acts`.
    fn training_forward(&mut self, obs: &[f32], batch: usize) {
        let obs = mlp_input(&mut self.encoder, obs, batch, &self.input_scale, &mut self.scaled);
        self.mlp.forward_cached(obs, batch, &mut self.acts);
    }

    /// The MLP's backward pass over its input rows `obs` (and the encoder's, with one).
    fn backward(&mut self, obs: &[f32], batch: usize) {
        match &mut self.encoder {
            None => self.mlp.backward(obs, batch, &mut self.acts, &mut self.grads),
            Some(e) => {
                e.mlp_input_grad.resize(batch * self.mlp.sizes()[0], 0.0);
                let input_grad = Some(&mut e.mlp_input_grad[..]);
                self.mlp.backward_with_input(obs, batch, &mut self.acts, &mut self.grads, input_grad);
                e.net.backward(&e.mlp_input_grad, batch, &mut e.grads);
            }
        }
    }

    /// [`MlpQNetwork::loss_and_gradient`] after its forward pass on `obs` was already run (by
    /// [`QNetwork::forward_pair`]).
    fn loss_and_gradient_after_forward(
        &mut self,
        td: &TdBatch<'_>,
        loss: nn::loss::Loss,
        td_errors: &mut [f32],
    ) -> (f32, f32, &[f32]) {
        let (obs, actions, targets) = (td.obs, td.actions, td.targets);
        let batch = actions.len();
        assert_eq!(targets.len(), batch, "targets length");
        assert_eq!(td_errors.len(), batch, "td_errors length");
        let n_actions = self.n_actions();
        assert_eq!(obs.len(), batch * self.obs_dim(), "obs length");
        // The forward pass left the MLP's input rows in `scaled` (or used `obs` itself).
        let scaled = std::mem::take(&mut self.scaled);
        let obs: &[f32] = if self.input_scale.is_empty() && self.encoder.is_none() { obs } else { &scaled };
        if let Some(w) = td.weights {
            assert_eq!(w.len(), batch, "weights length");
        }
        if !self.head.is_plain() {
            self.head.forward(self.acts.output(), batch, &mut self.head_bufs);
            let d_raw = &mut self.acts.output_grad_mut()[..batch * self.head.raw_width()];
            let (loss_sum, q_sum) = self.head.td_loss(&mut self.head_bufs, td, loss, td_errors, d_raw);
            self.backward(obs, batch);
            self.scaled = scaled;
            return ((loss_sum / batch as f64) as f32, (q_sum / batch as f64) as f32, &self.grads);
        }
        let inv_batch = 1.0 / batch as f32;
        let mut loss_sum = 0.0f64;
        let mut q_sum = 0.0f64;
        let (q, d) = self.acts.output_and_grad_mut();
        let (q, d) = (&q[..batch * n_actions], &mut d[..batch * n_actions]);
        d.fill(0.0);
        for (b, ((&a, &y), err)) in actions.iter().zip(targets).zip(td_errors.iter_mut()).enumerate() {
            assert!(a < n_actions, "action {a} out of range");
            let q_sa = q[b * n_actions + a];
            let x = q_sa - y;
            *err = -x; // TD error δ = y − Q(s, a)
            q_sum += f64::from(q_sa);
            // Unweighted, the plain head's values and bytes of before importance weights.
            match td.weights {
                None => {
                    loss_sum += loss.value(f64::from(x));
                    d[b * n_actions + a] = loss.derivative(x) * inv_batch;
                }
                Some(w) => {
                    loss_sum += f64::from(w[b]) * loss.value(f64::from(x));
                    d[b * n_actions + a] = w[b] * loss.derivative(x) * inv_batch;
                }
            }
        }
        self.backward(obs, batch);
        self.scaled = scaled;
        let mean_loss = (loss_sum / batch as f64) as f32;
        let mean_q = (q_sum / batch as f64) as f32;
        (mean_loss, mean_q, &self.grads)
    }

    /// The encoder's flat values of `tensors` (`None` and no tensors without an encoder).
    fn import_encoder(&self, tensors: &[NamedTensor], prefix: &str) -> Result<Option<Vec<f32>>, AgentError> {
        match &self.encoder {
            Some(e) => Ok(e.net.import(tensors, prefix).map(Some)?),
            None if tensors.is_empty() => Ok(None),
            None => Err(AgentError::Metadata(format!(
                "{} tensors beyond the MLP's (`{}`), and the network has no pixel encoder",
                tensors.len(),
                tensors[0].name
            ))),
        }
    }

    fn check_tensors(&self, tensors: &[NamedTensor], prefix: &str) -> Result<(), AgentError> {
        let layout = self.mlp.tensor_layout();
        if tensors.len() != layout.len() {
            return Err(AgentError::Metadata(format!(
                "expected {} tensors, got {}",
                layout.len(),
                tensors.len()
            )));
        }
        for ((name, shape, _), t) in layout.iter().zip(tensors) {
            let name = format!("{prefix}{name}");
            if t.name != name {
                return Err(AgentError::MissingTensor(name));
            }
            let n: usize = shape.iter().product();
            if &t.shape != shape || t.data.len() != n {
                return Err(AgentError::TensorMismatch {
                    tensor: name,
                    expected: format!("shape {shape:?}"),
                    found: format!("shape {:?} with {} values", t.shape, t.data.len()),
                });
            }
        }
        Ok(())
    }

    fn export(&self, values: &[f32], prefix: &str) -> Vec<NamedTensor> {
        self.mlp
            .tensor_layout()
            .into_iter()
            .map(|(name, shape, range)| NamedTensor {
                name: format!("{prefix}{name}"),
                shape,
                data: values[range].to_vec(),
            })
            .collect()
    }
}

fn gather(tensors: &[NamedTensor], n: usize) -> Vec<f32> {
    let mut flat = Vec::with_capacity(n);
    for t in tensors {
        flat.extend_from_slice(&t.data);
    }
    flat
}

impl QNetwork for MlpQNetwork {
    fn obs_dim(&self) -> usize {
        self.encoder().map_or(self.mlp.sizes()[0], |e| e.obs_dim())
    }

    fn n_actions(&self) -> usize {
        self.head.n_actions
    }

    fn forward(&mut self, obs: &[f32], batch: usize, q: &mut [f32]) {
        let n = batch * self.n_actions();
        assert_eq!(q.len(), n, "forward: output length");
        let obs = mlp_input(&mut self.encoder, obs, batch, &self.input_scale, &mut self.scaled);
        self.mlp.forward_cached(obs, batch, &mut self.acts);
        q.copy_from_slice(self.q_after_forward(batch));
    }

    fn td_step(&mut self, batch: &TdBatch<'_>, settings: &TdSettings, td_errors: &mut [f32]) -> TdStepStats {
        self.training_forward(batch.obs, batch.actions.len());
        self.td_step_after_forward(batch, settings, td_errors)
    }

    fn forward_pair(
        &mut self,
        obs: &[f32],
        batch: usize,
        other: &mut Self,
        other_obs: &[f32],
        other_q: &mut [f32],
    ) {
        let n = batch * other.n_actions();
        assert_eq!(other_q.len(), n, "forward pair: output length");
        let mine = PairedForward {
            net: &self.mlp,
            obs: mlp_input(&mut self.encoder, obs, batch, &self.input_scale, &mut self.scaled),
            acts: &mut self.acts,
        };
        let theirs = PairedForward {
            net: &other.mlp,
            obs: mlp_input(&mut other.encoder, other_obs, batch, &other.input_scale, &mut other.scaled),
            acts: &mut other.acts,
        };
        Mlp::forward_cached_pair(mine, theirs, batch);
        other_q.copy_from_slice(other.q_after_forward(batch));
    }

    fn td_step_after_forward(
        &mut self,
        batch: &TdBatch<'_>,
        settings: &TdSettings,
        td_errors: &mut [f32],
    ) -> TdStepStats {
        let (loss, mean_q, _) = self.loss_and_gradient_after_forward(batch, settings.loss, td_errors);
        // The norm is the f64 sum in parameter order (certified from two halves, see
        // `global_norm`); the scaling and Adam are elementwise and run as two parameter ranges,
        // fused in one pass per range.
        let mut grad_norm = global_norm(&self.grads);
        if let Some(e) = &self.encoder {
            // The norm of the MLP's and the encoder's gradients together, from the two norms.
            grad_norm = f64::from(grad_norm).hypot(f64::from(global_norm(&e.grads))) as f32;
        }
        let scale = clip_coefficient(grad_norm, settings.max_grad_norm);
        self.adam.lr = settings.lr;
        self.adam.step_split(self.mlp.params_mut(), &mut self.grads, scale);
        if let Some(e) = &mut self.encoder {
            e.adam.lr = settings.lr;
            e.adam.step_split(e.net.params_mut(), &mut e.grads, scale);
        }
        self.parameters_changed();
        TdStepStats { loss, mean_q, grad_norm }
    }

    fn last_td_q_values(&self) -> Option<&[f32]> {
        // After td_step the cached forward pass is the batch's, taken before the Adam step.
        Some(if self.head.is_plain() { self.acts.output() } else { &self.head_bufs.q })
    }

    fn distribution(&self) -> Option<(&crate::nets::distributional::Support, &[f32])> {
        self.head.support.as_ref().map(|s| (s, self.head_bufs.probs.as_slice()))
    }

    fn resample_noise(&mut self, seed: u64) {
        self.mlp.resample_noise(seed);
    }

    fn use_mean_weights(&mut self) {
        self.mlp.use_mean_weights();
    }

    fn copy_from(&mut self, other: &Self) {
        // Two halves ([`nn::parallel::split`]): the pipelined loop copies the whole network
        // for its collector every round (its noise too, so the collector acts as the learner).
        self.mlp.copy_state_from(&other.mlp);
        if let (Some(mine), Some(theirs)) = (&mut self.encoder, &other.encoder) {
            mine.net.params_mut().copy_from_slice(theirs.net.params());
        }
    }

    fn polyak_from(&mut self, other: &Self, tau: f32) {
        polyak_update(self.mlp.params_mut(), other.mlp.params(), tau);
        if let (Some(mine), Some(theirs)) = (&mut self.encoder, &other.encoder) {
            polyak_update(mine.net.params_mut(), theirs.net.params(), tau);
        }
        self.parameters_changed();
    }

    fn parameters(&self) -> Vec<NamedTensor> {
        let mut tensors = self.export(self.mlp.params(), "");
        if let Some(e) = &self.encoder {
            tensors.extend(e.net.export(e.net.params(), ""));
        }
        tensors
    }

    fn set_parameters(&mut self, tensors: &[NamedTensor]) -> Result<(), AgentError> {
        let (mlp, encoder) = tensors.split_at(self.mlp.tensor_layout().len().min(tensors.len()));
        self.check_tensors(mlp, "")?;
        let encoder = self.import_encoder(encoder, "")?;
        let flat = gather(mlp, self.mlp.params().len());
        self.mlp.params_mut().copy_from_slice(&flat);
        if let (Some(e), Some(values)) = (&mut self.encoder, encoder) {
            e.net.params_mut().copy_from_slice(&values);
        }
        self.parameters_changed();
        Ok(())
    }

    fn optimizer_state(&self) -> (u64, Vec<NamedTensor>) {
        let mut tensors = self.export(self.adam.first_moment(), "adam_m/");
        tensors.extend(self.export(self.adam.second_moment(), "adam_v/"));
        if let Some(e) = &self.encoder {
            tensors.extend(e.net.export(e.adam.first_moment(), "adam_m/"));
            tensors.extend(e.net.export(e.adam.second_moment(), "adam_v/"));
        }
        (self.adam.step_count(), tensors)
    }

    fn set_optimizer_state(&mut self, step: u64, tensors: &[NamedTensor]) -> Result<(), AgentError> {
        let layers = self.mlp.tensor_layout().len();
        if tensors.len() < 2 * layers {
            return Err(AgentError::Metadata(format!(
                "expected {} Adam tensors, got {}",
                2 * layers,
                tensors.len()
            )));
        }
        let (mlp, encoder) = tensors.split_at(2 * layers);
        self.check_tensors(&mlp[..layers], "adam_m/")?;
        self.check_tensors(&mlp[layers..], "adam_v/")?;
        let half = encoder.len() / 2;
        let enc_m = self.import_encoder(&encoder[..half], "adam_m/")?;
        let enc_v = self.import_encoder(&encoder[half..], "adam_v/")?;
        let n = self.mlp.params().len();
        let (m, v) = (gather(&mlp[..layers], n), gather(&mlp[layers..], n));
        let mut ok = self.adam.set_state(step, &m, &v);
        if let (Some(e), Some(m), Some(v)) = (&mut self.encoder, enc_m, enc_v) {
            ok &= e.adam.set_state(step, &m, &v);
        }
        if ok { Ok(()) } else { Err(AgentError::Metadata("Adam moments have the wrong length".into())) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::loss::Loss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Straightforward f64 forward pass (loops, no GEMM) of the same parameters.
    fn reference_q(mlp: &Mlp, params: &[f64], obs: &[f64]) -> Vec<f64> {
        let mut x = obs.to_vec();
        let n = mlp.layers().len();
        for (i, l) in mlp.layers().iter().enumerate() {
            let mut y = vec![0.0; l.fan_out];
            for (o, yo) in y.iter_mut().enumerate() {
                let mut s = params[l.bias_offset + o];
                for (j, xj) in x.iter().enumerate() {
                    s += params[l.weight_offset + o * l.fan_in + j] * xj;
                }
                *yo = if i + 1 < n { s.max(0.0) } else { s };
            }
            x = y;
        }
        x
    }

    fn reference_loss(
        mlp: &Mlp,
        params: &[f64],
        obs: &[f64],
        actions: &[usize],
        targets: &[f64],
        loss: Loss,
    ) -> f64 {
        let d = mlp.sizes()[0];
        let mut total = 0.0;
        for (b, (&a, &y)) in actions.iter().zip(targets).enumerate() {
            let q = reference_q(mlp, params, &obs[b * d..(b + 1) * d]);
            total += loss.value(q[a] - y);
        }
        total / actions.len() as f64
    }

    fn small_problem() -> (MlpQNetwork, Vec<f32>, Vec<usize>, Vec<f32>) {
        let spec = MlpSpec {
            obs_dim: 5,
            hidden: vec![7, 6],
            n_actions: 3,
            lr: 1e-3,
            adam_eps: 1e-8,
            batch_capacity: 4,
            input_scale: vec![],
            trunk: TrunkOptions::default(),
            head: crate::dqn::config::HeadKind::Q,
            support: None,
            encoder: None,
        };
        let net = MlpQNetwork::new(&spec, 11);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let obs: Vec<f32> = (0..4 * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let actions = vec![0, 2, 1, 2];
        // Targets spread so some residuals fall inside and some outside Huber's |x| < 1 band.
        let targets = vec![0.3, -1.8, 2.5, 0.1];
        (net, obs, actions, targets)
    }

    fn check_gradient(loss: Loss) {
        let (mut net, obs, actions, targets) = small_problem();
        let mut td = vec![0.0; 4];
        let (value, _, grads) = net.loss_and_gradient(&obs, &actions, &targets, loss, &mut td);
        let grads = grads.to_vec();
        let mlp = net.mlp().clone();
        let params: Vec<f64> = mlp.params().iter().map(|&p| f64::from(p)).collect();
        let obs64: Vec<f64> = obs.iter().map(|&x| f64::from(x)).collect();
        let targets64: Vec<f64> = targets.iter().map(|&x| f64::from(x)).collect();
        let base = reference_loss(&mlp, &params, &obs64, &actions, &targets64, loss);
        assert!((base - f64::from(value)).abs() < 1e-5, "loss {value} vs reference {base}");
        let huber_band = td.iter().filter(|x| x.abs() < 1.0).count();
        if loss == Loss::Huber {
            assert!(huber_band > 0 && huber_band < 4, "both Huber branches exercised: {td:?}");
        }
        let h = 1e-6;
        let mut worst = 0.0f64;
        for i in 0..params.len() {
            let mut p = params.clone();
            p[i] += h;
            let up = reference_loss(&mlp, &p, &obs64, &actions, &targets64, loss);
            p[i] -= 2.0 * h;
            let down = reference_loss(&mlp, &p, &obs64, &actions, &targets64, loss);
            let numeric = (up - down) / (2.0 * h);
            let err = (numeric - f64::from(grads[i])).abs() / (1e-3 + numeric.abs());
            worst = worst.max(err);
        }
        assert!(worst < 1e-3, "{loss:?}: worst relative gradient error {worst}");
    }

    #[test]
    fn input_scale_is_a_fixed_first_layer() {
        // A network with input_scale s on x computes what the same weights compute on s·x,
        // and its gradient is that of the unscaled network at s·x.
        let (plain, obs, actions, targets) = small_problem();
        let scale = vec![10.0, 0.5, 1.0, 2.0, 0.04];
        let mut scaled = plain.clone();
        scaled.input_scale = scale.clone();
        let pre: Vec<f32> = obs.chunks(5).flat_map(|r| r.iter().zip(&scale).map(|(x, s)| x * s)).collect();
        let (mut a, mut b) = (plain, scaled);
        let (mut qa, mut qb) = (vec![0.0; 12], vec![0.0; 12]);
        a.forward(&pre, 4, &mut qa);
        b.forward(&obs, 4, &mut qb);
        assert_eq!(qa, qb);
        let (mut ea, mut eb) = (vec![0.0; 4], vec![0.0; 4]);
        let ga = a.loss_and_gradient(&pre, &actions, &targets, nn::loss::Loss::Huber, &mut ea).2.to_vec();
        let gb = b.loss_and_gradient(&obs, &actions, &targets, nn::loss::Loss::Huber, &mut eb).2.to_vec();
        assert_eq!(ga, gb);
        assert_eq!(ea, eb);
    }

    #[test]
    fn gradient_matches_finite_differences_huber() {
        check_gradient(Loss::Huber);
    }

    #[test]
    fn gradient_matches_finite_differences_mse() {
        check_gradient(Loss::Mse);
    }

    #[test]
    fn forward_matches_reference_and_init_is_torch_uniform() {
        let (mut net, obs, _, _) = small_problem();
        let mut q = vec![0.0; 4 * 3];
        net.forward(&obs, 4, &mut q);
        let params: Vec<f64> = net.mlp().params().iter().map(|&p| f64::from(p)).collect();
        for b in 0..4 {
            let x: Vec<f64> = obs[b * 5..(b + 1) * 5].iter().map(|&v| f64::from(v)).collect();
            let r = reference_q(net.mlp(), &params, &x);
            let mut q1 = [0.0f32; 3];
            net.forward(&obs[b * 5..(b + 1) * 5], 1, &mut q1); // the batch-1 (GEMV) path
            for a in 0..3 {
                assert!((r[a] - f64::from(q[b * 3 + a])).abs() < 1e-5);
                assert!((r[a] - f64::from(q1[a])).abs() < 1e-5);
            }
        }
        for l in net.mlp().layers() {
            let bound = 1.0 / (l.fan_in as f32).sqrt();
            let w = &net.mlp().params()[l.weight_offset..l.bias_offset + l.fan_out];
            assert!(w.iter().all(|p| p.abs() <= bound));
        }
        let same = MlpQNetwork::new(
            &MlpSpec {
                obs_dim: 5,
                hidden: vec![7, 6],
                n_actions: 3,
                lr: 1e-3,
                adam_eps: 1e-8,
                batch_capacity: 1,
                input_scale: vec![],
                trunk: TrunkOptions::default(),
                head: crate::dqn::config::HeadKind::Q,
                support: None,
                encoder: None,
            },
            11,
        );
        assert_eq!(same.mlp().params(), net.mlp().params(), "init is a function of the seed");
    }

    #[test]
    fn a_larger_batch_than_preallocated_still_works() {
        let (mut net, obs, _, _) = small_problem();
        let mut big_obs = obs.clone();
        big_obs.extend_from_slice(&obs);
        let mut q_big = vec![0.0; 8 * 3];
        net.forward(&big_obs, 8, &mut q_big);
        let mut q = vec![0.0; 4 * 3];
        net.forward(&obs, 4, &mut q);
        assert_eq!(&q_big[..12], &q[..]);
        assert_eq!(&q_big[12..], &q[..]);
    }

    #[test]
    fn polyak_and_copy() {
        let (mut a, ..) = small_problem();
        let spec = MlpSpec {
            obs_dim: 5,
            hidden: vec![7, 6],
            n_actions: 3,
            lr: 1e-3,
            adam_eps: 1e-8,
            batch_capacity: 4,
            input_scale: vec![],
            trunk: TrunkOptions::default(),
            head: crate::dqn::config::HeadKind::Q,
            support: None,
            encoder: None,
        };
        let b = MlpQNetwork::new(&spec, 99);
        let a0 = a.mlp().params().to_vec();
        a.polyak_from(&b, 0.25);
        for ((x, &x0), &y) in a.mlp().params().iter().zip(&a0).zip(b.mlp().params()) {
            assert!((x - (0.25 * y + 0.75 * x0)).abs() < 1e-7);
        }
        a.copy_from(&b);
        assert_eq!(a.mlp().params(), b.mlp().params());
    }
    /// The DQN update's paired forward ([`QNetwork::forward_pair`], then
    /// [`QNetwork::td_step_after_forward`]) gives the bytes of the unpaired one (the target's
    /// forward, then `td_step`), alone and with a helper thread taking parts: at the published
    /// widths and batch, and at odd ones (uneven tiles, input scaling).
    #[test]
    fn the_paired_forward_is_the_unpaired_one_bit_for_bit() {
        /// The target's Q-values, the TD errors, the statistics and the parameters after a step.
        type StepOutcome = (Vec<f32>, Vec<f32>, TdStepStats, Vec<f32>);
        for (obs_dim, hidden, n_actions, batch, scaled) in
            [(21, vec![256, 256], 9, 256, true), (5, vec![37, 12], 3, 29, false)]
        {
            let spec = MlpSpec {
                obs_dim,
                hidden,
                n_actions,
                lr: 1e-3,
                adam_eps: 1e-8,
                batch_capacity: batch,
                input_scale: if scaled {
                    (0..obs_dim).map(|i| 1.0 + i as f32 * 0.5).collect()
                } else {
                    vec![]
                },
                trunk: TrunkOptions::default(),
                head: crate::dqn::config::HeadKind::Q,
                support: None,
                encoder: None,
            };
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-2.0..2.0)).collect() };
            let (obs, next_obs, targets) = (draw(batch * obs_dim), draw(batch * obs_dim), draw(batch));
            let actions: Vec<usize> = (0..batch).map(|b| (b * 7) % n_actions).collect();
            let settings = TdSettings { loss: Loss::Huber, max_grad_norm: 0.5, lr: 1e-3 };
            let (online, target) = (MlpQNetwork::new(&spec, 1), MlpQNetwork::new(&spec, 2));
            // Three steps, so the later ones start from parameters the earlier ones changed.
            let unpaired = {
                let (mut online, mut target) = (online.clone(), target.clone());
                let mut out = Vec::new();
                for _ in 0..3 {
                    let (mut q, mut td) = (vec![0.0; batch * n_actions], vec![0.0; batch]);
                    target.forward(&next_obs, batch, &mut q);
                    let stats =
                        online.td_step(&TdBatch::scalar(&obs, &actions, &targets), &settings, &mut td);
                    out.push((q, td, stats, online.mlp().params().to_vec()));
                }
                out
            };
            let paired = |online: &mut MlpQNetwork, target: &mut MlpQNetwork| {
                let mut out = Vec::new();
                for _ in 0..3 {
                    let (mut q, mut td) = (vec![0.0; batch * n_actions], vec![0.0; batch]);
                    online.forward_pair(&obs, batch, target, &next_obs, &mut q);
                    let stats = online.td_step_after_forward(
                        &TdBatch::scalar(&obs, &actions, &targets),
                        &settings,
                        &mut td,
                    );
                    out.push((q, td, stats, online.mlp().params().to_vec()));
                }
                out
            };
            let bits = |runs: &[StepOutcome]| -> Vec<Vec<u32>> {
                runs.iter()
                    .flat_map(|(q, td, st, p)| {
                        let stats = vec![st.loss.to_bits(), st.mean_q.to_bits(), st.grad_norm.to_bits()];
                        [q, td, p]
                            .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>())
                            .into_iter()
                            .chain([stats])
                    })
                    .collect()
            };
            let want = bits(&unpaired);
            assert_eq!(bits(&paired(&mut online.clone(), &mut target.clone())), want, "batch {batch}, alone");
            let crew = nn::parallel::Crew::new();
            let got = std::thread::scope(|scope| {
                let _release = crew.release_on_drop();
                scope.spawn(|| crew.help());
                crew.lead(|| paired(&mut online.clone(), &mut target.clone()))
            });
            assert_eq!(bits(&got), want, "batch {batch}, with a helper");
        }
    }
    /// f64 reference of a network with LayerNorm, noisy layers (at their current noise), a
    /// dueling C51 head and importance weights: the weighted mean cross-entropy of a batch.
    fn reference_categorical_loss(net: &MlpQNetwork, params: &[f64], batch: &TdBatch<'_>) -> f64 {
        let mlp = net.mlp();
        let (head, n) = (net.head(), mlp.layers().len());
        let support = head.support.as_ref().unwrap();
        let (k, a_n) = (support.len(), head.n_actions);
        let d = mlp.sizes()[0];
        let mut total = 0.0;
        for (b, &action) in batch.actions.iter().enumerate() {
            let mut x: Vec<f64> = batch.obs[b * d..(b + 1) * d].iter().map(|&v| f64::from(v)).collect();
            for (i, l) in mlp.layers().iter().enumerate() {
                let f = &mlp.noise()[i];
                let sig = |off: usize| params[mlp.sigma_offset() + off];
                let mut z = vec![0.0; l.fan_out];
                for (o, zo) in z.iter_mut().enumerate() {
                    let eo = f64::from(f.output[o]);
                    let mut acc = params[l.bias_offset + o] + sig(l.bias_offset + o) * eo;
                    for (j, xj) in x.iter().enumerate() {
                        let w = l.weight_offset + o * l.fan_in + j;
                        acc += (params[w] + sig(w) * eo * f64::from(f.input[j])) * xj;
                    }
                    *zo = acc;
                }
                if i + 1 < n {
                    let g = mlp.norm_offsets()[i];
                    let m = z.iter().sum::<f64>() / z.len() as f64;
                    let v = z.iter().map(|t| (t - m).powi(2)).sum::<f64>() / z.len() as f64;
                    let inv = 1.0 / (v + nn::layers::LAYER_NORM_EPS).sqrt();
                    for (o, zo) in z.iter_mut().enumerate() {
                        let u = params[g + o] * (*zo - m) * inv + params[g + l.fan_out + o];
                        *zo = u.max(0.0);
                    }
                }
                x = z;
            }
            // Dueling: V_j + A_{a,j} − mean_a A_{a,j}; softmax of the taken action's logits.
            let logit = |a: usize, j: usize| {
                let mean = (0..a_n).map(|c| x[k + c * k + j]).sum::<f64>() / a_n as f64;
                x[j] + x[k + a * k + j] - mean
            };
            let logits: Vec<f64> = (0..k).map(|j| logit(action, j)).collect();
            let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = max + logits.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
            let m = &batch.target_probs.unwrap()[b * k..(b + 1) * k];
            let ce: f64 = logits.iter().zip(m).map(|(l, &mj)| -f64::from(mj) * (l - lse)).sum();
            total += f64::from(batch.weights.unwrap()[b]) * ce;
        }
        total / batch.actions.len() as f64
    }

    #[test]
    fn layer_norm_noisy_dueling_c51_gradient_matches_f64_finite_differences() {
        use crate::dqn::config::{HeadKind, SupportSettings, ValueKind};
        let support = crate::nets::distributional::Support::new(&SupportSettings {
            kind: ValueKind::C51,
            points: 5,
            v_min: -1.0,
            v_max: 1.5,
            sigma: 0.0,
        });
        let spec = MlpSpec {
            trunk: TrunkOptions { layer_norm: true, noisy_sigma0: Some(0.5) },
            head: HeadKind::Dueling,
            support: Some(support),
            ..MlpSpec::plain(4, vec![6, 5], 3, 3)
        };
        let mut net = MlpQNetwork::new(&spec, 21);
        net.resample_noise(9);
        // Gains and biases away from their 1 / 0 start, so their gradients are exercised.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for g in net.mlp.norm_offsets().to_vec() {
            for p in &mut net.mlp.params_mut()[g..g + 12] {
                *p += rng.random_range(-0.3..0.3);
            }
        }
        net.parameters_changed();
        let obs: Vec<f32> = (0..3 * 4).map(|_| rng.random_range(-2.0..2.0)).collect();
        let (actions, targets) = ([2usize, 0, 1], [0.3f32, -0.2, 0.9]);
        let target_probs = [0.0f32, 0.2, 0.5, 0.3, 0.0, 0.1, 0.1, 0.1, 0.2, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0];
        let weights = [0.25f32, 1.0, 0.5];
        let batch = TdBatch {
            obs: &obs,
            actions: &actions,
            targets: &targets,
            weights: Some(&weights),
            target_probs: Some(&target_probs),
        };
        let mut td = [0.0f32; 3];
        let (value, _, grads) = net.batch_loss_and_gradient(&batch, Loss::Mse, &mut td);
        let grads = grads.to_vec();
        let params: Vec<f64> = net.mlp().params().iter().map(|&p| f64::from(p)).collect();
        let base = reference_categorical_loss(&net, &params, &batch);
        assert!((base - f64::from(value)).abs() < 1e-5, "loss {value} vs reference {base}");
        let sigma_start = net.mlp.sigma_offset();
        assert!(grads[sigma_start..].iter().any(|g| g.abs() > 1e-4), "σ gradients are formed");
        let (h, mut worst) = (1e-6, 0.0f64);
        for i in 0..params.len() {
            let mut p = params.clone();
            p[i] += h;
            let up = reference_categorical_loss(&net, &p, &batch);
            p[i] -= 2.0 * h;
            let down = reference_categorical_loss(&net, &p, &batch);
            let numeric = (up - down) / (2.0 * h);
            worst = worst.max((numeric - f64::from(grads[i])).abs() / (1e-3 + numeric.abs()));
        }
        assert!(worst < 1e-3, "worst relative gradient error {worst}");
    }

    #[test]
    fn noisy_layers_with_zero_sigma_are_linear_layers_bit_for_bit() {
        let plain_spec = MlpSpec::plain(5, vec![7, 6], 3, 4);
        let noisy_spec = MlpSpec {
            trunk: TrunkOptions { layer_norm: false, noisy_sigma0: Some(0.0) },
            ..plain_spec.clone()
        };
        let (mut plain, mut noisy) = (MlpQNetwork::new(&plain_spec, 11), MlpQNetwork::new(&noisy_spec, 11));
        noisy.resample_noise(3);
        assert!(noisy.mlp.noise().iter().all(|f| f.input.iter().all(|&e| e != 0.0)), "noise is drawn");
        let (_, obs, actions, targets) = small_problem();
        // No clip: the global norm would include the σ gradients. One step: after it σ has
        // trained away from 0 (its gradient ∂W ⊙ ε is not 0).
        let settings = TdSettings { loss: Loss::Huber, max_grad_norm: f32::INFINITY, lr: 1e-2 };
        {
            let (mut qp, mut qn) = (vec![0.0; 12], vec![0.0; 12]);
            plain.forward(&obs, 4, &mut qp);
            noisy.forward(&obs, 4, &mut qn);
            assert_eq!(
                qp.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                qn.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
            let (mut tp, mut tn) = ([0.0f32; 4], [0.0f32; 4]);
            let batch = TdBatch::scalar(&obs, &actions, &targets);
            plain.td_step(&batch, &settings, &mut tp);
            noisy.td_step(&batch, &settings, &mut tn);
            assert_eq!(tp, tn);
            let n = plain.mlp().params().len();
            assert_eq!(&noisy.mlp().params()[..n], plain.mlp().params(), "μ trains as the plain weights");
            assert!(noisy.mlp().params()[n..].iter().any(|&s| s != 0.0), "σ trains");
        }
        // With σ > 0 the same noise changes the output: the noise is not a no-op.
        let spec =
            MlpSpec { trunk: TrunkOptions { layer_norm: false, noisy_sigma0: Some(0.5) }, ..plain_spec };
        let mut loud = MlpQNetwork::new(&spec, 11);
        let (mut q0, mut q1) = (vec![0.0; 12], vec![0.0; 12]);
        let (_, obs, ..) = small_problem();
        loud.forward(&obs, 4, &mut q0);
        loud.resample_noise(3);
        loud.forward(&obs, 4, &mut q1);
        assert_ne!(q0, q1);
        loud.use_mean_weights();
        loud.forward(&obs, 4, &mut q1);
        assert_eq!(q0, q1, "zero noise is the mean network");
    }
}
