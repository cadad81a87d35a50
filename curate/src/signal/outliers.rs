//! `JerkSpike` (SPEC §4 step 2): robust median–MAD screens on the end-effector position, per
//! arm and axis, on the target-fps grid.
//!
//! - **Spike**: a single-frame excursion. The residual of frame `k` is its distance to the
//!   median of the five frames `k − 2 … k + 2` (itself included, so that a step — two frames
//!   on one side, three on the other — leaves a zero residual on both sides); a frame whose residual is more than
//!   `spike_mads` robust σ (1.4826 · MAD of the episode's residuals) from their median **and**
//!   larger than `min_spike_m` **and** more than `spike_motion_ratio` × the largest single-frame
//!   motion around it (`|x[k−1] − x[k−2]|`, `|x[k+2] − x[k+1]|`) is a hit
//!   (`signal.spike_outlier`). The last condition keeps fast smooth motion apart: at the turning
//!   point of a quick swing the five-frame median lags the peak by about one frame of motion,
//!   while a spike jumps far beyond what the arm moves in a frame.
//! - **Jerk**: the third difference `x[k+2] − 3x[k+1] + 3x[k] − x[k−1]` (centred between `k`
//!   and `k + 1`), screened the same way with `jerk_mads` and `min_jerk_m`. A step between two
//!   frames gives three consecutive hits (`h, −2h, h`): each run of consecutive hits marks the
//!   two frames around its largest one (`signal.jerk_outlier`). Jerk hits within `spike_guard` frames of a spike
//!   are the spike's echo and are not reported twice.
//!
//! **What a hit does.** Its frames are removed; in mid-episode that splits the episode into
//! segments (crate::episode), at an end it trims. A burst of many hits is not special-cased: the
//! removed fraction goes to episode deletion like every other removal. The absolute floors keep
//! noise-free (simulated) tracks, whose MAD is ~0, from turning rounding into outliers.
//!
//! **The robust scale when the MAD is 0.** On smooth motion most five-frame-median residuals
//! (and many third differences of a slowly varying track) are exactly 0, so the MAD is 0 and
//! every non-zero value would have an infinite z: the z-screen would mean nothing and the
//! absolute floor would be the only test left. The scale then falls back to the mean absolute
//! deviation (× 1.2533, its consistency factor for a normal distribution; Iglewicz and
//! Hoaglin's modified z-score), and is never below `min_sigma_m` (the resolution of a position
//! sensor), so z is finite and compares a value with what the episode's other frames do.

use serde::{Deserialize, Serialize};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::{Evidence, FrameRange};

use super::kinematics::Kinematics;
use crate::episode::runs_of;
use crate::vision::rules::Finding;

/// The rule's configuration (`[signal.outliers]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JerkSpike {
    /// Spike threshold in robust σ.
    pub spike_mads: f64,
    /// Smallest spike (m).
    pub min_spike_m: f64,
    /// Jerk threshold in robust σ.
    pub jerk_mads: f64,
    /// Smallest jerk (m per frame³ on the target grid).
    pub min_jerk_m: f64,
    /// Jerk hits this close (frames) to a spike are not reported.
    pub spike_guard: usize,
    /// A spike exceeds this × the single-frame motion around it.
    pub spike_motion_ratio: f64,
    /// The smallest robust σ (m): the scale a z is measured in never falls below it, so a
    /// noise-free track does not give infinite z.
    pub min_sigma_m: f64,
}

impl Default for JerkSpike {
    fn default() -> Self {
        JerkSpike {
            spike_mads: 12.0,
            min_spike_m: 0.01,
            jerk_mads: 12.0,
            min_jerk_m: 0.01,
            spike_guard: 3,
            spike_motion_ratio: 3.0,
            min_sigma_m: 1e-4,
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    }
}

/// The robust σ of values around their median `med`: 1.4826 × MAD; where the MAD is 0,
/// 1.2533 × the mean absolute deviation; never below `min_sigma` (see the module docs).
fn robust_sigma(values: &[(usize, f64)], med: f64, min_sigma: f64) -> f64 {
    let mut dev: Vec<f64> = values.iter().map(|x| (x.1 - med).abs()).collect();
    let mad = 1.4826 * median(&mut dev);
    let sigma = if mad > 0.0 || dev.is_empty() {
        mad
    } else {
        1.253_314 * dev.iter().sum::<f64>() / dev.len() as f64
    };
    // a configured floor of 0 still leaves z finite
    sigma.max(min_sigma).max(1e-12)
}

/// Indices whose value is beyond `k` robust σ of the series and beyond `floor`, with the
/// largest robust z found among the values beyond `floor`.
fn screen(values: &[(usize, f64)], k: f64, floor: f64, min_sigma: f64) -> (Vec<usize>, f64) {
    let mut v: Vec<f64> = values.iter().map(|x| x.1).collect();
    let med = median(&mut v);
    let sigma = robust_sigma(values, med, min_sigma);
    let mut hits = Vec::new();
    let mut zmax = 0.0f64;
    for &(i, x) in values {
        let z = (x - med).abs() / sigma;
        if x.abs() > floor {
            zmax = zmax.max(z);
            if z > k {
                hits.push(i);
            }
        }
    }
    (hits, zmax)
}

impl JerkSpike {
    /// The spike and jerk hits of an episode as target-frame findings (sorted by start).
    pub fn detect(&self, kin: &Kinematics, ev: &mut Vec<Evidence>) -> Vec<Finding> {
        let n = kin.len();
        let mut spike = vec![false; n];
        let mut jerk = vec![false; n];
        let (mut zs, mut zj) = (0.0f64, 0.0f64);
        if n >= 5 {
            for arm in &kin.arms {
                for axis in 0..3 {
                    let x: Vec<f64> = arm.pos.iter().map(|p| p[axis]).collect();
                    let resid: Vec<(usize, f64)> = (2..n - 2)
                        .map(|k| {
                            let mut nb = [x[k - 2], x[k - 1], x[k], x[k + 1], x[k + 2]];
                            (k, x[k] - median(&mut nb))
                        })
                        .collect();
                    let (hits, z) =
                        screen(&resid, self.spike_mads, self.min_spike_m, self.min_sigma_m);
                    zs = zs.max(z);
                    for k in hits {
                        let around = (x[k - 1] - x[k - 2]).abs().max((x[k + 2] - x[k + 1]).abs());
                        let r = (x[k] - {
                            let mut nb = [x[k - 2], x[k - 1], x[k], x[k + 1], x[k + 2]];
                            median(&mut nb)
                        })
                        .abs();
                        if r > self.spike_motion_ratio * around {
                            spike[k] = true;
                        }
                    }
                    let third: Vec<(usize, f64)> = (1..n - 2)
                        .map(|k| (k, x[k + 2] - 3.0 * x[k + 1] + 3.0 * x[k] - x[k - 1]))
                        .collect();
                    let (hits, z) =
                        screen(&third, self.jerk_mads, self.min_jerk_m, self.min_sigma_m);
                    zj = zj.max(z);
                    // each run of consecutive hits marks the two frames around its peak
                    let mut i = 0;
                    while i < hits.len() {
                        let mut j = i;
                        while j + 1 < hits.len() && hits[j + 1] == hits[j] + 1 {
                            j += 1;
                        }
                        let peak = hits[i..=j]
                            .iter()
                            .copied()
                            .max_by(|&a, &b| {
                                third[a - 1]
                                    .1
                                    .abs()
                                    .total_cmp(&third[b - 1].1.abs())
                                    .then(b.cmp(&a))
                            })
                            .unwrap_or(hits[i]);
                        jerk[peak] = true;
                        jerk[peak + 1] = true;
                        i = j + 1;
                    }
                }
            }
        }
        ev.push(Evidence {
            name: "outliers.max_spike_z".into(),
            value: zs,
        });
        ev.push(Evidence {
            name: "outliers.max_jerk_z".into(),
            value: zj,
        });
        // the spike's echo in the jerk screen
        for k in (0..n).filter(|&k| spike[k]) {
            let (a, b) = (
                k.saturating_sub(self.spike_guard),
                (k + self.spike_guard + 1).min(n),
            );
            for j in &mut jerk[a..b] {
                *j = false;
            }
        }
        let mut out: Vec<Finding> = runs_of(&spike)
            .into_iter()
            .map(|range| Finding {
                range,
                reason: Reason::SpikeOutlier,
            })
            .chain(runs_of(&jerk).into_iter().map(|range| Finding {
                range,
                reason: Reason::JerkOutlier,
            }))
            .collect();
        out.sort_by_key(|f| (f.range.start, f.range.end));
        out
    }
}

/// Helper for tests and callers: the frames of findings.
pub fn frames_of(f: &[Finding]) -> Vec<FrameRange> {
    f.iter().map(|x| x.range).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::kinematics::ArmTrack;

    fn noisy(n: usize, seed: u64) -> Vec<[f64; 3]> {
        // a smooth motion plus deterministic pseudo-noise of 0.3 mm
        let mut s = seed;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.001
        };
        (0..n)
            .map(|k| {
                let t = k as f64 / 15.0;
                [
                    0.4 + 0.1 * (0.7 * t).sin() + noise(),
                    0.1 * (0.5 * t).cos() + noise(),
                    0.3 + 0.05 * (0.9 * t).sin() + noise(),
                ]
            })
            .collect()
    }

    fn kin(pos: Vec<[f64; 3]>) -> Kinematics {
        Kinematics {
            t: (0..pos.len()).map(|k| k as f64 / 15.0).collect(),
            arms: vec![ArmTrack {
                block: 0,
                pos,
                rot: None,
            }],
        }
    }

    /// A noise-free smooth track: the five-frame-median residual is 0 wherever the motion is
    /// monotone, so the MAD is 0 (the case that used to give z = 1e9).
    fn smooth(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|k| {
                let t = k as f64 / 15.0;
                [
                    0.4 + 0.2 * (0.9 * t).sin(),
                    0.1,
                    0.3 + 0.1 * (0.6 * t).cos(),
                ]
            })
            .collect()
    }

    #[test]
    fn the_robust_scale_falls_back_when_the_mad_is_zero() {
        // most values 0, a few not: MAD 0, mean absolute deviation 0.004 / 100 per value
        let mut v: Vec<(usize, f64)> = (0..100).map(|i| (i, 0.0)).collect();
        v[10].1 = 0.002;
        v[50].1 = -0.002;
        let s = robust_sigma(&v, 0.0, 1e-6);
        assert!((s - 1.253_314 * 0.004 / 100.0).abs() < 1e-12, "{s}");
        // the floor: all values equal
        let flat: Vec<(usize, f64)> = (0..50).map(|i| (i, 0.25)).collect();
        assert_eq!(robust_sigma(&flat, 0.25, 1e-4), 1e-4);
        // an ordinary series keeps its MAD scale
        let spread: Vec<(usize, f64)> = (0..101).map(|i| (i, i as f64 * 1e-3)).collect();
        let s = robust_sigma(&spread, 0.05, 1e-4);
        assert!((s - 1.4826 * 0.025).abs() < 1e-9, "{s}");
        // z is finite and relative to the series: the 2 mm values are ~40 σ, not infinite
        let (_, z) = screen(&v, 12.0, 0.0, 1e-6);
        assert!(
            z.is_finite() && (z - 0.002 / (1.253_314 * 4e-5)).abs() < 1e-6,
            "{z}"
        );
    }

    #[test]
    fn smooth_motion_has_finite_z_and_a_spike_on_it_is_still_found() {
        let r = JerkSpike::default();
        let mut ev = Vec::new();
        assert!(r.detect(&kin(smooth(300)), &mut ev).is_empty());
        for e in &ev {
            assert!(e.value.is_finite() && e.value < 1e6, "{e:?}");
        }
        // on the still axis, where the residuals are all 0 but this one
        let mut p = smooth(300);
        p[120][1] += 0.02;
        let mut ev = Vec::new();
        let f = r.detect(&kin(p), &mut ev);
        assert_eq!(
            f,
            vec![Finding {
                range: FrameRange {
                    start: 120,
                    end: 121
                },
                reason: Reason::SpikeOutlier
            }]
        );
        let z = ev
            .iter()
            .find(|e| e.name == "outliers.max_spike_z")
            .unwrap();
        assert!(z.value.is_finite() && z.value > r.spike_mads, "{z:?}");
        // a 2 mm excursion on the same track: its residual and its largest third difference
        // (3 × 2 mm) stay below the 1 cm floors
        let mut p = smooth(300);
        p[120][1] += 0.002;
        assert!(r.detect(&kin(p), &mut Vec::new()).is_empty());
    }

    #[test]
    fn a_spike_a_jerk_and_clean_motion() {
        let r = JerkSpike::default();
        assert!(r.detect(&kin(noisy(300, 1)), &mut Vec::new()).is_empty());
        let mut p = noisy(300, 2);
        p[150][2] += 0.15;
        let f = r.detect(&kin(p), &mut Vec::new());
        assert_eq!(
            f,
            vec![Finding {
                range: FrameRange {
                    start: 150,
                    end: 151
                },
                reason: Reason::SpikeOutlier
            }]
        );
        // a 3 cm step between frames 150 and 151 that stays
        let mut p = noisy(300, 3);
        for q in &mut p[151..] {
            q[1] += 0.03;
        }
        let f = r.detect(&kin(p), &mut Vec::new());
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(f[0].reason, Reason::JerkOutlier);
        assert_eq!(
            f[0].range,
            FrameRange {
                start: 150,
                end: 152
            },
            "{f:?}"
        );
    }
}
