//! Per-episode curation (`wamdata_curate::episode::curate_episode`: vision, egocentric and
//! signal rules, the visual cross-check, deletion and segments) against the tiny sample's
//! ground truth. The sample is ingested with the real binary (the episode manifest the tests
//! share, `wamdata_tests::tiny_episodes`); every episode's cameras are
//! measured in-process (`measure_episode`), the robots are calibrated from all their episodes,
//! and each episode is curated. Per rule, precision and recall are printed over the planted
//! ranges (both boundaries within one target frame) and over dropped episodes (the drop
//! reason); every rule (vision, egocentric, signal and deletion) must score 1.0 and every
//! episode's outcome and removed ranges must match.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use wamdata_curate::config::CurateConfig;
use wamdata_curate::episode::{EpisodeInputs, curate_episode};
use wamdata_curate::measure::{MeasureConfig, measure_episode, read_hands};
use wamdata_curate::signal::calibrate::CalibrationPartial;
use wamdata_manifests::Reason;
use wamdata_manifests::curated::{CuratedRecord, FrameRange, Outcome};
use wamdata_manifests::episode::{EpisodeRecord, SourceType, read_episodes};
use wamdata_manifests::ground_truth::{GroundTruth, TruthEpisode, TruthOutcome};
use wamdata_manifests::signals::{SignalTable, read_signals};
use wamdata_tests::{tiny_episodes, tiny_sample, wamdata_ok};

const SEED: u64 = 0;

fn close(a: FrameRange, b: FrameRange) -> bool {
    a.start.abs_diff(b.start) <= 1 && a.end.abs_diff(b.end) <= 1
}

#[derive(Default, Debug)]
struct Score {
    truth: usize,
    found: usize,
    matched_truth: usize,
    matched_found: usize,
}

impl Score {
    fn precision(&self) -> f64 {
        if self.found == 0 {
            1.0
        } else {
            self.matched_found as f64 / self.found as f64
        }
    }
    fn recall(&self) -> f64 {
        if self.truth == 0 {
            1.0
        } else {
            self.matched_truth as f64 / self.truth as f64
        }
    }
}

/// Found removals of one reason, adjacent or overlapping ranges merged (several cameras, or a
/// rule's range split by another's).
fn merged(found: &CuratedRecord, reason: Reason) -> Vec<FrameRange> {
    let mut r: Vec<FrameRange> = found
        .removed
        .iter()
        .filter(|x| x.reason == reason)
        .map(|x| x.range)
        .collect();
    r.sort();
    let mut out: Vec<FrameRange> = Vec::new();
    for x in r {
        match out.last_mut() {
            Some(l) if x.start <= l.end => l.end = l.end.max(x.end),
            _ => out.push(x),
        }
    }
    out
}

struct Curated {
    truth: GroundTruth,
    rows: Vec<(TruthEpisode, CuratedRecord)>,
}

fn read_table(dir: &Path, rec: &EpisodeRecord) -> SignalTable {
    let p = dir.join(&rec.signals_uri);
    read_signals(
        Bytes::from(std::fs::read(&p).unwrap()),
        &p.display().to_string(),
    )
    .unwrap()
}

fn curate_sample() -> Curated {
    let root = tiny_sample(SEED);
    let truth = GroundTruth::from_json(
        &std::fs::read(root.join("ground_truth.json")).unwrap(),
        "ground_truth.json",
    )
    .unwrap();
    // ingested once for every test process (`tiny_episodes`; only read here)
    let dir: PathBuf = tiny_episodes(SEED);
    let episodes = read_episodes(
        Bytes::from(std::fs::read(dir.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap();
    let cfg = CurateConfig::default();
    // Measure on two threads (one decoder thread each).
    let work: Vec<&EpisodeRecord> = episodes.iter().collect();
    let measured: Vec<_> = std::thread::scope(|s| {
        let parts: Vec<_> = work
            .chunks(work.len().div_ceil(2).max(1))
            .map(|part| {
                let dir = &dir;
                s.spawn(move || {
                    part.iter()
                        .map(|rec| {
                            let signals = read_table(dir, rec);
                            let cams = measure_episode(rec, &MeasureConfig::default())
                                .unwrap_or_else(|e| panic!("{e}"));
                            let hands = read_hands(rec).unwrap_or_else(|e| panic!("{e}"));
                            (signals, cams, hands)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        parts
            .into_iter()
            .flat_map(|p| p.join().expect("measuring thread"))
            .collect()
    });
    let mut partial = CalibrationPartial::default();
    for (rec, (signals, _, _)) in episodes.iter().zip(&measured) {
        if rec.source_type != SourceType::Human {
            partial.add(&rec.embodiment, signals, &cfg.signal.idle);
        }
    }
    let calibration = partial.finish(&cfg.signal.idle);
    println!(
        "calibration:\n{}",
        serde_json::to_string_pretty(&calibration).unwrap()
    );
    let mut rows = Vec::new();
    for (rec, (signals, cams, hands)) in episodes.iter().zip(&measured) {
        let inp = EpisodeInputs {
            record: rec,
            signals,
            cameras: cams,
            hands: hands.as_ref(),
        };
        let row = curate_episode(&inp, &calibration, &cfg);
        row.validate()
            .unwrap_or_else(|e| panic!("{}: {e}", rec.native_id));
        let t = truth
            .episodes
            .iter()
            .find(|t| t.episode_id == rec.episode_id.as_str())
            .unwrap_or_else(|| panic!("{} is not in the truth", rec.native_id))
            .clone();
        rows.push((t, row));
    }
    Curated { truth, rows }
}

fn outcome_of(o: Outcome) -> TruthOutcome {
    match o {
        Outcome::Kept => TruthOutcome::Kept,
        Outcome::Trimmed => TruthOutcome::Trimmed,
        Outcome::Dropped => TruthOutcome::Dropped,
    }
}

#[test]
fn curation_matches_the_ground_truth() {
    let c = curate_sample();
    let ingested = c
        .truth
        .episodes
        .iter()
        .filter(|t| t.outcome != TruthOutcome::Rejected)
        .count();
    assert_eq!(c.rows.len(), ingested, "every ingested episode is curated");
    let mut scores: BTreeMap<&'static str, Score> = BTreeMap::new();
    let mut failures = Vec::new();
    let mut lines = Vec::new();
    for (t, row) in &c.rows {
        let want_outcome = (t.outcome, t.reason);
        let got_outcome = (outcome_of(row.outcome), row.drop_reason);
        // Drops: scored by reason, over episodes.
        if let Some(r) = t.reason.filter(|_| t.outcome == TruthOutcome::Dropped) {
            let s = scores.entry(r.code()).or_default();
            s.truth += 1;
            if row.drop_reason == Some(r) {
                s.matched_truth += 1;
            }
        }
        if let Some(r) = row.drop_reason {
            let s = scores.entry(r.code()).or_default();
            s.found += 1;
            if t.outcome == TruthOutcome::Dropped && t.reason == Some(r) {
                s.matched_found += 1;
            }
        }
        // Ranges: for kept and trimmed episodes (a dropped episode's ranges are its drop's).
        let mut range_ok = true;
        if t.outcome != TruthOutcome::Dropped && row.outcome != Outcome::Dropped {
            let mut reasons: Vec<Reason> = t
                .removed
                .iter()
                .map(|r| r.reason)
                .chain(row.removed.iter().map(|r| r.reason))
                .collect();
            reasons.sort();
            reasons.dedup();
            for reason in reasons {
                let want: Vec<FrameRange> = t
                    .removed
                    .iter()
                    .filter(|r| r.reason == reason)
                    .map(|r| r.frames)
                    .collect();
                let got = merged(row, reason);
                let s = scores.entry(reason.code()).or_default();
                s.truth += want.len();
                s.found += got.len();
                let mt = want
                    .iter()
                    .filter(|w| got.iter().any(|g| close(*g, **w)))
                    .count();
                let mf = got
                    .iter()
                    .filter(|g| want.iter().any(|w| close(**g, *w)))
                    .count();
                s.matched_truth += mt;
                s.matched_found += mf;
                if mt != want.len() || mf != got.len() {
                    range_ok = false;
                    lines.push(format!(
                        "  {} {}: want {:?} got {:?}",
                        t.native_id, reason, want, got
                    ));
                }
            }
        }
        let ok = want_outcome == got_outcome && range_ok;
        lines.push(format!(
            "{} {:<48} want {:?} {:?}, got {:?} {:?}{}",
            if ok { "ok  " } else { "FAIL" },
            format!("{}/{}", t.source, t.native_id),
            t.outcome,
            t.reason.map(Reason::code),
            row.outcome,
            row.drop_reason.map(Reason::code),
            if ok {
                String::new()
            } else {
                format!(
                    "  evidence: {}",
                    row.evidence
                        .iter()
                        .map(|e| format!("{}={:.4}", e.name, e.value))
                        .collect::<Vec<_>>()
                        .join(" ")
                )
            }
        ));
        if !ok {
            failures.push(t.native_id.clone());
        }
    }
    println!("{}", lines.join("\n"));
    println!("\nrule                          truth found precision recall");
    for (code, s) in &scores {
        println!(
            "{code:<30} {:>5} {:>5} {:>9.3} {:>6.3}",
            s.truth,
            s.found,
            s.precision(),
            s.recall()
        );
    }
    for (code, s) in &scores {
        assert!(
            s.precision() == 1.0 && s.recall() == 1.0,
            "{code}: precision {:.3}, recall {:.3}",
            s.precision(),
            s.recall()
        );
    }
    assert!(
        failures.is_empty(),
        "episodes that do not match: {failures:?}"
    );
}

/// `wamdata curate` (the batch job) on the `small` sample: the report's numbers per source and
/// sub-dataset equal the ground truth's — input episodes and frames, kept / trimmed / dropped
/// counts, drops per reason (episodes and frames) exactly; frames removed per reason within one
/// target frame per range boundary (the truth's stated tolerance).
#[test]
fn the_curation_report_on_the_small_sample_equals_the_truth() {
    use serde_json::Value;
    let tmp = tempfile::tempdir().unwrap();
    let (sample, episodes, curated) = (
        tmp.path().join("sample"),
        tmp.path().join("episodes"),
        tmp.path().join("curated"),
    );
    let s = |p: &Path| p.to_str().unwrap().to_string();
    wamdata_ok(&[
        "--quiet",
        "sample-data",
        "--scale",
        "small",
        "--out",
        &s(&sample),
    ]);
    wamdata_ok(&[
        "--quiet",
        "ingest",
        "--config",
        &s(&sample.join("sources.toml")),
        "--out",
        &s(&episodes),
    ]);
    wamdata_ok(&[
        "--quiet",
        "curate",
        "--in",
        &s(&episodes),
        "--out",
        &s(&curated),
    ]);
    let truth = GroundTruth::from_json(
        &std::fs::read(sample.join("ground_truth.json")).unwrap(),
        "ground_truth.json",
    )
    .unwrap();
    let report: Value =
        serde_json::from_slice(&std::fs::read(curated.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["accounting_ok"], true);
    let groups = report["sub_datasets"].as_array().unwrap();
    let mut checked = 0;
    for g in groups {
        let (src, sub) = (
            g["source"].as_str().unwrap(),
            g["sub_dataset"].as_str().unwrap(),
        );
        let eps: Vec<&TruthEpisode> = truth
            .episodes
            .iter()
            .filter(|t| t.source == src && t.sub_dataset == sub)
            .filter(|t| t.outcome != TruthOutcome::Rejected)
            .collect();
        let count = |o: TruthOutcome| eps.iter().filter(|t| t.outcome == o).count() as u64;
        let at = |k: &str| g[k].as_u64().unwrap_or_else(|| panic!("{src}/{sub}: {k}"));
        assert_eq!(at("input_episodes"), eps.len() as u64, "{src}/{sub}");
        assert_eq!(
            at("input_frames"),
            eps.iter().map(|t| t.target_frames).sum::<u64>(),
            "{src}/{sub}"
        );
        assert_eq!(at("kept"), count(TruthOutcome::Kept), "{src}/{sub} kept");
        assert_eq!(
            at("trimmed"),
            count(TruthOutcome::Trimmed),
            "{src}/{sub} trimmed"
        );
        assert_eq!(
            at("dropped"),
            count(TruthOutcome::Dropped),
            "{src}/{sub} dropped"
        );
        // drops per reason
        let mut want: BTreeMap<String, (u64, u64)> = BTreeMap::new();
        for t in eps.iter().filter(|t| t.outcome == TruthOutcome::Dropped) {
            let e = want
                .entry(t.reason.unwrap().code().to_string())
                .or_default();
            e.0 += 1;
            e.1 += t.target_frames;
        }
        let got: BTreeMap<String, (u64, u64)> = g["dropped_by_reason"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    (
                        v["episodes"].as_u64().unwrap(),
                        v["frames"].as_u64().unwrap(),
                    ),
                )
            })
            .collect();
        assert_eq!(got, want, "{src}/{sub}: drops per reason");
        // frames removed per reason, from the trimmed episodes
        let mut want: BTreeMap<String, (u64, u64)> = BTreeMap::new();
        for t in eps.iter().filter(|t| t.outcome == TruthOutcome::Trimmed) {
            for r in &t.removed {
                let e = want.entry(r.reason.code().to_string()).or_default();
                e.0 += r.frames.len();
                e.1 += 1;
            }
        }
        for (code, v) in g["removed_by_reason"].as_object().unwrap() {
            let frames = v["frames"].as_u64().unwrap();
            match want.get(code.as_str()) {
                Some(&(w, ranges)) => assert!(
                    frames.abs_diff(w) <= 2 * ranges,
                    "{src}/{sub} {code}: {frames} frames removed, the truth says {w}"
                ),
                None => panic!("{src}/{sub}: {code} removes {frames} frames, the truth none"),
            }
        }
        checked += 1;
    }
    let subs: std::collections::BTreeSet<(&str, &str)> = truth
        .episodes
        .iter()
        .filter(|t| t.outcome != TruthOutcome::Rejected)
        .map(|t| (t.source.as_str(), t.sub_dataset.as_str()))
        .collect();
    assert_eq!(checked, subs.len(), "every sub-dataset is in the report");
}
