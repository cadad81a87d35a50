//! The plan check: does a mixture plan only name what its curated manifest kept? A plan is a
//! file on disk, so it can be edited, truncated or paired with the wrong curated manifest; before
//! a shard set is written from it, every planned episode must be a kept or trimmed row of the
//! curated table, with the same source, sub-dataset, type and rate, and every planned segment
//! must lie inside one of that row's kept segments (a window must never show a frame curation
//! removed). [`check_plan`] is pure like the planner; the caller reads the files and names them.

use std::collections::BTreeMap;

use wamdata_manifests::curated::{CuratedRecord, Outcome};
use wamdata_manifests::plan::PlanRecord;

/// What is wrong with one planned episode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("plan row {row}: episode {episode}: {problem}")]
pub struct PlanCheckError {
    /// The row of the plan table.
    pub row: usize,
    /// The episode it names.
    pub episode: String,
    /// What is wrong (the field at fault and the two values).
    pub problem: String,
}

/// Checks `plan` against the `curated` rows it claims to come from; the first problem found,
/// in plan order. Duplicate plan rows for one episode are a problem too.
pub fn check_plan(plan: &[PlanRecord], curated: &[CuratedRecord]) -> Result<(), PlanCheckError> {
    let by_id: BTreeMap<&str, &CuratedRecord> =
        curated.iter().map(|c| (c.episode_id.as_str(), c)).collect();
    let mut seen = std::collections::BTreeSet::new();
    for (row, p) in plan.iter().enumerate() {
        let bad = |problem: String| PlanCheckError {
            row,
            episode: p.episode_id.as_str().to_string(),
            problem,
        };
        if !seen.insert(p.episode_id.as_str()) {
            return Err(bad("the episode appears twice in the plan".into()));
        }
        let Some(c) = by_id.get(p.episode_id.as_str()) else {
            return Err(bad(
                "episode_id is not in the curated manifest (was the plan made from another one?)"
                    .into(),
            ));
        };
        if c.outcome == Outcome::Dropped {
            return Err(bad(format!(
                "the curated manifest dropped this episode ({})",
                c.drop_reason.map_or("no reason recorded", |r| r.code())
            )));
        }
        for (field, planned, curated) in [
            ("source", p.source.as_str(), c.source.as_str()),
            (
                "sub_dataset",
                p.sub_dataset.as_str(),
                c.sub_dataset.as_str(),
            ),
            ("embodiment", p.embodiment.as_str(), c.embodiment.as_str()),
        ] {
            if planned != curated {
                return Err(bad(format!(
                    "{field} is '{planned}', the curated manifest says '{curated}'"
                )));
            }
        }
        if p.source_type != c.source_type {
            return Err(bad(format!(
                "source_type is {:?}, the curated manifest says {:?}",
                p.source_type, c.source_type
            )));
        }
        if p.target_fps.to_bits() != c.target_fps.to_bits() {
            return Err(bad(format!(
                "target_fps is {}, the curated manifest says {}",
                p.target_fps, c.target_fps
            )));
        }
        for s in &p.segments {
            let inside = s.start < s.end
                && c.segments
                    .iter()
                    .any(|k| k.start <= s.start && s.end <= k.end);
            if !inside {
                return Err(bad(format!(
                    "segment {}..{} is not inside a kept segment ({})",
                    s.start,
                    s.end,
                    c.segments
                        .iter()
                        .map(|k| format!("{}..{}", k.start, k.end))
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use wamdata_manifests::EpisodeId;
    use wamdata_manifests::curated::FrameRange;
    use wamdata_manifests::episode::SourceType;
    use wamdata_manifests::plan::PlanSegment;

    fn curated(id: &str, outcome: Outcome, segs: &[(u64, u64)]) -> CuratedRecord {
        let mut c = CuratedRecord::kept_whole(
            EpisodeId::derive("s", id).unwrap(),
            "s",
            "sub",
            "bot",
            SourceType::Real,
            30.0,
            200,
        );
        c.outcome = outcome;
        c.segments = segs
            .iter()
            .map(|&(start, end)| FrameRange { start, end })
            .collect();
        c
    }

    fn planned(id: &str, segs: &[(u64, u64)]) -> PlanRecord {
        PlanRecord {
            episode_id: EpisodeId::derive("s", id).unwrap(),
            source: "s".into(),
            source_type: SourceType::Real,
            sub_dataset: "sub".into(),
            embodiment: "bot".into(),
            target_fps: 30.0,
            segments: segs
                .iter()
                .map(|&(start, end)| PlanSegment {
                    start,
                    end,
                    windows: 1,
                })
                .collect(),
        }
    }

    #[test]
    fn a_plan_of_kept_segments_passes() {
        let c = vec![
            curated("a", Outcome::Kept, &[(0, 200)]),
            curated("b", Outcome::Trimmed, &[(10, 90), (120, 200)]),
        ];
        let p = vec![planned("a", &[(0, 200)]), planned("b", &[(120, 200)])];
        check_plan(&p, &c).unwrap();
    }

    #[test]
    fn each_mismatch_names_the_row_episode_and_field() {
        let c = vec![
            curated("a", Outcome::Kept, &[(0, 200)]),
            curated("b", Outcome::Trimmed, &[(10, 90)]),
            curated("d", Outcome::Dropped, &[]),
        ];
        let check = |p: Vec<PlanRecord>, needle: &str| {
            let e = check_plan(&p, &c).unwrap_err();
            let text = e.to_string();
            assert!(text.contains(needle), "{text}");
            assert!(text.contains(e.episode.as_str()), "{text}");
        };
        check(
            vec![planned("x", &[(0, 10)])],
            "not in the curated manifest",
        );
        check(vec![planned("d", &[(0, 10)])], "dropped");
        check(vec![planned("b", &[(5, 90)])], "not inside a kept segment");
        check(vec![planned("b", &[(10, 91)])], "not inside a kept segment");
        check(
            vec![planned("a", &[(0, 9)]), planned("a", &[(9, 20)])],
            "twice",
        );
        let mut other = planned("a", &[(0, 9)]);
        other.sub_dataset = "elsewhere".into();
        check(vec![other], "sub_dataset is 'elsewhere'");
        let mut rate = planned("a", &[(0, 9)]);
        rate.target_fps = 15.0;
        check(vec![rate], "target_fps is 15");
        let e = check_plan(&[planned("a", &[(0, 9)]), planned("x", &[(0, 9)])], &c).unwrap_err();
        assert_eq!(e.row, 1);
    }

    #[test]
    fn the_planner_output_passes_its_own_check() {
        let c: Vec<CuratedRecord> = (0..20)
            .map(|i| curated(&format!("e{i}"), Outcome::Kept, &[(0, 200)]))
            .collect();
        let mut recipe = crate::Recipe::default();
        recipe.shares.human = 0.0;
        recipe.shares.sim = 0.0;
        recipe.shares.real = 1.0;
        recipe.budget = crate::BudgetConfig::Max {
            on_infeasible: crate::OnInfeasible::Adjust,
        };
        let plan = crate::plan(&c, &recipe).unwrap();
        assert!(!plan.records.is_empty());
        check_plan(&plan.records, &c).unwrap();
    }
}
