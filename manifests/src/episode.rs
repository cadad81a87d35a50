//! The episode table (`episodes.parquet`): one row per ingested episode (SPEC §8).
//!
//! Frame counts: `num_frames` is the episode's native frame count (at `native_fps`);
//! `num_target_frames` is its length on the target-fps grid (SPEC §3 resampling) that every later
//! stage indexes. URIs are absolute paths or URLs as resolved (and path-checked) at ingest, except
//! `signals_uri`, which is relative to the directory of the episode table.
//!
//! Why absolute: video and native files are referenced in place, never copied, so the manifest
//! must find them from wherever it is read; an absolute path (or URL) does, a path relative to the
//! episode table would break as soon as the manifest directory is moved or copied to another
//! machine. The cost is that two ingests of the same data found under different directories
//! differ in bytes (the determinism promise is: same inputs *at the same place*, same config →
//! byte-identical output). Everything the manifest writes itself (`signals_uri`) is relative, so
//! the output directory moves freely as long as the source data stays where it was ingested from.
//!
//! Sub-task segments (schema version 2): `sub_tasks` is a list per episode of labelled segments
//! (AgiBot World `label_info.action_config`), each with the native frame range as labelled
//! (`native_start_frame`, `native_end_frame`, half-open) and the same range on the target-fps
//! grid (`start_frame`, `end_frame`, half-open: the target frames whose native sample lies in the
//! native range), plus the segment's `text` and `skill`. An episode without labels has an empty
//! list. Version-1 files (no column) still read; their episodes have no recorded sub-tasks. The
//! segments travel beside [`EpisodeRecord`] as [`SubTasks`] (by episode id):
//! [`write_episodes_with_sub_tasks`] writes them, [`read_sub_tasks`] reads them back, and
//! [`read_episodes`] / [`write_episodes`] keep their signatures for the stages that do not use
//! them.
//!
//! Rows are written sorted by `episode_id`, so the file does not depend on enumeration order.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::{ArrowError, DataType, Field, FieldRef, Fields, SchemaRef};
use bytes::Bytes;
use serde::{Deserialize, Serialize};

use crate::id::EpisodeId;
use crate::table::{
    self, Columns, InvalidRecord, TableError, TableErrorKind, TableSpec, list_range, list_struct,
};

/// Identity of the episode table (version 2 added `sub_tasks`; version 1 files still read).
pub const EPISODES_TABLE: TableSpec = TableSpec {
    name: "episodes",
    version: 2,
};

/// The most sub-task segments one episode may carry (a bound on labels read from a dataset).
pub const MAX_SUB_TASKS: usize = 100_000;

/// The file name of the episode table inside an episode-manifest directory.
pub const EPISODES_FILE: &str = "episodes.parquet";

macro_rules! string_enum {
    ($(#[$doc:meta])* $name:ident { $( $(#[$vdoc:meta])* $variant:ident = $code:literal ),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum $name {
            $( $(#[$vdoc])* #[serde(rename = $code)] $variant, )*
        }
        impl $name {
            /// Every value.
            pub const ALL: &'static [$name] = &[ $( $name::$variant, )* ];
            /// The stable code stored on disk.
            pub fn code(self) -> &'static str {
                match self { $( $name::$variant => $code, )* }
            }
            /// Parses a stored code.
            pub fn parse(s: &str) -> Option<$name> {
                match s { $( $code => Some($name::$variant), )* _ => None }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.code())
            }
        }
    };
}
pub(crate) use string_enum;

string_enum! {
    /// The kind of data a source holds (SPEC §2; the mixture's shares are by type).
    SourceType {
        /// Egocentric human video.
        Human = "human",
        /// Real robot.
        Real = "real",
        /// Simulation.
        Sim = "sim",
    }
}

string_enum! {
    /// A camera's role in the canvas layout (SPEC §6): the head view is required.
    CameraRole {
        /// The main (head / exterior / egocentric) view.
        Head = "head",
        /// Left wrist view.
        LeftWrist = "left_wrist",
        /// Right wrist view.
        RightWrist = "right_wrist",
        /// Any other view (kept in the manifest, not composed into the canvas by default).
        Other = "other",
    }
}

/// Where a camera's frames are inside its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StreamRef {
    /// A video stream of a container (mp4, mkv): decode stream `stream_index` between the
    /// camera's `start_s` and `end_s` (v3.0 LeRobot files hold many episodes in one mp4).
    Video {
        /// Stream index in the container.
        stream_index: u32,
    },
    /// Encoded still images, one per step, inside a record of a container file — read in place,
    /// never copied:
    /// - `tfrecord` (DROID RLDS): the record at `byte_offset` (the start of its length field) of
    ///   `byte_len` bytes (the whole framed record) holds a `tf.train.Example`; `feature` names the
    ///   bytes_list feature (`steps/observation/exterior_image_1_left`); step *i* is its *i*-th
    ///   element. `record_index` is the record's position in the file.
    /// - `rosbag1` / `mcap` / `sqlite3`: `feature` is the image topic; each message is one frame;
    ///   `record_index`, `byte_offset` and `byte_len` are 0 (messages are found by topic).
    ImageSequence {
        /// Container format: `tfrecord`, `rosbag1`, `mcap`, `sqlite3`.
        container: String,
        /// Record number inside the file.
        record_index: u64,
        /// Byte offset of the record.
        byte_offset: u64,
        /// Byte length of the record.
        byte_len: u64,
        /// Feature key or topic holding the images.
        feature: String,
    },
}

/// One camera of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRef {
    /// Role in the canvas.
    pub role: CameraRole,
    /// The source's own camera name (`observation.images.cam_high`, `head_color`).
    pub name: String,
    /// The file (absolute path or URL).
    pub uri: String,
    /// Where the frames are inside it.
    pub stream: StreamRef,
    /// Codec (`av1`, `h264`, `hevc`, `jpeg`, `png`).
    pub codec: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Number of frames of this episode in the stream (as probed).
    pub num_frames: u64,
    /// Start of the episode inside the stream, seconds.
    pub start_s: f64,
    /// End of the episode inside the stream, seconds (exclusive).
    pub end_s: f64,
}

/// One row of the episode table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Stable id derived from `source` and `native_id` ([`EpisodeId::derive`]).
    pub episode_id: EpisodeId,
    /// The source's own id for the episode (`chunk-000/episode_000004`, `327/648544`).
    pub native_id: String,
    /// Source name (`robocoin`).
    pub source: String,
    /// Sub-dataset (a RoboCOIN embodiment, an InternData task family).
    pub sub_dataset: String,
    /// Embodiment (robot type, or `human`).
    pub embodiment: String,
    /// human | real | sim.
    pub source_type: SourceType,
    /// The recording's frame rate.
    pub native_fps: f64,
    /// The recipe's rate for this source (SPEC §3).
    pub target_fps: f64,
    /// Frames at `native_fps`.
    pub num_frames: u64,
    /// Frames on the target-fps grid.
    pub num_target_frames: u64,
    /// Duration in seconds.
    pub duration_s: f64,
    /// The language instruction (may be empty; cleaning decides).
    pub language: String,
    /// The cameras; exactly one has the head role.
    pub cameras: Vec<CameraRef>,
    /// The per-episode signal table (unified 80-D action/state/mask at the target fps, plus
    /// native fields), relative to the episode table's directory.
    pub signals_uri: String,
    /// The native file the signals came from (absolute path or URL).
    pub native_signal_uri: String,
    /// Native field names carried in the signal table.
    pub native_fields: Vec<String>,
    /// The index map used (its id).
    pub index_map_id: String,
    /// The frame tag of the poses.
    pub frame: String,
}

impl EpisodeRecord {
    /// Checks the row against the contract (id derivation, rates, counts, camera roles).
    pub fn validate(&self) -> Result<(), InvalidRecord> {
        let derived =
            EpisodeId::derive(&self.source, &self.native_id).map_err(|e| e.to_string())?;
        if derived != self.episode_id {
            return Err(format!(
                "episode_id '{}' is not derived from source '{}' and native id '{}' (expected '{}')",
                self.episode_id, self.source, self.native_id, derived
            ).into());
        }
        for (what, v) in [
            ("native_fps", self.native_fps),
            ("target_fps", self.target_fps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{what} must be a positive number, got {v}").into());
            }
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 0.0) {
            return Err(format!("duration_s must be ≥ 0, got {}", self.duration_s).into());
        }
        if self.sub_dataset.is_empty() || self.embodiment.is_empty() {
            return Err("sub_dataset and embodiment must be non-empty".into());
        }
        let heads = self
            .cameras
            .iter()
            .filter(|c| c.role == CameraRole::Head)
            .count();
        if heads != 1 {
            return Err(format!("needs exactly one head camera, has {heads}").into());
        }
        for role in [CameraRole::LeftWrist, CameraRole::RightWrist] {
            if self.cameras.iter().filter(|c| c.role == role).count() > 1 {
                return Err(format!("more than one {role} camera").into());
            }
        }
        for c in &self.cameras {
            if !(c.start_s.is_finite() && c.end_s.is_finite() && c.start_s <= c.end_s) {
                return Err(format!(
                    "camera '{}': start_s {} / end_s {} are not an interval",
                    c.name, c.start_s, c.end_s
                )
                .into());
            }
        }
        Ok(())
    }
}

/// One labelled sub-task segment of an episode (AgiBot World `label_info.action_config`).
///
/// Both ranges are half-open. The native range is the label as the dataset gives it (AgiBot's
/// consecutive segments share their boundary value, so its `end_frame` reads as exclusive); the
/// target range holds the target-fps frames whose native sample (`native_index` of the signal
/// table) lies in the native range, so a later stage can cut the signal table and the video by it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubTask {
    /// First native frame of the segment (the dataset's own frame index).
    pub native_start_frame: u64,
    /// End native frame, exclusive, as labelled.
    pub native_end_frame: u64,
    /// First frame on the target-fps grid.
    pub start_frame: u64,
    /// End frame on the target-fps grid, exclusive (`start_frame` when no target frame falls in
    /// the segment).
    pub end_frame: u64,
    /// What the robot does in the segment (AgiBot `action_text`; may be empty).
    pub text: String,
    /// The skill label (AgiBot `skill`, e.g. `Pick`; may be empty).
    pub skill: String,
}

impl SubTask {
    /// Checks the segment against its episode's frame counts.
    pub fn validate(&self, record: &EpisodeRecord) -> Result<(), InvalidRecord> {
        if self.native_start_frame > self.native_end_frame {
            return Err(format!(
                "sub-task '{}': native start frame {} is after its end {}",
                self.text, self.native_start_frame, self.native_end_frame
            )
            .into());
        }
        if self.native_end_frame > record.num_frames {
            return Err(format!(
                "sub-task '{}': native end frame {} is beyond the episode's {} frames",
                self.text, self.native_end_frame, record.num_frames
            )
            .into());
        }
        if self.start_frame > self.end_frame || self.end_frame > record.num_target_frames {
            return Err(format!(
                "sub-task '{}': target frames {}..{} are not inside 0..{}",
                self.text, self.start_frame, self.end_frame, record.num_target_frames
            )
            .into());
        }
        Ok(())
    }
}

/// Sub-task segments by episode (episodes without segments may be absent).
pub type SubTasks = BTreeMap<EpisodeId, Vec<SubTask>>;

fn sub_task_fields() -> Fields {
    Fields::from(vec![
        Field::new("native_start_frame", DataType::Int64, false),
        Field::new("native_end_frame", DataType::Int64, false),
        Field::new("start_frame", DataType::Int64, false),
        Field::new("end_frame", DataType::Int64, false),
        Field::new("text", DataType::Utf8, false),
        Field::new("skill", DataType::Utf8, false),
    ])
}

fn sub_task_item() -> FieldRef {
    Arc::new(Field::new(
        "item",
        DataType::Struct(sub_task_fields()),
        false,
    ))
}

fn camera_fields() -> Fields {
    Fields::from(vec![
        Field::new("role", DataType::Utf8, false),
        Field::new("name", DataType::Utf8, false),
        Field::new("uri", DataType::Utf8, false),
        Field::new("stream_kind", DataType::Utf8, false),
        Field::new("stream_index", DataType::Int32, true),
        Field::new("container", DataType::Utf8, true),
        Field::new("record_index", DataType::Int64, true),
        Field::new("byte_offset", DataType::Int64, true),
        Field::new("byte_len", DataType::Int64, true),
        Field::new("feature", DataType::Utf8, true),
        Field::new("codec", DataType::Utf8, false),
        Field::new("width", DataType::Int32, false),
        Field::new("height", DataType::Int32, false),
        Field::new("num_frames", DataType::Int64, false),
        Field::new("start_s", DataType::Float64, false),
        Field::new("end_s", DataType::Float64, false),
    ])
}

fn camera_item() -> FieldRef {
    Arc::new(Field::new("item", DataType::Struct(camera_fields()), false))
}

fn string_item() -> FieldRef {
    Arc::new(Field::new("item", DataType::Utf8, false))
}

/// The Arrow schema of the episode table.
pub fn episodes_schema() -> SchemaRef {
    Arc::new(table::versioned_schema(
        EPISODES_TABLE,
        vec![
            Field::new("episode_id", DataType::Utf8, false),
            Field::new("native_id", DataType::Utf8, false),
            Field::new("source", DataType::Utf8, false),
            Field::new("sub_dataset", DataType::Utf8, false),
            Field::new("embodiment", DataType::Utf8, false),
            Field::new("source_type", DataType::Utf8, false),
            Field::new("native_fps", DataType::Float64, false),
            Field::new("target_fps", DataType::Float64, false),
            Field::new("num_frames", DataType::Int64, false),
            Field::new("num_target_frames", DataType::Int64, false),
            Field::new("duration_s", DataType::Float64, false),
            Field::new("language", DataType::Utf8, false),
            Field::new("cameras", DataType::List(camera_item()), false),
            Field::new("signals_uri", DataType::Utf8, false),
            Field::new("native_signal_uri", DataType::Utf8, false),
            Field::new("native_fields", DataType::List(string_item()), false),
            Field::new("index_map_id", DataType::Utf8, false),
            Field::new("frame", DataType::Utf8, false),
            Field::new("sub_tasks", DataType::List(sub_task_item()), false),
        ],
    ))
}

type SeqFields<'a> = (&'a str, u64, u64, u64, &'a str);

fn seq(c: &CameraRef) -> Option<SeqFields<'_>> {
    match &c.stream {
        StreamRef::ImageSequence {
            container,
            record_index,
            byte_offset,
            byte_len,
            feature,
        } => Some((container, *record_index, *byte_offset, *byte_len, feature)),
        StreamRef::Video { .. } => None,
    }
}

fn to_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Builds the episode table (validated, sorted by id, ids unique) as a record batch, with no
/// sub-task segments.
pub fn episodes_to_batch(records: &[EpisodeRecord], file: &str) -> Result<RecordBatch, TableError> {
    episodes_to_batch_with_sub_tasks(records, &SubTasks::new(), file)
}

/// [`episodes_to_batch`] with each episode's sub-task segments; a segment of an episode that is
/// not among `records`, or one outside its episode's frames, is an error.
pub fn episodes_to_batch_with_sub_tasks(
    records: &[EpisodeRecord],
    sub_tasks: &SubTasks,
    file: &str,
) -> Result<RecordBatch, TableError> {
    let rows = table::sorted_rows(records, file, |r| &r.episode_id, EpisodeRecord::validate)?;
    let arrow = |e: ArrowError| TableError::new(file, TableErrorKind::Arrow(e.to_string()));
    let invalid = |row: usize, episode: &str, message: String| {
        TableError::new(
            file,
            TableErrorKind::Invalid {
                row,
                episode: episode.to_string(),
                message,
            },
        )
    };
    let no_sub_tasks: Vec<SubTask> = Vec::new();
    let mut subs: Vec<&[SubTask]> = Vec::with_capacity(rows.len());
    for (row, r) in rows.iter().enumerate() {
        let s = sub_tasks.get(&r.episode_id).unwrap_or(&no_sub_tasks);
        if s.len() > MAX_SUB_TASKS {
            return Err(invalid(
                row,
                r.episode_id.as_str(),
                format!("{} sub-tasks is beyond the bound {MAX_SUB_TASKS}", s.len()),
            ));
        }
        for t in s {
            t.validate(r)
                .map_err(|e| invalid(row, r.episode_id.as_str(), e.message))?;
        }
        subs.push(s);
    }
    if let Some(id) = sub_tasks
        .keys()
        .find(|id| rows.binary_search_by(|r| r.episode_id.cmp(*id)).is_err())
    {
        return Err(invalid(
            0,
            id.as_str(),
            "sub-tasks given for an episode that is not in the table".into(),
        ));
    }
    let all_subs: Vec<&SubTask> = subs.iter().flat_map(|s| s.iter()).collect();
    let sub_struct = table::struct_of(
        &sub_task_fields(),
        vec![
            table::int64(all_subs.iter().map(|t| to_i64(t.native_start_frame))),
            table::int64(all_subs.iter().map(|t| to_i64(t.native_end_frame))),
            table::int64(all_subs.iter().map(|t| to_i64(t.start_frame))),
            table::int64(all_subs.iter().map(|t| to_i64(t.end_frame))),
            table::utf8(all_subs.iter().map(|t| t.text.as_str())),
            table::utf8(all_subs.iter().map(|t| t.skill.as_str())),
        ],
    )
    .map_err(arrow)?;
    let cams: Vec<&CameraRef> = rows.iter().flat_map(|r| &r.cameras).collect();
    let camera_struct = table::struct_of(
        &camera_fields(),
        vec![
            table::utf8(cams.iter().map(|c| c.role.code())),
            table::utf8(cams.iter().map(|c| c.name.as_str())),
            table::utf8(cams.iter().map(|c| c.uri.as_str())),
            table::utf8(cams.iter().map(|c| match c.stream {
                StreamRef::Video { .. } => "video",
                StreamRef::ImageSequence { .. } => "image_sequence",
            })),
            table::opt_int32(cams.iter().map(|c| match c.stream {
                StreamRef::Video { stream_index } => {
                    Some(i32::try_from(stream_index).unwrap_or(i32::MAX))
                }
                StreamRef::ImageSequence { .. } => None,
            })),
            table::opt_utf8(cams.iter().map(|c| seq(c).map(|s| s.0))),
            table::opt_int64(cams.iter().map(|c| seq(c).map(|s| to_i64(s.1)))),
            table::opt_int64(cams.iter().map(|c| seq(c).map(|s| to_i64(s.2)))),
            table::opt_int64(cams.iter().map(|c| seq(c).map(|s| to_i64(s.3)))),
            table::opt_utf8(cams.iter().map(|c| seq(c).map(|s| s.4))),
            table::utf8(cams.iter().map(|c| c.codec.as_str())),
            table::int32(
                cams.iter()
                    .map(|c| i32::try_from(c.width).unwrap_or(i32::MAX)),
            ),
            table::int32(
                cams.iter()
                    .map(|c| i32::try_from(c.height).unwrap_or(i32::MAX)),
            ),
            table::int64(cams.iter().map(|c| to_i64(c.num_frames))),
            table::float64(cams.iter().map(|c| c.start_s)),
            table::float64(cams.iter().map(|c| c.end_s)),
        ],
    )
    .map_err(arrow)?;
    let fields_values = table::utf8(
        rows.iter()
            .flat_map(|r| r.native_fields.iter().map(String::as_str)),
    );
    let columns: Vec<ArrayRef> = vec![
        table::utf8(rows.iter().map(|r| r.episode_id.as_str())),
        table::utf8(rows.iter().map(|r| r.native_id.as_str())),
        table::utf8(rows.iter().map(|r| r.source.as_str())),
        table::utf8(rows.iter().map(|r| r.sub_dataset.as_str())),
        table::utf8(rows.iter().map(|r| r.embodiment.as_str())),
        table::utf8(rows.iter().map(|r| r.source_type.code())),
        table::float64(rows.iter().map(|r| r.native_fps)),
        table::float64(rows.iter().map(|r| r.target_fps)),
        table::int64(rows.iter().map(|r| to_i64(r.num_frames))),
        table::int64(rows.iter().map(|r| to_i64(r.num_target_frames))),
        table::float64(rows.iter().map(|r| r.duration_s)),
        table::utf8(rows.iter().map(|r| r.language.as_str())),
        table::list_of(
            &camera_item(),
            rows.iter().map(|r| r.cameras.len()),
            camera_struct,
        )
        .map_err(arrow)?,
        table::utf8(rows.iter().map(|r| r.signals_uri.as_str())),
        table::utf8(rows.iter().map(|r| r.native_signal_uri.as_str())),
        table::list_of(
            &string_item(),
            rows.iter().map(|r| r.native_fields.len()),
            fields_values,
        )
        .map_err(arrow)?,
        table::utf8(rows.iter().map(|r| r.index_map_id.as_str())),
        table::utf8(rows.iter().map(|r| r.frame.as_str())),
        table::list_of(&sub_task_item(), subs.iter().map(|s| s.len()), sub_struct)
            .map_err(arrow)?,
    ];
    RecordBatch::try_new(episodes_schema(), columns).map_err(arrow)
}

/// Serialises the episode table to Parquet bytes (no sub-task segments).
pub fn write_episodes(records: &[EpisodeRecord], file: &str) -> Result<Vec<u8>, TableError> {
    table::write_parquet(&episodes_to_batch(records, file)?, file)
}

/// Serialises the episode table with each episode's sub-task segments to Parquet bytes.
pub fn write_episodes_with_sub_tasks(
    records: &[EpisodeRecord],
    sub_tasks: &SubTasks,
    file: &str,
) -> Result<Vec<u8>, TableError> {
    table::write_parquet(
        &episodes_to_batch_with_sub_tasks(records, sub_tasks, file)?,
        file,
    )
}

/// Reads the sub-task segments of an episode table (only `episode_id` and `sub_tasks` are read).
/// Episodes without segments are absent from the map; a version-1 table (no column) gives an
/// empty map.
pub fn read_sub_tasks(bytes: Bytes, file: &str) -> Result<SubTasks, TableError> {
    let batches = match table::read_parquet(
        bytes,
        EPISODES_TABLE,
        file,
        Some(&["episode_id", "sub_tasks"]),
    ) {
        Ok(b) => b,
        // a version-1 table has no such column: no recorded sub-tasks
        Err(e) if matches!(&e.kind, TableErrorKind::MissingColumn(c) if c == "sub_tasks") => {
            return Ok(SubTasks::new());
        }
        Err(e) => return Err(e),
    };
    let mut out = SubTasks::new();
    for batch in batches {
        let c = Columns::of_batch(&batch, file);
        let id = c.utf8("episode_id")?;
        let list = c.list("sub_tasks", &sub_task_item())?;
        let st = list_struct(&list);
        let sc = Columns::of_struct(&st, file);
        let (ns, ne, s0, s1, text, skill) = (
            sc.int64("native_start_frame")?,
            sc.int64("native_end_frame")?,
            sc.int64("start_frame")?,
            sc.int64("end_frame")?,
            sc.utf8("text")?,
            sc.utf8("skill")?,
        );
        for row in 0..batch.num_rows() {
            let eid = id.value(row);
            let r = list_range(&list, row);
            if r.is_empty() {
                continue;
            }
            if r.len() > MAX_SUB_TASKS {
                return Err(TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: eid.to_string(),
                        message: format!("{} sub-tasks is beyond the bound", r.len()),
                    },
                ));
            }
            let mut segs = Vec::with_capacity(r.len());
            for j in r {
                let u = |a: &arrow_array::Int64Array, col: &str| {
                    u64_of(a.value(j), row, &format!("sub_tasks.{col}"), eid, file)
                };
                segs.push(SubTask {
                    native_start_frame: u(&ns, "native_start_frame")?,
                    native_end_frame: u(&ne, "native_end_frame")?,
                    start_frame: u(&s0, "start_frame")?,
                    end_frame: u(&s1, "end_frame")?,
                    text: text.value(j).to_string(),
                    skill: skill.value(j).to_string(),
                });
            }
            out.insert(EpisodeId::from_stored(eid), segs);
        }
    }
    Ok(out)
}

fn u64_of(v: i64, row: usize, column: &str, id: &str, file: &str) -> Result<u64, TableError> {
    u64::try_from(v).map_err(|_| {
        TableError::new(
            file,
            TableErrorKind::Invalid {
                row,
                episode: id.to_string(),
                message: format!("{column} is negative ({v})"),
            },
        )
    })
}

/// Reads an episode table back into records (validating every row).
pub fn read_episodes(bytes: Bytes, file: &str) -> Result<Vec<EpisodeRecord>, TableError> {
    let mut out = Vec::new();
    for batch in table::read_parquet(bytes, EPISODES_TABLE, file, None)? {
        let c = Columns::of_batch(&batch, file);
        let (id, native, source, sub, emb, st) = (
            c.utf8("episode_id")?,
            c.utf8("native_id")?,
            c.utf8("source")?,
            c.utf8("sub_dataset")?,
            c.utf8("embodiment")?,
            c.utf8("source_type")?,
        );
        let (nfps, tfps, nf, ntf, dur, lang) = (
            c.float64("native_fps")?,
            c.float64("target_fps")?,
            c.int64("num_frames")?,
            c.int64("num_target_frames")?,
            c.float64("duration_s")?,
            c.utf8("language")?,
        );
        let cams = c.list("cameras", &camera_item())?;
        let cam_struct = list_struct(&cams);
        let cc = Columns::of_struct(&cam_struct, file);
        let (role, name, uri, kind, sidx, cont, ridx, boff, blen, feat, codec, w, h, cnf, s0, s1) = (
            cc.utf8("role")?,
            cc.utf8("name")?,
            cc.utf8("uri")?,
            cc.utf8("stream_kind")?,
            cc.opt_int32("stream_index")?,
            cc.opt_utf8("container")?,
            cc.opt_int64("record_index")?,
            cc.opt_int64("byte_offset")?,
            cc.opt_int64("byte_len")?,
            cc.opt_utf8("feature")?,
            cc.utf8("codec")?,
            cc.int32("width")?,
            cc.int32("height")?,
            cc.int64("num_frames")?,
            cc.float64("start_s")?,
            cc.float64("end_s")?,
        );
        let (sig, nsig, nfields, imap, frame) = (
            c.utf8("signals_uri")?,
            c.utf8("native_signal_uri")?,
            c.list("native_fields", &string_item())?,
            c.utf8("index_map_id")?,
            c.utf8("frame")?,
        );
        let nfields_values = Columns {
            file,
            arrays: vec![("item".into(), nfields.values().clone())],
        }
        .utf8("item")?;
        for row in 0..batch.num_rows() {
            let eid = id.value(row);
            let invalid = |message: String| {
                TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: eid.to_string(),
                        message,
                    },
                )
            };
            let mut cameras = Vec::new();
            for j in list_range(&cams, row) {
                let stream = match kind.value(j) {
                    "video" => StreamRef::Video {
                        stream_index: u32::try_from(sidx.value(j))
                            .map_err(|_| invalid("camera stream_index is negative".into()))?,
                    },
                    "image_sequence" => StreamRef::ImageSequence {
                        container: cont.value(j).to_string(),
                        record_index: u64_of(ridx.value(j), row, "record_index", eid, file)?,
                        byte_offset: u64_of(boff.value(j), row, "byte_offset", eid, file)?,
                        byte_len: u64_of(blen.value(j), row, "byte_len", eid, file)?,
                        feature: feat.value(j).to_string(),
                    },
                    other => return Err(invalid(format!("unknown camera stream_kind '{other}'"))),
                };
                if matches!(stream, StreamRef::Video { .. }) && sidx.is_null(j)
                    || matches!(stream, StreamRef::ImageSequence { .. })
                        && (cont.is_null(j) || feat.is_null(j) || ridx.is_null(j))
                {
                    return Err(invalid(format!(
                        "camera '{}': fields of its stream kind are null",
                        name.value(j)
                    )));
                }
                cameras.push(CameraRef {
                    role: CameraRole::parse(role.value(j)).ok_or_else(|| {
                        invalid(format!("unknown camera role '{}'", role.value(j)))
                    })?,
                    name: name.value(j).to_string(),
                    uri: uri.value(j).to_string(),
                    stream,
                    codec: codec.value(j).to_string(),
                    width: u32::try_from(w.value(j))
                        .map_err(|_| invalid("negative width".into()))?,
                    height: u32::try_from(h.value(j))
                        .map_err(|_| invalid("negative height".into()))?,
                    num_frames: u64_of(cnf.value(j), row, "cameras.num_frames", eid, file)?,
                    start_s: s0.value(j),
                    end_s: s1.value(j),
                });
            }
            let rec = EpisodeRecord {
                episode_id: EpisodeId::from_stored(eid),
                native_id: native.value(row).to_string(),
                source: source.value(row).to_string(),
                sub_dataset: sub.value(row).to_string(),
                embodiment: emb.value(row).to_string(),
                source_type: SourceType::parse(st.value(row))
                    .ok_or_else(|| invalid(format!("unknown source_type '{}'", st.value(row))))?,
                native_fps: nfps.value(row),
                target_fps: tfps.value(row),
                num_frames: u64_of(nf.value(row), row, "num_frames", eid, file)?,
                num_target_frames: u64_of(ntf.value(row), row, "num_target_frames", eid, file)?,
                duration_s: dur.value(row),
                language: lang.value(row).to_string(),
                cameras,
                signals_uri: sig.value(row).to_string(),
                native_signal_uri: nsig.value(row).to_string(),
                native_fields: list_range(&nfields, row)
                    .map(|j| nfields_values.value(j).to_string())
                    .collect(),
                index_map_id: imap.value(row).to_string(),
                frame: frame.value(row).to_string(),
            };
            rec.validate().map_err(|e| invalid(e.message))?;
            out.push(rec);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(native: &str) -> EpisodeRecord {
        EpisodeRecord {
            episode_id: EpisodeId::derive("agibot", native).unwrap(),
            native_id: native.into(),
            source: "agibot".into(),
            sub_dataset: "task_327".into(),
            embodiment: "agibot_g1".into(),
            source_type: SourceType::Real,
            native_fps: 30.0,
            target_fps: 15.0,
            num_frames: 400,
            num_target_frames: 200,
            duration_s: 200.0 / 15.0,
            language: "pack the snacks".into(),
            cameras: vec![CameraRef {
                role: CameraRole::Head,
                name: "head".into(),
                uri: "/data/head_color.mp4".into(),
                stream: StreamRef::Video { stream_index: 0 },
                codec: "h264".into(),
                width: 160,
                height: 120,
                num_frames: 400,
                start_s: 0.0,
                end_s: 400.0 / 30.0,
            }],
            signals_uri: format!("signals/{native}.parquet"),
            native_signal_uri: "/data/proprio_stats.h5".into(),
            native_fields: vec!["state/end/position".into()],
            index_map_id: "agibot.test".into(),
            frame: "agibot_base".into(),
        }
    }

    fn seg(n0: u64, n1: u64, t0: u64, t1: u64, text: &str) -> SubTask {
        SubTask {
            native_start_frame: n0,
            native_end_frame: n1,
            start_frame: t0,
            end_frame: t1,
            text: text.into(),
            skill: "Pick".into(),
        }
    }

    #[test]
    fn sub_tasks_round_trip_and_episodes_without_them_read_as_none() {
        let recs = vec![record("327/2"), record("327/1")];
        let mut subs = SubTasks::new();
        subs.insert(
            recs[0].episode_id.clone(),
            vec![
                seg(0, 200, 0, 100, "grasp — first"),
                seg(200, 399, 100, 200, "place"),
            ],
        );
        let bytes = write_episodes_with_sub_tasks(&recs, &subs, "e.parquet").unwrap();
        assert_eq!(
            read_sub_tasks(Bytes::from(bytes.clone()), "e.parquet").unwrap(),
            subs
        );
        assert_eq!(
            read_episodes(Bytes::from(bytes), "e.parquet")
                .unwrap()
                .len(),
            2
        );
        let plain = write_episodes(&recs, "e.parquet").unwrap();
        assert!(
            read_sub_tasks(Bytes::from(plain), "e.parquet")
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn a_version_1_table_reads_with_no_sub_tasks() {
        let recs = vec![record("327/1")];
        let batch = episodes_to_batch(&recs, "v1.parquet").unwrap();
        let n = batch.num_columns() - 1;
        let fields: Vec<Field> = batch.schema().fields()[..n]
            .iter()
            .map(|f| f.as_ref().clone())
            .collect();
        let v1 = TableSpec {
            name: "episodes",
            version: 1,
        };
        let schema = Arc::new(table::versioned_schema(v1, fields));
        let old = RecordBatch::try_new(schema, batch.columns()[..n].to_vec()).unwrap();
        let bytes = Bytes::from(table::write_parquet(&old, "v1.parquet").unwrap());
        assert_eq!(read_episodes(bytes.clone(), "v1.parquet").unwrap(), recs);
        assert!(read_sub_tasks(bytes, "v1.parquet").unwrap().is_empty());
    }

    #[test]
    fn sub_tasks_outside_their_episode_or_of_no_episode_are_refused() {
        let recs = vec![record("327/1")];
        let id = recs[0].episode_id.clone();
        for (bad, what) in [
            (seg(0, 401, 0, 100, "a"), "beyond the episode"),
            (seg(10, 5, 0, 100, "b"), "after its end"),
            (seg(0, 10, 0, 201, "c"), "not inside"),
        ] {
            let subs = SubTasks::from([(id.clone(), vec![bad])]);
            let e = write_episodes_with_sub_tasks(&recs, &subs, "e.parquet").unwrap_err();
            assert!(e.to_string().contains(what), "{e}");
        }
        let stray = SubTasks::from([(
            EpisodeId::derive("agibot", "999/9").unwrap(),
            vec![seg(0, 1, 0, 1, "d")],
        )]);
        let e = write_episodes_with_sub_tasks(&recs, &stray, "e.parquet").unwrap_err();
        assert!(e.to_string().contains("not in the table"), "{e}");
    }
}
