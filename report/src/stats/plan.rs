//! Statistics of a mixture plan (`plan.parquet`, `plan.json`): the selected episodes, their kept
//! frames and hours, segments and clip windows (the plan's own per-segment counts, under the
//! geometry `plan.json` records), frame and window shares, and the plan's totals.

use anyhow::Context;
use rayon::prelude::*;
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PLAN_TABLE, PlanSummary};
use wamdata_manifests::projection::{
    Float64Array, Int64Array, ProjectedBatch, RecordBatch, StringArray,
};
use wamdata_manifests::store::Location;
use wamdata_manifests::table::TableError;

use super::Options;
use super::cells::{self, Cell, Cells, WindowsAcc};
use super::curated::decode_all;
use super::report::{
    InputKind, PlanTotals, STATS_FORMAT, STATS_FORMAT_VERSION, SignalSection, SignalStatus,
    StatsReport,
};

const COLUMNS: [&str; 7] = [
    "source",
    "sub_dataset",
    "embodiment",
    "target_fps",
    "segments.start",
    "segments.end",
    "segments.windows",
];

struct Batch {
    rows: usize,
    source: StringArray,
    sub_dataset: StringArray,
    embodiment: StringArray,
    target_fps: Float64Array,
    seg_offsets: Vec<usize>,
    seg_start: Int64Array,
    seg_end: Int64Array,
    seg_windows: Int64Array,
}

impl Batch {
    fn decode(batch: &RecordBatch, file: &str) -> Result<Batch, TableError> {
        let b = ProjectedBatch::new(batch, file);
        let rows = b.num_rows();
        let segs = b.list("segments")?;
        Ok(Batch {
            rows,
            source: b.utf8("source")?,
            sub_dataset: b.utf8("sub_dataset")?,
            embodiment: b.utf8("embodiment")?,
            target_fps: b.float64("target_fps")?,
            seg_offsets: (0..rows)
                .map(|r| segs.range(r).start)
                .chain(std::iter::once(segs.len()))
                .collect(),
            seg_start: segs.int64("start")?,
            seg_end: segs.int64("end")?,
            seg_windows: segs.int64("windows")?,
        })
    }

    fn cells(&self, file: &str, span: u64) -> anyhow::Result<Cells<'_>> {
        let mut out = Cells::default();
        for row in 0..self.rows {
            let count = |v: i64, column: &str| {
                u64::try_from(v).map_err(|_| {
                    anyhow::anyhow!(
                        "{file}: row {row} (source '{}'): column '{column}' is negative ({v})",
                        self.source.value(row)
                    )
                })
            };
            let cell: &mut Cell<'_> = out
                .entry((
                    self.source.value(row),
                    self.sub_dataset.value(row),
                    self.embodiment.value(row),
                ))
                .or_default();
            let win = cell.windows.get_or_insert_with(WindowsAcc::default);
            let mut frames = 0;
            for j in self.seg_offsets[row]..self.seg_offsets[row + 1] {
                let len = count(self.seg_end.value(j), "segments.end")?
                    .saturating_sub(count(self.seg_start.value(j), "segments.start")?);
                let w = count(self.seg_windows.value(j), "segments.windows")?;
                frames += len;
                win.segments += 1;
                win.windows += w;
                if len < span {
                    win.short_segments += 1;
                    win.short_frames += len;
                }
            }
            cell.add_episode(None, frames, self.target_fps.value(row));
        }
        Ok(out)
    }
}

/// The report of the plan in `dir`.
pub(super) fn collect(dir: &Location, options: &Options) -> anyhow::Result<StatsReport> {
    let summary_loc = dir.join(PLAN_SUMMARY_FILE)?;
    let summary_bytes = summary_loc
        .read()
        .with_context(|| format!("cannot read {}", summary_loc.uri()))?;
    let summary: PlanSummary = serde_json::from_slice(&summary_bytes)
        .with_context(|| format!("{}: not a plan summary", summary_loc.uri()))?;
    let geometry = summary.geometry;
    let reader = super::open_table(dir, PLAN_FILE, PLAN_TABLE, &COLUMNS)?;
    let file = reader.file().to_string();
    let batches = decode_all(&reader, |b| Batch::decode(b, &file))?;
    let parts: Vec<Cells<'_>> = batches
        .par_iter()
        .map(|b| b.cells(&file, geometry.span()))
        .collect::<anyhow::Result<_>>()?;
    let mut all = Cells::default();
    for p in parts {
        cells::merge_cells(&mut all, p);
    }
    let (total, groups) = cells::groups(all, options.by);
    Ok(StatsReport {
        format: STATS_FORMAT,
        format_version: STATS_FORMAT_VERSION,
        kind: InputKind::Plan,
        input: dir.uri().to_string(),
        by: options.by,
        geometry: Some(geometry),
        total,
        groups,
        rejects: None,
        plan: Some(PlanTotals {
            recipe: summary
                .recipe
                .get("name")
                .and_then(|v| v.as_str())
                .unwrap_or_default()
                .to_string(),
            total_budget_frames: summary.total_budget_frames,
            sampled_episodes: summary.sampled_episodes,
            sampled_frames: summary.sampled_frames,
            sampled_windows: summary.sampled_windows,
            warnings: summary.warnings,
        }),
        shards: None,
        signals: SignalSection::empty(
            SignalStatus::NotApplicable,
            "a plan holds no signal tables; run wamdata stats on its episode manifest".into(),
        ),
    })
}
