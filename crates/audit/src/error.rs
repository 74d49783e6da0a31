//! [`AuditError`]: every error names the file it concerns.

use std::path::PathBuf;

/// Errors from writing or reading an audit log. Each names the file.
#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    #[error("{}: I/O error: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Not even the MCAP magic and header record could be read.
    #[error("{}: not an MCAP file ({detail})", path.display())]
    NotMcap { path: PathBuf, detail: String },
    /// A message inside an intact (CRC-checked) chunk is not the JSON its channel promises.
    #[error("{}: bad JSON in message {sequence} on channel {channel}: {detail}", path.display())]
    BadJson { path: PathBuf, channel: String, sequence: u32, detail: String },
    /// The file has no channel with this topic (in the part that could be read).
    #[error("{}: no channel `{channel}` in the readable part of the file", path.display())]
    MissingChannel { path: PathBuf, channel: String },
    /// A record holds an optional field the log's schema does not declare.
    #[error("{}: a record holds `{field}`, which this log's schema does not declare (create the writer with it in OptionalFields)", path.display())]
    UndeclaredField { path: PathBuf, field: String },
    /// The MCAP writer failed.
    #[error("{}: MCAP write error: {source}", path.display())]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
}
