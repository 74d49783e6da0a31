//! The one error type of the crate.
//!
//! Why typed: the CLI reports bad configs and corrupt checkpoints to a person, so every error
//! names what is wrong (the config field, the tensor, the metadata key) instead of panicking.

use thiserror::Error;

/// Everything that can go wrong in the agent crate.
#[derive(Debug, Error)]
pub enum AgentError {
    /// A config value is out of its allowed range.
    #[error("invalid config value for `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field, as spelled in TOML (`replay.capacity`, `gamma`).
        field: String,
        /// What the field must satisfy.
        reason: String,
    },
    /// The config needs more memory than the machine has available: refused before anything
    /// is allocated or written.
    #[error(
        "`{field}` needs {needed} of memory ({detail}), but this machine has {available} available; \
         lower `{field}`"
    )]
    InsufficientMemory {
        /// The config field that sets the size (`replay.capacity`).
        field: String,
        /// What the allocation needs, human-readable (`8.4 TB`).
        needed: String,
        /// `MemAvailable` from `/proc/meminfo`, human-readable.
        available: String,
        /// How `needed` was computed.
        detail: String,
    },
    /// The TOML text could not be parsed into a config (syntax error, unknown key, wrong type).
    #[error("cannot parse config: {0}")]
    ConfigParse(String),
    /// The config could not be written as TOML.
    #[error("cannot serialize config: {0}")]
    ConfigSerialize(String),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file could not be written in place (`rundir::write_atomic`; names the file).
    #[error(transparent)]
    Write(#[from] rundir::RunDirError),
    /// A safetensors file could not be parsed or written.
    #[error("safetensors: {0}")]
    SafeTensors(String),
    /// A tensor the loader expects is not in the file.
    #[error("tensor `{0}` is missing from the checkpoint")]
    MissingTensor(String),
    /// A tensor in the file has another shape or dtype than the config implies.
    #[error("tensor `{tensor}`: expected {expected}, found {found}")]
    TensorMismatch {
        /// The tensor's name in the file (`q/hidden0/weight`).
        tensor: String,
        /// What the config implies (shape and dtype).
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// The `__metadata__` of a checkpoint or trainer state is missing or malformed.
    #[error("checkpoint metadata: {0}")]
    Metadata(String),
    /// Arguments of a call disagree in size (observation length, batch arrays).
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape {
        /// Which argument.
        what: String,
        /// The length the call needs.
        expected: usize,
        /// The length it got.
        got: usize,
    },
    /// A replay buffer refused a transition, a priority update or a frame ([`replay::ReplayError`]:
    /// what no code of this crate raises itself).
    #[error(transparent)]
    Replay(replay::ReplayError),
    /// An environment whose action space is not the kind its learner acts in (a box given to
    /// DQN, a discrete space to an actor-critic).
    #[error("the environment's action space is {got}; this learner needs {expected}")]
    ActionSpace {
        /// The kind the learner acts in.
        expected: &'static str,
        /// The environment's space.
        got: String,
    },
    /// An action index outside `0..n_actions`.
    #[error("action {action} out of range for {n_actions} actions")]
    ActionOutOfRange {
        /// The action.
        action: usize,
        /// The number of actions.
        n_actions: usize,
    },
    /// A continuous action holds a value that is not a finite number (NaN or ±inf).
    #[error("{what}: action component {index} is {value}, not a finite number")]
    NonFiniteAction {
        /// Where the action was given (`env step`, `replay push`, `critic values`).
        what: String,
        /// The offending component.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// The environment returned an error.
    #[error("environment: {0}")]
    Env(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// Replaying the saved in-progress episode after a resume did not reproduce its observation:
    /// the environment (or the condition passed) is not the same as before the save.
    #[error("resume: replaying the in-progress episode gave a different observation (step {step})")]
    EnvReplayMismatch {
        /// Steps into the replayed episode where it diverged.
        step: usize,
    },
    /// The environment's observations are not what the learner's config declares
    /// (`observation = "pixels"` against a state environment, or another image size).
    #[error("the learner expects observations of {learner}, the environment gives {env}")]
    ObservationLayout {
        /// The learner's layout, in words.
        learner: String,
        /// The environment's.
        env: String,
    },
}

impl AgentError {
    /// An [`AgentError::InvalidConfig`] naming `field` (as spelled in TOML) and what it must satisfy.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig { field: field.into(), reason: reason.into() }
    }

    pub(crate) fn shape(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Self::Shape { what: what.into(), expected, got }
    }
}

/// `Ok` when `ok`, else [`AgentError::InvalidConfig`] naming `field`: one config check.
pub(crate) fn require(ok: bool, field: &str, reason: &str) -> Result<(), AgentError> {
    if ok { Ok(()) } else { Err(AgentError::config(field, reason)) }
}

/// The network toolkit's errors are this crate's, variant for variant: the same messages.
impl From<nn::NnError> for AgentError {
    fn from(e: nn::NnError) -> Self {
        use nn::NnError as N;
        match e {
            N::InvalidConfig { field, reason } => Self::InvalidConfig { field, reason },
            N::SafeTensors(m) => Self::SafeTensors(m),
            N::MissingTensor(t) => Self::MissingTensor(t),
            N::TensorMismatch { tensor, expected, found } => Self::TensorMismatch { tensor, expected, found },
            N::Metadata(m) => Self::Metadata(m),
        }
    }
}

/// The replay crate's errors are this crate's, variant for variant: the same messages.
impl From<replay::ReplayError> for AgentError {
    fn from(e: replay::ReplayError) -> Self {
        use replay::ReplayError as R;
        match e {
            R::InvalidConfig { field, reason } => Self::InvalidConfig { field, reason },
            R::Shape { what, expected, got } => Self::Shape { what, expected, got },
            R::ActionOutOfRange { action, n_actions } => Self::ActionOutOfRange { action, n_actions },
            R::NonFiniteAction { what, index, value } => Self::NonFiniteAction { what, index, value },
            R::Action(e) => Self::Env(e.into()),
            R::Metadata(m) => Self::Metadata(m),
            e @ (R::ReplayDiscontinuity | R::PriorityUpdate { .. } | R::Pixels(_)) => Self::Replay(e),
        }
    }
}

impl From<safetensors::SafeTensorError> for AgentError {
    fn from(e: safetensors::SafeTensorError) -> Self {
        Self::SafeTensors(e.to_string())
    }
}
