//! The layer toolkit beside the linear layers of [`crate::mlp::Mlp`]: LayerNorm and factorised
//! Gaussian noise (noisy nets), each as a forward rule and its exact backward rule.
//!
//! Why functions on rows and flat slices, not layer objects: the MLP keeps every parameter in
//! one flat vector (one Adam, one clip, one Polyak loop, one checkpoint layout), so a layer here
//! is a pair of functions over that vector's ranges and the batch's rows. Each rule is written
//! once and used by the training forward pass, the single-observation acting path and the
//! input-gradient path alike; each is checked against f64 finite differences (tests in `mlp`).
//! Sums run in a fixed order, so values do not depend on the thread count.

use rand::Rng;

/// LayerNorm's ε inside the square root (torch's default).
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// LayerNorm of one row `z` (Ba et al. 2016) in place: `u = g ⊙ (z − μ)/√(σ² + ε) + β` with the
/// row's mean μ and biased variance σ², then ReLU when `relu`. Keeps the normalised row `x̂` in
/// `normalized` and `1/√(σ² + ε)` in `inv_std` for [`layer_norm_backward_row`].
pub fn layer_norm_row(
    z: &mut [f32],
    gain: &[f32],
    bias: &[f32],
    normalized: &mut [f32],
    inv_std: &mut f32,
    relu: bool,
) {
    let n = z.len() as f64;
    let mean = z.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let var = z.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / n;
    let inv = (1.0 / (var + LAYER_NORM_EPS).sqrt()) as f32;
    let mean = mean as f32;
    *inv_std = inv;
    for (((x, h), &g), &b) in z.iter_mut().zip(normalized.iter_mut()).zip(gain).zip(bias) {
        *h = (*x - mean) * inv;
        let u = g * *h + b;
        *x = if relu { u.max(0.0) } else { u };
    }
}

/// Backward of [`layer_norm_row`] (its ReLU already applied to `d`): turns `d` = ∂L/∂u into
/// ∂L/∂z in place, `∂z = inv_std · (∂x̂ − mean(∂x̂) − x̂ · mean(∂x̂ ⊙ x̂))` with `∂x̂ = g ⊙ ∂u`,
/// and adds this row's ∂L/∂g = ∂u ⊙ x̂ and ∂L/∂β = ∂u to `grad_gain` and `grad_bias` when given.
pub fn layer_norm_backward_row(
    d: &mut [f32],
    gain: &[f32],
    normalized: &[f32],
    inv_std: f32,
    param_grads: Option<(&mut [f32], &mut [f32])>,
) {
    if let Some((grad_gain, grad_bias)) = param_grads {
        for (((gg, gb), &du), &h) in
            grad_gain.iter_mut().zip(grad_bias.iter_mut()).zip(d.iter()).zip(normalized)
        {
            *gg += du * h;
            *gb += du;
        }
    }
    let n = d.len() as f64;
    let (mut mean_dh, mut mean_dh_h) = (0.0f64, 0.0f64);
    for ((&du, &g), &h) in d.iter().zip(gain).zip(normalized) {
        let dh = f64::from(du * g);
        mean_dh += dh;
        mean_dh_h += dh * f64::from(h);
    }
    let (mean_dh, mean_dh_h) = ((mean_dh / n) as f32, (mean_dh_h / n) as f32);
    for ((x, &g), &h) in d.iter_mut().zip(gain).zip(normalized) {
        *x = inv_std * (*x * g - mean_dh - h * mean_dh_h);
    }
}

/// Fortunato et al.'s `f(x) = sign(x) √|x|` of a standard normal draw: one factor of the
/// factorised noise.
pub fn noise_factor<R: Rng>(rng: &mut R) -> f32 {
    let x = crate::continuous::standard_normal(rng);
    x.signum() * x.abs().sqrt()
}

/// A noisy linear layer's factors: `ε_W = ε_out ε_inᵀ`, `ε_b = ε_out` (factorised Gaussian).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseFactors {
    /// `f(ε)` per input unit.
    pub input: Vec<f32>,
    /// `f(ε)` per output unit.
    pub output: Vec<f32>,
}

impl NoiseFactors {
    /// Zero noise for a `fan_in → fan_out` layer (the mean weights).
    pub fn zero(fan_in: usize, fan_out: usize) -> Self {
        Self { input: vec![0.0; fan_in], output: vec![0.0; fan_out] }
    }

    /// New factors from `rng`: the inputs' draws, then the outputs'.
    pub fn resample<R: Rng>(&mut self, rng: &mut R) {
        for e in self.input.iter_mut().chain(self.output.iter_mut()) {
            *e = noise_factor(rng);
        }
    }

    /// The effective weight and bias of the layer: `W = μ_W + σ_W ⊙ ε_W`, `b = μ_b + σ_b ⊙ ε_b`
    /// (`mean` and `sigma` are the layer's `[W, b]` blocks, `out` receives it).
    pub fn apply(&self, mean: &[f32], sigma: &[f32], out: &mut [f32]) {
        let fan_in = self.input.len();
        let (w_len, n_out) = (fan_in * self.output.len(), self.output.len());
        for (o, &eo) in self.output.iter().enumerate() {
            let row = o * fan_in..(o + 1) * fan_in;
            for (((y, &m), &s), &ei) in
                out[row.clone()].iter_mut().zip(&mean[row.clone()]).zip(&sigma[row]).zip(&self.input)
            {
                *y = m + s * (eo * ei);
            }
        }
        for o in 0..n_out {
            out[w_len + o] = mean[w_len + o] + sigma[w_len + o] * self.output[o];
        }
    }

    /// ∂L/∂σ from ∂L/∂(effective `[W, b]`): `∂σ_W = ∂W ⊙ ε_W`, `∂σ_b = ∂b ⊙ ε_b` (∂L/∂μ is ∂L/∂W
    /// itself).
    pub fn sigma_gradient(&self, grad_effective: &[f32], grad_sigma: &mut [f32]) {
        let fan_in = self.input.len();
        let w_len = fan_in * self.output.len();
        for (o, &eo) in self.output.iter().enumerate() {
            let row = o * fan_in..(o + 1) * fan_in;
            for ((g, &d), &ei) in
                grad_sigma[row.clone()].iter_mut().zip(&grad_effective[row]).zip(&self.input)
            {
                *g = d * (eo * ei);
            }
            grad_sigma[w_len + o] = grad_effective[w_len + o] * eo;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_norm_normalises_and_its_backward_matches_finite_differences() {
        let z0 = [0.3f32, -1.2, 2.5, 0.7, -0.1];
        let gain = [1.5f32, 0.5, -0.8, 1.0, 2.0];
        let bias = [0.1f32, 0.0, -0.2, 0.3, 0.05];
        let upstream = [0.4f32, -0.3, 0.9, -0.5, 0.2];
        // Loss = Σ upstream ⊙ LN(z), in f64 for the numeric derivative.
        let loss = |z: &[f64]| -> f64 {
            let n = z.len() as f64;
            let m = z.iter().sum::<f64>() / n;
            let v = z.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
            let inv = 1.0 / (v + LAYER_NORM_EPS).sqrt();
            z.iter()
                .enumerate()
                .map(|(i, x)| {
                    f64::from(upstream[i]) * (f64::from(gain[i]) * (x - m) * inv + f64::from(bias[i]))
                })
                .sum()
        };
        let mut z = z0;
        let (mut h, mut inv) = ([0.0f32; 5], 0.0f32);
        layer_norm_row(&mut z, &gain, &bias, &mut h, &mut inv, false);
        let mean_h: f32 = h.iter().sum::<f32>() / 5.0;
        let var_h: f32 = h.iter().map(|x| (x - mean_h).powi(2)).sum::<f32>() / 5.0;
        assert!(mean_h.abs() < 1e-6 && (var_h - 1.0).abs() < 1e-4, "x̂ has mean 0 and variance 1");
        let mut d = upstream;
        let (mut gg, mut gb) = ([0.0f32; 5], [0.0f32; 5]);
        layer_norm_backward_row(&mut d, &gain, &h, inv, Some((&mut gg, &mut gb)));
        let z64: Vec<f64> = z0.iter().map(|&x| f64::from(x)).collect();
        for i in 0..5 {
            let step = 1e-6;
            let (mut up, mut down) = (z64.clone(), z64.clone());
            up[i] += step;
            down[i] -= step;
            let numeric = (loss(&up) - loss(&down)) / (2.0 * step);
            assert!((numeric - f64::from(d[i])).abs() < 1e-4, "∂z[{i}]: {numeric} vs {}", d[i]);
            assert!((f64::from(gg[i]) - f64::from(upstream[i] * h[i])).abs() < 1e-7);
            assert_eq!(gb[i], upstream[i]);
        }
    }

    #[test]
    fn zero_sigma_gives_the_mean_weights_exactly() {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
        let mut f = NoiseFactors::zero(3, 2);
        f.resample(&mut rng);
        assert!(f.input.iter().chain(&f.output).all(|e| *e != 0.0));
        let mean: Vec<f32> = (0..8).map(|i| i as f32 * 0.25 - 1.0).collect();
        let mut out = vec![f32::NAN; 8];
        f.apply(&mean, &[0.0; 8], &mut out);
        assert_eq!(out, mean);
        let sigma = [0.5f32; 8];
        f.apply(&mean, &sigma, &mut out);
        // Row 1, column 2 of the 2 × 3 weight.
        assert_eq!(out[3 + 2], mean[5] + 0.5 * (f.output[1] * f.input[2]));
        assert_eq!(out[6 + 1], mean[7] + 0.5 * f.output[1]);
    }
}
