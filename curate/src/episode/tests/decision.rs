//! The per-episode decision ([`curate_episode`]) as a table: each case describes one episode's
//! measurements in a few words (how the arm moves, what the head camera shows, the hands, the
//! language, the clocks), [`build`] makes its signal table, camera metrics and hand
//! confidences, and [`check`] compares the curated row, rendered on one line, with the
//! expectation: the outcome, its segments or drop reason, then every removal (the rules that
//! fired) with its range and camera.

use std::ops::Range;

use super::*;
use crate::vision::decode::DecodeFailure;
use crate::vision::egocentric::HandJoint;

/// The head camera's name.
const HEAD: &str = "head";
/// Metres per frame while the arm moves (0.1 m/s at 30 fps): above the fallback single-frame
/// threshold (2 mm), half of it below, and far below the tremble and jerk floors.
const STEP_M: f32 = 0.1 / 30.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// A robot whose state maps the left end-effector position (the signal rules run).
    Robot,
    /// A robot with joint-only state (the signal rules cannot run).
    RobotWithoutPose,
    /// An egocentric human recording (no signal rules; the egocentric ones).
    Human,
}

/// One episode at 30 fps (native = target frames), one head camera showing every frame.
#[derive(Debug, Clone)]
struct Case {
    source: Source,
    frames: u64,
    /// The frames on which the arm moves along x (still before and after): the idle runs are
    /// `[0, start)` and `[end, frames)`.
    moves: Range<u64>,
    /// Frames inside `moves` on which the arm pauses.
    pause: Option<Range<u64>>,
    /// A held picture: images `start + 1 .. end` repeat image `start` exactly.
    frozen: Option<Range<u64>>,
    /// Decoding fails at this image.
    undecodable_at: Option<u64>,
    /// Frames on which the hands are out of view (human sources).
    hands_out: Option<Range<u64>>,
    language: &'static str,
    /// The state stays still while the action moves.
    untracked: bool,
    /// Every signal sample lies one native period off its grid time.
    misaligned: bool,
    /// The signal table maps the head camera onto images it does not have.
    bad_frame_index: bool,
}

impl Default for Case {
    fn default() -> Self {
        Case {
            source: Source::Robot,
            frames: 300,
            moves: 30..270,
            pause: None,
            frozen: None,
            undecodable_at: None,
            hands_out: None,
            language: "pick up the red cup",
            untracked: false,
            misaligned: false,
            bad_frame_index: false,
        }
    }
}

/// The measurements of `case`.
fn build(
    case: &Case,
) -> (
    EpisodeRecord,
    SignalTable,
    Vec<CameraMeasure>,
    Option<HandConfidences>,
) {
    let n = case.frames as usize;
    let inside = |r: &Option<Range<u64>>, k: u64| r.as_ref().is_some_and(|r| r.contains(&k));
    // frame k moves when the steps into it and out of it are both taken: steps into frames
    // moves.start ..= moves.end
    let mut x = vec![0.0f32; n];
    for k in 1..n {
        let k64 = k as u64;
        let step = k64 >= case.moves.start
            && k64 <= case.moves.end
            && !inside(&case.pause, k64)
            && !inside(&case.pause, k64 - 1);
        x[k] = x[k - 1] + if step { STEP_M } else { 0.0 };
    }
    let mut pose_mask = SlotMask::EMPTY;
    if case.source != Source::RobotWithoutPose {
        for slot in 0..3 {
            pose_mask.set(slot);
        }
    }
    let pose = |x: f32| {
        let mut v = [0.0f32; ACTION_DIM];
        v[0] = x;
        v[2] = 0.5;
        v
    };
    let state: Vec<_> = x
        .iter()
        .map(|&x| pose(if case.untracked { 0.0 } else { x }))
        .collect();
    let action: Vec<_> = x.iter().map(|&x| pose(x)).collect();
    let t: Vec<f64> = (0..n).map(|k| k as f64 / 30.0).collect();
    let mut native = Vec::new();
    if case.bad_frame_index {
        native.push(NativeColumn {
            name: format!("{HEAD}/frame_index"),
            width: 1,
            values: (0..n).map(|k| (k + n) as f32).collect(),
        });
        native.push(NativeColumn {
            name: format!("{HEAD}/skew_s"),
            width: 1,
            values: vec![0.0; n],
        });
    }
    let source_type = match case.source {
        Source::Human => SourceType::Human,
        _ => SourceType::Real,
    };
    let signals = SignalTable {
        episode_id: EpisodeId::derive("table", "case").unwrap(),
        timestamps_s: t.clone(),
        native_index: (0..n as u64).collect(),
        native_time_s: t
            .iter()
            .map(|t| if case.misaligned { t + 1.0 / 30.0 } else { *t })
            .collect(),
        action,
        action_mask: vec![pose_mask; n],
        state,
        state_mask: vec![pose_mask; n],
        native,
    };
    let (record, _, mut cameras) = episode(n, case.frames, 0..0, None);
    let record = EpisodeRecord {
        episode_id: signals.episode_id.clone(),
        source_type,
        language: case.language.into(),
        cameras: record
            .cameras
            .into_iter()
            .map(|c| CameraRef {
                name: HEAD.into(),
                ..c
            })
            .collect(),
        ..record
    };
    let cam = &mut cameras[0];
    cam.name = HEAD.into();
    for f in &mut cam.metrics.frames {
        if inside(&case.frozen, f.frame) && case.frozen.as_ref().is_some_and(|r| f.frame > r.start)
        {
            f.diff_mad = 0.0;
            f.exact_repeat = true;
            f.repeat_lag = 1;
        }
    }
    if let Some(at) = case.undecodable_at {
        cam.metrics.frames.truncate(at as usize);
        cam.metrics.failure = Some(DecodeFailure {
            frame: at,
            message: "corrupt packet".into(),
        });
    }
    let hands = (case.source == Source::Human).then(|| HandConfidences {
        frames: n,
        left: vec![HandJoint {
            name: "leftHand".into(),
            confidence: Some(
                (0..case.frames)
                    .map(|k| if inside(&case.hands_out, k) { 0.0 } else { 1.0 })
                    .collect(),
            ),
            in_image: None,
        }],
        right: Vec::new(),
    });
    (record, signals, cameras, hands)
}

/// The row on one line: `<outcome> <segments | drop reason>`, then `; <reason> [a,b)` and
/// ` on <camera>` for every removal, then the way the signal level went when it was skipped.
fn render(row: &CuratedRecord) -> String {
    let range = |r: &FrameRange| format!("[{},{})", r.start, r.end);
    let mut s = match row.outcome {
        Outcome::Kept => "kept".to_string(),
        Outcome::Trimmed => "trimmed".to_string(),
        Outcome::Dropped => "dropped".to_string(),
    };
    match row.drop_reason {
        Some(r) => s += &format!(" {}", r.code()),
        None => {
            let segments: Vec<String> = row.segments.iter().map(range).collect();
            s += &format!(" {}", segments.join(" "));
        }
    }
    for r in &row.removed {
        s += &format!("; {} {}", r.reason.code(), range(&r.range));
        if let Some(c) = &r.camera {
            s += &format!(" on {c}");
        }
    }
    if row
        .evidence
        .iter()
        .any(|e| e.name == EVIDENCE_SIGNAL_SKIPPED_NO_POSE)
    {
        s += &format!("; {EVIDENCE_SIGNAL_SKIPPED_NO_POSE}");
    }
    s
}

/// Curates `case` with the default config and compares the rendered row with `expect`.
fn check(name: &str, case: Case, expect: &str) {
    let (record, signals, cameras, hands) = build(&case);
    let inp = EpisodeInputs {
        record: &record,
        signals: &signals,
        cameras: &cameras,
        hands: hands.as_ref(),
    };
    let row = curate_episode(&inp, &calibration(), &CurateConfig::default());
    row.validate()
        .unwrap_or_else(|e| panic!("{name}: invalid row: {e}"));
    let got = render(&row);
    assert_eq!(got, expect, "{name}: {case:?}\n{row:#?}");
}

#[test]
fn the_rules_of_one_episode_and_how_they_interact() {
    let robot = Case::default;
    let human = || Case {
        source: Source::Human,
        ..Case::default()
    };
    let cases: Vec<(&str, Case, &str)> = vec![
        (
            "a robot still at both ends: the idle runs are trimmed",
            robot(),
            "trimmed [30,270); signal.idle_head [0,30); signal.idle_tail [270,300)",
        ),
        (
            "a robot moving throughout is kept whole",
            Case {
                moves: 0..300,
                ..robot()
            },
            "kept [0,300)",
        ),
        (
            "a human recording is not idle-trimmed: the signal rules are the robots'",
            human(),
            "kept [0,300)",
        ),
        (
            "a joint-only robot: the signal rules are skipped, the episode kept",
            Case {
                source: Source::RobotWithoutPose,
                ..robot()
            },
            "kept [0,300); signal.rules_skipped_no_pose",
        ),
        (
            "a pause mid-episode is never cut",
            Case {
                pause: Some(120..150),
                ..robot()
            },
            "trimmed [30,270); signal.idle_head [0,30); signal.idle_tail [270,300)",
        ),
        (
            "a freeze inside the idle head: the still robot explains it, the idle trim removes it",
            Case {
                frozen: Some(5..25),
                ..robot()
            },
            "trimmed [30,270); signal.idle_head [0,30); signal.idle_tail [270,300)",
        ),
        (
            "a freeze while the arm moves, after the idle trim: a cut between two segments",
            Case {
                frames: 600,
                moves: 30..570,
                frozen: Some(200..230),
                ..robot()
            },
            "trimmed [30,200) [230,570); signal.idle_head [0,30); \
             vision.frozen_frames [200,230) on head; signal.idle_tail [570,600)",
        ),
        (
            "a frozen picture of a paused robot is not a defect: withdrawn, the pause kept",
            Case {
                frames: 600,
                moves: 30..570,
                pause: Some(195..240),
                frozen: Some(200..230),
                ..robot()
            },
            "trimmed [30,570); signal.idle_head [0,30); signal.idle_tail [570,600)",
        ),
        (
            "a freeze that leaves a short piece: the piece is removed too",
            Case {
                frozen: Some(120..140),
                ..robot()
            },
            "trimmed [140,270); signal.idle_head [0,30); vision.frozen_frames [120,140) on head; \
             signal.idle_tail [270,300); curate.segment_too_short [30,120)",
        ),
        (
            "a camera frozen while the arm moves on much of the episode drops it",
            Case {
                frozen: Some(60..200),
                ..robot()
            },
            "dropped signal.frozen_camera; signal.frozen_camera [60,200) on head",
        ),
        (
            "too short once trimmed: the one segment left is under min_segment_frames",
            Case {
                moves: 100..200,
                ..robot()
            },
            "dropped curate.segment_too_short; signal.idle_head [0,100); \
             signal.idle_tail [200,300); curate.segment_too_short [100,200)",
        ),
        (
            "trimmed by more than max_removed_fraction: excessive removal wins over the trim",
            Case {
                moves: 110..180,
                ..robot()
            },
            "dropped curate.excessive_removal; signal.idle_head [0,110); \
             signal.idle_tail [180,300)",
        ),
        (
            "a head camera frozen throughout: mostly frozen before excessive removal",
            Case {
                frozen: Some(0..300),
                ..human()
            },
            "dropped curate.mostly_frozen; vision.frozen_frames [0,300) on head",
        ),
        (
            "a state that does not track the action drops the episode before any trim",
            Case {
                untracked: true,
                ..robot()
            },
            "dropped signal.untracked_state",
        ),
        (
            "signal samples off their grid times: misaligned, dropped before any trim",
            Case {
                misaligned: true,
                ..robot()
            },
            "dropped signal.misaligned",
        ),
        (
            "an undecodable camera drops the episode whatever the signals say",
            Case {
                undecodable_at: Some(150),
                ..robot()
            },
            "dropped vision.undecodable; vision.undecodable [150,300) on head",
        ),
        (
            "undecodable before invalid language (vision comes first)",
            Case {
                undecodable_at: Some(150),
                language: "",
                ..human()
            },
            "dropped vision.undecodable; vision.undecodable [150,300) on head",
        ),
        (
            "an empty instruction drops a human recording",
            Case {
                language: "",
                ..human()
            },
            "dropped vision.invalid_language",
        ),
        (
            "hands out of view are removed from a human recording",
            Case {
                hands_out: Some(140..160),
                ..human()
            },
            "trimmed [0,140) [160,300); vision.hands_out_of_view [140,160)",
        ),
        (
            "a camera mapping the signal table cannot make: unreadable input",
            Case {
                bad_frame_index: true,
                ..robot()
            },
            "dropped curate.unreadable_input",
        ),
    ];
    for (name, case, expect) in cases {
        check(name, case, expect);
    }
}
