//! Rewrites an audit log with each chunk compression and prints size and write time: the
//! measurement behind the choice of zstd (`ChunkCompression`). Each variant writes the same
//! messages in the same order as the evaluation did (per episode: its first scene frame, then
//! each transition and the frame after it), is read back and compared, and is timed as the
//! fastest of `REPEATS` writes (serialising, compressing, writing and syncing the file).
//!
//!     cargo run --release -p audit --features lz4 --example compression -- RUN/eval/audit.mcap

use std::collections::BTreeMap;
use std::time::Instant;

use audit::{AuditFile, AuditWriter, ChunkCompression, episode_log_time, read_audit};

const REPEATS: usize = 5;

fn rewrite(log: &AuditFile, out: &std::path::Path, c: ChunkCompression, meta: &BTreeMap<String, String>) {
    let mut w = AuditWriter::create_with(out, meta, c).unwrap();
    let mut transitions = log.transitions.iter();
    for s in &log.scenes {
        let t = episode_log_time(s.episode, s.step);
        if s.step > 0 {
            w.write_transition(transitions.next().expect("a transition before each later frame"), t).unwrap();
        }
        w.write_scene(s, t).unwrap();
    }
    assert!(transitions.next().is_none(), "every transition written");
    w.finish().unwrap();
}

#[cfg(not(feature = "lz4"))]
fn variants() -> Vec<ChunkCompression> {
    vec![ChunkCompression::None, ChunkCompression::Zstd]
}

#[cfg(feature = "lz4")]
fn variants() -> Vec<ChunkCompression> {
    vec![ChunkCompression::None, ChunkCompression::Zstd, ChunkCompression::Lz4]
}

fn main() {
    let path = std::env::args().nth(1).expect("usage: compression AUDIT.mcap");
    let log = read_audit(&path).unwrap();
    assert!(log.completeness.complete, "{}", log.completeness);
    let variants = variants();
    let dir = std::env::temp_dir().join(format!("audit-compression-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!(
        "{path}: {} transitions, {} scene frames, {} bytes as read",
        log.transitions.len(),
        log.scenes.len(),
        log.completeness.bytes_total
    );
    println!("| compression | bytes | ratio | write s (best of {REPEATS}) | read s |");
    println!("| --- | --- | --- | --- | --- |");
    let mut plain = 0u64;
    for c in variants {
        let out = dir.join(format!("{}.mcap", if c.name().is_empty() { "none" } else { c.name() }));
        let mut best = f64::INFINITY;
        for _ in 0..REPEATS {
            let t0 = Instant::now();
            rewrite(&log, &out, c, &log.metadata);
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let t0 = Instant::now();
        let back = read_audit(&out).unwrap();
        let read_s = t0.elapsed().as_secs_f64();
        assert!(back.completeness.complete, "{}", back.completeness);
        assert!(
            back.transitions == log.transitions && back.scenes == log.scenes,
            "{c:?} reads back the same"
        );
        let bytes = std::fs::metadata(&out).unwrap().len();
        if c == ChunkCompression::None {
            plain = bytes;
        }
        let name = if c.name().is_empty() { "none" } else { c.name() };
        println!("| {name} | {bytes} | {:.2} | {best:.3} | {read_s:.3} |", plain as f64 / bytes as f64);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
