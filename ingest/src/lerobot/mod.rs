//! LeRobot datasets (v2.0, v2.1, v3.0; FORMATS.md §1): RoboCOIN, InternData-A1, the DROID port
//! and users' own data. Today: `meta/info.json` ([`info`]) with its path templates, and the
//! per-frame table of a v2.x episode ([`frames`]); the episode reader builds on them.

pub mod frames;
pub mod info;
pub mod meta;
pub mod source;
