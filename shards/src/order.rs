//! The epoch order of a shard set (SPEC §6): a seeded permutation of all clip windows that is a
//! pure function of `(seed, epoch, shard set)`, visits every window exactly once per epoch,
//! interleaves sources in proportion to their window counts throughout the epoch, keeps
//! consecutive windows apart by shard (hence by episode), and holds O(shards + sources) memory —
//! never O(windows).
//!
//! # Construction
//!
//! Three levels, each a pure function of the master key (a BLAKE3 hash of the set digest, seed
//! and epoch):
//!
//! 1. **Sources, by proportional merge.** Source `s` with `n_s` windows is a stream whose j-th
//!    item has the key `off_s + j·step_s`, with `step_s = ⌊2^48 / n_s⌋` and a seeded phase
//!    `off_s ∈ [0, step_s)`. The epoch is the merge of all source streams in `(key, source)`
//!    order. Any run of `L` consecutive positions spans a key interval in which every source
//!    contributes its share to within one item, so the count of source `s` in the run is
//!    `L·n_s/N ± (1 + S·n_s/N)` for `S` sources: stratified everywhere, not just on average.
//!    The count of each source among the first `k` positions has a closed form (one division
//!    per source at the key `⌊k·2^48/N⌋`, then at most about `S` exact corrections), which is
//!    what makes seeking cheap.
//! 2. **Lanes within a source.** A source's non-empty shards are put in a seeded shuffled order
//!    and dealt round-robin into `min(16, shards)` lanes ([`LANES_PER_SOURCE`]); a lane is the
//!    concatenation of its shards. The source's stream is the same proportional merge over its
//!    lanes, so at any moment a source reads from up to 16 open shards in turn, and two
//!    consecutive windows of one source come from different shards unless the source has a
//!    single lane.
//! 3. **Windows within a shard** are read in a seeded Feistel order ([`crate::feistel`]), so the
//!    windows one shard contributes to a batch are spread over its episodes.
//!
//! # Seeking and resuming
//!
//! The state at any global index `k` is computed from the closed form of level 1, the same for
//! level 2 in each source, and a binary search over each lane's shard prefix sums: O(S² + 16²·S +
//! 16·S·log shards) for `S` sources, never O(windows) — tens of microseconds for 40 sources and
//! 100,000 shards. Sequential iteration advances two small winner trees per window instead (one
//! over sources, one over the source's lanes) and one Feistel evaluation. A [`Position`] (seed,
//! epoch, global index, set digest) is the whole resume record; [`EpochOrder::resume`] refuses a
//! position of another seed, epoch or set, and yields exactly the remaining sequence.
//!
//! # Ranks
//!
//! Rank `r` of `R` reads a contiguous slice of the epoch ([`EpochOrder::rank_slice`]); since the
//! order is stratified throughout, every slice is too. (A strided slice `r, r+R, …` would alias
//! with the near-periodic source interleaving: two equal sources alternate, and stride 2 would
//! give each rank one source.) The remainder policy is explicit, [`RemainderPolicy`]: by default
//! every rank gets `⌊N/R⌋` windows and the last `N mod R` positions of the epoch are dropped
//! (reported, never padded, never duplicated); `Uneven` gives the first `N mod R` ranks one more.
//!
//! # Measured (synthetic 479,000,000-window set, 40 sources, 99,980 shards)
//!
//! On the shared 2-core build machine (`cargo bench -p wamdata-shards`; all figures and the
//! machine's load in `docs/shard-order.md`): the order holds 2.0 MiB (20.5 B per shard); a full
//! epoch with a one-bit-per-window bitmap proves exactly-once in 26–65 s wall (13.9–18.6 M
//! windows/s over 2 threads; peak RSS 64 MiB, 57 MiB of it the bitmap); a seek to a random
//! position costs about 50–70 µs of CPU; the largest per-batch (3,072) source-share deviation is
//! 0.13 points; no two consecutive windows share a shard (a uniform shuffle: 1.2 × 10⁻⁵ of pairs).

mod check;

pub use check::{EpochCheck, check_epoch};

use std::ops::Range;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::feistel::{Feistel, mix2};

/// The version of the order algorithm. It is hashed into every set digest, so a position taken
/// under another version of the algorithm is refused rather than resumed into a different order.
pub const ORDER_VERSION: u32 = 1;

/// The most windows a shard set may hold (2^40, about 1.1 trillion).
pub const MAX_WINDOWS: u64 = 1 << 40;

/// The most open shards (lanes) one source reads from in turn.
pub const LANES_PER_SOURCE: usize = 16;

/// Keys of the proportional merge live in `[0, 2^KEY_BITS)`.
const KEY_BITS: u32 = 48;
const KEY_SPAN: u64 = 1 << KEY_BITS;
/// Packed heap entries are `key << 16 | stream index`.
const INDEX_BITS: u32 = 16;
const INDEX_MASK: u64 = (1 << INDEX_BITS) - 1;

const TAG_SOURCE_PHASE: u64 = 0x736f_7572_6365_0001;
const TAG_SHUFFLE: u64 = 0x7368_7566_666c_0002;
const TAG_LANE_PHASE: u64 = 0x6c61_6e65_0000_0003;
const TAG_WINDOWS: u64 = 0x7769_6e64_6f77_0004;

/// One shard of a shard set, as the order sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardSpec {
    /// Clip windows in the shard (may be 0: such a shard is never visited).
    pub n_windows: u64,
    /// The shard's source, an index into the shard set's source list.
    pub source: u16,
}

/// One window of the order: the `local`-th window of shard `shard` (an index into the shard
/// list the order was built from), which belongs to `source`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct WindowRef {
    /// Index of the shard in the shard list.
    pub shard: u32,
    /// Index of the window inside the shard, `< n_windows`.
    pub local: u64,
    /// The shard's source.
    pub source: u16,
}

/// A resume record: the next global index to read in one epoch of one order. Small, serde,
/// and bound to its order: [`EpochOrder::resume`] refuses it for another seed, epoch or set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Position {
    /// The seed of the order.
    pub seed: u64,
    /// The epoch.
    pub epoch: u64,
    /// The global index of the next sample in the epoch, `0..=len`.
    pub index: u64,
    /// The digest of the shard set (see [`set_digest`]), hex in serde form.
    #[serde(with = "hex32")]
    pub set_digest: [u8; 32],
}

/// What happens to the `N mod R` windows left over when an epoch of `N` windows is split over
/// `R` ranks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RemainderPolicy {
    /// Every rank gets `⌊N/R⌋` windows (equal step counts); the last `N mod R` positions of the
    /// epoch are read by no rank in this epoch and reported as [`RankSlice::n_dropped`]. The
    /// order changes every epoch, so different windows are dropped each epoch.
    #[default]
    DropLast,
    /// Every window is read; the first `N mod R` ranks get one window more than the others.
    Uneven,
}

/// The slice of an epoch that one rank reads: global indices `start..end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RankSlice {
    /// This rank, `< n_ranks`.
    pub rank: u32,
    /// The number of ranks.
    pub n_ranks: u32,
    /// First global index of the slice.
    pub start: u64,
    /// One past the last global index of the slice.
    pub end: u64,
    /// Windows of the epoch that no rank reads under the policy (0 for `Uneven`).
    pub n_dropped: u64,
}

impl RankSlice {
    /// The global indices of the slice.
    pub fn range(&self) -> Range<u64> {
        self.start..self.end
    }

    /// The number of windows in the slice.
    pub fn len(&self) -> u64 {
        self.end - self.start
    }

    /// Whether the slice is empty.
    pub fn is_empty(&self) -> bool {
        self.start == self.end
    }
}

/// Why an order could not be built or used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum OrderError {
    /// The shard set holds no window.
    #[error(
        "shard set is empty: {n_shards} shards hold no window; an epoch order needs at least one window"
    )]
    EmptySet {
        /// Shards in the set (all of size 0, or none).
        n_shards: usize,
    },
    /// More shards than a [`WindowRef`] can name.
    #[error("shard set has {n_shards} shards; at most {} are supported", u32::MAX)]
    TooManyShards {
        /// Shards in the set.
        n_shards: usize,
    },
    /// More windows than the order supports.
    #[error("shard set has more than {MAX_WINDOWS} windows (at shard {shard}); split the set")]
    TooManyWindows {
        /// The shard at which the running total passed the limit.
        shard: usize,
    },
    /// A position taken for another shard set (or another version of the order algorithm).
    #[error(
        "position belongs to shard set {found} but this order is of set {expected}; resume with the shard set the position was taken from"
    )]
    SetMismatch {
        /// Digest of this order's set, hex.
        expected: String,
        /// Digest in the position, hex.
        found: String,
    },
    /// A position taken in another epoch.
    #[error("position is in epoch {found} but this order is epoch {expected}")]
    EpochMismatch {
        /// This order's epoch.
        expected: u64,
        /// The position's epoch.
        found: u64,
    },
    /// A position taken under another seed.
    #[error("position was taken with seed {found} but this order has seed {expected}")]
    SeedMismatch {
        /// This order's seed.
        expected: u64,
        /// The position's seed.
        found: u64,
    },
    /// An index past the end of the epoch (or of a rank's slice).
    #[error("index {index} is out of range: the range is {start}..{end}")]
    IndexOutOfRange {
        /// The index asked for.
        index: u64,
        /// Start of the valid range.
        start: u64,
        /// End of the valid range (an iterator may start there and yield nothing).
        end: u64,
    },
    /// A rank outside `0..n_ranks`, or more ranks than windows.
    #[error("rank {rank} of {n_ranks} is invalid for an epoch of {n_windows} windows")]
    InvalidRank {
        /// The rank asked for.
        rank: u32,
        /// The number of ranks.
        n_ranks: u32,
        /// Windows in the epoch.
        n_windows: u64,
    },
}

/// The digest of a shard set as the order sees it: BLAKE3 over the order algorithm's version,
/// the shard count, and every shard's `(n_windows, source)` in order.
///
/// Positions carry it, so a position is never applied to another set. It covers only what the
/// order depends on; a shard set index that also has content checksums should hash those into
/// its own digest.
pub fn set_digest(shards: &[ShardSpec]) -> [u8; 32] {
    let mut h = blake3::Hasher::new();
    h.update(b"wamdata-shards epoch order\0");
    h.update(&ORDER_VERSION.to_le_bytes());
    h.update(&(shards.len() as u64).to_le_bytes());
    for s in shards {
        h.update(&s.n_windows.to_le_bytes());
        h.update(&s.source.to_le_bytes());
    }
    *h.finalize().as_bytes()
}

/// A stream of `n` items spread evenly over the key space: the j-th item's key is
/// `off + j·step`, all keys below `2^48`.
#[derive(Clone, Copy, Debug)]
struct Stream {
    n: u64,
    off: u64,
    step: u64,
}

impl Stream {
    fn new(n: u64, phase: u64) -> Self {
        debug_assert!((1..=MAX_WINDOWS).contains(&n));
        let step = KEY_SPAN / n;
        Self {
            n,
            off: phase % step,
            step,
        }
    }

    #[inline]
    fn key(&self, j: u64) -> u64 {
        self.off + j * self.step
    }

    /// How many items have a key below `t`.
    fn count_below(&self, t: u64) -> u64 {
        if t <= self.off {
            0
        } else {
            ((t - self.off - 1) / self.step + 1).min(self.n)
        }
    }
}

#[inline]
fn pack(key: u64, index: usize) -> u64 {
    (key << INDEX_BITS) | index as u64
}

/// Sets `counts[i]` to how many items of `streams[i]` are among the first `k` items of the merge
/// of `streams` (ordered by key, then stream index), whose total is `total`.
fn seek_merge(streams: &[Stream], total: u64, k: u64, counts: &mut [u64]) {
    debug_assert!(k <= total && streams.len() == counts.len());
    let t = ((k as u128 * KEY_SPAN as u128) / total as u128) as u64;
    let mut have = 0u64;
    for (c, s) in counts.iter_mut().zip(streams) {
        *c = s.count_below(t);
        have += *c;
    }
    // The counts now describe a prefix of the merge (every item keyed below `t`); grow or shrink
    // it one item at a time, keeping it a prefix, until it holds `k` items.
    while have < k {
        let (i, _) = streams
            .iter()
            .zip(counts.iter())
            .enumerate()
            .filter(|(_, (s, c))| **c < s.n)
            .map(|(i, (s, c))| (i, pack(s.key(*c), i)))
            .min_by_key(|&(_, p)| p)
            .expect("fewer items than the merge total");
        counts[i] += 1;
        have += 1;
    }
    while have > k {
        let (i, _) = streams
            .iter()
            .zip(counts.iter())
            .enumerate()
            .filter(|(_, (_, c))| **c > 0)
            .map(|(i, (s, c))| (i, pack(s.key(*c - 1), i)))
            .max_by_key(|&(_, p)| p)
            .expect("a non-empty prefix");
        counts[i] -= 1;
        have -= 1;
    }
}

#[derive(Clone, Debug)]
struct SourcePlan {
    id: u16,
    stream: Stream,
    /// This source's lanes: `lanes[lane_start .. lane_start + n_lanes]`.
    lane_start: u32,
    n_lanes: u32,
}

#[derive(Clone, Debug)]
struct LanePlan {
    stream: Stream,
    /// This lane's shards, in reading order: `lane_shards[slot_start .. slot_end]`.
    slot_start: u32,
    slot_end: u32,
}

/// The epoch order of a shard set for one `(seed, epoch)`: see the [module docs](self).
///
/// Holds O(shards + sources) memory (about 20 bytes per non-empty shard; see
/// [`EpochOrder::memory_bytes`]), and nothing per window.
#[derive(Clone, Debug)]
pub struct EpochOrder {
    seed: u64,
    epoch: u64,
    digest: [u8; 32],
    key: u64,
    n_windows: u64,
    shard_n: Vec<u64>,
    sources: Vec<SourcePlan>,
    source_streams: Vec<Stream>,
    lanes: Vec<LanePlan>,
    lane_streams: Vec<Stream>,
    /// Shard ids of every lane, lane after lane.
    lane_shards: Vec<u32>,
    /// For each entry of `lane_shards`, the windows of its lane before it.
    lane_starts: Vec<u64>,
}

impl EpochOrder {
    /// The order of `shards` for `seed` and `epoch`. Fails on a set without windows, with more
    /// than `u32::MAX` shards, or with more than [`MAX_WINDOWS`] windows.
    pub fn new(seed: u64, epoch: u64, shards: &[ShardSpec]) -> Result<Self, OrderError> {
        if u32::try_from(shards.len()).is_err() {
            return Err(OrderError::TooManyShards {
                n_shards: shards.len(),
            });
        }
        let mut n_windows = 0u64;
        for (i, s) in shards.iter().enumerate() {
            n_windows = n_windows
                .checked_add(s.n_windows)
                .filter(|&n| n <= MAX_WINDOWS)
                .ok_or(OrderError::TooManyWindows { shard: i })?;
        }
        if n_windows == 0 {
            return Err(OrderError::EmptySet {
                n_shards: shards.len(),
            });
        }
        let digest = set_digest(shards);
        let key = {
            let mut h = blake3::Hasher::new();
            h.update(b"wamdata-shards epoch order key\0");
            h.update(&digest);
            h.update(&seed.to_le_bytes());
            h.update(&epoch.to_le_bytes());
            let b = h.finalize();
            u64::from_le_bytes(b.as_bytes()[..8].try_into().expect("8 bytes"))
        };

        // Non-empty shards grouped by source, each group in shard-list order.
        let mut by_source: Vec<(u16, u32)> = shards
            .iter()
            .enumerate()
            .filter(|(_, s)| s.n_windows > 0)
            .map(|(i, s)| (s.source, i as u32))
            .collect();
        by_source.sort_unstable();

        let mut sources = Vec::new();
        let mut source_streams = Vec::new();
        let mut lanes = Vec::new();
        let mut lane_streams = Vec::new();
        let mut lane_shards = Vec::with_capacity(by_source.len());
        let mut lane_starts = Vec::with_capacity(by_source.len());
        let mut group_start = 0;
        while group_start < by_source.len() {
            let id = by_source[group_start].0;
            let group_end = group_start
                + by_source[group_start..]
                    .iter()
                    .take_while(|(s, _)| *s == id)
                    .count();
            let mut group: Vec<u32> = by_source[group_start..group_end]
                .iter()
                .map(|&(_, i)| i)
                .collect();
            group_start = group_end;

            // Seeded Fisher–Yates over the source's shards.
            let shuffle_key = mix2(key ^ TAG_SHUFFLE, u64::from(id));
            for i in (1..group.len()).rev() {
                let r = mix2(shuffle_key, i as u64);
                let j = ((u128::from(r) * (i as u128 + 1)) >> 64) as usize;
                group.swap(i, j);
            }

            let n_lanes = group.len().min(LANES_PER_SOURCE);
            let lane_start = lanes.len() as u32;
            let mut source_n = 0u64;
            for l in 0..n_lanes {
                let slot_start = lane_shards.len() as u32;
                let mut lane_n = 0u64;
                for &shard in group.iter().skip(l).step_by(n_lanes) {
                    lane_shards.push(shard);
                    lane_starts.push(lane_n);
                    lane_n += shards[shard as usize].n_windows;
                }
                let phase = mix2(key ^ TAG_LANE_PHASE, (u64::from(id) << 8) | l as u64);
                lane_streams.push(Stream::new(lane_n, phase));
                lanes.push(LanePlan {
                    stream: Stream::new(lane_n, phase),
                    slot_start,
                    slot_end: lane_shards.len() as u32,
                });
                source_n += lane_n;
            }
            let stream = Stream::new(source_n, mix2(key ^ TAG_SOURCE_PHASE, u64::from(id)));
            source_streams.push(stream);
            sources.push(SourcePlan {
                id,
                stream,
                lane_start,
                n_lanes: n_lanes as u32,
            });
        }

        Ok(Self {
            seed,
            epoch,
            digest,
            key,
            n_windows,
            shard_n: shards.iter().map(|s| s.n_windows).collect(),
            sources,
            source_streams,
            lanes,
            lane_streams,
            lane_shards,
            lane_starts,
        })
    }

    /// The number of windows in the epoch.
    pub fn len(&self) -> u64 {
        self.n_windows
    }

    /// Always false: an order is never built for an empty set.
    pub fn is_empty(&self) -> bool {
        self.n_windows == 0
    }

    /// The seed the order was built with.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The epoch the order was built for.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The digest of the shard set ([`set_digest`]).
    pub fn set_digest(&self) -> [u8; 32] {
        self.digest
    }

    /// The number of shards in the set the order was built from (empty ones included).
    pub fn n_shards(&self) -> usize {
        self.shard_n.len()
    }

    /// Windows per source, in ascending source id (sources with no window are absent).
    pub(crate) fn source_windows(&self) -> Vec<(u16, u64)> {
        self.sources.iter().map(|s| (s.id, s.stream.n)).collect()
    }

    /// Bytes held by the order (the struct and all its heap allocations).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        size_of::<Self>()
            + self.shard_n.capacity() * size_of::<u64>()
            + self.sources.capacity() * size_of::<SourcePlan>()
            + self.source_streams.capacity() * size_of::<Stream>()
            + self.lanes.capacity() * size_of::<LanePlan>()
            + self.lane_streams.capacity() * size_of::<Stream>()
            + self.lane_shards.capacity() * size_of::<u32>()
            + self.lane_starts.capacity() * size_of::<u64>()
    }

    /// The position of global index `index` in this order (not checked against the length).
    pub fn position(&self, index: u64) -> Position {
        Position {
            seed: self.seed,
            epoch: self.epoch,
            index,
            set_digest: self.digest,
        }
    }

    /// Checks that `pos` belongs to this order (seed, epoch, set) and lies in `0..=len`; returns
    /// its index.
    pub fn check_position(&self, pos: &Position) -> Result<u64, OrderError> {
        if pos.set_digest != self.digest {
            return Err(OrderError::SetMismatch {
                expected: hex(&self.digest),
                found: hex(&pos.set_digest),
            });
        }
        if pos.seed != self.seed {
            return Err(OrderError::SeedMismatch {
                expected: self.seed,
                found: pos.seed,
            });
        }
        if pos.epoch != self.epoch {
            return Err(OrderError::EpochMismatch {
                expected: self.epoch,
                found: pos.epoch,
            });
        }
        self.check_range(pos.index, 0..self.n_windows)?;
        Ok(pos.index)
    }

    fn check_range(&self, index: u64, range: Range<u64>) -> Result<(), OrderError> {
        if index < range.start || index > range.end || range.end > self.n_windows {
            return Err(OrderError::IndexOutOfRange {
                index,
                start: range.start,
                end: range.end.min(self.n_windows),
            });
        }
        Ok(())
    }

    /// The window at global index `index` (O(shards) at most, like a seek).
    pub fn window_at(&self, index: u64) -> Result<WindowRef, OrderError> {
        if index >= self.n_windows {
            return Err(OrderError::IndexOutOfRange {
                index,
                start: 0,
                end: self.n_windows,
            });
        }
        Ok(self
            .iter_range(index..index + 1)?
            .next()
            .expect("one window"))
    }

    /// The windows from global index `index` to the end of the epoch; `index == len` gives an
    /// empty iterator. The seek costs O(shards) at most; each step after it is O(log sources).
    pub fn iter_from(&self, index: u64) -> Result<OrderIter<'_>, OrderError> {
        self.iter_range(index..self.n_windows)
    }

    /// The windows at global indices `range` (e.g. a [`RankSlice::range`]).
    pub fn iter_range(&self, range: Range<u64>) -> Result<OrderIter<'_>, OrderError> {
        if range.end > self.n_windows || range.start > range.end {
            return Err(OrderError::IndexOutOfRange {
                index: if range.start > range.end {
                    range.start
                } else {
                    range.end
                },
                start: 0,
                end: self.n_windows,
            });
        }
        Ok(OrderIter::seek(self, range.start, range.end))
    }

    /// The rest of the epoch from a saved position: exactly the windows not yet read.
    pub fn resume(&self, pos: &Position) -> Result<OrderIter<'_>, OrderError> {
        let index = self.check_position(pos)?;
        self.iter_from(index)
    }

    /// The rest of a rank's slice from a saved position (which must lie in the slice).
    pub fn resume_rank(
        &self,
        pos: &Position,
        slice: &RankSlice,
    ) -> Result<OrderIter<'_>, OrderError> {
        let index = self.check_position(pos)?;
        self.check_range(index, slice.range())?;
        self.iter_range(index..slice.end)
    }

    /// The contiguous slice of the epoch that rank `rank` of `n_ranks` reads under `policy`.
    /// Slices of all ranks are disjoint; under `Uneven` they cover the epoch, under `DropLast`
    /// they cover all but its last `N mod R` positions. Fails if `rank >= n_ranks` or the epoch
    /// has fewer windows than ranks.
    pub fn rank_slice(
        &self,
        rank: u32,
        n_ranks: u32,
        policy: RemainderPolicy,
    ) -> Result<RankSlice, OrderError> {
        if rank >= n_ranks || u64::from(n_ranks) > self.n_windows {
            return Err(OrderError::InvalidRank {
                rank,
                n_ranks,
                n_windows: self.n_windows,
            });
        }
        let (r, big_r) = (u64::from(rank), u64::from(n_ranks));
        let q = self.n_windows / big_r;
        let rem = self.n_windows % big_r;
        let (start, len, n_dropped) = match policy {
            RemainderPolicy::DropLast => (r * q, q, rem),
            RemainderPolicy::Uneven => (r * q + r.min(rem), q + u64::from(r < rem), 0),
        };
        Ok(RankSlice {
            rank,
            n_ranks,
            start,
            end: start + len,
            n_dropped,
        })
    }

    fn window_key(&self, shard: u32) -> u64 {
        mix2(self.key ^ TAG_WINDOWS, u64::from(shard))
    }
}

/// A winner tree over packed `key << 16 | index` entries: the minimum is at the root, and
/// changing one leaf recomputes the `log2` matches on its path to the root with branch-free
/// `min`s (no mispredicted branches, unlike a binary heap's sift-down). An exhausted stream's
/// leaf holds `u64::MAX`.
#[derive(Clone, Debug)]
struct Tournament {
    /// `t[leaves + i]` is leaf `i`; `t[j] = min(t[2j], t[2j + 1])` for `1 <= j < leaves`.
    t: Vec<u64>,
    leaves: usize,
}

impl Tournament {
    fn new(entries: &[u64]) -> Self {
        let leaves = entries.len().max(1).next_power_of_two();
        let mut t = vec![u64::MAX; 2 * leaves];
        t[leaves..leaves + entries.len()].copy_from_slice(entries);
        for j in (1..leaves).rev() {
            t[j] = t[2 * j].min(t[2 * j + 1]);
        }
        Self { t, leaves }
    }

    #[inline]
    fn top(&self) -> u64 {
        self.t[1]
    }

    /// Sets leaf `i` to `x`. The new minimum of each subtree on the path is carried in a
    /// register and met with the untouched sibling, so the only dependency chain is the `min`s.
    #[inline]
    fn set(&mut self, i: usize, x: u64) {
        let mut j = self.leaves + i;
        let mut m = x;
        self.t[j] = m;
        while j > 1 {
            m = m.min(self.t[j ^ 1]);
            j >>= 1;
            self.t[j] = m;
        }
    }
}

/// Where a lane is: how many of its windows were read, and the open shard.
#[derive(Clone, Copy, Debug)]
struct LaneCursor {
    read: u64,
    slot: u32,
    shard: u32,
    in_shard: u64,
    perm: Feistel,
}

/// Iterator over a range of an [`EpochOrder`]; yields [`WindowRef`]s and can report the
/// [`Position`] of the next one.
#[derive(Clone, Debug)]
pub struct OrderIter<'a> {
    order: &'a EpochOrder,
    next: u64,
    end: u64,
    /// Windows read per source (by source slot).
    source_read: Vec<u64>,
    source_tree: Tournament,
    lane_trees: Vec<Tournament>,
    lanes: Vec<LaneCursor>,
}

impl<'a> OrderIter<'a> {
    fn seek(order: &'a EpochOrder, start: u64, end: u64) -> Self {
        let n_sources = order.sources.len();
        let mut source_read = vec![0u64; n_sources];
        seek_merge(
            &order.source_streams,
            order.n_windows,
            start,
            &mut source_read,
        );
        let entries: Vec<u64> = source_read
            .iter()
            .zip(&order.source_streams)
            .enumerate()
            .map(|(i, (&c, s))| if c < s.n { pack(s.key(c), i) } else { u64::MAX })
            .collect();
        let source_tree = Tournament::new(&entries);
        let mut lanes = Vec::with_capacity(order.lanes.len());
        let mut lane_trees = Vec::with_capacity(n_sources);
        let mut lane_read = [0u64; LANES_PER_SOURCE];
        for (src, &read) in order.sources.iter().zip(&source_read) {
            let lane_range = src.lane_start as usize..(src.lane_start + src.n_lanes) as usize;
            let streams = &order.lane_streams[lane_range.clone()];
            let counts = &mut lane_read[..streams.len()];
            seek_merge(streams, src.stream.n, read, counts);
            let mut entries = Vec::with_capacity(streams.len());
            for (l, (&c, lane)) in counts.iter().zip(&order.lanes[lane_range]).enumerate() {
                entries.push(if c < lane.stream.n {
                    pack(lane.stream.key(c), l)
                } else {
                    u64::MAX
                });
                lanes.push(order.lane_cursor(lane, c));
            }
            lane_trees.push(Tournament::new(&entries));
        }
        Self {
            order,
            next: start,
            end,
            source_read,
            source_tree,
            lane_trees,
            lanes,
        }
    }

    /// The position of the next window this iterator would yield (its end if exhausted).
    pub fn position(&self) -> Position {
        self.order.position(self.next)
    }

    /// The global index of the next window.
    pub fn index(&self) -> u64 {
        self.next
    }
}

impl EpochOrder {
    /// A cursor for `lane` after `read` of its windows.
    fn lane_cursor(&self, lane: &LanePlan, read: u64) -> LaneCursor {
        let starts = &self.lane_starts[lane.slot_start as usize..lane.slot_end as usize];
        if read >= lane.stream.n {
            return LaneCursor {
                read,
                slot: lane.slot_end,
                shard: 0,
                in_shard: 0,
                perm: Feistel::new(0, 0),
            };
        }
        // The last shard starting at or before `read`.
        let p = starts.partition_point(|&s| s <= read) - 1;
        let slot = lane.slot_start + p as u32;
        let shard = self.lane_shards[slot as usize];
        LaneCursor {
            read,
            slot,
            shard,
            in_shard: read - starts[p],
            perm: Feistel::new(self.shard_n[shard as usize], self.window_key(shard)),
        }
    }
}

impl Iterator for OrderIter<'_> {
    type Item = WindowRef;

    #[inline]
    fn next(&mut self) -> Option<WindowRef> {
        if self.next >= self.end {
            return None;
        }
        let order = self.order;
        let s = (self.source_tree.top() & INDEX_MASK) as usize;
        let src = &order.sources[s];
        let read = self.source_read[s] + 1;
        self.source_read[s] = read;
        let next_key = if read < src.stream.n {
            pack(src.stream.key(read), s)
        } else {
            u64::MAX
        };
        self.source_tree.set(s, next_key);

        let tree = &mut self.lane_trees[s];
        let l = (tree.top() & INDEX_MASK) as usize;
        let lane_idx = src.lane_start as usize + l;
        let lane = &order.lanes[lane_idx];
        let cur = &mut self.lanes[lane_idx];
        let out = WindowRef {
            shard: cur.shard,
            local: cur.perm.apply(cur.in_shard),
            source: src.id,
        };
        cur.read += 1;
        if cur.read < lane.stream.n {
            tree.set(l, pack(lane.stream.key(cur.read), l));
            cur.in_shard += 1;
            if cur.in_shard == cur.perm.len() {
                cur.slot += 1;
                let shard = order.lane_shards[cur.slot as usize];
                cur.shard = shard;
                cur.in_shard = 0;
                cur.perm = Feistel::new(order.shard_n[shard as usize], order.window_key(shard));
            }
        } else {
            tree.set(l, u64::MAX);
        }
        self.next += 1;
        Some(out)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = (self.end - self.next) as usize;
        (n, Some(n))
    }
}

impl ExactSizeIterator for OrderIter<'_> {}

fn hex(b: &[u8; 32]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Serde form of a 32-byte digest: 64 lowercase hex digits.
mod hex32 {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub(super) fn serialize<S: Serializer>(b: &[u8; 32], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&super::hex(b))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u8; 32], D::Error> {
        let s = String::deserialize(d)?;
        let bytes = s.as_bytes();
        if bytes.len() != 64 {
            return Err(D::Error::custom(format!(
                "set digest must be 64 hex digits, got {} characters",
                bytes.len()
            )));
        }
        let mut out = [0u8; 32];
        for (i, o) in out.iter_mut().enumerate() {
            let pair = std::str::from_utf8(&bytes[2 * i..2 * i + 2])
                .map_err(|_| D::Error::custom("set digest is not hex"))?;
            *o = u8::from_str_radix(pair, 16)
                .map_err(|_| D::Error::custom(format!("set digest is not hex: {pair:?}")))?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
