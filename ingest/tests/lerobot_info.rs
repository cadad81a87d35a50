//! `meta/info.json` of the real datasets in tests/fixtures/third_party (SOURCES.md there), the quirks FORMATS.md §1 lists,
//! and the path templates.

use std::path::PathBuf;

use wamdata_ingest::lerobot::info::{
    CodebaseVersion, Dtype, LeRobotInfo, TemplateValue, format_template,
};
use wamdata_manifests::Reason;
use wamdata_manifests::safe_path::DatasetRoot;

fn fixture(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party")
        .join(rel);
    assert!(
        p.exists(),
        "{} is missing: the third-party fixtures are part of the repository (tests/fixtures/third_party)",
        p.display()
    );
    p
}

fn parse(rel: &str) -> LeRobotInfo {
    let p = fixture(rel);
    LeRobotInfo::parse(&std::fs::read(&p).unwrap(), &p.display().to_string())
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn unitree_g1_v21_with_nested_names_and_av1() {
    let info = parse("lerobot_v21_g1/meta/info.json");
    assert_eq!(info.codebase_version, CodebaseVersion::V21);
    assert_eq!(info.robot_type.as_deref(), Some("Unitree_G1_Inspire"));
    assert_eq!(
        (
            info.fps,
            info.total_episodes,
            info.total_frames,
            info.chunks_size
        ),
        (30.0, 100, 35965, 1000)
    );
    let state = &info.features["observation.state"];
    assert_eq!(state.dtype, Dtype::Float32);
    assert_eq!(state.width(), 26);
    assert_eq!(state.names.len(), 26, "nested [[...]] names are flattened");
    assert_eq!(state.names[0], "kLeftShoulderPitch");
    assert!(state.names_match_shape());
    assert_eq!(info.video_keys(), vec!["observation.images.cam_high"]);
    let v = info.features["observation.images.cam_high"]
        .video
        .clone()
        .unwrap();
    assert_eq!(
        (v.width, v.height, v.codec.as_deref(), v.fps),
        (Some(640), Some(480), Some("av1"), Some(30.0))
    );

    let root_dir = fixture("lerobot_v21_g1");
    let root = DatasetRoot::new(root_dir.to_str().unwrap());
    let data = info.data_path(&root, 4).unwrap();
    assert!(
        data.ends_with("lerobot_v21_g1/data/chunk-000/episode_000004.parquet"),
        "{data}"
    );
    assert!(std::path::Path::new(&data).exists());
    let video = info
        .video_path(&root, 4, "observation.images.cam_high")
        .unwrap();
    assert!(
        video.ends_with("videos/chunk-000/observation.images.cam_high/episode_000004.mp4"),
        "{video}"
    );
    assert!(std::path::Path::new(&video).exists());
    // Episodes the metadata lists but the partial fixture lacks resolve to paths that do not exist.
    assert!(!std::path::Path::new(&info.data_path(&root, 50).unwrap()).exists());
}

#[test]
fn robocoin_g1edu_quirks() {
    let info = parse("robocoin/g1edu_u3_place_plastic_bowl/meta/info.json");
    assert_eq!(info.robot_type, None, "robot_type: null");
    assert_eq!(info.chunks_size, 39);
    let state = &info.features["observation.state"];
    assert_eq!((state.width(), state.names.len()), (30, 28));
    assert!(
        !state.names_match_shape(),
        "shape 30 with 28 names is kept and reported"
    );
    assert_eq!(info.features["timestamp"].dtype, Dtype::Float64);
    let pose = &info.features["eef_sim_pose_action"];
    assert_eq!(pose.width(), 12);
    assert_eq!(pose.names[3], "left_eef_ori_x");
    let root = DatasetRoot::new(
        fixture("robocoin/g1edu_u3_place_plastic_bowl")
            .to_str()
            .unwrap(),
    );
    // chunks of 39 episodes: episode 40 lives in chunk 1.
    assert!(
        info.data_path(&root, 40)
            .unwrap()
            .ends_with("data/chunk-001/episode_000040.parquet")
    );
    assert_eq!(info.video_keys(), vec!["observation.images.ego_view"]);
}

#[test]
fn early_realman_schema_with_name_key() {
    let info = parse("robocoin/early_realman_example/meta/info.json");
    assert_eq!(info.fps, 25.0);
    let states = &info.features["states"];
    assert_eq!(states.names.len(), 30, "the older 'name' key is read");
    assert_eq!(states.names[0], "right_arm_joint_1");
    assert_eq!(info.video_keys().len(), 3);
    assert_eq!(info.features["next.done"].dtype, Dtype::Bool);
}

#[test]
fn bad_metadata_gets_a_reason() {
    let check = |text: &str, reason: Reason, needle: &str| {
        let e = LeRobotInfo::parse(text.as_bytes(), "meta/info.json").unwrap_err();
        assert_eq!(e.reason, reason, "{e}");
        assert!(
            e.to_string().starts_with("meta/info.json: ") && e.to_string().contains(needle),
            "{e}"
        );
    };
    let ok = r#"{"codebase_version":"v2.1","fps":30,"total_episodes":2,"data_path":"d/{episode_index}.parquet","features":{}}"#;
    assert!(LeRobotInfo::parse(ok.as_bytes(), "x").is_ok());
    check("not json", Reason::InvalidMetadata, "not JSON");
    check(&ok.replace("v2.1", "v9.0"), Reason::UnsupportedType, "9.0");
    check(
        &ok.replace("\"fps\":30", "\"fps\":0"),
        Reason::InvalidMetadata,
        "fps",
    );
    check(
        &ok.replace("\"total_episodes\":2", "\"total_episodes\":1e15"),
        Reason::AbsurdSize,
        "total_episodes",
    );
    check(
        &ok.replace(
            "\"features\":{}",
            "\"features\":{\"a\":{\"dtype\":\"float32\",\"shape\":[4294967296, 4294967296]}}",
        ),
        Reason::AbsurdSize,
        "features.a",
    );
    check(
        &ok.replace(
            "\"features\":{}",
            "\"features\":{\"a\":{\"dtype\":\"float32\"}}",
        ),
        Reason::InvalidMetadata,
        "features.a: 'shape'",
    );
    check(
        &ok.replace(",\"features\":{}", ""),
        Reason::InvalidMetadata,
        "features",
    );
    let huge = vec![b' '; 17 << 20];
    assert_eq!(
        LeRobotInfo::parse(&huge, "x").unwrap_err().reason,
        Reason::AbsurdSize
    );
}

#[test]
fn templates_escaping_the_root_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let root = DatasetRoot::new(dir.path().to_str().unwrap());
    let evil = r#"{"codebase_version":"v2.1","fps":30,"total_episodes":2,"data_path":"../../etc/{episode_index}","features":{}}"#;
    let info = LeRobotInfo::parse(evil.as_bytes(), "x").unwrap();
    assert_eq!(
        info.data_path(&root, 1).unwrap_err().reason,
        Reason::PathEscape
    );
    let abs = evil.replace("../../etc/{episode_index}", "/etc/passwd");
    let info = LeRobotInfo::parse(abs.as_bytes(), "x").unwrap();
    assert_eq!(
        info.data_path(&root, 1).unwrap_err().reason,
        Reason::PathEscape
    );
    let unknown = evil.replace(
        "../../etc/{episode_index}",
        "data/{episode_chunk:03d}/{nope}",
    );
    let info = LeRobotInfo::parse(unknown.as_bytes(), "x").unwrap();
    let e = info.data_path(&root, 1).unwrap_err();
    assert_eq!(e.reason, Reason::InvalidMetadata);
    assert!(e.message.contains("{nope}"), "{e}");
    let no_video = LeRobotInfo::parse(evil.as_bytes(), "x").unwrap();
    assert_eq!(
        no_video.video_path(&root, 0, "cam").unwrap_err().reason,
        Reason::MissingField
    );
}

#[test]
fn template_formatting() {
    let v = [
        ("episode_chunk", TemplateValue::Int(1)),
        ("episode_index", TemplateValue::Int(40)),
        ("video_key", TemplateValue::Str("cam")),
    ];
    assert_eq!(
        format_template(
            "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
            &v
        )
        .unwrap(),
        "videos/chunk-001/cam/episode_000040.mp4"
    );
    assert_eq!(
        format_template("{episode_index}-{{literal}}", &v).unwrap(),
        "40-{literal}"
    );
    assert!(format_template("{episode_index:x}", &v).is_err());
    assert!(format_template("{episode_index", &v).is_err());
    assert!(format_template("a}b", &v).is_err());
    assert!(format_template("{episode_index:099d}", &v).is_err());
}
