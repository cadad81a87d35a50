//! The trainer's error: what went wrong and where (a file, a field, a checkpoint), and for the
//! failures a caller may want to tell apart, a typed [`Fault`].

/// A trainer error: `where` names the file, directory or field, `message` says what and what to
/// do; [`TrainError::fault`] is the typed cause where there is one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{location}: {message}")]
pub struct TrainError {
    /// The file, directory or field concerned.
    pub location: String,
    /// What went wrong.
    pub message: String,
    /// The typed cause (its text is `message`, so it is not repeated as a `source`); boxed to
    /// keep the error small.
    pub fault: Option<Box<Fault>>,
}

impl TrainError {
    /// An error at `location`.
    pub fn new(location: impl Into<String>, message: impl Into<String>) -> TrainError {
        TrainError {
            location: location.into(),
            message: message.into(),
            fault: None,
        }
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
            fault: Some(Box::new(f)),
        }
    }
}

impl From<candle_core::Error> for TrainError {
    fn from(e: candle_core::Error) -> TrainError {
        TrainError::new("tensor", e.to_string())
    }
}

/// `Result` with [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;
