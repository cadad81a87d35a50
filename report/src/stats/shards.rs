//! Statistics of a shard set (`index.json`, `index.parquet`; docs/shard-format.md): per group the
//! stored segments, their episodes, frames and hours, clip windows and window share, the shard
//! files holding them and their bytes (segment blocks, and the encoded canvas frames alone) per
//! stored frame, and segments per canvas layout; the set's geometry, canvas, frame codec and
//! digests from `index.json`. Only the index is read, never a shard file.

use std::collections::BTreeMap;

use anyhow::Context;
use wamdata_manifests::store::Location;
use wamdata_shards::index::{
    FORMAT, FORMAT_VERSION, INDEX_JSON, INDEX_PARQUET, SegmentRecord, ShardSetIndex, read_segments,
};

use super::Options;
use super::cells::{self, Cell, CellKey, Cells, StorageAcc, WindowsAcc};
use super::report::{
    InputKind, STATS_FORMAT, STATS_FORMAT_VERSION, ShardSetInfo, SignalSection, SignalStatus,
    StatsReport,
};

/// Reads `index.json` of `dir` and checks its format.
fn read_index(dir: &Location) -> anyhow::Result<ShardSetIndex> {
    let loc = dir.join(INDEX_JSON)?;
    let bytes = loc
        .read()
        .with_context(|| format!("cannot read {}", loc.uri()))?;
    let mloc = dir.join(wamdata_manifests::artifact::ARTIFACT_FILE)?;
    let manifest = mloc.exists()?.then(|| mloc.read()).transpose()?;
    wamdata_shards::reader::check_index_digest(&bytes, manifest.as_deref(), loc.uri(), mloc.uri())?;
    let index: ShardSetIndex = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not a shard-set index", loc.uri()))?;
    anyhow::ensure!(
        index.format == FORMAT,
        "{}: format is '{}', expected '{FORMAT}'",
        loc.uri(),
        index.format
    );
    anyhow::ensure!(
        index.format_version <= FORMAT_VERSION,
        "{}: format_version {} is newer than this build reads ({FORMAT_VERSION}); upgrade wamdata",
        loc.uri(),
        index.format_version
    );
    Ok(index)
}

/// Reads `index.parquet` of `dir`, checking its BLAKE3 against `index.json`.
fn read_rows(dir: &Location, index: &ShardSetIndex) -> anyhow::Result<Vec<SegmentRecord>> {
    let loc = dir.join(INDEX_PARQUET)?;
    let bytes = loc
        .read()
        .with_context(|| format!("cannot read {}", loc.uri()))?;
    let d = blake3::hash(&bytes).to_hex().to_string();
    anyhow::ensure!(
        d == index.segments.blake3,
        "{}: checksum mismatch: BLAKE3 {d}, index.json records {}",
        loc.uri(),
        index.segments.blake3
    );
    Ok(read_segments(bytes, loc.uri())?)
}

/// The cells of the segment rows: one episode per distinct episode id of a cell (its length the
/// frames of its stored segments).
fn cells_of<'a>(rows: &'a [SegmentRecord], index: &ShardSetIndex) -> anyhow::Result<Cells<'a>> {
    let mut out = Cells::default();
    // (cell, episode) → (stored frames, target fps), in key order for a stable summation order.
    let mut episodes: BTreeMap<(CellKey<'a>, &'a str), (u64, f64)> = BTreeMap::new();
    for (i, r) in rows.iter().enumerate() {
        anyhow::ensure!(
            (r.shard as usize) < index.shards.len(),
            "{INDEX_PARQUET}: row {i} names shard {}, index.json lists {}",
            r.shard,
            index.shards.len()
        );
        let key = (
            r.source.as_str(),
            r.sub_dataset.as_str(),
            r.embodiment.as_str(),
        );
        let cell: &mut Cell<'a> = out.entry(key).or_default();
        let win = cell.windows.get_or_insert_with(WindowsAcc::default);
        win.segments += 1;
        win.windows += r.n_windows;
        let st = cell.storage.get_or_insert_with(StorageAcc::default);
        st.shards.insert(r.shard);
        st.bytes += r.block_bytes;
        // The block: frame table ((n + 1) × u64), encoded frames, then the signal arrays.
        let table_and_frames = r.signals_offset.saturating_sub(r.block_offset);
        st.frame_bytes += table_and_frames.saturating_sub((r.n_frames + 1) * 8);
        *st.layouts.entry(r.layout.as_str()).or_default() += 1;
        let e = episodes
            .entry((key, r.episode_id.as_str()))
            .or_insert((0, r.target_fps));
        e.0 += r.n_frames;
    }
    for ((key, _), (frames, fps)) in episodes {
        if let Some(cell) = out.get_mut(&key) {
            cell.add_episode(None, frames, fps);
        }
    }
    Ok(out)
}

/// The report of the shard set in `dir`.
pub(super) fn collect(dir: &Location, options: &Options) -> anyhow::Result<StatsReport> {
    let index = read_index(dir)?;
    let rows = read_rows(dir, &index)?;
    let windows: u64 = rows.iter().map(|r| r.n_windows).sum();
    anyhow::ensure!(
        windows == index.n_windows && rows.len() as u64 == index.n_segments,
        "{}: index.parquet holds {} segments and {windows} windows, index.json says {} and {}",
        dir.uri(),
        rows.len(),
        index.n_segments,
        index.n_windows
    );
    let all = cells_of(&rows, &index)?;
    let (total, groups) = cells::groups(all, options.by);
    let info = ShardSetInfo {
        format_version: index.format_version,
        n_shards: index.shards.len() as u64,
        shard_bytes: index.shard_bytes,
        bytes_per_frame: if index.n_frames == 0 {
            0.0
        } else {
            index.shard_bytes as f64 / index.n_frames as f64
        },
        index_rows: index.segments.rows,
        frame_codec: serde_json::to_value(&index.frame_codec)?,
        frame_phases: index.frame_phases,
        canvas: serde_json::to_value(&index.canvas)?,
        stats_datasets: index.stats.len() as u64,
        set_digest: index.set_digest.clone(),
        order_digest: index.order.set_digest.clone(),
    };
    Ok(StatsReport {
        format: STATS_FORMAT,
        format_version: STATS_FORMAT_VERSION,
        kind: InputKind::Shards,
        input: dir.uri().to_string(),
        by: options.by,
        geometry: Some(index.geometry),
        total,
        groups,
        rejects: None,
        plan: None,
        shards: Some(info),
        signals: SignalSection::empty(
            SignalStatus::NotApplicable,
            "a shard set's normalisation statistics are in its index.json (stats); run wamdata stats --signals on its episode manifest for the per-slot tables".into(),
        ),
    })
}
