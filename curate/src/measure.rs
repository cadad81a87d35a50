//! Measuring one episode's cameras: each camera stream of the episode record decoded once into
//! episode-local metric rows ([`CameraMeasure`]), and the egocentric hand confidences. This is
//! the only part of curation that reads media; everything after it works on the measurements.
//! Every kind of stream is read through `wamdata_media::frames` ([`stream_desc`] turns the
//! camera's `StreamRef` into media's `StreamDesc`; [`stream_metrics`] measures it):
//!
//! - Video streams (`StreamRef::Video`): the camera's file between `start_s` and `end_s`; an
//!   episode late in a LeRobot v3.0 file holding many is reached by seeking to the key frame
//!   before its start, not by decoding the file from its start.
//! - Image sequences in TFRecords (DROID RLDS, `StreamRef::ImageSequence` with container
//!   `tfrecord`): the one record is read in place (length and CRCs checked), parsed as a
//!   `tf.train.Example`, and the feature's JPEGs decoded in order at the episode's native fps.
//! - Image topics of ROS bags (`StreamRef::ImageSequence` with container `rosbag1`, `mcap` or
//!   `sqlite3`, `feature` the topic): the messages whose log time lies in the camera's
//!   `[start_s, end_s)`, decoded to RGB8 in log order; every image must have the camera's size.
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
use wamdata_media::frames::StreamDesc;

use crate::episode::CameraMeasure;
use crate::vision::decode::{DecodeConfig, DecodeFailure, StreamMetrics, stream_metrics};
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
    let desc = stream_desc(camera).map_err(err)?;
    let (still_fps, declared) = match &desc {
        StreamDesc::Video { .. } => (0.0, Some((camera.width, camera.height))),
        StreamDesc::TfRecordImages { .. } => (record.native_fps, None),
        StreamDesc::BagTopic { .. } => {
            let fps = bag_camera_fps(record, camera);
            let fps = if fps > 0.0 { fps } else { 1.0 };
            (fps, Some((camera.width, camera.height)))
        }
    };
    let dc = DecodeConfig {
        threads: cfg.decoder_threads.max(1),
        stream_size: declared,
    };
    let mut metrics = stream_metrics(&desc, &dc, still_fps).map_err(|e| err(e.message))?;
    let image_sequence = desc.is_image_sequence();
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

/// Where the frames of `camera` are, for `wamdata_media::frames`: the manifest's stream
/// reference in media's terms (the TFRecord framing and the bag clock are worked out there).
pub fn stream_desc(camera: &CameraRef) -> Result<StreamDesc, String> {
    match &camera.stream {
        StreamRef::Video { .. } => Ok(StreamDesc::video(&camera.uri, camera.start_s, camera.end_s)),
        StreamRef::ImageSequence {
            container,
            byte_offset,
            byte_len,
            feature,
            ..
        } => StreamDesc::image_sequence(
            &camera.uri,
            container,
            *byte_offset,
            *byte_len,
            feature,
            camera.start_s,
            camera.end_s,
        ),
    }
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
