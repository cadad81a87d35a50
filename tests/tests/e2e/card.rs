//! `wamdata card` end to end on the tiny sample: ingest → curate → mix → a plan cut down to one
//! episode per source (as the shards test does, so the test stays fast) → shard, the chain the
//! tests share through the on-disk cache (`wamdata_tests::tiny_shards_one_per_source`; each stage
//! is tested where it is) → card. Checks the summary, byte-identical cards (PNGs included) from
//! two runs, the `--licenses` input, the refusal of a plan the shards were not made from, and —
//! with third-party tools only (tests/py/check_card.py) — `mlcroissant validate` on
//! croissant.json, every file's SHA-256, the segments read through mlcroissant, the YAML front
//! matter parsed by PyYAML and every image a PNG.

use std::path::{Path, PathBuf};

use serde_json::Value;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest};
use wamdata_tests::{
    run_python, tiny_plan, tiny_shards_one_per_source, tree_digest, wamdata, wamdata_ok,
};

struct Chain {
    work: tempfile::TempDir,
    plan: PathBuf,
    full_plan: PathBuf,
    shards: PathBuf,
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// The cached chain: the whole plan, the plan of one episode per source and its shard set, and
/// a fresh work directory for the cards.
fn chain() -> Chain {
    let (plan, shards) = tiny_shards_one_per_source(0);
    Chain {
        work: tempfile::tempdir().unwrap(),
        plan,
        full_plan: tiny_plan(0).plan,
        shards,
    }
}

#[test]
fn card_of_the_tiny_sample_is_deterministic_and_validates_with_mlcroissant() {
    let ch = chain();
    let (a, b) = (ch.work.path().join("card_a"), ch.work.path().join("card_b"));
    let summary: Value = serde_json::from_str(&wamdata_ok(&[
        "--quiet",
        "--json",
        "card",
        "--plan",
        &s(&ch.plan),
        "--shards",
        &s(&ch.shards),
        "--out",
        &s(&a),
    ]))
    .unwrap();
    let index: Value =
        serde_json::from_slice(&std::fs::read(ch.shards.join("index.json")).unwrap()).unwrap();
    assert_eq!(summary["n_windows"], index["n_windows"]);
    assert_eq!(summary["set_digest"], index["set_digest"]);
    let files: Vec<&str> = summary["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    for f in [
        "README.md",
        "croissant.json",
        "wamdata.json",
        "plots/shares.png",
        "plots/hours.png",
        "plots/removals.png",
        "plots/lengths.png",
        "plots/canvas.png",
        "plots/actions-00.png",
    ] {
        assert!(files.contains(&f), "{f} in {files:?}");
    }
    assert!(
        summary["warnings"].as_array().unwrap().is_empty(),
        "the sample's six sources have licenses and the sample's signals are read: {}",
        summary["warnings"]
    );

    // Same inputs → the same bytes, PNGs included (a second run, another thread count).
    wamdata_ok(&[
        "--quiet",
        "--threads",
        "1",
        "card",
        "--plan",
        &s(&ch.plan),
        "--shards",
        &s(&ch.shards),
        "--out",
        &s(&b),
    ]);
    assert_eq!(tree_digest(&a), tree_digest(&b));
    let m = ArtifactManifest::from_json_bytes(&std::fs::read(a.join("wamdata.json")).unwrap(), "w")
        .unwrap();
    assert_eq!(m.kind, ArtifactKind::Card);
    assert_eq!(
        m.outputs.len(),
        files.len() - 1,
        "every file but wamdata.json itself"
    );

    // The card's content: sections, the mixture's sources, the curation reasons.
    let readme = std::fs::read_to_string(a.join("README.md")).unwrap();
    for section in [
        "## Mixture",
        "## What the shards hold",
        "## Curation",
        "## Clip geometry and canvas",
        "## Unified action space",
        "## Normalisation statistics",
        "## Licenses",
        "## Provenance",
    ] {
        assert!(readme.contains(section), "{section}");
    }
    for source in [
        "agibot",
        "droid",
        "egocentric",
        "interndata",
        "robocoin",
        "so101",
    ] {
        assert!(readme.contains(&format!("| {source} |")), "{source}");
    }
    assert!(readme.contains("`vision.black_frames`"), "a removal reason");
    assert!(readme.contains("| agibot_g1 |"), "slot fill per embodiment");
    assert!(readme.contains(index["set_digest"].as_str().unwrap()));

    // Third-party readers.
    let py: Value =
        serde_json::from_str(&run_python("check_card.py", &[&s(&a), &s(&ch.shards)])).unwrap();
    assert_eq!(py["validate_rc"], 0, "{}", py["validate_output"]);
    let out = py["validate_output"].as_str().unwrap();
    assert!(!out.contains("error"), "{out}");
    assert_eq!(py["sha256_match"], true);
    assert_eq!(
        py["n_file_objects"].as_u64().unwrap(),
        2 + index["shards"].as_array().unwrap().len() as u64
    );
    assert_eq!(py["segments_records"], index["n_segments"]);
    let fm = &py["front_matter"];
    assert_eq!(fm["task_categories"], serde_json::json!(["robotics"]));
    assert_eq!(fm["size_categories"], serde_json::json!(["n<1K"]));
    assert_eq!(
        fm["license"],
        serde_json::json!(["cc-by-4.0", "cc-by-nc-sa-4.0", "other"])
    );
    assert_eq!(fm["configs"][0]["data_files"][0]["path"], "index.parquet");
    let images = py["images"].as_object().unwrap();
    assert!(images.len() >= 6, "{images:?}");
    for (name, wh) in images {
        assert!(wh[0].as_u64().unwrap() > 0, "{name} is a PNG");
    }

    // --licenses replaces entries; a bad file is refused naming it and the key.
    let lic = ch.work.path().join("licenses.toml");
    std::fs::write(
        &lic,
        "[sources.robocoin]\nlicense = \"apache-2.0\"\nname = \"RoboCOIN\"\nurl = \"https://example.invalid/robocoin\"\n",
    )
    .unwrap();
    let c = ch.work.path().join("card_c");
    wamdata_ok(&[
        "--quiet",
        "card",
        "--plan",
        &s(&ch.plan),
        "--shards",
        &s(&ch.shards),
        "--out",
        &s(&c),
        "--licenses",
        &s(&lic),
    ]);
    let readme_c = std::fs::read_to_string(c.join("README.md")).unwrap();
    assert!(
        readme_c.contains("- \"apache-2.0\""),
        "front matter license list"
    );
    assert!(readme_c.contains("| robocoin | RoboCOIN | `apache-2.0` |"));
    std::fs::write(&lic, "[sources.robocoin]\nlicence = \"mit\"\n").unwrap();
    let r = wamdata(&[
        "card",
        "--plan",
        &s(&ch.plan),
        "--shards",
        &s(&ch.shards),
        "--out",
        &s(&c),
        "--licenses",
        &s(&lic),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("licenses.toml") && err.contains("licence"),
        "{err}"
    );

    // A plan the shards were not written from: refused, naming the shard set's wamdata.json.
    let r = wamdata(&[
        "card",
        "--plan",
        &s(&ch.full_plan),
        "--shards",
        &s(&ch.shards),
        "--out",
        &s(&c),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("wamdata.json") && err.contains("plan.parquet"),
        "{err}"
    );
}
