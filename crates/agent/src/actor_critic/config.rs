//! The continuous learners' config: shared keys at the top level, each algorithm's own keys in
//! its own table.
//!
//! Why tables: a key that belongs to another algorithm is then an error by construction —
//! `alpha` in a `[td3]` table or `policy_delay` in `[sac]` is an unknown field (serde names it),
//! and a `[sac]` table in a `algorithm = "td3"` config is refused naming its first key. DDPG's
//! table has only its exploration noise: DDPG is TD3 with the switches off, and ablating one
//! TD3 mechanism is `algorithm = "td3"` with that switch off.
//!
//! Defaults are the TD3 authors' reference settings (which SAC's shares): lr 3e-4 for actor and
//! critic, batch 256, τ = 0.005, γ = 0.99, [256, 256] networks, exploration noise 0.1, target
//! noise 0.2 clipped at 0.5, delay 2; SAC: learned α from 1.0 to a target entropy of −|A|.

use crate::conditions::TrainingCondition;
use crate::error::AgentError;
use crate::learner::{Collector, CommonKeys};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which learner the config describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// Deep deterministic policy gradient (Lillicrap et al. 2016): one critic, Gaussian
    /// exploration noise.
    Ddpg,
    /// Twin delayed DDPG (Fujimoto et al. 2018).
    Td3,
    /// Soft actor-critic (Haarnoja et al. 2018), with automatic temperature.
    Sac,
}

impl Algorithm {
    /// The name as spelled in TOML (and the name of its table).
    pub fn name(self) -> &'static str {
        match self {
            Self::Ddpg => "ddpg",
            Self::Td3 => "td3",
            Self::Sac => "sac",
        }
    }
}

/// `[ddpg]`: a deterministic actor, one critic, no smoothing, no delay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// σ of the Gaussian noise added to the actor's action while collecting (then clipped to
    /// the box).
    pub exploration_noise: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self { exploration_noise: 0.1 }
    }
}

/// `[td3]`: each of TD3's three mechanisms is a switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// σ of the Gaussian exploration noise.
    pub exploration_noise: f64,
    /// Two critics, the target the smaller of their target values (clipped double Q).
    pub twin_critics: bool,
    /// Actor and target updates once every `policy_delay` critic updates (1: every update).
    pub policy_delay: u64,
    /// Target policy smoothing: clipped Gaussian noise on the target action.
    pub target_smoothing: bool,
    /// σ of the smoothing noise.
    pub target_noise: f64,
    /// The smoothing noise is clipped to ±`target_noise_clip`.
    pub target_noise_clip: f64,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            exploration_noise: 0.1,
            twin_critics: true,
            policy_delay: 2,
            target_smoothing: true,
            target_noise: 0.2,
            target_noise_clip: 0.5,
        }
    }
}

/// `[sac]`: a tanh-squashed Gaussian actor and the entropy temperature α.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Two critics with the clipped minimum (in the target and in the actor's objective).
    pub twin_critics: bool,
    /// Learn α by gradient descent on `log α` toward the target entropy; false: α fixed.
    pub learn_alpha: bool,
    /// α: the fixed value, or the learned one's initial value.
    pub alpha: f64,
    /// Adam learning rate of `log α`.
    pub alpha_lr: f64,
    /// Target entropy H̄ (nats); absent: −|A| (−action_dim).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_entropy: Option<f64>,
    /// log σ is squashed smoothly into [`log_std_min`, `log_std_max`].
    pub log_std_min: f64,
    /// Upper bound of log σ.
    pub log_std_max: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            twin_critics: true,
            learn_alpha: true,
            alpha: 1.0,
            alpha_lr: 3e-4,
            target_entropy: None,
            log_std_min: -5.0,
            log_std_max: 2.0,
        }
    }
}

/// `[replay]`: the buffer (always on for the actor-critics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContinuousReplayConfig {
    /// Transitions kept.
    pub capacity: usize,
}

impl Default for ContinuousReplayConfig {
    fn default() -> Self {
        Self { capacity: 100_000 }
    }
}

/// A DDPG, TD3 or SAC config (TOML; missing keys take their defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuousConfig {
    /// `"ddpg"`, `"td3"` or `"sac"`; only its table may appear.
    pub algorithm: Algorithm,
    /// Environment steps of the run.
    #[serde(default = "crate::learner::default_total_timesteps")]
    pub total_timesteps: u64,
    /// Discount γ.
    #[serde(default = "d_gamma")]
    pub gamma: f64,
    /// Adam learning rate of the actor.
    #[serde(default = "d_lr")]
    pub actor_lr: f64,
    /// Adam learning rate of the critic(s).
    #[serde(default = "d_lr")]
    pub critic_lr: f64,
    /// Adam ε.
    #[serde(default = "crate::learner::default_adam_eps")]
    pub adam_eps: f64,
    /// Transitions per gradient step.
    #[serde(default = "crate::learner::default_batch_size")]
    pub batch_size: usize,
    /// Hidden ReLU widths of the actor.
    #[serde(default = "crate::learner::default_hidden")]
    pub actor_hidden: Vec<usize>,
    /// Hidden ReLU widths of each critic (input: observation then action).
    #[serde(default = "crate::learner::default_hidden")]
    pub critic_hidden: Vec<usize>,
    /// LayerNorm after each of the critics' hidden layers (Ball et al. 2023). Written only
    /// when on, so the configs of before the key keep their bytes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub layer_norm: bool,
    /// Polyak rate of the target networks.
    #[serde(default = "d_tau")]
    pub tau: f64,
    /// Uniformly random actions, no learning, for this many environment steps.
    #[serde(default = "d_starts")]
    pub learning_starts: u64,
    /// Train every `train_freq` environment steps.
    #[serde(default = "d_one")]
    pub train_freq: u64,
    /// Gradient (critic) steps per training round.
    #[serde(default = "d_one")]
    pub gradient_steps: u64,
    /// n-step returns (1: one-step TD).
    #[serde(default = "d_one_u32")]
    pub n_step: u32,
    /// Global-norm gradient clip of each network; inf disables it.
    #[serde(default = "d_inf")]
    pub max_grad_norm: f64,
    /// Fixed per-feature observation multipliers (empty: none), as DQN's `obs_scale`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obs_scale: Vec<f32>,
    /// The replay buffer.
    #[serde(default)]
    pub replay: ContinuousReplayConfig,
    /// DDPG's keys (only with `algorithm = "ddpg"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ddpg: Option<DdpgConfig>,
    /// TD3's keys (only with `algorithm = "td3"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub td3: Option<Td3Config>,
    /// SAC's keys (only with `algorithm = "sac"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sac: Option<SacConfig>,
    /// `sequential` or `pipelined`, as DQN's ([`Collector`]). Absent = sequential, and then not
    /// written, so the configs of before the key keep their bytes.
    #[serde(default, skip_serializing_if = "Collector::is_sequential")]
    pub collector: Collector,
    /// The distribution of training episodes' conditions, as DQN's (`[[training_conditions]]`,
    /// [`crate::conditions`]); absent = every episode nominal. Last: TOML writes arrays of
    /// tables after every other key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_conditions: Option<Vec<TrainingCondition>>,
}

fn d_gamma() -> f64 {
    0.99
}
fn d_lr() -> f64 {
    3e-4
}
fn d_tau() -> f64 {
    0.005
}
fn d_starts() -> u64 {
    1000
}
fn d_one() -> u64 {
    1
}
fn d_one_u32() -> u32 {
    1
}
fn d_inf() -> f64 {
    f64::INFINITY
}

/// How the policy acts and what it adds to the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyKind {
    /// `a = tanh(f(s))`; collecting adds `N(0, exploration_noise²)` and clips.
    Deterministic {
        /// σ of the exploration noise.
        exploration_noise: f32,
    },
    /// `a = tanh(μ(s) + σ(s)·ε)`, the target and the actor's objective with `−α log π`.
    Gaussian {
        /// Initial (or fixed) α.
        alpha: f32,
        /// Whether α is learned.
        learn_alpha: bool,
        /// Adam learning rate of log α.
        alpha_lr: f32,
        /// Target entropy H̄.
        target_entropy: f32,
        /// log σ range.
        log_std_min: f32,
        /// log σ range.
        log_std_max: f32,
    },
}

/// The switches one learner code path runs with, resolved from a config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mechanisms {
    /// Two critics and the clipped minimum.
    pub twin_critics: bool,
    /// Actor (and target) update every `policy_delay` critic updates.
    pub policy_delay: u64,
    /// Target policy smoothing `(σ, clip)`, deterministic actors only.
    pub smoothing: Option<(f32, f32)>,
    /// The actor.
    pub policy: PolicyKind,
}

impl Mechanisms {
    /// What the learner bootstraps with, in words: the audit record's `bootstrap_source` for a
    /// continuous learner (docs/push-v1.md §"The audit record": "say which").
    pub fn bootstrap_description(&self) -> String {
        let critics = if self.twin_critics { "min of 2 target critics" } else { "target critic" };
        match self.policy {
            PolicyKind::Deterministic { .. } if self.smoothing.is_some() => {
                format!("{critics} at the smoothed target actor's action")
            }
            PolicyKind::Deterministic { .. } => format!("{critics} at the target actor's action"),
            PolicyKind::Gaussian { .. } => format!("{critics} at a policy sample, minus alpha·log pi"),
        }
    }
}

use crate::error::require as check;

const SECTIONS: [Algorithm; 3] = [Algorithm::Ddpg, Algorithm::Td3, Algorithm::Sac];

impl ContinuousConfig {
    /// Defaults of `algorithm` (its table filled with its defaults).
    pub fn new(algorithm: Algorithm) -> Self {
        let mut c: Self =
            toml::from_str(&format!("algorithm = \"{}\"", algorithm.name())).expect("the defaults parse");
        c.fill_section();
        c
    }

    /// Parses TOML (missing keys take their defaults) and validates it. A key of another
    /// algorithm's table is an [`AgentError::InvalidConfig`] naming it (`sac.alpha`).
    pub fn from_toml_str(text: &str) -> Result<Self, AgentError> {
        let table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| AgentError::ConfigParse(e.to_string()))?;
        // DQN's heads and value representations: named as such, not as unknown keys.
        for key in ["head", "value", "atoms", "bins", "v_min", "v_max", "sigma"] {
            if table.contains_key(key) {
                return Err(AgentError::config(
                    key,
                    "is a DQN key: an actor-critic's critic has no dueling or distributional head \
                     (of the new stabilizers only `layer_norm` applies to it)",
                ));
            }
        }
        let mut config: Self = toml::from_str(text).map_err(|e| AgentError::ConfigParse(e.to_string()))?;
        for other in SECTIONS.into_iter().filter(|&s| s != config.algorithm) {
            if let Some(section) = table.get(other.name()) {
                let key = section.as_table().and_then(|t| t.keys().next().cloned());
                let field = key.map_or_else(|| other.name().to_string(), |k| format!("{}.{k}", other.name()));
                return Err(AgentError::config(
                    field,
                    format!(
                        "is a {} key, but this config's algorithm is {}",
                        other.name(),
                        config.algorithm.name()
                    ),
                ));
            }
        }
        config.fill_section();
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML file (see [`ContinuousConfig::from_toml_str`]).
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, AgentError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| AgentError::Io { path: path.display().to_string(), source })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            AgentError::ConfigParse(m) => AgentError::ConfigParse(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// The whole config as TOML, every key spelled out.
    pub fn to_toml_string(&self) -> Result<String, AgentError> {
        toml::to_string(self).map_err(|e| AgentError::ConfigSerialize(e.to_string()))
    }

    /// Puts the algorithm's table at its defaults when absent, so the written config is complete.
    fn fill_section(&mut self) {
        match self.algorithm {
            Algorithm::Ddpg => {
                self.ddpg.get_or_insert_with(DdpgConfig::default);
            }
            Algorithm::Td3 => {
                self.td3.get_or_insert_with(Td3Config::default);
            }
            Algorithm::Sac => {
                self.sac.get_or_insert_with(SacConfig::default);
            }
        }
    }

    /// Checks every value's range and that only the algorithm's table is present; the error
    /// names the first offending field.
    pub fn validate(&self) -> Result<(), AgentError> {
        self.common().validate()?;
        check(self.actor_lr.is_finite() && self.actor_lr > 0.0, "actor_lr", "must be finite and > 0")?;
        check(self.critic_lr.is_finite() && self.critic_lr > 0.0, "critic_lr", "must be finite and > 0")?;
        for (field, hidden) in [("actor_hidden", &self.actor_hidden), ("critic_hidden", &self.critic_hidden)]
        {
            check(!hidden.is_empty(), field, "must list at least one layer")?;
            check(hidden.iter().all(|&h| h > 0), field, "every width must be > 0")?;
        }
        check(self.tau > 0.0 && self.tau <= 1.0, "tau", "must be in (0, 1]")?;
        check(self.replay.capacity > 0, "replay.capacity", "must be > 0")?;
        let present = [self.ddpg.is_some(), self.td3.is_some(), self.sac.is_some()];
        for (section, here) in SECTIONS.into_iter().zip(present) {
            if here && section != self.algorithm {
                return Err(AgentError::config(
                    section.name(),
                    format!(
                        "is a {} table, but this config's algorithm is {}",
                        section.name(),
                        self.algorithm.name()
                    ),
                ));
            }
        }
        let noise_ok = |x: f64| x.is_finite() && x >= 0.0;
        if let Some(d) = &self.ddpg {
            check(noise_ok(d.exploration_noise), "ddpg.exploration_noise", "must be finite and >= 0")?;
        }
        if let Some(t) = &self.td3 {
            check(noise_ok(t.exploration_noise), "td3.exploration_noise", "must be finite and >= 0")?;
            check(t.policy_delay > 0, "td3.policy_delay", "must be >= 1")?;
            check(noise_ok(t.target_noise), "td3.target_noise", "must be finite and >= 0")?;
            check(noise_ok(t.target_noise_clip), "td3.target_noise_clip", "must be finite and >= 0")?;
        }
        if let Some(s) = &self.sac {
            check(s.alpha.is_finite() && s.alpha > 0.0, "sac.alpha", "must be finite and > 0")?;
            check(s.alpha_lr.is_finite() && s.alpha_lr > 0.0, "sac.alpha_lr", "must be finite and > 0")?;
            if let Some(h) = s.target_entropy {
                check(h.is_finite(), "sac.target_entropy", "must be finite")?;
            }
            check(s.log_std_min.is_finite(), "sac.log_std_min", "must be finite")?;
            check(
                s.log_std_max.is_finite() && s.log_std_max > s.log_std_min,
                "sac.log_std_max",
                "must be finite and > log_std_min",
            )?;
        }
        Ok(())
    }

    /// The keys every learner's config spells out ([`CommonKeys`]).
    pub fn common(&self) -> CommonKeys<'_> {
        crate::common_keys!(self, self.gradient_steps)
    }

    /// The switches for an `action_dim`-dimensional action box.
    pub fn mechanisms(&self, action_dim: usize) -> Mechanisms {
        match self.algorithm {
            Algorithm::Ddpg => {
                let d = self.ddpg.clone().unwrap_or_default();
                Mechanisms {
                    twin_critics: false,
                    policy_delay: 1,
                    smoothing: None,
                    policy: PolicyKind::Deterministic { exploration_noise: d.exploration_noise as f32 },
                }
            }
            Algorithm::Td3 => {
                let t = self.td3.clone().unwrap_or_default();
                Mechanisms {
                    twin_critics: t.twin_critics,
                    policy_delay: t.policy_delay,
                    smoothing: t
                        .target_smoothing
                        .then_some((t.target_noise as f32, t.target_noise_clip as f32)),
                    policy: PolicyKind::Deterministic { exploration_noise: t.exploration_noise as f32 },
                }
            }
            Algorithm::Sac => {
                let s = self.sac.clone().unwrap_or_default();
                Mechanisms {
                    twin_critics: s.twin_critics,
                    policy_delay: 1,
                    smoothing: None,
                    policy: PolicyKind::Gaussian {
                        alpha: s.alpha as f32,
                        learn_alpha: s.learn_alpha,
                        alpha_lr: s.alpha_lr as f32,
                        target_entropy: s.target_entropy.unwrap_or(-(action_dim as f64)) as f32,
                        log_std_min: s.log_std_min as f32,
                        log_std_max: s.log_std_max as f32,
                    },
                }
            }
        }
    }

    /// Refuses a replay that cannot fit in `available` bytes ([`Self::peak_memory_bytes`]);
    /// `None` (unknown) passes.
    pub fn check_memory(
        &self,
        obs_dim: usize,
        action_dim: usize,
        available: Option<u64>,
    ) -> Result<(), AgentError> {
        let needed = self.peak_memory_bytes(obs_dim, action_dim);
        match available {
            Some(available) if needed.is_none_or(|n| n > available) => Err(AgentError::InsufficientMemory {
                field: "replay.capacity".into(),
                needed: needed.map_or_else(|| "more than 18 EB".into(), |n| format!("{n} B")),
                available: format!("{available} B"),
                detail: format!(
                    "{} transitions of {obs_dim} f32 observations and {action_dim} f32 actions, held 3× at a save",
                    self.replay.capacity
                ),
            }),
            _ => Ok(()),
        }
    }

    /// Bytes the replay holds for `obs_dim`/`action_dim` (the shared buffer plus the action
    /// vectors), three times over at a save; `None` on overflow.
    pub fn peak_memory_bytes(&self, obs_dim: usize, action_dim: usize) -> Option<u64> {
        let shared = replay::replay::ReplayBuffer::bytes_needed(self.replay.capacity, obs_dim)?;
        let actions = (self.replay.capacity as u64).checked_mul(4 * action_dim as u64)?;
        shared.checked_add(actions)?.checked_mul(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_per_algorithm() {
        let td3 = ContinuousConfig::from_toml_str("algorithm = \"td3\"").unwrap();
        assert_eq!(td3, ContinuousConfig::new(Algorithm::Td3));
        assert_eq!(td3.td3, Some(Td3Config::default()));
        let m = td3.mechanisms(2);
        assert!(m.twin_critics && m.policy_delay == 2 && m.smoothing == Some((0.2, 0.5)));
        let ddpg = ContinuousConfig::new(Algorithm::Ddpg).mechanisms(2);
        assert!(!ddpg.twin_critics && ddpg.policy_delay == 1 && ddpg.smoothing.is_none());
        // DDPG is TD3 with the switches off.
        let off = ContinuousConfig::from_toml_str(
            "algorithm = \"td3\"\n[td3]\ntwin_critics = false\npolicy_delay = 1\ntarget_smoothing = false",
        )
        .unwrap();
        assert_eq!(off.mechanisms(2), ddpg);
        let sac = ContinuousConfig::new(Algorithm::Sac).mechanisms(3);
        assert!(
            matches!(sac.policy, PolicyKind::Gaussian { target_entropy, learn_alpha: true, .. } if target_entropy == -3.0)
        );
    }

    #[test]
    fn keys_of_another_algorithm_are_errors_naming_the_key() {
        for (text, key) in [
            ("algorithm = \"td3\"\n[td3]\nalpha = 0.2", "alpha"),
            ("algorithm = \"sac\"\n[sac]\npolicy_delay = 2", "policy_delay"),
            ("algorithm = \"ddpg\"\n[ddpg]\ntwin_critics = true", "twin_critics"),
            ("algorithm = \"td3\"\nalpha = 0.2", "alpha"),
            ("algorithm = \"td3\"\n[sac]\nalpha = 0.2", "sac.alpha"),
            ("algorithm = \"sac\"\n[td3]\npolicy_delay = 2", "td3.policy_delay"),
            ("algorithm = \"sac\"\n[ddpg]", "ddpg"),
            ("algorithm = \"ppo\"", "ppo"),
            ("gamma = 0.9", "algorithm"),
            ("algorithm = \"td3\"\nhead = \"dueling\"", "head"),
            ("algorithm = \"sac\"\nvalue = \"c51\"", "value"),
        ] {
            let err = ContinuousConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(key), "error for {text:?} does not name `{key}`: {err}");
        }
        let mut c = ContinuousConfig::new(Algorithm::Td3);
        c.sac = Some(SacConfig::default());
        assert!(matches!(c.validate(), Err(AgentError::InvalidConfig { field, .. }) if field == "sac"));
    }

    #[test]
    fn out_of_range_values_are_errors_naming_the_field() {
        for (text, field) in [
            ("gamma = 1.5", "gamma"),
            ("actor_lr = 0.0", "actor_lr"),
            ("critic_lr = nan", "critic_lr"),
            ("batch_size = 0", "batch_size"),
            ("critic_hidden = []", "critic_hidden"),
            ("actor_hidden = [4, 0]", "actor_hidden"),
            ("tau = 0.0", "tau"),
            ("n_step = 0", "n_step"),
            ("[replay]\ncapacity = 0", "replay.capacity"),
            ("[td3]\npolicy_delay = 0", "td3.policy_delay"),
            ("[td3]\ntarget_noise = -0.1", "td3.target_noise"),
        ] {
            let text = format!("algorithm = \"td3\"\n{text}");
            match ContinuousConfig::from_toml_str(&text) {
                Err(AgentError::InvalidConfig { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text:?}: expected an InvalidConfig error, got {other:?}"),
            }
        }
        let err = ContinuousConfig::from_toml_str("algorithm = \"sac\"\n[sac]\nalpha = 0.0").unwrap_err();
        assert!(matches!(err, AgentError::InvalidConfig { field, .. } if field == "sac.alpha"));
        let err =
            ContinuousConfig::from_toml_str("algorithm = \"sac\"\n[sac]\nlog_std_max = -6.0").unwrap_err();
        assert!(matches!(err, AgentError::InvalidConfig { field, .. } if field == "sac.log_std_max"));
    }

    #[test]
    fn toml_round_trip_keeps_every_value() {
        for a in SECTIONS {
            let mut c = ContinuousConfig::new(a);
            c.obs_scale = vec![2.0, 0.5];
            c.gamma = 0.95;
            if let Some(s) = c.sac.as_mut() {
                s.target_entropy = Some(-1.5);
            }
            let text = c.to_toml_string().unwrap();
            assert_eq!(ContinuousConfig::from_toml_str(&text).unwrap(), c, "{text}");
        }
    }

    #[test]
    fn shipped_configs_parse_and_pick_their_algorithm() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        for (file, algorithm) in [("ddpg", Algorithm::Ddpg), ("td3", Algorithm::Td3), ("sac", Algorithm::Sac)]
        {
            let c = ContinuousConfig::from_toml_file(format!("{dir}/{file}.toml")).unwrap();
            assert_eq!(c.algorithm, algorithm);
            assert_eq!(c.obs_scale.len(), 21, "{file}: one multiplier per push-v1 observation value");
            let dqn = crate::DqnConfig::from_toml_file(format!("{dir}/dqn.toml")).unwrap();
            assert_eq!(c.obs_scale, dqn.obs_scale, "{file}: the DQN's input scaling");
            assert_eq!(c.total_timesteps, dqn.total_timesteps);
        }
    }
}
