//! `metadata.yaml` as rosbag2 writes it (version 6: the per-file list of version 5 plus
//! `custom_data`), read by `ros2 bag info` and every bag reader.

use std::collections::BTreeMap;
use std::fmt::Write;

/// The metadata format version written.
pub const VERSION: u32 = 6;

/// What `metadata.yaml` says.
pub struct Metadata<'a> {
    /// The one storage file (relative to the bag).
    pub file: &'a str,
    pub start_ns: u64,
    pub duration_ns: u64,
    /// (name, type, message count, offered QoS profiles) per topic.
    pub topics: Vec<(&'a str, &'a str, u64, &'a str)>,
    pub custom_data: &'a BTreeMap<String, String>,
}

/// A YAML double-quoted scalar (JSON's escapes, which YAML's double-quoted style shares).
pub fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 || c == '\u{7f}' => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The file's text.
pub fn metadata(m: &Metadata<'_>) -> String {
    let total: u64 = m.topics.iter().map(|t| t.2).sum();
    let mut y = String::new();
    let _ = writeln!(y, "rosbag2_bagfile_information:");
    let _ = writeln!(y, "  version: {VERSION}");
    let _ = writeln!(y, "  storage_identifier: mcap");
    let _ = writeln!(y, "  duration:\n    nanoseconds: {}", m.duration_ns);
    let _ = writeln!(y, "  starting_time:\n    nanoseconds_since_epoch: {}", m.start_ns);
    let _ = writeln!(y, "  message_count: {total}");
    if m.topics.is_empty() {
        let _ = writeln!(y, "  topics_with_message_count: []");
    } else {
        let _ = writeln!(y, "  topics_with_message_count:");
    }
    for (name, ty, count, qos) in &m.topics {
        let _ = writeln!(y, "    - topic_metadata:");
        let _ = writeln!(y, "        name: {}", quote(name));
        let _ = writeln!(y, "        type: {}", quote(ty));
        let _ = writeln!(y, "        serialization_format: cdr");
        let _ = writeln!(y, "        offered_qos_profiles: {}", quote(qos));
        let _ = writeln!(y, "      message_count: {count}");
    }
    let _ = writeln!(y, "  compression_format: \"\"");
    let _ = writeln!(y, "  compression_mode: \"\"");
    let _ = writeln!(y, "  relative_file_paths:\n    - {}", quote(m.file));
    let _ = writeln!(y, "  files:");
    let _ = writeln!(y, "    - path: {}", quote(m.file));
    let _ = writeln!(y, "      starting_time:\n        nanoseconds_since_epoch: {}", m.start_ns);
    let _ = writeln!(y, "      duration:\n        nanoseconds: {}", m.duration_ns);
    let _ = writeln!(y, "      message_count: {total}");
    if m.custom_data.is_empty() {
        let _ = writeln!(y, "  custom_data: {{}}");
    } else {
        let _ = writeln!(y, "  custom_data:");
        for (k, v) in m.custom_data {
            let _ = writeln!(y, "    {}: {}", quote(k), quote(v));
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_escapes_what_yaml_must_not_see_raw() {
        assert_eq!(quote("a\"b\\c\nd\u{1}"), "\"a\\\"b\\\\c\\nd\\u0001\"");
    }
}
