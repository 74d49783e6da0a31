//! DQN and its stabilizers: replay (uniform or prioritized), target networks (none, hard,
//! Polyak), double-Q, n-step returns, dueling and distributional heads, noisy nets, LayerNorm,
//! ε-greedy, and pixels through the encoder; each a config key.
//!
//! Why these files: each reads one way, so a new value learner can reuse any of them without
//! the others: [`config`] (the TOML and its checks) ← [`update`] (one gradient step, top to
//! bottom) ← [`policy`] (the greedy policy an evaluation plays) ← [`checkpoint`] (network
//! files) ← [`learner`] (DQN as a [`crate::Learner`] of the one loop). [`bellman`] holds the
//! backup's definition; [`bench`] times the update against its floor.

pub mod bellman;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod learner;
pub mod policy;
pub mod update;

pub use config::DqnConfig;
pub use learner::{DQN_STATE_FORMAT, DqnActing, DqnEvent, DqnTrainer};
pub use policy::GreedyPolicy;
pub use update::{Dqn, TransitionAudit, TransitionBatch, UpdateStats, UpdateView, mlp_spec, noise_seed};
