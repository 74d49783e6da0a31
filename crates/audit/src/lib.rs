//! The pushbench audit log.
//!
//! Every number in a pushbench table must trace back to the transitions that produced it. The
//! audit log is an MCAP file (chunked, chunks zstd-compressed; readable by Foxglove, the `mcap`
//! CLI and the official readers, which all know MCAP's standard compressions) with
//!
//! * channel `/transitions` (schema `pushbench.Transition`, `jsonschema`, JSON messages): one
//!   [`TransitionRecord`] per transition (training: sampled replay batches; evaluation: every
//!   transition);
//! * channel `/scene` (schema `foxglove.FrameTransforms`, `jsonschema`, JSON messages): frames
//!   `gripper`, `object`, `goal` under `world`, so Foxglove's 3D panel replays an episode;
//! * metadata record `pushbench`: the caller's key/values (spec version, MuJoCo version, panel
//!   hash, checkpoint hash, commit, ...).
//!
//! [`AuditWriter`] writes it, [`read_audit`] reads it back (also a crash-cut or damaged file,
//! up to what is intact, saying what was lost), and [`summary`], [`worst`], [`episode`] and
//! [`verify`] are the analyses `pushbench audit` prints.
//!
//! This crate depends on nothing else of the project.

mod analysis;
mod error;
mod reader;
mod record;
mod schema;
mod writer;

pub use analysis::{
    Check, ConditionSummary, EpisodeSummary, QUANTILE_LEVELS, Quantiles, Trap, VERIFY_TOLERANCE,
    VerifyFailure, VerifyReport, agrees, episode, episodes, quantile, render_record, render_records,
    render_summary, render_traps, summary, traps, verify, verify_with_tolerance, worst,
};
pub use error::AuditError;
pub use reader::{AuditFile, Completeness, DamagedRecord, read_audit};
pub use record::{
    OptionalFields, RewardTermsRecord, ScenePoses, TransitionRecord, f64_from_json, f64_to_json, hash_hex,
    obs_hash, pixels_hash, source_kind,
};
pub use schema::{
    GOAL_FRAME, GRIPPER_FRAME, MESSAGE_ENCODING, METADATA_NAME, OBJECT_FRAME, SCENE_SCHEMA_NAME, SCENE_TOPIC,
    SCHEMA_ENCODING, TRANSITIONS_SCHEMA_NAME, TRANSITIONS_TOPIC, WORLD_FRAME, scene_from_message,
    scene_json_schema, scene_message, transition_json_schema, transition_json_schema_with,
};
pub use writer::{
    AuditWriter, CHUNK_SIZE, ChunkCompression, EPISODE_SPACING_NS, STEP_NS, WriteStats, episode_log_time,
};
