//! The curate config (`curate.toml`): every threshold of every rule, with documented defaults.
//! Unknown keys are errors; a missing key takes its default. The fully resolved config is
//! recorded in the curated manifest's `wamdata.json`.
//!
//! ```toml
//! [vision]            # the picture rules (crate::vision::rules)
//! roles = ["head"]
//! [vision.frozen]
//! min_run = 8
//! [signal.integrity]  # crate::signal::integrity
//! min_ratio = 3.0
//! [signal.idle]       # crate::signal::idle and its calibration
//! quantile = 0.995
//! [episode]           # deletion and segments (crate::episode)
//! max_removed_fraction = 0.70
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};
use wamdata_manifests::artifact::InputDigest;
use wamdata_manifests::config_check::{self, ConfigError, Range};
use wamdata_manifests::episode::CameraRole;

use crate::episode::EpisodeRules;
use crate::signal::SignalConfig;
use crate::vision::egocentric::{HandsOutOfView, InvalidLanguage};
use crate::vision::rules::VisionRulesConfig;

/// The egocentric rules (`[egocentric]`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EgocentricConfig {
    /// `HandsOutOfView`.
    pub hands: HandsOutOfView,
    /// `InvalidLanguage`.
    pub language: InvalidLanguage,
}

/// The whole curate config.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurateConfig {
    /// Picture rules, every source, every camera.
    pub vision: VisionRulesConfig,
    /// Egocentric-only rules.
    pub egocentric: EgocentricConfig,
    /// Signal rules, robot sources.
    pub signal: SignalConfig,
    /// Episode deletion and segments.
    pub episode: EpisodeRules,
}

/// The documented range of every numeric setting (docs/curate.md, "The config"): counts of
/// frames are integers ≥ 1 (≥ 0 where 0 turns the step off), fractions and quantiles in [0, 1],
/// picture means in [0, 255], every other threshold a finite number ≥ 0 or > 0. A field
/// without an entry fails `every_numeric_setting_has_a_documented_range`.
pub(crate) const RANGES: &[(&str, Range)] = &[
    ("egocentric.hands.min_confidence", Range::Fraction),
    ("egocentric.hands.min_hands", Range::Between(0.0, 2.0)),
    ("egocentric.hands.min_joint_fraction", Range::Fraction),
    ("egocentric.hands.min_run", Range::AtLeastOne),
    ("egocentric.language.min_letters", Range::Count),
    ("egocentric.language.min_text_fraction", Range::Fraction),
    ("episode.max_removed_fraction", Range::Fraction),
    ("episode.min_segment_frames", Range::AtLeastOne),
    ("episode.mostly_frozen_fraction", Range::Fraction),
    (
        "signal.crosscheck.max_frozen_moving_fraction",
        Range::Fraction,
    ),
    ("signal.crosscheck.max_gap", Range::Count),
    ("signal.crosscheck.max_still_contrast", Range::Fraction),
    ("signal.crosscheck.min_run", Range::AtLeastOne),
    ("signal.crosscheck.min_static_fraction", Range::Fraction),
    ("signal.crosscheck.path_block_s", Range::Positive),
    ("signal.crosscheck.tremble_factor", Range::Positive),
    ("signal.idle.end_frames", Range::Count),
    ("signal.idle.fallback_rotation_rad", Range::Positive),
    ("signal.idle.fallback_translation_m", Range::Positive),
    ("signal.idle.max_rotation_deg_s", Range::Positive),
    ("signal.idle.max_translation_m_s", Range::Positive),
    ("signal.idle.min_quiet_frames", Range::AtLeastOne),
    ("signal.idle.min_run", Range::AtLeastOne),
    ("signal.idle.onset_frames", Range::Count),
    ("signal.idle.outlier_mads", Range::Positive),
    ("signal.idle.quantile", Range::Fraction),
    ("signal.idle.quiet_window_s", Range::Positive),
    ("signal.integrity.max_correlation", Range::Fraction),
    ("signal.integrity.max_lag_s", Range::NonNegative),
    ("signal.integrity.max_misaligned_fraction", Range::Fraction),
    ("signal.integrity.max_skew_periods", Range::NonNegative),
    ("signal.integrity.min_position_std_m", Range::NonNegative),
    ("signal.integrity.min_ratio", Range::Positive),
    ("signal.integrity.min_rotation_std", Range::NonNegative),
    ("signal.outliers.jerk_mads", Range::Positive),
    ("signal.outliers.min_jerk_m", Range::NonNegative),
    ("signal.outliers.min_sigma_m", Range::Positive),
    ("signal.outliers.min_spike_m", Range::NonNegative),
    ("signal.outliers.spike_guard", Range::Count),
    ("signal.outliers.spike_mads", Range::Positive),
    ("signal.outliers.spike_motion_ratio", Range::Positive),
    ("vision.black.max_mean", Range::Between(0.0, 255.0)),
    ("vision.black.min_run", Range::AtLeastOne),
    ("vision.blur.max_ratio", Range::Fraction),
    ("vision.blur.min_run", Range::AtLeastOne),
    ("vision.blur.min_std", Range::NonNegative),
    ("vision.duplicates.dip_window", Range::AtLeastOne),
    ("vision.duplicates.max_dip_ratio", Range::Fraction),
    ("vision.duplicates.max_period", Range::AtLeastOne),
    ("vision.duplicates.min_moving_mad", Range::NonNegative),
    ("vision.duplicates.min_neighbour_ratio", Range::NonNegative),
    ("vision.duplicates.min_period", Range::AtLeastOne),
    ("vision.duplicates.min_repeats", Range::AtLeastOne),
    ("vision.flicker.min_alternations", Range::AtLeastOne),
    ("vision.flicker.min_rel_swing", Range::Positive),
    ("vision.frozen.core_max_mad", Range::NonNegative),
    ("vision.frozen.extend_max_mad", Range::NonNegative),
    ("vision.frozen.max_bridge", Range::Count),
    ("vision.frozen.max_repeat_lag", Range::AtLeastOne),
    ("vision.frozen.min_exact_fraction", Range::Fraction),
    ("vision.frozen.min_run", Range::AtLeastOne),
    ("vision.jump.max_neighbour", Range::NonNegative),
    ("vision.jump.min_change", Range::Positive),
    ("vision.jump.window", Range::AtLeastOne),
    ("vision.over_exposure.min_mean", Range::Between(0.0, 255.0)),
    ("vision.over_exposure.min_run", Range::AtLeastOne),
    ("vision.over_exposure.min_sat_frac", Range::Fraction),
    ("vision.solid.max_channel_std", Range::NonNegative),
    ("vision.solid.max_std", Range::NonNegative),
    ("vision.solid.min_run", Range::AtLeastOne),
    ("vision.under_exposure.max_mean", Range::Between(0.0, 255.0)),
    ("vision.under_exposure.min_dark_frac", Range::Fraction),
    ("vision.under_exposure.min_run", Range::AtLeastOne),
    ("vision.white.max_std", Range::NonNegative),
    ("vision.white.min_mean", Range::Between(0.0, 255.0)),
    ("vision.white.min_run", Range::AtLeastOne),
];

/// A curate config file that cannot be used: which file, and what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{}", describe(file, kind))]
pub struct ConfigFileError {
    /// The file, as given.
    pub file: String,
    /// What went wrong.
    pub kind: ConfigFileErrorKind,
}

/// What is wrong with a curate config file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileErrorKind {
    /// The file cannot be read.
    #[error("cannot read the curate config: {0}")]
    Read(#[source] std::io::Error),
    /// The file is not a curate config (TOML syntax, an unknown key, a value of the wrong type).
    #[error("{0}")]
    Parse(#[source] Box<toml::de::Error>),
    /// A value is out of its documented range, or contradicts another.
    #[error("{0}")]
    Invalid(#[source] Box<ConfigError>),
}

fn describe(file: &str, kind: &ConfigFileErrorKind) -> String {
    match kind {
        ConfigFileErrorKind::Read(e) => format!("cannot read the curate config {file}: {e}"),
        ConfigFileErrorKind::Parse(e) => format!("{file}: {e}"),
        // names the file, the line and the key itself
        ConfigFileErrorKind::Invalid(e) => e.to_string(),
    }
}

impl CurateConfig {
    /// Parses a `curate.toml` and checks it ([`CurateConfig::validate`]); `source` names it in
    /// errors, with the line of a value out of range.
    pub fn from_toml_str(text: &str, source: &str) -> Result<CurateConfig, ConfigFileError> {
        let err = |kind| ConfigFileError {
            file: source.to_string(),
            kind,
        };
        let c: CurateConfig =
            toml::from_str(text).map_err(|e| err(ConfigFileErrorKind::Parse(Box::new(e))))?;
        c.validate(source)
            .map_err(|e| err(ConfigFileErrorKind::Invalid(Box::new(e.with_line(text)))))?;
        Ok(c)
    }

    /// Reads and checks the config file at `path` ([`CurateConfig::from_toml_str`]), with the
    /// digest that records it as an input of the curated manifest (its file name, size and
    /// BLAKE3).
    pub fn read(path: &Path) -> Result<(CurateConfig, InputDigest), ConfigFileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigFileError {
            file: file.clone(),
            kind: ConfigFileErrorKind::Read(e),
        })?;
        let config = CurateConfig::from_toml_str(&text, &file)?;
        let recorded = InputDigest::of_config_file(path, &text);
        Ok((config, recorded))
    }

    /// Checks every numeric setting against its documented range (`RANGES`), the camera
    /// roles of `[vision] roles` against the role vocabulary (a misspelt role would turn the
    /// picture rules off without a word), and the settings that bound each other.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let resolved = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        // a non-finite float serialises as null: number_at reads it as NaN, out of any range
        let ranged = RANGES
            .iter()
            .filter_map(|(k, r)| config_check::number_at(&resolved, k).map(|v| (*k, v, *r)));
        config_check::check(file, ranged)?;
        let roles: Vec<&str> = CameraRole::ALL.iter().map(|r| r.code()).collect();
        for role in &self.vision.roles {
            config_check::check_choice(file, "vision.roles", role, &roles)?;
        }
        let conflict = |key: &str, message: String| ConfigError::Conflict {
            file: file.to_string(),
            line: None,
            key: key.to_string(),
            message,
        };
        let f = &self.vision.frozen;
        if f.core_max_mad > f.extend_max_mad {
            return Err(conflict(
                "vision.frozen.core_max_mad",
                format!(
                    "{} is above extend_max_mad = {} (the core threshold must not exceed the \
                     extension's)",
                    f.core_max_mad, f.extend_max_mad
                ),
            ));
        }
        let d = &self.vision.duplicates;
        if d.min_period > d.max_period {
            return Err(conflict(
                "vision.duplicates.min_period",
                format!("{} is above max_period = {}", d.min_period, d.max_period),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_numeric_setting_has_a_documented_range() {
        let resolved = serde_json::to_value(CurateConfig::default()).unwrap();
        let leaves = config_check::numeric_leaves(&resolved);
        assert!(leaves.len() >= 70, "{}", leaves.len());
        for (key, value) in &leaves {
            let range = RANGES.iter().find(|(k, _)| k == key);
            let Some((_, range)) = range else {
                panic!("{key} has no documented range in RANGES");
            };
            assert!(
                range.holds(*value),
                "the default {key} = {value} is out of its range"
            );
        }
        for (k, _) in RANGES {
            assert!(
                leaves.iter().any(|(key, _)| key == k),
                "{k} is not a setting"
            );
        }
        CurateConfig::default().validate("default").unwrap();
    }

    #[test]
    fn out_of_range_values_misspelt_roles_and_conflicts_are_refused_naming_file_line_and_key() {
        let cases = [
            (
                "[episode]\nmax_removed_fraction = 7.0\n",
                "c.toml:2: episode.max_removed_fraction = 7 is out of range: a fraction in [0, 1]",
            ),
            (
                "[vision]\nroles = [\"head\", \"wirst_left\"]\n",
                "c.toml:2: vision.roles = \"wirst_left\" is not one of: head",
            ),
            (
                "[signal.idle]\nquantile = nan\n",
                "c.toml:2: signal.idle.quantile = NaN is out of range: a fraction in [0, 1]",
            ),
            (
                "[vision.black]\nmax_mean = 300.0\n",
                "c.toml:2: vision.black.max_mean = 300 is out of range: a number in [0, 255]",
            ),
            (
                "[vision.frozen]\nmin_run = 0\n",
                "c.toml:2: vision.frozen.min_run = 0 is out of range: an integer >= 1",
            ),
            (
                "[signal.integrity]\nmin_ratio = -3.0\n",
                "c.toml:2: signal.integrity.min_ratio = -3 is out of range: a finite number > 0",
            ),
            (
                "[vision.frozen]\ncore_max_mad = 0.5\n",
                "c.toml:2: vision.frozen.core_max_mad: 0.5 is above extend_max_mad",
            ),
        ];
        for (text, want) in cases {
            let e = CurateConfig::from_toml_str(text, "c.toml")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(want), "{text}: {e}");
        }
        // every role the vocabulary has is accepted
        let all: Vec<String> = CameraRole::ALL
            .iter()
            .map(|r| format!("\"{}\"", r.code()))
            .collect();
        let text = format!("[vision]\nroles = [{}]\n", all.join(", "));
        CurateConfig::from_toml_str(&text, "c.toml").unwrap();
    }

    #[test]
    fn a_config_file_is_read_checked_and_recorded_by_name_size_and_digest() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curate.toml");
        let text = "[episode]\nmin_segment_frames = 65\n";
        std::fs::write(&path, text).unwrap();
        let (c, recorded) = CurateConfig::read(&path).unwrap();
        assert_eq!(c.episode.min_segment_frames, 65);
        assert_eq!(recorded.uri, "curate.toml");
        assert_eq!(recorded.bytes, text.len() as u64);
        assert_eq!(
            recorded.blake3,
            wamdata_manifests::artifact::digest(text.as_bytes())
        );

        let missing = dir.path().join("missing.toml");
        let e = CurateConfig::read(&missing).unwrap_err();
        assert!(matches!(e.kind, ConfigFileErrorKind::Read(_)), "{e:?}");
        assert!(
            e.to_string().starts_with(&format!(
                "cannot read the curate config {}: ",
                missing.display()
            )),
            "{e}"
        );
        std::fs::write(&path, "[episode]\nmax_removed = 0.5\n").unwrap();
        let e = CurateConfig::read(&path).unwrap_err();
        assert!(matches!(e.kind, ConfigFileErrorKind::Parse(_)), "{e:?}");
        assert!(
            e.to_string().starts_with(&format!("{}: ", path.display())),
            "{e}"
        );
    }
}
