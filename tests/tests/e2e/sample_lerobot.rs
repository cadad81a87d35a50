//! The sample generator's LeRobot writer (`wamdata_sample::lerobot`), read back three ways: by
//! the project's own LeRobot readers (`wamdata_ingest::lerobot`), by pyarrow
//! (`tests/py/check_sample_lerobot.py`), and by `ffprobe -count_frames`.

use std::path::{Path, PathBuf};

use bytes::Bytes;
use serde_json::{Value, json};
use wamdata_ingest::lerobot::frames::read_episode_frames;
use wamdata_ingest::lerobot::info::{
    CodebaseVersion, Dtype, LeRobotInfo, TemplateValue, format_template,
};
use wamdata_ingest::lerobot::meta::{read_episodes_jsonl, read_tasks_jsonl, read_tasks_parquet};
use wamdata_manifests::Reason;
use wamdata_manifests::safe_path::DatasetRoot;
use wamdata_sample::lerobot::{
    CameraSpec, DatasetSpec, EpisodeData, FeatureSpec, LeRobotVersion, VideoCodec, WrittenEpisode,
    write_dataset,
};
use wamdata_tests::run_python;

const FPS: u32 = 30;
const W: u32 = 64;
const H: u32 = 48;

/// Feature value `j` of frame `i` of episode `e` (distinct per feature through `salt`).
fn value(salt: f64, e: usize, i: usize, j: usize) -> f64 {
    (salt + e as f64 * 0.7 + i as f64 * 0.05 + j as f64 * 0.3).sin()
}

fn feature(key: &str, width: usize, names: Value) -> FeatureSpec {
    FeatureSpec {
        key: key.into(),
        dtype: "float32".into(),
        names,
        width,
    }
}

fn episode(spec: &DatasetSpec, e: usize, n: usize, task: &str) -> EpisodeData<'static> {
    let columns = spec
        .features
        .iter()
        .enumerate()
        .map(|(fi, f)| {
            let values = (0..n)
                .flat_map(|i| (0..f.width).map(move |j| value(fi as f64, e, i, j)))
                .collect();
            (f.key.clone(), values)
        })
        .collect();
    EpisodeData {
        task: task.into(),
        // Slight jitter, as recorded data has.
        timestamps: (0..n)
            .map(|i| i as f64 / FPS as f64 + if i % 3 == 1 { 0.001 } else { 0.0 })
            .collect(),
        columns,
        render: Box::new(move |cam, f, rgb| {
            for (p, px) in rgb.chunks_exact_mut(3).enumerate() {
                let (x, y) = (p % W as usize, p / W as usize);
                px[0] = ((x * 4 + f * 9) % 256) as u8;
                px[1] = ((y * 5 + e * 40) % 256) as u8;
                px[2] = (cam * 120 + 30) as u8;
            }
        }),
        video_frames: None,
    }
}

fn camera(key: &str) -> CameraSpec {
    CameraSpec {
        key: key.into(),
        width: W,
        height: H,
        codec: VideoCodec::H264,
    }
}

fn tempdir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    // DatasetRoot canonicalises; compare paths under the same spelling.
    let root = std::fs::canonicalize(dir.path()).unwrap();
    (dir, root)
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn rel(root: &Path, p: &Path) -> String {
    p.strip_prefix(root).unwrap().to_str().unwrap().to_string()
}

/// `ffprobe -count_frames` of the first video stream: (codec, width, height, pix_fmt, frames).
fn ffprobe(path: &Path) -> (String, u64, u64, String, u64) {
    let s = &wamdata_tests::ffprobe_stream(path);
    (
        s["codec_name"].as_str().unwrap().to_string(),
        s["width"].as_u64().unwrap(),
        s["height"].as_u64().unwrap(),
        s["pix_fmt"].as_str().unwrap().to_string(),
        s["nb_read_frames"].as_str().unwrap().parse().unwrap(),
    )
}

fn check_python_summary(root: &Path, written: &[WrittenEpisode], lengths: &[usize]) -> Value {
    let out = run_python("check_sample_lerobot.py", &[root.to_str().unwrap()]);
    let summary: Value = serde_json::from_str(out.trim()).unwrap();
    let eps = summary["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), written.len());
    for (e, (w, s)) in written.iter().zip(eps).enumerate() {
        assert_eq!(s["episode_index"], json!(e));
        assert_eq!(s["length"], json!(lengths[e]));
        assert_eq!(s["rows"], json!([w.row_range.0, w.row_range.1]));
    }
    summary
}

#[test]
fn v21_round_trip() {
    assert!(
        VideoCodec::H264.available(),
        "the system ffmpeg has no libx264"
    );
    let (_dir, root) = tempdir();
    let spec = DatasetSpec {
        version: LeRobotVersion::V21,
        robot_type: Some("Unitree_G1_Inspire".into()),
        fps: FPS,
        chunks_size: 1, // odd: each episode in its own chunk directory
        features: vec![
            feature(
                "observation.state",
                6,
                json!({"motors": ["j0", "j1", "j2", "j3", "j4", "j5"]}),
            ),
            // shape 4, 3 names: a quirk real files have.
            feature("action", 4, json!([["a0", "a1", "a2"]])),
        ],
        cameras: vec![camera("observation.images.cam_high")],
        episodes_per_file: 1,
        timestamp_f64: false,
        extra_info: serde_json::Map::from_iter([("license".to_string(), json!("apache-2.0"))]),
    };
    let tasks = ["pick up the cup", "open the drawer — slowly"];
    let n = 12;
    let written = write_dataset(
        &root,
        &spec,
        (0..2).map(|e| episode(&spec, e, n, tasks[e])).collect(),
    )
    .unwrap();

    // (a) the project's readers.
    let info = LeRobotInfo::parse(&read(&root.join("meta/info.json")), "meta/info.json").unwrap();
    assert_eq!(info.codebase_version, CodebaseVersion::V21);
    assert_eq!(info.robot_type.as_deref(), Some("Unitree_G1_Inspire"));
    assert_eq!(
        (
            info.fps,
            info.total_episodes,
            info.total_frames,
            info.chunks_size
        ),
        (30.0, 2, 24, 1)
    );
    let state = &info.features["observation.state"];
    assert_eq!(
        (&state.dtype, &state.shape, state.names.len()),
        (&Dtype::Float32, &vec![6], 6)
    );
    let action = &info.features["action"];
    assert_eq!((action.width(), action.names_match_shape()), (4, false));
    assert_eq!(info.features["timestamp"].dtype, Dtype::Float32);
    for k in ["frame_index", "episode_index", "index", "task_index"] {
        assert_eq!(info.features[k].dtype, Dtype::Int64, "{k}");
    }
    assert_eq!(info.video_keys(), vec!["observation.images.cam_high"]);
    let cam = &info.features["observation.images.cam_high"];
    assert_eq!(cam.shape, vec![48, 64, 3]);
    let v = cam.video.clone().unwrap();
    assert_eq!(
        (
            v.width,
            v.height,
            v.codec.as_deref(),
            v.pix_fmt.as_deref(),
            v.fps
        ),
        (
            Some(64),
            Some(48),
            Some("h264"),
            Some("yuv420p"),
            Some(30.0)
        )
    );
    let eps =
        read_episodes_jsonl(&read(&root.join("meta/episodes.jsonl")), "episodes.jsonl").unwrap();
    assert_eq!(eps.len(), 2);
    assert_eq!((eps[1].episode_index, eps[1].length), (1, 12));
    assert_eq!(eps[1].tasks, vec![tasks[1].to_string()]);
    let task_table =
        read_tasks_jsonl(&read(&root.join("meta/tasks.jsonl")), "tasks.jsonl").unwrap();
    assert_eq!(task_table.len(), 2);
    assert_eq!(task_table[&1], tasks[1]);

    let droot = DatasetRoot::new(root.to_str().unwrap());
    for (e, w) in written.iter().enumerate() {
        let data = info.data_path(&droot, e as u64).unwrap();
        assert_eq!(Path::new(&data), w.data_file, "data_path template");
        assert!(data.ends_with(&format!("data/chunk-{e:03}/episode_{e:06}.parquet")));
        let video = info
            .video_path(&droot, e as u64, "observation.images.cam_high")
            .unwrap();
        assert_eq!(Path::new(&video), w.videos[0].1, "video_path template");
        assert_eq!(w.row_range, (e as u64 * 12, e as u64 * 12 + 12));

        let frames = read_episode_frames(
            Bytes::from(read(&w.data_file)),
            &data,
            &info,
            &["observation.state", "action"],
        )
        .unwrap_or_else(|err| panic!("{err}"));
        assert_eq!(frames.len(), n);
        assert_eq!(frames.frame_index, (0..n as i64).collect::<Vec<_>>());
        assert_eq!(frames.task_index, vec![e as i64; n]);
        assert_eq!(frames.timestamps[4], (4.0f64 / 30.0 + 0.001) as f32 as f64);
        for (fi, key) in ["observation.state", "action"].into_iter().enumerate() {
            let field = &frames.fields[key];
            for i in 0..n {
                let want: Vec<f64> = (0..field.width)
                    .map(|j| value(fi as f64, e, i, j) as f32 as f64)
                    .collect();
                assert_eq!(field.frame(i), &want[..], "episode {e} {key} frame {i}");
            }
        }

        // (c) the video.
        let (codec, width, height, pix_fmt, count) = ffprobe(&w.videos[0].1);
        assert_eq!(
            (codec.as_str(), width, height, pix_fmt.as_str(), count),
            ("h264", 64, 48, "yuv420p", 12)
        );
        assert_eq!((w.videos[0].2, w.videos[0].3), (0.0, 12.0 / 30.0));
    }

    // (b) pyarrow.
    let summary = check_python_summary(&root, &written, &[12, 12]);
    assert_eq!(summary["version"], "v2.1");
    assert_eq!(summary["tasks"], json!(tasks));
    for (w, s) in written.iter().zip(summary["episodes"].as_array().unwrap()) {
        assert_eq!(s["data"], json!(rel(&root, &w.data_file)));
        assert_eq!(
            s["videos"]["observation.images.cam_high"],
            json!(rel(&root, &w.videos[0].1))
        );
        assert_eq!(
            summary["files"][rel(&root, &w.data_file)]["rows"],
            json!(12)
        );
    }
}

#[test]
fn v30_round_trip() {
    assert!(
        VideoCodec::H264.available(),
        "the system ffmpeg has no libx264"
    );
    let (_dir, root) = tempdir();
    let cams = ["images.rgb.head", "images.rgb.hand_left"];
    let spec = DatasetSpec {
        version: LeRobotVersion::V30,
        robot_type: None,
        fps: FPS,
        chunks_size: 1000,
        features: vec![
            feature(
                "states.left_joint.position",
                6,
                json!(["j0", "j1", "j2", "j3", "j4", "j5"]),
            ),
            // shape [1]: a scalar column, as HF datasets stores it.
            feature("states.left_gripper.position", 1, Value::Null),
        ],
        cameras: cams.iter().map(|k| camera(k)).collect(),
        episodes_per_file: 2,
        timestamp_f64: true,
        extra_info: serde_json::Map::new(),
    };
    let lengths = [12usize, 9, 15];
    let tasks = ["stack the bowls", "stack the bowls", "wipe the table"];
    let written = write_dataset(
        &root,
        &spec,
        (0..3)
            .map(|e| episode(&spec, e, lengths[e], tasks[e]))
            .collect(),
    )
    .unwrap();
    let file0 = root.join("data/chunk-000/file-000.parquet");
    let file1 = root.join("data/chunk-000/file-001.parquet");
    assert_eq!(
        written.iter().map(|w| &w.data_file).collect::<Vec<_>>(),
        vec![&file0, &file0, &file1]
    );
    assert_eq!(
        written.iter().map(|w| w.row_range).collect::<Vec<_>>(),
        vec![(0, 12), (12, 21), (21, 36)]
    );

    // (a) the project's readers.
    let info = LeRobotInfo::parse(&read(&root.join("meta/info.json")), "meta/info.json").unwrap();
    assert_eq!(info.codebase_version, CodebaseVersion::V30);
    assert_eq!(info.robot_type, None);
    assert_eq!((info.total_episodes, info.total_frames), (3, 36));
    assert_eq!(info.features["timestamp"].dtype, Dtype::Float64);
    assert_eq!(info.features["states.left_gripper.position"].shape, vec![1]);
    assert_eq!(info.video_keys(), {
        let mut k = cams.to_vec();
        k.sort();
        k
    });
    let tpath = root.join("meta/tasks.parquet");
    let task_table = read_tasks_parquet(Bytes::from(read(&tpath)), "meta/tasks.parquet").unwrap();
    assert_eq!(task_table.len(), 2, "tasks are deduplicated");
    assert_eq!(
        (task_table[&0].as_str(), task_table[&1].as_str()),
        (tasks[0], tasks[2])
    );
    let fmt = |template: &str, chunk: u64, file: u64, key: Option<&str>| {
        let mut vars = vec![
            ("chunk_index", TemplateValue::Int(chunk)),
            ("file_index", TemplateValue::Int(file)),
        ];
        if let Some(k) = key {
            vars.push(("video_key", TemplateValue::Str(k)));
        }
        root.join(format_template(template, &vars).unwrap())
    };
    assert_eq!(fmt(&info.data_path, 0, 1, None), file1);
    let video_path = info.video_path.clone().unwrap();
    for w in &written {
        for (c, (key, path, _, _)) in w.videos.iter().enumerate() {
            assert_eq!(key, cams[c]);
            let file = if w.episode_index < 2 { 0 } else { 1 };
            assert_eq!(*path, fmt(&video_path, 0, file, Some(key)));
        }
    }
    // file-001 holds one episode: the v2.x frame reader reads it whole.
    let frames = read_episode_frames(
        Bytes::from(read(&file1)),
        "file-001.parquet",
        &info,
        &["states.left_joint.position", "states.left_gripper.position"],
    )
    .unwrap_or_else(|err| panic!("{err}"));
    assert_eq!(frames.len(), 15);
    assert_eq!(frames.task_index, vec![1; 15]);
    assert_eq!(
        frames.timestamps[1],
        1.0 / 30.0 + 0.001,
        "float64 timestamps"
    );
    let grip = &frames.fields["states.left_gripper.position"];
    assert_eq!(grip.width, 1);
    assert_eq!(grip.frame(3), &[value(1.0, 2, 3, 0) as f32 as f64]);
    assert_eq!(
        frames.fields["states.left_joint.position"].frame(14)[5],
        value(0.0, 2, 14, 5) as f32 as f64
    );
    // file-000 holds two episodes: timestamps restart at the second one's first row.
    let err =
        read_episode_frames(Bytes::from(read(&file0)), "file-000.parquet", &info, &[]).unwrap_err();
    assert_eq!(err.reason, Reason::NonMonotonicTimestamps);
    assert!(err.message.contains("at frame 12"), "{err}");

    // (c) the videos: each file holds its episodes' frames, and the per-episode bounds chain.
    for (c, _) in cams.iter().enumerate() {
        let (codec, width, height, pix_fmt, count) = ffprobe(&written[0].videos[c].1);
        assert_eq!(
            (codec.as_str(), width, height, pix_fmt.as_str(), count),
            ("h264", 64, 48, "yuv420p", 21)
        );
        assert_eq!(ffprobe(&written[2].videos[c].1).4, 15);
        let b: Vec<(f64, f64)> = written
            .iter()
            .map(|w| (w.videos[c].2, w.videos[c].3))
            .collect();
        assert_eq!(b[0].0, 0.0);
        assert_eq!(b[1].0, b[0].1, "episode 1 starts where episode 0 ends");
        assert_eq!(b[2].0, 0.0, "episode 2 starts a new file");
        for (e, (from, to)) in b.iter().enumerate() {
            assert!(
                (to - from - lengths[e] as f64 / 30.0).abs() < 1e-12,
                "episode {e}"
            );
        }
        assert!((b[1].1 - 21.0 / 30.0).abs() < 1e-12);
    }

    // (b) pyarrow.
    let summary = check_python_summary(&root, &written, &lengths);
    assert_eq!(summary["version"], "v3.0");
    assert_eq!(summary["tasks"], json!([tasks[0], tasks[2]]));
    assert_eq!(
        summary["files"]["data/chunk-000/file-000.parquet"],
        json!({"rows": 21, "row_groups": 2})
    );
    assert_eq!(
        summary["files"]["data/chunk-000/file-001.parquet"],
        json!({"rows": 15, "row_groups": 1})
    );
    for (w, s) in written.iter().zip(summary["episodes"].as_array().unwrap()) {
        let file = if w.episode_index < 2 { 0 } else { 1 };
        assert_eq!(s["data"], json!([0, file]));
        assert_eq!(s["tasks"], json!([tasks[w.episode_index as usize]]));
        for (key, _, from, to) in &w.videos {
            assert_eq!(s["videos"][key], json!([0, file, from, to]), "{key}");
        }
    }
}
