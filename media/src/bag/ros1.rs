//! ROS1 bag v2.0 reading (FORMATS.md §7), without the ROS libraries: the record framing,
//! connection records, chunks (uncompressed, `bz2` and `lz4`), message data, index data and
//! chunk infos. This is the container layer; [`super::Bag`] opens any bag through it.
//!
//! ```text
//! "#ROSBAG V2.0\n"
//! record := u32 header_len | header | u32 data_len | data
//! header := { u32 field_len | name '=' value }*
//! op 0x03 bag header (index_pos, conn_count, chunk_count), data padding
//! op 0x05 chunk (compression none|bz2|lz4, size), data = records (0x07 connection, 0x02 message)
//! op 0x04 index data (ver, conn, count), data = count × (time, offset)
//! op 0x07 connection (conn, topic), data = connection header (topic, type, md5sum,
//!                                           message_definition, callerid, latching)
//! op 0x02 message data (conn, time), data = the serialised message
//! op 0x06 chunk info (ver, chunk_pos, start_time, end_time, count), data = count × (conn, msgs)
//! ```
//!
//! Times are `u32 sec | u32 nsec`, read as nanoseconds. Every length is bounded before anything
//! is allocated for it ([`MAX_HEADER_LEN`], [`MAX_DATA_LEN`]) and buffers grow only as bytes
//! arrive (a decompressed chunk grows up to its declared `size`, never beyond), so a corrupt or
//! hostile length costs at most the bytes the file holds. `lz4` chunks are LZ4 *frames*, as
//! `roslz4` and the Python `rosbags` write them; `bz2` chunks are bzip2 streams.
//!
//! [`Ros1Reader`] streams a bag chunk by chunk (one decompressed chunk in memory at a time);
//! [`read_index`] reads the bag header and the index section at `index_pos` without touching the
//! chunks; [`read_bag`] reads a whole (small) bag into memory.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Seek, SeekFrom};

use super::{BagError, BagErrorKind, Location};

/// The first 13 bytes of a v2.0 bag.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
/// The largest record header read.
pub const MAX_HEADER_LEN: u32 = 1 << 20;
/// The largest record data read (a chunk, compressed or not; a message).
pub const MAX_DATA_LEN: u32 = 1 << 30;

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
    /// Byte offset of the chunk record holding it.
    pub chunk_pos: u64,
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

/// The bag header record's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BagHeader {
    /// Byte offset of the index section (the first record after the last chunk); 0 in a bag
    /// whose recording never finished.
    pub index_pos: u64,
    /// Connections the index declares.
    pub conn_count: u32,
    /// Chunks the index declares.
    pub chunk_count: u32,
}

/// The bag header and the index section: connections and chunk infos, read without the chunks.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ros1Index {
    /// The bag header.
    pub header: BagHeader,
    /// Connections by id.
    pub connections: BTreeMap<u32, Connection>,
    /// The chunk infos, in file order.
    pub chunk_infos: Vec<ChunkInfo>,
}

impl Ros1Index {
    /// Messages per connection id, as the chunk infos count them.
    pub fn message_counts(&self) -> BTreeMap<u32, u64> {
        let mut out: BTreeMap<u32, u64> = self.connections.keys().map(|&c| (c, 0)).collect();
        for ci in &self.chunk_infos {
            for (&c, &n) in &ci.counts {
                *out.entry(c).or_default() += u64::from(n);
            }
        }
        out
    }

    /// Whether the index is complete: as many connections and chunk infos as the bag header
    /// declares, and every chunk info's connections declared.
    pub fn is_complete(&self) -> bool {
        self.header.index_pos != 0
            && self.connections.len() as u64 == u64::from(self.header.conn_count)
            && self.chunk_infos.len() as u64 == u64::from(self.header.chunk_count)
            && self
                .chunk_infos
                .iter()
                .all(|ci| ci.counts.keys().all(|c| self.connections.contains_key(c)))
    }
}

/// A whole bag read into memory (small bags and tests; [`Ros1Reader`] streams).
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
    let mut buf = Vec::with_capacity((len as usize).min(1 << 20));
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

/// One framed record: its header fields, op, data and framed size.
struct Record {
    fields: Fields,
    op: u8,
    data: Vec<u8>,
    size: u64,
}

/// Reads one framed record; `None` at a clean end.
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
    Ok(Some(Record {
        fields,
        op,
        data,
        size,
    }))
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

fn chunk_info(fields: &Fields, data: &[u8]) -> Result<ChunkInfo, BagErrorKind> {
    const OP: u8 = 0x06;
    let chunk_pos = field_u64(fields, OP, "chunk_pos")?;
    let start_ns = field_time(fields, OP, "start_time")?;
    let end_ns = field_time(fields, OP, "end_time")?;
    let count = field_u32(fields, OP, "count")?;
    if data.len() as u64 != 8 * u64::from(count) {
        return Err(BagErrorKind::BadField {
            op: OP,
            field: "count",
        });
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
    Ok(ChunkInfo {
        chunk_pos,
        start_ns,
        end_ns,
        counts,
    })
}

/// Decompresses a chunk's data to exactly `size` bytes.
fn decompress_chunk(compression: &str, data: Vec<u8>, size: u32) -> Result<Vec<u8>, BagErrorKind> {
    let bad = |codec: &'static str, e: std::io::Error| BagErrorKind::BadCompression {
        codec,
        message: e.to_string(),
    };
    let mut out = Vec::with_capacity((size as usize).min(16 << 20));
    // One byte more than declared, to tell a chunk longer than its `size` from an exact one.
    let limit = u64::from(size) + 1;
    match compression {
        "none" => out = data,
        "bz2" => {
            bzip2::read::MultiBzDecoder::new(data.as_slice())
                .take(limit)
                .read_to_end(&mut out)
                .map_err(|e| bad("bz2", e))?;
        }
        "lz4" => {
            let dec = lz4::Decoder::new(data.as_slice()).map_err(|e| bad("lz4", e))?;
            dec.take(limit)
                .read_to_end(&mut out)
                .map_err(|e| bad("lz4", e))?;
        }
        other => return Err(BagErrorKind::UnsupportedCompression(other.to_string())),
    }
    if out.len() as u64 != u64::from(size) {
        return Err(BagErrorKind::ChunkSize {
            declared: size.into(),
            got: out.len() as u64,
        });
    }
    Ok(out)
}

fn err_at(offset: u64) -> impl Fn(BagErrorKind) -> BagError {
    move |kind| BagError::new(Location::Byte(offset), kind)
}

/// Reads the magic and the bag header record (the first record of a v2.0 bag); returns the
/// header and the offset after it.
fn read_header(r: &mut impl Read) -> Result<(BagHeader, u64), BagError> {
    let mut magic = [0u8; 13];
    let got = read_full(r, &mut magic).map_err(err_at(0))?;
    if got < MAGIC.len() || magic[..] != *MAGIC {
        let kind = if magic.starts_with(b"#ROSBAG V") {
            BagErrorKind::UnsupportedVersion(format!(
                "ROS1 bag {} (only V2.0 is read)",
                String::from_utf8_lossy(&magic[8..got]).trim()
            ))
        } else {
            BagErrorKind::NotABag(String::from_utf8_lossy(&magic[..got]).into_owned())
        };
        return Err(BagError::new(Location::Byte(0), kind));
    }
    let at = MAGIC.len() as u64;
    let err = err_at(at);
    let rec = read_record(r).map_err(&err)?.ok_or_else(|| {
        err(BagErrorKind::Truncated {
            what: "the bag header record",
            needed: 1,
            got: 0,
        })
    })?;
    if rec.op != 0x03 {
        return Err(err(BagErrorKind::UnexpectedOp {
            op: rec.op,
            place: "before the bag header",
        }));
    }
    let header = BagHeader {
        index_pos: field_u64(&rec.fields, rec.op, "index_pos").map_err(&err)?,
        conn_count: field_u32(&rec.fields, rec.op, "conn_count").map_err(&err)?,
        chunk_count: field_u32(&rec.fields, rec.op, "chunk_count").map_err(&err)?,
    };
    Ok((header, at + rec.size))
}

/// Reads the bag header and the index section (connection and chunk info records at
/// `index_pos`), without reading any chunk. `file_len` bounds `index_pos`. An index that is
/// missing (`index_pos` 0) or cut short gives an error; callers fall back to a scan
/// ([`Ros1Reader`]) then.
pub fn read_index<R: Read + Seek>(r: &mut R, file_len: u64) -> Result<Ros1Index, BagError> {
    let (header, data_start) = read_header(r)?;
    let mut index = Ros1Index {
        header,
        ..Ros1Index::default()
    };
    if header.index_pos < data_start || header.index_pos >= file_len {
        return Err(BagError::new(
            Location::Byte(MAGIC.len() as u64),
            BagErrorKind::IndexMismatch(format!(
                "the bag header's index_pos {} is outside the file's records ({data_start}..{file_len}): the bag has no index",
                header.index_pos
            )),
        ));
    }
    r.seek(SeekFrom::Start(header.index_pos))
        .map_err(|e| BagError::new(Location::Byte(header.index_pos), e.into()))?;
    let mut offset = header.index_pos;
    let mut r = std::io::BufReader::new(r);
    loop {
        let err = err_at(offset);
        let Some(rec) = read_record(&mut r).map_err(&err)? else {
            break;
        };
        offset += rec.size;
        match rec.op {
            0x07 => {
                let c = connection(&rec.fields, &rec.data).map_err(&err)?;
                index.connections.insert(c.id, c);
            }
            0x06 => index
                .chunk_infos
                .push(chunk_info(&rec.fields, &rec.data).map_err(&err)?),
            op => {
                return Err(err(BagErrorKind::UnexpectedOp {
                    op,
                    place: "in the index section",
                }));
            }
        }
    }
    Ok(index)
}

/// The decompressed records of the chunk being read.
struct ChunkCursor {
    pos: u64,
    data: Vec<u8>,
    at: usize,
    counts: BTreeMap<u32, u32>,
}

/// Streams the messages of a ROS1 bag in file order, one decompressed chunk in memory at a
/// time. After the first error it yields nothing more.
pub struct Ros1Reader<R: Read> {
    r: R,
    header: BagHeader,
    offset: u64,
    chunk: Option<ChunkCursor>,
    /// Per-connection message counts of the last chunk read, for its index data records.
    last_counts: BTreeMap<u32, u32>,
    connections: BTreeMap<u32, Connection>,
    chunk_infos: Vec<ChunkInfo>,
    skip: BTreeSet<u64>,
    n_chunks: u32,
    done: bool,
}

impl<R: Read> Ros1Reader<R> {
    /// Reads the magic and the bag header; the reader then stands at the first chunk.
    pub fn new(mut r: R) -> Result<Self, BagError> {
        let (header, offset) = read_header(&mut r)?;
        Ok(Ros1Reader {
            r,
            header,
            offset,
            chunk: None,
            last_counts: BTreeMap::new(),
            connections: BTreeMap::new(),
            chunk_infos: Vec::new(),
            skip: BTreeSet::new(),
            n_chunks: 0,
            done: false,
        })
    }

    /// Chunks at these byte offsets are read past without being decompressed (their messages
    /// are not wanted: the caller knows from the chunk infos).
    pub fn skip_chunks(mut self, chunk_pos: BTreeSet<u64>) -> Self {
        self.skip = chunk_pos;
        self
    }

    /// The bag header.
    pub fn header(&self) -> BagHeader {
        self.header
    }

    /// The connections seen so far (in chunks and in the index section).
    pub fn connections(&self) -> &BTreeMap<u32, Connection> {
        &self.connections
    }

    /// The chunk infos seen so far (the index section, after the last chunk).
    pub fn chunk_infos(&self) -> &[ChunkInfo] {
        &self.chunk_infos
    }

    /// Chunk records read so far.
    pub fn n_chunks(&self) -> u32 {
        self.n_chunks
    }

    /// The next message, `Ok(None)` at the end of the bag.
    pub fn next_message(&mut self) -> Result<Option<Message>, BagError> {
        if self.done {
            return Ok(None);
        }
        let r = self.next_inner();
        if !matches!(r, Ok(Some(_))) {
            self.done = true;
        }
        r
    }

    fn next_inner(&mut self) -> Result<Option<Message>, BagError> {
        loop {
            if let Some(c) = &mut self.chunk {
                let mut cur = &c.data[c.at..];
                let before = cur.len();
                let at = c.pos + c.at as u64;
                let err = err_at(at);
                let rec = read_record(&mut cur).map_err(&err)?;
                c.at += before - cur.len();
                let Some(rec) = rec else {
                    self.last_counts = std::mem::take(&mut c.counts);
                    self.chunk = None;
                    continue;
                };
                match rec.op {
                    0x07 => {
                        let conn = connection(&rec.fields, &rec.data).map_err(&err)?;
                        self.connections.insert(conn.id, conn);
                    }
                    0x02 => {
                        let conn = field_u32(&rec.fields, rec.op, "conn").map_err(&err)?;
                        let time_ns = field_time(&rec.fields, rec.op, "time").map_err(&err)?;
                        if !self.connections.contains_key(&conn) {
                            return Err(err(BagErrorKind::UnknownConnection(conn)));
                        }
                        *c.counts.entry(conn).or_default() += 1;
                        return Ok(Some(Message {
                            conn,
                            time_ns,
                            data: rec.data,
                            chunk_pos: c.pos,
                        }));
                    }
                    op => {
                        return Err(err(BagErrorKind::UnexpectedOp {
                            op,
                            place: "inside a chunk",
                        }));
                    }
                }
                continue;
            }
            let at = self.offset;
            let err = err_at(at);
            let Some(rec) = read_record(&mut self.r).map_err(&err)? else {
                return Ok(None);
            };
            self.offset += rec.size;
            match rec.op {
                0x05 => {
                    let compression =
                        field_str(&rec.fields, rec.op, "compression").map_err(&err)?;
                    let size = field_u32(&rec.fields, rec.op, "size").map_err(&err)?;
                    self.n_chunks += 1;
                    if self.skip.contains(&at) {
                        self.last_counts.clear();
                        continue;
                    }
                    let data = decompress_chunk(&compression, rec.data, size).map_err(&err)?;
                    // offsets inside the chunk: the chunk's offset plus the record's offset in
                    // the uncompressed data
                    self.chunk = Some(ChunkCursor {
                        pos: at,
                        data,
                        at: 0,
                        counts: BTreeMap::new(),
                    });
                }
                0x04 => {
                    let conn = field_u32(&rec.fields, rec.op, "conn").map_err(&err)?;
                    let count = field_u32(&rec.fields, rec.op, "count").map_err(&err)?;
                    if rec.data.len() as u64 != 12 * u64::from(count) {
                        return Err(err(BagErrorKind::BadField {
                            op: rec.op,
                            field: "count",
                        }));
                    }
                    // A skipped chunk's counts are unknown; a read one's must agree.
                    if !self.last_counts.is_empty()
                        && self.last_counts.get(&conn).copied().unwrap_or(0) != count
                    {
                        return Err(err(BagErrorKind::IndexMismatch(format!(
                            "index data counts {count} messages of connection {conn}, the chunk before holds {}",
                            self.last_counts.get(&conn).copied().unwrap_or(0)
                        ))));
                    }
                }
                0x07 => {
                    let conn = connection(&rec.fields, &rec.data).map_err(&err)?;
                    self.connections.insert(conn.id, conn);
                }
                0x06 => self
                    .chunk_infos
                    .push(chunk_info(&rec.fields, &rec.data).map_err(&err)?),
                0x02 => {
                    return Err(err(BagErrorKind::UnexpectedOp {
                        op: rec.op,
                        place: "outside a chunk",
                    }));
                }
                op => {
                    return Err(err(BagErrorKind::UnexpectedOp {
                        op,
                        place: "at the top level",
                    }));
                }
            }
        }
    }

    /// Registers connections known beforehand (from the index), so that chunks whose own
    /// connection records were skipped still resolve.
    pub fn with_connections(mut self, connections: BTreeMap<u32, Connection>) -> Self {
        self.connections = connections;
        self
    }
}

impl<R: Read> Iterator for Ros1Reader<R> {
    type Item = Result<Message, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().transpose()
    }
}

/// Reads a whole bag from `r` into memory.
pub fn read_bag(r: impl Read) -> Result<Bag, BagError> {
    let mut reader = Ros1Reader::new(r)?;
    let mut messages = Vec::new();
    while let Some(m) = reader.next_message()? {
        messages.push(m);
    }
    Ok(Bag {
        connections: reader.connections.clone(),
        messages,
        chunk_infos: reader.chunk_infos.clone(),
        chunk_count: reader.header.chunk_count,
        conn_count: reader.header.conn_count,
        n_chunks: reader.n_chunks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> Vec<u8> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/third_party/rosbag1/fake_sensors_sample.bag");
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

    /// The index section alone gives the same connections and counts as reading every chunk.
    #[test]
    fn the_index_section_agrees_with_the_chunks() {
        let b = fixture();
        let mut cur = std::io::Cursor::new(&b);
        let index = read_index(&mut cur, b.len() as u64).unwrap_or_else(|e| panic!("{e}"));
        assert!(index.is_complete());
        let bag = read_bag(b.as_slice()).unwrap();
        assert_eq!(index.connections, bag.connections);
        assert_eq!(index.chunk_infos, bag.chunk_infos);
        let mut read: BTreeMap<u32, u64> = BTreeMap::new();
        for m in &bag.messages {
            *read.entry(m.conn).or_default() += 1;
        }
        assert_eq!(index.message_counts(), read);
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
        // 'lz4' data that is not an LZ4 frame
        let e = read_bag(small_bag("lz4").as_slice()).unwrap_err();
        assert!(
            matches!(e.kind, BagErrorKind::BadCompression { codec: "lz4", .. }),
            "{e}"
        );
        let e = read_bag(small_bag("zip").as_slice()).unwrap_err();
        assert_eq!(e.kind, BagErrorKind::UnsupportedCompression("zip".into()));
        assert!(e.to_string().contains("zip"), "{e}");
        let e = read_bag(&b"#ROSBAG V1.2\n"[..]).unwrap_err();
        assert!(matches!(e.kind, BagErrorKind::UnsupportedVersion(_)), "{e}");
        let e = read_bag(&b"not a bag at all"[..]).unwrap_err();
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

    /// lz4 frames and bz2 streams as chunk data, with a size that must match exactly.
    #[test]
    fn compressed_chunks_decompress_to_their_declared_size() {
        let payload: Vec<u8> = (0..5000u32).map(|i| (i % 251) as u8).collect();
        let mut lz = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
        std::io::Write::write_all(&mut lz, &payload).unwrap();
        let (lz, r) = lz.finish();
        r.unwrap();
        let got = decompress_chunk("lz4", lz.clone(), payload.len() as u32).unwrap();
        assert_eq!(got, payload);
        let e = decompress_chunk("lz4", lz, payload.len() as u32 - 1).unwrap_err();
        assert!(matches!(e, BagErrorKind::ChunkSize { .. }), "{e}");
        let mut bz = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
        std::io::Write::write_all(&mut bz, &payload).unwrap();
        let bz = bz.finish().unwrap();
        let got = decompress_chunk("bz2", bz.clone(), payload.len() as u32).unwrap();
        assert_eq!(got, payload);
        let e = decompress_chunk("bz2", bz[..bz.len() / 2].to_vec(), 5000).unwrap_err();
        assert!(
            matches!(
                e,
                BagErrorKind::BadCompression { .. } | BagErrorKind::ChunkSize { .. }
            ),
            "{e}"
        );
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
