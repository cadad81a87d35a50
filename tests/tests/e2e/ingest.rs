//! `wamdata ingest` end to end: the tiny sample against its ground truth (ids, outcomes, frame
//! counts at the target fps), slot contents checked numerically, AgiBot sub-task segments against
//! the task JSON, thread-count independence, the real LeRobot v2.1 fixture, one planted defect per
//! bad-input kind, the output directory rules (`--force`, atomic replacement, a failed run leaving
//! the earlier output as it was) and the DROID LeRobot port (written by pyarrow and ffmpeg)
//! through its preset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use wamdata_manifests::Reason;
use wamdata_manifests::episode::{CameraRole, EpisodeRecord, read_episodes, read_sub_tasks};
use wamdata_manifests::ground_truth::{GroundTruth, TruthOutcome};
use wamdata_manifests::rejects::{RejectRecord, read_rejects};
use wamdata_manifests::signals::{SignalTable, read_signals};
use wamdata_tests::{run_python, tiny_sample, tree_digest, wamdata, wamdata_ok, workspace_root};

const SEED: u64 = 0;

/// The shared tiny sample, asked for once per test process (the tests of this module share it).
fn sample() -> PathBuf {
    static SAMPLE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    SAMPLE.get_or_init(|| tiny_sample(SEED)).clone()
}

struct Ingested {
    dir: PathBuf,
    episodes: Vec<EpisodeRecord>,
    rejects: Vec<RejectRecord>,
}

impl Ingested {
    fn episode(&self, native_id: &str) -> &EpisodeRecord {
        self.episodes
            .iter()
            .find(|e| e.native_id == native_id)
            .unwrap_or_else(|| panic!("{native_id} is not in episodes.parquet"))
    }
    fn signals(&self, native_id: &str) -> SignalTable {
        let e = self.episode(native_id);
        let p = self.dir.join(&e.signals_uri);
        read_signals(
            Bytes::from(std::fs::read(&p).unwrap()),
            &p.display().to_string(),
        )
        .unwrap()
    }
    fn reject(&self, native_id: &str) -> &RejectRecord {
        self.rejects
            .iter()
            .find(|e| e.native_id == native_id)
            .unwrap_or_else(|| panic!("{native_id} is not in rejects.parquet: {:#?}", self.rejects))
    }
}

fn ingest(config: &Path, out: &Path, extra: &[&str]) -> Ingested {
    let mut args = vec!["--quiet"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&[
        "ingest",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    wamdata_ok(&args);
    read_out(out)
}

fn read_out(out: &Path) -> Ingested {
    let read = |f: &str| Bytes::from(std::fs::read(out.join(f)).unwrap());
    Ingested {
        dir: out.to_path_buf(),
        episodes: read_episodes(read("episodes.parquet"), "episodes.parquet").unwrap(),
        rejects: read_rejects(read("rejects.parquet"), "rejects.parquet").unwrap(),
    }
}

fn sample_ingested() -> (PathBuf, Ingested, tempfile::TempDir) {
    let sample = sample();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("episodes");
    let got = ingest(&sample.join("sources.toml"), &out, &[]);
    (sample, got, tmp)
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

fn mask_slots(m: &wamdata_manifests::SlotMask) -> Vec<usize> {
    m.indices().collect()
}

fn range(r: std::ops::Range<usize>) -> Vec<usize> {
    r.collect()
}

#[test]
fn every_ground_truth_episode_is_ingested_or_rejected_as_the_truth_says() {
    let (sample, got, _tmp) = sample_ingested();
    let truth = GroundTruth::from_json(
        &std::fs::read(sample.join("ground_truth.json")).unwrap(),
        "ground_truth.json",
    )
    .unwrap();
    let episodes: BTreeMap<&str, &EpisodeRecord> = got
        .episodes
        .iter()
        .map(|e| (e.episode_id.as_str(), e))
        .collect();
    let rejects: BTreeMap<&str, &RejectRecord> = got
        .rejects
        .iter()
        .map(|e| (e.episode_id.as_str(), e))
        .collect();
    let mut n_checked = 0;
    for t in &truth.episodes {
        // every source has a reader (DROID RLDS included): every truth episode is checked
        n_checked += 1;
        if t.outcome == TruthOutcome::Rejected {
            let r = rejects
                .get(t.episode_id.as_str())
                .unwrap_or_else(|| panic!("{} should be rejected", t.native_id));
            assert_eq!(Some(r.reason), t.reason, "{}", t.native_id);
            assert_eq!(r.native_id, t.native_id);
            assert!(!r.file.is_empty() && !r.message.is_empty());
            continue;
        }
        let e = episodes
            .get(t.episode_id.as_str())
            .unwrap_or_else(|| panic!("{} missing from episodes.parquet", t.native_id));
        assert_eq!(e.native_id, t.native_id);
        assert_eq!(e.source, t.source);
        assert_eq!(e.sub_dataset, t.sub_dataset, "{}", t.native_id);
        assert_eq!(e.num_frames, t.native_frames, "{}", t.native_id);
        assert_eq!(e.num_target_frames, t.target_frames, "{}", t.native_id);
        assert_eq!(e.target_fps, t.target_fps);
        assert_eq!(e.native_fps, t.native_fps, "{}", t.native_id);
        assert_eq!(
            e.cameras
                .iter()
                .filter(|c| c.role == CameraRole::Head)
                .count(),
            1
        );
        assert!(e.cameras.iter().all(|c| c.width > 0 && c.num_frames > 0));
        let s = got.signals(&t.native_id);
        assert_eq!(s.len() as u64, t.target_frames);
    }
    assert_eq!(
        got.episodes.len() + got.rejects.len(),
        n_checked,
        "no extra rows"
    );
    // the summary's JSON agrees
    let out2 = tempfile::tempdir().unwrap();
    let json = wamdata_ok(&[
        "--json",
        "--quiet",
        "ingest",
        "--config",
        sample.join("sources.toml").to_str().unwrap(),
        "--out",
        out2.path().to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["episodes"], got.episodes.len());
    assert_eq!(v["rejects_by_reason"]["ingest.truncated_file"], 1);
    // DROID RLDS is read now: no source is skipped
    assert_eq!(v["skipped_sources"], serde_json::json!([]));
}

/// Column-major 6D of an xyzw quaternion, computed here independently of the rotation module.
fn rot6_xyzw(q: &[f64]) -> Vec<f64> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    vec![
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + w * z),
        2.0 * (x * z - w * y),
        2.0 * (x * y - w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z + w * x),
    ]
}

#[test]
fn slot_contents_and_masks_are_exact() {
    let (sample, got, _tmp) = sample_ingested();

    // AgiBot: xyzw quaternions → 6D in slots 3–8 / 37–42, the state gripper /120, reserved
    for native_id in ["327/685000", "327/685004"] {
        let s = got.signals(native_id);
        let h5 = sample.join(format!("agibot/proprio_stats/{native_id}/proprio_stats.h5"));
        let f = wamdata_ingest::h5::open(&h5).unwrap();
        let read = |k: &str| {
            wamdata_ingest::h5::read_f64(&f.dataset(k).unwrap())
                .unwrap()
                .1
        };
        let ts = read("timestamp");
        let quat = read("state/end/orientation");
        let pos = read("state/end/position");
        for k in [0usize, 7, 33] {
            // the nearest native sample to t0 + k/15 (resampling on timestamps)
            let tk = ts[0] + k as f64 / 15.0 * 1e9;
            let i = (0..ts.len())
                .min_by(|&a, &b| (ts[a] - tk).abs().total_cmp(&(ts[b] - tk).abs()))
                .unwrap();
            let st = &s.state[k];
            close(&st[3..9], &rot6_xyzw(&quat[i * 8..i * 8 + 4]), "left rot6");
            close(
                &st[37..43],
                &rot6_xyzw(&quat[i * 8 + 4..i * 8 + 8]),
                "right rot6",
            );
            close(&st[0..3], &pos[i * 6..i * 6 + 3], "left position");
            close(&st[34..37], &pos[i * 6 + 3..i * 6 + 6], "right position");
            assert!((0.0..=1.0).contains(&st[9]) && (0.0..=1.0).contains(&st[43]));
        }
        let arm = [range(0..10), range(34..44)].concat();
        assert!(
            s.action_mask
                .iter()
                .all(|m| mask_slots(m) == [arm.clone(), range(68..74)].concat())
        );
        assert!(
            s.state_mask
                .iter()
                .all(|m| mask_slots(m) == [arm.clone(), range(68..72)].concat())
        );
    }
    // the split effector episode reads the same gripper layout
    let split = got.signals("327/685004");
    assert!(
        split
            .native
            .iter()
            .any(|c| c.name == "state/effector/position")
    );

    // RoboCOIN Cobot Magic: gripper = 1 − gripper_open_scale (flipped), masks exact
    let s = got.signals("Cobot_Magic_stack_cups/episode_000000");
    let g = s
        .native
        .iter()
        .find(|c| c.name == "gripper_open_scale_action")
        .unwrap();
    for f in [0, 50, 199] {
        close(
            &[s.action[f][9]],
            &[1.0 - f64::from(g.values[f * 2])],
            "left grip",
        );
        close(
            &[s.action[f][43]],
            &[1.0 - f64::from(g.values[f * 2 + 1])],
            "right grip",
        );
    }
    assert!(
        s.action_mask
            .iter()
            .all(|m| mask_slots(m) == [range(0..10), range(34..44)].concat())
    );
    // G1: hand joints left-aligned in the hand slots, no gripper
    let s = got.signals("Unitree_G1edu_place_bowl/episode_000000");
    let a = s.native.iter().find(|c| c.name == "action").unwrap();
    let w = a.width;
    close(
        &s.action[3][10..17],
        &a.values[3 * w + 14..3 * w + 21]
            .iter()
            .map(|v| f64::from(*v))
            .collect::<Vec<_>>(),
        "G1 left hand",
    );
    assert_eq!(
        mask_slots(&s.action_mask[0]),
        [range(0..9), range(10..17), range(34..43), range(44..51)].concat()
    );

    // SO-101 (joints in degrees, no pose field): the right-arm position and 6D rotation are
    // forward kinematics of the native joints through the URDF the sample wrote (ingest's chain),
    // equal to the sample's own FK of the same values (`k` on `urdf-rs`, an independent
    // implementation); the joints stay native columns; gripper.pos 0..100 with 0 = closed
    let s = got.signals("so101_pick_place/episode_000000");
    let fk = wamdata_sample::sources::so101::So101Kinematics::new().unwrap();
    for (stream, field) in [(0, "observation.state"), (1, "action")] {
        let col = s.native.iter().find(|c| c.name == field).unwrap();
        assert_eq!(col.width, 6, "{field}");
        for f in [0usize, 77, 199] {
            let row: Vec<f64> = col.values[f * 6..f * 6 + 6]
                .iter()
                .map(|v| f64::from(*v))
                .collect();
            let (pos, rot) = fk.pose(&row).unwrap();
            let u = if stream == 0 {
                &s.state[f]
            } else {
                &s.action[f]
            };
            close(&u[34..37], &pos, "so101 position");
            close(
                &u[37..43],
                &wamdata_manifests::rotation::matrix_to_rot6(&rot),
                "so101 rot6",
            );
            close(&[u[43]], &[1.0 - row[5] / 100.0], "so101 gripper");
        }
    }
    assert!(
        s.state_mask
            .iter()
            .chain(&s.action_mask)
            .all(|m| mask_slots(m) == range(34..44))
    );

    // InternData-A1 Franka (v3.0): the right block only; the episode's span in the shared mp4
    let e = got.episode("franka_pick_block/episode_000001");
    let head = e
        .cameras
        .iter()
        .find(|c| c.role == CameraRole::Head)
        .unwrap();
    assert!((head.start_s - 200.0 / 30.0).abs() < 1e-6, "{head:?}");
    // episode 0 is 200 frames, episode 1 (the jitter case) 200 more
    assert!((head.end_s - 400.0 / 30.0).abs() < 1e-6, "{head:?}");
    let s = got.signals("franka_pick_block/episode_000001");
    assert!(
        mask_slots(&s.action_mask[0])
            .iter()
            .all(|&i| (34..68).contains(&i))
    );
    assert!(!mask_slots(&s.action_mask[0]).is_empty());

    // EgoDex: fully masked, hand poses kept as native columns, language per which_llm_description
    let s = got.signals("part1/fold_towel/0");
    assert!(s.action_mask.iter().all(|m| m.count() == 0));
    assert!(s.state_mask.iter().all(|m| m.count() == 0));
    for name in [
        "transforms/leftHand",
        "confidences/rightHand",
        "camera/intrinsic",
    ] {
        assert!(s.native.iter().any(|c| c.name == name), "{name}");
    }
    let e = got.episode("part1/fold_towel/0");
    assert_eq!(e.language, "Fold the towel in half.");
    assert_eq!(e.embodiment, "human");
}

#[test]
fn output_is_byte_identical_across_thread_counts() {
    let sample = sample();
    let tmp = tempfile::tempdir().unwrap();
    let config = sample.join("sources.toml");
    let a = ingest(&config, &tmp.path().join("t1"), &["--threads", "1"]);
    let b = ingest(&config, &tmp.path().join("t3"), &["--threads", "3"]);
    assert_eq!(a.rejects, b.rejects);
    assert_eq!(a.episodes.len(), b.episodes.len());
    assert_eq!(
        tree_digest(&tmp.path().join("t1")),
        tree_digest(&tmp.path().join("t3"))
    );
}

#[test]
fn the_real_g1_fixture_reports_its_missing_episodes_as_rejects() {
    let fixtures = workspace_root().join("tests/fixtures/third_party");
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("sources.toml");
    std::fs::write(
        &config,
        format!(
            r#"
[[source]]
name = "g1"
kind = "lerobot"
type = "real"
root = "{}"
target_fps = 30
frame = "g1_joints"
sub_dataset = "dataset"

[[source.dataset]]
path = "lerobot_v21_g1"
cameras = {{ head = "observation.images.cam_high" }}

[source.dataset.index_map]
id = "g1.hands.test"
frame = "g1_joints"

[[source.dataset.index_map.action]]
field = "action"
components = [14, 15, 16, 17, 18, 19]
to = "left.hand"

[[source.dataset.index_map.state]]
field = "observation.state"
components = [20, 21, 22, 23, 24, 25]
to = "right.hand"
"#,
            fixtures.display()
        ),
    )
    .unwrap();
    let got = ingest(&config, &tmp.path().join("out"), &[]);
    assert_eq!(got.episodes.len() + got.rejects.len(), 100);
    let e = got.episode("lerobot_v21_g1/episode_000004");
    assert_eq!(e.embodiment, "Unitree_G1_Inspire");
    assert_eq!(e.cameras[0].codec, "av1");
    assert_eq!(e.num_target_frames, e.num_frames);
    assert_eq!(e.language, "Pick up the yellow bottle on the table.");
    let s = got.signals("lerobot_v21_g1/episode_000004");
    assert_eq!(mask_slots(&s.action_mask[0]), range(10..16));
    assert_eq!(mask_slots(&s.state_mask[0]), range(44..50));
    assert!(got.rejects.iter().all(|r| r.reason == Reason::MissingFile));
    // episodes 0–3 have data but no video; 5–99 have no data file
    assert_eq!(
        got.reject("lerobot_v21_g1/episode_000002").field,
        "observation.images.cam_high"
    );
    assert!(
        got.reject("lerobot_v21_g1/episode_000050")
            .file
            .ends_with("episode_000050.parquet")
    );
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

#[test]
fn bad_inputs_are_rejects_with_one_reason_each() {
    let sample = sample();
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("data");
    let cobot = sample.join("robocoin/Cobot_Magic_stack_cups");
    // one dataset per defect that changes info.json; the others per episode file
    for d in ["plain", "wide", "escape"] {
        copy_tree(&cobot, &root.join("robocoin").join(d));
    }
    let plain = root.join("robocoin/plain");
    let ep = |i: u32| plain.join(format!("data/chunk-000/episode_{i:06}.parquet"));
    std::fs::remove_file(ep(1)).unwrap(); // missing file
    std::fs::write(ep(2), b"PAR1 this is not parquet PAR1").unwrap(); // unreadable
    run_python("break_ingest_inputs.py", &["nan", ep(3).to_str().unwrap()]);
    run_python(
        "break_ingest_inputs.py",
        &["backwards", ep(5).to_str().unwrap()],
    );
    let edit_info = |d: &str, from: &str, to: &str| {
        let p = root.join("robocoin").join(d).join("meta/info.json");
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains(from), "{from}");
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    };
    // width ≠ info.json: declare 13 components for eef_sim_pose_action (the files hold 12)
    let info = std::fs::read_to_string(root.join("robocoin/wide/meta/info.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&info).unwrap();
    let mut v2 = v.clone();
    v2["features"]["eef_sim_pose_action"]["shape"] = serde_json::json!([13]);
    std::fs::write(
        root.join("robocoin/wide/meta/info.json"),
        serde_json::to_string_pretty(&v2).unwrap(),
    )
    .unwrap();
    // a data_path template that climbs out of the dataset root
    edit_info(
        "escape",
        "\"data/chunk-{episode_chunk:03d}",
        "\"../../../outside/chunk-{episode_chunk:03d}",
    );
    // AgiBot: one episode loses the HDF5 key its index map reads
    copy_tree(&sample.join("agibot"), &root.join("agibot"));
    let h5 = root.join("agibot/proprio_stats/327/685000/proprio_stats.h5");
    run_python(
        "break_ingest_inputs.py",
        &["drop_h5", h5.to_str().unwrap(), "state/end/orientation"],
    );
    let agibot_map = {
        let text = std::fs::read_to_string(sample.join("sources.toml")).unwrap();
        let t: toml::Table = text.parse().unwrap();
        let src = t["source"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"].as_str() == Some("agibot"))
            .unwrap()
            .clone();
        let mut table = toml::Table::new();
        table.insert("source".into(), toml::Value::Array(vec![src]));
        toml::to_string(&table).unwrap()
    };
    let config = root.join("sources.toml");
    std::fs::write(
        &config,
        format!(
            r#"{agibot_map}
[[source]]
name = "robocoin"
kind = "lerobot"
type = "real"
root = "robocoin"
target_fps = 30
frame = "robocoin_sim_base"
sub_dataset = "dataset"
index_map = "robocoin.eef_sim_pose.v1"
cameras = {{ head = "observation.images.cam_high" }}
"#
        ),
    )
    .unwrap();
    let got = ingest(&config, &tmp.path().join("out"), &[]);
    let expect = |id: &str, reason: Reason, field: &str| {
        let r = got.reject(id);
        assert_eq!(r.reason, reason, "{id}: {r:?}");
        assert_eq!(r.field, field, "{id}: {r:?}");
        assert!(!r.file.is_empty() && !r.message.is_empty(), "{r:?}");
    };
    expect("plain/episode_000001", Reason::MissingFile, "<file>");
    expect("plain/episode_000002", Reason::UnreadableTable, "<file>");
    expect(
        "plain/episode_000003",
        Reason::NonFiniteValue,
        "eef_sim_pose_action",
    );
    expect(
        "plain/episode_000005",
        Reason::NonMonotonicTimestamps,
        "timestamp",
    );
    expect(
        "wide/episode_000000",
        Reason::SchemaMismatch,
        "eef_sim_pose_action",
    );
    expect("escape/episode_000000", Reason::PathEscape, "data_path");
    expect("327/685000", Reason::MissingField, "state/end/orientation");
    assert!(got.reject("327/685000").file.ends_with("proprio_stats.h5"));
    // the rest of the batch went on: every listed episode is in one table
    let listed = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    let n_cobot = listed(&cobot.join("meta/episodes.jsonl"));
    let n_agibot: usize = ["327", "351"]
        .iter()
        .map(|t| {
            let v: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(sample.join(format!("agibot/task_info/task_{t}.json")))
                    .unwrap(),
            )
            .unwrap();
            v.as_array().unwrap().len()
        })
        .sum();
    assert_eq!(
        got.episodes.len() + got.rejects.len(),
        3 * n_cobot + n_agibot
    );
    assert!(got.episode("plain/episode_000000").num_frames > 0);
    assert!(got.episode("327/685002").num_frames > 0);

    // a missing root is a source-level error naming it
    std::fs::write(
        &config,
        "[[source]]\nname = \"x\"\nkind = \"egodex\"\ntype = \"human\"\nroot = \"nowhere\"\ntarget_fps = 30\nframe = \"f\"\nsub_dataset = \"task\"\ncameras = { head = \"video\" }\n",
    )
    .unwrap();
    let out = wamdata(&[
        "ingest",
        "--config",
        config.to_str().unwrap(),
        "--out",
        tmp.path().join("out2").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nowhere") && err.contains("does not exist"),
        "{err}"
    );
}

#[test]
fn agibot_sub_task_segments_match_the_task_json() {
    let (sample, got, _tmp) = sample_ingested();
    let subs = read_sub_tasks(
        Bytes::from(std::fs::read(got.dir.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap();
    let mut n_checked = 0;
    for task in ["327", "351"] {
        let text =
            std::fs::read_to_string(sample.join(format!("agibot/task_info/task_{task}.json")))
                .unwrap();
        let entries: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
        for entry in entries {
            let native_id = format!("{task}/{}", entry["episode_id"]);
            let Some(e) = got.episodes.iter().find(|e| e.native_id == native_id) else {
                continue; // a planted reject
            };
            let segs = subs
                .get(&e.episode_id)
                .unwrap_or_else(|| panic!("{native_id} has no sub-tasks"));
            let labels = entry["label_info"]["action_config"].as_array().unwrap();
            assert_eq!(segs.len(), labels.len(), "{native_id}");
            let native_index = got.signals(&native_id).native_index;
            for (seg, label) in segs.iter().zip(labels) {
                assert_eq!(
                    seg.native_start_frame,
                    label["start_frame"].as_u64().unwrap()
                );
                assert_eq!(seg.native_end_frame, label["end_frame"].as_u64().unwrap());
                assert_eq!(seg.text, label["action_text"].as_str().unwrap());
                assert_eq!(seg.skill, label["skill"].as_str().unwrap());
                // on the target grid: exactly the frames whose native sample is in the range
                let inside: Vec<u64> = (0..native_index.len() as u64)
                    .filter(|&k| {
                        (seg.native_start_frame..seg.native_end_frame)
                            .contains(&native_index[k as usize])
                    })
                    .collect();
                assert_eq!(
                    (seg.start_frame..seg.end_frame).collect::<Vec<_>>(),
                    inside,
                    "{native_id}"
                );
                // 30 → 15 Hz: about half the native indices
                assert!(seg.start_frame.abs_diff(seg.native_start_frame / 2) <= 1);
                assert!(seg.end_frame.abs_diff(seg.native_end_frame / 2) <= 1);
            }
            n_checked += 1;
        }
    }
    assert!(n_checked >= 2, "{n_checked} AgiBot episodes checked");
    // only AgiBot labels sub-tasks
    assert!(subs.keys().all(|id| id.as_str().starts_with("agibot-")));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(got.dir.join("wamdata.json")).unwrap()).unwrap();
    assert_eq!(
        manifest["counts"]["sub_tasks"],
        subs.values().map(Vec::len).sum::<usize>()
    );
}

#[test]
fn malformed_sub_task_labels_reject_the_episode_naming_the_field() {
    let sample = sample();
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("agibot");
    copy_tree(&sample.join("agibot"), &root);
    let task = root.join("task_info/task_351.json");
    let mut entries: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&task).unwrap()).unwrap();
    for e in &mut entries {
        e["label_info"]["action_config"][1]["end_frame"] = serde_json::json!(-3);
    }
    std::fs::write(&task, serde_json::to_string(&entries).unwrap()).unwrap();
    let config = agibot_config(&sample, tmp.path(), "agibot");
    let got = ingest(&config, &tmp.path().join("out"), &[]);
    assert!(
        got.episodes
            .iter()
            .all(|e| !e.native_id.starts_with("351/"))
    );
    let labelled: Vec<&RejectRecord> = got
        .rejects
        .iter()
        .filter(|r| r.field == "label_info.action_config[1].end_frame")
        .collect();
    assert!(!labelled.is_empty(), "{:#?}", got.rejects);
    for r in labelled {
        assert!(r.native_id.starts_with("351/"), "{r:?}");
        assert_eq!(r.reason, Reason::InvalidMetadata, "{r:?}");
        assert!(r.file.ends_with("task_info/task_351.json"), "{r:?}");
        assert!(r.message.contains("-3"), "{r:?}");
    }
    assert!(
        got.episodes.iter().any(|e| e.native_id.starts_with("327/")),
        "the other task's episodes are kept"
    );
}

/// A sources.toml at `dir` holding only the sample's AgiBot source with `root`.
fn agibot_config(sample: &Path, dir: &Path, root: &str) -> PathBuf {
    let text = std::fs::read_to_string(sample.join("sources.toml")).unwrap();
    let t: toml::Table = text.parse().unwrap();
    let mut src = t["source"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"].as_str() == Some("agibot"))
        .unwrap()
        .clone();
    src.as_table_mut()
        .unwrap()
        .insert("root".into(), toml::Value::String(root.into()));
    let mut table = toml::Table::new();
    table.insert("source".into(), toml::Value::Array(vec![src]));
    let config = dir.join("sources.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    config
}

fn siblings_left(out: &Path) -> Vec<String> {
    let name = out.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!(".{name}.")))
        .collect()
}

#[test]
fn out_is_refused_when_foreign_and_replaced_whole_with_force_or_when_an_earlier_ingest() {
    let sample = sample();
    let tmp = tempfile::tempdir().unwrap();
    let config = agibot_config(&sample, tmp.path(), sample.join("agibot").to_str().unwrap());
    let out = tmp.path().join("out");
    std::fs::create_dir_all(out.join("notes")).unwrap();
    std::fs::write(out.join("notes/keep.txt"), b"mine").unwrap();
    let args = |extra: &[&'static str]| -> Vec<String> {
        let mut a: Vec<String> = vec!["--quiet".into(), "ingest".into()];
        a.extend(extra.iter().map(|s| s.to_string()));
        a.extend([
            "--config".into(),
            config.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]);
        a
    };
    let run = |extra: &[&'static str]| {
        let a = args(extra);
        wamdata(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // a foreign, non-empty directory: refused, untouched
    let r = run(&[]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("--force") && err.contains("not empty"),
        "{err}"
    );
    assert_eq!(std::fs::read(out.join("notes/keep.txt")).unwrap(), b"mine");
    assert!(!out.join("episodes.parquet").exists());
    assert!(siblings_left(&out).is_empty(), "{:?}", siblings_left(&out));
    // --force: replaced as a whole
    let r = run(&["--force"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(!out.join("notes").exists());
    let first = tree_digest(&out);
    assert!(first.iter().any(|(p, _)| p == "episodes.parquet"));
    assert!(siblings_left(&out).is_empty(), "{:?}", siblings_left(&out));
    // an earlier ingest output is replaced without --force, byte-identical for the same input
    std::fs::write(out.join("signals/stale.parquet"), b"old").unwrap();
    let r = run(&[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(
        tree_digest(&out),
        first,
        "the stale file went with the old tree"
    );
    // a run that fails (a source whose root vanished) leaves the earlier output as it was
    std::fs::write(
        &config,
        std::fs::read_to_string(&config).unwrap().replace(
            sample.join("agibot").to_str().unwrap(),
            "/nonexistent/agibot",
        ),
    )
    .unwrap();
    let r = run(&["--force"]);
    assert_eq!(r.status.code(), Some(1));
    assert_eq!(tree_digest(&out), first);
    assert!(siblings_left(&out).is_empty(), "{:?}", siblings_left(&out));
    // a file is never an output directory
    let file = tmp.path().join("plain.txt");
    std::fs::write(&file, b"x").unwrap();
    let r = wamdata(&[
        "ingest",
        "--force",
        "--config",
        config.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("not a directory"));
}

/// Column-major 6D of extrinsic "xyz" Euler angles (R = Rz(c)·Ry(b)·Rx(a)), written out here
/// independently of the rotation module.
fn rot6_extrinsic_xyz(e: &[f64]) -> Vec<f64> {
    let (sa, ca) = e[0].sin_cos();
    let (sb, cb) = e[1].sin_cos();
    let (sc, cc) = e[2].sin_cos();
    vec![
        cc * cb,
        sc * cb,
        -sb,
        cc * sb * sa - sc * ca,
        sc * sb * sa + cc * ca,
        cb * sa,
    ]
}

#[test]
fn the_droid_lerobot_port_lands_in_the_right_block_at_10_hz() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("droid_port");
    let expected_path = tmp.path().join("expected.json");
    run_python(
        "write_droid_lerobot.py",
        &[
            root.join("droid").to_str().unwrap(),
            expected_path.to_str().unwrap(),
        ],
    );
    let expected: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&expected_path).unwrap()).unwrap();
    let config = tmp.path().join("sources.toml");
    std::fs::write(
        &config,
        r#"
[[source]]
name = "droid"
kind = "lerobot"
type = "real"
root = "droid_port"
target_fps = 10
frame = "droid_robot_base"
sub_dataset = "dataset"
index_map = "droid.lerobot.v1"
cameras = { head = "observation.images.exterior_1_left", wrist_right = "observation.images.wrist_left", exterior_2 = "observation.images.exterior_2_left" }
"#,
    )
    .unwrap();
    let got = ingest(&config, &tmp.path().join("out"), &[]);
    assert!(got.rejects.is_empty(), "{:#?}", got.rejects);
    assert_eq!(got.episodes.len(), 2);
    let f64s = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let right = range(34..44);
    for (name, want) in expected.as_object().unwrap() {
        let native_id = format!("droid/{name}");
        let e = got.episode(&native_id);
        assert_eq!(e.embodiment, "Franka");
        assert_eq!((e.native_fps, e.target_fps), (15.0, 10.0));
        assert_eq!(e.language, want["task"].as_str().unwrap());
        assert_eq!(e.cameras.len(), 3);
        let head = e
            .cameras
            .iter()
            .find(|c| c.role == CameraRole::Head)
            .unwrap();
        assert_eq!(head.name, "observation.images.exterior_1_left");
        assert_eq!(head.codec, "h264");
        assert_eq!((head.width, head.height), (64, 48));
        let ts = f64s(&want["timestamp"]);
        assert_eq!(e.num_frames, ts.len() as u64);
        // the grid t0 + k/10 up to the last native time
        let n_target = ((ts[ts.len() - 1] - ts[0]) * 10.0 + 1e-9).floor() as usize + 1;
        assert_eq!(e.num_target_frames, n_target as u64);
        let s = got.signals(&native_id);
        assert_eq!(s.len(), n_target);
        let (ac, ag) = (
            f64s(&want["action.cartesian_position"]),
            f64s(&want["action.gripper_position"]),
        );
        let (sc, sg) = (
            f64s(&want["observation.state.cartesian_position"]),
            f64s(&want["observation.state.gripper_position"]),
        );
        for k in 0..n_target {
            // resampled on timestamps: the nearest native sample (15 → 10 Hz ties either way)
            let tk = ts[0] + k as f64 / 10.0;
            let best = ts
                .iter()
                .map(|t| (t - tk).abs())
                .fold(f64::INFINITY, f64::min);
            let i = s.native_index[k] as usize;
            assert!((ts[i] - tk).abs() <= best + 1e-6, "{native_id} frame {k}");
            let a = &s.action[k];
            close(&a[34..37], &ac[i * 6..i * 6 + 3], "action position");
            close(
                &a[37..43],
                &rot6_extrinsic_xyz(&ac[i * 6 + 3..i * 6 + 6]),
                "action rot6",
            );
            close(
                &a[43..44],
                &ag[i..i + 1],
                "action gripper (1 = closed, no flip)",
            );
            let st = &s.state[k];
            close(&st[34..37], &sc[i * 6..i * 6 + 3], "state position");
            close(
                &st[37..43],
                &rot6_extrinsic_xyz(&sc[i * 6 + 3..i * 6 + 6]),
                "state rot6",
            );
            close(&st[43..44], &sg[i..i + 1], "state gripper");
            assert_eq!(mask_slots(&s.action_mask[k]), right);
            assert_eq!(mask_slots(&s.state_mask[k]), right);
            assert!(a[..34].iter().chain(&a[44..]).all(|v| *v == 0.0));
        }
        // 15 → 10 Hz: a native step of 1.5 frames on average
        assert_eq!(s.native_index[2], 3);
    }
}

/// `index_maps.json` declares every map the rows name (what the shard index and `predict`
/// invert); two different maps under one id make the later source's episodes rejects naming
/// the id, and every other episode is unaffected.
#[test]
fn index_maps_json_declares_the_rows_maps_and_one_id_must_mean_one_map() {
    use wamdata_manifests::index_map::{INDEX_MAPS_FILE, IndexMapCatalog};
    let (sample, got, tmp) = sample_ingested();
    let read_catalog = |dir: &Path| {
        let p = dir.join(INDEX_MAPS_FILE);
        IndexMapCatalog::from_json_bytes(&std::fs::read(&p).unwrap(), &p.display().to_string())
            .unwrap()
    };
    let catalog = read_catalog(&got.dir);
    let mut ids: Vec<&str> = got
        .episodes
        .iter()
        .map(|e| e.index_map_id.as_str())
        .collect();
    ids.sort();
    ids.dedup();
    assert_eq!(
        catalog.maps.keys().map(String::as_str).collect::<Vec<_>>(),
        ids
    );

    // the G1 inline map declared under the AgiBot map's id (roots and the SO-101 URDF made
    // absolute)
    let text = std::fs::read_to_string(sample.join("sources.toml")).unwrap();
    assert!(text.contains("id = \"robocoin.g1edu.sample\""));
    let mut clash = text.replace(
        "id = \"robocoin.g1edu.sample\"",
        "id = \"agibot.end_effector.sample\"",
    );
    for key in ["root", "urdf"] {
        let start = format!("{key} = \"");
        for line in text.lines().filter(|l| l.starts_with(&start)) {
            let rel = line.trim_start_matches(&start).trim_end_matches('"');
            clash = clash.replace(line, &format!("{start}{}\"", sample.join(rel).display()));
        }
    }
    let cfg = tmp.path().join("clash.toml");
    std::fs::write(&cfg, clash).unwrap();
    let c = ingest(&cfg, &tmp.path().join("clash"), &[]);
    let g1 = |sub: &str| sub.contains("G1");
    let clashed: Vec<&RejectRecord> = c
        .rejects
        .iter()
        .filter(|r| r.field == "index_map.id")
        .collect();
    let g1_before = got.episodes.iter().filter(|e| g1(&e.sub_dataset)).count();
    assert!(g1_before > 0);
    assert_eq!(clashed.len(), g1_before, "{clashed:#?}");
    for r in &clashed {
        assert!(g1(&r.sub_dataset), "{r:?}");
        assert_eq!(r.reason, Reason::InvalidMetadata);
        assert!(
            r.message.contains("agibot.end_effector.sample"),
            "{}",
            r.message
        );
    }
    assert!(c.episodes.iter().all(|e| !g1(&e.sub_dataset)));
    assert_eq!(c.episodes.len() + clashed.len(), got.episodes.len());
    assert_eq!(c.rejects.len(), got.rejects.len() + clashed.len());
    assert_eq!(
        read_catalog(&c.dir).maps["agibot.end_effector.sample"],
        catalog.maps["agibot.end_effector.sample"]
    );
}
