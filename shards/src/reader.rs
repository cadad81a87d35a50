//! Reading a shard set: [`ShardSet`] opens the index and reads any one window (decoding only
//! that window's `T` frames: the H.264 packets of its phase stream from the key frame before
//! it, or its `T` JPEGs in a JPEG shard set), [`WindowReader`] streams decoded windows in the epoch order with
//! prefetch threads and gives the [`Position`] to resume from.

use std::fs::File;
use std::ops::Range;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;

use bytes::Bytes;
use wamdata_manifests::action_space::ACTION_DIM;

use crate::block::{signal_range, storage_index};
use crate::config::FrameCodecConfig;
use crate::error::{ErrorKind, ShardError};
use crate::index::{
    FORMAT, FORMAT_VERSION, INDEX_JSON, INDEX_PARQUET, SHARD_HEADER_LEN, SHARD_MAGIC,
    SegmentRecord, ShardSetIndex, read_segments,
};
use crate::order::{EpochOrder, Position, RemainderPolicy, ShardSpec, WindowRef};

/// Where a window comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    /// Episode.
    pub episode_id: String,
    /// Source.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Embodiment.
    pub embodiment: String,
    /// The stored segment `[start, end)` (episode frames, target grid).
    pub segment: (u64, u64),
    /// The episode frame of the window's first frame.
    pub start: u64,
    /// The segment's row in `index.parquet`.
    pub segment_row: usize,
    /// The window in the epoch order's terms.
    pub window: WindowRef,
}

/// One decoded clip window.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// `T × height × width × 3` canvas pixels (RGB, uint8).
    pub frames: Vec<u8>,
    /// T.
    pub n_frames: usize,
    /// Canvas height.
    pub height: usize,
    /// Canvas width.
    pub width: usize,
    /// `H × 80` actions (physical units, masked slots 0).
    pub actions: Vec<f32>,
    /// `H × 80` action validity (0/1).
    pub action_mask: Vec<u8>,
    /// The 80-D state at the window's first frame.
    pub state: Vec<f32>,
    /// Its validity (0/1).
    pub state_mask: Vec<u8>,
    /// The language instruction.
    pub language: String,
    /// Where it comes from.
    pub provenance: Provenance,
}

/// An opened shard set.
#[derive(Debug)]
pub struct ShardSet {
    root: PathBuf,
    index: ShardSetIndex,
    segments: Vec<SegmentRecord>,
    by_shard: Vec<Range<usize>>,
    files: Vec<OnceLock<Result<File, ShardError>>>,
}

fn read_file(p: &Path) -> Result<Vec<u8>, ShardError> {
    std::fs::read(p).map_err(|e| {
        ShardError::caused(p.display().to_string(), ErrorKind::Io, "cannot read it", e)
    })
}

/// Checks `index.json`'s bytes against the size and BLAKE3 the set's `wamdata.json`
/// (`manifest`, its bytes, when the set has one) records for it (`shard` writes both). The index
/// carries the statistics the trainer normalises with and the checksums of every other file,
/// so an edit or a flipped byte in it must be refused by every reader. A set without
/// `wamdata.json`, or whose manifest does not list `index.json` (written before it did, or by
/// hand), is read as it is. `index_file` and `manifest_file` name the two in errors.
pub fn check_index_digest(
    index: &[u8],
    manifest: Option<&[u8]>,
    index_file: &str,
    manifest_file: &str,
) -> Result<(), ShardError> {
    use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactManifest, digest};
    let Some(manifest) = manifest else {
        return Ok(());
    };
    let manifest = ArtifactManifest::from_json_bytes(manifest, manifest_file)
        .map_err(|e| ShardError::new(manifest_file, e.to_string()))?;
    let Some(rec) = manifest.outputs.iter().find(|o| o.path == INDEX_JSON) else {
        return Ok(());
    };
    let d = digest(index);
    if rec.bytes != index.len() as u64 || rec.blake3 != d {
        return Err(ShardError::new(
            index_file,
            format!(
                "{} bytes, BLAKE3 {d}; {ARTIFACT_FILE} records {} bytes, BLAKE3 {} (the index \
                 was edited or corrupted after the set was written)",
                index.len(),
                rec.bytes,
                rec.blake3
            ),
        ));
    }
    Ok(())
}

/// Reads and checks `index.json` of the shard set at `root`: its bytes against the digest the
/// set's `wamdata.json` records for it, its format and version, and that every file it names
/// is a plain relative path inside the set.
pub fn read_index(root: &Path) -> Result<ShardSetIndex, ShardError> {
    let p = root.join(INDEX_JSON);
    let ps = p.display().to_string();
    let bytes = read_file(&p)?;
    let m = root.join(wamdata_manifests::artifact::ARTIFACT_FILE);
    let manifest = match std::fs::read(&m) {
        Ok(b) => Some(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            return Err(ShardError::caused(
                m.display().to_string(),
                ErrorKind::Io,
                "cannot read it",
                e,
            ));
        }
    };
    check_index_digest(&bytes, manifest.as_deref(), &ps, &m.display().to_string())?;
    let index: ShardSetIndex = serde_json::from_slice(&bytes)
        .map_err(|e| ShardError::caused(&ps, ErrorKind::Json, "not a shard-set index", e))?;
    if index.format != FORMAT {
        return Err(ShardError::new(
            &ps,
            format!("format is '{}', expected '{FORMAT}'", index.format),
        ));
    }
    if index.format_version > FORMAT_VERSION {
        return Err(ShardError::new(
            &ps,
            format!(
                "format_version {} is newer than this build reads ({FORMAT_VERSION}); upgrade wamdata",
                index.format_version
            ),
        ));
    }
    for file in index
        .shards
        .iter()
        .map(|s| s.file.as_str())
        .chain([index.segments.file.as_str()])
    {
        let plain = !file.is_empty()
            && Path::new(file)
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
        if !plain {
            return Err(ShardError::new(
                &ps,
                format!(
                    "file '{file}' is not a relative path inside the shard set ('..', absolute \
                     and empty paths are refused)"
                ),
            ));
        }
    }
    Ok(index)
}

/// The most bytes one decoded window may take (`T × width × height × 3`): a bound against a
/// corrupt `index.json` (the recipe's 33 × 384 × 320 × 3 is 12 MiB).
pub const MAX_WINDOW_BYTES: u64 = 1 << 28;

/// The largest clip length, video stride and action horizon accepted from `index.json`.
pub const MAX_GEOMETRY_VALUE: u32 = 4096;

/// Checks the values of `index.json` the reader computes sizes and offsets from: the geometry
/// (every stride positive, nothing absurd), the canvas, the phases, the vector width.
fn check_index(index: &ShardSetIndex, file: &str) -> Result<(), ShardError> {
    let bad = |m: String| ShardError::new(file, m);
    let g = &index.geometry;
    g.validate().map_err(|m| bad(format!("geometry: {m}")))?;
    for (name, v) in [
        ("frames", g.frames),
        ("video_stride", g.video_stride),
        ("window_stride", g.window_stride),
        ("action_horizon", g.action_horizon),
        ("action_stride", g.action_stride),
    ] {
        if v > MAX_GEOMETRY_VALUE {
            return Err(bad(format!(
                "geometry.{name} {v} is beyond the bound of {MAX_GEOMETRY_VALUE}"
            )));
        }
    }
    let (w, h) = (index.canvas.width, index.canvas.height);
    let max = wamdata_media::video::MAX_DIMENSION;
    if !(1..=max).contains(&w) || !(1..=max).contains(&h) {
        return Err(bad(format!(
            "canvas {w}x{h} is outside 1..={max} on a side"
        )));
    }
    let window = u64::from(g.frames) * u64::from(w) * u64::from(h) * 3;
    if window > MAX_WINDOW_BYTES {
        return Err(bad(format!(
            "a window of {} frames of {w}x{h} takes {window} bytes, beyond the bound of \
             {MAX_WINDOW_BYTES}",
            g.frames
        )));
    }
    let phases = index.frame_phases;
    if phases == 0 || phases > g.video_stride.max(1) {
        return Err(bad(format!(
            "frame_phases {phases} is outside 1..={} (the video stride)",
            g.video_stride.max(1)
        )));
    }
    if let FrameCodecConfig::H264 { gop, .. } = &index.frame_codec
        && !(1..=MAX_GEOMETRY_VALUE).contains(gop)
    {
        return Err(bad(format!(
            "frame_codec.gop {gop} is outside 1..={MAX_GEOMETRY_VALUE}"
        )));
    }
    if index.action_dim as usize != ACTION_DIM {
        return Err(bad(format!(
            "action_dim {} is not {ACTION_DIM}",
            index.action_dim
        )));
    }
    Ok(())
}

/// Where a segment's block, as the index records it, does not fit its shard file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
enum BlockError {
    /// The block is not inside the file.
    #[error("block {offset}+{bytes} lies outside the shard's {shard_bytes} bytes")]
    Outside {
        offset: u64,
        bytes: u64,
        shard_bytes: u64,
    },
    /// The frame table is larger than the block.
    #[error("the frame table of {n_frames} frames does not fit the block of {bytes} bytes")]
    Table { n_frames: u64, bytes: u64 },
    /// The signal arrays are not inside the block.
    #[error(
        "the signal arrays at {offset} for {n_frames} frames lie outside the block {start}..{end}"
    )]
    Signals {
        offset: u64,
        n_frames: u64,
        start: u64,
        end: u64,
    },
}

/// Checks that a segment's block, frame table and signal arrays lie inside its shard file of
/// `shard_bytes` bytes (so no length read from the index is allocated beyond the file).
fn check_block(r: &SegmentRecord, shard_bytes: u64) -> Result<(), BlockError> {
    let end = r
        .block_offset
        .checked_add(r.block_bytes)
        .filter(|&e| r.block_offset >= SHARD_HEADER_LEN && e <= shard_bytes)
        .ok_or(BlockError::Outside {
            offset: r.block_offset,
            bytes: r.block_bytes,
            shard_bytes,
        })?;
    let table = r
        .n_frames
        .checked_add(1)
        .and_then(|n| n.checked_mul(8))
        .filter(|&t| t <= r.block_bytes)
        .ok_or(BlockError::Table {
            n_frames: r.n_frames,
            bytes: r.block_bytes,
        })?;
    let signals = r
        .n_frames
        .checked_mul(crate::block::SIGNAL_BYTES_PER_FRAME as u64)
        .and_then(|b| r.signals_offset.checked_add(b))
        .filter(|&e| r.signals_offset >= r.block_offset + table && e <= end)
        .ok_or(BlockError::Signals {
            offset: r.signals_offset,
            n_frames: r.n_frames,
            start: r.block_offset,
            end,
        })?;
    let _ = signals;
    Ok(())
}

impl ShardSet {
    /// Opens the shard set at `root`: reads `index.json` and `index.parquet` (checking the
    /// latter's digest) and checks that segments, shards and window counts agree. Shard files
    /// are opened on first use.
    pub fn open(root: &Path) -> Result<ShardSet, ShardError> {
        let index = read_index(root)?;
        check_index(&index, &root.join(INDEX_JSON).display().to_string())?;
        let pq = root.join(INDEX_PARQUET);
        let pqs = pq.display().to_string();
        let bytes = read_file(&pq)?;
        let d = blake3::hash(&bytes).to_hex().to_string();
        if d != index.segments.blake3 {
            return Err(ShardError::new(
                &pqs,
                format!(
                    "checksum mismatch: BLAKE3 {d}, index.json records {}",
                    index.segments.blake3
                ),
            ));
        }
        let segments = read_segments(Bytes::from(bytes), &pqs)
            .map_err(|e| ShardError::new(&pqs, e.to_string()))?;
        let n = index.shards.len();
        let mut by_shard = vec![0..0; n];
        let bad = |row: usize, m: String| ShardError::new(&pqs, format!("row {row}: {m}"));
        let mut i = 0;
        for (s, entry) in index.shards.iter().enumerate() {
            let start = i;
            let mut windows = 0;
            while i < segments.len() && segments[i].shard as usize == s {
                let r = &segments[i];
                if r.segment_in_shard as usize != i - start || r.first_window != windows {
                    return Err(bad(i, "segments are not in shard order".into()));
                }
                if r.n_frames != r.end.saturating_sub(r.start)
                    || index.geometry.windows_in(r.n_frames) != r.n_windows
                {
                    return Err(bad(
                        i,
                        format!(
                            "episode {}: {} frames and {} windows do not match the geometry",
                            r.episode_id, r.n_frames, r.n_windows
                        ),
                    ));
                }
                check_block(r, entry.bytes).map_err(|m| {
                    bad(
                        i,
                        format!("episode {}: {m} (shard {})", r.episode_id, entry.file),
                    )
                })?;
                windows = windows
                    .checked_add(r.n_windows)
                    .ok_or_else(|| bad(i, "the window count overflows".into()))?;
                i += 1;
            }
            if windows != entry.n_windows {
                return Err(ShardError::new(
                    &pqs,
                    format!(
                        "{}: its segments hold {windows} windows, index.json says {}",
                        entry.file, entry.n_windows
                    ),
                ));
            }
            by_shard[s] = start..i;
        }
        if i != segments.len() {
            return Err(bad(i, "names a shard index.json does not list".into()));
        }
        Ok(ShardSet {
            root: root.to_path_buf(),
            files: (0..n).map(|_| OnceLock::new()).collect(),
            index,
            segments,
            by_shard,
        })
    }

    /// The index.
    pub fn index(&self) -> &ShardSetIndex {
        &self.index
    }

    /// The segment rows, in `index.parquet` order.
    pub fn segments(&self) -> &[SegmentRecord] {
        &self.segments
    }

    /// The shard set's directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The epoch order's view of the set: per shard its window count and source index.
    pub fn shard_specs(&self) -> Vec<ShardSpec> {
        self.index
            .shards
            .iter()
            .map(|s| ShardSpec {
                n_windows: s.n_windows,
                source: u16::try_from(
                    self.index
                        .sources
                        .iter()
                        .position(|x| x.source == s.source)
                        .unwrap_or(0),
                )
                .unwrap_or(u16::MAX),
            })
            .collect()
    }

    /// The epoch order of `(seed, epoch)` over this set.
    pub fn order(&self, seed: u64, epoch: u64) -> Result<EpochOrder, ShardError> {
        EpochOrder::new(seed, epoch, &self.shard_specs()).map_err(|e| {
            ShardError::caused(
                self.root.display().to_string(),
                ErrorKind::Order,
                "cannot build the epoch order",
                e,
            )
        })
    }

    /// The segment row and the window's index inside it.
    pub(crate) fn locate(&self, w: WindowRef) -> Result<(usize, u64), ShardError> {
        let range = self
            .by_shard
            .get(w.shard as usize)
            .cloned()
            .ok_or_else(|| {
                ShardError::new(
                    self.root.display().to_string(),
                    format!("shard {} is not in the set", w.shard),
                )
            })?;
        let rows = &self.segments[range.clone()];
        let k = rows.partition_point(|r| r.first_window <= w.local);
        let row = k.checked_sub(1).map(|k| range.start + k);
        match row {
            Some(row)
                if w.local < self.segments[row].first_window + self.segments[row].n_windows =>
            {
                Ok((row, w.local - self.segments[row].first_window))
            }
            _ => Err(ShardError::new(
                self.root.display().to_string(),
                format!("shard {} has no window {}", w.shard, w.local),
            )),
        }
    }

    fn file(&self, shard: usize) -> Result<&File, ShardError> {
        let path = self.root.join(&self.index.shards[shard].file);
        let f = self.files[shard].get_or_init(|| {
            let file = path.display().to_string();
            let io = |what: &str, e| ShardError::caused(&file, ErrorKind::Io, what, e);
            let f = File::open(&path).map_err(|e| io("cannot open it", e))?;
            let mut header = [0u8; SHARD_HEADER_LEN as usize];
            f.read_exact_at(&mut header, 0)
                .map_err(|e| io("cannot read the header", e))?;
            if &header[..8] != SHARD_MAGIC {
                return Err(ShardError::new(&file, "not a wamdata shard (bad magic)"));
            }
            let len = f
                .metadata()
                .map_err(|e| io("cannot read its size", e))?
                .len();
            if len != self.index.shards[shard].bytes {
                return Err(ShardError::new(
                    &file,
                    format!(
                        "the file holds {len} bytes, index.json records {} (truncated or \
                         replaced? run wamdata shard verify)",
                        self.index.shards[shard].bytes
                    ),
                ));
            }
            Ok(f)
        });
        f.as_ref().map_err(Clone::clone)
    }

    fn read_at(&self, shard: usize, off: u64, len: u64) -> Result<Vec<u8>, ShardError> {
        let f = self.file(shard)?;
        // never allocate beyond the file (its size was checked against index.json on opening)
        let size = self.index.shards[shard].bytes;
        if off.checked_add(len).is_none_or(|end| end > size) {
            return Err(ShardError::new(
                self.root
                    .join(&self.index.shards[shard].file)
                    .display()
                    .to_string(),
                format!("{len} bytes at {off} lie beyond the file's {size} bytes"),
            ));
        }
        let mut buf = vec![0u8; len as usize];
        f.read_exact_at(&mut buf, off).map_err(|e| {
            ShardError::new(
                self.root
                    .join(&self.index.shards[shard].file)
                    .display()
                    .to_string(),
                format!("reading {len} bytes at {off}: {e} (truncated? run wamdata shard verify)"),
            )
        })?;
        Ok(buf)
    }

    /// Reads and decodes one window: its `T` frames (and nothing else of the segment's video),
    /// its `H` action steps with masks, its state, language and provenance.
    pub fn read_window(&self, w: WindowRef) -> Result<Window, ShardError> {
        let (row, j) = self.locate(w)?;
        let r = &self.segments[row];
        let g = &self.index.geometry;
        let shard = r.shard as usize;
        let shard_path = || {
            self.root
                .join(&self.index.shards[shard].file)
                .display()
                .to_string()
        };
        let bad = |m: String| ShardError::episode(shard_path(), &r.episode_id, m);
        let start = j * u64::from(g.window_stride);
        let n = r.n_frames;
        let table = self.read_at(shard, r.block_offset, (n + 1) * 8)?;
        let off = |i: u64| -> u64 {
            let i = i as usize * 8;
            u64::from_le_bytes(table[i..i + 8].try_into().unwrap_or([0; 8]))
        };
        let (cw, ch) = (
            self.index.canvas.width as usize,
            self.index.canvas.height as usize,
        );
        let t = g.frames as usize;
        let mut frames = Vec::with_capacity(t * cw * ch * 3);
        let phases = u64::from(self.index.frame_phases.max(1));
        let vs = u64::from(g.video_stride);
        match &self.index.frame_codec {
            FrameCodecConfig::Jpeg { .. } => {
                for i in 0..g.frames {
                    let f = start + u64::from(i) * vs;
                    let si = storage_index(n, phases, f);
                    let (a, b) = (off(si), off(si + 1));
                    if b < a || b > r.block_bytes {
                        return Err(bad(format!("frame table entry {si} is out of the block")));
                    }
                    let jpeg = self.read_at(shard, r.block_offset + a, b - a)?;
                    let (jw, jh, rgb) = wamdata_media::jpeg::decode_jpeg(&jpeg)
                        .map_err(|e| bad(format!("frame {}: {e}", r.start + f)))?;
                    if jw as usize != cw || jh as usize != ch {
                        return Err(bad(format!(
                            "frame {} is {jw}x{jh}, the canvas is {cw}x{ch}",
                            r.start + f
                        )));
                    }
                    frames.extend_from_slice(&rgb);
                }
            }
            FrameCodecConfig::H264 { gop, .. } => {
                if phases != vs {
                    return Err(bad(format!(
                        "frame_phases {phases} differs from the video stride {vs}"
                    )));
                }
                // The window lies in one phase stream: decode from the keyframe at or before
                // its first frame to its last.
                let p = start % phases;
                let q0 = start / phases;
                let qk = q0 - q0 % u64::from(*gop);
                let first = storage_index(n, phases, p + qk * phases);
                let last = storage_index(n, phases, p + (q0 + u64::from(g.frames) - 1) * phases);
                let (a, b) = (off(first), off(last + 1));
                if b < a || b > r.block_bytes {
                    return Err(bad(format!(
                        "frame table entries {first}..={last} are out of the block"
                    )));
                }
                let run = self.read_at(shard, r.block_offset + a, b - a)?;
                let mut packets = Vec::with_capacity((last - first + 1) as usize);
                for si in first..=last {
                    let (x, y) = (off(si) - a, off(si + 1) - a);
                    if y < x || y > run.len() as u64 {
                        return Err(bad(format!("frame table entry {si} is out of order")));
                    }
                    packets.push(&run[x as usize..y as usize]);
                }
                crate::h264::decode_run(
                    &packets,
                    (q0 - qk) as usize,
                    cw as u32,
                    ch as u32,
                    &mut frames,
                )
                .map_err(|m| bad(format!("frames from {}: {m}", r.start + start)))?;
            }
        }
        let h = u64::from(g.action_horizon);
        let stride = u64::from(g.action_stride);
        let span = (h - 1) * stride + 1;
        let sig = |array: u8, a: u64, b: u64| -> Result<Vec<u8>, ShardError> {
            let rg = signal_range(n, array, a, b);
            self.read_at(shard, r.signals_offset + rg.start, rg.end - rg.start)
        };
        let f32s = |b: &[u8]| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let act_raw = f32s(&sig(0, start, start + span)?);
        let am_raw = sig(2, start, start + span)?;
        let mut actions = Vec::with_capacity(h as usize * ACTION_DIM);
        let mut action_mask = Vec::with_capacity(h as usize * ACTION_DIM);
        for k in 0..h {
            let row = (k * stride) as usize * ACTION_DIM;
            actions.extend_from_slice(&act_raw[row..row + ACTION_DIM]);
            action_mask.extend_from_slice(&am_raw[row..row + ACTION_DIM]);
        }
        let state = f32s(&sig(1, start, start + 1)?);
        let state_mask = sig(3, start, start + 1)?;
        Ok(Window {
            frames,
            n_frames: t,
            height: ch,
            width: cw,
            actions,
            action_mask,
            state,
            state_mask,
            language: r.language.clone(),
            provenance: Provenance {
                episode_id: r.episode_id.clone(),
                source: r.source.clone(),
                sub_dataset: r.sub_dataset.clone(),
                embodiment: r.embodiment.clone(),
                segment: (r.start, r.end),
                start: r.start + start,
                segment_row: row,
                window: w,
            },
        })
    }
}

/// How a [`WindowReader`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReaderConfig {
    /// The order's seed.
    pub seed: u64,
    /// The epoch.
    pub epoch: u64,
    /// Decoding threads (at least 1).
    pub threads: usize,
    /// Decoded windows each thread may hold ahead of the consumer (at least 1).
    pub prefetch: usize,
    /// `Some((rank, n_ranks, policy))` reads only that rank's slice of the epoch.
    pub rank: Option<(u32, u32, RemainderPolicy)>,
}

impl Default for ReaderConfig {
    fn default() -> Self {
        ReaderConfig {
            seed: 0,
            epoch: 0,
            threads: 2,
            prefetch: 4,
            rank: None,
        }
    }
}

/// A decoded window and where it sits in the epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Its index in the epoch order.
    pub index: u64,
    /// The window.
    pub window: Window,
}

/// Streams decoded windows of one epoch (or one rank's slice) in the order, decoding ahead on
/// worker threads; [`position`](WindowReader::position) is the position of the next window it
/// will yield, so resuming from it yields exactly the rest of the sequence.
pub struct WindowReader {
    order: Arc<EpochOrder>,
    next: u64,
    end: u64,
    turn: usize,
    rx: Vec<Receiver<Result<Sample, ShardError>>>,
    stop: Arc<AtomicBool>,
    workers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for WindowReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WindowReader")
            .field("next", &self.next)
            .field("end", &self.end)
            .finish_non_exhaustive()
    }
}

impl WindowReader {
    /// Reads from the start of the epoch (or of the rank's slice).
    pub fn new(set: Arc<ShardSet>, cfg: ReaderConfig) -> Result<WindowReader, ShardError> {
        Self::start(set, cfg, None)
    }

    /// Resumes at `pos` (refused for another seed, epoch or shard set, or outside the rank's
    /// slice).
    pub fn resume(
        set: Arc<ShardSet>,
        cfg: ReaderConfig,
        pos: &Position,
    ) -> Result<WindowReader, ShardError> {
        Self::start(set, cfg, Some(pos))
    }

    fn start(
        set: Arc<ShardSet>,
        cfg: ReaderConfig,
        pos: Option<&Position>,
    ) -> Result<WindowReader, ShardError> {
        let root = set.root().display().to_string();
        let oerr = |e: crate::order::OrderError| {
            ShardError::caused(
                &root,
                ErrorKind::Order,
                "cannot start reading the epoch order",
                e,
            )
        };
        let order = Arc::new(set.order(cfg.seed, cfg.epoch)?);
        let range = match cfg.rank {
            Some((r, n, policy)) => order.rank_slice(r, n, policy).map_err(oerr)?.range(),
            None => 0..order.len(),
        };
        let from = match pos {
            Some(p) => {
                let k = order.check_position(p).map_err(oerr)?;
                if !(range.start..=range.end).contains(&k) {
                    return Err(ShardError::new(
                        &root,
                        format!(
                            "position {k} is outside this rank's slice {}..{}",
                            range.start, range.end
                        ),
                    ));
                }
                k
            }
            None => range.start,
        };
        let threads = cfg.threads.max(1);
        let stop = Arc::new(AtomicBool::new(false));
        let mut rx = Vec::new();
        let mut workers = Vec::new();
        for t in 0..threads {
            let (tx, r): (SyncSender<Result<Sample, ShardError>>, _) =
                sync_channel(cfg.prefetch.max(1));
            rx.push(r);
            let (set, order, stop) = (set.clone(), order.clone(), stop.clone());
            let end = range.end;
            workers.push(std::thread::spawn(move || {
                let mut k = from + t as u64;
                while k < end && !stop.load(Ordering::Relaxed) {
                    let item = order
                        .window_at(k)
                        .map_err(|e| {
                            ShardError::caused(
                                set.root().display().to_string(),
                                ErrorKind::Order,
                                "cannot look up a window of the epoch order",
                                e,
                            )
                        })
                        .and_then(|w| set.read_window(w))
                        .map(|window| Sample { index: k, window });
                    if tx.send(item).is_err() {
                        return;
                    }
                    k += threads as u64;
                }
            }));
        }
        Ok(WindowReader {
            order,
            next: from,
            end: range.end,
            turn: 0,
            rx,
            stop,
            workers,
        })
    }

    /// The position of the next window this reader yields (the end of its range once done).
    pub fn position(&self) -> Position {
        self.order.position(self.next)
    }

    /// Windows left to yield.
    pub fn remaining(&self) -> u64 {
        self.end - self.next
    }
}

impl Iterator for WindowReader {
    type Item = Result<Sample, ShardError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.end {
            return None;
        }
        let item = self.rx[self.turn].recv().ok()?;
        self.turn = (self.turn + 1) % self.rx.len();
        self.next += 1;
        Some(item)
    }
}

impl Drop for WindowReader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rx.clear();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}
