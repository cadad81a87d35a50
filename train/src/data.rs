//! From decoded shard windows to model batches: per-dataset normalisation of actions and state
//! (SPEC §3: q01 → −1, q99 → +1 per slot, from the shard index's statistics; values clipped to
//! ±`norm.clip`), the frozen encoders, the world stream's patch tokens, and the held-out split.

use std::collections::BTreeMap;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use wamdata_manifests::action_space::ACTION_DIM;
use wamdata_shards::Window;
use wamdata_shards::index::DatasetStats;

use crate::config::{NormConfig, TrainConfig};
use crate::encoder::{TextEncoder, VisualEncoder};
use crate::error::{Result, TrainError};
use crate::model::Grid;
use crate::objective::Batch;

/// Centre and scale per slot of one dataset (action or state).
#[derive(Debug, Clone, PartialEq)]
pub struct SlotNorm {
    /// Per slot (0 where the dataset has no statistics).
    pub center: [f64; ACTION_DIM],
    /// Per slot (1 where the dataset has no statistics).
    pub scale: [f64; ACTION_DIM],
    /// Per slot: the dataset's mean (the mean-action baseline).
    pub mean: [f64; ACTION_DIM],
    /// Slots with statistics.
    pub has: [bool; ACTION_DIM],
}

impl SlotNorm {
    fn new(stats: &[wamdata_manifests::stats::SlotStats], cfg: &NormConfig) -> SlotNorm {
        let mut n = SlotNorm {
            center: [0.0; ACTION_DIM],
            scale: [1.0; ACTION_DIM],
            mean: [0.0; ACTION_DIM],
            has: [false; ACTION_DIM],
        };
        for s in stats {
            if s.slot < ACTION_DIM && s.count > 0 {
                n.center[s.slot] = 0.5 * (s.q01 + s.q99);
                n.scale[s.slot] = (0.5 * (s.q99 - s.q01)).max(cfg.min_scale);
                n.mean[s.slot] = s.mean;
                n.has[s.slot] = true;
            }
        }
        n
    }

    /// Normalises one value of `slot`, clipped.
    pub fn normalize(&self, slot: usize, x: f64, clip: f64) -> f64 {
        ((x - self.center[slot]) / self.scale[slot]).clamp(-clip, clip)
    }

    /// The inverse.
    pub fn denormalize(&self, slot: usize, u: f64) -> f64 {
        u * self.scale[slot] + self.center[slot]
    }
}

/// The normalisers of every dataset of a shard set.
#[derive(Debug, Clone)]
pub struct Normalization {
    by_dataset: BTreeMap<(String, String), (SlotNorm, SlotNorm)>,
    clip: f64,
}

impl Normalization {
    /// From the shard index's statistics.
    pub fn new(stats: &[DatasetStats], cfg: &NormConfig) -> Normalization {
        Normalization {
            by_dataset: stats
                .iter()
                .map(|d| {
                    (
                        (d.source.clone(), d.sub_dataset.clone()),
                        (SlotNorm::new(&d.action, cfg), SlotNorm::new(&d.state, cfg)),
                    )
                })
                .collect(),
            clip: cfg.clip,
        }
    }

    /// The clip bound.
    pub fn clip(&self) -> f64 {
        self.clip
    }

    /// `(action, state)` normalisers of a dataset.
    pub fn get(&self, source: &str, sub_dataset: &str) -> Result<&(SlotNorm, SlotNorm)> {
        self.by_dataset
            .get(&(source.to_string(), sub_dataset.to_string()))
            .ok_or_else(|| {
                TrainError::new(
                    "index.json stats",
                    format!("no normalisation statistics for {source}/{sub_dataset}"),
                )
            })
    }
}

/// The mean action of one dataset's training chunks, per slot, in slot units: the
/// mean-action baseline of the held-out evaluation (the model is compared with what could be
/// learnt from the same training windows, not with statistics that include the held-out
/// episodes). Accumulated over every valid value of every training window's chunk, in the
/// order the windows are trained on, and checkpointed (resume continues the sums exactly).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChunkMean {
    /// Source.
    pub source: String,
    /// Sub-dataset.
    pub sub_dataset: String,
    /// Training windows accumulated.
    pub n_windows: u64,
    /// Per slot (80): the sum of the valid values.
    pub sum: Vec<f64>,
    /// Per slot (80): the number of valid values.
    pub count: Vec<u64>,
}

impl ChunkMean {
    /// The mean of `slot`, if it had a valid value.
    pub fn mean(&self, slot: usize) -> Option<f64> {
        match (self.sum.get(slot), self.count.get(slot)) {
            (Some(&s), Some(&c)) if c > 0 => Some(s / c as f64),
            _ => None,
        }
    }
}

/// [`ChunkMean`] of every dataset trained on, sorted by (source, sub-dataset).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ChunkMeans(pub Vec<ChunkMean>);

impl ChunkMeans {
    /// Adds one training window's chunk.
    pub fn add(&mut self, w: &Window) {
        let p = &w.provenance;
        let i = match self.0.binary_search_by(|m| {
            (m.source.as_str(), m.sub_dataset.as_str())
                .cmp(&(p.source.as_str(), p.sub_dataset.as_str()))
        }) {
            Ok(i) => i,
            Err(i) => {
                self.0.insert(
                    i,
                    ChunkMean {
                        source: p.source.clone(),
                        sub_dataset: p.sub_dataset.clone(),
                        n_windows: 0,
                        sum: vec![0.0; ACTION_DIM],
                        count: vec![0; ACTION_DIM],
                    },
                );
                i
            }
        };
        let m = &mut self.0[i];
        m.n_windows += 1;
        for (k, (&x, &v)) in w.actions.iter().zip(&w.action_mask).enumerate() {
            let slot = k % ACTION_DIM;
            if v != 0 && x.is_finite() && slot < m.sum.len() && slot < m.count.len() {
                m.sum[slot] += f64::from(x);
                m.count[slot] += 1;
            }
        }
    }

    /// The dataset's means, if it was trained on.
    pub fn get(&self, source: &str, sub_dataset: &str) -> Option<&ChunkMean> {
        self.0
            .binary_search_by(|m| {
                (m.source.as_str(), m.sub_dataset.as_str()).cmp(&(source, sub_dataset))
            })
            .ok()
            .map(|i| &self.0[i])
    }
}

/// An episode's holdout key: BLAKE3 of its id as a fraction of 2⁶⁴.
fn holdout_key(episode_id: &str) -> f64 {
    let h = blake3::hash(format!("holdout\0{episode_id}").as_bytes());
    let b = h.as_bytes();
    let x = u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
    x as f64 / 18_446_744_073_709_551_616.0
}

/// The held-out episodes of a shard set: those whose key (BLAKE3 of the id, as a fraction of
/// 2⁶⁴) is below `fraction`, except that every dataset (source, sub-dataset) keeps at least
/// one episode in training (its largest-key episode stays in), so held-out windows come
/// from datasets the model has seen. A pure function of the segment table.
pub fn held_out(
    segments: &[wamdata_shards::index::SegmentRecord],
    fraction: f64,
) -> std::collections::BTreeSet<String> {
    let mut by_dataset: BTreeMap<(&str, &str), Vec<(f64, &str)>> = BTreeMap::new();
    for s in segments {
        let v = by_dataset
            .entry((s.source.as_str(), s.sub_dataset.as_str()))
            .or_default();
        if !v.iter().any(|(_, e)| *e == s.episode_id) {
            v.push((holdout_key(&s.episode_id), s.episode_id.as_str()));
        }
    }
    let mut out = std::collections::BTreeSet::new();
    if fraction <= 0.0 {
        return out;
    }
    for mut eps in by_dataset.into_values() {
        eps.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)));
        let n_held = eps.iter().filter(|(k, _)| *k < fraction).count();
        let n_held = n_held.min(eps.len() - 1);
        // The smallest keys are the held-out ones, but the largest-key episode stays in.
        for (_, e) in eps.iter().take(n_held) {
            out.insert((*e).to_string());
        }
    }
    out
}

/// One window's model-side signals: normalised actions `H × 80` (masked 0), their mask,
/// proprioception (normalised state then its mask, 160) and the count of valid action values.
pub type Signals = (Vec<f32>, Vec<f32>, Vec<f32>, usize);

/// Turns windows into batches.
pub struct Batcher<'a> {
    /// The visual encoder.
    pub visual: &'a dyn VisualEncoder,
    /// The text encoder.
    pub text: &'a dyn TextEncoder,
    /// Normalisation.
    pub norm: &'a Normalization,
    /// The world stream's grid.
    pub grid: Grid,
    /// The model's patch (time is 1).
    pub patch: usize,
    /// The device.
    pub device: &'a Device,
}

impl Batcher<'_> {
    /// The world stream's grid for windows of `t` frames of `height × width`.
    pub(crate) fn grid_for(
        visual: &dyn VisualEncoder,
        cfg: &TrainConfig,
        t: usize,
        height: usize,
        width: usize,
    ) -> Result<Grid> {
        let [tl, hl, wl, c] = visual.latent_shape(t, height, width)?;
        let p = cfg.model.patch[1];
        let q = cfg.model.patch[2];
        if p != q {
            return Err(TrainError::new(
                "model.patch",
                format!(
                    "{:?}: height and width patches must be equal",
                    cfg.model.patch
                ),
            ));
        }
        if hl % p != 0 || wl % p != 0 {
            return Err(TrainError::new(
                "model.patch",
                format!("the latent grid {wl}x{hl} is not a multiple of {p}"),
            ));
        }
        Ok(Grid {
            frames: tl,
            rows: hl / p,
            cols: wl / p,
            token_dim: p * p * c,
        })
    }

    /// The clean video tokens `[Nv, token_dim]` of one window.
    pub(crate) fn video_tokens(&self, w: &Window) -> Result<Tensor> {
        let z = self
            .visual
            .encode(&w.frames, w.n_frames, w.height, w.width)?;
        let (tl, hl, wl, c) = z.dims4()?;
        let p = self.patch;
        Ok(z.reshape((tl, hl / p, p, wl / p, p, c))?
            .permute((0, 1, 3, 2, 4, 5))?
            .contiguous()?
            .reshape((tl * (hl / p) * (wl / p), p * p * c))?)
    }

    /// Normalised actions (masked 0), masks, proprioception and valid count of one window.
    pub fn signals(&self, w: &Window) -> Result<Signals> {
        let p = &w.provenance;
        let (an, sn) = self.norm.get(&p.source, &p.sub_dataset)?;
        let clip = self.norm.clip();
        let mut a = vec![0f32; w.actions.len()];
        let mut m = vec![0f32; w.actions.len()];
        let mut valid = 0;
        for (i, (&x, &k)) in w.actions.iter().zip(&w.action_mask).enumerate() {
            let slot = i % ACTION_DIM;
            if k != 0 && an.has[slot] {
                a[i] = an.normalize(slot, f64::from(x), clip) as f32;
                m[i] = 1.0;
                valid += 1;
            }
        }
        let mut prop = vec![0f32; 2 * ACTION_DIM];
        for s in 0..ACTION_DIM {
            if w.state_mask[s] != 0 && sn.has[s] {
                prop[s] = sn.normalize(s, f64::from(w.state[s]), clip) as f32;
                prop[ACTION_DIM + s] = 1.0;
            }
        }
        Ok((a, m, prop, valid))
    }

    /// A batch of windows.
    pub fn batch(&self, windows: &[&Window]) -> Result<Batch> {
        let dev = self.device;
        let b = windows.len();
        let mut video = Vec::with_capacity(b);
        let (mut a, mut m, mut prop, mut text) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut n_valid = 0;
        let mut h = 0;
        for w in windows {
            video.push(self.video_tokens(w)?);
            let (aw, mw, pw, v) = self.signals(w)?;
            h = aw.len() / ACTION_DIM;
            a.extend(aw);
            m.extend(mw);
            prop.extend(pw);
            n_valid += v;
            text.extend_from_slice(&self.text.encode(&w.language));
        }
        let nt = self.text.n_tokens();
        let td = self.text.spec().dim;
        Ok(Batch {
            video: Tensor::stack(&video, 0)?,
            action: Tensor::from_vec(a, (b, h, ACTION_DIM), dev)?,
            action_mask: Tensor::from_vec(m, (b, h, ACTION_DIM), dev)?,
            text: Tensor::from_vec(text, (b, nt, td), dev)?,
            proprio: Tensor::from_vec(prop, (b, 2 * ACTION_DIM), dev)?,
            n_action_valid: n_valid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(source: &str, sub: &str, episode: &str) -> wamdata_shards::index::SegmentRecord {
        wamdata_shards::index::SegmentRecord {
            shard: 0,
            segment_in_shard: 0,
            first_window: 0,
            n_windows: 1,
            n_frames: 33,
            episode_id: episode.into(),
            source: source.into(),
            source_type: "robot".into(),
            sub_dataset: sub.into(),
            embodiment: "arm".into(),
            language: String::new(),
            target_fps: 30.0,
            start: 0,
            end: 33,
            layout: "default".into(),
            block_offset: 0,
            block_bytes: 0,
            signals_offset: 0,
        }
    }

    #[test]
    fn holdout_is_a_stable_fraction_and_keeps_every_dataset_in_training() {
        let n = (0..4000)
            .filter(|i| holdout_key(&format!("ep{i}")) < 0.1)
            .count();
        assert!((300..500).contains(&n), "{n}");

        // a large dataset (two segments per episode), a one-episode dataset and a dataset whose
        // every episode is below the fraction
        let mut segs = Vec::new();
        for i in 0..400 {
            let e = format!("big-{i}");
            segs.push(segment("a", "big", &e));
            segs.push(segment("a", "big", &e));
        }
        segs.push(segment("a", "lone", "lone-0"));
        let low: Vec<String> = (0..4000)
            .map(|i| format!("low-{i}"))
            .filter(|e| holdout_key(e) < 0.1)
            .take(3)
            .collect();
        for e in &low {
            segs.push(segment("b", "low", e));
        }
        let held = held_out(&segs, 0.1);
        let big: Vec<_> = held.iter().filter(|e| e.starts_with("big-")).collect();
        let want = (0..400)
            .filter(|i| holdout_key(&format!("big-{i}")) < 0.1)
            .count();
        assert_eq!(big.len(), want, "exactly the episodes below the fraction");
        assert!((20..70).contains(&want), "{want}");
        assert!(
            !held.contains("lone-0"),
            "a one-episode dataset stays in training"
        );
        let low_held = low.iter().filter(|e| held.contains(*e)).count();
        assert_eq!(low_held, low.len() - 1, "the largest-key episode stays in");
        let kept = low
            .iter()
            .max_by(|a, b| holdout_key(a).total_cmp(&holdout_key(b)))
            .unwrap();
        assert!(!held.contains(kept), "{kept}");
        // a pure function of the table: the same set whatever the segment order
        segs.reverse();
        assert_eq!(held_out(&segs, 0.1), held);
        assert!(held_out(&segs, 0.0).is_empty());
    }
}
