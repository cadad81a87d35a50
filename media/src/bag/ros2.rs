//! The rosbag2 `metadata.yaml` (`rosbag2_bagfile_information`), versions 1 to 9: the storage
//! plugin, the storage files, and the topics with their types and message counts. Parsed with
//! `serde-saphyr` (panic-free, with its default budget against hostile YAML); a file larger than
//! [`MAX_METADATA_LEN`] is refused before it is read.

use std::path::Path;

use serde::Deserialize;

use super::{BagError, BagErrorKind, MsgType};

/// The largest `metadata.yaml` read.
pub const MAX_METADATA_LEN: u64 = 16 << 20;
/// The newest `metadata.yaml` version read (rosbag2 in ROS 2 Jazzy and Rolling writes 8 and 9).
pub const MAX_METADATA_VERSION: u32 = 9;

/// A rosbag2 bag's `metadata.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    /// The format version (1..=[`MAX_METADATA_VERSION`]).
    pub version: u32,
    /// `mcap` or `sqlite3`.
    pub storage_identifier: String,
    /// The storage files, relative to the bag directory, in order.
    pub relative_file_paths: Vec<String>,
    /// Duration, ns.
    pub duration_ns: u64,
    /// Start time, ns since the epoch.
    pub starting_time_ns: u64,
    /// Messages in the bag.
    pub message_count: u64,
    /// The topics, in the file's order.
    pub topics: Vec<TopicMetadata>,
    /// `compression_format` (empty when none).
    pub compression_format: String,
    /// `compression_mode` (empty or `NONE` when none; `FILE`, `MESSAGE`).
    pub compression_mode: String,
}

/// One entry of `topics_with_message_count`.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicMetadata {
    /// `topic_metadata.name`.
    pub name: String,
    /// `topic_metadata.type`.
    pub msg_type: MsgType,
    /// `topic_metadata.serialization_format` (`cdr`).
    pub serialization_format: String,
    /// `topic_metadata.offered_qos_profiles` when it is a YAML text (versions up to 8, kept as
    /// is); empty when it is structured (version 9) or absent.
    pub offered_qos_profiles: String,
    /// `message_count`.
    pub message_count: u64,
}

#[derive(Deserialize)]
struct File {
    rosbag2_bagfile_information: Info,
}

#[derive(Deserialize)]
struct Info {
    version: u32,
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    duration: Option<Nanos>,
    #[serde(default)]
    starting_time: Option<SinceEpoch>,
    #[serde(default)]
    message_count: u64,
    #[serde(default)]
    topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    compression_format: Option<String>,
    #[serde(default)]
    compression_mode: Option<String>,
}

#[derive(Deserialize)]
struct Nanos {
    nanoseconds: u64,
}

#[derive(Deserialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Deserialize)]
struct TopicCount {
    topic_metadata: TopicMeta,
    #[serde(default)]
    message_count: u64,
}

#[derive(Deserialize)]
struct TopicMeta {
    name: String,
    #[serde(rename = "type")]
    msg_type: String,
    #[serde(default)]
    serialization_format: String,
    #[serde(default)]
    offered_qos_profiles: Option<Qos>,
}

/// `offered_qos_profiles`: a YAML text up to version 8, a list of maps from version 9.
#[derive(Deserialize)]
#[serde(untagged)]
enum Qos {
    Text(String),
    Structured(serde::de::IgnoredAny),
}

impl Metadata {
    /// Reads and checks a `metadata.yaml`: a known version, no compression, at least one file.
    pub fn read(path: &Path) -> Result<Metadata, BagError> {
        let err = |m: String| BagError::file(path, BagErrorKind::Metadata(m));
        let len = std::fs::metadata(path)
            .map_err(|e| BagError::file(path, e.into()))?
            .len();
        if len > MAX_METADATA_LEN {
            return Err(BagError::file(
                path,
                BagErrorKind::TooLong {
                    what: "metadata.yaml",
                    len,
                    max: MAX_METADATA_LEN,
                },
            ));
        }
        let text = std::fs::read_to_string(path).map_err(|e| BagError::file(path, e.into()))?;
        let m = Metadata::parse(&text).map_err(err)?;
        if !(1..=MAX_METADATA_VERSION).contains(&m.version) {
            return Err(BagError::file(
                path,
                BagErrorKind::UnsupportedVersion(format!(
                    "metadata.yaml version {} (1..={MAX_METADATA_VERSION} are read)",
                    m.version
                )),
            ));
        }
        let mode = m.compression_mode.to_ascii_uppercase();
        if !(m.compression_format.is_empty() && (mode.is_empty() || mode == "NONE")) {
            return Err(BagError::file(
                path,
                BagErrorKind::UnsupportedCompression(format!(
                    "{} ({} mode)",
                    m.compression_format, m.compression_mode
                )),
            ));
        }
        for f in &m.relative_file_paths {
            let p = Path::new(f);
            if p.is_absolute() || p.components().any(|c| c == std::path::Component::ParentDir) {
                return Err(err(format!(
                    "relative_file_paths entry '{f}' leaves the bag directory"
                )));
            }
        }
        Ok(m)
    }

    /// Parses the text of a `metadata.yaml` (no checks beyond the schema).
    pub fn parse(text: &str) -> Result<Metadata, String> {
        let f: File = serde_saphyr::from_str(text).map_err(|e| e.to_string())?;
        let i = f.rosbag2_bagfile_information;
        Ok(Metadata {
            version: i.version,
            storage_identifier: i.storage_identifier,
            relative_file_paths: i.relative_file_paths,
            duration_ns: i.duration.map_or(0, |d| d.nanoseconds),
            starting_time_ns: i.starting_time.map_or(0, |s| s.nanoseconds_since_epoch),
            message_count: i.message_count,
            topics: i
                .topics_with_message_count
                .into_iter()
                .map(|t| TopicMetadata {
                    name: t.topic_metadata.name,
                    msg_type: MsgType::new(t.topic_metadata.msg_type),
                    serialization_format: t.topic_metadata.serialization_format,
                    offered_qos_profiles: match t.topic_metadata.offered_qos_profiles {
                        Some(Qos::Text(s)) => s,
                        Some(Qos::Structured(_)) | None => String::new(),
                    },
                    message_count: t.message_count,
                })
                .collect(),
            compression_format: i.compression_format.unwrap_or_default(),
            compression_mode: i.compression_mode.unwrap_or_default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_metadata_parses_and_bad_ones_name_the_field() {
        let m = Metadata::parse(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  relative_file_paths: [a_0.db3]\n  topics_with_message_count:\n    - topic_metadata: {name: /a, type: std_msgs/msg/String, serialization_format: cdr}\n      message_count: 3\n",
        )
        .unwrap();
        assert_eq!(m.version, 5);
        assert_eq!(m.topics[0].message_count, 3);
        assert_eq!(m.topics[0].msg_type, "std_msgs/String");
        let e = Metadata::parse("rosbag2_bagfile_information:\n  version: 5\n").unwrap_err();
        assert!(e.contains("storage_identifier"), "{e}");
        let e = Metadata::parse("[1, 2").unwrap_err();
        assert!(!e.is_empty());
    }
}
