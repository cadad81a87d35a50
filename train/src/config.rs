//! The trainer's configuration (`train.toml`): every setting of SPEC §7 with the recipe's value
//! as default, plus the small CPU model sizes. The resolved config — every module's
//! reconstruction spec included — is written into every checkpoint.

use serde::{Deserialize, Serialize};

use crate::error::TrainError;

/// Who may see whom in the joint self-attention (SPEC §7). Inside video the clean first frame
/// attends only to itself and the other frames attend to all video; inside actions attention is
/// bidirectional, whatever the mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskMode {
    /// Video and action tokens see each other (the default).
    #[default]
    Mutual,
    /// Action tokens see video tokens; video tokens do not see actions.
    ActionSeesVideo,
    /// Video tokens see action tokens; action tokens do not see video.
    VideoSeesAction,
    /// The streams share layers but never attend across.
    Isolated,
}

/// The frozen visual encoder's reconstruction spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderSpec {
    /// `patch_projection`: the deterministic patch encoder of [`crate::encoder::PatchEncoder`].
    pub kind: String,
    /// Spatial compression (pixels per latent cell side).
    pub spatial: usize,
    /// Temporal compression: the first frame alone, then groups of this many frames.
    pub temporal: usize,
    /// Latent channels.
    pub channels: usize,
    /// Seed of the fixed projection.
    pub seed: u64,
    /// Factor applied to the latents.
    pub scale: f32,
}

impl Default for EncoderSpec {
    fn default() -> Self {
        EncoderSpec {
            kind: "patch_projection".into(),
            spatial: 16,
            temporal: 4,
            channels: 8,
            seed: 0x5EED_0001,
            scale: 2.0,
        }
    }
}

/// The frozen text encoder's reconstruction spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextSpec {
    /// `hashed_ngram`: [`crate::encoder::HashedNgramEncoder`].
    pub kind: String,
    /// Embedding width.
    pub dim: usize,
    /// Hash buckets.
    pub buckets: u64,
    /// Seed of the bucket vectors.
    pub seed: u64,
}

impl Default for TextSpec {
    fn default() -> Self {
        TextSpec {
            kind: "hashed_ngram".into(),
            dim: 64,
            buckets: 1 << 18,
            seed: 0x5EED_0002,
        }
    }
}

/// The dual-stream model's sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Token width of both streams.
    pub d_model: usize,
    /// Blocks (joint self-attention + cross-attention + MLP per stream).
    pub n_layers: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// MLP hidden width over `d_model`.
    pub mlp_ratio: usize,
    /// World-stream patch over the latent video (time, height, width); SPEC default (1, 2, 2).
    pub patch: [usize; 3],
    /// The visibility mask.
    pub mask: MaskMode,
    /// RoPE base.
    pub rope_theta: f64,
    /// Besides the proprioception context token (cross-attention, SPEC §7), add a projection of
    /// the proprioception to every action token's input: the chunk of an absolute-pose action
    /// space starts at the state, and this direct path lets a small model learn that within
    /// one short epoch. `false` keeps the state in the cross-attention context only.
    pub state_to_actions: bool,
    /// Seed of the weight initialisation.
    pub init_seed: u64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            d_model: 64,
            n_layers: 2,
            n_heads: 4,
            mlp_ratio: 2,
            patch: [1, 4, 4],
            mask: MaskMode::Mutual,
            rope_theta: 100.0,
            state_to_actions: true,
            init_seed: 0x5EED_0003,
        }
    }
}

/// The flow-matching objective (SPEC §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectiveConfig {
    /// ρ of the timestep warp f_ρ(s) = ρs / (1 + (ρ − 1)s).
    pub rho: f64,
    /// λ_v.
    pub lambda_video: f64,
    /// λ_a.
    pub lambda_action: f64,
    /// Centre of the bell-shaped weight w(t) = exp(−(t − c)² / (2σ²)).
    pub weight_center: f64,
    /// σ of w(t).
    pub weight_sigma: f64,
}

impl Default for ObjectiveConfig {
    fn default() -> Self {
        ObjectiveConfig {
            rho: 5.0,
            lambda_video: 1.0,
            lambda_action: 1.0,
            weight_center: 0.5,
            weight_sigma: 0.3,
        }
    }
}

/// AdamW and the schedule (SPEC §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
    /// Decoupled weight decay (applied to matrices, not to biases).
    pub weight_decay: f64,
    /// Linear warmup, as a fraction of the epoch's steps.
    pub warmup_frac: f64,
    /// The cosine's floor, as a fraction of `lr`.
    pub min_lr_ratio: f64,
    /// Global-norm gradient clipping.
    pub clip_norm: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.95,
            eps: 1e-8,
            weight_decay: 0.01,
            warmup_frac: 0.05,
            min_lr_ratio: 0.01,
            clip_norm: 1.0,
        }
    }
}

/// How actions and states are normalised for the model (SPEC §3: per dataset, per slot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormConfig {
    /// Smallest half-range (q01..q99) used as a divisor, in slot units: a near-constant channel
    /// is not blown up.
    pub min_scale: f64,
    /// Normalised values are clipped to ±this.
    pub clip: f64,
}

impl Default for NormConfig {
    fn default() -> Self {
        NormConfig {
            min_scale: 1e-2,
            clip: 5.0,
        }
    }
}

/// Streaming from the shard set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Seed of the epoch order.
    pub order_seed: u64,
    /// Decoding threads of the reader.
    pub threads: usize,
    /// Windows each reader thread decodes ahead.
    pub prefetch: usize,
    /// Fraction of episodes held out of training (chosen by a hash of the episode id), for
    /// evaluation; 0 trains on everything.
    pub holdout_fraction: f64,
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            order_seed: 0,
            threads: 1,
            prefetch: 8,
            holdout_fraction: 0.1,
        }
    }
}

/// Inference (SPEC §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceConfig {
    /// Euler steps N.
    pub steps: usize,
}

impl Default for InferenceConfig {
    fn default() -> Self {
        InferenceConfig { steps: 10 }
    }
}

/// The settings behind the figures in docs/train.md for one epoch of the demo sample on a
/// 2-core CPU: the defaults with a 10× learning rate (the recipe's 1e-4 is tuned for 3,072
/// clips per step; with 4 it barely moves in one short epoch) and a quarter of the episodes held
/// out for the evaluation. `wamdata demo` can write it to a file and pass it as `--config`.
pub const DEMO_TOML: &str = "[data]\nholdout_fraction = 0.25\n[optim]\nlr = 1e-3\n";

/// Where the model runs, as parsed from `device`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceSpec {
    /// The CPU (candle's CPU backend).
    Cpu,
    /// CUDA device `N`.
    Cuda(usize),
}

/// Parses `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(s: &str) -> Result<DeviceSpec, String> {
    match s {
        "cpu" => Ok(DeviceSpec::Cpu),
        "cuda" => Ok(DeviceSpec::Cuda(0)),
        _ => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => Ok(DeviceSpec::Cuda(n)),
            _ => Err(format!("'{s}' is not a device (cpu, cuda or cuda:N)")),
        },
    }
}

/// The candle device of `spec` (a `device` string). `cuda:N` needs a build with the `cuda`
/// feature of `wamdata-train` and a CUDA device `N`; otherwise the error says which is missing.
pub fn open_device(spec: &str) -> Result<candle_core::Device, TrainError> {
    match parse_device(spec).map_err(|m| TrainError::new("device", m))? {
        DeviceSpec::Cpu => Ok(candle_core::Device::Cpu),
        DeviceSpec::Cuda(n) => {
            if !candle_core::utils::cuda_is_available() {
                return Err(TrainError::new(
                    "device",
                    format!(
                        "'{spec}': this build has no CUDA support; rebuild with the `cuda` \
                         feature (cargo build --release -p wamdata-cli --features cuda) or use \
                         device = \"cpu\""
                    ),
                ));
            }
            candle_core::Device::new_cuda(n)
                .map_err(|e| TrainError::new("device", format!("'{spec}': {e}")))
        }
    }
}

/// `train.toml`. Unknown fields are refused; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of the noise and timestep draws.
    pub seed: u64,
    /// Where the model runs: `cpu` (the default) or `cuda:N` (`cuda` = `cuda:0`; needs a build
    /// with the `cuda` feature of `wamdata-train`). The same code path runs on both.
    pub device: String,
    /// Windows per step.
    pub batch_size: usize,
    /// Stop after this many steps (the schedule still spans the whole epoch); none: one epoch.
    pub max_steps: Option<u64>,
    /// Write a checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Checkpoints kept in the run directory (the newest ones).
    pub keep_checkpoints: usize,
    /// Streaming.
    pub data: DataConfig,
    /// The frozen visual encoder.
    pub encoder: EncoderSpec,
    /// The frozen text encoder.
    pub text: TextSpec,
    /// The model.
    pub model: ModelConfig,
    /// The objective.
    pub objective: ObjectiveConfig,
    /// The optimiser.
    pub optim: OptimConfig,
    /// Normalisation.
    pub norm: NormConfig,
    /// Inference.
    pub inference: InferenceConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            device: "cpu".into(),
            batch_size: 4,
            max_steps: None,
            checkpoint_every: 100,
            keep_checkpoints: 2,
            data: DataConfig::default(),
            encoder: EncoderSpec::default(),
            text: TextSpec::default(),
            model: ModelConfig::default(),
            objective: ObjectiveConfig::default(),
            optim: OptimConfig::default(),
            norm: NormConfig::default(),
            inference: InferenceConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Parses `train.toml` text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<TrainConfig, TrainError> {
        let c: TrainConfig =
            toml::from_str(text).map_err(|e| TrainError::new(file, e.to_string()))?;
        c.validate(file)?;
        Ok(c)
    }

    /// Checks the settings against each other; errors name the field.
    pub fn validate(&self, file: &str) -> Result<(), TrainError> {
        let bad = |field: &str, m: String| Err(TrainError::new(file, format!("{field}: {m}")));
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if let Err(m) = parse_device(&self.device) {
            return bad("device", m);
        }
        if self.checkpoint_every == 0 {
            return bad("checkpoint_every", "must be at least 1".into());
        }
        let m = &self.model;
        if m.d_model == 0 || m.n_heads == 0 || !m.d_model.is_multiple_of(m.n_heads) {
            return bad(
                "model.d_model",
                format!(
                    "{} is not a multiple of model.n_heads {}",
                    m.d_model, m.n_heads
                ),
            );
        }
        let hd = m.d_model / m.n_heads;
        if !hd.is_multiple_of(2) || hd < 8 {
            return bad(
                "model.n_heads",
                format!("head width {hd} must be even and at least 8 (3D RoPE)"),
            );
        }
        if m.patch[0] != 1 || m.patch[1] == 0 || m.patch[2] == 0 {
            return bad(
                "model.patch",
                format!(
                    "{:?}: the time patch must be 1 and the others positive",
                    m.patch
                ),
            );
        }
        if self.encoder.kind != "patch_projection" {
            return bad(
                "encoder.kind",
                format!("'{}' is unknown (patch_projection)", self.encoder.kind),
            );
        }
        if self.encoder.spatial == 0 || self.encoder.temporal == 0 || self.encoder.channels == 0 {
            return bad(
                "encoder",
                "spatial, temporal and channels must be positive".into(),
            );
        }
        if self.text.kind != "hashed_ngram" {
            return bad(
                "text.kind",
                format!("'{}' is unknown (hashed_ngram)", self.text.kind),
            );
        }
        if self.text.dim == 0 || self.text.buckets == 0 {
            return bad("text", "dim and buckets must be positive".into());
        }
        if self.objective.rho.is_nan() || self.objective.rho <= 0.0 {
            return bad("objective.rho", "must be positive".into());
        }
        if self.objective.weight_sigma.is_nan() || self.objective.weight_sigma <= 0.0 {
            return bad("objective.weight_sigma", "must be positive".into());
        }
        if !(0.0..1.0).contains(&self.data.holdout_fraction) {
            return bad("data.holdout_fraction", "must be in [0, 1)".into());
        }
        if !(0.0..1.0).contains(&self.optim.warmup_frac) {
            return bad("optim.warmup_frac", "must be in [0, 1)".into());
        }
        if self.inference.steps == 0 {
            return bad("inference.steps", "must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_unknown_fields_are_refused() {
        let c = TrainConfig::default();
        let text = toml::to_string(&c).unwrap();
        assert_eq!(TrainConfig::from_toml(&text, "t.toml").unwrap(), c);
        let e = TrainConfig::from_toml("[model]\nwidth = 3\n", "t.toml").unwrap_err();
        assert!(
            e.to_string().contains("t.toml") && e.to_string().contains("width"),
            "{e}"
        );
        let demo = TrainConfig::from_toml(DEMO_TOML, "demo").unwrap();
        assert_eq!((demo.optim.lr, demo.data.holdout_fraction), (1e-3, 0.25));
        let e = TrainConfig::from_toml("[model]\nd_model = 30\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("model.d_model"), "{e}");
        let e = TrainConfig::from_toml("device = \"gpu\"\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("t.toml: device"), "{e}");
    }

    #[test]
    fn devices_parse_and_cuda_needs_the_feature() {
        assert_eq!(parse_device("cpu"), Ok(DeviceSpec::Cpu));
        assert_eq!(parse_device("cuda"), Ok(DeviceSpec::Cuda(0)));
        assert_eq!(parse_device("cuda:3"), Ok(DeviceSpec::Cuda(3)));
        assert!(parse_device("cuda:x").is_err() && parse_device("").is_err());
        assert!(matches!(open_device("cpu"), Ok(candle_core::Device::Cpu)));
        if !candle_core::utils::cuda_is_available() {
            let e = open_device("cuda:0").unwrap_err().to_string();
            assert!(e.contains("no CUDA support") && e.contains("cuda"), "{e}");
        }
    }
}
