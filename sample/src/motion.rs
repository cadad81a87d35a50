//! Robot and hand motion: smooth trajectories on a warped clock, so that idle spans, pauses and
//! drifts are exact and known.
//!
//! A trajectory is a function of *motion time* τ; the wall clock advances τ at rate 1 while the
//! robot moves and at a small or zero rate inside a static span, with 0.3 s smoothstep ramps
//! outside the span so that starting and stopping are not jerk outliers. Poses are
//! position (m, base frame: x forward, y left, z up), extrinsic "xyz" Euler angles (rad) and
//! gripper closure (0 open, 1 closed).

use crate::rng::Stream;

/// A span of wall time in which the robot is (nearly) static.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticSpan {
    /// Start, seconds from the episode start.
    pub start_s: f64,
    /// End, seconds.
    pub end_s: f64,
    /// Motion rate inside the span relative to normal motion (0 = frozen in place; 0.05 = a slow
    /// drift).
    pub rate: f64,
}

/// The ramp length around a static span, seconds.
pub const RAMP_S: f64 = 0.3;

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The clock rate dτ/dt at wall time `t`.
pub fn clock_rate(spans: &[StaticSpan], t: f64) -> f64 {
    let mut r = 1.0f64;
    for s in spans {
        let inside = if t < s.start_s {
            smoothstep((t - (s.start_s - RAMP_S)) / RAMP_S)
        } else if t < s.end_s {
            1.0
        } else {
            1.0 - smoothstep((t - s.end_s) / RAMP_S)
        };
        let local = 1.0 + (s.rate - 1.0) * inside;
        r = r.min(local);
    }
    r
}

/// Motion time at each wall time `ts` (increasing), integrated with a fine step.
pub fn motion_times(spans: &[StaticSpan], ts: &[f64]) -> Vec<f64> {
    const DT: f64 = 1e-3;
    let mut out = Vec::with_capacity(ts.len());
    let (mut t, mut tau) = (0.0f64, 0.0f64);
    for &target in ts {
        while t + DT <= target {
            tau += clock_rate(spans, t + DT * 0.5) * DT;
            t += DT;
        }
        let rest = target - t;
        out.push(tau + clock_rate(spans, t + rest * 0.5) * rest.max(0.0));
    }
    out
}

/// One arm's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPose {
    /// Position, m.
    pub pos: [f64; 3],
    /// Extrinsic "xyz" Euler angles, rad.
    pub euler: [f64; 3],
    /// Gripper closure in [0, 1].
    pub closure: f64,
}

/// The smooth trajectory of one arm as a function of motion time.
#[derive(Debug, Clone)]
pub struct ArmTrajectory {
    centre: [f64; 3],
    amp: [[f64; 2]; 3],
    omega: [f64; 2],
    phase: [[f64; 2]; 3],
    euler0: [f64; 3],
    euler_amp: [f64; 3],
    euler_phase: [f64; 3],
    grip_omega: f64,
    grip_phase: f64,
}

impl ArmTrajectory {
    /// A random trajectory for arm `side` (0 left, 1 right); nominal speeds are 6–15 cm/s.
    pub fn new(rng: &mut Stream, side: usize) -> ArmTrajectory {
        let y = if side == 0 { 0.22 } else { -0.22 };
        let mut amp = [[0.0; 2]; 3];
        let mut phase = [[0.0; 2]; 3];
        for k in 0..3 {
            amp[k] = [rng.range(0.05, 0.09), rng.range(0.01, 0.025)];
            phase[k] = [
                rng.range(0.0, std::f64::consts::TAU),
                rng.range(0.0, std::f64::consts::TAU),
            ];
        }
        amp[2][0] *= 0.6;
        ArmTrajectory {
            centre: [0.42, y, 0.22],
            amp,
            omega: [rng.range(0.9, 1.3), rng.range(2.2, 2.9)],
            phase,
            euler0: [
                rng.range(-0.2, 0.2),
                rng.range(0.3, 0.7),
                rng.range(-0.4, 0.4),
            ],
            euler_amp: [
                rng.range(0.1, 0.25),
                rng.range(0.1, 0.2),
                rng.range(0.2, 0.4),
            ],
            euler_phase: [
                rng.range(0.0, std::f64::consts::TAU),
                rng.range(0.0, std::f64::consts::TAU),
                rng.range(0.0, std::f64::consts::TAU),
            ],
            grip_omega: rng.range(0.8, 1.2),
            grip_phase: rng.range(0.0, std::f64::consts::TAU),
        }
    }

    /// The pose at motion time `tau`.
    pub fn pose(&self, tau: f64) -> ArmPose {
        let mut pos = self.centre;
        for k in 0..3 {
            for m in 0..2 {
                pos[k] += self.amp[k][m] * (self.omega[m] * tau + self.phase[k][m]).sin();
            }
        }
        let mut euler = self.euler0;
        for k in 0..3 {
            euler[k] += self.euler_amp[k] * (0.7 * tau + self.euler_phase[k]).sin();
        }
        let closure = 0.5 - 0.45 * (self.grip_omega * tau + self.grip_phase).cos();
        ArmPose {
            pos,
            euler,
            closure,
        }
    }

    /// The position's deviation from the centre along axis `k` with another set of phases and
    /// frequencies: an independent signal of the same amplitude (for untracked state).
    pub fn independent(&self, tau: f64, k: usize) -> f64 {
        let mut d = 0.0;
        for m in 0..2 {
            d += self.amp[k][m] * (self.omega[m] * 1.37 * tau + self.phase[k][m] * 2.1 + 1.0).sin();
        }
        d
    }

    /// The centre position.
    pub fn centre(&self) -> [f64; 3] {
        self.centre
    }
}

/// Mean translation speed (m/s) of `positions` sampled at `ts` over `[i0, i1)`.
pub fn mean_speed(positions: &[[f64; 3]], ts: &[f64], i0: usize, i1: usize) -> f64 {
    let (mut dist, mut time) = (0.0, 0.0);
    for i in i0.max(1)..i1.min(positions.len()) {
        let d: f64 = (0..3)
            .map(|k| (positions[i][k] - positions[i - 1][k]).powi(2))
            .sum();
        dist += d.sqrt();
        time += ts[i] - ts[i - 1];
    }
    if time > 0.0 { dist / time } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_spans_hold_the_pose_and_ramps_are_smooth() {
        let spans = [StaticSpan {
            start_s: 1.0,
            end_s: 2.0,
            rate: 0.0,
        }];
        let ts: Vec<f64> = (0..120).map(|i| i as f64 / 30.0).collect();
        let tau = motion_times(&spans, &ts);
        // inside the span τ does not move
        assert!((tau[31] - tau[59]).abs() < 1e-9, "{} {}", tau[31], tau[59]);
        // outside it advances at rate 1
        assert!((tau[110] - tau[100] - 10.0 / 30.0).abs() < 1e-6);
        // monotone
        assert!(tau.windows(2).all(|w| w[1] >= w[0]));
        let mut rng = Stream::new(1, "arm");
        let arm = ArmTrajectory::new(&mut rng, 1);
        let pos: Vec<[f64; 3]> = tau.iter().map(|&t| arm.pose(t).pos).collect();
        let moving = mean_speed(&pos, &ts, 70, 120);
        assert!((0.04..0.3).contains(&moving), "{moving}");
        assert!(mean_speed(&pos, &ts, 31, 60) < 1e-9);
    }

    #[test]
    fn drift_rate_scales_speed() {
        let spans = [StaticSpan {
            start_s: 0.0,
            end_s: 3.0,
            rate: 0.1,
        }];
        let ts: Vec<f64> = (0..150).map(|i| i as f64 / 30.0).collect();
        let tau = motion_times(&spans, &ts);
        assert!((tau[60] - tau[30] - 0.1).abs() < 1e-6);
        assert!(tau[149] - tau[120] > 0.9);
    }
}
