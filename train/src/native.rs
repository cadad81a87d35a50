//! Native units for predicted chunks (SPEC §3): `a = C⁻¹(Norm⁻¹(Gather_π(u)))`. The predictor
//! denormalises the model's chunk into the shard set's slot units (Norm⁻¹); this module gathers
//! each step's mapped slots and applies the dataset's inverse conversion C⁻¹ (6D rotation → the
//! source's quaternion / Euler / axis-angle / matrix convention, gripper closure → the source's
//! direction and range, linear units back), giving values per native field.
//!
//! [`IndexMaps`] is the input the caller resolves the index maps into: the declarations the
//! shard index records per dataset ([`IndexMaps::of_shard_set`], from the episode manifest's
//! `index_maps.json`; a set written from a manifest without one records none), or the
//! `sources.toml` the data was ingested with (the CLI's `--sources`: built-in presets by id,
//! inline maps as declared). A map applies to one dataset (source, sub-dataset) or, as a
//! source's default, to every sub-dataset of a source.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use wamdata_manifests::action_space::ACTION_DIM;
use wamdata_manifests::index_map::{IndexMap, NativeValues};

use crate::error::{Result, TrainError};

/// The index maps predictions are converted back through.
#[derive(Debug, Clone, Default)]
pub struct IndexMaps {
    by_dataset: BTreeMap<(String, String), IndexMap>,
    by_source: BTreeMap<String, IndexMap>,
}

impl IndexMaps {
    /// No maps: predictions stay in slot units.
    pub fn new() -> IndexMaps {
        IndexMaps::default()
    }

    /// The map of one dataset (wins over its source's default). A second, different map for
    /// the same dataset is refused.
    pub fn insert_dataset(&mut self, source: &str, sub_dataset: &str, map: IndexMap) -> Result<()> {
        let key = (source.to_string(), sub_dataset.to_string());
        match self.by_dataset.get(&key) {
            Some(old) if *old != map => Err(TrainError::new(
                format!("index maps of {source}/{sub_dataset}"),
                format!(
                    "two different maps ('{}' and '{}') for one dataset",
                    old.id(),
                    map.id()
                ),
            )),
            _ => {
                self.by_dataset.insert(key, map);
                Ok(())
            }
        }
    }

    /// The default map of every sub-dataset of `source`.
    pub fn insert_source(&mut self, source: &str, map: IndexMap) -> Result<()> {
        match self.by_source.get(source) {
            Some(old) if *old != map => Err(TrainError::new(
                format!("index maps of {source}"),
                format!("two different defaults ('{}' and '{}')", old.id(), map.id()),
            )),
            _ => {
                self.by_source.insert(source.to_string(), map);
                Ok(())
            }
        }
    }

    /// The map of a dataset: its own, else its source's default.
    pub fn get(&self, source: &str, sub_dataset: &str) -> Option<&IndexMap> {
        self.by_dataset
            .get(&(source.to_string(), sub_dataset.to_string()))
            .or_else(|| self.by_source.get(source))
    }

    /// The maps a shard set's index records per dataset (`index.json` `index_maps`; empty for
    /// a set written from a manifest without `index_maps.json`).
    pub fn of_shard_set(index: &wamdata_shards::index::ShardSetIndex) -> Result<IndexMaps> {
        let mut maps = IndexMaps::new();
        for d in &index.index_maps {
            let at = format!("index.json: index map of {}/{}", d.source, d.sub_dataset);
            let map = d
                .index_map
                .build()
                .map_err(|e| TrainError::new(&at, e.to_string()))?;
            maps.insert_dataset(&d.source, &d.sub_dataset, map)?;
        }
        Ok(maps)
    }

    /// True when no map is known.
    pub fn is_empty(&self) -> bool {
        self.by_dataset.is_empty() && self.by_source.is_empty()
    }
}

/// A chunk in native units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NativeChunk {
    /// The index map it was converted through.
    pub index_map_id: String,
    /// Its frame tag (the base frame of the poses).
    pub frame: String,
    /// Per step: native field → its components (`null` for components the map does not read).
    pub steps: Vec<NativeValues>,
}

/// Converts a chunk of `H` rows of 80 slot-unit values back to native units through `map`'s
/// action mapping. `mask` is the chunk's validity (`H × 80`). A field whose slots are masked at
/// a step (a topic missing there, a reserved channel) is `null` at that step; a slot valid in
/// the chunk that the map does not write means the map is not this dataset's, and is an error
/// naming the dataset, the step and the slot.
pub fn to_native(
    map: &IndexMap,
    dataset: &str,
    slot_rows: &[[f64; ACTION_DIM]],
    mask: &[f32],
) -> Result<NativeChunk> {
    let m = map.action();
    let mut written = [false; ACTION_DIM];
    for &s in m.slots() {
        written[s] = true;
    }
    let mut steps = Vec::with_capacity(slot_rows.len());
    let mut local = vec![0f64; m.local_dim()];
    let mut valid = vec![false; m.local_dim()];
    for (k, row) in slot_rows.iter().enumerate() {
        let step_mask = |s: usize| mask.get(k * ACTION_DIM + s).copied().unwrap_or(0.0) != 0.0;
        if let Some(s) = (0..ACTION_DIM).find(|&s| step_mask(s) && !written[s]) {
            return Err(TrainError::new(
                dataset,
                format!(
                    "step {k}: slot {s} is valid in the chunk, but the index map '{}' does not \
                     write it (is it this dataset's map?)",
                    map.id()
                ),
            ));
        }
        // Gather_π: the mapped slots in the map's local order (f64, not through f32).
        for ((l, v), &s) in local.iter_mut().zip(valid.iter_mut()).zip(m.slots()) {
            *l = row[s];
            *v = step_mask(s);
        }
        let native = m.invert_where(&local, &valid).map_err(|e| {
            TrainError::new(dataset, format!("step {k}: index map '{}': {e}", map.id()))
        })?;
        steps.push(native);
    }
    Ok(NativeChunk {
        index_map_id: map.id().to_string(),
        frame: map.frame().to_string(),
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::index_map::IndexMapConfig;
    use wamdata_manifests::rotation::{self, EulerConvention};

    /// A right arm in extrinsic xyz Euler (radians) and a gripper given as opening in
    /// [0, 0.08] m, flipped to closure.
    const MAP: &str = r#"
id = "test.euler_gripper"
frame = "base"
[[action]]
field = "pose"
components = [0, 1, 2]
to = "right.position"
[[action]]
field = "pose"
components = [3, 4, 5]
to = "right.rotation"
convert = { kind = "euler", convention = "xyz" }
[[action]]
field = "grip"
components = [0]
to = "right.gripper"
convert = { kind = "gripper", flip = true, min = 0.0, max = 0.08 }
[[state]]
field = "pose"
components = [0, 1, 2]
to = "right.position"
"#;

    fn map() -> IndexMap {
        IndexMapConfig::from_toml_str(MAP).unwrap().build().unwrap()
    }

    #[test]
    fn a_slot_unit_chunk_converts_back_to_euler_and_the_flipped_gripper() {
        let map = map();
        let euler = [0.3, -0.2, 1.1];
        let r = rotation::euler_to_matrix(euler, EulerConvention::EXTRINSIC_XYZ).unwrap();
        let r6 = rotation::matrix_to_rot6(&r);
        let mut row = [0f64; ACTION_DIM];
        let mut mask = vec![0f32; 2 * ACTION_DIM];
        // Right arm block: position 34..37, rotation 37..43, gripper 43.
        row[34..37].copy_from_slice(&[0.5, -0.1, 0.25]);
        row[37..43].copy_from_slice(&r6);
        row[43] = 0.75; // closure 0.75 = opening 0.02 m
        for k in 0..2 {
            for s in 34..44 {
                mask[k * ACTION_DIM + s] = 1.0;
            }
        }
        let c = to_native(&map, "test/ds", &[row, row], &mask).unwrap();
        assert_eq!(
            (c.index_map_id.as_str(), c.frame.as_str()),
            ("test.euler_gripper", "base")
        );
        assert_eq!(c.steps.len(), 2);
        let pose = &c.steps[1]["pose"];
        let want = [0.5, -0.1, 0.25, euler[0], euler[1], euler[2]];
        for (i, w) in want.iter().enumerate() {
            let got = pose[i].unwrap();
            assert!((got - w).abs() < 1e-9, "pose[{i}] = {got}, expected {w}");
        }
        let grip = c.steps[0]["grip"][0].unwrap();
        assert!((grip - 0.02).abs() < 1e-12, "{grip}");
        // A gripper masked at step 1 (not recorded there): null at that step, the pose kept,
        // step 0 untouched.
        mask[ACTION_DIM + 43] = 0.0;
        let c = to_native(&map, "test/ds", &[row, row], &mask).unwrap();
        assert_eq!(c.steps[1]["grip"], vec![None]);
        assert!(c.steps[1]["pose"].iter().all(Option::is_some));
        assert!(c.steps[0]["grip"][0].is_some());
        // One masked slot of the rotation: its three Euler angles are null, the position kept.
        mask[38] = 0.0;
        let c = to_native(&map, "test/ds", &[row, row], &mask).unwrap();
        let pose = &c.steps[0]["pose"];
        assert!(pose[..3].iter().all(Option::is_some) && pose[3..].iter().all(Option::is_none));
        // A chunk with a valid slot the map does not write is not this dataset's.
        mask[ACTION_DIM + 10] = 1.0;
        let e = to_native(&map, "test/ds", &[row, row], &mask)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test/ds") && e.contains("step 1") && e.contains("slot 10"),
            "{e}"
        );
    }

    #[test]
    fn a_dataset_map_wins_over_the_source_default_and_conflicts_are_refused() {
        let mut maps = IndexMaps::new();
        assert!(maps.is_empty() && maps.get("s", "a").is_none());
        let m = map();
        let other = IndexMapConfig::fully_masked("other", "base")
            .build()
            .unwrap();
        maps.insert_source("s", other.clone()).unwrap();
        maps.insert_dataset("s", "a", m.clone()).unwrap();
        assert_eq!(
            maps.get("s", "a").map(IndexMap::id),
            Some("test.euler_gripper")
        );
        assert_eq!(maps.get("s", "b").map(IndexMap::id), Some("other"));
        assert!(maps.get("t", "a").is_none());
        maps.insert_dataset("s", "a", m).unwrap();
        let e = maps
            .insert_dataset("s", "a", other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("s/a") && e.contains("two different maps"), "{e}");
    }
}
