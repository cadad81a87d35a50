//! Snapshots of `wamdata stats`' text for the four artifact kinds of a tiny demo
//! (`tests/fixtures/tiny`: the plan, the shard set's index, the curated and episode manifests'
//! tables, copied from `wamdata demo --scale tiny`), the fixture's path redacted. A changed
//! rendering fails here; `cargo insta review` shows the difference.

use std::path::PathBuf;

use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::progress::NoProgress;
use wamdata_report::stats::{self, GroupBy, Options, SignalsPolicy};

fn fixture(kind: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tiny")
        .join(kind)
}

/// The text report of the fixture `kind` grouped `by`, its path replaced by `[fixture]`.
fn check(kind: &str, by: GroupBy) -> String {
    let dir = fixture(kind);
    let options = Options {
        by,
        signals: SignalsPolicy::Never,
        geometry: ClipGeometry::default(),
    };
    let report = stats::collect(&dir.to_string_lossy(), &options, &NoProgress).unwrap();
    stats::render(&report).replace(&*dir.to_string_lossy(), "[fixture]")
}

#[test]
fn plan_by_source() {
    insta::assert_snapshot!(check("plan", GroupBy::Source));
}

#[test]
fn shard_set_by_source() {
    insta::assert_snapshot!(check("shards", GroupBy::Source));
}

#[test]
fn curated_by_sub_dataset() {
    insta::assert_snapshot!(check("curated", GroupBy::SubDataset));
}

#[test]
fn episodes_by_embodiment() {
    insta::assert_snapshot!(check("episodes", GroupBy::Embodiment));
}
