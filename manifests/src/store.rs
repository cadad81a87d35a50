//! I/O through `object_store`: plain paths, `file://` URLs and (with the `remote` feature) cloud
//! URLs (`s3://`, `gs://`, `az://`, `https://`) share one code path. Local is the tested default.
//!
//! The API is synchronous (stages are rayon-parallel, not async); a small shared tokio runtime
//! drives the object store underneath. Writes are atomic: the local backend stages the bytes
//! under a temporary name and renames it into place, object stores publish an object only when
//! its upload completes, so a partial file is never visible under its final name.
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

    /// Writes the object atomically (temporary name, then rename; parents are created).
    pub fn write(&self, bytes: impl Into<Bytes>) -> Result<(), StoreError> {
        let payload = PutPayload::from(bytes.into());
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
