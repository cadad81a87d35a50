//! One frame source for every kind of camera stream the episode manifest names: a time range
//! of a video file, the JPEGs of one TFRecord record (DROID RLDS), and an image topic of a ROS
//! bag. Curate's measurement and the shard writer both read cameras through it, so a new
//! container is added here once.
//!
//! - [`StreamDesc`] says where a camera's frames are, in plain fields (media knows nothing of
//!   the manifests); [`StreamDesc::image_sequence`] turns an episode manifest's image-sequence
//!   reference (container code, framed record, feature or topic, time range) into one, with
//!   the TFRecord framing and the bag clock worked out here and nowhere else.
//! - [`FrameSource`] yields the stream's frames in order, **episode-local**: frame 0 is the
//!   first frame of the range. [`FrameSource::frame_into`] moves forward to a given frame,
//!   converting only that one. Frames come at the size [`FrameOptions::size`] asks for.
//!
//! Seeking. A video range that starts after the file's start (an episode of a LeRobot v3.0 file
//! holding many) is reached by seeking to the key frame at or before its start and decoding
//! forward from there, discarding the frames before the start by presentation time without
//! converting them: an episode late in a shared file costs its own frames plus a GOP or two,
//! not every frame before it. When the key frame found lies after the wanted start (a container
//! index keyed by decode time, with B-frames), or a frame between it and the start does not
//! decode (a strict decoder meeting an open-GOP key frame's references to frames before it),
//! the seek backs off — one frame's duration earlier, then two, four … — and past the file's
//! start it decodes from the start. The frames delivered are the ones a decode from the start
//! gives, provided the container's key frames are exact recovery points (IDR frames, or x264's
//! recovery-point I frames whose leading pictures `VideoReader::seek_before` drops): tested bit
//! for bit on x264 streams with B-frames and on libsvtav1 streams as LeRobot writes them. A
//! file whose only container key frame is its first (our own AV1 writer's: SVT-AV1's forward
//! key frames are not marked) decodes from the start, as before. A range starting at 0 never
//! seeks.
//!
//! Errors: [`FrameError::Open`] when the stream cannot be opened at all (its message is the
//! underlying error's text); [`FrameError::Frame`] when a frame fails part-way, with the
//! episode-local index of the frame that failed (0 when decoding failed before the range); the
//! source ends after either.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::bag::{Container, ImageFrames};
use crate::example::{Example, feature::Kind};
use crate::tfrecord::{FOOTER_LEN, HEADER_LEN, RecordSpan, read_record_at};
use crate::video::{DecodeOptions, PixelFormat, VideoInfo, VideoReader};
use crate::{MediaError, MediaErrorKind};

/// Half a microsecond of slack around a range's ends: container time bases round
/// presentation times.
pub const PTS_EPS_S: f64 = 5e-7;

/// Where a camera's frames are.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamDesc {
    /// The best video stream of a file, the frames whose presentation time lies in
    /// `[start_s, end_s)` (± [`PTS_EPS_S`]); `start_s = -∞, end_s = +∞` for the whole file.
    Video {
        /// The file.
        path: PathBuf,
        /// Start of the range, seconds of presentation time.
        start_s: f64,
        /// End of the range (exclusive).
        end_s: f64,
    },
    /// The images (JPEG) of a `bytes_list` feature of the `tf.train.Example` in one TFRecord
    /// record, read in place (length and both CRCs checked); image `i` is frame `i`.
    TfRecordImages {
        /// The TFRecord file.
        path: PathBuf,
        /// The record's payload.
        record: RecordSpan,
        /// The feature (`steps/observation/exterior_image_1_left`).
        feature: String,
    },
    /// The messages of an image topic of a ROS bag (ROS1, rosbag2 MCAP or sqlite3) whose log
    /// time lies in `[start_ns, end_ns)`, decoded to RGB8 in log order.
    BagTopic {
        /// The bag (a file, or a rosbag2 directory).
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Start of the log-time range, ns.
        start_ns: u64,
        /// End of the log-time range (exclusive), ns.
        end_ns: u64,
    },
}

impl StreamDesc {
    /// The frames of `path`'s video between `start_s` and `end_s` (presentation time, s).
    pub fn video(path: impl Into<PathBuf>, start_s: f64, end_s: f64) -> StreamDesc {
        StreamDesc::Video {
            path: path.into(),
            start_s,
            end_s,
        }
    }

    /// The stream of an image-sequence reference of the episode manifest: `container`
    /// `tfrecord` with the framed record at `byte_offset` of `byte_len` bytes (its length field
    /// to its payload CRC) and the bytes-list `feature`; or `rosbag1` / `mcap` / `sqlite3` with
    /// `feature` the image topic and the camera's `[start_s, end_s)` in log time (s). Another
    /// container, or a record too short to hold its framing, is an error saying so.
    pub fn image_sequence(
        path: impl Into<PathBuf>,
        container: &str,
        byte_offset: u64,
        byte_len: u64,
        feature: &str,
        start_s: f64,
        end_s: f64,
    ) -> Result<StreamDesc, String> {
        if container == "tfrecord" {
            if byte_len < HEADER_LEN + FOOTER_LEN {
                return Err(format!("record of {byte_len} bytes is too short"));
            }
            return Ok(StreamDesc::TfRecordImages {
                path: path.into(),
                record: RecordSpan {
                    offset: byte_offset + HEADER_LEN,
                    len: byte_len - HEADER_LEN - FOOTER_LEN,
                },
                feature: feature.to_string(),
            });
        }
        if Container::from_code(container).is_some() {
            return Ok(StreamDesc::BagTopic {
                path: path.into(),
                topic: feature.to_string(),
                start_ns: bag_ns(start_s),
                end_ns: bag_ns(end_s),
            });
        }
        Err(format!(
            "image sequences in '{container}' containers cannot be read (tfrecord, rosbag1, \
             mcap and sqlite3 can)"
        ))
    }

    /// The file (or bag directory).
    pub fn path(&self) -> &Path {
        match self {
            StreamDesc::Video { path, .. }
            | StreamDesc::TfRecordImages { path, .. }
            | StreamDesc::BagTopic { path, .. } => path,
        }
    }

    /// Whether the frames are still images (not a video stream).
    pub fn is_image_sequence(&self) -> bool {
        !matches!(self, StreamDesc::Video { .. })
    }
}

/// A time in seconds (a bag camera's `start_s` / `end_s`, log time) as nanoseconds; 0 for
/// anything not finite and positive.
pub fn bag_ns(t: f64) -> u64 {
    if !(t.is_finite() && t > 0.0) {
        return 0;
    }
    let whole = t.floor();
    (whole as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(((t - whole) * 1e9).round() as u64)
}

/// The size frames are delivered at.
#[derive(Clone, Default)]
pub enum FrameSize {
    /// As decoded.
    #[default]
    Native,
    /// Every frame scaled to `(width, height)`.
    Exact(u32, u32),
    /// Each frame scaled to what the function gives for its decoded `(width, height)` (a video
    /// asks once, for the stream's size).
    Fit(Arc<dyn Fn(u32, u32) -> (u32, u32) + Send + Sync>),
}

impl std::fmt::Debug for FrameSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameSize::Native => f.write_str("Native"),
            FrameSize::Exact(w, h) => write!(f, "Exact({w}, {h})"),
            FrameSize::Fit(_) => f.write_str("Fit(..)"),
        }
    }
}

impl FrameSize {
    fn of(&self, w: u32, h: u32) -> (u32, u32) {
        match self {
            FrameSize::Native => (w, h),
            FrameSize::Exact(tw, th) => (*tw, *th),
            FrameSize::Fit(f) => f(w, h),
        }
    }
}

/// How still images (TFRecord JPEGs, bag images) are scaled; videos are always scaled by the
/// decoder's swscale (bilinear).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StillFilter {
    /// Area average: each output pixel averages the input pixels whose centres fall in its
    /// footprint (at least one). What the vision metrics use.
    #[default]
    Area,
    /// The `image` crate's triangle (bilinear) filter. What the shard canvas uses.
    Triangle,
}

/// How a [`FrameSource`] decodes.
#[derive(Debug, Clone)]
pub struct FrameOptions {
    /// Video decoder threads (1: run several streams at once instead).
    pub threads: usize,
    /// Turn bitstream errors a video decoder would conceal into errors.
    pub strict: bool,
    /// The delivered size.
    pub size: FrameSize,
    /// How still images are scaled.
    pub filter: StillFilter,
}

impl Default for FrameOptions {
    fn default() -> Self {
        FrameOptions {
            threads: 1,
            strict: false,
            size: FrameSize::Native,
            filter: StillFilter::Area,
        }
    }
}

/// A stream that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// The stream cannot be opened (a missing file, a broken record, no such topic); the text
    /// of the underlying error.
    #[error("{0}")]
    Open(String),
    /// Frame `index` (episode-local) failed; the frames before it were delivered.
    #[error("frame {index}: {message}")]
    Frame {
        /// The episode-local index of the frame that failed.
        index: u64,
        /// What failed (the decoder's error, naming the file).
        message: String,
    },
}

/// Where a delivered frame sits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMeta {
    /// Episode-local index: 0 is the range's first frame.
    pub index: u64,
    /// A video frame's presentation time in the file (s, not shifted to the range's start);
    /// `None` for still images.
    pub pts_s: Option<f64>,
    /// The delivered width.
    pub width: u32,
    /// The delivered height.
    pub height: u32,
    /// The frame's decoded width (before scaling).
    pub source_width: u32,
    /// The frame's decoded height.
    pub source_height: u32,
}

enum Inner {
    Video {
        reader: Box<VideoReader>,
        start_s: f64,
        end_s: f64,
        /// The file index of the range's first frame, once seen.
        first: Option<u64>,
        /// A frame the seek decoded to check where it landed, not yet handed on.
        pending: Option<crate::video::FrameMeta>,
        /// Frames decoded by readers given up on when a seek backed off to the start.
        decoded_before: u64,
    },
    Images {
        images: Vec<Vec<u8>>,
    },
    Bag {
        frames: Box<ImageFrames>,
    },
}

/// The frames of one [`StreamDesc`], in order, at a requested size. Not `Send` for videos
/// (ffmpeg-next's contexts are not): open it in the thread that reads it.
pub struct FrameSource {
    inner: Inner,
    size: FrameSize,
    filter: StillFilter,
    /// The episode-local index of the next frame.
    next: u64,
    /// Still images decoded (videos count in their reader).
    decoded: u64,
    done: bool,
}

impl std::fmt::Debug for FrameSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameSource")
            .field("next", &self.next)
            .field("decoded", &self.frames_decoded())
            .finish_non_exhaustive()
    }
}

impl FrameSource {
    /// Opens `desc`: a video is opened (and seeks to its range's start); a TFRecord record is
    /// read and parsed whole (its images stay encoded); a bag is opened and its topic checked.
    pub fn open(desc: &StreamDesc, opts: &FrameOptions) -> Result<FrameSource, FrameError> {
        let open = |e: &dyn std::fmt::Display| FrameError::Open(e.to_string());
        let inner = match desc {
            StreamDesc::Video {
                path,
                start_s,
                end_s,
            } => {
                let (reader, pending, decoded_before) =
                    open_video_at(path, opts, *start_s).map_err(|e| open(&e))?;
                Inner::Video {
                    reader: Box::new(reader),
                    start_s: *start_s,
                    end_s: *end_s,
                    first: None,
                    pending,
                    decoded_before,
                }
            }
            StreamDesc::TfRecordImages {
                path,
                record,
                feature,
            } => {
                let mut f = std::fs::File::open(path).map_err(|e| open(&e))?;
                let payload = read_record_at(&mut f, *record).map_err(|e| open(&e))?;
                let ex = Example::parse(&payload).map_err(|e| open(&e))?;
                let images = match ex.feature(feature).and_then(|f| f.kind.as_ref()) {
                    Some(Kind::BytesList(b)) => b.value.clone(),
                    _ => {
                        return Err(FrameError::Open(format!(
                            "feature '{feature}' is not a bytes list"
                        )));
                    }
                };
                Inner::Images { images }
            }
            StreamDesc::BagTopic {
                path,
                topic,
                start_ns,
                end_ns,
            } => {
                let frames = crate::bag::image_frames(path, topic, Some((*start_ns, *end_ns)))
                    .map_err(|e| open(&e))?;
                Inner::Bag {
                    frames: Box::new(frames),
                }
            }
        };
        Ok(FrameSource {
            inner,
            size: opts.size.clone(),
            filter: opts.filter,
            next: 0,
            decoded: 0,
            done: false,
        })
    }

    /// The frames of JPEG images held in memory (frame `i` is image `i`),
    /// decoded one at a time as they are asked for.
    pub fn from_images(images: Vec<Vec<u8>>, opts: &FrameOptions) -> FrameSource {
        FrameSource {
            inner: Inner::Images { images },
            size: opts.size.clone(),
            filter: opts.filter,
            next: 0,
            decoded: 0,
            done: false,
        }
    }

    /// A video's description from its container (`None` for still images).
    pub fn video_info(&self) -> Option<&VideoInfo> {
        match &self.inner {
            Inner::Video { reader, .. } => Some(reader.info()),
            _ => None,
        }
    }

    /// The encoded sizes of a TFRecord record's images, summed (`None` for other streams).
    pub fn encoded_image_bytes(&self) -> Option<u64> {
        match &self.inner {
            Inner::Images { images } => Some(images.iter().map(|i| i.len() as u64).sum()),
            _ => None,
        }
    }

    /// Frames decoded so far, delivered or skipped (for a video, every frame the decoder
    /// produced since the file was opened: a seek keeps it near the range's own frames).
    pub fn frames_decoded(&self) -> u64 {
        match &self.inner {
            Inner::Video {
                reader,
                decoded_before,
                ..
            } => decoded_before + reader.frames_decoded(),
            _ => self.decoded,
        }
    }

    /// The episode-local index of the frame [`next_into`](FrameSource::next_into) delivers
    /// next: the frames delivered or skipped so far.
    pub fn position(&self) -> u64 {
        self.next
    }

    /// The next frame, its pixels (packed RGB24 at the requested size) in `buf` (cleared and
    /// refilled). `Ok(None)` at the end of the range.
    pub fn next_into(&mut self, buf: &mut Vec<u8>) -> Result<Option<FrameMeta>, FrameError> {
        self.frame_into(self.next, buf)
    }

    /// Frame `n` (episode-local, at or after [`position`](FrameSource::position)), skipping
    /// the frames before it without converting them (still images in a record are not even
    /// decoded). `Ok(None)` when the range ends before frame `n`; an `n` behind the position
    /// is an error.
    pub fn frame_into(
        &mut self,
        n: u64,
        buf: &mut Vec<u8>,
    ) -> Result<Option<FrameMeta>, FrameError> {
        if n < self.next {
            return Err(FrameError::Frame {
                index: n,
                message: format!(
                    "frame {n} asked after frame {} (frames only move forward)",
                    self.next
                ),
            });
        }
        if self.done {
            return Ok(None);
        }
        let r = self.advance(n, buf);
        match &r {
            Ok(Some(m)) => self.next = m.index + 1,
            Ok(None) | Err(_) => self.done = true,
        }
        r
    }

    fn advance(&mut self, n: u64, buf: &mut Vec<u8>) -> Result<Option<FrameMeta>, FrameError> {
        match &mut self.inner {
            Inner::Video {
                reader,
                start_s,
                end_s,
                first,
                pending,
                ..
            } => loop {
                let got = match pending.take() {
                    Some(m) => Ok(Some(m)),
                    None => reader.next_meta(),
                };
                let m = match got {
                    Ok(Some(m)) => m,
                    Ok(None) => return Ok(None),
                    Err(e) => return Err(video_failure(&e, reader, *first)),
                };
                if m.pts_s < *start_s - PTS_EPS_S {
                    continue;
                }
                if m.pts_s >= *end_s - PTS_EPS_S {
                    return Ok(None);
                }
                let f = *first.get_or_insert(m.index);
                let local = m.index - f;
                if local < n {
                    self.next = local + 1;
                    continue;
                }
                reader
                    .pixels_into(buf)
                    .map_err(|e| video_failure(&e, reader, *first))?;
                let info = reader.info();
                return Ok(Some(FrameMeta {
                    index: local,
                    pts_s: Some(m.pts_s),
                    width: m.width,
                    height: m.height,
                    source_width: info.width,
                    source_height: info.height,
                }));
            },
            Inner::Images { images } => {
                let Some(bytes) = images.get(n as usize) else {
                    self.next = images.len() as u64;
                    return Ok(None);
                };
                self.decoded += 1;
                let (w, h, rgb) =
                    crate::jpeg::decode_jpeg(bytes).map_err(|e| FrameError::Frame {
                        index: n,
                        message: e.to_string(),
                    })?;
                Ok(Some(still(n, w, h, &rgb, &self.size, self.filter, buf)))
            }
            Inner::Bag { frames } => loop {
                let i = self.next;
                let f = match frames.next() {
                    None => return Ok(None),
                    Some(Err(e)) => {
                        return Err(FrameError::Frame {
                            index: i,
                            message: e.to_string(),
                        });
                    }
                    Some(Ok(f)) => f,
                };
                self.decoded += 1;
                if i < n {
                    self.next = i + 1;
                    continue;
                }
                return Ok(Some(still(
                    i,
                    f.width,
                    f.height,
                    &f.rgb,
                    &self.size,
                    self.filter,
                    buf,
                )));
            },
        }
    }
}

/// A video error as an episode-local frame failure.
fn video_failure(e: &MediaError, reader: &VideoReader, first: Option<u64>) -> FrameError {
    let frame = match &e.kind {
        MediaErrorKind::Decode { frame, .. } => *frame,
        _ => reader.frames_read().saturating_sub(1),
    };
    FrameError::Frame {
        index: first.map_or(0, |f| frame.saturating_sub(f)),
        message: e.to_string(),
    }
}

/// Scales a decoded still image into `buf` and says where it sits.
fn still(
    index: u64,
    w: u32,
    h: u32,
    rgb: &[u8],
    size: &FrameSize,
    filter: StillFilter,
    buf: &mut Vec<u8>,
) -> FrameMeta {
    let (tw, th) = size.of(w, h);
    resize_rgb(rgb, w, h, tw, th, filter, buf);
    FrameMeta {
        index,
        pts_s: None,
        width: tw,
        height: th,
        source_width: w,
        source_height: h,
    }
}

/// Scales packed RGB24 `src` (`sw × sh`) to `dw × dh` into `dst` (cleared and refilled) with
/// `filter`; the same size is a copy.
pub fn resize_rgb(
    src: &[u8],
    sw: u32,
    sh: u32,
    dw: u32,
    dh: u32,
    filter: StillFilter,
    dst: &mut Vec<u8>,
) {
    match filter {
        StillFilter::Area => {
            area_resize(src, sw as usize, sh as usize, dst, dw as usize, dh as usize)
        }
        StillFilter::Triangle => {
            let img = image::RgbImage::from_raw(sw, sh, src[..(sw * sh * 3) as usize].to_vec());
            match img {
                Some(img) => {
                    let resized = image::imageops::resize(
                        &img,
                        dw,
                        dh,
                        image::imageops::FilterType::Triangle,
                    );
                    *dst = resized.into_raw();
                }
                None => {
                    dst.clear();
                    dst.resize((dw * dh * 3) as usize, 0);
                }
            }
        }
    }
}

/// Area-averaging resize of packed RGB24 (each output pixel averages the input pixels whose
/// centres fall in its footprint; at least one).
fn area_resize(src: &[u8], sw: usize, sh: usize, dst: &mut Vec<u8>, dw: usize, dh: usize) {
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

/// Opens the video for a range starting at `start_s`: seeks to the key frame at or before it,
/// checks where it landed and decodes up to the range's first frame (handed back decoded, not
/// yet converted), backing off as the module says when the key frame lies after the start, the
/// seek fails or a frame before the range does not decode; past the file's start it decodes
/// from the start (which then meets any error where a plain decode would). Returns the reader,
/// that frame, and the frames decoded by readers given up on.
fn open_video_at(
    path: &Path,
    opts: &FrameOptions,
    start_s: f64,
) -> Result<(VideoReader, Option<crate::video::FrameMeta>, u64), MediaError> {
    let open = || -> Result<VideoReader, MediaError> {
        let mut reader = VideoReader::open(
            path,
            &DecodeOptions {
                threads: opts.threads,
                format: PixelFormat::Rgb24,
                size: match opts.size {
                    FrameSize::Exact(w, h) => Some((w, h)),
                    FrameSize::Native | FrameSize::Fit(_) => None,
                },
                strict: opts.strict,
            },
        )?;
        if let FrameSize::Fit(f) = &opts.size {
            let (w, h) = (reader.info().width, reader.info().height);
            reader.set_output_size(f(w, h))?;
        }
        Ok(reader)
    };
    let mut reader = open()?;
    if !(start_s.is_finite() && start_s > 0.0) {
        return Ok((reader, None, 0));
    }
    // Back off from one frame's duration, doubling: a key frame found by decode time lies a
    // few frames (the B-frame delay) after the wanted start.
    let step = if reader.info().fps > 0.0 {
        1.0 / reader.info().fps
    } else {
        1.0 / 30.0
    };
    let mut back = 0.0;
    loop {
        let target = start_s - back;
        if target <= 0.0 {
            // Past the file's start: decode from the start, as without seeking.
            let decoded = reader.frames_decoded();
            return Ok((open()?, None, decoded));
        }
        if let Ok(Some(first)) = preroll(&mut reader, target, start_s) {
            return Ok((reader, first, 0));
        }
        back = if back == 0.0 { step } else { back * 2.0 };
    }
}

/// Seeks to the key frame at or before `target` and decodes, unconverted, up to the first
/// frame at or after `start_s`: `Some(that frame)` (`Some(None)` when the stream ends first);
/// `None` when the key frame lies after `start_s` (frames may be missing). An error on the way
/// (a strict decoder meeting references from before the key frame) is an error: the caller
/// seeks earlier.
fn preroll(
    reader: &mut VideoReader,
    target: f64,
    start_s: f64,
) -> Result<Option<Option<crate::video::FrameMeta>>, MediaError> {
    reader.seek_before(target)?;
    let Some(mut m) = reader.next_meta()? else {
        return Ok(None);
    };
    if m.pts_s > start_s + PTS_EPS_S {
        return Ok(None);
    }
    loop {
        if m.pts_s >= start_s - PTS_EPS_S {
            return Ok(Some(Some(m)));
        }
        match reader.next_meta()? {
            Some(next) => m = next,
            None => return Ok(Some(None)),
        }
    }
}
