//! Statistics of a curated manifest (`curated.parquet`): outcomes, kept and removed frames and
//! hours, the removals per reason, and the clip windows of the kept segments under the asked
//! geometry (`ClipGeometry::windows_in` per segment, as `wamdata mix` counts them).
//!
//! Reasons: a trimmed (or kept) episode's removed ranges count under `removed`, the union of each
//! reason's ranges per episode; a dropped episode counts once under `dropped` with its
//! `drop_reason` and every frame — the removed ranges a dropped row also lists (the evidence of
//! the drop) are not counted again.

use rayon::prelude::*;
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::curated::{CURATED_FILE, CURATED_TABLE};
use wamdata_manifests::projection::{
    Float64Array, Int64Array, ProjectedBatch, ProjectedReader, RecordBatch, StringArray,
};
use wamdata_manifests::store::Location;
use wamdata_manifests::table::TableError;

use super::Options;
use super::cells::{self, Cell, Cells, CurationAcc, WindowsAcc, hours};
use super::report::{
    InputKind, STATS_FORMAT, STATS_FORMAT_VERSION, SignalSection, SignalStatus, StatsReport,
};

const COLUMNS: [&str; 12] = [
    "source",
    "sub_dataset",
    "embodiment",
    "target_fps",
    "num_frames",
    "outcome",
    "drop_reason",
    "segments.start",
    "segments.end",
    "removed.start",
    "removed.end",
    "removed.reason",
];

struct Batch {
    rows: usize,
    source: StringArray,
    sub_dataset: StringArray,
    embodiment: StringArray,
    target_fps: Float64Array,
    num_frames: Int64Array,
    outcome: StringArray,
    drop_reason: StringArray,
    seg_offsets: Vec<usize>,
    seg_start: Int64Array,
    seg_end: Int64Array,
    rem_offsets: Vec<usize>,
    rem_start: Int64Array,
    rem_end: Int64Array,
    rem_reason: StringArray,
}

fn offsets(list: &wamdata_manifests::projection::ProjectedList<'_>, rows: usize) -> Vec<usize> {
    (0..rows)
        .map(|r| list.range(r).start)
        .chain(std::iter::once(list.len()))
        .collect()
}

impl Batch {
    fn decode(batch: &RecordBatch, file: &str) -> Result<Batch, TableError> {
        let b = ProjectedBatch::new(batch, file);
        let rows = b.num_rows();
        let segs = b.list("segments")?;
        let rems = b.list("removed")?;
        Ok(Batch {
            rows,
            source: b.utf8("source")?,
            sub_dataset: b.utf8("sub_dataset")?,
            embodiment: b.utf8("embodiment")?,
            target_fps: b.float64("target_fps")?,
            num_frames: b.int64("num_frames")?,
            outcome: b.utf8("outcome")?,
            drop_reason: b.opt_utf8("drop_reason")?,
            seg_offsets: offsets(&segs, rows),
            seg_start: segs.int64("start")?,
            seg_end: segs.int64("end")?,
            rem_offsets: offsets(&rems, rows),
            rem_start: rems.int64("start")?,
            rem_end: rems.int64("end")?,
            rem_reason: rems.utf8("reason")?,
        })
    }

    fn cells(&self, file: &str, geometry: &ClipGeometry) -> anyhow::Result<Cells<'_>> {
        use wamdata_manifests::projection::Array;
        let mut out = Cells::default();
        for row in 0..self.rows {
            let bad = |what: String| {
                anyhow::anyhow!(
                    "{file}: row {row} (source '{}'): {what}",
                    self.source.value(row)
                )
            };
            let count = |v: i64, column: &str| {
                u64::try_from(v).map_err(|_| bad(format!("column '{column}' is negative ({v})")))
            };
            let n = count(self.num_frames.value(row), "num_frames")?;
            let fps = self.target_fps.value(row);
            let cell: &mut Cell<'_> = out
                .entry((
                    self.source.value(row),
                    self.sub_dataset.value(row),
                    self.embodiment.value(row),
                ))
                .or_default();
            cell.add_episode(None, n, fps);
            let cur = cell.curation.get_or_insert_with(CurationAcc::default);
            let win = cell.windows.get_or_insert_with(WindowsAcc::default);
            let mut kept = 0u64;
            for j in self.seg_offsets[row]..self.seg_offsets[row + 1] {
                let (s, e) = (
                    count(self.seg_start.value(j), "segments.start")?,
                    count(self.seg_end.value(j), "segments.end")?,
                );
                let len = e.saturating_sub(s);
                kept += len;
                let w = geometry.windows_in(len);
                win.segments += 1;
                win.windows += w;
                if w == 0 {
                    win.short_segments += 1;
                    win.short_frames += len;
                }
            }
            cur.segments += (self.seg_offsets[row + 1] - self.seg_offsets[row]) as u64;
            cur.kept_frames += kept;
            cur.kept_hours += hours(kept, fps);
            let removed = n.saturating_sub(kept);
            cur.removed_frames += removed;
            cur.removed_hours += hours(removed, fps);
            match self.outcome.value(row) {
                "dropped" => {
                    cur.dropped += 1;
                    if self.drop_reason.is_null(row) {
                        return Err(bad("a dropped episode without drop_reason".into()));
                    }
                    let r = cur
                        .reasons
                        .entry(("dropped", self.drop_reason.value(row)))
                        .or_default();
                    r.episodes += 1;
                    r.ranges += 1;
                    r.frames += n;
                    r.hours += hours(n, fps);
                    continue;
                }
                "kept" => cur.kept += 1,
                "trimmed" => cur.trimmed += 1,
                other => return Err(bad(format!("column 'outcome' has unknown value '{other}'"))),
            }
            cur.kept_lengths.push(kept as f64);
            // The union of each reason's ranges within this episode.
            let mut ranges: Vec<(&str, u64, u64)> = Vec::new();
            for j in self.rem_offsets[row]..self.rem_offsets[row + 1] {
                ranges.push((
                    self.rem_reason.value(j),
                    count(self.rem_start.value(j), "removed.start")?,
                    count(self.rem_end.value(j), "removed.end")?,
                ));
            }
            ranges.sort_unstable();
            let mut i = 0;
            while i < ranges.len() {
                let reason = ranges[i].0;
                let (mut frames, mut n_ranges) = (0u64, 0u64);
                let (mut lo, mut hi) = (ranges[i].1, ranges[i].2);
                while i < ranges.len() && ranges[i].0 == reason {
                    let (_, s, e) = ranges[i];
                    n_ranges += 1;
                    if s > hi {
                        frames += hi.saturating_sub(lo);
                        (lo, hi) = (s, e);
                    } else {
                        hi = hi.max(e);
                    }
                    i += 1;
                }
                frames += hi.saturating_sub(lo);
                let r = cur.reasons.entry(("removed", reason)).or_default();
                r.episodes += 1;
                r.ranges += n_ranges;
                r.frames += frames;
                r.hours += hours(frames, fps);
            }
        }
        Ok(out)
    }
}

/// The report of the curated manifest in `dir`.
pub(super) fn collect(dir: &Location, options: &Options) -> anyhow::Result<StatsReport> {
    let reader = super::open_table(dir, CURATED_FILE, CURATED_TABLE, &COLUMNS)?;
    let file = reader.file().to_string();
    let batches = decode_all(&reader, |b| Batch::decode(b, &file))?;
    let parts: Vec<Cells<'_>> = batches
        .par_iter()
        .map(|b| b.cells(&file, &options.geometry))
        .collect::<anyhow::Result<_>>()?;
    let mut all = Cells::default();
    for p in parts {
        cells::merge_cells(&mut all, p);
    }
    let (total, groups) = cells::groups(all, options.by);
    Ok(StatsReport {
        format: STATS_FORMAT,
        format_version: STATS_FORMAT_VERSION,
        kind: InputKind::Curated,
        input: dir.uri().to_string(),
        by: options.by,
        geometry: Some(options.geometry),
        total,
        groups,
        rejects: None,
        plan: None,
        shards: None,
        signals: SignalSection::empty(
            SignalStatus::NotApplicable,
            "a curated manifest holds no signal tables; run wamdata stats on its episode manifest"
                .into(),
        ),
    })
}

/// Decodes every row group in parallel, in file order.
pub(super) fn decode_all<B: Send>(
    reader: &ProjectedReader,
    decode: impl Fn(&RecordBatch) -> Result<B, TableError> + Sync,
) -> Result<Vec<B>, TableError> {
    Ok((0..reader.num_row_groups())
        .into_par_iter()
        .map(|g| -> Result<Vec<B>, TableError> {
            reader.read_row_group(g)?.iter().map(&decode).collect()
        })
        .collect::<Result<Vec<Vec<B>>, _>>()?
        .into_iter()
        .flatten()
        .collect())
}
