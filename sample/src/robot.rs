//! Robot episodes: signals from the motion model with the planted signal defects, pictures that
//! follow the true motion with the planted picture defects, and the truth derived from both.

use wamdata_manifests::Reason;
use wamdata_manifests::curated::FrameRange;
use wamdata_manifests::ground_truth::{PlantedDefect, TruthRange};
use wamdata_manifests::rotation::{EulerConvention, Mat3, euler_to_matrix, mat_mul, transpose};

use crate::case::{Case, Effect, Planted, VisionKind};
use crate::motion::{ArmPose, ArmTrajectory, mean_speed, motion_times};
use crate::rng::Stream;
use crate::scene::{ArmView, Canvas, RobotCamera, RobotScene, box_blur, expose, fill};

/// Sensor noise of recorded positions (m), Euler angles (rad) and gripper closure.
pub const STATE_NOISE: [f64; 3] = [0.0003, 0.001, 0.002];
/// Per-pixel sensor noise, ± grey levels.
pub const PIXEL_NOISE: f32 = 4.0;
/// Static means translation slower than this (m/s) and rotation slower than
/// [`STATIC_ROT_RATE`] (SPEC §4 step 2).
pub const STATIC_SPEED: f64 = 0.02;
/// Static rotation rate, rad/s (5°/s).
pub const STATIC_ROT_RATE: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// One robot episode's signals on its native grid.
#[derive(Debug, Clone)]
pub struct RobotSignals {
    /// Native sample times, seconds from the episode start (as the sensors stamped them).
    pub ts: Vec<f64>,
    /// The true (noise-free) pose of each arm the embodiment has: what the cameras see.
    pub truth: Vec<[Option<ArmPose>; 2]>,
    /// Recorded state (with sensor noise and planted state defects).
    pub state: Vec<[Option<ArmPose>; 2]>,
    /// Commanded action: the next true pose (the last repeated).
    pub action: Vec<[Option<ArmPose>; 2]>,
}

/// Whether time `t` lies in the item's span (with the same 1 ns tolerance as [`native_range`],
/// so that pictures, signals and truth agree on which frames a span covers).
fn overlaps(p: &Planted, t: f64) -> bool {
    t >= p.start_s - 1e-9 && t < p.end_s - 1e-9
}

/// The first frame index (at `fps`) a span starting at `start_s` covers.
fn first_frame(start_s: f64, fps: f64) -> usize {
    (start_s * fps - 1e-6).ceil().max(0.0) as usize
}

/// Generates the signals of `case` at sample times `ts` for an embodiment with `arms`.
pub fn robot_signals(
    seed: u64,
    label: &str,
    case: &Case,
    ts: &[f64],
    arms: [bool; 2],
) -> RobotSignals {
    let mut rng = Stream::new(seed, &format!("{label}/motion"));
    let traj = [
        ArmTrajectory::new(&mut rng, 0),
        ArmTrajectory::new(&mut rng, 1),
    ];
    let spans = case.static_spans();
    let tau = motion_times(&spans, ts);
    let n = ts.len();
    let untracked = case.items.iter().find_map(|p| match p.effect {
        Effect::Untracked { ratio, corr } => Some((ratio, corr)),
        _ => None,
    });
    let jerk = case.items.iter().find_map(|p| match p.effect {
        Effect::Jerk(h) => Some((p.start_s, h)),
        _ => None,
    });
    let pose_at = |k: usize, i: usize, commanded: bool| -> ArmPose {
        let mut p = traj[k].pose(tau[i]);
        if let Some((ratio, corr)) = untracked
            && !commanded
        {
            let c = traj[k].centre();
            for a in 0..3 {
                let da = p.pos[a] - c[a];
                let db = traj[k].independent(tau[i], a);
                p.pos[a] = c[a] + ratio * (corr * da + (1.0 - corr * corr).sqrt() * db);
            }
        }
        if let Some((t0, h)) = jerk {
            // an abrupt 2-frame step of h along y that stays: the arm really jerked
            let dt = if ts.len() > 1 { ts[1] - ts[0] } else { 1.0 };
            let x = ((ts[i] - t0) / (2.0 * dt)).clamp(0.0, 1.0);
            p.pos[1] += h * x;
        }
        p
    };
    let mut truth = Vec::with_capacity(n);
    let mut action = Vec::with_capacity(n);
    for i in 0..n {
        let mut t = [None, None];
        let mut a = [None, None];
        for k in 0..2 {
            if arms[k] {
                t[k] = Some(pose_at(k, i, false));
                // the command is the next true pose (never the untracked state)
                a[k] = Some(pose_at(k, (i + 1).min(n - 1), true));
            }
        }
        truth.push(t);
        action.push(a);
    }
    let mut noise = Stream::new(seed, &format!("{label}/sensor"));
    let mut state = truth.clone();
    for (i, row) in state.iter_mut().enumerate() {
        for p in row.iter_mut().flatten() {
            for a in 0..3 {
                p.pos[a] += STATE_NOISE[0] * noise.normal();
                p.euler[a] += STATE_NOISE[1] * noise.normal();
            }
            p.closure = (p.closure + STATE_NOISE[2] * noise.normal()).clamp(0.0, 1.0);
            for item in &case.items {
                if let Effect::Jitter(sigma) = item.effect
                    && overlaps(item, ts[i])
                {
                    for a in 0..3 {
                        p.pos[a] += sigma * noise.normal();
                    }
                }
            }
        }
    }
    // spikes: one sample, the one nearest the span start (the one a target grid starting at
    // t = 0 picks there)
    for item in &case.items {
        if let Effect::Spike(h) = item.effect
            && let Some(i) = nearest_sample(ts, item.start_s)
        {
            for p in state[i].iter_mut().flatten() {
                p.pos[2] += h;
            }
        }
    }
    RobotSignals {
        ts: ts.to_vec(),
        truth,
        state,
        action,
    }
}

/// The index of the sample nearest to `t`.
pub fn nearest_sample(ts: &[f64], t: f64) -> Option<usize> {
    (0..ts.len()).min_by(|&a, &b| (ts[a] - t).abs().total_cmp(&(ts[b] - t).abs()))
}

/// Native sample times at `fps` over `duration_s`, with Gaussian jitter of `jitter_s` (kept
/// strictly increasing).
pub fn sample_times(seed: u64, label: &str, fps: f64, n: usize, jitter_s: f64) -> Vec<f64> {
    let mut rng = Stream::new(seed, &format!("{label}/clock"));
    let mut ts: Vec<f64> = (0..n)
        .map(|i| i as f64 / fps + if i == 0 { 0.0 } else { jitter_s * rng.normal() })
        .collect();
    for i in 1..n {
        let min = ts[i - 1] + 0.25 / fps;
        if ts[i] < min {
            ts[i] = min;
        }
    }
    ts
}

/// The source frame a video frame shows (frozen runs and duplicates repeat earlier frames).
pub fn source_frame(case: &Case, camera: usize, i: usize, fps: f64) -> usize {
    let t = i as f64 / fps;
    for p in &case.items {
        if !(p.camera.is_none() || p.camera == Some(camera)) || !overlaps(p, t) {
            continue;
        }
        let start = first_frame(p.start_s, fps);
        match p.effect {
            Effect::Vision(VisionKind::Frozen) => return start.min(i),
            Effect::Vision(VisionKind::Duplicates(n)) if i > start && (i - start) % n == n - 1 => {
                return i - 1;
            }
            _ => {}
        }
    }
    i
}

/// The picture edits of frame `k` of `camera`: (gain, fill colour and noise, blur radius, view
/// shift as a fraction of the size).
pub fn picture_edits(
    case: &Case,
    camera: usize,
    k: usize,
    fps: f64,
) -> (f32, Option<([u8; 3], f32)>, usize, f32) {
    let t = k as f64 / fps;
    let (mut gain, mut fill_c, mut blur, mut shift) = (1.0f32, None, 0usize, 0.0f32);
    for p in &case.items {
        if !(p.camera.is_none() || p.camera == Some(camera)) {
            continue;
        }
        if let Effect::Vision(VisionKind::Jump(f)) = p.effect
            && t >= p.start_s - 1e-9
        {
            shift += f;
        }
        if !overlaps(p, t) {
            continue;
        }
        match p.effect {
            Effect::Vision(VisionKind::Black(v)) => fill_c = Some(([v, v, v], 2.0)),
            Effect::Vision(VisionKind::White(v)) => fill_c = Some(([v, v, v], 2.0)),
            Effect::Vision(VisionKind::Solid(c)) => fill_c = Some((c, 3.0)),
            Effect::Vision(VisionKind::Blur(r)) => blur = r,
            Effect::Vision(VisionKind::Gain(g)) => gain *= g,
            Effect::Vision(VisionKind::Flicker(a)) => {
                let start = first_frame(p.start_s, fps);
                if k.saturating_sub(start) % 2 == 1 {
                    gain *= 1.0 + a;
                }
            }
            _ => {}
        }
    }
    (gain, fill_c, blur, shift)
}

/// A slow lighting drift (±4 %) so that a still scene is never bit-identical.
pub fn lighting(seed: u64, t: f64) -> f32 {
    let phase = (seed % 628) as f64 / 100.0;
    (1.0 + 0.04 * (0.5 * t + phase).sin()) as f32
}

fn view(p: &ArmPose) -> ArmView {
    ArmView {
        pos: p.pos,
        closure: p.closure,
        yaw: p.euler[2],
    }
}

/// Renders video frame `i` of `camera` (`kind` says what it sees) into `out`.
#[allow(clippy::too_many_arguments)]
pub fn render_robot_frame(
    scene: &RobotScene,
    kind: RobotCamera,
    camera: usize,
    case: &Case,
    sig: &RobotSignals,
    fps: f64,
    i: usize,
    out: &mut Canvas<'_>,
) {
    let k = source_frame(case, camera, i, fps).min(sig.truth.len() - 1);
    let (gain, fill_c, blur, shift) = picture_edits(case, camera, k, fps);
    let arms = [
        sig.truth[k][0].as_ref().map(view),
        sig.truth[k][1].as_ref().map(view),
    ];
    let shift_px = (
        (shift * out.w as f32) as i64,
        (shift * 0.6 * out.h as f32) as i64,
    );
    scene.render(kind, arms, shift_px, out);
    if blur > 0 {
        box_blur(out.px, out.w, out.h, blur);
    }
    let seed = scene.seed ^ camera as u64;
    match fill_c {
        Some((c, noise)) => fill(out.px, c, noise, seed, k as u64),
        None => expose(
            out.px,
            gain * lighting(seed, k as f64 / fps),
            PIXEL_NOISE,
            seed,
            k as u64,
        ),
    }
}

/// The rotation matrix of extrinsic "xyz" Euler angles.
pub fn euler_matrix(e: [f64; 3]) -> Mat3 {
    euler_to_matrix(e, EulerConvention::EXTRINSIC_XYZ).expect("finite angles")
}

/// Per-frame static flags from the true pose (translation < 2 cm/s and rotation < 5°/s for every
/// arm), by central differences.
pub fn static_flags(sig: &RobotSignals) -> Vec<bool> {
    let n = sig.ts.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let dt = (sig.ts[b] - sig.ts[a]).max(1e-9);
            (0..2).all(|k| match (sig.truth[a][k], sig.truth[b][k]) {
                (Some(p), Some(q)) => {
                    let d: f64 = (0..3)
                        .map(|x| (q.pos[x] - p.pos[x]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    let r = mat_mul(&transpose(&euler_matrix(p.euler)), &euler_matrix(q.euler));
                    let trace = r[0][0] + r[1][1] + r[2][2];
                    let angle = ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
                    d / dt < STATIC_SPEED && angle / dt < STATIC_ROT_RATE
                }
                _ => true,
            })
        })
        .collect()
}

/// The native frames of `[start_s, end_s)` on timestamps `ts`.
pub fn native_range(ts: &[f64], start_s: f64, end_s: f64) -> FrameRange {
    let start = ts
        .iter()
        .position(|&t| t >= start_s - 1e-9)
        .unwrap_or(ts.len()) as u64;
    let end = ts
        .iter()
        .position(|&t| t >= end_s - 1e-9)
        .unwrap_or(ts.len()) as u64;
    FrameRange {
        start,
        end: end.max(start),
    }
}

/// The reason a picture defect's frames are removed with.
pub fn vision_reason(k: VisionKind) -> Option<Reason> {
    Some(match k {
        VisionKind::Black(_) => Reason::BlackFrames,
        VisionKind::White(_) => Reason::WhiteFrames,
        VisionKind::Solid(_) => Reason::SolidColorFrames,
        VisionKind::Frozen => Reason::FrozenFrames,
        VisionKind::Duplicates(_) => Reason::DuplicateFrames,
        VisionKind::Blur(_) => Reason::BlurredFrames,
        VisionKind::Gain(g) if g > 1.0 => Reason::OverExposure,
        VisionKind::Gain(_) => Reason::UnderExposure,
        VisionKind::Flicker(_) => Reason::ExposureFlicker,
        VisionKind::Jump(_) => Reason::AbruptJump,
        VisionKind::FastPan(_) => return None,
    })
}

/// What the truth builder collects for one episode.
#[derive(Debug, Default)]
pub struct TruthParts {
    /// Planted defects for ground_truth.json.
    pub defects: Vec<PlantedDefect>,
    /// Expected removals (target grid).
    pub removed: Vec<TruthRange>,
    /// The drop / reject reason, if any item implies one.
    pub drop: Option<Reason>,
    /// Head-camera frozen frames on the target grid.
    pub frozen_frames: u64,
}

/// Builds the truth of the items of `case`: `ts` are the native times the video frames and
/// signal rows share (video frame `i` ↔ row `i`), `source_index` the target grid's native
/// picks, `cameras` the role names by camera index, and `static_flags` (robots) the true static
/// frames for idle spans.
pub fn truth_parts(
    case: &Case,
    ts: &[f64],
    source_index: &[usize],
    cameras: &[&str],
    static_flags: Option<&[bool]>,
) -> TruthParts {
    let mut out = TruthParts::default();
    let n = ts.len() as u64;
    for p in &case.items {
        let mut native = native_range(ts, p.start_s, p.end_s);
        let strength = p.strength;
        // Idle spans: the expected range is where the true motion is below the static
        // thresholds, from the episode's start (head) or to its end (tail).
        if let (Effect::Static { .. }, Some(flags)) = (p.effect, static_flags) {
            match p.expect {
                Some(Reason::IdleHead) => {
                    let end = flags.iter().position(|s| !s).unwrap_or(flags.len());
                    native = FrameRange {
                        start: 0,
                        end: end as u64,
                    };
                }
                Some(Reason::IdleTail) => {
                    let start = flags.iter().rposition(|s| !s).map_or(0, |i| i + 1);
                    native = FrameRange {
                        start: start as u64,
                        end: n,
                    };
                }
                _ => {}
            }
        }
        if let Effect::Spike(_) = p.effect
            && let Some(i) = nearest_sample(ts, p.start_s)
        {
            // the one sample robot_signals spiked
            native = FrameRange {
                start: i as u64,
                end: i as u64 + 1,
            };
        }
        native.end = native.end.min(n);
        let camera = p.camera.and_then(|c| cameras.get(c)).map(|s| s.to_string());
        let seconds = [
            ts.get(native.start as usize).copied().unwrap_or(0.0),
            ts.get(native.end as usize)
                .copied()
                .unwrap_or_else(|| ts.last().copied().unwrap_or(0.0) + 1e-3),
        ];
        out.defects.push(PlantedDefect {
            kind: p.name.to_string(),
            native,
            seconds,
            strength,
            unit: p.unit.to_string(),
            camera: camera.clone(),
            expect: p.expect,
        });
        let Some(expect) = p.expect else { continue };
        let head_only = p.camera.is_none() || p.camera == Some(0);
        let removal_reason = match p.effect {
            Effect::Vision(k)
                if expect == Reason::ExcessiveRemoval || expect == Reason::MostlyFrozen =>
            {
                vision_reason(k)
            }
            _ if crate::case::drops_episode(expect) => None,
            _ => Some(expect),
        };
        if let Effect::Vision(VisionKind::Frozen) = p.effect
            && head_only
            && let Some(r) = target_range_of(source_index, native)
        {
            out.frozen_frames += r.len();
        }
        if let Some(reason) = removal_reason
            && (head_only || !matches!(p.effect, Effect::Vision(_)))
            && let Some(frames) = target_range_of(source_index, native)
        {
            out.removed.push(TruthRange {
                frames,
                reason,
                camera: if matches!(p.effect, Effect::Vision(_)) {
                    camera
                } else {
                    None
                },
            });
        }
        if crate::case::drops_episode(expect)
            && expect != Reason::ExcessiveRemoval
            && expect != Reason::MostlyFrozen
        {
            out.drop = out.drop.or(Some(expect));
        }
    }
    out
}

fn target_range_of(source_index: &[usize], native: FrameRange) -> Option<FrameRange> {
    crate::case::target_range(source_index, native)
}

/// Mean translation speed of the true pose over a native range (max over arms), m/s.
pub fn span_speed(sig: &RobotSignals, r: FrameRange) -> f64 {
    (0..2)
        .filter_map(|k| {
            let pos: Option<Vec<[f64; 3]>> =
                sig.truth.iter().map(|row| row[k].map(|p| p.pos)).collect();
            pos.map(|pos| mean_speed(&pos, &sig.ts, r.start as usize, r.end as usize))
        })
        .fold(0.0, f64::max)
}

/// Per-axis (std ratio, correlation) of recorded state position against commanded action
/// position, for arm `k`.
pub fn tracking(sig: &RobotSignals, k: usize) -> Vec<(f64, f64)> {
    (0..3)
        .map(|a| {
            let s: Vec<f64> = sig
                .state
                .iter()
                .filter_map(|r| r[k].map(|p| p.pos[a]))
                .collect();
            let c: Vec<f64> = sig
                .action
                .iter()
                .filter_map(|r| r[k].map(|p| p.pos[a]))
                .collect();
            let n = s.len().min(c.len()) as f64;
            let ms = s.iter().sum::<f64>() / n;
            let mc = c.iter().sum::<f64>() / n;
            let (mut vs, mut vc, mut cov) = (0.0, 0.0, 0.0);
            for (x, y) in s.iter().zip(&c) {
                vs += (x - ms).powi(2);
                vc += (y - mc).powi(2);
                cov += (x - ms) * (y - mc);
            }
            ((vs / vc).sqrt(), cov / (vs * vc).sqrt())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{Scale, catalogue};

    fn case(tag: &str, name: &str) -> Case {
        let fps = if tag == "droid" || tag == "agibot" {
            15.0
        } else {
            30.0
        };
        catalogue(tag, Scale::Tiny, fps)
            .into_iter()
            .find(|c| c.name == name)
            .unwrap()
    }

    #[test]
    fn untracked_cases_measure_as_planted() {
        let ts: Vec<f64> = (0..300).map(|i| i as f64 / 15.0).collect();
        let clean = robot_signals(1, "d/clean", &case("droid", "clean_0"), &ts, [false, true]);
        for (ratio, corr) in tracking(&clean, 1) {
            assert!((ratio - 1.0).abs() < 0.05 && corr > 0.95, "{ratio} {corr}");
        }
        let bad = robot_signals(1, "d/u", &case("droid", "untracked"), &ts, [false, true]);
        for (ratio, corr) in tracking(&bad, 1) {
            assert!(ratio >= 3.0 && corr.abs() < 0.5, "{ratio} {corr}");
        }
        let near = robot_signals(
            1,
            "d/n",
            &case("droid", "untracked_near_corr"),
            &ts,
            [false, true],
        );
        for (ratio, corr) in tracking(&near, 1) {
            assert!(ratio >= 3.0 && corr >= 0.5, "{ratio} {corr}");
        }
    }

    #[test]
    fn idle_spans_are_static_and_the_pause_is_found_mid_episode() {
        let c = case("agibot", "idle_pause");
        let ts = sample_times(3, "a", 30.0, 600, 0.004);
        let sig = robot_signals(3, "a/idle", &c, &ts, [true, true]);
        let flags = static_flags(&sig);
        assert!(flags[..30].iter().all(|&s| s), "head not static");
        assert!(flags[580..].iter().all(|&s| s), "tail not static");
        assert!(flags[100..200].iter().any(|&s| !s), "no motion");
        // the pause: static frames in the middle, bordered by motion on both sides
        let mid = &flags[250..400];
        assert!(mid.iter().any(|&s| s) && flags[200..250].iter().any(|&s| !s));
    }

    #[test]
    fn frozen_frames_repeat_exactly_and_duplicates_repeat_their_predecessor() {
        let c = case("robocoin_cobot", "duplicates_tail");
        let fps = 30.0;
        let dups: Vec<usize> = (0..200)
            .filter(|&i| source_frame(&c, 0, i, fps) != i)
            .collect();
        assert!(!dups.is_empty());
        assert!(dups.iter().all(|&i| source_frame(&c, 0, i, fps) == i - 1));
        let f = case("robocoin_cobot", "frozen_mid");
        let start = source_frame(&f, 0, 145, fps);
        assert_eq!(source_frame(&f, 0, 150, fps), start);
        assert_eq!(source_frame(&f, 0, 100, fps), 100);
    }
}
