//! The record framing of an MCAP file, followed as its bytes are fed to the `mcap` crate's
//! linear readers (`LinearReader`, `MessageReader`), so that two kinds of damage are caught
//! before the crate sees them, with their place in the file:
//!
//! - **a record inside an uncompressed chunk that runs past the chunk's end** (a corrupt length).
//!   mcap 0.26 subtracts the record's length from the chunk's remaining bytes without a check
//!   (`compressed_remaining -= 9 + len` in `sans_io::linear_reader`). With overflow checks (dev
//!   builds) that panics; in release it wraps to about 2^64, and the reader then yields that
//!   record with the bytes that follow the chunk as its data, reads the following file records
//!   (message indexes, later chunks, the summary) as if they were inside the chunk, never checks
//!   the chunk's CRC, loses the messages of every later chunk, and ends with "unexpected end of
//!   file" (or whatever the misaligned bytes parse as). [`Framing::feed`] hands mcap only the
//!   bytes before such a record and keeps the error, so the messages before the damage are read
//!   and the error names the record and its chunk.
//! - **where a cut file ends**: mcap says only "MCAP file ended in the middle of a record";
//!   [`Framing::at_eof`] says which record or chunk, its offset, its declared length and the
//!   bytes present ([`BagErrorKind::Truncated`]).
//!
//! Compressed chunks are passed over (their records are bounded by mcap against the declared
//! uncompressed size). Where the framing is not what mcap reads either (a chunk header longer
//! than its record, compressed data longer than the chunk), the follower stops and leaves the
//! error to mcap.

use std::collections::VecDeque;

use super::{BagError, BagErrorKind, Location};

/// Opcode + length prefix of every MCAP record.
const PREFIX: usize = 9;
/// A chunk's header up to and including its compression name's length.
const CHUNK_FIXED: usize = 32;
/// A chunk's header without the compression name.
const CHUNK_HEADER_MIN: u64 = 40;
const OP_CHUNK: u8 = 0x06;
const OP_FOOTER: u8 = 0x02;
/// The chunk CRCs kept to name the chunk of a CRC error (the most recent ones).
const CHUNKS_KEPT: usize = 4096;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// The 8-byte magic.
    Magic,
    /// A top-level record's opcode and length.
    Top,
    /// A chunk's start/end time, uncompressed size, CRC and compression-name length.
    ChunkFixed { at: u64, len: u64 },
    /// A chunk's compressed size (after its compression name).
    ChunkSize { at: u64, len: u64, name_len: u64 },
    /// The records of an uncompressed chunk: `left` bytes of them, then `padding`.
    Inner {
        chunk_at: u64,
        left: u64,
        padding: u64,
    },
    /// The end magic after the footer.
    EndMagic,
    /// The end magic was read: nothing more is followed.
    End,
    /// The framing is one mcap rejects itself: nothing more is followed.
    Unfollowed,
}

/// Follows the framing of one MCAP file fed from its start (see the module docs).
#[derive(Debug)]
pub(crate) struct Framing {
    /// The offset of the next byte fed.
    at: u64,
    state: State,
    /// A fixed-size header being gathered.
    acc: [u8; CHUNK_FIXED],
    acc_len: usize,
    /// Bytes to pass over before the state's next header.
    skip: u64,
    /// The top-level record being read: offset, declared length with its prefix, a chunk?
    record: Option<(u64, u64, bool)>,
    /// `(offset, stored CRC)` of the latest chunks.
    chunks: VecDeque<(u64, u32)>,
    /// The damage found, and the offset from which nothing may be handed to mcap.
    fault: Option<(u64, BagError)>,
}

impl Default for Framing {
    fn default() -> Self {
        Framing::new()
    }
}

impl Framing {
    pub(crate) fn new() -> Framing {
        Framing {
            at: 0,
            state: State::Magic,
            acc: [0; CHUNK_FIXED],
            acc_len: 0,
            skip: 0,
            record: None,
            chunks: VecDeque::new(),
            fault: None,
        }
    }

    /// The damage found so far (mcap must not be given the bytes from its offset on).
    pub(crate) fn fault(&self) -> Option<&BagError> {
        self.fault.as_ref().map(|(_, e)| e)
    }

    /// Follows `data`, the next bytes of the file, and returns how many of them may be handed
    /// to mcap: all of them, or those before a record that runs past its chunk (then
    /// [`Framing::fault`] is set; 0 when the record started in an earlier block).
    pub(crate) fn feed(&mut self, data: &[u8]) -> usize {
        let block_start = self.at;
        if let Some((from, _)) = &self.fault {
            return usize::try_from(from.saturating_sub(block_start))
                .unwrap_or(usize::MAX)
                .min(data.len());
        }
        let mut i = 0;
        while i < data.len() {
            if matches!(self.state, State::End | State::Unfollowed) {
                self.at += (data.len() - i) as u64;
                return data.len();
            }
            if self.skip > 0 {
                let k = self.skip.min((data.len() - i) as u64);
                i += k as usize;
                self.at += k;
                self.skip -= k;
                self.settle();
                continue;
            }
            let need = match self.state {
                State::Magic | State::EndMagic => 8,
                State::Top => PREFIX,
                State::ChunkFixed { .. } => CHUNK_FIXED,
                State::ChunkSize { .. } => 8,
                State::Inner { chunk_at, left, .. } => {
                    if left == 0 {
                        self.settle();
                        continue;
                    }
                    if left < PREFIX as u64 && self.acc_len == 0 {
                        let e = BagError::new(
                            Location::Byte(self.at),
                            BagErrorKind::RecordPastChunk {
                                chunk_at,
                                len: PREFIX as u64,
                                left,
                            },
                        );
                        self.fault = Some((self.at, e));
                        return i;
                    }
                    PREFIX
                }
                State::End | State::Unfollowed => unreachable!("returned above"),
            };
            let k = (need - self.acc_len).min(data.len() - i);
            self.acc[self.acc_len..self.acc_len + k].copy_from_slice(&data[i..i + k]);
            self.acc_len += k;
            i += k;
            self.at += k as u64;
            if self.acc_len < need {
                break;
            }
            self.acc_len = 0;
            self.step();
            self.settle();
            if let Some((from, _)) = &self.fault {
                return usize::try_from(from.saturating_sub(block_start))
                    .unwrap_or(usize::MAX)
                    .min(data.len());
            }
        }
        data.len()
    }

    /// At the end of an uncompressed chunk's records: on to its padding and the next record.
    fn settle(&mut self) {
        if self.skip == 0
            && let State::Inner {
                left: 0, padding, ..
            } = self.state
        {
            self.state = State::Top;
            self.skip = padding;
        }
    }

    fn u64_at(&self, i: usize) -> u64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&self.acc[i..i + 8]);
        u64::from_le_bytes(b)
    }

    fn u32_at(&self, i: usize) -> u32 {
        let mut b = [0u8; 4];
        b.copy_from_slice(&self.acc[i..i + 4]);
        u32::from_le_bytes(b)
    }

    /// Acts on a complete header in `acc`.
    fn step(&mut self) {
        match self.state {
            State::Magic => self.state = State::Top,
            State::Top => {
                let op = self.acc[0];
                let len = self.u64_at(1);
                let at = self.at - PREFIX as u64;
                self.record = Some((at, len.saturating_add(PREFIX as u64), op == OP_CHUNK));
                match op {
                    OP_CHUNK if len < CHUNK_HEADER_MIN => self.state = State::Unfollowed,
                    OP_CHUNK => self.state = State::ChunkFixed { at, len },
                    OP_FOOTER => {
                        self.skip = len;
                        self.state = State::EndMagic;
                    }
                    _ => self.skip = len,
                }
            }
            State::ChunkFixed { at, len } => {
                let crc = self.u32_at(24);
                let name_len = u64::from(self.u32_at(28));
                if CHUNK_HEADER_MIN + name_len > len {
                    self.state = State::Unfollowed;
                    return;
                }
                if self.chunks.len() == CHUNKS_KEPT {
                    self.chunks.pop_front();
                }
                self.chunks.push_back((at, crc));
                self.skip = name_len;
                self.state = State::ChunkSize { at, len, name_len };
            }
            State::ChunkSize { at, len, name_len } => {
                let size = self.u64_at(0);
                let data_len = len - CHUNK_HEADER_MIN - name_len;
                let Some(padding) = data_len.checked_sub(size) else {
                    self.state = State::Unfollowed;
                    return;
                };
                if name_len > 0 {
                    // compressed: mcap bounds the records by the uncompressed size
                    self.skip = data_len;
                    self.state = State::Top;
                } else {
                    self.state = State::Inner {
                        chunk_at: at,
                        left: size,
                        padding,
                    };
                }
            }
            State::Inner {
                chunk_at,
                left,
                padding,
            } => {
                let len = self.u64_at(1);
                let at = self.at - PREFIX as u64;
                if len > left - PREFIX as u64 {
                    let e = BagError::new(
                        Location::Byte(at),
                        BagErrorKind::RecordPastChunk {
                            chunk_at,
                            len: len.saturating_add(PREFIX as u64),
                            left,
                        },
                    );
                    self.fault = Some((at, e));
                    return;
                }
                self.skip = len;
                self.state = State::Inner {
                    chunk_at,
                    left: left - PREFIX as u64 - len,
                    padding,
                };
            }
            State::EndMagic => self.state = State::End,
            State::End | State::Unfollowed => {}
        }
    }

    /// The file ended after the bytes fed: the truncation, when it ends inside the framing
    /// (before the end magic). `None` when the file is complete, or the framing was left to
    /// mcap.
    pub(crate) fn at_eof(&self) -> Option<BagError> {
        let truncated = |at: u64, what: &'static str, needed: u64, got: u64| {
            Some(BagError::new(
                Location::Byte(at),
                BagErrorKind::Truncated { what, needed, got },
            ))
        };
        let in_record = || {
            let (at, len, chunk) = self.record?;
            let what = if chunk {
                "an MCAP chunk"
            } else {
                "an MCAP record"
            };
            truncated(at, what, len, self.at - at)
        };
        match self.state {
            State::End | State::Unfollowed => None,
            State::Magic => truncated(0, "the MCAP magic", 8, self.acc_len as u64),
            State::EndMagic if self.skip == 0 => truncated(
                self.at - self.acc_len as u64,
                "the MCAP end magic",
                8,
                self.acc_len as u64,
            ),
            State::Top if self.skip == 0 && self.acc_len > 0 => truncated(
                self.at - self.acc_len as u64,
                "an MCAP record's opcode and length",
                PREFIX as u64,
                self.acc_len as u64,
            ),
            State::Top if self.skip == 0 => truncated(
                self.at,
                "the MCAP footer record and end magic (the file ends between two records)",
                PREFIX as u64 + 20 + 8,
                0,
            ),
            _ => in_record(),
        }
    }

    /// The offset of the latest chunk whose stored CRC is `crc` (to place a CRC error).
    pub(crate) fn chunk_with_crc(&self, crc: u32) -> Option<u64> {
        self.chunks
            .iter()
            .rev()
            .find(|(_, c)| *c == crc)
            .map(|(at, _)| *at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![op];
        v.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v.extend_from_slice(body);
        v
    }

    /// An uncompressed chunk holding `records`, with `padding` bytes after them.
    fn chunk(records: &[u8], crc: u32, padding: usize) -> Vec<u8> {
        let mut body = Vec::new();
        body.extend_from_slice(&0u64.to_le_bytes()); // start
        body.extend_from_slice(&0u64.to_le_bytes()); // end
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(&crc.to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes()); // compression ""
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(records);
        body.extend(std::iter::repeat_n(0u8, padding));
        record(OP_CHUNK, &body)
    }

    fn file(parts: &[Vec<u8>]) -> Vec<u8> {
        let mut v = b"\x89MCAP0\r\n".to_vec();
        for p in parts {
            v.extend_from_slice(p);
        }
        v.extend(record(OP_FOOTER, &[0u8; 20]));
        v.extend_from_slice(b"\x89MCAP0\r\n");
        v
    }

    /// Feeds `bytes` in blocks of `step`; returns the bytes handed on.
    fn feed_all(f: &mut Framing, bytes: &[u8], step: usize) -> usize {
        let mut handed = 0;
        for block in bytes.chunks(step) {
            let n = f.feed(block);
            handed += n;
            if n < block.len() {
                break;
            }
        }
        handed
    }

    #[test]
    fn a_sound_file_is_handed_on_whole_in_any_blocks() {
        let inner = [record(0x05, &[1; 30]), record(0x05, &[2; 7])].concat();
        let bytes = file(&[
            record(0x01, b"header"),
            chunk(&inner, 7, 3),
            record(0x07, &[0; 12]),
        ]);
        for step in [1, 2, 5, 9, 64, 1 << 20] {
            let mut f = Framing::new();
            assert_eq!(feed_all(&mut f, &bytes, step), bytes.len(), "step {step}");
            assert!(f.fault().is_none());
            assert!(f.at_eof().is_none(), "step {step}: {:?}", f.at_eof());
            assert_eq!(f.chunk_with_crc(7), Some(8 + 15));
        }
    }

    #[test]
    fn a_record_past_its_chunk_stops_the_bytes_at_its_start() {
        let mut second = record(0x05, &[2; 7]);
        second[1] |= 0x40; // declares 71 bytes, 7 are left in the chunk
        let inner = [record(0x05, &[1; 30]), second].concat();
        let head = record(0x01, b"header");
        let bytes = file(&[head.clone(), chunk(&inner, 0, 0), record(0x07, &[0; 90])]);
        let bad_at = 8 + head.len() + PREFIX + 40 + 39;
        for step in [1, 3, 16, 1 << 20] {
            let mut f = Framing::new();
            // up to the record's start; its opcode-and-length bytes fed in earlier blocks were
            // handed on (a reader cannot act on less than all nine)
            let handed = feed_all(&mut f, &bytes, step);
            assert!(
                (bad_at..bad_at + PREFIX).contains(&handed),
                "step {step}: {handed}"
            );
            if step > bytes.len() {
                assert_eq!(handed, bad_at, "step {step}");
            }
            let e = f.fault().unwrap().to_string();
            assert!(
                e.contains(&format!("at byte {bad_at}"))
                    && e.contains("declares 80 bytes")
                    && e.contains("16 left"),
                "{e}"
            );
            // nothing more is handed on
            assert_eq!(f.feed(&bytes[bad_at..]), 0);
        }
        // a chunk whose last bytes are too few for a record's opcode and length
        let inner = [record(0x05, &[1; 30]), vec![0x05, 0, 0]].concat();
        let bytes = file(&[chunk(&inner, 0, 0)]);
        let mut f = Framing::new();
        assert_eq!(f.feed(&bytes), 8 + PREFIX + 40 + 39);
        assert!(f.fault().unwrap().to_string().contains("3 left"));
    }

    #[test]
    fn a_cut_file_names_the_record_it_ends_inside() {
        let inner = record(0x05, &[1; 300]);
        let bytes = file(&[record(0x01, b"header"), chunk(&inner, 0, 0)]);
        let chunk_at = 8 + 15;
        for (cut, want) in [
            (5, "the MCAP magic needs 8 bytes, 5 left"),
            (
                12,
                "an MCAP record's opcode and length needs 9 bytes, 4 left",
            ),
            (19, "an MCAP record needs 15 bytes, 11 left"),
            (
                chunk_at + 4,
                "an MCAP record's opcode and length needs 9 bytes, 4 left",
            ),
            (chunk_at + 100, "an MCAP chunk needs 358 bytes, 100 left"),
            (chunk_at + 358, "the MCAP footer record and end magic"),
            (bytes.len() - 3, "the MCAP end magic needs 8 bytes, 5 left"),
        ] {
            let mut f = Framing::new();
            assert_eq!(f.feed(&bytes[..cut]), cut);
            let e = f
                .at_eof()
                .unwrap_or_else(|| panic!("cut {cut}"))
                .to_string();
            assert!(e.contains(want), "cut {cut}: {e}");
        }
    }
}
