//! Path safety: every path read from a dataset's own metadata (info.json templates, task JSON,
//! metadata.yaml, HDF5 attributes) is resolved under that dataset's root. One that escapes —
//! absolute, `..` above the root, or through a symlink that points outside — is an error for that
//! episode ([`crate::Reason::PathEscape`]), never a read.
//!
//! Lexical rules apply to every root (local or URL); the symlink rule applies to local roots, by
//! canonicalising the deepest existing ancestor of the joined path.

use std::path::{Component, Path, PathBuf};

/// A path from metadata that escapes its dataset root.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("path '{path}' from the dataset's metadata escapes its root '{root}': {kind}")]
pub struct PathEscape {
    /// The dataset root.
    pub root: String,
    /// The offending relative path, as found in the metadata.
    pub path: String,
    /// How it escapes.
    pub kind: PathEscapeKind,
}

/// How a path escapes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PathEscapeKind {
    /// The path is absolute, or a URL.
    #[error("it is absolute")]
    Absolute,
    /// `..` climbs above the root.
    #[error("'..' climbs above the root")]
    ParentDir,
    /// A symlink on the way resolves outside the root.
    #[error("a symlink resolves to '{0}', outside the root")]
    Symlink(String),
    /// Empty, or a NUL byte.
    #[error("it is empty or contains a NUL byte")]
    Malformed,
}

/// The root of one dataset, under which its metadata's paths are resolved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DatasetRoot {
    /// A local directory (canonicalised when it exists).
    Local(PathBuf),
    /// A URL prefix (`s3://bucket/robocoin/`), lexical checks only.
    Url(String),
}

impl DatasetRoot {
    /// A root from a path or URL string.
    pub fn new(root: &str) -> DatasetRoot {
        match crate::store::url_scheme(root) {
            Some(s) if s != "file" => DatasetRoot::Url(root.trim_end_matches('/').to_string()),
            _ => {
                let p = PathBuf::from(root.strip_prefix("file://").unwrap_or(root));
                DatasetRoot::Local(std::fs::canonicalize(&p).unwrap_or(p))
            }
        }
    }

    fn display(&self) -> String {
        match self {
            DatasetRoot::Local(p) => p.display().to_string(),
            DatasetRoot::Url(u) => u.clone(),
        }
    }

    /// Resolves `rel` (from the dataset's metadata) under the root; returns the path (local) or
    /// URL string.
    pub fn resolve(&self, rel: &str) -> Result<String, PathEscape> {
        let err = |kind| PathEscape {
            root: self.display(),
            path: rel.to_string(),
            kind,
        };
        if rel.is_empty() || rel.contains('\0') {
            return Err(err(PathEscapeKind::Malformed));
        }
        if rel.starts_with('/') || rel.starts_with('\\') || crate::store::url_scheme(rel).is_some()
        {
            return Err(err(PathEscapeKind::Absolute));
        }
        let mut parts: Vec<&str> = Vec::new();
        for c in Path::new(rel).components() {
            match c {
                Component::Normal(s) => parts.push(s.to_str().unwrap_or_default()),
                Component::CurDir => {}
                Component::ParentDir => {
                    if parts.pop().is_none() {
                        return Err(err(PathEscapeKind::ParentDir));
                    }
                }
                Component::RootDir | Component::Prefix(_) => {
                    return Err(err(PathEscapeKind::Absolute));
                }
            }
        }
        if parts.is_empty() {
            return Err(err(PathEscapeKind::Malformed));
        }
        match self {
            DatasetRoot::Url(u) => Ok(format!("{u}/{}", parts.join("/"))),
            DatasetRoot::Local(root) => {
                let joined = parts.iter().fold(root.clone(), |p, s| p.join(s));
                // Canonicalise the deepest existing ancestor: symlinks anywhere on the way count.
                let mut probe = joined.as_path();
                loop {
                    if let Ok(real) = std::fs::canonicalize(probe) {
                        if !real.starts_with(root) {
                            return Err(err(PathEscapeKind::Symlink(real.display().to_string())));
                        }
                        break;
                    }
                    match probe.parent() {
                        Some(p) if p.starts_with(root) => probe = p,
                        _ => break,
                    }
                }
                Ok(joined.display().to_string())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(root: &DatasetRoot, rel: &str, expect: Result<&str, PathEscapeKind>) {
        let got = root.resolve(rel);
        match expect {
            Ok(suffix) => {
                let p = got.unwrap_or_else(|e| panic!("{rel}: {e}"));
                assert!(p.ends_with(suffix), "{rel} → {p}");
            }
            Err(kind) => assert_eq!(got.map_err(|e| e.kind), Err(kind), "{rel}"),
        }
    }

    #[test]
    fn lexical_rules() {
        let dir = tempfile::tempdir().unwrap();
        let root = DatasetRoot::new(dir.path().to_str().unwrap());
        check(
            &root,
            "data/chunk-000/episode_000000.parquet",
            Ok("data/chunk-000/episode_000000.parquet"),
        );
        check(&root, "./videos/a.mp4", Ok("videos/a.mp4"));
        check(&root, "a/../b.mp4", Ok("b.mp4"));
        check(&root, "../outside.mp4", Err(PathEscapeKind::ParentDir));
        check(&root, "a/../../outside.mp4", Err(PathEscapeKind::ParentDir));
        check(&root, "/etc/passwd", Err(PathEscapeKind::Absolute));
        check(&root, "s3://other/x", Err(PathEscapeKind::Absolute));
        check(&root, "", Err(PathEscapeKind::Malformed));
        check(&root, ".", Err(PathEscapeKind::Malformed));
        check(&root, "a\0b", Err(PathEscapeKind::Malformed));
        let url = DatasetRoot::new("s3://bucket/robocoin/");
        check(
            &url,
            "meta/info.json",
            Ok("s3://bucket/robocoin/meta/info.json"),
        );
        check(&url, "../x", Err(PathEscapeKind::ParentDir));
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_out_of_the_root_are_refused() {
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret.mp4"), b"x").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("videos")).unwrap();
        std::os::unix::fs::symlink(
            outside.path().join("secret.mp4"),
            dir.path().join("videos/a.mp4"),
        )
        .unwrap();
        std::os::unix::fs::symlink(outside.path(), dir.path().join("linkdir")).unwrap();
        std::fs::write(dir.path().join("videos/ok.mp4"), b"x").unwrap();
        std::os::unix::fs::symlink(
            dir.path().join("videos/ok.mp4"),
            dir.path().join("inside.mp4"),
        )
        .unwrap();
        let root = DatasetRoot::new(dir.path().to_str().unwrap());
        assert!(matches!(
            root.resolve("videos/a.mp4").unwrap_err().kind,
            PathEscapeKind::Symlink(_)
        ));
        // A missing file below a symlinked directory is caught through its ancestor.
        assert!(matches!(
            root.resolve("linkdir/missing.mp4").unwrap_err().kind,
            PathEscapeKind::Symlink(_)
        ));
        // A symlink that stays inside is fine; so is a file that does not exist yet.
        assert!(root.resolve("inside.mp4").is_ok());
        assert!(root.resolve("videos/not_yet.mp4").is_ok());
    }
}
