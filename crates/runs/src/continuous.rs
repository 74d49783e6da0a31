//! push-v1's continuous action set as the continuous learners' environment.
//!
//! Why here: `agent::continuous::ContinuousEnv` is the seam DDPG, TD3 and SAC train on, and
//! `task::PushEnv::step_continuous` is push-v1's `planar-box`; neither crate may know the other,
//! so the driver that knows both joins them. Training and evaluating these learners through
//! `pushbench train` (`train::actor_critic`) and `bench train` drive the learners through this
//! adapter; `pushbench eval` plays the same `planar-box` through the evaluator.

use agent::continuous::ContinuousEnv;
use gym::{Env, Step};
use task::{ActionSet, Condition, PushEnv, StepInfo, TaskError};

/// A push-v1 environment acting in `planar-box`.
#[derive(Debug)]
pub struct PushBoxEnv(PushEnv);

impl PushBoxEnv {
    /// The shipped scene with the continuous action set.
    pub fn new() -> Result<Self, TaskError> {
        Self::with_scene(sim::Sim::load(sim::DEFAULT_SCENE).map_err(TaskError::from)?)
    }

    /// `sim`'s scene with the continuous action set.
    pub fn with_scene(sim: sim::Sim) -> Result<Self, TaskError> {
        Ok(Self(PushEnv::with_scene(sim, ActionSet::PlanarBox)?))
    }

    /// The wrapped environment (its state, its last step's details).
    pub fn env(&self) -> &PushEnv {
        &self.0
    }
}

impl ContinuousEnv for PushBoxEnv {
    type Condition = Condition;
    type Info = StepInfo;
    type Error = TaskError;

    fn obs_dim(&self) -> usize {
        self.0.obs_dim()
    }

    fn action_dim(&self) -> usize {
        task::BOX_DIM
    }

    fn reset(&mut self, seed: u64, condition: &Condition) -> Result<Vec<f32>, TaskError> {
        self.0.reset(seed, condition)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step<StepInfo>, TaskError> {
        self.0.step_continuous(action)
    }
}
