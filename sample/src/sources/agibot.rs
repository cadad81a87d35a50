//! AgiBot World (Beta) native layout (FORMATS.md §3): `task_info/task_<id>.json`,
//! `observations/<task>/<episode>/videos/{head,hand_left,hand_right}_color.mp4`,
//! `proprio_stats/<task>/<episode>/proprio_stats.h5`. 30 Hz native with jittery int64 ns
//! timestamps; the recipe samples it at 15. Native id: `<task_id>/<episode_id>`.

use serde_json::json;
use wamdata_manifests::ground_truth::TruthEpisode;
use wamdata_manifests::rotation::{QuatOrder, matrix_to_quat};
use wamdata_media::video::VideoCodec;

use super::{Ctx, TruthInput, damage_video, par_map, truth_episode, write_video};
use crate::case::{Case, catalogue};
use crate::error::{SampleError, SampleErrorKind};
use crate::h5::{H5Data, H5Tree, write_h5};
use crate::motion::ArmPose;
use crate::robot::{
    RobotSignals, euler_matrix, render_robot_frame, robot_signals, sample_times, span_speed,
    static_flags, truth_parts,
};
use crate::scene::{Canvas, RobotCamera, RobotScene};

/// Native rate.
pub const NATIVE_FPS: f64 = 30.0;
/// The recipe's rate.
pub const TARGET_FPS: f64 = 15.0;
/// Camera names (files `<name>_color.mp4`); index 0 is the head.
pub const CAMERAS: [&str; 3] = ["head", "hand_left", "hand_right"];
const SIZES: [(u32, u32); 3] = [(160, 120), (96, 72), (96, 72)];
/// The two tasks the cases alternate between.
pub const TASKS: [(u32, &str, &str); 2] = [
    (
        327,
        "Pack the snacks into the shopping bag",
        "A shopping bag and three snack boxes are on the table.",
    ),
    (
        351,
        "Put the cups on the shelf",
        "Two cups stand on the table in front of a shelf.",
    ),
];
/// Nanosecond epoch of the first sample of the first episode.
const EPOCH_NS: i64 = 1_717_000_000_000_000_000;

struct Job {
    task: (u32, &'static str, &'static str),
    episode_id: u64,
    case: Case,
}

/// Writes the AgiBot source under `agibot/`.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let jobs: Vec<Job> = catalogue("agibot", ctx.scale, TARGET_FPS)
        .into_iter()
        .enumerate()
        .map(|(k, case)| Job {
            task: TASKS[k % 2],
            episode_id: 685_000 + k as u64,
            case,
        })
        .collect();
    let truths = par_map(&jobs, |job| write_episode(ctx, job))?;
    for (task_id, name, scene) in TASKS {
        let episodes: Vec<_> = jobs
            .iter()
            .filter(|j| j.task.0 == task_id)
            .map(|j| {
                let n = (j.case.target_frames * 2) as i64;
                json!({
                    "episode_id": j.episode_id,
                    "task_name": name,
                    "init_scene_text": scene,
                    "english_task_name": name,
                    "label_info": {"action_config": [
                        {"start_frame": 0, "end_frame": n / 2, "action_text": "Grasp the first object", "skill": "Pick"},
                        {"start_frame": n / 2, "end_frame": n - 1, "action_text": "Place it at the target", "skill": "Place"},
                    ]},
                })
            })
            .collect();
        let path = ctx.file(&format!("agibot/task_info/task_{task_id}.json"))?;
        let text = serde_json::to_string_pretty(&episodes).expect("json");
        std::fs::write(&path, text + "\n").map_err(|e| SampleError::new(&path, e))?;
    }
    Ok(truths)
}

fn write_episode(ctx: &Ctx, job: &Job) -> Result<TruthEpisode, SampleError> {
    let (task_id, _, _) = job.task;
    let native_id = format!("{task_id}/{}", job.episode_id);
    let label = format!("agibot/{native_id}");
    let n = (job.case.target_frames * 2) as usize;
    let ts = sample_times(ctx.seed, &label, NATIVE_FPS, n, 0.005);
    let sig = robot_signals(ctx.seed, &label, &job.case, &ts, [true, true]);
    let scene = RobotScene::new(ctx.seed, &label);
    let dir = format!("agibot/observations/{task_id}/{}/videos", job.episode_id);
    for (c, name) in CAMERAS.iter().enumerate() {
        let path = ctx.file(&format!("{dir}/{name}_color.mp4"))?;
        let kind = if c == 0 {
            RobotCamera::Head
        } else {
            RobotCamera::Wrist(c - 1)
        };
        let (w, h) = SIZES[c];
        write_video(
            &path,
            VideoCodec::H264,
            (w, h),
            NATIVE_FPS as u32,
            n,
            |i, buf| {
                let mut canvas = Canvas {
                    w: w as usize,
                    h: h as usize,
                    px: buf,
                };
                render_robot_frame(&scene, kind, c, &job.case, &sig, NATIVE_FPS, i, &mut canvas);
            },
        )?;
        if c == 0 {
            damage_video(&job.case, &path)?;
        }
    }
    let split_effector = job.episode_id % 3 == 2;
    let h5 = ctx.file(&format!(
        "agibot/proprio_stats/{task_id}/{}/proprio_stats.h5",
        job.episode_id
    ))?;
    write_h5(&h5, &proprio_tree(ctx.seed, &label, &sig, split_effector))
        .map_err(|e| SampleError::new(&h5, SampleErrorKind::Hdf5(e.to_string())))?;

    // truth: video frame i ↔ proprio row i; times are the proprio timestamps
    let source_index = super::grid(&ts, TARGET_FPS, NATIVE_FPS);
    let flags = static_flags(&sig);
    let mut parts = truth_parts(&job.case, &ts, &source_index, &CAMERAS, Some(&flags));
    for d in &mut parts.defects {
        if d.unit == "motion rate" {
            d.strength = span_speed(&sig, d.native);
            d.unit = "m/s (mean true speed)".into();
        }
    }
    Ok(truth_episode(
        TruthInput {
            source: "agibot",
            sub_dataset: &format!("task_{task_id}"),
            native_id,
            native_fps: NATIVE_FPS,
            target_fps: TARGET_FPS,
            ts: &ts,
        },
        parts,
    ))
}

fn pose_rows(rows: &[[Option<ArmPose>; 2]]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut pos = Vec::with_capacity(rows.len() * 6);
    let mut quat = Vec::with_capacity(rows.len() * 8);
    let mut grip = Vec::with_capacity(rows.len() * 2);
    for row in rows {
        for p in row.iter().map(|p| p.expect("AgiBot has two arms")) {
            pos.extend_from_slice(&p.pos);
            quat.extend_from_slice(&matrix_to_quat(&euler_matrix(p.euler), QuatOrder::Xyzw));
            grip.push(p.closure);
        }
    }
    (pos, quat, grip)
}

/// `row` repeated `n` times.
fn repeat_row(n: usize, row: &[f64]) -> Vec<f64> {
    row.iter().copied().cycle().take(n * row.len()).collect()
}

/// The `proprio_stats.h5` tree: state and action groups as FORMATS.md §3 lists them, the action
/// rows present only on a subset of frames (`action/<group>/index`), several empty datasets.
fn proprio_tree(seed: u64, label: &str, sig: &RobotSignals, split_effector: bool) -> H5Tree {
    let n = sig.ts.len();
    let mut rng = crate::rng::Stream::new(seed, &format!("{label}/proprio"));
    let mut t = H5Tree::new();
    let ts_ns: Vec<i64> = sig
        .ts
        .iter()
        .map(|s| EPOCH_NS + (s * 1e9).round() as i64)
        .collect();
    t.dataset("timestamp", vec![n], H5Data::I64(ts_ns));
    let (pos, quat, grip) = pose_rows(&sig.state);
    t.dataset("state/end/position", vec![n, 2, 3], H5Data::F64(pos));
    t.dataset("state/end/orientation", vec![n, 2, 4], H5Data::F64(quat));
    // the state gripper runs 0..120 (FORMATS.md §3), the action 0..1
    let state_grip: Vec<f64> = grip.iter().map(|g| g * 120.0).collect();
    if split_effector {
        let l: Vec<f64> = state_grip.iter().step_by(2).copied().collect();
        let r: Vec<f64> = state_grip.iter().skip(1).step_by(2).copied().collect();
        t.dataset("state/left_effector/position", vec![n, 1], H5Data::F64(l));
        t.dataset("state/right_effector/position", vec![n, 1], H5Data::F64(r));
    } else {
        t.dataset(
            "state/effector/position",
            vec![n, 2],
            H5Data::F64(state_grip),
        );
    }
    let joints: Vec<f64> = (0..n * 14)
        .map(|i| 0.3 * ((i / 14) as f64 * 0.05 + (i % 14) as f64).sin())
        .collect();
    t.dataset(
        "state/joint/position",
        vec![n, 14],
        H5Data::F64(joints.clone()),
    );
    t.dataset(
        "state/joint/current_value",
        vec![n, 14],
        H5Data::F64((0..n * 14).map(|_| rng.range(-2.0, 2.0)).collect()),
    );
    t.dataset("state/joint/effort", vec![0], H5Data::F64(vec![]));
    t.dataset("state/joint/velocity", vec![0], H5Data::F64(vec![]));
    t.dataset("state/end/wrench", vec![0], H5Data::F64(vec![]));
    // head [yaw, pitch] sways a little, the waist [pitch, lift] holds; commands equal the state
    let head: Vec<f64> = (0..n)
        .flat_map(|i| [0.02 * (i as f64 * 0.01).sin(), 0.35])
        .collect();
    let waist = repeat_row(n, &[0.05, 0.25]);
    t.dataset("state/head/position", vec![n, 2], H5Data::F64(head.clone()));
    t.dataset(
        "state/waist/position",
        vec![n, 2],
        H5Data::F64(waist.clone()),
    );
    t.dataset(
        "state/robot/position",
        vec![n, 3],
        H5Data::F64(repeat_row(n, &[0.0, 0.0, 0.0])),
    );
    t.dataset(
        "state/robot/orientation",
        vec![n, 4],
        H5Data::F64(repeat_row(n, &[0.0, 0.0, -0.167, 0.986])),
    );

    // Actions: recorded on most frames but not all (every 7th frame missing), with `index`.
    let index: Vec<i64> = (0..n as i64).filter(|i| i % 7 != 3).collect();
    let m = index.len();
    let rows: Vec<[Option<ArmPose>; 2]> = index.iter().map(|&i| sig.action[i as usize]).collect();
    let (apos, aquat, agrip) = pose_rows(&rows);
    t.dataset("action/end/position", vec![m, 2, 3], H5Data::F64(apos));
    t.dataset("action/end/orientation", vec![m, 2, 4], H5Data::F64(aquat));
    t.dataset("action/end/index", vec![m], H5Data::I64(index.clone()));
    t.dataset("action/effector/position", vec![m, 2], H5Data::F64(agrip));
    t.dataset("action/effector/index", vec![m], H5Data::I64(index.clone()));
    t.dataset("action/effector/force", vec![0], H5Data::F64(vec![]));
    t.dataset("action/joint/position", vec![n, 14], H5Data::F64(joints));
    t.dataset(
        "action/joint/index",
        vec![n],
        H5Data::I64((0..n as i64).collect()),
    );
    t.dataset("action/head/position", vec![n, 2], H5Data::F64(head));
    t.dataset("action/waist/position", vec![n, 2], H5Data::F64(waist));
    t.dataset(
        "action/robot/velocity",
        vec![n, 2],
        H5Data::F64(repeat_row(n, &[0.0, 0.0])),
    );
    t.dataset("action/robot/index", vec![0], H5Data::I64(vec![]));
    t
}
