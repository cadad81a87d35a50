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

use wamdata_manifests::artifact::ArtifactKind;
use wamdata_manifests::artifact_io::check_output;
use wamdata_manifests::store::Location;

/// Refuses `--out` when its `wamdata.json` says it holds another stage's artifact (a kind other
/// than `kind`) or cannot be read, unless `force` (`wamdata_manifests::artifact_io`): `curate`
/// and `shard` check before any work, so a refusal costs nothing.
pub(crate) fn refuse_foreign_output(
    out: &str,
    kind: ArtifactKind,
    force: bool,
) -> anyhow::Result<()> {
    Ok(check_output(&Location::parse(out)?, kind, force)?)
}
