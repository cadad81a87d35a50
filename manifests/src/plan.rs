//! The mixture plan (`wamdata mix` output, SPEC §5): `plan.parquet`, one row per selected
//! episode with its kept segments and their clip-window counts, and `plan.json`, the
//! [`PlanSummary`] with the recipe's data table (full, curated and sampled frames and hours per
//! source, frame share and per-epoch sample share) and the water-filling per sub-dataset.

use std::sync::Arc;

use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{ArrowError, DataType, Field, FieldRef, Fields, SchemaRef};
use bytes::Bytes;
use serde::{Deserialize, Serialize};

use crate::clip::ClipGeometry;
use crate::episode::SourceType;
use crate::id::EpisodeId;
use crate::table::{
    self, Columns, InvalidRecord, TableError, TableErrorKind, TableSpec, list_range, list_struct,
};

/// Identity of the plan table.
pub const PLAN_TABLE: TableSpec = TableSpec {
    name: "plan",
    version: 1,
};
/// The file name of the plan table inside a plan directory.
pub const PLAN_FILE: &str = "plan.parquet";
/// The file name of the plan summary inside a plan directory.
pub const PLAN_SUMMARY_FILE: &str = "plan.json";

/// A kept segment of a selected episode and the windows it yields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanSegment {
    /// First frame (target-fps grid).
    pub start: u64,
    /// One past the last frame.
    pub end: u64,
    /// Clip windows inside the segment under the plan's geometry.
    pub windows: u64,
}

/// One selected episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord {
    /// The episode.
    pub episode_id: EpisodeId,
    /// Source.
    pub source: String,
    /// human | real | sim.
    pub source_type: SourceType,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Embodiment.
    pub embodiment: String,
    /// Target-fps grid rate.
    pub target_fps: f64,
    /// Kept segments with window counts.
    pub segments: Vec<PlanSegment>,
}

impl PlanRecord {
    /// Kept frames of the episode.
    pub fn frames(&self) -> u64 {
        self.segments.iter().map(|s| s.end - s.start).sum()
    }
    /// Clip windows of the episode.
    pub fn windows(&self) -> u64 {
        self.segments.iter().map(|s| s.windows).sum()
    }

    /// Segments are non-empty, sorted and disjoint, and none claims more windows than frames.
    pub fn validate(&self) -> Result<(), InvalidRecord> {
        if self.segments.is_empty() {
            return Err("a selected episode has at least one segment".into());
        }
        for s in &self.segments {
            if s.end <= s.start || s.windows > s.end - s.start {
                return Err(format!(
                    "segment [{}, {}) with {} windows is empty or holds more windows than frames",
                    s.start, s.end, s.windows
                )
                .into());
            }
        }
        if self.segments.windows(2).any(|w| w[1].start < w[0].end) {
            return Err("segments are not sorted and disjoint".into());
        }
        Ok(())
    }
}

/// The recipe's data table row of one source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceSummary {
    /// Source.
    pub source: String,
    /// human | real | sim.
    pub source_type: SourceType,
    /// Target-fps grid rate.
    pub fps: f64,
    /// Task coverage (from the recipe; empty when it names none).
    pub coverage: String,
    /// Distinct embodiments.
    pub n_embodiments: u64,
    /// Sub-datasets.
    pub n_sub_datasets: u64,
    /// Episodes in the curated manifest (all outcomes).
    pub raw_episodes: u64,
    /// Frames before cleaning (target-fps grid).
    pub raw_frames: u64,
    /// Hours before cleaning.
    pub raw_hours: f64,
    /// Valid frames after cleaning.
    pub curated_frames: u64,
    /// Hours after cleaning.
    pub curated_hours: f64,
    /// Kept frames in segments too short for one clip window (never sampled, not in the supply).
    pub unusable_frames: u64,
    /// The frame target of the recipe.
    pub target_frames: f64,
    /// The hour budget (target frames at the source's fps).
    pub budget_hours: f64,
    /// Episodes selected.
    pub sampled_episodes: u64,
    /// Frames selected.
    pub sampled_frames: u64,
    /// Hours selected.
    pub sampled_hours: f64,
    /// Clip windows selected (samples per epoch).
    pub sampled_windows: u64,
    /// Share of all sampled frames, percent.
    pub frame_share_pct: f64,
    /// Share of all sampled windows (the per-epoch sample share), percent.
    pub window_share_pct: f64,
}

/// Water-filling and subsampling of one sub-dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubDatasetSummary {
    /// Source.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Curated hours available.
    pub supply_hours: f64,
    /// Hours allotted by water-filling.
    pub budget_hours: f64,
    /// Whether the allotment is all it has.
    pub saturated: bool,
    /// Episodes selected.
    pub sampled_episodes: u64,
    /// Frames selected.
    pub sampled_frames: u64,
    /// Hours selected.
    pub sampled_hours: f64,
}

/// `plan.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSummary {
    /// The fully resolved recipe.
    pub recipe: serde_json::Value,
    /// The clip geometry of the window counts.
    pub geometry: ClipGeometry,
    /// The total frame budget the recipe resolved to.
    pub total_budget_frames: f64,
    /// Per source, in source order.
    pub sources: Vec<SourceSummary>,
    /// Per sub-dataset, in (source, sub-dataset) order.
    pub sub_datasets: Vec<SubDatasetSummary>,
    /// Episodes selected.
    pub sampled_episodes: u64,
    /// Frames selected.
    pub sampled_frames: u64,
    /// Windows selected.
    pub sampled_windows: u64,
    /// Every adjustment the planner made to meet the recipe (empty when none).
    pub warnings: Vec<String>,
}

fn segment_fields() -> Fields {
    Fields::from(vec![
        Field::new("start", DataType::Int64, false),
        Field::new("end", DataType::Int64, false),
        Field::new("windows", DataType::Int64, false),
    ])
}
fn segment_item() -> FieldRef {
    Arc::new(Field::new(
        "item",
        DataType::Struct(segment_fields()),
        false,
    ))
}

/// The Arrow schema of the plan table.
pub fn plan_schema() -> SchemaRef {
    Arc::new(table::versioned_schema(
        PLAN_TABLE,
        vec![
            Field::new("episode_id", DataType::Utf8, false),
            Field::new("source", DataType::Utf8, false),
            Field::new("source_type", DataType::Utf8, false),
            Field::new("sub_dataset", DataType::Utf8, false),
            Field::new("embodiment", DataType::Utf8, false),
            Field::new("target_fps", DataType::Float64, false),
            Field::new("frames", DataType::Int64, false),
            Field::new("windows", DataType::Int64, false),
            Field::new("segments", DataType::List(segment_item()), false),
        ],
    ))
}

fn i64_of(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Serialises the plan table (sorted by episode id; ids unique) to Parquet bytes.
pub fn write_plan(records: &[PlanRecord], file: &str) -> Result<Vec<u8>, TableError> {
    let rows = table::sorted_rows(records, file, |r| &r.episode_id, PlanRecord::validate)?;
    let arrow = |e: ArrowError| TableError::new(file, TableErrorKind::Arrow(e.to_string()));
    let segs: Vec<&PlanSegment> = rows.iter().flat_map(|r| &r.segments).collect();
    let seg_struct = table::struct_of(
        &segment_fields(),
        vec![
            table::int64(segs.iter().map(|s| i64_of(s.start))),
            table::int64(segs.iter().map(|s| i64_of(s.end))),
            table::int64(segs.iter().map(|s| i64_of(s.windows))),
        ],
    )
    .map_err(arrow)?;
    let columns: Vec<ArrayRef> = vec![
        table::utf8(rows.iter().map(|r| r.episode_id.as_str())),
        table::utf8(rows.iter().map(|r| r.source.as_str())),
        table::utf8(rows.iter().map(|r| r.source_type.code())),
        table::utf8(rows.iter().map(|r| r.sub_dataset.as_str())),
        table::utf8(rows.iter().map(|r| r.embodiment.as_str())),
        table::float64(rows.iter().map(|r| r.target_fps)),
        table::int64(rows.iter().map(|r| i64_of(r.frames()))),
        table::int64(rows.iter().map(|r| i64_of(r.windows()))),
        table::list_of(
            &segment_item(),
            rows.iter().map(|r| r.segments.len()),
            seg_struct,
        )
        .map_err(arrow)?,
    ];
    let batch = RecordBatch::try_new(plan_schema(), columns).map_err(arrow)?;
    table::write_parquet(&batch, file)
}

/// Reads a plan table back.
pub fn read_plan(bytes: Bytes, file: &str) -> Result<Vec<PlanRecord>, TableError> {
    let mut out = Vec::new();
    for batch in table::read_parquet(bytes, PLAN_TABLE, file, None)? {
        let c = Columns::of_batch(&batch, file);
        let (id, source, st, sub, emb, fps) = (
            c.utf8("episode_id")?,
            c.utf8("source")?,
            c.utf8("source_type")?,
            c.utf8("sub_dataset")?,
            c.utf8("embodiment")?,
            c.float64("target_fps")?,
        );
        let segs = c.list("segments", &segment_item())?;
        let ss = list_struct(&segs);
        let sc = Columns::of_struct(&ss, file);
        let (s0, s1, sw) = (sc.int64("start")?, sc.int64("end")?, sc.int64("windows")?);
        for row in 0..batch.num_rows() {
            let invalid = |message: String| {
                TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: id.value(row).to_string(),
                        message,
                    },
                )
            };
            let u = |v: i64| u64::try_from(v).map_err(|_| invalid(format!("negative value {v}")));
            let mut segments = Vec::new();
            for j in list_range(&segs, row) {
                let (start, end) = (u(s0.value(j))?, u(s1.value(j))?);
                if end <= start {
                    return Err(invalid(format!("empty segment [{start}, {end})")));
                }
                segments.push(PlanSegment {
                    start,
                    end,
                    windows: u(sw.value(j))?,
                });
            }
            out.push(PlanRecord {
                episode_id: EpisodeId::from_stored(id.value(row)),
                source: source.value(row).to_string(),
                source_type: SourceType::parse(st.value(row))
                    .ok_or_else(|| invalid(format!("unknown source_type '{}'", st.value(row))))?,
                sub_dataset: sub.value(row).to_string(),
                embodiment: emb.value(row).to_string(),
                target_fps: fps.value(row),
                segments,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_round_trip() {
        let recs = vec![PlanRecord {
            episode_id: EpisodeId::derive("droid", "a").unwrap(),
            source: "droid".into(),
            source_type: SourceType::Real,
            sub_dataset: "droid".into(),
            embodiment: "franka".into(),
            target_fps: 10.0,
            segments: vec![
                PlanSegment {
                    start: 0,
                    end: 200,
                    windows: 72,
                },
                PlanSegment {
                    start: 210,
                    end: 300,
                    windows: 0,
                },
            ],
        }];
        let bytes = write_plan(&recs, "plan.parquet").unwrap();
        let back = read_plan(Bytes::from(bytes), "plan.parquet").unwrap();
        assert_eq!(back, recs);
        assert_eq!((back[0].frames(), back[0].windows()), (290, 72));
        let mut dup = recs.clone();
        dup.push(recs[0].clone());
        assert!(
            write_plan(&dup, "p")
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
        let mut bad = recs.clone();
        bad[0].segments[0].windows = 10_000;
        let e = write_plan(&bad, "p").unwrap_err().to_string();
        assert!(e.contains("more windows than frames"), "{e}");
    }
}
