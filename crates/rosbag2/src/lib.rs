//! ROS 2 bags without ROS: what `ros2 bag info/play`, Foxglove, RViz (through Foxglove) and
//! the pure-Python `rosbags` library open.
//!
//! A bag is a directory holding `metadata.yaml` (what rosbag2 writes on close: version,
//! storage `mcap`, time span, topics with their types and counts, the files, and
//! `custom_data`, free key/values) and one MCAP file, `NAME_0.mcap`: header profile `ros2`,
//! one schema per message type (encoding `ros2msg`, the `.msg` definitions, [`msgs`]), one
//! channel per topic (message encoding `cdr`), messages as little-endian CDR ([`cdr`]), in
//! zstd-compressed chunks.
//!
//! Why hand-written: the five message types need a few dozen lines of CDR; a ROS client
//! library would need a ROS install.

pub mod cdr;
pub mod msgs;
mod yaml;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub use msgs::MsgType;

/// What writing a bag can fail with; each names the path.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The output directory exists already (a bag is never written over another one).
    #[error("{} exists; a bag is written into a new directory", dir.display())]
    Exists {
        /// The directory.
        dir: PathBuf,
    },
    /// An operating-system error.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer refused.
    #[error("writing {}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
}

/// A topic of the bag being written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic(usize);

#[derive(Debug)]
struct TopicState {
    name: String,
    msg_type: &'static str,
    channel: u16,
    count: u64,
}

/// `mcap::Writer` has no `Debug`.
struct McapWriter(mcap::Writer<BufWriter<File>>);

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("mcap::Writer")
    }
}

/// What a finished bag holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagSummary {
    /// The bag directory.
    pub dir: PathBuf,
    /// Messages per topic, by topic name.
    pub messages: BTreeMap<String, u64>,
    /// First and last message time, ns (both 0 for a bag without messages).
    pub span_ns: (u64, u64),
}

/// A bag being written.
#[derive(Debug)]
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: McapWriter,
    schemas: BTreeMap<&'static str, u16>,
    topics: Vec<TopicState>,
    span: Option<(u64, u64)>,
    custom_data: BTreeMap<String, String>,
}

/// The `offered_qos_profiles` of every topic: none recorded (`ros2 bag play` then publishes
/// with its defaults), as bags converted from other formats have it.
const QOS: &str = "";

impl BagWriter {
    /// Creates the bag directory `dir` (refused if it exists) and its MCAP file.
    pub fn create(dir: &Path) -> Result<Self, BagError> {
        if dir.exists() {
            return Err(BagError::Exists { dir: dir.to_path_buf() });
        }
        let io = |action, path: &Path| {
            let path = path.to_path_buf();
            move |source| BagError::Io { action, path, source }
        };
        std::fs::create_dir_all(dir).map_err(io("creating", dir))?;
        let stem = dir.file_name().map_or_else(|| "bag".to_string(), |n| n.to_string_lossy().into_owned());
        let file_name = format!("{stem}_0.mcap");
        let path = dir.join(&file_name);
        let file = File::create(&path).map_err(io("creating", &path))?;
        let w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
            // One thread: the bytes then depend only on the content.
            .compression_threads(0)
            .library(format!("pushbench-rosbag2/{}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| BagError::Mcap { path: path.clone(), source })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            file_name,
            mcap: McapWriter(w),
            schemas: BTreeMap::new(),
            topics: Vec::new(),
            span: None,
            custom_data: BTreeMap::new(),
        })
    }

    fn mcap_err(&self) -> impl FnOnce(mcap::McapError) -> BagError + use<> {
        let path = self.dir.join(&self.file_name);
        move |source| BagError::Mcap { path, source }
    }

    /// Adds topic `name` of type `msg_type` (its schema written once per type).
    pub fn add_topic(&mut self, name: &str, msg_type: MsgType) -> Result<Topic, BagError> {
        let schema = match self.schemas.get(msg_type.name) {
            Some(&id) => id,
            None => {
                let err = self.mcap_err();
                let id = self
                    .mcap
                    .0
                    .add_schema(msg_type.name, "ros2msg", msg_type.schema().as_bytes())
                    .map_err(err)?;
                self.schemas.insert(msg_type.name, id);
                id
            }
        };
        let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), QOS.to_string())]);
        let err = self.mcap_err();
        let channel = self.mcap.0.add_channel(schema, name, "cdr", &metadata).map_err(err)?;
        self.topics.push(TopicState { name: name.to_string(), msg_type: msg_type.name, channel, count: 0 });
        Ok(Topic(self.topics.len() - 1))
    }

    /// Writes one serialized message on `topic` at bag time `time_ns`.
    pub fn write(&mut self, topic: Topic, time_ns: u64, data: &[u8]) -> Result<(), BagError> {
        let err = self.mcap_err();
        let t = &mut self.topics[topic.0];
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            sequence: t.count as u32,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.mcap.0.write_to_known_channel(&header, data).map_err(err)?;
        t.count += 1;
        self.span = Some(self.span.map_or((time_ns, time_ns), |(a, b)| (a.min(time_ns), b.max(time_ns))));
        Ok(())
    }

    /// Sets `metadata.yaml`'s `custom_data[key]`.
    pub fn set_custom_data(&mut self, key: &str, value: &str) {
        self.custom_data.insert(key.to_string(), value.to_string());
    }

    /// Closes the MCAP file (summary, footer) and writes `metadata.yaml`.
    pub fn finish(mut self) -> Result<BagSummary, BagError> {
        let err = self.mcap_err();
        self.mcap.0.finish().map_err(err)?;
        let (start, end) = self.span.unwrap_or((0, 0));
        let yaml = yaml::metadata(&yaml::Metadata {
            file: &self.file_name,
            start_ns: start,
            duration_ns: end - start,
            topics: self.topics.iter().map(|t| (t.name.as_str(), t.msg_type, t.count, QOS)).collect(),
            custom_data: &self.custom_data,
        });
        let meta_path = self.dir.join("metadata.yaml");
        std::fs::write(&meta_path, yaml).map_err(|source| BagError::Io {
            action: "writing",
            path: meta_path.clone(),
            source,
        })?;
        Ok(BagSummary {
            dir: self.dir.clone(),
            messages: self.topics.iter().map(|t| (t.name.clone(), t.count)).collect(),
            span_ns: (start, end),
        })
    }
}
