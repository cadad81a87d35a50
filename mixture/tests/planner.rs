//! The planner against the recipe's figures, determinism, seeds, water-filling and infeasible
//! recipes.

use wamdata_manifests::EpisodeId;
use wamdata_manifests::curated::{CuratedRecord, Outcome};
use wamdata_manifests::episode::SourceType;
use wamdata_mixture::recipe::{BudgetConfig, OnInfeasible, Recipe};
use wamdata_mixture::{PlanError, plan};

/// A deterministic stream of episode lengths in `lo..hi`.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self, lo: u64, hi: u64) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (self.0 >> 33) % (hi - lo)
    }
}

/// Kept episodes of `source` adding up to about `frames`, spread over `subs` sub-datasets.
fn synth(
    source: &str,
    t: SourceType,
    fps: f64,
    subs: usize,
    frames: u64,
    lens: (u64, u64),
) -> Vec<CuratedRecord> {
    let mut rng = Lcg(frames ^ subs as u64);
    let mut out = Vec::new();
    let mut total = 0;
    let mut i = 0u64;
    while total < frames {
        let n = rng.next(lens.0, lens.1);
        total += n;
        out.push(kept(
            source,
            t,
            fps,
            &format!("{source}_sub{}", i as usize % subs),
            &format!("ep{i}"),
            n,
        ));
        i += 1;
    }
    out
}

fn kept(source: &str, t: SourceType, fps: f64, sub: &str, native: &str, n: u64) -> CuratedRecord {
    let id = EpisodeId::derive(source, native).unwrap();
    CuratedRecord::kept_whole(id, source, sub, sub, t, fps, n)
}

/// The recipe's curated+sampled sizes per source (SPEC §2), scaled by 1/200.
fn recipe_manifest() -> Vec<CuratedRecord> {
    let scale = |m: f64| (m * 1e6 / 200.0) as u64;
    let mut rows = Vec::new();
    rows.extend(synth(
        "egocentric",
        SourceType::Human,
        30.0,
        1,
        scale(155.7),
        (700, 1300),
    ));
    rows.extend(synth(
        "agibot",
        SourceType::Real,
        15.0,
        1,
        scale(96.9),
        (700, 1300),
    ));
    rows.extend(synth(
        "robocoin",
        SourceType::Real,
        30.0,
        15,
        scale(74.1),
        (700, 1300),
    ));
    rows.extend(synth(
        "droid",
        SourceType::Real,
        10.0,
        1,
        scale(36.3),
        (700, 1300),
    ));
    rows.extend(synth(
        "interndata",
        SourceType::Sim,
        30.0,
        4,
        scale(155.5),
        (700, 1300),
    ));
    rows
}

#[test]
fn reproduces_the_recipe_sample_shares() {
    let p = plan(&recipe_manifest(), &Recipe::default()).unwrap();
    let share = |s: &str| {
        p.summary
            .sources
            .iter()
            .find(|x| x.source == s)
            .unwrap()
            .window_share_pct
    };
    for (source, want) in [
        ("egocentric", 30.1),
        ("agibot", 18.6),
        ("robocoin", 14.3),
        ("droid", 7.0),
        ("interndata", 30.0),
    ] {
        let got = share(source);
        assert!(
            (got - want).abs() <= 0.2,
            "{source}: {got:.2}% vs the recipe's {want}%"
        );
    }
    // Frame shares by type are the recipe's 30 / 40 / 30 to within an episode.
    let by_type = |t: SourceType| -> f64 {
        p.summary
            .sources
            .iter()
            .filter(|s| s.source_type == t)
            .map(|s| s.frame_share_pct)
            .sum()
    };
    assert!((by_type(SourceType::Human) - 30.0).abs() < 0.05);
    assert!((by_type(SourceType::Sim) - 30.0).abs() < 0.05);
    assert!((by_type(SourceType::Real) - 40.0).abs() < 0.05);
    assert!(p.summary.warnings.is_empty());
    assert_eq!(
        p.summary
            .sources
            .iter()
            .find(|s| s.source == "robocoin")
            .unwrap()
            .n_sub_datasets,
        15
    );
}

#[test]
fn same_rows_in_any_order_give_the_same_plan() {
    let rows = recipe_manifest();
    let a = plan(&rows, &Recipe::default()).unwrap();
    let mut shuffled = rows.clone();
    shuffled.reverse();
    shuffled.rotate_left(rows.len() / 3);
    let b = plan(&shuffled, &Recipe::default()).unwrap();
    assert_eq!(a, b);
    let bytes = |p: &wamdata_mixture::Plan| {
        wamdata_manifests::plan::write_plan(&p.records, "plan.parquet").unwrap()
    };
    assert_eq!(bytes(&a), bytes(&b));
}

#[test]
fn another_seed_changes_the_selection_not_the_totals() {
    let rows = recipe_manifest();
    let a = plan(&rows, &Recipe::default()).unwrap();
    let b = plan(
        &rows,
        &Recipe {
            seed: 7,
            ..Recipe::default()
        },
    )
    .unwrap();
    assert_ne!(
        a.records, b.records,
        "the seed must change which episodes are picked"
    );
    let longest = rows.iter().map(|r| r.kept_frames()).max().unwrap() as i64;
    for (x, y) in a.summary.sub_datasets.iter().zip(&b.summary.sub_datasets) {
        assert_eq!((&x.source, &x.sub_dataset), (&y.source, &y.sub_dataset));
        let d = x.sampled_frames as i64 - y.sampled_frames as i64;
        assert!(d.abs() <= longest, "{}/{}: {d}", x.source, x.sub_dataset);
    }
}

#[test]
fn every_sub_dataset_lands_within_half_an_episode_of_its_budget() {
    let rows = recipe_manifest();
    let p = plan(&rows, &Recipe::default()).unwrap();
    let longest = rows.iter().map(|r| r.kept_frames()).max().unwrap() as f64;
    for s in &p.summary.sub_datasets {
        let fps = p
            .summary
            .sources
            .iter()
            .find(|x| x.source == s.source)
            .unwrap()
            .fps;
        let budget = s.budget_hours * fps * 3600.0;
        let got = s.sampled_frames as f64;
        assert!(
            (got - budget).abs() <= longest / 2.0 + 1e-6,
            "{}: {got} vs {budget}",
            s.sub_dataset
        );
        assert!(s.sampled_hours <= s.supply_hours + 1e-12);
    }
}

#[test]
fn water_filling_gives_a_small_sub_dataset_all_it_has() {
    // One source, three sub-datasets: 10, 100 and 100 episodes of 200 frames; budget 40% of it.
    let mut rows = Vec::new();
    for (sub, n) in [("small", 10), ("big_a", 100), ("big_b", 100)] {
        for i in 0..n {
            rows.push(kept(
                "robocoin",
                SourceType::Real,
                30.0,
                sub,
                &format!("{sub}/{i}"),
                200,
            ));
        }
    }
    let supply = 210.0 * 200.0;
    let recipe = Recipe {
        shares: wamdata_mixture::recipe::Shares {
            human: 0.0,
            sim: 0.0,
            real: 1.0,
        },
        budget: BudgetConfig::Frames {
            value: 0.4 * supply,
            on_infeasible: OnInfeasible::Error,
        },
        ..Recipe::default()
    };
    let p = plan(&rows, &recipe).unwrap();
    let get = |s: &str| {
        p.summary
            .sub_datasets
            .iter()
            .find(|x| x.sub_dataset == s)
            .unwrap()
            .clone()
    };
    let (small, a, b) = (get("small"), get("big_a"), get("big_b"));
    assert!(small.saturated && small.sampled_episodes == 10);
    assert!(!a.saturated && !b.saturated);
    assert_eq!(
        a.budget_hours, b.budget_hours,
        "unsaturated sub-datasets get equal shares"
    );
    assert!(a.sampled_episodes.abs_diff(b.sampled_episodes) <= 1);
    // 0.4 · 42 000 = 16 800 frames: 2 000 to `small`, 7 400 each to the others (37 episodes).
    assert_eq!(a.sampled_episodes, 37);
    assert_eq!(p.summary.sampled_frames, 2_000 + 2 * 37 * 200);
}

#[test]
fn an_hours_budget_adds_up_to_its_hours() {
    let rows = recipe_manifest();
    let recipe = Recipe {
        budget: BudgetConfig::Hours {
            value: 2.0,
            on_infeasible: OnInfeasible::Error,
        },
        ..Recipe::default()
    };
    let p = plan(&rows, &recipe).unwrap();
    let hours: f64 = p.summary.sources.iter().map(|s| s.budget_hours).sum();
    assert!((hours - 2.0).abs() < 1e-9, "{hours}");
}

#[test]
fn infeasible_recipes_are_refused_or_adjusted_with_a_report() {
    let no_human: Vec<_> = recipe_manifest()
        .into_iter()
        .filter(|r| r.source_type != SourceType::Human)
        .collect();
    let e = plan(&no_human, &Recipe::default()).unwrap_err();
    assert!(
        matches!(&e, PlanError::Infeasible(m) if m.contains("'human'")),
        "{e}"
    );
    let adjust = Recipe {
        budget: BudgetConfig::Max {
            on_infeasible: OnInfeasible::Adjust,
        },
        ..Recipe::default()
    };
    let p = plan(&no_human, &adjust).unwrap();
    assert_eq!(p.summary.warnings.len(), 1, "{:?}", p.summary.warnings);
    let sim: f64 = p
        .summary
        .sources
        .iter()
        .filter(|s| s.source_type == SourceType::Sim)
        .map(|s| s.frame_share_pct)
        .sum();
    assert!((sim - 30.0 / 70.0 * 100.0).abs() < 0.1, "{sim}");

    let rows = recipe_manifest();
    let too_much = Recipe {
        budget: BudgetConfig::Frames {
            value: 1e12,
            on_infeasible: OnInfeasible::Error,
        },
        ..Recipe::default()
    };
    let e = plan(&rows, &too_much).unwrap_err().to_string();
    assert!(e.contains("asks for") && e.contains("on_infeasible"), "{e}");
    let capped = Recipe {
        budget: BudgetConfig::Frames {
            value: 1e12,
            on_infeasible: OnInfeasible::Adjust,
        },
        ..Recipe::default()
    };
    let p = plan(&rows, &capped).unwrap();
    assert!(p.summary.warnings[0].contains("lowered"));
    assert_eq!(
        p.summary.total_budget_frames,
        plan(&rows, &Recipe::default())
            .unwrap()
            .summary
            .total_budget_frames
    );
    assert_eq!(plan(&[], &Recipe::default()).unwrap_err(), PlanError::Empty);
}

/// A frame budget too small for a type's whole episodes: the type would get nothing (its 40 %
/// share met by 0 %); refused under `on_infeasible = "error"`, reported under "adjust".
#[test]
fn a_budget_too_small_for_a_types_episodes_is_refused_or_reported() {
    let mut rows = Vec::new();
    // human and sim: many short episodes; real: four long ones
    rows.extend(synth("ego", SourceType::Human, 30.0, 1, 30_000, (150, 250)));
    rows.extend(synth("sim", SourceType::Sim, 30.0, 1, 30_000, (150, 250)));
    rows.extend(synth(
        "robot",
        SourceType::Real,
        30.0,
        1,
        40_000,
        (9_000, 11_000),
    ));
    let small = |on_infeasible| Recipe {
        budget: BudgetConfig::Frames {
            value: 4_000.0,
            on_infeasible,
        },
        ..Recipe::default()
    };
    let e = plan(&rows, &small(OnInfeasible::Error))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("type 'real' has a 40.0% share")
            && e.contains("gave it 0 frames")
            && e.contains("smallest usable episode"),
        "{e}"
    );
    let p = plan(&rows, &small(OnInfeasible::Adjust)).unwrap();
    assert!(
        p.summary
            .warnings
            .iter()
            .any(|w| w.contains("'real'") && w.contains("differ")),
        "{:?}",
        p.summary.warnings
    );
    // a budget the episodes can meet passes without a warning
    let enough = Recipe {
        budget: BudgetConfig::Frames {
            value: 60_000.0,
            on_infeasible: OnInfeasible::Error,
        },
        ..Recipe::default()
    };
    let p = plan(&rows, &enough).unwrap();
    assert!(p.summary.warnings.is_empty(), "{:?}", p.summary.warnings);
}

#[test]
fn dropped_and_too_short_segments_are_accounted_not_sampled() {
    let mut rows = vec![
        kept("droid", SourceType::Real, 10.0, "droid", "a", 500),
        kept("droid", SourceType::Real, 10.0, "droid", "b", 100), // shorter than one 129-frame span
    ];
    let mut dropped = kept("droid", SourceType::Real, 10.0, "droid", "c", 400);
    dropped.outcome = Outcome::Dropped;
    dropped.segments.clear();
    dropped.drop_reason = Some(wamdata_manifests::Reason::Misaligned);
    rows.push(dropped);
    let recipe = Recipe {
        shares: wamdata_mixture::recipe::Shares {
            human: 0.0,
            sim: 0.0,
            real: 1.0,
        },
        ..Recipe::default()
    };
    let p = plan(&rows, &recipe).unwrap();
    let s = &p.summary.sources[0];
    assert_eq!(
        (
            s.raw_episodes,
            s.raw_frames,
            s.curated_frames,
            s.unusable_frames
        ),
        (3, 1000, 600, 100)
    );
    assert_eq!(p.records.len(), 1);
    assert_eq!(p.records[0].windows(), 500 - 128);
}

#[test]
fn inconsistent_sources_are_refused() {
    let rows = vec![
        kept("droid", SourceType::Real, 10.0, "droid", "a", 500),
        kept("droid", SourceType::Real, 15.0, "droid", "b", 500),
    ];
    let e = plan(&rows, &Recipe::default()).unwrap_err().to_string();
    assert!(e.contains("source 'droid'") && e.contains("fps"), "{e}");
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    prop_compose! {
        fn arb_rows()(specs in prop::collection::vec((0usize..4, 0usize..3, 130u64..900), 20..200)) -> Vec<CuratedRecord> {
            let sources = [
                ("egocentric", SourceType::Human, 30.0),
                ("agibot", SourceType::Real, 15.0),
                ("droid", SourceType::Real, 10.0),
                ("interndata", SourceType::Sim, 30.0),
            ];
            specs.iter().enumerate().map(|(i, &(s, sub, len))| {
                let (name, t, fps) = sources[s];
                kept(name, t, fps, &format!("{name}_{sub}"), &format!("e{i}"), len)
            }).collect()
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn any_row_order_gives_the_same_plan(rows in arb_rows(), perm_seed in any::<u64>(), seed in 0u64..4) {
            let recipe = Recipe {
                seed,
                budget: BudgetConfig::Max { on_infeasible: OnInfeasible::Adjust },
                ..Recipe::default()
            };
            let a = plan(&rows, &recipe).unwrap();
            let mut shuffled = rows.clone();
            let mut lcg = Lcg(perm_seed);
            for i in (1..shuffled.len()).rev() {
                let j = lcg.next(0, i as u64 + 1) as usize;
                shuffled.swap(i, j);
            }
            let b = plan(&shuffled, &recipe).unwrap();
            prop_assert_eq!(&a, &b);
            // Per sub-dataset: never above supply; within half of its longest episode of budget.
            let longest = rows.iter().map(|r| r.kept_frames()).max().unwrap() as f64;
            for s in &a.summary.sub_datasets {
                prop_assert!(s.sampled_hours <= s.supply_hours + 1e-12);
                if !s.saturated {
                    let fps = a.summary.sources.iter().find(|x| x.source == s.source).unwrap().fps;
                    let budget = s.budget_hours * fps * 3600.0;
                    prop_assert!((s.sampled_frames as f64 - budget).abs() <= longest / 2.0 + 1e-6);
                }
            }
        }
    }
}
