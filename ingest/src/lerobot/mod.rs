//! LeRobot datasets (v2.0, v2.1, v3.0; FORMATS.md §1): RoboCOIN, InternData-A1, the DROID port
//! and users' own data. Today: `meta/info.json` ([`info`]) and its path templates; the episode
//! reader builds on it.

pub mod info;
