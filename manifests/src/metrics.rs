//! The per-camera vision metrics table (`metrics/<episode>/<camera>.parquet`, written by curate):
//! one row per decoded frame of one camera stream with the picture metrics the vision rules read,
//! so that the rules can be re-run and tuned without decoding again.
//!
//! Columns: `frame_index` (int64, the frame's index in its video file), `pts_s` (float64), then
//! the metrics as float32 (`mean`, `std`, `dark_frac`, `sat_frac`, `colour_spread`,
//! `channel_std`, `sharpness`, `diff_mad`, `hist_dist`, `struct_change`; `NaN` where a difference
//! metric has no previous frame), `exact_repeat` (bool) and, from schema version 2,
//! `repeat_lag` (uint8: which of the previous [`MAX_REPEAT_LAG`] frames the plane repeats bit for
//! bit, 0 for none; a version-1 table reads as `1` where `exact_repeat`, else `0`). The schema
//! metadata names the video
//! (`wamdata.video`), the camera (`wamdata.camera`), the stream and metric-plane sizes
//! (`wamdata.stream_size`, `wamdata.plane_size`, `WxH`) and, when decoding failed part-way, the
//! failing frame and message (`wamdata.decode_failure_frame`, `wamdata.decode_failure`).

use std::sync::Arc;

use arrow_array::{
    ArrayRef, BooleanArray, Float32Array, Float64Array, Int64Array, RecordBatch, UInt8Array,
};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use bytes::Bytes;

use crate::table::{self, Columns, TableError, TableErrorKind, TableSpec};

/// Identity of the metrics table.
pub const METRICS_TABLE: TableSpec = TableSpec {
    name: "vision_metrics",
    version: 2,
};

/// Schema metadata key: the video file the rows come from.
pub const META_VIDEO: &str = "wamdata.video";
/// Schema metadata key: the camera name.
pub const META_CAMERA: &str = "wamdata.camera";
/// Schema metadata key: the stream's size (`WxH`).
pub const META_STREAM_SIZE: &str = "wamdata.stream_size";
/// Schema metadata key: the metric plane's size (`WxH`).
pub const META_PLANE_SIZE: &str = "wamdata.plane_size";
/// Schema metadata key: the frame at which decoding failed.
pub const META_FAILURE_FRAME: &str = "wamdata.decode_failure_frame";
/// Schema metadata key: the decoder's message.
pub const META_FAILURE: &str = "wamdata.decode_failure";
/// How far back [`FrameMetrics::repeat_lag`] looks for a bit-exact repeat: lossy encoders code a
/// frozen picture so that it repeats a frame two or four back (SVT-AV1 at GOP 2: every other
/// frame a key frame; x264's B-frame pyramid) while it rarely repeats the frame just before
/// (docs/research/frozen-under-lossy-codecs.md).
pub const MAX_REPEAT_LAG: u8 = 4;

/// The picture metrics of one decoded frame (computed by `wamdata-curate`'s vision metrics).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMetrics {
    /// 0-based index of the frame in its stream (decode output order).
    pub frame: u64,
    /// Presentation time in seconds.
    pub pts_s: f64,
    /// Mean luma (BT.601, 0–255).
    pub mean: f32,
    /// Standard deviation of luma.
    pub std: f32,
    /// Fraction of pixels with luma below 25.
    pub dark_frac: f32,
    /// Fraction of pixels with luma above 235.
    pub sat_frac: f32,
    /// Colour spread: mean plus standard deviation over pixels of `max(r, g, b) − min(r, g, b)`.
    pub colour_spread: f32,
    /// The largest standard deviation of the three RGB channels (low for one solid colour).
    pub channel_std: f32,
    /// Sharpness: variance of the 4-neighbour Laplacian of luma.
    pub sharpness: f32,
    /// Mean absolute luma difference to the previous frame (`NaN` for none).
    pub diff_mad: f32,
    /// The metric plane is byte-identical to the previous frame's.
    pub exact_repeat: bool,
    /// The smallest `k` in `1..=`[`MAX_REPEAT_LAG`] such that the metric plane is
    /// byte-identical to that of the frame `k` back in the same stream; 0 when none is
    /// (`exact_repeat` ⇔ `repeat_lag == 1`).
    pub repeat_lag: u8,
    /// Total-variation distance (0–1) between the luma histograms of this and the previous
    /// frame (`NaN` for none).
    pub hist_dist: f32,
    /// Structural change to the previous frame: `1 − NCC` of the mean-removed luma planes (`NaN`
    /// with no previous frame or a flat plane).
    pub struct_change: f32,
}

/// The metrics of one camera stream.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMetrics {
    /// The video file (path or URI).
    pub video: String,
    /// The camera's name.
    pub camera: String,
    /// The stream's size.
    pub stream_size: (u32, u32),
    /// The metric plane's size.
    pub plane_size: (u32, u32),
    /// `(frame, message)` when decoding failed part-way; the rows stop there.
    pub failure: Option<(u64, String)>,
    /// One row per decoded frame.
    pub frames: Vec<FrameMetrics>,
}

const F32_COLUMNS: [&str; 10] = [
    "mean",
    "std",
    "dark_frac",
    "sat_frac",
    "colour_spread",
    "channel_std",
    "sharpness",
    "diff_mad",
    "hist_dist",
    "struct_change",
];

fn f32_of(m: &FrameMetrics, k: usize) -> f32 {
    [
        m.mean,
        m.std,
        m.dark_frac,
        m.sat_frac,
        m.colour_spread,
        m.channel_std,
        m.sharpness,
        m.diff_mad,
        m.hist_dist,
        m.struct_change,
    ][k]
}

fn size(s: (u32, u32)) -> String {
    format!("{}x{}", s.0, s.1)
}

fn parse_size(s: &str) -> Option<(u32, u32)> {
    let (w, h) = s.split_once('x')?;
    Some((w.parse().ok()?, h.parse().ok()?))
}

/// The Arrow schema of a metrics table, with the stream's metadata.
pub fn metrics_schema(t: &CameraMetrics) -> SchemaRef {
    let mut fields = vec![
        Field::new("frame_index", DataType::Int64, false),
        Field::new("pts_s", DataType::Float64, false),
    ];
    fields.extend(
        F32_COLUMNS
            .iter()
            .map(|n| Field::new(*n, DataType::Float32, false)),
    );
    fields.push(Field::new("exact_repeat", DataType::Boolean, false));
    fields.push(Field::new("repeat_lag", DataType::UInt8, false));
    let base = table::versioned_schema(METRICS_TABLE, fields);
    let mut meta = base.metadata().clone();
    meta.insert(META_VIDEO.to_string(), t.video.clone());
    meta.insert(META_CAMERA.to_string(), t.camera.clone());
    meta.insert(META_STREAM_SIZE.to_string(), size(t.stream_size));
    meta.insert(META_PLANE_SIZE.to_string(), size(t.plane_size));
    if let Some((frame, message)) = &t.failure {
        meta.insert(META_FAILURE_FRAME.to_string(), frame.to_string());
        meta.insert(META_FAILURE.to_string(), message.clone());
    }
    Arc::new(Schema::new(base.fields().clone()).with_metadata(meta))
}

/// Serialises a metrics table to Parquet bytes.
pub fn write_metrics(t: &CameraMetrics, file: &str) -> Result<Vec<u8>, TableError> {
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from_iter_values(
            t.frames.iter().map(|m| m.frame as i64),
        )),
        Arc::new(Float64Array::from_iter_values(
            t.frames.iter().map(|m| m.pts_s),
        )),
    ];
    for k in 0..F32_COLUMNS.len() {
        columns.push(Arc::new(Float32Array::from_iter_values(
            t.frames.iter().map(|m| f32_of(m, k)),
        )));
    }
    columns.push(Arc::new(BooleanArray::from_iter(
        t.frames.iter().map(|m| Some(m.exact_repeat)),
    )));
    columns.push(Arc::new(UInt8Array::from_iter_values(
        t.frames.iter().map(|m| m.repeat_lag),
    )));
    let batch = RecordBatch::try_new(metrics_schema(t), columns)
        .map_err(|e| TableError::new(file, TableErrorKind::Arrow(e.to_string())))?;
    table::write_parquet(&batch, file)
}

/// Reads a metrics table back.
pub fn read_metrics(bytes: Bytes, file: &str) -> Result<CameraMetrics, TableError> {
    let (schema, batches) = table::read_parquet_with_schema(bytes, METRICS_TABLE, file, None)?;
    let meta = schema.metadata();
    let missing = |key: &str| {
        TableError::new(
            file,
            TableErrorKind::MissingColumn(format!("schema metadata {key}")),
        )
    };
    let get = |key: &str| meta.get(key).cloned().ok_or_else(|| missing(key));
    let sized = |key: &str| -> Result<(u32, u32), TableError> {
        parse_size(&get(key)?).ok_or_else(|| {
            TableError::new(
                file,
                TableErrorKind::Invalid {
                    row: 0,
                    episode: String::new(),
                    message: format!("schema metadata {key} is not WxH"),
                },
            )
        })
    };
    let failure = match meta.get(META_FAILURE_FRAME) {
        None => None,
        Some(f) => Some((
            f.parse::<u64>().map_err(|_| missing(META_FAILURE_FRAME))?,
            meta.get(META_FAILURE).cloned().unwrap_or_default(),
        )),
    };
    let mut frames = Vec::new();
    for batch in &batches {
        let c = Columns::of_batch(batch, file);
        let idx = c.int64("frame_index")?;
        let pts = c.float64("pts_s")?;
        let floats = F32_COLUMNS
            .iter()
            .map(|n| {
                Ok(table::downcast::<Float32Array>(&c.get(
                    n,
                    &DataType::Float32,
                    false,
                )?))
            })
            .collect::<Result<Vec<_>, TableError>>()?;
        let rep: BooleanArray =
            table::downcast(&c.get("exact_repeat", &DataType::Boolean, false)?);
        // version 1 has no lag column: a repeat there is a repeat of the previous frame
        let lag: Option<UInt8Array> = if batch.schema().field_with_name("repeat_lag").is_ok() {
            Some(table::downcast(&c.get(
                "repeat_lag",
                &DataType::UInt8,
                false,
            )?))
        } else {
            None
        };
        for row in 0..batch.num_rows() {
            let v = |k: usize| floats[k].value(row);
            let frame = u64::try_from(idx.value(row)).map_err(|_| {
                TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: String::new(),
                        message: format!("negative frame_index {}", idx.value(row)),
                    },
                )
            })?;
            frames.push(FrameMetrics {
                frame,
                pts_s: pts.value(row),
                mean: v(0),
                std: v(1),
                dark_frac: v(2),
                sat_frac: v(3),
                colour_spread: v(4),
                channel_std: v(5),
                sharpness: v(6),
                diff_mad: v(7),
                exact_repeat: rep.value(row),
                repeat_lag: lag
                    .as_ref()
                    .map_or(u8::from(rep.value(row)), |l| l.value(row)),
                hist_dist: v(8),
                struct_change: v(9),
            });
        }
    }
    Ok(CameraMetrics {
        video: get(META_VIDEO)?,
        camera: get(META_CAMERA)?,
        stream_size: sized(META_STREAM_SIZE)?,
        plane_size: sized(META_PLANE_SIZE)?,
        failure,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(failure: bool) -> CameraMetrics {
        let frames = (0..5)
            .map(|i| FrameMetrics {
                frame: i,
                pts_s: i as f64 / 30.0,
                mean: 100.0 + i as f32,
                std: 12.5,
                dark_frac: 0.01,
                sat_frac: 0.0,
                colour_spread: 30.0,
                channel_std: 14.0,
                sharpness: 210.0,
                diff_mad: if i == 0 { f32::NAN } else { 0.5 },
                exact_repeat: i == 3,
                repeat_lag: match i {
                    3 => 1,
                    4 => 3,
                    _ => 0,
                },
                hist_dist: if i == 0 { f32::NAN } else { 0.02 },
                struct_change: if i == 0 { f32::NAN } else { 0.01 },
            })
            .collect();
        CameraMetrics {
            video: "robocoin/x/videos/chunk-000/observation.images.cam_high/episode_000000.mp4"
                .into(),
            camera: "observation.images.cam_high".into(),
            stream_size: (160, 120),
            plane_size: (96, 72),
            failure: failure.then(|| (5, "decoding failed at frame 5: invalid data".to_string())),
            frames,
        }
    }

    /// Equality with NaN compared bitwise.
    fn same(a: &CameraMetrics, b: &CameraMetrics) -> bool {
        let bits = |m: &FrameMetrics| {
            (
                m.frame,
                m.pts_s.to_bits(),
                (0..F32_COLUMNS.len())
                    .map(|k| f32_of(m, k).to_bits())
                    .collect::<Vec<_>>(),
                m.exact_repeat,
                m.repeat_lag,
            )
        };
        a.video == b.video
            && a.camera == b.camera
            && a.stream_size == b.stream_size
            && a.plane_size == b.plane_size
            && a.failure == b.failure
            && a.frames.iter().map(bits).eq(b.frames.iter().map(bits))
    }

    #[test]
    fn round_trip() {
        for failure in [false, true] {
            let t = sample(failure);
            let bytes = write_metrics(&t, "m.parquet").unwrap();
            let back = read_metrics(Bytes::from(bytes), "m.parquet").unwrap();
            assert!(same(&t, &back), "{t:?}\n{back:?}");
        }
    }

    #[test]
    fn another_table_is_refused() {
        let bytes = crate::rejects::write_rejects(&[], "r.parquet").unwrap();
        let e = read_metrics(Bytes::from(bytes), "r.parquet").unwrap_err();
        assert!(matches!(e.kind, TableErrorKind::WrongTable { .. }), "{e}");
    }
}
