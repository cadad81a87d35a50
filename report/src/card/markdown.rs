//! `README.md`: YAML front matter (Hugging Face dataset card metadata), then the sections of
//! docs/card.md — files, the mixture table in the recipe's layout, what the shards hold, the
//! curation report per source, clip geometry and canvas, the unified action space with the slot
//! fill per embodiment, normalisation statistics, licenses and provenance — with the plots and
//! their keys.
//!
//! The text is the minijinja template `templates/README.md.j2`; one small function per section
//! prepares its values (numbers formatted, tables rendered, plots drawn), so the template holds
//! the prose and the layout and nothing is computed in it.

use std::collections::BTreeMap;

use minijinja::{AutoEscape, Environment};
use serde::Serialize;
use wamdata_curate::job::report::{TableStyle, thousands};
use wamdata_manifests::action_space::{ACTION_DIM, ACTION_SPACE_VERSION};
use wamdata_manifests::plan::SourceSummary;
use wamdata_manifests::stats::SlotStats;

use super::plots::{self, SlotDist, colour_name};
use super::{Card, Files};

/// The card's template.
const TEMPLATE: &str = include_str!("../../templates/README.md.j2");

/// A Markdown table (the workspace's formatter, compact style); columns in `right` are
/// right-aligned.
fn table(headers: &[&str], rows: &[Vec<String>], right: &[usize]) -> String {
    wamdata_curate::job::report::table(TableStyle::MarkdownCompact, headers, rows, right)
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

/// The colour key of the sources: `agibot blue, droid orange`.
fn source_key(c: &Card) -> String {
    c.sources
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{s} {}", colour_name(i)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Everything the template shows, one field per section.
#[derive(Serialize)]
struct Readme {
    front: Front,
    title: String,
    description: String,
    source_key: String,
    files: String,
    mixture: Mixture,
    shards: Shards,
    curation: Curation,
    canvas: Canvas,
    action_space: ActionSpace,
    normalisation: Normalisation,
    licenses: String,
    version: &'static str,
    provenance: Provenance,
}

/// `README.md` and the plot files (paths relative to the card).
pub(super) fn build(c: &Card) -> anyhow::Result<(String, Files)> {
    let mut plots: Files = Vec::new();
    let readme = Readme {
        front: front(c),
        title: title(c),
        description: description(c),
        source_key: source_key(c),
        files: files(c),
        mixture: mixture(c, &mut plots)?,
        shards: shards(c, &mut plots)?,
        curation: curation(c, &mut plots)?,
        canvas: canvas(c, &mut plots)?,
        action_space: action_space(c),
        normalisation: normalisation(c, &mut plots)?,
        licenses: licenses(c),
        version: env!("CARGO_PKG_VERSION"),
        provenance: provenance(c),
    };
    Ok((render(&readme)?, plots))
}

/// Renders the template.
fn render(readme: &Readme) -> anyhow::Result<String> {
    let mut env = Environment::new();
    env.set_trim_blocks(true);
    env.set_lstrip_blocks(true);
    env.set_keep_trailing_newline(true);
    env.set_auto_escape_callback(|_| AutoEscape::None);
    env.add_template("README.md", TEMPLATE)?;
    Ok(env.get_template("README.md")?.render(readme)?)
}

/// The YAML front matter's values, quoted.
#[derive(Serialize)]
struct Front {
    pretty_name: String,
    licenses: Vec<String>,
    /// Whether a source's license is `other` (then the front matter links the licenses section).
    other_license: bool,
    tags: Vec<String>,
    size_category: String,
}

fn front(c: &Card) -> Front {
    let mut licenses: Vec<String> = c
        .licenses
        .iter()
        .map(|(_, e, _)| e.license.clone())
        .collect();
    licenses.sort();
    licenses.dedup();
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
    Front {
        pretty_name: yaml(&title(c)),
        other_license: licenses.iter().any(|l| l == "other"),
        licenses: licenses.iter().map(|l| yaml(l)).collect(),
        tags: tags.iter().map(|t| yaml(t)).collect(),
        size_category: yaml(size_category(c.inputs.index.n_windows)),
    }
}

/// The files table.
fn files(c: &Card) -> String {
    let idx = &c.inputs.index;
    let shard_bytes: u64 = idx.shards.iter().map(|s| s.bytes).sum();
    table(
        &["file", "what", "size"],
        &[
            vec![
                "`index.json`".into(),
                "the index: format, clip geometry, canvas layouts, frame codec, normalisation \
                 statistics, shards with BLAKE3"
                    .into(),
                size(c.inputs.files.first().map_or(0, |f| f.bytes)),
            ],
            vec![
                "`index.parquet`".into(),
                format!(
                    "one row per stored segment ({} rows, table `shard_segments/1`)",
                    thousands(idx.segments.rows)
                ),
                size(idx.segments.bytes),
            ],
            vec![
                "`shards/*.bin`".into(),
                format!(
                    "{} shard files, one source each",
                    thousands(idx.shards.len() as u64)
                ),
                size(shard_bytes),
            ],
            vec![
                "`croissant.json`".into(),
                "Croissant 1.0 metadata: every file with its SHA-256, the segment fields".into(),
                String::new(),
            ],
        ],
        &[2],
    )
}

/// The mixture section: the recipe's data table, the share and hour plots, water-filling.
#[derive(Serialize)]
struct Mixture {
    recipe: String,
    seed: String,
    budget: String,
    /// Frames in millions (a mixture of at least a million raw frames) or whole frames.
    in_millions: bool,
    sources: String,
    hours_step: String,
    /// The water-filling table, empty without sub-datasets.
    sub_datasets: String,
    warnings: Vec<String>,
}

fn mixture(c: &Card, plots_out: &mut Files) -> anyhow::Result<Mixture> {
    let plan = &c.inputs.plan;
    // The recipe's unit is millions of frames; a small mixture gets whole frames instead.
    let in_millions = plan.sources.iter().map(|r| r.raw_frames).sum::<u64>() >= 1_000_000;
    let mut frame_pct = vec![0.0; c.sources.len()];
    let mut window_pct = vec![0.0; c.sources.len()];
    let mut hour_rows = vec![[0.0; 3]; c.sources.len()];
    for s in &plan.sources {
        let i = c.source_index(&s.source);
        frame_pct[i] = s.frame_share_pct;
        window_pct[i] = s.window_share_pct;
        hour_rows[i] = [s.raw_hours, s.curated_hours, s.sampled_hours];
    }
    plots_out.push((
        "plots/shares.png".into(),
        plots::shares(&frame_pct, &window_pct)?,
    ));
    let (png, step) = plots::hours(&hour_rows)?;
    plots_out.push(("plots/hours.png".into(), png));
    Ok(Mixture {
        recipe: plan
            .recipe
            .get("name")
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string(),
        seed: plan
            .recipe
            .get("seed")
            .map_or_else(String::new, |v| v.to_string()),
        budget: thousands(plan.total_budget_frames.round() as u64),
        in_millions,
        sources: mixture_sources(plan.sources.as_slice(), in_millions),
        hours_step: step.to_string(),
        sub_datasets: sub_datasets(c),
        warnings: plan.warnings.clone(),
    })
}

/// The recipe's data table, a row per source and a total row.
fn mixture_sources(sources: &[SourceSummary], in_millions: bool) -> String {
    let frames = |f: u64| {
        if in_millions {
            millions(f)
        } else {
            thousands(f)
        }
    };
    let mut rows: Vec<Vec<String>> = sources
        .iter()
        .map(|r| crate::mix::source_row(r, frames, hours))
        .collect();
    let su = |f: fn(&SourceSummary) -> u64| sources.iter().map(f).sum::<u64>();
    let sf = |f: fn(&SourceSummary) -> f64| sources.iter().map(f).sum::<f64>();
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
    let unit = if in_millions { "M" } else { "frames" };
    let (full, curated, sampled) = (
        format!("full {unit}"),
        format!("curated {unit}"),
        format!("sampled {unit}"),
    );
    table(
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
    )
}

/// The water-filling table, empty when the plan has no sub-datasets.
fn sub_datasets(c: &Card) -> String {
    let subs = &c.inputs.plan.sub_datasets;
    if subs.is_empty() {
        return String::new();
    }
    let rows: Vec<Vec<String>> = subs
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
    table(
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
    )
}

/// What the shards hold: per source, the plan's selected episodes, the length histograms.
#[derive(Serialize)]
struct Shards {
    sources: String,
    episodes: String,
    n_bins: usize,
    bin: String,
}

fn shards(c: &Card, plots_out: &mut Files) -> anyhow::Result<Shards> {
    let idx = &c.inputs.index;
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
    let sources = table(
        &["source", "shards", "segments", "frames", "windows", "bytes"],
        &rows,
        &[1, 2, 3, 4, 5],
    );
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
    Ok(Shards {
        sources,
        episodes: selected_episodes(c),
        n_bins,
        bin: bin.to_string(),
    })
}

/// `wamdata stats` of the plan by source: episodes, frames, hours, windows, length statistics.
fn selected_episodes(c: &Card) -> String {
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
    table(
        &[
            "source", "episodes", "frames", "hours", "windows", "mean s", "median s", "p95 s",
            "min s", "max s",
        ],
        &rows,
        &[1, 2, 3, 4, 5, 6, 7, 8, 9],
    )
}

/// The curation section: the report per source, the removals per reason and their plot.
#[derive(Serialize)]
struct Curation {
    sources: String,
    /// The removals table, empty when nothing was removed.
    removals: String,
    removal_keys: String,
    removal_step: String,
    n_unreadable: usize,
}

fn curation(c: &Card, plots_out: &mut Files) -> anyhow::Result<Curation> {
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
    let sources = table(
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
    );
    let mut out = Curation {
        sources,
        removals: String::new(),
        removal_keys: String::new(),
        removal_step: String::new(),
        n_unreadable: rep.unreadable.len(),
    };
    let (rows, cats) = removals(c);
    if !rows.is_empty() {
        out.removals = table(
            &["source", "reason", "kind", "episodes", "frames", "hours"],
            &rows,
            &[3, 4, 5],
        );
        out.removal_keys = cats
            .keys()
            .map(|(k, code)| format!("`{code}` ({k})"))
            .collect::<Vec<_>>()
            .join(", ");
        let values: Vec<Vec<f64>> = cats.into_values().collect();
        let (png, step) = plots::stacked(&values)?;
        plots_out.push(("plots/removals.png".into(), png));
        out.removal_step = step.to_string();
    }
    Ok(out)
}

/// Hours removed per (kind, reason code), one value per source in source order.
type RemovalHours<'a> = BTreeMap<(&'a str, &'a str), Vec<f64>>;

/// The rows of the removals table (a row per source, kind and reason) and the hours per reason.
fn removals(c: &Card) -> (Vec<Vec<String>>, RemovalHours<'_>) {
    let mut cats: RemovalHours<'_> = BTreeMap::new();
    let mut rows = Vec::new();
    for g in &c.inputs.report.sources {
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
    (rows, cats)
}

/// Clip geometry and the canvas layouts with their plot.
#[derive(Serialize)]
struct Canvas {
    settings: String,
    layouts: String,
    layout_names: String,
    /// The colours of the head, left wrist and right wrist views.
    colours: [String; 3],
}

fn canvas(c: &Card, plots_out: &mut Files) -> anyhow::Result<Canvas> {
    let idx = &c.inputs.index;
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
    plots_out.push((
        "plots/canvas.png".into(),
        plots::layouts(idx.canvas.width, idx.canvas.height, &views)?,
    ));
    Ok(Canvas {
        settings: geometry(c),
        layouts: table(&["layout", "view", "x,y", "size", "segments"], &rows, &[4]),
        layout_names: idx
            .canvas
            .layouts
            .iter()
            .map(|l| format!("`{}`", l.name))
            .collect::<Vec<_>>()
            .join(", "),
        colours: [colour_name(0), colour_name(1), colour_name(2)],
    })
}

/// The clip geometry, canvas and frame codec settings.
fn geometry(c: &Card) -> String {
    let idx = &c.inputs.index;
    let g = &idx.geometry;
    let fit = serde_json::to_value(idx.canvas.fit)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default();
    let codec = serde_json::to_string(&idx.frame_codec).unwrap_or_default();
    let row = |k: &str, v: String| vec![k.to_string(), v];
    table(
        &["setting", "value"],
        &[
            row("frames per clip (T)", g.frames.to_string()),
            row("video stride", g.video_stride.to_string()),
            row("span (frames on the target grid)", g.span().to_string()),
            row("window stride", g.window_stride.to_string()),
            row("action horizon (H)", g.action_horizon.to_string()),
            row("action stride", g.action_stride.to_string()),
            row(
                "canvas",
                format!("{}x{}, fit `{fit}`", idx.canvas.width, idx.canvas.height),
            ),
            row("frame codec", format!("`{codec}`")),
        ],
        &[],
    )
}

/// The unified action space: the slot layout and the slot fill per embodiment.
#[derive(Serialize)]
struct ActionSpace {
    dim: usize,
    version: &'static str,
    slots: String,
    /// The slot-fill table, empty when it was not computed (`fill_note` says why).
    fill: String,
    fill_episodes: String,
    fill_frames: String,
    fill_note: String,
}

fn action_space(c: &Card) -> ActionSpace {
    let row = |slots: &str, meaning: &str| vec![slots.to_string(), meaning.to_string()];
    let slots = table(
        &["slots", "meaning"],
        &[
            row(
                "0-2",
                "left end-effector position x, y, z (m, the source's base frame)",
            ),
            row(
                "3-8",
                "left rotation, 6D (first two columns of the rotation matrix, column-major)",
            ),
            row("9", "left gripper closure (0 open, 1 closed)"),
            row("10-33", "left dexterous hand, 24 native DoF, left-aligned"),
            row(
                "34-67",
                "right arm, the same layout (single-arm robots fill this block)",
            ),
            row("68-79", "12 reserved channels declared per embodiment"),
        ],
        &[],
    );
    let sig = &c.episode_stats.signals;
    ActionSpace {
        dim: ACTION_DIM,
        version: ACTION_SPACE_VERSION,
        slots,
        fill: slot_fill(c),
        fill_episodes: thousands(sig.episodes),
        fill_frames: thousands(sig.frames),
        fill_note: if sig.note.is_empty() {
            "no signal tables".into()
        } else {
            sig.note.clone()
        },
    }
}

/// The slot-fill table of the episode manifest, empty when it was not computed.
fn slot_fill(c: &Card) -> String {
    let sig = &c.episode_stats.signals;
    if sig.slot_fill.is_empty() {
        return String::new();
    }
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
    table(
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
    )
}

/// The normalisation statistics: a table of the datasets, then each dataset's plot and tables.
#[derive(Serialize)]
struct Normalisation {
    exact_limit: String,
    relative_accuracy: String,
    datasets: String,
    per_dataset: Vec<DatasetStats>,
}

/// One dataset's action plot and statistics tables.
#[derive(Serialize)]
struct DatasetStats {
    source: String,
    sub_dataset: String,
    /// The action distribution plot, absent when every action slot is masked.
    plot: Option<SlotPlot>,
    tables: Vec<SlotTable>,
}

/// The action distribution plot of a dataset and its caption's values.
#[derive(Serialize)]
struct SlotPlot {
    file: String,
    slots: String,
    colour: String,
    lo: String,
    hi: String,
    step: String,
}

/// The per-slot statistics of a dataset's actions or states.
#[derive(Serialize)]
struct SlotTable {
    what: &'static str,
    n_slots: usize,
    table: String,
}

fn normalisation(c: &Card, plots_out: &mut Files) -> anyhow::Result<Normalisation> {
    let idx = &c.inputs.index;
    let slot_ranges = |v: &[SlotStats]| ranges(&v.iter().map(|s| s.slot).collect::<Vec<_>>());
    let rows: Vec<Vec<String>> = idx
        .stats
        .iter()
        .enumerate()
        .map(|(i, d)| {
            vec![
                i.to_string(),
                d.source.clone(),
                d.sub_dataset.clone(),
                thousands(d.n_frames),
                slot_ranges(&d.action),
                slot_ranges(&d.state),
            ]
        })
        .collect();
    let mut per_dataset = Vec::new();
    for (i, d) in idx.stats.iter().enumerate() {
        let plot = if d.action.is_empty() {
            None
        } else {
            let si = c.source_index(&d.source);
            let (png, file, (lo, hi), step) = action_plot(&d.action, si, i)?;
            plots_out.push((file.clone(), png));
            Some(SlotPlot {
                file,
                slots: slot_ranges(&d.action),
                colour: colour_name(si),
                lo: lo.to_string(),
                hi: hi.to_string(),
                step: step.to_string(),
            })
        };
        let tables = [("action", &d.action), ("state", &d.state)]
            .into_iter()
            .filter(|(_, v)| !v.is_empty())
            .map(|(what, v)| SlotTable {
                what,
                n_slots: v.len(),
                table: slot_stats(v),
            })
            .collect();
        per_dataset.push(DatasetStats {
            source: d.source.clone(),
            sub_dataset: d.sub_dataset.clone(),
            plot,
            tables,
        });
    }
    Ok(Normalisation {
        exact_limit: thousands(idx.stats_config.exact_limit as u64),
        relative_accuracy: idx.stats_config.relative_accuracy.to_string(),
        datasets: table(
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
        ),
        per_dataset,
    })
}

/// The action distribution plot of dataset `i` in colour `si`: the PNG, its path, the y range
/// and the gridline step.
type ActionPlot = (Vec<u8>, String, (f64, f64), f64);

fn action_plot(action: &[SlotStats], si: usize, i: usize) -> anyhow::Result<ActionPlot> {
    let dists: Vec<SlotDist> = action
        .iter()
        .map(|s| SlotDist {
            min: s.min,
            q01: s.q01,
            mean: s.mean,
            q99: s.q99,
            max: s.max,
        })
        .collect();
    let (png, range, step) = plots::slots(&dists, si)?;
    Ok((png, format!("plots/actions-{i:02}.png"), range, step))
}

/// The per-slot statistics table.
fn slot_stats(v: &[SlotStats]) -> String {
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
    table(
        &[
            "slot", "name", "count", "mean", "std", "min", "max", "q01", "q99",
        ],
        &rows,
        &[0, 2, 3, 4, 5, 6, 7, 8],
    )
}

/// The license table.
fn licenses(c: &Card) -> String {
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
    table(&["source", "name", "license", "terms", "note"], &rows, &[])
}

/// Provenance: the stages that made the data, the card's input digests, the resolved configs.
#[derive(Serialize)]
struct Provenance {
    stages: String,
    inputs: String,
    configs: Vec<StageConfig>,
}

/// A stage's resolved config, pretty JSON.
#[derive(Serialize)]
struct StageConfig {
    stage: &'static str,
    config: String,
}

fn provenance(c: &Card) -> Provenance {
    let stages: Vec<Vec<String>> = c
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
    let mut inputs: Vec<Vec<String>> = c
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
    inputs.push(vec![
        "shard set digest".into(),
        "`index.json` `set_digest`".into(),
        String::new(),
        format!("`{}`", c.inputs.index.set_digest),
    ]);
    Provenance {
        stages: table(
            &[
                "stage",
                "command",
                "version",
                "directory",
                "wamdata.json BLAKE3",
            ],
            &stages,
            &[],
        ),
        inputs: table(&["input", "file", "bytes", "BLAKE3"], &inputs, &[2]),
        configs: c
            .inputs
            .stages
            .iter()
            .map(|(name, s)| StageConfig {
                stage: name,
                config: serde_json::to_string_pretty(&s.manifest.config).unwrap_or_default(),
            })
            .collect(),
    }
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
        assert_eq!(t, "| a | b |\n|---|---:|\n| x\\|y | 1 |\n");
    }
    /// A card with every optional part present: two of each list, both plot branches.
    fn sample() -> Readme {
        let t = |h: &str, v: &str| table(&[h], &[vec![v.to_string()]], &[]);
        let s = |x: &str| x.to_string();
        Readme {
            front: Front {
                pretty_name: yaml("mix pretraining mixture (wamdata shard set)"),
                licenses: vec![yaml("cc-by-4.0"), yaml("other")],
                other_license: true,
                tags: vec![yaml("robotics"), yaml("real-robot")],
                size_category: yaml("n<1K"),
            },
            title: s("mix pretraining mixture (wamdata shard set)"),
            description: s("A curated mixture."),
            source_key: s("a blue, b orange"),
            files: t("file", "index.json"),
            mixture: Mixture {
                recipe: s("mix"),
                seed: s("7"),
                budget: s("1,000"),
                in_millions: false,
                sources: t("source", "a"),
                hours_step: s("0.5"),
                sub_datasets: t("sub-dataset", "a/x"),
                warnings: vec![s("source b is short"), s("budget not met")],
            },
            shards: Shards {
                sources: t("shards", "1"),
                episodes: t("episodes", "2"),
                n_bins: 3,
                bin: s("2"),
            },
            curation: Curation {
                sources: t("kept", "4"),
                removals: t("reason", "`signal.idle`"),
                removal_keys: s("`signal.idle` (removed)"),
                removal_step: s("0.01"),
                n_unreadable: 1,
            },
            canvas: Canvas {
                settings: t("setting", "T"),
                layouts: t("layout", "`one`"),
                layout_names: s("`one`"),
                colours: [s("blue"), s("orange"), s("green")],
            },
            action_space: ActionSpace {
                dim: ACTION_DIM,
                version: ACTION_SPACE_VERSION,
                slots: t("slots", "0-2"),
                fill: String::new(),
                fill_episodes: s("0"),
                fill_frames: s("0"),
                fill_note: s("--no-signals"),
            },
            normalisation: Normalisation {
                exact_limit: s("100,000"),
                relative_accuracy: s("0.005"),
                datasets: t("#", "0"),
                per_dataset: vec![
                    DatasetStats {
                        source: s("a"),
                        sub_dataset: s("x"),
                        plot: Some(SlotPlot {
                            file: s("plots/actions-00.png"),
                            slots: s("0-9"),
                            colour: s("blue"),
                            lo: s("-1"),
                            hi: s("1"),
                            step: s("0.5"),
                        }),
                        tables: vec![
                            SlotTable {
                                what: "action",
                                n_slots: 10,
                                table: t("slot", "0"),
                            },
                            SlotTable {
                                what: "state",
                                n_slots: 10,
                                table: t("slot", "0"),
                            },
                        ],
                    },
                    DatasetStats {
                        source: s("b"),
                        sub_dataset: s("y"),
                        plot: None,
                        tables: vec![],
                    },
                ],
            },
            licenses: t("source", "a"),
            version: "0.1.0",
            provenance: Provenance {
                stages: t("stage", "plan"),
                inputs: t("input", "plan"),
                configs: vec![StageConfig {
                    stage: "plan",
                    config: s("{\n  \"seed\": 7\n}"),
                }],
            },
        }
    }

    #[test]
    fn template_with_every_part() {
        insta::assert_snapshot!(render(&sample()).unwrap());
    }

    #[test]
    fn template_without_optional_parts() {
        let mut r = sample();
        r.front.other_license = false;
        r.mixture.sub_datasets.clear();
        r.mixture.warnings.clear();
        r.curation.removals.clear();
        r.curation.n_unreadable = 0;
        r.action_space.fill = table(&["embodiment"], &[vec!["arm".into()]], &[]);
        r.normalisation.per_dataset.clear();
        r.provenance.configs.clear();
        insta::assert_snapshot!(render(&r).unwrap());
    }
}
