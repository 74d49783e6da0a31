//! DQN for any [`gym::Env`]: a hand-written MLP Q-network, replay, learner, trainer,
//! checkpoints and benches.
//!
//! Why a crate of its own, depending only on `gym`: the learner is tested on small MDPs whose
//! true Q is known, and the same code then trains push-v1; nothing here knows about MuJoCo.
//!
//! Entry points: [`DqnConfig`] (TOML), [`Trainer`] (the one loop and resume, over any
//! [`Learner`]: DQN, or the actor-critics of [`continuous`]), [`checkpoint`] (network files),
//! [`GreedyPolicy`] (evaluation), [`Dqn::audit`] (per-transition TD detail) and [`bench`]
//! (update timing and the GEMM floor).

pub mod bellman;
pub mod bench;
pub mod checkpoint;
pub mod conditions;
pub mod config;
pub mod continuous;
pub mod distributional;
pub mod dqn;
pub mod error;
pub mod head;
pub mod learner;
pub mod nets;
pub mod qnet;
pub mod seeding;
pub mod trainer;

/// The network toolkit's and the replay crate's modules, at the paths they had in this crate.
pub use ::nn::{adam, conv, encoder, layers, loss, parallel};
pub use ::replay::{frames, prioritized, replay};

pub use conditions::{Always, ConditionSchedule, DrawnCondition, TrainingCondition};
pub use config::{Collector, DqnConfig, ExplorationConfig, ReplayConfig, ReplayKind, TargetConfig};
pub use continuous::{ActorCritic, ContinuousConfig, ContinuousTrainer};
pub use dqn::{Dqn, GreedyPolicy, TransitionAudit, TransitionBatch, UpdateStats, UpdateView};
pub use error::AgentError;
pub use learner::{ActionKind, Learner, LearnerConfig};
pub use loss::Loss;
pub use nets::mlp::MlpQNetwork;
/// The MLP trunk and the Q-network over it, at the path they had in this crate.
pub mod mlp {
    pub use crate::nets::mlp::*;
    pub use nn::mlp::*;
}
pub use qnet::QNetwork;
pub use trainer::{EpisodeSummary, Progress, TrainEvent, Trainer};
