//! Measuring one episode's cameras: each camera stream of the episode record decoded once into
//! episode-local metric rows ([`CameraMeasure`]), and the egocentric hand confidences. This is
//! the only part of curation that reads media; everything after it works on the measurements.
//!
//! - Video streams (`StreamRef::Video`): the camera's file between `start_s` and `end_s`
//!   ([`decode_metrics_range`]); a LeRobot v3.0 file holding many episodes is decoded from its
//!   start up to the episode's end (no seeking yet).
//! - Image sequences in TFRecords (DROID RLDS, `StreamRef::ImageSequence` with container
//!   `tfrecord`): the one record is read in place (length and CRCs checked), parsed as a
//!   `tf.train.Example`, and the feature's JPEGs decoded in order at the episode's native fps.
//! - Image topics of ROS bags (`StreamRef::ImageSequence` with container `rosbag1`, `mcap` or
//!   `sqlite3`, `feature` the topic): the messages whose log time lies in the camera's
//!   `[start_s, end_s)`, decoded to RGB8 by `wamdata_media::bag::image_frames` in log order.
//!   A camera with one image per native frame (the default camera clock) has its frame `i` at
//!   `i / native_fps`; a camera that keeps its own images on a signal or rate clock (fewer or
//!   more than the native frames) at `i / r`, its own rate `r = num_frames / duration_s`.
//!   Rows are the camera's own images either way: which one a target frame shows is the signal
//!   table's `<camera>/frame_index` (`wamdata_manifests::signals::CameraFrames`), applied by the
//!   rules, never by repeating rows here.
//! - A stream that yields fewer frames than the record's `num_frames` without a decode error
//!   (cut short) gets a [`DecodeFailure`] at its first missing frame, so `vision.undecodable`
//!   accounts for the lost frames.
//!
//! Errors name the episode, the camera and the file; the batch runner turns them into a
//! `curate.unreadable_input` drop of that episode and goes on.

use std::path::Path;

use wamdata_manifests::episode::{CameraRef, EpisodeRecord, SourceType, StreamRef};
use wamdata_media::example::{Example, feature::Kind};
use wamdata_media::tfrecord::{FOOTER_LEN, HEADER_LEN, RecordSpan, read_record_at};

use crate::episode::CameraMeasure;
use crate::vision::decode::{
    DecodeConfig, DecodeFailure, StreamMetrics, decode_metrics_range, jpeg_metrics,
};
use crate::vision::egocentric::{HandConfidences, read_confidences};

/// A camera (or the hand poses) of an episode that cannot be measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("episode {episode}, camera {camera}: {uri}: {message}")]
pub struct MeasureError {
    /// The episode id.
    pub episode: String,
    /// The camera name (`hands` for the hand confidences).
    pub camera: String,
    /// The file.
    pub uri: String,
    /// What went wrong.
    pub message: String,
}

/// Decoding settings of the measurement.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MeasureConfig {
    /// Decoder threads per stream.
    pub decoder_threads: usize,
}

/// Measures every camera of `record`, in the record's order.
pub fn measure_episode(
    record: &EpisodeRecord,
    cfg: &MeasureConfig,
) -> Result<Vec<CameraMeasure>, MeasureError> {
    record
        .cameras
        .iter()
        .map(|c| measure_camera(record, c, cfg))
        .collect()
}

/// Measures one camera of `record`.
pub fn measure_camera(
    record: &EpisodeRecord,
    camera: &CameraRef,
    cfg: &MeasureConfig,
) -> Result<CameraMeasure, MeasureError> {
    let err = |message: String| MeasureError {
        episode: record.episode_id.to_string(),
        camera: camera.name.clone(),
        uri: camera.uri.clone(),
        message,
    };
    let path = Path::new(&camera.uri);
    let (mut metrics, image_sequence) = match &camera.stream {
        StreamRef::Video { .. } => {
            let dc = DecodeConfig {
                threads: cfg.decoder_threads.max(1),
                stream_size: Some((camera.width, camera.height)),
            };
            let m = decode_metrics_range(path, &dc, camera.start_s, camera.end_s)
                .map_err(|e| err(e.message))?;
            (m, false)
        }
        StreamRef::ImageSequence {
            container,
            byte_offset,
            byte_len,
            feature,
            ..
        } if container == "tfrecord" => {
            if *byte_len < HEADER_LEN + FOOTER_LEN {
                return Err(err(format!("record of {byte_len} bytes is too short")));
            }
            let span = RecordSpan {
                offset: byte_offset + HEADER_LEN,
                len: byte_len - HEADER_LEN - FOOTER_LEN,
            };
            let mut f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
            let payload = read_record_at(&mut f, span).map_err(|e| err(e.to_string()))?;
            let ex = Example::parse(&payload).map_err(|e| err(e.to_string()))?;
            let images = match ex.feature(feature).and_then(|f| f.kind.as_ref()) {
                Some(Kind::BytesList(b)) => &b.value,
                _ => return Err(err(format!("feature '{feature}' is not a bytes list"))),
            };
            let m = jpeg_metrics(images.iter().map(Vec::as_slice), record.native_fps, path);
            (m, true)
        }
        StreamRef::ImageSequence {
            container, feature, ..
        } if wamdata_media::bag::Container::from_code(container).is_some() => {
            let m =
                bag_metrics(path, feature, camera, bag_camera_fps(record, camera)).map_err(err)?;
            (m, true)
        }
        StreamRef::ImageSequence { container, .. } => {
            return Err(err(format!(
                "image sequences in '{container}' containers are not measured yet"
            )));
        }
    };
    if metrics.failure.is_none() && (metrics.frames.len() as u64) < camera.num_frames {
        metrics.failure = Some(DecodeFailure {
            frame: metrics.frames.len() as u64,
            message: format!(
                "the stream ends after {} of the episode's {} frames",
                metrics.frames.len(),
                camera.num_frames
            ),
        });
    }
    Ok(CameraMeasure {
        role: camera.role,
        name: camera.name.clone(),
        metrics,
        expected: camera.num_frames,
        image_sequence,
    })
}

/// The metrics of a ROS bag camera: the messages of image topic `topic` whose log time lies in
/// the camera's `[start_s, end_s)`, decoded to RGB8 in log order (frame `i` at `i / fps`, as
/// for the other image sequences). A frame that does not decode ends the stream with a
/// [`DecodeFailure`]; a bag that cannot be opened is an error.
fn bag_metrics(
    path: &Path,
    topic: &str,
    camera: &CameraRef,
    fps: f64,
) -> Result<StreamMetrics, String> {
    use crate::vision::metrics::{MetricsComputer, metric_size};
    let range = (bag_ns(camera.start_s), bag_ns(camera.end_s));
    let frames =
        wamdata_media::bag::image_frames(path, topic, Some(range)).map_err(|e| e.to_string())?;
    let mut out = StreamMetrics {
        path: path.to_path_buf(),
        width: camera.width,
        height: camera.height,
        plane: metric_size(camera.width, camera.height),
        frames: Vec::new(),
        failure: None,
    };
    let (pw, ph) = out.plane;
    let mut computer = MetricsComputer::new(pw, ph);
    let mut plane = Vec::new();
    let fps = if fps > 0.0 { fps } else { 1.0 };
    for (i, f) in frames.enumerate() {
        let f = match f {
            Ok(f) if (f.width, f.height) == (camera.width, camera.height) => f,
            Ok(f) => {
                out.failure = Some(DecodeFailure {
                    frame: i as u64,
                    message: format!(
                        "image {i} is {}x{}, the camera is {}x{}",
                        f.width, f.height, camera.width, camera.height
                    ),
                });
                break;
            }
            Err(e) => {
                out.failure = Some(DecodeFailure {
                    frame: i as u64,
                    message: e.to_string(),
                });
                break;
            }
        };
        crate::vision::decode::box_resize(
            &f.rgb,
            f.width as usize,
            f.height as usize,
            &mut plane,
            pw as usize,
            ph as usize,
        );
        out.frames
            .push(computer.push_rgb(i as u64, i as f64 / fps, &plane));
    }
    Ok(out)
}

/// The rate of a bag camera's images: the recording's when the camera has one image per native
/// frame, else its own, `num_frames / duration_s`.
fn bag_camera_fps(record: &EpisodeRecord, camera: &CameraRef) -> f64 {
    if camera.num_frames == record.num_frames
        || record.duration_s.is_nan()
        || record.duration_s <= 0.0
    {
        record.native_fps
    } else {
        camera.num_frames as f64 / record.duration_s
    }
}

/// A bag camera's `start_s` / `end_s` (log time, seconds) as nanoseconds.
fn bag_ns(t: f64) -> u64 {
    if !(t.is_finite() && t > 0.0) {
        return 0;
    }
    let whole = t.floor();
    (whole as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(((t - whole) * 1e9).round() as u64)
}

/// The hand confidences of an egocentric episode (its EgoDex HDF5, the record's
/// `native_signal_uri`); `Ok(None)` for other sources.
pub fn read_hands(record: &EpisodeRecord) -> Result<Option<HandConfidences>, MeasureError> {
    if record.source_type != SourceType::Human {
        return Ok(None);
    }
    read_confidences(Path::new(&record.native_signal_uri))
        .map(Some)
        .map_err(|e| MeasureError {
            episode: record.episode_id.to_string(),
            camera: "hands".into(),
            uri: record.native_signal_uri.clone(),
            message: e.to_string(),
        })
}

/// Measurements to keep with the curated manifest: the stored metric tables, by camera.
pub fn metrics_tables(cameras: &[CameraMeasure]) -> Vec<wamdata_manifests::metrics::CameraMetrics> {
    cameras
        .iter()
        .map(|c| StreamMetrics::to_table(&c.metrics, &c.name))
        .collect()
}

/// The measurements of `record` back from its stored metric tables (matched by camera name),
/// so the rules re-run without decoding. A camera without a table is an error.
pub fn measures_from_tables(
    record: &EpisodeRecord,
    tables: &[wamdata_manifests::metrics::CameraMetrics],
) -> Result<Vec<CameraMeasure>, MeasureError> {
    record
        .cameras
        .iter()
        .map(|c| {
            let t = tables
                .iter()
                .find(|t| t.camera == c.name)
                .ok_or_else(|| MeasureError {
                    episode: record.episode_id.to_string(),
                    camera: c.name.clone(),
                    uri: c.uri.clone(),
                    message: "no stored metrics for this camera".into(),
                })?;
            Ok(CameraMeasure {
                role: c.role,
                name: c.name.clone(),
                metrics: StreamMetrics::from_table(t),
                expected: c.num_frames,
                image_sequence: matches!(c.stream, StreamRef::ImageSequence { .. }),
            })
        })
        .collect()
}
