//! Clip geometry (SPEC §6): a sample is a clip window of `frames` frames taken every
//! `video_stride` frames of the target-fps grid, so it spans `(frames − 1) · video_stride + 1`
//! frames; windows start every `window_stride` frames wherever a full span fits inside one kept
//! segment (no padding, never across a cut). The action chunk of `action_horizon` steps at
//! `action_stride` starts at the window's first frame and must fit inside the span.

use serde::{Deserialize, Serialize};

use crate::table::InvalidRecord;

/// The clip geometry, recorded with every plan and shard set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipGeometry {
    /// Frames per clip (T).
    pub frames: u32,
    /// Stride between clip frames on the target-fps grid.
    pub video_stride: u32,
    /// Stride between window starts.
    pub window_stride: u32,
    /// Action steps per chunk (H).
    pub action_horizon: u32,
    /// Stride between action steps.
    pub action_stride: u32,
}

impl Default for ClipGeometry {
    /// The recipe's geometry: T = 33 at video stride 4 (129 frames), window stride 1, H = 32.
    fn default() -> Self {
        ClipGeometry {
            frames: 33,
            video_stride: 4,
            window_stride: 1,
            action_horizon: 32,
            action_stride: 1,
        }
    }
}

impl ClipGeometry {
    /// Frames a window spans on the target-fps grid.
    pub fn span(&self) -> u64 {
        u64::from(self.frames.saturating_sub(1)) * u64::from(self.video_stride) + 1
    }

    /// Checks that every stride is positive and the action chunk fits inside the span.
    pub fn validate(&self) -> Result<(), InvalidRecord> {
        if self.frames == 0
            || self.video_stride == 0
            || self.window_stride == 0
            || self.action_horizon == 0
            || self.action_stride == 0
        {
            return Err(InvalidRecord::from(
                "clip geometry values must all be at least 1".to_string(),
            ));
        }
        let action_span = u64::from(self.action_horizon - 1) * u64::from(self.action_stride) + 1;
        if action_span > self.span() {
            return Err(InvalidRecord::from(format!(
                "the action chunk spans {action_span} frames, more than the clip's {}",
                self.span()
            )));
        }
        Ok(())
    }

    /// Number of windows in a kept segment of `len` frames.
    pub fn windows_in(&self, len: u64) -> u64 {
        let span = self.span();
        if len < span {
            0
        } else {
            (len - span) / u64::from(self.window_stride) + 1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipe_geometry() {
        let g = ClipGeometry::default();
        assert_eq!(g.span(), 129);
        assert!(g.validate().is_ok());
        assert_eq!(g.windows_in(128), 0);
        assert_eq!(g.windows_in(129), 1);
        assert_eq!(g.windows_in(300), 172);
        let g2 = ClipGeometry {
            window_stride: 10,
            ..g
        };
        assert_eq!(g2.windows_in(129 + 25), 3);
        let bad = ClipGeometry {
            action_horizon: 200,
            ..g
        };
        assert!(bad.validate().is_err());
    }
}
