//! Deterministic HDF5 writing: a whole file described as an [`H5Tree`] (typed n-d datasets at
//! slash paths, attributes on the root group and on given groups or datasets), written by
//! [`write_h5`] so that h5py reads it the way it reads its own files.
//!
//! The same tree gives a byte-identical file on every run: object modification times are not
//! recorded (`obj_track_times(false)` on the file creation property list, which covers the root
//! group, and on every group and dataset), the library-version bounds are pinned to
//! `(earliest, v18)` so the on-disk format does not follow the installed library, groups and
//! datasets are created in the order of the tree, and gzip chunk shapes follow a fixed rule.
//! The file is written under a temporary name (`<name>.tmp`) in the target directory and
//! renamed on success; on error the temporary file is removed.
//!
//! HDF5 is not thread-safe. hdf5-metno serialises each call behind one global re-entrant lock;
//! [`write_h5`] holds that lock for the whole of a file, so several threads may call it at once
//! (they then write one file after another).

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use hdf5::file::LibraryVersion;
use hdf5::types::VarLenUnicode;
use hdf5::{Group, H5Type, Location};

use crate::error::{SampleError, SampleErrorKind};

/// One typed n-d array, row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum H5Data {
    /// `float32` values.
    F32(Vec<f32>),
    /// `float64` values.
    F64(Vec<f64>),
    /// `int64` values.
    I64(Vec<i64>),
    /// `uint8` values.
    U8(Vec<u8>),
}

impl H5Data {
    /// How many values it holds.
    pub fn len(&self) -> usize {
        match self {
            H5Data::F32(v) => v.len(),
            H5Data::F64(v) => v.len(),
            H5Data::I64(v) => v.len(),
            H5Data::U8(v) => v.len(),
        }
    }

    /// Whether it holds no value.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The numpy name of its type (`float32`, `float64`, `int64`, `uint8`).
    pub fn dtype_name(&self) -> &'static str {
        match self {
            H5Data::F32(_) => "float32",
            H5Data::F64(_) => "float64",
            H5Data::I64(_) => "int64",
            H5Data::U8(_) => "uint8",
        }
    }

    /// The size of one value in bytes.
    fn elem_size(&self) -> usize {
        match self {
            H5Data::F32(_) => 4,
            H5Data::F64(_) | H5Data::I64(_) => 8,
            H5Data::U8(_) => 1,
        }
    }
}

impl From<Vec<f32>> for H5Data {
    fn from(v: Vec<f32>) -> Self {
        H5Data::F32(v)
    }
}

impl From<Vec<f64>> for H5Data {
    fn from(v: Vec<f64>) -> Self {
        H5Data::F64(v)
    }
}

impl From<Vec<i64>> for H5Data {
    fn from(v: Vec<i64>) -> Self {
        H5Data::I64(v)
    }
}

impl From<Vec<u8>> for H5Data {
    fn from(v: Vec<u8>) -> Self {
        H5Data::U8(v)
    }
}

/// A dataset at a slash path (`state/end/position`; a leading `/` is allowed; the groups on the
/// way are created as needed), holding row-major `data` of `shape`.
///
/// The product of `shape` must equal the data length. A shape with a zero (`[0]`) is a valid
/// empty dataset; an empty shape (`[]`) is a scalar dataset of one value.
#[derive(Debug, Clone, PartialEq)]
pub struct H5Dataset {
    /// Slash path of the dataset inside the file.
    pub path: String,
    /// The dataset's shape, outermost dimension first.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub data: H5Data,
    /// Gzip (deflate) level 0..=9, or `None` for an uncompressed contiguous dataset. A
    /// compressed dataset is chunked along its first dimension: as many rows as fit in 1 MiB
    /// (at least one), the other dimensions whole.
    pub gzip: Option<u8>,
}

/// Attribute values as h5py users see them.
#[derive(Debug, Clone, PartialEq)]
pub enum H5Attr {
    /// A scalar variable-length UTF-8 string (h5py reads a Python `str`).
    Str(String),
    /// A 1-D array of variable-length UTF-8 strings (h5py reads an object ndarray of `str`).
    StrList(Vec<String>),
    /// A scalar boolean, stored as h5py stores numpy `bool_` (an int8 enum FALSE=0, TRUE=1).
    Bool(bool),
    /// A scalar `int64`.
    I64(i64),
    /// A scalar `float64`.
    F64(f64),
}

impl From<&str> for H5Attr {
    fn from(v: &str) -> Self {
        H5Attr::Str(v.to_owned())
    }
}

impl From<String> for H5Attr {
    fn from(v: String) -> Self {
        H5Attr::Str(v)
    }
}

impl From<Vec<String>> for H5Attr {
    fn from(v: Vec<String>) -> Self {
        H5Attr::StrList(v)
    }
}

impl From<&[&str]> for H5Attr {
    fn from(v: &[&str]) -> Self {
        H5Attr::StrList(v.iter().map(|s| (*s).to_owned()).collect())
    }
}

impl From<bool> for H5Attr {
    fn from(v: bool) -> Self {
        H5Attr::Bool(v)
    }
}

impl From<i64> for H5Attr {
    fn from(v: i64) -> Self {
        H5Attr::I64(v)
    }
}

impl From<f64> for H5Attr {
    fn from(v: f64) -> Self {
        H5Attr::F64(v)
    }
}

/// A whole file: datasets, attributes on the root group, attributes on given groups/datasets.
///
/// Objects are created in the order given (groups at the first dataset below them), so the same
/// tree always gives the same bytes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct H5Tree {
    /// The datasets, in creation order.
    pub datasets: Vec<H5Dataset>,
    /// Attributes of the root group: `(name, value)`.
    pub root_attrs: Vec<(String, H5Attr)>,
    /// Attributes of other objects: `(object path, name, value)`. The object is a dataset of the
    /// tree or a group implied by one; `""` or `"/"` is the root group.
    pub object_attrs: Vec<(String, String, H5Attr)>,
}

impl H5Tree {
    /// An empty tree (a file with only a root group).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an uncompressed dataset.
    pub fn dataset(
        &mut self,
        path: impl Into<String>,
        shape: impl Into<Vec<usize>>,
        data: impl Into<H5Data>,
    ) -> &mut Self {
        self.datasets.push(H5Dataset {
            path: path.into(),
            shape: shape.into(),
            data: data.into(),
            gzip: None,
        });
        self
    }

    /// Adds a gzip-compressed (chunked) dataset at `level` (0..=9).
    pub fn dataset_gzip(
        &mut self,
        path: impl Into<String>,
        shape: impl Into<Vec<usize>>,
        data: impl Into<H5Data>,
        level: u8,
    ) -> &mut Self {
        self.datasets.push(H5Dataset {
            path: path.into(),
            shape: shape.into(),
            data: data.into(),
            gzip: Some(level),
        });
        self
    }

    /// Adds an attribute to the root group.
    pub fn attr(&mut self, name: impl Into<String>, value: impl Into<H5Attr>) -> &mut Self {
        self.root_attrs.push((name.into(), value.into()));
        self
    }

    /// Adds an attribute to the group or dataset at `object`.
    pub fn attr_at(
        &mut self,
        object: impl Into<String>,
        name: impl Into<String>,
        value: impl Into<H5Attr>,
    ) -> &mut Self {
        self.object_attrs
            .push((object.into(), name.into(), value.into()));
        self
    }
}

/// Writes `tree` to `path` as an HDF5 file, atomically (a temporary `<name>.tmp` beside it,
/// renamed on success, removed on error) and deterministically (the same tree gives the same
/// bytes). Safe to call from several threads at once.
///
/// # Errors
///
/// [`SampleErrorKind::Invalid`] for a tree that cannot be a file (a shape that does not match
/// its data, an empty or malformed path, a dataset path that is also a group or another
/// dataset, an attribute on a missing object, a repeated attribute, a gzip level over 9 or on a
/// scalar, a NUL in a string); [`SampleErrorKind::Hdf5`] when the library refuses an operation;
/// [`SampleErrorKind::Io`] when the temporary file cannot be renamed.
pub fn write_h5(path: &Path, tree: &H5Tree) -> Result<(), SampleError> {
    let plan = Plan::new(tree).map_err(|kind| SampleError::new(path, kind))?;
    let tmp = tmp_path(path)?;
    let written = hdf5::sync::sync(|| write_file(&tmp, tree, &plan));
    let result = written
        .map_err(|kind| SampleError::new(path, kind))
        .and_then(|()| fs::rename(&tmp, path).map_err(|e| SampleError::new(path, e)));
    if result.is_err() {
        // The temporary file may not exist (the error came before it); nothing to report then.
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// `<dir>/<name>.tmp` for `<dir>/<name>`.
fn tmp_path(path: &Path) -> Result<PathBuf, SampleError> {
    let name = path.file_name().ok_or_else(|| {
        SampleError::new(
            path,
            SampleErrorKind::Invalid("the target path has no file name".into()),
        )
    })?;
    let mut tmp = name.to_os_string();
    tmp.push(".tmp");
    Ok(path.with_file_name(tmp))
}

/// What the tree asks for, checked: the normalised path of every dataset and the groups to
/// create, in creation order.
struct Plan {
    /// Normalised path of each dataset of the tree, in the tree's order.
    datasets: Vec<String>,
    /// Groups to create (normalised paths, never the root), parents before children.
    groups: Vec<String>,
    /// Attributes per object (normalised path, `""` for the root), in the tree's order.
    attrs: BTreeMap<String, Vec<(String, H5Attr)>>,
    /// Objects in creation order, for writing attributes deterministically: `""` first.
    attr_order: Vec<String>,
}

impl Plan {
    fn new(tree: &H5Tree) -> Result<Plan, SampleErrorKind> {
        let mut datasets = Vec::with_capacity(tree.datasets.len());
        let mut dataset_set = BTreeSet::new();
        let mut groups = Vec::new();
        let mut group_set = BTreeSet::new();
        for ds in &tree.datasets {
            let norm = normalise(&ds.path).map_err(|e| {
                SampleErrorKind::Invalid(format!("dataset path {:?}: {e}", ds.path))
            })?;
            if norm.is_empty() {
                return Err(SampleErrorKind::Invalid("a dataset path is empty".into()));
            }
            let expected = ds
                .shape
                .iter()
                .try_fold(1usize, |acc, d| acc.checked_mul(*d));
            if expected != Some(ds.data.len()) {
                return Err(SampleErrorKind::Invalid(format!(
                    "dataset {norm}: shape {:?} holds {} values but the data has {}",
                    ds.shape,
                    expected.map_or_else(|| "too many".to_string(), |n| n.to_string()),
                    ds.data.len()
                )));
            }
            if let Some(level) = ds.gzip {
                if level > 9 {
                    return Err(SampleErrorKind::Invalid(format!(
                        "dataset {norm}: gzip level {level} is over 9"
                    )));
                }
                if ds.shape.is_empty() {
                    return Err(SampleErrorKind::Invalid(format!(
                        "dataset {norm}: a scalar dataset cannot be compressed"
                    )));
                }
            }
            if !dataset_set.insert(norm.clone()) {
                return Err(SampleErrorKind::Invalid(format!(
                    "dataset {norm} is given twice"
                )));
            }
            let mut prefix = String::new();
            let components: Vec<&str> = norm.split('/').collect();
            for comp in &components[..components.len() - 1] {
                if !prefix.is_empty() {
                    prefix.push('/');
                }
                prefix.push_str(comp);
                if group_set.insert(prefix.clone()) {
                    groups.push(prefix.clone());
                }
            }
            datasets.push(norm);
        }
        if let Some(both) = dataset_set.intersection(&group_set).next() {
            return Err(SampleErrorKind::Invalid(format!(
                "{both} is both a dataset and a group (another dataset lies below it)"
            )));
        }

        let mut attrs: BTreeMap<String, Vec<(String, H5Attr)>> = BTreeMap::new();
        let all = tree
            .root_attrs
            .iter()
            .map(|(n, v)| ("", n, v))
            .chain(tree.object_attrs.iter().map(|(o, n, v)| (o.as_str(), n, v)));
        for (object, name, value) in all {
            let norm = normalise(object).map_err(|e| {
                SampleErrorKind::Invalid(format!("attribute object {object:?}: {e}"))
            })?;
            if !norm.is_empty() && !dataset_set.contains(&norm) && !group_set.contains(&norm) {
                return Err(SampleErrorKind::Invalid(format!(
                    "attribute {name:?} is on {norm}, which is no dataset or group of the file"
                )));
            }
            if name.is_empty() {
                return Err(SampleErrorKind::Invalid(format!(
                    "an attribute of /{norm} has an empty name"
                )));
            }
            if name.contains('\0') {
                return Err(SampleErrorKind::Invalid(format!(
                    "attribute {name:?} of /{norm}: the name holds a NUL"
                )));
            }
            let list = attrs.entry(norm.clone()).or_default();
            if list.iter().any(|(n, _)| n == name) {
                return Err(SampleErrorKind::Invalid(format!(
                    "attribute {name:?} of /{norm} is given twice"
                )));
            }
            list.push((name.clone(), value.clone()));
        }
        let attr_order = std::iter::once(String::new())
            .chain(groups.iter().cloned())
            .chain(datasets.iter().cloned())
            .filter(|o| attrs.contains_key(o))
            .collect();
        Ok(Plan {
            datasets,
            groups,
            attrs,
            attr_order,
        })
    }
}

/// `a/b/c` from `a/b/c` or `/a/b/c`; `""` for the root (`""` or `"/"`). Rejects empty, `.` and
/// `..` components and NULs.
fn normalise(path: &str) -> Result<String, PathProblem> {
    let trimmed = path.strip_prefix('/').unwrap_or(path);
    if trimmed.is_empty() {
        return Ok(String::new());
    }
    for comp in trimmed.split('/') {
        match comp {
            "" => return Err(PathProblem::EmptyComponent),
            "." | ".." => return Err(PathProblem::Dots(comp.to_string())),
            c if c.contains('\0') => return Err(PathProblem::Nul),
            _ => {}
        }
    }
    Ok(trimmed.to_owned())
}

/// What is wrong with an object path of the tree ([`normalise`]).
#[derive(Debug, thiserror::Error)]
enum PathProblem {
    /// `a//b` or `a/`.
    #[error("has an empty component (a doubled or trailing '/')")]
    EmptyComponent,
    /// A `.` or `..` component.
    #[error("has a {0:?} component")]
    Dots(String),
    /// A NUL byte.
    #[error("holds a NUL")]
    Nul,
}

/// An attribute the library refuses ([`write_attr`]).
#[derive(Debug, thiserror::Error)]
enum AttrError {
    /// The HDF5 library failed.
    #[error("{0}")]
    Hdf5(#[from] hdf5::Error),
    /// A string HDF5 cannot hold.
    #[error("string {text:?} cannot be stored (it holds a NUL?): {error}")]
    Text {
        /// The string.
        text: String,
        /// Why.
        error: hdf5::types::StringError,
    },
}

/// An hdf5 error with what was being done.
fn h5err(what: impl std::fmt::Display) -> impl FnOnce(hdf5::Error) -> SampleErrorKind {
    move |e| SampleErrorKind::Hdf5(format!("{what}: {e}"))
}

/// Writes the whole file at `tmp`; must run under the hdf5 lock.
fn write_file(tmp: &Path, tree: &H5Tree, plan: &Plan) -> Result<(), SampleErrorKind> {
    let file = hdf5::File::with_options()
        .with_fcpl(|p| p.obj_track_times(false))
        .with_fapl(|p| p.libver_bounds(LibraryVersion::Earliest, LibraryVersion::V18))
        .create(tmp)
        .map_err(h5err("creating the file"))?;
    {
        let root: &Group = &file;
        let mut groups: BTreeMap<&str, Group> = BTreeMap::new();
        for g in &plan.groups {
            let (parent, name) = split_parent(g);
            let parent = if parent.is_empty() {
                root
            } else {
                &groups[parent]
            };
            let group = parent
                .create_group_builder()
                .obj_track_times(false)
                .create_intermediate_group(false)
                .create(name)
                .map_err(h5err(format!("creating group {g}")))?;
            groups.insert(g, group);
        }
        let mut datasets: BTreeMap<&str, hdf5::Dataset> = BTreeMap::new();
        for (ds, norm) in tree.datasets.iter().zip(&plan.datasets) {
            let (parent, name) = split_parent(norm);
            let parent = if parent.is_empty() {
                root
            } else {
                &groups[parent]
            };
            let created = match &ds.data {
                H5Data::F32(v) => write_dataset(parent, name, ds, v),
                H5Data::F64(v) => write_dataset(parent, name, ds, v),
                H5Data::I64(v) => write_dataset(parent, name, ds, v),
                H5Data::U8(v) => write_dataset(parent, name, ds, v),
            }
            .map_err(h5err(format!("writing dataset {norm}")))?;
            datasets.insert(norm, created);
        }
        for object in &plan.attr_order {
            let loc: &Location = if object.is_empty() {
                root
            } else if let Some(g) = groups.get(object.as_str()) {
                g
            } else {
                &datasets[object.as_str()]
            };
            for (name, value) in &plan.attrs[object] {
                write_attr(loc, name, value).map_err(|e| {
                    SampleErrorKind::Hdf5(format!("attribute {name:?} of /{object}: {e}"))
                })?;
            }
        }
    }
    file.close().map_err(h5err("closing the file"))
}

/// `("a/b", "c")` from `a/b/c`, `("", "c")` from `c`.
fn split_parent(path: &str) -> (&str, &str) {
    path.rsplit_once('/').unwrap_or(("", path))
}

/// Creates one dataset and writes its values.
fn write_dataset<T: H5Type>(
    parent: &Group,
    name: &str,
    ds: &H5Dataset,
    values: &[T],
) -> hdf5::Result<hdf5::Dataset> {
    let builder = parent
        .new_dataset::<T>()
        .obj_track_times(false)
        .create_intermediate_group(false);
    let builder = match ds.gzip {
        Some(level) => builder
            .chunk(gzip_chunk(&ds.shape, ds.data.elem_size()))
            .deflate(level),
        None => builder.no_chunk(),
    };
    let dataset = builder.shape(ds.shape.clone()).create(name)?;
    if !values.is_empty() {
        dataset.write_raw(values)?;
    }
    Ok(dataset)
}

/// The chunk shape of a compressed dataset: as many rows of the first dimension as fit in
/// 1 MiB (at least one, at most all), the other dimensions whole; every dimension at least 1.
fn gzip_chunk(shape: &[usize], elem_size: usize) -> Vec<usize> {
    const CHUNK_BYTES: usize = 1 << 20;
    let row_bytes = shape[1..]
        .iter()
        .fold(elem_size, |acc, d| acc.saturating_mul((*d).max(1)));
    let rows = (CHUNK_BYTES / row_bytes).clamp(1, shape[0].max(1));
    std::iter::once(rows)
        .chain(shape[1..].iter().map(|d| (*d).max(1)))
        .collect()
}

/// Writes one attribute the way h5py would.
fn write_attr(loc: &Location, name: &str, value: &H5Attr) -> Result<(), AttrError> {
    match value {
        H5Attr::Str(s) => {
            let v = to_vlen(s)?;
            let attr = loc.new_attr::<VarLenUnicode>().shape(()).create(name)?;
            Ok(attr.write_scalar(&v)?)
        }
        H5Attr::StrList(list) => {
            let values = list
                .iter()
                .map(|s| to_vlen(s))
                .collect::<Result<Vec<_>, _>>()?;
            let attr = loc
                .new_attr::<VarLenUnicode>()
                .shape([values.len()])
                .create(name)?;
            if !values.is_empty() {
                attr.write_raw(&values)?;
            }
            Ok(())
        }
        H5Attr::Bool(b) => scalar_attr(loc, name, b),
        H5Attr::I64(v) => scalar_attr(loc, name, v),
        H5Attr::F64(v) => scalar_attr(loc, name, v),
    }
}

/// A scalar attribute of a plain type.
fn scalar_attr<T: H5Type>(loc: &Location, name: &str, value: &T) -> Result<(), AttrError> {
    let attr = loc.new_attr::<T>().shape(()).create(name)?;
    Ok(attr.write_scalar(value)?)
}

/// A Rust string as an HDF5 variable-length UTF-8 string.
fn to_vlen(s: &str) -> Result<VarLenUnicode, AttrError> {
    s.parse::<VarLenUnicode>().map_err(|error| AttrError::Text {
        text: s.to_string(),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use hdf5::types::VarLenUnicode;

    /// A tree shaped like an AgiBot `proprio_stats.h5` plus a few extras.
    fn sample_tree(seed: i64) -> H5Tree {
        let n = 7;
        let m = 5;
        let mut tree = H5Tree::new();
        tree.dataset(
            "timestamp",
            [n],
            (0..n as i64)
                .map(|i| 1_700_000_000_000 + seed + i * 33)
                .collect::<Vec<_>>(),
        )
        .dataset(
            "state/end/position",
            [n, 2, 3],
            (0..n * 6)
                .map(|i| i as f64 * 0.5 + seed as f64)
                .collect::<Vec<_>>(),
        )
        .dataset("state/end/orientation", [n, 2, 4], vec![0.5f64; n * 8])
        .dataset(
            "state/joint/position",
            [n, 14],
            (0..n * 14).map(|i| i as f64).collect::<Vec<_>>(),
        )
        .dataset("state/joint/current_value", [0], Vec::<f64>::new())
        .dataset("action/end/position", [m, 2, 3], vec![1.25f64; m * 6])
        .dataset("action/end/index", [m], vec![0i64, 2, 3, 5, 6])
        .dataset_gzip(
            "images/rgb",
            [3, 4, 5, 3],
            (0..180).map(|i| (i % 251) as u8).collect::<Vec<_>>(),
            4,
        )
        .dataset(
            "/camera/intrinsic",
            [3, 3],
            vec![1f32, 0., 2., 0., 1., 3., 0., 0., 1.],
        )
        .dataset("scalar", Vec::<usize>::new(), vec![42i64])
        .attr("llm_description", "Pick up the cup.")
        .attr("which_llm_description", "2")
        .attr("llm_verbs", vec!["pick".to_string(), "place".to_string()])
        .attr("no_verbs", Vec::<String>::new())
        .attr("is_good", true)
        .attr("count", 3i64)
        .attr("fps", 30.0f64)
        .attr_at("state/end", "frame", "base")
        .attr_at("action/end/index", "note", "indices");
        tree
    }

    fn read(path: &Path) -> Vec<u8> {
        fs::read(path).unwrap()
    }

    #[test]
    fn round_trip_with_hdf5_metno() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("proprio_stats.h5");
        write_h5(&path, &sample_tree(0)).unwrap();
        assert!(!dir.path().join("proprio_stats.h5.tmp").exists());

        let f = hdf5::File::open(&path).unwrap();
        let pos = f.dataset("state/end/position").unwrap();
        assert_eq!(pos.shape(), vec![7, 2, 3]);
        assert!(pos.dtype().unwrap().is::<f64>());
        let v = pos.read_raw::<f64>().unwrap();
        assert_eq!(v, (0..42).map(|i| i as f64 * 0.5).collect::<Vec<_>>());

        let ts = f.dataset("timestamp").unwrap();
        assert!(ts.dtype().unwrap().is::<i64>());
        assert_eq!(ts.read_raw::<i64>().unwrap()[1], 1_700_000_000_033);

        let empty = f.dataset("state/joint/current_value").unwrap();
        assert_eq!(empty.shape(), vec![0]);
        assert!(empty.read_raw::<f64>().unwrap().is_empty());
        assert!(!empty.is_chunked());

        let rgb = f.dataset("images/rgb").unwrap();
        assert!(rgb.dtype().unwrap().is::<u8>());
        assert_eq!(rgb.chunk(), Some(vec![3, 4, 5, 3]));
        assert_eq!(rgb.read_raw::<u8>().unwrap()[179], 179);

        let k = f.dataset("camera/intrinsic").unwrap();
        assert!(k.dtype().unwrap().is::<f32>());
        assert_eq!(k.read_raw::<f32>().unwrap()[5], 3.0);
        assert_eq!(
            f.dataset("scalar").unwrap().read_scalar::<i64>().unwrap(),
            42
        );

        let desc: VarLenUnicode = f.attr("llm_description").unwrap().read_scalar().unwrap();
        assert_eq!(desc.as_str(), "Pick up the cup.");
        let verbs: Vec<VarLenUnicode> = f.attr("llm_verbs").unwrap().read_raw().unwrap();
        assert_eq!(
            verbs.iter().map(VarLenUnicode::as_str).collect::<Vec<_>>(),
            ["pick", "place"]
        );
        assert!(
            f.attr("no_verbs")
                .unwrap()
                .read_raw::<VarLenUnicode>()
                .unwrap()
                .is_empty()
        );
        assert!(f.attr("is_good").unwrap().read_scalar::<bool>().unwrap());
        assert_eq!(f.attr("count").unwrap().read_scalar::<i64>().unwrap(), 3);
        assert_eq!(f.attr("fps").unwrap().read_scalar::<f64>().unwrap(), 30.0);
        let frame: VarLenUnicode = f
            .group("state/end")
            .unwrap()
            .attr("frame")
            .unwrap()
            .read_scalar()
            .unwrap();
        assert_eq!(frame.as_str(), "base");
        let note: VarLenUnicode = f
            .dataset("action/end/index")
            .unwrap()
            .attr("note")
            .unwrap()
            .read_scalar()
            .unwrap();
        assert_eq!(note.as_str(), "indices");
    }

    #[test]
    fn same_tree_same_bytes_even_later() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (
            dir.path().join("a.h5"),
            dir.path().join("b.h5"),
            dir.path().join("c.h5"),
        );
        let tree = sample_tree(1);
        write_h5(&a, &tree).unwrap();
        write_h5(&b, &tree).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1100));
        write_h5(&c, &tree).unwrap();
        assert_eq!(read(&a), read(&b));
        assert_eq!(read(&a), read(&c));
        // Overwriting an existing file gives the same bytes too.
        write_h5(&a, &tree).unwrap();
        assert_eq!(read(&a), read(&c));
        // A different tree gives different bytes (the comparison above means something).
        write_h5(&b, &sample_tree(2)).unwrap();
        assert_ne!(read(&a), read(&b));
    }

    /// The earliest file format (version-1 object headers) has no room for times; the
    /// `obj_track_times(false)` settings keep them out should a later format be used. (A plist
    /// read back from a version-1 header reports the default, `true`, so only the times are
    /// checked here.)
    #[test]
    fn no_modification_times_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.h5");
        write_h5(&path, &sample_tree(0)).unwrap();
        let f = hdf5::File::open(&path).unwrap();
        let root: &Group = &f;
        let group = f.group("state/end").unwrap();
        let plain = f.dataset("state/end/position").unwrap();
        let gzip = f.dataset("images/rgb").unwrap();
        let objects: [(&str, &Location); 4] = [
            ("/", root),
            ("state/end", &group),
            ("state/end/position", &plain),
            ("images/rgb", &gzip),
        ];
        for (name, loc) in objects {
            let info = loc.loc_info().unwrap();
            assert_eq!(
                (info.atime, info.mtime, info.ctime, info.btime),
                (0, 0, 0, 0),
                "{name} records times"
            );
        }
    }

    #[test]
    fn parallel_writes_match_sequential_ones() {
        use rayon::prelude::*;
        let dir = tempfile::tempdir().unwrap();
        let seq: Vec<Vec<u8>> = (0..8)
            .map(|i| {
                let p = dir.path().join(format!("seq{i}.h5"));
                write_h5(&p, &sample_tree(i)).unwrap();
                read(&p)
            })
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap();
        let par: Vec<Vec<u8>> = pool.install(|| {
            (0..8i64)
                .into_par_iter()
                .map(|i| {
                    let p = dir.path().join(format!("par{i}.h5"));
                    write_h5(&p, &sample_tree(i)).unwrap();
                    read(&p)
                })
                .collect()
        });
        assert_eq!(seq, par);
    }

    fn invalid(tree: &H5Tree) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.h5");
        let err = write_h5(&path, tree).unwrap_err();
        assert_eq!(err.path, path);
        assert!(!path.exists());
        assert!(!dir.path().join("bad.h5.tmp").exists());
        match err.kind {
            SampleErrorKind::Invalid(msg) => msg,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn rejects_bad_trees() {
        let mut t = H5Tree::new();
        t.dataset("x", [2, 3], vec![0f32; 5]);
        let msg = invalid(&t);
        assert!(
            msg.contains("shape [2, 3] holds 6 values but the data has 5"),
            "{msg}"
        );

        let mut t = H5Tree::new();
        t.dataset("", [1], vec![0u8]);
        assert!(invalid(&t).contains("empty"));

        let mut t = H5Tree::new();
        t.dataset("a/b", [1], vec![0u8])
            .dataset("a/b/c", [1], vec![0u8]);
        assert!(invalid(&t).contains("a/b is both a dataset and a group"));

        let mut t = H5Tree::new();
        t.dataset("a/b/c", [1], vec![0u8])
            .dataset("a/b", [1], vec![0u8]);
        assert!(invalid(&t).contains("a/b is both a dataset and a group"));

        let mut t = H5Tree::new();
        t.dataset("a", [1], vec![0u8]).dataset("/a", [1], vec![1u8]);
        assert!(invalid(&t).contains("given twice"));

        let mut t = H5Tree::new();
        t.dataset("a//b", [1], vec![0u8]);
        assert!(invalid(&t).contains("empty component"));

        let mut t = H5Tree::new();
        t.dataset_gzip("a", [1], vec![0u8], 10);
        assert!(invalid(&t).contains("gzip level 10"));

        let mut t = H5Tree::new();
        t.dataset("a", [1], vec![0u8]).attr_at("b", "x", 1i64);
        assert!(invalid(&t).contains("no dataset or group"));

        let mut t = H5Tree::new();
        t.attr("x", 1i64).attr_at("/", "x", 2i64);
        assert!(invalid(&t).contains("given twice"));
    }

    #[test]
    fn hdf5_time_error_removes_the_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nul.h5");
        let mut t = sample_tree(0);
        t.attr("bad", "a\0b");
        let err = write_h5(&path, &t).unwrap_err();
        assert!(
            matches!(err.kind, SampleErrorKind::Hdf5(ref m) if m.contains("NUL") || m.contains("null")),
            "{err}"
        );
        assert!(!path.exists());
        assert!(!dir.path().join("nul.h5.tmp").exists());
    }

    #[test]
    fn empty_tree_is_a_bare_root_group() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.h5");
        write_h5(&path, &H5Tree::new()).unwrap();
        let f = hdf5::File::open(&path).unwrap();
        assert!(f.member_names().unwrap().is_empty());
    }

    #[test]
    fn gzip_chunks() {
        assert_eq!(gzip_chunk(&[100, 480, 640, 3], 1), vec![1, 480, 640, 3]);
        assert_eq!(gzip_chunk(&[10, 14], 8), vec![10, 14]);
        assert_eq!(gzip_chunk(&[1 << 20, 2], 8), vec![65536, 2]);
        assert_eq!(gzip_chunk(&[0], 8), vec![1]);
    }
}
