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
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use wamdata_shards::Position;
use wamdata_shards::index::DatasetStats;

use crate::config::TrainConfig;
use crate::error::{ErrorKind, Fault, Result, TrainError};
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

/// A failure reading or writing `p`: an I/O, JSON or safetensors (candle) error as the source.
fn io<E: std::error::Error + Send + Sync + 'static>(p: &Path, e: E) -> TrainError {
    let any: &dyn std::any::Any = &e;
    let (kind, what) = if any.is::<serde_json::Error>() {
        (ErrorKind::Json, "invalid JSON")
    } else if any.is::<candle_core::Error>() {
        (ErrorKind::Tensor, "cannot read or write the tensors")
    } else {
        (ErrorKind::Io, "cannot read or write it")
    };
    TrainError::caused(p.display().to_string(), kind, what, e)
}

/// Writes `bytes` to `path` atomically and durably (a staging file, synced, renamed into place:
/// `wamdata_manifests::store::write_local_file`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    wamdata_manifests::store::write_local_file(path, bytes, true).map_err(|e| {
        let uri = e.uri.clone();
        TrainError::new(uri, e.kind.to_string())
    })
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
    let name = format!("step-{:08}", record.step);
    // Nothing non-finite is ever written: checked before anything is staged.
    let fin = dir.join(&name);
    check_finite(&fin.join(MODEL_FILE), weights)?;
    check_finite(&fin.join(OPTIMIZER_FILE), optimizer)?;
    check_record_finite(&fin.join(RECORD_FILE), &record)?;
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    // What a killed save or prune left: staging and half-removed directories (one process
    // trains into a run directory, so none of them is live).
    sweep(&dir);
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

/// The first non-finite element of the tensors (in name order): [`Fault::NonFiniteCheckpoint`]
/// naming the tensor, the element and `file`, the file that would have held it.
pub(crate) fn check_finite(
    file: &Path,
    tensors: &std::collections::BTreeMap<String, Tensor>,
) -> Result<()> {
    for (name, t) in tensors {
        let values = t
            .flatten_all()?
            .to_dtype(candle_core::DType::F32)?
            .to_vec1::<f32>()?;
        if let Some((element, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Fault::NonFiniteCheckpoint {
                file: file.display().to_string(),
                what: "tensor",
                name: name.clone(),
                element,
                value: v.to_string(),
            }
            .into());
        }
    }
    Ok(())
}

/// A record with a non-finite number: [`Fault::NonFiniteCheckpoint`] naming its key (JSON has
/// no NaN, so such a record could not be read back: "invalid type: null"). The config's and the
/// schedule's numbers are checked by name; every other number by reading the JSON back, which
/// names the path of the first `null` where a number belongs.
fn check_record_finite(file: &Path, record: &CheckpointRecord) -> Result<()> {
    let fault = |name: String, value: String| -> TrainError {
        Fault::NonFiniteCheckpoint {
            file: file.display().to_string(),
            what: "value",
            name,
            element: 0,
            value,
        }
        .into()
    };
    let named = record
        .config
        .numeric_settings()
        .into_iter()
        .map(|(k, v, _)| (format!("config.{k}"), v))
        .chain([
            ("schedule.lr".to_string(), record.schedule.lr),
            ("schedule.min_ratio".to_string(), record.schedule.min_ratio),
        ]);
    for (key, v) in named {
        if !v.is_finite() {
            return Err(fault(key, v.to_string()));
        }
    }
    let json = serde_json::to_vec(record).map_err(|e| io(file, e))?;
    let back: std::result::Result<CheckpointRecord, _> =
        serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_slice(&json));
    match back {
        Err(e) => Err(fault(e.path().to_string(), "non-finite".into())),
        // an optional number written as null reads back as absent
        Ok(r) if r != *record => Err(fault("(an optional number)".into(), "non-finite".into())),
        Ok(_) => Ok(()),
    }
}

/// Prefix of a checkpoint being written (`checkpoints/.tmp-step-…`).
pub const TMP_PREFIX: &str = ".tmp-";
/// Prefix of a pruned checkpoint being removed (`checkpoints/.trash-step-…`).
pub const TRASH_PREFIX: &str = ".trash-";

/// Removes what a killed save or prune left in the run directory `run` (staging and
/// half-removed checkpoint directories, `checkpoints/.tmp-…` and `checkpoints/.trash-…`): run
/// at the start and the end of every training invocation, so a kill inside the last save's
/// prune is cleaned up even when no later save comes. One process trains into a run directory,
/// so none of them is live.
pub(crate) fn sweep_run(run: &Path) {
    sweep(&run.join("checkpoints"));
}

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
/// directory. Where `latest.json` names a checkpoint that is gone (no `checkpoint.json`:
/// deleted by hand, or lost), the newest older `checkpoints/step-…` that is present is used
/// instead, and `warning` says so; with none, the error names `latest.json` and the missing
/// checkpoint.
pub(crate) fn resolve_with(path: &Path, warning: &mut dyn FnMut(String)) -> Result<PathBuf> {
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
    let named = path.join(&latest.checkpoint);
    if named.join(RECORD_FILE).is_file() {
        return Ok(named);
    }
    // The newest complete checkpoint older than the one named.
    let older = std::fs::read_dir(path.join("checkpoints"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_str()?.to_string();
            let step: u64 = n.strip_prefix("step-")?.parse().ok()?;
            (step < latest.step && e.path().join(RECORD_FILE).is_file()).then_some((step, n))
        })
        .max();
    match older {
        Some((step, n)) => {
            warning(format!(
                "{}: names {} (step {}), which holds no {RECORD_FILE}; using the newest older \
                 checkpoint present, checkpoints/{n} (step {step})",
                lp.display(),
                latest.checkpoint,
                latest.step
            ));
            Ok(path.join("checkpoints").join(n))
        }
        None => Err(TrainError::new(
            lp.display().to_string(),
            format!(
                "names {} (step {}), which holds no {RECORD_FILE}, and no older checkpoint is \
                 present",
                latest.checkpoint, latest.step
            ),
        )),
    }
}

/// [`resolve_with`] with its warning sent nowhere.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    resolve_with(path, &mut |_| {})
}

/// Reads the checkpoint `path` names (see [`resolve`]) and checks its file digests.
pub fn load(path: &Path, dev: &Device) -> Result<Loaded> {
    load_with(path, dev, &mut |_| {})
}

/// [`load`], with the warning of a fallback ([`resolve_with`]) passed to `warning`.
pub(crate) fn load_with(
    path: &Path,
    dev: &Device,
    warning: &mut dyn FnMut(String),
) -> Result<Loaded> {
    let dir = resolve_with(path, warning)?;
    let rp = dir.join(RECORD_FILE);
    let bytes = std::fs::read(&rp).map_err(|e| io(&rp, e))?;
    let record: CheckpointRecord = serde_json::from_slice(&bytes).map_err(|e| {
        TrainError::caused(
            rp.display().to_string(),
            ErrorKind::Json,
            "not a checkpoint record",
            e,
        )
    })?;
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

    fn record(step: u64) -> CheckpointRecord {
        let config = TrainConfig::default();
        CheckpointRecord {
            format: CHECKPOINT_FORMAT.into(),
            format_version: CHECKPOINT_VERSION,
            step,
            schedule: Schedule::new(&config.optim, 10),
            config,
            geometry: [1, 1, 1, 1, 1],
            n_params: 2,
            shard_set: ShardSetRef {
                path: "s".into(),
                set_digest: "d".into(),
                n_windows: 1,
                n_train_windows: 1,
            },
            stats: Vec::new(),
            optimizer_t: step,
            position: Position {
                seed: 0,
                epoch: 0,
                index: step,
                set_digest: [0; 32],
            },
            rng: Rng::new(1),
            init_from: None,
            train_action_means: crate::data::ChunkMeans::default(),
            model_blake3: String::new(),
            optimizer_blake3: String::new(),
        }
    }

    fn tensors(values: &[f32]) -> std::collections::BTreeMap<String, Tensor> {
        let t = Tensor::from_vec(values.to_vec(), values.len(), &Device::Cpu).unwrap();
        [("a.weight".to_string(), t)].into_iter().collect()
    }

    #[test]
    fn a_checkpoint_with_a_non_finite_weight_or_value_is_refused_and_nothing_is_written() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path();
        let good = tensors(&[1.0, 2.0]);
        let nan = tensors(&[1.0, f32::NAN]);
        let e = save(run, record(1), &nan, &good, 2).unwrap_err();
        match e.fault() {
            Some(Fault::NonFiniteCheckpoint {
                file,
                what,
                name,
                element,
                value,
            }) => {
                assert!(
                    file.ends_with("checkpoints/step-00000001/model.safetensors"),
                    "{e}"
                );
                assert_eq!(
                    (*what, name.as_str(), *element, value.as_str()),
                    ("tensor", "a.weight", 1, "NaN")
                );
            }
            _ => panic!("{e}"),
        }
        let inf = tensors(&[f32::NEG_INFINITY, 0.0]);
        let e = save(run, record(1), &good, &inf, 2).unwrap_err();
        assert!(
            e.to_string().contains("optimizer.safetensors") && e.to_string().contains("-inf"),
            "{e}"
        );
        // a config value (the schedule's copy of it too)
        let mut r = record(1);
        r.config.optim.lr = f64::NAN;
        let e = save(run, r, &good, &good, 2).unwrap_err();
        assert!(
            e.to_string().contains("value config.optim.lr holds NaN"),
            "{e}"
        );
        // a number elsewhere in the record, found by its path
        let mut r = record(1);
        r.train_action_means.0.push(crate::data::ChunkMean {
            source: "s".into(),
            sub_dataset: "d".into(),
            n_windows: 1,
            sum: vec![0.0, f64::INFINITY],
            count: vec![1, 1],
        });
        let e = save(run, r, &good, &good, 2).unwrap_err();
        assert!(
            e.to_string().contains("train_action_means[0].sum[1]"),
            "{e}"
        );
        assert!(!run.join("checkpoints").exists() && !run.join(LATEST_FILE).exists());
        // finite: written and read back
        let dir = save(run, record(1), &good, &good, 2).unwrap();
        let l = load(run, &Device::Cpu).unwrap();
        assert_eq!((l.dir, l.record.step), (dir, 1));
    }

    #[test]
    fn a_latest_json_naming_a_deleted_checkpoint_falls_back_to_the_newest_older_one() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path();
        let good = tensors(&[1.0, 2.0]);
        for step in [2, 4, 6] {
            save(run, record(step), &good, &good, 3).unwrap();
        }
        std::fs::remove_dir_all(run.join("checkpoints/step-00000006")).unwrap();
        let mut warned = Vec::new();
        let dir = resolve_with(run, &mut |w| warned.push(w)).unwrap();
        assert_eq!(dir, run.join("checkpoints/step-00000004"));
        assert_eq!(warned.len(), 1);
        assert!(
            warned[0].contains("checkpoints/step-00000006") && warned[0].contains("step-00000004"),
            "{warned:?}"
        );
        assert_eq!(load(run, &Device::Cpu).unwrap().record.step, 4);
        // none older: an error naming latest.json and the missing checkpoint
        std::fs::remove_dir_all(run.join("checkpoints/step-00000004")).unwrap();
        std::fs::remove_dir_all(run.join("checkpoints/step-00000002")).unwrap();
        let e = resolve(run).unwrap_err().to_string();
        assert!(
            e.contains("latest.json") && e.contains("step-00000006"),
            "{e}"
        );
    }

    #[test]
    fn a_failed_atomic_write_keeps_the_earlier_file_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("latest.json");
        write_atomic(&p, b"old").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        // a non-empty directory where the file would go makes the rename fail
        let blocked = d.path().join("blocked");
        std::fs::create_dir_all(blocked.join("inner")).unwrap();
        let e = write_atomic(&blocked, b"x").unwrap_err().to_string();
        assert!(e.contains("blocked"), "{e}");
        assert!(blocked.join("inner").is_dir(), "the directory is untouched");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        let mut names = names;
        names.sort();
        assert_eq!(names, ["blocked", "latest.json"], "no staging file left");
    }
}
