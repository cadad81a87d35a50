//! RoboCOIN as LeRobot v2.1 (FORMATS.md §4): two embodiments as sub-datasets — an Agilex
//! Cobot Magic (bimanual grippers; `eef_sim_pose_*` with extrinsic "xyz" Euler angles and
//! `gripper_open_scale_*`, 0 = closed; cameras cam_high and two wrists) and a Unitree G1edu
//! (dexterous hands, one ego_view camera, `robot_type: null`, a state whose shape 30 exceeds its
//! 28 names, float64 timestamps, chunks_size 39). 30 fps.

use wamdata_manifests::ground_truth::TruthEpisode;

use wamdata_media::video::VideoCodec;

use super::Ctx;
use super::lerobot_robot::{Camera, LeRobotSub, feature, joints, write_sub};
use crate::error::SampleError;
use crate::lerobot::LeRobotVersion;
use crate::robot::RobotSignals;
use crate::scene::RobotCamera;

fn names(prefix: &[&str], n: usize, fmt: &dyn Fn(&str, usize) -> String) -> Vec<String> {
    prefix
        .iter()
        .flat_map(|p| (1..=n).map(move |j| fmt(p, j)))
        .collect()
}

fn eef_names() -> Vec<String> {
    let mut v = Vec::new();
    for side in ["left", "right"] {
        for a in ["x", "y", "z"] {
            v.push(format!("{side}_eef_pos_{a}"));
        }
        for a in ["x", "y", "z"] {
            v.push(format!("{side}_eef_rot_{a}"));
        }
    }
    v
}

fn cobot_state_names() -> Vec<String> {
    let mut v = Vec::new();
    for side in ["left", "right"] {
        v.extend((1..=6).map(|j| format!("{side}_arm_joint_{j}_rad")));
        v.push(format!("{side}_gripper_open_scale"));
    }
    v
}

fn g1_state_names() -> Vec<String> {
    let mut v = names(&["left", "right"], 7, &|s, j| {
        format!("{s}_arm_joint_{j}_rad")
    });
    v.extend(names(&["left", "right"], 7, &|s, j| {
        format!("{s}_hand_joint_{j}_rad")
    }));
    v
}

fn eef(sig: &RobotSignals, action: bool) -> Vec<f64> {
    let rows = if action { &sig.action } else { &sig.state };
    rows.iter()
        .flat_map(|r| {
            let mut v = Vec::with_capacity(12);
            for p in r.iter().flatten() {
                v.extend_from_slice(&p.pos);
                v.extend_from_slice(&p.euler);
            }
            v
        })
        .collect()
}

fn cobot_columns(sig: &RobotSignals) -> Vec<(String, Vec<f64>)> {
    let joint_rows = |action: bool| -> Vec<f64> {
        let rows = if action { &sig.action } else { &sig.state };
        rows.iter()
            .flat_map(|r| {
                r.iter()
                    .flatten()
                    .flat_map(|p| {
                        let mut v = joints(p, 6);
                        v.push(1.0 - p.closure);
                        v
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let open = |action: bool| -> Vec<f64> {
        let rows = if action { &sig.action } else { &sig.state };
        rows.iter()
            .flat_map(|r| {
                r.iter()
                    .flatten()
                    .map(|p| 1.0 - p.closure)
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let n = sig.ts.len();
    vec![
        ("observation.state".into(), joint_rows(false)),
        ("action".into(), joint_rows(true)),
        ("eef_sim_pose_state".into(), eef(sig, false)),
        ("eef_sim_pose_action".into(), eef(sig, true)),
        ("gripper_open_scale_state".into(), open(false)),
        ("gripper_open_scale_action".into(), open(true)),
        (
            "subtask_annotation".into(),
            (0..n)
                .flat_map(|i| [if i * 2 < n { 1.0 } else { 2.0 }, 0.0, 0.0, 0.0, 0.0])
                .collect(),
        ),
        ("scene_annotation".into(), vec![0.0; n]),
    ]
}

fn g1_columns(sig: &RobotSignals) -> Vec<(String, Vec<f64>)> {
    let rows = |action: bool| -> Vec<f64> {
        let rows = if action { &sig.action } else { &sig.state };
        rows.iter()
            .flat_map(|r| {
                let arms: Vec<f64> = r.iter().flatten().flat_map(|p| joints(p, 7)).collect();
                let hands: Vec<f64> = r
                    .iter()
                    .flatten()
                    .flat_map(|p| (0..7).map(move |j| p.closure * (0.6 + 0.1 * j as f64)))
                    .collect();
                let mut v = arms;
                v.extend(hands);
                v.extend([0.0, 0.0]); // the two unnamed trailing values of the real G1edu sets
                v
            })
            .collect()
    };
    vec![
        ("observation.state".into(), rows(false)),
        ("action".into(), rows(true)),
        ("eef_sim_pose_state".into(), eef(sig, false)),
        ("eef_sim_pose_action".into(), eef(sig, true)),
    ]
}

/// The two sub-datasets.
pub fn subs() -> Vec<LeRobotSub> {
    // RoboCOIN ships AV1 (LeRobot's default): the dexterous set is AV1 where the system FFmpeg
    // has SVT-AV1; the bimanual one (three cameras) is H.264, which LeRobot sets also use, so
    // that the sample stays quick to write. Both are encoded as LeRobot writes (GOP 2, CRF 30),
    // frame repeats included (docs/sample-data.md, Known limits: what that codec leaves of them).
    let codec = super::lerobot_codec();
    vec![
        LeRobotSub {
            source: "robocoin",
            tag: "robocoin_cobot",
            dir: "Cobot_Magic_stack_cups",
            version: LeRobotVersion::V21,
            robot_type: Some("agilex_cobot_magic"),
            fps: 30,
            chunks_size: 1000,
            episodes_per_file: 1,
            timestamp_f64: false,
            cameras: vec![
                Camera::new(
                    "observation.images.cam_high",
                    "head",
                    (160, 120),
                    RobotCamera::Head,
                ),
                Camera::new(
                    "observation.images.cam_left_wrist",
                    "wrist_left",
                    (96, 72),
                    RobotCamera::Wrist(0),
                ),
                Camera::new(
                    "observation.images.cam_right_wrist",
                    "wrist_right",
                    (96, 72),
                    RobotCamera::Wrist(1),
                ),
            ],
            codec: VideoCodec::H264,
            arms: [true, true],
            task: "Stack the blue cup on the red cup.",
            features: vec![
                feature("observation.state", "float32", &cobot_state_names(), None),
                feature("action", "float32", &cobot_state_names(), None),
                feature("eef_sim_pose_state", "float32", &eef_names(), None),
                feature("eef_sim_pose_action", "float32", &eef_names(), None),
                feature(
                    "gripper_open_scale_state",
                    "float32",
                    &[
                        "left_gripper_open_scale".into(),
                        "right_gripper_open_scale".into(),
                    ],
                    None,
                ),
                feature(
                    "gripper_open_scale_action",
                    "float32",
                    &[
                        "left_gripper_open_scale".into(),
                        "right_gripper_open_scale".into(),
                    ],
                    None,
                ),
                feature(
                    "subtask_annotation",
                    "int32",
                    &(0..5).map(|i| format!("subtask_{i}")).collect::<Vec<_>>(),
                    None,
                ),
                feature("scene_annotation", "int32", &["scene".into()], None),
            ],
            columns: cobot_columns,
        },
        LeRobotSub {
            source: "robocoin",
            tag: "robocoin_g1",
            dir: "Unitree_G1edu_place_bowl",
            version: LeRobotVersion::V21,
            robot_type: None,
            fps: 30,
            chunks_size: 39,
            episodes_per_file: 1,
            timestamp_f64: true,
            cameras: vec![Camera::new(
                "observation.images.ego_view",
                "head",
                (160, 120),
                RobotCamera::Head,
            )],
            codec,
            arms: [true, true],
            task: "Place the plastic bowl on the plate.",
            features: vec![
                feature("observation.state", "float32", &g1_state_names(), Some(30)),
                feature("action", "float32", &g1_state_names(), Some(30)),
                feature("eef_sim_pose_state", "float32", &eef_names(), None),
                feature("eef_sim_pose_action", "float32", &eef_names(), None),
            ],
            columns: g1_columns,
        },
    ]
}

/// Writes the RoboCOIN source under `robocoin/`.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let mut out = Vec::new();
    for sub in subs() {
        out.extend(write_sub(ctx, &sub)?);
    }
    // RoboCOIN's annotation tables beside the LeRobot metadata
    for sub in subs().iter().filter(|s| s.tag == "robocoin_cobot") {
        let path = ctx.file(&format!(
            "robocoin/{}/annotations/subtask_annotations.jsonl",
            sub.dir
        ))?;
        let text = "{\"subtask_index\": 0, \"subtask\": \"null\"}\n{\"subtask_index\": 1, \"subtask\": \"Grasp the blue cup\"}\n{\"subtask_index\": 2, \"subtask\": \"Place it on the red cup\"}\n{\"subtask_index\": 3, \"subtask\": \"End\"}\n";
        std::fs::write(&path, text).map_err(|e| SampleError::new(&path, e))?;
        let path = ctx.file(&format!(
            "robocoin/{}/annotations/scene_annotations.jsonl",
            sub.dir
        ))?;
        std::fs::write(
            &path,
            "{\"scene_index\": 0, \"scene\": \"A table with two cups.\"}\n",
        )
        .map_err(|e| SampleError::new(&path, e))?;
    }
    Ok(out)
}
