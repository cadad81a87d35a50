//! `wamdata card --plan PLAN --shards SHARDS --out CARD [--licenses licenses.toml]`: the dataset
//! card of a shard set (SPEC §8, issue 13): a Hugging Face style `README.md` with YAML front
//! matter, `croissant.json` (Croissant 1.0 JSON-LD describing the index and shard files and the
//! segment fields), PNG plots under `plots/`, and `wamdata.json`.
//!
//! The curated manifest (its `report.json`) and the episode manifest (slot fill) are found through
//! the lineage (the shard set's and the plan's `wamdata.json`), or given with `--curated` and
//! `--episodes`. Same inputs → byte-identical card. The layout and every section are documented in
//! docs/card.md; the logic is `wamdata_report::card` (report/src/card/). [`write`] is the entry
//! point `wamdata demo` calls.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::GlobalArgs;
use crate::output;
use crate::progress::Bar;

/// `wamdata card` arguments.
#[derive(Debug, Args)]
pub(crate) struct CardArgs {
    /// The mixture plan directory the shards were written from (plan.parquet, plan.json).
    #[arg(long, value_name = "DIR")]
    plan: String,
    /// The shard-set directory (index.json, index.parquet, shards/).
    #[arg(long, value_name = "DIR")]
    shards: String,
    /// The card directory to write (README.md, croissant.json, plots/, wamdata.json).
    #[arg(long, value_name = "DIR")]
    out: String,
    /// Per-source licenses (TOML, `[sources.NAME]` with license, name, url, note); entries
    /// replace the built-in table's.
    #[arg(long, value_name = "FILE")]
    licenses: Option<PathBuf>,
    /// The curated manifest directory (its report.json); found through the lineage when omitted.
    #[arg(long, value_name = "DIR")]
    curated: Option<String>,
    /// The episode manifest directory (slot fill); found through the lineage when omitted.
    #[arg(long, value_name = "DIR")]
    episodes: Option<String>,
    /// Prefix of the files' `contentUrl` in croissant.json (default: paths relative to the
    /// shard-set root, where the card is meant to be published).
    #[arg(long, value_name = "URL")]
    base_url: Option<String>,
}

pub(crate) use wamdata_report::card::CardSummary;

/// A card write as `wamdata card` and `wamdata demo` ask for it: the inputs of
/// [`wamdata_report::card::CardRequest`] and whether a progress bar is drawn.
#[derive(Debug, Clone, Default)]
pub(crate) struct CardRequest<'a> {
    /// The plan directory.
    pub(crate) plan: &'a str,
    /// The shard-set directory.
    pub(crate) shards: &'a str,
    /// The card directory.
    pub(crate) out: &'a str,
    /// A licenses TOML replacing entries of the built-in table.
    pub(crate) licenses: Option<&'a Path>,
    /// The curated manifest, when not found through the lineage.
    pub(crate) curated: Option<&'a str>,
    /// The episode manifest, when not found through the lineage.
    pub(crate) episodes: Option<&'a str>,
    /// The `contentUrl` prefix of croissant.json.
    pub(crate) base_url: Option<&'a str>,
    /// No progress bar.
    pub(crate) quiet: bool,
}

pub(crate) fn run(args: CardArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let summary = write(&CardRequest {
        plan: &args.plan,
        shards: &args.shards,
        out: &args.out,
        licenses: args.licenses.as_deref(),
        curated: args.curated.as_deref(),
        episodes: args.episodes.as_deref(),
        base_url: args.base_url.as_deref(),
        quiet: global.quiet,
    })?;
    for w in &summary.warnings {
        tracing::warn!("{w}");
    }
    if global.json {
        return output::print_json(&summary);
    }
    output::print(&render(&summary))?;
    Ok(())
}

/// Writes the dataset card of `req` through `wamdata_report::card::write`, drawing its progress
/// unless `req.quiet`; the entry point `wamdata demo` calls.
pub(crate) fn write(req: &CardRequest<'_>) -> anyhow::Result<CardSummary> {
    let request = wamdata_report::card::CardRequest {
        plan: req.plan,
        shards: req.shards,
        out: req.out,
        licenses: req.licenses,
        curated: req.curated,
        episodes: req.episodes,
        base_url: req.base_url,
    };
    wamdata_report::card::write(&request, &Bar::new(req.quiet))
}

fn render(s: &CardSummary) -> String {
    let mut text = format!(
        "dataset card → {}\n{} sources, {} shards, {} clip windows; set digest {}\n",
        s.out,
        s.sources.len(),
        output::thousands(s.n_shards),
        output::thousands(s.n_windows),
        s.set_digest
    );
    for f in &s.files {
        text.push_str(&format!("  {f}\n"));
    }
    for w in &s.warnings {
        text.push_str(&format!("warning: {w}\n"));
    }
    text
}
