//! LeRobot datasets (v2.0, v2.1, v3.0; FORMATS.md §1): RoboCOIN, InternData-A1, the DROID port
//! and users' own data. `meta/info.json` with its path templates ([`info`]), the episode and
//! task lists ([`meta`]: episodes.jsonl / tasks.jsonl, the v3.0 episodes and tasks parquet), the
//! per-frame table of an episode ([`frames`]; a v3.0 episode selected from its multi-episode
//! file by index range) and the [`source::LeRobotSource`] built on them.

pub mod frames;
pub mod info;
pub mod meta;
pub mod source;
