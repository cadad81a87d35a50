//! Stable episode ids and the assignment of episodes to tasks of a job array.
//!
//! An [`EpisodeId`] is derived from the source name and the episode's native id only — never from
//! the order of enumeration, the thread count or the task split — so every stage and every rerun
//! agrees on it. Format: `<source>-<16 hex digits>`, the hex being the first 64 bits of
//! BLAKE3(`wamdata.episode_id.v1` ‖ source ‖ 0x00 ‖ native id). Collisions are astronomically
//! unlikely at dataset scale (about 1e-7 for two million episodes) and are still checked: writers
//! refuse a table with a repeated id.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Domain separation for the id hash; bump the suffix only with a new manifest format version.
const ID_DOMAIN: &[u8] = b"wamdata.episode_id.v1";
/// Domain separation for task assignment.
const TASK_DOMAIN: &[u8] = b"wamdata.task.v1";

/// A stable, unique episode id (`droid-3fa2c19b0d6e4a71`).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct EpisodeId(String);

/// A source name that cannot form ids (it must be `[a-z0-9_]` and start with a letter).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "invalid source name '{0}': use lower-case letters, digits and '_' and start with a letter"
)]
pub struct InvalidSourceName(pub String);

/// Checks that `name` is a valid source name (`[a-z][a-z0-9_]*`, at most 64 characters).
pub fn validate_source_name(name: &str) -> Result<(), InvalidSourceName> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.starts_with(|c: char| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(InvalidSourceName(name.to_string()))
    }
}

impl EpisodeId {
    /// Derives the id of the episode `native_id` of source `source`.
    pub fn derive(source: &str, native_id: &str) -> Result<EpisodeId, InvalidSourceName> {
        validate_source_name(source)?;
        let mut h = blake3::Hasher::new();
        h.update(ID_DOMAIN);
        h.update(source.as_bytes());
        h.update(&[0]);
        h.update(native_id.as_bytes());
        let hex = h.finalize().to_hex();
        Ok(EpisodeId(format!("{source}-{}", &hex[..16])))
    }

    /// Wraps an id read back from a manifest (not re-derived).
    pub fn from_stored(s: impl Into<String>) -> EpisodeId {
        EpisodeId(s.into())
    }

    /// The id as a string.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The source prefix of the id.
    pub fn source(&self) -> &str {
        self.0.rsplit_once('-').map_or(&self.0, |(s, _)| s)
    }

    /// The task (0-based) of a `task_count`-way job array that owns this episode: a hash of the
    /// id, so the split never depends on enumeration order and a rerun with the same count picks
    /// the same episodes. Panics if `task_count == 0`.
    pub fn task_index(&self, task_count: u32) -> u32 {
        assert!(task_count > 0, "task_count must be at least 1");
        let mut h = blake3::Hasher::new();
        h.update(TASK_DOMAIN);
        h.update(self.0.as_bytes());
        let bytes = h.finalize();
        let v = u64::from_le_bytes(bytes.as_bytes()[..8].try_into().unwrap_or([0; 8]));
        (v % u64::from(task_count)) as u32
    }
}

impl fmt::Display for EpisodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ids_are_stable_across_versions() {
        // Pinned: changing the derivation breaks every manifest on disk.
        let id = EpisodeId::derive("droid", "success/2023-07-07/ep_1").unwrap();
        assert_eq!(id.as_str(), "droid-a262f0fe2953e9be");
        assert_eq!(
            id,
            EpisodeId::derive("droid", "success/2023-07-07/ep_1").unwrap()
        );
        assert_eq!(id.source(), "droid");
        assert_ne!(
            id,
            EpisodeId::derive("droid", "success/2023-07-07/ep_2").unwrap()
        );
        // The source takes part in the hash, not only the prefix.
        let a = EpisodeId::derive("agibot", "x").unwrap();
        let b = EpisodeId::derive("robocoin", "x").unwrap();
        assert_ne!(
            a.as_str()[a.as_str().len() - 16..],
            b.as_str()[b.as_str().len() - 16..]
        );
    }

    #[test]
    fn source_names_are_checked() {
        assert!(EpisodeId::derive("Droid", "x").is_err());
        assert!(EpisodeId::derive("", "x").is_err());
        assert!(EpisodeId::derive("1abc", "x").is_err());
        assert!(EpisodeId::derive("inter-data", "x").is_err());
        assert!(EpisodeId::derive("intern_data_a1", "x").is_ok());
    }

    #[test]
    fn task_split_is_complete_disjoint_and_balanced() {
        let ids: Vec<_> = (0..20_000)
            .map(|i| EpisodeId::derive("robocoin", &format!("ep_{i}")).unwrap())
            .collect();
        for n in [1u32, 3, 7, 64] {
            let mut counts = vec![0usize; n as usize];
            for id in &ids {
                let t = id.task_index(n);
                assert!(t < n);
                counts[t as usize] += 1;
            }
            assert_eq!(counts.iter().sum::<usize>(), ids.len());
            let mean = ids.len() as f64 / f64::from(n);
            for c in counts {
                // Binomial spread: within 5 standard deviations of the mean.
                assert!(
                    (c as f64 - mean).abs() < 5.0 * mean.sqrt() + 1.0,
                    "{n}: {c}"
                );
            }
        }
    }

    proptest! {
        #[test]
        fn derivation_ignores_everything_but_source_and_native_id(native in ".{0,40}") {
            let a = EpisodeId::derive("egocentric", &native).unwrap();
            let b = EpisodeId::derive("egocentric", &native.clone()).unwrap();
            prop_assert_eq!(&a, &b);
            prop_assert_eq!(a.task_index(5), b.task_index(5));
        }
    }
}
