//! [`read_audit`]: the crash-tolerant reader.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::McapError;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::AuditError;
use crate::record::{ScenePoses, TransitionRecord};
use crate::schema::{METADATA_NAME, SCENE_TOPIC, TRANSITIONS_TOPIC, scene_from_message};

/// Largest top-level record the reader accepts (also bounded by the file size). A corrupt length
/// field beyond this stops the read instead of allocating.
const RECORD_LENGTH_LIMIT: u64 = 256 * 1024 * 1024;
/// Largest uncompressed size a chunk may claim. Decompression allocates what the chunk header
/// says, so a damaged size field beyond this marks the chunk damaged instead of allocating it.
const CHUNK_UNCOMPRESSED_LIMIT: u64 = RECORD_LENGTH_LIMIT;

/// What the reader could read, and what it could not.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Completeness {
    /// The whole file read: footer and end magic present, every chunk intact, the data
    /// section CRC and summary statistics agree with what was read.
    pub complete: bool,
    /// File size.
    pub bytes_total: u64,
    /// Bytes of the records that were read and accepted (the magic and header included);
    /// `bytes_total − bytes_read_ok` bytes were lost: a partial last record after a crash,
    /// and any corrupt chunks.
    pub bytes_read_ok: u64,
    /// Messages (transitions and scene frames) read.
    pub messages_read: u64,
    /// Intact chunks read (including the first, message-less chunk mcap writes the schemas and
    /// channels into).
    pub chunks_read: u64,
    /// Records skipped because they were damaged (a chunk failing its CRC, a record whose body
    /// does not parse) though their length field still framed them, with where they are.
    pub damaged: Vec<DamagedRecord>,
    /// Why the file is not complete (`None` when it is).
    pub lost_note: Option<String>,
}

impl Completeness {
    /// Bytes not accounted for by accepted records.
    pub fn bytes_lost(&self) -> u64 {
        self.bytes_total.saturating_sub(self.bytes_read_ok)
    }
}

impl fmt::Display for Completeness {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.complete {
            write!(
                f,
                "complete: {} messages in {} chunks, {} bytes",
                self.messages_read, self.chunks_read, self.bytes_total
            )
        } else {
            write!(
                f,
                "INCOMPLETE: {} messages in {} intact chunks; {} of {} bytes read, {} lost",
                self.messages_read,
                self.chunks_read,
                self.bytes_read_ok,
                self.bytes_total,
                self.bytes_lost()
            )?;
            if let Some(note) = &self.lost_note {
                write!(f, ": {note}")?;
            }
            Ok(())
        }
    }
}

/// A damaged record the reader skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DamagedRecord {
    /// MCAP opcode of the record (0x06: chunk, 0x07: message index, ...).
    pub opcode: u8,
    /// File offset of the record.
    pub offset: u64,
    /// Length of the record (opcode and length field included).
    pub length: u64,
    /// What was wrong (e.g. "Chunk CRC failed (expected ..., got ...)").
    pub error: String,
}

/// Everything read from an audit log.
#[derive(Debug, Clone, PartialEq)]
pub struct AuditFile {
    pub path: PathBuf,
    /// Transitions in file order.
    pub transitions: Vec<TransitionRecord>,
    /// Log time of each transition (same index).
    pub transition_log_times: Vec<u64>,
    /// Scene frames in file order.
    pub scenes: Vec<ScenePoses>,
    /// The `pushbench` metadata record (empty if it was not readable).
    pub metadata: BTreeMap<String, String>,
    pub completeness: Completeness,
}

struct Channel {
    topic: String,
}

/// A message whose channel was not known yet: header, data, and `Some((offset, length))` if it
/// was a top-level record (see [`State::message`]).
type PendingMessage = (mcap::records::MessageHeader, Vec<u8>, Option<(u64, u64)>);

struct State<'p> {
    path: &'p Path,
    saw_header: bool,
    saw_data_end: bool,
    saw_footer: bool,
    channels: HashMap<u16, Channel>,
    stats_message_count: Option<u64>,
    /// Messages seen before their channel record (e.g. the chunk holding the channels was
    /// damaged; the summary repeats them), decoded once the channel is known.
    pending: Vec<PendingMessage>,
    unknown_channel_messages: u64,
    out: AuditFile,
}

impl State<'_> {
    fn add_channel(&mut self, c: mcap::records::Channel) {
        self.channels.insert(c.id, Channel { topic: c.topic });
    }

    /// Decodes one message. `unprotected` is `Some((offset, length))` for a message record
    /// outside any chunk: no chunk CRC vouches for it (the writer never puts one there; a
    /// damaged record can turn into one), so if it does not decode it is skipped as damaged
    /// instead of failing the read.
    fn message(
        &mut self,
        header: mcap::records::MessageHeader,
        data: &[u8],
        unprotected: Option<(u64, u64)>,
    ) -> Result<(), AuditError> {
        match self.decode(header, data) {
            Err(e @ AuditError::BadJson { .. }) => match unprotected {
                Some((offset, length)) => {
                    self.damaged(mcap::records::op::MESSAGE, offset, length, e.to_string());
                    Ok(())
                }
                None => Err(e),
            },
            Ok(false) => {
                self.pending.push((header, data.to_vec(), unprotected));
                Ok(())
            }
            Ok(true) => {
                if let Some((_, length)) = unprotected {
                    self.out.completeness.bytes_read_ok += length;
                }
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Decodes one message; `Ok(false)` if its channel is not known (yet).
    fn decode(&mut self, header: mcap::records::MessageHeader, data: &[u8]) -> Result<bool, AuditError> {
        let Some(channel) = self.channels.get(&header.channel_id) else {
            return Ok(false);
        };
        let bad_json = |detail: String| AuditError::BadJson {
            path: self.path.to_path_buf(),
            channel: channel.topic.clone(),
            sequence: header.sequence,
            detail,
        };
        match channel.topic.as_str() {
            TRANSITIONS_TOPIC => {
                let rec: TransitionRecord =
                    serde_json::from_slice(data).map_err(|e| bad_json(e.to_string()))?;
                self.out.transitions.push(rec);
                self.out.transition_log_times.push(header.log_time);
            }
            SCENE_TOPIC => {
                let v: serde_json::Value =
                    serde_json::from_slice(data).map_err(|e| bad_json(e.to_string()))?;
                let poses = scene_from_message(&v).map_err(bad_json)?;
                self.out.scenes.push(poses);
            }
            _ => return Ok(true),
        }
        self.out.completeness.messages_read += 1;
        Ok(true)
    }

    /// Handles one top-level record at `offset` with `length` bytes in the file.
    fn record(&mut self, opcode: u8, data: &[u8], offset: u64, length: u64) -> Result<(), AuditError> {
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => {
                // Its length field framed it, so the next record can still be read; if the
                // length itself was damaged, reading stops at the next record instead.
                self.damaged(opcode, offset, length, e.to_string());
                return Ok(());
            }
        };
        match record {
            Record::Header(_) => self.saw_header = true,
            Record::Channel(c) => self.add_channel(c),
            Record::Message { header, data } => {
                // Counts its own bytes once decoded (possibly later, see `pending`).
                self.message(header, &data, Some((offset, length)))?;
                return Ok(());
            }
            Record::Metadata(m) if m.name == METADATA_NAME => self.out.metadata = m.metadata,
            Record::Statistics(s) => self.stats_message_count = Some(s.message_count),
            Record::DataEnd(_) => self.saw_data_end = true,
            Record::Footer(_) => self.saw_footer = true,
            Record::Chunk { header, data } => {
                // Read the whole chunk before accepting any of it: its CRC is only checked at
                // its end, and a chunk is the unit that is either intact or lost.
                let mut channels = Vec::new();
                let mut messages = Vec::new();
                let plain = match decompress_chunk(&header, &data) {
                    Ok(plain) => plain,
                    Err(error) => {
                        self.damaged(mcap::records::op::CHUNK, offset, length, error);
                        return Ok(());
                    }
                };
                // The stored form of the chunk: mcap's reader then checks its CRC and frames
                // its records without decompressing anything.
                let stored = mcap::records::ChunkHeader {
                    compression: String::new(),
                    compressed_size: plain.len() as u64,
                    ..header
                };
                let reader = match mcap::read::ChunkReader::new(stored, &plain) {
                    Ok(r) => r,
                    Err(e) => {
                        self.damaged(mcap::records::op::CHUNK, offset, length, e.to_string());
                        return Ok(());
                    }
                };
                for inner in reader {
                    match inner {
                        Ok(Record::Channel(c)) => channels.push(c),
                        Ok(Record::Message { header, data }) => messages.push((header, data)),
                        Ok(_) => {}
                        Err(e) => {
                            self.damaged(mcap::records::op::CHUNK, offset, length, e.to_string());
                            return Ok(());
                        }
                    }
                }
                for c in channels {
                    self.add_channel(c);
                }
                for (header, data) in messages {
                    self.message(header, &data, None)?;
                }
                self.out.completeness.chunks_read += 1;
            }
            _ => {}
        }
        self.out.completeness.bytes_read_ok += length;
        Ok(())
    }

    fn damaged(&mut self, opcode: u8, offset: u64, length: u64, error: String) {
        self.out.completeness.damaged.push(DamagedRecord { opcode, offset, length, error });
    }
}

/// Reads an audit log written by [`crate::AuditWriter`], tolerating a crash-cut or damaged file.
///
/// The file is read front to back with mcap's streaming reader (`sans_io::LinearReader`,
/// chunks emitted whole). Reading stops at the first record that cannot be read (a partial
/// last record after a crash, a garbled length); everything before it is returned. A chunk
/// whose CRC fails (or whose contents do not parse) is skipped as a whole and reading goes on
/// after it, since its length field still framed it; so is any other record whose body does not
/// parse. A data section CRC mismatch (damage outside the chunks) is noted and reading goes on
/// into the summary section, whose repeated channel records let the messages of a file whose
/// channel-holding first chunk was damaged still be decoded. [`Completeness`] says what was lost.
///
/// Errors: the file cannot be opened or read ([`AuditError::Io`]); not even the MCAP magic
/// and header record are intact ([`AuditError::NotMcap`]); no `/transitions` channel in the
/// readable part ([`AuditError::MissingChannel`]); a message in an intact chunk is not valid
/// JSON of its channel's type ([`AuditError::BadJson`]).
pub fn read_audit(path: impl AsRef<Path>) -> Result<AuditFile, AuditError> {
    let path = path.as_ref();
    let io_err = |source| AuditError::Io { path: path.to_path_buf(), source };
    let file = File::open(path).map_err(io_err)?;
    let bytes_total = file.metadata().map_err(io_err)?.len();
    let mut source = BufReader::with_capacity(256 * 1024, file);

    let limit = RECORD_LENGTH_LIMIT.min(bytes_total);
    let options = LinearReaderOptions::default()
        .with_emit_chunks(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(usize::try_from(limit).unwrap_or(usize::MAX));
    let mut reader = LinearReader::new_with_options(options.clone());
    // A data section CRC mismatch is noted, then reading resumes at the data end record (the
    // summary repeats the channels, which matters if the chunk holding them was damaged).
    let mut data_crc_note: Option<String> = None;

    let mut state = State {
        path,
        saw_header: false,
        saw_data_end: false,
        saw_footer: false,
        channels: HashMap::new(),
        stats_message_count: None,
        pending: Vec::new(),
        unknown_channel_messages: 0,
        out: AuditFile {
            path: path.to_path_buf(),
            transitions: Vec::new(),
            transition_log_times: Vec::new(),
            scenes: Vec::new(),
            metadata: BTreeMap::new(),
            completeness: Completeness { bytes_total, ..Completeness::default() },
        },
    };
    // File offset of the next top-level record; the start magic is checked before the first
    // record is yielded.
    let mut offset = mcap::MAGIC.len() as u64;
    let mut magic_counted = false;
    let mut stop: Option<String> = None;
    let mut end_magic_ok = false;

    loop {
        let Some(event) = reader.next_event() else {
            // The reader ends cleanly only after the end magic (it is not told to skip it).
            end_magic_ok = state.saw_footer;
            break;
        };
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = source.read(reader.insert(need)).map_err(io_err)?;
                reader.notify_read(n);
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                if !magic_counted {
                    magic_counted = true;
                    state.out.completeness.bytes_read_ok += mcap::MAGIC.len() as u64;
                }
                let length = 1 + 8 + data.len() as u64;
                if !state.saw_header && opcode != mcap::records::op::HEADER {
                    return Err(AuditError::NotMcap {
                        path: path.to_path_buf(),
                        detail: format!("first record has opcode {opcode:#04x}, not a header"),
                    });
                }
                state.record(opcode, data, offset, length)?;
                offset += length;
            }
            Err(e @ McapError::BadDataCrc { .. }) if data_crc_note.is_none() => {
                data_crc_note = Some(format!(
                    "{e}: some record outside the chunks (header, metadata, message indexes) or a \
                     skipped record is damaged"
                ));
                source.seek(SeekFrom::Start(offset)).map_err(io_err)?;
                reader = LinearReader::new_with_options(
                    options.clone().with_skip_start_magic(true).with_validate_data_section_crc(false),
                );
            }
            Err(e) => {
                if !state.saw_header {
                    return Err(AuditError::NotMcap {
                        path: path.to_path_buf(),
                        detail: if bytes_total == 0 { "empty file".to_string() } else { e.to_string() },
                    });
                }
                stop = Some(describe_stop(&e, offset, &state));
                break;
            }
        }
    }
    if end_magic_ok {
        state.out.completeness.bytes_read_ok += mcap::MAGIC.len() as u64;
    }

    let pending = std::mem::take(&mut state.pending);
    let late = pending.len();
    for (header, data, unprotected) in pending {
        if state.channels.contains_key(&header.channel_id) {
            state.message(header, &data, unprotected)?;
        } else {
            state.unknown_channel_messages += 1;
        }
    }
    let late = late as u64 - state.unknown_channel_messages;

    if !state.channels.values().any(|c| c.topic == TRANSITIONS_TOPIC) {
        return Err(AuditError::MissingChannel {
            path: path.to_path_buf(),
            channel: TRANSITIONS_TOPIC.to_string(),
        });
    }

    let c = &mut state.out.completeness;
    let mut notes = Vec::new();
    if let Some(why) = stop {
        notes.push(why);
    }
    if let Some(why) = data_crc_note {
        notes.push(why);
    }
    if !c.damaged.is_empty() {
        let bytes: u64 = c.damaged.iter().map(|k| k.length).sum();
        let chunks = c.damaged.iter().filter(|k| k.opcode == mcap::records::op::CHUNK).count();
        let list: Vec<String> = c
            .damaged
            .iter()
            .map(|k| {
                let what = if k.opcode == mcap::records::op::CHUNK {
                    "corrupt chunk".to_string()
                } else {
                    format!("record (opcode {:#04x})", k.opcode)
                };
                format!("{what} at byte {} ({} bytes): {}", k.offset, k.length, k.error)
            })
            .collect();
        notes.push(format!(
            "{} damaged record(s) skipped ({chunks} corrupt chunk(s), their messages lost), \
             {bytes} bytes: {}",
            c.damaged.len(),
            list.join("; ")
        ));
    }
    if let Some(expected) = state.stats_message_count {
        let read = c.messages_read + state.unknown_channel_messages;
        if expected != read && chunks_damaged(c) == 0 {
            notes.push(format!("the summary counts {expected} messages but {read} were read"));
        }
    }
    if late > 0 {
        notes.push(format!(
            "{late} message(s) came before their channel record (known only from the summary \
             section) and were appended after the others"
        ));
    }
    if state.unknown_channel_messages > 0 {
        notes.push(format!("{} message(s) on unknown channels ignored", state.unknown_channel_messages));
    }
    if end_magic_ok && c.bytes_read_ok + corrupt_bytes(c) != c.bytes_total {
        notes.push(format!(
            "{} unexpected bytes after the end magic",
            c.bytes_total - c.bytes_read_ok - corrupt_bytes(c)
        ));
    }
    c.complete = notes.is_empty() && end_magic_ok && state.saw_data_end;
    if !c.complete && notes.is_empty() {
        notes.push("the file has no summary section / footer".to_string());
    }
    c.lost_note = (!notes.is_empty()).then(|| notes.join("; "));
    Ok(state.out)
}

/// The records of a chunk, uncompressed: borrowed when stored as is, decompressed into a buffer
/// of exactly the declared size for zstd (and lz4, with the `lz4` feature). `Err` says why the
/// chunk is damaged: a size beyond [`CHUNK_UNCOMPRESSED_LIMIT`], a frame that does not decode
/// or decodes to another size, a compression this build does not read.
fn decompress_chunk<'d>(
    header: &mcap::records::ChunkHeader,
    data: &'d [u8],
) -> Result<std::borrow::Cow<'d, [u8]>, String> {
    use std::borrow::Cow;
    if header.uncompressed_size > CHUNK_UNCOMPRESSED_LIMIT {
        return Err(format!(
            "chunk claims {} bytes uncompressed, more than the {CHUNK_UNCOMPRESSED_LIMIT} a chunk may hold",
            header.uncompressed_size
        ));
    }
    let size = header.uncompressed_size as usize;
    let plain = match header.compression.as_str() {
        "" => return Ok(Cow::Borrowed(data)),
        "zstd" => {
            zstd::bulk::decompress(data, size).map_err(|e| format!("zstd chunk does not decode: {e}"))?
        }
        #[cfg(feature = "lz4")]
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            let decoder = lz4::Decoder::new(data).map_err(|e| format!("lz4 chunk does not decode: {e}"))?;
            std::io::Read::read_to_end(&mut std::io::Read::take(decoder, size as u64 + 1), &mut out)
                .map_err(|e| format!("lz4 chunk does not decode: {e}"))?;
            out
        }
        other => {
            return Err(format!("chunk compression '{other}' is not one this build reads (zstd, or none)"));
        }
    };
    if plain.len() != size {
        return Err(format!("chunk decompresses to {} bytes but its header says {size}", plain.len()));
    }
    Ok(Cow::Owned(plain))
}

fn corrupt_bytes(c: &Completeness) -> u64 {
    c.damaged.iter().map(|k| k.length).sum()
}

fn chunks_damaged(c: &Completeness) -> usize {
    c.damaged.iter().filter(|k| k.opcode == mcap::records::op::CHUNK).count()
}

fn describe_stop(e: &McapError, offset: u64, state: &State<'_>) -> String {
    let c = &state.out.completeness;
    let tail = c.bytes_total.saturating_sub(offset);
    match e {
        McapError::UnexpectedEof if !state.saw_data_end && tail == 0 => format!(
            "the file ends after the last complete record (byte {offset}) with no summary or \
             footer: the writer did not finish, so records it had not yet flushed are not in \
             the file"
        ),
        McapError::UnexpectedEof if !state.saw_data_end => format!(
            "the file ends inside the record at byte {offset} ({tail} bytes of a partial record, \
             e.g. a chunk cut by a crash); no summary or footer: the writer did not finish, so \
             records it had not yet flushed are not in the file"
        ),
        McapError::UnexpectedEof => format!(
            "the file ends inside its summary section at byte {offset} ({tail} bytes); all data \
             records were read"
        ),
        other => format!("reading stopped at byte {offset} ({tail} bytes not read): {other}"),
    }
}
