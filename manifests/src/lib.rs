//! # wamdata-manifests — the data contract
//!
//! Every type that crosses a stage boundary or lands on disk lives here (SPEC.md §1, §3, §8):
//!
//! - [`episode`], [`curated`], [`rejects`], [`signals`]: the versioned Parquet tables and their
//!   Rust rows;
//!   [`table`] holds the shared Parquet I/O (identity metadata, deterministic writer settings,
//!   projected reads, errors naming file, row and column).
//! - [`plan`]: the mixture plan table and its `plan.json` summary; [`clip`]: the clip geometry.
//! - [`artifact`]: the `wamdata.json` manifest of every artifact directory; [`artifact_io`]:
//!   writing, committing, opening and checking artifact directories.
//! - [`config_check`]: documented ranges and choices of config values, errors naming file,
//!   line, key and range.
//! - [`ground_truth`]: `ground_truth.json`, what cleaning must find in a generated sample.
//! - [`reason`]: the one reason vocabulary with stable codes (`vision.black_frames`).
//! - [`id`]: stable episode ids and the hash-based task split of job arrays.
//! - [`action_space`]: the unified 80-D slot table and validity masks; [`rotation`]: the one
//!   rotation module; [`index_map`]: native fields → slots with conversions (C, Scatter, Gather,
//!   C⁻¹); [`stats`]: mergeable normalisation statistics and Norm/Norm⁻¹.
//! - [`safe_path`]: metadata paths resolved under their dataset root; [`store`]: local and
//!   object-store I/O behind one synchronous API with atomic writes.
//! - [`resample`]: the target-fps grid and nearest-sample resampling on timestamps (SPEC §3).
//! - [`progress`]: the sink through which stages report progress (the CLI draws it).
//!
//! No stage logic lives here, and nothing here draws progress bars or installs loggers.

pub mod action_space;
pub mod artifact;
pub mod artifact_io;
pub mod clip;
pub mod config_check;
pub mod curated;
pub mod episode;
pub mod ground_truth;
pub mod id;
pub mod index_map;
pub mod metrics;
pub mod plan;
pub mod progress;
pub mod projection;
pub mod reason;
pub mod rejects;
pub mod resample;
pub mod rotation;
pub mod safe_path;
pub mod signals;
pub mod stats;
pub mod store;
pub mod table;

pub use action_space::{ACTION_DIM, SlotMask};
pub use id::EpisodeId;
pub use reason::Reason;
