//! `wamdata card` as a library ([`write`]; docs/card.md): read the plan, the shard set, the curation
//! report and the lineage ([`inputs`]), compute the per-source figures with the `wamdata stats`
//! collectors (the plan's selected episodes by source; the episode manifest's slot fill by
//! embodiment), draw the plots ([`plots`]), write `README.md` ([`markdown`]), `croissant.json`
//! ([`croissant`]) and `wamdata.json`. The license table is a documented input ([`licenses`]).
//!
//! Determinism: every figure is a function of the inputs' bytes; tables are in source order (the
//! plan's) or sorted; plots render no text; JSON keys are sorted; nothing records a clock, a
//! host or the output path.

mod croissant;
mod inputs;
mod licenses;
mod markdown;
mod plots;

use std::collections::BTreeMap;
use std::path::Path;

use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactKind, ArtifactManifest};
use wamdata_manifests::artifact_io::{ArtifactWriter, Staging};
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::store::Location;

use serde::Serialize;
use wamdata_manifests::progress::Progress;

use crate::stats::{self as stats_mod, GroupBy, SignalsPolicy, StatsReport};

/// What `wamdata card` prints with `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct CardSummary {
    /// The card directory written.
    pub out: String,
    /// Files written, relative to `out`, sorted.
    pub files: Vec<String>,
    /// Sources described.
    pub sources: Vec<String>,
    /// Clip windows (samples per epoch) of the shard set.
    pub n_windows: u64,
    /// Shard files described.
    pub n_shards: u64,
    /// The shard set's digest.
    pub set_digest: String,
    /// What the card could not fill in (a source without a declared license, signals skipped).
    pub warnings: Vec<String>,
}

/// The inputs of a card write.
#[derive(Debug, Clone, Default)]
pub struct CardRequest<'a> {
    /// The plan directory.
    pub plan: &'a str,
    /// The shard-set directory.
    pub shards: &'a str,
    /// The card directory.
    pub out: &'a str,
    /// A licenses TOML replacing entries of the built-in table.
    pub licenses: Option<&'a Path>,
    /// The curated manifest, when not found through the lineage.
    pub curated: Option<&'a str>,
    /// The episode manifest, when not found through the lineage.
    pub episodes: Option<&'a str>,
    /// The `contentUrl` prefix of croissant.json.
    pub base_url: Option<&'a str>,
}

/// Files to write: path relative to the card, bytes.
type Files = Vec<(String, Vec<u8>)>;

/// The card's Markdown file.
pub const README_FILE: &str = "README.md";
/// The card's Croissant file.
pub const CROISSANT_FILE: &str = "croissant.json";

/// What the writers share: the inputs, the reports computed from them, the license table.
struct Card {
    /// Everything read.
    inputs: inputs::Inputs,
    /// `wamdata stats` of the plan, by source (selected episodes, kept frames, lengths).
    plan_stats: StatsReport,
    /// `wamdata stats` of the episode manifest, by embodiment (slot fill), when it could run.
    episode_stats: StatsReport,
    /// The license per source, in source order, and whether it was declared.
    licenses: Vec<(String, licenses::LicenseEntry, bool)>,
    /// Sources in the plan's order.
    sources: Vec<String>,
    /// The license table in force (for wamdata.json).
    license_table: BTreeMap<String, licenses::LicenseEntry>,
}

impl Card {
    /// The position of `source` in the plan's source order (its colour in the plots).
    fn source_index(&self, source: &str) -> usize {
        self.sources
            .iter()
            .position(|s| s == source)
            .unwrap_or(self.sources.len())
    }
}

/// Writes the dataset card of the shard set `req.shards` (made from the plan `req.plan`) into
/// `req.out` and returns its summary; reading the episode manifest's signal tables reports to
/// `progress`. Every file is written atomically; the same inputs give byte-identical files.
pub fn write(req: &CardRequest<'_>, progress: &dyn Progress) -> anyhow::Result<CardSummary> {
    let license_table = licenses::load(req.licenses)?;
    let inputs = inputs::load(req)?;
    let options = |by, signals| stats_mod::Options {
        by,
        signals,
        geometry: ClipGeometry::default(),
    };
    let plan_stats = stats_mod::collect(
        &inputs.plan_dir,
        &options(GroupBy::Source, SignalsPolicy::Never),
        progress,
    )?;
    let episode_stats = stats_mod::collect(
        &inputs.episodes_dir,
        &options(GroupBy::Embodiment, SignalsPolicy::Auto),
        progress,
    )?;
    let mut sources: Vec<String> = inputs
        .plan
        .sources
        .iter()
        .map(|s| s.source.clone())
        .collect();
    for s in inputs
        .index
        .sources
        .iter()
        .map(|s| &s.source)
        .chain(inputs.report.sources.iter().map(|s| &s.source))
    {
        if !sources.contains(s) {
            sources.push(s.clone());
        }
    }
    let mut warnings = Vec::new();
    let licenses: Vec<(String, licenses::LicenseEntry, bool)> = sources
        .iter()
        .map(|s| {
            let (e, declared) = licenses::of(&license_table, s);
            if !declared {
                warnings.push(format!(
                    "source '{s}' has no declared license; the card says 'other' (give it with --licenses)"
                ));
            }
            (s.clone(), e, declared)
        })
        .collect();
    if !episode_stats.signals.note.is_empty() {
        warnings.push(format!(
            "slot fill not computed: {}",
            episode_stats.signals.note
        ));
    }
    let card = Card {
        inputs,
        plan_stats,
        episode_stats,
        licenses,
        sources,
        license_table,
    };

    let mut files: Files = Vec::new();
    let (readme, plots) = markdown::build(&card)?;
    files.extend(plots);
    let lic: Vec<(String, licenses::LicenseEntry)> = card
        .licenses
        .iter()
        .map(|(s, e, _)| (s.clone(), e.clone()))
        .collect();
    let croissant = croissant::build(
        &card.inputs,
        &markdown::title(&card),
        &markdown::description(&card),
        &lic,
        req.base_url,
    );
    files.push((README_FILE.to_string(), readme.into_bytes()));
    files.push((CROISSANT_FILE.to_string(), croissant));
    files.sort_by(|a, b| a.0.cmp(&b.0));

    let out = Location::parse(req.out)?;
    let mut manifest = ArtifactManifest::new(
        ArtifactKind::Card,
        "card",
        env!("CARGO_PKG_VERSION"),
        serde_json::json!({
            "licenses": card.license_table,
            "base_url": req.base_url,
        }),
    );
    manifest.inputs = card
        .inputs
        .digests
        .iter()
        .map(
            |(_, uri, bytes, blake3)| wamdata_manifests::artifact::InputDigest {
                uri: uri.clone(),
                bytes: *bytes,
                blake3: blake3.clone(),
            },
        )
        .collect();
    // not checked: the card is published at the shard-set root (`--base-url`), where its
    // wamdata.json replaces the set's (the placement issue 27 is about)
    let w = ArtifactWriter::create(&out, manifest, Staging::InPlace, true)?;
    for (path, bytes) in &files {
        w.put(path, bytes.clone())?;
    }
    w.finish([
        ("windows", card.inputs.index.n_windows),
        ("shards", card.inputs.index.shards.len() as u64),
        ("sources", card.sources.len() as u64),
    ])?;
    let mut names: Vec<String> = files.iter().map(|(p, _)| p.clone()).collect();
    names.push(ARTIFACT_FILE.to_string());
    names.sort();
    Ok(CardSummary {
        out: out.uri().to_string(),
        files: names,
        sources: card.sources.clone(),
        n_windows: card.inputs.index.n_windows,
        n_shards: card.inputs.index.shards.len() as u64,
        set_digest: card.inputs.index.set_digest.clone(),
        warnings,
    })
}
