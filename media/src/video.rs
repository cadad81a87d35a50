//! Video through FFmpeg (ffmpeg-next against the system libraries): deterministic MP4 encoding
//! (H.264 with libx264, AV1 with libsvtav1), a fast probe that counts frames by demuxing, and a
//! decoder that delivers packed RGB24 or Gray8 frames, optionally scaled.
//!
//! FFmpeg is initialised once (the first constructor call) and its log level set to quiet:
//! every failure comes back as a [`MediaError`] naming the file (and the frame where it
//! happened), so FFmpeg's own stderr lines add nothing. SVT-AV1 prints its banner to stderr by
//! itself; set `SVT_LOG=1` in the environment to silence it.
//!
//! [`VideoReader`] and [`VideoWriter`] are not `Send` (ffmpeg-next's swscale context is not):
//! open one in the thread that uses it.

use std::path::{Path, PathBuf};
use std::sync::Once;
use std::sync::atomic::{AtomicU64, Ordering};

use ff::codec::threading;
use ff::format::Pixel;
use ff::software::scaling;
use ff::{Dictionary, Packet, Rational, codec, format, frame, media};
use ffmpeg_next as ff;

use crate::error::{MediaError, MediaErrorKind};

/// The largest width or height accepted for encoding or as a decode target size.
pub const MAX_DIMENSION: u32 = 16384;

/// How much longer than twice its packets' span a container may declare itself, in seconds,
/// before [`probe`] calls its header corrupt (a video whose header declares 10^12 frames).
pub const MAX_DURATION_SLACK_S: f64 = 10.0;

/// The smallest width and height SVT-AV1 1.4 (Debian 12's) accepts.
pub const AV1_MIN_DIMENSION: u32 = 64;

static INIT: Once = Once::new();

/// Initialises FFmpeg once per process and sets its log level to quiet.
pub(crate) fn init() {
    INIT.call_once(|| {
        if let Err(e) = ff::init() {
            tracing::warn!("ffmpeg initialisation reported: {e}");
        }
        ff::util::log::set_level(ff::util::log::Level::Quiet);
    });
}

pub(crate) fn is_eagain(e: &ff::Error) -> bool {
    matches!(e, ff::Error::Other { errno } if *errno == ff::util::error::EAGAIN)
}

fn rational_f64(r: Rational) -> f64 {
    if r.numerator() == 0 || r.denominator() == 0 {
        0.0
    } else {
        f64::from(r.numerator()) / f64::from(r.denominator())
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding
// ---------------------------------------------------------------------------------------------

/// A video codec the writer can encode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VideoCodec {
    /// H.264 through libx264.
    H264,
    /// AV1 through libsvtav1 (SVT-AV1), the way LeRobot encodes its datasets.
    Av1,
}

impl VideoCodec {
    /// The FFmpeg encoder used: `libx264` or `libsvtav1`.
    pub fn encoder_name(self) -> &'static str {
        match self {
            VideoCodec::H264 => "libx264",
            VideoCodec::Av1 => "libsvtav1",
        }
    }

    /// The FFmpeg short codec name a probe reports for it: `h264` or `av1`.
    pub fn codec_name(self) -> &'static str {
        match self {
            VideoCodec::H264 => "h264",
            VideoCodec::Av1 => "av1",
        }
    }

    /// Whether the system FFmpeg has this codec's encoder.
    pub fn available(self) -> bool {
        init();
        ff::encoder::find_by_name(self.encoder_name()).is_some()
    }

    /// The highest CRF the encoder accepts (51 for x264, 63 for SVT-AV1).
    pub fn max_crf(self) -> u8 {
        match self {
            VideoCodec::H264 => 51,
            VideoCodec::Av1 => 63,
        }
    }
}

/// How to encode a video. Build it with [`EncodeConfig::new`] and adjust fields as needed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodeConfig {
    /// The codec.
    pub codec: VideoCodec,
    /// Frame width in pixels; even (yuv420p), at most [`MAX_DIMENSION`]; at least
    /// [`AV1_MIN_DIMENSION`] for AV1.
    pub width: u32,
    /// Frame height in pixels; same constraints as `width`.
    pub height: u32,
    /// Frames per second; the time base is `1/fps` and frame `i` has pts `i`.
    pub fps: u32,
    /// Constant rate factor (0..=51 for H.264, 0..=63 for AV1; lower is better quality).
    pub crf: u8,
    /// Keyframe interval (GOP size) in frames, at least 1.
    pub gop: u32,
    /// The encoder preset: an x264 preset name (`ultrafast` … `placebo`) or an SVT-AV1 preset
    /// number (`0` … `13`, higher is faster).
    pub preset: String,
}

impl EncodeConfig {
    /// Sensible defaults. H.264: CRF 23, preset `veryfast`, one keyframe per second (gop = fps).
    /// AV1 (LeRobot's settings): libsvtav1, yuv420p, gop 2, CRF 30, preset 10 (SVT-AV1's own
    /// default, which LeRobot keeps; `12` is about twice as fast at a ~5 % larger file).
    pub fn new(codec: VideoCodec, width: u32, height: u32, fps: u32) -> EncodeConfig {
        match codec {
            VideoCodec::H264 => EncodeConfig {
                codec,
                width,
                height,
                fps,
                crf: 23,
                gop: fps.max(1),
                preset: "veryfast".to_string(),
            },
            VideoCodec::Av1 => EncodeConfig {
                codec,
                width,
                height,
                fps,
                crf: 30,
                gop: 2,
                preset: "10".to_string(),
            },
        }
    }

    /// Checks the configuration; the message says which value is wrong and why.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_DIMENSION {
                return Err(format!("{name} {v} is outside 1..={MAX_DIMENSION}"));
            }
            if v % 2 != 0 {
                return Err(format!(
                    "{name} {v} is odd; yuv420p needs an even width and height"
                ));
            }
            if self.codec == VideoCodec::Av1 && v < AV1_MIN_DIMENSION {
                return Err(format!(
                    "{name} {v} is below {AV1_MIN_DIMENSION}, the smallest SVT-AV1 accepts"
                ));
            }
        }
        if self.fps == 0 || self.fps > 1000 {
            return Err(format!("fps {} is outside 1..=1000", self.fps));
        }
        if self.crf > self.codec.max_crf() {
            return Err(format!(
                "crf {} is above {}, the maximum for {}",
                self.crf,
                self.codec.max_crf(),
                self.codec.encoder_name()
            ));
        }
        if self.gop == 0 {
            return Err("gop 0: the keyframe interval must be at least 1".to_string());
        }
        if self.preset.is_empty() {
            return Err("empty preset".to_string());
        }
        Ok(())
    }
}

/// What [`VideoWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodeSummary {
    /// The final path of the video.
    pub path: PathBuf,
    /// Frames encoded.
    pub frames: u64,
    /// File size in bytes.
    pub bytes: u64,
}

/// Encodes packed RGB24 frames into an MP4 (yuv420p), deterministically: the same frames and
/// configuration give a byte-identical file on every run, whatever else runs in parallel (one
/// encoder thread, bitexact codec and container flags, no creation time).
///
/// The file is written under a hidden temporary name in the destination directory and renamed
/// to its final name by [`finish`](VideoWriter::finish); a writer dropped without `finish`
/// removes its temporary file, so a partial video never appears under the final name.
pub struct VideoWriter {
    path: PathBuf,
    tmp_path: PathBuf,
    cfg: EncodeConfig,
    output: Option<format::context::Output>,
    encoder: ff::encoder::Video,
    scaler: scaling::Context,
    rgb: frame::Video,
    encoder_tb: Rational,
    stream_tb: Rational,
    frames: u64,
    finished: bool,
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn temp_path_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".to_string());
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.partial-{}-{n}", std::process::id()))
}

/// A frame whose whole buffer (stride padding included) is zero, so nothing uninitialised can
/// reach the encoder.
pub(crate) fn zeroed_frame(format: Pixel, width: u32, height: u32) -> frame::Video {
    let mut f = frame::Video::new(format, width, height);
    for plane in 0..f.planes() {
        f.data_mut(plane).fill(0);
    }
    f
}

/// The CPU feature list handed to x264: what this CPU has, without AVX-512.
///
/// Measured on this project's machines (x264 0.164.3095, Debian 12, an AVX-512 CPU): with
/// x264's AVX-512 code enabled, encodes of small frames (≤ 5 macroblocks wide, e.g. 64×48)
/// differed within one process, depending on its memory history (the same YUV input each time;
/// 3 distinct outputs in 60 encodes). `mbtree=0`, `no-asm` or AVX2-only asm each made them
/// stable, and valgrind (which runs the AVX2 path) reports nothing, so the fault lies in x264's
/// AVX-512 mbtree code. At 128×96 and above the AVX2 and AVX-512 outputs were identical, so
/// leaving AVX-512 out costs a little speed and nothing else. (x264's output does depend on the
/// CPU's feature set — SSE2-only differs from AVX2 — so files are byte-identical across runs and
/// machines of one CPU generation, not across all CPUs.)
#[cfg(target_arch = "x86_64")]
pub fn x264_cpu_flags() -> Option<String> {
    use std::arch::is_x86_feature_detected as has;
    if !has!("sse2") {
        return None;
    }
    // x264's names are cumulative (e.g. "BMI1" implies AVX): add one only when everything it
    // implies is present.
    let mut names = vec!["MMX2", "SSE", "SSE2"];
    let sse3 = has!("sse3");
    let ssse3 = sse3 && has!("ssse3");
    let sse41 = ssse3 && has!("sse4.1");
    let sse42 = sse41 && has!("sse4.2");
    let avx = sse42 && has!("avx");
    let lzcnt = has!("lzcnt");
    let fma = avx && has!("fma");
    let bmi1 = avx && lzcnt && has!("bmi1");
    let bmi2 = bmi1 && has!("bmi2");
    let avx2 = fma && bmi2 && has!("avx2");
    for (on, name) in [
        (sse3, "SSE3"),
        (ssse3, "SSSE3"),
        (sse41, "SSE4.1"),
        (sse42, "SSE4.2"),
        (avx, "AVX"),
        (fma, "FMA3"),
        (lzcnt, "LZCNT"),
        (bmi1, "BMI1"),
        (bmi2, "BMI2"),
        (avx2, "AVX2"),
    ] {
        if on {
            names.push(name);
        }
    }
    names.push("Cache64");
    Some(names.join(","))
}

/// Elsewhere x264 picks its own CPU features.
#[cfg(not(target_arch = "x86_64"))]
pub fn x264_cpu_flags() -> Option<String> {
    None
}

struct EncoderParts {
    output: format::context::Output,
    encoder: ff::encoder::Video,
    encoder_tb: Rational,
    stream_tb: Rational,
}

fn open_encoder(tmp: &Path, cfg: &EncodeConfig, codec: ff::Codec) -> Result<EncoderParts, String> {
    let mut output =
        format::output_as(tmp, "mp4").map_err(|e| format!("creating {}: {e}", tmp.display()))?;
    let global_header = output
        .format()
        .flags()
        .contains(format::Flags::GLOBAL_HEADER);

    let fps = i32::try_from(cfg.fps).map_err(|_| format!("fps {} too large", cfg.fps))?;
    let encoder_tb = Rational::new(1, fps);
    let mut enc = codec::context::Context::new_with_codec(codec)
        .encoder()
        .video()
        .map_err(|e| format!("allocating the {} encoder: {e}", cfg.codec.encoder_name()))?;
    enc.set_width(cfg.width);
    enc.set_height(cfg.height);
    enc.set_format(Pixel::YUV420P);
    enc.set_time_base(encoder_tb);
    enc.set_frame_rate(Some(Rational::new(fps, 1)));
    enc.set_gop(cfg.gop);
    enc.set_threading(threading::Config {
        kind: threading::Type::Frame,
        count: 1,
        ..Default::default()
    });
    let mut flags = codec::Flags::BITEXACT;
    if global_header {
        flags |= codec::Flags::GLOBAL_HEADER;
    }
    enc.set_flags(flags);

    let mut opts = Dictionary::new();
    opts.set("preset", &cfg.preset);
    opts.set("crf", &cfg.crf.to_string());
    match cfg.codec {
        VideoCodec::H264 => {
            opts.set("threads", "1");
            if let Some(asm) = x264_cpu_flags() {
                opts.set("x264-params", &format!("asm={asm}"));
            }
        }
        // lp = logical processors: SVT-AV1 sizes its thread pools from it.
        VideoCodec::Av1 => opts.set("svtav1-params", "lp=1"),
    }
    let encoder = enc.open_with(opts).map_err(|e| {
        format!(
            "opening the {} encoder (preset {:?}, crf {}): {e}",
            cfg.codec.encoder_name(),
            cfg.preset,
            cfg.crf
        )
    })?;

    {
        let mut stream = output
            .add_stream(codec)
            .map_err(|e| format!("adding the video stream: {e}"))?;
        stream.set_time_base(encoder_tb);
        stream.set_avg_frame_rate(Rational::new(fps, 1));
        stream.set_parameters(&encoder);
    }

    let mut fmt_opts = Dictionary::new();
    fmt_opts.set("fflags", "+bitexact");
    let left = output
        .write_header_with(fmt_opts)
        .map_err(|e| format!("writing the mp4 header: {e}"))?;
    if let Some((k, v)) = left.iter().next() {
        return Err(format!("the mp4 muxer ignored the option {k}={v}"));
    }
    drop(left);
    let stream_tb = output
        .stream(0)
        .map(|s| s.time_base())
        .ok_or_else(|| "the mp4 muxer lost the video stream".to_string())?;
    Ok(EncoderParts {
        output,
        encoder,
        encoder_tb,
        stream_tb,
    })
}

impl VideoWriter {
    /// Starts an MP4 at `path` (written under a temporary name until [`finish`]).
    ///
    /// Fails with [`MediaErrorKind::InvalidConfig`] for an odd or out-of-range size, zero fps or
    /// a CRF out of range, and [`MediaErrorKind::EncoderUnavailable`] when the system FFmpeg
    /// lacks the encoder.
    ///
    /// [`finish`]: VideoWriter::finish
    pub fn create(path: &Path, cfg: &EncodeConfig) -> Result<VideoWriter, MediaError> {
        init();
        cfg.validate()
            .map_err(|m| MediaError::at(path, MediaErrorKind::InvalidConfig(m)))?;
        let codec = ff::encoder::find_by_name(cfg.codec.encoder_name()).ok_or_else(|| {
            MediaError::at(
                path,
                MediaErrorKind::EncoderUnavailable(cfg.codec.encoder_name()),
            )
        })?;
        let tmp_path = temp_path_for(path);
        let parts = match open_encoder(&tmp_path, cfg, codec) {
            Ok(p) => p,
            Err(message) => {
                let _ = std::fs::remove_file(&tmp_path);
                return Err(MediaError::at(
                    path,
                    MediaErrorKind::Encode { frame: 0, message },
                ));
            }
        };
        let flags =
            scaling::Flags::BILINEAR | scaling::Flags::ACCURATE_RND | scaling::Flags::BITEXACT;
        let scaler = scaling::Context::get(
            Pixel::RGB24,
            cfg.width,
            cfg.height,
            Pixel::YUV420P,
            cfg.width,
            cfg.height,
            flags,
        );
        let scaler = match scaler {
            Ok(s) => s,
            Err(e) => {
                drop(parts);
                let _ = std::fs::remove_file(&tmp_path);
                return Err(MediaError::at(
                    path,
                    MediaErrorKind::Scale(format!("rgb24 to yuv420p: {e}")),
                ));
            }
        };
        Ok(VideoWriter {
            path: path.to_path_buf(),
            tmp_path,
            cfg: cfg.clone(),
            output: Some(parts.output),
            encoder: parts.encoder,
            scaler,
            rgb: zeroed_frame(Pixel::RGB24, cfg.width, cfg.height),
            encoder_tb: parts.encoder_tb,
            stream_tb: parts.stream_tb,
            frames: 0,
            finished: false,
        })
    }

    /// The configuration this writer encodes with.
    pub fn config(&self) -> &EncodeConfig {
        &self.cfg
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn err(&self, kind: MediaErrorKind) -> MediaError {
        MediaError::at(&self.path, kind)
    }

    fn encode_err(&self, what: &str, e: ff::Error) -> MediaError {
        self.err(MediaErrorKind::Encode {
            frame: self.frames,
            message: format!("{what}: {e}"),
        })
    }

    /// Encodes one packed RGB24 frame (`width × height × 3` bytes, rows top to bottom). Its pts
    /// is the number of frames pushed before it.
    pub fn push_rgb(&mut self, rgb: &[u8]) -> Result<(), MediaError> {
        let w = self.cfg.width as usize;
        let h = self.cfg.height as usize;
        let row = w * 3;
        if rgb.len() != row * h {
            return Err(self.err(MediaErrorKind::FrameSize {
                frame: self.frames,
                expected: row * h,
                got: rgb.len(),
            }));
        }
        let stride = self.rgb.stride(0);
        {
            let dst = self.rgb.data_mut(0);
            for (y, src) in rgb.chunks_exact(row).enumerate() {
                dst[y * stride..y * stride + row].copy_from_slice(src);
            }
        }
        // A fresh YUV frame per push: the encoder may keep a reference to the last one.
        let mut yuv = zeroed_frame(Pixel::YUV420P, self.cfg.width, self.cfg.height);
        if let Err(e) = self.scaler.run(&self.rgb, &mut yuv) {
            return Err(self.err(MediaErrorKind::Scale(format!(
                "rgb24 to yuv420p at frame {}: {e}",
                self.frames
            ))));
        }
        let pts = i64::try_from(self.frames).unwrap_or(i64::MAX);
        yuv.set_pts(Some(pts));
        if let Err(e) = self.encoder.send_frame(&yuv) {
            return Err(self.encode_err("sending the frame to the encoder", e));
        }
        self.drain()?;
        self.frames += 1;
        Ok(())
    }

    /// Moves every packet the encoder has ready into the muxer.
    fn drain(&mut self) -> Result<(), MediaError> {
        let mut packet = Packet::empty();
        loop {
            match self.encoder.receive_packet(&mut packet) {
                Ok(()) => {
                    packet.set_stream(0);
                    packet.rescale_ts(self.encoder_tb, self.stream_tb);
                    let Some(output) = self.output.as_mut() else {
                        return Err(self.err(MediaErrorKind::Encode {
                            frame: self.frames,
                            message: "the writer was already finished".to_string(),
                        }));
                    };
                    if let Err(e) = packet.write_interleaved(output) {
                        return Err(self.encode_err("writing a packet", e));
                    }
                }
                Err(ff::Error::Eof) => return Ok(()),
                Err(e) if is_eagain(&e) => return Ok(()),
                Err(e) => return Err(self.encode_err("receiving a packet from the encoder", e)),
            }
        }
    }

    /// Flushes the encoder, writes the MP4 trailer and renames the file to its final name.
    /// A writer with no frames pushed is an error (and leaves no file).
    pub fn finish(mut self) -> Result<EncodeSummary, MediaError> {
        if self.frames == 0 {
            return Err(self.err(MediaErrorKind::Encode {
                frame: 0,
                message: "no frames were pushed".to_string(),
            }));
        }
        if let Err(e) = self.encoder.send_eof() {
            return Err(self.encode_err("flushing the encoder", e));
        }
        self.drain()?;
        let Some(mut output) = self.output.take() else {
            return Err(self.err(MediaErrorKind::Encode {
                frame: self.frames,
                message: "the writer was already finished".to_string(),
            }));
        };
        if let Err(e) = output.write_trailer() {
            return Err(self.encode_err("writing the mp4 trailer", e));
        }
        // Closes the file (avio_close) before the rename.
        drop(output);
        let bytes = std::fs::metadata(&self.tmp_path)
            .map_err(|source| {
                self.err(MediaErrorKind::Io {
                    op: "reading the size of the finished video",
                    source,
                })
            })?
            .len();
        std::fs::rename(&self.tmp_path, &self.path).map_err(|source| {
            self.err(MediaErrorKind::Io {
                op: "renaming the finished video into place",
                source,
            })
        })?;
        self.finished = true;
        Ok(EncodeSummary {
            path: self.path.clone(),
            frames: self.frames,
            bytes,
        })
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if !self.finished {
            // Close the file first, then remove the partial video.
            drop(self.output.take());
            let _ = std::fs::remove_file(&self.tmp_path);
        }
    }
}

impl std::fmt::Debug for VideoWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoWriter")
            .field("path", &self.path)
            .field("cfg", &self.cfg)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

// ---------------------------------------------------------------------------------------------
// Probing
// ---------------------------------------------------------------------------------------------

/// What a video file holds (its best video stream).
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    /// FFmpeg's short codec name: `h264`, `av1`, `hevc`, ...
    pub codec: String,
    /// Coded width in pixels.
    pub width: u32,
    /// Coded height in pixels.
    pub height: u32,
    /// Frames: counted packets for [`probe`]; the container's declared count (0 when unknown)
    /// for [`VideoReader::info`].
    pub frames: u64,
    /// Duration of the stream in seconds.
    pub duration_s: f64,
    /// Frames per second (the stream's average frame rate).
    pub fps: f64,
    /// FFmpeg's pixel format name: `yuv420p`, ...
    pub pix_fmt: String,
}

struct Opened {
    input: format::context::Input,
    stream_index: usize,
    time_base: Rational,
    declared_frames: u64,
    stream_duration: i64,
    start_time: i64,
    info: VideoInfo,
    parameters: codec::Parameters,
}

/// Opens the container and reads the best video stream's description (no decoding).
fn open_input(path: &Path) -> Result<Opened, MediaError> {
    init();
    if std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.len() == 0) {
        return Err(MediaError::at(
            path,
            MediaErrorKind::Corrupt("the file is empty (0 bytes)".to_string()),
        ));
    }
    // FFmpeg's message for a missing file is "No such file or directory"; say what it was.
    let input = format::input(path)
        .map_err(|e| MediaError::at(path, MediaErrorKind::Open(e.to_string())))?;
    let stream = input
        .streams()
        .best(media::Type::Video)
        .ok_or_else(|| MediaError::at(path, MediaErrorKind::NoVideoStream))?;
    let stream_index = stream.index();
    let time_base = stream.time_base();
    let parameters = stream.parameters();
    let codec_name = parameters.id().name().to_string();
    let mut fps = rational_f64(stream.avg_frame_rate());
    if fps <= 0.0 {
        fps = rational_f64(stream.rate());
    }
    let declared_frames = u64::try_from(stream.frames()).unwrap_or(0);
    let stream_duration = stream.duration();
    let start_time = stream.start_time();
    let mut duration_s = if stream_duration > 0 {
        stream_duration as f64 * rational_f64(time_base)
    } else {
        0.0
    };
    if duration_s <= 0.0 && input.duration() > 0 {
        duration_s = input.duration() as f64 / 1e6; // AV_TIME_BASE units
    }
    // Width, height and pixel format live in the codec parameters; read them through a codec
    // context (opening a decoder is cheap and needs no packet).
    let ctx = codec::context::Context::from_parameters(parameters.clone())
        .map_err(|e| MediaError::at(path, MediaErrorKind::Open(e.to_string())))?;
    let decoder = ctx
        .decoder()
        .video()
        .map_err(|_| MediaError::at(path, MediaErrorKind::NoDecoder(codec_name.clone())))?;
    let info = VideoInfo {
        codec: codec_name,
        width: decoder.width(),
        height: decoder.height(),
        frames: declared_frames,
        duration_s,
        fps,
        pix_fmt: decoder.format().descriptor().map_or_else(
            || format!("{:?}", decoder.format()).to_lowercase(),
            |d| d.name().to_string(),
        ),
    };
    Ok(Opened {
        input,
        stream_index,
        time_base,
        declared_frames,
        stream_duration,
        start_time,
        info,
        parameters,
    })
}

/// Describes the best video stream of `path`, counting its frames by demuxing packets (no
/// decoding: fast). The duration is the stream's, or the span of the packets' timestamps when
/// the container does not record it.
///
/// A missing file, a file that is not a media container, one with no video stream or no frames,
/// or one whose index declares another frame count than it holds is an error naming the path.
/// Where such a failure comes from an MP4 that ends before its own top-level boxes do (its
/// `moov` or `mdat` cut off: a copy or download cut short), the error is
/// [`MediaErrorKind::Truncated`], whatever FFmpeg made of it; a complete file whose header
/// lies (absurd frame counts or durations) stays [`MediaErrorKind::Corrupt`].
pub fn probe(path: &Path) -> Result<VideoInfo, MediaError> {
    probe_inner(path).map_err(|e| match iso_bmff_truncation(path) {
        Some(what) if !matches!(e.kind, MediaErrorKind::Truncated(_)) => MediaError::at(
            path,
            MediaErrorKind::Truncated(format!("{what} ({})", e.kind)),
        ),
        _ => e,
    })
}

/// Where an ISO base media file (MP4, MOV: its first box is `ftyp`) ends before its top-level
/// boxes do, which box and how many bytes are missing; `None` for a complete file, another
/// format, or a file that cannot be read.
fn iso_bmff_truncation(path: &Path) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    let mut offset: u64 = 0;
    let mut first = true;
    while offset < len {
        let mut head = [0u8; 16];
        f.seek(SeekFrom::Start(offset)).ok()?;
        let n = f.read(&mut head).ok()?;
        if first && (n < 8 || &head[4..8] != b"ftyp") {
            return None;
        }
        first = false;
        if n < 8 {
            return Some(format!(
                "the file ends {} bytes into a box header at byte {offset}",
                len - offset
            ));
        }
        let kind = String::from_utf8_lossy(&head[4..8]).into_owned();
        if !head[4..8]
            .iter()
            .all(|b| b.is_ascii_graphic() || *b == b' ')
        {
            // not a box boundary: the structure is broken, not cut short
            return None;
        }
        let size32 = u64::from(u32::from_be_bytes([head[0], head[1], head[2], head[3]]));
        let size = match size32 {
            0 => return None, // the last box runs to the end of the file
            1 if n >= 16 => u64::from_be_bytes([
                head[8], head[9], head[10], head[11], head[12], head[13], head[14], head[15],
            ]),
            1 => {
                return Some(format!(
                    "the file ends inside the 64-bit size of the '{kind}' box at byte {offset}"
                ));
            }
            s => s,
        };
        if size < 8 {
            return None;
        }
        let end = offset.checked_add(size)?;
        if end > len {
            return Some(format!(
                "the '{kind}' box at byte {offset} declares {size} bytes but the file ends {}                  bytes short of it ({len} bytes)",
                end - len
            ));
        }
        offset = end;
    }
    None
}

fn probe_inner(path: &Path) -> Result<VideoInfo, MediaError> {
    let mut opened = open_input(path)?;
    let mut count: u64 = 0;
    let mut first_pts: Option<i64> = None;
    let mut end_pts: Option<i64> = None;
    // the span of every stream's packets (s), against the container's own declared duration
    let time_bases: Vec<f64> = opened
        .input
        .streams()
        .map(|s| rational_f64(s.time_base()))
        .collect();
    let container_s = opened.input.duration() as f64 / 1e6; // AV_TIME_BASE units
    let (mut all_first_s, mut all_end_s) = (f64::INFINITY, f64::NEG_INFINITY);
    loop {
        let mut packet = Packet::empty();
        match packet.read(&mut opened.input) {
            Ok(()) => {
                if let (Some(pts), Some(tb)) = (packet.pts(), time_bases.get(packet.stream())) {
                    all_first_s = all_first_s.min(pts as f64 * tb);
                    all_end_s = all_end_s.max((pts + packet.duration().max(0)) as f64 * tb);
                }
                if packet.stream() != opened.stream_index {
                    continue;
                }
                if packet.is_corrupt() {
                    return Err(MediaError::at(
                        path,
                        MediaErrorKind::Decode {
                            frame: count,
                            message: "the demuxer flagged the packet as corrupt".to_string(),
                        },
                    ));
                }
                count += 1;
                if let Some(pts) = packet.pts() {
                    first_pts = Some(first_pts.map_or(pts, |f| f.min(pts)));
                    let end = pts + packet.duration().max(0);
                    end_pts = Some(end_pts.map_or(end, |e| e.max(end)));
                }
            }
            Err(ff::Error::Eof) => break,
            Err(e) => {
                return Err(MediaError::at(
                    path,
                    MediaErrorKind::Decode {
                        frame: count,
                        message: format!("demuxing: {e}"),
                    },
                ));
            }
        }
    }
    if count == 0 {
        return Err(MediaError::at(
            path,
            MediaErrorKind::Corrupt("the video stream holds no frames".to_string()),
        ));
    }
    if opened.declared_frames > 0 && count != opened.declared_frames {
        return Err(MediaError::at(
            path,
            MediaErrorKind::Corrupt(format!(
                "the container declares {} frames but {count} could be read",
                opened.declared_frames
            )),
        ));
    }
    let mut info = opened.info;
    info.frames = count;
    // A header that declares far more time than the packets span is corrupt (a patched
    // `mdhd`/`mvhd` or Matroska Duration): say so rather than carry a duration nothing holds.
    // The bound is loose (twice the span plus 10 s) so that an audio track or an edit list
    // that outlasts the video a little never trips it.
    if let (Some(first), Some(end)) = (first_pts, end_pts) {
        let span_s = (end - first).max(0) as f64 * rational_f64(opened.time_base);
        let declared_s = info.duration_s;
        if declared_s.is_finite() && declared_s > 2.0 * span_s + MAX_DURATION_SLACK_S {
            let rate = if info.fps > 0.0 {
                format!(
                    " (about {:.3e} frames at {} fps)",
                    declared_s * info.fps,
                    info.fps
                )
            } else {
                String::new()
            };
            return Err(MediaError::at(
                path,
                MediaErrorKind::Corrupt(format!(
                    "the header declares a duration of {declared_s:.6e} s{rate} but its \
                     {count} frames span {span_s:.3} s: the header is corrupt"
                )),
            ));
        }
    }
    // The container's duration (MP4 `mvhd`, which FFmpeg does not recompute) against what
    // every stream's packets span, so a long audio track never trips it.
    let all_span_s = (all_end_s - all_first_s).max(0.0);
    if container_s.is_finite()
        && all_span_s.is_finite()
        && container_s > 2.0 * all_span_s + MAX_DURATION_SLACK_S
    {
        return Err(MediaError::at(
            path,
            MediaErrorKind::Corrupt(format!(
                "the container declares a duration of {container_s:.6e} s but the packets of \
                 all its streams span {all_span_s:.3} s: the header is corrupt"
            )),
        ));
    }
    if opened.stream_duration <= 0
        && let (Some(first), Some(end)) = (first_pts, end_pts)
    {
        info.duration_s = (end - first) as f64 * rational_f64(opened.time_base);
    }
    if info.fps <= 0.0 && info.duration_s > 0.0 {
        info.fps = count as f64 / info.duration_s;
    }
    Ok(info)
}

// ---------------------------------------------------------------------------------------------
// Decoding
// ---------------------------------------------------------------------------------------------

/// The pixel layout [`VideoReader`] delivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PixelFormat {
    /// Packed 8-bit RGB, 3 bytes per pixel.
    #[default]
    Rgb24,
    /// 8-bit luma, 1 byte per pixel.
    Gray8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb24 => 3,
            PixelFormat::Gray8 => 1,
        }
    }

    fn ffmpeg(self) -> Pixel {
        match self {
            PixelFormat::Rgb24 => Pixel::RGB24,
            PixelFormat::Gray8 => Pixel::GRAY8,
        }
    }
}

/// How [`VideoReader`] decodes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeOptions {
    /// Decoder threads (frame threading); 0 lets FFmpeg choose. Default 1: on few cores, decode
    /// several videos at once with one thread each.
    pub threads: usize,
    /// The delivered pixel layout.
    pub format: PixelFormat,
    /// Scale every frame to `(width, height)` with swscale (bilinear); `None` keeps the size.
    pub size: Option<(u32, u32)>,
    /// Turn bitstream errors the decoder would conceal into errors (FFmpeg's
    /// `err_detect=explode`). Default false, like the FFmpeg CLI.
    pub strict: bool,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        DecodeOptions {
            threads: 1,
            format: PixelFormat::Rgb24,
            size: None,
            strict: false,
        }
    }
}

/// Where a decoded frame sits in the video; the pixels go to the caller's buffer
/// ([`VideoReader::read_into`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMeta {
    /// 0-based index in decode output (presentation) order.
    pub index: u64,
    /// Presentation time in seconds (the decoder's best-effort timestamp × the stream's time
    /// base; `index / fps` when the container gives none).
    pub pts_s: f64,
    /// Width of the delivered frame.
    pub width: u32,
    /// Height of the delivered frame.
    pub height: u32,
}

/// A decoded frame, packed (no stride padding): `width × height × bytes_per_pixel` bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// 0-based index in presentation order.
    pub index: u64,
    /// Presentation time in seconds.
    pub pts_s: f64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The pixels, rows top to bottom.
    pub data: Vec<u8>,
}

/// Decodes the best video stream of a file into packed frames, in presentation order, draining
/// the decoder at the end of the stream.
pub struct VideoReader {
    path: PathBuf,
    input: format::context::Input,
    stream_index: usize,
    time_base: f64,
    /// The stream's first presentation time in seconds (0 when the container does not say).
    start_time_s: f64,
    decoder: ff::decoder::Video,
    converter: Converter,
    decoded: frame::Video,
    /// Whether `decoded` holds the frame [`VideoReader::next_meta`] returned last.
    has_decoded: bool,
    info: VideoInfo,
    format: PixelFormat,
    out_size: (u32, u32),
    next_index: u64,
    /// Frames the decoder produced since the file was opened, delivered or skipped.
    n_decoded: u64,
    /// Set by a seek: the next frame's index is derived from its presentation time.
    reindex: bool,
    /// After a seek: `Some(None)` until the first packet is read, then `Some(its pts)` while
    /// the packets that follow it present before it (leading pictures of an open GOP, which
    /// reference frames before the seek point) and are dropped unsent.
    leading: Option<Option<i64>>,
    eof_sent: bool,
    done: bool,
}

/// Converts decoded frames to a packed layout and size with swscale (bilinear), keeping the
/// scaler while the source format and size stay the same.
pub(crate) struct Converter {
    scaler: Option<(scaling::Context, Pixel, u32, u32)>,
    converted: frame::Video,
    format: Pixel,
    bytes_per_pixel: usize,
}

impl Converter {
    pub(crate) fn new(format: Pixel, bytes_per_pixel: usize) -> Converter {
        Converter {
            scaler: None,
            converted: frame::Video::empty(),
            format,
            bytes_per_pixel,
        }
    }

    /// Converts `src` to `out_size` and appends its rows, packed, to `buf`. The error says
    /// what failed (the caller adds where).
    pub(crate) fn append(
        &mut self,
        src: &frame::Video,
        out_size: (u32, u32),
        buf: &mut Vec<u8>,
    ) -> Result<(), String> {
        let (src_fmt, src_w, src_h) = (src.format(), src.width(), src.height());
        let stale = !matches!(&self.scaler, Some((_, f, w, h)) if *f == src_fmt && *w == src_w && *h == src_h);
        if stale {
            let scaler = scaling::Context::get(
                src_fmt,
                src_w,
                src_h,
                self.format,
                out_size.0,
                out_size.1,
                scaling::Flags::BILINEAR,
            )
            .map_err(|e| {
                format!(
                    "{src_fmt:?} {src_w}x{src_h} to {:?} {}x{}: {e}",
                    self.format, out_size.0, out_size.1
                )
            })?;
            self.scaler = Some((scaler, src_fmt, src_w, src_h));
        }
        let Some((scaler, ..)) = self.scaler.as_mut() else {
            return Err("no scaler".to_string());
        };
        scaler
            .run(src, &mut self.converted)
            .map_err(|e| e.to_string())?;
        let (w, h) = out_size;
        let row = w as usize * self.bytes_per_pixel;
        let stride = self.converted.stride(0);
        let data = self.converted.data(0);
        buf.reserve(row * h as usize);
        for y in 0..h as usize {
            buf.extend_from_slice(&data[y * stride..y * stride + row]);
        }
        Ok(())
    }
}

fn check_target_size(path: &Path, out_size: (u32, u32)) -> Result<(), MediaError> {
    if out_size.0 == 0
        || out_size.1 == 0
        || out_size.0 > MAX_DIMENSION
        || out_size.1 > MAX_DIMENSION
    {
        return Err(MediaError::at(
            path,
            MediaErrorKind::Scale(format!(
                "target size {}x{} is outside 1..={MAX_DIMENSION} on a side",
                out_size.0, out_size.1
            )),
        ));
    }
    Ok(())
}

impl VideoReader {
    /// Opens `path` for decoding. Errors name the path: a missing or non-video file, no video
    /// stream, no decoder, a zero or oversized target size.
    pub fn open(path: &Path, opts: &DecodeOptions) -> Result<VideoReader, MediaError> {
        let opened = open_input(path)?;
        let mut ctx = codec::context::Context::from_parameters(opened.parameters.clone())
            .map_err(|e| MediaError::at(path, MediaErrorKind::Open(e.to_string())))?;
        ctx.set_threading(threading::Config {
            kind: threading::Type::Frame,
            count: opts.threads,
            ..Default::default()
        });
        let mut dec = ctx.decoder();
        dec.set_packet_time_base(opened.time_base);
        if opts.strict {
            dec.check(ff::decoder::Check::EXPLODE | ff::decoder::Check::CRC);
        }
        let decoder = dec.video().map_err(|_| {
            MediaError::at(path, MediaErrorKind::NoDecoder(opened.info.codec.clone()))
        })?;
        let out_size = opts.size.unwrap_or((opened.info.width, opened.info.height));
        check_target_size(path, out_size)?;
        let start_time_s = if opened.start_time == i64::MIN {
            // AV_NOPTS_VALUE
            0.0
        } else {
            opened.start_time as f64 * rational_f64(opened.time_base)
        };
        Ok(VideoReader {
            path: path.to_path_buf(),
            input: opened.input,
            stream_index: opened.stream_index,
            time_base: rational_f64(opened.time_base),
            start_time_s,
            decoder,
            converter: Converter::new(opts.format.ffmpeg(), opts.format.bytes_per_pixel()),
            decoded: frame::Video::empty(),
            has_decoded: false,
            info: opened.info,
            format: opts.format,
            out_size,
            next_index: 0,
            n_decoded: 0,
            reindex: false,
            leading: None,
            eof_sent: false,
            done: false,
        })
    }

    /// The stream's description from the container (`frames` is the declared count, 0 when
    /// the container does not say; [`probe`] counts).
    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// The size of the delivered frames.
    pub fn output_size(&self) -> (u32, u32) {
        self.out_size
    }

    /// Delivers frames at `size` from now on (a size chosen from [`info`](VideoReader::info)
    /// after opening); a zero or oversized side is an error, as at [`open`](VideoReader::open).
    pub fn set_output_size(&mut self, size: (u32, u32)) -> Result<(), MediaError> {
        check_target_size(&self.path, size)?;
        if size != self.out_size {
            self.out_size = size;
            self.converter = Converter::new(self.format.ffmpeg(), self.format.bytes_per_pixel());
        }
        Ok(())
    }

    /// The delivered pixel layout.
    pub fn pixel_format(&self) -> PixelFormat {
        self.format
    }

    /// The file being decoded.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The index of the next frame: frames delivered or skipped so far in this file (after a
    /// [`seek_before`](VideoReader::seek_before), counted from the frame it lands on, whose
    /// index is its presentation time × fps).
    pub fn frames_read(&self) -> u64 {
        self.next_index
    }

    /// Frames the decoder produced since the file was opened, whether delivered or skipped:
    /// the work done, which a seek keeps small.
    pub fn frames_decoded(&self) -> u64 {
        self.n_decoded
    }

    fn decode_err(&self, message: String) -> MediaError {
        MediaError::at(
            &self.path,
            MediaErrorKind::Decode {
                frame: self.next_index,
                message,
            },
        )
    }

    /// Moves to the key frame at or before presentation time `t_s` (seconds, the time
    /// [`FrameMeta::pts_s`] reports): the container seeks there and the decoder is flushed, so
    /// the next frame decoded is that key frame. A container that cannot seek is an error; a
    /// time before the first key frame lands on the first. Whether the frames from there on
    /// equal those of a decode from the start depends on the stream's key frames being
    /// closed-GOP or, for an open GOP, on the key frame being an exact recovery point (the
    /// packets right after it that present before it — its leading pictures, which reference
    /// frames before it — are dropped unsent: they show times before the key frame and could
    /// not decode); the caller checks that the landing frame is not later than it asked
    /// ([`crate::frames`] does, and backs off).
    pub fn seek_before(&mut self, t_s: f64) -> Result<(), MediaError> {
        let ts = if t_s.is_finite() {
            (t_s * 1e6).floor() as i64
        } else {
            i64::MIN
        };
        self.input
            .seek(ts, ..ts)
            .map_err(|e| self.decode_err(format!("seeking to {t_s:.6} s: {e}")))?;
        self.decoder.flush();
        self.leading = Some(None);
        self.has_decoded = false;
        self.eof_sent = false;
        self.done = false;
        self.reindex = true;
        Ok(())
    }

    /// Decodes the next frame without converting it: its place in the video. Its pixels can
    /// then be had with [`pixels_into`](VideoReader::pixels_into) (until the next call);
    /// frames that are not wanted cost no conversion. `Ok(None)` at the end of the stream.
    pub fn next_meta(&mut self) -> Result<Option<FrameMeta>, MediaError> {
        self.has_decoded = false;
        if self.done {
            return Ok(None);
        }
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => break,
                Err(ff::Error::Eof) => {
                    self.done = true;
                    return Ok(None);
                }
                Err(e) if is_eagain(&e) => {
                    if self.eof_sent {
                        // A drained decoder must answer EOF; stop rather than spin.
                        self.done = true;
                        return Ok(None);
                    }
                    self.feed()?;
                }
                Err(e) => {
                    self.done = true;
                    return Err(self.decode_err(e.to_string()));
                }
            }
        }
        self.n_decoded += 1;
        let stamp = self.decoded.timestamp().or(self.decoded.pts());
        if self.reindex {
            self.reindex = false;
            if let Some(ts) = stamp
                && self.info.fps > 0.0
            {
                let t = ts as f64 * self.time_base - self.start_time_s;
                self.next_index = (t * self.info.fps).round().max(0.0) as u64;
            }
        }
        let index = self.next_index;
        let pts_s = match stamp {
            Some(ts) => ts as f64 * self.time_base,
            None if self.info.fps > 0.0 => index as f64 / self.info.fps,
            None => 0.0,
        };
        self.next_index += 1;
        self.has_decoded = true;
        let (width, height) = self.out_size;
        Ok(Some(FrameMeta {
            index,
            pts_s,
            width,
            height,
        }))
    }

    /// The pixels of the frame [`next_meta`](VideoReader::next_meta) returned last, converted
    /// and copied row by row into `buf` (cleared and refilled).
    pub fn pixels_into(&mut self, buf: &mut Vec<u8>) -> Result<(), MediaError> {
        let frame = self.next_index.saturating_sub(1);
        if !self.has_decoded {
            return Err(MediaError::at(
                &self.path,
                MediaErrorKind::Decode {
                    frame,
                    message: "no decoded frame to convert".to_string(),
                },
            ));
        }
        buf.clear();
        self.converter
            .append(&self.decoded, self.out_size, buf)
            .map_err(|m| {
                MediaError::at(
                    &self.path,
                    MediaErrorKind::Scale(format!("at frame {frame}: {m}")),
                )
            })
    }

    /// Decodes the next frame into `buf` (cleared and refilled, so one buffer serves a whole
    /// video without reallocating). `Ok(None)` at the end of the stream.
    pub fn read_into(&mut self, buf: &mut Vec<u8>) -> Result<Option<FrameMeta>, MediaError> {
        match self.next_meta() {
            Ok(Some(meta)) => match self.pixels_into(buf) {
                Ok(()) => Ok(Some(meta)),
                Err(e) => {
                    self.done = true;
                    Err(e)
                }
            },
            other => other,
        }
    }

    /// Decodes the next frame into a new [`Frame`]. `Ok(None)` at the end of the stream.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, MediaError> {
        let mut data = Vec::new();
        Ok(self.read_into(&mut data)?.map(|m| Frame {
            index: m.index,
            pts_s: m.pts_s,
            width: m.width,
            height: m.height,
            data,
        }))
    }

    /// Sends the next packet of the stream to the decoder, or EOF at the end of the file.
    fn feed(&mut self) -> Result<(), MediaError> {
        loop {
            let mut packet = Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() != self.stream_index {
                        continue;
                    }
                    match (self.leading, packet.pts()) {
                        (Some(None), pts) => self.leading = pts.map(Some),
                        (Some(Some(key)), Some(pts)) if pts < key => continue,
                        (Some(_), _) => self.leading = None,
                        (None, _) => {}
                    }
                    return match self.decoder.send_packet(&packet) {
                        Ok(()) => Ok(()),
                        Err(e) => {
                            self.done = true;
                            Err(self.decode_err(e.to_string()))
                        }
                    };
                }
                Err(ff::Error::Eof) => {
                    self.eof_sent = true;
                    return self.decoder.send_eof().map_err(|e| {
                        self.done = true;
                        self.decode_err(format!("flushing the decoder: {e}"))
                    });
                }
                Err(e) => {
                    self.done = true;
                    return Err(self.decode_err(format!("demuxing: {e}")));
                }
            }
        }
    }
}

impl std::fmt::Debug for VideoReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoReader")
            .field("path", &self.path)
            .field("info", &self.info)
            .field("format", &self.format)
            .field("out_size", &self.out_size)
            .field("next_index", &self.next_index)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAMES: u64 = 40;
    const FPS: u32 = 10;

    /// A smooth pattern that moves two pixels right and one down per frame.
    fn pattern(w: u32, h: u32, i: u64) -> Vec<u8> {
        let mut v = Vec::with_capacity((w * h * 3) as usize);
        let t = i as f64;
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (f64::from(x) - 2.0 * t, f64::from(y) - t);
                v.push((128.0 + 90.0 * (fx / 7.0).sin()) as u8);
                v.push((128.0 + 90.0 * (fy / 5.0).cos()) as u8);
                v.push((128.0 + 60.0 * ((fx + fy) / 11.0).sin()) as u8);
            }
        }
        v
    }

    fn encode(path: &Path, cfg: &EncodeConfig) -> EncodeSummary {
        let mut w = VideoWriter::create(path, cfg).unwrap();
        for i in 0..FRAMES {
            w.push_rgb(&pattern(cfg.width, cfg.height, i)).unwrap();
        }
        w.finish().unwrap()
    }

    /// The directory holds exactly these file names (no temporary leftovers).
    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    fn round_trip(codec: VideoCodec, w: u32, h: u32) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        let cfg = EncodeConfig::new(codec, w, h, FPS);
        let summary = encode(&path, &cfg);
        assert_eq!(summary.frames, FRAMES);
        assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
        assert_eq!(names(dir.path()), ["clip.mp4"], "no temporary file left");

        let info = probe(&path).unwrap();
        assert_eq!(info.frames, FRAMES);
        assert_eq!((info.width, info.height), (w, h));
        assert_eq!(info.codec, codec.codec_name());
        assert_eq!(info.pix_fmt, "yuv420p");
        assert!((info.fps - f64::from(FPS)).abs() < 1e-9, "fps {}", info.fps);
        let expected_s = FRAMES as f64 / f64::from(FPS);
        assert!(
            (info.duration_s - expected_s).abs() < 0.11,
            "duration {}",
            info.duration_s
        );

        let mut reader = VideoReader::open(&path, &DecodeOptions::default()).unwrap();
        assert_eq!(reader.info().codec, codec.codec_name());
        assert_eq!(reader.output_size(), (w, h));
        let mut pts = Vec::new();
        let mut total_err = 0.0;
        while let Some(frame) = reader.next_frame().unwrap() {
            assert_eq!(frame.index, pts.len() as u64);
            assert_eq!((frame.width, frame.height), (w, h));
            let input = pattern(w, h, frame.index);
            assert_eq!(frame.data.len(), input.len());
            let err: f64 = frame
                .data
                .iter()
                .zip(&input)
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
                .sum::<f64>()
                / input.len() as f64;
            total_err += err;
            pts.push(frame.pts_s);
        }
        assert_eq!(pts.len() as u64, FRAMES, "decoded frame count");
        assert!(reader.next_frame().unwrap().is_none(), "stays at the end");
        assert!(pts.windows(2).all(|p| p[1] > p[0]), "pts increase: {pts:?}");
        for (i, p) in pts.iter().enumerate() {
            assert!(
                (p - i as f64 / f64::from(FPS)).abs() < 1e-6,
                "pts {i} = {p}"
            );
        }
        let mae = total_err / FRAMES as f64;
        assert!(
            mae < 6.0,
            "{codec:?}: mean absolute error {mae:.2} gray levels"
        );
    }

    #[test]
    fn h264_round_trip() {
        round_trip(VideoCodec::H264, 64, 48);
    }

    #[test]
    fn av1_round_trip() {
        if !VideoCodec::Av1.available() {
            eprintln!("libsvtav1 is not in this ffmpeg: AV1 round trip skipped");
            return;
        }
        // SVT-AV1 1.4 needs at least 64 on each side.
        round_trip(VideoCodec::Av1, 64, 64);
    }

    /// The creation and modification times of the movie header (`mvhd`).
    fn mvhd_times(bytes: &[u8]) -> (u64, u64) {
        let at = bytes
            .windows(4)
            .position(|w| w == b"mvhd")
            .expect("an mp4 has an mvhd box");
        let body = &bytes[at + 4..];
        if body[0] == 1 {
            let c = u64::from_be_bytes(body[4..12].try_into().unwrap());
            let m = u64::from_be_bytes(body[12..20].try_into().unwrap());
            (c, m)
        } else {
            let c = u32::from_be_bytes(body[4..8].try_into().unwrap());
            let m = u32::from_be_bytes(body[8..12].try_into().unwrap());
            (u64::from(c), u64::from(m))
        }
    }

    /// Encodes the same frames many times — two at once on other threads, then one after the
    /// other on this one, with the process's memory in another state each time — and
    /// compares the bytes. (x264's AVX-512 code made 64×48 encodes differ within one process
    /// about one time in ten; see `x264_cpu_flags`.)
    fn assert_deterministic(codec: VideoCodec, w: u32, h: u32, sequential: usize) {
        let dir = tempfile::tempdir().unwrap();
        let cfg = EncodeConfig::new(codec, w, h, FPS);
        let reference = dir.path().join("ref.mp4");
        encode(&reference, &cfg);
        let reference = std::fs::read(&reference).unwrap();
        let a = dir.path().join("a.mp4");
        let b = dir.path().join("b.mp4");
        std::thread::scope(|s| {
            s.spawn(|| encode(&a, &cfg));
            s.spawn(|| encode(&b, &cfg));
        });
        assert!(
            std::fs::read(&a).unwrap() == reference,
            "{codec:?}: thread a differs"
        );
        assert!(
            std::fs::read(&b).unwrap() == reference,
            "{codec:?}: thread b differs"
        );
        for i in 0..sequential {
            let p = dir.path().join(format!("s{i}.mp4"));
            encode(&p, &cfg);
            assert!(
                std::fs::read(&p).unwrap() == reference,
                "{codec:?}: sequential encode {i} differs"
            );
        }
        assert_eq!(
            mvhd_times(&reference),
            (0, 0),
            "no creation time in the mp4"
        );
        assert!(
            !reference.windows(5).any(|w| w == b"Lavf5"),
            "bitexact: no libavformat version string"
        );
    }

    #[test]
    fn h264_encoding_is_byte_identical() {
        assert_deterministic(VideoCodec::H264, 64, 48, 24);
    }

    #[test]
    fn av1_encoding_is_byte_identical() {
        if VideoCodec::Av1.available() {
            assert_deterministic(VideoCodec::Av1, 64, 64, 4);
        }
    }

    #[test]
    fn truncated_file_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        encode(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, FPS));
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            iso_bmff_truncation(&path),
            None,
            "the whole file is complete"
        );
        let cut = dir.path().join("cut.mp4");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = probe(&cut).unwrap_err();
        assert!(e.to_string().contains(&*cut.to_string_lossy()), "{e}");
        assert!(matches!(e.kind, MediaErrorKind::Truncated(_)), "{e}");
        // Decoding the whole file must fail as well (at open or on the way), never panic.
        let decoded = VideoReader::open(&cut, &DecodeOptions::default()).and_then(|mut r| {
            while r.next_frame()?.is_some() {}
            Ok(r.frames_read())
        });
        let e = decoded.expect_err("a half file cannot decode completely");
        assert!(e.to_string().contains(&*cut.to_string_lossy()), "{e}");
    }

    /// A faststart MP4 written by the ffmpeg CLI (`moov` before `mdat`, as many dataset tools
    /// write them): cut inside its frame data, its header is intact and FFmpeg reads fewer
    /// packets than the index declares; that is a truncation, not a corrupt header. A complete
    /// file whose header declares an absurd duration stays corrupt.
    #[test]
    fn a_faststart_mp4_cut_in_its_frame_data_is_truncated_and_a_lying_header_is_corrupt() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fast.mp4");
        let out = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
            .arg("testsrc=size=64x48:rate=30")
            .args([
                "-frames:v",
                "60",
                "-c:v",
                "mpeg4",
                "-movflags",
                "+faststart",
            ])
            .arg(&path)
            .output()
            .expect("the ffmpeg CLI (scripts/setup.sh installs it) must run");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(&path).unwrap();
        let moov = bytes.windows(4).position(|w| w == b"moov").unwrap();
        let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap();
        assert!(moov < mdat, "not faststart");
        assert_eq!(probe(&path).unwrap().frames, 60);
        let cut = dir.path().join("cut.mp4");
        std::fs::write(&cut, &bytes[..mdat + (bytes.len() - mdat) * 2 / 3]).unwrap();
        let e = probe(&cut).unwrap_err();
        let MediaErrorKind::Truncated(what) = &e.kind else {
            panic!("not a truncation: {e}");
        };
        assert!(what.contains("'mdat' box"), "{e}");
        // the same complete file with its movie header's duration patched to 2^31 − 1 ticks
        let mut lying = bytes.clone();
        let mvhd = lying.windows(4).position(|w| w == b"mvhd").unwrap();
        // version 0: size(4) type(4) version+flags(4) creation(4) modification(4) timescale(4)
        let at = mvhd + 4 + 4 + 4 + 4 + 4;
        lying[at..at + 4].copy_from_slice(&0x7fff_ffffu32.to_be_bytes());
        let mdhd = lying.windows(4).position(|w| w == b"mdhd").unwrap();
        let at = mdhd + 4 + 4 + 4 + 4 + 4;
        lying[at..at + 4].copy_from_slice(&0x7fff_ffffu32.to_be_bytes());
        let liar = dir.path().join("liar.mp4");
        std::fs::write(&liar, &lying).unwrap();
        assert_eq!(iso_bmff_truncation(&liar), None);
        let e = probe(&liar).unwrap_err();
        assert!(matches!(e.kind, MediaErrorKind::Corrupt(_)), "{e}");
        assert!(
            e.to_string()
                .contains("the container declares a duration of 2.147484e6 s"),
            "{e}"
        );
    }

    /// Every truncation point: an error or fewer frames, never a panic.
    #[test]
    fn truncation_anywhere_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        encode(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, FPS));
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mp4");
        let step = (bytes.len() / 97).max(1);
        for n in (0..bytes.len()).step_by(step) {
            std::fs::write(&cut, &bytes[..n]).unwrap();
            let _ = probe(&cut);
            if let Ok(mut r) = VideoReader::open(&cut, &DecodeOptions::default()) {
                while let Ok(Some(_)) = r.next_frame() {}
            }
        }
    }

    /// Garbage over the middle of the frame data: with `strict` the decoder reports it, as an
    /// error naming the path and the frame reached, never a panic.
    #[test]
    fn corrupt_frame_data_is_a_decode_error_with_the_frame_index() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        encode(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, FPS));
        let mut bytes = std::fs::read(&path).unwrap();
        let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap() + 4;
        let moov = bytes.windows(4).position(|w| w == b"moov").unwrap();
        assert!(mdat < moov, "moov after mdat (no faststart)");
        let (from, to) = (mdat + (moov - mdat) / 2, mdat + (moov - mdat) * 3 / 4);
        for (k, b) in bytes[from..to].iter_mut().enumerate() {
            *b = (k as u8).wrapping_mul(37) ^ 0x5a;
        }
        let bad = dir.path().join("bad.mp4");
        std::fs::write(&bad, &bytes).unwrap();
        let opts = DecodeOptions {
            strict: true,
            ..DecodeOptions::default()
        };
        let mut r = VideoReader::open(&bad, &opts).unwrap();
        let e = loop {
            match r.next_frame() {
                Ok(Some(_)) => {}
                Ok(None) => panic!("corruption went unnoticed over {} frames", r.frames_read()),
                Err(e) => break e,
            }
        };
        let MediaErrorKind::Decode { frame, .. } = e.kind else {
            panic!("expected a decode error, got {e}");
        };
        assert!(frame > 0 && frame < FRAMES, "frame {frame}");
        let msg = e.to_string();
        assert!(msg.contains(&*bad.to_string_lossy()), "{msg}");
        assert!(msg.contains(&format!("at frame {frame}")), "{msg}");
        assert!(r.next_frame().unwrap().is_none(), "ends after the error");
    }

    #[test]
    fn odd_size_and_bad_configs_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("odd.mp4");
        let e = VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, 63, 48, 30))
            .unwrap_err();
        assert!(matches!(e.kind, MediaErrorKind::InvalidConfig(_)), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("odd.mp4") && msg.contains("width 63 is odd"),
            "{msg}"
        );
        let e = VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, 64, 47, 30))
            .unwrap_err();
        assert!(e.to_string().contains("height 47 is odd"), "{e}");
        let e = VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, 0))
            .unwrap_err();
        assert!(e.to_string().contains("fps 0"), "{e}");
        let mut cfg = EncodeConfig::new(VideoCodec::H264, 64, 48, 30);
        cfg.crf = 52;
        assert!(VideoWriter::create(&path, &cfg).is_err());
        cfg.crf = 23;
        cfg.preset = "no-such-preset".into();
        let e = VideoWriter::create(&path, &cfg).unwrap_err();
        assert!(matches!(e.kind, MediaErrorKind::Encode { .. }), "{e}");
        let e = VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::Av1, 64, 48, 30))
            .unwrap_err();
        assert!(e.to_string().contains("height 48 is below 64"), "{e}");
        assert!(names(dir.path()).is_empty(), "failed creates leave nothing");
    }

    #[test]
    fn wrong_frame_size_and_dropped_writer() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        let mut w =
            VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, 30)).unwrap();
        w.push_rgb(&pattern(64, 48, 0)).unwrap();
        let e = w.push_rgb(&[0u8; 100]).unwrap_err();
        assert!(
            matches!(
                e.kind,
                MediaErrorKind::FrameSize {
                    frame: 1,
                    expected: 9216,
                    got: 100
                }
            ),
            "{e}"
        );
        assert_eq!(
            names(dir.path()).len(),
            1,
            "one temporary file while writing"
        );
        assert!(!path.exists(), "nothing under the final name before finish");
        drop(w);
        assert!(
            names(dir.path()).is_empty(),
            "a dropped writer removes its temporary file"
        );
        let w =
            VideoWriter::create(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, 30)).unwrap();
        assert!(w.finish().is_err(), "no frames");
        assert!(names(dir.path()).is_empty());
    }

    #[test]
    fn missing_and_non_video_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.mp4");
        let e = probe(&missing).unwrap_err();
        assert!(matches!(e.kind, MediaErrorKind::Open(_)), "{e}");
        assert!(e.to_string().contains("missing.mp4"), "{e}");
        let text = dir.path().join("notes.mp4");
        std::fs::write(
            &text,
            "these are not the frames you are looking for\n".repeat(50),
        )
        .unwrap();
        let e = probe(&text).unwrap_err();
        assert!(e.to_string().contains("notes.mp4"), "{e}");
        let e = VideoReader::open(&text, &DecodeOptions::default()).unwrap_err();
        assert!(e.to_string().contains("notes.mp4"), "{e}");
        // A PNG is an image container FFmpeg opens, with one "video" frame: fine either way,
        // but never a panic.
        let empty = dir.path().join("empty.mp4");
        std::fs::write(&empty, b"").unwrap();
        assert!(probe(&empty).is_err());
    }

    #[test]
    fn gray_and_scaled_decoding_reuse_one_buffer() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        encode(&path, &EncodeConfig::new(VideoCodec::H264, 64, 48, FPS));
        let opts = DecodeOptions {
            threads: 0,
            format: PixelFormat::Gray8,
            size: Some((32, 24)),
            strict: false,
        };
        let mut r = VideoReader::open(&path, &opts).unwrap();
        let mut buf = Vec::new();
        let mut n = 0;
        let mut cap = 0;
        while let Some(meta) = r.read_into(&mut buf).unwrap() {
            assert_eq!((meta.width, meta.height), (32, 24));
            assert_eq!(buf.len(), 32 * 24);
            if n == 0 {
                cap = buf.capacity();
                // Luma of the first input frame, downscaled by 2 (BT.601 limited range).
                let rgb = pattern(64, 48, 0);
                let luma = |x: usize, y: usize| {
                    let p = &rgb[(y * 64 + x) * 3..];
                    16.0 + (65.481 * f64::from(p[0])
                        + 128.553 * f64::from(p[1])
                        + 24.966 * f64::from(p[2]))
                        / 255.0
                };
                let mut err = 0.0;
                for y in 0..24 {
                    for x in 0..32 {
                        let want = (luma(2 * x, 2 * y)
                            + luma(2 * x + 1, 2 * y)
                            + luma(2 * x, 2 * y + 1)
                            + luma(2 * x + 1, 2 * y + 1))
                            / 4.0;
                        err += (f64::from(buf[y * 32 + x]) - want).abs();
                    }
                }
                let mae = err / (32.0 * 24.0);
                assert!(mae < 8.0, "gray mean absolute error {mae:.2}");
            } else {
                assert_eq!(buf.capacity(), cap, "the buffer is reused");
            }
            n += 1;
        }
        assert_eq!(n, FRAMES);
    }

    #[test]
    fn codec_availability() {
        assert!(VideoCodec::H264.available(), "libx264 is required");
        assert_eq!(VideoCodec::Av1.encoder_name(), "libsvtav1");
    }
}
