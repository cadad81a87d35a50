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

/// A `--scale tiny` sample written by this build's `wamdata sample-data --seed <seed>`, shared by
/// every test (nextest runs each test in its own process, so the sample is cached on disk under
/// `target/`, keyed by the binary's size and modification time: a rebuilt generator writes a
/// fresh one). Concurrent first calls race harmlessly: `sample-data` writes to a temporary
/// directory and renames it, and a loser of the race uses the winner's directory.
pub fn tiny_sample(seed: u64) -> PathBuf {
    let bin = wamdata_bin();
    let meta = std::fs::metadata(&bin).expect("the wamdata binary exists");
    let stamp = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    let dir = profile_dir()
        .join("wamdata-test-samples")
        .join(format!("tiny-seed{seed}-{}-{stamp}", meta.len()));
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
