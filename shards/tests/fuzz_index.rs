//! Fuzzing of the shard-set index reader (docs/bad-inputs.md): `index.json` and `index.parquet`
//! mutated as bytes (flips, truncation, splices) and as values (huge counts, offsets, sizes and
//! canvas dimensions written back with a consistent digest, so the checks behind the digest are
//! reached), then opened, verified and read window by window. Nothing may panic,
//! every error names a file, and a declared 2^40-byte block errors at once. proptest-driven (cargo-fuzz needs nightly; this
//! toolchain is stable). CI-light case count by default; `scripts/fuzz.sh` runs many more.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bytes::Bytes;
use proptest::prelude::*;
use serde_json::Value;
use wamdata_manifests::EpisodeId;
use wamdata_manifests::action_space::{ACTION_DIM, SlotMask};
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::episode::{CameraRef, CameraRole, EpisodeRecord, SourceType, StreamRef};
use wamdata_manifests::plan::{PlanRecord, PlanSegment};
use wamdata_manifests::progress::NoProgress;
use wamdata_manifests::signals::{SignalTable, write_signals};
use wamdata_manifests::store::Location;
use wamdata_media::video::{EncodeConfig, VideoCodec, VideoWriter};
use wamdata_shards::canvas::CanvasConfig;
use wamdata_shards::config::FrameCodecConfig;
use wamdata_shards::index::{read_segments, write_segments};
use wamdata_shards::order::WindowRef;
use wamdata_shards::{ShardConfig, ShardSet, WriteInputs, verify, write_shard_set};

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

const GEOMETRY: ClipGeometry = ClipGeometry {
    frames: 3,
    video_stride: 2,
    window_stride: 1,
    action_horizon: 2,
    action_stride: 1,
};

/// A valid two-episode JPEG shard set, written once per test process.
fn good_set() -> &'static Path {
    static SET: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &SET.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("episodes");
        std::fs::create_dir_all(root.join("signals")).unwrap();
        let (mut plan, mut episodes) = (Vec::new(), Vec::new());
        for (e, n) in [(0usize, 12u64), (1, 9)] {
            let id = EpisodeId::derive("fuzz", &format!("ep{e}")).unwrap();
            let path = root.join(format!("{id}.mp4"));
            let (w, h) = (32u32, 24u32);
            let mut v =
                VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, w, h, 15)).unwrap();
            for i in 0..n {
                v.push_rgb(&vec![
                    (20 + 10 * i + 50 * e as u64) as u8;
                    (w * h * 3) as usize
                ])
                .unwrap();
            }
            v.finish().unwrap();
            let mut t = SignalTable {
                episode_id: id.clone(),
                timestamps_s: (0..n).map(|k| k as f64 / 15.0).collect(),
                native_index: (0..n).collect(),
                native_time_s: (0..n).map(|k| k as f64 / 15.0).collect(),
                action: Vec::new(),
                action_mask: Vec::new(),
                state: Vec::new(),
                state_mask: Vec::new(),
                native: Vec::new(),
            };
            for k in 0..n {
                let mut a = [0f32; ACTION_DIM];
                let mut m = SlotMask::EMPTY;
                a[34] = k as f32 + e as f32;
                m.set(34);
                t.action.push(a);
                t.action_mask.push(m);
                t.state.push(a);
                t.state_mask.push(m);
            }
            let rel = format!("signals/{id}.parquet");
            std::fs::write(root.join(&rel), write_signals(&t, &rel).unwrap()).unwrap();
            episodes.push(EpisodeRecord {
                episode_id: id.clone(),
                native_id: format!("ep{e}"),
                source: "fuzz".into(),
                sub_dataset: "sub".into(),
                embodiment: "bot".into(),
                source_type: SourceType::Real,
                native_fps: 15.0,
                target_fps: 15.0,
                num_frames: n,
                num_target_frames: n,
                duration_s: n as f64 / 15.0,
                language: format!("task {e}"),
                cameras: vec![CameraRef {
                    role: CameraRole::Head,
                    name: "cam".into(),
                    uri: path.display().to_string(),
                    stream: StreamRef::Video { stream_index: 0 },
                    codec: "h264".into(),
                    width: w,
                    height: h,
                    num_frames: n,
                    start_s: 0.0,
                    end_s: n as f64 / 15.0,
                }],
                signals_uri: rel,
                native_signal_uri: String::new(),
                native_fields: vec![],
                index_map_id: "test".into(),
                frame: "base".into(),
            });
            plan.push(PlanRecord {
                episode_id: id,
                source: "fuzz".into(),
                source_type: SourceType::Real,
                sub_dataset: "sub".into(),
                embodiment: "bot".into(),
                target_fps: 15.0,
                segments: vec![PlanSegment {
                    start: 0,
                    end: n,
                    windows: GEOMETRY.windows_in(n),
                }],
            });
        }
        let cfg = ShardConfig {
            max_shard_bytes: 4096,
            frame_codec: FrameCodecConfig::Jpeg { quality: 50 },
            canvas: CanvasConfig {
                width: 32,
                height: 32,
                head_height: 16,
                ..CanvasConfig::default()
            },
            ..ShardConfig::default()
        };
        let loc = Location::parse(root.to_str().unwrap()).unwrap();
        let inputs = WriteInputs {
            plan: &plan,
            geometry: GEOMETRY,
            episodes: &episodes,
            episodes_dir: &loc,
            index_maps: None,
        };
        let out = dir.path().join("set");
        write_shard_set(&inputs, &cfg, &out, &NoProgress).unwrap();
        (dir, out)
    })
    .1
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

/// Opens `root`, reads every window it claims (at most 64), and verifies it; every error must
/// name a file of the set.
fn exercise(root: &Path) {
    let named = |m: &str| {
        assert!(
            m.contains(root.to_str().unwrap()) || m.contains("index") || m.contains("shard"),
            "an error that names no file: {m}"
        );
    };
    match ShardSet::open(root) {
        Ok(set) => {
            let mut read = 0;
            for (s, entry) in set.index().shards.iter().enumerate() {
                for local in 0..entry.n_windows.min(16) {
                    let w = WindowRef {
                        shard: s as u32,
                        local,
                        source: 0,
                    };
                    if let Err(e) = set.read_window(w) {
                        named(&e.to_string());
                    }
                    read += 1;
                    if read >= 64 {
                        break;
                    }
                }
            }
            if let Ok(order) = set.order(1, 0) {
                let _ = order.len();
            }
        }
        Err(e) => named(&e.to_string()),
    }
    match verify(root, None) {
        Ok(report) => {
            for p in &report.problems {
                assert!(!p.file.is_empty() && !p.message.is_empty(), "{p:?}");
            }
        }
        Err(e) => named(&e.to_string()),
    }
}

#[derive(Debug, Clone)]
enum ByteEdit {
    Flip { at: usize, bit: u8 },
    Truncate { at: usize },
    Splice { from: usize, to: usize, len: usize },
}

fn byte_edit() -> impl Strategy<Value = ByteEdit> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| ByteEdit::Flip { at, bit }),
        any::<usize>().prop_map(|at| ByteEdit::Truncate { at }),
        (any::<usize>(), any::<usize>(), 1usize..64).prop_map(|(from, to, len)| ByteEdit::Splice {
            from,
            to,
            len
        }),
    ]
}

fn apply(bytes: &mut Vec<u8>, e: &ByteEdit) {
    if bytes.is_empty() {
        return;
    }
    let n = bytes.len();
    match e {
        ByteEdit::Flip { at, bit } => bytes[at % n] ^= 1 << bit,
        ByteEdit::Truncate { at } => bytes.truncate(at % n),
        ByteEdit::Splice { from, to, len } => {
            let (from, to) = (from % n, to % n);
            let len = (*len).min(n - from).min(n - to);
            let chunk = bytes[from..from + len].to_vec();
            bytes[to..to + len].copy_from_slice(&chunk);
        }
    }
}

/// Values a hostile or corrupt index might carry.
fn wild_u64() -> impl Strategy<Value = u64> {
    prop_oneof![
        Just(0u64),
        Just(1),
        Just(u64::MAX),
        Just(1u64 << 40),
        Just(i64::MAX as u64),
        Just(u32::MAX as u64),
        0u64..100_000,
    ]
}

/// Re-records `index.parquet`'s size and digest in `index.json` (so the checks behind the digest
/// run on the edited table).
fn redigest(root: &Path) {
    let pq = std::fs::read(root.join("index.parquet")).unwrap();
    let p = root.join("index.json");
    let Ok(mut v) = serde_json::from_slice::<Value>(&std::fs::read(&p).unwrap()) else {
        return;
    };
    v["segments"]["blake3"] = blake3::hash(&pq).to_hex().to_string().into();
    v["segments"]["bytes"] = (pq.len() as u64).into();
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

const SEGMENT_FIELDS: [&str; 7] = [
    "n_frames",
    "n_windows",
    "first_window",
    "start",
    "end",
    "block_offset",
    "block_bytes",
];

const INDEX_FIELDS: [&str; 6] = [
    "/canvas/width",
    "/canvas/height",
    "/geometry/frames",
    "/frame_phases",
    "/shards/0/n_windows",
    "/shards/0/bytes",
];

proptest! {
    #![proptest_config(cases(64))]

    /// `index.json` or `index.parquet` damaged as bytes (the parquet with its digest re-recorded).
    #[test]
    fn damaged_index_bytes_never_panic(
        parquet in any::<bool>(),
        edits in proptest::collection::vec(byte_edit(), 1..4),
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("set");
        copy_dir(good_set(), &root);
        let file = root.join(if parquet { "index.parquet" } else { "index.json" });
        let mut b = std::fs::read(&file).unwrap();
        for e in &edits {
            apply(&mut b, e);
        }
        std::fs::write(&file, &b).unwrap();
        if parquet {
            redigest(&root);
        }
        exercise(&root);
    }

    /// Segment rows with wild counts, offsets and sizes, written as a valid table with a
    /// consistent digest: the reader must bound every length by the shard files.
    #[test]
    fn wild_segment_values_never_panic_or_overallocate(
        edits in proptest::collection::vec((0usize..2, 0usize..SEGMENT_FIELDS.len(), wild_u64()), 1..4),
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("set");
        copy_dir(good_set(), &root);
        let pq = root.join("index.parquet");
        let mut rows = read_segments(Bytes::from(std::fs::read(&pq).unwrap()), "index.parquet").unwrap();
        for &(row, field, v) in &edits {
            let n_rows = rows.len();
            let r = &mut rows[row % n_rows];
            let v = v.min(i64::MAX as u64);
            match SEGMENT_FIELDS[field] {
                "n_frames" => r.n_frames = v,
                "n_windows" => r.n_windows = v,
                "first_window" => r.first_window = v,
                "start" => r.start = v,
                "end" => r.end = v,
                "block_offset" => r.block_offset = v,
                _ => r.block_bytes = v,
            }
        }
        std::fs::write(&pq, write_segments(&rows, "index.parquet").unwrap()).unwrap();
        redigest(&root);
        exercise(&root);
    }

    /// `index.json` with wild canvas sizes, geometry, phases and shard sizes.
    #[test]
    fn wild_index_values_never_panic_or_overallocate(
        edits in proptest::collection::vec((0usize..INDEX_FIELDS.len(), wild_u64()), 1..4),
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("set");
        copy_dir(good_set(), &root);
        let p = root.join("index.json");
        let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        for &(field, x) in &edits {
            if let Some(slot) = v.pointer_mut(INDEX_FIELDS[field]) {
                *slot = x.into();
            }
        }
        std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
        exercise(&root);
    }
}

/// The unmutated set opens, reads every window and verifies clean (the fuzz cases start from a
/// sound set).
#[test]
fn the_fuzz_base_set_is_sound() {
    let set = ShardSet::open(good_set()).unwrap();
    let n: u64 = set.index().shards.iter().map(|s| s.n_windows).sum();
    assert_eq!(n, GEOMETRY.windows_in(12) + GEOMETRY.windows_in(9));
    for (s, e) in set.index().shards.iter().enumerate() {
        for local in 0..e.n_windows {
            set.read_window(WindowRef {
                shard: s as u32,
                local,
                source: 0,
            })
            .unwrap();
        }
    }
    assert!(verify(good_set(), None).unwrap().problems.is_empty());
}

/// A segment declaring a 2^40-byte block errors at once, naming the file, without allocating.
#[test]
fn a_declared_two_to_the_forty_block_errors_fast() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("set");
    copy_dir(good_set(), &root);
    let pq = root.join("index.parquet");
    let mut rows =
        read_segments(Bytes::from(std::fs::read(&pq).unwrap()), "index.parquet").unwrap();
    rows[0].block_bytes = 1 << 40;
    rows[0].n_frames = (1 << 40) / 8;
    rows[0].end = rows[0].start + rows[0].n_frames;
    rows[0].n_windows = GEOMETRY.windows_in(rows[0].n_frames);
    std::fs::write(&pq, write_segments(&rows, "index.parquet").unwrap()).unwrap();
    redigest(&root);
    let start = std::time::Instant::now();
    let err = match ShardSet::open(&root) {
        Err(e) => e.to_string(),
        Ok(set) => set
            .read_window(WindowRef {
                shard: rows[0].shard,
                local: 0,
                source: 0,
            })
            .map(|_| ())
            .expect_err("a 2^40-byte block cannot be read")
            .to_string(),
    };
    assert!(start.elapsed() < std::time::Duration::from_secs(1));
    assert!(
        err.contains("index.parquet") || err.contains(".shard"),
        "{err}"
    );
}
