//! Writing and opening artifact directories: the one place every stage's output directory is
//! made, checked and committed, local or on an object store.
//!
//! [`ArtifactWriter::create`] checks what `--out` holds, then the stage writes its files
//! through the writer ([`put`](ArtifactWriter::put), [`put_table`](ArtifactWriter::put_table);
//! [`record`](ArtifactWriter::record) for files a stage's own writer put under
//! [`dir`](ArtifactWriter::dir)), and [`finish`](ArtifactWriter::finish) writes `wamdata.json`
//! last, with the outputs in the order they were recorded, and commits.
//!
//! Two ways of committing ([`Staging`]):
//! - [`Staging::Swap`] (local directories): the files are written into a hidden sibling
//!   `.<name>.<command>-<pid>` and `finish` renames it into place, the earlier directory moved
//!   aside first and removed after; a failed or killed run leaves the earlier output whole (a
//!   writer dropped before `finish` removes its sibling). `--out` must be empty, absent or an
//!   artifact of the same kind.
//! - [`Staging::InPlace`]: every file is written atomically where it belongs (temporary name,
//!   then rename: [`Location::write`]) and `wamdata.json` last, so a directory is a complete
//!   artifact exactly when its `wamdata.json` is there and its digests match. This is the only
//!   way on an object store (where `Swap` falls back to it), and what a resumable stage uses
//!   (curate's `_job/`, the shard writer's staged shards): their leftovers are accepted, so only
//!   a `wamdata.json` naming another kind, or one that cannot be read, is refused.
//!
//! A refusal can be overridden with `force`. [`Artifact::open`] reads a directory's
//! `wamdata.json`, checks its kind and finds the artifact its inputs came from
//! ([`Artifact::input_holding`]).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use bytes::Bytes;

use crate::artifact::{
    ARTIFACT_FILE, ArtifactError, ArtifactKind, ArtifactManifest, InputDigest, OutputFile,
};
use crate::store::{Location, StoreError};
use crate::table::TableSpec;

/// How an [`ArtifactWriter`] commits (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Staging {
    /// Build a local directory beside `--out` and rename it into place at the end.
    Swap,
    /// Write every file in place, `wamdata.json` last.
    InPlace,
}

/// What an artifact directory could not be created, written, committed or opened for.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactIoError {
    /// `--out` holds an artifact of another kind.
    #[error(
        "--out {out} holds another artifact ({file}: kind {}, this command writes {}); pass \
         --force to replace it, or choose another directory", kind_name(*.found), kind_name(*.want)
    )]
    Foreign {
        /// The output as given.
        out: String,
        /// Its `wamdata.json`.
        file: String,
        /// The kind it holds.
        found: ArtifactKind,
        /// The kind the command writes.
        want: ArtifactKind,
    },
    /// `--out` is not empty and holds no artifact (for [`Staging::Swap`], which replaces it
    /// whole).
    #[error(
        "--out {out} is not empty and is not an earlier `wamdata {command}` output (no {} \
         wamdata.json in it); pass --force to replace it, or choose another directory", kind_name(*.want)
    )]
    NotEmpty {
        /// The output as given.
        out: String,
        /// The producing command.
        command: String,
        /// The kind it writes.
        want: ArtifactKind,
    },
    /// `--out` exists and is not a directory.
    #[error("--out {out} exists and is not a directory")]
    NotADirectory {
        /// The output as given.
        out: String,
    },
    /// A `wamdata.json` that cannot be read as an artifact manifest.
    #[error(
        "--out {out}: {source}; pass --force to replace what is there, or choose another directory"
    )]
    UnreadableOutput {
        /// The output as given.
        out: String,
        /// Why.
        #[source]
        source: ArtifactError,
    },
    /// An input directory's `wamdata.json` that cannot be read.
    #[error(transparent)]
    Manifest(#[from] ArtifactError),
    /// An input directory holds another kind of artifact.
    #[error("{file}: kind {}, expected {}", kind_name(*.found), kind_name(*.want))]
    WrongKind {
        /// Its `wamdata.json`.
        file: String,
        /// The kind found.
        found: ArtifactKind,
        /// The kind wanted.
        want: ArtifactKind,
    },
    /// No input of an artifact holds the file looked for.
    #[error("{file}: no input holds {want} (inputs: {inputs})")]
    NoInput {
        /// The artifact's `wamdata.json`.
        file: String,
        /// The file looked for.
        want: String,
        /// The inputs it records, comma-separated.
        inputs: String,
    },
    /// A file an artifact's `wamdata.json` records with other bytes than it has now.
    #[error(
        "{file}: {bytes} bytes, BLAKE3 {blake3}; {manifest} records {recorded_bytes} bytes, BLAKE3 \
         {recorded_blake3} (the directory mixes files of two runs, or the file was changed after \
         it was written); rerun the stage that wrote it"
    )]
    Mismatch {
        /// The file.
        file: String,
        /// Its size now.
        bytes: u64,
        /// Its BLAKE3 now.
        blake3: String,
        /// The artifact's `wamdata.json`.
        manifest: String,
        /// The size recorded.
        recorded_bytes: u64,
        /// The BLAKE3 recorded.
        recorded_blake3: String,
    },
    /// A read or write of the store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A local file-system operation of the swap failed.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The path.
        path: String,
        /// What was being done.
        what: &'static str,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// A writer's list of outputs was poisoned by a panicking thread.
    #[error("{out}: a thread writing the artifact panicked")]
    Poisoned {
        /// The output.
        out: String,
    },
}

/// The JSON spelling of a kind (`"episodes"`), as messages quote it.
fn kind_name(k: ArtifactKind) -> String {
    serde_json::to_value(k)
        .map(|v| v.to_string())
        .unwrap_or_default()
}

fn io(path: &Path, what: &'static str) -> impl FnOnce(std::io::Error) -> ArtifactIoError {
    let path = path.display().to_string();
    move |source| ArtifactIoError::Io { path, what, source }
}

/// The local sibling directory of a [`Staging::Swap`] writer.
#[derive(Debug)]
struct Swap {
    /// The final directory.
    dir: PathBuf,
    /// Where the files are written.
    work_dir: PathBuf,
    /// Where the earlier directory is moved while the new one is renamed into place.
    aside: PathBuf,
    /// Whether `finish` renamed it into place.
    committed: bool,
}

/// An artifact directory being written (module docs).
#[derive(Debug)]
pub struct ArtifactWriter {
    out: Location,
    work: Location,
    swap: Option<Swap>,
    manifest: ArtifactManifest,
    outputs: Mutex<Vec<OutputFile>>,
}

/// What `--out` holds now.
enum Found {
    /// Nothing, or an empty directory.
    Empty,
    /// An artifact manifest of this kind.
    Same,
    /// Files but no `wamdata.json`.
    Unclaimed,
}

impl ArtifactWriter {
    /// Starts writing the artifact `manifest` describes (kind, producer, config and inputs;
    /// outputs and counts are filled in by the writer) into `out`, after checking what `out`
    /// holds (module docs; `force` skips the check).
    pub fn create(
        out: &Location,
        manifest: ArtifactManifest,
        staging: Staging,
        force: bool,
    ) -> Result<ArtifactWriter, ArtifactIoError> {
        let staging = if out.as_local().is_some() {
            staging
        } else {
            Staging::InPlace
        };
        let found = inspect(out, manifest.kind, force)?;
        if !force && staging == Staging::Swap && matches!(found, Found::Unclaimed) {
            return Err(ArtifactIoError::NotEmpty {
                out: out.uri().to_string(),
                command: manifest.producer.command.clone(),
                want: manifest.kind,
            });
        }
        let (work, swap) = match (staging, out.as_local()) {
            (Staging::Swap, Some(dir)) => {
                let (work_dir, aside) = swap_siblings(dir, &manifest.producer.command)?;
                let work = Location::parse(&work_dir.display().to_string())?;
                let swap = Swap {
                    dir: dir.to_path_buf(),
                    work_dir,
                    aside,
                    committed: false,
                };
                (work, Some(swap))
            }
            _ => (out.clone(), None),
        };
        Ok(ArtifactWriter {
            out: out.clone(),
            work,
            swap,
            manifest,
            outputs: Mutex::new(Vec::new()),
        })
    }

    /// Adds an input known only after [`create`](Self::create) (a remote root staged once the
    /// output was accepted).
    pub fn add_input(&mut self, input: InputDigest) {
        self.manifest.inputs.push(input);
    }

    /// Where the files go: the sibling of a swap, else `out` itself.
    pub fn dir(&self) -> &Location {
        &self.work
    }

    /// [`dir`](Self::dir) as a local path, when it is one.
    pub fn local_dir(&self) -> Option<&Path> {
        self.work.as_local()
    }

    /// The final location.
    pub fn out(&self) -> &Location {
        &self.out
    }

    /// Writes `bytes` to `rel` under [`dir`](Self::dir) and records it.
    pub fn put(&self, rel: &str, bytes: impl Into<Bytes>) -> Result<(), ArtifactIoError> {
        let bytes = bytes.into();
        let file = OutputFile::of(rel, &bytes);
        self.work.join(rel)?.write(bytes)?;
        self.record(file)
    }

    /// Writes the table file `bytes` (`rows` rows of `spec`) to `rel` and records it.
    pub fn put_table(
        &self,
        rel: &str,
        bytes: impl Into<Bytes>,
        spec: TableSpec,
        rows: u64,
    ) -> Result<(), ArtifactIoError> {
        let bytes = bytes.into();
        let file = OutputFile::of(rel, &bytes).table(spec, rows);
        self.work.join(rel)?.write(bytes)?;
        self.record(file)
    }

    /// Records a file written under [`dir`](Self::dir) by other means (in the order calls
    /// arrive; see [`sort_outputs`](Self::sort_outputs) for files written in parallel).
    pub fn record(&self, file: OutputFile) -> Result<(), ArtifactIoError> {
        self.outputs
            .lock()
            .map_err(|_| ArtifactIoError::Poisoned {
                out: self.out.uri().to_string(),
            })?
            .push(file);
        Ok(())
    }

    /// Puts the recorded outputs in path order (a stage that writes files from many threads
    /// calls it before [`finish`](Self::finish)).
    pub fn sort_outputs(&self) -> Result<(), ArtifactIoError> {
        self.outputs
            .lock()
            .map_err(|_| ArtifactIoError::Poisoned {
                out: self.out.uri().to_string(),
            })?
            .sort_by(|a, b| a.path.cmp(&b.path));
        Ok(())
    }

    /// Writes `wamdata.json` (the recorded outputs and `counts`) last and commits the
    /// directory; returns the manifest written.
    pub fn finish<'a>(
        mut self,
        counts: impl IntoIterator<Item = (&'a str, u64)>,
    ) -> Result<ArtifactManifest, ArtifactIoError> {
        let mut manifest = self.manifest.clone();
        manifest.outputs =
            std::mem::take(
                &mut *self.outputs.lock().map_err(|_| ArtifactIoError::Poisoned {
                    out: self.out.uri().to_string(),
                })?,
            );
        for (k, v) in counts {
            manifest.counts.insert(k.to_string(), v);
        }
        self.work
            .join(ARTIFACT_FILE)?
            .write(manifest.to_json_bytes())?;
        if let Some(swap) = &mut self.swap {
            commit_swap(swap)?;
        }
        Ok(manifest)
    }
}

impl Drop for ArtifactWriter {
    fn drop(&mut self) {
        if let Some(Swap {
            work_dir,
            committed: false,
            ..
        }) = &self.swap
        {
            // a failed run leaves nothing behind (the earlier output is untouched)
            let _ = std::fs::remove_dir_all(work_dir);
        }
    }
}

/// The check [`ArtifactWriter::create`] makes with [`Staging::InPlace`], on its own: for a stage
/// that refuses a foreign `--out` before its work and creates the writer only at the end (a
/// resumable job whose tasks run as separate processes).
pub fn check_output(
    out: &Location,
    kind: ArtifactKind,
    force: bool,
) -> Result<(), ArtifactIoError> {
    inspect(out, kind, force).map(|_| ())
}

/// What `out` holds, refusing another kind or an unreadable `wamdata.json` (unless `force`:
/// then only a file that is not a directory is refused).
fn inspect(out: &Location, want: ArtifactKind, force: bool) -> Result<Found, ArtifactIoError> {
    if let Some(dir) = out.as_local() {
        match std::fs::metadata(dir) {
            Ok(m) if !m.is_dir() => {
                return Err(ArtifactIoError::NotADirectory {
                    out: out.uri().to_string(),
                });
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Found::Empty),
            Err(e) => return Err(io(dir, "reading --out")(e)),
        }
    }
    if force {
        return Ok(Found::Same);
    }
    let m_loc = out.join(ARTIFACT_FILE)?;
    if !m_loc.exists()? {
        let empty = match out.as_local() {
            Some(dir) => std::fs::read_dir(dir)
                .map_err(io(dir, "listing --out"))?
                .next()
                .is_none(),
            None => out.list().unwrap_or_default().is_empty(),
        };
        return Ok(if empty {
            Found::Empty
        } else {
            Found::Unclaimed
        });
    }
    let bytes = m_loc.read()?;
    match ArtifactManifest::from_json_bytes(&bytes, m_loc.uri()) {
        Ok(m) if m.kind == want => Ok(Found::Same),
        Ok(m) => Err(ArtifactIoError::Foreign {
            out: out.uri().to_string(),
            file: m_loc.uri().to_string(),
            found: m.kind,
            want,
        }),
        Err(source) => Err(ArtifactIoError::UnreadableOutput {
            out: out.uri().to_string(),
            source,
        }),
    }
}

/// Creates the empty sibling `.<name>.<command>-<pid>` of `dir` (a stale one a killed run with
/// this process id left is removed first); returns it and the name the earlier directory is
/// moved to while the new one is renamed into place, `.<name>.replaced-<pid>`.
fn swap_siblings(dir: &Path, command: &str) -> Result<(PathBuf, PathBuf), ArtifactIoError> {
    let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) else {
        return Err(ArtifactIoError::Io {
            path: dir.display().to_string(),
            what: "finding the parent directory to build --out in",
            source: std::io::Error::other("the path has no parent directory"),
        });
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    std::fs::create_dir_all(parent).map_err(io(parent, "creating the directory"))?;
    let (name, pid) = (name.to_string_lossy(), std::process::id());
    let work_dir = parent.join(format!(".{name}.{command}-{pid}"));
    let aside = parent.join(format!(".{name}.replaced-{pid}"));
    if work_dir.exists() {
        std::fs::remove_dir_all(&work_dir).map_err(io(&work_dir, "removing a stale build"))?;
    }
    std::fs::create_dir(&work_dir).map_err(io(&work_dir, "creating the build directory"))?;
    Ok((work_dir, aside))
}

/// Renames the built sibling into place, the earlier directory moved aside first and removed
/// after (restored when the rename fails).
fn commit_swap(swap: &mut Swap) -> Result<(), ArtifactIoError> {
    let old = &swap.aside;
    let had_old = match std::fs::rename(&swap.dir, old) {
        Ok(()) => true,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
        Err(e) => return Err(io(&swap.dir, "moving the earlier output aside")(e)),
    };
    if let Err(e) = std::fs::rename(&swap.work_dir, &swap.dir) {
        if had_old {
            let _ = std::fs::rename(old, &swap.dir);
        }
        return Err(io(&swap.dir, "renaming the new output into place")(e));
    }
    swap.committed = true;
    if had_old {
        std::fs::remove_dir_all(old).map_err(io(old, "removing the replaced output"))?;
    }
    Ok(())
}

/// An artifact directory read back: its location and manifest.
#[derive(Debug, Clone)]
pub struct Artifact {
    /// Where it is.
    pub location: Location,
    /// Its `wamdata.json`.
    pub manifest: ArtifactManifest,
}

impl Artifact {
    /// Reads the artifact at `dir`; with `kind`, checks that it is one.
    pub fn open(dir: &Location, kind: Option<ArtifactKind>) -> Result<Artifact, ArtifactIoError> {
        let m_loc = dir.join(ARTIFACT_FILE)?;
        let bytes = m_loc.read()?;
        let manifest = ArtifactManifest::from_json_bytes(&bytes, m_loc.uri())?;
        if let Some(want) = kind
            && manifest.kind != want
        {
            return Err(ArtifactIoError::WrongKind {
                file: m_loc.uri().to_string(),
                found: manifest.kind,
                want,
            });
        }
        Ok(Artifact {
            location: dir.clone(),
            manifest,
        })
    }

    /// The input of this artifact (an entry of its `wamdata.json` inputs) that holds the file
    /// `want`: the input's directory, for an input recorded as the directory or as the file in
    /// it; a relative input is looked for beside the artifact and in its parent too.
    pub fn input_holding(&self, want: &str) -> Result<Location, ArtifactIoError> {
        let local = self.location.as_local().map(Path::to_path_buf);
        for input in &self.manifest.inputs {
            for c in candidates(input, local.as_deref()) {
                let Ok(loc) = Location::parse(&c) else {
                    continue;
                };
                let c = c.trim_end_matches('/');
                let loc = if c.ends_with(want) {
                    match c.rsplit_once('/') {
                        Some((parent, _)) => Location::parse(parent)?,
                        None => Location::parse(".")?,
                    }
                } else {
                    loc
                };
                if loc.join(want).and_then(|l| l.exists()).unwrap_or(false) {
                    return Ok(loc);
                }
            }
        }
        Err(ArtifactIoError::NoInput {
            file: self
                .location
                .join(ARTIFACT_FILE)
                .map_or_else(|_| ARTIFACT_FILE.to_string(), |l| l.uri().to_string()),
            want: want.to_string(),
            inputs: self
                .manifest
                .inputs
                .iter()
                .map(|i| i.uri.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }
}

/// Reads the file `rel` of the artifact directory `dir` and checks it against the size and
/// digest its `wamdata.json` records: a file rewritten by a later run that failed before its
/// `wamdata.json` (a mixed directory), or changed by hand, is refused naming both. A directory
/// without `wamdata.json`, or whose manifest does not list `rel` (written by hand or by an older
/// version), is read as it is.
pub fn read_checked(dir: &Location, rel: &str) -> Result<Bytes, ArtifactIoError> {
    let m_loc = dir.join(ARTIFACT_FILE)?;
    let manifest = if m_loc.exists()? {
        Some(ArtifactManifest::from_json_bytes(
            &m_loc.read()?,
            m_loc.uri(),
        )?)
    } else {
        None
    };
    let loc = dir.join(rel)?;
    let bytes = loc.read()?;
    if let Some(m) = &manifest {
        check_recorded(m, m_loc.uri(), rel, loc.uri(), &bytes)?;
    }
    Ok(bytes)
}

impl Artifact {
    /// [`read_checked`] of the file `rel` of this artifact.
    pub fn read_checked(&self, rel: &str) -> Result<Bytes, ArtifactIoError> {
        let loc = self.location.join(rel)?;
        let bytes = loc.read()?;
        let m_file = self.location.join(ARTIFACT_FILE)?;
        check_recorded(&self.manifest, m_file.uri(), rel, loc.uri(), &bytes)?;
        Ok(bytes)
    }
}

/// Whether `bytes` are what `manifest` records for `rel` (a file it does not list passes).
fn check_recorded(
    manifest: &ArtifactManifest,
    manifest_uri: &str,
    rel: &str,
    file_uri: &str,
    bytes: &[u8],
) -> Result<(), ArtifactIoError> {
    let Some(rec) = manifest.outputs.iter().find(|o| o.path == rel) else {
        return Ok(());
    };
    if rec.bytes == bytes.len() as u64 && rec.blake3 == crate::artifact::digest(bytes) {
        return Ok(());
    }
    Err(ArtifactIoError::Mismatch {
        file: file_uri.to_string(),
        bytes: bytes.len() as u64,
        blake3: crate::artifact::digest(bytes),
        manifest: manifest_uri.to_string(),
        recorded_bytes: rec.bytes,
        recorded_blake3: rec.blake3.clone(),
    })
}

/// Where an input may be: as recorded, and for a relative one beside the artifact and in its
/// parent.
fn candidates(input: &InputDigest, local: Option<&Path>) -> Vec<String> {
    let mut out = vec![input.uri.clone()];
    if let Some(local) = local
        && Path::new(&input.uri).is_relative()
    {
        out.push(local.join(&input.uri).display().to_string());
        if let Some(parent) = local.parent() {
            out.push(parent.join(&input.uri).display().to_string());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::artifact::digest;

    fn manifest(kind: ArtifactKind, command: &str) -> ArtifactManifest {
        let mut m = ArtifactManifest::new(kind, command, "0", serde_json::json!({"k": 1}));
        m.inputs.push(InputDigest {
            uri: "in".into(),
            bytes: 1,
            blake3: digest(b"x"),
        });
        m
    }

    fn loc(p: &Path) -> Location {
        Location::parse(&p.display().to_string()).unwrap()
    }

    #[test]
    fn swap_commits_whole_and_a_dropped_writer_leaves_the_earlier_output() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let w = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            false,
        )
        .unwrap();
        w.put("b.json", b"{}".to_vec()).unwrap();
        w.put("a.txt", b"aa".to_vec()).unwrap();
        assert!(!out.exists(), "nothing in place before finish");
        let m = w.finish([("rows", 3)]).unwrap();
        let paths: Vec<_> = m.outputs.iter().map(|o| o.path.as_str()).collect();
        assert_eq!(paths, ["b.json", "a.txt"], "recorded order kept");
        assert_eq!(m.counts["rows"], 3);
        let on_disk = std::fs::read(out.join(ARTIFACT_FILE)).unwrap();
        assert_eq!(on_disk, m.to_json_bytes());
        assert_eq!(std::fs::read(out.join("a.txt")).unwrap(), b"aa");

        // a second run that fails (dropped before finish) leaves the first whole, no sibling
        let w = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            false,
        )
        .unwrap();
        w.put("a.txt", b"new".to_vec()).unwrap();
        drop(w);
        assert_eq!(std::fs::read(out.join("a.txt")).unwrap(), b"aa");
        let names: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["out"], "no build directory left");

        // a rerun replaces it whole: a file the new run does not write is gone
        let w = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            false,
        )
        .unwrap();
        w.put("c.txt", b"c".to_vec()).unwrap();
        w.finish([]).unwrap();
        assert!(!out.join("a.txt").exists() && out.join("c.txt").exists());
    }

    #[test]
    fn refusals_name_the_file_and_both_kinds_and_force_overrides() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("notes.txt"), b"mine").unwrap();
        let e = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Episodes, "ingest"),
            Staging::Swap,
            false,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("is not empty") && e.contains("wamdata ingest") && e.contains("--force"),
            "{e}"
        );
        // in place, a directory without wamdata.json is a resumable leftover: accepted
        ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Curated, "curate"),
            Staging::InPlace,
            false,
        )
        .unwrap();
        let w = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Episodes, "ingest"),
            Staging::InPlace,
            false,
        )
        .unwrap();
        w.finish([]).unwrap();
        for staging in [Staging::Swap, Staging::InPlace] {
            let e = ArtifactWriter::create(
                &loc(&out),
                manifest(ArtifactKind::Plan, "mix"),
                staging,
                false,
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("holds another artifact")
                    && e.contains("\"episodes\"")
                    && e.contains("\"plan\"")
                    && e.contains(ARTIFACT_FILE),
                "{e}"
            );
        }
        std::fs::write(out.join(ARTIFACT_FILE), b"{ not json").unwrap();
        let e = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Episodes, "ingest"),
            Staging::InPlace,
            false,
        )
        .unwrap_err();
        assert!(matches!(e, ArtifactIoError::UnreadableOutput { .. }), "{e}");
        assert!(std::error::Error::source(&e).is_some(), "a source chain");
        let w = ArtifactWriter::create(
            &loc(&out),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            true,
        )
        .unwrap();
        w.finish([]).unwrap();
        assert!(!out.join("notes.txt").exists(), "--force replaced it");
        let file = tmp.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = ArtifactWriter::create(
            &loc(&file),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            true,
        )
        .unwrap_err();
        assert!(matches!(e, ArtifactIoError::NotADirectory { .. }), "{e}");
    }

    #[test]
    fn a_file_changed_after_its_manifest_is_refused_naming_both() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("plan");
        let w = ArtifactWriter::create(
            &loc(&dir),
            manifest(ArtifactKind::Plan, "mix"),
            Staging::Swap,
            false,
        )
        .unwrap();
        w.put("plan.parquet", b"rows-v1".to_vec()).unwrap();
        w.finish([]).unwrap();
        assert_eq!(
            &read_checked(&loc(&dir), "plan.parquet").unwrap()[..],
            b"rows-v1"
        );
        // a later run rewrote the table and died before its wamdata.json
        std::fs::write(dir.join("plan.parquet"), b"rows-v2!").unwrap();
        let e = read_checked(&loc(&dir), "plan.parquet").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ArtifactIoError::Mismatch { .. }), "{msg}");
        assert!(
            msg.contains("plan.parquet: 8 bytes")
                && msg.contains("records 7 bytes")
                && msg.contains(ARTIFACT_FILE),
            "{msg}"
        );
        let a = Artifact::open(&loc(&dir), Some(ArtifactKind::Plan)).unwrap();
        assert!(a.read_checked("plan.parquet").is_err());
        // a file the manifest does not list, or a directory without one, is read as it is
        std::fs::write(dir.join("extra.txt"), b"x").unwrap();
        assert!(read_checked(&loc(&dir), "extra.txt").is_ok());
        std::fs::remove_file(dir.join(ARTIFACT_FILE)).unwrap();
        assert!(read_checked(&loc(&dir), "plan.parquet").is_ok());
        let e = read_checked(&loc(&dir), "missing.parquet").unwrap_err();
        assert!(matches!(e, ArtifactIoError::Store(_)), "{e}");
    }

    #[test]
    fn open_checks_the_kind_and_finds_inputs() {
        let tmp = tempfile::tempdir().unwrap();
        let ep = tmp.path().join("episodes");
        std::fs::create_dir(&ep).unwrap();
        std::fs::write(ep.join("episodes.parquet"), b"t").unwrap();
        let mut m = manifest(ArtifactKind::Curated, "curate");
        m.inputs = vec![InputDigest {
            uri: "episodes".into(),
            bytes: 1,
            blake3: digest(b"t"),
        }];
        let cur = tmp.path().join("curated");
        let w = ArtifactWriter::create(&loc(&cur), m, Staging::InPlace, false).unwrap();
        w.finish([]).unwrap();
        let a = Artifact::open(&loc(&cur), Some(ArtifactKind::Curated)).unwrap();
        // a relative input is found in the artifact's parent
        let found = a.input_holding("episodes.parquet").unwrap();
        assert!(found.join("episodes.parquet").unwrap().exists().unwrap());
        let e = a.input_holding("plan.parquet").unwrap_err().to_string();
        assert!(
            e.contains("no input holds plan.parquet") && e.contains("episodes"),
            "{e}"
        );
        let e = Artifact::open(&loc(&cur), Some(ArtifactKind::Plan))
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"curated\"") && e.contains("\"plan\""), "{e}");
    }
}
