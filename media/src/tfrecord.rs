//! TFRecord framing, as TensorFlow writes it. Each record is
//!
//! ```text
//! u64 length (little-endian) | u32 masked_crc32c(length bytes) | payload | u32 masked_crc32c(payload)
//! ```
//!
//! with `masked_crc(x) = ((crc >> 15) | (crc << 17)) + 0xa282ead8` (wrapping) and
//! `crc = crc32c(x)` (Castagnoli). The writer reports where each payload lands
//! ([`RecordSpan`]) so a later stage can read one record by offset ([`read_record_at`])
//! without scanning the file.
//!
//! The reader never trusts a length beyond its bound ([`TfRecordReader::with_max_len`],
//! [`DEFAULT_MAX_RECORD_LEN`] by default) and grows its buffer as data actually arrives, so a
//! corrupt or hostile length cannot make it allocate more than the bytes the file holds.

use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The default bound on one record's payload: 1 GiB.
pub const DEFAULT_MAX_RECORD_LEN: u64 = 1 << 30;

/// Bytes before a payload: the length and its CRC.
pub const HEADER_LEN: u64 = 12;

/// Bytes after a payload: its CRC.
pub const FOOTER_LEN: u64 = 4;

const MASK_DELTA: u32 = 0xa282_ead8;

/// TensorFlow's masked CRC-32C of `data`.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    // `(crc >> 15) | (crc << 17)` is a rotation right by 15.
    crc32c::crc32c(data)
        .rotate_right(15)
        .wrapping_add(MASK_DELTA)
}

/// Where a record's payload sits in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RecordSpan {
    /// Byte offset of the payload (the record starts [`HEADER_LEN`] bytes earlier).
    pub offset: u64,
    /// Payload length in bytes.
    pub len: u64,
}

impl RecordSpan {
    /// Byte offset of the record's first byte (its length field).
    pub fn record_start(&self) -> u64 {
        self.offset.saturating_sub(HEADER_LEN)
    }

    /// Byte offset just past the record (after its payload CRC).
    pub fn record_end(&self) -> u64 {
        self.offset
            .saturating_add(self.len)
            .saturating_add(FOOTER_LEN)
    }
}

/// A TFRecord that cannot be read: which file (when known), which record, and what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}{} at byte {offset}: {kind}", source_prefix(.path.as_deref()), record_name(*.index))]
pub struct TfRecordError {
    /// The file, when the reader was given one ([`TfRecordReader::open`],
    /// [`TfRecordReader::with_path`]).
    pub path: Option<PathBuf>,
    /// 0-based index of the record in the file (`None` for [`read_record_at`]).
    pub index: Option<u64>,
    /// Byte offset of the record's first byte.
    pub offset: u64,
    /// What is wrong.
    pub kind: TfRecordErrorKind,
}

fn record_name(index: Option<u64>) -> String {
    match index {
        Some(i) => format!("record {i}"),
        None => "record".to_string(),
    }
}

fn source_prefix(path: Option<&Path>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

/// What is wrong with a TFRecord.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TfRecordErrorKind {
    /// The CRC of the length field does not match: the framing is lost, reading stops.
    #[error("length crc mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    BadLengthCrc {
        /// The stored masked CRC.
        stored: u32,
        /// The CRC of the length bytes read.
        computed: u32,
    },
    /// The CRC of the payload does not match. The length was valid, so the reader can go on
    /// with the next record.
    #[error(
        "payload crc mismatch over {len} bytes (stored {stored:#010x}, computed {computed:#010x})"
    )]
    BadPayloadCrc {
        /// The payload length.
        len: u64,
        /// The stored masked CRC.
        stored: u32,
        /// The CRC of the payload read.
        computed: u32,
    },
    /// The file ends in the middle of the record.
    #[error("truncated: the file ends after {got} of the record's {needed} bytes")]
    Truncated {
        /// Bytes the record needs (header, payload and footer, as far as known).
        needed: u64,
        /// Bytes present.
        got: u64,
    },
    /// The declared length exceeds the reader's bound (nothing was allocated for it).
    #[error("declared length {len} exceeds the bound of {max} bytes")]
    TooLong {
        /// The declared length.
        len: u64,
        /// The bound.
        max: u64,
    },
    /// [`read_record_at`] found a record of another length than the span says.
    #[error("the record holds {found} bytes, the span says {expected}")]
    SpanMismatch {
        /// The span's length.
        expected: u64,
        /// The record's length field.
        found: u64,
    },
    /// I/O failed.
    #[error("i/o: {0}")]
    Io(#[from] io::Error),
}

/// Writes TFRecord framing to `W`, counting bytes to report each payload's [`RecordSpan`].
#[derive(Debug)]
pub struct TfRecordWriter<W: Write> {
    inner: W,
    position: u64,
}

impl<W: Write> TfRecordWriter<W> {
    /// A writer whose first record starts at byte 0 of `w`.
    pub fn new(w: W) -> Self {
        TfRecordWriter {
            inner: w,
            position: 0,
        }
    }

    /// A writer appending to `w`, whose current end is byte `position` (spans are relative to
    /// the start of the file).
    pub fn new_at(w: W, position: u64) -> Self {
        TfRecordWriter { inner: w, position }
    }

    /// Bytes written so far (including `position` of [`new_at`](Self::new_at)).
    pub fn position(&self) -> u64 {
        self.position
    }

    /// Frames and writes one record; returns where its payload lies.
    pub fn write_record(&mut self, payload: &[u8]) -> io::Result<RecordSpan> {
        let len = payload.len() as u64;
        let len_bytes = len.to_le_bytes();
        let mut header = [0u8; HEADER_LEN as usize];
        header[..8].copy_from_slice(&len_bytes);
        header[8..].copy_from_slice(&masked_crc32c(&len_bytes).to_le_bytes());
        self.inner.write_all(&header)?;
        self.inner.write_all(payload)?;
        self.inner
            .write_all(&masked_crc32c(payload).to_le_bytes())?;
        let span = RecordSpan {
            offset: self.position + HEADER_LEN,
            len,
        };
        self.position += HEADER_LEN + len + FOOTER_LEN;
        Ok(span)
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

/// Reads TFRecord framing from `R`: an iterator of `(span, payload)`, checking both CRCs.
///
/// After a bad payload CRC the iterator yields the error and goes on with the next record (the
/// length was valid, so the framing is intact). After a bad length CRC, a length over the
/// bound, a truncated record or an I/O error it yields the error and then ends.
#[derive(Debug)]
pub struct TfRecordReader<R: Read> {
    inner: R,
    path: Option<PathBuf>,
    max_len: u64,
    position: u64,
    index: u64,
    done: bool,
}

impl TfRecordReader<BufReader<File>> {
    /// Opens a TFRecord file; errors name the path.
    pub fn open(path: &Path) -> Result<Self, TfRecordError> {
        let file = File::open(path).map_err(|e| TfRecordError {
            path: Some(path.to_path_buf()),
            index: None,
            offset: 0,
            kind: TfRecordErrorKind::Io(e),
        })?;
        Ok(TfRecordReader::new(BufReader::new(file)).with_path(path))
    }
}

/// Reads until `buf` is full or EOF; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads a payload of `len` bytes (already bounded), growing the buffer as data arrives.
fn read_payload(r: &mut impl Read, len: u64) -> io::Result<Vec<u8>> {
    const EAGER: u64 = 16 << 20;
    let mut buf = Vec::with_capacity(len.min(EAGER) as usize);
    r.take(len).read_to_end(&mut buf)?;
    Ok(buf)
}

/// The outcome of reading one record.
enum Step {
    Eof,
    Record(RecordSpan, Vec<u8>),
    /// An error after which the next record can still be read.
    Recoverable(TfRecordErrorKind, u64),
    /// An error after which the framing is lost.
    Fatal(TfRecordErrorKind, u64),
}

/// Reads one record at the current position `start`.
fn read_one(r: &mut impl Read, start: u64, max_len: u64) -> Step {
    let mut header = [0u8; HEADER_LEN as usize];
    let got = match read_full(r, &mut header) {
        Ok(n) => n as u64,
        Err(e) => return Step::Fatal(TfRecordErrorKind::Io(e), 0),
    };
    if got == 0 {
        return Step::Eof;
    }
    if got < HEADER_LEN {
        return Step::Fatal(
            TfRecordErrorKind::Truncated {
                needed: HEADER_LEN,
                got,
            },
            got,
        );
    }
    let len_bytes: [u8; 8] = header[..8].try_into().unwrap_or_default();
    let stored = u32::from_le_bytes(header[8..].try_into().unwrap_or_default());
    let computed = masked_crc32c(&len_bytes);
    if stored != computed {
        return Step::Fatal(TfRecordErrorKind::BadLengthCrc { stored, computed }, got);
    }
    let len = u64::from_le_bytes(len_bytes);
    if len > max_len {
        return Step::Fatal(TfRecordErrorKind::TooLong { len, max: max_len }, got);
    }
    let needed = HEADER_LEN + len + FOOTER_LEN;
    let payload = match read_payload(r, len) {
        Ok(p) => p,
        Err(e) => return Step::Fatal(TfRecordErrorKind::Io(e), got),
    };
    if (payload.len() as u64) < len {
        let got = HEADER_LEN + payload.len() as u64;
        return Step::Fatal(TfRecordErrorKind::Truncated { needed, got }, got);
    }
    let mut footer = [0u8; FOOTER_LEN as usize];
    let fgot = match read_full(r, &mut footer) {
        Ok(n) => n as u64,
        Err(e) => return Step::Fatal(TfRecordErrorKind::Io(e), HEADER_LEN + len),
    };
    if fgot < FOOTER_LEN {
        let got = HEADER_LEN + len + fgot;
        return Step::Fatal(TfRecordErrorKind::Truncated { needed, got }, got);
    }
    let stored = u32::from_le_bytes(footer);
    let computed = masked_crc32c(&payload);
    if stored != computed {
        return Step::Recoverable(
            TfRecordErrorKind::BadPayloadCrc {
                len,
                stored,
                computed,
            },
            needed,
        );
    }
    Step::Record(
        RecordSpan {
            offset: start + HEADER_LEN,
            len,
        },
        payload,
    )
}

impl<R: Read> TfRecordReader<R> {
    /// A reader over `r`, positioned at the start of a record (byte 0 of the file).
    pub fn new(r: R) -> Self {
        TfRecordReader {
            inner: r,
            path: None,
            max_len: DEFAULT_MAX_RECORD_LEN,
            position: 0,
            index: 0,
            done: false,
        }
    }

    /// Bounds the payload length; longer records are a [`TfRecordErrorKind::TooLong`] error.
    pub fn with_max_len(mut self, max_len: u64) -> Self {
        self.max_len = max_len;
        self
    }

    /// Names the file in errors.
    pub fn with_path(mut self, path: impl Into<PathBuf>) -> Self {
        self.path = Some(path.into());
        self
    }

    /// Bytes consumed so far (the offset of the next record).
    pub fn position(&self) -> u64 {
        self.position
    }

    /// Returns the inner reader.
    pub fn into_inner(self) -> R {
        self.inner
    }
}

impl<R: Read> Iterator for TfRecordReader<R> {
    type Item = Result<(RecordSpan, Vec<u8>), TfRecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let start = self.position;
        let index = self.index;
        let err = |kind, path: &Option<PathBuf>| TfRecordError {
            path: path.clone(),
            index: Some(index),
            offset: start,
            kind,
        };
        match read_one(&mut self.inner, start, self.max_len) {
            Step::Eof => {
                self.done = true;
                None
            }
            Step::Record(span, payload) => {
                self.position = span.record_end();
                self.index += 1;
                Some(Ok((span, payload)))
            }
            Step::Recoverable(kind, consumed) => {
                self.position += consumed;
                self.index += 1;
                Some(Err(err(kind, &self.path)))
            }
            Step::Fatal(kind, consumed) => {
                self.position += consumed;
                self.done = true;
                Some(Err(err(kind, &self.path)))
            }
        }
    }
}

/// Reads the one record whose payload is `span` (as returned by
/// [`TfRecordWriter::write_record`] or the reader), checking its length against the span and
/// both CRCs. The span's length is bounded by [`DEFAULT_MAX_RECORD_LEN`].
pub fn read_record_at(
    file: &mut (impl Read + Seek),
    span: RecordSpan,
) -> Result<Vec<u8>, TfRecordError> {
    let start = span.record_start();
    let err = |kind| TfRecordError {
        path: None,
        index: None,
        offset: start,
        kind,
    };
    if span.offset < HEADER_LEN {
        return Err(err(TfRecordErrorKind::SpanMismatch {
            expected: span.len,
            found: 0,
        }));
    }
    if span.len > DEFAULT_MAX_RECORD_LEN {
        return Err(err(TfRecordErrorKind::TooLong {
            len: span.len,
            max: DEFAULT_MAX_RECORD_LEN,
        }));
    }
    file.seek(SeekFrom::Start(start))
        .map_err(|e| err(TfRecordErrorKind::Io(e)))?;
    // Bound the read by the span's own length, so a corrupt length field cannot exceed it.
    let mut limited = file.take(HEADER_LEN + span.len + FOOTER_LEN);
    match read_one(&mut limited, start, span.len) {
        Step::Record(got, payload) if got.len == span.len => Ok(payload),
        Step::Record(got, _) => Err(err(TfRecordErrorKind::SpanMismatch {
            expected: span.len,
            found: got.len,
        })),
        Step::Eof => Err(err(TfRecordErrorKind::Truncated {
            needed: HEADER_LEN + span.len + FOOTER_LEN,
            got: 0,
        })),
        Step::Recoverable(kind, _) => Err(err(kind)),
        Step::Fatal(TfRecordErrorKind::TooLong { len, .. }, _) => {
            Err(err(TfRecordErrorKind::SpanMismatch {
                expected: span.len,
                found: len,
            }))
        }
        Step::Fatal(kind, _) => Err(err(kind)),
    }
}

/// After a record whose length CRC fails (the framing is lost), finds the start of the next
/// intact record at or after byte `from`: the first offset whose 8 length bytes match their
/// stored CRC, whose length is at most `max_len` and fits the file's `file_len` bytes, and whose
/// payload matches its payload CRC (checked by streaming, nothing is allocated from the length).
/// `Ok(None)` when no intact record follows. The scan reads the rest of the file once; a chance
/// match needs two 32-bit CRCs to agree.
pub fn resync(
    r: &mut (impl Read + Seek),
    from: u64,
    file_len: u64,
    max_len: u64,
) -> io::Result<Option<u64>> {
    const CHUNK: usize = 1 << 20;
    let h = HEADER_LEN as usize;
    let mut buf = vec![0u8; CHUNK + h];
    let mut base = from;
    while base.saturating_add(HEADER_LEN) <= file_len {
        r.seek(SeekFrom::Start(base))?;
        let want = usize::try_from(file_len - base).map_or(buf.len(), |n| n.min(buf.len()));
        let got = read_full(r, &mut buf[..want])?;
        if got < h {
            break;
        }
        for i in 0..=got - h {
            let lb: [u8; 8] = buf[i..i + 8].try_into().unwrap_or_default();
            let stored = u32::from_le_bytes(buf[i + 8..i + 12].try_into().unwrap_or_default());
            if masked_crc32c(&lb) != stored {
                continue;
            }
            let q = base + i as u64;
            let len = u64::from_le_bytes(lb);
            let fits = len <= max_len
                && q.checked_add(HEADER_LEN + FOOTER_LEN)
                    .and_then(|e| e.checked_add(len))
                    .is_some_and(|e| e <= file_len);
            if fits && payload_crc_matches(r, q, len)? {
                return Ok(Some(q));
            }
        }
        base += (got - h + 1) as u64;
    }
    Ok(None)
}

/// Whether the payload of the record at `start` (length `len`, in the file) matches its CRC.
fn payload_crc_matches(r: &mut (impl Read + Seek), start: u64, len: u64) -> io::Result<bool> {
    r.seek(SeekFrom::Start(start + HEADER_LEN))?;
    let mut crc = 0u32;
    let mut left = len;
    let mut buf = vec![0u8; 64 << 10];
    while left > 0 {
        let n = usize::try_from(left).map_or(buf.len(), |l| l.min(buf.len()));
        let got = read_full(r, &mut buf[..n])?;
        if got < n {
            return Ok(false);
        }
        crc = crc32c::crc32c_append(crc, &buf[..n]);
        left -= n as u64;
    }
    let mut footer = [0u8; FOOTER_LEN as usize];
    if read_full(r, &mut footer)? < footer.len() {
        return Ok(false);
    }
    let masked = crc.rotate_right(15).wrapping_add(MASK_DELTA);
    Ok(u32::from_le_bytes(footer) == masked)
}

impl TfRecordError {
    /// The same error naming `path`.
    pub fn with_path(mut self, path: impl Into<PathBuf>) -> Self {
        self.path = Some(path.into());
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::io::Cursor;

    fn payloads() -> Vec<Vec<u8>> {
        vec![
            b"first".to_vec(),
            Vec::new(),
            (0..=255u8).cycle().take(1000).collect(),
            b"last one".to_vec(),
        ]
    }

    fn write_all(records: &[Vec<u8>]) -> (Vec<u8>, Vec<RecordSpan>) {
        let mut w = TfRecordWriter::new(Vec::new());
        let spans = records.iter().map(|p| w.write_record(p).unwrap()).collect();
        (w.finish().unwrap(), spans)
    }

    #[test]
    #[allow(clippy::manual_rotate)] // TensorFlow's formula, written as TensorFlow writes it
    fn masked_crc_matches_tensorflow() {
        // crc32c("123456789") = 0xe3069283 (the CRC-32C check value); masked by hand.
        let crc: u32 = 0xe306_9283;
        let masked = ((crc >> 15) | (crc << 17)).wrapping_add(0xa282_ead8);
        assert_eq!(masked_crc32c(b"123456789"), masked);
        // The framing of an empty record, as TensorFlow writes it: length 0, then
        // masked_crc(8 zero bytes), then masked_crc of nothing.
        let (bytes, _) = write_all(&[Vec::new()]);
        assert_eq!(bytes.len(), 16);
        assert_eq!(&bytes[..8], &[0; 8]);
        assert_eq!(bytes[8..12], masked_crc32c(&[0; 8]).to_le_bytes());
        assert_eq!(bytes[12..], masked_crc32c(b"").to_le_bytes());
    }

    #[test]
    fn round_trip_with_spans() {
        let records = payloads();
        let (bytes, spans) = write_all(&records);
        let mut offset = 0;
        for (span, p) in spans.iter().zip(&records) {
            assert_eq!(span.offset, offset + HEADER_LEN);
            assert_eq!(span.len, p.len() as u64);
            assert_eq!(&bytes[span.offset as usize..][..p.len()], &p[..]);
            offset = span.record_end();
        }
        assert_eq!(offset, bytes.len() as u64);
        let read: Vec<_> = TfRecordReader::new(Cursor::new(&bytes))
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(read.len(), records.len());
        for ((span, payload), (want_span, want)) in read.iter().zip(spans.iter().zip(&records)) {
            assert_eq!(span, want_span);
            assert_eq!(payload, want);
        }
        // Random access by span, in any order.
        let mut cur = Cursor::new(&bytes);
        for (span, want) in spans.iter().zip(&records).rev() {
            assert_eq!(&read_record_at(&mut cur, *span).unwrap(), want);
        }
    }

    #[test]
    fn open_names_the_file_in_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shard.tfrecord");
        let (mut bytes, _) = write_all(&payloads());
        bytes.truncate(bytes.len() - 2);
        std::fs::write(&path, &bytes).unwrap();
        let results: Vec<_> = TfRecordReader::open(&path).unwrap().collect();
        assert_eq!(results.len(), 4);
        let e = results[3].as_ref().unwrap_err();
        assert!(matches!(e.kind, TfRecordErrorKind::Truncated { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("shard.tfrecord") && msg.contains("record 3 at byte"),
            "{msg}"
        );
        let e = TfRecordReader::open(&dir.path().join("missing")).unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
    }

    #[test]
    fn flipped_payload_byte_is_a_crc_error_and_the_next_record_still_reads() {
        let records = payloads();
        let (mut bytes, spans) = write_all(&records);
        bytes[spans[2].offset as usize + 17] ^= 0x01;
        let results: Vec<_> = TfRecordReader::new(Cursor::new(&bytes)).collect();
        assert_eq!(results.len(), 4);
        assert_eq!(results[0].as_ref().unwrap().1, records[0]);
        assert_eq!(results[1].as_ref().unwrap().1, records[1]);
        let e = results[2].as_ref().unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::BadPayloadCrc { len: 1000, .. }),
            "{e}"
        );
        assert_eq!(e.index, Some(2));
        assert_eq!(e.offset, spans[2].record_start());
        let (span, p) = results[3].as_ref().unwrap();
        assert_eq!((span, p), (&spans[3], &records[3]));
        let e = read_record_at(&mut Cursor::new(&bytes), spans[2]).unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::BadPayloadCrc { .. }),
            "{e}"
        );
    }

    #[test]
    fn flipped_length_byte_stops_the_reader() {
        let (mut bytes, spans) = write_all(&payloads());
        bytes[spans[1].record_start() as usize] ^= 0x04;
        let results: Vec<_> = TfRecordReader::new(Cursor::new(&bytes)).collect();
        assert_eq!(results.len(), 2, "one good record, then the framing error");
        let e = results[1].as_ref().unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::BadLengthCrc { .. }),
            "{e}"
        );
        let e = read_record_at(&mut Cursor::new(&bytes), spans[1]).unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::BadLengthCrc { .. }),
            "{e}"
        );
    }

    /// A length field of 2^60 with a valid CRC: a bound error, nothing allocated (a 2^60-byte
    /// allocation would abort the test process).
    #[test]
    fn huge_length_is_a_bound_error_without_allocating() {
        let len: u64 = 1 << 60;
        let mut bytes = len.to_le_bytes().to_vec();
        bytes.extend_from_slice(&masked_crc32c(&len.to_le_bytes()).to_le_bytes());
        bytes.extend_from_slice(b"a few bytes of payload");
        let results: Vec<_> = TfRecordReader::new(Cursor::new(&bytes)).collect();
        assert_eq!(results.len(), 1);
        let e = results[0].as_ref().unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::TooLong { len: l, max: DEFAULT_MAX_RECORD_LEN } if l == len),
            "{e}"
        );
        // Under a raised bound the length passes the check, and the reader still only holds
        // what the file has: a truncation error, not an allocation of 2^60 bytes.
        let results: Vec<_> = TfRecordReader::new(Cursor::new(&bytes))
            .with_max_len(u64::MAX)
            .collect();
        let e = results[0].as_ref().unwrap_err();
        assert!(matches!(e.kind, TfRecordErrorKind::Truncated { .. }), "{e}");
        // A small bound rejects ordinary records too.
        let (good, _) = write_all(&payloads());
        let results: Vec<_> = TfRecordReader::new(Cursor::new(&good))
            .with_max_len(100)
            .collect();
        assert_eq!(results.len(), 3);
        assert!(matches!(
            results[2].as_ref().unwrap_err().kind,
            TfRecordErrorKind::TooLong {
                len: 1000,
                max: 100
            }
        ));
        let span = RecordSpan { offset: 12, len };
        let e = read_record_at(&mut Cursor::new(&bytes), span).unwrap_err();
        assert!(matches!(e.kind, TfRecordErrorKind::TooLong { .. }), "{e}");
    }

    #[test]
    fn span_mismatch_is_an_error() {
        let (bytes, spans) = write_all(&payloads());
        let wrong = RecordSpan {
            offset: spans[0].offset,
            len: spans[0].len + 1,
        };
        let e = read_record_at(&mut Cursor::new(&bytes), wrong).unwrap_err();
        assert!(
            matches!(e.kind, TfRecordErrorKind::SpanMismatch { .. }),
            "{e}"
        );
        let past = RecordSpan {
            offset: bytes.len() as u64 + 100,
            len: 4,
        };
        assert!(read_record_at(&mut Cursor::new(&bytes), past).is_err());
        let e = read_record_at(&mut Cursor::new(&bytes), RecordSpan { offset: 3, len: 1 });
        assert!(e.is_err());
    }

    /// Truncation at every byte of a 3-record file: the complete records read, then at most one
    /// truncation error; never a panic.
    #[test]
    fn truncation_at_every_byte() {
        let records = &payloads()[..3];
        let (bytes, spans) = write_all(records);
        for cut in 0..=bytes.len() {
            let results: Vec<_> = TfRecordReader::new(Cursor::new(&bytes[..cut])).collect();
            let complete = spans
                .iter()
                .filter(|s| s.record_end() <= cut as u64)
                .count();
            let starts_partial = spans
                .iter()
                .any(|s| s.record_start() < cut as u64 && (cut as u64) < s.record_end());
            assert_eq!(
                results.len(),
                complete + usize::from(starts_partial),
                "cut {cut}"
            );
            for r in &results[..complete] {
                assert!(r.is_ok(), "cut {cut}");
            }
            if starts_partial {
                let e = results[complete].as_ref().unwrap_err();
                assert!(
                    matches!(e.kind, TfRecordErrorKind::Truncated { .. }),
                    "cut {cut}: {e}"
                );
            }
        }
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            for r in TfRecordReader::new(Cursor::new(&bytes)).with_max_len(1 << 20) {
                let _ = r;
            }
        }

        #[test]
        fn any_records_round_trip(
            records in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 0..8)
        ) {
            let (bytes, spans) = write_all(&records);
            let read: Vec<_> = TfRecordReader::new(Cursor::new(&bytes)).collect::<Result<_, _>>().unwrap();
            prop_assert_eq!(read.len(), records.len());
            for (((span, p), want), want_span) in read.iter().zip(&records).zip(&spans) {
                prop_assert_eq!(p, want);
                prop_assert_eq!(span, want_span);
            }
        }
    }
}
