//! Small HDF5 helpers over hdf5-metno (which serialises every call behind one global lock):
//! numeric datasets read as f64 with their shape, bounded before allocation; string attributes
//! written by h5py (variable-length UTF-8 or ASCII).

use std::path::Path;

use hdf5::types::{TypeDescriptor, VarLenAscii, VarLenUnicode};
use wamdata_manifests::reason::Reason;

/// The most values read from one dataset (4 GiB of f64): a bound against a corrupt shape.
pub const MAX_VALUES: usize = 1 << 29;

/// Opens an HDF5 file; a missing file is `ingest.missing_file`, any other failure
/// `ingest.unreadable_table`.
pub fn open(path: &Path) -> Result<hdf5::File, (Reason, String)> {
    if !path.is_file() {
        return Err((Reason::MissingFile, "the HDF5 file does not exist".into()));
    }
    hdf5::File::open(path).map_err(|e| (Reason::UnreadableTable, format!("cannot open: {e}")))
}

/// The dataset at `name`; an absent one is `ingest.missing_field`.
pub fn dataset(file: &hdf5::File, name: &str) -> Result<hdf5::Dataset, (Reason, String)> {
    file.dataset(name)
        .map_err(|_| (Reason::MissingField, "the HDF5 dataset is absent".into()))
}

/// Every dataset under `group`, with its path relative to the file root (`state/end/position`),
/// sorted by path.
pub fn datasets(group: &hdf5::Group) -> Result<Vec<(String, hdf5::Dataset)>, hdf5::Error> {
    let mut out = Vec::new();
    let mut stack = vec![group.clone()];
    while let Some(g) = stack.pop() {
        for d in g.datasets()? {
            out.push((d.name().trim_start_matches('/').to_string(), d));
        }
        stack.extend(g.groups()?);
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// A numeric dataset as f64 values with its shape.
pub fn read_f64(ds: &hdf5::Dataset) -> Result<(Vec<usize>, Vec<f64>), (Reason, String)> {
    let shape = ds.shape();
    let total = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&t| t <= MAX_VALUES)
        .ok_or_else(|| {
            (
                Reason::AbsurdSize,
                format!("shape {shape:?} is beyond the bound of {MAX_VALUES} values"),
            )
        })?;
    let bad = |e: hdf5::Error| (Reason::UnreadableTable, format!("cannot read: {e}"));
    let td = ds.dtype().and_then(|t| t.to_descriptor()).map_err(bad)?;
    let values: Vec<f64> = match td {
        TypeDescriptor::Float(_) => ds.read_raw::<f64>().map_err(bad)?,
        TypeDescriptor::Integer(_) => ds
            .read_raw::<i64>()
            .map_err(bad)?
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        TypeDescriptor::Unsigned(_) => ds
            .read_raw::<u64>()
            .map_err(bad)?
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        TypeDescriptor::Boolean => ds
            .read_raw::<bool>()
            .map_err(bad)?
            .into_iter()
            .map(|v| f64::from(u8::from(v)))
            .collect(),
        other => {
            return Err((
                Reason::UnsupportedType,
                format!("type {other} is not numeric"),
            ));
        }
    };
    if values.len() != total {
        return Err((
            Reason::UnreadableTable,
            format!("{} values read for shape {shape:?}", values.len()),
        ));
    }
    Ok((shape, values))
}

/// An int64 dataset (timestamps, indices).
pub fn read_i64(ds: &hdf5::Dataset) -> Result<(Vec<usize>, Vec<i64>), (Reason, String)> {
    let shape = ds.shape();
    let total: usize = shape.iter().product();
    if total > MAX_VALUES {
        return Err((
            Reason::AbsurdSize,
            format!("shape {shape:?} is beyond the bound"),
        ));
    }
    let td = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(|e| (Reason::UnreadableTable, e.to_string()))?;
    if !matches!(td, TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_)) {
        return Err((
            Reason::SchemaMismatch,
            format!("type {td} is not an integer"),
        ));
    }
    let v = ds
        .read_raw::<i64>()
        .map_err(|e| (Reason::UnreadableTable, format!("cannot read: {e}")))?;
    Ok((shape, v))
}

/// The longest string attribute read, in bytes (a language annotation is a sentence; a bound
/// against a corrupt type).
pub const MAX_ATTR_BYTES: usize = 4096;

/// A string attribute (h5py writes `str` as variable-length UTF-8, `bytes` as fixed-length
/// ASCII, `np.bytes_` arrays as variable-length ASCII); an integer is given as its decimal text.
/// `Ok(None)` when absent or of another type; an error when its bytes are not UTF-8
/// (`ingest.invalid_metadata`) or it is longer than [`MAX_ATTR_BYTES`] (`ingest.absurd_size`),
/// the message naming the attribute and the first bad byte.
pub fn attr_text(loc: &hdf5::Location, name: &str) -> Result<Option<String>, (Reason, String)> {
    use hdf5::types::{FixedAscii, FixedUnicode};
    let Ok(a) = loc.attr(name) else {
        return Ok(None);
    };
    let Ok(td) = a.dtype().and_then(|t| t.to_descriptor()) else {
        return Ok(None);
    };
    let bytes: Vec<u8> = match td {
        TypeDescriptor::VarLenUnicode => match a.read_scalar::<VarLenUnicode>() {
            Ok(s) => s.as_bytes().to_vec(),
            Err(_) => return Ok(None),
        },
        TypeDescriptor::VarLenAscii => match a.read_scalar::<VarLenAscii>() {
            Ok(s) => s.as_bytes().to_vec(),
            Err(_) => return Ok(None),
        },
        TypeDescriptor::FixedAscii(n) | TypeDescriptor::FixedUnicode(n) => {
            if n > MAX_ATTR_BYTES {
                return Err((
                    Reason::AbsurdSize,
                    format!(
                        "attribute '{name}' is a string of {n} bytes, beyond the bound of \
                         {MAX_ATTR_BYTES}"
                    ),
                ));
            }
            let read = if matches!(td, TypeDescriptor::FixedAscii(_)) {
                a.read_scalar::<FixedAscii<MAX_ATTR_BYTES>>()
                    .map(|s| s.as_bytes().to_vec())
            } else {
                a.read_scalar::<FixedUnicode<MAX_ATTR_BYTES>>()
                    .map(|s| s.as_bytes().to_vec())
            };
            match read {
                Ok(b) => b,
                Err(_) => return Ok(None),
            }
        }
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            // a number where a string was expected (`which_llm_description = 2`)
            return Ok(a.read_scalar::<i64>().ok().map(|v| v.to_string()));
        }
        _ => return Ok(None),
    };
    match String::from_utf8(bytes) {
        Ok(s) => Ok(Some(s)),
        Err(e) => {
            let at = e.utf8_error().valid_up_to();
            let byte = e.as_bytes()[at];
            Err((
                Reason::InvalidMetadata,
                format!("attribute '{name}' is not UTF-8 text: byte 0x{byte:02x} at offset {at}"),
            ))
        }
    }
}

/// [`attr_text`] without the error: `None` when absent, of another type or not UTF-8.
pub fn attr_string(loc: &hdf5::Location, name: &str) -> Option<String> {
    attr_text(loc, name).ok().flatten()
}
