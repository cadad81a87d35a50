//! `wamdata shard verify`: every checksum of a shard set, and optionally a full epoch of the
//! order proving every window appears exactly once.

use std::io::Read;
use std::path::Path;

use serde::Serialize;

use crate::error::{ErrorKind, ShardError};
use crate::index::{INDEX_PARQUET, compute_set_digest};
use crate::order::{EpochCheck, check_epoch};
use crate::reader::{ShardSet, read_index};

/// One problem found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// The file (relative to the shard set).
    pub file: String,
    /// What is wrong with it.
    pub message: String,
}

/// The exactly-once check of one epoch, with the episode-clustering figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OrderReport {
    /// Seed and epoch checked.
    pub seed: u64,
    /// Epoch checked.
    pub epoch: u64,
    /// The epoch check (exactly once, batch shares, same-shard and same-source pairs).
    pub check: EpochCheckReport,
    /// Fraction of consecutive pairs from the same episode.
    pub same_episode_fraction: f64,
    /// The same for a uniformly random permutation: Σ wₑ(wₑ − 1) / (N(N − 1)).
    pub same_episode_baseline: f64,
}

/// [`EpochCheck`] in a serialisable form.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpochCheckReport {
    /// Windows in the set.
    pub n_windows: u64,
    /// Windows visited.
    pub n_visited: u64,
    /// Visited more than once.
    pub n_duplicates: u64,
    /// Never visited.
    pub n_missing: u64,
    /// Pointing outside the set.
    pub n_invalid: u64,
    /// Batch size of the share figure.
    pub batch: u64,
    /// Full batches.
    pub n_batches: u64,
    /// Largest per-batch deviation of a source's share from its global share, points.
    pub max_share_deviation_pp: f64,
    /// Consecutive pairs from the same shard, fraction.
    pub same_shard_fraction: f64,
    /// Its uniform-random baseline.
    pub same_shard_baseline: f64,
    /// Consecutive pairs from the same source, fraction.
    pub same_source_fraction: f64,
    /// Its uniform-random baseline.
    pub same_source_baseline: f64,
}

impl From<&EpochCheck> for EpochCheckReport {
    fn from(c: &EpochCheck) -> Self {
        EpochCheckReport {
            n_windows: c.n_windows,
            n_visited: c.n_visited,
            n_duplicates: c.n_duplicates,
            n_missing: c.n_missing,
            n_invalid: c.n_invalid,
            batch: c.batch,
            n_batches: c.n_batches,
            max_share_deviation_pp: c.max_share_deviation_pp,
            same_shard_fraction: c.same_shard_fraction,
            same_shard_baseline: c.same_shard_baseline,
            same_source_fraction: c.same_source_fraction,
            same_source_baseline: c.same_source_baseline,
        }
    }
}

/// What `verify` found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerifyReport {
    /// Shard files checked.
    pub n_shards: u64,
    /// Bytes hashed.
    pub bytes_checked: u64,
    /// Windows in the set.
    pub n_windows: u64,
    /// Every problem (empty when the set is sound).
    pub problems: Vec<Problem>,
    /// The epoch check, with `--order`.
    pub order: Option<OrderReport>,
}

impl VerifyReport {
    /// Whether every check passed.
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
            && self.order.as_ref().is_none_or(|o| {
                o.check.n_duplicates == 0
                    && o.check.n_missing == 0
                    && o.check.n_invalid == 0
                    && o.check.n_visited == o.check.n_windows
            })
    }
}

fn hash_file(path: &Path) -> std::io::Result<(u64, String)> {
    let mut f = std::fs::File::open(path)?;
    let mut h = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    Ok((n, h.finalize().to_hex().to_string()))
}

/// Verifies the shard set at `root`: the segment table's and every shard's size and BLAKE3
/// against `index.json`, and the set digest. With `order = Some((seed, epoch, batch,
/// threads))`, also enumerates that epoch of the order. An unreadable `index.json` is an error;
/// everything else found is a [`Problem`].
pub fn verify(
    root: &Path,
    order: Option<(u64, u64, u64, usize)>,
) -> Result<VerifyReport, ShardError> {
    let index = read_index(root)?;
    let mut problems = Vec::new();
    let mut bytes_checked = 0;
    let mut check = |file: &str, bytes: u64, blake: &str, problems: &mut Vec<Problem>| {
        let p = root.join(file);
        match hash_file(&p) {
            Err(e) => problems.push(Problem {
                file: file.to_string(),
                message: format!("cannot read: {e}"),
            }),
            Ok((n, d)) => {
                bytes_checked += n;
                if n < bytes {
                    problems.push(Problem {
                        file: file.to_string(),
                        message: format!("truncated: {n} bytes, index.json records {bytes}"),
                    });
                } else if n > bytes {
                    problems.push(Problem {
                        file: file.to_string(),
                        message: format!("{n} bytes, index.json records {bytes} (appended to?)"),
                    });
                } else if d != blake {
                    problems.push(Problem {
                        file: file.to_string(),
                        message: format!(
                            "checksum mismatch: BLAKE3 {d}, index.json records {blake} (corrupted)"
                        ),
                    });
                }
            }
        }
    };
    check(
        INDEX_PARQUET,
        index.segments.bytes,
        &index.segments.blake3,
        &mut problems,
    );
    for s in &index.shards {
        check(&s.file, s.bytes, &s.blake3, &mut problems);
    }
    let digest = compute_set_digest(&index.shards, &index.segments);
    if digest != index.set_digest {
        problems.push(Problem {
            file: crate::index::INDEX_JSON.into(),
            message: format!(
                "set_digest {} does not match its shards ({digest})",
                index.set_digest
            ),
        });
    }
    let mut report = VerifyReport {
        n_shards: index.shards.len() as u64,
        bytes_checked,
        n_windows: index.n_windows,
        problems,
        order: None,
    };
    if let Some((seed, epoch, batch, threads)) = order {
        if !report.problems.is_empty() {
            return Ok(report);
        }
        let set = ShardSet::open(root)?;
        let ord = set.order(seed, epoch)?;
        let specs = set.shard_specs();
        let c = check_epoch(&ord, &specs, batch.max(1), threads.max(1)).map_err(|e| {
            ShardError::caused(
                root.display().to_string(),
                ErrorKind::Order,
                "cannot enumerate the epoch",
                e,
            )
        })?;
        // Episode clustering: consecutive windows from the same episode.
        let mut ep_of_row: Vec<u32> = Vec::with_capacity(set.segments().len());
        let mut ids: std::collections::BTreeMap<&str, u32> = Default::default();
        for r in set.segments() {
            let n = ids.len() as u32;
            ep_of_row.push(*ids.entry(r.episode_id.as_str()).or_insert(n));
        }
        let mut per_ep = vec![0u64; ids.len()];
        for (row, r) in set.segments().iter().enumerate() {
            per_ep[ep_of_row[row] as usize] += r.n_windows;
        }
        let mut same = 0u64;
        let mut prev: Option<u32> = None;
        let iter = ord.iter_from(0).map_err(|e| {
            ShardError::caused(
                root.display().to_string(),
                ErrorKind::Order,
                "cannot enumerate the epoch",
                e,
            )
        })?;
        for w in iter {
            let (row, _) = set.locate(w)?;
            let e = ep_of_row[row];
            if prev == Some(e) {
                same += 1;
            }
            prev = Some(e);
        }
        let n = index.n_windows as f64;
        let pairs = (n - 1.0).max(1.0);
        let baseline = if n > 1.0 {
            per_ep
                .iter()
                .map(|&w| w as f64 * (w as f64 - 1.0))
                .sum::<f64>()
                / (n * (n - 1.0))
        } else {
            0.0
        };
        report.order = Some(OrderReport {
            seed,
            epoch,
            check: EpochCheckReport::from(&c),
            same_episode_fraction: same as f64 / pairs,
            same_episode_baseline: baseline,
        });
    }
    Ok(report)
}
