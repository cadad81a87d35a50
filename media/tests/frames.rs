//! `wamdata_media::frames`: a video range late in a shared file (a LeRobot v3.0 file holding
//! many episodes) decodes to exactly the frames a decode from the file's start gives, while
//! decoding far fewer frames; still-image sources deliver their frames forward, at the size
//! asked for.

use std::path::Path;
use std::sync::Arc;

use wamdata_media::frames::{
    FrameError, FrameOptions, FrameSize, FrameSource, StillFilter, StreamDesc,
};
use wamdata_media::video::{DecodeOptions, EncodeConfig, VideoCodec, VideoReader, VideoWriter};

const FPS: u32 = 10;

/// A textured frame that moves, different every frame.
fn picture(w: u32, h: u32, i: u64) -> Vec<u8> {
    let mut v = Vec::with_capacity((w * h * 3) as usize);
    let t = i as f64;
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (f64::from(x) - 1.5 * t, f64::from(y) + 0.5 * t);
            v.push((128.0 + 90.0 * (fx / 6.0).sin()) as u8);
            v.push((128.0 + 80.0 * (fy / 5.0).cos()) as u8);
            v.push(((x * 7 + y * 3 + i as u32 * 11) % 256) as u8);
        }
    }
    v
}

fn encode(path: &Path, codec: VideoCodec, gop: u32, frames: u64) {
    assert!(
        codec.available(),
        "the system FFmpeg has no {} encoder (scripts/setup.sh installs it)",
        codec.encoder_name()
    );
    let mut cfg = EncodeConfig::new(codec, 64, 64, FPS);
    cfg.gop = gop;
    if codec == VideoCodec::Av1 {
        cfg.preset = "12".into();
    }
    let mut w = VideoWriter::create(path, &cfg).unwrap();
    for i in 0..frames {
        w.push_rgb(&picture(64, 64, i)).unwrap();
    }
    w.finish().unwrap();
}

/// Every frame of the file, decoded from its start: (pts, pixels at `size`).
fn all_frames(path: &Path, size: (u32, u32)) -> Vec<(f64, Vec<u8>)> {
    let opts = DecodeOptions {
        size: Some(size),
        ..DecodeOptions::default()
    };
    let mut r = VideoReader::open(path, &opts).unwrap();
    let mut out = Vec::new();
    while let Some(f) = r.next_frame().unwrap() {
        out.push((f.pts_s, f.data));
    }
    out
}

/// The range `[start_s, end_s)` through the frame source: its frames and the frames decoded.
fn range(path: &Path, size: (u32, u32), start_s: f64, end_s: f64) -> (Vec<Vec<u8>>, u64) {
    range_with(path, size, start_s, end_s, true)
}

/// [`range`] with the decoder strict (curate) or concealing (the shard writer).
fn range_with(
    path: &Path,
    size: (u32, u32),
    start_s: f64,
    end_s: f64,
    strict: bool,
) -> (Vec<Vec<u8>>, u64) {
    let opts = FrameOptions {
        size: FrameSize::Exact(size.0, size.1),
        strict,
        ..FrameOptions::default()
    };
    let mut src = FrameSource::open(&StreamDesc::video(path, start_s, end_s), &opts).unwrap();
    let mut out = Vec::new();
    let mut buf = Vec::new();
    while let Some(m) = src.next_into(&mut buf).unwrap() {
        assert_eq!(m.index, out.len() as u64, "episode-local indices");
        assert_eq!((m.width, m.height), size);
        assert_eq!((m.source_width, m.source_height), (64, 64));
        out.push(buf.clone());
    }
    (out, src.frames_decoded())
}

/// Episodes of `len` frames one after another in one file (as LeRobot v3.0 stores them): every
/// episode's frames through the source equal the decode from the start, bit for bit, and a late
/// episode decodes at most its frames plus a GOP and a little, not the whole file before it.
/// Which encoder writes the file.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoder {
    /// `VideoWriter`.
    Ours,
    /// The ffmpeg CLI, as LeRobot's tools encode (`-c:v libsvtav1 -g 2 -crf 30`).
    FfmpegCli,
}

fn ffmpeg_cli(path: &Path, codec: VideoCodec, gop: u32, frames: u64) {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
        .arg(format!("testsrc2=size=64x64:rate={FPS}"))
        .args(["-frames:v", &frames.to_string(), "-pix_fmt", "yuv420p"])
        .args([
            "-c:v",
            codec.encoder_name(),
            "-g",
            &gop.to_string(),
            "-crf",
            "30",
        ])
        .args(["-preset", "12", "-svtav1-params", "lp=1"])
        .arg(path)
        .output()
        .expect("the ffmpeg CLI (scripts/setup.sh installs it) must run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn shared_file(how: Encoder, codec: VideoCodec, gop: u32, episodes: u64, len: u64) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("file-000.mp4");
    let total = episodes * len;
    match how {
        Encoder::Ours => encode(&path, codec, gop, total),
        Encoder::FfmpegCli => ffmpeg_cli(&path, codec, gop, total),
    }
    let size = (32, 32);
    let reference = all_frames(&path, size);
    assert_eq!(reference.len() as u64, total);
    let seekable = !(how == Encoder::Ours && codec == VideoCodec::Av1);
    for e in 0..episodes {
        let (start_s, end_s) = (
            (e * len) as f64 / f64::from(FPS),
            ((e + 1) * len) as f64 / f64::from(FPS),
        );
        let want: Vec<&Vec<u8>> = reference
            .iter()
            .filter(|(pts, _)| *pts >= start_s - 5e-7 && *pts < end_s - 5e-7)
            .map(|(_, d)| d)
            .collect();
        assert_eq!(want.len() as u64, len, "episode {e}");
        let mut decoded = 0;
        for strict in [true, false] {
            let (got, n) = range_with(&path, size, start_s, end_s, strict);
            assert_eq!(got.len(), want.len(), "{codec:?} episode {e}: frame count");
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    g == *w,
                    "{how:?} {codec:?} gop {gop} episode {e} frame {i} differs (strict {strict})"
                );
            }
            println!("{how:?} {codec:?} gop {gop} episode {e} strict {strict}: {n} frames decoded");
            decoded = decoded.max(n);
        }
        if !seekable {
            // no key frame but the first: every episode decodes from the start, as before
            assert_eq!(
                decoded,
                (e + 1) * len + u64::from(e + 1 < episodes),
                "episode {e}"
            );
            continue;
        }
        // its own frames, the GOP before its start (two for a strict decoder, which backs off
        // past a key frame whose picture references frames before it), and the decoder's
        // look-ahead
        let bound = len + 2 * u64::from(gop) + 8;
        assert!(
            decoded <= bound,
            "{codec:?} episode {e} decoded {decoded} frames (bound {bound}, file {total})"
        );
        if e == episodes - 1 {
            assert!(
                decoded * 4 < total,
                "the last episode decoded {decoded} of the file's {total} frames"
            );
        }
    }
}

#[test]
fn h264_episodes_late_in_a_shared_file_seek_and_match_a_decode_from_the_start() {
    // GOP 2 (the sample's LeRobot settings) and GOP 30 (x264 with B-frames: the key frame's
    // decode time lies before its presentation time)
    shared_file(Encoder::Ours, VideoCodec::H264, 2, 8, 23);
    shared_file(Encoder::Ours, VideoCodec::H264, 30, 12, 37);
}

/// LeRobot's AV1 (the ffmpeg CLI's libsvtav1 with `-g 2`: a key frame every 2 frames) seeks;
/// our own AV1 writer's files (SVT-AV1's forward key frames, which the container does not mark
/// as sync samples: only the first frame is a key frame to a demuxer) cannot, and decode from
/// the start, with the same frames.
#[test]
fn av1_episodes_late_in_a_shared_file_seek_and_match_a_decode_from_the_start() {
    shared_file(Encoder::FfmpegCli, VideoCodec::Av1, 2, 6, 17);
    shared_file(Encoder::Ours, VideoCodec::Av1, 2, 4, 17);
}

/// A range starting between key frames and one starting before the file's first frame.
#[test]
fn ranges_between_key_frames_and_before_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clip.mp4");
    encode(&path, VideoCodec::H264, 12, 60);
    let reference = all_frames(&path, (64, 64));
    for start in [1u64, 5, 11, 12, 13, 23, 24, 47, 59] {
        let s = start as f64 / f64::from(FPS);
        let (got, _) = range(&path, (64, 64), s, f64::INFINITY);
        assert_eq!(got.len() as u64, 60 - start, "start {start}");
        for (i, g) in got.iter().enumerate() {
            assert!(
                *g == reference[start as usize + i].1,
                "start {start}: frame {i} differs"
            );
        }
    }
    let (got, decoded) = range(&path, (64, 64), -3.0, 1.0);
    assert_eq!(got.len(), 10);
    assert!(got[0] == reference[0].1);
    assert!(decoded <= 12 + 8, "decoded {decoded}");
    // past the end: nothing, without an error
    let (got, _) = range(&path, (64, 64), 100.0, 200.0);
    assert!(got.is_empty());
}

/// `frame_into` skips forward without converting; asking backwards is an error.
#[test]
fn frame_into_moves_forward_only() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clip.mp4");
    encode(&path, VideoCodec::H264, 10, 30);
    let reference = all_frames(&path, (16, 16));
    let opts = FrameOptions {
        size: FrameSize::Fit(Arc::new(|w, h| (w / 4, h / 4))),
        ..FrameOptions::default()
    };
    let mut src = FrameSource::open(&StreamDesc::video(&path, 1.0, 2.5), &opts).unwrap();
    let mut buf = Vec::new();
    let m = src.frame_into(3, &mut buf).unwrap().unwrap();
    assert_eq!((m.index, m.width, m.height), (3, 16, 16));
    assert!(buf == reference[13].1);
    let m = src.frame_into(3 + 5, &mut buf).unwrap();
    assert!(m.is_some() && buf == reference[18].1);
    let e = src.frame_into(2, &mut buf).unwrap_err();
    assert!(matches!(e, FrameError::Frame { index: 2, .. }), "{e}");
    assert_eq!(
        src.frame_into(15, &mut buf).unwrap(),
        None,
        "the range has 15 frames"
    );
}

#[test]
fn jpeg_images_decode_forward_at_the_size_asked() {
    let images: Vec<Vec<u8>> = (0..5)
        .map(|i| wamdata_media::jpeg::encode_jpeg(&picture(40, 30, i), 40, 30, 90).unwrap())
        .collect();
    for filter in [StillFilter::Area, StillFilter::Triangle] {
        let opts = FrameOptions {
            size: FrameSize::Fit(Arc::new(|w, h| (w / 2, h / 2))),
            filter,
            ..FrameOptions::default()
        };
        let mut src = FrameSource::from_images(images.clone(), &opts);
        let mut buf = Vec::new();
        let m = src.next_into(&mut buf).unwrap().unwrap();
        assert_eq!((m.index, m.width, m.height, m.pts_s), (0, 20, 15, None));
        assert_eq!((m.source_width, m.source_height), (40, 30));
        assert_eq!(buf.len(), 20 * 15 * 3);
        let m = src.frame_into(4, &mut buf).unwrap().unwrap();
        assert_eq!(m.index, 4);
        assert_eq!(src.frames_decoded(), 2, "frames 1..4 are not decoded");
        assert_eq!(src.next_into(&mut buf).unwrap(), None);
    }
    // a broken image is a failure at its index
    let mut bad = images.clone();
    bad[2] = b"not a jpeg".to_vec();
    let mut src = FrameSource::from_images(bad, &FrameOptions::default());
    let mut buf = Vec::new();
    assert!(src.next_into(&mut buf).unwrap().is_some());
    assert!(src.next_into(&mut buf).unwrap().is_some());
    let e = src.next_into(&mut buf).unwrap_err();
    assert!(matches!(e, FrameError::Frame { index: 2, .. }), "{e}");
}

#[test]
fn image_sequence_references_become_stream_descriptions() {
    let d = StreamDesc::image_sequence("a.tfrecord", "tfrecord", 100, 50, "f", 0.0, 1.0).unwrap();
    let StreamDesc::TfRecordImages { record, .. } = &d else {
        panic!("{d:?}");
    };
    assert_eq!((record.offset, record.len), (112, 34));
    let e = StreamDesc::image_sequence("a.tfrecord", "tfrecord", 0, 15, "f", 0.0, 1.0).unwrap_err();
    assert_eq!(e, "record of 15 bytes is too short");
    let d = StreamDesc::image_sequence("b.bag", "rosbag1", 0, 0, "/cam", 1.25, 2.5).unwrap();
    assert_eq!(
        d,
        StreamDesc::BagTopic {
            path: "b.bag".into(),
            topic: "/cam".into(),
            start_ns: 1_250_000_000,
            end_ns: 2_500_000_000,
        }
    );
    assert!(d.is_image_sequence());
    let e = StreamDesc::image_sequence("c", "zip", 0, 0, "x", 0.0, 1.0).unwrap_err();
    assert!(e.contains("'zip'"), "{e}");
    // a missing file cannot be opened
    let e = FrameSource::open(
        &StreamDesc::video("/no/such/file.mp4", 0.0, 1.0),
        &FrameOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(e, FrameError::Open(_)) && e.to_string().contains("file.mp4"),
        "{e}"
    );
}
