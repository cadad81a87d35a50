//! Egocentric human video in the EgoDex layout (FORMATS.md §2): `part1/<task>/<k>.mp4` with
//! `<k>.hdf5` beside it (camera intrinsics, SE(3) transforms in the ARKit world frame for the
//! camera, the wrists, forearms and the 24 finger joints per hand, confidences, the language
//! attributes). 30 fps. Native id: `part1/<task>/<k>`. The frames are 192×108, a tenth of the
//! real 1920×1080, and the intrinsics are scaled with them.

use wamdata_manifests::Reason;
use wamdata_manifests::curated::FrameRange;
use wamdata_manifests::ground_truth::{TruthEpisode, TruthRange};
use wamdata_manifests::rotation::{Mat3, axis_rotation, mat_mul};
use wamdata_media::video::VideoCodec;

use super::{Ctx, TruthInput, damage_video, par_map, truth_episode, write_video};
use crate::case::{Case, Effect, VisionKind, catalogue, target_range};
use crate::error::{SampleError, SampleErrorKind};
use crate::h5::{H5Attr, H5Data, H5Tree, write_h5};
use crate::rng::Stream;
use crate::robot::{PIXEL_NOISE, lighting, picture_edits, source_frame, truth_parts};
use crate::scene::{Canvas, EgoScene, HandView, expose, fill, project_pinhole};

/// Frame rate (native and target).
pub const FPS: f64 = 30.0;
/// Frame size.
pub const SIZE: (u32, u32) = (192, 108);
/// Intrinsics (fx, fy, cx, cy) for [`SIZE`]: EgoDex's constant ones scaled by 0.1.
pub const INTRINSICS: [f64; 4] = [73.66339, 73.66339, 96.0, 54.0];
/// The tasks the cases alternate between.
pub const TASKS: [(&str, &str, &str); 2] = [
    (
        "basic_pick_place",
        "Pick up the red cup and place it on the plate.",
        "Pick up the red cup from the plate and put it back on the table.",
    ),
    (
        "fold_towel",
        "Fold the towel in half.",
        "Unfold the towel and lay it flat.",
    ),
];

/// The 24 finger joints of one hand, in EgoDex's naming (without the side prefix).
pub fn finger_joints() -> Vec<String> {
    let mut v: Vec<String> = ["Knuckle", "IntermediateBase", "IntermediateTip", "Tip"]
        .iter()
        .map(|j| format!("Thumb{j}"))
        .collect();
    for f in ["Index", "Middle", "Ring", "Little"] {
        for j in [
            "Metacarpal",
            "Knuckle",
            "IntermediateBase",
            "IntermediateTip",
            "Tip",
        ] {
            v.push(format!("{f}Finger{j}"));
        }
    }
    v
}

struct Job {
    task: (&'static str, &'static str, &'static str),
    k: usize,
    case: Case,
}

/// Writes the egocentric source under `egocentric/`.
pub fn write(ctx: &Ctx) -> Result<Vec<TruthEpisode>, SampleError> {
    let jobs: Vec<Job> = catalogue("egocentric", ctx.scale, FPS)
        .into_iter()
        .enumerate()
        .map(|(i, case)| Job {
            task: TASKS[i % 2],
            k: i / 2,
            case,
        })
        .collect();
    par_map(&jobs, |job| write_episode(ctx, job))
}

fn smooth01(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// How far into an item's span `t` is, with 0.3 s ramps inside the span.
fn envelope(start: f64, end: f64, t: f64) -> f64 {
    smooth01((t - start) / 0.3).min(smooth01((end - t) / 0.3))
}

struct Pose {
    cam_r: Mat3,
    yaw: f64,
    pitch: f64,
    hands: [HandView; 2],
}

fn poses(seed: u64, label: &str, case: &Case, n: usize) -> Vec<Pose> {
    let mut rng = Stream::new(seed, &format!("{label}/hands"));
    let ph: Vec<f64> = (0..12)
        .map(|_| rng.range(0.0, std::f64::consts::TAU))
        .collect();
    let names = finger_joints();
    (0..n)
        .map(|i| {
            let t = i as f64 / FPS;
            let mut yaw = 0.15 * (0.4 * t + ph[0]).sin();
            let pitch = -0.1 + 0.06 * (0.3 * t + ph[1]).sin();
            let (mut out, mut edge) = (0.0f64, 0.0f64);
            for p in &case.items {
                match p.effect {
                    Effect::HandsOut => out = out.max(envelope(p.start_s, p.end_s, t)),
                    Effect::HandsEdge => edge = edge.max(envelope(p.start_s, p.end_s, t)),
                    Effect::Vision(VisionKind::FastPan(v)) => {
                        let rate = v as f64 * SIZE.0 as f64 / INTRINSICS[0];
                        yaw += rate * (t.clamp(p.start_s, p.end_s) - p.start_s);
                    }
                    _ => {}
                }
            }
            let hands = [0usize, 1].map(|side| {
                let sx = if side == 0 { -1.0 } else { 1.0 };
                let o = side * 3 + 2;
                let z = -0.42 + 0.04 * (0.7 * t + ph[o + 2]).sin();
                let half_width = INTRINSICS[2] / INTRINSICS[0] * -z;
                let x = sx * (0.10 + 0.04 * (1.1 * t + ph[o]).sin()) * (1.0 - edge)
                    + sx * 0.9 * half_width * edge;
                let y = -0.08 + 0.03 * (0.9 * t + ph[o + 1]).sin() - 0.7 * out;
                let wrist = [x, y, z];
                let fingers = names
                    .iter()
                    .enumerate()
                    .map(|(j, _)| {
                        let finger = if j < 4 { 0 } else { 1 + (j - 4) / 5 };
                        let joint = if j < 4 { j + 1 } else { (j - 4) % 5 };
                        let angle =
                            sx * (-0.6 + 0.3 * finger as f64) + 0.1 * (1.3 * t + ph[8]).sin();
                        let r = 0.018 * (joint as f64 + 1.0);
                        [
                            wrist[0] + r * angle.sin(),
                            wrist[1] + r * angle.cos(),
                            wrist[2] - 0.01 * joint as f64,
                        ]
                    })
                    .collect();
                HandView { wrist, fingers }
            });
            let cam_r = mat_mul(&axis_rotation(1, yaw), &axis_rotation(0, pitch));
            Pose {
                cam_r,
                yaw,
                pitch,
                hands,
            }
        })
        .collect()
}

fn in_view(p: [f64; 3]) -> bool {
    project_pinhole(p, INTRINSICS)
        .is_some_and(|q| q[0] >= 0.0 && q[0] < SIZE.0 as f64 && q[1] >= 0.0 && q[1] < SIZE.1 as f64)
}

fn write_episode(ctx: &Ctx, job: &Job) -> Result<TruthEpisode, SampleError> {
    let (task, desc1, desc2) = job.task;
    let native_id = format!("part1/{task}/{}", job.k);
    let label = format!("egocentric/{native_id}");
    let n = job.case.target_frames as usize;
    let ts: Vec<f64> = (0..n).map(|i| i as f64 / FPS).collect();
    let pose = poses(ctx.seed, &label, &job.case, n);
    let scene = EgoScene::new(ctx.seed, &label);
    let mp4 = ctx.file(&format!("egocentric/{native_id}.mp4"))?;
    let (w, h) = SIZE;
    write_video(&mp4, VideoCodec::H264, SIZE, FPS as u32, n, |i, buf| {
        let k = source_frame(&job.case, 0, i, FPS);
        let (gain, fill_c, _blur, shift) = picture_edits(&job.case, 0, k, FPS);
        let p = &pose[k];
        let mut canvas = Canvas {
            w: w as usize,
            h: h as usize,
            px: buf,
        };
        scene.render(
            p.yaw,
            p.pitch,
            &p.hands,
            INTRINSICS,
            ((shift * w as f32) as i64, 0),
            &mut canvas,
        );
        match fill_c {
            Some((c, noise)) => fill(buf, c, noise, scene.seed, k as u64),
            None => expose(
                buf,
                gain * lighting(scene.seed, k as f64 / FPS),
                PIXEL_NOISE,
                scene.seed,
                k as u64,
            ),
        }
    })?;
    damage_video(&job.case, &mp4)?;
    let h5 = ctx.file(&format!("egocentric/{native_id}.hdf5"))?;
    write_h5(&h5, &hdf5_tree(&job.case, &pose, desc1, desc2, task))
        .map_err(|e| SampleError::new(&h5, SampleErrorKind::Hdf5(e.to_string())))?;

    let source_index = super::grid(&ts, FPS, FPS);
    let mut parts = truth_parts(&job.case, &ts, &source_index, &["head"], None);
    // hands out of view: the frames where neither wrist projects into the picture
    for item in job
        .case
        .items
        .iter()
        .filter(|p| p.effect == Effect::HandsOut)
    {
        let out: Vec<usize> = (0..n)
            .filter(|&i| !pose[i].hands.iter().any(|hd| in_view(hd.wrist)))
            .collect();
        let (Some(&a), Some(&b)) = (out.first(), out.last()) else {
            continue;
        };
        let native = FrameRange {
            start: a as u64,
            end: b as u64 + 1,
        };
        parts.removed.retain(|r| r.reason != Reason::HandsOutOfView);
        if let Some(frames) = target_range(&source_index, native) {
            parts.removed.push(TruthRange {
                frames,
                reason: Reason::HandsOutOfView,
                camera: None,
            });
        }
        if let Some(d) = parts.defects.iter_mut().find(|d| d.kind == item.name) {
            d.native = native;
            d.seconds = [ts[a], ts[b] + 1.0 / FPS];
        }
    }
    Ok(truth_episode(
        TruthInput {
            source: "egocentric",
            sub_dataset: task,
            native_id,
            native_fps: FPS,
            target_fps: FPS,
            ts: &ts,
        },
        parts,
    ))
}

/// Where a named joint is (camera frame) in a pose.
type JointFn = Box<dyn Fn(&Pose) -> [f64; 3]>;

fn se3(r: &Mat3, t: [f64; 3]) -> [f32; 16] {
    let mut m = [0f32; 16];
    for i in 0..3 {
        for j in 0..3 {
            m[i * 4 + j] = r[i][j] as f32;
        }
        m[i * 4 + 3] = t[i] as f32;
    }
    m[15] = 1.0;
    m
}

fn hdf5_tree(case: &Case, pose: &[Pose], desc1: &str, desc2: &str, task: &str) -> H5Tree {
    let n = pose.len();
    let cam_t = [0.0, 1.5, 0.0];
    let to_world = |p: &Pose, q: [f64; 3]| -> [f64; 3] {
        let r = &p.cam_r;
        [0, 1, 2].map(|i| cam_t[i] + r[i][0] * q[0] + r[i][1] * q[1] + r[i][2] * q[2])
    };
    let mut t = H5Tree::new();
    t.dataset(
        "camera/intrinsic",
        vec![3, 3],
        H5Data::F32(vec![
            INTRINSICS[0] as f32,
            0.0,
            INTRINSICS[2] as f32,
            0.0,
            INTRINSICS[1] as f32,
            INTRINSICS[3] as f32,
            0.0,
            0.0,
            1.0,
        ]),
    );
    let mut cam = Vec::with_capacity(n * 16);
    for p in pose {
        cam.extend_from_slice(&se3(&p.cam_r, cam_t));
    }
    t.dataset("transforms/camera", vec![n, 4, 4], H5Data::F32(cam));
    let fingers = finger_joints();
    for (side, prefix) in ["left", "right"].iter().enumerate() {
        let mut joints: Vec<(String, JointFn)> = vec![
            (
                format!("{prefix}Hand"),
                Box::new(move |p: &Pose| p.hands[side].wrist),
            ),
            (
                format!("{prefix}Forearm"),
                Box::new(move |p: &Pose| {
                    let w = p.hands[side].wrist;
                    [w[0] * 1.3, w[1] - 0.12, w[2] + 0.15]
                }),
            ),
        ];
        for (j, name) in fingers.iter().enumerate() {
            joints.push((
                format!("{prefix}{name}"),
                Box::new(move |p: &Pose| p.hands[side].fingers[j]),
            ));
        }
        for (name, at) in joints {
            let mut m = Vec::with_capacity(n * 16);
            let mut conf = Vec::with_capacity(n);
            for p in pose {
                let local = at(p);
                m.extend_from_slice(&se3(&p.cam_r, to_world(p, local)));
                conf.push(if in_view(local) { 0.93 } else { 0.003 });
            }
            t.dataset(format!("transforms/{name}"), vec![n, 4, 4], H5Data::F32(m));
            t.dataset(format!("confidences/{name}"), vec![n], H5Data::F32(conf));
        }
    }
    let empty = case.items.iter().any(|p| p.effect == Effect::EmptyLanguage);
    let second = case
        .items
        .iter()
        .any(|p| p.effect == Effect::SecondDescription);
    let (d1, d2, which, kind) = if empty {
        ("", "", "1", "reset")
    } else if second {
        ("", desc2, "2", "reversible")
    } else {
        (desc1, desc2, "1", "reversible")
    };
    t.attr("llm_description", H5Attr::Str(d1.into()));
    t.attr("llm_description2", H5Attr::Str(d2.into()));
    t.attr("which_llm_description", H5Attr::Str(which.into()));
    t.attr("llm_type", H5Attr::Str(kind.into()));
    t.attr(
        "llm_verbs",
        H5Attr::StrList(vec!["pick".into(), "place".into()]),
    );
    t.attr(
        "llm_objects",
        H5Attr::StrList(vec!["cup".into(), "plate".into()]),
    );
    t.attr("task", H5Attr::Str(task.into()));
    t.attr(
        "environment",
        H5Attr::Str("kitchen table, hand:both".into()),
    );
    t.attr("session_name", H5Attr::Str(format!("{task}_session")));
    t.attr("annotated", H5Attr::Bool(true));
    t.attr("annotator_version", H5Attr::Str("1.0".into()));
    t
}
