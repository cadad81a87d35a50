//! `cargo bench -p wamdata-mixture`: plan a synthetic manifest of 2,000,000 episodes and about
//! 1.33 billion frames across 5 sources and 40 sub-datasets; prints the planning time and the
//! process's peak RSS (which includes the synthetic manifest itself). Targets: < 30 s, < 4 GiB.

use std::time::Instant;

use wamdata_manifests::EpisodeId;
use wamdata_manifests::curated::{CuratedRecord, Outcome};
use wamdata_manifests::episode::SourceType;
use wamdata_mixture::{Recipe, plan};

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    // (source, type, fps, sub-datasets, share of the episodes)
    let sources = [
        ("egocentric", SourceType::Human, 30.0, 1, 0.40),
        ("agibot", SourceType::Real, 15.0, 10, 0.15),
        ("robocoin", SourceType::Real, 30.0, 15, 0.15),
        ("droid", SourceType::Real, 10.0, 10, 0.10),
        ("interndata", SourceType::Sim, 30.0, 4, 0.20),
    ];
    let n_episodes: u64 = 2_000_000;
    let t0 = Instant::now();
    let mut rows = Vec::with_capacity(n_episodes as usize);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut frames = 0u64;
    for (source, t, fps, subs, share) in sources {
        let n = (share * n_episodes as f64) as u64;
        for i in 0..n {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let len = 200 + (state >> 33) % 931; // mean ≈ 665 frames
            frames += len;
            let sub = format!("{source}_{}", i % subs);
            let id = EpisodeId::derive(source, &format!("ep{i}")).unwrap();
            let mut r = CuratedRecord::kept_whole(id, source, &sub, &sub, t, fps, len);
            if i % 10 == 0 {
                r.outcome = Outcome::Dropped;
                r.segments.clear();
                r.drop_reason = Some(wamdata_manifests::Reason::ExcessiveRemoval);
            }
            rows.push(r);
        }
    }
    let built = t0.elapsed();
    let t1 = Instant::now();
    let p = plan(&rows, &Recipe::default()).expect("plan");
    let planned = t1.elapsed();
    println!(
        "mixture plan: {} episodes, {:.2}e9 frames, 5 sources, 40 sub-datasets",
        rows.len(),
        frames as f64 / 1e9
    );
    println!(
        "  synthetic manifest built in {:.2} s (not counted)",
        built.as_secs_f64()
    );
    println!(
        "  plan: {:.2} s (target < 30 s), {} episodes / {} windows selected",
        planned.as_secs_f64(),
        p.records.len(),
        p.summary.sampled_windows
    );
    println!(
        "  peak RSS: {:.0} MiB (target < 4096 MiB; includes the manifest)",
        peak_rss_mib()
    );
}
