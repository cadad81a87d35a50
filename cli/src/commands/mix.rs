//! `wamdata mix`: curated manifest + recipe → mixture plan (`plan.parquet`, `plan.json`,
//! `wamdata.json`) and the recipe's data table.
//!
//! `--json` prints `plan.json` (the `PlanSummary` of `wamdata_manifests::plan`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest, InputDigest, digest};
use wamdata_manifests::artifact_io::{ArtifactWriter, Staging, read_checked};
use wamdata_manifests::curated::{CURATED_FILE, read_curated};
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PLAN_TABLE, PlanSummary, write_plan};
use wamdata_manifests::store::Location;
use wamdata_mixture::{Recipe, plan};
use wamdata_report::mix::source_row;

use crate::GlobalArgs;
use crate::output::{self, thousands};

/// `wamdata mix` arguments.
#[derive(Debug, Args)]
pub(crate) struct MixArgs {
    /// The curated manifest directory (holds curated.parquet).
    #[arg(long = "in", value_name = "DIR")]
    input: String,
    /// The recipe (TOML); the built-in OpenWAM-α recipe when omitted.
    #[arg(long)]
    recipe: Option<PathBuf>,
    /// Overrides the recipe's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// The plan directory to write.
    #[arg(long, value_name = "DIR")]
    out: String,
    /// Write into `--out` even when it holds another stage's artifact (its wamdata.json).
    #[arg(long)]
    force: bool,
}

pub(crate) fn run(args: MixArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let (summary, out) = write(
        &args.input,
        args.recipe.as_deref(),
        args.seed,
        &args.out,
        args.force,
    )?;
    if global.json {
        return output::print_json(&summary);
    }
    output::print(&render(&summary, &out))?;
    Ok(())
}

/// Plans the mixture of the curated manifest `input` into `out` (also used by `wamdata demo`);
/// returns the plan summary and the output's URI. `--out` holding another artifact is refused
/// before anything is read, unless `force`.
pub(crate) fn write(
    input: &str,
    recipe_path: Option<&std::path::Path>,
    seed: Option<u64>,
    out: &str,
    force: bool,
) -> anyhow::Result<(PlanSummary, String)> {
    super::refuse_foreign_output(out, ArtifactKind::Plan, force)?;
    let given = input;
    let input_dir = Location::parse(input)?;
    let input = input_dir.join(CURATED_FILE)?;
    // checked against the curated manifest's wamdata.json (a mixed directory is refused)
    let curated_bytes = read_checked(&input_dir, CURATED_FILE)?;
    let rows = read_curated(curated_bytes.clone(), input.uri())?;
    // The curated directory as given: `wamdata shard` follows it to the episode manifest.
    let mut inputs = vec![InputDigest {
        uri: given.to_string(),
        bytes: curated_bytes.len() as u64,
        blake3: digest(&curated_bytes),
    }];
    let mut recipe = match recipe_path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read the recipe {}", path.display()))?;
            inputs.push(InputDigest {
                uri: path
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into()),
                bytes: text.len() as u64,
                blake3: digest(text.as_bytes()),
            });
            Recipe::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        None => Recipe::default(),
    };
    if let Some(seed) = seed {
        recipe.seed = seed;
    }
    let p = plan(&rows, &recipe)?;
    for w in &p.summary.warnings {
        tracing::warn!("{w}");
    }

    let out = Location::parse(out)?;
    let plan_bytes = write_plan(&p.records, PLAN_FILE)?;
    let mut summary_bytes = serde_json::to_vec_pretty(&p.summary)?;
    summary_bytes.push(b'\n');
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Plan,
        "mix",
        env!("CARGO_PKG_VERSION"),
        serde_json::to_value(&recipe)?,
    );
    manifest.inputs = inputs;
    let w = ArtifactWriter::create(&out, manifest, Staging::InPlace, force)?;
    w.put_table(PLAN_FILE, plan_bytes, PLAN_TABLE, p.records.len() as u64)?;
    w.put(PLAN_SUMMARY_FILE, summary_bytes)?;
    w.finish([
        ("curated_episodes", rows.len() as u64),
        ("sampled_episodes", p.summary.sampled_episodes),
        ("sampled_frames", p.summary.sampled_frames),
        ("sampled_windows", p.summary.sampled_windows),
    ])?;
    Ok((p.summary, out.uri().to_string()))
}

fn render(s: &PlanSummary, out: &str) -> String {
    let m = |f: u64| format!("{:.2}", f as f64 / 1e6);
    let h = |x: f64| thousands(x.round() as u64);
    let mut rows: Vec<Vec<String>> = s.sources.iter().map(|r| source_row(r, m, h)).collect();
    let sum_u = |f: fn(&wamdata_manifests::plan::SourceSummary) -> u64| {
        s.sources.iter().map(f).sum::<u64>()
    };
    let sum_f = |f: fn(&wamdata_manifests::plan::SourceSummary) -> f64| {
        s.sources.iter().map(f).sum::<f64>()
    };
    rows.push(vec![
        "total".into(),
        String::new(),
        sum_u(|r| r.n_embodiments).to_string(),
        String::new(),
        String::new(),
        m(sum_u(|r| r.raw_frames)),
        h(sum_f(|r| r.raw_hours)),
        m(sum_u(|r| r.curated_frames)),
        h(sum_f(|r| r.curated_hours)),
        m(sum_u(|r| r.sampled_frames)),
        h(sum_f(|r| r.sampled_hours)),
        "100.0".into(),
        "100.0".into(),
    ]);
    let mut text = format!(
        "mixture plan → {out}\n{} episodes, {} frames, {} clip windows selected\n\n",
        thousands(s.sampled_episodes),
        thousands(s.sampled_frames),
        thousands(s.sampled_windows)
    );
    text.push_str(&output::table(
        &[
            "source",
            "type",
            "#emb",
            "fps",
            "coverage",
            "full M",
            "full h",
            "curated M",
            "curated h",
            "sampled M",
            "sampled h",
            "frame %",
            "sample %",
        ],
        &rows,
        &[2, 3, 5, 6, 7, 8, 9, 10, 11, 12],
    ));
    for w in &s.warnings {
        text.push_str(&format!("warning: {w}\n"));
    }
    text
}
