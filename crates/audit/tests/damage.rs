//! Crash-cut and bit-flipped files: the reader returns what is intact, says what was lost,
//! and never panics.

mod common;

use std::path::{Path, PathBuf};

use audit::{AuditError, AuditWriter, TransitionRecord, episode_log_time, read_audit};
use common::*;

const FIXTURE_TRANSITIONS: u64 = 360;

struct Fixture {
    bytes: Vec<u8>,
    recs: Vec<TransitionRecord>,
    /// (start, end) of every top-level record, from the header to the footer.
    records: Vec<(u8, u64, u64)>,
    /// (start, end, transitions in it) of every chunk record, in file order.
    chunks: Vec<(u64, u64, usize)>,
    /// Scene frames in each chunk (same order).
    chunk_scenes: Vec<usize>,
}

impl Fixture {
    fn new(name: &str) -> Self {
        let path = temp_path(name);
        let mut w = AuditWriter::create(&path, &metadata()).unwrap();
        let mut recs = Vec::new();
        for i in 0..FIXTURE_TRANSITIONS {
            let r = if i % 5 == 4 { scripted_record(i) } else { valued_record(i) };
            let t = episode_log_time(i / 40, (i % 40) as u32);
            w.write_transition(&r, t).unwrap();
            w.write_scene(&scene(i), t).unwrap();
            recs.push(r);
        }
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();

        // Walk the top-level records by hand (opcode u8, length u64 LE, body).
        let mut records = Vec::new();
        let mut at = 8usize;
        loop {
            let op = bytes[at];
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            records.push((op, at as u64, (at + 9 + len) as u64));
            at += 9 + len;
            if op == mcap::records::op::FOOTER {
                break;
            }
        }
        assert_eq!(at + 8, bytes.len(), "footer then end magic");

        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut per_chunk: Vec<(u64, u64, usize, usize)> = summary
            .chunk_indexes
            .iter()
            .map(|idx| {
                let count = |topic: &str| {
                    summary
                        .stream_chunk(&bytes, idx)
                        .unwrap()
                        .filter(|m| m.as_ref().unwrap().channel.topic == topic)
                        .count()
                };
                (
                    idx.chunk_start_offset,
                    idx.chunk_start_offset + idx.chunk_length,
                    count("/transitions"),
                    count("/scene"),
                )
            })
            .collect();
        per_chunk.sort();
        let chunks: Vec<(u64, u64, usize)> = per_chunk.iter().map(|c| (c.0, c.1, c.2)).collect();
        let chunk_scenes: Vec<usize> = per_chunk.iter().map(|c| c.3).collect();
        assert!(chunks.len() >= 4, "fixture must span several chunks: {chunks:?}");
        assert_eq!(chunks[0].2, 0, "the first chunk holds schemas and channels only");
        assert_eq!(chunks.iter().map(|c| c.2).sum::<usize>(), recs.len());
        Self { bytes, recs, records, chunks, chunk_scenes }
    }

    fn write_variant(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let path = temp_path(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    /// Transitions in chunks that end at or before `cut`.
    fn expected_transitions(&self, cut: u64) -> usize {
        self.chunks.iter().filter(|c| c.1 <= cut).map(|c| c.2).sum()
    }

    /// Scene frames in chunks that end at or before `cut`.
    fn expected_scenes(&self, cut: u64) -> usize {
        self.chunks.iter().zip(&self.chunk_scenes).filter(|(c, _)| c.1 <= cut).map(|(_, n)| n).sum()
    }

    /// End of the last whole top-level record at or before `cut` (8 = just the magic).
    fn last_boundary(&self, cut: u64) -> u64 {
        self.records.iter().map(|r| r.2).filter(|&end| end <= cut).max().unwrap_or(8)
    }
}

/// Compares record lists without printing thousands of records on failure.
#[track_caller]
fn same(got: &[TransitionRecord], want: &[TransitionRecord], ctx: &str) {
    assert_eq!(got.len(), want.len(), "{ctx}: record count");
    if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
        panic!("{ctx}: record {i} differs:\n got {:?}\nwant {:?}", got[i], want[i]);
    }
}

fn read(path: &Path) -> Result<audit::AuditFile, AuditError> {
    read_audit(path)
}

#[test]
fn truncation_at_many_offsets() {
    let fx = Fixture::new("trunc-src");
    let len = fx.bytes.len() as u64;
    let header_end = fx.records[0].2;
    assert_eq!(fx.records[0].0, mcap::records::op::HEADER);
    // mcap writes the schemas and channels into a first, message-less chunk.
    let transitions_channel_end = fx.records[1].2;
    assert_eq!(fx.records[1].0, mcap::records::op::CHUNK);

    let mut cuts: Vec<u64> = vec![0, 1, 4, 7, 8, 9, 12, 16, 17, len - 1, len - 4, len - 8, len];
    for &(_, start, end) in &fx.records {
        for c in [start + 1, start + 5, start + 9, start + 10, (start + end) / 2, end - 1, end] {
            cuts.push(c);
        }
    }
    cuts.extend((0..len).step_by(4099));
    cuts.sort();
    cuts.dedup();

    let mut checked_ok = 0;
    for &cut in &cuts {
        let path = fx.write_variant("trunc", &fx.bytes[..cut as usize]);
        let result = read(&path);
        if cut < header_end {
            match result {
                Err(AuditError::NotMcap { .. }) => continue,
                other => panic!("cut {cut}: want NotMcap, got {other:?}"),
            }
        }
        if cut < transitions_channel_end {
            match result {
                Err(AuditError::MissingChannel { channel, .. }) => {
                    assert_eq!(channel, "/transitions");
                    continue;
                }
                other => panic!("cut {cut}: want MissingChannel, got {other:?}"),
            }
        }
        let file = result.unwrap_or_else(|e| panic!("cut {cut}: {e}"));
        let c = &file.completeness;
        let k = fx.expected_transitions(cut);
        same(&file.transitions, &fx.recs[..k], &format!("cut {cut}: {c}"));
        let ks = fx.expected_scenes(cut);
        let scenes: Vec<_> = (0..ks as u64).map(scene).collect();
        assert_eq!(file.scenes, scenes, "cut {cut}");
        assert_eq!(c.bytes_total, cut);
        assert_eq!(c.complete, cut == len, "cut {cut}: {c}");
        if cut == len {
            assert_eq!(c.bytes_read_ok, len);
            assert_eq!(c.lost_note, None);
        } else {
            let boundary = fx.last_boundary(cut);
            assert_eq!(c.bytes_read_ok, boundary, "cut {cut}: {c}");
            assert_eq!(c.bytes_lost(), cut - boundary, "cut {cut}");
            let note = c.lost_note.as_deref().expect("an incomplete file explains itself");
            assert!(!note.is_empty());
            assert!(c.damaged.is_empty());
            if cut >= fx.records[2].2 {
                assert_eq!(file.metadata, metadata(), "cut {cut}");
            }
        }
        checked_ok += 1;
    }
    assert!(checked_ok > 100, "only {checked_ok} cuts gave a readable file");
}

#[test]
fn flipped_byte_in_a_chunk_is_caught_by_its_crc() {
    let fx = Fixture::new("flip-src");
    // chunks[0] holds the schemas and channels; chunks[1] and chunks[2] hold messages.
    let (start, end, lost) = fx.chunks[2];
    let mut bytes = fx.bytes.clone();
    let mid = ((start + end) / 2) as usize;
    bytes[mid] ^= 0x01;
    let path = fx.write_variant("flip", &bytes);
    let file = read(&path).unwrap();
    let c = &file.completeness;
    assert!(!c.complete);
    assert_eq!(c.damaged.len(), 1, "{c}");
    assert_eq!(c.damaged[0].offset, start);
    assert_eq!(c.damaged[0].length, end - start);
    assert!(c.damaged[0].error.contains("CRC"), "{c}");
    let note = c.lost_note.as_deref().unwrap();
    assert!(note.contains("corrupt chunk"), "{note}");
    assert_eq!(c.damaged[0].opcode, mcap::records::op::CHUNK);
    // Only that chunk's records are missing; the chunks after it are still read.
    let before = fx.chunks[1].2;
    let mut want = fx.recs[..before].to_vec();
    want.extend_from_slice(&fx.recs[before + lost..]);
    same(&file.transitions, &want, "flip in chunk");
    assert!(c.bytes_lost() >= end - start);
}

#[test]
fn flipped_byte_outside_chunks_is_caught_by_the_data_crc() {
    let fx = Fixture::new("flip-index-src");
    // The first record after the first chunk is a message index: not covered by a chunk CRC.
    let (op, start, _) = *fx.records.iter().find(|r| r.1 == fx.chunks[1].1).unwrap();
    assert_eq!(op, mcap::records::op::MESSAGE_INDEX);
    // Byte 12 is in the index's array length (the body no longer parses: the record is
    // skipped); byte 30 is in an entry's log time (parses, only the data CRC notices).
    for (at, skipped) in [(12, 1), (30, 0)] {
        let mut bytes = fx.bytes.clone();
        bytes[start as usize + at] ^= 0x40;
        let path = fx.write_variant("flip-index", &bytes);
        let file = read(&path).unwrap();
        same(&file.transitions, &fx.recs, "the messages themselves are intact");
        let c = &file.completeness;
        assert!(!c.complete, "{c}");
        assert_eq!(c.damaged.len(), skipped, "{c}");
        assert!(c.lost_note.as_deref().unwrap().contains("Data section CRC"), "{c}");
    }
}

#[test]
fn bit_flips_anywhere_never_panic() {
    let fx = Fixture::new("flip-sweep-src");
    let len = fx.bytes.len();
    let mut positions: Vec<usize> = (0..400.min(len)).step_by(5).collect();
    positions.extend((0..len).step_by(4999));
    for &(_, start, _) in &fx.records {
        let s = start as usize;
        positions.extend((s..(s + 64).min(len)).step_by(3));
    }
    positions.extend((len.saturating_sub(120)..len).step_by(2));
    positions.sort();
    positions.dedup();
    let mut outcomes = [0usize; 3]; // complete, incomplete, error
    for (n, &pos) in positions.iter().enumerate() {
        let mut bytes = fx.bytes.clone();
        bytes[pos] ^= 1 << (n % 8);
        let path = fx.write_variant("flip-sweep", &bytes);
        match read(&path) {
            Ok(file) => {
                // Whatever was accepted is genuine and in order.
                let mut it = fx.recs.iter();
                for r in &file.transitions {
                    assert!(it.any(|x| x == r), "flip at {pos}: a record read back altered");
                }
                if file.completeness.complete {
                    same(&file.transitions, &fx.recs, &format!("flip at {pos}"));
                    outcomes[0] += 1;
                } else {
                    assert!(file.completeness.lost_note.is_some());
                    outcomes[1] += 1;
                }
            }
            Err(e) => {
                assert!(e.to_string().contains(path.to_str().unwrap()), "{e}");
                assert!(
                    matches!(e, AuditError::NotMcap { .. } | AuditError::MissingChannel { .. }),
                    "flip at {pos}: {e}"
                );
                outcomes[2] += 1;
            }
        }
    }
    eprintln!("bit flips (complete, incomplete, error): {outcomes:?} of {}", positions.len());
    // Almost every flip must be detected (the data/summary CRCs cover everything except
    // a few fields such as the CRC-disabled-by-zero cases).
    assert!(
        outcomes[0] * 20 < positions.len(),
        "too many undetected flips: {outcomes:?} of {}",
        positions.len()
    );
}

#[test]
fn not_an_mcap_file() {
    let path = temp_path("not-mcap");
    std::fs::write(&path, b"{\"this\": \"is json\"}\n").unwrap();
    match read_audit(&path) {
        Err(e @ AuditError::NotMcap { .. }) => {
            assert!(e.to_string().contains("not-mcap"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    let missing = temp_path("does-not-exist");
    assert!(matches!(read_audit(&missing), Err(AuditError::Io { .. })));
}

#[test]
fn damaged_channel_chunk_is_recovered_from_the_summary() {
    let fx = Fixture::new("flip-channels-src");
    let (start, end, n) = fx.chunks[0];
    assert_eq!(n, 0);
    let mut bytes = fx.bytes.clone();
    bytes[((start + end) / 2) as usize] ^= 0x08;
    let path = fx.write_variant("flip-channels", &bytes);
    let file = read(&path).unwrap();
    let c = &file.completeness;
    assert!(!c.complete);
    assert_eq!(c.damaged.len(), 1, "{c}");
    assert_eq!(c.damaged[0].offset, start);
    same(&file.transitions, &fx.recs, "all messages decoded with the summary's channels");
    assert!(c.lost_note.as_deref().unwrap().contains("before their channel record"), "{c}");

    // Without the summary (file cut before it) the channels are gone: a clear error.
    let data_end = fx.records.iter().find(|r| r.0 == mcap::records::op::DATA_END).unwrap().1;
    let path = fx.write_variant("flip-channels-cut", &bytes[..data_end as usize]);
    assert!(matches!(read(&path), Err(AuditError::MissingChannel { .. })));
}
