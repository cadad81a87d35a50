//! The `wamdata` Python package (python/, built into `.venv` by `scripts/setup.sh`) against the
//! Rust reader and order, with real torch and torchdata: windows bit for bit, the epoch order per
//! rank under `torchrun` (gloo, CPU) × `DataLoader` workers, exact resume (plain `DataLoader` and
//! `StatefulDataLoader`), refusals, damaged shards, and a small model that learns. A missing
//! `.venv` or extension is a failure, not a skip.

use std::path::{Path, PathBuf};
use std::process::Command;

use wamdata_shards::{RemainderPolicy, ShardSet};
use wamdata_tests::{python, tiny_shards_one_per_source, workspace_root};

/// The tiny one-episode-per-source shard set (324 windows, every source).
fn shards() -> PathBuf {
    tiny_shards_one_per_source(0).1
}

/// Fails (never skips) when the package is not installed in `.venv`.
fn require_package() {
    let out = Command::new(python())
        .args([
            "-c",
            "import wamdata, wamdata.torch, torchdata; print(wamdata.__file__)",
        ])
        .output()
        .expect("cannot start python");
    assert!(
        out.status.success(),
        "the wamdata Python package (or torch / torchdata) is not installed in .venv: run \
         scripts/setup.sh --deps-only\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `program args` in the workspace root with `env`, asserting success; returns stdout.
fn run(program: &Path, args: &[&str], env: &[(&str, &str)]) -> String {
    let mut cmd = Command::new(program);
    cmd.current_dir(workspace_root()).args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("cannot start the command");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{} {args:?} failed ({}):\n{stdout}\n{}",
        program.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The flat index (shard by shard, as `index.json` lists them) of each shard's first window.
fn first_windows(set: &ShardSet) -> Vec<u64> {
    let mut first = Vec::new();
    let mut n = 0;
    for s in &set.index().shards {
        first.push(n);
        n += s.n_windows;
    }
    first
}

fn le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn python_package_reads_what_the_rust_reader_reads() {
    require_package();
    let root = shards();
    let set = ShardSet::open(&root).expect("the shard set opens");
    let first = first_windows(&set);
    let tmp = tempfile::tempdir().expect("temp dir");
    let dump = tmp.path().join("rust");
    std::fs::create_dir_all(&dump).expect("dump dir");
    // Windows read by the Rust reader: the first and last of every shard and a few inside, and
    // the first windows of the epoch order (seed 0, epoch 0).
    let mut wanted: Vec<u64> = Vec::new();
    for (s, entry) in set.index().shards.iter().enumerate() {
        let n = entry.n_windows;
        for local in [0, n / 3, n - 1] {
            wanted.push(first[s] + local);
        }
    }
    let order = set.order(0, 0).expect("order");
    for k in 0..6 {
        let w = order.window_at(k).expect("window");
        wanted.push(first[w.shard as usize] + w.local);
    }
    wanted.sort_unstable();
    wanted.dedup();
    for &flat in &wanted {
        let s = first.partition_point(|&f| f <= flat) - 1;
        let w = wamdata_shards::WindowRef {
            shard: s as u32,
            local: flat - first[s],
            source: set.shard_specs()[s].source,
        };
        let win = set.read_window(w).expect("a window");
        let d = dump.join(flat.to_string());
        std::fs::create_dir_all(&d).expect("window dir");
        std::fs::write(d.join("frames"), &win.frames).expect("write");
        std::fs::write(d.join("actions"), le_bytes(&win.actions)).expect("write");
        std::fs::write(d.join("action_mask"), &win.action_mask).expect("write");
        std::fs::write(d.join("state"), le_bytes(&win.state)).expect("write");
        std::fs::write(d.join("state_mask"), &win.state_mask).expect("write");
        let meta = serde_json::json!({
            "language": win.language,
            "episode_id": win.provenance.episode_id,
            "source": win.provenance.source,
            "sub_dataset": win.provenance.sub_dataset,
            "embodiment": win.provenance.embodiment,
            "shape": [win.n_frames, win.height, win.width, 3],
        });
        std::fs::write(d.join("meta.json"), meta.to_string()).expect("write");
    }
    // The Rust order of seed 3, epochs 0 and 1, as flat indices.
    let mut orders = serde_json::Map::new();
    for epoch in [0u64, 1] {
        let o = set.order(3, epoch).expect("order");
        let ids: Vec<u64> = o
            .iter_from(0)
            .expect("iter")
            .map(|w| first[w.shard as usize] + w.local)
            .collect();
        orders.insert(epoch.to_string(), ids.into());
    }
    std::fs::write(
        dump.join("order_seed3.json"),
        serde_json::Value::Object(orders).to_string(),
    )
    .expect("write");
    let py = python();
    let out = run(
        &py,
        &[
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests/py/test_wamdata.py",
        ],
        &[
            ("WAMDATA_SHARDS", root.to_str().expect("utf-8")),
            ("WAMDATA_RUST_DUMP", dump.to_str().expect("utf-8")),
            ("WAMDATA_TMP", tmp.path().to_str().expect("utf-8")),
        ],
    );
    assert!(out.contains("passed"), "{out}");
    assert!(!out.contains("skipped"), "no test may be skipped:\n{out}");
}

#[test]
fn torchrun_two_ranks_two_workers_serve_the_rust_order_once() {
    require_package();
    let root = shards();
    let set = ShardSet::open(&root).expect("the shard set opens");
    let first = first_windows(&set);
    let tmp = tempfile::tempdir().expect("temp dir");
    let torchrun = python().with_file_name("torchrun");
    assert!(torchrun.exists(), "{} is missing", torchrun.display());
    let (seed, epoch) = (7u64, 1u64);
    run(
        &torchrun,
        &[
            "--standalone",
            "--nproc_per_node",
            "2",
            "tests/py/ddp_order.py",
            root.to_str().expect("utf-8"),
            tmp.path().to_str().expect("utf-8"),
            &seed.to_string(),
            &epoch.to_string(),
        ],
        &[("OMP_NUM_THREADS", "1")],
    );
    let order = set.order(seed, epoch).expect("order");
    let mut all = Vec::new();
    for rank in 0..2u32 {
        let got: serde_json::Value = serde_json::from_slice(
            &std::fs::read(tmp.path().join(format!("rank{rank}.json"))).expect("rank output"),
        )
        .expect("json");
        let slice = order
            .rank_slice(rank, 2, RemainderPolicy::Uneven)
            .expect("slice");
        let want: Vec<u64> = order
            .iter_range(slice.range())
            .expect("iter")
            .map(|w| first[w.shard as usize] + w.local)
            .collect();
        let windows: Vec<u64> = got["windows"]
            .as_array()
            .expect("windows")
            .iter()
            .map(|v| v.as_u64().expect("u64"))
            .collect();
        let index: Vec<u64> = got["index"]
            .as_array()
            .expect("index")
            .iter()
            .map(|v| v.as_u64().expect("u64"))
            .collect();
        assert_eq!(
            windows, want,
            "rank {rank}: the loader's order is the Rust order's slice"
        );
        assert_eq!(index, slice.range().collect::<Vec<_>>(), "rank {rank}");
        assert!(got["ddp_steps"].as_u64().expect("steps") > 0);
        all.extend(windows);
    }
    all.sort_unstable();
    let n = set.index().n_windows;
    assert_eq!(
        all,
        (0..n).collect::<Vec<_>>(),
        "every window exactly once across ranks × workers"
    );
}

#[test]
fn a_small_torch_model_learns_from_the_shards() {
    require_package();
    let root = shards();
    let out = run(
        &python(),
        &[
            "tests/py/train_small.py",
            root.to_str().expect("utf-8"),
            "300",
        ],
        &[("OMP_NUM_THREADS", "2")],
    );
    let line = out
        .lines()
        .find(|l| l.starts_with("loss "))
        .unwrap_or_else(|| panic!("no loss line:\n{out}"));
    let v: Vec<f64> = line
        .split_whitespace()
        .skip(1)
        .map(|x| x.parse().expect("a number"))
        .collect();
    let (first, last) = (v[0], v[1]);
    assert!(
        last < 0.7 * first,
        "the loss must fall: first 20 steps {first}, last 20 steps {last}\n{out}"
    );
}
