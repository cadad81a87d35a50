//! LeRobot v2.x episode frames: the real G1 fixture (written by Hugging Face datasets / pyarrow)
//! and broken files, each with its reason code.

use std::path::PathBuf;
use std::sync::Arc;

use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch,
};
use arrow_schema::{DataType, Field};
use bytes::Bytes;
use parquet::arrow::ArrowWriter;
use wamdata_ingest::lerobot::frames::read_episode_frames;
use wamdata_ingest::lerobot::info::LeRobotInfo;
use wamdata_manifests::Reason;

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party")
        .join(rel)
}

fn g1_info() -> LeRobotInfo {
    let p = fixture("lerobot_v21_g1/meta/info.json");
    LeRobotInfo::parse(&std::fs::read(p).unwrap(), "info.json").unwrap()
}

#[test]
fn real_g1_episodes_read_and_check() {
    let info = g1_info();
    let lengths: Vec<u64> = std::fs::read_to_string(fixture("lerobot_v21_g1/meta/episodes.jsonl"))
        .unwrap()
        .lines()
        .take(5)
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["length"]
                .as_u64()
                .unwrap()
        })
        .collect();
    for ep in 0..5u64 {
        let p = fixture(&format!(
            "lerobot_v21_g1/data/chunk-000/episode_{ep:06}.parquet"
        ));
        let frames = read_episode_frames(
            Bytes::from(std::fs::read(&p).unwrap()),
            &p.display().to_string(),
            &info,
            &["observation.state", "action"],
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            frames.len() as u64,
            lengths[ep as usize],
            "episode {ep} length as episodes.jsonl says"
        );
        assert_eq!(
            frames.frame_index,
            (0..frames.len() as i64).collect::<Vec<_>>()
        );
        assert!(frames.task_index.iter().all(|&t| t == 0));
        let state = &frames.fields["observation.state"];
        assert_eq!((state.width, state.values.len()), (26, 26 * frames.len()));
        // 30 fps: 1/30 s apart (float32 timestamps).
        let dt = frames.timestamps[1] - frames.timestamps[0];
        assert!((dt - 1.0 / 30.0).abs() < 1e-6, "{dt}");
        // The last 12 state channels are hand DoF in [0, 1] (fixture notes).
        for f in [0, frames.len() - 1] {
            assert!(
                state.frame(f)[14..]
                    .iter()
                    .all(|v| (-0.01..=1.01).contains(v)),
                "{:?}",
                state.frame(f)
            );
        }
    }
}

/// Writes a small episode file with arrow-rs: `state` as the given array, timestamps as given.
fn episode(state: ArrayRef, timestamps: Vec<f64>) -> Bytes {
    let n = timestamps.len() as i64;
    let batch = RecordBatch::try_from_iter(vec![
        ("observation.state", state),
        (
            "timestamp",
            Arc::new(Float64Array::from(timestamps)) as ArrayRef,
        ),
        (
            "frame_index",
            Arc::new(Int64Array::from_iter_values(0..n)) as ArrayRef,
        ),
        (
            "task_index",
            Arc::new(Int64Array::from(vec![0; n as usize])) as ArrayRef,
        ),
    ])
    .unwrap();
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    Bytes::from(buf)
}

fn fsl(width: i32, values: Vec<f32>) -> ArrayRef {
    Arc::new(
        FixedSizeListArray::try_new(
            Arc::new(Field::new("item", DataType::Float32, true)),
            width,
            Arc::new(Float32Array::from(values)),
            None,
        )
        .unwrap(),
    )
}

fn ts(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 / 30.0).collect()
}

fn fails(bytes: Bytes, reason: Reason, needle: &str) {
    let e =
        read_episode_frames(bytes, "ep.parquet", &g1_info(), &["observation.state"]).unwrap_err();
    assert_eq!(e.reason, reason, "{e}");
    assert!(e.to_string().starts_with("ep.parquet: field '"), "{e}");
    assert!(e.to_string().contains(needle), "{e}");
}

#[test]
fn broken_episodes_get_one_exact_reason() {
    let good = episode(fsl(26, vec![0.5; 26 * 4]), ts(4));
    assert!(read_episode_frames(good, "ep.parquet", &g1_info(), &["observation.state"]).is_ok());

    let mut nan = vec![0.5f32; 26 * 4];
    nan[26 * 2 + 5] = f32::NAN;
    fails(
        episode(fsl(26, nan), ts(4)),
        Reason::NonFiniteValue,
        "frame 2 component 5",
    );
    fails(
        episode(fsl(25, vec![0.5; 25 * 4]), ts(4)),
        Reason::SchemaMismatch,
        "width 25",
    );
    fails(
        episode(fsl(26, vec![0.5; 26 * 4]), vec![0.0, 0.1, 0.1, 0.2]),
        Reason::DuplicateTimestamps,
        "frames 1 and 2",
    );
    fails(
        episode(fsl(26, vec![0.5; 26 * 4]), vec![0.0, 0.2, 0.1, 0.3]),
        Reason::NonMonotonicTimestamps,
        "at frame 2",
    );
    // A variable-length list with one short row.
    let list: ArrayRef = Arc::new(ListArray::new(
        Arc::new(Field::new("item", DataType::Float32, true)),
        arrow_buffer::OffsetBuffer::<i32>::from_lengths([26, 26, 20, 26]),
        Arc::new(Float32Array::from(vec![0.5f32; 98])),
        None,
    ));
    fails(
        episode(list, ts(4)),
        Reason::SchemaMismatch,
        "frame 2 has 20 values",
    );
    fails(
        Bytes::from_static(b"PAR1garbagePAR1"),
        Reason::UnreadableTable,
        "<file>",
    );
    let e = read_episode_frames(
        episode(fsl(26, vec![0.5; 26 * 4]), ts(4)),
        "ep.parquet",
        &g1_info(),
        &["action"],
    )
    .unwrap_err();
    assert_eq!(e.reason, Reason::MissingField);
    assert_eq!(e.field, "action");
}

mod corruption {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Flipped bytes in a real episode file give frames or an error, never a panic.
        #[test]
        fn flipped_bytes_in_a_real_episode_never_panic(
            flips in prop::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..4),
        ) {
            let info = g1_info();
            let mut bytes = std::fs::read(fixture("lerobot_v21_g1/data/chunk-000/episode_000001.parquet")).unwrap();
            for (i, x) in &flips {
                let at = i.index(bytes.len());
                bytes[at] ^= x;
            }
            let _ = read_episode_frames(Bytes::from(bytes), "ep.parquet", &info, &["observation.state", "action"]);
        }
    }
}

/// A v3.0-style file: three episodes of 4, 3 and 5 frames, timestamps restarting per episode,
/// the global `index` running through.
fn multi_episode_file(index: Vec<i64>) -> Bytes {
    let lens = [4usize, 3, 5];
    let timestamps: Vec<f64> = lens.iter().flat_map(|&n| ts(n)).collect();
    let n = timestamps.len();
    let state: Vec<f32> = (0..n).flat_map(|i| vec![i as f32; 26]).collect();
    let batch = RecordBatch::try_from_iter(vec![
        ("observation.state", fsl(26, state)),
        (
            "timestamp",
            Arc::new(Float64Array::from(timestamps)) as ArrayRef,
        ),
        (
            "frame_index",
            Arc::new(Int64Array::from_iter_values(
                lens.iter().flat_map(|&n| 0..n as i64),
            )) as ArrayRef,
        ),
        ("index", Arc::new(Int64Array::from(index)) as ArrayRef),
    ])
    .unwrap();
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    Bytes::from(buf)
}

#[test]
fn a_v30_file_is_split_into_episodes_by_the_index_range() {
    use wamdata_ingest::lerobot::frames::read_episode_rows;
    let bytes = multi_episode_file((100..112).collect());
    let read = |r: std::ops::Range<i64>| {
        read_episode_rows(
            bytes.clone(),
            "file-000.parquet",
            &g1_info(),
            &["observation.state"],
            r,
            None,
        )
    };
    let middle = read(104..107).unwrap();
    assert_eq!(middle.len(), 3);
    assert_eq!(middle.frame_index, vec![0, 1, 2]);
    assert_eq!(middle.fields["observation.state"].frame(0)[0], 4.0);
    assert_eq!(read(107..112).unwrap().len(), 5);
    // with the row position: the same rows; a wrong position falls back to searching the file
    for hint in [Some(4), Some(0), Some(11)] {
        let f = read_episode_rows(
            bytes.clone(),
            "f",
            &g1_info(),
            &["observation.state"],
            104..107,
            hint,
        )
        .unwrap();
        assert_eq!(f, middle, "{hint:?}");
    }
    // the whole file as one episode fails: its timestamps restart
    let e =
        read_episode_frames(bytes.clone(), "f", &g1_info(), &["observation.state"]).unwrap_err();
    assert_eq!(e.reason, Reason::NonMonotonicTimestamps);
    // a range beyond the file, or rows out of order, are schema mismatches naming `index`
    let e = read(110..120).unwrap_err();
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::SchemaMismatch, "index")
    );
    let mut shuffled: Vec<i64> = (100..112).collect();
    shuffled.swap(4, 5);
    let e = read_episode_rows(
        multi_episode_file(shuffled),
        "f",
        &g1_info(),
        &["observation.state"],
        104..107,
        None,
    )
    .unwrap_err();
    assert_eq!(e.reason, Reason::SchemaMismatch);
    assert!(e.message.contains("not contiguous"), "{e}");
}

#[test]
fn float32_timestamps_snap_to_the_frame_grid_and_jitter_stays() {
    use wamdata_ingest::lerobot::source::snap_to_frame_grid;
    let mut ts: Vec<f64> = (0..300).map(|i| f64::from(i as f32 / 30.0f32)).collect();
    ts.push(300.0 / 30.0 + 0.004); // 4 ms of jitter is real
    snap_to_frame_grid(&mut ts, 30.0);
    for (i, t) in ts.iter().take(300).enumerate() {
        assert_eq!(*t, i as f64 / 30.0);
    }
    assert!((ts[300] - 10.004).abs() < 1e-12);
}

/// A source over the real G1 fixture whose inline map reads the right hand's first three
/// `action` components, with `names` as given (`None`: no names declared).
fn g1_source(names: Option<&str>) -> Box<dyn wamdata_ingest::source::Source> {
    let names = names.map_or(String::new(), |n| format!("names = {n}\n"));
    let text = format!(
        r#"
[[source]]
name = "g1"
kind = "lerobot"
type = "real"
root = "{root}"
target_fps = 30
frame = "g1_base"
sub_dataset = "dataset"

[[source.dataset]]
path = "lerobot_v21_g1"
cameras = {{ head = "observation.images.cam_high" }}

[source.dataset.index_map]
id = "test.g1.names"
frame = "g1_base"

[[source.dataset.index_map.action]]
field = "action"
components = [20, 21, 22]
to = "right.hand"
{names}"#,
        root = fixture("").display()
    );
    let file = wamdata_ingest::config::SourcesFile::parse(&text, "sources.toml").unwrap();
    file.sources[0].build(std::path::Path::new("/")).unwrap()
}

#[test]
fn declared_component_names_are_checked_against_info_json() {
    let first = |src: &dyn wamdata_ingest::source::Source| {
        // episode 4: the one whose video the fixture keeps
        let h = src
            .episodes()
            .unwrap()
            .find(|h| h.native_id.ends_with("episode_000004"))
            .expect("episode 4");
        src.read(&h).map(|_| ())
    };
    // No names: read by position, as before.
    first(&*g1_source(None)).unwrap();
    // The right names: read.
    first(&*g1_source(Some(
        r#"["kRightHandPinky", "kRightHandRing", "kRightHandMiddle"]"#,
    )))
    .unwrap();
    // Components in another order than the map expects: a reject naming the component.
    let e = first(&*g1_source(Some(
        r#"["kRightHandRing", "kRightHandPinky", "kRightHandMiddle"]"#,
    )))
    .unwrap_err();
    assert_eq!(e.reason, Reason::SchemaMismatch, "{e:?}");
    let text = format!("{e:?}");
    assert!(
        text.contains("action[20]")
            && text.contains("kRightHandRing")
            && text.contains("kRightHandPinky"),
        "{text}"
    );
}

#[test]
fn names_on_a_source_that_does_not_name_components_are_refused() {
    let text = r#"
id = "test.agibot.names"
frame = "base"
[[action]]
field = "action/joint/position"
components = [0, 1, 2]
to = "left.position"
names = ["a", "b", "c"]
"#;
    let cfg: wamdata_manifests::index_map::IndexMapConfig = toml::from_str(text).unwrap();
    let map = wamdata_ingest::config::IndexMapRef::Inline(Box::new(cfg));
    assert!(map.build("s").is_ok());
    let e = map.build_unnamed("s").unwrap_err().to_string();
    assert!(
        e.contains("action/joint/position[0]") && e.contains("remove 'names'"),
        "{e}"
    );
    // And a names list that does not pair with the components is a map error.
    let bad = text.replace(r#"["a", "b", "c"]"#, r#"["a", "b"]"#);
    let cfg: wamdata_manifests::index_map::IndexMapConfig = toml::from_str(&bad).unwrap();
    let e = cfg.build().unwrap_err().to_string();
    assert!(e.contains("2 names for 3 components"), "{e}");
}
