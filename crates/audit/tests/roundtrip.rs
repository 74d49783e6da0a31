//! Writer → reader round trip, and the file as mcap's own reader sees it.

mod common;

use std::collections::BTreeSet;

use audit::{
    AuditWriter, CHUNK_SIZE, ChunkCompression, SCENE_SCHEMA_NAME, TRANSITIONS_SCHEMA_NAME, TransitionRecord,
    episode_log_time, read_audit,
};
use common::*;

/// Writes `n` transitions (valued, with every 5th scripted) and one scene frame per transition.
fn write_file(name: &str, n: u64) -> (std::path::PathBuf, Vec<TransitionRecord>) {
    write_file_with(name, n, ChunkCompression::default())
}

/// [`write_file`] with chunks compressed as `compression` says.
fn write_file_with(
    name: &str,
    n: u64,
    compression: ChunkCompression,
) -> (std::path::PathBuf, Vec<TransitionRecord>) {
    let path = temp_path(name);
    let mut w = AuditWriter::create_with(&path, &metadata(), compression).unwrap();
    let mut recs = Vec::new();
    for i in 0..n {
        let r = if i % 5 == 4 { scripted_record(i) } else { valued_record(i) };
        let t = episode_log_time(i / 40, (i % 40) as u32);
        w.write_transition(&r, t).unwrap();
        w.write_scene(&scene(i), t).unwrap();
        recs.push(r);
    }
    let stats = w.finish().unwrap();
    assert_eq!(stats.transitions, n);
    assert_eq!(stats.scenes, n);
    (path, recs)
}

#[test]
fn round_trip_is_exact() {
    let n = 700;
    let (path, recs) = write_file("roundtrip", n);
    let file = read_audit(&path).unwrap();
    assert!(file.completeness.complete, "{}", file.completeness);
    assert_eq!(file.completeness.lost_note, None);
    assert_eq!(file.completeness.bytes_lost(), 0);
    assert_eq!(file.completeness.messages_read, 2 * n);
    assert!(file.completeness.chunks_read >= 2, "want several chunks, got {}", file.completeness.chunks_read);
    // Exact equality, f64 bit for bit (PartialEq on f64).
    assert_eq!(file.transitions, recs);
    let scenes: Vec<_> = (0..n).map(scene).collect();
    assert_eq!(file.scenes, scenes);
    assert_eq!(file.metadata, metadata());
    let times: Vec<u64> = (0..n).map(|i| episode_log_time(i / 40, (i % 40) as u32)).collect();
    assert_eq!(file.transition_log_times, times);
    // Absent values are JSON null, not 0.
    let scripted = &file.transitions[4];
    assert_eq!(scripted.online_q, None);
    assert_eq!(scripted.td_error, None);
}

#[test]
fn non_finite_values_survive_the_file() {
    let path = temp_path("nonfinite");
    let mut r = valued_record(1);
    r.online_q = Some(f64::NAN);
    r.td_error = Some(f64::NEG_INFINITY);
    r.q_all = Some(vec![f64::INFINITY, 1.0]);
    let mut w = AuditWriter::create(&path, &metadata()).unwrap();
    w.write_transition(&r, 0).unwrap();
    w.finish().unwrap();
    let back = &read_audit(&path).unwrap().transitions[0];
    assert!(back.online_q.unwrap().is_nan(), "NaN must not become absent");
    assert_eq!(back.td_error, Some(f64::NEG_INFINITY));
    assert_eq!(back.q_all, Some(vec![f64::INFINITY, 1.0]));
}

#[test]
fn mcap_own_reader_sees_channels_schemas_and_messages() {
    let n = 400;
    let (path, recs) = write_file("mcap-own", n);
    let bytes = std::fs::read(&path).unwrap();

    let summary = mcap::Summary::read(&bytes).unwrap().expect("file has a summary");
    let mut topics = BTreeSet::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(ch.message_encoding, "json");
        assert_eq!(schema.encoding, "jsonschema");
        match ch.topic.as_str() {
            "/transitions" => assert_eq!(schema.name, TRANSITIONS_SCHEMA_NAME),
            "/scene" => assert_eq!(schema.name, SCENE_SCHEMA_NAME),
            other => panic!("unexpected channel {other}"),
        }
        topics.insert(ch.topic.clone());
        let _: serde_json::Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
    }
    assert_eq!(topics, BTreeSet::from(["/scene".to_string(), "/transitions".to_string()]));
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, 2 * n);
    assert!(stats.chunk_count >= 2);
    assert_eq!(stats.metadata_count, 1);
    assert_eq!(summary.metadata_indexes[0].name, "pushbench");
    let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(meta.metadata, metadata());
    // Every chunk is zstd-compressed under MCAP's standard name (what Foxglove and the official
    // readers decode), near the target size before compression, and smaller after.
    for idx in &summary.chunk_indexes {
        assert_eq!(idx.compression, "zstd");
        assert!(idx.uncompressed_size <= CHUNK_SIZE + 4096, "{}", idx.uncompressed_size);
        assert!(
            idx.compressed_size < idx.uncompressed_size,
            "{} -> {}",
            idx.uncompressed_size,
            idx.compressed_size
        );
    }

    // All messages stream out of mcap's MessageStream, in order, as the JSON written.
    let mut transitions = Vec::new();
    let mut scenes = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/transitions" => transitions.push(serde_json::from_slice::<TransitionRecord>(&m.data).unwrap()),
            "/scene" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                let tf = v["transforms"].as_array().unwrap();
                let children: Vec<&str> = tf.iter().map(|t| t["child_frame_id"].as_str().unwrap()).collect();
                assert_eq!(children, ["gripper", "object", "goal"]);
                assert!(tf.iter().all(|t| t["parent_frame_id"] == "world"));
                let ts = &tf[0]["timestamp"];
                assert_eq!(
                    ts["sec"].as_u64().unwrap() * 1_000_000_000 + ts["nsec"].as_u64().unwrap(),
                    m.log_time
                );
                scenes += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(transitions, recs);
    assert_eq!(scenes, n);
}

#[test]
fn transition_schema_lists_every_field() {
    let schema = audit::transition_json_schema();
    let props = schema["properties"].as_object().unwrap();
    let listed: Vec<&str> = props.keys().map(String::as_str).collect();
    // The schema's properties are exactly the serialized record's keys, in the same order.
    let rec = serde_json::to_value(valued_record(3)).unwrap();
    let keys: Vec<&str> = rec.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(listed, keys);
    assert_eq!(listed, TransitionRecord::FIELD_NAMES);
    let required: Vec<&str> =
        schema["required"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(required, keys);
    let term_keys: Vec<&str> =
        props["terms"]["properties"].as_object().unwrap().keys().map(String::as_str).collect();
    let rec_terms: Vec<&str> = rec["terms"].as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(term_keys, rec_terms);
    // Each property declares a JSON Schema type; nullable ones (Option fields) include null.
    for (name, p) in props {
        let ty = &p["type"];
        assert!(ty.is_string() || ty.is_array(), "{name} has no type");
    }
    let scripted = serde_json::to_value(scripted_record(3)).unwrap();
    for (name, v) in scripted.as_object().unwrap() {
        if v.is_null() {
            let ty = props[name.as_str()]["type"].as_array();
            assert!(
                ty.is_some_and(|a| a.iter().any(|t| t == "null")),
                "{name} can be null but its schema type does not allow null"
            );
        }
    }
}

#[test]
fn unfinished_writer_loses_only_the_chunk_in_progress() {
    // mem::forget skips Drop: nothing after the last flushed chunk reaches the file, as in a
    // crash (kill -9) of the writing process.
    let path = temp_path("crash");
    let mut w = AuditWriter::create(&path, &metadata()).unwrap();
    let mut recs = Vec::new();
    let mut i = 0;
    while std::fs::metadata(&path).unwrap().len() < 2 * CHUNK_SIZE {
        let r = valued_record(i);
        w.write_transition(&r, i).unwrap();
        recs.push(r);
        i += 1;
    }
    for _ in 0..5 {
        let r = valued_record(i);
        w.write_transition(&r, i).unwrap();
        recs.push(r);
        i += 1;
    }
    // While the writer is alive, another reader already sees the flushed chunks.
    let live = read_audit(&path).unwrap();
    std::mem::forget(w);
    let file = read_audit(&path).unwrap();
    assert_eq!(file.transitions, live.transitions);
    let c = &file.completeness;
    assert!(!c.complete);
    assert!(c.chunks_read >= 2, "{c}");
    assert_eq!(c.bytes_lost(), 0, "chunks are written whole: {c}");
    assert!(c.lost_note.as_deref().unwrap().contains("no summary"), "{c}");
    let k = file.transitions.len();
    assert!(k > 0 && k < recs.len());
    assert_eq!(file.transitions, recs[..k]);
    assert_eq!(file.metadata, metadata());
}

#[test]
fn dropping_an_unfinished_writer_finishes_the_file() {
    let path = temp_path("drop");
    {
        let mut w = AuditWriter::create(&path, &metadata()).unwrap();
        for i in 0..10 {
            w.write_transition(&valued_record(i), i).unwrap();
        }
    }
    let file = read_audit(&path).unwrap();
    assert!(file.completeness.complete, "{}", file.completeness);
    assert_eq!(file.transitions.len(), 10);
}

#[test]
fn empty_log_is_complete() {
    let path = temp_path("empty");
    AuditWriter::create(&path, &metadata()).unwrap().finish().unwrap();
    let file = read_audit(&path).unwrap();
    assert!(file.completeness.complete, "{}", file.completeness);
    assert!(file.transitions.is_empty());
    assert_eq!(file.metadata, metadata());
}

#[test]
fn episode_log_time_spaces_episodes() {
    assert_eq!(episode_log_time(0, 0), 0);
    assert_eq!(episode_log_time(0, 1), 40_000_000);
    assert_eq!(episode_log_time(2, 3), 10_000_000_000 + 120_000_000);
    assert_eq!(episode_log_time(u64::MAX, 1), u64::MAX);
}

#[test]
fn an_uncompressed_log_as_written_before_compression_still_reads() {
    let n = 500;
    let (path, recs) = write_file_with("uncompressed", n, ChunkCompression::None);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("file has a summary");
    assert!(summary.chunk_indexes.len() >= 2);
    for idx in &summary.chunk_indexes {
        assert_eq!(idx.compression, "", "stored as the logs before compression were");
        assert_eq!(idx.compressed_size, idx.uncompressed_size);
    }
    let file = read_audit(&path).unwrap();
    assert!(file.completeness.complete, "{}", file.completeness);
    assert_eq!(file.transitions, recs);
    assert_eq!(file.scenes, (0..n).map(scene).collect::<Vec<_>>());
    // The same content compressed: the same records, in fewer bytes.
    let (zpath, _) = write_file_with("compressed", n, ChunkCompression::Zstd);
    let z = read_audit(&zpath).unwrap();
    assert!(z.completeness.complete, "{}", z.completeness);
    assert_eq!((z.transitions, z.scenes), (file.transitions, file.scenes));
    let (plain, packed) = (bytes.len() as u64, std::fs::metadata(&zpath).unwrap().len());
    assert!(packed * 2 < plain, "zstd chunks: {packed} bytes against {plain} stored");
}

#[test]
fn the_same_records_give_the_same_compressed_bytes() {
    // One compression thread: the bytes depend on the content alone (the evaluation's audit
    // log is the same for any thread count).
    let (a, _) = write_file("same-a", 300);
    let (b, _) = write_file("same-b", 300);
    assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
}

/// The optional fields: a log declaring them lists each as an optional property (its records
/// then hold exactly the schema's properties), a log declaring none keeps the schema of logs
/// written before they existed, and a writer refuses a record holding an undeclared one.
#[test]
fn optional_fields_are_declared_by_the_schema_that_holds_them() {
    let all = audit::OptionalFields { prioritized: true, value_spread: true, pixels: true };
    let schema = audit::transition_json_schema_with(all);
    let props: Vec<&str> = schema["properties"].as_object().unwrap().keys().map(String::as_str).collect();
    let mut rec = valued_record(3);
    rec.priority = Some(0.25);
    rec.importance_weight = Some(0.5);
    rec.value_std = Some(0.125);
    rec.pixels_hash = Some(format!("{:016x}", 0x0123_4567_89ab_cdefu64));
    rec.next_pixels_hash = Some(format!("{:016x}", 0xfedc_ba98_7654_3210u64));
    assert_eq!(rec.optional_fields(), all);
    let value = serde_json::to_value(&rec).unwrap();
    let keys: Vec<&str> = value.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(props, keys);
    let required = schema["required"].as_array().unwrap();
    assert_eq!(required.len(), TransitionRecord::FIELD_NAMES.len(), "optional fields are not required");
    assert_eq!(
        audit::transition_json_schema_with(audit::OptionalFields::NONE),
        audit::transition_json_schema()
    );

    // Declared: written and read back; undeclared: refused, naming the field.
    let path = temp_path("optional");
    let mut w = AuditWriter::create_declaring(&path, &metadata(), all).unwrap();
    w.write_transition(&rec, 0).unwrap();
    w.finish().unwrap();
    assert_eq!(read_audit(&path).unwrap().transitions, vec![rec.clone()]);
    let path = temp_path("undeclared");
    let only_per = audit::OptionalFields { prioritized: true, value_spread: false, pixels: false };
    let mut w = AuditWriter::create_declaring(&path, &metadata(), only_per).unwrap();
    let err = w.write_transition(&rec, 0).unwrap_err();
    assert!(
        matches!(&err, audit::AuditError::UndeclaredField { field, .. } if field == "value_std"),
        "{err}"
    );
    let mut plain = AuditWriter::create(temp_path("undeclared-plain"), &metadata()).unwrap();
    let err = plain.write_transition(&rec, 0).unwrap_err();
    assert!(err.to_string().contains("priority"), "{err}");
}
