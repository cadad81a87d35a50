//! `wamdata predict --ckpt RUN --shards SHARDS --window K`: the action chunk the model predicts
//! for the observation of the shard set's window `K` (its first frame, language, state and
//! action mask), by synchronised Euler denoising (SPEC §7), in the shard set's slot units; with
//! the window's recorded chunk and both errors (model and mean-action baseline).
//! `wamdata predict --ckpt RUN --shards SHARDS --eval N`: the same over up to `N` windows of the
//! held-out episodes, pooled. Output is JSON on stdout.
//!
//! The chunk is also converted back to native units through the dataset's inverse index map
//! (SPEC §3): the map the shard index records for the dataset (`index.json` `index_maps`, from
//! the episode manifest's `index_maps.json`), or, with `--sources sources.toml` (the file the data
//! was ingested with; for shard sets written before the index recorded maps), the dataset's own
//! map there (a LeRobot `[[source.dataset]]`'s, keyed by its directory name, or the source's
//! fixed sub-dataset name) or else its source's; built-in maps by preset id, inline maps as
//! declared.
//!
//! For a dataset whose index map fills an arm through forward kinematics (`[[kinematics]]`
//! entries of the action), `kinematics` gives that arm's predicted end-effector chunk as poses
//! (position m, quaternion `[x, y, z, w]`, in the URDF base link's frame) and the window's state
//! pose; with `--ik`, an `ik` block per arm: the joints of every chunk step in the dataset's
//! native units and component order (damped least squares on the URDF chain,
//! `wamdata_ingest::kinematics::ik`; the window's state pose solved first from deterministic
//! seeds, then each step from the last converged one), with the position and rotation residual
//! of every step, their maxima, and converged flags (tolerances 1e-4 m, 1e-3 rad). A step that
//! does not converge keeps its joints and residuals, flagged `converged: false`. The URDF is the
//! path the index map records (made absolute at ingest, against the `sources.toml`); with
//! `--sources` a relative path is taken against that file's directory.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use wamdata_ingest::config::{IndexMapRef, SourceConfig, SourcesFile};
use wamdata_ingest::kinematics::ik::{ChunkIk, IkOptions, IkSolution, IkSolver};
use wamdata_ingest::kinematics::{ArmKinematics, Pose, resolve_urdf_paths};
use wamdata_manifests::action_space::{ACTION_DIM, Part, part_start};
use wamdata_manifests::index_map::{ArmSide, IndexMap, Stream};
use wamdata_shards::ShardSet;
use wamdata_train::Predictor;
use wamdata_train::native::IndexMaps;
use wamdata_train::predict::{ChunkError, Prediction, window_ref};

use crate::GlobalArgs;
use crate::output;

/// `wamdata predict` arguments.
#[derive(Debug, Args)]
pub(crate) struct PredictArgs {
    /// A run directory (its latest checkpoint) or a checkpoint directory.
    #[arg(long, value_name = "DIR")]
    ckpt: PathBuf,
    /// The shard set the observation comes from.
    #[arg(long, value_name = "DIR")]
    shards: PathBuf,
    /// The window (flat index: shards in order, windows in shard order).
    #[arg(
        long,
        value_name = "K",
        required_unless_present = "eval",
        conflicts_with = "eval"
    )]
    window: Option<u64>,
    /// Evaluate on up to N held-out windows against the mean-action baseline.
    #[arg(long, value_name = "N")]
    eval: Option<usize>,
    /// Euler steps N (default: the checkpoint's inference.steps, SPEC: 10).
    #[arg(long, value_name = "N")]
    steps: Option<usize>,
    /// Denoised samples averaged into the predicted chunk.
    #[arg(long, default_value_t = 1)]
    samples: usize,
    /// Seed of the initial noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The sources.toml the data was ingested with: convert the chunk back to native units
    /// through its index maps instead of those the shard index records.
    #[arg(long, value_name = "FILE")]
    sources: Option<PathBuf>,
    /// Where the model runs: cpu (default), cuda or cuda:N (a build with the cuda feature).
    #[arg(long, value_name = "DEVICE", default_value = "cpu")]
    device: String,
    /// Inverse kinematics for arms the dataset maps through [[kinematics]]: the predicted
    /// end-effector chunk back to joints in native units, per step with its position and
    /// rotation residual and a converged flag (1e-4 m, 1e-3 rad); needs the URDF the index map
    /// names. Without it, such arms get their predicted poses only.
    #[arg(long, conflicts_with = "eval")]
    ik: bool,
}

/// Builds a declared index map; an inline map's relative `urdf` paths are taken against
/// `config_dir` (the directory of the `sources.toml`), as ingest does.
fn build_map(m: &IndexMapRef, at: &str, config_dir: &Path) -> anyhow::Result<IndexMap> {
    match m {
        IndexMapRef::Inline(c) if !c.kinematics.is_empty() => {
            let mut c = (**c).clone();
            resolve_urdf_paths(&mut c, config_dir);
            c.build().with_context(|| at.to_string())
        }
        _ => Ok(m.build(at)?),
    }
}

/// The index maps a `sources.toml` declares, per dataset and per source.
pub(crate) fn index_maps(path: &Path) -> anyhow::Result<IndexMaps> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {file}"))?;
    let sources = SourcesFile::parse(&text, &file)?;
    let config_dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut maps = IndexMaps::new();
    for src in &sources.sources {
        let common = src.common();
        let name = common.name.as_str();
        let at = format!("{file}: source '{name}'");
        let default = match src {
            SourceConfig::Lerobot(c) => c.index_map.as_ref(),
            SourceConfig::Agibot(c) => Some(&c.index_map),
            SourceConfig::DroidRlds(c) => Some(&c.index_map),
            SourceConfig::Rosbag(c) => Some(&c.index_map),
            SourceConfig::Egodex(_) => None,
        };
        if let Some(m) = default {
            maps.insert_source(name, build_map(m, &at, config_dir)?)?;
        }
        if let SourceConfig::Lerobot(c) = src {
            for d in &c.dataset {
                let Some(m) = &d.index_map else { continue };
                // the name ingest gives the dataset's episodes (its path below the root)
                let sub = src
                    .lerobot_sub_dataset(config_dir, &d.path)
                    .unwrap_or_else(|| d.path.clone());
                let at = format!("{at}, dataset '{}'", d.path);
                maps.insert_dataset(name, &sub, build_map(m, &at, config_dir)?)
                    .with_context(|| at.clone())?;
            }
        }
    }
    Ok(maps)
}

#[derive(Serialize)]
struct WindowOutput<'a> {
    checkpoint: &'a str,
    step: u64,
    window: u64,
    episode_id: &'a str,
    source: &'a str,
    sub_dataset: &'a str,
    start_frame: u64,
    language: &'a str,
    units: &'static str,
    prediction: Prediction,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    kinematics: Vec<ArmOutput>,
    recorded: Vec<Vec<f64>>,
    error: ChunkError,
}

/// A pose in a URDF base frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct PoseOutput {
    /// Position (m).
    pub(crate) position: [f64; 3],
    /// Rotation as a unit quaternion `[x, y, z, w]`, `w ≥ 0`.
    pub(crate) quaternion_xyzw: [f64; 4],
}

impl From<&Pose> for PoseOutput {
    fn from(p: &Pose) -> Self {
        PoseOutput {
            position: p.position,
            quaternion_xyzw: p.quaternion_xyzw(),
        }
    }
}

/// One IK solve as printed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct IkStepOutput {
    /// Native units, the entry's components in order.
    pub(crate) joints: Vec<f64>,
    pub(crate) position_residual_m: f64,
    pub(crate) rotation_residual_rad: f64,
    pub(crate) iterations: usize,
    pub(crate) converged: bool,
}

impl From<&IkSolution> for IkStepOutput {
    fn from(s: &IkSolution) -> Self {
        IkStepOutput {
            joints: s.joints.clone(),
            position_residual_m: s.position_residual,
            rotation_residual_rad: s.rotation_residual,
            iterations: s.iterations,
            converged: s.converged,
        }
    }
}

/// The `ik` block of one arm: columns over the chunk's steps (`null` where a step's pose slots
/// are masked).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct IkOutput {
    pub(crate) position_tolerance_m: f64,
    pub(crate) rotation_tolerance_rad: f64,
    /// What the first step was seeded at.
    pub(crate) seed: &'static str,
    /// The solve of the window's state pose.
    pub(crate) state: Option<IkStepOutput>,
    /// Per step: the joints in native units.
    pub(crate) joints: Vec<Option<Vec<f64>>>,
    pub(crate) position_residual_m: Vec<Option<f64>>,
    pub(crate) rotation_residual_rad: Vec<Option<f64>>,
    pub(crate) converged: Vec<Option<bool>>,
    pub(crate) iterations: Vec<Option<usize>>,
    pub(crate) max_position_residual_m: f64,
    pub(crate) max_rotation_residual_rad: f64,
    pub(crate) n_solved: usize,
    pub(crate) n_converged: usize,
    pub(crate) all_converged: bool,
}

impl IkOutput {
    fn new(c: &ChunkIk, seed: &'static str) -> IkOutput {
        IkOutput {
            position_tolerance_m: c.options.position_tolerance,
            rotation_tolerance_rad: c.options.rotation_tolerance,
            seed,
            state: c.state.as_ref().map(IkStepOutput::from),
            joints: c
                .steps
                .iter()
                .map(|s| s.as_ref().map(|s| s.joints.clone()))
                .collect(),
            position_residual_m: c
                .steps
                .iter()
                .map(|s| s.as_ref().map(|s| s.position_residual))
                .collect(),
            rotation_residual_rad: c
                .steps
                .iter()
                .map(|s| s.as_ref().map(|s| s.rotation_residual))
                .collect(),
            converged: c
                .steps
                .iter()
                .map(|s| s.as_ref().map(|s| s.converged))
                .collect(),
            iterations: c
                .steps
                .iter()
                .map(|s| s.as_ref().map(|s| s.iterations))
                .collect(),
            max_position_residual_m: c.max_position_residual,
            max_rotation_residual_rad: c.max_rotation_residual,
            n_solved: c.n_solved,
            n_converged: c.n_converged,
            all_converged: c.all_converged(),
        }
    }
}

/// One arm the dataset's index map fills through forward kinematics: the predicted chunk as
/// poses and, with `--ik`, as joints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct ArmOutput {
    /// `left` or `right`.
    pub(crate) arm: &'static str,
    /// The entry's index in the index map's `[[kinematics]]`.
    pub(crate) kinematics_entry: usize,
    /// The native field of the joints, its components and their names (where declared).
    pub(crate) field: String,
    pub(crate) components: Vec<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) names: Option<Vec<String>>,
    /// The URDF's joints, base to tip.
    pub(crate) joints: Vec<String>,
    /// Unit of the native revolute joints (`rad` or `deg`).
    pub(crate) units: serde_json::Value,
    pub(crate) urdf: String,
    /// The frame of the poses.
    pub(crate) base_link: String,
    /// The tool link the poses are of.
    pub(crate) tip_link: String,
    /// The window's state pose of this arm (when its slots are valid).
    pub(crate) state_pose: Option<PoseOutput>,
    /// Per chunk step, the predicted pose (`null` where its slots are masked).
    pub(crate) pose: Vec<Option<PoseOutput>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) ik: Option<IkOutput>,
}

/// The 9 pose slots (position, 6D rotation) of an arm block, in order.
fn pose_slots(side: ArmSide) -> [usize; 9] {
    let p = part_start(side.block(), Part::Position);
    let r = part_start(side.block(), Part::Rotation);
    std::array::from_fn(|i| if i < 3 { p + i } else { r + i - 3 })
}

/// The URDF of an entry, checked to be a file on this machine.
fn urdf_path(map: &IndexMap, dataset: &str, k: usize, urdf: &str) -> anyhow::Result<PathBuf> {
    let p = Path::new(urdf);
    anyhow::ensure!(
        p.is_absolute(),
        "--ik: dataset {dataset}: index map '{}' records the URDF of kinematics entry {k} as          the relative path '{urdf}', which names no file from here; pass --sources          sources.toml (the file the data was ingested with) to resolve it against that file's          directory",
        map.id()
    );
    anyhow::ensure!(
        p.is_file(),
        "--ik: dataset {dataset}: the URDF '{urdf}' of index map '{}' (kinematics entry {k}) is          not on this machine; put it there, or pass --sources sources.toml whose index map          names where it is",
        map.id()
    );
    Ok(p.to_path_buf())
}

/// The arms `map` fills through forward kinematics of the action, for a predicted chunk:
/// the predicted poses, the window's state pose (`state`, `state_mask`: its 80-D state), and
/// with `ik` the inverse kinematics of the chunk. `dataset` names it in errors.
pub(crate) fn arm_outputs(
    map: &IndexMap,
    dataset: &str,
    pred: &Prediction,
    state: &[f32],
    state_mask: &[u8],
    ik: Option<&IkOptions>,
) -> anyhow::Result<Vec<ArmOutput>> {
    let cfg = map.config();
    let mut col = [None; ACTION_DIM];
    for (i, &s) in pred.slots.iter().enumerate() {
        col[s] = Some(i);
    }
    let mut out = Vec::new();
    for (k, kc) in cfg.kinematics.iter().enumerate() {
        if kc.stream != Stream::Action {
            continue;
        }
        let slots = pose_slots(kc.to);
        let side = kc.to.block().short_name();
        let mut poses: Vec<Option<Pose>> = Vec::with_capacity(pred.actions.len());
        for (step, row) in pred.actions.iter().enumerate() {
            let valid = slots.iter().all(|&s| {
                col[s].is_some() && pred.mask.get(step).and_then(|m| m.get(s)) == Some(&1)
            });
            if !valid {
                poses.push(None);
                continue;
            }
            let v: Vec<f64> = slots
                .iter()
                .filter_map(|&s| col[s].map(|c| row[c]))
                .collect();
            let pose = Pose::from_slots(&v).map_err(|e| {
                anyhow::anyhow!("dataset {dataset}: predicted {side} arm pose, step {step}: {e}")
            })?;
            poses.push(Some(pose));
        }
        let state_pose = if slots
            .iter()
            .all(|&s| state_mask.get(s) == Some(&1) && s < state.len())
        {
            let v: Vec<f64> = slots.iter().map(|&s| f64::from(state[s])).collect();
            Some(Pose::from_slots(&v).map_err(|e| {
                anyhow::anyhow!("dataset {dataset}: the window's {side} arm state pose: {e}")
            })?)
        } else {
            None
        };
        let ik = match ik {
            None => None,
            Some(opts) => {
                let path = urdf_path(map, dataset, k, &kc.urdf)?;
                let arm = ArmKinematics::new(kc, &path).with_context(|| {
                    format!("--ik: dataset {dataset}: index map '{}'", map.id())
                })?;
                let chunk = IkSolver::new(&arm)
                    .solve_chunk(state_pose.as_ref(), &poses, opts)
                    .with_context(|| format!("--ik: dataset {dataset}, {side} arm"))?;
                Some(IkOutput::new(
                    &chunk,
                    if state_pose.is_some() {
                        "the window's state pose"
                    } else {
                        "deterministic seeds (the window has no state pose of this arm)"
                    },
                ))
            }
        };
        out.push(ArmOutput {
            arm: side,
            kinematics_entry: k,
            field: kc.field.clone(),
            components: kc.components.clone(),
            names: kc.names.clone(),
            joints: kc.joints.clone(),
            units: serde_json::to_value(kc.units)?,
            urdf: kc.urdf.clone(),
            base_link: kc.base_link.clone(),
            tip_link: kc.tip_link.clone(),
            state_pose: state_pose.as_ref().map(PoseOutput::from),
            pose: poses
                .iter()
                .map(|p| p.as_ref().map(PoseOutput::from))
                .collect(),
            ik,
        });
    }
    Ok(out)
}

pub(crate) fn run(args: PredictArgs, _global: &GlobalArgs) -> anyhow::Result<()> {
    let mut p = Predictor::load_on(&args.ckpt, &args.device)?;
    if let Some(n) = args.steps {
        anyhow::ensure!(n >= 1, "--steps must be at least 1");
        p.steps = n;
    }
    let set = ShardSet::open(&args.shards)
        .with_context(|| format!("opening the shard set {}", args.shards.display()))?;
    // native units: through the maps of --sources, else those the shard index records
    p.set_index_maps(match &args.sources {
        Some(f) => index_maps(f)?,
        None => IndexMaps::of_shard_set(set.index())
            .with_context(|| format!("the shard set {}", args.shards.display()))?,
    });
    if let Some(n) = args.eval {
        let r = p.evaluate(&set, n, args.seed, args.samples)?;
        return output::print_json(&r);
    }
    let k = args.window.unwrap_or(0);
    let ik = args.ik.then(IkOptions::default);
    let doc = window_output_with(&p, &set, k, args.seed, args.samples, ik.as_ref())?;
    output::print_json(&doc)
}

/// The prediction for the shard set's window `k` (flat index), as `wamdata predict --window`
/// prints it: the chunk in slot units (and native units where `p` has index maps), the recorded
/// chunk and both errors.
pub(crate) fn window_output(
    p: &Predictor,
    set: &ShardSet,
    k: u64,
    seed: u64,
    samples: usize,
) -> anyhow::Result<serde_json::Value> {
    window_output_with(p, set, k, seed, samples, None)
}

/// [`window_output`], with inverse kinematics (`ik`) for the arms the dataset maps through
/// forward kinematics.
pub(crate) fn window_output_with(
    p: &Predictor,
    set: &ShardSet,
    k: u64,
    seed: u64,
    samples: usize,
    ik: Option<&IkOptions>,
) -> anyhow::Result<serde_json::Value> {
    let w = set.read_window(window_ref(set, k)?)?;
    let pred = p.predict(&w, seed, samples)?;
    let pv = &w.provenance;
    let dataset = format!("{}/{}", pv.source, pv.sub_dataset);
    let kinematics = match p.index_maps().get(&pv.source, &pv.sub_dataset) {
        Some(map) => {
            let arms = arm_outputs(map, &dataset, &pred, &w.state, &w.state_mask, ik)?;
            anyhow::ensure!(
                ik.is_none() || !arms.is_empty(),
                "--ik: dataset {dataset}: its index map '{}' fills no arm through forward \
                 kinematics of the action (no [[kinematics]] entry with stream = \"action\")",
                map.id()
            );
            arms
        }
        None => {
            anyhow::ensure!(
                ik.is_none(),
                "--ik: no index map is known for dataset {dataset} (the shard index records \
                 none for it); pass --sources sources.toml, the file the data was ingested with"
            );
            Vec::new()
        }
    };
    let error = p.chunk_error(&w, &pred)?;
    let recorded = w
        .actions
        .chunks(80)
        .map(|row| pred.slots.iter().map(|&s| f64::from(row[s])).collect())
        .collect();
    Ok(serde_json::to_value(WindowOutput {
        checkpoint: &p.dir,
        step: p.record.step,
        window: k,
        episode_id: &pv.episode_id,
        source: &pv.source,
        sub_dataset: &pv.sub_dataset,
        start_frame: pv.start,
        language: &w.language,
        units: "prediction.actions: slot units of the shard set (SPEC §3: metres, 6D rotation, gripper 0-1, native hand/joint units); prediction.native: the source's native fields through the dataset's inverse index map (the shard index's, or --sources); kinematics[].pose: the predicted end-effector poses of arms mapped through forward kinematics (position m, quaternion xyzw, URDF base frame); kinematics[].ik.joints (--ik): their joints in the dataset's native units",
        prediction: pred,
        kinematics,
        recorded,
        error,
    })?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::action_space::ACTION_DIM;
    use wamdata_manifests::rotation::{self, EulerConvention};
    use wamdata_train::native::to_native;

    /// A sources.toml with RoboCOIN's preset on one dataset, an inline map on another and a
    /// source default for a third source.
    const SOURCES: &str = r#"
[[source]]
name = "robocoin"
kind = "lerobot"
type = "real"
root = "robocoin"
target_fps = 30
frame = "robocoin_sim_base"
sub_dataset = "dataset"
[[source.dataset]]
path = "sets/Cobot_Magic_stack_cups"
index_map = "robocoin.eef_sim_pose.v1"
cameras = { head = "cam_high" }
[[source.dataset]]
path = "Other"
cameras = { head = "cam" }
[source.dataset.index_map]
id = "robocoin.other.test"
frame = "robocoin_sim_base"
[[source.dataset.index_map.reserved]]
slot = 0
name = "q0"
unit = "rad"
[[source.dataset.index_map.action]]
field = "q"
components = [0]
to = "reserved"
offset = 0

[[source]]
name = "droid"
kind = "droid_rlds"
type = "real"
root = "droid"
target_fps = 10
frame = "droid_base"
sub_dataset = "droid"
index_map = "droid.rlds.v1"
cameras = { head = "exterior_image_1_left" }
"#;

    #[test]
    fn sources_resolve_per_dataset_and_robocoin_converts_to_euler_and_open_scale() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("sources.toml");
        std::fs::write(&f, SOURCES).unwrap();
        let maps = index_maps(&f).unwrap();
        let id = |s: &str, d: &str| maps.get(s, d).map(|m| m.id().to_string());
        // the name ingest gives a nested dataset's episodes: its path below the root (the file
        // name alone, as this function once derived it, matched no ingested episode)
        assert_eq!(
            id("robocoin", "sets/Cobot_Magic_stack_cups").as_deref(),
            Some("robocoin.eef_sim_pose.v1")
        );
        assert_eq!(id("robocoin", "Cobot_Magic_stack_cups"), None);
        assert_eq!(
            id("robocoin", "Other").as_deref(),
            Some("robocoin.other.test")
        );
        assert_eq!(id("robocoin", "Unknown"), None);
        assert_eq!(id("droid", "droid").as_deref(), Some("droid.rlds.v1"));
        // RoboCOIN: left arm xyz + extrinsic xyz Euler, gripper closure flipped back to the
        // open scale (1 = open).
        let map = maps.get("robocoin", "sets/Cobot_Magic_stack_cups").unwrap();
        let euler_l = [0.1, 0.2, -0.3];
        let euler_r = [-1.0, 0.4, 2.0];
        let rot = |e: [f64; 3]| {
            rotation::matrix_to_rot6(
                &rotation::euler_to_matrix(e, EulerConvention::EXTRINSIC_XYZ).unwrap(),
            )
        };
        let mut row = [0f64; ACTION_DIM];
        row[0..3].copy_from_slice(&[0.3, 0.2, 0.1]);
        row[3..9].copy_from_slice(&rot(euler_l));
        row[9] = 0.9; // left closure 0.9 → open scale 0.1
        row[34..37].copy_from_slice(&[0.4, -0.2, 0.15]);
        row[37..43].copy_from_slice(&rot(euler_r));
        row[43] = 0.25; // right closure 0.25 → open scale 0.75
        let mask: Vec<f32> = (0..ACTION_DIM)
            .map(|s| if map.action().mask().get(s) { 1.0 } else { 0.0 })
            .collect();
        let c = to_native(map, "robocoin/sets/Cobot_Magic_stack_cups", &[row], &mask).unwrap();
        let pose = &c.steps[0]["eef_sim_pose_action"];
        let want = [
            0.3, 0.2, 0.1, euler_l[0], euler_l[1], euler_l[2], 0.4, -0.2, 0.15, euler_r[0],
            euler_r[1], euler_r[2],
        ];
        assert_eq!(pose.len(), 12);
        for (i, w) in want.iter().enumerate() {
            let got = pose[i].unwrap();
            assert!(
                (got - w).abs() < 1e-9,
                "eef_sim_pose_action[{i}] = {got}, expected {w}"
            );
        }
        let grip = &c.steps[0]["gripper_open_scale_action"];
        assert!((grip[0].unwrap() - 0.1).abs() < 1e-12, "{grip:?}");
        assert!((grip[1].unwrap() - 0.75).abs() < 1e-12, "{grip:?}");
    }

    /// An SO-101 map: right arm through forward kinematics of the URDF fixture (degrees, one
    /// joint with sign and offset) for state and action, the gripper as a plain slot.
    fn so101_map(urdf: &str) -> IndexMap {
        let kin = |stream: &str, field: &str| {
            format!(
                r#"
[[kinematics]]
stream = "{stream}"
field = "{field}"
components = [0, 1, 2, 3, 4]
joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
urdf = "{urdf}"
base_link = "base_link"
tip_link = "gripper_frame_link"
units = "deg"
sign = [1, -1, 1, 1, 1]
offset = [0.0, 0.1, 0.0, 0.0, 0.0]
to = "right"
"#
            )
        };
        let toml = format!(
            r#"
id = "so101.fk.test"
frame = "so101_base_link"
[[state]]
field = "observation.state"
components = [5]
to = "right.gripper"
convert = {{ kind = "gripper", min = 0.0, max = 100.0 }}
[[action]]
field = "action"
components = [5]
to = "right.gripper"
convert = {{ kind = "gripper", min = 0.0, max = 100.0 }}
{}{}"#,
            kin("state", "observation.state"),
            kin("action", "action")
        );
        wamdata_manifests::index_map::IndexMapConfig::from_toml_str(&toml)
            .unwrap()
            .build()
            .unwrap()
    }

    fn so101_urdf() -> PathBuf {
        std::path::absolute(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../tests/fixtures/third_party/urdf/so101_new_calib.urdf"),
        )
        .unwrap()
    }

    /// Native joints (degrees) of chunk step `k` of a smooth motion; `k = 0` is the state.
    fn joints_deg(k: usize) -> [f64; 5] {
        let t = k as f64 / 8.0;
        [
            -20.0 + 25.0 * t,
            30.0 - 20.0 * t,
            50.0 - 15.0 * t,
            10.0 * t,
            -40.0 + 60.0 * t,
        ]
    }

    /// A prediction whose right-arm chunk is the forward kinematics of `joints_deg(1..=8)`
    /// (valid slots 34–43, the gripper at 0.5), and the window's state at `joints_deg(0)`.
    fn so101_prediction(arm: &ArmKinematics) -> (Prediction, Vec<f32>, Vec<u8>) {
        let fk = |q: [f64; 5]| {
            let mut o = [0.0; 9];
            arm.evaluate(&q, &mut o).unwrap();
            o
        };
        let slots: Vec<usize> = (34..44).collect();
        let actions: Vec<Vec<f64>> = (1..=8)
            .map(|k| {
                let mut r = fk(joints_deg(k)).to_vec();
                r.push(0.5);
                r
            })
            .collect();
        let mut mask_row = vec![0u8; ACTION_DIM];
        for &s in &slots {
            mask_row[s] = 1;
        }
        let mut state = vec![0f32; ACTION_DIM];
        for (i, v) in fk(joints_deg(0)).iter().enumerate() {
            state[34 + i] = *v as f32;
        }
        state[43] = 0.5;
        let pred = Prediction {
            slot_names: slots.iter().map(|s| format!("slot{s}")).collect(),
            slots,
            actions,
            normalized: vec![vec![0.0; ACTION_DIM]; 8],
            mask: vec![mask_row.clone(); 8],
            native: None,
        };
        (pred, state, mask_row)
    }

    #[test]
    fn an_fk_mapped_chunk_becomes_poses_and_with_ik_native_joints_with_residuals() {
        let urdf = so101_urdf();
        let map = so101_map(&urdf.display().to_string());
        let arm = ArmKinematics::new(&map.config().kinematics[1], &urdf).unwrap();
        let (mut pred, state, state_mask) = so101_prediction(&arm);
        // Without IK: the poses only.
        let arms = arm_outputs(&map, "so101/d", &pred, &state, &state_mask, None).unwrap();
        assert_eq!(arms.len(), 1, "one action entry");
        let a = &arms[0];
        assert_eq!(
            (a.arm, a.kinematics_entry, a.field.as_str()),
            ("right", 1, "action")
        );
        assert_eq!(a.units, serde_json::json!("deg"));
        assert!(a.ik.is_none());
        assert_eq!(a.pose.len(), 8);
        for (k, p) in a.pose.iter().enumerate() {
            let want = arm.chain().pose(&{
                let mut q = [0.0; 5];
                arm.to_urdf(&joints_deg(k + 1), &mut q);
                q
            });
            let want = PoseOutput::from(&want.unwrap());
            let got = p.as_ref().unwrap();
            for i in 0..3 {
                assert!((got.position[i] - want.position[i]).abs() < 1e-12);
            }
            for i in 0..4 {
                assert!((got.quaternion_xyzw[i] - want.quaternion_xyzw[i]).abs() < 1e-9);
            }
        }
        assert!(a.state_pose.is_some());
        // With IK: the chunk's native joints, seeded at the state, every step converged.
        let opts = IkOptions::default();
        let arms = arm_outputs(&map, "so101/d", &pred, &state, &state_mask, Some(&opts)).unwrap();
        let ik = arms[0].ik.as_ref().unwrap();
        assert_eq!(ik.seed, "the window's state pose");
        let st = ik.state.as_ref().unwrap();
        // The state is stored as f32: solved to its f32 pose, within the tolerances.
        assert!(st.converged, "{st:?}");
        for (got, want) in st.joints.iter().zip(joints_deg(0)) {
            assert!((got - want).abs() < 0.01, "state {:?}", st.joints);
        }
        assert_eq!(
            (ik.n_solved, ik.n_converged, ik.all_converged),
            (8, 8, true)
        );
        assert!(ik.max_position_residual_m < 1e-6 && ik.max_rotation_residual_rad < 1e-5);
        for (k, j) in ik.joints.iter().enumerate() {
            let j = j.as_ref().unwrap();
            for (got, want) in j.iter().zip(joints_deg(k + 1)) {
                assert!(
                    (got - want).abs() < 1e-3,
                    "step {k}: {j:?} vs {:?}",
                    joints_deg(k + 1)
                );
            }
        }
        let json = serde_json::to_value(&arms[0]).unwrap();
        assert_eq!(json["ik"]["converged"].as_array().unwrap().len(), 8);
        assert!(json["pose"][0]["quaternion_xyzw"].is_array());
        // A step beyond reach and a masked step: flagged and null, the others still solved.
        pred.actions[2][2] += 2.0; // slot 36: right z + 2 m
        pred.mask[5][40] = 0;
        let arms = arm_outputs(&map, "so101/d", &pred, &state, &state_mask, Some(&opts)).unwrap();
        let ik = arms[0].ik.as_ref().unwrap();
        assert!(arms[0].pose[5].is_none());
        assert_eq!(ik.joints[5], None);
        assert_eq!(ik.converged[2], Some(false));
        assert!(
            ik.position_residual_m[2].unwrap() > 1.0,
            "{:?}",
            ik.position_residual_m
        );
        assert_eq!(
            (ik.n_solved, ik.n_converged, ik.all_converged),
            (7, 6, false)
        );
        assert!(ik.max_position_residual_m > 1.0);
        assert!(ik.joints[2].is_some(), "a flagged step keeps its joints");
        // No state pose: seeded from the deterministic seeds.
        let arms = arm_outputs(
            &map,
            "so101/d",
            &pred,
            &state,
            &[0u8; ACTION_DIM],
            Some(&opts),
        )
        .unwrap();
        let ik = arms[0].ik.as_ref().unwrap();
        assert!(ik.state.is_none() && ik.seed.starts_with("deterministic"));
        assert_eq!(ik.converged[0], Some(true));
    }

    #[test]
    fn ik_names_a_relative_or_missing_urdf_and_the_dataset() {
        let urdf = so101_urdf();
        let arm = ArmKinematics::new(
            &so101_map(&urdf.display().to_string()).config().kinematics[1],
            &urdf,
        )
        .unwrap();
        let opts = IkOptions::default();
        for (path, needle) in [
            ("urdf/so101_new_calib.urdf", "relative path"),
            ("/nonexistent/so101_new_calib.urdf", "not on this machine"),
        ] {
            let map = so101_map(path);
            let (pred, state, mask) = so101_prediction(&arm);
            // Poses need no URDF.
            assert_eq!(
                arm_outputs(&map, "so101/d", &pred, &state, &mask, None)
                    .unwrap()
                    .len(),
                1
            );
            let e = format!(
                "{:#}",
                arm_outputs(&map, "so101/d", &pred, &state, &mask, Some(&opts)).unwrap_err()
            );
            assert!(
                e.contains(needle)
                    && e.contains(path)
                    && e.contains("so101/d")
                    && e.contains("--sources"),
                "{e}"
            );
        }
    }

    #[test]
    fn sources_resolve_a_relative_urdf_against_the_sources_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("urdf")).unwrap();
        std::fs::copy(so101_urdf(), dir.path().join("urdf/so101_new_calib.urdf")).unwrap();
        let toml = r#"
[[source]]
name = "so101"
kind = "lerobot"
type = "real"
root = "data"
target_fps = 30
frame = "so101_base_link"
sub_dataset = "dataset"
cameras = { head = "observation.images.front" }

[source.index_map]
id = "so101.fk.v1"
frame = "so101_base_link"

[[source.index_map.kinematics]]
stream = "action"
field = "action"
components = [0, 1, 2, 3, 4]
joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
urdf = "urdf/so101_new_calib.urdf"
base_link = "base_link"
tip_link = "gripper_frame_link"
units = "deg"
to = "right"
"#;
        let f = dir.path().join("sources.toml");
        std::fs::write(&f, toml).unwrap();
        let maps = index_maps(&f).unwrap();
        let map = maps.get("so101", "dataset").unwrap();
        let got = Path::new(&map.config().kinematics[0].urdf).to_path_buf();
        assert!(got.is_absolute() && got.is_file(), "{}", got.display());
        assert!(got.starts_with(std::path::absolute(dir.path()).unwrap()));
    }

    #[test]
    fn a_bad_sources_file_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("sources.toml");
        std::fs::write(
            &f,
            SOURCES.replace("robocoin.eef_sim_pose.v1", "no.such.map"),
        )
        .unwrap();
        let e = format!("{:#}", index_maps(&f).unwrap_err());
        assert!(
            e.contains("no.such.map") && e.contains("sources.toml"),
            "{e}"
        );
    }
}
