//! The per-source license table, a documented input of the card (docs/card.md): a built-in
//! table for the recipe's five sources and the sample's joint-space SO-101 source, replaced
//! entry by entry by `--licenses FILE`:
//!
//! ```toml
//! [sources.droid]
//! license = "cc-by-4.0"        # a Hugging Face license id, or "other"
//! name = "DROID"
//! url = "https://droid-dataset.github.io"
//! note = "data CC BY 4.0; code MIT"
//! ```
//!
//! Where a source's license was not checked against its release, the built-in entry says
//! `other` with "see source" and the source's URL rather than guessing.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// The license of one source.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LicenseEntry {
    /// Hugging Face license id (`cc-by-4.0`, `cc-by-nc-sa-4.0`, ...) or `other`.
    pub(super) license: String,
    /// The source's public name.
    pub(super) name: String,
    /// Where its terms are stated.
    #[serde(default)]
    pub(super) url: String,
    /// Anything the id does not say (code license, "see source").
    #[serde(default)]
    pub(super) note: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LicenseFile {
    #[serde(default)]
    sources: BTreeMap<String, LicenseEntry>,
}

fn entry(license: &str, name: &str, url: &str, note: &str) -> LicenseEntry {
    LicenseEntry {
        license: license.into(),
        name: name.into(),
        url: url.into(),
        note: note.into(),
    }
}

/// The built-in table: the recipe's five sources and the sample's SO-101 arm.
pub(super) fn defaults() -> BTreeMap<String, LicenseEntry> {
    BTreeMap::from([
        (
            "agibot".to_string(),
            entry(
                "cc-by-nc-sa-4.0",
                "AgiBot World (AgiBotWorld-Beta)",
                "https://huggingface.co/datasets/agibot-world/AgiBotWorld-Beta",
                "",
            ),
        ),
        (
            "droid".to_string(),
            entry(
                "cc-by-4.0",
                "DROID",
                "https://droid-dataset.github.io",
                "data CC BY 4.0; the code is MIT",
            ),
        ),
        (
            "egocentric".to_string(),
            entry(
                "other",
                "EgoDex (Apple)",
                "https://github.com/apple/ml-egodex",
                "Apple's terms for EgoDex: see source",
            ),
        ),
        (
            "interndata".to_string(),
            entry(
                "other",
                "InternData-A1",
                "https://huggingface.co/datasets/InternRobotics/InternData-A1",
                "see source (the dataset page states the terms)",
            ),
        ),
        (
            "robocoin".to_string(),
            entry(
                "other",
                "RoboCOIN",
                "https://huggingface.co/RoboCOIN",
                "see source (each RoboCOIN dataset page states its terms)",
            ),
        ),
        (
            "so101".to_string(),
            entry(
                "other",
                "SO-101 LeRobot datasets",
                "https://github.com/TheRobotStudio/SO-ARM100",
                "see source (each SO-101 dataset states its terms); the arm's URDF is Apache-2.0",
            ),
        ),
    ])
}

/// The table in force: the built-in one with `path`'s entries replacing (or adding) sources.
pub(super) fn load(path: Option<&Path>) -> anyhow::Result<BTreeMap<String, LicenseEntry>> {
    let mut table = defaults();
    if let Some(path) = path {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the licenses file {}", path.display()))?;
        let file: LicenseFile =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        for (source, e) in file.sources {
            if e.license.trim().is_empty() {
                anyhow::bail!(
                    "{}: sources.{source}.license is empty; give a license id or \"other\"",
                    path.display()
                );
            }
            table.insert(source, e);
        }
    }
    Ok(table)
}

/// The entry of `source`, or an `other` entry that says it was not declared.
pub(super) fn of(table: &BTreeMap<String, LicenseEntry>, source: &str) -> (LicenseEntry, bool) {
    match table.get(source) {
        Some(e) => (e.clone(), true),
        None => (
            entry(
                "other",
                source,
                "",
                "not declared: give it with --licenses (docs/card.md)",
            ),
            false,
        ),
    }
}

/// A URL for a license id (Croissant's `license`): Creative Commons ids map to their deeds,
/// anything else to the source's own URL.
pub(super) fn url(e: &LicenseEntry) -> String {
    let cc = |path: &str| format!("https://creativecommons.org/licenses/{path}/4.0/");
    match e.license.as_str() {
        "cc-by-4.0" => cc("by"),
        "cc-by-sa-4.0" => cc("by-sa"),
        "cc-by-nc-4.0" => cc("by-nc"),
        "cc-by-nc-sa-4.0" => cc("by-nc-sa"),
        "cc-by-nc-nd-4.0" => cc("by-nc-nd"),
        "cc-by-nd-4.0" => cc("by-nd"),
        "mit" => "https://opensource.org/license/mit".into(),
        "apache-2.0" => "https://www.apache.org/licenses/LICENSE-2.0".into(),
        _ => e.url.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_replaces_entries_and_refuses_unknown_keys() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("licenses.toml");
        std::fs::write(
            &p,
            "[sources.robocoin]\nlicense = \"apache-2.0\"\nname = \"RoboCOIN\"\n",
        )
        .unwrap();
        let t = load(Some(&p)).unwrap();
        assert_eq!(t["robocoin"].license, "apache-2.0");
        assert_eq!(t["agibot"].license, "cc-by-nc-sa-4.0");
        let (e, declared) = of(&t, "mystery");
        assert!(!declared && e.license == "other");
        std::fs::write(&p, "[sources.x]\nlicence = \"mit\"\nname = \"x\"\n").unwrap();
        let err = load(Some(&p)).unwrap_err().to_string();
        assert!(
            err.contains("licenses.toml") && err.contains("licence"),
            "{err}"
        );
        assert_eq!(
            url(&t["agibot"]),
            "https://creativecommons.org/licenses/by-nc-sa/4.0/"
        );
    }
}
