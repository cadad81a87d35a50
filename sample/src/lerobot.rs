//! LeRobot datasets written the way LeRobot writes them, in codebase version v2.1 (one parquet
//! and one mp4 per camera per episode) or v3.0 (several episodes per data file and per video
//! file, boundaries in `meta/episodes/`), so that LeRobot users and the project's own readers
//! (`wamdata_ingest::lerobot`) take them for the real thing (FORMATS.md §1, §4, §6).
//!
//! What is imitated, after a real v2.1 release (RoboCOIN/Unitree G1) and LeRobot's code:
//! * `meta/info.json` with LeRobot's key order and `json.dump(indent=4)` layout (no trailing
//!   newline); the `.jsonl` files as Python's `json.dumps` writes them (`", "`, `": "`, floats in
//!   Python `repr`, `NaN` for non-finite statistics); non-ASCII text unescaped.
//! * Frame tables: every vector feature a nullable `fixed_size_list<element: T>[width]` (a
//!   width-1 feature a plain scalar column, as HF `datasets` stores `shape [1]`), then
//!   `timestamp` (float32, or float64 with [`DatasetSpec::timestamp_f64`]), `frame_index`,
//!   `episode_index`, `index` (global) and `task_index`, all int64; the `huggingface` schema
//!   metadata holding the HF feature JSON (`Sequence` in v2.1, `List` in v3.0 as `datasets` 4
//!   writes it); Snappy compression, dictionary encoding, chunk statistics. The files say they
//!   were written by parquet-rs (`created_by`), which is the truth.
//! * Statistics as LeRobot computes them: per feature `min/max/mean/std/count` (population std;
//!   float32 features computed on the stored float32 values, their mean and std rounded to
//!   float32; int features' min and max as integers; `timestamp` on the given f64 values), camera
//!   statistics per channel in `[0, 1]` with shape `[3, 1, 1]` over the frames LeRobot samples
//!   (`round(linspace(0, n-1, k))`, `k = max(min(n, 100), min(⌊n^0.75⌋, 10000))`), taken exactly
//!   from per-channel histograms. v3.0 adds the quantiles `q01 q10 q50 q90 q99` (linear
//!   interpolation, numpy's default), and `meta/stats.json` over the whole dataset.
//! * v3.0 `meta/tasks.parquet` as pandas writes a frame indexed by the task strings:
//!   `task_index` int64, then the index column `__index_level_0__`, with the `pandas` metadata.
//! * Videos encoded like LeRobot's `encode_video_frames` (GOP 2, CRF 30, yuv420p). In v3.0 the
//!   episodes of one file are concatenated; an episode's `from_timestamp` is the video time of
//!   its first frame (frames before it / fps) and `to_timestamp` adds its own video frames / fps.
//!
//! Every file is written atomically (`wamdata_manifests::store::write_local_file`: a staging
//! name beside it, renamed when complete); `meta/info.json` is written last. Output is a function of the
//! inputs only: v2.1 episodes, v3.0 files and cameras are written in parallel with rayon, but
//! nothing in a file depends on scheduling (video bytes are as deterministic as the encoder).
//! All inputs are checked before anything is written; errors name the episode and the field.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int32Array, Int64Array, ListArray,
    RecordBatch, StringArray,
};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_writer::ArrowWriterOptions;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use rayon::prelude::*;
use serde_json::Value;
/// The camera codec (re-exported so that callers need not depend on `wamdata-media`).
pub use wamdata_media::video::VideoCodec;
use wamdata_media::video::{EncodeConfig, VideoWriter};

use crate::error::{SampleError, SampleErrorKind};

/// `chunks_size` LeRobot uses unless told otherwise.
pub const DEFAULT_CHUNKS_SIZE: u32 = 1000;
/// `data_files_size_in_mb` written to a v3.0 `info.json` (LeRobot's default).
pub const DATA_FILES_SIZE_IN_MB: u64 = 100;
/// `video_files_size_in_mb` written to a v3.0 `info.json` (LeRobot's default).
pub const VIDEO_FILES_SIZE_IN_MB: u64 = 200;
/// Keyframe interval of the videos (LeRobot's `encode_video_frames` default `g=2`).
pub const VIDEO_GOP: u32 = 2;
/// Constant rate factor of the videos (LeRobot's default `crf=30`).
pub const VIDEO_CRF: u8 = 30;

/// The columns LeRobot adds to every frame table, after the features.
const DEFAULT_COLUMNS: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];
/// The quantiles LeRobot v3.0 stores, with their names.
const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// A LeRobot codebase version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LeRobotVersion {
    /// v2.1: one parquet and one mp4 per camera per episode, `meta/*.jsonl`.
    V21,
    /// v3.0: several episodes per data and video file, `meta/episodes/`, `meta/tasks.parquet`.
    V30,
}

/// A numeric per-frame feature (a column of the frame table).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureSpec {
    /// Column name, e.g. `observation.state`.
    pub key: String,
    /// `float32`, `float64`, `int64` or `int32`.
    pub dtype: String,
    /// `names` as written to `info.json`: a list, `{"motors": [...]}`, nested lists, or null.
    /// Not checked against `width` (real files disagree: RoboCOIN G1edu has 30 values, 28 names).
    pub names: Value,
    /// Values per frame: the shape is `[width]`.
    pub width: usize,
}

/// A camera: one `video` feature, an mp4 per episode (v2.1) or per file (v3.0).
#[derive(Debug, Clone)]
pub struct CameraSpec {
    /// Feature key, e.g. `observation.images.cam_high`.
    pub key: String,
    /// Width in pixels (even: the videos are yuv420p).
    pub width: u32,
    /// Height in pixels (even).
    pub height: u32,
    /// Video codec.
    pub codec: VideoCodec,
}

/// What dataset to write.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    /// Layout version.
    pub version: LeRobotVersion,
    /// `robot_type` (`None` is written as null, as in some RoboCOIN releases).
    pub robot_type: Option<String>,
    /// Frames per second of the tables and the videos.
    pub fps: u32,
    /// Episodes per chunk directory in v2.1 (1000 by default; odd values like 39 occur), files
    /// per chunk directory in v3.0.
    pub chunks_size: u32,
    /// The numeric features, in column order.
    pub features: Vec<FeatureSpec>,
    /// The cameras, in `info.json` order.
    pub cameras: Vec<CameraSpec>,
    /// v3.0: episodes per data file and per video file (ignored by v2.1).
    pub episodes_per_file: usize,
    /// Quirk: the `timestamp` column as float64 instead of float32.
    pub timestamp_f64: bool,
    /// Extra top-level keys of `info.json`: a key LeRobot writes is replaced in place, others
    /// are appended after `features`.
    pub extra_info: serde_json::Map<String, Value>,
}

/// A frame renderer: fills `rgb` (`width × height × 3` bytes, packed RGB24) with frame
/// `frame_idx` (from the episode's start) of camera `camera_idx` (index into
/// [`DatasetSpec::cameras`]).
pub type RenderFn<'a> = dyn Fn(usize, usize, &mut [u8]) + Sync + 'a;

/// One episode to write.
pub struct EpisodeData<'a> {
    /// The language instruction; equal strings share one task index (in order of first use).
    pub task: String,
    /// Seconds from the episode start, one per frame; written as given (jitter, repeats and
    /// all). Their count is the episode's frame count.
    pub timestamps: Vec<f64>,
    /// Per feature key, `frames × width` values row-major, cast to the feature's dtype (`as`
    /// casts: integers truncate toward zero and saturate).
    pub columns: Vec<(String, Vec<f64>)>,
    /// Renders the camera frames, called once per video frame, in order, per camera. The buffer
    /// is the writer's, zeroed before each call and sized for the camera, so its size always
    /// matches the encoder's.
    pub render: Box<RenderFn<'a>>,
    /// Video frames per camera: `None` writes as many as the table has frames; `Some(k)` writes
    /// `k` (a planted defect; with `k` above the frame count `render` is asked for frames past
    /// the table's end). `Some(0)` writes no frame: in v2.1 the episode's mp4 is missing (the
    /// metadata still points at it); in v3.0 its `from_timestamp` equals its `to_timestamp`
    /// (and a file whose episodes all have no frame is missing). The v3.0 video bounds follow
    /// the frames actually written, as LeRobot takes them from the encoded videos.
    pub video_frames: Option<usize>,
}

/// Where one episode went.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenEpisode {
    /// `episode_index` (position in the input).
    pub episode_index: u64,
    /// The data file holding its frames (under `root`).
    pub data_file: PathBuf,
    /// Its rows as the global `index` range `[from, to)`.
    pub row_range: (u64, u64),
    /// Per camera: key, video file, and the episode's `[from_timestamp, to_timestamp]` in it
    /// (v2.1: from 0).
    pub videos: Vec<(String, PathBuf, f64, f64)>,
}

/// Writes a LeRobot dataset under `root` (created if needed; nothing there is removed) and
/// says where each episode went. Episode `i` of `episodes` gets `episode_index` `i`.
pub fn write_dataset(
    root: &Path,
    spec: &DatasetSpec,
    episodes: Vec<EpisodeData<'_>>,
) -> Result<Vec<WrittenEpisode>, SampleError> {
    let plan = Plan::new(root, spec, &episodes)?;
    match spec.version {
        LeRobotVersion::V21 => write_v21(root, spec, &plan, &episodes),
        LeRobotVersion::V30 => write_v30(root, spec, &plan, &episodes),
    }
}

// ---------------------------------------------------------------------------------------------
// Input checks and the plan

/// A feature dtype.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dt {
    F32,
    F64,
    I64,
    I32,
}

impl Dt {
    fn parse(s: &str) -> Option<Dt> {
        match s {
            "float32" => Some(Dt::F32),
            "float64" => Some(Dt::F64),
            "int64" => Some(Dt::I64),
            "int32" => Some(Dt::I32),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Dt::F32 => "float32",
            Dt::F64 => "float64",
            Dt::I64 => "int64",
            Dt::I32 => "int32",
        }
    }

    fn arrow(self) -> DataType {
        match self {
            Dt::F32 => DataType::Float32,
            Dt::F64 => DataType::Float64,
            Dt::I64 => DataType::Int64,
            Dt::I32 => DataType::Int32,
        }
    }

    /// The value as stored, back as f64 (what statistics are computed on).
    fn stored(self, v: f64) -> f64 {
        match self {
            Dt::F32 => v as f32 as f64,
            Dt::F64 => v,
            Dt::I64 => v as i64 as f64,
            Dt::I32 => v as i32 as f64,
        }
    }

    fn stat_kind(self) -> StatKind {
        match self {
            Dt::F32 => StatKind::Float { f32: true },
            Dt::F64 => StatKind::Float { f32: false },
            Dt::I64 | Dt::I32 => StatKind::Int,
        }
    }

    /// An Arrow array of `values` in this dtype.
    fn array(self, values: impl Iterator<Item = f64>) -> ArrayRef {
        match self {
            Dt::F32 => Arc::new(Float32Array::from_iter_values(values.map(|v| v as f32))),
            Dt::F64 => Arc::new(Float64Array::from_iter_values(values)),
            Dt::I64 => Arc::new(Int64Array::from_iter_values(values.map(|v| v as i64))),
            Dt::I32 => Arc::new(Int32Array::from_iter_values(values.map(|v| v as i32))),
        }
    }
}

/// Everything derived from the inputs before writing.
struct Plan {
    /// Per feature, its dtype.
    dts: Vec<Dt>,
    /// Distinct tasks, in order of first use.
    tasks: Vec<String>,
    /// Per episode: its task index.
    ep_task: Vec<usize>,
    /// Per episode: its first global index.
    ep_from: Vec<u64>,
    /// Per episode: table frames.
    ep_len: Vec<usize>,
    /// Per episode: video frames per camera.
    ep_vframes: Vec<usize>,
    /// Per episode, per feature: the position of its column in `EpisodeData::columns`.
    ep_cols: Vec<Vec<usize>>,
    /// Total table frames.
    total_frames: u64,
}

fn invalid(path: impl Into<PathBuf>, message: String) -> SampleError {
    SampleError::new(path, SampleErrorKind::Invalid(message))
}

impl Plan {
    fn new(
        root: &Path,
        spec: &DatasetSpec,
        episodes: &[EpisodeData<'_>],
    ) -> Result<Plan, SampleError> {
        let dts = check_spec(root, spec)?;
        let mut tasks: Vec<String> = Vec::new();
        let mut plan = Plan {
            dts,
            tasks: Vec::new(),
            ep_task: Vec::with_capacity(episodes.len()),
            ep_from: Vec::with_capacity(episodes.len()),
            ep_len: Vec::with_capacity(episodes.len()),
            ep_vframes: Vec::with_capacity(episodes.len()),
            ep_cols: Vec::with_capacity(episodes.len()),
            total_frames: 0,
        };
        for (e, ep) in episodes.iter().enumerate() {
            let file = match spec.version {
                LeRobotVersion::V21 => root.join(v21_data_rel(e as u64, spec.chunks_size)),
                LeRobotVersion::V30 => {
                    let (c, f) = v30_file(e / spec.episodes_per_file, spec.chunks_size);
                    root.join(v30_data_rel(c, f))
                }
            };
            let n = ep.timestamps.len();
            if n == 0 {
                return Err(invalid(
                    &file,
                    format!("episode {e}: no frames (LeRobot cannot hold an empty episode)"),
                ));
            }
            let cols = episode_columns(spec, e, ep, n, &file)?;
            let task = match tasks.iter().position(|t| *t == ep.task) {
                Some(t) => t,
                None => {
                    tasks.push(ep.task.clone());
                    tasks.len() - 1
                }
            };
            plan.ep_task.push(task);
            plan.ep_from.push(plan.total_frames);
            plan.ep_len.push(n);
            plan.ep_vframes.push(ep.video_frames.unwrap_or(n));
            plan.ep_cols.push(cols);
            plan.total_frames += n as u64;
        }
        plan.tasks = tasks;
        Ok(plan)
    }
}

/// Checks the dataset spec (rates, feature dtypes and widths, unique keys, camera encoders)
/// and returns each feature's dtype.
fn check_spec(root: &Path, spec: &DatasetSpec) -> Result<Vec<Dt>, SampleError> {
    let info = root.join("meta/info.json");
    if spec.fps == 0 {
        return Err(invalid(&info, "fps must be positive".into()));
    }
    if spec.chunks_size == 0 {
        return Err(invalid(&info, "chunks_size must be positive".into()));
    }
    if spec.version == LeRobotVersion::V30 && spec.episodes_per_file == 0 {
        return Err(invalid(&info, "episodes_per_file must be positive".into()));
    }
    let mut seen = std::collections::BTreeSet::new();
    for key in DEFAULT_COLUMNS {
        seen.insert(key.to_string());
    }
    let mut dts = Vec::with_capacity(spec.features.len());
    for f in &spec.features {
        let dt = Dt::parse(&f.dtype).ok_or_else(|| {
            invalid(
                &info,
                format!(
                    "feature '{}': dtype '{}' is not float32, float64, int64 or int32",
                    f.key, f.dtype
                ),
            )
        })?;
        if f.width == 0 || f.width > i32::MAX as usize {
            return Err(invalid(
                &info,
                format!("feature '{}': width {} is not usable", f.key, f.width),
            ));
        }
        if f.key.is_empty() || !seen.insert(f.key.clone()) {
            return Err(invalid(
                &info,
                format!(
                    "feature '{}': empty or used twice (or a default column)",
                    f.key
                ),
            ));
        }
        dts.push(dt);
    }
    for (ci, c) in spec.cameras.iter().enumerate() {
        if c.key.is_empty() || c.key.contains(['/', '\\']) || !seen.insert(c.key.clone()) {
            return Err(invalid(
                &info,
                format!(
                    "camera '{}': empty, holds a path separator, or used twice",
                    c.key
                ),
            ));
        }
        let cfg = encode_config(spec, ci);
        if let Err(m) = cfg.validate() {
            return Err(invalid(&info, format!("camera '{}': {m}", c.key)));
        }
        if !c.codec.available() {
            return Err(SampleError::new(
                &info,
                SampleErrorKind::Media(format!(
                    "camera '{}': no {} encoder in the system ffmpeg",
                    c.key,
                    c.codec.codec_name()
                )),
            ));
        }
    }
    Ok(dts)
}

/// The position in `ep.columns` of each declared feature's column, each present once with
/// `n` frames of its width, and no undeclared column.
fn episode_columns(
    spec: &DatasetSpec,
    e: usize,
    ep: &EpisodeData<'_>,
    n: usize,
    file: &Path,
) -> Result<Vec<usize>, SampleError> {
    let mut cols = Vec::with_capacity(spec.features.len());
    for f in &spec.features {
        let mut found = ep
            .columns
            .iter()
            .enumerate()
            .filter(|(_, (k, _))| *k == f.key);
        let (pos, (_, values)) = found.next().ok_or_else(|| {
            invalid(
                file,
                format!("episode {e}: feature '{}' has no column", f.key),
            )
        })?;
        if found.next().is_some() {
            return Err(invalid(
                file,
                format!("episode {e}: feature '{}' is given twice", f.key),
            ));
        }
        let want = n.checked_mul(f.width);
        if want != Some(values.len()) {
            return Err(invalid(
                file,
                format!(
                    "episode {e}: column '{}' holds {} values, expected {n} frames × width {} = {}",
                    f.key,
                    values.len(),
                    f.width,
                    want.map_or_else(|| "overflow".to_string(), |w| w.to_string())
                ),
            ));
        }
        cols.push(pos);
    }
    if let Some((k, _)) = ep
        .columns
        .iter()
        .find(|(k, _)| !spec.features.iter().any(|f| f.key == *k))
    {
        return Err(invalid(
            file,
            format!("episode {e}: column '{k}' is not a declared feature"),
        ));
    }
    Ok(cols)
}

// ---------------------------------------------------------------------------------------------
// Paths

fn v21_data_rel(episode: u64, chunks_size: u32) -> String {
    format!(
        "data/chunk-{:03}/episode_{episode:06}.parquet",
        episode / chunks_size as u64
    )
}

fn v21_video_rel(episode: u64, chunks_size: u32, key: &str) -> String {
    format!(
        "videos/chunk-{:03}/{key}/episode_{episode:06}.mp4",
        episode / chunks_size as u64
    )
}

/// The (chunk_index, file_index) of the `k`-th v3.0 file: files fill a chunk, then the next.
fn v30_file(k: usize, chunks_size: u32) -> (u64, u64) {
    let k = k as u64;
    (k / chunks_size as u64, k % chunks_size as u64)
}

fn v30_data_rel(chunk: u64, file: u64) -> String {
    format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
}

fn v30_video_rel(key: &str, chunk: u64, file: u64) -> String {
    format!("videos/{key}/chunk-{chunk:03}/file-{file:03}.mp4")
}

fn create_parent(path: &Path) -> Result<(), SampleError> {
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(|e| SampleError::new(dir, e))?;
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (`wamdata_manifests::store::write_local_file`).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SampleError> {
    wamdata_manifests::store::write_local_file(path, bytes, false).map_err(|e| match e.kind {
        wamdata_manifests::store::StoreErrorKind::Io { source, .. } => {
            SampleError::new(path, source)
        }
        other => SampleError::new(path, std::io::Error::other(other.to_string())),
    })
}

// ---------------------------------------------------------------------------------------------
// JSON as Python writes it

/// A JSON value with its key order kept.
#[derive(Debug, Clone, PartialEq)]
enum J {
    Null,
    Bool(bool),
    Int(i64),
    Num(f64),
    Str(String),
    Arr(Vec<J>),
    Obj(Vec<(String, J)>),
}

impl J {
    fn obj<K: Into<String>>(pairs: impl IntoIterator<Item = (K, J)>) -> J {
        J::Obj(pairs.into_iter().map(|(k, v)| (k.into(), v)).collect())
    }

    fn s(s: &str) -> J {
        J::Str(s.to_string())
    }

    fn from_value(v: &Value) -> J {
        match v {
            Value::Null => J::Null,
            Value::Bool(b) => J::Bool(*b),
            Value::Number(n) => match n.as_i64() {
                Some(i) => J::Int(i),
                None => J::Num(n.as_f64().unwrap_or(f64::NAN)),
            },
            Value::String(s) => J::Str(s.clone()),
            Value::Array(a) => J::Arr(a.iter().map(J::from_value).collect()),
            Value::Object(m) => J::Obj(
                m.iter()
                    .map(|(k, v)| (k.clone(), J::from_value(v)))
                    .collect(),
            ),
        }
    }

    /// `json.dumps(v)`: one line, `", "` and `": "` separators.
    fn compact(&self) -> String {
        let mut out = String::new();
        self.write(&mut out, None, 0);
        out
    }

    /// `json.dump(v, indent=4)`.
    fn pretty(&self) -> String {
        let mut out = String::new();
        self.write(&mut out, Some(4), 0);
        out
    }

    fn write(&self, out: &mut String, indent: Option<usize>, level: usize) {
        let newline = |out: &mut String, level: usize| {
            if let Some(n) = indent {
                out.push('\n');
                out.extend(std::iter::repeat_n(' ', n * level));
            }
        };
        let sep = if indent.is_some() { "," } else { ", " };
        match self {
            J::Null => out.push_str("null"),
            J::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
            J::Int(i) => out.push_str(&i.to_string()),
            J::Num(f) => out.push_str(&py_float(*f)),
            J::Str(s) => out.push_str(&Value::String(s.clone()).to_string()),
            J::Arr(items) if items.is_empty() => out.push_str("[]"),
            J::Obj(items) if items.is_empty() => out.push_str("{}"),
            J::Arr(items) => {
                out.push('[');
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        out.push_str(sep);
                    }
                    newline(out, level + 1);
                    v.write(out, indent, level + 1);
                }
                newline(out, level);
                out.push(']');
            }
            J::Obj(items) => {
                out.push('{');
                for (i, (k, v)) in items.iter().enumerate() {
                    if i > 0 {
                        out.push_str(sep);
                    }
                    newline(out, level + 1);
                    out.push_str(&Value::String(k.clone()).to_string());
                    out.push_str(": ");
                    v.write(out, indent, level + 1);
                }
                newline(out, level);
                out.push('}');
            }
        }
    }
}

/// A float as Python's `repr` writes it: shortest round trip, fixed notation for decimal
/// exponents in [-4, 16), else `d.ddde±XX`; `NaN`, `Infinity`, `-Infinity` as `json.dumps`.
fn py_float(f: f64) -> String {
    if f.is_nan() {
        return "NaN".into();
    }
    if f.is_infinite() {
        return if f > 0.0 { "Infinity" } else { "-Infinity" }.into();
    }
    // Rust's `{:e}` gives the shortest round-trip digits: "-1.2345e-7".
    let sci = format!("{f:e}");
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let (sign, mantissa) = match mantissa.strip_prefix('-') {
        Some(m) => ("-", m),
        None => ("", mantissa),
    };
    let digits: String = mantissa.chars().filter(|c| *c != '.').collect();
    let decpt = exp + 1; // digits[..decpt] is the integer part
    let mut out = sign.to_string();
    if (-4 < decpt) && (decpt <= 16) {
        if decpt <= 0 {
            out.push_str("0.");
            out.extend(std::iter::repeat_n('0', (-decpt) as usize));
            out.push_str(&digits);
        } else if decpt as usize >= digits.len() {
            out.push_str(&digits);
            out.extend(std::iter::repeat_n('0', decpt as usize - digits.len()));
            out.push_str(".0");
        } else {
            out.push_str(&digits[..decpt as usize]);
            out.push('.');
            out.push_str(&digits[decpt as usize..]);
        }
    } else {
        out.push_str(&digits[..1]);
        if digits.len() > 1 {
            out.push('.');
            out.push_str(&digits[1..]);
        }
        let e = decpt - 1;
        out.push_str(&format!("e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs()));
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Statistics

#[derive(Debug, Clone, Copy, PartialEq)]
enum StatKind {
    /// Float values; `f32`: the mean, std and quantiles are rounded to float32.
    Float { f32: bool },
    /// Integer values: min and max are integers.
    Int,
    /// Camera frames: per channel, in [0, 1], shape [3, 1, 1].
    Image,
}

/// One feature's statistics, per component.
#[derive(Debug, Clone, PartialEq)]
struct FeatStats {
    kind: StatKind,
    min: Vec<f64>,
    max: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
    count: u64,
    /// Per entry of [`QUANTILES`], per component.
    q: Vec<Vec<f64>>,
}

/// numpy's default (linear) quantile of sorted values.
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let frac = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

/// Statistics of `values` (`n × width`, row-major, already as stored).
fn numeric_stats(values: &[f64], width: usize, kind: StatKind) -> FeatStats {
    let n = values.len() / width.max(1);
    let mut s = FeatStats {
        kind,
        min: Vec::with_capacity(width),
        max: Vec::with_capacity(width),
        mean: Vec::with_capacity(width),
        std: Vec::with_capacity(width),
        count: n as u64,
        q: vec![Vec::with_capacity(width); QUANTILES.len()],
    };
    let round = |v: f64| match kind {
        StatKind::Float { f32: true } => v as f32 as f64,
        _ => v,
    };
    for c in 0..width {
        let mut col: Vec<f64> = values.iter().skip(c).step_by(width).copied().collect();
        if col.is_empty() || col.iter().any(|v| v.is_nan()) {
            for v in [&mut s.min, &mut s.max, &mut s.mean, &mut s.std] {
                v.push(f64::NAN);
            }
            s.q.iter_mut().for_each(|q| q.push(f64::NAN));
            continue;
        }
        col.sort_by(f64::total_cmp);
        let mean = col.iter().sum::<f64>() / n as f64;
        let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
        s.min.push(col[0]);
        s.max.push(col[n - 1]);
        s.mean.push(round(mean));
        s.std.push(round(var.sqrt()));
        for (qi, (_, q)) in QUANTILES.iter().enumerate() {
            s.q[qi].push(round(quantile_sorted(&col, *q)));
        }
    }
    s
}

/// Per-channel histograms of the sampled frames of one camera.
#[derive(Debug, Clone, PartialEq)]
struct ImageHist {
    counts: Vec<[u64; 256]>,
    frames: u64,
}

impl ImageHist {
    fn new() -> ImageHist {
        ImageHist {
            counts: vec![[0; 256]; 3],
            frames: 0,
        }
    }

    fn add(&mut self, rgb: &[u8]) {
        for px in rgb.chunks_exact(3) {
            for ch in 0..3 {
                self.counts[ch][px[ch] as usize] += 1;
            }
        }
        self.frames += 1;
    }

    fn merge(&mut self, other: &ImageHist) {
        for ch in 0..3 {
            for b in 0..256 {
                self.counts[ch][b] += other.counts[ch][b];
            }
        }
        self.frames += other.frames;
    }

    /// Exact statistics of the pixel values / 255.
    fn stats(&self) -> FeatStats {
        let mut s = FeatStats {
            kind: StatKind::Image,
            min: vec![],
            max: vec![],
            mean: vec![],
            std: vec![],
            count: self.frames,
            q: vec![vec![]; QUANTILES.len()],
        };
        for hist in &self.counts {
            let total: u64 = hist.iter().sum();
            if total == 0 {
                for v in [&mut s.min, &mut s.max, &mut s.mean, &mut s.std] {
                    v.push(f64::NAN);
                }
                s.q.iter_mut().for_each(|q| q.push(f64::NAN));
                continue;
            }
            let lo = hist.iter().position(|c| *c > 0).unwrap_or(0);
            let hi = hist.iter().rposition(|c| *c > 0).unwrap_or(255);
            let sum: u64 = hist.iter().enumerate().map(|(b, c)| b as u64 * c).sum();
            let mean = sum as f64 / total as f64;
            let var = hist
                .iter()
                .enumerate()
                .map(|(b, c)| (b as f64 - mean) * (b as f64 - mean) * *c as f64)
                .sum::<f64>()
                / total as f64;
            // The value at sorted position k.
            let at = |k: u64| {
                let mut seen = 0u64;
                for (b, c) in hist.iter().enumerate() {
                    seen += c;
                    if seen > k {
                        return b as f64;
                    }
                }
                hi as f64
            };
            s.min.push(lo as f64 / 255.0);
            s.max.push(hi as f64 / 255.0);
            s.mean.push(mean / 255.0);
            s.std.push(var.sqrt() / 255.0);
            for (qi, (_, q)) in QUANTILES.iter().enumerate() {
                let pos = q * (total - 1) as f64;
                let k = pos.floor() as u64;
                let frac = pos - k as f64;
                let (a, b) = (at(k), at((k + 1).min(total - 1)));
                s.q[qi].push((a + (b - a) * frac) / 255.0);
            }
        }
        s
    }
}

/// How many frames LeRobot samples for image statistics (`estimate_num_samples`).
fn image_sample_count(n: usize) -> usize {
    let min = n.min(100);
    let pow = (n as f64).powf(0.75) as usize;
    min.max(pow.min(10_000))
}

/// How often each frame of `n` is sampled: `round(linspace(0, n - 1, k))` (ties to even).
fn image_sample_weights(n: usize) -> Vec<u32> {
    let mut w = vec![0u32; n];
    let k = image_sample_count(n);
    if n == 0 || k == 0 {
        return w;
    }
    if k == 1 {
        w[0] += 1;
        return w;
    }
    let step = (n - 1) as f64 / (k - 1) as f64;
    for i in 0..k {
        let x = if i == k - 1 {
            (n - 1) as f64
        } else {
            i as f64 * step
        };
        let idx = (x.round_ties_even() as usize).min(n - 1);
        w[idx] += 1;
    }
    w
}

/// The statistics of every feature of one episode (or the whole dataset), in `info.json`
/// order: features, cameras, then the default columns.
fn episode_stats(
    spec: &DatasetSpec,
    plan: &Plan,
    eps: &[(usize, &EpisodeData<'_>)],
    images: &[ImageHist],
) -> Vec<(String, FeatStats)> {
    let mut out = Vec::new();
    for (fi, f) in spec.features.iter().enumerate() {
        let dt = plan.dts[fi];
        let mut values = Vec::new();
        for (e, ep) in eps {
            let col = &ep.columns[plan.ep_cols[*e][fi]].1;
            values.extend(col.iter().map(|v| dt.stored(*v)));
        }
        out.push((
            f.key.clone(),
            numeric_stats(&values, f.width, dt.stat_kind()),
        ));
    }
    for (c, cam) in spec.cameras.iter().enumerate() {
        out.push((cam.key.clone(), images[c].stats()));
    }
    let ts: Vec<f64> = eps
        .iter()
        .flat_map(|(_, ep)| ep.timestamps.iter().copied())
        .collect();
    let ts_kind = StatKind::Float { f32: false };
    out.push(("timestamp".into(), numeric_stats(&ts, 1, ts_kind)));
    for name in &DEFAULT_COLUMNS[1..] {
        // (episode, frame) → the column's value.
        let value = |e: usize, i: usize| match *name {
            "frame_index" => i as f64,
            "episode_index" => e as f64,
            "index" => (plan.ep_from[e] + i as u64) as f64,
            _ => plan.ep_task[e] as f64,
        };
        let values: Vec<f64> = eps
            .iter()
            .flat_map(|(e, _)| (0..plan.ep_len[*e]).map(move |i| (*e, i)))
            .map(|(e, i)| value(e, i))
            .collect();
        out.push(((*name).into(), numeric_stats(&values, 1, StatKind::Int)));
    }
    out
}

fn stat_values(s: &FeatStats, name: &str) -> J {
    let v: &[f64] = match name {
        "min" => &s.min,
        "max" => &s.max,
        "mean" => &s.mean,
        "std" => &s.std,
        "count" => return J::Arr(vec![J::Int(s.count as i64)]),
        q => {
            let qi = QUANTILES.iter().position(|(n, _)| *n == q).unwrap_or(0);
            &s.q[qi]
        }
    };
    let int = s.kind == StatKind::Int && matches!(name, "min" | "max");
    J::Arr(
        v.iter()
            .map(|x| match s.kind {
                StatKind::Image => J::Arr(vec![J::Arr(vec![J::Num(*x)])]),
                _ if int && x.is_finite() => J::Int(*x as i64),
                _ => J::Num(*x),
            })
            .collect(),
    )
}

/// The names of the statistics written: v2.1 without quantiles, v3.0 with.
fn stat_names(quantiles: bool) -> Vec<&'static str> {
    let mut names = vec!["min", "max", "mean", "std", "count"];
    if quantiles {
        names.extend(QUANTILES.iter().map(|(n, _)| *n));
    }
    names
}

fn stats_json(stats: &[(String, FeatStats)], quantiles: bool) -> J {
    J::obj(stats.iter().map(|(k, s)| {
        (
            k.clone(),
            J::obj(
                stat_names(quantiles)
                    .into_iter()
                    .map(|n| (n, stat_values(s, n))),
            ),
        )
    }))
}

// ---------------------------------------------------------------------------------------------
// info.json and the frame tables

fn info_json(spec: &DatasetSpec, plan: &Plan, n_episodes: usize) -> J {
    let v30 = spec.version == LeRobotVersion::V30;
    let fps = J::Int(spec.fps as i64);
    let mut features = Vec::new();
    let scalar = |dtype: &str| {
        let mut f = vec![
            ("dtype", J::s(dtype)),
            ("shape", J::Arr(vec![J::Int(1)])),
            ("names", J::Null),
        ];
        if v30 {
            f.push(("fps", fps.clone()));
        }
        J::obj(f)
    };
    for (fi, f) in spec.features.iter().enumerate() {
        let mut pairs = vec![
            ("dtype", J::s(plan.dts[fi].name())),
            ("shape", J::Arr(vec![J::Int(f.width as i64)])),
            ("names", J::from_value(&f.names)),
        ];
        if v30 {
            pairs.push(("fps", fps.clone()));
        }
        features.push((f.key.clone(), J::obj(pairs)));
    }
    for c in &spec.cameras {
        let info = J::obj([
            ("video.height", J::Int(c.height as i64)),
            ("video.width", J::Int(c.width as i64)),
            ("video.codec", J::s(c.codec.codec_name())),
            ("video.pix_fmt", J::s("yuv420p")),
            ("video.is_depth_map", J::Bool(false)),
            ("video.fps", fps.clone()),
            ("video.channels", J::Int(3)),
            ("has_audio", J::Bool(false)),
        ]);
        let shape = [c.height as i64, c.width as i64, 3].map(J::Int).to_vec();
        features.push((
            c.key.clone(),
            J::obj([
                ("dtype", J::s("video")),
                ("shape", J::Arr(shape)),
                (
                    "names",
                    J::Arr(["height", "width", "channels"].map(J::s).to_vec()),
                ),
                ("info", info),
            ]),
        ));
    }
    let ts = if spec.timestamp_f64 {
        "float64"
    } else {
        "float32"
    };
    features.push(("timestamp".into(), scalar(ts)));
    for k in &DEFAULT_COLUMNS[1..] {
        features.push(((*k).into(), scalar("int64")));
    }

    let n = n_episodes as u64;
    let has_video = !spec.cameras.is_empty();
    let mut pairs: Vec<(String, J)> = Vec::new();
    let mut push = |k: &str, v: J| pairs.push((k.to_string(), v));
    push("codebase_version", J::s(if v30 { "v3.0" } else { "v2.1" }));
    push(
        "robot_type",
        spec.robot_type.as_deref().map_or(J::Null, J::s),
    );
    push("total_episodes", J::Int(n as i64));
    push("total_frames", J::Int(plan.total_frames as i64));
    push("total_tasks", J::Int(plan.tasks.len() as i64));
    if !v30 {
        push(
            "total_videos",
            J::Int((n * spec.cameras.len() as u64) as i64),
        );
        push(
            "total_chunks",
            J::Int(n.div_ceil(spec.chunks_size as u64) as i64),
        );
    }
    push("chunks_size", J::Int(spec.chunks_size as i64));
    if v30 {
        push(
            "data_files_size_in_mb",
            J::Int(DATA_FILES_SIZE_IN_MB as i64),
        );
        push(
            "video_files_size_in_mb",
            J::Int(VIDEO_FILES_SIZE_IN_MB as i64),
        );
    }
    push("fps", fps.clone());
    push("splits", J::obj([("train", J::Str(format!("0:{n}")))]));
    if v30 {
        push(
            "data_path",
            J::s("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"),
        );
        push(
            "video_path",
            if has_video {
                J::s("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4")
            } else {
                J::Null
            },
        );
    } else {
        push(
            "data_path",
            J::s("data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"),
        );
        push(
            "video_path",
            if has_video {
                J::s("videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
            } else {
                J::Null
            },
        );
    }
    push("features", J::Obj(features));
    for (k, v) in &spec.extra_info {
        let v = J::from_value(v);
        match pairs.iter_mut().find(|(key, _)| key == k) {
            Some(slot) => slot.1 = v,
            None => pairs.push((k.clone(), v)),
        }
    }
    J::Obj(pairs)
}

/// The HF `datasets` feature JSON of one column.
fn hf_value(dtype: &str) -> J {
    J::obj([("dtype", J::s(dtype)), ("_type", J::s("Value"))])
}

fn hf_sequence(feature: J, length: Option<usize>, v30: bool) -> J {
    let mut pairs = vec![("feature", feature)];
    if let Some(l) = length {
        pairs.push(("length", J::Int(l as i64)));
    }
    pairs.push(("_type", J::s(if v30 { "List" } else { "Sequence" })));
    J::obj(pairs)
}

fn hf_metadata(features: Vec<(String, J)>) -> String {
    J::obj([("info", J::obj([("features", J::Obj(features))]))]).compact()
}

fn element(dt: DataType) -> Arc<Field> {
    Arc::new(Field::new("element", dt, true))
}

/// The frame table schema, with its `huggingface` metadata.
fn data_schema(spec: &DatasetSpec, plan: &Plan) -> SchemaRef {
    let v30 = spec.version == LeRobotVersion::V30;
    let mut fields = Vec::new();
    let mut hf = Vec::new();
    for (fi, f) in spec.features.iter().enumerate() {
        let dt = plan.dts[fi];
        if f.width == 1 {
            fields.push(Field::new(&f.key, dt.arrow(), true));
            hf.push((f.key.clone(), hf_value(dt.name())));
        } else {
            fields.push(Field::new(
                &f.key,
                DataType::FixedSizeList(element(dt.arrow()), f.width as i32),
                true,
            ));
            hf.push((
                f.key.clone(),
                hf_sequence(hf_value(dt.name()), Some(f.width), v30),
            ));
        }
    }
    let (ts_dt, ts_name) = if spec.timestamp_f64 {
        (DataType::Float64, "float64")
    } else {
        (DataType::Float32, "float32")
    };
    fields.push(Field::new("timestamp", ts_dt, true));
    hf.push(("timestamp".into(), hf_value(ts_name)));
    for k in &DEFAULT_COLUMNS[1..] {
        fields.push(Field::new(*k, DataType::Int64, true));
        hf.push(((*k).into(), hf_value("int64")));
    }
    Arc::new(Schema::new_with_metadata(
        fields,
        [("huggingface".to_string(), hf_metadata(hf))],
    ))
}

fn parquet_error(path: &Path, e: impl std::fmt::Display) -> SampleError {
    SampleError::new(path, SampleErrorKind::Parquet(e.to_string()))
}

/// One episode's frame table.
fn episode_batch(
    schema: &SchemaRef,
    spec: &DatasetSpec,
    plan: &Plan,
    e: usize,
    ep: &EpisodeData<'_>,
    path: &Path,
) -> Result<RecordBatch, SampleError> {
    let n = plan.ep_len[e];
    let mut columns: Vec<ArrayRef> = Vec::new();
    for (fi, f) in spec.features.iter().enumerate() {
        let dt = plan.dts[fi];
        let values = dt.array(ep.columns[plan.ep_cols[e][fi]].1.iter().copied());
        if f.width == 1 {
            columns.push(values);
        } else {
            let list =
                FixedSizeListArray::try_new(element(dt.arrow()), f.width as i32, values, None)
                    .map_err(|err| {
                        parquet_error(path, format!("episode {e}: feature '{}': {err}", f.key))
                    })?;
            columns.push(Arc::new(list));
        }
    }
    columns.push(if spec.timestamp_f64 {
        Arc::new(Float64Array::from(ep.timestamps.clone()))
    } else {
        Arc::new(Float32Array::from_iter_values(
            ep.timestamps.iter().map(|t| *t as f32),
        ))
    });
    let from = plan.ep_from[e] as i64;
    columns.push(Arc::new(Int64Array::from_iter_values(0..n as i64)));
    columns.push(Arc::new(Int64Array::from_iter_values(std::iter::repeat_n(
        e as i64, n,
    ))));
    columns.push(Arc::new(Int64Array::from_iter_values(
        from..from + n as i64,
    )));
    columns.push(Arc::new(Int64Array::from_iter_values(std::iter::repeat_n(
        plan.ep_task[e] as i64,
        n,
    ))));
    RecordBatch::try_new(schema.clone(), columns)
        .map_err(|err| parquet_error(path, format!("episode {e}: {err}")))
}

/// Writes `batches` as one Parquet file, one row group per batch, like pyarrow writes it
/// (Snappy, dictionary encoding, chunk statistics), the schema metadata also as plain
/// key-value metadata.
fn write_parquet(
    path: &Path,
    schema: &SchemaRef,
    batches: &[RecordBatch],
) -> Result<(), SampleError> {
    let kv = schema
        .metadata()
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_dictionary_enabled(true)
        .set_statistics_enabled(EnabledStatistics::Chunk)
        .set_key_value_metadata(Some(kv))
        .build();
    let mut buf = Vec::new();
    // The root group named `schema`, as pyarrow names it (arrow-rs says `arrow_schema`).
    let options = ArrowWriterOptions::new()
        .with_properties(props)
        .with_schema_root("schema".to_string());
    let mut w = ArrowWriter::try_new_with_options(&mut buf, schema.clone(), options)
        .map_err(|e| parquet_error(path, e))?;
    for b in batches {
        w.write(b).map_err(|e| parquet_error(path, e))?;
        w.flush().map_err(|e| parquet_error(path, e))?;
    }
    w.close().map_err(|e| parquet_error(path, e))?;
    write_atomic(path, &buf)
}

// ---------------------------------------------------------------------------------------------
// Video

/// The encoder settings of camera `cam`: the media defaults with LeRobot's GOP and CRF, and
/// SVT-AV1's fastest preset (the sample's pictures are small; encoding speed matters more).
fn encode_config(spec: &DatasetSpec, cam: usize) -> EncodeConfig {
    let c = &spec.cameras[cam];
    let mut cfg = EncodeConfig::new(c.codec, c.width, c.height, spec.fps);
    cfg.gop = VIDEO_GOP;
    cfg.crf = VIDEO_CRF;
    if c.codec == VideoCodec::Av1 {
        cfg.preset = "12".to_string();
    }
    cfg
}

/// Encodes, for camera `cam`, the frames of `segments` (input episode index and its episode)
/// one after another into `path`; returns per segment the histogram of its sampled frames.
/// With no frame at all, no file is written. (The writer itself writes under a temporary name
/// and renames when finished.)
fn encode_video(
    path: &Path,
    spec: &DatasetSpec,
    plan: &Plan,
    cam: usize,
    segments: &[(usize, &EpisodeData<'_>)],
) -> Result<Vec<ImageHist>, SampleError> {
    let c = &spec.cameras[cam];
    let media =
        |e: &dyn std::fmt::Display| SampleError::new(path, SampleErrorKind::Media(e.to_string()));
    let total: usize = segments.iter().map(|(e, _)| plan.ep_vframes[*e]).sum();
    if total == 0 {
        return Ok(vec![ImageHist::new(); segments.len()]);
    }
    let cfg = encode_config(spec, cam);
    create_parent(path)?;
    let mut writer = VideoWriter::create(path, &cfg).map_err(|e| media(&e))?;
    let mut rgb = vec![0u8; c.width as usize * c.height as usize * 3];
    let mut hists = Vec::with_capacity(segments.len());
    for (e, ep) in segments {
        let weights = image_sample_weights(plan.ep_vframes[*e]);
        let mut hist = ImageHist::new();
        for (f, w) in weights.iter().enumerate() {
            rgb.fill(0);
            (ep.render)(cam, f, &mut rgb);
            for _ in 0..*w {
                hist.add(&rgb);
            }
            writer.push_rgb(&rgb).map_err(|err| {
                media(&format!(
                    "episode {e}, camera '{}', frame {f}: {err}",
                    c.key
                ))
            })?;
        }
        hists.push(hist);
    }
    writer.finish().map_err(|e| media(&e))?;
    Ok(hists)
}

/// Runs `f` over `items` in parallel and returns the results in order, or the first error in
/// order (not the first to happen), so that what is reported does not depend on scheduling.
fn par_map<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R, SampleError> + Sync + Send,
) -> Result<Vec<R>, SampleError> {
    let results: Vec<Result<R, SampleError>> = items.par_iter().map(f).collect();
    results.into_iter().collect()
}

// ---------------------------------------------------------------------------------------------
// v2.1

fn write_v21(
    root: &Path,
    spec: &DatasetSpec,
    plan: &Plan,
    episodes: &[EpisodeData<'_>],
) -> Result<Vec<WrittenEpisode>, SampleError> {
    let schema = data_schema(spec, plan);
    let indexed: Vec<(usize, &EpisodeData<'_>)> = episodes.iter().enumerate().collect();
    let cams: Vec<usize> = (0..spec.cameras.len()).collect();
    let done = par_map(&indexed, |&(e, ep)| {
        let data_file = root.join(v21_data_rel(e as u64, spec.chunks_size));
        let batch = episode_batch(&schema, spec, plan, e, ep, &data_file)?;
        write_parquet(&data_file, &schema, &[batch])?;
        let videos = par_map(&cams, |&c| {
            let key = &spec.cameras[c].key;
            let path = root.join(v21_video_rel(e as u64, spec.chunks_size, key));
            let mut hist = encode_video(&path, spec, plan, c, &[(e, ep)])?;
            let to = plan.ep_vframes[e] as f64 / spec.fps as f64;
            Ok(((key.clone(), path, 0.0, to), hist.remove(0)))
        })?;
        let (videos, hists): (Vec<_>, Vec<_>) = videos.into_iter().unzip();
        let stats = episode_stats(spec, plan, &[(e, ep)], &hists);
        let line = J::obj([
            ("episode_index", J::Int(e as i64)),
            ("stats", stats_json(&stats, false)),
        ]);
        let written = WrittenEpisode {
            episode_index: e as u64,
            data_file,
            row_range: (plan.ep_from[e], plan.ep_from[e] + plan.ep_len[e] as u64),
            videos,
        };
        Ok((written, line))
    })?;

    let meta = root.join("meta");
    let lines = |items: Vec<J>| {
        items
            .into_iter()
            .map(|j| j.compact() + "\n")
            .collect::<String>()
    };
    let episodes_jsonl = lines(
        (0..episodes.len())
            .map(|e| {
                J::obj([
                    ("episode_index", J::Int(e as i64)),
                    ("tasks", J::Arr(vec![J::s(&plan.tasks[plan.ep_task[e]])])),
                    ("length", J::Int(plan.ep_len[e] as i64)),
                ])
            })
            .collect(),
    );
    let tasks_jsonl = lines(
        plan.tasks
            .iter()
            .enumerate()
            .map(|(t, task)| J::obj([("task_index", J::Int(t as i64)), ("task", J::s(task))]))
            .collect(),
    );
    let (written, stat_lines): (Vec<_>, Vec<_>) = done.into_iter().unzip();
    write_atomic(&meta.join("episodes.jsonl"), episodes_jsonl.as_bytes())?;
    write_atomic(&meta.join("tasks.jsonl"), tasks_jsonl.as_bytes())?;
    write_atomic(
        &meta.join("episodes_stats.jsonl"),
        lines(stat_lines).as_bytes(),
    )?;
    write_atomic(
        &meta.join("info.json"),
        info_json(spec, plan, episodes.len()).pretty().as_bytes(),
    )?;
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// v3.0

/// A column built from per-row lists: `list<element: child>`.
fn list_of(child: ArrayRef, lengths: impl IntoIterator<Item = usize>) -> ArrayRef {
    let offsets = OffsetBuffer::<i32>::from_lengths(lengths);
    Arc::new(ListArray::new(
        element(child.data_type().clone()),
        offsets,
        child,
        None,
    ))
}

/// A `stats/<feature>/<stat>` column over the episodes, with its HF feature JSON.
fn stat_column(stats: &[&FeatStats], name: &str) -> (ArrayRef, J) {
    let kind = stats
        .first()
        .map_or(StatKind::Float { f32: false }, |s| s.kind);
    if name == "count" {
        let child = Arc::new(Int64Array::from_iter_values(
            stats.iter().map(|s| s.count as i64),
        ));
        return (
            list_of(child, stats.iter().map(|_| 1)),
            hf_sequence(hf_value("int64"), None, true),
        );
    }
    let pick = |s: &FeatStats| -> Vec<f64> {
        match name {
            "min" => s.min.clone(),
            "max" => s.max.clone(),
            "mean" => s.mean.clone(),
            "std" => s.std.clone(),
            q => s.q[QUANTILES.iter().position(|(n, _)| *n == q).unwrap_or(0)].clone(),
        }
    };
    let rows: Vec<Vec<f64>> = stats.iter().map(|s| pick(s)).collect();
    let lengths = rows.iter().map(Vec::len).collect::<Vec<_>>();
    let flat = rows.into_iter().flatten();
    match kind {
        StatKind::Int if matches!(name, "min" | "max") => (
            list_of(
                Arc::new(Int64Array::from_iter_values(flat.map(|v| v as i64))),
                lengths,
            ),
            hf_sequence(hf_value("int64"), None, true),
        ),
        StatKind::Image => {
            // [3, 1, 1] per row: three lists of one list of one value.
            let values: ArrayRef = Arc::new(Float64Array::from_iter_values(flat));
            let total = values.len();
            let inner = list_of(values, std::iter::repeat_n(1, total));
            let middle = list_of(inner, std::iter::repeat_n(1, total));
            let hf = hf_sequence(
                hf_sequence(hf_sequence(hf_value("float64"), None, true), None, true),
                None,
                true,
            );
            (list_of(middle, lengths), hf)
        }
        _ => (
            list_of(Arc::new(Float64Array::from_iter_values(flat)), lengths),
            hf_sequence(hf_value("float64"), None, true),
        ),
    }
}

/// What one v3.0 file group produced.
struct GroupOut {
    chunk: u64,
    file: u64,
    /// Per camera, per episode of the group: (from, to) timestamps and the histogram.
    videos: Vec<Vec<(f64, f64, ImageHist)>>,
}

fn write_v30(
    root: &Path,
    spec: &DatasetSpec,
    plan: &Plan,
    episodes: &[EpisodeData<'_>],
) -> Result<Vec<WrittenEpisode>, SampleError> {
    let schema = data_schema(spec, plan);
    let indexed: Vec<(usize, &EpisodeData<'_>)> = episodes.iter().enumerate().collect();
    let groups: Vec<(usize, &[(usize, &EpisodeData<'_>)])> =
        indexed.chunks(spec.episodes_per_file).enumerate().collect();
    let cams: Vec<usize> = (0..spec.cameras.len()).collect();
    let fps = spec.fps as f64;
    let outs = par_map(&groups, |&(k, group)| {
        let (chunk, file) = v30_file(k, spec.chunks_size);
        let path = root.join(v30_data_rel(chunk, file));
        let batches = group
            .iter()
            .map(|&(e, ep)| episode_batch(&schema, spec, plan, e, ep, &path))
            .collect::<Result<Vec<_>, _>>()?;
        write_parquet(&path, &schema, &batches)?;
        let videos = par_map(&cams, |&c| {
            let vpath = root.join(v30_video_rel(&spec.cameras[c].key, chunk, file));
            let hists = encode_video(&vpath, spec, plan, c, group)?;
            let mut before = 0usize;
            Ok(group
                .iter()
                .zip(hists)
                .map(|(&(e, _), h)| {
                    let from = before as f64 / fps;
                    before += plan.ep_vframes[e];
                    (from, before as f64 / fps, h)
                })
                .collect())
        })?;
        Ok(GroupOut {
            chunk,
            file,
            videos,
        })
    })?;

    // Per episode: where it went and its statistics.
    let mut written = Vec::with_capacity(episodes.len());
    let mut ep_stats = Vec::with_capacity(episodes.len());
    let mut ep_files = Vec::with_capacity(episodes.len());
    let mut ep_video_ts: Vec<Vec<(f64, f64)>> = Vec::with_capacity(episodes.len());
    let mut all_hists = vec![ImageHist::new(); spec.cameras.len()];
    for ((_, group), out) in groups.iter().zip(&outs) {
        for (j, &(e, ep)) in group.iter().enumerate() {
            let hists: Vec<ImageHist> = out.videos.iter().map(|v| v[j].2.clone()).collect();
            for (c, h) in hists.iter().enumerate() {
                all_hists[c].merge(h);
            }
            ep_stats.push(episode_stats(spec, plan, &[(e, ep)], &hists));
            ep_files.push((out.chunk, out.file));
            ep_video_ts.push(out.videos.iter().map(|v| (v[j].0, v[j].1)).collect());
            written.push(WrittenEpisode {
                episode_index: e as u64,
                data_file: root.join(v30_data_rel(out.chunk, out.file)),
                row_range: (plan.ep_from[e], plan.ep_from[e] + plan.ep_len[e] as u64),
                videos: spec
                    .cameras
                    .iter()
                    .enumerate()
                    .map(|(c, cam)| {
                        let (from, to) = ep_video_ts[e][c];
                        (
                            cam.key.clone(),
                            root.join(v30_video_rel(&cam.key, out.chunk, out.file)),
                            from,
                            to,
                        )
                    })
                    .collect(),
            });
        }
    }

    let n = episodes.len();
    write_v30_episodes(root, spec, plan, &ep_files, &ep_video_ts, &ep_stats)?;
    write_v30_tasks(root, plan)?;

    // meta/stats.json over the whole dataset, then meta/info.json.
    let global = episode_stats(spec, plan, &indexed, &all_hists);
    write_atomic(
        &root.join("meta/stats.json"),
        stats_json(&global, true).pretty().as_bytes(),
    )?;
    write_atomic(
        &root.join("meta/info.json"),
        info_json(spec, plan, n).pretty().as_bytes(),
    )?;
    Ok(written)
}
/// `meta/episodes/chunk-000/file-000.parquet`: per episode its data and video files, its video
/// spans and its statistics.
fn write_v30_episodes(
    root: &Path,
    spec: &DatasetSpec,
    plan: &Plan,
    ep_files: &[(u64, u64)],
    ep_video_ts: &[Vec<(f64, f64)>],
    ep_stats: &[Vec<(String, FeatStats)>],
) -> Result<(), SampleError> {
    let n = ep_files.len();
    let int_col = |v: Vec<i64>| -> ArrayRef { Arc::new(Int64Array::from(v)) };
    let mut fields: Vec<Field> = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    let mut hf: Vec<(String, J)> = Vec::new();
    let mut add = |name: String, col: ArrayRef, hf_type: J| {
        fields.push(Field::new(&name, col.data_type().clone(), true));
        cols.push(col);
        hf.push((name, hf_type));
    };
    let int64 = || hf_value("int64");
    add(
        "episode_index".into(),
        int_col((0..n as i64).collect()),
        int64(),
    );
    let task_strings: ArrayRef = Arc::new(StringArray::from_iter_values(
        (0..n).map(|e| plan.tasks[plan.ep_task[e]].as_str()),
    ));
    add(
        "tasks".into(),
        list_of(task_strings, std::iter::repeat_n(1, n)),
        hf_sequence(hf_value("string"), None, true),
    );
    add(
        "length".into(),
        int_col(plan.ep_len.iter().map(|l| *l as i64).collect()),
        int64(),
    );
    add(
        "data/chunk_index".into(),
        int_col(ep_files.iter().map(|f| f.0 as i64).collect()),
        int64(),
    );
    add(
        "data/file_index".into(),
        int_col(ep_files.iter().map(|f| f.1 as i64).collect()),
        int64(),
    );
    add(
        "dataset_from_index".into(),
        int_col(plan.ep_from.iter().map(|f| *f as i64).collect()),
        int64(),
    );
    add(
        "dataset_to_index".into(),
        int_col(
            (0..n)
                .map(|e| (plan.ep_from[e] + plan.ep_len[e] as u64) as i64)
                .collect(),
        ),
        int64(),
    );
    for (c, cam) in spec.cameras.iter().enumerate() {
        let k = &cam.key;
        add(
            format!("videos/{k}/chunk_index"),
            int_col(ep_files.iter().map(|f| f.0 as i64).collect()),
            int64(),
        );
        add(
            format!("videos/{k}/file_index"),
            int_col(ep_files.iter().map(|f| f.1 as i64).collect()),
            int64(),
        );
        for (i, name) in ["from_timestamp", "to_timestamp"].into_iter().enumerate() {
            let v: Vec<f64> = ep_video_ts
                .iter()
                .map(|ts| if i == 0 { ts[c].0 } else { ts[c].1 })
                .collect();
            add(
                format!("videos/{k}/{name}"),
                Arc::new(Float64Array::from(v)),
                hf_value("float64"),
            );
        }
    }
    if n > 0 {
        for (fi, (key, _)) in ep_stats[0].iter().enumerate() {
            let per_ep: Vec<&FeatStats> = ep_stats.iter().map(|s| &s[fi].1).collect();
            for name in stat_names(true) {
                let (col, hf_type) = stat_column(&per_ep, name);
                add(format!("stats/{key}/{name}"), col, hf_type);
            }
        }
    }
    add(
        "meta/episodes/chunk_index".into(),
        int_col(vec![0; n]),
        int64(),
    );
    add(
        "meta/episodes/file_index".into(),
        int_col(vec![0; n]),
        int64(),
    );
    let ep_path = root.join("meta/episodes/chunk-000/file-000.parquet");
    let ep_schema = Arc::new(Schema::new_with_metadata(
        fields,
        [("huggingface".to_string(), hf_metadata(hf))],
    ));
    let batch =
        RecordBatch::try_new(ep_schema.clone(), cols).map_err(|e| parquet_error(&ep_path, e))?;
    write_parquet(&ep_path, &ep_schema, &[batch])?;
    Ok(())
}

/// `meta/tasks.parquet`, as pandas writes a frame indexed by the task strings.
fn write_v30_tasks(root: &Path, plan: &Plan) -> Result<(), SampleError> {
    let int_col = |v: Vec<i64>| -> ArrayRef { Arc::new(Int64Array::from(v)) };
    let tasks_path = root.join("meta/tasks.parquet");
    let pandas = J::obj([
        ("index_columns", J::Arr(vec![J::s("__index_level_0__")])),
        (
            "column_indexes",
            J::Arr(vec![J::obj([
                ("name", J::Null),
                ("field_name", J::Null),
                ("pandas_type", J::s("unicode")),
                ("numpy_type", J::s("object")),
                ("metadata", J::obj([("encoding", J::s("UTF-8"))])),
            ])]),
        ),
        (
            "columns",
            J::Arr(vec![
                J::obj([
                    ("name", J::s("task_index")),
                    ("field_name", J::s("task_index")),
                    ("pandas_type", J::s("int64")),
                    ("numpy_type", J::s("int64")),
                    ("metadata", J::Null),
                ]),
                J::obj([
                    ("name", J::Null),
                    ("field_name", J::s("__index_level_0__")),
                    ("pandas_type", J::s("unicode")),
                    ("numpy_type", J::s("object")),
                    ("metadata", J::Null),
                ]),
            ]),
        ),
        (
            "creator",
            J::obj([("library", J::s("pyarrow")), ("version", J::s("21.0.0"))]),
        ),
        ("pandas_version", J::s("2.3.1")),
    ]);
    let tasks_schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("__index_level_0__", DataType::Utf8, true),
        ],
        [("pandas".to_string(), pandas.compact())],
    ));
    let tasks_batch = RecordBatch::try_new(
        tasks_schema.clone(),
        vec![
            int_col((0..plan.tasks.len() as i64).collect()),
            Arc::new(StringArray::from_iter_values(plan.tasks.iter())),
        ],
    )
    .map_err(|e| parquet_error(&tasks_path, e))?;
    write_parquet(&tasks_path, &tasks_schema, &[tasks_batch])?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_float_repr() {
        let cases = [
            (0.0, "0.0"),
            (-0.0, "-0.0"),
            (1.0, "1.0"),
            (239.0, "239.0"),
            (0.1, "0.1"),
            (0.03333333507180214, "0.03333333507180214"),
            (7.966666666666666, "7.966666666666666"),
            (0.0001, "0.0001"),
            (0.00001, "1e-05"),
            (1.5e-7, "1.5e-07"),
            (-2.5e-10, "-2.5e-10"),
            (1e15, "1000000000000000.0"),
            (1e16, "1e+16"),
            (1.2345e20, "1.2345e+20"),
            (1e100, "1e+100"),
            (123456.789, "123456.789"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "Infinity"),
            (f64::NEG_INFINITY, "-Infinity"),
        ];
        for (v, want) in cases {
            assert_eq!(py_float(v), want, "{v:e}");
        }
    }

    #[test]
    fn json_layouts_match_python() {
        let j = J::obj([
            ("a", J::Int(1)),
            ("b", J::Arr(vec![J::Num(0.5), J::Null])),
            ("c", J::obj::<&str>([])),
            ("d", J::s("é \"q\"")),
        ]);
        assert_eq!(
            j.compact(),
            r#"{"a": 1, "b": [0.5, null], "c": {}, "d": "é \"q\""}"#
        );
        assert_eq!(
            j.pretty(),
            "{\n    \"a\": 1,\n    \"b\": [\n        0.5,\n        null\n    ],\n    \"c\": {},\n    \"d\": \"é \\\"q\\\"\"\n}"
        );
    }

    #[test]
    fn numeric_stats_are_numpy_like() {
        // Two components, four frames.
        let v = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0];
        let s = numeric_stats(&v, 2, StatKind::Float { f32: false });
        assert_eq!(s.count, 4);
        assert_eq!(s.min, vec![1.0, 10.0]);
        assert_eq!(s.max, vec![4.0, 40.0]);
        assert_eq!(s.mean, vec![2.5, 25.0]);
        assert!((s.std[0] - 1.25f64.sqrt()).abs() < 1e-12);
        // np.quantile([1,2,3,4], 0.1) = 1.3; 0.5 → 2.5.
        assert!((s.q[1][0] - 1.3).abs() < 1e-12);
        assert_eq!(s.q[2][0], 2.5);
        let nan = numeric_stats(&[1.0, f64::NAN], 1, StatKind::Int);
        assert!(nan.min[0].is_nan() && nan.mean[0].is_nan());
        let j = stat_values(&numeric_stats(&[3.0, 5.0], 1, StatKind::Int), "min");
        assert_eq!(j, J::Arr(vec![J::Int(3)]));
    }

    #[test]
    fn image_stats_from_histograms() {
        let mut h = ImageHist::new();
        h.add(&[0, 255, 10, 255, 255, 20]);
        let s = h.stats();
        assert_eq!(s.count, 1);
        assert_eq!(s.min, vec![0.0, 1.0, 10.0 / 255.0]);
        assert_eq!(s.max, vec![1.0, 1.0, 20.0 / 255.0]);
        assert_eq!(s.mean[0], 0.5);
        assert_eq!(s.std[1], 0.0);
        assert!((s.q[2][2] - 15.0 / 255.0).abs() < 1e-12);
        let j = stat_values(&s, "mean");
        assert_eq!(j.compact(), "[[[0.5]], [[1.0]], [[0.058823529411764705]]]");
    }

    #[test]
    fn image_sampling_follows_lerobot() {
        assert_eq!(image_sample_count(479), 102);
        assert_eq!(image_sample_count(12), 12);
        assert_eq!(image_sample_count(150), 100);
        assert_eq!(image_sample_count(1), 1);
        assert_eq!(image_sample_weights(12), vec![1; 12]);
        let w = image_sample_weights(479);
        assert_eq!(w.iter().sum::<u32>(), 102);
        assert_eq!((w[0], w[478]), (1, 1));
    }

    fn spec(version: LeRobotVersion, cameras: Vec<CameraSpec>) -> DatasetSpec {
        DatasetSpec {
            version,
            robot_type: Some("test_bot".into()),
            fps: 30,
            chunks_size: 2,
            features: vec![
                FeatureSpec {
                    key: "observation.state".into(),
                    dtype: "float32".into(),
                    names: serde_json::json!({"motors": ["a", "b", "c"]}),
                    width: 3,
                },
                FeatureSpec {
                    key: "action".into(),
                    dtype: "float64".into(),
                    names: serde_json::json!(["g"]),
                    width: 1,
                },
                FeatureSpec {
                    key: "subtask_annotation".into(),
                    dtype: "int32".into(),
                    names: Value::Null,
                    width: 2,
                },
            ],
            cameras,
            episodes_per_file: 2,
            timestamp_f64: false,
            extra_info: serde_json::Map::new(),
        }
    }

    fn episode(e: usize, n: usize) -> EpisodeData<'static> {
        EpisodeData {
            task: format!("task {}", e % 2),
            timestamps: (0..n).map(|i| i as f64 / 30.0).collect(),
            columns: vec![
                (
                    "observation.state".into(),
                    (0..n * 3).map(|i| (i + e) as f64 * 0.1).collect(),
                ),
                (
                    "action".into(),
                    (0..n).map(|i| i as f64 - e as f64).collect(),
                ),
                (
                    "subtask_annotation".into(),
                    (0..n * 2).map(|i| (i % 5) as f64).collect(),
                ),
            ],
            render: Box::new(move |cam, f, rgb| {
                for (i, p) in rgb.iter_mut().enumerate() {
                    *p = ((i + f * 7 + cam * 50 + e * 13) % 256) as u8;
                }
            }),
            video_frames: None,
        }
    }

    /// Every file under `dir`, relative, with its bytes.
    fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
        let mut out = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for entry in fs::read_dir(&d).unwrap() {
                let p = entry.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.push((
                        p.strip_prefix(dir).unwrap().to_path_buf(),
                        fs::read(&p).unwrap(),
                    ));
                }
            }
        }
        out.sort();
        out
    }

    fn write_with_threads(
        threads: usize,
        version: LeRobotVersion,
        cams: bool,
    ) -> Vec<(PathBuf, Vec<u8>)> {
        let dir = tempfile::tempdir().unwrap();
        let cameras = if cams && VideoCodec::H264.available() {
            vec![CameraSpec {
                key: "observation.images.cam_high".into(),
                width: 32,
                height: 24,
                codec: VideoCodec::H264,
            }]
        } else {
            vec![]
        };
        let s = spec(version, cameras);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            write_dataset(dir.path(), &s, (0..5).map(|e| episode(e, 6 + e)).collect()).unwrap()
        });
        tree(dir.path())
    }

    #[test]
    fn output_does_not_depend_on_the_thread_count() {
        for version in [LeRobotVersion::V21, LeRobotVersion::V30] {
            let one = write_with_threads(1, version, true);
            let four = write_with_threads(4, version, true);
            assert!(!one.is_empty());
            assert!(
                one.iter()
                    .all(|(p, _)| !p.to_string_lossy().contains(".partial")),
                "temporary files left behind"
            );
            assert_eq!(
                one.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
                four.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>()
            );
            for ((p, a), (_, b)) in one.iter().zip(&four) {
                assert!(
                    a == b,
                    "{version:?}: {} differs between 1 and 4 threads",
                    p.display()
                );
            }
        }
    }

    #[test]
    fn v21_layout_and_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(LeRobotVersion::V21, vec![]);
        s.robot_type = None;
        s.timestamp_f64 = true;
        s.extra_info
            .insert("license".into(), serde_json::json!("apache-2.0"));
        s.extra_info.insert("fps".into(), serde_json::json!(30));
        let eps = (0..3).map(|e| episode(e, 4)).collect();
        let w = write_dataset(dir.path(), &s, eps).unwrap();
        assert_eq!(w.len(), 3);
        assert_eq!(
            w[2].data_file,
            dir.path().join("data/chunk-001/episode_000002.parquet")
        );
        assert_eq!(w[2].row_range, (8, 12));
        let info: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/info.json")).unwrap()).unwrap();
        assert_eq!(info["codebase_version"], "v2.1");
        assert_eq!(info["robot_type"], Value::Null);
        assert_eq!(info["total_chunks"], 2);
        assert_eq!(info["total_videos"], 0);
        assert_eq!(info["total_tasks"], 2);
        assert_eq!(info["video_path"], Value::Null);
        assert_eq!(info["license"], "apache-2.0");
        assert_eq!(info["features"]["timestamp"]["dtype"], "float64");
        assert_eq!(
            info["features"]["observation.state"]["names"]["motors"][2],
            "c"
        );
        let text = fs::read_to_string(dir.path().join("meta/info.json")).unwrap();
        assert!(
            text.starts_with("{\n    \"codebase_version\": \"v2.1\",\n    \"robot_type\": null,")
        );
        assert_eq!(
            text.matches("\"fps\"").count(),
            1,
            "extra keys replace in place"
        );
        let tasks = fs::read_to_string(dir.path().join("meta/tasks.jsonl")).unwrap();
        assert_eq!(
            tasks,
            "{\"task_index\": 0, \"task\": \"task 0\"}\n{\"task_index\": 1, \"task\": \"task 1\"}\n"
        );
        let eps = fs::read_to_string(dir.path().join("meta/episodes.jsonl")).unwrap();
        assert_eq!(
            eps.lines().nth(2).unwrap(),
            "{\"episode_index\": 2, \"tasks\": [\"task 0\"], \"length\": 4}"
        );
        let stats = fs::read_to_string(dir.path().join("meta/episodes_stats.jsonl")).unwrap();
        let line: Value = serde_json::from_str(stats.lines().nth(1).unwrap()).unwrap();
        assert_eq!(line["episode_index"], 1);
        assert_eq!(line["stats"]["index"]["min"], serde_json::json!([4]));
        assert_eq!(line["stats"]["frame_index"]["max"], serde_json::json!([3]));
        assert_eq!(line["stats"]["action"]["mean"], serde_json::json!([0.5]));
        assert_eq!(
            line["stats"]["subtask_annotation"]["count"],
            serde_json::json!([4])
        );
        assert!(line["stats"]["action"].get("q01").is_none());
    }

    #[test]
    fn bad_inputs_name_the_episode_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let s = spec(LeRobotVersion::V21, vec![]);
        let msg = |eps: Vec<EpisodeData<'static>>| {
            write_dataset(dir.path(), &s, eps).unwrap_err().to_string()
        };
        let mut short = episode(1, 4);
        short.columns[0].1.pop();
        let m = msg(vec![episode(0, 4), short]);
        assert!(
            m.contains("episode 1") && m.contains("observation.state") && m.contains("11"),
            "{m}"
        );
        assert!(m.contains("episode_000001.parquet"), "{m}");
        let mut missing = episode(0, 4);
        missing.columns.remove(1);
        let m = msg(vec![missing]);
        assert!(
            m.contains("episode 0") && m.contains("'action' has no column"),
            "{m}"
        );
        let mut extra = episode(0, 4);
        extra.columns.push(("bogus".into(), vec![0.0; 4]));
        let m = msg(vec![extra]);
        assert!(m.contains("'bogus' is not a declared feature"), "{m}");
        let m = msg(vec![episode(0, 0)]);
        assert!(m.contains("no frames"), "{m}");
        let mut bad = spec(LeRobotVersion::V30, vec![]);
        bad.features[0].dtype = "float16".into();
        let e = write_dataset(dir.path(), &bad, vec![episode(0, 3)]).unwrap_err();
        assert!(e.to_string().contains("float16"), "{e}");
        let odd = spec(
            LeRobotVersion::V21,
            vec![CameraSpec {
                key: "cam".into(),
                width: 33,
                height: 24,
                codec: VideoCodec::H264,
            }],
        );
        let e = write_dataset(dir.path(), &odd, vec![episode(0, 3)]).unwrap_err();
        assert!(e.to_string().contains("width 33 is odd"), "{e}");
        assert!(
            tree(dir.path()).is_empty(),
            "nothing is written on bad input"
        );
    }

    #[test]
    fn v30_groups_episodes_into_files() {
        let dir = tempfile::tempdir().unwrap();
        let s = spec(LeRobotVersion::V30, vec![]);
        let w = write_dataset(dir.path(), &s, (0..5).map(|e| episode(e, 3)).collect()).unwrap();
        let files: Vec<_> = w
            .iter()
            .map(|w| w.data_file.strip_prefix(dir.path()).unwrap().to_path_buf())
            .collect();
        // chunks_size 2: files 0, 1 in chunk 0, file 2 in chunk 1.
        assert_eq!(files[0], PathBuf::from("data/chunk-000/file-000.parquet"));
        assert_eq!(files[1], files[0]);
        assert_eq!(files[3], PathBuf::from("data/chunk-000/file-001.parquet"));
        assert_eq!(files[4], PathBuf::from("data/chunk-001/file-000.parquet"));
        assert_eq!(w[4].row_range, (12, 15));
        let info: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/info.json")).unwrap()).unwrap();
        assert_eq!(info["codebase_version"], "v3.0");
        assert!(info.get("total_chunks").is_none() && info.get("total_videos").is_none());
        assert_eq!(info["features"]["action"]["fps"], 30);
        assert_eq!(info["data_files_size_in_mb"], 100);
        let stats: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/stats.json")).unwrap()).unwrap();
        assert_eq!(stats["index"]["max"], serde_json::json!([14]));
        assert_eq!(stats["index"]["count"], serde_json::json!([15]));
        assert_eq!(stats["frame_index"]["q50"], serde_json::json!([1.0]));
        assert!(dir.path().join("meta/tasks.parquet").exists());
        assert!(
            dir.path()
                .join("meta/episodes/chunk-000/file-000.parquet")
                .exists()
        );
    }

    #[test]
    fn v30_videos_concatenate_episodes_and_honour_video_frames() {
        assert!(
            VideoCodec::H264.available(),
            "no libx264 in the system ffmpeg (scripts/setup.sh installs FFmpeg with it)"
        );
        let dir = tempfile::tempdir().unwrap();
        let cam = CameraSpec {
            key: "images.rgb.head".into(),
            width: 32,
            height: 24,
            codec: VideoCodec::H264,
        };
        let s = spec(LeRobotVersion::V30, vec![cam]);
        let mut eps: Vec<_> = (0..3).map(|e| episode(e, 5 + e)).collect();
        eps[1].video_frames = Some(4); // planted: the video is 2 frames short
        let w = write_dataset(dir.path(), &s, eps).unwrap();
        let v: Vec<_> = w.iter().map(|w| w.videos[0].clone()).collect();
        assert_eq!(v[0].1, v[1].1, "episodes 0 and 1 share a video file");
        assert_eq!((v[0].2, v[0].3), (0.0, 5.0 / 30.0));
        assert_eq!((v[1].2, v[1].3), (5.0 / 30.0, 9.0 / 30.0));
        assert_eq!((v[2].2, v[2].3), (0.0, 7.0 / 30.0));
        let probe = |p: &Path| wamdata_media::video::probe(p).unwrap();
        assert_eq!(probe(&v[0].1).frames, 9);
        assert_eq!(probe(&v[2].1).frames, 7);
        assert_eq!(probe(&v[2].1).codec, "h264");
        let info: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/info.json")).unwrap()).unwrap();
        let cam = &info["features"]["images.rgb.head"];
        assert_eq!(cam["shape"], serde_json::json!([24, 32, 3]));
        assert_eq!(cam["info"]["video.codec"], "h264");
        let stats: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/stats.json")).unwrap()).unwrap();
        // Every frame of the 16 video frames is sampled (fewer than 100 per episode).
        assert_eq!(stats["images.rgb.head"]["count"], serde_json::json!([16]));
        assert_eq!(
            stats["images.rgb.head"]["min"],
            serde_json::json!([[[0.0]], [[0.0]], [[0.0]]])
        );
        assert_eq!(
            stats["images.rgb.head"]["max"],
            serde_json::json!([[[1.0]], [[1.0]], [[1.0]]])
        );
    }

    #[test]
    fn av1_cameras_probe_as_av1() {
        assert!(
            VideoCodec::Av1.available(),
            "no libsvtav1 in the system ffmpeg (scripts/setup.sh installs FFmpeg with it)"
        );
        let dir = tempfile::tempdir().unwrap();
        let cam = CameraSpec {
            key: "observation.images.cam_head_left_rgb".into(),
            width: 64,
            height: 64,
            codec: VideoCodec::Av1,
        };
        let s = spec(LeRobotVersion::V21, vec![cam]);
        let w = write_dataset(dir.path(), &s, vec![episode(0, 4)]).unwrap();
        let info = wamdata_media::video::probe(&w[0].videos[0].1).unwrap();
        assert_eq!(
            (info.codec.as_str(), info.frames, info.pix_fmt.as_str()),
            ("av1", 4, "yuv420p")
        );
        let meta: Value =
            serde_json::from_slice(&fs::read(dir.path().join("meta/info.json")).unwrap()).unwrap();
        assert_eq!(
            meta["features"]["observation.images.cam_head_left_rgb"]["info"]["video.codec"],
            "av1"
        );
    }

    #[test]
    fn zero_video_frames_leave_the_v21_video_missing() {
        assert!(
            VideoCodec::H264.available(),
            "no libx264 in the system ffmpeg (scripts/setup.sh installs FFmpeg with it)"
        );
        let dir = tempfile::tempdir().unwrap();
        let cam = CameraSpec {
            key: "cam".into(),
            width: 16,
            height: 16,
            codec: VideoCodec::H264,
        };
        let s = spec(LeRobotVersion::V21, vec![cam]);
        let mut eps = vec![episode(0, 3), episode(1, 3)];
        eps[1].video_frames = Some(0);
        let w = write_dataset(dir.path(), &s, eps).unwrap();
        assert!(w[0].videos[0].1.exists());
        assert!(!w[1].videos[0].1.exists(), "planted: missing video");
        assert_eq!(w[1].videos[0].3, 0.0);
        assert!(dir.path().join("meta/info.json").exists());
    }
}
