//! The vision level of curation (SPEC §4): decoding, per-frame metrics and the picture rules.

pub mod decode;
pub mod metrics;
pub mod rules;
