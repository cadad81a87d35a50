//! The trainer's error: what went wrong and where (a file, a field, a checkpoint, a step), its
//! [`ErrorKind`], the underlying error as its `source` (I/O, JSON, TOML, candle, the shard
//! reader) and, for the failures a caller may want to tell apart, a typed [`Fault`].

use std::sync::Arc;

/// A trainer error: `location` names the file, directory, field or step, `message` says what and
/// what to do; the cause, where there is one, is [`std::error::Error::source`] (its text is not
/// repeated in `message`); [`TrainError::fault`] is the typed cause of the failures callers tell
/// apart.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{location}: {message}")]
pub struct TrainError {
    /// The file, directory, field or step concerned.
    pub location: String,
    /// What went wrong.
    pub message: String,
    /// What kind of failure it is.
    pub kind: ErrorKind,
    /// The typed cause (its text is `message`, so it is not repeated as a `source`); boxed to
    /// keep the error small.
    pub fault: Option<Box<Fault>>,
    /// The underlying error.
    #[source]
    pub source: Option<Arc<dyn std::error::Error + Send + Sync>>,
}

/// What kind of failure a [`TrainError`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A value, file or state the trainer refuses (the message says which and why).
    Invalid,
    /// A file or directory could not be read or written.
    Io,
    /// JSON that cannot be read or written.
    Json,
    /// TOML that cannot be read or written.
    Toml,
    /// A tensor operation failed (candle); `location` names the module, tensor or step.
    Tensor,
    /// The shard set could not be opened or read.
    Shards,
    /// One of the typed [`Fault`]s.
    Fault,
}

impl PartialEq for TrainError {
    /// Equal location, message, kind and fault (the sources are not compared).
    fn eq(&self, other: &TrainError) -> bool {
        self.location == other.location
            && self.message == other.message
            && self.kind == other.kind
            && self.fault == other.fault
    }
}

/// The location a candle error gets until the caller names the real place ([`TrainError::at`]).
const TENSOR: &str = "tensor";

impl TrainError {
    /// An error at `location`.
    pub fn new(location: impl Into<String>, message: impl Into<String>) -> TrainError {
        TrainError {
            location: location.into(),
            message: message.into(),
            kind: ErrorKind::Invalid,
            fault: None,
            source: None,
        }
    }

    /// An error at `location` of kind `kind`: `message` says what was being done, `source` why
    /// it failed.
    pub fn caused(
        location: impl Into<String>,
        kind: ErrorKind,
        message: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> TrainError {
        TrainError {
            location: location.into(),
            message: message.into(),
            kind,
            fault: None,
            source: Some(Arc::new(source)),
        }
    }

    /// An I/O failure at `location` while doing `what`.
    pub fn io(location: impl Into<String>, what: &str, e: std::io::Error) -> TrainError {
        TrainError::caused(location, ErrorKind::Io, what, e)
    }

    /// The shard set at `location` could not be opened or read.
    pub fn shards(
        location: impl Into<String>,
        what: &str,
        e: wamdata_shards::ShardError,
    ) -> TrainError {
        TrainError::caused(location, ErrorKind::Shards, what, e)
    }

    /// The same error, of kind `kind` (for an error whose cause's text is its message, as a TOML
    /// parse error's is).
    pub fn with_kind(mut self, kind: ErrorKind) -> TrainError {
        self.kind = kind;
        self
    }

    /// Names the place of a tensor error that has none yet (`step 3: backward`, `model build`);
    /// any other error is returned as it is.
    pub fn at(mut self, place: impl Into<String>) -> TrainError {
        if self.kind == ErrorKind::Tensor && self.location == TENSOR {
            self.location = place.into();
        }
        self
    }

    /// The typed cause, if the error has one.
    pub fn fault(&self) -> Option<&Fault> {
        self.fault.as_deref()
    }
}

/// The failures of the trainer that callers and tests tell apart by kind.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Fault {
    /// A config value outside its documented range (`lr = nan`, `lr = -1`, `holdout_fraction
    /// = 2`).
    #[error("{key} = {value} is out of range: {range}")]
    ConfigRange {
        /// The config file (or `config` for the resolved one).
        file: String,
        /// The line of the key in the file, when it is written there.
        line: Option<usize>,
        /// The dotted key (`optim.lr`).
        key: String,
        /// The value as given.
        value: String,
        /// The valid range (`finite and > 0`).
        range: String,
    },
    /// The loss of a step is not finite: the step and what the batch held.
    #[error(
        "step {step}: the loss is {loss}; the batch held windows {windows} of shards {shards}, \
         episodes {episodes}; check those episodes' data (shard verify), or lower optim.lr"
    )]
    NonFiniteLoss {
        /// The run directory.
        run: String,
        /// The step (1 for the first update).
        step: u64,
        /// The loss.
        loss: f32,
        /// The batch's windows, `shard:local` each, comma-separated.
        windows: String,
        /// The shard files, comma-separated, each once.
        shards: String,
        /// The episodes, comma-separated, each once.
        episodes: String,
    },
    /// A checkpoint would hold a non-finite number: it is not written.
    #[error(
        "{what} {name} holds {value} at element {element}; a checkpoint never holds a \
         non-finite number, so none was written"
    )]
    NonFiniteCheckpoint {
        /// The file that would have held it.
        file: String,
        /// `tensor` or `value`.
        what: &'static str,
        /// The tensor name or the record's key.
        name: String,
        /// The first non-finite element's flat index (0 for a scalar).
        element: usize,
        /// The value (`NaN`, `inf`, `-inf`; `non-finite` where only JSON's `null` shows it).
        value: String,
    },
    /// `--max-steps` below the step the run being resumed is already at.
    #[error(
        "--max-steps {max_steps} is below the step this run is already at ({step}); a resumed \
         run cannot go back (nothing was changed; start a new run with --init {run} to train \
         from that checkpoint's weights)"
    )]
    ResumeBehind {
        /// The run directory.
        run: String,
        /// The checkpoint's step.
        step: u64,
        /// The `max_steps` asked for.
        max_steps: u64,
    },
}

impl Fault {
    /// Where the fault is: the file (with its line for a config value) or the run.
    pub fn location(&self) -> String {
        match self {
            Fault::ConfigRange {
                file,
                line: Some(l),
                ..
            } => format!("{file}:{l}"),
            Fault::ConfigRange { file, .. } | Fault::NonFiniteCheckpoint { file, .. } => {
                file.clone()
            }
            Fault::NonFiniteLoss { run, .. } | Fault::ResumeBehind { run, .. } => run.clone(),
        }
    }
}

impl From<Fault> for TrainError {
    fn from(f: Fault) -> TrainError {
        TrainError {
            location: f.location(),
            message: f.to_string(),
            kind: ErrorKind::Fault,
            fault: Some(Box::new(f)),
            source: None,
        }
    }
}

/// A candle error: kind [`ErrorKind::Tensor`], the candle error as the source; the location is
/// `tensor` until the caller names the module, tensor or step ([`TrainError::at`]).
impl From<candle_core::Error> for TrainError {
    fn from(e: candle_core::Error) -> TrainError {
        TrainError::caused(TENSOR, ErrorKind::Tensor, "tensor operation failed", e)
    }
}

/// `Result` with [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;
