//! ROS bags and the messages robots log in them (docs/ros-bags.md).
//!
//! One entry point, [`Bag::open`], opens any of:
//! - a ROS1 `.bag` v2.0 file ([`ros1`]; chunks uncompressed, `bz2` or `lz4`);
//! - a ROS2 rosbag2 directory with its `metadata.yaml` ([`ros2`]), storage `mcap` or `sqlite3`;
//! - a bare `.mcap` file or a bare `.db3` file (no `metadata.yaml`).
//!
//! [`Bag::topics`] lists the topics (message type, [`Encoding`], message count) and
//! [`Bag::messages`] streams the raw messages (topic, log time in ns, bytes) in file order, never
//! holding more than one chunk (ROS1, MCAP) or one page of rows (sqlite3) in memory. [`msg`]
//! decodes the message types robots log from either encoding, and [`frames`] turns an image
//! topic into RGB8 frames ([`image_frames`], [`probe_images`]).
//!
//! Errors name the file, where in it (byte offset, record, row) and what is wrong. A damaged bag
//! yields the messages before the damage and then the error.

// A `BagError` carries its file, location and kind by value (about 150 bytes); errors are the
// cold path, so the results are left unboxed.
#![allow(clippy::result_large_err)]

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub mod frames;
mod mcap_framing;
mod mcap_storage;
pub mod msg;
pub mod ros1;
pub mod ros2;
mod sqlite;

pub use frames::{ImageFrame, ImageFrames, ImageProbe, image_frames, probe_images};
pub use msg::{MsgError, MsgErrorKind, RosMessage};

/// The container a bag is stored in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Container {
    /// A ROS1 `.bag` v2.0 file.
    Ros1,
    /// MCAP (a rosbag2 directory with `storage_identifier: mcap`, or a bare `.mcap`).
    Mcap,
    /// rosbag2 sqlite3 storage (`.db3`).
    Sqlite3,
}

impl Container {
    /// The manifests' container code (`StreamRef::ImageSequence::container`): `rosbag1`,
    /// `mcap`, `sqlite3`.
    pub fn code(self) -> &'static str {
        match self {
            Container::Ros1 => "rosbag1",
            Container::Mcap => "mcap",
            Container::Sqlite3 => "sqlite3",
        }
    }

    /// The container of a manifests code (the inverse of [`Container::code`]).
    pub fn from_code(code: &str) -> Option<Container> {
        match code {
            "rosbag1" => Some(Container::Ros1),
            "mcap" => Some(Container::Mcap),
            "sqlite3" => Some(Container::Sqlite3),
            _ => None,
        }
    }
}

impl fmt::Display for Container {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// How a topic's messages are serialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Encoding {
    /// ROS1 serialisation: little-endian, packed, u32-length strings and arrays.
    Ros1,
    /// CDR (ROS2): a 4-byte encapsulation header, then aligned fields.
    Cdr,
}

impl Encoding {
    /// `ros1` or `cdr` (the MCAP `message_encoding` and rosbag2 `serialization_format` names).
    pub fn as_str(self) -> &'static str {
        match self {
            Encoding::Ros1 => "ros1",
            Encoding::Cdr => "cdr",
        }
    }

    /// Parses `ros1` or `cdr`.
    pub fn parse(s: &str) -> Option<Encoding> {
        match s {
            "ros1" => Some(Encoding::Ros1),
            "cdr" => Some(Encoding::Cdr),
            _ => None,
        }
    }
}

impl fmt::Display for Encoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A message type name as the bag stores it (`sensor_msgs/JointState` in ROS1,
/// `sensor_msgs/msg/JointState` in ROS2). Equality, ordering and hashing use the normalised
/// form ([`normalize_type`]), so the two spellings compare equal, also against a `&str`.
#[derive(Debug, Clone)]
pub struct MsgType(String);

/// The normalised form of a message type: `package/Name` (the ROS2 `/msg/` middle part
/// dropped): `sensor_msgs/msg/JointState` → `sensor_msgs/JointState`.
pub fn normalize_type(name: &str) -> String {
    let name = name.trim();
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

impl MsgType {
    /// Wraps a stored type name.
    pub fn new(name: impl Into<String>) -> Self {
        MsgType(name.into())
    }

    /// The name as stored.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The normalised name (`package/Name`).
    pub fn normalized(&self) -> String {
        normalize_type(&self.0)
    }
}

impl PartialEq for MsgType {
    fn eq(&self, other: &Self) -> bool {
        self.normalized() == other.normalized()
    }
}

impl Eq for MsgType {}

impl PartialEq<str> for MsgType {
    fn eq(&self, other: &str) -> bool {
        self.normalized() == normalize_type(other)
    }
}

impl PartialEq<&str> for MsgType {
    fn eq(&self, other: &&str) -> bool {
        self == *other
    }
}

impl Hash for MsgType {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.normalized().hash(state);
    }
}

impl PartialOrd for MsgType {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for MsgType {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.normalized().cmp(&other.normalized())
    }
}

impl fmt::Display for MsgType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// One topic of a bag (ROS1 connections of the same topic are merged).
#[derive(Debug, Clone, PartialEq)]
pub struct Topic {
    /// The topic name (`/joint_states`).
    pub name: String,
    /// The message type.
    pub msg_type: MsgType,
    /// How its messages are serialised.
    pub encoding: Encoding,
    /// Messages on the topic, as the container counts them (ROS1 chunk infos, MCAP statistics,
    /// sqlite3 rows; a scan where the container has no index). In a damaged bag without an
    /// index: the messages before the damage.
    pub message_count: u64,
    /// The ROS1 MD5 sum of the type, when the container records one.
    pub md5sum: Option<String>,
    /// The message definition text, when the container records one.
    pub definition: Option<String>,
}

/// One raw message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Index of its topic in [`Bag::topics`].
    pub topic_idx: usize,
    /// The topic name.
    pub topic: Arc<str>,
    /// Log (receive) time, nanoseconds since the epoch.
    pub log_time_ns: u64,
    /// The serialised message, in its topic's [`Encoding`].
    pub data: Vec<u8>,
}

/// Which messages [`Bag::messages`] yields: some topics (all when none are named) and a
/// half-open log-time range `[start_ns, end_ns)`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MessageFilter {
    topics: Option<BTreeSet<String>>,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
}

impl MessageFilter {
    /// Every message.
    pub fn all() -> Self {
        MessageFilter::default()
    }

    /// Adds a topic (the filter then yields only the named topics).
    pub fn topic(mut self, name: impl Into<String>) -> Self {
        self.topics
            .get_or_insert_with(BTreeSet::new)
            .insert(name.into());
        self
    }

    /// Adds topics.
    pub fn topics<I: IntoIterator<Item = S>, S: Into<String>>(mut self, names: I) -> Self {
        let set = self.topics.get_or_insert_with(BTreeSet::new);
        set.extend(names.into_iter().map(Into::into));
        self
    }

    /// Only log times in `[start_ns, end_ns)`.
    pub fn time_range(mut self, start_ns: u64, end_ns: u64) -> Self {
        self.start_ns = Some(start_ns);
        self.end_ns = Some(end_ns);
        self
    }

    /// Only log times at or after `start_ns`.
    pub fn starting_at(mut self, start_ns: u64) -> Self {
        self.start_ns = Some(start_ns);
        self
    }

    /// Only log times before `end_ns`.
    pub fn ending_before(mut self, end_ns: u64) -> Self {
        self.end_ns = Some(end_ns);
        self
    }

    /// Whether a log time is in the range.
    pub fn contains_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t < e)
    }

    /// Whether a time span `[start, end]` (inclusive) can hold a message in the range.
    pub fn overlaps(&self, start: u64, end: u64) -> bool {
        self.start_ns.is_none_or(|s| end >= s) && self.end_ns.is_none_or(|e| start < e)
    }

    /// Whether a topic passes.
    pub fn wants_topic(&self, name: &str) -> bool {
        self.topics.as_ref().is_none_or(|t| t.contains(name))
    }

    /// The named topics (`None`: all).
    pub fn topic_names(&self) -> Option<&BTreeSet<String>> {
        self.topics.as_ref()
    }

    /// The range's start.
    pub fn start_ns(&self) -> Option<u64> {
        self.start_ns
    }

    /// The range's end (exclusive).
    pub fn end_ns(&self) -> Option<u64> {
        self.end_ns
    }
}

/// Where in a bag an error is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// The whole file (or unknown).
    File,
    /// A byte offset (ROS1: the record; inside a chunk the chunk's offset plus the record's
    /// offset in the uncompressed data; MCAP: the bytes read when the reader failed).
    Byte(u64),
    /// A record of a container that numbers them (sqlite3: the `messages.id`).
    Row(i64),
    /// A message of a topic (its index among the topic's messages, in file order).
    Message {
        /// The topic.
        topic: String,
        /// The message's index on the topic.
        index: u64,
    },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File => Ok(()),
            Location::Byte(b) => write!(f, "at byte {b}: "),
            Location::Row(r) => write!(f, "message row {r}: "),
            Location::Message { topic, index } => write!(f, "topic {topic} message {index}: "),
        }
    }
}

/// A bag that cannot be read: which file, where, and what is wrong.
///
/// Displays as `<path>: <where>: <what>`, e.g.
/// `/data/run1.bag: at byte 4117: chunk compression 'zip' is not supported (...)`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{at}{kind}", path_prefix(.path.as_deref()))]
pub struct BagError {
    /// The file (the bag file, `metadata.yaml`, or one storage file of a rosbag2 directory);
    /// `None` for in-memory readers.
    pub path: Option<PathBuf>,
    /// Where in it.
    pub at: Location,
    /// What is wrong.
    pub kind: BagErrorKind,
}

fn path_prefix(path: Option<&Path>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

impl BagError {
    /// An error at a location, with no file yet.
    pub fn new(at: Location, kind: BagErrorKind) -> Self {
        BagError {
            path: None,
            at,
            kind,
        }
    }

    /// An error about a whole file.
    pub fn file(path: impl Into<PathBuf>, kind: BagErrorKind) -> Self {
        BagError {
            path: Some(path.into()),
            at: Location::File,
            kind,
        }
    }

    /// Sets the file (when not set yet).
    pub fn in_file(mut self, path: &Path) -> Self {
        if self.path.is_none() {
            self.path = Some(path.to_path_buf());
        }
        self
    }
}

/// What is wrong with a bag.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BagErrorKind {
    /// The file is not a bag of a known kind (its first bytes are shown).
    #[error(
        "not a ROS bag (the file starts with {0:?}; expected a ROS1 .bag, an .mcap, a .db3 or a rosbag2 directory)"
    )]
    NotABag(String),
    /// A format version this reader does not read.
    #[error("unsupported version: {0}")]
    UnsupportedVersion(String),
    /// A rosbag2 storage plugin this reader does not read.
    #[error("unknown storage '{0}' (only mcap and sqlite3 are read)")]
    UnknownStorage(String),
    /// The file ends inside a record.
    #[error("truncated: {what} needs {needed} bytes, {got} left")]
    Truncated {
        /// The part being read.
        what: &'static str,
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        got: u64,
    },
    /// A length beyond its bound.
    #[error("{what} declares {len} bytes, beyond the bound of {max}")]
    TooLong {
        /// The part.
        what: &'static str,
        /// The declared length.
        len: u64,
        /// The bound.
        max: u64,
    },
    /// A record header that does not parse.
    #[error("bad record header: {0}")]
    BadHeader(String),
    /// A required header field is missing or has the wrong size.
    #[error("op {op:#04x} record: field '{field}' is missing or malformed")]
    BadField {
        /// The record's op.
        op: u8,
        /// The field.
        field: &'static str,
    },
    /// An op code this version does not define (or one not allowed where it is).
    #[error("bad op code {op:#04x} {place}")]
    UnexpectedOp {
        /// The op.
        op: u8,
        /// Where (`at the top level`, `inside a chunk`).
        place: &'static str,
    },
    /// A chunk or file compression without a codec here.
    #[error(
        "compression '{0}' is not supported (ROS1 chunks: none, bz2, lz4; MCAP chunks: none, zstd, lz4; rosbag2: no file or message compression); decompress the bag first"
    )]
    UnsupportedCompression(String),
    /// Compressed data that does not decompress.
    #[error("bad {codec} compressed data: {message}")]
    BadCompression {
        /// The codec.
        codec: &'static str,
        /// The decoder's message.
        message: String,
    },
    /// The chunk's data length differs from its declared uncompressed size.
    #[error("chunk declares {declared} uncompressed bytes but holds {got}")]
    ChunkSize {
        /// The declared size.
        declared: u64,
        /// The data length (up to one byte past the declared size).
        got: u64,
    },
    /// A message names a connection no connection record declares.
    #[error("message of unknown connection {0}")]
    UnknownConnection(u32),
    /// The index disagrees with the messages read.
    #[error("index mismatch: {0}")]
    IndexMismatch(String),
    /// `metadata.yaml` does not parse or lacks a field.
    #[error("metadata.yaml: {0}")]
    Metadata(String),
    /// The MCAP reader failed.
    #[error("mcap: {0}")]
    Mcap(String),
    /// A record inside an MCAP chunk declares more bytes than the chunk has left (a corrupt
    /// length; caught before the `mcap` reader sees it, see `mcap_framing`).
    #[error(
        "a record inside the MCAP chunk at byte {chunk_at} declares {len} bytes (with its opcode and length), but the chunk has {left} left"
    )]
    RecordPastChunk {
        /// The chunk record's offset.
        chunk_at: u64,
        /// The record's declared length, with its 9-byte opcode and length.
        len: u64,
        /// The chunk's bytes left at the record.
        left: u64,
    },
    /// Data whose checksum does not match the one stored (an MCAP chunk CRC).
    #[error("{what} CRC mismatch: the file stores {stored:#010x}, the data gives {computed:#010x}")]
    BadCrc {
        /// What the CRC covers.
        what: &'static str,
        /// The CRC stored in the file.
        stored: u32,
        /// The CRC of the data read.
        computed: u32,
    },
    /// SQLite failed (not a database, corrupt pages, missing tables).
    #[error("sqlite3: {0}")]
    Sqlite(String),
    /// The bag has no such topic.
    #[error("no topic '{topic}' in the bag (topics: {available})")]
    NoSuchTopic {
        /// The topic asked for.
        topic: String,
        /// The bag's topics, comma-separated.
        available: String,
    },
    /// A message that does not decode.
    #[error("{0}")]
    Message(#[from] MsgError),
    /// An image message that does not give an RGB frame.
    #[error("image: {0}")]
    Image(String),
    /// I/O failed.
    #[error("i/o: {0}")]
    Io(String),
}

impl From<std::io::Error> for BagErrorKind {
    fn from(e: std::io::Error) -> Self {
        BagErrorKind::Io(e.to_string())
    }
}

/// An opened bag: its files, topics and (rosbag2) metadata. Opening reads the index (ROS1 index
/// section, MCAP summary, sqlite3 tables) or, where there is none, scans the messages once.
#[derive(Debug, Clone)]
pub struct Bag {
    path: PathBuf,
    container: Container,
    files: Vec<PathBuf>,
    topics: Vec<Topic>,
    metadata: Option<ros2::Metadata>,
    damage: Option<BagError>,
    ros1: Option<ros1::Ros1Index>,
}

impl Bag {
    /// Opens a ROS1 `.bag`, a rosbag2 directory (or its `metadata.yaml`), a bare `.mcap` or a
    /// bare `.db3`. The kind is told by the file's first bytes, not its name.
    pub fn open(path: impl AsRef<Path>) -> Result<Bag, BagError> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|e| BagError::file(path, e.into()))?;
        if meta.is_dir() {
            return Bag::open_dir(path);
        }
        if path.file_name().is_some_and(|n| n == "metadata.yaml") {
            let dir = path.parent().unwrap_or(Path::new("."));
            return Bag::open_dir(dir);
        }
        let head = read_head(path)?;
        if head.starts_with(b"#ROSBAG") {
            return Bag::open_ros1(path);
        }
        if head.starts_with(mcap_storage::MAGIC) {
            let (topics, damage) = mcap_storage::topics(&[path.to_path_buf()])?;
            return Ok(Bag {
                path: path.to_path_buf(),
                container: Container::Mcap,
                files: vec![path.to_path_buf()],
                topics,
                metadata: None,
                damage,
                ros1: None,
            });
        }
        if head.starts_with(sqlite::MAGIC) {
            let topics = sqlite::topics(&[path.to_path_buf()])?;
            return Ok(Bag {
                path: path.to_path_buf(),
                container: Container::Sqlite3,
                files: vec![path.to_path_buf()],
                topics,
                metadata: None,
                damage: None,
                ros1: None,
            });
        }
        Err(BagError::file(
            path,
            BagErrorKind::NotABag(String::from_utf8_lossy(&head).into_owned()),
        ))
    }

    fn open_ros1(path: &Path) -> Result<Bag, BagError> {
        let open = || {
            std::fs::File::open(path)
                .map(std::io::BufReader::new)
                .map_err(|e| BagError::file(path, e.into()))
        };
        let len = std::fs::metadata(path)
            .map_err(|e| BagError::file(path, e.into()))?
            .len();
        let mut r = open()?;
        let (index, damage) = match ros1::read_index(&mut r, len) {
            Ok(index) if index.is_complete() => (index, None),
            Ok(_) | Err(_) => {
                // No usable index: scan the chunks (stopping at the first damage).
                let mut reader = ros1::Ros1Reader::new(open()?).map_err(|e| e.in_file(path))?;
                let mut counts: BTreeMap<u32, u64> = BTreeMap::new();
                let mut damage = None;
                loop {
                    match reader.next_message() {
                        Ok(Some(m)) => *counts.entry(m.conn).or_default() += 1,
                        Ok(None) => break,
                        Err(e) => {
                            damage = Some(e.in_file(path));
                            break;
                        }
                    }
                }
                let index = ros1::Ros1Index {
                    header: reader.header(),
                    connections: reader.connections().clone(),
                    chunk_infos: Vec::new(),
                };
                let mut topics = ros1_topics(&index, &counts);
                topics.sort_by(|a, b| a.name.cmp(&b.name));
                return Ok(Bag {
                    path: path.to_path_buf(),
                    container: Container::Ros1,
                    files: vec![path.to_path_buf()],
                    topics,
                    metadata: None,
                    damage,
                    ros1: Some(index),
                });
            }
        };
        let topics = ros1_topics(&index, &index.message_counts());
        Ok(Bag {
            path: path.to_path_buf(),
            container: Container::Ros1,
            files: vec![path.to_path_buf()],
            topics,
            metadata: None,
            damage,
            ros1: Some(index),
        })
    }

    fn open_dir(dir: &Path) -> Result<Bag, BagError> {
        let yaml = dir.join("metadata.yaml");
        let (container, files, metadata) = if yaml.is_file() {
            let m = ros2::Metadata::read(&yaml)?;
            let container = match m.storage_identifier.as_str() {
                "mcap" => Container::Mcap,
                "sqlite3" => Container::Sqlite3,
                other => {
                    return Err(BagError::file(
                        &yaml,
                        BagErrorKind::UnknownStorage(other.to_string()),
                    ));
                }
            };
            let files: Vec<PathBuf> = m.relative_file_paths.iter().map(|f| dir.join(f)).collect();
            (container, files, Some(m))
        } else {
            // No metadata.yaml: the directory's .mcap or .db3 files, sorted by name.
            let entries = std::fs::read_dir(dir).map_err(|e| BagError::file(dir, e.into()))?;
            let mut mcaps = Vec::new();
            let mut db3s = Vec::new();
            for e in entries {
                let p = e.map_err(|e| BagError::file(dir, e.into()))?.path();
                match p.extension().and_then(|x| x.to_str()) {
                    Some("mcap") => mcaps.push(p),
                    Some("db3") => db3s.push(p),
                    _ => {}
                }
            }
            mcaps.sort();
            db3s.sort();
            match (mcaps.is_empty(), db3s.is_empty()) {
                (false, true) => (Container::Mcap, mcaps, None),
                (true, false) => (Container::Sqlite3, db3s, None),
                _ => {
                    return Err(BagError::file(
                        dir,
                        BagErrorKind::NotABag(
                            "a directory without metadata.yaml and without exactly one kind of storage file (.mcap or .db3)".into(),
                        ),
                    ));
                }
            }
        };
        if files.is_empty() {
            return Err(BagError::file(
                &yaml,
                BagErrorKind::Metadata("relative_file_paths is empty".into()),
            ));
        }
        for f in &files {
            if !f.is_file() {
                return Err(BagError::file(
                    f,
                    BagErrorKind::Io("the storage file listed in metadata.yaml is missing".into()),
                ));
            }
        }
        let (topics, damage) = match container {
            Container::Mcap => mcap_storage::topics(&files)?,
            Container::Sqlite3 => (sqlite::topics(&files)?, None),
            Container::Ros1 => unreachable!("a directory is never ROS1"),
        };
        Ok(Bag {
            path: dir.to_path_buf(),
            container,
            files,
            topics,
            metadata,
            damage,
            ros1: None,
        })
    }

    /// The path opened.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The container.
    pub fn container(&self) -> Container {
        self.container
    }

    /// The storage files, in reading order (one for a ROS1 bag or a bare file).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The topics, sorted by name.
    pub fn topics(&self) -> &[Topic] {
        &self.topics
    }

    /// The topic of that name.
    pub fn topic(&self, name: &str) -> Option<&Topic> {
        self.topic_index(name).map(|i| &self.topics[i])
    }

    /// The index of the topic of that name in [`Bag::topics`].
    pub fn topic_index(&self, name: &str) -> Option<usize> {
        self.topics
            .binary_search_by(|t| t.name.as_str().cmp(name))
            .ok()
    }

    /// The topic of that name, or a [`BagErrorKind::NoSuchTopic`] error listing the topics.
    pub fn require_topic(&self, name: &str) -> Result<&Topic, BagError> {
        self.topic(name).ok_or_else(|| {
            BagError::file(
                &self.path,
                BagErrorKind::NoSuchTopic {
                    topic: name.to_string(),
                    available: self
                        .topics
                        .iter()
                        .map(|t| t.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                },
            )
        })
    }

    /// The rosbag2 `metadata.yaml`, when the bag is a directory that has one.
    pub fn metadata(&self) -> Option<&ros2::Metadata> {
        self.metadata.as_ref()
    }

    /// The ROS1 bag header and index, for a ROS1 bag (without chunk infos when the bag had no
    /// usable index and was scanned).
    pub fn ros1_index(&self) -> Option<&ros1::Ros1Index> {
        self.ros1.as_ref()
    }

    /// The damage found while opening a bag without an index (the scan stopped there; the
    /// topic counts are those before it). [`Bag::messages`] yields the same error after the
    /// last good message.
    pub fn damage(&self) -> Option<&BagError> {
        self.damage.as_ref()
    }

    /// Streams the messages that pass `filter`, in file order (sqlite3: row order). Each item
    /// is a message or an error; after an error the iterator ends.
    pub fn messages(&self, filter: &MessageFilter) -> Result<Messages, BagError> {
        if let Some(names) = filter.topic_names() {
            for n in names {
                self.require_topic(n)?;
            }
        }
        let topics: Vec<Arc<str>> = self
            .topics
            .iter()
            .map(|t| Arc::from(t.name.as_str()))
            .collect();
        let inner = match self.container {
            Container::Ros1 => Inner::Ros1(Box::new(Ros1Messages::new(self, filter, &topics)?)),
            Container::Mcap => Inner::Mcap(Box::new(mcap_storage::McapMessages::new(
                &self.files,
                filter,
                &self.topics,
                &topics,
            ))),
            Container::Sqlite3 => Inner::Sqlite(Box::new(sqlite::SqliteMessages::new(
                &self.files,
                filter,
                &self.topics,
                &topics,
            ))),
        };
        Ok(Messages { inner, done: false })
    }

    /// Decodes a message of this bag (its topic's type and encoding) with [`msg::decode`].
    pub fn decode(&self, m: &BagMessage) -> Result<RosMessage, MsgError> {
        let t = &self.topics[m.topic_idx];
        msg::decode(t.msg_type.as_str(), t.encoding, &m.data)
    }
}

/// The first 16 bytes of a file.
fn read_head(path: &Path) -> Result<Vec<u8>, BagError> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| BagError::file(path, e.into()))?;
    let mut head = Vec::with_capacity(16);
    f.by_ref()
        .take(16)
        .read_to_end(&mut head)
        .map_err(|e| BagError::file(path, e.into()))?;
    Ok(head)
}

/// Topics of ROS1 connections (merged by topic name; the first connection's type), sorted.
fn ros1_topics(index: &ros1::Ros1Index, counts: &BTreeMap<u32, u64>) -> Vec<Topic> {
    let mut by_name: BTreeMap<&str, Topic> = BTreeMap::new();
    for c in index.connections.values() {
        let n = counts.get(&c.id).copied().unwrap_or(0);
        by_name
            .entry(c.topic.as_str())
            .and_modify(|t| t.message_count += n)
            .or_insert_with(|| Topic {
                name: c.topic.clone(),
                msg_type: MsgType::new(c.msg_type.clone()),
                encoding: Encoding::Ros1,
                message_count: n,
                md5sum: Some(c.md5sum.clone()),
                definition: Some(c.message_definition.clone()),
            });
    }
    by_name.into_values().collect()
}

/// The message stream of [`Bag::messages`].
pub struct Messages {
    inner: Inner,
    done: bool,
}

enum Inner {
    Ros1(Box<Ros1Messages>),
    Mcap(Box<mcap_storage::McapMessages>),
    Sqlite(Box<sqlite::SqliteMessages>),
}

impl Iterator for Messages {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let r = match &mut self.inner {
            Inner::Ros1(m) => m.next_message(),
            Inner::Mcap(m) => m.next_message(),
            Inner::Sqlite(m) => m.next_message(),
        };
        match r {
            Ok(Some(m)) => Some(Ok(m)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

struct Ros1Messages {
    path: PathBuf,
    reader: ros1::Ros1Reader<std::io::BufReader<std::fs::File>>,
    /// connection id → topic index, for wanted topics only
    wanted: BTreeMap<u32, usize>,
    topic_names: Vec<Arc<str>>,
    filter: MessageFilter,
}

impl Ros1Messages {
    fn new(bag: &Bag, filter: &MessageFilter, names: &[Arc<str>]) -> Result<Self, BagError> {
        let f = std::fs::File::open(&bag.path).map_err(|e| BagError::file(&bag.path, e.into()))?;
        let mut reader =
            ros1::Ros1Reader::new(std::io::BufReader::new(f)).map_err(|e| e.in_file(&bag.path))?;
        let mut wanted = BTreeMap::new();
        if let Some(index) = &bag.ros1 {
            for c in index.connections.values() {
                if let Some(i) = bag.topic_index(&c.topic)
                    && filter.wants_topic(&c.topic)
                {
                    wanted.insert(c.id, i);
                }
            }
            // Chunks without a wanted connection or outside the time range are not decompressed.
            let skip: BTreeSet<u64> = index
                .chunk_infos
                .iter()
                .filter(|ci| {
                    !ci.counts.keys().any(|c| wanted.contains_key(c))
                        || !filter.overlaps(ci.start_ns, ci.end_ns)
                })
                .map(|ci| ci.chunk_pos)
                .collect();
            reader = reader
                .with_connections(index.connections.clone())
                .skip_chunks(skip);
        }
        Ok(Ros1Messages {
            path: bag.path.clone(),
            reader,
            wanted,
            topic_names: names.to_vec(),
            filter: filter.clone(),
        })
    }

    fn next_message(&mut self) -> Result<Option<BagMessage>, BagError> {
        loop {
            let Some(m) = self
                .reader
                .next_message()
                .map_err(|e| e.in_file(&self.path))?
            else {
                return Ok(None);
            };
            let Some(&topic_idx) = self.wanted.get(&m.conn) else {
                continue;
            };
            if !self.filter.contains_time(m.time_ns) {
                continue;
            }
            return Ok(Some(BagMessage {
                topic_idx,
                topic: self.topic_names[topic_idx].clone(),
                log_time_ns: m.time_ns,
                data: m.data,
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_compare_in_either_spelling() {
        assert_eq!(
            MsgType::new("sensor_msgs/msg/JointState"),
            MsgType::new("sensor_msgs/JointState")
        );
        assert_eq!(
            MsgType::new("sensor_msgs/JointState"),
            "sensor_msgs/msg/JointState"
        );
        assert_ne!(
            MsgType::new("sensor_msgs/Image"),
            "sensor_msgs/msg/CompressedImage"
        );
        assert_eq!(
            normalize_type("tf2_msgs/msg/TFMessage"),
            "tf2_msgs/TFMessage"
        );
        assert_eq!(normalize_type("std_msgs/String"), "std_msgs/String");
        assert_eq!(
            Container::from_code(Container::Sqlite3.code()),
            Some(Container::Sqlite3)
        );
    }

    #[test]
    fn the_filter_keeps_a_half_open_range() {
        let f = MessageFilter::all().time_range(10, 20);
        assert!(f.contains_time(10) && f.contains_time(19));
        assert!(!f.contains_time(20) && !f.contains_time(9));
        assert!(f.overlaps(0, 10) && f.overlaps(19, 30) && !f.overlaps(20, 30));
        assert!(f.wants_topic("/any"));
        let f = f.topic("/a");
        assert!(f.wants_topic("/a") && !f.wants_topic("/b"));
    }

    /// A reader that stops after the first message of a damaged chunk (curate reading one
    /// camera interval) must see the damage too: the chunk's CRC is checked before any of its
    /// messages is handed out.
    #[test]
    fn a_chunk_crc_mismatch_comes_before_the_chunks_first_message() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/bad/rosbag/bags/bad/chunk_crc/chunk_crc.mcap");
        let bag = Bag::open(&path).unwrap();
        let first = bag
            .messages(&MessageFilter::all())
            .unwrap()
            .next()
            .expect("an item");
        let e = first.expect_err("the first message of the damaged chunk is not handed out");
        assert!(matches!(e.kind, BagErrorKind::BadCrc { .. }), "{e}");
    }
}
