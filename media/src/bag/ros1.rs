//! ROS1 bag v2.0 reading (FORMATS.md §7), without the ROS libraries: the record framing,
//! connection records, uncompressed chunks, message data and chunk infos. This is the container
//! layer only; the topic mapping that turns a bag into an episode (a `Source`) is not built yet.
//!
//! ```text
//! "#ROSBAG V2.0\n"
//! record := u32 header_len | header | u32 data_len | data
//! header := { u32 field_len | name '=' value }*
//! op 0x03 bag header (index_pos, conn_count, chunk_count), data padding
//! op 0x05 chunk (compression, size), data = records (0x07 connection, 0x02 message data)
//! op 0x04 index data (ver, conn, count), data = count × (time, offset)
//! op 0x07 connection (conn, topic), data = connection header (topic, type, md5sum,
//!                                           message_definition, callerid, latching)
//! op 0x02 message data (conn, time), data = the serialised message
//! op 0x06 chunk info (ver, chunk_pos, start_time, end_time, count), data = count × (conn, msgs)
//! ```
//!
//! Times are `u32 sec | u32 nsec`, read as nanoseconds. Every length is bounded before anything
//! is allocated for it ([`MAX_HEADER_LEN`], [`MAX_DATA_LEN`]) and buffers grow only as bytes
//! arrive, so a corrupt or hostile length costs at most the bytes the file holds. Chunks
//! compressed with bz2 or lz4 are [`BagErrorKind::UnsupportedCompression`] (no codec yet). The
//! chunk infos are checked against the messages found ([`Bag::check_index`]).

use std::collections::BTreeMap;
use std::io::Read;

/// The first 13 bytes of a v2.0 bag.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
/// The largest record header read.
pub const MAX_HEADER_LEN: u32 = 1 << 20;
/// The largest record data read (a chunk, a message).
pub const MAX_DATA_LEN: u32 = 1 << 30;

/// A bag that cannot be read: where, and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("at byte {offset}: {kind}")]
pub struct BagError {
    /// Byte offset of the record at fault (inside a chunk: the chunk's offset plus the record's
    /// offset in the uncompressed data).
    pub offset: u64,
    /// What is wrong.
    pub kind: BagErrorKind,
}

/// What is wrong with a bag.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BagErrorKind {
    /// The file does not start with `#ROSBAG V2.0`.
    #[error("not a ROS1 v2.0 bag (the file starts with {0:?})")]
    NotABag(String),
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
    #[error("unexpected op {op:#04x} {place}")]
    UnexpectedOp {
        /// The op.
        op: u8,
        /// Where (`at the top level`, `inside a chunk`).
        place: &'static str,
    },
    /// A chunk compression without a codec here.
    #[error(
        "chunk compression '{0}' is not supported (only 'none'); decompress the bag with `rosbag decompress`"
    )]
    UnsupportedCompression(String),
    /// The chunk's data length differs from its declared uncompressed size.
    #[error("chunk declares {declared} uncompressed bytes but holds {got}")]
    ChunkSize {
        /// The declared size.
        declared: u64,
        /// The data length.
        got: u64,
    },
    /// A message names a connection no connection record declares.
    #[error("message of unknown connection {0}")]
    UnknownConnection(u32),
    /// The chunk infos disagree with the messages read.
    #[error("index mismatch: {0}")]
    IndexMismatch(String),
    /// I/O failed.
    #[error("i/o: {0}")]
    Io(String),
}

/// A connection (a topic with its type) of the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    /// The connection id.
    pub id: u32,
    /// The topic.
    pub topic: String,
    /// The ROS1 message type (`sensor_msgs/JointState`).
    pub msg_type: String,
    /// The type's MD5 sum.
    pub md5sum: String,
    /// The full message definition text.
    pub message_definition: String,
    /// The publishing node, when recorded.
    pub callerid: Option<String>,
    /// Whether the topic was latched.
    pub latching: bool,
}

/// One message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Its connection id.
    pub conn: u32,
    /// Receive time, nanoseconds since the epoch.
    pub time_ns: u64,
    /// The serialised message (ROS1 serialisation).
    pub data: Vec<u8>,
}

/// One chunk info record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkInfo {
    /// Byte offset of the chunk record.
    pub chunk_pos: u64,
    /// Earliest message time in the chunk, ns.
    pub start_ns: u64,
    /// Latest message time in the chunk, ns.
    pub end_ns: u64,
    /// Messages per connection id.
    pub counts: BTreeMap<u32, u32>,
}

/// A whole bag read into memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Bag {
    /// Connections by id.
    pub connections: BTreeMap<u32, Connection>,
    /// Messages in file order.
    pub messages: Vec<Message>,
    /// The chunk infos.
    pub chunk_infos: Vec<ChunkInfo>,
    /// The bag header's `chunk_count`.
    pub chunk_count: u32,
    /// The bag header's `conn_count`.
    pub conn_count: u32,
    /// Chunk records read.
    pub n_chunks: u32,
}

impl Bag {
    /// Messages per topic.
    pub fn message_counts(&self) -> BTreeMap<&str, u64> {
        let mut out: BTreeMap<&str, u64> = BTreeMap::new();
        for c in self.connections.values() {
            out.entry(c.topic.as_str()).or_default();
        }
        for m in &self.messages {
            if let Some(c) = self.connections.get(&m.conn) {
                *out.entry(c.topic.as_str()).or_default() += 1;
            }
        }
        out
    }

    /// The messages of `topic`, in file order.
    pub fn topic_messages<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| {
            self.connections
                .get(&m.conn)
                .is_some_and(|c| c.topic == topic)
        })
    }

    /// Checks the bag header's counts and the chunk infos against what was read: as many
    /// chunks and connections as declared, and per connection as many messages as the chunk
    /// infos say.
    pub fn check_index(&self) -> Result<(), BagErrorKind> {
        if self.n_chunks != self.chunk_count {
            return Err(BagErrorKind::IndexMismatch(format!(
                "the bag header declares {} chunks, {} read",
                self.chunk_count, self.n_chunks
            )));
        }
        if self.connections.len() as u64 != u64::from(self.conn_count) {
            return Err(BagErrorKind::IndexMismatch(format!(
                "the bag header declares {} connections, {} read",
                self.conn_count,
                self.connections.len()
            )));
        }
        let mut indexed: BTreeMap<u32, u64> = BTreeMap::new();
        for ci in &self.chunk_infos {
            for (&c, &n) in &ci.counts {
                *indexed.entry(c).or_default() += u64::from(n);
            }
        }
        let mut read: BTreeMap<u32, u64> = BTreeMap::new();
        for m in &self.messages {
            *read.entry(m.conn).or_default() += 1;
        }
        if indexed != read {
            return Err(BagErrorKind::IndexMismatch(format!(
                "the chunk infos count {indexed:?} messages per connection, the chunks hold {read:?}"
            )));
        }
        Ok(())
    }
}

type Fields = BTreeMap<String, Vec<u8>>;

/// Parses a record header (or a connection header): `u32 len | name=value` fields.
fn parse_fields(mut b: &[u8]) -> Result<Fields, String> {
    let mut out = Fields::new();
    while !b.is_empty() {
        let Some((len, rest)) = b.split_first_chunk::<4>() else {
            return Err(format!("{} stray bytes after the last field", b.len()));
        };
        let len = u32::from_le_bytes(*len) as usize;
        let Some(field) = rest.get(..len) else {
            return Err(format!(
                "a field declares {len} bytes, {} left in the header",
                rest.len()
            ));
        };
        let Some(eq) = field.iter().position(|&c| c == b'=') else {
            return Err("a field has no '='".into());
        };
        let name = std::str::from_utf8(&field[..eq])
            .map_err(|_| "a field name is not UTF-8".to_string())?;
        out.insert(name.to_string(), field[eq + 1..].to_vec());
        b = &rest[len..];
    }
    Ok(out)
}

fn field_u32(f: &Fields, op: u8, name: &'static str) -> Result<u32, BagErrorKind> {
    f.get(name)
        .and_then(|v| <[u8; 4]>::try_from(v.as_slice()).ok())
        .map(u32::from_le_bytes)
        .ok_or(BagErrorKind::BadField { op, field: name })
}

fn field_u64(f: &Fields, op: u8, name: &'static str) -> Result<u64, BagErrorKind> {
    f.get(name)
        .and_then(|v| <[u8; 8]>::try_from(v.as_slice()).ok())
        .map(u64::from_le_bytes)
        .ok_or(BagErrorKind::BadField { op, field: name })
}

/// A ROS time (`u32 sec | u32 nsec`) as nanoseconds.
fn field_time(f: &Fields, op: u8, name: &'static str) -> Result<u64, BagErrorKind> {
    let t = field_u64(f, op, name)?;
    let (sec, nsec) = (t & 0xffff_ffff, t >> 32);
    Ok(sec * 1_000_000_000 + nsec)
}

fn field_str(f: &Fields, op: u8, name: &'static str) -> Result<String, BagErrorKind> {
    f.get(name)
        .and_then(|v| String::from_utf8(v.clone()).ok())
        .ok_or(BagErrorKind::BadField { op, field: name })
}

/// Reads until `buf` is full or EOF; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> Result<usize, BagErrorKind> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(BagErrorKind::Io(e.to_string())),
        }
    }
    Ok(got)
}

/// Reads `len` bytes (bounded already), growing the buffer as data arrives.
fn read_exact_bounded(
    r: &mut impl Read,
    len: u32,
    what: &'static str,
) -> Result<Vec<u8>, BagErrorKind> {
    let mut buf = Vec::with_capacity((len as usize).min(16 << 20));
    r.take(u64::from(len))
        .read_to_end(&mut buf)
        .map_err(|e| BagErrorKind::Io(e.to_string()))?;
    if buf.len() < len as usize {
        return Err(BagErrorKind::Truncated {
            what,
            needed: u64::from(len),
            got: buf.len() as u64,
        });
    }
    Ok(buf)
}

/// One framed record: its header fields, op, data and framed size; `None` at a clean end.
type Record = (Fields, u8, Vec<u8>, u64);

/// Reads one framed record.
fn read_record(r: &mut impl Read) -> Result<Option<Record>, BagErrorKind> {
    let mut len = [0u8; 4];
    let got = read_full(r, &mut len)?;
    if got == 0 {
        return Ok(None);
    }
    if got < 4 {
        return Err(BagErrorKind::Truncated {
            what: "the header length",
            needed: 4,
            got: got as u64,
        });
    }
    let header_len = u32::from_le_bytes(len);
    if header_len > MAX_HEADER_LEN {
        return Err(BagErrorKind::TooLong {
            what: "a record header",
            len: header_len.into(),
            max: MAX_HEADER_LEN.into(),
        });
    }
    let header = read_exact_bounded(r, header_len, "a record header")?;
    let fields = parse_fields(&header).map_err(BagErrorKind::BadHeader)?;
    let op = match fields.get("op").map(Vec::as_slice) {
        Some([op]) => *op,
        _ => return Err(BagErrorKind::BadHeader("no one-byte 'op' field".into())),
    };
    let got = read_full(r, &mut len)?;
    if got < 4 {
        return Err(BagErrorKind::Truncated {
            what: "the data length",
            needed: 4,
            got: got as u64,
        });
    }
    let data_len = u32::from_le_bytes(len);
    if data_len > MAX_DATA_LEN {
        return Err(BagErrorKind::TooLong {
            what: "record data",
            len: data_len.into(),
            max: MAX_DATA_LEN.into(),
        });
    }
    let data = read_exact_bounded(r, data_len, "record data")?;
    let size = 8 + u64::from(header_len) + u64::from(data_len);
    Ok(Some((fields, op, data, size)))
}

fn connection(fields: &Fields, data: &[u8]) -> Result<Connection, BagErrorKind> {
    const OP: u8 = 0x07;
    let id = field_u32(fields, OP, "conn")?;
    let topic = field_str(fields, OP, "topic")?;
    let c = parse_fields(data)
        .map_err(|m| BagErrorKind::BadHeader(format!("connection header: {m}")))?;
    Ok(Connection {
        id,
        topic,
        msg_type: field_str(&c, OP, "type")?,
        md5sum: field_str(&c, OP, "md5sum")?,
        message_definition: field_str(&c, OP, "message_definition").unwrap_or_default(),
        callerid: field_str(&c, OP, "callerid").ok(),
        latching: c.get("latching").is_some_and(|v| v.as_slice() == b"1"),
    })
}

/// Reads a whole bag from `r`.
pub fn read_bag(mut r: impl Read) -> Result<Bag, BagError> {
    let mut magic = [0u8; 13];
    let got = read_full(&mut r, &mut magic).map_err(|kind| BagError { offset: 0, kind })?;
    if magic[..got] != MAGIC[..got.min(MAGIC.len())] || got < MAGIC.len() {
        return Err(BagError {
            offset: 0,
            kind: BagErrorKind::NotABag(String::from_utf8_lossy(&magic[..got]).into_owned()),
        });
    }
    let mut bag = Bag::default();
    let mut offset = MAGIC.len() as u64;
    let mut saw_header = false;
    loop {
        let at = offset;
        let err = |kind| BagError { offset: at, kind };
        let Some((fields, op, data, size)) = read_record(&mut r).map_err(err)? else {
            break;
        };
        offset += size;
        match op {
            0x03 => {
                bag.chunk_count = field_u32(&fields, op, "chunk_count").map_err(err)?;
                bag.conn_count = field_u32(&fields, op, "conn_count").map_err(err)?;
                field_u64(&fields, op, "index_pos").map_err(err)?;
                saw_header = true;
            }
            _ if !saw_header => {
                return Err(err(BagErrorKind::UnexpectedOp {
                    op,
                    place: "before the bag header",
                }));
            }
            0x05 => {
                let compression = field_str(&fields, op, "compression").map_err(err)?;
                let size = field_u32(&fields, op, "size").map_err(err)?;
                if compression != "none" {
                    return Err(err(BagErrorKind::UnsupportedCompression(compression)));
                }
                if data.len() as u64 != u64::from(size) {
                    return Err(err(BagErrorKind::ChunkSize {
                        declared: size.into(),
                        got: data.len() as u64,
                    }));
                }
                read_chunk(&mut bag, &data, at)?;
                bag.n_chunks += 1;
            }
            0x07 => {
                let c = connection(&fields, &data).map_err(err)?;
                bag.connections.insert(c.id, c);
            }
            0x04 => {
                field_u32(&fields, op, "conn").map_err(err)?;
            }
            0x06 => {
                let chunk_pos = field_u64(&fields, op, "chunk_pos").map_err(err)?;
                let start_ns = field_time(&fields, op, "start_time").map_err(err)?;
                let end_ns = field_time(&fields, op, "end_time").map_err(err)?;
                let count = field_u32(&fields, op, "count").map_err(err)?;
                if data.len() as u64 != 8 * u64::from(count) {
                    return Err(err(BagErrorKind::BadField { op, field: "count" }));
                }
                let counts = data
                    .chunks_exact(8)
                    .map(|c| {
                        (
                            u32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                            u32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                        )
                    })
                    .collect();
                bag.chunk_infos.push(ChunkInfo {
                    chunk_pos,
                    start_ns,
                    end_ns,
                    counts,
                });
            }
            0x02 => {
                return Err(err(BagErrorKind::UnexpectedOp {
                    op,
                    place: "outside a chunk",
                }));
            }
            _ => {
                return Err(err(BagErrorKind::UnexpectedOp {
                    op,
                    place: "at the top level",
                }));
            }
        }
    }
    if !saw_header {
        return Err(BagError {
            offset,
            kind: BagErrorKind::Truncated {
                what: "the bag header record",
                needed: 1,
                got: 0,
            },
        });
    }
    for m in &bag.messages {
        if !bag.connections.contains_key(&m.conn) {
            return Err(BagError {
                offset,
                kind: BagErrorKind::UnknownConnection(m.conn),
            });
        }
    }
    Ok(bag)
}

/// The records of one uncompressed chunk (connections and messages).
fn read_chunk(bag: &mut Bag, data: &[u8], chunk_at: u64) -> Result<(), BagError> {
    let mut cur = data;
    loop {
        let at = chunk_at + (data.len() - cur.len()) as u64;
        let err = |kind| BagError { offset: at, kind };
        let Some((fields, op, body, _)) = read_record(&mut cur).map_err(err)? else {
            return Ok(());
        };
        match op {
            0x07 => {
                let c = connection(&fields, &body).map_err(err)?;
                bag.connections.insert(c.id, c);
            }
            0x02 => {
                let conn = field_u32(&fields, op, "conn").map_err(err)?;
                let time_ns = field_time(&fields, op, "time").map_err(err)?;
                bag.messages.push(Message {
                    conn,
                    time_ns,
                    data: body,
                });
            }
            _ => {
                return Err(err(BagErrorKind::UnexpectedOp {
                    op,
                    place: "inside a chunk",
                }));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> Vec<u8> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/fixtures/rosbag1/fake_sensors_sample.bag");
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// The real bag: topics, types, counts and times as the Python `rosbags` reader gives them
    /// (2 connections, 10 messages each, one uncompressed chunk).
    #[test]
    fn the_real_bag_reads_with_its_topics_types_and_counts() {
        let bag = read_bag(fixture().as_slice()).unwrap_or_else(|e| panic!("{e}"));
        bag.check_index().unwrap();
        let types: Vec<(&str, &str, &str)> = bag
            .connections
            .values()
            .map(|c| (c.topic.as_str(), c.msg_type.as_str(), c.md5sum.as_str()))
            .collect();
        assert_eq!(
            types,
            [
                (
                    "/my_magnetic_field",
                    "sensor_msgs/MagneticField",
                    "2f3b0b43eed0c9501de0fa3ff89a45aa"
                ),
                (
                    "/my_temperature",
                    "sensor_msgs/Temperature",
                    "ff71b307acdbe7c871a5a6d7ed359100"
                ),
            ]
        );
        assert_eq!(
            bag.message_counts().into_iter().collect::<Vec<_>>(),
            [("/my_magnetic_field", 10), ("/my_temperature", 10)]
        );
        assert_eq!((bag.chunk_count, bag.conn_count, bag.n_chunks), (1, 2, 1));
        assert_eq!(bag.chunk_infos.len(), 1);
        assert_eq!(bag.chunk_infos[0].chunk_pos, 4117);
        let times: Vec<u64> = bag.messages.iter().map(|m| m.time_ns).collect();
        assert_eq!(times.iter().min(), Some(&1_626_720_936_251_753_081));
        // (rosbags reports the end as the last time + 1 ns)
        assert_eq!(times.iter().max(), Some(&1_626_720_955_042_801_014));
        assert_eq!(bag.chunk_infos[0].start_ns, 1_626_720_936_251_753_081);
        assert_eq!(bag.chunk_infos[0].end_ns, 1_626_720_955_042_801_014);
        let sizes: Vec<usize> = bag.messages[..2].iter().map(|m| m.data.len()).collect();
        assert_eq!(sizes, [112, 32], "as rosbags reads them");
        assert!(
            bag.connections[&1]
                .message_definition
                .contains("float64 temperature")
        );
        // sensor_msgs/Temperature: Header (seq u32, stamp 8, frame_id string), temperature f64,
        // variance f64: the frame id is followed by the two floats
        let m = bag.topic_messages("/my_temperature").next().unwrap();
        let frame_len = u32::from_le_bytes(m.data[12..16].try_into().unwrap()) as usize;
        assert_eq!(m.data.len(), 16 + frame_len + 16);
    }

    fn record(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
        let mut header = Vec::new();
        for (k, v) in fields {
            header.extend_from_slice(&((k.len() + 1 + v.len()) as u32).to_le_bytes());
            header.extend_from_slice(k.as_bytes());
            header.push(b'=');
            header.extend_from_slice(v);
        }
        let mut out = (header.len() as u32).to_le_bytes().to_vec();
        out.extend(header);
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
        out
    }

    fn bag_header(chunks: u32, conns: u32) -> Vec<u8> {
        record(
            &[
                ("op", &[0x03]),
                ("index_pos", &0u64.to_le_bytes()),
                ("conn_count", &conns.to_le_bytes()),
                ("chunk_count", &chunks.to_le_bytes()),
            ],
            &[b' '; 16],
        )
    }

    fn conn_record() -> Vec<u8> {
        let hdr = record(
            &[
                ("topic", b"/joint_states"),
                ("type", b"sensor_msgs/JointState"),
                ("md5sum", b"3066dcd76a6cfaef579bd0f34173e9fd"),
                ("message_definition", b"Header header\n"),
            ],
            &[],
        );
        // a connection header is just the fields (no length prefix, no data)
        let fields = hdr[4..hdr.len() - 4].to_vec();
        record(
            &[
                ("op", &[0x07]),
                ("conn", &0u32.to_le_bytes()),
                ("topic", b"/joint_states"),
            ],
            &fields,
        )
    }

    fn message(t: u64) -> Vec<u8> {
        let time = (t / 1_000_000_000) | ((t % 1_000_000_000) << 32);
        record(
            &[
                ("op", &[0x02]),
                ("conn", &0u32.to_le_bytes()),
                ("time", &time.to_le_bytes()),
            ],
            b"payload",
        )
    }

    fn chunk(compression: &str, inner: &[u8]) -> Vec<u8> {
        record(
            &[
                ("op", &[0x05]),
                ("compression", compression.as_bytes()),
                ("size", &(inner.len() as u32).to_le_bytes()),
            ],
            inner,
        )
    }

    fn small_bag(compression: &str) -> Vec<u8> {
        let mut inner = conn_record();
        inner.extend(message(1_000_000_005));
        inner.extend(message(2_000_000_007));
        let mut b = MAGIC.to_vec();
        b.extend(bag_header(1, 1));
        b.extend(chunk(compression, &inner));
        b.extend(conn_record());
        let mut counts = 0u32.to_le_bytes().to_vec();
        counts.extend(2u32.to_le_bytes());
        b.extend(record(
            &[
                ("op", &[0x06]),
                ("ver", &1u32.to_le_bytes()),
                ("chunk_pos", &4117u64.to_le_bytes()),
                ("start_time", &1u64.to_le_bytes()),
                ("end_time", &2u64.to_le_bytes()),
                ("count", &1u32.to_le_bytes()),
            ],
            &counts,
        ));
        b
    }

    #[test]
    fn a_written_bag_reads_and_its_errors_name_the_problem() {
        let bag = read_bag(small_bag("none").as_slice()).unwrap();
        bag.check_index().unwrap();
        assert_eq!(bag.messages.len(), 2);
        assert_eq!(bag.messages[1].time_ns, 2_000_000_007);
        assert_eq!(bag.messages[0].data, b"payload");
        assert_eq!(bag.connections[&0].msg_type, "sensor_msgs/JointState");
        let e = read_bag(small_bag("lz4").as_slice()).unwrap_err();
        assert_eq!(e.kind, BagErrorKind::UnsupportedCompression("lz4".into()));
        assert!(e.to_string().contains("lz4"), "{e}");
        let e = read_bag(&b"#ROSBAG V1.2\n"[..]).unwrap_err();
        assert!(matches!(e.kind, BagErrorKind::NotABag(_)), "{e}");
        // a header length of 2^31: a bound error, nothing allocated
        let mut b = MAGIC.to_vec();
        b.extend((1u32 << 31).to_le_bytes());
        let e = read_bag(b.as_slice()).unwrap_err();
        assert!(matches!(e.kind, BagErrorKind::TooLong { .. }), "{e}");
        // a chunk info that counts 3 messages where the chunk holds 2
        let mut b = small_bag("none");
        let n = b.len();
        b[n - 4..].copy_from_slice(&3u32.to_le_bytes());
        let bag = read_bag(b.as_slice()).unwrap();
        assert!(matches!(
            bag.check_index(),
            Err(BagErrorKind::IndexMismatch(_))
        ));
    }

    /// Cut at every byte and flipped bytes of the real bag: an error or a bag, never a panic.
    #[test]
    fn truncated_and_flipped_bags_never_panic() {
        let good = fixture();
        for cut in 0..good.len() {
            let r = read_bag(&good[..cut]);
            if cut < good.len() {
                // the index section is at the end: a cut bag never reads whole and checked
                assert!(r.is_err() || r.unwrap().check_index().is_err(), "cut {cut}");
            }
        }
        let mut rng: u64 = 0x853c_49e6_748f_ea9b;
        for _ in 0..2000 {
            let mut b = good.clone();
            for _ in 0..(rng % 3 + 1) {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let i = (rng % b.len() as u64) as usize;
                b[i] ^= 1 << (rng % 8);
            }
            if let Ok(bag) = read_bag(b.as_slice()) {
                let _ = bag.check_index();
                let _ = bag.message_counts();
            }
        }
    }
}
