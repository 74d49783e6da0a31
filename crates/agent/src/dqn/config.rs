//! DQN hyperparameters: one TOML-loadable, validated, self-documenting struct.
//!
//! Why: a run directory must say exactly how it was trained, so the whole config is written back
//! as TOML ([`DqnConfig::to_toml_string`]); an unknown key is an error (a typo must not silently
//! fall back to a default) and every value is range-checked with an error naming the field.
//!
//! Defaults are Stable-Baselines3-equivalent DQN settings for the push task (see each field).
//! Units: every step count is in **environment steps** unless its doc says otherwise.

use crate::conditions::TrainingCondition;
use crate::error::AgentError;
/// The loop's and the networks' settings, at the paths they had when every key lived here.
pub use crate::learner::{Collector, available_memory};
use crate::learner::{
    CommonKeys, default_adam_eps, default_batch_size, default_hidden, default_total_timesteps,
};
pub use crate::nets::distributional::{SupportSettings, ValueKind};
pub use crate::nets::head::HeadKind;
use nn::loss::Loss;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Everything that defines a DQN training run except the seed and the environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnConfig {
    /// Environment steps of the whole run (also the horizon of the ε schedule).
    #[serde(default = "default_total_timesteps")]
    pub total_timesteps: u64,
    /// Discount factor γ in [0, 1].
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Adam learning rate (> 0).
    #[serde(default = "default_lr")]
    pub lr: f64,
    /// Final learning rate of a linear decay: the rate goes from `lr` at step 0 to `lr_end` at
    /// `total_timesteps` (SB3's `linear_schedule`). Absent = constant `lr`. Finite and ≥ 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_end: Option<f64>,
    /// Adam ε added to the root of the second moment (torch default 1e-8).
    #[serde(default = "default_adam_eps")]
    pub adam_eps: f64,
    /// Transitions per gradient step.
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// Widths of the hidden ReLU layers of the Q-network (non-empty, each > 0).
    #[serde(default = "default_hidden")]
    pub hidden: Vec<usize>,
    /// TD loss: `huber` (smooth L1 with δ = 1, SB3) or `mse` (CleanRL).
    #[serde(default = "default_loss")]
    pub loss: Loss,
    /// Clip the gradient to this global L2 norm before Adam; `inf` disables clipping.
    #[serde(default = "default_max_grad_norm")]
    pub max_grad_norm: f64,
    /// Environment steps of uniformly random actions before the first gradient step; learning
    /// happens only once more than this many steps were taken (SB3 `learning_starts`).
    #[serde(default = "default_learning_starts")]
    pub learning_starts: u64,
    /// Train every this many environment steps (SB3 `train_freq`, unit "step").
    #[serde(default = "default_train_freq")]
    pub train_freq: u64,
    /// Gradient steps per training round.
    #[serde(default = "default_gradient_steps")]
    pub gradient_steps: u32,
    /// Steps of the n-step return (1 = ordinary one-step TD). Stops at termination (no
    /// bootstrap) and at truncation (bootstraps from the true final observation).
    #[serde(default = "default_n_step")]
    pub n_step: u32,
    /// Double DQN: the online net picks argmax_a Q(s', a), the target net values it.
    #[serde(default)]
    pub double_q: bool,
    /// Output head: `q` (one linear output per action) or `dueling` (Wang et al. 2016: the last
    /// layer outputs V and one advantage per action, Q = V + A − mean A). Absent = `q`.
    #[serde(default, skip_serializing_if = "HeadKind::is_q")]
    pub head: HeadKind,
    /// How the network represents a value: `scalar` (one number per action), `c51`
    /// (Bellemare et al. 2017: a categorical distribution on `atoms` fixed points in
    /// [`v_min`, `v_max`], trained on the projected Bellman target) or `hl_gauss` (Farebrother et
    /// al. 2024: a histogram on `bins` bins in [`v_min`, `v_max`], trained by cross-entropy on a
    /// Gaussian of width `sigma` around the scalar target). The greedy action, every Q in the
    /// audit and the TD error are the distribution's mean. Absent = `scalar`.
    #[serde(default, skip_serializing_if = "ValueKind::is_scalar")]
    pub value: ValueKind,
    /// `value = "c51"`: number of atoms (≥ 2; default 51).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atoms: Option<usize>,
    /// `value = "hl_gauss"`: number of bins (≥ 2; default 51).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bins: Option<usize>,
    /// Distributional values: the support's lower end (required, < `v_max`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v_min: Option<f64>,
    /// Distributional values: the support's upper end (required, > `v_min`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    /// `value = "hl_gauss"`: the target Gaussian's standard deviation, in value units (≥ 0;
    /// default 0.75 bin widths, the paper's ratio).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// LayerNorm (learnable gain and bias) after each hidden linear layer, before its ReLU
    /// (Ball et al. 2023; PQN). Absent = off.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub layer_norm: bool,
    /// What the network observes: `state` (the environment's observation vector) or `pixels`
    /// (the stacked frames of the scene's camera and the proprioception beside them,
    /// docs/push-v1.md §Images; sized by `[pixels]`). Part of a result's identity. Absent =
    /// `state`.
    #[serde(default, skip_serializing_if = "Observation::is_state")]
    pub observation: Observation,
    /// Fixed per-feature multipliers applied to every observation at the network's input
    /// (a non-trainable first layer, part of the checkpoint through this config); empty = none.
    /// Length must equal the observation length (with pixels: the proprioception's); each
    /// value finite and > 0.
    #[serde(default)]
    pub obs_scale: Vec<f32>,
    /// `observation = "pixels"`: the frames, the encoder and the augmentation (absent: the
    /// defaults of [`PixelSettings`]). Refused with `observation = "state"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixels: Option<PixelSettings>,
    /// Experience replay.
    #[serde(default)]
    pub replay: ReplayConfig,
    /// Target network.
    #[serde(default)]
    pub target: TargetConfig,
    /// ε-greedy exploration schedule.
    #[serde(default)]
    pub exploration: ExplorationConfig,
    /// How environment steps and gradient steps share the cores: `sequential` (act, step, …,
    /// update, in SB3's order) or `pipelined` (the updates of one training round run while
    /// the next round's `train_freq` steps are collected on another core, acting with the
    /// parameters from before those updates: a fixed one-round policy lag, so a run stays
    /// deterministic). Absent = sequential; see [`Collector`].
    #[serde(default, skip_serializing_if = "Collector::is_sequential")]
    pub collector: Collector,
    /// The distribution of training episodes' conditions (`[[training_conditions]]`, see
    /// [`crate::conditions`]); absent = every training episode under the nominal condition.
    /// Last: TOML writes arrays of tables after every other key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_conditions: Option<Vec<TrainingCondition>>,
}

/// What the network observes (the `observation` key).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Observation {
    /// The environment's observation vector.
    #[default]
    State,
    /// The camera's stacked frames and the proprioception vector.
    Pixels,
}

impl Observation {
    /// `true` for the default.
    pub fn is_state(&self) -> bool {
        *self == Observation::State
    }

    /// The key's value (`state`, `pixels`).
    pub fn as_str(&self) -> &'static str {
        match self {
            Observation::State => "state",
            Observation::Pixels => "pixels",
        }
    }
}

/// The `[pixels]` table: frame size, stack depth, the convolutions in front of the MLP, and
/// random-shift augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelSettings {
    /// Frame width, pixels (≥ 1; the scene's offscreen buffer bounds it, checked when the
    /// renderer is made). Default 64.
    #[serde(default = "default_frame_side")]
    pub width: usize,
    /// Frame height, pixels. Default 64.
    #[serde(default = "default_frame_side")]
    pub height: usize,
    /// Frames stacked, oldest first (≥ 1). Default 3.
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// DrQ's random shift (Kostrikov et al. 2020): each sampled image, `s` and `s'` alike, is
    /// padded by this many pixels (edge pixels repeated) and cropped back at a uniformly random
    /// offset drawn from the replay stream; 0 = off. DrQ uses 4 for 84-pixel frames.
    #[serde(default)]
    pub random_shift: usize,
    /// The convolutions, each followed by a ReLU; their flattened output joins the
    /// proprioception at the MLP's input. Default configs/dqn-pixels.toml's: 16 filters 4×4
    /// stride 4 (a patchify stem), 32 filters 3×3 stride 1, 32 filters 3×3 stride 2
    /// (64×64 → 16 → 14 → 6).
    #[serde(default = "default_conv")]
    pub conv: Vec<nn::encoder::ConvLayer>,
}

impl Default for PixelSettings {
    fn default() -> Self {
        Self {
            width: default_frame_side(),
            height: default_frame_side(),
            frames: default_frames(),
            random_shift: 0,
            conv: default_conv(),
        }
    }
}

impl PixelSettings {
    /// The stacked image these settings give.
    pub fn image(&self) -> gym::ImageShape {
        gym::ImageShape { height: self.height, width: self.width, frames: self.frames }
    }
}

fn default_frame_side() -> usize {
    64
}
fn default_frames() -> usize {
    3
}
fn default_conv() -> Vec<nn::encoder::ConvLayer> {
    use nn::encoder::ConvLayer;
    vec![
        ConvLayer { filters: 16, kernel: 4, stride: 4 },
        ConvLayer { filters: 32, kernel: 3, stride: 1 },
        ConvLayer { filters: 32, kernel: 3, stride: 2 },
    ]
}

/// Replay buffer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// `false`: no replay; every gradient step uses the most recent `batch_size` transitions
    /// (a FIFO of `batch_size`), and no update happens before that many were collected.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Transitions kept (ignored when disabled; the FIFO holds `batch_size`).
    #[serde(default = "default_capacity")]
    pub capacity: usize,
    /// How minibatches are drawn: `uniform` (with replacement, SB3) or `prioritized` (Schaul et
    /// al. 2016, proportional: P(i) ∝ p_i^α with p_i = |δ_i| + ε after each update, new
    /// transitions at the largest priority so far, importance weights (N·P(i))^−β over their
    /// batch maximum). Absent = `uniform`.
    #[serde(default, skip_serializing_if = "ReplayKind::is_uniform")]
    pub kind: ReplayKind,
    /// Prioritized: the priority exponent α ≥ 0 (default 0.5, Rainbow's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// Prioritized: β at step 0, in [0, 1] (default 0.4, Rainbow's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_start: Option<f64>,
    /// Prioritized: β at `total_timesteps`, linear in environment steps, in [0, 1] (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_end: Option<f64>,
    /// Prioritized: ε added to |δ| so no transition's priority is 0 (> 0; default 1e-6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priority_eps: Option<f64>,
}

/// How the replay draws minibatches (`[replay] kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReplayKind {
    /// Uniform with replacement.
    #[default]
    Uniform,
    /// Proportional prioritized replay.
    Prioritized,
}

impl ReplayKind {
    /// `true` for the default.
    pub fn is_uniform(&self) -> bool {
        *self == ReplayKind::Uniform
    }
}

/// The prioritized replay's settings with their defaults filled in ([`DqnConfig::prioritized`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrioritySettings {
    /// α.
    pub alpha: f64,
    /// β at step 0.
    pub beta_start: f64,
    /// β at `total_timesteps`.
    pub beta_end: f64,
    /// ε of p = |δ| + ε.
    pub priority_eps: f64,
}

/// How the bootstrap network follows the online network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum TargetConfig {
    /// No target network: targets bootstrap from the online network itself.
    None,
    /// Copy the online network into the target every `period` **environment steps** (SB3's
    /// `target_update_interval` counts env steps, including those before `learning_starts`).
    Hard {
        /// Environment steps between copies (> 0).
        #[serde(default = "default_target_period")]
        period: u64,
    },
    /// After every gradient step, target ← τ·online + (1 − τ)·target.
    Polyak {
        /// Mixing coefficient τ in (0, 1].
        #[serde(default = "default_tau")]
        tau: f64,
    },
}

/// Linear ε schedule: ε goes from `start` to `end` over the first `fraction · total_timesteps`
/// environment steps, then stays at `end` (SB3 `exploration_*`). Or `kind = "noisy"`: noisy
/// nets (Fortunato et al. 2018, factorised Gaussian, `sigma0`) explore instead, ε is 0, and a
/// schedule key beside it is an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawExploration", into = "RawExploration")]
pub struct ExplorationConfig {
    /// `epsilon` (the schedule) or `noisy`.
    pub kind: ExplorationKind,
    /// `kind = "noisy"`: σ₀ of the factorised noise, σ = σ₀/√fan_in (≥ 0; default 0.5, the
    /// paper's).
    pub sigma0: f64,
    /// ε at step 0, in [0, 1].
    pub start: f64,
    /// Final ε, in [0, 1].
    pub end: f64,
    /// Fraction of `total_timesteps` over which ε decays, in [0, 1].
    pub fraction: f64,
}

fn default_gamma() -> f64 {
    0.98
}
fn default_lr() -> f64 {
    5e-4
}
fn default_loss() -> Loss {
    Loss::Huber
}
fn default_max_grad_norm() -> f64 {
    10.0
}
fn default_learning_starts() -> u64 {
    1000
}
fn default_train_freq() -> u64 {
    4
}
fn default_gradient_steps() -> u32 {
    1
}
fn default_n_step() -> u32 {
    1
}
fn default_true() -> bool {
    true
}
fn default_capacity() -> usize {
    100_000
}
fn default_target_period() -> u64 {
    1000
}
fn default_tau() -> f64 {
    0.005
}
fn default_eps_start() -> f64 {
    1.0
}
fn default_eps_end() -> f64 {
    0.05
}
fn default_eps_fraction() -> f64 {
    0.2
}

impl ReplayConfig {
    /// Uniform replay of `capacity` transitions, or none (`enabled = false`).
    pub fn uniform(enabled: bool, capacity: usize) -> Self {
        Self { enabled, capacity, ..Self::default() }
    }
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            capacity: default_capacity(),
            kind: ReplayKind::Uniform,
            alpha: None,
            beta_start: None,
            beta_end: None,
            priority_eps: None,
        }
    }
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self::Hard { period: default_target_period() }
    }
}

impl ExplorationConfig {
    /// ε-greedy, decaying linearly from `start` to `end` over `fraction` of the run.
    pub fn epsilon(start: f64, end: f64, fraction: f64) -> Self {
        Self { start, end, fraction, ..Self::default() }
    }
}

impl Default for ExplorationConfig {
    fn default() -> Self {
        Self {
            kind: ExplorationKind::Epsilon,
            sigma0: default_sigma0(),
            start: default_eps_start(),
            end: default_eps_end(),
            fraction: default_eps_fraction(),
        }
    }
}

/// How the agent explores (`[exploration] kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExplorationKind {
    /// ε-greedy on the linear schedule.
    #[default]
    Epsilon,
    /// Noisy linear layers; greedy on the noisy network while training, on the mean weights in
    /// evaluation.
    Noisy,
}

fn default_sigma0() -> f64 {
    0.5
}

/// `[exploration]` as written: the schedule keys are optional so that a schedule beside
/// `kind = "noisy"` can be refused, and the written form keeps the schedule keys of an ε
/// config exactly as before noisy nets existed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExploration {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    kind: Option<ExplorationKind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    sigma0: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    start: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    end: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fraction: Option<f64>,
}

impl TryFrom<RawExploration> for ExplorationConfig {
    type Error = String;
    fn try_from(raw: RawExploration) -> Result<Self, String> {
        let kind = raw.kind.unwrap_or_default();
        let defaults = ExplorationConfig::default();
        match kind {
            ExplorationKind::Noisy => {
                if raw.start.is_some() || raw.end.is_some() || raw.fraction.is_some() {
                    return Err("`exploration.kind = \"noisy\"` replaces the ε schedule: remove \
                                `exploration.start`, `exploration.end` and `exploration.fraction`"
                        .into());
                }
                Ok(Self { kind, sigma0: raw.sigma0.unwrap_or(defaults.sigma0), ..defaults })
            }
            ExplorationKind::Epsilon => {
                if raw.sigma0.is_some() {
                    return Err("`exploration.sigma0` needs `exploration.kind = \"noisy\"`".into());
                }
                Ok(Self {
                    kind,
                    sigma0: defaults.sigma0,
                    start: raw.start.unwrap_or(defaults.start),
                    end: raw.end.unwrap_or(defaults.end),
                    fraction: raw.fraction.unwrap_or(defaults.fraction),
                })
            }
        }
    }
}

impl From<ExplorationConfig> for RawExploration {
    fn from(c: ExplorationConfig) -> Self {
        match c.kind {
            ExplorationKind::Noisy => {
                Self { kind: Some(c.kind), sigma0: Some(c.sigma0), start: None, end: None, fraction: None }
            }
            ExplorationKind::Epsilon => Self {
                kind: None,
                sigma0: None,
                start: Some(c.start),
                end: Some(c.end),
                fraction: Some(c.fraction),
            },
        }
    }
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            total_timesteps: default_total_timesteps(),
            gamma: default_gamma(),
            lr: default_lr(),
            lr_end: None,
            adam_eps: default_adam_eps(),
            batch_size: default_batch_size(),
            hidden: default_hidden(),
            loss: default_loss(),
            max_grad_norm: default_max_grad_norm(),
            learning_starts: default_learning_starts(),
            train_freq: default_train_freq(),
            gradient_steps: default_gradient_steps(),
            n_step: default_n_step(),
            double_q: false,
            head: HeadKind::Q,
            value: ValueKind::Scalar,
            atoms: None,
            bins: None,
            v_min: None,
            v_max: None,
            sigma: None,
            layer_norm: false,
            observation: Observation::State,
            obs_scale: Vec::new(),
            pixels: None,
            replay: ReplayConfig::default(),
            target: TargetConfig::default(),
            exploration: ExplorationConfig::default(),
            collector: Collector::Sequential,
            training_conditions: None,
        }
    }
}

/// Rainbow's prioritized-replay values (Hessel et al. 2018, Table 1: ω = 0.5, β 0.4 → 1).
const DEFAULT_PRIORITY: PrioritySettings =
    PrioritySettings { alpha: 0.5, beta_start: 0.4, beta_end: 1.0, priority_eps: 1e-6 };

/// C51's 51 atoms, also HL-Gauss's default bin count.
const DEFAULT_SUPPORT_POINTS: usize = 51;

use crate::error::require as check;

fn in_unit_interval(x: f64) -> bool {
    (0.0..=1.0).contains(&x)
}

impl DqnConfig {
    /// Parses TOML (missing keys take their defaults) and validates the result.
    pub fn from_toml_str(text: &str) -> Result<Self, AgentError> {
        let config: Self = toml::from_str(text).map_err(|e| AgentError::ConfigParse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML file (see [`DqnConfig::from_toml_str`]).
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, AgentError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| AgentError::Io { path: path.display().to_string(), source })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            AgentError::ConfigParse(m) => AgentError::ConfigParse(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// The whole config as TOML, every key spelled out (for a run directory's `config.toml`).
    pub fn to_toml_string(&self) -> Result<String, AgentError> {
        toml::to_string(self).map_err(|e| AgentError::ConfigSerialize(e.to_string()))
    }

    /// Checks every value's range; the error names the first offending field.
    pub fn validate(&self) -> Result<(), AgentError> {
        self.common().validate()?;
        check(self.lr.is_finite() && self.lr > 0.0, "lr", "must be finite and > 0")?;
        if let Some(end) = self.lr_end {
            check(end.is_finite() && end >= 0.0, "lr_end", "must be finite and >= 0")?;
        }
        check(!self.hidden.is_empty(), "hidden", "must list at least one layer")?;
        check(self.hidden.iter().all(|&h| h > 0), "hidden", "every width must be > 0")?;
        if self.replay.enabled {
            check(self.replay.capacity > 0, "replay.capacity", "must be > 0")?;
        }
        match self.target {
            TargetConfig::None => {}
            TargetConfig::Hard { period } => check(period > 0, "target.period", "must be > 0")?,
            TargetConfig::Polyak { tau } => {
                check(tau > 0.0 && tau <= 1.0, "target.tau", "must be in (0, 1]")?;
            }
        }
        self.validate_replay()?;
        self.validate_value()?;
        let e = &self.exploration;
        check(e.sigma0.is_finite() && e.sigma0 >= 0.0, "exploration.sigma0", "must be finite and >= 0")?;
        check(in_unit_interval(e.start), "exploration.start", "must be in [0, 1]")?;
        check(in_unit_interval(e.end), "exploration.end", "must be in [0, 1]")?;
        check(in_unit_interval(e.fraction), "exploration.fraction", "must be in [0, 1]")?;
        self.validate_pixels()
    }

    /// The keys every learner's config spells out ([`CommonKeys`]).
    pub fn common(&self) -> CommonKeys<'_> {
        crate::common_keys!(self, u64::from(self.gradient_steps))
    }

    /// The stacked image of `observation = "pixels"`; `None` for state observations.
    pub fn image(&self) -> Option<gym::ImageShape> {
        self.pixel_settings().map(|p| p.image())
    }

    /// The `[pixels]` settings in force (the defaults when the table is absent) with
    /// `observation = "pixels"`; `None` for state observations.
    pub fn pixel_settings(&self) -> Option<PixelSettings> {
        match self.observation {
            Observation::State => None,
            Observation::Pixels => Some(self.pixels.clone().unwrap_or_default()),
        }
    }

    fn validate_pixels(&self) -> Result<(), AgentError> {
        let Some(p) = self.pixel_settings() else {
            return check(
                self.pixels.is_none(),
                "pixels",
                "is set but observation is \"state\" (set observation = \"pixels\")",
            );
        };
        check(p.width > 0, "pixels.width", "must be >= 1")?;
        check(p.height > 0, "pixels.height", "must be >= 1")?;
        check(p.frames > 0, "pixels.frames", "must be >= 1")?;
        check(!p.conv.is_empty(), "pixels.conv", "must list at least one convolution")?;
        check(
            p.random_shift <= p.width.min(p.height),
            "pixels.random_shift",
            "must not exceed the frame's side",
        )?;
        nn::encoder::conv_shapes(p.image(), &p.conv)
            .map_err(|e| AgentError::InvalidConfig { field: "pixels.conv".into(), reason: e.to_string() })?;
        Ok(())
    }

    fn validate_replay(&self) -> Result<(), AgentError> {
        let r = &self.replay;
        let set = [
            ("alpha", r.alpha),
            ("beta_start", r.beta_start),
            ("beta_end", r.beta_end),
            ("priority_eps", r.priority_eps),
        ];
        if r.kind == ReplayKind::Uniform {
            if let Some((key, _)) = set.iter().find(|(_, v)| v.is_some()) {
                return Err(AgentError::config(
                    format!("replay.{key}"),
                    "is a prioritized-replay setting: add `kind = \"prioritized\"` to [replay] or remove it",
                ));
            }
            return Ok(());
        }
        check(r.enabled, "replay.kind", "prioritized replay needs `replay.enabled = true`")?;
        let p = self.prioritized().unwrap_or(DEFAULT_PRIORITY);
        check(p.alpha.is_finite() && p.alpha >= 0.0, "replay.alpha", "must be finite and >= 0")?;
        check(in_unit_interval(p.beta_start), "replay.beta_start", "must be in [0, 1]")?;
        check(in_unit_interval(p.beta_end), "replay.beta_end", "must be in [0, 1]")?;
        check(
            p.priority_eps.is_finite() && p.priority_eps > 0.0,
            "replay.priority_eps",
            "must be finite and > 0",
        )
    }

    fn validate_value(&self) -> Result<(), AgentError> {
        let keys = [
            ("atoms", self.atoms.is_some(), self.value == ValueKind::C51),
            ("bins", self.bins.is_some(), self.value == ValueKind::HlGauss),
            ("sigma", self.sigma.is_some(), self.value == ValueKind::HlGauss),
            ("v_min", self.v_min.is_some(), self.value != ValueKind::Scalar),
            ("v_max", self.v_max.is_some(), self.value != ValueKind::Scalar),
        ];
        for (key, given, allowed) in keys {
            if given && !allowed {
                return Err(AgentError::config(
                    key,
                    format!("does not apply to `value = \"{}\"`", self.value.name()),
                ));
            }
        }
        let Some(s) = self.support() else { return Ok(()) };
        let points = if s.kind == ValueKind::C51 { "atoms" } else { "bins" };
        check(s.points >= 2, points, "must be >= 2")?;
        let (Some(lo), Some(hi)) = (self.v_min, self.v_max) else {
            let missing = if self.v_min.is_none() { "v_min" } else { "v_max" };
            return Err(AgentError::config(
                missing,
                "is required with a distributional `value`: the support must cover the task's returns",
            ));
        };
        check(lo.is_finite() && hi.is_finite() && lo < hi, "v_min", "must be finite and < v_max")?;
        check(s.sigma.is_finite() && s.sigma >= 0.0, "sigma", "must be finite and >= 0")
    }

    /// The prioritized replay's settings, defaults filled in; `None` for uniform replay.
    pub fn prioritized(&self) -> Option<PrioritySettings> {
        let r = &self.replay;
        (r.kind == ReplayKind::Prioritized).then(|| PrioritySettings {
            alpha: r.alpha.unwrap_or(DEFAULT_PRIORITY.alpha),
            beta_start: r.beta_start.unwrap_or(DEFAULT_PRIORITY.beta_start),
            beta_end: r.beta_end.unwrap_or(DEFAULT_PRIORITY.beta_end),
            priority_eps: r.priority_eps.unwrap_or(DEFAULT_PRIORITY.priority_eps),
        })
    }

    /// β of the importance weights after `env_step` steps: linear from `beta_start` to
    /// `beta_end` over `total_timesteps`; `None` for uniform replay.
    pub fn beta_at(&self, env_step: u64) -> Option<f64> {
        let p = self.prioritized()?;
        let progress = (env_step as f64 / self.total_timesteps as f64).min(1.0);
        Some(p.beta_start + (p.beta_end - p.beta_start) * progress)
    }

    /// A distributional value's support, defaults filled in; `None` for scalar values. An
    /// absent `v_min`/`v_max` reads as 0 here ([`DqnConfig::validate`] refuses it).
    pub fn support(&self) -> Option<SupportSettings> {
        let (lo, hi) = (self.v_min.unwrap_or(0.0), self.v_max.unwrap_or(0.0));
        match self.value {
            ValueKind::Scalar => None,
            ValueKind::C51 => Some(SupportSettings {
                kind: ValueKind::C51,
                points: self.atoms.unwrap_or(DEFAULT_SUPPORT_POINTS),
                v_min: lo,
                v_max: hi,
                sigma: 0.0,
            }),
            ValueKind::HlGauss => {
                let points = self.bins.unwrap_or(DEFAULT_SUPPORT_POINTS);
                let width = (hi - lo) / points.max(1) as f64;
                Some(SupportSettings {
                    kind: ValueKind::HlGauss,
                    points,
                    v_min: lo,
                    v_max: hi,
                    sigma: self.sigma.unwrap_or(0.75 * width),
                })
            }
        }
    }

    /// σ₀ of noisy exploration; `None` with ε-greedy.
    pub fn noisy_sigma0(&self) -> Option<f64> {
        (self.exploration.kind == ExplorationKind::Noisy).then_some(self.exploration.sigma0)
    }

    /// ε after `env_step` environment steps of the linear schedule (0 with noisy nets: the
    /// noise explores, and the action is the noisy network's greedy one).
    pub fn epsilon_at(&self, env_step: u64) -> f64 {
        if self.exploration.kind == ExplorationKind::Noisy {
            return 0.0;
        }
        let e = &self.exploration;
        let horizon = e.fraction * self.total_timesteps as f64;
        if horizon <= 0.0 {
            return e.end;
        }
        let progress = (env_step as f64 / horizon).min(1.0);
        e.start + (e.end - e.start) * progress
    }

    /// Learning rate for the gradient steps taken after `env_step` environment steps: `lr`, or the
    /// linear decay to `lr_end` over `total_timesteps` when that is set.
    pub fn lr_at(&self, env_step: u64) -> f64 {
        match self.lr_end {
            None => self.lr,
            Some(end) => {
                let progress = (env_step as f64 / self.total_timesteps as f64).min(1.0);
                self.lr + (end - self.lr) * progress
            }
        }
    }

    /// Transitions the buffer holds: `replay.capacity`, or `batch_size` when replay is off.
    pub fn buffer_capacity(&self) -> usize {
        if self.replay.enabled { self.replay.capacity } else { self.batch_size }
    }

    /// The config with every setting that cannot change what is trained put at its plain
    /// value, so two configs that train the same bytes compare equal. A sweep runs each distinct
    /// effective config once and says which variants were the same.
    /// - Double-Q without a target network is plain DQN: the online net both picks and values
    ///   the next action, and `Q(s′, argmax Q(s′, ·)) = max Q(s′, ·)`.
    /// - Without replay the capacity is unused (the FIFO holds `batch_size`).
    /// - A learning-rate decay to `lr` itself is the constant rate.
    /// - One training condition named `nominal` with no fields is the absent section.
    ///
    /// The weights trained by a config and by its effective config are identical (tested); the
    /// checkpoint files differ only in the config they record.
    pub fn effective(&self) -> Self {
        let mut c = self.clone();
        if c.target == TargetConfig::None {
            c.double_q = false;
        }
        if !c.replay.enabled {
            c.replay.capacity = default_capacity();
        }
        if c.lr_end == Some(c.lr) {
            c.lr_end = None;
        }
        if let Some([only]) = c.training_conditions.as_deref()
            && only.name == crate::conditions::NOMINAL
            && only.fields.is_empty()
        {
            c.training_conditions = None;
        }
        c
    }

    /// Bytes a training run with this config holds at its peak for `obs_dim`-long
    /// observations: the replay buffer three times over (the buffer, the snapshot a save copies
    /// it into, and the serialized trainer state), the networks being negligible beside it.
    /// `None` when that overflows `u64`.
    pub fn peak_memory_bytes(&self, obs_dim: usize) -> Option<u64> {
        let layout = crate::learner::LearnerConfig::obs_layout(self, obs_dim);
        replay::replay::ReplayBuffer::bytes_needed_for(self.buffer_capacity(), layout)?.checked_mul(3)
    }

    /// Refuses, before anything is allocated, a config whose peak memory
    /// ([`DqnConfig::peak_memory_bytes`]) exceeds `available` bytes (`None`: unknown, accepted).
    pub fn check_memory(&self, obs_dim: usize, available: Option<u64>) -> Result<(), AgentError> {
        let field = if self.replay.enabled { "replay.capacity" } else { "batch_size" };
        let needed = self.peak_memory_bytes(obs_dim);
        let Some(available) = available else { return Ok(()) };
        if needed.is_some_and(|n| n <= available) {
            return Ok(());
        }
        Err(AgentError::InsufficientMemory {
            field: field.into(),
            needed: needed.map_or_else(|| "more than 18 EB".into(), human_bytes),
            available: human_bytes(available),
            detail: match self.image() {
                None => format!(
                    "{} transitions of {obs_dim} f32 observations, held 3× at a save",
                    self.buffer_capacity()
                ),
                Some(i) => format!(
                    "{} transitions, each frame of {}×{} RGB bytes stored once, held 3× at a save",
                    self.buffer_capacity(),
                    i.height,
                    i.width
                ),
            },
        })
    }
}

/// Bytes for a person: `8.4 TB`, `512.0 MB` (decimal units).
fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 7] = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut v = b as f64;
    let mut unit = 0;
    while v >= 1000.0 && unit + 1 < UNITS.len() {
        v /= 1000.0;
        unit += 1;
    }
    if unit == 0 { format!("{b} B") } else { format!("{v:.1} {}", UNITS[unit]) }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_replay_that_cannot_fit_is_refused_naming_the_field_and_both_sizes() {
        let mut c = DqnConfig::default();
        c.replay.capacity = 100_000_000_000;
        let err = c.check_memory(21, Some(24_000_000_000)).unwrap_err().to_string();
        // 1e11 × (21·4 + 26) bytes × 3 = 33.0 TB (26: action, reward, 2 flags, final slot, 3 tags).
        assert!(
            err.contains("replay.capacity") && err.contains("33.0 TB") && err.contains("24.0 GB"),
            "{err}"
        );
        c.replay.capacity = usize::MAX;
        let err = c.check_memory(21, Some(24_000_000_000)).unwrap_err().to_string();
        assert!(err.contains("more than 18 EB"), "{err}");
        c.replay.capacity = 100_000;
        c.check_memory(21, Some(24_000_000_000)).unwrap();
        assert_eq!(c.peak_memory_bytes(21), Some(100_000 * 110 * 3));
    }

    use super::*;

    /// Each bad `[pixels]` value is refused naming its key; the shipped pixel config parses
    /// to 64×64 RGB, 3 frames, and its replay's frames are counted once, as bytes.
    #[test]
    fn pixel_settings_are_checked_and_their_frames_counted_as_bytes() {
        let with = |pixels: &str| format!("observation = \"pixels\"\n[pixels]\n{pixels}\n");
        for (toml, key) in [
            (with("width = 0"), "pixels.width"),
            (with("height = 0"), "pixels.height"),
            (with("frames = 0"), "pixels.frames"),
            (with("conv = []"), "pixels.conv"),
            (with("conv = [{ filters = 8, kernel = 65, stride = 1 }]"), "pixels.conv"),
            (with("random_shift = 65"), "pixels.random_shift"),
            ("[pixels]\nwidth = 32\n".to_string(), "pixels"),
        ] {
            let err = DqnConfig::from_toml_str(&toml).unwrap_err().to_string();
            assert!(err.contains(key), "{toml}: {err}");
        }
        let shipped =
            DqnConfig::from_toml_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/dqn-pixels.toml"))
                .unwrap();
        let image = shipped.image().unwrap();
        assert_eq!((image.width, image.height, image.frames), (64, 64, 3));
        let obs_dim = 9 + image.stacked_len();
        let frame_bytes = (100_000 + 2) * (64 * 64 * 3 + 1);
        let rows = 100_000 * (9 * 4 + 26);
        assert_eq!(shipped.peak_memory_bytes(obs_dim), Some(3 * (frame_bytes + rows) as u64));
        let err = shipped.check_memory(obs_dim, Some(2_000_000_000)).unwrap_err().to_string();
        assert!(err.contains("each frame of 64×64 RGB bytes stored once"), "{err}");
    }

    #[test]
    fn defaults_are_the_sb3_equivalent_hyperparameters() {
        let c = DqnConfig::from_toml_str("").unwrap();
        assert_eq!(c, DqnConfig::default());
        assert_eq!(c.hidden, vec![256, 256]);
        assert_eq!(c.batch_size, 256);
        assert_eq!(c.replay.capacity, 100_000);
        assert_eq!(c.learning_starts, 1000);
        assert_eq!(c.train_freq, 4);
        assert_eq!(c.gradient_steps, 1);
        assert_eq!(c.lr, 5e-4);
        assert_eq!(c.target, TargetConfig::Hard { period: 1000 });
        assert_eq!((c.exploration.start, c.exploration.end, c.exploration.fraction), (1.0, 0.05, 0.2));
        assert_eq!(c.gamma, 0.98);
        assert_eq!(c.loss, Loss::Huber);
        assert_eq!(c.max_grad_norm, 10.0);
        assert_eq!(c.total_timesteps, 300_000);
        assert!(!c.double_q);
        assert_eq!(c.n_step, 1);
    }

    #[test]
    fn unknown_keys_are_errors_naming_the_key() {
        for (text, key) in [
            ("gama = 0.9", "gama"),
            ("[replay]\ncapacty = 10", "capacty"),
            ("[target]\nkind = \"hard\"\ntau = 0.1", "tau"),
            ("[exploration]\nstrat = 1.0", "strat"),
        ] {
            let err = DqnConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(key), "error for {text:?} does not name `{key}`: {err}");
        }
    }

    #[test]
    fn out_of_range_values_are_errors_naming_the_field() {
        for (text, field) in [
            ("gamma = 1.5", "gamma"),
            ("lr = 0.0", "lr"),
            ("lr = nan", "lr"),
            ("batch_size = 0", "batch_size"),
            ("hidden = []", "hidden"),
            ("hidden = [64, 0]", "hidden"),
            ("max_grad_norm = -1.0", "max_grad_norm"),
            ("train_freq = 0", "train_freq"),
            ("n_step = 0", "n_step"),
            ("[replay]\ncapacity = 0", "replay.capacity"),
            ("[target]\nkind = \"polyak\"\ntau = 0.0", "target.tau"),
            ("[target]\nkind = \"hard\"\nperiod = 0", "target.period"),
            ("[exploration]\nend = -0.1", "exploration.end"),
            // The Rainbow and normalisation-era switches.
            ("[replay]\nkind = \"prioritized\"\nalpha = -0.5", "replay.alpha"),
            ("[replay]\nkind = \"prioritized\"\nbeta_start = 1.5", "replay.beta_start"),
            ("[replay]\nkind = \"prioritized\"\nbeta_end = -0.1", "replay.beta_end"),
            ("value = \"c51\"\natoms = 1\nv_min = 0.0\nv_max = 1.0", "atoms"),
            ("value = \"hl_gauss\"\nbins = 1\nv_min = 0.0\nv_max = 1.0", "bins"),
            ("value = \"c51\"\nv_min = 1.0\nv_max = 1.0", "v_min"),
            ("value = \"hl_gauss\"\nv_min = 0.0\nv_max = 1.0\nsigma = -0.1", "sigma"),
            ("[exploration]\nkind = \"noisy\"\nsigma0 = -1.0", "exploration.sigma0"),
        ] {
            match DqnConfig::from_toml_str(text) {
                Err(AgentError::InvalidConfig { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text:?}: expected an InvalidConfig error, got {other:?}"),
            }
        }
    }

    #[test]
    fn noisy_exploration_with_an_epsilon_schedule_is_an_error_naming_the_key() {
        for key in ["start", "end", "fraction"] {
            let text = format!("[exploration]\nkind = \"noisy\"\n{key} = 0.5");
            let err = DqnConfig::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(&format!("exploration.{key}")) || err.contains(key), "{text}: {err}");
        }
    }

    #[test]
    fn toml_round_trip_keeps_every_value() {
        let mut c = DqnConfig {
            double_q: true,
            max_grad_norm: f64::INFINITY,
            target: TargetConfig::Polyak { tau: 0.01 },
            ..DqnConfig::default()
        };
        c.replay.enabled = false;
        let text = c.to_toml_string().unwrap();
        assert_eq!(DqnConfig::from_toml_str(&text).unwrap(), c, "{text}");
        let none = DqnConfig { target: TargetConfig::None, ..DqnConfig::default() };
        assert_eq!(DqnConfig::from_toml_str(&none.to_toml_string().unwrap()).unwrap(), none);
    }

    #[test]
    fn epsilon_schedule_is_linear_then_flat() {
        let c = DqnConfig { total_timesteps: 1000, ..DqnConfig::default() };
        // Horizon 0.2 * 1000 = 200 steps from 1.0 to 0.05.
        assert_eq!(c.epsilon_at(0), 1.0);
        assert!((c.epsilon_at(100) - 0.525).abs() < 1e-12);
        assert!((c.epsilon_at(200) - 0.05).abs() < 1e-12);
        assert!((c.epsilon_at(999) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn lr_schedule_is_linear_over_the_run() {
        let constant = DqnConfig { total_timesteps: 1000, lr: 4e-4, ..DqnConfig::default() };
        assert_eq!(constant.lr_at(0), 4e-4);
        assert_eq!(constant.lr_at(999), 4e-4);
        let decay = DqnConfig { lr_end: Some(0.0), ..constant };
        assert_eq!(decay.lr_at(0), 4e-4);
        assert!((decay.lr_at(250) - 3e-4).abs() < 1e-15);
        assert_eq!(decay.lr_at(1000), 0.0);
        assert_eq!(decay.lr_at(5000), 0.0, "clamped after the horizon");
        assert!(DqnConfig { lr_end: Some(-1e-4), ..decay.clone() }.validate().is_err());
        assert!(DqnConfig { lr_end: Some(f64::NAN), ..decay.clone() }.validate().is_err());
        // Absent stays absent in the written config, and a written schedule reads back.
        assert!(!DqnConfig::default().to_toml_string().unwrap().contains("lr_end"));
        let text = decay.to_toml_string().unwrap();
        let back: DqnConfig = toml::from_str(&text).unwrap();
        assert_eq!(back.lr_end, Some(0.0));
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        let plain = DqnConfig::from_toml_file(format!("{dir}/dqn.toml")).unwrap();
        // The agent's defaults are env-agnostic (SB3's); the push config adds its input scaling,
        // a learning rate halved for those O(1) inputs and γ = 0.95, which keeps the greedy
        // policy out of `hold` traps (measured; see the config's comment).
        assert_eq!(plain.obs_scale.len(), 21, "one multiplier per push-v1 observation value");
        assert_eq!((plain.lr, plain.gamma), (0.00025, 0.95));
        let defaults = DqnConfig::default();
        // ... and pipelines (an absent key stays sequential, so older configs keep their meaning).
        assert_eq!(plain.collector, Collector::Pipelined);
        assert_eq!(
            DqnConfig {
                obs_scale: vec![],
                lr: defaults.lr,
                gamma: defaults.gamma,
                collector: Collector::Sequential,
                ..plain.clone()
            },
            DqnConfig::default(),
            "configs/dqn.toml spells out the defaults"
        );
        let double = DqnConfig::from_toml_file(format!("{dir}/double-dqn.toml")).unwrap();
        assert!(double.double_q);
        assert_eq!(DqnConfig { double_q: false, ..double }, plain);
    }
}
