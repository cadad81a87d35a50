//! `wamdata shard --plan PLAN --out SHARDS [--config shard.toml] [--episodes EPISODES]`: mixture
//! plan → shard set (shards + `index.json` + `index.parquet` + `wamdata.json`, SPEC §6,
//! docs/shard-format.md); `wamdata shard verify SHARDS [--order]`: every checksum, and with
//! `--order` a full epoch proving every window appears exactly once (exit code 3 when a check
//! fails, naming the file).
//!
//! The episode manifest is `--episodes`, or found through the lineage: the plan's `wamdata.json`
//! names the curated directory it was made from, whose `wamdata.json` names the episode
//! manifest. `--json` prints the [`ShardSummary`] (write) or the `VerifyReport` (verify).
//! [`write`] is the entry point `wamdata demo` can call.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde::Serialize;
use wamdata_manifests::artifact::{
    ARTIFACT_FILE, ArtifactKind, ArtifactManifest, InputDigest, OutputFile, digest,
};
use wamdata_manifests::artifact_io::{Artifact, ArtifactWriter, Staging, read_checked};
use wamdata_manifests::curated::{CURATED_FILE, read_curated};
use wamdata_manifests::episode::{EPISODES_FILE, read_episodes};
use wamdata_manifests::index_map::{INDEX_MAPS_FILE, IndexMapCatalog};
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PlanSummary, read_plan};
use wamdata_manifests::progress::Progress;
use wamdata_manifests::store::Location;
use wamdata_mixture::check_plan;
use wamdata_shards::index::{INDEX_JSON, INDEX_PARQUET, SEGMENTS_TABLE, ShardSetIndex};
use wamdata_shards::{ShardConfig, VerifyReport, WriteInputs, verify, write_shard_set};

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

/// What `wamdata shard` prints with `--json`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ShardSummary {
    /// The shard set written.
    pub(crate) out: String,
    /// Episodes read.
    pub(crate) n_episodes: u64,
    /// Shard files.
    pub(crate) n_shards: u64,
    /// Segments stored.
    pub(crate) n_segments: u64,
    /// Planned segments too short for a window (not stored).
    pub(crate) n_skipped_segments: u64,
    /// Frames stored.
    pub(crate) n_frames: u64,
    /// Windows (samples per epoch).
    pub(crate) n_windows: u64,
    /// Bytes of the shard files.
    pub(crate) shard_bytes: u64,
    /// Shard bytes per stored frame.
    pub(crate) bytes_per_frame: f64,
    /// The source videos' bytes per used frame (all cameras of the canvas together).
    pub(crate) source_bytes_per_frame: f64,
    /// Wall time of the write, seconds.
    pub(crate) seconds: f64,
    /// Frames written per second.
    pub(crate) frames_per_s: f64,
    /// The digest of the whole set.
    pub(crate) set_digest: String,
    /// Per source: shards, segments, frames, windows, bytes.
    pub(crate) sources: Vec<wamdata_shards::index::SourceEntry>,
}

pub(crate) fn run(args: ShardArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    if let Some(ShardAction::Verify(v)) = args.action {
        return run_verify(v, global);
    }
    let (Some(plan), Some(out)) = (args.plan.as_deref(), args.out.as_deref()) else {
        bail!("wamdata shard needs --plan and --out (or the verify subcommand)");
    };
    super::refuse_foreign_output(out, ArtifactKind::Shards, args.force)?;
    let bar = Bar::new(global.quiet);
    let summary = write(
        plan,
        out,
        args.config.as_deref(),
        args.episodes.as_deref(),
        &bar,
    )?;
    if global.json {
        return output::print_json(&summary);
    }
    output::print(&render(&summary))?;
    Ok(())
}

/// Finds the episode manifest directory from the plan's lineage.
fn resolve_episodes(plan_dir: &Location) -> anyhow::Result<Location> {
    let curated = follow_lineage(plan_dir, CURATED_FILE)?;
    follow_lineage(&curated, EPISODES_FILE)
}

/// The input of the artifact at `dir` (its `wamdata.json` inputs) that holds the file `want`.
fn follow_lineage(dir: &Location, want: &str) -> anyhow::Result<Location> {
    let artifact = Artifact::open(dir, None).with_context(|| {
        format!(
            "cannot read {}/{ARTIFACT_FILE} to find the inputs (pass --episodes)",
            dir.uri().trim_end_matches('/')
        )
    })?;
    artifact
        .input_holding(want)
        .map_err(|e| anyhow::anyhow!("{e}; pass --episodes"))
}

/// Writes the shard set of the plan at `plan` into `out` (also the entry point for `wamdata
/// demo`): resolves the episode manifest (`episodes`, or the plan's lineage), reads the config
/// (`config`, or the defaults), writes shards, index and `wamdata.json`, and returns the summary.
pub(crate) fn write(
    plan: &str,
    out: &str,
    config: Option<&Path>,
    episodes: Option<&str>,
    progress: &dyn Progress,
) -> anyhow::Result<ShardSummary> {
    let t0 = Instant::now();
    let cfg = match config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the shard config {}", p.display()))?;
            ShardConfig::from_toml_str(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => ShardConfig::default(),
    };
    let plan_dir = Location::parse(plan)?;
    // every file read is checked against the wamdata.json of its directory (a mixed directory
    // is refused naming the file)
    let plan_loc = plan_dir.join(PLAN_FILE)?;
    let plan_bytes = read_checked(&plan_dir, PLAN_FILE)?;
    let records = read_plan(plan_bytes.clone(), plan_loc.uri())?;
    let summary_loc = plan_dir.join(PLAN_SUMMARY_FILE)?;
    let plan_summary: PlanSummary =
        serde_json::from_slice(&read_checked(&plan_dir, PLAN_SUMMARY_FILE)?)
            .with_context(|| format!("{}: not a plan summary", summary_loc.uri()))?;
    // The plan must only name what its curated manifest kept (a plan is a file: it can be
    // edited or paired with another manifest), checked before anything is written.
    match follow_lineage(&plan_dir, CURATED_FILE) {
        Ok(curated_dir) => {
            let c_loc = curated_dir.join(CURATED_FILE)?;
            let curated = read_curated(read_checked(&curated_dir, CURATED_FILE)?, c_loc.uri())?;
            check_plan(&records, &curated).map_err(|e| {
                anyhow::anyhow!("{}: {e} (curated manifest {})", plan_loc.uri(), c_loc.uri())
            })?;
        }
        Err(e) if episodes.is_none() => return Err(e),
        Err(e) => tracing::warn!("the plan is not checked against its curated manifest: {e}"),
    }
    let episodes_dir = match episodes {
        Some(e) => Location::parse(e)?,
        None => resolve_episodes(&plan_dir)?,
    };
    let ep_loc = episodes_dir.join(EPISODES_FILE)?;
    let ep_bytes = read_checked(&episodes_dir, EPISODES_FILE)?;
    let ep_rows = read_episodes(ep_bytes.clone(), ep_loc.uri())?;
    // the declarations of the rows' index maps (a manifest written before ingest recorded them
    // has none: the shard index then carries none, and predict needs --sources)
    let maps_loc = episodes_dir.join(INDEX_MAPS_FILE)?;
    let index_maps = if maps_loc.exists()? {
        let b = read_checked(&episodes_dir, INDEX_MAPS_FILE)?;
        Some(IndexMapCatalog::from_json_bytes(&b, maps_loc.uri()).map_err(anyhow::Error::msg)?)
    } else {
        tracing::warn!(
            "{}: not found; the shard index records no index maps",
            maps_loc.uri()
        );
        None
    };

    let out_loc = Location::parse(out)?;
    let Some(out_dir) = out_loc.as_local().map(Path::to_path_buf) else {
        bail!("{out}: the shard set must be written to a local directory in this version");
    };
    let inputs = WriteInputs {
        plan: &records,
        geometry: plan_summary.geometry,
        episodes: &ep_rows,
        episodes_dir: &episodes_dir,
        index_maps: index_maps.as_ref(),
    };
    let s = write_shard_set(&inputs, &cfg, &out_dir, progress)?;
    let index = &s.index;

    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Shards,
        "shard",
        env!("CARGO_PKG_VERSION"),
        serde_json::json!({ "shard": cfg, "geometry": plan_summary.geometry }),
    );
    manifest.inputs = vec![
        InputDigest {
            uri: plan.to_string(),
            bytes: plan_bytes.len() as u64,
            blake3: digest(&plan_bytes),
        },
        InputDigest {
            uri: episodes.map_or_else(|| episodes_dir.uri().to_string(), str::to_string),
            bytes: ep_bytes.len() as u64,
            blake3: digest(&ep_bytes),
        },
    ];
    // the shard writer publishes its own files (an earlier set stays whole until then); the
    // refusal of a foreign --out was made before any work
    let w = ArtifactWriter::create(&out_loc, manifest, Staging::InPlace, true)?;
    let index_json = std::fs::read(out_dir.join(INDEX_JSON))
        .with_context(|| format!("cannot read back {INDEX_JSON}"))?;
    w.record(OutputFile::of(INDEX_JSON, &index_json))?;
    w.record(OutputFile {
        path: INDEX_PARQUET.into(),
        table: Some(format!(
            "{}/{}",
            SEGMENTS_TABLE.name, SEGMENTS_TABLE.version
        )),
        rows: Some(index.segments.rows),
        bytes: index.segments.bytes,
        blake3: index.segments.blake3.clone(),
    })?;
    for sh in &index.shards {
        w.record(OutputFile {
            path: sh.file.clone(),
            table: None,
            rows: None,
            bytes: sh.bytes,
            blake3: sh.blake3.clone(),
        })?;
    }
    w.finish([
        ("episodes", s.n_episodes),
        ("shards", index.shards.len() as u64),
        ("segments", index.n_segments),
        ("frames", index.n_frames),
        ("windows", index.n_windows),
        ("shard_bytes", index.shard_bytes),
        ("skipped_segments", s.n_skipped_segments),
    ])?;
    let seconds = t0.elapsed().as_secs_f64();
    Ok(summarise(&s, index, out_loc.uri(), seconds))
}

fn summarise(
    s: &wamdata_shards::WriteSummary,
    index: &ShardSetIndex,
    out: &str,
    seconds: f64,
) -> ShardSummary {
    let frames = index.n_frames.max(1) as f64;
    ShardSummary {
        out: out.to_string(),
        n_episodes: s.n_episodes,
        n_shards: index.shards.len() as u64,
        n_segments: index.n_segments,
        n_skipped_segments: s.n_skipped_segments,
        n_frames: index.n_frames,
        n_windows: index.n_windows,
        shard_bytes: index.shard_bytes,
        bytes_per_frame: index.shard_bytes as f64 / frames,
        source_bytes_per_frame: s.source_bytes_estimate / frames,
        seconds,
        frames_per_s: index.n_frames as f64 / seconds.max(1e-9),
        set_digest: index.set_digest.clone(),
        sources: index.sources.clone(),
    }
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
