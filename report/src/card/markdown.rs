//! `README.md`: YAML front matter (Hugging Face dataset card metadata), then the sections of
//! docs/card.md — files, the mixture table in the recipe's layout, what the shards hold, the
//! curation report per source, clip geometry and canvas, the unified action space with the slot
//! fill per embodiment, normalisation statistics, licenses and provenance — with the plots and
//! their keys.

use std::collections::BTreeMap;

use wamdata_manifests::action_space::{ACTION_DIM, ACTION_SPACE_VERSION};
use wamdata_manifests::stats::SlotStats;

use super::plots::{self, SlotDist, colour_name};
use super::{Card, Files};
use wamdata_curate::job::report::thousands;

/// A Markdown table; columns in `right` are right-aligned.
fn table(headers: &[&str], rows: &[Vec<String>], right: &[usize]) -> String {
    let cell = |s: &str| s.replace('|', "\\|").replace('\n', " ");
    let mut out = String::new();
    out.push_str(&format!(
        "| {} |\n",
        headers
            .iter()
            .map(|h| cell(h))
            .collect::<Vec<_>>()
            .join(" | ")
    ));
    out.push_str(&format!(
        "|{}|\n",
        (0..headers.len())
            .map(|i| if right.contains(&i) { "---:" } else { "---" })
            .collect::<Vec<_>>()
            .join("|")
    ));
    for r in rows {
        out.push_str(&format!(
            "| {} |\n",
            r.iter().map(|c| cell(c)).collect::<Vec<_>>().join(" | ")
        ));
    }
    out.push('\n');
    out
}

/// Hours: three decimals below 1,000 h, whole hours with separators above.
fn hours(h: f64) -> String {
    if h.abs() < 1000.0 {
        format!("{h:.3}")
    } else {
        thousands(h.round() as u64)
    }
}

/// Millions of frames with two decimals (the recipe's unit).
fn millions(f: u64) -> String {
    format!("{:.2}", f as f64 / 1e6)
}

/// A statistic: four decimals, or scientific notation for very large or small magnitudes.
fn num(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// Bytes in binary units.
fn size(b: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{v:.1} {}", units[u])
    }
}

/// Inclusive ranges of sorted slot indices: `34-43,68`.
fn ranges(slots: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < slots.len() {
        let start = slots[i];
        let mut end = start;
        while i + 1 < slots.len() && slots[i + 1] == end + 1 {
            i += 1;
            end = slots[i];
        }
        out.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    out.join(",")
}

/// A YAML scalar (a JSON string is a valid YAML double-quoted scalar).
fn yaml(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// The Hugging Face size category of `n` samples.
fn size_category(n: u64) -> &'static str {
    match n {
        0..1_000 => "n<1K",
        1_000..10_000 => "1K<n<10K",
        10_000..100_000 => "10K<n<100K",
        100_000..1_000_000 => "100K<n<1M",
        1_000_000..10_000_000 => "1M<n<10M",
        10_000_000..100_000_000 => "10M<n<100M",
        100_000_000..1_000_000_000 => "100M<n<1B",
        _ => "n>1B",
    }
}

/// The card's title.
pub(super) fn title(c: &Card) -> String {
    let recipe = c
        .inputs
        .plan
        .recipe
        .get("name")
        .and_then(|v| v.as_str())
        .unwrap_or("mixture");
    format!("{recipe} pretraining mixture (wamdata shard set)")
}

/// One paragraph saying what the dataset is.
pub(super) fn description(c: &Card) -> String {
    let i = &c.inputs.index;
    let g = &i.geometry;
    format!(
        "A curated, budgeted and sharded pretraining mixture of {} sources ({}), made by wamdata {}: \
         {} clip windows of {} frames at video stride {} with {}-step action chunks in the unified \
         {}-D action space ({}) and validity masks, composed into a {}x{} canvas, stored in {} shards \
         ({} frames, {}).",
        c.sources.len(),
        c.sources.join(", "),
        env!("CARGO_PKG_VERSION"),
        thousands(i.n_windows),
        g.frames,
        g.video_stride,
        g.action_horizon,
        i.action_dim,
        i.action_space,
        i.canvas.width,
        i.canvas.height,
        thousands(i.shards.len() as u64),
        thousands(i.n_frames),
        size(i.shard_bytes),
    )
}

fn front_matter(c: &Card) -> String {
    let mut lic: Vec<String> = c
        .licenses
        .iter()
        .map(|(_, e, _)| e.license.clone())
        .collect();
    lic.sort();
    lic.dedup();
    let mut y = String::from("---\n");
    y.push_str(&format!("pretty_name: {}\n", yaml(&title(c))));
    y.push_str("license:\n");
    for l in &lic {
        y.push_str(&format!("- {}\n", yaml(l)));
    }
    if lic.iter().any(|l| l == "other") {
        y.push_str("license_name: \"per-source-terms\"\n");
        y.push_str("license_link: \"README.md#licenses\"\n");
    }
    y.push_str("task_categories:\n- robotics\n");
    let mut tags = vec![
        "robotics".to_string(),
        "embodied-ai".into(),
        "world-action-model".into(),
        "wamdata".into(),
    ];
    for s in &c.inputs.plan.sources {
        let t = match s.source_type.to_string().as_str() {
            "human" => "egocentric",
            "real" => "real-robot",
            "sim" => "simulation",
            _ => "other",
        };
        if !tags.iter().any(|x| x == t) {
            tags.push(t.into());
        }
    }
    y.push_str("tags:\n");
    for t in &tags {
        y.push_str(&format!("- {}\n", yaml(t)));
    }
    y.push_str(&format!(
        "size_categories:\n- {}\n",
        yaml(size_category(c.inputs.index.n_windows))
    ));
    y.push_str(
        "configs:\n- config_name: segments\n  data_files:\n  - split: train\n    path: \"index.parquet\"\n",
    );
    y.push_str("---\n\n");
    y
}

/// The colour key of the sources: `agibot blue, droid orange`.
fn source_key(c: &Card) -> String {
    c.sources
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{s} {}", colour_name(i)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `README.md` and the plot files (paths relative to the card).
pub(super) fn build(c: &Card) -> anyhow::Result<(String, Files)> {
    let mut plots_out: Files = Vec::new();
    let mut md = front_matter(c);
    let idx = &c.inputs.index;
    let plan = &c.inputs.plan;
    md.push_str(&format!("# {}\n\n{}\n\n", title(c), description(c)));
    md.push_str(
        "Everything below is computed from the plan, the shard set and the curation report by \
         `wamdata card`; the same inputs give the same card byte for byte. Plots carry no text: \
         each caption gives the key.\n\n",
    );

    // Files.
    md.push_str("## Files\n\n");
    let shard_bytes: u64 = idx.shards.iter().map(|s| s.bytes).sum();
    md.push_str(&table(
        &["file", "what", "size"],
        &[
            vec![
                "`index.json`".into(),
                "the index: format, clip geometry, canvas layouts, frame codec, normalisation statistics, shards with BLAKE3".into(),
                size(c.inputs.files.first().map_or(0, |f| f.bytes)),
            ],
            vec![
                "`index.parquet`".into(),
                format!("one row per stored segment ({} rows, table `shard_segments/1`)", thousands(idx.segments.rows)),
                size(idx.segments.bytes),
            ],
            vec![
                "`shards/*.bin`".into(),
                format!("{} shard files, one source each", thousands(idx.shards.len() as u64)),
                size(shard_bytes),
            ],
            vec![
                "`croissant.json`".into(),
                "Croissant 1.0 metadata: every file with its SHA-256, the segment fields".into(),
                String::new(),
            ],
        ],
        &[2],
    ));
    md.push_str(
        "The format is documented in wamdata's `docs/shard-format.md`; it reads with `json`, \
         pyarrow, numpy and the ffmpeg CLI alone.\n\n",
    );

    // Mixture.
    md.push_str("## Mixture\n\n");
    let recipe_name = plan
        .recipe
        .get("name")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    // The recipe's unit is millions of frames; a small mixture gets whole frames instead.
    let in_millions = plan.sources.iter().map(|r| r.raw_frames).sum::<u64>() >= 1_000_000;
    let frames = |f: u64| {
        if in_millions {
            millions(f)
        } else {
            thousands(f)
        }
    };
    let unit = if in_millions { "M" } else { "frames" };
    md.push_str(&format!(
        "Recipe `{recipe_name}` (seed {}), total budget {} frames. Frames{} on each \
         source's target-fps grid; `frame %` is the share of sampled frames, `sample %` the \
         per-epoch share of clip windows.\n\n",
        plan.recipe
            .get("seed")
            .map_or_else(String::new, |v| v.to_string()),
        thousands(plan.total_budget_frames.round() as u64),
        if in_millions { " in millions" } else { "" }
    ));
    let mut rows: Vec<Vec<String>> = plan
        .sources
        .iter()
        .map(|r| crate::mix::source_row(r, frames, hours))
        .collect();
    let su = |f: fn(&wamdata_manifests::plan::SourceSummary) -> u64| {
        plan.sources.iter().map(f).sum::<u64>()
    };
    let sf = |f: fn(&wamdata_manifests::plan::SourceSummary) -> f64| {
        plan.sources.iter().map(f).sum::<f64>()
    };
    rows.push(vec![
        "**total**".into(),
        String::new(),
        su(|r| r.n_embodiments).to_string(),
        String::new(),
        String::new(),
        frames(su(|r| r.raw_frames)),
        hours(sf(|r| r.raw_hours)),
        frames(su(|r| r.curated_frames)),
        hours(sf(|r| r.curated_hours)),
        frames(su(|r| r.sampled_frames)),
        hours(sf(|r| r.sampled_hours)),
        format!("{:.1}", sf(|r| r.frame_share_pct)),
        format!("{:.1}", sf(|r| r.window_share_pct)),
    ]);
    let (full, curated, sampled) = (
        format!("full {unit}"),
        format!("curated {unit}"),
        format!("sampled {unit}"),
    );
    md.push_str(&table(
        &[
            "source",
            "type",
            "#emb",
            "fps",
            "coverage",
            &full,
            "full h",
            &curated,
            "curated h",
            &sampled,
            "sampled h",
            "frame %",
            "sample %",
        ],
        &rows,
        &[2, 3, 5, 6, 7, 8, 9, 10, 11, 12],
    ));
    let order: Vec<usize> = plan
        .sources
        .iter()
        .map(|s| c.source_index(&s.source))
        .collect();
    let mut frame_pct = vec![0.0; c.sources.len()];
    let mut window_pct = vec![0.0; c.sources.len()];
    let mut hour_rows = vec![[0.0; 3]; c.sources.len()];
    for (s, &i) in plan.sources.iter().zip(&order) {
        frame_pct[i] = s.frame_share_pct;
        window_pct[i] = s.window_share_pct;
        hour_rows[i] = [s.raw_hours, s.curated_hours, s.sampled_hours];
    }
    plots_out.push((
        "plots/shares.png".into(),
        plots::shares(&frame_pct, &window_pct)?,
    ));
    md.push_str(&format!(
        "![source shares](plots/shares.png)\n\n*Source shares: top bar the frame share, bottom \
         bar the per-epoch window share, left to right in source order ({}); ticks at 25 %.*\n\n",
        source_key(c)
    ));
    let (png, step) = plots::hours(&hour_rows)?;
    plots_out.push(("plots/hours.png".into(), png));
    md.push_str(&format!(
        "![hours per source](plots/hours.png)\n\n*Hours per source, in source order ({}): for \
         each, raw (lightest), curated and sampled (full colour); gridlines every {} h.*\n\n",
        source_key(c),
        step
    ));
    if !plan.sub_datasets.is_empty() {
        md.push_str("Water-filling across sub-datasets (hours):\n\n");
        let rows: Vec<Vec<String>> = plan
            .sub_datasets
            .iter()
            .map(|s| {
                vec![
                    s.source.clone(),
                    s.sub_dataset.clone(),
                    hours(s.supply_hours),
                    hours(s.budget_hours),
                    if s.saturated { "yes" } else { "no" }.into(),
                    thousands(s.sampled_episodes),
                    thousands(s.sampled_frames),
                    hours(s.sampled_hours),
                ]
            })
            .collect();
        md.push_str(&table(
            &[
                "source",
                "sub-dataset",
                "supply h",
                "budget h",
                "saturated",
                "episodes",
                "frames",
                "sampled h",
            ],
            &rows,
            &[2, 3, 5, 6, 7],
        ));
    }
    for w in &plan.warnings {
        md.push_str(&format!("> planner: {w}\n\n"));
    }

    // What the shards hold.
    md.push_str("## What the shards hold\n\n");
    let mut rows: Vec<Vec<String>> = idx
        .sources
        .iter()
        .map(|s| {
            vec![
                s.source.clone(),
                thousands(s.n_shards),
                thousands(s.n_segments),
                thousands(s.n_frames),
                thousands(s.n_windows),
                size(s.bytes),
            ]
        })
        .collect();
    rows.push(vec![
        "**total**".into(),
        thousands(idx.shards.len() as u64),
        thousands(idx.n_segments),
        thousands(idx.n_frames),
        thousands(idx.n_windows),
        size(idx.shard_bytes),
    ]);
    md.push_str(&table(
        &["source", "shards", "segments", "frames", "windows", "bytes"],
        &rows,
        &[1, 2, 3, 4, 5],
    ));
    md.push_str(
        "Selected episodes of the plan (`wamdata stats` of the plan, by source): kept frames \
         per episode on the target-fps grid, in seconds.\n\n",
    );
    let rows: Vec<Vec<String>> = c
        .plan_stats
        .groups
        .iter()
        .chain(std::iter::once(&c.plan_stats.total))
        .map(|g| {
            let l = &g.length.seconds;
            vec![
                g.source.clone().unwrap_or_else(|| "**total**".into()),
                thousands(g.episodes),
                thousands(g.frames.target),
                hours(g.hours.target),
                g.windows
                    .as_ref()
                    .map_or_else(String::new, |w| thousands(w.windows)),
                format!("{:.1}", l.mean),
                format!("{:.1}", l.median),
                format!("{:.1}", l.p95),
                format!("{:.1}", l.min),
                format!("{:.1}", l.max),
            ]
        })
        .collect();
    md.push_str(&table(
        &[
            "source", "episodes", "frames", "hours", "windows", "mean s", "median s", "p95 s",
            "min s", "max s",
        ],
        &rows,
        &[1, 2, 3, 4, 5, 6, 7, 8, 9],
    ));
    let secs: Vec<(usize, f64)> = c
        .inputs
        .plan_records
        .iter()
        .map(|r| {
            (
                c.source_index(&r.source),
                r.frames() as f64 / r.target_fps.max(f64::MIN_POSITIVE),
            )
        })
        .collect();
    let max_s = secs.iter().map(|s| s.1).fold(0.0f64, f64::max);
    let bin = plots::nice_step(max_s, 20.0);
    let n_bins = ((max_s / bin).floor() as usize + 1).max(1);
    let mut counts = vec![vec![0u64; n_bins]; c.sources.len()];
    for (s, x) in &secs {
        if let Some(row) = counts.get_mut(*s) {
            row[((x / bin).floor() as usize).min(n_bins - 1)] += 1;
        }
    }
    plots_out.push(("plots/lengths.png".into(), plots::histograms(&counts)?));
    md.push_str(&format!(
        "![episode lengths](plots/lengths.png)\n\n*Episode length histograms (kept seconds per \
         selected episode), one row per source in source order ({}); {} bins of {} s from 0 s; \
         each row scaled to its largest bin.*\n\n",
        source_key(c),
        n_bins,
        bin
    ));

    // Curation.
    md.push_str("## Curation\n\n");
    md.push_str(
        "The curation report per source (`report.json` of the curated manifest): every input \
         episode is kept, trimmed or dropped; hours at the target fps.\n\n",
    );
    let rep = &c.inputs.report;
    let rows: Vec<Vec<String>> = rep
        .sources
        .iter()
        .chain(std::iter::once(&rep.total))
        .map(|g| {
            vec![
                if g.source == "total" {
                    "**total**".into()
                } else {
                    g.source.clone()
                },
                thousands(g.input_episodes),
                hours(g.input_hours),
                thousands(g.kept),
                thousands(g.trimmed),
                thousands(g.dropped),
                hours(g.kept_hours),
                hours(g.trimmed_hours),
                hours(g.dropped_hours),
                if g.accounting_ok { "yes" } else { "**no**" }.into(),
            ]
        })
        .collect();
    md.push_str(&table(
        &[
            "source",
            "episodes",
            "input h",
            "kept",
            "trimmed",
            "dropped",
            "kept h",
            "trimmed h",
            "dropped h",
            "accounting",
        ],
        &rows,
        &[1, 2, 3, 4, 5, 6, 7, 8],
    ));
    let mut cats: BTreeMap<(&str, &str), Vec<f64>> = BTreeMap::new();
    let mut rows = Vec::new();
    for g in &rep.sources {
        let si = c.source_index(&g.source);
        for (kind, map) in [
            ("removed", &g.removed_by_reason),
            ("dropped", &g.dropped_by_reason),
        ] {
            for (code, r) in map {
                let v = cats
                    .entry((kind, code.as_str()))
                    .or_insert_with(|| vec![0.0; c.sources.len()]);
                if let Some(x) = v.get_mut(si) {
                    *x += r.hours;
                }
                rows.push(vec![
                    g.source.clone(),
                    format!("`{code}`"),
                    kind.to_string(),
                    thousands(r.episodes),
                    thousands(r.frames),
                    hours(r.hours),
                ]);
            }
        }
    }
    if rows.is_empty() {
        md.push_str("Nothing was removed.\n\n");
    } else {
        md.push_str(
            "Removals per reason: `removed` counts ranges cut from trimmed episodes (a frame two \
             rules removed counts under both), `dropped` whole episodes under their drop \
             reason.\n\n",
        );
        md.push_str(&table(
            &["source", "reason", "kind", "episodes", "frames", "hours"],
            &rows,
            &[3, 4, 5],
        ));
        let keys: Vec<String> = cats
            .keys()
            .map(|(k, code)| format!("`{code}` ({k})"))
            .collect();
        let values: Vec<Vec<f64>> = cats.into_values().collect();
        let (png, step) = plots::stacked(&values)?;
        plots_out.push(("plots/removals.png".into(), png));
        md.push_str(&format!(
            "![removal reasons](plots/removals.png)\n\n*Hours removed per reason, left to right: \
             {}; each bar stacked by source ({}); gridlines every {} h.*\n\n",
            keys.join(", "),
            source_key(c),
            step
        ));
    }
    if !rep.unreadable.is_empty() {
        md.push_str(&format!(
            "{} episodes could not be read (`curate.unreadable_input`); the report lists them.\n\n",
            rep.unreadable.len()
        ));
    }

    // Geometry and canvas.
    md.push_str("## Clip geometry and canvas\n\n");
    let g = &idx.geometry;
    md.push_str(&table(
        &["setting", "value"],
        &[
            vec!["frames per clip (T)".into(), g.frames.to_string()],
            vec!["video stride".into(), g.video_stride.to_string()],
            vec![
                "span (frames on the target grid)".into(),
                g.span().to_string(),
            ],
            vec!["window stride".into(), g.window_stride.to_string()],
            vec!["action horizon (H)".into(), g.action_horizon.to_string()],
            vec!["action stride".into(), g.action_stride.to_string()],
            vec![
                "canvas".into(),
                format!(
                    "{}x{}, fit `{}`",
                    idx.canvas.width,
                    idx.canvas.height,
                    serde_json::to_value(idx.canvas.fit)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default()
                ),
            ],
            vec![
                "frame codec".into(),
                format!(
                    "`{}`",
                    serde_json::to_string(&idx.frame_codec).unwrap_or_default()
                ),
            ],
        ],
        &[],
    ));
    md.push_str(
        "A sample is a clip window: window `j` of a stored segment starts at segment frame \
         `j * window_stride`; its frames are every `video_stride`-th frame from there (T of \
         them), its action chunk the next H steps at `action_stride` with the 80-D validity \
         mask, its state the 80-D state at the window start, with the episode's language \
         instruction.\n\n",
    );
    let mut per_layout: BTreeMap<&str, u64> = BTreeMap::new();
    for s in &c.inputs.segments {
        *per_layout.entry(s.layout.as_str()).or_default() += 1;
    }
    let mut rows = Vec::new();
    let mut views = Vec::new();
    for l in &idx.canvas.layouts {
        let mut v = Vec::new();
        for slot in &l.views {
            let role = slot.role.code();
            let ri = match role {
                "head" => 0,
                "left_wrist" => 1,
                "right_wrist" => 2,
                _ => 3,
            };
            v.push((ri, [slot.rect.x, slot.rect.y, slot.rect.w, slot.rect.h]));
            rows.push(vec![
                format!("`{}`", l.name),
                role.to_string(),
                format!("{},{}", slot.rect.x, slot.rect.y),
                format!("{}x{}", slot.rect.w, slot.rect.h),
                thousands(per_layout.get(l.name.as_str()).copied().unwrap_or(0)),
            ]);
        }
        views.push(v);
    }
    md.push_str(&table(
        &["layout", "view", "x,y", "size", "segments"],
        &rows,
        &[4],
    ));
    plots_out.push((
        "plots/canvas.png".into(),
        plots::layouts(idx.canvas.width, idx.canvas.height, &views)?,
    ));
    md.push_str(&format!(
        "![canvas layouts](plots/canvas.png)\n\n*The canvas layouts at half scale, left to \
         right: {}; head view {}, left wrist {}, right wrist {}, a missing view black.*\n\n",
        idx.canvas
            .layouts
            .iter()
            .map(|l| format!("`{}`", l.name))
            .collect::<Vec<_>>()
            .join(", "),
        colour_name(0),
        colour_name(1),
        colour_name(2)
    ));

    // Action space.
    md.push_str("## Unified action space\n\n");
    md.push_str(&format!(
        "Actions and states are {ACTION_DIM}-D vectors with fixed slot semantics \
         (`{ACTION_SPACE_VERSION}`), stored in physical units with a validity mask per frame; \
         unmapped slots are masked and carry no value.\n\n"
    ));
    md.push_str(&table(
        &["slots", "meaning"],
        &[
            vec![
                "0-2".into(),
                "left end-effector position x, y, z (m, the source's base frame)".into(),
            ],
            vec![
                "3-8".into(),
                "left rotation, 6D (first two columns of the rotation matrix, column-major)".into(),
            ],
            vec!["9".into(), "left gripper closure (0 open, 1 closed)".into()],
            vec![
                "10-33".into(),
                "left dexterous hand, 24 native DoF, left-aligned".into(),
            ],
            vec![
                "34-67".into(),
                "right arm, the same layout (single-arm robots fill this block)".into(),
            ],
            vec![
                "68-79".into(),
                "12 reserved channels declared per embodiment".into(),
            ],
        ],
        &[],
    ));
    let sig = &c.episode_stats.signals;
    if sig.slot_fill.is_empty() {
        md.push_str(&format!(
            "Slot fill per embodiment: not computed ({}).\n\n",
            if sig.note.is_empty() {
                "no signal tables"
            } else {
                sig.note.as_str()
            }
        ));
    } else {
        md.push_str(&format!(
            "Slot fill per embodiment (`wamdata stats` of the episode manifest, {} signal tables, \
             {} frames): the slots valid on at least one frame; `partial` lists slots valid on \
             some frames only.\n\n",
            thousands(sig.episodes),
            thousands(sig.frames)
        ));
        let rows: Vec<Vec<String>> = sig
            .slot_fill
            .iter()
            .map(|f| {
                vec![
                    f.embodiment.clone(),
                    thousands(f.episodes),
                    f.action.count.to_string(),
                    f.action.slots.clone(),
                    f.action.parts.join(", "),
                    f.state.count.to_string(),
                    f.state.slots.clone(),
                    [f.action.partial.as_str(), f.state.partial.as_str()]
                        .iter()
                        .filter(|s| !s.is_empty())
                        .copied()
                        .collect::<Vec<_>>()
                        .join(" / "),
                ]
            })
            .collect();
        md.push_str(&table(
            &[
                "embodiment",
                "episodes",
                "action slots",
                "action ranges",
                "action parts",
                "state slots",
                "state ranges",
                "partial (action / state)",
            ],
            &rows,
            &[1, 2, 5],
        ));
    }

    // Normalisation statistics.
    md.push_str("## Normalisation statistics\n\n");
    md.push_str(&format!(
        "Per dataset (source, sub-dataset), from exactly the frames written, per slot over the \
         frames whose mask marks it valid (physical units; population std; quantiles {} up to \
         {} values per slot, a DDSketch of relative accuracy {} beyond). They are stored in \
         `index.json` and in every checkpoint trained on this set.\n\n",
        "exact",
        thousands(idx.stats_config.exact_limit as u64),
        idx.stats_config.relative_accuracy
    ));
    let rows: Vec<Vec<String>> = idx
        .stats
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let sl = |v: &[SlotStats]| ranges(&v.iter().map(|s| s.slot).collect::<Vec<_>>());
            vec![
                i.to_string(),
                d.source.clone(),
                d.sub_dataset.clone(),
                thousands(d.n_frames),
                sl(&d.action),
                sl(&d.state),
            ]
        })
        .collect();
    md.push_str(&table(
        &[
            "#",
            "source",
            "sub-dataset",
            "frames",
            "action slots",
            "state slots",
        ],
        &rows,
        &[0, 3],
    ));
    for (i, d) in idx.stats.iter().enumerate() {
        let si = c.source_index(&d.source);
        md.push_str(&format!("### {} / {}\n\n", d.source, d.sub_dataset));
        if !d.action.is_empty() {
            let dists: Vec<SlotDist> = d
                .action
                .iter()
                .map(|s| SlotDist {
                    min: s.min,
                    q01: s.q01,
                    mean: s.mean,
                    q99: s.q99,
                    max: s.max,
                })
                .collect();
            let (png, (lo, hi), step) = plots::slots(&dists, si)?;
            let name = format!("plots/actions-{i:02}.png");
            plots_out.push((name.clone(), png));
            md.push_str(&format!(
                "![action distributions of {src} / {sub}]({name})\n\n*Action distributions of \
                 {src} / {sub}, one column per valid slot left to right ({slots}): grey line min \
                 to max, {col} box q01 to q99, black tick the mean; y from {lo} to {hi}, \
                 gridlines every {step}, the darker line at 0.*\n\n",
                src = d.source,
                sub = d.sub_dataset,
                slots = ranges(&d.action.iter().map(|s| s.slot).collect::<Vec<_>>()),
                col = colour_name(si),
            ));
        } else {
            md.push_str("No valid action slot (actions fully masked).\n\n");
        }
        for (what, v) in [("action", &d.action), ("state", &d.state)] {
            if v.is_empty() {
                continue;
            }
            md.push_str(&format!(
                "<details><summary>{what} statistics ({} slots)</summary>\n\n",
                v.len()
            ));
            let rows: Vec<Vec<String>> = v
                .iter()
                .map(|s| {
                    vec![
                        s.slot.to_string(),
                        format!("`{}`", s.name),
                        thousands(s.count),
                        num(s.mean),
                        num(s.std),
                        num(s.min),
                        num(s.max),
                        num(s.q01),
                        num(s.q99),
                    ]
                })
                .collect();
            md.push_str(&table(
                &[
                    "slot", "name", "count", "mean", "std", "min", "max", "q01", "q99",
                ],
                &rows,
                &[0, 2, 3, 4, 5, 6, 7, 8],
            ));
            md.push_str("</details>\n\n");
        }
    }

    // Licenses.
    md.push_str("## Licenses\n\n");
    md.push_str(
        "Each source keeps its own terms; the mixture is bound by all of them. The table is an \
         input of `wamdata card` (`--licenses`, docs/card.md); `other` means the terms are the \
         source's own — read them at the link.\n\n",
    );
    let rows: Vec<Vec<String>> = c
        .licenses
        .iter()
        .map(|(s, e, declared)| {
            vec![
                s.clone(),
                e.name.clone(),
                format!("`{}`", e.license),
                if e.url.is_empty() {
                    String::new()
                } else {
                    format!("<{}>", e.url)
                },
                if *declared {
                    e.note.clone()
                } else {
                    format!("**{}**", e.note)
                },
            ]
        })
        .collect();
    md.push_str(&table(
        &["source", "name", "license", "terms", "note"],
        &rows,
        &[],
    ));

    // Provenance.
    md.push_str("## Provenance\n\n");
    md.push_str(&format!(
        "This card: `wamdata card`, wamdata {}. The stages that made the data, from their \
         `wamdata.json`:\n\n",
        env!("CARGO_PKG_VERSION")
    ));
    let rows: Vec<Vec<String>> = c
        .inputs
        .stages
        .iter()
        .map(|(name, s)| {
            vec![
                name.to_string(),
                format!("`wamdata {}`", s.manifest.producer.command),
                s.manifest.producer.version.clone(),
                format!("`{}`", s.dir),
                format!("`{}`", s.manifest_blake3),
            ]
        })
        .collect();
    md.push_str(&table(
        &[
            "stage",
            "command",
            "version",
            "directory",
            "wamdata.json BLAKE3",
        ],
        &rows,
        &[],
    ));
    md.push_str("Inputs of this card (BLAKE3):\n\n");
    let mut rows: Vec<Vec<String>> = c
        .inputs
        .digests
        .iter()
        .map(|(what, file, bytes, b3)| {
            vec![
                what.clone(),
                format!("`{file}`"),
                thousands(*bytes),
                format!("`{b3}`"),
            ]
        })
        .collect();
    rows.push(vec![
        "shard set digest".into(),
        "`index.json` `set_digest`".into(),
        String::new(),
        format!("`{}`", idx.set_digest),
    ]);
    md.push_str(&table(&["input", "file", "bytes", "BLAKE3"], &rows, &[2]));
    for (name, s) in &c.inputs.stages {
        let cfg = serde_json::to_string_pretty(&s.manifest.config).unwrap_or_default();
        md.push_str(&format!(
            "<details><summary>{name}: resolved config</summary>\n\n```json\n{cfg}\n```\n\n</details>\n\n"
        ));
    }
    Ok((md, plots_out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn helpers() {
        assert_eq!(ranges(&[34, 35, 36, 40, 68]), "34-36,40,68");
        assert_eq!(ranges(&[]), "");
        assert_eq!(size_category(999), "n<1K");
        assert_eq!(size_category(479_000_000), "100M<n<1B");
        assert_eq!(hours(6369.4), "6,369");
        assert_eq!(hours(0.0312), "0.031");
        assert_eq!(size(2048), "2.0 KiB");
        assert_eq!(yaml("a \"b\""), "\"a \\\"b\\\"\"");
        let t = table(&["a", "b"], &[vec!["x|y".into(), "1".into()]], &[1]);
        assert_eq!(t, "| a | b |\n|---|---:|\n| x\\|y | 1 |\n\n");
    }
}
