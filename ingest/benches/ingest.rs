//! `cargo bench -p wamdata-ingest`: ingest the `medium` sample (written by `wamdata_sample` into
//! a temporary directory, or the one at `WAMDATA_BENCH_SAMPLE`) with 1 thread and with all
//! cores; prints episodes/s, input MB/s (every file of the ingested sources) and the process CPU
//! time per wall second, which says whether the run was CPU bound (≈ threads) or waited on I/O
//! (≪ threads). Files are in the page cache after the first pass; a cold-cache run needs
//! `echo 3 > /proc/sys/vm/drop_caches` between passes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use wamdata_ingest::config::SourcesFile;
use wamdata_ingest::run::{SinkError, ingest};
use wamdata_ingest::source::Source;
use wamdata_manifests::progress::NoProgress;
use wamdata_manifests::signals::write_signals;

/// User + system CPU seconds of this process (from /proc/self/stat, clock ticks of 1/100 s).
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.split_whitespace().collect::<Vec<_>>();
            let u: f64 = rest.get(11)?.parse().ok()?;
            let k: f64 = rest.get(12)?.parse().ok()?;
            Some((u + k) / 100.0)
        })
        .unwrap_or(f64::NAN)
}

fn dir_bytes(p: &Path) -> u64 {
    let mut n = 0;
    if let Ok(rd) = std::fs::read_dir(p) {
        for e in rd.flatten() {
            let p = e.path();
            n += if p.is_dir() {
                dir_bytes(&p)
            } else {
                e.metadata().map_or(0, |m| m.len())
            };
        }
    }
    n
}

fn main() {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let sample: PathBuf = match std::env::var_os("WAMDATA_BENCH_SAMPLE") {
        Some(p) => PathBuf::from(p),
        None => {
            let out = tmp.path().join("medium");
            let t = Instant::now();
            wamdata_sample::generate(&wamdata_sample::SampleConfig {
                out: out.clone(),
                seed: 0,
                scale: wamdata_sample::Scale::Medium,
                force: false,
            })
            .expect("the medium sample");
            eprintln!(
                "medium sample written in {:.1} s",
                t.elapsed().as_secs_f64()
            );
            out
        }
    };
    let config = sample.join("sources.toml");
    let text = std::fs::read_to_string(&config).expect("sources.toml");
    let file = SourcesFile::parse(&text, "sources.toml").expect("valid config");
    let mut sources: Vec<Box<dyn Source>> = Vec::new();
    let mut bytes = 0;
    for s in &file.sources {
        match s.build(&sample) {
            Ok(src) => {
                bytes += dir_bytes(&sample.join(&s.common().root));
                sources.push(src);
            }
            Err(e) => panic!("{e}"),
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for threads in [1, cores] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let out = tmp.path().join(format!("out-{threads}"));
        std::fs::create_dir_all(out.join("signals")).expect("output directory");
        let sink = |t: &wamdata_manifests::signals::SignalTable| -> Result<(), SinkError> {
            let rel = wamdata_ingest::source::signals_path(&t.episode_id);
            let b = write_signals(t, &rel)?;
            std::fs::write(out.join(rel), b)?;
            Ok(())
        };
        for pass in ["first", "warm"] {
            let (c0, t0) = (cpu_s(), Instant::now());
            let run = pool
                .install(|| ingest(&sources, &NoProgress, &sink))
                .expect("ingest");
            let wall = t0.elapsed().as_secs_f64();
            let cpu = cpu_s() - c0;
            let n = run.episodes.len() + run.rejects.len();
            println!(
                "threads {threads:2} ({pass:5}): {n} episodes ({} rejected) in {wall:.2} s = {:.1} episodes/s, {:.1} MB/s of input; CPU {:.2} s per wall s",
                run.rejects.len(),
                n as f64 / wall,
                bytes as f64 / 1e6 / wall,
                cpu / wall
            );
        }
    }
}
