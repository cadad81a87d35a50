//! InternData-A1 as LeRobot v3.0 (FORMATS.md §6): a bimanual Genie-1 task and a single-arm
//! Franka task, each a dataset directory with several episodes per data and video file. Poses are
//! `tcp_to_robot` `[x, y, z, qw, qx, qy, qz]` (quaternion wxyz); actions are the next state;
//! `gripper.position` is the finger opening in metres (0.08 = open; its semantics in the real
//! data are unverified, so the presets leave the gripper masked). 30 fps.

use wamdata_manifests::ground_truth::TruthEpisode;
use wamdata_media::video::VideoCodec;

use super::Ctx;
use super::lerobot_robot::{Camera, LeRobotSub, feature, joints, pose7_wxyz, write_sub};
use crate::error::SampleError;
use crate::lerobot::LeRobotVersion;
use crate::motion::ArmPose;
use crate::robot::RobotSignals;
use crate::scene::RobotCamera;

fn pose_names() -> Vec<String> {
    ["x", "y", "z", "qw", "qx", "qy", "qz"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

fn joint_names(n: usize) -> Vec<String> {
    (0..n).map(|j| format!("joint_{j}")).collect()
}

fn per_arm(rows: &[[Option<ArmPose>; 2]], k: usize, f: &dyn Fn(&ArmPose) -> Vec<f64>) -> Vec<f64> {
    rows.iter()
        .flat_map(|r| f(&r[k].expect("arm present")))
        .collect()
}

fn opening(p: &ArmPose) -> Vec<f64> {
    vec![0.08 * (1.0 - p.closure)]
}

fn genie_columns(sig: &RobotSignals) -> Vec<(String, Vec<f64>)> {
    let mut cols = Vec::new();
    for (group, rows) in [("states", &sig.state), ("actions", &sig.action)] {
        for (k, side) in ["left", "right"].iter().enumerate() {
            cols.push((
                format!("{group}.{side}_joint.position"),
                per_arm(rows, k, &|p| joints(p, 7)),
            ));
            cols.push((
                format!("{group}.{side}_gripper.position"),
                per_arm(rows, k, &opening),
            ));
            cols.push((
                format!("{group}.{side}_tcp_to_robot_pose"),
                per_arm(rows, k, &|p| pose7_wxyz(p).to_vec()),
            ));
        }
    }
    cols
}

fn franka_columns(sig: &RobotSignals) -> Vec<(String, Vec<f64>)> {
    let mut cols = Vec::new();
    for (group, rows) in [("states", &sig.state), ("actions", &sig.action)] {
        cols.push((
            format!("{group}.joint.position"),
            per_arm(rows, 1, &|p| joints(p, 7)),
        ));
        cols.push((
            format!("{group}.gripper.position"),
            per_arm(rows, 1, &opening),
        ));
        cols.push((
            format!("{group}.tcp_to_robot_pose"),
            per_arm(rows, 1, &|p| pose7_wxyz(p).to_vec()),
        ));
    }
    cols
}

/// The two sub-datasets.
pub fn subs() -> Vec<LeRobotSub> {
    let mut genie = Vec::new();
    for group in ["states", "actions"] {
        for side in ["left", "right"] {
            genie.push(feature(
                &format!("{group}.{side}_joint.position"),
                "float32",
                &joint_names(7),
                None,
            ));
            genie.push(feature(
                &format!("{group}.{side}_gripper.position"),
                "float32",
                &["position".into()],
                None,
            ));
            genie.push(feature(
                &format!("{group}.{side}_tcp_to_robot_pose"),
                "float32",
                &pose_names(),
                None,
            ));
        }
    }
    let mut franka = Vec::new();
    for group in ["states", "actions"] {
        franka.push(feature(
            &format!("{group}.joint.position"),
            "float32",
            &joint_names(7),
            None,
        ));
        franka.push(feature(
            &format!("{group}.gripper.position"),
            "float32",
            &["position".into()],
            None,
        ));
        franka.push(feature(
            &format!("{group}.tcp_to_robot_pose"),
            "float32",
            &pose_names(),
            None,
        ));
    }
    vec![
        LeRobotSub {
            source: "interndata",
            tag: "interndata_genie1",
            dir: "genie1_sort_fruits",
            version: LeRobotVersion::V30,
            robot_type: Some("Genie-1"),
            fps: 30,
            chunks_size: 1000,
            episodes_per_file: 3,
            timestamp_f64: false,
            cameras: vec![
                Camera::new("images.rgb.head", "head", (160, 90), RobotCamera::Head),
                Camera::new(
                    "images.rgb.hand_left",
                    "wrist_left",
                    (128, 96),
                    RobotCamera::Wrist(0),
                ),
                Camera::new(
                    "images.rgb.hand_right",
                    "wrist_right",
                    (128, 96),
                    RobotCamera::Wrist(1),
                ),
            ],
            codec: VideoCodec::H264,
            arms: [true, true],
            task: "Sort the fruits into the two baskets.",
            features: genie,
            columns: genie_columns,
        },
        LeRobotSub {
            source: "interndata",
            tag: "interndata_franka",
            dir: "franka_pick_block",
            version: LeRobotVersion::V30,
            robot_type: Some("Franka"),
            fps: 30,
            chunks_size: 1000,
            episodes_per_file: 3,
            timestamp_f64: false,
            cameras: vec![
                Camera::new("images.rgb.head", "head", (160, 90), RobotCamera::Head),
                Camera::new(
                    "images.rgb.hand",
                    "wrist_right",
                    (128, 96),
                    RobotCamera::Wrist(1),
                ),
            ],
            codec: VideoCodec::H264,
            arms: [false, true],
            task: "Pick up the green block and put it in the box.",
            features: franka,
            columns: franka_columns,
        },
    ]
}

/// Writes the InternData-A1 source under `interndata/`.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let mut out = Vec::new();
    for sub in subs() {
        out.extend(write_sub(ctx, &sub)?);
    }
    Ok(out)
}
