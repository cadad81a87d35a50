//! Every manifest table the code writes opens in pyarrow and polars, with the same rows.

use serde_json::Value;
use wamdata_manifests::curated::{
    CuratedRecord, Evidence, FrameRange, Outcome, Removal, write_curated,
};
use wamdata_manifests::episode::{
    CameraRef, CameraRole, EpisodeRecord, SourceType, StreamRef, write_episodes,
};
use wamdata_manifests::rejects::{RejectRecord, write_rejects};
use wamdata_manifests::store::Location;
use wamdata_manifests::{EpisodeId, Reason};
use wamdata_tests::run_python;

fn camera(role: CameraRole, name: &str, stream: StreamRef, codec: &str) -> CameraRef {
    CameraRef {
        role,
        name: name.into(),
        uri: format!("/data/{name}"),
        stream,
        codec: codec.into(),
        width: 320,
        height: 180,
        num_frames: 150,
        start_s: 2.5,
        end_s: 12.5,
    }
}

fn episodes() -> Vec<EpisodeRecord> {
    let ego = EpisodeRecord {
        episode_id: EpisodeId::derive("egocentric", "part1/basic_pick_place/3").unwrap(),
        native_id: "part1/basic_pick_place/3".into(),
        source: "egocentric".into(),
        sub_dataset: "basic_pick_place".into(),
        embodiment: "human".into(),
        source_type: SourceType::Human,
        native_fps: 30.0,
        target_fps: 30.0,
        num_frames: 300,
        num_target_frames: 300,
        duration_s: 10.0,
        language: "pick up the cup — and place it ✓".into(),
        cameras: vec![camera(
            CameraRole::Head,
            "3.mp4",
            StreamRef::Video { stream_index: 0 },
            "h264",
        )],
        signals_uri: "signals/egocentric-3.parquet".into(),
        native_signal_uri: "/data/3.hdf5".into(),
        native_fields: vec!["transforms/leftHand".into(), "confidences/leftHand".into()],
        index_map_id: "egodex.masked.v1".into(),
        frame: "arkit_world".into(),
    };
    let droid = EpisodeRecord {
        episode_id: EpisodeId::derive("droid", "success/2023-07-07/ep_1").unwrap(),
        native_id: "success/2023-07-07/ep_1".into(),
        source: "droid".into(),
        sub_dataset: "droid".into(),
        embodiment: "franka".into(),
        source_type: SourceType::Real,
        native_fps: 15.0,
        target_fps: 10.0,
        num_frames: 150,
        num_target_frames: 100,
        duration_s: 10.0,
        language: String::new(),
        cameras: vec![
            camera(
                CameraRole::Head,
                "exterior_image_1_left",
                StreamRef::ImageSequence {
                    container: "tfrecord".into(),
                    record_index: 2,
                    byte_offset: 4096,
                    byte_len: 777,
                    feature: "steps/observation/exterior_image_1_left".into(),
                },
                "jpeg",
            ),
            camera(
                CameraRole::RightWrist,
                "wrist_image_left",
                StreamRef::ImageSequence {
                    container: "tfrecord".into(),
                    record_index: 2,
                    byte_offset: 4096,
                    byte_len: 777,
                    feature: "steps/observation/wrist_image_left".into(),
                },
                "jpeg",
            ),
        ],
        signals_uri: "signals/droid-1.parquet".into(),
        native_signal_uri: "/data/droid-train.tfrecord-00000-of-02048".into(),
        native_fields: vec![],
        index_map_id: "droid.rlds.v1".into(),
        frame: "droid_robot_base".into(),
    };
    vec![ego, droid]
}

fn curated(eps: &[EpisodeRecord]) -> Vec<CuratedRecord> {
    let row = |e: &EpisodeRecord| CuratedRecord {
        episode_id: e.episode_id.clone(),
        source: e.source.clone(),
        sub_dataset: e.sub_dataset.clone(),
        embodiment: e.embodiment.clone(),
        source_type: e.source_type,
        target_fps: e.target_fps,
        num_frames: e.num_target_frames,
        outcome: Outcome::Kept,
        drop_reason: None,
        segments: vec![FrameRange {
            start: 0,
            end: e.num_target_frames,
        }],
        removed: vec![],
        evidence: vec![],
    };
    let mut ego = row(&eps[0]);
    ego.outcome = Outcome::Trimmed;
    ego.segments = vec![
        FrameRange { start: 0, end: 120 },
        FrameRange {
            start: 160,
            end: 300,
        },
    ];
    ego.removed = vec![Removal {
        range: FrameRange {
            start: 120,
            end: 160,
        },
        reason: Reason::HandsOutOfView,
        camera: Some("3.mp4".into()),
    }];
    ego.evidence = vec![Evidence {
        name: "hands.min_confidence".into(),
        value: 0.003,
    }];
    let mut droid = row(&eps[1]);
    droid.outcome = Outcome::Dropped;
    droid.segments.clear();
    droid.drop_reason = Some(Reason::Misaligned);
    droid.evidence = vec![Evidence {
        name: "integrity.misaligned_fraction".into(),
        value: 0.025,
    }];
    vec![ego, droid]
}

#[test]
fn manifest_tables_open_in_pyarrow_and_polars() {
    let dir = tempfile::tempdir().unwrap();
    let root = Location::parse(dir.path().to_str().unwrap()).unwrap();
    let eps = episodes();
    let cur = curated(&eps);
    let rej = vec![RejectRecord {
        episode_id: EpisodeId::derive("robocoin", "chunk-000/episode_000050").unwrap(),
        source: "robocoin".into(),
        sub_dataset: "g1edu".into(),
        native_id: "chunk-000/episode_000050".into(),
        reason: Reason::MissingFile,
        file: "/data/robocoin/data/chunk-000/episode_000050.parquet".into(),
        field: String::new(),
        message: "listed in meta/episodes.jsonl but absent".into(),
    }];
    root.join("episodes.parquet")
        .unwrap()
        .write(write_episodes(&eps, "episodes.parquet").unwrap())
        .unwrap();
    root.join("curated.parquet")
        .unwrap()
        .write(write_curated(&cur, "curated.parquet").unwrap())
        .unwrap();
    root.join("rejects.parquet")
        .unwrap()
        .write(write_rejects(&rej, "rejects.parquet").unwrap())
        .unwrap();

    let seen: Value = serde_json::from_str(&run_python(
        "read_manifests.py",
        &[dir.path().to_str().unwrap()],
    ))
    .unwrap();
    for (file, table, rows, version) in [
        ("episodes.parquet", "episodes", 2, "2"),
        ("curated.parquet", "curated", 2, "1"),
        ("rejects.parquet", "rejects", 1, "1"),
    ] {
        let t = &seen[file];
        assert_eq!(t["rows"], rows, "{file}");
        assert_eq!(t["meta"]["wamdata.table"], table, "{file}");
        assert_eq!(t["meta"]["wamdata.schema_version"], version, "{file}");
        assert_eq!(
            t["columns"], t["polars_columns"],
            "{file}: polars sees other columns"
        );
        assert_eq!(
            t["pyarrow_rows"], t["polars_rows"],
            "{file}: polars and pyarrow disagree"
        );
    }

    // Values as pyarrow reads them (rows sorted by episode_id: droid-… before egocentric-…).
    let e = &seen["episodes.parquet"]["pyarrow_rows"];
    assert_eq!(e[0]["episode_id"], eps[1].episode_id.as_str());
    assert_eq!(e[1]["language"], "pick up the cup — and place it ✓");
    assert_eq!(e[0]["cameras"][0]["stream_kind"], "image_sequence");
    assert_eq!(e[0]["cameras"][0]["byte_offset"], 4096);
    assert_eq!(e[0]["cameras"][1]["role"], "right_wrist");
    assert_eq!(e[1]["cameras"][0]["stream_index"], 0);
    assert!(e[1]["cameras"][0]["container"].is_null());
    assert_eq!(e[0]["target_fps"], 10.0);
    assert_eq!(e[1]["native_fields"][1], "confidences/leftHand");
    let types = &seen["episodes.parquet"]["types"];
    assert_eq!(types["num_frames"], "int64");
    assert!(
        types["cameras"]
            .as_str()
            .unwrap()
            .starts_with("list<item: struct<role: string"),
        "{}",
        types["cameras"]
    );

    let c = &seen["curated.parquet"]["pyarrow_rows"];
    assert_eq!(c[0]["outcome"], "dropped");
    assert_eq!(c[0]["drop_reason"], "signal.misaligned");
    assert_eq!(c[1]["kept_frames"], 260);
    assert_eq!(c[1]["segments"][1]["start"], 160);
    assert_eq!(c[1]["removed"][0]["reason"], "vision.hands_out_of_view");
    assert_eq!(c[1]["evidence"][0]["value"], 0.003);

    let r = &seen["rejects.parquet"]["pyarrow_rows"];
    assert_eq!(r[0]["reason"], "ingest.missing_file");
}

#[test]
fn signal_tables_open_in_pyarrow_and_polars() {
    use wamdata_manifests::ACTION_DIM;
    use wamdata_manifests::signals::{NativeColumn, SignalTable, write_signals};
    let n = 40;
    let mut mask = wamdata_manifests::SlotMask::EMPTY;
    for s in 34..44 {
        mask.set(s);
    }
    let mut action = vec![[0.0f32; ACTION_DIM]; n];
    for (f, a) in action.iter_mut().enumerate() {
        for s in 34..44 {
            a[s] = f as f32 + s as f32 / 100.0;
        }
    }
    let t = SignalTable {
        episode_id: EpisodeId::derive("droid", "success/2023-07-07/ep_1").unwrap(),
        timestamps_s: (0..n).map(|i| i as f64 / 10.0).collect(),
        native_index: (0..n as u64).map(|i| i * 3 / 2).collect(),
        native_time_s: (0..n).map(|i| (i * 3 / 2) as f64 / 15.0).collect(),
        action,
        action_mask: vec![mask; n],
        state: vec![[0.0; ACTION_DIM]; n],
        state_mask: vec![wamdata_manifests::SlotMask::EMPTY; n],
        native: vec![NativeColumn {
            name: "steps/action_dict/gripper_position".into(),
            width: 1,
            values: (0..n).map(|i| i as f32 / 40.0).collect(),
        }],
    };
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("signals.parquet"),
        write_signals(&t, "signals.parquet").unwrap(),
    )
    .unwrap();
    let seen: Value = serde_json::from_str(&run_python(
        "read_manifests.py",
        &[dir.path().to_str().unwrap()],
    ))
    .unwrap();
    let s = &seen["signals.parquet"];
    assert_eq!(s["rows"], n);
    assert_eq!(s["meta"]["wamdata.table"], "signals");
    assert_eq!(
        s["types"]["action"],
        "fixed_size_list<item: float not null>[80]"
    );
    assert_eq!(
        s["types"]["action_mask"],
        "fixed_size_list<item: bool not null>[80]"
    );
    assert_eq!(s["pyarrow_rows"], s["polars_rows"]);
    let row = &s["pyarrow_rows"][7];
    assert_eq!(row["frame_index"], 7);
    assert_eq!(row["action"][35].as_f64().unwrap() as f32, 7.35f32);
    assert_eq!(row["action_mask"][35], true);
    assert_eq!(row["action_mask"][0], false);
    assert_eq!(
        row["native/steps/action_dict/gripper_position"][0]
            .as_f64()
            .unwrap() as f32,
        7.0 / 40.0
    );
}
