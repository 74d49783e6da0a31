//! A hand-written multilayer perceptron trunk on [`crate::gemm::gemm`].
//!
//! Why hand-written: the networks value learners train here are small, so framework overhead
//! would dominate; one GEMM per product on plain row-major slices has none, and it is
//! bit-reproducible: with matrixmultiply's threading each thread computes whole rows of a
//! product, so sums keep their order for any thread count (`pushbench bench agent` measures
//! the update against its FLOP floor). The same
//! holds one level up: each layer's forward and backward step is two parts with fixed row
//! boundaries ([`crate::parallel::split`]), which a helper thread may take (the pipelined
//! collector once its round's steps are done); every output element is the same dot product in
//! the same order either way, so the bytes do not depend on who ran which part.
//!
//! Layout: all parameters live in one flat `Vec<f32>`; layer `l` is a weight `[out, in]`
//! (torch's `nn.Linear` convention) followed by its bias `[out]`. Hidden layers use ReLU, the head
//! is linear. Transposes are never materialised: `sgemm` takes row and column strides, so
//! `X Wᵀ`, `δᵀ X` and `δ W` are each one call on strided views. All activation and gradient
//! buffers are allocated once (and grown only if a larger batch arrives), so the update's hot
//! path does not allocate. A single observation (acting) takes a matrix-vector path instead of
//! GEMM, so its Q-values can differ from the batched ones in the last bits.

use crate::gemm::{SGEMM_K_BLOCK, dot, gemm};
use crate::layers::{NoiseFactors, layer_norm_backward_rows, layer_norm_rows};
use crate::parallel::{split, split_point};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where one dense layer sits in the flat parameter vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerLayout {
    /// Input width.
    pub fan_in: usize,
    /// Output width.
    pub fan_out: usize,
    /// Offset of the `[fan_out, fan_in]` weight.
    pub weight_offset: usize,
    /// Offset of the `[fan_out]` bias.
    pub bias_offset: usize,
}

/// What sits beside the linear layers ([`crate::layers`]); all off is the plain MLP, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrunkOptions {
    /// LayerNorm (with gain and bias) after every hidden linear layer, before its ReLU.
    pub layer_norm: bool,
    /// Noisy nets: σ₀ of factorised Gaussian noise on every linear layer (σ starts at
    /// σ₀/√fan_in); `None`: plain linear layers.
    pub noisy_sigma0: Option<f32>,
}

/// Parameters and shape of an MLP `obs_dim → hidden… → n_outputs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<LayerLayout>,
    params: Vec<f32>,
    options: TrunkOptions,
    /// Length of the linear layers' `[W, b]` blocks (the plain MLP's whole vector). After them:
    /// each hidden layer's LayerNorm gain and bias, then (noisy) each layer's σ blocks, laid out
    /// as its `[W, b]` blocks at `sigma_offset + weight_offset`.
    linear_len: usize,
    /// Offset of hidden layer `l`'s LayerNorm gain (its bias follows), when LayerNorm is on.
    norm_offsets: Vec<usize>,
    sigma_offset: usize,
    /// Noisy nets: each layer's current noise, and `μ + σ ⊙ ε` for every `[W, b]` (what the
    /// passes read); empty without noise.
    noise: Vec<NoiseFactors>,
    effective: Vec<f32>,
}

impl Mlp {
    /// PyTorch-style init: weight and bias uniform in ±1/√fan_in, drawn from ChaCha8(`seed`)
    /// layer by layer (weight row-major, then bias).
    pub fn new(obs_dim: usize, hidden: &[usize], n_outputs: usize, seed: u64) -> Self {
        let mut sizes = Vec::with_capacity(hidden.len() + 2);
        sizes.push(obs_dim);
        sizes.extend_from_slice(hidden);
        sizes.push(n_outputs);
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        let mut offset = 0;
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            layers.push(LayerLayout {
                fan_in,
                fan_out,
                weight_offset: offset,
                bias_offset: offset + fan_in * fan_out,
            });
            offset += fan_in * fan_out + fan_out;
        }
        let mut params = vec![0.0f32; offset];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for l in &layers {
            let bound = crate::init::fan_in_bound(l.fan_in);
            let end = l.bias_offset + l.fan_out;
            for p in &mut params[l.weight_offset..end] {
                *p = rng.random_range(-bound..bound);
            }
        }
        let linear_len = params.len();
        Self {
            sizes,
            layers,
            params,
            options: TrunkOptions::default(),
            linear_len,
            norm_offsets: Vec::new(),
            sigma_offset: linear_len,
            noise: Vec::new(),
            effective: Vec::new(),
        }
    }

    /// [`Mlp::new`] (the same draws for the linear layers) with `options`' parameters appended:
    /// LayerNorm gains 1 and biases 0, noisy σ = σ₀/√fan_in for weights and biases (Fortunato
    /// et al.'s factorised initialisation). The noise starts at zero: the mean weights.
    pub fn with_options(
        obs_dim: usize,
        hidden: &[usize],
        n_outputs: usize,
        seed: u64,
        options: TrunkOptions,
    ) -> Self {
        let mut mlp = Self::new(obs_dim, hidden, n_outputs, seed);
        mlp.options = options;
        if options.layer_norm {
            for l in &mlp.layers[..mlp.layers.len() - 1] {
                mlp.norm_offsets.push(mlp.params.len());
                mlp.params.extend(std::iter::repeat_n(1.0, l.fan_out));
                mlp.params.extend(std::iter::repeat_n(0.0, l.fan_out));
            }
        }
        mlp.sigma_offset = mlp.params.len();
        if let Some(sigma0) = options.noisy_sigma0 {
            let mut sigma = vec![0.0f32; mlp.linear_len];
            for l in &mlp.layers {
                let s = sigma0 / (l.fan_in.max(1) as f32).sqrt();
                sigma[l.weight_offset..l.bias_offset + l.fan_out].fill(s);
                mlp.noise.push(NoiseFactors::zero(l.fan_in, l.fan_out));
            }
            mlp.params.extend_from_slice(&sigma);
            mlp.effective = mlp.params[..mlp.linear_len].to_vec();
        }
        mlp
    }

    /// The options the network was built with.
    pub fn options(&self) -> TrunkOptions {
        self.options
    }

    /// The `[W, b]` blocks the passes use: `μ + σ ⊙ ε` with noisy layers, the parameters
    /// themselves otherwise.
    fn linear_params(&self) -> &[f32] {
        if self.noise.is_empty() { &self.params[..self.linear_len] } else { &self.effective }
    }

    /// Draws new noise for every noisy layer from ChaCha8(`seed`), layer by layer (no-op
    /// without noise).
    pub fn resample_noise(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for f in &mut self.noise {
            f.resample(&mut rng);
        }
        self.refresh_effective();
    }

    /// Sets every noisy layer's noise to zero: the passes use the mean weights μ.
    pub fn use_mean_weights(&mut self) {
        for f in &mut self.noise {
            f.input.fill(0.0);
            f.output.fill(0.0);
        }
        self.refresh_effective();
    }

    /// Recomputes the effective weights after the parameters or the noise changed.
    pub fn refresh_effective(&mut self) {
        let (linear, sigma) = (&self.params[..self.linear_len], &self.params[self.sigma_offset..]);
        for (l, f) in self.layers.iter().zip(&self.noise) {
            let r = l.weight_offset..l.bias_offset + l.fan_out;
            f.apply(&linear[r.clone()], &sigma[r.clone()], &mut self.effective[r]);
        }
    }

    /// Copies `other`'s parameters and noise (same shape and options).
    pub fn copy_state_from(&mut self, other: &Self) {
        let mid = split_point(other.params.len());
        let (to_lo, to_hi) = self.params.split_at_mut(mid);
        let (from_lo, from_hi) = other.params.split_at(mid);
        split([(to_lo, from_lo), (to_hi, from_hi)], |(to, from)| to.copy_from_slice(from));
        if !self.noise.is_empty() {
            self.noise.clone_from(&other.noise);
            self.effective.copy_from_slice(&other.effective);
        }
    }

    /// LayerNorm and ReLU over the rows of hidden layer `i`'s linear output (in place), keeping
    /// `x̂` and `1/σ` per row for the backward pass; ReLU only without LayerNorm.
    fn finish_hidden(&self, i: usize, out: &mut [f32], norm: &mut NormCache) {
        let Some(&g) = self.norm_offsets.get(i) else {
            return;
        };
        let width = self.layers[i].fan_out;
        let (gain, bias) = (&self.params[g..g + width], &self.params[g + width..g + 2 * width]);
        let rows = out.len() / width;
        let (normed, inv_std) = norm.rows(i, rows, width);
        layer_norm_rows(out, gain, bias, normed, inv_std, true);
    }

    /// Through hidden layer `i`'s LayerNorm backward, rows of `d` (∂L/∂ its output, ReLU mask
    /// applied) in place; adds its gain and bias gradients into `grads` when given.
    fn norm_backward(&self, i: usize, d: &mut [f32], norm: &NormCache, grads: Option<&mut [f32]>) {
        let Some(&g) = self.norm_offsets.get(i) else {
            return;
        };
        let width = self.layers[i].fan_out;
        let gain = &self.params[g..g + width];
        let param_grads = grads.map(|gr| {
            let gain_and_bias = &mut gr[g..g + 2 * width];
            gain_and_bias.fill(0.0);
            gain_and_bias.split_at_mut(width)
        });
        layer_norm_backward_rows(d, gain, &norm.normed[i], &norm.inv_std[i], param_grads);
    }

    /// Layer widths `[obs_dim, hidden…, n_outputs]`.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Layout of every layer, input to output.
    pub fn layers(&self) -> &[LayerLayout] {
        &self.layers
    }

    /// The flat parameter vector.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter vector, mutable (tests perturb it for finite differences).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Each layer's current noise (noisy nets; empty without noise).
    pub fn noise(&self) -> &[NoiseFactors] {
        &self.noise
    }

    /// Offset of the σ blocks in the parameter vector (noisy nets): layer `l`'s σ for its
    /// `[W, b]` lies at `sigma_offset + weight_offset`.
    pub fn sigma_offset(&self) -> usize {
        self.sigma_offset
    }

    /// Offset of each hidden layer's LayerNorm gain (its bias follows); empty without LayerNorm.
    pub fn norm_offsets(&self) -> &[usize] {
        &self.norm_offsets
    }

    /// Checkpoint name of layer `l`: `hidden0`, `hidden1`, …, `out`.
    pub fn layer_name(&self, l: usize) -> String {
        if l + 1 == self.layers.len() { "out".to_string() } else { format!("hidden{l}") }
    }

    /// `(name, shape, range in params)` of every tensor, in file order.
    pub fn tensor_layout(&self) -> Vec<(String, Vec<usize>, std::ops::Range<usize>)> {
        let mut out = Vec::with_capacity(2 * self.layers.len());
        for (i, l) in self.layers.iter().enumerate() {
            let name = self.layer_name(i);
            out.push((format!("{name}/weight"), vec![l.fan_out, l.fan_in], l.weight_offset..l.bias_offset));
            out.push((format!("{name}/bias"), vec![l.fan_out], l.bias_offset..l.bias_offset + l.fan_out));
        }
        for (i, &g) in self.norm_offsets.iter().enumerate() {
            let w = self.layers[i].fan_out;
            let name = self.layer_name(i);
            out.push((format!("{name}/ln_gain"), vec![w], g..g + w));
            out.push((format!("{name}/ln_bias"), vec![w], g + w..g + 2 * w));
        }
        if !self.noise.is_empty() {
            for (i, l) in self.layers.iter().enumerate() {
                let (name, s) = (self.layer_name(i), self.sigma_offset);
                let (w, b) = (s + l.weight_offset, s + l.bias_offset);
                out.push((format!("{name}/weight_sigma"), vec![l.fan_out, l.fan_in], w..b));
                out.push((format!("{name}/bias_sigma"), vec![l.fan_out], b..b + l.fan_out));
            }
        }
        out
    }

    /// Multiply-adds of one forward pass of `batch` rows, times 2 (FLOPs).
    pub fn forward_flops(&self, batch: usize) -> u64 {
        self.layers.iter().map(|l| 2 * (batch * l.fan_in * l.fan_out) as u64).sum()
    }

    /// FLOPs of one backward pass: `δᵀX` for every layer and `δW` for all but the first.
    pub fn backward_flops(&self, batch: usize) -> u64 {
        self.layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let one = 2 * (batch * l.fan_in * l.fan_out) as u64;
                if i == 0 { one } else { 2 * one }
            })
            .sum()
    }

    /// Forward pass of `batch` rows of `obs`; every layer's output stays in `acts`. Each layer
    /// runs as two halves of the batch ([`crate::parallel::split`]): rows are independent, so
    /// the halves compute exactly what one product over the whole batch would.
    pub fn forward_cached(&self, obs: &[f32], batch: usize, acts: &mut Activations) {
        assert_eq!(obs.len(), batch * self.sizes[0], "forward: obs length");
        acts.ensure(&self.sizes, batch);
        let n_layers = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            let (before, rest) = acts.outputs.split_at_mut(i);
            let input: &[f32] = if i == 0 { obs } else { &before[i - 1][..batch * l.fan_in] };
            let out = &mut rest[0][..batch * l.fan_out];
            // With LayerNorm, the hidden layer's ReLU comes after it (`finish_hidden`).
            let relu = i + 1 < n_layers && !self.options.layer_norm;
            if batch == 1 {
                self.layer_forward_one(l, input, out, relu);
            } else {
                let mid = split_point(batch);
                let (in_lo, in_hi) = input.split_at(mid * l.fan_in);
                let (out_lo, out_hi) = out.split_at_mut(mid * l.fan_out);
                split([(in_lo, out_lo), (in_hi, out_hi)], |(x, y)| self.layer_forward_rows(l, x, y, relu));
            }
            self.finish_hidden(i, out, &mut acts.norm);
        }
    }

    /// [`Mlp::forward_cached`] of two networks of the same widths, each on its own batch of
    /// `batch` rows: layer by layer, one part per network ([`crate::parallel::split`]), each
    /// layer's whole batch in one product. Why: the DQN update's online pass over `s` and its
    /// target pass over `s'` are independent, so on two cores each core runs one network's
    /// layer with no operand packed twice and its activations left in its own cache; every
    /// row's values are those of `forward_cached` (rows are independent).
    pub fn forward_cached_pair(first: PairedForward<'_>, second: PairedForward<'_>, batch: usize) {
        assert_eq!(first.net.sizes, second.net.sizes, "forward pair: the networks' widths differ");
        if batch == 1 {
            first.net.forward_cached(first.obs, batch, first.acts);
            second.net.forward_cached(second.obs, batch, second.acts);
            return;
        }
        assert_eq!(first.obs.len(), batch * first.net.sizes[0], "forward pair: first obs length");
        assert_eq!(second.obs.len(), batch * second.net.sizes[0], "forward pair: second obs length");
        first.acts.ensure(&first.net.sizes, batch);
        second.acts.ensure(&second.net.sizes, batch);
        let n_layers = first.net.layers.len();
        for i in 0..n_layers {
            let parts =
                [(first.net, first.obs, &mut *first.acts), (second.net, second.obs, &mut *second.acts)];
            split(parts, |(net, obs, acts)| {
                let l = &net.layers[i];
                let relu = i + 1 < n_layers && !net.options.layer_norm;
                let (before, rest) = acts.outputs.split_at_mut(i);
                let input: &[f32] = if i == 0 { obs } else { &before[i - 1][..batch * l.fan_in] };
                let out = &mut rest[0][..batch * l.fan_out];
                net.layer_forward_rows(l, input, out, relu);
                net.finish_hidden(i, out, &mut acts.norm);
            });
        }
    }

    /// One observation (acting) through layer `l`: a matrix-vector product; sgemm's packing of
    /// W would cost more than the product itself.
    fn layer_forward_one(&self, l: &LayerLayout, input: &[f32], out: &mut [f32], relu: bool) {
        let params = self.linear_params();
        out.copy_from_slice(&params[l.bias_offset..l.bias_offset + l.fan_out]);
        let weight = &params[l.weight_offset..l.bias_offset];
        for (o, w_row) in out.iter_mut().zip(weight.chunks_exact(l.fan_in)) {
            *o += dot(w_row, input);
        }
        if relu {
            for x in out.iter_mut() {
                *x = x.max(0.0);
            }
        }
    }

    /// Rows of a batch through layer `l` (`input` and `out` hold the same rows): bias, one GEMM,
    /// then ReLU on hidden layers. Used for a batch (>1 row) even when given a single row, so a
    /// row's values do not depend on where the batch was split.
    fn layer_forward_rows(&self, l: &LayerLayout, input: &[f32], out: &mut [f32], relu: bool) {
        let rows = out.len() / l.fan_out;
        let params = self.linear_params();
        let bias = &params[l.bias_offset..l.bias_offset + l.fan_out];
        let weight = &params[l.weight_offset..l.bias_offset];
        // out[b, o] = bias[o] + Σ_i input[b, i] · W[o, i]: B = Wᵀ as the strided view (1, fan_in).
        let product = |beta: f32, out: &mut [f32]| {
            gemm(
                (rows, l.fan_in, l.fan_out),
                input,
                (l.fan_in, 1),
                weight,
                (1, l.fan_in),
                beta,
                out,
                (l.fan_out, 1),
            );
        };
        if l.fan_in <= SGEMM_K_BLOCK {
            // One k-block: sgemm rounds `Σ + bias` once whether the bias is in C (β = 1) or
            // added after (β = 0, C not read), so the bias joins the ReLU pass instead of a
            // pass of its own: the same values, one write of the output fewer.
            product(0.0, out);
            for row in out.chunks_exact_mut(l.fan_out) {
                for (x, &b) in row.iter_mut().zip(bias) {
                    let y = *x + b;
                    *x = if relu { y.max(0.0) } else { y };
                }
            }
            return;
        }
        // Wider inputs take several k-blocks, each added to C in turn: the bias must be in C
        // from the start for the values to stay the ones this network has always computed.
        for row in out.chunks_exact_mut(l.fan_out) {
            row.copy_from_slice(bias);
        }
        product(1.0, out);
        if relu {
            for x in out.iter_mut() {
                *x = x.max(0.0);
            }
        }
    }

    /// Backward pass after [`Mlp::forward_cached`] on the same `obs`: `acts.delta` holds
    /// d loss / d output (`batch × n_outputs`); writes d loss / d params into `grads`.
    /// Per layer, two parts ([`crate::parallel::split`]): the layer's weight and bias gradient
    /// (one product, every element's sum over the batch whole and in order), and `δ_prev` (one
    /// product): about the same work for a square hidden layer, and neither packs the other's
    /// operands. The first layer has no `δ_prev`: its weight gradient is split by output units.
    pub fn backward(&self, obs: &[f32], batch: usize, acts: &mut Activations, grads: &mut [f32]) {
        self.backward_with_input(obs, batch, acts, grads, None);
    }

    /// [`Mlp::backward`], and with `input_grad` also d loss / d input (`batch × sizes[0]`; a
    /// pixel encoder in front of the MLP backpropagates it). The parameter gradient is the same.
    pub fn backward_with_input(
        &self,
        obs: &[f32],
        batch: usize,
        acts: &mut Activations,
        grads: &mut [f32],
        input_grad: Option<&mut [f32]>,
    ) {
        assert_eq!(grads.len(), self.params.len(), "backward: grads length");
        let Activations { outputs, delta, delta_prev, norm, .. } = acts;
        for (i, l) in self.layers.iter().enumerate().rev() {
            let input: &[f32] = if i == 0 { obs } else { &outputs[i - 1][..batch * l.fan_in] };
            self.norm_backward(i, &mut delta[..batch * l.fan_out], norm, Some(&mut *grads));
            let d = &delta[..batch * l.fan_out];
            let (dw, db) =
                grads[l.weight_offset..l.bias_offset + l.fan_out].split_at_mut(l.fan_in * l.fan_out);
            if i == 0 {
                let unit_mid = split_point(l.fan_out);
                let (dw_lo, dw_hi) = dw.split_at_mut(unit_mid * l.fan_in);
                let (db_lo, db_hi) = db.split_at_mut(unit_mid);
                split([(0, dw_lo, db_lo), (unit_mid, dw_hi, db_hi)], |(first, dw, db)| {
                    self.weight_gradient_units(l, d, input, first, dw, db);
                });
                if let Some(input_grad) = input_grad {
                    assert_eq!(input_grad.len(), batch * l.fan_in, "backward: input gradient length");
                    // The network's input has no ReLU in front of it.
                    self.delta_through(l, d, input_grad, None);
                }
                break;
            }
            let dp = &mut delta_prev[..batch * l.fan_in];
            split([BackwardPart::Weights(dw, db), BackwardPart::Delta(dp)], |part| match part {
                BackwardPart::Weights(dw, db) => self.weight_gradient_units(l, d, input, 0, dw, db),
                BackwardPart::Delta(dp) => self.delta_through(l, d, dp, Some(input)),
            });
            std::mem::swap(delta, delta_prev);
        }
        // Noisy layers: ∂σ = ∂(effective weight) ⊙ ε; ∂μ is the gradient just formed.
        if !self.noise.is_empty() {
            let (linear, rest) = grads.split_at_mut(self.sigma_offset);
            for (l, f) in self.layers.iter().zip(&self.noise) {
                let r = l.weight_offset..l.bias_offset + l.fan_out;
                f.sigma_gradient(&linear[r.clone()], &mut rest[r]);
            }
        }
    }

    /// Weight and bias gradient of layer `l` for the output units `first..first + db.len()`:
    /// `dW[o, i] = Σ_b δ[b, o] · input[b, i]` (into `dw`, those units' rows) and
    /// `db[o] = Σ_b δ[b, o]`, each sum over the whole batch in batch order.
    fn weight_gradient_units(
        &self,
        l: &LayerLayout,
        d: &[f32],
        input: &[f32],
        first: usize,
        dw: &mut [f32],
        db: &mut [f32],
    ) {
        let (units, batch) = (db.len(), d.len() / l.fan_out);
        // A = δᵀ (those units' columns of δ) as the strided view (1, fan_out).
        gemm(
            (units, batch, l.fan_in),
            &d[first..],
            (1, l.fan_out),
            input,
            (l.fan_in, 1),
            0.0,
            dw,
            (l.fan_in, 1),
        );
        db.fill(0.0);
        for row in d.chunks_exact(l.fan_out) {
            for (g, &x) in db.iter_mut().zip(&row[first..]) {
                *g += x;
            }
        }
    }

    /// `δ_prev[b, i] = Σ_o δ[b, o] · W[o, i]` for the rows of `d` (layer `l`'s output
    /// gradient; `dp` the same rows), then, when `relu_input` (those rows of the layer's input,
    /// the previous layer's ReLU output) is given, through that ReLU: the one home of this step
    /// for [`Mlp::backward`] and [`Mlp::input_gradient`]. Rows are independent.
    fn delta_through(&self, l: &LayerLayout, d: &[f32], dp: &mut [f32], relu_input: Option<&[f32]>) {
        let rows = d.len() / l.fan_out;
        let weight = &self.linear_params()[l.weight_offset..l.bias_offset];
        gemm((rows, l.fan_out, l.fan_in), d, (l.fan_out, 1), weight, (l.fan_in, 1), 0.0, dp, (l.fan_in, 1));
        if let Some(input) = relu_input {
            // Unconditional store (a select, not a branch) so the mask vectorises; the same
            // values as `if h <= 0 { g = 0 }`, 20% of an update when it was a branch.
            for (g, &h) in dp.iter_mut().zip(input) {
                *g = if h <= 0.0 { 0.0 } else { *g };
            }
        }
    }

    /// FLOPs of [`Mlp::input_gradient`]: one `δW` per layer (the first included).
    pub fn input_gradient_flops(&self, batch: usize) -> u64 {
        self.forward_flops(batch)
    }

    /// d loss / d input after [`Mlp::forward_cached`] on the same batch, with `acts`' output
    /// gradient ([`Activations::output_grad_mut`]) holding d loss / d output: writes
    /// `batch × sizes[0]` values into `input_grad`. No parameter gradient is formed (an actor
    /// update needs ∂Q/∂a of the critic, not the critic's weight gradient), so it costs one
    /// `δW` product per layer. Consumes the output gradient (the scratch buffers are reused).
    pub fn input_gradient(&self, batch: usize, acts: &mut Activations, input_grad: &mut [f32]) {
        assert_eq!(input_grad.len(), batch * self.sizes[0], "input_gradient: output length");
        let Activations { outputs, delta, delta_prev, norm, .. } = acts;
        for (i, l) in self.layers.iter().enumerate().rev() {
            self.norm_backward(i, &mut delta[..batch * l.fan_out], norm, None);
            let d = &delta[..batch * l.fan_out];
            if i == 0 {
                // The network's input has no ReLU in front of it.
                self.delta_through(l, d, input_grad, None);
                break;
            }
            let input = &outputs[i - 1][..batch * l.fan_in];
            self.delta_through(l, d, &mut delta_prev[..batch * l.fan_in], Some(input));
            std::mem::swap(delta, delta_prev);
        }
    }
}

/// Polyak averaging of a target's parameters toward the online ones:
/// `θ⁻ ← τθ + (1 − τ)θ⁻` elementwise (DQN's `target.kind = "polyak"`, the actor-critics' τ).
/// Elementwise, so it runs as two index ranges ([`crate::parallel::split`]).
pub fn polyak_update(target: &mut [f32], online: &[f32], tau: f32) {
    assert_eq!(target.len(), online.len(), "polyak: parameter count differs");
    let mid = split_point(target.len());
    let (t_lo, t_hi) = target.split_at_mut(mid);
    let (o_lo, o_hi) = online.split_at(mid);
    split([(t_lo, o_lo), (t_hi, o_hi)], |(target, online)| {
        for (t, &o) in target.iter_mut().zip(online) {
            *t = tau * o + (1.0 - tau) * *t;
        }
    });
}

/// One network's side of [`Mlp::forward_cached_pair`]: the network, its (scaled) input rows,
/// and where its layers' outputs go.
#[derive(Debug)]
pub struct PairedForward<'a> {
    /// The network.
    pub net: &'a Mlp,
    /// `batch × sizes[0]` input rows.
    pub obs: &'a [f32],
    /// Its activations (the last layer's output is the result).
    pub acts: &'a mut Activations,
}

/// One of a hidden layer's two backward parts ([`Mlp::backward`]).
enum BackwardPart<'a> {
    /// Its weight and bias gradient.
    Weights(&'a mut [f32], &'a mut [f32]),
    /// The gradient at its input, through the previous layer's ReLU.
    Delta(&'a mut [f32]),
}

/// Per-layer outputs and backward scratch for batches up to a capacity.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Activations {
    capacity: usize,
    outputs: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
    norm: NormCache,
}

/// What LayerNorm's backward pass needs per hidden layer: `x̂` and `1/σ` of every row (grown
/// to the largest batch once; empty without LayerNorm).
#[derive(Debug, Clone, Default, PartialEq)]
struct NormCache {
    normed: Vec<Vec<f32>>,
    inv_std: Vec<Vec<f32>>,
}

impl NormCache {
    fn rows(&mut self, layer: usize, rows: usize, width: usize) -> (&mut [f32], &mut [f32]) {
        if self.normed.len() <= layer {
            self.normed.resize(layer + 1, Vec::new());
            self.inv_std.resize(layer + 1, Vec::new());
        }
        if self.normed[layer].len() < rows * width {
            self.normed[layer].resize(rows * width, 0.0);
            self.inv_std[layer].resize(rows, 0.0);
        }
        (&mut self.normed[layer][..rows * width], &mut self.inv_std[layer][..rows])
    }
}

impl Activations {
    /// Buffers for batches of up to `batch` rows of a net with layer widths `sizes`.
    pub fn new(sizes: &[usize], batch: usize) -> Self {
        let mut a = Self::default();
        a.ensure(sizes, batch);
        a
    }

    fn ensure(&mut self, sizes: &[usize], batch: usize) {
        if batch <= self.capacity && self.outputs.len() + 1 == sizes.len() {
            return;
        }
        let cap = batch.max(self.capacity);
        let widest = sizes.iter().copied().max().unwrap_or(0);
        self.outputs = sizes[1..].iter().map(|&w| vec![0.0; cap * w]).collect();
        self.delta = vec![0.0; cap * widest];
        self.delta_prev = vec![0.0; cap * widest];
        self.capacity = cap;
    }

    /// Output of the last layer (row-major, `batch × n_outputs`, first `batch` rows valid).
    pub fn output(&self) -> &[f32] {
        self.outputs.last().map_or(&[], Vec::as_slice)
    }

    /// d loss / d output, to be filled before [`Mlp::backward`].
    pub fn output_grad_mut(&mut self) -> &mut [f32] {
        &mut self.delta
    }

    /// The last layer's output and d loss / d output together (a loss reads one and writes
    /// the other).
    pub fn output_and_grad_mut(&mut self) -> (&[f32], &mut [f32]) {
        (self.outputs.last().map_or(&[], Vec::as_slice), &mut self.delta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bias added after the product (fan-in within one sgemm k-block) gives the bytes of
    /// the bias placed in C first, as every layer computed it before: for hidden and output
    /// layers, the published widths and odd ones.
    #[test]
    fn the_bias_after_the_product_is_the_bias_in_c() {
        for (obs_dim, hidden, n_actions, rows) in [(21, vec![256, 256], 9, 256), (23, vec![255, 7], 1, 37)] {
            let net = Mlp::new(obs_dim, &hidden, n_actions, 3);
            let mut rng = ChaCha8Rng::seed_from_u64(8);
            let mut x: Vec<f32> = (0..rows * obs_dim).map(|_| rng.random_range(-3.0..3.0)).collect();
            for (i, l) in net.layers().iter().enumerate() {
                let relu = i + 1 < net.layers().len();
                let mut fused = vec![f32::NAN; rows * l.fan_out]; // β = 0 must not read C
                net.layer_forward_rows(l, &x, &mut fused, relu);
                let mut in_c: Vec<f32> = net.params[l.bias_offset..l.bias_offset + l.fan_out]
                    .iter()
                    .copied()
                    .cycle()
                    .take(rows * l.fan_out)
                    .collect();
                let weight = &net.params[l.weight_offset..l.bias_offset];
                gemm(
                    (rows, l.fan_in, l.fan_out),
                    &x,
                    (l.fan_in, 1),
                    weight,
                    (1, l.fan_in),
                    1.0,
                    &mut in_c,
                    (l.fan_out, 1),
                );
                if relu {
                    in_c.iter_mut().for_each(|v| *v = v.max(0.0));
                }
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fused), bits(&in_c), "layer {i} of {hidden:?}");
                x = fused;
            }
        }
    }
}
