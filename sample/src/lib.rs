//! # wamdata-sample — `wamdata sample-data`
//!
//! Owns the sample generator: the recipe's five sources written in their native on-disk
//! layouts (EgoDex, AgiBot World, RoboCOIN as LeRobot v2.1, DROID as RLDS TFRecords,
//! InternData-A1 as LeRobot v3.0) and a joint-space SO-101 arm as LeRobot v2.1 with its URDF
//! ([`sources::so101`]), rendered scenes consistent with the recorded signals, planted defects
//! at known frame ranges, and `ground_truth.json` saying what cleaning must find. [`generate`]
//! is the entry point; [`case`] is the catalogue of episodes and what each plants
//! (docs/sample-data.md is its prose version).
//!
//! Determinism: every episode draws from its own seeded streams ([`rng`]) and is written by one
//! thread, so the same seed gives byte-identical files whatever the thread count.

pub mod case;
pub mod error;
pub mod h5;
pub mod lerobot;
pub mod motion;
pub mod rng;
pub mod robot;
pub mod scene;
pub mod sources;

use std::path::{Path, PathBuf};

use wamdata_manifests::ground_truth::{
    GROUND_TRUTH_FILE, GROUND_TRUTH_FORMAT, GROUND_TRUTH_VERSION, GroundTruth, TruthOutcome,
};

pub use case::Scale;
pub use error::{SampleError, SampleErrorKind};

/// The ingest config written beside the sources.
pub const SOURCES_TOML: &str = include_str!("../assets/sources.toml");
/// The mixture recipe written beside the sources.
pub const RECIPE_TOML: &str = include_str!("../assets/recipe.toml");

/// What to generate.
#[derive(Debug, Clone)]
pub struct SampleConfig {
    /// The output directory (must not exist, unless `force`).
    pub out: PathBuf,
    /// The seed.
    pub seed: u64,
    /// The scale.
    pub scale: Scale,
    /// Replace an existing output directory.
    pub force: bool,
}

/// Counts per source, for the summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SourceReport {
    /// Source name.
    pub source: String,
    /// Episodes written.
    pub n_episodes: usize,
    /// Native frames (rows) written.
    pub n_frames: u64,
    /// Seconds of recording.
    pub seconds: f64,
    /// Episodes by expected outcome: kept, trimmed, dropped, rejected.
    pub outcomes: [usize; 4],
}

/// What [`generate`] wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SampleReport {
    /// The output directory.
    pub out: PathBuf,
    /// The seed.
    pub seed: u64,
    /// The scale name.
    pub scale: String,
    /// Per source.
    pub sources: Vec<SourceReport>,
    /// Files written.
    pub n_files: usize,
    /// Bytes written.
    pub bytes: u64,
}

fn walk(dir: &Path, files: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.is_dir() {
            walk(&p, files)?;
        } else {
            files.push(p);
        }
    }
    Ok(())
}

/// Writes the whole sample into `cfg.out`: first into a temporary sibling directory, renamed
/// when complete, so a partial sample never appears under the final name.
pub fn generate(cfg: &SampleConfig) -> Result<SampleReport, SampleError> {
    let out = &cfg.out;
    if out.exists() && !cfg.force {
        return Err(SampleError::new(
            out,
            SampleErrorKind::Invalid(
                "the output directory exists; remove it or pass --force".into(),
            ),
        ));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sample".into());
    let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| SampleError::new(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| SampleError::new(&tmp, e))?;
    let result = write_all(cfg, &tmp);
    let truth = match result {
        Ok(t) => t,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    let mut files = Vec::new();
    walk(&tmp, &mut files).map_err(|e| SampleError::new(&tmp, e))?;
    let bytes = files
        .iter()
        .filter_map(|f| f.metadata().ok())
        .map(|m| m.len())
        .sum();
    if out.exists() {
        if !cfg.force {
            // someone else wrote it meanwhile: never delete what another writer made
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(SampleError::new(
                out,
                SampleErrorKind::Invalid(
                    "the output directory appeared while the sample was being written".into(),
                ),
            ));
        }
        std::fs::remove_dir_all(out).map_err(|e| SampleError::new(out, e))?;
    }
    std::fs::rename(&tmp, out).map_err(|e| SampleError::new(out, e))?;
    let mut sources: Vec<SourceReport> = Vec::new();
    for ep in &truth.episodes {
        let idx = match sources.iter().position(|s| s.source == ep.source) {
            Some(i) => i,
            None => {
                sources.push(SourceReport {
                    source: ep.source.clone(),
                    n_episodes: 0,
                    n_frames: 0,
                    seconds: 0.0,
                    outcomes: [0; 4],
                });
                sources.len() - 1
            }
        };
        let s = &mut sources[idx];
        s.n_episodes += 1;
        s.n_frames += ep.native_frames;
        s.seconds += ep.native_frames as f64 / ep.native_fps;
        s.outcomes[match ep.outcome {
            TruthOutcome::Kept => 0,
            TruthOutcome::Trimmed => 1,
            TruthOutcome::Dropped => 2,
            TruthOutcome::Rejected => 3,
        }] += 1;
    }
    sources.sort_by(|a, b| a.source.cmp(&b.source));
    Ok(SampleReport {
        out: out.clone(),
        seed: cfg.seed,
        scale: cfg.scale.name().to_string(),
        sources,
        n_files: files.len(),
        bytes,
    })
}

fn write_all(cfg: &SampleConfig, root: &Path) -> Result<GroundTruth, SampleError> {
    let ctx = sources::Ctx {
        out: root.to_path_buf(),
        seed: cfg.seed,
        scale: cfg.scale,
    };
    type Writer = fn(
        &sources::Ctx,
    )
        -> Result<Vec<wamdata_manifests::ground_truth::TruthEpisode>, SampleError>;
    let writers: [Writer; 6] = [
        sources::droid::write,
        sources::agibot::write,
        sources::robocoin::write,
        sources::egocentric::write,
        sources::interndata::write,
        sources::so101::write,
    ];
    // The sources are independent: write them side by side (each one is itself parallel over
    // its episodes); the order of the truth is fixed by the sort below.
    let per_source = sources::par_map(&writers, |w| w(&ctx))?;
    let mut episodes: Vec<_> = per_source.into_iter().flatten().collect();
    episodes.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
    let truth = GroundTruth {
        format: GROUND_TRUTH_FORMAT.to_string(),
        format_version: GROUND_TRUTH_VERSION,
        seed: cfg.seed,
        scale: cfg.scale.name().to_string(),
        episodes,
    };
    let put = |name: &str, text: &str| -> Result<(), SampleError> {
        let p = root.join(name);
        std::fs::write(&p, text).map_err(|e| SampleError::new(&p, e))
    };
    put(GROUND_TRUTH_FILE, &truth.to_json())?;
    put("sources.toml", SOURCES_TOML)?;
    put("recipe.toml", RECIPE_TOML)?;
    Ok(truth)
}
