//! The picture rules of SPEC §4 as named, configurable units.
//!
//! Contract of every rule ([`VisionRule`]): it reads the metric rows of **one episode of one
//! camera** (`frames[0]` is the episode's first frame; its difference metrics compare with
//! whatever preceded it in the file and are never used) and returns half-open frame intervals
//! `[start, end)` on that episode's native frame grid, sorted and disjoint, that its reason
//! ([`VisionRule::reason`]) removes. A rule never fails: missing metrics (`NaN`) simply do not
//! fire. [`VisionRules`] runs them all and gives each frame at most one reason, by precedence.
//!
//! Defaults follow the reference thresholds of docs/sample-data.md; where the measured
//! decoded pictures needed a second criterion it is said at the field.

use serde::{Deserialize, Serialize};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::FrameRange;

use super::decode::DecodeFailure;
use super::metrics::FrameMetrics;

/// One picture rule.
pub trait VisionRule {
    /// The SPEC name (`FrozenFrames`).
    fn name(&self) -> &'static str;
    /// The reason its removals carry.
    fn reason(&self) -> Reason;
    /// The intervals to remove, episode-local, sorted and disjoint (see the module contract).
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange>;
}

/// Sorted disjoint runs of consecutive `true` flags at least `min_run` long.
fn runs(flags: &[bool], min_run: usize) -> Vec<FrameRange> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < flags.len() {
        if !flags[i] {
            i += 1;
            continue;
        }
        let s = i;
        while i < flags.len() && flags[i] {
            i += 1;
        }
        if i - s >= min_run.max(1) {
            out.push(FrameRange {
                start: s as u64,
                end: i as u64,
            });
        }
    }
    out
}

fn per_frame(
    frames: &[FrameMetrics],
    min_run: usize,
    f: impl Fn(&FrameMetrics) -> bool,
) -> Vec<FrameRange> {
    runs(&frames.iter().map(f).collect::<Vec<_>>(), min_run)
}

/// A difference metric of frame `i` of an episode (`NaN` for the first frame).
fn diff(frames: &[FrameMetrics], i: usize, f: impl Fn(&FrameMetrics) -> f32) -> f32 {
    if i == 0 { f32::NAN } else { f(&frames[i]) }
}

macro_rules! config {
    ($(#[$m:meta])* $name:ident { $($(#[$fm:meta])* $field:ident : $ty:ty = $default:expr),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name { $($(#[$fm])* pub $field: $ty),* }
        impl Default for $name {
            fn default() -> Self { $name { $($field: $default),* } }
        }
    };
}

config! {
    /// `BlackFrames`: mean luma below `max_mean`.
    BlackFrames {
        /// Reference: 16. The planted case is mean 6; the dim near miss ≈ 70.
        max_mean: f32 = 16.0,
        /// Shortest run removed.
        min_run: usize = 1,
    }
}
config! {
    /// `WhiteFrames`: mean luma above `min_mean` with little texture.
    WhiteFrames {
        /// Reference: 240 (the planted flash is 252).
        min_mean: f32 = 240.0,
        /// Luma standard deviation below this ("low spread").
        max_std: f32 = 12.0,
        /// Shortest run removed.
        min_run: usize = 1,
    }
}
config! {
    /// `SolidColorFrames`: one colour over the frame (black and white take precedence).
    SolidColorFrames {
        /// Luma standard deviation below this (reference: 4).
        max_std: f32 = 4.0,
        /// Every RGB channel's standard deviation below this.
        max_channel_std: f32 = 6.0,
        /// Shortest run removed.
        min_run: usize = 1,
    }
}
config! {
    /// `OverExposure`: many saturated pixels, or a mean far above a normal exposure.
    OverExposure {
        /// Reference: more than 40 % of pixels above luma 235.
        min_sat_frac: f32 = 0.4,
        /// Or a mean luma above this. Added because gain 2.4 on the sample's mid-grey scenes
        /// saturates only ≈ 5 % of pixels (mean ≈ 211); the 1.25 near miss has mean ≈ 131.
        min_mean: f32 = 190.0,
        /// Shortest run removed.
        min_run: usize = 3,
    }
}
config! {
    /// `UnderExposure`: most pixels dark, or a mean far below a normal exposure (black frames
    /// take precedence).
    UnderExposure {
        /// Reference: more than 60 % of pixels below luma 25.
        min_dark_frac: f32 = 0.6,
        /// Or a mean luma below this. Added because gain 0.22 on the sample's scenes leaves
        /// only ≈ 2 % of pixels below 25 (mean ≈ 27); the 0.55 near miss has mean ≈ 70.
        max_mean: f32 = 40.0,
        /// Shortest run removed.
        min_run: usize = 3,
    }
}
config! {
    /// `ExposureFlicker`: mean luma alternating up and down frame after frame.
    ExposureFlicker {
        /// Relative mean-luma change per frame counted as a swing (reference 15 %).
        min_rel_swing: f32 = 0.15,
        /// Consecutive alternating swings needed (a single step is an exposure change, not flicker).
        min_alternations: usize = 4,
    }
}
config! {
    /// `BlurredFrames`: contrast-normalised sharpness (Laplacian variance / luma variance) far
    /// below the episode's median.
    BlurredFrames {
        /// Fraction of the episode's median. The reference is a third, but on the sample's DROID
        /// head camera a 1-px box blur (the near miss) already measures 0.28–0.37 of the median
        /// (raw Laplacian variance 0.21–0.30) while the 3-px blur measures 0.13–0.16; 0.2 sits
        /// between them (geometric middle).
        max_ratio: f32 = 0.2,
        /// Frames flatter than this luma std are ignored (and left out of the median); a 3-px
        /// blur of a low-contrast scene has std ≈ 4.
        min_std: f32 = 1.5,
        /// Shortest run removed.
        min_run: usize = 3,
    }
}
config! {
    /// `FrozenFrames`: a run of frames at the encoder's noise floor. A core run of at least
    /// `min_run` frames with a difference ≤ `core_max_mad` (grey levels, on the metric plane) is
    /// extended over neighbours ≤ `extend_max_mad` (hysteresis: the encoder refines a frozen
    /// picture for a few frames), cores at most `max_bridge` frames apart are joined (a key frame
    /// re-encodes the frozen picture), and the run's first picture (the one repeated) is included.
    ///
    /// Limitation: after encoding, a fixed camera looking at a still scene decodes like a frozen
    /// one (the encoder drops the sensor noise; AgiBot's idle spans and mid-episode pause in the
    /// sample measure 0.000–0.005 over 8+ frames). On robot sources a frozen run is evidence for
    /// the signal level's cross-check (static state: idle, not a defect; moving state: frozen
    /// camera), not a removal on its own.
    FrozenFrames {
        /// Noise floor (grey levels per frame). Measured on the sample: frozen runs decode at
        /// ≤ 0.013; slow real motion dips to 0.02 for a frame or two, and slow egocentric head
        /// motion under x264 (CRF 23, one key frame per second) for up to 8 frames in a row
        /// (the medium sample's clean EgoDex episodes: 8, 5, 4) — see `min_exact_fraction`.
        core_max_mad: f32 = 0.02,
        /// Shortest core run (reference: 8 frames).
        min_run: usize = 8,
        /// Fraction of a core's frames that must be bit-exact repeats of one of the
        /// `max_repeat_lag` frames before them. A frozen camera repeats its input, and encoders
        /// code a repeated picture as skipped blocks that decode bit-exact, though under lossy
        /// settings rarely as a repeat of the frame just before: SVT-AV1 at GOP 2 (LeRobot's
        /// setting) makes every other frame a key frame, so frame i equals frame i − 2, and
        /// x264's B-frames put the repeats two or four frames apart. Measured
        /// (docs/research/frozen-under-lossy-codecs.md): repeats of the previous frame are 0–1 %
        /// of a planted freeze under x264 CRF 23/28 (preset medium) and 0 % under SVT-AV1,
        /// repeats within 4 frames 38–99 %; moving content 0 %, still cameras with sensor noise
        /// ≤ 14 %. Slow real motion at the noise floor never repeats exactly (the 8-frame run of
        /// clean egocentric footage above has no repeat).
        min_exact_fraction: f32 = 0.25,
        /// How far back (frames, 1 ..= 4) a repeat counts for `min_exact_fraction`.
        max_repeat_lag: u8 = 4,
        /// Hysteresis threshold for extending a core.
        extend_max_mad: f32 = 0.1,
        /// Largest gap of key-frame refreshes joined inside a run.
        max_bridge: usize = 2,
    }
}
config! {
    /// `DuplicateFrames`: repeats of the predecessor recurring with a fixed period (frame
    /// duplication by a rate conversion); isolated repeats are left alone, since encoders emit
    /// them on still content. A frame repeats its predecessor when it is a bit-exact repeat, or
    /// when it is a *dip* in moving content: its difference is at most `max_dip_ratio` of the
    /// median difference of the `dip_window` frames on each side, that median is above
    /// `min_moving_mad`, and both its neighbours are at least `min_neighbour_ratio` of it (a
    /// repeat is one frame; a slow or pausing camera dips for several frames in a row).
    /// Through a lossy codec a repeated picture rarely decodes bit-exact (x264 codes it as a P
    /// or B frame that refines the previous picture), but its difference holds only that
    /// refinement while the frames around it carry the motion and the sensor noise. Around a
    /// key frame the repeats are coded afresh or smeared over their neighbours, so up to four
    /// repeats in a row may be missing from a periodic group; repeats two frames apart are a
    /// GOP-2 stream's alternation and are left out.
    DuplicateFrames {
        /// Repeats needed in one periodic group.
        min_repeats: usize = 4,
        /// Shortest period (2 is the inter-frame pattern of a GOP-2 stream).
        min_period: usize = 3,
        /// Longest period.
        max_period: usize = 8,
        /// A dip's difference, as a fraction of the median difference around it. Measured on
        /// the sample's AgiBot head camera (x264 CRF 23, preset veryfast, one key frame a
        /// second; every 3rd frame repeated): repeats away from key frames 0.12–0.35 of their
        /// surroundings; the frames after them 0.38–0.5, but those fail the neighbour test.
        max_dip_ratio: f32 = 0.4,
        /// Both neighbours of a dip are at least this fraction of the median around it. The
        /// clean egocentric footage's slow head motion under x264 has runs of 2–8 frames at
        /// 0.01–0.05 amid 0.3–0.5 (pauses, not repeats): this keeps them out.
        min_neighbour_ratio: f32 = 0.5,
        /// Frames on each side whose median difference a dip is measured against (at an
        /// episode's edge, one side's worth is enough).
        dip_window: usize = 4,
        /// That median must be above this (grey levels): moving content, not a still scene
        /// whose differences sit at the noise floor (`FrozenFrames`' `extend_max_mad`).
        min_moving_mad: f32 = 0.1,
    }
}
config! {
    /// `AbruptJump`: a large structural change at one frame whose neighbours change little
    /// (fast continuous motion changes every frame; a jump only one).
    AbruptJump {
        /// `struct_change` (1 − NCC) at the jump. Measured: jump 0.94, fast pan ≤ 0.33.
        min_change: f32 = 0.5,
        /// Largest `struct_change` of the neighbours.
        max_neighbour: f32 = 0.15,
        /// Neighbours looked at on each side.
        window: usize = 3,
    }
}

impl VisionRule for BlackFrames {
    fn name(&self) -> &'static str {
        "BlackFrames"
    }
    fn reason(&self) -> Reason {
        Reason::BlackFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        per_frame(frames, self.min_run, |f| f.mean < self.max_mean)
    }
}

impl VisionRule for WhiteFrames {
    fn name(&self) -> &'static str {
        "WhiteFrames"
    }
    fn reason(&self) -> Reason {
        Reason::WhiteFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        per_frame(frames, self.min_run, |f| {
            f.mean > self.min_mean && f.std < self.max_std
        })
    }
}

impl VisionRule for SolidColorFrames {
    fn name(&self) -> &'static str {
        "SolidColorFrames"
    }
    fn reason(&self) -> Reason {
        Reason::SolidColorFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        per_frame(frames, self.min_run, |f| {
            f.std < self.max_std && f.channel_std < self.max_channel_std
        })
    }
}

impl VisionRule for OverExposure {
    fn name(&self) -> &'static str {
        "OverExposure"
    }
    fn reason(&self) -> Reason {
        Reason::OverExposure
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        per_frame(frames, self.min_run, |f| {
            f.sat_frac > self.min_sat_frac || f.mean > self.min_mean
        })
    }
}

impl VisionRule for UnderExposure {
    fn name(&self) -> &'static str {
        "UnderExposure"
    }
    fn reason(&self) -> Reason {
        Reason::UnderExposure
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        per_frame(frames, self.min_run, |f| {
            f.dark_frac > self.min_dark_frac || f.mean < self.max_mean
        })
    }
}

impl VisionRule for ExposureFlicker {
    fn name(&self) -> &'static str {
        "ExposureFlicker"
    }
    fn reason(&self) -> Reason {
        Reason::ExposureFlicker
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        // swing[i]: sign of a relative mean change from frame i−1 to i beyond the threshold.
        let swing: Vec<i8> = (0..frames.len())
            .map(|i| {
                if i == 0 {
                    return 0;
                }
                let (a, b) = (frames[i - 1].mean, frames[i].mean);
                let rel = (b - a) / a.max(1.0);
                if rel > self.min_rel_swing {
                    1
                } else if rel < -self.min_rel_swing {
                    -1
                } else {
                    0
                }
            })
            .collect();
        // Frame i flickers when it differs from both neighbours the same way.
        let flicker: Vec<bool> = (0..frames.len())
            .map(|i| i + 1 < frames.len() && swing[i] != 0 && swing[i + 1] == -swing[i])
            .collect();
        runs(&flicker, self.min_alternations.saturating_sub(1).max(1))
            .into_iter()
            .map(|r| FrameRange {
                // The frame before the first flickering one is the first of the span.
                start: r.start.saturating_sub(1),
                end: r.end,
            })
            .collect()
    }
}

impl BlurredFrames {
    /// Contrast-normalised sharpness: Laplacian variance over luma variance, so that a dimmer or
    /// brighter picture (gain g scales both by g²) is not taken for a blurred one.
    fn normalised(f: &FrameMetrics) -> f32 {
        f.sharpness / (f.std * f.std).max(1.0)
    }
}

impl VisionRule for BlurredFrames {
    fn name(&self) -> &'static str {
        "BlurredFrames"
    }
    fn reason(&self) -> Reason {
        Reason::BlurredFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        let mut s: Vec<f32> = frames
            .iter()
            .filter(|f| f.std >= self.min_std)
            .map(Self::normalised)
            .collect();
        if s.is_empty() {
            return Vec::new();
        }
        s.sort_by(f32::total_cmp);
        let limit = s[s.len() / 2] * self.max_ratio;
        per_frame(frames, self.min_run, |f| {
            f.std >= self.min_std && Self::normalised(f) < limit
        })
    }
}

impl VisionRule for FrozenFrames {
    fn name(&self) -> &'static str {
        "FrozenFrames"
    }
    fn reason(&self) -> Reason {
        Reason::FrozenFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        let n = frames.len();
        let mad: Vec<f32> = (0..n).map(|i| diff(frames, i, |f| f.diff_mad)).collect();
        let core: Vec<FrameRange> = runs(
            &mad.iter()
                .map(|&d| d <= self.core_max_mad)
                .collect::<Vec<_>>(),
            self.min_run,
        )
        .into_iter()
        .filter(|r| {
            let lag = self.max_repeat_lag.min(super::metrics::MAX_REPEAT_LAG);
            let exact = (r.start..r.end)
                .filter(|&i| (1..=lag).contains(&frames[i as usize].repeat_lag))
                .count();
            exact as f32 >= self.min_exact_fraction * r.len() as f32
        })
        .collect();
        // Join cores separated by a short refresh.
        let mut joined: Vec<FrameRange> = Vec::new();
        for r in core {
            match joined.last_mut() {
                Some(last) if r.start - last.end <= self.max_bridge as u64 => last.end = r.end,
                _ => joined.push(r),
            }
        }
        let mut out: Vec<FrameRange> = Vec::new();
        for r in joined {
            let (mut s, mut e) = (r.start as usize, r.end as usize);
            while s > 1 && mad[s - 1] <= self.extend_max_mad {
                s -= 1;
            }
            while e < n && mad[e] <= self.extend_max_mad {
                e += 1;
            }
            // Frame s repeats frame s − 1: that picture is frozen too.
            let s = s.saturating_sub(1) as u64;
            match out.last_mut() {
                Some(last) if s <= last.end => last.end = last.end.max(e as u64),
                _ => out.push(FrameRange {
                    start: s,
                    end: e as u64,
                }),
            }
        }
        out
    }
}

impl DuplicateFrames {
    /// Whether frame `i` (≥ 1) repeats frame `i − 1`: bit-exact, or as a dip in moving content
    /// (see the rule).
    fn repeats_predecessor(&self, frames: &[FrameMetrics], i: usize) -> bool {
        if frames[i].exact_repeat {
            return true;
        }
        let at = frames[i].diff_mad;
        // Frame 0's difference compares with whatever preceded it in the file.
        let lo = i.saturating_sub(self.dip_window).max(1);
        let hi = (i + self.dip_window + 1).min(frames.len());
        let mut around: Vec<f32> = (lo..hi)
            .filter(|&j| j != i)
            .map(|j| frames[j].diff_mad)
            .filter(|d| d.is_finite())
            .collect();
        if i == 0 || !at.is_finite() || around.len() < self.dip_window.max(1) {
            return false;
        }
        around.sort_by(f32::total_cmp);
        let k = around.len();
        let median = 0.5 * (around[(k - 1) / 2] + around[k / 2]);
        // A neighbour outside the episode (or frame 0's meaningless difference) does not
        // count against the dip.
        let neighbour_high = |j: usize| {
            j == 0 || j >= frames.len() || frames[j].diff_mad >= self.min_neighbour_ratio * median
        };
        median > self.min_moving_mad
            && at <= self.max_dip_ratio * median
            && neighbour_high(i - 1)
            && neighbour_high(i + 1)
    }

    /// The periodic group of `reps` starting at `g` with period `p`: the index of its last
    /// repeat and the repeats it holds. Gaps of up to five periods (four repeats missing)
    /// go on.
    fn group(reps: &[usize], g: usize, p: usize) -> (usize, usize) {
        let mut e = g;
        while e + 1 < reps.len() {
            let gap = reps[e + 1] - reps[e];
            if !gap.is_multiple_of(p) || gap > 5 * p {
                break;
            }
            e += 1;
        }
        (e, e + 1 - g)
    }
}

impl VisionRule for DuplicateFrames {
    fn name(&self) -> &'static str {
        "DuplicateFrames"
    }
    fn reason(&self) -> Reason {
        Reason::DuplicateFrames
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        let all: Vec<usize> = (1..frames.len())
            .filter(|&i| self.repeats_predecessor(frames, i))
            .collect();
        // A repeat two frames from another is the inter-frame pattern of a GOP-2 stream (every
        // other frame a key frame: still content skip-coded at every other frame, moving
        // content alternating between key-frame and inter-frame differences), not a
        // duplication, whose period is at least `min_period` ≥ 3.
        let has = |j: usize| all.binary_search(&j).is_ok();
        let reps: Vec<usize> = all
            .iter()
            .copied()
            .filter(|&i| !(has(i + 2) || i >= 2 && has(i - 2)))
            .collect();
        let mut out: Vec<FrameRange> = Vec::new();
        let mut g = 0;
        while g < reps.len() {
            // The period that explains the most repeats from here (ties: the shortest); a
            // group must hold at least half of the slots it spans, so that a sparse scatter
            // of dips is not read as a pattern.
            let best = (self.min_period.max(1)..=self.max_period)
                .map(|p| (p, Self::group(&reps, g, p)))
                .filter(|&(p, (e, n))| {
                    let slots = (reps[e] - reps[g]) / p + 1;
                    n >= self.min_repeats && 2 * n >= slots
                })
                .max_by_key(|&(p, (_, n))| (n, std::cmp::Reverse(p)));
            match best {
                Some((p, (e, _))) => {
                    let start = (reps[g] + 1).saturating_sub(p) as u64;
                    let end = (reps[e] + p).min(frames.len()) as u64;
                    match out.last_mut() {
                        Some(last) if start <= last.end => last.end = last.end.max(end),
                        _ => out.push(FrameRange { start, end }),
                    }
                    g = e + 1;
                }
                None => g += 1,
            }
        }
        out
    }
}

impl VisionRule for AbruptJump {
    fn name(&self) -> &'static str {
        "AbruptJump"
    }
    fn reason(&self) -> Reason {
        Reason::AbruptJump
    }
    fn detect(&self, frames: &[FrameMetrics]) -> Vec<FrameRange> {
        let n = frames.len();
        let sc: Vec<f32> = (0..n)
            .map(|i| diff(frames, i, |f| f.struct_change))
            .collect();
        let mut flags = vec![false; n];
        for i in 1..n {
            if sc[i].is_nan() || sc[i] < self.min_change {
                continue;
            }
            let lo = i.saturating_sub(self.window).max(1);
            let hi = (i + self.window + 1).min(n);
            let calm = (lo..hi)
                .filter(|&j| j != i)
                .all(|j| sc[j].is_nan() || sc[j] <= self.max_neighbour);
            flags[i] = calm;
        }
        runs(&flags, 1)
    }
}

/// How well a camera's pictures can tell a still scene from slow motion: the 10th percentile
/// of its per-frame difference over the 90th, both of the two-frame maximum
/// `max(diff_mad[i], diff_mad[i − 1])` (which a GOP-2 stream's alternation does not break).
/// Near 0, the camera's stillest frames are far quieter than its moving ones; near 1, its
/// stillest frames differ as much as any (the codec or the sensor noise dominates: a picture
/// of a small arm under LeRobot's GOP 2 / CRF 30, a JPEG camera that keeps its noise).
/// Measured on the sample: 0.01–0.26 for the long-GOP x264 streams (AgiBot, EgoDex),
/// 0.47–0.88 for the GOP-2 CRF-30 and JPEG ones. `None` with fewer than 8 differences.
pub fn still_contrast(frames: &[FrameMetrics]) -> Option<f32> {
    let mut m2: Vec<f32> = (2..frames.len())
        .map(|i| frames[i].diff_mad.max(frames[i - 1].diff_mad))
        .filter(|d| d.is_finite())
        .collect();
    if m2.len() < 8 {
        return None;
    }
    m2.sort_by(f32::total_cmp);
    let q = |p: f32| m2[((m2.len() - 1) as f32 * p).round() as usize];
    let (p10, p90) = (q(0.1), q(0.9));
    Some(if p90 > 0.0 { p10 / p90 } else { 0.0 })
}

/// The visually-static test of one camera of one episode: `frozen` without its exact-repeat
/// test (a still scene is not a frozen camera: the encoder codes no skip) and with the
/// camera's own noise floor. A high-quality encode keeps a still camera's sensor noise, several
/// times `frozen`'s fixed floor and far below moving content, so the core threshold is
/// `1.5 ×` the camera's 10th-percentile difference in the episode (its stillest frames are its
/// noise) and the extension threshold `3 ×` it, each at least `frozen`'s own and at most half
/// the 90th percentile (moving content), so that a camera that never stands still cannot call
/// its slowest motion static. On the lossy sample streams the floor is below `frozen`'s and
/// nothing changes.
pub fn still_rule(frozen: &FrozenFrames, frames: &[FrameMetrics]) -> FrozenFrames {
    let mut d: Vec<f32> = frames
        .iter()
        .skip(1)
        .map(|f| f.diff_mad)
        .filter(|d| d.is_finite())
        .collect();
    let mut rule = FrozenFrames {
        min_exact_fraction: 0.0,
        ..frozen.clone()
    };
    if d.len() < 8 {
        return rule;
    }
    d.sort_by(f32::total_cmp);
    let q = |p: f32| d[((d.len() - 1) as f32 * p).round() as usize];
    let (p10, p90) = (q(0.1), q(0.9));
    let cap = 0.5 * p90;
    rule.core_max_mad = frozen.core_max_mad.max((1.5 * p10).min(cap));
    rule.extend_max_mad = frozen.extend_max_mad.max((3.0 * p10).min(cap));
    rule
}

/// `UndecodableVideo`: decoding failed at a frame; everything from there on is lost.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UndecodableVideo {}

impl UndecodableVideo {
    /// The lost interval of an episode `[offset, offset + expected)` of its file, when decoding
    /// failed before the episode's end.
    pub fn detect(
        &self,
        failure: Option<&DecodeFailure>,
        offset: u64,
        expected: u64,
    ) -> Option<FrameRange> {
        let f = failure?;
        (f.frame < offset + expected).then(|| FrameRange {
            start: f.frame.saturating_sub(offset),
            end: expected,
        })
    }
}

/// Every picture rule's configuration (`[vision]` of the curate config), and which camera
/// roles count for an episode's removal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionRulesConfig {
    /// Camera roles whose findings remove frames (default: the head camera only).
    pub roles: Vec<String>,
    /// `UndecodableVideo`.
    pub undecodable: UndecodableVideo,
    /// `BlackFrames`.
    pub black: BlackFrames,
    /// `WhiteFrames`.
    pub white: WhiteFrames,
    /// `SolidColorFrames`.
    pub solid: SolidColorFrames,
    /// `OverExposure`.
    pub over_exposure: OverExposure,
    /// `UnderExposure`.
    pub under_exposure: UnderExposure,
    /// `FrozenFrames`.
    pub frozen: FrozenFrames,
    /// `DuplicateFrames`.
    pub duplicates: DuplicateFrames,
    /// `ExposureFlicker`.
    pub flicker: ExposureFlicker,
    /// `AbruptJump`.
    pub jump: AbruptJump,
    /// `BlurredFrames`.
    pub blur: BlurredFrames,
}

impl Default for VisionRulesConfig {
    fn default() -> Self {
        VisionRulesConfig {
            roles: vec!["head".to_string()],
            undecodable: UndecodableVideo::default(),
            black: BlackFrames::default(),
            white: WhiteFrames::default(),
            solid: SolidColorFrames::default(),
            over_exposure: OverExposure::default(),
            under_exposure: UnderExposure::default(),
            frozen: FrozenFrames::default(),
            duplicates: DuplicateFrames::default(),
            flicker: ExposureFlicker::default(),
            jump: AbruptJump::default(),
            blur: BlurredFrames::default(),
        }
    }
}

impl VisionRulesConfig {
    /// The runtime rule set.
    pub fn build(&self) -> VisionRules {
        VisionRules { cfg: self.clone() }
    }
}

/// One removal found on one camera of one episode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finding {
    /// Episode-local native frames.
    pub range: FrameRange,
    /// The rule's reason.
    pub reason: Reason,
}

/// The rule set, run per camera and episode.
#[derive(Debug, Clone)]
pub struct VisionRules {
    cfg: VisionRulesConfig,
}

impl VisionRules {
    /// The configuration it was built from.
    pub fn config(&self) -> &VisionRulesConfig {
        &self.cfg
    }

    /// The picture rules in precedence order: a frame two rules claim gets the first's reason
    /// (black frames are also solid and under-exposed, an under-exposed frame is nearly flat; a
    /// frozen run also holds exact repeats).
    pub fn rules(&self) -> [&dyn VisionRule; 10] {
        let c = &self.cfg;
        [
            &c.black,
            &c.white,
            &c.over_exposure,
            &c.under_exposure,
            &c.solid,
            &c.frozen,
            &c.duplicates,
            &c.flicker,
            &c.jump,
            &c.blur,
        ]
    }

    /// Findings of one camera for one episode: `frames` are the episode's metric rows (native
    /// frames), `expected` its native frame count and `offset` its first frame in the file (for a
    /// decode failure). Every frame gets at most one reason; the result is sorted and disjoint.
    pub fn detect(
        &self,
        frames: &[FrameMetrics],
        failure: Option<&DecodeFailure>,
        offset: u64,
        expected: u64,
    ) -> Vec<Finding> {
        let n = expected.max(frames.len() as u64) as usize;
        let mut label: Vec<Option<Reason>> = vec![None; n];
        if let Some(r) = self.cfg.undecodable.detect(failure, offset, expected) {
            for l in &mut label[r.start as usize..(r.end as usize).min(n)] {
                *l = Some(Reason::Undecodable);
            }
        }
        for rule in self.rules() {
            for r in rule.detect(frames) {
                for l in &mut label[r.start as usize..(r.end as usize).min(n)] {
                    l.get_or_insert(rule.reason());
                }
            }
        }
        let mut out: Vec<Finding> = Vec::new();
        for (i, l) in label.iter().enumerate() {
            let Some(reason) = *l else { continue };
            match out.last_mut() {
                Some(f) if f.reason == reason && f.range.end == i as u64 => f.range.end += 1,
                _ => out.push(Finding {
                    range: FrameRange {
                        start: i as u64,
                        end: i as u64 + 1,
                    },
                    reason,
                }),
            }
        }
        out
    }

    /// The episode's removal: the findings of the cameras whose role counts
    /// ([`VisionRulesConfig::roles`]), as `(camera name, finding)`, sorted by start frame.
    pub fn combine<'a>(
        &self,
        cameras: impl IntoIterator<Item = (&'a str, &'a str, &'a [Finding])>,
    ) -> Vec<(String, Finding)> {
        let mut out: Vec<(String, Finding)> = cameras
            .into_iter()
            .filter(|(role, _, _)| self.cfg.roles.iter().any(|r| r == role))
            .flat_map(|(_, name, f)| f.iter().map(move |x| (name.to_string(), x.clone())))
            .collect();
        out.sort_by_key(|(name, f)| (f.range.start, f.range.end, name.clone()));
        out
    }
}

/// Carries episode-local native findings onto the target-fps grid: a target frame is removed
/// when the native frame it takes (`source_index` of [`wamdata_manifests::resample::resample`])
/// is. Runs of equal reason are merged; the result is sorted and disjoint.
pub fn to_target_grid(findings: &[Finding], source_index: &[usize]) -> Vec<Finding> {
    let mut out: Vec<Finding> = Vec::new();
    for (k, &j) in source_index.iter().enumerate() {
        let Some(f) = findings
            .iter()
            .find(|f| (f.range.start..f.range.end).contains(&(j as u64)))
        else {
            continue;
        };
        let k = k as u64;
        match out.last_mut() {
            Some(last) if last.reason == f.reason && last.range.end == k => last.range.end += 1,
            _ => out.push(Finding {
                range: FrameRange {
                    start: k,
                    end: k + 1,
                },
                reason: f.reason,
            }),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(i: u64, mean: f32, std: f32, mad: f32, sc: f32) -> FrameMetrics {
        FrameMetrics {
            frame: i,
            pts_s: i as f64 / 30.0,
            mean,
            std,
            dark_frac: 0.0,
            sat_frac: 0.0,
            colour_spread: 40.0,
            channel_std: std,
            sharpness: 200.0,
            diff_mad: mad,
            exact_repeat: mad == 0.0,
            repeat_lag: u8::from(mad == 0.0),
            hist_dist: 0.01,
            struct_change: sc,
        }
    }

    fn clean(n: u64) -> Vec<FrameMetrics> {
        (0..n).map(|i| frame(i, 120.0, 20.0, 0.8, 0.02)).collect()
    }

    fn check(frames: &[FrameMetrics], expect: &[(u64, u64, Reason)]) {
        let got: Vec<(u64, u64, Reason)> = VisionRulesConfig::default()
            .build()
            .detect(frames, None, 0, frames.len() as u64)
            .into_iter()
            .map(|f| (f.range.start, f.range.end, f.reason))
            .collect();
        assert_eq!(got, expect);
    }

    #[test]
    fn clean_footage_keeps_everything() {
        check(&clean(100), &[]);
    }

    #[test]
    fn black_white_and_exposure() {
        let mut f = clean(60);
        for x in &mut f[0..12] {
            x.mean = 6.0;
            x.std = 1.0;
            x.channel_std = 1.0;
        }
        for x in &mut f[30..33] {
            x.mean = 250.0;
            x.std = 0.5;
            x.channel_std = 0.5;
        }
        for x in &mut f[40..50] {
            x.mean = 211.0;
        }
        check(
            &f,
            &[
                (0, 12, Reason::BlackFrames),
                (30, 33, Reason::WhiteFrames),
                (40, 50, Reason::OverExposure),
            ],
        );
    }

    #[test]
    fn flicker_and_its_near_miss() {
        let mut f = clean(80);
        for (k, x) in f[20..40].iter_mut().enumerate() {
            if k % 2 == 1 {
                x.mean *= 1.45;
            }
        }
        for (k, x) in f[50..70].iter_mut().enumerate() {
            if k % 2 == 1 {
                x.mean *= 1.06;
            }
        }
        check(&f, &[(20, 40, Reason::ExposureFlicker)]);
    }

    #[test]
    fn frozen_run_with_refinement_and_a_refresh() {
        let mut f = clean(80);
        // refinement (0.06, 0.03), a core, a key-frame refresh (0.7, 0.6), a second core
        let mut mads = vec![0.06, 0.03];
        mads.extend([0.0; 12]);
        mads[6] = 0.01;
        mads.extend([0.7, 0.6]);
        mads.extend([0.0; 12]);
        for (k, m) in mads.iter().enumerate() {
            f[30 + k].diff_mad = *m;
            f[30 + k].exact_repeat = *m == 0.0;
            f[30 + k].repeat_lag = u8::from(*m == 0.0);
        }
        check(&f, &[(29, 58, Reason::FrozenFrames)]);
        // Seven frames at the noise floor are a pause, not a frozen camera.
        let mut g = clean(40);
        for x in &mut g[10..17] {
            x.diff_mad = 0.0;
            x.exact_repeat = true;
            x.repeat_lag = 1;
        }
        check(&g, &[]);
        // Slow motion at the noise floor without a single exact repeat is not frozen either.
        let mut h = clean(40);
        for x in &mut h[10..22] {
            x.diff_mad = 0.012;
            x.exact_repeat = false;
            x.repeat_lag = 0;
        }
        check(&h, &[]);
    }

    /// A lossy freeze (SVT-AV1 at GOP 2): the picture at the noise floor repeats the frame two
    /// back, never the one just before. Found with the default lag of 4; not with 1, the
    /// rule as it was.
    #[test]
    fn a_freeze_that_repeats_two_frames_back_is_frozen() {
        let mut f = clean(80);
        for (k, x) in f[30..50].iter_mut().enumerate() {
            x.diff_mad = if k % 2 == 0 { 0.011 } else { 0.007 };
            x.exact_repeat = false;
            x.repeat_lag = if k >= 2 && k % 2 == 0 { 2 } else { 0 };
        }
        check(&f, &[(29, 50, Reason::FrozenFrames)]);
        let lag1 = FrozenFrames {
            max_repeat_lag: 1,
            ..FrozenFrames::default()
        };
        assert!(lag1.detect(&f).is_empty());
    }

    #[test]
    fn periodic_duplicates_but_not_isolated_repeats() {
        let mut f = clean(60);
        for i in (42..60).step_by(3) {
            f[i].diff_mad = 0.0;
            f[i].exact_repeat = true;
            f[i].repeat_lag = 1;
        }
        f[10].diff_mad = 0.0;
        f[10].exact_repeat = true;
        f[10].repeat_lag = 1;
        check(&f, &[(40, 60, Reason::DuplicateFrames)]);
    }

    /// A deterministic wobble of ±20 % around `level` (frame-to-frame differences of moving,
    /// lossy-coded footage are not constant).
    fn wobble(i: usize, level: f32) -> f32 {
        level * (1.0 + 0.2 * (((i * 7919) % 13) as f32 / 6.0 - 1.0))
    }

    #[test]
    fn lossy_duplicates_are_dips_and_key_frames_do_not_break_the_group() {
        // Every 3rd frame of 100..159 repeats its predecessor, as x264 leaves it: no bit-exact
        // repeat, a difference 0.05–0.15 of the motion's 0.4 around it. A key frame at 130
        // codes four repeats afresh (no dip) and spikes the difference.
        let mut f: Vec<FrameMetrics> = (0..200)
            .map(|i| frame(i as u64, 120.0, 20.0, wobble(i, 0.4), 0.02))
            .collect();
        for i in (102..159).step_by(3) {
            if !(126..=135).contains(&i) {
                f[i].diff_mad = 0.02 + 0.04 * ((i % 5) as f32 / 4.0);
            }
        }
        f[130].diff_mad = 1.2;
        f[131].diff_mad = 1.0;
        assert!(f.iter().all(|x| !x.exact_repeat));
        check(&f, &[(100, 159, Reason::DuplicateFrames)]);
    }

    #[test]
    fn pauses_of_a_slow_camera_are_not_duplicates() {
        // Clean slow footage under x264: runs of 2–4 frames at the noise floor amid motion,
        // every 8 frames (the egocentric sample's head camera), and single shallow dips at
        // 0.5 of the motion every 3rd frame (B-frame refinement): neither is a repeat.
        let mut f: Vec<FrameMetrics> = (0..200)
            .map(|i| frame(i as u64, 120.0, 20.0, wobble(i, 0.4), 0.02))
            .collect();
        for start in (10..190).step_by(8) {
            for x in &mut f[start..start + 2 + start % 3] {
                x.diff_mad = 0.02;
            }
        }
        check(&f, &[]);
        let mut g: Vec<FrameMetrics> = (0..200)
            .map(|i| frame(i as u64, 120.0, 20.0, wobble(i, 0.4), 0.02))
            .collect();
        for i in (10..190).step_by(3) {
            g[i].diff_mad = 0.2;
        }
        check(&g, &[]);
    }

    #[test]
    fn the_alternation_of_a_gop_2_stream_is_not_duplication() {
        // LeRobot's GOP 2: key frames differ by 1.5 from their predecessor, the frames between
        // by 0.1 (moving) or 0.0 (still content skip-coded), with gaps in the alternation.
        let mut f: Vec<FrameMetrics> = (0..300)
            .map(|i| {
                let mad = if i % 2 == 0 { 1.5 } else { 0.1 };
                frame(i as u64, 120.0, 20.0, mad, 0.02)
            })
            .collect();
        for i in (151..250).step_by(2) {
            f[i].diff_mad = 0.0;
            f[i].exact_repeat = true;
            f[i].repeat_lag = 1;
        }
        for i in [123, 171, 173, 191, 193, 195, 221] {
            f[i].diff_mad = 1.4;
            f[i].exact_repeat = false;
            f[i].repeat_lag = 0;
        }
        assert_eq!(
            DuplicateFrames::default().detect(&f),
            Vec::<FrameRange>::new()
        );
    }

    #[test]
    fn still_contrast_separates_quiet_still_frames_from_noise_that_hides_them() {
        // x264 long GOP: still frames at 0.02, moving ones at 0.4
        let mut f: Vec<FrameMetrics> = (0..100)
            .map(|i| frame(i as u64, 120.0, 20.0, wobble(i, 0.4), 0.02))
            .collect();
        for x in &mut f[20..60] {
            x.diff_mad = 0.02;
        }
        let c = still_contrast(&f).unwrap();
        assert!(c < 0.1, "{c}");
        // the same scene where the noise is 0.9 and motion adds 0.1
        for (i, x) in f.iter_mut().enumerate() {
            x.diff_mad = wobble(i, 0.9) + if (20..60).contains(&i) { 0.0 } else { 0.1 };
        }
        let c = still_contrast(&f).unwrap();
        assert!(c > 0.6, "{c}");
        assert_eq!(still_contrast(&f[..5]), None);
    }

    #[test]
    fn dips_in_a_still_scene_are_not_duplicates() {
        // At the noise floor (0.04) a periodic wobble down to 0 is no motion missing.
        let mut f: Vec<FrameMetrics> = (0..120)
            .map(|i| frame(i as u64, 120.0, 20.0, wobble(i, 0.04), 0.02))
            .collect();
        for i in (10..110).step_by(3) {
            f[i].diff_mad = 0.001;
        }
        let rule = DuplicateFrames::default();
        assert_eq!(rule.detect(&f), Vec::<FrameRange>::new());
    }

    #[test]
    fn jump_but_not_fast_pan() {
        let mut f = clean(80);
        f[30].struct_change = 0.94;
        for x in &mut f[50..70] {
            x.struct_change = 0.33;
            x.diff_mad = 3.5;
        }
        check(&f, &[(30, 31, Reason::AbruptJump)]);
    }

    #[test]
    fn blur_below_a_fifth_of_the_median() {
        let mut f = clean(60);
        for x in &mut f[20..30] {
            x.sharpness = 25.0;
        }
        for x in &mut f[40..50] {
            x.sharpness = 110.0;
        }
        check(&f, &[(20, 30, Reason::BlurredFrames)]);
    }

    #[test]
    fn undecodable_tail() {
        let f = clean(30);
        let fail = DecodeFailure {
            frame: 30,
            message: "x".into(),
        };
        let got = VisionRulesConfig::default()
            .build()
            .detect(&f, Some(&fail), 0, 100);
        assert_eq!(
            got,
            vec![Finding {
                range: FrameRange {
                    start: 30,
                    end: 100
                },
                reason: Reason::Undecodable
            }]
        );
    }

    #[test]
    fn native_findings_on_the_target_grid() {
        // 15 → 10 fps: target k takes native round(1.5 k) (ties to the earlier sample).
        let native: Vec<f64> = (0..450).map(|i| i as f64 / 15.0).collect();
        let grid = wamdata_manifests::resample::resample(&native, 10.0, 1.0 / 30.0).unwrap();
        let f = [Finding {
            range: FrameRange {
                start: 210,
                end: 240,
            },
            reason: Reason::BlurredFrames,
        }];
        let t = to_target_grid(&f, &grid.source_index);
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].range.start, t[0].range.end), (140, 160));
    }

    #[test]
    fn config_defaults_and_unknown_fields() {
        let c: VisionRulesConfig = toml::from_str("[frozen]\nmin_run = 10\n").unwrap();
        assert_eq!(c.frozen.min_run, 10);
        assert_eq!(c.black, BlackFrames::default());
        assert!(toml::from_str::<VisionRulesConfig>("[frozen]\nmin_runs = 10\n").is_err());
        assert!(toml::from_str::<VisionRulesConfig>("bogus = 1\n").is_err());
    }
}
