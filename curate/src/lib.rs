//! # wamdata-curate — episode manifest → curated manifest
//!
//! Owns the cleaning rules of SPEC §4 under their SPEC names: the vision level ([`vision`]:
//! decoding, per-frame metrics, `FrozenFrames`, `BlackFrames`, ... `AbruptJump`,
//! `HandsOutOfView`, `InvalidLanguage`), the signal level ([`signal`]: `IntegrityCheck`,
//! `IdleTrim` with its per-robot calibration, `JerkSpike`, `VisualCrossCheck`), episode deletion
//! and segments ([`episode`]), the config ([`config`]) and the batch runner (`wamdata curate`:
//! parallel, resumable, split by [`wamdata_manifests::EpisodeId::task_index`]). Every removal
//! carries a [`wamdata_manifests::Reason`]; the output is the curated table of
//! `wamdata-manifests`.
//!
//! The stage's entry point is [`run`]: a [`CurateRequest`] (the directories and the config file
//! as the user gave them, the task, the flags) → a [`job::JobOutcome`] or a [`CurateError`].

pub mod config;
pub mod episode;
pub mod job;
pub mod measure;
pub mod signal;
pub mod vision;

use std::path::PathBuf;

use wamdata_manifests::artifact::ArtifactKind;
use wamdata_manifests::artifact_io::{ArtifactIoError, check_output};
use wamdata_manifests::store::Location;

use crate::config::{ConfigFileError, CurateConfig};
use wamdata_manifests::progress::Progress;

use crate::job::{JobConfig, JobError, JobOutcome, Task};

/// One invocation of `wamdata curate`, as the user gave it.
#[derive(Debug, Clone)]
pub struct CurateRequest {
    /// The episode-manifest directory (path or URL).
    pub input: String,
    /// The curated-manifest directory to write, or to resume (path or URL).
    pub output: String,
    /// The curate config file; the built-in thresholds when `None`.
    pub config: Option<PathBuf>,
    /// This invocation's task of a job array ([`Task::SINGLE`] for a plain run).
    pub task: Task,
    /// FFmpeg decoder threads per camera stream.
    pub decoder_threads: usize,
    /// Write into `output` even when it holds another stage's artifact.
    pub force: bool,
}

/// Why an invocation of `wamdata curate` failed. Episodes whose inputs cannot be read are not
/// errors: they are dropped as `curate.unreadable_input` and the job goes on.
#[derive(Debug, thiserror::Error)]
pub enum CurateError {
    /// The output holds another stage's artifact (without `force`), or cannot be inspected.
    #[error(transparent)]
    Output(#[from] ArtifactIoError),
    /// The config file cannot be read, parsed or validated.
    #[error(transparent)]
    Config(#[from] ConfigFileError),
    /// The job failed (see [`JobError`]).
    #[error(transparent)]
    Job(#[from] JobError),
}

/// Runs one invocation of the curation job: refuses an output holding another artifact (unless
/// `force`), reads and checks the config file and records its digest as an input, then runs
/// the job (`job::run`). Once merged, a job that dropped unreadable episodes says so in a warning.
pub fn run(request: &CurateRequest, progress: &dyn Progress) -> Result<JobOutcome, CurateError> {
    let out = Location::parse(&request.output).map_err(ArtifactIoError::from)?;
    check_output(&out, ArtifactKind::Curated, request.force)?;
    let (curate, config_file) = match &request.config {
        Some(path) => {
            let (config, recorded) = CurateConfig::read(path)?;
            (config, Some(recorded))
        }
        None => (CurateConfig::default(), None),
    };
    let cfg = JobConfig {
        input: request.input.clone(),
        output: request.output.clone(),
        curate,
        config_file,
        task: request.task,
        decoder_threads: request.decoder_threads,
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
    };
    let outcome = job::run(&cfg, progress)?;
    // each unreadable episode was warned about by the task that found it; the merge sums up
    if let Some(r) = &outcome.report
        && !r.unreadable.is_empty()
    {
        tracing::warn!(
            "{} episodes dropped as curate.unreadable_input (listed in {}/report.md)",
            r.unreadable.len(),
            request.output.trim_end_matches('/')
        );
    }
    Ok(outcome)
}
