//! Decoding a camera stream into [`FrameMetrics`], one frame at a time (memory bounded by one
//! frame and one metric plane, whatever the video's length).

use std::path::{Path, PathBuf};

use wamdata_manifests::metrics::CameraMetrics;
use wamdata_media::MediaErrorKind;
use wamdata_media::video::{DecodeOptions, PixelFormat, VideoReader};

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
/// first frame past the range. Frames before the range are decoded (a stream is read from its
/// start) but not measured. A failure's frame is episode-local too (0 when decoding failed
/// before the range).
pub fn decode_metrics_range(
    path: &Path,
    cfg: &DecodeConfig,
    start_s: f64,
    end_s: f64,
) -> Result<StreamMetrics, OpenError> {
    let open_err = |message: String| OpenError {
        path: path.display().to_string(),
        message,
    };
    let (width, height) = match cfg.stream_size {
        Some(size) => size,
        None => {
            let probe = VideoReader::open(path, &DecodeOptions::default())
                .map_err(|e| open_err(e.to_string()))?;
            (probe.info().width, probe.info().height)
        }
    };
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
    // Half a microsecond of slack: container time bases round presentation times.
    const EPS: f64 = 5e-7;
    let origin = if start_s.is_finite() { start_s } else { 0.0 };
    let mut computer = MetricsComputer::new(plane.0, plane.1);
    let mut buf = Vec::new();
    let mut frames = Vec::new();
    let mut failure = None;
    let mut first_in_range: Option<u64> = None;
    loop {
        match reader.read_into(&mut buf) {
            Ok(Some(meta)) => {
                if meta.pts_s < start_s - EPS {
                    continue;
                }
                if meta.pts_s >= end_s - EPS {
                    break;
                }
                let first = *first_in_range.get_or_insert(meta.index);
                frames.push(computer.push_rgb(meta.index - first, meta.pts_s - origin, &buf));
            }
            Ok(None) => break,
            Err(e) => {
                let frame = match &e.kind {
                    MediaErrorKind::Decode { frame, .. } => *frame,
                    _ => reader.frames_read(),
                };
                let local = match first_in_range {
                    Some(first) => frame.saturating_sub(first),
                    None => 0,
                };
                failure = Some(DecodeFailure {
                    frame: local,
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

/// The metrics of a JPEG image sequence (DROID RLDS stores one JPEG per step), frames at
/// `fps`. Each image is scaled to the metric plane with a box filter; an image that does not
/// decode, or whose size differs from the first, ends the rows with a [`DecodeFailure`] at its
/// position.
pub fn jpeg_metrics<'a>(
    images: impl IntoIterator<Item = &'a [u8]>,
    fps: f64,
    name: &Path,
) -> StreamMetrics {
    let mut out = StreamMetrics {
        path: name.to_path_buf(),
        width: 0,
        height: 0,
        plane: (0, 0),
        frames: Vec::new(),
        failure: None,
    };
    let mut computer: Option<MetricsComputer> = None;
    let mut plane = Vec::new();
    for (i, jpeg) in images.into_iter().enumerate() {
        let (w, h, rgb) = match wamdata_media::jpeg::decode_jpeg(jpeg) {
            Ok(x) => x,
            Err(e) => {
                out.failure = Some(DecodeFailure {
                    frame: i as u64,
                    message: e.to_string(),
                });
                break;
            }
        };
        if i == 0 {
            out.width = w;
            out.height = h;
            out.plane = metric_size(w, h);
        } else if (w, h) != (out.width, out.height) {
            out.failure = Some(DecodeFailure {
                frame: i as u64,
                message: format!(
                    "image {i} is {w}x{h}, the first was {}x{}",
                    out.width, out.height
                ),
            });
            break;
        }
        let (pw, ph) = out.plane;
        box_resize(
            &rgb,
            w as usize,
            h as usize,
            &mut plane,
            pw as usize,
            ph as usize,
        );
        let c = computer.get_or_insert_with(|| MetricsComputer::new(pw, ph));
        out.frames
            .push(c.push_rgb(i as u64, i as f64 / fps, &plane));
    }
    out
}

/// Area-averaging resize of packed RGB24 (each output pixel averages the input pixels whose
/// centres fall in its footprint; at least one).
pub(crate) fn box_resize(
    src: &[u8],
    sw: usize,
    sh: usize,
    dst: &mut Vec<u8>,
    dw: usize,
    dh: usize,
) {
    dst.clear();
    dst.resize(dw * dh * 3, 0);
    if (sw, sh) == (dw, dh) {
        dst.copy_from_slice(&src[..dw * dh * 3]);
        return;
    }
    let span = |o: usize, d: usize, s: usize| {
        let a = o * s / d;
        let b = ((o + 1) * s / d).max(a + 1).min(s);
        (a, b)
    };
    for oy in 0..dh {
        let (y0, y1) = span(oy, dh, sh);
        for ox in 0..dw {
            let (x0, x1) = span(ox, dw, sw);
            let mut acc = [0u32; 3];
            for y in y0..y1 {
                let row = &src[(y * sw + x0) * 3..(y * sw + x1) * 3];
                for px in row.chunks_exact(3) {
                    acc[0] += px[0] as u32;
                    acc[1] += px[1] as u32;
                    acc[2] += px[2] as u32;
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as u32;
            let o = (oy * dw + ox) * 3;
            for k in 0..3 {
                dst[o + k] = ((acc[k] + n / 2) / n) as u8;
            }
        }
    }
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
