//! MCAP storage through the `mcap` crate's sans-io readers, fed from the file in bounded reads
//! (no memory map, no whole-file buffer): the topic list from the summary section (channels,
//! schemas, statistics) or, without a summary, one linear scan; messages in file order, one
//! chunk at a time (`zstd`, `lz4` or uncompressed chunks).

use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::McapError;
use mcap::records::Record;
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, MessageReadEvent, MessageReader,
    SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};

use super::mcap_framing::Framing;
use super::{
    BagError, BagErrorKind, BagMessage, Encoding, Location, MessageFilter, MsgType, Topic,
};

/// The MCAP magic.
pub(crate) const MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// The largest MCAP record (a message, a schema, a decompressed chunk record) read.
pub(crate) const MAX_RECORD_LEN: usize = 256 << 20;
/// The most bytes read from the file in one step: buffers grow as bytes arrive, whatever a
/// record declares.
const READ_STEP: usize = 1 << 20;

fn mcap_err(offset: u64, e: impl std::fmt::Display) -> BagError {
    BagError::new(Location::Byte(offset), BagErrorKind::Mcap(e.to_string()))
}

/// An error of a linear reader: a chunk CRC mismatch placed at its chunk (by the CRC the
/// framing saw in the chunk's header), anything else at the bytes read so far.
fn read_err(offset: u64, framing: &Framing, e: McapError) -> BagError {
    match e {
        McapError::BadChunkCrc { saved, calculated } => BagError::new(
            framing
                .chunk_with_crc(saved)
                .map_or(Location::File, Location::Byte),
            BagErrorKind::BadCrc {
                what: "MCAP chunk",
                stored: saved,
                computed: calculated,
            },
        ),
        e => mcap_err(offset, e),
    }
}

/// Why [`fill`] gave no bytes.
enum FillError {
    Io(std::io::Error),
    /// Damage the framing found: a record past its chunk, or a file cut inside a record.
    Damage(BagError),
}

/// Reads the next bytes of the file into `buf` (a linear reader's insert buffer) and follows
/// them with `framing`; returns how many to notify the reader of (0: the file ends where its
/// framing may end). Bytes from a record that runs past its chunk on are never handed on: the
/// reader reads the messages before it, and the next call gives the damage.
fn fill(f: &mut std::fs::File, framing: &mut Framing, buf: &mut [u8]) -> Result<usize, FillError> {
    if let Some(e) = framing.fault() {
        return Err(FillError::Damage(e.clone()));
    }
    let n = read_some(f, buf).map_err(FillError::Io)?;
    if n == 0 {
        return match framing.at_eof() {
            Some(e) => Err(FillError::Damage(e)),
            None => Ok(0),
        };
    }
    match framing.feed(&buf[..n]) {
        0 => Err(FillError::Damage(
            framing
                .fault()
                .cloned()
                .expect("bytes are held back only at a fault"),
        )),
        k => Ok(k),
    }
}

/// Runs one step of an `mcap` reader, turning a panic inside the crate into an error. mcap 0.26
/// overflows an unsigned subtraction on an uncompressed chunk whose inner record is longer than
/// the chunk (found by tests/bag_fuzz.rs): a panic with overflow checks, a wrapped count and a
/// wrong read without them. The linear readers are fed through [`Framing`], which stops such a
/// record before mcap sees it; this guard stays for what the framing does not follow. The reader
/// is not used after a panic.
fn guarded<T>(offset: u64, step: impl FnOnce() -> T) -> Result<T, BagError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(step)).map_err(|p| {
        let what = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        mcap_err(
            offset,
            format!("malformed data (the mcap reader failed: {what})"),
        )
    })
}

/// Reads up to `want` bytes into `buf`; returns the count (0 at EOF).
fn read_some(f: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match f.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            r => return r,
        }
    }
}

/// One channel's topic entry: name, type, encoding, definition.
struct ChannelInfo {
    topic: String,
    msg_type: String,
    encoding: String,
    definition: Option<String>,
}

/// The topics of MCAP files (merged by name, counts summed), and the damage that stopped a
/// scan of a file without a usable summary.
pub(crate) fn topics(files: &[PathBuf]) -> Result<(Vec<Topic>, Option<BagError>), BagError> {
    let mut by_name: BTreeMap<String, Topic> = BTreeMap::new();
    let mut damage = None;
    for path in files {
        let (channels, counts, dmg) = match summary(path) {
            Ok(Some(x)) => (x.0, x.1, None),
            Ok(None) | Err(_) => scan(path)?,
        };
        if damage.is_none() {
            damage = dmg;
        }
        for (id, ch) in channels {
            let Some(encoding) = Encoding::parse(&ch.encoding) else {
                tracing::warn!(
                    file = %path.display(),
                    topic = %ch.topic,
                    encoding = %ch.encoding,
                    "an MCAP channel that is neither ros1 nor cdr is left out"
                );
                continue;
            };
            let n = counts.get(&id).copied().unwrap_or(0);
            by_name
                .entry(ch.topic.clone())
                .and_modify(|t| t.message_count += n)
                .or_insert(Topic {
                    name: ch.topic,
                    msg_type: MsgType::new(ch.msg_type),
                    encoding,
                    message_count: n,
                    md5sum: None,
                    definition: ch.definition,
                });
        }
    }
    Ok((by_name.into_values().collect(), damage))
}

type Channels = BTreeMap<u16, ChannelInfo>;
type Counts = BTreeMap<u16, u64>;

/// Channels and message counts from the summary section; `None` when there is no summary or it
/// has no statistics.
fn summary(path: &Path) -> Result<Option<(Channels, Counts)>, BagError> {
    let mut f = std::fs::File::open(path).map_err(|e| BagError::file(path, e.into()))?;
    let len = f
        .metadata()
        .map_err(|e| BagError::file(path, e.into()))?
        .len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(MAX_RECORD_LEN),
    );
    let mut pos = 0u64;
    while let Some(event) = guarded(pos, || reader.next_event()).map_err(|e| e.in_file(path))? {
        match event.map_err(|e| mcap_err(pos, e).in_file(path))? {
            SummaryReadEvent::SeekRequest(to) => {
                pos = f.seek(to).map_err(|e| BagError::file(path, e.into()))?;
                reader.notify_seeked(pos);
            }
            SummaryReadEvent::ReadRequest(n) => {
                let n = read_some(&mut f, reader.insert(n.min(READ_STEP)))
                    .map_err(|e| BagError::file(path, e.into()))?;
                pos += n as u64;
                reader.notify_read(n);
            }
        }
    }
    let Some(summary) = reader.finish() else {
        return Ok(None);
    };
    let Some(stats) = summary.stats else {
        return Ok(None);
    };
    let channels = summary
        .channels
        .values()
        .map(|c| {
            let (msg_type, definition) = match &c.schema {
                Some(s) => (
                    s.name.clone(),
                    Some(String::from_utf8_lossy(&s.data).into_owned()),
                ),
                None => (String::new(), None),
            };
            (
                c.id,
                ChannelInfo {
                    topic: c.topic.clone(),
                    msg_type,
                    encoding: c.message_encoding.clone(),
                    definition,
                },
            )
        })
        .collect();
    Ok(Some((channels, stats.channel_message_counts)))
}

/// Channels and message counts by one linear scan, stopping at the first damage.
fn scan(path: &Path) -> Result<(Channels, Counts, Option<BagError>), BagError> {
    let mut f = std::fs::File::open(path).map_err(|e| BagError::file(path, e.into()))?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_LEN)
            .with_validate_chunk_crcs(true),
    );
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels = Channels::new();
    let mut counts = Counts::new();
    let mut pos = 0u64;
    let mut damage = None;
    let mut framing = Framing::new();
    loop {
        let event = match guarded(pos, || reader.next_event()) {
            Ok(Some(e)) => e,
            Ok(None) => break,
            Err(e) => {
                damage = Some(e.in_file(path));
                break;
            }
        };
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                damage = Some(read_err(pos, &framing, e).in_file(path));
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                match fill(&mut f, &mut framing, reader.insert(n.min(READ_STEP))) {
                    Ok(n) => {
                        pos += n as u64;
                        reader.notify_read(n);
                    }
                    Err(FillError::Io(e)) => return Err(BagError::file(path, e.into())),
                    Err(FillError::Damage(e)) => {
                        damage = Some(e.in_file(path));
                        break;
                    }
                }
            }
            LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data) {
                Ok(Record::Schema { header, data }) => {
                    schemas.insert(
                        header.id,
                        (header.name, String::from_utf8_lossy(&data).into_owned()),
                    );
                }
                Ok(Record::Channel(c)) => {
                    let (msg_type, definition) = schemas
                        .get(&c.schema_id)
                        .map(|(n, d)| (n.clone(), Some(d.clone())))
                        .unwrap_or_default();
                    channels.insert(
                        c.id,
                        ChannelInfo {
                            topic: c.topic,
                            msg_type,
                            encoding: c.message_encoding,
                            definition,
                        },
                    );
                }
                Ok(Record::Message { header, .. }) => {
                    if !channels.contains_key(&header.channel_id) {
                        damage = Some(
                            mcap_err(
                                pos,
                                format!("message of unknown channel {}", header.channel_id),
                            )
                            .in_file(path),
                        );
                        break;
                    }
                    *counts.entry(header.channel_id).or_default() += 1;
                }
                Ok(_) => {}
                Err(e) => {
                    damage = Some(mcap_err(pos, e).in_file(path));
                    break;
                }
            },
        }
    }
    Ok((channels, counts, damage))
}

/// The messages of one or more MCAP files, in file order.
pub(crate) struct McapMessages {
    files: Vec<PathBuf>,
    file_idx: usize,
    current: Option<(std::fs::File, MessageReader, Framing)>,
    pos: u64,
    filter: MessageFilter,
    /// topic name → (topic index, encoding)
    topics: HashMap<String, (usize, Encoding)>,
    names: Vec<Arc<str>>,
}

impl McapMessages {
    pub(crate) fn new(
        files: &[PathBuf],
        filter: &MessageFilter,
        topics: &[Topic],
        names: &[Arc<str>],
    ) -> Self {
        McapMessages {
            files: files.to_vec(),
            file_idx: 0,
            current: None,
            pos: 0,
            filter: filter.clone(),
            topics: topics
                .iter()
                .enumerate()
                .filter(|(_, t)| filter.wants_topic(&t.name))
                .map(|(i, t)| (t.name.clone(), (i, t.encoding)))
                .collect(),
            names: names.to_vec(),
        }
    }

    pub(crate) fn next_message(&mut self) -> Result<Option<BagMessage>, BagError> {
        loop {
            if self.current.is_none() {
                let Some(path) = self.files.get(self.file_idx) else {
                    return Ok(None);
                };
                let f = std::fs::File::open(path).map_err(|e| BagError::file(path, e.into()))?;
                // The CRC of a chunk is checked before any of its messages is handed out, so
                // a reader that stops inside a chunk (one camera interval) sees its damage too;
                // a chunk is held whole for it (at most MAX_RECORD_LEN).
                let reader = MessageReader::new_with_options(
                    LinearReaderOptions::default()
                        .with_record_length_limit(MAX_RECORD_LEN)
                        .with_prevalidate_chunk_crcs(true),
                );
                self.current = Some((f, reader, Framing::new()));
                self.pos = 0;
            }
            let path = &self.files[self.file_idx];
            let (f, reader, framing) = self.current.as_mut().expect("set above");
            let Some(event) =
                guarded(self.pos, || reader.next_event()).map_err(|e| e.in_file(path))?
            else {
                self.current = None;
                self.file_idx += 1;
                continue;
            };
            match event.map_err(|e| read_err(self.pos, framing, e).in_file(path))? {
                MessageReadEvent::ReadRequest(n) => {
                    let n =
                        fill(f, framing, reader.insert(n.min(READ_STEP))).map_err(|e| match e {
                            FillError::Io(e) => BagError::file(path, e.into()),
                            FillError::Damage(e) => e.in_file(path),
                        })?;
                    self.pos += n as u64;
                    reader.notify_read(n);
                }
                MessageReadEvent::Message(m) => {
                    let Some(&(topic_idx, encoding)) = self.topics.get(&m.channel.topic) else {
                        continue;
                    };
                    if Encoding::parse(&m.channel.message_encoding) != Some(encoding)
                        || !self.filter.contains_time(m.log_time)
                    {
                        continue;
                    }
                    return Ok(Some(BagMessage {
                        topic_idx,
                        topic: self.names[topic_idx].clone(),
                        log_time_ns: m.log_time,
                        data: m.data.into_owned(),
                    }));
                }
            }
        }
    }
}
