//! Helpers for the end-to-end tests: locating (and if needed building) the `wamdata` binary and
//! the project's Python test environment, and running them with clear failures.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The cargo profile directory the running test binary lives in (`target/debug`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    // target/<profile>/deps/e2e-<hash>
    exe.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("target/debug"))
}

/// The `wamdata` binary of this build. Built on first use with the same target selection the test
/// run used (`--workspace --all-targets`, so cargo resolves the same features and reuses every
/// artifact; building `-p wamdata-cli` alone would resolve other features and rebuild half the
/// dependency tree). `scripts/test.sh` builds it before the tests, so this is normally a no-op.
///
/// `WAMDATA_BIN` names a binary to use instead (a release build, or one built beforehand).
pub fn wamdata_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(bin) = std::env::var_os("WAMDATA_BIN") {
            return PathBuf::from(bin);
        }
        let dir = profile_dir();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let target_dir = dir.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace_root())
            .args([
                "build",
                "-q",
                "--workspace",
                "--all-targets",
                "--target-dir",
            ])
            .arg(&target_dir);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("cannot run cargo to build wamdata");
        assert!(status.success(), "building the wamdata binary failed");
        dir.join("wamdata")
    })
    .clone()
}

/// Runs `wamdata` with `args`, returning its output (never panics on a non-zero exit).
pub fn wamdata(args: &[&str]) -> Output {
    Command::new(wamdata_bin())
        .args(args)
        .env_remove("RUST_LOG")
        .env_remove("WAMDATA_THREADS")
        .output()
        .expect("cannot start wamdata")
}

/// Runs `wamdata`, asserting success, and returns its stdout.
pub fn wamdata_ok(args: &[&str]) -> String {
    let out = wamdata(args);
    assert!(
        out.status.success(),
        "wamdata {args:?} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("stdout is UTF-8")
}

/// The project's Python (`.venv`, made by `scripts/setup.sh --deps-only`), or `WAMDATA_PYTHON`.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("WAMDATA_PYTHON") {
        return PathBuf::from(p);
    }
    let p = workspace_root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup.sh --deps-only to create the test environment",
        p.display()
    );
    p
}

/// Runs a script of `tests/py/` with the project's Python, asserting success; returns stdout.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let path = workspace_root().join("tests/py").join(script);
    let out = Command::new(python())
        .arg(&path)
        .args(args)
        .output()
        .expect("cannot start python");
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        path.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("stdout is UTF-8")
}

/// `<size>-<modification time in ns>` of this build's `wamdata` binary: the key of the on-disk
/// test caches, so a rebuilt binary makes fresh ones.
fn binary_stamp() -> String {
    let bin = wamdata_bin();
    let meta = std::fs::metadata(&bin).expect("the wamdata binary exists");
    let stamp = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    format!("{}-{stamp}", meta.len())
}

/// The directory of the on-disk test caches (`target/debug/wamdata-test-samples`).
fn cache_root() -> PathBuf {
    profile_dir().join("wamdata-test-samples")
}

/// A `--scale tiny` sample written by this build's `wamdata sample-data --seed <seed>`, shared by
/// every test (nextest runs each test in its own process, so the sample is cached on disk under
/// `target/`, keyed by the binary's size and modification time: a rebuilt generator writes a
/// fresh one). Concurrent first calls race harmlessly: `sample-data` writes to a temporary
/// directory and renames it, and a loser of the race uses the winner's directory.
pub fn tiny_sample(seed: u64) -> PathBuf {
    let dir = cache_root().join(format!("tiny-seed{seed}-{}", binary_stamp()));
    if dir.join("ground_truth.json").exists() {
        return dir;
    }
    std::fs::create_dir_all(dir.parent().expect("has a parent")).expect("cache directory");
    // One writer at a time (nextest starts the tests that need the sample together): the first
    // takes a lock file, the others wait for its sample (a lock older than 10 minutes is stale).
    let lock = dir.with_extension("lock");
    let start = std::time::Instant::now();
    loop {
        if dir.join("ground_truth.json").exists() {
            return dir;
        }
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(_) => break,
            Err(_) if start.elapsed() > std::time::Duration::from_secs(600) => {
                let _ = std::fs::remove_file(&lock);
            }
            Err(_) => std::thread::sleep(std::time::Duration::from_millis(200)),
        }
    }
    let out = wamdata(&[
        "--quiet",
        "sample-data",
        "--scale",
        "tiny",
        "--seed",
        &seed.to_string(),
        "--out",
        dir.to_str().expect("UTF-8 path"),
    ]);
    let _ = std::fs::remove_file(&lock);
    assert!(
        out.status.success() || dir.join("ground_truth.json").exists(),
        "wamdata sample-data failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

/// Removes a lock file when dropped (also when the builder panics, so waiters go on at once).
struct LockGuard(PathBuf);

impl Drop for LockGuard {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A directory of the on-disk test cache, `<cache>/<name>-<binary stamp>`, made once by `build`
/// for all the test processes of a run (nextest runs each test in its own process).
///
/// The directory is built in place, not renamed into place, because the stages record their
/// inputs' absolute paths (the lineage `wamdata shard` follows): one process takes the lock file
/// `<name>-<stamp>.lock`, removes what a crashed builder may have left, runs `build` into the
/// directory and then writes `<name>-<stamp>.done`; the others wait for that marker. A lock older
/// than 20 minutes is stale. Tests only read what these directories hold: a test that changes
/// an input works on its own copy.
fn cached_dir(name: &str, build: impl FnOnce(&Path)) -> PathBuf {
    let dir = cache_root().join(format!("{name}-{}", binary_stamp()));
    let done = dir.with_extension("done");
    let lock = dir.with_extension("lock");
    std::fs::create_dir_all(cache_root()).expect("cache directory");
    loop {
        if done.exists() {
            return dir;
        }
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(_) => break,
            Err(_) => {
                let stale = std::fs::metadata(&lock)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > std::time::Duration::from_secs(1200));
                if stale {
                    let _ = std::fs::remove_file(&lock);
                } else {
                    std::thread::sleep(std::time::Duration::from_millis(200));
                }
            }
        }
    }
    let _guard = LockGuard(lock);
    if done.exists() {
        // finished between our last look and taking the lock
        return dir;
    }
    if dir.exists() {
        std::fs::remove_dir_all(&dir).expect("remove a partial cache directory");
    }
    std::fs::create_dir_all(&dir).expect("cache directory");
    build(&dir);
    std::fs::write(&done, b"").expect("cache marker");
    dir
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// The episode manifest of [`tiny_sample`]`(seed)`: `wamdata ingest` with the sample's
/// `sources.toml`, cached on disk for every test process ([`cached_dir`]). For the tests that
/// need an episode manifest as their input; ingest itself is tested in `ingest`, which runs it.
pub fn tiny_episodes(seed: u64) -> PathBuf {
    let sample = tiny_sample(seed);
    cached_dir(&format!("tiny-seed{seed}-ingest"), |dir| {
        wamdata_ok(&[
            "--quiet",
            "ingest",
            "--config",
            path_str(&sample.join("sources.toml")),
            "--out",
            path_str(&dir.join("episodes")),
        ]);
    })
    .join("episodes")
}

/// [`tiny_episodes`] through `wamdata curate` (the built-in config) and `wamdata mix` (the
/// built-in recipe), as the tests that need a curated manifest or a plan as their input use it.
#[derive(Debug, Clone)]
pub struct TinyPlan {
    /// The episode manifest ([`tiny_episodes`]).
    pub episodes: PathBuf,
    /// The curated manifest.
    pub curated: PathBuf,
    /// The mixture plan of the curated manifest.
    pub plan: PathBuf,
}

/// [`TinyPlan`] of the tiny sample of `seed`, cached on disk ([`cached_dir`]). Curation and
/// mixing are tested (determinism included) in `curate_job`, `curate_signal` and `mix`.
pub fn tiny_plan(seed: u64) -> TinyPlan {
    let episodes = tiny_episodes(seed);
    let dir = cached_dir(&format!("tiny-seed{seed}-plan"), |dir| {
        let (c, p) = (dir.join("curated"), dir.join("plan"));
        wamdata_ok(&[
            "--quiet",
            "curate",
            "--in",
            path_str(&episodes),
            "--out",
            path_str(&c),
        ]);
        wamdata_ok(&[
            "--quiet",
            "mix",
            "--in",
            path_str(&c),
            "--out",
            path_str(&p),
        ]);
    });
    TinyPlan {
        episodes,
        curated: dir.join("curated"),
        plan: dir.join("plan"),
    }
}

/// Writes into `out` the plan of `tp` cut down to its first selected episode (with clip
/// windows) of each source, so the tests that shard it stay fast: `plan.parquet`, the whole
/// plan's `plan.json`, and a `wamdata.json` whose input is the curated manifest (the lineage
/// `wamdata shard` follows to the episode manifest). Returns the cut plan's clip windows.
pub fn write_plan_one_per_source(tp: &TinyPlan, out: &Path) -> u64 {
    use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest, InputDigest, digest};
    use wamdata_manifests::plan::{PlanRecord, read_plan, write_plan};
    let rows = read_plan(
        bytes::Bytes::from(std::fs::read(tp.plan.join("plan.parquet")).expect("plan.parquet")),
        "plan.parquet",
    )
    .expect("a plan");
    let mut keep: Vec<PlanRecord> = Vec::new();
    for r in rows {
        if r.windows() > 0 && !keep.iter().any(|k| k.source == r.source) {
            keep.push(r);
        }
    }
    assert!(
        keep.len() >= 4,
        "one episode of each source: {}",
        keep.len()
    );
    std::fs::create_dir_all(out).expect("plan directory");
    std::fs::write(
        out.join("plan.parquet"),
        write_plan(&keep, "plan.parquet").expect("plan bytes"),
    )
    .expect("write plan.parquet");
    std::fs::copy(tp.plan.join("plan.json"), out.join("plan.json")).expect("copy plan.json");
    let mut m = ArtifactManifest::new(ArtifactKind::Plan, "mix", "test", serde_json::Value::Null);
    m.inputs = vec![InputDigest {
        uri: path_str(&tp.curated).to_string(),
        bytes: 0,
        blake3: digest(b""),
    }];
    std::fs::write(out.join("wamdata.json"), m.to_json_bytes()).expect("write wamdata.json");
    keep.iter().map(PlanRecord::windows).sum()
}

/// The plan of one episode per source ([`write_plan_one_per_source`]) and its shard set
/// (`wamdata shard`, default config), cached on disk ([`cached_dir`]): `(plan, shards)`, the
/// inputs of the dataset card's test.
pub fn tiny_shards_one_per_source(seed: u64) -> (PathBuf, PathBuf) {
    let tp = tiny_plan(seed);
    let dir = cached_dir(&format!("tiny-seed{seed}-shards-one-per-source"), |dir| {
        let plan = dir.join("plan");
        write_plan_one_per_source(&tp, &plan);
        wamdata_ok(&[
            "--quiet",
            "shard",
            "--plan",
            path_str(&plan),
            "--out",
            path_str(&dir.join("shards")),
        ]);
    });
    (dir.join("plan"), dir.join("shards"))
}

/// `(relative path, blake3 hex)` of every file under `root`, sorted.
pub fn tree_digest(root: &Path) -> Vec<(String, String)> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<(String, String)>) {
        for e in std::fs::read_dir(dir).expect("readable directory") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(&p, root, out);
            } else {
                let bytes = std::fs::read(&p).expect("readable file");
                let rel = p
                    .strip_prefix(root)
                    .expect("under root")
                    .to_string_lossy()
                    .into_owned();
                out.push((rel, blake3::hash(&bytes).to_hex().to_string()));
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

/// `ffprobe -count_frames` on the first video stream of `path`: the stream's JSON object
/// (`codec_name`, `width`, `height`, `pix_fmt`, `nb_read_frames`, …). Panics with ffprobe's
/// message when it fails.
pub fn ffprobe_stream(path: &Path) -> serde_json::Value {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=codec_name,width,height,pix_fmt,nb_read_frames",
        ])
        .args(["-of", "json"])
        .arg(path)
        .output()
        .expect("ffprobe (the FFmpeg CLI, installed by scripts/setup.sh) is required");
    assert!(
        out.status.success(),
        "ffprobe {} failed: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("ffprobe prints JSON");
    v["streams"][0].clone()
}

pub mod faults;
pub mod scale;
pub mod trials;
