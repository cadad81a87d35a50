//! The corruption corpus (`tests/fixtures/bad/`, docs/bad-inputs.md) against its inventory
//! (`INVENTORY.toml`): every file of the corpus is listed exactly once; every case gives exactly
//! its one expected outcome — a reject with its reason code, field, file and message for a broken
//! episode (the batch goes on: the fine episodes are ingested, and episodes = ingested + rejected,
//! ingested = kept + trimmed + dropped), or an exit code and a message naming the file for a
//! stage-level refusal. One test per context, so that nextest runs them side by side.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use bytes::Bytes;
use wamdata_manifests::curated::{Outcome, read_curated};
use wamdata_manifests::episode::{EpisodeRecord, read_episodes};
use wamdata_manifests::plan::{read_plan, write_plan};
use wamdata_manifests::rejects::{RejectRecord, read_rejects};
use wamdata_tests::{wamdata, wamdata_ok, workspace_root};

fn corpus() -> PathBuf {
    workspace_root().join("tests/fixtures/bad")
}

fn inventory() -> toml::Table {
    let p = corpus().join("INVENTORY.toml");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: not TOML: {e}", p.display()))
}

fn tables<'a>(inv: &'a toml::Table, key: &str) -> Vec<&'a toml::Table> {
    inv.get(key)
        .and_then(toml::Value::as_array)
        .map(|a| a.iter().filter_map(toml::Value::as_table).collect())
        .unwrap_or_default()
}

fn str_of<'a>(t: &'a toml::Table, key: &str) -> &'a str {
    t.get(key)
        .and_then(toml::Value::as_str)
        .unwrap_or_else(|| panic!("INVENTORY.toml: '{key}' missing in {t:?}"))
}

fn strs(t: &toml::Table, key: &str) -> Vec<String> {
    t.get(key)
        .and_then(toml::Value::as_array)
        .map(|a| {
            a.iter()
                .map(|v| v.as_str().expect("a string").to_string())
                .collect()
        })
        .unwrap_or_default()
}

fn context<'a>(inv: &'a toml::Table, name: &str) -> &'a toml::Table {
    tables(inv, "context")
        .into_iter()
        .find(|c| str_of(c, "name") == name)
        .unwrap_or_else(|| panic!("INVENTORY.toml has no context '{name}'"))
}

fn cases<'a>(inv: &'a toml::Table, ctx: &str) -> Vec<&'a toml::Table> {
    tables(inv, "case")
        .into_iter()
        .filter(|c| str_of(c, "context") == ctx)
        .collect()
}

/// Every file under `root`, relative, sorted (symlinks count as files).
fn files_under(root: &Path) -> Vec<String> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).expect("readable directory") {
            let p = e.expect("entry").path();
            let ft = std::fs::symlink_metadata(&p).expect("metadata").file_type();
            if ft.is_dir() {
                walk(&p, root, out);
            } else {
                let rel = p.strip_prefix(root).expect("under root");
                out.push(rel.to_string_lossy().into_owned());
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

#[test]
fn every_corpus_file_is_inventoried_once_and_every_entry_exists() {
    let inv = inventory();
    assert_eq!(str_of(&inv, "format"), "wamdata-bad-corpus/1");
    let mut listed: BTreeMap<String, String> = BTreeMap::new();
    let mut add = |f: String, owner: String| {
        if let Some(prev) = listed.insert(f.clone(), owner.clone()) {
            panic!("{f} is listed twice in INVENTORY.toml ({prev} and {owner})");
        }
    };
    let contexts: BTreeSet<String> = tables(&inv, "context")
        .iter()
        .map(|c| str_of(c, "name").to_string())
        .collect();
    for c in tables(&inv, "context") {
        for f in strs(c, "files") {
            add(f, format!("context {}", str_of(c, "name")));
        }
    }
    let mut names = BTreeSet::new();
    for c in tables(&inv, "case") {
        let name = str_of(c, "name");
        assert!(names.insert(name), "case {name} appears twice");
        assert!(
            contexts.contains(str_of(c, "context")),
            "case {name}: no context {}",
            str_of(c, "context")
        );
        for f in strs(c, "files") {
            add(f, format!("case {name}"));
        }
    }
    let on_disk: BTreeSet<String> = files_under(&corpus())
        .into_iter()
        .filter(|f| f != "INVENTORY.toml")
        .collect();
    let unlisted: Vec<_> = on_disk
        .iter()
        .filter(|f| !listed.contains_key(*f))
        .collect();
    assert!(
        unlisted.is_empty(),
        "files under tests/fixtures/bad/ that INVENTORY.toml does not list: {unlisted:#?}"
    );
    let missing: Vec<_> = listed.keys().filter(|f| !on_disk.contains(*f)).collect();
    assert!(
        missing.is_empty(),
        "INVENTORY.toml lists files that do not exist: {missing:#?}"
    );
    // every context has a test below
    let tested: BTreeSet<String> = ["lerobot_v21", "egodex", "droid_rlds", "rosbag", "pipeline"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(
        contexts, tested,
        "a context without its test in bad_inputs.rs"
    );
    // the corpus stays small
    let bytes: u64 = on_disk
        .iter()
        .map(|f| std::fs::metadata(corpus().join(f)).map_or(0, |m| m.len()))
        .sum();
    assert!(
        bytes < 2 << 20,
        "the corpus holds {bytes} bytes (keep it under 2 MiB)"
    );
}

struct Ingested {
    episodes: Vec<EpisodeRecord>,
    rejects: Vec<RejectRecord>,
}

fn read_ingested(out: &Path) -> Ingested {
    let read = |f: &str| Bytes::from(std::fs::read(out.join(f)).unwrap());
    Ingested {
        episodes: read_episodes(read("episodes.parquet"), "episodes.parquet").unwrap(),
        rejects: read_rejects(read("rejects.parquet"), "rejects.parquet").unwrap(),
    }
}

/// Runs an ingest context (and curate, when it says so) and checks every case of it.
fn check_ingest_context(name: &str) {
    let inv = inventory();
    let ctx = context(&inv, name);
    assert_eq!(str_of(ctx, "kind"), "ingest");
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join(name);
    copy_tree(&corpus().join(name), &root);
    let the_cases = cases(&inv, name);
    for c in &the_cases {
        if let Some(link) = c.get("symlink").and_then(toml::Value::as_str) {
            // a file outside the dataset root, and the episode's path a symlink to it
            let outside = tmp.path().join("outside.mp4");
            std::fs::write(&outside, b"not reachable from the dataset").unwrap();
            let at = root.join(link);
            std::fs::create_dir_all(at.parent().unwrap()).unwrap();
            std::os::unix::fs::symlink(&outside, &at).unwrap();
        }
    }
    let out = tmp.path().join("episodes");
    wamdata_ok(&[
        "--quiet",
        "ingest",
        "--config",
        root.join("sources.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let got = read_ingested(&out);

    // the accounting invariant: every listed episode is in exactly one table
    let n = ctx
        .get("episodes")
        .and_then(toml::Value::as_integer)
        .unwrap() as usize;
    let ids: BTreeSet<&str> = got
        .episodes
        .iter()
        .map(|e| e.episode_id.as_str())
        .chain(got.rejects.iter().map(|r| r.episode_id.as_str()))
        .collect();
    assert_eq!(
        got.episodes.len() + got.rejects.len(),
        n,
        "{name}: {} ingested + {} rejected, the source lists {n}: {:#?}",
        got.episodes.len(),
        got.rejects.len(),
        got.rejects
    );
    assert_eq!(ids.len(), n, "{name}: an episode is in both tables");
    // the batch went on: the fine episodes are in
    for fine in strs(ctx, "fine") {
        assert!(
            got.episodes.iter().any(|e| e.native_id == fine),
            "{name}: the fine episode {fine} was not ingested: {:#?}",
            got.rejects
        );
    }
    if let Some(langs) = ctx.get("language").and_then(toml::Value::as_table) {
        for (native, want) in langs {
            let e = got
                .episodes
                .iter()
                .find(|e| &e.native_id == native)
                .unwrap_or_else(|| panic!("{name}: {native} was not ingested"));
            assert_eq!(Some(e.language.as_str()), want.as_str(), "{name}: {native}");
        }
    }
    // exactly one reject per ingest case, nothing else rejected
    let ingest_cases: Vec<_> = the_cases
        .iter()
        .filter(|c| str_of(c, "stage") == "ingest")
        .collect();
    let mut expected_rejects = BTreeSet::new();
    for c in &ingest_cases {
        let case = str_of(c, "name");
        let ep = str_of(c, "episode");
        expected_rejects.insert(ep.to_string());
        let r = got
            .rejects
            .iter()
            .find(|r| r.native_id == ep)
            .unwrap_or_else(|| panic!("case {case}: {ep} is not rejected: {:#?}", got.rejects));
        assert_eq!(r.reason.code(), str_of(c, "reason"), "case {case}: {r:#?}");
        assert_eq!(r.field, str_of(c, "field"), "case {case}: {r:#?}");
        assert!(
            r.file.ends_with(str_of(c, "file")),
            "case {case}: the reject names {}, expected …{}",
            r.file,
            str_of(c, "file")
        );
        for m in strs(c, "message") {
            assert!(
                r.message.contains(&m),
                "case {case}: the message should contain {m:?}: {}",
                r.message
            );
        }
    }
    let unexpected: Vec<_> = got
        .rejects
        .iter()
        .filter(|r| !expected_rejects.contains(&r.native_id))
        .collect();
    assert!(
        unexpected.is_empty(),
        "{name}: rejects no case expects: {unexpected:#?}"
    );

    if ctx.get("curate").and_then(toml::Value::as_bool) != Some(true) {
        assert!(the_cases.iter().all(|c| str_of(c, "stage") == "ingest"));
        return;
    }
    let cur = tmp.path().join("curated");
    wamdata_ok(&[
        "--quiet",
        "curate",
        "--in",
        out.to_str().unwrap(),
        "--out",
        cur.to_str().unwrap(),
    ]);
    let rows = read_curated(
        Bytes::from(std::fs::read(cur.join("curated.parquet")).unwrap()),
        "curated.parquet",
    )
    .unwrap();
    // curate's accounting: every ingested episode is kept, trimmed or dropped, once
    assert_eq!(rows.len(), got.episodes.len(), "{name}: curated rows");
    let count = |o: Outcome| rows.iter().filter(|r| r.outcome == o).count();
    assert_eq!(
        count(Outcome::Kept) + count(Outcome::Trimmed) + count(Outcome::Dropped),
        rows.len()
    );
    let id_of = |native: &str| {
        got.episodes
            .iter()
            .find(|e| e.native_id == native)
            .unwrap_or_else(|| panic!("{native} was not ingested"))
            .episode_id
            .clone()
    };
    let mut expected_drops = BTreeSet::new();
    for c in the_cases.iter().filter(|c| str_of(c, "stage") == "curate") {
        let case = str_of(c, "name");
        let id = id_of(str_of(c, "episode"));
        expected_drops.insert(id.clone());
        let r = rows
            .iter()
            .find(|r| r.episode_id == id)
            .unwrap_or_else(|| panic!("case {case}: no curated row"));
        assert_eq!(r.outcome, Outcome::Dropped, "case {case}: {r:#?}");
        assert_eq!(
            r.drop_reason.map(|x| x.code()),
            Some(str_of(c, "reason")),
            "case {case}: {r:#?}"
        );
        assert!(
            r.evidence.iter().any(|e| e.name == str_of(c, "field")),
            "case {case}: no evidence {}: {:#?}",
            str_of(c, "field"),
            r.evidence
        );
    }
    // the fine episodes are not dropped for a reason a case names
    for fine in strs(ctx, "fine") {
        let id = id_of(&fine);
        let r = rows.iter().find(|r| r.episode_id == id).unwrap();
        assert!(
            r.outcome != Outcome::Dropped,
            "{name}: the fine episode {fine} was dropped: {r:#?}"
        );
    }
    for r in rows.iter().filter(|r| r.outcome == Outcome::Dropped) {
        assert!(
            expected_drops.contains(&r.episode_id),
            "{name}: a drop no case expects: {r:#?}"
        );
    }
}

#[test]
fn lerobot_v21_cases() {
    check_ingest_context("lerobot_v21");
}

#[test]
fn egodex_cases() {
    check_ingest_context("egodex");
}

#[test]
fn droid_rlds_cases() {
    check_ingest_context("droid_rlds");
}

#[test]
fn rosbag_cases() {
    check_ingest_context("rosbag");
}

/// The pipeline context: ingest, curate, mix, shard and one training step on its good episodes,
/// then each case on a fresh copy of those outputs.
#[test]
fn pipeline_cases() {
    let inv = inventory();
    let ctx_root = corpus().join("pipeline");
    assert_eq!(str_of(context(&inv, "pipeline"), "kind"), "pipeline");
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base");
    let p = |x: &str| base.join(x).to_str().unwrap().to_string();
    let cfg = ctx_root.join("sources.toml");
    wamdata_ok(&[
        "--quiet",
        "ingest",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        &p("episodes"),
    ]);
    wamdata_ok(&[
        "--quiet",
        "curate",
        "--in",
        &p("episodes"),
        "--out",
        &p("curated"),
    ]);
    let recipe = ctx_root.join("recipe.toml");
    wamdata_ok(&[
        "--quiet",
        "mix",
        "--in",
        &p("curated"),
        "--recipe",
        recipe.to_str().unwrap(),
        "--out",
        &p("plan"),
    ]);
    wamdata_ok(&[
        "--quiet",
        "shard",
        "--plan",
        &p("plan"),
        "--out",
        &p("shards"),
    ]);
    let train = ctx_root.join("train.toml");
    wamdata_ok(&[
        "--quiet",
        "train",
        "--shards",
        &p("shards"),
        "--out",
        &p("run"),
        "--config",
        train.to_str().unwrap(),
        "--max-steps",
        "1",
    ]);
    // the undamaged outputs pass the checks the cases break
    let sound = wamdata(&["--quiet", "shard", "verify", &p("shards")]);
    assert!(
        sound.status.success(),
        "{}",
        String::from_utf8_lossy(&sound.stderr)
    );

    let the_cases = cases(&inv, "pipeline");
    assert!(!the_cases.is_empty());
    for (k, c) in the_cases.iter().enumerate() {
        let case = str_of(c, "name");
        // the plan lineage names absolute paths: damage a copy beside the base outputs, and
        // let the commands that follow the lineage read the base ones
        let work = tmp.path().join(format!("case{k}"));
        for d in ["shards", "run", "plan"] {
            copy_tree(&base.join(d), &work.join(d));
        }
        if let Some(flip) = c.get("flip").and_then(toml::Value::as_table) {
            let f = work.join(str_of(flip, "file"));
            let mut b = std::fs::read(&f).unwrap_or_else(|e| panic!("case {case}: {e}"));
            let at = flip.get("at").and_then(toml::Value::as_integer).unwrap();
            let i = if at < 0 {
                b.len() - at.unsigned_abs() as usize
            } else {
                at as usize
            };
            b[i] ^= 0x01;
            std::fs::write(&f, &b).unwrap();
        }
        if let Some(id) = c.get("plan_episode").and_then(toml::Value::as_str) {
            let f = work.join("plan/plan.parquet");
            let mut rows =
                read_plan(Bytes::from(std::fs::read(&f).unwrap()), "plan.parquet").unwrap();
            rows[0].episode_id = wamdata_manifests::EpisodeId::from_stored(id);
            let bytes = write_plan(&rows, "plan.parquet").unwrap();
            std::fs::write(&f, &bytes).unwrap();
            // a plan rewritten with its manifest (not a mixed directory, which `shard` refuses
            // before this check): re-record its size and digest
            let m = work.join("plan/wamdata.json");
            let mut manifest = wamdata_manifests::artifact::ArtifactManifest::from_json_bytes(
                &std::fs::read(&m).unwrap(),
                "wamdata.json",
            )
            .unwrap();
            for o in &mut manifest.outputs {
                if o.path == "plan.parquet" {
                    *o = wamdata_manifests::artifact::OutputFile::of("plan.parquet", &bytes)
                        .table(wamdata_manifests::plan::PLAN_TABLE, rows.len() as u64);
                }
            }
            std::fs::write(&m, manifest.to_json_bytes()).unwrap();
        }
        let args: Vec<String> = strs(c, "command")
            .iter()
            .map(|a| {
                a.replace("{work}", work.to_str().unwrap())
                    .replace("{context}", ctx_root.to_str().unwrap())
            })
            .collect();
        let mut full = vec!["--quiet".to_string()];
        full.extend(args.iter().cloned());
        let full: Vec<&str> = full.iter().map(String::as_str).collect();
        let out = wamdata(&full);
        let err = String::from_utf8_lossy(&out.stderr);
        let want = c.get("exit").and_then(toml::Value::as_integer).unwrap() as i32;
        assert_eq!(
            out.status.code(),
            Some(want),
            "case {case}: wamdata {args:?} should exit {want}:\n{err}"
        );
        for m in strs(c, "message") {
            assert!(
                err.contains(&m),
                "case {case}: stderr should contain {m:?}:\n{err}"
            );
        }
    }
}
