//! The trainer's configuration (`train.toml`): every setting of SPEC §7 with the recipe's value
//! as default, plus the small CPU model sizes. The resolved config — every module's
//! reconstruction spec included — is written into every checkpoint.

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, Fault, TrainError};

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

/// A `device` string that names no device.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{spec}' is not a device (cpu, cuda or cuda:N)")]
pub struct DeviceError {
    /// The string as given.
    pub spec: String,
}

/// Parses `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(s: &str) -> Result<DeviceSpec, DeviceError> {
    match s {
        "cpu" => Ok(DeviceSpec::Cpu),
        "cuda" => Ok(DeviceSpec::Cuda(0)),
        _ => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => Ok(DeviceSpec::Cuda(n)),
            _ => Err(DeviceError {
                spec: s.to_string(),
            }),
        },
    }
}

/// The candle device of `spec` (a `device` string). `cuda:N` needs a build with the `cuda`
/// feature of `wamdata-train` and a CUDA device `N`; otherwise the error says which is missing.
pub(crate) fn open_device(spec: &str) -> Result<candle_core::Device, TrainError> {
    match parse_device(spec).map_err(|m| TrainError::new("device", m.to_string()))? {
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

use wamdata_manifests::config_check::Range;
pub use wamdata_manifests::config_check::line_of;

impl TrainConfig {
    /// Parses `train.toml` text; `file` names it in errors (with the line of a value out of
    /// range).
    pub fn from_toml(text: &str, file: &str) -> Result<TrainConfig, TrainError> {
        let c: TrainConfig = toml::from_str(text)
            .map_err(|e| TrainError::new(file, e.to_string()).with_kind(ErrorKind::Toml))?;
        c.validate(file).map_err(|e| {
            // the line of a value out of range, which only the text knows
            let with_line = match e.fault() {
                Some(Fault::ConfigRange {
                    file,
                    key,
                    value,
                    range,
                    ..
                }) => Some(TrainError::from(Fault::ConfigRange {
                    file: file.clone(),
                    line: line_of(text, key),
                    key: key.clone(),
                    value: value.clone(),
                    range: range.clone(),
                })),
                _ => None,
            };
            with_line.unwrap_or(e)
        })?;
        Ok(c)
    }

    /// Every numeric setting with its documented range (docs/train.md, "The config").
    pub(crate) fn numeric_settings(&self) -> Vec<(&'static str, f64, Range)> {
        use Range::*;
        let (d, e, m, o, op, n) = (
            &self.data,
            &self.encoder,
            &self.model,
            &self.objective,
            &self.optim,
            &self.norm,
        );
        let u = |x: usize| x as f64;
        let mut v = vec![
            ("batch_size", u(self.batch_size), AtLeastOne),
            ("checkpoint_every", self.checkpoint_every as f64, AtLeastOne),
            ("keep_checkpoints", u(self.keep_checkpoints), AtLeastOne),
            ("data.threads", u(d.threads), AtLeastOne),
            ("data.prefetch", u(d.prefetch), AtLeastOne),
            (
                "data.holdout_fraction",
                d.holdout_fraction,
                FractionBelowOne,
            ),
            ("encoder.spatial", u(e.spatial), AtLeastOne),
            ("encoder.temporal", u(e.temporal), AtLeastOne),
            ("encoder.channels", u(e.channels), AtLeastOne),
            ("encoder.scale", f64::from(e.scale), Positive),
            ("text.dim", u(self.text.dim), AtLeastOne),
            ("text.buckets", self.text.buckets as f64, AtLeastOne),
            ("model.d_model", u(m.d_model), AtLeastOne),
            ("model.n_layers", u(m.n_layers), AtLeastOne),
            ("model.n_heads", u(m.n_heads), AtLeastOne),
            ("model.mlp_ratio", u(m.mlp_ratio), AtLeastOne),
            ("model.rope_theta", m.rope_theta, Positive),
            ("objective.rho", o.rho, Positive),
            ("objective.lambda_video", o.lambda_video, NonNegative),
            ("objective.lambda_action", o.lambda_action, NonNegative),
            ("objective.weight_center", o.weight_center, Fraction),
            ("objective.weight_sigma", o.weight_sigma, Positive),
            ("optim.lr", op.lr, Positive),
            ("optim.beta1", op.beta1, FractionBelowOne),
            ("optim.beta2", op.beta2, FractionBelowOne),
            ("optim.eps", op.eps, Positive),
            ("optim.weight_decay", op.weight_decay, NonNegative),
            ("optim.warmup_frac", op.warmup_frac, FractionBelowOne),
            ("optim.min_lr_ratio", op.min_lr_ratio, Fraction),
            ("optim.clip_norm", op.clip_norm, Positive),
            ("norm.min_scale", n.min_scale, Positive),
            ("norm.clip", n.clip, Positive),
            ("inference.steps", u(self.inference.steps), AtLeastOne),
        ];
        if let Some(s) = self.max_steps {
            v.push(("max_steps", s as f64, AtLeastOne));
        }
        v
    }

    /// Checks every numeric setting against its range ([`Fault::ConfigRange`], naming the key,
    /// the value and the range) and the settings against each other; errors name the field.
    pub fn validate(&self, file: &str) -> Result<(), TrainError> {
        for (key, value, range) in self.numeric_settings() {
            if !range.holds(value) {
                return Err(Fault::ConfigRange {
                    file: file.to_string(),
                    line: None,
                    key: key.to_string(),
                    value: value.to_string(),
                    range: range.text().to_string(),
                }
                .into());
            }
        }
        let bad = |field: &str, m: String| Err(TrainError::new(file, format!("{field}: {m}")));
        if self.objective.lambda_video + self.objective.lambda_action <= 0.0 {
            return bad(
                "objective.lambda_video",
                "objective.lambda_video and objective.lambda_action are both 0: nothing would \
                 be trained"
                    .into(),
            );
        }
        if let Err(m) = parse_device(&self.device) {
            return bad("device", m.to_string());
        }
        let m = &self.model;
        if !m.d_model.is_multiple_of(m.n_heads) {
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
        if self.text.kind != "hashed_ngram" {
            return bad(
                "text.kind",
                format!("'{}' is unknown (hashed_ngram)", self.text.kind),
            );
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
    fn non_finite_and_out_of_range_values_are_refused_naming_file_line_key_and_range() {
        let text = "seed = 1\n[optim]\nbeta1 = 0.9\nlr = nan\n";
        let e = TrainConfig::from_toml(text, "t.toml").unwrap_err();
        assert_eq!(
            e.fault(),
            Some(&Fault::ConfigRange {
                file: "t.toml".into(),
                line: Some(4),
                key: "optim.lr".into(),
                value: "NaN".into(),
                range: "a finite number > 0".into(),
            })
        );
        assert_eq!(
            e.to_string(),
            "t.toml:4: optim.lr = NaN is out of range: a finite number > 0"
        );
        for (text, key, line) in [
            ("[optim]\nlr = -1\n", "optim.lr", 2),
            ("[optim]\nlr = 0.0\n", "optim.lr", 2),
            ("[optim]\nlr = inf\n", "optim.lr", 2),
            ("[optim]\neps = -inf\n", "optim.eps", 2),
            ("[optim]\nclip_norm = nan\n", "optim.clip_norm", 2),
            ("optim.beta2 = 1.0\n", "optim.beta2", 1),
            ("[optim]\nmin_lr_ratio = 1.5\n", "optim.min_lr_ratio", 2),
            ("[optim]\nweight_decay = -0.1\n", "optim.weight_decay", 2),
            (
                "[data]\nholdout_fraction = nan\n",
                "data.holdout_fraction",
                2,
            ),
            ("[data]\nthreads = 0\n", "data.threads", 2),
            ("[norm]\nmin_scale = 0\n", "norm.min_scale", 2),
            ("[norm]\n\nclip = -5.0\n", "norm.clip", 3),
            (
                "[objective]\nlambda_video = nan\n",
                "objective.lambda_video",
                2,
            ),
            (
                "[objective]\nweight_center = 2\n",
                "objective.weight_center",
                2,
            ),
            ("[model]\nrope_theta = -1\n", "model.rope_theta", 2),
            ("[model]\nn_layers = 0\n", "model.n_layers", 2),
            ("[encoder]\nscale = inf\n", "encoder.scale", 2),
            ("keep_checkpoints = 0\n", "keep_checkpoints", 1),
            ("max_steps = 0\n", "max_steps", 1),
        ] {
            let e = TrainConfig::from_toml(text, "t.toml").unwrap_err();
            match e.fault() {
                Some(Fault::ConfigRange {
                    key: k, line: l, ..
                }) => {
                    assert_eq!((k.as_str(), *l), (key, Some(line)), "{text}: {e}")
                }
                _ => panic!("{text}: not a range error: {e}"),
            }
            assert!(
                e.to_string()
                    .starts_with(&format!("t.toml:{line}: {key} = ")),
                "{e}"
            );
        }
        // the resolved config (a --max-steps override): no line to name
        let mut c = TrainConfig::default();
        c.optim.lr = -1.0;
        let e = c.validate("config").unwrap_err();
        assert_eq!(e.location, "config", "{e}");
        let e = TrainConfig::from_toml(
            "[objective]\nlambda_video = 0\nlambda_action = 0\n",
            "t.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("nothing would be trained"), "{e}");
        // in range: accepted, and a default is not named by a line
        assert!(TrainConfig::from_toml("[optim]\nlr = 3e-4\nbeta1 = 0\n", "t").is_ok());
        assert_eq!(line_of("[optim]\nlr = 1\n", "norm.clip"), None);
        assert_eq!(line_of("[optim]\nlrx = 1\nlr=2\n", "optim.lr"), Some(3));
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
