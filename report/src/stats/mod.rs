//! `wamdata stats` as a library ([`collect`] then [`render`] or serialise): input detection, the report types (the `--json` schema,
//! `wamdata.stats` version 1, documented in docs/stats.md), one collector per artifact kind and
//! the human rendering.
//!
//! - [`report`]: the serialisable report; every key is always present (absent sections are
//!   `null`, absent lists empty), so the key structure depends only on the artifact kind.
//! - [`cells`]: aggregation per (source, sub-dataset, embodiment) cell, merged into groups.
//! - [`episodes`], [`curated`], [`plan`]: one collector per table, decoding only the columns
//!   they need, row groups in parallel.
//! - [`signals`]: the per-episode signal tables (slot fill, per-slot statistics), in parallel.
//! - [`render`]: aligned tables with units and thousands separators.
//!
//! - [`shards`]: shard sets, from `index.json` and `index.parquet` alone (no shard file read).

mod cells;
mod curated;
mod episodes;
mod plan;
mod render;
mod report;
mod shards;
mod signals;

use anyhow::Context;
use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactKind, ArtifactManifest};
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::curated::CURATED_FILE;
use wamdata_manifests::episode::EPISODES_FILE;
use wamdata_manifests::plan::PLAN_FILE;
use wamdata_manifests::progress::Progress;
use wamdata_manifests::projection::ProjectedReader;
use wamdata_manifests::store::Location;
use wamdata_shards::index::INDEX_JSON;

pub use render::render;
pub(crate) use report::InputKind;
pub use report::{GroupBy, StatsReport};

/// Manifests with at most this many episodes get their signal tables read by default.
pub const SIGNALS_AUTO_LIMIT: u64 = 1_000;

/// When the per-episode signal tables are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignalsPolicy {
    /// For manifests of at most [`SIGNALS_AUTO_LIMIT`] episodes.
    Auto,
    /// Always (`--signals`).
    Always,
    /// Never (`--no-signals`).
    Never,
}

/// What the report is asked for.
#[derive(Debug, Clone)]
pub struct Options {
    /// The grouping of `groups`.
    pub by: GroupBy,
    /// Whether the signal tables are read.
    pub signals: SignalsPolicy,
    /// Clip geometry of the window counts of a curated manifest (a plan records its own).
    pub geometry: ClipGeometry,
}

/// Reads the artifact at `path` and computes its report; reading the signal tables reports to
/// `progress`.
pub fn collect(
    path: &str,
    options: &Options,
    progress: &dyn Progress,
) -> anyhow::Result<StatsReport> {
    let dir = Location::parse(path)?;
    let kind = detect(&dir)?;
    match kind {
        InputKind::Episodes => episodes::collect(&dir, options, progress),
        InputKind::Curated => curated::collect(&dir, options),
        InputKind::Plan => plan::collect(&dir, options),
        InputKind::Shards => shards::collect(&dir, options),
    }
}

/// The kind of artifact `dir` holds: from its `wamdata.json`, else from the table it holds.
fn detect(dir: &Location) -> anyhow::Result<InputKind> {
    let manifest = dir.join(ARTIFACT_FILE)?;
    if manifest.exists()? {
        let bytes = manifest.read()?;
        let m = ArtifactManifest::from_json_bytes(&bytes, manifest.uri())?;
        return match m.kind {
            ArtifactKind::Episodes => Ok(InputKind::Episodes),
            ArtifactKind::Curated => Ok(InputKind::Curated),
            ArtifactKind::Plan => Ok(InputKind::Plan),
            ArtifactKind::Shards => Ok(InputKind::Shards),
            other => anyhow::bail!(
                "{}: kind '{}' is not an artifact wamdata stats reads (episode manifest, curated manifest, plan, shard set)",
                manifest.uri(),
                serde_json::to_value(other)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default()
            ),
        };
    }
    for (file, kind) in [
        (INDEX_JSON, InputKind::Shards),
        (PLAN_FILE, InputKind::Plan),
        (CURATED_FILE, InputKind::Curated),
        (EPISODES_FILE, InputKind::Episodes),
    ] {
        if dir.join(file)?.exists()? {
            return Ok(kind);
        }
    }
    anyhow::bail!(
        "{}: no {ARTIFACT_FILE}, {INDEX_JSON}, {PLAN_FILE}, {CURATED_FILE} or {EPISODES_FILE} here; give an episode manifest, curated manifest, plan or shard set directory",
        dir.uri()
    )
}

/// Opens table `name` of `dir` for a projected read of `columns`.
fn open_table(
    dir: &Location,
    name: &str,
    spec: wamdata_manifests::table::TableSpec,
    columns: &[&str],
) -> anyhow::Result<ProjectedReader> {
    let loc = dir.join(name)?;
    let bytes = loc
        .read()
        .with_context(|| format!("cannot read {}", loc.uri()))?;
    Ok(ProjectedReader::open(bytes, spec, loc.uri(), columns)?)
}
