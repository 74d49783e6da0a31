//! Off-policy continuous control beside DQN: DDPG, TD3 and SAC as one actor-critic with switches.
//!
//! Why one learner with switches: DDPG, TD3 and SAC are DQN's replay and target networks
//! carried into an actor-critic, and they differ by a handful of mechanisms — twin critics with
//! the clipped minimum, target policy smoothing, a delayed actor, and a stochastic
//! maximum-entropy actor with a temperature. Each is a config switch here
//! ([`ContinuousConfig::mechanisms`]), so DDPG is TD3 with its switches off and the sweep
//! machinery can ablate any one of them on the same code path.
//!
//! What is shared with DQN, not copied: the [`nn::mlp::Mlp`] backend (plus its input
//! gradient, which the actor update needs for ∂Q/∂a), [`nn::adam::Adam`] and gradient
//! clipping, Polyak averaging ([`nn::mlp::polyak_update`]), the replay buffer's storage,
//! n-step walk and sampling ([`ContinuousReplay`] keeps only the action vectors beside it),
//! the seeding streams and RNG state capture, the safetensors reader/writer, the MSE loss.
//!
//! The environment is any [`gym::Env`] whose action space is a box in `[−1, 1]` (push-v1's
//! `planar-box`). The training loop is the one every learner runs ([`crate::Trainer`] over
//! [`crate::learner::Learner`]: collectors, training conditions, save and resume).

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod learner;
pub mod nets;
pub mod update;

pub use checkpoint::{
    CONTINUOUS_CHECKPOINT_FORMAT, CONTINUOUS_STATE_FORMAT, CheckpointActor, load_checkpoint_actor,
};
pub use config::{Algorithm, ContinuousConfig, DdpgConfig, Mechanisms, PolicyKind, SacConfig, Td3Config};
pub use learner::{ContinuousEvent, ContinuousTrainer};
pub use nets::{Actor, ActorKind, Critic};
pub use replay::ContinuousReplay;
pub use update::{ActorCritic, ContinuousAudit, ContinuousUpdateStats};

/// The box-action check and the normal draw, at the paths they had here.
pub use nn::init::standard_normal;
pub use replay::check_action;
