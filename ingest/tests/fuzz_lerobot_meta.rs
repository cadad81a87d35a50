//! Fuzzing of the LeRobot metadata readers (docs/bad-inputs.md): `meta/info.json`,
//! `meta/episodes.jsonl`, `meta/tasks.jsonl`, v3.0 `meta/tasks.parquet` and
//! `meta/episodes/*.parquet`, the path templates, and the frame tables — as arbitrary bytes and
//! as valid files (written by the sample's LeRobot writer) mutated by bit flips, truncation,
//! splices and huge numbers. Nothing may panic, and every error
//! names its file and carries a reason. proptest-driven (cargo-fuzz needs nightly; this toolchain
//! is stable); CI-light case counts by default, `scripts/fuzz.sh` runs many more.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bytes::Bytes;
use proptest::prelude::*;
use wamdata_ingest::lerobot::frames::read_episode_frames;
use wamdata_ingest::lerobot::info::LeRobotInfo;
use wamdata_ingest::lerobot::meta::{
    read_episodes_jsonl, read_episodes_parquet, read_tasks_jsonl, read_tasks_parquet,
};
use wamdata_manifests::safe_path::DatasetRoot;
use wamdata_media::video::VideoCodec;
use wamdata_sample::lerobot::{
    CameraSpec, DatasetSpec, EpisodeData, FeatureSpec, LeRobotVersion, write_dataset,
};

fn cases(default: u32) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// The metadata files of one small valid dataset of each version.
struct Base {
    _dir: tempfile::TempDir,
    v21: PathBuf,
    v30: PathBuf,
}

fn write(root: &Path, version: LeRobotVersion) {
    let spec = DatasetSpec {
        version,
        robot_type: Some("fuzz_arm".into()),
        fps: 10,
        chunks_size: 1000,
        features: vec![FeatureSpec {
            key: "action".into(),
            dtype: "float32".into(),
            names: serde_json::json!(["x", "y", "z"]),
            width: 3,
        }],
        cameras: vec![CameraSpec {
            key: "observation.images.head".into(),
            width: 16,
            height: 16,
            codec: VideoCodec::H264,
        }],
        episodes_per_file: 1,
        timestamp_f64: false,
        extra_info: serde_json::Map::new(),
    };
    let episodes = (0..3)
        .map(|e| {
            let n = 4 + e;
            EpisodeData {
                task: format!("task {}", e % 2),
                timestamps: (0..n).map(|i| i as f64 / 10.0).collect(),
                columns: vec![(
                    "action".into(),
                    (0..n * 3).map(|i| i as f64 * 0.1).collect(),
                )],
                render: Box::new(|_, i, buf: &mut [u8]| buf.fill((i as u8).wrapping_mul(20))),
                video_frames: None,
            }
        })
        .collect();
    write_dataset(root, &spec, episodes).unwrap();
}

fn base() -> &'static Base {
    static BASE: OnceLock<Base> = OnceLock::new();
    BASE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let v21 = dir.path().join("v21");
        let v30 = dir.path().join("v30");
        write(&v21, LeRobotVersion::V21);
        write(&v30, LeRobotVersion::V30);
        Base {
            _dir: dir,
            v21,
            v30,
        }
    })
}

/// The first file under `dir` whose path ends with `suffix`.
fn find(dir: &Path, suffix: &str) -> PathBuf {
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut entries: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(suffix) {
                return p;
            }
        }
    }
    panic!("no {suffix} under {}", dir.display())
}

#[derive(Debug, Clone)]
enum Edit {
    Flip {
        at: usize,
        bit: u8,
    },
    Truncate {
        at: usize,
    },
    Splice {
        from: usize,
        to: usize,
        len: usize,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    /// Replace the digits run at `at` with a huge number.
    HugeNumber {
        at: usize,
        number: &'static str,
    },
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Edit::Flip { at, bit }),
        any::<usize>().prop_map(|at| Edit::Truncate { at }),
        (any::<usize>(), any::<usize>(), 1usize..64).prop_map(|(from, to, len)| Edit::Splice {
            from,
            to,
            len
        }),
        (
            any::<usize>(),
            proptest::collection::vec(
                prop_oneof![
                    any::<u8>(),
                    Just(b'{'),
                    Just(b'['),
                    Just(b'"'),
                    Just(b'\n'),
                    Just(b'}')
                ],
                1..16
            )
        )
            .prop_map(|(at, bytes)| Edit::Insert { at, bytes }),
        (
            any::<usize>(),
            prop_oneof![
                Just("1099511627776"),
                Just("18446744073709551615"),
                Just("-1"),
                Just("1e308"),
                Just("99999999999999999999999"),
                Just("0")
            ]
        )
            .prop_map(|(at, number)| Edit::HugeNumber { at, number }),
    ]
}

fn apply(bytes: &mut Vec<u8>, e: &Edit) {
    if bytes.is_empty() {
        return;
    }
    let n = bytes.len();
    match e {
        Edit::Flip { at, bit } => bytes[at % n] ^= 1 << bit,
        Edit::Truncate { at } => bytes.truncate(at % n),
        Edit::Splice { from, to, len } => {
            let (from, to) = (from % n, to % n);
            let len = (*len).min(n - from).min(n - to);
            let chunk = bytes[from..from + len].to_vec();
            bytes[to..to + len].copy_from_slice(&chunk);
        }
        Edit::Insert { at, bytes: ins } => {
            let at = at % (n + 1);
            bytes.splice(at..at, ins.iter().copied());
        }
        Edit::HugeNumber { at, number } => {
            // the digit run at or after `at` (wrapping), replaced whole
            let start = (0..n)
                .map(|k| (at + k) % n)
                .find(|&i| bytes[i].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_digit()));
            if let Some(s) = start {
                let mut end = s;
                while end < n && bytes[end].is_ascii_digit() {
                    end += 1;
                }
                bytes.splice(s..end, number.bytes());
            }
        }
    }
}

fn mutated(path: &Path, edits: &[Edit]) -> Vec<u8> {
    let mut b = std::fs::read(path).unwrap();
    for e in edits {
        apply(&mut b, e);
    }
    b
}

/// Every error names its file and says something.
fn named<T>(r: Result<T, wamdata_ingest::lerobot::info::InfoError>, file: &str) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            assert_eq!(e.file, file, "{e}");
            assert!(!e.message.is_empty(), "{e:?}");
            None
        }
    }
}

/// Parses info.json and, when it parses, formats every path it implies (templates are untrusted
/// too) and reads the dataset's first data file with it.
fn exercise_info(bytes: &[u8], root: &Path) {
    let Some(info) = named(
        LeRobotInfo::parse(bytes, "meta/info.json"),
        "meta/info.json",
    ) else {
        return;
    };
    let droot = DatasetRoot::new(root.to_str().expect("UTF-8 path"));
    for ep in [0u64, 1, u64::MAX, 1 << 40] {
        let _ = info.data_path(&droot, ep);
        for k in info.video_keys() {
            let _ = info.video_path(&droot, ep, k);
        }
    }
    let data = find(&root.join("data"), ".parquet");
    let bytes = Bytes::from(std::fs::read(&data).unwrap());
    let _ = read_episode_frames(bytes, "data.parquet", &info, &["action"]);
}

proptest! {
    #![proptest_config(cases(128))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1024)) {
        let _ = LeRobotInfo::parse(&bytes, "meta/info.json");
        let _ = read_episodes_jsonl(&bytes, "meta/episodes.jsonl");
        let _ = read_tasks_jsonl(&bytes, "meta/tasks.jsonl");
        let _ = read_tasks_parquet(Bytes::from(bytes.clone()), "meta/tasks.parquet");
        let _ = read_episodes_parquet(Bytes::from(bytes), "meta/episodes.parquet", &["observation.images.head"]);
    }

    #[test]
    fn mutated_info_json_never_panics(v30 in any::<bool>(), edits in proptest::collection::vec(edit(), 1..4)) {
        let root = if v30 { &base().v30 } else { &base().v21 };
        let b = mutated(&root.join("meta/info.json"), &edits);
        exercise_info(&b, root);
    }

    #[test]
    fn mutated_jsonl_never_panics(edits in proptest::collection::vec(edit(), 1..4)) {
        let root = &base().v21;
        let b = mutated(&root.join("meta/episodes.jsonl"), &edits);
        if let Some(eps) = named(read_episodes_jsonl(&b, "meta/episodes.jsonl"), "meta/episodes.jsonl") {
            prop_assert!(eps.len() <= b.len());
        }
        let b = mutated(&root.join("meta/tasks.jsonl"), &edits);
        named(read_tasks_jsonl(&b, "meta/tasks.jsonl"), "meta/tasks.jsonl");
    }

    #[test]
    fn mutated_v30_parquet_metadata_never_panics(edits in proptest::collection::vec(edit(), 1..4)) {
        let root = &base().v30;
        let tasks = mutated(&root.join("meta/tasks.parquet"), &edits);
        named(read_tasks_parquet(Bytes::from(tasks), "meta/tasks.parquet"), "meta/tasks.parquet");
        let eps = find(&root.join("meta/episodes"), ".parquet");
        let b = mutated(&eps, &edits);
        named(
            read_episodes_parquet(Bytes::from(b), "meta/episodes.parquet", &["observation.images.head"]),
            "meta/episodes.parquet",
        );
    }

    #[test]
    fn mutated_frame_tables_never_panic(v30 in any::<bool>(), edits in proptest::collection::vec(edit(), 1..4)) {
        let root = if v30 { &base().v30 } else { &base().v21 };
        let info = LeRobotInfo::parse(&std::fs::read(root.join("meta/info.json")).unwrap(), "meta/info.json").unwrap();
        let data = find(&root.join("data"), ".parquet");
        let b = mutated(&data, &edits);
        if let Err(e) = read_episode_frames(Bytes::from(b), "data.parquet", &info, &["action"]) {
            prop_assert_eq!(e.file.as_str(), "data.parquet");
            prop_assert!(!e.message.is_empty() && !e.field.is_empty());
        }
    }
}

/// The unmutated base files read (the fuzz cases start from valid metadata).
#[test]
fn the_fuzz_base_is_valid() {
    for root in [&base().v21, &base().v30] {
        let info = LeRobotInfo::parse(
            &std::fs::read(root.join("meta/info.json")).unwrap(),
            "meta/info.json",
        )
        .unwrap();
        let data = find(&root.join("data"), ".parquet");
        let frames = read_episode_frames(
            Bytes::from(std::fs::read(&data).unwrap()),
            "data.parquet",
            &info,
            &["action"],
        )
        .unwrap();
        assert!(!frames.is_empty());
    }
    let eps = read_episodes_jsonl(
        &std::fs::read(base().v21.join("meta/episodes.jsonl")).unwrap(),
        "meta/episodes.jsonl",
    )
    .unwrap();
    assert_eq!(eps.len(), 3);
    let tasks = read_tasks_parquet(
        Bytes::from(std::fs::read(base().v30.join("meta/tasks.parquet")).unwrap()),
        "meta/tasks.parquet",
    )
    .unwrap();
    assert_eq!(tasks.len(), 2);
}

/// Counts of 2^40 in the metadata (episodes, frames, shapes, chunk sizes) error or are bounded
/// at once: nothing is allocated from them.
#[test]
fn declared_two_to_the_forty_counts_error_fast() {
    let text = std::fs::read_to_string(base().v21.join("meta/info.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let huge = serde_json::json!(1u64 << 40);
    for edit in [
        "/total_episodes",
        "/total_frames",
        "/features/action/shape/0",
        "/chunks_size",
    ] {
        let mut w = v.clone();
        *w.pointer_mut(edit).unwrap() = huge.clone();
        let b = serde_json::to_vec(&w).unwrap();
        let start = std::time::Instant::now();
        exercise_info(&b, &base().v21);
        assert!(
            start.elapsed() < std::time::Duration::from_secs(2),
            "{edit}"
        );
    }
    // an episodes.jsonl line declaring a 2^40-frame episode
    let line = format!(
        "{{\"episode_index\": 0, \"tasks\": [\"t\"], \"length\": {}}}\n",
        1u64 << 40
    );
    let _ = read_episodes_jsonl(line.as_bytes(), "meta/episodes.jsonl");
    v["features"]["action"]["shape"] = serde_json::json!([1u64 << 20, 1u64 << 20]);
    let r = LeRobotInfo::parse(&serde_json::to_vec(&v).unwrap(), "meta/info.json");
    if let Err(e) = r {
        assert_eq!(e.file, "meta/info.json");
    }
}
