//! I/O through `object_store`: plain paths, `file://` URLs and (with the `remote` feature) cloud
//! URLs (`s3://`, `gs://`, `az://`, `https://`) share one code path. Local is the tested default.
//!
//! The API is synchronous (stages are rayon-parallel, not async); a small shared tokio runtime
//! drives the object store underneath. Writes are atomic: a local write stages the bytes under
//! a temporary name and renames it into place, object stores publish an object only when its
//! upload completes, so a partial file is never visible under its final name.
//!
//! # Local staging files
//!
//! A local write of `dir/name` stages its bytes in `dir/name#<n>` (the smallest free `n ≥ 1`,
//! created exclusively), the name `object_store`'s own local backend uses and that
//! [`Location::list`] hides. The writer holds an exclusive advisory lock (`flock`) on its staging
//! file until the rename, so a staging file nobody holds a lock on was left by a writer that
//! died (SIGKILL, power loss, `object_store`'s own staging file): the next write of the same
//! name removes such files before and after its own, and a failed write (disk full, `EFBIG`)
//! removes its own. A killed run that is rerun therefore leaves no staging file behind for the
//! names it writes again. Concurrent writers of one name never remove each other's files.
//! The bytes are not `fsync`ed (as in `object_store`): atomicity holds against killed
//! processes; durability across a power loss is not promised for these files.
//!
//! Credentials for remote stores come from the environment (`AWS_*`, `GOOGLE_*`, `AZURE_*`), as
//! `object_store`'s builders read them.

use std::path::{Path as FsPath, PathBuf};
use std::sync::{Arc, OnceLock};

use bytes::Bytes;
use futures::TryStreamExt;
use object_store::local::LocalFileSystem;
use object_store::path::Path as ObjPath;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload};

/// An I/O failure, naming the location.
#[derive(Debug, thiserror::Error)]
#[error("{uri}: {kind}")]
pub struct StoreError {
    /// The path or URL.
    pub uri: String,
    /// What went wrong.
    pub kind: StoreErrorKind,
}

/// What went wrong with a location.
#[derive(Debug, thiserror::Error)]
pub enum StoreErrorKind {
    /// The location does not exist.
    #[error("not found")]
    NotFound,
    /// The string is not a usable path or URL.
    #[error("invalid location: {0}")]
    Invalid(String),
    /// A remote scheme without the `remote` feature compiled in.
    #[error("'{0}://' needs the remote object-store backends: rebuild with `--features remote`")]
    RemoteDisabled(String),
    /// Any other backend error.
    #[error("{0}")]
    Backend(#[source] object_store::Error),
    /// A local file-system operation failed (disk full, file too large, permissions, …).
    #[error("{what}: {source}")]
    Io {
        /// What was being done (`writing`, `renaming the staging file into place`, …).
        what: &'static str,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
}

fn runtime() -> &'static tokio::runtime::Runtime {
    static RT: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RT.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("wamdata-io")
            .enable_all()
            .build()
            .unwrap_or_else(|e| panic!("cannot start the I/O runtime: {e}"))
    })
}

/// The scheme of a URL-looking string (`s3` for `s3://b/k`), `None` for plain paths.
pub fn url_scheme(s: &str) -> Option<&str> {
    let (scheme, rest) = s.split_once("://")?;
    let ok = !scheme.is_empty()
        && scheme.starts_with(|c: char| c.is_ascii_alphabetic())
        && scheme
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '+' || c == '-' || c == '.');
    (ok && !rest.is_empty()).then_some(scheme)
}

/// A file or directory location: local path or object-store URL.
#[derive(Clone)]
pub struct Location {
    store: Arc<dyn ObjectStore>,
    path: ObjPath,
    uri: String,
    local: Option<PathBuf>,
}

impl std::fmt::Debug for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.uri)
    }
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.uri)
    }
}

fn local_store() -> Arc<dyn ObjectStore> {
    static STORE: OnceLock<Arc<dyn ObjectStore>> = OnceLock::new();
    STORE
        .get_or_init(|| Arc::new(LocalFileSystem::new()))
        .clone()
}

impl Location {
    /// Parses a plain path (relative to the current directory or absolute), a `file://` URL, or
    /// a remote URL.
    pub fn parse(s: &str) -> Result<Location, StoreError> {
        let err = |kind| StoreError {
            uri: s.to_string(),
            kind,
        };
        match url_scheme(s) {
            None => Self::local(FsPath::new(s)).map_err(err),
            Some("file") => {
                let url =
                    url::Url::parse(s).map_err(|e| err(StoreErrorKind::Invalid(e.to_string())))?;
                let p = url
                    .to_file_path()
                    .map_err(|()| err(StoreErrorKind::Invalid("not a local file URL".into())))?;
                Self::local(&p).map_err(err)
            }
            Some(scheme) => Self::remote(s, scheme).map_err(err),
        }
    }

    fn local(p: &FsPath) -> Result<Location, StoreErrorKind> {
        let abs = if p.is_absolute() {
            p.to_path_buf()
        } else {
            std::env::current_dir()
                .map_err(|e| StoreErrorKind::Invalid(e.to_string()))?
                .join(p)
        };
        let abs = normalize(&abs);
        let path = ObjPath::from_absolute_path(&abs)
            .map_err(|e| StoreErrorKind::Invalid(e.to_string()))?;
        Ok(Location {
            store: local_store(),
            path,
            uri: abs.display().to_string(),
            local: Some(abs),
        })
    }

    #[cfg(feature = "remote")]
    fn remote(s: &str, _scheme: &str) -> Result<Location, StoreErrorKind> {
        let url = url::Url::parse(s).map_err(|e| StoreErrorKind::Invalid(e.to_string()))?;
        let (store, path) = object_store::parse_url_opts(&url, std::env::vars())
            .map_err(StoreErrorKind::Backend)?;
        Ok(Location {
            store: Arc::from(store),
            path,
            uri: s.trim_end_matches('/').to_string(),
            local: None,
        })
    }

    #[cfg(not(feature = "remote"))]
    fn remote(_s: &str, scheme: &str) -> Result<Location, StoreErrorKind> {
        Err(StoreErrorKind::RemoteDisabled(scheme.to_string()))
    }

    /// The location as given (absolute path for local ones).
    pub fn uri(&self) -> &str {
        &self.uri
    }

    /// The local filesystem path, for local locations.
    pub fn as_local(&self) -> Option<&FsPath> {
        self.local.as_deref()
    }

    /// A location below this one (`rel` uses `/`; it must not climb with `..`).
    pub fn join(&self, rel: &str) -> Result<Location, StoreError> {
        let err = |kind| StoreError {
            uri: format!("{}/{rel}", self.uri),
            kind,
        };
        if rel.split('/').any(|c| c == "..") || rel.starts_with('/') {
            return Err(err(StoreErrorKind::Invalid(
                "a relative path without '..' is required".into(),
            )));
        }
        let mut path = self.path.clone();
        for part in rel.split('/').filter(|p| !p.is_empty() && *p != ".") {
            path = path.clone().join(part);
        }
        let local = self.local.as_ref().map(|l| {
            rel.split('/')
                .filter(|p| !p.is_empty() && *p != ".")
                .fold(l.clone(), |acc, p| acc.join(p))
        });
        let uri = match &local {
            Some(l) => l.display().to_string(),
            None => format!(
                "{}/{}",
                self.uri.trim_end_matches('/'),
                rel.trim_start_matches("./")
            ),
        };
        Ok(Location {
            store: self.store.clone(),
            path,
            uri,
            local,
        })
    }

    fn error(&self, e: object_store::Error) -> StoreError {
        let kind = match e {
            object_store::Error::NotFound { .. } => StoreErrorKind::NotFound,
            other => StoreErrorKind::Backend(other),
        };
        StoreError {
            uri: self.uri.clone(),
            kind,
        }
    }

    /// Reads the whole object.
    pub fn read(&self) -> Result<Bytes, StoreError> {
        runtime().block_on(async {
            let r = self
                .store
                .get(&self.path)
                .await
                .map_err(|e| self.error(e))?;
            r.bytes().await.map_err(|e| self.error(e))
        })
    }

    /// Reads `range` bytes of the object.
    pub fn read_range(&self, range: std::ops::Range<u64>) -> Result<Bytes, StoreError> {
        runtime().block_on(async {
            self.store
                .get_range(&self.path, range)
                .await
                .map_err(|e| self.error(e))
        })
    }

    /// The object's size in bytes, or `None` if it does not exist.
    pub fn size(&self) -> Result<Option<u64>, StoreError> {
        runtime().block_on(async {
            match self.store.head(&self.path).await {
                Ok(meta) => Ok(Some(meta.size)),
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(self.error(e)),
            }
        })
    }

    /// Whether the object exists.
    pub fn exists(&self) -> Result<bool, StoreError> {
        Ok(self.size()?.is_some())
    }

    /// Writes the object atomically (temporary name, then rename; parents are created). A local
    /// write stages the bytes in a locked `name#<n>` and removes staging files of dead writers of
    /// the same name (module docs); on failure nothing is left under either name, and an object
    /// that existed before keeps its old bytes.
    pub fn write(&self, bytes: impl Into<Bytes>) -> Result<(), StoreError> {
        let bytes = bytes.into();
        if let Some(dest) = &self.local {
            return write_local(dest, &bytes, false).map_err(|(what, source)| StoreError {
                uri: self.uri.clone(),
                kind: StoreErrorKind::Io { what, source },
            });
        }
        let payload = PutPayload::from(bytes);
        runtime().block_on(async {
            self.store
                .put(&self.path, payload)
                .await
                .map(|_| ())
                .map_err(|e| self.error(e))
        })
    }

    /// The objects below this location (recursively), as paths relative to it, sorted.
    pub fn list(&self) -> Result<Vec<String>, StoreError> {
        let prefix = self.path.clone();
        let mut out: Vec<String> = runtime().block_on(async {
            self.store
                .list(Some(&prefix))
                .map_ok(|m| m.location.to_string())
                .try_collect::<Vec<_>>()
                .await
                .map_err(|e| self.error(e))
        })?;
        let base = prefix.to_string();
        for p in &mut out {
            *p = p
                .strip_prefix(&base)
                .unwrap_or(p)
                .trim_start_matches('/')
                .to_string();
        }
        out.sort();
        Ok(out)
    }
}

/// The staging name `dest#n` of a local write.
pub fn staging_path(dest: &FsPath, n: u32) -> PathBuf {
    let mut s = dest.as_os_str().to_owned();
    s.push(format!("#{n}"));
    PathBuf::from(s)
}

/// Whether `name` (a file name) is a staging name: `…#<digits>`.
pub fn is_staging_name(name: &str) -> bool {
    name.rsplit_once('#')
        .is_some_and(|(_, n)| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// The most staging names a write tries (a bound, not a limit met in practice: a name has one
/// staging file per concurrent writer).
const MAX_STAGING: u32 = 4096;

type IoFail = (&'static str, std::io::Error);

/// Whether the open file `f` is the file `path` names now.
fn is_same_file(f: &std::fs::File, path: &FsPath) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (f.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (f, path);
        true
    }
}

/// Removes the staging file `path` if no live writer holds its lock (module docs); whether it
/// is gone. For sweeping a directory of staging files a killed run left behind.
pub fn remove_stale_staging(path: &FsPath) -> bool {
    let Ok(f) = std::fs::File::open(path) else {
        return !path.exists();
    };
    match f.try_lock() {
        Ok(()) => is_same_file(&f, path) && std::fs::remove_file(path).is_ok(),
        Err(_) => false,
    }
}

/// Creates and locks a fresh staging file for `dest`, removing stale ones on the way.
fn create_staging(dest: &FsPath) -> Result<(std::fs::File, PathBuf, u32), IoFail> {
    let mut n = 1;
    let mut made_parent = false;
    while n <= MAX_STAGING {
        let path = staging_path(dest, n);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(f) => match f.try_lock() {
                // A sweeper may have removed the file between the create and the lock.
                Ok(()) if is_same_file(&f, &path) => return Ok((f, path, n)),
                Ok(()) => n += 1,
                // A sweeper holds it and is removing it.
                Err(std::fs::TryLockError::WouldBlock) => n += 1,
                // No advisory locks on this file system: stage without one.
                Err(std::fs::TryLockError::Error(_)) => return Ok((f, path, n)),
            },
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                if !remove_stale_staging(&path) {
                    n += 1;
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && !made_parent => {
                let parent = dest.parent().unwrap_or(FsPath::new("."));
                std::fs::create_dir_all(parent).map_err(|e| ("creating the directory", e))?;
                made_parent = true;
            }
            Err(e) => return Err(("creating the staging file", e)),
        }
    }
    Err((
        "creating the staging file",
        std::io::Error::other(format!(
            "{MAX_STAGING} staging files of this name exist and are in use"
        )),
    ))
}

/// Writes a local file atomically, as [`Location::write`] does (a locked `name#<n>` staging file,
/// then rename; parents created; on failure nothing is left under either name and an earlier
/// file keeps its bytes); with `sync`, the bytes are on disk before the rename (a checkpoint
/// that must survive a power cut). The one atomic writer of byte files for every crate.
pub fn write_local_file(dest: &FsPath, bytes: &[u8], sync: bool) -> Result<(), StoreError> {
    write_local(dest, bytes, sync).map_err(|(what, source)| StoreError {
        uri: dest.display().to_string(),
        kind: StoreErrorKind::Io { what, source },
    })
}

/// The local write of [`Location::write`] and [`write_local_file`].
fn write_local(dest: &FsPath, bytes: &[u8], sync: bool) -> Result<(), IoFail> {
    use std::io::Write;
    let (mut f, staging, n) = create_staging(dest)?;
    let r = f
        .write_all(bytes)
        .map_err(|e| ("writing", e))
        .and_then(|()| {
            if sync {
                f.sync_all().map_err(|e| ("syncing", e))
            } else {
                Ok(())
            }
        })
        .and_then(|()| {
            std::fs::rename(&staging, dest).map_err(|e| ("renaming the staging file into place", e))
        });
    if r.is_err() {
        let _ = std::fs::remove_file(&staging);
    }
    drop(f);
    // Stale staging files above ours (several writers killed at once).
    let mut k = n + 1;
    while k <= MAX_STAGING {
        let p = staging_path(dest, k);
        if !p.exists() {
            break;
        }
        remove_stale_staging(&p);
        k += 1;
    }
    r
}

/// Lexical normalisation of an absolute path (`a/./b/../c` → `a/c`), no filesystem access.
fn normalize(p: &FsPath) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_round_trip_list_and_range() {
        let dir = tempfile::tempdir().unwrap();
        let root = Location::parse(dir.path().to_str().unwrap()).unwrap();
        let f = root.join("a/b/c.bin").unwrap();
        assert!(!f.exists().unwrap());
        f.write(Bytes::from_static(b"hello world")).unwrap();
        assert_eq!(f.read().unwrap(), Bytes::from_static(b"hello world"));
        assert_eq!(f.read_range(6..11).unwrap(), Bytes::from_static(b"world"));
        assert_eq!(f.size().unwrap(), Some(11));
        root.join("a/z.txt")
            .unwrap()
            .write(Bytes::from_static(b"z"))
            .unwrap();
        assert_eq!(root.list().unwrap(), vec!["a/b/c.bin", "a/z.txt"]);
        // No staging file left behind after an atomic write.
        let names: Vec<_> = std::fs::read_dir(dir.path().join("a/b"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, vec!["c.bin"]);
        // file:// URLs reach the same files.
        let url = format!("file://{}", dir.path().join("a/b/c.bin").display());
        assert_eq!(Location::parse(&url).unwrap().read().unwrap().len(), 11);
    }

    #[test]
    fn stale_staging_files_are_removed_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("t.json");
        let loc = Location::parse(dest.to_str().unwrap()).unwrap();
        // What killed writers leave: #1 and #3 unlocked (dead), #2 held by a live writer.
        std::fs::write(staging_path(&dest, 1), b"partial").unwrap();
        let live = std::fs::File::create(staging_path(&dest, 2)).unwrap();
        live.lock().unwrap();
        std::fs::write(staging_path(&dest, 3), b"partial").unwrap();
        loc.write(Bytes::from_static(b"{}")).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"{}");
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, vec!["t.json", "t.json#2"], "the live one is kept");
        assert_eq!(
            Location::parse(dir.path().to_str().unwrap())
                .unwrap()
                .list()
                .unwrap(),
            vec!["t.json"],
            "list hides staging names"
        );
        drop(live);
        loc.write(Bytes::from_static(b"[]")).unwrap();
        assert!(!staging_path(&dest, 2).exists(), "now stale, removed");
        assert!(is_staging_name("a.parquet#12"));
        assert!(!is_staging_name("a.parquet#"));
        assert!(!is_staging_name("a#b"));
    }

    #[test]
    fn a_failed_write_names_the_file_and_keeps_the_old_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("sub");
        std::fs::create_dir_all(dest.join("x")).unwrap();
        // A directory stands where the file should go: the rename fails.
        let loc = Location::parse(dest.join("x").to_str().unwrap()).unwrap();
        let e = loc.write(Bytes::from_static(b"abc")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("sub/x") && msg.contains("renaming"), "{msg}");
        assert!(
            !staging_path(&dest.join("x"), 1).exists(),
            "no staging file left"
        );
        assert!(dest.join("x").is_dir());
    }

    #[test]
    fn errors_name_the_location() {
        let dir = tempfile::tempdir().unwrap();
        let missing = Location::parse(dir.path().join("nope.parquet").to_str().unwrap()).unwrap();
        let e = missing.read().unwrap_err();
        assert!(matches!(e.kind, StoreErrorKind::NotFound));
        assert!(e.to_string().contains("nope.parquet"), "{e}");
        assert!(
            Location::parse(dir.path().to_str().unwrap())
                .unwrap()
                .join("../x")
                .is_err()
        );
        #[cfg(not(feature = "remote"))]
        {
            let e = Location::parse("s3://bucket/key").unwrap_err();
            assert!(e.to_string().contains("--features remote"), "{e}");
        }
    }

    #[test]
    fn schemes() {
        assert_eq!(url_scheme("s3://b/k"), Some("s3"));
        assert_eq!(url_scheme("file:///tmp/x"), Some("file"));
        assert_eq!(url_scheme("/tmp/x"), None);
        assert_eq!(url_scheme("relative/dir"), None);
        assert_eq!(url_scheme("c:/x"), None);
    }
}
