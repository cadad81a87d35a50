//! Issue 28's trainer and usage cases, end to end: a train config value out of range is refused
//! at load naming the file, line, key and range; a non-finite loss names the step and the
//! batch's windows, shards and episodes; `--resume --max-steps` below the run's step is refused
//! and changes nothing, one at the run's step is a no-op that still sweeps a killed prune's
//! `.trash-…`; a changed reader thread count resumes exactly; a `latest.json` naming a deleted
//! checkpoint resumes from the newest older one with a warning; `curate --task-index 3
//! --task-count 2` is a usage error (exit 2). docs/faults.md and docs/bad-inputs.md list them.

use std::path::{Path, PathBuf};
use std::process::Output;

use wamdata_tests::{tiny_shards_one_per_source, tree_digest, wamdata};

/// A tiny model (the e2e train tests' sizes): 2 windows a step, a checkpoint every 2 steps.
const TINY: &str = r#"
batch_size = 2
checkpoint_every = 2
keep_checkpoints = 3
[model]
d_model = 32
n_layers = 1
n_heads = 4
mlp_ratio = 2
patch = [1, 4, 4]
[encoder]
channels = 4
[text]
dim = 16
[data]
holdout_fraction = 0.3
threads = 1
prefetch = 8
[optim]
lr = 1e-3
[inference]
steps = 4
"#;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The cached one-episode-per-source shard set.
fn shards() -> PathBuf {
    tiny_shards_one_per_source(0).1
}

/// `wamdata train` (not quiet, so warnings show on stderr) with `config` written to
/// `dir/name`.
fn train(
    shards: &Path,
    run: &Path,
    dir: &Path,
    name: &str,
    config: &str,
    extra: &[&str],
) -> Output {
    let cfg = dir.join(name);
    std::fs::write(&cfg, config).unwrap();
    let mut args = vec![
        "train",
        "--shards",
        s(shards),
        "--out",
        s(run),
        "--config",
        s(&cfg),
    ];
    args.extend_from_slice(extra);
    wamdata(&args)
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "wamdata train failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn model_bytes(run: &Path, step: u64) -> Vec<u8> {
    std::fs::read(run.join(format!("checkpoints/step-{step:08}/model.safetensors"))).unwrap()
}

#[test]
fn a_train_config_value_out_of_range_is_refused_at_load_naming_file_line_key_and_range() {
    let tmp = tempfile::tempdir().unwrap();
    let sh = shards();
    for (value, shown) in [("nan", "NaN"), ("-1", "-1"), ("0.0", "0"), ("inf", "inf")] {
        let run = tmp.path().join(format!("run-{shown}"));
        let cfg = TINY.replace("lr = 1e-3", &format!("lr = {value}"));
        let line = cfg.lines().position(|l| l.starts_with("lr =")).unwrap() + 1;
        let out = train(
            &sh,
            &run,
            tmp.path(),
            "bad.toml",
            &cfg,
            &["--max-steps", "1"],
        );
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "lr = {value}: {err}");
        let want =
            format!("bad.toml:{line}: optim.lr = {shown} is out of range: a finite number > 0");
        assert!(
            err.contains(&want),
            "lr = {value}: wanted {want:?} in {err}"
        );
        assert!(!run.exists(), "lr = {value}: nothing is written");
    }
    // a fraction and a count, and the --max-steps override (no file line for it)
    let run = tmp.path().join("run-frac");
    let cfg = TINY.replace("holdout_fraction = 0.3", "holdout_fraction = 7.0");
    let err = stderr(&train(&sh, &run, tmp.path(), "f.toml", &cfg, &[]));
    assert!(
        err.contains("data.holdout_fraction = 7 is out of range: a fraction in [0, 1)"),
        "{err}"
    );
    let out = train(&sh, &run, tmp.path(), "t.toml", TINY, &["--max-steps", "0"]);
    let err = stderr(&out);
    assert!(
        out.status.code() == Some(1) && err.contains("max_steps = 0 is out of range"),
        "{err}"
    );
}

#[test]
fn a_non_finite_loss_names_the_step_and_the_batchs_windows_shards_and_episodes() {
    // A finite, positive learning rate so large that the first update overflows the next
    // step's activations.
    let tmp = tempfile::tempdir().unwrap();
    let sh = shards();
    let run = tmp.path().join("run");
    let cfg = TINY.replace("lr = 1e-3", "lr = 1e38");
    let out = train(&sh, &run, tmp.path(), "t.toml", &cfg, &["--max-steps", "6"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the loss is"), "{err}");
    let step: u64 = err
        .split("step ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no step named: {err}"));
    assert!((1..=6).contains(&step), "{err}");
    assert!(
        err.contains("the batch held windows ") && err.contains("of shards shards/shard-"),
        "{err}"
    );
    // the episodes named are the plan's
    let plan_dir = tiny_shards_one_per_source(0).0;
    let plan = wamdata_manifests::plan::read_plan(
        bytes::Bytes::from(
            std::fs::read(plan_dir.join(wamdata_manifests::plan::PLAN_FILE)).unwrap(),
        ),
        wamdata_manifests::plan::PLAN_FILE,
    )
    .unwrap();
    let episodes = err
        .split("episodes ")
        .nth(1)
        .and_then(|r| r.split(';').next())
        .unwrap_or_else(|| panic!("no episodes named: {err}"));
    for e in episodes.split(", ") {
        assert!(
            plan.iter().any(|r| r.episode_id.as_str() == e),
            "{e} is not an episode of the plan: {err}"
        );
    }
    // the metrics stop before the failed step; no checkpoint of it
    let lines = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count() as u64, step - 1, "{lines}");
    assert!(!run.join(format!("checkpoints/step-{step:08}")).exists());
}

#[test]
fn resume_below_the_runs_step_is_refused_and_at_it_changes_nothing_but_sweeps_a_killed_prune() {
    let tmp = tempfile::tempdir().unwrap();
    let sh = shards();
    let run = tmp.path().join("run");
    ok(&train(
        &sh,
        &run,
        tmp.path(),
        "t.toml",
        TINY,
        &["--max-steps", "4"],
    ));
    let before = tree_digest(&run);
    // a kill inside the last save's prune
    let trash = run.join("checkpoints/.trash-step-00000000");
    std::fs::create_dir_all(&trash).unwrap();
    std::fs::write(trash.join("model.safetensors"), b"half removed").unwrap();
    let out = wamdata(&[
        "train",
        "--shards",
        s(&sh),
        "--out",
        s(&run),
        "--resume",
        "--max-steps",
        "2",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--max-steps 2 is below the step this run is already at (4)"),
        "{err}"
    );
    assert!(
        !trash.exists(),
        "the killed prune's leftover is swept at the start"
    );
    assert_eq!(
        tree_digest(&run),
        before,
        "a refused resume changes nothing"
    );
    // at the run's step: nothing to train, nothing rewritten, the leftover swept
    std::fs::create_dir_all(&trash).unwrap();
    let out = wamdata(&[
        "--json",
        "train",
        "--shards",
        s(&sh),
        "--out",
        s(&run),
        "--resume",
        "--max-steps",
        "4",
    ]);
    ok(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (summary["first_step"].as_u64(), summary["step"].as_u64()),
        (Some(4), Some(4))
    );
    assert!(!trash.exists(), "swept although no save came");
    assert_eq!(tree_digest(&run), before);
}

#[test]
fn resume_accepts_a_changed_reader_thread_count_and_falls_back_from_a_deleted_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let sh = shards();
    // the uninterrupted reference: 4 steps
    let reference = tmp.path().join("reference");
    ok(&train(
        &sh,
        &reference,
        tmp.path(),
        "t.toml",
        TINY,
        &["--max-steps", "4"],
    ));

    // 2 steps, resumed to 4 with other reader threads and read-ahead: the same weights
    let run = tmp.path().join("threads");
    ok(&train(
        &sh,
        &run,
        tmp.path(),
        "t.toml",
        TINY,
        &["--max-steps", "2"],
    ));
    let other = TINY
        .replace("threads = 1", "threads = 3")
        .replace("prefetch = 8", "prefetch = 2");
    ok(&train(
        &sh,
        &run,
        tmp.path(),
        "t2.toml",
        &other,
        &["--resume", "--max-steps", "4"],
    ));
    assert_eq!(model_bytes(&run, 4), model_bytes(&reference, 4));
    // still refused: a setting that is part of the run's identity
    let changed = TINY.replace("lr = 1e-3", "lr = 2e-3");
    let out = train(
        &sh,
        &run,
        tmp.path(),
        "t3.toml",
        &changed,
        &["--resume", "--max-steps", "6"],
    );
    assert!(
        !out.status.success() && stderr(&out).contains("optim.lr"),
        "{}",
        stderr(&out)
    );

    // latest.json names step 4, which is deleted: step 2 is resumed, with a warning
    let run = tmp.path().join("fallback");
    ok(&train(
        &sh,
        &run,
        tmp.path(),
        "t.toml",
        TINY,
        &["--max-steps", "4"],
    ));
    std::fs::remove_dir_all(run.join("checkpoints/step-00000004")).unwrap();
    let out = train(
        &sh,
        &run,
        tmp.path(),
        "t.toml",
        TINY,
        &["--resume", "--max-steps", "4"],
    );
    ok(&out);
    let err = stderr(&out);
    assert!(
        err.contains("WARN")
            && err.contains("latest.json")
            && err.contains("checkpoints/step-00000004")
            && err.contains("checkpoints/step-00000002"),
        "{err}"
    );
    assert_eq!(model_bytes(&run, 4), model_bytes(&reference, 4));
}

#[test]
fn a_task_index_not_below_the_task_count_is_a_usage_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wamdata(&[
        "curate",
        "--in",
        s(&tmp.path().join("episodes")),
        "--out",
        s(&tmp.path().join("curated")),
        "--task-index",
        "3",
        "--task-count",
        "2",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--task-index 3 must be below --task-count 2"),
        "{err}"
    );
    assert!(!tmp.path().join("curated").exists());
}
