//! The shard stage: mixture plan directory (+ episode manifest, shard config file) → shard-set
//! directory with its `wamdata.json`; the entry point of `wamdata shard`.
//!
//! The episode manifest is [`ShardRequest::episodes`], or found through the lineage: the plan's
//! `wamdata.json` names the curated directory it was made from, whose `wamdata.json` names the
//! episode manifest. Every file read is checked against the `wamdata.json` of its directory (a
//! mixed directory is refused naming the file).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use wamdata_manifests::artifact::{
    ARTIFACT_FILE, ArtifactKind, ArtifactManifest, InputDigest, OutputFile,
};
use wamdata_manifests::artifact_io::{
    Artifact, ArtifactIoError, ArtifactWriter, Staging, check_output, read_checked,
};
use wamdata_manifests::curated::{CURATED_FILE, CuratedRecord, read_curated};
use wamdata_manifests::episode::{EPISODES_FILE, read_episodes};
use wamdata_manifests::index_map::{INDEX_MAPS_FILE, IndexMapCatalog};
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PlanRecord, PlanSummary, read_plan};
use wamdata_manifests::progress::Progress;
use wamdata_manifests::store::{Location, StoreError};
use wamdata_manifests::table::TableError;

use crate::config::{ConfigError, ShardConfig};
use crate::error::ShardError;
use crate::index::{INDEX_JSON, INDEX_PARQUET, SEGMENTS_TABLE, ShardSetIndex, SourceEntry};
use crate::writer::{WriteInputs, WriteSummary, write_shard_set};

/// The check that a plan only names what its curated manifest kept
/// (`wamdata_mixture::check_plan`, passed in: this crate does not depend on the mixture crate);
/// the error is the problem found.
pub type PlanCheck = fn(&[PlanRecord], &[CuratedRecord]) -> Result<(), String>;

/// What `wamdata shard` is asked to do.
#[derive(Debug, Clone)]
pub struct ShardRequest {
    /// The mixture plan directory as given (recorded so in `wamdata.json`).
    pub plan: String,
    /// The shard-set directory to write (local in this version).
    pub out: String,
    /// The shard config (TOML); the defaults when `None`.
    pub config: Option<PathBuf>,
    /// The episode manifest directory; found through the plan's lineage when `None`.
    pub episodes: Option<String>,
    /// Write into `out` even when it holds another stage's artifact.
    pub force: bool,
    /// The plan-vs-curated-manifest check, made before anything is written.
    pub check_plan: PlanCheck,
}

/// What a shard run wrote (`wamdata shard --json` prints it).
#[derive(Debug, Clone, Serialize)]
pub struct ShardSummary {
    /// The shard set written.
    pub out: String,
    /// Episodes read.
    pub n_episodes: u64,
    /// Shard files.
    pub n_shards: u64,
    /// Segments stored.
    pub n_segments: u64,
    /// Planned segments too short for a window (not stored).
    pub n_skipped_segments: u64,
    /// Frames stored.
    pub n_frames: u64,
    /// Windows (samples per epoch).
    pub n_windows: u64,
    /// Bytes of the shard files.
    pub shard_bytes: u64,
    /// Shard bytes per stored frame.
    pub bytes_per_frame: f64,
    /// The source videos' bytes per used frame (all cameras of the canvas together).
    pub source_bytes_per_frame: f64,
    /// Wall time of the write, seconds.
    pub seconds: f64,
    /// Frames written per second.
    pub frames_per_s: f64,
    /// The digest of the whole set.
    pub set_digest: String,
    /// Per source: shards, segments, frames, windows, bytes.
    pub sources: Vec<SourceEntry>,
}

/// Why a shard run failed.
#[derive(Debug, thiserror::Error)]
pub enum ShardStageError {
    /// A location that cannot be parsed, read or written.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// An input or output artifact directory refused (foreign `--out`, a file whose digest
    /// differs from its `wamdata.json`).
    #[error(transparent)]
    Artifact(#[from] ArtifactIoError),
    /// The plan, curated or episode table is unreadable.
    #[error(transparent)]
    Table(#[from] TableError),
    /// Writing the shard set failed.
    #[error(transparent)]
    Shard(#[from] ShardError),
    /// The shard config file cannot be read.
    #[error("cannot read the shard config {file}")]
    ReadConfig {
        /// The config file.
        file: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The shard config file is not a valid config.
    #[error("{file}")]
    Config {
        /// The config file.
        file: String,
        /// What is wrong with it.
        #[source]
        source: ConfigError,
    },
    /// `plan.json` is not a plan summary.
    #[error("{file}: not a plan summary")]
    PlanSummary {
        /// `plan.json`.
        file: String,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The plan names what its curated manifest did not keep.
    #[error("{plan}: {problem} (curated manifest {curated})")]
    PlanCheck {
        /// `plan.parquet`.
        plan: String,
        /// The curated manifest's `curated.parquet`.
        curated: String,
        /// The first problem found.
        problem: String,
    },
    /// A `wamdata.json` on the lineage cannot be read.
    #[error("cannot read {file} to find the inputs (pass --episodes)")]
    Lineage {
        /// The `wamdata.json`.
        file: String,
        /// Why.
        #[source]
        source: Box<ArtifactIoError>,
    },
    /// No input on the lineage holds the file looked for.
    #[error("{0}; pass --episodes")]
    NoLineage(Box<ArtifactIoError>),
    /// `index_maps.json` of the episode manifest is unreadable.
    #[error(transparent)]
    IndexMaps(wamdata_manifests::index_map::CatalogError),
    /// `--out` is not a local directory.
    #[error("{out}: the shard set must be written to a local directory in this version")]
    NotLocal {
        /// The output as given.
        out: String,
    },
    /// A file the shard writer published cannot be read back.
    #[error("cannot read back {file}")]
    ReadBack {
        /// The file.
        file: &'static str,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The input of the artifact at `dir` (its `wamdata.json` inputs) that holds the file `want`.
fn follow_lineage(dir: &Location, want: &str) -> Result<Location, ShardStageError> {
    let artifact = Artifact::open(dir, None).map_err(|source| ShardStageError::Lineage {
        file: format!("{}/{ARTIFACT_FILE}", dir.uri().trim_end_matches('/')),
        source: Box::new(source),
    })?;
    artifact
        .input_holding(want)
        .map_err(|e| ShardStageError::NoLineage(Box::new(e)))
}

/// Reads the shard config `config` (its path), or the defaults.
fn read_config(config: Option<&Path>) -> Result<ShardConfig, ShardStageError> {
    let Some(p) = config else {
        return Ok(ShardConfig::default());
    };
    let file = p.display().to_string();
    let text = std::fs::read_to_string(p).map_err(|source| ShardStageError::ReadConfig {
        file: file.clone(),
        source,
    })?;
    ShardConfig::from_toml_str(&text).map_err(|source| ShardStageError::Config { file, source })
}

/// The plan directory's files, read and checked.
struct PlanInput {
    records: Vec<PlanRecord>,
    summary: PlanSummary,
    /// `plan.parquet`'s bytes (their digest is recorded).
    bytes: bytes::Bytes,
}

/// Reads `plan.parquet` and `plan.json` of `plan_dir` and checks the plan against its curated
/// manifest (found through the lineage; without one, only an `episodes` given lets the run go
/// on, unchecked).
fn read_plan_dir(
    plan_dir: &Location,
    episodes_given: bool,
    check: PlanCheck,
) -> Result<PlanInput, ShardStageError> {
    let plan_loc = plan_dir.join(PLAN_FILE)?;
    let bytes = read_checked(plan_dir, PLAN_FILE)?;
    let records = read_plan(bytes.clone(), plan_loc.uri())?;
    let summary_loc = plan_dir.join(PLAN_SUMMARY_FILE)?;
    let summary: PlanSummary = serde_json::from_slice(&read_checked(plan_dir, PLAN_SUMMARY_FILE)?)
        .map_err(|source| ShardStageError::PlanSummary {
            file: summary_loc.uri().to_string(),
            source,
        })?;
    // The plan must only name what its curated manifest kept (a plan is a file: it can be
    // edited or paired with another manifest), checked before anything is written.
    match follow_lineage(plan_dir, CURATED_FILE) {
        Ok(curated_dir) => {
            let c_loc = curated_dir.join(CURATED_FILE)?;
            let curated = read_curated(read_checked(&curated_dir, CURATED_FILE)?, c_loc.uri())?;
            check(&records, &curated).map_err(|problem| ShardStageError::PlanCheck {
                plan: plan_loc.uri().to_string(),
                curated: c_loc.uri().to_string(),
                problem,
            })?;
        }
        Err(e) if !episodes_given => return Err(e),
        Err(e) => tracing::warn!("the plan is not checked against its curated manifest: {e}"),
    }
    Ok(PlanInput {
        records,
        summary,
        bytes,
    })
}

/// The declarations of the episode rows' index maps (a manifest written before ingest recorded
/// them has none: the shard index then carries none, and predict needs `--sources`).
fn read_index_maps(episodes_dir: &Location) -> Result<Option<IndexMapCatalog>, ShardStageError> {
    let maps_loc = episodes_dir.join(INDEX_MAPS_FILE)?;
    if !maps_loc.exists()? {
        tracing::warn!(
            "{}: not found; the shard index records no index maps",
            maps_loc.uri()
        );
        return Ok(None);
    }
    let b = read_checked(episodes_dir, INDEX_MAPS_FILE)?;
    IndexMapCatalog::from_json_bytes(&b, maps_loc.uri())
        .map(Some)
        .map_err(ShardStageError::IndexMaps)
}

/// Writes the shard set of the plan `request.plan` into `request.out`: refuses a foreign `out`
/// (unless `force`) before any work, reads the config, the plan (checked against its curated
/// manifest) and the episode manifest, writes shards, index and `wamdata.json`, and returns the
/// summary.
pub fn run(
    request: &ShardRequest,
    progress: &dyn Progress,
) -> Result<ShardSummary, ShardStageError> {
    let out_loc = Location::parse(&request.out)?;
    check_output(&out_loc, ArtifactKind::Shards, request.force)?;
    let t0 = Instant::now();
    let cfg = read_config(request.config.as_deref())?;
    let plan_dir = Location::parse(&request.plan)?;
    let plan = read_plan_dir(&plan_dir, request.episodes.is_some(), request.check_plan)?;
    let episodes_dir = match &request.episodes {
        Some(e) => Location::parse(e)?,
        None => follow_lineage(&follow_lineage(&plan_dir, CURATED_FILE)?, EPISODES_FILE)?,
    };
    let ep_loc = episodes_dir.join(EPISODES_FILE)?;
    let ep_bytes = read_checked(&episodes_dir, EPISODES_FILE)?;
    let ep_rows = read_episodes(ep_bytes.clone(), ep_loc.uri())?;
    let index_maps = read_index_maps(&episodes_dir)?;

    let Some(out_dir) = out_loc.as_local().map(Path::to_path_buf) else {
        return Err(ShardStageError::NotLocal {
            out: request.out.clone(),
        });
    };
    let inputs = WriteInputs {
        plan: &plan.records,
        geometry: plan.summary.geometry,
        episodes: &ep_rows,
        episodes_dir: &episodes_dir,
        index_maps: index_maps.as_ref(),
    };
    let s = write_shard_set(&inputs, &cfg, &out_dir, progress)?;

    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Shards,
        "shard",
        env!("CARGO_PKG_VERSION"),
        serde_json::json!({ "shard": cfg, "geometry": plan.summary.geometry }),
    );
    manifest.inputs = vec![
        InputDigest::of(request.plan.clone(), &plan.bytes),
        InputDigest::of(
            request
                .episodes
                .clone()
                .unwrap_or_else(|| episodes_dir.uri().to_string()),
            &ep_bytes,
        ),
    ];
    record_outputs(&out_loc, &out_dir, manifest, &s)?;
    let seconds = t0.elapsed().as_secs_f64();
    Ok(summarise(&s, &s.index, out_loc.uri(), seconds))
}

/// Writes the shard set's `wamdata.json`: the shard writer publishes its own files (an earlier
/// set stays whole until then), so they are recorded, not put; the refusal of a foreign `out`
/// was made before any work.
fn record_outputs(
    out_loc: &Location,
    out_dir: &Path,
    manifest: ArtifactManifest,
    s: &WriteSummary,
) -> Result<(), ShardStageError> {
    let index = &s.index;
    let w = ArtifactWriter::create(out_loc, manifest, Staging::InPlace, true)?;
    let index_json =
        std::fs::read(out_dir.join(INDEX_JSON)).map_err(|source| ShardStageError::ReadBack {
            file: INDEX_JSON,
            source,
        })?;
    w.record(OutputFile::of(INDEX_JSON, &index_json))?;
    w.record(OutputFile {
        path: INDEX_PARQUET.into(),
        table: Some(format!(
            "{}/{}",
            SEGMENTS_TABLE.name, SEGMENTS_TABLE.version
        )),
        rows: Some(index.segments.rows),
        bytes: index.segments.bytes,
        blake3: index.segments.blake3.clone(),
    })?;
    for sh in &index.shards {
        w.record(OutputFile {
            path: sh.file.clone(),
            table: None,
            rows: None,
            bytes: sh.bytes,
            blake3: sh.blake3.clone(),
        })?;
    }
    w.finish([
        ("episodes", s.n_episodes),
        ("shards", index.shards.len() as u64),
        ("segments", index.n_segments),
        ("frames", index.n_frames),
        ("windows", index.n_windows),
        ("shard_bytes", index.shard_bytes),
        ("skipped_segments", s.n_skipped_segments),
    ])?;
    Ok(())
}

fn summarise(s: &WriteSummary, index: &ShardSetIndex, out: &str, seconds: f64) -> ShardSummary {
    let frames = index.n_frames.max(1) as f64;
    ShardSummary {
        out: out.to_string(),
        n_episodes: s.n_episodes,
        n_shards: index.shards.len() as u64,
        n_segments: index.n_segments,
        n_skipped_segments: s.n_skipped_segments,
        n_frames: index.n_frames,
        n_windows: index.n_windows,
        shard_bytes: index.shard_bytes,
        bytes_per_frame: index.shard_bytes as f64 / frames,
        source_bytes_per_frame: s.source_bytes_estimate / frames,
        seconds,
        frames_per_s: index.n_frames as f64 / seconds.max(1e-9),
        set_digest: index.set_digest.clone(),
        sources: index.sources.clone(),
    }
}
