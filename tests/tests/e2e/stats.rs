//! `wamdata stats` end to end, with the real binary: on the tiny sample's episode manifest (the
//! numbers per source and sub-dataset against values computed here from `ground_truth.json`), on
//! a curated manifest written with the manifests API (removal frames and hours per reason, clip
//! windows, computed here from the rows), on the plan `wamdata mix` makes of it (against
//! `plan.json`), on a shard set `wamdata shard` writes from a cut of that plan (against its
//! `index.json` and `index.parquet`, read here with serde_json and the shards' table reader),
//! thread-count independence, errors, and a snapshot of the JSON key structure.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use serde_json::Value;
use wamdata_manifests::Reason;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest};
use wamdata_manifests::curated::{CuratedRecord, FrameRange, Outcome, Removal, write_curated};
use wamdata_manifests::episode::{EpisodeRecord, read_episodes};
use wamdata_manifests::ground_truth::{GroundTruth, TruthOutcome};
use wamdata_manifests::plan::{PlanRecord, PlanSegment, read_plan, write_plan};
use wamdata_tests::{tiny_episodes, tiny_sample, wamdata, wamdata_ok};

const SEED: u64 = 0;

/// The tiny sample and its episode manifest (ingested once for every test process,
/// `wamdata_tests::tiny_episodes`; only read here), and a work directory of this process:
/// (sample dir, manifest dir, the work tempdir).
fn ingested() -> &'static (PathBuf, PathBuf, tempfile::TempDir) {
    static DIRS: std::sync::OnceLock<(PathBuf, PathBuf, tempfile::TempDir)> =
        std::sync::OnceLock::new();
    DIRS.get_or_init(|| {
        (
            tiny_sample(SEED),
            tiny_episodes(SEED),
            tempfile::tempdir().unwrap(),
        )
    })
}

fn stats_json(dir: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["--quiet", "--json", "stats", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    serde_json::from_str(&wamdata_ok(&args)).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// numpy's default (linear) quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The group of `report` whose key fields equal `key` (source, sub_dataset, embodiment).
fn group<'a>(report: &'a Value, key: [Option<&str>; 3]) -> &'a Value {
    report["groups"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| {
            ["source", "sub_dataset", "embodiment"]
                .iter()
                .zip(key)
                .all(|(k, v)| g[*k].as_str() == v)
        })
        .unwrap_or_else(|| panic!("no group {key:?} in {:#}", report["groups"]))
}

#[derive(Default, Debug)]
struct Expected {
    episodes: u64,
    native_frames: u64,
    target_frames: u64,
    native_hours: f64,
    target_hours: f64,
    lengths: Vec<f64>,
}

fn check_group(g: &Value, e: &Expected, what: &str) {
    assert_eq!(g["episodes"], e.episodes, "{what}: episodes");
    assert_eq!(
        g["frames"]["native"], e.native_frames,
        "{what}: native frames"
    );
    assert_eq!(
        g["frames"]["target"], e.target_frames,
        "{what}: target frames"
    );
    let (nh, th) = (
        g["hours"]["native"].as_f64().unwrap(),
        g["hours"]["target"].as_f64().unwrap(),
    );
    assert!(
        close(nh, e.native_hours),
        "{what}: native hours {nh} vs {}",
        e.native_hours
    );
    assert!(
        close(th, e.target_hours),
        "{what}: target hours {th} vs {}",
        e.target_hours
    );
    let mut sorted = e.lengths.clone();
    sorted.sort_by(f64::total_cmp);
    let len = &g["length"]["frames"];
    let mean = sorted.iter().sum::<f64>() / sorted.len() as f64;
    for (key, want) in [
        ("mean", mean),
        ("median", quantile(&sorted, 0.5)),
        ("p95", quantile(&sorted, 0.95)),
        ("min", sorted[0]),
        ("max", sorted[sorted.len() - 1]),
    ] {
        let got = len[key].as_f64().unwrap();
        assert!(close(got, want), "{what}: length {key} {got} vs {want}");
    }
}

#[test]
fn stats_of_the_episode_manifest_match_the_ground_truth() {
    let (sample, episodes, _) = ingested();
    let truth: GroundTruth =
        serde_json::from_slice(&std::fs::read(sample.join("ground_truth.json")).unwrap()).unwrap();
    // Independently: every episode that is not rejected at ingest, at its two rates.
    let mut by_source: BTreeMap<String, Expected> = BTreeMap::new();
    let mut by_sub: BTreeMap<(String, String), Expected> = BTreeMap::new();
    let mut total = Expected::default();
    let mut empty_language = 0;
    for e in truth
        .episodes
        .iter()
        .filter(|e| e.outcome != TruthOutcome::Rejected)
    {
        for x in [
            by_source.entry(e.source.clone()).or_default(),
            by_sub
                .entry((e.source.clone(), e.sub_dataset.clone()))
                .or_default(),
            &mut total,
        ] {
            x.episodes += 1;
            x.native_frames += e.native_frames;
            x.target_frames += e.target_frames;
            x.native_hours += e.native_frames as f64 / e.native_fps / 3600.0;
            x.target_hours += e.target_frames as f64 / e.target_fps / 3600.0;
            x.lengths.push(e.target_frames as f64);
        }
        if e.defects.iter().any(|d| d.kind == "empty_language") {
            empty_language += 1;
        }
    }
    assert!(by_source.len() >= 4 && total.episodes > 30, "{by_source:?}");

    let r = stats_json(episodes, &[]);
    assert_eq!(r["format"], "wamdata.stats");
    assert_eq!(r["format_version"], 1);
    assert_eq!(
        (r["kind"].as_str(), r["by"].as_str()),
        (Some("episodes"), Some("source"))
    );
    check_group(&r["total"], &total, "total");
    assert_eq!(r["groups"].as_array().unwrap().len(), by_source.len());
    for (source, e) in &by_source {
        check_group(group(&r, [Some(source), None, None]), e, source);
    }
    let native_fps: Vec<f64> = r["total"]["fps"]["native"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let mut want_fps: Vec<f64> = truth.episodes.iter().map(|e| e.native_fps).collect();
    want_fps.sort_by(f64::total_cmp);
    want_fps.dedup();
    assert_eq!(native_fps, want_fps);
    // Media: every episode has a head camera; the planted empty instruction is counted.
    let media = &r["total"]["media"];
    assert_eq!(media["cameras"]["head"], total.episodes);
    assert_eq!(media["language"]["empty"], empty_language);
    let streams: u64 = media["codecs"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(media["camera_streams"], streams);
    assert!(media["codecs"]["h264"].as_u64().unwrap() > 0, "{media:#}");

    // Rejected at ingest: in rejects.parquet, counted apart.
    let mut rejected: BTreeMap<String, u64> = BTreeMap::new();
    for e in truth
        .episodes
        .iter()
        .filter(|e| e.outcome == TruthOutcome::Rejected)
    {
        *rejected
            .entry(
                e.reason
                    .expect("a rejected episode has a reason")
                    .code()
                    .to_string(),
            )
            .or_default() += 1;
    }
    assert_eq!(r["rejects"]["episodes"], rejected.values().sum::<u64>());
    assert_eq!(
        r["rejects"]["by_reason"],
        serde_json::to_value(&rejected).unwrap()
    );

    let r = stats_json(episodes, &["--by", "sub_dataset"]);
    assert_eq!(r["groups"].as_array().unwrap().len(), by_sub.len());
    for ((source, sub), e) in &by_sub {
        check_group(
            group(&r, [Some(source), Some(sub), None]),
            e,
            &format!("{source}/{sub}"),
        );
    }
    check_group(&r["total"], &total, "total by sub_dataset");
}

#[test]
fn signal_statistics_cover_every_valid_value() {
    let (_, episodes, _) = ingested();
    let records = read_manifest(episodes);
    let r = stats_json(episodes, &["--by", "embodiment"]);
    let s = &r["signals"];
    assert_eq!(s["status"], "computed", "{s:#}");
    let target_frames: u64 = records.iter().map(|e| e.num_target_frames).sum();
    assert_eq!(s["episodes"], records.len());
    assert_eq!(s["frames"], target_frames);
    // Computed here from the signal tables themselves: valid values per slot, and their mean.
    let mut count: BTreeMap<(String, &str, usize), (u64, f64)> = BTreeMap::new();
    for e in &records {
        let p = episodes.join(&e.signals_uri);
        let t = wamdata_manifests::signals::read_signals(
            Bytes::from(std::fs::read(&p).unwrap()),
            &p.display().to_string(),
        )
        .unwrap();
        for (what, values, masks) in [
            ("action", &t.action, &t.action_mask),
            ("state", &t.state, &t.state_mask),
        ] {
            for (v, m) in values.iter().zip(masks) {
                for slot in m.indices() {
                    let c = count.entry((e.embodiment.clone(), what, slot)).or_default();
                    c.0 += 1;
                    c.1 += f64::from(v[slot]);
                }
            }
        }
    }
    let mut seen = 0;
    for g in s["stats"].as_array().unwrap() {
        let emb = g["embodiment"].as_str().unwrap();
        for what in ["action", "state"] {
            for st in g[what].as_array().unwrap() {
                let slot = st["slot"].as_u64().unwrap() as usize;
                let (n, sum) = count[&(emb.to_string(), what, slot)];
                assert_eq!(st["count"], n, "{emb} {what} slot {slot}");
                let mean = st["mean"].as_f64().unwrap();
                assert!((mean - sum / n as f64).abs() < 1e-9, "{emb} {what} {slot}");
                assert!(st["q01"].as_f64() <= st["q99"].as_f64());
                assert!(st["min"].as_f64() <= st["q01"].as_f64());
                seen += 1;
            }
        }
    }
    assert_eq!(
        seen,
        count.len(),
        "every (embodiment, vector, slot) with a valid value"
    );
    // Slot fill: the human embodiment fills nothing (egocentric: fully masked); every fill's
    // slot count matches the slots seen valid.
    for f in s["slot_fill"].as_array().unwrap() {
        let emb = f["embodiment"].as_str().unwrap();
        for what in ["action", "state"] {
            let n = count
                .keys()
                .filter(|(e, w, _)| e == emb && *w == what)
                .count();
            assert_eq!(f[what]["count"], n, "{emb} {what}: {f:#}");
        }
        if emb == "human" {
            assert_eq!(f["action"]["slots"], "");
        }
    }
    // `--no-signals` skips them and says so; the rest of the report is unchanged.
    let skipped = stats_json(episodes, &["--by", "embodiment", "--no-signals"]);
    assert_eq!(skipped["signals"]["status"], "skipped");
    assert_eq!(skipped["signals"]["stats"], serde_json::json!([]));
    assert_eq!(skipped["total"], r["total"]);
}

fn read_manifest(dir: &Path) -> Vec<EpisodeRecord> {
    read_episodes(
        Bytes::from(std::fs::read(dir.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap()
}

/// A curated manifest of the ingested episodes: every third kept whole, every third trimmed
/// (idle head [0, 10), idle tail [n − 20, n), a spike [n − 25, n − 15) overlapping the tail),
/// every third dropped (excessive removal, listing a black range as its evidence).
fn curated_rows(episodes: &[EpisodeRecord]) -> Vec<CuratedRecord> {
    episodes
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let n = e.num_target_frames;
            let mut r = CuratedRecord::kept_whole(
                e.episode_id.clone(),
                &e.source,
                &e.sub_dataset,
                &e.embodiment,
                e.source_type,
                e.target_fps,
                n,
            );
            let removal = |start, end, reason| Removal {
                range: FrameRange { start, end },
                reason,
                camera: None,
            };
            match i % 3 {
                0 => {}
                1 => {
                    r.outcome = Outcome::Trimmed;
                    r.segments = vec![FrameRange {
                        start: 10,
                        end: n - 25,
                    }];
                    r.removed = vec![
                        removal(0, 10, Reason::IdleHead),
                        removal(n - 20, n, Reason::IdleTail),
                        removal(n - 25, n - 15, Reason::SpikeOutlier),
                    ];
                }
                _ => {
                    r.outcome = Outcome::Dropped;
                    r.drop_reason = Some(Reason::ExcessiveRemoval);
                    r.segments.clear();
                    r.removed = vec![removal(0, 5, Reason::BlackFrames)];
                }
            }
            r
        })
        .collect()
}

fn write_curated_dir(dir: &Path, rows: &[CuratedRecord], with_manifest: bool) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("curated.parquet"),
        write_curated(rows, "curated.parquet").unwrap(),
    )
    .unwrap();
    if with_manifest {
        let m = ArtifactManifest::new(ArtifactKind::Curated, "curate", "0", Value::Null);
        std::fs::write(dir.join("wamdata.json"), m.to_json_bytes()).unwrap();
    }
}

/// Clip windows of a segment of `len` frames: T frames at stride s span (T − 1)·s + 1 frames,
/// one window per start position that fits (window stride 1).
fn windows(len: u64, t: u64, s: u64) -> u64 {
    let span = (t - 1) * s + 1;
    if len < span { 0 } else { len - span + 1 }
}

#[test]
fn stats_of_a_curated_manifest_count_removals_per_reason() {
    let (_, episodes, tmp) = ingested();
    let records = read_manifest(episodes);
    let rows = curated_rows(&records);
    let dir = tmp.path().join("curated-stats");
    write_curated_dir(&dir, &rows, true);

    // Expected, from the rows as constructed.
    let hours = |f: u64, r: &CuratedRecord| f as f64 / r.target_fps / 3600.0;
    let mut want: BTreeMap<(&str, &str), (u64, u64, f64)> = BTreeMap::new(); // episodes, frames, hours
    let (mut kept_frames, mut windows_default, mut windows_small) = (0u64, 0u64, 0u64);
    for r in &rows {
        for s in &r.segments {
            kept_frames += s.len();
            windows_default += windows(s.len(), 33, 4);
            windows_small += windows(s.len(), 9, 2);
        }
        let mut add = |kind, reason: Reason, frames: u64| {
            let w = want.entry((kind, reason.code())).or_default();
            w.0 += 1;
            w.1 += frames;
            w.2 += hours(frames, r);
        };
        match r.outcome {
            Outcome::Kept => {}
            Outcome::Trimmed => {
                add("removed", Reason::IdleHead, 10);
                add("removed", Reason::IdleTail, 20);
                add("removed", Reason::SpikeOutlier, 10);
            }
            Outcome::Dropped => add("dropped", Reason::ExcessiveRemoval, r.num_frames),
        }
    }
    let total_frames: u64 = rows.iter().map(|r| r.num_frames).sum();

    let rep = stats_json(&dir, &[]);
    assert_eq!(rep["kind"], "curated");
    assert_eq!(rep["geometry"]["frames"], 33);
    let t = &rep["total"];
    let c = &t["curation"];
    assert_eq!(t["episodes"], rows.len());
    assert_eq!(t["frames"]["target"], total_frames);
    assert_eq!(t["frames"]["native"], Value::Null);
    assert_eq!(
        c["kept"],
        rows.iter().filter(|r| r.outcome == Outcome::Kept).count()
    );
    assert_eq!(c["dropped"], rows.len() / 3);
    assert_eq!(c["kept_frames"], kept_frames);
    assert_eq!(c["removed_frames"], total_frames - kept_frames);
    assert_eq!(t["windows"]["windows"], windows_default);
    let got: BTreeMap<(String, String), (u64, u64, f64)> = c["reasons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| {
            (
                (
                    x["kind"].as_str().unwrap().to_string(),
                    x["reason"].as_str().unwrap().to_string(),
                ),
                (
                    x["episodes"].as_u64().unwrap(),
                    x["frames"].as_u64().unwrap(),
                    x["hours"].as_f64().unwrap(),
                ),
            )
        })
        .collect();
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for ((kind, reason), (eps, frames, h)) in &want {
        let g = got[&(kind.to_string(), reason.to_string())];
        assert_eq!((g.0, g.1), (*eps, *frames), "{kind} {reason}");
        assert!(close(g.2, *h), "{kind} {reason}: hours {} vs {h}", g.2);
    }
    // The black range listed by the dropped rows is evidence, not counted again.
    assert!(!got.contains_key(&("removed".into(), "vision.black_frames".into())));
    // Per source, the groups add up to the total.
    let sum: u64 = rep["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["curation"]["kept_frames"].as_u64().unwrap())
        .sum();
    assert_eq!(sum, kept_frames);
    // Another geometry: T = 9 at stride 2.
    let small = stats_json(
        &dir,
        &[
            "--clip-frames",
            "9",
            "--video-stride",
            "2",
            "--action-horizon",
            "8",
        ],
    );
    assert_eq!(small["total"]["windows"]["windows"], windows_small);
    assert_eq!(small["geometry"]["video_stride"], 2);
    // The human output: aligned tables with thousands separators.
    let text = wamdata_ok(&["stats", dir.to_str().unwrap()]);
    assert!(
        text.contains("removals by reason")
            && text.contains("curate.excessive_removal")
            && text.contains("signal.idle_head"),
        "{text}"
    );
}

#[test]
fn stats_of_a_plan_match_plan_json() {
    let (_, episodes, tmp) = ingested();
    let rows = curated_rows(&read_manifest(episodes));
    let curated = tmp.path().join("curated-for-plan");
    // No wamdata.json: the kind comes from the table present.
    write_curated_dir(&curated, &rows, false);
    let plan = tmp.path().join("plan");
    wamdata_ok(&[
        "--quiet",
        "mix",
        "--in",
        curated.to_str().unwrap(),
        "--out",
        plan.to_str().unwrap(),
    ]);
    let summary: Value =
        serde_json::from_slice(&std::fs::read(plan.join("plan.json")).unwrap()).unwrap();
    let rep = stats_json(&plan, &[]);
    assert_eq!(rep["kind"], "plan");
    assert_eq!(rep["geometry"], summary["geometry"]);
    let t = &rep["total"];
    assert_eq!(t["episodes"], summary["sampled_episodes"]);
    assert_eq!(t["frames"]["target"], summary["sampled_frames"]);
    assert_eq!(t["windows"]["windows"], summary["sampled_windows"]);
    assert_eq!(rep["plan"]["sampled_windows"], summary["sampled_windows"]);
    for s in summary["sources"].as_array().unwrap() {
        if s["sampled_episodes"] == 0 {
            continue;
        }
        let g = group(&rep, [s["source"].as_str(), None, None]);
        assert_eq!(g["episodes"], s["sampled_episodes"]);
        assert_eq!(g["frames"]["target"], s["sampled_frames"]);
        let (h, want) = (
            g["hours"]["target"].as_f64().unwrap(),
            s["sampled_hours"].as_f64().unwrap(),
        );
        assert!(close(h, want), "{}: {h} vs {want}", s["source"]);
        let (share, want) = (
            g["windows"]["window_share_pct"].as_f64().unwrap(),
            s["window_share_pct"].as_f64().unwrap(),
        );
        assert!((share - want).abs() < 1e-9, "{share} vs {want}");
    }
    let text = wamdata_ok(&["stats", plan.to_str().unwrap()]);
    assert!(
        text.contains("mixture plan") && text.contains("window %"),
        "{text}"
    );
}

/// A shard set written by `wamdata shard` under `base/shards-<name>`: the ingested episodes,
/// curated (`curated_rows`), mixed, the plan cut to the first two windowed episodes of each
/// source (a fast test), every segment in a shard of its own (`max_shard_bytes` = 4096), so a
/// source with two segments has two shards.
fn shard_set(base: &Path, name: &str) -> (PathBuf, Vec<PlanRecord>) {
    let (_, episodes, _) = ingested();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let curated = base.join(format!("curated-shards-{name}"));
    write_curated_dir(&curated, &curated_rows(&read_manifest(episodes)), true);
    let full = base.join(format!("plan-full-{name}"));
    wamdata_ok(&["--quiet", "mix", "--in", &s(&curated), "--out", &s(&full)]);
    let rows = read_plan(
        Bytes::from(std::fs::read(full.join("plan.parquet")).unwrap()),
        "plan.parquet",
    )
    .unwrap();
    // Episodes whose video cannot be decoded (the sample's planted corrupt files) are left
    // out: any real curation drops them, and the synthetic one above keeps every episode.
    let truth: Value =
        serde_json::from_slice(&std::fs::read(ingested().0.join("ground_truth.json")).unwrap())
            .unwrap();
    let undecodable: Vec<&str> = truth["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["reason"] == "vision.undecodable")
        .map(|e| e["episode_id"].as_str().unwrap())
        .collect();
    let mut keep: Vec<PlanRecord> = Vec::new();
    for r in rows {
        if undecodable.contains(&r.episode_id.as_str()) {
            continue;
        }
        if r.windows() > 0 && keep.iter().filter(|k| k.source == r.source).count() < 2 {
            keep.push(r);
        }
    }
    assert!(
        keep.len() >= 6,
        "two episodes of most sources: {}",
        keep.len()
    );
    let plan = base.join(format!("plan-cut-{name}"));
    std::fs::create_dir_all(&plan).unwrap();
    std::fs::write(
        plan.join("plan.parquet"),
        write_plan(&keep, "plan.parquet").unwrap(),
    )
    .unwrap();
    std::fs::copy(full.join("plan.json"), plan.join("plan.json")).unwrap();
    let m = ArtifactManifest::new(ArtifactKind::Plan, "mix", "test", Value::Null);
    std::fs::write(plan.join("wamdata.json"), m.to_json_bytes()).unwrap();
    let cfg = base.join(format!("shard-{name}.toml"));
    std::fs::write(&cfg, "max_shard_bytes = 4096\n").unwrap();
    let out = base.join(format!("shards-{name}"));
    wamdata_ok(&[
        "--quiet",
        "shard",
        "--plan",
        &s(&plan),
        "--out",
        &s(&out),
        "--episodes",
        &s(episodes),
        "--config",
        &s(&cfg),
    ]);
    (out, keep)
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

#[test]
fn stats_of_a_shard_set_match_its_index() {
    let (_, _, tmp) = ingested();
    let (dir, plan) = shard_set(tmp.path(), "stats");
    let index: Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    // What the shards store: every planned segment holding a window.
    let segs: Vec<(&PlanRecord, PlanSegment)> = plan
        .iter()
        .flat_map(|r| r.segments.iter().map(move |s| (r, *s)))
        .filter(|(_, s)| s.windows > 0)
        .collect();
    let rep = stats_json(&dir, &[]);
    assert_eq!(rep["kind"], "shards");
    assert_eq!(rep["format_version"], 1);
    assert_eq!(rep["geometry"], index["geometry"]);
    let sh = &rep["shards"];
    assert_eq!(sh["set_digest"], index["set_digest"]);
    assert_eq!(sh["order_digest"], index["order"]["set_digest"]);
    assert_eq!(sh["canvas"], index["canvas"]);
    assert_eq!(sh["frame_codec"], index["frame_codec"]);
    assert_eq!(sh["shard_bytes"], index["shard_bytes"]);
    assert_eq!(
        u(&sh["n_shards"]),
        index["shards"].as_array().unwrap().len() as u64
    );
    assert_eq!(sh["index_rows"], index["segments"]["rows"]);
    let (n_frames, n_windows) = (u(&index["n_frames"]), u(&index["n_windows"]));
    let bpf = sh["bytes_per_frame"].as_f64().unwrap();
    assert!(
        close(bpf, u(&index["shard_bytes"]) as f64 / n_frames as f64),
        "{bpf}"
    );

    let t = &rep["total"];
    assert_eq!(t["frames"]["target"], index["n_frames"]);
    assert_eq!(t["windows"]["windows"], index["n_windows"]);
    assert_eq!(t["windows"]["segments"], index["n_segments"]);
    assert_eq!(t["windows"]["short_segments"], 0);
    assert_eq!(t["storage"]["shards"], sh["n_shards"]);
    let sources = index["sources"].as_array().unwrap();
    assert_eq!(rep["groups"].as_array().unwrap().len(), sources.len());
    assert!(sources.len() >= 4, "{sources:?}");
    let mut block_total = 0;
    for src in sources {
        let name = src["source"].as_str().unwrap();
        let g = group(&rep, [Some(name), None, None]);
        assert_eq!(g["windows"]["segments"], src["n_segments"], "{name}");
        assert_eq!(g["frames"]["target"], src["n_frames"], "{name}");
        assert_eq!(g["windows"]["windows"], src["n_windows"], "{name}");
        assert_eq!(g["storage"]["shards"], src["n_shards"], "{name}");
        // Shards hold one source each: its shard files are its blocks plus a 16-byte header each.
        let bytes = u(&g["storage"]["bytes"]);
        assert_eq!(bytes + 16 * u(&src["n_shards"]), u(&src["bytes"]), "{name}");
        block_total += bytes;
        let frames = u(&src["n_frames"]) as f64;
        assert!(close(
            g["storage"]["bytes_per_frame"].as_f64().unwrap(),
            bytes as f64 / frames
        ));
        let fbpf = g["storage"]["frame_bytes_per_frame"].as_f64().unwrap();
        assert!(
            fbpf > 100.0 && fbpf < bytes as f64 / frames,
            "{name}: {fbpf}"
        );
        let share = g["windows"]["window_share_pct"].as_f64().unwrap();
        let want = 100.0 * u(&src["n_windows"]) as f64 / n_windows as f64;
        assert!(close(share, want), "{name}: {share} vs {want}");
        // Episodes and layouts from the plan's segments.
        let rows: Vec<_> = segs.iter().filter(|(r, _)| r.source == name).collect();
        let eps = plan.iter().filter(|r| r.source == name).count();
        assert_eq!(u(&g["episodes"]), eps as u64, "{name}");
        let layouts: u64 = g["storage"]["layouts"]
            .as_object()
            .unwrap()
            .values()
            .map(u)
            .sum();
        assert_eq!(layouts, rows.len() as u64, "{name}");
        let hours: f64 = rows
            .iter()
            .map(|(r, s)| (s.end - s.start) as f64 / r.target_fps / 3600.0)
            .sum();
        assert!(
            close(g["hours"]["target"].as_f64().unwrap(), hours),
            "{name}"
        );
    }
    assert_eq!(u(&t["storage"]["bytes"]), block_total);
    assert!(
        index["shards"].as_array().unwrap().len() > sources.len(),
        "a source has more than one shard"
    );

    // --by sub_dataset: per (source, sub-dataset) from the plan; bytes add up to the source's.
    let rep = stats_json(&dir, &["--by", "sub_dataset"]);
    let mut want: BTreeMap<(String, String), (u64, u64, u64)> = BTreeMap::new();
    for (r, s) in &segs {
        let w = want
            .entry((r.source.clone(), r.sub_dataset.clone()))
            .or_default();
        w.0 += 1;
        w.1 += s.end - s.start;
        w.2 += s.windows;
    }
    assert_eq!(rep["groups"].as_array().unwrap().len(), want.len());
    let mut bytes_per_source: BTreeMap<String, u64> = BTreeMap::new();
    for ((source, sub), (n_seg, frames, windows)) in &want {
        let g = group(&rep, [Some(source), Some(sub), None]);
        assert_eq!(u(&g["windows"]["segments"]), *n_seg);
        assert_eq!(u(&g["frames"]["target"]), *frames);
        assert_eq!(u(&g["windows"]["windows"]), *windows);
        *bytes_per_source.entry(source.clone()).or_default() += u(&g["storage"]["bytes"]);
    }
    for src in sources {
        let name = src["source"].as_str().unwrap();
        assert_eq!(
            bytes_per_source[name] + 16 * u(&src["n_shards"]),
            u(&src["bytes"]),
            "{name}"
        );
    }
    let rep = stats_json(&dir, &["--by", "embodiment"]);
    let windows: u64 = rep["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| u(&g["windows"]["windows"]))
        .sum();
    assert_eq!(windows, n_windows);

    let text = wamdata_ok(&["stats", dir.to_str().unwrap()]);
    assert!(
        text.contains("shard set")
            && text.contains("bytes/frame")
            && text.contains("head_wrists")
            && text.contains(index["set_digest"].as_str().unwrap()),
        "{text}"
    );
}

#[test]
fn stats_do_not_depend_on_the_thread_count() {
    let (_, episodes, _) = ingested();
    let run = |threads: &str| {
        wamdata_ok(&[
            "--quiet",
            "--json",
            "--threads",
            threads,
            "stats",
            episodes.to_str().unwrap(),
            "--by",
            "sub_dataset",
        ])
    };
    assert_eq!(run("1"), run("3"));
}

#[test]
fn stats_refuse_what_they_cannot_read() {
    let tmp = tempfile::tempdir().unwrap();
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = wamdata(&["stats", empty.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("empty") && err.contains("curated.parquet"),
        "{err}"
    );

    // A shard set's manifest without its index: the error names index.json.
    let shards = tmp.path().join("shards");
    std::fs::create_dir_all(&shards).unwrap();
    let m = ArtifactManifest::new(ArtifactKind::Shards, "shard", "0", Value::Null);
    std::fs::write(shards.join("wamdata.json"), m.to_json_bytes()).unwrap();
    let out = wamdata(&["stats", shards.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("index.json"), "{err}");

    // A curated.parquet that is not one: the error names the file.
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("curated.parquet"), b"not parquet").unwrap();
    let out = wamdata(&["stats", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("curated.parquet") && err.contains("Parquet"),
        "{err}"
    );

    let out = wamdata(&["stats", empty.to_str().unwrap(), "--by", "colour"]);
    assert_eq!(out.status.code(), Some(2));
}

/// The key structure of a JSON value: one line per path with its JSON type, sorted; arrays as the
/// union over their elements (`[]`), the maps whose keys are data (`cameras`, `resolutions`,
/// `codecs`, `by_source`, `by_reason`, a group's storage `layouts`) as `{*}`.
fn key_structure(v: &Value, path: &str, out: &mut std::collections::BTreeSet<String>) {
    let data_keyed = [
        "cameras",
        "resolutions",
        "codecs",
        "by_source",
        "by_reason",
        "layouts",
    ];
    match v {
        Value::Object(m) if data_keyed.iter().any(|k| path.ends_with(&format!(".{k}"))) => {
            out.insert(format!("{path}: {{*}}"));
            for x in m.values() {
                key_structure(x, &format!("{path}.*"), out);
            }
        }
        Value::Object(m) => {
            out.insert(format!("{path}: object"));
            for (k, x) in m {
                key_structure(x, &format!("{path}.{k}"), out);
            }
        }
        Value::Array(a) => {
            out.insert(format!("{path}: array"));
            for x in a {
                key_structure(x, &format!("{path}[]"), out);
            }
        }
        Value::Null => {
            out.insert(format!("{path}: null"));
        }
        Value::Bool(_) => {
            out.insert(format!("{path}: bool"));
        }
        Value::Number(_) => {
            out.insert(format!("{path}: number"));
        }
        Value::String(_) => {
            out.insert(format!("{path}: string"));
        }
    }
}

/// The snapshot: a change here is a change of the documented schema (docs/stats.md), which bumps
/// `format_version` when keys move or disappear.
const SCHEMA_SNAPSHOT: &str = include_str!("stats_schema.txt");

#[test]
fn stats_json_key_structure_matches_the_snapshot() {
    let (_, episodes, tmp) = ingested();
    let rows = curated_rows(&read_manifest(episodes));
    let curated = tmp.path().join("curated-schema");
    write_curated_dir(&curated, &rows, true);
    let plan = tmp.path().join("plan-schema");
    wamdata_ok(&[
        "--quiet",
        "mix",
        "--in",
        curated.to_str().unwrap(),
        "--out",
        plan.to_str().unwrap(),
    ]);
    let mut lines = Vec::new();
    let (shards, _) = shard_set(tmp.path(), "schema");
    for (name, dir) in [
        ("episodes", episodes),
        ("curated", &curated),
        ("plan", &plan),
        ("shards", &shards),
    ] {
        let r = stats_json(dir, &["--signals"]);
        let mut out = std::collections::BTreeSet::new();
        key_structure(&r, name, &mut out);
        lines.extend(out);
    }
    let got = lines.join("\n") + "\n";
    if std::env::var_os("WAMDATA_UPDATE_SNAPSHOTS").is_some() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e/stats_schema.txt");
        std::fs::write(p, &got).unwrap();
        return;
    }
    assert_eq!(
        got, SCHEMA_SNAPSHOT,
        "the stats JSON key structure changed: update docs/stats.md (and format_version if keys moved or went away), then run with WAMDATA_UPDATE_SNAPSHOTS=1"
    );
}
