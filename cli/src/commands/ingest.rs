//! `wamdata ingest --config sources.toml --out DIR`: sources → episode manifest
//! (`episodes.parquet`, `rejects.parquet`, `signals/<episode_id>.parquet`, `index_maps.json` —
//! the declarations of the index maps the rows name — and `wamdata.json`).
//!
//! Every listed episode ends in the episode table or the rejects table. Episodes are read in
//! parallel (rayon, `--threads`); the tables are sorted by episode id, so the output is
//! byte-identical whatever the thread count. A source of a kind without a reader is skipped
//! with a warning and listed under `skipped_sources` (none today: every `SourceConfig` kind
//! builds); any other source-level failure (a missing root, an unreadable info.json) stops the
//! run.
//!
//! The output directory: a local `--out` is built in a temporary sibling directory
//! (`.<name>.ingest-<pid>`) and renamed into place when complete, so a failed or killed run never
//! leaves a half-written or half-replaced manifest. An existing `--out` is replaced only when it
//! is empty or an earlier `wamdata ingest` output (its `wamdata.json` says so); any other
//! non-empty directory is refused unless `--force`. The old directory is moved aside, the new one
//! renamed in, then the old one removed: a crash between the two renames leaves `--out` absent
//! and both trees beside it, never a mix. An object-store `--out` has no directory rename: its
//! objects are written in place (each one atomically, `wamdata.json` last), the same refusal
//! applies, and objects of an earlier run that this run does not write are left there.
//!
//! Remote roots (`root = "s3://…"`, `gs://`, `az://`, `https://`, `file://`) are staged into
//! `--cache` (default `$XDG_CACHE_HOME/wamdata/stage`) by `wamdata_ingest::remote` before the
//! sources are built; `wamdata.json` keeps the config as written (the URLs) and lists each staged
//! root as an input (its URL, total bytes and the BLAKE3 of its listing).
//!
//! The work is `wamdata_ingest::run`; this module parses the flags, calls it and renders its
//! `IngestSummary` (`--json`: the summary as JSON).

use std::path::{Path, PathBuf};

use clap::Args;
use wamdata_ingest::run::SubDatasetSummary;
use wamdata_ingest::{IngestRequest, IngestSummary};
use wamdata_manifests::store::Location;

use crate::GlobalArgs;
use crate::output::{self, thousands};
use crate::progress::Bar;

/// `wamdata ingest` arguments.
#[derive(Debug, Args)]
pub(crate) struct IngestArgs {
    /// The sources config (TOML; roots are relative to it).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// The episode-manifest directory to write (replaced as a whole when complete).
    #[arg(long, value_name = "DIR")]
    out: String,
    /// Replace `--out` even when it is a non-empty directory that is not an earlier ingest output.
    #[arg(long)]
    force: bool,
    /// Where remote roots are staged (default: $XDG_CACHE_HOME/wamdata/stage, else
    /// ~/.cache/wamdata/stage). Staged objects whose size matches are reused.
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// Exit 0 even when a source contributes no episode (it listed none, or every one was
    /// rejected) or the manifest has no episode at all; without it such a run exits 4.
    #[arg(long)]
    allow_empty: bool,
}

/// How `write_with` runs.
#[derive(Debug, Clone, Default)]
pub(crate) struct IngestOptions {
    /// No progress bar.
    pub quiet: bool,
    /// Replace a non-empty `--out` that is not an earlier ingest output.
    pub force: bool,
    /// The staging cache for remote roots.
    pub cache: Option<PathBuf>,
}

pub(crate) fn run(args: IngestArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let options = IngestOptions {
        quiet: global.quiet,
        force: args.force,
        cache: args.cache.clone(),
    };
    let (summary, uri) = write_with(&args.config, &args.out, &options)?;
    if global.json {
        output::print_json(&summary)?;
    } else {
        output::print(&render(&summary, &uri))?;
    }
    if args.allow_empty {
        for e in &summary.empty_sources {
            tracing::warn!("{e} (accepted: --allow-empty)");
        }
        return Ok(());
    }
    refuse_empty(&summary, &uri)
}

/// The error (exit code 4) of a run in which a source contributes no episode, or that wrote no
/// episode at all. The manifest is written all the same, so its rejects can be read.
pub(crate) fn refuse_empty(summary: &IngestSummary, uri: &str) -> anyhow::Result<()> {
    if summary.empty_sources.is_empty() && summary.episodes > 0 {
        return Ok(());
    }
    let mut lines: Vec<String> = summary
        .empty_sources
        .iter()
        .map(ToString::to_string)
        .collect();
    if lines.is_empty() {
        lines.push("no source was read".into());
    }
    Err(crate::exit::NothingProduced {
        message: format!(
            "{}; the manifest with its rejects is in {uri} (rejects.parquet); fix the config \
             or the data, or pass --allow-empty to accept it",
            lines.join("; ")
        ),
    }
    .into())
}

/// Ingests the sources of `config` into `out` (also used by `wamdata demo`); returns the summary
/// and the output's URI.
pub(crate) fn write(
    config: &Path,
    out: &str,
    quiet: bool,
) -> anyhow::Result<(IngestSummary, String)> {
    write_with(
        config,
        out,
        &IngestOptions {
            quiet,
            ..IngestOptions::default()
        },
    )
}

/// [`write`] with every option: [`wamdata_ingest::run`] with a progress bar unless `quiet`.
pub(crate) fn write_with(
    config: &Path,
    out: &str,
    options: &IngestOptions,
) -> anyhow::Result<(IngestSummary, String)> {
    let request = IngestRequest {
        config: config.to_path_buf(),
        out: out.to_string(),
        force: options.force,
        cache: options.cache.clone(),
    };
    let summary = wamdata_ingest::run(&request, &Bar::new(options.quiet))?;
    Ok((summary, Location::parse(out)?.uri().to_string()))
}

fn render(s: &IngestSummary, out: &str) -> String {
    let h = |x: f64| format!("{x:.3}");
    let row = |r: &SubDatasetSummary, sub: String| {
        vec![
            r.source.clone(),
            sub,
            thousands(r.episodes),
            thousands(r.frames),
            h(r.hours),
            thousands(r.rejects),
        ]
    };
    let mut rows: Vec<Vec<String>> = Vec::new();
    for src in &s.sources {
        let subs: Vec<_> = s
            .sub_datasets
            .iter()
            .filter(|d| d.source == src.source)
            .collect();
        for d in &subs {
            rows.push(row(d, d.sub_dataset.clone()));
        }
        if subs.len() > 1 {
            rows.push(row(src, "(all)".into()));
        }
    }
    rows.push(vec![
        "total".into(),
        String::new(),
        thousands(s.episodes),
        thousands(s.frames),
        h(s.hours),
        thousands(s.rejects),
    ]);
    let mut text = format!(
        "episode manifest → {out}\n{} episodes, {} frames at the target rates, {} rejected\n\n",
        thousands(s.episodes),
        thousands(s.frames),
        thousands(s.rejects)
    );
    text.push_str(&output::table(
        &[
            "source",
            "sub-dataset",
            "episodes",
            "frames",
            "hours",
            "rejects",
        ],
        &rows,
        &[2, 3, 4, 5],
    ));
    if !s.rejects_by_reason.is_empty() {
        text.push('\n');
        let rows: Vec<Vec<String>> = s
            .rejects_by_reason
            .iter()
            .map(|(k, v)| vec![k.clone(), thousands(*v)])
            .collect();
        text.push_str(&output::table(&["reject reason", "episodes"], &rows, &[1]));
    }
    for r in &s.staged_roots {
        text.push_str(&format!(
            "staged {} ({} objects, {} bytes; {} fetched, {} reused) → {}\n",
            r.url,
            thousands(r.objects),
            thousands(r.bytes),
            thousands(r.fetched_objects),
            thousands(r.reused_objects),
            r.local_root.display()
        ));
    }
    for d in s.sub_datasets.iter().filter(|d| d.fully_masked) {
        text.push_str(&format!(
            "note: {}/{} has no index map: its action and state are fully masked (native columns \
             kept), so it trains the world stream only; declare an index_map to use its actions\n",
            d.source, d.sub_dataset
        ));
    }
    for k in &s.skipped_sources {
        text.push_str(&format!(
            "warning: source '{}' (kind {}) skipped: {}\n",
            k.source, k.kind, k.message
        ));
    }
    text
}
