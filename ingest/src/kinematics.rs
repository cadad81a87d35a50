//! Forward kinematics of joint-space arms (SPEC §3): a URDF chain `base_link` → `tip_link`
//! turns a joint vector into the end-effector position (m) and 6D rotation in the URDF base
//! frame, which fill an arm block's position and rotation slots. Declared per arm and stream
//! by a `[[kinematics]]` entry of the index map
//! ([`wamdata_manifests::index_map::KinematicsConfig`]).
//!
//! The URDF is parsed by `urdf-rs` and built into a kinematic tree by `k` (OpenRR); the serial
//! chain from the base link to the tip link is then taken out of the tree once as a flat list
//! of joint origins and axes (consecutive fixed joints folded into one transform), which is what
//! runs per frame: `T = Π origin_i · motion_i(q_i)`. Measured on the 6-joint SO-101 chain
//! (`cargo bench -p wamdata-ingest --bench kinematics`, one core of a shared 2-core machine):
//! 4.9 M poses/s, 5.1 M/s for the whole per-frame path (degrees, limit check, 6D), against
//! 3.4 M/s for `k`'s own tree update; `k` also keeps the joint positions inside its locked
//! nodes (one evaluation at a time per tree), where the flat chain is immutable and shared by
//! every reader thread.
//!
//! Checked when the chain is built, each an error naming the file and the joint or link: a
//! URDF that does not parse, a base or tip link it does not have, a tip not below the base,
//! joint types the chain cannot evaluate (floating, planar, mimic joints on the chain, a zero
//! axis), and the declared joint names against the chain's movable joints, in order. Per frame,
//! a joint beyond its URDF limits by more than [`LIMIT_MARGIN`] of its range is an error that
//! says so (the usual cause: degrees declared as `rad`, or a wrong offset or sign).
//!
//! The way back, a pose to joints (for `wamdata predict --ik`), is [`ik`]: damped least
//! squares on the same chain with `k`'s Jacobian, every solution with its residuals.

pub mod ik;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use k::nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use wamdata_manifests::index_map::{IndexMapConfig, KinematicsConfig};
use wamdata_manifests::rotation::{Mat3, matrix_to_rot6};

/// How far past a URDF joint limit a value may lie, as a fraction of the joint's range, before
/// [`ArmKinematics::evaluate`] refuses it (calibration slack; a degree value read as radians
/// lies far beyond).
pub const LIMIT_MARGIN: f64 = 0.05;

/// A chain that cannot be built or a joint vector that cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("URDF '{file}': {kind}")]
pub struct KinematicsError {
    /// The URDF file.
    pub file: String,
    /// What is wrong.
    pub kind: KinematicsErrorKind,
}

/// A failure of the forward-kinematics callback of an index map ([`MapKinematics::fk`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FkError {
    /// The chain refused the joint vector.
    #[error(transparent)]
    Chain(#[from] KinematicsError),
    /// The map names a kinematics entry that was not built.
    #[error("no kinematics entry {0}")]
    NoEntry(usize),
    /// The map has kinematics entries but the source built none for it.
    #[error("the index map has no kinematics")]
    NoKinematics,
}

/// What is wrong with a chain or a joint vector.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsErrorKind {
    /// The file cannot be read.
    #[error("cannot read: {0}")]
    Read(String),
    /// The file is not a URDF `urdf-rs` can parse.
    #[error("does not parse as URDF: {0}")]
    Parse(String),
    /// A link the config names is not in the URDF.
    #[error("has no link '{link}' (the {role}); its links: {known}")]
    NoSuchLink {
        /// The link.
        link: String,
        /// `base_link` or `tip_link`.
        role: &'static str,
        /// The URDF's links, comma-separated.
        known: String,
    },
    /// The tip link does not hang below the base link.
    #[error("tip link '{tip}' is not below base link '{base}' (the tip's ancestors: {ancestors})")]
    TipNotBelowBase {
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
        /// The links from the tip up to the tree's root.
        ancestors: String,
    },
    /// A joint of the URDF that the chain cannot evaluate.
    #[error("joint '{joint}': {problem}")]
    BadJoint {
        /// The joint.
        joint: String,
        /// What is wrong.
        problem: String,
    },
    /// A declared joint name that the URDF does not have at all.
    #[error("has no joint '{joint}' (the chain's movable joints: {chain})")]
    NoSuchJoint {
        /// The declared name.
        joint: String,
        /// The chain's movable joints, base to tip.
        chain: String,
    },
    /// A declared joint that exists but is not a movable joint of the chain.
    #[error("joint '{joint}' is not a movable joint of the chain {base} → {tip} ({chain})")]
    JointNotOnChain {
        /// The declared name.
        joint: String,
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
        /// The chain's movable joints, base to tip.
        chain: String,
    },
    /// The declared joints are the chain's, but not all of them or not in chain order.
    #[error("joints {declared} do not match the chain's movable joints {chain}, base to tip")]
    JointOrder {
        /// The declared names.
        declared: String,
        /// The chain's movable joints.
        chain: String,
    },
    /// A joint vector of the wrong length.
    #[error("{got} joint values for a chain of {expected} movable joints")]
    Dof {
        /// Movable joints of the chain.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// An inverse-kinematics target that is no pose (non-finite, or a degenerate 6D rotation).
    #[error("inverse kinematics target: {0}")]
    BadTarget(String),
    /// A joint value outside the URDF limits (beyond [`LIMIT_MARGIN`]).
    #[error(
        "joint '{joint}' at {value:.4} {unit} (native {native}) is outside its URDF limits \
         [{lower:.4}, {upper:.4}] {unit}: check 'units' (deg or rad), 'offset' and 'sign'"
    )]
    OutOfLimits {
        /// The joint.
        joint: String,
        /// Its value in URDF units after unit, sign and offset.
        value: f64,
        /// The native value.
        native: f64,
        /// `rad` or `m`.
        unit: &'static str,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
}

/// What a movable joint of a chain does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Revolute or continuous: an angle in radians about the axis.
    Revolute,
    /// Prismatic: a length in metres along the axis.
    Prismatic,
}

/// A movable joint of a [`Chain`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// The URDF name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// `(lower, upper)` from the URDF; `None` for a continuous joint or one without limits.
    pub limits: Option<(f64, f64)>,
}

#[derive(Debug, Clone, PartialEq)]
enum Motion {
    Revolute(Unit<Vector3<f64>>),
    Prismatic(Unit<Vector3<f64>>),
}

/// One movable joint of the flat chain: the fixed transform before it (its origin, with any
/// fixed joints before it folded in) and its motion.
#[derive(Debug, Clone, PartialEq)]
struct Step {
    origin: Isometry3<f64>,
    motion: Motion,
}

/// An end-effector pose in the chain's base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position (m).
    pub position: [f64; 3],
    /// Rotation matrix, `rotation[r][c]`.
    pub rotation: Mat3,
}

impl Pose {
    /// Position then the 6D rotation (first two columns, column-major): the 9 slot channels.
    pub fn to_slots(&self) -> [f64; 9] {
        let r = matrix_to_rot6(&self.rotation);
        let p = self.position;
        [p[0], p[1], p[2], r[0], r[1], r[2], r[3], r[4], r[5]]
    }
}

/// A serial chain `base_link` → `tip_link` of a URDF, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    file: String,
    base_link: String,
    tip_link: String,
    joints: Vec<ChainJoint>,
    steps: Vec<Step>,
    /// Fixed joints after the last movable one (the tool frame).
    tail: Isometry3<f64>,
}

fn join<S: AsRef<str>>(names: impl IntoIterator<Item = S>) -> String {
    let v: Vec<String> = names.into_iter().map(|s| s.as_ref().to_string()).collect();
    if v.is_empty() {
        "(none)".into()
    } else {
        v.join(", ")
    }
}

impl Chain {
    /// Reads and builds the chain of the URDF file at `path`.
    pub fn from_urdf_file(
        path: &Path,
        base_link: &str,
        tip_link: &str,
    ) -> Result<Chain, KinematicsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| KinematicsError {
            file: file.clone(),
            kind: KinematicsErrorKind::Read(e.to_string()),
        })?;
        Chain::from_urdf_str(&text, &file, base_link, tip_link)
    }

    /// Builds the chain from URDF text; `file` names it in errors.
    pub fn from_urdf_str(
        text: &str,
        file: &str,
        base_link: &str,
        tip_link: &str,
    ) -> Result<Chain, KinematicsError> {
        let err = |kind| KinematicsError {
            file: file.to_string(),
            kind,
        };
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| err(KinematicsErrorKind::Parse(e.to_string())))?;
        let links = join(robot.links.iter().map(|l| l.name.as_str()));
        for (link, role) in [(base_link, "base_link"), (tip_link, "tip_link")] {
            if !robot.links.iter().any(|l| l.name == link) {
                return Err(err(KinematicsErrorKind::NoSuchLink {
                    link: link.to_string(),
                    role,
                    known: links.clone(),
                }));
            }
        }
        // Walk up from the tip through the URDF's own parent links (child link → joint); `k`
        // is used for the joint transforms below, this walk only finds the chain.
        let by_child: HashMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let mut chain_joints: Vec<&urdf_rs::Joint> = Vec::new();
        let mut ancestors = vec![tip_link.to_string()];
        let mut at = tip_link;
        while at != base_link {
            let Some(j) = by_child.get(at) else {
                return Err(err(KinematicsErrorKind::TipNotBelowBase {
                    base: base_link.into(),
                    tip: tip_link.into(),
                    ancestors: join(&ancestors),
                }));
            };
            if chain_joints.len() > robot.joints.len() {
                return Err(err(KinematicsErrorKind::BadJoint {
                    joint: j.name.clone(),
                    problem: "the URDF's links form a cycle".into(),
                }));
            }
            chain_joints.push(j);
            at = j.parent.link.as_str();
            ancestors.push(at.to_string());
        }
        chain_joints.reverse();
        for j in &chain_joints {
            let bad = |problem: &str| {
                err(KinematicsErrorKind::BadJoint {
                    joint: j.name.clone(),
                    problem: problem.into(),
                })
            };
            match j.joint_type {
                urdf_rs::JointType::Fixed => continue,
                urdf_rs::JointType::Revolute
                | urdf_rs::JointType::Continuous
                | urdf_rs::JointType::Prismatic => {}
                _ => {
                    return Err(bad(
                        "only revolute, continuous, prismatic and fixed joints can be on the chain",
                    ));
                }
            }
            if j.mimic.is_some() {
                return Err(bad("a mimic joint on the chain is not supported"));
            }
            let a = *j.axis.xyz;
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if !(norm.is_finite() && norm > 1e-9) {
                return Err(bad("its axis is zero or not finite"));
            }
        }
        for j in &chain_joints {
            let finite = j
                .origin
                .xyz
                .iter()
                .chain(j.origin.rpy.iter())
                .all(|v| v.is_finite());
            if !finite {
                return Err(err(KinematicsErrorKind::BadJoint {
                    joint: j.name.clone(),
                    problem: "its origin is not finite".into(),
                }));
            }
        }
        // `k` turns each URDF joint into its origin isometry, axis and limits (the URDF rpy
        // convention, axes normalised). Converted joint by joint: `k`'s whole-robot conversion
        // panics on a mimic joint whose target is missing.
        let mut joints = Vec::new();
        let mut steps = Vec::new();
        let mut pending = Isometry3::<f64>::identity();
        for uj in &chain_joints {
            let kj: k::Joint<f64> = k::Joint::from(*uj);
            let origin = pending * *kj.origin();
            let (motion, kind) = match kj.joint_type {
                k::JointType::Fixed => {
                    pending = origin;
                    continue;
                }
                k::JointType::Rotational { axis } => (Motion::Revolute(axis), JointKind::Revolute),
                k::JointType::Linear { axis } => (Motion::Prismatic(axis), JointKind::Prismatic),
            };
            pending = Isometry3::identity();
            let limits = match uj.joint_type {
                urdf_rs::JointType::Continuous => None,
                _ => kj.limits.map(|r| (r.min, r.max)),
            };
            joints.push(ChainJoint {
                name: uj.name.clone(),
                kind,
                limits,
            });
            steps.push(Step { origin, motion });
        }
        Ok(Chain {
            file: file.to_string(),
            base_link: base_link.to_string(),
            tip_link: tip_link.to_string(),
            joints,
            steps,
            tail: pending,
        })
    }

    /// The URDF file it was read from.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The base link.
    pub fn base_link(&self) -> &str {
        &self.base_link
    }

    /// The tip link.
    pub fn tip_link(&self) -> &str {
        &self.tip_link
    }

    /// The movable joints, base to tip.
    pub fn joints(&self) -> &[ChainJoint] {
        &self.joints
    }

    /// Number of movable joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The tip transform for `q` (URDF units, `q.len()` = [`dof`](Self::dof), unchecked).
    fn transform(&self, q: &[f64]) -> Isometry3<f64> {
        let mut t = Isometry3::<f64>::identity();
        for (s, &v) in self.steps.iter().zip(q) {
            t *= s.origin;
            match &s.motion {
                Motion::Revolute(axis) => t.rotation *= UnitQuaternion::from_axis_angle(axis, v),
                Motion::Prismatic(axis) => t *= Translation3::from(axis.into_inner() * v),
            }
        }
        t * self.tail
    }

    /// The tip pose for joint values `q` in URDF units (rad, m), base to tip; no limit check.
    pub fn pose(&self, q: &[f64]) -> Result<Pose, KinematicsError> {
        if q.len() != self.steps.len() {
            return Err(KinematicsError {
                file: self.file.clone(),
                kind: KinematicsErrorKind::Dof {
                    expected: self.steps.len(),
                    got: q.len(),
                },
            });
        }
        let t = self.transform(q);
        let m = t.rotation.to_rotation_matrix();
        let m = m.matrix();
        let mut rotation = [[0.0; 3]; 3];
        for (r, row) in rotation.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        let p = t.translation.vector;
        Ok(Pose {
            position: [p[0], p[1], p[2]],
            rotation,
        })
    }
}

/// One `[[kinematics]]` entry, built: its chain and the native → URDF joint conversion.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmKinematics {
    chain: Arc<Chain>,
    /// Per joint: `q_urdf = scale · q_native + offset` (scale = sign · unit).
    scale: Vec<f64>,
    offset: Vec<f64>,
}

impl ArmKinematics {
    /// Builds the entry: reads the URDF at `urdf` (the config's path, resolved), takes the
    /// chain and checks `cfg.joints` against its movable joints, in order.
    pub fn new(cfg: &KinematicsConfig, urdf: &Path) -> Result<ArmKinematics, KinematicsError> {
        let chain = Chain::from_urdf_file(urdf, &cfg.base_link, &cfg.tip_link)?;
        ArmKinematics::with_chain(cfg, Arc::new(chain), None)
    }

    /// [`new`](Self::new) on a built chain; `urdf_joints` (all joint names of the URDF, when
    /// known) tells a name missing from the URDF from one that is off the chain.
    fn with_chain(
        cfg: &KinematicsConfig,
        chain: Arc<Chain>,
        urdf_joints: Option<&[String]>,
    ) -> Result<ArmKinematics, KinematicsError> {
        let err = |kind| KinematicsError {
            file: chain.file.clone(),
            kind,
        };
        let names: Vec<&str> = chain.joints.iter().map(|j| j.name.as_str()).collect();
        for j in &cfg.joints {
            if !names.contains(&j.as_str()) {
                let in_urdf = urdf_joints.is_some_and(|all| all.iter().any(|n| n == j));
                return Err(err(if in_urdf {
                    KinematicsErrorKind::JointNotOnChain {
                        joint: j.clone(),
                        base: chain.base_link.clone(),
                        tip: chain.tip_link.clone(),
                        chain: join(&names),
                    }
                } else {
                    KinematicsErrorKind::NoSuchJoint {
                        joint: j.clone(),
                        chain: join(&names),
                    }
                }));
            }
        }
        if cfg
            .joints
            .iter()
            .map(String::as_str)
            .ne(names.iter().copied())
        {
            return Err(err(KinematicsErrorKind::JointOrder {
                declared: join(&cfg.joints),
                chain: join(&names),
            }));
        }
        let unit = cfg.units.to_rad();
        let mut scale = Vec::with_capacity(names.len());
        let mut offset = Vec::with_capacity(names.len());
        for (k, j) in chain.joints.iter().enumerate() {
            let (sign, off) = cfg.joint_affine(k);
            let u = match j.kind {
                JointKind::Revolute => unit,
                JointKind::Prismatic => 1.0,
            };
            scale.push(sign * u);
            offset.push(off);
        }
        Ok(ArmKinematics {
            chain,
            scale,
            offset,
        })
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Native joint values (the entry's components, in order) → URDF joint values.
    pub fn to_urdf(&self, native: &[f64], q: &mut [f64]) {
        for (((o, &n), s), off) in q.iter_mut().zip(native).zip(&self.scale).zip(&self.offset) {
            *o = s * n + off;
        }
    }

    /// URDF joint values → native joint values (the inverse of [`to_urdf`](Self::to_urdf):
    /// `q_native = (q_urdf − offset) / scale`).
    pub fn to_native(&self, q: &[f64], native: &mut [f64]) {
        for (((o, &v), s), off) in native.iter_mut().zip(q).zip(&self.scale).zip(&self.offset) {
            *o = (v - off) / s;
        }
    }

    /// Native joint values → the 9 slot channels (position, 6D rotation) in `out`; a joint
    /// outside its URDF limits by more than [`LIMIT_MARGIN`] of its range is an error.
    pub fn evaluate(&self, native: &[f64], out: &mut [f64]) -> Result<(), KinematicsError> {
        let n = self.chain.dof();
        if native.len() != n || out.len() != 9 {
            return Err(KinematicsError {
                file: self.chain.file.clone(),
                kind: KinematicsErrorKind::Dof {
                    expected: n,
                    got: native.len(),
                },
            });
        }
        let mut q = [0.0f64; 24];
        let q = &mut q[..n];
        self.to_urdf(native, q);
        for ((j, &v), &nv) in self.chain.joints.iter().zip(q.iter()).zip(native) {
            if let Some((lo, hi)) = j.limits {
                let slack = LIMIT_MARGIN * (hi - lo).abs();
                if !(v >= lo - slack && v <= hi + slack) {
                    return Err(KinematicsError {
                        file: self.chain.file.clone(),
                        kind: KinematicsErrorKind::OutOfLimits {
                            joint: j.name.clone(),
                            value: v,
                            native: nv,
                            unit: match j.kind {
                                JointKind::Revolute => "rad",
                                JointKind::Prismatic => "m",
                            },
                            lower: lo,
                            upper: hi,
                        },
                    });
                }
            }
        }
        out.copy_from_slice(&self.chain.pose(q)?.to_slots());
        Ok(())
    }
}

type BuiltChain = (Arc<Chain>, Vec<String>);

/// Every `[[kinematics]]` entry of one index map, built, by its index in the declaration.
#[derive(Debug, Clone, PartialEq)]
pub struct MapKinematics {
    arms: Vec<ArmKinematics>,
}

impl MapKinematics {
    /// Builds every entry of `cfg.kinematics`; relative `urdf` paths are taken relative to
    /// `config_dir` (see [`resolve_urdf_paths`]). Each URDF is parsed once per
    /// `(file, base, tip)`.
    pub fn build(
        cfg: &IndexMapConfig,
        config_dir: &Path,
    ) -> Result<MapKinematics, KinematicsError> {
        // A built chain with all joint names of its URDF, per (file, base, tip).
        let mut chains: BTreeMap<(PathBuf, &str, &str), BuiltChain> = BTreeMap::new();
        let mut arms = Vec::with_capacity(cfg.kinematics.len());
        for kc in &cfg.kinematics {
            let path = resolve(config_dir, &kc.urdf);
            let key = (path.clone(), kc.base_link.as_str(), kc.tip_link.as_str());
            let (chain, all) = match chains.get(&key) {
                Some(c) => c.clone(),
                None => {
                    let file = path.display().to_string();
                    let text = std::fs::read_to_string(&path).map_err(|e| KinematicsError {
                        file: file.clone(),
                        kind: KinematicsErrorKind::Read(e.to_string()),
                    })?;
                    let chain = Chain::from_urdf_str(&text, &file, &kc.base_link, &kc.tip_link)?;
                    // Parsed again for the joint names only (cheap, once per chain).
                    let all = urdf_rs::read_from_string(&text)
                        .map(|r| r.joints.into_iter().map(|j| j.name).collect())
                        .unwrap_or_default();
                    let v = (Arc::new(chain), all);
                    chains.insert(key, v.clone());
                    v
                }
            };
            arms.push(ArmKinematics::with_chain(kc, chain, Some(&all))?);
        }
        Ok(MapKinematics { arms })
    }

    /// The built entries, in declaration order.
    pub fn arms(&self) -> &[ArmKinematics] {
        &self.arms
    }

    /// Evaluates entry `k` (the callback of
    /// [`Mapping::convert_with`](wamdata_manifests::index_map::Mapping::convert_with)).
    pub fn fk(&self, k: usize, native: &[f64], out: &mut [f64]) -> Result<(), FkError> {
        match self.arms.get(k) {
            Some(a) => Ok(a.evaluate(native, out)?),
            None => Err(FkError::NoEntry(k)),
        }
    }
}

fn resolve(config_dir: &Path, urdf: &str) -> PathBuf {
    let p = Path::new(urdf);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        let joined = config_dir.join(p);
        std::path::absolute(&joined).unwrap_or(joined)
    }
}

/// Rewrites every relative `urdf` path of `cfg.kinematics` as `config_dir` joined with it, so
/// the map recorded with the manifest (`index_maps.json`) names files that are found from
/// anywhere, as camera URIs are.
pub fn resolve_urdf_paths(cfg: &mut IndexMapConfig, config_dir: &Path) {
    for kc in &mut cfg.kinematics {
        kc.urdf = resolve(config_dir, &kc.urdf).display().to_string();
    }
}

/// The built kinematics of `map`, or `None` when it declares none (see [`cached`]).
pub fn for_index_map(
    map: &wamdata_manifests::index_map::IndexMap,
) -> Result<Option<Arc<MapKinematics>>, KinematicsError> {
    if map.config().kinematics.is_empty() {
        Ok(None)
    } else {
        cached(map.config()).map(Some)
    }
}

type Cache = Mutex<HashMap<String, Arc<MapKinematics>>>;

/// The built kinematics of an index map whose `urdf` paths are already resolved (ingest builds
/// each map's once, when the source is built, and every episode finds it here).
pub fn cached(cfg: &IndexMapConfig) -> Result<Arc<MapKinematics>, KinematicsError> {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key = serde_json::to_string(&cfg.kinematics).unwrap_or_default();
    let cache = CACHE.get_or_init(Cache::default);
    if let Some(k) = cache.lock().unwrap_or_else(|p| p.into_inner()).get(&key) {
        return Ok(k.clone());
    }
    let built = Arc::new(MapKinematics::build(cfg, Path::new("."))?);
    cache
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .insert(key, built.clone());
    Ok(built)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::index_map::{AngleUnit, ArmSide, Stream};

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/third_party/urdf")
            .join(name)
    }

    const SO101_JOINTS: [&str; 5] = [
        "shoulder_pan",
        "shoulder_lift",
        "elbow_flex",
        "wrist_flex",
        "wrist_roll",
    ];

    fn so101(units: AngleUnit) -> KinematicsConfig {
        KinematicsConfig {
            stream: Stream::State,
            field: "observation.state".into(),
            components: vec![0, 1, 2, 3, 4],
            joints: SO101_JOINTS.iter().map(|s| s.to_string()).collect(),
            names: None,
            urdf: fixture("so101_new_calib.urdf").display().to_string(),
            base_link: "base_link".into(),
            tip_link: "gripper_frame_link".into(),
            units,
            offset: None,
            sign: None,
            to: ArmSide::Right,
        }
    }

    fn build(cfg: &KinematicsConfig) -> Result<ArmKinematics, KinematicsError> {
        let map = IndexMapConfig {
            kinematics: vec![cfg.clone()],
            ..IndexMapConfig::fully_masked("t.v1", "base")
        };
        MapKinematics::build(&map, Path::new("/")).map(|m| m.arms[0].clone())
    }

    #[test]
    fn so101_chain_has_its_five_arm_joints_and_a_tool_frame() {
        let a = build(&so101(AngleUnit::Rad)).unwrap();
        let names: Vec<&str> = a.chain().joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, SO101_JOINTS);
        assert_eq!(
            a.chain().joints()[0].limits,
            Some((-1.91986, 1.91986)),
            "limits from the URDF"
        );
        let mut out = [0.0; 9];
        a.evaluate(&[0.0; 5], &mut out).unwrap();
        // The rotation is orthonormal: its two columns are unit and orthogonal.
        let (c0, c1) = (&out[3..6], &out[6..9]);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        assert!((dot(c0, c0) - 1.0).abs() < 1e-12 && (dot(c1, c1) - 1.0).abs() < 1e-12);
        assert!(dot(c0, c1).abs() < 1e-12);
        assert!(out[..3].iter().all(|v| v.abs() < 0.6), "{out:?}");
    }

    #[test]
    fn degrees_and_radians_give_the_same_pose_and_degrees_read_as_radians_are_refused() {
        let rad = build(&so101(AngleUnit::Rad)).unwrap();
        let deg = build(&so101(AngleUnit::Deg)).unwrap();
        let q_deg = [30.0, -45.0, 60.0, 10.0, -90.0];
        let q_rad = q_deg.map(f64::to_radians);
        let (mut a, mut b) = ([0.0; 9], [0.0; 9]);
        rad.evaluate(&q_rad, &mut a).unwrap();
        deg.evaluate(&q_deg, &mut b).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
        }
        let e = rad.evaluate(&q_deg, &mut a).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e.kind, KinematicsErrorKind::OutOfLimits { ref joint, .. } if joint == "shoulder_pan"),
            "{msg}"
        );
        assert!(
            msg.contains("so101_new_calib.urdf") && msg.contains("units"),
            "{msg}"
        );
    }

    #[test]
    fn sign_and_offset_apply_before_the_chain() {
        let mut cfg = so101(AngleUnit::Deg);
        cfg.sign = Some(vec![-1.0, 1.0, 1.0, 1.0, -1.0]);
        cfg.offset = Some(vec![0.1, 0.0, -0.2, 0.0, 0.3]);
        let a = build(&cfg).unwrap();
        let plain = build(&so101(AngleUnit::Rad)).unwrap();
        let native = [20.0, 10.0, -30.0, 5.0, 40.0];
        let mut q = [0.0; 5];
        a.to_urdf(&native, &mut q);
        let want = [
            -20f64.to_radians() + 0.1,
            10f64.to_radians(),
            -30f64.to_radians() - 0.2,
            5f64.to_radians(),
            -40f64.to_radians() + 0.3,
        ];
        for (x, y) in q.iter().zip(&want) {
            assert!((x - y).abs() < 1e-12);
        }
        let (mut o1, mut o2) = ([0.0; 9], [0.0; 9]);
        a.evaluate(&native, &mut o1).unwrap();
        plain.evaluate(&want, &mut o2).unwrap();
        assert_eq!(o1, o2);
    }

    #[test]
    fn a_joint_missing_from_the_urdf_is_named() {
        let mut cfg = so101(AngleUnit::Rad);
        cfg.joints[2] = "elbow".into();
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::NoSuchJoint { ref joint, .. } if joint == "elbow"),
            "{e}"
        );
        assert!(e.to_string().contains("so101_new_calib.urdf"), "{e}");
    }

    #[test]
    fn a_joint_off_the_chain_or_out_of_order_is_refused() {
        let mut cfg = so101(AngleUnit::Rad);
        cfg.joints[4] = "gripper".into();
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::JointNotOnChain { ref joint, .. } if joint == "gripper"),
            "{e}"
        );
        let mut cfg = so101(AngleUnit::Rad);
        cfg.joints.swap(0, 1);
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::JointOrder { .. }),
            "{e}"
        );
        let mut cfg = so101(AngleUnit::Rad);
        cfg.joints.pop();
        cfg.components.pop();
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::JointOrder { .. }),
            "{e}"
        );
    }

    #[test]
    fn a_tip_not_below_the_base_and_an_unknown_link_are_named() {
        let mut cfg = so101(AngleUnit::Rad);
        cfg.base_link = "gripper_link".into();
        cfg.tip_link = "shoulder_link".into();
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::TipNotBelowBase { .. }),
            "{e}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains("'shoulder_link'") && msg.contains("'gripper_link'"),
            "{msg}"
        );
        // A sibling branch: the jaw is not below the tool frame.
        let mut cfg = so101(AngleUnit::Rad);
        cfg.base_link = "gripper_frame_link".into();
        cfg.tip_link = "moving_jaw_so101_v1_link".into();
        assert!(matches!(
            build(&cfg).unwrap_err().kind,
            KinematicsErrorKind::TipNotBelowBase { .. }
        ));
        let mut cfg = so101(AngleUnit::Rad);
        cfg.tip_link = "tool0".into();
        let e = build(&cfg).unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::NoSuchLink { ref link, role: "tip_link", .. } if link == "tool0"),
            "{e}"
        );
    }

    #[test]
    fn an_unparsable_or_missing_urdf_is_named() {
        let e = Chain::from_urdf_str("<robot name='x'><link", "broken.urdf", "a", "b").unwrap_err();
        assert_eq!(e.file, "broken.urdf");
        assert!(matches!(e.kind, KinematicsErrorKind::Parse(_)), "{e}");
        let e = Chain::from_urdf_str("not xml at all", "plain.urdf", "a", "b").unwrap_err();
        assert!(matches!(e.kind, KinematicsErrorKind::Parse(_)), "{e}");
        let mut cfg = so101(AngleUnit::Rad);
        cfg.urdf = "/nonexistent/arm.urdf".into();
        let e = build(&cfg).unwrap_err();
        assert!(matches!(e.kind, KinematicsErrorKind::Read(_)), "{e}");
        assert_eq!(e.file, "/nonexistent/arm.urdf");
    }

    #[test]
    fn a_floating_joint_or_a_mimic_on_the_chain_is_refused_not_panicked_on() {
        let urdf = r#"<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="j1" type="floating"><parent link="a"/><child link="b"/></joint>
  <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="nope"/></joint>
</robot>"#;
        let e = Chain::from_urdf_str(urdf, "r.urdf", "a", "b").unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::BadJoint { ref joint, .. } if joint == "j1"),
            "{e}"
        );
        let e = Chain::from_urdf_str(urdf, "r.urdf", "b", "c").unwrap_err();
        assert!(
            matches!(e.kind, KinematicsErrorKind::BadJoint { ref joint, .. } if joint == "j2"),
            "{e}"
        );
    }

    #[test]
    fn so100_builds_to_its_gripper_link() {
        let mut cfg = so101(AngleUnit::Rad);
        cfg.urdf = fixture("so100.urdf").display().to_string();
        cfg.base_link = "base".into();
        cfg.tip_link = "gripper".into();
        let a = build(&cfg).unwrap();
        assert_eq!(a.chain().dof(), 5);
        let mut out = [0.0; 9];
        a.evaluate(&[0.0, 1.0, -1.0, 0.0, 0.0], &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
