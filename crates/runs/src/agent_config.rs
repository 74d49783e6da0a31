//! A learner's config against push-v1: the file it is read from, and the action sets it can act
//! in.
//!
//! Why here: the learners' list is `agent::AgentConfig` (the agent crate knows no action set
//! of push-v1's); the task knows the sets and nothing of learners. This is where the two meet,
//! by the kind of action space a learner acts in, never by which learner it is.

use std::path::Path;

pub use agent::{ActionSpaceKind, AgentConfig};
use task::ActionSet;

use crate::RunsError;
use crate::error::io;

/// What the drivers ask of any learner's config beyond the agent crate's methods.
pub trait AgentConfigExt: Sized {
    /// Reads and parses `path`; errors name the file.
    fn from_toml_file(path: &Path) -> Result<Self, RunsError>;
    /// The action set a run of this config acts in when none is named: `planar-9` for a
    /// discrete learner, `planar-box` for a box one.
    fn natural_action_set(&self) -> ActionSet;
    /// The action set named `name` (or the natural one when `None`), if this learner can act in
    /// it; else [`RunsError::LearnerActionSet`] naming both, for `what` (`train`, `eval`, …).
    fn action_set(&self, name: Option<&str>, what: &'static str) -> Result<ActionSet, RunsError>;
}

impl AgentConfigExt for AgentConfig {
    fn from_toml_file(path: &Path) -> Result<Self, RunsError> {
        let text = std::fs::read_to_string(path).map_err(io("reading config", path))?;
        Self::from_toml_str(&text).map_err(|source| RunsError::Config { path: path.to_path_buf(), source })
    }

    fn natural_action_set(&self) -> ActionSet {
        match self.action_space() {
            ActionSpaceKind::Discrete => ActionSet::Planar9,
            ActionSpaceKind::Box => ActionSet::PlanarBox,
        }
    }

    fn action_set(&self, name: Option<&str>, what: &'static str) -> Result<ActionSet, RunsError> {
        let Some(name) = name else { return Ok(self.natural_action_set()) };
        let set = ActionSet::from_name(name)?;
        if set.is_continuous() != (self.action_space() == ActionSpaceKind::Box) {
            return Err(RunsError::LearnerActionSet {
                algorithm: self.algorithm(),
                action_set: set.name().to_string(),
                what,
            });
        }
        Ok(set)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn each_shipped_config_acts_in_its_natural_action_set() {
        for (file, set) in
            [("configs/dqn.toml", ActionSet::Planar9), ("configs/sac.toml", ActionSet::PlanarBox)]
        {
            assert_eq!(
                AgentConfig::from_toml_file(&root().join(file)).unwrap().natural_action_set(),
                set,
                "{file}"
            );
        }
        let missing =
            AgentConfig::from_toml_file(&root().join("configs/missing.toml")).unwrap_err().to_string();
        assert!(missing.contains("configs/missing.toml"), "{missing}");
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
}
