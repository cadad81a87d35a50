//! `VisualCrossCheck` (SPEC §4 step 3): the state and the pictures must tell the same story.
//!
//! A camera is *frozen* on the frames of its `FrozenFrames` runs (noise-floor runs holding
//! bit-exact repeats, found on every camera whatever its role) and *visually static* on the
//! same runs found without the exact-repeat test (a still scene: the encoder removes the noise
//! but codes no skip). Over each frozen run (static runs for jitter) the state says one of
//! three things:
//!
//! - **the arm moves** — the run's end-effector path rates are at or above the idle
//!   confirmation rates (2 cm/s, 5°/s): a moving arm seen by a frozen camera. The path runs
//!   through the means of consecutive `path_block_s` (0.5 s) blocks, so an arm that travels
//!   and comes back moves by this measure (the distance between the run's ends would call it
//!   still) while sensor noise, averaged over each block, does not. Short ones stay `vision.frozen_frames` removals; when one camera's frozen-while-
//!   moving frames reach `max_frozen_moving_fraction` of the episode, the recording is a
//!   capture defect and the episode is dropped (`signal.frozen_camera`).
//! - **the state trembles** while every camera is static: sensor jitter, trimmed as
//!   `signal.sensor_jitter` (replacing the frozen-picture finding). The jitter's frames come
//!   from the state, whose clock is exact (a camera's static run starts and ends a frame or two
//!   off, where the encoder refreshes the picture): frame `k` trembles when the second
//!   difference `p[k+1] − 2p[k] + p[k−1]` exceeds `tremble_factor` × the robot's single-frame
//!   threshold (the second difference of sensor noise is √3 × its single-frame delta; that of
//!   smooth motion is its acceleration × dt², far below). A jittered sample raises the second
//!   difference of its two neighbours too, so a run of trembling frames (gaps of up to
//!   `max_gap` bridged, at least `min_run` long) is shrunk by one frame at each end, or
//!   extended to the episode's edge where it reaches the last frame with a second difference.
//!   It is jitter when every camera is static on at least `min_static_fraction` of it and the
//!   arm makes no net motion over it (between the run's noise-averaged ends: a tremble has no
//!   path of its own to speak of, and its back-and-forth must not count as motion). A camera
//!   whose stillest frames differ almost as much as its moving ones (its still contrast,
//!   `vision::rules::still_contrast`, above `max_still_contrast`: the codec's or the sensor's
//!   noise hides a still scene, as under LeRobot's GOP 2 / CRF 30 or on a JPEG camera) can
//!   neither confirm nor refute stillness and is left out. With no camera able to tell, the
//!   state decides alone, and then its path must say still too (the path rate through the
//!   `path_block_s` block means, which average the tremble out, below the idle confirmation
//!   rates): a robot that moves out and back trembles with no net motion as well.
//! - **everything is still** — a still robot in a still scene decodes as a frozen picture: not
//!   a defect. The frozen-picture finding is withdrawn there (the idle rule trims the episode's
//!   ends; a mid-episode pause is kept).

use serde::{Deserialize, Serialize};
use wamdata_manifests::curated::{Evidence, FrameRange};

use super::calibrate::RobotThresholds;
use super::idle::IdleTrim;
use super::kinematics::Kinematics;
use crate::episode::runs_of;

/// The rule's configuration (`[signal.crosscheck]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisualCrossCheck {
    /// Jitter: a frame trembles when its second difference exceeds this × the robot's
    /// single-frame threshold.
    pub tremble_factor: f64,
    /// Jitter: gaps (frames) bridged inside a trembling run.
    pub max_gap: u64,
    /// Jitter: the shortest run (frames).
    pub min_run: u64,
    /// Jitter: the fraction of the run on which every camera must be static.
    pub min_static_fraction: f64,
    /// Capture defect: one camera frozen while the arm moves on this fraction of the episode.
    pub max_frozen_moving_fraction: f64,
    /// The blocks (s) whose mean positions the path of a frozen run is measured through.
    pub path_block_s: f64,
    /// Jitter: a camera whose still contrast (`vision::rules::still_contrast`) is above this
    /// cannot tell a still scene from slow motion and is left out of the static test.
    /// Measured on the sample: long-GOP x264 streams 0.01–0.26, GOP-2 CRF-30 and JPEG streams
    /// 0.47–0.88.
    pub max_still_contrast: f32,
}

impl Default for VisualCrossCheck {
    fn default() -> Self {
        VisualCrossCheck {
            tremble_factor: 2.5,
            max_gap: 2,
            min_run: 8,
            min_static_fraction: 0.5,
            max_frozen_moving_fraction: 0.2,
            path_block_s: 0.5,
            max_still_contrast: 0.35,
        }
    }
}

/// What the cross-check found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CrossCheck {
    /// Sensor-jitter runs to trim.
    pub jitter: Vec<FrameRange>,
    /// Frozen-picture frames explained by a still robot (withdrawn).
    pub still: Vec<FrameRange>,
    /// The camera frozen while the arm moves, when the episode must be dropped.
    pub frozen_camera: Option<String>,
}

impl VisualCrossCheck {
    /// The state's trembling runs (see the module docs), before the camera confirmation.
    pub fn tremble_runs(&self, kin: &Kinematics, th: &RobotThresholds) -> Vec<FrameRange> {
        let n = kin.len();
        if n < 3 {
            return Vec::new();
        }
        let limit = self.tremble_factor * th.translation_m;
        let mut flags = vec![false; n];
        for k in 1..n - 1 {
            flags[k] = kin.arms.iter().any(|a| {
                let d2: f64 = (0..3)
                    .map(|x| (a.pos[k + 1][x] - 2.0 * a.pos[k][x] + a.pos[k - 1][x]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                d2 > limit
            });
        }
        // bridge short gaps
        let mut last: Option<usize> = None;
        for k in 0..n {
            if flags[k] {
                if let Some(l) = last
                    && k - l > 1
                    && (k - l - 1) as u64 <= self.max_gap
                {
                    for f in &mut flags[l + 1..k] {
                        *f = true;
                    }
                }
                last = Some(k);
            }
        }
        runs_of(&flags)
            .into_iter()
            .filter(|r| r.len() >= self.min_run)
            .map(|r| FrameRange {
                start: if r.start <= 1 { 0 } else { r.start + 1 },
                end: if r.end >= n as u64 - 1 {
                    n as u64
                } else {
                    r.end - 1
                },
            })
            .collect()
    }

    /// Runs the check. `frozen` and `still` hold each camera's frozen and visually static runs
    /// on the target grid; a camera's static runs are `None` when it cannot tell a still scene
    /// from slow motion (see the module docs).
    pub fn check(
        &self,
        kin: &Kinematics,
        th: &RobotThresholds,
        idle: &IdleTrim,
        frozen: &[(String, Vec<FrameRange>)],
        still: &[(String, Option<Vec<FrameRange>>)],
        ev: &mut Vec<Evidence>,
    ) -> CrossCheck {
        let n = kin.len();
        let mut out = CrossCheck::default();
        if n < 2 || (frozen.is_empty() && still.is_empty()) {
            return out;
        }
        let max_rot = idle.max_rotation_deg_s.to_radians();
        // frozen runs: motion along the path (out and back is motion)
        let span_s = kin.t.last().copied().unwrap_or(0.0) - kin.t.first().copied().unwrap_or(0.0);
        let fps = if span_s > 0.0 {
            (n - 1) as f64 / span_s
        } else {
            1.0
        };
        let block = ((self.path_block_s * fps).round() as usize).max(1);
        let arm_moves = |r: FrameRange| {
            let (vp, vr) = kin.path_rates(r.start as usize, r.end as usize, block);
            vp >= idle.max_translation_m_s || vr >= max_rot
        };
        // jitter: no net motion between the run's noise-averaged ends
        let arm_travels = |r: FrameRange| {
            let (vp, vr) = kin.mean_rates(r.start as usize, r.end as usize, idle.end_frames);
            vp >= idle.max_translation_m_s || vr >= max_rot
        };
        // every camera that can tell static (all of them when none can: the state decides)
        let state_alone = !still.is_empty() && still.iter().all(|(_, r)| r.is_none());
        let mut all_static = vec![!still.is_empty(); n];
        for (_, runs) in still {
            let Some(runs) = runs else { continue };
            let mut s = vec![false; n];
            for r in runs {
                for f in r.start.min(n as u64)..r.end.min(n as u64) {
                    s[f as usize] = true;
                }
            }
            for (a, b) in all_static.iter_mut().zip(&s) {
                *a &= *b;
            }
        }
        for r in self.tremble_runs(kin, th) {
            let st = (r.start..r.end).filter(|&f| all_static[f as usize]).count() as f64;
            if st / r.len() as f64 >= self.min_static_fraction
                && !arm_travels(r)
                && !(state_alone && arm_moves(r))
            {
                out.jitter.push(r);
            }
        }
        let mut worst: Option<(String, f64)> = None;
        for (name, runs) in frozen {
            let mut moving_frames = 0u64;
            for &r in runs {
                if arm_moves(r) {
                    moving_frames += r.len();
                } else if !out
                    .jitter
                    .iter()
                    .any(|j| j.start <= r.start && r.end <= j.end)
                {
                    out.still.push(r);
                }
            }
            let frac = moving_frames as f64 / n as f64;
            if worst.as_ref().is_none_or(|w| frac > w.1) {
                worst = Some((name.clone(), frac));
            }
        }
        if let Some((name, frac)) = worst {
            ev.push(Evidence {
                name: "crosscheck.frozen_while_moving_fraction".into(),
                value: frac,
            });
            if frac >= self.max_frozen_moving_fraction {
                out.frozen_camera = Some(name);
            }
        }
        ev.push(Evidence {
            name: "crosscheck.uninformative_cameras".into(),
            value: still.iter().filter(|(_, r)| r.is_none()).count() as f64,
        });
        ev.push(Evidence {
            name: "crosscheck.jitter_frames".into(),
            value: out.jitter.iter().map(FrameRange::len).sum::<u64>() as f64,
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::kinematics::ArmTrack;

    fn th() -> RobotThresholds {
        RobotThresholds {
            episodes: 1,
            frames: 1,
            quiet_frames: 100,
            fallback: false,
            translation_m: 0.001,
            rotation_rad: 0.01,
            translation_stats: None,
            rotation_stats: None,
        }
    }

    /// 300 frames at 15 fps: moving at 10 cm/s except a still span 100..140 and a jittery
    /// (±8 mm alternating, no net motion) span 200..240.
    fn kin() -> Kinematics {
        let fps = 15.0;
        let mut x = 0.0;
        let mut pos = Vec::new();
        for k in 0..300 {
            let still = (100..140).contains(&k) || (200..240).contains(&k);
            if k > 0 && !still {
                x += 0.1 / fps;
            }
            let jitter = if (200..240).contains(&k) {
                if k % 2 == 0 { 0.008 } else { -0.008 }
            } else {
                0.0
            };
            pos.push([x, jitter, 0.4]);
        }
        Kinematics {
            t: (0..300).map(|k| k as f64 / fps).collect(),
            arms: vec![ArmTrack {
                block: 34,
                pos,
                rot: None,
            }],
        }
    }

    fn r(a: u64, b: u64) -> FrameRange {
        FrameRange { start: a, end: b }
    }

    /// Every camera able to tell a still scene, with these static runs.
    fn informative(runs: &[(String, Vec<FrameRange>)]) -> Vec<(String, Option<Vec<FrameRange>>)> {
        runs.iter()
            .map(|(n, r)| (n.clone(), Some(r.clone())))
            .collect()
    }

    #[test]
    fn cameras_that_cannot_tell_stillness_neither_confirm_nor_refute_jitter() {
        let c = VisualCrossCheck::default();
        let idle = IdleTrim::default();
        // the head sees the jitter span static; the wrist's noise hides stillness (None)
        let still = vec![
            ("head".to_string(), Some(vec![r(200, 240)])),
            ("wrist".to_string(), None),
        ];
        let mut ev = Vec::new();
        let out = c.check(&kin(), &th(), &idle, &[], &still, &mut ev);
        assert_eq!(out.jitter, vec![r(200, 240)]);
        assert!(
            ev.iter()
                .any(|e| e.name == "crosscheck.uninformative_cameras" && e.value == 1.0),
            "{ev:?}"
        );
        // no camera can tell: the state decides alone
        let still = vec![("head".to_string(), None), ("wrist".to_string(), None)];
        let out = c.check(&kin(), &th(), &idle, &[], &still, &mut Vec::new());
        assert_eq!(out.jitter, vec![r(200, 240)]);
        // an informative camera that sees motion there still refutes it
        let still = vec![
            ("head".to_string(), Some(vec![])),
            ("wrist".to_string(), None),
        ];
        let out = c.check(&kin(), &th(), &idle, &[], &still, &mut Vec::new());
        assert!(out.jitter.is_empty());
    }

    #[test]
    fn still_jitter_and_frozen_while_moving() {
        let c = VisualCrossCheck::default();
        let idle = IdleTrim::default();
        // both cameras static on the still and the jitter spans; the wrist also frozen 20..50
        // while the arm moves
        let frozen = vec![
            ("head".to_string(), vec![r(100, 140), r(200, 240)]),
            (
                "wrist".to_string(),
                vec![r(20, 50), r(100, 140), r(200, 240)],
            ),
        ];
        let mut ev = Vec::new();
        let out = c.check(
            &kin(),
            &th(),
            &idle,
            &frozen,
            &informative(&frozen),
            &mut ev,
        );
        assert_eq!(out.jitter, vec![r(200, 240)]);
        assert_eq!(out.still, vec![r(100, 140), r(100, 140)]);
        assert_eq!(out.frozen_camera, None, "30 of 300 frames is below 20 %");
        // frozen while moving on 61 of 300 frames: a capture defect
        let frozen = vec![("wrist".to_string(), vec![r(20, 81)])];
        let out = c.check(
            &kin(),
            &th(),
            &idle,
            &frozen,
            &informative(&frozen),
            &mut Vec::new(),
        );
        assert_eq!(out.frozen_camera.as_deref(), Some("wrist"));
        // jitter needs every camera static: one camera that sees motion there is not jitter
        let frozen = vec![
            ("head".to_string(), vec![r(200, 240)]),
            ("wrist".to_string(), vec![]),
        ];
        let out = c.check(
            &kin(),
            &th(),
            &idle,
            &frozen,
            &informative(&frozen),
            &mut Vec::new(),
        );
        assert!(out.jitter.is_empty());
    }

    /// 300 frames at 15 fps: the arm goes out 0.5 m and comes back over 60..180 (a metre of
    /// path, its ends 0.4 mm apart); still with 1 mm of sensor noise per axis elsewhere.
    fn out_and_back() -> Kinematics {
        let fps = 15.0;
        let mut s = 7u64;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // uniform in ±1.73 mm: σ = 1 mm
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.003_464
        };
        let pos = (0..300)
            .map(|k| {
                let x = if (60..180).contains(&k) {
                    let u = (k - 60) as f64 / 120.0;
                    0.5 * (std::f64::consts::PI * u).sin()
                } else {
                    0.0
                };
                [0.3 + x + noise(), 0.1 + noise(), 0.4 + noise()]
            })
            .collect();
        Kinematics {
            t: (0..300).map(|k| k as f64 / fps).collect(),
            arms: vec![ArmTrack {
                block: 34,
                pos,
                rot: None,
            }],
        }
    }

    #[test]
    fn an_arm_that_goes_out_and_back_under_a_frozen_camera_moves() {
        let c = VisualCrossCheck::default();
        let idle = IdleTrim::default();
        let kin = out_and_back();
        // the threshold calibration gives 1 mm noise (its p99.5 single-frame delta, ~5 mm)
        let th = RobotThresholds {
            translation_m: 0.005,
            ..th()
        };
        // the net motion between the run's ends says still; the path says ~12 cm/s
        let (net, _) = kin.mean_rates(60, 181, idle.end_frames);
        assert!(net < 0.005, "{net}");
        let (path, _) = kin.path_rates(60, 181, 8);
        assert!((0.09..0.14).contains(&path), "{path}");
        // a camera frozen over the whole excursion (121 of 300 frames): a capture defect
        let frozen = vec![("head".to_string(), vec![r(60, 181)])];
        let mut ev = Vec::new();
        let out = c.check(&kin, &th, &idle, &frozen, &informative(&frozen), &mut ev);
        assert_eq!(out.frozen_camera.as_deref(), Some("head"), "{ev:?}");
        assert!(out.still.is_empty());
        // frozen over the noisy still stretch: the robot is still, the finding withdrawn
        let (noise_rate, _) = kin.path_rates(190, 300, 8);
        assert!(noise_rate < 0.005, "1 mm noise reads as {noise_rate} m/s");
        let frozen = vec![("head".to_string(), vec![r(190, 300)])];
        let out = c.check(
            &kin,
            &th,
            &idle,
            &frozen,
            &informative(&frozen),
            &mut Vec::new(),
        );
        assert_eq!(out.frozen_camera, None);
        assert!(out.jitter.is_empty(), "{:?}", out.jitter);
        assert_eq!(out.still, vec![r(190, 300)]);
    }
}
