//! The ingest stage: [`run`] reads the sources config, stages remote roots ([`crate::remote`]),
//! builds the sources, runs [`ingest`] and writes the episode manifest (`episodes.parquet`,
//! `rejects.parquet`, `signals/<episode_id>.parquet`, `index_maps.json`, `wamdata.json`) through
//! [`ArtifactWriter`].
//!
//! The batch runner [`ingest`]: every listed episode of every source read in parallel (rayon),
//! each ending in the episode rows or the reject rows, sorted by episode id so the output does
//! not depend on the thread count. Sub-task segments (AgiBot `label_info.action_config`) are
//! collected beside the rows ([`IngestRun::sub_tasks`]) for the episode table's `sub_tasks`
//! column, and the declarations of the index maps the rows name ([`IngestRun::index_maps`],
//! `index_maps.json`).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest, InputDigest};
use wamdata_manifests::artifact_io::{ArtifactIoError, ArtifactWriter, Staging};
use wamdata_manifests::episode::{
    EPISODES_FILE, EPISODES_TABLE, EpisodeRecord, SubTask, SubTasks, write_episodes_with_sub_tasks,
};
use wamdata_manifests::id::EpisodeId;
use wamdata_manifests::index_map::{INDEX_MAPS_FILE, IndexMapCatalog, IndexMapConfig};
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_manifests::reason::Reason;
use wamdata_manifests::rejects::{REJECTS_FILE, REJECTS_TABLE, RejectRecord, write_rejects};
use wamdata_manifests::signals::{SIGNALS_TABLE, SignalTable, write_signals};
use wamdata_manifests::store::{Location, StoreError};
use wamdata_manifests::table::TableError;

use crate::config::SourcesFile;
use crate::remote::{StageError, StageReport, default_cache_dir, is_remote_root, stage_root};
use crate::source::{EpisodeHandle, Source, SourceError, signals_path};

/// What `wamdata ingest` is asked to do: the inputs as the user gave them.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct IngestRequest {
    /// The sources config (`sources.toml`; roots are relative to it).
    pub config: PathBuf,
    /// The episode-manifest directory to write (a path or an object-store URL).
    pub out: String,
    /// Replace `out` even when it is a non-empty directory that is not an earlier ingest output.
    pub force: bool,
    /// Where remote roots are staged (default: [`default_cache_dir`]).
    pub cache: Option<PathBuf>,
}

/// The error a signal sink returns (it is kept as the source of [`IngestError::Sink`]).
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// A failure that stops the run: an unreadable config, a source that cannot be staged, built or
/// listed, the signal sink failing, or the manifest not being written.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The sources config cannot be read.
    #[error("cannot read the sources config {}", path.display())]
    ReadConfig {
        /// The config file.
        path: PathBuf,
        /// The I/O failure.
        #[source]
        source: std::io::Error,
    },
    /// A source has a remote root and there is no directory to stage it in.
    #[error(
        "source '{source_name}' has a remote root but neither --cache nor $XDG_CACHE_HOME / \
         $HOME is set; pass --cache DIR"
    )]
    NoCacheDir {
        /// The source.
        source_name: String,
    },
    /// A whole source failed.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A remote root could not be staged.
    #[error(transparent)]
    Stage(Box<StageError>),
    /// Writing a signal table failed.
    #[error("cannot write the signals of {episode}")]
    Sink {
        /// The episode.
        episode: String,
        /// What failed.
        #[source]
        source: SinkError,
    },
    /// The output location is not a valid path or URL.
    #[error(transparent)]
    Out(Box<StoreError>),
    /// The config cannot be recorded in `wamdata.json`.
    #[error("cannot record the sources config in wamdata.json")]
    RecordConfig(#[source] serde_json::Error),
    /// A table of the manifest cannot be encoded.
    #[error(transparent)]
    Table(#[from] TableError),
    /// The manifest cannot be written (a refused or unwritable output).
    #[error(transparent)]
    Write(Box<ArtifactIoError>),
}

// the large errors are boxed, so a `Result<_, IngestError>` stays small
impl From<StageError> for IngestError {
    fn from(e: StageError) -> IngestError {
        IngestError::Stage(Box::new(e))
    }
}

impl From<StoreError> for IngestError {
    fn from(e: StoreError) -> IngestError {
        IngestError::Out(Box::new(e))
    }
}

impl From<ArtifactIoError> for IngestError {
    fn from(e: ArtifactIoError) -> IngestError {
        IngestError::Write(Box::new(e))
    }
}

/// Runs the ingest stage: reads and parses `request.config` (recorded in `wamdata.json` as an
/// input, with its digest), refuses a foreign output before any work, stages remote roots,
/// builds the sources, reads every episode ([`ingest`]) and writes the episode manifest to
/// `request.out`. Returns the summary; a source that contributes no episode is listed in
/// [`IngestSummary::empty_sources`], not an error.
pub fn run(request: &IngestRequest, progress: &dyn Progress) -> Result<IngestSummary, IngestError> {
    let config = &request.config;
    let text = std::fs::read_to_string(config).map_err(|source| IngestError::ReadConfig {
        path: config.clone(),
        source,
    })?;
    let file = SourcesFile::parse(&text, &config.display().to_string())?;
    let config_dir = config_dir(config);

    // the output is checked before any work, so a refusal costs nothing
    let out = Location::parse(&request.out)?;
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Episodes,
        "ingest",
        env!("CARGO_PKG_VERSION"),
        serde_json::to_value(&file).map_err(IngestError::RecordConfig)?,
    );
    manifest.inputs = vec![InputDigest::of_config_file(config, &text)];
    let mut target = ArtifactWriter::create(&out, manifest, Staging::Swap, request.force)?;

    let (sources, staged) = build_sources(&file, &config_dir, request, progress)?;
    // a staged root: its URL (the provenance), its bytes, the digest of what was listed
    for r in &staged {
        target.add_input(InputDigest {
            uri: r.url.clone(),
            bytes: r.bytes,
            blake3: r.listing_blake3.clone(),
        });
    }
    let sink = |t: &SignalTable| -> Result<(), SinkError> {
        let rel = signals_path(&t.episode_id);
        let bytes = write_signals(t, &rel)?;
        target.put_table(&rel, bytes, SIGNALS_TABLE, t.len() as u64)?;
        Ok(())
    };
    let result = ingest(&sources, progress, &sink)?;

    let episodes_bytes =
        write_episodes_with_sub_tasks(&result.episodes, &result.sub_tasks, EPISODES_FILE)?;
    let rejects_bytes = write_rejects(&result.rejects, REJECTS_FILE)?;
    // every source kind has a reader: none is skipped
    let mut summary = result.summary(Vec::new());
    summary.staged_roots = staged;
    target.put_table(
        EPISODES_FILE,
        episodes_bytes,
        EPISODES_TABLE,
        result.episodes.len() as u64,
    )?;
    target.put_table(
        REJECTS_FILE,
        rejects_bytes,
        REJECTS_TABLE,
        result.rejects.len() as u64,
    )?;
    target.put(INDEX_MAPS_FILE, result.index_maps.to_json_bytes())?;
    target.sort_outputs()?;
    target.finish([
        ("episodes", summary.episodes),
        ("rejects", summary.rejects),
        ("frames", summary.frames),
        ("uncovered_frames", summary.uncovered_frames),
        ("skipped_sources", summary.skipped_sources.len() as u64),
        (
            "sub_tasks",
            result.sub_tasks.values().map(|v| v.len() as u64).sum(),
        ),
    ])?;
    Ok(summary)
}

/// The directory the config's relative roots are resolved against (`.` for a bare file name).
fn config_dir(config: &Path) -> PathBuf {
    match config.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The built sources and the staged roots.
type BuiltSources = (Vec<Box<dyn Source>>, Vec<StageReport>);

/// Stages each remote root into the cache, then builds every source of `file`.
fn build_sources(
    file: &SourcesFile,
    config_dir: &Path,
    request: &IngestRequest,
    progress: &dyn Progress,
) -> Result<BuiltSources, IngestError> {
    let mut staged: Vec<StageReport> = Vec::new();
    let mut sources: Vec<Box<dyn Source>> = Vec::new();
    for s in &file.sources {
        let mut s = s.clone();
        let common = s.common();
        if is_remote_root(&common.root) {
            let cache = match &request.cache {
                Some(c) => c.clone(),
                None => default_cache_dir().ok_or_else(|| IngestError::NoCacheDir {
                    source_name: common.name.clone(),
                })?,
            };
            let report = stage_root(&common.name, s.kind(), &common.root, &cache, progress)?;
            tracing::info!(
                source = %common.name,
                url = %common.root,
                local = %report.local_root.display(),
                fetched = report.fetched_objects,
                reused = report.reused_objects,
                "remote root staged"
            );
            s.set_root(report.local_root.display().to_string());
            staged.push(report);
        }
        sources.push(s.build(config_dir)?);
    }
    Ok((sources, staged))
}

/// The rows of one ingest run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IngestRun {
    /// Episode rows, sorted by id.
    pub episodes: Vec<EpisodeRecord>,
    /// Reject rows, sorted by id.
    pub rejects: Vec<RejectRecord>,
    /// Sub-task segments of the kept episodes that have any, by episode id.
    pub sub_tasks: SubTasks,
    /// Target frames not covered by a native sample within half a native period, summed.
    pub uncovered_frames: u64,
    /// The index maps the kept rows name (`index_maps.json`).
    pub index_maps: IndexMapCatalog,
    /// Episodes each source listed, by source name (every source, including one that listed
    /// none), so that a source which contributes nothing is seen.
    pub listed: std::collections::BTreeMap<String, u64>,
}

/// Lists every source, then reads every episode in parallel; `sink` stores each episode's
/// signal table (called from worker threads) before its row is kept.
pub fn ingest(
    sources: &[Box<dyn Source>],
    progress: &dyn Progress,
    sink: &(dyn Fn(&SignalTable) -> Result<(), SinkError> + Sync),
) -> Result<IngestRun, IngestError> {
    let mut handles: Vec<(usize, EpisodeHandle)> = Vec::new();
    let mut listed = std::collections::BTreeMap::new();
    for (i, s) in sources.iter().enumerate() {
        let before = handles.len();
        handles.extend(s.episodes()?.map(|h| (i, h)));
        *listed.entry(s.name().to_string()).or_insert(0) += (handles.len() - before) as u64;
    }
    progress.start(Phase::new("ingest", "episodes", handles.len() as u64));
    enum Out {
        Kept(Box<EpisodeRecord>, u64, Vec<SubTask>, Box<IndexMapConfig>),
        Rejected(RejectRecord),
    }
    let outs: Vec<Result<Out, IngestError>> = handles
        .par_iter()
        .map(|(i, h)| {
            let s = &sources[*i];
            let read = s.read(h).and_then(|ep| {
                let subs = crate::agibot::episode_sub_tasks(h, &ep)?;
                Ok((ep, subs))
            });
            let r = match read {
                Ok((ep, subs)) => {
                    sink(&ep.signals).map_err(|source| IngestError::Sink {
                        episode: ep.record.episode_id.to_string(),
                        source,
                    })?;
                    Out::Kept(
                        Box::new(ep.record),
                        ep.uncovered_frames,
                        subs,
                        Box::new(ep.index_map),
                    )
                }
                Err(rej) => Out::Rejected(RejectRecord {
                    episode_id: EpisodeId::derive(s.name(), &rej.native_id).unwrap_or_else(|_| {
                        EpisodeId::from_stored(format!("{}-invalid", s.name()))
                    }),
                    source: s.name().to_string(),
                    sub_dataset: h.sub_dataset.clone(),
                    native_id: rej.native_id,
                    reason: rej.reason,
                    file: rej.file,
                    field: rej.field,
                    message: rej.message,
                }),
            };
            progress.advance(1);
            Ok(r)
        })
        .collect();
    progress.finish();
    let mut run = IngestRun {
        index_maps: IndexMapCatalog::new(),
        listed,
        ..IngestRun::default()
    };
    for o in outs {
        match o? {
            Out::Kept(r, _, _, map) if run.index_maps.insert(&map).is_err() => {
                // another source declared a different map under this id: the id in the
                // episode table would be ambiguous
                run.rejects.push(reject_row(
                    &r,
                    "sources.toml",
                    "index_map.id",
                    format!(
                        "another source declares a different index map with the id '{}'; give each map its own id",
                        map.id
                    ),
                ));
            }
            Out::Kept(r, u, subs, _) => {
                run.uncovered_frames += u;
                if !subs.is_empty() {
                    // a duplicate id keeps the first row's segments (the later row is a reject)
                    run.sub_tasks.entry(r.episode_id.clone()).or_insert(subs);
                }
                run.episodes.push(*r);
            }
            Out::Rejected(r) => run.rejects.push(r),
        }
    }
    run.episodes.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
    // a native id listed twice: the later rows become rejects (ids must be unique)
    let mut kept: Vec<EpisodeRecord> = Vec::with_capacity(run.episodes.len());
    for r in std::mem::take(&mut run.episodes) {
        if kept.last().is_some_and(|k| k.episode_id == r.episode_id) {
            run.rejects.push(reject_row(
                &r,
                &r.native_signal_uri,
                "<id>",
                "the episode is listed twice".into(),
            ));
        } else {
            kept.push(r);
        }
    }
    run.episodes = kept;
    run.rejects.sort_by(|a, b| {
        (&a.episode_id, &a.file, &a.message).cmp(&(&b.episode_id, &b.file, &b.message))
    });
    Ok(run)
}

/// The reject row of an episode that was read but cannot be kept (`ingest.invalid_metadata`).
fn reject_row(r: &EpisodeRecord, file: &str, field: &str, message: String) -> RejectRecord {
    RejectRecord {
        episode_id: r.episode_id.clone(),
        source: r.source.clone(),
        sub_dataset: r.sub_dataset.clone(),
        native_id: r.native_id.clone(),
        reason: Reason::InvalidMetadata,
        file: file.to_string(),
        field: field.to_string(),
        message,
    }
}

/// Totals of one sub-dataset.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SubDatasetSummary {
    /// Source name.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Episodes in the manifest.
    pub episodes: u64,
    /// Frames at the native rate.
    pub native_frames: u64,
    /// Frames at the target fps.
    pub frames: u64,
    /// Hours at the target fps.
    pub hours: f64,
    /// Rejected episodes.
    pub rejects: u64,
    /// Whether this robot data's index maps map nothing (action and state fully masked, the
    /// native columns kept), as for a LeRobot dataset declared without an index map: its
    /// episodes train the world stream only. Egocentric video is fully masked by design and is
    /// not flagged; false when the sub-dataset has no episode.
    pub fully_masked: bool,
}

/// A source that was not ingested (its kind has no reader yet).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SkippedSource {
    /// Source name.
    pub source: String,
    /// Its kind.
    pub kind: String,
    /// Why.
    pub message: String,
}

/// One reject, as the summary quotes it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RejectExample {
    /// The episode.
    pub episode_id: String,
    /// The file the problem is in.
    pub file: String,
    /// The field (or `<id>`, `<video>`, ...).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// A source that contributes no episode to the manifest: it listed none, or every episode it
/// listed was rejected. `wamdata ingest` fails on one unless told `--allow-empty`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EmptySource {
    /// Source name.
    pub source: String,
    /// Episodes it listed.
    pub listed: u64,
    /// Of them rejected (all of them, unless a listed episode neither became a row nor a
    /// reject, which the runner does not allow).
    pub rejects: u64,
    /// The commonest reject reason code among them (ties: the first code in order), absent
    /// when the source listed nothing.
    pub commonest_reason: Option<String>,
    /// How many rejects have that reason.
    pub commonest_count: u64,
    /// The first reject (by episode id) with that reason.
    pub example: Option<RejectExample>,
}

impl std::fmt::Display for EmptySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (&self.commonest_reason, &self.example) {
            (Some(code), Some(ex)) => write!(
                f,
                "source '{}' kept no episode: {} of {} listed were rejected, {} of them for {code} \
                 (e.g. {}: {} field '{}': {})",
                self.source,
                self.rejects,
                self.listed,
                self.commonest_count,
                ex.episode_id,
                ex.file,
                ex.field,
                ex.message
            ),
            _ => write!(
                f,
                "source '{}' listed no episode: check its root, its dataset paths and its camera \
                 keys",
                self.source
            ),
        }
    }
}

/// The summary `wamdata ingest` prints (`--json`: this object).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IngestSummary {
    /// Episodes in the manifest.
    pub episodes: u64,
    /// Frames at the target fps.
    pub frames: u64,
    /// Hours at the target fps.
    pub hours: f64,
    /// Rejected episodes.
    pub rejects: u64,
    /// Target frames farther than half a native period from any native sample.
    pub uncovered_frames: u64,
    /// Per source (its sub-datasets summed; `sub_dataset` is empty), sorted.
    pub sources: Vec<SubDatasetSummary>,
    /// Per source and sub-dataset, sorted.
    pub sub_datasets: Vec<SubDatasetSummary>,
    /// Rejects per reason code.
    pub rejects_by_reason: std::collections::BTreeMap<String, u64>,
    /// Sources not ingested.
    pub skipped_sources: Vec<SkippedSource>,
    /// Sources that were read but contribute no episode (listed none, or every one rejected).
    pub empty_sources: Vec<EmptySource>,
    /// Remote roots staged into the local cache before reading (absent when none).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub staged_roots: Vec<crate::remote::StageReport>,
}

impl IngestRun {
    /// The summary of the run.
    pub fn summary(&self, skipped_sources: Vec<SkippedSource>) -> IngestSummary {
        let mut subs: std::collections::BTreeMap<(String, String), SubDatasetSummary> =
            Default::default();
        let entry = |m: &mut std::collections::BTreeMap<(String, String), SubDatasetSummary>,
                     s: &str,
                     d: &str| {
            m.entry((s.to_string(), d.to_string()))
                .or_insert_with(|| SubDatasetSummary {
                    source: s.to_string(),
                    sub_dataset: d.to_string(),
                    episodes: 0,
                    native_frames: 0,
                    frames: 0,
                    hours: 0.0,
                    rejects: 0,
                    fully_masked: false,
                })
                .clone()
        };
        let maps_nothing = |id: &str| {
            self.index_maps
                .maps
                .get(id)
                .is_some_and(|m| m.action.is_empty() && m.state.is_empty())
        };
        for r in &self.episodes {
            entry(&mut subs, &r.source, &r.sub_dataset);
            if let Some(e) = subs.get_mut(&(r.source.clone(), r.sub_dataset.clone())) {
                let masked = r.source_type != wamdata_manifests::episode::SourceType::Human
                    && maps_nothing(&r.index_map_id);
                e.fully_masked = if e.episodes == 0 {
                    masked
                } else {
                    e.fully_masked && masked
                };
                e.episodes += 1;
                e.native_frames += r.num_frames;
                e.frames += r.num_target_frames;
                e.hours += r.num_target_frames as f64 / r.target_fps / 3600.0;
            }
        }
        let mut by_reason = std::collections::BTreeMap::new();
        for r in &self.rejects {
            entry(&mut subs, &r.source, &r.sub_dataset);
            if let Some(e) = subs.get_mut(&(r.source.clone(), r.sub_dataset.clone())) {
                e.rejects += 1;
            }
            *by_reason.entry(r.reason.code().to_string()).or_insert(0) += 1;
        }
        let sub_datasets: Vec<SubDatasetSummary> = subs.into_values().collect();
        let empty_sources = self.empty_sources(&sub_datasets);
        let mut sources: Vec<SubDatasetSummary> = Vec::new();
        for d in &sub_datasets {
            match sources.last_mut() {
                Some(s) if s.source == d.source => {
                    s.fully_masked = match (s.episodes, d.episodes) {
                        (_, 0) => s.fully_masked,
                        (0, _) => d.fully_masked,
                        _ => s.fully_masked && d.fully_masked,
                    };
                    s.episodes += d.episodes;
                    s.native_frames += d.native_frames;
                    s.frames += d.frames;
                    s.hours += d.hours;
                    s.rejects += d.rejects;
                }
                _ => sources.push(SubDatasetSummary {
                    sub_dataset: String::new(),
                    ..d.clone()
                }),
            }
        }
        IngestSummary {
            sources,
            episodes: self.episodes.len() as u64,
            frames: sub_datasets.iter().map(|s| s.frames).sum(),
            hours: sub_datasets.iter().map(|s| s.hours).sum(),
            rejects: self.rejects.len() as u64,
            uncovered_frames: self.uncovered_frames,
            sub_datasets,
            rejects_by_reason: by_reason,
            skipped_sources,
            empty_sources,
            staged_roots: Vec::new(),
        }
    }

    /// The sources that kept no episode, in name order, each with its commonest reject reason.
    fn empty_sources(&self, sub_datasets: &[SubDatasetSummary]) -> Vec<EmptySource> {
        let mut names: std::collections::BTreeSet<&str> =
            self.listed.keys().map(String::as_str).collect();
        names.extend(sub_datasets.iter().map(|d| d.source.as_str()));
        let mut out = Vec::new();
        for name in names {
            let kept: u64 = sub_datasets
                .iter()
                .filter(|d| d.source == name)
                .map(|d| d.episodes)
                .sum();
            if kept > 0 {
                continue;
            }
            let rejects: Vec<&RejectRecord> =
                self.rejects.iter().filter(|r| r.source == name).collect();
            let mut by_code: std::collections::BTreeMap<&str, u64> = Default::default();
            for r in &rejects {
                *by_code.entry(r.reason.code()).or_insert(0) += 1;
            }
            // the highest count; among equal counts the first code in order
            let commonest = by_code
                .iter()
                .fold(None::<(&str, u64)>, |best, (&c, &n)| match best {
                    Some((_, m)) if m >= n => best,
                    _ => Some((c, n)),
                });
            let example = commonest.and_then(|(code, _)| {
                rejects
                    .iter()
                    .find(|r| r.reason.code() == code)
                    .map(|r| RejectExample {
                        episode_id: r.episode_id.to_string(),
                        file: r.file.clone(),
                        field: r.field.clone(),
                        message: r.message.clone(),
                    })
            });
            out.push(EmptySource {
                source: name.to_string(),
                listed: self
                    .listed
                    .get(name)
                    .copied()
                    .unwrap_or(rejects.len() as u64),
                rejects: rejects.len() as u64,
                commonest_reason: commonest.map(|(c, _)| c.to_string()),
                commonest_count: commonest.map_or(0, |(_, n)| n),
                example,
            });
        }
        out
    }
}
