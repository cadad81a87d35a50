//! Everything a card describes, read once: the plan (`plan.json`, `plan.parquet`,
//! `wamdata.json`), the shard set (`index.json`, `index.parquet`, `wamdata.json`, the shard files'
//! SHA-256 for Croissant), the curated manifest's `report.json` and the lineage to the episode
//! manifest. Errors name the file and what is wrong with it.

use std::io::Read;
use std::path::Path;

use anyhow::{Context, bail};
use bytes::Bytes;
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use wamdata_curate::job::report::{CurationReport, REPORT_FORMAT, REPORT_JSON_FILE};
use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactManifest, digest};
use wamdata_manifests::curated::CURATED_FILE;
use wamdata_manifests::episode::EPISODES_FILE;
use wamdata_manifests::plan::{PLAN_FILE, PLAN_SUMMARY_FILE, PlanRecord, PlanSummary, read_plan};
use wamdata_manifests::store::Location;
use wamdata_shards::index::{
    INDEX_JSON, INDEX_PARQUET, SegmentRecord, ShardSetIndex, read_segments,
};

/// A file of the shard set with both digests.
#[derive(Debug, Clone)]
pub(super) struct FileDigest {
    /// Path relative to the shard-set root.
    pub(super) path: String,
    /// Size in bytes.
    pub(super) bytes: u64,
    /// SHA-256, hex (what Croissant's `sha256` holds).
    pub(super) sha256: String,
    /// BLAKE3, hex (what the index records).
    pub(super) blake3: String,
}

/// A read artifact manifest with the directory it describes.
#[derive(Debug, Clone)]
pub(super) struct Stage {
    /// The directory as given or resolved.
    pub(super) dir: String,
    /// Its `wamdata.json`.
    pub(super) manifest: ArtifactManifest,
    /// BLAKE3 of the `wamdata.json` bytes.
    pub(super) manifest_blake3: String,
}

/// Everything the card is made from.
pub(super) struct Inputs {
    /// The plan summary.
    pub(super) plan: PlanSummary,
    /// The selected episodes.
    pub(super) plan_records: Vec<PlanRecord>,
    /// The shard index.
    pub(super) index: ShardSetIndex,
    /// The stored segments.
    pub(super) segments: Vec<SegmentRecord>,
    /// The curation report.
    pub(super) report: CurationReport,
    /// `index.json`, `index.parquet` and every shard file, in index order.
    pub(super) files: Vec<FileDigest>,
    /// Digests of the files read: (what, file, bytes, blake3).
    pub(super) digests: Vec<(String, String, u64, String)>,
    /// The stages' manifests: plan, shards, curated, episodes (those that have one).
    pub(super) stages: Vec<(&'static str, Stage)>,
    /// The episode manifest directory (for the slot fill).
    pub(super) episodes_dir: String,
    /// The plan directory as given.
    pub(super) plan_dir: String,
}

fn read(loc: &Location) -> anyhow::Result<Bytes> {
    loc.read()
        .with_context(|| format!("cannot read {}", loc.uri()))
}

fn read_stage(dir: &Location, given: &str) -> anyhow::Result<Stage> {
    let loc = dir.join(ARTIFACT_FILE)?;
    let bytes = read(&loc)?;
    let manifest = ArtifactManifest::from_json_bytes(&bytes, loc.uri())?;
    Ok(Stage {
        dir: given.to_string(),
        manifest,
        manifest_blake3: digest(&bytes),
    })
}

/// The input of `stage` (in `dir`) that is a directory holding `want`: as recorded, relative to
/// `dir`, or relative to `dir`'s parent (the ways `wamdata shard` follows a lineage).
fn follow(dir: &Location, stage: &Stage, want: &str) -> anyhow::Result<String> {
    let local = dir.as_local().map(Path::to_path_buf);
    for input in &stage.manifest.inputs {
        let uri = input.uri.trim_end_matches('/');
        let uri = uri.strip_suffix(&format!("/{want}")).unwrap_or(uri);
        let mut candidates = vec![uri.to_string()];
        if let Some(local) = &local
            && Path::new(uri).is_relative()
        {
            candidates.push(local.join(uri).display().to_string());
            if let Some(parent) = local.parent() {
                candidates.push(parent.join(uri).display().to_string());
            }
        }
        for c in candidates {
            let Ok(loc) = Location::parse(&c) else {
                continue;
            };
            if loc.join(want).and_then(|l| l.exists()).unwrap_or(false) {
                return Ok(c);
            }
        }
    }
    bail!(
        "{}/{ARTIFACT_FILE}: no input holds {want} (inputs: {})",
        dir.uri(),
        stage
            .manifest
            .inputs
            .iter()
            .map(|i| i.uri.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// SHA-256 and BLAKE3 of a local file, streamed.
fn hash_file(path: &Path) -> anyhow::Result<(u64, String, String)> {
    let mut f =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut sha = Sha256::new();
    let mut b3 = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f
            .read(&mut buf)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if k == 0 {
            break;
        }
        sha.update(&buf[..k]);
        b3.update(&buf[..k]);
        n += k as u64;
    }
    let sha: String = sha.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok((n, sha, b3.finalize().to_hex().to_string()))
}

/// Every file of the set (`index.json`, `index.parquet`, the shards), hashed in parallel; a
/// file whose size or BLAKE3 differs from the index is refused.
fn hash_files(
    shards_local: &Path,
    index: &ShardSetIndex,
    index_bytes: &[u8],
) -> anyhow::Result<Vec<FileDigest>> {
    let mut listed: Vec<(String, u64, String)> = vec![
        (
            INDEX_JSON.to_string(),
            index_bytes.len() as u64,
            digest(index_bytes),
        ),
        (
            INDEX_PARQUET.to_string(),
            index.segments.bytes,
            index.segments.blake3.clone(),
        ),
    ];
    listed.extend(
        index
            .shards
            .iter()
            .map(|s| (s.file.clone(), s.bytes, s.blake3.clone())),
    );
    let files: Vec<FileDigest> = listed
        .par_iter()
        .map(|(path, bytes, blake3)| {
            let full = shards_local.join(path);
            let (n, sha256, b3) = hash_file(&full)?;
            if n != *bytes || b3 != *blake3 {
                bail!(
                    "{}: {n} bytes with BLAKE3 {b3}, the index records {bytes} bytes with {blake3}; run wamdata shard verify",
                    full.display()
                );
            }
            Ok(FileDigest {
                path: path.clone(),
                bytes: n,
                sha256,
                blake3: b3,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(files)
}

/// Refuses a shard set whose `wamdata.json` does not record `plan_digest` (the plan table at
/// `plan_loc`) as its input plan.
fn check_made_from(
    shards_dir: &Location,
    shards_stage: &Stage,
    plan_loc: &Location,
    plan_digest: &str,
) -> anyhow::Result<()> {
    match shards_stage.manifest.inputs.first() {
        Some(i) if i.blake3 == plan_digest => Ok(()),
        Some(i) => bail!(
            "{}/{ARTIFACT_FILE}: the shard set was written from a plan whose {PLAN_FILE} has BLAKE3 {}, not {} ({}); give the plan the shards were made from",
            shards_dir.uri(),
            i.blake3,
            plan_digest,
            plan_loc.uri()
        ),
        None => bail!(
            "{}/{ARTIFACT_FILE}: records no input plan",
            shards_dir.uri()
        ),
    }
}

/// The curated manifest's `report.json` (and its bytes), of the format this build reads.
fn read_report(report_loc: &Location) -> anyhow::Result<(CurationReport, Bytes)> {
    let report_bytes = read(report_loc)?;
    let report: CurationReport = serde_json::from_slice(&report_bytes)
        .with_context(|| format!("{}: not a curation report", report_loc.uri()))?;
    if report.format != REPORT_FORMAT {
        bail!(
            "{}: format '{}' is not {REPORT_FORMAT}",
            report_loc.uri(),
            report.format
        );
    }
    Ok((report, report_bytes))
}

/// Reads the plan, the shard set, the curated report and the lineage.
pub(super) fn load(req: &super::CardRequest<'_>) -> anyhow::Result<Inputs> {
    let plan_dir = Location::parse(req.plan)?;
    let plan_loc = plan_dir.join(PLAN_FILE)?;
    let plan_bytes = read(&plan_loc)?;
    let plan_records = read_plan(plan_bytes.clone(), plan_loc.uri())?;
    let summary_loc = plan_dir.join(PLAN_SUMMARY_FILE)?;
    let summary_bytes = read(&summary_loc)?;
    let plan: PlanSummary = serde_json::from_slice(&summary_bytes)
        .with_context(|| format!("{}: not a plan summary", summary_loc.uri()))?;
    let plan_stage = read_stage(&plan_dir, req.plan)?;

    let shards_dir = Location::parse(req.shards)?;
    let Some(shards_local) = shards_dir.as_local().map(Path::to_path_buf) else {
        bail!(
            "{}: the shard set must be a local directory in this version",
            req.shards
        );
    };
    let index_loc = shards_dir.join(INDEX_JSON)?;
    let index_bytes = read(&index_loc)?;
    let index: ShardSetIndex = serde_json::from_slice(&index_bytes)
        .with_context(|| format!("{}: not a shard-set index", index_loc.uri()))?;
    let seg_loc = shards_dir.join(INDEX_PARQUET)?;
    let seg_bytes = read(&seg_loc)?;
    let segments = read_segments(seg_bytes.clone(), seg_loc.uri())?;
    let shards_stage = read_stage(&shards_dir, req.shards)?;
    // The shards must come from this plan: the shard set records the plan table's digest.
    let plan_digest = digest(&plan_bytes);
    check_made_from(&shards_dir, &shards_stage, &plan_loc, &plan_digest)?;

    // Lineage: curated from the plan, episodes from the shard set (or the curated manifest).
    let curated = match req.curated {
        Some(c) => c.to_string(),
        None => follow(&plan_dir, &plan_stage, CURATED_FILE)
            .context("cannot find the curated manifest (pass --curated)")?,
    };
    let curated_dir = Location::parse(&curated)?;
    let curated_stage = read_stage(&curated_dir, &curated)?;
    let report_loc = curated_dir.join(REPORT_JSON_FILE)?;
    let (report, report_bytes) = read_report(&report_loc)?;
    let episodes = match req.episodes {
        Some(e) => e.to_string(),
        None => follow(&shards_dir, &shards_stage, EPISODES_FILE)
            .or_else(|_| follow(&curated_dir, &curated_stage, EPISODES_FILE))
            .context("cannot find the episode manifest (pass --episodes)")?,
    };
    let episodes_dir = Location::parse(&episodes)?;
    let episodes_stage = read_stage(&episodes_dir, &episodes)?;

    let files = hash_files(&shards_local, &index, &index_bytes)?;

    let digests = vec![
        (
            "plan table".to_string(),
            plan_loc.uri().to_string(),
            plan_bytes.len() as u64,
            plan_digest,
        ),
        (
            "plan summary".to_string(),
            summary_loc.uri().to_string(),
            summary_bytes.len() as u64,
            digest(&summary_bytes),
        ),
        (
            "curation report".to_string(),
            report_loc.uri().to_string(),
            report_bytes.len() as u64,
            digest(&report_bytes),
        ),
        (
            "shard index".to_string(),
            index_loc.uri().to_string(),
            index_bytes.len() as u64,
            digest(&index_bytes),
        ),
        (
            "segment table".to_string(),
            seg_loc.uri().to_string(),
            seg_bytes.len() as u64,
            digest(&seg_bytes),
        ),
    ];
    Ok(Inputs {
        plan,
        plan_records,
        index,
        segments,
        report,
        files,
        digests,
        stages: vec![
            ("episodes", episodes_stage),
            ("curated", curated_stage),
            ("plan", plan_stage),
            ("shards", shards_stage),
        ],
        episodes_dir: episodes,
        plan_dir: req.plan.to_string(),
    })
}
