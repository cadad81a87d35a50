//! The report of `wamdata stats`, serialised as its `--json` output: format `wamdata.stats`,
//! version [`STATS_FORMAT_VERSION`] (docs/stats.md documents every key). Every key is always
//! present: a section an artifact kind does not have is `null`, a list it does not fill is empty.
//! A change of this key structure bumps the version (the e2e test holds a snapshot of it).

use std::collections::BTreeMap;

use serde::Serialize;
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::stats::{SlotStats, StatsConfig};

/// The `format` value.
pub(crate) const STATS_FORMAT: &str = "wamdata.stats";
/// The version of the key structure below.
pub(crate) const STATS_FORMAT_VERSION: u32 = 1;

#[cfg(test)]
mod tests {
    use super::Dist;

    #[test]
    fn dist_matches_numpy_linear_quantiles() {
        // numpy: np.median([5, 1, 4, 2, 3, 10]) = 3.5; np.quantile(..., 0.95) = 8.75
        let d = Dist::of(vec![5.0, 1.0, 4.0, 2.0, 3.0, 10.0]);
        assert_eq!((d.median, d.p95, d.min, d.max), (3.5, 8.75, 1.0, 10.0));
        assert!((d.mean - 25.0 / 6.0).abs() < 1e-12);
        let one = Dist::of(vec![7.0]);
        assert_eq!((one.median, one.p95, one.mean), (7.0, 7.0, 7.0));
        assert_eq!(Dist::of(vec![]).max, 0.0);
    }
}

/// What the input directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum InputKind {
    /// An episode manifest (`episodes.parquet`, `signals/`).
    Episodes,
    /// A curated manifest (`curated.parquet`).
    Curated,
    /// A mixture plan (`plan.parquet`, `plan.json`).
    Plan,
    /// A shard set (`index.json`, `index.parquet`, `shards/`).
    Shards,
}

impl InputKind {
    /// The words used in the human output.
    pub(crate) fn title(self) -> &'static str {
        match self {
            InputKind::Episodes => "episode manifest",
            InputKind::Curated => "curated manifest",
            InputKind::Plan => "mixture plan",
            InputKind::Shards => "shard set",
        }
    }
}

/// The grouping of the report's `groups`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupBy {
    /// One group per source.
    Source,
    /// One group per (source, sub-dataset).
    SubDataset,
    /// One group per embodiment.
    Embodiment,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct StatsReport {
    /// Always [`STATS_FORMAT`].
    pub(crate) format: &'static str,
    /// [`STATS_FORMAT_VERSION`].
    pub(crate) format_version: u32,
    /// What was read.
    pub(crate) kind: InputKind,
    /// The directory as given.
    pub(crate) input: String,
    /// The grouping of `groups`.
    pub(crate) by: GroupBy,
    /// The clip geometry of the window counts (curated: the one asked for; plan: the plan's);
    /// `null` for episode manifests.
    pub(crate) geometry: Option<ClipGeometry>,
    /// Everything together (its key fields are `null`).
    pub(crate) total: GroupStats,
    /// One per group, sorted by key.
    pub(crate) groups: Vec<GroupStats>,
    /// Episodes refused at ingest (`rejects.parquet` of an episode manifest); `null` for other
    /// kinds.
    pub(crate) rejects: Option<Rejects>,
    /// The plan's own totals (`plan.json`); `null` for other kinds.
    pub(crate) plan: Option<PlanTotals>,
    /// The shard set's index totals, canvas, codec and digests (`index.json`); `null` for other
    /// kinds.
    pub(crate) shards: Option<ShardSetInfo>,
    /// The per-episode signal tables: slot fill and per-slot statistics.
    pub(crate) signals: SignalSection,
}

/// Statistics of one group (or of everything).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct GroupStats {
    /// The group's source (`by` = source or sub_dataset).
    pub(crate) source: Option<String>,
    /// The group's sub-dataset (`by` = sub_dataset).
    pub(crate) sub_dataset: Option<String>,
    /// The group's embodiment (`by` = embodiment).
    pub(crate) embodiment: Option<String>,
    /// Episodes (plan: selected episodes).
    pub(crate) episodes: u64,
    /// Frames: episodes and curated, every input frame; plan, the selected kept frames.
    pub(crate) frames: Counts<u64>,
    /// Hours: frames / fps, summed per episode.
    pub(crate) hours: Counts<f64>,
    /// Distinct frame rates.
    pub(crate) fps: Counts<Vec<f64>>,
    /// Episode length (plan: kept frames per selected episode).
    pub(crate) length: Length,
    /// Cameras, codecs and language (episode manifests; `null` otherwise).
    pub(crate) media: Option<Media>,
    /// Outcomes and removals (curated manifests; `null` otherwise).
    pub(crate) curation: Option<Curation>,
    /// Clip windows (curated manifests, plans and shard sets; `null` for episode manifests).
    pub(crate) windows: Option<Windows>,
    /// Bytes stored (shard sets; `null` otherwise).
    pub(crate) storage: Option<Storage>,
}

/// What a group's segments take in a shard set.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Storage {
    /// Distinct shard files holding the group's segments.
    pub(crate) shards: u64,
    /// Bytes of its segment blocks (frame table, encoded frames, signal arrays).
    pub(crate) bytes: u64,
    /// `bytes` per stored frame.
    pub(crate) bytes_per_frame: f64,
    /// Bytes of the encoded canvas frames alone.
    pub(crate) frame_bytes: u64,
    /// `frame_bytes` per stored frame.
    pub(crate) frame_bytes_per_frame: f64,
    /// Segments per canvas layout (`single`, `head_wrists`).
    pub(crate) layouts: BTreeMap<String, u64>,
}

/// A shard set's own record, from `index.json`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ShardSetInfo {
    /// `format_version` of the shard set (`wamdata.shards`).
    pub(crate) format_version: u32,
    /// Shard files.
    pub(crate) n_shards: u64,
    /// Bytes of all shard files (headers included): index.json `shard_bytes`.
    pub(crate) shard_bytes: u64,
    /// `shard_bytes` per stored frame (as `wamdata shard` reports it).
    pub(crate) bytes_per_frame: f64,
    /// Rows of `index.parquet`.
    pub(crate) index_rows: u64,
    /// The frame encoding (index.json `frame_codec`).
    pub(crate) frame_codec: serde_json::Value,
    /// Phases of the storage order.
    pub(crate) frame_phases: u32,
    /// The canvas: size, fit and every layout's rectangles (index.json `canvas`).
    pub(crate) canvas: serde_json::Value,
    /// Datasets (source, sub-dataset) with normalisation statistics in index.json.
    pub(crate) stats_datasets: u64,
    /// The digest of the whole set (index.json `set_digest`).
    pub(crate) set_digest: String,
    /// The epoch order's digest (index.json `order.set_digest`, what a `Position` carries).
    pub(crate) order_digest: String,
}

/// A value at the native and at the target frame rate.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Counts<T> {
    /// At the recording's rate; `null` where the table does not carry it (curated, plan).
    pub(crate) native: Option<T>,
    /// At the recipe's target rate (the grid every later stage indexes).
    pub(crate) target: T,
}

/// Episode length on the target-fps grid, in frames and in seconds.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Length {
    /// Frames.
    pub(crate) frames: Dist,
    /// Seconds (frames / target fps).
    pub(crate) seconds: Dist,
}

/// A distribution: mean and linear-interpolated quantiles (numpy's default); zeros when empty.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub(crate) struct Dist {
    /// Mean.
    pub(crate) mean: f64,
    /// Median.
    pub(crate) median: f64,
    /// 95th percentile.
    pub(crate) p95: f64,
    /// Minimum.
    pub(crate) min: f64,
    /// Maximum.
    pub(crate) max: f64,
}

impl Dist {
    /// The distribution of `values`, in O(n): the quantiles' order statistics are selected, not
    /// sorted for (2,000,000 lengths per group).
    pub(crate) fn of(mut values: Vec<f64>) -> Dist {
        if values.is_empty() {
            return Dist::default();
        }
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let (min, max) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let mut q = |p: f64| {
            // numpy's linear interpolation between the order statistics at ⌊h⌋ and ⌊h⌋ + 1.
            let h = (n - 1) as f64 * p;
            let lo = h.floor() as usize;
            let (_, &mut x_lo, rest) = values.select_nth_unstable_by(lo, f64::total_cmp);
            let x_hi = rest.iter().copied().fold(f64::INFINITY, f64::min);
            if lo + 1 >= n {
                x_lo
            } else {
                x_lo + (h - lo as f64) * (x_hi - x_lo)
            }
        };
        let median = q(0.5);
        let p95 = q(0.95);
        Dist {
            mean,
            median,
            p95,
            min,
            max,
        }
    }
}

/// Cameras, codecs and language of an episode manifest.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Media {
    /// Episodes with a camera of each role (`head`, `left_wrist`, `right_wrist`, `other`).
    pub(crate) cameras: BTreeMap<String, u64>,
    /// Camera streams over all episodes.
    pub(crate) camera_streams: u64,
    /// Camera streams per resolution (`640x480`).
    pub(crate) resolutions: BTreeMap<String, u64>,
    /// Camera streams per codec (`h264`, `av1`, `jpeg`).
    pub(crate) codecs: BTreeMap<String, u64>,
    /// Language instructions.
    pub(crate) language: Language,
}

/// Language instructions of a group.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Language {
    /// Distinct non-empty instructions (exact string equality).
    pub(crate) unique: u64,
    /// Episodes whose instruction is empty or only whitespace.
    pub(crate) empty: u64,
}

/// Outcomes and removals of a curated manifest.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Curation {
    /// Episodes kept whole.
    pub(crate) kept: u64,
    /// Episodes trimmed.
    pub(crate) trimmed: u64,
    /// Episodes dropped.
    pub(crate) dropped: u64,
    /// Frames kept (in segments).
    pub(crate) kept_frames: u64,
    /// Hours kept.
    pub(crate) kept_hours: f64,
    /// Frames not kept (trimmed away or in dropped episodes), each counted once.
    pub(crate) removed_frames: u64,
    /// Hours not kept.
    pub(crate) removed_hours: f64,
    /// Kept segments.
    pub(crate) segments: u64,
    /// Kept frames per episode that is not dropped.
    pub(crate) kept_length: Dist,
    /// Per reason: `removed` (ranges cut from trimmed episodes) and `dropped` (whole episodes),
    /// sorted by kind, then reason code.
    pub(crate) reasons: Vec<ReasonStats>,
}

/// What one reason removed.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ReasonStats {
    /// The reason code (`signal.idle_head`).
    pub(crate) reason: String,
    /// `removed` (a range of a trimmed episode) or `dropped` (a whole episode).
    pub(crate) kind: &'static str,
    /// Episodes it applies to.
    pub(crate) episodes: u64,
    /// Ranges (`dropped`: the episodes).
    pub(crate) ranges: u64,
    /// Frames: the union of the reason's ranges per episode (`dropped`: every frame of the
    /// episode). A frame two rules removed counts under both.
    pub(crate) frames: u64,
    /// Hours of those frames.
    pub(crate) hours: f64,
}

/// Clip windows under the report's geometry.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Windows {
    /// Kept segments.
    pub(crate) segments: u64,
    /// Clip windows (samples per epoch).
    pub(crate) windows: u64,
    /// Segments shorter than one window span (no window).
    pub(crate) short_segments: u64,
    /// Kept frames in those segments.
    pub(crate) short_segment_frames: u64,
    /// Share of all windows of the report, percent.
    pub(crate) window_share_pct: f64,
    /// Share of all frames of the report, percent (plans: the realised frame share).
    pub(crate) frame_share_pct: f64,
}

/// Episodes refused at ingest: they never reach the episode table.
#[derive(Debug, Clone, Default, Serialize)]
pub(crate) struct Rejects {
    /// Rejected episodes.
    pub(crate) episodes: u64,
    /// Per source.
    pub(crate) by_source: BTreeMap<String, u64>,
    /// Per reason code (`ingest.truncated_file`).
    pub(crate) by_reason: BTreeMap<String, u64>,
}

/// The plan's own totals, from `plan.json`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct PlanTotals {
    /// The recipe's name.
    pub(crate) recipe: String,
    /// The total frame budget the recipe resolved to.
    pub(crate) total_budget_frames: f64,
    /// Episodes selected.
    pub(crate) sampled_episodes: u64,
    /// Frames selected.
    pub(crate) sampled_frames: u64,
    /// Windows selected.
    pub(crate) sampled_windows: u64,
    /// The planner's adjustments.
    pub(crate) warnings: Vec<String>,
}

/// Whether the signal tables were read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum SignalStatus {
    /// Read: `slot_fill` and `stats` are filled.
    Computed,
    /// Not read (`--no-signals`, or more episodes than the automatic limit without `--signals`).
    Skipped,
    /// The artifact has no signal tables (curated manifests, plans).
    NotApplicable,
}

/// The per-episode signal tables.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SignalSection {
    /// Whether they were read.
    pub(crate) status: SignalStatus,
    /// Why not, or how to get them.
    pub(crate) note: String,
    /// Signal tables read.
    pub(crate) episodes: u64,
    /// Frames read.
    pub(crate) frames: u64,
    /// The accumulator settings of `stats` (quantiles exact up to `exact_limit` values per slot).
    pub(crate) config: StatsConfig,
    /// Per embodiment, sorted: which slots its action and state masks fill.
    pub(crate) slot_fill: Vec<SlotFill>,
    /// Per group of `by`, sorted: per-slot statistics of the valid (unmasked) values.
    pub(crate) stats: Vec<SignalGroupStats>,
}

/// The slots one embodiment fills.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SlotFill {
    /// The embodiment.
    pub(crate) embodiment: String,
    /// Its episodes read.
    pub(crate) episodes: u64,
    /// Their frames.
    pub(crate) frames: u64,
    /// The action mask.
    pub(crate) action: Fill,
    /// The state mask.
    pub(crate) state: Fill,
}

/// Slots of one mask, compactly.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Fill {
    /// Slots valid on at least one frame.
    pub(crate) count: u64,
    /// Those slots as inclusive ranges, `34-43,68-69` (empty when none).
    pub(crate) slots: String,
    /// The parts they belong to, `right.position`, `right.hand 12/24` where a part is filled
    /// partly.
    pub(crate) parts: Vec<String>,
    /// Slots valid on some frames but not all, as ranges (empty when none).
    pub(crate) partial: String,
}

/// Per-slot statistics of one group.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SignalGroupStats {
    /// As in [`GroupStats`].
    pub(crate) source: Option<String>,
    /// As in [`GroupStats`].
    pub(crate) sub_dataset: Option<String>,
    /// As in [`GroupStats`].
    pub(crate) embodiment: Option<String>,
    /// Action slots with at least one valid value, by slot.
    pub(crate) action: Vec<SlotStats>,
    /// State slots with at least one valid value, by slot.
    pub(crate) state: Vec<SlotStats>,
}

impl SignalSection {
    /// A section without statistics.
    pub(crate) fn empty(status: SignalStatus, note: String) -> SignalSection {
        SignalSection {
            status,
            note,
            episodes: 0,
            frames: 0,
            config: StatsConfig::default(),
            slot_fill: vec![],
            stats: vec![],
        }
    }
}
