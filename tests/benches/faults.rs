//! The fault-injection runner with the full counts (docs/faults.md):
//! `cargo bench -p wamdata-tests --bench faults`.
//!
//! 1. SIGKILL: for `curate`, `shard` (the tiny sample's whole plan) and `train` (6 steps, a
//!    checkpoint every 2), `WAMDATA_FAULT_TRIALS` trials (default 20) of two kills at seeded
//!    moments and a rerun, compared with an uninterrupted run; prints stage, trials, survived,
//!    identical.
//! 2. Disk full (a per-file size limit, `EFBIG`): shard, curate and train checkpoints.
//! 3. Bounded memory: a `WAMDATA_FAULT_EPISODES`-episode curated manifest (default 100,000)
//!    through `wamdata mix` and `wamdata stats` (curated and plan), peak RSS printed; and, when
//!    the `dump_metrics` example of wamdata-curate is built in this profile, the vision metrics of
//!    a 10-minute 640×480 video.
//!
//! `WAMDATA_BIN` names the binary (otherwise this profile's build); `WAMDATA_FAULT_SEED` the kill
//! seed (default 1); `WAMDATA_FAULT_STAGES` a comma list of the stages to kill (default all); `WAMDATA_FAULT_ONLY` a comma list of sections to run (`kill`, `disk`,
//! `memory`, `video`); `WAMDATA_FAULT_CUT=1` the CI-light inputs (2 episodes per source curated, 1
//! per source planned, 3 windows per segment) for a quicker full count.

use std::path::{Path, PathBuf};
use std::time::Instant;

use wamdata_tests::faults::run_peak_rss;
use wamdata_tests::scale::{synth_curated, write_curated_dir};
use wamdata_tests::trials::{
    Cut, DiskFull, TRAIN_TOML, TrialsReport, curate_stage, disk_full_checks, inputs, run_trials,
    shard_stage, train_stage,
};
use wamdata_tests::{tiny_sample, workspace_root};

fn env_u64(k: &str, d: u64) -> u64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

fn wants(section: &str) -> bool {
    std::env::var("WAMDATA_FAULT_ONLY")
        .map(|v| v.split(',').any(|s| s.trim() == section))
        .unwrap_or(true)
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn main() {
    let trials = env_u64("WAMDATA_FAULT_TRIALS", 20) as usize;
    let seed = env_u64("WAMDATA_FAULT_SEED", 1);
    let n_episodes = env_u64("WAMDATA_FAULT_EPISODES", 100_000) as usize;
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let work = tmp.path();
    println!("wamdata binary: {}", wamdata_tests::wamdata_bin().display());
    let t0 = Instant::now();
    let mut failed = false;

    let needs_inputs = wants("kill") || wants("disk");
    let inp = needs_inputs.then(|| {
        let sample = tiny_sample(0);
        let cut = if env_u64("WAMDATA_FAULT_CUT", 0) == 1 {
            // The CI-light inputs: 2 episodes per source curated, 1 per source planned, 3
            // windows per segment.
            Cut {
                episodes_per_source: Some(2),
                plan_per_source: Some(1),
                windows_per_segment: Some(3),
            }
        } else {
            Cut::default()
        };
        let i = inputs(&sample, &work.join("inputs"), cut);
        println!(
            "inputs: the tiny sample (seed 0) through ingest, curate, mix, shard, cut {cut:?} ({:.0} s)",
            t0.elapsed().as_secs_f64()
        );
        i
    });
    let cfg = work.join("train.toml");
    std::fs::write(&cfg, TRAIN_TOML).expect("write train.toml");

    if wants("kill")
        && let Some(inp) = &inp
    {
        let only: Option<String> = std::env::var("WAMDATA_FAULT_STAGES").ok();
        let stages = [
            curate_stage(&inp.episodes, 2),
            shard_stage(&inp.plan, &inp.episodes, 2),
            train_stage(&inp.shards, &cfg, 6),
        ];
        let mut rows = Vec::new();
        for (k, st) in stages.iter().enumerate() {
            if only
                .as_ref()
                .is_some_and(|o| !o.split(',').any(|x| x.trim() == st.name))
            {
                continue;
            }
            let dir = work.join(format!("kill-{}", st.name));
            let t = Instant::now();
            let r = run_trials(st, &dir, trials, 2, seed.wrapping_add(k as u64));
            println!(
                "{}: {} trials in {:.0} s",
                st.name,
                r.trials,
                t.elapsed().as_secs_f64()
            );
            for f in &r.failures {
                println!("  FAIL {f}");
            }
            failed |= !r.failures.is_empty();
            rows.push(r);
            let _ = std::fs::remove_dir_all(&dir);
        }
        println!(
            "\nSIGKILL at seeded moments (seed {seed}, 2 kills per trial), then a rerun:\n{}",
            TrialsReport::header()
        );
        for r in &rows {
            println!("{}", r.row());
        }
        println!();
    }

    if wants("disk")
        && let Some(inp) = &inp
    {
        let reference = work.join("train-4");
        let tr = train_stage(&inp.shards, &cfg, 4);
        let out = std::process::Command::new(wamdata_tests::wamdata_bin())
            .args((tr.args)(&reference))
            .output()
            .expect("train");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows = disk_full_checks(inp, &work.join("disk"), &cfg, Some(&reference));
        println!("Disk full (every file limited in size; writes past it fail with EFBIG):");
        println!("{}", DiskFull::header());
        for r in &rows {
            println!("{}", r.row());
            failed |= !r.problems.is_empty();
        }
        println!();
    }

    if wants("memory") {
        let dir = work.join("scale");
        let t = Instant::now();
        let rows = synth_curated(n_episodes, 7);
        let frames: u64 = rows.iter().map(|r| r.num_frames).sum();
        let curated = dir.join("curated");
        let bytes = write_curated_dir(&curated, &rows);
        drop(rows);
        println!(
            "Bounded memory: a synthetic curated manifest of {n_episodes} episodes, {frames} frames, \
             curated.parquet {bytes} bytes (made in {:.1} s)",
            t.elapsed().as_secs_f64()
        );
        println!("| command | exit | wall, s | peak RSS, MiB |\n|---|---|---|---|");
        let plan = dir.join("plan");
        let runs: Vec<(String, Vec<String>)> = vec![
            (
                "wamdata mix".into(),
                vec![
                    "--quiet".into(),
                    "mix".into(),
                    "--in".into(),
                    s(&curated),
                    "--out".into(),
                    s(&plan),
                ],
            ),
            (
                "wamdata stats (curated, --no-signals)".into(),
                vec![
                    "--json".into(),
                    "stats".into(),
                    s(&curated),
                    "--no-signals".into(),
                ],
            ),
            (
                "wamdata stats (plan)".into(),
                vec!["--json".into(), "stats".into(), s(&plan)],
            ),
        ];
        for (name, args) in runs {
            let (out, peak, dt) = run_peak_rss(&args);
            println!(
                "| {name} | {} | {:.2} | {:.1}{} |",
                out.status.code().unwrap_or(-1),
                dt.as_secs_f64(),
                peak.kib as f64 / 1024.0,
                if peak.exact { "" } else { " (VmHWM polled)" }
            );
            if !out.status.success() {
                failed = true;
                println!("  FAIL: {}", String::from_utf8_lossy(&out.stderr).trim());
            }
        }
        println!();
    }

    if wants("video") {
        video_rss(work);
    }
    println!("total {:.0} s", t0.elapsed().as_secs_f64());
    if failed {
        eprintln!("some fault checks failed (FAIL lines above)");
        std::process::exit(1);
    }
}

/// The peak RSS of curate's vision metrics over a 10-minute 640×480 video (`dump_metrics`), when
/// that example is built in this profile.
fn video_rss(work: &Path) {
    let exe = std::env::current_exe().unwrap_or_default();
    let profile = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("target/release"));
    let dump: PathBuf = profile.join("examples/dump_metrics");
    if !dump.exists() {
        println!(
            "10-minute video: skipped ({} is not built: cargo build --release -p wamdata-curate --example dump_metrics)",
            dump.display()
        );
        return;
    }
    let video = work.join("ten-minutes.mp4");
    let t = Instant::now();
    let ok = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-f", "lavfi", "-i"])
        .arg("testsrc2=size=640x480:rate=30")
        .args([
            "-t",
            "600",
            "-c:v",
            "libx264",
            "-preset",
            "ultrafast",
            "-g",
            "60",
        ])
        .args(["-pix_fmt", "yuv420p", "-y"])
        .arg(&video)
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        println!("10-minute video: skipped (ffmpeg could not make the video)");
        return;
    }
    let made = t.elapsed().as_secs_f64();
    // dump_metrics is not wamdata: run it through the same measurement with python or polling.
    let script = "import resource,subprocess,sys\n\
                  p=subprocess.run(sys.argv[1:],stdout=subprocess.DEVNULL,stderr=subprocess.DEVNULL)\n\
                  print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n";
    let py = workspace_root().join(".venv/bin/python");
    let t = Instant::now();
    let out = std::process::Command::new(&py)
        .arg("-c")
        .arg(script)
        .arg(&dump)
        .arg(&video)
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let mut it = text.split_whitespace();
            let (rc, kib) = (it.next().unwrap_or("?"), it.next().unwrap_or("0"));
            println!(
                "10-minute 640×480 video (18,000 frames, made in {made:.0} s): dump_metrics exit {rc}, \
                 {:.1} s, peak RSS {:.1} MiB",
                t.elapsed().as_secs_f64(),
                kib.parse::<f64>().unwrap_or(0.0) / 1024.0
            );
        }
        _ => println!(
            "10-minute video: skipped (no {} to measure with)",
            py.display()
        ),
    }
}
