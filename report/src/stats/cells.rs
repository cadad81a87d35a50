//! Aggregation per cell — one (source, sub-dataset, embodiment) — and the merge of cells into
//! the report's groups and total. Collectors fill one map of cells per row group (in parallel)
//! and merge the maps in row-group order, so sums are added in the same order on every run.
//! Strings are borrowed from the decoded columns; they become owned only in the report.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

use super::report::{
    Counts, Curation, Dist, GroupBy, GroupStats, Language, Length, Media, ReasonStats, Storage,
    Windows,
};

/// (source, sub-dataset, embodiment).
pub(super) type CellKey<'a> = (&'a str, &'a str, &'a str);

/// The cells of a table (or of one row group of it).
pub(super) type Cells<'a> = HashMap<CellKey<'a>, Cell<'a>, FastHash>;

/// The Fx hash (rustc's): one multiply per word. The keys hashed per row here (cell keys,
/// instructions) come from the manifest, not from an adversary, and SipHash made hashing the
/// largest cost of a 2,000,000-row report.
pub(super) type FastHash = BuildHasherDefault<FxHasher>;

/// See [`FastHash`].
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct FxHasher(u64);

impl FxHasher {
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            let mut w = [0u8; 8];
            w.copy_from_slice(c);
            self.add(u64::from_le_bytes(w));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut w = [0u8; 8];
            w[..rest.len()].copy_from_slice(rest);
            self.add(u64::from_le_bytes(w));
        }
    }
    fn write_u8(&mut self, i: u8) {
        self.add(u64::from(i));
    }
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// A group's key: the parts of a [`CellKey`] its `by` keeps.
pub(super) type GroupKey = (Option<String>, Option<String>, Option<String>);

/// The group key of a cell under `by`.
pub(super) fn group_key(by: GroupBy, (source, sub, emb): CellKey<'_>) -> GroupKey {
    match by {
        GroupBy::Source => (Some(source.to_string()), None, None),
        GroupBy::SubDataset => (Some(source.to_string()), Some(sub.to_string()), None),
        GroupBy::Embodiment => (None, None, Some(emb.to_string())),
    }
}

/// Everything counted for one cell.
#[derive(Debug, Default)]
pub(super) struct Cell<'a> {
    pub(super) episodes: u64,
    /// Whether the table carries native frame counts (episode manifests).
    pub(super) has_native: bool,
    pub(super) native_frames: u64,
    pub(super) native_hours: f64,
    pub(super) target_frames: u64,
    pub(super) target_hours: f64,
    pub(super) native_fps: BTreeSet<u64>,
    pub(super) target_fps: BTreeSet<u64>,
    /// Episode lengths in target frames.
    pub(super) lengths: Vec<f64>,
    /// The same in seconds.
    pub(super) seconds: Vec<f64>,
    pub(super) media: Option<MediaAcc<'a>>,
    pub(super) curation: Option<CurationAcc<'a>>,
    pub(super) windows: Option<WindowsAcc>,
    pub(super) storage: Option<StorageAcc<'a>>,
}

/// Bytes of a shard set.
#[derive(Debug, Default, Clone)]
pub(super) struct StorageAcc<'a> {
    /// Shard indices holding the cell's segments.
    pub(super) shards: BTreeSet<u32>,
    pub(super) bytes: u64,
    pub(super) frame_bytes: u64,
    /// Segments per layout.
    pub(super) layouts: BTreeMap<&'a str, u64>,
}

/// Cameras, codecs and language.
#[derive(Debug, Default)]
pub(super) struct MediaAcc<'a> {
    /// Episodes with a camera of each role.
    pub(super) roles: BTreeMap<&'a str, u64>,
    pub(super) streams: u64,
    pub(super) resolutions: BTreeMap<(i32, i32), u64>,
    pub(super) codecs: BTreeMap<&'a str, u64>,
    pub(super) languages: HashSet<&'a str, FastHash>,
    pub(super) empty_language: u64,
}

/// Outcomes and removals.
#[derive(Debug, Default)]
pub(super) struct CurationAcc<'a> {
    pub(super) kept: u64,
    pub(super) trimmed: u64,
    pub(super) dropped: u64,
    pub(super) kept_frames: u64,
    pub(super) kept_hours: f64,
    pub(super) removed_frames: u64,
    pub(super) removed_hours: f64,
    pub(super) segments: u64,
    pub(super) kept_lengths: Vec<f64>,
    /// (kind, reason code) → counts.
    pub(super) reasons: BTreeMap<(&'static str, &'a str), ReasonAcc>,
}

/// What one reason removed.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct ReasonAcc {
    pub(super) episodes: u64,
    pub(super) ranges: u64,
    pub(super) frames: u64,
    pub(super) hours: f64,
}

/// Clip windows.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct WindowsAcc {
    pub(super) segments: u64,
    pub(super) windows: u64,
    pub(super) short_segments: u64,
    pub(super) short_frames: u64,
}

fn merge_opt<T>(into: &mut Option<T>, from: Option<T>, merge: impl FnOnce(&mut T, T)) {
    match (into.as_mut(), from) {
        (Some(a), Some(b)) => merge(a, b),
        (None, Some(b)) => *into = Some(b),
        (_, None) => {}
    }
}

impl<'a> Cell<'a> {
    /// Folds `o` into `self`.
    pub(super) fn merge(&mut self, o: Cell<'a>) {
        self.episodes += o.episodes;
        self.has_native |= o.has_native;
        self.native_frames += o.native_frames;
        self.native_hours += o.native_hours;
        self.target_frames += o.target_frames;
        self.target_hours += o.target_hours;
        self.native_fps.extend(o.native_fps);
        self.target_fps.extend(o.target_fps);
        self.lengths.extend(o.lengths);
        self.seconds.extend(o.seconds);
        merge_opt(&mut self.media, o.media, |a, b| {
            for (k, v) in b.roles {
                *a.roles.entry(k).or_default() += v;
            }
            a.streams += b.streams;
            for (k, v) in b.resolutions {
                *a.resolutions.entry(k).or_default() += v;
            }
            for (k, v) in b.codecs {
                *a.codecs.entry(k).or_default() += v;
            }
            a.languages.extend(b.languages);
            a.empty_language += b.empty_language;
        });
        merge_opt(&mut self.curation, o.curation, |a, b| {
            a.kept += b.kept;
            a.trimmed += b.trimmed;
            a.dropped += b.dropped;
            a.kept_frames += b.kept_frames;
            a.kept_hours += b.kept_hours;
            a.removed_frames += b.removed_frames;
            a.removed_hours += b.removed_hours;
            a.segments += b.segments;
            a.kept_lengths.extend(b.kept_lengths);
            for (k, v) in b.reasons {
                let r = a.reasons.entry(k).or_default();
                r.episodes += v.episodes;
                r.ranges += v.ranges;
                r.frames += v.frames;
                r.hours += v.hours;
            }
        });
        merge_opt(&mut self.windows, o.windows, |a, b| {
            a.segments += b.segments;
            a.windows += b.windows;
            a.short_segments += b.short_segments;
            a.short_frames += b.short_frames;
        });
        merge_opt(&mut self.storage, o.storage, |a, b| {
            a.shards.extend(b.shards);
            a.bytes += b.bytes;
            a.frame_bytes += b.frame_bytes;
            for (k, v) in b.layouts {
                *a.layouts.entry(k).or_default() += v;
            }
        });
    }

    /// Counts one episode's frames and length (`native`: frames and fps at the recording's rate,
    /// where the table has them).
    pub(super) fn add_episode(
        &mut self,
        native: Option<(u64, f64)>,
        target_frames: u64,
        target_fps: f64,
    ) {
        self.episodes += 1;
        if let Some((frames, fps)) = native {
            self.has_native = true;
            self.native_frames += frames;
            self.native_hours += hours(frames, fps);
            self.native_fps.insert(fps.to_bits());
        }
        self.target_frames += target_frames;
        self.target_hours += hours(target_frames, target_fps);
        self.target_fps.insert(target_fps.to_bits());
        self.lengths.push(target_frames as f64);
        self.seconds.push(seconds(target_frames, target_fps));
    }
}

/// `frames` at `fps`, in hours (0 for a non-positive rate).
pub(super) fn hours(frames: u64, fps: f64) -> f64 {
    seconds(frames, fps) / 3600.0
}

fn seconds(frames: u64, fps: f64) -> f64 {
    if fps > 0.0 { frames as f64 / fps } else { 0.0 }
}

/// Folds the cells of one part (a row group) into `into`.
pub(super) fn merge_cells<'a>(into: &mut Cells<'a>, from: Cells<'a>) {
    for (k, c) in from {
        into.entry(k).or_default().merge(c);
    }
}

/// The total and the groups of `cells` under `by`, each group in key order.
pub(super) fn groups(cells: Cells<'_>, by: GroupBy) -> (GroupStats, Vec<GroupStats>) {
    let sorted: BTreeMap<CellKey<'_>, Cell<'_>> = cells.into_iter().collect();
    let mut groups: BTreeMap<GroupKey, Cell<'_>> = BTreeMap::new();
    let mut total = Cell::default();
    for (key, cell) in sorted {
        let g = groups.entry(group_key(by, key)).or_default();
        // The total is the merge of the groups, built from a copy of each cell's counts.
        total.merge(cell.shallow_copy());
        g.merge(cell);
    }
    let share = Share::of(&total);
    let total_stats = finish(total, (None, None, None), share);
    let groups = groups
        .into_iter()
        .map(|(k, c)| finish(c, k, share))
        .collect();
    (total_stats, groups)
}

/// The denominators of the window and frame shares.
#[derive(Debug, Clone, Copy)]
struct Share {
    windows: u64,
    frames: u64,
}

impl Share {
    fn of(total: &Cell<'_>) -> Share {
        Share {
            windows: total.windows.map_or(0, |w| w.windows),
            frames: shared_frames(total),
        }
    }
}

/// The frames a share is of: kept frames (curated), else the target frames (plan: selected).
fn shared_frames(c: &Cell<'_>) -> u64 {
    c.curation
        .as_ref()
        .map_or(c.target_frames, |cur| cur.kept_frames)
}

fn pct(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

impl<'a> Cell<'a> {
    /// A copy for the total (vectors and sets cloned).
    fn shallow_copy(&self) -> Cell<'a> {
        Cell {
            episodes: self.episodes,
            has_native: self.has_native,
            native_frames: self.native_frames,
            native_hours: self.native_hours,
            target_frames: self.target_frames,
            target_hours: self.target_hours,
            native_fps: self.native_fps.clone(),
            target_fps: self.target_fps.clone(),
            lengths: self.lengths.clone(),
            seconds: self.seconds.clone(),
            media: self.media.as_ref().map(|m| MediaAcc {
                roles: m.roles.clone(),
                streams: m.streams,
                resolutions: m.resolutions.clone(),
                codecs: m.codecs.clone(),
                languages: m.languages.clone(),
                empty_language: m.empty_language,
            }),
            curation: self.curation.as_ref().map(|c| CurationAcc {
                kept: c.kept,
                trimmed: c.trimmed,
                dropped: c.dropped,
                kept_frames: c.kept_frames,
                kept_hours: c.kept_hours,
                removed_frames: c.removed_frames,
                removed_hours: c.removed_hours,
                segments: c.segments,
                kept_lengths: c.kept_lengths.clone(),
                reasons: c.reasons.clone(),
            }),
            windows: self.windows,
            storage: self.storage.clone(),
        }
    }
}

fn fps_list(set: &BTreeSet<u64>) -> Vec<f64> {
    let mut v: Vec<f64> = set.iter().map(|&b| f64::from_bits(b)).collect();
    v.sort_by(f64::total_cmp);
    v
}

fn finish(c: Cell<'_>, key: GroupKey, share: Share) -> GroupStats {
    let frames_shared = shared_frames(&c);
    GroupStats {
        source: key.0,
        sub_dataset: key.1,
        embodiment: key.2,
        episodes: c.episodes,
        frames: Counts {
            native: c.has_native.then_some(c.native_frames),
            target: c.target_frames,
        },
        hours: Counts {
            native: c.has_native.then_some(c.native_hours),
            target: c.target_hours,
        },
        fps: Counts {
            native: c.has_native.then(|| fps_list(&c.native_fps)),
            target: fps_list(&c.target_fps),
        },
        length: Length {
            frames: Dist::of(c.lengths),
            seconds: Dist::of(c.seconds),
        },
        media: c.media.map(|m| Media {
            cameras: m
                .roles
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            camera_streams: m.streams,
            resolutions: {
                // Sorted by pixel count, then width: 320x240 before 1280x720.
                let mut r: Vec<_> = m.resolutions.into_iter().collect();
                r.sort_by_key(|((w, h), _)| (i64::from(*w) * i64::from(*h), *w));
                r.into_iter()
                    .map(|((w, h), n)| (format!("{w}x{h}"), n))
                    .collect()
            },
            codecs: m
                .codecs
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            language: Language {
                unique: m.languages.len() as u64,
                empty: m.empty_language,
            },
        }),
        curation: c.curation.map(|cur| Curation {
            kept: cur.kept,
            trimmed: cur.trimmed,
            dropped: cur.dropped,
            kept_frames: cur.kept_frames,
            kept_hours: cur.kept_hours,
            removed_frames: cur.removed_frames,
            removed_hours: cur.removed_hours,
            segments: cur.segments,
            kept_length: Dist::of(cur.kept_lengths),
            reasons: cur
                .reasons
                .into_iter()
                .map(|((kind, reason), r)| ReasonStats {
                    reason: reason.to_string(),
                    kind,
                    episodes: r.episodes,
                    ranges: r.ranges,
                    frames: r.frames,
                    hours: r.hours,
                })
                .collect(),
        }),
        windows: c.windows.map(|w| Windows {
            segments: w.segments,
            windows: w.windows,
            short_segments: w.short_segments,
            short_segment_frames: w.short_frames,
            window_share_pct: pct(w.windows, share.windows),
            frame_share_pct: pct(frames_shared, share.frames),
        }),
        storage: c.storage.map(|s| {
            let per_frame = |b: u64| {
                if c.target_frames == 0 {
                    0.0
                } else {
                    b as f64 / c.target_frames as f64
                }
            };
            Storage {
                shards: s.shards.len() as u64,
                bytes: s.bytes,
                bytes_per_frame: per_frame(s.bytes),
                frame_bytes: s.frame_bytes,
                frame_bytes_per_frame: per_frame(s.frame_bytes),
                layouts: s
                    .layouts
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v))
                    .collect(),
            }
        }),
    }
}
