//! One pass over a whole epoch that proves it visits every window exactly once (a one-bit-per-
//! window bitmap, the only allocation that grows with the set) and measures the shuffle quality
//! the spec asks for. Used by the tests, the benchmark, and `wamdata shard verify --order`.

use std::sync::atomic::{AtomicU64, Ordering};

use super::{EpochOrder, OrderError, ShardSpec, WindowRef, hex, set_digest};

/// What one pass over an epoch found.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochCheck {
    /// Windows in the set.
    pub n_windows: u64,
    /// Windows the order yielded.
    pub n_visited: u64,
    /// Windows yielded more than once (each extra visit counted).
    pub n_duplicates: u64,
    /// Windows never yielded.
    pub n_missing: u64,
    /// Yielded references naming no window of the set (bad shard, local index or source).
    pub n_invalid: u64,
    /// Batch size of the share measurement.
    pub batch: u64,
    /// Full batches measured (a final partial batch is not).
    pub n_batches: u64,
    /// Largest deviation, over full batches and sources, of a source's share of the batch from
    /// its share of the epoch, in percentage points.
    pub max_share_deviation_pp: f64,
    /// Consecutive pairs whose two windows are of the same shard.
    pub same_shard_pairs: u64,
    /// `same_shard_pairs` over all consecutive pairs.
    pub same_shard_fraction: f64,
    /// The expected same-shard fraction of a uniformly random permutation of the windows:
    /// `Σ n_i (n_i − 1) / (N (N − 1))` over shards.
    pub same_shard_baseline: f64,
    /// Consecutive pairs whose two windows are of the same source, over all pairs.
    pub same_source_fraction: f64,
    /// The same for a uniformly random permutation.
    pub same_source_baseline: f64,
}

impl EpochCheck {
    /// Whether every window was visited exactly once and nothing else was yielded.
    pub fn exactly_once(&self) -> bool {
        self.n_duplicates == 0
            && self.n_missing == 0
            && self.n_invalid == 0
            && self.n_visited == self.n_windows
    }
}

#[derive(Default)]
struct Partial {
    visited: u64,
    duplicates: u64,
    invalid: u64,
    batches: u64,
    max_dev: f64,
    same_shard: u64,
    same_source: u64,
}

/// Enumerates the whole epoch of `order` (which must have been built from `shards`) on
/// `n_threads` threads, each a contiguous run of whole batches, and returns what it found.
/// Memory: one bit per window plus O(sources) per thread.
pub fn check_epoch(
    order: &EpochOrder,
    shards: &[ShardSpec],
    batch: u64,
    n_threads: usize,
) -> Result<EpochCheck, OrderError> {
    let digest = set_digest(shards);
    if digest != order.set_digest() {
        return Err(OrderError::SetMismatch {
            expected: hex(&order.set_digest()),
            found: hex(&digest),
        });
    }
    let batch = batch.max(1);
    let n = order.len();
    let mut offsets = Vec::with_capacity(shards.len());
    let mut acc = 0u64;
    for s in shards {
        offsets.push(acc);
        acc += s.n_windows;
    }
    let bitmap: Vec<AtomicU64> = (0..n.div_ceil(64)).map(|_| AtomicU64::new(0)).collect();
    let sources = order.source_windows();
    let mut slot_of = vec![u32::MAX; 1 << 16];
    for (slot, &(id, _)) in sources.iter().enumerate() {
        slot_of[id as usize] = slot as u32;
    }
    let shares: Vec<f64> = sources.iter().map(|&(_, c)| c as f64 / n as f64).collect();

    // Chunk boundaries on whole batches.
    let n_batches_total = n.div_ceil(batch);
    let n_threads = n_threads.max(1) as u64;
    let bounds: Vec<u64> = (0..=n_threads)
        .map(|t| (n_batches_total * t / n_threads * batch).min(n))
        .collect();

    let run = |start: u64, end: u64| -> Partial {
        let mut p = Partial::default();
        if start == end {
            return p;
        }
        let mut counts = vec![0u64; sources.len()];
        let mut in_batch = 0u64;
        // Start one early so the pair across the chunk boundary is counted once.
        let from = start.saturating_sub(1);
        let mut it = order.iter_range(from..end).expect("in range");
        let mut prev: Option<WindowRef> = if from < start { it.next() } else { None };
        for w in it {
            if let Some(q) = prev {
                p.same_shard += u64::from(q.shard == w.shard);
                p.same_source += u64::from(q.source == w.source);
            }
            prev = Some(w);
            p.visited += 1;
            let shard = w.shard as usize;
            let slot = slot_of[w.source as usize];
            if shard >= shards.len()
                || w.local >= shards[shard].n_windows
                || shards[shard].source != w.source
                || slot == u32::MAX
            {
                p.invalid += 1;
                continue;
            }
            let id = offsets[shard] + w.local;
            let bit = 1u64 << (id % 64);
            if bitmap[(id / 64) as usize].fetch_or(bit, Ordering::Relaxed) & bit != 0 {
                p.duplicates += 1;
            }
            counts[slot as usize] += 1;
            in_batch += 1;
            if in_batch == batch {
                for (c, &share) in counts.iter_mut().zip(&shares) {
                    let dev = (*c as f64 / batch as f64 - share).abs() * 100.0;
                    if dev > p.max_dev {
                        p.max_dev = dev;
                    }
                    *c = 0;
                }
                in_batch = 0;
                p.batches += 1;
            }
        }
        p
    };

    let partials: Vec<Partial> = std::thread::scope(|scope| {
        let handles: Vec<_> = bounds
            .windows(2)
            .map(|b| {
                let (s, e) = (b[0], b[1]);
                let run = &run;
                scope.spawn(move || run(s, e))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("check thread panicked"))
            .collect()
    });

    let mut total = Partial::default();
    for p in partials {
        total.visited += p.visited;
        total.duplicates += p.duplicates;
        total.invalid += p.invalid;
        total.batches += p.batches;
        total.max_dev = total.max_dev.max(p.max_dev);
        total.same_shard += p.same_shard;
        total.same_source += p.same_source;
    }
    let distinct: u64 = bitmap
        .iter()
        .map(|w| u64::from(w.load(Ordering::Relaxed).count_ones()))
        .sum();
    let pairs = n.saturating_sub(1).max(1) as f64;
    let denom = (n as f64) * (n.saturating_sub(1).max(1) as f64);
    let same_pair = |sizes: &mut dyn Iterator<Item = u64>| -> f64 {
        sizes
            .map(|c| c as f64 * c.saturating_sub(1) as f64)
            .sum::<f64>()
            / denom
    };
    Ok(EpochCheck {
        n_windows: n,
        n_visited: total.visited,
        n_duplicates: total.duplicates,
        n_missing: n - distinct,
        n_invalid: total.invalid,
        batch,
        n_batches: total.batches,
        max_share_deviation_pp: total.max_dev,
        same_shard_pairs: total.same_shard,
        same_shard_fraction: total.same_shard as f64 / pairs,
        same_shard_baseline: same_pair(&mut shards.iter().map(|s| s.n_windows)),
        same_source_fraction: total.same_source as f64 / pairs,
        same_source_baseline: same_pair(&mut sources.iter().map(|&(_, c)| c)),
    })
}
