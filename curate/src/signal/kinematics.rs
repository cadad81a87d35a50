//! End-effector kinematics from the unified state (SPEC §3 slots): per-arm positions and
//! rotations, single-frame deltas, geodesic angles and the noise-robust mean rates the idle and
//! cross-check rules confirm with.
//!
//! An arm counts when its three position slots are valid on every frame of the episode
//! (`state_mask`); its rotation counts when its six rotation slots are too. Joint-only data
//! (no end-effector slots) has no arm here, and the rules that need one do not run.

use wamdata_manifests::action_space::{LEFT_ARM_START, RIGHT_ARM_START};
use wamdata_manifests::rotation::{Mat3, mat_mul, rot6_to_matrix, transpose};
use wamdata_manifests::signals::SignalTable;

/// Offsets inside an arm block (SPEC §3): position 0–2, 6D rotation 3–8.
const POS: usize = 0;
const ROT: usize = 3;

/// One arm's end-effector track on the target-fps grid.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmTrack {
    /// First slot of the arm block (0 left, 34 right).
    pub block: usize,
    /// Positions per frame, metres.
    pub pos: Vec<[f64; 3]>,
    /// Rotation matrices per frame, when the rotation slots are mapped.
    pub rot: Option<Vec<Mat3>>,
}

/// The end-effector tracks of an episode's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematics {
    /// Frame times, seconds.
    pub t: Vec<f64>,
    /// The arms whose position slots are valid on every frame.
    pub arms: Vec<ArmTrack>,
}

/// The six 6D slots of frame `f` at `start`, as f64.
fn rot6(v: &[f32; 80], start: usize) -> [f64; 6] {
    let mut r = [0.0; 6];
    for (k, x) in r.iter_mut().enumerate() {
        *x = f64::from(v[start + k]);
    }
    r
}

impl Kinematics {
    /// The state's end-effector tracks (see the module docs for which arms count). A 6D value
    /// that does not orthonormalise (degenerate columns) drops that arm's rotation.
    pub fn of_state(s: &SignalTable) -> Kinematics {
        Self::of(&s.timestamps_s, &s.state, &s.state_mask)
    }

    /// The action's end-effector tracks (the commanded poses).
    pub fn of_action(s: &SignalTable) -> Kinematics {
        Self::of(&s.timestamps_s, &s.action, &s.action_mask)
    }

    fn of(t: &[f64], values: &[[f32; 80]], masks: &[wamdata_manifests::SlotMask]) -> Kinematics {
        let mut arms = Vec::new();
        for block in [LEFT_ARM_START, RIGHT_ARM_START] {
            let all = |from: usize, n: usize| {
                !masks.is_empty() && masks.iter().all(|m| (from..from + n).all(|s| m.get(s)))
            };
            if !all(block + POS, 3) {
                continue;
            }
            let pos = values
                .iter()
                .map(|v| {
                    [
                        f64::from(v[block + POS]),
                        f64::from(v[block + POS + 1]),
                        f64::from(v[block + POS + 2]),
                    ]
                })
                .collect();
            let rot = if all(block + ROT, 6) {
                values
                    .iter()
                    .map(|v| rot6_to_matrix(rot6(v, block + ROT)).ok())
                    .collect::<Option<Vec<Mat3>>>()
            } else {
                None
            };
            arms.push(ArmTrack { block, pos, rot });
        }
        Kinematics {
            t: t.to_vec(),
            arms,
        }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Single-frame deltas: for frame `k ≥ 1`, the largest end-effector translation (metres)
    /// and the largest geodesic rotation (radians) of any arm between frames `k − 1` and `k`.
    /// Frame 0 gets frame 1's values (0 for a one-frame episode).
    pub fn deltas(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.len();
        let mut dp = vec![0.0; n];
        let mut dr = vec![0.0; n];
        for k in 1..n {
            for a in &self.arms {
                dp[k] = f64::max(dp[k], dist(a.pos[k - 1], a.pos[k]));
                if let Some(r) = &a.rot {
                    dr[k] = f64::max(dr[k], geodesic(&r[k - 1], &r[k]));
                }
            }
        }
        if n > 1 {
            dp[0] = dp[1];
            dr[0] = dr[1];
        }
        (dp, dr)
    }

    /// The path rates over frames `[a, b)`: the length of the path (m, and rad of geodesic
    /// rotation) through the means of consecutive blocks of `block` frames, divided by the time
    /// between the first and the last block's mean times; the largest over the arms. Unlike
    /// [`mean_rates`](Self::mean_rates), an arm that travels and comes back reads as moving.
    /// Averaging each block keeps sensor noise from reading as motion: per-axis noise σ adds
    /// about 2.3 σ / √`block` of path per block. A last block shorter than half a block joins
    /// the one before it; a run of fewer than two blocks falls back to the net motion between
    /// its ends (`mean_rates` with `block` end frames).
    pub fn path_rates(&self, a: usize, b: usize, block: usize) -> (f64, f64) {
        let b = b.min(self.len());
        let block = block.max(1);
        if b <= a + 1 {
            return (0.0, 0.0);
        }
        let mut blocks: Vec<std::ops::Range<usize>> = (a..b)
            .step_by(block)
            .map(|s| s..(s + block).min(b))
            .collect();
        if blocks.len() >= 2 && blocks[blocks.len() - 1].len() * 2 < block {
            let last = blocks.pop().unwrap_or(0..0);
            if let Some(prev) = blocks.last_mut() {
                prev.end = last.end;
            }
        }
        if blocks.len() < 2 {
            return self.mean_rates(a, b, block);
        }
        let mean_t =
            |r: &std::ops::Range<usize>| r.clone().map(|k| self.t[k]).sum::<f64>() / r.len() as f64;
        let dt = (mean_t(&blocks[blocks.len() - 1]) - mean_t(&blocks[0])).max(1e-9);
        let (mut vp, mut vr) = (0.0f64, 0.0f64);
        for arm in &self.arms {
            let means: Vec<[f64; 3]> = blocks
                .iter()
                .map(|r| {
                    let mut s = [0.0; 3];
                    for k in r.clone() {
                        for x in 0..3 {
                            s[x] += arm.pos[k][x];
                        }
                    }
                    s.map(|v| v / r.len() as f64)
                })
                .collect();
            let path: f64 = means.windows(2).map(|w| dist(w[0], w[1])).sum();
            vp = vp.max(path / dt);
            if let Some(rot) = &arm.rot {
                let rots: Option<Vec<Mat3>> = blocks
                    .iter()
                    .map(|r| mean_rotation(&rot[r.clone()]))
                    .collect();
                if let Some(rots) = rots {
                    let turn: f64 = rots.windows(2).map(|w| geodesic(&w[0], &w[1])).sum();
                    vr = vr.max(turn / dt);
                }
            }
        }
        (vp, vr)
    }

    /// The mean translation rate (m/s) and rotation rate (rad/s) over frames `[a, b)`: the
    /// largest over the arms of the net motion between the run's two ends divided by the time
    /// between them. Each end is the mean of up to `ends` frames (positions averaged, rotations
    /// averaged and re-orthonormalised), so sensor noise does not read as motion; a
    /// back-and-forth inside the run is not motion by this measure (the single-frame deltas
    /// see it). Runs shorter than two frames have rate 0.
    pub fn mean_rates(&self, a: usize, b: usize, ends: usize) -> (f64, f64) {
        let b = b.min(self.len());
        if b <= a + 1 {
            return (0.0, 0.0);
        }
        let m = ends.max(1).min((b - a) / 2).max(1);
        let (h0, h1) = (a..a + m, b - m..b);
        let mid = |r: &std::ops::Range<usize>| r.clone().map(|k| self.t[k]).sum::<f64>() / m as f64;
        let dt = (mid(&h1) - mid(&h0)).max(1e-9);
        let (mut vp, mut vr) = (0.0f64, 0.0f64);
        for arm in &self.arms {
            let mean_pos = |r: std::ops::Range<usize>| {
                let mut s = [0.0; 3];
                for k in r {
                    for x in 0..3 {
                        s[x] += arm.pos[k][x];
                    }
                }
                s.map(|v| v / m as f64)
            };
            vp = vp.max(dist(mean_pos(h0.clone()), mean_pos(h1.clone())) / dt);
            if let Some(rot) = &arm.rot {
                let mean_rot = |r: std::ops::Range<usize>| mean_rotation(&rot[r]);
                if let (Some(r0), Some(r1)) = (mean_rot(h0.clone()), mean_rot(h1.clone())) {
                    vr = vr.max(geodesic(&r0, &r1) / dt);
                }
            }
        }
        (vp, vr)
    }
}

/// Euclidean distance.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The geodesic distance between two rotations: the angle of `Aᵀ B`, in radians, in `[0, π]`.
pub fn geodesic(a: &Mat3, b: &Mat3) -> f64 {
    let r = mat_mul(&transpose(a), b);
    let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos()
}

/// The chordal mean of rotations: the element-wise mean re-orthonormalised through the 6D
/// Gram–Schmidt map (close rotations only; `None` when degenerate).
pub fn mean_rotation(rs: &[Mat3]) -> Option<Mat3> {
    if rs.is_empty() {
        return None;
    }
    let mut s = [0.0; 6];
    for r in rs {
        let v = wamdata_manifests::rotation::matrix_to_rot6(r);
        for k in 0..6 {
            s[k] += v[k];
        }
    }
    rot6_to_matrix(s).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::rotation::axis_rotation;

    #[test]
    fn geodesic_distances_of_known_rotations() {
        let id = axis_rotation(0, 0.0);
        for (axis, angle) in [(0, 0.3), (1, 1.2), (2, 3.0), (2, -0.5)] {
            let r = axis_rotation(axis, angle);
            assert!((geodesic(&id, &r) - f64::abs(angle)).abs() < 1e-9);
            assert!((geodesic(&r, &id) - f64::abs(angle)).abs() < 1e-9);
        }
        // composition along one axis: the angles add
        let a = axis_rotation(1, 0.4);
        let b = mat_mul(&a, &axis_rotation(1, 0.25));
        assert!((geodesic(&a, &b) - 0.25).abs() < 1e-9);
        // 90° about z then 90° about x is a 120° rotation about (1, 1, 1)
        let c = mat_mul(
            &axis_rotation(2, std::f64::consts::FRAC_PI_2),
            &axis_rotation(0, std::f64::consts::FRAC_PI_2),
        );
        assert!((geodesic(&id, &c) - 2.0 * std::f64::consts::FRAC_PI_3).abs() < 1e-9);
        assert!(
            (geodesic(&id, &axis_rotation(0, std::f64::consts::PI)) - std::f64::consts::PI).abs()
                < 1e-6
        );
    }

    #[test]
    fn mean_rotation_of_a_symmetric_pair_is_the_middle() {
        let rs = [axis_rotation(2, 0.1), axis_rotation(2, 0.3)];
        let m = mean_rotation(&rs).unwrap();
        assert!(geodesic(&m, &axis_rotation(2, 0.2)) < 1e-6);
    }
}
