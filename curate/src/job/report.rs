//! The curation report (`report.json`, `report.md`): per source and per sub-dataset, what went
//! in (episodes, frames and hours at the target fps), what came out (kept, trimmed, dropped),
//! the frames and hours removed per reason, the drops per reason, the episodes whose inputs
//! could not be read, and the accounting invariant, checked per group:
//!
//! - episodes: `input = kept + trimmed + dropped`;
//! - frames: `input = kept + removed from trimmed episodes + frames of dropped episodes`.
//!
//! **Per-reason figures overlap.** A frame that several rules remove counts under each of their
//! reasons (`removed_by_reason`), so those columns can sum to more than `trimmed_frames`; the
//! totals count every frame once. A dropped episode's frames count under its drop reason
//! (`dropped_by_reason`), not under the rules that also fired on it.
//!
//! The report is a pure function of the curated rows (sorted by episode id) and the unreadable
//! messages: the same rows give the same bytes.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use wamdata_manifests::curated::{CuratedRecord, FrameRange, Outcome};

/// The `format` value of `report.json`.
pub const REPORT_FORMAT: &str = "wamdata-curation-report/1";
/// File name of the JSON report.
pub const REPORT_JSON_FILE: &str = "report.json";
/// File name of the Markdown report.
pub(crate) const REPORT_MD_FILE: &str = "report.md";

/// Frames (and their hours at the target fps) of one reason.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReasonFrames {
    /// Episodes concerned.
    pub episodes: u64,
    /// Frames.
    pub frames: u64,
    /// Hours at the target fps.
    pub hours: f64,
}

/// The figures of one group (a sub-dataset, a source, or everything).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GroupReport {
    /// Source name (`total` for the whole run).
    pub source: String,
    /// Sub-dataset (`(all)` for a source's or the run's totals).
    pub sub_dataset: String,
    /// Input episodes.
    pub input_episodes: u64,
    /// Input frames at the target fps.
    pub input_frames: u64,
    /// Input hours at the target fps.
    pub input_hours: f64,
    /// Episodes kept whole.
    pub kept: u64,
    /// Episodes trimmed (some frames removed, one or more segments left).
    pub trimmed: u64,
    /// Episodes dropped.
    pub dropped: u64,
    /// Frames kept (in the segments of kept and trimmed episodes).
    pub kept_frames: u64,
    /// Hours kept.
    pub kept_hours: f64,
    /// Frames removed from trimmed episodes (each frame once).
    pub trimmed_frames: u64,
    /// Hours removed from trimmed episodes.
    pub trimmed_hours: f64,
    /// Frames of dropped episodes.
    pub dropped_frames: u64,
    /// Hours of dropped episodes.
    pub dropped_hours: f64,
    /// Frames removed from trimmed episodes per reason code (overlapping, see the module docs).
    pub removed_by_reason: BTreeMap<String, ReasonFrames>,
    /// Dropped episodes (and their frames) per drop reason code.
    pub dropped_by_reason: BTreeMap<String, ReasonFrames>,
    /// `input = kept + trimmed + dropped` for episodes and frames.
    pub accounting_ok: bool,
    /// Robot episodes whose signal rules ran.
    #[serde(default)]
    pub signal_rules_ran: u64,
    /// Robot episodes whose signal rules were skipped, per why ([`SKIPPED_NO_POSE`]). Human
    /// (egocentric) episodes have no signal rules and count in neither; an episode dropped
    /// before the signal level (undecodable video, invalid language) neither.
    #[serde(default)]
    pub signal_rules_skipped: BTreeMap<String, u64>,
}

/// The key of [`GroupReport::signal_rules_skipped`] for robot episodes whose state maps no
/// end-effector pose.
pub const SKIPPED_NO_POSE: &str = "no end-effector pose in the state";

/// An episode whose signals or cameras could not be read (`curate.unreadable_input`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct UnreadableEpisode {
    /// The episode.
    pub episode_id: String,
    /// Its source.
    pub source: String,
    /// Its sub-dataset.
    pub sub_dataset: String,
    /// What could not be read (file and error).
    pub message: String,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurationReport {
    /// Always [`REPORT_FORMAT`].
    pub format: String,
    /// The whole run.
    pub total: GroupReport,
    /// Per source, sorted by name.
    pub sources: Vec<GroupReport>,
    /// Per (source, sub-dataset), sorted.
    pub sub_datasets: Vec<GroupReport>,
    /// Episodes whose inputs could not be read, sorted by id.
    pub unreadable: Vec<UnreadableEpisode>,
    /// Every group's accounting holds.
    pub accounting_ok: bool,
}

/// Frames covered by `ranges` (each frame once), within `[0, n)`.
fn union_len(ranges: &mut [FrameRange], n: u64) -> u64 {
    ranges.sort();
    let mut total = 0;
    let mut end = 0;
    for r in ranges.iter() {
        let (s, e) = (r.start.max(end), r.end.min(n));
        if e > s {
            total += e - s;
        }
        end = end.max(r.end.min(n));
    }
    total
}

impl GroupReport {
    fn new(source: &str, sub_dataset: &str) -> GroupReport {
        GroupReport {
            source: source.to_string(),
            sub_dataset: sub_dataset.to_string(),
            accounting_ok: true,
            ..GroupReport::default()
        }
    }

    fn add(&mut self, r: &CuratedRecord) {
        let hours = |frames: u64| frames as f64 / r.target_fps.max(f64::MIN_POSITIVE) / 3600.0;
        let n = r.num_frames;
        self.input_episodes += 1;
        self.input_frames += n;
        self.input_hours += hours(n);
        match r.outcome {
            Outcome::Kept | Outcome::Trimmed => {
                if r.outcome == Outcome::Kept {
                    self.kept += 1;
                } else {
                    self.trimmed += 1;
                }
                let kept = r.kept_frames();
                self.kept_frames += kept;
                self.kept_hours += hours(kept);
                let removed = n.saturating_sub(kept);
                self.trimmed_frames += removed;
                self.trimmed_hours += hours(removed);
                let mut by_reason: BTreeMap<&str, Vec<FrameRange>> = BTreeMap::new();
                for m in &r.removed {
                    by_reason.entry(m.reason.code()).or_default().push(m.range);
                }
                for (code, mut ranges) in by_reason {
                    let f = union_len(&mut ranges, n);
                    let e = self.removed_by_reason.entry(code.to_string()).or_default();
                    e.episodes += 1;
                    e.frames += f;
                    e.hours += hours(f);
                }
            }
            Outcome::Dropped => {
                self.dropped += 1;
                self.dropped_frames += n;
                self.dropped_hours += hours(n);
                let code = r.drop_reason.map_or("(none)", |d| d.code());
                let e = self.dropped_by_reason.entry(code.to_string()).or_default();
                e.episodes += 1;
                e.frames += n;
                e.hours += hours(n);
            }
        }
        for e in &r.evidence {
            if e.name == crate::episode::EVIDENCE_SIGNAL_RAN {
                self.signal_rules_ran += 1;
            } else if e.name == crate::episode::EVIDENCE_SIGNAL_SKIPPED_NO_POSE {
                *self
                    .signal_rules_skipped
                    .entry(SKIPPED_NO_POSE.to_string())
                    .or_default() += 1;
            }
        }
        self.accounting_ok = self.input_episodes == self.kept + self.trimmed + self.dropped
            && self.input_frames == self.kept_frames + self.trimmed_frames + self.dropped_frames;
    }
}

impl CurationReport {
    /// The report of `records` (any order; they are grouped in sorted order) and the
    /// unreadable episodes' messages.
    pub(crate) fn build(
        records: &[CuratedRecord],
        unreadable: Vec<UnreadableEpisode>,
    ) -> CurationReport {
        let mut sorted: Vec<&CuratedRecord> = records.iter().collect();
        sorted.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
        let mut total = GroupReport::new("total", "(all)");
        let mut sources: BTreeMap<&str, GroupReport> = BTreeMap::new();
        let mut subs: BTreeMap<(&str, &str), GroupReport> = BTreeMap::new();
        for r in &sorted {
            total.add(r);
            sources
                .entry(&r.source)
                .or_insert_with(|| GroupReport::new(&r.source, "(all)"))
                .add(r);
            subs.entry((&r.source, &r.sub_dataset))
                .or_insert_with(|| GroupReport::new(&r.source, &r.sub_dataset))
                .add(r);
        }
        let sources: Vec<GroupReport> = sources.into_values().collect();
        let sub_datasets: Vec<GroupReport> = subs.into_values().collect();
        let accounting_ok = total.accounting_ok
            && sources.iter().all(|g| g.accounting_ok)
            && sub_datasets.iter().all(|g| g.accounting_ok);
        let mut unreadable = unreadable;
        unreadable.sort_by(|a, b| a.episode_id.cmp(&b.episode_id));
        CurationReport {
            format: REPORT_FORMAT.to_string(),
            total,
            sources,
            sub_datasets,
            unreadable,
            accounting_ok,
        }
    }

    /// `report.json`: pretty, sorted keys, trailing newline.
    pub(crate) fn to_json_bytes(&self) -> Vec<u8> {
        let value = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        let mut out = serde_json::to_vec_pretty(&value).unwrap_or_default();
        out.push(b'\n');
        out
    }

    /// `report.md`: the tables, aligned, with thousands separators.
    pub(crate) fn to_markdown(&self) -> String {
        let mut md = String::from("# Curation report\n\n");
        let t = &self.total;
        md.push_str(&format!(
            "{} input episodes ({} frames, {} h at the target fps): {} kept, {} trimmed, {} dropped; \
             {} frames ({} h) kept.\n\n",
            thousands(t.input_episodes),
            thousands(t.input_frames),
            hours(t.input_hours),
            thousands(t.kept),
            thousands(t.trimmed),
            thousands(t.dropped),
            thousands(t.kept_frames),
            hours(t.kept_hours),
        ));
        md.push_str(&format!(
            "Accounting (inputs = kept + trimmed + dropped, for episodes and frames, every group): {}\n\n",
            if self.accounting_ok { "ok" } else { "FAILED" }
        ));
        md.push_str("## Episodes and frames\n\n");
        md.push_str(&self.outcome_table());
        md.push_str("\n## Frames removed from trimmed episodes, per reason\n\n");
        md.push_str(
            "A frame several rules remove counts under each of them; `trimmed frames` above counts it once.\n\n",
        );
        md.push_str(&reason_table(self.groups(), |g| &g.removed_by_reason));
        md.push_str("\n## Dropped episodes, per reason\n\n");
        md.push_str(&reason_table(self.groups(), |g| &g.dropped_by_reason));
        md.push_str(&self.signal_rules_section());
        md.push_str("\n## Unreadable inputs\n\n");
        if self.unreadable.is_empty() {
            md.push_str("none\n");
        } else {
            let rows: Vec<Vec<String>> = self
                .unreadable
                .iter()
                .map(|u| {
                    vec![
                        u.episode_id.clone(),
                        u.source.clone(),
                        u.sub_dataset.clone(),
                        u.message.replace('|', "\\|").replace('\n', " "),
                    ]
                })
                .collect();
            md.push_str(&table(
                TableStyle::Markdown,
                &["episode", "source", "sub-dataset", "message"],
                &rows,
                &[],
            ));
        }
        md
    }

    /// The `## Signal rules` section: per robot sub-dataset, the episodes whose signal rules ran
    /// and those skipped, with why (empty when the run has no robot episode).
    fn signal_rules_section(&self) -> String {
        let groups: Vec<&GroupReport> = self
            .groups()
            .into_iter()
            .filter(|g| g.signal_rules_ran > 0 || !g.signal_rules_skipped.is_empty())
            .collect();
        if groups.is_empty() {
            return String::new();
        }
        let mut md = String::from("\n## Signal rules\n\n");
        md.push_str(
            "Robot episodes whose signal rules (integrity, idle trimming, the jerk/spike screen, \
             the visual cross-check) ran, and those where they could not run. An episode whose \
             state maps no end-effector pose (slots 0–2 or 34–36) is cleaned at the vision level \
             only: map its pose, or its joints through forward kinematics, to clean its signals.\n\n",
        );
        let rows: Vec<Vec<String>> = groups
            .iter()
            .map(|g| {
                let skipped: u64 = g.signal_rules_skipped.values().sum();
                let why = g
                    .signal_rules_skipped
                    .iter()
                    .map(|(k, v)| format!("{k} ({})", thousands(*v)))
                    .collect::<Vec<_>>()
                    .join("; ");
                vec![
                    g.source.clone(),
                    g.sub_dataset.clone(),
                    thousands(g.signal_rules_ran),
                    thousands(skipped),
                    if why.is_empty() { "-".into() } else { why },
                ]
            })
            .collect();
        md.push_str(&table(
            TableStyle::Markdown,
            &["source", "sub-dataset", "ran", "skipped", "why skipped"],
            &rows,
            &[2, 3],
        ));
        md
    }

    /// The sub-datasets, each source's total after its sub-datasets, then the run's total.
    fn groups(&self) -> Vec<&GroupReport> {
        let mut out = Vec::new();
        for s in &self.sources {
            let subs: Vec<&GroupReport> = self
                .sub_datasets
                .iter()
                .filter(|d| d.source == s.source)
                .collect();
            let single = subs.len() == 1;
            out.extend(subs);
            if !single {
                out.push(s);
            }
        }
        out.push(&self.total);
        out
    }

    /// The outcome table of `report.md`.
    fn outcome_table(&self) -> String {
        let (headers, rows, right) = self.outcome_rows();
        table(TableStyle::Markdown, &headers, &rows, &right)
    }

    /// The outcome table's headers, rows (sub-datasets, each source's total, the run's total)
    /// and right-aligned columns, for a caller that draws its own table (`wamdata curate`).
    pub fn outcome_rows(&self) -> (Vec<&'static str>, Vec<Vec<String>>, Vec<usize>) {
        let rows: Vec<Vec<String>> = self
            .groups()
            .into_iter()
            .map(|g| {
                vec![
                    g.source.clone(),
                    g.sub_dataset.clone(),
                    thousands(g.input_episodes),
                    thousands(g.input_frames),
                    hours(g.input_hours),
                    thousands(g.kept),
                    thousands(g.trimmed),
                    thousands(g.dropped),
                    thousands(g.kept_frames),
                    hours(g.kept_hours),
                    thousands(g.trimmed_frames),
                    thousands(g.dropped_frames),
                    if g.accounting_ok { "ok" } else { "FAILED" }.to_string(),
                ]
            })
            .collect();
        let headers = vec![
            "source",
            "sub-dataset",
            "episodes",
            "frames",
            "hours",
            "kept",
            "trimmed",
            "dropped",
            "kept frames",
            "kept hours",
            "trimmed frames",
            "dropped frames",
            "accounting",
        ];
        (headers, rows, vec![2, 3, 4, 5, 6, 7, 8, 9, 10, 11])
    }
}

fn reason_table(
    groups: Vec<&GroupReport>,
    pick: impl Fn(&GroupReport) -> &BTreeMap<String, ReasonFrames>,
) -> String {
    let mut rows = Vec::new();
    for g in groups {
        for (code, f) in pick(g) {
            rows.push(vec![
                g.source.clone(),
                g.sub_dataset.clone(),
                code.clone(),
                thousands(f.episodes),
                thousands(f.frames),
                hours(f.hours),
            ]);
        }
    }
    if rows.is_empty() {
        return "none\n".into();
    }
    table(
        TableStyle::Markdown,
        &[
            "source",
            "sub-dataset",
            "reason",
            "episodes",
            "frames",
            "hours",
        ],
        &rows,
        &[3, 4, 5],
    )
}

/// Hours with three decimals.
fn hours(h: f64) -> String {
    format!("{h:.3}")
}

/// `1234567` → `1,234,567`.
pub fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::with_capacity(digits.len() + digits.len() / 3);
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// How [`table`] lays out rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableStyle {
    /// Aligned plain text for a terminal: columns two spaces apart, a `─` rule under the
    /// header, the last column unpadded, trailing spaces trimmed (`wamdata stats`, the stages'
    /// summaries).
    Text,
    /// A Markdown table with every column padded to its width (at least 3), as the curation
    /// report prints it.
    Markdown,
    /// A Markdown table with unpadded cells (`|` escaped, a newline as a space), as the dataset
    /// card prints it.
    MarkdownCompact,
}

/// Formats rows as a table in `style`; columns listed in `right` are right-aligned (numbers).
/// Every row has one cell per header. The one table formatter of the workspace: the CLI's
/// summaries, `wamdata stats`, this report and the dataset card all print through it.
pub fn table(style: TableStyle, headers: &[&str], rows: &[Vec<String>], right: &[usize]) -> String {
    debug_assert!(
        rows.iter().all(|r| r.len() == headers.len()),
        "row width ≠ header width"
    );
    let cell = |c: &str| match style {
        TableStyle::MarkdownCompact => c.replace('|', "\\|").replace('\n', " "),
        TableStyle::Text | TableStyle::Markdown => c.to_string(),
    };
    let head: Vec<String> = headers.iter().map(|h| cell(h)).collect();
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| r.iter().map(|c| cell(c)).collect())
        .collect();
    // the least width of a column; the compact Markdown table pads nothing
    let min_width = match style {
        TableStyle::Text => Some(0),
        TableStyle::Markdown => Some(3),
        TableStyle::MarkdownCompact => None,
    };
    let widths: Vec<usize> = (0..head.len())
        .map(|i| {
            min_width.map_or(0, |least| {
                body.iter()
                    .map(|r| r[i].chars().count())
                    .chain(std::iter::once(head[i].chars().count()))
                    .max()
                    .unwrap_or(0)
                    .max(least)
            })
        })
        .collect();
    let mut out = table_line(style, &head, &widths, right);
    out.push_str(&table_rule(style, &widths, right));
    for r in &body {
        out.push_str(&table_line(style, r, &widths, right));
    }
    out
}

/// One line of [`table`]: the cells padded to `widths`.
fn table_line(style: TableStyle, cells: &[String], widths: &[usize], right: &[usize]) -> String {
    let padded: Vec<String> = cells
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let pad = widths
                .get(i)
                .copied()
                .unwrap_or(0)
                .saturating_sub(c.chars().count());
            if right.contains(&i) {
                format!("{}{c}", " ".repeat(pad))
            } else if style == TableStyle::Text && i + 1 == cells.len() {
                c.clone()
            } else {
                format!("{c}{}", " ".repeat(pad))
            }
        })
        .collect();
    match style {
        TableStyle::Text => format!("{}\n", padded.join("  ").trim_end()),
        TableStyle::Markdown | TableStyle::MarkdownCompact => {
            format!("| {} |\n", padded.join(" | "))
        }
    }
}

/// The line under the header of [`table`].
fn table_rule(style: TableStyle, widths: &[usize], right: &[usize]) -> String {
    let rule = |i: usize, w: usize| match style {
        TableStyle::Text => "─".repeat(w),
        TableStyle::Markdown if right.contains(&i) => format!("{}:", "-".repeat(w - 1)),
        TableStyle::Markdown => "-".repeat(w),
        TableStyle::MarkdownCompact if right.contains(&i) => "---:".to_string(),
        TableStyle::MarkdownCompact => "---".to_string(),
    };
    let cells: Vec<String> = widths
        .iter()
        .enumerate()
        .map(|(i, w)| rule(i, *w))
        .collect();
    match style {
        TableStyle::MarkdownCompact => format!("|{}|\n", cells.join("|")),
        TableStyle::Text | TableStyle::Markdown => table_line(style, &cells, widths, right),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_styles() {
        let rows = [
            vec!["a|b".to_string(), "1".into(), "x".into()],
            vec!["long name".into(), "1,234".into(), String::new()],
        ];
        let t = |style| table(style, &["name", "n", "note"], &rows, &[1]);
        assert_eq!(
            t(TableStyle::Text),
            "name           n  note\n─────────  ─────  ────\na|b            1  x\nlong name  1,234\n"
        );
        assert_eq!(
            t(TableStyle::Markdown),
            "| name      |     n | note |\n| --------- | ----: | ---- |\n\
             | a|b       |     1 | x    |\n| long name | 1,234 |      |\n"
        );
        assert_eq!(
            t(TableStyle::MarkdownCompact),
            "| name | n | note |\n|---|---:|---|\n| a\\|b | 1 | x |\n| long name | 1,234 |  |\n"
        );
    }
    use wamdata_manifests::Reason;
    use wamdata_manifests::curated::Removal;
    use wamdata_manifests::episode::SourceType;
    use wamdata_manifests::id::EpisodeId;

    fn row(id: &str, sub: &str, n: u64) -> CuratedRecord {
        CuratedRecord::kept_whole(
            EpisodeId::from_stored(id),
            "robocoin",
            sub,
            "arm",
            SourceType::Real,
            30.0,
            n,
        )
    }

    #[test]
    fn accounting_overlaps_and_tables() {
        let kept = row("robocoin-1", "a", 300);
        let mut trimmed = row("robocoin-2", "a", 300);
        trimmed.outcome = Outcome::Trimmed;
        trimmed.segments = vec![FrameRange {
            start: 100,
            end: 300,
        }];
        for (s, e, reason) in [
            (0, 100, Reason::IdleHead),
            (50, 100, Reason::BlackFrames),
            (60, 70, Reason::BlackFrames),
        ] {
            trimmed.removed.push(Removal {
                range: FrameRange { start: s, end: e },
                reason,
                camera: None,
            });
        }
        let mut dropped = row("robocoin-3", "b", 1_200_000);
        dropped.outcome = Outcome::Dropped;
        dropped.segments.clear();
        dropped.drop_reason = Some(Reason::UnreadableInput);
        let r = CurationReport::build(
            &[dropped.clone(), trimmed, kept],
            vec![UnreadableEpisode {
                episode_id: "robocoin-3".into(),
                source: "robocoin".into(),
                sub_dataset: "b".into(),
                message: "signals/x.parquet: unreadable Parquet".into(),
            }],
        );
        assert!(r.accounting_ok);
        assert_eq!((r.total.kept, r.total.trimmed, r.total.dropped), (1, 1, 1));
        assert_eq!(r.total.trimmed_frames, 100);
        assert_eq!(r.total.removed_by_reason["signal.idle_head"].frames, 100);
        assert_eq!(r.total.removed_by_reason["vision.black_frames"].frames, 50);
        assert_eq!(
            r.total.dropped_by_reason["curate.unreadable_input"].frames,
            1_200_000
        );
        assert_eq!(r.sub_datasets.len(), 2);
        let md = r.to_markdown();
        assert!(md.contains("1,200,600"), "{md}");
        assert!(md.contains("| robocoin | (all)"), "{md}");
        assert!(md.contains("Accounting") && md.contains(": ok"), "{md}");
        // same rows in another order: same bytes
        let again = CurationReport::build(&[row("robocoin-1", "a", 300), dropped], vec![]);
        assert!(again.accounting_ok);
        assert_eq!(thousands(518_500_000), "518,500,000");
    }

    #[test]
    fn signal_rules_that_ran_and_were_skipped_are_counted_per_sub_dataset() {
        let with = |id: &str, sub: &str, name: &str| {
            let mut r = row(id, sub, 300);
            r.evidence.push(wamdata_manifests::curated::Evidence {
                name: name.into(),
                value: 1.0,
            });
            r
        };
        let ran = crate::episode::EVIDENCE_SIGNAL_RAN;
        let skipped = crate::episode::EVIDENCE_SIGNAL_SKIPPED_NO_POSE;
        let r = CurationReport::build(
            &[
                with("robocoin-1", "eef", ran),
                with("robocoin-2", "eef", ran),
                with("robocoin-3", "joints", skipped),
                with("robocoin-4", "joints", skipped),
                with("robocoin-5", "joints", skipped),
                // no signal-level evidence: dropped before it, or a human episode
                row("robocoin-6", "joints", 300),
            ],
            vec![],
        );
        let sub = |name: &str| {
            r.sub_datasets
                .iter()
                .find(|g| g.sub_dataset == name)
                .unwrap()
        };
        assert_eq!(sub("eef").signal_rules_ran, 2);
        assert!(sub("eef").signal_rules_skipped.is_empty());
        assert_eq!(sub("joints").signal_rules_ran, 0);
        assert_eq!(sub("joints").signal_rules_skipped[SKIPPED_NO_POSE], 3);
        assert_eq!(r.total.signal_rules_ran, 2);
        assert_eq!(r.total.signal_rules_skipped[SKIPPED_NO_POSE], 3);
        let md = r.to_markdown();
        assert!(md.contains("## Signal rules"), "{md}");
        let section = &md[md.find("## Signal rules").unwrap()..];
        let line = section
            .lines()
            .find(|l| l.starts_with("| robocoin | joints"))
            .unwrap_or_else(|| panic!("{md}"));
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        assert_eq!(
            cells[1..6],
            [
                "robocoin",
                "joints",
                "0",
                "3",
                "no end-effector pose in the state (3)"
            ],
            "{line}"
        );
        // an older report.json without the fields still reads
        let mut v = serde_json::to_value(&r).unwrap();
        for g in v["sub_datasets"].as_array_mut().unwrap() {
            g.as_object_mut().unwrap().remove("signal_rules_ran");
            g.as_object_mut().unwrap().remove("signal_rules_skipped");
        }
        let back: CurationReport = serde_json::from_value(v).unwrap();
        assert_eq!(back.sub_datasets[0].signal_rules_ran, 0);
        // a run without robot episodes has no section
        let none = CurationReport::build(&[row("robocoin-7", "x", 300)], vec![]);
        assert!(!none.to_markdown().contains("## Signal rules"));
    }
}
