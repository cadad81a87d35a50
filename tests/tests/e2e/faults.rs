//! Fault injection, CI-light (the full counts are in `cargo bench -p wamdata-tests --bench
//! faults`, docs/faults.md): `curate`, `shard` and `train` are SIGKILLed at seeded moments and
//! rerun (train with `--resume` once it has a checkpoint); after every kill each file under a
//! final name is complete (the clean run's bytes, or a parseable footer / JSON / header, and
//! what the manifests list matches), after the rerun no temporary file is left and the outputs
//! equal an uninterrupted run byte for byte (train: the loss sequence and every checkpoint
//! byte). A write past a per-file size limit (the disk-full case) fails with a message naming
//! the file and leaves the earlier output intact. The tiny sample, a plan of one episode per
//! source, a 1-layer model: a few kills per stage.

use wamdata_tests::faults::{incomplete_files, run_with_file_size_limit, temporary_paths};
use wamdata_tests::tiny_sample;
use wamdata_tests::trials::{
    Cut, DiskFull, TRAIN_TOML, TrialsReport, curate_stage, disk_full_checks, inputs, run_trials,
    shard_stage, train_stage,
};

/// Trials per stage here (one kill each); the bench runs 20 with two kills each.
const TRIALS: usize = 3;

#[test]
fn sigkill_then_rerun_gives_identical_outputs_and_a_full_disk_fails_cleanly() {
    let sample = tiny_sample(0);
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path();
    let inp = inputs(
        &sample,
        &work.join("inputs"),
        Cut {
            episodes_per_source: Some(2),
            plan_per_source: Some(1),
            windows_per_segment: Some(3),
        },
    );
    let cfg = work.join("train.toml");
    std::fs::write(&cfg, TRAIN_TOML).unwrap();

    let stages = [
        curate_stage(&inp.episodes, 2),
        shard_stage(&inp.plan, &inp.episodes, 2),
        train_stage(&inp.shards, &cfg, 4),
    ];
    let mut rows = Vec::new();
    for (k, st) in stages.iter().enumerate() {
        rows.push(run_trials(
            st,
            &work.join(format!("kill-{}", st.name)),
            TRIALS,
            1,
            0xfa17 + k as u64,
        ));
    }
    println!("{}", TrialsReport::header());
    for r in &rows {
        println!("{}", r.row());
    }
    for r in &rows {
        assert!(r.failures.is_empty(), "{}: {:#?}", r.stage, r.failures);
        assert_eq!((r.survived, r.identical), (TRIALS, TRIALS), "{}", r.stage);
    }

    // Disk full: the clean train run of the kill trials is the 4-step reference.
    let reference = work.join("kill-train/clean");
    let checks = disk_full_checks(&inp, &work.join("disk"), &cfg, Some(&reference));
    println!("{}", DiskFull::header());
    for c in &checks {
        println!("{}", c.row());
    }
    for c in &checks {
        assert!(c.problems.is_empty(), "{}: {:#?}", c.what, c.problems);
    }
}

#[test]
fn a_size_limit_on_ingest_fails_naming_the_file_and_leaves_nothing_partial() {
    // A stage that writes through manifests::store alone: no signal table fits in 200 bytes.
    let sample = tiny_sample(0);
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n).to_string_lossy().into_owned();
    let cfg = sample.join("sources.toml");
    let out = run_with_file_size_limit(
        &[
            "--quiet".into(),
            "ingest".into(),
            "--config".into(),
            cfg.to_string_lossy().into_owned(),
            "--out".into(),
            p("e2"),
        ],
        200,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a 200-byte limit must fail ingest");
    // ingest stages its output directory beside the final one (`.e2.ingest-<pid>`)
    assert!(
        err.contains(&*tmp.path().to_string_lossy())
            && err.contains(".parquet")
            && err.contains("File too large"),
        "the error names the file and says why: {err}"
    );
    let left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".e2"))
        .collect();
    assert!(
        left.is_empty(),
        "ingest's staging directory is removed: {left:?}"
    );
    let e2 = tmp.path().join("e2");
    assert!(
        temporary_paths(&e2).is_empty(),
        "{:?}",
        temporary_paths(&e2)
    );
    assert!(
        incomplete_files(&e2, &Default::default()).is_empty(),
        "{:?}",
        incomplete_files(&e2, &Default::default())
    );
}
