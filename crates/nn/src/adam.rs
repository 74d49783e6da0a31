//! Adam (Kingma & Ba, 2015) and global-norm gradient clipping over a flat parameter vector.
//!
//! Why flat: the MLP keeps all its weights and biases in one `Vec<f32>`, so the optimizer, the
//! clipping, Polyak averaging and checkpointing are each one loop with no per-layer bookkeeping.
//! The arithmetic is torch's (`torch.optim.Adam`, `clip_grad_norm_`), which equals the published
//! rule with bias correction.

/// Adam hyperparameters and state (first and second moments, step count).
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// Learning rate α.
    pub lr: f32,
    /// Decay of the first moment β₁ (0.9).
    pub beta1: f32,
    /// Decay of the second moment β₂ (0.999).
    pub beta2: f32,
    /// ε added to √v̂ (1e-8, as torch).
    pub eps: f32,
    step: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Zero moments for `n_params` parameters, torch's default betas.
    pub fn new(n_params: usize, lr: f32, eps: f32) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps, step: 0, m: vec![0.0; n_params], v: vec![0.0; n_params] }
    }

    /// Steps taken so far (t of the bias correction).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// First moment m.
    pub fn first_moment(&self) -> &[f32] {
        &self.m
    }

    /// Second moment v.
    pub fn second_moment(&self) -> &[f32] {
        &self.v
    }

    /// Replaces the state (for resume). Lengths must match the parameter count.
    pub fn set_state(&mut self, step: u64, m: &[f32], v: &[f32]) -> bool {
        if m.len() != self.m.len() || v.len() != self.v.len() {
            return false;
        }
        self.step = step;
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        true
    }

    /// One Adam step: `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
    /// `θ ← θ − α · m̂ / (√v̂ + ε)` with `m̂ = m/(1−β₁ᵗ)`, `v̂ = v/(1−β₂ᵗ)`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        self.check_lengths(params.len(), grads.len());
        let rule = self.advance();
        rule.apply(params, grads, &mut self.m, &mut self.v);
    }

    /// [`Adam::step`] with the gradient first multiplied by `grad_scale` when given (the
    /// clip's coefficient, [`clip_coefficient`]; the scaled gradient stays in `grads`), as two
    /// parameter ranges ([`crate::parallel::split`]): the same values as scaling then stepping,
    /// element by element.
    pub fn step_split(&mut self, params: &mut [f32], grads: &mut [f32], grad_scale: Option<f32>) {
        self.check_lengths(params.len(), grads.len());
        let rule = self.advance();
        let mid = crate::parallel::split_point(params.len());
        let (p_lo, p_hi) = params.split_at_mut(mid);
        let (g_lo, g_hi) = grads.split_at_mut(mid);
        let (m_lo, m_hi) = self.m.split_at_mut(mid);
        let (v_lo, v_hi) = self.v.split_at_mut(mid);
        crate::parallel::split([(p_lo, g_lo, m_lo, v_lo), (p_hi, g_hi, m_hi, v_hi)], |(p, g, m, v)| {
            if let Some(scale) = grad_scale {
                scale_gradient(g, scale);
            }
            rule.apply(p, g, m, v);
        });
    }

    fn check_lengths(&self, params: usize, grads: usize) {
        assert_eq!(params, self.m.len(), "Adam: parameter count changed");
        assert_eq!(grads, self.m.len(), "Adam: gradient length differs");
    }

    /// Counts the step and returns its per-element rule (the bias corrections of step t).
    fn advance(&mut self) -> AdamRule {
        self.step += 1;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let bias1 = 1.0 - f64::from(self.beta1).powi(t);
        let bias2 = 1.0 - f64::from(self.beta2).powi(t);
        // torch's arrangement: step = lr / bias1, denom = sqrt(v) / sqrt(bias2) + eps.
        AdamRule {
            step_size: (f64::from(self.lr) / bias1) as f32,
            inv_sqrt_bias2: (1.0 / bias2.sqrt()) as f32,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
        }
    }
}

/// One step's constants; [`AdamRule::apply`] is the one home of the per-parameter update.
#[derive(Debug, Clone, Copy)]
struct AdamRule {
    step_size: f32,
    inv_sqrt_bias2: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
}

impl AdamRule {
    /// The update of each parameter from its gradient and moments (any index range).
    fn apply(&self, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            let denom = v.sqrt() * self.inv_sqrt_bias2 + eps;
            *p -= self.step_size * *m / denom;
        }
    }
}

/// Global L2 norm of the gradient: `√(Σ g²)` with the sum in f64, in parameter order, rounded to
/// f32 ([`ordered_norm`]: the definition, which every trained byte depends on).
///
/// Why it is not simply that loop: an f64 sum in order is one long dependency chain, on one
/// thread while the other core waits. So the squares are summed
/// in two halves ([`crate::parallel::split`]), each in eight lanes, and the f32 result is
/// *certified* to be the ordered one ([`certified_norm`]): every square is exact in f64, so any
/// two summation orders of them agree to a bound known in advance, and when no f32 rounding
/// boundary of the root lies within that bound the two roundings are the same number. Only
/// otherwise (about one update in 10⁴, and any NaN or ∞) is the ordered sum computed.
pub fn global_norm(grads: &[f32]) -> f32 {
    if grads.is_empty() {
        return ordered_norm(grads); // −0.0, as the ordered sum's fold starts there
    }
    let (lo, hi) = grads.split_at(crate::parallel::split_point(grads.len()));
    let (mut lo_sum, mut hi_sum) = (0.0f64, 0.0f64);
    crate::parallel::split([(lo, &mut lo_sum), (hi, &mut hi_sum)], |(g, sum)| *sum = unordered_square_sum(g));
    certified_norm(lo_sum + hi_sum, grads.len()).unwrap_or_else(|| ordered_norm(grads))
}

/// The definition of [`global_norm`]: squares summed in f64 in parameter order.
pub fn ordered_norm(grads: &[f32]) -> f32 {
    grads.iter().map(|&g| f64::from(g) * f64::from(g)).sum::<f64>().sqrt() as f32
}

/// `Σ g²` in f64 in eight independent lanes (vectorises; another summation order).
fn unordered_square_sum(grads: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = grads.chunks_exact(8);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (lane, &g) in lanes.iter_mut().zip(chunk) {
            *lane += f64::from(g) * f64::from(g);
        }
    }
    let mut sum: f64 = lanes.iter().sum();
    for &g in rest {
        sum += f64::from(g) * f64::from(g);
    }
    sum
}

/// `√S as f32` of the ordered sum `S` of `n` exact f64 squares, given `approx`, the same squares
/// summed in another order, when that value can be told from `approx`; `None` otherwise.
///
/// The bound: any f64 summation of `n` non-negative terms lies within a relative γₙ = n·u/(1−n·u)
/// of the exact sum (u = 2⁻⁵³; Higham, *Accuracy and Stability of Numerical Algorithms*, §4.2),
/// so the ordered sum lies within about 2γₙ of `approx`; the margin, 4γₙ + 4u, also covers the
/// rounding of the interval's ends. `sqrt` (correctly rounded) and the cast to f32 (to nearest)
/// are both monotone, so if both ends of the interval give the same f32, so does every point of
/// it, the ordered sum included.
pub fn certified_norm(approx: f64, n: usize) -> Option<f32> {
    let nu = n as f64 * (f64::EPSILON / 2.0);
    if !approx.is_finite() || nu >= 1e-6 {
        return None;
    }
    let margin = 4.0 * nu / (1.0 - nu) + 2.0 * f64::EPSILON;
    let low = (approx * (1.0 - margin)).sqrt() as f32;
    let high = (approx * (1.0 + margin)).sqrt() as f32;
    (low == high).then_some(low)
}

/// Scales `grads` so its global norm is at most `max_norm` (torch's `clip_grad_norm_`:
/// factor `max_norm / (norm + 1e-6)`, applied only when below 1). Returns the norm before
/// clipping. `max_norm = inf` never scales.
pub fn clip_by_global_norm(grads: &mut [f32], max_norm: f32) -> f32 {
    let norm = global_norm(grads);
    if let Some(coef) = clip_coefficient(norm, max_norm) {
        scale_gradient(grads, coef);
    }
    norm
}

/// The factor the clip scales a gradient of global norm `norm` by: `max_norm / (norm + 1e-6)`
/// when that is below 1, `None` otherwise (torch's `clip_grad_norm_`).
pub fn clip_coefficient(norm: f32, max_norm: f32) -> Option<f32> {
    let coef = max_norm / (norm + 1e-6);
    (coef < 1.0).then_some(coef)
}

fn scale_gradient(grads: &mut [f32], coef: f32) {
    for g in grads.iter_mut() {
        *g *= coef;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam by the paper's Algorithm 1 in f64, written independently of [`Adam::step`].
    fn paper_adam(theta: &mut [f64], m: &mut [f64], v: &mut [f64], g: &[f64], t: i32, lr: f64, eps: f64) {
        let (b1, b2) = (0.9f64, 0.999f64);
        for i in 0..theta.len() {
            m[i] = b1 * m[i] + (1.0 - b1) * g[i];
            v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
            let m_hat = m[i] / (1.0 - b1.powi(t));
            let v_hat = v[i] / (1.0 - b2.powi(t));
            theta[i] -= lr * m_hat / (v_hat.sqrt() + eps);
        }
    }

    #[test]
    fn first_step_is_hand_computed() {
        // t = 1: m̂ = g, v̂ = g², so Δθ = −lr · g / (|g| + ε).
        let mut p = [1.0f32, -2.0, 0.5];
        let g = [0.5f32, -0.25, 4.0];
        let mut adam = Adam::new(3, 0.1, 1e-8);
        adam.step(&mut p, &g);
        let expected = [
            1.0 - 0.1 * 0.5 / (0.5 + 1e-8),
            -2.0 + 0.1 * 0.25 / (0.25 + 1e-8),
            0.5 - 0.1 * 4.0 / (4.0 + 1e-8),
        ];
        for (a, e) in p.iter().zip(expected) {
            assert!((f64::from(*a) - e).abs() < 1e-6, "{a} vs {e}");
        }
        // m = 0.1 g, v = 0.001 g² after one step (f32 `1 − β` is exact to ~5e-5 relative).
        assert!((adam.first_moment()[0] / 0.05 - 1.0).abs() < 1e-5);
        assert!((adam.second_moment()[2] / 0.016 - 1.0).abs() < 1e-4);
    }

    #[test]
    fn second_step_is_hand_computed() {
        // θ₀ = 0, g₁ = 1, g₂ = −1, lr = 0.01:
        // m₁ = 0.1, v₁ = 0.001; m̂ = 1, v̂ = 1 → θ₁ = −0.01 (ε ignored at this precision).
        // m₂ = 0.09 − 0.1 = −0.01, v₂ = 0.000999 + 0.001 = 0.001999;
        // m̂ = −0.01/0.19 = −0.0526316, v̂ = 0.001999/0.001999 = 1 → θ₂ = −0.01 + 0.000526316.
        let mut p = [0.0f32];
        let mut adam = Adam::new(1, 0.01, 1e-8);
        adam.step(&mut p, &[1.0]);
        assert!((p[0] + 0.01).abs() < 1e-7, "{}", p[0]);
        adam.step(&mut p, &[-1.0]);
        let expected = -0.01 + 0.01 * (0.01 / 0.19);
        assert!((f64::from(p[0]) - expected).abs() < 1e-7, "{} vs {expected}", p[0]);
        assert_eq!(adam.step_count(), 2);
    }

    #[test]
    fn matches_the_published_rule_over_many_steps() {
        let n = 4;
        let mut p = vec![0.3f32, -0.7, 1.1, 0.0];
        let mut theta: Vec<f64> = p.iter().map(|&x| f64::from(x)).collect();
        let (mut m, mut v) = (vec![0.0; n], vec![0.0; n]);
        let mut adam = Adam::new(n, 1e-3, 1e-8);
        for t in 1..=50 {
            let g: Vec<f64> = (0..n).map(|i| ((t * 7 + i * 3) as f64).sin()).collect();
            let g32: Vec<f32> = g.iter().map(|&x| x as f32).collect();
            adam.step(&mut p, &g32);
            paper_adam(&mut theta, &mut m, &mut v, &g, t as i32, 1e-3, 1e-8);
        }
        for (a, b) in p.iter().zip(&theta) {
            assert!((f64::from(*a) - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn the_fast_norm_is_the_ordered_norm_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut cases, mut uncertified, mut orders_differ) = (0, 0, 0);
        for size in [1usize, 2, 7, 8, 9, 100, 1000, 73_737, 140_000] {
            for _ in 0..if size > 10_000 { 60 } else { 400 } {
                // Magnitudes spread over up to 40 decades, so the sum's order matters in f64.
                let spread = rng.random_range(0.0..40.0f64);
                let g: Vec<f32> = (0..size)
                    .map(|_| {
                        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                        (sign * 10f64.powf(rng.random_range(-spread / 2.0..spread / 2.0))) as f32
                    })
                    .collect();
                let halves = unordered_square_sum(&g[..size / 2]) + unordered_square_sum(&g[size / 2..]);
                uncertified += usize::from(certified_norm(halves, size).is_none());
                let ordered: f64 = g.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
                orders_differ += usize::from(halves.to_bits() != ordered.to_bits());
                assert_eq!(global_norm(&g).to_bits(), ordered_norm(&g).to_bits(), "size {size}");
                cases += 1;
            }
        }
        assert!(uncertified * 100 < cases, "{uncertified} of {cases} fell back to the ordered sum");
        // The certificate did work: the two f64 sums themselves differed in many cases.
        assert!(orders_differ * 4 > cases, "only {orders_differ} of {cases} sums differed by order");
    }

    #[test]
    fn a_sum_near_an_f32_rounding_boundary_is_not_certified() {
        // The root of `approx` lies exactly half-way between two adjacent f32 values: no order
        // of summation can be told apart from another there, so the ordered sum must be used.
        let r = 1.5f32;
        let mid = (f64::from(r) + f64::from(r.next_up())) / 2.0;
        assert_eq!(certified_norm(mid * mid, 1000), None);
        assert_eq!(certified_norm(f64::from(r) * f64::from(r), 1000), Some(r));
        assert_eq!(certified_norm(0.0, 10), Some(0.0));
        assert_eq!(certified_norm(f64::NAN, 10), None);
        assert_eq!(certified_norm(f64::INFINITY, 10), None);
        // And through `global_norm`, NaN and ∞ gradients give the ordered sum's answer.
        assert!(global_norm(&[1.0, f32::NAN]).is_nan());
        assert_eq!(global_norm(&[f32::INFINITY, 1.0]), f32::INFINITY);
    }

    #[test]
    fn clipping_scales_to_the_max_norm_and_reports_the_original() {
        let mut g = [3.0f32, 4.0]; // norm 5
        let norm = clip_by_global_norm(&mut g, 1.0);
        assert!((norm - 5.0).abs() < 1e-6);
        assert!((global_norm(&g) - 1.0).abs() < 1e-5);
        assert!((g[0] / g[1] - 0.75).abs() < 1e-6, "direction kept");
        let mut small = [0.3f32, 0.4];
        assert!((clip_by_global_norm(&mut small, 1.0) - 0.5).abs() < 1e-6);
        assert_eq!(small, [0.3, 0.4], "below the max the gradient is untouched");
        let mut big = [1e6f32, -1e6];
        clip_by_global_norm(&mut big, f32::INFINITY);
        assert_eq!(big, [1e6, -1e6], "inf never clips");
    }
}
