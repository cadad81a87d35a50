//! Figures for the epoch order at the recipe's scale: a synthetic 479,000,000-window shard set
//! (40 sources of very different sizes, about 100,000 shards of varied sizes, some empty).
//!
//! Prints: bytes held by the order, build time, a full-epoch enumeration with a one-bit-per-window
//! bitmap proving exactly-once (time, windows/s, peak RSS), sequential windows/s on one thread,
//! random-seek latency, and the shuffle-quality figures. Run with `cargo bench -p wamdata-shards`;
//! `WAMDATA_ORDER_WINDOWS=N` runs a smaller set.

use std::time::Instant;

use wamdata_shards::{EpochOrder, ShardSpec, check_epoch};

const N_SOURCES: usize = 40;
const N_SHARDS: u64 = 100_000;

/// splitmix64, for the synthetic set only.
fn rng(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Source totals follow a Zipf-like law (the largest about 85× the smallest); shards per source
/// in proportion, at least 8; shard sizes vary 0–3× the source's mean, 1% empty, 1% of size 1;
/// totals exact.
fn synthetic(n_windows: u64) -> Vec<ShardSpec> {
    let weights: Vec<f64> = (0..N_SOURCES)
        .map(|s| 1.0 / ((s + 1) as f64).powf(1.2))
        .collect();
    let wsum: f64 = weights.iter().sum();
    let mut totals: Vec<u64> = weights
        .iter()
        .map(|w| (n_windows as f64 * w / wsum) as u64)
        .collect();
    let assigned: u64 = totals.iter().sum();
    totals[0] += n_windows - assigned;

    let mut state = 0x5eed_u64;
    let mut shards = Vec::new();
    for (s, &total) in totals.iter().enumerate() {
        let k = ((N_SHARDS as f64 * weights[s] / wsum) as u64).max(8);
        let raw: Vec<u64> = (0..k)
            .map(|_| match rng(&mut state) % 100 {
                0 => 0,
                1 => 1,
                r => 100 + r * 30 + rng(&mut state) % 3000,
            })
            .collect();
        let rsum: u64 = raw.iter().sum();
        let mut sizes: Vec<u64> = raw
            .iter()
            .map(|&r| ((r as u128 * total as u128) / rsum as u128) as u64)
            .collect();
        let got: u64 = sizes.iter().sum();
        let last = sizes.iter().rposition(|&x| x > 1).unwrap_or(0);
        sizes[last] += total - got;
        shards.extend(sizes.into_iter().map(|n_windows| ShardSpec {
            n_windows,
            source: s as u16,
        }));
    }
    shards
}

fn vm_hwm_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

/// Nanoseconds this thread has run on a CPU (`/proc/thread-self/schedstat`): the machine may
/// be shared, so rates are given per CPU-second as well as per wall-second.
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// CPU seconds of the whole process so far (utime + stime of `/proc/self/stat`, 100 ticks/s).
fn process_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
            let rest = s.rsplit_once(')')?.1;
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some((f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?) as f64 / 100.0)
        })
        .unwrap_or(0.0)
}

fn main() {
    let n_windows: u64 = std::env::var("WAMDATA_ORDER_WINDOWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(479_000_000);
    let shards = synthetic(n_windows);
    let n_empty = shards.iter().filter(|s| s.n_windows == 0).count();
    let max_shard = shards.iter().map(|s| s.n_windows).max().unwrap_or(0);
    println!(
        "set: {} windows, {} sources, {} shards ({} empty, largest {} windows)",
        shards.iter().map(|s| s.n_windows).sum::<u64>(),
        N_SOURCES,
        shards.len(),
        n_empty,
        max_shard
    );

    let t = Instant::now();
    let order = EpochOrder::new(1234, 7, &shards).expect("order");
    println!(
        "build: {:.1} ms; the order holds {} bytes ({:.2} MiB, {:.1} B per shard)",
        t.elapsed().as_secs_f64() * 1e3,
        order.memory_bytes(),
        order.memory_bytes() as f64 / (1 << 20) as f64,
        order.memory_bytes() as f64 / shards.len() as f64
    );
    println!("peak RSS before enumeration: {} MiB", vm_hwm_kib() / 1024);

    // Seeks to random positions: cost of the first window after the seek.
    let mut state = 99u64;
    let n_seeks = 2000;
    let mut wall = Vec::with_capacity(n_seeks);
    let mut sink = 0u64;
    let c0 = cpu_ns();
    for _ in 0..n_seeks {
        let k = rng(&mut state) % order.len();
        let t1 = Instant::now();
        let w = order.iter_from(k).expect("seek").next().expect("window");
        wall.push(t1.elapsed().as_secs_f64() * 1e6);
        sink ^= w.local;
    }
    // The thread's CPU clock is updated at scheduler ticks, so only its mean is meaningful.
    let cpu_mean = (cpu_ns() - c0) as f64 / n_seeks as f64 / 1e3;
    wall.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: usize| v[(v.len() * p / 100).min(v.len() - 1)];
    println!(
        "seek to a random position ({n_seeks} seeks): mean CPU time {cpu_mean:.1} µs; wall median \
         {:.1} µs, p99 {:.1} µs, worst {:.1} µs (limit 10 ms; wall includes preemption on a \
         shared machine){}",
        q(&wall, 50),
        q(&wall, 99),
        q(&wall, 100),
        if sink == u64::MAX { " " } else { "" }
    );

    // Exact resume at scale: a seek lands where sequential iteration gets.
    for _ in 0..5 {
        let k = rng(&mut state) % (order.len() - 100_000);
        let run: Vec<_> = order.iter_from(k).expect("seek").take(100_000).collect();
        for j in [1u64, 777, 99_999] {
            let w = order
                .iter_from(k + j)
                .expect("seek")
                .next()
                .expect("window");
            assert_eq!(
                w,
                run[j as usize],
                "seek to {} differs from iteration",
                k + j
            );
        }
    }
    println!("exact resume: 15 random seeks agree with sequential iteration");

    // The per-shard bijection alone.
    let f = wamdata_shards::feistel::Feistel::new(3000, 17);
    let (t, c) = (Instant::now(), cpu_ns());
    let mut acc = 0u64;
    for i in 0..20_000_000u64 {
        acc = acc.wrapping_add(f.apply(i % 3000));
    }
    println!(
        "feistel apply (n = 3000): {:.1} ns wall, {:.1} ns CPU{}",
        t.elapsed().as_secs_f64() / 2e7 * 1e9,
        (cpu_ns() - c) as f64 / 2e7,
        if acc == 1 { " " } else { "" }
    );

    // Sequential speed on one thread.
    let prefix = order.len().min(50_000_000);
    let (t, c) = (Instant::now(), cpu_ns());
    let mut acc = 0u64;
    for w in order.iter_range(0..prefix).expect("range") {
        acc = acc.wrapping_add(w.local ^ u64::from(w.shard));
    }
    let dt = t.elapsed().as_secs_f64();
    let dc = (cpu_ns() - c) as f64 / 1e9;
    println!(
        "sequential iteration, 1 thread: {prefix} windows in {dt:.2} s wall ({dc:.2} s CPU) = \
         {:.1} M windows/s wall, {:.1} M per CPU-second{}",
        prefix as f64 / dt / 1e6,
        prefix as f64 / dc / 1e6,
        if acc == 1 { " " } else { "" }
    );

    // Full epoch with the exactly-once bitmap and the quality figures.
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (t, cpu0) = (Instant::now(), process_cpu_s());
    let c = check_epoch(&order, &shards, 3072, threads).expect("check");
    let dt = t.elapsed().as_secs_f64();
    let dcpu = process_cpu_s() - cpu0;
    println!(
        "full epoch, {threads} threads, with bitmap: {} windows in {dt:.1} s wall ({dcpu:.1} s CPU) \
         = {:.1} M windows/s wall, {:.1} M per CPU-second; \
         exactly once: {} (duplicates {}, missing {}, invalid {})",
        c.n_visited,
        c.n_visited as f64 / dt / 1e6,
        c.n_visited as f64 / dcpu / 1e6,
        c.exactly_once(),
        c.n_duplicates,
        c.n_missing,
        c.n_invalid
    );
    println!(
        "peak RSS (VmHWM) after the epoch: {} MiB (bitmap {} MiB)",
        vm_hwm_kib() / 1024,
        order.len().div_ceil(8) >> 20
    );
    println!(
        "per-batch source share ({} batches of {}): max deviation {:.4} points (limit 1.5)",
        c.n_batches, c.batch, c.max_share_deviation_pp
    );
    println!(
        "consecutive pairs from the same shard: {} = {:.3e} of pairs; uniform random permutation \
         {:.3e} (ratio {:.3}, limit 2)",
        c.same_shard_pairs,
        c.same_shard_fraction,
        c.same_shard_baseline,
        c.same_shard_fraction / c.same_shard_baseline
    );
    println!(
        "consecutive pairs from the same source: {:.4} of pairs; uniform random permutation {:.4}",
        c.same_source_fraction, c.same_source_baseline
    );
    assert!(c.exactly_once(), "the epoch is not exactly-once: {c:?}");
}
