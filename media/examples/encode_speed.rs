//! Encodes a moving synthetic pattern and decodes it back, printing frames per second.
//!
//! `cargo run -p wamdata-media --example encode_speed -- h264|av1 WIDTH HEIGHT FRAMES OUT.mp4 [NOISE [PRESET]]`
//!
//! NOISE (default 8) is the amplitude of per-pixel temporal noise added to the moving pattern
//! (0 gives a smooth, highly compressible picture); PRESET overrides the codec's default.

use std::path::Path;
use std::time::Instant;

use wamdata_media::video::{DecodeOptions, EncodeConfig, VideoCodec, VideoReader, VideoWriter};

fn pattern(w: u32, h: u32, i: u64, noise: &mut u64, amp: f64) -> Vec<u8> {
    let mut v = Vec::with_capacity((w * h * 3) as usize);
    let t = i as f64;
    for y in 0..h {
        for x in 0..w {
            *noise = noise
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let n = (((*noise >> 56) as f64) / 128.0 - 1.0) * amp;
            let (fx, fy) = (f64::from(x) - 2.0 * t, f64::from(y) - t);
            v.push((128.0 + 90.0 * (fx / 17.0).sin() + n) as u8);
            v.push((128.0 + 90.0 * (fy / 13.0).cos() + n) as u8);
            v.push((128.0 + 60.0 * ((fx + fy) / 23.0).sin() + n) as u8);
        }
    }
    v
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let codec = match args.get(1).map(String::as_str) {
        Some("av1") => VideoCodec::Av1,
        _ => VideoCodec::H264,
    };
    let w: u32 = args.get(2).map_or(Ok(384), |s| s.parse())?;
    let h: u32 = args.get(3).map_or(Ok(320), |s| s.parse())?;
    let n: u64 = args.get(4).map_or(Ok(300), |s| s.parse())?;
    let out = args.get(5).map_or("/tmp/encode_speed.mp4", String::as_str);
    let amp: f64 = args.get(6).map_or(Ok(8.0), |s| s.parse())?;
    let mut noise = 1u64;
    let frames: Vec<Vec<u8>> = (0..n).map(|i| pattern(w, h, i, &mut noise, amp)).collect();
    let mut cfg = EncodeConfig::new(codec, w, h, 30);
    if let Some(p) = args.get(7) {
        cfg.preset = p.clone();
    }
    let t = Instant::now();
    let mut writer = VideoWriter::create(Path::new(out), &cfg)?;
    for f in &frames {
        writer.push_rgb(f)?;
    }
    let summary = writer.finish()?;
    let enc = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut reader = VideoReader::open(Path::new(out), &DecodeOptions::default())?;
    let mut buf = Vec::new();
    let mut count = 0;
    while reader.read_into(&mut buf)?.is_some() {
        count += 1;
    }
    let dec = t.elapsed().as_secs_f64();
    println!(
        "{codec:?} preset {} {w}x{h} noise {amp}: {n} frames, {} bytes ({:.0} kb/s at 30 fps); encode {:.0} fps, decode+rgb {:.0} fps ({count} frames)",
        cfg.preset,
        summary.bytes,
        summary.bytes as f64 * 8.0 / (n as f64 / 30.0) / 1000.0,
        n as f64 / enc,
        count as f64 / dec
    );
    Ok(())
}
