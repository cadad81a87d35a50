//! The pure part of reading a bag: episode windows from split markers, the ticks of a rate
//! clock over the episode's real time, nearest-timestamp alignment of a signal (or of a
//! camera's images) to the frame clock with a maximum skew, the snap of nanosecond stamps onto
//! the target grid, the per-frame masking of the slots a missing signal feeds, and the camera
//! windows in log time. No I/O: the tests drive it with synthetic message streams.

use std::collections::BTreeMap;

use wamdata_manifests::ACTION_DIM;
use wamdata_manifests::SlotMask;
use wamdata_manifests::index_map::{IndexMap, Mapping};
use wamdata_manifests::signals::SignalTable;

use crate::source::Field;

/// An episode's part of a bag, in log time (ns): `[start, end)`, `None` for open ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Window {
    /// First log time inside (inclusive); `None`: from the bag's start.
    pub(crate) start_ns: Option<i64>,
    /// First log time after it (exclusive); `None`: to the bag's end.
    pub(crate) end_ns: Option<i64>,
}

impl Window {
    /// The whole bag.
    pub(crate) const ALL: Window = Window {
        start_ns: None,
        end_ns: None,
    };

    /// Whether log time `t` lies inside.
    pub(crate) fn contains(&self, t: i64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t < e)
    }
}

/// The episodes of a bag split on markers: each distinct marker log time starts one, which
/// runs to the next marker (the last to the bag's end). Messages before the first marker belong
/// to no episode. No markers: no episode.
pub(crate) fn split_windows(markers_ns: &[i64]) -> Vec<Window> {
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
pub(crate) struct Sample {
    /// Time, ns.
    pub(crate) t_ns: i64,
    /// Values of every field of the series, concatenated.
    pub(crate) values: Vec<f64>,
}

/// A signal topic's samples and the native fields they make (`<prefix>/<suffix>`, width).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Series {
    /// Field prefix.
    pub(crate) prefix: String,
    /// The topic (for messages).
    pub(crate) topic: String,
    /// `(suffix, width)` of each field, in the order of [`Sample::values`].
    pub(crate) fields: Vec<(String, usize)>,
    /// The samples, in any order.
    pub(crate) samples: Vec<Sample>,
}

impl Series {
    /// Values per sample.
    pub(crate) fn width(&self) -> usize {
        self.fields.iter().map(|(_, w)| w).sum()
    }

    /// The name of its skew field.
    pub(crate) fn skew_field(&self) -> String {
        format!("{}/skew_s", self.prefix)
    }
}

/// A series aligned to the clock: one row per clock frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Aligned {
    /// The native fields (`<prefix>/<suffix>` and `<prefix>/skew_s`).
    pub(crate) fields: Vec<(String, Field)>,
    /// Per clock frame: no sample within the skew bound (the frame's slots get masked).
    pub(crate) missing: Vec<bool>,
}

impl Aligned {
    /// Number of clock frames without a sample within the bound.
    pub(crate) fn missing_count(&self) -> usize {
        self.missing.iter().filter(|&&m| m).count()
    }
}

/// Aligns `series` to the clock frames `ticks_ns` by nearest timestamp (ties: the earlier
/// sample; samples sorted stably by time first). A frame whose nearest sample is farther than
/// `max_skew_ns` is missing; it still takes that sample's values (zeros when the series is
/// empty), and `skew_s` records the distance (infinity → the bound's 1e9 s when empty).
pub(crate) fn align(series: &Series, ticks_ns: &[i64], max_skew_ns: i64) -> Aligned {
    let width = series.width();
    let mut samples: Vec<&Sample> = series
        .samples
        .iter()
        .filter(|s| s.values.len() == width)
        .collect();
    samples.sort_by_key(|s| s.t_ns);
    let times: Vec<i64> = samples.iter().map(|s| s.t_ns).collect();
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
        let (vals, d) = match nearest(&times, t) {
            Some((i, d)) => (&samples[i].values, d),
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

/// The index of the time in `sorted` (non-decreasing) nearest to `t` and its distance, ns; a
/// tie takes the earlier. `None` when `sorted` is empty.
pub(crate) fn nearest(sorted: &[i64], t: i64) -> Option<(usize, u64)> {
    // the first time at or after t, and the one before it
    let after = sorted.partition_point(|&s| s < t);
    match (after.checked_sub(1), sorted.get(after)) {
        (Some(b), Some(&a)) if a.abs_diff(t) < sorted[b].abs_diff(t) => {
            Some((after, a.abs_diff(t)))
        }
        (Some(b), _) => Some((b, sorted[b].abs_diff(t))),
        (None, Some(&a)) => Some((after, a.abs_diff(t))),
        (None, None) => None,
    }
}

/// A camera's images aligned to the clock: per clock frame, the image it shows.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FrameMap {
    /// Per clock frame, the episode-local index of the image with the nearest time.
    pub(crate) index: Vec<usize>,
    /// Per clock frame, the distance to that image, ns.
    pub(crate) skew_ns: Vec<u64>,
    /// Per clock frame: that image is farther than the bound.
    pub(crate) missing: Vec<bool>,
}

impl FrameMap {
    /// Number of clock frames without an image within the bound.
    pub(crate) fn missing_count(&self) -> usize {
        self.missing.iter().filter(|&&m| m).count()
    }
}

/// Aligns a camera whose image times are `images_ns` (strictly increasing: image `i` is the
/// episode's `i`-th image in log order) to the clock frames `ticks_ns` by nearest time (ties to
/// the earlier image). A clock frame farther than `max_skew_ns` from every image is missing.
/// `None` when the camera has no image.
pub(crate) fn align_frames(
    images_ns: &[i64],
    ticks_ns: &[i64],
    max_skew_ns: i64,
) -> Option<FrameMap> {
    let mut map = FrameMap {
        index: Vec::with_capacity(ticks_ns.len()),
        skew_ns: Vec::with_capacity(ticks_ns.len()),
        missing: Vec::with_capacity(ticks_ns.len()),
    };
    for &t in ticks_ns {
        let (i, d) = nearest(images_ns, t)?;
        map.index.push(i);
        map.skew_ns.push(d);
        map.missing.push(d > max_skew_ns.max(0) as u64);
    }
    Some(map)
}

/// The most ticks a rate clock makes for one episode (≈ 92 hours at 30 Hz), the bound of the
/// target grid.
pub(crate) const MAX_TICKS: u64 = wamdata_manifests::resample::MAX_TARGET_FRAMES;

/// Why a rate clock cannot tick over an episode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum TickError {
    /// The last time is not after the first.
    #[error("the last clock time {last_ns} ns is not after the first {first_ns} ns")]
    Backwards {
        /// The first time, ns.
        first_ns: i64,
        /// The last time, ns.
        last_ns: i64,
    },
    /// More ticks than [`MAX_TICKS`] (a corrupt stamp far away).
    #[error("{0} clock frames is beyond the bound of {MAX_TICKS}; a stamp is likely corrupt")]
    TooMany(u64),
}

/// The ticks of a clock at `rate_hz` over the real time from `first_ns` to `last_ns`: tick `k`
/// at `first_ns + round(k · 1e9 / rate_hz)`, for `k = 0 ..= round((last − first) · rate_hz)`,
/// so they span the episode to the nearest tick (the last is at most half a period from
/// `last_ns`) whatever rate is chosen.
pub(crate) fn rate_ticks(first_ns: i64, last_ns: i64, rate_hz: f64) -> Result<Vec<i64>, TickError> {
    if last_ns <= first_ns {
        return Err(TickError::Backwards { first_ns, last_ns });
    }
    let span_s = (last_ns - first_ns) as f64 / 1e9;
    let last_k = (span_s * rate_hz).round();
    if !(last_k.is_finite() && last_k + 1.0 <= MAX_TICKS as f64) {
        return Err(TickError::TooMany(if last_k.is_finite() {
            last_k as u64 + 1
        } else {
            u64::MAX
        }));
    }
    Ok((0..=last_k as u64)
        .map(|k| first_ns.saturating_add((k as f64 * 1e9 / rate_hz).round() as i64))
        .collect())
}

/// How close, seconds, a native time must be to a target grid time to be snapped onto it: far
/// above the nanosecond truncation of bag stamps (and the ≈ 0.4 µs of a stamp made from float
/// seconds since the epoch), far below any real jitter.
pub(crate) const GRID_SNAP_S: f64 = 1e-5;

/// Snaps each native time (seconds from the episode's first frame, the target grid's origin)
/// that lies within [`GRID_SNAP_S`] of a target grid time `k / fps` onto it. Bag stamps are
/// whole nanoseconds: a 15 Hz camera's frame 74 is stamped at 4 933 333 333 ns, a third of a
/// nanosecond before the grid time 74 / 15 s, and resampling at 15 fps would end the grid at
/// frame 73 and drop it. Snapping never reorders: a time is left alone where its snapped value
/// would not lie strictly between its neighbours.
pub(crate) fn snap_to_grid(times_s: &mut [f64], fps: f64) {
    if !(fps.is_finite() && fps > 0.0 && GRID_SNAP_S < 0.25 / fps) {
        return;
    }
    for i in 0..times_s.len() {
        let t = times_s[i];
        let g = (t * fps).round() / fps;
        let after_prev = i == 0 || times_s[i - 1] < g;
        let before_next = times_s.get(i + 1).is_none_or(|&n| g < n);
        if (t - g).abs() <= GRID_SNAP_S && after_prev && before_next {
            times_s[i] = g;
        }
    }
}

/// Zeroes and unmasks, per target frame, the action and state slots fed by a field that is
/// missing at the native frame the target frame takes (`missing`: field → per native frame).
/// Returns how many target frames lost at least one slot.
pub(crate) fn mask_missing(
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
pub(crate) fn camera_interval(all_ns: &[i64], frames_ns: &[i64]) -> (f64, f64) {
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
pub(crate) fn ns_to_s(t: i64) -> f64 {
    (t / 1_000_000_000) as f64 + (t % 1_000_000_000) as f64 / 1e9
}

/// Seconds (a camera's `start_s` / `end_s`) as nanoseconds, rounded (the tests' inverse of
/// [`ns_to_s`]).
#[cfg(test)]
fn s_to_ns(t: f64) -> i64 {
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

    const BASE: i64 = 1_700_000_000_000_000_000;

    /// Stamps of a `rate` Hz stream as whole nanoseconds, rounded (as the rosbags writer of the
    /// tests makes them) or truncated (as a driver computing `sec, nsec` by integer division).
    fn stamps(n: i64, rate: i64, truncate: bool) -> Vec<i64> {
        (0..n)
            .map(|k| {
                let num = k as i128 * 1_000_000_000;
                let q = if truncate {
                    num / rate as i128
                } else {
                    (num + rate as i128 / 2) / rate as i128
                };
                BASE + q as i64
            })
            .collect()
    }

    fn seconds(t: &[i64]) -> Vec<f64> {
        t.iter().map(|&x| (x - t[0]) as f64 / 1e9).collect()
    }

    #[test]
    fn nanosecond_stamps_keep_the_last_frame_at_the_camera_rate() {
        use wamdata_manifests::resample::resample;
        for truncate in [false, true] {
            // 5 s of a 15 Hz camera: frame 74 at 4 933 333 333 ns, just short of 74 / 15 s
            let t = stamps(75, 15, truncate);
            assert_eq!(t[74] - BASE, 4_933_333_333);
            let raw = seconds(&t);
            let r = resample(&raw, 15.0, 0.5 / 15.0).unwrap();
            assert_eq!(
                r.times.len(),
                74,
                "the grid ends a third of a ns after the stamp"
            );
            let mut snapped = raw.clone();
            snap_to_grid(&mut snapped, 15.0);
            assert!(snapped.iter().zip(&raw).all(|(a, b)| (a - b).abs() < 1e-9));
            let r = resample(&snapped, 15.0, 0.5 / 15.0).unwrap();
            assert_eq!(r.source_index, (0..75).collect::<Vec<_>>(), "{truncate}");
            // 30 Hz signals on a 30 fps grid, and the 15 Hz camera on a 30 fps grid
            let mut s30 = seconds(&stamps(150, 30, truncate));
            snap_to_grid(&mut s30, 30.0);
            let r = resample(&s30, 30.0, 0.5 / 30.0).unwrap();
            assert_eq!(r.source_index, (0..150).collect::<Vec<_>>());
            let r = resample(&snapped, 30.0, 0.5 / 15.0).unwrap();
            assert_eq!(r.times.len(), 149);
        }
        // real jitter (0.1 ms) is left alone; a snap never makes two times equal
        let mut t = vec![0.0, 1.0 / 15.0 + 1e-4, 2.0 / 15.0 - 4e-6, 2.0 / 15.0 + 4e-6];
        snap_to_grid(&mut t, 15.0);
        assert_eq!(t[1], 1.0 / 15.0 + 1e-4);
        assert_eq!(t[2], 2.0 / 15.0);
        assert_eq!(t[3], 2.0 / 15.0 + 4e-6);
    }

    #[test]
    fn a_rate_clock_ticks_over_the_real_time() {
        // the head camera of a 5 s log: 75 images at 15 Hz, 4.933 s from first to last
        let cam = stamps(75, 15, false);
        let (first, last) = (cam[0], cam[74]);
        let t30 = rate_ticks(first, last, 30.0).unwrap();
        assert_eq!(t30.len(), 149);
        assert_eq!(
            t30[148] - first,
            4_933_333_333,
            "the last tick is the last image"
        );
        assert_eq!(t30[1] - first, 33_333_333);
        // at the camera's own rate the ticks are the images' stamps
        assert_eq!(rate_ticks(first, last, 15.0).unwrap(), cam);
        // a rate that does not divide the span: to the nearest tick, within half a period
        let t7 = rate_ticks(first, last, 7.0).unwrap();
        assert_eq!(t7.len(), 36);
        assert!((t7[35] - last).abs() <= 500_000_000 / 7);
        // a jittered last stamp (3 ms early) still gives the full count
        assert_eq!(rate_ticks(first, last - 3_000_000, 15.0).unwrap().len(), 75);
        assert_eq!(
            rate_ticks(first, first, 30.0),
            Err(TickError::Backwards {
                first_ns: first,
                last_ns: first
            })
        );
        assert!(matches!(
            rate_ticks(0, i64::MAX, 1000.0),
            Err(TickError::TooMany(n)) if n > MAX_TICKS
        ));
    }

    #[test]
    fn camera_images_align_to_a_signal_clock_by_nearest_stamp() {
        let cam = stamps(75, 15, false);
        let ticks = stamps(150, 30, false);
        let m = align_frames(&cam, &ticks, 50_000_000).unwrap();
        for (k, &t) in ticks.iter().enumerate() {
            // brute force: the nearest image, ties to the earlier
            let best = (0..cam.len())
                .min_by_key(|&i| (cam[i].abs_diff(t), i))
                .unwrap();
            assert_eq!(m.index[k], best, "tick {k}");
            assert_eq!(m.skew_ns[k], cam[best].abs_diff(t));
        }
        // even ticks are images; odd ones lie between two (a tie up to the nanosecond rounding)
        for k in 0..150 {
            if k % 2 == 0 {
                assert_eq!((m.index[k], m.skew_ns[k]), (k / 2, 0));
            } else {
                assert!(m.index[k] == k / 2 || m.index[k] == k / 2 + 1);
            }
        }
        assert_eq!(
            m.index[..4],
            [0, 0, 1, 1],
            "exact ties go to the earlier image"
        );
        assert_eq!(m.index[149], 74);
        assert_eq!(m.skew_ns[4], 0);
        assert!((33_333_332..=33_333_334).contains(&m.skew_ns[1]));
        assert_eq!(m.missing_count(), 0);
        // a 20 ms bound misses the odd ticks
        let m = align_frames(&cam, &ticks, 20_000_000).unwrap();
        assert_eq!(m.missing_count(), 75);
        assert!(m.missing[1] && !m.missing[2]);
        assert_eq!(align_frames(&[], &ticks, 1), None);
        assert_eq!(nearest(&[10, 20], 15), Some((0, 5)));
        assert_eq!(nearest(&[10, 20], 16), Some((1, 4)));
        assert_eq!(nearest(&[10, 20], 99), Some((1, 79)));
        assert_eq!(nearest(&[10, 20], -5), Some((0, 15)));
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
