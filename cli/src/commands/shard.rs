//! `wamdata shard --plan PLAN --out SHARDS [--config shard.toml] [--episodes EPISODES]`: mixture
//! plan → shard set (shards + `index.json` + `index.parquet` + `wamdata.json`, SPEC §6,
//! docs/shard-format.md); `wamdata shard verify SHARDS [--order]`: every checksum, and with
//! `--order` a full epoch proving every window appears exactly once (exit code 3 when a check
//! fails, naming the file).
//!
//! The stage is [`wamdata_shards::run`] (the episode manifest is `--episodes`, or found through
//! the plan's lineage). `--json` prints the [`ShardSummary`] (write) or the `VerifyReport`
//! (verify). [`write`] is the entry point `wamdata demo` can call.

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::{Args, Subcommand};
use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactKind, ArtifactManifest};
use wamdata_manifests::progress::Progress;
use wamdata_mixture::check_plan;
use wamdata_shards::index::INDEX_JSON;
use wamdata_shards::{ShardRequest, ShardSummary, VerifyReport, verify};

use crate::GlobalArgs;
use crate::exit;
use crate::output::{self, thousands};
use crate::progress::Bar;

/// `wamdata shard` arguments.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub(crate) struct ShardArgs {
    #[command(subcommand)]
    action: Option<ShardAction>,
    /// The mixture plan directory (plan.parquet, plan.json, wamdata.json).
    #[arg(long, value_name = "DIR", required = true)]
    plan: Option<String>,
    /// The shard-set directory to write (local).
    #[arg(long, value_name = "DIR", required = true)]
    out: Option<String>,
    /// Shard settings (TOML: max_shard_bytes, jpeg_quality, [canvas]); defaults when omitted.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The episode manifest directory; found through the plan's lineage when omitted.
    #[arg(long, value_name = "DIR")]
    episodes: Option<String>,
    /// Write into `--out` even when it holds another stage's artifact (its wamdata.json).
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Subcommand)]
enum ShardAction {
    /// Check every checksum of a shard set; with --order, prove one epoch visits every window
    /// exactly once. Exit code 3 when a check fails.
    Verify(VerifyArgs),
}

#[derive(Debug, Args)]
struct VerifyArgs {
    /// The shard-set directory.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Also enumerate a full epoch of the order.
    #[arg(long)]
    order: bool,
    /// The order's seed (with --order).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The epoch (with --order).
    #[arg(long, default_value_t = 0)]
    epoch: u64,
    /// Batch size of the per-batch source-share figure (with --order).
    #[arg(long, default_value_t = 3072)]
    batch: u64,
}

pub(crate) fn run(args: ShardArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    if let Some(ShardAction::Verify(v)) = args.action {
        return run_verify(v, global);
    }
    let (Some(plan), Some(out)) = (args.plan.as_deref(), args.out.as_deref()) else {
        bail!("wamdata shard needs --plan and --out (or the verify subcommand)");
    };
    let summary = wamdata_shards::run(
        &request(
            plan,
            out,
            args.config.as_deref(),
            args.episodes.as_deref(),
            args.force,
        ),
        &Bar::new(global.quiet),
    )?;
    if global.json {
        return output::print_json(&summary);
    }
    output::print(&render(&summary))?;
    Ok(())
}

fn request(
    plan: &str,
    out: &str,
    config: Option<&Path>,
    episodes: Option<&str>,
    force: bool,
) -> ShardRequest {
    ShardRequest {
        plan: plan.to_string(),
        out: out.to_string(),
        config: config.map(Path::to_path_buf),
        episodes: episodes.map(str::to_string),
        force,
        check_plan: |plan, curated| check_plan(plan, curated).map_err(|e| e.to_string()),
    }
}

/// Writes the shard set of the plan at `plan` into `out` (the entry point for `wamdata demo`;
/// `out` is not checked for another stage's artifact): [`wamdata_shards::run`].
pub(crate) fn write(
    plan: &str,
    out: &str,
    config: Option<&Path>,
    episodes: Option<&str>,
    progress: &dyn Progress,
) -> anyhow::Result<ShardSummary> {
    Ok(wamdata_shards::run(
        &request(plan, out, config, episodes, true),
        progress,
    )?)
}

fn render(s: &ShardSummary) -> String {
    let mut text = format!(
        "shard set → {}\n{} shards, {} segments of {} episodes, {} frames, {} clip windows\n\
         {:.0} bytes per frame (source videos: {:.0}); {:.0} frames/s\n\n",
        s.out,
        thousands(s.n_shards),
        thousands(s.n_segments),
        thousands(s.n_episodes),
        thousands(s.n_frames),
        thousands(s.n_windows),
        s.bytes_per_frame,
        s.source_bytes_per_frame,
        s.frames_per_s,
    );
    let total = s.n_windows.max(1) as f64;
    let rows: Vec<Vec<String>> = s
        .sources
        .iter()
        .map(|r| {
            vec![
                r.source.clone(),
                thousands(r.n_shards),
                thousands(r.n_segments),
                thousands(r.n_frames),
                thousands(r.n_windows),
                format!("{:.1}", 100.0 * r.n_windows as f64 / total),
                thousands(r.bytes),
            ]
        })
        .collect();
    text.push_str(&output::table(
        &[
            "source", "shards", "segments", "frames", "windows", "sample %", "bytes",
        ],
        &rows,
        &[1, 2, 3, 4, 5, 6],
    ));
    if s.n_skipped_segments > 0 {
        text.push_str(&format!(
            "{} planned segments hold no clip window and were not stored\n",
            thousands(s.n_skipped_segments)
        ));
    }
    text
}

/// Whether `dir`'s `wamdata.json` says it holds a shard set.
fn is_shard_set(dir: &Path) -> bool {
    std::fs::read(dir.join(ARTIFACT_FILE))
        .ok()
        .and_then(|b| ArtifactManifest::from_json_bytes(&b, ARTIFACT_FILE).ok())
        .is_some_and(|m| m.kind == ArtifactKind::Shards)
}

fn run_verify(v: VerifyArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let threads = rayon::current_num_threads();
    let order = v.order.then_some((v.seed, v.epoch, v.batch, threads));
    let report = match verify(&v.dir, order) {
        Ok(r) => r,
        Err(e) if v.dir.join(INDEX_JSON).exists() || is_shard_set(&v.dir) => {
            // The index exists but cannot be used, or the directory is a shard set whose index
            // is gone: a failed check, not a usage problem.
            return Err(exit::CheckFailed {
                message: e.to_string(),
            }
            .into());
        }
        Err(e) => return Err(e.into()),
    };
    if global.json {
        output::print_json(&report)?;
    } else {
        output::print(&render_verify(&v.dir, &report))?;
    }
    if !report.ok() {
        // every problem on stderr, the last as the error `main` prints, with the exit code of a
        // failed check
        let message = match report.problems.split_last() {
            Some((last, rest)) => {
                for p in rest {
                    eprintln!("error: {}: {}", p.file, p.message);
                }
                format!("{}: {}", last.file, last.message)
            }
            None => format!(
                "{}: the epoch order check failed (its figures are above)",
                v.dir.display()
            ),
        };
        return Err(exit::CheckFailed { message }.into());
    }
    Ok(())
}

fn render_verify(dir: &Path, r: &VerifyReport) -> String {
    let mut t = format!(
        "shard set {}: {} shards, {} bytes checked, {} windows\n",
        dir.display(),
        thousands(r.n_shards),
        thousands(r.bytes_checked),
        thousands(r.n_windows)
    );
    if r.problems.is_empty() {
        t.push_str("checksums: ok (every shard, index.parquet, set digest)\n");
    }
    for p in &r.problems {
        t.push_str(&format!("FAILED {}: {}\n", p.file, p.message));
    }
    if let Some(o) = &r.order {
        let c = &o.check;
        let once = c.n_duplicates == 0
            && c.n_missing == 0
            && c.n_invalid == 0
            && c.n_visited == c.n_windows;
        t.push_str(&format!(
            "order (seed {}, epoch {}): {} of {} windows visited, {} duplicates, {} missing, {} invalid — {}\n\
             per-batch source share (batch {}, {} batches): max deviation {:.2} points\n\
             consecutive pairs: same shard {:.4} (random {:.4}), same source {:.4} (random {:.4}), same episode {:.4} (random {:.4})\n",
            o.seed,
            o.epoch,
            thousands(c.n_visited),
            thousands(c.n_windows),
            c.n_duplicates,
            c.n_missing,
            c.n_invalid,
            if once { "every window exactly once" } else { "FAILED" },
            c.batch,
            c.n_batches,
            c.max_share_deviation_pp,
            c.same_shard_fraction,
            c.same_shard_baseline,
            c.same_source_fraction,
            c.same_source_baseline,
            o.same_episode_fraction,
            o.same_episode_baseline,
        ));
    }
    t
}
