//! push-v1, the benchmark task, exactly as `docs/push-v1.md` defines it.
//!
//! - [`ActionSet`]: named action sets: discrete `planar-9` (default) and `planar-5`, and the
//!   continuous `planar-box` ([`ActionSet::space`] the [`gym::ActionSpace`] each declares,
//!   [`box_delta`] the one conversion from an action to a target move for both kinds).
//! - [`obs`]: the 21-value observation as a named layout.
//! - [`RewardTerms`]: reward as a struct of terms whose sum is the reward.
//! - [`Condition`]: a panel condition (push-v1's perturbations) as data.
//! - [`Perception`]: the camera calibration model (true pose seen through the actual camera,
//!   mapped back with the nominal one).
//! - [`PushEnv`]: the [`gym::Env`] (Gymnasium semantics, never auto-resets) and [`VecEnv`],
//!   N environments stepped on a thread pool with results independent of the thread count.
//! - [`pixels`]: what a pixel agent observes, stacked frames through the actual camera
//!   ([`PushEnv::render`]) and the proprioception beside them.
//! - [`ScriptedPolicy`]: the reference policy that shows the task is solvable, and
//!   [`RandomPolicy`], on every action set.

mod actions;
mod condition;
mod env;
mod error;
pub mod obs;
mod perception;
pub mod pixels;
mod reward;
mod scripted;
mod vec_env;

pub use actions::{Action, ActionSet, BOX_DIM, BOX_STEP_M, box_delta, clip_to_box};
pub use condition::Condition;
pub use env::{EndReason, Events, HOME, MAX_STEPS, PushEnv, SUCCESS_RADIUS, Start, StepInfo};
pub use error::TaskError;
pub use perception::Perception;
pub use reward::RewardTerms;
pub use scripted::{RandomPolicy, ScriptedPolicy};
pub use vec_env::VecEnv;

/// The task definition version every result of this build carries.
pub const SPEC_VERSION: &str = "push-v1";
