//! `wamdata curate` end to end, the batch job: the merged outputs do not depend on the task
//! count (1 vs 3, run as two passes of the array) or the thread count (1 vs 2); SIGKILL at
//! seeded random moments and a rerun give byte-identical outputs; every episode of the episode
//! table appears exactly once in `curated.parquet`; a broken signal table drops only its
//! episode (`curate.unreadable_input`) and the rest completes; the report's accounting holds.
//! The precision of the rules against the ground truth is scored in `curate_signal` and
//! `curate_vision`, not here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use bytes::Bytes;
use serde_json::Value;
use wamdata_manifests::Reason;
use wamdata_manifests::curated::{CuratedRecord, read_curated};
use wamdata_manifests::episode::{EpisodeRecord, SourceType, read_episodes};
use wamdata_tests::{tiny_episodes, tree_digest, wamdata, wamdata_bin, wamdata_ok};

const SEED: u64 = 0;

/// The tiny sample's episode manifest, ingested once for every test process
/// (`wamdata_tests::tiny_episodes`): the input of these tests, which only read it.
fn ingested() -> PathBuf {
    tiny_episodes(SEED)
}

/// A copy of the tiny sample's episode manifest in `dir/episodes`, for a test that changes it
/// (its signal tables are relative to it; the videos stay in the sample).
fn ingested_copy(dir: &Path) -> PathBuf {
    let out = dir.join("episodes");
    wamdata_tests::faults::copy_tree(&ingested(), &out);
    out
}

fn curate_args<'a>(
    episodes: &'a Path,
    out: &'a Path,
    threads: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "--quiet",
        "--json",
        "--threads",
        threads,
        "curate",
        "--in",
        episodes.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    args
}

/// Runs `wamdata curate` to success; its `--json` outcome.
fn curate(episodes: &Path, out: &Path, threads: &str, extra: &[&str]) -> Value {
    serde_json::from_str(&wamdata_ok(&curate_args(episodes, out, threads, extra))).unwrap()
}

/// The curated manifest (`_job/`, the resumption state, left out).
fn merged_digest(out: &Path) -> Vec<(String, String)> {
    tree_digest(out)
        .into_iter()
        .filter(|(p, _)| !p.starts_with("_job/"))
        .collect()
}

fn episodes_of(dir: &Path) -> Vec<EpisodeRecord> {
    let p = dir.join("episodes.parquet");
    read_episodes(Bytes::from(std::fs::read(&p).unwrap()), "episodes.parquet").unwrap()
}

fn curated_of(out: &Path) -> Vec<CuratedRecord> {
    let p = out.join("curated.parquet");
    read_curated(Bytes::from(std::fs::read(&p).unwrap()), "curated.parquet").unwrap()
}

/// Every episode of the table exactly once in curated.parquet, and the report's accounting.
fn check_complete(episodes: &Path, out: &Path) -> Value {
    let inputs = episodes_of(episodes);
    let rows = curated_of(out);
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    for r in &rows {
        *seen.entry(r.episode_id.as_str()).or_default() += 1;
    }
    assert_eq!(
        rows.len(),
        inputs.len(),
        "one curated row per input episode"
    );
    for e in &inputs {
        assert_eq!(
            seen.get(e.episode_id.as_str()),
            Some(&1),
            "{} appears once",
            e.episode_id
        );
    }
    let sorted: Vec<&str> = rows.iter().map(|r| r.episode_id.as_str()).collect();
    let mut want = sorted.clone();
    want.sort();
    assert_eq!(sorted, want, "curated.parquet is sorted by episode id");
    let report: Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["accounting_ok"], true);
    let groups = report["sub_datasets"]
        .as_array()
        .unwrap()
        .iter()
        .chain(report["sources"].as_array().unwrap())
        .chain(std::iter::once(&report["total"]));
    for g in groups {
        let n = |k: &str| g[k].as_u64().unwrap();
        assert_eq!(
            n("input_episodes"),
            n("kept") + n("trimmed") + n("dropped"),
            "{g}"
        );
        assert_eq!(
            n("input_frames"),
            n("kept_frames") + n("trimmed_frames") + n("dropped_frames"),
            "{g}"
        );
    }
    assert_eq!(
        report["total"]["input_episodes"].as_u64().unwrap(),
        inputs.len() as u64
    );
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(out.join("wamdata.json")).unwrap()).unwrap();
    assert_eq!(manifest["kind"], "curated");
    assert_eq!(
        manifest["inputs"][0]["uri"],
        episodes.to_str().unwrap(),
        "the episode-manifest directory as given"
    );
    // every listed output exists with its digest
    for o in manifest["outputs"].as_array().unwrap() {
        let p = out.join(o["path"].as_str().unwrap());
        let bytes = std::fs::read(&p).unwrap_or_else(|_| panic!("{} is missing", p.display()));
        assert_eq!(o["blake3"], blake3::hash(&bytes).to_hex().to_string());
    }
    report
}

#[test]
fn task_and_thread_counts_give_identical_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let episodes = ingested();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let t0 = Instant::now();
    let done = curate(&episodes, &a, "2", &[]);
    let t_plain = t0.elapsed();
    assert_eq!(done["state"]["state"], "merged", "{done}");
    let report = check_complete(&episodes, &a);
    println!(
        "curation report of the tiny sample (plain run, 2 threads, {:.1} s):\n{}",
        t_plain.as_secs_f64(),
        std::fs::read_to_string(a.join("report.md")).unwrap()
    );
    assert_eq!(done["report"], report);

    curate(&episodes, &b, "1", &[]);
    assert_eq!(tree_digest(&a), tree_digest(&b), "1 vs 2 threads");

    // a 3-task array, twice: the first pass measures (the last task calibrates), the second
    // cleans (the last task merges)
    let mut states = Vec::new();
    for pass in 0..2 {
        for i in ["2", "0", "1"] {
            let o = curate(
                &episodes,
                &c,
                "2",
                &["--task-index", i, "--task-count", "3"],
            );
            states.push(format!("pass {pass} task {i}: {}", o["state"]["state"]));
        }
    }
    println!("{}", states.join("\n"));
    // the first two tasks of pass 1 wait for partials; the last one calibrates and cleans
    // its own episodes; pass 2 cleans the others and its first task finds everything ready
    let expect = [
        "waiting_for_partials",
        "waiting_for_partials",
        "waiting_for_results",
        "waiting_for_results",
        "merged",
        "merged",
    ];
    for (s, e) in states.iter().zip(expect) {
        assert!(s.ends_with(&format!("\"{e}\"")), "{states:?}");
    }
    assert_eq!(merged_digest(&a), merged_digest(&c), "1 vs 3 tasks");

    // a plain run over the finished 3-task job only merges, with the same bytes
    let again = curate(&episodes, &c, "2", &[]);
    assert_eq!(again["n_measured"], 0);
    assert_eq!(again["n_cleaned"], 0);
    assert_eq!(merged_digest(&a), merged_digest(&c));

    // a job begun as a 3-task array (one task of pass 1) and finished by a plain run: the
    // committed measurements are reused, the outputs are the same
    let d = tmp.path().join("d");
    let first = curate(
        &episodes,
        &d,
        "2",
        &["--task-index", "0", "--task-count", "3"],
    );
    let rest = curate(&episodes, &d, "2", &[]);
    assert_eq!(rest["state"]["state"], "merged");
    assert_eq!(
        first["n_measured"].as_u64().unwrap() + rest["n_measured"].as_u64().unwrap(),
        episodes_of(&episodes).len() as u64,
        "no episode decoded twice"
    );
    assert_eq!(
        merged_digest(&a),
        merged_digest(&d),
        "3 tasks begun, 1 finished"
    );

    // another config in the same output is refused
    let cfg = tmp.path().join("curate.toml");
    std::fs::write(&cfg, "[episode]\nmax_removed_fraction = 0.5\n").unwrap();
    let out = wamdata(&curate_args(
        &episodes,
        &c,
        "2",
        &["--config", cfg.to_str().unwrap()],
    ));
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another curate config"), "{err}");
}

/// SplitMix64: the kill delays from a fixed seed.
fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[test]
fn sigkill_at_random_moments_then_rerun_gives_identical_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let episodes = ingested();
    let (clean, killed) = (tmp.path().join("clean"), tmp.path().join("killed"));
    let t0 = Instant::now();
    curate(&episodes, &clean, "2", &[]);
    let t_ref = t0.elapsed();

    // Ten kills into one output directory, each after a seeded fraction (5–45 %) of a clean
    // run's time, so the job advances through every phase between kills.
    let mut state = 0x5eed_u64;
    let mut log = Vec::new();
    for k in 0..10 {
        let frac = 0.05 + 0.40 * (splitmix(&mut state) % 1000) as f64 / 1000.0;
        let delay = t_ref.mul_f64(frac);
        let mut child = Command::new(wamdata_bin())
            .args(curate_args(&episodes, &killed, "2", &[]))
            .env_remove("RUST_LOG")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(delay);
        let finished = child.try_wait().unwrap().is_some();
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        log.push(format!(
            "kill {k} after {:.2} s{}",
            delay.as_secs_f64(),
            if finished { " (had finished)" } else { "" }
        ));
    }
    println!("clean run {:.2} s; {}", t_ref.as_secs_f64(), log.join("; "));
    let done = curate(&episodes, &killed, "2", &[]);
    assert_eq!(done["state"]["state"], "merged");
    check_complete(&episodes, &killed);
    assert_eq!(
        tree_digest(&clean),
        tree_digest(&killed),
        "killed and resumed vs clean (the whole directory, _job/ included)"
    );
}

#[test]
fn a_broken_signal_table_drops_only_its_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let episodes = ingested_copy(tmp.path());
    let inputs = episodes_of(&episodes);
    let victim = inputs
        .iter()
        .find(|e| e.source_type == SourceType::Real)
        .expect("a robot episode");
    std::fs::write(episodes.join(&victim.signals_uri), b"not parquet").unwrap();
    let out_dir = tmp.path().join("curated");
    let out = wamdata(&[
        "--json",
        "curate",
        "--in",
        episodes.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("unreadable") && stderr.contains(victim.episode_id.as_str()),
        "a warning names the episode: {stderr}"
    );
    let report = check_complete(&episodes, &out_dir);
    let rows = curated_of(&out_dir);
    let row = rows
        .iter()
        .find(|r| r.episode_id == victim.episode_id)
        .unwrap();
    assert_eq!(row.drop_reason, Some(Reason::UnreadableInput));
    let unreadable = report["unreadable"].as_array().unwrap();
    assert_eq!(unreadable.len(), 1, "{report}");
    assert_eq!(unreadable[0]["episode_id"], victim.episode_id.as_str());
    let msg = unreadable[0]["message"].as_str().unwrap();
    assert!(
        msg.contains(&victim.signals_uri) || msg.contains("signals"),
        "{msg}"
    );
    assert_eq!(
        report["total"]["dropped_by_reason"]["curate.unreadable_input"]["episodes"],
        1
    );
    // the other episodes were curated as usual: none of them is unreadable
    assert!(
        rows.iter()
            .filter(|r| r.episode_id != victim.episode_id)
            .all(|r| r.drop_reason != Some(Reason::UnreadableInput))
    );
    let md = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(md.contains(victim.episode_id.as_str()), "{md}");
}
