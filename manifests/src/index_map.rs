//! Index maps π: native fields → slots of the unified 80-D space, with the conversion each needs
//! (SPEC §3). Declared in TOML per dataset; [`IndexMapConfig::build`] validates a declaration into
//! an [`IndexMap`] whose [`Mapping`]s (one for the action, one for the state) run
//!
//! `u = Scatter_π(Norm(C(a)))` and `a = C⁻¹(Norm⁻¹(Gather_π(u)))`.
//!
//! C turns native values into the *slot representation*: a dataset-local vector with one channel
//! per mapped slot, in declaration order ([`Mapping::slots`]). Norm works on that local vector
//! (see [`crate::stats`]); Scatter writes it into 80 slots and the validity mask marks exactly
//! the mapped slots; unmapped slots are 0 and masked.
//!
//! ```toml
//! id = "droid.rlds.v1"
//! frame = "droid_robot_base"
//!
//! [[action]]
//! field = "steps/action_dict/cartesian_position"
//! components = [0, 1, 2]
//! to = "right.position"
//!
//! [[action]]
//! field = "steps/action_dict/cartesian_position"
//! components = [3, 4, 5]
//! to = "right.rotation"
//! convert = { kind = "euler", convention = "xyz" }
//!
//! [[action]]
//! field = "steps/action_dict/gripper_position"
//! to = "right.gripper"
//! convert = { kind = "gripper", flip = false }
//! ```
//!
//! A joint-space arm fills its end-effector slots (position and 6D rotation of one arm block)
//! through forward kinematics of a URDF chain: a `[[kinematics]]` entry ([`KinematicsConfig`])
//! per arm and stream. This crate validates the declaration and reserves the slots; the chain
//! itself is parsed and evaluated by `wamdata_ingest::kinematics`, which hands the poses to
//! [`Mapping::convert_with`]. C⁻¹ cannot recover joints from a pose (that would be inverse
//! kinematics), so [`Mapping::invert`] leaves the joint components of such an entry `None`.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::action_space::{ACTION_DIM, Block, Part, RESERVED_LEN, SlotMask, part_start};
use crate::rotation::{self, EulerConvention, Mat3, QuatOrder, RotationError};

/// Where a mapping writes: a part of an arm block, or the reserved block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// The block.
    pub block: Block,
    /// The part inside the block.
    pub part: Part,
}

impl FromStr for Target {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "reserved" {
            return Ok(Target {
                block: Block::Reserved,
                part: Part::Reserved,
            });
        }
        let (side, part) = s.split_once('.').ok_or_else(|| bad_target(s))?;
        let block = match side {
            "left" => Block::LeftArm,
            "right" => Block::RightArm,
            _ => return Err(bad_target(s)),
        };
        let part = match part {
            "position" => Part::Position,
            "rotation" => Part::Rotation,
            "gripper" => Part::Gripper,
            "hand" => Part::Hand,
            _ => return Err(bad_target(s)),
        };
        Ok(Target { block, part })
    }
}

fn bad_target(s: &str) -> String {
    format!("invalid target '{s}': use left|right . position|rotation|gripper|hand, or reserved")
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.block {
            Block::Reserved => f.write_str("reserved"),
            b => write!(f, "{}.{}", b.short_name(), self.part.name()),
        }
    }
}

impl Serialize for Target {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

/// How a 3×3 matrix is laid out in a native 9-vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MatrixLayout {
    /// `[R00, R01, R02, R10, ...]`.
    RowMajor,
    /// `[R00, R10, R20, R01, ...]`.
    ColumnMajor,
}

fn one() -> f64 {
    1.0
}

/// The conversion from native units to the slot representation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Conversion {
    /// `slot = scale · native + offset`, per component (units: e.g. mm → m is `scale = 0.001`).
    Linear {
        /// Multiplier (non-zero).
        #[serde(default = "one")]
        scale: f64,
        /// Added after scaling.
        #[serde(default)]
        offset: f64,
    },
    /// Gripper closure in [0, 1] with 1 = closed: `c = (native − min) / (max − min)`, then
    /// `1 − c` if `flip` (for sources where 1 = open, e.g. RoboCOIN's `gripper_open_scale`).
    Gripper {
        /// Whether the native value grows with opening.
        #[serde(default)]
        flip: bool,
        /// Native value of the fully open (or, with `flip`, fully closed) gripper.
        #[serde(default)]
        min: f64,
        /// Native value at the other end.
        #[serde(default = "one")]
        max: f64,
    },
    /// A 4-component quaternion in the declared order → 6D.
    Quaternion {
        /// Component order.
        order: QuatOrder,
    },
    /// Three Euler angles (radians) in the declared convention → 6D.
    Euler {
        /// scipy-style convention string (`xyz` extrinsic, `XYZ` intrinsic).
        convention: EulerConvention,
    },
    /// A rotation vector (axis × angle, radians) → 6D.
    AxisAngle,
    /// A 3×3 matrix in 9 components → 6D.
    Matrix {
        /// Row- or column-major.
        layout: MatrixLayout,
    },
    /// Already 6D in this crate's convention (first two columns, column-major).
    Rot6,
}

impl Default for Conversion {
    fn default() -> Self {
        Conversion::Linear {
            scale: 1.0,
            offset: 0.0,
        }
    }
}

impl Conversion {
    fn name(&self) -> &'static str {
        match self {
            Conversion::Linear { .. } => "linear",
            Conversion::Gripper { .. } => "gripper",
            Conversion::Quaternion { .. } => "quaternion",
            Conversion::Euler { .. } => "euler",
            Conversion::AxisAngle => "axis_angle",
            Conversion::Matrix { .. } => "matrix",
            Conversion::Rot6 => "rot6",
        }
    }

    /// Number of native components a rotation conversion reads; `None` for per-component ones.
    fn rotation_inputs(&self) -> Option<usize> {
        match self {
            Conversion::Quaternion { .. } => Some(4),
            Conversion::Euler { .. } | Conversion::AxisAngle => Some(3),
            Conversion::Matrix { .. } => Some(9),
            Conversion::Rot6 => Some(6),
            Conversion::Linear { .. } | Conversion::Gripper { .. } => None,
        }
    }
}

/// A reserved slot (68–79) declared by an embodiment, so its meaning travels with the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReservedChannel {
    /// Index inside the reserved block, 0..12.
    pub slot: usize,
    /// What it holds, e.g. `base_vx`, `waist_lift`.
    pub name: String,
    /// Unit, e.g. `m/s`, `rad`.
    #[serde(default)]
    pub unit: String,
}

/// One native field (some of its components) → one target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlotMappingConfig {
    /// Native field name as the source names it (`action`, `states.left_tcp_to_robot_pose`,
    /// `steps/action_dict/cartesian_position`).
    pub field: String,
    /// Component indices read from the field, in order. Optional for position (default 0,1,2),
    /// gripper (0) and rotations (0..inputs); required for hand and reserved targets.
    #[serde(default)]
    pub components: Option<Vec<usize>>,
    /// Target: `left.position`, `right.rotation`, `left.gripper`, `right.hand`, `reserved`.
    pub to: Target,
    /// First slot inside a hand (0..24) or reserved (0..12) target.
    #[serde(default)]
    pub offset: usize,
    /// The conversion (default: identity).
    #[serde(default)]
    pub convert: Conversion,
    /// The names the source must give the read components, in `components` order (optional):
    /// a LeRobot dataset's `meta/info.json` names are checked against them, so a dataset whose
    /// components come in another order is a reject, not a silently wrong mapping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}

/// The unit of a joint vector's revolute (and continuous) joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AngleUnit {
    /// Radians.
    Rad,
    /// Degrees.
    Deg,
}

impl AngleUnit {
    /// The factor that turns a value in this unit into radians.
    pub fn to_rad(self) -> f64 {
        match self {
            AngleUnit::Rad => 1.0,
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
        }
    }
}

/// The arm block a [`KinematicsConfig`] fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmSide {
    /// Slots 0–8 (left position and rotation).
    Left,
    /// Slots 34–42 (right position and rotation).
    Right,
}

impl ArmSide {
    /// The block.
    pub fn block(self) -> Block {
        match self {
            ArmSide::Left => Block::LeftArm,
            ArmSide::Right => Block::RightArm,
        }
    }
}

/// Forward kinematics of one arm for one stream: the joint components of `field`, in chain
/// order, go through the URDF chain `base_link` → `tip_link` into the arm block's position (m)
/// and 6D rotation slots, in the URDF base frame (SPEC §3). The joints stay native columns.
///
/// Per joint `k`: `q_urdf = sign[k] · q_native · unit + offset[k]` (unit = 1 for `rad`, π/180
/// for `deg`; `offset` in radians, metres for a prismatic joint, whose values take no unit).
///
/// ```toml
/// [[kinematics]]
/// stream = "state"
/// field = "observation.state"
/// components = [0, 1, 2, 3, 4]
/// joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
/// names = ["shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos", "wrist_roll.pos"]
/// urdf = "urdf/so101_new_calib.urdf"
/// base_link = "base_link"
/// tip_link = "gripper_frame_link"
/// units = "deg"
/// to = "right"
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicsConfig {
    /// The vector it fills: `action` or `state`.
    pub stream: Stream,
    /// The native field holding the joint values.
    pub field: String,
    /// The joint components of `field`, one per entry of `joints`, in chain order.
    pub components: Vec<usize>,
    /// The URDF's names of the chain's movable joints, base to tip (checked against the chain).
    pub joints: Vec<String>,
    /// The names the source must give the components, in `components` order (optional; checked
    /// against a LeRobot dataset's `meta/info.json` like [`SlotMappingConfig::names`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
    /// The URDF file: relative to the config file that declares it (ingest resolves it to an
    /// absolute path before the map is recorded), or absolute.
    pub urdf: String,
    /// The link the poses are expressed in.
    pub base_link: String,
    /// The tool link whose pose fills the slots (must lie below `base_link`).
    pub tip_link: String,
    /// Unit of the revolute joint values.
    pub units: AngleUnit,
    /// Added after unit and sign, per joint (radians or metres); default all 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<Vec<f64>>,
    /// +1 or −1 per joint, applied to the native value; default all +1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sign: Option<Vec<f64>>,
    /// The arm block it fills: `left` or `right` (position and rotation).
    pub to: ArmSide,
}

impl KinematicsConfig {
    /// `(sign, offset)` of joint `k`, with the defaults.
    pub fn joint_affine(&self, k: usize) -> (f64, f64) {
        let sign = self
            .sign
            .as_ref()
            .and_then(|s| s.get(k).copied())
            .unwrap_or(1.0);
        let offset = self
            .offset
            .as_ref()
            .and_then(|o| o.get(k).copied())
            .unwrap_or(0.0);
        (sign, offset)
    }
}

/// A declared index map (TOML), before validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexMapConfig {
    /// Stable id recorded in the episode table (`robocoin.eef_sim_pose.v1`).
    pub id: String,
    /// Tag of the frame the poses are expressed in (SPEC §3: absolute, per-source base frame).
    pub frame: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Meanings of the reserved slots this embodiment fills.
    #[serde(default)]
    pub reserved: Vec<ReservedChannel>,
    /// Mappings of the commanded action.
    #[serde(default)]
    pub action: Vec<SlotMappingConfig>,
    /// Mappings of the proprioceptive state (same slot semantics).
    #[serde(default)]
    pub state: Vec<SlotMappingConfig>,
    /// Forward-kinematics entries of joint-space arms (each names its stream).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kinematics: Vec<KinematicsConfig>,
}

/// Which vector a mapping error is about (and which one a kinematics entry fills).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    /// The commanded action.
    Action,
    /// The proprioceptive state.
    State,
}

impl fmt::Display for Stream {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stream::Action => "action",
            Stream::State => "state",
        })
    }
}

/// An index map declaration that does not validate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("index map '{id}': {kind}")]
pub struct IndexMapError {
    /// The map's id (or the file it came from when the id is unknown).
    pub id: String,
    /// What is wrong.
    pub kind: IndexMapErrorKind,
}

/// What is wrong with an index map declaration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IndexMapErrorKind {
    /// The TOML does not parse or has unknown keys.
    #[error("cannot parse: {0}")]
    Parse(String),
    /// `id` or `frame` is empty.
    #[error("'id' and 'frame' must be non-empty")]
    MissingIdentity,
    /// Two mappings write the same slot.
    #[error("{stream}: slot {slot} is written by both '{first}' and '{second}'")]
    SlotConflict {
        /// Action or state.
        stream: Stream,
        /// The slot.
        slot: usize,
        /// The first field.
        first: String,
        /// The second field.
        second: String,
    },
    /// The number of components does not fit the target and conversion.
    #[error(
        "{stream}: field '{field}' → {target} with conversion '{conversion}' needs {expected} components, got {got}"
    )]
    ComponentCount {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// The target.
        target: String,
        /// The conversion.
        conversion: &'static str,
        /// Components needed.
        expected: usize,
        /// Components given.
        got: usize,
    },
    /// The conversion cannot produce the target (a quaternion into a gripper slot, ...).
    #[error("{stream}: field '{field}': conversion '{conversion}' cannot write {target}")]
    ConversionNotAllowed {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// The conversion.
        conversion: &'static str,
        /// The target.
        target: String,
    },
    /// Hand or reserved slots beyond the block.
    #[error(
        "{stream}: field '{field}' → {target}: offset {offset} + {len} components exceeds the {capacity} slots"
    )]
    OutOfBlock {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// The target.
        target: String,
        /// First slot inside the part.
        offset: usize,
        /// Number of components.
        len: usize,
        /// Slots in the part.
        capacity: usize,
    },
    /// `offset` given for a target that has none.
    #[error("{stream}: field '{field}': 'offset' only applies to hand and reserved targets")]
    UnexpectedOffset {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
    },
    /// A linear or gripper conversion that cannot be inverted.
    #[error(
        "{stream}: field '{field}': conversion parameters must be finite, with scale ≠ 0 and min < max"
    )]
    NotInvertible {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
    },
    /// `names` that do not pair one with each component.
    #[error("{stream}: field '{field}': {names} names for {components} components")]
    NameCount {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// Names given.
        names: usize,
        /// Components read.
        components: usize,
    },
    /// A component index is listed twice in one mapping.
    #[error("{stream}: field '{field}': component {component} listed twice")]
    RepeatedComponent {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// The component.
        component: usize,
    },
    /// A `[[kinematics]]` entry whose lists do not pair up, or with a bad sign or offset.
    #[error("{stream}: kinematics of field '{field}': {problem}")]
    Kinematics {
        /// Action or state.
        stream: Stream,
        /// The field.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A reserved slot is written without a `[[reserved]]` declaration, or declared badly.
    #[error("reserved slot {slot}: {problem}")]
    Reserved {
        /// Index inside the reserved block.
        slot: usize,
        /// What is wrong.
        problem: &'static str,
    },
}

/// A native value that cannot be converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field '{field}': {kind}")]
pub struct ConvertError {
    /// The native field.
    pub field: String,
    /// What went wrong.
    pub kind: ConvertErrorKind,
}

/// What went wrong converting a native value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertErrorKind {
    /// The field is absent from the record.
    #[error("missing from the record")]
    Missing,
    /// The field is narrower than the components the map reads.
    #[error("component {component} requested but the field has width {width}")]
    TooNarrow {
        /// The requested component.
        component: usize,
        /// The field's width.
        width: usize,
    },
    /// NaN or infinity.
    #[error("component {component} is not finite ({value})")]
    NonFinite {
        /// The component.
        component: usize,
        /// The value.
        value: f64,
    },
    /// The rotation is invalid (zero quaternion, degenerate 6D).
    #[error("{0}")]
    Rotation(#[from] RotationError),
    /// Forward kinematics failed (a joint outside its URDF limits, no chain to evaluate).
    #[error("forward kinematics: {0}")]
    Kinematics(String),
    /// A slot-representation vector of the wrong length was passed.
    #[error("expected a local vector of {expected} channels, got {got}")]
    LocalWidth {
        /// Channels expected.
        expected: usize,
        /// Channels given.
        got: usize,
    },
}

/// One validated mapping entry.
#[derive(Debug, Clone, PartialEq)]
struct Entry {
    field: String,
    components: Vec<usize>,
    /// The declared name of each component, if any.
    names: Option<Vec<String>>,
    /// First of the contiguous slots this entry writes.
    first_slot: usize,
    /// Number of slots (= local channels) it writes.
    n_slots: usize,
    /// First local channel.
    local_start: usize,
    /// `None` for a forward-kinematics entry.
    conversion: Option<Conversion>,
    /// The entry's index in [`IndexMapConfig::kinematics`] (forward kinematics only).
    kinematics: Option<usize>,
}

/// The validated mapping of one vector (action or state).
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    entries: Vec<Entry>,
    slots: Vec<usize>,
    mask: SlotMask,
}

/// Native values recovered by [`Mapping::invert`]: per field, one entry per component up to the
/// largest mapped one; components the map does not read are `None`.
pub type NativeValues = BTreeMap<String, Vec<Option<f64>>>;

impl Mapping {
    /// Number of channels of the slot representation (= number of mapped slots).
    pub fn local_dim(&self) -> usize {
        self.slots.len()
    }

    /// The slot each local channel scatters to, in local order.
    pub fn slots(&self) -> &[usize] {
        &self.slots
    }

    /// The validity mask: exactly the mapped slots.
    pub fn mask(&self) -> SlotMask {
        self.mask
    }

    /// `(field, component, name)` for every component whose name the map declares.
    pub fn expected_names(&self) -> Vec<(&str, usize, &str)> {
        let mut out = Vec::new();
        for e in &self.entries {
            if let Some(names) = &e.names {
                for (&c, n) in e.components.iter().zip(names) {
                    out.push((e.field.as_str(), c, n.as_str()));
                }
            }
        }
        out
    }

    /// The native fields this mapping reads, each with the width it needs at least.
    pub fn required_fields(&self) -> BTreeMap<&str, usize> {
        let mut out: BTreeMap<&str, usize> = BTreeMap::new();
        for e in &self.entries {
            let w = e.components.iter().max().map_or(0, |m| m + 1);
            let slot = out.entry(e.field.as_str()).or_default();
            *slot = (*slot).max(w);
        }
        out
    }

    /// C: native values → the slot representation. `get(field)` returns the field's values for
    /// one frame; `out` must have [`Mapping::local_dim`] channels. A map with forward-kinematics
    /// entries needs [`Mapping::convert_with`]; here they fail with
    /// [`ConvertErrorKind::Kinematics`].
    pub fn convert<'a>(
        &self,
        get: impl Fn(&str) -> Option<&'a [f64]>,
        out: &mut [f64],
    ) -> Result<(), ConvertError> {
        self.convert_with(
            get,
            |_, _, _| {
                Err::<(), _>(
                    "the index map declares forward kinematics, which needs a URDF chain \
                     (wamdata_ingest::kinematics)",
                )
            },
            out,
        )
    }

    /// Whether this mapping has forward-kinematics entries.
    pub fn has_kinematics(&self) -> bool {
        self.entries.iter().any(|e| e.kinematics.is_some())
    }

    /// [`convert`](Self::convert) with forward kinematics: for each kinematics entry,
    /// `fk(k, joints, pose)` gets the entry's index `k` in [`IndexMapConfig::kinematics`], the
    /// native joint values (its `components`, finite) and 9 channels to fill: position (m), then
    /// the 6D rotation.
    pub fn convert_with<'a, E: fmt::Display>(
        &self,
        get: impl Fn(&str) -> Option<&'a [f64]>,
        mut fk: impl FnMut(usize, &[f64], &mut [f64]) -> Result<(), E>,
        out: &mut [f64],
    ) -> Result<(), ConvertError> {
        check_width(out.len(), self.local_dim())?;
        for e in &self.entries {
            let err = |kind| ConvertError {
                field: e.field.clone(),
                kind,
            };
            let values = get(&e.field).ok_or_else(|| err(ConvertErrorKind::Missing))?;
            let mut input = [0.0f64; 24];
            for (i, &c) in e.components.iter().enumerate() {
                let v = *values.get(c).ok_or_else(|| {
                    err(ConvertErrorKind::TooNarrow {
                        component: c,
                        width: values.len(),
                    })
                })?;
                if !v.is_finite() {
                    return Err(err(ConvertErrorKind::NonFinite {
                        component: c,
                        value: v,
                    }));
                }
                input[i] = v;
            }
            let input = &input[..e.components.len()];
            let dst = &mut out[e.local_start..e.local_start + e.n_slots];
            match (&e.conversion, e.kinematics) {
                (Some(c), _) => forward(c, input, dst).map_err(|r| err(r.into()))?,
                (None, Some(k)) => fk(k, input, dst)
                    .map_err(|m| err(ConvertErrorKind::Kinematics(m.to_string())))?,
                (None, None) => unreachable!("validated: an entry converts or has a chain"),
            }
        }
        Ok(())
    }

    /// C⁻¹: the slot representation → native values (rotations re-orthonormalised by
    /// Gram–Schmidt, quaternions canonical with w ≥ 0).
    pub fn invert(&self, local: &[f64]) -> Result<NativeValues, ConvertError> {
        self.invert_where(local, &vec![true; local.len()])
    }

    /// [`invert`](Self::invert) for the entries whose slots are all `valid` (one flag per
    /// local slot); the components of an entry with a masked slot stay `None` (a step whose
    /// gripper was not recorded gives a pose and no gripper, never a made-up value).
    pub fn invert_where(
        &self,
        local: &[f64],
        valid: &[bool],
    ) -> Result<NativeValues, ConvertError> {
        check_width(local.len(), self.local_dim())?;
        check_width(valid.len(), self.local_dim())?;
        let mut out = NativeValues::new();
        for e in &self.entries {
            let span = e.local_start..e.local_start + e.n_slots;
            let width = e.components.iter().max().map_or(0, |m| m + 1);
            let field = out.entry(e.field.clone()).or_default();
            if field.len() < width {
                field.resize(width, None);
            }
            // A pose cannot be turned back into joints without inverse kinematics.
            let Some(conversion) = &e.conversion else {
                continue;
            };
            if !valid[span.clone()].iter().all(|&v| v) {
                continue;
            }
            let mut native = [0.0f64; 24];
            let n = e.components.len();
            inverse(conversion, &local[span], &mut native[..n]).map_err(|r| ConvertError {
                field: e.field.clone(),
                kind: r.into(),
            })?;
            for (i, &c) in e.components.iter().enumerate() {
                field[c] = Some(native[i]);
            }
        }
        Ok(out)
    }

    /// Scatter: the (normalised) slot representation → 80 slots; unmapped slots are 0.
    /// Returns the validity mask.
    pub fn scatter(&self, local: &[f64], out: &mut [f32; ACTION_DIM]) -> SlotMask {
        out.fill(0.0);
        for (&slot, &v) in self.slots.iter().zip(local) {
            out[slot] = v as f32;
        }
        self.mask
    }

    /// Gather: 80 slots → the slot representation (the inverse of [`Mapping::scatter`]).
    pub fn gather(&self, u: &[f32; ACTION_DIM], out: &mut [f64]) -> Result<(), ConvertError> {
        check_width(out.len(), self.local_dim())?;
        for (o, &slot) in out.iter_mut().zip(&self.slots) {
            *o = f64::from(u[slot]);
        }
        Ok(())
    }
}

fn check_width(got: usize, expected: usize) -> Result<(), ConvertError> {
    if got == expected {
        Ok(())
    } else {
        Err(ConvertError {
            field: "<local vector>".into(),
            kind: ConvertErrorKind::LocalWidth { expected, got },
        })
    }
}

fn rotation_in(conv: &Conversion, x: &[f64]) -> Result<Mat3, RotationError> {
    match conv {
        Conversion::Quaternion { order } => {
            rotation::quat_to_matrix([x[0], x[1], x[2], x[3]], *order)
        }
        Conversion::Euler { convention } => {
            rotation::euler_to_matrix([x[0], x[1], x[2]], *convention)
        }
        Conversion::AxisAngle => rotation::axis_angle_to_matrix([x[0], x[1], x[2]]),
        Conversion::Matrix { layout } => {
            let mut m = [[0.0; 3]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    m[r][c] = match layout {
                        MatrixLayout::RowMajor => x[3 * r + c],
                        MatrixLayout::ColumnMajor => x[3 * c + r],
                    };
                }
            }
            // Re-orthonormalise through 6D so a slightly non-orthogonal input still maps to a
            // proper rotation.
            rotation::rot6_to_matrix(rotation::matrix_to_rot6(&m))
        }
        Conversion::Rot6 => rotation::rot6_to_matrix([x[0], x[1], x[2], x[3], x[4], x[5]]),
        Conversion::Linear { .. } | Conversion::Gripper { .. } => {
            unreachable!("validated: per-component conversions never reach rotation_in")
        }
    }
}

fn forward(conv: &Conversion, x: &[f64], out: &mut [f64]) -> Result<(), RotationError> {
    match conv {
        Conversion::Linear { scale, offset } => {
            for (o, v) in out.iter_mut().zip(x) {
                *o = scale * v + offset;
            }
        }
        Conversion::Gripper { flip, min, max } => {
            let c = (x[0] - min) / (max - min);
            out[0] = if *flip { 1.0 - c } else { c };
        }
        Conversion::Rot6 => out.copy_from_slice(&rotation::matrix_to_rot6(&rotation_in(conv, x)?)),
        rot => out.copy_from_slice(&rotation::matrix_to_rot6(&rotation_in(rot, x)?)),
    }
    Ok(())
}

fn inverse(conv: &Conversion, y: &[f64], out: &mut [f64]) -> Result<(), RotationError> {
    match conv {
        Conversion::Linear { scale, offset } => {
            for (o, v) in out.iter_mut().zip(y) {
                *o = (v - offset) / scale;
            }
        }
        Conversion::Gripper { flip, min, max } => {
            let c = if *flip { 1.0 - y[0] } else { y[0] };
            out[0] = min + c * (max - min);
        }
        rot => {
            let m = rotation::rot6_to_matrix([y[0], y[1], y[2], y[3], y[4], y[5]])?;
            match rot {
                Conversion::Quaternion { order } => {
                    out.copy_from_slice(&rotation::matrix_to_quat(&m, *order))
                }
                Conversion::Euler { convention } => {
                    out.copy_from_slice(&rotation::matrix_to_euler(&m, *convention))
                }
                Conversion::AxisAngle => out.copy_from_slice(&rotation::matrix_to_axis_angle(&m)),
                Conversion::Matrix { layout } => {
                    for r in 0..3 {
                        for c in 0..3 {
                            let i = match layout {
                                MatrixLayout::RowMajor => 3 * r + c,
                                MatrixLayout::ColumnMajor => 3 * c + r,
                            };
                            out[i] = m[r][c];
                        }
                    }
                }
                _ => out.copy_from_slice(&rotation::matrix_to_rot6(&m)),
            }
        }
    }
    Ok(())
}

/// A validated index map: the action and state mappings of one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexMap {
    config: IndexMapConfig,
    action: Mapping,
    state: Mapping,
}

impl IndexMap {
    /// The declaration it was built from.
    pub fn config(&self) -> &IndexMapConfig {
        &self.config
    }
    /// The map's id.
    pub fn id(&self) -> &str {
        &self.config.id
    }
    /// The frame tag of its poses.
    pub fn frame(&self) -> &str {
        &self.config.frame
    }
    /// The action mapping.
    pub fn action(&self) -> &Mapping {
        &self.action
    }
    /// The state mapping.
    pub fn state(&self) -> &Mapping {
        &self.state
    }
}

impl IndexMapConfig {
    /// Parses a TOML declaration (unknown keys are errors).
    pub fn from_toml_str(text: &str) -> Result<IndexMapConfig, IndexMapError> {
        toml::from_str(text).map_err(|e| IndexMapError {
            id: "<unparsed>".into(),
            kind: IndexMapErrorKind::Parse(e.to_string()),
        })
    }

    /// A map with no mapped slot (egocentric: action and state fully masked).
    pub fn fully_masked(id: &str, frame: &str) -> IndexMapConfig {
        IndexMapConfig {
            id: id.into(),
            frame: frame.into(),
            description: "no robot action or state: fully masked".into(),
            reserved: vec![],
            action: vec![],
            state: vec![],
            kinematics: vec![],
        }
    }

    /// Validates the declaration and builds the runtime map.
    pub fn build(&self) -> Result<IndexMap, IndexMapError> {
        let err = |kind| IndexMapError {
            id: self.id.clone(),
            kind,
        };
        if self.id.trim().is_empty() || self.frame.trim().is_empty() {
            return Err(err(IndexMapErrorKind::MissingIdentity));
        }
        let mut declared = [false; RESERVED_LEN];
        for r in &self.reserved {
            if r.slot >= RESERVED_LEN {
                return Err(err(IndexMapErrorKind::Reserved {
                    slot: r.slot,
                    problem: "is outside 0..12",
                }));
            }
            if declared[r.slot] {
                return Err(err(IndexMapErrorKind::Reserved {
                    slot: r.slot,
                    problem: "is declared twice",
                }));
            }
            if r.name.trim().is_empty() {
                return Err(err(IndexMapErrorKind::Reserved {
                    slot: r.slot,
                    problem: "needs a name",
                }));
            }
            declared[r.slot] = true;
        }
        let action = build_mapping(Stream::Action, &self.action, &self.kinematics, &declared)
            .map_err(err)?;
        let state =
            build_mapping(Stream::State, &self.state, &self.kinematics, &declared).map_err(err)?;
        Ok(IndexMap {
            config: self.clone(),
            action,
            state,
        })
    }
}

fn build_mapping(
    stream: Stream,
    configs: &[SlotMappingConfig],
    kinematics: &[KinematicsConfig],
    reserved_declared: &[bool; RESERVED_LEN],
) -> Result<Mapping, IndexMapErrorKind> {
    let mut claims = Claims {
        owner: [None; ACTION_DIM],
        mask: SlotMask::EMPTY,
        slots: Vec::new(),
    };
    let mut entries = Vec::with_capacity(configs.len());
    for m in configs {
        entries.push(slot_entry(stream, m, reserved_declared, &mut claims)?);
    }
    for (k, kc) in kinematics.iter().enumerate() {
        if kc.stream == stream {
            entries.push(kinematics_entry(stream, k, kc, &mut claims)?);
        }
    }
    Ok(Mapping {
        entries,
        slots: claims.slots,
        mask: claims.mask,
    })
}

/// The slots of one stream claimed so far: each slot's field, the mask, the slots in order.
struct Claims<'a> {
    owner: [Option<&'a str>; ACTION_DIM],
    mask: SlotMask,
    slots: Vec<usize>,
}

impl<'a> Claims<'a> {
    /// Gives slot `s` to `field`; a slot already given is a conflict.
    fn claim(&mut self, stream: Stream, s: usize, field: &'a str) -> Result<(), IndexMapErrorKind> {
        if let Some(first) = self.owner[s] {
            return Err(IndexMapErrorKind::SlotConflict {
                stream,
                slot: s,
                first: first.to_string(),
                second: field.to_string(),
            });
        }
        self.owner[s] = Some(field);
        self.mask.set(s);
        self.slots.push(s);
        Ok(())
    }
}

/// The entry of one `[[action]]` / `[[state]]` mapping, checked (conversion allowed for the
/// target, component count, invertibility, offset, reserved slots, names), its slots claimed.
fn slot_entry<'a>(
    stream: Stream,
    m: &'a SlotMappingConfig,
    reserved_declared: &[bool; RESERVED_LEN],
    claims: &mut Claims<'a>,
) -> Result<Entry, IndexMapErrorKind> {
    let target = m.to;
    let conv_name = m.convert.name();
    let not_allowed = || IndexMapErrorKind::ConversionNotAllowed {
        stream,
        field: m.field.clone(),
        conversion: conv_name,
        target: target.to_string(),
    };
    let per_component = matches!(
        m.convert,
        Conversion::Linear { .. } | Conversion::Gripper { .. }
    );
    match (target.part, &m.convert) {
        (Part::Rotation, c) if c.rotation_inputs().is_some() => {}
        (Part::Rotation, _) => return Err(not_allowed()),
        (Part::Gripper, Conversion::Linear { .. } | Conversion::Gripper { .. }) => {}
        (_, Conversion::Linear { .. }) => {}
        _ => return Err(not_allowed()),
    }
    let (n_inputs, n_slots) = match target.part {
        Part::Position => (3, 3),
        Part::Gripper => (1, 1),
        Part::Rotation => (m.convert.rotation_inputs().unwrap_or(0), 6),
        Part::Hand | Part::Reserved => {
            let n = m.components.as_ref().map(Vec::len).ok_or_else(|| {
                IndexMapErrorKind::ComponentCount {
                    stream,
                    field: m.field.clone(),
                    target: target.to_string(),
                    conversion: conv_name,
                    expected: 1,
                    got: 0,
                }
            })?;
            (n, n)
        }
    };
    let components = m
        .components
        .clone()
        .unwrap_or_else(|| (0..n_inputs).collect());
    if components.len() != n_inputs || components.is_empty() {
        return Err(IndexMapErrorKind::ComponentCount {
            stream,
            field: m.field.clone(),
            target: target.to_string(),
            conversion: conv_name,
            expected: n_inputs.max(1),
            got: components.len(),
        });
    }
    let mut seen = std::collections::BTreeSet::new();
    for &c in &components {
        if !seen.insert(c) {
            return Err(IndexMapErrorKind::RepeatedComponent {
                stream,
                field: m.field.clone(),
                component: c,
            });
        }
    }
    match &m.convert {
        Conversion::Linear { scale, offset }
            if !(scale.is_finite() && offset.is_finite() && *scale != 0.0) =>
        {
            return Err(IndexMapErrorKind::NotInvertible {
                stream,
                field: m.field.clone(),
            });
        }
        Conversion::Gripper { min, max, .. }
            if !(min.is_finite() && max.is_finite() && min < max) =>
        {
            return Err(IndexMapErrorKind::NotInvertible {
                stream,
                field: m.field.clone(),
            });
        }
        _ => {}
    }
    let capacity = target.part.slot_count();
    if matches!(target.part, Part::Hand | Part::Reserved) {
        if m.offset + n_slots > capacity {
            return Err(IndexMapErrorKind::OutOfBlock {
                stream,
                field: m.field.clone(),
                target: target.to_string(),
                offset: m.offset,
                len: n_slots,
                capacity,
            });
        }
    } else if m.offset != 0 {
        return Err(IndexMapErrorKind::UnexpectedOffset {
            stream,
            field: m.field.clone(),
        });
    }
    let first_slot = part_start(target.block, target.part) + m.offset;
    for s in first_slot..first_slot + n_slots {
        if target.part == Part::Reserved && !reserved_declared[m.offset + (s - first_slot)] {
            return Err(IndexMapErrorKind::Reserved {
                slot: m.offset + (s - first_slot),
                problem: "is written but not declared in [[reserved]]",
            });
        }
        claims.claim(stream, s, &m.field)?;
    }
    debug_assert!(per_component || n_slots == 6);
    if let Some(names) = &m.names
        && names.len() != components.len()
    {
        return Err(IndexMapErrorKind::NameCount {
            stream,
            field: m.field.clone(),
            names: names.len(),
            components: components.len(),
        });
    }
    Ok(Entry {
        field: m.field.clone(),
        names: m.names.clone(),
        components,
        first_slot,
        n_slots,
        local_start: claims.slots.len() - n_slots,
        conversion: Some(m.convert.clone()),
        kinematics: None,
    })
}

/// The entry of kinematics declaration `k` (its joints, offsets, signs and URDF checked), the
/// 9 slots of its block's position and rotation claimed.
fn kinematics_entry<'a>(
    stream: Stream,
    k: usize,
    kc: &'a KinematicsConfig,
    claims: &mut Claims<'a>,
) -> Result<Entry, IndexMapErrorKind> {
    let bad = |problem: String| IndexMapErrorKind::Kinematics {
        stream,
        field: kc.field.clone(),
        problem,
    };
    let n = kc.joints.len();
    if n == 0 || n > 24 {
        return Err(bad(format!("needs 1 to 24 joints, got {n}")));
    }
    if kc.components.len() != n {
        return Err(bad(format!(
            "{} components for {n} joints",
            kc.components.len()
        )));
    }
    let mut seen = std::collections::BTreeSet::new();
    for &c in &kc.components {
        if !seen.insert(c) {
            return Err(IndexMapErrorKind::RepeatedComponent {
                stream,
                field: kc.field.clone(),
                component: c,
            });
        }
    }
    let mut names_seen = std::collections::BTreeSet::new();
    for j in &kc.joints {
        if !names_seen.insert(j.as_str()) {
            return Err(bad(format!("joint '{j}' listed twice")));
        }
    }
    if let Some(names) = &kc.names
        && names.len() != n
    {
        return Err(IndexMapErrorKind::NameCount {
            stream,
            field: kc.field.clone(),
            names: names.len(),
            components: n,
        });
    }
    if let Some(o) = &kc.offset {
        if o.len() != n {
            return Err(bad(format!("{} offsets for {n} joints", o.len())));
        }
        if let Some(v) = o.iter().find(|v| !v.is_finite()) {
            return Err(bad(format!("offset {v} is not finite")));
        }
    }
    if let Some(sg) = &kc.sign {
        if sg.len() != n {
            return Err(bad(format!("{} signs for {n} joints", sg.len())));
        }
        if let Some(v) = sg.iter().find(|v| **v != 1.0 && **v != -1.0) {
            return Err(bad(format!("sign {v} is neither 1 nor -1")));
        }
    }
    for (what, v) in [
        ("urdf", &kc.urdf),
        ("base_link", &kc.base_link),
        ("tip_link", &kc.tip_link),
    ] {
        if v.trim().is_empty() {
            return Err(bad(format!("'{what}' must be non-empty")));
        }
    }
    // Position and rotation of the block are contiguous: 3 + 6 slots.
    let first_slot = part_start(kc.to.block(), Part::Position);
    debug_assert_eq!(part_start(kc.to.block(), Part::Rotation), first_slot + 3);
    let n_slots = Part::Position.slot_count() + Part::Rotation.slot_count();
    for s in first_slot..first_slot + n_slots {
        claims.claim(stream, s, &kc.field)?;
    }
    Ok(Entry {
        field: kc.field.clone(),
        names: kc.names.clone(),
        components: kc.components.clone(),
        first_slot,
        n_slots,
        local_start: claims.slots.len() - n_slots,
        conversion: None,
        kinematics: Some(k),
    })
}

impl Mapping {
    /// The first slot each entry writes, with its field name (for reports and the card).
    pub fn entries(&self) -> impl Iterator<Item = (&str, usize, usize)> {
        self.entries
            .iter()
            .map(|e| (e.field.as_str(), e.first_slot, e.n_slots))
    }
}

// ---- the catalog of the maps a manifest uses ------------------------------------------------

/// The sidecar beside `episodes.parquet` that records every index map its rows name by
/// `index_map_id`, so later stages (the shard index, `wamdata predict`) can invert a map without
/// the `sources.toml` it came from.
pub const INDEX_MAPS_FILE: &str = "index_maps.json";

/// Format tag of [`INDEX_MAPS_FILE`].
pub const INDEX_MAPS_FORMAT: &str = "wamdata.index_maps";

/// The declarations of the index maps a manifest uses, by id.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexMapCatalog {
    /// [`INDEX_MAPS_FORMAT`].
    pub format: String,
    /// Map id → its declaration.
    pub maps: BTreeMap<String, IndexMapConfig>,
}

impl IndexMapCatalog {
    /// An empty catalog.
    pub fn new() -> IndexMapCatalog {
        IndexMapCatalog {
            format: INDEX_MAPS_FORMAT.into(),
            maps: BTreeMap::new(),
        }
    }

    /// Records `config` under its id. A different declaration under an id already recorded is
    /// refused (the episode table names maps by id, so an id must mean one map).
    pub fn insert(&mut self, config: &IndexMapConfig) -> Result<(), CatalogError> {
        match self.maps.get(&config.id) {
            Some(c) if c == config => Ok(()),
            Some(_) => Err(CatalogError {
                file: INDEX_MAPS_FILE.into(),
                kind: CatalogErrorKind::Conflict {
                    id: config.id.clone(),
                },
            }),
            None => {
                self.maps.insert(config.id.clone(), config.clone());
                Ok(())
            }
        }
    }

    /// Pretty JSON with a trailing newline.
    pub fn to_json_bytes(&self) -> Vec<u8> {
        let mut b = serde_json::to_vec_pretty(self).unwrap_or_default();
        b.push(b'\n');
        b
    }

    /// Parses [`INDEX_MAPS_FILE`]; `file` names it in errors. Every map must validate.
    pub fn from_json_bytes(bytes: &[u8], file: &str) -> Result<IndexMapCatalog, CatalogError> {
        let fail = |kind| CatalogError {
            file: file.to_string(),
            kind,
        };
        let c: IndexMapCatalog =
            serde_json::from_slice(bytes).map_err(|e| fail(CatalogErrorKind::Parse(e)))?;
        if c.format != INDEX_MAPS_FORMAT {
            return Err(fail(CatalogErrorKind::Format(c.format)));
        }
        for (id, m) in &c.maps {
            if *id != m.id {
                return Err(fail(CatalogErrorKind::IdMismatch {
                    key: id.clone(),
                    id: m.id.clone(),
                }));
            }
            m.build()
                .map_err(|e| fail(CatalogErrorKind::Map(Box::new(e))))?;
        }
        Ok(c)
    }
}

/// An index-map catalog ([`INDEX_MAPS_FILE`]) that cannot be read or extended.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {kind}")]
pub struct CatalogError {
    /// The catalog file.
    pub file: String,
    /// What is wrong.
    pub kind: CatalogErrorKind,
}

/// What is wrong with an index-map catalog.
#[derive(Debug, thiserror::Error)]
pub enum CatalogErrorKind {
    /// The JSON does not parse or has unknown keys.
    #[error("{0}")]
    Parse(serde_json::Error),
    /// Another format tag.
    #[error("format '{0}' is not {INDEX_MAPS_FORMAT}")]
    Format(String),
    /// A map is recorded under a key other than its id.
    #[error("map '{key}' declares the id '{id}'")]
    IdMismatch {
        /// The key it is recorded under.
        key: String,
        /// The id it declares.
        id: String,
    },
    /// A recorded map does not validate.
    #[error("{0}")]
    Map(Box<IndexMapError>),
    /// Two different maps under one id (the episode table names maps by id, so an id must mean
    /// one map).
    #[error("two different index maps are declared with the id '{id}'")]
    Conflict {
        /// The id.
        id: String,
    },
}

#[cfg(test)]
mod catalog_tests {
    use super::*;

    const MAP: &str = r#"
id = "lab.arm.v1"
frame = "base"
[[action]]
field = "action"
components = [0, 1, 2]
to = "right.position"
[[action]]
field = "quat"
to = "right.rotation"
convert = { kind = "quaternion", order = "wxyz" }
[[action]]
field = "grip"
to = "right.gripper"
convert = { kind = "gripper", min = 0.0, max = 0.08, flip = true }
"#;

    #[test]
    fn a_catalog_round_trips_through_json_and_refuses_a_second_meaning_of_an_id() {
        let m = IndexMapConfig::from_toml_str(MAP).unwrap();
        let mut c = IndexMapCatalog::new();
        c.insert(&m).unwrap();
        c.insert(&m).unwrap();
        let back = IndexMapCatalog::from_json_bytes(&c.to_json_bytes(), "x.json").unwrap();
        assert_eq!(back, c);
        assert_eq!(
            back.maps["lab.arm.v1"].build().unwrap().action().mask(),
            m.build().unwrap().action().mask()
        );
        let mut other = m.clone();
        other.frame = "world".into();
        let e = c.insert(&other).unwrap_err();
        assert!(e.to_string().contains("lab.arm.v1"), "{e}");
        let bad = String::from_utf8(c.to_json_bytes())
            .unwrap()
            .replace("\"right.gripper\"", "\"right.nowhere\"");
        let e = IndexMapCatalog::from_json_bytes(bad.as_bytes(), "x.json").unwrap_err();
        assert!(e.to_string().contains("x.json"), "{e}");
    }
}
