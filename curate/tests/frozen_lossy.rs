//! `FrozenFrames` on freezes encoded the way real datasets are: x264 at preset medium, CRF 23
//! with its default long GOP and B-frames, and SVT-AV1 at GOP 2 / CRF 30 (LeRobot's setting),
//! written by the ffmpeg CLI (scripts/setup.sh installs it). A moving textured scene with the
//! source frame held over frames 100..200: the rule must find the freeze and nothing else. Under
//! these codecs the held picture almost never repeats the frame just before it bit for bit
//! (docs/research/frozen-under-lossy-codecs.md), so the rule as it was (repeats of the previous
//! frame only, `max_repeat_lag = 1`) is measured beside it.
//!
//! `DuplicateFrames` likewise, on the same scene with sensor noise and every 3rd frame of
//! 100..199 repeating its predecessor (a rate conversion): through x264's long GOP the repeats
//! are dips of the frame difference, not bit-exact repeats.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use wamdata_curate::vision::decode::decode_metrics;
use wamdata_curate::vision::rules::{
    DuplicateFrames, FrozenFrames, VisionRule, still_contrast, still_rule,
};
use wamdata_manifests::curated::FrameRange;

const W: usize = 256;
const H: usize = 192;
const FRAMES: usize = 300;
const FROZEN: std::ops::Range<usize> = 100..200;

/// A textured scene panning and a patch moving, as RGB24; frame `t` of the source clock.
fn scene(t: usize) -> Vec<u8> {
    let mut v = Vec::with_capacity(W * H * 3);
    let t = t as f64;
    for y in 0..H {
        for x in 0..W {
            let (fx, fy) = (x as f64 + 1.7 * t, y as f64 + 0.6 * t);
            let mut r = 128.0 + 60.0 * (fx / 9.0).sin() * (fy / 13.0).cos();
            let mut g = 128.0 + 50.0 * ((fx + fy) / 17.0).sin();
            let mut b = 110.0 + 40.0 * (fy / 7.0).cos();
            let (px, py) = (
                128.0 + 80.0 * (t / 23.0).sin(),
                96.0 + 50.0 * (t / 31.0).cos(),
            );
            if (x as f64 - px).abs() < 20.0 && (y as f64 - py).abs() < 16.0 {
                r = 230.0 - r / 4.0;
                g = 40.0 + g / 5.0;
                b = 30.0;
            }
            v.extend([r as u8, g as u8, b as u8]);
        }
    }
    v
}

/// `scene(t)` with ±4 grey levels of per-pixel sensor noise, a pure function of `t`.
fn noisy_scene(t: usize) -> Vec<u8> {
    with_noise(
        scene(t),
        4,
        0x9E37_79B9_7F4A_7C15 ^ (t as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9),
    )
}

/// `v` with uniform per-pixel noise of ±`amp` grey levels from an xorshift stream seeded `x`.
fn with_noise(mut v: Vec<u8>, amp: u64, mut x: u64) -> Vec<u8> {
    for p in &mut v {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *p = (*p as i32 + (x % (2 * amp + 1)) as i32 - amp as i32).clamp(0, 255) as u8;
    }
    v
}

/// Encodes the clip (frames in `FROZEN` show the picture of `FROZEN.start`) with `codec_args`.
fn encode(path: &Path, codec_args: &[&str]) {
    let held = scene(FROZEN.start);
    encode_frames(path, codec_args, |t| {
        if FROZEN.contains(&t) {
            held.clone()
        } else {
            scene(t)
        }
    });
}

/// Encodes `FRAMES` frames from `frame(t)` with `codec_args`.
fn encode_frames(path: &Path, codec_args: &[&str], frame: impl Fn(usize) -> Vec<u8>) {
    let mut child = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .args(["-s", &format!("{W}x{H}"), "-r", "30", "-i", "-"])
        .args(codec_args)
        .args(["-pix_fmt", "yuv420p", "-threads", "1"])
        .arg(path)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the ffmpeg CLI (scripts/setup.sh installs it) must run");
    {
        let stdin = child.stdin.as_mut().unwrap();
        for t in 0..FRAMES {
            stdin.write_all(&frame(t)).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "ffmpeg {codec_args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn frames_in(runs: &[FrameRange], within: std::ops::Range<u64>) -> u64 {
    runs.iter()
        .map(|r| {
            r.end
                .min(within.end)
                .saturating_sub(r.start.max(within.start))
        })
        .sum()
}

#[test]
fn lossy_freezes_are_found_and_moving_frames_are_not() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str]); 2] = [
        (
            "x264 medium CRF 23",
            &["-c:v", "libx264", "-preset", "medium", "-crf", "23"],
        ),
        (
            "SVT-AV1 GOP 2 CRF 30",
            &["-c:v", "libsvtav1", "-g", "2", "-crf", "30"],
        ),
    ];
    let frozen = FROZEN.start as u64..FROZEN.end as u64;
    for (name, args) in cases {
        let path = dir.path().join("clip.mp4");
        encode(&path, args);
        let m = decode_metrics(&path, &Default::default()).unwrap();
        assert_eq!(m.frames.len(), FRAMES, "{name}");
        let lag1 = m.frames[FROZEN]
            .iter()
            .filter(|f| f.repeat_lag == 1)
            .count();
        let lag4 = m.frames[FROZEN]
            .iter()
            .filter(|f| f.repeat_lag >= 1)
            .count();
        let moving_repeats = m
            .frames
            .iter()
            .enumerate()
            .filter(|(i, f)| !(FROZEN.start..FROZEN.end + 1).contains(i) && f.repeat_lag > 0)
            .count();
        let rule = FrozenFrames::default();
        let runs = rule.detect(&m.frames);
        let old = FrozenFrames {
            max_repeat_lag: 1,
            ..FrozenFrames::default()
        }
        .detect(&m.frames);
        let found = frames_in(&runs, frozen.clone());
        let outside = frames_in(&runs, 0..FRAMES as u64) - found;
        eprintln!(
            "{name}: repeats of the previous frame {lag1}/100, within 4 frames {lag4}/100, in \
             moving frames {moving_repeats}; found {found}/100 frozen frames (the rule with \
             lag 1: {}), {outside} outside",
            frames_in(&old, frozen.clone())
        );
        assert_eq!(moving_repeats, 0, "{name}: moving content repeats a frame");
        assert!(
            found >= 95,
            "{name}: only {found} of 100 frozen frames found: {runs:?}"
        );
        // the run may take the held picture's first frame and a refresh or two around it
        assert!(
            outside <= 3,
            "{name}: {outside} frames outside the freeze: {runs:?}"
        );
    }
}

/// Frames 100..199: every 3rd repeats its predecessor (source frame `t − 1`).
const DUPLICATED: std::ops::Range<usize> = 100..199;

fn source_of(t: usize) -> usize {
    if DUPLICATED.contains(&t) && (t - DUPLICATED.start) % 3 == 2 {
        t - 1
    } else {
        t
    }
}

#[test]
fn lossy_duplicates_are_found_through_a_long_gop() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str]); 3] = [
        (
            "x264 medium CRF 23",
            &["-c:v", "libx264", "-preset", "medium", "-crf", "23"],
        ),
        (
            "x264 veryfast CRF 23",
            &["-c:v", "libx264", "-preset", "veryfast", "-crf", "23"],
        ),
        // Every other frame a key frame: no repeat decodes bit-exact, but on this panning
        // scene the motion dwarfs the re-quantised noise and the repeats still dip (on the
        // sample's RoboCOIN head camera, where the noise dwarfs a small arm's motion, they do
        // not: docs/sample-data.md).
        (
            "SVT-AV1 GOP 2 CRF 30",
            &["-c:v", "libsvtav1", "-g", "2", "-crf", "30"],
        ),
    ];
    let dup = DUPLICATED.start as u64..DUPLICATED.end as u64;
    for (name, args) in cases {
        let path = dir.path().join("clip.mp4");
        encode_frames(&path, args, |t| noisy_scene(source_of(t)));
        let m = decode_metrics(&path, &Default::default()).unwrap();
        assert_eq!(m.frames.len(), FRAMES, "{name}");
        let exact = (DUPLICATED)
            .filter(|&t| source_of(t) != t && m.frames[t].repeat_lag == 1)
            .count();
        let runs = DuplicateFrames::default().detect(&m.frames);
        let found = frames_in(&runs, dup.clone());
        let outside = frames_in(&runs, 0..FRAMES as u64) - found;
        eprintln!(
            "{name}: {exact} of 33 duplicates bit-exact; found {found}/99 frames of the \
             duplicated span, {outside} outside: {runs:?}"
        );
        assert!(
            outside <= 3,
            "{name}: {outside} frames outside the duplicated span: {runs:?}"
        );
        assert!(
            found >= 95,
            "{name}: only {found} of 99 duplicated frames found: {runs:?}"
        );
    }
}

/// Frames 100..200 hold the scene still; the sensor noise (±8 grey levels) stays fresh on
/// every frame.
fn still_then_moving(t: usize) -> Vec<u8> {
    let picture = scene(if FROZEN.contains(&t) { FROZEN.start } else { t });
    with_noise(
        picture,
        8,
        0x2545_F491_4F6C_DD1D ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    )
}

#[test]
fn a_still_camera_that_keeps_its_noise_is_static() {
    let dir = tempfile::tempdir().unwrap();
    let still = FROZEN.start as u64..FROZEN.end as u64;
    let cases: [(&str, &[&str]); 2] = [
        (
            "x264 medium CRF 18",
            &["-c:v", "libx264", "-preset", "medium", "-crf", "18"],
        ),
        (
            "x264 veryfast CRF 23",
            &["-c:v", "libx264", "-preset", "veryfast", "-crf", "23"],
        ),
    ];
    for (name, args) in cases {
        let path = dir.path().join("clip.mp4");
        encode_frames(&path, args, still_then_moving);
        let m = decode_metrics(&path, &Default::default()).unwrap();
        let fixed = FrozenFrames {
            min_exact_fraction: 0.0,
            ..FrozenFrames::default()
        };
        let rule = still_rule(&FrozenFrames::default(), &m.frames);
        let runs = rule.detect(&m.frames);
        let found = frames_in(&runs, still.clone());
        let outside = frames_in(&runs, 0..FRAMES as u64) - found;
        let with_fixed = frames_in(&fixed.detect(&m.frames), still.clone());
        let contrast = still_contrast(&m.frames).unwrap();
        let median = |r: std::ops::Range<usize>| {
            let mut d: Vec<f32> = m.frames[r].iter().map(|f| f.diff_mad).collect();
            d.sort_by(f32::total_cmp);
            d[d.len() / 2]
        };
        eprintln!(
            "{name}: still frames differ by {:.3} (median), moving ones by {:.3}; floor {:.3}; \
             static {found}/100 (the fixed floor {}: {with_fixed}), {outside} outside; still \
             contrast {contrast:.2}",
            median(FROZEN.start + 1..FROZEN.end),
            median(200..FRAMES),
            rule.core_max_mad,
            FrozenFrames::default().core_max_mad,
        );
        assert!(
            found >= 90,
            "{name}: {found} of 100 still frames static: {runs:?}"
        );
        assert!(
            outside <= 3,
            "{name}: {outside} moving frames static: {runs:?}"
        );
    }
}
