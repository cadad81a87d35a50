//! Rows shared by `wamdata mix` and the dataset card.

/// One source's row of the recipe's data table (source, type, #embodiments, fps, coverage, full /
/// curated / sampled frames and hours, frame and sample shares), frames and hours formatted by
/// the caller; `wamdata mix` and the dataset card print the same columns.
pub fn source_row(
    r: &wamdata_manifests::plan::SourceSummary,
    frames: impl Fn(u64) -> String,
    hours: impl Fn(f64) -> String,
) -> Vec<String> {
    vec![
        r.source.clone(),
        r.source_type.to_string(),
        r.n_embodiments.to_string(),
        format!("{}", r.fps),
        r.coverage.clone(),
        frames(r.raw_frames),
        hours(r.raw_hours),
        frames(r.curated_frames),
        hours(r.curated_hours),
        frames(r.sampled_frames),
        hours(r.sampled_hours),
        format!("{:.1}", r.frame_share_pct),
        format!("{:.1}", r.window_share_pct),
    ]
}
