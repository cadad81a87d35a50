//! Progress reporting from stages to whoever draws it. Stages call a [`Progress`]; only the CLI
//! implements one that draws (indicatif, on stderr, off when not a terminal or with `--quiet`).

/// A sink for progress updates. Implementations must be cheap and thread-safe: stages call it
/// from rayon workers.
pub trait Progress: Send + Sync {
    /// Starts a phase of `total` units (episodes, frames) named `what`.
    fn start(&self, what: &str, total: u64);
    /// `n` more units done.
    fn advance(&self, n: u64);
    /// The phase is over.
    fn finish(&self);
}

/// A sink that discards everything (tests, `--quiet`, library use).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _what: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn finish(&self) {}
}
