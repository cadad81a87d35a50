//! `shard.toml`: the settings of `wamdata shard` (every field optional; unknown keys are
//! errors). The clip geometry is not here: it comes from the plan (`plan.json`) so that the
//! shard set's windows are the windows the plan counted.
//!
//! ```toml
//! max_shard_bytes = 268435456   # a shard is closed before it would pass this (one segment never splits)
//!
//! [frame_codec]                 # how canvas frames are stored (docs/shard-format.md)
//! kind = "h264"                 # per-phase H.264 streams: crf, preset, gop
//! crf = 23
//! preset = "veryfast"
//! gop = 4                       # keyframe every 4 frames of a phase stream
//! # kind = "jpeg", quality = 90  # one baseline JPEG per frame
//!
//! [canvas]
//! width = 384
//! height = 320
//! head_height = 192
//! fit = "cover"                 # or "letterbox"
//! ```

use serde::{Deserialize, Serialize};
use wamdata_manifests::stats::StatsConfig;

use crate::canvas::CanvasConfig;

/// How canvas frames are stored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FrameCodecConfig {
    /// One baseline JPEG per frame: a window decodes exactly its `T` frames.
    Jpeg {
        /// JPEG quality (1..=100).
        quality: u8,
    },
    /// One H.264 stream per phase of the video stride, keyframes every `gop` frames of a
    /// phase: a window decodes its `T` frames plus at most `gop − 1` before them.
    H264 {
        /// x264 constant rate factor (0..=51).
        crf: u8,
        /// x264 preset (`ultrafast` … `placebo`).
        preset: String,
        /// Keyframe interval inside a phase stream (1 = intra only).
        gop: u32,
    },
}

impl Default for FrameCodecConfig {
    fn default() -> Self {
        FrameCodecConfig::H264 {
            crf: 23,
            preset: "veryfast".into(),
            gop: 4,
        }
    }
}

/// The settings of a shard-set write. Recorded in the index and in `wamdata.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShardConfig {
    /// A shard is closed before adding a segment would take it past this many bytes; a segment
    /// larger than the bound gets a shard of its own. Segments never split across shards.
    pub max_shard_bytes: u64,
    /// How canvas frames are stored.
    pub frame_codec: FrameCodecConfig,
    /// The canvas.
    pub canvas: CanvasConfig,
    /// Settings of the normalisation-statistics accumulators.
    pub stats: StatsConfig,
    /// Decoder threads per camera stream while writing (episodes are decoded in parallel, one
    /// per worker thread, so 1 is right on few cores).
    pub decoder_threads: usize,
}

impl Default for ShardConfig {
    fn default() -> Self {
        ShardConfig {
            max_shard_bytes: 256 << 20,
            frame_codec: FrameCodecConfig::default(),
            canvas: CanvasConfig::default(),
            stats: StatsConfig::default(),
            decoder_threads: 1,
        }
    }
}

/// What is wrong with a shard config.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML, an unknown key or a value of the wrong type.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// A value outside its range: the message names the field, the value and the range.
    #[error("{0}")]
    Value(String),
    /// A value of `[canvas]` outside its range.
    #[error("canvas: {0}")]
    Canvas(Box<ConfigError>),
}

impl ShardConfig {
    /// Parses `shard.toml` text.
    pub fn from_toml_str(text: &str) -> Result<ShardConfig, ConfigError> {
        let cfg: ShardConfig = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.max_shard_bytes < 4096 {
            return Err(ConfigError::Value(format!(
                "max_shard_bytes {} is below 4096",
                self.max_shard_bytes
            )));
        }
        match &self.frame_codec {
            FrameCodecConfig::Jpeg { quality } => {
                if !(1..=100).contains(quality) {
                    return Err(ConfigError::Value(format!(
                        "frame_codec.quality {quality} is outside 1..=100"
                    )));
                }
            }
            FrameCodecConfig::H264 { crf, preset, gop } => {
                if *crf > 51 {
                    return Err(ConfigError::Value(format!(
                        "frame_codec.crf {crf} is above 51"
                    )));
                }
                const PRESETS: &[&str] = &[
                    "ultrafast",
                    "superfast",
                    "veryfast",
                    "faster",
                    "fast",
                    "medium",
                    "slow",
                    "slower",
                    "veryslow",
                    "placebo",
                ];
                if !PRESETS.contains(&preset.as_str()) {
                    return Err(ConfigError::Value(format!(
                        "frame_codec.preset '{preset}' is not an x264 preset ({})",
                        PRESETS.join(", ")
                    )));
                }
                if *gop == 0 || *gop > 1024 {
                    return Err(ConfigError::Value(format!(
                        "frame_codec.gop {gop} is outside 1..=1024"
                    )));
                }
                if !self.canvas.width.is_multiple_of(2) || !self.canvas.height.is_multiple_of(2) {
                    return Err(ConfigError::Value(format!(
                        "canvas {}x{}: H.264 (yuv420p) needs an even width and height",
                        self.canvas.width, self.canvas.height
                    )));
                }
            }
        }
        if self.decoder_threads > 64 {
            return Err(ConfigError::Value(format!(
                "decoder_threads {} is above 64",
                self.decoder_threads
            )));
        }
        self.canvas
            .validate()
            .map_err(|e| ConfigError::Canvas(Box::new(e)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_partial_configs_and_refuses_unknown_keys() {
        let c = ShardConfig::from_toml_str(
            "[frame_codec]\nkind = \"jpeg\"\nquality = 80\n[canvas]\nfit = \"letterbox\"\n",
        )
        .unwrap();
        assert_eq!(c.frame_codec, FrameCodecConfig::Jpeg { quality: 80 });
        assert_eq!(c.canvas.fit, crate::canvas::Fit::Letterbox);
        assert_eq!(c.canvas.width, 384);
        assert!(ShardConfig::from_toml_str("jpeg_qualty = 80").is_err());
        let e =
            ShardConfig::from_toml_str("[frame_codec]\nkind = \"jpeg\"\nquality = 0").unwrap_err();
        assert!(e.to_string().contains("frame_codec.quality"), "{e}");
        let e = ShardConfig::from_toml_str(
            "[frame_codec]\nkind = \"h264\"\ncrf = 23\npreset = \"fastest\"\ngop = 4",
        )
        .unwrap_err();
        assert!(e.to_string().contains("frame_codec.preset"), "{e}");
        assert_eq!(
            ShardConfig::from_toml_str("").unwrap(),
            ShardConfig::default()
        );
        let e = ShardConfig::from_toml_str("[canvas]\nhead_height = 400").unwrap_err();
        assert!(e.to_string().contains("head_height"), "{e}");
    }
}
