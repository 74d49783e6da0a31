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

/// Rows normalised together by [`layer_norm_rows`] and [`layer_norm_backward_rows`]. Each row's
/// sums stay its own f64 chain in index order, so the bytes are those of one row at a time; the
/// group's independent chains keep the floating-point unit busy instead of waiting out one
/// chain's latency.
const ROWS_AT_ONCE: usize = 8;

/// LayerNorm (Ba et al. 2016) of each `gain.len()`-wide row of `z` in place:
/// `u = g ⊙ (z − μ)/√(σ² + ε) + β` with the row's mean μ and biased variance σ², then ReLU when
/// `relu`. Keeps each row's normalised `x̂` in `normalized` and its `1/√(σ² + ε)` in `inv_std`
/// (one per row) for [`layer_norm_backward_rows`].
pub fn layer_norm_rows(
    z: &mut [f32],
    gain: &[f32],
    bias: &[f32],
    normalized: &mut [f32],
    inv_std: &mut [f32],
    relu: bool,
) {
    let width = gain.len();
    for r in row_groups(z.len() / width) {
        let e = r.start * width..r.end * width;
        let (z, h, s) = (&mut z[e.clone()], &mut normalized[e], &mut inv_std[r.clone()]);
        if r.len() == ROWS_AT_ONCE {
            norm_group::<ROWS_AT_ONCE>(z, gain, bias, h, s, relu);
        } else {
            norm_group::<1>(z, gain, bias, h, s, relu);
        }
    }
}

/// Consecutive row ranges covering `rows`: groups of [`ROWS_AT_ONCE`], then the rest one by one.
fn row_groups(rows: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    let grouped = rows / ROWS_AT_ONCE * ROWS_AT_ONCE;
    (0..grouped).step_by(ROWS_AT_ONCE).map(|r| r..r + ROWS_AT_ONCE).chain((grouped..rows).map(|r| r..r + 1))
}

/// [`layer_norm_rows`] of `N` consecutive rows.
fn norm_group<const N: usize>(
    z: &mut [f32],
    gain: &[f32],
    bias: &[f32],
    normalized: &mut [f32],
    inv_std: &mut [f32],
    relu: bool,
) {
    let width = gain.len();
    let n = width as f64;
    let rows: [&[f32]; N] = std::array::from_fn(|r| &z[r * width..(r + 1) * width]);
    // Each sum starts from −0.0, as `Iterator::sum` of f64 does.
    let mut sum = [-0.0f64; N];
    for j in 0..width {
        for (s, row) in sum.iter_mut().zip(&rows) {
            *s += f64::from(row[j]);
        }
    }
    let mean = sum.map(|s| s / n);
    let mut squares = [-0.0f64; N];
    for j in 0..width {
        for ((s, row), &m) in squares.iter_mut().zip(&rows).zip(&mean) {
            *s += (f64::from(row[j]) - m).powi(2);
        }
    }
    for r in 0..N {
        let inv = (1.0 / (squares[r] / n + LAYER_NORM_EPS).sqrt()) as f32;
        let mean = mean[r] as f32;
        inv_std[r] = inv;
        let rows = r * width..(r + 1) * width;
        for (((x, h), &g), &b) in
            z[rows.clone()].iter_mut().zip(normalized[rows].iter_mut()).zip(gain).zip(bias)
        {
            *h = (*x - mean) * inv;
            let u = g * *h + b;
            *x = if relu { u.max(0.0) } else { u };
        }
    }
}

/// Backward of [`layer_norm_rows`] (its ReLU already applied to `d`): turns each row of
/// `d` = ∂L/∂u into ∂L/∂z in place, `∂z = inv_std · (∂x̂ − mean(∂x̂) − x̂ · mean(∂x̂ ⊙ x̂))` with
/// `∂x̂ = g ⊙ ∂u`, and adds ∂L/∂g = Σ ∂u ⊙ x̂ and ∂L/∂β = Σ ∂u over the rows (in row order) to
/// `grad_gain` and `grad_bias` when given.
pub fn layer_norm_backward_rows(
    d: &mut [f32],
    gain: &[f32],
    normalized: &[f32],
    inv_std: &[f32],
    param_grads: Option<(&mut [f32], &mut [f32])>,
) {
    let width = gain.len();
    if let Some((grad_gain, grad_bias)) = param_grads {
        for (du, h) in d.chunks_exact(width).zip(normalized.chunks_exact(width)) {
            for (((gg, gb), &du), &h) in grad_gain.iter_mut().zip(grad_bias.iter_mut()).zip(du).zip(h) {
                *gg += du * h;
                *gb += du;
            }
        }
    }
    for r in row_groups(d.len() / width) {
        let e = r.start * width..r.end * width;
        let (d, h, s) = (&mut d[e.clone()], &normalized[e], &inv_std[r.clone()]);
        if r.len() == ROWS_AT_ONCE {
            norm_backward_group::<ROWS_AT_ONCE>(d, gain, h, s);
        } else {
            norm_backward_group::<1>(d, gain, h, s);
        }
    }
}

/// [`layer_norm_backward_rows`]' input gradient of `N` consecutive rows.
fn norm_backward_group<const N: usize>(d: &mut [f32], gain: &[f32], normalized: &[f32], inv_std: &[f32]) {
    let width = gain.len();
    let n = width as f64;
    let rows: [(&[f32], &[f32]); N] =
        std::array::from_fn(|r| (&d[r * width..(r + 1) * width], &normalized[r * width..(r + 1) * width]));
    let (mut mean_dh, mut mean_dh_h) = ([0.0f64; N], [0.0f64; N]);
    for (j, &g) in gain.iter().enumerate() {
        for ((m, mh), (du, h)) in mean_dh.iter_mut().zip(mean_dh_h.iter_mut()).zip(&rows) {
            let dh = f64::from(du[j] * g);
            *m += dh;
            *mh += dh * f64::from(h[j]);
        }
    }
    for r in 0..N {
        let (mean_dh, mean_dh_h) = ((mean_dh[r] / n) as f32, (mean_dh_h[r] / n) as f32);
        let rows = r * width..(r + 1) * width;
        for ((x, &g), &h) in d[rows.clone()].iter_mut().zip(gain).zip(&normalized[rows]) {
            *x = inv_std[r] * (*x * g - mean_dh - h * mean_dh_h);
        }
    }
}

/// Fortunato et al.'s `f(x) = sign(x) √|x|` of a standard normal draw: one factor of the
/// factorised noise.
pub fn noise_factor<R: Rng>(rng: &mut R) -> f32 {
    let x = crate::init::standard_normal(rng);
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
        layer_norm_rows(&mut z, &gain, &bias, &mut h, std::slice::from_mut(&mut inv), false);
        let mean_h: f32 = h.iter().sum::<f32>() / 5.0;
        let var_h: f32 = h.iter().map(|x| (x - mean_h).powi(2)).sum::<f32>() / 5.0;
        assert!(mean_h.abs() < 1e-6 && (var_h - 1.0).abs() < 1e-4, "x̂ has mean 0 and variance 1");
        let mut d = upstream;
        let (mut gg, mut gb) = ([0.0f32; 5], [0.0f32; 5]);
        layer_norm_backward_rows(&mut d, &gain, &h, &[inv], Some((&mut gg, &mut gb)));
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

    /// Rows normalised eight at a time give the bytes of each row alone, forward and backward,
    /// the parameter gradients' row order included (11 rows: one group of eight and three alone).
    #[test]
    fn rows_in_groups_equal_rows_one_at_a_time_bit_for_bit() {
        use rand::SeedableRng;
        let (width, rows) = (37, 11);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut draw = |n: usize, scale: f32| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(-1.0f32..1.0) * scale).collect()
        };
        let (z0, gain, bias, up) =
            (draw(rows * width, 3.0), draw(width, 1.5), draw(width, 0.5), draw(rows * width, 1.0));
        let run = |rows_per_call: usize| {
            let (mut z, mut h, mut inv) = (z0.clone(), vec![0.0f32; rows * width], vec![0.0f32; rows]);
            let (mut d, mut gg, mut gb) = (up.clone(), vec![0.0f32; width], vec![0.0f32; width]);
            for first in (0..rows).step_by(rows_per_call) {
                let r = first..(first + rows_per_call).min(rows);
                let e = r.start * width..r.end * width;
                layer_norm_rows(
                    &mut z[e.clone()],
                    &gain,
                    &bias,
                    &mut h[e.clone()],
                    &mut inv[r.clone()],
                    true,
                );
                layer_norm_backward_rows(&mut d[e.clone()], &gain, &h[e], &inv[r], Some((&mut gg, &mut gb)));
            }
            [z, h, inv, d, gg, gb].map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>())
        };
        assert_eq!(run(rows), run(1));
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
