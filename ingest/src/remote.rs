//! Remote roots: a source whose `root` is a URL (`s3://`, `gs://`, `az://`, `https://`,
//! `file://`) is staged into a local cache directory before it is built, and the source then
//! reads the staged copy (the readers open local files: HDF5 and FFmpeg take paths).
//!
//! Design — whole-root staging: every object under the root URL is listed through
//! [`wamdata_manifests::store::Location`] (object_store; the cloud schemes need the `remote`
//! feature of `wamdata-manifests`, a build without it fails with a message saying so) and copied
//! to `<cache>/<key>/root/<relative name>`, `key` being the first 16 hex digits of the BLAKE3 of
//! the URL. Only the objects a reader never opens are left out (AgiBot's `parameters/` tree and
//! its per-episode `depth/` and `tactile/` folders). Lazy staging — a LeRobot dataset's `meta/`
//! first, then each episode's parquet and videos as the episode is read — would fetch less for a
//! partial run, but it needs every reader to ask for its files through a fetcher instead of
//! opening paths; whole-root staging keeps the readers as they are and is what a full ingest
//! reads anyway. A rerun is cheap: an object whose staged copy exists with the listed size (and
//! the same ETag where the store reports one — `Location` does not expose ETags yet, so today the
//! check is the size) is reused, not fetched again.
//!
//! Safety: objects are written under a temporary name in `<cache>/<key>/tmp/` and renamed into
//! place when complete, so a staged file under its final name is always whole; the staged tree
//! is made to mirror the listing exactly (files the listing no longer holds are removed), so a
//! reader walking it sees what the store holds now. Object names that would climb out of the
//! staged root (`..`, empty segments, backslashes) fail the staging. `<cache>/<key>/stage.json`
//! records the URL and each object's size (`wamdata-stage/1`, sorted keys).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_manifests::store::{Location, StoreError, StoreErrorKind, url_scheme};

/// The format tag of `stage.json`.
pub(crate) const STAGE_FORMAT: &str = "wamdata-stage/1";
/// The most objects one root may list.
pub(crate) const MAX_OBJECTS: usize = 10_000_000;
/// Bytes read per range request while copying an object.
const CHUNK: u64 = 16 << 20;

/// Whether a `root` as written in `sources.toml` is a URL to stage (plain paths are read in
/// place).
pub(crate) fn is_remote_root(root: &str) -> bool {
    url_scheme(root).is_some()
}

/// The default cache directory: `$XDG_CACHE_HOME/wamdata/stage`, else `$HOME/.cache/wamdata/stage`.
pub(crate) fn default_cache_dir() -> Option<PathBuf> {
    let nonempty = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    nonempty("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| nonempty("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|c| c.join("wamdata").join("stage"))
}

/// A failed staging: the source cannot be ingested.
#[derive(Debug)]
pub struct StageError {
    /// The source.
    pub source_name: String,
    /// The root URL.
    pub url: String,
    /// What went wrong.
    pub kind: StageErrorKind,
}

impl std::fmt::Display for StageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "source '{}': root '{}': {}",
            self.source_name, self.url, self.kind
        )
    }
}

impl std::error::Error for StageError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        std::error::Error::source(&self.kind)
    }
}

/// What went wrong staging a root (and what to do).
#[derive(Debug, thiserror::Error)]
pub enum StageErrorKind {
    /// The root URL is not valid, or its scheme needs a backend this build lacks.
    #[error("{}", store_message(.0))]
    Url(Box<StoreError>),
    /// The store cannot list the objects under the root.
    #[error("cannot list the objects under the root: {}", store_message(.0))]
    List(Box<StoreError>),
    /// More objects than [`MAX_OBJECTS`].
    #[error("{0} objects is beyond the bound {MAX_OBJECTS}")]
    TooMany(usize),
    /// Nothing under the root.
    #[error("no objects under the root URL; fix 'root' in sources.toml")]
    Empty,
    /// An object name that would climb out of the staged root.
    #[error(
        "object '{0}' has a name that cannot be staged under the root (empty, '.' or '..' \
         segments, backslashes)"
    )]
    UnsafeName(String),
    /// A cache directory cannot be created.
    #[error("cannot create the cache {}", .dir.display())]
    Cache {
        /// The directory.
        dir: PathBuf,
        /// The I/O failure.
        #[source]
        source: std::io::Error,
    },
    /// An object disappeared between listing and staging.
    #[error("object '{0}' vanished while staging")]
    Vanished(String),
    /// The store failed on an object.
    #[error("cannot stage '{object}': {}", store_message(.store))]
    Fetch {
        /// The object (relative to the root).
        object: String,
        /// The store failure.
        store: Box<StoreError>,
    },
    /// The store returned fewer bytes than asked for.
    #[error("cannot stage '{object}': the store returned {got} bytes for the range {start}..{end}")]
    ShortRead {
        /// The object.
        object: String,
        /// Bytes returned.
        got: usize,
        /// Range start.
        start: u64,
        /// Range end.
        end: u64,
    },
    /// Writing the staged copy of an object failed.
    #[error("cannot stage '{object}'")]
    Write {
        /// The object.
        object: String,
        /// The I/O failure.
        #[source]
        source: std::io::Error,
    },
    /// Removing what the listing no longer holds failed.
    #[error("cannot tidy the staged copy {}: {}", .root.display(), .path.display())]
    Tidy {
        /// The staged root.
        root: PathBuf,
        /// The file or directory at fault.
        path: PathBuf,
        /// The I/O failure.
        #[source]
        source: std::io::Error,
    },
    /// `stage.json` cannot be encoded.
    #[error("cannot encode stage.json")]
    Encode(#[source] serde_json::Error),
    /// `stage.json` cannot be written.
    #[error("cannot write {0}")]
    Index(Box<StoreError>),
}

/// What staging one root did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageReport {
    /// The source.
    pub source: String,
    /// The root URL as written.
    pub url: String,
    /// The local copy the source reads.
    pub local_root: PathBuf,
    /// Objects staged (fetched + reused).
    pub objects: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Objects fetched by this run.
    pub fetched_objects: u64,
    /// Bytes fetched by this run.
    pub fetched_bytes: u64,
    /// Objects whose staged copy was reused.
    pub reused_objects: u64,
    /// BLAKE3 of the listing (`<name>\t<size>\n` per object, sorted): what was staged.
    pub listing_blake3: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StageIndex {
    format: String,
    url: String,
    objects: BTreeMap<String, StagedObject>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StagedObject {
    size: u64,
    #[serde(default)]
    e_tag: Option<String>,
}

/// Whether a reader of `kind` never opens the object `rel` (see the module docs).
fn skipped(kind: &str, rel: &str) -> bool {
    match kind {
        "agibot" => {
            rel.starts_with("parameters/")
                || (rel.starts_with("observations/")
                    && rel.split('/').any(|c| c == "depth" || c == "tactile"))
        }
        _ => false,
    }
}

fn safe_rel(rel: &str) -> bool {
    !rel.is_empty()
        && !rel.contains('\\')
        && !rel.starts_with('/')
        && rel
            .split('/')
            .all(|c| !c.is_empty() && c != "." && c != "..")
}

fn store_message(e: &StoreError) -> String {
    match &e.kind {
        StoreErrorKind::RemoteDisabled(scheme) => format!(
            "'{scheme}://' roots need the cloud object-store backends, which this build does not \
             have: rebuild with `cargo build --release -p wamdata-cli --features remote`, \
             or copy the data to a local directory and give its path as the root"
        ),
        _ => e.to_string(),
    }
}

/// Stages the objects under `url` for a source of `kind` named `source` into `cache` (see the
/// module docs) and returns where the copy is. `progress` counts objects.
pub(crate) fn stage_root(
    source: &str,
    kind: &str,
    url: &str,
    cache: &Path,
    progress: &dyn Progress,
) -> Result<StageReport, StageError> {
    let fail = |kind: StageErrorKind| StageError {
        source_name: source.to_string(),
        url: url.to_string(),
        kind,
    };
    let root = Location::parse(url).map_err(|e| fail(StageErrorKind::Url(Box::new(e))))?;
    let listed = root
        .list()
        .map_err(|e| fail(StageErrorKind::List(Box::new(e))))?;
    if listed.len() > MAX_OBJECTS {
        return Err(fail(StageErrorKind::TooMany(listed.len())));
    }
    let names: Vec<String> = listed.into_iter().filter(|r| !skipped(kind, r)).collect();
    if names.is_empty() {
        return Err(fail(StageErrorKind::Empty));
    }
    if let Some(bad) = names.iter().find(|r| !safe_rel(r)) {
        return Err(fail(StageErrorKind::UnsafeName(bad.clone())));
    }
    let url_digest = wamdata_manifests::artifact::digest(url.as_bytes());
    let base = cache.join(&url_digest[..16]);
    let local_root = base.join("root");
    let tmp = base.join("tmp");
    for d in [&local_root, &tmp] {
        std::fs::create_dir_all(d).map_err(|source| {
            fail(StageErrorKind::Cache {
                dir: d.to_path_buf(),
                source,
            })
        })?;
    }
    let index_path = base.join("stage.json");
    let previous: BTreeMap<String, StagedObject> = std::fs::read(&index_path)
        .ok()
        .and_then(|b| serde_json::from_slice::<StageIndex>(&b).ok())
        .filter(|i| i.format == STAGE_FORMAT && i.url == url)
        .map(|i| i.objects)
        .unwrap_or_default();

    progress.start(Phase::new("stage", "objects", names.len() as u64));
    let fetched_objects = AtomicU64::new(0);
    let fetched_bytes = AtomicU64::new(0);
    let counter = AtomicU64::new(0);
    let staged: Vec<Result<(String, StagedObject), StageError>> = names
        .par_iter()
        .map(|rel| {
            let fetch = |store| {
                fail(StageErrorKind::Fetch {
                    object: rel.clone(),
                    store: Box::new(store),
                })
            };
            let obj = root.join(rel).map_err(fetch)?;
            let size = obj
                .size()
                .map_err(fetch)?
                .ok_or_else(|| fail(StageErrorKind::Vanished(rel.clone())))?;
            let entry = StagedObject { size, e_tag: None };
            let dst = rel
                .split('/')
                .fold(local_root.clone(), |acc, part| acc.join(part));
            let reusable = previous.get(rel) == Some(&entry)
                && std::fs::metadata(&dst).is_ok_and(|m| m.is_file() && m.len() == size);
            if !reusable {
                let n = counter.fetch_add(1, Ordering::Relaxed);
                let part = tmp.join(format!("{}-{n}.part", std::process::id()));
                copy_object(&obj, rel, size, &part, &dst).map_err(|kind| {
                    let _ = std::fs::remove_file(&part);
                    fail(kind)
                })?;
                fetched_objects.fetch_add(1, Ordering::Relaxed);
                fetched_bytes.fetch_add(size, Ordering::Relaxed);
            }
            progress.advance(1);
            Ok((rel.clone(), entry))
        })
        .collect();
    progress.finish();
    let mut objects = BTreeMap::new();
    for s in staged {
        let (rel, o) = s?;
        objects.insert(rel, o);
    }
    remove_unlisted(&local_root, &local_root, &objects).map_err(|(path, source)| {
        fail(StageErrorKind::Tidy {
            root: local_root.clone(),
            path,
            source,
        })
    })?;
    let index = StageIndex {
        format: STAGE_FORMAT.into(),
        url: url.to_string(),
        objects,
    };
    let mut bytes =
        serde_json::to_vec_pretty(&index).map_err(|e| fail(StageErrorKind::Encode(e)))?;
    bytes.push(b'\n');
    wamdata_manifests::store::write_local_file(&index_path, &bytes, false)
        .map_err(|e| fail(StageErrorKind::Index(Box::new(e))))?;
    let listing: String = index
        .objects
        .iter()
        .map(|(k, o)| format!("{k}\t{}\n", o.size))
        .collect();
    let fetched = fetched_objects.load(Ordering::Relaxed);
    Ok(StageReport {
        source: source.to_string(),
        url: url.to_string(),
        local_root,
        objects: index.objects.len() as u64,
        bytes: index.objects.values().map(|o| o.size).sum(),
        fetched_objects: fetched,
        fetched_bytes: fetched_bytes.load(Ordering::Relaxed),
        reused_objects: index.objects.len() as u64 - fetched,
        listing_blake3: wamdata_manifests::artifact::digest(listing.as_bytes()),
    })
}

/// Copies `size` bytes of `obj` (the object `rel`) in range requests to `part`, then renames it
/// to `dst`.
fn copy_object(
    obj: &Location,
    rel: &str,
    size: u64,
    part: &Path,
    dst: &Path,
) -> Result<(), StageErrorKind> {
    let write = |source| StageErrorKind::Write {
        object: rel.to_string(),
        source,
    };
    let mut f = std::fs::File::create(part).map_err(write)?;
    let mut at = 0u64;
    while at < size {
        let end = (at + CHUNK).min(size);
        let b = obj
            .read_range(at..end)
            .map_err(|store| StageErrorKind::Fetch {
                object: rel.to_string(),
                store: Box::new(store),
            })?;
        if b.len() as u64 != end - at {
            return Err(StageErrorKind::ShortRead {
                object: rel.to_string(),
                got: b.len(),
                start: at,
                end,
            });
        }
        f.write_all(&b).map_err(write)?;
        at = end;
    }
    f.sync_all().map_err(write)?;
    drop(f);
    if let Some(parent) = dst.parent() {
        std::fs::create_dir_all(parent).map_err(write)?;
    }
    std::fs::rename(part, dst).map_err(write)
}

/// Removes the files under `dir` that are not in `keep` (names relative to `root`), and the
/// directories that end up empty. An error names the path at fault.
fn remove_unlisted(
    root: &Path,
    dir: &Path,
    keep: &BTreeMap<String, StagedObject>,
) -> Result<(), (PathBuf, std::io::Error)> {
    let at = |p: &Path| {
        let p = p.to_path_buf();
        move |e| (p, e)
    };
    let rd = std::fs::read_dir(dir).map_err(at(dir))?;
    for e in rd {
        let e = e.map_err(at(dir))?;
        let p = e.path();
        let ft = e.file_type().map_err(at(&p))?;
        if ft.is_dir() {
            remove_unlisted(root, &p, keep)?;
            if std::fs::read_dir(&p).is_ok_and(|mut d| d.next().is_none()) {
                std::fs::remove_dir(&p).map_err(at(&p))?;
            }
            continue;
        }
        let rel = p
            .strip_prefix(root)
            .map(|r| {
                r.components()
                    .map(|c| c.as_os_str().to_string_lossy())
                    .collect::<Vec<_>>()
                    .join("/")
            })
            .unwrap_or_default();
        if !keep.contains_key(&rel) {
            std::fs::remove_file(&p).map_err(at(&p))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::progress::NoProgress;

    fn url_of(p: &Path) -> String {
        format!("file://{}", p.display())
    }

    #[test]
    fn a_file_url_is_staged_then_reused_and_mirrors_the_listing() {
        let src = tempfile::tempdir().unwrap();
        let cache = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(src.path().join("a/b")).unwrap();
        std::fs::write(src.path().join("a/b/x.bin"), vec![7u8; 1000]).unwrap();
        std::fs::write(src.path().join("top.json"), b"{}").unwrap();
        let url = url_of(src.path());
        let r = stage_root("s", "lerobot", &url, cache.path(), &NoProgress).unwrap();
        assert_eq!((r.objects, r.fetched_objects, r.bytes), (2, 2, 1002));
        assert_eq!(
            std::fs::read(r.local_root.join("a/b/x.bin")).unwrap(),
            vec![7u8; 1000]
        );
        let again = stage_root("s", "lerobot", &url, cache.path(), &NoProgress).unwrap();
        assert_eq!((again.fetched_objects, again.reused_objects), (0, 2));
        assert_eq!(again.listing_blake3, r.listing_blake3);
        // a changed size is fetched again; a removed object leaves the staged copy too
        std::fs::write(src.path().join("top.json"), b"{\"a\":1}").unwrap();
        std::fs::remove_file(src.path().join("a/b/x.bin")).unwrap();
        let third = stage_root("s", "lerobot", &url, cache.path(), &NoProgress).unwrap();
        assert_eq!((third.objects, third.fetched_objects), (1, 1));
        assert!(!third.local_root.join("a").exists());
        assert_eq!(
            std::fs::read(third.local_root.join("top.json")).unwrap(),
            b"{\"a\":1}"
        );
        assert_ne!(third.listing_blake3, r.listing_blake3);
    }

    #[test]
    fn agibot_depth_and_parameters_are_not_staged() {
        assert!(skipped("agibot", "parameters/327/1/camera/head.json"));
        assert!(skipped(
            "agibot",
            "observations/327/1/depth/head_depth_000001.png"
        ));
        assert!(!skipped(
            "agibot",
            "observations/327/1/videos/head_color.mp4"
        ));
        assert!(!skipped("lerobot", "parameters/x"));
    }

    #[test]
    fn an_empty_or_missing_root_and_a_cloud_url_without_the_feature_are_clear_errors() {
        let cache = tempfile::tempdir().unwrap();
        let empty = tempfile::tempdir().unwrap();
        let e = stage_root(
            "s",
            "egodex",
            &url_of(empty.path()),
            cache.path(),
            &NoProgress,
        )
        .unwrap_err();
        assert!(e.to_string().contains("no objects"), "{e}");
        let disabled = matches!(
            Location::parse("s3://bucket/data").map_err(|e| e.kind),
            Err(StoreErrorKind::RemoteDisabled(_))
        );
        if disabled {
            let e = stage_root("s", "egodex", "s3://bucket/data", cache.path(), &NoProgress)
                .unwrap_err();
            let m = e.to_string();
            assert!(
                m.contains("source 's'") && m.contains("s3://") && m.contains("--features"),
                "{m}"
            );
        }
    }

    #[test]
    fn unsafe_names_are_refused() {
        for bad in ["", "a//b", "../x", "a/./b", "a\\b", "/abs"] {
            assert!(!safe_rel(bad), "{bad}");
        }
        assert!(safe_rel("a/b.c"));
    }
}
