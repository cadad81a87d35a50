//! JPEG through the `image` crate: packed RGB24 in and out, deterministic (the same pixels and
//! quality give the same bytes), with the decoded size bounded before anything is allocated.

use std::io::Cursor;

use image::codecs::jpeg::{JpegDecoder, JpegEncoder};
use image::{ExtendedColorType, ImageDecoder};

use crate::error::{MediaError, MediaErrorKind};

/// The largest width or height [`decode_jpeg`] accepts.
pub const MAX_JPEG_DIMENSION: u32 = 16384;

/// Encodes packed RGB24 pixels (`width × height × 3` bytes) as a baseline JPEG at `quality`
/// (1..=100).
pub fn encode_jpeg(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, MediaError> {
    if !(1..=100).contains(&quality) {
        return Err(jpeg_err(format!("quality {quality} is outside 1..=100")));
    }
    if width == 0 || height == 0 || width > 65535 || height > 65535 {
        return Err(jpeg_err(format!(
            "cannot encode a {width}x{height} image (each side must be 1..=65535)"
        )));
    }
    let expected = width as usize * height as usize * 3;
    if rgb.len() != expected {
        return Err(jpeg_err(format!(
            "{width}x{height} rgb24 needs {expected} bytes, got {}",
            rgb.len()
        )));
    }
    let mut out = Vec::with_capacity(expected / 8 + 1024);
    JpegEncoder::new_with_quality(&mut out, quality)
        .encode(rgb, width, height, ExtendedColorType::Rgb8)
        .map_err(|e| jpeg_err(format!("encoding {width}x{height}: {e}")))?;
    Ok(out)
}

/// Decodes a JPEG to packed RGB24: `(width, height, pixels)`. Grayscale JPEGs are expanded to
/// RGB. Images declaring more than [`MAX_JPEG_DIMENSION`] on a side are rejected after reading
/// the header, before the pixels are allocated.
pub fn decode_jpeg(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), MediaError> {
    let mut decoder = JpegDecoder::new(Cursor::new(bytes))
        .map_err(|e| jpeg_err(format!("reading the header: {e}")))?;
    let (width, height) = decoder.dimensions();
    if width > MAX_JPEG_DIMENSION || height > MAX_JPEG_DIMENSION {
        return Err(MediaError::new(MediaErrorKind::TooLarge {
            width,
            height,
            max: MAX_JPEG_DIMENSION,
        }));
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_JPEG_DIMENSION);
    limits.max_image_height = Some(MAX_JPEG_DIMENSION);
    // Room for the output plus the decoder's own planes.
    limits.max_alloc = Some(u64::from(width) * u64::from(height) * 8 + (1 << 20));
    decoder
        .set_limits(limits)
        .map_err(|e| jpeg_err(format!("{width}x{height}: {e}")))?;
    let img = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| jpeg_err(format!("decoding {width}x{height}: {e}")))?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    Ok((w, h, rgb.into_raw()))
}

fn jpeg_err(message: String) -> MediaError {
    MediaError::new(MediaErrorKind::Jpeg(message))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(w: u32, h: u32) -> Vec<u8> {
        let mut v = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                v.push((x * 255 / w.max(1)) as u8);
                v.push((y * 255 / h.max(1)) as u8);
                v.push(((x + y) * 2) as u8);
            }
        }
        v
    }

    #[test]
    fn round_trip_error_is_small_and_encoding_is_deterministic() {
        let (w, h) = (96, 64);
        let rgb = pattern(w, h);
        let a = encode_jpeg(&rgb, w, h, 90).unwrap();
        let b = encode_jpeg(&rgb, w, h, 90).unwrap();
        assert_eq!(a, b, "same pixels and quality must give the same bytes");
        assert_eq!(&a[..2], &[0xFF, 0xD8], "a JPEG starts with SOI");
        let (dw, dh, back) = decode_jpeg(&a).unwrap();
        assert_eq!((dw, dh), (w, h));
        assert_eq!(back.len(), rgb.len());
        let mae: f64 = rgb
            .iter()
            .zip(&back)
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).abs())
            .sum::<f64>()
            / rgb.len() as f64;
        assert!(mae < 3.0, "mean absolute error {mae} at q90");
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(encode_jpeg(&[0; 10], 2, 2, 90).is_err());
        assert!(encode_jpeg(&[0; 12], 2, 2, 0).is_err());
        assert!(encode_jpeg(&[], 0, 0, 90).is_err());
        let e = decode_jpeg(b"not a jpeg at all").unwrap_err();
        assert!(e.to_string().starts_with("jpeg: "), "{e}");
        let good = encode_jpeg(&pattern(16, 16), 16, 16, 80).unwrap();
        for cut in [0, 2, 10, good.len() / 2, good.len() - 1] {
            // Truncated data: an error or a (partially concealed) image, never a panic.
            let _ = decode_jpeg(&good[..cut]);
        }
    }

    /// A minimal JPEG header declaring 20000×20000: SOI, then SOF0 with the dimensions.
    #[test]
    fn oversized_declared_dimensions_are_rejected_before_allocating() {
        let good = encode_jpeg(&pattern(16, 16), 16, 16, 80).unwrap();
        let mut big = good.clone();
        // Find the SOF0 marker (FF C0) and patch height and width.
        let sof = big
            .windows(2)
            .position(|w| w == [0xFF, 0xC0])
            .expect("baseline JPEG has SOF0");
        let dims = sof + 5;
        big[dims..dims + 2].copy_from_slice(&20000u16.to_be_bytes());
        big[dims + 2..dims + 4].copy_from_slice(&20000u16.to_be_bytes());
        let e = decode_jpeg(&big).unwrap_err();
        assert!(
            matches!(
                e.kind,
                MediaErrorKind::TooLarge {
                    width: 20000,
                    height: 20000,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("20000x20000"), "{e}");
    }

    #[test]
    fn grayscale_jpeg_decodes_to_rgb() {
        let gray: Vec<u8> = (0..32 * 16).map(|i| (i % 251) as u8).collect();
        let mut bytes = Vec::new();
        JpegEncoder::new_with_quality(&mut bytes, 90)
            .encode(&gray, 32, 16, ExtendedColorType::L8)
            .unwrap();
        let (w, h, rgb) = decode_jpeg(&bytes).unwrap();
        assert_eq!((w, h, rgb.len()), (32, 16, 32 * 16 * 3));
        assert!(rgb.chunks(3).all(|p| p[0] == p[1] && p[1] == p[2]));
    }
}
