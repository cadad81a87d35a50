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

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use wamdata_ingest::config::{SourceConfig, SourcesFile, SubDatasetRule};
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
}

/// The index maps a `sources.toml` declares, per dataset and per source.
pub(crate) fn index_maps(path: &Path) -> anyhow::Result<IndexMaps> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {file}"))?;
    let sources = SourcesFile::parse(&text, &file)?;
    let mut maps = IndexMaps::new();
    for src in &sources.sources {
        let common = src.common();
        let name = common.name.as_str();
        let at = format!("{file}: source '{name}'");
        let fixed = match &common.sub_dataset {
            SubDatasetRule::Fixed(s) => Some(s.clone()),
            _ => None,
        };
        let default = match src {
            SourceConfig::Lerobot(c) => c.index_map.as_ref(),
            SourceConfig::Agibot(c) => Some(&c.index_map),
            SourceConfig::DroidRlds(c) => Some(&c.index_map),
            SourceConfig::Rosbag(c) => Some(&c.index_map),
            SourceConfig::Egodex(_) => None,
        };
        if let Some(m) = default {
            maps.insert_source(name, m.build(&at)?)?;
        }
        if let SourceConfig::Lerobot(c) = src {
            for d in &c.dataset {
                let Some(m) = &d.index_map else { continue };
                let sub = match &fixed {
                    Some(s) => s.clone(),
                    None => Path::new(&d.path)
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_else(|| d.path.clone()),
                };
                let at = format!("{at}, dataset '{}'", d.path);
                maps.insert_dataset(name, &sub, m.build(&at)?)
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
    recorded: Vec<Vec<f64>>,
    error: ChunkError,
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
    let doc = window_output(&p, &set, k, args.seed, args.samples)?;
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
    let w = set.read_window(window_ref(set, k)?)?;
    let pred = p.predict(&w, seed, samples)?;
    let error = p.chunk_error(&w, &pred)?;
    let recorded = w
        .actions
        .chunks(80)
        .map(|row| pred.slots.iter().map(|&s| f64::from(row[s])).collect())
        .collect();
    let pv = &w.provenance;
    Ok(serde_json::to_value(WindowOutput {
        checkpoint: &p.dir,
        step: p.record.step,
        window: k,
        episode_id: &pv.episode_id,
        source: &pv.source,
        sub_dataset: &pv.sub_dataset,
        start_frame: pv.start,
        language: &w.language,
        units: "prediction.actions: slot units of the shard set (SPEC §3: metres, 6D rotation, gripper 0-1, native hand/joint units); prediction.native: the source's native fields through the dataset's inverse index map (the shard index's, or --sources)",
        prediction: pred,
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
        assert_eq!(
            id("robocoin", "Cobot_Magic_stack_cups").as_deref(),
            Some("robocoin.eef_sim_pose.v1")
        );
        assert_eq!(
            id("robocoin", "Other").as_deref(),
            Some("robocoin.other.test")
        );
        assert_eq!(id("robocoin", "Unknown"), None);
        assert_eq!(id("droid", "droid").as_deref(), Some("droid.rlds.v1"));
        // RoboCOIN: left arm xyz + extrinsic xyz Euler, gripper closure flipped back to the
        // open scale (1 = open).
        let map = maps.get("robocoin", "Cobot_Magic_stack_cups").unwrap();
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
        let c = to_native(map, "robocoin/Cobot_Magic_stack_cups", &[row], &mask).unwrap();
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
