//! `ground_truth.json`: what cleaning must find in a generated sample (`wamdata sample-data`).
//!
//! For every episode the sample holds, the expected outcome (kept; trimmed with the removed
//! ranges and their reasons; dropped with its reason; or rejected at ingest) and every planted
//! defect with its strength — including near-threshold cases that must *not* fire
//! (`expect: null`). Curation is scored against it (precision and recall per rule).
//!
//! Frame ranges of expected removals are on the episode's **target-fps grid** (the grid of the
//! curated manifest); planted defects are also given on the native grid and in seconds, since
//! detection happens on decoded native frames. A boundary may differ by one target frame after
//! resampling; consumers compare with that tolerance.

use serde::{Deserialize, Serialize};

use crate::curated::FrameRange;
use crate::reason::Reason;

/// The `format` value of the file.
pub const GROUND_TRUTH_FORMAT: &str = "wamdata-ground-truth";
/// The version of the layout below.
pub const GROUND_TRUTH_VERSION: u32 = 1;
/// The file name inside a sample directory.
pub const GROUND_TRUTH_FILE: &str = "ground_truth.json";

/// The expected fate of one input episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthOutcome {
    /// Every frame kept.
    Kept,
    /// Some ranges removed (`removed`), the rest kept.
    Trimmed,
    /// The whole episode dropped by curation (`reason`).
    Dropped,
    /// Refused at ingest (`reason` is an `ingest.*` code): never reaches the episode manifest.
    Rejected,
}

/// A range that curation must remove.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthRange {
    /// Frames on the target-fps grid.
    pub frames: FrameRange,
    /// Why.
    pub reason: Reason,
    /// The camera role the defect is on, when it is a vision defect of one camera.
    pub camera: Option<String>,
}

/// A defect (or a near-threshold non-defect) planted in an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantedDefect {
    /// A short name from docs/sample-data.md (`black_frames`, `flicker_mild`, …).
    pub kind: String,
    /// Frames on the native grid (as decoded from the stored video / signal).
    pub native: FrameRange,
    /// The same span in seconds from the episode start, `[start, end)`.
    pub seconds: [f64; 2],
    /// The strength of the defect in `unit` (e.g. mean luma 6, gain 2.5, ratio 4.0).
    pub strength: f64,
    /// What `strength` measures.
    pub unit: String,
    /// The camera role it is on (`None`: all cameras, or a signal defect).
    pub camera: Option<String>,
    /// The reason the rule must report, or `None` for a near-threshold case that must not fire.
    pub expect: Option<Reason>,
}

/// The truth about one episode of the sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthEpisode {
    /// Source name (`agibot`, …).
    pub source: String,
    /// Sub-dataset (embodiment, task family), as the ingest config names it.
    pub sub_dataset: String,
    /// The native id the ingestor derives (docs/sample-data.md gives the rule per source).
    pub native_id: String,
    /// `EpisodeId::derive(source, native_id)`.
    pub episode_id: String,
    /// Native frame rate.
    pub native_fps: f64,
    /// The recipe's target frame rate for the source.
    pub target_fps: f64,
    /// Frames stored natively (table rows).
    pub native_frames: u64,
    /// Frames on the target grid after resampling.
    pub target_frames: u64,
    /// The expected outcome.
    pub outcome: TruthOutcome,
    /// The drop / reject reason (`Dropped`, `Rejected`).
    pub reason: Option<Reason>,
    /// Expected removed ranges (`Trimmed`; also listed for `Dropped` where they cause the drop).
    pub removed: Vec<TruthRange>,
    /// Everything planted, near misses included.
    pub defects: Vec<PlantedDefect>,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Always [`GROUND_TRUTH_FORMAT`].
    pub format: String,
    /// Always [`GROUND_TRUTH_VERSION`] for files this version writes.
    pub format_version: u32,
    /// The generator seed.
    pub seed: u64,
    /// The scale (`tiny`, `small`, `medium`).
    pub scale: String,
    /// Every episode, sorted by `episode_id`.
    pub episodes: Vec<TruthEpisode>,
}

/// A ground-truth file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    /// Not JSON of this shape.
    #[error("{file}: not a ground-truth file: {message}")]
    Parse {
        /// The file.
        file: String,
        /// What serde said.
        message: String,
    },
    /// Another format, or a newer version.
    #[error(
        "{file}: format '{format}' version {version} is not readable by this version (want '{GROUND_TRUTH_FORMAT}' ≤ {GROUND_TRUTH_VERSION})"
    )]
    Version {
        /// The file.
        file: String,
        /// Its format.
        format: String,
        /// Its version.
        version: u32,
    },
}

impl GroundTruth {
    /// Serialises with sorted episodes and a trailing newline (byte-stable).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("ground truth serialises");
        s.push('\n');
        s
    }

    /// Parses and checks the format and version; `file` names it in errors.
    pub fn from_json(bytes: &[u8], file: &str) -> Result<GroundTruth, GroundTruthError> {
        let gt: GroundTruth =
            serde_json::from_slice(bytes).map_err(|e| GroundTruthError::Parse {
                file: file.to_string(),
                message: e.to_string(),
            })?;
        if gt.format != GROUND_TRUTH_FORMAT || gt.format_version > GROUND_TRUTH_VERSION {
            return Err(GroundTruthError::Version {
                file: file.to_string(),
                format: gt.format,
                version: gt.format_version,
            });
        }
        Ok(gt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> GroundTruth {
        GroundTruth {
            format: GROUND_TRUTH_FORMAT.into(),
            format_version: GROUND_TRUTH_VERSION,
            seed: 7,
            scale: "tiny".into(),
            episodes: vec![TruthEpisode {
                source: "agibot".into(),
                sub_dataset: "task_327".into(),
                native_id: "327/685001".into(),
                episode_id: crate::EpisodeId::derive("agibot", "327/685001")
                    .unwrap()
                    .as_str()
                    .to_string(),
                native_fps: 30.0,
                target_fps: 15.0,
                native_frames: 300,
                target_frames: 150,
                outcome: TruthOutcome::Trimmed,
                reason: None,
                removed: vec![TruthRange {
                    frames: FrameRange { start: 0, end: 20 },
                    reason: Reason::IdleHead,
                    camera: None,
                }],
                defects: vec![PlantedDefect {
                    kind: "idle_head".into(),
                    native: FrameRange { start: 0, end: 40 },
                    seconds: [0.0, 1.3333],
                    strength: 0.004,
                    unit: "m/s".into(),
                    camera: None,
                    expect: Some(Reason::IdleHead),
                }],
            }],
        }
    }

    #[test]
    fn round_trips_and_names_reasons_by_code() {
        let gt = sample();
        let json = gt.to_json();
        assert!(json.contains("\"signal.idle_head\""), "{json}");
        assert!(json.contains("\"trimmed\""));
        assert_eq!(
            GroundTruth::from_json(json.as_bytes(), "gt.json").unwrap(),
            gt
        );
    }

    #[test]
    fn refuses_other_formats_and_newer_versions() {
        let mut gt = sample();
        gt.format_version = GROUND_TRUTH_VERSION + 1;
        let e = GroundTruth::from_json(gt.to_json().as_bytes(), "x/gt.json").unwrap_err();
        assert!(e.to_string().contains("x/gt.json"), "{e}");
        let e = GroundTruth::from_json(b"{\"a\":1}", "y.json").unwrap_err();
        assert!(
            e.to_string().starts_with("y.json: not a ground-truth file"),
            "{e}"
        );
    }
}
