//! Network checkpoints as safetensors, parameters named by path.
//!
//! Why safetensors: the format is a JSON header plus raw little-endian arrays, readable from
//! Python (`safetensors.torch.load_file`) for cross-checks, and it cannot execute code.
//!
//! Names: `q/hidden0/weight`, `q/hidden0/bias`, …, `q/out/weight`, `q/out/bias` for the online
//! net and `target/…` for the target net (absent when `target.kind = "none"`); weights are
//! `[out, in]` like `nn.Linear`. The `__metadata__` map holds exactly one key, `pushbench`, whose
//! value is a JSON object (format tag, obs_dim, n_actions, the full config as TOML). One key,
//! because the safetensors crate writes that map in hash order: with one key the file bytes are
//! a pure function of the contents, which the determinism tests rely on.

use crate::dqn::config::DqnConfig;
use crate::dqn::{Dqn, GreedyPolicy, mlp_spec};
use crate::error::AgentError;
use crate::nets::mlp::MlpQNetwork;
use crate::nets::qnet::QNetwork;
use serde::{Deserialize, Serialize};

pub use nn::tensors::{METADATA_KEY, TensorReader, TensorWriter};
/// Format tag of network checkpoints.
pub const CHECKPOINT_FORMAT: &str = "pushbench-dqn-checkpoint-v1";

/// What a checkpoint's metadata says about the network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointInfo {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Observation length.
    pub obs_dim: usize,
    /// Number of actions.
    pub n_actions: usize,
    /// The training config, as TOML.
    pub config_toml: String,
}

impl CheckpointInfo {
    /// The parsed config.
    pub fn config(&self) -> Result<DqnConfig, AgentError> {
        DqnConfig::from_toml_str(&self.config_toml)
    }
}

pub(crate) fn write_network_tensors<Q: QNetwork>(w: &mut TensorWriter, dqn: &Dqn<Q>) {
    w.named("q/", &dqn.online().parameters());
    if let Some(t) = dqn.target() {
        w.named("target/", &t.parameters());
    }
}

pub(crate) fn read_network_tensors<Q: QNetwork>(
    r: &TensorReader<'_>,
    dqn: &mut Dqn<Q>,
) -> Result<(), AgentError> {
    let like = dqn.online().parameters();
    let q = r.named_like("q/", &like)?;
    dqn.online_mut().set_parameters(&q)?;
    if let Some(t) = dqn.target_mut() {
        let target = r.named_like("target/", &like)?;
        t.set_parameters(&target)?;
    }
    Ok(())
}

/// The online and target networks as safetensors bytes (deterministic: same weights, same bytes).
pub fn checkpoint_bytes<Q: QNetwork>(dqn: &Dqn<Q>) -> Result<Vec<u8>, AgentError> {
    let info = CheckpointInfo {
        format: CHECKPOINT_FORMAT.to_string(),
        obs_dim: dqn.online().obs_dim(),
        n_actions: dqn.online().n_actions(),
        config_toml: dqn.config().to_toml_string()?,
    };
    let mut w = TensorWriter::default();
    write_network_tensors(&mut w, dqn);
    Ok(w.finish(serde_json::to_string(&info).map_err(|e| AgentError::Metadata(e.to_string()))?)?)
}

/// Reads a checkpoint's metadata.
pub fn checkpoint_info(bytes: &[u8]) -> Result<CheckpointInfo, AgentError> {
    let r = TensorReader::open(bytes)?;
    let info: CheckpointInfo =
        serde_json::from_str(r.metadata()).map_err(|e| AgentError::Metadata(e.to_string()))?;
    if info.format != CHECKPOINT_FORMAT {
        return Err(AgentError::Metadata(format!(
            "format `{}`, expected `{CHECKPOINT_FORMAT}`",
            info.format
        )));
    }
    Ok(info)
}

/// Loads a checkpoint into a learner built from `config` (not the file's): a tensor whose shape
/// does not match is an error naming it. Adam moments start at zero (use trainer state to resume).
pub fn load_checkpoint(
    bytes: &[u8],
    config: &DqnConfig,
    obs_dim: usize,
    n_actions: usize,
) -> Result<Dqn, AgentError> {
    let r = TensorReader::open(bytes)?;
    let mut dqn = Dqn::new(config, obs_dim, n_actions, 0)?;
    read_network_tensors(&r, &mut dqn)?;
    // Evaluation scores the mean network of a noisy learner (and bootstraps with it).
    dqn.use_mean_weights();
    Ok(dqn)
}

/// A greedy policy over a checkpoint's online network, shaped by the file's own metadata.
pub fn load_greedy_policy(bytes: &[u8]) -> Result<GreedyPolicy<MlpQNetwork>, AgentError> {
    let info = checkpoint_info(bytes)?;
    let config = info.config()?;
    let r = TensorReader::open(bytes)?;
    let mut net = MlpQNetwork::with_encoder(&mlp_spec(&config, info.obs_dim, info.n_actions), 0)?;
    let q = r.named_like("q/", &net.parameters())?;
    net.set_parameters(&q)?;
    Ok(GreedyPolicy::new(net))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gym::Policy;

    fn config() -> DqnConfig {
        DqnConfig { hidden: vec![6, 5], batch_size: 4, ..DqnConfig::default() }
    }

    #[test]
    fn round_trip_restores_both_networks_bit_for_bit() {
        let mut dqn = Dqn::new(&config(), 3, 2, 1).unwrap();
        *dqn.target_mut().unwrap() = MlpQNetwork::new(&mlp_spec(&config(), 3, 2), 2);
        let bytes = checkpoint_bytes(&dqn).unwrap();
        let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut names: Vec<&str> = file.names();
        names.sort_unstable();
        assert_eq!(
            names,
            [
                "q/hidden0/bias",
                "q/hidden0/weight",
                "q/hidden1/bias",
                "q/hidden1/weight",
                "q/out/bias",
                "q/out/weight",
                "target/hidden0/bias",
                "target/hidden0/weight",
                "target/hidden1/bias",
                "target/hidden1/weight",
                "target/out/bias",
                "target/out/weight",
            ]
        );
        assert_eq!(file.tensor("q/hidden0/weight").unwrap().shape(), [6, 3]);
        let loaded = load_checkpoint(&bytes, &config(), 3, 2).unwrap();
        assert_eq!(loaded.online().parameters(), dqn.online().parameters());
        assert_eq!(loaded.target().unwrap().parameters(), dqn.target().unwrap().parameters());
        assert_ne!(loaded.online().parameters(), loaded.target().unwrap().parameters());
        assert_eq!(checkpoint_bytes(&loaded).unwrap(), bytes, "re-saving gives the same bytes");
        let mut policy = load_greedy_policy(&bytes).unwrap();
        let obs = [0.1, -0.4, 0.9];
        assert_eq!(policy.act(&obs), Ok(gym::Action::Index(dqn.greedy_action(&obs))));
        assert_eq!(checkpoint_info(&bytes).unwrap().config().unwrap(), config());
    }

    #[test]
    fn shape_mismatch_names_the_tensor() {
        let dqn = Dqn::new(&config(), 3, 2, 1).unwrap();
        let bytes = checkpoint_bytes(&dqn).unwrap();
        let wider = DqnConfig { hidden: vec![7, 5], ..config() };
        let err = load_checkpoint(&bytes, &wider, 3, 2).unwrap_err();
        assert!(
            matches!(&err, AgentError::TensorMismatch { tensor, .. } if tensor == "q/hidden0/weight"),
            "{err}"
        );
        assert!(err.to_string().contains("q/hidden0/weight"));
        let err = load_checkpoint(&bytes, &config(), 4, 2).unwrap_err();
        assert!(err.to_string().contains("q/hidden0/weight"), "{err}");
        let deeper = DqnConfig { hidden: vec![6, 5, 4], ..config() };
        let err = load_checkpoint(&bytes, &deeper, 3, 2).unwrap_err();
        assert!(
            err.to_string().contains("q/hidden1/weight") || err.to_string().contains("q/hidden2"),
            "{err}"
        );
        assert!(matches!(load_checkpoint(b"garbage", &config(), 3, 2), Err(AgentError::SafeTensors(_))));
    }
}
