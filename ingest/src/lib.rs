//! # wamdata-ingest — sources → episode manifest
//!
//! Owns reading every source format into the episode table of `wamdata-manifests`: one `Source`
//! trait with a written contract (episodes enumerate lazily; a broken episode is a value with a
//! reason, never a panic), one module per format (LeRobot v2.1/v3.0, AgiBot World, EgoDex,
//! DROID RLDS, ROS1 bags, ROS2 MCAP/sqlite3), and the closed `SourceConfig` enum built from
//! `sources.toml`. Paths from a dataset's metadata go through
//! [`wamdata_manifests::safe_path::DatasetRoot`]; native signals go through an
//! [`wamdata_manifests::index_map::IndexMap`] into the 80-D space.
//!
//! Status: the LeRobot metadata and frame readers ([`lerobot`]), resampling on timestamps
//! ([`resample`]) and the built-in index maps ([`presets`]); the `Source` trait and the source readers are built by the ingest issues.

pub mod lerobot;
pub mod presets;
/// Resampling on timestamps lives in the contract crate (the sample generator computes its
/// ground truth on the same grid); re-exported here where ingest uses it.
pub use wamdata_manifests::resample;
