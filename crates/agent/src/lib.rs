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

pub mod adam;
pub mod bellman;
pub mod bench;
pub mod checkpoint;
pub mod conditions;
pub mod config;
pub mod continuous;
pub mod conv;
pub mod distributional;
pub mod dqn;
pub mod encoder;
pub mod error;
pub mod frames;
pub mod head;
pub mod layers;
pub mod learner;
pub mod loss;
pub mod mlp;
pub mod parallel;
pub mod prioritized;
pub mod qnet;
pub mod replay;
pub mod seeding;
pub mod trainer;

pub use conditions::{Always, ConditionSchedule, DrawnCondition, TrainingCondition};
pub use config::{Collector, DqnConfig, ExplorationConfig, ReplayConfig, ReplayKind, TargetConfig};
pub use continuous::{ActorCritic, ContinuousConfig, ContinuousTrainer};
pub use dqn::{Dqn, GreedyPolicy, TransitionAudit, TransitionBatch, UpdateStats, UpdateView};
pub use error::AgentError;
pub use learner::{ActionKind, Learner, LearnerConfig};
pub use loss::Loss;
pub use mlp::MlpQNetwork;
pub use qnet::QNetwork;
pub use trainer::{EpisodeSummary, Progress, TrainEvent, Trainer};
