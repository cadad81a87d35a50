//! The batch curation job (`wamdata curate`): episode manifest → curated manifest, parallel,
//! resumable, kill-safe and split into the tasks of a job array by a hash of the episode id
//! ([`EpisodeId::task_index`]).
//!
//! # Phases
//!
//! Every invocation is one task `I` of `N` (a plain run is task 0 of 1) and does, in order,
//! whatever is possible *now*, never waiting for another task:
//!
//! 1. **Measure** (while `calibration.json` is absent, and this task's partial is absent): for
//!    each of the task's episodes — read its signal table (`signals_uri`, relative to the
//!    episode-manifest directory), decode its cameras into metric rows
//!    ([`crate::measure::measure_camera`]), read the hand confidences of an egocentric one, and
//!    store the metrics tables (`metrics/<episode_id>/<k>-<camera>.parquet`), then the episode's
//!    marker (`_job/measured/<episode_id>.json`: its metrics files, or the message of what could
//!    not be read). A robot episode (`source_type != human`) that could be read adds its state
//!    to the task's [`CalibrationPartial`]; the partial is written as
//!    `_job/partials/<N>/<I>.json`. An episode already marked is not decoded again (its signal
//!    table is re-read for the partial).
//! 2. **Calibrate**: when the `N` partials of this task count all exist, they are merged
//!    (integer histogram counts: order-independent and exact) and `calibration.json` (the
//!    per-robot `IdleTrim` thresholds) is written.
//! 3. **Clean** (once `calibration.json` exists): each of the task's episodes without a result
//!    is curated from its stored metrics, signals and hand confidences
//!    (`episode::try_curate_episode`; a malformed camera mapping is unreadable input); the
//!    result is `_job/results/<episode_id>.parquet` (a one-row curated table), preceded by
//!    `_job/results/<episode_id>.unreadable.txt` for an episode whose inputs could not be read
//!    (`episode::unreadable`, `curate.unreadable_input`).
//! 4. **Merge**: when every episode of the episode table has a result, `curated.parquet`,
//!    `report.json`, `report.md` and `wamdata.json` are written. Any invocation that finds
//!    everything ready merges (the same bytes each time).
//!
//! A plain run does all four. With a job array, run the array **twice** with the same command
//! (the second pass after the first has finished: a Slurm dependency `afterany`, or a second
//! Kubernetes Indexed Job): the first pass measures and writes the partials (its last task
//! also writes `calibration.json`), the second cleans, and whichever task finishes last merges.
//! A merge that did not happen (the last task was pre-empted) is made by any later invocation,
//! e.g. `--task-index 0` again, or a plain run (which finds every result and only merges).
//!
//! # Guarantees
//!
//! - **Every file is written atomically** (temporary name, then rename), and every episode's
//!   work is committed by one file (its marker, its result), so a kill at any moment loses at
//!   most the episodes in flight; a rerun skips what is committed, and the final outputs are
//!   byte-identical to an uninterrupted run. Staging files a kill left behind in a local output
//!   directory are removed by the merge.
//! - **Results never depend on the task count, the thread count or interruptions**: episodes
//!   are assigned by a hash of their id, per-episode results depend only on the episode and the
//!   calibration, the calibration is an exact merge, and every table is sorted by episode id.
//!   A rerun with another task count completes the same job (committed episodes are reused).
//! - **Every input episode is accounted for**: an episode whose signals, cameras or hand poses
//!   cannot be read is dropped as `curate.unreadable_input`, its message goes to the report and
//!   to a warning, and the job goes on.
//! - **One job per output directory**: `_job/job.json` records the digest of the episode table
//!   and of the resolved config, and the tool version; an invocation with other inputs, another
//!   config or another version is refused.
//!   `_job/` is the job's resumption state, not part of the curated manifest (`wamdata.json`
//!   lists what is); it may be deleted once `wamdata.json` exists.
//!
//! # Knobs
//!
//! - `--threads` (rayon, default all cores): episodes are measured and cleaned in parallel, the
//!   cameras of an episode too. `--decoder-threads` (default 1): FFmpeg threads per stream.
//!   Decoding one stream with one thread is the most efficient use of a core, so give the cores
//!   to streams: on a 2-core machine `--threads 2 --decoder-threads 1` (the defaults) decodes two
//!   streams at once; on a 64-core node `--threads 64 --decoder-threads 1`, or
//!   `--threads 32 --decoder-threads 2` when episodes are few and long (fewer streams than
//!   cores). Memory grows with the number of streams in flight (a metric row is ~60 bytes per
//!   frame; the decoder holds a few frames).

pub mod report;

use std::collections::{BTreeMap, BTreeSet};

use bytes::Bytes;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wamdata_manifests::artifact::{
    ArtifactKind, ArtifactManifest, InputDigest, OutputFile, digest,
};
use wamdata_manifests::artifact_io::{ArtifactIoError, ArtifactWriter, Staging, read_checked};
use wamdata_manifests::curated::{
    CURATED_FILE, CURATED_TABLE, CuratedRecord, read_curated, write_curated,
};
use wamdata_manifests::episode::{EPISODES_FILE, EpisodeRecord, SourceType, read_episodes};
use wamdata_manifests::id::EpisodeId;
use wamdata_manifests::metrics::{METRICS_TABLE, read_metrics, write_metrics};
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_manifests::signals::{SignalTable, read_signals};
use wamdata_manifests::store::{Location, StoreError, StoreErrorKind};
use wamdata_manifests::table::TableError;

use crate::config::CurateConfig;
use crate::episode::{self, CameraMappingError, EpisodeInputs, try_curate_episode};
use crate::measure::{
    MeasureConfig, MeasureError, measure_camera, measures_from_tables, read_hands,
};
use crate::signal::calibrate::{Calibration, CalibrationPartial};
use report::{CurationReport, REPORT_JSON_FILE, REPORT_MD_FILE, UnreadableEpisode};

/// The calibration file of a curated manifest.
pub const CALIBRATION_FILE: &str = "calibration.json";
/// The directory of the job's resumption state.
pub(crate) const JOB_DIR: &str = "_job";
/// The directory of the per-episode metrics tables.
pub(crate) const METRICS_DIR: &str = "metrics";
/// The `format` of `_job/job.json`.
pub(crate) const JOB_FORMAT: &str = "wamdata-curate-job/1";

/// One task of a job array.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Task {
    /// 0-based index.
    pub index: u32,
    /// Number of tasks (≥ 1).
    pub count: u32,
}

impl Task {
    /// The single task of a plain run.
    pub const SINGLE: Task = Task { index: 0, count: 1 };

    /// Whether this task owns `id`.
    pub fn owns(&self, id: &EpisodeId) -> bool {
        id.task_index(self.count) == self.index
    }
}

/// Everything one invocation needs.
#[derive(Debug, Clone)]
pub(crate) struct JobConfig {
    /// The episode-manifest directory, as the user gave it (recorded in `wamdata.json`).
    pub(crate) input: String,
    /// The curated-manifest directory to write.
    pub(crate) output: String,
    /// The resolved curate config.
    pub(crate) curate: CurateConfig,
    /// The config file, when one was given (recorded as an input).
    pub(crate) config_file: Option<InputDigest>,
    /// This invocation's task.
    pub(crate) task: Task,
    /// FFmpeg threads per decoded stream.
    pub(crate) decoder_threads: usize,
    /// The tool's version, for `wamdata.json`.
    pub(crate) tool_version: String,
}

/// Where the whole job stands after an invocation.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum JobState {
    /// Calibration waits for other tasks' partials.
    WaitingForPartials {
        /// Partials of this task count that exist.
        ready: u32,
        /// Partials needed.
        needed: u32,
    },
    /// The merge waits for other tasks' results.
    WaitingForResults {
        /// Episodes with a result.
        ready: u64,
        /// Episodes in the episode table.
        needed: u64,
    },
    /// The curated manifest is complete.
    Merged,
}

/// What one invocation did.
#[derive(Debug, Clone, Serialize)]
pub struct JobOutcome {
    /// The task.
    pub task: Task,
    /// Episodes of the table.
    pub n_episodes: u64,
    /// Episodes of this task.
    pub n_task_episodes: u64,
    /// Episodes this invocation measured (decoded).
    pub n_measured: u64,
    /// Episodes this invocation cleaned.
    pub n_cleaned: u64,
    /// Where the job stands.
    pub state: JobState,
    /// The report, once merged.
    pub report: Option<CurationReport>,
}

/// A fatal error of the job (an output that cannot be written, an input table that cannot be
/// read, another job in the output): the file, the episode when it is about one, and what went
/// wrong. Per-episode read failures are not errors: they are `curate.unreadable_input` drops.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {}{kind}", episode_prefix(.episode.as_deref()))]
pub struct JobError {
    /// The file (path or URL).
    pub file: String,
    /// The episode the error is about, if any.
    pub episode: Option<String>,
    /// What went wrong.
    pub kind: JobErrorKind,
}

fn episode_prefix(episode: Option<&str>) -> String {
    episode.map_or_else(String::new, |e| format!("episode {e}: "))
}

/// What went wrong in the job.
#[derive(Debug, thiserror::Error)]
pub enum JobErrorKind {
    /// The task is not one of the job array's.
    #[error("task index {index} is not below the task count {count}")]
    Task {
        /// The task's index.
        index: u32,
        /// The job array's task count.
        count: u32,
    },
    /// A read, write or listing of the store failed.
    #[error("{0}")]
    Store(#[source] StoreErrorKind),
    /// The input's `wamdata.json` refuses the episode table, or the curated manifest cannot be
    /// written.
    #[error("{0}")]
    Artifact(#[source] Box<ArtifactIoError>),
    /// A table cannot be read or written.
    #[error("{0}")]
    Table(#[source] Box<TableError>),
    /// A file of the job's state is not the JSON it should be.
    #[error("invalid JSON: {0}")]
    Json(#[source] serde_json::Error),
    /// The resolved config cannot be serialised (for `_job/job.json` and `wamdata.json`).
    #[error("cannot serialise the config: {0}")]
    Config(#[source] serde_json::Error),
    /// The output directory holds a job of other inputs, another config or another version.
    #[error(
        "this output directory holds a curation job of {what}: give a fresh --out, or delete \
         the directory to start over"
    )]
    OtherJob {
        /// What differs (`another episode table`, `another wamdata version`, `another curate
        /// config`).
        what: &'static str,
    },
    /// `calibration.json` exists, but an episode of the task has no measurement.
    #[error(
        "no measurement although calibration.json exists: the output directory was changed by \
         hand; start over in a fresh --out"
    )]
    NotMeasured,
    /// An episode's result does not hold exactly one row of that episode.
    #[error("expected one row of this episode")]
    WrongResult,
    /// A curated row that breaks the table's invariants (a bug).
    #[error("invalid curated row: {0}")]
    InvalidRow(wamdata_manifests::table::InvalidRecord),
    /// `inputs = kept + trimmed + dropped` does not hold (a bug).
    #[error(
        "the accounting invariant (inputs = kept + trimmed + dropped) does not hold: this is a \
         bug, please report it"
    )]
    Accounting,
}

impl JobError {
    fn new(file: &str, kind: JobErrorKind) -> JobError {
        JobError {
            file: file.to_string(),
            episode: None,
            kind,
        }
    }

    fn of_episode(file: &str, episode: &EpisodeId, kind: JobErrorKind) -> JobError {
        JobError {
            file: file.to_string(),
            episode: Some(episode.to_string()),
            kind,
        }
    }
}

impl From<StoreError> for JobError {
    fn from(e: StoreError) -> Self {
        JobError::new(&e.uri, JobErrorKind::Store(e.kind))
    }
}

/// Why an episode's inputs cannot be read: the episode is dropped as `curate.unreadable_input`
/// and the message goes to its marker, its result note and the report.
#[derive(Debug, thiserror::Error)]
enum Unreadable {
    /// The signal table cannot be read.
    #[error("signals: {0}")]
    SignalsStore(#[source] StoreError),
    /// The signal table is not one.
    #[error("signals: {0}")]
    SignalsTable(#[source] TableError),
    /// A camera, or the hand confidences, cannot be measured (the message names the episode).
    #[error("{0}")]
    Measure(#[source] MeasureError),
    /// A stored metrics table cannot be read.
    #[error("{0}")]
    MetricsStore(#[source] StoreError),
    /// A stored metrics table is not one.
    #[error("{0}")]
    MetricsTable(#[source] TableError),
    /// A camera's mapping onto the target frames cannot be made from the signal table.
    #[error("signals {signals_uri}: {source}")]
    CameraMapping {
        /// The episode's signal table (relative to the episode manifest).
        signals_uri: String,
        /// The camera and the field.
        #[source]
        source: CameraMappingError,
    },
    /// The message phase 1 recorded in the episode's marker.
    #[error("{0}")]
    Recorded(String),
}

impl Unreadable {
    /// The message phase 1 records: every message is prefixed with the episode (a camera's
    /// names it a second time; the stored texts are kept as they are).
    fn measured_message(&self, id: &EpisodeId) -> String {
        format!("episode {id}: {self}")
    }

    /// The message phase 3 records: prefixed with the episode unless it names it already.
    fn cleaned_message(&self, id: &EpisodeId) -> String {
        match self {
            Unreadable::Recorded(m) => m.clone(),
            Unreadable::Measure(e) => e.to_string(),
            e => format!("episode {id}: {e}"),
        }
    }
}

/// `_job/job.json`: what this output directory is a job of.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct JobIdentity {
    format: String,
    tool_version: String,
    episodes_blake3: String,
    config_blake3: String,
}

/// `_job/measured/<id>.json`: phase 1 of one episode, committed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Measured {
    /// The metrics tables written, in camera order.
    metrics: Vec<OutputFile>,
    /// What could not be read, when the episode is unreadable.
    unreadable: Option<String>,
}

/// The paths of the job.
struct Layout {
    input: Location,
    out: Location,
}

impl Layout {
    fn marker(&self, id: &EpisodeId) -> Result<Location, StoreError> {
        self.out.join(&format!("{JOB_DIR}/measured/{id}.json"))
    }
    fn partial(&self, task: Task) -> Result<Location, StoreError> {
        self.out.join(&format!(
            "{JOB_DIR}/partials/{}/{}.json",
            task.count, task.index
        ))
    }
    fn result(&self, id: &EpisodeId) -> Result<Location, StoreError> {
        self.out.join(&format!("{JOB_DIR}/results/{id}.parquet"))
    }
    fn result_note(&self, id: &EpisodeId) -> Result<Location, StoreError> {
        self.out
            .join(&format!("{JOB_DIR}/results/{id}.unreadable.txt"))
    }
}

/// The relative path of camera `k`'s metrics table.
fn metrics_path(id: &EpisodeId, k: usize, camera: &str) -> String {
    let safe: String = camera
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{METRICS_DIR}/{id}/{k}-{safe}.parquet")
}

/// The entries below `dir` (relative), empty when it does not exist.
fn list(dir: &Location) -> Result<Vec<String>, JobError> {
    match dir.list() {
        Ok(v) => Ok(v),
        Err(StoreError {
            kind: StoreErrorKind::NotFound,
            ..
        }) => Ok(Vec::new()),
        Err(e) => Err(e.into()),
    }
}

fn read_opt(loc: &Location) -> Result<Option<Bytes>, JobError> {
    match loc.read() {
        Ok(b) => Ok(Some(b)),
        Err(StoreError {
            kind: StoreErrorKind::NotFound,
            ..
        }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

fn to_json<T: Serialize>(v: &T) -> Vec<u8> {
    let value = serde_json::to_value(v).unwrap_or(serde_json::Value::Null);
    let mut out = serde_json::to_vec_pretty(&value).unwrap_or_default();
    out.push(b'\n');
    out
}

fn from_json<T: serde::de::DeserializeOwned>(bytes: &[u8], file: &str) -> Result<T, JobError> {
    serde_json::from_slice(bytes).map_err(|e| JobError::new(file, JobErrorKind::Json(e)))
}

/// Writes a final output that a concurrent merge may be writing too: a failed write whose file
/// now holds exactly these bytes is a success.
fn write_final(loc: &Location, bytes: Vec<u8>) -> Result<(), JobError> {
    let b = Bytes::from(bytes);
    match loc.write(b.clone()) {
        Ok(()) => Ok(()),
        Err(e) => match read_opt(loc)? {
            Some(now) if now == b => Ok(()),
            _ => loc.write(b).map_err(|_| e.into()),
        },
    }
}

/// Runs one invocation of the job (see the module docs).
pub(crate) fn run(cfg: &JobConfig, progress: &dyn Progress) -> Result<JobOutcome, JobError> {
    let task = cfg.task;
    if task.count == 0 || task.index >= task.count {
        return Err(JobError::new(
            &cfg.output,
            JobErrorKind::Task {
                index: task.index,
                count: task.count,
            },
        ));
    }
    let layout = Layout {
        input: Location::parse(&cfg.input)?,
        out: Location::parse(&cfg.output)?,
    };
    let episodes_loc = layout.input.join(EPISODES_FILE)?;
    // checked against the episode manifest's wamdata.json (a mixed directory is refused)
    let episodes_bytes = read_checked(&layout.input, EPISODES_FILE).map_err(|e| match e {
        ArtifactIoError::Store(e) => JobError::from(e),
        e => JobError::new(&cfg.input, JobErrorKind::Artifact(Box::new(e))),
    })?;
    let mut episodes = read_episodes(episodes_bytes.clone(), episodes_loc.uri())
        .map_err(|e| JobError::new(episodes_loc.uri(), JobErrorKind::Table(Box::new(e))))?;
    episodes.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
    let config_json = serde_json::to_value(&cfg.curate)
        .map_err(|e| JobError::new(&cfg.output, JobErrorKind::Config(e)))?;
    check_identity(&layout, &cfg.tool_version, &episodes_bytes, &config_json)?;

    let mine: Vec<&EpisodeRecord> = episodes
        .iter()
        .filter(|e| task.owns(&e.episode_id))
        .collect();
    let mut outcome = JobOutcome {
        task,
        n_episodes: episodes.len() as u64,
        n_task_episodes: mine.len() as u64,
        n_measured: 0,
        n_cleaned: 0,
        state: JobState::Merged,
        report: None,
    };
    let mcfg = MeasureConfig {
        decoder_threads: cfg.decoder_threads.max(1),
    };

    // --- phases 1 and 2 -------------------------------------------------------------------
    let cal_loc = layout.out.join(CALIBRATION_FILE)?;
    let calibration: Calibration = match read_opt(&cal_loc)? {
        Some(b) => from_json(&b, cal_loc.uri())?,
        None => {
            let part_loc = layout.partial(task)?;
            if !part_loc.exists()? {
                let (partial, measured) = measure_task(&layout, &mine, cfg, &mcfg, progress)?;
                outcome.n_measured = measured;
                part_loc.write(to_json(&partial))?;
            }
            let dir = layout
                .out
                .join(&format!("{JOB_DIR}/partials/{}", task.count))?;
            let present: BTreeSet<String> = list(&dir)?.into_iter().collect();
            let ready = (0..task.count)
                .filter(|i| present.contains(&format!("{i}.json")))
                .count() as u32;
            if ready < task.count {
                outcome.state = JobState::WaitingForPartials {
                    ready,
                    needed: task.count,
                };
                return Ok(outcome);
            }
            let mut merged = CalibrationPartial::default();
            for i in 0..task.count {
                let loc = dir.join(&format!("{i}.json"))?;
                let p: CalibrationPartial = from_json(&loc.read()?, loc.uri())?;
                merged.merge(&p);
            }
            let cal = merged.finish(&cfg.curate.signal.idle);
            write_final(&cal_loc, to_json(&cal))?;
            cal
        }
    };

    // --- phase 3 --------------------------------------------------------------------------
    let results_dir = layout.out.join(&format!("{JOB_DIR}/results"))?;
    let done: BTreeSet<String> = list(&results_dir)?.into_iter().collect();
    let todo: Vec<&EpisodeRecord> = mine
        .iter()
        .copied()
        .filter(|e| !done.contains(&format!("{}.parquet", e.episode_id)))
        .collect();
    if !todo.is_empty() {
        progress.start(Phase::new("clean", "episodes", todo.len() as u64));
        todo.par_iter()
            .map(|rec| {
                clean_episode(&layout, rec, &calibration, &cfg.curate)?;
                progress.advance(1);
                progress.frames(rec.num_target_frames);
                Ok(())
            })
            .collect::<Result<Vec<()>, JobError>>()?;
        progress.finish();
        outcome.n_cleaned = todo.len() as u64;
    }

    // --- phase 4 --------------------------------------------------------------------------
    let done: BTreeSet<String> = list(&results_dir)?.into_iter().collect();
    let ready = episodes
        .iter()
        .filter(|e| done.contains(&format!("{}.parquet", e.episode_id)))
        .count() as u64;
    if ready < episodes.len() as u64 {
        outcome.state = JobState::WaitingForResults {
            ready,
            needed: episodes.len() as u64,
        };
        return Ok(outcome);
    }
    let report = merge(
        &layout,
        cfg,
        &episodes,
        &episodes_bytes,
        config_json,
        &calibration,
        &done,
    )?;
    outcome.report = Some(report);
    Ok(outcome)
}

/// Writes `_job/job.json`, or checks that the one there is this job's.
fn check_identity(
    layout: &Layout,
    tool_version: &str,
    episodes_bytes: &[u8],
    config: &serde_json::Value,
) -> Result<(), JobError> {
    let id = JobIdentity {
        format: JOB_FORMAT.to_string(),
        tool_version: tool_version.to_string(),
        episodes_blake3: digest(episodes_bytes),
        config_blake3: digest(&to_json(config)),
    };
    let loc = layout.out.join(&format!("{JOB_DIR}/job.json"))?;
    match read_opt(&loc)? {
        None => write_final(&loc, to_json(&id)),
        Some(b) => {
            let there: JobIdentity = from_json(&b, loc.uri())?;
            if there == id {
                Ok(())
            } else {
                let what = if there.episodes_blake3 != id.episodes_blake3 {
                    "another episode table"
                } else if there.tool_version != id.tool_version {
                    "another wamdata version"
                } else {
                    "another curate config"
                };
                Err(JobError::new(loc.uri(), JobErrorKind::OtherJob { what }))
            }
        }
    }
}

/// Reads an episode's signal table; the error names the file.
fn read_episode_signals(layout: &Layout, rec: &EpisodeRecord) -> Result<SignalTable, Unreadable> {
    let loc = layout
        .input
        .join(&rec.signals_uri)
        .map_err(Unreadable::SignalsStore)?;
    let bytes = loc.read().map_err(Unreadable::SignalsStore)?;
    read_signals(bytes, loc.uri()).map_err(Unreadable::SignalsTable)
}

/// Phase 1 of the task's episodes: the task's partial calibration and the number of episodes
/// decoded.
fn measure_task(
    layout: &Layout,
    mine: &[&EpisodeRecord],
    cfg: &JobConfig,
    mcfg: &MeasureConfig,
    progress: &dyn Progress,
) -> Result<(CalibrationPartial, u64), JobError> {
    let marked: BTreeSet<String> = list(&layout.out.join(&format!("{JOB_DIR}/measured"))?)?
        .into_iter()
        .collect();
    let todo = mine
        .iter()
        .filter(|e| !marked.contains(&format!("{}.json", e.episode_id)))
        .count() as u64;
    progress.start(Phase::new("measure", "episodes", mine.len() as u64));
    let idle = &cfg.curate.signal.idle;
    let partial = mine
        .par_iter()
        .map(|rec| -> Result<CalibrationPartial, JobError> {
            let marker = layout.marker(&rec.episode_id)?;
            let signals = if marked.contains(&format!("{}.json", rec.episode_id)) {
                let m: Measured = from_json(&marker.read()?, marker.uri())?;
                match m.unreadable {
                    Some(_) => None,
                    None => read_episode_signals(layout, rec).ok(),
                }
            } else {
                measure_one(layout, rec, mcfg, &marker)?
            };
            let mut p = CalibrationPartial::default();
            if let Some(s) = signals
                && rec.source_type != SourceType::Human
            {
                p.add(&rec.embodiment, &s, idle);
            }
            progress.advance(1);
            progress.frames(rec.num_target_frames);
            Ok(p)
        })
        .try_reduce(CalibrationPartial::default, |mut a, b| {
            a.merge(&b);
            Ok(a)
        })?;
    progress.finish();
    Ok((partial, todo))
}

/// Measures one episode and commits its marker; its signal table when it could be read.
fn measure_one(
    layout: &Layout,
    rec: &EpisodeRecord,
    mcfg: &MeasureConfig,
    marker: &Location,
) -> Result<Option<SignalTable>, JobError> {
    let read = || -> Result<(SignalTable, Vec<crate::episode::CameraMeasure>), Unreadable> {
        let signals = read_episode_signals(layout, rec)?;
        let cameras = rec
            .cameras
            .par_iter()
            .map(|c| measure_camera(rec, c, mcfg))
            .collect::<Result<Vec<_>, _>>()
            .map_err(Unreadable::Measure)?;
        read_hands(rec).map_err(Unreadable::Measure)?;
        Ok((signals, cameras))
    };
    let (m, signals) = match read() {
        Ok((signals, cameras)) => {
            let mut files = Vec::new();
            for (k, (cam, table)) in cameras
                .iter()
                .zip(crate::measure::metrics_tables(&cameras))
                .enumerate()
            {
                let rel = metrics_path(&rec.episode_id, k, &cam.name);
                let bytes = write_metrics(&table, &rel).map_err(|e| {
                    JobError::of_episode(&rel, &rec.episode_id, JobErrorKind::Table(Box::new(e)))
                })?;
                files.push(
                    OutputFile::of(&rel, &bytes).table(METRICS_TABLE, table.frames.len() as u64),
                );
                layout.out.join(&rel)?.write(bytes)?;
            }
            (
                Measured {
                    metrics: files,
                    unreadable: None,
                },
                Some(signals),
            )
        }
        Err(e) => {
            let message = e.measured_message(&rec.episode_id);
            tracing::warn!("unreadable input, the episode is dropped: {message}");
            (
                Measured {
                    metrics: Vec::new(),
                    unreadable: Some(message),
                },
                None,
            )
        }
    };
    marker.write(to_json(&m))?;
    Ok(signals)
}

/// Phase 3 of one episode: its result (and note) committed.
fn clean_episode(
    layout: &Layout,
    rec: &EpisodeRecord,
    calibration: &Calibration,
    cfg: &CurateConfig,
) -> Result<(), JobError> {
    let marker = layout.marker(&rec.episode_id)?;
    let m: Measured = match read_opt(&marker)? {
        Some(b) => from_json(&b, marker.uri())?,
        None => {
            return Err(JobError::of_episode(
                marker.uri(),
                &rec.episode_id,
                JobErrorKind::NotMeasured,
            ));
        }
    };
    let curated = || -> Result<CuratedRecord, Unreadable> {
        if let Some(msg) = &m.unreadable {
            return Err(Unreadable::Recorded(msg.clone()));
        }
        let signals = read_episode_signals(layout, rec)?;
        let mut tables = Vec::new();
        for f in &m.metrics {
            let loc = layout.out.join(&f.path).map_err(Unreadable::MetricsStore)?;
            let bytes = loc.read().map_err(Unreadable::MetricsStore)?;
            tables.push(read_metrics(bytes, loc.uri()).map_err(Unreadable::MetricsTable)?);
        }
        let cameras = measures_from_tables(rec, &tables).map_err(Unreadable::Measure)?;
        let hands = read_hands(rec).map_err(Unreadable::Measure)?;
        let inputs = EpisodeInputs {
            record: rec,
            signals: &signals,
            cameras: &cameras,
            hands: hands.as_ref(),
        };
        try_curate_episode(&inputs, calibration, cfg).map_err(|source| Unreadable::CameraMapping {
            signals_uri: rec.signals_uri.clone(),
            source,
        })
    };
    let row = match curated() {
        Ok(row) => row,
        Err(e) => {
            let message = e.cleaned_message(&rec.episode_id);
            if m.unreadable.is_none() {
                tracing::warn!("unreadable input, the episode is dropped: {message}");
            }
            layout.result_note(&rec.episode_id)?.write(message)?;
            episode::unreadable(rec)
        }
    };
    let loc = layout.result(&rec.episode_id)?;
    row.validate().map_err(|e| {
        JobError::of_episode(loc.uri(), &rec.episode_id, JobErrorKind::InvalidRow(e))
    })?;
    let bytes = write_curated(std::slice::from_ref(&row), loc.uri())
        .map_err(|e| JobError::new(loc.uri(), JobErrorKind::Table(Box::new(e))))?;
    loc.write(bytes)?;
    Ok(())
}

/// Staging files (`name#123`) a killed writer left in a local output directory; a staging file
/// a live writer (a concurrent task) holds is kept ([`wamdata_manifests::store`]).
fn remove_staging_files(dir: &std::path::Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            remove_staging_files(&p);
            continue;
        }
        if wamdata_manifests::store::is_staging_name(&e.file_name().to_string_lossy()) {
            wamdata_manifests::store::remove_stale_staging(&p);
        }
    }
}

/// Phase 4: the curated manifest.
fn merge(
    layout: &Layout,
    cfg: &JobConfig,
    episodes: &[EpisodeRecord],
    episodes_bytes: &[u8],
    config_json: serde_json::Value,
    calibration: &Calibration,
    done: &BTreeSet<String>,
) -> Result<CurationReport, JobError> {
    if let Some(dir) = layout.out.as_local() {
        remove_staging_files(dir);
    }
    let by_id: BTreeMap<&EpisodeId, &EpisodeRecord> =
        episodes.iter().map(|e| (&e.episode_id, e)).collect();
    let rows: Vec<(CuratedRecord, Option<String>, Vec<OutputFile>)> = episodes
        .par_iter()
        .map(|rec| -> Result<_, JobError> {
            let loc = layout.result(&rec.episode_id)?;
            let mut rows = read_curated(loc.read()?, loc.uri())
                .map_err(|e| JobError::new(loc.uri(), JobErrorKind::Table(Box::new(e))))?;
            if rows.len() != 1 || rows[0].episode_id != rec.episode_id {
                return Err(JobError::of_episode(
                    loc.uri(),
                    &rec.episode_id,
                    JobErrorKind::WrongResult,
                ));
            }
            let row = rows.remove(0);
            let note = if done.contains(&format!("{}.unreadable.txt", rec.episode_id)) {
                let n = layout.result_note(&rec.episode_id)?;
                Some(String::from_utf8_lossy(&n.read()?).into_owned())
            } else {
                None
            };
            let marker = layout.marker(&rec.episode_id)?;
            let metrics = match read_opt(&marker)? {
                Some(b) => from_json::<Measured>(&b, marker.uri())?.metrics,
                None => Vec::new(),
            };
            Ok((row, note, metrics))
        })
        .collect::<Result<_, _>>()?;

    let mut records = Vec::with_capacity(rows.len());
    let mut unreadable = Vec::new();
    let mut metrics = Vec::new();
    for (row, note, measured) in rows {
        if let Some(message) = note {
            let rec = by_id[&row.episode_id];
            unreadable.push(UnreadableEpisode {
                episode_id: row.episode_id.to_string(),
                source: rec.source.clone(),
                sub_dataset: rec.sub_dataset.clone(),
                message,
            });
        }
        metrics.extend(measured);
        records.push(row);
    }
    let report = CurationReport::build(&records, unreadable);
    if !report.accounting_ok {
        return Err(JobError::new(&cfg.output, JobErrorKind::Accounting));
    }

    let curated_bytes = write_curated(&records, CURATED_FILE)
        .map_err(|e| JobError::new(layout.out.uri(), JobErrorKind::Table(Box::new(e))))?;
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Curated,
        "curate",
        &cfg.tool_version,
        config_json,
    );
    manifest.inputs.push(InputDigest {
        uri: cfg.input.clone(),
        bytes: episodes_bytes.len() as u64,
        blake3: digest(episodes_bytes),
    });
    if let Some(c) = &cfg.config_file {
        manifest.inputs.push(c.clone());
    }
    // written in place beside `_job/` (resumable); the CLI refused a foreign --out before the job
    let artifact_err =
        |e: ArtifactIoError| JobError::new(layout.out.uri(), JobErrorKind::Artifact(Box::new(e)));
    let w = ArtifactWriter::create(&layout.out, manifest, Staging::InPlace, true)
        .map_err(artifact_err)?;
    for m in metrics {
        w.record(m).map_err(artifact_err)?;
    }
    // calibration.json was written when the calibration was made
    w.record(OutputFile::of(CALIBRATION_FILE, &to_json(calibration)))
        .map_err(artifact_err)?;
    w.put_table(
        CURATED_FILE,
        curated_bytes,
        CURATED_TABLE,
        records.len() as u64,
    )
    .map_err(artifact_err)?;
    w.put(REPORT_JSON_FILE, report.to_json_bytes())
        .map_err(artifact_err)?;
    w.put(REPORT_MD_FILE, report.to_markdown().into_bytes())
        .map_err(artifact_err)?;
    w.sort_outputs().map_err(artifact_err)?;
    let t = &report.total;
    w.finish([
        ("episodes", t.input_episodes),
        ("frames", t.input_frames),
        ("kept", t.kept),
        ("trimmed", t.trimmed),
        ("dropped", t.dropped),
        ("kept_frames", t.kept_frames),
        ("unreadable", report.unreadable.len() as u64),
    ])
    .map_err(artifact_err)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_dirs_list_empty_and_staging_files_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let root = Location::parse(dir.path().to_str().unwrap()).unwrap();
        assert!(
            list(&root.join("_job/results").unwrap())
                .unwrap()
                .is_empty()
        );
        let f = root.join("_job/results/a.parquet").unwrap();
        write_final(&f, b"abc".to_vec()).unwrap();
        write_final(&f, b"abc".to_vec()).unwrap();
        // what a SIGKILL between object_store's staging write and its rename leaves behind
        let staged = dir.path().join("_job/results/b.parquet#3");
        std::fs::write(&staged, b"partial").unwrap();
        let keep = dir.path().join("_job/results/c#d.txt");
        std::fs::write(&keep, b"not a staging name").unwrap();
        assert_eq!(
            list(&root.join("_job/results").unwrap()).unwrap(),
            vec!["a.parquet", "c#d.txt"],
            "listings skip staging files"
        );
        remove_staging_files(dir.path());
        assert!(!staged.exists() && keep.exists());
        assert_eq!(read_opt(&f).unwrap().unwrap(), Bytes::from_static(b"abc"));
        assert!(
            read_opt(&root.join("nope.json").unwrap())
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn metrics_paths_are_safe_and_tasks_partition() {
        let id = EpisodeId::from_stored("robocoin-0123456789abcdef");
        assert_eq!(
            metrics_path(&id, 1, "observation.images/cam high"),
            "metrics/robocoin-0123456789abcdef/1-observation.images_cam_high.parquet"
        );
        // every id is owned by exactly one task of any count
        for n in 1..5 {
            for i in 0..50 {
                let id = EpisodeId::from_stored(format!("src-{i:016x}"));
                let owners = (0..n)
                    .filter(|&k| Task { index: k, count: n }.owns(&id))
                    .count();
                assert_eq!(owners, 1);
            }
        }
    }
}
