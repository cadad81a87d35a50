//! The card's PNG plots, drawn with plotters' bitmap backend into an RGB buffer and encoded with
//! `image`'s PNG encoder. No text is rendered (no fonts: a plot is the same bytes on every
//! machine); every plot's key — what each bar is, its colour, the gridline step — is in the
//! caption the Markdown writes under it. Values map linearly to pixels, rounded, so the same
//! numbers give the same pixels.

use image::ImageEncoder;
use plotters::coord::Shift;
use plotters::prelude::*;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawErr = String;

/// Colours of sources (in source order) and of stacked categories, with their names for the
/// captions (matplotlib's tab10).
pub(super) const PALETTE: [(u8, u8, u8, &str); 10] = [
    (0x1f, 0x77, 0xb4, "blue"),
    (0xff, 0x7f, 0x0e, "orange"),
    (0x2c, 0xa0, 0x2c, "green"),
    (0xd6, 0x27, 0x28, "red"),
    (0x94, 0x67, 0xbd, "purple"),
    (0x8c, 0x56, 0x4b, "brown"),
    (0xe3, 0x77, 0xc2, "pink"),
    (0x7f, 0x7f, 0x7f, "grey"),
    (0xbc, 0xbd, 0x22, "olive"),
    (0x17, 0xbe, 0xcf, "cyan"),
];

/// The colour of category `i` (the palette repeats past 10).
pub(super) fn colour(i: usize) -> RGBColor {
    let (r, g, b, _) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

/// The name of colour `i` for captions (`blue`, and `blue (2)` once the palette repeats).
pub(super) fn colour_name(i: usize) -> String {
    let name = PALETTE[i % PALETTE.len()].3;
    match i / PALETTE.len() {
        0 => name.to_string(),
        k => format!("{name} ({})", k + 1),
    }
}

/// `c` mixed with white: `t` = 0 is `c`, 1 is white.
fn tint(c: RGBColor, t: f64) -> RGBColor {
    let m = |v: u8| (f64::from(v) + (255.0 - f64::from(v)) * t).round() as u8;
    RGBColor(m(c.0), m(c.1), m(c.2))
}

const GRID: RGBColor = RGBColor(0xdd, 0xdd, 0xdd);
const AXIS: RGBColor = RGBColor(0x44, 0x44, 0x44);

fn err<E: std::fmt::Display>(e: E) -> DrawErr {
    e.to_string()
}

/// Draws with `f` on a white `w`×`h` canvas and returns the PNG bytes.
fn render(
    w: u32,
    h: u32,
    f: impl FnOnce(&Area<'_>) -> Result<(), DrawErr>,
) -> anyhow::Result<Vec<u8>> {
    let mut buf = vec![255u8; (w as usize) * (h as usize) * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        f(&root).map_err(|e| anyhow::anyhow!("drawing a plot: {e}"))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("drawing a plot: {e}"))?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png).write_image(
        &buf,
        w,
        h,
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(png)
}

fn rect(a: &Area<'_>, x0: i32, y0: i32, x1: i32, y1: i32, c: RGBColor) -> Result<(), DrawErr> {
    let (x0, x1) = (x0.min(x1), x0.max(x1));
    let (y0, y1) = (y0.min(y1), y0.max(y1));
    a.draw(&Rectangle::new([(x0, y0), (x1, y1)], c.filled()))
        .map_err(err)
}

fn line(
    a: &Area<'_>,
    from: (i32, i32),
    to: (i32, i32),
    c: RGBColor,
    width: u32,
) -> Result<(), DrawErr> {
    a.draw(&PathElement::new(vec![from, to], c.stroke_width(width)))
        .map_err(err)
}

/// A "nice" step (1, 2 or 5 × 10^k) giving about `n` intervals over `range`.
pub(super) fn nice_step(range: f64, n: f64) -> f64 {
    if !(range.is_finite() && range > 0.0) {
        return 1.0;
    }
    let raw = range / n;
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    k * p
}

/// The plot rectangle and a linear value → pixel map for y.
struct Frame {
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
    lo: f64,
    hi: f64,
}

impl Frame {
    fn new(w: u32, h: u32, lo: f64, hi: f64) -> Frame {
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo - 1.0, lo + 1.0)
        };
        Frame {
            x0: 30,
            x1: w as i32 - 15,
            y0: 15,
            y1: h as i32 - 20,
            lo,
            hi,
        }
    }
    fn y(&self, v: f64) -> i32 {
        let t = (v - self.lo) / (self.hi - self.lo);
        (f64::from(self.y1) - t * f64::from(self.y1 - self.y0)).round() as i32
    }
    /// Horizontal gridlines every `step`, the zero line and the y axis.
    fn grid(&self, a: &Area<'_>, step: f64) -> Result<(), DrawErr> {
        let mut k = (self.lo / step).ceil() as i64;
        while (k as f64) * step <= self.hi + 1e-12 {
            let y = self.y(k as f64 * step);
            line(a, (self.x0, y), (self.x1, y), GRID, 1)?;
            k += 1;
        }
        if self.lo <= 0.0 && self.hi >= 0.0 {
            let y = self.y(0.0);
            line(a, (self.x0, y), (self.x1, y), AXIS, 1)?;
        }
        line(a, (self.x0, self.y0), (self.x0, self.y1), AXIS, 1)
    }
    /// Left and right pixel of slot `i` of `n` equal slots, with `gap` (fraction) between.
    fn slot(&self, i: usize, n: usize, gap: f64) -> (i32, i32) {
        let w = f64::from(self.x1 - self.x0 - 10) / n.max(1) as f64;
        let l = f64::from(self.x0 + 10) + w * i as f64;
        (
            (l + w * gap / 2.0).round() as i32,
            (l + w * (1.0 - gap / 2.0)).round() as i32 - 1,
        )
    }
}

/// Two 100 % stacked horizontal bars, top the frame shares, bottom the window shares, one
/// segment per source in source order and colour.
pub(super) fn shares(frame_pct: &[f64], window_pct: &[f64]) -> anyhow::Result<Vec<u8>> {
    let (w, h) = (800u32, 160u32);
    render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        for (row, pcts) in [frame_pct, window_pct].iter().enumerate() {
            let total: f64 = pcts.iter().sum::<f64>().max(1e-12);
            let (y0, y1) = (20 + row as i32 * 70, 70 + row as i32 * 70);
            let (x0, x1) = (20f64, f64::from(w) - 20.0);
            let mut acc = 0.0;
            for (i, p) in pcts.iter().enumerate() {
                let l = (x0 + (x1 - x0) * acc / total).round() as i32;
                acc += p;
                let r = (x0 + (x1 - x0) * acc / total).round() as i32;
                if r > l {
                    rect(a, l, y0, r, y1, colour(i))?;
                }
            }
            // Quarter ticks.
            for q in 0..=4 {
                let x = (x0 + (x1 - x0) * f64::from(q) / 4.0).round() as i32;
                line(a, (x, y1), (x, y1 + 6), AXIS, 1)?;
            }
        }
        Ok(())
    })
}

/// Grouped bars per source: raw, curated and sampled hours (light, medium, full shade of the
/// source's colour). Returns the PNG and the gridline step in hours.
pub(super) fn hours(rows: &[[f64; 3]]) -> anyhow::Result<(Vec<u8>, f64)> {
    let (w, h) = (800u32, 360u32);
    let max = rows
        .iter()
        .flat_map(|r| r.iter().copied())
        .fold(0.0f64, f64::max);
    let step = nice_step(max, 5.0);
    let fr = Frame::new(w, h, 0.0, (max / step).ceil().max(1.0) * step);
    let png = render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        fr.grid(a, step)?;
        for (i, r) in rows.iter().enumerate() {
            let (l, rr) = fr.slot(i, rows.len(), 0.3);
            let bw = (rr - l + 1) / 3;
            for (k, (v, t)) in r.iter().zip([0.65, 0.35, 0.0]).enumerate() {
                let x = l + k as i32 * bw;
                if *v > 0.0 {
                    rect(a, x, fr.y(*v), x + bw - 2, fr.y(0.0), tint(colour(i), t))?;
                }
            }
        }
        Ok(())
    })?;
    Ok((png, step))
}

/// One stacked bar per category (a removal reason), its segments the sources in source order
/// and colour. `values[c][s]` is category `c`'s value for source `s`. Returns the PNG and the
/// gridline step.
pub(super) fn stacked(values: &[Vec<f64>]) -> anyhow::Result<(Vec<u8>, f64)> {
    let (w, h) = (800u32, 360u32);
    let max = values
        .iter()
        .map(|v| v.iter().sum::<f64>())
        .fold(0.0f64, f64::max);
    let step = nice_step(max, 5.0);
    let fr = Frame::new(w, h, 0.0, (max / step).ceil().max(1.0) * step);
    let png = render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        fr.grid(a, step)?;
        for (c, v) in values.iter().enumerate() {
            let (l, r) = fr.slot(c, values.len(), 0.3);
            let mut acc = 0.0;
            for (s, x) in v.iter().enumerate() {
                if *x <= 0.0 {
                    continue;
                }
                let (top, bottom) = (fr.y(acc + x), fr.y(acc));
                acc += x;
                rect(a, l, top, r, bottom, colour(s))?;
            }
        }
        Ok(())
    })?;
    Ok((png, step))
}

/// One slot's distribution: min, q01, mean, q99, max.
#[derive(Debug, Clone, Copy)]
pub(super) struct SlotDist {
    /// Minimum.
    pub(super) min: f64,
    /// 1st percentile.
    pub(super) q01: f64,
    /// Mean.
    pub(super) mean: f64,
    /// 99th percentile.
    pub(super) q99: f64,
    /// Maximum.
    pub(super) max: f64,
}

/// Per slot, left to right: a thin grey line from min to max, a box from q01 to q99 in `c`, a
/// black tick at the mean. Returns the PNG, the y range drawn and the gridline step.
pub(super) fn slots(dists: &[SlotDist], c: usize) -> anyhow::Result<(Vec<u8>, (f64, f64), f64)> {
    let (w, h) = (800u32, 300u32);
    let lo = dists.iter().map(|d| d.min).fold(0.0f64, f64::min);
    let hi = dists.iter().map(|d| d.max).fold(0.0f64, f64::max);
    let step = nice_step(hi - lo, 6.0);
    let (lo, hi) = ((lo / step).floor() * step, (hi / step).ceil() * step);
    let fr = Frame::new(w, h, lo, hi);
    let png = render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        fr.grid(a, step)?;
        for (i, d) in dists.iter().enumerate() {
            let (l, r) = fr.slot(i, dists.len(), 0.25);
            let mid = (l + r) / 2;
            line(
                a,
                (mid, fr.y(d.min)),
                (mid, fr.y(d.max)),
                RGBColor(0x99, 0x99, 0x99),
                1,
            )?;
            let (top, bottom) = (fr.y(d.q99), fr.y(d.q01));
            rect(a, l, top, r, bottom.max(top + 1), colour(c))?;
            let y = fr.y(d.mean);
            rect(a, l, y - 1, r, y + 1, BLACK)?;
        }
        Ok(())
    })?;
    Ok((png, (lo, hi), step))
}

/// Histograms in rows, one per series (a source, in source order and colour), over the same
/// bins; each row is scaled to its own largest bin. Returns the PNG.
pub(super) fn histograms(counts: &[Vec<u64>]) -> anyhow::Result<Vec<u8>> {
    let rows = counts.len().max(1);
    let row_h = 70u32;
    let (w, h) = (800u32, 20 + row_h * rows as u32);
    render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        for (s, bins) in counts.iter().enumerate() {
            let top = 10 + s as i32 * row_h as i32;
            let base = top + row_h as i32 - 12;
            let max = bins.iter().copied().max().unwrap_or(0).max(1) as f64;
            let n = bins.len().max(1);
            let (x0, x1) = (30f64, f64::from(w) - 15.0);
            let bw = (x1 - x0) / n as f64;
            line(a, (x0 as i32, base), (x1 as i32, base), AXIS, 1)?;
            for (b, &k) in bins.iter().enumerate() {
                if k == 0 {
                    continue;
                }
                let l = (x0 + bw * b as f64).round() as i32;
                let r = (x0 + bw * (b + 1) as f64).round() as i32 - 1;
                let y = base - ((k as f64 / max) * f64::from(row_h - 20)).round() as i32;
                rect(a, l, y, r.max(l), base, colour(s))?;
            }
        }
        Ok(())
    })
}

/// A view of a layout: the role's colour index and its rectangle (x, y, w, h).
pub(super) type View = (usize, [u32; 4]);

/// The canvas layouts side by side at half scale: each layout's views filled with their role's
/// colour (head, left wrist, right wrist: palette 0, 1, 2), the rest black.
pub(super) fn layouts(width: u32, height: u32, layouts: &[Vec<View>]) -> anyhow::Result<Vec<u8>> {
    let (sw, sh) = (width / 2, height / 2);
    let n = layouts.len().max(1) as u32;
    let (w, h) = (20 + n * (sw + 20), sh + 40);
    render(w, h, |a| {
        a.fill(&WHITE).map_err(err)?;
        for (i, views) in layouts.iter().enumerate() {
            let ox = 20 + i as i32 * (sw as i32 + 20);
            let oy = 20;
            rect(a, ox, oy, ox + sw as i32 - 1, oy + sh as i32 - 1, BLACK)?;
            for (role, [x, y, vw, vh]) in views {
                let (x, y) = (ox + (*x / 2) as i32, oy + (*y / 2) as i32);
                let (x1, y1) = (x + (*vw / 2) as i32 - 1, y + (*vh / 2) as i32 - 1);
                rect(a, x, y, x1, y1, colour(*role))?;
                // A white outline separates adjacent views.
                a.draw(&Rectangle::new([(x, y), (x1, y1)], WHITE.stroke_width(1)))
                    .map_err(err)?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_deterministic_pngs() {
        let a = hours(&[[3.0, 2.0, 1.0], [1.0, 0.5, 0.25]]).unwrap();
        let b = hours(&[[3.0, 2.0, 1.0], [1.0, 0.5, 0.25]]).unwrap();
        assert_eq!(a.0, b.0);
        assert_eq!(&a.0[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(a.1, 1.0);
        let img = image::load_from_memory(&a.0).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (800, 360));
        // Something besides white was drawn.
        assert!(img.pixels().any(|p| p.0 != [255, 255, 255]));
        let d = SlotDist {
            min: -1.0,
            q01: -0.9,
            mean: 0.1,
            q99: 0.8,
            max: 1.0,
        };
        let (p, range, step) = slots(&[d, d], 0).unwrap();
        assert_eq!(&p[..4], b"\x89PNG");
        assert_eq!((range, step), ((-1.0, 1.0), 0.5));
    }

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(10.0, 5.0), 2.0);
        assert_eq!(nice_step(0.03, 5.0), 0.01);
        assert_eq!(nice_step(7.0, 5.0), 2.0);
        assert_eq!(nice_step(0.0, 5.0), 1.0);
    }
}
