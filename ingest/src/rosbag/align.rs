//! The pure part of reading a bag: episode windows from split markers, nearest-timestamp
//! alignment of a signal to the frame clock with a maximum skew, the per-frame masking of the
//! slots a missing signal feeds, and the camera windows in log time. No I/O: the tests drive it
//! with synthetic message streams.

use std::collections::BTreeMap;

use wamdata_manifests::ACTION_DIM;
use wamdata_manifests::SlotMask;
use wamdata_manifests::index_map::{IndexMap, Mapping};
use wamdata_manifests::signals::SignalTable;

use crate::source::Field;

/// An episode's part of a bag, in log time (ns): `[start, end)`, `None` for open ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First log time inside (inclusive); `None`: from the bag's start.
    pub start_ns: Option<i64>,
    /// First log time after it (exclusive); `None`: to the bag's end.
    pub end_ns: Option<i64>,
}

impl Window {
    /// The whole bag.
    pub const ALL: Window = Window {
        start_ns: None,
        end_ns: None,
    };

    /// Whether log time `t` lies inside.
    pub fn contains(&self, t: i64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t < e)
    }
}

/// The episodes of a bag split on markers: each distinct marker log time starts one, which
/// runs to the next marker (the last to the bag's end). Messages before the first marker belong
/// to no episode. No markers: no episode.
pub fn split_windows(markers_ns: &[i64]) -> Vec<Window> {
    let mut m = markers_ns.to_vec();
    m.sort_unstable();
    m.dedup();
    m.iter()
        .enumerate()
        .map(|(k, &s)| Window {
            start_ns: Some(s),
            end_ns: m.get(k + 1).copied(),
        })
        .collect()
}

/// One sample of a signal: its time on the alignment basis (ns) and its values, the series'
/// fields concatenated in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time, ns.
    pub t_ns: i64,
    /// Values of every field of the series, concatenated.
    pub values: Vec<f64>,
}

/// A signal topic's samples and the native fields they make (`<prefix>/<suffix>`, width).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Field prefix.
    pub prefix: String,
    /// The topic (for messages).
    pub topic: String,
    /// `(suffix, width)` of each field, in the order of [`Sample::values`].
    pub fields: Vec<(String, usize)>,
    /// The samples, in any order.
    pub samples: Vec<Sample>,
}

impl Series {
    /// Values per sample.
    pub fn width(&self) -> usize {
        self.fields.iter().map(|(_, w)| w).sum()
    }

    /// The full native field names.
    pub fn field_names(&self) -> impl Iterator<Item = String> + '_ {
        self.fields
            .iter()
            .map(|(s, _)| format!("{}/{s}", self.prefix))
            .chain(std::iter::once(self.skew_field()))
    }

    /// The name of its skew field.
    pub fn skew_field(&self) -> String {
        format!("{}/skew_s", self.prefix)
    }
}

/// A series aligned to the clock: one row per clock frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Aligned {
    /// The native fields (`<prefix>/<suffix>` and `<prefix>/skew_s`).
    pub fields: Vec<(String, Field)>,
    /// Per clock frame: no sample within the skew bound (the frame's slots get masked).
    pub missing: Vec<bool>,
}

impl Aligned {
    /// Number of clock frames without a sample within the bound.
    pub fn missing_count(&self) -> usize {
        self.missing.iter().filter(|&&m| m).count()
    }
}

/// Aligns `series` to the clock frames `ticks_ns` by nearest timestamp (ties: the earlier
/// sample; samples sorted stably by time first). A frame whose nearest sample is farther than
/// `max_skew_ns` is missing; it still takes that sample's values (zeros when the series is
/// empty), and `skew_s` records the distance (infinity → the bound's 1e9 s when empty).
pub fn align(series: &Series, ticks_ns: &[i64], max_skew_ns: i64) -> Aligned {
    let width = series.width();
    let mut samples: Vec<&Sample> = series
        .samples
        .iter()
        .filter(|s| s.values.len() == width)
        .collect();
    samples.sort_by_key(|s| s.t_ns);
    let n = ticks_ns.len();
    let mut values: Vec<Vec<f64>> = series
        .fields
        .iter()
        .map(|(_, w)| Vec::with_capacity(w * n))
        .collect();
    let mut skew = Vec::with_capacity(n);
    let mut missing = Vec::with_capacity(n);
    let zeros = vec![0.0; width];
    for &t in ticks_ns {
        // the first sample at or after t, and the one before it; a tie takes the earlier
        let after = samples.partition_point(|s| s.t_ns < t);
        let pick = match (after.checked_sub(1).map(|b| samples[b]), samples.get(after)) {
            (Some(b), Some(a)) if a.t_ns.abs_diff(t) < b.t_ns.abs_diff(t) => Some(*a),
            (Some(b), _) => Some(b),
            (None, a) => a.copied(),
        };
        let (vals, d) = match pick {
            Some(s) => (&s.values, s.t_ns.abs_diff(t)),
            None => (&zeros, u64::MAX),
        };
        let mut at = 0;
        for (k, (_, w)) in series.fields.iter().enumerate() {
            values[k].extend_from_slice(&vals[at..at + w]);
            at += w;
        }
        missing.push(d > max_skew_ns.max(0) as u64);
        skew.push(if d == u64::MAX { 1e9 } else { d as f64 / 1e9 });
    }
    let mut fields: Vec<(String, Field)> = series
        .fields
        .iter()
        .zip(values)
        .map(|((s, w), v)| {
            (
                format!("{}/{s}", series.prefix),
                Field {
                    width: *w,
                    values: v,
                },
            )
        })
        .collect();
    fields.push((
        series.skew_field(),
        Field {
            width: 1,
            values: skew,
        },
    ));
    Aligned { fields, missing }
}

/// Zeroes and unmasks, per target frame, the action and state slots fed by a field that is
/// missing at the native frame the target frame takes (`missing`: field → per native frame).
/// Returns how many target frames lost at least one slot.
pub fn mask_missing(
    signals: &mut SignalTable,
    index_map: &IndexMap,
    missing: &BTreeMap<String, Vec<bool>>,
) -> usize {
    let slots_of = |m: &Mapping, i: usize| -> Vec<usize> {
        m.entries()
            .filter(|(f, _, _)| {
                missing
                    .get(*f)
                    .is_some_and(|v| v.get(i).copied() == Some(true))
            })
            .flat_map(|(_, first, n)| first..first + n)
            .collect()
    };
    let mut touched = 0;
    for k in 0..signals.native_index.len() {
        let i = signals.native_index[k] as usize;
        let a = slots_of(index_map.action(), i);
        let s = slots_of(index_map.state(), i);
        if a.is_empty() && s.is_empty() {
            continue;
        }
        touched += 1;
        clear(&mut signals.action[k], &mut signals.action_mask[k], &a);
        clear(&mut signals.state[k], &mut signals.state_mask[k], &s);
    }
    touched
}

fn clear(values: &mut [f32; ACTION_DIM], mask: &mut SlotMask, slots: &[usize]) {
    if slots.is_empty() {
        return;
    }
    let mut kept = SlotMask::EMPTY;
    for s in mask.indices() {
        if !slots.contains(&s) {
            kept.set(s);
        }
    }
    for &s in slots {
        if s < ACTION_DIM {
            values[s] = 0.0;
        }
    }
    *mask = kept;
}

/// The log-time interval, seconds, that selects exactly the messages at `frames_ns` (sorted) of
/// a topic whose other messages are `all_ns` (sorted): from halfway to the previous message
/// (1 ms before the first when none) to halfway to the next (1 ms after the last when none).
/// Readers select a bag camera's frames as the messages with `start_s ≤ log time < end_s`.
pub fn camera_interval(all_ns: &[i64], frames_ns: &[i64]) -> (f64, f64) {
    const PAD: i64 = 1_000_000;
    let (Some(&first), Some(&last)) = (frames_ns.first(), frames_ns.last()) else {
        return (0.0, 0.0);
    };
    let prev = all_ns.iter().rev().find(|&&t| t < first).copied();
    let next = all_ns.iter().find(|&&t| t > last).copied();
    let start = match prev {
        Some(p) => p + (first - p) / 2 + 1,
        None => first.saturating_sub(PAD),
    };
    let end = match next {
        Some(n) => last + (n - last) / 2 + 1,
        None => last.saturating_add(PAD),
    };
    (ns_to_s(start), ns_to_s(end))
}

/// Nanoseconds as seconds.
pub fn ns_to_s(t: i64) -> f64 {
    (t / 1_000_000_000) as f64 + (t % 1_000_000_000) as f64 / 1e9
}

/// Seconds (a camera's `start_s` / `end_s`) as nanoseconds, rounded.
pub fn s_to_ns(t: f64) -> i64 {
    let whole = t.floor();
    (whole as i64)
        .saturating_mul(1_000_000_000)
        .saturating_add(((t - whole) * 1e9).round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::index_map::IndexMapConfig;

    fn series(times: &[i64]) -> Series {
        Series {
            prefix: "/js".into(),
            topic: "/js".into(),
            fields: vec![("position".into(), 2), ("velocity".into(), 1)],
            samples: times
                .iter()
                .map(|&t| Sample {
                    t_ns: t,
                    values: vec![t as f64, -(t as f64), 0.5],
                })
                .collect(),
        }
    }

    fn field<'a>(a: &'a Aligned, name: &str) -> &'a Field {
        &a.fields.iter().find(|(n, _)| n == name).unwrap().1
    }

    #[test]
    fn nearest_sample_with_ties_to_the_earlier_and_a_skew_bound() {
        // samples every 20 ns, out of order; ticks at 0, 10 (tie 0/20), 31, 95, 200
        let s = series(&[40, 0, 20, 60, 80, 100]);
        let a = align(&s, &[0, 10, 31, 95, 200], 15);
        let pos = field(&a, "/js/position");
        assert_eq!(pos.width, 2);
        let taken: Vec<f64> = (0..5).map(|i| pos.frame(i)[0]).collect();
        assert_eq!(taken, [0.0, 0.0, 40.0, 100.0, 100.0]);
        assert_eq!(field(&a, "/js/position").frame(2), &[40.0, -40.0]);
        assert_eq!(field(&a, "/js/velocity").values, vec![0.5; 5]);
        assert_eq!(a.missing, [false, false, false, false, true]);
        let skew = &field(&a, "/js/skew_s").values;
        assert!((skew[2] - 9e-9).abs() < 1e-15 && (skew[4] - 100e-9).abs() < 1e-15);
        assert_eq!(a.missing_count(), 1);
    }

    #[test]
    fn brute_force_agrees_on_random_streams() {
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..200 {
            let ns = (next() % 20) as usize;
            let times: Vec<i64> = (0..ns).map(|_| (next() % 1000) as i64).collect();
            let ticks: Vec<i64> = {
                let mut t: Vec<i64> = (0..(next() % 15)).map(|_| (next() % 1200) as i64).collect();
                t.sort_unstable();
                t.dedup();
                t
            };
            let bound = (next() % 100) as i64;
            let a = align(&series(&times), &ticks, bound);
            let mut sorted = times.clone();
            sorted.sort_unstable();
            for (k, &t) in ticks.iter().enumerate() {
                let best = sorted.iter().min_by_key(|&&s| (s.abs_diff(t), s)).copied();
                match best {
                    Some(b) => {
                        assert_eq!(
                            field(&a, "/js/position").frame(k)[0],
                            b as f64,
                            "{times:?} {t}"
                        );
                        assert_eq!(a.missing[k], b.abs_diff(t) > bound as u64);
                    }
                    None => assert!(a.missing[k]),
                }
            }
        }
    }

    #[test]
    fn an_empty_series_is_missing_everywhere_with_zeros() {
        let a = align(&series(&[]), &[5, 6], 1_000_000);
        assert_eq!(a.missing, [true, true]);
        assert_eq!(field(&a, "/js/position").values, vec![0.0; 4]);
    }

    #[test]
    fn markers_split_into_half_open_windows() {
        let w = split_windows(&[30, 10, 30]);
        assert_eq!(w.len(), 2);
        assert_eq!(
            w[0],
            Window {
                start_ns: Some(10),
                end_ns: Some(30)
            }
        );
        assert!(w[0].contains(10) && w[0].contains(29) && !w[0].contains(30));
        assert!(w[1].contains(30) && w[1].contains(i64::MAX) && !w[1].contains(9));
        assert!(split_windows(&[]).is_empty());
        assert!(Window::ALL.contains(i64::MIN));
    }

    #[test]
    fn camera_intervals_select_exactly_their_frames() {
        let base = 1_700_000_000_000_000_000i64;
        let all: Vec<i64> = (0..10).map(|k| base + k * 66_666_667).collect();
        for (lo, hi) in [(0usize, 10usize), (0, 4), (3, 7), (6, 10)] {
            let (s, e) = camera_interval(&all, &all[lo..hi]);
            let (s, e) = (s_to_ns(s), s_to_ns(e));
            let picked: Vec<i64> = all.iter().copied().filter(|&t| t >= s && t < e).collect();
            assert_eq!(picked, all[lo..hi].to_vec(), "{lo}..{hi}");
        }
        assert!((ns_to_s(base + 1) - 1.7e9).abs() < 1e-6);
        assert_eq!(s_to_ns(ns_to_s(-1_500_000_000)), -1_500_000_000);
    }

    #[test]
    fn masking_clears_exactly_the_slots_a_missing_field_feeds() {
        let map = IndexMapConfig::from_toml_str(
            r#"
id = "t"
frame = "f"
[[state]]
field = "/pose/position"
to = "right.position"
[[state]]
field = "/pose/orientation"
to = "right.rotation"
convert = { kind = "quaternion", order = "xyzw" }
[[state]]
field = "/js/position"
components = [0]
to = "right.gripper"
convert = { kind = "gripper", max = 0.04 }
[[action]]
field = "/js/position"
components = [0]
to = "right.gripper"
"#,
        )
        .unwrap()
        .build()
        .unwrap();
        let id = wamdata_manifests::id::EpisodeId::derive("s", "a.bag").unwrap();
        let mut full = SlotMask::EMPTY;
        for s in map.state().slots() {
            full.set(*s);
        }
        let mut amask = SlotMask::EMPTY;
        amask.set(43);
        let mut t = SignalTable {
            episode_id: id,
            timestamps_s: vec![0.0, 0.1, 0.2],
            native_index: vec![0, 1, 3],
            native_time_s: vec![0.0, 0.1, 0.2],
            action: vec![[0.0; ACTION_DIM]; 3],
            action_mask: vec![amask; 3],
            state: vec![[1.0; ACTION_DIM]; 3]
                .into_iter()
                .map(|mut v| {
                    for (s, x) in v.iter_mut().enumerate() {
                        if !full.get(s) {
                            *x = 0.0;
                        }
                    }
                    v
                })
                .collect(),
            state_mask: vec![full; 3],
            native: Vec::new(),
        };
        for (k, a) in t.action.iter_mut().enumerate() {
            a[43] = k as f32;
        }
        let missing: BTreeMap<String, Vec<bool>> = [
            (
                "/pose/position".to_string(),
                vec![false, true, false, false],
            ),
            (
                "/pose/orientation".to_string(),
                vec![false, true, false, false],
            ),
            ("/js/position".to_string(), vec![false, false, false, true]),
        ]
        .into();
        assert_eq!(mask_missing(&mut t, &map, &missing), 2);
        assert_eq!(t.state_mask[0], full);
        // frame 1 (native 1): position + rotation gone, gripper kept
        assert_eq!(t.state_mask[1].indices().collect::<Vec<_>>(), vec![43]);
        assert!(t.state[1][34..43].iter().all(|&v| v == 0.0));
        // frame 2 (native 3): the gripper gone in both streams
        assert!(!t.state_mask[2].get(43) && t.state_mask[2].get(34));
        assert_eq!(t.action_mask[2], SlotMask::EMPTY);
        assert_eq!(t.action[2][43], 0.0);
        assert_eq!(t.action[1][43], 1.0);
        t.validate().unwrap();
    }
}
