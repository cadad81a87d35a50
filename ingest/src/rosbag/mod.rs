//! ROS1 and ROS2 bags as a source (`kind = "rosbag"`, [`crate::config::RosbagSourceConfig`]):
//! a topic mapping turns a robot log into episodes. The containers and message decoders are
//! `wamdata_media::bag`'s; this module decides what an episode is and what its signals are.
//!
//! - **Listing**: every ROS1 `.bag` file, ROS2 bag directory (`metadata.yaml`; not descended
//!   into) and bare `.mcap` or `.db3` file under the root, sorted by the path relative to the root, which
//!   is the native id. Hidden entries, `*.tmp` and symlinks are skipped. Without a split rule a
//!   bag is one episode and listing reads nothing of it; with `split = { topic }` listing reads
//!   that topic's log times, every message starts an episode (`<path>#<k>`, k from 0) that runs
//!   to the next one; a bag that cannot be read then is one reject (`<path>`).
//! - **The frame clock**: by default the native frames are the messages of the clock camera
//!   (the head camera unless `clock = { topic }` names another mapped camera) inside the
//!   episode, in log order, at their header stamp (`time = "header"`, the default) or log
//!   time; one native frame shows one image of every camera, so every other camera must hold
//!   as many images in the episode as the clock, or the episode is rejected
//!   (`ingest.schema_mismatch`). `clock = { topic }` naming a `[[source.signal]]` topic makes
//!   that signal's samples in the episode the native frames; `clock = { rate_hz }` ticks at
//!   `t_first + k / rate_hz` over the head camera's first to last image (to the nearest tick).
//!   With either, each camera keeps its own images (`num_frames`, its own rate) and every
//!   native frame shows the image with the nearest time (ties to the earlier), recorded per
//!   frame in the native fields `<camera topic>/frame_index` and `<camera topic>/skew_s`; a
//!   camera with no image within `max_skew_s` of more than `max_missing_fraction` of the
//!   frames rejects the episode (`ingest.missing_field`). Native times within 10 µs of a
//!   target grid time are snapped onto it, so nanosecond-truncated stamps keep their frame.
//! - **Signals**: each `[[source.signal]]` topic is decoded by its type (JointState with the
//!   listed joints by name, PoseStamped, the TFMessage transform parent → child) into native
//!   fields `<name>/position`, `/orientation`, `/velocity`, `/effort` and `/skew_s`, each clock
//!   frame taking the nearest sample on the time basis. A frame whose nearest sample is farther
//!   than `max_skew_s` keeps that sample's native values but the action and state slots those
//!   fields feed are masked (zero, mask bit clear) on the target frames that take it; a signal
//!   missing on more than `max_missing_fraction` of the clock frames rejects the episode
//!   (`ingest.missing_field`, naming the topic and the fraction). The 80-D slots come from the
//!   source's index map over those fields, like every source (units, quaternion order and the
//!   gripper's open/closed range and flip are declared there).
//! - **Language**: `language = { text }`, or `{ topic }` (std_msgs/String): its first message
//!   inside the episode, else the last one before it, else empty.
//! - **Cameras**: `StreamRef::ImageSequence { container: "rosbag1" | "mcap" | "sqlite3",
//!   feature: <topic> }` on the container file, with `start_s` / `end_s` an interval of log
//!   time (seconds since the Unix epoch, or the bag's own clock) that holds exactly the
//!   episode's messages of that topic: readers take the messages with `start_s ≤ log time <
//!   end_s`, in log order, as frames 0, 1, …. Width and height come from decoding the first.
//! - **Errors** are per-episode rejects naming the bag, the topic and the field: a truncated
//!   bag (`ingest.truncated_file`), a bad CRC or undecodable chunk (`ingest.bad_checksum`), an
//!   unknown compression or message type on a mapped topic (`ingest.unsupported_type`), a
//!   mapped topic absent or a listed joint missing from a message (`ingest.missing_field`),
//!   stamps out of order (`ingest.non_monotonic_timestamps`), a message that does not decode
//!   (`ingest.schema_mismatch`). The batch goes on.

pub(crate) mod align;
mod bag;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use wamdata_manifests::episode::{CameraRef, CameraRole, StreamRef};
use wamdata_manifests::index_map::IndexMap;
use wamdata_manifests::reason::Reason;

use crate::config::{
    ClockConfig, Common, LanguageConfig, RosbagSourceConfig, SignalTopicConfig, SubDatasetRule,
    TimeBasis,
};
use crate::source::{
    EpisodeHandle, EpisodeParts, EpisodeReject, IngestedEpisode, Locator, NativeSignals, Source,
    SourceError, assemble,
};
use align::{Aligned, Sample, Series, Window};
use bag::{Bag, BagFault, MsgKind};
use wamdata_media::bag::RosMessage;
use wamdata_media::bag::msg::JointState;

/// The default largest distance from a clock frame to the sample it takes, seconds.
pub const DEFAULT_MAX_SKEW_S: f64 = 0.05;
/// The default largest fraction of clock frames a signal may miss.
pub const DEFAULT_MAX_MISSING_FRACTION: f64 = 0.1;
/// The deepest directory level searched for bags under the root.
pub const MAX_DEPTH: usize = 16;
/// The most bags one source lists.
pub const MAX_BAGS: usize = 1_000_000;
/// The most joints a JointState signal may list.
pub const MAX_JOINTS: usize = 256;
/// The largest width or height of a camera image.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// With a signal or rate clock, the native field `<camera topic>/frame_index` gives per frame
/// the episode-local index of the camera image it shows (`<camera topic>/skew_s` its distance).
pub const CAMERA_FRAME_FIELD: &str = "frame_index";

/// What the native frames of an episode are.
#[derive(Debug, Clone, PartialEq)]
enum Clock {
    /// The images of the camera `clock_topic`: every other camera holds one per frame.
    Camera,
    /// The samples of `signals[i]`: the cameras' images are aligned to them by nearest time.
    Signal(usize),
    /// Ticks at this rate over the head camera's span: the images are aligned by nearest time.
    Rate(f64),
}

/// The ROS bag source (see the module docs).
pub struct RosbagSource {
    common: Common,
    root: PathBuf,
    index_map: IndexMap,
    /// `(role, role name, topic)`, sorted by role.
    cameras: Vec<(CameraRole, String, String)>,
    embodiment: String,
    signals: Vec<SignalTopicConfig>,
    language: Option<LanguageConfig>,
    clock: Clock,
    /// The topic the clock reads: the camera's, the signal's, or the head camera's for a rate.
    clock_topic: String,
    time: TimeBasis,
    max_skew_ns: i64,
    max_missing_fraction: f64,
    split: Option<String>,
}

/// What the parts of [`RosbagSource::read_episode`] share: the episode, its bag file and the
/// window of the bag it is.
struct Cx<'a> {
    h: &'a EpisodeHandle,
    file: &'a str,
    window: Window,
}

/// The native fields aligned to the clock, and per field the clock frames without a sample.
type AlignedSignals = (
    BTreeMap<String, crate::source::Field>,
    BTreeMap<String, Vec<bool>>,
);

/// `<topic>/<field>`, the field name of a reject.
fn topic_field(t: &str, f: &str) -> String {
    format!("{t}/{f}")
}

/// The images of `topic` inside `window`.
fn images_in(contents: &bag::Contents, window: Window, topic: &str) -> Vec<bag::Stamped> {
    contents
        .images(topic)
        .iter()
        .filter(|m| window.contains(m.log_ns))
        .copied()
        .collect()
}

impl RosbagSource {
    /// Validates the topic mapping of `cfg` and builds the source.
    pub(crate) fn new(
        common: Common,
        root: PathBuf,
        cfg: &RosbagSourceConfig,
        index_map: IndexMap,
        cameras: Vec<(CameraRole, String, String)>,
    ) -> Result<RosbagSource, SourceError> {
        let name = common.name.clone();
        let bad = |m: String| Err(SourceError::config(&name, m));
        let head = cameras
            .iter()
            .find(|c| c.0 == CameraRole::Head)
            .map(|c| c.2.clone())
            .unwrap_or_default();
        let (clock_topic, clock) = match &cfg.clock {
            None => (head.clone(), Clock::Camera),
            Some(ClockConfig::Topic { topic }) if cameras.iter().any(|c| &c.2 == topic) => {
                (topic.clone(), Clock::Camera)
            }
            Some(ClockConfig::Topic { topic }) => {
                let readers: Vec<usize> = (0..cfg.signal.len())
                    .filter(|&i| &cfg.signal[i].topic == topic)
                    .collect();
                match readers[..] {
                    [i] => (topic.clone(), Clock::Signal(i)),
                    [] => {
                        return bad(format!(
                            "clock topic '{topic}' is neither a camera's topic nor a \
                             [[source.signal]] topic"
                        ));
                    }
                    _ => {
                        return bad(format!(
                            "clock topic '{topic}' is read by {} signals (transforms of one tf \
                             topic); the clock must be one series",
                            readers.len()
                        ));
                    }
                }
            }
            Some(ClockConfig::Rate { rate_hz }) => {
                if !(rate_hz.is_finite() && *rate_hz > 0.0 && *rate_hz <= 1000.0) {
                    return bad(format!("clock rate_hz must be in (0, 1000], got {rate_hz}"));
                }
                (head.clone(), Clock::Rate(*rate_hz))
            }
        };
        let max_skew_s = cfg.max_skew_s.unwrap_or(DEFAULT_MAX_SKEW_S);
        if !(max_skew_s.is_finite() && (0.0..=60.0).contains(&max_skew_s)) {
            return bad(format!("max_skew_s must be in [0, 60], got {max_skew_s}"));
        }
        let max_missing_fraction = cfg
            .max_missing_fraction
            .unwrap_or(DEFAULT_MAX_MISSING_FRACTION);
        if !(0.0..=1.0).contains(&max_missing_fraction) {
            return bad(format!(
                "max_missing_fraction must be in [0, 1], got {max_missing_fraction}"
            ));
        }
        let mut prefixes = std::collections::BTreeSet::new();
        for s in &cfg.signal {
            if s.topic.is_empty() {
                return bad("a [[source.signal]] has an empty topic".into());
            }
            if s.joints.len() > MAX_JOINTS {
                return bad(format!(
                    "signal '{}' lists {} joints, more than {MAX_JOINTS}",
                    s.topic,
                    s.joints.len()
                ));
            }
            let mut seen = std::collections::BTreeSet::new();
            if let Some(j) = s.joints.iter().find(|j| !seen.insert(j.as_str())) {
                return bad(format!("signal '{}' lists joint '{j}' twice", s.topic));
            }
            if s.parent.is_some() != s.child.is_some() {
                return bad(format!(
                    "signal '{}': a transform needs both parent and child",
                    s.topic
                ));
            }
            if !prefixes.insert(s.field_prefix()) {
                return bad(format!(
                    "two signals give fields named '{}/…'; set 'name' on one",
                    s.field_prefix()
                ));
            }
        }
        // cameras aligned to a signal or rate clock give fields named after their topics
        if clock != Clock::Camera
            && let Some(c) = cameras.iter().find(|c| prefixes.contains(&c.2))
        {
            return bad(format!(
                "a signal is named '{}', the topic of camera '{}', whose alignment to the clock \
                 gives fields named '{}/…'; set another 'name' on the signal",
                c.2, c.1, c.2
            ));
        }
        if let Some(LanguageConfig::Topic { topic }) = &cfg.language
            && topic.is_empty()
        {
            return bad("language topic is empty".into());
        }
        Ok(RosbagSource {
            embodiment: cfg.embodiment.clone().unwrap_or_else(|| name.clone()),
            common,
            root,
            index_map,
            cameras,
            signals: cfg.signal.clone(),
            language: cfg.language.clone(),
            clock,
            clock_topic,
            time: cfg.time,
            max_skew_ns: (max_skew_s * 1e9).round() as i64,
            max_missing_fraction,
            split: cfg.split.as_ref().map(|s| s.topic.clone()),
        })
    }

    /// The bags under the root: relative paths, sorted.
    fn bags(&self) -> Result<Vec<String>, SourceError> {
        let mut out = Vec::new();
        walk(&self.root, "", 0, &mut out).map_err(|e| {
            SourceError::new(
                &self.common.name,
                &self.root.display().to_string(),
                &format!("cannot list the root: {e}"),
            )
        })?;
        out.sort();
        if out.len() > MAX_BAGS {
            return Err(SourceError::new(
                &self.common.name,
                &self.root.display().to_string(),
                &format!("{} bags, more than the bound of {MAX_BAGS}", out.len()),
            ));
        }
        Ok(out)
    }

    fn sub_dataset_of(&self, rel: &str) -> String {
        match &self.common.sub_dataset {
            SubDatasetRule::Fixed(s) => s.clone(),
            _ => match rel.rsplit_once('/') {
                Some((dir, _)) => dir.to_string(),
                None => self.common.name.clone(),
            },
        }
    }

    fn handle(&self, rel: &str, part: Option<usize>) -> EpisodeHandle {
        let native_id = match part {
            Some(k) => format!("{rel}#{k}"),
            None => rel.to_string(),
        };
        EpisodeHandle {
            native_id,
            sub_dataset: self.sub_dataset_of(rel),
            locator: Locator::Rosbag {
                bag: rel.to_string(),
                part,
            },
        }
    }

    /// The episode windows of a bag (the split rule), or the fault that stops reading it.
    fn windows(&self, bag: &Bag) -> Result<Vec<Window>, BagFault> {
        let Some(topic) = &self.split else {
            return Ok(vec![Window::ALL]);
        };
        if !bag.has_topic(topic) {
            return Err(BagFault::missing_topic(topic, "split marker", bag));
        }
        let markers = bag.log_times(topic)?;
        Ok(align::split_windows(&markers))
    }

    /// Reads episode `part` of bag `rel`.
    fn read_episode(
        &self,
        h: &EpisodeHandle,
        rel: &str,
        part: Option<usize>,
    ) -> Result<IngestedEpisode, EpisodeReject> {
        let path = crate::source::resolve_under(h, &self.root, rel, "<file>")?;
        let file_s = path.display().to_string();
        let fault = |f: BagFault| h.reject(f.reason, &file_s, &f.field, f.message);
        let bag = Bag::open(&path).map_err(fault)?;
        let window = self.window(h, &bag, part, &file_s)?;
        self.check_topics(&bag).map_err(fault)?;

        // one pass over the mapped topics, a second before and after the window (signal samples
        // just outside it may be the nearest to its first and last frames)
        let margin = Window {
            start_ns: window.start_ns.map(|t| t.saturating_sub(1_000_000_000)),
            end_ns: window.end_ns.map(|t| t.saturating_add(1_000_000_000)),
        };
        let mut topics: Vec<&str> = self.cameras.iter().map(|c| c.2.as_str()).collect();
        topics.extend(self.signals.iter().map(|s| s.topic.as_str()));
        topics.sort_unstable();
        topics.dedup();
        let contents = bag.read(&topics, margin).map_err(fault)?;
        let cx = Cx {
            h,
            file: &file_s,
            window,
        };
        let (ticks, first_log) = self.clock_ticks(&cx, &contents)?;
        let n = ticks.len();
        let t0 = ticks[0];
        let native_fps = match self.clock {
            Clock::Rate(r) => r,
            _ => (n - 1) as f64 / ((ticks[n - 1] - t0) as f64 / 1e9),
        };

        let (mut fields, missing) = self.aligned_signals(&cx, &contents, &ticks)?;

        let camera_images = self.camera_images(&cx, &contents, &ticks, &mut fields)?;
        let mut timestamps: Vec<f64> = ticks.iter().map(|&t| (t - t0) as f64 / 1e9).collect();
        align::snap_to_grid(&mut timestamps, self.common.target_fps);
        let native = NativeSignals { timestamps, fields };
        crate::source::check_required(h, &file_s, &self.index_map, &native)?;

        let cameras = self.camera_refs(&cx, &bag, &contents, &camera_images, n)?;
        let language = self.language(&bag, window, first_log).map_err(fault)?;
        let mut ep = assemble(
            EpisodeParts {
                common: &self.common,
                handle: h,
                embodiment: self.embodiment.clone(),
                native_fps,
                language,
                cameras,
                native_signal_uri: file_s.clone(),
                index_map: &self.index_map,
                signal_file: file_s.clone(),
            },
            native,
        )?;
        align::mask_missing(&mut ep.signals, &self.index_map, &missing);
        ep.signals
            .validate()
            .map_err(|e| h.reject(Reason::NonFiniteValue, &file_s, "<signals>", e.message))?;
        Ok(ep)
    }

    /// The window of the bag that episode `part` is (the whole bag without a split rule).
    fn window(
        &self,
        h: &EpisodeHandle,
        bag: &Bag,
        part: Option<usize>,
        file_s: &str,
    ) -> Result<Window, EpisodeReject> {
        let fault = |f: BagFault| h.reject(f.reason, file_s, &f.field, f.message);
        Ok(match part {
            None if self.split.is_none() => Window::ALL,
            Some(k) if self.split.is_some() => {
                let w = self.windows(bag).map_err(fault)?;
                *w.get(k).ok_or_else(|| {
                    h.reject(
                        Reason::InvalidMetadata,
                        file_s,
                        self.split.as_deref().unwrap_or_default(),
                        format!("the bag holds {} episodes, #{k} asked", w.len()),
                    )
                })?
            }
            _ => {
                return Err(h.reject(
                    Reason::InvalidMetadata,
                    file_s,
                    "<id>",
                    "the native id does not match the split rule".into(),
                ));
            }
        })
    }

    /// Checks that every mapped topic is there, with a type this reader decodes.
    fn check_topics(&self, bag: &Bag) -> Result<(), BagFault> {
        for (_, role, topic) in &self.cameras {
            bag.expect_kind(topic, &format!("camera '{role}'"), &[MsgKind::Image])?;
        }
        for s in &self.signals {
            let kinds: &[MsgKind] = if s.parent.is_some() {
                &[MsgKind::Tf]
            } else if s.joints.is_empty() {
                &[MsgKind::Pose]
            } else {
                &[MsgKind::JointState]
            };
            bag.expect_kind(&s.topic, "signal", kinds)?;
        }
        if let Some(LanguageConfig::Topic { topic }) = &self.language {
            bag.expect_kind(topic, "language", &[MsgKind::Text])?;
        }
        Ok(())
    }

    /// The clock: its ticks on the time basis (strictly increasing), and the log time of its
    /// first message.
    fn clock_ticks(
        &self,
        cx: &Cx<'_>,
        contents: &bag::Contents,
    ) -> Result<(Vec<i64>, i64), EpisodeReject> {
        let (h, file_s) = (cx.h, cx.file);
        let (ticks, first_log): (Vec<i64>, i64) = match &self.clock {
            Clock::Camera => {
                let msgs = images_in(contents, cx.window, &self.clock_topic);
                if msgs.len() < 2 {
                    return Err(self.too_short(cx, msgs.len()));
                }
                let ticks = msgs
                    .iter()
                    .map(|m| self.basis(cx, m, &self.clock_topic))
                    .collect::<Result<_, _>>()?;
                (ticks, msgs[0].log_ns)
            }
            Clock::Rate(rate) => {
                let msgs = images_in(contents, cx.window, &self.clock_topic);
                if msgs.len() < 2 {
                    return Err(self.too_short(cx, msgs.len()));
                }
                let first = self.basis(cx, &msgs[0], &self.clock_topic)?;
                let last = self.basis(cx, &msgs[msgs.len() - 1], &self.clock_topic)?;
                let ticks = align::rate_ticks(first, last, *rate).map_err(|e| {
                    let reason = match e {
                        align::TickError::Backwards { .. } => Reason::NonMonotonicTimestamps,
                        align::TickError::TooMany(_) => Reason::AbsurdSize,
                    };
                    h.reject(
                        reason,
                        file_s,
                        &topic_field(&self.clock_topic, "header.stamp"),
                        format!("clock = {{ rate_hz = {rate} }} over this camera's images: {e}"),
                    )
                })?;
                (ticks, msgs[0].log_ns)
            }
            Clock::Signal(i) => {
                let s = &self.signals[*i];
                let inside: Vec<bag::Logged> = contents
                    .messages(&s.topic)
                    .iter()
                    .filter(|m| cx.window.contains(m.log_ns))
                    .cloned()
                    .collect();
                let series = self.series(h, &inside, s, file_s)?;
                if series.samples.len() < 2 {
                    return Err(self.too_short(cx, series.samples.len()));
                }
                let first_log = inside.first().map_or(0, |m| m.log_ns);
                (series.samples.iter().map(|x| x.t_ns).collect(), first_log)
            }
        };
        if let Some(k) = ticks.windows(2).position(|w| w[1] <= w[0]) {
            let reason = if ticks[k + 1] == ticks[k] {
                Reason::DuplicateTimestamps
            } else {
                Reason::NonMonotonicTimestamps
            };
            return Err(h.reject(
                reason,
                file_s,
                &topic_field(&self.clock_topic, "header.stamp"),
                format!(
                    "clock frame {} is at {} ns, frame {k} at {} ns (in log order)",
                    k + 1,
                    ticks[k + 1],
                    ticks[k]
                ),
            ));
        }
        Ok((ticks, first_log))
    }

    /// The signal topics aligned to the clock: the native fields, and per field which clock
    /// frames had no sample within the skew bound.
    fn aligned_signals(
        &self,
        cx: &Cx<'_>,
        contents: &bag::Contents,
        ticks: &[i64],
    ) -> Result<AlignedSignals, EpisodeReject> {
        let (h, file_s, n) = (cx.h, cx.file, ticks.len());
        let mut fields = BTreeMap::new();
        let mut missing: BTreeMap<String, Vec<bool>> = BTreeMap::new();
        for s in &self.signals {
            let series = self.series(h, contents.messages(&s.topic), s, file_s)?;
            let a: Aligned = align::align(&series, ticks, self.max_skew_ns);
            if let Some(r) = self.missing_reject(cx, n, &s.topic, a.missing_count(), "sample") {
                return Err(r);
            }
            for (name, f) in a.fields {
                missing.insert(name.clone(), a.missing.clone());
                fields.insert(name, f);
            }
        }
        Ok((fields, missing))
    }

    /// Each camera's images in the episode: one per clock frame (a camera clock), or aligned
    /// to the clock by nearest time, the image shown per frame recorded as a native field of
    /// `fields`.
    fn camera_images(
        &self,
        cx: &Cx<'_>,
        contents: &bag::Contents,
        ticks: &[i64],
        fields: &mut BTreeMap<String, crate::source::Field>,
    ) -> Result<Vec<Vec<bag::Stamped>>, EpisodeReject> {
        let (h, file_s, n) = (cx.h, cx.file, ticks.len());
        let mut camera_images: Vec<Vec<bag::Stamped>> = Vec::with_capacity(self.cameras.len());
        for (_, _, topic) in &self.cameras {
            let all = images_in(contents, cx.window, topic);
            if self.clock == Clock::Camera {
                // checked below, after the fields the index map needs
                camera_images.push(all);
                continue;
            }
            let times: Vec<i64> = all
                .iter()
                .map(|m| self.basis(cx, m, topic))
                .collect::<Result<_, _>>()?;
            if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
                let reason = if times[k + 1] == times[k] {
                    Reason::DuplicateTimestamps
                } else {
                    Reason::NonMonotonicTimestamps
                };
                return Err(h.reject(
                    reason,
                    file_s,
                    &topic_field(topic, "header.stamp"),
                    format!(
                        "image {} is at {} ns, image {k} at {} ns (in log order); images aligned \
                         to a clock must be in time order",
                        k + 1,
                        times[k + 1],
                        times[k]
                    ),
                ));
            }
            let Some(map) = align::align_frames(&times, ticks, self.max_skew_ns) else {
                return Err(h.reject(
                    Reason::MissingField,
                    file_s,
                    topic,
                    "the camera has no image in the episode".into(),
                ));
            };
            if let Some(r) = self.missing_reject(cx, n, topic, map.missing_count(), "image") {
                return Err(r);
            }
            let field = |values: Vec<f64>| crate::source::Field { width: 1, values };
            fields.insert(
                format!("{topic}/{CAMERA_FRAME_FIELD}"),
                field(map.index.iter().map(|&i| i as f64).collect()),
            );
            fields.insert(
                format!("{topic}/skew_s"),
                field(map.skew_ns.iter().map(|&d| d as f64 / 1e9).collect()),
            );
            camera_images.push(all);
        }
        Ok(camera_images)
    }

    /// The camera references of the episode, each camera's first image probed.
    fn camera_refs(
        &self,
        cx: &Cx<'_>,
        bag: &Bag,
        contents: &bag::Contents,
        camera_images: &[Vec<bag::Stamped>],
        n: usize,
    ) -> Result<Vec<CameraRef>, EpisodeReject> {
        let (h, file_s) = (cx.h, cx.file);
        let fault = |f: BagFault| h.reject(f.reason, file_s, &f.field, f.message);
        let mut cameras = Vec::with_capacity(self.cameras.len());
        for ((role, _role_name, topic), all) in self.cameras.iter().zip(camera_images) {
            if self.clock == Clock::Camera && all.len() != n {
                return Err(h.reject(
                    Reason::SchemaMismatch,
                    file_s,
                    topic,
                    format!(
                        "the camera has {} images in the episode, the clock '{}' has {n}; each \
                         native frame shows one image of every camera, so map only cameras at \
                         the clock's rate, or clock on a signal topic",
                        all.len(),
                        self.clock_topic
                    ),
                ));
            }
            let every: Vec<i64> = contents.images(topic).iter().map(|m| m.log_ns).collect();
            let mine: Vec<i64> = all.iter().map(|m| m.log_ns).collect();
            let (start_s, end_s) = align::camera_interval(&every, &mine);
            let probe = bag.probe_image(topic, mine[0]).map_err(fault)?;
            if probe.width == 0
                || probe.height == 0
                || probe.width > MAX_IMAGE_SIDE
                || probe.height > MAX_IMAGE_SIDE
            {
                return Err(h.reject(
                    Reason::AbsurdSize,
                    file_s,
                    topic,
                    format!(
                        "the first image is {}x{}; each side must be 1..={MAX_IMAGE_SIDE}",
                        probe.width, probe.height
                    ),
                ));
            }
            cameras.push(CameraRef {
                role: *role,
                name: topic.clone(),
                uri: bag.uri().display().to_string(),
                stream: StreamRef::ImageSequence {
                    container: bag.container().into(),
                    record_index: 0,
                    byte_offset: 0,
                    byte_len: 0,
                    feature: topic.clone(),
                },
                codec: probe.codec,
                width: probe.width,
                height: probe.height,
                num_frames: mine.len() as u64,
                start_s,
                end_s,
            });
        }
        Ok(cameras)
    }

    /// The episode's language: the configured text, or the text message inside the window (else
    /// the last one before it).
    fn language(&self, bag: &Bag, window: Window, first_log: i64) -> Result<String, BagFault> {
        Ok(match &self.language {
            None => String::new(),
            Some(LanguageConfig::Text { text }) => text.trim().to_string(),
            Some(LanguageConfig::Topic { topic }) => {
                let texts: Vec<(i64, String)> = bag
                    .read(&[topic.as_str()], Window::ALL)?
                    .messages(topic)
                    .iter()
                    .filter_map(|m| match &m.msg {
                        RosMessage::String(s) => Some((m.log_ns, s.clone())),
                        _ => None,
                    })
                    .collect();
                let inside = texts.iter().find(|(t, _)| window.contains(*t));
                let before = texts
                    .iter()
                    .rev()
                    .find(|(t, _)| window.start_ns.is_none_or(|s| *t < s) && *t <= first_log);
                inside
                    .or(before)
                    .map(|(_, s)| s.trim().to_string())
                    .unwrap_or_default()
            }
        })
    }

    /// A message's time on the time basis.
    fn basis(&self, cx: &Cx<'_>, m: &bag::Stamped, topic: &str) -> Result<i64, EpisodeReject> {
        match self.time {
            TimeBasis::Log => Ok(m.log_ns),
            TimeBasis::Header => m.stamp_ns.filter(|&s| s != 0).ok_or_else(|| {
                cx.h.reject(
                    Reason::InvalidMetadata,
                    cx.file,
                    &topic_field(topic, "header.stamp"),
                    format!(
                        "a message logged at {} ns has no header stamp (0); set time = \"log\"",
                        m.log_ns
                    ),
                )
            }),
        }
    }

    /// The reject of a clock with fewer than 2 messages in the episode.
    fn too_short(&self, cx: &Cx<'_>, count: usize) -> EpisodeReject {
        cx.h.reject(
            Reason::TooShort,
            cx.file,
            &self.clock_topic,
            format!("the clock topic has {count} message(s) in the episode; at least 2 are needed"),
        )
    }

    /// The reject of a topic missing near more than `max_missing_fraction` of the `n` clock
    /// frames (`count` of them), if it is.
    fn missing_reject(
        &self,
        cx: &Cx<'_>,
        n: usize,
        topic: &str,
        count: usize,
        what: &str,
    ) -> Option<EpisodeReject> {
        let frac = count as f64 / n as f64;
        (frac > self.max_missing_fraction).then(|| {
            cx.h.reject(
                Reason::MissingField,
                cx.file,
                topic,
                format!(
                    "no {what} within max_skew_s = {} s of {count} of the {n} clock frames \
                     ({:.1} %, the bound is {:.1} %)",
                    self.max_skew_ns as f64 / 1e9,
                    100.0 * frac,
                    100.0 * self.max_missing_fraction
                ),
            )
        })
    }

    /// The samples of one signal topic, on the time basis.
    fn series(
        &self,
        h: &EpisodeHandle,
        msgs: &[bag::Logged],
        s: &SignalTopicConfig,
        file: &str,
    ) -> Result<Series, EpisodeReject> {
        let prefix = s.field_prefix();
        let mut fields: Vec<(String, usize)> = Vec::new();
        let mut samples = Vec::new();
        let time = |log_ns: i64, stamp: i64, what: &str| -> Result<i64, EpisodeReject> {
            match self.time {
                TimeBasis::Log => Ok(log_ns),
                TimeBasis::Header if stamp != 0 => Ok(stamp),
                TimeBasis::Header => Err(h.reject(
                    Reason::InvalidMetadata,
                    file,
                    &format!("{}/{what}", s.topic),
                    format!(
                        "the message logged at {log_ns} ns has no header stamp (0); set time = \"log\""
                    ),
                )),
            }
        };
        if s.parent.is_some() {
            fields = vec![("position".into(), 3), ("orientation".into(), 4)];
            let (parent, child) = (
                s.parent.as_deref().unwrap_or_default(),
                s.child.as_deref().unwrap_or_default(),
            );
            for m in msgs {
                let RosMessage::TfMessage(tf) = &m.msg else {
                    continue;
                };
                for t in tf
                    .transforms
                    .iter()
                    .filter(|t| t.header.frame_id == parent && t.child_frame_id == child)
                {
                    let at = time(m.log_ns, t.header.stamp_ns, "transforms.header.stamp")?;
                    let mut v = t.transform.translation.to_vec();
                    v.extend_from_slice(&t.transform.rotation);
                    samples.push(Sample {
                        t_ns: at,
                        values: v,
                    });
                }
            }
        } else if s.joints.is_empty() {
            fields = vec![("position".into(), 3), ("orientation".into(), 4)];
            for m in msgs {
                let RosMessage::PoseStamped(p) = &m.msg else {
                    continue;
                };
                let at = time(m.log_ns, p.header.stamp_ns, "header.stamp")?;
                let mut v = p.pose.position.to_vec();
                v.extend_from_slice(&p.pose.orientation);
                samples.push(Sample {
                    t_ns: at,
                    values: v,
                });
            }
        } else {
            let nj = s.joints.len();
            let states: Vec<(i64, &JointState)> = msgs
                .iter()
                .filter_map(|m| match &m.msg {
                    RosMessage::JointState(j) => Some((m.log_ns, j)),
                    _ => None,
                })
                .collect();
            // velocity / effort only when every message has them for every joint
            let full = |pick: fn(&JointState) -> &Vec<f64>| {
                !states.is_empty()
                    && states.iter().all(|(_, j)| {
                        let v = pick(j);
                        !v.is_empty() && v.len() == j.name.len()
                    })
            };
            let with_vel = full(|j| &j.velocity);
            let with_eff = full(|j| &j.effort);
            fields.push(("position".into(), nj));
            if with_vel {
                fields.push(("velocity".into(), nj));
            }
            if with_eff {
                fields.push(("effort".into(), nj));
            }
            for (log_ns, js) in states {
                let at = time(log_ns, js.header.stamp_ns, "header.stamp")?;
                let mut idx = Vec::with_capacity(nj);
                for j in &s.joints {
                    let Some(i) = js.name.iter().position(|x| x == j) else {
                        return Err(h.reject(
                            Reason::MissingField,
                            file,
                            &format!("{}/name", s.topic),
                            format!(
                                "joint '{j}' is not in the message logged at {log_ns} ns (it names {})",
                                js.name.join(", ")
                            ),
                        ));
                    };
                    idx.push(i);
                }
                let mut v = Vec::with_capacity(3 * nj);
                for (arr, what, on) in [
                    (&js.position, "position", true),
                    (&js.velocity, "velocity", with_vel),
                    (&js.effort, "effort", with_eff),
                ] {
                    if !on {
                        continue;
                    }
                    for (&i, j) in idx.iter().zip(&s.joints) {
                        let x = arr.get(i).copied().ok_or_else(|| {
                            h.reject(
                                Reason::SchemaMismatch,
                                file,
                                &format!("{}/{what}", s.topic),
                                format!(
                                    "the message logged at {log_ns} ns has {} {what} values for \
                                     {} names (joint '{j}')",
                                    arr.len(),
                                    js.name.len()
                                ),
                            )
                        })?;
                        v.push(x);
                    }
                }
                samples.push(Sample {
                    t_ns: at,
                    values: v,
                });
            }
        }
        Ok(Series {
            prefix,
            topic: s.topic.clone(),
            fields,
            samples,
        })
    }
}

/// Collects the bags under `dir` (relative prefix `rel`) into `out`.
fn walk(dir: &Path, rel: &str, depth: usize, out: &mut Vec<String>) -> std::io::Result<()> {
    if depth > MAX_DEPTH || out.len() > MAX_BAGS {
        return Ok(());
    }
    let mut entries: Vec<(String, std::fs::FileType)> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .filter_map(|e| Some((e.file_name().into_string().ok()?, e.file_type().ok()?)))
        .filter(|(n, _)| !n.starts_with('.') && !n.ends_with(".tmp"))
        .collect();
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, ty) in entries {
        let r = if rel.is_empty() {
            name.clone()
        } else {
            format!("{rel}/{name}")
        };
        let p = dir.join(&name);
        if ty.is_dir() {
            if p.join("metadata.yaml").is_file() {
                out.push(r);
            } else {
                walk(&p, &r, depth + 1, out)?;
            }
        } else if ty.is_file()
            && (name.ends_with(".bag") || name.ends_with(".mcap") || name.ends_with(".db3"))
        {
            out.push(r);
        }
    }
    Ok(())
}

impl Source for RosbagSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let bags = self.bags()?;
        if self.split.is_none() {
            return Ok(Box::new(bags.into_iter().map(|b| self.handle(&b, None))));
        }
        let mut out = Vec::new();
        for rel in bags {
            let path = self.root.join(&rel);
            let listed = Bag::open(&path).and_then(|bag| self.windows(&bag));
            match listed {
                Ok(w) if w.is_empty() => out.push(EpisodeHandle::broken(
                    rel.clone(),
                    self.sub_dataset_of(&rel),
                    Reason::TooShort,
                    &path.display().to_string(),
                    self.split.as_deref().unwrap_or_default(),
                    "the split topic has no message: the bag holds no episode".into(),
                )),
                Ok(w) => out.extend((0..w.len()).map(|k| self.handle(&rel, Some(k)))),
                Err(f) => out.push(EpisodeHandle::broken(
                    rel.clone(),
                    self.sub_dataset_of(&rel),
                    f.reason,
                    &path.display().to_string(),
                    &f.field,
                    f.message,
                )),
            }
        }
        Ok(Box::new(out.into_iter()))
    }

    fn read(&self, h: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject> {
        if let Some(r) = h.broken_reject() {
            return Err(r);
        }
        let Locator::Rosbag { bag, part } = &h.locator else {
            return Err(h.reject(
                Reason::InvalidMetadata,
                "<handle>",
                "<locator>",
                "not a ROS bag episode handle".to_string(),
            ));
        };
        self.read_episode(h, bag, *part)
    }
}

#[cfg(test)]
mod tests {
    use crate::config::SourcesFile;

    fn build(clock: &str, extra_signal: &str) -> Result<(), crate::source::SourceError> {
        let toml = format!(
            r#"
[[source]]
name = "lab"
kind = "rosbag"
type = "real"
root = "bags"
target_fps = 30
frame = "base_link"
sub_dataset = "dataset"
cameras = {{ head = "/cam/compressed" }}
{clock}
index_map = "droid.rlds.v1"

[[source.signal]]
topic = "/joint_states"
joints = ["a", "b"]

[[source.signal]]
topic = "/tf"
parent = "base"
child = "tool"
{extra_signal}
"#
        );
        let f = SourcesFile::parse(&toml, "s.toml")?;
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("bags")).unwrap();
        f.sources[0].build(dir.path()).map(|_| ())
    }

    #[test]
    fn the_clock_is_a_camera_a_signal_or_a_rate() {
        for ok in [
            "",
            "clock = { topic = \"/cam/compressed\" }",
            "clock = { topic = \"/joint_states\" }",
            "clock = { topic = \"/tf\" }",
            "clock = { rate_hz = 30 }",
        ] {
            build(ok, "").unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        let e = build("clock = { topic = \"/nope\" }", "").unwrap_err();
        assert!(
            e.to_string()
                .contains("neither a camera's topic nor a [[source.signal]]"),
            "{e}"
        );
        let two_tf = "[[source.signal]]\ntopic = \"/tf\"\nparent = \"base\"\nchild = \"cam\"";
        let e = build("clock = { topic = \"/tf\" }", two_tf).unwrap_err();
        assert!(e.to_string().contains("read by 2 signals"), "{e}");
        build("clock = { topic = \"/joint_states\" }", two_tf).unwrap();
        let e = build("clock = { rate_hz = 0 }", "").unwrap_err();
        assert!(e.to_string().contains("(0, 1000]"), "{e}");
        // a signal named like a camera topic clashes with the camera's alignment fields
        let clash = "[[source.signal]]\ntopic = \"/pose\"\nname = \"/cam/compressed\"";
        let e = build("clock = { topic = \"/joint_states\" }", clash).unwrap_err();
        assert!(e.to_string().contains("set another 'name'"), "{e}");
        build("", clash).unwrap();
    }
}
