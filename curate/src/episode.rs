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
//!
//! **Cameras with their own images.** Every rule runs on a camera's own frames (a frozen run is
//! found on the images themselves, never on a sequence where each image is repeated). A
//! camera's findings are then carried to the target frames through its [`CameraFrames`], made
//! once per camera from the signal table (`camera_frames`): the identity through
//! `native_index` (image *i* = native frame *i*), or, where the table has the native field
//! `<camera>/frame_index` (a ROS bag clocked on a signal topic or a rate), target frame *k*
//! takes image `frame_index[k]`. A table whose field is malformed makes the episode
//! `curate.unreadable_input` with a message naming the camera, the field and the frame.

use serde::{Deserialize, Serialize};
use wamdata_manifests::Reason;
use wamdata_manifests::curated::{CuratedRecord, Evidence, FrameRange, Outcome, Removal};
use wamdata_manifests::episode::{CameraRole, EpisodeRecord, SourceType};
use wamdata_manifests::signals::{CameraFrames, SignalTable};

use crate::config::CurateConfig;
use crate::signal::calibrate::Calibration;
use crate::signal::integrity::AlignedCamera;
use crate::signal::kinematics::Kinematics;
use crate::vision::decode::StreamMetrics;
use crate::vision::egocentric::HandConfidences;
use crate::vision::rules::{
    Finding, FrozenFrames, VisionRule, VisionRules, still_contrast, still_rule, to_target_grid,
};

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
    /// Episode-local metric rows: row `i` is the camera's image `i` of the episode (native
    /// frame `i`, unless the signal table maps the camera's own images: [`CameraFrames`]),
    /// `pts_s` seconds from the episode's start (`start_s` of the camera record subtracted); a
    /// decode failure's frame is episode-local too.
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
pub(crate) fn runs_of(flags: &[bool]) -> Vec<FrameRange> {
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
pub(crate) fn unreadable(record: &EpisodeRecord) -> CuratedRecord {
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

/// A camera whose mapping onto the target frames cannot be made from the signal table (a
/// malformed `<camera>/frame_index` or `<camera>/skew_s`): the episode is unreadable input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("camera {camera}: {message}")]
pub(crate) struct CameraMappingError {
    /// The camera's name.
    pub(crate) camera: String,
    /// What is wrong, naming the field and the target frame
    /// ([`SignalTable::camera_frames`]).
    pub(crate) message: String,
}

/// How each camera of `inp` (in its order) maps onto the target frames
/// ([`SignalTable::camera_frames`] on the camera's name and image count); the error names the
/// camera, the field and the frame.
pub(crate) fn camera_frames(
    inp: &EpisodeInputs<'_>,
) -> Result<Vec<CameraFrames>, CameraMappingError> {
    inp.cameras
        .iter()
        .map(|c| {
            inp.signals
                .camera_frames(&c.name, c.expected)
                .map_err(|e| CameraMappingError {
                    camera: c.name.clone(),
                    message: e.message,
                })
        })
        .collect()
}

/// The camera's own image interval (seconds) the alignment check allows half of for a camera
/// with its own images: `duration_s / (num_frames − 1)`, at least the mean interval of images
/// spread over the episode.
fn own_period_s(rec: &EpisodeRecord, cam: &CameraMeasure) -> f64 {
    rec.duration_s / cam.expected.saturating_sub(1).max(1) as f64
}

/// Curates one episode (see the module docs); an episode whose camera mapping cannot be made
/// (`camera_frames`) is dropped as `curate.unreadable_input`, its message logged. The batch
/// job uses `try_curate_episode` to keep that message.
pub fn curate_episode(
    inp: &EpisodeInputs<'_>,
    calibration: &Calibration,
    cfg: &CurateConfig,
) -> CuratedRecord {
    try_curate_episode(inp, calibration, cfg).unwrap_or_else(|e| {
        tracing::warn!(
            "episode {}: unreadable input, the episode is dropped: {e}",
            inp.record.episode_id
        );
        unreadable(inp.record)
    })
}

/// Curates one episode (see the module docs); `Err` (naming the camera, the field and the
/// frame) when a camera's mapping onto the target frames cannot be made from the signal table.
pub(crate) fn try_curate_episode(
    inp: &EpisodeInputs<'_>,
    calibration: &Calibration,
    cfg: &CurateConfig,
) -> Result<CuratedRecord, CameraMappingError> {
    let frames = camera_frames(inp)?;
    Ok(curate_mapped(inp, &frames, calibration, cfg))
}

/// An episode dropped by a step of the decision: the reason, and the removals behind it (the
/// undecodable camera's frames, the frozen camera's runs, or everything removed so far).
struct EpisodeDrop {
    reason: Reason,
    removed: Vec<Removal>,
}

impl EpisodeDrop {
    /// A drop with no removal behind it (the language, integrity).
    fn bare(reason: Reason) -> EpisodeDrop {
        EpisodeDrop {
            reason,
            removed: Vec::new(),
        }
    }
}

/// A removal of `range` for `reason`, found on `camera` (`None`: on the signals).
fn removal(range: FrameRange, reason: Reason, camera: Option<&str>) -> Removal {
    Removal {
        range,
        reason,
        camera: camera.map(str::to_string),
    }
}

/// What the picture rules found on every camera of an episode, on the target grid.
struct VisionFindings {
    /// The head camera's frozen runs (`curate.mostly_frozen`).
    head_frozen: Vec<FrameRange>,
    /// Every camera's frozen runs (the cross-check).
    frozen_by_camera: Vec<(String, Vec<FrameRange>)>,
    /// Every camera's visually static runs; `None`: the camera cannot tell a still scene from
    /// slow motion (the cross-check).
    static_by_camera: Vec<(String, Option<Vec<FrameRange>>)>,
    /// The removals of the cameras whose role the picture rules apply to (`[vision] roles`).
    removals: Vec<Removal>,
}

/// What the picture rules found on one camera, on the target grid.
struct CameraFindings {
    /// Frozen runs.
    frozen: Vec<FrameRange>,
    /// Visually static runs, when the camera can tell.
    still: Option<Vec<FrameRange>>,
    /// Every finding, as removals on this camera.
    removals: Vec<Removal>,
}

/// One episode's decision in the making: its inputs, and the evidence and removals the steps
/// have recorded so far.
struct Decision<'a> {
    inp: &'a EpisodeInputs<'a>,
    /// Each camera's mapping onto the target frames, in the cameras' order.
    frames: &'a [CameraFrames],
    cfg: &'a CurateConfig,
    /// The native frame per target frame (the hand confidences are per native frame).
    grid: Vec<usize>,
    evidence: Vec<Evidence>,
    removed: Vec<Removal>,
}

/// [`try_curate_episode`] with the cameras' mappings made.
fn curate_mapped(
    inp: &EpisodeInputs<'_>,
    frames: &[CameraFrames],
    calibration: &Calibration,
    cfg: &CurateConfig,
) -> CuratedRecord {
    let mut d = Decision {
        inp,
        frames,
        cfg,
        grid: inp
            .signals
            .native_index
            .iter()
            .map(|&i| i as usize)
            .collect(),
        evidence: Vec::new(),
        removed: Vec::new(),
    };
    let decided = d.decide(calibration);
    let row = base_row(inp.record);
    match decided {
        Ok(segments) => {
            let mut row = row;
            row.outcome = if d.removed.is_empty() {
                Outcome::Kept
            } else {
                Outcome::Trimmed
            };
            row.segments = segments;
            row.removed = d.removed;
            row.evidence = d.evidence;
            row
        }
        Err(drop) => dropped(row, drop.reason, drop.removed, d.evidence),
    }
}

impl Decision<'_> {
    /// How the rules interact (see the module docs): the steps in the SPEC's order, the first
    /// drop ending the episode; the kept segments otherwise.
    fn decide(&mut self, calibration: &Calibration) -> Result<Vec<FrameRange>, EpisodeDrop> {
        let rec = self.inp.record;
        // vision, every camera: an undecodable camera drops the episode
        let mut vision = self.vision()?;
        // egocentric: an invalid instruction drops the episode, hands out of view are removed
        if rec.source_type == SourceType::Human {
            self.egocentric()?;
        }
        // signal level, robot sources whose state maps an end-effector pose
        if rec.source_type != SourceType::Human {
            let kin = Kinematics::of_state(self.inp.signals);
            let robot = !kin.arms.is_empty();
            // which way the signal level went, for the report (`signal_rules` per sub-dataset)
            self.evidence.push(Evidence {
                name: if robot {
                    EVIDENCE_SIGNAL_RAN
                } else {
                    EVIDENCE_SIGNAL_SKIPPED_NO_POSE
                }
                .into(),
                value: 1.0,
            });
            if robot {
                self.signal_level(&kin, calibration, &mut vision)?;
            }
        }
        self.removed.append(&mut vision.removals);
        self.removed.sort_by(|a, b| {
            (a.range.start, a.range.end, a.reason.code()).cmp(&(
                b.range.start,
                b.range.end,
                b.reason.code(),
            ))
        });
        let lost = self.deletion(&vision.head_frozen)?;
        self.segments(&lost)
    }

    /// The picture rules on every camera ([`Decision::camera`]).
    fn vision(&mut self) -> Result<VisionFindings, EpisodeDrop> {
        let rules = self.cfg.vision.build();
        let mut v = VisionFindings {
            head_frozen: Vec::new(),
            frozen_by_camera: Vec::new(),
            static_by_camera: Vec::new(),
            removals: Vec::new(),
        };
        for (cam, map) in self.inp.cameras.iter().zip(self.frames) {
            let found = self.camera(cam, map, &rules)?;
            v.static_by_camera.push((cam.name.clone(), found.still));
            if cam.role == CameraRole::Head {
                v.head_frozen = found.frozen.clone();
            }
            v.frozen_by_camera.push((cam.name.clone(), found.frozen));
            if self.cfg.vision.roles.iter().any(|r| r == cam.role.code()) {
                v.removals.extend(found.removals);
            }
        }
        Ok(v)
    }

    /// The picture rules on one camera's own images, carried to the target frames through its
    /// mapping; a decode failure drops the episode (`vision.undecodable`, its frame recorded).
    fn camera(
        &mut self,
        cam: &CameraMeasure,
        map: &CameraFrames,
        rules: &VisionRules,
    ) -> Result<CameraFindings, EpisodeDrop> {
        let m = &cam.metrics;
        let cfg = self.cfg;
        // the camera's image per target frame
        let cam_grid: Vec<usize> = match map {
            CameraFrames::Native => self.grid.clone(),
            CameraFrames::Own { image, .. } => image.iter().map(|&i| i as usize).collect(),
        };
        let native = rules.detect(&m.frames, m.failure.as_ref(), 0, cam.expected);
        let target = to_target_grid(&native, &cam_grid);
        let on_camera = |f: &Finding| removal(f.range, f.reason, Some(&cam.name));
        if target.iter().any(|f| f.reason == Reason::Undecodable) {
            let at = m.failure.as_ref().map_or(0, |f| f.frame);
            self.evidence.push(Evidence {
                name: format!("vision.undecodable.{}.native_frame", cam.name),
                value: at as f64,
            });
            return Err(EpisodeDrop {
                reason: Reason::Undecodable,
                removed: target
                    .iter()
                    .filter(|f| f.reason == Reason::Undecodable)
                    .map(on_camera)
                    .collect(),
            });
        }
        // Frozen (the rule: noise-floor runs holding exact repeats) and visually static (the
        // same runs without the exact-repeat test: a still scene, for the cross-check).
        let runs_on_grid = |rule: &FrozenFrames| -> Vec<FrameRange> {
            let native: Vec<Finding> = rule
                .detect(&m.frames)
                .into_iter()
                .map(|range| Finding {
                    range,
                    reason: Reason::FrozenFrames,
                })
                .collect();
            to_target_grid(&native, &cam_grid)
                .into_iter()
                .map(|f| f.range)
                .collect()
        };
        let frozen = runs_on_grid(&cfg.vision.frozen);
        let contrast = still_contrast(&m.frames);
        if let Some(c) = contrast {
            self.evidence.push(Evidence {
                name: format!("crosscheck.{}.still_contrast", cam.name),
                value: c as f64,
            });
        }
        let informative = contrast.is_some_and(|c| c <= cfg.signal.crosscheck.max_still_contrast);
        let still = informative.then(|| runs_on_grid(&still_rule(&cfg.vision.frozen, &m.frames)));
        Ok(CameraFindings {
            frozen,
            still,
            removals: target.iter().map(on_camera).collect(),
        })
    }

    /// The egocentric rules: `vision.invalid_language` drops the episode; the frames where the
    /// hands are out of view are removed.
    fn egocentric(&mut self) -> Result<(), EpisodeDrop> {
        let rec = self.inp.record;
        let ego = &self.cfg.egocentric;
        if ego.language.check(&rec.language).is_some() {
            self.evidence.push(Evidence {
                name: "language.characters".into(),
                value: rec.language.chars().count() as f64,
            });
            return Err(EpisodeDrop::bare(Reason::InvalidLanguage));
        }
        if let Some(h) = self.inp.hands {
            let native: Vec<Finding> = ego
                .hands
                .detect(h)
                .into_iter()
                .map(|range| Finding {
                    range,
                    reason: Reason::HandsOutOfView,
                })
                .collect();
            let target = to_target_grid(&native, &self.grid);
            self.removed
                .extend(target.iter().map(|f| removal(f.range, f.reason, None)));
        }
        Ok(())
    }

    /// The signal level of a robot episode (SPEC §4 steps 1–3, [`crate::signal`]): integrity,
    /// then the idle trim and the outliers, then the visual cross-check, which drops a camera
    /// frozen while the arm moves, withdraws from `vision` the frozen pictures the robot's own
    /// stillness or jitter explains, and trims the jitter (outliers inside it are the
    /// jitter's).
    fn signal_level(
        &mut self,
        kin: &Kinematics,
        calibration: &Calibration,
        vision: &mut VisionFindings,
    ) -> Result<(), EpisodeDrop> {
        let rec = self.inp.record;
        let sc = &self.cfg.signal;
        self.integrity()?;
        let th = calibration.robot(&rec.embodiment, &sc.idle);
        self.evidence.push(Evidence {
            name: "idle.threshold_translation_m".into(),
            value: th.translation_m,
        });
        let (head, tail) = sc.idle.detect(kin, &th, &mut self.evidence);
        for (r, reason) in [(head, Reason::IdleHead), (tail, Reason::IdleTail)] {
            if let Some(range) = r {
                self.removed.push(removal(range, reason, None));
            }
        }
        let cc = sc.crosscheck.check(
            kin,
            &th,
            &sc.idle,
            &vision.frozen_by_camera,
            &vision.static_by_camera,
            &mut self.evidence,
        );
        for f in sc.outliers.detect(kin, &mut self.evidence) {
            let in_jitter = cc
                .jitter
                .iter()
                .any(|j| f.range.start < j.end && j.start < f.range.end);
            if !in_jitter {
                self.removed.push(removal(f.range, f.reason, None));
            }
        }
        if let Some(camera) = cc.frozen_camera {
            // the frozen camera's frozen runs, named, as the removal behind the drop
            let runs = vision
                .frozen_by_camera
                .iter()
                .find(|(name, _)| *name == camera)
                .map(|(_, r)| r.clone())
                .unwrap_or_default();
            return Err(EpisodeDrop {
                reason: Reason::FrozenCamera,
                removed: runs
                    .into_iter()
                    .map(|range| removal(range, Reason::FrozenCamera, Some(&camera)))
                    .collect(),
            });
        }
        let mut explained = vec![false; rec.num_target_frames as usize];
        for r in cc.still.iter().chain(&cc.jitter) {
            mark(&mut explained, *r);
        }
        vision.removals = subtract(
            std::mem::take(&mut vision.removals),
            Reason::FrozenFrames,
            &explained,
        );
        for range in cc.jitter {
            self.removed
                .push(removal(range, Reason::SensorJitter, None));
        }
        Ok(())
    }

    /// `IntegrityCheck` (SPEC §4 step 1): the state must track the action
    /// (`signal.untracked_state`), the video and signal clocks must agree (`signal.misaligned`).
    fn integrity(&mut self) -> Result<(), EpisodeDrop> {
        let (rec, signals) = (self.inp.record, self.inp.signals);
        let integrity = &self.cfg.signal.integrity;
        if let Some(r) = integrity.tracking(signals, &mut self.evidence) {
            return Err(EpisodeDrop::bare(r));
        }
        let pts: Vec<Option<Vec<f64>>> = self
            .inp
            .cameras
            .iter()
            .map(|c| {
                (!c.image_sequence).then(|| c.metrics.frames.iter().map(|f| f.pts_s).collect())
            })
            .collect();
        let aligned: Vec<AlignedCamera<'_>> = self
            .inp
            .cameras
            .iter()
            .zip(self.frames)
            .zip(&pts)
            .map(|((c, map), pts)| AlignedCamera {
                frames: map,
                video_pts: pts.as_deref(),
                expected: c.expected,
                own_period_s: own_period_s(rec, c),
            })
            .collect();
        let mis = integrity.misaligned_frames(signals, &aligned, rec.native_fps);
        match integrity.alignment(&mis, &mut self.evidence) {
            Some(r) => Err(EpisodeDrop::bare(r)),
            None => Ok(()),
        }
    }

    /// `EpisodeDeletion` (SPEC §4 step 4) on the head camera's frozen frames and the frames
    /// removed so far ([`EpisodeRules::deletion`]); the per-frame lost flags when it keeps the
    /// episode.
    fn deletion(&mut self, head_frozen: &[FrameRange]) -> Result<Vec<bool>, EpisodeDrop> {
        let n = self.inp.record.num_target_frames;
        let nf = n.max(1) as f64;
        let frozen_frac = frames_in(head_frozen) as f64 / nf;
        self.evidence.push(Evidence {
            name: "episode.head_frozen_fraction".into(),
            value: frozen_frac,
        });
        let mut lost = vec![false; n as usize];
        for r in &self.removed {
            mark(&mut lost, r.range);
        }
        let lost_frac = lost.iter().filter(|&&l| l).count() as f64 / nf;
        self.evidence.push(Evidence {
            name: "episode.removed_fraction".into(),
            value: lost_frac,
        });
        match self.cfg.episode.deletion(frozen_frac, lost_frac) {
            Some(reason) => Err(self.drop_all(reason)),
            None => Ok(lost),
        }
    }

    /// The segments: the maximal runs of kept frames; a run shorter than `min_segment_frames`
    /// is removed (`curate.segment_too_short`), and an episode left without one is dropped.
    fn segments(&mut self, lost: &[bool]) -> Result<Vec<FrameRange>, EpisodeDrop> {
        let kept: Vec<bool> = lost.iter().map(|l| !l).collect();
        let mut segments = Vec::new();
        for s in runs_of(&kept) {
            if s.len() < self.cfg.episode.min_segment_frames {
                self.removed.push(removal(s, Reason::SegmentTooShort, None));
            } else {
                segments.push(s);
            }
        }
        if segments.is_empty() {
            return Err(self.drop_all(Reason::SegmentTooShort));
        }
        Ok(segments)
    }

    /// A drop with everything removed so far behind it.
    fn drop_all(&mut self, reason: Reason) -> EpisodeDrop {
        EpisodeDrop {
            reason,
            removed: std::mem::take(&mut self.removed),
        }
    }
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
    use wamdata_manifests::episode::CameraRef;

    mod decision;
    use crate::vision::decode::StreamMetrics;
    use crate::vision::metrics::FrameMetrics;
    use wamdata_manifests::EpisodeId;
    use wamdata_manifests::episode::StreamRef;
    use wamdata_manifests::signals::NativeColumn;
    use wamdata_manifests::{ACTION_DIM, SlotMask};

    const CAM: &str = "/camera/head/compressed";

    fn calibration() -> Calibration {
        crate::signal::calibrate::CalibrationPartial::default()
            .finish(&CurateConfig::default().signal.idle)
    }

    /// A changing picture (`diff_mad` well above the noise floor).
    fn moving(i: u64) -> FrameMetrics {
        FrameMetrics {
            frame: i,
            pts_s: i as f64 / 15.0,
            mean: 120.0,
            std: 20.0,
            dark_frac: 0.0,
            sat_frac: 0.0,
            colour_spread: 40.0,
            channel_std: 20.0,
            sharpness: 200.0,
            diff_mad: 0.8,
            exact_repeat: false,
            repeat_lag: 0,
            hist_dist: 0.01,
            struct_change: 0.02,
        }
    }

    /// A robot episode of `n` frames at 30 fps (native = target) without an end-effector pose
    /// (the signal rules skip it), a head camera of `images` images whose pictures `frozen`
    /// repeat the first of them, and, when `shown` is given, the signal table's
    /// `<camera>/frame_index` (with its skews).
    fn episode(
        n: usize,
        images: u64,
        frozen: std::ops::Range<u64>,
        shown: Option<&[u64]>,
    ) -> (EpisodeRecord, SignalTable, Vec<CameraMeasure>) {
        let native = |name: &str, values: Vec<f32>| NativeColumn {
            name: name.into(),
            width: 1,
            values,
        };
        let mut columns = vec![native("/joint_states/skew_s", vec![0.0; n])];
        if let Some(shown) = shown {
            columns.push(native(
                &format!("{CAM}/frame_index"),
                shown.iter().map(|&i| i as f32).collect(),
            ));
            columns.push(native(
                &format!("{CAM}/skew_s"),
                (0..n).map(|k| (k % 2) as f32 / 30.0).collect(),
            ));
        }
        let signals = SignalTable {
            episode_id: EpisodeId::derive("bags", "run.bag").unwrap(),
            timestamps_s: (0..n).map(|k| k as f64 / 30.0).collect(),
            native_index: (0..n as u64).collect(),
            native_time_s: (0..n).map(|k| k as f64 / 30.0).collect(),
            action: vec![[0.0; ACTION_DIM]; n],
            action_mask: vec![SlotMask::EMPTY; n],
            state: vec![[0.0; ACTION_DIM]; n],
            state_mask: vec![SlotMask::EMPTY; n],
            native: columns,
        };
        let record = EpisodeRecord {
            episode_id: signals.episode_id.clone(),
            native_id: "run.bag".into(),
            source: "bags".into(),
            sub_dataset: "dataset".into(),
            embodiment: "test_arm".into(),
            source_type: SourceType::Real,
            native_fps: 30.0,
            target_fps: 30.0,
            num_frames: n as u64,
            num_target_frames: n as u64,
            duration_s: n as f64 / 30.0,
            language: "pick up the red cup".into(),
            cameras: vec![CameraRef {
                role: CameraRole::Head,
                name: CAM.into(),
                uri: "/bags/run.bag".into(),
                stream: StreamRef::ImageSequence {
                    container: "rosbag1".into(),
                    record_index: 0,
                    byte_offset: 0,
                    byte_len: 0,
                    feature: CAM.into(),
                },
                codec: "jpeg".into(),
                width: 32,
                height: 24,
                num_frames: images,
                start_s: 0.0,
                end_s: 0.0,
            }],
            signals_uri: "signals/run.parquet".into(),
            native_signal_uri: "/bags/run.bag".into(),
            native_fields: Vec::new(),
            index_map_id: "test".into(),
            frame: "base_link".into(),
        };
        let frames = (0..images)
            .map(|i| {
                let mut f = moving(i);
                // the held picture: every image after the run's first repeats it exactly
                if frozen.start < i && i < frozen.end {
                    f.diff_mad = 0.0;
                    f.exact_repeat = true;
                    f.repeat_lag = 1;
                }
                f
            })
            .collect();
        let cameras = vec![CameraMeasure {
            role: CameraRole::Head,
            name: CAM.into(),
            metrics: StreamMetrics {
                path: "/bags/run.bag".into(),
                width: 32,
                height: 24,
                plane: (32, 24),
                frames,
                failure: None,
            },
            expected: images,
            image_sequence: true,
        }];
        (record, signals, cameras)
    }

    fn frozen_frames(rec: &EpisodeRecord, s: &SignalTable, cams: &[CameraMeasure]) -> Vec<u64> {
        let mut cfg = CurateConfig::default();
        cfg.episode.min_segment_frames = 1;
        let inp = EpisodeInputs {
            record: rec,
            signals: s,
            cameras: cams,
            hands: None,
        };
        let row = try_curate_episode(&inp, &calibration(), &cfg).unwrap();
        row.validate().unwrap();
        assert_eq!(row.outcome, Outcome::Trimmed, "{row:?}");
        assert!(
            row.removed
                .iter()
                .all(|r| r.reason == Reason::FrozenFrames && r.camera.as_deref() == Some(CAM)),
            "{row:?}"
        );
        row.removed
            .iter()
            .flat_map(|r| r.range.start..r.range.end)
            .collect()
    }

    /// A camera at half the clock's rate keeps its own 50 images (vision runs on them: the
    /// held picture is a run of exact repeats there, not of images each shown 2–3 times); its
    /// frozen images 10..20 land on exactly the target frames whose `frame_index` is in
    /// 10..20. Without the column the camera's image `k` is target frame `k`.
    #[test]
    fn findings_on_a_slower_camera_land_on_the_frames_that_show_the_images() {
        // even images shown three times, odd ones once, as a nearest-stamp alignment can give
        let shown: Vec<u64> = (0..100u64)
            .map(|k| if k % 4 < 2 { k / 2 } else { k.div_ceil(2) })
            .map(|i| i.min(49))
            .collect();
        assert!(shown.windows(2).all(|w| w[0] <= w[1]));
        let (rec, s, cams) = episode(100, 50, 10..20, Some(&shown));
        let expect: Vec<u64> = (0..100)
            .filter(|&k| (10..20).contains(&shown[k as usize]))
            .collect();
        assert_eq!(expect.first(), Some(&19));
        assert_eq!(expect.len(), 20);
        assert_eq!(frozen_frames(&rec, &s, &cams), expect);
        // the mapping: own images, made once per camera
        let inp = EpisodeInputs {
            record: &rec,
            signals: &s,
            cameras: &cams,
            hands: None,
        };
        assert_eq!(
            camera_frames(&inp).unwrap()[0].images(&s),
            shown,
            "target frame k shows image frame_index[k]"
        );

        // no `<camera>/frame_index`: the identity (image k = native frame k = target frame k)
        let (rec, s, cams) = episode(100, 100, 10..20, None);
        assert_eq!(
            camera_frames(&EpisodeInputs {
                record: &rec,
                signals: &s,
                cameras: &cams,
                hands: None,
            })
            .unwrap(),
            vec![CameraFrames::Native]
        );
        assert_eq!(frozen_frames(&rec, &s, &cams), (10..20).collect::<Vec<_>>());
    }

    /// A `frame_index` past the camera's images is an unreadable input naming the camera, the
    /// field and the frame, never findings on the wrong frames.
    #[test]
    fn a_bad_frame_index_is_an_error_naming_the_field() {
        let shown: Vec<u64> = (0..100u64).map(|k| k / 2).collect();
        let (rec, s, cams) = episode(100, 40, 10..20, Some(&shown));
        let inp = EpisodeInputs {
            record: &rec,
            signals: &s,
            cameras: &cams,
            hands: None,
        };
        let cfg = CurateConfig::default();
        let err = try_curate_episode(&inp, &calibration(), &cfg).unwrap_err();
        assert_eq!(err.camera, CAM);
        let err = err.to_string();
        assert!(
            err.contains("camera /camera/head/compressed")
                && err.contains("'/camera/head/compressed/frame_index' at target frame 80 is 40"),
            "{err}"
        );
        let row = curate_episode(&inp, &calibration(), &cfg);
        assert_eq!(row.drop_reason, Some(Reason::UnreadableInput));
    }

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
