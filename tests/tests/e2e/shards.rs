//! `wamdata shard` end to end on the tiny sample: ingest → curate → mix (the chain the tests
//! share through the on-disk cache, `wamdata_tests::tiny_plan`; each stage is tested where it
//! is) → a plan cut down to one episode per source (so the test stays fast) → shard. Checks the
//! summary against the plan, the lineage (no `--episodes`: plan → curated → episode manifest),
//! byte-identical output for 1 and 2 threads, `shard verify --order`, a corrupted and a
//! truncated shard (exit 3, naming the shard), and that pyarrow + numpy + the ffmpeg CLI read
//! the index, the per-window metadata, the signals and the first window's frames from the
//! documented layout alone.

use std::path::{Path, PathBuf};

use serde_json::Value;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest};
use wamdata_manifests::plan::write_plan;
use wamdata_tests::{
    run_python, tiny_plan, tree_digest, wamdata, wamdata_ok, write_plan_one_per_source,
};

struct Chain {
    _work: tempfile::TempDir,
    episodes: PathBuf,
    plan: PathBuf,
    plan_windows: u64,
}

/// The cached ingest → curate → mix, and a plan holding the first selected episode of each
/// source.
fn chain() -> Chain {
    let tp = tiny_plan(0);
    let work = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // The plan records the curated directory as given (the lineage `wamdata shard` follows).
    let m = ArtifactManifest::from_json_bytes(
        &std::fs::read(tp.plan.join("wamdata.json")).unwrap(),
        "wamdata.json",
    )
    .unwrap();
    assert_eq!(m.inputs[0].uri, s(&tp.curated));
    let plan = work.path().join("plan");
    let plan_windows = write_plan_one_per_source(&tp, &plan);
    Chain {
        episodes: tp.episodes,
        plan,
        plan_windows,
        _work: work,
    }
}

#[test]
fn shards_from_the_tiny_sample_verify_and_read_in_python() {
    let ch = chain();
    let out = tempfile::tempdir().unwrap();
    let (a, b) = (out.path().join("a"), out.path().join("b"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Lineage: no --episodes.
    let summary: Value = serde_json::from_str(&wamdata_ok(&[
        "--quiet",
        "--json",
        "--threads",
        "1",
        "shard",
        "--plan",
        &s(&ch.plan),
        "--out",
        &s(&a),
    ]))
    .unwrap();
    assert_eq!(summary["n_windows"].as_u64().unwrap(), ch.plan_windows);
    assert!(
        summary["n_shards"].as_u64().unwrap() >= 4,
        "one source per shard"
    );
    let bpf = summary["bytes_per_frame"].as_f64().unwrap();
    assert!(bpf > 100.0 && bpf < 20_000.0, "bytes per frame {bpf}");
    // Same bytes with two threads and an explicit --episodes... except wamdata.json, which
    // records the episodes input as given; compare everything else, then the lineage-resolved
    // run with another thread count.
    wamdata_ok(&[
        "--quiet",
        "--threads",
        "2",
        "shard",
        "--plan",
        &s(&ch.plan),
        "--out",
        &s(&b),
        "--episodes",
        &s(&ch.episodes),
    ]);
    let strip = |d: Vec<(String, String)>| -> Vec<(String, String)> {
        d.into_iter().filter(|(p, _)| p != "wamdata.json").collect()
    };
    assert_eq!(strip(tree_digest(&a)), strip(tree_digest(&b)));
    let m = ArtifactManifest::from_json_bytes(&std::fs::read(a.join("wamdata.json")).unwrap(), "w")
        .unwrap();
    assert_eq!(m.kind, ArtifactKind::Shards);
    assert_eq!(
        m.inputs[1].uri,
        s(&ch.episodes),
        "the resolved episode manifest"
    );

    let text = wamdata_ok(&["shard", "verify", &s(&a), "--order"]);
    assert!(text.contains("every window exactly once"), "{text}");
    let rep: Value = serde_json::from_str(&wamdata_ok(&[
        "--json",
        "shard",
        "verify",
        &s(&a),
        "--order",
    ]))
    .unwrap();
    assert_eq!(
        rep["order"]["check"]["n_visited"].as_u64().unwrap(),
        ch.plan_windows
    );
    assert!(rep["problems"].as_array().unwrap().is_empty());

    // Python reads the documented layout.
    let py: Value =
        serde_json::from_str(&run_python("read_shards.py", &[&s(&a), &s(&ch.episodes)])).unwrap();
    assert_eq!(py["format"], "wamdata.shards");
    assert_eq!(py["table_meta"]["wamdata.table"], "shard_segments");
    assert_eq!(py["n_windows"].as_u64().unwrap(), ch.plan_windows);
    assert_eq!(py["index_n_windows"].as_u64().unwrap(), ch.plan_windows);
    assert_eq!(py["windows_per_shard_match"], true);
    assert_eq!(py["signals_match"], true);
    assert_eq!(py["first_window_frames_decoded"].as_u64().unwrap(), 33);
    assert_eq!(
        py["layouts"],
        serde_json::json!(["head_wrists", "single"]),
        "egocentric fills the canvas, the robots have wrist views"
    );

    // A flipped byte and a truncation: exit 3 naming the shard.
    let index: Value =
        serde_json::from_slice(&std::fs::read(b.join("index.json")).unwrap()).unwrap();
    let shard = index["shards"][1]["file"].as_str().unwrap().to_string();
    let path = b.join(&shard);
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let r = wamdata(&["shard", "verify", &s(&b)]);
    assert_eq!(r.status.code(), Some(3));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains(&shard) && err.contains("checksum mismatch"),
        "{err}"
    );
    bytes[mid] ^= 1;
    bytes.truncate(bytes.len() - 100);
    std::fs::write(&path, &bytes).unwrap();
    let r = wamdata(&["shard", "verify", &s(&b), "--order"]);
    assert_eq!(r.status.code(), Some(3));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains(&shard) && err.contains("truncated"), "{err}");

    the_index_is_covered_by_its_digest(&a);
}

/// `index.json` is covered by the digest `wamdata.json` records for it: a normalisation
/// statistic edited in place, or a shard's window count lowered, passes no reader (`shard
/// verify` exits 3 naming the index, `stats` and `train` refuse the set); a deleted index of a
/// shard set is a failed check (3) naming the file.
fn the_index_is_covered_by_its_digest(intact: &Path) {
    let work = tempfile::tempdir().unwrap();
    let copy = |name: &str| {
        let to = work.path().join(name);
        let st = std::process::Command::new("cp")
            .arg("-a")
            .arg(intact)
            .arg(&to)
            .status()
            .unwrap();
        assert!(st.success());
        to
    };
    let s = |p: &Path| p.to_str().unwrap().to_string();
    for (name, edit) in [
        ("q99", "a q99 of the statistics"),
        ("n_windows", "a shard's n_windows"),
    ] {
        let dir = copy(name);
        let p = dir.join("index.json");
        let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        if name == "q99" {
            let d = v["stats"]
                .as_array_mut()
                .unwrap()
                .iter_mut()
                .find(|d| !d["action"].as_array().unwrap().is_empty())
                .unwrap();
            let q = d["action"][0]["q99"].as_f64().unwrap();
            d["action"][0]["q99"] = Value::from(q + 1.0);
        } else {
            let n = v["shards"][0]["n_windows"].as_u64().unwrap();
            v["shards"][0]["n_windows"] = Value::from(n.saturating_sub(1));
        }
        std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
        let r = wamdata(&["shard", "verify", &s(&dir)]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(3), "{edit}: {err}");
        assert!(
            err.contains("index.json") && err.contains("wamdata.json records"),
            "{edit}: {err}"
        );
        let r = wamdata(&["stats", &s(&dir)]);
        assert!(!r.status.success(), "stats read a set with {edit} edited");
        assert!(
            String::from_utf8_lossy(&r.stderr).contains("wamdata.json records"),
            "{edit}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
    }
    let dir = copy("deleted");
    std::fs::remove_file(dir.join("index.json")).unwrap();
    let r = wamdata(&["shard", "verify", &s(&dir)]);
    assert_eq!(r.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&r.stderr).contains("index.json"));
}

#[test]
fn shards_refuse_a_plan_without_lineage_and_bad_configs() {
    let work = tempfile::tempdir().unwrap();
    let plan = work.path().join("plan");
    std::fs::create_dir_all(&plan).unwrap();
    std::fs::write(
        plan.join("plan.parquet"),
        write_plan(&[], "plan.parquet").unwrap(),
    )
    .unwrap();
    std::fs::write(
        plan.join("plan.json"),
        serde_json::to_vec(&serde_json::json!({})).unwrap(),
    )
    .unwrap();
    let out = work.path().join("s");
    let r = wamdata(&[
        "shard",
        "--plan",
        plan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("plan.json"), "{err}");

    let cfg = work.path().join("shard.toml");
    std::fs::write(&cfg, "[frame_codec]\nkind = \"jpeg\"\nquality = 0\n").unwrap();
    let r = wamdata(&[
        "shard",
        "--plan",
        plan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("shard.toml") && err.contains("frame_codec.quality"),
        "{err}"
    );

    // verify on a directory without an index: a fatal error (1), not a failed check.
    let r = wamdata(&["shard", "verify", work.path().to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("index.json"));
}

/// Every stage checks the files it reads against the `wamdata.json` of their directory: a
/// table rewritten by a later run that died before its `wamdata.json` (a mixed directory) is
/// refused naming the file and what the manifest records, before anything is written.
#[test]
fn stages_refuse_an_input_changed_after_its_manifest() {
    let t = wamdata_tests::tiny_plan(0);
    let work = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let copy = |from: &Path, name: &str| {
        let to = work.path().join(name);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
        to
    };
    // the plan: a rerun with another seed wrote plan.parquet and died before its wamdata.json
    let other = work.path().join("other-plan");
    wamdata_ok(&[
        "--quiet",
        "mix",
        "--in",
        &s(&t.curated),
        "--seed",
        "7",
        "--out",
        &s(&other),
    ]);
    let plan = copy(&t.plan, "plan");
    let replaced = std::fs::read(other.join("plan.parquet")).unwrap();
    assert_ne!(replaced, std::fs::read(plan.join("plan.parquet")).unwrap());
    std::fs::write(plan.join("plan.parquet"), &replaced).unwrap();
    // the curated and episode tables: a byte appended
    let curated = copy(&t.curated, "curated");
    let episodes = copy(&t.episodes, "episodes");
    for f in [
        curated.join("curated.parquet"),
        episodes.join("episodes.parquet"),
    ] {
        let mut b = std::fs::read(&f).unwrap();
        b.push(0);
        std::fs::write(&f, b).unwrap();
    }
    let (plan, curated, episodes) = (s(&plan), s(&curated), s(&episodes));
    let outs: Vec<String> = (1..=3)
        .map(|k| s(&work.path().join(format!("o{k}"))))
        .collect();
    let cases = [
        (
            vec!["shard", "--plan", plan.as_str(), "--out", outs[0].as_str()],
            "plan.parquet",
        ),
        (
            vec!["mix", "--in", curated.as_str(), "--out", outs[1].as_str()],
            "curated.parquet",
        ),
        (
            vec![
                "curate",
                "--in",
                episodes.as_str(),
                "--out",
                outs[2].as_str(),
            ],
            "episodes.parquet",
        ),
    ];
    for (args, file) in &cases {
        let mut a: Vec<&str> = vec!["--quiet"];
        a.extend(args.iter().copied());
        let r = wamdata(&a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(&format!("{file}: "))
                && err.contains("wamdata.json records")
                && err.contains("mixes files of two runs"),
            "{args:?}: {err}"
        );
        let out = Path::new(args[4]);
        let wrote = out.exists() && std::fs::read_dir(out).unwrap().count() > 0;
        assert!(!wrote, "{args:?} wrote into {}", out.display());
    }
}

/// `curate`, `mix` and `shard` refuse an `--out` holding another stage's artifact (here an
/// episode manifest's `wamdata.json`), leaving it as it was, unless `--force`.
#[test]
fn stages_refuse_to_write_over_another_artifact() {
    let t = wamdata_tests::tiny_plan(0);
    let work = tempfile::tempdir().unwrap();
    let foreign = work.path().join("episodes-like");
    std::fs::create_dir_all(&foreign).unwrap();
    let manifest = std::fs::read(t.episodes.join("wamdata.json")).unwrap();
    std::fs::write(foreign.join("wamdata.json"), &manifest).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let attempts: [Vec<String>; 3] = [
        vec![
            "curate".into(),
            "--in".into(),
            s(&t.episodes),
            "--out".into(),
            s(&foreign),
        ],
        vec![
            "mix".into(),
            "--in".into(),
            s(&t.curated),
            "--out".into(),
            s(&foreign),
        ],
        vec![
            "shard".into(),
            "--plan".into(),
            s(&t.plan),
            "--out".into(),
            s(&foreign),
        ],
    ];
    for args in &attempts {
        let mut a: Vec<&str> = vec!["--quiet"];
        a.extend(args.iter().map(String::as_str));
        let r = wamdata(&a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("holds another artifact")
                && err.contains("\"episodes\"")
                && err.contains("--force"),
            "{args:?}: {err}"
        );
        assert_eq!(
            std::fs::read(foreign.join("wamdata.json")).unwrap(),
            manifest
        );
        assert_eq!(
            std::fs::read_dir(&foreign).unwrap().count(),
            1,
            "{args:?} wrote"
        );
    }
    // --force: mix replaces it with a plan
    let mut a: Vec<&str> = vec!["--quiet"];
    a.extend(attempts[1].iter().map(String::as_str));
    a.push("--force");
    wamdata_ok(&a);
    let m: Value =
        serde_json::from_slice(&std::fs::read(foreign.join("wamdata.json")).unwrap()).unwrap();
    assert_eq!(m["kind"], "plan");
}
