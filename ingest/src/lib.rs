//! # wamdata-ingest — sources → episode manifest
//!
//! Owns reading every source format into the episode table of `wamdata-manifests`: one
//! [`source::Source`] trait with a written contract (episodes enumerate lazily as handles; a
//! broken episode is an [`source::EpisodeReject`] value with a reason, never a panic; a failure
//! of a whole source is a [`source::SourceError`]), one module per format, and the closed
//! [`config::SourceConfig`] enum parsed from `sources.toml` whose `build()` returns the runtime
//! source. Paths from a dataset's metadata go through
//! [`wamdata_manifests::safe_path::DatasetRoot`]; native signals are resampled on timestamps to
//! the source's target fps and go through an [`wamdata_manifests::index_map::IndexMap`] into the
//! 80-D space; every camera is probed (`wamdata_media::video::probe` for video files, the first
//! JPEG of an image sequence for DROID RLDS).
//!
//! Built: LeRobot v2.0/v2.1/v3.0 ([`lerobot`]), AgiBot World native ([`agibot`]), EgoDex
//! ([`egodex`]), DROID RLDS TFRecords without TensorFlow ([`droid`]), the parallel runner
//! ([`run`]), the built-in index maps ([`presets`]), forward kinematics of URDF chains for
//! joint-space arms ([`kinematics`]).
//! ROS1 and ROS2 bags with a topic mapping ([`rosbag`], containers in `wamdata_media::bag`).

pub mod agibot;
pub mod config;
pub mod droid;
pub mod egodex;
pub mod h5;
pub mod kinematics;
pub mod lerobot;
pub mod presets;
pub mod remote;
pub mod rosbag;
pub mod run;
pub mod source;

pub use run::{IngestError, IngestRequest, IngestSummary, run};
/// Resampling on timestamps lives in the contract crate (the sample generator computes its
/// ground truth on the same grid); re-exported here where ingest uses it.
pub use wamdata_manifests::resample;
