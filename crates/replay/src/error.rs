//! The one error type of the replay crate.
//!
//! Why typed: a replay that would store a wrong transition, or a saved buffer that does not
//! read back, is refused with what is wrong (the argument, the row, the file's key) instead of
//! corrupting a run. The learner crate maps these onto its own error type variant for variant,
//! so its messages stay the same.

use thiserror::Error;

/// Everything that can go wrong in the replay crate.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// A construction parameter is out of its allowed range.
    #[error("invalid config value for `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field, as spelled in TOML (`replay.capacity`, `replay.alpha`).
        field: String,
        /// What the field must satisfy.
        reason: String,
    },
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
    /// An action that is not of the replay's space for another reason.
    #[error("environment: {0}")]
    Action(#[source] gym::ActionError),
    /// A transition's observation is not the previous transition's next observation, although
    /// the previous one did not end the episode: the buffer would store a wrong next state.
    #[error("replay: transition does not continue the previous one (obs differs from its next_obs)")]
    ReplayDiscontinuity,
    /// A priority update names a transition outside the buffer or holds a TD error that is not
    /// a finite number (it would corrupt the sum tree); nothing is changed.
    #[error("prioritized replay: priority update row {row}: {reason}")]
    PriorityUpdate {
        /// The row of the update (position in the indices / TD errors given).
        row: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A saved buffer's metadata is missing or malformed.
    #[error("checkpoint metadata: {0}")]
    Metadata(String),
    /// An image observation that cannot be stored as frames (a value that is not a byte,
    /// stacks that are not the previous frames shifted).
    #[error("{0}")]
    Pixels(String),
}

impl ReplayError {
    /// A [`ReplayError::InvalidConfig`] naming `field` (as spelled in TOML) and what it must satisfy.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig { field: field.into(), reason: reason.into() }
    }

    pub(crate) fn shape(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Self::Shape { what: what.into(), expected, got }
    }
}
