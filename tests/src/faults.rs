//! Fault injection shared by the `faults` e2e module and the `faults` bench: seeded SIGKILLs of a
//! running stage, the temporary names every stage writes under, the check that every file under
//! a final name is complete, a size-limited run (a write past the limit fails with `EFBIG`, the
//! disk-full case of one file) and a child's peak RSS.
//!
//! # Temporary names (how each stage writes)
//!
//! - `manifests::store::Location::write` (every manifest table and JSON sidecar, the curate
//!   job's `_job/` files, the shard index, `wamdata.json`): `name#<n>` beside the final name,
//!   then a rename ([`wamdata_manifests::store::is_staging_name`]).
//! - the shard writer: `shards/.shard-<k>.bin.tmp`, synced, then all renamed to `shard-<k>.bin`
//!   once every shard is complete.
//! - the trainer: a checkpoint is built in `checkpoints/.tmp-step-<n>/` and renamed to
//!   `step-<n>/`; a pruned one is renamed to `.trash-step-<n>/` and then removed;
//!   `latest.json`, `config.toml`, `metrics.jsonl` (when rewritten) and `checkpoint.json` go
//!   through `<stem>.tmp` (`Path::with_extension("tmp")`), then a rename.
//!
//! So a path is temporary when a component starts with `.tmp-` or `.trash-`, a file name ends
//! in `.tmp`, or a file name is a staging name.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::wamdata_bin;

/// SplitMix64: a seeded stream of kill moments.
#[derive(Debug, Clone)]
pub struct Seeded(pub u64);

impl Seeded {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A uniform fraction in `[lo, hi)` (1/10,000 resolution).
    pub fn fraction(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() % 10_000) as f64 / 10_000.0
    }
}

/// `wamdata` with `args`, environment cleared of the knobs the tests do not set.
pub fn command(args: &[String]) -> Command {
    let mut c = Command::new(wamdata_bin());
    c.args(args)
        .env_remove("RUST_LOG")
        .env_remove("WAMDATA_THREADS");
    c
}

/// Runs `wamdata args` to completion; its output and wall time.
pub fn run_timed(args: &[String]) -> (Output, Duration) {
    let t0 = Instant::now();
    let out = command(args).output().expect("cannot start wamdata");
    (out, t0.elapsed())
}

/// What one SIGKILL hit.
#[derive(Debug, Clone, Copy)]
pub struct Kill {
    /// How long after the start the signal was sent.
    pub after: Duration,
    /// The process had already exited when the signal came (the kill was a no-op).
    pub had_finished: bool,
}

/// Starts `wamdata args`, sends SIGKILL after `delay` and reaps it.
pub fn kill_after(args: &[String], delay: Duration) -> Kill {
    let mut child: Child = command(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cannot start wamdata");
    std::thread::sleep(delay);
    let had_finished = child.try_wait().ok().flatten().is_some();
    let _ = child.kill(); // SIGKILL on Unix
    let _ = child.wait();
    Kill {
        after: delay,
        had_finished,
    }
}

/// Whether `rel` (a path relative to an output root, `/`-separated) is a temporary name of one
/// of the stages (module docs).
pub fn is_temporary(rel: &str) -> bool {
    let mut parts = rel.split('/').peekable();
    while let Some(p) = parts.next() {
        if p.starts_with(".tmp-") || p.starts_with(".trash-") {
            return true;
        }
        if parts.peek().is_none() {
            return p.ends_with(".tmp") || wamdata_manifests::store::is_staging_name(p);
        }
    }
    false
}

/// Every file and directory below `root` (relative, `/`-separated, sorted); directories end
/// in `/`.
pub fn walk(root: &Path) -> Vec<String> {
    fn go(dir: &Path, root: &Path, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let rel = p
                .strip_prefix(root)
                .map(|r| r.to_string_lossy().replace('\\', "/"))
                .unwrap_or_default();
            if p.is_dir() {
                out.push(format!("{rel}/"));
                go(&p, root, out);
            } else {
                out.push(rel);
            }
        }
    }
    let mut out = Vec::new();
    go(root, root, &mut out);
    out.sort();
    out
}

/// The temporary files and directories left under `root`.
pub fn temporary_paths(root: &Path) -> Vec<String> {
    walk(root)
        .into_iter()
        .filter(|r| is_temporary(r.trim_end_matches('/')))
        .collect()
}

/// How the files of a killed output are judged complete.
#[derive(Debug, Clone, Default)]
pub struct Completeness {
    /// An uninterrupted run's output: a file of the same name must have the same bytes.
    pub reference: Option<PathBuf>,
    /// Names (relative) whose bytes legitimately differ between runs (timings): checked by
    /// format only.
    pub volatile: Vec<String>,
}

/// Every problem with a file under a final name below `root`: a file that differs from the
/// clean run's file of the same name, or that is not complete in its own format (a Parquet
/// file without its footer, JSON / JSON Lines / TOML that does not parse or lacks its final
/// newline, a safetensors file shorter than its header says), or that a manifest under a final
/// name lists with other bytes (`wamdata.json` outputs, `index.json` shards, `checkpoint.json`
/// digests, `latest.json`'s checkpoint). Empty when the output is sound.
pub fn incomplete_files(root: &Path, how: &Completeness) -> Vec<String> {
    let mut problems = Vec::new();
    for rel in walk(root) {
        if rel.ends_with('/') || is_temporary(&rel) {
            continue;
        }
        let path = root.join(&rel);
        let Ok(bytes) = std::fs::read(&path) else {
            problems.push(format!("{rel}: unreadable"));
            continue;
        };
        if let Some(r) = &how.reference
            && !how.volatile.contains(&rel)
            && let Ok(want) = std::fs::read(r.join(&rel))
        {
            if want != bytes {
                problems.push(format!(
                    "{rel}: {} bytes, the clean run's file has {} bytes and other content",
                    bytes.len(),
                    want.len()
                ));
            }
            continue;
        }
        if let Err(e) = check_format(&rel, &bytes) {
            problems.push(format!("{rel}: {e}"));
        }
    }
    problems.extend(listing_problems(root));
    problems
}

/// Checks `bytes` as the format the name's extension says.
pub fn check_format(rel: &str, bytes: &[u8]) -> Result<(), String> {
    let ext = rel.rsplit_once('.').map_or("", |(_, e)| e);
    match ext {
        "parquet" => check_parquet(bytes),
        "json" => serde_json::from_slice::<serde_json::Value>(bytes)
            .map(|_| ())
            .map_err(|e| format!("not complete JSON: {e}")),
        "jsonl" => {
            if !bytes.is_empty() && !bytes.ends_with(b"\n") {
                return Err("the last JSON line is not terminated (a torn append)".into());
            }
            for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
                if !line.is_empty() {
                    serde_json::from_slice::<serde_json::Value>(line)
                        .map_err(|e| format!("line {}: not JSON: {e}", i + 1))?;
                }
            }
            Ok(())
        }
        "toml" => {
            let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8: {e}"))?;
            toml::from_str::<toml::Value>(text)
                .map(|_| ())
                .map_err(|e| format!("not complete TOML: {e}"))
        }
        "safetensors" => check_safetensors(bytes),
        "md" | "txt" => std::str::from_utf8(bytes)
            .map(|_| ())
            .map_err(|e| format!("not UTF-8: {e}")),
        _ => Ok(()),
    }
}

/// A Parquet file: `PAR1` at both ends, and a footer (metadata length, then `PAR1`) that fits
/// between them (a file cut short lacks the footer: the writer puts it last).
fn check_parquet(bytes: &[u8]) -> Result<(), String> {
    let n = bytes.len();
    if n < 12 || &bytes[..4] != b"PAR1" || &bytes[n - 4..] != b"PAR1" {
        return Err(format!(
            "not a complete Parquet file ({n} bytes, no PAR1 at both ends)"
        ));
    }
    let meta = u32::from_le_bytes([bytes[n - 8], bytes[n - 7], bytes[n - 6], bytes[n - 5]]);
    if u64::from(meta) > (n as u64) - 12 {
        return Err(format!(
            "a Parquet footer of {meta} bytes in a file of {n} bytes"
        ));
    }
    Ok(())
}

/// A safetensors file: `u64` LE header length, JSON header, data whose length is the largest
/// tensor end offset.
fn check_safetensors(bytes: &[u8]) -> Result<(), String> {
    let head = bytes
        .get(..8)
        .ok_or("shorter than the 8-byte header length")?;
    let n = u64::from_le_bytes(head.try_into().map_err(|_| "header length")?);
    if n > (bytes.len() as u64).saturating_sub(8) {
        return Err(format!(
            "header of {n} bytes in a file of {} bytes",
            bytes.len()
        ));
    }
    let n = n as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n])
        .map_err(|e| format!("the header is not JSON: {e}"))?;
    let end = header
        .as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| k.as_str() != "__metadata__")
                .filter_map(|(_, v)| v["data_offsets"][1].as_u64())
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0);
    let data = (bytes.len() - 8 - n) as u64;
    if data != end {
        return Err(format!(
            "{data} data bytes, the header's tensors end at {end}"
        ));
    }
    Ok(())
}

fn read_json(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

fn blake3_of(path: &Path) -> Option<String> {
    std::fs::read(path)
        .ok()
        .map(|b| blake3::hash(&b).to_hex().to_string())
}

/// What the manifests under final names below `root` list, checked against the files.
fn listing_problems(root: &Path) -> Vec<String> {
    let mut problems = Vec::new();
    for rel in walk(root) {
        if is_temporary(&rel) {
            continue;
        }
        let name = rel.rsplit('/').next().unwrap_or("");
        let path = root.join(&rel);
        let dir = path.parent().unwrap_or(root).to_path_buf();
        let Some(v) = (matches!(
            name,
            "wamdata.json" | "index.json" | "checkpoint.json" | "latest.json"
        ))
        .then(|| read_json(&path))
        .flatten() else {
            continue;
        };
        let mut listed: Vec<(String, String)> = Vec::new();
        match name {
            "wamdata.json" => {
                for o in v["outputs"].as_array().into_iter().flatten() {
                    if let (Some(p), Some(d)) = (o["path"].as_str(), o["blake3"].as_str()) {
                        listed.push((p.to_string(), d.to_string()));
                    }
                }
            }
            "index.json" => {
                for s in v["shards"].as_array().into_iter().flatten() {
                    if let (Some(p), Some(d)) = (s["file"].as_str(), s["blake3"].as_str()) {
                        listed.push((p.to_string(), d.to_string()));
                    }
                }
                if let (Some(p), Some(d)) = (
                    v["segments"]["file"].as_str(),
                    v["segments"]["blake3"].as_str(),
                ) {
                    listed.push((p.to_string(), d.to_string()));
                }
            }
            "checkpoint.json" => {
                for (f, k) in [
                    ("model.safetensors", "model_blake3"),
                    ("optimizer.safetensors", "optimizer_blake3"),
                ] {
                    if let Some(d) = v[k].as_str() {
                        listed.push((f.to_string(), d.to_string()));
                    }
                }
            }
            _ => {
                // latest.json: its checkpoint is complete (checkpoint.json present).
                if let Some(c) = v["checkpoint"].as_str()
                    && !dir.join(c).join("checkpoint.json").is_file()
                {
                    problems.push(format!("{rel}: names {c}, which holds no checkpoint.json"));
                }
            }
        }
        for (p, want) in listed {
            match blake3_of(&dir.join(&p)) {
                None => problems.push(format!("{rel}: lists {p}, which is missing")),
                Some(got) if got != want => problems.push(format!(
                    "{rel}: lists {p} with digest {want}, the file has {got}"
                )),
                Some(_) => {}
            }
        }
    }
    problems
}

/// Runs `wamdata args` with every file it writes limited to `max_file_bytes` (`prlimit
/// --fsize`). SIGXFSZ keeps its default action here (it kills the process): `wamdata` itself
/// ignores it, so a write past the limit fails with `EFBIG`, "File too large", the way a full
/// disk fails it with `ENOSPC`; a build that did not would die of the signal (exit 153), which
/// the callers count as a failure. Needs `sh` and util-linux's `prlimit`.
pub fn run_with_file_size_limit(args: &[String], max_file_bytes: u64) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg("exec prlimit --fsize=\"$0\" -- \"$@\"")
        .arg(max_file_bytes.to_string())
        .arg(wamdata_bin())
        .args(args)
        .env_remove("RUST_LOG")
        .env_remove("WAMDATA_THREADS")
        .output()
        .expect("cannot start sh (prlimit from util-linux is needed)")
}

/// Peak resident set of a finished child, KiB.
#[derive(Debug, Clone, Copy)]
pub struct Peak {
    /// Peak RSS in KiB.
    pub kib: u64,
    /// `exact`: the kernel's `ru_maxrss` of the child (through the project's Python `resource`
    /// module); otherwise the child's `VmHWM` read every 5 ms while it ran (a lower bound).
    pub exact: bool,
}

/// Runs `wamdata args` to completion and measures its peak RSS; the output, the peak and the
/// wall time.
pub fn run_peak_rss(args: &[String]) -> (Output, Peak, Duration) {
    let py = crate::workspace_root().join(".venv/bin/python");
    let t0 = Instant::now();
    if py.exists() {
        // The child's ru_maxrss, printed last on stderr.
        let script = "import resource,subprocess,sys\n\
                      p=subprocess.run(sys.argv[1:],capture_output=True)\n\
                      sys.stdout.buffer.write(p.stdout)\n\
                      sys.stderr.buffer.write(p.stderr)\n\
                      sys.stderr.write('\\nWAMDATA_MAXRSS_KIB=%d\\n' % resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n\
                      sys.exit(p.returncode if p.returncode >= 0 else 128 - p.returncode)\n";
        let mut out = Command::new(&py)
            .arg("-c")
            .arg(script)
            .arg(wamdata_bin())
            .args(args)
            .env_remove("RUST_LOG")
            .env_remove("WAMDATA_THREADS")
            .output()
            .expect("cannot start python");
        let dt = t0.elapsed();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        if let Some((before, kib)) = err.rsplit_once("\nWAMDATA_MAXRSS_KIB=")
            && let Ok(kib) = kib.trim().parse()
        {
            out.stderr = before.as_bytes().to_vec();
            return (out, Peak { kib, exact: true }, dt);
        }
        return (
            out,
            Peak {
                kib: 0,
                exact: true,
            },
            dt,
        );
    }
    let mut child = command(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start wamdata");
    let status = format!("/proc/{}/status", child.id());
    let (mut out_r, mut err_r) = (child.stdout.take(), child.stderr.take());
    let t_out = std::thread::spawn(move || {
        let mut b = Vec::new();
        if let Some(r) = out_r.as_mut() {
            let _ = std::io::Read::read_to_end(r, &mut b);
        }
        b
    });
    let t_err = std::thread::spawn(move || {
        let mut b = Vec::new();
        if let Some(r) = err_r.as_mut() {
            let _ = std::io::Read::read_to_end(r, &mut b);
        }
        b
    });
    let mut kib = 0;
    loop {
        if let Ok(s) = std::fs::read_to_string(&status)
            && let Some(v) = s
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        {
            kib = kib.max(v);
        }
        if child.try_wait().ok().flatten().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = child.wait().expect("wait");
    let out = Output {
        status,
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    };
    (out, Peak { kib, exact: false }, t0.elapsed())
}

/// Copies the directory tree `from` to `to`.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("create directory");
    for e in std::fs::read_dir(from)
        .expect("readable directory")
        .flatten()
    {
        let p = e.path();
        let dst = to.join(e.file_name());
        if p.is_dir() {
            copy_tree(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).expect("copy");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names() {
        for t in [
            "a/b.parquet#1",
            "_job/results/x.parquet#12",
            "shards/.shard-00001.bin.tmp",
            "checkpoints/.tmp-step-00000002/model.safetensors",
            "checkpoints/.tmp-step-00000002",
            "latest.tmp",
            "checkpoints/step-00000002/checkpoint.tmp",
        ] {
            assert!(is_temporary(t), "{t}");
        }
        for f in [
            "a/b.parquet",
            "c#d.txt",
            "shards/shard-00001.bin",
            "checkpoints/step-00000002/model.safetensors",
            "latest.json",
        ] {
            assert!(!is_temporary(f), "{f}");
        }
    }

    #[test]
    fn formats_are_checked() {
        assert!(check_format("a.json", b"{\"a\": 1}").is_ok());
        assert!(check_format("a.json", b"{\"a\": ").is_err());
        assert!(check_format("m.jsonl", b"{}\n{}\n").is_ok());
        assert!(check_format("m.jsonl", b"{}\n{\"st").is_err());
        assert!(check_format("c.toml", b"a = 1\n").is_ok());
        assert!(check_format("c.toml", b"a = [1,").is_err());
        assert!(check_format("t.parquet", b"PAR1 not really PAR1").is_err());
        // safetensors: one f32 tensor of 2 values
        let header = br#"{"x":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
        let mut st = (header.len() as u64).to_le_bytes().to_vec();
        st.extend_from_slice(header);
        st.extend_from_slice(&[0u8; 8]);
        assert!(check_format("m.safetensors", &st).is_ok());
        st.pop();
        assert!(check_format("m.safetensors", &st).is_err());
    }

    #[test]
    fn seeded_fractions_are_in_range_and_repeat() {
        let (mut a, mut b) = (Seeded(7), Seeded(7));
        for _ in 0..100 {
            let f = a.fraction(0.1, 0.9);
            assert!((0.1..0.9).contains(&f));
            assert_eq!(f, b.fraction(0.1, 0.9));
        }
    }
}
