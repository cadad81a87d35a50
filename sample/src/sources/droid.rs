//! DROID as RLDS (FORMATS.md §5): TFRecord shards of one `tf.train.Example` per episode, the
//! per-step features flattened under `steps/…` and concatenated, JPEG frames per step for
//! `exterior_image_1_left`, `exterior_image_2_left` and `wrist_image_left`, Euler "xyz"
//! cartesian positions, gripper 1 = closed, 15 Hz (10 in the recipe). A single Franka arm (the
//! right-arm block). Native id: the episode's `episode_metadata/file_path`.

use std::io::BufWriter;

use serde_json::json;
use wamdata_manifests::ground_truth::TruthEpisode;
use wamdata_media::example::ExampleBuilder;
use wamdata_media::jpeg::encode_jpeg;
use wamdata_media::tfrecord::TfRecordWriter;

use super::lerobot_robot::joints;
use super::{Ctx, TruthInput, par_map, truth_episode};
use crate::case::{Case, catalogue};
use crate::error::{SampleError, SampleErrorKind};
use crate::motion::ArmPose;
use crate::robot::{render_robot_frame, robot_signals, span_speed, static_flags, truth_parts};
use crate::scene::{Canvas, RobotCamera, RobotScene};

/// Native rate.
pub const NATIVE_FPS: f64 = 15.0;
/// The recipe's rate.
pub const TARGET_FPS: f64 = 10.0;
/// Image features (without `steps/observation/`); index 0 is the head role.
pub const CAMERAS: [&str; 3] = [
    "exterior_image_1_left",
    "exterior_image_2_left",
    "wrist_image_left",
];
/// Camera roles in the same order.
pub const ROLES: [&str; 3] = ["head", "exterior_2", "wrist_right"];
/// JPEG size (a half of DROID's 320×180).
pub const SIZE: (u32, u32) = (160, 90);
/// TFRecord shards.
pub const SHARDS: usize = 2;
/// The version directory.
pub const VERSION_DIR: &str = "droid/1.0.1";

fn file_path(k: usize) -> String {
    format!("/nfs/droid/raw/IRIS/success/2023-07-07/Fri_Jul__7_09:42:{k:02}_2023/trajectory.h5")
}

fn flat(rows: &[[Option<ArmPose>; 2]], f: &dyn Fn(&ArmPose) -> Vec<f64>) -> Vec<f32> {
    rows.iter()
        .flat_map(|r| f(&r[1].expect("right arm")))
        .map(|v| v as f32)
        .collect()
}

fn cartesian(p: &ArmPose) -> Vec<f64> {
    vec![
        p.pos[0], p.pos[1], p.pos[2], p.euler[0], p.euler[1], p.euler[2],
    ]
}

/// Velocities by forward differences (the last repeated), width `w` per row.
fn velocity(v: &[f32], w: usize, fps: f64) -> Vec<f32> {
    let n = v.len() / w;
    (0..n)
        .flat_map(|i| {
            let j = (i + 1).min(n - 1);
            let i = if j == i { i.saturating_sub(1) } else { i };
            let j = if j == i { (i + 1).min(n - 1) } else { j };
            (0..w)
                .map(move |c| (v[j * w + c] - v[i * w + c]) * fps as f32)
                .collect::<Vec<_>>()
        })
        .collect()
}

fn episode_example(
    ctx: &Ctx,
    k: usize,
    case: &Case,
) -> Result<(Vec<u8>, TruthEpisode), SampleError> {
    let native_id = file_path(k);
    let label = format!("droid/{native_id}");
    let n = (case.target_frames as f64 * NATIVE_FPS / TARGET_FPS) as usize;
    let ts: Vec<f64> = (0..n).map(|i| i as f64 / NATIVE_FPS).collect();
    let sig = robot_signals(ctx.seed, &label, case, &ts, [false, true]);
    let scenes = [
        RobotScene::new(ctx.seed, &label),
        RobotScene::new(ctx.seed, &format!("{label}/ext2")),
    ];
    let (w, h) = SIZE;
    let mut images: Vec<Vec<Vec<u8>>> = (0..3).map(|_| Vec::with_capacity(n)).collect();
    let mut buf = vec![0u8; (w * h * 3) as usize];
    for (c, list) in images.iter_mut().enumerate() {
        let (scene, view) = match c {
            0 => (&scenes[0], RobotCamera::Head),
            1 => (&scenes[1], RobotCamera::Head),
            _ => (&scenes[0], RobotCamera::Wrist(1)),
        };
        for i in 0..n {
            let mut canvas = Canvas {
                w: w as usize,
                h: h as usize,
                px: &mut buf,
            };
            render_robot_frame(scene, view, c, case, &sig, NATIVE_FPS, i, &mut canvas);
            let jpeg = encode_jpeg(&buf, w, h, 80).map_err(|e| {
                SampleError::new(VERSION_DIR, SampleErrorKind::Media(e.to_string()))
            })?;
            list.push(jpeg);
        }
    }
    let state_cart = flat(&sig.state, &cartesian);
    let action_cart = flat(&sig.action, &cartesian);
    let state_joint = flat(&sig.state, &|p| joints(p, 7));
    let action_joint = flat(&sig.action, &|p| joints(p, 7));
    let state_grip = flat(&sig.state, &|p| vec![p.closure]);
    let action_grip = flat(&sig.action, &|p| vec![p.closure]);
    let cart_vel: Vec<f32> = velocity(&action_cart, 6, NATIVE_FPS)
        .iter()
        .map(|v| (v / (0.075 * NATIVE_FPS as f32)).clamp(-1.0, 1.0))
        .collect();
    let grip_vel = velocity(&action_grip, 1, NATIVE_FPS);
    let joint_vel = velocity(&action_joint, 7, NATIVE_FPS);
    let action: Vec<f32> = (0..n)
        .flat_map(|i| {
            cart_vel[i * 6..i * 6 + 6]
                .iter()
                .copied()
                .chain([action_grip[i]])
        })
        .collect();
    let text = b"Put the marker in the cup".to_vec();
    let flags: Vec<i64> = (0..n).map(|i| (i == 0) as i64).collect();
    let last: Vec<i64> = (0..n).map(|i| (i + 1 == n) as i64).collect();
    let mut b = ExampleBuilder::new()
        .bytes(
            "episode_metadata/file_path",
            vec![native_id.clone().into_bytes()],
        )
        .bytes(
            "episode_metadata/recording_folderpath",
            vec![
                native_id
                    .trim_end_matches("/trajectory.h5")
                    .as_bytes()
                    .to_vec(),
            ],
        )
        .bytes("episode_metadata/building", vec![b"IRIS".to_vec()])
        .bytes("episode_metadata/date", vec![b"2023-07-07".to_vec()])
        .ints("steps/is_first", flags)
        .ints("steps/is_last", last.clone())
        .ints("steps/is_terminal", last)
        .floats(
            "steps/reward",
            (0..n).map(|i| (i + 1 == n) as i32 as f32).collect(),
        )
        .floats("steps/discount", vec![1.0; n])
        .bytes("steps/language_instruction", vec![text; n])
        .bytes(
            "steps/language_instruction_2",
            vec![b"Place the marker into the cup".to_vec(); n],
        )
        .bytes("steps/language_instruction_3", vec![Vec::new(); n])
        .floats("steps/observation/cartesian_position", state_cart)
        .floats("steps/observation/joint_position", state_joint)
        .floats("steps/observation/gripper_position", state_grip)
        .floats("steps/action_dict/cartesian_position", action_cart)
        .floats("steps/action_dict/cartesian_velocity", cart_vel)
        .floats("steps/action_dict/gripper_position", action_grip)
        .floats("steps/action_dict/gripper_velocity", grip_vel)
        .floats("steps/action_dict/joint_position", action_joint)
        .floats("steps/action_dict/joint_velocity", joint_vel)
        .floats("steps/action", action);
    for (c, list) in images.into_iter().enumerate() {
        b = b.bytes(format!("steps/observation/{}", CAMERAS[c]), list);
    }
    let payload = b.encode_to_vec();

    let source_index = super::grid(&ts, TARGET_FPS, NATIVE_FPS);
    let static_f = static_flags(&sig);
    let mut parts = truth_parts(case, &ts, &source_index, &ROLES, Some(&static_f));
    for d in &mut parts.defects {
        if d.unit == "motion rate" {
            d.strength = span_speed(&sig, d.native);
            d.unit = "m/s (mean true speed)".into();
        }
    }
    // the tracking cases: record the measured strength
    let measured = crate::robot::tracking(&sig, 1);
    for d in &mut parts.defects {
        if d.kind.starts_with("untracked") {
            let (ratio, corr): (Vec<f64>, Vec<f64>) = measured.iter().copied().unzip();
            d.strength = if d.unit.starts_with("correlation") {
                corr.iter().sum::<f64>() / 3.0
            } else {
                ratio.iter().sum::<f64>() / 3.0
            };
            d.unit = format!(
                "{} (measured mean over x, y, z; ratios {:.2?}, correlations {:.2?})",
                d.unit, ratio, corr
            );
        }
    }
    let truth = truth_episode(
        TruthInput {
            source: "droid",
            sub_dataset: "droid",
            native_id,
            native_fps: NATIVE_FPS,
            target_fps: TARGET_FPS,
            ts: &ts,
        },
        parts,
    );
    Ok((payload, truth))
}

/// Writes the DROID source under `droid/`.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let cases: Vec<(usize, Case)> = catalogue("droid", ctx.scale, TARGET_FPS)
        .into_iter()
        .enumerate()
        .collect();
    let done = par_map(&cases, |(k, case)| episode_example(ctx, *k, case))?;
    for shard in 0..SHARDS {
        let path = ctx.file(&format!(
            "{VERSION_DIR}/droid-train.tfrecord-{shard:05}-of-{SHARDS:05}"
        ))?;
        let tmp = path.with_extension("tmp");
        let io = |e: std::io::Error| SampleError::new(&path, e);
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut w = TfRecordWriter::new(BufWriter::new(file));
        for (payload, _) in done.iter().skip(shard).step_by(SHARDS) {
            w.write_record(payload).map_err(io)?;
        }
        w.finish()
            .map_err(io)?
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        std::fs::rename(&tmp, &path).map_err(io)?;
    }
    let info = json!({
        "name": "droid",
        "version": "1.0.1",
        "description": "wamdata sample in the DROID RLDS layout (synthetic)",
        "splits": [{"name": "train", "numShards": SHARDS, "shardLengths": (0..SHARDS).map(|s| done.iter().skip(s).step_by(SHARDS).count().to_string()).collect::<Vec<_>>()}],
    });
    let path = ctx.file(&format!("{VERSION_DIR}/dataset_info.json"))?;
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&info).expect("json") + "\n",
    )
    .map_err(|e| SampleError::new(&path, e))?;
    let mut feats = serde_json::Map::new();
    for key in [
        "cartesian_position:6",
        "joint_position:7",
        "gripper_position:1",
    ] {
        let (k, n) = key.split_once(':').expect("k:n");
        feats.insert(
            format!("steps/observation/{k}"),
            json!({"dtype": "float64", "shape": [n.parse::<u32>().expect("n")]}),
        );
    }
    for c in CAMERAS {
        feats.insert(
            format!("steps/observation/{c}"),
            json!({"dtype": "uint8", "shape": [SIZE.1, SIZE.0, 3], "encoding": "jpeg"}),
        );
    }
    let path = ctx.file(&format!("{VERSION_DIR}/features.json"))?;
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&feats).expect("json") + "\n",
    )
    .map_err(|e| SampleError::new(&path, e))?;
    Ok(done.into_iter().map(|(_, t)| t).collect())
}
