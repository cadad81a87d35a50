//! End-to-end tests: one binary, a module per topic. Fixtures the tests need are made by the
//! tests (manifests API, the project's Python writers) or live under `tests/fixtures/` (real third-party files under
//! `tests/fixtures/third_party/`, listed in its SOURCES.md).

mod bad_inputs;
mod card;
mod cli;
mod curate_job;
mod curate_signal;
mod curate_vision;
mod faults;
mod h5_python;
mod ingest;
mod ingest_droid;
mod ingest_empty;
mod ingest_remote;
mod ingest_ros;
mod lerobot_v30;
mod media_formats;
mod mix;
mod python_readers;
mod python_torch;
mod rotation_scipy;
mod sample_data;
mod sample_lerobot;
mod shards;
mod stats;
mod third_party;
mod train;
mod train_limits;
