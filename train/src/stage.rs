//! The train stage: shard set + config file → run directory; the entry point of `wamdata
//! train`. [`run`] reads the config file and builds the [`Start`] the flags ask for;
//! [`train`] does the rest.

use std::path::PathBuf;

use crate::config::TrainConfig;
use crate::error::TrainError;
use wamdata_manifests::progress::Progress;

use crate::trainer::{Start, TrainOptions, TrainSummary, train};

/// What `wamdata train` is asked to do.
#[derive(Debug, Clone, Default)]
pub struct TrainRequest {
    /// The shard-set directory.
    pub shards: PathBuf,
    /// The run directory.
    pub out: PathBuf,
    /// The trainer settings (TOML); the defaults when `None`.
    pub config: Option<PathBuf>,
    /// Continue the run in `out` from its latest checkpoint (a config given must equal the
    /// recorded one).
    pub resume: bool,
    /// Start a new run from this checkpoint's weights; the config's other settings are layered
    /// on top.
    pub init: Option<PathBuf>,
    /// Stop after this many steps.
    pub max_steps: Option<u64>,
}

/// Trains as `request` asks (see [`TrainRequest`]): reads and validates the config file, then
/// [`train`].
pub fn run(request: &TrainRequest, progress: &dyn Progress) -> Result<TrainSummary, TrainError> {
    let text = match &request.config {
        Some(p) => Some((
            std::fs::read_to_string(p).map_err(|e| {
                TrainError::new(
                    p.display().to_string(),
                    format!("cannot read the config: {e}"),
                )
            })?,
            p.display().to_string(),
        )),
        None => None,
    };
    let parsed = match &text {
        Some((t, f)) if request.init.is_none() => Some(TrainConfig::from_toml(t, f)?),
        _ => None,
    };
    let start = match (request.resume, &request.init) {
        (true, _) => Start::Resume(parsed),
        (false, Some(ck)) => Start::Init {
            checkpoint: ck.clone(),
            config_toml: text,
        },
        (false, None) => Start::Fresh(parsed.unwrap_or_default()),
    };
    let opts = TrainOptions {
        shards: request.shards.clone(),
        out: request.out.clone(),
        start,
        max_steps: request.max_steps,
    };
    train(&opts, progress)
}
