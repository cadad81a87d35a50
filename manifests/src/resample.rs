//! Resampling on timestamps (SPEC §3, FORMATS.md §10 Q5): every source is brought to its recipe
//! rate (egocentric 30, AgiBot 15, RoboCOIN 30, DROID 10, InternData-A1 30) by timestamps, not by
//! frame counts, because timestamps jitter (AgiBot: 14–53 ms between 30 Hz samples).
//!
//! The target grid starts at the first native timestamp, `t_k = t_0 + k / fps`, and ends at the
//! last grid time not after the last native timestamp. Each grid time takes the **nearest** native
//! sample (ties to the earlier one) — values are picked, never interpolated, so a gripper command
//! or a rotation is never invented — and the distance to it is recorded; a grid time farther than
//! `max_skew_s` from any native sample (a gap in the recording) is reported as not covered, for
//! the integrity check to count.

/// Where each target frame comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Resampling {
    /// Target frame times, seconds (same origin as the native timestamps).
    pub times: Vec<f64>,
    /// For each target frame, the native sample it takes.
    pub source_index: Vec<usize>,
    /// For each target frame, |target time − native time| in seconds.
    pub skew_s: Vec<f64>,
    /// Target frames whose nearest native sample is farther than the allowed skew.
    pub uncovered: Vec<usize>,
}

/// Why no resampling could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResampleError {
    /// No native sample.
    #[error("no native timestamps")]
    Empty,
    /// The target rate is not a positive number.
    #[error("target fps must be positive, got {0}")]
    BadRate(f64),
    /// Timestamps that are not finite or not strictly increasing (checked by the readers first).
    #[error("native timestamps must be finite and strictly increasing (frame {0})")]
    NotIncreasing(usize),
    /// More target frames than the bound (a corrupt timestamp far in the future).
    #[error("{0} target frames is beyond the bound; a timestamp is likely corrupt")]
    TooMany(u64),
}

/// Distances closer than this (seconds) count as a tie.
const TIE_S: f64 = 1e-9;

/// The most target frames one episode may have (≈ 92 hours at 30 fps).
pub const MAX_TARGET_FRAMES: u64 = 10_000_000;

/// Maps native timestamps onto the target-fps grid (see the module docs). `max_skew_s` is
/// typically half a native frame period.
pub fn resample(
    native: &[f64],
    target_fps: f64,
    max_skew_s: f64,
) -> Result<Resampling, ResampleError> {
    if !(target_fps.is_finite() && target_fps > 0.0) {
        return Err(ResampleError::BadRate(target_fps));
    }
    let (&t0, &t_last) = match (native.first(), native.last()) {
        (Some(a), Some(b)) => (a, b),
        _ => return Err(ResampleError::Empty),
    };
    for (i, w) in native.windows(2).enumerate() {
        if !(w[0].is_finite() && w[1].is_finite()) || w[1] <= w[0] {
            return Err(ResampleError::NotIncreasing(i + 1));
        }
    }
    if !t0.is_finite() {
        return Err(ResampleError::NotIncreasing(0));
    }
    // Grid times are computed as t0 + k/fps (no accumulated rounding); a tolerance of 1e-9 s keeps
    // a grid time that lands on the last sample up to rounding.
    let span = t_last - t0;
    let n = (span * target_fps + 1e-9).floor() as u64 + 1;
    if n > MAX_TARGET_FRAMES {
        return Err(ResampleError::TooMany(n));
    }
    let n = n as usize;
    let mut times = Vec::with_capacity(n);
    let mut source_index = Vec::with_capacity(n);
    let mut skew_s = Vec::with_capacity(n);
    let mut uncovered = Vec::new();
    let mut j = 0usize;
    for k in 0..n {
        let t = t0 + k as f64 / target_fps;
        // Advance while the next native sample is closer by more than TIE_S (so ties, up to
        // floating-point rounding, stay on the earlier sample).
        while j + 1 < native.len() && (native[j + 1] - t).abs() < (native[j] - t).abs() - TIE_S {
            j += 1;
        }
        let skew = (native[j] - t).abs();
        if skew > max_skew_s {
            uncovered.push(k);
        }
        times.push(t);
        source_index.push(j);
        skew_s.push(skew);
    }
    Ok(Resampling {
        times,
        source_index,
        skew_s,
        uncovered,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn regular(n: usize, fps: f64) -> Vec<f64> {
        (0..n).map(|i| i as f64 / fps).collect()
    }

    #[test]
    fn regular_rates() {
        // 30 → 15: every second frame.
        let r = resample(&regular(300, 30.0), 15.0, 0.5 / 30.0).unwrap();
        assert_eq!(r.times.len(), 150);
        assert_eq!(r.source_index[..4], [0, 2, 4, 6]);
        assert!(r.uncovered.is_empty());
        // 15 → 10 (DROID): 0, 1.5→1 (tie to the earlier), 3, 4.5→4, ...
        let r = resample(&regular(150, 15.0), 10.0, 0.5 / 15.0).unwrap();
        assert_eq!(r.times.len(), 100);
        assert_eq!(r.source_index[..5], [0, 1, 3, 4, 6]);
        assert!(r.skew_s.iter().all(|&s| s <= 0.5 / 15.0 + 1e-12));
        // Same rate: identity.
        let r = resample(&regular(10, 30.0), 30.0, 0.5 / 30.0).unwrap();
        assert_eq!(r.source_index, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn gaps_are_reported_not_filled() {
        let mut t = regular(30, 30.0);
        t.extend((45..60).map(|i| i as f64 / 30.0)); // half a second missing
        let r = resample(&t, 30.0, 0.5 / 30.0).unwrap();
        assert_eq!(r.times.len(), 60);
        // 1.0 s … 1.467 s are more than half a period from the samples at 0.967 s and 1.5 s.
        assert_eq!(r.uncovered, (30..45).collect::<Vec<_>>());
    }

    #[test]
    fn bad_inputs() {
        assert_eq!(resample(&[], 30.0, 0.1), Err(ResampleError::Empty));
        assert_eq!(
            resample(&[0.0, 0.1], 0.0, 0.1),
            Err(ResampleError::BadRate(0.0))
        );
        assert_eq!(
            resample(&[0.0, 0.1, 0.1], 30.0, 0.1),
            Err(ResampleError::NotIncreasing(2))
        );
        assert_eq!(
            resample(&[0.0, f64::NAN], 30.0, 0.1),
            Err(ResampleError::NotIncreasing(1))
        );
        assert!(matches!(
            resample(&[0.0, 1e9], 30.0, 0.1),
            Err(ResampleError::TooMany(_))
        ));
    }

    proptest! {
        #[test]
        fn jittery_timestamps(
            jitter in prop::collection::vec(-0.4f64..0.4, 10..400),
            native_fps in prop::sample::select(vec![15.0, 25.0, 30.0]),
            target_fps in prop::sample::select(vec![10.0, 15.0, 30.0]),
        ) {
            let period = 1.0 / native_fps;
            let native: Vec<f64> = jitter.iter().enumerate().map(|(i, j)| (i as f64 + j) * period).collect();
            let r = resample(&native, target_fps, 0.5 * period).unwrap();
            // Grid covers [t0, t_last], evenly spaced, and the indices never go back.
            let span = native[native.len() - 1] - native[0];
            prop_assert_eq!(r.times.len(), (span * target_fps + 1e-9).floor() as usize + 1);
            prop_assert!(*r.times.last().unwrap() <= native[native.len() - 1] + 1e-9);
            prop_assert!(r.source_index.windows(2).all(|w| w[0] <= w[1]));
            // Each pick is the nearest sample.
            for (k, &j) in r.source_index.iter().enumerate() {
                let t = r.times[k];
                let best = native.iter().map(|n| (n - t).abs()).fold(f64::INFINITY, f64::min);
                prop_assert!((r.skew_s[k] - best).abs() <= 1e-9);
                prop_assert_eq!(r.skew_s[k], (native[j] - t).abs());
            }
            // Jitter below 0.4 of a period keeps every grid time within 0.9 periods of a sample.
            prop_assert!(r.skew_s.iter().all(|&s| s <= 0.9 * period + 1e-12));
        }
    }
}
