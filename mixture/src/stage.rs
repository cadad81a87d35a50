//! The mix stage: curated manifest directory + recipe file → plan directory (`plan.parquet`,
//! `plan.json`, `wamdata.json`). This is the one module of the crate that does I/O: it reads and
//! checks the inputs, calls the pure [`plan`](crate::plan) and writes the artifact with
//! [`ArtifactWriter`].

use std::path::PathBuf;

use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest, InputDigest};
use wamdata_manifests::artifact_io::{
    ArtifactIoError, ArtifactWriter, Staging, check_output, read_checked,
};
use wamdata_manifests::curated::{CURATED_FILE, read_curated};
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PLAN_TABLE, PlanSummary, write_plan};
use wamdata_manifests::progress::Progress;
use wamdata_manifests::store::{Location, StoreError};
use wamdata_manifests::table::TableError;

use crate::planner::{PlanError, plan};
use crate::recipe::{Recipe, RecipeError};

/// What `wamdata mix` is asked to do.
#[derive(Debug, Clone, Default)]
pub struct MixRequest {
    /// The curated manifest directory as given (recorded so in the plan's `wamdata.json`:
    /// `wamdata shard` follows it to the episode manifest).
    pub input: String,
    /// The recipe (TOML); the built-in OpenWAM-α recipe when `None`.
    pub recipe: Option<PathBuf>,
    /// Overrides the recipe's seed.
    pub seed: Option<u64>,
    /// The plan directory to write.
    pub out: String,
    /// Write into `out` even when it holds another stage's artifact.
    pub force: bool,
}

/// What a mix run wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct MixSummary {
    /// The plan summary (`plan.json`; its `warnings` list every adjustment).
    pub plan: PlanSummary,
    /// The plan directory's URI.
    pub out: String,
}

/// Why a mix run failed.
#[derive(Debug, thiserror::Error)]
pub enum MixError {
    /// A location that cannot be parsed, read or written.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// An input or output artifact directory refused (foreign `--out`, a file whose digest
    /// differs from its `wamdata.json`).
    #[error(transparent)]
    Artifact(#[from] ArtifactIoError),
    /// `curated.parquet` unreadable or the plan table not writable.
    #[error(transparent)]
    Table(#[from] TableError),
    /// The recipe file cannot be read.
    #[error("cannot read the recipe {file}")]
    ReadRecipe {
        /// The recipe file.
        file: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The recipe file is not a valid recipe.
    #[error("{file}")]
    Recipe {
        /// The recipe file.
        file: String,
        /// What is wrong with it.
        #[source]
        source: RecipeError,
    },
    /// The planner refused the curated rows or the recipe.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The plan summary or the recipe cannot be encoded as JSON.
    #[error("cannot encode {what} as JSON")]
    Json {
        /// `plan.json` or the recipe.
        what: &'static str,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

/// Plans the mixture of the curated manifest `request.input` into `request.out`. `out` holding
/// another artifact is refused before anything is read, unless `force`; `curated.parquet` is
/// checked against its directory's `wamdata.json`; the recipe file's digest is recorded as an
/// input. The summary's warnings are the plan's adjustments (the caller shows them).
pub fn run(request: &MixRequest, _progress: &dyn Progress) -> Result<MixSummary, MixError> {
    let out = Location::parse(&request.out)?;
    check_output(&out, ArtifactKind::Plan, request.force)?;
    let input_dir = Location::parse(&request.input)?;
    let input = input_dir.join(CURATED_FILE)?;
    // checked against the curated manifest's wamdata.json (a mixed directory is refused)
    let curated_bytes = read_checked(&input_dir, CURATED_FILE)?;
    let rows = read_curated(curated_bytes.clone(), input.uri())?;
    // The curated directory as given: `wamdata shard` follows it to the episode manifest.
    let mut inputs = vec![InputDigest::of(request.input.clone(), &curated_bytes)];
    let mut recipe = match &request.recipe {
        Some(path) => {
            let file = path.display().to_string();
            let text = std::fs::read_to_string(path).map_err(|source| MixError::ReadRecipe {
                file: file.clone(),
                source,
            })?;
            inputs.push(InputDigest::of_config_file(path, &text));
            Recipe::from_toml_str(&text).map_err(|source| MixError::Recipe { file, source })?
        }
        None => Recipe::default(),
    };
    if let Some(seed) = request.seed {
        recipe.seed = seed;
    }
    let p = plan(&rows, &recipe)?;

    let plan_bytes = write_plan(&p.records, PLAN_FILE)?;
    let json = |what, source| MixError::Json { what, source };
    let mut summary_bytes =
        serde_json::to_vec_pretty(&p.summary).map_err(|e| json(PLAN_SUMMARY_FILE, e))?;
    summary_bytes.push(b'\n');
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Plan,
        "mix",
        env!("CARGO_PKG_VERSION"),
        serde_json::to_value(&recipe).map_err(|e| json("the recipe", e))?,
    );
    manifest.inputs = inputs;
    let w = ArtifactWriter::create(&out, manifest, Staging::InPlace, request.force)?;
    w.put_table(PLAN_FILE, plan_bytes, PLAN_TABLE, p.records.len() as u64)?;
    w.put(PLAN_SUMMARY_FILE, summary_bytes)?;
    w.finish([
        ("curated_episodes", rows.len() as u64),
        ("sampled_episodes", p.summary.sampled_episodes),
        ("sampled_frames", p.summary.sampled_frames),
        ("sampled_windows", p.summary.sampled_windows),
    ])?;
    Ok(MixSummary {
        plan: p.summary,
        out: out.uri().to_string(),
    })
}
