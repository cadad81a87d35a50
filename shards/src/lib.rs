//! # wamdata-shards — mixture plan → shard set
//!
//! SPEC §6: every kept segment of the plan is stored once (clip windows are indexed, never
//! copied), its frames composed into the 384×320 canvas ([`canvas`]) and stored — by default as
//! one H.264 stream per phase of the video stride with short GOPs ([`h264`]; one JPEG per frame
//! is the alternative, [`config::FrameCodecConfig`]) — with the frame's 80-D action, state and
//! masks ([`block`]), in checksummed shards of bounded size, one source per shard ([`writer`]). The index ([`index`]: `index.json` +
//! `index.parquet`, versioned, readable by pyarrow) records the clip geometry, the canvas
//! layouts, the normalisation statistics of what was written, per-shard counts, sizes and
//! BLAKE3 checksums and a digest of the whole set. [`reader`] opens a set, reads any one window
//! (decoding its `T` frames and at most `gop − 1` before them) and streams decoded windows in the epoch order ([`order`],
//! a pure function of seed, epoch and the shard sizes whose memory does not grow with the
//! number of windows; per-shard bijections in [`feistel`]) with prefetch threads and exact
//! resume. [`verify`] checks every checksum and proves an epoch visits every window once.
//! [`run`] ([`stage`]) is the stage of `wamdata shard`: it reads and checks the plan and episode
//! manifests, calls [`write_shard_set`] and records the set's `wamdata.json`.
//!
//! The on-disk format is described in `docs/shard-format.md`, the order in
//! `docs/shard-order.md`.

pub mod block;
pub mod canvas;
pub mod config;
pub mod error;
pub mod feistel;
pub mod h264;
pub mod index;
pub mod order;
pub mod reader;
pub mod stage;
pub mod verify;
pub mod writer;

pub use config::{ConfigError, ShardConfig};
pub use error::{ErrorKind, ShardError};
pub use order::{
    EpochCheck, EpochOrder, OrderError, OrderIter, Position, RankSlice, RemainderPolicy, ShardSpec,
    WindowRef, check_epoch, set_digest,
};
pub use reader::{ReaderConfig, Sample, ShardSet, Window, WindowReader};
pub use stage::{PlanCheck, ShardRequest, ShardStageError, ShardSummary, run};
pub use verify::{VerifyReport, verify};
pub use writer::{WriteInputs, WriteSummary, write_shard_set};
