//! A `[[kinematics]]` entry wired through ingest: an SO-101 LeRobot v2.1 dataset (written by
//! `wamdata_sample`, joints in degrees as LeRobot records them, `names` like `shoulder_pan.pos`)
//! gets its right-arm position and 6D rotation slots from forward kinematics of the real
//! SO-101 URDF, for state and action, with the joints kept as native columns; a URDF path
//! relative to the config file; config errors before any episode is read; out-of-limit
//! joints (degrees declared as radians) and swapped names as episode rejects.

use std::path::{Path, PathBuf};

use wamdata_ingest::kinematics::Chain;
use wamdata_ingest::source::Source;
use wamdata_manifests::Reason;
use wamdata_sample::lerobot::{
    CameraSpec, DatasetSpec, EpisodeData, FeatureSpec, LeRobotVersion, VideoCodec, write_dataset,
};

const URDF: &str = "so101_new_calib.urdf";
const NAMES: [&str; 6] = [
    "shoulder_pan.pos",
    "shoulder_lift.pos",
    "elbow_flex.pos",
    "wrist_flex.pos",
    "wrist_roll.pos",
    "gripper.pos",
];
const FRAMES: usize = 20;

fn fixture_urdf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party/urdf")
        .join(URDF)
}

/// Joint values of frame `i` in degrees (within the SO-101 limits), gripper in 0..100.
fn joints_deg(i: usize, stream: usize) -> [f64; 6] {
    let t = i as f64 / FRAMES as f64 + stream as f64 * 0.1;
    [
        40.0 * t - 10.0,
        -30.0 + 50.0 * t,
        60.0 - 40.0 * t,
        20.0 * t,
        -90.0 + 120.0 * t,
        50.0 * t,
    ]
}

/// A dataset directory `so101` under `dir`, with the URDF copied to `dir/urdf/`.
fn write(dir: &Path) {
    let spec = DatasetSpec {
        version: LeRobotVersion::V21,
        robot_type: Some("so101_follower".into()),
        fps: 30,
        chunks_size: 1000,
        features: ["observation.state", "action"]
            .iter()
            .map(|k| FeatureSpec {
                key: k.to_string(),
                dtype: "float32".into(),
                names: serde_json::json!(NAMES),
                width: 6,
            })
            .collect(),
        cameras: vec![CameraSpec {
            key: "observation.images.front".into(),
            width: 32,
            height: 24,
            codec: VideoCodec::H264,
        }],
        episodes_per_file: 1,
        timestamp_f64: false,
        extra_info: serde_json::Map::new(),
    };
    let column = |stream: usize| -> Vec<f64> {
        (0..FRAMES)
            .flat_map(|i| joints_deg(i, stream))
            .map(|v| f64::from(v as f32))
            .collect()
    };
    let ep = EpisodeData {
        task: "pick".into(),
        timestamps: (0..FRAMES).map(|i| i as f64 / 30.0).collect(),
        columns: vec![
            ("observation.state".into(), column(0)),
            ("action".into(), column(1)),
        ],
        render: Box::new(|_, f, rgb: &mut [u8]| rgb.fill((f * 10) as u8)),
        video_frames: None,
    };
    write_dataset(&dir.join("data/so101"), &spec, vec![ep]).unwrap();
    std::fs::create_dir_all(dir.join("urdf")).unwrap();
    std::fs::copy(fixture_urdf(), dir.join("urdf").join(URDF)).unwrap();
}

/// The `sources.toml` text; `edit` rewrites the kinematics part.
fn sources(edit: impl Fn(String) -> String) -> String {
    let kin = |stream: &str, field: &str| {
        format!(
            r#"
[[source.index_map.kinematics]]
stream = "{stream}"
field = "{field}"
components = [0, 1, 2, 3, 4]
joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
names = ["shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos", "wrist_roll.pos"]
urdf = "urdf/{URDF}"
base_link = "base_link"
tip_link = "gripper_frame_link"
units = "deg"
to = "right"
"#
        )
    };
    let kinematics = edit(kin("state", "observation.state") + &kin("action", "action"));
    format!(
        r#"
[[source]]
name = "so101"
kind = "lerobot"
type = "real"
root = "data"
target_fps = 30
frame = "so101_base_link"
sub_dataset = "dataset"
cameras = {{ head = "observation.images.front" }}

[source.index_map]
id = "so101.fk.v1"
frame = "so101_base_link"

[[source.index_map.state]]
field = "observation.state"
components = [5]
to = "right.gripper"
convert = {{ kind = "gripper", min = 0.0, max = 100.0 }}

[[source.index_map.action]]
field = "action"
components = [5]
to = "right.gripper"
convert = {{ kind = "gripper", min = 0.0, max = 100.0 }}
{kinematics}
[[source.dataset]]
path = "so101"
"#
    )
}

fn build(dir: &Path, text: &str) -> Result<Box<dyn Source>, String> {
    let file = wamdata_ingest::config::SourcesFile::parse(text, "sources.toml")
        .map_err(|e| e.to_string())?;
    file.sources[0].build(dir).map_err(|e| e.to_string())
}

fn read_one(
    src: &dyn Source,
) -> Result<wamdata_ingest::source::IngestedEpisode, wamdata_ingest::source::EpisodeReject> {
    let h = src.episodes().unwrap().next().expect("one episode");
    src.read(&h)
}

#[test]
fn so101_joints_fill_the_right_arm_pose_through_the_urdf() {
    assert!(
        VideoCodec::H264.available(),
        "no H.264 encoder (scripts/setup.sh installs FFmpeg with it)"
    );
    let dir = tempfile::tempdir().unwrap();
    write(dir.path());
    let src = build(dir.path(), &sources(|k| k)).unwrap_or_else(|e| panic!("{e}"));
    let ep = read_one(&*src).unwrap_or_else(|e| panic!("{e}"));
    let chain = Chain::from_urdf_file(&fixture_urdf(), "base_link", "gripper_frame_link").unwrap();
    let s = &ep.signals;
    assert_eq!(s.state.len(), FRAMES);
    for (i, &ni) in s.native_index.iter().enumerate() {
        for (stream, (u, mask)) in [
            (&s.state[i], s.state_mask[i]),
            (&s.action[i], s.action_mask[i]),
        ]
        .into_iter()
        .enumerate()
        {
            let deg = joints_deg(ni as usize, stream);
            let q: Vec<f64> = deg[..5]
                .iter()
                .map(|&v| f64::from(v as f32).to_radians())
                .collect();
            let want = chain.pose(&q).unwrap().to_slots();
            for (k, w) in want.iter().enumerate() {
                let got = f64::from(u[34 + k]);
                assert!(
                    (got - w).abs() < 1e-6,
                    "frame {i} stream {stream} slot {}: {got} vs {w}",
                    34 + k
                );
            }
            let grip = f64::from(deg[5] as f32) / 100.0;
            assert!((f64::from(u[43]) - grip).abs() < 1e-6);
            assert_eq!(
                mask.indices().collect::<Vec<_>>(),
                (34..44).collect::<Vec<_>>(),
                "position, rotation and gripper of the right arm"
            );
        }
    }
    // The joints stay native columns.
    let native: Vec<&str> = s.native.iter().map(|c| c.name.as_str()).collect();
    assert!(
        native.contains(&"observation.state") && native.contains(&"action"),
        "{native:?}"
    );
    // The map recorded with the manifest names the URDF by an absolute path.
    let recorded = &ep.index_map.kinematics;
    assert_eq!(recorded.len(), 2);
    assert!(
        Path::new(&recorded[0].urdf).is_absolute(),
        "{}",
        recorded[0].urdf
    );
    assert!(Path::new(&recorded[0].urdf).is_file());
}

#[test]
fn config_errors_name_the_urdf_and_the_joint_or_link_before_any_episode_is_read() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    std::fs::create_dir_all(dir.path().join("urdf")).unwrap();
    std::fs::copy(fixture_urdf(), dir.path().join("urdf").join(URDF)).unwrap();
    std::fs::write(dir.path().join("urdf/broken.urdf"), "<robot name='x'><link").unwrap();
    let cases: [(&str, &str, &[&str]); 5] = [
        (
            "\"elbow_flex\"",
            "\"elbow\"",
            &["has no joint 'elbow'", URDF],
        ),
        (
            "tip_link = \"gripper_frame_link\"",
            "tip_link = \"moving_jaw_so101_v1_link\"",
            &["joints", "do not match", URDF],
        ),
        (
            "base_link = \"base_link\"",
            "base_link = \"wrist_link\"",
            &[
                "'shoulder_pan' is not a movable joint of the chain wrist_link",
                URDF,
            ],
        ),
        (
            "urdf = \"urdf/so101_new_calib.urdf\"",
            "urdf = \"urdf/broken.urdf\"",
            &["broken.urdf", "does not parse as URDF"],
        ),
        (
            "units = \"deg\"",
            "units = \"degrees\"",
            &["degrees", "rad", "deg"],
        ),
    ];
    for (from, to, want) in cases {
        let text = sources(|k| k.replace(from, to));
        let e = match build(dir.path(), &text) {
            Ok(_) => panic!("{from} → {to}: built"),
            Err(e) => e,
        };
        for w in want {
            assert!(e.contains(w), "{from} → {to}: '{w}' not in: {e}");
        }
    }
    // A tip that is not below the base.
    let text = sources(|k| {
        k.replace(
            "base_link = \"base_link\"",
            "base_link = \"gripper_frame_link\"",
        )
        .replace(
            "tip_link = \"gripper_frame_link\"",
            "tip_link = \"base_link\"",
        )
    });
    let e = build(dir.path(), &text).err().expect("refused");
    assert!(
        e.contains("is not below base link 'gripper_frame_link'") && e.contains(URDF),
        "{e}"
    );
}

#[test]
fn degrees_declared_as_radians_and_swapped_names_are_rejects() {
    assert!(
        VideoCodec::H264.available(),
        "no H.264 encoder (scripts/setup.sh installs FFmpeg with it)"
    );
    let dir = tempfile::tempdir().unwrap();
    write(dir.path());
    let src = build(
        dir.path(),
        &sources(|k| k.replace("units = \"deg\"", "units = \"rad\"")),
    )
    .unwrap();
    let e = read_one(&*src).unwrap_err();
    assert_eq!(e.reason, Reason::SchemaMismatch, "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("outside its URDF limits") && msg.contains("'units'"),
        "{msg}"
    );
    let src = build(
        dir.path(),
        &sources(|k| {
            k.replacen(
                "\"shoulder_pan.pos\", \"shoulder_lift.pos\"",
                "\"shoulder_lift.pos\", \"shoulder_pan.pos\"",
                1,
            )
        }),
    )
    .unwrap();
    let e = read_one(&*src).unwrap_err();
    assert_eq!(e.reason, Reason::SchemaMismatch, "{e}");
    assert!(e.to_string().contains("shoulder_lift.pos"), "{e}");
}
