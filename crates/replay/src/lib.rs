//! Experience replay that imports no network or learner.
//!
//! Why a crate of its own: what a buffer stores and samples is checked against what the
//! environment returned, transition by transition, with no learner in sight; every learner
//! (DQN's family, the actor-critics) samples through the same pieces.
//!
//! - [`replay`]: [`ReplayBuffer`], each observation stored once yet every true final
//!   observation kept, n-step returns walked at sampling time, and its resume snapshot;
//! - [`prioritized`]: proportional prioritized replay beside the buffer (a sum tree that is a
//!   pure function of its leaves, so a resumed run draws what an uninterrupted one would);
//! - [`frames`]: the frame store for image observations (each frame once, as bytes, stacked
//!   again at sampling);
//! - [`continuous`]: the action vectors of box-action learners beside the shared buffer.

pub mod continuous;
pub mod error;
pub mod frames;
pub mod prioritized;
pub mod replay;

pub use continuous::{ContinuousReplay, check_action};
pub use error::ReplayError;
pub use frames::{FrameSnapshot, FrameStore};
pub use prioritized::{PrioritizedMeta, PrioritizedReplay, PrioritizedState};
pub use replay::{Minibatch, ReplayBuffer, ReplaySnapshot, TAG_LEN, Tag};
