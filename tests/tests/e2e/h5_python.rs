//! The sample generator's HDF5 writer against h5py: files shaped like an AgiBot World
//! `proprio_stats.h5` and an EgoDex episode must read in h5py with the dtypes, shapes, values
//! and attribute types (a `str` for a string attribute) of the files h5py itself writes.

use std::path::Path;

use serde_json::Value;
use wamdata_sample::h5::{H5Attr, H5Data, H5Tree, write_h5};
use wamdata_tests::run_python;

/// What h5py saw in the file at `path` (see `tests/py/dump_h5.py`).
fn dump(path: &Path) -> Value {
    serde_json::from_str(&run_python("dump_h5.py", &[path.to_str().unwrap()])).unwrap()
}

/// Values as f64, as Python prints them.
fn as_f64(data: &H5Data) -> Vec<f64> {
    match data {
        H5Data::F32(v) => v.iter().map(|x| f64::from(*x)).collect(),
        H5Data::F64(v) => v.clone(),
        H5Data::I64(v) => v.iter().map(|x| *x as f64).collect(),
        H5Data::U8(v) => v.iter().map(|x| f64::from(*x)).collect(),
    }
}

/// Every dataset of `tree` as h5py reported it: dtype, shape, sum, first and last values.
fn check_datasets(tree: &H5Tree, seen: &Value) {
    let datasets = seen["datasets"].as_object().unwrap();
    assert_eq!(datasets.len(), tree.datasets.len(), "{seen:#}");
    for ds in &tree.datasets {
        let key = ds.path.trim_start_matches('/');
        let d = &datasets[key];
        let what = format!("{key}: {d}");
        assert_eq!(d["dtype"], ds.data.dtype_name(), "{what}");
        assert_eq!(d["shape"], serde_json::json!(ds.shape), "{what}");
        assert_eq!(d["size"], ds.data.len(), "{what}");
        assert_eq!(d["read_type"], "ndarray", "{what}");
        let values = as_f64(&ds.data);
        let sum: f64 = values.iter().sum();
        let got = d["sum"].as_f64().unwrap();
        assert!(
            (got - sum).abs() <= 1e-9 * sum.abs().max(1.0),
            "{what}: sum {got} != {sum}"
        );
        let first: Vec<f64> = d["first"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(first, values[..values.len().min(8)], "{what}");
        match values.last() {
            Some(last) => assert_eq!(d["last"].as_f64().unwrap(), *last, "{what}"),
            None => assert!(d["last"].is_null(), "{what}"),
        }
        match ds.gzip {
            Some(_) => assert_eq!(d["compression"], "gzip", "{what}"),
            None => {
                assert!(d["compression"].is_null(), "{what}");
                assert!(d["chunks"].is_null(), "{what}: contiguous like h5py's own");
            }
        }
    }
}

/// A small deterministic stand-in for recorded signals.
fn wave(n: usize, scale: f64, offset: f64) -> Vec<f64> {
    (0..n)
        .map(|i| offset + scale * ((i as f64) * 0.37).sin())
        .collect()
}

#[test]
fn agibot_proprio_stats_reads_in_h5py() {
    let (n, m) = (40, 12);
    let mut tree = H5Tree::new();
    tree.dataset(
        "timestamp",
        [n],
        (0..n as i64)
            .map(|i| 1_718_000_000_000_000_000 + i * 33_333_333)
            .collect::<Vec<_>>(),
    )
    .dataset("state/end/position", [n, 2, 3], wave(n * 6, 0.2, 0.4))
    .dataset("state/end/orientation", [n, 2, 4], wave(n * 8, 0.5, 0.0))
    .dataset("state/joint/position", [n, 14], wave(n * 14, 1.5, -0.1))
    .dataset("state/joint/current_value", [0], Vec::<f64>::new())
    .dataset("action/end/position", [m, 2, 3], wave(m * 6, 0.3, 0.5))
    .dataset(
        "action/end/index",
        [m],
        (0..m as i64).map(|i| i * 3 + 1).collect::<Vec<_>>(),
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("proprio_stats.h5");
    write_h5(&path, &tree).unwrap();
    let seen = dump(&path);
    check_datasets(&tree, &seen);

    let mut groups: Vec<&str> = seen["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g.as_str().unwrap())
        .collect();
    groups.sort_unstable();
    assert_eq!(
        groups,
        ["action", "action/end", "state", "state/end", "state/joint"]
    );
    assert_eq!(seen["attrs"]["/"], serde_json::json!({}));
    let empty = &seen["datasets"]["state/joint/current_value"];
    assert_eq!(empty["shape"], serde_json::json!([0]));
    assert_eq!(empty["dtype"], "float64");
    // int64 values past 2^53 survive (the JSON numbers are exact integers here).
    let ts = &seen["datasets"]["timestamp"];
    assert_eq!(ts["first"][1].as_i64().unwrap(), 1_718_000_000_033_333_333);
    assert_eq!(ts["last"].as_i64().unwrap(), 1_718_000_001_299_999_987);
}

#[test]
fn egodex_episode_reads_in_h5py() {
    let n = 30;
    let intrinsic = vec![736.6f32, 0.0, 960.0, 0.0, 736.6, 540.0, 0.0, 0.0, 1.0];
    let transforms: Vec<f32> = (0..n)
        .flat_map(|i| {
            let t = i as f32 * 0.01;
            [
                1.0, 0.0, 0.0, t, 0.0, 1.0, 0.0, -t, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0,
            ]
        })
        .collect();
    let confidences: Vec<f32> = (0..n).map(|i| 0.5 + (i % 5) as f32 * 0.125).collect();
    let description = "Pick up the red cup with the left hand and place it on the saucer — gently.";
    let mut tree = H5Tree::new();
    tree.dataset("camera/intrinsic", [3, 3], intrinsic)
        .dataset("transforms/leftHand", [n, 4, 4], transforms)
        .dataset("confidences/leftHand", [n], confidences)
        .dataset_gzip(
            "rgb/preview",
            [2, 6, 8, 3],
            (0..2 * 6 * 8 * 3)
                .map(|i| (i * 7 % 256) as u8)
                .collect::<Vec<_>>(),
            4,
        )
        .attr("llm_description", description)
        .attr("which_llm_description", "2")
        .attr(
            "llm_verbs",
            vec!["pick".to_string(), "place".to_string(), "hold".to_string()],
        )
        .attr("llm_no_verbs", Vec::<String>::new())
        .attr("is_bimanual", H5Attr::Bool(false))
        .attr("has_confidences", true)
        .attr("session", 17i64)
        .attr("fps", 30.0f64)
        .attr_at("transforms/leftHand", "frame", "camera")
        .attr_at("transforms", "joints", vec!["leftHand".to_string()]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("0.hdf5");
    write_h5(&path, &tree).unwrap();
    let seen = dump(&path);
    check_datasets(&tree, &seen);
    assert_eq!(
        seen["datasets"]["rgb/preview"]["chunks"],
        serde_json::json!([2, 6, 8, 3])
    );

    let root = &seen["attrs"]["/"];
    let names: Vec<&String> = root.as_object().unwrap().keys().collect();
    assert_eq!(names.len(), 8, "{root:#}");
    assert_eq!(root["llm_description"]["type"], "str");
    assert_eq!(root["llm_description"]["value"], description);
    assert_eq!(root["which_llm_description"]["type"], "str");
    assert_eq!(root["which_llm_description"]["value"], "2");
    let verbs = &root["llm_verbs"];
    assert_eq!(verbs["type"], "ndarray", "{verbs}");
    assert_eq!(verbs["dtype"], "object", "{verbs}");
    assert_eq!(verbs["shape"], serde_json::json!([3]));
    assert_eq!(verbs["element_types"], serde_json::json!(["str"]));
    assert_eq!(verbs["value"], serde_json::json!(["pick", "place", "hold"]));
    let none = &root["llm_no_verbs"];
    assert_eq!(none["shape"], serde_json::json!([0]), "{none}");
    assert_eq!(none["value"], serde_json::json!([]), "{none}");
    for (name, want) in [("is_bimanual", false), ("has_confidences", true)] {
        let b = &root[name];
        assert_eq!(b["type"], "bool", "{name}: {b}"); // numpy.bool (numpy 2's bool_)
        assert_eq!(b["dtype"], "bool", "{name}: {b}");
        assert_eq!(b["value"], want, "{name}: {b}");
    }
    assert_eq!(root["session"]["dtype"], "int64");
    assert_eq!(root["session"]["value"], 17);
    assert_eq!(root["fps"]["dtype"], "float64");
    assert_eq!(root["fps"]["value"], 30.0);

    let frame = &seen["attrs"]["transforms/leftHand"]["frame"];
    assert_eq!(frame["type"], "str");
    assert_eq!(frame["value"], "camera");
    let joints = &seen["attrs"]["transforms"]["joints"];
    assert_eq!(joints["value"], serde_json::json!(["leftHand"]));

    // The same tree written again, later, gives the same bytes.
    std::thread::sleep(std::time::Duration::from_millis(1100));
    let again = dir.path().join("again.hdf5");
    write_h5(&again, &tree).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
}
