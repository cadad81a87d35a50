//! The rejects table (`rejects.parquet`): every input episode that ingest could not read, with a
//! reason code and a message naming the file and field. Together with the episode table it
//! accounts for every input episode.

use std::sync::Arc;

use arrow_array::RecordBatch;
use arrow_schema::{DataType, Field, SchemaRef};
use bytes::Bytes;
use serde::{Deserialize, Serialize};

use crate::id::EpisodeId;
use crate::reason::Reason;
use crate::table::{self, Columns, TableError, TableErrorKind, TableSpec};

/// Identity of the rejects table.
pub const REJECTS_TABLE: TableSpec = TableSpec {
    name: "rejects",
    version: 1,
};

/// The file name of the rejects table inside an episode-manifest directory.
pub const REJECTS_FILE: &str = "rejects.parquet";

/// One rejected input episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RejectRecord {
    /// The id it would have had.
    pub episode_id: EpisodeId,
    /// Source name.
    pub source: String,
    /// Sub-dataset, when known.
    pub sub_dataset: String,
    /// The source's own id.
    pub native_id: String,
    /// Why.
    pub reason: Reason,
    /// The offending file.
    pub file: String,
    /// The offending field (column, HDF5 path, feature), empty if none.
    pub field: String,
    /// Human-readable detail.
    pub message: String,
}

/// The Arrow schema of the rejects table.
pub fn rejects_schema() -> SchemaRef {
    Arc::new(table::versioned_schema(
        REJECTS_TABLE,
        [
            "episode_id",
            "source",
            "sub_dataset",
            "native_id",
            "reason",
            "file",
            "field",
            "message",
        ]
        .into_iter()
        .map(|n| Field::new(n, DataType::Utf8, false))
        .collect(),
    ))
}

/// Serialises the rejects table (sorted by episode id) to Parquet bytes.
pub fn write_rejects(records: &[RejectRecord], file: &str) -> Result<Vec<u8>, TableError> {
    let mut rows: Vec<&RejectRecord> = records.iter().collect();
    rows.sort_by(|a, b| (&a.episode_id, &a.file).cmp(&(&b.episode_id, &b.file)));
    let col = |f: fn(&RejectRecord) -> &str| table::utf8(rows.iter().map(|r| f(r)));
    let batch = RecordBatch::try_new(
        rejects_schema(),
        vec![
            col(|r| r.episode_id.as_str()),
            col(|r| &r.source),
            col(|r| &r.sub_dataset),
            col(|r| &r.native_id),
            col(|r| r.reason.code()),
            col(|r| &r.file),
            col(|r| &r.field),
            col(|r| &r.message),
        ],
    )
    .map_err(|e| TableError::new(file, TableErrorKind::Arrow(e.to_string())))?;
    table::write_parquet(&batch, file)
}

/// Reads a rejects table back.
pub fn read_rejects(bytes: Bytes, file: &str) -> Result<Vec<RejectRecord>, TableError> {
    let mut out = Vec::new();
    for batch in table::read_parquet(bytes, REJECTS_TABLE, file, None)? {
        let c = Columns::of_batch(&batch, file);
        let cols = [
            c.utf8("episode_id")?,
            c.utf8("source")?,
            c.utf8("sub_dataset")?,
            c.utf8("native_id")?,
            c.utf8("reason")?,
            c.utf8("file")?,
            c.utf8("field")?,
            c.utf8("message")?,
        ];
        for row in 0..batch.num_rows() {
            let v = |i: usize| cols[i].value(row).to_string();
            let reason = cols[4].value(row).parse::<Reason>().map_err(|e| {
                TableError::new(
                    file,
                    TableErrorKind::Invalid {
                        row,
                        episode: v(0),
                        message: e.to_string(),
                    },
                )
            })?;
            out.push(RejectRecord {
                episode_id: EpisodeId::from_stored(v(0)),
                source: v(1),
                sub_dataset: v(2),
                native_id: v(3),
                reason,
                file: v(5),
                field: v(6),
                message: v(7),
            });
        }
    }
    Ok(out)
}
