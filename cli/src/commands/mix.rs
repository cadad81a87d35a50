//! `wamdata mix`: curated manifest + recipe → mixture plan (`plan.parquet`, `plan.json`,
//! `wamdata.json`) and the recipe's data table.
//!
//! `--json` prints `plan.json` (the `PlanSummary` of `wamdata_manifests::plan`).

use std::path::PathBuf;

use clap::Args;
use wamdata_manifests::plan::PlanSummary;
use wamdata_manifests::progress::NoProgress;
use wamdata_mixture::MixRequest;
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

/// Plans the mixture of the curated manifest `input` into `out` (also used by `wamdata demo`):
/// [`wamdata_mixture::run`]; logs the plan's warnings and returns the plan summary and the
/// output's URI. `--out` holding another artifact is refused before anything is read, unless
/// `force`.
pub(crate) fn write(
    input: &str,
    recipe_path: Option<&std::path::Path>,
    seed: Option<u64>,
    out: &str,
    force: bool,
) -> anyhow::Result<(PlanSummary, String)> {
    let request = MixRequest {
        input: input.to_string(),
        recipe: recipe_path.map(std::path::Path::to_path_buf),
        seed,
        out: out.to_string(),
        force,
    };
    let s = wamdata_mixture::run(&request, &NoProgress)?;
    for w in &s.plan.warnings {
        tracing::warn!("{w}");
    }
    Ok((s.plan, s.out))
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
