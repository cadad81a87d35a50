//! Per-frame picture metrics, computed once per decoded frame on a small packed RGB plane
//! (the decoder scales to it with swscale; [`metric_size`] picks it).
//!
//! Every metric is a plain number so that the rules ([`super::rules`]) can be re-run and tuned
//! on a stored table without decoding again. The loops are hand-written integer passes over the
//! plane (one for luma, colour spread, histogram and the dark/saturated counts; one for the
//! Laplacian; one for the comparison with the previous frame), so the metrics cost a small
//! fraction of the decode.
//!
//! Difference metrics (`diff_mad`, `exact_repeat`, `hist_dist`, `struct_change`) compare a frame
//! with the previous frame of the same stream; they are `NaN` / `false` for the first frame and
//! after [`MetricsComputer::reset`] (an episode boundary inside a concatenated file).

/// The largest plane the metrics run on: frames are scaled down to fit inside it (aspect kept,
/// never up-scaled).
pub const MAX_METRIC_SIZE: (u32, u32) = (96, 72);

/// Luma below this is "dark" (`dark_frac`).
pub const DARK_LEVEL: u8 = 25;
/// Luma above this is "saturated" (`sat_frac`).
pub const SATURATED_LEVEL: u8 = 235;
/// The widest plane [`MetricsComputer`] accepts (its per-row sums are 32-bit).
pub const MAX_PLANE_WIDTH: u32 = 4096;
/// Bins of the luma histogram behind `hist_dist`.
pub const HIST_BINS: usize = 32;

pub use wamdata_manifests::metrics::FrameMetrics;

/// The plane size for a `width × height` stream: fits inside [`MAX_METRIC_SIZE`] keeping the
/// aspect ratio, never larger than the stream, even sides of at least 8.
pub fn metric_size(width: u32, height: u32) -> (u32, u32) {
    let (mw, mh) = MAX_METRIC_SIZE;
    if width <= mw && height <= mh {
        return (width.max(1), height.max(1));
    }
    let s = (mw as f64 / width as f64).min(mh as f64 / height as f64);
    let w = ((width as f64 * s).round() as u32).max(8);
    let h = ((height as f64 * s).round() as u32).max(8);
    (w, h)
}

/// Computes [`FrameMetrics`] for a stream, frame after frame, keeping the previous frame's luma
/// plane (one plane of memory per stream).
#[derive(Debug, Clone)]
pub struct MetricsComputer {
    width: usize,
    height: usize,
    luma: Vec<u8>,
    prev: Vec<u8>,
    prev_hist: [u32; HIST_BINS],
    prev_mean: f64,
    prev_std: f64,
    has_prev: bool,
}

impl MetricsComputer {
    /// A computer for packed RGB24 planes of `width × height` (`width` ≤ [`MAX_PLANE_WIDTH`]:
    /// the row sums are 32-bit).
    pub fn new(width: u32, height: u32) -> MetricsComputer {
        assert!(
            width <= MAX_PLANE_WIDTH,
            "metric plane wider than {MAX_PLANE_WIDTH}"
        );
        let n = width as usize * height as usize;
        MetricsComputer {
            width: width as usize,
            height: height as usize,
            luma: vec![0; n],
            prev: vec![0; n],
            prev_hist: [0; HIST_BINS],
            prev_mean: 0.0,
            prev_std: 0.0,
            has_prev: false,
        }
    }

    /// Forgets the previous frame: the next frame gets no difference metrics (an episode
    /// boundary inside a file holding several episodes).
    pub fn reset(&mut self) {
        self.has_prev = false;
    }

    /// The metrics of packed RGB24 `rgb` (`width × height × 3` bytes; a short or long buffer
    /// is a caller bug and panics).
    pub fn push_rgb(&mut self, frame: u64, pts_s: f64, rgb: &[u8]) -> FrameMetrics {
        let n = self.width * self.height;
        assert_eq!(
            rgb.len(),
            n * 3,
            "RGB24 plane of {}x{}",
            self.width,
            self.height
        );
        let mut hist = [0u32; HIST_BINS];
        let (mut sum, mut sum2) = (0u64, 0u64);
        let (mut dark, mut sat) = (0u32, 0u32);
        let (mut csum, mut csum2) = (0u64, 0u64);
        let mut ch_sum = [0u64; 3];
        let mut ch_sum2 = [0u64; 3];
        // Row-wise u32 accumulators (a row of ≤ 96 pixels cannot overflow 255² × 96).
        for (row, y_row) in rgb
            .chunks_exact(self.width * 3)
            .zip(self.luma.chunks_exact_mut(self.width))
        {
            let (mut s, mut s2, mut cs, mut cs2) = (0u32, 0u32, 0u32, 0u32);
            let (mut r1, mut g1, mut b1, mut r2, mut g2, mut b2) =
                (0u32, 0u32, 0u32, 0u32, 0u32, 0u32);
            for (px, y_out) in row.chunks_exact(3).zip(y_row.iter_mut()) {
                let (r, g, b) = (px[0] as u32, px[1] as u32, px[2] as u32);
                let y = (77 * r + 150 * g + 29 * b + 128) >> 8;
                *y_out = y as u8;
                s += y;
                s2 += y * y;
                let c = r.max(g).max(b) - r.min(g).min(b);
                cs += c;
                cs2 += c * c;
                r1 += r;
                g1 += g;
                b1 += b;
                r2 += r * r;
                g2 += g * g;
                b2 += b * b;
            }
            for &y in y_row.iter() {
                dark += (y < DARK_LEVEL) as u32;
                sat += (y > SATURATED_LEVEL) as u32;
                hist[(y as usize * HIST_BINS) >> 8] += 1;
            }
            sum += s as u64;
            sum2 += s2 as u64;
            csum += cs as u64;
            csum2 += cs2 as u64;
            for (k, (a, q)) in [(r1, r2), (g1, g2), (b1, b2)].into_iter().enumerate() {
                ch_sum[k] += a as u64;
                ch_sum2[k] += q as u64;
            }
        }
        let nf = n.max(1) as f64;
        let mean = sum as f64 / nf;
        let std = (sum2 as f64 / nf - mean * mean).max(0.0).sqrt();
        let cmean = csum as f64 / nf;
        let cstd = (csum2 as f64 / nf - cmean * cmean).max(0.0).sqrt();
        let channel_std = (0..3)
            .map(|k| {
                let m = ch_sum[k] as f64 / nf;
                (ch_sum2[k] as f64 / nf - m * m).max(0.0).sqrt()
            })
            .fold(0.0f64, f64::max);
        let sharpness = laplacian_variance(&self.luma, self.width, self.height);

        let (diff_mad, exact_repeat, hist_dist, struct_change) = if self.has_prev {
            let (mad, cross) = compare(&self.luma, &self.prev, mean, self.prev_mean);
            let exact = self.luma == self.prev;
            let tv = hist
                .iter()
                .zip(&self.prev_hist)
                .map(|(&a, &b)| (a as i64 - b as i64).unsigned_abs())
                .sum::<u64>() as f64
                / (2.0 * nf);
            let sc = if std < 2.0 || self.prev_std < 2.0 {
                f32::NAN
            } else {
                (1.0 - cross / (nf * std * self.prev_std)) as f32
            };
            (mad as f32, exact, tv as f32, sc)
        } else {
            (f32::NAN, false, f32::NAN, f32::NAN)
        };

        std::mem::swap(&mut self.luma, &mut self.prev);
        self.prev_hist = hist;
        self.prev_mean = mean;
        self.prev_std = std;
        self.has_prev = true;
        FrameMetrics {
            frame,
            pts_s,
            mean: mean as f32,
            std: std as f32,
            dark_frac: (dark as f64 / nf) as f32,
            sat_frac: (sat as f64 / nf) as f32,
            colour_spread: (cmean + cstd) as f32,
            channel_std: channel_std as f32,
            sharpness: sharpness as f32,
            diff_mad,
            exact_repeat,
            hist_dist,
            struct_change,
        }
    }
}

/// Variance of the 4-neighbour Laplacian over the interior of a `w × h` plane.
fn laplacian_variance(y: &[u8], w: usize, h: usize) -> f64 {
    if w < 3 || h < 3 {
        return 0.0;
    }
    let (mut s, mut s2, mut n) = (0i64, 0i64, 0i64);
    for r in 1..h - 1 {
        let (mut rs, mut rs2) = (0i32, 0u32);
        let up = &y[(r - 1) * w..r * w];
        let mid = &y[r * w..(r + 1) * w];
        let down = &y[(r + 1) * w..(r + 2) * w];
        for c in 1..w - 1 {
            let l = 4 * mid[c] as i32
                - mid[c - 1] as i32
                - mid[c + 1] as i32
                - up[c] as i32
                - down[c] as i32;
            rs += l;
            rs2 += (l * l) as u32;
        }
        s += rs as i64;
        s2 += rs2 as i64;
        n += (w - 2) as i64;
    }
    let m = s as f64 / n as f64;
    (s2 as f64 / n as f64 - m * m).max(0.0)
}

/// Mean absolute difference and the cross term `Σ (a − ma)(b − mb)` of two planes.
fn compare(a: &[u8], b: &[u8], ma: f64, mb: f64) -> (f64, f64) {
    let (mut sad, mut sab) = (0u64, 0u64);
    // Chunks of 64 pixels keep u32 partial sums exact (64 × 255² < 2³²).
    for (ca, cb) in a.chunks(64).zip(b.chunks(64)) {
        let (mut d, mut p) = (0u32, 0u32);
        for (&x, &y) in ca.iter().zip(cb) {
            d += (x as i32 - y as i32).unsigned_abs();
            p += x as u32 * y as u32;
        }
        sad += d as u64;
        sab += p as u64;
    }
    let n = a.len().max(1) as f64;
    // Σ (a − ma)(b − mb) = Σ ab − n·ma·mb (with ma = Σa / n, mb = Σb / n).
    let cross = sab as f64 - n * ma * mb;
    (sad as f64 / n, cross)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(w: usize, h: usize, f: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
        let mut v = Vec::with_capacity(w * h * 3);
        for r in 0..h {
            for c in 0..w {
                v.extend_from_slice(&f(r, c));
            }
        }
        v
    }

    #[test]
    fn sizes() {
        assert_eq!(metric_size(160, 120), (96, 72));
        assert_eq!(metric_size(192, 108), (96, 54));
        assert_eq!(metric_size(160, 90), (96, 54));
        assert_eq!(metric_size(64, 48), (64, 48));
    }

    #[test]
    fn flat_and_textured_frames() {
        let mut m = MetricsComputer::new(32, 24);
        let black = plane(32, 24, |_, _| [5, 5, 5]);
        let a = m.push_rgb(0, 0.0, &black);
        assert!(a.mean < 6.0 && a.std < 0.5 && a.dark_frac == 1.0 && a.sat_frac == 0.0);
        assert!(a.diff_mad.is_nan() && a.struct_change.is_nan());
        let checker = plane(
            32,
            24,
            |r, c| if (r + c) % 2 == 0 { [250; 3] } else { [10; 3] },
        );
        let b = m.push_rgb(1, 0.033, &checker);
        assert!(b.sharpness > 1000.0 && b.std > 100.0);
        assert!(b.diff_mad > 100.0 && !b.exact_repeat && b.hist_dist > 0.9);
        assert!(b.struct_change.is_nan(), "previous plane flat");
        let c = m.push_rgb(2, 0.066, &checker);
        assert!(c.exact_repeat && c.diff_mad == 0.0 && c.hist_dist == 0.0);
        assert!(c.struct_change.abs() < 1e-6);
        let inverted = plane(
            32,
            24,
            |r, c| if (r + c) % 2 == 1 { [250; 3] } else { [10; 3] },
        );
        let d = m.push_rgb(3, 0.1, &inverted);
        assert!((d.struct_change - 2.0).abs() < 1e-3, "{}", d.struct_change);
        m.reset();
        assert!(m.push_rgb(4, 0.13, &inverted).diff_mad.is_nan());
    }

    #[test]
    fn colour_spread_separates_grey_from_colour() {
        let mut m = MetricsComputer::new(16, 16);
        let grey = m.push_rgb(0, 0.0, &plane(16, 16, |_, _| [120; 3]));
        let blue = m.push_rgb(1, 0.0, &plane(16, 16, |_, _| [40, 120, 200]));
        assert_eq!(grey.colour_spread, 0.0);
        assert!((blue.colour_spread - 160.0).abs() < 1e-3);
        assert_eq!(blue.channel_std, 0.0);
    }
}
