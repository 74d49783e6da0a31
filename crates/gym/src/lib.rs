//! The interface between environments and learners, with Gymnasium's semantics.
//!
//! Why a crate of its own: the agent must learn *any* environment (it is tested on small MDPs
//! whose true Q is known) and the evaluator must evaluate *any* policy, so neither may depend on
//! MuJoCo. Both depend on this crate; `task` implements [`Env`] for push-v1.
//!
//! Semantics, fixed here once:
//! - [`Env::step`] returns a [`Step`] with `terminated` (the MDP ended: bootstrapping stops) and
//!   `truncated` (a time limit cut the episode: the value of the next state still counts)
//!   kept apart. Never both collapsed into one `done`.
//! - The environment never auto-resets: after a terminated or truncated step the caller calls
//!   [`Env::reset`]. `Step::obs` is always the true next observation.
//! - Observations are `f32` slices of a fixed length; actions are indices into a discrete set.

use std::fmt;

/// One transition's outcome, as Gymnasium's `step` returns it.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<I> {
    /// Observation after the action (never the first observation of a next episode).
    pub obs: Vec<f32>,
    /// Scalar reward (for push-v1 the sum of the reward terms in `info`).
    pub reward: f64,
    /// The episode reached a terminal state: the TD target does not bootstrap.
    pub terminated: bool,
    /// The episode was cut by a time limit: the TD target bootstraps through it.
    pub truncated: bool,
    /// Environment-specific detail (reward terms, events, end reason).
    pub info: I,
}

impl<I> Step<I> {
    /// True when the episode is over for either reason; the caller must reset.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A discrete-action environment with Gymnasium semantics.
pub trait Env {
    /// What [`Env::reset`] takes besides the seed (push-v1: a panel condition).
    type Condition;
    /// Per-step detail carried in [`Step::info`].
    type Info: Clone + fmt::Debug + Send;
    /// Error type for invalid input (an out-of-range action, an invalid condition).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Length of every observation vector.
    fn obs_dim(&self) -> usize;
    /// Number of discrete actions; valid actions are `0..n_actions()`.
    fn n_actions(&self) -> usize;
    /// Starts an episode drawn from `seed` alone under `condition`; returns the first observation.
    fn reset(&mut self, seed: u64, condition: &Self::Condition) -> Result<Vec<f32>, Self::Error>;
    /// Applies one action. Calling it after the episode ended is an error, not a silent reset.
    fn step(&mut self, action: usize) -> Result<Step<Self::Info>, Self::Error>;
}

/// Anything that picks an action from an observation (greedy DQN, scripted, random).
pub trait Policy {
    /// The action for `obs`. Deterministic policies ignore nothing but may keep state
    /// between calls of one episode; [`Policy::reset`] clears it.
    fn act(&mut self, obs: &[f32]) -> usize;
    /// Called at the start of each episode with its seed.
    fn reset(&mut self, _episode_seed: u64) {}
    /// A short stable name for tables (`scripted`, `random`, `dqn`).
    fn name(&self) -> &str;
}

/// The TD target `y = r + γ·(1 − terminated)·B(s′)`, the one place the project writes it (the
/// learner's update, its training audit and the evaluator all call this): a termination ends
/// the return, a truncation bootstraps through. `discount` is γ (γᵐ for an m-step return).
/// The product is formed as `(γ · (1 − terminated)) · B`, in that order, for every caller.
pub fn td_target<T>(reward: T, discount: T, terminated: bool, next_value: T) -> T
where
    T: Copy + From<u8> + std::ops::Add<Output = T> + std::ops::Mul<Output = T>,
{
    let not_done = T::from(u8::from(!terminated));
    reward + discount * not_done * next_value
}

/// A stable 64-bit hash (FNV-1a) of bytes: the same on every build and platform, so a hash
/// printed in a log identifies the same data anywhere. Not for security.
pub fn stable_hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// [`stable_hash`] of the little-endian bytes of an `f32` slice (the audit's `obs_hash`).
pub fn hash_f32s(values: &[f32]) -> u64 {
    let mut bytes = Vec::with_capacity(values.len() * 4);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    stable_hash(&bytes)
}

/// [`stable_hash`] of the little-endian bytes of an `f64` slice (MuJoCo state hashes).
pub fn hash_f64s(values: &[f64]) -> u64 {
    let mut bytes = Vec::with_capacity(values.len() * 8);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    stable_hash(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_published_vectors() {
        // Test vectors from the FNV reference (Fowler/Noll/Vo), 64-bit FNV-1a.
        assert_eq!(stable_hash(b""), 0xcbf29ce484222325);
        assert_eq!(stable_hash(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(stable_hash(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn td_target_stops_at_termination_and_bootstraps_through_truncation() {
        assert_eq!(td_target(1.0f64, 0.5, false, 3.0), 2.5);
        assert_eq!(td_target(1.0f64, 0.5, true, 3.0), 1.0);
        assert_eq!(td_target(-0.25f32, 0.9, false, 2.0), -0.25 + 0.9 * 2.0);
    }

    #[test]
    fn f32_hash_sees_every_bit() {
        let a = [1.0f32, 2.0, 3.0];
        let mut b = a;
        b[2] = f32::from_bits(b[2].to_bits() ^ 1);
        assert_ne!(hash_f32s(&a), hash_f32s(&b));
        assert_eq!(hash_f32s(&a), hash_f32s(&[1.0, 2.0, 3.0]));
    }
}
