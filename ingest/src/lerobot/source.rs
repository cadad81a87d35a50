//! The LeRobot [`Source`]: one or more dataset directories (v2.0/v2.1: one parquet and one mp4
//! per camera per episode; v3.0: many episodes per file, boundaries from the episodes parquet),
//! every path formatted from the `info.json` templates and resolved under the dataset root.
//!
//! Listing reads `meta/info.json`, the episode list (`meta/episodes.jsonl`, or the v3.0
//! `meta/episodes/*/*.parquet`) and the tasks; an episode the list names whose data or video file
//! is absent is a reject (`ingest.missing_file`), not a failure of the source. Native id:
//! `<dataset dir>/episode_<index:06>`. v3.0 video time is `from_timestamp + timestamp`: the
//! camera reference carries the episode's span inside the shared mp4.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use bytes::Bytes;
use wamdata_manifests::episode::{CameraRef, CameraRole};
use wamdata_manifests::index_map::IndexMap;
use wamdata_manifests::reason::Reason;
use wamdata_manifests::safe_path::DatasetRoot;

use super::frames::{EpisodeFrames, FrameError, read_episode_frames, read_episode_rows};
use super::info::{CodebaseVersion, Dtype, InfoError, LeRobotInfo, TemplateValue, format_template};
use super::meta::{
    EpisodeMetaV3, read_episodes_jsonl, read_episodes_parquet, read_tasks_jsonl, read_tasks_parquet,
};
use crate::config::Common;
use crate::source::{
    EpisodeHandle, EpisodeParts, EpisodeReject, Field, IngestedEpisode, Locator, NativeSignals,
    Source, SourceError, assemble, camera_ref, probe, sub_dataset,
};

/// The most bytes of one metadata file read into memory.
const MAX_META_BYTES: u64 = 1 << 30;

/// One dataset of a LeRobot source, as configured.
#[derive(Debug, Clone)]
pub struct LeRobotDataset {
    /// Directory relative to the source root.
    pub path: String,
    /// Its index map.
    pub index_map: IndexMap,
    /// `(role, role name, video key)`.
    pub cameras: Vec<(CameraRole, String, String)>,
    /// Embodiment override.
    pub embodiment: Option<String>,
}

enum EpisodeList {
    V2(Vec<super::meta::EpisodeMeta>),
    V3(Vec<EpisodeMetaV3>),
}

struct Loaded {
    cfg: LeRobotDataset,
    name: String,
    dir: PathBuf,
    root: DatasetRoot,
    info: LeRobotInfo,
    episodes: EpisodeList,
    tasks: BTreeMap<u64, String>,
}

/// A LeRobot source (see the module docs).
pub struct LeRobotSource {
    common: Common,
    datasets: Vec<Loaded>,
    probes: Mutex<BTreeMap<PathBuf, Result<wamdata_media::video::VideoInfo, EpisodeReject>>>,
}

/// Every directory under `root` (itself included, as `.`) holding `meta/info.json`, sorted,
/// relative to `root`; at most 6 levels deep.
pub fn discover(root: &Path) -> Vec<String> {
    fn walk(dir: &Path, rel: &str, depth: usize, out: &mut Vec<String>) {
        if dir.join("meta/info.json").is_file() {
            out.push(if rel.is_empty() {
                ".".into()
            } else {
                rel.into()
            });
            return;
        }
        if depth == 0 {
            return;
        }
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        names.sort();
        for n in names {
            let r = if rel.is_empty() {
                n.clone()
            } else {
                format!("{rel}/{n}")
            };
            walk(&dir.join(&n), &r, depth - 1, out);
        }
    }
    let mut out = Vec::new();
    walk(root, "", 6, &mut out);
    out
}

/// A metadata file that cannot be read whole.
#[derive(Debug, thiserror::Error)]
enum SmallFileError {
    /// The file cannot be read.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// It is larger than [`MAX_META_BYTES`].
    #[error("{0} bytes is beyond the bound")]
    TooLarge(u64),
}

fn read_small(path: &Path) -> Result<Vec<u8>, SmallFileError> {
    let meta = std::fs::metadata(path)?;
    if meta.len() > MAX_META_BYTES {
        return Err(SmallFileError::TooLarge(meta.len()));
    }
    Ok(std::fs::read(path)?)
}

impl LeRobotSource {
    /// Loads every dataset's metadata; a dataset whose `info.json` or episode list cannot be
    /// read fails the source (its episodes cannot even be named).
    pub fn new(
        common: Common,
        root: PathBuf,
        datasets: Vec<LeRobotDataset>,
    ) -> Result<LeRobotSource, SourceError> {
        if datasets.is_empty() {
            // No `[[source.dataset]]` and nothing found below the root: an empty or wrong root
            // is an error, as an EgoDex root without episode files is, not a source of 0
            // episodes.
            return Err(SourceError::new(
                &common.name,
                &root.display().to_string(),
                "no meta/info.json in the root or in the folders below it (6 levels); is it a \
                 LeRobot dataset? Root the source at a dataset (or a folder of datasets), or \
                 list them as [[source.dataset]] path = \"...\"",
            ));
        }
        let source_root = DatasetRoot::new(&root.display().to_string());
        let mut loaded = Vec::new();
        for cfg in datasets {
            let fail = |at: &str, m: String| SourceError::new(&common.name, at, &m);
            let rel = cfg.path.trim_end_matches('/');
            let dir = if rel.is_empty() || rel == "." {
                root.clone()
            } else {
                PathBuf::from(
                    source_root
                        .resolve(rel)
                        .map_err(|e| fail(&cfg.path, e.to_string()))?,
                )
            };
            let name = dataset_name(&root, &cfg.path);
            let info_path = dir.join("meta/info.json");
            let info_file = info_path.display().to_string();
            let bytes = read_small(&info_path).map_err(|e| {
                fail(
                    &info_file,
                    format!("cannot read the dataset's info.json ({e}); fix the dataset path"),
                )
            })?;
            let info = LeRobotInfo::parse(&bytes, &info_file)
                .map_err(|e: InfoError| fail(&info_file, e.message))?;
            let meta = |f: &str| dir.join("meta").join(f);
            let (episodes, tasks) = if info.codebase_version >= CodebaseVersion::V30 {
                let mut files = Vec::new();
                let ep_dir = meta("episodes");
                for chunk in sorted_entries(&ep_dir) {
                    for f in sorted_entries(&chunk) {
                        if f.extension().is_some_and(|e| e == "parquet") {
                            files.push(f);
                        }
                    }
                }
                if files.is_empty() {
                    return Err(fail(
                        &ep_dir.display().to_string(),
                        "no episodes parquet under meta/episodes".into(),
                    ));
                }
                let keys: Vec<&str> = info.video_keys();
                let mut eps = Vec::new();
                for f in files {
                    let fname = f.display().to_string();
                    let b = read_small(&f).map_err(|e| fail(&fname, e.to_string()))?;
                    eps.extend(
                        read_episodes_parquet(Bytes::from(b), &fname, &keys)
                            .map_err(|e| fail(&fname, e.message))?,
                    );
                }
                eps.sort_by_key(|e| e.episode_index);
                let tp = meta("tasks.parquet");
                let tasks = match read_small(&tp) {
                    Ok(b) => read_tasks_parquet(Bytes::from(b), &tp.display().to_string())
                        .map_err(|e| fail(&tp.display().to_string(), e.message))?,
                    Err(_) => BTreeMap::new(),
                };
                (EpisodeList::V3(eps), tasks)
            } else {
                let ep = meta("episodes.jsonl");
                let epf = ep.display().to_string();
                let b = read_small(&ep).map_err(|e| fail(&epf, e.to_string()))?;
                let mut eps = read_episodes_jsonl(&b, &epf).map_err(|e| fail(&epf, e.message))?;
                eps.sort_by_key(|e| e.episode_index);
                let tp = meta("tasks.jsonl");
                let tasks = match read_small(&tp) {
                    Ok(b) => read_tasks_jsonl(&b, &tp.display().to_string())
                        .map_err(|e| fail(&tp.display().to_string(), e.message))?,
                    Err(_) => BTreeMap::new(),
                };
                (EpisodeList::V2(eps), tasks)
            };
            loaded.push(Loaded {
                cfg,
                name,
                root: DatasetRoot::new(&dir.display().to_string()),
                dir,
                info,
                episodes,
                tasks,
            });
        }
        Ok(LeRobotSource {
            common,
            datasets: loaded,
            probes: Mutex::new(BTreeMap::new()),
        })
    }

    fn probe_cached(
        &self,
        h: &EpisodeHandle,
        path: &Path,
        field: &str,
    ) -> Result<wamdata_media::video::VideoInfo, EpisodeReject> {
        if let Ok(cache) = self.probes.lock()
            && let Some(r) = cache.get(path)
        {
            return r.clone().map_err(|mut e| {
                e.native_id = h.native_id.clone();
                e
            });
        }
        let r = probe(h, path, field);
        if let Ok(mut cache) = self.probes.lock() {
            cache.insert(path.to_path_buf(), r.clone());
        }
        r
    }
}

fn sorted_entries(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// LeRobot writes `timestamp = frame_index / fps` as float32, whose rounding (≈ 0.5 µs at 10 s)
/// can put the last frame a hair before its grid time and lose it on resampling. A timestamp
/// within two float32 ulps (at least 0.1 ms) of a multiple of 1/fps is snapped onto it; real
/// jitter is far larger and is left alone. Snapping never reorders: the checked timestamps are
/// strictly increasing and a grid step is much wider than the tolerance.
pub fn snap_to_frame_grid(ts: &mut [f64], fps: f64) {
    if !(fps.is_finite() && fps > 0.0) {
        return;
    }
    for t in ts.iter_mut() {
        let k = (*t * fps).round();
        let g = k / fps;
        let tol = (t.abs() * 2.4e-7).max(1e-4);
        if (*t - g).abs() <= tol && tol < 0.25 / fps {
            *t = g;
        }
    }
}

fn frame_reject(h: &EpisodeHandle, e: FrameError) -> EpisodeReject {
    h.reject(e.reason, &e.file, &e.field, e.message)
}

fn info_reject(h: &EpisodeHandle, e: InfoError, field: &str) -> EpisodeReject {
    h.reject(e.reason, &e.file, field, e.message)
}

impl Source for LeRobotSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let mut out = Vec::new();
        for (di, d) in self.datasets.iter().enumerate() {
            let indices: Vec<u64> = match &d.episodes {
                EpisodeList::V2(e) => e.iter().map(|m| m.episode_index).collect(),
                EpisodeList::V3(e) => e.iter().map(|m| m.episode_index).collect(),
            };
            let sub = sub_dataset(&self.common, &d.name);
            for idx in indices {
                out.push(EpisodeHandle {
                    native_id: format!("{}/episode_{idx:06}", d.name),
                    sub_dataset: sub.clone(),
                    locator: Locator::LeRobot {
                        dataset: di,
                        episode_index: idx,
                    },
                });
            }
        }
        Ok(Box::new(out.into_iter()))
    }

    fn read(&self, h: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject> {
        if let Some(r) = h.broken_reject() {
            return Err(r);
        }
        let Locator::LeRobot {
            dataset,
            episode_index,
        } = h.locator
        else {
            return Err(h.reject(
                Reason::InvalidMetadata,
                "<handle>",
                "<handle>",
                "not a LeRobot episode handle".into(),
            ));
        };
        let d = &self.datasets[dataset];
        let info = &d.info;
        let fields = Self::fields(h, d)?;
        let (data_path, language, spans) = Self::data_path(h, d, episode_index)?;
        let frames = Self::frames(h, d, &data_path, &fields, spans)?;
        let language = if language.is_empty() {
            frames
                .task_index
                .first()
                .and_then(|&t| u64::try_from(t).ok())
                .and_then(|t| d.tasks.get(&t).cloned())
                .unwrap_or_default()
        } else {
            language
        };
        let fps = if info.fps > 0.0 { info.fps } else { 30.0 };
        let mut frames = frames;
        snap_to_frame_grid(&mut frames.timestamps, fps);
        let first = frames.timestamps[0];
        let last = frames.timestamps[frames.len() - 1];
        let mut cameras: Vec<CameraRef> = Vec::new();
        for (role, role_name, key) in &d.cfg.cameras {
            let (p, v, start_s, end_s) = self.camera(
                h,
                d,
                episode_index,
                spans,
                (role_name.as_str(), key.as_str()),
                (first, last, fps),
            )?;
            let n = if spans.is_some() {
                frames.len() as u64
            } else {
                v.frames
            };
            cameras.push(camera_ref(*role, key, &p, &v, start_s, end_s, n));
        }
        let embodiment = d
            .cfg
            .embodiment
            .clone()
            .or_else(|| info.robot_type.clone().filter(|s| !s.is_empty()))
            .unwrap_or_else(|| d.name.clone());
        let native = NativeSignals {
            timestamps: frames.timestamps,
            fields: frames
                .fields
                .into_iter()
                .map(|(k, f)| {
                    (
                        k,
                        Field {
                            width: f.width,
                            values: f.values,
                        },
                    )
                })
                .collect(),
        };
        assemble(
            EpisodeParts {
                common: &self.common,
                handle: h,
                embodiment,
                native_fps: fps,
                language,
                cameras,
                native_signal_uri: data_path.clone(),
                index_map: &d.cfg.index_map,
                signal_file: data_path,
            },
            native,
        )
    }
}

impl LeRobotSource {
    /// The native fields an episode reads: what the index map reads plus every float vector
    /// feature (native columns), each declared by `meta/info.json` with the component names the
    /// map expects.
    fn fields<'a>(h: &EpisodeHandle, d: &'a Loaded) -> Result<Vec<&'a str>, EpisodeReject> {
        let info = &d.info;
        let mut fields: Vec<&str> = Vec::new();
        for m in [d.cfg.index_map.action(), d.cfg.index_map.state()] {
            fields.extend(m.required_fields().keys().copied());
        }
        for (k, f) in &info.features {
            if matches!(f.dtype, Dtype::Float32 | Dtype::Float64) && k != "timestamp" {
                fields.push(k.as_str());
            }
        }
        fields.sort();
        fields.dedup();
        for f in &fields {
            if !info.features.contains_key(*f) {
                return Err(h.reject(
                    Reason::MissingField,
                    &d.dir.join("meta/info.json").display().to_string(),
                    f,
                    format!(
                        "the index map '{}' reads it but meta/info.json does not declare it",
                        d.cfg.index_map.id()
                    ),
                ));
            }
        }
        // Declared component names (`names` in the map) against meta/info.json's: a dataset
        // whose components come in another order must not map silently.
        for m in [d.cfg.index_map.action(), d.cfg.index_map.state()] {
            for (field, c, want) in m.expected_names() {
                let given = info
                    .features
                    .get(field)
                    .map(|f| f.names.as_slice())
                    .unwrap_or(&[]);
                let problem = match given.get(c) {
                    Some(n) if n == want => continue,
                    Some(n) => format!("names it '{n}'"),
                    None if given.is_empty() => format!("gives '{field}' no names"),
                    None => format!("names only {} components of '{field}'", given.len()),
                };
                return Err(h.reject(
                    Reason::SchemaMismatch,
                    &d.dir.join("meta/info.json").display().to_string(),
                    &format!("{field}[{c}]"),
                    format!(
                        "the index map '{}' expects component {c} of '{field}' to be named \
                         '{want}', but meta/info.json {problem}; fix the map's components or \
                         its names",
                        d.cfg.index_map.id()
                    ),
                ));
            }
        }
        Ok(fields)
    }

    /// The episode's data file, its language from the episode list, and (v3.0) its row of the
    /// episodes parquet.
    fn data_path<'a>(
        h: &EpisodeHandle,
        d: &'a Loaded,
        episode_index: u64,
    ) -> Result<(String, String, Option<&'a EpisodeMetaV3>), EpisodeReject> {
        let info = &d.info;
        Ok(match &d.episodes {
            EpisodeList::V2(eps) => {
                let m = eps.iter().find(|m| m.episode_index == episode_index);
                let p = info
                    .data_path(&d.root, episode_index)
                    .map_err(|e| info_reject(h, e, "data_path"))?;
                (p, m.map(|m| m.tasks.join("; ")).unwrap_or_default(), None)
            }
            EpisodeList::V3(eps) => {
                let m = eps
                    .iter()
                    .find(|m| m.episode_index == episode_index)
                    .ok_or_else(|| {
                        h.reject(
                            Reason::InvalidMetadata,
                            "meta/episodes",
                            "episode_index",
                            "episode not in the episodes parquet".into(),
                        )
                    })?;
                let rel = format_template(
                    &info.data_path,
                    &[
                        ("chunk_index", TemplateValue::Int(m.data_chunk_index)),
                        ("file_index", TemplateValue::Int(m.data_file_index)),
                        ("episode_index", TemplateValue::Int(episode_index)),
                    ],
                )
                .map_err(|e| {
                    h.reject(
                        Reason::InvalidMetadata,
                        "meta/info.json",
                        "data_path",
                        e.to_string(),
                    )
                })?;
                let p = d.root.resolve(&rel).map_err(|e| {
                    h.reject(
                        Reason::PathEscape,
                        "meta/info.json",
                        "data_path",
                        e.to_string(),
                    )
                })?;
                (p, m.tasks.join("; "), Some(m))
            }
        })
    }

    /// Reads the episode's frames from its data file (v3.0: its rows of a shared file).
    fn frames(
        h: &EpisodeHandle,
        d: &Loaded,
        data_path: &str,
        fields: &[&str],
        spans: Option<&EpisodeMetaV3>,
    ) -> Result<EpisodeFrames, EpisodeReject> {
        let info = &d.info;
        let data_file = Path::new(data_path);
        if !data_file.is_file() {
            return Err(h.reject(
                Reason::MissingFile,
                data_path,
                "<file>",
                "the episode's data file named by info.json's data_path does not exist".into(),
            ));
        }
        let bytes = std::fs::read(data_file)
            .map_err(|e| h.reject(Reason::UnreadableTable, data_path, "<file>", e.to_string()))?;
        let frames = match spans {
            None => read_episode_frames(Bytes::from(bytes), data_path, info, fields),
            Some(m) => {
                // the file's first global index: the smallest `from` of the episodes it holds
                let file_first = match &d.episodes {
                    EpisodeList::V3(eps) => eps
                        .iter()
                        .filter(|e| {
                            (e.data_chunk_index, e.data_file_index)
                                == (m.data_chunk_index, m.data_file_index)
                        })
                        .map(|e| e.from_index)
                        .min(),
                    EpisodeList::V2(_) => None,
                };
                let first_row = file_first.and_then(|f| u64::try_from(m.from_index - f).ok());
                read_episode_rows(
                    Bytes::from(bytes),
                    data_path,
                    info,
                    fields,
                    m.from_index..m.to_index,
                    first_row,
                )
            }
        }
        .map_err(|e| frame_reject(h, e))?;
        if frames.is_empty() {
            return Err(h.reject(
                Reason::TooShort,
                data_path,
                "<file>",
                "the episode has no frames".into(),
            ));
        }
        Ok(frames)
    }

    /// Camera `key` of the episode: its video file, probed and checked against `info.json`, and
    /// the span of the episode in it. `(first, last, fps)` are the episode's frame times.
    fn camera(
        &self,
        h: &EpisodeHandle,
        d: &Loaded,
        episode_index: u64,
        spans: Option<&EpisodeMetaV3>,
        (role_name, key): (&str, &str),
        (first, last, fps): (f64, f64, f64),
    ) -> Result<(PathBuf, wamdata_media::video::VideoInfo, f64, f64), EpisodeReject> {
        let info = &d.info;
        let feature = info.features.get(key).filter(|f| f.dtype == Dtype::Video);
        let Some(feature) = feature else {
            return Err(h.reject(
                Reason::MissingField,
                &d.dir.join("meta/info.json").display().to_string(),
                key,
                format!("camera '{role_name}' is not a video feature of the dataset"),
            ));
        };
        let (path, start_s, end_s) = match spans {
            None => (
                info.video_path(&d.root, episode_index, key)
                    .map_err(|e| info_reject(h, e, key))?,
                first,
                last + 1.0 / fps,
            ),
            Some(m) => {
                let span = m.videos.get(key).ok_or_else(|| {
                    h.reject(
                        Reason::MissingField,
                        "meta/episodes",
                        &format!("videos/{key}/from_timestamp"),
                        "the episodes parquet has no span for this camera".into(),
                    )
                })?;
                let template = info.video_path.as_deref().unwrap_or_default();
                let rel = format_template(
                    template,
                    &[
                        ("video_key", TemplateValue::Str(key)),
                        ("chunk_index", TemplateValue::Int(span.chunk_index)),
                        ("file_index", TemplateValue::Int(span.file_index)),
                        ("episode_index", TemplateValue::Int(episode_index)),
                    ],
                )
                .map_err(|e| {
                    h.reject(
                        Reason::InvalidMetadata,
                        "meta/info.json",
                        "video_path",
                        e.to_string(),
                    )
                })?;
                let p = d.root.resolve(&rel).map_err(|e| {
                    h.reject(
                        Reason::PathEscape,
                        "meta/info.json",
                        "video_path",
                        e.to_string(),
                    )
                })?;
                (p, span.from_timestamp, span.to_timestamp)
            }
        };
        let p = PathBuf::from(&path);
        let v = self.probe_cached(h, &p, key)?;
        if let Some(vi) = &feature.video {
            for (what, declared, got) in [
                ("width", vi.width, v.width),
                ("height", vi.height, v.height),
            ] {
                if let Some(want) = declared
                    && want != got
                {
                    return Err(h.reject(
                        Reason::SchemaMismatch,
                        &path,
                        key,
                        format!("video {what} {got} differs from info.json's {want}"),
                    ));
                }
            }
        }
        Ok((p, v, start_s, end_s))
    }
}

/// The name a dataset of a LeRobot source gets (before the source's `sub_dataset` rule): its
/// path below the source's root (`path` as `[[source.dataset]]` writes it, trailing `/` left
/// out), or for the root itself (`.` or empty) the root folder's own name.
pub(crate) fn dataset_name(root: &Path, path: &str) -> String {
    let rel = path.trim_end_matches('/');
    if rel.is_empty() || rel == "." {
        std::fs::canonicalize(root)
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "dataset".into())
    } else {
        rel.to_string()
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    #[test]
    fn a_lerobot_root_without_any_dataset_is_a_source_error_naming_the_root() {
        let dir = tempfile::tempdir().unwrap();
        let build = |root: &Path| {
            let toml = format!(
                "[[source]]\nname = \"lr\"\nkind = \"lerobot\"\ntype = \"real\"\nroot = \"{}\"\n\
                 target_fps = 30\nframe = \"g1_joints\"\nsub_dataset = \"dataset\"\n",
                root.display()
            );
            crate::config::SourcesFile::parse(&toml, "sources.toml")
                .unwrap_or_else(|e| panic!("{e}"))
                .sources[0]
                .build(Path::new("/"))
        };
        // empty, and a tree of other files (an EgoDex task folder)
        let empty = dir.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let other = dir.path().join("egodex/task");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("0.mp4"), b"").unwrap();
        for root in [empty, dir.path().join("egodex")] {
            let e = match build(&root) {
                Ok(_) => panic!("{} built a source", root.display()),
                Err(e) => e,
            };
            assert_eq!(e.at, root.display().to_string(), "{e}");
            assert!(
                e.message.contains("meta/info.json") && e.message.contains("LeRobot"),
                "{e}"
            );
        }
    }
}
