//! Exit codes — part of the interface (SPEC §8); scripts and schedulers branch on them.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success, including batch jobs that rejected some input episodes (they are recorded with reasons in the outputs and the summary) and output cut short by a closed pipe (`wamdata ... \| head`) |
//! | 1 | fatal error: bad config, unreadable input root, failed write; the message on stderr names the file and field |
//! | 2 | usage error: unknown flag or subcommand, invalid value (clap), or values that contradict each other (`curate --task-index 3 --task-count 2`; [`UsageError`]) |
//! | 3 | a check ran and found a problem (`shard verify`: a bad checksum, an epoch order that misses a window) |
//! | 4 | the run read its inputs but produced nothing usable: `ingest` where a source contributes no episode (it listed none, or every one was rejected) or no episode was written; the outputs are written, so the rejects can be read; `--allow-empty` accepts such a run |
//! | 130 | interrupted by SIGINT (shell convention; outputs written so far are complete files, never partial ones) |

/// Success.
pub(crate) const SUCCESS: u8 = 0;
/// Fatal error.
pub(crate) const FAILURE: u8 = 1;
/// Usage error (clap's own code; also [`UsageError`]).
pub(crate) const USAGE: u8 = 2;
/// A verification found a problem (see [`CheckFailed`]).
pub(crate) const CHECK_FAILED: u8 = 3;
/// The run produced nothing usable (see [`NothingProduced`]).
pub(crate) const NOTHING_PRODUCED: u8 = 4;

/// The error of a run that read its inputs but produced nothing usable; `main` maps it to
/// [`NOTHING_PRODUCED`].
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub(crate) struct NothingProduced {
    /// What was empty, why, and where the outputs are.
    pub message: String,
}

/// The error of a check that ran and found a problem (`shard verify`); `main` maps it to
/// [`CHECK_FAILED`]. The report of what was found has been printed before it.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub(crate) struct CheckFailed {
    /// What failed, in one line.
    pub message: String,
}

/// A command line that clap accepts but whose values contradict each other (`--task-index` not
/// below `--task-count`); `main` maps it to [`USAGE`], as clap does its own usage errors.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub(crate) struct UsageError {
    /// Which flags and values, and what they must satisfy.
    pub message: String,
}

/// Interrupted by a signal (SIGINT: the shell convention 128 + 2).
pub(crate) const INTERRUPTED: u8 = 130;
