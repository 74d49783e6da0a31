//! [`AuditWriter`]: the MCAP writer.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;
use mcap::{WriteOptions, Writer};

use crate::error::AuditError;
use crate::record::{OptionalFields, ScenePoses, TransitionRecord};
use crate::schema::{
    MESSAGE_ENCODING, METADATA_NAME, SCENE_SCHEMA_NAME, SCENE_TOPIC, SCHEMA_ENCODING,
    TRANSITIONS_SCHEMA_NAME, TRANSITIONS_TOPIC, scene_json_schema, scene_message,
    transition_json_schema_with,
};

/// Target chunk size before compression: a chunk is closed (compressed, written) and flushed to
/// the OS as soon as its messages exceed this many bytes, so a crash loses at most about this
/// much of the log's content.
pub const CHUNK_SIZE: u64 = 256 * 1024;

/// Log-time spacing between consecutive episodes in [`episode_log_time`]: 5 s.
pub const EPISODE_SPACING_NS: u64 = 5_000_000_000;
/// Log-time spacing between consecutive steps in [`episode_log_time`]: 0.04 s (the 25 Hz
/// control rate).
pub const STEP_NS: u64 = 40_000_000;

/// A log time for step `step` of the `episode_index`-th episode written (0, 1, 2, ... in
/// write order, not the episode id): `episode_index · 5 s + step · 0.04 s`, so Foxglove's
/// timeline shows episodes in order, one after another. Episodes longer than 125 steps
/// (5 s / 0.04 s) run into the next episode's window; the times then interleave but stay
/// valid. Saturates at `u64::MAX`.
pub fn episode_log_time(episode_index: u64, step: u32) -> u64 {
    episode_index.saturating_mul(EPISODE_SPACING_NS).saturating_add(u64::from(step).saturating_mul(STEP_NS))
}

/// Counts of what a finished writer wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteStats {
    pub transitions: u64,
    pub scenes: u64,
    /// Message chunks written (each one flushed to the OS when it was closed). The file has one
    /// more: mcap puts the schemas and channels in a first, message-less chunk.
    pub chunks: u64,
}

type Inner = Writer<NoSeek<BufWriter<File>>>;

/// How the chunks of a log are compressed. Readers see it per chunk (the MCAP chunk record's
/// `compression` field, Foxglove's standard names `"zstd"`, `"lz4"`, `""`), so a reader reads
/// logs of every kind, the uncompressed ones written before compression too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// Stored as is (every log before compression was added).
    None,
    /// Zstandard at its default level, on one thread (the bytes then depend on nothing but the
    /// content). What [`AuditWriter::create`] writes.
    #[default]
    Zstd,
    /// LZ4 frames (with the crate's `lz4` feature).
    #[cfg(feature = "lz4")]
    Lz4,
}

impl ChunkCompression {
    /// The MCAP chunk `compression` name.
    pub fn name(self) -> &'static str {
        match self {
            ChunkCompression::None => "",
            ChunkCompression::Zstd => "zstd",
            #[cfg(feature = "lz4")]
            ChunkCompression::Lz4 => "lz4",
        }
    }

    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            ChunkCompression::None => None,
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            #[cfg(feature = "lz4")]
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
        }
    }
}

/// Writes an audit log: a chunked MCAP, zstd-compressed chunks ([`ChunkCompression`]), with
/// channels `/transitions` and `/scene` and a `pushbench` metadata record.
///
/// The file keeps its final name from the start: each chunk is written whole (the writer
/// buffers the chunk in memory, then compresses and writes it and its message indexes and flushes), so a
/// crash leaves a file that [`crate::read_audit`] reads up to the last complete chunk.
/// [`AuditWriter::finish`] writes the summary and footer; dropping an unfinished writer
/// finishes it too (errors ignored), so an interrupted run just drops it.
#[derive(Debug)]
pub struct AuditWriter {
    path: PathBuf,
    inner: Option<InnerDbg>,
    transitions_channel: u16,
    scene_channel: u16,
    transitions_seq: u32,
    scene_seq: u32,
    chunk_bytes: u64,
    stats: WriteStats,
    optional: OptionalFields,
}

/// `mcap::Writer` has no `Debug`; this wrapper gives one.
struct InnerDbg(Inner);

impl std::fmt::Debug for InnerDbg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("mcap::Writer")
    }
}

// MCAP message record overhead: opcode (1) + length (8) + channel id (2) + sequence (4) +
// log time (8) + publish time (8).
const MESSAGE_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

impl AuditWriter {
    /// Creates (truncates) `path` and writes the MCAP header, both schemas and channels, and the
    /// `pushbench` metadata record holding `metadata` (spec version, MuJoCo version, panel hash,
    /// checkpoint hash, commit, ...). All of this precedes the first chunk, so even a file cut
    /// right after creation identifies itself.
    pub fn create(path: impl AsRef<Path>, metadata: &BTreeMap<String, String>) -> Result<Self, AuditError> {
        Self::create_with(path, metadata, ChunkCompression::default())
    }

    /// [`AuditWriter::create`] with the chunks compressed as `compression` says.
    pub fn create_with(
        path: impl AsRef<Path>,
        metadata: &BTreeMap<String, String>,
        compression: ChunkCompression,
    ) -> Result<Self, AuditError> {
        Self::open(path, metadata, compression, OptionalFields::NONE)
    }

    /// [`AuditWriter::create`] for records that may hold `optional`'s fields: the schema
    /// declares them ([`crate::transition_json_schema_with`]).
    pub fn create_declaring(
        path: impl AsRef<Path>,
        metadata: &BTreeMap<String, String>,
        optional: OptionalFields,
    ) -> Result<Self, AuditError> {
        Self::open(path, metadata, ChunkCompression::default(), optional)
    }

    fn open(
        path: impl AsRef<Path>,
        metadata: &BTreeMap<String, String>,
        compression: ChunkCompression,
        optional: OptionalFields,
    ) -> Result<Self, AuditError> {
        let path = path.as_ref().to_path_buf();
        let mcap_err = |source| AuditError::Mcap { path: path.clone(), source };
        let file = File::create(&path).map_err(|source| AuditError::Io { path: path.clone(), source })?;
        let options = WriteOptions::new()
            .compression(compression.mcap())
            // One thread: zstd's multi-threaded frames would depend on the thread count.
            .compression_threads(0)
            .chunk_size(None)
            .disable_seeking(true)
            .library(format!("pushbench-audit/{} ({})", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER));
        let mut w = options.create(NoSeek::new(BufWriter::new(file))).map_err(mcap_err)?;
        let transitions_schema = serde_json::to_vec(&transition_json_schema_with(optional))
            .expect("a serde_json::Value always serializes");
        let scene_schema =
            serde_json::to_vec(&scene_json_schema()).expect("a serde_json::Value always serializes");
        let ts =
            w.add_schema(TRANSITIONS_SCHEMA_NAME, SCHEMA_ENCODING, &transitions_schema).map_err(mcap_err)?;
        let ss = w.add_schema(SCENE_SCHEMA_NAME, SCHEMA_ENCODING, &scene_schema).map_err(mcap_err)?;
        let no_meta = BTreeMap::new();
        let transitions_channel =
            w.add_channel(ts, TRANSITIONS_TOPIC, MESSAGE_ENCODING, &no_meta).map_err(mcap_err)?;
        let scene_channel = w.add_channel(ss, SCENE_TOPIC, MESSAGE_ENCODING, &no_meta).map_err(mcap_err)?;
        w.write_metadata(&Metadata { name: METADATA_NAME.to_string(), metadata: metadata.clone() })
            .map_err(mcap_err)?;
        w.flush().map_err(mcap_err)?;
        Ok(Self {
            path,
            inner: Some(InnerDbg(w)),
            transitions_channel,
            scene_channel,
            transitions_seq: 0,
            scene_seq: 0,
            chunk_bytes: 0,
            stats: WriteStats::default(),
            optional,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one transition on `/transitions` at `log_time_ns` (see [`episode_log_time`]).
    /// A record holding an optional field the writer was not created declaring is refused
    /// ([`AuditError::UndeclaredField`]): its schema would reject it.
    pub fn write_transition(&mut self, rec: &TransitionRecord, log_time_ns: u64) -> Result<(), AuditError> {
        let held = rec.optional_fields();
        if !self.optional.covers(held) {
            let field = held.names().into_iter().find(|f| !self.optional.names().contains(f)).unwrap_or("?");
            return Err(AuditError::UndeclaredField { path: self.path.clone(), field: field.to_string() });
        }
        let data = serde_json::to_vec(rec).expect("a TransitionRecord always serializes");
        let (channel, seq) = (self.transitions_channel, self.transitions_seq);
        self.write_message(channel, seq, log_time_ns, &data)?;
        self.transitions_seq = self.transitions_seq.wrapping_add(1);
        self.stats.transitions += 1;
        Ok(())
    }

    /// Writes one scene frame on `/scene` at `log_time_ns`: a `foxglove.FrameTransforms` with
    /// frames `gripper`, `object`, `goal` under `world` (see [`crate::scene_message`]).
    pub fn write_scene(&mut self, poses: &ScenePoses, log_time_ns: u64) -> Result<(), AuditError> {
        let data = serde_json::to_vec(&scene_message(poses, log_time_ns))
            .expect("a serde_json::Value always serializes");
        let (channel, seq) = (self.scene_channel, self.scene_seq);
        self.write_message(channel, seq, log_time_ns, &data)?;
        self.scene_seq = self.scene_seq.wrapping_add(1);
        self.stats.scenes += 1;
        Ok(())
    }

    fn write_message(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), AuditError> {
        let path = &self.path;
        let mcap_err = |source| AuditError::Mcap { path: path.clone(), source };
        let w = &mut self.inner.as_mut().expect("inner is only taken by finish/drop").0;
        w.write_to_known_channel(
            &MessageHeader { channel_id, sequence, log_time, publish_time: log_time },
            data,
        )
        .map_err(mcap_err)?;
        self.chunk_bytes += MESSAGE_OVERHEAD + data.len() as u64;
        if self.chunk_bytes >= CHUNK_SIZE {
            // Closes the chunk (writing it and its message indexes) and flushes to the OS.
            w.flush().map_err(mcap_err)?;
            self.chunk_bytes = 0;
            self.stats.chunks += 1;
        }
        Ok(())
    }

    /// Closes the last chunk, writes the summary section and footer, flushes and syncs the file.
    pub fn finish(mut self) -> Result<WriteStats, AuditError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<WriteStats, AuditError> {
        let Some(InnerDbg(mut w)) = self.inner.take() else {
            return Ok(self.stats);
        };
        let path = &self.path;
        let io_err = |source| AuditError::Io { path: path.clone(), source };
        if self.chunk_bytes > 0 {
            self.stats.chunks += 1;
            self.chunk_bytes = 0;
        }
        w.finish().map_err(|source| AuditError::Mcap { path: path.clone(), source })?;
        let mut buffered = w.into_inner().into_inner();
        buffered.flush().map_err(io_err)?;
        let file = buffered.into_inner().map_err(|e| io_err(e.into_error()))?;
        file.sync_all().map_err(io_err)?;
        Ok(self.stats)
    }
}

impl Drop for AuditWriter {
    fn drop(&mut self) {
        let _ = self.finish_inner();
    }
}
