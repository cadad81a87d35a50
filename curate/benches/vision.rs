//! Decode-only vs decode + all vision metrics, frames/s on one core, per video set; and our
//! decode-only against `ffmpeg -threads 1 -i FILE -f null -` on the same files.
//!
//! `cargo bench -p wamdata-curate --bench vision [-- SAMPLE_DIR]`: the sets are the head videos
//! under SAMPLE_DIR (default `$WAMDATA_BENCH_SAMPLE`, else /tmp/vis-sample; written by
//! `wamdata sample-data --scale medium`) and the real AV1 fixture
//! `tests/fixtures/third_party/lerobot_v21_g1/videos`. Goal: decode + metrics ≥ 0.90 × decode only.
//!
//! Then, side by side in one run, on long 640×480 files the bench writes itself (H.264 with
//! libx264 and AV1 with libsvtav1, our encoder's settings; `WAMDATA_BENCH_LONG_FRAMES`, default
//! 900 = 30 s at 30 fps): FFmpeg decode only (the decoder's frames, no pixel conversion), the
//! vision pass (what curate runs: decode, the metric plane, every metric), their frames/s and
//! the ratio vision / decode (goal ≤ 1.11). `WAMDATA_BENCH_ONLY=long` runs this part alone.

use std::path::{Path, PathBuf};
use std::time::Instant;

use wamdata_curate::vision::decode::{DecodeConfig, decode_metrics};
use wamdata_curate::vision::metrics::{MetricsComputer, metric_size};
use wamdata_media::video::{
    DecodeOptions, EncodeConfig, PixelFormat, VideoCodec, VideoReader, VideoWriter,
};

fn mp4s(dir: &Path, out: &mut Vec<PathBuf>, keep: &dyn Fn(&Path) -> bool) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            mp4s(&p, out, keep);
        } else if p.extension().is_some_and(|e| e == "mp4") && keep(&p) {
            out.push(p);
        }
    }
}

/// The stream's size (both passes are given it, as the episode manifest gives it to curate).
fn stream_size(path: &Path) -> Option<(u32, u32)> {
    VideoReader::open(path, &DecodeOptions::default())
        .ok()
        .map(|r| (r.info().width, r.info().height))
}

/// Frames decoded with the metric settings (RGB24 at the metric plane, strict), no metrics.
fn decode_only(path: &Path, size: (u32, u32)) -> u64 {
    let opts = DecodeOptions {
        threads: 1,
        format: PixelFormat::Rgb24,
        size: Some(metric_size(size.0, size.1)),
        strict: true,
    };
    let Ok(mut r) = VideoReader::open(path, &opts) else {
        return 0;
    };
    let mut buf = Vec::new();
    let mut n = 0;
    while let Ok(Some(_)) = r.read_into(&mut buf) {
        n += 1;
    }
    n
}

/// The metrics alone: the first video's metric planes are decoded once into memory, then
/// measured again and again (µs per frame on one core, best of the passes).
fn metrics_only(name: &str, path: &Path, size: (u32, u32)) {
    let plane = metric_size(size.0, size.1);
    let opts = DecodeOptions {
        threads: 1,
        format: PixelFormat::Rgb24,
        size: Some(plane),
        strict: true,
    };
    let Ok(mut r) = VideoReader::open(path, &opts) else {
        return;
    };
    let mut frames = Vec::new();
    let mut buf = Vec::new();
    while let Ok(Some(_)) = r.read_into(&mut buf) {
        frames.push(buf.clone());
        if frames.len() == 1000 {
            break;
        }
    }
    if frames.is_empty() {
        return;
    }
    let mut best = f64::MAX;
    let mut check = 0.0f64;
    for _ in 0..20 {
        let mut m = MetricsComputer::new(plane.0, plane.1);
        let t = Instant::now();
        for (i, f) in frames.iter().enumerate() {
            check += m.push_rgb(i as u64, 0.0, f).sharpness as f64;
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "{name}: metrics only on {}x{} planes: {:.1} µs/frame ({} frames of {}; checksum {check:.0})",
        plane.0,
        plane.1,
        best * 1e6 / frames.len() as f64,
        frames.len(),
        path.display()
    );
}

fn ffmpeg_null(path: &Path) -> Option<f64> {
    let t = Instant::now();
    let ok = std::process::Command::new("ffmpeg")
        // quiet: the sample's corrupt video would print one error per damaged packet
        .args(["-v", "quiet", "-threads", "1", "-i"])
        .arg(path)
        .args(["-f", "null", "-"])
        .status()
        .ok()?
        .success();
    ok.then(|| t.elapsed().as_secs_f64())
}

fn bench(name: &str, files: &[PathBuf]) {
    let files: Vec<(PathBuf, (u32, u32))> = files
        .iter()
        .filter_map(|f| stream_size(f).map(|s| (f.clone(), s)))
        .collect();
    if files.is_empty() {
        println!("{name}: no videos found, skipped");
        return;
    }
    metrics_only(name, &files[0].0, files[0].1);
    // Warm the page cache and the decoders once.
    for (f, s) in &files {
        decode_only(f, *s);
    }
    // best of `WAMDATA_BENCH_REPS` (default 5) alternating passes: a shared machine's load
    // hits both passes alike
    let reps: usize = std::env::var("WAMDATA_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let (mut best_dec, mut best_met, mut frames) = (f64::MAX, f64::MAX, 0u64);
    for _ in 0..reps {
        let t = Instant::now();
        frames = files.iter().map(|(f, s)| decode_only(f, *s)).sum();
        best_dec = best_dec.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let m: u64 = files
            .iter()
            .map(|(f, s)| {
                let cfg = DecodeConfig {
                    stream_size: Some(*s),
                    ..DecodeConfig::default()
                };
                decode_metrics(f, &cfg).map_or(0, |m| m.frames.len() as u64)
            })
            .sum();
        best_met = best_met.min(t.elapsed().as_secs_f64());
        assert_eq!(m, frames, "both passes decode the same frames");
    }
    let ff: Option<f64> = files.iter().map(|(f, _)| ffmpeg_null(f)).sum();
    let fps = |s: f64| frames as f64 / s;
    println!(
        "{name}: {} videos, {frames} frames; decode only {:.0} frames/s, decode + metrics {:.0} frames/s, ratio {:.3}",
        files.len(),
        fps(best_dec),
        fps(best_met),
        best_dec / best_met
    );
    if let Some(ff) = ff {
        println!(
            "{name}: ffmpeg -threads 1 -f null {:.0} frames/s (process start included); our decode-only / ffmpeg {:.3}",
            fps(ff),
            fps(best_dec) / fps(ff)
        );
    }
}

/// A 640×480 picture that moves: a drifting texture, a moving bright block and per-frame
/// noise (so every frame codes and decodes like camera footage, not a still).
fn long_picture(w: usize, h: usize, i: usize, seed: &mut u64) -> Vec<u8> {
    let mut v = vec![0u8; w * h * 3];
    let (bx, by) = ((i * 5) % w, (i * 3) % h);
    for y in 0..h {
        for x in 0..w {
            *seed ^= *seed << 13;
            *seed ^= *seed >> 7;
            *seed ^= *seed << 17;
            let n = (*seed & 15) as i32 - 8;
            let t = ((x + 2 * i) / 16 + (y + i) / 16) % 2 * 90 + 60;
            let inside = x.abs_diff(bx) < 60 && y.abs_diff(by) < 40;
            let base = if inside { 220 } else { t as i32 };
            let o = (y * w + x) * 3;
            v[o] = (base + n).clamp(0, 255) as u8;
            v[o + 1] = (base * 3 / 4 + (x * 64 / w) as i32 + n).clamp(0, 255) as u8;
            v[o + 2] = (base / 2 + (y * 64 / h) as i32 + n).clamp(0, 255) as u8;
        }
    }
    v
}

fn write_long(path: &Path, codec: VideoCodec, frames: usize) {
    assert!(
        codec.available(),
        "the system FFmpeg has no {} encoder",
        codec.encoder_name()
    );
    let mut cfg = EncodeConfig::new(codec, 640, 480, 30);
    if codec == VideoCodec::Av1 {
        cfg.preset = "12".into();
    }
    let mut w = VideoWriter::create(path, &cfg).expect("encoder");
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    for i in 0..frames {
        w.push_rgb(&long_picture(640, 480, i, &mut seed))
            .expect("frame");
    }
    w.finish().expect("finish");
}

/// Frames/s of FFmpeg's decoder alone: every frame decoded, none converted.
fn ffmpeg_decode_only(path: &Path) -> u64 {
    let opts = DecodeOptions {
        threads: 1,
        strict: true,
        ..DecodeOptions::default()
    };
    let mut r = VideoReader::open(path, &opts).expect("open");
    let mut n = 0;
    while let Ok(Some(_)) = r.next_meta() {
        n += 1;
    }
    n
}

/// Long 640×480 files: FFmpeg decode only against the vision pass, side by side.
fn long_files() {
    let frames: usize = std::env::var("WAMDATA_BENCH_LONG_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(900);
    let reps: usize = std::env::var("WAMDATA_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let dir = tempfile::tempdir().expect("temp dir");
    for codec in [VideoCodec::H264, VideoCodec::Av1] {
        let path = dir.path().join(format!("long-{}.mp4", codec.codec_name()));
        let t = Instant::now();
        write_long(&path, codec, frames);
        let enc_s = t.elapsed().as_secs_f64();
        let cfg = DecodeConfig {
            stream_size: Some((640, 480)),
            ..DecodeConfig::default()
        };
        ffmpeg_decode_only(&path);
        let (mut best_dec, mut best_vis) = (f64::MAX, f64::MAX);
        for _ in 0..reps {
            let t = Instant::now();
            let n = ffmpeg_decode_only(&path);
            best_dec = best_dec.min(t.elapsed().as_secs_f64());
            assert_eq!(n as usize, frames, "decode only");
            let t = Instant::now();
            let m = decode_metrics(&path, &cfg).expect("vision pass");
            best_vis = best_vis.min(t.elapsed().as_secs_f64());
            assert_eq!(m.frames.len(), frames, "vision pass");
        }
        let fps = |s: f64| frames as f64 / s;
        println!(
            "long {} 640x480, {frames} frames (encoded in {enc_s:.1} s): ffmpeg decode only {:.0} frames/s, vision pass {:.0} frames/s, ratio vision/decode {:.3} (goal <= 1.11)",
            codec.codec_name(),
            fps(best_dec),
            fps(best_vis),
            best_vis / best_dec
        );
    }
}

fn main() {
    if std::env::var("WAMDATA_BENCH_ONLY").is_ok_and(|v| v == "long") {
        long_files();
        return;
    }
    let sample = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("WAMDATA_BENCH_SAMPLE").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("/tmp/vis-sample"));
    let head = |p: &Path| {
        let s = p.to_string_lossy();
        s.contains("/egocentric/")
            || s.contains("head_color")
            || s.contains("cam_high")
            || s.contains("ego_view")
            || s.contains("images.rgb.head")
    };
    let mut files = Vec::new();
    mp4s(&sample, &mut files, &head);
    bench(&format!("sample {}", sample.display()), &files);
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party/lerobot_v21_g1/videos");
    let mut av1 = Vec::new();
    mp4s(&fixture, &mut av1, &|_| true);
    bench("lerobot_v21_g1 (AV1 640x480)", &av1);
    long_files();
}
