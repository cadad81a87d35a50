//! Shard write and read figures on a real plan (the `medium` sample by default): for each frame
//! encoding, write throughput (frames/s, wall and CPU), bytes per stored frame against the
//! source videos', and read throughput (decoded windows/s: single windows at random on one
//! thread, and the prefetching reader in epoch order on 2 threads).
//!
//! Needs a plan and its episode manifest made by the CLI:
//!
//! ```sh
//! wamdata sample-data --scale medium --out M && wamdata ingest --config M/sources.toml --out E
//! wamdata curate --in E --out C && wamdata mix --in C --out P
//! WAMDATA_BENCH_PLAN=P WAMDATA_BENCH_EPISODES=E cargo bench -p wamdata-shards --bench io
//! ```
//!
//! `WAMDATA_BENCH_CODECS=jpeg,h264-g4` picks encodings (default: jpeg q90 and H.264 crf 23 with
//! gop 1, 4 and 8); `WAMDATA_BENCH_WINDOWS=N` sets how many windows are read (default 300);
//! `WAMDATA_BENCH_MAX_EPISODES=N` keeps every k-th planned episode, at most N.

use std::sync::Arc;
use std::time::Instant;

use bytes::Bytes;
use wamdata_manifests::episode::read_episodes;
use wamdata_manifests::plan::{PlanSummary, read_plan};
use wamdata_manifests::progress::NoProgress;
use wamdata_manifests::store::Location;
use wamdata_shards::config::FrameCodecConfig;
use wamdata_shards::{
    ReaderConfig, ShardConfig, ShardSet, WindowReader, WriteInputs, write_shard_set,
};

fn cpu_seconds() -> f64 {
    // utime + stime of this process from /proc/self/stat (clock ticks of 1/100 s).
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn codec(name: &str) -> Option<FrameCodecConfig> {
    match name {
        "jpeg" => Some(FrameCodecConfig::Jpeg { quality: 90 }),
        n if n.starts_with("h264-g") => n[6..].parse().ok().map(|gop| FrameCodecConfig::H264 {
            crf: 23,
            preset: "veryfast".into(),
            gop,
        }),
        _ => None,
    }
}

fn main() {
    let (Ok(plan_dir), Ok(ep_dir)) = (
        std::env::var("WAMDATA_BENCH_PLAN"),
        std::env::var("WAMDATA_BENCH_EPISODES"),
    ) else {
        println!(
            "set WAMDATA_BENCH_PLAN and WAMDATA_BENCH_EPISODES (see the header of shards/benches/io.rs); skipping"
        );
        return;
    };
    let codecs = std::env::var("WAMDATA_BENCH_CODECS")
        .unwrap_or_else(|_| "jpeg,h264-g1,h264-g4,h264-g8".into());
    let n_read: u64 = std::env::var("WAMDATA_BENCH_WINDOWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let read = |p: &str| Bytes::from(std::fs::read(p).unwrap_or_else(|e| panic!("{p}: {e}")));
    let mut plan = read_plan(read(&format!("{plan_dir}/plan.parquet")), "plan.parquet").unwrap();
    // WAMDATA_BENCH_MAX_EPISODES=N keeps every k-th episode (sources stay mixed).
    if let Some(max) = std::env::var("WAMDATA_BENCH_MAX_EPISODES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        && max > 0
        && plan.len() > max
    {
        let step = plan.len().div_ceil(max);
        plan = plan.into_iter().step_by(step).collect();
    }
    let summary: PlanSummary =
        serde_json::from_slice(&read(&format!("{plan_dir}/plan.json"))).unwrap();
    let episodes = read_episodes(read(&format!("{ep_dir}/episodes.parquet")), "episodes").unwrap();
    let loc = Location::parse(&ep_dir).unwrap();
    let inputs = WriteInputs {
        plan: &plan,
        geometry: summary.geometry,
        episodes: &episodes,
        episodes_dir: &loc,
        index_maps: None,
    };
    println!(
        "plan: {} episodes, {} windows; rayon threads {}",
        plan.len(),
        plan.iter().map(|r| r.windows()).sum::<u64>(),
        rayon::current_num_threads()
    );
    println!(
        "| encoding | frames | write frames/s (wall) | write frames/s per CPU-s | bytes/frame | source bytes/frame | ratio | random window reads/s (1 thread) | epoch-order windows/s (reader, 2 threads) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for name in codecs.split(',') {
        let Some(c) = codec(name) else {
            println!("unknown encoding {name}");
            continue;
        };
        let out = tempfile::tempdir().unwrap();
        let cfg = ShardConfig {
            frame_codec: c,
            ..ShardConfig::default()
        };
        let (t0, c0) = (Instant::now(), cpu_seconds());
        let s = write_shard_set(&inputs, &cfg, out.path(), &NoProgress).unwrap();
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
        let frames = s.index.n_frames as f64;
        let bpf = s.index.shard_bytes as f64 / frames;
        let src = s.source_bytes_estimate / frames;

        let set = Arc::new(ShardSet::open(out.path()).unwrap());
        let order = set.order(1, 0).unwrap();
        let n = n_read.min(order.len());
        // Random single windows, one thread: a splitmix stream of epoch positions.
        let mut state = 0x5eed_u64;
        let t1 = Instant::now();
        for _ in 0..n {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            let k = (z ^ (z >> 31)) % order.len();
            let w = set.read_window(order.window_at(k).unwrap()).unwrap();
            std::hint::black_box(&w.frames);
        }
        let random = n as f64 / t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let reader = WindowReader::new(
            set.clone(),
            ReaderConfig {
                seed: 1,
                threads: 2,
                prefetch: 4,
                ..ReaderConfig::default()
            },
        )
        .unwrap();
        let mut got = 0u64;
        for s in reader.take(n as usize) {
            std::hint::black_box(&s.unwrap().window.frames);
            got += 1;
        }
        let streamed = got as f64 / t2.elapsed().as_secs_f64();
        println!(
            "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1}x | {:.1} | {:.1} |",
            s.index.n_frames,
            frames / wall,
            frames / cpu.max(1e-9),
            bpf,
            src,
            bpf / src.max(1e-9),
            random,
            streamed
        );
    }
}
