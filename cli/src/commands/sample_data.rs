//! `wamdata sample-data`: the multi-source sample in native layouts, with planted defects and
//! `ground_truth.json` (docs/sample-data.md).
//!
//! `--json` prints the `SampleReport` of `wamdata_sample` (out, seed, scale, per-source counts
//! with expected outcomes, files, bytes).

use std::path::PathBuf;

use clap::Args;
use wamdata_sample::{SampleConfig, SampleReport, Scale, generate};

use crate::GlobalArgs;
use crate::output::{self, thousands};

/// `wamdata sample-data` arguments.
#[derive(Debug, Args)]
pub(crate) struct SampleDataArgs {
    /// The directory to write (must not exist unless --force).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// tiny (tests, < 30 s), small (the demo), medium (benchmarks, ≥ 10 min of video).
    #[arg(long, default_value = "small", value_parser = ["tiny", "small", "medium"])]
    scale: String,
    /// Replace the output directory if it exists.
    #[arg(long)]
    force: bool,
}

pub(crate) fn run(args: SampleDataArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let scale = Scale::parse(&args.scale).expect("clap checked the scale");
    let report = write(&args.out, args.seed, scale, args.force)?;
    if global.json {
        return output::print_json(&report);
    }
    output::print(&render(&report))?;
    Ok(())
}

/// Generates the sample (also used by `wamdata demo`).
pub(crate) fn write(
    out: &std::path::Path,
    seed: u64,
    scale: Scale,
    force: bool,
) -> anyhow::Result<SampleReport> {
    tracing::info!(out = %out.display(), seed, scale = scale.name(), "writing the sample");
    Ok(generate(&SampleConfig {
        out: out.to_path_buf(),
        seed,
        scale,
        force,
    })?)
}

pub(crate) fn render(r: &SampleReport) -> String {
    let mut rows: Vec<Vec<String>> = r
        .sources
        .iter()
        .map(|s| {
            vec![
                s.source.clone(),
                s.n_episodes.to_string(),
                thousands(s.n_frames),
                format!("{:.1}", s.seconds / 60.0),
                s.outcomes[0].to_string(),
                s.outcomes[1].to_string(),
                s.outcomes[2].to_string(),
                s.outcomes[3].to_string(),
            ]
        })
        .collect();
    let total = |f: fn(&wamdata_sample::SourceReport) -> usize| {
        r.sources.iter().map(f).sum::<usize>().to_string()
    };
    rows.push(vec![
        "total".into(),
        total(|s| s.n_episodes),
        thousands(r.sources.iter().map(|s| s.n_frames).sum()),
        format!(
            "{:.1}",
            r.sources.iter().map(|s| s.seconds).sum::<f64>() / 60.0
        ),
        total(|s| s.outcomes[0]),
        total(|s| s.outcomes[1]),
        total(|s| s.outcomes[2]),
        total(|s| s.outcomes[3]),
    ]);
    let table = output::table(
        &[
            "source", "episodes", "frames", "minutes", "kept", "trimmed", "dropped", "rejected",
        ],
        &rows,
        &[1, 2, 3, 4, 5, 6, 7],
    );
    format!(
        "sample ({} scale, seed {}) written to {}: {} files, {:.1} MB\nexpected outcomes are in ground_truth.json; defects are described in docs/sample-data.md\n\n{table}",
        r.scale,
        r.seed,
        r.out.display(),
        r.n_files,
        r.bytes as f64 / 1e6
    )
}
