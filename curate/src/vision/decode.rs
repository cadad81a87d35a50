//! Decoding a camera stream into [`FrameMetrics`], one frame at a time (memory bounded by one
//! frame and one metric plane, whatever the video's length).

use std::path::{Path, PathBuf};

use wamdata_media::MediaErrorKind;
use wamdata_media::video::{DecodeOptions, PixelFormat, VideoReader};

use super::metrics::{FrameMetrics, MetricsComputer, metric_size};

/// How a stream is decoded for the metrics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeConfig {
    /// Decoder threads (1: run several streams at once instead).
    pub threads: usize,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        DecodeConfig { threads: 1 }
    }
}

/// Where decoding stopped on a corrupt or truncated stream.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeFailure {
    /// Frames decoded before the failure (the failing frame's index).
    pub frame: u64,
    /// What the decoder said.
    pub message: String,
}

/// The metrics of one camera stream.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamMetrics {
    /// The file.
    pub path: PathBuf,
    /// Stream size.
    pub width: u32,
    /// Stream size.
    pub height: u32,
    /// The metric plane's size.
    pub plane: (u32, u32),
    /// One row per decoded frame.
    pub frames: Vec<FrameMetrics>,
    /// Set when decoding failed part-way (the rows before it are kept).
    pub failure: Option<DecodeFailure>,
}

/// A stream that cannot be opened at all.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot open the video for the vision metrics: {message}")]
pub struct OpenError {
    /// The file.
    pub path: String,
    /// Why.
    pub message: String,
}

/// Decodes `path` (strictly: bitstream errors are failures, not concealed) and computes the
/// metrics of every frame. A decode error mid-stream ends the rows and sets
/// [`StreamMetrics::failure`]; only a file that cannot be opened is an `Err`.
pub fn decode_metrics(path: &Path, cfg: &DecodeConfig) -> Result<StreamMetrics, OpenError> {
    let open_err = |message: String| OpenError {
        path: path.display().to_string(),
        message,
    };
    let probe =
        VideoReader::open(path, &DecodeOptions::default()).map_err(|e| open_err(e.to_string()))?;
    let (width, height) = (probe.info().width, probe.info().height);
    drop(probe);
    let plane = metric_size(width, height);
    let mut reader = VideoReader::open(
        path,
        &DecodeOptions {
            threads: cfg.threads,
            format: PixelFormat::Rgb24,
            size: Some(plane),
            strict: true,
        },
    )
    .map_err(|e| open_err(e.to_string()))?;
    let mut computer = MetricsComputer::new(plane.0, plane.1);
    let mut buf = Vec::new();
    let mut frames = Vec::new();
    let mut failure = None;
    loop {
        match reader.read_into(&mut buf) {
            Ok(Some(meta)) => frames.push(computer.push_rgb(meta.index, meta.pts_s, &buf)),
            Ok(None) => break,
            Err(e) => {
                let frame = match &e.kind {
                    MediaErrorKind::Decode { frame, .. } => *frame,
                    _ => frames.len() as u64,
                };
                failure = Some(DecodeFailure {
                    frame,
                    message: e.to_string(),
                });
                break;
            }
        }
    }
    Ok(StreamMetrics {
        path: path.to_path_buf(),
        width,
        height,
        plane,
        frames,
        failure,
    })
}
