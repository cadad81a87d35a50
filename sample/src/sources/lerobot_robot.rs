//! Robot sources stored as LeRobot datasets (RoboCOIN v2.1, InternData-A1 v3.0): one
//! sub-dataset = one LeRobot dataset directory. Native id: `<dataset dir>/episode_<index:06>`.

use wamdata_manifests::ground_truth::TruthEpisode;
use wamdata_manifests::rotation::{QuatOrder, matrix_to_quat};
use wamdata_media::video::VideoCodec;

use super::{Ctx, TruthInput, truth_episode};
use crate::case::{Effect, catalogue};
use crate::error::SampleError;
use crate::lerobot::{
    CameraSpec, DatasetSpec, EpisodeData, FeatureSpec, LeRobotVersion, write_dataset,
};
use crate::motion::ArmPose;
use crate::robot::{
    RobotSignals, euler_matrix, render_robot_frame, robot_signals, span_speed, static_flags,
    truth_parts,
};
use crate::scene::{Canvas, RobotCamera, RobotScene};

/// One camera of a sub-dataset.
#[derive(Debug, Clone)]
pub struct Camera {
    /// Feature key.
    pub key: &'static str,
    /// The role the sources.toml gives it.
    pub role: &'static str,
    /// Size.
    pub size: (u32, u32),
    /// What it sees.
    pub view: RobotCamera,
}

impl Camera {
    /// A camera from its feature key, role, size and view.
    pub const fn new(
        key: &'static str,
        role: &'static str,
        size: (u32, u32),
        view: RobotCamera,
    ) -> Camera {
        Camera {
            key,
            role,
            size,
            view,
        }
    }
}

/// Builds the feature columns (key, row-major values) of an episode from its signals.
pub type ColumnsFn = fn(&RobotSignals) -> Vec<(String, Vec<f64>)>;

/// One LeRobot sub-dataset of a robot source.
pub struct LeRobotSub {
    /// Source name.
    pub source: &'static str,
    /// Catalogue tag.
    pub tag: &'static str,
    /// Directory under the source root (also the sub-dataset name).
    pub dir: &'static str,
    /// Format version.
    pub version: LeRobotVersion,
    /// `robot_type`.
    pub robot_type: Option<&'static str>,
    /// Frame rate (native = target for these sources).
    pub fps: u32,
    /// `chunks_size`.
    pub chunks_size: u32,
    /// v3.0 episodes per file.
    pub episodes_per_file: usize,
    /// Quirk: float64 timestamps.
    pub timestamp_f64: bool,
    /// Cameras; index 0 is the head.
    pub cameras: Vec<Camera>,
    /// Video codec.
    pub codec: VideoCodec,
    /// Which arms the embodiment has.
    pub arms: [bool; 2],
    /// The language instruction.
    pub task: &'static str,
    /// Numeric features.
    pub features: Vec<FeatureSpec>,
    /// The columns of an episode from its signals.
    pub columns: ColumnsFn,
}

/// A feature spec from a key, dtype and names (the width is the names' count unless given).
pub fn feature(key: &str, dtype: &str, names: &[String], width: Option<usize>) -> FeatureSpec {
    FeatureSpec {
        key: key.to_string(),
        dtype: dtype.to_string(),
        names: serde_json::Value::from(names.to_vec()),
        width: width.unwrap_or(names.len()),
    }
}

/// `[x, y, z, qw, qx, qy, qz]` of a pose (InternData-A1's tcp_to_robot layout, quaternion wxyz).
pub fn pose7_wxyz(p: &ArmPose) -> [f64; 7] {
    let q = matrix_to_quat(&euler_matrix(p.euler), QuatOrder::Wxyz);
    [p.pos[0], p.pos[1], p.pos[2], q[0], q[1], q[2], q[3]]
}

/// Synthetic joint angles that move with the pose (the sample has no kinematics; joints are
/// kept as native columns only).
pub fn joints(p: &ArmPose, n: usize) -> Vec<f64> {
    (0..n)
        .map(|j| 0.8 * p.pos[j % 3] + 0.3 * p.euler[(j + 1) % 3] + 0.05 * j as f64)
        .collect()
}

/// Writes one sub-dataset; returns the truth of its episodes.
pub fn write_sub(ctx: &Ctx, sub: &LeRobotSub) -> Result<Vec<TruthEpisode>, SampleError> {
    let fps = sub.fps as f64;
    let cases = catalogue(sub.tag, ctx.scale, fps);
    let root = ctx.out.join(sub.source).join(sub.dir);
    struct Ep {
        native_id: String,
        table_ts: Vec<f64>,
        sig: RobotSignals,
        scene: RobotScene,
    }
    let eps: Vec<Ep> = cases
        .iter()
        .enumerate()
        .map(|(i, case)| {
            let native_id = format!("{}/episode_{i:06}", sub.dir);
            let label = format!("{}/{native_id}", sub.source);
            let n = case.target_frames as usize;
            let ts: Vec<f64> = (0..n).map(|k| k as f64 / fps).collect();
            let sig = robot_signals(ctx.seed, &label, case, &ts, sub.arms);
            // misalignment: the table's timestamps are off on the planted frames
            let mut table_ts = ts.clone();
            for p in &case.items {
                if let Effect::Misaligned(periods) = p.effect {
                    for (k, t) in table_ts.iter_mut().enumerate() {
                        let tk = k as f64 / fps;
                        if tk >= p.start_s - 1e-9 && tk < p.end_s - 1e-9 {
                            *t += periods / fps;
                        }
                    }
                }
            }
            Ep {
                native_id,
                table_ts,
                sig,
                scene: RobotScene::new(ctx.seed, &label),
            }
        })
        .collect();
    let spec = DatasetSpec {
        version: sub.version,
        robot_type: sub.robot_type.map(str::to_string),
        fps: sub.fps,
        chunks_size: sub.chunks_size,
        features: sub.features.clone(),
        cameras: sub
            .cameras
            .iter()
            .map(|c| CameraSpec {
                key: c.key.to_string(),
                width: c.size.0,
                height: c.size.1,
                codec: sub.codec,
            })
            .collect(),
        episodes_per_file: sub.episodes_per_file,
        timestamp_f64: sub.timestamp_f64,
        extra_info: serde_json::Map::new(),
    };
    let data: Vec<EpisodeData<'_>> = eps
        .iter()
        .zip(&cases)
        .map(|(ep, case)| {
            let cams = sub.cameras.clone();
            EpisodeData {
                task: sub.task.to_string(),
                timestamps: ep.table_ts.clone(),
                columns: (sub.columns)(&ep.sig),
                render: Box::new(move |c: usize, i: usize, buf: &mut [u8]| {
                    let cam = &cams[c];
                    let mut canvas = Canvas {
                        w: cam.size.0 as usize,
                        h: cam.size.1 as usize,
                        px: buf,
                    };
                    render_robot_frame(&ep.scene, cam.view, c, case, &ep.sig, fps, i, &mut canvas);
                }),
                video_frames: None,
            }
        })
        .collect();
    write_dataset(&root, &spec, data)?;
    let roles: Vec<&str> = sub.cameras.iter().map(|c| c.role).collect();
    Ok(eps
        .iter()
        .zip(&cases)
        .map(|(ep, case)| {
            let source_index = super::grid(&ep.table_ts, fps, fps);
            let flags = static_flags(&ep.sig);
            let mut parts = truth_parts(case, &ep.table_ts, &source_index, &roles, Some(&flags));
            for d in &mut parts.defects {
                if d.unit == "motion rate" {
                    d.strength = span_speed(&ep.sig, d.native);
                    d.unit = "m/s (mean true speed)".into();
                }
            }
            truth_episode(
                TruthInput {
                    source: sub.source,
                    sub_dataset: sub.dir,
                    native_id: ep.native_id.clone(),
                    native_fps: fps,
                    target_fps: fps,
                    ts: &ep.table_ts,
                },
                parts,
            )
        })
        .collect())
}
