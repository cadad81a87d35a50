//! One episode's curation: the vision rules on every camera, the egocentric rules, the signal
//! rules (robot sources), the visual cross-check, episode deletion (SPEC §4 step 4) and the
//! splitting of what is left into segments — from measurements only (metric rows, the signal
//! table, hand confidences, the robot's calibration), so the decision is a pure function that
//! the batch runner can re-run without decoding.
//!
//! **Precedence.** A frame several rules remove keeps every removal in `removed` (with its
//! reason and camera) except where a later step *explains* an earlier finding: the visual
//! cross-check withdraws `vision.frozen_frames` where the robot itself is still (a still scene
//! decodes as a frozen picture) and replaces it with `signal.sensor_jitter` where the state
//! trembles in front of a still picture. Drop reasons are checked in the SPEC's order: vision
//! (`vision.undecodable`, `vision.invalid_language`), integrity (`signal.untracked_state`,
//! `signal.misaligned`), the cross-check (`signal.frozen_camera`), then deletion
//! (`curate.mostly_frozen`, `curate.excessive_removal`); the first that fires is the reason.
//!
//! **Segments (splicing).** Removing frames mid-episode would join non-adjacent frames, so a
//! mid-episode removal splits the episode: the kept frames form maximal runs, each a segment,
//! and later stages never make a clip across a cut. A run shorter than `min_segment_frames`
//! (default 129, the span of the recipe's 33-frame clip at stride 4: a shorter segment holds no
//! clip window) is removed too, as `curate.segment_too_short`; an episode left without any
//! segment is dropped with that reason.

use serde::{Deserialize, Serialize};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::{CuratedRecord, Evidence, FrameRange, Outcome, Removal};
use wamdata_manifests::episode::{CameraRole, EpisodeRecord, SourceType};
use wamdata_manifests::signals::SignalTable;

use crate::config::CurateConfig;
use crate::signal::calibrate::Calibration;
use crate::signal::kinematics::Kinematics;
use crate::vision::decode::StreamMetrics;
use crate::vision::egocentric::HandConfidences;
use crate::vision::rules::{Finding, VisionRule, to_target_grid};

/// Evidence (value 1) of a robot episode whose signal rules ran (SPEC §4 signal level).
pub const EVIDENCE_SIGNAL_RAN: &str = "signal.rules_ran";
/// Evidence (value 1) of a robot episode whose signal rules could not run: its state maps no
/// end-effector position (slots 0–2 or 34–36), which integrity, idle trimming, the jerk/spike
/// screen and the visual cross-check all need.
pub const EVIDENCE_SIGNAL_SKIPPED_NO_POSE: &str = "signal.rules_skipped_no_pose";

/// Episode deletion and segment rules (`[episode]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeRules {
    /// Dropped (`curate.excessive_removal`) when more than this fraction of its frames is removed.
    pub max_removed_fraction: f64,
    /// Dropped (`curate.mostly_frozen`) when the head camera is frozen on this fraction or more.
    pub mostly_frozen_fraction: f64,
    /// Segments shorter than this are removed (`curate.segment_too_short`).
    pub min_segment_frames: u64,
}

impl Default for EpisodeRules {
    fn default() -> Self {
        EpisodeRules {
            max_removed_fraction: 0.70,
            mostly_frozen_fraction: 0.90,
            min_segment_frames: wamdata_manifests::clip::ClipGeometry::default().span(),
        }
    }
}

impl EpisodeRules {
    /// `EpisodeDeletion` (SPEC §4 step 4): the drop, if any, of an episode whose head camera is
    /// frozen on `frozen_fraction` of its frames and which lost `removed_fraction` of them to
    /// the rules — `curate.mostly_frozen` first (at or above the limit), then
    /// `curate.excessive_removal` (above the limit).
    pub fn deletion(&self, frozen_fraction: f64, removed_fraction: f64) -> Option<Reason> {
        if frozen_fraction >= self.mostly_frozen_fraction {
            Some(Reason::MostlyFrozen)
        } else if removed_fraction > self.max_removed_fraction {
            Some(Reason::ExcessiveRemoval)
        } else {
            None
        }
    }
}

/// One camera's measurements for one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMeasure {
    /// Its role.
    pub role: CameraRole,
    /// The source's camera name.
    pub name: String,
    /// Episode-local metric rows: row `i` is the episode's native frame `i`, `pts_s` seconds
    /// from the episode's start (`start_s` of the camera record subtracted); a decode failure's
    /// frame is episode-local too.
    pub metrics: StreamMetrics,
    /// Frames of the episode in the stream (the camera record's `num_frames`).
    pub expected: u64,
    /// A still-image sequence (JPEG steps) rather than a video stream: picture and signal share
    /// one record, so the alignment check does not apply.
    pub image_sequence: bool,
}

/// Everything [`curate_episode`] needs.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeInputs<'a> {
    /// The episode's row of the episode manifest.
    pub record: &'a EpisodeRecord,
    /// Its signal table.
    pub signals: &'a SignalTable,
    /// Its cameras, in the record's order.
    pub cameras: &'a [CameraMeasure],
    /// Hand confidences (egocentric sources).
    pub hands: Option<&'a HandConfidences>,
}

/// The head camera's frozen frames (target grid), counted for `curate.mostly_frozen`.
fn frames_in(ranges: &[FrameRange]) -> u64 {
    ranges.iter().map(FrameRange::len).sum()
}

/// Marks `ranges` in a per-frame flag vector.
fn mark(flags: &mut [bool], r: FrameRange) {
    let n = flags.len() as u64;
    for f in r.start.min(n)..r.end.min(n) {
        flags[f as usize] = true;
    }
}

/// Maximal runs of `true`.
pub fn runs_of(flags: &[bool]) -> Vec<FrameRange> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &f) in flags.iter().chain(std::iter::once(&false)).enumerate() {
        match (f, start) {
            (true, None) => start = Some(i as u64),
            (false, Some(s)) => {
                out.push(FrameRange {
                    start: s,
                    end: i as u64,
                });
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// A dropped row.
fn dropped(
    mut row: CuratedRecord,
    reason: Reason,
    removed: Vec<Removal>,
    evidence: Vec<Evidence>,
) -> CuratedRecord {
    row.outcome = Outcome::Dropped;
    row.drop_reason = Some(reason);
    row.segments.clear();
    row.removed = removed;
    row.evidence = evidence;
    row
}

/// The row of an episode whose inputs could not be read (`curate.unreadable_input`): nothing
/// is lost silently, the episode is accounted for as dropped.
pub fn unreadable(record: &EpisodeRecord) -> CuratedRecord {
    dropped(
        base_row(record),
        Reason::UnreadableInput,
        Vec::new(),
        Vec::new(),
    )
}

fn base_row(r: &EpisodeRecord) -> CuratedRecord {
    CuratedRecord::kept_whole(
        r.episode_id.clone(),
        &r.source,
        &r.sub_dataset,
        &r.embodiment,
        r.source_type,
        r.target_fps,
        r.num_target_frames,
    )
}

/// Curates one episode (see the module docs).
pub fn curate_episode(
    inp: &EpisodeInputs<'_>,
    calibration: &Calibration,
    cfg: &CurateConfig,
) -> CuratedRecord {
    let rec = inp.record;
    let n = rec.num_target_frames;
    let row = base_row(rec);
    let grid: Vec<usize> = inp
        .signals
        .native_index
        .iter()
        .map(|&i| i as usize)
        .collect();
    let mut evidence: Vec<Evidence> = Vec::new();
    let mut removed: Vec<Removal> = Vec::new();
    let rules = cfg.vision.build();

    // --- vision, every camera ---------------------------------------------------------------
    let mut head_frozen: Vec<FrameRange> = Vec::new();
    let mut frozen_by_camera: Vec<(String, Vec<FrameRange>)> = Vec::new();
    let mut static_by_camera: Vec<(String, Vec<FrameRange>)> = Vec::new();
    let mut vision_removals: Vec<Removal> = Vec::new();
    for cam in inp.cameras {
        let m = &cam.metrics;
        let native = rules.detect(&m.frames, m.failure.as_ref(), 0, cam.expected);
        let target = to_target_grid(&native, &grid);
        if target.iter().any(|f| f.reason == Reason::Undecodable) {
            let at = m.failure.as_ref().map_or(0, |f| f.frame);
            evidence.push(Evidence {
                name: format!("vision.undecodable.{}.native_frame", cam.name),
                value: at as f64,
            });
            let lost: Vec<Removal> = target
                .iter()
                .filter(|f| f.reason == Reason::Undecodable)
                .map(|f| Removal {
                    range: f.range,
                    reason: f.reason,
                    camera: Some(cam.name.clone()),
                })
                .collect();
            return dropped(row, Reason::Undecodable, lost, evidence);
        }
        // Frozen (the rule: noise-floor runs holding exact repeats) and visually static (the
        // same runs without the exact-repeat test: a still scene, for the cross-check).
        let runs_on_grid = |rule: &crate::vision::rules::FrozenFrames| -> Vec<FrameRange> {
            let native: Vec<Finding> = rule
                .detect(&m.frames)
                .into_iter()
                .map(|range| Finding {
                    range,
                    reason: Reason::FrozenFrames,
                })
                .collect();
            to_target_grid(&native, &grid)
                .into_iter()
                .map(|f| f.range)
                .collect()
        };
        let frozen_target = runs_on_grid(&cfg.vision.frozen);
        let still_rule = crate::vision::rules::FrozenFrames {
            min_exact_fraction: 0.0,
            ..cfg.vision.frozen.clone()
        };
        static_by_camera.push((cam.name.clone(), runs_on_grid(&still_rule)));
        if cam.role == CameraRole::Head {
            head_frozen = frozen_target.clone();
        }
        frozen_by_camera.push((cam.name.clone(), frozen_target));
        if cfg.vision.roles.iter().any(|r| r == cam.role.code()) {
            vision_removals.extend(target.into_iter().map(|f| Removal {
                range: f.range,
                reason: f.reason,
                camera: Some(cam.name.clone()),
            }));
        }
    }

    // --- egocentric ----------------------------------------------------------------------------
    if rec.source_type == SourceType::Human {
        if cfg.egocentric.language.check(&rec.language).is_some() {
            evidence.push(Evidence {
                name: "language.characters".into(),
                value: rec.language.chars().count() as f64,
            });
            return dropped(row, Reason::InvalidLanguage, Vec::new(), evidence);
        }
        if let Some(h) = inp.hands {
            let native: Vec<Finding> = cfg
                .egocentric
                .hands
                .detect(h)
                .into_iter()
                .map(|range| Finding {
                    range,
                    reason: Reason::HandsOutOfView,
                })
                .collect();
            removed.extend(to_target_grid(&native, &grid).into_iter().map(|f| Removal {
                range: f.range,
                reason: f.reason,
                camera: None,
            }));
        }
    }

    // --- signal level, robot sources ----------------------------------------------------------
    let kin = Kinematics::of_state(inp.signals);
    let robot = rec.source_type != SourceType::Human && !kin.arms.is_empty();
    if rec.source_type != SourceType::Human {
        // which way the signal level went, for the report (`signal_rules` per sub-dataset)
        evidence.push(Evidence {
            name: if robot {
                EVIDENCE_SIGNAL_RAN
            } else {
                EVIDENCE_SIGNAL_SKIPPED_NO_POSE
            }
            .into(),
            value: 1.0,
        });
    }
    if robot {
        let sc = &cfg.signal;
        if let Some(r) = sc.integrity.tracking(inp.signals, &mut evidence) {
            return dropped(row, r, Vec::new(), evidence);
        }
        let pts: Vec<Option<Vec<f64>>> = inp
            .cameras
            .iter()
            .map(|c| {
                (!c.image_sequence).then(|| c.metrics.frames.iter().map(|f| f.pts_s).collect())
            })
            .collect();
        let pts_refs: Vec<Option<&[f64]>> = pts.iter().map(|p| p.as_deref()).collect();
        let expected: Vec<u64> = inp.cameras.iter().map(|c| c.expected).collect();
        let mis = sc
            .integrity
            .misaligned_frames(inp.signals, &pts_refs, &expected, rec.native_fps);
        if let Some(r) = sc.integrity.alignment(&mis, &mut evidence) {
            return dropped(row, r, Vec::new(), evidence);
        }
        let th = calibration.robot(&rec.embodiment, &sc.idle);
        evidence.push(Evidence {
            name: "idle.threshold_translation_m".into(),
            value: th.translation_m,
        });
        let (head, tail) = sc.idle.detect(&kin, &th, &mut evidence);
        for (r, reason) in [(head, Reason::IdleHead), (tail, Reason::IdleTail)] {
            if let Some(range) = r {
                removed.push(Removal {
                    range,
                    reason,
                    camera: None,
                });
            }
        }
        let cc = sc.crosscheck.check(
            &kin,
            &th,
            &sc.idle,
            &frozen_by_camera,
            &static_by_camera,
            &mut evidence,
        );
        // Outliers inside sensor jitter are the jitter's.
        for f in sc.outliers.detect(&kin, &mut evidence) {
            if cc
                .jitter
                .iter()
                .any(|j| f.range.start < j.end && j.start < f.range.end)
            {
                continue;
            }
            removed.push(Removal {
                range: f.range,
                reason: f.reason,
                camera: None,
            });
        }
        if let Some(camera) = cc.frozen_camera {
            // the frozen camera's frozen runs, named, as the removal behind the drop
            let runs = frozen_by_camera
                .iter()
                .find(|(name, _)| *name == camera)
                .map(|(_, r)| r.clone())
                .unwrap_or_default();
            let lost = runs
                .into_iter()
                .map(|range| Removal {
                    range,
                    reason: Reason::FrozenCamera,
                    camera: Some(camera.clone()),
                })
                .collect();
            return dropped(row, Reason::FrozenCamera, lost, evidence);
        }
        // Withdraw frozen findings the robot's own stillness or jitter explains.
        let mut explained = vec![false; n as usize];
        for r in cc.still.iter().chain(&cc.jitter) {
            mark(&mut explained, *r);
        }
        vision_removals = subtract(vision_removals, Reason::FrozenFrames, &explained);
        for range in cc.jitter {
            removed.push(Removal {
                range,
                reason: Reason::SensorJitter,
                camera: None,
            });
        }
    }
    removed.extend(vision_removals);
    removed.sort_by(|a, b| {
        (a.range.start, a.range.end, a.reason.code()).cmp(&(
            b.range.start,
            b.range.end,
            b.reason.code(),
        ))
    });

    // --- deletion (step 4) ------------------------------------------------------------------
    let nf = n.max(1) as f64;
    let frozen_frac = frames_in(&head_frozen) as f64 / nf;
    evidence.push(Evidence {
        name: "episode.head_frozen_fraction".into(),
        value: frozen_frac,
    });
    let mut lost = vec![false; n as usize];
    for r in &removed {
        mark(&mut lost, r.range);
    }
    let lost_frac = lost.iter().filter(|&&l| l).count() as f64 / nf;
    evidence.push(Evidence {
        name: "episode.removed_fraction".into(),
        value: lost_frac,
    });
    let er = &cfg.episode;
    if let Some(reason) = er.deletion(frozen_frac, lost_frac) {
        return dropped(row, reason, removed, evidence);
    }

    // --- segments ---------------------------------------------------------------------------
    let kept: Vec<bool> = lost.iter().map(|l| !l).collect();
    let mut segments = Vec::new();
    for s in runs_of(&kept) {
        if s.len() < er.min_segment_frames {
            removed.push(Removal {
                range: s,
                reason: Reason::SegmentTooShort,
                camera: None,
            });
        } else {
            segments.push(s);
        }
    }
    if segments.is_empty() {
        return dropped(row, Reason::SegmentTooShort, removed, evidence);
    }
    let mut row = row;
    row.outcome = if removed.is_empty() {
        Outcome::Kept
    } else {
        Outcome::Trimmed
    };
    row.segments = segments;
    row.removed = removed;
    row.evidence = evidence;
    row
}

/// Removes the frames flagged in `explained` from the removals of `reason`.
fn subtract(removals: Vec<Removal>, reason: Reason, explained: &[bool]) -> Vec<Removal> {
    let mut out = Vec::new();
    for r in removals {
        if r.reason != reason {
            out.push(r);
            continue;
        }
        let flags: Vec<bool> = (r.range.start..r.range.end)
            .map(|f| !explained.get(f as usize).copied().unwrap_or(false))
            .collect();
        for piece in runs_of(&flags) {
            out.push(Removal {
                range: FrameRange {
                    start: r.range.start + piece.start,
                    end: r.range.start + piece.end,
                },
                reason: r.reason,
                camera: r.camera.clone(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deletion_at_the_edges() {
        let r = EpisodeRules::default();
        assert_eq!(r.deletion(0.0, 0.69), None);
        assert_eq!(r.deletion(0.0, 0.71), Some(Reason::ExcessiveRemoval));
        assert_eq!(r.deletion(0.89, 0.0), None);
        assert_eq!(r.deletion(0.91, 0.0), Some(Reason::MostlyFrozen));
        // frozen for most of its length is the reason even when the loss is excessive too
        assert_eq!(r.deletion(0.91, 0.95), Some(Reason::MostlyFrozen));
        assert_eq!(r.deletion(0.90, 0.0), Some(Reason::MostlyFrozen));
        assert_eq!(r.deletion(0.0, 0.70), None);
    }

    #[test]
    fn a_removal_leaves_the_runs_between_cuts() {
        let kept = [true, true, false, true, false, false, true, true, true];
        assert_eq!(
            runs_of(&kept),
            vec![
                FrameRange { start: 0, end: 2 },
                FrameRange { start: 3, end: 4 },
                FrameRange { start: 6, end: 9 }
            ]
        );
        let r = Removal {
            range: FrameRange { start: 2, end: 8 },
            reason: Reason::FrozenFrames,
            camera: Some("head".into()),
        };
        let mut explained = vec![false; 10];
        explained[4] = true;
        explained[5] = true;
        let out = subtract(vec![r], Reason::FrozenFrames, &explained);
        assert_eq!(
            out.iter().map(|x| x.range).collect::<Vec<_>>(),
            vec![
                FrameRange { start: 2, end: 4 },
                FrameRange { start: 6, end: 8 }
            ]
        );
    }
}
