//! # wamdata-shards — mixture plan → shard set
//!
//! Owns the shard writer (each kept segment stored once, clip windows indexed not copied, the
//! 384×320 canvas layout of SPEC §6), the checksummed index, the epoch order (a pure function of
//! seed, epoch and shard set whose memory does not grow with the number of windows), and the
//! reader with exact resume.
//!
//! Status: built by the `wamdata shard` issue; this crate holds no code yet.
