//! Errors of the task layer, each naming what is wrong.

/// Everything push-v1 refuses.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The scene could not be loaded or driven.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// A pixel observation that cannot be made (a stack of 0 frames).
    #[error("pixel observation: {0}")]
    Pixels(String),
    /// An action set name that push-v1 does not define.
    #[error("unknown action set '{0}' (known: planar-9, planar-5, planar-box)")]
    UnknownActionSet(String),
    /// An action id outside the action set.
    #[error("action id {id} is out of range for action set {set} (valid: 0..{n})")]
    ActionOutOfRange {
        /// The offending id.
        id: usize,
        /// The action set's name.
        set: &'static str,
        /// Number of actions in the set.
        n: usize,
    },
    /// A discrete action id given to the continuous set, or a vector to a discrete one.
    #[error("action set {set} takes {expected}, got {got}")]
    ActionKind {
        /// The action set's name.
        set: &'static str,
        /// What the set takes.
        expected: &'static str,
        /// What it was given.
        got: String,
    },
    /// A continuous action of the wrong length.
    #[error("action set {set} takes actions of {expected} values, got {got}")]
    ActionLength {
        /// The action set's name.
        set: &'static str,
        /// The set's action length.
        expected: usize,
        /// The given length.
        got: usize,
    },
    /// A continuous action with a NaN or infinite value (clipping would hide it).
    #[error("action set {set}: action value {index} is {value}, not a finite number")]
    NonFiniteAction {
        /// The action set's name.
        set: &'static str,
        /// Index of the first non-finite value.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A condition field with an impossible value.
    #[error("condition '{condition}': field `{field}` = {value}: {reason}")]
    InvalidCondition {
        /// Condition name.
        condition: String,
        /// Field name, as a panel spells it.
        field: &'static str,
        /// Offending value, as text.
        value: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// `step` was called on an episode that already ended (the env never auto-resets).
    #[error("step called after the episode ended ({0}); call reset first")]
    EpisodeOver(&'static str),
    /// `step` was called before any `reset`.
    #[error("step called before reset")]
    NotReset,
}
