//! `sources.toml`: the closed [`SourceConfig`] enum (one variant per reader, picked by `kind`),
//! parsed with unknown keys refused, and [`SourceConfig::build`] turning it into the runtime
//! [`Source`] (config → build → runtime object, STYLE.md habit 2).
//!
//! ```toml
//! [[source]]
//! name = "robocoin"              # [a-z][a-z0-9_]*, part of every episode id
//! kind = "lerobot"               # lerobot | agibot | egodex | droid_rlds | rosbag
//! type = "real"                  # human | real | sim
//! root = "robocoin"              # relative to the config file, or absolute
//! target_fps = 30                # the recipe rate, signals resampled on timestamps
//! frame = "robocoin_sim_base"    # tag of the base frame the poses are absolute in
//! sub_dataset = "dataset"        # rule: "dataset" | "task" (per kind), or any fixed name
//! cameras = { head = "…", wrist_left = "…", wrist_right = "…", other_name = "…" }
//! index_map = "robocoin.eef_sim_pose.v1"   # a preset id, or an inline [source.index_map] table
//!
//! [[source.dataset]]             # lerobot only: one entry per dataset directory under root
//! path = "Cobot_Magic_stack_cups"
//! index_map = "…"                # overrides the source's; so do `cameras` and `embodiment`
//! ```
//!
//! Camera roles: `head` is required; `wrist_left` / `wrist_right` are the wrist views; any other
//! key is kept as an `other` view under that role name. A LeRobot source without `[[source.dataset]]`
//! entries ingests every directory under its root that holds `meta/info.json`.
//!
//! `kind = "rosbag"` (ROS1 `.bag` files, ROS2 bag directories, bare `.mcap` files under the
//! root) takes a topic mapping instead of camera names: see [`RosbagSourceConfig`] and
//! [`crate::rosbag`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wamdata_manifests::episode::{CameraRole, SourceType};
use wamdata_manifests::id::validate_source_name;
use wamdata_manifests::index_map::{IndexMap, IndexMapConfig};

use crate::agibot::AgiBotSource;
use crate::droid::DroidRldsSource;
use crate::egodex::EgoDexSource;
use crate::lerobot::source::{LeRobotDataset, LeRobotSource};
use crate::rosbag::RosbagSource;
use crate::source::{Source, SourceError};

/// The whole `sources.toml`: a list of `[[source]]` tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourcesFile {
    /// The sources, in file order.
    #[serde(rename = "source", default)]
    pub sources: Vec<SourceConfig>,
}

impl SourcesFile {
    /// Parses the TOML text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<SourcesFile, SourceError> {
        let parsed: SourcesFile = toml::from_str(text)
            .map_err(|e| SourceError::config(file, format!("cannot parse: {e}")))?;
        let mut names = std::collections::BTreeSet::new();
        for s in &parsed.sources {
            if !names.insert(s.common().name.clone()) {
                return Err(SourceError::config(
                    file,
                    format!("source '{}' is declared twice", s.common().name),
                ));
            }
        }
        Ok(parsed)
    }
}

/// One `[[source]]`, closed over the readers that exist (`kind` selects the variant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SourceConfig {
    /// A LeRobot v2.0 / v2.1 / v3.0 source of one or more dataset directories.
    Lerobot(LeRobotSourceConfig),
    /// AgiBot World (Beta) native layout.
    Agibot(AgiBotSourceConfig),
    /// Egocentric video in the EgoDex layout.
    Egodex(EgoDexSourceConfig),
    /// DROID as RLDS TFRecords of `tf.train.Example`s.
    DroidRlds(DroidRldsSourceConfig),
    /// ROS1 bags and ROS2 bags (MCAP, sqlite3) with a topic mapping.
    Rosbag(RosbagSourceConfig),
}

/// The keys every source shares (a view, not a serde type).
#[derive(Debug, Clone, PartialEq)]
pub struct Common {
    /// Source name.
    pub name: String,
    /// human | real | sim.
    pub source_type: SourceType,
    /// Root as written.
    pub root: String,
    /// Target fps.
    pub target_fps: f64,
    /// Frame tag.
    pub frame: String,
    /// Sub-dataset rule.
    pub sub_dataset: SubDatasetRule,
}

macro_rules! common_keys {
    ($(#[$doc:meta])* $name:ident { $( $(#[$fdoc:meta])* $field:ident : $ty:ty ),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            /// Source name (`[a-z][a-z0-9_]*`), part of every episode id.
            pub name: String,
            /// human | real | sim.
            #[serde(rename = "type")]
            pub source_type: SourceType,
            /// Root directory, relative to the config file or absolute.
            pub root: String,
            /// The recipe rate the signals are resampled to (SPEC §3).
            pub target_fps: f64,
            /// Tag of the base frame the poses are absolute in.
            pub frame: String,
            /// How episodes are grouped into sub-datasets.
            pub sub_dataset: SubDatasetRule,
            $( $(#[$fdoc])* pub $field: $ty, )*
        }
        impl $name {
            fn common(&self) -> Common {
                Common {
                    name: self.name.clone(),
                    source_type: self.source_type,
                    root: self.root.clone(),
                    target_fps: self.target_fps,
                    frame: self.frame.clone(),
                    sub_dataset: self.sub_dataset.clone(),
                }
            }
        }
    };
}

common_keys! {
    /// `kind = "lerobot"`.
    LeRobotSourceConfig {
        /// Camera roles → video keys (default for every dataset).
        #[serde(default)]
        cameras: Option<CamerasConfig>,
        /// Index map (default for every dataset).
        #[serde(default)]
        index_map: Option<IndexMapRef>,
        /// Embodiment name (default: the dataset's `robot_type`, else its directory name).
        #[serde(default)]
        embodiment: Option<String>,
        /// Dataset directories under the root; empty = every directory holding `meta/info.json`.
        #[serde(default)]
        dataset: Vec<LeRobotDatasetConfig>,
    }
}

common_keys! {
    /// `kind = "agibot"`.
    AgiBotSourceConfig {
        /// Camera roles → AgiBot camera names (`head` → `videos/head_color.mp4`).
        cameras: CamerasConfig,
        /// Index map.
        index_map: IndexMapRef,
        /// Embodiment name (default `agibot_g1`).
        #[serde(default)]
        embodiment: Option<String>,
    }
}

common_keys! {
    /// `kind = "egodex"`: action and state are fully masked (SPEC §3), so there is no index map.
    EgoDexSourceConfig {
        /// Camera roles; the only camera is the episode's mp4, named `video`.
        cameras: CamerasConfig,
    }
}

common_keys! {
    /// `kind = "droid_rlds"`: DROID as RLDS TFRecord shards directly under `root` (the version
    /// directory, `droid/1.0.1`); see [`crate::droid`]. `sub_dataset` must be a fixed name.
    DroidRldsSourceConfig {
        /// Camera roles → RLDS image features (`exterior_image_1_left` is read as
        /// `steps/observation/exterior_image_1_left`; a name starting with `steps/` is the key).
        cameras: CamerasConfig,
        /// Index map (`droid.rlds.v1` for the recipe).
        index_map: IndexMapRef,
        /// Embodiment name (default `franka`).
        #[serde(default)]
        embodiment: Option<String>,
        /// The native step rate, Hz (default 15: RLDS has no per-step timestamp).
        #[serde(default)]
        native_fps: Option<f64>,
    }
}

common_keys! {
    /// `kind = "rosbag"`: a directory of robot logs — ROS1 `.bag` files, ROS2 bag directories
    /// (`metadata.yaml` beside `*.mcap` or `*.db3`) and bare `.mcap` files, found anywhere under
    /// `root` and listed sorted by their path relative to it (the native id; `#<k>` appended
    /// when a bag is split). See [`crate::rosbag`] for the reading rules.
    ///
    /// ```toml
    /// [[source]]
    /// name = "lab"
    /// kind = "rosbag"
    /// type = "real"
    /// root = "bags"
    /// target_fps = 10
    /// frame = "lab_base"
    /// sub_dataset = "lab"                 # a fixed name, or "dataset": the bag's parent directory
    /// embodiment = "franka"
    /// cameras = { head = "/camera/head/compressed" }   # role → Image / CompressedImage topic
    /// clock = { topic = "/camera/head/compressed" }    # default: the head camera; or { rate_hz = 15 }
    /// time = "header"                     # "header" (message stamps, the default) | "log"
    /// max_skew_s = 0.05                   # nearest sample farther than this: slots masked
    /// max_missing_fraction = 0.2          # a signal missing on more clock frames: a reject
    /// language = { topic = "/instruction" }            # std_msgs/String, or { text = "…" }
    /// split = { topic = "/episode_start" }             # optional: each message starts an episode
    ///
    /// [[source.signal]]                   # sensor_msgs/JointState → /joint_states/position, …
    /// topic = "/joint_states"
    /// joints = ["j1", "j2", "finger"]     # component order of the native fields
    ///
    /// [[source.signal]]                   # geometry_msgs/PoseStamped → /ee_pose/position, …/orientation
    /// topic = "/ee_pose"
    ///
    /// [[source.signal]]                   # tf2_msgs/TFMessage → tool/position, tool/orientation
    /// topic = "/tf"
    /// parent = "base_link"
    /// child = "tool0"
    /// name = "tool"
    ///
    /// [source.index_map]                  # over those native fields, as for every source
    /// id = "lab.franka.v1"
    /// frame = "lab_base"
    /// [[source.index_map.state]]
    /// field = "/ee_pose/position"
    /// to = "right.position"
    /// [[source.index_map.state]]
    /// field = "/ee_pose/orientation"
    /// to = "right.rotation"
    /// convert = { kind = "quaternion", order = "xyzw" }
    /// [[source.index_map.state]]
    /// field = "/joint_states/position"
    /// components = [2]
    /// to = "right.gripper"
    /// convert = { kind = "gripper", flip = true, min = 0.0, max = 0.04 }   # a Franka finger: 0.04 m = open
    /// ```
    RosbagSourceConfig {
        /// Camera roles → image topics (`sensor_msgs/Image` or `sensor_msgs/CompressedImage`);
        /// `head` is required.
        cameras: CamerasConfig,
        /// Index map over the native fields the signal topics give.
        index_map: IndexMapRef,
        /// Embodiment name (default: the source name).
        #[serde(default)]
        embodiment: Option<String>,
        /// The topics read as signals, in the order their fields are named.
        #[serde(default)]
        signal: Vec<SignalTopicConfig>,
        /// Where the instruction comes from (default: none, the empty string).
        #[serde(default)]
        language: Option<LanguageConfig>,
        /// The native frame clock (default: the head camera's topic).
        #[serde(default)]
        clock: Option<ClockConfig>,
        /// Which time of a message aligns it (default `header`).
        #[serde(default)]
        time: TimeBasis,
        /// The largest distance, seconds, from a clock frame to the sample it takes (default 0.05).
        #[serde(default)]
        max_skew_s: Option<f64>,
        /// The largest fraction of clock frames a signal may miss before the episode is
        /// rejected (default 0.1; the frames it misses are masked).
        #[serde(default)]
        max_missing_fraction: Option<f64>,
        /// The episode split rule (default: one bag is one episode).
        #[serde(default)]
        split: Option<SplitConfig>,
    }
}

/// One signal topic of a `rosbag` source: its message type (found in the bag) decides the
/// native fields it gives, named `<name>/<field>`.
///
/// - `sensor_msgs/JointState`: `joints` (required) names the joints in component order;
///   fields `position`, and `velocity` / `effort` when every message has them for all joints.
///   A listed joint absent from a message rejects the episode.
/// - `geometry_msgs/PoseStamped`: fields `position` (xyz) and `orientation` (quaternion xyzw).
/// - `tf2_msgs/TFMessage`: the transform `parent` → `child` (both required): fields `position`
///   (translation) and `orientation` (quaternion xyzw); messages without it are skipped.
///
/// Every signal also gives `<name>/skew_s`, the distance of each clock frame to its sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalTopicConfig {
    /// The topic.
    pub topic: String,
    /// Prefix of its native fields (default: the topic; for tf, `tf/<parent>/<child>`).
    #[serde(default)]
    pub name: Option<String>,
    /// JointState: the joints, in the order of the native fields' components.
    #[serde(default)]
    pub joints: Vec<String>,
    /// TFMessage: the parent frame.
    #[serde(default)]
    pub parent: Option<String>,
    /// TFMessage: the child frame.
    #[serde(default)]
    pub child: Option<String>,
}

impl SignalTopicConfig {
    /// The prefix of its native fields.
    pub fn field_prefix(&self) -> String {
        match (&self.name, &self.parent, &self.child) {
            (Some(n), _, _) => n.clone(),
            (None, Some(p), Some(c)) => format!("tf/{p}/{c}"),
            _ => self.topic.clone(),
        }
    }
}

/// The language of a `rosbag` source's episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum LanguageConfig {
    /// A `std_msgs/String` topic: its first message inside the episode, else the last before it.
    Topic {
        /// The topic.
        topic: String,
    },
    /// One fixed instruction for every episode.
    Text {
        /// The instruction.
        text: String,
    },
}

/// The native frame clock of a `rosbag` source (docs/ros-bags.md, "Frame clock").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum ClockConfig {
    /// The messages of a topic are the native frames: a camera topic (one of `cameras`; every
    /// other camera then holds one image per frame), or the topic of one `[[source.signal]]`
    /// (its samples are the frames, each camera's images are aligned to them by nearest time
    /// and keep their own rate).
    Topic {
        /// The topic.
        topic: String,
    },
    /// Native frames at a fixed rate over the head camera's real time span (first to last
    /// image, to the nearest tick); the cameras' images are aligned to them by nearest time.
    Rate {
        /// Hz, in (0, 1000].
        rate_hz: f64,
    },
}

/// Which time of a message aligns it to the clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeBasis {
    /// `header.stamp` of the message (of the transform for tf); messages without a header
    /// (`std_msgs/String`) use their log time.
    #[default]
    Header,
    /// The log (receive) time the container stores.
    Log,
}

/// How a bag is split into episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    /// Every message on this topic (any type) starts an episode at its log time; clock frames
    /// before the first marker belong to no episode.
    pub topic: String,
}

/// One LeRobot dataset directory of a source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeRobotDatasetConfig {
    /// Directory relative to the source root (its name is the sub-dataset and starts the native id).
    pub path: String,
    /// Camera roles (overrides the source's).
    #[serde(default)]
    pub cameras: Option<CamerasConfig>,
    /// Index map (overrides the source's).
    #[serde(default)]
    pub index_map: Option<IndexMapRef>,
    /// Embodiment (overrides the source's).
    #[serde(default)]
    pub embodiment: Option<String>,
}

/// The id of the fully masked map a LeRobot source without an index map gets: one per source
/// (its datasets share the source's `frame`), so two such sources never declare one id twice.
pub(crate) fn unmapped_map_id(source: &str) -> String {
    format!("{source}.unmapped.v1")
}

/// A built-in index map by id (`ingest/presets/`), or one declared inline.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum IndexMapRef {
    /// A preset id.
    Preset(String),
    /// An inline declaration in the index-map TOML format.
    Inline(Box<IndexMapConfig>),
}

/// A string is a preset id, a table an inline map. Not `#[serde(untagged)]`: an untagged enum
/// reports any mistake inside an inline map as "data did not match any variant"; this names
/// the key (`index_map.action[1].convert.kind`), the bad value and the valid choices.
impl<'de> Deserialize<'de> for IndexMapRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let value = toml::Value::deserialize(d)?;
        match value {
            toml::Value::String(id) => Ok(IndexMapRef::Preset(id)),
            toml::Value::Table(_) => serde_path_to_error::deserialize(value)
                .map(|c| IndexMapRef::Inline(Box::new(c)))
                .map_err(|e| {
                    let path = e.path().to_string();
                    let inner = e.into_inner();
                    let inner = inner.message().trim_end();
                    if path == "." {
                        D::Error::custom(format!("index_map: {inner}"))
                    } else {
                        D::Error::custom(format!("index_map.{path}: {inner}"))
                    }
                }),
            other => Err(D::Error::custom(format!(
                "index_map must be a preset id (a string) or an inline table, not a {}",
                other.type_str()
            ))),
        }
    }
}

impl IndexMapRef {
    /// Resolves and validates the map.
    pub fn build(&self, source: &str) -> Result<IndexMap, SourceError> {
        match self {
            IndexMapRef::Preset(id) => match crate::presets::preset(id) {
                Some(r) => r.map_err(|e| SourceError::config(source, e.to_string())),
                None => Err(SourceError::config(
                    source,
                    format!(
                        "no built-in index map '{id}' (known: {})",
                        crate::presets::PRESETS
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )),
            },
            IndexMapRef::Inline(c) => c
                .build()
                .map_err(|e| SourceError::config(source, e.to_string())),
        }
    }

    /// [`build`](Self::build) with the map's `[[kinematics]]` entries resolved and checked:
    /// relative `urdf` paths are made absolute against `config_dir` (the directory of the
    /// `sources.toml`), and every chain is built now, so a URDF that does not parse, a missing
    /// link or joint, or a tip not below its base fails the source before any episode is read.
    pub fn build_in(&self, source: &str, config_dir: &Path) -> Result<IndexMap, SourceError> {
        let map = match self {
            IndexMapRef::Inline(c) if !c.kinematics.is_empty() => {
                let mut c = (**c).clone();
                crate::kinematics::resolve_urdf_paths(&mut c, config_dir);
                c.build()
                    .map_err(|e| SourceError::config(source, e.to_string()))?
            }
            _ => self.build(source)?,
        };
        crate::kinematics::for_index_map(&map).map_err(|e| {
            SourceError::config(source, format!("index map '{}': kinematics: {e}", map.id()))
        })?;
        Ok(map)
    }

    /// [`build_unnamed_in`](Self::build_unnamed_in) with URDF paths relative to the working
    /// directory.
    pub fn build_unnamed(&self, source: &str) -> Result<IndexMap, SourceError> {
        self.build_unnamed_in(source, Path::new("."))
    }

    /// [`build_in`](Self::build_in) for a source that does not name its components (everything
    /// but LeRobot): component `names` there could not be checked, so they are refused.
    pub fn build_unnamed_in(
        &self,
        source: &str,
        config_dir: &Path,
    ) -> Result<IndexMap, SourceError> {
        let map = self.build_in(source, config_dir)?;
        let named = [map.action(), map.state()]
            .iter()
            .flat_map(|m| m.expected_names())
            .next()
            .map(|(field, c, _)| format!("{field}[{c}]"));
        match named {
            Some(at) => Err(SourceError::config(
                source,
                format!(
                    "the index map '{}' names its components ({at}), but this source does not \
                     name them, so they cannot be checked; remove 'names' (they are checked \
                     against a LeRobot dataset's meta/info.json only)",
                    map.id()
                ),
            )),
            None => Ok(map),
        }
    }
}

/// Camera roles → the source's camera names. `head` is required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct CamerasConfig(pub BTreeMap<String, String>);

impl CamerasConfig {
    /// `(role, role name, native name)` sorted by role then name; errors without a head view.
    pub fn roles(&self, source: &str) -> Result<Vec<(CameraRole, String, String)>, SourceError> {
        if !self.0.contains_key("head") {
            return Err(SourceError::config(
                source,
                "cameras needs a 'head' view (SPEC §6)".to_string(),
            ));
        }
        let mut out: Vec<_> = self
            .0
            .iter()
            .map(|(role, name)| {
                let r = match role.as_str() {
                    "head" => CameraRole::Head,
                    "wrist_left" | "left_wrist" => CameraRole::LeftWrist,
                    "wrist_right" | "right_wrist" => CameraRole::RightWrist,
                    _ => CameraRole::Other,
                };
                (r, role.clone(), name.clone())
            })
            .collect();
        out.sort();
        Ok(out)
    }
}

/// How episodes are grouped into sub-datasets: `dataset` (a LeRobot dataset directory), `task`
/// (an EgoDex task directory, an AgiBot `task_<id>`), or any other string as a fixed name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum SubDatasetRule {
    /// Per dataset directory.
    Dataset,
    /// Per task.
    Task,
    /// One fixed name for the whole source.
    Fixed(String),
}

impl From<String> for SubDatasetRule {
    fn from(s: String) -> Self {
        match s.as_str() {
            "dataset" => SubDatasetRule::Dataset,
            "task" => SubDatasetRule::Task,
            _ => SubDatasetRule::Fixed(s),
        }
    }
}

impl From<SubDatasetRule> for String {
    fn from(r: SubDatasetRule) -> String {
        match r {
            SubDatasetRule::Dataset => "dataset".into(),
            SubDatasetRule::Task => "task".into(),
            SubDatasetRule::Fixed(s) => s,
        }
    }
}

impl SourceConfig {
    /// The keys every source has.
    pub fn common(&self) -> Common {
        match self {
            SourceConfig::Lerobot(c) => c.common(),
            SourceConfig::Agibot(c) => c.common(),
            SourceConfig::Egodex(c) => c.common(),
            SourceConfig::DroidRlds(c) => c.common(),
            SourceConfig::Rosbag(c) => c.common(),
        }
    }

    /// Replaces the root as written (a staged local copy of a remote root, say).
    pub fn set_root(&mut self, root: String) {
        match self {
            SourceConfig::Lerobot(c) => c.root = root,
            SourceConfig::Agibot(c) => c.root = root,
            SourceConfig::Egodex(c) => c.root = root,
            SourceConfig::DroidRlds(c) => c.root = root,
            SourceConfig::Rosbag(c) => c.root = root,
        }
    }

    /// The `kind` key.
    pub fn kind(&self) -> &'static str {
        match self {
            SourceConfig::Lerobot(_) => "lerobot",
            SourceConfig::Agibot(_) => "agibot",
            SourceConfig::Egodex(_) => "egodex",
            SourceConfig::DroidRlds(_) => "droid_rlds",
            SourceConfig::Rosbag(_) => "rosbag",
        }
    }

    /// Validates the config and builds the runtime source. `config_dir` is the directory of the
    /// `sources.toml` (relative roots are resolved against it). Errors are source-level: a bad
    /// key value, an unknown preset, a missing root, an unsupported kind.
    pub fn build(&self, config_dir: &Path) -> Result<Box<dyn Source>, SourceError> {
        let c = self.common();
        let name = c.name.as_str();
        validate_source_name(name).map_err(|e| SourceError::config(name, e.to_string()))?;
        if !(c.target_fps.is_finite() && c.target_fps > 0.0 && c.target_fps <= 1000.0) {
            return Err(SourceError::config(
                name,
                format!("target_fps must be in (0, 1000], got {}", c.target_fps),
            ));
        }
        if c.frame.trim().is_empty() {
            return Err(SourceError::config(name, "frame must be non-empty".into()));
        }
        let root = resolve_root(config_dir, &c.root);
        if !root.is_dir() {
            return Err(SourceError::new(
                name,
                &root.display().to_string(),
                "the root directory does not exist; fix 'root' (relative to the config file)",
            ));
        }
        match self {
            SourceConfig::Lerobot(cfg) => build_lerobot(cfg, c, root, config_dir),
            SourceConfig::Agibot(cfg) => {
                if c.sub_dataset == SubDatasetRule::Dataset {
                    return Err(SourceError::config(
                        name,
                        "sub_dataset = \"dataset\" is not an AgiBot rule; use \"task\" or a fixed name"
                            .into(),
                    ));
                }
                Ok(Box::new(AgiBotSource {
                    common: c.clone(),
                    root,
                    index_map: cfg.index_map.build_unnamed_in(name, config_dir)?,
                    cameras: cfg.cameras.roles(name)?,
                    embodiment: cfg.embodiment.clone().unwrap_or_else(|| "agibot_g1".into()),
                }))
            }
            SourceConfig::Egodex(cfg) => build_egodex(cfg, &c, root),
            SourceConfig::DroidRlds(cfg) => {
                let SubDatasetRule::Fixed(sub) = &c.sub_dataset else {
                    return Err(SourceError::config(
                        name,
                        "sub_dataset must be a fixed name for droid_rlds (it has no datasets or \
                         tasks), e.g. sub_dataset = \"droid\""
                            .into(),
                    ));
                };
                let native_fps = cfg.native_fps.unwrap_or(crate::droid::NATIVE_FPS);
                if !(native_fps.is_finite() && native_fps > 0.0 && native_fps <= 1000.0) {
                    return Err(SourceError::config(
                        name,
                        format!("native_fps must be in (0, 1000], got {native_fps}"),
                    ));
                }
                Ok(Box::new(DroidRldsSource {
                    common: c.clone(),
                    root,
                    index_map: cfg.index_map.build_unnamed_in(name, config_dir)?,
                    cameras: cfg.cameras.roles(name)?,
                    embodiment: cfg.embodiment.clone().unwrap_or_else(|| "franka".into()),
                    native_fps,
                    sub_dataset: sub.clone(),
                }))
            }
            SourceConfig::Rosbag(cfg) => {
                if c.sub_dataset == SubDatasetRule::Task {
                    return Err(SourceError::config(
                        name,
                        "sub_dataset = \"task\" is not a rosbag rule; use \"dataset\" (the bag's \
                         parent directory) or a fixed name"
                            .into(),
                    ));
                }
                Ok(Box::new(RosbagSource::new(
                    c.clone(),
                    root,
                    cfg,
                    cfg.index_map.build_unnamed_in(name, config_dir)?,
                    cfg.cameras.roles(name)?,
                )?))
            }
        }
    }
}

/// The LeRobot source of `cfg`: its datasets as listed (or every dataset found below `root`),
/// each with its index map (fully masked without one) and cameras.
fn build_lerobot(
    cfg: &LeRobotSourceConfig,
    c: Common,
    root: PathBuf,
    config_dir: &Path,
) -> Result<Box<dyn Source>, SourceError> {
    let name = c.name.as_str();
    if c.sub_dataset == SubDatasetRule::Task {
        return Err(SourceError::config(
            name,
            "sub_dataset = \"task\" is not a LeRobot rule; use \"dataset\" or a fixed name".into(),
        ));
    }
    let entries: Vec<LeRobotDatasetConfig> = if cfg.dataset.is_empty() {
        crate::lerobot::source::discover(&root)
            .into_iter()
            .map(|path| LeRobotDatasetConfig {
                path,
                cameras: None,
                index_map: None,
                embodiment: None,
            })
            .collect()
    } else {
        cfg.dataset.clone()
    };
    let mut datasets = Vec::new();
    for d in entries {
        let at = format!("{name}: dataset '{}'", d.path);
        // Without a map the dataset is ingested fully masked, as egocentric video
        // is: the native columns are kept, no slot is valid, and the ingest summary
        // flags the sub-dataset (`fully_masked`).
        let map = match d.index_map.as_ref().or(cfg.index_map.as_ref()) {
            Some(m) => m.build_in(&at, config_dir)?,
            None => IndexMapConfig::fully_masked(&unmapped_map_id(name), &c.frame)
                .build()
                .map_err(|e| SourceError::config(&at, e.to_string()))?,
        };
        let cams = d
            .cameras
            .as_ref()
            .or(cfg.cameras.as_ref())
            .ok_or_else(|| SourceError::config(&at, "needs cameras".into()))?
            .roles(&at)?;
        datasets.push(LeRobotDataset {
            path: d.path.clone(),
            index_map: map,
            cameras: cams,
            embodiment: d.embodiment.clone().or(cfg.embodiment.clone()),
        });
    }
    Ok(Box::new(LeRobotSource::new(c, root, datasets)?))
}

/// The EgoDex source of `cfg` (fully masked; one camera stream per episode, "video").
fn build_egodex(
    cfg: &EgoDexSourceConfig,
    c: &Common,
    root: PathBuf,
) -> Result<Box<dyn Source>, SourceError> {
    let name = c.name.as_str();
    if c.sub_dataset == SubDatasetRule::Dataset {
        return Err(SourceError::config(
            name,
            "sub_dataset = \"dataset\" is not an EgoDex rule; use \"task\" or a fixed name".into(),
        ));
    }
    let map = IndexMapConfig::fully_masked("egodex.fully_masked.v1", &c.frame)
        .build()
        .map_err(|e| SourceError::config(name, e.to_string()))?;
    let cameras = cfg.cameras.roles(name)?;
    // an episode is one mp4 with one stream: any other name (a typo such as
    // "vidoe") names nothing, and was taken as a label before
    if let Some((_, role, native)) = cameras.iter().find(|(_, _, n)| n != "video") {
        return Err(SourceError::config(
            name,
            format!(
                "cameras.{role} = \"{native}\": an EgoDex episode has one camera \
                 stream, its mp4, named \"video\" (cameras = {{ head = \"video\" }})"
            ),
        ));
    }
    Ok(Box::new(EgoDexSource {
        common: c.clone(),
        root,
        index_map: map,
        cameras,
    }))
}

/// A root relative to the config file's directory (absolute roots and URLs as they are).
impl SourceConfig {
    /// The sub-dataset the episodes of a LeRobot source's dataset `dataset_path` (as its
    /// `[[source.dataset]]` entry writes it) are ingested under: the source's fixed
    /// `sub_dataset` name, else the dataset's name as the reader gives it (its path below the
    /// root, the root folder's name for `.`); `None` for a source of another kind. What
    /// `wamdata predict --sources` needs to find a dataset's own index map.
    pub fn lerobot_sub_dataset(&self, config_dir: &Path, dataset_path: &str) -> Option<String> {
        let SourceConfig::Lerobot(_) = self else {
            return None;
        };
        let c = self.common();
        let root = resolve_root(config_dir, &c.root);
        let natural = crate::lerobot::source::dataset_name(&root, dataset_path);
        Some(crate::source::sub_dataset(&c, &natural))
    }
}

pub(crate) fn resolve_root(config_dir: &Path, root: &str) -> PathBuf {
    let p = Path::new(root);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        config_dir.join(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = include_str!("../../sample/assets/sources.toml");

    #[test]
    fn the_sample_config_parses() {
        let f = SourcesFile::parse(SAMPLE, "sources.toml").unwrap();
        let kinds: Vec<_> = f.sources.iter().map(|s| s.kind()).collect();
        // the recipe's five sources, then the joint-space SO-101 arm (LeRobot)
        assert_eq!(
            kinds,
            [
                "egodex",
                "agibot",
                "lerobot",
                "droid_rlds",
                "lerobot",
                "lerobot"
            ]
        );
        let SourceConfig::Lerobot(so101) = &f.sources[5] else {
            panic!()
        };
        let Some(IndexMapRef::Inline(map)) = &so101.dataset[0].index_map else {
            panic!("the SO-101 dataset has an inline index map")
        };
        assert_eq!(map.kinematics.len(), 2, "state and action");
        let SourceConfig::Lerobot(rc) = &f.sources[2] else {
            panic!()
        };
        assert_eq!(rc.dataset.len(), 2);
        assert!(matches!(
            rc.dataset[1].index_map,
            Some(IndexMapRef::Inline(_))
        ));
        assert_eq!(rc.sub_dataset, SubDatasetRule::Dataset);
        assert_eq!(
            f.sources[3].common().sub_dataset,
            SubDatasetRule::Fixed("droid".into())
        );
    }

    #[test]
    fn unknown_keys_and_missing_head_are_refused() {
        let bad = "[[source]]\nname='a'\nkind='egodex'\ntype='human'\nroot='.'\ntarget_fps=30\nframe='f'\nsub_dataset='task'\ncameras={head='video'}\ncolour='red'\n";
        let e = SourcesFile::parse(bad, "s.toml").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
        let bad = "[[source]]\nname='a'\nkind='nope'\ntype='human'\nroot='.'\ntarget_fps=30\nframe='f'\nsub_dataset='task'\ncameras={head='video'}\n";
        assert!(SourcesFile::parse(bad, "s.toml").is_err());
        let typo = "[[source]]\nname='a'\nkind='egodex'\ntype='human'\nroot='.'\ntarget_fps=30\nframe='f'\nsub_dataset='task'\ncameras={head='vidoe'}\n";
        let f = SourcesFile::parse(typo, "s.toml").unwrap();
        let e = f.sources[0]
            .build(Path::new("."))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("cameras.head = \"vidoe\"") && e.contains("named \"video\""),
            "{e}"
        );
        let no_head = "[[source]]\nname='a'\nkind='egodex'\ntype='human'\nroot='.'\ntarget_fps=30\nframe='f'\nsub_dataset='task'\ncameras={wrist_left='video'}\n";
        let f = SourcesFile::parse(no_head, "s.toml").unwrap();
        let e = f.sources[0]
            .build(Path::new("/"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("head"), "{e}");
    }

    #[test]
    fn a_missing_root_is_a_source_level_error() {
        let f = SourcesFile::parse(SAMPLE, "sources.toml").unwrap();
        let dir = tempfile::tempdir().unwrap();
        for i in [0, 3] {
            let e = f.sources[i].build(dir.path()).err().unwrap().to_string();
            assert!(e.contains("does not exist"), "{e}");
        }
    }

    #[test]
    fn droid_builds_and_needs_a_fixed_sub_dataset() {
        let f = SourcesFile::parse(SAMPLE, "sources.toml").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("droid/1.0.1")).unwrap();
        let s = f.sources[3]
            .build(dir.path())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.name(), "droid");
        let SourceConfig::DroidRlds(mut cfg) = f.sources[3].clone() else {
            panic!()
        };
        cfg.sub_dataset = SubDatasetRule::Task;
        let e = SourceConfig::DroidRlds(cfg.clone())
            .build(dir.path())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("fixed name"), "{e}");
        cfg.sub_dataset = SubDatasetRule::Fixed("droid".into());
        cfg.native_fps = Some(0.0);
        let e = SourceConfig::DroidRlds(cfg)
            .build(dir.path())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("native_fps"), "{e}");
    }

    const ROSBAG: &str = r#"
[[source]]
name = "lab"
kind = "rosbag"
type = "real"
root = "bags"
target_fps = 10
frame = "base_link"
sub_dataset = "dataset"
cameras = { head = "/cam/compressed" }
clock = { rate_hz = 15 }
time = "log"
max_skew_s = 0.02
language = { text = "pick" }
split = { topic = "/start" }
index_map = "droid.rlds.v1"

[[source.signal]]
topic = "/joint_states"
joints = ["a", "b"]

[[source.signal]]
topic = "/tf"
parent = "base"
child = "tool"
"#;

    #[test]
    fn a_rosbag_source_parses_builds_and_refuses_bad_mappings() {
        let f = SourcesFile::parse(ROSBAG, "s.toml").unwrap();
        let SourceConfig::Rosbag(cfg) = &f.sources[0] else {
            panic!("{:?}", f.sources[0])
        };
        assert_eq!(f.sources[0].kind(), "rosbag");
        assert_eq!(cfg.clock, Some(ClockConfig::Rate { rate_hz: 15.0 }));
        assert_eq!(cfg.time, TimeBasis::Log);
        assert_eq!(
            cfg.language,
            Some(LanguageConfig::Text {
                text: "pick".into()
            })
        );
        assert_eq!(cfg.signal[1].field_prefix(), "tf/base/tool");
        assert_eq!(cfg.signal[0].field_prefix(), "/joint_states");
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("bags")).unwrap();
        let s = f.sources[0]
            .build(dir.path())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.episodes().unwrap().count(), 0);
        // unknown keys, in the source, a signal, or the untagged tables
        for (from, to) in [
            ("time = \"log\"", "time = \"log\"\ncolour = 1"),
            ("joints = [\"a\", \"b\"]", "joints = [\"a\"]\nrate = 3"),
            ("{ text = \"pick\" }", "{ text = \"pick\", topic = \"/x\" }"),
            (
                "{ rate_hz = 15 }",
                "{ rate_hz = 15, topic = \"/cam/compressed\" }",
            ),
            ("time = \"log\"", "time = \"wall\""),
        ] {
            let bad = ROSBAG.replace(from, to);
            assert!(SourcesFile::parse(&bad, "s.toml").is_err(), "{to}");
        }
        // values checked at build
        for (from, to, says) in [
            ("max_skew_s = 0.02", "max_skew_s = -1", "max_skew_s"),
            (
                "clock = { rate_hz = 15 }",
                "clock = { topic = \"/other\" }",
                "clock topic",
            ),
            (
                "joints = [\"a\", \"b\"]",
                "joints = [\"a\", \"a\"]",
                "twice",
            ),
            ("child = \"tool\"", "", "both parent and child"),
            (
                "sub_dataset = \"dataset\"",
                "sub_dataset = \"task\"",
                "not a rosbag rule",
            ),
        ] {
            let bad = ROSBAG.replace(from, to);
            let f = SourcesFile::parse(&bad, "s.toml").unwrap();
            let e = f.sources[0].build(dir.path()).err().unwrap().to_string();
            assert!(e.contains(says), "{to}: {e}");
        }
    }

    #[test]
    fn an_unknown_preset_names_the_known_ones() {
        let e = IndexMapRef::Preset("nope".into())
            .build("s")
            .unwrap_err()
            .to_string();
        assert!(e.contains("robocoin.eef_sim_pose.v1"), "{e}");
    }
}
