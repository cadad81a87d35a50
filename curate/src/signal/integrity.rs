//! `IntegrityCheck` (SPEC §4 step 1): an episode whose recorded state does not follow the
//! commanded action, or whose video and signal clocks disagree, is dropped.
//!
//! **Tracking.** Per arm and per axis of the end-effector position (x, y, z) and of the 6D
//! rotation, the state and the action are compared over the episode on the target-fps grid,
//! at the lag in `[−max_lag_s, max_lag_s]` that correlates them best (a controller reaches its
//! command a frame or two later): the amplitude ratio `max(σ_s/σ_a, σ_a/σ_s)` and the Pearson
//! correlation. An axis *fails* when the ratio is ≥ `min_ratio` **and** the correlation is
//! < `max_correlation`. Axes whose command barely moves (σ below `min_position_std_m`, or
//! `min_rotation_std` for 6D entries) are not judged: their ratio and correlation are noise.
//! The position axes of an arm vote, and so do its rotation axes: a group fails when a strict
//! **majority** of its judged axes fail, and the episode is dropped (`signal.untracked_state`)
//! when any group of any arm fails. A majority, not "any axis": one quiet axis dominated by
//! sensor noise must not drop a good episode; not "every axis" either: a state frozen on two
//! axes of three is broken.
//!
//! **Alignment.** Video frame `i` is recorded with signal row `i` (LeRobot's `frame_index`,
//! AgiBot's per-frame rows). A target frame is misaligned when its signal sample's own time and
//! the time of the video frame it shows differ by more than `max_skew_periods` native frame
//! periods on any video camera, when that video frame does not exist (the stream is shorter
//! than the signal; frames lost to a decode failure are `vision.undecodable`'s), or when the
//! signal has no sample within that distance of the grid time (a gap). More than
//! `max_misaligned_fraction` of the frames misaligned → `signal.misaligned`. Image-sequence
//! cameras (DROID's JPEG steps) store picture and signal in one record and are aligned by
//! construction.
//!
//! A camera with its own images ([`CameraFrames::Own`]: a ROS bag clocked on a signal topic or
//! a rate, the image shown per frame in `<camera>/frame_index`) is judged on the image each
//! target frame actually shows: the frame is misaligned when that image's recorded distance
//! `<camera>/skew_s` exceeds `max_skew_periods` of the camera's own image interval (the
//! caller's `own_period_s`; never less than `max_skew_periods` native periods): a regular camera
//! slower than the clock shows its nearest image at most half its own interval away, and only
//! a gap in its images (or a camera that starts late or stops early) lies farther.

use serde::{Deserialize, Serialize};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::Evidence;
use wamdata_manifests::signals::{CameraFrames, SignalTable};

/// The rule's configuration (`[signal.integrity]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegrityCheck {
    /// Amplitude ratio (either direction) from which an axis can fail.
    pub min_ratio: f64,
    /// Correlation below which an axis can fail.
    pub max_correlation: f64,
    /// Largest state–action lag searched, seconds.
    pub max_lag_s: f64,
    /// Position axes whose commanded σ is below this (m) are not judged.
    pub min_position_std_m: f64,
    /// 6D rotation entries whose commanded σ is below this are not judged.
    pub min_rotation_std: f64,
    /// Misaligned when the clocks differ by more than this many native frame periods.
    pub max_skew_periods: f64,
    /// Dropped when more than this fraction of the frames is misaligned.
    pub max_misaligned_fraction: f64,
}

impl Default for IntegrityCheck {
    fn default() -> Self {
        IntegrityCheck {
            min_ratio: 3.0,
            max_correlation: 0.5,
            max_lag_s: 0.25,
            min_position_std_m: 0.005,
            min_rotation_std: 0.01,
            max_skew_periods: 0.5,
            max_misaligned_fraction: 0.02,
        }
    }
}

/// One camera as the alignment check sees it.
#[derive(Debug, Clone, Copy)]
pub struct AlignedCamera<'a> {
    /// Which image each target frame shows.
    pub frames: &'a CameraFrames,
    /// A video camera's episode-local presentation times, one per decoded frame (`None`: an
    /// image sequence, aligned by construction). Used with [`CameraFrames::Native`]; a camera
    /// with its own images is judged on its recorded skew.
    pub video_pts: Option<&'a [f64]>,
    /// The camera's frame count (the record's `num_frames`).
    pub expected: u64,
    /// The camera's own image interval, seconds (used with [`CameraFrames::Own`]).
    pub own_period_s: f64,
}

/// The comparison of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisTracking {
    /// Slot of the axis.
    pub slot: usize,
    /// `max(σ_s/σ_a, σ_a/σ_s)`.
    pub ratio: f64,
    /// Pearson correlation at the best lag.
    pub correlation: f64,
    /// The lag, frames (state at `k` against action at `k + lag`).
    pub lag: i64,
    /// Whether the axis fails.
    pub fails: bool,
}

/// Pearson correlation and standard deviations of paired values.
fn pearson(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let n = x.len().min(y.len());
    if n < 2 {
        return (0.0, 0.0, 0.0);
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for k in 0..n {
        let (a, b) = (x[k] - mx, y[k] - my);
        sxx += a * a;
        syy += b * b;
        sxy += a * b;
    }
    let corr = if sxx > 0.0 && syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        0.0
    };
    (corr, (sxx / n as f64).sqrt(), (syy / n as f64).sqrt())
}

impl IntegrityCheck {
    /// Compares state and action on one axis (`state`, `action` per frame) at the best lag in
    /// `±max_lag` frames. `None` when the command's σ is below `min_std`.
    pub fn compare_axis(
        &self,
        slot: usize,
        state: &[f64],
        action: &[f64],
        max_lag: usize,
        min_std: f64,
    ) -> Option<AxisTracking> {
        let n = state.len().min(action.len());
        let (_, _, sa) = pearson(action, action);
        if n < 4 || sa < min_std {
            return None;
        }
        let mut best: Option<(f64, f64, i64)> = None;
        let max_lag = max_lag.min(n / 4) as i64;
        for lag in -max_lag..=max_lag {
            // state[k] against action[k + lag]
            let (s, a) = if lag >= 0 {
                let l = lag as usize;
                (&state[..n - l], &action[l..n])
            } else {
                let l = (-lag) as usize;
                (&state[l..n], &action[..n - l])
            };
            let (c, ss, sa) = pearson(s, a);
            let ratio = if ss > 0.0 && sa > 0.0 {
                (ss / sa).max(sa / ss)
            } else {
                f64::INFINITY
            };
            if best.is_none_or(|b| c > b.0) {
                best = Some((c, ratio, lag));
            }
        }
        let (correlation, ratio, lag) = best?;
        Some(AxisTracking {
            slot,
            ratio,
            correlation,
            lag,
            fails: ratio >= self.min_ratio && correlation < self.max_correlation,
        })
    }

    /// The tracking check of an episode: `Some(evidence)` with the drop, `None` when it passes
    /// (its summary evidence is appended to `evidence` either way).
    pub fn tracking(&self, s: &SignalTable, evidence: &mut Vec<Evidence>) -> Option<Reason> {
        let n = s.len();
        if n < 4 {
            return None;
        }
        let dt = (s.timestamps_s[n - 1] - s.timestamps_s[0]) / (n - 1) as f64;
        let max_lag = (self.max_lag_s / dt.max(1e-9)).round() as usize;
        let valid = |slot: usize| {
            s.state_mask.iter().all(|m| m.get(slot)) && s.action_mask.iter().all(|m| m.get(slot))
        };
        let column = |v: &[[f32; 80]], slot: usize| -> Vec<f64> {
            v.iter().map(|r| f64::from(r[slot])).collect()
        };
        let mut failed = false;
        let (mut worst_ratio, mut worst_corr, mut judged) = (0.0f64, 1.0f64, 0u32);
        for block in [0usize, 34] {
            for (group, slots, min_std) in [
                ("position", block..block + 3, self.min_position_std_m),
                ("rotation", block + 3..block + 9, self.min_rotation_std),
            ] {
                let axes: Vec<AxisTracking> = slots
                    .filter(|&k| valid(k))
                    .filter_map(|k| {
                        self.compare_axis(
                            k,
                            &column(&s.state, k),
                            &column(&s.action, k),
                            max_lag,
                            min_std,
                        )
                    })
                    .collect();
                if axes.is_empty() {
                    continue;
                }
                let fails = axes.iter().filter(|a| a.fails).count();
                judged += axes.len() as u32;
                for a in &axes {
                    worst_ratio = worst_ratio.max(a.ratio.min(1e6));
                    worst_corr = worst_corr.min(a.correlation);
                }
                if 2 * fails > axes.len() {
                    failed = true;
                    for a in &axes {
                        evidence.push(Evidence {
                            name: format!("integrity.{group}.slot{}.amplitude_ratio", a.slot),
                            value: a.ratio.min(1e6),
                        });
                        evidence.push(Evidence {
                            name: format!("integrity.{group}.slot{}.correlation", a.slot),
                            value: a.correlation,
                        });
                    }
                }
            }
        }
        if judged > 0 {
            evidence.push(Evidence {
                name: "integrity.max_amplitude_ratio".into(),
                value: worst_ratio,
            });
            evidence.push(Evidence {
                name: "integrity.min_correlation".into(),
                value: worst_corr,
            });
        }
        failed.then_some(Reason::UntrackedState)
    }

    /// The target frames that are misaligned (see the module docs): `cameras` the episode's
    /// cameras, `native_fps` the recording's rate.
    pub fn misaligned_frames(
        &self,
        s: &SignalTable,
        cameras: &[AlignedCamera<'_>],
        native_fps: f64,
    ) -> Vec<bool> {
        let tol = self.max_skew_periods / native_fps.max(1e-9);
        (0..s.len())
            .map(|k| {
                let (t, i) = (s.native_time_s[k], s.native_index[k]);
                if (s.timestamps_s[k] - t).abs() > tol + 1e-9 {
                    return true;
                }
                cameras.iter().any(|c| match c.frames {
                    CameraFrames::Native => match c.video_pts {
                        None => false,
                        Some(pts) => match pts.get(i as usize) {
                            Some(&p) => (p - t).abs() > tol + 1e-9,
                            // beyond the stream's frames: missing if the stream should have had it
                            None => i >= c.expected,
                        },
                    },
                    CameraFrames::Own { image, skew_s } => {
                        let own = tol.max(self.max_skew_periods * c.own_period_s);
                        image[k] >= c.expected || skew_s[k] > own + 1e-9
                    }
                })
            })
            .collect()
    }

    /// The alignment check: the fraction misaligned, and the drop when it is above the limit.
    pub fn alignment(&self, misaligned: &[bool], evidence: &mut Vec<Evidence>) -> Option<Reason> {
        let n = misaligned.len().max(1);
        let frac = misaligned.iter().filter(|&&m| m).count() as f64 / n as f64;
        evidence.push(Evidence {
            name: "integrity.misaligned_fraction".into(),
            value: frac,
        });
        (frac > self.max_misaligned_fraction).then_some(Reason::Misaligned)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Action: a smooth command; state: `ratio ×` a mix of the command (weight `corr`) and an
    /// independent signal of the same σ, so σ_s/σ_a = ratio and the correlation = corr.
    fn pair(ratio: f64, corr: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
        let a: Vec<f64> = (0..n).map(|k| (k as f64 * 0.05).sin() * 0.1).collect();
        // an independent signal orthogonal to a over the window: a cosine of another frequency,
        // then Gram–Schmidt against a, scaled to a's σ
        let raw: Vec<f64> = (0..n).map(|k| (k as f64 * 0.173 + 0.3).cos()).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (ma, mr) = (mean(&a), mean(&raw));
        let ac: Vec<f64> = a.iter().map(|x| x - ma).collect();
        let rc: Vec<f64> = raw.iter().map(|x| x - mr).collect();
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
        let proj = dot(&rc, &ac) / dot(&ac, &ac);
        let mut b: Vec<f64> = rc.iter().zip(&ac).map(|(r, x)| r - proj * x).collect();
        let scale = (dot(&ac, &ac) / dot(&b, &b)).sqrt();
        for x in &mut b {
            *x *= scale;
        }
        let s = ac
            .iter()
            .zip(&b)
            .map(|(x, y)| ratio * (corr * x + (1.0 - corr * corr).sqrt() * y))
            .collect();
        (s, a)
    }

    #[test]
    fn ratio_and_correlation_at_the_edges() {
        let r = IntegrityCheck::default();
        let judge = |ratio, corr| {
            let (s, a) = pair(ratio, corr, 600);
            r.compare_axis(34, &s, &a, 0, 0.005).unwrap()
        };
        let t = judge(3.1, 0.45);
        assert!(
            (t.ratio - 3.1).abs() < 1e-6 && (t.correlation - 0.45).abs() < 1e-6,
            "{t:?}"
        );
        assert!(t.fails);
        assert!(!judge(2.9, 0.45).fails);
        assert!(!judge(3.1, 0.55).fails);
        assert!(!judge(2.9, 0.55).fails);
        // the other direction: the state moves 3.1× less than the command
        assert!(judge(1.0 / 3.1, 0.45).fails);
        assert!(!judge(1.0 / 2.9, 0.45).fails);
        // a still command is not judged
        let flat = vec![0.3; 100];
        assert!(r.compare_axis(0, &flat, &flat, 2, 0.005).is_none());
    }

    #[test]
    fn the_lag_search_finds_a_delayed_state() {
        let r = IntegrityCheck::default();
        let a: Vec<f64> = (0..300).map(|k| (k as f64 * 0.07).sin() * 0.1).collect();
        // the state reaches the command two frames later
        let s: Vec<f64> = (0..300usize).map(|k| a[k.saturating_sub(2)]).collect();
        let t = r.compare_axis(0, &s, &a, 3, 0.005).unwrap();
        assert_eq!(t.lag, -2);
        assert!(t.correlation > 0.999);
    }

    fn table(n: usize, fps: f64) -> SignalTable {
        SignalTable {
            episode_id: wamdata_manifests::EpisodeId::derive("robocoin", "x").unwrap(),
            timestamps_s: (0..n).map(|k| k as f64 / fps).collect(),
            native_index: (0..n as u64).collect(),
            native_time_s: (0..n).map(|k| k as f64 / fps).collect(),
            action: vec![[0.0; 80]; n],
            action_mask: vec![wamdata_manifests::SlotMask::EMPTY; n],
            state: vec![[0.0; 80]; n],
            state_mask: vec![wamdata_manifests::SlotMask::EMPTY; n],
            native: vec![],
        }
    }

    #[test]
    fn misaligned_frames_by_clock_gap_and_missing_frame() {
        let r = IntegrityCheck::default();
        let fps = 30.0;
        let mut s = table(100, fps);
        // rows 10..15 stamped 0.75 of a period late; row 40 0.4 late (within half a period)
        for k in 10..15 {
            s.native_time_s[k] += 0.75 / fps;
        }
        s.native_time_s[40] += 0.4 / fps;
        let pts: Vec<f64> = (0..100).map(|k| k as f64 / fps).collect();
        fn cam(pts: Option<&[f64]>, expected: u64) -> AlignedCamera<'_> {
            AlignedCamera {
                frames: &CameraFrames::Native,
                video_pts: pts,
                expected,
                own_period_s: 1.0 / 30.0,
            }
        }
        let m = r.misaligned_frames(&s, &[cam(Some(&pts), 100), cam(None, 100)], fps);
        let bad: Vec<usize> = (0..100).filter(|&k| m[k]).collect();
        assert_eq!(bad, (10..15).collect::<Vec<_>>());
        // a stream of 98 frames for 100 signal rows: the last two rows have no picture
        let short = &pts[..98];
        let m = r.misaligned_frames(&table(100, fps), &[cam(Some(short), 98)], fps);
        assert_eq!((0..100).filter(|&k| m[k]).collect::<Vec<_>>(), vec![98, 99]);
        // frames lost to a decode failure (the stream declares 100) are not misalignment
        let m = r.misaligned_frames(&table(100, fps), &[cam(Some(short), 100)], fps);
        assert!(m.iter().all(|&x| !x));
        // a gap in the signal: the grid frame takes a sample 2 periods away
        let mut g = table(100, fps);
        g.native_index[50] = 48;
        g.native_time_s[50] = 48.0 / fps;
        let m = r.misaligned_frames(&g, &[], fps);
        assert_eq!((0..100).filter(|&k| m[k]).collect::<Vec<_>>(), vec![50]);
    }

    /// A 15 Hz camera on a 30 Hz clock: the image each frame shows and its recorded skew are
    /// judged, against half the camera's own interval, not image `k` against frame `k`.
    #[test]
    fn a_camera_with_its_own_images_is_judged_on_the_image_shown() {
        let r = IntegrityCheck::default();
        let fps = 30.0;
        let s = table(150, fps);
        // frame k shows image k / 2: even frames exactly, odd frames half a camera period off
        let image: Vec<u64> = (0..150).map(|k| k / 2).collect();
        let mut skew_s: Vec<f64> = (0..150)
            .map(|k| if k % 2 == 0 { 0.0 } else { 1.0 / 30.0 })
            .collect();
        let own = |image: &[u64], skew_s: &[f64]| CameraFrames::Own {
            image: image.to_vec(),
            skew_s: skew_s.to_vec(),
        };
        let frames = own(&image, &skew_s);
        // image pts of the sequence are not the measure (a bag camera is an image sequence)
        let cam = |frames| AlignedCamera {
            frames,
            video_pts: None,
            expected: 75,
            own_period_s: 5.0 / 74.0,
        };
        let m = r.misaligned_frames(&s, &[cam(&frames)], fps);
        assert!(m.iter().all(|&x| !x), "half a camera interval is aligned");
        // the same skews judged against the native period would flag every odd frame
        let native_period = AlignedCamera {
            own_period_s: 1.0 / fps,
            ..cam(&frames)
        };
        let m = r.misaligned_frames(&s, &[native_period], fps);
        assert_eq!(m.iter().filter(|&&x| x).count(), 75);
        // a gap of images: frames 60..70 show images 40 ms or more away
        for x in &mut skew_s[60..70] {
            *x = 0.04;
        }
        let frames = own(&image, &skew_s);
        let m = r.misaligned_frames(&s, &[cam(&frames)], fps);
        assert_eq!(
            (0..150).filter(|&k| m[k]).collect::<Vec<_>>(),
            (60..70).collect::<Vec<_>>()
        );
        // an image index past the camera's count is misaligned
        let mut past = image.clone();
        past[149] = 75;
        let frames = own(&past, &vec![0.0; 150]);
        let m = r.misaligned_frames(&s, &[cam(&frames)], fps);
        assert_eq!((0..150).filter(|&k| m[k]).collect::<Vec<_>>(), vec![149]);
    }

    #[test]
    fn misalignment_at_the_edges() {
        let r = IntegrityCheck::default();
        for (bad, expect) in [(19usize, false), (21, true)] {
            let mut m = vec![false; 1000];
            for x in m.iter_mut().take(bad) {
                *x = true;
            }
            let mut ev = Vec::new();
            assert_eq!(r.alignment(&m, &mut ev).is_some(), expect, "{bad}");
            assert!((ev[0].value - bad as f64 / 1000.0).abs() < 1e-12);
        }
    }
}
