//! The human output of `wamdata stats`: aligned tables with units in the headers and thousands
//! separators; one table per topic, a row per group and a total row.

use wamdata_manifests::action_space::slots;
use wamdata_manifests::stats::SlotStats;

use super::report::{
    GroupBy, GroupStats, InputKind, PlanTotals, ShardSetInfo, SignalGroupStats, SignalStatus,
    StatsReport,
};
use wamdata_curate::job::report::{TableStyle, thousands};

/// An aligned text table (the workspace's one formatter, in its text style).
fn table(headers: &[&str], rows: &[Vec<String>], right: &[usize]) -> String {
    wamdata_curate::job::report::table(TableStyle::Text, headers, rows, right)
}

/// `1234.5` → `1,234.50`.
fn decimal(x: f64, places: usize) -> String {
    let text = format!("{:.*}", places, x.abs());
    let (int, frac) = text.split_once('.').unwrap_or((&text, ""));
    let int = int
        .parse::<u64>()
        .map_or_else(|_| int.to_string(), thousands);
    let sign = if x < 0.0 && text.chars().any(|c| c.is_ascii_digit() && c != '0') {
        "-"
    } else {
        ""
    };
    if frac.is_empty() {
        format!("{sign}{int}")
    } else {
        format!("{sign}{int}.{frac}")
    }
}

/// Hours with three decimals (a tiny sample holds minutes; the recipe thousands of hours).
fn hours(x: f64) -> String {
    decimal(x, 3)
}

fn pct(x: f64) -> String {
    format!("{x:.1}")
}

/// A signal value: four decimals, scientific notation for very large or small magnitudes.
fn value(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

fn fps_list(v: &[f64]) -> String {
    v.iter()
        .map(|f| format!("{f}"))
        .collect::<Vec<_>>()
        .join("/")
}

/// The header cells naming a group under `by`.
fn key_headers(by: GroupBy) -> Vec<&'static str> {
    match by {
        GroupBy::Source => vec!["source"],
        GroupBy::SubDataset => vec!["source", "sub-dataset"],
        GroupBy::Embodiment => vec!["embodiment"],
    }
}

fn key_cells(
    by: GroupBy,
    source: &Option<String>,
    sub: &Option<String>,
    emb: &Option<String>,
) -> Vec<String> {
    let s = |o: &Option<String>| o.clone().unwrap_or_else(|| "total".into());
    match by {
        GroupBy::Source => vec![s(source)],
        GroupBy::SubDataset => vec![s(source), sub.clone().unwrap_or_default()],
        GroupBy::Embodiment => vec![s(emb)],
    }
}

/// Rows of `groups` then the total, through `cells`; the right-aligned columns are those after
/// the key columns.
fn group_table(
    r: &StatsReport,
    headers: &[&str],
    cells: impl Fn(&GroupStats) -> Vec<String>,
) -> String {
    let keys = key_headers(r.by);
    let mut all_headers = keys.clone();
    all_headers.extend_from_slice(headers);
    let mut rows: Vec<Vec<String>> = Vec::new();
    for g in r.groups.iter().chain(std::iter::once(&r.total)) {
        let mut row = key_cells(r.by, &g.source, &g.sub_dataset, &g.embodiment);
        if std::ptr::eq(g, &r.total) {
            row = vec![String::new(); keys.len()];
            row[0] = "total".into();
        }
        row.extend(cells(g));
        rows.push(row);
    }
    // Numbers right-aligned; text columns (resolutions, codecs) left-aligned.
    let numeric = |c: &str| {
        c.chars()
            .all(|ch| ch.is_ascii_digit() || matches!(ch, ',' | '.' | '/' | '-'))
    };
    let right: Vec<usize> = (keys.len()..all_headers.len())
        .filter(|&i| rows.iter().all(|r| numeric(&r[i])))
        .collect();
    table(&all_headers, &rows, &right)
}

/// The whole human report.
pub fn render(r: &StatsReport) -> String {
    let mut out = format!("{} {}\n", r.kind.title(), r.input);
    render_headline(r, &mut out);
    render_group_table(r, &mut out);
    render_lengths(r, &mut out);
    if r.kind == InputKind::Episodes {
        render_media(r, &mut out);
    }
    if r.kind == InputKind::Curated {
        render_removals(r, &mut out);
    }
    if let Some(p) = &r.plan {
        render_plan(p, &mut out);
    }
    if let Some(sh) = &r.shards {
        render_shard_set(r, sh, &mut out);
    }

    render_signals(r, &mut out);
    out
}

/// The headline: the totals of the input kind, and the clip geometry.
fn render_headline(r: &StatsReport, out: &mut String) {
    let t = &r.total;
    out.push_str(&match r.kind {
        InputKind::Episodes => format!(
            "{} episodes, {} frames / {} h at the target rates ({} frames / {} h native)\n",
            thousands(t.episodes),
            thousands(t.frames.target),
            hours(t.hours.target),
            thousands(t.frames.native.unwrap_or(0)),
            hours(t.hours.native.unwrap_or(0.0)),
        ),
        InputKind::Curated => {
            let c = t.curation.as_ref();
            format!(
                "{} episodes ({} kept, {} trimmed, {} dropped), {} of {} frames kept ({} of {} h)\n",
                thousands(t.episodes),
                thousands(c.map_or(0, |c| c.kept)),
                thousands(c.map_or(0, |c| c.trimmed)),
                thousands(c.map_or(0, |c| c.dropped)),
                thousands(c.map_or(0, |c| c.kept_frames)),
                thousands(t.frames.target),
                hours(c.map_or(0.0, |c| c.kept_hours)),
                hours(t.hours.target),
            )
        }
        InputKind::Plan => format!(
            "{} episodes, {} frames / {} h, {} clip windows selected\n",
            thousands(t.episodes),
            thousands(t.frames.target),
            hours(t.hours.target),
            thousands(t.windows.as_ref().map_or(0, |w| w.windows)),
        ),
        InputKind::Shards => {
            let w = t.windows.as_ref();
            let sh = r.shards.as_ref();
            format!(
                "{} segments of {} episodes, {} frames / {} h, {} clip windows in {} shards ({} bytes, {} bytes per frame)\n",
                thousands(w.map_or(0, |w| w.segments)),
                thousands(t.episodes),
                thousands(t.frames.target),
                hours(t.hours.target),
                thousands(w.map_or(0, |w| w.windows)),
                thousands(sh.map_or(0, |s| s.n_shards)),
                thousands(sh.map_or(0, |s| s.shard_bytes)),
                decimal(sh.map_or(0.0, |s| s.bytes_per_frame), 0),
            )
        }
    });
    if let Some(g) = &r.geometry {
        out.push_str(&format!(
            "clip geometry: {} frames at stride {} (span {} frames), window stride {}\n",
            g.frames,
            g.video_stride,
            g.span(),
            g.window_stride
        ));
    }
    out.push('\n');
}

/// The per-group table of the input kind.
fn render_group_table(r: &StatsReport, out: &mut String) {
    match r.kind {
        InputKind::Episodes => out.push_str(&group_table(
            r,
            &[
                "episodes",
                "native frames",
                "native h",
                "native fps",
                "target frames",
                "target h",
                "target fps",
            ],
            |g| {
                vec![
                    thousands(g.episodes),
                    thousands(g.frames.native.unwrap_or(0)),
                    hours(g.hours.native.unwrap_or(0.0)),
                    fps_list(g.fps.native.as_deref().unwrap_or(&[])),
                    thousands(g.frames.target),
                    hours(g.hours.target),
                    fps_list(&g.fps.target),
                ]
            },
        )),
        InputKind::Curated => out.push_str(&group_table(
            r,
            &[
                "episodes",
                "kept",
                "trimmed",
                "dropped",
                "frames",
                "hours",
                "kept frames",
                "kept h",
                "kept %",
                "removed frames",
                "removed h",
                "segments",
                "windows",
                "short segs",
            ],
            |g| {
                let c = g.curation.as_ref();
                let w = g.windows.as_ref();
                vec![
                    thousands(g.episodes),
                    thousands(c.map_or(0, |c| c.kept)),
                    thousands(c.map_or(0, |c| c.trimmed)),
                    thousands(c.map_or(0, |c| c.dropped)),
                    thousands(g.frames.target),
                    hours(g.hours.target),
                    thousands(c.map_or(0, |c| c.kept_frames)),
                    hours(c.map_or(0.0, |c| c.kept_hours)),
                    pct(if g.frames.target == 0 {
                        0.0
                    } else {
                        100.0 * c.map_or(0, |c| c.kept_frames) as f64 / g.frames.target as f64
                    }),
                    thousands(c.map_or(0, |c| c.removed_frames)),
                    hours(c.map_or(0.0, |c| c.removed_hours)),
                    thousands(c.map_or(0, |c| c.segments)),
                    thousands(w.map_or(0, |w| w.windows)),
                    thousands(w.map_or(0, |w| w.short_segments)),
                ]
            },
        )),
        InputKind::Plan => out.push_str(&group_table(
            r,
            &[
                "episodes", "frames", "hours", "fps", "segments", "windows", "frame %", "window %",
            ],
            |g| {
                let w = g.windows.as_ref();
                vec![
                    thousands(g.episodes),
                    thousands(g.frames.target),
                    hours(g.hours.target),
                    fps_list(&g.fps.target),
                    thousands(w.map_or(0, |w| w.segments)),
                    thousands(w.map_or(0, |w| w.windows)),
                    pct(w.map_or(0.0, |w| w.frame_share_pct)),
                    pct(w.map_or(0.0, |w| w.window_share_pct)),
                ]
            },
        )),
        InputKind::Shards => out.push_str(&group_table(
            r,
            &[
                "episodes",
                "segments",
                "frames",
                "hours",
                "windows",
                "window %",
                "frame %",
                "shards",
                "bytes",
                "bytes/frame",
                "image bytes/frame",
            ],
            |g| {
                let w = g.windows.as_ref();
                let st = g.storage.as_ref();
                vec![
                    thousands(g.episodes),
                    thousands(w.map_or(0, |w| w.segments)),
                    thousands(g.frames.target),
                    hours(g.hours.target),
                    thousands(w.map_or(0, |w| w.windows)),
                    pct(w.map_or(0.0, |w| w.window_share_pct)),
                    pct(w.map_or(0.0, |w| w.frame_share_pct)),
                    thousands(st.map_or(0, |s| s.shards)),
                    thousands(st.map_or(0, |s| s.bytes)),
                    decimal(st.map_or(0.0, |s| s.bytes_per_frame), 0),
                    decimal(st.map_or(0.0, |s| s.frame_bytes_per_frame), 0),
                ]
            },
        )),
    }
}

/// The ingest rejects and the episode-length table.
fn render_lengths(r: &StatsReport, out: &mut String) {
    if let Some(rej) = &r.rejects {
        let reasons: Vec<String> = rej
            .by_reason
            .iter()
            .map(|(k, v)| format!("{k} ×{}", thousands(*v)))
            .collect();
        out.push_str(&format!(
            "rejected at ingest (not in the table): {}{}\n",
            thousands(rej.episodes),
            if reasons.is_empty() {
                String::new()
            } else {
                format!(" — {}", reasons.join(", "))
            }
        ));
    }

    out.push_str(&format!(
        "\nepisode length ({}, target-fps grid)\n",
        match r.kind {
            InputKind::Plan => "kept frames per selected episode",
            InputKind::Shards => "stored frames per episode",
            _ => "frames per episode",
        }
    ));
    out.push_str(&group_table(
        r,
        &[
            "mean frames",
            "median",
            "p95",
            "min",
            "max",
            "mean s",
            "median s",
            "p95 s",
        ],
        |g| {
            let (f, s) = (&g.length.frames, &g.length.seconds);
            vec![
                decimal(f.mean, 1),
                decimal(f.median, 1),
                decimal(f.p95, 1),
                decimal(f.min, 0),
                decimal(f.max, 0),
                decimal(s.mean, 2),
                decimal(s.median, 2),
                decimal(s.p95, 2),
            ]
        },
    ));
}

/// Episodes: the camera and language table.
fn render_media(r: &StatsReport, out: &mut String) {
    out.push_str("\ncameras (episodes per role, streams per resolution and codec) and language\n");
    out.push_str(&group_table(
        r,
        &[
            "streams",
            "head",
            "left_wrist",
            "right_wrist",
            "other",
            "resolutions",
            "codecs",
            "unique instr",
            "empty instr",
        ],
        |g| {
            let Some(m) = &g.media else {
                return vec![String::new(); 9];
            };
            let role = |k: &str| thousands(m.cameras.get(k).copied().unwrap_or(0));
            let join = |map: &std::collections::BTreeMap<String, u64>| {
                map.iter()
                    .map(|(k, v)| format!("{k} ×{}", thousands(*v)))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            vec![
                thousands(m.camera_streams),
                role("head"),
                role("left_wrist"),
                role("right_wrist"),
                role("other"),
                join(&m.resolutions),
                join(&m.codecs),
                thousands(m.language.unique),
                thousands(m.language.empty),
            ]
        },
    ));
}

/// Curated: the removals by reason.
fn render_removals(r: &StatsReport, out: &mut String) {
    out.push_str("\nremovals by reason (frames: union of the reason's ranges per episode)\n");
    let keys = key_headers(r.by);
    let mut headers = keys.clone();
    headers.extend_from_slice(&["reason", "kind", "episodes", "ranges", "frames", "hours"]);
    let mut rows = Vec::new();
    for g in r.groups.iter().chain(std::iter::once(&r.total)) {
        let Some(c) = &g.curation else { continue };
        for reason in &c.reasons {
            let mut row = if std::ptr::eq(g, &r.total) {
                let mut k = vec![String::new(); keys.len()];
                k[0] = "total".into();
                k
            } else {
                key_cells(r.by, &g.source, &g.sub_dataset, &g.embodiment)
            };
            row.extend([
                reason.reason.clone(),
                reason.kind.to_string(),
                thousands(reason.episodes),
                thousands(reason.ranges),
                thousands(reason.frames),
                hours(reason.hours),
            ]);
            rows.push(row);
        }
    }
    if rows.is_empty() {
        out.push_str("(none)\n");
    } else {
        let right: Vec<usize> = (keys.len() + 2..headers.len()).collect();
        out.push_str(&table(&headers, &rows, &right));
    }
}

/// Plan: the recipe and its warnings (`plan.json`).
fn render_plan(p: &PlanTotals, out: &mut String) {
    out.push_str(&format!(
        "\nrecipe '{}': total budget {} frames; plan.json: {} episodes, {} frames, {} windows\n",
        p.recipe,
        thousands(p.total_budget_frames.round().max(0.0) as u64),
        thousands(p.sampled_episodes),
        thousands(p.sampled_frames),
        thousands(p.sampled_windows)
    ));
    for w in &p.warnings {
        out.push_str(&format!("warning: {w}\n"));
    }
}

/// The canvas, its layouts (with the segments using each), the frame codec and the digests.
fn render_shard_set(r: &StatsReport, sh: &ShardSetInfo, out: &mut String) {
    let c = &sh.canvas;
    let num = |v: &serde_json::Value| v.as_u64().map_or_else(|| v.to_string(), |n| n.to_string());
    out.push_str(&format!(
        "\ncanvas {}x{} ({}); frame codec {}; {} storage phase(s); index.parquet {} rows; normalisation statistics for {} datasets\n",
        num(&c["width"]),
        num(&c["height"]),
        c["fit"].as_str().unwrap_or(""),
        codec_label(&sh.frame_codec),
        sh.frame_phases,
        thousands(sh.index_rows),
        thousands(sh.stats_datasets),
    ));
    let used = r.total.storage.as_ref().map(|s| &s.layouts);
    let mut rows = Vec::new();
    for l in c["layouts"].as_array().into_iter().flatten() {
        let name = l["name"].as_str().unwrap_or("").to_string();
        let views: Vec<String> = l["views"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|v| {
                let rect = &v["rect"];
                format!(
                    "{} {},{} {}x{}",
                    v["role"].as_str().unwrap_or(""),
                    num(&rect["x"]),
                    num(&rect["y"]),
                    num(&rect["w"]),
                    num(&rect["h"])
                )
            })
            .collect();
        let segs = used.and_then(|u| u.get(&name)).copied().unwrap_or(0);
        rows.push(vec![name, thousands(segs), views.join(" | ")]);
    }
    out.push_str(&table(&["layout", "segments", "views"], &rows, &[1]));
    out.push_str(&format!(
        "set digest {}\norder digest {}\n",
        sh.set_digest, sh.order_digest
    ));
}

/// `{"kind": "h264", "crf": 23, "preset": "veryfast", "gop": 4}` → `h264 crf=23 gop=4 preset=veryfast`.
fn codec_label(v: &serde_json::Value) -> String {
    let Some(m) = v.as_object() else {
        return v.to_string();
    };
    let mut parts = vec![
        m.get("kind")
            .and_then(|k| k.as_str())
            .unwrap_or("")
            .to_string(),
    ];
    for (k, x) in m {
        if k != "kind" {
            parts.push(format!(
                "{k}={}",
                x.as_str().map_or_else(|| x.to_string(), str::to_string)
            ));
        }
    }
    parts.join(" ")
}

fn render_signals(r: &StatsReport, out: &mut String) {
    let s = &r.signals;
    match s.status {
        SignalStatus::NotApplicable => return,
        SignalStatus::Skipped => {
            out.push_str(&format!("\nsignals: {}\n", s.note));
            return;
        }
        SignalStatus::Computed => {}
    }
    out.push_str(&format!(
        "\nslot fill of the 80-D action and state (from {} signal tables, {} frames; partial = valid on some frames only)\n",
        thousands(s.episodes),
        thousands(s.frames)
    ));
    let mut rows: Vec<Vec<String>> = Vec::new();
    for f in &s.slot_fill {
        for (what, fill) in [("action", &f.action), ("state", &f.state)] {
            let first = what == "action";
            rows.push(vec![
                if first {
                    f.embodiment.clone()
                } else {
                    String::new()
                },
                if first {
                    thousands(f.episodes)
                } else {
                    String::new()
                },
                if first {
                    thousands(f.frames)
                } else {
                    String::new()
                },
                what.to_string(),
                fill.count.to_string(),
                or_dash(&fill.slots),
                or_dash(&compact_parts(&fill.parts)),
                or_dash(&fill.partial),
            ]);
        }
    }
    out.push_str(&table(
        &[
            "embodiment",
            "episodes",
            "frames",
            "mask",
            "slots",
            "slot ranges",
            "parts",
            "partial",
        ],
        &rows,
        &[1, 2, 4],
    ));
    for g in &s.stats {
        for (what, stats) in [("action", &g.action), ("state", &g.state)] {
            if stats.is_empty() {
                continue;
            }
            out.push_str(&format!(
                "\n{what} statistics, {} (valid values only)\n",
                group_label(r.by, g)
            ));
            out.push_str(&slot_table(stats));
        }
    }
}

/// `["left.position", "left.rotation", "right.hand 7/24", "reserved 2/12"]` →
/// `left pos+rot6 | right hand 7/24 | reserved 2/12`.
fn compact_parts(parts: &[String]) -> String {
    let mut blocks: Vec<(String, Vec<String>)> = Vec::new();
    for p in parts {
        let (block, rest) = p.split_once('.').unwrap_or((p.as_str(), ""));
        let (block, rest) = match block.split_once(' ') {
            Some((b, count)) => (b, count.to_string()),
            None => (block, rest.to_string()),
        };
        let short = rest
            .replace("position", "pos")
            .replace("rotation", "rot6")
            .replace("gripper", "grip");
        match blocks.last_mut() {
            Some((b, items)) if b == block => items.push(short),
            _ => blocks.push((block.to_string(), vec![short])),
        }
    }
    blocks
        .into_iter()
        .map(|(b, items)| {
            let items: Vec<String> = items.into_iter().filter(|i| !i.is_empty()).collect();
            if items.is_empty() {
                b
            } else {
                format!("{b} {}", items.join("+"))
            }
        })
        .collect::<Vec<_>>()
        .join(" | ")
}

fn or_dash(s: &str) -> String {
    if s.is_empty() { "-".into() } else { s.into() }
}

fn group_label(by: GroupBy, g: &SignalGroupStats) -> String {
    match by {
        GroupBy::Source => format!("source {}", g.source.as_deref().unwrap_or("")),
        GroupBy::SubDataset => format!(
            "source {} / sub-dataset {}",
            g.source.as_deref().unwrap_or(""),
            g.sub_dataset.as_deref().unwrap_or("")
        ),
        GroupBy::Embodiment => format!("embodiment {}", g.embodiment.as_deref().unwrap_or("")),
    }
}

fn slot_table(stats: &[SlotStats]) -> String {
    let table_slots = slots();
    let rows: Vec<Vec<String>> = stats
        .iter()
        .map(|s| {
            vec![
                s.slot.to_string(),
                s.name.clone(),
                table_slots.get(s.slot).map_or("", |t| t.unit).to_string(),
                thousands(s.count),
                value(s.mean),
                value(s.std),
                value(s.min),
                value(s.max),
                value(s.q01),
                value(s.q99),
            ]
        })
        .collect();
    table(
        &[
            "slot", "name", "unit", "count", "mean", "std", "min", "max", "q01", "q99",
        ],
        &rows,
        &[0, 3, 4, 5, 6, 7, 8, 9],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_formats() {
        assert_eq!(decimal(1234.5, 2), "1,234.50");
        assert_eq!(decimal(-0.001, 2), "0.00");
        assert_eq!(decimal(-12.34, 1), "-12.3");
        assert_eq!(decimal(0.0, 0), "0");
        assert_eq!(value(0.5), "0.5000");
        assert_eq!(value(1e-6), "1.000e-6");
        assert_eq!(fps_list(&[15.0, 29.97]), "15/29.97");
        let parts: Vec<String> = [
            "left.position",
            "left.rotation",
            "right.hand 7/24",
            "reserved 2/12",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            compact_parts(&parts),
            "left pos+rot6 | right hand 7/24 | reserved 2/12"
        );
    }
}
