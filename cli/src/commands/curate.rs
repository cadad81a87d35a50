//! `wamdata curate --in EPISODES --out CURATED [--config curate.toml] [--task-index I
//! --task-count N] [--decoder-threads N]`: episode manifest → curated manifest (SPEC §4, §8).
//!
//! The stage is `wamdata_curate::run`; this command parses its arguments into a
//! `CurateRequest`, calls it and prints the outcome. The job, its phases and its resumption are
//! `wamdata_curate::job` (docs/curate.md). A plain
//! run does everything; a task of a job array does what it can and says what the job waits
//! for. The progress bar (episodes, frames/s, ETA) goes to stderr. `--json` prints
//! `{task, n_episodes, n_task_episodes, n_measured, n_cleaned, state, report}` where `state`
//! is `{state: "merged"}`, `{state: "waiting_for_partials", ready, needed}` or
//! `{state: "waiting_for_results", ready, needed}` and `report` is `report.json` once merged.

use std::path::PathBuf;

use clap::Args;
use wamdata_curate::CurateRequest;
use wamdata_curate::job::{JobOutcome, JobState, Task};

use crate::GlobalArgs;
use crate::output::{self, thousands};
use crate::progress::Bar;

/// `wamdata curate` arguments.
#[derive(Debug, Args)]
pub(crate) struct CurateArgs {
    /// The episode-manifest directory (holds episodes.parquet and signals/), path or URL.
    #[arg(long = "in", value_name = "DIR")]
    input: String,
    /// The curated-manifest directory to write (and to resume), path or URL.
    #[arg(long, value_name = "DIR")]
    out: String,
    /// The curate config (TOML); the built-in thresholds when omitted.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// This task's index in a job array (0-based; `$SLURM_ARRAY_TASK_ID`,
    /// `$JOB_COMPLETION_INDEX`).
    #[arg(long, requires = "task_count", value_name = "I")]
    task_index: Option<u32>,
    /// The number of tasks of the job array.
    #[arg(long, requires = "task_index", value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..))]
    task_count: Option<u32>,
    /// FFmpeg decoder threads per camera stream (streams are decoded in parallel by the
    /// `--threads` workers).
    #[arg(long, default_value_t = 1, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..))]
    decoder_threads: u16,
    /// Write into `--out` even when it holds another stage's artifact (its wamdata.json).
    #[arg(long)]
    force: bool,
}

pub(crate) fn run(args: CurateArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let task = match (args.task_index, args.task_count) {
        (Some(index), Some(count)) => {
            if index >= count {
                return Err(crate::exit::UsageError {
                    message: format!(
                        "--task-index {index} must be below --task-count {count} (tasks are \
                         numbered 0 to {})",
                        count - 1
                    ),
                }
                .into());
            }
            Task { index, count }
        }
        _ => Task::SINGLE,
    };
    let request = CurateRequest {
        input: args.input,
        output: args.out,
        config: args.config,
        task,
        decoder_threads: usize::from(args.decoder_threads),
        force: args.force,
    };
    let outcome = wamdata_curate::run(&request, &Bar::new(global.quiet))?;
    if global.json {
        return output::print_json(&outcome);
    }
    output::print(&render(&outcome, &request.output))?;
    Ok(())
}

/// Runs one invocation of the curation job (used by `wamdata demo`).
pub(crate) fn write(
    input: &str,
    out: &str,
    config: Option<&std::path::Path>,
    task: Task,
    decoder_threads: usize,
    quiet: bool,
) -> anyhow::Result<JobOutcome> {
    let request = CurateRequest {
        input: input.to_string(),
        output: out.to_string(),
        config: config.map(std::path::Path::to_path_buf),
        task,
        decoder_threads,
        force: false,
    };
    Ok(wamdata_curate::run(&request, &Bar::new(quiet))?)
}

fn render(o: &JobOutcome, out: &str) -> String {
    let mut text = String::new();
    if o.task.count > 1 {
        text.push_str(&format!(
            "task {} of {}: {} of {} episodes; {} measured, {} cleaned by this run\n",
            o.task.index,
            o.task.count,
            thousands(o.n_task_episodes),
            thousands(o.n_episodes),
            thousands(o.n_measured),
            thousands(o.n_cleaned)
        ));
    }
    match (&o.state, &o.report) {
        (JobState::WaitingForPartials { ready, needed }, _) => text.push_str(&format!(
            "measured; calibration waits for {} of {needed} tasks' partial statistics: run the array again once every task has finished (docs/curate.md)\n",
            needed - ready
        )),
        (JobState::WaitingForResults { ready, needed }, _) => text.push_str(&format!(
            "cleaned; the merge waits for {} of {} episodes from other tasks: the last task to finish merges, or run any task again\n",
            thousands(needed - ready),
            thousands(*needed)
        )),
        (JobState::Merged, Some(r)) => {
            text.push_str(&format!(
                "curated manifest → {out}\n{} episodes: {} kept, {} trimmed, {} dropped ({} unreadable); {} of {} frames kept\n\n",
                thousands(r.total.input_episodes),
                thousands(r.total.kept),
                thousands(r.total.trimmed),
                thousands(r.total.dropped),
                thousands(r.unreadable.len() as u64),
                thousands(r.total.kept_frames),
                thousands(r.total.input_frames),
            ));
            let (headers, rows, right) = r.outcome_rows();
            text.push_str(&output::table(&headers, &rows, &right));
            text.push_str(&format!(
                "\naccounting (inputs = kept + trimmed + dropped): {}\n",
                if r.accounting_ok { "ok" } else { "FAILED" }
            ));
        }
        (JobState::Merged, None) => text.push_str("merged\n"),
    }
    text
}
