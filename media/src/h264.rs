//! Raw H.264 streams without a container: an encoder of RGB frames into one packet per frame
//! with key frames at a fixed interval ([`PhaseEncoder`]), and a decoder of packet runs that
//! start at a key frame ([`decode_run`]). The shard writer stores each *phase* of a segment as
//! such a stream and the shard reader decodes a window's run (wamdata-shards, `h264`).
//!
//! x264 through ffmpeg-next: keyframes exactly every `gop` frames, no B-frames (one packet per
//! frame, decode order = presentation order), SPS/PPS repeated before every keyframe so that
//! any keyframe starts a decodable run. Determinism follows [`crate::video`]'s encoder: one x264
//! thread, bitexact flags, and x264's CPU features without AVX-512
//! ([`crate::video::x264_cpu_flags`]). The decoder converts to RGB24 with the same swscale path
//! as [`crate::video::VideoReader`]. Encoders are opened in the thread that uses them
//! (ffmpeg-next's contexts are not `Send`).

use ff::format::Pixel;
use ff::software::scaling;
use ff::{Dictionary, Packet, Rational, codec, frame};
use ffmpeg_next as ff;

use crate::video::{Converter, init, is_eagain, x264_cpu_flags, zeroed_frame};

/// Encodes one phase stream of RGB canvases into H.264 packets, one per frame.
pub struct PhaseEncoder {
    enc: ff::encoder::Video,
    scaler: scaling::Context,
    rgb: frame::Video,
    width: u32,
    height: u32,
    gop: u32,
    frames: u64,
    packets: Vec<(Vec<u8>, bool)>,
}

impl std::fmt::Debug for PhaseEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhaseEncoder")
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl PhaseEncoder {
    /// Opens an encoder for `width × height` (even) canvases.
    pub fn new(width: u32, height: u32, crf: u8, preset: &str, gop: u32) -> Result<Self, String> {
        init();
        let codec = ff::encoder::find_by_name("libx264")
            .ok_or("the system FFmpeg has no libx264 encoder")?;
        let mut enc = codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| format!("allocating libx264: {e}"))?;
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(Pixel::YUV420P);
        enc.set_time_base(Rational::new(1, 30));
        enc.set_frame_rate(Some(Rational::new(30, 1)));
        enc.set_gop(gop);
        enc.set_threading(codec::threading::Config {
            kind: codec::threading::Type::Frame,
            count: 1,
            ..Default::default()
        });
        enc.set_flags(codec::Flags::BITEXACT);
        let mut opts = Dictionary::new();
        opts.set("preset", preset);
        opts.set("crf", &crf.to_string());
        opts.set("threads", "1");
        let mut params = format!(
            "keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0:repeat-headers=1:open-gop=0"
        );
        if let Some(asm) = x264_cpu_flags() {
            params.push_str(&format!(":asm={asm}"));
        }
        opts.set("x264-params", &params);
        let enc = enc
            .open_with(opts)
            .map_err(|e| format!("opening libx264 (preset {preset:?}, crf {crf}): {e}"))?;
        let flags =
            scaling::Flags::BILINEAR | scaling::Flags::ACCURATE_RND | scaling::Flags::BITEXACT;
        let scaler = scaling::Context::get(
            Pixel::RGB24,
            width,
            height,
            Pixel::YUV420P,
            width,
            height,
            flags,
        )
        .map_err(|e| format!("rgb24 to yuv420p: {e}"))?;
        Ok(PhaseEncoder {
            enc,
            scaler,
            rgb: zeroed_frame(Pixel::RGB24, width, height),
            width,
            height,
            gop,
            frames: 0,
            packets: Vec::new(),
        })
    }

    /// Encodes one packed RGB24 canvas.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), String> {
        let row = self.width as usize * 3;
        if rgb.len() != row * self.height as usize {
            return Err(format!(
                "canvas of {} bytes, expected {}",
                rgb.len(),
                row * self.height as usize
            ));
        }
        let stride = self.rgb.stride(0);
        {
            let dst = self.rgb.data_mut(0);
            for (y, src) in rgb.chunks_exact(row).enumerate() {
                dst[y * stride..y * stride + row].copy_from_slice(src);
            }
        }
        let mut yuv = zeroed_frame(Pixel::YUV420P, self.width, self.height);
        self.scaler
            .run(&self.rgb, &mut yuv)
            .map_err(|e| format!("rgb24 to yuv420p: {e}"))?;
        yuv.set_pts(Some(i64::try_from(self.frames).unwrap_or(i64::MAX)));
        self.enc
            .send_frame(&yuv)
            .map_err(|e| format!("encoding frame {}: {e}", self.frames))?;
        self.frames += 1;
        self.drain()
    }

    fn drain(&mut self) -> Result<(), String> {
        let mut p = Packet::empty();
        loop {
            match self.enc.receive_packet(&mut p) {
                Ok(()) => self
                    .packets
                    .push((p.data().unwrap_or_default().to_vec(), p.is_key())),
                Err(ff::Error::Eof) => return Ok(()),
                Err(e) if is_eagain(&e) => return Ok(()),
                Err(e) => return Err(format!("receiving a packet: {e}")),
            }
        }
    }

    /// Flushes the encoder; the packets in frame order. Checks one packet per frame and a
    /// keyframe exactly at every multiple of `gop`.
    pub fn finish(mut self) -> Result<Vec<Vec<u8>>, String> {
        self.enc
            .send_eof()
            .map_err(|e| format!("flushing the encoder: {e}"))?;
        self.drain()?;
        if self.packets.len() as u64 != self.frames {
            return Err(format!(
                "{} packets for {} frames (the stream must have one packet per frame)",
                self.packets.len(),
                self.frames
            ));
        }
        for (i, (_, key)) in self.packets.iter().enumerate() {
            if *key != (i as u64).is_multiple_of(u64::from(self.gop)) {
                return Err(format!(
                    "frame {i}: keyframe flag {key}, expected keyframes every {} frames",
                    self.gop
                ));
            }
        }
        Ok(self.packets.into_iter().map(|(d, _)| d).collect())
    }
}

struct Decoder {
    dec: ff::decoder::Video,
    converter: Converter,
    decoded: frame::Video,
}

thread_local! {
    // One H.264 decoder per reading thread, flushed between runs (opening one per window
    // costs more than decoding a short run).
    static DECODER: std::cell::RefCell<Option<Decoder>> = const { std::cell::RefCell::new(None) };
}

fn open_decoder() -> Result<Decoder, String> {
    init();
    let codec =
        ff::decoder::find(codec::Id::H264).ok_or("the system FFmpeg has no H.264 decoder")?;
    let mut ctx = codec::context::Context::new_with_codec(codec);
    ctx.set_threading(codec::threading::Config {
        kind: codec::threading::Type::Frame,
        count: 1,
        ..Default::default()
    });
    let dec = ctx
        .decoder()
        .video()
        .map_err(|e| format!("opening the H.264 decoder: {e}"))?;
    Ok(Decoder {
        dec,
        // swscale's default (SIMD) path, like VideoReader: the bitexact C path costs about
        // 1 ms per canvas.
        converter: Converter::new(Pixel::RGB24, 3),
        decoded: frame::Video::empty(),
    })
}

impl Decoder {
    fn take(
        &mut self,
        skip: usize,
        width: u32,
        height: u32,
        n: &mut usize,
        out: &mut Vec<u8>,
    ) -> Result<(), String> {
        loop {
            match self.dec.receive_frame(&mut self.decoded) {
                Ok(()) => {
                    if *n >= skip {
                        let (w, h) = (self.decoded.width(), self.decoded.height());
                        if w != width || h != height {
                            return Err(format!("decoded {w}x{h}, expected {width}x{height}"));
                        }
                        self.converter
                            .append(&self.decoded, (w, h), out)
                            .map_err(|e| format!("yuv to rgb24: {e}"))?;
                    }
                    *n += 1;
                }
                Err(ff::Error::Eof) => return Ok(()),
                Err(e) if is_eagain(&e) => return Ok(()),
                Err(e) => return Err(format!("decoding frame {n}: {e}")),
            }
        }
    }

    fn run(
        &mut self,
        packets: &[&[u8]],
        skip: usize,
        width: u32,
        height: u32,
        out: &mut Vec<u8>,
    ) -> Result<usize, String> {
        let mut n = 0usize;
        for (i, p) in packets.iter().enumerate() {
            self.dec
                .send_packet(&Packet::copy(p))
                .map_err(|e| format!("sending packet {i}: {e}"))?;
            self.take(skip, width, height, &mut n, out)?;
        }
        self.dec
            .send_eof()
            .map_err(|e| format!("flushing the decoder: {e}"))?;
        self.take(skip, width, height, &mut n, out)?;
        if n != packets.len() {
            return Err(format!("{n} frames decoded from {} packets", packets.len()));
        }
        Ok(n)
    }
}

/// Decodes a run of packets that starts at a keyframe and appends the RGB24 canvases of the
/// frames from `skip` on to `out`. Returns the number of frames decoded. Each thread keeps one
/// decoder, reset between runs; after an error it is dropped and the next run opens a new one.
pub fn decode_run(
    packets: &[&[u8]],
    skip: usize,
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
) -> Result<usize, String> {
    DECODER.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            *slot = Some(open_decoder()?);
        }
        let Some(d) = slot.as_mut() else {
            return Err("no decoder".to_string());
        };
        let r = d.run(packets, skip, width, height, out);
        match &r {
            Ok(_) => d.dec.flush(),
            Err(_) => *slot = None,
        }
        r
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canvas(i: u32, w: u32, h: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|y| {
                (0..w).flat_map(move |x| {
                    let v = ((x + 3 * i) % 64 * 4) as u8;
                    [v, (y * 255 / h) as u8, 128]
                })
            })
            .collect()
    }

    #[test]
    fn phase_stream_round_trips_from_every_keyframe() {
        let (w, h, gop) = (96, 64, 4);
        let mut e = PhaseEncoder::new(w, h, 18, "veryfast", gop).unwrap();
        for i in 0..10 {
            e.push(&canvas(i, w, h)).unwrap();
        }
        let packets = e.finish().unwrap();
        assert_eq!(packets.len(), 10);
        // Decode frames 5..9 starting at keyframe 4.
        let refs: Vec<&[u8]> = packets[4..10].iter().map(Vec::as_slice).collect();
        let mut out = Vec::new();
        assert_eq!(decode_run(&refs, 1, w, h, &mut out).unwrap(), 6);
        assert_eq!(out.len(), 5 * (w * h * 3) as usize);
        let want = canvas(5, w, h);
        let got = &out[..want.len()];
        let err: f64 = want
            .iter()
            .zip(got)
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
            .sum::<f64>()
            / want.len() as f64;
        assert!(err < 4.0, "mean abs error {err}");
        // Deterministic: the same frames give the same packets.
        let mut e2 = PhaseEncoder::new(w, h, 18, "veryfast", gop).unwrap();
        for i in 0..10 {
            e2.push(&canvas(i, w, h)).unwrap();
        }
        assert_eq!(e2.finish().unwrap(), packets);
    }
}
