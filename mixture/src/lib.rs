//! # wamdata-mixture — curated manifest → mixture plan
//!
//! Owns the pure planner of SPEC §5: frame-share targets per source type, per-source hour
//! budgets, water-filling across sub-datasets, seeded whole-episode subsampling. It does no I/O,
//! reads no clock and takes its randomness as an explicit seed: the same inputs and seed give a
//! byte-identical plan.
//!
//! Status: built by the `wamdata mix` issue; this crate holds no code yet.
