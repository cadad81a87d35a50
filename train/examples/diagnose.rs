//! Diagnoses what the held-out windows of a shard set can be predicted from, without a model:
//! `cargo run -p wamdata-train --example diagnose -- SHARDS [HOLDOUT_FRACTION] [N_WINDOWS]`.
//!
//! Prints, per dataset, the training and held-out episodes and windows, then the pooled MSE
//! (normalised units, valid values of the action chunk) of three reference predictors on up to
//! `N_WINDOWS` held-out windows: the index statistics' mean (which includes the held-out
//! episodes), the mean of the training windows' chunks, and "hold the state" (every step of the
//! chunk equals the window's state, where the slot has both).

use std::collections::BTreeMap;
use std::path::Path;

use wamdata_manifests::action_space::ACTION_DIM;
use wamdata_shards::{ShardSet, WindowRef};
use wamdata_train::config::NormConfig;
use wamdata_train::data::{Normalization, held_out};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 2 {
        return Err("usage: diagnose SHARDS [HOLDOUT_FRACTION] [N_WINDOWS]".into());
    }
    let frac: f64 = args.get(2).map_or(Ok(0.25), |s| s.parse())?;
    let n_eval: usize = args.get(3).map_or(Ok(40), |s| s.parse())?;
    let set = ShardSet::open(Path::new(&args[1]))?;
    let norm = Normalization::new(&set.index().stats, &NormConfig::default());
    let clip = norm.clip();
    let held = held_out(set.segments(), frac);
    let specs = set.shard_specs();
    // Per dataset: episodes and windows, training and held out; the training chunk sums.
    let mut eps: BTreeMap<(String, String), [std::collections::BTreeSet<String>; 2]> =
        BTreeMap::new();
    let mut wins: BTreeMap<(String, String), [u64; 2]> = BTreeMap::new();
    let mut sums: BTreeMap<(String, String), (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let mut cands = Vec::new();
    let t0 = std::time::Instant::now();
    for s in set.segments() {
        let key = (s.source.clone(), s.sub_dataset.clone());
        let h = usize::from(held.contains(&s.episode_id));
        eps.entry(key.clone()).or_default()[h].insert(s.episode_id.clone());
        wins.entry(key.clone()).or_default()[h] += s.n_windows;
        for j in 0..s.n_windows {
            let wr = WindowRef {
                shard: s.shard,
                local: s.first_window + j,
                source: specs[s.shard as usize].source,
            };
            if h == 1 {
                if s.source_type != "human" {
                    cands.push(wr);
                }
                continue;
            }
            if s.source_type == "human" {
                continue;
            }
            let w = set.read_window(wr)?;
            let (an, _) = norm.get(&s.source, &s.sub_dataset)?;
            let e = sums
                .entry(key.clone())
                .or_insert_with(|| (vec![0.0; ACTION_DIM], vec![0.0; ACTION_DIM]));
            for (i, (&x, &m)) in w.actions.iter().zip(&w.action_mask).enumerate() {
                let slot = i % ACTION_DIM;
                if m != 0 && an.has[slot] {
                    e.0[slot] += an.normalize(slot, f64::from(x), clip);
                    e.1[slot] += 1.0;
                }
            }
        }
    }
    println!(
        "training windows read in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    for (k, e) in &eps {
        let w = wins[k];
        println!(
            "{}/{}: train {} episodes {} windows, held out {} episodes {} windows",
            k.0,
            k.1,
            e[0].len(),
            w[0],
            e[1].len(),
            w[1]
        );
    }
    let k = n_eval.clamp(1, cands.len().max(1));
    let mut tot = [0f64; 3];
    let mut n = 0usize;
    let mut per: BTreeMap<(String, String), ([f64; 3], usize)> = BTreeMap::new();
    for i in 0..k.min(cands.len()) {
        let w = set.read_window(cands[i * cands.len() / k])?;
        let p = &w.provenance;
        let key = (p.source.clone(), p.sub_dataset.clone());
        let (an, sn) = norm.get(&p.source, &p.sub_dataset)?;
        let train_mean = sums.get(&key);
        let e = per.entry(key).or_default();
        for (idx, (&x, &m)) in w.actions.iter().zip(&w.action_mask).enumerate() {
            let s = idx % ACTION_DIM;
            if m == 0 || !an.has[s] {
                continue;
            }
            let truth = an.normalize(s, f64::from(x), clip);
            let index_mean = an.normalize(s, an.mean[s], clip);
            let tm = train_mean.map_or(
                index_mean,
                |(a, c)| {
                    if c[s] > 0.0 { a[s] / c[s] } else { 0.0 }
                },
            );
            let hold = if w.state_mask[s] != 0 && sn.has[s] {
                an.normalize(s, f64::from(w.state[s]), clip)
            } else {
                tm
            };
            let errs = [
                (index_mean - truth).powi(2),
                (tm - truth).powi(2),
                (hold - truth).powi(2),
            ];
            for ((t, pe), x) in tot.iter_mut().zip(e.0.iter_mut()).zip(errs) {
                *t += x;
                *pe += x;
            }
            n += 1;
            e.1 += 1;
        }
    }
    for (key, (e, c)) in &per {
        let d = (*c).max(1) as f64;
        println!(
            "  {}/{}: {} values: index mean {:.4}, training mean {:.4}, hold the state {:.4}",
            key.0,
            key.1,
            c,
            e[0] / d,
            e[1] / d,
            e[2] / d
        );
    }
    let d = n.max(1) as f64;
    println!(
        "{} held-out windows, {} values: index mean {:.4}, training mean {:.4}, hold the state {:.4}",
        k.min(cands.len()),
        n,
        tot[0] / d,
        tot[1] / d,
        tot[2] / d
    );
    Ok(())
}
