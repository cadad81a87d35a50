//! # wamdata-curate — episode manifest → curated manifest
//!
//! Owns the cleaning rules of SPEC §4 under their SPEC names: the vision level (decoding,
//! per-frame metrics, `FrozenFrames`, `BlackFrames`, ... `AbruptJump`, `HandsOutOfView`,
//! `InvalidLanguage`), the signal level (`IntegrityCheck`, `IdleTrim` with its per-robot
//! calibration, median–MAD outliers, the visual cross-check, episode deletion), and the batch
//! runner (`wamdata curate`: parallel, resumable, split by
//! [`wamdata_manifests::EpisodeId::task_index`]). Every removal carries a
//! [`wamdata_manifests::Reason`]; the output is the curated table of `wamdata-manifests`.
//!
//! Status: the vision level's decoding, metrics and picture rules ([`vision`]); the signal level
//! and the batch runner are still to come.

pub mod vision;
