//! Large synthetic manifests for the memory checks of the `faults` bench: a curated manifest of
//! any number of episodes, written through the `wamdata-manifests` API, that `wamdata mix` and
//! `wamdata stats` accept.

use std::path::Path;

use wamdata_manifests::curated::{
    CURATED_FILE, CuratedRecord, Evidence, FrameRange, Outcome, Removal, write_curated,
};
use wamdata_manifests::episode::SourceType;
use wamdata_manifests::id::EpisodeId;
use wamdata_manifests::reason::Reason;

use crate::faults::Seeded;

/// The sources of the synthetic manifest: name, type, embodiment, target fps.
const SOURCES: [(&str, SourceType, &str, f64); 5] = [
    ("egodex", SourceType::Human, "human", 30.0),
    ("agibot", SourceType::Real, "agibot_g1", 30.0),
    ("robocoin", SourceType::Real, "galaxea_r1_lite", 30.0),
    ("droid", SourceType::Real, "franka", 15.0),
    ("interndata", SourceType::Sim, "franka_sim", 30.0),
];

/// `n` curated rows over the five sources (20 sub-datasets each), 150–1,350 frames per episode,
/// about 70 % kept whole, 20 % trimmed (an idle head and a jerk outlier cut out), 10 % dropped;
/// sorted by episode id as the curate job writes them. Deterministic in `seed`.
pub fn synth_curated(n: usize, seed: u64) -> Vec<CuratedRecord> {
    let mut rng = Seeded(seed);
    let mut rows: Vec<CuratedRecord> = (0..n)
        .map(|i| {
            let (source, st, emb, fps) = SOURCES[i % SOURCES.len()];
            let sub = format!("{source}_task_{:02}", (i / SOURCES.len()) % 20);
            let native = format!("chunk-{:03}/episode_{i:07}", i / 1000);
            let id = EpisodeId::derive(source, &native).expect("a valid source name");
            let frames = 150 + rng.next_u64() % 1200;
            let mut r = CuratedRecord::kept_whole(id, source, &sub, emb, st, fps, frames);
            match rng.next_u64() % 10 {
                0 => {
                    r.outcome = Outcome::Dropped;
                    r.drop_reason = Some(Reason::FrozenFrames);
                    r.segments.clear();
                    r.evidence.push(Evidence {
                        name: "vision.frozen_frames.run".into(),
                        value: frames as f64,
                    });
                }
                1 | 2 => {
                    let head = 10 + frames / 10;
                    let (a, b) = (frames / 2, frames / 2 + 5);
                    r.outcome = Outcome::Trimmed;
                    r.segments = vec![
                        FrameRange {
                            start: head,
                            end: a,
                        },
                        FrameRange {
                            start: b,
                            end: frames,
                        },
                    ];
                    r.removed = vec![
                        Removal {
                            range: FrameRange {
                                start: 0,
                                end: head,
                            },
                            reason: Reason::IdleHead,
                            camera: None,
                        },
                        Removal {
                            range: FrameRange { start: a, end: b },
                            reason: Reason::JerkOutlier,
                            camera: None,
                        },
                    ];
                    r.evidence.push(Evidence {
                        name: "signal.jerk_outlier.z".into(),
                        value: 9.5,
                    });
                }
                _ => {}
            }
            r
        })
        .collect();
    rows.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
    rows
}

/// Writes `rows` as `dir/curated.parquet` (the directory is created); the file's size.
pub fn write_curated_dir(dir: &Path, rows: &[CuratedRecord]) -> u64 {
    std::fs::create_dir_all(dir).expect("create the directory");
    let bytes = write_curated(rows, CURATED_FILE).expect("valid rows");
    std::fs::write(dir.join(CURATED_FILE), &bytes).expect("write curated.parquet");
    bytes.len() as u64
}
