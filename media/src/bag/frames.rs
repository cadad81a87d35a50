//! Image topics as RGB8 frames: what curate and shards call for a camera whose stream is
//! `StreamRef::ImageSequence { container: "rosbag1" | "mcap" | "sqlite3", feature: <topic>, .. }`.
//!
//! - `sensor_msgs/CompressedImage`: JPEG or PNG, told by the data's magic bytes (the `format`
//!   text varies between drivers); decoded with the `image` crate, sides bounded by
//!   [`MAX_IMAGE_DIMENSION`] before the pixels are allocated. `compressedDepth` images are
//!   refused.
//! - `sensor_msgs/Image`: `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8` (also `8UC1`), `mono16`
//!   (also `16UC1`; scaled linearly 0..65535 → 0..255, `is_bigendian` honoured), and `8UC3`
//!   read as `bgr8` (the OpenCV order); rows are `step` bytes apart.
//!
//! Codec strings ([`ImageFrame::codec`], [`ImageProbe::codec`]): `jpeg`, `png`, or `raw_` and the
//! canonical encoding (`raw_rgb8`, `raw_bgr8`, `raw_rgba8`, `raw_bgra8`, `raw_mono8`,
//! `raw_mono16`).

use std::io::Cursor;
use std::path::Path;

use image::ImageDecoder;

use super::msg::{CompressedImage, Image, RosMessage};
use super::{Bag, BagError, BagErrorKind, Location, MessageFilter, Messages};

/// The largest width or height decoded.
pub const MAX_IMAGE_DIMENSION: u32 = crate::jpeg::MAX_JPEG_DIMENSION;

/// One decoded frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageFrame {
    /// Log (receive) time, ns since the epoch: the time the range filters on.
    pub log_time_ns: u64,
    /// The message header's stamp, ns since the epoch.
    pub stamp_ns: i64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Packed RGB8, `width × height × 3` bytes.
    pub rgb: Vec<u8>,
    /// The codec string (`jpeg`, `png`, `raw_rgb8`, ...).
    pub codec: String,
}

/// What an image topic holds, from its count and first frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageProbe {
    /// Messages on the topic (the container's count).
    pub count: u64,
    /// The first frame's width.
    pub width: u32,
    /// The first frame's height.
    pub height: u32,
    /// The first frame's codec string.
    pub codec: String,
    /// The first frame's log time, ns.
    pub first_log_time_ns: u64,
}

/// The frames of an image topic, one decoded at a time.
pub struct ImageFrames {
    messages: Messages,
    bag: Bag,
    topic: String,
    index: u64,
    done: bool,
}

fn image_topic_check(bag: &Bag, topic: &str) -> Result<(), BagError> {
    let t = bag.require_topic(topic)?;
    if !(t.msg_type == "sensor_msgs/Image" || t.msg_type == "sensor_msgs/CompressedImage") {
        return Err(BagError::file(
            bag.path(),
            BagErrorKind::Image(format!(
                "topic {topic} has type {}, not sensor_msgs/Image or sensor_msgs/CompressedImage",
                t.msg_type
            )),
        ));
    }
    Ok(())
}

/// Opens the bag at `path` and streams the frames of `topic` whose log time is in
/// `[start_ns, end_ns)` (all when `range` is `None`).
pub fn image_frames(
    path: impl AsRef<Path>,
    topic: &str,
    range: Option<(u64, u64)>,
) -> Result<ImageFrames, BagError> {
    ImageFrames::new(Bag::open(path)?, topic, range)
}

/// The count, first frame size and codec of an image topic (decodes one frame).
pub fn probe_images(path: impl AsRef<Path>, topic: &str) -> Result<ImageProbe, BagError> {
    let bag = Bag::open(path)?;
    let count = bag.require_topic(topic)?.message_count;
    let mut frames = ImageFrames::new(bag, topic, None)?;
    match frames.next() {
        Some(Ok(f)) => Ok(ImageProbe {
            count,
            width: f.width,
            height: f.height,
            codec: f.codec,
            first_log_time_ns: f.log_time_ns,
        }),
        Some(Err(e)) => Err(e),
        None => Err(BagError::file(
            frames.bag.path(),
            BagErrorKind::Image(format!("topic {topic} holds no message")),
        )),
    }
}

impl ImageFrames {
    /// The frames of `topic` of an opened bag, in a log-time range.
    pub fn new(bag: Bag, topic: &str, range: Option<(u64, u64)>) -> Result<Self, BagError> {
        image_topic_check(&bag, topic)?;
        let mut filter = MessageFilter::all().topic(topic);
        if let Some((s, e)) = range {
            filter = filter.time_range(s, e);
        }
        let messages = bag.messages(&filter)?;
        Ok(ImageFrames {
            messages,
            bag,
            topic: topic.to_string(),
            index: 0,
            done: false,
        })
    }

    /// The bag.
    pub fn bag(&self) -> &Bag {
        &self.bag
    }

    fn next_frame(&mut self) -> Option<Result<ImageFrame, BagError>> {
        let m = match self.messages.next()? {
            Ok(m) => m,
            Err(e) => return Some(Err(e)),
        };
        let at = Location::Message {
            topic: self.topic.clone(),
            index: self.index,
        };
        self.index += 1;
        let err = |kind| BagError {
            path: Some(self.bag.path().to_path_buf()),
            at: at.clone(),
            kind,
        };
        let decoded = match self.bag.decode(&m) {
            Ok(d) => d,
            Err(e) => return Some(Err(err(BagErrorKind::Message(e)))),
        };
        let (stamp_ns, r) = match &decoded {
            RosMessage::Image(i) => (i.header.stamp_ns, raw_to_rgb8(i)),
            RosMessage::CompressedImage(c) => (c.header.stamp_ns, compressed_to_rgb8(c)),
            other => (
                0,
                Err(format!("a {} message on an image topic", other.type_name())),
            ),
        };
        Some(match r {
            Ok((width, height, rgb, codec)) => Ok(ImageFrame {
                log_time_ns: m.log_time_ns,
                stamp_ns,
                width,
                height,
                rgb,
                codec,
            }),
            Err(msg) => Err(err(BagErrorKind::Image(msg))),
        })
    }
}

impl Iterator for ImageFrames {
    type Item = Result<ImageFrame, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let r = self.next_frame();
        if !matches!(r, Some(Ok(_))) {
            self.done = true;
        }
        r
    }
}

/// A decoded frame: width, height, packed RGB8, codec string.
pub type Rgb8 = (u32, u32, Vec<u8>, String);

fn check_dims(width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 || width > MAX_IMAGE_DIMENSION || height > MAX_IMAGE_DIMENSION {
        return Err(format!(
            "{width}x{height} image (each side must be 1..={MAX_IMAGE_DIMENSION})"
        ));
    }
    Ok(())
}

/// A raw `sensor_msgs/Image` as packed RGB8.
pub fn raw_to_rgb8(img: &Image) -> Result<Rgb8, String> {
    let (w, h) = (img.width, img.height);
    check_dims(w, h)?;
    let (canon, bpp) = match img.encoding.as_str() {
        "rgb8" => ("rgb8", 3),
        "bgr8" | "8UC3" => ("bgr8", 3),
        "rgba8" => ("rgba8", 4),
        "bgra8" => ("bgra8", 4),
        "mono8" | "8UC1" => ("mono8", 1),
        "mono16" | "16UC1" => ("mono16", 2),
        other => {
            return Err(format!(
                "raw image encoding '{other}' is not supported (rgb8, bgr8, rgba8, bgra8, mono8, mono16)"
            ));
        }
    };
    let row = u64::from(w) * bpp;
    let step = u64::from(img.step);
    if step < row {
        return Err(format!(
            "step {step} is shorter than a row of {w} {canon} pixels ({row} bytes)"
        ));
    }
    let needed = step * u64::from(h - 1) + row;
    if (img.data.len() as u64) < needed {
        return Err(format!(
            "{w}x{h} {canon} with step {step} needs {needed} bytes, the data has {}",
            img.data.len()
        ));
    }
    let mut out = Vec::with_capacity(w as usize * h as usize * 3);
    for y in 0..h as usize {
        let start = y * step as usize;
        let line = &img.data[start..start + row as usize];
        match canon {
            "rgb8" => out.extend_from_slice(line),
            "bgr8" => line
                .chunks_exact(3)
                .for_each(|p| out.extend_from_slice(&[p[2], p[1], p[0]])),
            "rgba8" => line
                .chunks_exact(4)
                .for_each(|p| out.extend_from_slice(&p[..3])),
            "bgra8" => line
                .chunks_exact(4)
                .for_each(|p| out.extend_from_slice(&[p[2], p[1], p[0]])),
            "mono8" => line.iter().for_each(|&v| out.extend_from_slice(&[v; 3])),
            _ => line.chunks_exact(2).for_each(|p| {
                let v = if img.is_bigendian {
                    u16::from_be_bytes([p[0], p[1]])
                } else {
                    u16::from_le_bytes([p[0], p[1]])
                };
                let g = ((u32::from(v) * 255 + 32767) / 65535) as u8;
                out.extend_from_slice(&[g; 3]);
            }),
        }
    }
    Ok((w, h, out, format!("raw_{canon}")))
}

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

/// A `sensor_msgs/CompressedImage` (JPEG or PNG) as packed RGB8.
pub fn compressed_to_rgb8(img: &CompressedImage) -> Result<Rgb8, String> {
    if img.format.contains("compressedDepth") {
        return Err(format!(
            "compressedDepth images are not supported (format '{}')",
            img.format
        ));
    }
    let d = img.data.as_slice();
    if d.starts_with(&[0xff, 0xd8, 0xff]) {
        let (w, h, rgb) = crate::jpeg::decode_jpeg(d).map_err(|e| e.to_string())?;
        return Ok((w, h, rgb, "jpeg".into()));
    }
    if d.starts_with(PNG_MAGIC) {
        let (w, h, rgb) = decode_png(d)?;
        return Ok((w, h, rgb, "png".into()));
    }
    Err(format!(
        "compressed data is neither JPEG nor PNG (format '{}', first bytes {:02x?})",
        img.format,
        &d[..d.len().min(8)]
    ))
}

fn decode_png(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let mut decoder = image::codecs::png::PngDecoder::new(Cursor::new(bytes))
        .map_err(|e| format!("png: reading the header: {e}"))?;
    let (w, h) = decoder.dimensions();
    check_dims(w, h).map_err(|e| format!("png: {e}"))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_DIMENSION);
    limits.max_image_height = Some(MAX_IMAGE_DIMENSION);
    limits.max_alloc = Some(u64::from(w) * u64::from(h) * 16 + (1 << 20));
    decoder
        .set_limits(limits)
        .map_err(|e| format!("png: {w}x{h}: {e}"))?;
    let img = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| format!("png: decoding {w}x{h}: {e}"))?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    Ok((w, h, rgb.into_raw()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            width: w,
            height: h,
            encoding: encoding.into(),
            step,
            data,
            ..Image::default()
        }
    }

    #[test]
    fn raw_encodings_convert_with_their_step() {
        // 2x2, one padding byte per row
        let bgr = raw(
            "bgr8",
            2,
            2,
            7,
            vec![1, 2, 3, 4, 5, 6, 99, 7, 8, 9, 10, 11, 12, 99],
        );
        let (w, h, rgb, codec) = raw_to_rgb8(&bgr).unwrap();
        assert_eq!((w, h, codec.as_str()), (2, 2, "raw_bgr8"));
        assert_eq!(rgb, [3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]);
        let mono = raw("mono8", 2, 1, 2, vec![10, 200]);
        assert_eq!(raw_to_rgb8(&mono).unwrap().2, [10, 10, 10, 200, 200, 200]);
        let m16 = Image {
            is_bigendian: true,
            ..raw("mono16", 2, 1, 4, vec![0xff, 0xff, 0x80, 0x00])
        };
        assert_eq!(raw_to_rgb8(&m16).unwrap().2, [255, 255, 255, 128, 128, 128]);
        let rgba = raw("rgba8", 1, 1, 4, vec![1, 2, 3, 4]);
        assert_eq!(raw_to_rgb8(&rgba).unwrap().2, [1, 2, 3]);
        let e = raw_to_rgb8(&raw("rgb8", 2, 2, 6, vec![0; 11])).unwrap_err();
        assert!(e.contains("needs 12 bytes"), "{e}");
        let e = raw_to_rgb8(&raw("rgb8", 2, 2, 5, vec![0; 12])).unwrap_err();
        assert!(e.contains("step 5"), "{e}");
        let e = raw_to_rgb8(&raw("yuv422", 2, 2, 4, vec![0; 8])).unwrap_err();
        assert!(e.contains("yuv422"), "{e}");
        let e = raw_to_rgb8(&raw("rgb8", 100_000, 1, 300_000, vec![])).unwrap_err();
        assert!(e.contains("100000x1"), "{e}");
    }

    #[test]
    fn compressed_jpeg_and_png_decode_by_their_magic() {
        let px: Vec<u8> = (0..8 * 8 * 3).map(|i| (i * 7 % 256) as u8).collect();
        let jpeg = crate::jpeg::encode_jpeg(&px, 8, 8, 95).unwrap();
        let c = CompressedImage {
            format: "rgb8; jpeg compressed bgr8".into(),
            data: jpeg,
            ..CompressedImage::default()
        };
        let (w, h, rgb, codec) = compressed_to_rgb8(&c).unwrap();
        assert_eq!((w, h, codec.as_str(), rgb.len()), (8, 8, "jpeg", 192));
        let mut png = Vec::new();
        image::RgbImage::from_raw(8, 8, px.clone())
            .unwrap()
            .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let c = CompressedImage {
            format: "png".into(),
            data: png,
            ..CompressedImage::default()
        };
        let (_, _, rgb, codec) = compressed_to_rgb8(&c).unwrap();
        assert_eq!((codec.as_str(), rgb), ("png", px));
        let c = CompressedImage {
            format: "jpeg".into(),
            data: b"GIF89a".to_vec(),
            ..CompressedImage::default()
        };
        assert!(
            compressed_to_rgb8(&c)
                .unwrap_err()
                .contains("neither JPEG nor PNG")
        );
    }
}
