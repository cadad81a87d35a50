//! The episode and task lists of a LeRobot dataset: `meta/episodes.jsonl` and
//! `meta/tasks.jsonl` (v2.x), and `meta/tasks.parquet` (v3.0), whose task string is stored as a
//! pandas index — in a column named `task` or `__index_level_0__` (both seen; FORMATS.md §1).
//! Errors name the file and the line or column, with a reason code.

use std::collections::BTreeMap;

use arrow_array::{Array, Int64Array, StringArray};
use arrow_schema::DataType;
use bytes::Bytes;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;
use wamdata_manifests::Reason;

use super::info::InfoError;

/// The most lines or rows read from one metadata list.
pub const MAX_ENTRIES: usize = 100_000_000;

/// One line of `meta/episodes.jsonl`.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMeta {
    /// `episode_index`.
    pub episode_index: u64,
    /// `tasks`: the episode's task strings.
    pub tasks: Vec<String>,
    /// `length`: frames.
    pub length: u64,
}

fn error(file: &str, reason: Reason, message: String) -> InfoError {
    InfoError {
        file: file.to_string(),
        reason,
        message,
    }
}

fn jsonl_objects(
    bytes: &[u8],
    file: &str,
) -> impl Iterator<Item = Result<(usize, serde_json::Map<String, Value>), InfoError>> {
    let text = String::from_utf8_lossy(bytes).into_owned();
    let file = file.to_string();
    text.lines()
        .map(str::to_string)
        .collect::<Vec<_>>()
        .into_iter()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .take(MAX_ENTRIES)
        .map(
            move |(i, line)| match serde_json::from_str::<Value>(&line) {
                Ok(Value::Object(m)) => Ok((i + 1, m)),
                Ok(_) => Err(error(
                    &file,
                    Reason::InvalidMetadata,
                    format!("line {}: not a JSON object", i + 1),
                )),
                Err(e) => Err(error(
                    &file,
                    Reason::InvalidMetadata,
                    format!("line {}: {e}", i + 1),
                )),
            },
        )
}

/// Reads `meta/tasks.jsonl`: task index → task string.
pub fn read_tasks_jsonl(bytes: &[u8], file: &str) -> Result<BTreeMap<u64, String>, InfoError> {
    let mut out = BTreeMap::new();
    for item in jsonl_objects(bytes, file) {
        let (line, m) = item?;
        let index = m.get("task_index").and_then(Value::as_u64).ok_or_else(|| {
            error(
                file,
                Reason::InvalidMetadata,
                format!("line {line}: 'task_index' missing or not a count"),
            )
        })?;
        let task = m.get("task").and_then(Value::as_str).ok_or_else(|| {
            error(
                file,
                Reason::InvalidMetadata,
                format!("line {line}: 'task' missing or not a string"),
            )
        })?;
        if out.insert(index, task.to_string()).is_some() {
            return Err(error(
                file,
                Reason::InvalidMetadata,
                format!("line {line}: task_index {index} appears twice"),
            ));
        }
    }
    Ok(out)
}

/// Reads `meta/episodes.jsonl`, in file order.
pub fn read_episodes_jsonl(bytes: &[u8], file: &str) -> Result<Vec<EpisodeMeta>, InfoError> {
    let mut out = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for item in jsonl_objects(bytes, file) {
        let (line, m) = item?;
        let bad = |k: &str| {
            error(
                file,
                Reason::InvalidMetadata,
                format!("line {line}: '{k}' missing or invalid"),
            )
        };
        let episode_index = m
            .get("episode_index")
            .and_then(Value::as_u64)
            .ok_or_else(|| bad("episode_index"))?;
        let length = m
            .get("length")
            .and_then(Value::as_u64)
            .ok_or_else(|| bad("length"))?;
        let tasks = match m.get("tasks") {
            None | Some(Value::Null) => vec![],
            Some(Value::Array(items)) => items
                .iter()
                .filter_map(Value::as_str)
                .map(str::to_string)
                .collect(),
            Some(Value::String(s)) => vec![s.clone()],
            Some(_) => return Err(bad("tasks")),
        };
        if !seen.insert(episode_index) {
            return Err(error(
                file,
                Reason::InvalidMetadata,
                format!("line {line}: episode_index {episode_index} appears twice"),
            ));
        }
        out.push(EpisodeMeta {
            episode_index,
            tasks,
            length,
        });
    }
    Ok(out)
}

/// Reads `meta/tasks.parquet` (v3.0): task index → task string, the string taken from the `task`
/// column or the pandas index column `__index_level_0__`.
pub fn read_tasks_parquet(bytes: Bytes, file: &str) -> Result<BTreeMap<u64, String>, InfoError> {
    wamdata_manifests::table::catch_reader_panic(|| tasks_unguarded(bytes, file)).unwrap_or_else(
        |what| {
            Err(error(
                file,
                Reason::UnreadableTable,
                format!("corrupt Parquet ({what})"),
            ))
        },
    )
}

/// Opens a metadata table, refusing one that declares more than [`MAX_ENTRIES`] rows before
/// anything is decoded.
fn bounded_reader(
    bytes: Bytes,
    file: &str,
) -> Result<ParquetRecordBatchReaderBuilder<Bytes>, InfoError> {
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes)
        .map_err(|e| error(file, Reason::UnreadableTable, e.to_string()))?;
    let rows = builder.metadata().file_metadata().num_rows();
    if usize::try_from(rows).map_or(true, |r| r > MAX_ENTRIES) {
        return Err(error(
            file,
            Reason::AbsurdSize,
            format!("declares {rows} rows"),
        ));
    }
    Ok(builder)
}

fn tasks_unguarded(bytes: Bytes, file: &str) -> Result<BTreeMap<u64, String>, InfoError> {
    let unreadable = |m: String| error(file, Reason::UnreadableTable, m);
    let builder = bounded_reader(bytes, file)?;
    let schema = builder.schema().clone();
    let text_col = ["task", "__index_level_0__"]
        .into_iter()
        .find(|c| schema.index_of(c).is_ok())
        .ok_or_else(|| {
            error(
                file,
                Reason::MissingField,
                "no 'task' or '__index_level_0__' column holds the task strings".into(),
            )
        })?;
    if schema.index_of("task_index").is_err() {
        return Err(error(
            file,
            Reason::MissingField,
            "column 'task_index' is absent".into(),
        ));
    }
    let reader = builder.build().map_err(|e| unreadable(e.to_string()))?;
    let mut out = BTreeMap::new();
    for batch in reader {
        let batch = batch.map_err(|e| unreadable(e.to_string()))?;
        let cast = |name: &str, t: &DataType| {
            batch
                .column_by_name(name)
                .map(|a| arrow_cast::cast(a, t))
                .transpose()
                .map_err(|_| {
                    error(
                        file,
                        Reason::SchemaMismatch,
                        format!("column '{name}' has the wrong type"),
                    )
                })?
                .ok_or_else(|| {
                    error(
                        file,
                        Reason::MissingField,
                        format!("column '{name}' is absent"),
                    )
                })
        };
        let idx = cast("task_index", &DataType::Int64)?;
        let idx = idx
            .as_any()
            .downcast_ref::<Int64Array>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        let text = cast(text_col, &DataType::Utf8)?;
        let text = text
            .as_any()
            .downcast_ref::<StringArray>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        for r in 0..batch.num_rows() {
            if idx.is_null(r) || text.is_null(r) {
                return Err(error(
                    file,
                    Reason::SchemaMismatch,
                    format!("row {r}: null task or task_index"),
                ));
            }
            let i = u64::try_from(idx.value(r)).map_err(|_| {
                error(
                    file,
                    Reason::SchemaMismatch,
                    format!("row {r}: negative task_index"),
                )
            })?;
            if out.insert(i, text.value(r).to_string()).is_some() {
                return Err(error(
                    file,
                    Reason::InvalidMetadata,
                    format!("task_index {i} appears twice"),
                ));
            }
        }
    }
    Ok(out)
}

/// Where one camera of a v3.0 episode lives: file coordinates and its time span in the mp4.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpan {
    /// `videos/<key>/chunk_index`.
    pub chunk_index: u64,
    /// `videos/<key>/file_index`.
    pub file_index: u64,
    /// Start of the episode in the concatenated mp4, seconds.
    pub from_timestamp: f64,
    /// End, seconds.
    pub to_timestamp: f64,
}

/// One row of a v3.0 `meta/episodes/chunk-XXX/file-YYY.parquet`.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMetaV3 {
    /// `episode_index`.
    pub episode_index: u64,
    /// `tasks`.
    pub tasks: Vec<String>,
    /// `length`.
    pub length: u64,
    /// `data/chunk_index`.
    pub data_chunk_index: u64,
    /// `data/file_index`.
    pub data_file_index: u64,
    /// `dataset_from_index` (global `index` of the first frame).
    pub from_index: i64,
    /// `dataset_to_index` (exclusive).
    pub to_index: i64,
    /// Per camera key.
    pub videos: BTreeMap<String, VideoSpan>,
}

/// Reads a v3.0 episodes parquet; `video_keys` are the cameras whose spans are read (columns
/// `videos/<key>/…`; a camera without them is simply absent from [`EpisodeMetaV3::videos`]).
pub fn read_episodes_parquet(
    bytes: Bytes,
    file: &str,
    video_keys: &[&str],
) -> Result<Vec<EpisodeMetaV3>, InfoError> {
    wamdata_manifests::table::catch_reader_panic(|| episodes_v3_unguarded(bytes, file, video_keys))
        .unwrap_or_else(|what| {
            Err(error(
                file,
                Reason::UnreadableTable,
                format!("corrupt Parquet ({what})"),
            ))
        })
}

fn episodes_v3_unguarded(
    bytes: Bytes,
    file: &str,
    video_keys: &[&str],
) -> Result<Vec<EpisodeMetaV3>, InfoError> {
    let unreadable = |m: String| error(file, Reason::UnreadableTable, m);
    let reader = episodes_v3_reader(bytes, file, video_keys)?;
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| unreadable(e.to_string()))?;
        let rows = V3Rows {
            batch: &batch,
            file,
        };
        for r in 0..batch.num_rows() {
            out.push(rows.episode(r, video_keys)?);
        }
    }
    Ok(out)
}

/// A reader of the columns of the episodes parquet that [`EpisodeMetaV3`] holds (each camera's
/// video columns where the file has them).
fn episodes_v3_reader(
    bytes: Bytes,
    file: &str,
    video_keys: &[&str],
) -> Result<parquet::arrow::arrow_reader::ParquetRecordBatchReader, InfoError> {
    let unreadable = |m: String| error(file, Reason::UnreadableTable, m);
    let builder = bounded_reader(bytes, file)?;
    let schema = builder.schema().clone();
    let ints = [
        "episode_index",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
    ];
    let mut wanted: Vec<String> = ints.iter().map(|s| s.to_string()).collect();
    wanted.push("tasks".into());
    for k in video_keys {
        for c in [
            "chunk_index",
            "file_index",
            "from_timestamp",
            "to_timestamp",
        ] {
            let name = format!("videos/{k}/{c}");
            if schema.index_of(&name).is_ok() {
                wanted.push(name);
            }
        }
    }
    let mut roots = Vec::new();
    for w in &wanted {
        let i = schema.index_of(w).map_err(|_| {
            error(
                file,
                Reason::MissingField,
                format!("column '{w}' is absent"),
            )
        })?;
        roots.push(i);
    }
    let mask = parquet::arrow::ProjectionMask::roots(builder.parquet_schema(), roots);
    builder
        .with_projection(mask)
        .build()
        .map_err(|e| unreadable(e.to_string()))
}

/// The rows of one batch of the episodes parquet.
struct V3Rows<'a> {
    batch: &'a arrow_array::RecordBatch,
    file: &'a str,
}

impl V3Rows<'_> {
    /// Column `name` cast to `t`, if the batch has it.
    fn col(&self, name: &str, t: &DataType) -> Result<Option<arrow_array::ArrayRef>, InfoError> {
        self.batch
            .column_by_name(name)
            .map(|a| arrow_cast::cast(a, t))
            .transpose()
            .map_err(|_| {
                error(
                    self.file,
                    Reason::SchemaMismatch,
                    format!("column '{name}' has the wrong type"),
                )
            })
    }

    /// Integer column `name` at row `r`.
    fn int(&self, name: &str, r: usize) -> Result<i64, InfoError> {
        let file = self.file;
        let a = self.col(name, &DataType::Int64)?.ok_or_else(|| {
            error(
                file,
                Reason::MissingField,
                format!("column '{name}' is absent"),
            )
        })?;
        let a = a
            .as_any()
            .downcast_ref::<Int64Array>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        if a.is_null(r) {
            return Err(error(
                file,
                Reason::SchemaMismatch,
                format!("row {r}: '{name}' is null"),
            ));
        }
        Ok(a.value(r))
    }

    /// Non-negative integer column `name` at row `r`.
    fn uint(&self, name: &str, r: usize) -> Result<u64, InfoError> {
        u64::try_from(self.int(name, r)?).map_err(|_| {
            error(
                self.file,
                Reason::SchemaMismatch,
                format!("row {r}: '{name}' is negative"),
            )
        })
    }

    /// The `tasks` list of row `r` (empty without the column or for a null list).
    fn tasks(&self, r: usize) -> Result<Vec<String>, InfoError> {
        use arrow_array::ListArray;
        let mut task_list = Vec::new();
        if let Some(t) = self.batch.column_by_name("tasks")
            && let Some(l) = t.as_any().downcast_ref::<ListArray>()
            && !l.is_null(r)
        {
            let v = arrow_cast::cast(&l.value(r), &DataType::Utf8).map_err(|_| {
                error(
                    self.file,
                    Reason::SchemaMismatch,
                    "'tasks' is not a list of strings".into(),
                )
            })?;
            if let Some(s) = v.as_any().downcast_ref::<StringArray>() {
                task_list.extend(
                    (0..s.len())
                        .filter(|&i| !s.is_null(i))
                        .map(|i| s.value(i).to_string()),
                );
            }
        }
        Ok(task_list)
    }

    /// The video spans of row `r`, for each camera whose columns the file has.
    fn videos(
        &self,
        r: usize,
        video_keys: &[&str],
    ) -> Result<BTreeMap<String, VideoSpan>, InfoError> {
        use arrow_array::Float64Array;
        let file = self.file;
        let mut videos = BTreeMap::new();
        for k in video_keys {
            let p = |c: &str| format!("videos/{k}/{c}");
            if self.batch.column_by_name(&p("from_timestamp")).is_none() {
                continue;
            }
            let f = |c: &str| -> Result<f64, InfoError> {
                let a = self
                    .col(&p(c), &DataType::Float64)?
                    .unwrap_or_else(|| unreachable!());
                let a = a
                    .as_any()
                    .downcast_ref::<Float64Array>()
                    .cloned()
                    .unwrap_or_else(|| unreachable!());
                if a.is_null(r) || !a.value(r).is_finite() {
                    return Err(error(
                        file,
                        Reason::SchemaMismatch,
                        format!("row {r}: '{}' is null or not finite", p(c)),
                    ));
                }
                Ok(a.value(r))
            };
            videos.insert(
                k.to_string(),
                VideoSpan {
                    chunk_index: self.uint(&p("chunk_index"), r)?,
                    file_index: self.uint(&p("file_index"), r)?,
                    from_timestamp: f("from_timestamp")?,
                    to_timestamp: f("to_timestamp")?,
                },
            );
        }
        Ok(videos)
    }

    /// Row `r` as an episode.
    fn episode(&self, r: usize, video_keys: &[&str]) -> Result<EpisodeMetaV3, InfoError> {
        let task_list = self.tasks(r)?;
        let videos = self.videos(r, video_keys)?;
        let from_index = self.int("dataset_from_index", r)?;
        let to_index = self.int("dataset_to_index", r)?;
        if to_index < from_index {
            return Err(error(
                self.file,
                Reason::InvalidMetadata,
                format!("row {r}: dataset_to_index {to_index} < dataset_from_index {from_index}"),
            ));
        }
        Ok(EpisodeMetaV3 {
            episode_index: self.uint("episode_index", r)?,
            tasks: task_list,
            length: self.uint("length", r)?,
            data_chunk_index: self.uint("data/chunk_index", r)?,
            data_file_index: self.uint("data/file_index", r)?,
            from_index,
            to_index,
            videos,
        })
    }
}
