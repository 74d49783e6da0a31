//! Distributional values: C51's support and projection (Bellemare et al. 2017) and HL-Gauss's
//! histogram target (Farebrother et al. 2024), each formula written once.
//!
//! Why its own module: the learner's update, the network's loss and the tests must agree on
//! these definitions to the bit, and the hand-computed tests read best against a few short
//! functions. Both represent a value as probabilities on fixed points; the value the project
//! reports (greedy action, every Q in the audit, the TD error) is the distribution's mean.

pub use nn::loss::{cross_entropy, softmax};
use serde::{Deserialize, Serialize};

/// The value representation (`value`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueKind {
    /// One number per action, regressed with `loss`.
    #[default]
    Scalar,
    /// C51's categorical distribution and projected target.
    C51,
    /// HL-Gauss histogram, cross-entropy on a Gaussian around the scalar target.
    HlGauss,
}

impl ValueKind {
    /// `true` for the default.
    pub fn is_scalar(&self) -> bool {
        *self == ValueKind::Scalar
    }
}

impl ValueKind {
    /// The TOML spelling.
    pub fn name(self) -> &'static str {
        match self {
            ValueKind::Scalar => "scalar",
            ValueKind::C51 => "c51",
            ValueKind::HlGauss => "hl_gauss",
        }
    }
}

/// A distributional value's support with its defaults filled in ([`crate::DqnConfig::support`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportSettings {
    /// C51 or HL-Gauss.
    pub kind: ValueKind,
    /// Atoms (C51) or bins (HL-Gauss).
    pub points: usize,
    /// Lower end.
    pub v_min: f64,
    /// Upper end.
    pub v_max: f64,
    /// HL-Gauss σ (0 for C51).
    pub sigma: f64,
}

/// The fixed points of a distributional value and how its targets are built.
#[derive(Debug, Clone, PartialEq)]
pub struct Support {
    /// C51 or HL-Gauss.
    pub kind: ValueKind,
    /// C51: the atoms `z_j = v_min + j Δz`, Δz = (v_max − v_min)/(K − 1). HL-Gauss: the bin
    /// centres `v_min + (j + ½) w`, w = (v_max − v_min)/K.
    pub points: Vec<f32>,
    /// Lower end of the support.
    pub v_min: f64,
    /// Upper end of the support.
    pub v_max: f64,
    /// HL-Gauss: the target Gaussian's σ (0: all mass in the target's bin).
    pub sigma: f64,
}

impl Support {
    /// The support a config describes.
    pub fn new(s: &SupportSettings) -> Self {
        let k = s.points;
        let points = match s.kind {
            ValueKind::HlGauss => {
                let w = (s.v_max - s.v_min) / k as f64;
                (0..k).map(|j| (s.v_min + (j as f64 + 0.5) * w) as f32).collect()
            }
            _ => {
                let dz = (s.v_max - s.v_min) / (k - 1) as f64;
                (0..k).map(|j| (s.v_min + j as f64 * dz) as f32).collect()
            }
        };
        Self { kind: s.kind, points, v_min: s.v_min, v_max: s.v_max, sigma: s.sigma }
    }

    /// Number of atoms or bins.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True for an empty support (never built by [`Support::new`]).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The distribution's mean `Σ_j p_j z_j` (summed in atom order, in f64).
    pub fn mean(&self, probs: &[f32]) -> f32 {
        probs.iter().zip(&self.points).map(|(&p, &z)| f64::from(p) * f64::from(z)).sum::<f64>() as f32
    }

    /// The distribution's standard deviation around its mean.
    pub fn std(&self, probs: &[f32]) -> f32 {
        let m = f64::from(self.mean(probs));
        let var: f64 =
            probs.iter().zip(&self.points).map(|(&p, &z)| f64::from(p) * (f64::from(z) - m).powi(2)).sum();
        var.max(0.0).sqrt() as f32
    }

    /// The scalar target as the support can represent it: clipped to [v_min, v_max] for C51,
    /// and to the outermost bin centres for HL-Gauss (a histogram's mean cannot leave them).
    pub fn clip(&self, y: f32) -> f64 {
        let (first, last) = (self.points[0], self.points[self.points.len() - 1]);
        match self.kind {
            ValueKind::HlGauss => f64::from(y).clamp(f64::from(first), f64::from(last)),
            _ => f64::from(y).clamp(self.v_min, self.v_max),
        }
    }

    /// C51's projection of the target distribution `r + γ' z` (γ' = γᵐ (1 − terminated)) with
    /// next-state probabilities `next_probs` onto the atoms: each shifted atom is clipped to
    /// [v_min, v_max] and its mass split between the two atoms around it in proportion to
    /// closeness (all of it to one atom when it lands on one). Writes `out` (sums to 1).
    pub fn project(&self, next_probs: &[f32], reward: f32, discount: f32, out: &mut [f32]) {
        let k = self.points.len();
        let dz = (self.v_max - self.v_min) / (k - 1) as f64;
        let mut mass = vec![0.0f64; k];
        for (&p, &z) in next_probs.iter().zip(&self.points) {
            let tz = (f64::from(reward) + f64::from(discount) * f64::from(z)).clamp(self.v_min, self.v_max);
            let b = ((tz - self.v_min) / dz).clamp(0.0, (k - 1) as f64);
            let (lo, hi) = (b.floor() as usize, b.ceil() as usize);
            let p = f64::from(p);
            if lo == hi {
                mass[lo] += p;
            } else {
                mass[lo] += p * (hi as f64 - b);
                mass[hi] += p * (b - lo as f64);
            }
        }
        for (o, m) in out.iter_mut().zip(mass) {
            *o = m as f32;
        }
    }

    /// HL-Gauss's target histogram for the scalar target `y`: the mass of N(y', σ²) in each
    /// bin, renormalised to the support [v_min, v_max], with y' = [`Support::clip`]`(y)`. σ = 0
    /// puts all mass in y′'s bin. Writes `out` (sums to 1).
    pub fn hl_gauss_target(&self, y: f32, out: &mut [f32]) {
        let k = self.points.len();
        let (lo, hi) = (self.v_min, self.v_max);
        let y = self.clip(y);
        let w = (hi - lo) / k as f64;
        if self.sigma <= 0.0 {
            let bin = (((y - lo) / w).floor() as usize).min(k - 1);
            out.fill(0.0);
            out[bin] = 1.0;
            return;
        }
        let cdf = |x: f64| 0.5 * (1.0 + libm::erf((x - y) / (self.sigma * std::f64::consts::SQRT_2)));
        let total = cdf(hi) - cdf(lo);
        let mut below = cdf(lo);
        for (j, o) in out.iter_mut().enumerate() {
            let edge = if j + 1 == k { hi } else { lo + (j + 1) as f64 * w };
            let above = cdf(edge);
            *o = ((above - below) / total) as f32;
            below = above;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c51(points: usize, v_min: f64, v_max: f64) -> Support {
        Support::new(&SupportSettings { kind: ValueKind::C51, points, v_min, v_max, sigma: 0.0 })
    }

    #[test]
    fn c51_projection_of_a_hand_built_target_equals_the_hand_computed_result() {
        // Atoms −2, −1, 0, 1, 2. Next-state mass 0.5 on −1, 0.5 on 2; r = 0.5, γ' = 0.5:
        // shifted atoms 0.5·z + 0.5 → −1 ↦ 0.0 (on atom 0), 2 ↦ 1.5 (half on 1, half on 2).
        let s = c51(5, -2.0, 2.0);
        let mut out = [0.0f32; 5];
        s.project(&[0.0, 0.5, 0.0, 0.0, 0.5], 0.5, 0.5, &mut out);
        assert_eq!(out, [0.0, 0.0, 0.5, 0.25, 0.25]);
        // Clipping: r = 3 pushes every atom past v_max: all mass on the top atom.
        s.project(&[0.2, 0.2, 0.2, 0.2, 0.2], 3.0, 0.5, &mut out);
        assert_eq!(out, [0.0, 0.0, 0.0, 0.0, 1.0]);
        // A terminal transition (γ' = 0) puts the reward's mass on its two neighbours:
        // r = −0.25 lies between atoms −1 (index 1) and 0 (index 2), 0.25 from 0.
        s.project(&[0.1, 0.2, 0.3, 0.2, 0.2], -0.25, 0.0, &mut out);
        assert_eq!(out, [0.0, 0.25, 0.75, 0.0, 0.0]);
        assert!((s.mean(&out) + 0.25).abs() < 1e-7, "an unclipped projection keeps the mean");
    }

    #[test]
    fn hl_gauss_target_sums_to_one_and_its_mean_is_the_clipped_target_within_half_a_bin() {
        // 40 bins of width 0.2 on [−2, 6], centres −1.9 … 5.9. Near the support's ends the
        // renormalised Gaussian is cut, which pulls its mean inward: within half a bin
        // everywhere for σ = 0.5 bin widths, and in the interior for the paper's 0.75.
        let support = |sigma: f64| {
            Support::new(&SupportSettings {
                kind: ValueKind::HlGauss,
                points: 40,
                v_min: -2.0,
                v_max: 6.0,
                sigma,
            })
        };
        let half_bin = 0.5 * 8.0 / 40.0;
        let mut out = vec![0.0f32; 40];
        let everywhere = [-5.0f32, -2.0, -1.93, 0.0, 0.37, 2.5, 5.99, 6.0, 11.0];
        let interior = [-1.5f32, 0.0, 0.37, 2.5, 5.5];
        for (s, ys) in [(support(0.1), &everywhere[..]), (support(0.15), &interior[..])] {
            for &y in ys {
                s.hl_gauss_target(y, &mut out);
                let total: f64 = out.iter().map(|&p| f64::from(p)).sum();
                assert!((total - 1.0).abs() < 1e-6, "y = {y}: sums to {total}");
                assert!(out.iter().all(|&p| p >= 0.0));
                let clipped = y.clamp(-1.9, 5.9);
                let mean = s.mean(&out);
                assert!(
                    (mean - clipped).abs() <= half_bin,
                    "σ {}, y = {y}: mean {mean}, clipped {clipped}",
                    s.sigma
                );
            }
        }
        // σ = 0: a one-hot on the target's bin.
        let hard = support(0.0);
        hard.hl_gauss_target(0.37, &mut out);
        assert_eq!(out.iter().filter(|&&p| p == 1.0).count(), 1);
        assert!((hard.mean(&out) - 0.37).abs() <= half_bin);
    }
}
