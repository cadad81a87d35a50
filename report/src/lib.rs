//! What wamdata reports about its artifacts, as a library: the statistics of `wamdata stats`
//! ([`stats`]: one collector per artifact kind, the `wamdata.stats` JSON report and its text
//! rendering) and the dataset card of `wamdata card` ([`card`]: README.md from a template,
//! croissant.json, plots). The CLI parses flags, calls these and prints; progress goes to the
//! [`wamdata_manifests::progress::Progress`] the caller passes (only the CLI draws).

pub mod card;
pub mod mix;
pub mod stats;
