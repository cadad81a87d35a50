//! Normalisation statistics (SPEC §3): count, mean, std, min, max, q01, q99 per channel of the
//! slot representation, computed in one streaming pass and mergeable across workers, and the
//! normalise/denormalise pair that uses them.
//!
//! Quantiles:
//! - **Exact** while a channel has at most [`StatsConfig::exact_limit`] values (the default,
//!   100 000, covers a sample run): every value is kept and the quantile is the order statistic with
//!   linear interpolation (numpy's default), so small data give numpy's numbers.
//! - **Sketch** beyond that: a DDSketch (Masson et al., VLDB 2019) with relative accuracy
//!   α = [`StatsConfig::relative_accuracy`] (default 0.005). Bound: the returned q-quantile
//!   `v̂` satisfies `|v̂ − x| ≤ α·|x|` for the order statistic `x = x_(⌊q(n−1)⌋)`, hence lies within
//!   `[x_lo − α|x_lo|, x_hi + α|x_hi|]` of the two order statistics numpy interpolates between.
//!   (Values below 1e-9 in magnitude count as 0; with 4096 bins per sign the bound holds for
//!   magnitudes within a factor e^(4096·2α) ≈ 10^17 of the largest, i.e. always in practice.)
//!   Sketches merge by adding bin counts, so merged and single-pass sketches are the same
//!   sketch, whatever the split. Per-part quantiles are never averaged.
//! - Mean and variance merge with Chan et al.'s parallel update; std is the population std
//!   (numpy's `np.std`, as LeRobot's stats use).
//!
//! Determinism: merging is commutative for counts, min, max and sketches; mean/std agree to
//! floating-point rounding. Callers that need byte-identical outputs merge in a fixed order
//! (sorted by episode id).

use serde::{Deserialize, Serialize};
use sketches_ddsketch::{Config as SketchConfig, DDSketch};

use crate::action_space::slots;
use crate::index_map::Mapping;

/// Settings of the statistics accumulators. Recorded with the statistics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatsConfig {
    /// Relative accuracy α of the quantile sketch.
    pub relative_accuracy: f64,
    /// Channels with at most this many values get exact quantiles.
    pub exact_limit: usize,
}

impl Default for StatsConfig {
    fn default() -> Self {
        StatsConfig {
            relative_accuracy: 0.005,
            exact_limit: 100_000,
        }
    }
}

const SKETCH_BINS: u32 = 4096;
const SKETCH_MIN_VALUE: f64 = 1e-9;

/// Statistics errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// NaN or infinity pushed (ingest rejects such episodes before statistics see them).
    #[error("channel {channel}: value {value} is not finite")]
    NonFinite {
        /// Local channel.
        channel: usize,
        /// The value.
        value: f64,
    },
    /// A row of the wrong width.
    #[error("row has {got} channels, the accumulator {expected}")]
    Width {
        /// Channels expected.
        expected: usize,
        /// Channels given.
        got: usize,
    },
    /// Two accumulators with different settings or widths cannot merge.
    #[error("cannot merge statistics with different settings or channel counts")]
    Incompatible,
    /// Statistics do not cover the mapping they are applied to.
    #[error("statistics have no entry for slot {slot}")]
    MissingSlot {
        /// The slot.
        slot: usize,
    },
}

/// Streaming, mergeable accumulator for one channel.
#[derive(Clone, Serialize, Deserialize)]
pub struct ChannelAccumulator {
    count: u64,
    mean: f64,
    m2: f64,
    min: f64,
    max: f64,
    /// All values while `count <= exact_limit`; dropped after.
    exact: Option<Vec<f64>>,
    /// Created with the first value (an empty DDSketch holds ±inf, which JSON cannot carry, and
    /// partial statistics are exchanged between tasks as JSON).
    sketch: Option<DDSketch>,
    #[serde(skip)]
    relative_accuracy: f64,
}

impl std::fmt::Debug for ChannelAccumulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChannelAccumulator")
            .field("count", &self.count)
            .field("mean", &self.mean)
            .field("min", &self.min)
            .field("max", &self.max)
            .field("exact", &self.exact.as_ref().map(Vec::len))
            .finish_non_exhaustive()
    }
}

impl ChannelAccumulator {
    fn new(config: &StatsConfig) -> Self {
        ChannelAccumulator {
            count: 0,
            mean: 0.0,
            m2: 0.0,
            min: 0.0,
            max: 0.0,
            exact: Some(Vec::new()),
            sketch: None,
            relative_accuracy: config.relative_accuracy,
        }
    }

    fn push(&mut self, x: f64, limit: usize) {
        self.count += 1;
        let d = x - self.mean;
        self.mean += d / self.count as f64;
        self.m2 += d * (x - self.mean);
        if self.count == 1 {
            (self.min, self.max) = (x, x);
        } else {
            self.min = self.min.min(x);
            self.max = self.max.max(x);
        }
        let alpha = self.relative_accuracy;
        self.sketch
            .get_or_insert_with(|| {
                DDSketch::new(SketchConfig::new(alpha, SKETCH_BINS, SKETCH_MIN_VALUE))
            })
            .add(x);
        if let Some(v) = &mut self.exact {
            if v.len() < limit {
                v.push(x);
            } else {
                self.exact = None;
            }
        }
    }

    fn merge(&mut self, o: &ChannelAccumulator, limit: usize) -> Result<(), StatsError> {
        if o.count == 0 {
            return Ok(());
        }
        if self.count == 0 {
            *self = o.clone();
            return Ok(());
        }
        if let (Some(a), Some(b)) = (self.sketch.as_mut(), o.sketch.as_ref()) {
            a.merge(b).map_err(|_| StatsError::Incompatible)?;
        }
        let n = self.count + o.count;
        let d = o.mean - self.mean;
        let (na, nb) = (self.count as f64, o.count as f64);
        self.mean += d * nb / n as f64;
        self.m2 += o.m2 + d * d * na * nb / n as f64;
        self.count = n;
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        self.exact = match (self.exact.take(), &o.exact) {
            (Some(mut a), Some(b)) if a.len() + b.len() <= limit => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        Ok(())
    }

    fn finish(&self, slot: usize, name: &str) -> SlotStats {
        let (q01, q99, method) = match &self.exact {
            Some(v) if !v.is_empty() => {
                let mut s = v.clone();
                s.sort_by(f64::total_cmp);
                (
                    exact_quantile(&s, 0.01),
                    exact_quantile(&s, 0.99),
                    QuantileMethod::Exact,
                )
            }
            _ => match &self.sketch {
                Some(sk) => (
                    sk.quantile(0.01).ok().flatten().unwrap_or(self.min),
                    sk.quantile(0.99).ok().flatten().unwrap_or(self.max),
                    QuantileMethod::Sketch,
                ),
                None => (0.0, 0.0, QuantileMethod::Exact),
            },
        };
        let empty = self.count == 0;
        SlotStats {
            slot,
            name: name.to_string(),
            count: self.count,
            mean: if empty { 0.0 } else { self.mean },
            std: if empty {
                0.0
            } else {
                (self.m2 / self.count as f64).max(0.0).sqrt()
            },
            min: if empty { 0.0 } else { self.min },
            max: if empty { 0.0 } else { self.max },
            q01,
            q99,
            quantiles: method,
        }
    }
}

/// Linear-interpolation quantile of sorted data (numpy's default method).
pub fn exact_quantile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// How a channel's quantiles were computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuantileMethod {
    /// From every value.
    Exact,
    /// From the DDSketch, within the documented relative bound.
    Sketch,
}

/// Finished statistics of one slot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlotStats {
    /// Slot index in 0..80.
    pub slot: usize,
    /// Slot name (`right.pos.x`).
    pub name: String,
    /// Number of values.
    pub count: u64,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// 1st percentile.
    pub q01: f64,
    /// 99th percentile.
    pub q99: f64,
    /// How the quantiles were computed.
    pub quantiles: QuantileMethod,
}

/// Accumulates statistics of a slot representation (one channel per mapped slot).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StatsAccumulator {
    config: StatsConfig,
    slots: Vec<usize>,
    channels: Vec<ChannelAccumulator>,
}

impl StatsAccumulator {
    /// An empty accumulator for the local channels of `mapping`.
    pub fn for_mapping(mapping: &Mapping, config: StatsConfig) -> Self {
        Self::new(mapping.slots().to_vec(), config)
    }

    /// An empty accumulator for channels that scatter to `slots`.
    pub fn new(slots: Vec<usize>, config: StatsConfig) -> Self {
        let channels = slots
            .iter()
            .map(|_| ChannelAccumulator::new(&config))
            .collect();
        StatsAccumulator {
            config,
            slots,
            channels,
        }
    }

    /// Adds one row (one frame) of the slot representation.
    pub fn push(&mut self, row: &[f64]) -> Result<(), StatsError> {
        if row.len() != self.channels.len() {
            return Err(StatsError::Width {
                expected: self.channels.len(),
                got: row.len(),
            });
        }
        if let Some((channel, &value)) = row.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(StatsError::NonFinite { channel, value });
        }
        let limit = self.config.exact_limit;
        for (c, &x) in self.channels.iter_mut().zip(row) {
            c.push(x, limit);
        }
        Ok(())
    }

    /// Reads a partial accumulator written with [`StatsAccumulator::to_json`].
    pub fn from_json(bytes: &[u8]) -> Result<StatsAccumulator, serde_json::Error> {
        let mut acc: StatsAccumulator = serde_json::from_slice(bytes)?;
        let alpha = acc.config.relative_accuracy;
        for c in &mut acc.channels {
            c.relative_accuracy = alpha;
        }
        Ok(acc)
    }

    /// The accumulator as JSON, to merge in another process (partial statistics of a job-array
    /// task).
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Folds `other` (another worker's part) into `self`.
    pub fn merge(&mut self, other: &StatsAccumulator) -> Result<(), StatsError> {
        if self.config != other.config || self.slots != other.slots {
            return Err(StatsError::Incompatible);
        }
        let limit = self.config.exact_limit;
        for (a, b) in self.channels.iter_mut().zip(&other.channels) {
            a.merge(b, limit)?;
        }
        Ok(())
    }

    /// Number of rows pushed (all channels see every row).
    pub fn rows(&self) -> u64 {
        self.channels.first().map_or(0, |c| c.count)
    }

    /// The finished per-slot statistics, in local channel order.
    pub fn finish(&self) -> Vec<SlotStats> {
        let table = slots();
        self.slots
            .iter()
            .zip(&self.channels)
            .map(|(&s, c)| c.finish(s, &table[s].name))
            .collect()
    }
}

/// How values are normalised for the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormMode {
    /// q01 → −1 and q99 → +1 (values outside go beyond ±1; no clipping here).
    #[default]
    Quantile,
    /// (x − mean) / std.
    MeanStd,
}

/// Smallest half-range or std used as a divisor, so constant channels stay invertible.
pub const NORM_EPS: f64 = 1e-8;

/// Normalise/denormalise the slot representation of one dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    mode: NormMode,
    center: Vec<f64>,
    scale: Vec<f64>,
}

impl Normalizer {
    /// Builds the normaliser for `mapping` from statistics that cover all of its slots.
    pub fn new(mode: NormMode, stats: &[SlotStats], mapping: &Mapping) -> Result<Self, StatsError> {
        let mut center = Vec::with_capacity(mapping.local_dim());
        let mut scale = Vec::with_capacity(mapping.local_dim());
        for &slot in mapping.slots() {
            let s = stats
                .iter()
                .find(|s| s.slot == slot)
                .ok_or(StatsError::MissingSlot { slot })?;
            let (c, k) = match mode {
                NormMode::Quantile => (0.5 * (s.q01 + s.q99), 0.5 * (s.q99 - s.q01)),
                NormMode::MeanStd => (s.mean, s.std),
            };
            center.push(c);
            scale.push(k.max(NORM_EPS));
        }
        Ok(Normalizer {
            mode,
            center,
            scale,
        })
    }

    /// The mode.
    pub fn mode(&self) -> NormMode {
        self.mode
    }

    /// Norm: in place, per channel.
    pub fn normalize(&self, local: &mut [f64]) {
        for ((x, c), k) in local.iter_mut().zip(&self.center).zip(&self.scale) {
            *x = (*x - c) / k;
        }
    }

    /// Norm⁻¹: in place, per channel.
    pub fn denormalize(&self, local: &mut [f64]) {
        for ((x, c), k) in local.iter_mut().zip(&self.center).zip(&self.scale) {
            *x = *x * k + c;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn acc(values: &[f64], config: StatsConfig) -> StatsAccumulator {
        let mut a = StatsAccumulator::new(vec![34], config);
        for &v in values {
            a.push(&[v]).unwrap();
        }
        a
    }

    #[test]
    fn exact_matches_numpy_linear_quantiles() {
        // numpy: np.quantile([1,2,3,4,5,6,7,8,9,10], [0.01, 0.99]) = [1.09, 9.91]
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        let s = &acc(&v, StatsConfig::default()).finish()[0];
        assert!(
            (s.q01 - 1.09).abs() < 1e-12 && (s.q99 - 9.91).abs() < 1e-12,
            "{s:?}"
        );
        assert_eq!(s.quantiles, QuantileMethod::Exact);
        assert_eq!((s.count, s.min, s.max), (10, 1.0, 10.0));
        assert!((s.mean - 5.5).abs() < 1e-12);
        // np.std(range(1, 11)) = 2.8722813232690143
        assert!((s.std - 2.872_281_323_269_014_3).abs() < 1e-12);
        assert_eq!(s.name, "right.pos.x");
    }

    #[test]
    fn rejects_non_finite_and_wrong_width() {
        let mut a = StatsAccumulator::new(vec![0, 1], StatsConfig::default());
        assert!(matches!(
            a.push(&[1.0, f64::NAN]),
            Err(StatsError::NonFinite { channel: 1, .. })
        ));
        assert!(matches!(a.push(&[1.0]), Err(StatsError::Width { .. })));
        let b = StatsAccumulator::new(vec![0, 2], StatsConfig::default());
        assert_eq!(a.merge(&b), Err(StatsError::Incompatible));
    }

    /// The bound stated in the module docs, checked against exact order statistics.
    fn within_bound(sorted: &[f64], q: f64, got: f64, alpha: f64) -> bool {
        let h = (sorted.len() - 1) as f64 * q;
        let (lo, hi) = (sorted[h.floor() as usize], sorted[h.ceil() as usize]);
        let tol = 1e-9;
        got >= lo - alpha * lo.abs() - tol && got <= hi + alpha * hi.abs() + tol
    }

    #[test]
    fn partial_statistics_survive_json() {
        let config = StatsConfig {
            exact_limit: 50,
            ..StatsConfig::default()
        };
        let empty = StatsAccumulator::new(vec![0, 1], config);
        let back = StatsAccumulator::from_json(&empty.to_json()).unwrap();
        assert_eq!(back.rows(), 0);
        let mut a = StatsAccumulator::new(vec![0, 1], config);
        let mut b = a.clone();
        for i in 0..80 {
            let x = f64::from(i) * 0.37 - 9.0;
            if i % 2 == 0 {
                a.push(&[x, -x]).unwrap()
            } else {
                b.push(&[x, 2.0 * x]).unwrap()
            }
        }
        let mut direct = a.clone();
        direct.merge(&b).unwrap();
        let mut via_json = StatsAccumulator::from_json(&a.to_json()).unwrap();
        via_json
            .merge(&StatsAccumulator::from_json(&b.to_json()).unwrap())
            .unwrap();
        via_json.merge(&back).unwrap();
        assert_eq!(direct.finish(), via_json.finish());
        assert_eq!(direct.finish()[0].quantiles, QuantileMethod::Sketch);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn merged_equals_single_pass(
            values in prop::collection::vec(-50.0f64..50.0, 1..3000),
            cuts in prop::collection::vec(0usize..3000, 0..6),
            limit in prop::sample::select(vec![10usize, 100_000]),
        ) {
            let config = StatsConfig { exact_limit: limit, ..StatsConfig::default() };
            let single = acc(&values, config).finish()[0].clone();
            // Split at arbitrary cut points, merge the parts in order.
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c % values.len()).collect();
            cuts.sort_unstable();
            let mut merged = StatsAccumulator::new(vec![34], config);
            let mut start = 0;
            for c in cuts.into_iter().chain([values.len()]) {
                merged.merge(&acc(&values[start..c.max(start)], config)).unwrap();
                start = c.max(start);
            }
            let m = merged.finish()[0].clone();
            prop_assert_eq!(m.count, single.count);
            prop_assert_eq!((m.min, m.max), (single.min, single.max));
            prop_assert!((m.mean - single.mean).abs() < 1e-9);
            prop_assert!((m.std - single.std).abs() < 1e-9);
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let alpha = config.relative_accuracy;
            if values.len() <= limit {
                prop_assert_eq!(m.quantiles, QuantileMethod::Exact);
                prop_assert!((m.q01 - exact_quantile(&sorted, 0.01)).abs() < 1e-12);
                prop_assert!((m.q99 - exact_quantile(&sorted, 0.99)).abs() < 1e-12);
            } else {
                prop_assert_eq!(m.quantiles, QuantileMethod::Sketch);
                // Sketch merge adds bin counts: the merged sketch answers exactly as the single one.
                prop_assert_eq!(m.q01, single.q01);
                prop_assert_eq!(m.q99, single.q99);
                prop_assert!(within_bound(&sorted, 0.01, m.q01, alpha), "q01 {} out of bound", m.q01);
                prop_assert!(within_bound(&sorted, 0.99, m.q99, alpha), "q99 {} out of bound", m.q99);
            }
        }

        #[test]
        fn sketch_bound_holds_on_skewed_data(
            values in prop::collection::vec(prop_oneof![0.0f64..1e-3, -2.0f64..-1.0, 100.0f64..1e4], 200..2000),
        ) {
            let config = StatsConfig { exact_limit: 0, ..StatsConfig::default() };
            let s = acc(&values, config).finish()[0].clone();
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            prop_assert!(within_bound(&sorted, 0.01, s.q01, config.relative_accuracy));
            prop_assert!(within_bound(&sorted, 0.99, s.q99, config.relative_accuracy));
        }
    }
}
