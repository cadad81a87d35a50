//! The error of the shard stage: what went wrong, and where (file, episode), its [`ErrorKind`],
//! and the underlying error (I/O, JSON, Parquet table, epoch order) as its `source`.

use std::sync::Arc;

/// A shard-set write, read or open that failed. `Display`: `<file>: episode <id>: <message>`
/// (the episode part when there is one); the cause, where there is one, is
/// [`std::error::Error::source`] (its text is not repeated in `message`).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{file}: {}{message}", episode.as_ref().map(|e| format!("episode {e}: ")).unwrap_or_default())]
pub struct ShardError {
    /// The file (path or URL) involved.
    pub file: String,
    /// The episode, when one is involved.
    pub episode: Option<String>,
    /// What went wrong.
    pub message: String,
    /// What kind of failure it is.
    pub kind: ErrorKind,
    /// The underlying error.
    #[source]
    pub source: Option<Arc<dyn std::error::Error + Send + Sync>>,
}

/// What kind of failure a [`ShardError`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// Data or settings the shard stage refuses (a bad checksum, a truncated shard, a plan row
    /// the episode table lacks); the message says which and why.
    Invalid,
    /// A file could not be read or written.
    Io,
    /// JSON (`index.json`, `wamdata.json`) that cannot be read or written.
    Json,
    /// A Parquet table (`index.parquet`, the signal tables) that cannot be read or written.
    Table,
    /// The epoch order cannot be built or enumerated.
    Order,
}

impl PartialEq for ShardError {
    /// Equal file, episode, message and kind (the sources are not compared).
    fn eq(&self, other: &ShardError) -> bool {
        self.file == other.file
            && self.episode == other.episode
            && self.message == other.message
            && self.kind == other.kind
    }
}

impl ShardError {
    /// An error about `file`.
    pub fn new(file: impl Into<String>, message: impl Into<String>) -> ShardError {
        ShardError {
            file: file.into(),
            episode: None,
            message: message.into(),
            kind: ErrorKind::Invalid,
            source: None,
        }
    }

    /// An error about `file` while handling `episode`.
    pub fn episode(
        file: impl Into<String>,
        episode: impl Into<String>,
        message: impl Into<String>,
    ) -> ShardError {
        ShardError {
            episode: Some(episode.into()),
            ..ShardError::new(file, message)
        }
    }

    /// An error about `file` of kind `kind`: `message` says what was being done, `source` why it
    /// failed.
    pub fn caused(
        file: impl Into<String>,
        kind: ErrorKind,
        message: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> ShardError {
        ShardError {
            kind,
            source: Some(Arc::new(source)),
            ..ShardError::new(file, message)
        }
    }
}
