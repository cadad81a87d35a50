//! Parquet I/O shared by every manifest table: versioned schemas, deterministic writer settings,
//! projected reads, and column access with errors that name the file, row and column.
//!
//! Every table's Arrow schema carries two metadata keys, `wamdata.table` (the table name) and
//! `wamdata.schema_version`; readers refuse another table or a newer version with a clear message.
//! Files are written with fixed settings (zstd level 3, no statistics-dependent options), so the same
//! rows give the same bytes.

use std::collections::HashMap;
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, Float64Array, Int32Array, Int64Array, ListArray, RecordBatch, StringArray,
    StructArray,
};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{ArrowError, DataType, Field, FieldRef, Fields, Schema, SchemaRef};
use bytes::Bytes;
use parquet::arrow::ArrowWriter;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};

/// Schema metadata key holding the table name.
pub const META_TABLE: &str = "wamdata.table";
/// Schema metadata key holding the table's schema version.
pub const META_VERSION: &str = "wamdata.schema_version";

/// A table's identity: name and schema version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableSpec {
    /// Table name (`episodes`, `curated`, `rejects`).
    pub name: &'static str,
    /// Current schema version written by this build.
    pub version: u32,
}

/// A table file that cannot be written or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {kind}")]
pub struct TableError {
    /// The file (path or URL).
    pub file: String,
    /// What went wrong.
    pub kind: TableErrorKind,
}

/// What went wrong with a table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableErrorKind {
    /// The Parquet layer failed (not Parquet, truncated, corrupt).
    #[error("unreadable Parquet: {0}")]
    Parquet(String),
    /// Arrow failed building or casting a column.
    #[error("arrow: {0}")]
    Arrow(String),
    /// The file has no wamdata table metadata.
    #[error("not a wamdata table (schema metadata '{META_TABLE}' missing)")]
    NotWamdata,
    /// The file is another table.
    #[error("expected a '{expected}' table, found '{found}'")]
    WrongTable {
        /// Expected table name.
        expected: &'static str,
        /// Found table name.
        found: String,
    },
    /// The file was written by a newer (or unknown) schema version.
    #[error(
        "'{table}' schema version {found} is not supported by this build (supports {supported}); upgrade wamdata"
    )]
    UnsupportedVersion {
        /// Table name.
        table: &'static str,
        /// Version found.
        found: String,
        /// Version supported.
        supported: u32,
    },
    /// A required column is absent.
    #[error("column '{0}' is missing")]
    MissingColumn(String),
    /// A column has a type that cannot be cast to the expected one.
    #[error("column '{column}' has type {found}, expected {expected}")]
    ColumnType {
        /// Column.
        column: String,
        /// Expected type.
        expected: String,
        /// Found type.
        found: String,
    },
    /// A null where none is allowed.
    #[error("column '{column}' row {row}: null value where one is required")]
    Null {
        /// Column.
        column: String,
        /// Row.
        row: usize,
    },
    /// A value that does not satisfy the contract.
    #[error("row {row} (episode '{episode}'): {message}")]
    Invalid {
        /// Row.
        row: usize,
        /// Episode id.
        episode: String,
        /// What is wrong.
        message: String,
    },
}

impl TableError {
    pub(crate) fn new(file: &str, kind: TableErrorKind) -> Self {
        TableError {
            file: file.to_string(),
            kind,
        }
    }
}

/// Builds a schema carrying the table's identity metadata.
pub fn versioned_schema(spec: TableSpec, fields: Vec<Field>) -> Schema {
    let mut meta = HashMap::new();
    meta.insert(META_TABLE.to_string(), spec.name.to_string());
    meta.insert(META_VERSION.to_string(), spec.version.to_string());
    Schema::new(fields).with_metadata(meta)
}

fn writer_properties(dictionary: bool) -> WriterProperties {
    WriterProperties::builder()
        .set_dictionary_enabled(dictionary)
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
        .set_statistics_enabled(EnabledStatistics::Chunk)
        .set_max_row_group_row_count(Some(256 * 1024))
        .build()
}

/// Serialises one batch to Parquet bytes with the fixed writer settings. Dictionary encoding is
/// on (manifest tables repeat source, sub-dataset and embodiment names) unless the batch holds
/// float vectors, where it only costs space (measured in CRATES.md: 393 KB vs 229 KB).
pub fn write_parquet(batch: &RecordBatch, file: &str) -> Result<Vec<u8>, TableError> {
    let float_vectors = batch.schema().fields().iter().any(|f| {
        matches!(f.data_type(), DataType::FixedSizeList(item, _) if item.data_type() == &DataType::Float32)
    });
    let pq = |e: parquet::errors::ParquetError| {
        TableError::new(file, TableErrorKind::Parquet(e.to_string()))
    };
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(
        &mut buf,
        batch.schema(),
        Some(writer_properties(!float_vectors)),
    )
    .map_err(pq)?;
    w.write(batch).map_err(pq)?;
    w.close().map_err(pq)?;
    Ok(buf)
}

/// Reads a table, checking its identity, optionally projecting to `columns` (root columns by
/// name; Parquet reads only those column chunks).
pub fn read_parquet(
    bytes: Bytes,
    spec: TableSpec,
    file: &str,
    columns: Option<&[&str]>,
) -> Result<Vec<RecordBatch>, TableError> {
    read_parquet_with_schema(bytes, spec, file, columns).map(|(_, batches)| batches)
}

/// [`read_parquet`], also returning the file's full Arrow schema with its metadata. A panic of the
/// Parquet reader on corrupt input becomes an error naming the file ([`catch_reader_panic`]).
pub fn read_parquet_with_schema(
    bytes: Bytes,
    spec: TableSpec,
    file: &str,
    columns: Option<&[&str]>,
) -> Result<(SchemaRef, Vec<RecordBatch>), TableError> {
    catch_reader_panic(|| read_parquet_unguarded(bytes, spec, file, columns)).unwrap_or_else(
        |what| {
            Err(TableError::new(
                file,
                TableErrorKind::Parquet(format!("corrupt file ({what})")),
            ))
        },
    )
}

/// Runs a Parquet read, turning a panic inside the reader into `Err(message)`. parquet 60.2
/// asserts on some corrupt metadata (a negative column offset in `ColumnChunkMetaData::byte_range`,
/// reached while reading row groups); every reader of untrusted Parquet goes through this so one
/// corrupt file never takes a batch job down.
pub fn catch_reader_panic<T>(read: impl FnOnce() -> T) -> Result<T, ReaderPanic> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).map_err(|panic| ReaderPanic {
        message: panic
            .downcast_ref::<&str>()
            .map(|s| (*s).to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "the Parquet reader panicked".into()),
    })
}

/// A panic inside the Parquet reader, caught by [`catch_reader_panic`]; its message is the
/// panic's (or "the Parquet reader panicked").
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ReaderPanic {
    /// The panic message.
    pub message: String,
}

/// A record that breaks the contract, as the `validate` of each row type finds it: what is
/// wrong, in words naming the field. The table writers and readers add the file, the row and
/// the episode ([`TableErrorKind::Invalid`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct InvalidRecord {
    /// What is wrong.
    pub message: String,
}

impl From<String> for InvalidRecord {
    fn from(message: String) -> InvalidRecord {
        InvalidRecord { message }
    }
}

impl From<&str> for InvalidRecord {
    fn from(message: &str) -> InvalidRecord {
        InvalidRecord {
            message: message.to_string(),
        }
    }
}

fn read_parquet_unguarded(
    bytes: Bytes,
    spec: TableSpec,
    file: &str,
    columns: Option<&[&str]>,
) -> Result<(SchemaRef, Vec<RecordBatch>), TableError> {
    let pq = |e: parquet::errors::ParquetError| {
        TableError::new(file, TableErrorKind::Parquet(e.to_string()))
    };
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes).map_err(pq)?;
    check_identity(builder.schema(), spec, file)?;
    let full_schema = builder.schema().clone();
    let builder = match columns {
        Some(names) => {
            let schema = builder.schema().clone();
            let mut roots = Vec::with_capacity(names.len());
            for name in names {
                let idx = schema.index_of(name).map_err(|_| {
                    TableError::new(file, TableErrorKind::MissingColumn((*name).to_string()))
                })?;
                roots.push(idx);
            }
            let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
            builder.with_projection(mask)
        }
        None => builder,
    };
    let reader = builder.with_batch_size(64 * 1024).build().map_err(pq)?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| TableError::new(file, TableErrorKind::Arrow(e.to_string())))?;
    Ok((full_schema, batches))
}

/// Checks the table identity (`wamdata.table`) and schema version of a file's schema.
pub(crate) fn check_identity(
    schema: &SchemaRef,
    spec: TableSpec,
    file: &str,
) -> Result<(), TableError> {
    let meta = schema.metadata();
    let found = meta
        .get(META_TABLE)
        .ok_or_else(|| TableError::new(file, TableErrorKind::NotWamdata))?;
    if found != spec.name {
        return Err(TableError::new(
            file,
            TableErrorKind::WrongTable {
                expected: spec.name,
                found: found.clone(),
            },
        ));
    }
    let version = meta.get(META_VERSION).cloned().unwrap_or_default();
    match version.parse::<u32>() {
        Ok(v) if v >= 1 && v <= spec.version => Ok(()),
        _ => Err(TableError::new(
            file,
            TableErrorKind::UnsupportedVersion {
                table: spec.name,
                found: version,
                supported: spec.version,
            },
        )),
    }
}

/// The rows of a table in writing order: sorted by episode id, each checked by `validate`, ids
/// unique. Errors name the file, the row (in sorted order) and the episode.
pub(crate) fn sorted_rows<'a, T>(
    records: &'a [T],
    file: &str,
    id: impl Fn(&T) -> &crate::EpisodeId,
    validate: impl Fn(&T) -> Result<(), InvalidRecord>,
) -> Result<Vec<&'a T>, TableError> {
    let mut rows: Vec<&T> = records.iter().collect();
    rows.sort_by(|a, b| id(a).cmp(id(b)));
    for (i, r) in rows.iter().enumerate() {
        let invalid = |message: String| {
            TableError::new(
                file,
                TableErrorKind::Invalid {
                    row: i,
                    episode: id(r).to_string(),
                    message,
                },
            )
        };
        validate(r).map_err(|e| invalid(e.message))?;
        if i > 0 && id(rows[i - 1]) == id(r) {
            return Err(invalid("episode_id appears twice".into()));
        }
    }
    Ok(rows)
}

// ---- building columns ----------------------------------------------------------------------

/// A non-null string column.
pub(crate) fn utf8<'a>(values: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(values))
}

/// A nullable string column.
pub(crate) fn opt_utf8<'a>(values: impl Iterator<Item = Option<&'a str>>) -> ArrayRef {
    Arc::new(values.collect::<StringArray>())
}

/// A non-null Int64 column.
pub(crate) fn int64(values: impl Iterator<Item = i64>) -> ArrayRef {
    Arc::new(Int64Array::from_iter_values(values))
}

/// A nullable Int64 column.
pub(crate) fn opt_int64(values: impl Iterator<Item = Option<i64>>) -> ArrayRef {
    Arc::new(values.collect::<Int64Array>())
}

/// A non-null Int32 column.
pub(crate) fn int32(values: impl Iterator<Item = i32>) -> ArrayRef {
    Arc::new(Int32Array::from_iter_values(values))
}

/// A nullable Int32 column.
pub(crate) fn opt_int32(values: impl Iterator<Item = Option<i32>>) -> ArrayRef {
    Arc::new(values.collect::<Int32Array>())
}

/// A non-null Float64 column.
pub(crate) fn float64(values: impl Iterator<Item = f64>) -> ArrayRef {
    Arc::new(Float64Array::from_iter_values(values))
}

/// A struct array (no nulls) from its children.
pub(crate) fn struct_of(fields: &Fields, columns: Vec<ArrayRef>) -> Result<ArrayRef, ArrowError> {
    StructArray::try_new(fields.clone(), columns, None).map(|a| Arc::new(a) as ArrayRef)
}

/// A list column (no null lists) from per-row lengths and the flattened values.
pub(crate) fn list_of(
    item: &FieldRef,
    lengths: impl Iterator<Item = usize>,
    values: ArrayRef,
) -> Result<ArrayRef, ArrowError> {
    ListArray::try_new(
        item.clone(),
        OffsetBuffer::<i32>::from_lengths(lengths),
        values,
        None,
    )
    .map(|a| Arc::new(a) as ArrayRef)
}

// ---- reading columns -----------------------------------------------------------------------

/// Column access for one batch of one file, casting compatible encodings (LargeUtf8, Utf8View,
/// Int32 → Int64, Float32 → Float64, LargeList) to the types the contract declares, so files
/// rewritten by pyarrow or polars still read.
pub(crate) struct Columns<'a> {
    pub(crate) file: &'a str,
    pub(crate) arrays: Vec<(String, ArrayRef)>,
}

impl<'a> Columns<'a> {
    pub(crate) fn of_batch(batch: &RecordBatch, file: &'a str) -> Self {
        let schema = batch.schema();
        Columns {
            file,
            arrays: schema
                .fields()
                .iter()
                .zip(batch.columns())
                .map(|(f, a)| (f.name().clone(), a.clone()))
                .collect(),
        }
    }

    pub(crate) fn of_struct(s: &StructArray, file: &'a str) -> Self {
        Columns {
            file,
            arrays: s
                .fields()
                .iter()
                .zip(s.columns())
                .map(|(f, a)| (f.name().clone(), a.clone()))
                .collect(),
        }
    }

    fn err(&self, kind: TableErrorKind) -> TableError {
        TableError::new(self.file, kind)
    }

    /// The column cast to `want`; nulls are allowed only if `nullable`.
    pub(crate) fn get(
        &self,
        name: &str,
        want: &DataType,
        nullable: bool,
    ) -> Result<ArrayRef, TableError> {
        let a = self
            .arrays
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, a)| a.clone())
            .ok_or_else(|| self.err(TableErrorKind::MissingColumn(name.to_string())))?;
        let a = if a.data_type() == want {
            a
        } else {
            arrow_cast::cast(&a, want).map_err(|_| {
                self.err(TableErrorKind::ColumnType {
                    column: name.to_string(),
                    expected: want.to_string(),
                    found: a.data_type().to_string(),
                })
            })?
        };
        if !nullable && a.null_count() > 0 {
            let row = (0..a.len()).find(|&i| a.is_null(i)).unwrap_or(0);
            return Err(self.err(TableErrorKind::Null {
                column: name.to_string(),
                row,
            }));
        }
        Ok(a)
    }

    pub(crate) fn utf8(&self, name: &str) -> Result<StringArray, TableError> {
        Ok(downcast::<StringArray>(&self.get(
            name,
            &DataType::Utf8,
            false,
        )?))
    }
    pub(crate) fn opt_utf8(&self, name: &str) -> Result<StringArray, TableError> {
        Ok(downcast::<StringArray>(&self.get(
            name,
            &DataType::Utf8,
            true,
        )?))
    }
    pub(crate) fn int64(&self, name: &str) -> Result<Int64Array, TableError> {
        Ok(downcast::<Int64Array>(&self.get(
            name,
            &DataType::Int64,
            false,
        )?))
    }
    pub(crate) fn opt_int64(&self, name: &str) -> Result<Int64Array, TableError> {
        Ok(downcast::<Int64Array>(&self.get(
            name,
            &DataType::Int64,
            true,
        )?))
    }
    pub(crate) fn int32(&self, name: &str) -> Result<Int32Array, TableError> {
        Ok(downcast::<Int32Array>(&self.get(
            name,
            &DataType::Int32,
            false,
        )?))
    }
    pub(crate) fn opt_int32(&self, name: &str) -> Result<Int32Array, TableError> {
        Ok(downcast::<Int32Array>(&self.get(
            name,
            &DataType::Int32,
            true,
        )?))
    }
    pub(crate) fn float64(&self, name: &str) -> Result<Float64Array, TableError> {
        Ok(downcast::<Float64Array>(&self.get(
            name,
            &DataType::Float64,
            false,
        )?))
    }
    pub(crate) fn list(&self, name: &str, item: &FieldRef) -> Result<ListArray, TableError> {
        Ok(downcast::<ListArray>(&self.get(
            name,
            &DataType::List(item.clone()),
            false,
        )?))
    }
}

/// The array as its concrete type, after a cast has guaranteed that type.
pub(crate) fn downcast<T: Array + Clone + 'static>(a: &ArrayRef) -> T {
    a.as_any()
        .downcast_ref::<T>()
        .cloned()
        .unwrap_or_else(|| unreachable!("cast guarantees the type"))
}

/// The values of a list column's row `row` as a range into its flattened child.
pub(crate) fn list_range(list: &ListArray, row: usize) -> std::ops::Range<usize> {
    let o = list.value_offsets();
    o[row] as usize..o[row + 1] as usize
}

/// The child struct of a list-of-struct column.
pub(crate) fn list_struct(list: &ListArray) -> StructArray {
    list.values()
        .as_any()
        .downcast_ref::<StructArray>()
        .cloned()
        .unwrap_or_else(|| unreachable!("cast to List<Struct> guarantees the child"))
}
