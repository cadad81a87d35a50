//! The planner: curated rows + recipe → the selected episodes and the plan summary.
//!
//! 1. **Supply.** Per source, the *usable* curated frames: frames of kept segments long enough to
//!    yield at least one clip window (a shorter segment can never be sampled; its frames are
//!    reported as `unusable_frames`). A source has one type and one target fps.
//! 2. **Total budget** B in frames: `max` is the largest total the supply allows under the shares,
//!    `min over types t of F_t / p_t`; `frames` is given; `hours` H gives
//!    `B = 3600·H / Σ_s (q_s / fps_s)` where `q_s` is source s's share of the total.
//! 3. **Per-source targets**: `p_t · B · F_s / F_t` frames (inside a type, in proportion to the
//!    sources' supply), converted to hour budgets at each source's fps.
//! 4. **Water-filling** of each source's hour budget across its sub-datasets ([`waterfill`]).
//! 5. **Subsampling** inside each sub-dataset: episodes are ordered by a keyed hash of
//!    (seed, episode id) — so the order does not depend on the input row order — and taken
//!    whole, in that order, while they fit the sub-dataset's frame budget. At the first episode that
//!    does not fit, it is taken if that brings the total closer to the budget (strictly), and the
//!    selection stops there: the realised total is within half an episode of the budget, never
//!    more than one episode away, and the rule does not favour short episodes. A sub-dataset whose
//!    budget covers its supply is taken whole.
//!
//! Infeasible recipes (a share the supply cannot meet) are refused unless the recipe says
//! `on_infeasible = "adjust"`, in which case every adjustment is listed in `warnings`.

use std::collections::{BTreeMap, BTreeSet};

use wamdata_manifests::EpisodeId;
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::curated::{CuratedRecord, Outcome};
use wamdata_manifests::episode::SourceType;
use wamdata_manifests::plan::{
    PlanRecord, PlanSegment, PlanSummary, SourceSummary, SubDatasetSummary,
};

use crate::recipe::{BudgetConfig, OnInfeasible, Recipe, RecipeError};
use crate::waterfill::waterfill;

/// A plan: the selected episodes and the summary (`plan.parquet` and `plan.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Selected episodes, sorted by id.
    pub records: Vec<PlanRecord>,
    /// The summary.
    pub summary: PlanSummary,
}

/// Why no plan could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The recipe itself is invalid.
    #[error("invalid recipe: {0}")]
    Recipe(RecipeError),
    /// The supply cannot meet the recipe and the recipe does not allow adjusting.
    #[error(
        "infeasible recipe: {0} (set `on_infeasible = \"adjust\"` in [budget] to lower the total or drop the type, reported in plan.json)"
    )]
    Infeasible(String),
    /// The curated rows of one source disagree on something that must be constant.
    #[error("source '{source_name}': {problem}")]
    InconsistentSource {
        /// The source.
        source_name: String,
        /// What disagrees.
        problem: String,
    },
    /// Nothing to plan from.
    #[error("the curated manifest has no usable frames (no kept segment spans a full clip window)")]
    Empty,
}

const SECONDS_PER_HOUR: f64 = 3600.0;
const KEY_DOMAIN: &[u8] = b"wamdata.mix.v1";

/// The seeded subsampling key of an episode.
fn order_key(seed: u64, id: &EpisodeId) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(KEY_DOMAIN);
    h.update(&seed.to_le_bytes());
    h.update(id.as_str().as_bytes());
    let b = h.finalize();
    u64::from_le_bytes(b.as_bytes()[..8].try_into().unwrap_or([0; 8]))
}

struct Candidate<'a> {
    row: &'a CuratedRecord,
    segments: Vec<PlanSegment>,
    frames: u64,
}

#[derive(Default)]
struct SourceAcc<'a> {
    source_type: Option<SourceType>,
    fps: Option<f64>,
    embodiments: BTreeSet<&'a str>,
    raw_episodes: u64,
    raw_frames: u64,
    curated_frames: u64,
    usable_frames: u64,
    sub_datasets: BTreeMap<&'a str, Vec<Candidate<'a>>>,
}

fn type_share(recipe: &Recipe, t: SourceType) -> f64 {
    match t {
        SourceType::Human => recipe.shares.human,
        SourceType::Sim => recipe.shares.sim,
        SourceType::Real => recipe.shares.real,
    }
}

/// Per type: the recipe's share (renormalised over the types that keep one) and the usable
/// curated frames.
struct TypeShares {
    shares: BTreeMap<SourceType, f64>,
    supply: BTreeMap<SourceType, f64>,
}

impl TypeShares {
    /// Source `acc`'s share of the total: its type's share, split among the type's sources in
    /// proportion to their usable frames.
    fn of_source(&self, acc: &SourceAcc<'_>) -> f64 {
        acc.source_type.map_or(0.0, |t| {
            if self.supply[&t] > 0.0 {
                self.shares[&t] * acc.usable_frames as f64 / self.supply[&t]
            } else {
                0.0
            }
        })
    }
}

/// Plans the mixture of `curated` under `recipe`.
pub fn plan(curated: &[CuratedRecord], recipe: &Recipe) -> Result<Plan, PlanError> {
    recipe.validate().map_err(PlanError::Recipe)?;
    let geometry = recipe.geometry;
    let policy = OnInfeasible::of(&recipe.budget);
    let mut warnings = Vec::new();

    let sources = supply(curated, &geometry)?;
    let types = type_shares(recipe, &sources, policy, &mut warnings)?;
    let total = total_budget(recipe, &sources, &types, policy, &mut warnings)?;

    // 3–5. Per source: target, hour budget, water-filling, subsampling.
    let mut records = Vec::new();
    let mut source_rows = Vec::new();
    let mut sub_rows = Vec::new();
    for (name, acc) in &sources {
        let target_frames = types.of_source(acc) * total;
        source_rows.push(sample_source(
            name,
            acc,
            target_frames,
            recipe,
            &mut records,
            &mut sub_rows,
        ));
    }
    check_type_shortfalls(
        recipe,
        &sources,
        &types,
        &source_rows,
        total,
        policy,
        &mut warnings,
    )?;
    let all_frames: u64 = source_rows.iter().map(|s| s.sampled_frames).sum();
    let all_windows: u64 = source_rows.iter().map(|s| s.sampled_windows).sum();
    for s in &mut source_rows {
        s.frame_share_pct = pct(s.sampled_frames, all_frames);
        s.window_share_pct = pct(s.sampled_windows, all_windows);
    }
    records.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
    let summary = PlanSummary {
        recipe: serde_json::to_value(recipe).unwrap_or(serde_json::Value::Null),
        geometry,
        total_budget_frames: total,
        sources: source_rows,
        sub_datasets: sub_rows,
        sampled_episodes: records.len() as u64,
        sampled_frames: all_frames,
        sampled_windows: all_windows,
        warnings,
    };
    Ok(Plan { records, summary })
}

/// Step 1, the supply per source and sub-dataset: the curated rows' frames, and the candidates
/// (rows with a kept segment long enough for a clip window) with their usable segments. A
/// source whose rows disagree on the type or the rate is an error.
fn supply<'a>(
    curated: &'a [CuratedRecord],
    geometry: &ClipGeometry,
) -> Result<BTreeMap<&'a str, SourceAcc<'a>>, PlanError> {
    let mut sources: BTreeMap<&str, SourceAcc> = BTreeMap::new();
    for row in curated {
        let acc = sources.entry(row.source.as_str()).or_default();
        let inconsistent = |problem: String| PlanError::InconsistentSource {
            source_name: row.source.clone(),
            problem,
        };
        match acc.source_type {
            Some(t) if t != row.source_type => {
                return Err(inconsistent(format!(
                    "episodes of type {t} and {} (a source has one type)",
                    row.source_type
                )));
            }
            _ => acc.source_type = Some(row.source_type),
        }
        match acc.fps {
            Some(f) if f != row.target_fps => {
                return Err(inconsistent(format!(
                    "target fps {f} and {} (a source is resampled to one rate)",
                    row.target_fps
                )));
            }
            _ => acc.fps = Some(row.target_fps),
        }
        acc.embodiments.insert(row.embodiment.as_str());
        acc.raw_episodes += 1;
        acc.raw_frames += row.num_frames;
        let subs = acc
            .sub_datasets
            .entry(row.sub_dataset.as_str())
            .or_default();
        if row.outcome == Outcome::Dropped {
            continue;
        }
        acc.curated_frames += row.kept_frames();
        let segments: Vec<PlanSegment> = row
            .segments
            .iter()
            .map(|s| PlanSegment {
                start: s.start,
                end: s.end,
                windows: geometry.windows_in(s.len()),
            })
            .filter(|s| s.windows > 0)
            .collect();
        let frames: u64 = segments.iter().map(|s| s.end - s.start).sum();
        acc.usable_frames += frames;
        if frames > 0 {
            subs.push(Candidate {
                row,
                segments,
                frames,
            });
        }
    }
    Ok(sources)
}

/// The per-type shares and supply: a type with a share and no usable frames is infeasible
/// (under `adjust`, dropped and the other shares renormalised).
fn type_shares(
    recipe: &Recipe,
    sources: &BTreeMap<&str, SourceAcc<'_>>,
    policy: OnInfeasible,
    warnings: &mut Vec<String>,
) -> Result<TypeShares, PlanError> {
    let mut shares: BTreeMap<SourceType, f64> = BTreeMap::new();
    let mut supply: BTreeMap<SourceType, f64> = BTreeMap::new();
    for t in SourceType::ALL {
        shares.insert(*t, type_share(recipe, *t));
        supply.insert(*t, 0.0);
    }
    for acc in sources.values() {
        if let Some(t) = acc.source_type {
            *supply.entry(t).or_default() += acc.usable_frames as f64;
        }
    }
    if supply.values().all(|&f| f == 0.0) {
        return Err(PlanError::Empty);
    }
    for t in SourceType::ALL {
        if shares[t] > 0.0 && supply[t] == 0.0 {
            let msg = format!(
                "type '{t}' has a {:.1}% share but no usable curated frames",
                100.0 * shares[t]
            );
            match policy {
                OnInfeasible::Error => return Err(PlanError::Infeasible(msg)),
                OnInfeasible::Adjust => {
                    warnings.push(format!("{msg}: dropped, the other shares renormalised"));
                    shares.insert(*t, 0.0);
                }
            }
        }
    }
    let share_sum: f64 = shares.values().sum();
    if share_sum <= 0.0 {
        return Err(PlanError::Infeasible(
            "no type with a share has usable curated frames".into(),
        ));
    }
    for v in shares.values_mut() {
        *v /= share_sum;
    }
    Ok(TypeShares { shares, supply })
}

/// Step 2, the total budget in frames: the recipe's, at most the largest total the supply allows
/// under the shares (above it: infeasible, or under `adjust` lowered to it).
fn total_budget(
    recipe: &Recipe,
    sources: &BTreeMap<&str, SourceAcc<'_>>,
    types: &TypeShares,
    policy: OnInfeasible,
    warnings: &mut Vec<String>,
) -> Result<f64, PlanError> {
    let (shares, supply) = (&types.shares, &types.supply);
    let (b_max, short_type) = shares
        .iter()
        .filter(|(_, p)| **p > 0.0)
        .map(|(t, p)| (supply[t] / p, *t))
        .fold((f64::INFINITY, SourceType::Human), |a, b| {
            if b.0 < a.0 { b } else { a }
        });
    let requested = match recipe.budget {
        BudgetConfig::Max { .. } => b_max,
        BudgetConfig::Frames { value, .. } => value,
        BudgetConfig::Hours { value, .. } => {
            let per_frame_hours: f64 = sources
                .values()
                .map(|acc| types.of_source(acc) / acc.fps.unwrap_or(1.0))
                .sum();
            SECONDS_PER_HOUR * value / per_frame_hours
        }
    };
    if requested <= b_max * (1.0 + 1e-12) {
        return Ok(requested);
    }
    let msg = format!(
        "the recipe asks for {requested:.0} frames but the supply allows at most {b_max:.0} under the shares (type '{short_type}' has {:.0} usable frames for a {:.1}% share)",
        supply[&short_type],
        100.0 * shares[&short_type]
    );
    match policy {
        OnInfeasible::Error => Err(PlanError::Infeasible(msg)),
        OnInfeasible::Adjust => {
            warnings.push(format!("{msg}: total lowered to {b_max:.0} frames"));
            Ok(b_max)
        }
    }
}

/// Steps 3–5 for one source: its hour budget (`target_frames` at its rate), water-filled across its
/// sub-datasets, each subsampled; the chosen episodes go to `records`, the sub-dataset rows to
/// `sub_rows`, and the source's row is returned (its shares of the plan filled in later).
fn sample_source(
    name: &str,
    acc: &SourceAcc<'_>,
    target_frames: f64,
    recipe: &Recipe,
    records: &mut Vec<PlanRecord>,
    sub_rows: &mut Vec<SubDatasetSummary>,
) -> SourceSummary {
    let fps = acc.fps.unwrap_or(1.0);
    let hours = |frames: f64| frames / fps / SECONDS_PER_HOUR;
    let budget_hours = hours(target_frames);
    let subs: Vec<(&str, &Vec<Candidate>)> =
        acc.sub_datasets.iter().map(|(k, v)| (*k, v)).collect();
    let supplies: Vec<f64> = subs
        .iter()
        .map(|(_, c)| hours(c.iter().map(|x| x.frames).sum::<u64>() as f64))
        .collect();
    let allot = waterfill(&supplies, budget_hours);
    let (mut s_eps, mut s_frames, mut s_windows) = (0u64, 0u64, 0u64);
    for ((sub, cands), (&supply_h, &alloc_h)) in subs.iter().zip(supplies.iter().zip(&allot)) {
        let supply_frames: u64 = cands.iter().map(|c| c.frames).sum();
        let budget_frames = alloc_h * fps * SECONDS_PER_HOUR;
        let chosen = subsample(cands, budget_frames, supply_frames, recipe.seed);
        let frames: u64 = chosen.iter().map(|c| c.frames).sum();
        sub_rows.push(SubDatasetSummary {
            source: name.to_string(),
            sub_dataset: (*sub).to_string(),
            supply_hours: supply_h,
            budget_hours: alloc_h,
            saturated: alloc_h >= supply_h,
            sampled_episodes: chosen.len() as u64,
            sampled_frames: frames,
            sampled_hours: hours(frames as f64),
        });
        s_eps += chosen.len() as u64;
        s_frames += frames;
        for c in chosen {
            s_windows += c.segments.iter().map(|s| s.windows).sum::<u64>();
            records.push(PlanRecord {
                episode_id: c.row.episode_id.clone(),
                source: c.row.source.clone(),
                source_type: c.row.source_type,
                sub_dataset: c.row.sub_dataset.clone(),
                embodiment: c.row.embodiment.clone(),
                target_fps: c.row.target_fps,
                segments: c.segments.clone(),
            });
        }
    }
    SourceSummary {
        source: name.to_string(),
        source_type: acc.source_type.unwrap_or(SourceType::Real),
        fps,
        coverage: recipe.coverage.get(name).cloned().unwrap_or_default(),
        n_embodiments: acc.embodiments.len() as u64,
        n_sub_datasets: acc.sub_datasets.len() as u64,
        raw_episodes: acc.raw_episodes,
        raw_frames: acc.raw_frames,
        raw_hours: hours(acc.raw_frames as f64),
        curated_frames: acc.curated_frames,
        curated_hours: hours(acc.curated_frames as f64),
        unusable_frames: acc.curated_frames - acc.usable_frames,
        target_frames,
        budget_hours,
        sampled_episodes: s_eps,
        sampled_frames: s_frames,
        sampled_hours: hours(s_frames as f64),
        sampled_windows: s_windows,
        frame_share_pct: 0.0,
        window_share_pct: 0.0,
    }
}

/// Step 6: whole-episode sampling can leave a type with far less than its share when the budget
/// is small against its episodes (a sub-dataset whose allotment is below half its smallest
/// episode gets none). A frame or hour budget the recipe chose is then refused under
/// `on_infeasible = "error"`; every other case (the largest total the supply allows, or
/// "adjust") keeps the plan as sampled and reports it in the warnings.
fn check_type_shortfalls(
    recipe: &Recipe,
    sources: &BTreeMap<&str, SourceAcc<'_>>,
    types: &TypeShares,
    source_rows: &[SourceSummary],
    total: f64,
    policy: OnInfeasible,
    warnings: &mut Vec<String>,
) -> Result<(), PlanError> {
    let shares = &types.shares;
    let chosen_budget = !matches!(recipe.budget, BudgetConfig::Max { .. });
    for t in SourceType::ALL {
        if shares[t] <= 0.0 {
            continue;
        }
        let target: f64 = source_rows
            .iter()
            .filter(|r| r.source_type == *t)
            .map(|r| r.target_frames)
            .sum();
        let sampled: u64 = source_rows
            .iter()
            .filter(|r| r.source_type == *t)
            .map(|r| r.sampled_frames)
            .sum();
        if target <= 0.0 || sampled as f64 >= 0.5 * target {
            continue;
        }
        let smallest = sources
            .values()
            .filter(|acc| acc.source_type == Some(*t))
            .flat_map(|acc| acc.sub_datasets.values().flatten())
            .map(|c| c.frames)
            .min()
            .unwrap_or(0);
        let msg = format!(
            "type '{t}' has a {:.1}% share ({target:.0} frames of the {total:.0}-frame budget) but \
             whole-episode sampling gave it {sampled} frames (its smallest usable episode has \
             {smallest}): the budget is too small for its episodes; raise budget.value",
            100.0 * shares[t]
        );
        if chosen_budget && policy == OnInfeasible::Error {
            return Err(PlanError::Infeasible(msg));
        }
        warnings.push(format!(
            "{msg}: kept as sampled, the plan's shares differ from the recipe's"
        ));
    }
    Ok(())
}

fn pct(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

/// Seeded whole-episode subsampling of one sub-dataset (the rule in the module docs).
fn subsample<'c, 'a>(
    cands: &'c [Candidate<'a>],
    budget: f64,
    supply: u64,
    seed: u64,
) -> Vec<&'c Candidate<'a>> {
    if budget >= supply as f64 - 0.5 {
        return cands.iter().collect();
    }
    let mut order: Vec<(u64, &Candidate)> = cands
        .iter()
        .map(|c| (order_key(seed, &c.row.episode_id), c))
        .collect();
    order.sort_by(|a, b| {
        a.0.cmp(&b.0)
            .then_with(|| a.1.row.episode_id.cmp(&b.1.row.episode_id))
    });
    let mut total = 0.0;
    let mut out = Vec::new();
    for (_, c) in order {
        let f = c.frames as f64;
        if total + f <= budget {
            total += f;
            out.push(c);
        } else {
            if total + f - budget < budget - total {
                out.push(c);
            }
            break;
        }
    }
    out
}
