//! Decoding a camera stream into [`FrameMetrics`], one frame at a time (memory bounded by one
//! frame and one metric plane, whatever the video's length), through the one frame source of
//! `wamdata_media::frames`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use wamdata_manifests::metrics::CameraMetrics;
use wamdata_media::frames::{
    FrameError, FrameOptions, FrameSize, FrameSource, StillFilter, StreamDesc,
};

use super::metrics::{FrameMetrics, MetricsComputer, metric_size};

/// How a stream is decoded for the metrics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeConfig {
    /// Decoder threads (1: run several streams at once instead).
    pub threads: usize,
    /// The stream's size when known (the episode manifest's camera record has it): saves
    /// opening the file once more to read it.
    pub stream_size: Option<(u32, u32)>,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        DecodeConfig {
            threads: 1,
            stream_size: None,
        }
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

impl StreamMetrics {
    /// The stored form (`wamdata_manifests::metrics`), for re-running the rules without decoding.
    pub fn to_table(&self, camera: &str) -> CameraMetrics {
        CameraMetrics {
            video: self.path.display().to_string(),
            camera: camera.to_string(),
            stream_size: (self.width, self.height),
            plane_size: self.plane,
            failure: self.failure.as_ref().map(|f| (f.frame, f.message.clone())),
            frames: self.frames.clone(),
        }
    }

    /// Back from the stored form.
    pub fn from_table(t: &CameraMetrics) -> StreamMetrics {
        StreamMetrics {
            path: PathBuf::from(&t.video),
            width: t.stream_size.0,
            height: t.stream_size.1,
            plane: t.plane_size,
            frames: t.frames.clone(),
            failure: t.failure.as_ref().map(|(frame, message)| DecodeFailure {
                frame: *frame,
                message: message.clone(),
            }),
        }
    }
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
    decode_metrics_range(path, cfg, f64::NEG_INFINITY, f64::INFINITY)
}

/// Like [`decode_metrics`] for the frames whose presentation time lies in `[start_s, end_s)`
/// (one episode of a LeRobot v3.0 file holding many): rows are **episode-local** — frame 0 is
/// the first frame in the range and `pts_s` counts from `start_s` — and decoding stops at the
/// first frame past the range. A range that starts after the file's start is reached by
/// seeking to the key frame before it (`wamdata_media::frames`); the frames between it and the
/// range are decoded but neither converted nor measured. A failure's frame is episode-local
/// too (0 when decoding failed before the range).
pub fn decode_metrics_range(
    path: &Path,
    cfg: &DecodeConfig,
    start_s: f64,
    end_s: f64,
) -> Result<StreamMetrics, OpenError> {
    stream_metrics(&StreamDesc::video(path, start_s, end_s), cfg, 0.0)
}

/// The metrics of any camera stream (`wamdata_media::frames`): a video range as
/// [`decode_metrics_range`] measures it, or still images (a TFRecord record's JPEGs, a bag's
/// image topic) at `still_fps` (frame `i` at `i / still_fps`), each scaled to the metric plane
/// by area averaging. For still images `cfg.stream_size` is the size every image must have
/// (the camera's; `None`: the first image's); an image of another size, or one that does not
/// decode, ends the rows with a [`DecodeFailure`] at its position.
pub fn stream_metrics(
    desc: &StreamDesc,
    cfg: &DecodeConfig,
    still_fps: f64,
) -> Result<StreamMetrics, OpenError> {
    let path = desc.path();
    let size = match cfg.stream_size {
        Some((w, h)) if !desc.is_image_sequence() => {
            let (pw, ph) = metric_size(w, h);
            FrameSize::Exact(pw, ph)
        }
        _ => FrameSize::Fit(Arc::new(metric_size)),
    };
    let opts = FrameOptions {
        threads: cfg.threads,
        strict: true,
        size,
        filter: StillFilter::Area,
    };
    let source = FrameSource::open(desc, &opts).map_err(|e| OpenError {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let origin = match desc {
        StreamDesc::Video { start_s, .. } if start_s.is_finite() => Some(*start_s),
        StreamDesc::Video { .. } => Some(0.0),
        _ => None,
    };
    Ok(measure_source(
        source,
        path,
        cfg.stream_size,
        origin,
        still_fps,
    ))
}

/// Measures every frame of `source`: a video when `video_origin` is set (its pts shifted by
/// it), else still images at `still_fps` that must all be `declared` (or the first image's
/// size).
fn measure_source(
    mut source: FrameSource,
    path: &Path,
    declared: Option<(u32, u32)>,
    video_origin: Option<f64>,
    still_fps: f64,
) -> StreamMetrics {
    let (width, height) = match (declared, source.video_info()) {
        (Some(size), _) => size,
        (None, Some(info)) => (info.width, info.height),
        (None, None) => (0, 0),
    };
    let mut out = StreamMetrics {
        path: path.to_path_buf(),
        width,
        height,
        plane: if (width, height) == (0, 0) {
            (0, 0)
        } else {
            metric_size(width, height)
        },
        frames: Vec::new(),
        failure: None,
    };
    let mut computer =
        (out.plane != (0, 0)).then(|| MetricsComputer::new(out.plane.0, out.plane.1));
    let mut buf = Vec::new();
    loop {
        let meta = match source.next_into(&mut buf) {
            Ok(Some(m)) => m,
            Ok(None) => break,
            Err(FrameError::Frame { index, message }) => {
                out.failure = Some(DecodeFailure {
                    frame: index,
                    message,
                });
                break;
            }
            Err(FrameError::Open(message)) => {
                out.failure = Some(DecodeFailure {
                    frame: source.position(),
                    message,
                });
                break;
            }
        };
        let i = meta.index;
        let pts_s = match (video_origin, meta.pts_s) {
            (Some(origin), Some(pts)) => pts - origin,
            _ => i as f64 / still_fps,
        };
        if video_origin.is_none() {
            let (w, h) = (meta.source_width, meta.source_height);
            if i == 0 && declared.is_none() {
                out.width = w;
                out.height = h;
                out.plane = metric_size(w, h);
            } else if (w, h) != (out.width, out.height) {
                let what = if declared.is_some() {
                    "the camera is"
                } else {
                    "the first was"
                };
                out.failure = Some(DecodeFailure {
                    frame: i,
                    message: format!("image {i} is {w}x{h}, {what} {}x{}", out.width, out.height),
                });
                break;
            }
        }
        let (pw, ph) = out.plane;
        let c = computer.get_or_insert_with(|| MetricsComputer::new(pw, ph));
        out.frames.push(c.push_rgb(i, pts_s, &buf));
    }
    out
}

/// The metrics of a JPEG image sequence held in memory (DROID RLDS stores one JPEG per step),
/// frames at `fps`. Each image is scaled to the metric plane by area averaging; an image that
/// does not decode, or whose size differs from the first, ends the rows with a
/// [`DecodeFailure`] at its position.
pub fn jpeg_metrics<'a>(
    images: impl IntoIterator<Item = &'a [u8]>,
    fps: f64,
    name: &Path,
) -> StreamMetrics {
    let images = images.into_iter().map(<[u8]>::to_vec).collect();
    let opts = FrameOptions {
        size: FrameSize::Fit(Arc::new(metric_size)),
        filter: StillFilter::Area,
        ..FrameOptions::default()
    };
    measure_source(
        FrameSource::from_images(images, &opts),
        name,
        None,
        None,
        fps,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::rules::VisionRulesConfig;
    use wamdata_manifests::Reason;
    use wamdata_manifests::metrics::{read_metrics, write_metrics};
    use wamdata_media::video::{EncodeConfig, VideoCodec, VideoWriter};

    /// A textured 64×48 clip that drifts right one pixel per frame, black on frames 10..16.
    fn clip(path: &Path) {
        let mut w = VideoWriter::create(path, &EncodeConfig::new(VideoCodec::H264, 64, 48, 30))
            .expect("encoder");
        for i in 0..40usize {
            let mut rgb = Vec::with_capacity(64 * 48 * 3);
            for r in 0..48usize {
                for c in 0..64usize {
                    let v = if (10..16).contains(&i) {
                        5
                    } else {
                        (((c + i) / 4 + r / 4) % 2 * 120 + 60) as u8
                    };
                    rgb.extend_from_slice(&[v, v, v]);
                }
            }
            w.push_rgb(&rgb).expect("frame");
        }
        w.finish().expect("finish");
    }

    #[test]
    fn decodes_finds_black_frames_and_round_trips_the_table() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        clip(&path);
        let m = decode_metrics(&path, &DecodeConfig::default()).unwrap();
        assert_eq!((m.width, m.height, m.plane), (64, 48, (64, 48)));
        assert_eq!(m.frames.len(), 40);
        assert!(m.failure.is_none());
        let rules = VisionRulesConfig::default().build();
        let found = rules.detect(&m.frames, None, 0, 40);
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].reason, Reason::BlackFrames);
        assert_eq!((found[0].range.start, found[0].range.end), (10, 16));
        // Stored and read back, the rules see the same rows.
        let bytes = write_metrics(&m.to_table("head"), "m.parquet").unwrap();
        let back = StreamMetrics::from_table(
            &read_metrics(bytes::Bytes::from(bytes), "m.parquet").unwrap(),
        );
        assert_eq!(rules.detect(&back.frames, None, 0, 40), found);
    }

    #[test]
    fn corrupt_and_missing_files_never_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        clip(&path);
        let mut bytes = std::fs::read(&path).unwrap();
        // Zero the second half of the file (sample data and, for this muxer, the index).
        let n = bytes.len();
        for b in &mut bytes[n / 3..] {
            *b = 0;
        }
        let bad = dir.path().join("bad.mp4");
        std::fs::write(&bad, &bytes).unwrap();
        match decode_metrics(&bad, &DecodeConfig::default()) {
            Ok(m) => assert!(m.failure.is_some() || m.frames.len() < 40),
            Err(e) => assert!(e.to_string().contains("bad.mp4"), "{e}"),
        }
        let e =
            decode_metrics(&dir.path().join("missing.mp4"), &DecodeConfig::default()).unwrap_err();
        assert!(e.to_string().contains("missing.mp4"), "{e}");
    }
}
