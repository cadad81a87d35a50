//! Inference (SPEC §7): synchronised Euler denoising along the diagonal — both streams share
//! `t_i = 1 − f_ρ(1 − i/N)`, `N = inference.steps` — from noise to an action chunk, the first
//! latent frame clamped to the observation (and re-pinned after every step), the chunk
//! denormalised to the shard set's slot units per dataset. The evaluation compares predicted
//! chunks on held-out windows with the mean-action baseline (the dataset's per-slot mean).

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use wamdata_manifests::action_space::{ACTION_DIM, slots};
use wamdata_shards::{ShardSet, Window, WindowRef};

use crate::checkpoint::{self, CheckpointRecord};
use crate::data::{Batcher, Normalization, held_out};
use crate::encoder::{HashedNgramEncoder, PatchEncoder};
use crate::error::{Result, TrainError};
use crate::model::{ModelInput, WamModel};
use crate::native::{IndexMaps, NativeChunk, to_native};
use crate::objective::inference_schedule;
use crate::rng::Rng;
use crate::trainer::build;

/// A trained model ready to predict.
#[derive(Debug)]
pub struct Predictor {
    /// The checkpoint's record.
    pub record: CheckpointRecord,
    /// Its directory.
    pub dir: String,
    visual: PatchEncoder,
    text: HashedNgramEncoder,
    model: WamModel,
    norm: Normalization,
    device: Device,
    /// Euler steps N (`inference.steps` of the record unless overridden).
    pub steps: usize,
    index_maps: IndexMaps,
}

/// A predicted action chunk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// The valid slots (mask of the window's first step), ascending.
    pub slots: Vec<usize>,
    /// Their names.
    pub slot_names: Vec<String>,
    /// `H` rows of `slots.len()` values, in slot units (metres, 6D rotation, gripper 0–1, …).
    pub actions: Vec<Vec<f64>>,
    /// The same chunk normalised (the model's space), all 80 slots per step, masked ones 0.
    pub normalized: Vec<Vec<f32>>,
    /// The chunk's validity, `H` rows of 80 (0/1), as recorded with the window.
    pub mask: Vec<Vec<u8>>,
    /// The chunk in native units through the dataset's inverse index map (SPEC §3), when the
    /// predictor knows the map ([`Predictor::set_index_maps`]).
    pub native: Option<NativeChunk>,
}

/// Errors of a predicted chunk against the window's recorded one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkError {
    /// Mean squared error of the model over valid values, normalised units.
    pub model_mse: f64,
    /// Mean squared error of the mean-action baseline (the mean of the dataset's training
    /// chunks, recorded in the checkpoint), normalised units.
    pub baseline_mse: f64,
    /// The same with the shard index's mean (computed over every stored episode, the
    /// held-out ones included: an optimistic baseline), normalised units.
    pub index_mean_mse: f64,
    /// Valid values compared.
    pub n_values: usize,
}

/// The evaluation on held-out windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Windows evaluated (held-out episodes with at least one valid action).
    pub n_windows: usize,
    /// Held-out episodes they come from.
    pub n_episodes: usize,
    /// Those episodes as `source/sub_dataset/episode_id`.
    pub episodes: Vec<String>,
    /// Valid values compared.
    pub n_values: usize,
    /// Model MSE (normalised units), pooled over values.
    pub model_mse: f64,
    /// Mean-action baseline MSE (the training chunks' mean per dataset and slot), pooled.
    pub baseline_mse: f64,
    /// The index statistics' mean as the baseline (includes the held-out episodes), pooled.
    pub index_mean_mse: f64,
    /// Where the baseline's means come from: `training windows` (recorded in the checkpoint)
    /// or `index statistics` (a checkpoint without the record).
    pub baseline: String,
    /// Denoised samples averaged per prediction.
    pub samples: usize,
    /// Euler steps per denoising.
    pub steps: usize,
    /// Windows where the model beats the baseline.
    pub n_model_better: usize,
    /// `model_mse < baseline_mse`.
    pub model_beats_baseline: bool,
}

impl Predictor {
    /// Loads the checkpoint `path` names (a run directory or a checkpoint directory) onto the
    /// CPU.
    pub fn load(path: &Path) -> Result<Predictor> {
        Predictor::load_on(path, "cpu")
    }

    /// Loads the checkpoint onto `device` (`cpu`, `cuda` or `cuda:N`, as `device` in
    /// `train.toml`; a checkpoint trained on one device predicts on any).
    pub fn load_on(path: &Path, device: &str) -> Result<Predictor> {
        let dev = crate::config::open_device(device)?;
        let l = checkpoint::load(path, &Device::Cpu)?;
        let r = &l.record;
        let gsh = r.geometry;
        // The canvas the weights were trained for follows from the grid (checked per window).
        let enc = &r.config.encoder;
        let p = r.config.model.patch[1];
        let t = 1 + (gsh[0] - 1) * enc.temporal;
        let (h, w) = (gsh[1] * p * enc.spatial, gsh[2] * p * enc.spatial);
        let (visual, text, model) = build(&r.config, t, h, w, gsh[4], &dev)?;
        let f = l.dir.join(checkpoint::MODEL_FILE).display().to_string();
        model.params().load(&l.weights, &f)?;
        Ok(Predictor {
            norm: Normalization::new(&r.stats, &r.config.norm),
            steps: l.record.config.inference.steps,
            record: l.record,
            dir: l.dir.display().to_string(),
            visual,
            text,
            model,
            device: dev,
            index_maps: IndexMaps::new(),
        })
    }

    /// The index maps predictions are converted back to native units through (none by
    /// default: predictions stay in slot units).
    pub fn set_index_maps(&mut self, maps: IndexMaps) {
        self.index_maps = maps;
    }

    /// The index maps predictions are converted back through.
    pub fn index_maps(&self) -> &IndexMaps {
        &self.index_maps
    }

    fn batcher(&self) -> Batcher<'_> {
        Batcher {
            visual: &self.visual,
            text: &self.text,
            norm: &self.norm,
            grid: self.model.shape().grid,
            patch: self.record.config.model.patch[1],
            device: &self.device,
        }
    }

    /// Denoises an action chunk for the observation of `w` (its first frame, language, state
    /// and action mask): the mean of `samples` (at least 1) chunks denoised from independent
    /// noise drawn from `seed` — averaging samples estimates the conditional mean, which is
    /// what a squared error rewards.
    pub fn predict(&self, w: &Window, seed: u64, samples: usize) -> Result<Prediction> {
        let k = samples.max(1);
        let mut acc: Option<Vec<Vec<f32>>> = None;
        for i in 0..k {
            let rows = self.denoise(w, seed.wrapping_add(i as u64))?;
            acc = Some(match acc {
                None => rows,
                Some(mut a) => {
                    for (ra, r) in a.iter_mut().zip(&rows) {
                        for (x, y) in ra.iter_mut().zip(r) {
                            *x += y;
                        }
                    }
                    a
                }
            });
        }
        let mut norm_rows = acc.unwrap_or_default();
        for r in &mut norm_rows {
            for x in r.iter_mut() {
                *x /= k as f32;
            }
        }
        let (_, mask, _, _) = self.batcher().signals(w)?;
        let p = &w.provenance;
        let (an, _) = self.norm.get(&p.source, &p.sub_dataset)?;
        let valid: Vec<usize> = (0..ACTION_DIM).filter(|&s| mask[s] != 0.0).collect();
        let names = slots();
        // Norm⁻¹ for every valid value (masked values stay 0).
        let slot_rows: Vec<[f64; ACTION_DIM]> = norm_rows
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let mut row = [0f64; ACTION_DIM];
                for (s, x) in row.iter_mut().enumerate() {
                    if mask[k * ACTION_DIM + s] != 0.0 {
                        *x = an.denormalize(s, f64::from(r[s]));
                    }
                }
                row
            })
            .collect();
        let native = match self.index_maps.get(&p.source, &p.sub_dataset) {
            Some(map) => Some(to_native(
                map,
                &format!("{}/{} episode {}", p.source, p.sub_dataset, p.episode_id),
                &slot_rows,
                &mask,
            )?),
            None => None,
        };
        Ok(Prediction {
            slot_names: valid.iter().map(|&s| names[s].name.clone()).collect(),
            actions: slot_rows
                .iter()
                .map(|r| valid.iter().map(|&s| r[s]).collect())
                .collect(),
            slots: valid,
            normalized: norm_rows,
            mask: mask
                .chunks(ACTION_DIM)
                .map(|r| r.iter().map(|&x| u8::from(x != 0.0)).collect())
                .collect(),
            native,
        })
    }

    /// One synchronised Euler denoising from the noise of `seed`: the normalised chunk, `H`
    /// rows of 80.
    fn denoise(&self, w: &Window, seed: u64) -> Result<Vec<Vec<f32>>> {
        let dev = &self.device;
        let b = self.batcher();
        let clean = b.video_tokens(w)?.unsqueeze(0)?;
        let (_, nv, dt) = clean.dims3()?;
        let nf = self.model.shape().grid.per_frame();
        let (_, mask, prop, _) = b.signals(w)?;
        let h = mask.len() / ACTION_DIM;
        let mask_t = Tensor::from_vec(mask.clone(), (1, h, ACTION_DIM), dev)?;
        let text = Tensor::from_vec(
            self.text_embedding(&w.language),
            (1, 3, self.record.config.text.dim),
            dev,
        )?;
        let proprio = Tensor::from_vec(prop, (1, 2 * ACTION_DIM), dev)?;
        let first: Vec<f32> = (0..nv).map(|k| if k < nf { 1.0 } else { 0.0 }).collect();
        let first = Tensor::from_vec(first, (1, nv, 1), dev)?;
        let rest = (1.0 - &first)?;
        let mut rng = Rng::derive(seed, "predict");
        let mut z = Tensor::from_vec(rng.normals(nv * dt), (1, nv, dt), dev)?;
        z = (z.broadcast_mul(&rest)? + clean.broadcast_mul(&first)?)?;
        let mut a =
            (Tensor::from_vec(rng.normals(h * ACTION_DIM), (1, h, ACTION_DIM), dev)? * &mask_t)?;
        let sched = inference_schedule(self.record.config.objective.rho, self.steps.max(1));
        for i in 0..sched.len() - 1 {
            let t = sched[i] as f32;
            let step = sched[i + 1] - sched[i];
            let out = self.model.forward(&ModelInput {
                video: z.clone(),
                action: a.clone(),
                action_mask: mask_t.clone(),
                text: text.clone(),
                proprio: proprio.clone(),
                t_video: vec![t],
                t_action: vec![t],
            })?;
            z = (&z + (out.video * step)?)?;
            // Re-pin the observed first latent frame.
            z = (z.broadcast_mul(&rest)? + clean.broadcast_mul(&first)?)?;
            a = ((&a + (out.action * step)?)? * &mask_t)?;
        }
        Ok(a.squeeze(0)?.to_vec2::<f32>()?)
    }

    fn text_embedding(&self, s: &str) -> Vec<f32> {
        use crate::encoder::TextEncoder;
        self.text.encode(s).to_vec()
    }

    /// The prediction's error against `w`'s recorded chunk, and the mean-action baseline's.
    pub fn chunk_error(&self, w: &Window, pred: &Prediction) -> Result<ChunkError> {
        let b = self.batcher();
        let (a, m, _, _) = b.signals(w)?;
        let p = &w.provenance;
        let (an, _) = self.norm.get(&p.source, &p.sub_dataset)?;
        let clip = self.norm.clip();
        let trained = self
            .record
            .train_action_means
            .get(&p.source, &p.sub_dataset);
        let (mut em, mut eb, mut ei, mut n) = (0f64, 0f64, 0f64, 0usize);
        for (k, row) in pred.normalized.iter().enumerate() {
            for s in 0..ACTION_DIM {
                let i = k * ACTION_DIM + s;
                if m[i] == 0.0 {
                    continue;
                }
                let truth = f64::from(a[i]);
                let index_mean = an.normalize(s, an.mean[s], clip);
                let mean = trained
                    .and_then(|t| t.mean(s))
                    .map_or(index_mean, |x| an.normalize(s, x, clip));
                em += (f64::from(row[s]) - truth).powi(2);
                eb += (mean - truth).powi(2);
                ei += (index_mean - truth).powi(2);
                n += 1;
            }
        }
        let d = n.max(1) as f64;
        Ok(ChunkError {
            model_mse: em / d,
            baseline_mse: eb / d,
            index_mean_mse: ei / d,
            n_values: n,
        })
    }

    /// The windows of the episodes the training held out (`data.holdout_fraction`) that come
    /// from robot sources, in shard order.
    pub fn held_out_windows(&self, set: &ShardSet) -> Vec<WindowRef> {
        let specs = set.shard_specs();
        let held = held_out(set.segments(), self.record.config.data.holdout_fraction);
        let mut cands: Vec<WindowRef> = Vec::new();
        for s in set.segments() {
            if held.contains(&s.episode_id) && s.source_type != "human" {
                for j in 0..s.n_windows {
                    cands.push(WindowRef {
                        shard: s.shard,
                        local: s.first_window + j,
                        source: specs[s.shard as usize].source,
                    });
                }
            }
        }
        cands
    }

    /// Evaluates (with [`steps`](Predictor::steps) Euler steps) on up to `max_windows` windows of held-out episodes (spread evenly over them)
    /// that carry actions.
    pub fn evaluate(
        &self,
        set: &ShardSet,
        max_windows: usize,
        seed: u64,
        samples: usize,
    ) -> Result<EvalReport> {
        let frac = self.record.config.data.holdout_fraction;
        let cands = self.held_out_windows(set);
        if cands.is_empty() {
            return Err(TrainError::new(
                set.root().display().to_string(),
                format!(
                    "no held-out robot window to evaluate on (data.holdout_fraction {frac}); \
                     train with a larger holdout"
                ),
            ));
        }
        let k = max_windows.clamp(1, cands.len());
        let mut episodes = std::collections::BTreeSet::new();
        let (mut em, mut eb, mut ei, mut n, mut nw, mut better) =
            (0f64, 0f64, 0f64, 0usize, 0usize, 0usize);
        for i in 0..k {
            let wr = cands[i * cands.len() / k];
            let w = set.read_window(wr).map_err(|e| {
                TrainError::shards(
                    set.root().display().to_string(),
                    "cannot read a held-out window",
                    e,
                )
            })?;
            let pred = self.predict(&w, seed.wrapping_add(1000 * i as u64), samples)?;
            let e = self.chunk_error(&w, &pred)?;
            if e.n_values == 0 {
                continue;
            }
            let pv = &w.provenance;
            episodes.insert(format!(
                "{}/{}/{}",
                pv.source, pv.sub_dataset, pv.episode_id
            ));
            em += e.model_mse * e.n_values as f64;
            eb += e.baseline_mse * e.n_values as f64;
            ei += e.index_mean_mse * e.n_values as f64;
            n += e.n_values;
            nw += 1;
            if e.model_mse < e.baseline_mse {
                better += 1;
            }
        }
        let d = n.max(1) as f64;
        Ok(EvalReport {
            n_windows: nw,
            n_episodes: episodes.len(),
            episodes: episodes.into_iter().collect(),
            n_values: n,
            model_mse: em / d,
            baseline_mse: eb / d,
            index_mean_mse: ei / d,
            baseline: if self.record.train_action_means.0.is_empty() {
                "index statistics".into()
            } else {
                "training windows".into()
            },
            n_model_better: better,
            samples: samples.max(1),
            steps: self.steps.max(1),
            model_beats_baseline: n > 0 && em < eb,
        })
    }
}

/// The flat window index (shards in order, windows in shard order) of `r`: the inverse of
/// [`window_ref`].
pub fn flat_index(set: &ShardSet, r: &WindowRef) -> u64 {
    let before: u64 = set.shard_specs()[..r.shard as usize]
        .iter()
        .map(|s| s.n_windows)
        .sum();
    before + r.local
}

/// The `k`-th window of a shard set in its flat numbering (shards in order, windows in shard
/// order).
pub fn window_ref(set: &ShardSet, k: u64) -> Result<WindowRef> {
    let mut left = k;
    for (s, e) in set.shard_specs().iter().enumerate() {
        if left < e.n_windows {
            return Ok(WindowRef {
                shard: s as u32,
                local: left,
                source: e.source,
            });
        }
        left -= e.n_windows;
    }
    Err(TrainError::new(
        set.root().display().to_string(),
        format!(
            "--window {k}: the set has {} windows",
            set.index().n_windows
        ),
    ))
}
