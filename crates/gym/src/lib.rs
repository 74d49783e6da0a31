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
//! - An environment declares its [`ActionSpace`] (discrete with `n` actions, or a box with its
//!   dimension and bounds), as Gymnasium's `action_space` does, and [`Env::step`] takes an
//!   action of that space ([`ActionRef`]). One trait for every action type, so the trainer, the
//!   evaluator, the audit and the Python package each have one path, not a copy per type.
//! - Observations are `f32` tensors, row-major, of [`Env::observation_shape`] (a flat vector of
//!   [`Env::obs_dim`] values unless an environment says otherwise, as an image would).
//! - An observation that holds an image says so in its [`ObsLayout`]: a vector first, then the
//!   stacked frames' pixels, each a `u8` value carried exactly as an `f32`. One `f32` row per
//!   observation keeps one path through policies, the trainer and the evaluator; the layout
//!   tells a replay buffer it may store each frame once, as bytes.

use std::fmt;

use serde::Serialize;

/// An environment's action space, Gymnasium's `Discrete(n)` or `Box(low, high, (dim,))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionSpace {
    /// Actions are indices `0..n`.
    Discrete {
        /// Number of actions.
        n: usize,
    },
    /// Actions are `dim` values in `[low, high]` (an environment clips a value outside the
    /// bounds or refuses it, and says which in its docs).
    Box {
        /// Length of every action vector.
        dim: usize,
        /// Lower bound of every value.
        low: f32,
        /// Upper bound of every value.
        high: f32,
    },
}

impl ActionSpace {
    /// The number of actions, or the action vector's length.
    pub fn size(&self) -> usize {
        match *self {
            Self::Discrete { n } => n,
            Self::Box { dim, .. } => dim,
        }
    }

    /// True for a discrete space.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Self::Discrete { .. })
    }

    /// `Ok` when `action` belongs to this space's kind and shape: an index below `n`, or `dim`
    /// finite values (bounds are the environment's to clip or refuse). The one action check
    /// every environment and caller shares.
    pub fn check(&self, action: ActionRef<'_>) -> Result<(), ActionError> {
        match (*self, action) {
            (Self::Discrete { n }, ActionRef::Index(index)) if index < n => Ok(()),
            (Self::Discrete { n }, ActionRef::Index(index)) => Err(ActionError::OutOfRange { index, n }),
            (Self::Box { dim, .. }, ActionRef::Vector(v)) => {
                if v.len() != dim {
                    return Err(ActionError::Length { expected: dim, got: v.len() });
                }
                match v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                    Some((index, &value)) => Err(ActionError::NonFinite { index, value }),
                    None => Ok(()),
                }
            }
            (space, action) => Err(ActionError::Kind { space: space.to_string(), action: action.describe() }),
        }
    }

    /// The index of a checked discrete action.
    pub fn index_of(&self, action: ActionRef<'_>) -> Result<usize, ActionError> {
        self.check(action)?;
        action.index().ok_or_else(|| ActionError::Kind { space: self.to_string(), action: action.describe() })
    }
}

impl fmt::Display for ActionSpace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Discrete { n } => write!(f, "Discrete({n})"),
            Self::Box { dim, low, high } => write!(f, "Box({low}, {high}, ({dim},))"),
        }
    }
}

/// One action, borrowed: what [`Env::step`] takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionRef<'a> {
    /// An index of a discrete space.
    Index(usize),
    /// The values of a box action.
    Vector(&'a [f32]),
}

impl<'a> ActionRef<'a> {
    /// The index, for a discrete action.
    pub fn index(self) -> Option<usize> {
        match self {
            Self::Index(i) => Some(i),
            Self::Vector(_) => None,
        }
    }

    /// The values, for a box action.
    pub fn vector(self) -> Option<&'a [f32]> {
        match self {
            Self::Index(_) => None,
            Self::Vector(v) => Some(v),
        }
    }

    /// The action in words, for errors (`the action index 3`, `the action vector [0.5, 1.0]`).
    pub fn describe(self) -> String {
        match self {
            Self::Index(i) => format!("the action index {i}"),
            Self::Vector(v) => format!("the action vector {v:?}"),
        }
    }
}

/// One action, owned: what a [`Policy`] returns and a recorded transition keeps (serialised
/// as the bare index or the bare list of values).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Action {
    /// An index of a discrete space.
    Index(usize),
    /// The values of a box action, as the policy chose them (before any clip).
    Vector(Vec<f32>),
}

impl Action {
    /// Borrowed, as [`Env::step`] takes it.
    pub fn as_ref(&self) -> ActionRef<'_> {
        match self {
            Self::Index(i) => ActionRef::Index(*i),
            Self::Vector(v) => ActionRef::Vector(v),
        }
    }

    /// The index, for a discrete action.
    pub fn index(&self) -> Option<usize> {
        self.as_ref().index()
    }

    /// The values, for a box action.
    pub fn vector(&self) -> Option<&[f32]> {
        self.as_ref().vector()
    }
}

/// An action that does not belong to the space it was given to.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// A vector given to a discrete space, or an index to a box.
    #[error("{action} does not belong to the action space {space}")]
    Kind {
        /// The space, as [`ActionSpace`]'s `Display` writes it.
        space: String,
        /// The action, as [`ActionRef::describe`] writes it.
        action: String,
    },
    /// An index at or past `n`.
    #[error("action {index} is out of range (valid: 0..{n})")]
    OutOfRange {
        /// The index given.
        index: usize,
        /// The number of actions.
        n: usize,
    },
    /// A vector of the wrong length.
    #[error("action vector has {got} values; the space's dimension is {expected}")]
    Length {
        /// The space's dimension.
        expected: usize,
        /// The vector's length.
        got: usize,
    },
    /// A NaN or infinite value.
    #[error("action component {index} is {value}, not a finite number")]
    NonFinite {
        /// Its position in the vector.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// The image part of an observation: the last `frames` RGB frames of `height × width` pixels,
/// stacked along the channels (channels-last, `3 · frames` channels, oldest frame first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ImageShape {
    /// Frame height, pixels.
    pub height: usize,
    /// Frame width, pixels.
    pub width: usize,
    /// Frames stacked.
    pub frames: usize,
}

impl ImageShape {
    /// Bytes of one RGB frame.
    pub fn frame_len(&self) -> usize {
        self.height * self.width * 3
    }

    /// Values of the stacked image: `height × width × 3 · frames`.
    pub fn stacked_len(&self) -> usize {
        self.frame_len() * self.frames
    }

    /// Channels of the stacked image.
    pub fn channels(&self) -> usize {
        3 * self.frames
    }
}

/// What an observation row holds: `vector` values, then, with an image, its
/// [`ImageShape::stacked_len`] pixel values (integers 0..=255 as `f32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ObsLayout {
    /// Leading values that are not pixels (the whole observation without an image).
    pub vector: usize,
    /// The image after them, if any.
    pub image: Option<ImageShape>,
}

impl ObsLayout {
    /// A plain vector of `dim` values.
    pub fn flat(dim: usize) -> Self {
        Self { vector: dim, image: None }
    }

    /// Values of one observation row.
    pub fn len(&self) -> usize {
        self.vector + self.image.map_or(0, |i| i.stacked_len())
    }

    /// True when a row holds nothing.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl fmt::Display for ObsLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.image {
            None => write!(f, "a vector of {}", self.vector),
            Some(i) => write!(
                f,
                "a vector of {} and {} stacked {}×{} RGB frames",
                self.vector, i.frames, i.height, i.width
            ),
        }
    }
}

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

/// An environment with Gymnasium semantics, over any [`ActionSpace`].
pub trait Env {
    /// What [`Env::reset`] takes besides the seed (push-v1: a panel condition).
    type Condition;
    /// Per-step detail carried in [`Step::info`].
    type Info: Clone + fmt::Debug + Send;
    /// Error type for invalid input (an action outside the space, an invalid condition).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Length of every observation (the product of [`Env::observation_shape`]).
    fn obs_dim(&self) -> usize;
    /// The shape of every observation tensor, row-major; a flat vector by default.
    fn observation_shape(&self) -> Vec<usize> {
        vec![self.obs_dim()]
    }
    /// What an observation row holds; a flat vector of [`Env::obs_dim`] values by default.
    fn obs_layout(&self) -> ObsLayout {
        ObsLayout::flat(self.obs_dim())
    }
    /// The space [`Env::step`]'s actions belong to.
    fn action_space(&self) -> ActionSpace;
    /// Starts an episode drawn from `seed` alone under `condition`; returns the first observation.
    fn reset(&mut self, seed: u64, condition: &Self::Condition) -> Result<Vec<f32>, Self::Error>;
    /// Applies one action of [`Env::action_space`]; an action outside it is an error, never a
    /// panic. Calling it after the episode ended is an error, not a silent reset.
    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<Self::Info>, Self::Error>;
}

/// A boxed environment is an environment (`Box<dyn Env<…>>` holds either observation mode of
/// one task behind one type).
impl<E: Env + ?Sized> Env for Box<E> {
    type Condition = E::Condition;
    type Info = E::Info;
    type Error = E::Error;

    fn obs_dim(&self) -> usize {
        (**self).obs_dim()
    }
    fn observation_shape(&self) -> Vec<usize> {
        (**self).observation_shape()
    }
    fn obs_layout(&self) -> ObsLayout {
        (**self).obs_layout()
    }
    fn action_space(&self) -> ActionSpace {
        (**self).action_space()
    }
    fn reset(&mut self, seed: u64, condition: &Self::Condition) -> Result<Vec<f32>, Self::Error> {
        (**self).reset(seed, condition)
    }
    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<Self::Info>, Self::Error> {
        (**self).step(action)
    }
}

/// Anything that picks an action from an observation (greedy DQN, an actor-critic's actor,
/// scripted, random), for either kind of [`ActionSpace`].
pub trait Policy {
    /// The action for `obs`. Deterministic policies ignore nothing but may keep state
    /// between calls of one episode; [`Policy::reset`] clears it. An error (a non-finite network
    /// output, say) fails the episode that asked, with this message.
    fn act(&mut self, obs: &[f32]) -> Result<Action, String>;
    /// Called at the start of each episode with its seed.
    fn reset(&mut self, _episode_seed: u64) {}
    /// A short stable name for tables (`scripted`, `random`, `dqn`, `td3`).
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
    fn action_check_names_kind_range_length_and_non_finite_values() {
        let discrete = ActionSpace::Discrete { n: 3 };
        let boxed = ActionSpace::Box { dim: 2, low: -1.0, high: 1.0 };
        assert_eq!(discrete.index_of(ActionRef::Index(2)), Ok(2));
        assert_eq!(discrete.check(ActionRef::Index(3)), Err(ActionError::OutOfRange { index: 3, n: 3 }));
        assert_eq!(boxed.check(ActionRef::Vector(&[0.5, 2.0])), Ok(()), "bounds are the env's to clip");
        assert_eq!(boxed.check(ActionRef::Vector(&[0.5])), Err(ActionError::Length { expected: 2, got: 1 }));
        let nan = boxed.check(ActionRef::Vector(&[0.5, f32::NAN])).unwrap_err();
        assert!(matches!(nan, ActionError::NonFinite { index: 1, .. }), "{nan}");
        let kind = discrete.check(ActionRef::Vector(&[0.5])).unwrap_err().to_string();
        assert_eq!(kind, "the action vector [0.5] does not belong to the action space Discrete(3)");
        let kind = boxed.index_of(ActionRef::Index(0)).unwrap_err().to_string();
        assert_eq!(kind, "the action index 0 does not belong to the action space Box(-1, 1, (2,))");
        assert_eq!(Action::Vector(vec![1.0]).as_ref(), ActionRef::Vector(&[1.0]));
        assert_eq!((discrete.size(), boxed.size()), (3, 2));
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
