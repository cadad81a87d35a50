//! How a distributed data loader reads a shard set (docs/train.md, "Scale-out"): rank `r` of
//! `R` streams its contiguous slice of the epoch order, checkpoints the reader's `Position` with
//! its own state and resumes from it. `cargo run -p wamdata-train --example rank_reader --
//! SHARDS RANK WORLD [N]` reads the first `N` windows (default 4) of the rank's slice and
//! prints where each comes from and the position to resume from.

use std::path::Path;
use std::sync::Arc;

use wamdata_shards::{Position, ReaderConfig, RemainderPolicy, ShardSet, WindowReader};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: rank_reader SHARDS RANK WORLD [N]".into());
    }
    let rank: u32 = args[2].parse()?;
    let world: u32 = args[3].parse()?;
    let n: usize = args.get(4).map_or(Ok(4), |s| s.parse())?;
    let set = Arc::new(ShardSet::open(Path::new(&args[1]))?);
    let cfg = ReaderConfig {
        seed: 0,  // the order's seed: the same on every rank
        epoch: 0, // the epoch: every rank advances it together
        threads: 2,
        prefetch: 4,
        // Equal step counts on every rank; `Uneven` reads every window instead.
        rank: Some((rank, world, RemainderPolicy::DropLast)),
    };
    let mut reader = WindowReader::new(set.clone(), cfg)?;
    println!(
        "rank {rank}/{world}: {} windows in this epoch's slice",
        reader.remaining()
    );
    for sample in reader.by_ref().take(n) {
        let s = sample?;
        let p = &s.window.provenance;
        // Hand `s.window` (uint8 frames, f32 actions/state/masks, language) to the model here;
        // normalise with the statistics in index.json, per (source, sub-dataset).
        println!(
            "  epoch index {}: {}/{} episode {} frame {}",
            s.index, p.source, p.sub_dataset, p.episode_id, p.start
        );
    }
    // Save this with the rank's checkpoint; the same record as `wamdata train` checkpoints.
    let pos: Position = reader.position();
    println!("  resume at {}", serde_json::to_string(&pos)?);
    drop(reader);
    let mut resumed = WindowReader::resume(set, cfg, &pos)?;
    if let Some(next) = resumed.next() {
        println!("  resumed: next epoch index {}", next?.index);
    }
    Ok(())
}
