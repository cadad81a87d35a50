//! The dual-stream world–action model (SPEC §7).
//!
//! - **World stream**: the latent video `[T', H', W', C]` cut into `(1, p, p)` patches, one token
//!   each (`T'·(H'/p)·(W'/p)` tokens, frame-major), 3D RoPE over (frame, row, column).
//! - **Action stream**: one token per action step (the noisy normalised 80-D action and its
//!   validity mask), 1D RoPE over the step.
//! - **Every block**: joint self-attention over both streams under the visibility mask
//!   ([`visibility`]), per-stream cross-attention to the context (the language tokens and one
//!   proprioception token: normalised state and its mask), a per-stream MLP; every sub-layer
//!   modulated by the stream's AdaLN (shift, scale, gate) from its timestep, the first latent
//!   frame's tokens with t = 1. Separate weights per stream (MM-DiT style), shared attention.
//! - **Heads**: linear velocity heads per stream, after a final AdaLN.
//! - **State path** (`model.state_to_actions`, on by default): a projection of the
//!   proprioception added to every action token's input, besides the context token.
//!
//! AdaLN modulations and heads start at zero (adaLN-Zero), so a fresh model is the identity
//! with zero velocity. Weights are created from `model.init_seed` by name, independent of
//! creation order and of any global RNG.

use std::collections::BTreeMap;

use candle_core::{D, DType, Device, Tensor, Var};

use crate::config::{MaskMode, ModelConfig};
use crate::error::{Result, TrainError};
use crate::rng::Rng;

/// The model's trainable tensors by name (sorted: the order of checkpoints and of the optimiser).
#[derive(Debug, Default)]
pub struct Params {
    vars: BTreeMap<String, Var>,
    seed: u64,
}

impl Params {
    fn new(seed: u64) -> Params {
        Params {
            vars: BTreeMap::new(),
            seed,
        }
    }

    fn var(&mut self, name: &str, shape: &[usize], init: Init, dev: &Device) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = match init {
            Init::Zeros => vec![0.0; n],
            Init::Uniform(b) => {
                let mut r = Rng::derive(self.seed, name);
                (0..n)
                    .map(|_| ((r.uniform() * 2.0 - 1.0) * b) as f32)
                    .collect()
            }
        };
        let v = Var::from_tensor(&Tensor::from_vec(data, shape, dev)?)?;
        let t = v.as_tensor().clone();
        if self.vars.insert(name.to_string(), v).is_some() {
            return Err(TrainError::new(
                "model",
                format!("parameter {name} defined twice"),
            ));
        }
        Ok(t)
    }

    fn linear(
        &mut self,
        name: &str,
        i: usize,
        o: usize,
        zero: bool,
        dev: &Device,
    ) -> Result<Linear> {
        let init = if zero {
            Init::Zeros
        } else {
            Init::Uniform(1.0 / (i as f64).sqrt())
        };
        Ok(Linear {
            w: self.var(&format!("{name}.weight"), &[o, i], init, dev)?,
            b: self.var(&format!("{name}.bias"), &[o], Init::Zeros, dev)?,
        })
    }

    /// The variables, sorted by name.
    pub fn vars(&self) -> &BTreeMap<String, Var> {
        &self.vars
    }

    /// Trainable values.
    pub fn n_values(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }

    /// The weights as named tensors (for safetensors).
    pub fn tensors(&self) -> BTreeMap<String, Tensor> {
        self.vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect()
    }

    /// Overwrites every weight from `tensors`, which must hold exactly these names and shapes.
    pub fn load(
        &self,
        tensors: &std::collections::HashMap<String, Tensor>,
        file: &str,
    ) -> Result<()> {
        if tensors.len() != self.vars.len() {
            return Err(TrainError::new(
                file,
                format!(
                    "holds {} tensors, the model has {} (a different architecture?)",
                    tensors.len(),
                    self.vars.len()
                ),
            ));
        }
        for (k, v) in &self.vars {
            let t = tensors
                .get(k)
                .ok_or_else(|| TrainError::new(file, format!("tensor {k} is missing")))?;
            if t.dims() != v.dims() {
                return Err(TrainError::new(
                    file,
                    format!(
                        "tensor {k} is {:?}, the model expects {:?}",
                        t.dims(),
                        v.dims()
                    ),
                ));
            }
            v.set(&t.to_dtype(DType::F32)?.to_device(v.device())?)?;
        }
        Ok(())
    }
}

#[derive(Clone, Copy)]
enum Init {
    Zeros,
    Uniform(f64),
}

#[derive(Debug, Clone)]
struct Linear {
    w: Tensor,
    b: Tensor,
}

impl Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.broadcast_matmul(&self.w.t()?)?.broadcast_add(&self.b)?)
    }
}

fn layer_norm(x: &Tensor) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    Ok(xc.broadcast_div(&(var + 1e-6)?.sqrt()?)?)
}

/// `x·(1 + scale) + shift`, with `shift`/`scale` broadcast over tokens.
fn modulate(x: &Tensor, shift: &Tensor, scale: &Tensor) -> Result<Tensor> {
    Ok(x.broadcast_mul(&(scale + 1.0)?)?.broadcast_add(shift)?)
}

/// One stream's weights inside a block.
#[derive(Debug)]
struct StreamBlock {
    ada: Linear,
    qkv: Linear,
    proj: Linear,
    cq: Linear,
    ckv: Linear,
    cproj: Linear,
    fc1: Linear,
    fc2: Linear,
}

impl StreamBlock {
    fn new(p: &mut Params, name: &str, c: &ModelConfig, dev: &Device) -> Result<StreamBlock> {
        let d = c.d_model;
        let h = d * c.mlp_ratio;
        Ok(StreamBlock {
            ada: p.linear(&format!("{name}.ada"), d, 9 * d, true, dev)?,
            qkv: p.linear(&format!("{name}.qkv"), d, 3 * d, false, dev)?,
            proj: p.linear(&format!("{name}.proj"), d, d, false, dev)?,
            cq: p.linear(&format!("{name}.cross_q"), d, d, false, dev)?,
            ckv: p.linear(&format!("{name}.cross_kv"), d, 2 * d, false, dev)?,
            cproj: p.linear(&format!("{name}.cross_proj"), d, d, false, dev)?,
            fc1: p.linear(&format!("{name}.fc1"), d, h, false, dev)?,
            fc2: p.linear(&format!("{name}.fc2"), h, d, false, dev)?,
        })
    }
}

/// Per-token timestep conditioning of one stream: `temb` is `[B, K, d]` for the `K` distinct
/// timesteps, `select` `[K, N, 1]` picks each token's one (`None`: K = 1, broadcast).
struct Cond<'a> {
    temb: &'a Tensor,
    select: Option<&'a Tensor>,
}

impl Cond<'_> {
    /// `lin(silu(temb))` expanded to `[B, N or 1, out]`.
    fn modulation(&self, lin: &Linear) -> Result<Tensor> {
        let m = lin.forward(&self.temb.silu()?)?; // [B, K, out]
        match self.select {
            None => Ok(m),
            Some(sel) => {
                let k = sel.dim(0)?;
                let mut acc: Option<Tensor> = None;
                for i in 0..k {
                    let term = m
                        .narrow(1, i, 1)?
                        .broadcast_mul(&sel.get(i)?.unsqueeze(0)?)?;
                    acc = Some(match acc {
                        None => term,
                        Some(a) => (a + term)?,
                    });
                }
                acc.ok_or_else(|| TrainError::new("model", "empty timestep selection"))
            }
        }
    }
}

/// Timestep embedder: sinusoidal features of `1000·t` → MLP.
#[derive(Debug)]
struct TimeEmbed {
    l1: Linear,
    l2: Linear,
    freq: usize,
}

impl TimeEmbed {
    fn new(p: &mut Params, name: &str, d: usize, dev: &Device) -> Result<TimeEmbed> {
        let freq = 64;
        Ok(TimeEmbed {
            l1: p.linear(&format!("{name}.l1"), freq, d, false, dev)?,
            l2: p.linear(&format!("{name}.l2"), d, d, false, dev)?,
            freq,
        })
    }

    /// `t`: `[B, K]` host values → `[B, K, d]`.
    fn forward(&self, t: &[f32], b: usize, k: usize, dev: &Device) -> Result<Tensor> {
        let half = self.freq / 2;
        let mut f = Vec::with_capacity(t.len() * self.freq);
        for &x in t {
            let x = f64::from(x) * 1000.0;
            for i in 0..half {
                let w = (-(10000f64.ln()) * i as f64 / half as f64).exp();
                f.push((x * w).cos() as f32);
            }
            for i in 0..half {
                let w = (-(10000f64.ln()) * i as f64 / half as f64).exp();
                f.push((x * w).sin() as f32);
            }
        }
        let f = Tensor::from_vec(f, (b, k, self.freq), dev)?;
        self.l2.forward(&self.l1.forward(&f)?.silu()?)
    }
}

/// Latent-grid geometry of the world stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Latent frames T'.
    pub frames: usize,
    /// Token rows per frame (H'/p).
    pub rows: usize,
    /// Token columns per frame (W'/p).
    pub cols: usize,
    /// Values per token (p·p·C).
    pub token_dim: usize,
}

impl Grid {
    /// Tokens per latent frame.
    pub fn per_frame(&self) -> usize {
        self.rows * self.cols
    }
    /// Video tokens.
    pub(crate) fn n_tokens(&self) -> usize {
        self.frames * self.per_frame()
    }
}

/// What the model needs to know about its inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelShape {
    /// The world stream's grid.
    pub grid: Grid,
    /// Action steps H.
    pub horizon: usize,
    /// Action width (80).
    pub action_dim: usize,
    /// Language context tokens.
    pub text_tokens: usize,
    /// Language embedding width.
    pub text_dim: usize,
}

/// The visibility mask as an additive bias `[N, N]` (rows: queries, video tokens first):
/// 0 where a query may see a key, −1e9 where not.
pub(crate) fn visibility(mode: MaskMode, grid: &Grid, n_action: usize) -> Vec<f32> {
    let nv = grid.n_tokens();
    let nf = grid.per_frame();
    let n = nv + n_action;
    let mut bias = vec![0f32; n * n];
    for q in 0..n {
        for k in 0..n {
            let (qv, kv) = (q < nv, k < nv);
            let allowed = match (qv, kv) {
                // First-frame-causal: the clean first frame sees only itself.
                (true, true) => q >= nf || k < nf,
                (false, false) => true,
                (false, true) => matches!(mode, MaskMode::Mutual | MaskMode::ActionSeesVideo),
                (true, false) => {
                    q >= nf && matches!(mode, MaskMode::Mutual | MaskMode::VideoSeesAction)
                }
            };
            if !allowed {
                bias[q * n + k] = -1e9;
            }
        }
    }
    bias
}

/// RoPE tables `[N, head_dim]` (cos, sin) for the joint sequence: video tokens 3D over
/// (frame, row, column) — pairs split into time, height and width sections —, action tokens 1D
/// over the step. Non-interleaved halves: dimension i pairs with i + head_dim/2.
pub(crate) fn rope_tables(
    grid: &Grid,
    n_action: usize,
    head_dim: usize,
    theta: f64,
) -> (Vec<f32>, Vec<f32>) {
    let half = head_dim / 2;
    let hw = half * 3 / 8;
    let t_pairs = half - 2 * hw;
    let sections = [(0, t_pairs), (t_pairs, hw), (t_pairs + hw, hw)];
    let freq = |j: usize, size: usize| theta.powf(-(j as f64) / size.max(1) as f64);
    let n = grid.n_tokens() + n_action;
    let mut cos = Vec::with_capacity(n * head_dim);
    let mut sin = Vec::with_capacity(n * head_dim);
    let mut angles = vec![0f64; half];
    for tok in 0..n {
        if tok < grid.n_tokens() {
            let f = tok / grid.per_frame();
            let r = (tok % grid.per_frame()) / grid.cols;
            let c = tok % grid.cols;
            for (axis, &(start, size)) in sections.iter().enumerate() {
                let pos = [f, r, c][axis] as f64;
                for j in 0..size {
                    angles[start + j] = pos * freq(j, size);
                }
            }
        } else {
            let pos = (tok - grid.n_tokens()) as f64;
            for (j, a) in angles.iter_mut().enumerate() {
                *a = pos * freq(j, half);
            }
        }
        for _ in 0..2 {
            cos.extend(angles.iter().map(|a| a.cos() as f32));
            sin.extend(angles.iter().map(|a| a.sin() as f32));
        }
    }
    (cos, sin)
}

fn rotate_half(x: &Tensor) -> Result<Tensor> {
    let hd = x.dim(D::Minus1)?;
    let a = x.narrow(D::Minus1, 0, hd / 2)?;
    let b = x.narrow(D::Minus1, hd / 2, hd / 2)?;
    Ok(Tensor::cat(&[&b.neg()?, &a], D::Minus1)?)
}

fn apply_rope(x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<Tensor> {
    Ok((x.broadcast_mul(cos)? + rotate_half(x)?.broadcast_mul(sin)?)?)
}

/// Inputs of one forward pass (host-side shapes in the field docs).
#[derive(Debug)]
pub struct ModelInput {
    /// Noisy video tokens `[B, Nv, token_dim]` (first frame clean).
    pub video: Tensor,
    /// Noisy normalised actions `[B, H, 80]` (masked slots 0).
    pub action: Tensor,
    /// Action validity `[B, H, 80]`.
    pub action_mask: Tensor,
    /// Language embeddings `[B, text_tokens, text_dim]`.
    pub text: Tensor,
    /// Proprioception `[B, 160]`: normalised state (masked 0) then its mask.
    pub proprio: Tensor,
    /// t_v per sample.
    pub t_video: Vec<f32>,
    /// t_a per sample.
    pub t_action: Vec<f32>,
}

/// The velocity predictions.
#[derive(Debug)]
pub struct ModelOutput {
    /// `[B, Nv, token_dim]`.
    pub video: Tensor,
    /// `[B, H, 80]`.
    pub action: Tensor,
}

/// The dual-stream model with its weights.
#[derive(Debug)]
pub struct WamModel {
    config: ModelConfig,
    shape: ModelShape,
    params: Params,
    video_in: Linear,
    action_in: Linear,
    text_in: Linear,
    proprio_in: Linear,
    state_to_actions: Option<Linear>,
    t_video: TimeEmbed,
    t_action: TimeEmbed,
    blocks: Vec<(StreamBlock, StreamBlock)>,
    final_v: (Linear, Linear),
    final_a: (Linear, Linear),
    bias: Tensor,
    cos: Tensor,
    sin: Tensor,
    /// `[2, Nv, 1]`: row 0 selects first-frame tokens, row 1 the others.
    select: Tensor,
    device: Device,
}

impl WamModel {
    /// A freshly initialised model.
    pub fn new(config: &ModelConfig, shape: ModelShape, dev: &Device) -> Result<WamModel> {
        let mut p = Params::new(config.init_seed);
        let d = config.d_model;
        let g = shape.grid;
        let video_in = p.linear("video_in", g.token_dim, d, false, dev)?;
        let action_in = p.linear("action_in", 2 * shape.action_dim, d, false, dev)?;
        let text_in = p.linear("text_in", shape.text_dim, d, false, dev)?;
        let proprio_in = p.linear("proprio_in", 2 * shape.action_dim, d, false, dev)?;
        let state_to_actions = if config.state_to_actions {
            Some(p.linear("state_to_actions", 2 * shape.action_dim, d, false, dev)?)
        } else {
            None
        };
        let t_video = TimeEmbed::new(&mut p, "t_video", d, dev)?;
        let t_action = TimeEmbed::new(&mut p, "t_action", d, dev)?;
        let mut blocks = Vec::new();
        for l in 0..config.n_layers {
            blocks.push((
                StreamBlock::new(&mut p, &format!("blocks.{l}.video"), config, dev)?,
                StreamBlock::new(&mut p, &format!("blocks.{l}.action"), config, dev)?,
            ));
        }
        let final_v = (
            p.linear("final_video.ada", d, 2 * d, true, dev)?,
            p.linear("final_video.head", d, g.token_dim, true, dev)?,
        );
        let final_a = (
            p.linear("final_action.ada", d, 2 * d, true, dev)?,
            p.linear("final_action.head", d, shape.action_dim, true, dev)?,
        );
        let n = g.n_tokens() + shape.horizon;
        let bias = Tensor::from_vec(visibility(config.mask, &g, shape.horizon), (n, n), dev)?;
        let hd = d / config.n_heads;
        let (cos, sin) = rope_tables(&g, shape.horizon, hd, config.rope_theta);
        let nf = g.per_frame();
        let sel: Vec<f32> = (0..2 * g.n_tokens())
            .map(|i| {
                let first = i % g.n_tokens() < nf;
                if (i < g.n_tokens()) == first {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        Ok(WamModel {
            config: config.clone(),
            shape,
            params: p,
            video_in,
            action_in,
            text_in,
            proprio_in,
            state_to_actions,
            t_video,
            t_action,
            blocks,
            final_v,
            final_a,
            bias,
            cos: Tensor::from_vec(cos, (n, hd), dev)?,
            sin: Tensor::from_vec(sin, (n, hd), dev)?,
            select: Tensor::from_vec(sel, (2, g.n_tokens(), 1), dev)?,
            device: dev.clone(),
        })
    }

    /// The weights.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The input geometry.
    pub fn shape(&self) -> &ModelShape {
        &self.shape
    }

    fn split_heads(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, d) = x.dims3()?;
        let h = self.config.n_heads;
        Ok(x.reshape((b, n, h, d / h))?.transpose(1, 2)?.contiguous()?)
    }

    fn merge_heads(&self, x: &Tensor) -> Result<Tensor> {
        let (b, h, n, hd) = x.dims4()?;
        Ok(x.transpose(1, 2)?.contiguous()?.reshape((b, n, h * hd))?)
    }

    fn attend(&self, q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
        let hd = q.dim(D::Minus1)?;
        let s = (q.matmul(&k.t()?.contiguous()?)? * (1.0 / (hd as f64).sqrt()))?;
        let s = match bias {
            Some(b) => s.broadcast_add(b)?,
            None => s,
        };
        let p = candle_nn::ops::softmax(&s, D::Minus1)?;
        Ok(p.matmul(v)?)
    }

    /// The velocities for `input`.
    pub fn forward(&self, input: &ModelInput) -> Result<ModelOutput> {
        let dev = &self.device;
        let b = input.t_video.len();
        let nv = self.shape.grid.n_tokens();
        let d = self.config.d_model;
        let mut tv = Vec::with_capacity(2 * b);
        for &t in &input.t_video {
            tv.extend([1.0, t]);
        }
        let temb_v = self.t_video.forward(&tv, b, 2, dev)?;
        let temb_a = self.t_action.forward(&input.t_action, b, 1, dev)?;
        let cv = Cond {
            temb: &temb_v,
            select: Some(&self.select),
        };
        let ca = Cond {
            temb: &temb_a,
            select: None,
        };
        let mut xv = self.video_in.forward(&input.video)?;
        let am = Tensor::cat(&[&input.action, &input.action_mask], D::Minus1)?;
        let mut xa = self.action_in.forward(&am)?;
        if let Some(s) = &self.state_to_actions {
            xa = xa.broadcast_add(&s.forward(&input.proprio)?.unsqueeze(1)?)?;
        }
        let ctx = Tensor::cat(
            &[
                &self.text_in.forward(&input.text)?,
                &self.proprio_in.forward(&input.proprio)?.unsqueeze(1)?,
            ],
            1,
        )?;
        let chunk = |m: &Tensor, i: usize| m.narrow(D::Minus1, i * d, d);
        for (bv, ba) in &self.blocks {
            let mv = cv.modulation(&bv.ada)?;
            let ma = ca.modulation(&ba.ada)?;
            // Joint self-attention under the visibility mask.
            let hv = modulate(&layer_norm(&xv)?, &chunk(&mv, 0)?, &chunk(&mv, 1)?)?;
            let ha = modulate(&layer_norm(&xa)?, &chunk(&ma, 0)?, &chunk(&ma, 1)?)?;
            let qkv_v = bv.qkv.forward(&hv)?;
            let qkv_a = ba.qkv.forward(&ha)?;
            let part = |i: usize| -> Result<Tensor> {
                let v = self.split_heads(&qkv_v.narrow(D::Minus1, i * d, d)?)?;
                let a = self.split_heads(&qkv_a.narrow(D::Minus1, i * d, d)?)?;
                Ok(Tensor::cat(&[&v, &a], 2)?)
            };
            let q = apply_rope(&part(0)?, &self.cos, &self.sin)?;
            let k = apply_rope(&part(1)?, &self.cos, &self.sin)?;
            let o = self.merge_heads(&self.attend(&q, &k, &part(2)?, Some(&self.bias))?)?;
            let ov = bv.proj.forward(&o.narrow(1, 0, nv)?)?;
            let oa = ba.proj.forward(&o.narrow(1, nv, self.shape.horizon)?)?;
            xv = (xv + ov.broadcast_mul(&chunk(&mv, 2)?)?)?;
            xa = (xa + oa.broadcast_mul(&chunk(&ma, 2)?)?)?;
            // Cross-attention to the context, per stream.
            let cross = |x: &Tensor, m: &Tensor, sb: &StreamBlock| -> Result<Tensor> {
                let h = modulate(&layer_norm(x)?, &chunk(m, 3)?, &chunk(m, 4)?)?;
                let q = self.split_heads(&sb.cq.forward(&h)?)?;
                let kv = sb.ckv.forward(&ctx)?;
                let k = self.split_heads(&kv.narrow(D::Minus1, 0, d)?)?;
                let v = self.split_heads(&kv.narrow(D::Minus1, d, d)?)?;
                let o = sb
                    .cproj
                    .forward(&self.merge_heads(&self.attend(&q, &k, &v, None)?)?)?;
                Ok((x + o.broadcast_mul(&chunk(m, 5)?)?)?)
            };
            xv = cross(&xv, &mv, bv)?;
            xa = cross(&xa, &ma, ba)?;
            // MLP.
            let mlp = |x: &Tensor, m: &Tensor, sb: &StreamBlock| -> Result<Tensor> {
                let h = modulate(&layer_norm(x)?, &chunk(m, 6)?, &chunk(m, 7)?)?;
                let o = sb.fc2.forward(&sb.fc1.forward(&h)?.gelu()?)?;
                Ok((x + o.broadcast_mul(&chunk(m, 8)?)?)?)
            };
            xv = mlp(&xv, &mv, bv)?;
            xa = mlp(&xa, &ma, ba)?;
        }
        let head = |x: &Tensor, c: &Cond<'_>, f: &(Linear, Linear)| -> Result<Tensor> {
            let m = c.modulation(&f.0)?;
            let h = modulate(&layer_norm(x)?, &chunk(&m, 0)?, &chunk(&m, 1)?)?;
            f.1.forward(&h)
        };
        Ok(ModelOutput {
            video: head(&xv, &cv, &self.final_v)?,
            action: head(&xa, &ca, &self.final_a)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid {
            frames: 3,
            rows: 2,
            cols: 2,
            token_dim: 4,
        }
    }

    #[test]
    fn visibility_modes() {
        let g = grid();
        let nv = g.n_tokens();
        let n = nv + 2;
        let see = |m: MaskMode, q: usize, k: usize| visibility(m, &g, 2)[q * n + k] == 0.0;
        for m in [
            MaskMode::Mutual,
            MaskMode::ActionSeesVideo,
            MaskMode::VideoSeesAction,
            MaskMode::Isolated,
        ] {
            // First frame (tokens 0..4) sees only itself; later frames see all video.
            assert!(see(m, 0, 3) && !see(m, 0, 4) && !see(m, 1, nv));
            assert!(see(m, 5, 0) && see(m, 5, 11));
            // Actions are bidirectional.
            assert!(see(m, nv, nv + 1) && see(m, nv + 1, nv));
        }
        assert!(see(MaskMode::Mutual, nv, 0) && see(MaskMode::Mutual, 4, nv));
        assert!(see(MaskMode::ActionSeesVideo, nv, 0) && !see(MaskMode::ActionSeesVideo, 4, nv));
        assert!(!see(MaskMode::VideoSeesAction, nv, 0) && see(MaskMode::VideoSeesAction, 4, nv));
        assert!(!see(MaskMode::Isolated, nv, 0) && !see(MaskMode::Isolated, 4, nv));
    }

    #[test]
    fn rope_is_relative() {
        // ⟨R(p)q, R(p')k⟩ depends on p − p' only, per axis: action tokens 0→1 and 1→2.
        let g = grid();
        let hd = 16;
        let (cos, sin) = rope_tables(&g, 3, hd, 100.0);
        let n = g.n_tokens() + 3;
        let dev = Device::Cpu;
        let c = Tensor::from_vec(cos, (n, hd), &dev).unwrap();
        let s = Tensor::from_vec(sin, (n, hd), &dev).unwrap();
        let x = Tensor::from_vec(
            (0..hd).map(|i| (i as f32 * 0.37).sin()).collect(),
            (1, hd),
            &dev,
        )
        .unwrap()
        .broadcast_as((n, hd))
        .unwrap()
        .contiguous()
        .unwrap();
        let r = apply_rope(&x, &c, &s).unwrap();
        let dot = |a: usize, b: usize| -> f32 {
            (r.get(a).unwrap() * r.get(b).unwrap())
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar()
                .unwrap()
        };
        let a0 = g.n_tokens();
        assert!((dot(a0, a0 + 1) - dot(a0 + 1, a0 + 2)).abs() < 1e-4);
        // Video: (frame 1, row 0, col 0)·(frame 2, row 0, col 0) equals frame 0·frame 1.
        assert!((dot(0, 4) - dot(4, 8)).abs() < 1e-4);
    }
}
