//! TensorBoard event files, for scalars: what `tensorboard --logdir`, `tbparse` and
//! `wandb sync` read.
//!
//! An event file is a sequence of TFRecords — `u64` length (little-endian), masked CRC32C of
//! those 8 bytes, the data, masked CRC32C of the data — each holding one serialized
//! `tensorflow.Event` protobuf. The first event carries `file_version: "brain.Event:2"`; the
//! others a `step`, a `wall_time` and a `Summary` of `simple_value` scalars (float32, as
//! TensorBoard's scalar dashboard and PyTorch's `SummaryWriter.add_scalar` store them).
//!
//! Why hand-written: the format needs five protobuf fields and one CRC. `prost` would bring a
//! code generator (or hand-written message structs anyway) and `crc32c` a crate for twenty
//! lines; both are here with known-answer tests instead, and the reader ([`read_events`])
//! checks every CRC, so a damaged file is an error naming the offset, never a wrong number.

mod crc;
mod proto;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use crc::{crc32c, masked_crc32c};
pub use proto::{Event, Scalar};

/// The `file_version` the first event of every file carries (TensorBoard reads it to know
/// the file's restart semantics).
pub const FILE_VERSION: &str = "brain.Event:2";

/// What reading or writing an event file can fail with; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum TfEventsError {
    /// An operating-system error on the file.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A record whose framing, CRC or protobuf content is wrong.
    #[error("{}: record at byte {offset}: {message}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Where the record starts.
        offset: u64,
        /// What is wrong.
        message: String,
    },
}

/// `data` framed as one TFRecord: length, masked CRC32C of the length, data, masked CRC32C of
/// the data.
pub fn frame_record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// The intact records at the start of an event file's bytes.
#[derive(Debug)]
pub struct Prefix {
    /// Each record's start offset and event, in file order.
    pub records: Vec<(u64, Event)>,
    /// Where the intact records end (the file's length when all of it is intact).
    pub end: u64,
    /// Why reading stopped before the end of the bytes: a record whose CRC or content is
    /// wrong (`None`: the bytes end there, or with a record cut short by a crash).
    pub damage: Option<TfEventsError>,
}

/// The records of `bytes` (the file `path`) up to the first one that is damaged or incomplete.
pub fn read_prefix(path: &Path, bytes: &[u8]) -> Prefix {
    let mut records = Vec::new();
    let mut at = 0usize;
    let corrupt = |offset: usize, message: String| TfEventsError::Corrupt {
        path: path.to_path_buf(),
        offset: offset as u64,
        message,
    };
    let mut damage = None;
    while bytes.len() - at >= 12 {
        let len_bytes: [u8; 8] = bytes[at..at + 8].try_into().expect("8 bytes");
        let len_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4 bytes"));
        if masked_crc32c(&len_bytes) != len_crc {
            damage = Some(corrupt(at, "the length's CRC32C does not match".into()));
            break;
        }
        let len = u64::from_le_bytes(len_bytes);
        let remaining = (bytes.len() - at - 12) as u64;
        if len.saturating_add(4) > remaining {
            break; // cut short
        }
        let len = len as usize;
        let data = &bytes[at + 12..at + 12 + len];
        let data_crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().expect("4 bytes"));
        if masked_crc32c(data) != data_crc {
            damage = Some(corrupt(at, "the data's CRC32C does not match".into()));
            break;
        }
        match Event::decode(data) {
            Ok(event) => records.push((at as u64, event)),
            Err(m) => {
                damage = Some(corrupt(at, m));
                break;
            }
        }
        at += 16 + len;
    }
    Prefix { records, end: at as u64, damage }
}

/// The records of `bytes` up to the first one that is incomplete (a write cut short: not an
/// error) — each with its start offset; a record whose CRC or content is wrong is an error.
pub fn read_records(path: &Path, bytes: &[u8]) -> Result<Vec<(u64, Event)>, TfEventsError> {
    let prefix = read_prefix(path, bytes);
    match prefix.damage {
        Some(e) => Err(e),
        None => Ok(prefix.records),
    }
}

/// Every event of the file at `path` ([`read_records`]), with the byte length of the intact
/// records (where a cut-short record starts).
pub fn read_events(path: &Path) -> Result<(Vec<Event>, u64), TfEventsError> {
    let bytes = std::fs::read(path).map_err(|source| TfEventsError::Io {
        action: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let prefix = read_prefix(path, &bytes);
    if let Some(e) = prefix.damage {
        return Err(e);
    }
    Ok((prefix.records.into_iter().map(|(_, e)| e).collect(), prefix.end))
}

/// An event file open for appending.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: std::fs::File,
}

impl EventWriter {
    /// Creates `path` (refusing one that exists) and writes the `file_version` event.
    pub fn create(path: &Path, wall_time: f64) -> Result<Self, TfEventsError> {
        let file =
            std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(|source| {
                TfEventsError::Io { action: "creating", path: path.to_path_buf(), source }
            })?;
        let mut w = Self { path: path.to_path_buf(), file };
        w.write(&Event { wall_time, step: 0, file_version: Some(FILE_VERSION.into()), scalars: Vec::new() })?;
        Ok(w)
    }

    /// Opens `path` to append after its first `len` bytes (what follows is cut off).
    pub fn append(path: &Path, len: u64) -> Result<Self, TfEventsError> {
        let io = |action| {
            let path = path.to_path_buf();
            move |source| TfEventsError::Io { action, path, source }
        };
        let file = std::fs::OpenOptions::new().write(true).open(path).map_err(io("opening"))?;
        file.set_len(len).map_err(io("truncating"))?;
        let mut file = file;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(io("seeking in"))?;
        Ok(Self { path: path.to_path_buf(), file })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one event.
    pub fn write(&mut self, event: &Event) -> Result<(), TfEventsError> {
        self.file.write_all(&frame_record(&event.encode())).map_err(|source| TfEventsError::Io {
            action: "writing",
            path: self.path.clone(),
            source,
        })
    }

    /// Flushes to the disk.
    pub fn sync(&mut self) -> Result<(), TfEventsError> {
        self.file.sync_all().map_err(|source| TfEventsError::Io {
            action: "syncing",
            path: self.path.clone(),
            source,
        })
    }
}

/// Seconds since the Unix epoch, as `Event.wall_time` holds them.
pub fn wall_time_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_framed_record_reads_back_and_a_flipped_byte_is_refused() {
        let event = Event {
            wall_time: 1.5,
            step: 1000,
            file_version: None,
            scalars: vec![Scalar { tag: "losses/td_loss".into(), value: 0.25 }],
        };
        let bytes = frame_record(&event.encode());
        let path = Path::new("mem");
        assert_eq!(read_records(path, &bytes).unwrap(), vec![(0, event.clone())]);
        // The length's CRC is the masked CRC32C of its 8 little-endian bytes.
        assert_eq!(bytes[8..12], masked_crc32c(&bytes[..8]).to_le_bytes());
        for i in 0..bytes.len() {
            let mut bad = bytes.clone();
            bad[i] ^= 0x10;
            assert!(
                read_records(path, &bad).map_or(true, |r| r.is_empty()),
                "a flipped byte at {i} went unnoticed"
            );
        }
        // A record cut short is where the file ends, not an error.
        assert!(read_records(path, &bytes[..bytes.len() - 1]).unwrap().is_empty());
    }

    #[test]
    fn the_file_version_event_has_tensorflows_bytes() {
        // tf.compat.v1.Event(wall_time=0.0, file_version="brain.Event:2").SerializeToString()
        // without wall_time (proto3 omits a zero double): field 3, length 13, the string.
        let e = Event { wall_time: 0.0, step: 0, file_version: Some(FILE_VERSION.into()), scalars: vec![] };
        assert_eq!(e.encode(), b"\x1a\x0dbrain.Event:2");
    }
}
