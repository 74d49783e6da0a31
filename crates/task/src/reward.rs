//! Reward as a struct of terms (docs/push-v1.md §Reward). The scalar is their sum, computed in
//! one place ([`RewardTerms::total`]), so a near-term penalty can never hide inside a total.

use serde::Serialize;

/// Weight of object→goal progress.
pub const W_PROGRESS: f64 = 10.0;
/// Weight of gripper→object approach.
pub const W_REACH: f64 = 2.0;
/// Bonus on success.
pub const W_SUCCESS: f64 = 1.0;
/// Penalty per collision onset.
pub const W_COLLISION: f64 = 0.1;
/// Penalty per force-spike onset.
pub const W_FORCE_SPIKE: f64 = 0.05;

/// The reward of one step, term by term (each already weighted and signed).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RewardTerms {
    /// `10·(d_t − d_{t+1})`, d the object–goal xy distance.
    pub progress: f64,
    /// `2·(e_t − e_{t+1})`, e the 3-D gripper–object distance.
    pub reach: f64,
    /// `1.0` on the step that succeeds.
    pub success: f64,
    /// `−0.1` on a collision onset.
    pub collision: f64,
    /// `−0.05` on a force-spike onset.
    pub force_spike: f64,
}

impl RewardTerms {
    /// Term names, in the order [`RewardTerms::as_array`] gives them.
    pub const NAMES: [&'static str; 5] = ["progress", "reach", "success", "collision", "force_spike"];

    /// The weighted terms for one transition.
    pub fn new(
        d: (f64, f64),
        e: (f64, f64),
        success: bool,
        collision_onset: bool,
        force_spike_onset: bool,
    ) -> Self {
        Self {
            progress: W_PROGRESS * (d.0 - d.1),
            reach: W_REACH * (e.0 - e.1),
            success: if success { W_SUCCESS } else { 0.0 },
            collision: if collision_onset { -W_COLLISION } else { 0.0 },
            force_spike: if force_spike_onset { -W_FORCE_SPIKE } else { 0.0 },
        }
    }

    /// The reward: the sum of the terms. The only place the scalar is formed.
    pub fn total(&self) -> f64 {
        self.as_array().iter().sum()
    }

    /// The terms in [`RewardTerms::NAMES`] order.
    pub fn as_array(&self) -> [f64; 5] {
        [self.progress, self.reach, self.success, self.collision, self.force_spike]
    }
}
