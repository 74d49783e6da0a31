//! Actor-critic checkpoints (the networks and `log_alpha`) and the policy evaluation loads from
//! one; the trainer is the one loop ([`crate::trainer::Trainer`], [`super::ContinuousTrainer`]).
//!
//! Checkpoint: safetensors with the networks (`actor/…`, `actor_target/…`, `critic0/…`,
//! `critic0_target/…`, `log_alpha`) and, in the single `pushbench` metadata key, the format tag,
//! sizes and config. The trainer-state file adds Adam moments (`optim/…`), replay (`replay/…`
//! as DQN's, with `replay/continuous_actions` for the action column), `episode/obs` and
//! `episode/actions`.

use super::config::ContinuousConfig;
use super::update::ActorCritic;
use crate::error::AgentError;
use nn::tensors::{TensorReader, TensorWriter};
use serde::{Deserialize, Serialize};

/// Format tag of continuous trainer-state files.
pub const CONTINUOUS_STATE_FORMAT: &str = "pushbench-continuous-trainer-state-v1";
/// Format tag of continuous network checkpoints.
pub const CONTINUOUS_CHECKPOINT_FORMAT: &str = "pushbench-continuous-checkpoint-v1";

/// What a continuous checkpoint's metadata says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousCheckpointInfo {
    /// Always [`CONTINUOUS_CHECKPOINT_FORMAT`].
    pub format: String,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// The training config, as TOML.
    pub config_toml: String,
}

fn meta_err(e: serde_json::Error) -> AgentError {
    AgentError::Metadata(e.to_string())
}

/// A learner's networks as safetensors bytes (deterministic: same weights, same bytes).
pub fn checkpoint_bytes(learner: &ActorCritic) -> Result<Vec<u8>, AgentError> {
    let info = ContinuousCheckpointInfo {
        format: CONTINUOUS_CHECKPOINT_FORMAT.to_string(),
        obs_dim: learner.obs_dim(),
        action_dim: learner.action_dim(),
        config_toml: learner.config().to_toml_string()?,
    };
    let mut w = TensorWriter::default();
    learner.write_networks(&mut w);
    Ok(w.finish(serde_json::to_string(&info).map_err(meta_err)?)?)
}

/// Reads a continuous checkpoint's metadata (a DQN checkpoint is refused naming both formats).
pub fn checkpoint_info(bytes: &[u8]) -> Result<ContinuousCheckpointInfo, AgentError> {
    let r = TensorReader::open(bytes)?;
    let value: serde_json::Value = serde_json::from_str(r.metadata()).map_err(meta_err)?;
    let format = value.get("format").and_then(|f| f.as_str()).unwrap_or("").to_string();
    if format != CONTINUOUS_CHECKPOINT_FORMAT {
        return Err(AgentError::Metadata(format!(
            "format `{format}`, expected `{CONTINUOUS_CHECKPOINT_FORMAT}`"
        )));
    }
    serde_json::from_value(value).map_err(meta_err)
}

/// The deterministic actor of a checkpoint (SAC: the mean action), for evaluation.
#[derive(Debug, Clone)]
pub struct CheckpointActor {
    learner: ActorCritic,
}

impl CheckpointActor {
    /// The action for `obs` (`action_dim` values in [−1, 1]); a wrong length is an error.
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>, AgentError> {
        self.learner.greedy_action(obs)
    }

    /// The learner behind it (critic values for audit records).
    pub fn learner_mut(&mut self) -> &mut ActorCritic {
        &mut self.learner
    }
}

impl gym::Policy for CheckpointActor {
    fn act(&mut self, obs: &[f32]) -> Result<gym::Action, String> {
        gym::Policy::act(&mut self.learner, obs)
    }

    fn name(&self) -> &str {
        gym::Policy::name(&self.learner)
    }
}

/// A [`CheckpointActor`] shaped by the checkpoint's own metadata.
pub fn load_checkpoint_actor(bytes: &[u8]) -> Result<CheckpointActor, AgentError> {
    let info = checkpoint_info(bytes)?;
    let config = ContinuousConfig::from_toml_str(&info.config_toml)?;
    let mut learner = ActorCritic::new(&config, info.obs_dim, info.action_dim, 0)?;
    learner.read_networks(&TensorReader::open(bytes)?)?;
    Ok(CheckpointActor { learner })
}
