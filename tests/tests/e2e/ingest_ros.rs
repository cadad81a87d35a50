//! `wamdata ingest` of ROS bags end to end: robot logs written by the Python `rosbags` writer
//! (`tests/py/write_robot_bags.py`: CompressedImage JPEG 15 Hz, JointState 50 Hz, PoseStamped
//! 30 Hz, TFMessage 20 Hz, a String instruction) as a ROS1 bag, a ROS2 MCAP bag and a ROS2
//! sqlite3 bag, with a sources.toml written here. The slots are checked numerically against the
//! values the writer reports (the quaternion as the right arm's 6D, the gripper closure and its
//! flip, reserved joints, exact masks, native indices from the timestamps); a truncated bag and a
//! bag without a mapped topic are rejects with their reason codes while the others ingest; a
//! tight skew bound masks exactly the frames without a near sample (or rejects past the missing
//! fraction); a split topic cuts a bag into episodes; and `wamdata curate` reads the bag images.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use wamdata_manifests::Reason;
use wamdata_manifests::episode::{CameraRole, EpisodeRecord, StreamRef, read_episodes};
use wamdata_manifests::metrics::read_metrics;
use wamdata_manifests::rejects::{RejectRecord, read_rejects};
use wamdata_manifests::signals::{SignalTable, read_signals};
use wamdata_tests::{run_python, wamdata_ok};

const HEAD: &str = "/camera/head/compressed";
const SECONDS: &str = "2";

struct Out {
    dir: PathBuf,
    episodes: Vec<EpisodeRecord>,
    rejects: Vec<RejectRecord>,
}

impl Out {
    fn episode(&self, source: &str, native_id: &str) -> &EpisodeRecord {
        self.episodes
            .iter()
            .find(|e| e.source == source && e.native_id == native_id)
            .unwrap_or_else(|| {
                panic!(
                    "{source} {native_id} is not in episodes.parquet (rejects: {:?})",
                    self.rejects
                )
            })
    }
    fn reject(&self, source: &str, native_id: &str) -> &RejectRecord {
        self.rejects
            .iter()
            .find(|r| r.source == source && r.native_id == native_id)
            .unwrap_or_else(|| panic!("{source} {native_id} is not in rejects.parquet"))
    }
    fn signals(&self, e: &EpisodeRecord) -> SignalTable {
        let p = self.dir.join(&e.signals_uri);
        read_signals(
            Bytes::from(std::fs::read(&p).unwrap()),
            &p.display().to_string(),
        )
        .unwrap()
    }
}

/// `wamdata ingest`, accepting sources that keep nothing (`lab_strict` rejects every bag on
/// purpose; the tests check every source's episodes and rejects themselves).
fn ingest(config: &Path, out: &Path) -> Out {
    wamdata_ok(&[
        "--quiet",
        "ingest",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--allow-empty",
    ]);
    let read = |f: &str| Bytes::from(std::fs::read(out.join(f)).unwrap());
    Out {
        dir: out.to_path_buf(),
        episodes: read_episodes(read("episodes.parquet"), "episodes.parquet").unwrap(),
        rejects: read_rejects(read("rejects.parquet"), "rejects.parquet").unwrap(),
    }
}

/// Three distinct 32×24 JPEGs (the camera cycles through them).
fn jpegs(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for k in 0..3u32 {
        let px: Vec<u8> = (0..32 * 24 * 3)
            .map(|i: u32| ((i * (k + 3)) % 251) as u8)
            .collect();
        let j = wamdata_media::jpeg::encode_jpeg(&px, 32, 24, 85).unwrap();
        std::fs::write(dir.join(format!("{k}.jpg")), j).unwrap();
    }
}

/// The values the writer reports, by topic: `(stamp_ns, values)` per message.
type Written = BTreeMap<String, Vec<(i64, serde_json::Value)>>;

fn write_bag(out: &Path, format: &str, jpeg_dir: &Path, extra: &[&str]) -> Written {
    write_bag_for(out, format, SECONDS, jpeg_dir, extra)
}

fn write_bag_for(
    out: &Path,
    format: &str,
    seconds: &str,
    jpeg_dir: &Path,
    extra: &[&str],
) -> Written {
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let mut args = vec![
        out.to_str().unwrap(),
        format,
        seconds,
        jpeg_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let json: serde_json::Value =
        serde_json::from_str(&run_python("write_robot_bags.py", &args)).unwrap();
    let mut w = Written::new();
    for (topic, msgs) in json["topics"].as_object().unwrap() {
        w.insert(
            topic.clone(),
            msgs.as_array()
                .unwrap()
                .iter()
                .map(|m| {
                    let t = m
                        .get("stamp_ns")
                        .or(m.get("log_ns"))
                        .and_then(|v| v.as_i64())
                        .unwrap();
                    (t, m["values"].clone())
                })
                .collect(),
        );
    }
    w
}

/// The message of `topic` nearest to `t` (ties to the earlier), with its distance.
fn nearest<'a>(w: &'a Written, topic: &str, t: i64) -> (&'a serde_json::Value, u64) {
    let (s, v) = w[topic]
        .iter()
        .min_by_key(|(s, _)| (s.abs_diff(t), *s))
        .unwrap();
    (v, s.abs_diff(t))
}

/// The JointState's positions in the order of `names` (the order the source config declares).
fn by_name(js: &serde_json::Value, names: &[&str]) -> Vec<f64> {
    let written: Vec<&str> = js["name"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    let pos = f64s(&js["position"]);
    names
        .iter()
        .map(|n| pos[written.iter().position(|w| w == n).unwrap()])
        .collect()
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Column-major 6D (first two columns of R) of a quaternion xyzw, written out here
/// independently of the rotation module.
fn rot6_xyzw(q: &[f64]) -> [f64; 6] {
    let n = (q.iter().map(|x| x * x).sum::<f64>()).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + w * z),
        2.0 * (x * z - w * y),
        2.0 * (x * y - w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z + w * x),
    ]
}

fn close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (f64::from(*g) - w).abs() < 1e-5,
            "{what}: {got:?} vs {want:?}"
        );
    }
}

/// The index map every source here uses: state = /ee_pose (right position + rotation), the
/// finger joint as the right gripper (0 open … 0.04 closed), j1/j2 as reserved 0/1; action =
/// the tf base_link → tool0 pose and the finger declared as an opening (flip).
const INDEX_MAP: &str = r#"
[source.index_map]
id = "lab.test.v1"
frame = "base_link"
reserved = [{ slot = 0, name = "j1", unit = "rad" }, { slot = 1, name = "j2", unit = "rad" }]

[[source.index_map.state]]
field = "/ee_pose/position"
to = "right.position"

[[source.index_map.state]]
field = "/ee_pose/orientation"
to = "right.rotation"
convert = { kind = "quaternion", order = "xyzw" }

[[source.index_map.state]]
field = "/joint_states/position"
components = [2]
to = "right.gripper"
convert = { kind = "gripper", min = 0.0, max = 0.04 }

[[source.index_map.state]]
field = "/joint_states/position"
components = [0, 1]
to = "reserved"
offset = 0

[[source.index_map.action]]
field = "tool/position"
to = "right.position"

[[source.index_map.action]]
field = "tool/orientation"
to = "right.rotation"
convert = { kind = "quaternion", order = "xyzw" }

[[source.index_map.action]]
field = "/joint_states/position"
components = [2]
to = "right.gripper"
convert = { kind = "gripper", min = 0.0, max = 0.04, flip = true }
"#;

fn source(name: &str, root: &str, extra: &str) -> String {
    source_at(name, root, 10, extra)
}

fn source_at(name: &str, root: &str, target_fps: u32, extra: &str) -> String {
    format!(
        r#"
[[source]]
name = "{name}"
kind = "rosbag"
type = "real"
root = "{root}"
target_fps = {target_fps}
frame = "base_link"
sub_dataset = "dataset"
embodiment = "test_arm"
cameras = {{ head = "{HEAD}" }}
language = {{ topic = "/instruction" }}
{extra}

[[source.signal]]
topic = "/joint_states"
joints = ["j1", "j2", "finger"]

[[source.signal]]
topic = "/ee_pose"

[[source.signal]]
topic = "/tf"
parent = "base_link"
child = "tool0"
name = "tool"
{INDEX_MAP}"#
    )
}

struct Fixture {
    _tmp: tempfile::TempDir,
    out: Out,
    /// By native id of the `lab` source.
    written: BTreeMap<String, Written>,
}

fn fixture() -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let jd = root.join("jpegs");
    jpegs(&jd);
    let mut written = BTreeMap::new();
    written.insert(
        "ros1/run1.bag".to_string(),
        write_bag(&root.join("bags/ros1/run1.bag"), "ros1", &jd, &[]),
    );
    written.insert(
        "ros2/run2".to_string(),
        write_bag(&root.join("bags/ros2/run2"), "mcap", &jd, &[]),
    );
    written.insert(
        "ros2/run3".to_string(),
        write_bag(&root.join("bags/ros2/run3"), "sqlite3", &jd, &[]),
    );
    // a bag without the pose topic, and a truncated one
    write_bag(
        &root.join("bags/bad/no_pose.bag"),
        "ros1",
        &jd,
        &["--omit", "/ee_pose"],
    );
    let full = root.join("full.bag");
    write_bag(&full, "ros1", &jd, &[]);
    let bytes = std::fs::read(&full).unwrap();
    std::fs::write(
        root.join("bags/bad/truncated.bag"),
        &bytes[..bytes.len() / 2],
    )
    .unwrap();
    // the same ROS1 bag under tight skew bounds, and a split MCAP bag
    std::fs::create_dir_all(root.join("strict")).unwrap();
    std::fs::copy(
        root.join("bags/ros1/run1.bag"),
        root.join("strict/run1.bag"),
    )
    .unwrap();
    written.insert(
        "split".to_string(),
        write_bag(&root.join("split/run4"), "mcap", &jd, &["--split"]),
    );
    let config = [
        source("lab", "bags", ""),
        source(
            "lab_masked",
            "strict",
            "max_skew_s = 0.015\nmax_missing_fraction = 0.7",
        ),
        source("lab_strict", "strict", "max_skew_s = 0.015"),
        source(
            "lab_split",
            "split",
            "split = { topic = \"/episode_start\" }",
        ),
    ]
    .concat();
    std::fs::write(root.join("sources.toml"), config).unwrap();
    let out = ingest(&root.join("sources.toml"), &root.join("out"));
    Fixture {
        _tmp: tmp,
        out,
        written,
    }
}

/// Checks one episode's slots against the written values at 10 fps. `clock` is the head
/// camera's messages in the episode (stamps, ns); `skew_ns` the bound above which tf-fed slots
/// are masked.
fn check_episode(e: &EpisodeRecord, s: &SignalTable, w: &Written, clock: &[i64], skew_ns: u64) {
    let n = clock.len();
    let dur = (clock[n - 1] - clock[0]) as f64 / 1e9;
    // the target grid from the timestamps: k / 10 up to the last native time
    let expect_target = (dur * 10.0 + 1e-9).floor() as usize + 1;
    let grid = Grid {
        fps: 10.0,
        frames: expect_target,
        native_fps: (n - 1) as f64 / dur,
    };
    check_clocked(e, s, w, clock, skew_ns, &grid);
}

/// The target grid an episode must have.
struct Grid {
    fps: f64,
    frames: usize,
    native_fps: f64,
}

/// Checks one episode's slots against the written values. `clock` is its native frames'
/// times (ns: the clock camera's or signal's stamps, or a rate clock's ticks); each target
/// frame `k` at `clock[0] + k / fps` takes the nearest native frame, whose slots hold the
/// messages nearest to that frame's time; `skew_ns` the bound above which tf-fed slots are
/// masked.
fn check_clocked(
    e: &EpisodeRecord,
    s: &SignalTable,
    w: &Written,
    clock: &[i64],
    skew_ns: u64,
    grid: &Grid,
) {
    let what = &e.native_id;
    let n = clock.len();
    assert_eq!(e.num_frames, n as u64, "{what}");
    assert!(
        (e.native_fps - grid.native_fps).abs() < 1e-9,
        "{what}: {} vs {}",
        e.native_fps,
        grid.native_fps
    );
    assert_eq!(s.len(), grid.frames, "{what}");
    assert_eq!(e.num_target_frames, grid.frames as u64);
    assert!((e.duration_s - grid.frames as f64 / grid.fps).abs() < 1e-9);
    assert_eq!(e.language, "pick up the red cup");
    assert_eq!(e.embodiment, "test_arm");
    let mut state_mask: Vec<usize> = (34..44).collect();
    state_mask.extend([68, 69]);
    for k in 0..s.len() {
        let t = clock[0] + (k as f64 * 1e9 / grid.fps).round() as i64;
        // nearest native frame, ties (within 1 ns of rounding) to the earlier
        let best = clock.iter().map(|c| c.abs_diff(t)).min().unwrap();
        let i = (0..n).find(|&i| clock[i].abs_diff(t) <= best + 1).unwrap();
        assert_eq!(s.native_index[k] as usize, i, "{what} frame {k}");
        // a native time within 1 ns of a grid time is snapped onto it
        assert!((s.native_time_s[k] - (clock[i] - clock[0]) as f64 / 1e9).abs() < 2e-9);
        let tick = clock[i];
        // state: the pose at the tick, the gripper closure, the reserved joints
        let (pose, _) = nearest(w, "/ee_pose", tick);
        let (js, _) = nearest(w, "/joint_states", tick);
        // the writer's joint order is its own; the source config names them j1, j2, finger
        let jp = by_name(js, &["j1", "j2", "finger"]);
        close(&s.state[k][34..37], &f64s(&pose["position"]), what);
        close(
            &s.state[k][37..43],
            &rot6_xyzw(&f64s(&pose["orientation"])),
            what,
        );
        close(&s.state[k][43..44], &[jp[2] / 0.04], what);
        close(&s.state[k][68..70], &jp[..2], what);
        assert_eq!(
            s.state_mask[k].indices().collect::<Vec<_>>(),
            state_mask,
            "{what}"
        );
        // action: the tf pose, the finger flipped
        let (tf, d) = nearest(w, "/tf", tick);
        let mut amask: Vec<usize> = Vec::new();
        if d <= skew_ns {
            close(&s.action[k][34..37], &f64s(&tf["position"]), what);
            close(
                &s.action[k][37..43],
                &rot6_xyzw(&f64s(&tf["orientation"])),
                what,
            );
            amask.extend(34..43);
        } else {
            assert!(s.action[k][34..43].iter().all(|&v| v == 0.0), "{what}");
        }
        close(&s.action[k][43..44], &[1.0 - jp[2] / 0.04], what);
        amask.push(43);
        assert_eq!(
            s.action_mask[k].indices().collect::<Vec<_>>(),
            amask,
            "{what} frame {k}"
        );
    }
    // native fields: the mapped topics' fields and their skews
    for f in [
        "/ee_pose/orientation",
        "/ee_pose/position",
        "/ee_pose/skew_s",
        "/joint_states/position",
        "/joint_states/velocity",
        "/joint_states/skew_s",
        "tool/orientation",
        "tool/position",
        "tool/skew_s",
    ] {
        assert!(e.native_fields.iter().any(|x| x == f), "{what}: {f}");
    }
}

fn head_stamps(w: &Written) -> Vec<i64> {
    w[HEAD].iter().map(|(t, _)| *t).collect()
}

#[test]
fn robot_bags_ingest_with_their_slots_rejects_masks_splits_and_curate_reads_the_images() {
    let fx = fixture();
    let out = &fx.out;
    // ROS1, MCAP and sqlite3: the same log, the same slots
    for (id, container) in [
        ("ros1/run1.bag", "rosbag1"),
        ("ros2/run2", "mcap"),
        ("ros2/run3", "sqlite3"),
    ] {
        let e = out.episode("lab", id);
        let w = &fx.written[id];
        let clock = head_stamps(w);
        assert_eq!(clock.len(), 30, "2 s at 15 Hz");
        check_episode(e, &out.signals(e), w, &clock, u64::MAX);
        assert_eq!(e.sub_dataset, id.rsplit_once('/').unwrap().0);
        assert_eq!(e.cameras.len(), 1);
        let c = &e.cameras[0];
        assert_eq!(c.role, CameraRole::Head);
        assert_eq!((c.width, c.height, c.codec.as_str()), (32, 24, "jpeg"));
        assert_eq!(c.num_frames, 30);
        assert_eq!(
            c.stream,
            StreamRef::ImageSequence {
                container: container.into(),
                record_index: 0,
                byte_offset: 0,
                byte_len: 0,
                feature: HEAD.into(),
            }
        );
        // the interval holds exactly the episode's images (log time = stamp + 2 ms)
        let logs: Vec<f64> = clock.iter().map(|t| (t + 2_000_000) as f64 / 1e9).collect();
        assert!(c.start_s < logs[0] && c.end_s > logs[29], "{c:?}");
        assert!(c.start_s > logs[0] - 0.0011 && c.end_s < logs[29] + 0.0011);
        assert!(Path::new(&c.uri).ends_with(id));
    }
    // rejects: a truncated bag and one without the pose topic
    let r = out.reject("lab", "bad/truncated.bag");
    assert_eq!(r.reason, Reason::TruncatedFile, "{r:?}");
    assert!(r.file.ends_with("truncated.bag"), "{r:?}");
    let r = out.reject("lab", "bad/no_pose.bag");
    assert_eq!(r.reason, Reason::MissingField, "{r:?}");
    assert_eq!(r.field, "/ee_pose", "{r:?}");
    assert!(
        r.message.contains("/joint_states"),
        "names the bag's topics: {r:?}"
    );
    // a 15 ms bound: tf samples (20 Hz) lie 0 or 16.7 ms from the 15 Hz ticks
    let e = out.episode("lab_masked", "run1.bag");
    let w = &fx.written["ros1/run1.bag"];
    let s = out.signals(e);
    check_episode(e, &s, w, &head_stamps(w), 15_000_000);
    let masked = (0..s.len()).filter(|&k| !s.action_mask[k].get(34)).count();
    assert!(masked > 0 && masked < s.len(), "{masked} of {}", s.len());
    let r = out.reject("lab_strict", "run1.bag");
    assert_eq!(r.reason, Reason::MissingField, "{r:?}");
    assert_eq!(r.field, "/tf");
    assert!(r.message.contains("66.7 %"), "{r:?}");
    // the split bag: markers at 0 and 1 s → two episodes of 15 frames
    let w = &fx.written["split"];
    let clock = head_stamps(w);
    let half = 1_700_000_001_000_000_000i64;
    for (k, part) in [(0, &clock[..15]), (1, &clock[15..])] {
        assert!(part.iter().all(|&t| (t + 2_000_000 < half) == (k == 0)));
        let e = out.episode("lab_split", &format!("run4#{k}"));
        check_episode(e, &out.signals(e), w, part, u64::MAX);
        assert_eq!(e.cameras[0].num_frames, 15);
    }
    assert_eq!(out.episodes.len(), 3 + 1 + 2);
    assert_eq!(out.rejects.len(), 3);

    // curate reads the bag images: one metric row per image
    let cur = fx.out.dir.parent().unwrap().join("curated");
    wamdata_ok(&[
        "--quiet",
        "curate",
        "--in",
        out.dir.to_str().unwrap(),
        "--out",
        cur.to_str().unwrap(),
    ]);
    for e in &out.episodes {
        let dir = cur.join("metrics").join(e.episode_id.as_str());
        let files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|err| panic!("{}: {err}", dir.display()))
            .map(|x| x.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let m = read_metrics(
            Bytes::from(std::fs::read(&files[0]).unwrap()),
            &files[0].display().to_string(),
        )
        .unwrap();
        assert_eq!(m.failure, None, "{}", e.native_id);
        assert_eq!(
            m.frames.len() as u64,
            e.cameras[0].num_frames,
            "{}",
            e.native_id
        );
        assert_eq!(m.stream_size, (32, 24));
    }
}

/// A native column of the signal table, one value per target frame.
fn native_column<'a>(s: &'a SignalTable, name: &str) -> &'a [f32] {
    let c = s
        .native
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no native column {name}"));
    assert_eq!(c.width, 1, "{name}");
    &c.values
}

/// The index of the stamp in `times` nearest to `t`, ties to the earlier.
fn nearest_index(times: &[i64], t: i64) -> usize {
    (0..times.len())
        .min_by_key(|&i| (times[i].abs_diff(t), i))
        .unwrap()
}

/// The three frame clocks on a 5 s log with 30 Hz joint states, poses and transforms and a
/// 15 Hz camera, as a ROS1 bag and a ROS2 MCAP bag written by `rosbags`:
/// - clocked on `/joint_states` at 30 fps: 150 native and target frames over 5 s, each frame's
///   slots from the messages with the nearest stamps, and per frame the camera image with the
///   nearest stamp (75 images, their own count kept) in `<camera>/frame_index`;
/// - `clock = { rate_hz = 30 }`: 149 ticks over the camera's 4.933 s, not 75 ticks squeezed
///   into 2.47 s;
/// - the camera clock at 15 fps (the camera's rate): all 75 images on the grid (the last
///   one's stamp, 4 933 333 333 ns, is a third of a nanosecond short of 74 / 15 s).
#[test]
fn a_signal_topic_or_a_rate_clocks_a_bag_with_a_slower_camera() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let jd = root.join("jpegs");
    jpegs(&jd);
    let rates = ["--rates", "15,30,30,30"];
    let written: BTreeMap<&str, Written> = [
        (
            "ros1/run.bag",
            write_bag_for(&root.join("bags/ros1/run.bag"), "ros1", "5", &jd, &rates),
        ),
        (
            "ros2/run",
            write_bag_for(&root.join("bags/ros2/run"), "mcap", "5", &jd, &rates),
        ),
    ]
    .into();
    let config = [
        source_at(
            "js_clock",
            "bags",
            30,
            "clock = { topic = \"/joint_states\" }",
        ),
        source_at("rate_clock", "bags", 30, "clock = { rate_hz = 30 }"),
        source_at("camera_clock", "bags", 15, ""),
    ]
    .concat();
    std::fs::write(root.join("sources.toml"), config).unwrap();
    let out = ingest(&root.join("sources.toml"), &root.join("out"));
    assert!(out.rejects.is_empty(), "{:?}", out.rejects);
    assert_eq!(out.episodes.len(), 6);
    let frame_field = format!("{HEAD}/frame_index");
    let skew_field = format!("{HEAD}/skew_s");
    for (id, w) in &written {
        let cam = head_stamps(w);
        assert_eq!(cam.len(), 75, "5 s at 15 Hz");
        let js: Vec<i64> = w["/joint_states"].iter().map(|(t, _)| *t).collect();
        assert_eq!(js.len(), 150, "5 s at 30 Hz");
        assert_eq!(cam[74] - cam[0], 4_933_333_333);

        // clocked on the joint states: 150 frames at 30 fps, every message its own frame
        let e = out.episode("js_clock", id);
        let s = out.signals(e);
        let span = (js[149] - js[0]) as f64 / 1e9;
        let grid = Grid {
            fps: 30.0,
            frames: 150,
            native_fps: 149.0 / span,
        };
        check_clocked(e, &s, w, &js, u64::MAX, &grid);
        assert_eq!(s.native_index, (0..150).collect::<Vec<u64>>(), "{id}");
        assert!((e.duration_s - 5.0).abs() < 1e-9);
        // the camera keeps its own 75 images; each frame shows the one nearest in stamp
        let c = &e.cameras[0];
        assert_eq!(c.num_frames, 75, "{id}");
        let shown = native_column(&s, &frame_field);
        let skew = native_column(&s, &skew_field);
        let mut counts = [0usize; 75];
        for k in 0..150 {
            let j = nearest_index(&cam, js[k]);
            assert_eq!(shown[k], j as f32, "{id} frame {k}");
            let d = cam[j].abs_diff(js[k]) as f64 / 1e9;
            assert!((f64::from(skew[k]) - d).abs() < 1e-7, "{id} frame {k}");
            assert!(d < 0.034);
            counts[j] += 1;
        }
        assert!(
            counts.iter().all(|&c| c >= 1),
            "every image is shown: {counts:?}"
        );
        assert_eq!(counts.iter().sum::<usize>(), 150);
        assert!(e.native_fields.contains(&frame_field));

        // a 30 Hz rate clock over the camera's span: 149 ticks over 4.933 s
        let e = out.episode("rate_clock", id);
        let s = out.signals(e);
        let ticks: Vec<i64> = (0..149)
            .map(|k| cam[0] + (k as f64 * 1e9 / 30.0).round() as i64)
            .collect();
        assert_eq!(ticks[148], cam[74]);
        let grid = Grid {
            fps: 30.0,
            frames: 149,
            native_fps: 30.0,
        };
        check_clocked(e, &s, w, &ticks, u64::MAX, &grid);
        assert!(
            (s.timestamps_s[148] - 4.933_333_333).abs() < 1e-6,
            "real time kept"
        );
        assert!((e.duration_s - 149.0 / 30.0).abs() < 1e-9);
        assert_eq!(e.cameras[0].num_frames, 75);
        let shown = native_column(&s, &frame_field);
        for k in 0..149 {
            assert_eq!(
                shown[k],
                nearest_index(&cam, ticks[k]) as f32,
                "{id} tick {k}"
            );
        }

        // the camera clock at the camera's rate: every image on the grid, none repeated
        let e = out.episode("camera_clock", id);
        let s = out.signals(e);
        let grid = Grid {
            fps: 15.0,
            frames: 75,
            native_fps: 74.0 / 4.933_333_333,
        };
        check_clocked(e, &s, w, &cam, u64::MAX, &grid);
        assert_eq!(s.native_index, (0..75).collect::<Vec<u64>>(), "{id}");
        assert_eq!(e.cameras[0].num_frames, 75);
        assert!(
            !e.native_fields.contains(&frame_field),
            "a camera clock adds no field"
        );
    }
}

/// Downstream of a signal clock: two 6 s logs with 30 Hz joint states, poses and transforms and
/// a 15 Hz camera (90 images), clocked on `/joint_states` at 30 fps (180 frames). In the MCAP
/// bag the camera holds one picture over images 20 .. 48 (`write_robot_bags.py --hold 20,49`:
/// messages 21 .. 48 repeat the bytes of message 20, each at its own stamp).
/// - `wamdata curate` measures each camera's own 90 images (one metric row per image; the
///   held run is a run of exact repeats there) and puts the frozen run on exactly the target
///   frames whose `<camera>/frame_index` is in 20 .. 49 — not on target frames 20 .. 49; the
///   alignment check judges the image each frame shows by its recorded skew (half the camera's
///   own interval on every other frame is aligned), so the clean bag is not `signal.misaligned`.
/// - `wamdata mix` and `wamdata shard` of the clean bag: the shard writer reads image
///   `frame_index[k]` for target frame `k` (before, it stopped at "the image topic ends after
///   90 frames"), and `wamdata shard verify` passes.
#[test]
fn a_bag_clocked_on_its_joint_states_is_curated_and_sharded_on_the_images_it_shows() {
    use wamdata_manifests::curated::{CURATED_FILE, Outcome, read_curated};
    use wamdata_tests::wamdata;

    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let jd = root.join("jpegs");
    jpegs(&jd);
    let rates = ["--rates", "15,30,30,30"];
    let clean = write_bag_for(&root.join("bags/clean.bag"), "ros1", "6", &jd, &rates);
    let mut held_args = rates.to_vec();
    held_args.extend(["--hold", "20,49"]);
    let held = write_bag_for(&root.join("bags/held"), "mcap", "6", &jd, &held_args);
    // the writer holds the picture: images 20 .. 48 carry one JPEG, their neighbours others
    let jpeg = |w: &Written, i: usize| w[HEAD][i].1["jpeg"].as_u64().unwrap();
    assert!((20..49).all(|i| jpeg(&held, i) == jpeg(&held, 20)));
    assert!(jpeg(&held, 19) != jpeg(&held, 20) && jpeg(&held, 49) != jpeg(&held, 20));
    assert!((0..90).all(|i| jpeg(&clean, i) == i as u64 % 3));
    std::fs::write(
        root.join("sources.toml"),
        source_at(
            "js_clock",
            "bags",
            30,
            "clock = { topic = \"/joint_states\" }",
        ),
    )
    .unwrap();
    let out = ingest(&root.join("sources.toml"), &root.join("out"));
    assert!(out.rejects.is_empty(), "{:?}", out.rejects);
    let frame_field = format!("{HEAD}/frame_index");
    for (id, w) in [("clean.bag", &clean), ("held", &held)] {
        let e = out.episode("js_clock", id);
        assert_eq!(e.num_target_frames, 180, "{id}");
        assert_eq!(e.cameras[0].num_frames, 90, "{id}");
        // the table the test expects below: the image nearest each joint-state stamp
        let cam = head_stamps(w);
        let js: Vec<i64> = w["/joint_states"].iter().map(|(t, _)| *t).collect();
        let s = out.signals(e);
        let shown = native_column(&s, &frame_field);
        for k in 0..180 {
            assert_eq!(
                shown[k],
                nearest_index(&cam, js[k]) as f32,
                "{id} frame {k}"
            );
        }
    }

    // curate
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let cur = root.join("curated");
    wamdata_ok(&["--quiet", "curate", "--in", &s(&out.dir), "--out", &s(&cur)]);
    let rows = read_curated(
        Bytes::from(std::fs::read(cur.join(CURATED_FILE)).unwrap()),
        CURATED_FILE,
    )
    .unwrap();
    assert_eq!(rows.len(), 2);
    let row = |id: &str| {
        let e = out.episode("js_clock", id);
        rows.iter()
            .find(|r| r.episode_id == e.episode_id)
            .unwrap()
            .clone()
    };
    let evidence = |r: &wamdata_manifests::curated::CuratedRecord, name: &str| {
        r.evidence.iter().find(|x| x.name == name).map(|x| x.value)
    };
    // vision metrics: one row per image of the camera, 90, not one per target frame
    for id in ["clean.bag", "held"] {
        let e = out.episode("js_clock", id);
        let dir = cur.join("metrics").join(e.episode_id.as_str());
        let files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|x| x.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let m = read_metrics(
            Bytes::from(std::fs::read(&files[0]).unwrap()),
            &files[0].display().to_string(),
        )
        .unwrap();
        assert_eq!(m.frames.len(), 90, "{id}");
        assert_eq!(m.failure, None, "{id}");
    }
    // the held run: on the target frames that show images 20 .. 48
    let h = row("held");
    let e = out.episode("js_clock", "held");
    let shown = native_column(&out.signals(e), &frame_field).to_vec();
    let expect: Vec<u64> = (0..180u64)
        .filter(|&k| (20.0..49.0).contains(&shown[k as usize]))
        .collect();
    // 29 images at half the clock's rate: about 58 frames, from frame 39 or 40 on (image 20
    // lies at 1.333 s), one run
    assert!((48..=68).contains(&expect.len()), "{expect:?}");
    assert!(expect[0] == 39 || expect[0] == 40, "{expect:?}");
    assert!(expect.windows(2).all(|w| w[1] == w[0] + 1), "{expect:?}");
    let frozen: Vec<u64> = h
        .removed
        .iter()
        .filter(|r| matches!(r.reason, Reason::FrozenFrames | Reason::FrozenCamera))
        .inspect(|r| assert_eq!(r.camera.as_deref(), Some(HEAD), "{r:?}"))
        .flat_map(|r| r.range.start..r.range.end)
        .collect();
    assert_eq!(frozen, expect, "{h:?}");
    // a moving arm in front of a frozen camera: a capture defect, the episode is dropped
    assert_eq!(h.drop_reason, Some(Reason::FrozenCamera), "{h:?}");
    // the clean bag: aligned (every other frame half the camera's interval away), kept
    let c = row("clean.bag");
    assert_eq!(
        evidence(&c, "integrity.misaligned_fraction"),
        Some(0.0),
        "{c:?}"
    );
    assert!(
        matches!(c.outcome, Outcome::Kept | Outcome::Trimmed),
        "{c:?}"
    );
    assert!(c.segments.iter().any(|g| g.len() >= 129), "{c:?}");

    // mix (real robots only) and shard
    let recipe = root.join("recipe.toml");
    std::fs::write(
        &recipe,
        "name = \"bags\"\nseed = 0\n[shares]\nhuman = 0.0\nsim = 0.0\nreal = 1.0\n\
         [budget]\nkind = \"max\"\non_infeasible = \"error\"\n",
    )
    .unwrap();
    let plan = root.join("plan");
    wamdata_ok(&[
        "--quiet",
        "mix",
        "--in",
        &s(&cur),
        "--recipe",
        &s(&recipe),
        "--out",
        &s(&plan),
    ]);
    let shards = root.join("shards");
    let summary: serde_json::Value = serde_json::from_str(&wamdata_ok(&[
        "--quiet",
        "--json",
        "shard",
        "--plan",
        &s(&plan),
        "--out",
        &s(&shards),
    ]))
    .unwrap();
    // every start position of a 129-frame span in a kept segment is a window
    let kept: u64 = c.segments.iter().map(|g| g.len().saturating_sub(128)).sum();
    assert_eq!(summary["n_windows"].as_u64().unwrap(), kept, "{summary}");
    let r = wamdata(&["shard", "verify", &s(&shards)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}
