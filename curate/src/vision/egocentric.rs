//! The egocentric rules of SPEC §4: `HandsOutOfView` (from the per-joint hand-pose confidences
//! of an EgoDex HDF5 file) and `InvalidLanguage` (the episode's resolved annotation).

use std::path::Path;

use serde::{Deserialize, Serialize};
use wamdata_manifests::curated::FrameRange;

/// Per-frame, per-joint hand-tracking confidences of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct HandConfidences {
    /// Frames.
    pub frames: usize,
    /// `(joint name, confidence per frame)` of the left hand's joints (`left…`).
    pub left: Vec<(String, Vec<f32>)>,
    /// The same for the right hand (`right…`).
    pub right: Vec<(String, Vec<f32>)>,
}

/// An HDF5 file whose confidences cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot read the hand confidences ({what}): {message}")]
pub struct HandsError {
    /// The file.
    pub path: String,
    /// The dataset or group.
    pub what: String,
    /// Why.
    pub message: String,
}

/// Reads `confidences/<joint>` (one float per frame) of an EgoDex file; joints are split into
/// hands by their `left` / `right` prefix, sorted by name.
pub fn read_confidences(path: &Path) -> Result<HandConfidences, HandsError> {
    let err = |what: &str, e: String| HandsError {
        path: path.display().to_string(),
        what: what.to_string(),
        message: e,
    };
    hdf5::sync::sync(|| {
        let f = hdf5::File::open(path).map_err(|e| err("<file>", e.to_string()))?;
        let g = f
            .group("confidences")
            .map_err(|e| err("confidences", e.to_string()))?;
        let mut names = g
            .member_names()
            .map_err(|e| err("confidences", e.to_string()))?;
        names.sort();
        let mut out = HandConfidences {
            frames: 0,
            left: Vec::new(),
            right: Vec::new(),
        };
        for name in names {
            let what = format!("confidences/{name}");
            let ds = g.dataset(&name).map_err(|e| err(&what, e.to_string()))?;
            let v: Vec<f32> = ds
                .read_raw::<f32>()
                .map_err(|e| err(&what, e.to_string()))?;
            if out.frames != 0 && v.len() != out.frames {
                return Err(err(
                    &what,
                    format!("{} frames, other joints have {}", v.len(), out.frames),
                ));
            }
            out.frames = v.len();
            if name.starts_with("left") {
                out.left.push((name, v));
            } else if name.starts_with("right") {
                out.right.push((name, v));
            }
        }
        Ok(out)
    })
}

/// `HandsOutOfView`: frames where fewer than `min_hands` hands are in view, in runs of at least
/// `min_run`. A hand is in view on a frame when at least `min_joint_fraction` of its joints are
/// tracked with confidence ≥ `min_confidence` (EgoDex marks joints outside the image with a
/// confidence near 0; the sample's 0.003 vs 0.93).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandsOutOfView {
    /// A joint counts as tracked from this confidence.
    pub min_confidence: f32,
    /// Fraction of a hand's joints that must be tracked.
    pub min_joint_fraction: f32,
    /// Hands that must be in view (1: removed when both hands are out).
    pub min_hands: usize,
    /// Shortest run removed (5 frames ≈ 0.17 s at 30 fps).
    pub min_run: usize,
}

impl Default for HandsOutOfView {
    fn default() -> Self {
        HandsOutOfView {
            min_confidence: 0.5,
            min_joint_fraction: 0.5,
            min_hands: 1,
            min_run: 5,
        }
    }
}

impl HandsOutOfView {
    fn in_view(&self, joints: &[(String, Vec<f32>)], k: usize) -> bool {
        if joints.is_empty() {
            return false;
        }
        let tracked = joints
            .iter()
            .filter(|(_, v)| v[k] >= self.min_confidence)
            .count();
        tracked as f32 >= self.min_joint_fraction * joints.len() as f32
    }

    /// Native frame intervals to remove, sorted and disjoint.
    pub fn detect(&self, c: &HandConfidences) -> Vec<FrameRange> {
        let mut out = Vec::new();
        let mut start = None;
        for k in 0..=c.frames {
            let out_of_view = k < c.frames
                && (self.in_view(&c.left, k) as usize + self.in_view(&c.right, k) as usize)
                    < self.min_hands;
            match (out_of_view, start) {
                (true, None) => start = Some(k),
                (false, Some(s)) => {
                    if k - s >= self.min_run.max(1) {
                        out.push(FrameRange {
                            start: s as u64,
                            end: k as u64,
                        });
                    }
                    start = None;
                }
                _ => {}
            }
        }
        out
    }
}

/// `InvalidLanguage`: an annotation that is empty, a placeholder, or not text. The episode is
/// dropped (SPEC §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InvalidLanguage {
    /// Fewest letters a valid annotation has.
    pub min_letters: usize,
    /// Lowest share of letters and spaces among the characters (binary junk, numbers only).
    pub min_text_fraction: f32,
    /// Placeholders (compared case-insensitively after trimming).
    pub placeholders: Vec<String>,
}

impl Default for InvalidLanguage {
    fn default() -> Self {
        InvalidLanguage {
            min_letters: 3,
            min_text_fraction: 0.6,
            placeholders: [
                "n/a",
                "na",
                "none",
                "null",
                "nil",
                "nan",
                "todo",
                "tbd",
                "placeholder",
                "unknown",
                "empty",
                "test",
                "xxx",
                "...",
                "-",
                "description",
                "task",
            ]
            .into_iter()
            .map(String::from)
            .collect(),
        }
    }
}

impl InvalidLanguage {
    /// Whether `text` is invalid, and why (for the evidence).
    pub fn check(&self, text: &str) -> Option<&'static str> {
        let t = text.trim();
        if t.is_empty() {
            return Some("empty");
        }
        if t.chars().any(|c| c.is_control() && !c.is_whitespace()) {
            return Some("control characters");
        }
        let lower = t.to_lowercase();
        if self.placeholders.contains(&lower)
            || (lower.starts_with('<') && lower.ends_with('>'))
            || (lower.starts_with('{') && lower.ends_with('}'))
        {
            return Some("placeholder");
        }
        let n = t.chars().count();
        let letters = t.chars().filter(|c| c.is_alphabetic()).count();
        let texty = t
            .chars()
            .filter(|c| c.is_alphabetic() || c.is_whitespace())
            .count();
        if letters < self.min_letters || (texty as f32) < self.min_text_fraction * n as f32 {
            return Some("not text");
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hands(left: &[f32], right: &[f32]) -> HandConfidences {
        let j = |v: &[f32], p: &str| {
            (0..4)
                .map(|k| (format!("{p}Joint{k}"), v.to_vec()))
                .collect::<Vec<_>>()
        };
        HandConfidences {
            frames: left.len(),
            left: j(left, "left"),
            right: j(right, "right"),
        }
    }

    #[test]
    fn both_hands_out_is_removed_one_hand_is_not() {
        let mut l = vec![0.93; 60];
        let mut r = vec![0.93; 60];
        for k in 20..40 {
            l[k] = 0.003;
            r[k] = 0.003;
        }
        for k in 45..60 {
            r[k] = 0.003;
        }
        // A 3-frame dropout is below min_run.
        for k in 5..8 {
            l[k] = 0.003;
            r[k] = 0.003;
        }
        let got = HandsOutOfView::default().detect(&hands(&l, &r));
        assert_eq!(got, vec![FrameRange { start: 20, end: 40 }]);
    }

    #[test]
    fn language() {
        let rule = InvalidLanguage::default();
        for bad in [
            "",
            "   ",
            "N/A",
            "<placeholder>",
            "1234 5678",
            "\u{1}\u{2}abc",
            "ok",
        ] {
            assert!(rule.check(bad).is_some(), "{bad:?}");
        }
        for good in [
            "Pick up the cup and place it on the plate.",
            "fold the towel in half",
            "Falte das Handtuch",
        ] {
            assert_eq!(rule.check(good), None, "{good:?}");
        }
    }
}
