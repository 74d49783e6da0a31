//! The one error type of the network toolkit.
//!
//! Why typed: a corrupt checkpoint or an impossible layer shape reaches a person through the
//! CLI, so each error names the tensor, the key or the field at fault. The learner crate maps
//! these onto its own error type variant for variant, so its messages stay the same.

use thiserror::Error;

/// Everything that can go wrong in the network toolkit.
#[derive(Debug, Error)]
pub enum NnError {
    /// A layer's construction parameter is out of its allowed range.
    #[error("invalid config value for `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field, as spelled in TOML (`conv`, `encoder`).
        field: String,
        /// What the field must satisfy.
        reason: String,
    },
    /// A safetensors file could not be parsed or written.
    #[error("safetensors: {0}")]
    SafeTensors(String),
    /// A tensor the loader expects is not in the file.
    #[error("tensor `{0}` is missing from the checkpoint")]
    MissingTensor(String),
    /// A tensor in the file has another shape or dtype than the caller expects.
    #[error("tensor `{tensor}`: expected {expected}, found {found}")]
    TensorMismatch {
        /// The tensor's name in the file (`q/hidden0/weight`).
        tensor: String,
        /// What the caller expects (shape and dtype).
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// The `__metadata__` of a file, or a saved RNG state, is missing or malformed.
    #[error("checkpoint metadata: {0}")]
    Metadata(String),
}

impl From<safetensors::SafeTensorError> for NnError {
    fn from(e: safetensors::SafeTensorError) -> Self {
        Self::SafeTensors(e.to_string())
    }
}
