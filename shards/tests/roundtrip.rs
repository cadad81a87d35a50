//! A synthetic shard set written and read back: episodes with known pixels and signals (H.264
//! cameras, native frames at twice the target rate, one episode with wrist views), small clip
//! geometry and canvas. Checks window contents against the inputs, byte-identical output for 1
//! and 2 threads, exact resume of the prefetching reader, rank slices, and that `verify` names a
//! corrupted or truncated shard. Both frame codecs.

use std::path::{Path, PathBuf};
use std::sync::Arc;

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
use wamdata_shards::{
    ReaderConfig, RemainderPolicy, ShardConfig, ShardSet, WindowReader, WriteInputs, verify,
    write_shard_set,
};

const GEOMETRY: ClipGeometry = ClipGeometry {
    frames: 4,
    video_stride: 2,
    window_stride: 1,
    action_horizon: 3,
    action_stride: 2,
};

/// The grey level of native frame `i` of camera `cam` of episode `e`.
fn level(e: usize, cam: usize, i: u64) -> u8 {
    (30 + (i * 5 + e as u64 * 40 + cam as u64 * 70) % 180) as u8
}

fn action(e: usize, k: u64, slot: usize) -> f32 {
    e as f32 * 100.0 + k as f32 + slot as f32 * 0.01
}

struct Fixture {
    _dir: tempfile::TempDir,
    episodes_dir: PathBuf,
    plan: Vec<PlanRecord>,
    episodes: Vec<EpisodeRecord>,
}

fn video(path: &Path, e: usize, cam: usize, frames: u64) {
    let (w, h) = (64u32, 48u32);
    let mut cfg = EncodeConfig::new(VideoCodec::H264, w, h, 30);
    cfg.crf = 10;
    let mut v = VideoWriter::create(path, &cfg).unwrap();
    for i in 0..frames {
        v.push_rgb(&vec![level(e, cam, i); (w * h * 3) as usize])
            .unwrap();
    }
    v.finish().unwrap();
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("episodes");
    std::fs::create_dir_all(root.join("signals")).unwrap();
    let specs = [
        ("alpha", 40u64, false, vec![(0u64, 30u64), (32, 40)]),
        ("alpha", 25, true, vec![(0, 25)]),
        ("beta", 30, false, vec![(2, 30)]),
    ];
    let (mut plan, mut episodes) = (Vec::new(), Vec::new());
    for (e, (source, n, wrists, segs)) in specs.iter().enumerate() {
        let id = EpisodeId::derive(source, &format!("ep{e}")).unwrap();
        let native = 2 * n;
        let mut cameras = Vec::new();
        let roles: &[CameraRole] = if *wrists {
            &[CameraRole::Head, CameraRole::RightWrist]
        } else {
            &[CameraRole::Head]
        };
        for (c, role) in roles.iter().enumerate() {
            let path = root.join(format!("{id}-{c}.mp4"));
            video(&path, e, c, native);
            cameras.push(CameraRef {
                role: *role,
                name: format!("cam{c}"),
                uri: path.display().to_string(),
                stream: StreamRef::Video { stream_index: 0 },
                codec: "h264".into(),
                width: 64,
                height: 48,
                num_frames: native,
                start_s: 0.0,
                end_s: native as f64 / 30.0,
            });
        }
        let mut t = SignalTable {
            episode_id: id.clone(),
            timestamps_s: (0..*n).map(|k| k as f64 / 15.0).collect(),
            native_index: (0..*n).map(|k| 2 * k).collect(),
            native_time_s: (0..*n).map(|k| k as f64 / 15.0).collect(),
            action: Vec::new(),
            action_mask: Vec::new(),
            state: Vec::new(),
            state_mask: Vec::new(),
            native: Vec::new(),
        };
        for k in 0..*n {
            let mut a = [0f32; ACTION_DIM];
            let mut m = SlotMask::EMPTY;
            for slot in [34usize, 35, 36, 43] {
                a[slot] = action(e, k, slot);
                m.set(slot);
            }
            t.action.push(a);
            t.action_mask.push(m);
            let mut s = [0f32; ACTION_DIM];
            s[34] = -action(e, k, 34);
            let mut sm = SlotMask::EMPTY;
            sm.set(34);
            t.state.push(s);
            t.state_mask.push(sm);
        }
        let rel = format!("signals/{id}.parquet");
        std::fs::write(root.join(&rel), write_signals(&t, &rel).unwrap()).unwrap();
        episodes.push(EpisodeRecord {
            episode_id: id.clone(),
            native_id: format!("ep{e}"),
            source: source.to_string(),
            sub_dataset: format!("{source}_sub"),
            embodiment: "bot".into(),
            source_type: SourceType::Real,
            native_fps: 30.0,
            target_fps: 15.0,
            num_frames: native,
            num_target_frames: *n,
            duration_s: native as f64 / 30.0,
            language: format!("task {e}"),
            cameras,
            signals_uri: rel,
            native_signal_uri: String::new(),
            native_fields: vec![],
            index_map_id: "test".into(),
            frame: "base".into(),
        });
        plan.push(PlanRecord {
            episode_id: id,
            source: source.to_string(),
            source_type: SourceType::Real,
            sub_dataset: format!("{source}_sub"),
            embodiment: "bot".into(),
            target_fps: 15.0,
            segments: segs
                .iter()
                .map(|&(start, end)| PlanSegment {
                    start,
                    end,
                    windows: GEOMETRY.windows_in(end - start),
                })
                .collect(),
        });
    }
    Fixture {
        episodes_dir: root,
        plan,
        episodes,
        _dir: dir,
    }
}

fn config(codec: FrameCodecConfig) -> ShardConfig {
    ShardConfig {
        max_shard_bytes: 8192,
        frame_codec: codec,
        canvas: CanvasConfig {
            width: 96,
            height: 80,
            head_height: 48,
            ..CanvasConfig::default()
        },
        ..ShardConfig::default()
    }
}

fn write(f: &Fixture, cfg: &ShardConfig, out: &Path, threads: usize) {
    let loc = Location::parse(f.episodes_dir.to_str().unwrap()).unwrap();
    let inputs = WriteInputs {
        plan: &f.plan,
        geometry: GEOMETRY,
        episodes: &f.episodes,
        episodes_dir: &loc,
        index_maps: None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| write_shard_set(&inputs, cfg, out, &NoProgress).unwrap());
}

fn tree(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(root).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn check_codec(codec: FrameCodecConfig) {
    let f = fixture();
    let cfg = config(codec);
    let out = tempfile::tempdir().unwrap();
    let (a, b) = (out.path().join("a"), out.path().join("b"));
    write(&f, &cfg, &a, 1);
    write(&f, &cfg, &b, 2);
    assert_eq!(tree(&a), tree(&b), "1 and 2 threads give the same bytes");

    let set = Arc::new(ShardSet::open(&a).unwrap());
    let idx = set.index();
    // Segments: ep0 [0,30) and [32,40) (8 frames < span 7? span = 7, so 2 windows), ep1 [0,25),
    // ep2 [2,30); windows_in(len) = len - 6.
    let want_windows: u64 = [30u64, 8, 25, 28].iter().map(|l| l - 6).sum();
    assert_eq!(idx.n_windows, want_windows);
    assert!(idx.shards.len() >= 3, "small max_shard_bytes splits alpha");
    assert!(
        idx.shards
            .iter()
            .all(|s| s.source == "alpha" || s.source == "beta")
    );
    // Statistics cover exactly the frames written.
    let st = idx.stats.iter().find(|s| s.source == "beta").unwrap();
    assert_eq!(st.n_frames, 28);
    let s34 = st.action.iter().find(|s| s.slot == 34).unwrap();
    assert_eq!(s34.count, 28);
    assert_eq!(s34.min, f64::from(action(2, 2, 34)));
    assert_eq!(s34.max, f64::from(action(2, 29, 34)));
    assert_eq!(st.action.len(), 4);
    assert_eq!(st.state.len(), 1);

    // Every window, in the order, through the prefetching reader.
    let rc = ReaderConfig {
        seed: 7,
        threads: 3,
        prefetch: 2,
        ..ReaderConfig::default()
    };
    let all: Vec<_> = WindowReader::new(set.clone(), rc)
        .unwrap()
        .map(|s| s.unwrap())
        .collect();
    assert_eq!(all.len() as u64, want_windows);
    assert!(all.iter().enumerate().all(|(i, s)| s.index == i as u64));
    for s in &all {
        let w = &s.window;
        let p = &w.provenance;
        let e: usize = f
            .episodes
            .iter()
            .position(|r| r.episode_id.as_str() == p.episode_id)
            .unwrap();
        assert_eq!(w.language, format!("task {e}"));
        assert_eq!((w.n_frames, w.height, w.width), (4, 80, 96));
        assert_eq!(w.frames.len(), 4 * 80 * 96 * 3);
        for i in 0..4u64 {
            let k = p.start + i * 2;
            let frame = &w.frames[(i as usize) * 80 * 96 * 3..(i as usize + 1) * 80 * 96 * 3];
            // The head view's centre pixel shows native frame 2k of camera 0.
            let px = frame[(20 * 96 + 48) * 3] as i32;
            let want = i32::from(level(e, 0, 2 * k));
            assert!((px - want).abs() <= 6, "ep {e} frame {k}: {px} vs {want}");
            if e == 1 {
                // head_wrists: the right wrist in the bottom-right, the left half black.
                let rw = frame[(70 * 96 + 80) * 3] as i32;
                assert!((rw - i32::from(level(e, 1, 2 * k))).abs() <= 6);
                assert!(
                    frame[(70 * 96 + 10) * 3] <= 4,
                    "missing left wrist is black"
                );
            }
        }
        for h in 0..3u64 {
            let k = p.start + h * 2;
            let row = &w.actions[h as usize * ACTION_DIM..(h as usize + 1) * ACTION_DIM];
            assert_eq!(row[35], action(e, k, 35));
            assert_eq!(row[0], 0.0);
            assert_eq!(w.action_mask[h as usize * ACTION_DIM + 43], 1);
            assert_eq!(w.action_mask[h as usize * ACTION_DIM + 44], 0);
        }
        assert_eq!(w.state[34], -action(e, p.start, 34));
        assert_eq!(w.state_mask.iter().map(|&m| u32::from(m)).sum::<u32>(), 1);
    }

    // Exact resume: the rest of the sequence from a position taken mid-epoch.
    let mut r = WindowReader::new(set.clone(), rc).unwrap();
    for _ in 0..11 {
        r.next().unwrap().unwrap();
    }
    let pos = r.position();
    drop(r);
    let pos: wamdata_shards::Position =
        serde_json::from_str(&serde_json::to_string(&pos).unwrap()).unwrap();
    let rest: Vec<_> = WindowReader::resume(set.clone(), ReaderConfig { threads: 1, ..rc }, &pos)
        .unwrap()
        .map(|s| s.unwrap())
        .collect();
    assert_eq!(rest, all[11..].to_vec());
    // Another seed's position is refused.
    assert!(WindowReader::resume(set.clone(), ReaderConfig { seed: 8, ..rc }, &pos).is_err());

    // Rank slices tile the epoch.
    let mut tiled = Vec::new();
    for rank in 0..3 {
        let cfg = ReaderConfig {
            rank: Some((rank, 3, RemainderPolicy::Uneven)),
            ..rc
        };
        tiled.extend(
            WindowReader::new(set.clone(), cfg)
                .unwrap()
                .map(|s| s.unwrap().index),
        );
    }
    assert_eq!(tiled, (0..want_windows).collect::<Vec<_>>());

    // verify: sound, then a flipped byte and a truncation name their shard.
    let rep = verify(&a, Some((7, 0, 16, 2))).unwrap();
    assert!(rep.ok(), "{rep:?}");
    assert_eq!(rep.order.as_ref().unwrap().check.n_visited, want_windows);
    let shard = a.join(&idx.shards[1].file);
    let mut bytes = std::fs::read(&shard).unwrap();
    bytes[100] ^= 0x40;
    std::fs::write(&shard, &bytes).unwrap();
    let rep = verify(&a, None).unwrap();
    assert!(!rep.ok());
    assert_eq!(rep.problems.len(), 1);
    assert_eq!(rep.problems[0].file, idx.shards[1].file);
    assert!(
        rep.problems[0].message.contains("checksum mismatch"),
        "{:?}",
        rep.problems
    );
    let shard2 = a.join(&idx.shards[2].file);
    let len = std::fs::metadata(&shard2).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&shard2)
        .unwrap()
        .set_len(len - 1)
        .unwrap();
    let rep = verify(&a, Some((7, 0, 16, 1))).unwrap();
    assert_eq!(rep.problems.len(), 2);
    assert!(
        rep.problems[1].message.contains("truncated"),
        "{:?}",
        rep.problems
    );
    assert!(rep.order.is_none(), "no order check on a damaged set");
}

#[test]
fn h264_shard_set_round_trips() {
    check_codec(FrameCodecConfig::H264 {
        crf: 12,
        preset: "veryfast".into(),
        gop: 3,
    });
}

#[test]
fn jpeg_shard_set_round_trips() {
    check_codec(FrameCodecConfig::Jpeg { quality: 95 });
}

/// A write that fails part-way (here: the last episode's video is gone) leaves the earlier set in the directory whole and no temporary file; temporary
/// shards a killed write left are swept by the next write.
#[test]
fn a_failed_rewrite_leaves_the_earlier_set_whole_and_no_temporary_file() {
    let mut f = fixture();
    let cfg = config(FrameCodecConfig::Jpeg { quality: 90 });
    let out = tempfile::tempdir().unwrap();
    let a = out.path().join("a");
    write(&f, &cfg, &a, 1);
    let before = tree(&a);
    assert!(verify(&a, None).unwrap().problems.is_empty());

    // a stale temporary shard of a killed write
    std::fs::write(a.join("shards/.shard-00042.bin.tmp"), b"torn").unwrap();
    let last = f.episodes.len() - 1;
    let gone = PathBuf::from(&f.episodes[last].cameras[0].uri);
    std::fs::remove_file(&gone).unwrap();
    let loc = Location::parse(f.episodes_dir.to_str().unwrap()).unwrap();
    let inputs = WriteInputs {
        plan: &f.plan,
        geometry: GEOMETRY,
        episodes: &f.episodes,
        episodes_dir: &loc,
        index_maps: None,
    };
    let e = write_shard_set(&inputs, &cfg, &a, &NoProgress)
        .expect_err("a missing video fails the write");
    assert!(e.to_string().contains(&*gone.to_string_lossy()), "{e}");
    let after = tree(&a);
    assert_eq!(
        after.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
        before.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
        "no temporary shard is left, the stale one included"
    );
    assert!(after == before, "the earlier set is byte-identical");
    assert!(verify(&a, None).unwrap().problems.is_empty());

    // dropping the failing episode from the plan, the rewrite succeeds and publishes a new set
    let id = f.episodes[last].episode_id.clone();
    f.plan.retain(|p| p.episode_id != id);
    write(&f, &cfg, &a, 2);
    assert!(verify(&a, None).unwrap().problems.is_empty());
    assert!(tree(&a).iter().all(|(p, _)| !p.contains(".tmp")));
}

/// With the episode manifest's index-map catalog, `index.json` records each dataset's map (what
/// `wamdata predict` inverts); an id the catalog lacks is an error naming the episode.
#[test]
fn the_index_records_each_datasets_index_map() {
    use wamdata_manifests::index_map::{IndexMapCatalog, IndexMapConfig};
    let f = fixture();
    let cfg = config(FrameCodecConfig::Jpeg { quality: 90 });
    let out = tempfile::tempdir().unwrap();
    let loc = Location::parse(f.episodes_dir.to_str().unwrap()).unwrap();
    let map = IndexMapConfig::from_toml_str(
        "id = \"test\"\nframe = \"base\"\n[[action]]\nfield = \"a\"\ncomponents = [0, 1, 2]\nto = \"right.position\"\n",
    )
    .unwrap();
    let mut catalog = IndexMapCatalog::new();
    catalog.insert(&map).unwrap();
    let inputs = WriteInputs {
        plan: &f.plan,
        geometry: GEOMETRY,
        episodes: &f.episodes,
        episodes_dir: &loc,
        index_maps: Some(&catalog),
    };
    let a = out.path().join("a");
    write_shard_set(&inputs, &cfg, &a, &NoProgress).unwrap();
    let set = ShardSet::open(&a).unwrap();
    let got: Vec<(String, String, String)> = set
        .index()
        .index_maps
        .iter()
        .map(|d| {
            (
                d.source.clone(),
                d.sub_dataset.clone(),
                d.index_map.id.clone(),
            )
        })
        .collect();
    let mut want: Vec<(String, String, String)> = f
        .episodes
        .iter()
        .filter(|e| f.plan.iter().any(|p| p.episode_id == e.episode_id))
        .map(|e| (e.source.clone(), e.sub_dataset.clone(), "test".to_string()))
        .collect();
    want.sort();
    want.dedup();
    assert_eq!(got, want);
    assert_eq!(set.index().index_maps[0].index_map, map);

    let empty = IndexMapCatalog::new();
    let inputs = WriteInputs {
        index_maps: Some(&empty),
        ..inputs
    };
    let e = write_shard_set(&inputs, &cfg, &out.path().join("b"), &NoProgress)
        .expect_err("an undeclared map id is refused");
    assert!(e.to_string().contains("index_map_id 'test'"), "{e}");
}
