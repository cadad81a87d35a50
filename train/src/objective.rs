//! Joint flow matching (SPEC §7): t = 0 noise, t = 1 data, `x_t = t·x + (1 − t)·ε`, target
//! velocity `x − ε`;
//! `L = λ_v·E[w(t_v)‖v̂_z − (z − ε_v)‖²] + λ_a·E[w(t_a)‖m ⊙ (v̂_a − (a − ε_a))‖²]`, with t_v and
//! t_a drawn independently as `t = 1 − f_ρ(u)`, the bell-shaped weight
//! `w(t) = exp(−(t − c)²/(2σ²))`, the clean first latent frame excluded from the video term and
//! the action term averaged over valid (mask = 1) values only.

use candle_core::{Device, Tensor};

use crate::config::ObjectiveConfig;
use crate::error::Result;
use crate::model::{ModelInput, WamModel};
use crate::rng::Rng;

/// f_ρ(s) = ρs / (1 + (ρ − 1)s).
pub(crate) fn warp(rho: f64, s: f64) -> f64 {
    rho * s / (1.0 + (rho - 1.0) * s)
}

/// A training timestep: `1 − f_ρ(u)`.
pub(crate) fn sample_t(rho: f64, u: f64) -> f64 {
    1.0 - warp(rho, u)
}

/// The bell-shaped loss weight.
pub fn weight(c: &ObjectiveConfig, t: f64) -> f64 {
    let z = (t - c.weight_center) / c.weight_sigma;
    (-0.5 * z * z).exp()
}

/// The inference schedule: `t_i = 1 − f_ρ(1 − i/N)`, i = 0..=N (from 0 to 1).
pub(crate) fn inference_schedule(rho: f64, n: usize) -> Vec<f64> {
    (0..=n)
        .map(|i| 1.0 - warp(rho, 1.0 - i as f64 / n as f64))
        .collect()
}

/// A batch in model space.
#[derive(Debug)]
pub struct Batch {
    /// Clean video tokens `[B, Nv, token_dim]`.
    pub video: Tensor,
    /// Normalised actions `[B, H, 80]` (masked slots 0).
    pub action: Tensor,
    /// Action validity `[B, H, 80]`.
    pub action_mask: Tensor,
    /// Language `[B, text_tokens, text_dim]`.
    pub text: Tensor,
    /// Proprioception `[B, 160]`.
    pub proprio: Tensor,
    /// Valid action values in the batch.
    pub n_action_valid: usize,
}

/// One step's losses (the total is what is differentiated).
#[derive(Debug)]
pub struct Losses {
    /// λ_v·L_v + λ_a·L_a.
    pub total: Tensor,
    /// L_v.
    pub video: f32,
    /// L_a.
    pub action: f32,
}

/// Draws the noise and timesteps from `rng` (in a fixed order: u_v, u_a per sample, then ε_v,
/// then ε_a) and computes the losses.
pub fn losses(
    model: &WamModel,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    rng: &mut Rng,
    dev: &Device,
) -> Result<Losses> {
    let (b, nv, dt) = batch.video.dims3()?;
    let (_, h, ad) = batch.action.dims3()?;
    let nf = model.shape().grid.per_frame();
    let mut t_video = Vec::with_capacity(b);
    let mut t_action = Vec::with_capacity(b);
    for _ in 0..b {
        t_video.push(sample_t(cfg.rho, rng.uniform()) as f32);
        t_action.push(sample_t(cfg.rho, rng.uniform()) as f32);
    }
    let eps_v = Tensor::from_vec(rng.normals(b * nv * dt), (b, nv, dt), dev)?;
    let eps_a = Tensor::from_vec(rng.normals(b * h * ad), (b, h, ad), dev)?;
    // Per-token t (first frame pinned to 1) and the video loss weights.
    let mut tcol = Vec::with_capacity(b * nv);
    let mut wv = Vec::with_capacity(b * nv);
    let denom = (b * (nv - nf) * dt).max(1) as f64;
    for &t in &t_video {
        let w = weight(cfg, f64::from(t)) / denom;
        for k in 0..nv {
            let first = k < nf;
            tcol.push(if first { 1.0 } else { t });
            wv.push(if first { 0.0 } else { w as f32 });
        }
    }
    let tcol = Tensor::from_vec(tcol, (b, nv, 1), dev)?;
    let wv = Tensor::from_vec(wv, (b, nv, 1), dev)?;
    let noisy_v = (batch.video.broadcast_mul(&tcol)? + eps_v.broadcast_mul(&(1.0 - &tcol)?)?)?;
    let ta = Tensor::from_vec(t_action.clone(), (b, 1, 1), dev)?;
    let noisy_a = ((batch.action.broadcast_mul(&ta)? + eps_a.broadcast_mul(&(1.0 - &ta)?)?)?
        * &batch.action_mask)?;
    let out = model.forward(&ModelInput {
        video: noisy_v,
        action: noisy_a,
        action_mask: batch.action_mask.clone(),
        text: batch.text.clone(),
        proprio: batch.proprio.clone(),
        t_video,
        t_action: t_action.clone(),
    })?;
    let target_v = (&batch.video - &eps_v)?;
    let lv = (&out.video - &target_v)?
        .sqr()?
        .broadcast_mul(&wv)?
        .sum_all()?;
    let wa: Vec<f32> = t_action
        .iter()
        .map(|&t| (weight(cfg, f64::from(t)) / batch.n_action_valid.max(1) as f64) as f32)
        .collect();
    let wa = Tensor::from_vec(wa, (b, 1, 1), dev)?;
    let target_a = (&batch.action - &eps_a)?;
    let la = ((&out.action - &target_a)?.sqr()? * &batch.action_mask)?
        .broadcast_mul(&wa)?
        .sum_all()?;
    let total = ((&lv * cfg.lambda_video)? + (&la * cfg.lambda_action)?)?;
    Ok(Losses {
        video: lv.to_scalar::<f32>()?,
        action: la.to_scalar::<f32>()?,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warp_schedule_and_weight() {
        assert_eq!(warp(5.0, 0.0), 0.0);
        assert!((warp(5.0, 1.0) - 1.0).abs() < 1e-12);
        assert!((warp(5.0, 0.5) - 2.5 / 3.0).abs() < 1e-12);
        let s = inference_schedule(5.0, 10);
        assert_eq!(s.len(), 11);
        assert!(s[0].abs() < 1e-12 && (s[10] - 1.0).abs() < 1e-12);
        assert!(s.windows(2).all(|w| w[1] > w[0]));
        // Warped towards noise: the first step is the shortest.
        assert!(s[1] - s[0] < s[10] - s[9]);
        let c = ObjectiveConfig::default();
        assert!((weight(&c, 0.5) - 1.0).abs() < 1e-12);
        assert!(weight(&c, 0.0) < 0.3 && weight(&c, 1.0) < 0.3);
        assert!((weight(&c, 0.2) - weight(&c, 0.8)).abs() < 1e-12);
    }
}
