//! `wamdata stats PATH [--by source|sub_dataset|embodiment] [--signals|--no-signals] [--json]`:
//! statistics of an episode manifest, a curated manifest, a mixture plan or a shard set (SPEC §8).
//!
//! What the directory holds is read from its `wamdata.json` (`kind`), or, without one, from the
//! file it holds (`index.json`, `plan.parquet`, `curated.parquet`, `episodes.parquet`, in that
//! order). Only the columns a report needs are decoded (`wamdata_manifests::projection`), row
//! groups in parallel; a shard set's report reads its index alone, never a shard file.
//! Per-slot action and state statistics and the slot-fill matrix need the per-episode signal
//! tables: they are read (in parallel) with `--signals`, skipped with `--no-signals`, and by
//! default read only for manifests of at most [`stats::SIGNALS_AUTO_LIMIT`] episodes. The JSON
//! schema (`wamdata.stats` version 1) is documented in docs/stats.md; the logic is
//! `wamdata_report::stats` (report/src/stats/).

use clap::{Args, ValueEnum};

use wamdata_report::stats::{self, GroupBy};

use crate::GlobalArgs;
use crate::output;
use crate::progress::Bar;

/// `wamdata stats` arguments.
#[derive(Debug, Args)]
pub(crate) struct StatsArgs {
    /// The artifact directory: an episode manifest, a curated manifest, a mixture plan or a shard
    /// set.
    #[arg(value_name = "PATH")]
    path: String,
    /// How rows are grouped in the tables and the JSON `groups`.
    #[arg(long, value_enum, default_value_t = GroupByArg::Source)]
    by: GroupByArg,
    /// Read every per-episode signal table (slot fill, per-slot statistics), whatever the size.
    #[arg(long, conflicts_with = "no_signals")]
    signals: bool,
    /// Never read the signal tables.
    #[arg(long)]
    no_signals: bool,
    /// Frames per clip (T) for the clip-window counts of a curated manifest.
    #[arg(long, value_name = "T")]
    clip_frames: Option<u32>,
    /// Stride between clip frames on the target-fps grid.
    #[arg(long, value_name = "N")]
    video_stride: Option<u32>,
    /// Stride between window starts.
    #[arg(long, value_name = "N")]
    window_stride: Option<u32>,
    /// Action steps per chunk (H); must fit inside the clip's span.
    #[arg(long, value_name = "H")]
    action_horizon: Option<u32>,
}

/// The `--by` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum GroupByArg {
    /// One group per source.
    Source,
    /// One group per (source, sub-dataset).
    #[value(name = "sub_dataset", alias = "sub-dataset")]
    SubDataset,
    /// One group per embodiment.
    Embodiment,
}

pub(crate) fn run(args: StatsArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let by = match args.by {
        GroupByArg::Source => GroupBy::Source,
        GroupByArg::SubDataset => GroupBy::SubDataset,
        GroupByArg::Embodiment => GroupBy::Embodiment,
    };
    let signals = if args.signals {
        stats::SignalsPolicy::Always
    } else if args.no_signals {
        stats::SignalsPolicy::Never
    } else {
        stats::SignalsPolicy::Auto
    };
    let mut geometry = wamdata_manifests::clip::ClipGeometry::default();
    if let Some(t) = args.clip_frames {
        geometry.frames = t;
    }
    if let Some(s) = args.video_stride {
        geometry.video_stride = s;
    }
    if let Some(w) = args.window_stride {
        geometry.window_stride = w;
    }
    if let Some(h) = args.action_horizon {
        geometry.action_horizon = h;
    }
    geometry
        .validate()
        .map_err(|e| anyhow::anyhow!("invalid clip geometry: {e}"))?;
    let options = stats::Options {
        by,
        signals,
        geometry,
    };
    let report = stats::collect(&args.path, &options, &Bar::new(global.quiet))?;
    if global.json {
        return output::print_json(&report);
    }
    output::print(&stats::render(&report))?;
    Ok(())
}
