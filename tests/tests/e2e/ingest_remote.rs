//! `wamdata ingest` with remote roots: a `file://` root goes through the same object-store
//! staging as `s3://` (listing, range reads, the local cache), ingests exactly as the same data
//! read in place, records the URL in `wamdata.json`, and a rerun reuses the staged copy; a cloud
//! URL in a build without the `remote` feature fails with a message saying how to get it.

use std::path::{Path, PathBuf};

use bytes::Bytes;
use wamdata_manifests::episode::{EpisodeRecord, read_episodes};
use wamdata_tests::{tiny_sample, tree_digest, wamdata, wamdata_ok};

/// A sources.toml at `dir` holding the sample's `source` entries, each root replaced by `root(name)`.
fn config_with_roots(
    sample: &Path,
    dir: &Path,
    names: &[&str],
    root: impl Fn(&str) -> String,
) -> PathBuf {
    let text = std::fs::read_to_string(sample.join("sources.toml")).unwrap();
    let t: toml::Table = text.parse().unwrap();
    let sources: Vec<toml::Value> = t["source"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| names.contains(&s["name"].as_str().unwrap()))
        .map(|s| {
            let mut s = s.clone();
            let name = s["name"].as_str().unwrap().to_string();
            s.as_table_mut()
                .unwrap()
                .insert("root".into(), toml::Value::String(root(&name)));
            s
        })
        .collect();
    assert_eq!(sources.len(), names.len());
    let mut table = toml::Table::new();
    table.insert("source".into(), toml::Value::Array(sources));
    let config = dir.join("sources.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    config
}

fn episodes(out: &Path) -> Vec<EpisodeRecord> {
    read_episodes(
        Bytes::from(std::fs::read(out.join("episodes.parquet")).unwrap()),
        "episodes.parquet",
    )
    .unwrap()
}

/// The sample's root directory of source `name`, as its sources.toml has it.
fn sample_root(sample: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(sample.join("sources.toml")).unwrap();
    let t: toml::Table = text.parse().unwrap();
    let root = t["source"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"].as_str() == Some(name))
        .unwrap()["root"]
        .as_str()
        .unwrap()
        .to_string();
    let p = PathBuf::from(&root);
    if p.is_absolute() { p } else { sample.join(p) }
}

#[test]
fn a_file_url_root_is_staged_ingested_like_the_local_root_and_reused_on_a_rerun() {
    let sample = tiny_sample(0);
    let tmp = tempfile::tempdir().unwrap();
    let names = ["agibot", "robocoin"];
    let local = config_with_roots(&sample, &sample_dir(&tmp, "local"), &names, |n| {
        sample_root(&sample, n).display().to_string()
    });
    let remote = config_with_roots(&sample, &sample_dir(&tmp, "remote"), &names, |n| {
        format!("file://{}", sample_root(&sample, n).display())
    });
    let cache = tmp.path().join("cache");
    let run = |config: &Path, out: &Path| -> serde_json::Value {
        let json = wamdata_ok(&[
            "--quiet",
            "--json",
            "ingest",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--cache",
            cache.to_str().unwrap(),
        ]);
        serde_json::from_str(&json).unwrap()
    };
    let base = tmp.path().join("out_local");
    let plain = run(&local, &base);
    assert!(
        plain.get("staged_roots").is_none(),
        "local roots are read in place"
    );
    let first_out = tmp.path().join("out_remote1");
    let first = run(&remote, &first_out);
    let staged = first["staged_roots"].as_array().unwrap();
    assert_eq!(staged.len(), 2);
    for s in staged {
        assert!(s["objects"].as_u64().unwrap() > 0);
        assert_eq!(
            s["fetched_objects"], s["objects"],
            "a cold cache fetches all"
        );
        assert!(Path::new(s["local_root"].as_str().unwrap()).starts_with(&cache));
    }
    // the same episodes, rejects and frames as the data read in place
    for k in [
        "episodes",
        "rejects",
        "frames",
        "rejects_by_reason",
        "sub_datasets",
    ] {
        assert_eq!(first[k], plain[k], "{k}");
    }
    let a = episodes(&base);
    let b = episodes(&first_out);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.episode_id, y.episode_id);
        assert_eq!(x.num_target_frames, y.num_target_frames);
        assert_eq!(x.language, y.language);
        // the staged copy is what later stages open
        assert!(
            y.cameras
                .iter()
                .all(|c| Path::new(&c.uri).starts_with(&cache))
        );
    }
    // the signal tables are the same bytes
    let sig = |out: &Path| -> Vec<(String, String)> { tree_digest(&out.join("signals")) };
    assert_eq!(sig(&base), sig(&first_out));
    // provenance: the config as written (the URL) and the staged root as an input
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(first_out.join("wamdata.json")).unwrap()).unwrap();
    let url = format!("file://{}", sample_root(&sample, "agibot").display());
    assert!(
        m["config"]["source"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["root"] == url.as_str()),
        "{}",
        m["config"]
    );
    assert!(
        m["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["uri"] == url.as_str() && i["bytes"].as_u64().unwrap() > 0),
        "{}",
        m["inputs"]
    );

    // a rerun reuses every staged object and writes the same bytes
    let second_out = tmp.path().join("out_remote2");
    let second = run(&remote, &second_out);
    for (s1, s2) in staged
        .iter()
        .zip(second["staged_roots"].as_array().unwrap())
    {
        assert_eq!(s2["fetched_objects"], 0);
        assert_eq!(s2["reused_objects"], s1["objects"]);
        assert_eq!(s2["listing_blake3"], s1["listing_blake3"]);
    }
    assert_eq!(tree_digest(&first_out), tree_digest(&second_out));
}

fn sample_dir(tmp: &tempfile::TempDir, name: &str) -> PathBuf {
    let d = tmp.path().join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_cloud_root_without_the_remote_feature_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("sources.toml");
    std::fs::write(
        &config,
        "[[source]]\nname = \"ego\"\nkind = \"egodex\"\ntype = \"human\"\nroot = \"s3://some-bucket/egodex\"\ntarget_fps = 30\nframe = \"f\"\nsub_dataset = \"task\"\ncameras = { head = \"video\" }\n",
    )
    .unwrap();
    let out = wamdata(&[
        "ingest",
        "--config",
        config.to_str().unwrap(),
        "--out",
        tmp.path().join("out").to_str().unwrap(),
        "--cache",
        tmp.path().join("cache").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    if err.contains("--features") {
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains("source 'ego'") && err.contains("s3://some-bucket/egodex"),
            "{err}"
        );
        assert!(!tmp.path().join("out").exists());
    } else {
        // a build with the remote backends: the listing fails for want of credentials
        assert!(!out.status.success(), "{err}");
    }
}
