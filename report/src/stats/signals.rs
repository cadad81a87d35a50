//! The per-episode signal tables (`signals/<episode>.parquet`): which of the 80 slots each
//! embodiment's action and state masks fill, and per-slot statistics (count, mean, std, min, max,
//! q01, q99) of the valid values with the mergeable accumulators of
//! `wamdata_manifests::stats`.
//!
//! Only `action`, `action_mask`, `state` and `state_mask` are decoded. Episodes are read in
//! parallel (rayon) in chunks of [`CHUNK`]; each chunk's per-episode accumulators are merged in
//! episode order (the table's order, sorted by id), so the figures do not depend on the thread
//! count, and memory holds one chunk of per-episode accumulators at a time.

use std::collections::BTreeMap;

use rayon::prelude::*;
use wamdata_manifests::action_space::{ACTION_DIM, Block, Part, slots};
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_manifests::projection::{ProjectedBatch, ProjectedReader};
use wamdata_manifests::signals::SIGNALS_TABLE;
use wamdata_manifests::stats::{StatsAccumulator, StatsConfig};
use wamdata_manifests::store::Location;

use super::Options;
use super::cells::{CellKey, GroupKey, group_key};
use super::report::{Fill, SignalGroupStats, SignalSection, SignalStatus, SlotFill};

/// Episodes read in parallel before their accumulators are merged.
const CHUNK: usize = 256;

/// One episode's signal table and its cell.
pub(super) struct SignalJob<'a> {
    /// `signals_uri`, relative to the manifest directory.
    pub(super) uri: &'a str,
    /// (source, sub-dataset, embodiment).
    pub(super) cell: CellKey<'a>,
}

/// Per-slot accumulators of one vector (action or state).
#[derive(Clone)]
struct VectorAcc {
    /// Frames on which each slot is valid.
    filled: [u64; ACTION_DIM],
    /// One single-channel accumulator per slot, created with the slot's first valid value.
    stats: Vec<Option<StatsAccumulator>>,
}

impl VectorAcc {
    fn new() -> VectorAcc {
        VectorAcc {
            filled: [0; ACTION_DIM],
            stats: vec![None; ACTION_DIM],
        }
    }

    fn merge(&mut self, o: &VectorAcc) -> anyhow::Result<()> {
        for s in 0..ACTION_DIM {
            self.filled[s] += o.filled[s];
            match (&mut self.stats[s], &o.stats[s]) {
                (Some(a), Some(b)) => a.merge(b)?,
                (a @ None, Some(b)) => *a = Some(b.clone()),
                (_, None) => {}
            }
        }
        Ok(())
    }
}

/// What one episode's table holds.
struct EpisodeSignals {
    frames: u64,
    action: VectorAcc,
    state: VectorAcc,
}

fn read_episode(dir: &Location, uri: &str, config: StatsConfig) -> anyhow::Result<EpisodeSignals> {
    let loc = dir.join(uri)?;
    let bytes = loc.read()?;
    let file = loc.uri();
    let reader = ProjectedReader::open(
        bytes,
        SIGNALS_TABLE,
        file,
        &["action", "action_mask", "state", "state_mask"],
    )?;
    let mut out = EpisodeSignals {
        frames: 0,
        action: VectorAcc::new(),
        state: VectorAcc::new(),
    };
    for batch in reader.read_all()? {
        let b = ProjectedBatch::new(&batch, file);
        out.frames += b.num_rows() as u64;
        for (values, mask, acc) in [
            ("action", "action_mask", &mut out.action),
            ("state", "state_mask", &mut out.state),
        ] {
            let v = b.fixed_f32(values, ACTION_DIM)?;
            let m = b.fixed_bool(mask, ACTION_DIM)?;
            for row in 0..b.num_rows() {
                for s in 0..ACTION_DIM {
                    let i = row * ACTION_DIM + s;
                    if !m.value(i) {
                        continue;
                    }
                    let x = f64::from(v.value(i));
                    acc.filled[s] += 1;
                    acc.stats[s]
                        .get_or_insert_with(|| StatsAccumulator::new(vec![s], config))
                        .push(&[x])
                        .map_err(|e| {
                            anyhow::anyhow!("{file}: {values} slot {s} of frame {row}: {e}")
                        })?;
                }
            }
        }
    }
    Ok(out)
}

/// Fill counts of one embodiment.
struct FillAcc {
    episodes: u64,
    frames: u64,
    action: [u64; ACTION_DIM],
    state: [u64; ACTION_DIM],
}

/// Reads every job's signal table and returns the section.
pub(super) fn collect(
    dir: &Location,
    jobs: &[SignalJob<'_>],
    options: &Options,
    bar: &dyn Progress,
) -> anyhow::Result<SignalSection> {
    let config = StatsConfig::default();
    bar.start(Phase::new("signals", "episodes", jobs.len() as u64));
    let mut fill: BTreeMap<&str, FillAcc> = BTreeMap::new();
    let mut groups: BTreeMap<GroupKey, (VectorAcc, VectorAcc)> = BTreeMap::new();
    let mut frames = 0u64;
    for chunk in jobs.chunks(CHUNK) {
        let read: Vec<EpisodeSignals> = chunk
            .par_iter()
            .map(|j| {
                let r = read_episode(dir, j.uri, config);
                bar.advance(1);
                r
            })
            .collect::<anyhow::Result<_>>()?;
        for (job, ep) in chunk.iter().zip(read) {
            frames += ep.frames;
            let f = fill.entry(job.cell.2).or_insert(FillAcc {
                episodes: 0,
                frames: 0,
                action: [0; ACTION_DIM],
                state: [0; ACTION_DIM],
            });
            f.episodes += 1;
            f.frames += ep.frames;
            for s in 0..ACTION_DIM {
                f.action[s] += ep.action.filled[s];
                f.state[s] += ep.state.filled[s];
            }
            let g = groups
                .entry(group_key(options.by, job.cell))
                .or_insert_with(|| (VectorAcc::new(), VectorAcc::new()));
            g.0.merge(&ep.action)?;
            g.1.merge(&ep.state)?;
        }
    }
    bar.finish();
    let slot_fill = fill
        .into_iter()
        .map(|(emb, f)| SlotFill {
            embodiment: emb.to_string(),
            episodes: f.episodes,
            frames: f.frames,
            action: fill_of(&f.action, f.frames),
            state: fill_of(&f.state, f.frames),
        })
        .collect();
    let stats = groups
        .into_iter()
        .map(|(key, (action, state))| SignalGroupStats {
            source: key.0,
            sub_dataset: key.1,
            embodiment: key.2,
            action: finish(&action),
            state: finish(&state),
        })
        .collect();
    Ok(SignalSection {
        status: SignalStatus::Computed,
        note: String::new(),
        episodes: jobs.len() as u64,
        frames,
        config,
        slot_fill,
        stats,
    })
}

fn finish(acc: &VectorAcc) -> Vec<wamdata_manifests::stats::SlotStats> {
    acc.stats
        .iter()
        .flatten()
        .flat_map(StatsAccumulator::finish)
        .collect()
}

/// Inclusive ranges of the slots `pick` selects: `34-43,68`.
pub(super) fn ranges(pick: impl Fn(usize) -> bool) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut s = 0;
    while s < ACTION_DIM {
        if !pick(s) {
            s += 1;
            continue;
        }
        let start = s;
        while s + 1 < ACTION_DIM && pick(s + 1) {
            s += 1;
        }
        out.push(if start == s {
            start.to_string()
        } else {
            format!("{start}-{s}")
        });
        s += 1;
    }
    out.join(",")
}

/// The compact fill of one mask from per-slot valid-frame counts over `frames` frames.
fn fill_of(filled: &[u64; ACTION_DIM], frames: u64) -> Fill {
    let table = slots();
    let mut parts: Vec<String> = Vec::new();
    let mut by_part: BTreeMap<(Block, Part), (usize, usize)> = BTreeMap::new();
    for slot in &table {
        let e = by_part.entry((slot.block, slot.part)).or_default();
        e.1 += 1;
        if filled[slot.index] > 0 {
            e.0 += 1;
        }
    }
    for ((block, part), (n, of)) in by_part {
        if n == 0 {
            continue;
        }
        let name = if block == Block::Reserved {
            "reserved".to_string()
        } else {
            format!("{}.{}", block.short_name(), part.name())
        };
        parts.push(if n == of {
            name
        } else {
            format!("{name} {n}/{of}")
        });
    }
    Fill {
        count: filled.iter().filter(|&&n| n > 0).count() as u64,
        slots: ranges(|s| filled[s] > 0),
        parts,
        partial: ranges(|s| filled[s] > 0 && filled[s] < frames),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compact_ranges_and_parts() {
        assert_eq!(ranges(|s| (34..44).contains(&s) || s == 68), "34-43,68");
        assert_eq!(ranges(|_| false), "");
        let mut filled = [0u64; ACTION_DIM];
        for f in &mut filled[34..44] {
            *f = 10;
        }
        for f in &mut filled[44..50] {
            *f = 4;
        }
        filled[68] = 10;
        let fill = fill_of(&filled, 10);
        assert_eq!(fill.count, 17);
        assert_eq!(fill.slots, "34-49,68");
        assert_eq!(
            fill.parts,
            [
                "right.position",
                "right.rotation",
                "right.gripper",
                "right.hand 6/24",
                "reserved 1/12"
            ]
        );
        assert_eq!(fill.partial, "44-49");
    }
}
