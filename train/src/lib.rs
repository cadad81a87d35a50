//! # wamdata-train — shard set → checkpoints
//!
//! Owns the embedded streaming trainer of SPEC §7 on candle (CPU):
//! - [`encoder`]: the frozen encoders behind traits — the deterministic patch encoder (16×16
//!   spatial, causal 4× temporal: `T' = 1 + (T − 1)/4`) and the hashed-n-gram text encoder with
//!   its prompt cache;
//! - [`model`]: the dual-stream world–action model (world stream over patch tokens with 3D
//!   RoPE, action stream one token per step with 1D RoPE, joint self-attention under the
//!   visibility mask, cross-attention to language + proprioception, per-stream AdaLN with the
//!   first frame pinned to t = 1, linear velocity heads);
//! - [`objective`]: joint flow matching with the warped timestep draws, the bell-shaped weight,
//!   the 80-D validity mask and the clean first frame excluded;
//! - [`optim`]: AdamW, global-norm clipping, cosine schedule with warmup;
//! - [`data`]: per-dataset normalisation from the shard index, windows → batches, held-out split;
//! - [`trainer`]: the loop over one epoch of the shard order, metrics, exact resume, `--init`;
//! - [`checkpoint`]: atomic self-contained checkpoints (safetensors + `checkpoint.json`);
//! - [`predict`]: synchronised Euler denoising and the held-out evaluation against the
//!   mean-action baseline;
//! - [`native`]: predicted chunks back to native units through the inverse index map.
//!
//! - [`stage`]: [`run`], the stage of `wamdata train` (config file → [`Start`] → [`train`]).
//!
//! `docs/train.md` describes the run directory, the config and the scale-out boundary.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod encoder;
pub mod error;
pub mod model;
pub mod native;
pub mod objective;
pub mod optim;
pub mod predict;
pub mod rng;
pub mod stage;
pub mod trainer;

pub use config::{MaskMode, TrainConfig};
pub use error::{ErrorKind, TrainError};
pub use predict::{EvalReport, Prediction, Predictor};
pub use stage::{TrainRequest, run};
pub use trainer::{Start, StepMetrics, TrainOptions, TrainSummary, train};
