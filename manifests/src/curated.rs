//! The curated table (`curated.parquet`): one row per episode of the episode manifest, saying
//! what cleaning kept (SPEC §4, §8).
//!
//! Frame indices are on the episode's **target-fps grid** (`num_target_frames` of the episode
//! table) and intervals are half-open `[start, end)`. Segments are first-class: a mid-episode cut
//! splits an episode into segments, and later stages never make a clip across a cut.
//!
//! The accounting invariant (SPEC §4) is checked per row by [`CuratedRecord::validate`]: every
//! input episode is kept (one segment covering it all), trimmed (segments plus removed ranges that
//! together cover every frame) or dropped (no segment, a reason) — none disappears.

use std::sync::Arc;

use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::{ArrowError, DataType, Field, FieldRef, Fields, SchemaRef};
use bytes::Bytes;
use serde::{Deserialize, Serialize};

use crate::episode::{SourceType, string_enum};
use crate::id::EpisodeId;
use crate::reason::Reason;
use crate::table::{
    self, Columns, InvalidRecord, TableError, TableErrorKind, TableSpec, list_range, list_struct,
};

/// Identity of the curated table.
pub const CURATED_TABLE: TableSpec = TableSpec {
    name: "curated",
    version: 1,
};

/// The file name of the curated table inside a curated-manifest directory.
pub const CURATED_FILE: &str = "curated.parquet";

string_enum! {
    /// What cleaning decided for an episode.
    Outcome {
        /// Every frame kept.
        Kept = "kept",
        /// Some frames removed; the rest kept as one or more segments.
        Trimmed = "trimmed",
        /// The whole episode removed.
        Dropped = "dropped",
    }
}

/// A half-open frame interval `[start, end)` on the target-fps grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct FrameRange {
    /// First frame.
    pub start: u64,
    /// One past the last frame.
    pub end: u64,
}

impl FrameRange {
    /// Number of frames.
    pub fn len(&self) -> u64 {
        self.end.saturating_sub(self.start)
    }
    /// Whether the range holds no frame.
    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }
}

/// A removed frame range and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Removal {
    /// The frames.
    pub range: FrameRange,
    /// The rule's reason code.
    pub reason: Reason,
    /// The camera (by name) whose defect caused it, if camera-specific.
    pub camera: Option<String>,
}

/// A named number that supports a decision (`integrity.amplitude_ratio.x = 4.2`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evidence {
    /// Dotted name: rule, then measure.
    pub name: String,
    /// Value.
    pub value: f64,
}

/// One row of the curated table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CuratedRecord {
    /// The episode.
    pub episode_id: EpisodeId,
    /// Source name.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Embodiment.
    pub embodiment: String,
    /// human | real | sim.
    pub source_type: SourceType,
    /// The target-fps grid's rate.
    pub target_fps: f64,
    /// Frames of the episode on the target-fps grid (the input).
    pub num_frames: u64,
    /// The decision.
    pub outcome: Outcome,
    /// For dropped episodes: why.
    pub drop_reason: Option<Reason>,
    /// Kept segments, sorted and disjoint.
    pub segments: Vec<FrameRange>,
    /// Removed ranges with reasons (may overlap where several rules fire).
    pub removed: Vec<Removal>,
    /// Numbers behind the decisions.
    pub evidence: Vec<Evidence>,
}

impl CuratedRecord {
    /// A row for an episode kept whole: one segment over all `num_frames` frames, no removal.
    pub fn kept_whole(
        episode_id: EpisodeId,
        source: &str,
        sub_dataset: &str,
        embodiment: &str,
        source_type: SourceType,
        target_fps: f64,
        num_frames: u64,
    ) -> CuratedRecord {
        CuratedRecord {
            episode_id,
            source: source.into(),
            sub_dataset: sub_dataset.into(),
            embodiment: embodiment.into(),
            source_type,
            target_fps,
            num_frames,
            outcome: Outcome::Kept,
            drop_reason: None,
            segments: vec![FrameRange {
                start: 0,
                end: num_frames,
            }],
            removed: vec![],
            evidence: vec![],
        }
    }

    /// Frames kept (the sum of the segments).
    pub fn kept_frames(&self) -> u64 {
        self.segments.iter().map(FrameRange::len).sum()
    }

    /// Checks the row's consistency and the accounting invariant.
    pub fn validate(&self) -> Result<(), InvalidRecord> {
        let n = self.num_frames;
        for s in &self.segments {
            if s.is_empty() || s.end > n {
                return Err(format!(
                    "segment [{}, {}) is empty or beyond the {n} frames",
                    s.start, s.end
                )
                .into());
            }
        }
        for w in self.segments.windows(2) {
            if w[1].start < w[0].end {
                return Err("segments are not sorted and disjoint".into());
            }
        }
        for r in &self.removed {
            if r.range.is_empty() || r.range.end > n {
                return Err(format!(
                    "removed range [{}, {}) is empty or beyond the {n} frames",
                    r.range.start, r.range.end
                )
                .into());
            }
        }
        match self.outcome {
            Outcome::Dropped => {
                if self.drop_reason.is_none() || !self.segments.is_empty() {
                    return Err("a dropped episode has a drop_reason and no segment".into());
                }
            }
            Outcome::Kept => {
                if self.drop_reason.is_some()
                    || !self.removed.is_empty()
                    || self.segments != [FrameRange { start: 0, end: n }]
                {
                    return Err(
                        "a kept episode has one segment covering every frame and no removal".into(),
                    );
                }
            }
            Outcome::Trimmed => {
                if self.drop_reason.is_some() || self.segments.is_empty() || self.removed.is_empty()
                {
                    return Err(
                        "a trimmed episode has segments, removed ranges and no drop_reason".into(),
                    );
                }
                // Every frame is in a segment or in a removed range, never both.
                let mut marks = vec![0u8; usize::try_from(n).unwrap_or(usize::MAX).min(1 << 28)];
                for r in &self.removed {
                    for f in r.range.start..r.range.end {
                        if let Some(m) = marks.get_mut(f as usize) {
                            *m |= 1;
                        }
                    }
                }
                for s in &self.segments {
                    for f in s.start..s.end {
                        if let Some(m) = marks.get_mut(f as usize) {
                            *m |= 2;
                        }
                    }
                }
                if let Some(f) = marks.iter().position(|&m| m == 0) {
                    return Err(format!(
                        "frame {f} is neither kept nor removed (accounting invariant)"
                    )
                    .into());
                }
                if let Some(f) = marks.iter().position(|&m| m == 3) {
                    return Err(format!("frame {f} is both kept and removed").into());
                }
            }
        }
        Ok(())
    }
}

fn range_fields() -> Fields {
    Fields::from(vec![
        Field::new("start", DataType::Int64, false),
        Field::new("end", DataType::Int64, false),
    ])
}
fn removal_fields() -> Fields {
    Fields::from(vec![
        Field::new("start", DataType::Int64, false),
        Field::new("end", DataType::Int64, false),
        Field::new("reason", DataType::Utf8, false),
        Field::new("camera", DataType::Utf8, true),
    ])
}
fn evidence_fields() -> Fields {
    Fields::from(vec![
        Field::new("name", DataType::Utf8, false),
        Field::new("value", DataType::Float64, false),
    ])
}
fn item(fields: Fields) -> FieldRef {
    Arc::new(Field::new("item", DataType::Struct(fields), false))
}

/// The Arrow schema of the curated table.
pub fn curated_schema() -> SchemaRef {
    Arc::new(table::versioned_schema(
        CURATED_TABLE,
        vec![
            Field::new("episode_id", DataType::Utf8, false),
            Field::new("source", DataType::Utf8, false),
            Field::new("sub_dataset", DataType::Utf8, false),
            Field::new("embodiment", DataType::Utf8, false),
            Field::new("source_type", DataType::Utf8, false),
            Field::new("target_fps", DataType::Float64, false),
            Field::new("num_frames", DataType::Int64, false),
            Field::new("outcome", DataType::Utf8, false),
            Field::new("drop_reason", DataType::Utf8, true),
            Field::new("kept_frames", DataType::Int64, false),
            Field::new("segments", DataType::List(item(range_fields())), false),
            Field::new("removed", DataType::List(item(removal_fields())), false),
            Field::new("evidence", DataType::List(item(evidence_fields())), false),
        ],
    ))
}

fn i64_of(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Builds the curated table (validated, sorted by id, ids unique).
pub fn curated_to_batch(records: &[CuratedRecord], file: &str) -> Result<RecordBatch, TableError> {
    let rows = table::sorted_rows(records, file, |r| &r.episode_id, CuratedRecord::validate)?;
    let arrow = |e: ArrowError| TableError::new(file, TableErrorKind::Arrow(e.to_string()));
    let segs: Vec<&FrameRange> = rows.iter().flat_map(|r| &r.segments).collect();
    let rems: Vec<&Removal> = rows.iter().flat_map(|r| &r.removed).collect();
    let evs: Vec<&Evidence> = rows.iter().flat_map(|r| &r.evidence).collect();
    let seg_struct = table::struct_of(
        &range_fields(),
        vec![
            table::int64(segs.iter().map(|s| i64_of(s.start))),
            table::int64(segs.iter().map(|s| i64_of(s.end))),
        ],
    )
    .map_err(arrow)?;
    let rem_struct = table::struct_of(
        &removal_fields(),
        vec![
            table::int64(rems.iter().map(|r| i64_of(r.range.start))),
            table::int64(rems.iter().map(|r| i64_of(r.range.end))),
            table::utf8(rems.iter().map(|r| r.reason.code())),
            table::opt_utf8(rems.iter().map(|r| r.camera.as_deref())),
        ],
    )
    .map_err(arrow)?;
    let ev_struct = table::struct_of(
        &evidence_fields(),
        vec![
            table::utf8(evs.iter().map(|e| e.name.as_str())),
            table::float64(evs.iter().map(|e| e.value)),
        ],
    )
    .map_err(arrow)?;
    let columns: Vec<ArrayRef> = vec![
        table::utf8(rows.iter().map(|r| r.episode_id.as_str())),
        table::utf8(rows.iter().map(|r| r.source.as_str())),
        table::utf8(rows.iter().map(|r| r.sub_dataset.as_str())),
        table::utf8(rows.iter().map(|r| r.embodiment.as_str())),
        table::utf8(rows.iter().map(|r| r.source_type.code())),
        table::float64(rows.iter().map(|r| r.target_fps)),
        table::int64(rows.iter().map(|r| i64_of(r.num_frames))),
        table::utf8(rows.iter().map(|r| r.outcome.code())),
        table::opt_utf8(rows.iter().map(|r| r.drop_reason.map(Reason::code))),
        table::int64(rows.iter().map(|r| i64_of(r.kept_frames()))),
        table::list_of(
            &item(range_fields()),
            rows.iter().map(|r| r.segments.len()),
            seg_struct,
        )
        .map_err(arrow)?,
        table::list_of(
            &item(removal_fields()),
            rows.iter().map(|r| r.removed.len()),
            rem_struct,
        )
        .map_err(arrow)?,
        table::list_of(
            &item(evidence_fields()),
            rows.iter().map(|r| r.evidence.len()),
            ev_struct,
        )
        .map_err(arrow)?,
    ];
    RecordBatch::try_new(curated_schema(), columns).map_err(arrow)
}

/// Serialises the curated table to Parquet bytes.
pub fn write_curated(records: &[CuratedRecord], file: &str) -> Result<Vec<u8>, TableError> {
    table::write_parquet(&curated_to_batch(records, file)?, file)
}

/// Reads a curated table back (validating every row).
pub fn read_curated(bytes: Bytes, file: &str) -> Result<Vec<CuratedRecord>, TableError> {
    let mut out = Vec::new();
    for batch in table::read_parquet(bytes, CURATED_TABLE, file, None)? {
        let c = Columns::of_batch(&batch, file);
        let (id, source, sub, emb, st, fps, nf, outcome, dr) = (
            c.utf8("episode_id")?,
            c.utf8("source")?,
            c.utf8("sub_dataset")?,
            c.utf8("embodiment")?,
            c.utf8("source_type")?,
            c.float64("target_fps")?,
            c.int64("num_frames")?,
            c.utf8("outcome")?,
            c.opt_utf8("drop_reason")?,
        );
        let segs = c.list("segments", &item(range_fields()))?;
        let rems = c.list("removed", &item(removal_fields()))?;
        let evs = c.list("evidence", &item(evidence_fields()))?;
        let (ss, rs, es) = (list_struct(&segs), list_struct(&rems), list_struct(&evs));
        let (sc, rc, ec) = (
            Columns::of_struct(&ss, file),
            Columns::of_struct(&rs, file),
            Columns::of_struct(&es, file),
        );
        let (s_start, s_end) = (sc.int64("start")?, sc.int64("end")?);
        let (r_start, r_end, r_reason, r_cam) = (
            rc.int64("start")?,
            rc.int64("end")?,
            rc.utf8("reason")?,
            rc.opt_utf8("camera")?,
        );
        let (e_name, e_value) = (ec.utf8("name")?, ec.float64("value")?);
        for row in 0..batch.num_rows() {
            let eid = id.value(row);
            let invalid = |message: String| {
                TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: eid.to_string(),
                        message,
                    },
                )
            };
            let u = |v: i64, what: &str| {
                u64::try_from(v).map_err(|_| invalid(format!("{what} is negative ({v})")))
            };
            let reason = |s: &str| s.parse::<Reason>().map_err(|e| invalid(e.to_string()));
            let mut segments = Vec::new();
            for j in list_range(&segs, row) {
                segments.push(FrameRange {
                    start: u(s_start.value(j), "segment start")?,
                    end: u(s_end.value(j), "segment end")?,
                });
            }
            let mut removed = Vec::new();
            for j in list_range(&rems, row) {
                removed.push(Removal {
                    range: FrameRange {
                        start: u(r_start.value(j), "removed start")?,
                        end: u(r_end.value(j), "removed end")?,
                    },
                    reason: reason(r_reason.value(j))?,
                    camera: (!r_cam.is_null(j)).then(|| r_cam.value(j).to_string()),
                });
            }
            let evidence = list_range(&evs, row)
                .map(|j| Evidence {
                    name: e_name.value(j).to_string(),
                    value: e_value.value(j),
                })
                .collect();
            let rec = CuratedRecord {
                episode_id: EpisodeId::from_stored(eid),
                source: source.value(row).to_string(),
                sub_dataset: sub.value(row).to_string(),
                embodiment: emb.value(row).to_string(),
                source_type: SourceType::parse(st.value(row))
                    .ok_or_else(|| invalid(format!("unknown source_type '{}'", st.value(row))))?,
                target_fps: fps.value(row),
                num_frames: u(nf.value(row), "num_frames")?,
                outcome: Outcome::parse(outcome.value(row))
                    .ok_or_else(|| invalid(format!("unknown outcome '{}'", outcome.value(row))))?,
                drop_reason: if dr.is_null(row) {
                    None
                } else {
                    Some(reason(dr.value(row))?)
                },
                segments,
                removed,
                evidence,
            };
            rec.validate().map_err(|e| invalid(e.message))?;
            out.push(rec);
        }
    }
    Ok(out)
}
