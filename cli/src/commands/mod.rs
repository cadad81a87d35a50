//! One module per subcommand.

pub(crate) mod card;
pub(crate) mod curate;
pub(crate) mod demo;
pub(crate) mod ingest;
pub(crate) mod mix;
pub(crate) mod predict;
pub(crate) mod sample_data;
pub(crate) mod schema;
pub(crate) mod shard;
pub(crate) mod stats;
pub(crate) mod train;

use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactKind, ArtifactManifest};
use wamdata_manifests::store::Location;

/// Refuses `--out` when its `wamdata.json` says it holds another stage's artifact (a kind other
/// than `kind`), unless `force`: `curate`, `mix` and `shard` must not overwrite, say, an episode
/// manifest's `wamdata.json` with their own (issue 28). A directory without one, or holding an
/// artifact of `kind` (a rerun, a resume), is accepted; an unreadable `wamdata.json` is refused
/// too.
pub(crate) fn refuse_foreign_output(
    out: &str,
    kind: ArtifactKind,
    force: bool,
) -> anyhow::Result<()> {
    if force {
        return Ok(());
    }
    let loc = Location::parse(out)?.join(ARTIFACT_FILE)?;
    if !loc.exists()? {
        return Ok(());
    }
    let name = |k: ArtifactKind| {
        serde_json::to_value(k)
            .map(|v| v.to_string())
            .unwrap_or_default()
    };
    let found = ArtifactManifest::from_json_bytes(&loc.read()?, loc.uri())
        .map(|m| m.kind)
        .map_err(|e| anyhow::anyhow!("{e}"));
    match found {
        Ok(k) if k == kind => Ok(()),
        Ok(k) => anyhow::bail!(
            "--out {out} holds another artifact ({}: kind {}, this command writes {}); pass \
             --force to replace it, or choose another directory",
            loc.uri(),
            name(k),
            name(kind)
        ),
        Err(e) => anyhow::bail!(
            "--out {out}: {e}; pass --force to replace what is there, or choose another \
             directory"
        ),
    }
}
