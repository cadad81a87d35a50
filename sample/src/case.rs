//! The catalogue of episodes: what each one plants, where, how strongly, and what cleaning must
//! conclude. docs/sample-data.md is the prose version of this file.
//!
//! Every planted item is a [`Planted`]: a named effect over a span of seconds, on one camera or
//! all, with its strength and the reason the rule must report — or `None` for a near-threshold
//! case that must not fire. The expected outcome of an episode is derived from its items by
//! [`expected_outcome`], on the target-fps grid, with the SPEC §4 episode rules.

use wamdata_manifests::Reason;
use wamdata_manifests::curated::FrameRange;
use wamdata_manifests::ground_truth::{TruthOutcome, TruthRange};

/// How large a sample to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    /// Every case once, short episodes: for tests (< 30 s to write).
    Tiny,
    /// Every case plus clean episodes: the demo (< 2 min).
    Small,
    /// Every case plus many longer clean episodes: benchmarks (≥ 10 min of video).
    Medium,
}

impl Scale {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Scale::Tiny => "tiny",
            Scale::Small => "small",
            Scale::Medium => "medium",
        }
    }

    /// Parses `tiny`, `small` or `medium`.
    pub fn parse(s: &str) -> Option<Scale> {
        match s {
            "tiny" => Some(Scale::Tiny),
            "small" => Some(Scale::Small),
            "medium" => Some(Scale::Medium),
            _ => None,
        }
    }

    /// Extra clean episodes per sub-dataset, and their length in target frames.
    pub fn clean_extra(self) -> (usize, u64) {
        match self {
            Scale::Tiny => (0, 200),
            Scale::Small => (2, 240),
            Scale::Medium => (10, 450),
        }
    }
}

/// A picture-level effect on frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VisionKind {
    /// Near-black frames of this mean grey level, with sensor noise.
    Black(u8),
    /// Near-white frames of this grey level.
    White(u8),
    /// One solid colour.
    Solid([u8; 3]),
    /// The picture stops: every frame of the span repeats the span's first frame exactly.
    Frozen,
    /// Every `n`-th frame of the span repeats its predecessor exactly.
    Duplicates(usize),
    /// Box blur of this radius (pixels).
    Blur(usize),
    /// Exposure gain (over > 1, under < 1).
    Gain(f32),
    /// Exposure flicker: the gain alternates 1 and 1 + amp frame to frame.
    Flicker(f32),
    /// The view shifts by a fraction of its size at the span start and stays shifted (a bump).
    Jump(f32),
    /// A continuous fast pan of this many view widths per second (not a jump).
    FastPan(f32),
}

/// What an item does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Effect {
    /// A picture defect.
    Vision(VisionKind),
    /// The robot is static (rate 0) or drifts (rate > 0) in the span.
    Static {
        /// Motion rate relative to normal.
        rate: f64,
    },
    /// State noise of this σ (m) while the robot and the pictures are still.
    Jitter(f64),
    /// A one-frame state spike of this size (m, z axis).
    Spike(f64),
    /// A triangular state bump of this height (m) over four frames: a jerk burst.
    Jerk(f64),
    /// Joint-space arms: a one-sample glitch of one joint's recorded state (the sample nearest
    /// the span start), in degrees; the end-effector jump is what forward kinematics makes of
    /// it (`crate::sources::so101`).
    JointSpike {
        /// The joint's index in the arm's chain order.
        joint: usize,
        /// The glitch, degrees.
        deg: f64,
    },
    /// Joint-space arms: the arm really steps — one joint jumps by `deg` between the two
    /// frames around the span's midpoint and stays there (state, action and pictures alike).
    JointStep {
        /// The joint's index in the arm's chain order.
        joint: usize,
        /// The step, degrees.
        deg: f64,
    },
    /// The state does not track the action: std ratio and correlation per position axis.
    Untracked {
        /// std(state) / std(action).
        ratio: f64,
        /// Pearson correlation of state with action.
        corr: f64,
    },
    /// Table timestamps shifted by this many frame periods on a fraction of the frames (the
    /// span), so video time and signal time disagree there.
    Misaligned(f64),
    /// Both hands leave the view (egocentric).
    HandsOut,
    /// The hands sit at the edge of the view but inside it (egocentric).
    HandsEdge,
    /// The language annotation is empty (egocentric).
    EmptyLanguage,
    /// `llm_description` is empty but `which_llm_description` = 2 points at a valid second one.
    SecondDescription,
    /// The head video is cut at this fraction of its bytes (its `mdat` cut short and its `moov`
    /// lost: `ingest.truncated_file`).
    Truncate(f64),
    /// A run of the head video's sample data is zeroed (container intact: undecodable).
    Corrupt(f64),
}

/// One planted item.
#[derive(Debug, Clone, PartialEq)]
pub struct Planted {
    /// The defect name used in ground_truth.json and docs/sample-data.md.
    pub name: &'static str,
    /// Span start, seconds from the episode start.
    pub start_s: f64,
    /// Span end, seconds.
    pub end_s: f64,
    /// Camera index in the source's camera list (`None`: all cameras / not a camera).
    pub camera: Option<usize>,
    /// Its strength in `unit`.
    pub strength: f64,
    /// The unit of `strength`.
    pub unit: &'static str,
    /// What the rule must report (`None`: a near miss that must not fire).
    pub expect: Option<Reason>,
    /// The effect.
    pub effect: Effect,
}

/// One episode of the catalogue.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// A short name (`black_head`, `clean_3`, …); part of the native id.
    pub name: String,
    /// Length in frames on the target grid.
    pub target_frames: u64,
    /// What is planted.
    pub items: Vec<Planted>,
}

impl Case {
    fn new(name: &str, target_frames: u64, items: Vec<Planted>) -> Case {
        Case {
            name: name.to_string(),
            target_frames,
            items,
        }
    }

    /// The episode's duration in seconds at `target_fps`.
    pub fn duration_s(&self, target_fps: f64) -> f64 {
        self.target_frames as f64 / target_fps
    }

    /// The static spans of the motion clock.
    pub fn static_spans(&self) -> Vec<crate::motion::StaticSpan> {
        self.items
            .iter()
            .filter_map(|p| match p.effect {
                Effect::Static { rate } => Some(crate::motion::StaticSpan {
                    start_s: p.start_s,
                    end_s: p.end_s,
                    rate,
                }),
                Effect::Jitter(_) => Some(crate::motion::StaticSpan {
                    start_s: p.start_s,
                    end_s: p.end_s,
                    rate: 0.0,
                }),
                _ => None,
            })
            .collect()
    }
}

#[allow(clippy::too_many_arguments)]
fn item(
    name: &'static str,
    span: (f64, f64),
    camera: Option<usize>,
    strength: f64,
    unit: &'static str,
    expect: Option<Reason>,
    effect: Effect,
) -> Planted {
    Planted {
        name,
        start_s: span.0,
        end_s: span.1,
        camera,
        strength,
        unit,
        expect,
        effect,
    }
}

fn vision(
    name: &'static str,
    span: (f64, f64),
    strength: f64,
    unit: &'static str,
    expect: Option<Reason>,
    k: VisionKind,
) -> Planted {
    item(
        name,
        span,
        Some(0),
        strength,
        unit,
        expect,
        Effect::Vision(k),
    )
}

/// Clean episodes: `n` of them, `frames` long.
fn clean(n: usize, frames: u64, first: usize) -> Vec<Case> {
    (0..n)
        .map(|i| Case::new(&format!("clean_{}", first + i), frames, vec![]))
        .collect()
}

/// The cases of one sub-dataset of the sample, by a tag the source writers use
/// (`egocentric`, `agibot`, `robocoin_cobot`, `robocoin_g1`, `droid`, `interndata_genie1`,
/// `interndata_franka`, `so101`). Durations are in target frames at `target_fps`.
pub fn catalogue(tag: &str, scale: Scale, target_fps: f64) -> Vec<Case> {
    use Reason as R;
    use VisionKind as V;
    let (extra, clean_len) = scale.clean_extra();
    let s = |frames: f64| frames / target_fps; // target frames → seconds
    let mut cases = vec![Case::new("clean_0", 200, vec![])];
    let long = 300u64; // mid-episode defects: both sides keep ≥ 129 target frames
    match tag {
        "egocentric" => cases.extend([
            Case::new(
                "hands_out",
                long,
                vec![item(
                    "hands_out_of_view",
                    (s(140.0), s(170.0)),
                    None,
                    1.0,
                    "both hands",
                    Some(R::HandsOutOfView),
                    Effect::HandsOut,
                )],
            ),
            Case::new(
                "hands_edge",
                200,
                vec![item(
                    "hands_at_edge",
                    (s(60.0), s(100.0)),
                    None,
                    0.9,
                    "fraction of half-width from centre",
                    None,
                    Effect::HandsEdge,
                )],
            ),
            Case::new(
                "empty_language",
                200,
                vec![item(
                    "empty_language",
                    (0.0, s(200.0)),
                    None,
                    0.0,
                    "characters",
                    Some(R::InvalidLanguage),
                    Effect::EmptyLanguage,
                )],
            ),
            Case::new(
                "second_description",
                200,
                vec![item(
                    "second_description",
                    (0.0, s(200.0)),
                    None,
                    2.0,
                    "which_llm_description",
                    None,
                    Effect::SecondDescription,
                )],
            ),
            Case::new(
                "truncated_video",
                200,
                vec![item(
                    "truncated_mp4",
                    (0.0, s(200.0)),
                    None,
                    0.5,
                    "fraction of bytes kept",
                    Some(R::TruncatedFile),
                    Effect::Truncate(0.5),
                )],
            ),
            Case::new(
                "mostly_frozen",
                200,
                vec![vision(
                    "frozen_93pct",
                    (s(14.0), s(200.0)),
                    0.93,
                    "fraction of frames",
                    Some(R::MostlyFrozen),
                    V::Frozen,
                )],
            ),
            Case::new(
                "frozen_87pct",
                200,
                vec![vision(
                    "frozen_87pct",
                    (s(26.0), s(200.0)),
                    0.87,
                    "fraction of frames",
                    Some(R::ExcessiveRemoval),
                    V::Frozen,
                )],
            ),
            Case::new(
                "fast_pan",
                200,
                vec![vision(
                    "fast_pan",
                    (s(80.0), s(110.0)),
                    2.0,
                    "view widths per second",
                    None,
                    V::FastPan(2.0),
                )],
            ),
        ]),
        "agibot" => cases.extend([
            Case::new(
                "idle_pause",
                long,
                vec![
                    item(
                        "idle_head",
                        (0.0, 1.2),
                        None,
                        0.0,
                        "motion rate",
                        Some(R::IdleHead),
                        Effect::Static { rate: 0.0 },
                    ),
                    item(
                        "mid_pause",
                        (s(140.0), s(140.0) + 1.5),
                        None,
                        0.0,
                        "motion rate",
                        None,
                        Effect::Static { rate: 0.0 },
                    ),
                    item(
                        "idle_tail",
                        (s(300.0) - 1.2, s(300.0) + 1.0),
                        None,
                        0.0,
                        "motion rate",
                        Some(R::IdleTail),
                        Effect::Static { rate: 0.0 },
                    ),
                ],
            ),
            Case::new(
                "slow_start",
                200,
                vec![item(
                    "slow_start",
                    (0.0, 1.2),
                    None,
                    0.5,
                    "motion rate",
                    None,
                    Effect::Static { rate: 0.5 },
                )],
            ),
            Case::new(
                "idle_drift",
                200,
                vec![item(
                    "idle_drift_head",
                    (0.0, 1.2),
                    None,
                    0.05,
                    "motion rate",
                    Some(R::IdleHead),
                    Effect::Static { rate: 0.05 },
                )],
            ),
            Case::new(
                "jitter_tail",
                200,
                vec![item(
                    "sensor_jitter",
                    (s(200.0) - 1.5, s(200.0) + 1.0),
                    None,
                    0.008,
                    "m (state σ)",
                    Some(R::SensorJitter),
                    Effect::Jitter(0.008),
                )],
            ),
            Case::new(
                "corrupt_video",
                200,
                vec![item(
                    "corrupt_mp4",
                    (0.0, s(200.0)),
                    Some(0),
                    0.3,
                    "fraction of sample bytes zeroed",
                    Some(R::Undecodable),
                    Effect::Corrupt(0.3),
                )],
            ),
            Case::new(
                "spike",
                long,
                vec![item(
                    "state_spike",
                    (s(150.0), s(151.0)),
                    None,
                    0.15,
                    "m",
                    Some(R::SpikeOutlier),
                    Effect::Spike(0.15),
                )],
            ),
            Case::new(
                "jerk",
                long,
                vec![item(
                    "state_jerk",
                    (s(150.0), s(150.0) + 4.0 / 30.0),
                    None,
                    0.03,
                    "m bump over 4 frames",
                    Some(R::JerkOutlier),
                    Effect::Jerk(0.03),
                )],
            ),
            // Rate-converted frames on a long-GOP H.264 head camera (x264 CRF 23, one key
            // frame a second, as AgiBot World's videos): the duplicates go through the codec.
            Case::new(
                "duplicates_late",
                200,
                vec![vision(
                    "duplicated_frames",
                    (s(160.0), s(200.0)),
                    3.0,
                    "every n-th frame repeated",
                    Some(R::DuplicateFrames),
                    V::Duplicates(3),
                )],
            ),
        ]),
        "robocoin_cobot" => cases.extend([
            Case::new(
                "black_head",
                200,
                vec![vision(
                    "black_frames",
                    (0.0, s(12.0)),
                    6.0,
                    "mean grey level",
                    Some(R::BlackFrames),
                    V::Black(6),
                )],
            ),
            Case::new(
                "dim",
                200,
                vec![vision(
                    "dim_not_black",
                    (s(60.0), s(90.0)),
                    0.55,
                    "gain",
                    None,
                    V::Gain(0.55),
                )],
            ),
            Case::new(
                "white_flash",
                long,
                vec![vision(
                    "white_flash",
                    (s(148.0), s(151.0)),
                    252.0,
                    "mean grey level",
                    Some(R::WhiteFrames),
                    V::White(252),
                )],
            ),
            Case::new(
                "misaligned_2_5",
                200,
                vec![item(
                    "misaligned_2_5pct",
                    (s(100.0), s(105.0)),
                    None,
                    0.025,
                    "fraction of frames",
                    Some(R::Misaligned),
                    Effect::Misaligned(0.75),
                )],
            ),
            Case::new(
                "misaligned_1",
                200,
                vec![item(
                    "misaligned_1pct",
                    (s(100.0), s(102.0)),
                    None,
                    0.01,
                    "fraction of frames",
                    None,
                    Effect::Misaligned(0.75),
                )],
            ),
            Case::new(
                "misaligned_1_5",
                200,
                vec![item(
                    "misaligned_1_5pct",
                    (s(60.0), s(63.0)),
                    None,
                    0.015,
                    "fraction of frames",
                    None,
                    Effect::Misaligned(0.75),
                )],
            ),
            // Frame repeats on the head camera, encoded as LeRobot writes (GOP 2, CRF 30). The
            // duplicates do not survive that codec: every other frame is a key frame coded
            // afresh and CRF 30 re-quantises the sensor noise, so a repeated picture decodes
            // as different as any other (measured on the tiny sample: mean difference 0.83
            // grey levels at the repeats, 0.89 and 0.94 at the other frames, σ 0.09; none
            // bit-exact). Planted as the data really is, and expected to be kept; the
            // duplicates that a long-GOP codec keeps visible are AgiBot's `duplicates_late`.
            Case::new(
                "duplicates_tail",
                200,
                vec![vision(
                    "duplicated_frames",
                    (s(160.0), s(200.0)),
                    3.0,
                    "every n-th frame repeated",
                    None,
                    V::Duplicates(3),
                )],
            ),
            Case::new(
                "frozen_mid",
                long,
                vec![vision(
                    "frozen_frames",
                    (s(140.0), s(160.0)),
                    20.0,
                    "frames",
                    Some(R::FrozenFrames),
                    V::Frozen,
                )],
            ),
        ]),
        "robocoin_g1" => cases.extend([Case::new(
            "solid_tail",
            200,
            vec![vision(
                "solid_colour",
                (s(185.0), s(200.0)),
                3.0,
                "grey levels of noise",
                Some(R::SolidColorFrames),
                V::Solid([40, 120, 200]),
            )],
        )]),
        "droid" => cases.extend([
            Case::new(
                "untracked",
                200,
                vec![item(
                    "untracked_state",
                    (0.0, s(200.0)),
                    None,
                    4.0,
                    "std ratio (corr ≈ 0)",
                    Some(R::UntrackedState),
                    Effect::Untracked {
                        ratio: 4.0,
                        corr: 0.0,
                    },
                )],
            ),
            Case::new(
                "untracked_near_ratio",
                200,
                vec![item(
                    "untracked_ratio_2_5",
                    (0.0, s(200.0)),
                    None,
                    2.5,
                    "std ratio (corr ≈ 0)",
                    None,
                    Effect::Untracked {
                        ratio: 2.5,
                        corr: 0.0,
                    },
                )],
            ),
            Case::new(
                "untracked_near_corr",
                200,
                vec![item(
                    "untracked_corr_0_7",
                    (0.0, s(200.0)),
                    None,
                    0.7,
                    "correlation (ratio 4)",
                    None,
                    Effect::Untracked {
                        ratio: 4.0,
                        corr: 0.7,
                    },
                )],
            ),
            Case::new(
                "frozen_camera",
                200,
                vec![item(
                    "frozen_camera_moving_arm",
                    (s(60.0), s(140.0)),
                    Some(2),
                    0.4,
                    "fraction of frames",
                    Some(R::FrozenCamera),
                    Effect::Vision(V::Frozen),
                )],
            ),
            Case::new(
                "blur_mid",
                long,
                vec![vision(
                    "blurred_frames",
                    (s(140.0), s(160.0)),
                    3.0,
                    "box radius px",
                    Some(R::BlurredFrames),
                    V::Blur(3),
                )],
            ),
            Case::new(
                "blur_mild",
                200,
                vec![vision(
                    "blur_mild",
                    (s(60.0), s(80.0)),
                    1.0,
                    "box radius px",
                    None,
                    V::Blur(1),
                )],
            ),
        ]),
        "interndata_genie1" => cases.extend([
            Case::new(
                "over_tail",
                200,
                vec![vision(
                    "over_exposure",
                    (s(180.0), s(200.0)),
                    2.4,
                    "gain",
                    Some(R::OverExposure),
                    V::Gain(2.4),
                )],
            ),
            Case::new(
                "over_mild",
                200,
                vec![vision(
                    "over_exposure_mild",
                    (s(60.0), s(90.0)),
                    1.25,
                    "gain",
                    None,
                    V::Gain(1.25),
                )],
            ),
            Case::new(
                "under_head",
                200,
                vec![vision(
                    "under_exposure",
                    (0.0, s(20.0)),
                    0.22,
                    "gain",
                    Some(R::UnderExposure),
                    V::Gain(0.22),
                )],
            ),
            Case::new(
                "flicker_mid",
                long,
                vec![vision(
                    "exposure_flicker",
                    (s(140.0), s(160.0)),
                    0.45,
                    "gain swing",
                    Some(R::ExposureFlicker),
                    V::Flicker(0.45),
                )],
            ),
            Case::new(
                "flicker_mild",
                200,
                vec![vision(
                    "exposure_flicker_mild",
                    (s(60.0), s(90.0)),
                    0.06,
                    "gain swing",
                    None,
                    V::Flicker(0.06),
                )],
            ),
        ]),
        "interndata_franka" => cases.extend([
            // Jitter on a still robot whose cameras keep their noise (LeRobot's GOP 2 / CRF 30:
            // the still span decodes as noisy as the moving ones, so no camera can call it
            // static and the state decides, `signal::crosscheck`). 0.9 s: the set has no
            // other still frames, and 30 or more jittery ones would become the robot's noise
            // calibration (docs/cleaning.md, limits).
            Case::new(
                "jitter_noisy_cameras",
                200,
                vec![item(
                    "sensor_jitter",
                    (s(200.0) - 0.9, s(200.0) + 1.0),
                    None,
                    0.008,
                    "m (state σ)",
                    Some(R::SensorJitter),
                    Effect::Jitter(0.008),
                )],
            ),
            Case::new(
                "jump_mid",
                long,
                vec![vision(
                    "abrupt_jump",
                    (s(150.0), s(151.0)),
                    0.3,
                    "view fraction",
                    Some(R::AbruptJump),
                    V::Jump(0.3),
                )],
            ),
            Case::new(
                "loss_75pct",
                400,
                vec![vision(
                    "black_75pct",
                    (0.0, s(300.0)),
                    0.75,
                    "fraction of frames",
                    Some(R::ExcessiveRemoval),
                    V::Black(6),
                )],
            ),
            Case::new(
                "loss_65pct",
                400,
                vec![vision(
                    "black_65pct",
                    (0.0, s(260.0)),
                    0.65,
                    "fraction of frames",
                    Some(R::BlackFrames),
                    V::Black(6),
                )],
            ),
        ]),
        // The joint-space SO-101 arm (`crate::sources::so101`): its motion, its defects and
        // their truth go through forward kinematics of the real URDF. Defect names differ from
        // AgiBot's (the truth's near misses are looked up by name).
        "so101" => cases.extend([
            Case::new(
                "idle_pause",
                long,
                vec![
                    item(
                        "joints_idle_head",
                        (0.0, 1.2),
                        None,
                        0.0,
                        "motion rate",
                        Some(R::IdleHead),
                        Effect::Static { rate: 0.0 },
                    ),
                    item(
                        "joints_mid_pause",
                        (s(140.0), s(140.0) + 1.5),
                        None,
                        0.0,
                        "motion rate",
                        None,
                        Effect::Static { rate: 0.0 },
                    ),
                    item(
                        "joints_idle_tail",
                        (s(300.0) - 1.2, s(300.0) + 1.0),
                        None,
                        0.0,
                        "motion rate",
                        Some(R::IdleTail),
                        Effect::Static { rate: 0.0 },
                    ),
                ],
            ),
            Case::new(
                "idle_drift",
                200,
                vec![item(
                    "joints_idle_drift_head",
                    (0.0, 1.2),
                    None,
                    0.05,
                    "motion rate",
                    Some(R::IdleHead),
                    Effect::Static { rate: 0.05 },
                )],
            ),
            Case::new(
                "slow_start",
                200,
                vec![item(
                    "joints_slow_start",
                    (0.0, 1.2),
                    None,
                    0.5,
                    "motion rate",
                    None,
                    Effect::Static { rate: 0.5 },
                )],
            ),
            Case::new(
                "elbow_spike",
                long,
                vec![item(
                    "elbow_flex_spike",
                    (s(150.0), s(151.0)),
                    None,
                    15.0,
                    "deg on elbow_flex",
                    Some(R::SpikeOutlier),
                    Effect::JointSpike {
                        joint: 2,
                        deg: 15.0,
                    },
                )],
            ),
            Case::new(
                "pan_step",
                long,
                vec![item(
                    "shoulder_pan_step",
                    (s(149.0), s(151.0)),
                    None,
                    8.0,
                    "deg on shoulder_pan",
                    Some(R::JerkOutlier),
                    Effect::JointStep { joint: 0, deg: 8.0 },
                )],
            ),
        ]),
        other => panic!("no catalogue for {other}"),
    }
    cases.extend(clean(extra, clean_len, 1));
    cases
}

/// Whether a reason ends the episode rather than removing a range.
pub fn drops_episode(r: Reason) -> bool {
    use wamdata_manifests::reason::Stage;
    r.stage() == Stage::Ingest
        || matches!(
            r,
            Reason::UntrackedState
                | Reason::Misaligned
                | Reason::FrozenCamera
                | Reason::InvalidLanguage
                | Reason::Undecodable
                | Reason::MostlyFrozen
                | Reason::ExcessiveRemoval
        )
}

/// The SPEC §4 deletion thresholds the expected outcomes are derived with.
pub const MAX_LOSS_FRACTION: f64 = 0.70;
/// Video frozen for this fraction or more → dropped.
pub const FROZEN_DROP_FRACTION: f64 = 0.90;

/// Derives the expected outcome from the removed ranges (target grid) and the drop reasons the
/// items imply. `frozen_frames` counts the head camera's frozen target frames.
pub fn expected_outcome(
    target_frames: u64,
    mut removed: Vec<TruthRange>,
    drop: Option<Reason>,
    frozen_frames: u64,
) -> (TruthOutcome, Option<Reason>, Vec<TruthRange>) {
    removed.sort_by_key(|r| (r.frames.start, r.frames.end));
    if let Some(r) = drop {
        let outcome = if r.stage() == wamdata_manifests::reason::Stage::Ingest {
            TruthOutcome::Rejected
        } else {
            TruthOutcome::Dropped
        };
        return (outcome, Some(r), removed);
    }
    let mut covered = vec![false; target_frames as usize];
    for r in &removed {
        for f in r.frames.start..r.frames.end.min(target_frames) {
            covered[f as usize] = true;
        }
    }
    let lost = covered.iter().filter(|&&c| c).count() as f64 / target_frames.max(1) as f64;
    if frozen_frames as f64 >= FROZEN_DROP_FRACTION * target_frames as f64 {
        return (TruthOutcome::Dropped, Some(Reason::MostlyFrozen), removed);
    }
    if lost > MAX_LOSS_FRACTION {
        return (
            TruthOutcome::Dropped,
            Some(Reason::ExcessiveRemoval),
            removed,
        );
    }
    if removed.is_empty() {
        (TruthOutcome::Kept, None, removed)
    } else {
        (TruthOutcome::Trimmed, None, removed)
    }
}

/// Target frames (of a grid whose frame `j` takes native sample `source_index[j]`) whose
/// native sample lies in `native`.
pub fn target_range(source_index: &[usize], native: FrameRange) -> Option<FrameRange> {
    let inside = |j: &usize| (native.start..native.end).contains(&(source_index[*j] as u64));
    let first = (0..source_index.len()).find(inside)?;
    let last = (0..source_index.len()).rev().find(inside)?;
    Some(FrameRange {
        start: first as u64,
        end: last as u64 + 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TAGS: [&str; 8] = [
        "egocentric",
        "agibot",
        "robocoin_cobot",
        "robocoin_g1",
        "droid",
        "interndata_genie1",
        "interndata_franka",
        "so101",
    ];

    #[test]
    fn every_reason_a_rule_emits_is_planted_somewhere() {
        let mut seen = std::collections::BTreeSet::new();
        for tag in TAGS {
            for c in catalogue(tag, Scale::Tiny, 30.0) {
                for p in c.items {
                    if let Some(r) = p.expect {
                        seen.insert(r);
                    }
                }
            }
        }
        for r in [
            Reason::Undecodable,
            Reason::FrozenFrames,
            Reason::DuplicateFrames,
            Reason::BlackFrames,
            Reason::WhiteFrames,
            Reason::SolidColorFrames,
            Reason::OverExposure,
            Reason::UnderExposure,
            Reason::ExposureFlicker,
            Reason::BlurredFrames,
            Reason::AbruptJump,
            Reason::HandsOutOfView,
            Reason::InvalidLanguage,
            Reason::UntrackedState,
            Reason::Misaligned,
            Reason::IdleHead,
            Reason::IdleTail,
            Reason::JerkOutlier,
            Reason::SpikeOutlier,
            Reason::SensorJitter,
            Reason::FrozenCamera,
            Reason::ExcessiveRemoval,
            Reason::MostlyFrozen,
        ] {
            assert!(seen.contains(&r), "{r} is not planted");
        }
    }

    #[test]
    fn names_are_unique_per_sub_dataset_and_spans_inside_episodes() {
        for tag in TAGS {
            let cases = catalogue(tag, Scale::Medium, 15.0);
            let names: std::collections::BTreeSet<_> = cases.iter().map(|c| &c.name).collect();
            assert_eq!(names.len(), cases.len(), "{tag}");
            for c in &cases {
                for p in &c.items {
                    assert!(p.start_s < p.end_s, "{tag}/{}", c.name);
                    assert!(p.start_s >= 0.0, "{tag}/{}", c.name);
                }
            }
        }
    }

    #[test]
    fn outcomes_follow_the_deletion_rules() {
        let r = |s, e, reason| TruthRange {
            frames: FrameRange { start: s, end: e },
            reason,
            camera: None,
        };
        let (o, why, _) = expected_outcome(100, vec![], None, 0);
        assert_eq!((o, why), (TruthOutcome::Kept, None));
        let (o, _, _) = expected_outcome(100, vec![r(0, 10, Reason::IdleHead)], None, 0);
        assert_eq!(o, TruthOutcome::Trimmed);
        let (o, why, _) = expected_outcome(100, vec![r(0, 71, Reason::BlackFrames)], None, 0);
        assert_eq!(
            (o, why),
            (TruthOutcome::Dropped, Some(Reason::ExcessiveRemoval))
        );
        let (o, _, _) = expected_outcome(100, vec![r(0, 70, Reason::BlackFrames)], None, 0);
        assert_eq!(o, TruthOutcome::Trimmed);
        let (o, why, _) = expected_outcome(100, vec![r(10, 100, Reason::FrozenFrames)], None, 90);
        assert_eq!(
            (o, why),
            (TruthOutcome::Dropped, Some(Reason::MostlyFrozen))
        );
        let (o, why, _) = expected_outcome(100, vec![], Some(Reason::UnprobeableVideo), 0);
        assert_eq!(
            (o, why),
            (TruthOutcome::Rejected, Some(Reason::UnprobeableVideo))
        );
        assert_eq!(
            target_range(&[0, 2, 4, 6, 8], FrameRange { start: 3, end: 7 }),
            Some(FrameRange { start: 2, end: 4 })
        );
        assert_eq!(
            target_range(&[0, 2, 4], FrameRange { start: 5, end: 7 }),
            None
        );
    }
}
