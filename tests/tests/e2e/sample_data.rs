//! `wamdata sample-data`: every file opens in the real third-party readers, the ground truth is
//! consistent with the files, and the output is byte-identical across runs and thread counts.

use std::collections::BTreeMap;

use serde_json::Value;
use wamdata_manifests::EpisodeId;
use wamdata_manifests::Reason;
use wamdata_manifests::ground_truth::{GroundTruth, TruthOutcome};
use wamdata_tests::{run_python, tiny_sample, tree_digest, wamdata};

const SEED: u64 = 7;

fn truth(dir: &std::path::Path) -> GroundTruth {
    let p = dir.join("ground_truth.json");
    GroundTruth::from_json(&std::fs::read(&p).unwrap(), &p.display().to_string()).unwrap()
}

fn planted(gt: &GroundTruth, kind: &str) -> Vec<String> {
    gt.episodes
        .iter()
        .filter(|e| e.defects.iter().any(|d| d.kind == kind))
        .map(|e| e.native_id.clone())
        .collect()
}

#[test]
fn third_party_readers_accept_every_file_and_frame_counts_match_the_truth() {
    let dir = tiny_sample(SEED);
    let gt = truth(&dir);
    let report: Value =
        serde_json::from_str(&run_python("check_sample.py", &[dir.to_str().unwrap()])).unwrap();

    // pyarrow: every parquet has rows (data, v3.0 episodes and tasks tables)
    let parquet = report["parquet"].as_object().unwrap();
    assert!(parquet.len() >= 15, "{parquet:?}");
    assert!(
        parquet.values().all(|n| n.as_u64().unwrap() > 0),
        "{parquet:?}"
    );
    // h5py: one hdf5 per egocentric episode, one proprio_stats.h5 per AgiBot episode
    let hdf5 = report["hdf5"].as_object().unwrap();
    let n_of = |s: &str| gt.episodes.iter().filter(|e| e.source == s).count();
    assert_eq!(hdf5.len(), n_of("egocentric") + n_of("agibot"));
    assert!(hdf5.values().all(|n| n.as_u64().unwrap() >= 10));
    // tfrecord: CRCs valid, one Example per DROID episode, steps = native frames
    let records: u64 = report["tfrecord"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v["records"].as_u64().unwrap())
        .sum();
    assert_eq!(records as usize, n_of("droid"));
    let mut steps: Vec<u64> = report["tfrecord"]
        .as_object()
        .unwrap()
        .values()
        .flat_map(|v| {
            v["steps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s.as_u64().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    let mut want: Vec<u64> = gt
        .episodes
        .iter()
        .filter(|e| e.source == "droid")
        .map(|e| e.native_frames)
        .collect();
    steps.sort();
    want.sort();
    assert_eq!(steps, want);

    // ffprobe: every mp4 has the frame count the truth implies; exactly the planted broken ones
    // fail (the truncated one does not open, the zeroed one decodes with errors)
    let truncated = planted(&gt, "truncated_mp4");
    let corrupt = planted(&gt, "corrupt_mp4");
    assert_eq!((truncated.len(), corrupt.len()), (1, 1));
    let expected = report["expected_frames"].as_object().unwrap();
    let mp4 = report["mp4"].as_object().unwrap();
    assert_eq!(
        expected.len(),
        mp4.len(),
        "an mp4 without an expected count"
    );
    let mut broken = Vec::new();
    for (path, v) in mp4 {
        if v.get("error").is_some() || v.get("decode_errors").is_some() {
            broken.push(path.clone());
            continue;
        }
        assert_eq!(v["frames"], expected[path], "{path}");
    }
    broken.sort();
    assert_eq!(broken.len(), 2, "{broken:?}");
    assert!(
        broken
            .iter()
            .any(|p| p.contains(&truncated[0]) && mp4[p].get("error").is_some()),
        "{broken:?}"
    );
    let (task, ep) = corrupt[0].split_once('/').unwrap();
    assert!(
        broken
            .iter()
            .any(|p| p.contains(&format!("{task}/{ep}/videos/head_color.mp4"))),
        "{broken:?}"
    );
}

#[test]
fn ground_truth_is_complete_and_consistent() {
    let dir = tiny_sample(SEED);
    let gt = truth(&dir);
    assert_eq!(gt.seed, SEED);
    let mut per_source: BTreeMap<&str, usize> = BTreeMap::new();
    let mut reasons = std::collections::BTreeSet::new();
    for e in &gt.episodes {
        *per_source.entry(e.source.as_str()).or_default() += 1;
        assert_eq!(
            EpisodeId::derive(&e.source, &e.native_id).unwrap().as_str(),
            e.episode_id
        );
        assert!(
            e.target_frames > 0 && e.native_frames >= e.target_frames,
            "{}",
            e.native_id
        );
        for r in &e.removed {
            assert!(
                r.frames.start < r.frames.end && r.frames.end <= e.target_frames,
                "{} {r:?}",
                e.native_id
            );
            reasons.insert(r.reason);
        }
        match e.outcome {
            TruthOutcome::Kept => assert!(e.removed.is_empty() && e.reason.is_none()),
            TruthOutcome::Trimmed => assert!(!e.removed.is_empty() && e.reason.is_none()),
            TruthOutcome::Dropped | TruthOutcome::Rejected => assert!(e.reason.is_some()),
        }
        if let Some(r) = e.reason {
            reasons.insert(r);
        }
        for d in &e.defects {
            assert!(
                d.native.start <= d.native.end && d.native.end <= e.native_frames,
                "{} {d:?}",
                e.native_id
            );
            // a planted removal covers a frame and lands in the expected removals (a defect
            // that vanished, e.g. a spike on a sample the target grid skips, would test nothing)
            if let Some(r) = d.expect
                && !wamdata_sample::case::drops_episode(r)
            {
                assert!(
                    d.native.start < d.native.end,
                    "{}: {} covers no frame",
                    e.native_id,
                    d.kind
                );
                assert!(
                    e.removed.iter().any(|x| x.reason == r),
                    "{}: {} expects {r} but no removal carries it",
                    e.native_id,
                    d.kind
                );
            }
        }
    }
    // the recipe's five sources and the joint-space SO-101 arm
    assert_eq!(per_source.len(), 6, "{per_source:?}");
    assert!(
        gt.episodes
            .windows(2)
            .all(|w| w[0].episode_id < w[1].episode_id),
        "sorted, unique ids"
    );
    for r in [
        Reason::BlackFrames,
        Reason::WhiteFrames,
        Reason::SolidColorFrames,
        Reason::FrozenFrames,
        Reason::DuplicateFrames,
        Reason::BlurredFrames,
        Reason::OverExposure,
        Reason::UnderExposure,
        Reason::ExposureFlicker,
        Reason::AbruptJump,
        Reason::HandsOutOfView,
        Reason::InvalidLanguage,
        Reason::Undecodable,
        Reason::TruncatedFile,
        Reason::UntrackedState,
        Reason::Misaligned,
        Reason::IdleHead,
        Reason::IdleTail,
        Reason::SensorJitter,
        Reason::FrozenCamera,
        Reason::SpikeOutlier,
        Reason::JerkOutlier,
        Reason::ExcessiveRemoval,
        Reason::MostlyFrozen,
    ] {
        assert!(reasons.contains(&r), "no episode expects {r}");
    }
    // near misses on the keep side exist for the thresholds that have one
    for kind in [
        "dim_not_black",
        "blur_mild",
        "over_exposure_mild",
        "exposure_flicker_mild",
        "fast_pan",
        "hands_at_edge",
        "second_description",
        "misaligned_1pct",
        "misaligned_1_5pct",
        "untracked_ratio_2_5",
        "untracked_corr_0_7",
        "slow_start",
        "mid_pause",
        "black_65pct",
        "joints_slow_start",
        "joints_mid_pause",
    ] {
        let eps: Vec<_> = gt
            .episodes
            .iter()
            .filter(|e| e.defects.iter().any(|d| d.kind == kind))
            .collect();
        assert_eq!(eps.len(), 1, "{kind}");
        assert!(
            matches!(eps[0].outcome, TruthOutcome::Kept | TruthOutcome::Trimmed),
            "{kind}: {:?}",
            eps[0].outcome
        );
    }
    // the recipe parses with the mixture's reader, the config is TOML
    let recipe = std::fs::read_to_string(dir.join("recipe.toml")).unwrap();
    wamdata_mixture::Recipe::from_toml_str(&recipe).unwrap();
    let sources: toml::Table = std::fs::read_to_string(dir.join("sources.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(sources["source"].as_array().unwrap().len(), 6);
    // the SO-101 source's URDF is the real one, byte for byte (the fixture its kinematics names)
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/third_party/urdf/so101_new_calib.urdf");
    assert_eq!(
        std::fs::read(dir.join(wamdata_sample::sources::so101::URDF_PATH)).unwrap(),
        std::fs::read(fixture).unwrap()
    );
}

#[test]
fn same_seed_gives_identical_bytes_whatever_the_thread_count() {
    // The one-thread sample first: it runs while another test may still be writing the shared
    // sample (waiting for that first would leave a core idle).
    let tmp = tempfile::tempdir().unwrap();
    let again = tmp.path().join("again");
    let out = wamdata(&[
        "--quiet",
        "--threads",
        "1",
        "sample-data",
        "--scale",
        "tiny",
        "--seed",
        &SEED.to_string(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let shared = tiny_sample(SEED); // written with the default (all cores)
    let a = tree_digest(&shared);
    let b = tree_digest(&again);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y, "differs between --threads 1 and the default");
    }
}

#[test]
fn refuses_an_existing_output_and_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wamdata(&[
        "sample-data",
        "--scale",
        "tiny",
        "--out",
        tmp.path().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(tmp.path().to_str().unwrap()) && err.contains("--force"),
        "{err}"
    );
}
