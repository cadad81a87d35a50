use super::*;
use proptest::prelude::*;

fn spec(sizes: &[(u64, u16)]) -> Vec<ShardSpec> {
    sizes
        .iter()
        .map(|&(n_windows, source)| ShardSpec { n_windows, source })
        .collect()
}

fn full(order: &EpochOrder) -> Vec<WindowRef> {
    order.iter_from(0).unwrap().collect()
}

/// Every window of `shards` exactly once, each with its shard's source.
fn assert_exactly_once(shards: &[ShardSpec], got: &[WindowRef]) {
    let mut want: Vec<(u32, u64, u16)> = shards
        .iter()
        .enumerate()
        .flat_map(|(i, s)| (0..s.n_windows).map(move |l| (i as u32, l, s.source)))
        .collect();
    let mut got: Vec<(u32, u64, u16)> = got.iter().map(|w| (w.shard, w.local, w.source)).collect();
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, want);
}

/// A deterministic pseudo-random shard set: `n_shards` shards over `weights.len()` sources,
/// shard sizes uniform in `0..2·mean` with the source's mean, so totals follow `weights`.
fn synthetic(n_shards: usize, weights: &[u64], mean: u64, salt: u64) -> Vec<ShardSpec> {
    let total: u64 = weights.iter().sum();
    let mut out = Vec::new();
    for (s, &w) in weights.iter().enumerate() {
        let k = (n_shards as u64 * w).div_ceil(total).max(1);
        for i in 0..k {
            let r = crate::feistel::mix2(salt, (s as u64) << 32 | i);
            out.push(ShardSpec {
                n_windows: r % (2 * mean),
                source: s as u16,
            });
        }
    }
    out
}

fn shard_sets() -> impl Strategy<Value = Vec<ShardSpec>> {
    // Sizes biased towards the edge cases 0 and 1.
    let size = prop_oneof![Just(0u64), Just(1u64), 0u64..8, 0u64..120];
    prop::collection::vec((size, 0u16..5), 0..25).prop_map(|v| spec(&v))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn every_window_exactly_once_and_seeks_are_exact(
        shards in shard_sets(),
        seed in any::<u64>(),
        epoch in 0u64..4,
        picks in prop::collection::vec(any::<u64>(), 4),
    ) {
        let total: u64 = shards.iter().map(|s| s.n_windows).sum();
        let order = match EpochOrder::new(seed, epoch, &shards) {
            Ok(o) => o,
            Err(e) => {
                prop_assert_eq!(total, 0);
                prop_assert_eq!(e, OrderError::EmptySet { n_shards: shards.len() });
                return Ok(());
            }
        };
        prop_assert_eq!(order.len(), total);
        let all = full(&order);
        prop_assert_eq!(all.len() as u64, total);
        assert_exactly_once(&shards, &all);
        let check = check_epoch(&order, &shards, 7, 2).unwrap();
        prop_assert!(check.exactly_once(), "{:?}", check);

        for p in picks {
            let k = p % (total + 1);
            let tail: Vec<_> = order.iter_from(k).unwrap().collect();
            prop_assert_eq!(&tail[..], &all[k as usize..], "iter_from({})", k);
            if k < total {
                prop_assert_eq!(order.window_at(k).unwrap(), all[k as usize]);
            }
            let resumed: Vec<_> = order.resume(&order.position(k)).unwrap().collect();
            prop_assert_eq!(&resumed[..], &all[k as usize..]);
        }
    }

    #[test]
    fn rank_slices_are_disjoint_and_cover_per_policy(
        shards in shard_sets(),
        seed in any::<u64>(),
        n_ranks in 1u32..9,
    ) {
        let Ok(order) = EpochOrder::new(seed, 0, &shards) else { return Ok(()) };
        let n = order.len();
        if u64::from(n_ranks) > n {
            let refused = matches!(
                order.rank_slice(0, n_ranks, RemainderPolicy::DropLast),
                Err(OrderError::InvalidRank { .. })
            );
            prop_assert!(refused, "more ranks than windows must be refused");
            return Ok(());
        }
        let all = full(&order);
        for policy in [RemainderPolicy::DropLast, RemainderPolicy::Uneven] {
            let slices: Vec<RankSlice> = (0..n_ranks)
                .map(|r| order.rank_slice(r, n_ranks, policy).unwrap())
                .collect();
            let mut joined = Vec::new();
            let mut next_start = 0;
            for s in &slices {
                prop_assert_eq!(s.start, next_start, "slices must tile without gaps or overlap");
                next_start = s.end;
                joined.extend(order.iter_range(s.range()).unwrap());
            }
            let lens: Vec<u64> = slices.iter().map(RankSlice::len).collect();
            let (lo, hi) = (*lens.iter().min().unwrap(), *lens.iter().max().unwrap());
            match policy {
                RemainderPolicy::DropLast => {
                    prop_assert_eq!(lo, hi);
                    prop_assert_eq!(lo, n / u64::from(n_ranks));
                    prop_assert!(slices.iter().all(|s| s.n_dropped == n % u64::from(n_ranks)));
                    prop_assert_eq!(joined.len() as u64 + slices[0].n_dropped, n);
                }
                RemainderPolicy::Uneven => {
                    prop_assert!(hi - lo <= 1);
                    prop_assert_eq!(joined.len() as u64, n);
                }
            }
            // Disjoint windows: the slices are the epoch order's prefix, which never repeats.
            prop_assert_eq!(&joined[..], &all[..joined.len()]);
            let mut seen = joined.clone();
            seen.sort_unstable();
            seen.dedup();
            prop_assert_eq!(seen.len(), joined.len());
            // Resuming inside a rank's slice yields the rest of that slice only.
            let s = slices[slices.len() / 2];
            let mid = s.start + s.len() / 2;
            let rest: Vec<_> = order.resume_rank(&order.position(mid), &s).unwrap().collect();
            prop_assert_eq!(&rest[..], &all[mid as usize..s.end as usize]);
        }
    }
}

#[test]
fn deterministic_and_keyed_by_seed_and_epoch() {
    let shards = synthetic(60, &[5, 3, 1], 40, 1);
    let a = full(&EpochOrder::new(7, 0, &shards).unwrap());
    let again = full(&EpochOrder::new(7, 0, &shards.clone()).unwrap());
    assert_eq!(a, again);
    let other_seed = full(&EpochOrder::new(8, 0, &shards).unwrap());
    let other_epoch = full(&EpochOrder::new(7, 1, &shards).unwrap());
    assert_ne!(a, other_seed);
    assert_ne!(a, other_epoch);
    // Not merely rotated: most positions differ.
    let same = a.iter().zip(&other_epoch).filter(|(x, y)| x == y).count();
    assert!(same * 20 < a.len(), "{same} of {} positions agree", a.len());
}

/// Pins the order itself: a position saved by a trainer must resume into the same sequence
/// after an upgrade. If the algorithm changes on purpose, bump `ORDER_VERSION` and this value.
#[test]
fn order_of_a_fixed_set_is_pinned() {
    let shards = spec(&[(5, 0), (0, 1), (3, 1), (1, 0), (9, 2), (2, 1)]);
    let order = EpochOrder::new(42, 3, &shards).unwrap();
    let got: Vec<(u32, u64)> = order
        .iter_from(0)
        .unwrap()
        .map(|w| (w.shard, w.local))
        .collect();
    let mut h = blake3::Hasher::new();
    for (s, l) in &got {
        h.update(&s.to_le_bytes());
        h.update(&l.to_le_bytes());
    }
    assert_eq!(
        &h.finalize().to_hex()[..16],
        "53f01df28c8f1d6c",
        "order changed: {got:?}"
    );
}

#[test]
fn sources_keep_their_share_in_every_batch() {
    // Four sources of very different sizes (about 100 : 30 : 8 : 1).
    let shards = synthetic(400, &[1000, 300, 80, 10], 600, 2);
    let order = EpochOrder::new(1, 0, &shards).unwrap();
    let counts = order.source_windows();
    assert_eq!(counts.len(), 4);
    assert!(counts[0].1 > 50 * counts[3].1, "{counts:?}");
    for batch in [3072, 512] {
        let c = check_epoch(&order, &shards, batch, 1).unwrap();
        assert!(c.exactly_once());
        assert!(c.n_batches >= 30, "{c:?}");
        assert!(
            c.max_share_deviation_pp <= 1.5,
            "batch {batch}: share off by {:.3} points",
            c.max_share_deviation_pp
        );
        // The proportional merge is far tighter than the spec: within (1 + S) windows a batch.
        assert!(
            c.max_share_deviation_pp <= 100.0 * 5.0 / batch as f64,
            "{c:?}"
        );
    }
}

#[test]
fn consecutive_windows_rarely_share_a_shard() {
    let shards = synthetic(300, &[10, 6, 3, 1], 200, 3);
    for seed in 0..3 {
        let order = EpochOrder::new(seed, 0, &shards).unwrap();
        let c = check_epoch(&order, &shards, 3072, 1).unwrap();
        assert!(c.exactly_once());
        assert!(c.same_shard_baseline > 0.0);
        assert!(
            c.same_shard_fraction <= 2.0 * c.same_shard_baseline,
            "same shard {:.5} vs random {:.5}",
            c.same_shard_fraction,
            c.same_shard_baseline
        );
    }
}

#[test]
fn a_source_with_one_big_shard_reads_it_in_shuffled_order() {
    // One lane: consecutive windows of the source share the shard, but not its neighbourhood.
    let shards = spec(&[(5000, 0)]);
    let all = full(&EpochOrder::new(9, 0, &shards).unwrap());
    let near = all
        .windows(2)
        .filter(|w| w[0].local.abs_diff(w[1].local) <= 33)
        .count();
    assert!(
        near < 100,
        "{near} of 4999 consecutive windows within a span of each other"
    );
}

#[test]
fn positions_round_trip_and_refuse_other_orders() {
    let shards = spec(&[(10, 0), (20, 1)]);
    let order = EpochOrder::new(5, 2, &shards).unwrap();
    let pos = order.position(11);
    let json = serde_json::to_string(&pos).unwrap();
    assert!(json.contains(&hex(&order.set_digest())), "{json}");
    let back: Position = serde_json::from_str(&json).unwrap();
    assert_eq!(back, pos);
    assert_eq!(order.check_position(&back), Ok(11));

    let other_set = EpochOrder::new(5, 2, &spec(&[(10, 0), (21, 1)])).unwrap();
    let e = other_set.resume(&pos).unwrap_err();
    assert!(matches!(e, OrderError::SetMismatch { .. }), "{e}");
    let e = EpochOrder::new(5, 3, &shards)
        .unwrap()
        .resume(&pos)
        .unwrap_err();
    assert_eq!(
        e,
        OrderError::EpochMismatch {
            expected: 3,
            found: 2
        }
    );
    let e = EpochOrder::new(6, 2, &shards)
        .unwrap()
        .resume(&pos)
        .unwrap_err();
    assert_eq!(
        e,
        OrderError::SeedMismatch {
            expected: 6,
            found: 5
        }
    );
    let e = order.resume(&order.position(31)).unwrap_err();
    assert_eq!(
        e,
        OrderError::IndexOutOfRange {
            index: 31,
            start: 0,
            end: 30
        }
    );
    assert_eq!(order.resume(&order.position(30)).unwrap().count(), 0);
    assert!(order.window_at(30).is_err());
    assert!(order.iter_range(3..31).is_err());

    let bad = json.replace(&hex(&order.set_digest())[..2], "zz");
    assert!(serde_json::from_str::<Position>(&bad).is_err());
}

#[test]
fn errors_say_what_and_what_to_do() {
    let e = EpochOrder::new(0, 0, &spec(&[(0, 0), (0, 1)])).unwrap_err();
    assert_eq!(e, OrderError::EmptySet { n_shards: 2 });
    let e2 = EpochOrder::new(0, 0, &[]).unwrap_err();
    let too_big = EpochOrder::new(0, 0, &spec(&[(MAX_WINDOWS, 0), (1, 0)])).unwrap_err();
    assert_eq!(too_big, OrderError::TooManyWindows { shard: 1 });
    let order = EpochOrder::new(0, 0, &spec(&[(3, 0)])).unwrap();
    let rank = order.rank_slice(3, 2, RemainderPolicy::Uneven).unwrap_err();
    let few = order.rank_slice(0, 4, RemainderPolicy::Uneven).unwrap_err();
    for e in [e, e2, too_big, rank, few] {
        let msg = e.to_string();
        let first = msg.chars().next().unwrap();
        assert!(first.is_lowercase() && !msg.ends_with('.'), "{msg}");
    }
}

#[test]
fn memory_does_not_grow_with_windows() {
    let small = spec(&vec![(10, 0); 1000]);
    let big = spec(&vec![(10_000_000, 0); 1000]);
    let a = EpochOrder::new(0, 0, &small).unwrap().memory_bytes();
    let b = EpochOrder::new(0, 0, &big).unwrap().memory_bytes();
    assert_eq!(a, b);
    assert!(a < 40 * 1000, "{a} bytes for 1000 shards");
}

#[test]
fn seek_merge_matches_a_naive_merge() {
    let streams: Vec<Stream> = [7u64, 1, 30, 2, 2]
        .iter()
        .enumerate()
        .map(|(i, &n)| Stream::new(n, crate::feistel::mix2(3, i as u64)))
        .collect();
    let total: u64 = streams.iter().map(|s| s.n).sum();
    let mut items: Vec<u64> = streams
        .iter()
        .enumerate()
        .flat_map(|(i, s)| (0..s.n).map(move |j| pack(s.key(j), i)))
        .collect();
    items.sort_unstable();
    for k in 0..=total {
        let mut counts = vec![0; streams.len()];
        seek_merge(&streams, total, k, &mut counts);
        let mut want = vec![0; streams.len()];
        for p in &items[..k as usize] {
            want[(p & INDEX_MASK) as usize] += 1;
        }
        assert_eq!(counts, want, "k = {k}");
    }
}
