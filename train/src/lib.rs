//! # wamdata-train — shard set → checkpoints
//!
//! Owns the embedded streaming trainer of SPEC §7 on candle: the frozen encoders, the
//! dual-stream world–action model, joint flow matching with the 80-D validity mask, AdamW with
//! the cosine schedule, self-contained checkpoints, exact resume and `predict`.
//!
//! Status: built by the `wamdata train` issue; this crate holds no code yet.
