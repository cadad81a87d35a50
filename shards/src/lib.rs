//! # wamdata-shards — mixture plan → shard set
//!
//! Owns the shard writer (each kept segment stored once, clip windows indexed not copied, the
//! 384×320 canvas layout of SPEC §6), the checksummed index, the epoch order (a pure function of
//! seed, epoch and shard set whose memory does not grow with the number of windows), and the
//! reader with exact resume.
//!
//! Status: the epoch order is built ([`order`], with its per-shard bijections in [`feistel`]);
//! the writer, index and reader are still to come (the `wamdata shard` issue).

pub mod feistel;
pub mod order;

pub use order::{
    EpochCheck, EpochOrder, OrderError, OrderIter, Position, RankSlice, RemainderPolicy, ShardSpec,
    WindowRef, check_epoch, set_digest,
};
