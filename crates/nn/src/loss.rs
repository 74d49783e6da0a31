//! The TD regression losses, value and derivative in one place.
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
