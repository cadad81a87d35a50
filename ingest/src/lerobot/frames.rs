//! The per-frame table of one LeRobot v2.x episode (`data/chunk-XXX/episode_YYYYYY.parquet`):
//! timestamps, frame indices, task indices and the requested vector features as f64, checked
//! against `info.json` — widths (FixedSizeList or List rows of the declared width), nulls, NaN/Inf,
//! strictly increasing timestamps — with a reason code and a message naming the file, field and
//! frame on the first violation. Only the needed columns are read (Parquet projection), and the
//! declared row count is bounded before anything is allocated.
//!
//! A v3.0 data file holds many episodes: [`read_episode_rows`] reads the rows of one episode,
//! selected by the global `index` column (`dataset_from_index..dataset_to_index` of the
//! episodes parquet), and checks the rest on those rows only.

use std::collections::BTreeMap;

use arrow_array::{
    Array, ArrayRef, FixedSizeListArray, Float64Array, LargeListArray, ListArray, RecordBatch,
};
use arrow_schema::DataType;
use bytes::Bytes;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use wamdata_manifests::Reason;
use wamdata_manifests::table;

use super::info::LeRobotInfo;

/// The most frames one episode file may declare (≈ 92 hours at 30 fps).
pub const MAX_FRAMES: i64 = 10_000_000;

/// A frame table that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: field '{field}': {message}")]
pub struct FrameError {
    /// The parquet file.
    pub file: String,
    /// The offending column (or `<file>`).
    pub field: String,
    /// The reason code.
    pub reason: Reason,
    /// What is wrong, with the frame where it is.
    pub message: String,
}

/// One vector feature of an episode: `frames × width` values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct NativeField {
    /// Values per frame.
    pub width: usize,
    /// The values.
    pub values: Vec<f64>,
}

impl NativeField {
    /// The values of frame `f`.
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.width..(f + 1) * self.width]
    }
}

/// The checked per-frame table of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeFrames {
    /// Seconds from the episode start, strictly increasing.
    pub timestamps: Vec<f64>,
    /// `frame_index` column.
    pub frame_index: Vec<i64>,
    /// `task_index` column (empty when the file has none).
    pub task_index: Vec<i64>,
    /// The requested vector features.
    pub fields: BTreeMap<String, NativeField>,
}

impl EpisodeFrames {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.timestamps.len()
    }
    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.timestamps.is_empty()
    }
}

/// Reads and checks an episode's frames; `fields` are the vector features to load (each must be
/// declared in `info.json`). Corrupt files that make the Parquet reader panic are errors too.
pub fn read_episode_frames(
    bytes: Bytes,
    file: &str,
    info: &LeRobotInfo,
    fields: &[&str],
) -> Result<EpisodeFrames, FrameError> {
    read_guarded(bytes, file, info, fields, None)
}

/// Reads and checks the rows of one episode of a v3.0 multi-episode file: those whose global
/// `index` is in `index_range` (they must be contiguous and all present). `first_row`, the
/// episode's row position in the file when known (its `from` index minus the file's first),
/// lets the reader decode only those rows; when the rows there do not carry the expected
/// indices the whole file is searched instead.
pub fn read_episode_rows(
    bytes: Bytes,
    file: &str,
    info: &LeRobotInfo,
    fields: &[&str],
    index_range: std::ops::Range<i64>,
    first_row: Option<u64>,
) -> Result<EpisodeFrames, FrameError> {
    if let Some(first) = first_row {
        let hinted = table::catch_reader_panic(|| {
            read_unguarded(
                bytes.clone(),
                file,
                info,
                fields,
                Some(index_range.clone()),
                Some(first),
            )
        });
        if let Ok(Ok(frames)) = hinted {
            return Ok(frames);
        }
    }
    read_guarded(bytes, file, info, fields, Some(index_range))
}

fn read_guarded(
    bytes: Bytes,
    file: &str,
    info: &LeRobotInfo,
    fields: &[&str],
    range: Option<std::ops::Range<i64>>,
) -> Result<EpisodeFrames, FrameError> {
    table::catch_reader_panic(|| read_unguarded(bytes, file, info, fields, range, None))
        .unwrap_or_else(|what| {
            Err(FrameError {
                file: file.to_string(),
                field: "<file>".into(),
                reason: Reason::UnreadableTable,
                message: format!("corrupt Parquet ({what})"),
            })
        })
}

fn read_unguarded(
    bytes: Bytes,
    file: &str,
    info: &LeRobotInfo,
    fields: &[&str],
    range: Option<std::ops::Range<i64>>,
    first_row: Option<u64>,
) -> Result<EpisodeFrames, FrameError> {
    let (batches, has_task) = read_batches(bytes, file, fields, range, first_row)?;
    let rows = batches.iter().map(|b| b.num_rows() as i64).sum::<i64>();
    let timestamps = read_timestamps(&batches, file, rows)?;
    let frame_index = ints(&batches, file, "frame_index", rows)?;
    let task_index = if has_task {
        ints(&batches, file, "task_index", rows)?
    } else {
        vec![]
    };
    let out_fields = native_fields(&batches, file, info, fields, timestamps.len())?;
    Ok(EpisodeFrames {
        timestamps,
        frame_index,
        task_index,
        fields: out_fields,
    })
}

/// A failure reading `file` at `field`.
fn frame_error(file: &str, field: &str, reason: Reason, message: String) -> FrameError {
    FrameError {
        file: file.to_string(),
        field: field.to_string(),
        reason,
        message,
    }
}

/// The batches of the columns an episode reads (`range`: its rows of a shared file, from
/// `first_row` when known), and whether the file has a `task_index` column.
fn read_batches(
    bytes: Bytes,
    file: &str,
    fields: &[&str],
    range: Option<std::ops::Range<i64>>,
    first_row: Option<u64>,
) -> Result<(Vec<RecordBatch>, bool), FrameError> {
    let err = |field: &str, reason, message: String| frame_error(file, field, reason, message);
    let unreadable = |e: parquet::errors::ParquetError| {
        err(
            "<file>",
            Reason::UnreadableTable,
            format!("not a readable Parquet file: {e}"),
        )
    };
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes).map_err(unreadable)?;
    let rows = builder.metadata().file_metadata().num_rows();
    if !(0..=MAX_FRAMES).contains(&rows) {
        return Err(err(
            "<file>",
            Reason::AbsurdSize,
            format!("declares {rows} rows, beyond the bound of {MAX_FRAMES}"),
        ));
    }
    let schema = builder.schema().clone();
    let mut wanted: Vec<&str> = vec!["timestamp", "frame_index"];
    let has_task = schema.index_of("task_index").is_ok();
    if has_task {
        wanted.push("task_index");
    }
    if range.is_some() {
        wanted.push("index");
    }
    wanted.extend_from_slice(fields);
    let mut roots = Vec::new();
    for name in &wanted {
        let idx = schema.index_of(name).map_err(|_| {
            err(
                name,
                Reason::MissingField,
                "column is absent from the episode file".into(),
            )
        })?;
        roots.push(idx);
    }
    let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
    let mut builder = builder;
    if let (Some(r), Some(first)) = (&range, first_row) {
        let len = u64::try_from(r.end - r.start).unwrap_or(0);
        if first.saturating_add(len) <= rows as u64 {
            use parquet::arrow::arrow_reader::{RowSelection, RowSelector};
            builder = builder.with_row_selection(RowSelection::from(vec![
                RowSelector::skip(first as usize),
                RowSelector::select(len as usize),
            ]));
        }
    }
    let reader = builder
        .with_projection(mask)
        .with_batch_size(64 * 1024)
        .build()
        .map_err(unreadable)?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| err("<file>", Reason::UnreadableTable, e.to_string()))?;
    let batches = match range {
        None => batches,
        Some(r) => select_rows(batches, &r, file)?,
    };
    Ok((batches, has_task))
}

/// The batches' arrays of column `name`.
fn column(batches: &[RecordBatch], name: &str) -> Vec<ArrayRef> {
    batches
        .iter()
        .filter_map(|b| b.column_by_name(name).cloned())
        .collect()
}

/// Column `name` cast to `want`.
fn scalars(
    batches: &[RecordBatch],
    file: &str,
    name: &str,
    want: DataType,
) -> Result<Vec<ArrayRef>, FrameError> {
    column(batches, name)
        .into_iter()
        .map(|a| {
            arrow_cast::cast(&a, &want).map_err(|_| {
                frame_error(
                    file,
                    name,
                    Reason::SchemaMismatch,
                    format!("type {} is not numeric", a.data_type()),
                )
            })
        })
        .collect()
}

/// The `timestamp` column: finite, strictly increasing, no nulls.
fn read_timestamps(batches: &[RecordBatch], file: &str, rows: i64) -> Result<Vec<f64>, FrameError> {
    let err = |field: &str, reason, message: String| frame_error(file, field, reason, message);
    let mut timestamps = Vec::with_capacity(rows as usize);
    for a in scalars(batches, file, "timestamp", DataType::Float64)? {
        let a = a
            .as_any()
            .downcast_ref::<Float64Array>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        for i in 0..a.len() {
            if a.is_null(i) {
                return Err(err(
                    "timestamp",
                    Reason::SchemaMismatch,
                    format!("null at frame {}", timestamps.len()),
                ));
            }
            timestamps.push(a.value(i));
        }
    }
    for (f, w) in timestamps.windows(2).enumerate() {
        if !(w[0].is_finite() && w[1].is_finite()) {
            return Err(err(
                "timestamp",
                Reason::NonFiniteValue,
                format!("not finite near frame {f}"),
            ));
        }
        if w[1] == w[0] {
            return Err(err(
                "timestamp",
                Reason::DuplicateTimestamps,
                format!("frames {f} and {} share {}", f + 1, w[0]),
            ));
        }
        if w[1] < w[0] {
            return Err(err(
                "timestamp",
                Reason::NonMonotonicTimestamps,
                format!("goes back from {} to {} at frame {}", w[0], w[1], f + 1),
            ));
        }
    }
    Ok(timestamps)
}

/// An integer column without nulls.
fn ints(
    batches: &[RecordBatch],
    file: &str,
    name: &str,
    rows: i64,
) -> Result<Vec<i64>, FrameError> {
    let mut out = Vec::with_capacity(rows as usize);
    for a in scalars(batches, file, name, DataType::Int64)? {
        let a = a
            .as_any()
            .downcast_ref::<arrow_array::Int64Array>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        if a.null_count() > 0 {
            return Err(frame_error(
                file,
                name,
                Reason::SchemaMismatch,
                "null values".into(),
            ));
        }
        out.extend_from_slice(a.values());
    }
    Ok(out)
}

/// The native vector fields, each `width` wide as `meta/info.json` declares, finite.
fn native_fields(
    batches: &[RecordBatch],
    file: &str,
    info: &LeRobotInfo,
    fields: &[&str],
    frames: usize,
) -> Result<BTreeMap<String, NativeField>, FrameError> {
    let err = |field: &str, reason, message: String| frame_error(file, field, reason, message);
    let mut out_fields = BTreeMap::new();
    for name in fields {
        let feature = info.features.get(*name).ok_or_else(|| {
            err(
                name,
                Reason::SchemaMismatch,
                "not declared in meta/info.json".into(),
            )
        })?;
        let width = usize::try_from(feature.width()).unwrap_or(usize::MAX);
        let mut values = Vec::with_capacity(width.saturating_mul(frames));
        for a in column(batches, name) {
            append_vectors(&a, width, &mut values)
                .map_err(|(reason, message)| err(name, reason, message))?;
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(err(
                name,
                Reason::NonFiniteValue,
                format!(
                    "frame {} component {} is {}",
                    i / width.max(1),
                    i % width.max(1),
                    values[i]
                ),
            ));
        }
        out_fields.insert((*name).to_string(), NativeField { width, values });
    }
    Ok(out_fields)
}

/// Keeps the rows whose `index` lies in `r`; they must be contiguous and complete.
fn select_rows(
    batches: Vec<arrow_array::RecordBatch>,
    r: &std::ops::Range<i64>,
    file: &str,
) -> Result<Vec<arrow_array::RecordBatch>, FrameError> {
    let bad = |m: String| frame_error(file, "index", Reason::SchemaMismatch, m);
    let mut out = Vec::new();
    let mut next = r.start;
    for b in batches {
        let idx = b
            .column_by_name("index")
            .ok_or_else(|| bad("no 'index' column".into()))?;
        let idx = arrow_cast::cast(idx, &DataType::Int64).map_err(|e| bad(e.to_string()))?;
        let idx = idx
            .as_any()
            .downcast_ref::<arrow_array::Int64Array>()
            .ok_or_else(|| bad("'index' is not an integer column".into()))?;
        let mut start = None;
        let mut len = 0;
        for i in 0..idx.len() {
            if idx.is_null(i) {
                return Err(bad(format!("null index at row {i}")));
            }
            let v = idx.value(i);
            if next > r.start && next < r.end && !r.contains(&v) {
                return Err(bad(format!(
                    "index {v} where {next} was expected: the episode's rows are not contiguous"
                )));
            }
            if r.contains(&v) {
                if v != next {
                    return Err(bad(format!(
                        "index {v} where {next} was expected: the episode's rows are not contiguous"
                    )));
                }
                next += 1;
                start.get_or_insert(i);
                len += 1;
            }
        }
        if let Some(s) = start {
            out.push(b.slice(s, len));
        }
    }
    if next != r.end {
        return Err(bad(format!(
            "rows with index {}..{} expected, the file holds up to {}",
            r.start, r.end, next
        )));
    }
    Ok(out)
}

/// Appends the rows of a vector column (FixedSizeList, List, LargeList or a scalar of width 1)
/// as f64, checking each row's width.
fn append_vectors(a: &ArrayRef, width: usize, out: &mut Vec<f64>) -> Result<(), (Reason, String)> {
    let first_frame = out.len() / width.max(1);
    let as_f64 = |child: &ArrayRef| -> Result<Float64Array, (Reason, String)> {
        let c = arrow_cast::cast(child, &DataType::Float64).map_err(|_| {
            (
                Reason::SchemaMismatch,
                format!("element type {} is not numeric", child.data_type()),
            )
        })?;
        let c = c
            .as_any()
            .downcast_ref::<Float64Array>()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        if c.null_count() > 0 {
            return Err((Reason::SchemaMismatch, "null elements".into()));
        }
        Ok(c)
    };
    let check_nulls = |a: &dyn Array| -> Result<(), (Reason, String)> {
        match (0..a.len()).find(|&i| a.is_null(i)) {
            Some(i) => Err((
                Reason::SchemaMismatch,
                format!("null at frame {}", first_frame + i),
            )),
            None => Ok(()),
        }
    };
    match a.data_type() {
        DataType::FixedSizeList(_, n) => {
            let l = a
                .as_any()
                .downcast_ref::<FixedSizeListArray>()
                .cloned()
                .unwrap_or_else(|| unreachable!());
            check_nulls(&l)?;
            if usize::try_from(*n).ok() != Some(width) {
                return Err((
                    Reason::SchemaMismatch,
                    format!("vectors of width {n}, info.json declares {width}"),
                ));
            }
            // A sliced FixedSizeListArray holds its values already sliced (offset() is always 0).
            let v = as_f64(&l.values().slice(0, l.len() * width))?;
            out.extend_from_slice(v.values());
        }
        DataType::List(_) | DataType::LargeList(_) => {
            let (offsets, child): (Vec<usize>, ArrayRef) =
                match a.as_any().downcast_ref::<ListArray>() {
                    Some(l) => {
                        check_nulls(l)?;
                        (
                            l.value_offsets().iter().map(|o| *o as usize).collect(),
                            l.values().clone(),
                        )
                    }
                    None => {
                        let l = a
                            .as_any()
                            .downcast_ref::<LargeListArray>()
                            .cloned()
                            .unwrap_or_else(|| unreachable!());
                        check_nulls(&l)?;
                        (
                            l.value_offsets().iter().map(|o| *o as usize).collect(),
                            l.values().clone(),
                        )
                    }
                };
            let v = as_f64(&child)?;
            for (r, w) in offsets.windows(2).enumerate() {
                if w[1] - w[0] != width {
                    return Err((
                        Reason::SchemaMismatch,
                        format!(
                            "frame {} has {} values, info.json declares {width}",
                            first_frame + r,
                            w[1] - w[0]
                        ),
                    ));
                }
                out.extend_from_slice(&v.values()[w[0]..w[1]]);
            }
        }
        _ if width == 1 => {
            check_nulls(a.as_ref())?;
            out.extend_from_slice(as_f64(a)?.values());
        }
        other => {
            return Err((
                Reason::SchemaMismatch,
                format!("type {other} is not a vector of width {width}"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn batch(index: &[i64], value: &[f64]) -> arrow_array::RecordBatch {
        arrow_array::RecordBatch::try_from_iter([
            (
                "index",
                Arc::new(arrow_array::Int64Array::from(index.to_vec())) as ArrayRef,
            ),
            (
                "value",
                Arc::new(Float64Array::from(value.to_vec())) as ArrayRef,
            ),
        ])
        .unwrap()
    }

    fn values(batches: &[arrow_array::RecordBatch]) -> Vec<f64> {
        batches
            .iter()
            .flat_map(|b| {
                let a = b.column_by_name("value").unwrap();
                let a = a.as_any().downcast_ref::<Float64Array>().unwrap();
                a.values().to_vec()
            })
            .collect()
    }

    #[test]
    fn an_episodes_rows_are_selected_by_their_global_index() {
        let b = vec![
            batch(&[3, 4, 5], &[0.3, 0.4, 0.5]),
            batch(&[6, 7], &[0.6, 0.7]),
        ];
        let got = select_rows(b, &(4..7), "f").unwrap();
        assert_eq!(values(&got), [0.4, 0.5, 0.6]);
    }

    #[test]
    fn another_episodes_row_between_an_episodes_rows_is_an_error_not_its_data() {
        // rows 5 and 6 of the episode with a row of another episode (index 99) between them:
        // slicing from the first match would hand the episode row 99's values as its frame 1
        for b in [
            vec![batch(&[5, 99, 6], &[0.5, 9.9, 0.6])],
            vec![batch(&[5, 99], &[0.5, 9.9]), batch(&[6], &[0.6])],
        ] {
            match select_rows(b, &(5..7), "f") {
                Err(e) => assert!(e.message.contains("contiguous"), "{e}"),
                Ok(got) => panic!("selected {:?}", values(&got)),
            }
        }
    }
}
