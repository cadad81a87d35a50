//! The error type shared by the video and JPEG codecs.

use std::path::{Path, PathBuf};

/// A media operation that failed: which file (when there is one) and what went wrong, with the
/// frame where it happened when that is known.
///
/// Displays as `<path>: <what failed>`, e.g.
/// `/data/ep_000012.mp4: decoding failed at frame 37: Invalid data found when processing input`.
#[derive(Debug, thiserror::Error)]
#[error("{}{kind}", path_prefix(.path.as_deref()))]
pub struct MediaError {
    /// The file being read or written; `None` for in-memory codecs (JPEG).
    pub path: Option<PathBuf>,
    /// What went wrong.
    pub kind: MediaErrorKind,
}

fn path_prefix(path: Option<&Path>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

/// What went wrong in a media operation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MediaErrorKind {
    /// Filesystem I/O outside FFmpeg (temporary file, rename, size).
    #[error("{op}: {source}")]
    Io {
        /// What was being done, e.g. `renaming the finished video into place`.
        op: &'static str,
        /// The I/O error.
        source: std::io::Error,
    },
    /// FFmpeg could not open the file as a media container (missing file, not a video, a
    /// truncated MP4 without its `moov` atom, ...).
    #[error("cannot open as a video container: {0}")]
    Open(String),
    /// The container holds no video stream.
    #[error("no video stream in the container")]
    NoVideoStream,
    /// No decoder for the stream's codec in this FFmpeg build.
    #[error("no decoder for codec {0}")]
    NoDecoder(String),
    /// Demuxing or decoding failed; `frame` is the index of the frame that could not be produced
    /// (the number of frames delivered before the failure).
    #[error("decoding failed at frame {frame}: {message}")]
    Decode {
        /// Frames successfully delivered before the failure.
        frame: u64,
        /// FFmpeg's message.
        message: String,
    },
    /// The container's index and its data disagree (e.g. a header declaring more frames or time
    /// than the packets hold).
    #[error("corrupt container: {0}")]
    Corrupt(String),
    /// The file ends before the data its own structure declares (an MP4 whose top-level box
    /// runs past the end of the file: a copy or download cut short).
    #[error("truncated file: {0}")]
    Truncated(String),
    /// The requested encoder is not in this FFmpeg build.
    #[error("encoder {0} is not available in the system ffmpeg")]
    EncoderUnavailable(&'static str),
    /// The encode configuration cannot be used (odd size for yuv420p, zero fps, crf out of
    /// range, ...).
    #[error("invalid encode config: {0}")]
    InvalidConfig(String),
    /// A pushed frame's byte length is not `width × height × 3`.
    #[error("frame {frame} has {got} bytes, expected {expected} (width × height × 3 for rgb24)")]
    FrameSize {
        /// Index of the offending frame.
        frame: u64,
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// Setting up the encoder or muxer, encoding or writing failed; `frame` is the index of the
    /// frame being pushed (or the frame count when flushing).
    #[error("encoding failed at frame {frame}: {message}")]
    Encode {
        /// The frame being encoded (or the number of frames pushed, while flushing).
        frame: u64,
        /// FFmpeg's message and what was being done.
        message: String,
    },
    /// A pixel-format conversion or scaling could not be set up or run.
    #[error("pixel conversion failed: {0}")]
    Scale(String),
    /// The JPEG codec failed (encoding, or decoding malformed bytes).
    #[error("jpeg: {0}")]
    Jpeg(String),
    /// An image's declared dimensions exceed the bound, checked before anything is allocated.
    #[error("image of {width}x{height} exceeds the limit of {max}x{max}")]
    TooLarge {
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// The bound on either side.
        max: u32,
    },
    /// Bytes that are not a valid protobuf message of the expected type.
    #[error("invalid protobuf: {0}")]
    Protobuf(#[from] prost::DecodeError),
}

impl MediaError {
    /// An error about the file `path`.
    pub fn at(path: impl Into<PathBuf>, kind: MediaErrorKind) -> Self {
        MediaError {
            path: Some(path.into()),
            kind,
        }
    }

    /// An error with no file (in-memory codecs).
    pub fn new(kind: MediaErrorKind) -> Self {
        MediaError { path: None, kind }
    }
}

impl From<prost::DecodeError> for MediaError {
    fn from(e: prost::DecodeError) -> Self {
        MediaError::new(MediaErrorKind::Protobuf(e))
    }
}
