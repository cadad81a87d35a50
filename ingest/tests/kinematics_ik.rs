//! Inverse kinematics (`wamdata_ingest::kinematics::ik`) on the real SO-101 and SO-100 URDFs of
//! `tests/fixtures/third_party/urdf/`: 250 random configurations within the joint limits per
//! arm, forward kinematics → inverse kinematics from a perturbed seed, the reached pose checked
//! again here by forward kinematics (not trusting the solver's own residuals); an unreachable
//! target reported as not converged with its residual; degrees, offsets and signs back to
//! native units; a chunk marched from the state's solution; `k`'s Jacobian of the chain against
//! finite differences of its forward kinematics.

use std::path::{Path, PathBuf};

use wamdata_ingest::kinematics::ik::{IkOptions, IkSolution, IkSolver};
use wamdata_ingest::kinematics::{ArmKinematics, MapKinematics, Pose};
use wamdata_manifests::index_map::{AngleUnit, ArmSide, IndexMapConfig, KinematicsConfig, Stream};

const ARM: [&str; 5] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party/urdf")
        .join(name)
}

fn config(urdf: &str, base: &str, tip: &str, units: AngleUnit) -> KinematicsConfig {
    KinematicsConfig {
        stream: Stream::Action,
        field: "action".into(),
        components: vec![0, 1, 2, 3, 4],
        joints: ARM.iter().map(|s| s.to_string()).collect(),
        names: None,
        urdf: fixture(urdf).display().to_string(),
        base_link: base.into(),
        tip_link: tip.into(),
        units,
        offset: None,
        sign: None,
        to: ArmSide::Right,
    }
}

fn build(cfg: KinematicsConfig) -> ArmKinematics {
    let map = IndexMapConfig {
        kinematics: vec![cfg],
        ..IndexMapConfig::fully_masked("t.ik", "base")
    };
    MapKinematics::build(&map, Path::new("/")).unwrap().arms()[0].clone()
}

fn so101() -> ArmKinematics {
    build(config(
        "so101_new_calib.urdf",
        "base_link",
        "gripper_frame_link",
        AngleUnit::Rad,
    ))
}

fn so100() -> ArmKinematics {
    build(config("so100.urdf", "base", "gripper", AngleUnit::Rad))
}

/// SplitMix64: uniform numbers in [0, 1), reproducible.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// The geodesic angle between two rotations, well conditioned at small angles.
fn angle(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let mut f = 0.0;
    for r in 0..3 {
        for c in 0..3 {
            f += (a[r][c] - b[r][c]).powi(2);
        }
    }
    2.0 * (f.sqrt() / (2.0 * std::f64::consts::SQRT_2))
        .min(1.0)
        .asin()
}

/// Position and rotation error of `q` (URDF units) against `target`, by forward kinematics.
fn reached(arm: &ArmKinematics, q: &[f64], target: &Pose) -> (f64, f64) {
    let p = arm.chain().pose(q).unwrap();
    let d = (0..3)
        .map(|i| (p.position[i] - target.position[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    (d, angle(&p.rotation, &target.rotation))
}

fn within_limits(arm: &ArmKinematics, q: &[f64]) -> bool {
    arm.chain()
        .joints()
        .iter()
        .zip(q)
        .all(|(j, &v)| j.limits.is_none_or(|(lo, hi)| v >= lo && v <= hi))
}

fn round_trip(arm: &ArmKinematics, label: &str, seed: u64) {
    const N: usize = 250;
    let solver = IkSolver::new(arm);
    let opts = IkOptions::default();
    let mut rng = Rng(seed);
    let (mut converged, mut max_p, mut max_r, mut iters) = (0usize, 0f64, 0f64, Vec::new());
    let mut failed: Vec<(Vec<f64>, IkSolution)> = Vec::new();
    let (mut cold_converged, mut cold_exact) = (0usize, 0usize);
    let t0 = std::time::Instant::now();
    for _ in 0..N {
        let q: Vec<f64> = arm
            .chain()
            .joints()
            .iter()
            .map(|j| {
                let (lo, hi) = j.limits.unwrap();
                rng.uniform(lo, hi)
            })
            .collect();
        let target = arm.chain().pose(&q).unwrap();
        // A seed 0.25 rad (about 14°) off per joint, the way a chunk step is seeded at the step
        // before it.
        let seed: Vec<f64> = q.iter().map(|v| v + rng.uniform(-0.25, 0.25)).collect();
        let sol = solver.solve_urdf(&target, &seed, &opts).unwrap();
        assert_eq!(sol.urdf_joints.len(), 5);
        // From the deterministic seeds alone (how a window's state pose is solved).
        let cold = solver.solve_from_seeds(&target, &opts).unwrap();
        let (p, r) = reached(arm, &cold.urdf_joints, &target);
        assert!(
            (p - cold.position_residual).abs() < 1e-12 && (r - cold.rotation_residual).abs() < 1e-9,
            "{label}: from the seeds: {cold:?}"
        );
        if cold.converged {
            cold_converged += 1;
            if p < 1e-6 && r < 1e-5 {
                cold_exact += 1;
            }
        }
        assert!(within_limits(arm, &sol.urdf_joints), "{label}: {sol:?}");
        // The residuals the solver reports are those of the joints it returns.
        let (p, r) = reached(arm, &sol.urdf_joints, &target);
        assert!(
            (p - sol.position_residual).abs() < 1e-12 && (r - sol.rotation_residual).abs() < 1e-9,
            "{label}: reported ({}, {}) vs reached ({p}, {r})",
            sol.position_residual,
            sol.rotation_residual
        );
        if sol.converged {
            converged += 1;
            max_p = max_p.max(p);
            max_r = max_r.max(r);
            iters.push(sol.iterations);
        } else {
            assert!(
                p > opts.position_tolerance || r > opts.rotation_tolerance,
                "{label}: flagged not converged within the tolerances: {sol:?}"
            );
            failed.push((q, sol));
        }
    }
    let elapsed = t0.elapsed();
    iters.sort_unstable();
    let mean = iters.iter().sum::<usize>() as f64 / iters.len().max(1) as f64;
    eprintln!(
        "{label}: {converged}/{N} converged, max residual {max_p:.2e} m / {max_r:.2e} rad, \
         iterations mean {mean:.1} median {} max {}; from the deterministic seeds alone \
         {cold_converged}/{N} converged ({cold_exact} exactly); {:.0} µs per target (both solves)",
        iters.get(iters.len() / 2).copied().unwrap_or(0),
        iters.last().copied().unwrap_or(0),
        elapsed.as_secs_f64() * 1e6 / N as f64
    );
    assert!(
        converged * 100 >= 95 * N,
        "{label}: only {converged} of {N} converged; first failures: {:?}",
        &failed[..failed.len().min(3)]
    );
    assert!(
        cold_converged * 100 >= 90 * N,
        "{label}: from the deterministic seeds only {cold_converged} of {N} converged"
    );
    assert!(max_p < 1e-6, "{label}: position residual {max_p:e} m");
    assert!(max_r < 1e-5, "{label}: rotation residual {max_r:e} rad");
}

#[test]
fn so101_fk_then_ik_round_trips_on_random_configurations() {
    round_trip(&so101(), "SO-101 base_link → gripper_frame_link", 101);
}

#[test]
fn so100_fk_then_ik_round_trips_on_random_configurations() {
    round_trip(&so100(), "SO-100 base → gripper", 100);
}

#[test]
fn an_unreachable_target_is_flagged_with_its_residual() {
    let arm = so101();
    let solver = IkSolver::new(&arm);
    let opts = IkOptions::default();
    let mut target = arm.chain().pose(&[0.0; 5]).unwrap();
    target.position[0] += 2.0;
    let sol = solver.solve_from_seeds(&target, &opts).unwrap();
    assert!(!sol.converged, "{sol:?}");
    // The SO-101 reaches well under 0.6 m from its base: 2 m away stays ≥ 1.4 m away.
    assert!(sol.position_residual > 1.4, "{sol:?}");
    let (p, r) = reached(&arm, &sol.urdf_joints, &target);
    assert!((p - sol.position_residual).abs() < 1e-12, "{p} vs {sol:?}");
    assert!((r - sol.rotation_residual).abs() < 1e-9, "{r} vs {sol:?}");
    assert!(within_limits(&arm, &sol.urdf_joints), "{sol:?}");
    assert!(sol.iterations >= 1);
    // An orientation the 5-joint arm cannot take at a reachable position: also flagged.
    let mut twisted = arm.chain().pose(&[0.3, -0.5, 0.8, 0.2, 0.1]).unwrap();
    let r = twisted.rotation;
    // Rotate 0.5 rad about the base x axis (pre-multiply), off the arm's 5-D pose manifold.
    let (c, s) = (0.5f64.cos(), 0.5f64.sin());
    for col in 0..3 {
        let (y, z) = (r[1][col], r[2][col]);
        twisted.rotation[1][col] = c * y - s * z;
        twisted.rotation[2][col] = s * y + c * z;
    }
    let sol = solver.solve_from_seeds(&twisted, &opts).unwrap();
    assert!(!sol.converged, "{sol:?}");
    assert!(
        sol.position_residual > opts.position_tolerance
            || sol.rotation_residual > opts.rotation_tolerance
    );
}

#[test]
fn degrees_offsets_and_signs_come_back_in_native_units() {
    let mut cfg = config(
        "so101_new_calib.urdf",
        "base_link",
        "gripper_frame_link",
        AngleUnit::Deg,
    );
    cfg.sign = Some(vec![-1.0, 1.0, -1.0, 1.0, -1.0]);
    cfg.offset = Some(vec![0.1, -0.2, 0.0, 0.3, 0.05]);
    let arm = build(cfg);
    let solver = IkSolver::new(&arm);
    let opts = IkOptions::default();
    let native = [20.0, -35.0, -50.0, 15.0, 70.0];
    let mut q = [0.0; 5];
    arm.to_urdf(&native, &mut q);
    let mut back = [0.0; 5];
    arm.to_native(&q, &mut back);
    for (a, b) in back.iter().zip(&native) {
        assert!((a - b).abs() < 1e-12, "{back:?} vs {native:?}");
    }
    let mut slots = [0.0; 9];
    arm.evaluate(&native, &mut slots).unwrap();
    let target = Pose::from_slots(&slots).unwrap();
    // Seeded 5° off per joint, in native units.
    let seed = native.map(|v| v + 5.0);
    let sol = solver.solve(&target, &seed, &opts).unwrap();
    assert!(sol.converged, "{sol:?}");
    for (got, want) in sol.joints.iter().zip(&native) {
        assert!(
            (got - want).abs() < 1e-4,
            "native joints {:?} vs {native:?}",
            sol.joints
        );
    }
    let mut q2 = [0.0; 5];
    arm.to_urdf(&sol.joints, &mut q2);
    for (a, b) in q2.iter().zip(&sol.urdf_joints) {
        assert!((a - b).abs() < 1e-12);
    }
    // The native joints give the target's slots again.
    let mut again = [0.0; 9];
    arm.evaluate(&sol.joints, &mut again).unwrap();
    for (a, b) in again.iter().zip(&slots) {
        assert!((a - b).abs() < 1e-6, "{again:?} vs {slots:?}");
    }
}

#[test]
fn a_chunk_is_marched_from_the_state_solution_and_bad_steps_are_flagged() {
    let arm = so101();
    let solver = IkSolver::new(&arm);
    let opts = IkOptions::default();
    let traj = |k: usize| -> Vec<f64> {
        let t = k as f64 / 16.0;
        vec![
            -0.4 + 0.6 * t,
            -0.8 + 0.5 * t,
            1.0 - 0.4 * t,
            0.3 * t,
            -1.0 + 1.5 * t,
        ]
    };
    let state = arm.chain().pose(&traj(0)).unwrap();
    let mut steps: Vec<Option<Pose>> = (1..=16)
        .map(|k| Some(arm.chain().pose(&traj(k)).unwrap()))
        .collect();
    steps[3] = None; // masked
    let mut far = steps[7].unwrap();
    far.position[2] += 2.0;
    steps[7] = Some(far);
    let c = solver.solve_chunk(Some(&state), &steps, &opts).unwrap();
    let st = c.state.as_ref().unwrap();
    assert!(st.converged, "{st:?}");
    assert_eq!(c.steps.len(), 16);
    assert!(c.steps[3].is_none());
    assert_eq!((c.n_solved, c.n_converged), (15, 14), "{c:?}");
    assert!(!c.all_converged());
    let bad = c.steps[7].as_ref().unwrap();
    assert!(!bad.converged && bad.position_residual > 1.0, "{bad:?}");
    assert_eq!(c.max_position_residual, bad.position_residual);
    // Marched along the trajectory: each converged step is the trajectory's own joints (the
    // arm's other IK branches lie far from the seed), the step after the unreachable one too.
    for (i, s) in c.steps.iter().enumerate() {
        let Some(s) = s else { continue };
        if i == 7 {
            continue;
        }
        assert!(s.converged, "step {i}: {s:?}");
        for (a, b) in s.urdf_joints.iter().zip(traj(i + 1)) {
            assert!((a - b).abs() < 1e-5, "step {i}: {:?}", s.urdf_joints);
        }
    }
}

#[test]
fn a_pose_round_trips_through_its_slots_and_a_degenerate_rotation_is_refused() {
    let arm = so101();
    let p = arm.chain().pose(&[0.2, -0.3, 0.4, 0.5, -0.6]).unwrap();
    let back = Pose::from_slots(&p.to_slots()).unwrap();
    assert!(angle(&back.rotation, &p.rotation) < 1e-12);
    assert_eq!(back.position, p.position);
    let q = p.quaternion_xyzw();
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12 && q[3] >= 0.0);
    let mut s = p.to_slots();
    s.copy_within(3..6, 6); // parallel columns
    assert!(Pose::from_slots(&s).is_err());
    s[0] = f64::NAN;
    assert!(Pose::from_slots(&s).is_err());
    assert!(Pose::from_slots(&s[..8]).is_err());
}

#[test]
fn the_k_jacobian_of_the_chain_matches_finite_differences_of_its_pose() {
    for arm in [so101(), so100()] {
        let solver = IkSolver::new(&arm);
        let q = [0.3, 0.7, -1.1, 0.4, -0.9];
        let j = solver.jacobian(&q).unwrap();
        assert_eq!(j.shape(), (6, 5));
        let h = 1e-6;
        for c in 0..5 {
            let (mut qp, mut qm) = (q, q);
            qp[c] += h;
            qm[c] -= h;
            let (tp, tm) = (
                arm.chain().pose(&qp).unwrap(),
                arm.chain().pose(&qm).unwrap(),
            );
            // dR = R(q + h) R(q − h)ᵀ ≈ I + [ω]× · 2h.
            let mut d = [[0.0; 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    d[r][k] = (0..3).map(|i| tp.rotation[r][i] * tm.rotation[k][i]).sum();
                }
            }
            let w = [
                (d[2][1] - d[1][2]) / 2.0,
                (d[0][2] - d[2][0]) / 2.0,
                (d[1][0] - d[0][1]) / 2.0,
            ];
            for r in 0..3 {
                let dp = (tp.position[r] - tm.position[r]) / (2.0 * h);
                let dw = w[r] / (2.0 * h);
                assert!(
                    (j[(r, c)] - dp).abs() < 1e-6,
                    "J[{r},{c}] {} vs {dp}",
                    j[(r, c)]
                );
                assert!(
                    (j[(r + 3, c)] - dw).abs() < 1e-6,
                    "J[{},{c}] {} vs {dw}",
                    r + 3,
                    j[(r + 3, c)]
                );
            }
        }
        assert!(solver.jacobian(&q[..4]).is_err());
    }
}
