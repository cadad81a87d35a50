//! The vision rules of `wamdata-curate` against the tiny sample's ground truth: every egocentric,
//! RoboCOIN and InternData head video is decoded once, each episode's metric rows go through the
//! default rules, and the findings are matched with the expected `vision.*` removals (same reason,
//! both boundaries within one frame; for these sources the native grid is the target grid).
//! Egocentric episodes also get `HandsOutOfView` from their HDF5 hand confidences.
//! Precision and recall per rule are printed and must be 1.0, and nothing may fire on the clean
//! and near-miss episodes. The cameras that plant frame repeats (frozen runs, duplicates) are
//! encoded with their source's lossy settings like every other: a frozen run may be found up to
//! four frames late, where the encoder refines the held picture (`FROZEN_START_LAG`).
//! DROID's head camera (`exterior_image_1_left`, JPEG per step in the RLDS TFRecords) is scored
//! on the target grid (15 → 10 fps through the ingest resampling). AgiBot's head videos are
//! decoded for `vision.undecodable` only (its 30 → 15 fps grid and idle spans are the signal
//! level's business).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use wamdata_curate::vision::decode::{DecodeConfig, StreamMetrics, decode_metrics, jpeg_metrics};
use wamdata_curate::vision::egocentric::{HandsOutOfView, read_confidences};
use wamdata_curate::vision::rules::{Finding, VisionRules, VisionRulesConfig, to_target_grid};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::FrameRange;
use wamdata_manifests::ground_truth::{GroundTruth, TruthEpisode, TruthOutcome};
use wamdata_media::example::{Example, feature::Kind};
use wamdata_media::tfrecord::TfRecordReader;
use wamdata_tests::tiny_sample;

const SEED: u64 = 0;

struct Video {
    path: PathBuf,
    /// `(episode index in the truth, first frame in the file)`.
    episodes: Vec<(usize, u64)>,
}

fn head_videos(root: &Path, truth: &GroundTruth) -> Vec<Video> {
    let mut videos = Vec::new();
    let mut intern: BTreeMap<String, Vec<(String, usize)>> = BTreeMap::new();
    for (i, e) in truth.episodes.iter().enumerate() {
        if e.outcome == TruthOutcome::Rejected {
            continue;
        }
        let one = |path: PathBuf| Video {
            path,
            episodes: vec![(i, 0)],
        };
        match e.source.as_str() {
            "egocentric" => videos.push(one(root
                .join("egocentric")
                .join(format!("{}.mp4", e.native_id)))),
            "agibot" => videos.push(one(root
                .join("agibot/observations")
                .join(&e.native_id)
                .join("videos/head_color.mp4"))),
            "robocoin" => {
                let (dataset, episode) = e.native_id.split_once('/').expect("dataset/episode");
                let key = if dataset.starts_with("Cobot") {
                    "cam_high"
                } else {
                    "ego_view"
                };
                videos.push(one(root.join(format!(
                    "robocoin/{dataset}/videos/chunk-000/observation.images.{key}/{episode}.mp4"
                ))));
            }
            "interndata" => {
                let (dataset, _) = e.native_id.split_once('/').expect("dataset/episode");
                intern
                    .entry(dataset.to_string())
                    .or_default()
                    .push((e.native_id.clone(), i));
            }
            _ => {}
        }
    }
    // InternData-A1 (LeRobot v3.0): three episodes per video file, concatenated in index order.
    for (dataset, mut eps) in intern {
        eps.sort();
        for (file_index, chunk) in eps.chunks(3).enumerate() {
            let mut offset = 0;
            let mut episodes = Vec::new();
            for (_, i) in chunk {
                episodes.push((*i, offset));
                offset += truth.episodes[*i].native_frames;
            }
            videos.push(Video {
                path: root.join(format!(
                    "interndata/{dataset}/videos/images.rgb.head/chunk-000/file-{file_index:03}.mp4"
                )),
                episodes,
            });
        }
    }
    videos
}

fn bytes_feature<'a>(ex: &'a Example, key: &str) -> &'a [Vec<u8>] {
    match ex.feature(key).and_then(|f| f.kind.as_ref()) {
        Some(Kind::BytesList(b)) => &b.value,
        _ => panic!("feature {key} is not a bytes list"),
    }
}

/// DROID head-camera findings on the target grid, by native id.
fn droid_findings(
    root: &Path,
    truth: &GroundTruth,
    rules: &VisionRules,
) -> BTreeMap<usize, Vec<Finding>> {
    let dir = root.join("droid/1.0.1");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(".tfrecord-"))
        .collect();
    files.sort();
    let mut out = BTreeMap::new();
    for f in files {
        for rec in TfRecordReader::open(&f).unwrap() {
            let (_, payload) = rec.unwrap();
            let ex = Example::parse(&payload).unwrap();
            let id = String::from_utf8(bytes_feature(&ex, "episode_metadata/file_path")[0].clone())
                .unwrap();
            let i = truth
                .episodes
                .iter()
                .position(|e| e.source == "droid" && e.native_id == id)
                .unwrap_or_else(|| panic!("{id} is not in the truth"));
            let e = &truth.episodes[i];
            let images = bytes_feature(&ex, "steps/observation/exterior_image_1_left");
            let m = jpeg_metrics(images.iter().map(Vec::as_slice), e.native_fps, &f);
            assert_eq!(m.frames.len() as u64, e.native_frames, "{id}");
            let native = rules.detect(&m.frames, m.failure.as_ref(), 0, e.native_frames);
            let ts: Vec<f64> = (0..e.native_frames)
                .map(|k| k as f64 / e.native_fps)
                .collect();
            let grid = wamdata_manifests::resample::resample(&ts, e.target_fps, 0.5 / e.native_fps)
                .unwrap();
            assert_eq!(grid.source_index.len() as u64, e.target_frames, "{id}");
            out.insert(i, to_target_grid(&native, &grid.source_index));
        }
    }
    out
}

/// Truth removals the vision rules own (language drops the whole episode; it is scored by its
/// unit tests, the annotation coming from ingest's episode manifest).
fn expected(e: &TruthEpisode) -> Vec<(FrameRange, Reason)> {
    e.removed
        .iter()
        .filter(|r| r.reason.code().starts_with("vision.") && r.reason != Reason::InvalidLanguage)
        .map(|r| (r.frames, r.reason))
        .collect()
}

/// How many frames a found frozen run may start after the truth's: the encoder refines a held
/// picture over its first frames (x264 CRF 23, one key frame a second, on the egocentric
/// sample: differences 0.13–0.76 over 2–4 frames, while the slow head motion before the freeze
/// differs by 0.06–0.56 per frame), so no frame statistic tells those frames from the motion
/// before them (docs/sample-data.md, Known limits). A run found early is still a miss.
const FROZEN_START_LAG: u64 = 4;

/// Whether found range `a` matches true range `b` of `reason`: both boundaries within one
/// frame, a frozen run's start up to [`FROZEN_START_LAG`] late.
fn close(a: FrameRange, b: FrameRange, reason: Reason) -> bool {
    let start = if reason == Reason::FrozenFrames {
        a.start + 1 >= b.start && a.start <= b.start + FROZEN_START_LAG
    } else {
        a.start.abs_diff(b.start) <= 1
    };
    start && a.end.abs_diff(b.end) <= 1
}

#[derive(Default)]
struct Score {
    truth: usize,
    found: usize,
    matched_truth: usize,
    matched_found: usize,
    /// Frame counts: found and true, found only, true only (frames within one of a true
    /// boundary are not counted either way).
    frames_tp: u64,
    frames_fp: u64,
    frames_fn: u64,
}

/// Adds the frame-level counts of one episode to `scores`.
fn score_frames(
    scores: &mut BTreeMap<&'static str, Score>,
    want: &[(FrameRange, Reason)],
    found: &[Finding],
) {
    let mut reasons: Vec<Reason> = want
        .iter()
        .map(|(_, r)| *r)
        .chain(found.iter().map(|f| f.reason))
        .collect();
    reasons.sort();
    reasons.dedup();
    for reason in reasons {
        let truth_r: Vec<FrameRange> = want
            .iter()
            .filter(|(_, r)| *r == reason)
            .map(|(r, _)| *r)
            .collect();
        let found_r: Vec<FrameRange> = found
            .iter()
            .filter(|f| f.reason == reason)
            .map(|f| f.range)
            .collect();
        let inside =
            |k: u64, ranges: &[FrameRange]| ranges.iter().any(|r| (r.start..r.end).contains(&k));
        let end = truth_r
            .iter()
            .chain(&found_r)
            .map(|r| r.end)
            .max()
            .unwrap_or(0);
        let s = scores.entry(reason.code()).or_default();
        for k in 0..end {
            let t = inside(k, &truth_r);
            let f = inside(k, &found_r);
            let near_boundary = truth_r
                .iter()
                .any(|r| k + 1 >= r.start && k <= r.start || k + 1 >= r.end && k <= r.end);
            match (t, f) {
                (true, true) => s.frames_tp += 1,
                (false, true) if !near_boundary => s.frames_fp += 1,
                (true, false) if !near_boundary => s.frames_fn += 1,
                _ => {}
            }
        }
    }
}

#[test]
fn vision_rules_match_the_ground_truth() {
    let root = tiny_sample(SEED);
    let truth = GroundTruth::from_json(
        &std::fs::read(root.join("ground_truth.json")).unwrap(),
        "ground_truth.json",
    )
    .unwrap();
    let rules = VisionRulesConfig::default().build();
    let mut per_episode: BTreeMap<usize, Vec<Finding>> = BTreeMap::new();
    // Two videos at a time (one decoder thread each).
    let videos = head_videos(&root, &truth);
    let decoded: Vec<StreamMetrics> = std::thread::scope(|scope| {
        let halves: Vec<_> = videos
            .chunks(videos.len().div_ceil(2).max(1))
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|v| {
                            decode_metrics(&v.path, &DecodeConfig::default())
                                .unwrap_or_else(|e| panic!("{e}"))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves
            .into_iter()
            .flat_map(|h| h.join().expect("decoding thread"))
            .collect()
    });
    for (v, m) in videos.iter().zip(&decoded) {
        let total: u64 = v
            .episodes
            .iter()
            .map(|(i, _)| truth.episodes[*i].native_frames)
            .sum();
        if m.failure.is_none() {
            assert_eq!(
                m.frames.len() as u64,
                total,
                "{}: decoded frames vs the truth",
                v.path.display()
            );
        }
        for (i, offset) in &v.episodes {
            let e = &truth.episodes[*i];
            let lo = (*offset as usize).min(m.frames.len());
            let hi = ((offset + e.native_frames) as usize).min(m.frames.len());
            per_episode.insert(
                *i,
                rules.detect(
                    &m.frames[lo..hi],
                    m.failure.as_ref(),
                    *offset,
                    e.native_frames,
                ),
            );
        }
    }

    per_episode.extend(droid_findings(&root, &truth, &rules));
    // Egocentric: HandsOutOfView from the HDF5's hand confidences (native = target grid).
    let hands = HandsOutOfView::default();
    for (i, e) in truth.episodes.iter().enumerate() {
        if e.source != "egocentric" || e.outcome == TruthOutcome::Rejected {
            continue;
        }
        let c = read_confidences(
            &root
                .join("egocentric")
                .join(format!("{}.hdf5", e.native_id)),
        )
        .unwrap_or_else(|err| panic!("{err}"));
        assert_eq!(c.frames as u64, e.native_frames, "{}", e.native_id);
        let found = per_episode.entry(i).or_default();
        found.extend(hands.detect(&c).into_iter().map(|range| Finding {
            range,
            reason: Reason::HandsOutOfView,
        }));
        found.sort_by_key(|f| (f.range.start, f.range.end));
    }

    let mut scores: BTreeMap<&'static str, Score> = BTreeMap::new();
    let mut failures = Vec::new();
    let mut lines = Vec::new();
    for (i, found) in &per_episode {
        let e = &truth.episodes[*i];
        if e.source == "agibot" {
            // Only the undecodable drop is scored here.
            let want = e.reason == Some(Reason::Undecodable);
            let got = found.iter().any(|f| f.reason == Reason::Undecodable);
            let s = scores.entry(Reason::Undecodable.code()).or_default();
            s.truth += want as usize;
            s.found += got as usize;
            s.matched_truth += (want && got) as usize;
            s.matched_found += (want && got) as usize;
            if want != got {
                failures.push(format!(
                    "{}: undecodable expected {want}, found {got}",
                    e.native_id
                ));
            }
            lines.push(format!(
                "  {:<44} {:?}",
                e.native_id,
                found
                    .iter()
                    .filter(|f| f.reason == Reason::Undecodable)
                    .map(|f| f.range)
                    .collect::<Vec<_>>()
            ));
            continue;
        }
        let want = expected(e);
        lines.push(format!(
            "  {:<44} truth {:?}\n  {:<44} found {:?}",
            e.native_id,
            want.iter()
                .map(|(r, why)| (r.start, r.end, why.code()))
                .collect::<Vec<_>>(),
            "",
            found
                .iter()
                .map(|f| (f.range.start, f.range.end, f.reason.code()))
                .collect::<Vec<_>>()
        ));
        score_frames(&mut scores, &want, found);
        let mut ok_reasons: BTreeMap<Reason, bool> = BTreeMap::new();
        for (r, why) in &want {
            let hit = found
                .iter()
                .any(|f| f.reason == *why && close(f.range, *r, *why));
            let s = scores.entry(why.code()).or_default();
            s.truth += 1;
            s.matched_truth += hit as usize;
            *ok_reasons.entry(*why).or_insert(true) &= hit;
        }
        for f in found {
            let hit = want
                .iter()
                .any(|(r, why)| f.reason == *why && close(f.range, *r, *why));
            let s = scores.entry(f.reason.code()).or_default();
            s.found += 1;
            s.matched_found += hit as usize;
            *ok_reasons.entry(f.reason).or_insert(true) &= hit;
        }
        for (reason, ok) in ok_reasons {
            if !ok {
                failures.push(format!(
                    "{}: {} does not match the truth",
                    e.native_id,
                    reason.code()
                ));
            }
        }
    }
    println!(
        "per episode (native frames, [start, end)):\n{}",
        lines.join("\n")
    );
    println!(
        "\nranges: matched when both boundaries are within 1 frame (a frozen run may start up to 4 late); frames: those within 1 frame \
         of a true boundary not counted\n{:<28} {:>5} {:>5} {:>9} {:>6} | {:>9} {:>9} {:>6}",
        "rule", "truth", "found", "precision", "recall", "frames tp", "precision", "recall"
    );
    let ratio = |a: u64, b: u64| if b == 0 { 1.0 } else { a as f64 / b as f64 };
    for (code, s) in &scores {
        let p = ratio(s.matched_found as u64, s.found as u64);
        let r = ratio(s.matched_truth as u64, s.truth as u64);
        let fp = ratio(s.frames_tp, s.frames_tp + s.frames_fp);
        let fr = ratio(s.frames_tp, s.frames_tp + s.frames_fn);
        println!(
            "{code:<28} {:>5} {:>5} {p:>9.3} {r:>6.3} | {:>9} {fp:>9.3} {fr:>6.3}",
            s.truth, s.found, s.frames_tp
        );
    }
    assert!(
        failures.is_empty(),
        "vision rules vs ground truth:\n{}",
        failures.join("\n")
    );
}
