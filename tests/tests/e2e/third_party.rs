//! The repository is self-contained: the real third-party fixtures live in it, byte for byte as
//! their `SOURCES.md` lists them, and no file of the project reads or cites a folder beside the
//! checkout (a lone `git clone` must pass its tests).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use wamdata_tests::workspace_root;

/// Folders that hold build outputs, environments or run outputs, not the project's files.
const NOT_THE_PROJECT: &[&str] = &[
    "target",
    ".git",
    ".venv",
    "wamdata-demo",
    "__pycache__",
    "node_modules",
];

fn walk(dir: &Path, skip: &[&str], out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if p.is_dir() {
            if !skip.contains(&name) {
                walk(&p, skip, out);
            }
        } else if p.is_file() {
            out.push(p);
        }
    }
}

/// The files of the checkout: `git ls-files` where this is a git work tree (so a stray untracked
/// output does not count), else every file outside the build and environment folders.
fn project_files(root: &Path) -> Vec<PathBuf> {
    let listed = std::process::Command::new("git")
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .current_dir(root)
        .output();
    if let Ok(out) = listed
        && out.status.success()
        && !out.stdout.is_empty()
    {
        return out
            .stdout
            .split(|&b| b == 0)
            .filter(|p| !p.is_empty())
            .map(|p| root.join(String::from_utf8_lossy(p).as_ref()))
            .filter(|p| p.is_file())
            .collect();
    }
    let mut files = Vec::new();
    walk(root, NOT_THE_PROJECT, &mut files);
    files
}

#[test]
fn no_file_of_the_project_refers_to_a_folder_beside_the_repository() {
    let root = workspace_root();
    // Spelled in two pieces so that this file does not match itself.
    let needles: Vec<Vec<u8>> = [concat!("..", "/shared"), concat!("..", "\\shared")]
        .iter()
        .map(|s| s.as_bytes().to_vec())
        .collect();
    let files = project_files(&root);
    assert!(
        files.len() > 100,
        "only {} files found under {}",
        files.len(),
        root.display()
    );
    let mut hits = Vec::new();
    for f in &files {
        let bytes = std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        for (line_idx, line) in bytes.split(|&b| b == b'\n').enumerate() {
            if needles
                .iter()
                .any(|n| line.windows(n.len()).any(|w| w == n.as_slice()))
            {
                hits.push(format!(
                    "{}:{}: {}",
                    f.strip_prefix(&root).unwrap_or(f).display(),
                    line_idx + 1,
                    String::from_utf8_lossy(line).trim()
                ));
            }
        }
    }
    assert!(
        hits.is_empty(),
        "these lines refer to a folder beside the repository, which a clone does not have; copy \
         what they need into the repository (tests/fixtures/third_party for real fixtures):\n{}",
        hits.join("\n")
    );
}

/// `path -> (bytes, sha256)` from the inventory table of `SOURCES.md`.
fn inventory(sources_md: &str) -> BTreeMap<String, (u64, String)> {
    let start = sources_md
        .find("## Inventory")
        .expect("SOURCES.md has an `## Inventory` section");
    let mut rows = BTreeMap::new();
    for line in sources_md[start..].lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // | `path` | bytes | `sha256` |
        if cells.len() != 5 || !cells[1].starts_with('`') {
            continue;
        }
        let path = cells[1].trim_matches('`').to_string();
        let size: u64 = cells[2]
            .parse()
            .unwrap_or_else(|_| panic!("SOURCES.md: size of {path} is not a number"));
        let digest = cells[3].trim_matches('`').to_string();
        assert!(
            rows.insert(path.clone(), (size, digest)).is_none(),
            "SOURCES.md lists {path} twice"
        );
    }
    rows
}

#[test]
fn every_fixture_is_listed_with_its_size_and_digest() {
    let dir = workspace_root().join("tests/fixtures/third_party");
    let md = std::fs::read_to_string(dir.join("SOURCES.md"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("SOURCES.md").display()));
    let listed = inventory(&md);
    assert!(
        listed.len() >= 20,
        "the inventory has {} rows",
        listed.len()
    );
    let mut files = Vec::new();
    walk(&dir, &[], &mut files);
    let mut on_disk = BTreeMap::new();
    for f in files {
        let rel = f
            .strip_prefix(&dir)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if rel == "SOURCES.md" {
            continue;
        }
        let bytes = std::fs::read(&f).unwrap();
        let digest: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        on_disk.insert(rel, (bytes.len() as u64, digest));
    }
    let unlisted: Vec<_> = on_disk
        .keys()
        .filter(|k| !listed.contains_key(*k))
        .collect();
    let missing: Vec<_> = listed
        .keys()
        .filter(|k| !on_disk.contains_key(*k))
        .collect();
    assert!(
        unlisted.is_empty() && missing.is_empty(),
        "SOURCES.md and tests/fixtures/third_party disagree: on disk but not listed {unlisted:?}; \
         listed but missing {missing:?}"
    );
    for (path, (size, digest)) in &listed {
        assert_eq!(
            &on_disk[path],
            &(*size, digest.clone()),
            "{path}: the file is not the bytes SOURCES.md records (size, SHA-256); third-party \
             fixtures are copied byte for byte and never edited"
        );
    }
    // Every licence the page cites is here.
    for line in md.lines() {
        for part in line.split('`').skip(1).step_by(2) {
            if part.starts_with("LICENSES/") && part.len() > "LICENSES/".len() {
                assert!(
                    dir.join(part).is_file(),
                    "SOURCES.md cites {part}, not present"
                );
            }
        }
    }
}
