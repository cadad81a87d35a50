//! The CLI frame: the action-space contract, help, exit codes, broken pipes, the demo.

use std::process::{Command, Stdio};

use serde_json::Value;
use wamdata_tests::{tiny_sample, wamdata, wamdata_bin, wamdata_ok};

#[test]
fn action_space_json_lists_the_80_slots_of_spec_section_3() {
    let doc: Value =
        serde_json::from_str(&wamdata_ok(&["schema", "action-space", "--json"])).unwrap();
    assert_eq!(doc["dim"], 80);
    let slots = doc["slots"].as_array().unwrap();
    assert_eq!(slots.len(), 80);
    let expect = |range: std::ops::Range<usize>, block: &str, part: &str| {
        for i in range {
            let s = &slots[i];
            assert_eq!(s["index"], i);
            assert_eq!(s["block"], block, "slot {i}");
            assert_eq!(s["part"], part, "slot {i}");
        }
    };
    expect(0..3, "left_arm", "position");
    expect(3..9, "left_arm", "rotation");
    expect(9..10, "left_arm", "gripper");
    expect(10..34, "left_arm", "hand");
    expect(34..37, "right_arm", "position");
    expect(37..43, "right_arm", "rotation");
    expect(43..44, "right_arm", "gripper");
    expect(44..68, "right_arm", "hand");
    expect(68..80, "reserved", "reserved");
    assert_eq!(slots[0]["unit"], "m");
    assert_eq!(slots[3]["name"], "left.rot6.r00");
    assert_eq!(
        slots[6]["name"], "left.rot6.r01",
        "6D is column-major: R00 R10 R20 R01 R11 R21"
    );
    assert_eq!(slots[43]["name"], "right.gripper");
    let blocks: Vec<(u64, u64)> = doc["blocks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| (b["start"].as_u64().unwrap(), b["end"].as_u64().unwrap()))
        .collect();
    assert_eq!(blocks, vec![(0, 34), (34, 68), (68, 80)]);
}

#[test]
fn text_output_is_an_aligned_table() {
    let text = wamdata_ok(&["schema", "action-space"]);
    assert!(text.starts_with("wamdata-action-space/1 (80 slots)"));
    let line = text.lines().find(|l| l.contains("right.gripper")).unwrap();
    assert!(line.trim_start().starts_with("43"), "{line}");
    // 2 header lines + header + rule + 80 rows.
    assert_eq!(text.lines().count(), 84);
}

#[test]
fn reasons_and_tables_are_printed() {
    let doc: Value = serde_json::from_str(&wamdata_ok(&["schema", "reasons", "--json"])).unwrap();
    let codes: Vec<&str> = doc["reasons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["code"].as_str().unwrap())
        .collect();
    for c in [
        "vision.black_frames",
        "signal.untracked_state",
        "ingest.missing_file",
    ] {
        assert!(codes.contains(&c), "{c}");
    }
    let doc: Value = serde_json::from_str(&wamdata_ok(&["--json", "schema", "tables"])).unwrap();
    let names: Vec<&str> = doc["tables"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        vec!["episodes", "curated", "rejects", "signals", "plan"]
    );
}

#[test]
fn every_subcommand_has_help_and_usage_errors_exit_2() {
    for args in [
        vec!["--help"],
        vec!["schema", "--help"],
        vec!["schema", "action-space", "--help"],
        vec!["demo", "--help"],
    ] {
        let out = wamdata(&args);
        assert!(out.status.success(), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage:"),
            "{args:?}"
        );
    }
    assert_eq!(wamdata(&["no-such-command"]).status.code(), Some(2));
    assert_eq!(
        wamdata(&["schema", "action-space", "--no-such-flag"])
            .status
            .code(),
        Some(2)
    );
    assert_eq!(
        wamdata(&["--threads", "0", "schema", "reasons"])
            .status
            .code(),
        Some(2)
    );
}

#[test]
fn a_closed_pipe_is_not_an_error() {
    let mut child = Command::new(wamdata_bin())
        .args(["schema", "tables"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end before the child writes.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn fatal_errors_exit_1_with_the_location_named() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, b"x").unwrap();
    // A demo output below a regular file cannot be created.
    let out = wamdata(&["demo", "--out", blocker.join("sub").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with("error: ") && err.contains("file/sub"),
        "{err}"
    );
}

#[test]
fn demo_runs_every_stage_and_its_shards_verify() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    // the tiny sample the other tests share (`--sample`: copied, not generated again; the
    // generator is tested in sample_data), two training steps and 4 evaluated windows: the
    // whole pipeline, not the whole epoch of the small sample (that is `wamdata demo` itself,
    // run by scripts/setup.sh)
    let sample = tiny_sample(0);
    let doc: Value = serde_json::from_str(&wamdata_ok(&[
        "demo",
        "--json",
        "--quiet",
        "--sample",
        sample.to_str().unwrap(),
        "--max-steps",
        "2",
        "--eval",
        "4",
        "--out",
        a.to_str().unwrap(),
    ]))
    .unwrap();
    assert_eq!(doc["stages"][0]["stage"], "contract");
    assert_eq!(doc["stages"][0]["status"], "done");
    assert_eq!(doc["stages"][1]["stage"], "sample-data");
    assert!(
        doc["stages"][1]["status"]
            .as_str()
            .unwrap()
            .starts_with("done: "),
        "{doc}"
    );
    assert_eq!(doc["stages"][2]["stage"], "ingest");
    assert!(
        doc["stages"][2]["status"]
            .as_str()
            .unwrap()
            .starts_with("done: "),
        "{doc}"
    );
    for (k, stage) in [
        (3, "curate"),
        (4, "mix"),
        (5, "shard"),
        (6, "train"),
        (7, "predict"),
        (8, "card"),
    ] {
        assert_eq!(doc["stages"][k]["stage"], stage, "{doc}");
        assert!(
            doc["stages"][k]["status"]
                .as_str()
                .unwrap()
                .starts_with("done: "),
            "{doc}"
        );
    }
    assert_eq!(doc["stages"].as_array().unwrap().len(), 9, "{doc}");
    for st in doc["stages"].as_array().unwrap() {
        assert!(st["seconds"].as_f64().is_some_and(|s| s >= 0.0), "{st}");
    }
    // One run: byte-for-byte determinism of each stage is tested where the stage is (ingest,
    // curate_job, mix, shards, train, card); here every output the demo names must exist and
    // the shard set it wrote must verify, its order visiting every window once.
    for f in [
        "wamdata.json",
        "sample/ground_truth.json",
        "sample/sources.toml",
        "contract/action_space.json",
        "contract/reasons.json",
        "contract/tables.json",
        "curated/curated.parquet",
        "curated/report.json",
        "curated/report.md",
        "plan/plan.parquet",
        "shards/index.json",
        "shards/index.parquet",
        "card/croissant.json",
    ] {
        assert!(a.join(f).is_file(), "the demo wrote no {f}");
    }
    let verified: Value = serde_json::from_str(&wamdata_ok(&[
        "shard",
        "verify",
        a.join("shards").to_str().unwrap(),
        "--order",
        "--json",
    ]))
    .unwrap();
    assert_eq!(
        verified["problems"].as_array().map(Vec::len),
        Some(0),
        "{verified}"
    );
    let n_windows = verified["n_windows"].as_u64().unwrap();
    assert!(n_windows > 0, "{verified}");
    assert_eq!(
        verified["order"]["check"]["n_visited"], n_windows,
        "{verified}"
    );
    assert_eq!(verified["order"]["check"]["n_duplicates"], 0, "{verified}");
    // the example prediction comes back in native units through the sample's index maps
    let eval: Value =
        serde_json::from_slice(&std::fs::read(a.join("run/eval.json")).unwrap()).unwrap();
    let n_eval = eval["n_windows"].as_u64().unwrap();
    assert!((1..=4).contains(&n_eval), "--eval 4: {eval}");
    let example: Value =
        serde_json::from_slice(&std::fs::read(a.join("run/predict.json")).unwrap()).unwrap();
    let native = &example["prediction"]["native"];
    assert!(
        native["steps"].as_array().is_some_and(|s| !s.is_empty()),
        "{example}"
    );
    let card = std::fs::read_to_string(a.join("card/README.md")).unwrap();
    assert!(card.starts_with("---\n"), "the card has YAML front matter");
    assert!(a.join("card/plots").is_dir());
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(a.join("wamdata.json")).unwrap()).unwrap();
    assert_eq!(manifest["format"], "wamdata.artifact");
    assert_eq!(manifest["kind"], "demo");
    assert_eq!(manifest["outputs"].as_array().unwrap().len(), 3);
    assert_eq!(
        std::fs::read(a.join("sample/ground_truth.json")).unwrap(),
        std::fs::read(sample.join("ground_truth.json")).unwrap(),
        "the demo ran on a copy of the sample --sample names"
    );
}

#[test]
fn demo_sample_must_be_a_sample_and_excludes_scale() {
    let dir = tempfile::tempdir().unwrap();
    let not_a_sample = dir.path().join("empty");
    std::fs::create_dir_all(&not_a_sample).unwrap();
    let out = wamdata(&[
        "demo",
        "--sample",
        not_a_sample.to_str().unwrap(),
        "--out",
        dir.path().join("a").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("empty") && err.contains("ground_truth.json"),
        "{err}"
    );
    let out = wamdata(&[
        "demo",
        "--sample",
        not_a_sample.to_str().unwrap(),
        "--scale",
        "tiny",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn the_readme_toml_examples_are_valid() {
    let readme =
        std::fs::read_to_string(wamdata_tests::workspace_root().join("README.md")).unwrap();
    let blocks: Vec<&str> = readme
        .split("```toml\n")
        .skip(1)
        .map(|b| &b[..b.find("```").unwrap()])
        .collect();
    let index_map = blocks
        .iter()
        .find(|b| b.contains("[[action]]"))
        .expect("an index-map example");
    let config = wamdata_manifests::index_map::IndexMapConfig::from_toml_str(index_map)
        .unwrap_or_else(|e| panic!("{e}"));
    let map = config.build().unwrap_or_else(|e| panic!("{e}"));
    // Right-arm position, 6D rotation and gripper: slots 34–43.
    assert_eq!(
        map.action().mask().indices().collect::<Vec<_>>(),
        (34..44).collect::<Vec<_>>()
    );
    let recipe = blocks
        .iter()
        .find(|b| b.contains("[shares]"))
        .expect("a recipe example");
    let recipe = wamdata_mixture::Recipe::from_toml_str(recipe).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        recipe,
        wamdata_mixture::Recipe::default(),
        "the README shows the built-in recipe"
    );
}
