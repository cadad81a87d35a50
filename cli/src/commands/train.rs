//! `wamdata train --shards SHARDS [--config train.toml] --out RUN [--resume] [--init CKPT]`:
//! shard set → checkpoints and `metrics.jsonl` (SPEC §7, docs/train.md). A progress bar shows
//! the steps with the latest loss; `--json` prints the `TrainSummary`. [`write`] is the entry
//! point `wamdata demo` can call.

use std::path::{Path, PathBuf};

use clap::Args;
use wamdata_manifests::progress::Progress;
use wamdata_train::{TrainRequest, TrainSummary};

use crate::GlobalArgs;
use crate::output;
use crate::progress::Bar;

/// `wamdata train` arguments.
#[derive(Debug, Args)]
pub(crate) struct TrainArgs {
    /// The shard-set directory (index.json, index.parquet, shards/).
    #[arg(long, value_name = "DIR")]
    shards: PathBuf,
    /// Trainer settings (TOML, docs/train.md); the small CPU defaults when omitted.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The run directory (checkpoints, metrics.jsonl, config.toml).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Continue the run in --out from its latest checkpoint, exactly.
    #[arg(long, conflicts_with = "init")]
    resume: bool,
    /// Start a new run from this checkpoint's weights (fine-tuning); its modules are kept.
    #[arg(long, value_name = "CKPT")]
    init: Option<PathBuf>,
    /// Stop after this many steps (the schedule still spans the epoch).
    #[arg(long, value_name = "N")]
    max_steps: Option<u64>,
}

/// Trains: the entry point of `wamdata train` (and of `wamdata demo`), [`wamdata_train::run`]
/// with a progress bar. `config` is the TOML file, `None` the defaults.
pub(crate) fn write(
    shards: &Path,
    out: &Path,
    config: Option<&Path>,
    resume: bool,
    init: Option<&Path>,
    max_steps: Option<u64>,
    quiet: bool,
) -> anyhow::Result<TrainSummary> {
    let request = TrainRequest {
        shards: shards.to_path_buf(),
        out: out.to_path_buf(),
        config: config.map(Path::to_path_buf),
        resume,
        init: init.map(Path::to_path_buf),
        max_steps,
    };
    let bar = Bar::new(quiet);
    let summary = wamdata_train::run(&request, &bar);
    bar.finish();
    Ok(summary?)
}

pub(crate) fn run(args: TrainArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let s = write(
        &args.shards,
        &args.out,
        args.config.as_deref(),
        args.resume,
        args.init.as_deref(),
        args.max_steps,
        global.quiet,
    )?;
    if global.json {
        return output::print_json(&s);
    }
    if !global.quiet {
        let f = |x: Option<f32>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
        output::print(&format!(
            "trained steps {}..{} of {} ({} parameters, {} of {} windows for training)\n\
             loss first {} last {} (mean of first tenth {}, last tenth {})\n\
             {:.2} samples/s, data wait {:.1}%, {:.1} s\ncheckpoint {}\n",
            s.first_step,
            s.step,
            s.total_steps,
            s.n_params,
            s.n_train_windows,
            s.n_windows,
            f(s.first_loss),
            f(s.last_loss),
            f(s.loss_first_tenth),
            f(s.loss_last_tenth),
            s.samples_per_s,
            100.0 * s.data_wait_frac,
            s.seconds,
            s.checkpoint.as_deref().unwrap_or("-"),
        ))?;
    }
    Ok(())
}
