//! One module per subcommand: each parses its arguments, calls its stage crate's `run` (or
//! the library function of a command that writes no artifact) and renders the summary.

pub(crate) mod card;
pub(crate) mod curate;
pub(crate) mod demo;
pub(crate) mod ingest;
pub(crate) mod mix;
pub(crate) mod predict;
pub(crate) mod sample_data;
pub(crate) mod schema;
pub(crate) mod shard;
pub(crate) mod stats;
pub(crate) mod train;
