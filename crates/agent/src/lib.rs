//! Value-based learners for any [`gym::Env`]: the learner trait and the one training loop, the
//! Q-networks, DQN with its stabilizers and the actor-critics, checkpoints and benches.
//!
//! Why a crate of its own, depending only on `gym`, `nn` and `replay`: every learner is tested
//! on small MDPs whose true Q is known, and the same code then trains push-v1; nothing here
//! knows about MuJoCo.
//!
//! The files import one way: [`learner`] (the seam: [`Learner`], [`LearnerConfig`],
//! [`ActionKind`]) ← [`trainer`] (the one loop, [`Trainer`], which knows no concrete learner) ←
//! the learners, each a module: [`dqn`] and [`actor_critic`]; [`nets`] holds the Q-networks they
//! build on; [`registry`] is the list of learners, the one place that names them all.

pub mod actor_critic;
pub mod conditions;
pub mod dqn;
pub mod error;
pub mod learner;
pub mod nets;
pub mod registry;
pub mod seeding;
pub mod trainer;

/// The network toolkit's and the replay crate's modules, at the paths they had in this crate.
pub use ::nn::{adam, conv, encoder, layers, loss, parallel};
pub use ::replay::{frames, prioritized, replay};
/// `actor_critic` under the name it had (it names an action space, not a family of learners).
pub use actor_critic as continuous;
/// The DQN's and the networks' modules, at the paths they had before the learners had modules.
pub use dqn::{bellman, bench, checkpoint, config};
pub use nets::{distributional, head, qnet};

pub use actor_critic::{ActorCritic, ContinuousConfig, ContinuousTrainer};
pub use conditions::{Always, ConditionSchedule, DrawnCondition, TrainingCondition};
pub use config::{ExplorationConfig, ReplayConfig, ReplayKind, TargetConfig};
pub use dqn::{
    Dqn, DqnConfig, DqnTrainer, GreedyPolicy, TransitionAudit, TransitionBatch, UpdateStats, UpdateView,
};
pub use error::AgentError;
pub use learner::{ActionKind, Collector, Learner, LearnerConfig};
pub use nets::mlp::MlpQNetwork;
pub use nn::Loss;
pub use qnet::QNetwork;
pub use registry::{ActionSpaceKind, AgentConfig};
pub use trainer::{EpisodeSummary, Progress, TrainEvent, Trainer};

/// The MLP trunk and the Q-network over it, at the path they had in this crate.
pub mod mlp {
    pub use crate::nets::mlp::*;
    pub use nn::mlp::*;
}
