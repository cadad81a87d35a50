//! `wamdata train` and `wamdata predict` end to end on the tiny sample's shard set, with a tiny
//! model and a few steps: a run stopped after 2 steps and resumed equals the uninterrupted
//! 4-step run bit for bit (losses, grad norms, learning rates and the final weights); resume is
//! refused for a shard set whose digest or normalisation statistics differ; a fresh run into an
//! existing run directory is refused; `--init` keeps the checkpoint's modules; checkpoints are
//! self-contained; `predict` returns an action chunk in slot units and the held-out evaluation
//! reports the model and the mean-action baseline; on the joint-space SO-101 source `predict
//! --ik` gives the chunk as poses and as joints in degrees with their residuals.

use std::path::{Path, PathBuf};

use serde_json::Value;
use wamdata_tests::{tiny_plan, tiny_sample, wamdata, wamdata_ok};

/// The tiny sample through ingest, curate and mix (cached for every test,
/// `wamdata_tests::tiny_plan`), sharded into `dir/shards`.
fn shard_set(dir: &Path) -> PathBuf {
    let plan = tiny_plan(0).plan;
    let shards = dir.join("shards");
    wamdata_ok(&[
        "--quiet",
        "shard",
        "--plan",
        plan.to_str().unwrap(),
        "--out",
        shards.to_str().unwrap(),
    ]);
    shards
}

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
[optim]
lr = 1e-3
[inference]
steps = 4
"#;

fn train(shards: &Path, run: &Path, config: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "--quiet",
        "--json",
        "train",
        "--shards",
        shards.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    wamdata(&args)
}

fn ok(out: std::process::Output) -> Value {
    assert!(
        out.status.success(),
        "wamdata train failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("--json prints the summary")
}

fn refused(out: std::process::Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected a refusal mentioning {needle}"
    );
    assert!(
        err.contains(needle),
        "the refusal should mention {needle}:\n{err}"
    );
}

fn metrics(run: &Path) -> Vec<Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The per-step numbers that must match bit for bit (timings excluded).
fn exact(m: &[Value]) -> Vec<String> {
    m.iter()
        .map(|v| {
            [
                "step",
                "loss",
                "loss_video",
                "loss_action",
                "lr",
                "grad_norm",
                "position",
            ]
            .iter()
            .map(|k| v[k].to_string())
            .collect::<Vec<_>>()
            .join(" ")
        })
        .collect()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

/// A copy of the shard set with `index.json` edited by `edit` and its digest recorded anew in
/// `wamdata.json` (another intact set, as `shard` would have written it; an index edited behind
/// the manifest's back is refused by every reader, `shards::the_index_is_covered_by_its_digest`).
fn edited_copy(shards: &Path, to: &Path, edit: impl Fn(&mut Value)) -> PathBuf {
    copy_dir(shards, to);
    let p = to.join("index.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    edit(&mut v);
    let bytes = serde_json::to_vec_pretty(&v).unwrap();
    std::fs::write(&p, &bytes).unwrap();
    let m = to.join("wamdata.json");
    let mut man: Value = serde_json::from_slice(&std::fs::read(&m).unwrap()).unwrap();
    let out = man["outputs"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|o| o["path"] == "index.json")
        .expect("wamdata.json lists index.json");
    out["bytes"] = Value::from(bytes.len() as u64);
    out["blake3"] = Value::from(blake3::hash(&bytes).to_hex().to_string());
    std::fs::write(&m, serde_json::to_vec_pretty(&man).unwrap()).unwrap();
    to.to_path_buf()
}

#[test]
fn train_resume_is_exact_and_predict_denoises() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let shards = shard_set(dir);
    let config = dir.join("train.toml");
    std::fs::write(&config, TINY).unwrap();

    // Uninterrupted: 4 steps.
    let full = dir.join("full");
    let s = ok(train(&shards, &full, &config, &["--max-steps", "4"]));
    assert_eq!(s["step"], 4);
    assert!(s["total_steps"].as_u64().unwrap() > 4);
    let m_full = metrics(&full);
    assert_eq!(m_full.len(), 4);
    for m in &m_full {
        for k in [
            "loss",
            "loss_video",
            "loss_action",
            "lr",
            "grad_norm",
            "samples_per_s",
        ] {
            assert!(m[k].as_f64().unwrap().is_finite(), "{k} in {m}");
        }
        let w = m["data_wait_frac"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&w), "{m}");
    }
    // Warmup: the learning rate rises over the first steps.
    assert!(m_full[1]["lr"].as_f64() > m_full[0]["lr"].as_f64());

    // Stopped after 2, resumed to 4: the same numbers bit for bit.
    let part = dir.join("part");
    ok(train(&shards, &part, &config, &["--max-steps", "2"]));
    assert_eq!(metrics(&part).len(), 2);
    refused(
        train(&shards, &part, &config, &["--max-steps", "4"]),
        "--resume",
    );
    let r = ok(train(
        &shards,
        &part,
        &config,
        &["--max-steps", "4", "--resume"],
    ));
    assert_eq!(
        (r["first_step"].as_u64(), r["step"].as_u64()),
        (Some(2), Some(4))
    );
    assert_eq!(exact(&metrics(&part)), exact(&m_full));
    let ck = |run: &Path| run.join("checkpoints/step-00000004");
    for f in ["model.safetensors", "optimizer.safetensors"] {
        assert_eq!(
            std::fs::read(ck(&full).join(f)).unwrap(),
            std::fs::read(ck(&part).join(f)).unwrap(),
            "{f} differs between the resumed and the uninterrupted run"
        );
    }

    // The checkpoint is self-contained.
    let rec: Value =
        serde_json::from_slice(&std::fs::read(ck(&full).join("checkpoint.json")).unwrap()).unwrap();
    for k in [
        "config",
        "stats",
        "position",
        "rng",
        "schedule",
        "shard_set",
        "optimizer_t",
    ] {
        assert!(!rec[k].is_null(), "checkpoint.json lacks {k}");
    }
    assert_eq!(rec["config"]["encoder"]["spatial"], 16);
    assert_eq!(rec["config"]["encoder"]["temporal"], 4);
    assert_eq!(rec["config"]["model"]["mask"], "mutual");
    assert_eq!(rec["position"]["index"], m_full[3]["position"]);
    let latest: Value =
        serde_json::from_slice(&std::fs::read(full.join("latest.json")).unwrap()).unwrap();
    assert_eq!(latest["checkpoint"], "checkpoints/step-00000004");

    // Resume refuses another shard set, or other normalisation statistics.
    let other = edited_copy(&shards, &dir.join("other-digest"), |v| {
        v["set_digest"] = Value::String("0".repeat(64));
    });
    refused(
        train(&other, &part, &config, &["--max-steps", "5", "--resume"]),
        "is not the one",
    );
    let restat = edited_copy(&shards, &dir.join("other-stats"), |v| {
        let datasets = v["stats"].as_array_mut().unwrap();
        let d = datasets
            .iter_mut()
            .find(|d| !d["action"].as_array().unwrap().is_empty())
            .expect("a dataset with action statistics");
        let first = &mut d["action"][0];
        first["q99"] = Value::from(first["q99"].as_f64().unwrap() + 1.0);
    });
    refused(
        train(&restat, &part, &config, &["--max-steps", "5", "--resume"]),
        "normalisation statistics differ",
    );

    // --init: the modules are the checkpoint's; other settings may change.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[model]\nd_model = 64\n").unwrap();
    refused(
        train(
            &shards,
            &dir.join("ft-bad"),
            &bad,
            &["--init", full.to_str().unwrap()],
        ),
        "module identity",
    );
    let ft_cfg = dir.join("ft.toml");
    std::fs::write(&ft_cfg, "batch_size = 1\n[optim]\nlr = 5e-4\n").unwrap();
    let ft = dir.join("ft");
    let out = train(
        &shards,
        &ft,
        &ft_cfg,
        &["--init", full.to_str().unwrap(), "--max-steps", "1"],
    );
    ok(out);
    let rec: Value = serde_json::from_slice(
        &std::fs::read(ft.join("checkpoints/step-00000001/checkpoint.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(rec["config"]["model"]["d_model"], 32);
    assert_eq!(rec["config"]["batch_size"], 1);
    assert!(rec["init_from"].as_str().unwrap().contains("step-00000004"));

    // predict: one window's chunk in slot units, with errors against the recorded chunk.
    let index: Value =
        serde_json::from_slice(&std::fs::read(shards.join("index.json")).unwrap()).unwrap();
    let horizon = index["geometry"]["action_horizon"].as_u64().unwrap() as usize;
    // A robot window: the first shard whose source is not egocentric.
    let mut k = 0u64;
    for s in index["shards"].as_array().unwrap() {
        if s["source"] != "egocentric" {
            break;
        }
        k += s["n_windows"].as_u64().unwrap();
    }
    let p: Value = serde_json::from_str(&wamdata_ok(&[
        "predict",
        "--ckpt",
        full.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--window",
        &k.to_string(),
    ]))
    .unwrap();
    let acts = p["prediction"]["actions"].as_array().unwrap();
    assert_eq!(acts.len(), horizon);
    let n_slots = p["prediction"]["slots"].as_array().unwrap().len();
    assert!(n_slots > 0, "{p}");
    assert!(acts.iter().all(|r| r.as_array().unwrap().len() == n_slots));
    assert!(acts[0][0].as_f64().unwrap().is_finite());
    assert_eq!(p["recorded"].as_array().unwrap().len(), horizon);
    assert!(p["error"]["model_mse"].as_f64().unwrap().is_finite());
    // Deterministic for a seed.
    let again: Value = serde_json::from_str(&wamdata_ok(&[
        "predict",
        "--ckpt",
        full.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--window",
        &k.to_string(),
    ]))
    .unwrap();
    assert_eq!(p["prediction"], again["prediction"]);

    let e: Value = serde_json::from_str(&wamdata_ok(&[
        "predict",
        "--ckpt",
        full.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--eval",
        "3",
    ]))
    .unwrap();
    assert!(e["n_windows"].as_u64().unwrap() >= 1, "{e}");
    assert!(e["baseline_mse"].as_f64().unwrap() > 0.0, "{e}");
    assert!(e["index_mean_mse"].as_f64().unwrap() > 0.0, "{e}");
    assert_eq!(e["baseline"], "training windows", "{e}");
    assert!(e["model_mse"].as_f64().unwrap().is_finite(), "{e}");

    // Native units: with the sources.toml the data was ingested with (or, below, the maps the
    // shard index records), the chunk is converted back through the dataset's inverse index
    // map, one set of native fields per step.
    let sources = tiny_sample(0).join("sources.toml");
    let n: Value = serde_json::from_str(&wamdata_ok(&[
        "predict",
        "--ckpt",
        full.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--window",
        &k.to_string(),
        "--sources",
        sources.to_str().unwrap(),
    ]))
    .unwrap();
    assert_eq!(n["prediction"]["actions"], p["prediction"]["actions"]);
    let native = &n["prediction"]["native"];
    assert!(
        native["index_map_id"]
            .as_str()
            .is_some_and(|s| !s.is_empty()),
        "{n}"
    );
    let steps = native["steps"].as_array().unwrap();
    assert_eq!(steps.len(), horizon);
    let fields = steps[0].as_object().unwrap();
    assert!(!fields.is_empty(), "{n}");
    for v in fields.values().flat_map(|c| c.as_array().unwrap()) {
        assert!(v.is_null() || v.as_f64().unwrap().is_finite(), "{n}");
    }
    assert_eq!(n["prediction"]["mask"].as_array().unwrap().len(), horizon);
    // without --sources the maps come from the shard index (recorded from the episode
    // manifest's index_maps.json): the same native chunk
    assert_eq!(p["prediction"]["native"], n["prediction"]["native"], "{p}");

    // The joint-space SO-101 source (forward kinematics of its URDF at ingest): the chunk as
    // end-effector poses and, with --ik, as joints in the dataset's degrees with residuals.
    let mut k = 0u64;
    let mut found = false;
    for s in index["shards"].as_array().unwrap() {
        if s["source"] == "so101" && s["n_windows"].as_u64().unwrap() > 0 {
            found = true;
            break;
        }
        k += s["n_windows"].as_u64().unwrap();
    }
    assert!(found, "no SO-101 window in the tiny shard set");
    let ik: Value = serde_json::from_str(&wamdata_ok(&[
        "predict",
        "--ckpt",
        full.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--window",
        &k.to_string(),
        "--ik",
    ]))
    .unwrap();
    let arms = ik["kinematics"].as_array().expect("a kinematics block");
    assert_eq!(arms.len(), 1, "{ik}");
    let arm = &arms[0];
    assert_eq!(arm["units"], "deg", "{arm}");
    assert_eq!(
        arm["joints"],
        serde_json::json!([
            "shoulder_pan",
            "shoulder_lift",
            "elbow_flex",
            "wrist_flex",
            "wrist_roll"
        ]),
        "{arm}"
    );
    assert_eq!(arm["pose"].as_array().unwrap().len(), horizon, "{arm}");
    assert_eq!(
        arm["state_pose"]["position"].as_array().unwrap().len(),
        3,
        "{arm}"
    );
    let solve = &arm["ik"];
    // the window's state pose is forward kinematics of real joints: reachable, solved exactly
    assert_eq!(solve["state"]["converged"], true, "{solve}");
    assert!(
        solve["state"]["position_residual_m"].as_f64().unwrap() <= 1e-4,
        "{solve}"
    );
    let joints = solve["joints"].as_array().unwrap();
    assert_eq!(joints.len(), horizon, "{solve}");
    // every step solved, its residuals reported (a predicted pose off the 5-joint arm's
    // reachable set is flagged by them, not hidden)
    assert_eq!(
        solve["n_solved"].as_u64().unwrap() as usize,
        horizon,
        "{solve}"
    );
    for (step, q) in joints.iter().enumerate() {
        let q = q.as_array().unwrap();
        assert_eq!(q.len(), 5, "step {step}: {solve}");
        assert!(q.iter().all(|v| v.as_f64().unwrap().is_finite()), "{solve}");
        let r = solve["position_residual_m"][step].as_f64().unwrap();
        assert!(r.is_finite() && r >= 0.0, "{solve}");
        let converged = solve["converged"][step].as_bool().unwrap();
        assert_eq!(
            converged,
            r <= 1e-4 && solve["rotation_residual_rad"][step].as_f64().unwrap() <= 1e-3,
            "step {step}: {solve}"
        );
    }
}

/// The acceptance of issue 12, too heavy for CI (one full epoch of the default model: minutes on
/// 2 cores): `wamdata demo` (sample, every stage, one epoch with `DEMO_TOML`, the held-out
/// evaluation) and its predicted chunks beat the mean-action baseline of the training windows.
/// Run with `cargo nextest run -p wamdata-tests --test e2e train:: --run-ignored only`.
#[test]
#[ignore = "trains a full epoch (minutes)"]
fn one_epoch_of_the_demo_beats_the_mean_action_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    wamdata_ok(&["--quiet", "demo", "--out", out.to_str().unwrap()]);
    let e: Value =
        serde_json::from_slice(&std::fs::read(out.join("run/eval.json")).unwrap()).unwrap();
    assert_eq!(e["baseline"], "training windows", "{e}");
    assert!(e["n_windows"].as_u64().unwrap() >= 20, "{e}");
    let (m, b) = (
        e["model_mse"].as_f64().unwrap(),
        e["baseline_mse"].as_f64().unwrap(),
    );
    assert!(
        m < b,
        "model MSE {m} does not beat the mean-action baseline {b}: {e}"
    );
}
