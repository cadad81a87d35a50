//! `wamdata ingest` on runs that keep nothing, on the real G1 LeRobot fixture: a source that
//! contributes no episode exits 4 (unless `--allow-empty`) with its commonest reject reason and
//! one example, while the other sources' episodes are kept and the manifest is written; a
//! LeRobot dataset without an index map is ingested fully masked and flagged; a mistake inside an
//! inline index map names its key, the bad value and the valid choices.

use std::collections::BTreeMap;
use std::path::Path;

use bytes::Bytes;
use wamdata_manifests::episode::read_episodes;
use wamdata_manifests::rejects::read_rejects;
use wamdata_manifests::signals::read_signals;
use wamdata_tests::{wamdata, workspace_root};

/// The exit code of a run that produced nothing usable (cli/src/exit.rs).
const NOTHING_PRODUCED: i32 = 4;

/// One `[[source]]` over the G1 fixture, named `name`, with `camera` as the head video key and
/// `map` appended to its dataset (an `[source.dataset.index_map]` table or nothing).
fn g1_source(name: &str, camera: &str, map: &str) -> String {
    let root = workspace_root().join("tests/fixtures/third_party");
    format!(
        r#"
[[source]]
name = "{name}"
kind = "lerobot"
type = "real"
root = "{}"
target_fps = 30
frame = "g1_joints"
sub_dataset = "dataset"

[[source.dataset]]
path = "lerobot_v21_g1"
cameras = {{ head = "{camera}" }}
{map}
"#,
        root.display()
    )
}

const HANDS_MAP: &str = r#"
[source.dataset.index_map]
id = "g1.hands.test"
frame = "g1_joints"

[[source.dataset.index_map.action]]
field = "action"
components = [14, 15, 16, 17, 18, 19]
to = "left.hand"
"#;

/// `wamdata --quiet [global] ingest --config … --out DIR/out [flags]`.
fn run_ingest(config_text: &str, dir: &Path, global: &[&str]) -> (std::process::Output, String) {
    run_ingest_with(config_text, dir, global, &[])
}

fn run_ingest_with(
    config_text: &str,
    dir: &Path,
    global: &[&str],
    flags: &[&str],
) -> (std::process::Output, String) {
    let config = dir.join("sources.toml");
    std::fs::write(&config, config_text).unwrap();
    let out = dir.join("out");
    let mut args = vec!["--quiet"];
    args.extend_from_slice(global);
    args.extend_from_slice(&[
        "ingest",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    args.extend_from_slice(flags);
    let o = wamdata(&args);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    (o, stderr)
}

#[test]
fn a_source_that_keeps_nothing_exits_4_with_its_commonest_reason_and_an_example() {
    let tmp = tempfile::tempdir().unwrap();
    // a mistyped camera key: every episode is rejected
    let text = g1_source("g1", "observation.images.cam_hgh", HANDS_MAP);
    let (o, stderr) = run_ingest(&text, tmp.path(), &[]);
    assert_eq!(o.status.code(), Some(NOTHING_PRODUCED), "{stderr}");
    // the manifest is written all the same, with every listed episode a reject
    let out = tmp.path().join("out");
    let read = |f: &str| Bytes::from(std::fs::read(out.join(f)).unwrap());
    let episodes = read_episodes(read("episodes.parquet"), "episodes.parquet").unwrap();
    let rejects = read_rejects(read("rejects.parquet"), "rejects.parquet").unwrap();
    assert!(episodes.is_empty());
    assert_eq!(rejects.len(), 100);
    // the commonest reason of the rejects table, its count, and its first reject by id
    let mut by_code: BTreeMap<&str, usize> = BTreeMap::new();
    for r in &rejects {
        *by_code.entry(r.reason.code()).or_default() += 1;
    }
    let (code, n) = by_code
        .iter()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
        .map(|(c, n)| (*c, *n))
        .unwrap();
    let first = rejects.iter().find(|r| r.reason.code() == code).unwrap();
    let want = format!(
        "source 'g1' kept no episode: 100 of 100 listed were rejected, {n} of them for {code} (e.g. {}: {} field '{}'",
        first.episode_id, first.file, first.field
    );
    assert!(stderr.contains(&want), "{want}\n--- stderr:\n{stderr}");
    assert!(stderr.contains("--allow-empty"), "{stderr}");
    assert!(stderr.contains("rejects.parquet"), "{stderr}");

    // --allow-empty accepts it; the JSON summary names the empty source
    let (o, stderr) = run_ingest(&text, tmp.path(), &["--json"]);
    assert_eq!(o.status.code(), Some(NOTHING_PRODUCED), "{stderr}");
    let (o, stderr) = run_ingest_with(&text, tmp.path(), &["--json"], &["--allow-empty"]);
    assert!(o.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let empty = &v["empty_sources"];
    assert_eq!(empty.as_array().unwrap().len(), 1, "{v}");
    assert_eq!(empty[0]["source"], "g1");
    assert_eq!(empty[0]["listed"], 100);
    assert_eq!(empty[0]["rejects"], 100);
    assert_eq!(empty[0]["commonest_reason"], code);
    assert_eq!(empty[0]["commonest_count"], n);
    assert_eq!(
        empty[0]["example"]["episode_id"],
        first.episode_id.to_string()
    );
}

#[test]
fn an_empty_source_beside_a_good_one_fails_the_run_but_loses_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let text = format!(
        "{}{}",
        g1_source("good", "observation.images.cam_high", HANDS_MAP),
        g1_source("typo", "observation.images.cam_hgh", HANDS_MAP),
    );
    let (o, stderr) = run_ingest(&text, tmp.path(), &[]);
    assert_eq!(o.status.code(), Some(NOTHING_PRODUCED), "{stderr}");
    assert!(stderr.contains("source 'typo' kept no episode"), "{stderr}");
    assert!(!stderr.contains("source 'good'"), "{stderr}");
    let out = tmp.path().join("out");
    let episodes = read_episodes(
        Bytes::from(std::fs::read(out.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap();
    let ids: Vec<String> = episodes.iter().map(|e| e.episode_id.to_string()).collect();
    assert_eq!(episodes.len(), 1, "{ids:?}");
    assert_eq!(episodes[0].source, "good");
}

#[test]
fn a_lerobot_dataset_without_an_index_map_is_ingested_fully_masked_and_flagged() {
    let tmp = tempfile::tempdir().unwrap();
    let text = g1_source("g1", "observation.images.cam_high", "");
    let (o, stderr) = run_ingest(&text, tmp.path(), &["--json"]);
    assert!(o.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 1, "{v}");
    let sub = &v["sub_datasets"][0];
    assert_eq!(sub["sub_dataset"], "lerobot_v21_g1");
    assert_eq!(sub["fully_masked"], true, "{v}");
    assert_eq!(v["sources"][0]["fully_masked"], true, "{v}");

    let out = tmp.path().join("out");
    let episodes = read_episodes(
        Bytes::from(std::fs::read(out.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap();
    let e = &episodes[0];
    assert_eq!(e.index_map_id, "g1.unmapped.v1");
    for f in ["action", "observation.state"] {
        assert!(
            e.native_fields.iter().any(|n| n == f),
            "{f} not kept: {:?}",
            e.native_fields
        );
    }
    let p = out.join(&e.signals_uri);
    let s = read_signals(
        Bytes::from(std::fs::read(&p).unwrap()),
        &p.display().to_string(),
    )
    .unwrap();
    assert_eq!(s.len() as u64, e.num_target_frames);
    assert!(s.action_mask.iter().all(|m| m.count() == 0));
    assert!(s.state_mask.iter().all(|m| m.count() == 0));

    // the text summary says so
    let (o, stderr) = run_ingest(&text, tmp.path(), &[]);
    assert!(o.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("note: g1/lerobot_v21_g1 has no index map"),
        "{stdout}"
    );
}

/// Every mistake inside an inline map: the message names the key path, the bad value and what
/// is valid (not serde's "data did not match any variant of untagged enum").
#[test]
fn errors_inside_an_inline_index_map_name_the_key_the_value_and_the_choices() {
    let cases: [(&str, &str, &[&str]); 4] = [
        (
            "to = \"left.hand\"",
            "to = \"left.hnd\"",
            &[
                "index_map.action[0].to",
                "invalid target 'left.hnd'",
                "left|right . position|rotation|gripper|hand, or reserved",
            ],
        ),
        (
            "to = \"left.hand\"",
            "to = \"left.hand\"\nconvert = { kind = \"lineer\" }",
            &[
                "index_map.action[0].convert",
                "lineer",
                "`linear`",
                "`gripper`",
            ],
        ),
        (
            "to = \"left.hand\"",
            "tto = \"left.hand\"",
            &["index_map.action[0]", "unknown field `tto`", "`to`"],
        ),
        (
            "components = [14, 15, 16, 17, 18, 19]",
            "components = [14, \"x\"]",
            &["index_map.action[0].components[1]", "\"x\""],
        ),
    ];
    for (from, to, wants) in cases {
        let tmp = tempfile::tempdir().unwrap();
        let map = HANDS_MAP.replace(from, to);
        assert_ne!(map, HANDS_MAP);
        let text = g1_source("g1", "observation.images.cam_high", &map);
        let (o, stderr) = run_ingest(&text, tmp.path(), &[]);
        assert_eq!(o.status.code(), Some(1), "{to}: {stderr}");
        assert!(
            !stderr.contains("did not match any variant"),
            "{to}: {stderr}"
        );
        for w in wants {
            assert!(stderr.contains(w), "{to}: no {w:?} in:\n{stderr}");
        }
        assert!(stderr.contains("sources.toml"), "{to}: {stderr}");
    }
}
