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
//! `--cache` (default `$XDG_CACHE_HOME/wamdata/stage`) by `wamdata_ingest::stage` before the
//! sources are built; `wamdata.json` keeps the config as written (the URLs) and lists each staged
//! root as an input (its URL, total bytes and the BLAKE3 of its listing).
//!
//! `--json` prints the `IngestSummary` of `wamdata_ingest::run`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use wamdata_ingest::config::SourcesFile;
use wamdata_ingest::run::{IngestSummary, SkippedSource, ingest};
use wamdata_ingest::source::{Source, SourceErrorKind, signals_path};
use wamdata_ingest::stage::{StageReport, default_cache_dir, is_remote_root, stage_root};
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest, InputDigest, digest};
use wamdata_manifests::artifact_io::{ArtifactWriter, Staging};
use wamdata_manifests::episode::{EPISODES_FILE, EPISODES_TABLE, write_episodes_with_sub_tasks};
use wamdata_manifests::index_map::INDEX_MAPS_FILE;
use wamdata_manifests::rejects::{REJECTS_FILE, REJECTS_TABLE, write_rejects};
use wamdata_manifests::signals::{SIGNALS_TABLE, write_signals};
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

/// [`write`] with every option.
pub(crate) fn write_with(
    config: &Path,
    out: &str,
    options: &IngestOptions,
) -> anyhow::Result<(IngestSummary, String)> {
    let text = std::fs::read_to_string(config)
        .with_context(|| format!("cannot read the sources config {}", config.display()))?;
    let config_name = config.display().to_string();
    let file = SourcesFile::parse(&text, &config_name)?;
    let config_dir = config
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                p.to_path_buf()
            }
        })
        .unwrap_or_else(|| PathBuf::from("."));

    // the output is checked before any work, so a refusal costs nothing
    let final_out = Location::parse(out)?;
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Episodes,
        "ingest",
        env!("CARGO_PKG_VERSION"),
        serde_json::to_value(&file)?,
    );
    manifest.inputs = vec![InputDigest {
        uri: config
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into()),
        bytes: text.len() as u64,
        blake3: digest(text.as_bytes()),
    }];
    let mut target = ArtifactWriter::create(&final_out, manifest, Staging::Swap, options.force)?;

    let bar = Bar::new(options.quiet);
    let mut staged: Vec<StageReport> = Vec::new();
    let mut sources: Vec<Box<dyn Source>> = Vec::new();
    let mut skipped = Vec::new();
    for s in &file.sources {
        let mut s = s.clone();
        let common = s.common();
        if is_remote_root(&common.root) {
            let cache = match &options.cache {
                Some(c) => c.clone(),
                None => default_cache_dir().ok_or_else(|| {
                    anyhow::anyhow!(
                        "source '{}' has a remote root but neither --cache nor \
                         $XDG_CACHE_HOME / $HOME is set; pass --cache DIR",
                        common.name
                    )
                })?,
            };
            let report = stage_root(&common.name, s.kind(), &common.root, &cache, &bar)?;
            tracing::info!(
                source = %common.name,
                url = %common.root,
                local = %report.local_root.display(),
                fetched = report.fetched_objects,
                reused = report.reused_objects,
                "remote root staged"
            );
            s.set_root(report.local_root.display().to_string());
            staged.push(report);
        }
        match s.build(&config_dir) {
            Ok(src) => sources.push(src),
            Err(e) if e.kind == SourceErrorKind::Unsupported => {
                tracing::warn!("skipping: {e}");
                skipped.push(SkippedSource {
                    source: common.name,
                    kind: s.kind().to_string(),
                    message: e.message.clone(),
                });
            }
            Err(e) => return Err(e.into()),
        }
    }

    // a staged root: its URL (the provenance), its bytes, the digest of what was listed
    for r in &staged {
        target.add_input(InputDigest {
            uri: r.url.clone(),
            bytes: r.bytes,
            blake3: r.listing_blake3.clone(),
        });
    }
    let sink = |t: &wamdata_manifests::signals::SignalTable| -> Result<(), String> {
        let rel = signals_path(&t.episode_id);
        let bytes = write_signals(t, &rel).map_err(|e| e.to_string())?;
        target
            .put_table(&rel, bytes, SIGNALS_TABLE, t.len() as u64)
            .map_err(|e| e.to_string())
    };
    let result = ingest(&sources, &bar, &sink)?;

    let episodes_bytes =
        write_episodes_with_sub_tasks(&result.episodes, &result.sub_tasks, EPISODES_FILE)?;
    let rejects_bytes = write_rejects(&result.rejects, REJECTS_FILE)?;
    let mut summary = result.summary(skipped);
    summary.staged_roots = staged.clone();
    target.put_table(
        EPISODES_FILE,
        episodes_bytes,
        EPISODES_TABLE,
        result.episodes.len() as u64,
    )?;
    target.put_table(
        REJECTS_FILE,
        rejects_bytes,
        REJECTS_TABLE,
        result.rejects.len() as u64,
    )?;
    target.put(INDEX_MAPS_FILE, result.index_maps.to_json_bytes())?;
    target.sort_outputs()?;
    target.finish([
        ("episodes", summary.episodes),
        ("rejects", summary.rejects),
        ("frames", summary.frames),
        ("uncovered_frames", summary.uncovered_frames),
        ("skipped_sources", summary.skipped_sources.len() as u64),
        (
            "sub_tasks",
            result.sub_tasks.values().map(|v| v.len() as u64).sum(),
        ),
    ])?;
    Ok((summary, final_out.uri().to_string()))
}

fn render(s: &IngestSummary, out: &str) -> String {
    let h = |x: f64| format!("{x:.3}");
    let row = |r: &wamdata_ingest::run::SubDatasetSummary, sub: String| {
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
