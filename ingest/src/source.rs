//! The one [`Source`] trait every reader implements, the values it returns, and the shared
//! episode assembly (resampling on timestamps, index map, camera probing) the readers build on.
//!
//! # Contract
//!
//! - [`Source::episodes`] lists the source's episodes as cheap [`EpisodeHandle`]s. Listing reads
//!   only the metadata that names the episodes (info.json, episodes.jsonl, task JSON, a directory
//!   walk), never an episode's data; the data is read by [`Source::read`], one episode at a time,
//!   so a caller can read handles in parallel and in any order. The handles come in a
//!   deterministic order (the same for every run on the same input).
//! - `episodes` returns `Err(SourceError)` only for a failure of the whole source — its root is
//!   missing, its top-level metadata cannot be read at all — and the caller aborts with the
//!   message. A dataset's metadata that is broken in one place but still names episodes does not
//!   fail the source: the episodes it names that cannot be read are rejects.
//! - [`Source::read`] returns `Ok(IngestedEpisode)` with an episode-table row and its signal
//!   table at the target fps, or `Err(EpisodeReject)` with a [`Reason`] and a message naming the
//!   file and the field: a missing or unreadable file, a width that differs from the metadata,
//!   NaN/Inf in a mapped field, non-monotonic timestamps, a missing HDF5 key, a path escaping
//!   the root, a camera that cannot be probed. It never panics on bad input and never allocates
//!   from an untrusted length without a bound. Every handle ends as exactly one of the two.
//! - Native ids are the source's own (`part1/<task>/<k>`, `<task_id>/<episode_id>`,
//!   `<dataset dir>/episode_<index:06>`); the episode id is derived from the source name and the
//!   native id only ([`EpisodeId::derive`]). DROID RLDS names an episode only inside its record
//!   (`episode_metadata/file_path`), so its handles carry `<shard file>#<record index>` and the
//!   read episode (or a reject found after the record parsed) carries the file path.

use std::collections::BTreeMap;
use std::path::Path;

use wamdata_manifests::ACTION_DIM;
use wamdata_manifests::SlotMask;
use wamdata_manifests::episode::{CameraRef, CameraRole, EpisodeRecord, StreamRef};
use wamdata_manifests::id::EpisodeId;
use wamdata_manifests::index_map::{ConvertErrorKind, IndexMap, Mapping};
use wamdata_manifests::reason::Reason;
use wamdata_manifests::resample::{ResampleError, resample};
use wamdata_manifests::signals::{NativeColumn, SignalTable};

use crate::config::Common;

/// One readable source (a `[[source]]` of `sources.toml`, built). See the module docs for the
/// contract.
pub trait Source: Send + Sync {
    /// The source name (`robocoin`).
    fn name(&self) -> &str;
    /// Lists the episodes (metadata only, deterministic order), or fails for the whole source.
    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError>;
    /// Reads one listed episode into its row and signal table, or rejects it with a reason.
    fn read(&self, handle: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject>;
}

/// A listed episode: its ids, and where the reader finds it (private to the reader).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeHandle {
    /// The source's own id for the episode.
    pub native_id: String,
    /// Its sub-dataset.
    pub sub_dataset: String,
    pub(crate) locator: Locator,
}

/// Where a reader finds a listed episode.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Locator {
    /// Dataset number in the source, episode index; for v3.0 the row range and episode meta.
    LeRobot { dataset: usize, episode_index: u64 },
    /// Task id, episode id, the episode's task_info entry (JSON).
    AgiBot {
        task_id: String,
        episode_id: String,
        task_entry: Option<serde_json::Value>,
    },
    /// The stem relative to the root (mp4 and hdf5 beside each other): `<part>/<task>/<k>`
    /// under a dataset root, `<task>/<k>` under a part folder, `<k>` under a task folder.
    EgoDex { stem: String },
    /// A DROID RLDS record: the shard file (a name under the root), the record's index in it and
    /// where its payload lies (found by walking the framing, the payload not read).
    DroidRlds {
        file: String,
        record_index: u64,
        span: wamdata_media::tfrecord::RecordSpan,
    },
    /// A ROS bag (its path relative to the root: a ROS1 file or a rosbag2 directory) and, when
    /// the source splits bags on a marker topic, which episode of it.
    Rosbag { bag: String, part: Option<usize> },
    /// A handle for an episode the listing already knows it cannot read.
    Broken {
        reason: Reason,
        file: String,
        field: String,
        message: String,
    },
}

impl EpisodeHandle {
    /// A handle that reads as the given reject (listing found the problem first).
    pub(crate) fn broken(
        native_id: String,
        sub_dataset: String,
        reason: Reason,
        file: &str,
        field: &str,
        message: String,
    ) -> EpisodeHandle {
        EpisodeHandle {
            native_id,
            sub_dataset,
            locator: Locator::Broken {
                reason,
                file: file.into(),
                field: field.into(),
                message,
            },
        }
    }

    /// The reject a `Broken` handle stands for.
    pub(crate) fn broken_reject(&self) -> Option<EpisodeReject> {
        match &self.locator {
            Locator::Broken {
                reason,
                file,
                field,
                message,
            } => Some(EpisodeReject {
                native_id: self.native_id.clone(),
                reason: *reason,
                file: file.clone(),
                field: field.clone(),
                message: message.clone(),
            }),
            _ => None,
        }
    }

    /// A reject of this episode.
    pub fn reject(
        &self,
        reason: Reason,
        file: &str,
        field: &str,
        message: String,
    ) -> EpisodeReject {
        EpisodeReject {
            native_id: self.native_id.clone(),
            reason,
            file: file.to_string(),
            field: field.to_string(),
            message,
        }
    }
}

/// One episode read: its row of the episode table and its signal table.
#[derive(Debug, Clone, PartialEq)]
pub struct IngestedEpisode {
    /// The episode-table row.
    pub record: EpisodeRecord,
    /// The signals at the target fps.
    pub signals: SignalTable,
    /// Target frames farther than half a native period from any native sample (gaps).
    pub uncovered_frames: u64,
    /// The declaration of the index map the record names (`index_map_id`).
    pub index_map: wamdata_manifests::index_map::IndexMapConfig,
}

/// An episode that cannot be ingested: a value, never a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("episode '{native_id}': {reason}: {file}: {field}: {message}")]
pub struct EpisodeReject {
    /// The source's id for it (the handle's; its sub-dataset is the handle's too).
    pub native_id: String,
    /// The reason code.
    pub reason: Reason,
    /// The file at fault.
    pub file: String,
    /// The field (column, HDF5 key, camera) at fault, `<file>` for the file as a whole.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// A failure of a whole source: the run aborts with this message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("source '{source_name}': {at}: {message}")]
pub struct SourceError {
    /// The source (or `source: dataset`).
    pub source_name: String,
    /// The path or config key at fault.
    pub at: String,
    /// What is wrong and what to do.
    pub message: String,
    /// What kind of failure.
    pub kind: SourceErrorKind,
}

/// What kind of source failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceErrorKind {
    /// The config is invalid.
    Config,
    /// The root or its top-level metadata cannot be read.
    Io,
}

impl SourceError {
    /// A config error.
    pub fn config(source: &str, message: String) -> SourceError {
        SourceError {
            source_name: source.into(),
            at: "sources.toml".into(),
            message,
            kind: SourceErrorKind::Config,
        }
    }
    /// An I/O failure of the source at `at`.
    pub fn new(source: &str, at: &str, message: &str) -> SourceError {
        SourceError {
            source_name: source.into(),
            at: at.into(),
            message: message.into(),
            kind: SourceErrorKind::Io,
        }
    }
}

/// A native vector field of an episode: `frames × width` values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// Values per frame.
    pub width: usize,
    /// The values.
    pub values: Vec<f64>,
}

impl Field {
    /// The values of frame `f`.
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.width..(f + 1) * self.width]
    }
}

/// The native signals of one episode, checked by the reader (timestamps finite and strictly
/// increasing, every field `frames × width`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NativeSignals {
    /// Seconds, native clock, strictly increasing.
    pub timestamps: Vec<f64>,
    /// Fields by native name.
    pub fields: BTreeMap<String, Field>,
}

/// What a reader knows of one episode besides its signals.
pub(crate) struct EpisodeParts<'a> {
    pub common: &'a Common,
    pub handle: &'a EpisodeHandle,
    pub embodiment: String,
    pub native_fps: f64,
    pub language: String,
    pub cameras: Vec<CameraRef>,
    pub native_signal_uri: String,
    pub index_map: &'a IndexMap,
    /// The file the signals came from, for reject messages.
    pub signal_file: String,
}

/// The relative signal-table path of an episode in the output directory.
pub fn signals_path(id: &EpisodeId) -> String {
    format!("signals/{id}.parquet")
}

/// Resamples the native signals to the target fps, maps them through the index map, and builds
/// the row and the signal table.
pub(crate) fn assemble(
    parts: EpisodeParts<'_>,
    native: NativeSignals,
) -> Result<IngestedEpisode, EpisodeReject> {
    let h = parts.handle;
    let file = parts.signal_file.as_str();
    let id = EpisodeId::derive(&parts.common.name, &h.native_id)
        .map_err(|e| h.reject(Reason::InvalidMetadata, file, "<id>", e.to_string()))?;
    let n = native.timestamps.len();
    for (name, f) in &native.fields {
        if f.width == 0 || f.values.len() != f.width * n {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                name,
                format!(
                    "has {} values, {} frames of width {} expected",
                    f.values.len(),
                    n,
                    f.width
                ),
            ));
        }
    }
    check_required(h, file, parts.index_map, &native)?;
    let max_skew = 0.5 / parts.native_fps.max(1e-3);
    let rs = resample(&native.timestamps, parts.common.target_fps, max_skew).map_err(|e| {
        let reason = match e {
            ResampleError::Empty => Reason::TooShort,
            ResampleError::NotIncreasing(_) => Reason::NonMonotonicTimestamps,
            ResampleError::TooMany(_) => Reason::AbsurdSize,
            ResampleError::BadRate(_) => Reason::InvalidMetadata,
        };
        h.reject(reason, file, "timestamp", e.to_string())
    })?;
    if rs.times.is_empty() {
        return Err(h.reject(
            Reason::TooShort,
            file,
            "timestamp",
            "no frame on the target-fps grid".into(),
        ));
    }
    let t0 = native.timestamps[0];
    let mut signals = SignalTable {
        episode_id: id.clone(),
        timestamps_s: rs.times.iter().map(|t| t - t0).collect(),
        native_index: rs.source_index.iter().map(|&i| i as u64).collect(),
        native_time_s: rs
            .source_index
            .iter()
            .map(|&i| native.timestamps[i] - t0)
            .collect(),
        action: Vec::with_capacity(rs.times.len()),
        action_mask: Vec::with_capacity(rs.times.len()),
        state: Vec::with_capacity(rs.times.len()),
        state_mask: Vec::with_capacity(rs.times.len()),
        native: Vec::new(),
    };
    // Forward kinematics of the map's `[[kinematics]]` entries (built once per map, when the
    // source was built; a URDF that went away since is the episode's reject).
    let kinematics = crate::kinematics::for_index_map(parts.index_map).map_err(|e| {
        h.reject(
            Reason::InvalidMetadata,
            &e.file.clone(),
            "index_map.kinematics",
            e.to_string(),
        )
    })?;
    let fk = |k: usize, q: &[f64], out: &mut [f64]| match &kinematics {
        Some(m) => m.fk(k, q, out),
        None => Err(crate::kinematics::FkError::NoKinematics),
    };
    let map_frame =
        |mapping: &Mapping, i: usize| -> Result<([f32; ACTION_DIM], SlotMask), EpisodeReject> {
            let mut local = vec![0.0; mapping.local_dim()];
            mapping
                .convert_with(|f| native.fields.get(f).map(|x| x.frame(i)), fk, &mut local)
                .map_err(|e| {
                    let reason = match e.kind {
                        ConvertErrorKind::Missing => Reason::MissingField,
                        ConvertErrorKind::NonFinite { .. } => Reason::NonFiniteValue,
                        _ => Reason::SchemaMismatch,
                    };
                    h.reject(
                        reason,
                        file,
                        &e.field,
                        format!("native frame {i}: {}", e.kind),
                    )
                })?;
            let mut u = [0.0f32; ACTION_DIM];
            let mask = mapping.scatter(&local, &mut u);
            Ok((u, mask))
        };
    for &i in &rs.source_index {
        let (a, am) = map_frame(parts.index_map.action(), i)?;
        let (s, sm) = map_frame(parts.index_map.state(), i)?;
        signals.action.push(a);
        signals.action_mask.push(am);
        signals.state.push(s);
        signals.state_mask.push(sm);
    }
    for (name, f) in &native.fields {
        let mut values = Vec::with_capacity(f.width * rs.source_index.len());
        for &i in &rs.source_index {
            values.extend(f.frame(i).iter().map(|&v| v as f32));
        }
        signals.native.push(NativeColumn {
            name: name.clone(),
            width: f.width,
            values,
        });
    }
    signals
        .validate()
        .map_err(|e| h.reject(Reason::NonFiniteValue, file, "<signals>", e.message))?;
    let num_target = rs.times.len() as u64;
    let record = EpisodeRecord {
        episode_id: id.clone(),
        native_id: h.native_id.clone(),
        source: parts.common.name.clone(),
        sub_dataset: h.sub_dataset.clone(),
        embodiment: parts.embodiment,
        source_type: parts.common.source_type,
        native_fps: parts.native_fps,
        target_fps: parts.common.target_fps,
        num_frames: n as u64,
        num_target_frames: num_target,
        duration_s: num_target as f64 / parts.common.target_fps,
        language: parts.language,
        cameras: parts.cameras,
        signals_uri: signals_path(&id),
        native_signal_uri: parts.native_signal_uri,
        native_fields: native.fields.keys().cloned().collect(),
        index_map_id: parts.index_map.id().to_string(),
        frame: parts.common.frame.clone(),
    };
    record
        .validate()
        .map_err(|e| h.reject(Reason::InvalidMetadata, file, "<record>", e.message))?;
    Ok(IngestedEpisode {
        record,
        signals,
        uncovered_frames: rs.uncovered.len() as u64,
        index_map: parts.index_map.config().clone(),
    })
}

/// Checks that every field the index map reads is present and wide enough (readers call it
/// before probing cameras, so a missing key is reported as such).
pub(crate) fn check_required(
    h: &EpisodeHandle,
    file: &str,
    index_map: &IndexMap,
    native: &NativeSignals,
) -> Result<(), EpisodeReject> {
    for (stream, mapping) in [("action", index_map.action()), ("state", index_map.state())] {
        for (field, width) in mapping.required_fields() {
            match native.fields.get(field) {
                None => {
                    return Err(h.reject(
                        Reason::MissingField,
                        file,
                        field,
                        format!(
                            "the index map '{}' reads it for the {stream} but the episode has no such field",
                            index_map.id()
                        ),
                    ));
                }
                Some(f) if f.width < width => {
                    return Err(h.reject(
                        Reason::SchemaMismatch,
                        file,
                        field,
                        format!(
                            "width {} but the index map reads {width} components",
                            f.width
                        ),
                    ));
                }
                Some(_) => {}
            }
        }
    }
    Ok(())
}

/// Probes one camera file: a missing file is `ingest.missing_file`, one that ends before its own
/// structure does (an MP4 cut short) `ingest.truncated_file`, anything else FFmpeg cannot
/// describe `ingest.unprobeable_video`.
pub(crate) fn probe(
    h: &EpisodeHandle,
    path: &Path,
    field: &str,
) -> Result<wamdata_media::video::VideoInfo, EpisodeReject> {
    let file = path.display().to_string();
    if !path.is_file() {
        return Err(h.reject(
            Reason::MissingFile,
            &file,
            field,
            "the camera's video file does not exist".into(),
        ));
    }
    wamdata_media::video::probe(path).map_err(|e| {
        let reason = match e.kind {
            wamdata_media::MediaErrorKind::Truncated(_) => Reason::TruncatedFile,
            _ => Reason::UnprobeableVideo,
        };
        h.reject(reason, &file, field, e.to_string())
    })
}

/// `rel` (built from names in the dataset: directory entries, JSON ids) resolved under `root`
/// with the safe-path rules; `..`, absolute paths and symlinks out are `ingest.path_escape`.
pub(crate) fn resolve_under(
    h: &EpisodeHandle,
    root: &Path,
    rel: &str,
    field: &str,
) -> Result<std::path::PathBuf, EpisodeReject> {
    wamdata_manifests::safe_path::DatasetRoot::new(&root.display().to_string())
        .resolve(rel)
        .map(std::path::PathBuf::from)
        .map_err(|e| h.reject(Reason::PathEscape, rel, field, e.to_string()))
}

/// A camera reference for a whole-file video stream.
pub(crate) fn camera_ref(
    role: CameraRole,
    name: &str,
    path: &Path,
    info: &wamdata_media::video::VideoInfo,
    start_s: f64,
    end_s: f64,
    num_frames: u64,
) -> CameraRef {
    CameraRef {
        role,
        name: name.to_string(),
        uri: path.display().to_string(),
        stream: StreamRef::Video { stream_index: 0 },
        codec: info.codec.clone(),
        width: info.width,
        height: info.height,
        num_frames,
        start_s,
        end_s,
    }
}

/// Sub-dataset name from a rule and the reader's natural name.
pub(crate) fn sub_dataset(common: &Common, natural: &str) -> String {
    match &common.sub_dataset {
        crate::config::SubDatasetRule::Fixed(s) => s.clone(),
        _ => natural.to_string(),
    }
}
