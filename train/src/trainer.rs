//! The training loop: one epoch over the shard set's order (held-out episodes skipped), a batch
//! of decoded windows per step, the SPEC §7 objective, AdamW with clipping and the cosine
//! schedule, metrics per step, checkpoints every `checkpoint_every` steps and at the end.
//!
//! Determinism: the weights come from `model.init_seed`, the noise from one explicit RNG whose
//! state is checkpointed, the data from the order's [`Position`](wamdata_shards::Position); the
//! reader yields windows in order whatever its thread count. Resuming from a checkpoint
//! therefore reproduces the uninterrupted run's losses bit for bit, given the same math thread
//! count (candle's CPU matmuls split work by `RAYON_NUM_THREADS`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use candle_core::Device;
use serde::{Deserialize, Serialize};
use wamdata_manifests::action_space::ACTION_DIM;
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_shards::{ReaderConfig, ShardSet, WindowReader};

use crate::checkpoint::{
    self, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointRecord, METRICS_FILE, ShardSetRef,
};
use crate::config::TrainConfig;
use crate::data::{Batcher, ChunkMeans, Normalization, held_out};
use crate::encoder::{HashedNgramEncoder, PatchEncoder};
use crate::error::{ErrorKind, Fault, Result, TrainError};
use crate::model::{ModelShape, WamModel};
use crate::objective::losses;
use crate::optim::{AdamW, Schedule};
use crate::rng::Rng;

/// How a run starts.
#[derive(Debug, Clone)]
pub enum Start {
    /// A new run with this config.
    Fresh(TrainConfig),
    /// Continue the run in the output directory from its latest checkpoint; a config given
    /// must equal the recorded one (`max_steps`, `checkpoint_every`, `keep_checkpoints` aside).
    Resume(Option<TrainConfig>),
    /// A new run from a checkpoint's weights: the model, encoder and text specs come from its
    /// record; `config_toml` (text and file name) layers the other settings on top and may
    /// not change those specs.
    Init {
        /// The checkpoint (or run) to start from.
        checkpoint: PathBuf,
        /// The new settings.
        config_toml: Option<(String, String)>,
    },
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The shard set.
    pub shards: PathBuf,
    /// The run directory.
    pub out: PathBuf,
    /// How the run starts.
    pub start: Start,
    /// Overrides `max_steps`.
    pub max_steps: Option<u64>,
}

/// One step's metrics (a line of `metrics.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// Updates done (1 after the first).
    pub step: u64,
    /// Steps in the epoch.
    pub total_steps: u64,
    /// λ_v·L_v + λ_a·L_a.
    pub loss: f32,
    /// L_v.
    pub loss_video: f32,
    /// L_a.
    pub loss_action: f32,
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Windows in the batch.
    pub batch: usize,
    /// Valid action values in the batch.
    pub n_action_valid: usize,
    /// Windows per second of this step.
    pub samples_per_s: f64,
    /// Fraction of the step spent waiting for data.
    pub data_wait_frac: f64,
    /// Position in the epoch order after the batch.
    pub position: u64,
}

/// A run's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The run directory.
    pub run: String,
    /// The step training started from (0 for a fresh run).
    pub first_step: u64,
    /// Updates done at the end.
    pub step: u64,
    /// Steps of one epoch.
    pub total_steps: u64,
    /// Trainable values.
    pub n_params: usize,
    /// Windows of the set, and those trained on per epoch.
    pub n_windows: u64,
    /// Windows not held out.
    pub n_train_windows: u64,
    /// Loss of the first step of this invocation.
    pub first_loss: Option<f32>,
    /// Loss of the last step.
    pub last_loss: Option<f32>,
    /// Mean loss over the first and last tenth of this invocation's steps.
    pub loss_first_tenth: Option<f32>,
    /// See `loss_first_tenth`.
    pub loss_last_tenth: Option<f32>,
    /// Windows per second over the invocation.
    pub samples_per_s: f64,
    /// Fraction of the wall time spent waiting for data.
    pub data_wait_frac: f64,
    /// Wall seconds.
    pub seconds: f64,
    /// The last checkpoint written.
    pub checkpoint: Option<String>,
}

/// The frozen encoders and model of a config, for windows of `t × height × width`.
pub(crate) fn build(
    cfg: &TrainConfig,
    t: usize,
    height: usize,
    width: usize,
    horizon: usize,
    dev: &Device,
) -> Result<(PatchEncoder, HashedNgramEncoder, WamModel)> {
    let visual = PatchEncoder::new(&cfg.encoder, dev)?;
    let text = HashedNgramEncoder::new(&cfg.text);
    let grid = Batcher::grid_for(&visual, cfg, t, height, width)?;
    let shape = ModelShape {
        grid,
        horizon,
        action_dim: ACTION_DIM,
        text_tokens: 3,
        text_dim: cfg.text.dim,
    };
    let model = WamModel::new(&cfg.model, shape, dev)?;
    Ok((visual, text, model))
}

/// Compares two configs' TOML tables key by key, ignoring `skip` (top-level keys, or
/// `table.key`); the first differing key.
fn first_difference(a: &TrainConfig, b: &TrainConfig, skip: &[&str]) -> Option<String> {
    let ta = toml::Value::try_from(a).ok()?;
    let tb = toml::Value::try_from(b).ok()?;
    let (toml::Value::Table(ta), toml::Value::Table(tb)) = (ta, tb) else {
        return None;
    };
    let mut keys: Vec<&String> = ta.keys().chain(tb.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        if skip.contains(&k.as_str()) {
            continue;
        }
        match (ta.get(k), tb.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                let skipped = |f: &str| skip.contains(&format!("{k}.{f}").as_str());
                for (f, v) in x {
                    if y.get(f) != Some(v) && !skipped(f) {
                        return Some(format!("{k}.{f}"));
                    }
                }
                for f in y.keys() {
                    if !x.contains_key(f) && !skipped(f) {
                        return Some(format!("{k}.{f}"));
                    }
                }
            }
            (x, y) if x != y => return Some(k.clone()),
            _ => {}
        }
    }
    None
}

/// The fault of a step whose loss is not finite: the step, and the batch's windows (`shard:local`
/// in the epoch order's terms), shard files and episodes, each once in batch order.
fn non_finite_loss(
    run: &str,
    step: u64,
    loss: f32,
    windows: &[wamdata_shards::Window],
    index: &wamdata_shards::index::ShardSetIndex,
) -> Fault {
    let mut shards: Vec<String> = Vec::new();
    let mut episodes: Vec<String> = Vec::new();
    let mut refs = Vec::new();
    for w in windows {
        let p = &w.provenance;
        refs.push(format!("{}:{}", p.window.shard, p.window.local));
        let file = index
            .shards
            .get(p.window.shard as usize)
            .map_or_else(|| format!("shard {}", p.window.shard), |s| s.file.clone());
        if !shards.contains(&file) {
            shards.push(file);
        }
        if !episodes.contains(&p.episode_id) {
            episodes.push(p.episode_id.clone());
        }
    }
    Fault::NonFiniteLoss {
        run: run.to_string(),
        step,
        loss,
        windows: refs.join(", "),
        shards: shards.join(", "),
        episodes: episodes.join(", "),
    }
}

/// The config of an `--init` run: the checkpoint's record, `text` layered on top, the module
/// specs (model, encoder, text) protected.
pub(crate) fn layer_init_config(
    recorded: &TrainConfig,
    text: Option<&(String, String)>,
) -> Result<TrainConfig> {
    let Some((text, file)) = text else {
        return Ok(recorded.clone());
    };
    let base = toml::Value::try_from(recorded).map_err(|e| {
        TrainError::caused(
            file,
            ErrorKind::Toml,
            "cannot encode the recorded config",
            e,
        )
    })?;
    let over: toml::Table = toml::from_str(text)
        .map_err(|e| TrainError::new(file, e.to_string()).with_kind(ErrorKind::Toml))?;
    let toml::Value::Table(mut merged) = base else {
        return Err(TrainError::new(file, "the recorded config is not a table"));
    };
    for (k, v) in over {
        match (merged.get_mut(&k), v) {
            (Some(toml::Value::Table(dst)), toml::Value::Table(src)) => {
                for (f, x) in src {
                    if ["model", "encoder", "text"].contains(&k.as_str()) && dst.get(&f) != Some(&x)
                    {
                        return Err(TrainError::new(
                            file,
                            format!(
                                "{k}.{f}: --init keeps the checkpoint's modules (module identity \
                                 is protected); remove {k}.{f} or train a new model"
                            ),
                        ));
                    }
                    dst.insert(f, x);
                }
            }
            (_, v) => {
                merged.insert(k, v);
            }
        }
    }
    let c: TrainConfig = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| {
            TrainError::new(file, e.to_string()).with_kind(ErrorKind::Toml)
        })?;
    c.validate(file)?;
    Ok(c)
}

/// How a run starts, resolved: its config and the checkpoint it resumes or starts from.
struct Resolved {
    cfg: TrainConfig,
    resume: Option<checkpoint::Loaded>,
    init: Option<checkpoint::Loaded>,
}

/// Resolves `opts.start` against the run directory: a fresh or `--init` run needs one without a
/// run; a resumed run loads its latest checkpoint (warning through `progress` when `latest.json`
/// names one that is gone) and checks its config against the shard set.
fn resolve_start(
    opts: &TrainOptions,
    index: &wamdata_shards::index::ShardSetIndex,
    host: &Device,
    progress: &dyn Progress,
) -> Result<Resolved> {
    let out = &opts.out;
    let ops = out.display().to_string();
    let sp = opts.shards.display().to_string();
    let r = match &opts.start {
        Start::Fresh(c) => {
            if out.join(checkpoint::LATEST_FILE).exists() {
                return Err(TrainError::new(
                    &ops,
                    "already holds a run; pass --resume to continue it or choose another --out",
                ));
            }
            Resolved {
                cfg: c.clone(),
                resume: None,
                init: None,
            }
        }
        Start::Resume(c) => {
            let loaded = checkpoint::load_with(out, host, &mut |w| progress.warn(&w))?;
            // A kill inside the previous invocation's last prune left its `.trash-…`.
            checkpoint::sweep_run(out);
            let rc = resumed_config(&loaded, index, &sp, c.as_ref())?;
            Resolved {
                cfg: rc,
                resume: Some(loaded),
                init: None,
            }
        }
        Start::Init {
            checkpoint: ck,
            config_toml,
        } => {
            if out.join(checkpoint::LATEST_FILE).exists() {
                return Err(TrainError::new(
                    &ops,
                    "already holds a run; choose another --out",
                ));
            }
            let loaded = checkpoint::load(ck, host)?;
            let c = layer_init_config(&loaded.record.config, config_toml.as_ref())?;
            Resolved {
                cfg: c,
                resume: None,
                init: Some(loaded),
            }
        }
    };
    Ok(r)
}

/// The episodes held out of training and the windows left to train on (an error when none is).
fn training_windows(
    set: &ShardSet,
    cfg: &TrainConfig,
    sp: &str,
) -> Result<(std::collections::BTreeSet<String>, u64)> {
    let held = held_out(set.segments(), cfg.data.holdout_fraction);
    let n_train: u64 = set
        .segments()
        .iter()
        .filter(|s| !held.contains(&s.episode_id))
        .map(|s| s.n_windows)
        .sum();
    if n_train == 0 {
        return Err(TrainError::new(
            sp,
            "no window to train on (all held out or empty)",
        ));
    }
    Ok((held, n_train))
}

/// Where a run stands when its loop starts: the step, the noise generator, the action means of
/// the windows seen, the checkpoint its weights came from, and the reader at its position.
struct Resumed {
    step: u64,
    rng: Rng,
    means: ChunkMeans,
    init_from: Option<String>,
    reader: WindowReader,
}

/// Loads a resumed run's weights, optimiser state and position (or starts at the beginning of
/// the epoch), and an `--init` run's weights.
fn restore(
    r: &Resolved,
    set: &Arc<ShardSet>,
    model: &WamModel,
    opt: &mut AdamW,
    sp: &str,
) -> Result<Resumed> {
    let cfg = &r.cfg;
    let rcfg = ReaderConfig {
        seed: cfg.data.order_seed,
        epoch: 0,
        threads: cfg.data.threads.max(1),
        prefetch: cfg.data.prefetch.max(1),
        rank: None,
    };
    let mut state = Resumed {
        step: 0,
        rng: Rng::derive(cfg.seed, "noise"),
        means: ChunkMeans::default(),
        init_from: None,
        reader: match &r.resume {
            Some(l) => WindowReader::resume(set.clone(), rcfg, &l.record.position),
            None => WindowReader::new(set.clone(), rcfg),
        }
        .map_err(|e| TrainError::shards(sp, "cannot start reading the shard set", e))?,
    };
    if let Some(l) = &r.resume {
        let f = l.dir.join(checkpoint::MODEL_FILE).display().to_string();
        model.params().load(&l.weights, &f)?;
        let f = l.dir.join(checkpoint::OPTIMIZER_FILE).display().to_string();
        opt.load(&l.optimizer, l.record.optimizer_t, &f)?;
        state.rng = l.record.rng;
        state.step = l.record.step;
        state.means = l.record.train_action_means.clone();
        state.init_from = l.record.init_from.clone();
    }
    Ok(state)
}

/// What one optimisation step gives: the loss and its parts, the learning rate, the gradient
/// norm before clipping and the valid action values of the batch.
struct Update {
    loss: f32,
    loss_video: f32,
    loss_action: f32,
    lr: f64,
    grad_norm: f64,
    n_action_valid: usize,
}

/// Everything one optimisation step reads.
struct Stepper<'a> {
    model: &'a WamModel,
    batcher: &'a Batcher<'a>,
    schedule: &'a Schedule,
    cfg: &'a TrainConfig,
    dev: &'a Device,
    index: &'a wamdata_shards::index::ShardSetIndex,
    /// The run directory, for the error's place.
    run: &'a str,
}

impl Stepper<'_> {
    /// Step `step + 1` on `windows`: the losses, backward, gradient clipping and the AdamW update.
    fn update(
        &self,
        opt: &mut AdamW,
        rng: &mut Rng,
        windows: &[wamdata_shards::Window],
        step: u64,
    ) -> Result<Update> {
        let refs: Vec<&wamdata_shards::Window> = windows.iter().collect();
        let at = |what: &str| format!("{}: step {}: {what}", self.run, step + 1);
        let batch = self.batcher.batch(&refs).map_err(|e| e.at(at("batch")))?;
        let l = losses(self.model, &batch, &self.cfg.objective, rng, self.dev)
            .map_err(|e| e.at(at("forward and loss")))?;
        let loss = l
            .total
            .to_scalar::<f32>()
            .map_err(|e| TrainError::from(e).at(at("loss")))?;
        if !loss.is_finite() {
            return Err(non_finite_loss(self.run, step + 1, loss, windows, self.index).into());
        }
        let grads = l
            .total
            .backward()
            .map_err(|e| TrainError::from(e).at(at("backward")))?;
        let vars = self.model.params().vars();
        let gn = AdamW::grad_norm(vars, &grads).map_err(|e| e.at(at("gradient norm")))?;
        let clip = if gn > self.cfg.optim.clip_norm && gn > 0.0 {
            self.cfg.optim.clip_norm / gn
        } else {
            1.0
        };
        let lr = self.schedule.lr_at(step);
        opt.step(vars, &grads, lr, clip)
            .map_err(|e| e.at(at("optimizer step")))?;
        Ok(Update {
            loss,
            loss_video: l.video,
            loss_action: l.action,
            lr,
            grad_norm: gn,
            n_action_valid: batch.n_action_valid,
        })
    }
}

/// Trains (module docs). Writes `config.toml`, `metrics.jsonl` and checkpoints under
/// `opts.out`.
pub fn train(opts: &TrainOptions, progress: &dyn Progress) -> Result<TrainSummary> {
    // Checkpoints are read onto the CPU; the run's device is chosen once its config is known.
    let host = Device::Cpu;
    let sp = opts.shards.display().to_string();
    let set = Arc::new(
        ShardSet::open(&opts.shards)
            .map_err(|e| TrainError::shards(&sp, "cannot open the shard set", e))?,
    );
    let index = set.index().clone();
    let out = &opts.out;
    let ops = out.display().to_string();
    let mut resolved = resolve_start(opts, &index, &host, progress)?;
    if let Some(m) = opts.max_steps {
        resolved.cfg.max_steps = Some(m);
    }
    let cfg = resolved.cfg.clone();
    cfg.validate("config")?;
    let dev = crate::config::open_device(&cfg.device)?;
    let g = &index.geometry;
    let (t, h, w) = (
        g.frames as usize,
        index.canvas.height as usize,
        index.canvas.width as usize,
    );
    let horizon = g.action_horizon as usize;
    let (visual, text, model) =
        build(&cfg, t, h, w, horizon, &dev).map_err(|e| e.at(format!("{ops}: model build")))?;
    let norm = Normalization::new(&index.stats, &cfg.norm);
    // The epoch: windows not held out.
    let (held, n_train) = training_windows(&set, &cfg, &sp)?;
    let total = n_train.div_ceil(cfg.batch_size as u64);
    let schedule = Schedule::new(&cfg.optim, total);
    let mut opt = AdamW::new(&cfg.optim, model.params().vars())?;
    let Resumed {
        mut step,
        mut rng,
        mut means,
        mut init_from,
        mut reader,
    } = restore(&resolved, &set, &model, &mut opt, &sp)?;
    let end = cfg.max_steps.map_or(total, |m| m.min(total));
    let phase = |step| Phase {
        name: "train",
        unit: "steps",
        total: end,
        done: step,
    };
    if let Some(l) = &resolved.resume {
        if end < step {
            return Err(Fault::ResumeBehind {
                run: ops,
                step,
                max_steps: end,
            }
            .into());
        }
        if end == step {
            // Nothing left to train (the epoch or --max-steps reached): the run directory is
            // left as it is.
            progress.start(phase(step));
            let run = Tally::new(step);
            return Ok(run.summary(
                ops,
                total,
                n_train,
                &model,
                &index,
                0.0,
                Some(l.dir.display().to_string()),
            ));
        }
    }
    if let Some(l) = &resolved.init {
        let f = l.dir.join(checkpoint::MODEL_FILE).display().to_string();
        model.params().load(&l.weights, &f)?;
        init_from = Some(l.dir.display().to_string());
    }
    write_config(out, &cfg)?;
    let (mut metrics, mps) = open_metrics(out, resolved.resume.is_some(), step)?;
    progress.start(phase(step));
    let batcher = Batcher {
        visual: &visual,
        text: &text,
        norm: &norm,
        grid: model.shape().grid,
        patch: cfg.model.patch[1],
        device: &dev,
    };
    let stepper = Stepper {
        model: &model,
        batcher: &batcher,
        schedule: &schedule,
        cfg: &cfg,
        dev: &dev,
        index: &index,
        run: &ops,
    };
    let identity = RunIdentity {
        cfg: &cfg,
        model: &model,
        horizon,
        shards: &sp,
        index: &index,
        n_train,
        schedule,
        init_from: init_from.clone(),
    };
    let started = Instant::now();
    let mut run = Tally::new(step);
    let mut last_ckpt = None;
    while step < end {
        let t0 = Instant::now();
        let (windows, wait) = next_batch(&mut reader, &held, &mut means, cfg.batch_size, &sp)?;
        if windows.is_empty() {
            break;
        }
        let pos = reader.position();
        let u = stepper.update(&mut opt, &mut rng, &windows, step)?;
        step += 1;
        let dt = t0.elapsed().as_secs_f64();
        run.step = step;
        run.wait_total += wait;
        run.samples += windows.len() as u64;
        run.losses.push(u.loss);
        let m = StepMetrics {
            step,
            total_steps: total,
            loss: u.loss,
            loss_video: u.loss_video,
            loss_action: u.loss_action,
            lr: u.lr,
            grad_norm: u.grad_norm,
            batch: windows.len(),
            n_action_valid: u.n_action_valid,
            samples_per_s: windows.len() as f64 / dt.max(1e-9),
            data_wait_frac: wait / dt.max(1e-9),
            position: pos.index,
        };
        append_metrics(&mut metrics, &m, &mps)?;
        progress.advance(1);
        progress.status(&format!("loss {:.4}", m.loss));
        if step.is_multiple_of(cfg.checkpoint_every) || step == end {
            let dir = checkpoint::save(
                out,
                identity.record(step, pos, rng, opt.t, &means),
                &model.params().tensors(),
                &opt.state(),
                cfg.keep_checkpoints,
            )?;
            last_ckpt = Some(dir.display().to_string());
        }
    }
    metrics
        .sync_all()
        .map_err(|e| TrainError::io(&mps, "cannot sync the metrics", e))?;
    checkpoint::sweep_run(out);
    let secs = started.elapsed().as_secs_f64();
    Ok(run.summary(ops, total, n_train, &model, &index, secs, last_ckpt))
}

/// Creates the run directory `out` and writes the run's `config.toml` into it.
fn write_config(out: &Path, cfg: &TrainConfig) -> Result<()> {
    let ops = out.display().to_string();
    std::fs::create_dir_all(out)
        .map_err(|e| TrainError::io(&ops, "cannot create the run directory", e))?;
    let cfg_text = toml::to_string(cfg)
        .map_err(|e| TrainError::caused(&ops, ErrorKind::Toml, "cannot encode the config", e))?;
    checkpoint::write_atomic(&out.join("config.toml"), cfg_text.as_bytes())
}

/// What every checkpoint of a run records besides its step, position and state.
struct RunIdentity<'a> {
    cfg: &'a TrainConfig,
    model: &'a WamModel,
    horizon: usize,
    /// The shard set's path as given.
    shards: &'a str,
    index: &'a wamdata_shards::index::ShardSetIndex,
    n_train: u64,
    schedule: Schedule,
    init_from: Option<String>,
}

impl RunIdentity<'_> {
    /// The checkpoint record of `step`: the reader at `pos`, the noise generator `rng`, the
    /// optimiser's step count `opt_t` and the action means of the windows seen.
    fn record(
        &self,
        step: u64,
        pos: wamdata_shards::Position,
        rng: Rng,
        opt_t: u64,
        means: &ChunkMeans,
    ) -> CheckpointRecord {
        CheckpointRecord {
            format: CHECKPOINT_FORMAT.into(),
            format_version: CHECKPOINT_VERSION,
            step,
            config: self.cfg.clone(),
            geometry: {
                let gr = self.model.shape().grid;
                [gr.frames, gr.rows, gr.cols, gr.token_dim, self.horizon]
            },
            n_params: self.model.params().n_values(),
            shard_set: ShardSetRef {
                path: self.shards.to_string(),
                set_digest: self.index.set_digest.clone(),
                n_windows: self.index.n_windows,
                n_train_windows: self.n_train,
            },
            stats: self.index.stats.clone(),
            schedule: self.schedule,
            optimizer_t: opt_t,
            position: pos,
            rng,
            init_from: self.init_from.clone(),
            train_action_means: means.clone(),
            model_blake3: String::new(),
            optimizer_blake3: String::new(),
        }
    }
}

/// What the steps of one invocation add up to.
struct Tally {
    first_step: u64,
    step: u64,
    wait_total: f64,
    samples: u64,
    losses: Vec<f32>,
}

impl Tally {
    fn new(step: u64) -> Tally {
        Tally {
            first_step: step,
            step,
            wait_total: 0.0,
            samples: 0,
            losses: Vec::new(),
        }
    }

    /// The run's summary after `secs` seconds of steps, its last checkpoint `checkpoint`.
    #[allow(clippy::too_many_arguments)]
    fn summary(
        &self,
        run: String,
        total: u64,
        n_train: u64,
        model: &WamModel,
        index: &wamdata_shards::index::ShardSetIndex,
        secs: f64,
        checkpoint: Option<String>,
    ) -> TrainSummary {
        let tenth = |first: bool| loss_tenth(&self.losses, first);
        TrainSummary {
            run,
            first_step: self.first_step,
            step: self.step,
            total_steps: total,
            n_params: model.params().n_values(),
            n_windows: index.n_windows,
            n_train_windows: n_train,
            first_loss: self.losses.first().copied(),
            last_loss: self.losses.last().copied(),
            loss_first_tenth: tenth(true),
            loss_last_tenth: tenth(false),
            samples_per_s: self.samples as f64 / secs.max(1e-9),
            data_wait_frac: self.wait_total / secs.max(1e-9),
            seconds: secs,
            checkpoint,
        }
    }
}

/// The config of a resumed run: the recorded one, refused for another shard set or other
/// normalisation statistics, with the settings that are not part of the run's identity taken
/// from `given` (a config given that changes anything else is refused).
fn resumed_config(
    loaded: &checkpoint::Loaded,
    index: &wamdata_shards::index::ShardSetIndex,
    sp: &str,
    given: Option<&TrainConfig>,
) -> Result<TrainConfig> {
    let r = &loaded.record;
    let rp = loaded
        .dir
        .join(checkpoint::RECORD_FILE)
        .display()
        .to_string();
    if r.shard_set.set_digest != index.set_digest {
        return Err(TrainError::new(
            sp,
            format!(
                "this shard set (digest {}) is not the one {rp} was trained on (digest \
                 {}); resume with the original shard set, or start a new run with --init",
                index.set_digest, r.shard_set.set_digest
            ),
        ));
    }
    if r.stats != index.stats {
        return Err(TrainError::new(
            sp,
            format!(
                "the normalisation statistics differ from those recorded in {rp}; \
                 resume with the original shard set, or start a new run with --init"
            ),
        ));
    }
    let mut rc = r.config.clone();
    if let Some(c) = given {
        // Not part of the run's identity: the reader yields windows in the same order
        // whatever its thread count and read-ahead (docs/train.md, "Exact resume").
        let skip = [
            "max_steps",
            "checkpoint_every",
            "keep_checkpoints",
            "device",
            "data.threads",
            "data.prefetch",
        ];
        if let Some(k) = first_difference(c, &r.config, &skip) {
            return Err(TrainError::new(
                &rp,
                format!(
                    "--config changes {k}; a resumed run keeps its config (start a new run with --init to change it)"
                ),
            ));
        }
        rc.max_steps = c.max_steps;
        rc.checkpoint_every = c.checkpoint_every;
        rc.keep_checkpoints = c.keep_checkpoints;
        rc.device = c.device.clone();
        rc.data.threads = c.data.threads;
        rc.data.prefetch = c.data.prefetch;
    }
    Ok(rc)
}

/// `metrics.jsonl` of the run `out`, opened for appending (with its path): a resumed run drops
/// the lines after its checkpoint's `step`, a new one starts it empty.
fn open_metrics(out: &Path, resumed: bool, step: u64) -> Result<(std::fs::File, String)> {
    let mp = out.join(METRICS_FILE);
    let mps = mp.display().to_string();
    if resumed {
        let old = std::fs::read_to_string(&mp).unwrap_or_default();
        let kept: String = old
            .lines()
            .filter(|l| serde_json::from_str::<StepMetrics>(l).is_ok_and(|m| m.step <= step))
            .map(|l| format!("{l}\n"))
            .collect();
        checkpoint::write_atomic(&mp, kept.as_bytes())?;
    } else {
        checkpoint::write_atomic(&mp, b"")?;
    }
    let metrics = std::fs::OpenOptions::new()
        .append(true)
        .open(&mp)
        .map_err(|e| TrainError::io(&mps, "cannot open the metrics for appending", e))?;
    Ok((metrics, mps))
}

/// The next batch of up to `batch_size` training windows (the held-out episodes' skipped, the
/// kept ones counted into `means`) and the seconds spent waiting for the reader; empty at the
/// end of the epoch.
fn next_batch(
    reader: &mut WindowReader,
    held: &std::collections::BTreeSet<String>,
    means: &mut ChunkMeans,
    batch_size: usize,
    sp: &str,
) -> Result<(Vec<wamdata_shards::Window>, f64)> {
    let mut wait = 0f64;
    let mut windows = Vec::with_capacity(batch_size);
    while windows.len() < batch_size {
        let tw = Instant::now();
        let next = reader.next();
        wait += tw.elapsed().as_secs_f64();
        match next {
            None => break,
            Some(Err(e)) => return Err(TrainError::shards(sp, "cannot read a window", e)),
            Some(Ok(s)) => {
                if !held.contains(&s.window.provenance.episode_id) {
                    means.add(&s.window);
                    windows.push(s.window);
                }
            }
        }
    }
    Ok((windows, wait))
}

/// Appends the step's line to `metrics.jsonl` (`mps`), in one write (O_APPEND: a kill tears at
/// most this line, which a resume drops with every line after its checkpoint).
fn append_metrics(metrics: &mut std::fs::File, m: &StepMetrics, mps: &str) -> Result<()> {
    let mut line = serde_json::to_vec(m).map_err(|e| {
        TrainError::caused(mps, ErrorKind::Json, "cannot encode the step metrics", e)
    })?;
    line.push(b'\n');
    metrics
        .write_all(&line)
        .map_err(|e| TrainError::io(mps, "cannot append the step metrics", e))
}

/// The mean loss of the first (or last) tenth of the steps (at least one); `None` without
/// steps.
fn loss_tenth(losses: &[f32], first: bool) -> Option<f32> {
    if losses.is_empty() {
        return None;
    }
    let k = (losses.len() / 10).max(1);
    let s = if first {
        &losses[..k]
    } else {
        &losses[losses.len() - k..]
    };
    Some(s.iter().sum::<f32>() / s.len() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MaskMode;
    use crate::model::Grid;
    use crate::objective::Batch;
    use candle_core::Tensor;

    fn tiny(mask: MaskMode) -> TrainConfig {
        let mut c = TrainConfig::default();
        c.model.d_model = 32;
        c.model.n_layers = 1;
        c.model.mask = mask;
        c.text.dim = 8;
        c
    }

    /// A fixed synthetic batch on a 3×2×2 grid, H = 4.
    fn batch(dev: &Device) -> (Grid, Batch) {
        let g = Grid {
            frames: 3,
            rows: 2,
            cols: 2,
            token_dim: 4,
        };
        let mut r = Rng::new(3);
        let (b, h) = (2, 4);
        let mut mask = vec![0f32; b * h * ACTION_DIM];
        for k in 0..b * h {
            for s in 34..44 {
                mask[k * ACTION_DIM + s] = 1.0;
            }
        }
        let act: Vec<f32> = mask.iter().map(|&m| m * r.normal() as f32 * 0.5).collect();
        let batch = Batch {
            video: Tensor::from_vec(r.normals(b * g.n_tokens() * 4), (b, g.n_tokens(), 4), dev)
                .unwrap(),
            action: Tensor::from_vec(act, (b, h, ACTION_DIM), dev).unwrap(),
            action_mask: Tensor::from_vec(mask, (b, h, ACTION_DIM), dev).unwrap(),
            text: Tensor::from_vec(r.normals(b * 3 * 8), (b, 3, 8), dev).unwrap(),
            proprio: Tensor::from_vec(r.normals(b * 160), (b, 160), dev).unwrap(),
            n_action_valid: b * h * 10,
        };
        (g, batch)
    }

    /// Trains `steps` steps on the fixed batch; the per-step losses, and the loss under one
    /// fixed draw of noise and timesteps before and after.
    fn run(mask: MaskMode, steps: usize) -> (Vec<f32>, f32, f32) {
        let dev = Device::Cpu;
        let cfg = tiny(mask);
        let (g, b) = batch(&dev);
        let shape = ModelShape {
            grid: g,
            horizon: 4,
            action_dim: ACTION_DIM,
            text_tokens: 3,
            text_dim: 8,
        };
        let model = WamModel::new(&cfg.model, shape, &dev).unwrap();
        let probe = |model: &WamModel| {
            let mut r = Rng::new(99);
            let mut s = 0f32;
            for _ in 0..8 {
                let l = losses(model, &b, &cfg.objective, &mut r, &dev).unwrap();
                s += l.total.to_scalar::<f32>().unwrap();
            }
            s / 8.0
        };
        let before = probe(&model);
        let mut opt = AdamW::new(&cfg.optim, model.params().vars()).unwrap();
        let mut rng = Rng::new(11);
        let mut out = Vec::new();
        for _ in 0..steps {
            let l = losses(&model, &b, &cfg.objective, &mut rng, &dev).unwrap();
            let grads = l.total.backward().unwrap();
            let vars = model.params().vars();
            let gn = AdamW::grad_norm(vars, &grads).unwrap();
            let clip = if gn > 1.0 { 1.0 / gn } else { 1.0 };
            opt.step(vars, &grads, 1e-2, clip).unwrap();
            out.push(l.total.to_scalar::<f32>().unwrap());
        }
        (out, before, probe(&model))
    }

    #[test]
    fn loss_falls_on_a_fixed_batch_and_runs_repeat_bit_for_bit() {
        let (a, before, after) = run(MaskMode::Mutual, 80);
        // 80 steps of the small model with the state path lower the loss by ~15 % (1.60 → 1.37).
        assert!(after < 0.9 * before, "{before} → {after}");
        assert_eq!(run(MaskMode::Mutual, 5).0, a[..5].to_vec());
        for m in [
            MaskMode::ActionSeesVideo,
            MaskMode::VideoSeesAction,
            MaskMode::Isolated,
        ] {
            assert!(run(m, 2).0.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn init_config_protects_the_modules() {
        let rec = TrainConfig::default();
        let c = layer_init_config(
            &rec,
            Some(&("[optim]\nlr = 3e-4\n".into(), "ft.toml".into())),
        )
        .unwrap();
        assert_eq!(c.optim.lr, 3e-4);
        assert_eq!(c.model, rec.model);
        let e = layer_init_config(
            &rec,
            Some(&("[model]\nn_layers = 5\n".into(), "ft.toml".into())),
        )
        .unwrap_err();
        assert!(e.to_string().contains("model.n_layers"), "{e}");
        // Restating the recorded value is fine.
        assert!(
            layer_init_config(&rec, Some(&("[model]\nn_layers = 2\n".into(), "f".into()))).is_ok()
        );
    }
}
