//! Per-frame picture metrics, computed once per decoded frame on a small packed RGB plane
//! (the decoder scales to it with swscale; [`metric_size`] picks it).
//!
//! Every metric is a plain number so that the rules ([`super::rules`]) can be re-run and tuned
//! on a stored table without decoding again. Every metric is computed from exact integer sums of
//! a few passes over the plane: the per-pixel pass (luma, its moments, colour spread, channel
//! moments, dark and saturated counts), the luma histogram, the Laplacian, and the comparison with
//! the previous frame. The per-pixel pass, the Laplacian and the comparison run as SIMD kernels on
//! x86-64 (AVX2, else SSSE3/SSE2, chosen at run time; module `x86`), so the metrics cost a small
//! fraction of the decode (docs/cleaning.md, "Speed of the vision pass"). The kernels give the
//! same integers as the scalar code, so the metrics do not depend on the CPU; the test
//! `every_kernel_equals_the_packed_reference_bit_for_bit` holds every kernel to the packed-pixel
//! scalar implementation they replaced.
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

pub use wamdata_manifests::metrics::{FrameMetrics, MAX_REPEAT_LAG};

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

/// The luma planes of the frames two to [`MAX_REPEAT_LAG`] back (the previous one is kept
/// beside it), for [`FrameMetrics::repeat_lag`]; newest first, buffers reused.
#[derive(Debug, Clone, Default)]
struct RepeatHistory {
    older: std::collections::VecDeque<Vec<u8>>,
}

impl RepeatHistory {
    /// The repeat lag of `luma` given the previous plane (`None`: no previous frame).
    fn lag(&self, luma: &[u8], prev: Option<&[u8]>) -> u8 {
        match prev {
            None => 0,
            Some(p) if p == luma => 1,
            Some(_) => self
                .older
                .iter()
                .position(|o| o.as_slice() == luma)
                .map_or(0, |j| j as u8 + 2),
        }
    }

    /// Moves the previous plane into the history (call before it is replaced).
    fn push(&mut self, prev: &[u8]) {
        let keep = usize::from(MAX_REPEAT_LAG) - 1;
        let mut buf = if self.older.len() >= keep {
            self.older.pop_back().unwrap_or_default()
        } else {
            Vec::new()
        };
        buf.clear();
        buf.extend_from_slice(prev);
        self.older.push_front(buf);
    }

    fn clear(&mut self) {
        self.older.clear();
    }
}

/// Computes [`FrameMetrics`] for a stream, frame after frame, keeping the luma planes of the
/// last [`MAX_REPEAT_LAG`] frames (a few planes of ≤ 96 × 72 bytes per stream).
#[derive(Debug, Clone)]
pub struct MetricsComputer {
    width: usize,
    height: usize,
    luma: Vec<u8>,
    /// Which implementation of the hot loops runs (the best this CPU has; all give the same
    /// integers).
    kernels: Kernels,
    prev: Vec<u8>,
    prev_hist: [u32; HIST_BINS],
    prev_mean: f64,
    prev_std: f64,
    has_prev: bool,
    history: RepeatHistory,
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
            kernels: Kernels::best(),
            prev: vec![0; n],
            prev_hist: [0; HIST_BINS],
            prev_mean: 0.0,
            prev_std: 0.0,
            has_prev: false,
            history: RepeatHistory::default(),
        }
    }

    /// Forgets the previous frames: the next frame gets no difference metrics (an episode
    /// boundary inside a file holding several episodes).
    pub fn reset(&mut self) {
        self.has_prev = false;
        self.history.clear();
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
        let sums = pixel_pass(rgb, &mut self.luma, self.kernels);
        let hist = histogram(&self.luma);
        let (sum, sum2) = sums.luma;
        let (csum, csum2) = sums.spread;
        let channels = sums.channels;
        let (dark, sat) = (sums.dark, sums.sat);

        let nf = n.max(1) as f64;
        let mean = sum as f64 / nf;
        let std = (sum2 as f64 / nf - mean * mean).max(0.0).sqrt();
        let cmean = csum as f64 / nf;
        let cstd = (csum2 as f64 / nf - cmean * cmean).max(0.0).sqrt();
        let channel_std = channels
            .iter()
            .map(|&(s, s2)| {
                let m = s as f64 / nf;
                (s2 as f64 / nf - m * m).max(0.0).sqrt()
            })
            .fold(0.0f64, f64::max);
        let sharpness = laplacian_variance(&self.luma, self.width, self.height, self.kernels);

        let (diff_mad, exact_repeat, hist_dist, struct_change) = if self.has_prev {
            let (mad, cross) = compare(&self.luma, &self.prev, mean, self.prev_mean, self.kernels);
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
        let repeat_lag = self
            .history
            .lag(&self.luma, self.has_prev.then_some(self.prev.as_slice()));
        if self.has_prev {
            self.history.push(&self.prev);
        }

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
            repeat_lag,
            hist_dist,
            struct_change,
        }
    }
}

/// The integer sums of the per-pixel pass over one frame: what the frame-level metrics are
/// computed from. Both implementations ([`pixel_pass_scalar`] and the x86-64 SIMD one) give
/// exactly these numbers, so the metrics do not depend on the CPU.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct PixelSums {
    /// `(Σ y, Σ y²)` of the luma plane.
    luma: (u64, u64),
    /// `(Σ c, Σ c²)` of the colour spread `c = max(r, g, b) − min(r, g, b)`.
    spread: (u64, u64),
    /// `(Σ v, Σ v²)` of the red, green and blue planes.
    channels: [(u64, u64); 3],
    /// Luma values below [`DARK_LEVEL`].
    dark: u64,
    /// Luma values above [`SATURATED_LEVEL`].
    sat: u64,
}

/// Luma of one pixel: BT.601 weights in 8-bit fixed point (the sum fits `u16`: at most 65 408).
#[inline]
fn luma_of(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u16 + 150 * g as u16 + 29 * b as u16 + 128) >> 8) as u8
}

/// The implementations of the hot loops, from plain Rust to the widest SIMD this CPU has. They
/// give the same integers, so the metrics never depend on the CPU (tested bit for bit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kernels {
    /// Plain Rust, one value at a time (any CPU; on x86-64 only the tests choose it).
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    Scalar,
    /// SSE2 (every x86-64 CPU): the Laplacian and the frame comparison; the per-pixel pass is
    /// scalar.
    Sse2,
    /// SSSE3 as well: the per-pixel pass 16 pixels a step.
    Ssse3,
    /// AVX2 as well: the per-pixel pass 32 pixels a step.
    Avx2,
}

impl Kernels {
    /// The widest this CPU runs.
    fn best() -> Kernels {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                Kernels::Avx2
            } else if std::arch::is_x86_feature_detected!("ssse3") {
                Kernels::Ssse3
            } else {
                Kernels::Sse2
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Kernels::Scalar
    }
}

/// The per-pixel pass: writes the luma plane and returns the frame's sums.
fn pixel_pass(rgb: &[u8], luma: &mut [u8], kernels: Kernels) -> PixelSums {
    let mut sums = PixelSums::default();
    #[cfg(target_arch = "x86_64")]
    let done = x86::pixel_pass(rgb, luma, &mut sums, kernels);
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = kernels;
        0
    };
    pixel_pass_scalar(&rgb[done * 3..], &mut luma[done..], &mut sums);
    sums
}

/// [`pixel_pass`] one pixel at a time (any CPU; the tail of the SIMD pass).
fn pixel_pass_scalar(rgb: &[u8], luma: &mut [u8], sums: &mut PixelSums) {
    for (px, y_out) in rgb.chunks_exact(3).zip(luma.iter_mut()) {
        let (r, g, b) = (px[0], px[1], px[2]);
        let y = luma_of(r, g, b);
        *y_out = y;
        let c = (r.max(g).max(b) - r.min(g).min(b)) as u64;
        let y = y as u64;
        sums.luma.0 += y;
        sums.luma.1 += y * y;
        sums.spread.0 += c;
        sums.spread.1 += c * c;
        for (acc, v) in sums.channels.iter_mut().zip([r, g, b]) {
            let v = v as u64;
            acc.0 += v;
            acc.1 += v * v;
        }
        sums.dark += (y < DARK_LEVEL as u64) as u64;
        sums.sat += (y > SATURATED_LEVEL as u64) as u64;
    }
}

/// The [`HIST_BINS`]-bin luma histogram. Four partial histograms take alternate values, so that
/// runs of equal values (flat areas) do not wait on one counter.
fn histogram(y: &[u8]) -> [u32; HIST_BINS] {
    let mut part = [[0u32; HIST_BINS]; 4];
    let mut quads = y.chunks_exact(4);
    for q in &mut quads {
        for (h, &v) in part.iter_mut().zip(q) {
            h[(v as usize * HIST_BINS) >> 8] += 1;
        }
    }
    for &v in quads.remainder() {
        part[0][(v as usize * HIST_BINS) >> 8] += 1;
    }
    std::array::from_fn(|k| part.iter().map(|h| h[k]).sum())
}

/// Variance of the 4-neighbour Laplacian over the interior of a `w × h` plane.
fn laplacian_variance(y: &[u8], w: usize, h: usize, kernels: Kernels) -> f64 {
    if w < 3 || h < 3 {
        return 0.0;
    }
    let (mut s, mut s2) = (0i64, 0u64);
    for r in 1..h - 1 {
        let rows = (
            &y[(r - 1) * w..r * w],
            &y[r * w..(r + 1) * w],
            &y[(r + 1) * w..(r + 2) * w],
        );
        let (vs, vs2, from) = laplacian_row_simd(rows.0, rows.1, rows.2, kernels);
        let (rs, rs2) = laplacian_row_scalar(rows.0, rows.1, rows.2, from);
        s += vs + rs;
        s2 += vs2 + rs2;
    }
    let n = ((w - 2) * (h - 2)) as f64;
    let m = s as f64 / n;
    (s2 as f64 / n - m * m).max(0.0)
}

/// `(Σ l, Σ l², next)`: the Laplacian sums of the middle row from column 1 as far as the SIMD
/// kernel goes, and the first column it left (1 when there is no kernel).
fn laplacian_row_simd(up: &[u8], mid: &[u8], down: &[u8], kernels: Kernels) -> (i64, u64, usize) {
    #[cfg(target_arch = "x86_64")]
    if kernels >= Kernels::Sse2 {
        return x86::laplacian_row(up, mid, down);
    }
    let _ = (up, mid, down, kernels);
    (0, 0, 1)
}

/// `(Σ l, Σ l²)` of the Laplacian `l` at columns `from..w − 1` of the middle row.
fn laplacian_row_scalar(up: &[u8], mid: &[u8], down: &[u8], from: usize) -> (i64, u64) {
    let (mut s, mut s2) = (0i64, 0u64);
    for c in from..mid.len().saturating_sub(1) {
        let l = 4 * mid[c] as i64
            - mid[c - 1] as i64
            - mid[c + 1] as i64
            - up[c] as i64
            - down[c] as i64;
        s += l;
        s2 += (l * l) as u64;
    }
    (s, s2)
}

/// Mean absolute difference and the cross term `Σ (a − ma)(b − mb)` of two planes.
fn compare(a: &[u8], b: &[u8], ma: f64, mb: f64, kernels: Kernels) -> (f64, f64) {
    let (mut sad, mut sab, from) = compare_simd(a, b, kernels);
    for (&x, &y) in a[from..].iter().zip(&b[from..]) {
        sad += x.abs_diff(y) as u64;
        sab += x as u64 * y as u64;
    }
    let n = a.len().max(1) as f64;
    // Σ (a − ma)(b − mb) = Σ ab − n·ma·mb (with ma = Σa / n, mb = Σb / n).
    let cross = sab as f64 - n * ma * mb;
    (sad as f64 / n, cross)
}

/// `(Σ |a − b|, Σ a b, n)` over the first `n` values, as far as the SIMD kernel goes (0 when
/// there is no kernel).
fn compare_simd(a: &[u8], b: &[u8], kernels: Kernels) -> (u64, u64, usize) {
    #[cfg(target_arch = "x86_64")]
    if kernels >= Kernels::Sse2 {
        return x86::compare(a, b);
    }
    let _ = (a, b, kernels);
    (0, 0, 0)
}

/// The hot loops in SSE2, SSSE3 and AVX2 intrinsics. Each returns how far it got; the
/// scalar code does the rest, so every result is the exact integer the scalar code gives.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::*;

    use super::{DARK_LEVEL, Kernels, PixelSums, SATURATED_LEVEL};

    /// `pshufb` masks that gather channel `k` of 16 packed RGB pixels from each of the three
    /// 16-byte vectors that hold them (0x80: zero).
    const fn gather_masks(k: usize) -> [[u8; 16]; 3] {
        let mut m = [[0x80u8; 16]; 3];
        let mut i = 0;
        while i < 16 {
            let at = 3 * i + k;
            m[at / 16][i] = (at % 16) as u8;
            i += 1;
        }
        m
    }
    const MASKS: [[[u8; 16]; 3]; 3] = [gather_masks(0), gather_masks(1), gather_masks(2)];

    #[inline(always)]
    unsafe fn gather(v: [__m128i; 3], m: &[[u8; 16]; 3]) -> __m128i {
        unsafe {
            let mask = |j: usize| _mm_loadu_si128(m[j].as_ptr().cast());
            _mm_or_si128(
                _mm_or_si128(
                    _mm_shuffle_epi8(v[0], mask(0)),
                    _mm_shuffle_epi8(v[1], mask(1)),
                ),
                _mm_shuffle_epi8(v[2], mask(2)),
            )
        }
    }

    /// Σ of the two 64-bit lanes.
    #[inline(always)]
    unsafe fn hsum64(v: __m128i) -> u64 {
        unsafe { (_mm_cvtsi128_si64(v) + _mm_cvtsi128_si64(_mm_unpackhi_epi64(v, v))) as u64 }
    }

    /// Σ of the four 32-bit lanes (each non-negative), widened.
    #[inline(always)]
    unsafe fn hsum32(v: __m128i) -> u64 {
        unsafe {
            let zero = _mm_setzero_si128();
            hsum64(_mm_add_epi64(
                _mm_unpacklo_epi32(v, zero),
                _mm_unpackhi_epi32(v, zero),
            ))
        }
    }

    /// Σ of the four 32-bit lanes, signed.
    #[inline(always)]
    unsafe fn hsum32_signed(v: __m128i) -> i64 {
        let mut lanes = [0i32; 4];
        unsafe { _mm_storeu_si128(lanes.as_mut_ptr().cast(), v) };
        lanes.iter().map(|&x| x as i64).sum()
    }

    /// `(lo, hi)` 16-bit halves of 16 bytes.
    #[inline(always)]
    unsafe fn widen(v: __m128i) -> (__m128i, __m128i) {
        unsafe {
            let zero = _mm_setzero_si128();
            (_mm_unpacklo_epi8(v, zero), _mm_unpackhi_epi8(v, zero))
        }
    }

    /// Σ v² of 16 bytes as four 32-bit lanes (each at most 4 × 255²).
    #[inline(always)]
    unsafe fn squares(v: __m128i) -> __m128i {
        unsafe {
            let (lo, hi) = widen(v);
            _mm_add_epi32(_mm_madd_epi16(lo, lo), _mm_madd_epi16(hi, hi))
        }
    }

    /// 16 lanes of 0 then 16 of −1: the 16 values from index `k` keep the last `k` lanes.
    const TAIL_KEEP: [i16; 32] = {
        let mut m = [0i16; 32];
        let mut i = 16;
        while i < 32 {
            m[i] = -1;
            i += 1;
        }
        m
    };

    /// Steps between flushes of the 32-bit square sums: a lane gains at most 4 × 255² = 260 100
    /// a step, and 4 096 steps stay below 2³¹.
    const FLUSH: usize = 4096;

    /// The per-pixel pass over the first pixels, as many as the kernel's steps cover; returns
    /// that pixel count (0 for the scalar kernels).
    pub(super) fn pixel_pass(
        rgb: &[u8],
        luma: &mut [u8],
        sums: &mut PixelSums,
        kernels: Kernels,
    ) -> usize {
        match kernels {
            Kernels::Scalar | Kernels::Sse2 => 0,
            // SAFETY: `Kernels::best` chose Ssse3 or Avx2 only where the CPU has it, and the
            // levels below a CPU's best run on it too.
            Kernels::Ssse3 => unsafe { pixel_pass_ssse3(rgb, luma, sums) },
            Kernels::Avx2 => unsafe { pixel_pass_avx2(rgb, luma, sums) },
        }
    }

    /// [`pixel_pass`] 16 pixels a step.
    ///
    /// # Safety
    /// The CPU must have SSSE3.
    #[target_feature(enable = "ssse3")]
    unsafe fn pixel_pass_ssse3(rgb: &[u8], luma: &mut [u8], sums: &mut PixelSums) -> usize {
        let steps = luma.len().min(rgb.len() / 3) / 16;
        let zero = _mm_setzero_si128();
        let (w_r, w_g, w_b) = (_mm_set1_epi16(77), _mm_set1_epi16(150), _mm_set1_epi16(29));
        let round = _mm_set1_epi16(128);
        let dark_max = _mm_set1_epi8((DARK_LEVEL - 1) as i8);
        let sat_min = _mm_set1_epi8((SATURATED_LEVEL + 1) as i8);
        let one = _mm_set1_epi8(1);
        let mut step = 0;
        while step < steps {
            let end = (step + FLUSH).min(steps);
            // Σ v in 64-bit lanes (psadbw), Σ v² in 32-bit lanes flushed every FLUSH steps.
            let mut s = [zero; 5]; // y, c, r, g, b
            let mut q = [zero; 5];
            let (mut dark, mut sat) = (zero, zero);
            for i in step..end {
                // SAFETY: i < steps, so bytes 48 i .. 48 i + 48 of rgb and 16 i .. 16 i + 16
                // of luma are in bounds.
                unsafe {
                    let p = rgb.as_ptr().add(48 * i);
                    let v = [
                        _mm_loadu_si128(p.cast()),
                        _mm_loadu_si128(p.add(16).cast()),
                        _mm_loadu_si128(p.add(32).cast()),
                    ];
                    let r = gather(v, &MASKS[0]);
                    let g = gather(v, &MASKS[1]);
                    let b = gather(v, &MASKS[2]);
                    let (r_lo, r_hi) = widen(r);
                    let (g_lo, g_hi) = widen(g);
                    let (b_lo, b_hi) = widen(b);
                    let y16 = |r: __m128i, g: __m128i, b: __m128i| {
                        _mm_srli_epi16::<8>(_mm_add_epi16(
                            _mm_add_epi16(_mm_mullo_epi16(r, w_r), _mm_mullo_epi16(g, w_g)),
                            _mm_add_epi16(_mm_mullo_epi16(b, w_b), round),
                        ))
                    };
                    let (y_lo, y_hi) = (y16(r_lo, g_lo, b_lo), y16(r_hi, g_hi, b_hi));
                    let y = _mm_packus_epi16(y_lo, y_hi);
                    _mm_storeu_si128(luma.as_mut_ptr().add(16 * i).cast(), y);
                    let c = _mm_sub_epi8(
                        _mm_max_epu8(_mm_max_epu8(r, g), b),
                        _mm_min_epu8(_mm_min_epu8(r, g), b),
                    );
                    for (k, v) in [y, c, r, g, b].into_iter().enumerate() {
                        s[k] = _mm_add_epi64(s[k], _mm_sad_epu8(v, zero));
                    }
                    q[0] = _mm_add_epi32(
                        q[0],
                        _mm_add_epi32(_mm_madd_epi16(y_lo, y_lo), _mm_madd_epi16(y_hi, y_hi)),
                    );
                    q[1] = _mm_add_epi32(q[1], squares(c));
                    q[2] = _mm_add_epi32(
                        q[2],
                        _mm_add_epi32(_mm_madd_epi16(r_lo, r_lo), _mm_madd_epi16(r_hi, r_hi)),
                    );
                    q[3] = _mm_add_epi32(
                        q[3],
                        _mm_add_epi32(_mm_madd_epi16(g_lo, g_lo), _mm_madd_epi16(g_hi, g_hi)),
                    );
                    q[4] = _mm_add_epi32(
                        q[4],
                        _mm_add_epi32(_mm_madd_epi16(b_lo, b_lo), _mm_madd_epi16(b_hi, b_hi)),
                    );
                    // y ≤ DARK_LEVEL − 1 ⇔ min(y, DARK_LEVEL − 1) = y; likewise for saturated.
                    let is_dark = _mm_cmpeq_epi8(_mm_min_epu8(y, dark_max), y);
                    let is_sat = _mm_cmpeq_epi8(_mm_max_epu8(y, sat_min), y);
                    dark = _mm_add_epi64(dark, _mm_sad_epu8(_mm_and_si128(is_dark, one), zero));
                    sat = _mm_add_epi64(sat, _mm_sad_epu8(_mm_and_si128(is_sat, one), zero));
                }
            }
            // SAFETY: SSE2 only.
            unsafe {
                let [r, g, b] = &mut sums.channels;
                let targets = [&mut sums.luma, &mut sums.spread, r, g, b];
                for (k, t) in targets.into_iter().enumerate() {
                    t.0 += hsum64(s[k]);
                    t.1 += hsum32(q[k]);
                }
                sums.dark += hsum64(dark);
                sums.sat += hsum64(sat);
            }
            step = end;
        }
        steps * 16
    }

    /// [`pixel_pass`] 32 pixels a step: each 128-bit lane holds 16 pixels and does what one
    /// step of [`pixel_pass_ssse3`] does (AVX2 shuffles, unpacks and packs work per lane).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    unsafe fn pixel_pass_avx2(rgb: &[u8], luma: &mut [u8], sums: &mut PixelSums) -> usize {
        let steps = luma.len().min(rgb.len() / 3) / 32;
        let zero = _mm256_setzero_si256();
        let (w_r, w_g, w_b) = (
            _mm256_set1_epi16(77),
            _mm256_set1_epi16(150),
            _mm256_set1_epi16(29),
        );
        let round = _mm256_set1_epi16(128);
        let dark_max = _mm256_set1_epi8((DARK_LEVEL - 1) as i8);
        let sat_min = _mm256_set1_epi8((SATURATED_LEVEL + 1) as i8);
        let one = _mm256_set1_epi8(1);
        // SAFETY: each mask is 16 bytes.
        let masks: [[__m256i; 3]; 3] = std::array::from_fn(|k| {
            std::array::from_fn(|j| unsafe {
                _mm256_broadcastsi128_si256(_mm_loadu_si128(MASKS[k][j].as_ptr().cast()))
            })
        });
        let gather = |v: &[__m256i; 3], m: &[__m256i; 3]| {
            _mm256_or_si256(
                _mm256_or_si256(
                    _mm256_shuffle_epi8(v[0], m[0]),
                    _mm256_shuffle_epi8(v[1], m[1]),
                ),
                _mm256_shuffle_epi8(v[2], m[2]),
            )
        };
        let widen = |v: __m256i| (_mm256_unpacklo_epi8(v, zero), _mm256_unpackhi_epi8(v, zero));
        let sq = |lo: __m256i, hi: __m256i| {
            _mm256_add_epi32(_mm256_madd_epi16(lo, lo), _mm256_madd_epi16(hi, hi))
        };
        let mut step = 0;
        while step < steps {
            let end = (step + FLUSH).min(steps);
            let mut s = [zero; 5]; // y, c, r, g, b
            let mut q = [zero; 5];
            let (mut dark, mut sat) = (zero, zero);
            for i in step..end {
                // SAFETY: i < steps, so bytes 96 i .. 96 i + 96 of rgb and 32 i .. 32 i + 32
                // of luma are in bounds.
                let v = unsafe {
                    let p = rgb.as_ptr().add(96 * i);
                    // lane 0: pixels 0–15 of the step, lane 1: pixels 16–31
                    [
                        _mm256_loadu2_m128i(p.add(48).cast(), p.cast()),
                        _mm256_loadu2_m128i(p.add(64).cast(), p.add(16).cast()),
                        _mm256_loadu2_m128i(p.add(80).cast(), p.add(32).cast()),
                    ]
                };
                let r = gather(&v, &masks[0]);
                let g = gather(&v, &masks[1]);
                let b = gather(&v, &masks[2]);
                let (r_lo, r_hi) = widen(r);
                let (g_lo, g_hi) = widen(g);
                let (b_lo, b_hi) = widen(b);
                let y16 = |r, g, b| {
                    _mm256_srli_epi16::<8>(_mm256_add_epi16(
                        _mm256_add_epi16(_mm256_mullo_epi16(r, w_r), _mm256_mullo_epi16(g, w_g)),
                        _mm256_add_epi16(_mm256_mullo_epi16(b, w_b), round),
                    ))
                };
                let (y_lo, y_hi) = (y16(r_lo, g_lo, b_lo), y16(r_hi, g_hi, b_hi));
                let y = _mm256_packus_epi16(y_lo, y_hi);
                // SAFETY: in bounds (above).
                unsafe { _mm256_storeu_si256(luma.as_mut_ptr().add(32 * i).cast(), y) };
                let c = _mm256_sub_epi8(
                    _mm256_max_epu8(_mm256_max_epu8(r, g), b),
                    _mm256_min_epu8(_mm256_min_epu8(r, g), b),
                );
                for (k, v) in [y, c, r, g, b].into_iter().enumerate() {
                    s[k] = _mm256_add_epi64(s[k], _mm256_sad_epu8(v, zero));
                }
                let (c_lo, c_hi) = widen(c);
                q[0] = _mm256_add_epi32(q[0], sq(y_lo, y_hi));
                q[1] = _mm256_add_epi32(q[1], sq(c_lo, c_hi));
                q[2] = _mm256_add_epi32(q[2], sq(r_lo, r_hi));
                q[3] = _mm256_add_epi32(q[3], sq(g_lo, g_hi));
                q[4] = _mm256_add_epi32(q[4], sq(b_lo, b_hi));
                let is_dark = _mm256_cmpeq_epi8(_mm256_min_epu8(y, dark_max), y);
                let is_sat = _mm256_cmpeq_epi8(_mm256_max_epu8(y, sat_min), y);
                dark =
                    _mm256_add_epi64(dark, _mm256_sad_epu8(_mm256_and_si256(is_dark, one), zero));
                sat = _mm256_add_epi64(sat, _mm256_sad_epu8(_mm256_and_si256(is_sat, one), zero));
            }
            let halves = |v: __m256i| {
                _mm_add_epi64(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v))
            };
            let halves32 = |v: __m256i| {
                _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v))
            };
            let [r, g, b] = &mut sums.channels;
            let targets = [&mut sums.luma, &mut sums.spread, r, g, b];
            // SAFETY: SSE2 only.
            unsafe {
                for (k, t) in targets.into_iter().enumerate() {
                    t.0 += hsum64(halves(s[k]));
                    // two lanes add at most 2 × 4 096 × 260 100 < 2³²: no overflow in u32
                    t.1 += hsum32(halves32(q[k]));
                }
                sums.dark += hsum64(halves(dark));
                sums.sat += hsum64(halves(sat));
            }
            step = end;
        }
        steps * 32
    }

    /// `(Σ l, Σ l², next)`: the Laplacian sums of the middle row from column 1, 16 columns a
    /// step, and the first column not done (rows of equal length ≤ `MAX_PLANE_WIDTH`).
    pub(super) fn laplacian_row(up: &[u8], mid: &[u8], down: &[u8]) -> (i64, u64, usize) {
        // SAFETY: SSE2 is part of every x86-64 CPU.
        unsafe { laplacian_row_sse2(up, mid, down) }
    }

    /// [`laplacian_row`] compiled for SSE2.
    ///
    /// # Safety
    /// The CPU must have SSE2 (every x86-64 CPU does).
    #[target_feature(enable = "sse2")]
    unsafe fn laplacian_row_sse2(up: &[u8], mid: &[u8], down: &[u8]) -> (i64, u64, usize) {
        let w = mid.len().min(up.len()).min(down.len());
        let ones = _mm_set1_epi16(1);
        let (mut s, mut s2) = (_mm_setzero_si128(), _mm_setzero_si128());
        // The Laplacian of columns c .. c + 16, as two vectors of 8 (needs 1 ≤ c, c + 17 ≤ w).
        let lap16 = |c: usize| {
            // SAFETY: c − 1 ≥ 0 and c + 16 < w, so every 16-byte load is in bounds.
            unsafe {
                let at = |row: &[u8], off: usize| _mm_loadu_si128(row.as_ptr().add(off).cast());
                let (ce_lo, ce_hi) = widen(at(mid, c));
                let (l_lo, l_hi) = widen(at(mid, c - 1));
                let (r_lo, r_hi) = widen(at(mid, c + 1));
                let (u_lo, u_hi) = widen(at(up, c));
                let (d_lo, d_hi) = widen(at(down, c));
                let lap = |ce, l, r, u, d| {
                    _mm_sub_epi16(
                        _mm_slli_epi16::<2>(ce),
                        _mm_add_epi16(_mm_add_epi16(l, r), _mm_add_epi16(u, d)),
                    )
                };
                (
                    lap(ce_lo, l_lo, r_lo, u_lo, d_lo),
                    lap(ce_hi, l_hi, r_hi, u_hi, d_hi),
                )
            }
        };
        // |l| ≤ 1 020: a 32-bit lane gains at most 4 × 1 020² a step and a row has at most 257
        // steps, well below 2³¹.
        let mut add = |(lo, hi): (__m128i, __m128i)| {
            s = _mm_add_epi32(
                s,
                _mm_add_epi32(_mm_madd_epi16(lo, ones), _mm_madd_epi16(hi, ones)),
            );
            s2 = _mm_add_epi32(
                s2,
                _mm_add_epi32(_mm_madd_epi16(lo, lo), _mm_madd_epi16(hi, hi)),
            );
        };
        let mut c = 1;
        while c + 17 <= w {
            add(lap16(c));
            c += 16;
        }
        // The last 1–15 interior columns: one more step ending at column w − 2, its lanes for
        // the columns already done set to zero.
        if c < w - 1 && w >= 18 {
            let left = w - 1 - c;
            // Lane j of the step at w − 17 is column w − 17 + j: keep j ≥ 16 − left.
            // SAFETY: left ≤ 15, so the 16 values from index left lie in the 32.
            let (m_lo, m_hi) = unsafe {
                let keep = TAIL_KEEP.as_ptr().add(left);
                (
                    _mm_loadu_si128(keep.cast()),
                    _mm_loadu_si128(keep.add(8).cast()),
                )
            };
            let (lo, hi) = lap16(w - 17);
            add((_mm_and_si128(lo, m_lo), _mm_and_si128(hi, m_hi)));
            c = w - 1;
        }
        // SAFETY: SSE2 only.
        unsafe { (hsum32_signed(s), hsum32(s2), c) }
    }

    /// `(Σ |a − b|, Σ a b, n)` over the first `16 × ⌊len / 16⌋` values of two planes.
    pub(super) fn compare(a: &[u8], b: &[u8]) -> (u64, u64, usize) {
        // SAFETY: SSE2 is part of every x86-64 CPU.
        unsafe { compare_sse2(a, b) }
    }

    /// [`compare`] compiled for SSE2.
    ///
    /// # Safety
    /// The CPU must have SSE2 (every x86-64 CPU does).
    #[target_feature(enable = "sse2")]
    unsafe fn compare_sse2(a: &[u8], b: &[u8]) -> (u64, u64, usize) {
        let steps = a.len().min(b.len()) / 16;
        let zero = _mm_setzero_si128();
        let (mut sad, mut sab) = (zero, 0u64);
        let mut step = 0;
        while step < steps {
            let end = (step + FLUSH).min(steps);
            let mut p = zero;
            for i in step..end {
                // SAFETY: i < steps, so bytes 16 i .. 16 i + 16 of both planes are in bounds.
                unsafe {
                    let x = _mm_loadu_si128(a.as_ptr().add(16 * i).cast());
                    let y = _mm_loadu_si128(b.as_ptr().add(16 * i).cast());
                    sad = _mm_add_epi64(sad, _mm_sad_epu8(x, y));
                    let ((x_lo, x_hi), (y_lo, y_hi)) = (widen(x), widen(y));
                    p = _mm_add_epi32(
                        p,
                        _mm_add_epi32(_mm_madd_epi16(x_lo, y_lo), _mm_madd_epi16(x_hi, y_hi)),
                    );
                }
            }
            // SAFETY: SSE2 only.
            sab += unsafe { hsum32(p) };
            step = end;
        }
        // SAFETY: SSE2 only.
        (unsafe { hsum64(sad) }, sab, steps * 16)
    }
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

/// The packed-pixel scalar implementation these metrics replaced, kept as the oracle: the
/// kernels (scalar and SIMD) must give bit-identical metrics.
#[cfg(test)]
mod reference {
    use super::*;

    struct Reference {
        width: usize,
        height: usize,
        luma: Vec<u8>,
        prev: Vec<u8>,
        prev_hist: [u32; HIST_BINS],
        prev_mean: f64,
        prev_std: f64,
        has_prev: bool,
        history: RepeatHistory,
    }

    impl Reference {
        fn new(width: u32, height: u32) -> Reference {
            assert!(
                width <= MAX_PLANE_WIDTH,
                "metric plane wider than {MAX_PLANE_WIDTH}"
            );
            let n = width as usize * height as usize;
            Reference {
                width: width as usize,
                height: height as usize,
                luma: vec![0; n],
                prev: vec![0; n],
                prev_hist: [0; HIST_BINS],
                prev_mean: 0.0,
                prev_std: 0.0,
                has_prev: false,
                history: RepeatHistory::default(),
            }
        }

        fn reset(&mut self) {
            self.has_prev = false;
            self.history.clear();
        }

        fn push_rgb(&mut self, frame: u64, pts_s: f64, rgb: &[u8]) -> FrameMetrics {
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
            let sharpness = ref_laplacian_variance(&self.luma, self.width, self.height);

            let (diff_mad, exact_repeat, hist_dist, struct_change) = if self.has_prev {
                let (mad, cross) = ref_compare(&self.luma, &self.prev, mean, self.prev_mean);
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
            let repeat_lag = self
                .history
                .lag(&self.luma, self.has_prev.then_some(self.prev.as_slice()));
            if self.has_prev {
                self.history.push(&self.prev);
            }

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
                repeat_lag,
                hist_dist,
                struct_change,
            }
        }
    }

    fn ref_laplacian_variance(y: &[u8], w: usize, h: usize) -> f64 {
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

    fn ref_compare(a: &[u8], b: &[u8], ma: f64, mb: f64) -> (f64, f64) {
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

    /// A plane of pseudo-random pixels (xorshift), with flat patches and extreme values mixed
    /// in, so that every counter and bin is exercised.
    fn noise(w: usize, h: usize, seed: u64) -> Vec<u8> {
        let mut x = seed | 1;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut v: Vec<u8> = (0..w * h * 3).map(|_| next() as u8).collect();
        for px in v.chunks_exact_mut(3) {
            match next() % 8 {
                0 => px.fill(0),
                1 => px.fill(255),
                2 => px.fill(128),
                _ => {}
            }
        }
        v
    }

    fn bits(m: &FrameMetrics) -> Vec<u64> {
        let f = |v: f32| v.to_bits() as u64;
        vec![
            m.frame,
            m.pts_s.to_bits(),
            f(m.mean),
            f(m.std),
            f(m.dark_frac),
            f(m.sat_frac),
            f(m.colour_spread),
            f(m.channel_std),
            f(m.sharpness),
            f(m.diff_mad),
            m.exact_repeat as u64,
            f(m.hist_dist),
            f(m.struct_change),
        ]
    }

    #[test]
    fn every_kernel_equals_the_packed_reference_bit_for_bit() {
        let sizes = [
            (1, 1),
            (2, 2),
            (3, 3),
            (5, 7),
            (17, 9),
            (18, 4),
            (34, 5),
            (40, 6),
            (64, 48),
            (96, 54),
            (96, 72),
            (MAX_PLANE_WIDTH as usize, 3),
            // more than one flush of the 32-bit sums, all-white frame included
            (MAX_PLANE_WIDTH as usize, 40),
        ];
        let levels: Vec<Kernels> = [
            Kernels::Scalar,
            Kernels::Sse2,
            Kernels::Ssse3,
            Kernels::Avx2,
        ]
        .into_iter()
        .filter(|&k| k <= Kernels::best())
        .collect();
        eprintln!("kernels tested: {levels:?}");
        for (k, (&(w, h), kernels)) in sizes
            .iter()
            .flat_map(|s| levels.iter().map(move |&l| (s, l)))
            .enumerate()
        {
            let mut new = MetricsComputer::new(w as u32, h as u32);
            new.kernels = kernels;
            let mut old = Reference::new(w as u32, h as u32);
            let frames = [
                noise(w, h, k as u64 + 1),
                noise(w, h, k as u64 + 1),
                vec![0; w * h * 3],
                vec![255; w * h * 3],
                noise(w, h, k as u64 + 100),
                noise(w, h, k as u64 + 200),
            ];
            for (i, f) in frames.iter().enumerate() {
                if i == 4 {
                    new.reset();
                    old.reset();
                }
                let t = i as f64 / 30.0;
                let (a, b) = (new.push_rgb(i as u64, t, f), old.push_rgb(i as u64, t, f));
                assert_eq!(
                    bits(&a),
                    bits(&b),
                    "{w}x{h} ({kernels:?}) frame {i}: {a:?} vs {b:?}"
                );
            }
        }
    }
}
