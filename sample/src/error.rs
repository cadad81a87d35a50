//! The one error type of the sample generator.

use std::path::PathBuf;

/// A failure while writing the sample: which file, and what went wrong.
#[derive(Debug, thiserror::Error)]
#[error("cannot write sample file {}: {kind}", path.display())]
pub struct SampleError {
    /// The file (or directory) being written.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: SampleErrorKind,
}

/// What went wrong while writing a sample file.
#[derive(Debug, thiserror::Error)]
pub enum SampleErrorKind {
    /// Filesystem I/O.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The HDF5 library refused an operation.
    #[error("hdf5: {0}")]
    Hdf5(String),
    /// Parquet or Arrow refused the table.
    #[error("parquet: {0}")]
    Parquet(String),
    /// Video, JPEG or TFRecord encoding failed.
    #[error("media: {0}")]
    Media(String),
    /// The generator was asked for something inconsistent (a bug or a bad option).
    #[error("{0}")]
    Invalid(String),
}

impl SampleError {
    /// An error about `path`.
    pub fn new(path: impl Into<PathBuf>, kind: impl Into<SampleErrorKind>) -> Self {
        SampleError {
            path: path.into(),
            kind: kind.into(),
        }
    }
}
