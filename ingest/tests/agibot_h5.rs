//! AgiBot proprio_stats.h5 written with hdf5-metno in the test: short action rows scattered by
//! `index` into a copy of the state, split effectors joined, empty datasets skipped, and broken
//! files rejected with one reason each.

use std::path::Path;

use wamdata_ingest::config::SourcesFile;
use wamdata_ingest::source::Source;
use wamdata_manifests::Reason;

const N: usize = 20;

fn write(path: &Path, edit: impl Fn(&hdf5::File)) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let f = hdf5::File::create(path).unwrap();
    let ts: Vec<i64> = (0..N as i64)
        .map(|i| 1_000_000_000 + i * 33_333_333 + (i % 3) * 1_000_000)
        .collect();
    let put = |name: &str, shape: &[usize], v: Vec<f64>| {
        f.new_dataset_builder()
            .with_data(&ndarray::ArrayD::from_shape_vec(shape.to_vec(), v).unwrap())
            .create(name)
            .unwrap();
    };
    f.new_dataset_builder()
        .with_data(&ndarray::Array1::from(ts))
        .create("timestamp")
        .unwrap();
    put(
        "state/end/position",
        &[N, 2, 3],
        (0..N * 6).map(|i| i as f64 * 0.01).collect(),
    );
    // xyzw: a quarter turn about z on the left, identity on the right
    let q = [
        0.0,
        0.0,
        std::f64::consts::FRAC_1_SQRT_2,
        std::f64::consts::FRAC_1_SQRT_2,
        0.0,
        0.0,
        0.0,
        1.0,
    ];
    put(
        "state/end/orientation",
        &[N, 2, 4],
        (0..N).flat_map(|_| q).collect(),
    );
    put("state/left_effector/position", &[N, 1], vec![60.0; N]);
    put("state/right_effector/position", &[N, 1], vec![120.0; N]);
    put("state/joint/effort", &[0], vec![]);
    // actions on every frame but 3, 10
    let idx: Vec<i64> = (0..N as i64).filter(|i| *i != 3 && *i != 10).collect();
    let m = idx.len();
    put("action/end/position", &[m, 2, 3], vec![9.0; m * 6]);
    put(
        "action/end/orientation",
        &[m, 2, 4],
        (0..m).flat_map(|_| q).collect(),
    );
    put("action/effector/position", &[m, 2], vec![0.25; m * 2]);
    for g in ["end", "effector"] {
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(idx.clone()))
            .create(format!("action/{g}/index").as_str())
            .unwrap();
    }
    edit(&f);
}

fn source(root: &Path) -> Box<dyn Source> {
    let toml = format!(
        r#"
[[source]]
name = "agibot"
kind = "agibot"
type = "real"
root = "{}"
target_fps = 15
frame = "agibot_base"
sub_dataset = "task"
cameras = {{ head = "head" }}

[source.index_map]
id = "t"
frame = "agibot_base"

[[source.index_map.action]]
field = "action/end/orientation"
components = [0, 1, 2, 3]
to = "left.rotation"
convert = {{ kind = "quaternion", order = "xyzw" }}

[[source.index_map.action]]
field = "action/effector/position"
components = [0]
to = "left.gripper"
convert = {{ kind = "gripper" }}

[[source.index_map.state]]
field = "state/effector/position"
components = [1]
to = "right.gripper"
convert = {{ kind = "gripper", min = 0.0, max = 120.0 }}
"#,
        root.display()
    );
    SourcesFile::parse(&toml, "s.toml").unwrap().sources[0]
        .build(Path::new("/"))
        .unwrap_or_else(|e| panic!("{e}"))
}

fn layout(root: &Path, episodes: &[&str]) {
    let entries: Vec<String> = episodes
        .iter()
        .map(|e| {
            format!(r#"{{"episode_id": {e}, "task_name": "Pick", "init_scene_text": "A cup."}}"#)
        })
        .collect();
    std::fs::create_dir_all(root.join("task_info")).unwrap();
    std::fs::write(
        root.join("task_info/task_7.json"),
        format!("[{}]", entries.join(",")),
    )
    .unwrap();
}

#[test]
fn proprio_is_scattered_joined_and_broken_files_are_rejects() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let h5 = |e: &str| root.join(format!("proprio_stats/7/{e}/proprio_stats.h5"));
    layout(root, &["1", "2", "3", "4"]);
    write(&h5("1"), |_| {});
    write(&h5("2"), |f| f.unlink("action/end/orientation").unwrap());
    write(&h5("3"), |f| {
        f.unlink("timestamp").unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(
                (0..N as i64).rev().collect::<Vec<_>>(),
            ))
            .create("timestamp")
            .unwrap();
    });
    // 4 has no proprio file at all; 1 gets its head camera
    let video = root.join("observations/7/1/videos/head_color.mp4");
    std::fs::create_dir_all(video.parent().unwrap()).unwrap();
    let cfg =
        wamdata_media::video::EncodeConfig::new(wamdata_media::video::VideoCodec::H264, 64, 48, 30);
    let mut w = wamdata_media::video::VideoWriter::create(&video, &cfg).unwrap();
    for i in 0..N {
        w.push_rgb(&vec![(i * 10) as u8; 64 * 48 * 3]).unwrap();
    }
    w.finish().unwrap();
    let src = source(root);
    let handles: Vec<_> = src.episodes().unwrap().collect();
    assert_eq!(
        handles
            .iter()
            .map(|h| h.native_id.as_str())
            .collect::<Vec<_>>(),
        ["7/1", "7/2", "7/3", "7/4"]
    );
    assert!(handles.iter().all(|h| h.sub_dataset == "task_7"));
    let read: Vec<_> = handles.iter().map(|h| src.read(h)).collect();
    let ep = read[0].as_ref().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ep.record.language, "Pick. A cup.");
    assert_eq!(ep.record.native_fps, 30.0);
    assert_eq!(ep.record.num_frames, N as u64);
    assert_eq!(ep.record.cameras[0].num_frames, N as u64);
    let t = &ep.signals;
    // 20 frames at ~30 Hz → 10 at 15 fps, on the timestamps
    assert_eq!(t.len(), 10);
    // left quaternion (0,0,s,s) xyzw = +90° about z: columns (0,1,0) and (-1,0,0)
    let want = [0.0, 1.0, 0.0, -1.0, 0.0, 0.0];
    for (g, w) in t.action[1][3..9].iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-6, "{:?}", &t.action[1][3..9]);
    }
    // the action gripper, and the split state effectors joined then scaled from 0..120
    assert_eq!(t.action[0][9], 0.25);
    assert_eq!(t.state[0][43], 1.0);
    // native frame 10 has no action row: the copy of the state effector (/120) fills it
    let eff = ep
        .signals
        .native
        .iter()
        .find(|c| c.name == "action/effector/position")
        .unwrap();
    let k = t
        .timestamps_s
        .iter()
        .position(|&x| (x - 10.0 * 0.033_333_333).abs() < 0.02)
        .unwrap();
    assert_eq!(eff.values[k * 2], 0.5, "left state 60/120");
    assert_eq!(eff.values[k * 2 + 1], 1.0, "right state 120/120");
    assert!(
        !ep.record
            .native_fields
            .contains(&"state/joint/effort".to_string())
    );
    assert!(
        ep.record
            .native_fields
            .contains(&"state/effector/position".to_string())
    );
    let e = read[1].as_ref().unwrap_err();
    assert_eq!(e.reason, Reason::MissingField);
    assert_eq!(e.field, "action/end/orientation");
    let e = read[2].as_ref().unwrap_err();
    assert_eq!(e.reason, Reason::NonMonotonicTimestamps, "{e}");
    let e = read[3].as_ref().unwrap_err();
    assert_eq!(e.reason, Reason::MissingFile);
    assert!(e.file.ends_with("7/4/proprio_stats.h5"), "{e}");
}
