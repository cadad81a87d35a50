//! The shard-set index (docs/shard-format.md): `index.json` ([`ShardSetIndex`]: format version,
//! clip geometry, canvas layouts, frame codec, normalisation statistics, per-shard counts, sizes
//! and BLAKE3 checksums, the digest of the whole set) and `index.parquet` (one row per stored
//! segment, [`SegmentRecord`], sorted by shard then position in the shard). Both are readable by
//! pyarrow / `json` without our code; a window is (segment row, local window index).

use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, SchemaRef};
use bytes::Bytes;
use serde::{Deserialize, Serialize};
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::stats::{SlotStats, StatsConfig};
use wamdata_manifests::table::{self, TableError, TableErrorKind, TableSpec};

use crate::canvas::{CanvasConfig, Fit, Layout};
use crate::config::FrameCodecConfig;

/// `format` of `index.json`.
pub const FORMAT: &str = "wamdata.shards";
/// The shard-set format version (index.json, index.parquet and the shard files together).
pub const FORMAT_VERSION: u32 = 1;
/// The index sidecar.
pub const INDEX_JSON: &str = "index.json";
/// The segment table.
pub const INDEX_PARQUET: &str = "index.parquet";
/// The folder of the shard files inside a shard set.
pub const SHARD_DIR: &str = "shards";
/// Identity of the segment table.
pub const SEGMENTS_TABLE: TableSpec = TableSpec {
    name: "shard_segments",
    version: 1,
};
/// First 8 bytes of every shard file.
pub const SHARD_MAGIC: &[u8; 8] = b"WAMSHRD1";
/// Shard header: the magic, then the format version as u32 LE, then 4 zero bytes.
pub const SHARD_HEADER_LEN: u64 = 16;

/// The canvas as recorded: size, fit, and every layout's rectangles.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanvasSpec {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// How views are fitted.
    pub fit: Fit,
    /// The layouts a segment row can name.
    pub layouts: Vec<Layout>,
}

impl CanvasSpec {
    /// The record of a canvas configuration.
    pub fn of(c: &CanvasConfig) -> CanvasSpec {
        CanvasSpec {
            width: c.width,
            height: c.height,
            fit: c.fit,
            layouts: c.layouts(),
        }
    }
}

/// One shard file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardEntry {
    /// Path relative to the shard set (`shards/shard-00000.bin`).
    pub file: String,
    /// The source all its segments come from.
    pub source: String,
    /// Segments stored.
    pub n_segments: u64,
    /// Frames stored.
    pub n_frames: u64,
    /// Clip windows (samples) it holds.
    pub n_windows: u64,
    /// File size.
    pub bytes: u64,
    /// BLAKE3 of the whole file, hex.
    pub blake3: String,
}

/// Per-source totals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceEntry {
    /// Source name.
    pub source: String,
    /// Shards holding it.
    pub n_shards: u64,
    /// Segments.
    pub n_segments: u64,
    /// Frames stored.
    pub n_frames: u64,
    /// Windows.
    pub n_windows: u64,
    /// Bytes of its shard files.
    pub bytes: u64,
}

/// Normalisation statistics of one dataset (source, sub-dataset), computed from exactly the
/// frames written: per slot, over the frames whose mask marks the slot valid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetStats {
    /// Source.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Frames written.
    pub n_frames: u64,
    /// Action statistics per valid slot, by slot.
    pub action: Vec<SlotStats>,
    /// State statistics per valid slot, by slot.
    pub state: Vec<SlotStats>,
}

/// The index map of one dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetIndexMap {
    /// Source name.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// The map's declaration (`wamdata_manifests::index_map::IndexMapConfig`).
    pub index_map: wamdata_manifests::index_map::IndexMapConfig,
}

/// A file of the index with its digest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexFile {
    /// Path relative to the shard set.
    pub file: String,
    /// Rows.
    pub rows: u64,
    /// Size.
    pub bytes: u64,
    /// BLAKE3, hex.
    pub blake3: String,
}

/// What the epoch order is built from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrderInfo {
    /// `order::ORDER_VERSION`.
    pub version: u32,
    /// `order::set_digest` of the shards' `(n_windows, source index)`, hex — what a
    /// `Position` carries.
    pub set_digest: String,
}

/// `index.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardSetIndex {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The clip geometry (from the plan).
    pub geometry: ClipGeometry,
    /// The canvas and its layouts.
    pub canvas: CanvasSpec,
    /// The frame encoding.
    pub frame_codec: FrameCodecConfig,
    /// Phases of the storage order (1 for JPEG, the video stride for H.264; see
    /// `block::storage_index`).
    pub frame_phases: u32,
    /// The slot semantics of actions and states (`wamdata-action-space/1`).
    pub action_space: String,
    /// Width of action, state and mask vectors (80).
    pub action_dim: u32,
    /// Sources in order: a shard's source index in the epoch order is its position here.
    pub sources: Vec<SourceEntry>,
    /// The shard files, in order (the order's shard index is the position here).
    pub shards: Vec<ShardEntry>,
    /// The segment table.
    pub segments: IndexFile,
    /// Normalisation statistics per dataset, sorted by (source, sub-dataset).
    pub stats: Vec<DatasetStats>,
    /// The accumulator settings of `stats`.
    pub stats_config: StatsConfig,
    /// The index map of each dataset, sorted by (source, sub-dataset): what turns a predicted
    /// chunk back into native units (SPEC §3). Empty when the episode manifest recorded none
    /// (`index_maps.json`, written by ingest since 2026-12).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub index_maps: Vec<DatasetIndexMap>,
    /// Segments stored.
    pub n_segments: u64,
    /// Frames stored.
    pub n_frames: u64,
    /// Windows (samples per epoch).
    pub n_windows: u64,
    /// Bytes of all shard files.
    pub shard_bytes: u64,
    /// The epoch order's inputs.
    pub order: OrderInfo,
    /// BLAKE3 over the format version, every shard's (file, bytes, blake3) and the segment
    /// table's digest, hex (docs/shard-format.md gives the exact byte string).
    pub set_digest: String,
}

/// The digest of a shard set from its parts (docs/shard-format.md).
pub fn compute_set_digest(shards: &[ShardEntry], segments: &IndexFile) -> String {
    let mut h = blake3::Hasher::new();
    h.update(format!("{FORMAT}/{FORMAT_VERSION}\n").as_bytes());
    for s in shards {
        h.update(format!("{} {} {}\n", s.file, s.bytes, s.blake3).as_bytes());
    }
    h.update(format!("{} {} {}\n", segments.file, segments.bytes, segments.blake3).as_bytes());
    h.finalize().to_hex().to_string()
}

/// One stored segment: where it is and what it is. Window `j` of the segment (0 ≤ j <
/// `n_windows`) starts at segment frame `j · window_stride`; its frames are `start_j + i ·
/// video_stride` (i < T), its action steps `start_j + h · action_stride` (h < H), its state the
/// one at `start_j`. Its index in the shard's window numbering is `first_window + j`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentRecord {
    /// Shard index (position in `index.json` `shards`).
    pub shard: u32,
    /// Position of the segment in its shard.
    pub segment_in_shard: u32,
    /// The shard-local index of its first window.
    pub first_window: u64,
    /// Windows.
    pub n_windows: u64,
    /// Frames stored (`end − start`).
    pub n_frames: u64,
    /// Episode.
    pub episode_id: String,
    /// Source.
    pub source: String,
    /// human | real | sim.
    pub source_type: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Embodiment.
    pub embodiment: String,
    /// The language instruction.
    pub language: String,
    /// Target-fps grid rate.
    pub target_fps: f64,
    /// First episode frame (target grid) of the segment.
    pub start: u64,
    /// One past its last frame.
    pub end: u64,
    /// The canvas layout (`single` | `head_wrists`).
    pub layout: String,
    /// Byte offset of the segment block in the shard file (its frame table).
    pub block_offset: u64,
    /// Bytes of the block.
    pub block_bytes: u64,
    /// Absolute byte offset of the block's signal arrays in the shard file.
    pub signals_offset: u64,
}

fn nn(name: &str, dt: DataType) -> Field {
    Field::new(name, dt, false)
}

/// The Arrow schema of `index.parquet`.
pub(crate) fn segments_schema() -> SchemaRef {
    Arc::new(table::versioned_schema(
        SEGMENTS_TABLE,
        vec![
            nn("shard", DataType::Int32),
            nn("segment_in_shard", DataType::Int32),
            nn("first_window", DataType::Int64),
            nn("n_windows", DataType::Int64),
            nn("n_frames", DataType::Int64),
            nn("episode_id", DataType::Utf8),
            nn("source", DataType::Utf8),
            nn("source_type", DataType::Utf8),
            nn("sub_dataset", DataType::Utf8),
            nn("embodiment", DataType::Utf8),
            nn("language", DataType::Utf8),
            nn("target_fps", DataType::Float64),
            nn("start", DataType::Int64),
            nn("end", DataType::Int64),
            nn("layout", DataType::Utf8),
            nn("block_offset", DataType::Int64),
            nn("block_bytes", DataType::Int64),
            nn("signals_offset", DataType::Int64),
        ],
    ))
}

fn i64s(it: impl Iterator<Item = u64>) -> ArrayRef {
    Arc::new(Int64Array::from_iter_values(
        it.map(|v| i64::try_from(v).unwrap_or(i64::MAX)),
    ))
}
fn i32s(it: impl Iterator<Item = u32>) -> ArrayRef {
    Arc::new(Int32Array::from_iter_values(
        it.map(|v| i32::try_from(v).unwrap_or(i32::MAX)),
    ))
}
fn strs<'a>(it: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(it))
}

/// Serialises the segment table (rows in the given order) to Parquet bytes.
pub fn write_segments(rows: &[SegmentRecord], file: &str) -> Result<Vec<u8>, TableError> {
    let columns: Vec<ArrayRef> = vec![
        i32s(rows.iter().map(|r| r.shard)),
        i32s(rows.iter().map(|r| r.segment_in_shard)),
        i64s(rows.iter().map(|r| r.first_window)),
        i64s(rows.iter().map(|r| r.n_windows)),
        i64s(rows.iter().map(|r| r.n_frames)),
        strs(rows.iter().map(|r| r.episode_id.as_str())),
        strs(rows.iter().map(|r| r.source.as_str())),
        strs(rows.iter().map(|r| r.source_type.as_str())),
        strs(rows.iter().map(|r| r.sub_dataset.as_str())),
        strs(rows.iter().map(|r| r.embodiment.as_str())),
        strs(rows.iter().map(|r| r.language.as_str())),
        Arc::new(Float64Array::from_iter_values(
            rows.iter().map(|r| r.target_fps),
        )),
        i64s(rows.iter().map(|r| r.start)),
        i64s(rows.iter().map(|r| r.end)),
        strs(rows.iter().map(|r| r.layout.as_str())),
        i64s(rows.iter().map(|r| r.block_offset)),
        i64s(rows.iter().map(|r| r.block_bytes)),
        i64s(rows.iter().map(|r| r.signals_offset)),
    ];
    let batch = RecordBatch::try_new(segments_schema(), columns).map_err(|e| TableError {
        file: file.to_string(),
        kind: TableErrorKind::Arrow(e.to_string()),
    })?;
    table::write_parquet(&batch, file)
}

/// Reads the segment table back (in file order).
pub fn read_segments(bytes: Bytes, file: &str) -> Result<Vec<SegmentRecord>, TableError> {
    let mut out = Vec::new();
    for batch in table::read_parquet(bytes, SEGMENTS_TABLE, file, None)? {
        let col = |name: &str| -> Result<ArrayRef, TableError> {
            let a = batch
                .column_by_name(name)
                .cloned()
                .ok_or_else(|| TableError {
                    file: file.to_string(),
                    kind: TableErrorKind::MissingColumn(name.to_string()),
                })?;
            let want = segments_schema()
                .field_with_name(name)
                .map(|f| f.data_type().clone())
                .unwrap_or(DataType::Null);
            if a.data_type() != &want || a.null_count() > 0 {
                return Err(TableError {
                    file: file.to_string(),
                    kind: TableErrorKind::ColumnType {
                        column: name.to_string(),
                        expected: want.to_string(),
                        found: a.data_type().to_string(),
                    },
                });
            }
            Ok(a)
        };
        let i32c = |n: &str| col(n).map(|a| a.as_primitive::<Int32Type>().clone());
        let i64c = |n: &str| col(n).map(|a| a.as_primitive::<Int64Type>().clone());
        let strc = |n: &str| col(n).map(|a| a.as_string::<i32>().clone());
        let (shard, sis) = (i32c("shard")?, i32c("segment_in_shard")?);
        let (fw, nw, nf) = (i64c("first_window")?, i64c("n_windows")?, i64c("n_frames")?);
        let (ep, src, st, sub, emb, lang, layout) = (
            strc("episode_id")?,
            strc("source")?,
            strc("source_type")?,
            strc("sub_dataset")?,
            strc("embodiment")?,
            strc("language")?,
            strc("layout")?,
        );
        let fps = col("target_fps")?.as_primitive::<Float64Type>().clone();
        let (s0, s1, bo, bb, so) = (
            i64c("start")?,
            i64c("end")?,
            i64c("block_offset")?,
            i64c("block_bytes")?,
            i64c("signals_offset")?,
        );
        for row in 0..batch.num_rows() {
            let u = |a: &Int64Array, name: &str| -> Result<u64, TableError> {
                u64::try_from(a.value(row)).map_err(|_| TableError {
                    file: file.to_string(),
                    kind: TableErrorKind::Invalid {
                        row,
                        episode: ep.value(row).to_string(),
                        message: format!("{name} is negative"),
                    },
                })
            };
            let u32v = |a: &Int32Array, name: &str| -> Result<u32, TableError> {
                u32::try_from(a.value(row)).map_err(|_| TableError {
                    file: file.to_string(),
                    kind: TableErrorKind::Invalid {
                        row,
                        episode: ep.value(row).to_string(),
                        message: format!("{name} is negative"),
                    },
                })
            };
            out.push(SegmentRecord {
                shard: u32v(&shard, "shard")?,
                segment_in_shard: u32v(&sis, "segment_in_shard")?,
                first_window: u(&fw, "first_window")?,
                n_windows: u(&nw, "n_windows")?,
                n_frames: u(&nf, "n_frames")?,
                episode_id: ep.value(row).to_string(),
                source: src.value(row).to_string(),
                source_type: st.value(row).to_string(),
                sub_dataset: sub.value(row).to_string(),
                embodiment: emb.value(row).to_string(),
                language: lang.value(row).to_string(),
                target_fps: fps.value(row),
                start: u(&s0, "start")?,
                end: u(&s1, "end")?,
                layout: layout.value(row).to_string(),
                block_offset: u(&bo, "block_offset")?,
                block_bytes: u(&bb, "block_bytes")?,
                signals_offset: u(&so, "signals_offset")?,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_table_round_trips() {
        let rows = vec![SegmentRecord {
            shard: 0,
            segment_in_shard: 0,
            first_window: 0,
            n_windows: 72,
            n_frames: 200,
            episode_id: "robocoin-0123".into(),
            source: "robocoin".into(),
            source_type: "real".into(),
            sub_dataset: "a".into(),
            embodiment: "b".into(),
            language: "stack the cups".into(),
            target_fps: 30.0,
            start: 10,
            end: 210,
            layout: "single".into(),
            block_offset: 16,
            block_bytes: 1000,
            signals_offset: 500,
        }];
        let bytes = write_segments(&rows, "index.parquet").unwrap();
        assert_eq!(
            read_segments(Bytes::from(bytes), "index.parquet").unwrap(),
            rows
        );
    }
}
