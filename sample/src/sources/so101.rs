//! SO-101 as LeRobot v2.1: a joint-space arm, as the LeRobot community records its SO-101
//! follower — `observation.state` and `action` are the six joints in degrees
//! (`shoulder_pan.pos` … `wrist_roll.pos`, then `gripper.pos` in 0–100, 0 = closed), a front and
//! a wrist camera encoded as LeRobot encodes them (AV1 where the system FFmpeg has SVT-AV1, else
//! H.264: [`super::lerobot_codec`]), 30 fps, `robot_type: so101_follower`. The dataset carries no end-effector
//! pose; the ingest config maps it through a `[[kinematics]]` entry of its index map onto the
//! real SO-101 description, which the sample writes beside the dataset
//! (`so101/urdf/so101_new_calib.urdf`, byte for byte the fixture
//! `tests/fixtures/third_party/urdf/so101_new_calib.urdf`, TheRobotStudio's SO-ARM100,
//! Apache-2.0; no meshes: neither `urdf-rs` nor `k` opens them).
//!
//! The motion is made in joint space (two harmonics per joint around a reaching posture over
//! the table, on the warped clock of `crate::motion`, within the URDF limits) and everything
//! the truth says about it goes through forward kinematics of that URDF, computed here with
//! `k` (OpenRR) on `urdf-rs` — independently of `wamdata-ingest`, whose own chain code the
//! ingested slots come from: the pictures draw the FK end-effector, the idle ranges are where
//! the FK motion is below the SPEC §4 rates, and the planted joint glitch and joint step are
//! reported with the end-effector jump FK makes of them. Native id: `<dataset>/episode_<06>`.

use std::path::Path;

use wamdata_manifests::ground_truth::TruthEpisode;
use wamdata_manifests::rotation::{EulerConvention, Mat3, matrix_to_euler};

use super::lerobot_robot::{Camera, feature};
use super::{Ctx, TruthInput, grid, truth_episode};
use crate::case::{Case, Effect, catalogue};
use crate::error::{SampleError, SampleErrorKind};
use crate::lerobot::{CameraSpec, DatasetSpec, EpisodeData, LeRobotVersion, write_dataset};
use crate::motion::{ArmPose, motion_times};
use crate::rng::Stream;
use crate::robot::{
    RobotSignals, nearest_sample, render_robot_frame, span_speed, static_flags, truth_parts,
};
use crate::scene::{Canvas, RobotCamera, RobotScene};

/// The real SO-101 URDF (`so101_new_calib.urdf` of TheRobotStudio's SO-ARM100, Apache-2.0).
pub const URDF: &[u8] =
    include_bytes!("../../../tests/fixtures/third_party/urdf/so101_new_calib.urdf");
/// Where the sample writes [`URDF`], relative to the sample root (the `sources.toml` names it).
pub const URDF_PATH: &str = "so101/urdf/so101_new_calib.urdf";
/// Source name.
pub const SOURCE: &str = "so101";
/// Catalogue tag (`crate::case::catalogue`).
pub const TAG: &str = "so101";
/// The dataset directory under `so101/` (also the sub-dataset name).
pub const DATASET: &str = "so101_pick_place";
/// Frame rate (native = target).
pub const FPS: u32 = 30;
/// The chain's base link: the frame of the poses.
pub const BASE_LINK: &str = "base_link";
/// The tool link (the tool centre point between the jaws).
pub const TIP_LINK: &str = "gripper_frame_link";
/// The URDF's movable joints from the base to [`TIP_LINK`], in chain order.
pub const ARM_JOINTS: [&str; 5] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
];
/// The names of `observation.state` and `action`, as LeRobot's SO-101 follower records them.
pub const NAMES: [&str; 6] = [
    "shoulder_pan.pos",
    "shoulder_lift.pos",
    "elbow_flex.pos",
    "wrist_flex.pos",
    "wrist_roll.pos",
    "gripper.pos",
];
/// Sensor noise of the recorded joints (degrees, σ; a quarter of the STS3215's 0.088° encoder
/// step) and of `gripper.pos` (of 0–100).
pub const JOINT_NOISE: [f64; 2] = [0.02, 0.2];
/// The posture the arm reaches around (degrees, chain order): the tool 0.30 m in front of the
/// base and 0.12 m above its plane.
pub const CENTRE_DEG: [f64; 5] = [0.0, -20.0, 20.0, 45.0, 0.0];
/// The table: the tool stays at least this high above the base plane (m); a trajectory that
/// would go lower is redrawn.
pub const MIN_TOOL_Z: f64 = 0.01;
/// Amplitude ranges (degrees) of each joint's slow and fast harmonic.
const AMP_DEG: [[(f64, f64); 2]; 5] = [
    [(18.0, 28.0), (3.0, 6.0)],
    [(10.0, 16.0), (2.0, 4.0)],
    [(10.0, 16.0), (2.0, 4.0)],
    [(8.0, 14.0), (2.0, 4.0)],
    [(12.0, 20.0), (3.0, 6.0)],
];
/// An episode end that the truth does not call idle moves at least this fast (m/s, true
/// end-effector speed), so that its first and last frames are motion, not a still run.
pub const MIN_END_SPEED: f64 = 0.04;
/// Frames at each end checked against [`MIN_END_SPEED`].
const END_FRAMES: usize = 6;
/// Trajectories drawn at most per episode before giving up.
const MAX_DRAWS: usize = 256;

fn invalid(msg: String) -> SampleError {
    SampleError::new(Path::new(URDF_PATH), SampleErrorKind::Invalid(msg))
}

/// Forward kinematics of the SO-101 arm, `base_link` → `gripper_frame_link`, by `k` on the
/// URDF as `urdf-rs` parses it. Not shared between threads: `k` keeps the joint positions in
/// the chain.
pub struct So101Kinematics {
    chain: k::SerialChain<f64>,
    limits_deg: [(f64, f64); 5],
}

impl So101Kinematics {
    /// Parses [`URDF`] and checks the chain: its movable joints are [`ARM_JOINTS`] in order.
    pub fn new() -> Result<So101Kinematics, SampleError> {
        let text = std::str::from_utf8(URDF)
            .map_err(|e| invalid(format!("the SO-101 URDF is not UTF-8: {e}")))?;
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| invalid(format!("the SO-101 URDF does not parse: {e}")))?;
        let mut limits_deg = [(0.0, 0.0); 5];
        for (k, name) in ARM_JOINTS.iter().enumerate() {
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == *name)
                .ok_or_else(|| invalid(format!("the SO-101 URDF has no joint '{name}'")))?;
            limits_deg[k] = (j.limit.lower.to_degrees(), j.limit.upper.to_degrees());
        }
        let tree = k::Chain::<f64>::from(&robot);
        let tip = tree
            .find_link(TIP_LINK)
            .ok_or_else(|| invalid(format!("the SO-101 URDF has no link '{TIP_LINK}'")))?;
        let chain = k::SerialChain::from_end(tip);
        let root = chain
            .iter()
            .next()
            .and_then(|n| n.link().as_ref().map(|l| l.name.clone()));
        if root.as_deref() != Some(BASE_LINK) {
            return Err(invalid(format!(
                "the SO-101 chain to '{TIP_LINK}' starts at {root:?}, not '{BASE_LINK}'"
            )));
        }
        let names: Vec<String> = chain.iter_joints().map(|j| j.name.clone()).collect();
        if names != ARM_JOINTS {
            return Err(invalid(format!(
                "the SO-101 chain's movable joints are {names:?}, not {ARM_JOINTS:?}"
            )));
        }
        Ok(So101Kinematics { chain, limits_deg })
    }

    /// The URDF limits of the arm joints, degrees (lower, upper), chain order.
    pub fn limits_deg(&self) -> [(f64, f64); 5] {
        self.limits_deg
    }

    /// The tool pose at joint angles `q_deg` (degrees, chain order): position (m) and rotation
    /// matrix in the `base_link` frame. A joint outside its URDF limits is an error (`k` checks).
    pub fn pose(&self, q_deg: &[f64]) -> Result<([f64; 3], Mat3), SampleError> {
        let q: Vec<f64> = q_deg[..5].iter().map(|d| d.to_radians()).collect();
        self.chain
            .set_joint_positions(&q)
            .map_err(|e| invalid(format!("SO-101 joints {:?} (deg): {e}", &q_deg[..5])))?;
        let t = self.chain.end_transform();
        let p = t.translation.vector;
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        let mut rot = [[0.0; 3]; 3];
        for (i, row) in rot.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = m[(i, j)];
            }
        }
        Ok(([p.x, p.y, p.z], rot))
    }

    /// The tool pose of a row (5 joints in degrees, then `gripper.pos`) as the robot signals'
    /// [`ArmPose`]: FK position, extrinsic "xyz" Euler angles of the FK rotation, closure
    /// `1 − gripper.pos / 100`.
    pub fn arm_pose(&self, row: &[f64; 6]) -> Result<ArmPose, SampleError> {
        let (pos, rot) = self.pose(row)?;
        Ok(ArmPose {
            pos,
            euler: matrix_to_euler(&rot, EulerConvention::EXTRINSIC_XYZ),
            closure: (1.0 - row[5] / 100.0).clamp(0.0, 1.0),
        })
    }
}

/// One arm's smooth joint trajectory as a function of motion time (degrees; `gripper.pos`).
#[derive(Debug, Clone)]
pub struct JointTrajectory {
    amp: [[f64; 2]; 5],
    omega: [[f64; 2]; 5],
    phase: [[f64; 2]; 5],
    grip_omega: f64,
    grip_phase: f64,
}

impl JointTrajectory {
    /// A random trajectory: per joint a slow (0.8–1.3 rad/s) and a fast (2.0–2.8 rad/s)
    /// harmonic around [`CENTRE_DEG`]; the gripper opens and closes between 5 and 95.
    pub fn new(rng: &mut Stream) -> JointTrajectory {
        let mut amp = [[0.0; 2]; 5];
        let mut omega = [[0.0; 2]; 5];
        let mut phase = [[0.0; 2]; 5];
        for j in 0..5 {
            for m in 0..2 {
                amp[j][m] = rng.range(AMP_DEG[j][m].0, AMP_DEG[j][m].1);
                phase[j][m] = rng.range(0.0, std::f64::consts::TAU);
            }
            omega[j] = [rng.range(0.8, 1.3), rng.range(2.0, 2.8)];
        }
        JointTrajectory {
            amp,
            omega,
            phase,
            grip_omega: rng.range(0.8, 1.2),
            grip_phase: rng.range(0.0, std::f64::consts::TAU),
        }
    }

    /// The joints (degrees) and `gripper.pos` at motion time `tau`.
    pub fn row(&self, tau: f64) -> [f64; 6] {
        let mut q = [0.0; 6];
        for j in 0..5 {
            q[j] = CENTRE_DEG[j];
            for m in 0..2 {
                q[j] += self.amp[j][m] * (self.omega[j][m] * tau + self.phase[j][m]).sin();
            }
        }
        let closure = 0.5 - 0.45 * (self.grip_omega * tau + self.grip_phase).cos();
        q[5] = 100.0 * (1.0 - closure);
        q
    }

    /// The largest excursion of each joint from [`CENTRE_DEG`], degrees.
    pub fn reach(&self) -> [f64; 5] {
        let mut r = [0.0; 5];
        for (j, x) in r.iter_mut().enumerate() {
            *x = self.amp[j][0] + self.amp[j][1];
        }
        r
    }
}

/// One SO-101 episode: joint rows (5 joints in degrees, then `gripper.pos`) and their FK poses.
#[derive(Debug, Clone)]
pub struct So101Episode {
    /// The true joints: what the arm does (and the cameras see).
    pub truth: Vec<[f64; 6]>,
    /// The recorded `observation.state` (sensor noise and the planted glitch).
    pub state: Vec<[f64; 6]>,
    /// The commanded `action`: the next true row (the last repeated).
    pub action: Vec<[f64; 6]>,
    /// The same three through forward kinematics (right arm), with the sample times.
    pub signals: RobotSignals,
}

/// The true end-effector speed (m/s) between consecutive rows `i` and `i + 1`.
fn speed(
    fk: &So101Kinematics,
    rows: &[[f64; 6]],
    ts: &[f64],
    i: usize,
) -> Result<f64, SampleError> {
    let (a, _) = fk.pose(&rows[i])?;
    let (b, _) = fk.pose(&rows[i + 1])?;
    let d = (0..3).map(|k| (b[k] - a[k]).powi(2)).sum::<f64>().sqrt();
    Ok(d / (ts[i + 1] - ts[i]).max(1e-9))
}

/// Generates the episode of `case` at sample times `ts`: a trajectory drawn (and redrawn while
/// the tool would dip below [`MIN_TOOL_Z`] or an end the truth does not call idle moves slower
/// than [`MIN_END_SPEED`]) from the episode's motion stream, the planted joint defects, sensor
/// noise, and every row through `fk`.
pub fn so101_episode(
    fk: &So101Kinematics,
    seed: u64,
    label: &str,
    case: &Case,
    ts: &[f64],
) -> Result<So101Episode, SampleError> {
    use wamdata_manifests::Reason;
    let n = ts.len();
    let tau = motion_times(&case.static_spans(), ts);
    let step = case.items.iter().find_map(|p| match p.effect {
        Effect::JointStep { joint, deg } => Some((0.5 * (p.start_s + p.end_s), joint, deg)),
        _ => None,
    });
    let idle = |r: Reason| case.items.iter().any(|p| p.expect == Some(r));
    let (idle_head, idle_tail) = (idle(Reason::IdleHead), idle(Reason::IdleTail));
    let limits = fk.limits_deg();
    let mut rng = Stream::new(seed, &format!("{label}/motion"));
    let mut truth = Vec::new();
    for draw in 0..=MAX_DRAWS {
        if draw == MAX_DRAWS {
            return Err(invalid(format!(
                "{label}: no trajectory in {MAX_DRAWS} draws above the table whose ends move at {MIN_END_SPEED} m/s"
            )));
        }
        let traj = JointTrajectory::new(&mut rng);
        // within the URDF limits wherever the harmonics and the step take a joint
        let reach = traj.reach();
        let step_deg = |j: usize| step.filter(|s| s.1 == j).map_or(0.0, |s| s.2.abs());
        for j in 0..5 {
            let r = reach[j] + step_deg(j);
            if CENTRE_DEG[j] - r < limits[j].0 || CENTRE_DEG[j] + r > limits[j].1 {
                return Err(invalid(format!(
                    "{label}: joint {} reaches ±{r:.1}° around {:.1}°, beyond its URDF limits {:?}",
                    ARM_JOINTS[j], CENTRE_DEG[j], limits[j]
                )));
            }
        }
        truth = tau
            .iter()
            .zip(ts)
            .map(|(&tq, &t)| {
                let mut row = traj.row(tq);
                if let Some((at, j, deg)) = step
                    && t >= at - 1e-9
                {
                    row[j] += deg;
                }
                row
            })
            .collect::<Vec<_>>();
        let mut ok = true;
        for row in &truth {
            ok &= fk.pose(row)?.0[2] >= MIN_TOOL_Z;
        }
        if !idle_head {
            for i in 0..END_FRAMES.min(n - 1) {
                ok &= speed(fk, &truth, ts, i)? >= MIN_END_SPEED;
            }
        }
        if !idle_tail {
            for i in n.saturating_sub(END_FRAMES + 1)..n - 1 {
                ok &= speed(fk, &truth, ts, i)? >= MIN_END_SPEED;
            }
        }
        if ok {
            break;
        }
    }
    let action: Vec<[f64; 6]> = (0..n).map(|i| truth[(i + 1).min(n - 1)]).collect();
    let mut noise = Stream::new(seed, &format!("{label}/sensor"));
    let mut state = truth.clone();
    for row in &mut state {
        for x in &mut row[..5] {
            *x += JOINT_NOISE[0] * noise.normal();
        }
        row[5] = (row[5] + JOINT_NOISE[1] * noise.normal()).clamp(0.0, 100.0);
    }
    for p in &case.items {
        if let Effect::JointSpike { joint, deg } = p.effect
            && let Some(i) = nearest_sample(ts, p.start_s)
        {
            state[i][joint] += deg;
        }
    }
    let poses = |rows: &[[f64; 6]]| -> Result<Vec<[Option<ArmPose>; 2]>, SampleError> {
        rows.iter()
            .map(|r| Ok([None, Some(fk.arm_pose(r)?)]))
            .collect()
    };
    let signals = RobotSignals {
        ts: ts.to_vec(),
        truth: poses(&truth)?,
        state: poses(&state)?,
        action: poses(&action)?,
    };
    Ok(So101Episode {
        truth,
        state,
        action,
        signals,
    })
}

/// The end-effector displacement (m) FK makes of adding `deg` to joint `joint` of `row`.
pub fn fk_jump(
    fk: &So101Kinematics,
    row: &[f64; 6],
    joint: usize,
    deg: f64,
) -> Result<[f64; 3], SampleError> {
    let (a, _) = fk.pose(row)?;
    let mut moved = *row;
    moved[joint] += deg;
    let (b, _) = fk.pose(&moved)?;
    Ok([b[0] - a[0], b[1] - a[1], b[2] - a[2]])
}

fn norm(v: [f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn cameras() -> Vec<Camera> {
    vec![
        Camera::new(
            "observation.images.front",
            "head",
            (160, 120),
            RobotCamera::Head,
        ),
        Camera::new(
            "observation.images.wrist",
            "wrist_right",
            (96, 72),
            RobotCamera::Wrist(1),
        ),
    ]
}

fn flat(rows: &[[f64; 6]]) -> Vec<f64> {
    rows.iter().flat_map(|r| r.iter().copied()).collect()
}

/// Writes the SO-101 source under `so101/`: the URDF and one LeRobot v2.1 dataset; returns
/// the truth of its episodes.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let urdf = ctx.file(URDF_PATH)?;
    std::fs::write(&urdf, URDF).map_err(|e| SampleError::new(&urdf, e))?;
    let fps = f64::from(FPS);
    let cases = catalogue(TAG, ctx.scale, fps);
    let fk = So101Kinematics::new()?;
    struct Ep {
        native_id: String,
        ts: Vec<f64>,
        ep: So101Episode,
        scene: RobotScene,
    }
    let eps: Vec<Ep> = cases
        .iter()
        .enumerate()
        .map(|(i, case)| {
            let native_id = format!("{DATASET}/episode_{i:06}");
            let label = format!("{SOURCE}/{native_id}");
            let ts: Vec<f64> = (0..case.target_frames as usize)
                .map(|k| k as f64 / fps)
                .collect();
            let ep = so101_episode(&fk, ctx.seed, &label, case, &ts)?;
            Ok(Ep {
                native_id,
                ts,
                ep,
                scene: RobotScene::new(ctx.seed, &label),
            })
        })
        .collect::<Result<_, SampleError>>()?;
    let cams = cameras();
    let names: Vec<String> = NAMES.iter().map(|s| s.to_string()).collect();
    let spec = DatasetSpec {
        version: LeRobotVersion::V21,
        robot_type: Some("so101_follower".into()),
        fps: FPS,
        chunks_size: 1000,
        features: vec![
            feature("observation.state", "float32", &names, None),
            feature("action", "float32", &names, None),
        ],
        cameras: cams
            .iter()
            .map(|c| CameraSpec {
                key: c.key.to_string(),
                width: c.size.0,
                height: c.size.1,
                codec: super::lerobot_codec(),
            })
            .collect(),
        episodes_per_file: 1,
        timestamp_f64: false,
        extra_info: serde_json::Map::new(),
    };
    let data: Vec<EpisodeData<'_>> = eps
        .iter()
        .zip(&cases)
        .map(|(ep, case)| {
            let cams = cams.clone();
            EpisodeData {
                task: "Pick up the cube and place it in the bowl.".to_string(),
                timestamps: ep.ts.clone(),
                columns: vec![
                    ("observation.state".into(), flat(&ep.ep.state)),
                    ("action".into(), flat(&ep.ep.action)),
                ],
                render: Box::new(move |c: usize, i: usize, buf: &mut [u8]| {
                    let cam = &cams[c];
                    let mut canvas = Canvas {
                        w: cam.size.0 as usize,
                        h: cam.size.1 as usize,
                        px: buf,
                    };
                    render_robot_frame(
                        &ep.scene,
                        cam.view,
                        c,
                        case,
                        &ep.ep.signals,
                        fps,
                        i,
                        &mut canvas,
                    );
                }),
                video_frames: None,
            }
        })
        .collect();
    write_dataset(&ctx.out.join(SOURCE).join(DATASET), &spec, data)?;
    let roles: Vec<&str> = cams.iter().map(|c| c.role).collect();
    eps.iter()
        .zip(&cases)
        .map(|(ep, case)| {
            let sig = &ep.ep.signals;
            let source_index = grid(&ep.ts, fps, fps);
            let flags = static_flags(sig);
            let mut parts = truth_parts(case, &ep.ts, &source_index, &roles, Some(&flags));
            // `truth_parts` lists one defect per item, in the items' order
            for (d, p) in parts.defects.iter_mut().zip(&case.items) {
                match p.effect {
                    Effect::Static { .. } => {
                        d.strength = span_speed(sig, d.native);
                        d.unit = "m/s (mean true end-effector speed, through the URDF)".into();
                    }
                    Effect::JointSpike { joint, deg } => {
                        let i = d.native.start as usize;
                        let mut clean = ep.ep.state[i];
                        clean[joint] -= deg;
                        d.strength = norm(fk_jump(&fk, &clean, joint, deg)?);
                        d.unit = format!(
                            "m (end-effector jump through the URDF of a {deg}° {} glitch)",
                            ARM_JOINTS[joint]
                        );
                    }
                    Effect::JointStep { joint, deg } => {
                        let at = nearest_sample(&ep.ts, 0.5 * (p.start_s + p.end_s)).unwrap_or(0);
                        let mut before = ep.ep.truth[at];
                        before[joint] -= deg;
                        d.strength = norm(fk_jump(&fk, &before, joint, deg)?);
                        d.unit = format!(
                            "m (end-effector step through the URDF of a {deg}° {} step)",
                            ARM_JOINTS[joint]
                        );
                    }
                    _ => {}
                }
            }
            Ok(truth_episode(
                TruthInput {
                    source: SOURCE,
                    sub_dataset: DATASET,
                    native_id: ep.native_id.clone(),
                    native_fps: fps,
                    target_fps: fps,
                    ts: &ep.ts,
                },
                parts,
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::Scale;
    use crate::robot::STATIC_SPEED;

    fn angle(a: &Mat3, b: &Mat3) -> f64 {
        use wamdata_manifests::rotation::{mat_mul, transpose};
        let r = mat_mul(&transpose(a), b);
        ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
    }

    /// The tool pose against pinocchio 4.1.0 (`pin.buildModelFromUrdf` on the same fixture,
    /// `framesForwardKinematics`, frame `gripper_frame_link`), printed once and pasted here.
    #[test]
    fn forward_kinematics_matches_pinocchio() {
        let fk = So101Kinematics::new().unwrap();
        let cases: [([f64; 5], [f64; 3], Mat3); 3] = [
            (
                [0.0; 5],
                [
                    0.3913614702201581,
                    -9.212063114585043e-06,
                    0.2264697102403329,
                ],
                [
                    [
                        8.66501926602932e-06,
                        -1.0300368439374328e-05,
                        0.9999999999094104,
                    ],
                    [
                        0.04866292685830078,
                        0.9988152579192192,
                        9.866499961562103e-06,
                    ],
                    [
                        -0.9988152579303655,
                        0.048662926768399124,
                        9.155999529048846e-06,
                    ],
                ],
            ),
            (
                [20.0, -15.0, 35.0, 50.0, -40.0],
                [
                    0.23387406326698726,
                    -0.06563526170949674,
                    0.039670836365563414,
                ],
                [
                    [-0.4156825340673646, 0.8508280491232292, 0.32140264730785184],
                    [0.8741902768122392, 0.4712837712911393, -0.116974214442936],
                    [
                        -0.25099679439840583,
                        0.23234293133805856,
                        -0.939690040097778,
                    ],
                ],
            ),
            (
                [-60.0, 40.0, -70.0, -30.0, 120.0],
                [0.20236046307145827, 0.26902994506373573, 0.3965885598334472],
                [
                    [0.5721855054115308, 0.7810946635354662, 0.24998974777651994],
                    [-0.7876105249561344, 0.4383732522051107, 0.433011030724897],
                    [0.22863378660048017, -0.4446571919440095, 0.8660291988594812],
                ],
            ),
        ];
        for (q, p, r) in cases {
            let (pos, rot) = fk.pose(&q).unwrap();
            for k in 0..3 {
                assert!((pos[k] - p[k]).abs() < 1e-6, "{q:?}: {pos:?} vs {p:?}");
            }
            assert!(angle(&rot, &r) < 1e-6, "{q:?}: {rot:?} vs {r:?}");
        }
        // beyond a URDF limit (elbow_flex ±1.69 rad): refused, never a silent pose
        assert!(fk.pose(&[0.0, 0.0, 100.0, 0.0, 0.0]).is_err());
        let lim = fk.limits_deg();
        assert!((lim[2].1 - 1.69f64.to_degrees()).abs() < 1e-9, "{lim:?}");
    }

    fn episode(seed: u64, name: &str) -> (Case, Vec<f64>, So101Episode) {
        let fk = So101Kinematics::new().unwrap();
        let case = catalogue(TAG, Scale::Tiny, 30.0)
            .into_iter()
            .find(|c| c.name == name)
            .unwrap();
        let ts: Vec<f64> = (0..case.target_frames as usize)
            .map(|k| k as f64 / 30.0)
            .collect();
        let ep = so101_episode(&fk, seed, &format!("so101/{name}"), &case, &ts).unwrap();
        (case, ts, ep)
    }

    fn positions(rows: &[[Option<ArmPose>; 2]]) -> Vec<[f64; 3]> {
        rows.iter().map(|r| r[1].unwrap().pos).collect()
    }

    /// What the planted joint defects become at the tool, through FK, measured the way the
    /// outlier screens of SPEC §4 see them (docs/cleaning.md): the glitch stands out of its
    /// five-frame median by more than 1 cm and 3× the motion around it on some axis; the step
    /// gives a third difference beyond 1 cm; the ends the truth does not call idle move.
    #[test]
    fn planted_joint_defects_are_what_the_rules_measure_through_fk() {
        for seed in 0..6 {
            let (case, _, ep) = episode(seed, "elbow_spike");
            let x = positions(&ep.signals.state);
            let k = 150;
            let best = (0..3)
                .map(|a| {
                    let mut nb: Vec<f64> = (k - 2..=k + 2).map(|i| x[i][a]).collect();
                    nb.sort_by(f64::total_cmp);
                    let resid = (x[k][a] - nb[2]).abs();
                    let around = (x[k - 1][a] - x[k - 2][a])
                        .abs()
                        .max((x[k + 2][a] - x[k + 1][a]).abs());
                    (resid, around)
                })
                .max_by(|a, b| (a.0 - 3.0 * a.1).total_cmp(&(b.0 - 3.0 * b.1)))
                .unwrap();
            assert!(
                best.0 > 0.02 && best.0 > 3.0 * best.1 + 0.005,
                "seed {seed}: spike residual {:.4} m, motion around {:.4} m",
                best.0,
                best.1
            );
            assert!(case.items.iter().all(|p| p.expect.is_some()));
            // the step: its third difference, largest axis, at the frame before it
            let (_, _, ep) = episode(seed, "pan_step");
            let x = positions(&ep.signals.state);
            let j = 149;
            let third = (0..3)
                .map(|a| (x[j + 2][a] - 3.0 * x[j + 1][a] + 3.0 * x[j][a] - x[j - 1][a]).abs())
                .fold(0.0, f64::max);
            assert!(
                third > 0.03,
                "seed {seed}: step third difference {third:.4} m"
            );
            // the true tool really steps (the pictures show it), the action with it
            let t = positions(&ep.signals.truth);
            let d = (0..3)
                .map(|a| (t[150][a] - t[149][a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(d > 0.02, "seed {seed}: true step {d:.4} m");
            // ends that the truth does not call idle move
            for name in ["clean_0", "elbow_spike", "pan_step", "slow_start"] {
                let (_, ts, ep) = episode(seed, name);
                let fk = So101Kinematics::new().unwrap();
                let n = ts.len();
                for i in (0..6).chain(n - 7..n - 1) {
                    let v = speed(&fk, &ep.truth, &ts, i).unwrap();
                    assert!(v >= MIN_END_SPEED, "seed {seed} {name} frame {i}: {v} m/s");
                }
            }
        }
    }

    #[test]
    fn idle_spans_are_static_through_fk_and_the_slow_start_is_not() {
        for seed in 0..4 {
            let (_, _, ep) = episode(seed, "idle_pause");
            let flags = static_flags(&ep.signals);
            let n = flags.len();
            assert!(flags[..30].iter().all(|&s| s), "seed {seed}: head");
            assert!(flags[n - 30..].iter().all(|&s| s), "seed {seed}: tail");
            assert!(flags[60..130].iter().any(|&s| !s), "seed {seed}: moves");
            assert!(flags[145..175].iter().all(|&s| s), "seed {seed}: the pause");
            let (_, ts, ep) = episode(seed, "idle_drift");
            let flags = static_flags(&ep.signals);
            assert!(flags[..30].iter().all(|&s| s), "seed {seed}: drift");
            let v = crate::motion::mean_speed(&positions(&ep.signals.truth), &ts, 0, 30);
            assert!(v > 0.0 && v < STATIC_SPEED, "seed {seed}: drift {v} m/s");
            let (_, ts, ep) = episode(seed, "slow_start");
            let v = crate::motion::mean_speed(&positions(&ep.signals.truth), &ts, 0, 36);
            assert!(v > 1.5 * STATIC_SPEED, "seed {seed}: slow start {v} m/s");
        }
    }

    #[test]
    fn joints_stay_within_the_urdf_limits_and_the_state_tracks_the_action() {
        let fk = So101Kinematics::new().unwrap();
        let lim = fk.limits_deg();
        for name in ["clean_0", "idle_pause", "elbow_spike", "pan_step"] {
            let (_, _, ep) = episode(7, name);
            for rows in [&ep.truth, &ep.state, &ep.action] {
                for r in rows.iter() {
                    for j in 0..5 {
                        assert!(r[j] > lim[j].0 && r[j] < lim[j].1, "{name}: {r:?}");
                    }
                    assert!((0.0..=100.0).contains(&r[5]), "{name}: {r:?}");
                }
            }
            assert!(
                positions(&ep.signals.truth)
                    .iter()
                    .all(|p| p[2] >= MIN_TOOL_Z),
                "{name}: the tool goes below the table"
            );
            let tr = crate::robot::tracking(&ep.signals, 1);
            for (ratio, corr) in tr {
                assert!(
                    (ratio - 1.0).abs() < 0.1 && corr > 0.9,
                    "{name}: {ratio} {corr}"
                );
            }
        }
    }
}
