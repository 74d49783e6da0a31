//! The losses, value and derivative in one place: the TD regression losses, and the softmax
//! and cross-entropy of distributional values.
//!
//! Why separate: the analytic backward pass and the finite-difference test must agree on the
//! exact definition. Huber is torch's `smooth_l1_loss` with β = 1 (SB3's DQN loss); MSE is
//! `mse_loss` (CleanRL's). Both are averaged over the batch.

use serde::{Deserialize, Serialize};

/// Loss on the TD residual `x = Q(s, a) − y`, averaged over the batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// `0.5 x²` for |x| < 1, `|x| − 0.5` otherwise.
    Huber,
    /// `x²`.
    Mse,
}

impl Loss {
    /// Loss of one residual.
    pub fn value(self, x: f64) -> f64 {
        match self {
            Self::Huber if x.abs() < 1.0 => 0.5 * x * x,
            Self::Huber => x.abs() - 0.5,
            Self::Mse => x * x,
        }
    }

    /// d loss / d x of one residual.
    pub fn derivative(self, x: f32) -> f32 {
        match self {
            Self::Huber => x.clamp(-1.0, 1.0),
            Self::Mse => 2.0 * x,
        }
    }
}

/// Softmax of `logits` into `probs` (max subtracted first), and `log Σ exp(logits)` for the
/// cross-entropy.
pub fn softmax(logits: &[f32], probs: &mut [f32]) -> f64 {
    // f32 exponentials (the arguments are ≤ 0, so every term is in (0, 1]), summed in f64 in
    // atom order, then one reciprocal: a distributional head computes a softmax per action and
    // row on every forward pass.
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f64;
    for (p, &l) in probs.iter_mut().zip(logits) {
        let e = (l - max).exp();
        *p = e;
        sum += f64::from(e);
    }
    let inv = (1.0 / sum) as f32;
    for p in probs.iter_mut() {
        *p *= inv;
    }
    f64::from(max) + sum.ln()
}

/// Cross-entropy `−Σ_j m_j log p_j` of target `m` against `softmax(logits)` (with
/// [`softmax`]'s `log Σ exp`), in f64.
pub fn cross_entropy(logits: &[f32], log_sum_exp: f64, target: &[f32]) -> f64 {
    logits.iter().zip(target).map(|(&l, &m)| -f64::from(m) * (f64::from(l) - log_sum_exp)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_and_cross_entropy_agree_with_their_definitions() {
        let logits = [0.3f32, -1.0, 2.0];
        let mut p = [0.0f32; 3];
        let lse = softmax(&logits, &mut p);
        let direct: f64 = logits.iter().map(|&l| f64::from(l).exp()).sum::<f64>().ln();
        // The exponentials are f32 (about 1e-7 relative each), their sum f64.
        assert!((lse - direct).abs() < 1e-6, "{lse} vs {direct}");
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        let m = [0.2f32, 0.3, 0.5];
        let ce = cross_entropy(&logits, lse, &m);
        let want: f64 = m.iter().zip(&p).map(|(&m, &p)| -f64::from(m) * f64::from(p).ln()).sum();
        assert!((ce - want).abs() < 1e-6);
    }
}
