//! Self-contained checkpoints (SPEC §7) and the run directory.
//!
//! ```text
//! RUN/config.toml                   the resolved config of the run
//! RUN/metrics.jsonl                 one JSON object per step
//! RUN/latest.json                   {"checkpoint": "checkpoints/step-00000040", "step": 40}
//! RUN/checkpoints/step-00000040/
//!     model.safetensors             the weights (f32, names as in `Params`)
//!     optimizer.safetensors         AdamW moments m.<name>, v.<name>
//!     checkpoint.json               CheckpointRecord: resolved config (every module's spec),
//!                                   normalisation statistics, shard-set identity, optimiser and
//!                                   schedule state, data Position, RNG state, file digests
//! ```
//!
//! A checkpoint is written into `checkpoints/.tmp-…`, its files synced, then renamed into place;
//! `latest.json` is replaced (write + rename) only after that, so a crash leaves the previous
//! checkpoint current and never a half-written one.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use wamdata_shards::Position;
use wamdata_shards::index::DatasetStats;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::optim::Schedule;
use crate::rng::Rng;

/// `format` of `checkpoint.json`.
pub const CHECKPOINT_FORMAT: &str = "wamdata.checkpoint";
/// Its version.
pub const CHECKPOINT_VERSION: u32 = 1;
/// The weights file.
pub const MODEL_FILE: &str = "model.safetensors";
/// The optimiser file.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
/// The record.
pub const RECORD_FILE: &str = "checkpoint.json";
/// The pointer to the newest checkpoint of a run.
pub const LATEST_FILE: &str = "latest.json";
/// Per-step metrics of a run.
pub const METRICS_FILE: &str = "metrics.jsonl";

/// The shard set a checkpoint was trained on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardSetRef {
    /// Where it was (informative).
    pub path: String,
    /// `index.json` `set_digest`.
    pub set_digest: String,
    /// Windows in the set.
    pub n_windows: u64,
    /// Windows trained on per epoch (held-out episodes excluded).
    pub n_train_windows: u64,
}

/// `checkpoint.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointRecord {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// [`CHECKPOINT_VERSION`].
    pub format_version: u32,
    /// Updates done.
    pub step: u64,
    /// The resolved config (model, encoder and text specs included).
    pub config: TrainConfig,
    /// The world stream's grid and the action horizon the weights are for:
    /// `[frames, rows, cols, token_dim, horizon]`.
    pub geometry: [usize; 5],
    /// Trainable values.
    pub n_params: usize,
    /// The shard set.
    pub shard_set: ShardSetRef,
    /// Its normalisation statistics.
    pub stats: Vec<DatasetStats>,
    /// The learning-rate schedule.
    pub schedule: Schedule,
    /// AdamW updates applied.
    pub optimizer_t: u64,
    /// Where the data stream resumes.
    pub position: Position,
    /// The noise RNG.
    pub rng: Rng,
    /// The checkpoint this run was initialised from (`--init`), if any.
    pub init_from: Option<String>,
    /// The mean action of the training windows seen so far, per dataset (the held-out
    /// evaluation's baseline); empty in checkpoints written before it was recorded.
    #[serde(default)]
    pub train_action_means: crate::data::ChunkMeans,
    /// BLAKE3 of `model.safetensors`, hex.
    pub model_blake3: String,
    /// BLAKE3 of `optimizer.safetensors`, hex.
    pub optimizer_blake3: String,
}

/// `latest.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Latest {
    /// The checkpoint directory, relative to the run.
    pub checkpoint: String,
    /// Its step.
    pub step: u64,
}

fn io(p: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::new(p.display().to_string(), e.to_string())
}

/// Writes `bytes` to `path` atomically (temporary file, sync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            f.sync_all()
        })
        .map_err(|e| io(&tmp, e));
    if let Err(e) = written {
        // disk full or the like: the earlier file stays, the partial one goes
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

fn file_digest(p: &Path) -> Result<String> {
    let b = std::fs::read(p).map_err(|e| io(p, e))?;
    Ok(blake3::hash(&b).to_hex().to_string())
}

fn sync(p: &Path) -> Result<()> {
    std::fs::File::open(p)
        .and_then(|f| f.sync_all())
        .map_err(|e| io(p, e))
}

/// Writes a checkpoint of `record` (digests filled in here) with the given tensors into
/// `run/checkpoints/step-…`, points `latest.json` at it and removes all but the newest `keep`.
pub fn save(
    run: &Path,
    mut record: CheckpointRecord,
    weights: &std::collections::BTreeMap<String, Tensor>,
    optimizer: &std::collections::BTreeMap<String, Tensor>,
    keep: usize,
) -> Result<PathBuf> {
    let dir = run.join("checkpoints");
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    // What a killed save or prune left: staging and half-removed directories (one process
    // trains into a run directory, so none of them is live).
    sweep(&dir);
    let name = format!("step-{:08}", record.step);
    let tmp = dir.join(format!("{TMP_PREFIX}{name}"));
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    // A save that fails part-way (disk full, …) removes its staging directory.
    let staged = Staged(Some(tmp.clone()));
    let to_map = |m: &std::collections::BTreeMap<String, Tensor>| -> HashMap<String, Tensor> {
        m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
    };
    let mp = tmp.join(MODEL_FILE);
    candle_core::safetensors::save(&to_map(weights), &mp).map_err(|e| io(&mp, e))?;
    let op = tmp.join(OPTIMIZER_FILE);
    candle_core::safetensors::save(&to_map(optimizer), &op).map_err(|e| io(&op, e))?;
    sync(&mp)?;
    sync(&op)?;
    record.model_blake3 = file_digest(&mp)?;
    record.optimizer_blake3 = file_digest(&op)?;
    let rp = tmp.join(RECORD_FILE);
    let json = serde_json::to_vec_pretty(&record).map_err(|e| io(&rp, e))?;
    write_atomic(&rp, &json)?;
    let fin = dir.join(&name);
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(|e| io(&fin, e))?;
    }
    std::fs::rename(&tmp, &fin).map_err(|e| io(&fin, e))?;
    staged.disarm();
    let latest = Latest {
        checkpoint: format!("checkpoints/{name}"),
        step: record.step,
    };
    let lp = run.join(LATEST_FILE);
    write_atomic(
        &lp,
        &serde_json::to_vec_pretty(&latest).map_err(|e| io(&lp, e))?,
    )?;
    // Prune: keep the newest `keep` (at least the one just written).
    let mut all: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| io(&dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("step-"))
        })
        .collect();
    all.sort();
    let n = all.len().saturating_sub(keep.max(1));
    for old in &all[..n] {
        if *old != fin {
            // Renamed out of the `step-` namespace first, so a kill mid-removal never leaves a
            // half-deleted directory that looks like a checkpoint; the next save sweeps it.
            let name = old.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            let trash = dir.join(format!("{TRASH_PREFIX}{name}"));
            std::fs::rename(old, &trash).map_err(|e| io(old, e))?;
            std::fs::remove_dir_all(&trash).map_err(|e| io(&trash, e))?;
        }
    }
    Ok(fin)
}

/// Prefix of a checkpoint being written (`checkpoints/.tmp-step-…`).
pub const TMP_PREFIX: &str = ".tmp-";
/// Prefix of a pruned checkpoint being removed (`checkpoints/.trash-step-…`).
pub const TRASH_PREFIX: &str = ".trash-";

/// Removes staging and pruned directories under `checkpoints/` (best effort).
fn sweep(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(TMP_PREFIX) || name.starts_with(TRASH_PREFIX) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Removes a staging directory on drop unless disarmed.
struct Staged(Option<PathBuf>);

impl Staged {
    fn disarm(mut self) {
        self.0 = None;
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_dir_all(p);
        }
    }
}

/// A checkpoint read back: the record and the tensors.
#[derive(Debug)]
pub struct Loaded {
    /// Its directory.
    pub dir: PathBuf,
    /// `checkpoint.json`.
    pub record: CheckpointRecord,
    /// The weights.
    pub weights: HashMap<String, Tensor>,
    /// The optimiser moments.
    pub optimizer: HashMap<String, Tensor>,
}

/// The checkpoint directory `path` names: a run directory (its `latest.json`) or a checkpoint
/// directory.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    if path.join(RECORD_FILE).is_file() {
        return Ok(path.to_path_buf());
    }
    let lp = path.join(LATEST_FILE);
    let bytes = std::fs::read(&lp).map_err(|_| {
        TrainError::new(
            path.display().to_string(),
            "is neither a run directory (no latest.json) nor a checkpoint (no checkpoint.json)",
        )
    })?;
    let latest: Latest = serde_json::from_slice(&bytes).map_err(|e| io(&lp, e))?;
    Ok(path.join(latest.checkpoint))
}

/// Reads the checkpoint `path` names (see [`resolve`]) and checks its file digests.
pub fn load(path: &Path, dev: &Device) -> Result<Loaded> {
    let dir = resolve(path)?;
    let rp = dir.join(RECORD_FILE);
    let bytes = std::fs::read(&rp).map_err(|e| io(&rp, e))?;
    let record: CheckpointRecord = serde_json::from_slice(&bytes)
        .map_err(|e| io(&rp, format!("not a checkpoint record: {e}")))?;
    if record.format != CHECKPOINT_FORMAT || record.format_version > CHECKPOINT_VERSION {
        return Err(TrainError::new(
            rp.display().to_string(),
            format!(
                "format {} v{} is not {CHECKPOINT_FORMAT} v≤{CHECKPOINT_VERSION}",
                record.format, record.format_version
            ),
        ));
    }
    let read = |name: &str, digest: &str| -> Result<HashMap<String, Tensor>> {
        let p = dir.join(name);
        let d = file_digest(&p)?;
        if d != digest {
            return Err(TrainError::new(
                p.display().to_string(),
                format!("checksum mismatch: BLAKE3 {d}, checkpoint.json records {digest}"),
            ));
        }
        candle_core::safetensors::load(&p, dev).map_err(|e| io(&p, e))
    };
    let weights = read(MODEL_FILE, &record.model_blake3.clone())?;
    let optimizer = read(OPTIMIZER_FILE, &record.optimizer_blake3.clone())?;
    Ok(Loaded {
        dir,
        record,
        weights,
        optimizer,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_save_sweeps_what_a_killed_save_or_prune_left_and_nothing_else() {
        let d = tempfile::tempdir().unwrap();
        let c = d.path();
        for n in [
            ".tmp-step-00000004",
            ".trash-step-00000001",
            "step-00000002",
        ] {
            std::fs::create_dir_all(c.join(n)).unwrap();
            std::fs::write(c.join(n).join(MODEL_FILE), b"x").unwrap();
        }
        sweep(c);
        let mut left: Vec<String> = std::fs::read_dir(c)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["step-00000002"]);
    }

    #[test]
    fn a_failed_atomic_write_keeps_the_earlier_file_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("latest.json");
        write_atomic(&p, b"old").unwrap();
        // a directory where the temporary file would go makes the write fail
        std::fs::create_dir(d.path().join("latest.tmp")).unwrap();
        assert!(write_atomic(&p, b"new").is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
    }
}
