//! The list of learners: which one a config file describes, and what the front ends ask of
//! any of them.
//!
//! Why here, and the only place that names every learner: `pushbench train`, `eval`, `sweep`,
//! `bench` and the Python package take one config file whatever the learner, so what differs
//! between learners (parsing, the identity a sweep compares, the update a bench times, the
//! policy a checkpoint holds) is a method of [`AgentConfig`], and the drivers call the method.
//! A new learner is its own module and one variant here.
//!
//! The key that decides is `algorithm`: absent or `"dqn"` is a DQN config (the DQN configs
//! predate the key), `"ddpg"`/`"td3"`/`"sac"` an actor-critic one.

use crate::actor_critic::{self, ContinuousConfig};
use crate::conditions::TrainingCondition;
use crate::dqn::{self, DqnConfig};
use crate::error::AgentError;

/// A learner's whole config.
#[derive(Debug, Clone, PartialEq)]
pub enum AgentConfig {
    /// DQN (every stabilizer a switch), on a discrete action set.
    Dqn(DqnConfig),
    /// DDPG, TD3 or SAC, on a box action set in [−1, 1].
    ActorCritic(ContinuousConfig),
}

/// The kind of action space a learner acts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSpaceKind {
    /// `n` discrete actions.
    Discrete,
    /// A box in [−1, 1]^dim.
    Box,
}

impl AgentConfig {
    /// Parses a config of any learner (see the module docs for how the learner is chosen).
    pub fn from_toml_str(text: &str) -> Result<Self, AgentError> {
        let table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| AgentError::ConfigParse(e.to_string()))?;
        match table.get("algorithm") {
            None => Ok(Self::Dqn(DqnConfig::from_toml_str(text)?)),
            Some(toml::Value::String(s)) if s == "dqn" => {
                let mut rest = table.clone();
                rest.remove("algorithm");
                let text = toml::to_string(&rest).map_err(|e| AgentError::ConfigParse(e.to_string()))?;
                Ok(Self::Dqn(DqnConfig::from_toml_str(&text)?))
            }
            Some(_) => Ok(Self::ActorCritic(ContinuousConfig::from_toml_str(text)?)),
        }
    }

    /// The whole config as TOML, every key spelled out (a DQN config without `algorithm`, as
    /// before the key existed, so its bytes are unchanged).
    pub fn to_toml_string(&self) -> Result<String, AgentError> {
        match self {
            Self::Dqn(c) => c.to_toml_string(),
            Self::ActorCritic(c) => c.to_toml_string(),
        }
    }

    /// `dqn`, `ddpg`, `td3` or `sac`.
    pub fn algorithm(&self) -> &'static str {
        match self {
            Self::Dqn(_) => "dqn",
            Self::ActorCritic(c) => c.algorithm.name(),
        }
    }

    /// The kind of action space the learner acts in.
    pub fn action_space(&self) -> ActionSpaceKind {
        match self {
            Self::Dqn(_) => ActionSpaceKind::Discrete,
            Self::ActorCritic(_) => ActionSpaceKind::Box,
        }
    }

    /// The config with every setting that cannot change training normalised away (DQN:
    /// [`DqnConfig::effective`]); two configs whose effective forms are equal train the same
    /// weights, so a sweep runs them once.
    pub fn effective(&self) -> Self {
        match self {
            Self::Dqn(c) => Self::Dqn(c.effective()),
            Self::ActorCritic(c) => Self::ActorCritic(c.clone()),
        }
    }

    /// The config's env-step budget.
    pub fn total_timesteps(&self) -> u64 {
        match self {
            Self::Dqn(c) => c.total_timesteps,
            Self::ActorCritic(c) => c.total_timesteps,
        }
    }

    /// The discount γ its values are learned under.
    pub fn gamma(&self) -> f64 {
        match self {
            Self::Dqn(c) => c.gamma,
            Self::ActorCritic(c) => c.gamma,
        }
    }

    /// The distribution of its training episodes' conditions (`None`: every episode nominal).
    pub fn training_conditions(&self) -> Option<&[TrainingCondition]> {
        match self {
            Self::Dqn(c) => c.training_conditions.as_deref(),
            Self::ActorCritic(c) => c.training_conditions.as_deref(),
        }
    }

    /// µs of one update of this learner on random data of the given sizes (actor-critics: the
    /// mean over whole policy-delay cycles), after a warm-up; see [`dqn::bench`] and
    /// [`actor_critic::bench`].
    pub fn time_update_us(
        &self,
        obs_dim: usize,
        action_size: usize,
        iters: usize,
    ) -> Result<f64, AgentError> {
        Ok(match self {
            Self::Dqn(c) => dqn::bench::time_updates_for(c, obs_dim, action_size, iters)?.us_per_update,
            Self::ActorCritic(c) => {
                actor_critic::bench::time_continuous_updates_for(c, obs_dim, action_size, iters)?
                    .us_per_update
            }
        })
    }

    /// The frames its observations end with (`observation = "pixels"`); `None`: a state vector.
    pub fn pixel_settings(&self) -> Option<dqn::config::PixelSettings> {
        match self {
            Self::Dqn(c) => c.pixel_settings(),
            Self::ActorCritic(_) => None,
        }
    }

    /// The greedy policy a checkpoint of this learner holds (DQN: argmax of the online network,
    /// noisy nets at their mean weights; actor-critics: the deterministic actor).
    pub fn load_policy(&self, checkpoint: &[u8]) -> Result<Box<dyn gym::Policy + Send>, AgentError> {
        Ok(match self {
            Self::Dqn(_) => Box::new(dqn::checkpoint::load_greedy_policy(checkpoint)?),
            Self::ActorCritic(_) => Box::new(actor_critic::load_checkpoint_actor(checkpoint)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(file: &str) -> String {
        std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(file),
        )
        .unwrap()
    }

    #[test]
    fn the_shipped_configs_are_the_learner_their_algorithm_says() {
        for (file, algorithm, space) in [
            ("dqn.toml", "dqn", ActionSpaceKind::Discrete),
            ("double-dqn.toml", "dqn", ActionSpaceKind::Discrete),
            ("rainbow.toml", "dqn", ActionSpaceKind::Discrete),
            ("ddpg.toml", "ddpg", ActionSpaceKind::Box),
            ("td3.toml", "td3", ActionSpaceKind::Box),
            ("sac.toml", "sac", ActionSpaceKind::Box),
        ] {
            let c = AgentConfig::from_toml_str(&shipped(file)).unwrap();
            assert_eq!(c.algorithm(), algorithm, "{file}");
            assert_eq!(c.action_space(), space, "{file}");
            let again = AgentConfig::from_toml_str(&c.to_toml_string().unwrap()).unwrap();
            assert_eq!(again, c, "{file} round trip");
        }
    }

    #[test]
    fn an_explicit_dqn_algorithm_is_the_same_dqn_config() {
        let text = shipped("dqn.toml");
        let plain = AgentConfig::from_toml_str(&text).unwrap();
        let tagged = AgentConfig::from_toml_str(&format!("algorithm = \"dqn\"\n{text}")).unwrap();
        assert_eq!(plain, tagged);
    }

    #[test]
    fn a_key_of_another_algorithm_is_an_error_naming_it() {
        let e = AgentConfig::from_toml_str(&format!("{}\n[sac]\nalpha = 0.2\n", shipped("td3.toml")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("sac.alpha"), "{e}");
        let e = AgentConfig::from_toml_str("gamma = [").unwrap_err().to_string();
        assert!(e.contains("cannot parse config"), "{e}");
    }

    #[test]
    fn a_checkpoint_loads_as_the_policy_of_its_learner() {
        let mut config = DqnConfig { hidden: vec![8], batch_size: 4, ..DqnConfig::default() };
        config.replay.capacity = 16;
        let dqn = crate::Dqn::new(&config, 3, 2, 1).unwrap();
        let bytes = dqn::checkpoint::checkpoint_bytes(&dqn).unwrap();
        let mut policy = AgentConfig::Dqn(config).load_policy(&bytes).unwrap();
        assert!(matches!(policy.act(&[0.1, 0.2, 0.3]).unwrap(), gym::Action::Index(a) if a < 2));
        assert!(policy.act(&[0.1]).is_err(), "an observation of another length is refused");
        let td3 = AgentConfig::from_toml_str(&shipped("td3.toml")).unwrap();
        assert!(td3.load_policy(&bytes).is_err(), "a DQN checkpoint is not an actor-critic's");
    }
}
