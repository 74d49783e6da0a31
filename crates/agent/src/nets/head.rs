//! Output heads over the MLP's last layer: a Q per action (the plain head, which is the MLP's
//! output itself), dueling `V + A − mean A`, and categorical values (C51, HL-Gauss) whose Q is
//! the distribution's mean; with the TD loss each head trains on.
//!
//! Why a module of its own: every head is one forward rule from the raw output row to logits
//! and values, and its exact backward rule, used by the training step, acting and the audit
//! alike. The plain head never enters here: its values are the MLP's output, untouched, so the
//! published DQN's bytes do not depend on this code.

use crate::nets::distributional::Support;
use crate::nets::qnet::TdBatch;
use nn::loss::Loss;
use nn::loss::{cross_entropy, softmax};
use serde::{Deserialize, Serialize};

/// The output head (`head`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadKind {
    /// One linear output (or distribution) per action.
    #[default]
    Q,
    /// V + A − mean A.
    Dueling,
}

impl HeadKind {
    /// `true` for the default.
    pub fn is_q(&self) -> bool {
        *self == HeadKind::Q
    }
}

/// The head's shape: dueling or not, and the values' support (none: one number per action).
#[derive(Debug, Clone, PartialEq)]
pub struct HeadSpec {
    /// `q` or `dueling`.
    pub kind: HeadKind,
    /// Number of actions.
    pub n_actions: usize,
    /// C51 atoms or HL-Gauss bins; `None` for scalar values.
    pub support: Option<Support>,
}

impl HeadSpec {
    /// One scalar Q per action, straight from the MLP (the plain head).
    pub fn plain(n_actions: usize) -> Self {
        Self { kind: HeadKind::Q, n_actions, support: None }
    }

    /// `true` for the plain head (the MLP's output is Q).
    pub fn is_plain(&self) -> bool {
        self.kind == HeadKind::Q && self.support.is_none()
    }

    /// Values per action: the support's size, or 1.
    pub fn points(&self) -> usize {
        self.support.as_ref().map_or(1, Support::len)
    }

    /// Width of the MLP's output this head reads: `A·K`, plus `K` for the dueling value stream
    /// (which comes first).
    pub fn raw_width(&self) -> usize {
        let per_action = self.n_actions * self.points();
        match self.kind {
            HeadKind::Q => per_action,
            HeadKind::Dueling => self.points() + per_action,
        }
    }

    /// One row's logits (`A × K`, action-major) from its raw output: a copy, or dueling's
    /// `V_j + (A_{a,j} − mean_a A_{a,j})` per point `j`.
    pub fn combine(&self, raw: &[f32], logits: &mut [f32]) {
        let (n, k) = (self.n_actions, self.points());
        match self.kind {
            HeadKind::Q => logits.copy_from_slice(raw),
            HeadKind::Dueling => {
                let (value, advantage) = raw.split_at(k);
                for j in 0..k {
                    let mean = (0..n).map(|a| advantage[a * k + j]).sum::<f32>() / n as f32;
                    for a in 0..n {
                        logits[a * k + j] = value[j] + (advantage[a * k + j] - mean);
                    }
                }
            }
        }
    }

    /// Backward of [`HeadSpec::combine`]: ∂L/∂raw from ∂L/∂logits of one row.
    pub fn combine_backward(&self, d_logits: &[f32], d_raw: &mut [f32]) {
        let (n, k) = (self.n_actions, self.points());
        match self.kind {
            HeadKind::Q => d_raw.copy_from_slice(d_logits),
            HeadKind::Dueling => {
                let (d_value, d_advantage) = d_raw.split_at_mut(k);
                for j in 0..k {
                    let total = (0..n).map(|a| d_logits[a * k + j]).sum::<f32>();
                    d_value[j] = total;
                    let mean = total / n as f32;
                    for a in 0..n {
                        d_advantage[a * k + j] = d_logits[a * k + j] - mean;
                    }
                }
            }
        }
    }

    /// One row's Q per action from its logits: the logits themselves (scalar values), or the
    /// mean of each action's softmax over the support (whose probabilities go to `probs`).
    pub fn values(&self, logits: &[f32], probs: &mut [f32], q: &mut [f32]) {
        let Some(support) = &self.support else {
            q.copy_from_slice(logits);
            return;
        };
        let k = support.len();
        for ((l, p), qa) in logits.chunks_exact(k).zip(probs.chunks_exact_mut(k)).zip(q.iter_mut()) {
            softmax(l, p);
            *qa = support.mean(p);
        }
    }

    /// The head's forward pass over `batch` raw rows into `bufs` (logits, probabilities, Q).
    pub fn forward(&self, raw: &[f32], batch: usize, bufs: &mut HeadBuffers) {
        let (r, w, n) = (self.raw_width(), self.n_actions * self.points(), self.n_actions);
        bufs.ensure(batch, w, n);
        for b in 0..batch {
            let logits = &mut bufs.logits[b * w..(b + 1) * w];
            self.combine(&raw[b * r..(b + 1) * r], logits);
            self.values(logits, &mut bufs.probs[b * w..(b + 1) * w], &mut bufs.q[b * n..(b + 1) * n]);
        }
    }

    /// The TD loss of a batch after [`HeadSpec::forward`], and its gradient ∂L/∂raw into
    /// `d_raw` (`batch × raw_width`). Scalar values: `w_i · loss(Q(s_i, a_i) − y_i)`; C51 and
    /// HL-Gauss: `w_i · CE(m_i, p(s_i, a_i))` against `batch.target_probs`; each averaged over
    /// the batch (`w_i` = 1 without importance weights). Writes the TD error `y − Q(s, a)` (on
    /// the mean) per row; returns the summed loss and the summed `Q(s, a)`.
    pub fn td_loss(
        &self,
        bufs: &mut HeadBuffers,
        batch: &TdBatch<'_>,
        loss: Loss,
        td_errors: &mut [f32],
        d_raw: &mut [f32],
    ) -> (f64, f64) {
        let (n, k, r) = (self.n_actions, self.points(), self.raw_width());
        let w = n * k;
        let rows = batch.actions.len();
        let inv_batch = 1.0 / rows as f32;
        let (mut loss_sum, mut q_sum) = (0.0f64, 0.0f64);
        let HeadBuffers { logits, probs, q, d_logits } = bufs;
        d_logits.resize(w, 0.0);
        for (b, &a) in batch.actions.iter().enumerate() {
            assert!(a < n, "action {a} out of range");
            let weight = batch.weights.map_or(1.0, |ws| ws[b]);
            let q_sa = q[b * n + a];
            td_errors[b] = batch.targets[b] - q_sa;
            q_sum += f64::from(q_sa);
            d_logits.fill(0.0);
            let chosen = &mut d_logits[a * k..(a + 1) * k];
            if self.support.is_none() {
                let x = q_sa - batch.targets[b];
                loss_sum += f64::from(weight) * loss.value(f64::from(x));
                chosen[0] = weight * loss.derivative(x) * inv_batch;
            } else {
                let m = &batch.target_probs.expect("a distributional head trains on target probabilities")
                    [b * k..(b + 1) * k];
                let row = b * w + a * k..b * w + (a + 1) * k;
                let l = &logits[row.clone()];
                let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let log_sum_exp = f64::from(max)
                    + l.iter().map(|&x| (f64::from(x) - f64::from(max)).exp()).sum::<f64>().ln();
                loss_sum += f64::from(weight) * cross_entropy(l, log_sum_exp, m);
                for ((g, &p), &mj) in chosen.iter_mut().zip(&probs[row]).zip(m) {
                    *g = weight * (p - mj) * inv_batch;
                }
            }
            self.combine_backward(d_logits, &mut d_raw[b * r..(b + 1) * r]);
        }
        (loss_sum, q_sum)
    }
}

/// A head's per-batch buffers, grown once to the largest batch seen.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeadBuffers {
    /// `batch × A × K` logits (scalar values: the Q-values).
    pub logits: Vec<f32>,
    /// `batch × A × K` probabilities (distributional values only).
    pub probs: Vec<f32>,
    /// `batch × A` Q-values (the means).
    pub q: Vec<f32>,
    /// One row's ∂L/∂logits.
    d_logits: Vec<f32>,
}

impl HeadBuffers {
    fn ensure(&mut self, batch: usize, width: usize, n_actions: usize) {
        if self.logits.len() < batch * width {
            self.logits.resize(batch * width, 0.0);
            self.probs.resize(batch * width, 0.0);
        }
        if self.q.len() < batch * n_actions {
            self.q.resize(batch * n_actions, 0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dqn::config::{SupportSettings, ValueKind};

    fn dueling(n_actions: usize, support: Option<Support>) -> HeadSpec {
        HeadSpec { kind: HeadKind::Dueling, n_actions, support }
    }

    #[test]
    fn dueling_is_v_plus_a_minus_mean_a_exactly() {
        let head = dueling(3, None);
        let raw = [0.5f32, 1.0, -2.0, 4.0];
        let mut logits = [0.0f32; 3];
        head.combine(&raw, &mut logits);
        let mean = (1.0f32 + -2.0 + 4.0) / 3.0;
        assert_eq!(logits, [0.5 + (1.0 - mean), 0.5 + (-2.0 - mean), 0.5 + (4.0 - mean)]);
        let (mut p, mut q) = ([0.0f32; 3], [0.0f32; 3]);
        head.values(&logits, &mut p, &mut q);
        assert_eq!(q, logits, "scalar values: Q is the combined output");
    }

    /// ∂/∂raw of `Σ c ⊙ logits` (a linear probe of the output), by central differences in f64.
    fn check_combine_gradient(head: &HeadSpec, raw: &[f32]) {
        let w = head.n_actions * head.points();
        let probe: Vec<f32> = (0..w).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut d_raw = vec![0.0f32; raw.len()];
        head.combine_backward(&probe, &mut d_raw);
        let f = |x: &[f32]| {
            let mut l = vec![0.0f32; w];
            head.combine(x, &mut l);
            l.iter().zip(&probe).map(|(&a, &c)| f64::from(a) * f64::from(c)).sum::<f64>()
        };
        for i in 0..raw.len() {
            let h = 1e-2f32;
            let (mut up, mut down) = (raw.to_vec(), raw.to_vec());
            up[i] += h;
            down[i] -= h;
            let numeric = (f(&up) - f(&down)) / f64::from(2.0 * h);
            assert!((numeric - f64::from(d_raw[i])).abs() < 1e-4, "∂raw[{i}]: {numeric} vs {}", d_raw[i]);
        }
    }

    #[test]
    fn dueling_gradients_match_finite_differences() {
        check_combine_gradient(&dueling(4, None), &[0.3, -0.2, 0.9, 1.5, -0.7]);
        let support = Support::new(&SupportSettings {
            kind: ValueKind::C51,
            points: 3,
            v_min: -1.0,
            v_max: 1.0,
            sigma: 0.0,
        });
        let raw: Vec<f32> = (0..3 + 2 * 3).map(|i| (i as f32 * 0.71).cos()).collect();
        check_combine_gradient(&dueling(2, Some(support)), &raw);
    }

    #[test]
    fn categorical_loss_gradient_matches_finite_differences() {
        let support = Support::new(&SupportSettings {
            kind: ValueKind::C51,
            points: 4,
            v_min: -1.0,
            v_max: 2.0,
            sigma: 0.0,
        });
        let head = dueling(3, Some(support));
        let rows = 2;
        let raw: Vec<f32> = (0..rows * head.raw_width()).map(|i| (i as f32 * 1.3).sin()).collect();
        let actions = [2usize, 0];
        let target_probs = [0.1f32, 0.2, 0.3, 0.4, 0.0, 0.5, 0.5, 0.0];
        let weights = [0.5f32, 1.0];
        let targets = [0.5f32, 0.25];
        let loss_of = |raw: &[f32]| {
            let mut bufs = HeadBuffers::default();
            head.forward(raw, rows, &mut bufs);
            let mut d = vec![0.0f32; raw.len()];
            let batch = TdBatch {
                obs: &[],
                actions: &actions,
                targets: &targets,
                weights: Some(&weights),
                target_probs: Some(&target_probs),
            };
            let (l, _) = head.td_loss(&mut bufs, &batch, Loss::Mse, &mut [0.0; 2], &mut d);
            (l / rows as f64, d)
        };
        let (_, grad) = loss_of(&raw);
        for i in 0..raw.len() {
            let h = 1e-3f32;
            let (mut up, mut down) = (raw.clone(), raw.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss_of(&up).0 - loss_of(&down).0) / f64::from(2.0 * h);
            assert!((numeric - f64::from(grad[i])).abs() < 2e-4, "∂raw[{i}]: {numeric} vs {}", grad[i]);
        }
    }
}
