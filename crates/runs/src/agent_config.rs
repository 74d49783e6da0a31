//! Which learner a config file describes, and the action set it acts in.
//!
//! Why here: `pushbench train`, `eval` and `sweep` take one config file whatever the learner —
//! DQN (`agent::DqnConfig`) or an actor-critic (`agent::ContinuousConfig`: DDPG, TD3, SAC) —
//! and must refuse a learner paired with an action set it cannot act in, naming both. The
//! agent crate knows the two config types and nothing of push-v1's action sets; the task
//! knows the sets and nothing of learners. This is where the two meet.
//!
//! The key that decides is `algorithm`: absent or `"dqn"` is a DQN config (the DQN configs
//! predate the key), `"ddpg"`/`"td3"`/`"sac"` a continuous one.

use std::path::Path;

use agent::{ContinuousConfig, DqnConfig};
use task::ActionSet;

use crate::RunsError;
use crate::error::io;

/// A learner's whole config.
#[derive(Debug, Clone, PartialEq)]
pub enum AgentConfig {
    /// DQN (every stabilizer a switch), on a discrete action set.
    Dqn(DqnConfig),
    /// DDPG, TD3 or SAC, on the continuous action set `planar-box`.
    Continuous(ContinuousConfig),
}

impl AgentConfig {
    /// Parses a config of either kind (see the module docs for how the kind is chosen).
    pub fn from_toml_str(text: &str) -> Result<Self, agent::AgentError> {
        let table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| agent::AgentError::ConfigParse(e.to_string()))?;
        match table.get("algorithm") {
            None => Ok(Self::Dqn(DqnConfig::from_toml_str(text)?)),
            Some(toml::Value::String(s)) if s == "dqn" => {
                let mut rest = table.clone();
                rest.remove("algorithm");
                let text =
                    toml::to_string(&rest).map_err(|e| agent::AgentError::ConfigParse(e.to_string()))?;
                Ok(Self::Dqn(DqnConfig::from_toml_str(&text)?))
            }
            Some(_) => Ok(Self::Continuous(ContinuousConfig::from_toml_str(text)?)),
        }
    }

    /// Reads and parses `path`; errors name the file.
    pub fn from_toml_file(path: &Path) -> Result<Self, RunsError> {
        let text = std::fs::read_to_string(path).map_err(io("reading config", path))?;
        Self::from_toml_str(&text).map_err(|source| RunsError::Config { path: path.to_path_buf(), source })
    }

    /// The whole config as TOML, every key spelled out (a DQN config without `algorithm`, as
    /// before the key existed, so its bytes are unchanged).
    pub fn to_toml_string(&self) -> Result<String, agent::AgentError> {
        match self {
            Self::Dqn(c) => c.to_toml_string(),
            Self::Continuous(c) => c.to_toml_string(),
        }
    }

    /// `dqn`, `ddpg`, `td3` or `sac`.
    pub fn algorithm(&self) -> &'static str {
        match self {
            Self::Dqn(_) => "dqn",
            Self::Continuous(c) => c.algorithm.name(),
        }
    }

    /// The action set a run of this config acts in when none is named: `planar-9` for DQN,
    /// `planar-box` for the actor-critics.
    pub fn natural_action_set(&self) -> ActionSet {
        match self {
            Self::Dqn(_) => ActionSet::Planar9,
            Self::Continuous(_) => ActionSet::PlanarBox,
        }
    }

    /// The action set named `name` (or the natural one when `None`), if this learner can act in
    /// it; else [`RunsError::LearnerActionSet`] naming both, for `what` (`train`, `eval`, …).
    pub fn action_set(&self, name: Option<&str>, what: &'static str) -> Result<ActionSet, RunsError> {
        let Some(name) = name else { return Ok(self.natural_action_set()) };
        let set = ActionSet::from_name(name)?;
        if set.is_continuous() != matches!(self, Self::Continuous(_)) {
            return Err(RunsError::LearnerActionSet {
                algorithm: self.algorithm(),
                action_set: set.name().to_string(),
                what,
            });
        }
        Ok(set)
    }

    /// The config with every setting that cannot change training normalised away (DQN:
    /// [`DqnConfig::effective`]); two configs whose effective forms are equal train the same
    /// weights, so a sweep runs them once.
    pub fn effective(&self) -> Self {
        match self {
            Self::Dqn(c) => Self::Dqn(c.effective()),
            Self::Continuous(c) => Self::Continuous(c.clone()),
        }
    }

    /// The config's env-step budget.
    pub fn total_timesteps(&self) -> u64 {
        match self {
            Self::Dqn(c) => c.total_timesteps,
            Self::Continuous(c) => c.total_timesteps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn the_shipped_configs_are_the_kind_their_algorithm_says() {
        for (file, algorithm, set) in [
            ("configs/dqn.toml", "dqn", ActionSet::Planar9),
            ("configs/double-dqn.toml", "dqn", ActionSet::Planar9),
            ("configs/ddpg.toml", "ddpg", ActionSet::PlanarBox),
            ("configs/td3.toml", "td3", ActionSet::PlanarBox),
            ("configs/sac.toml", "sac", ActionSet::PlanarBox),
        ] {
            let c = AgentConfig::from_toml_file(&root().join(file)).unwrap();
            assert_eq!(c.algorithm(), algorithm, "{file}");
            assert_eq!(c.natural_action_set(), set, "{file}");
            let again = AgentConfig::from_toml_str(&c.to_toml_string().unwrap()).unwrap();
            assert_eq!(again, c, "{file} round trip");
        }
    }

    #[test]
    fn an_explicit_dqn_algorithm_is_the_same_dqn_config() {
        let text = std::fs::read_to_string(root().join("configs/dqn.toml")).unwrap();
        let plain = AgentConfig::from_toml_str(&text).unwrap();
        let tagged = AgentConfig::from_toml_str(&format!("algorithm = \"dqn\"\n{text}")).unwrap();
        assert_eq!(plain, tagged);
    }

    #[test]
    fn a_learner_on_the_wrong_kind_of_action_set_is_refused_naming_both() {
        let td3 = AgentConfig::from_toml_file(&root().join("configs/td3.toml")).unwrap();
        let dqn = AgentConfig::from_toml_file(&root().join("configs/dqn.toml")).unwrap();
        let e = td3.action_set(Some("planar-9"), "train").unwrap_err().to_string();
        assert!(e.contains("td3") && e.contains("planar-9"), "{e}");
        let e = dqn.action_set(Some("planar-box"), "eval").unwrap_err().to_string();
        assert!(e.contains("dqn") && e.contains("planar-box"), "{e}");
        assert_eq!(dqn.action_set(Some("planar-5"), "train").unwrap(), ActionSet::Planar5);
        assert_eq!(td3.action_set(None, "train").unwrap(), ActionSet::PlanarBox);
        assert!(td3.action_set(Some("planar-77"), "train").is_err());
    }

    #[test]
    fn a_key_of_another_algorithm_is_an_error_naming_it() {
        let text = std::fs::read_to_string(root().join("configs/td3.toml")).unwrap();
        let e = AgentConfig::from_toml_str(&format!("{text}\n[sac]\nalpha = 0.2\n")).unwrap_err().to_string();
        assert!(e.contains("sac.alpha"), "{e}");
    }
}
