//! One writer per source, in its native layout; shared helpers for video files, file-level
//! defects and the truth of an episode.

pub mod agibot;
pub mod droid;
pub mod egocentric;
pub mod interndata;
pub mod lerobot_robot;
pub mod robocoin;
pub mod so101;

use std::path::{Path, PathBuf};

use wamdata_manifests::EpisodeId;
use wamdata_manifests::ground_truth::{TruthEpisode, TruthRange};
use wamdata_manifests::resample::resample;
use wamdata_media::video::{EncodeConfig, VideoCodec, VideoWriter};

use crate::case::{Case, Effect, Scale, expected_outcome};
use crate::error::{SampleError, SampleErrorKind};
use crate::robot::TruthParts;

/// What every source writer is given.
#[derive(Debug, Clone)]
pub struct Ctx {
    /// The sample root (`--out`).
    pub out: PathBuf,
    /// The seed.
    pub seed: u64,
    /// The scale.
    pub scale: Scale,
}

impl Ctx {
    /// `out/<rel>`, with its parent directories created.
    pub fn file(&self, rel: &str) -> Result<PathBuf, SampleError> {
        let p = self.out.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|e| SampleError::new(parent, e))?;
        }
        Ok(p)
    }
}

/// Encodes `n` frames of `w`×`h` from `render(i, buf)` into `path`, with the media defaults
/// (lossy: x264 CRF 23 with a one-second GOP; planted frame repeats go through the codec as a
/// real recording's would, docs/sample-data.md).
pub fn write_video(
    path: &Path,
    codec: VideoCodec,
    (w, h): (u32, u32),
    fps: u32,
    n: usize,
    render: impl Fn(usize, &mut [u8]),
) -> Result<(), SampleError> {
    let cfg = EncodeConfig::new(codec, w, h, fps);
    let media = |e: wamdata_media::MediaError| {
        SampleError::new(path, SampleErrorKind::Media(e.to_string()))
    };
    let mut writer = VideoWriter::create(path, &cfg).map_err(media)?;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    for i in 0..n {
        render(i, &mut buf);
        writer.push_rgb(&buf).map_err(media)?;
    }
    writer.finish().map_err(media)?;
    Ok(())
}

/// Applies the file-level defects of `case` (truncation, zeroed sample data) to the head video.
pub fn damage_video(case: &Case, path: &Path) -> Result<(), SampleError> {
    for p in &case.items {
        match p.effect {
            Effect::Truncate(keep) => {
                let bytes = std::fs::read(path).map_err(|e| SampleError::new(path, e))?;
                let cut = (bytes.len() as f64 * keep) as usize;
                std::fs::write(path, &bytes[..cut]).map_err(|e| SampleError::new(path, e))?;
            }
            Effect::Corrupt(frac) => {
                let mut bytes = std::fs::read(path).map_err(|e| SampleError::new(path, e))?;
                let (start, len) = mdat_payload(&bytes).ok_or_else(|| {
                    SampleError::new(
                        path,
                        SampleErrorKind::Invalid("no mdat box to corrupt".into()),
                    )
                })?;
                let span = (len as f64 * frac) as usize;
                let from = start + (len - span) / 2;
                bytes[from..from + span].fill(0);
                std::fs::write(path, &bytes).map_err(|e| SampleError::new(path, e))?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// The payload (offset, length) of the top-level `mdat` box of an MP4.
fn mdat_payload(b: &[u8]) -> Option<(usize, usize)> {
    let mut at = 0usize;
    while at + 8 <= b.len() {
        let size = u32::from_be_bytes(b[at..at + 4].try_into().ok()?) as usize;
        let kind = &b[at + 4..at + 8];
        let (header, size) = if size == 1 {
            (
                16,
                u64::from_be_bytes(b.get(at + 8..at + 16)?.try_into().ok()?) as usize,
            )
        } else if size == 0 {
            (8, b.len() - at)
        } else {
            (8, size)
        };
        if size < header {
            return None;
        }
        if kind == b"mdat" {
            return Some((at + header, size - header));
        }
        at += size;
    }
    None
}

/// Everything needed to write one episode's truth.
pub struct TruthInput<'a> {
    /// Source name.
    pub source: &'a str,
    /// Sub-dataset name.
    pub sub_dataset: &'a str,
    /// Native id (docs/sample-data.md).
    pub native_id: String,
    /// Native frame rate.
    pub native_fps: f64,
    /// Target frame rate.
    pub target_fps: f64,
    /// Native sample times (s from the start) shared by the video frames and the rows.
    pub ts: &'a [f64],
}

/// The target grid's native picks for `ts`.
pub fn grid(ts: &[f64], target_fps: f64, native_fps: f64) -> Vec<usize> {
    resample(ts, target_fps, 0.5 / native_fps)
        .map(|r| r.source_index)
        .unwrap_or_default()
}

/// Assembles a [`TruthEpisode`].
pub fn truth_episode(input: TruthInput<'_>, parts: TruthParts) -> TruthEpisode {
    let source_index = grid(input.ts, input.target_fps, input.native_fps);
    let target_frames = source_index.len() as u64;
    let removed: Vec<TruthRange> = parts.removed;
    let (outcome, reason, removed) =
        expected_outcome(target_frames, removed, parts.drop, parts.frozen_frames);
    let episode_id = EpisodeId::derive(input.source, &input.native_id)
        .expect("source names of the sample are valid")
        .as_str()
        .to_string();
    TruthEpisode {
        source: input.source.to_string(),
        sub_dataset: input.sub_dataset.to_string(),
        native_id: input.native_id,
        episode_id,
        native_fps: input.native_fps,
        target_fps: input.target_fps,
        native_frames: input.ts.len() as u64,
        target_frames,
        outcome,
        reason,
        removed,
        defects: parts.defects,
    }
}

/// Runs `f` over `items` on the rayon pool, keeping input order and the first error.
pub fn par_map<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R, SampleError> + Sync + Send,
) -> Result<Vec<R>, SampleError> {
    use rayon::prelude::*;
    items.par_iter().map(f).collect()
}

/// The video codec for LeRobot sources: AV1 where the system FFmpeg can encode it (as LeRobot
/// does), else H.264.
pub fn lerobot_codec() -> VideoCodec {
    if VideoCodec::Av1.available() {
        VideoCodec::Av1
    } else {
        VideoCodec::H264
    }
}
