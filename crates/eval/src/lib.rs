//! Evaluation: panels (`panels/*.toml`, hashed) × a policy → one greedy pass → every metric of
//! docs/push-v1.md §"What an evaluation reports", co-computed per condition from the same
//! transitions.
//!
//! This crate depends on [`gym::Policy`] and its own [`ValueModel`] and [`CriticModel`] traits,
//! never on the agent or a tensor library: the scripted policy, a random policy and any
//! checkpoint, discrete or continuous, are evaluated by the same pass.

pub mod batched;
mod error;
pub mod evaluate;
pub mod output;
pub mod panel;
pub mod stats;

pub use batched::{BATCH_BOOTSTRAP_SOURCE, BatchDecision, BatchOptions, BatchPolicy, evaluate_batched};
pub use error::EvalError;
pub use evaluate::{
    Actor, ConditionMetrics, CriticFactory, CriticModel, CriticValues, Episode, EvalOptions, EvalReport,
    EvalTransition, PolicyFactory, Poses, TransitionValues, ValueFactory, ValueModel, Values, ValuesSummary,
    evaluate,
};
pub use panel::{Panel, TUNING_SEED_START};
