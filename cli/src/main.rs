//! The `wamdata` binary: parses the command line, installs logging, sizes the thread pool, runs
//! one subcommand and maps the outcome to a documented exit code ([`exit`]). Only this crate
//! draws progress bars, installs the tracing subscriber and chooses exit codes.

mod cli;
mod commands;
mod exit;
mod output;
mod progress;

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

pub(crate) use cli::GlobalArgs;
use cli::{Cli, Command};

fn init_logging(global: &GlobalArgs) {
    let default = if global.quiet {
        "error"
    } else {
        match global.verbose {
            0 => "warn",
            1 => "info",
            _ => "debug",
        }
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(n) = cli.global.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()?;
    }
    match cli.command {
        Command::Schema(args) => commands::schema::run(args, &cli.global),
        Command::SampleData(args) => commands::sample_data::run(args, &cli.global),
        Command::Ingest(args) => commands::ingest::run(args, &cli.global),
        Command::Curate(args) => commands::curate::run(args, &cli.global),
        Command::Mix(args) => commands::mix::run(args, &cli.global),
        Command::Shard(args) => commands::shard::run(args, &cli.global),
        Command::Stats(args) => commands::stats::run(args, &cli.global),
        Command::Train(args) => commands::train::run(args, &cli.global),
        Command::Predict(args) => commands::predict::run(args, &cli.global),
        Command::Card(args) => commands::card::run(args, &cli.global),
        Command::Demo(args) => commands::demo::run(args, &cli.global),
    }
}

/// SVT-AV1 prints its whole configuration to stderr at every encoder start unless the `SVT_LOG`
/// environment variable says otherwise, and safe Rust cannot set a variable for the running
/// process. Commands that encode AV1 therefore re-run themselves once with `SVT_LOG=1` (errors
/// only) when the variable is unset, and pass the child's exit status on.
fn rerun_with_quiet_svt_av1() -> Option<ExitCode> {
    if std::env::var_os("SVT_LOG").is_some() {
        return None;
    }
    let exe = std::env::current_exe().ok()?;
    let status = std::process::Command::new(exe)
        .args(std::env::args_os().skip(1))
        .env("SVT_LOG", "1")
        .status()
        .ok()?;
    // killed by a signal: report it as interrupted
    Some(ExitCode::from(
        status.code().map_or(exit::INTERRUPTED, |c| c as u8),
    ))
}

/// Ignores SIGXFSZ for this process (and the children it starts, which inherit the
/// disposition). Its default action kills a process that writes past `RLIMIT_FSIZE` (exit 153,
/// staging files left behind); ignored, the write fails with `EFBIG` ("File too large"), an
/// ordinary I/O error that every stage reports naming the file and cleans up after, as it does
/// for a full disk (`ENOSPC`). docs/faults.md, "Limits".
#[allow(unsafe_code)]
fn ignore_file_size_signal() {
    // SAFETY: `signal` with `SIG_IGN` installs no handler (no code runs in signal context) and
    // is called once, first thing in `main`, before any thread is started.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

fn main() -> ExitCode {
    ignore_file_size_signal();
    let cli = Cli::parse();
    if matches!(cli.command, Command::SampleData(_) | Command::Demo(_))
        && let Some(code) = rerun_with_quiet_svt_av1()
    {
        return code;
    }
    init_logging(&cli.global);
    match run(cli) {
        Ok(()) => ExitCode::from(exit::SUCCESS),
        Err(e) if output::is_broken_pipe(&e) => ExitCode::from(exit::SUCCESS),
        Err(e) if e.downcast_ref::<exit::NothingProduced>().is_some() => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::NOTHING_PRODUCED)
        }
        Err(e) if e.downcast_ref::<exit::CheckFailed>().is_some() => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::CHECK_FAILED)
        }
        Err(e) if e.downcast_ref::<exit::UsageError>().is_some() => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::USAGE)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::FAILURE)
        }
    }
}
