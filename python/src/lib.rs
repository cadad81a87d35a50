//! # wamdata-python — the `wamdata._wamdata` extension
//!
//! The Rust half of the `wamdata` Python package (`python/wamdata/` is the other half). It wraps
//! the shard stage's reader, epoch order and the trainer's normalisation; nothing here decodes,
//! orders or normalises by itself:
//!
//! - [`PyShardSet`] (`_ShardSet`) opens a set with [`ShardSet::open`] and reads the window at a
//!   flat index (windows numbered shard by shard, as `index.json` lists them) with
//!   [`ShardSet::read_window`]; its frames, actions and masks come back as NumPy arrays that own
//!   the decoded buffers (no copy). Normalisation is the trainer's
//!   ([`wamdata_train::data::Normalization`], what `wamdata train` feeds its model), native units
//!   are `wamdata predict`'s ([`wamdata_train::native::to_native`] through the index maps of
//!   `index.json`).
//! - [`PyOrder`] (`_Order`) is [`EpochOrder`] of `(seed, epoch)` over the set: its rank slices,
//!   the window at a position, resume positions.
//! - [`PyStream`] (`_Stream`) decodes one part of a range of the order ahead of the consumer on
//!   Rust threads (the torch `WindowDataset` gives every `DataLoader` worker one part): batches
//!   of `batch` consecutive positions, every `n_parts`-th batch from batch `part` on.
//!
//! The GIL is released while windows are opened, decoded or waited for. Every error is a
//! `wamdata.ShardError` naming the file (the shard, `index.json`, ...); a Rust panic is caught
//! at the boundary (and in the decoding threads) and raised as a `ShardError` too, so it never
//! unwinds into the interpreter.

use std::any::Any;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use wamdata_manifests::action_space::ACTION_DIM;
use wamdata_shards::config::FrameCodecConfig;
use wamdata_shards::{
    EpochOrder, Position, ReaderConfig, RemainderPolicy, ShardSet, Window, WindowReader, WindowRef,
};
use wamdata_train::config::NormConfig;
use wamdata_train::data::Normalization;
use wamdata_train::native::{IndexMaps, to_native};

// Named `wamdata.ShardError` (the package re-exports it), so it pickles across `DataLoader`
// worker processes by reference.
pyo3::create_exception!(
    wamdata,
    ShardError,
    pyo3::exceptions::PyException,
    "A shard set that cannot be opened or read: the message names the file (a shard, \
     index.json, index.parquet) and what is wrong with it."
);

/// A `ShardError` exception from an error and its causes (`file: what: cause`), as the CLI
/// prints them; a cause whose text the message already holds is not repeated.
fn err<E: std::error::Error>(e: E) -> PyErr {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !text.contains(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cause = c.source();
    }
    ShardError::new_err(text)
}

/// A `ShardError` exception from a message.
fn msg(m: impl std::fmt::Display) -> PyErr {
    ShardError::new_err(m.to_string())
}

fn panic_text(p: &(dyn Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Runs `f`, turning a panic into a `ShardError` (the interpreter never sees an unwind).
fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => Err(msg(format!(
            "internal error in the wamdata extension (a Rust panic, caught): {}",
            panic_text(p.as_ref())
        ))),
    }
}

/// The local directory of `path_or_url` (a path or a `file://` URL).
fn local_root(path_or_url: &str) -> PyResult<PathBuf> {
    if let Some(rest) = path_or_url.strip_prefix("file://") {
        return Ok(PathBuf::from(rest));
    }
    if let Some((scheme, _)) = path_or_url.split_once("://") {
        return Err(msg(format!(
            "{path_or_url}: the {scheme}:// scheme is not supported by this build (shard sets \
             are read from local paths and file:// URLs; object stores come with the \
             object-store reader)"
        )));
    }
    Ok(PathBuf::from(path_or_url))
}

/// The trainer's normalisation of one window, in place: valid action and state values with
/// statistics are normalised and clipped exactly as `wamdata train` does
/// (`Batcher::signals`), every other value is 0.
fn normalize_window(norm: &Normalization, w: &mut Window) -> Result<(), String> {
    let p = &w.provenance;
    let (an, sn) = norm
        .get(&p.source, &p.sub_dataset)
        .map_err(|e| e.to_string())?;
    let clip = norm.clip();
    for (i, (x, &k)) in w.actions.iter_mut().zip(&w.action_mask).enumerate() {
        let slot = i % ACTION_DIM;
        *x = if k != 0 && an.has[slot] {
            an.normalize(slot, f64::from(*x), clip) as f32
        } else {
            0.0
        };
    }
    for (s, (x, &k)) in w.state.iter_mut().zip(&w.state_mask).enumerate() {
        *x = if k != 0 && sn.has[s] {
            sn.normalize(s, f64::from(*x), clip) as f32
        } else {
            0.0
        };
    }
    Ok(())
}

/// A decoded window with its flat index and (when read from the order) its position.
struct Item {
    window: Window,
    flat: u64,
    index: Option<u64>,
}

/// The window as a dict of NumPy arrays (owning the decoded buffers: no copy) and strings.
/// Masks are `uint8` 0/1 here; the Python side views them as `bool` (no copy either).
fn window_dict(py: Python<'_>, item: Item, normalized: bool) -> PyResult<Bound<'_, PyDict>> {
    let Item {
        window: w,
        flat,
        index,
    } = item;
    let d = PyDict::new(py);
    let h = w.actions.len() / ACTION_DIM;
    d.set_item(
        "frames",
        PyArray1::from_vec(py, w.frames).reshape([w.n_frames, w.height, w.width, 3])?,
    )?;
    d.set_item(
        "actions",
        PyArray1::from_vec(py, w.actions).reshape([h, ACTION_DIM])?,
    )?;
    d.set_item(
        "action_mask",
        PyArray1::from_vec(py, w.action_mask).reshape([h, ACTION_DIM])?,
    )?;
    d.set_item("state", PyArray1::from_vec(py, w.state))?;
    d.set_item("state_mask", PyArray1::from_vec(py, w.state_mask))?;
    d.set_item("language", w.language)?;
    let p = w.provenance;
    d.set_item("episode_id", p.episode_id)?;
    d.set_item("source", p.source)?;
    d.set_item("sub_dataset", p.sub_dataset)?;
    d.set_item("embodiment", p.embodiment)?;
    d.set_item("window", flat)?;
    d.set_item("shard", p.window.shard)?;
    d.set_item("local", p.window.local)?;
    d.set_item("start", p.start)?;
    if let Some(k) = index {
        d.set_item("index", k)?;
    }
    d.set_item("normalized", normalized)?;
    Ok(d)
}

/// What every object of a set shares.
struct Shared {
    set: ShardSet,
    /// Flat index of each shard's first window, and the total at the end.
    first: Vec<u64>,
    /// Each shard's source index in the order.
    sources: Vec<u16>,
    norm: Normalization,
    maps: Result<IndexMaps, String>,
    /// The path or URL it was opened from (in messages).
    uri: String,
}

impl Shared {
    fn window_ref(&self, flat: u64) -> Result<WindowRef, String> {
        let n = self.first.last().copied().unwrap_or(0);
        if flat >= n {
            return Err(format!(
                "{}: window {flat} is out of range: the set has {n} windows",
                self.uri
            ));
        }
        let shard = self.first.partition_point(|&f| f <= flat) - 1;
        Ok(WindowRef {
            shard: shard as u32,
            local: flat - self.first[shard],
            source: self.sources[shard],
        })
    }

    fn flat(&self, w: WindowRef) -> u64 {
        self.first[w.shard as usize] + w.local
    }

    fn read(&self, flat: u64, index: Option<u64>, normalize: bool) -> Result<Item, String> {
        let w = self.window_ref(flat)?;
        let mut window = self.set.read_window(w).map_err(|e| e.to_string())?;
        if normalize {
            normalize_window(&self.norm, &mut window)?;
        }
        Ok(Item {
            window,
            flat,
            index,
        })
    }
}

/// An opened shard set (`wamdata.ShardSet` wraps it).
#[pyclass(name = "_ShardSet", module = "wamdata._wamdata", frozen)]
pub struct PyShardSet {
    shared: Arc<Shared>,
}

fn policy(name: &str) -> PyResult<RemainderPolicy> {
    match name {
        "uneven" => Ok(RemainderPolicy::Uneven),
        "drop_last" => Ok(RemainderPolicy::DropLast),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "remainder '{other}' is not 'uneven' or 'drop_last'"
        ))),
    }
}

/// `[..., 80]` values and the slots they sit in.
fn slot_values(a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let shape = a.shape().to_vec();
    if shape.last() != Some(&ACTION_DIM) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "expected an array of shape [..., {ACTION_DIM}], got {shape:?}"
        )));
    }
    let v = a.as_array().iter().copied().collect();
    Ok((v, shape))
}

#[pymethods]
impl PyShardSet {
    /// Opens the shard set at `path_or_url` (`ShardSet::open`: index.json against its digest,
    /// index.parquet against its checksum, counts against the geometry).
    #[new]
    fn new(py: Python<'_>, path_or_url: &str) -> PyResult<Self> {
        guard(|| {
            let root = local_root(path_or_url)?;
            let uri = path_or_url.to_string();
            let shared = py
                .detach(move || -> Result<Shared, String> {
                    let set = ShardSet::open(&root).map_err(|e| e.to_string())?;
                    let mut first = Vec::with_capacity(set.index().shards.len() + 1);
                    let mut n = 0u64;
                    for s in &set.index().shards {
                        first.push(n);
                        n += s.n_windows;
                    }
                    first.push(n);
                    let norm = Normalization::new(&set.index().stats, &NormConfig::default());
                    let maps = IndexMaps::of_shard_set(set.index()).map_err(|e| e.to_string());
                    let sources = set.shard_specs().iter().map(|s| s.source).collect();
                    Ok(Shared {
                        set,
                        first,
                        sources,
                        norm,
                        maps,
                        uri,
                    })
                })
                .map_err(msg)?;
            Ok(PyShardSet {
                shared: Arc::new(shared),
            })
        })
    }

    fn __len__(&self) -> usize {
        self.shared.first.last().copied().unwrap_or(0) as usize
    }

    /// `index.json` as JSON text (re-serialised from the checked index).
    fn index_json(&self) -> PyResult<String> {
        guard(|| serde_json::to_string(self.shared.set.index()).map_err(err))
    }

    /// The set's directory.
    fn root(&self) -> String {
        self.shared.set.root().display().to_string()
    }

    /// Reads the window at flat index `k` (decoding with the GIL released).
    #[pyo3(signature = (k, normalize = false))]
    fn window<'py>(
        &self,
        py: Python<'py>,
        k: u64,
        normalize: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            let shared = self.shared.clone();
            let item = py
                .detach(move || shared.read(k, None, normalize))
                .map_err(msg)?;
            window_dict(py, item, normalize)
        })
    }

    /// `(shard, local)` of flat index `k`.
    fn window_ref(&self, k: u64) -> PyResult<(u32, u64)> {
        let w = self.shared.window_ref(k).map_err(msg)?;
        Ok((w.shard, w.local))
    }

    /// The epoch order of `(seed, epoch)`.
    fn order(&self, seed: u64, epoch: u64) -> PyResult<PyOrder> {
        guard(|| {
            let order = self.shared.set.order(seed, epoch).map_err(err)?;
            Ok(PyOrder {
                order: Arc::new(order),
                shared: self.shared.clone(),
            })
        })
    }

    /// The trainer's normalisation (`kind` "action" or "state") of `values` `[..., 80]` of a
    /// dataset: q01 → −1, q99 → +1 per slot, clipped to ±5; slots without statistics (and,
    /// with `mask`, invalid values) are 0. Returns float32 of the same shape.
    #[pyo3(signature = (values, source, sub_dataset, kind, mask = None, inverse = false))]
    #[allow(clippy::too_many_arguments)]
    fn normalize<'py>(
        &self,
        py: Python<'py>,
        values: PyReadonlyArrayDyn<'py, f64>,
        source: &str,
        sub_dataset: &str,
        kind: &str,
        mask: Option<PyReadonlyArrayDyn<'py, u8>>,
        inverse: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        guard(|| {
            let (v, shape) = slot_values(&values)?;
            let m: Option<Vec<u8>> = mask.map(|m| m.as_array().iter().copied().collect());
            if m.as_ref().is_some_and(|m| m.len() != v.len()) {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "the mask has another shape than the values",
                ));
            }
            let (an, sn) = self.shared.norm.get(source, sub_dataset).map_err(err)?;
            let n = match kind {
                "action" => an,
                "state" => sn,
                other => {
                    return Err(pyo3::exceptions::PyValueError::new_err(format!(
                        "kind '{other}' is not 'action' or 'state'"
                    )));
                }
            };
            let clip = self.shared.norm.clip();
            let out: Vec<f32> = v
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    let slot = i % ACTION_DIM;
                    let valid = m.as_ref().is_none_or(|m| m[i] != 0);
                    if inverse {
                        if valid {
                            n.denormalize(slot, x) as f32
                        } else {
                            0.0
                        }
                    } else if valid && n.has[slot] {
                        n.normalize(slot, x, clip) as f32
                    } else {
                        0.0
                    }
                })
                .collect();
            PyArray1::from_vec(py, out).reshape(shape)
        })
    }

    /// A chunk in slot units (`[H, 80]`, float64; `mask` `[H, 80]`, 0/1) of a dataset back to
    /// its native units through the dataset's index map in `index.json` (Gather, C⁻¹:
    /// `wamdata predict`'s conversion). Returns the `NativeChunk` as JSON text.
    /// `mask` defaults to every slot the map writes, at every step.
    #[pyo3(signature = (actions, source, sub_dataset, mask = None))]
    fn to_native(
        &self,
        actions: PyReadonlyArrayDyn<'_, f64>,
        source: &str,
        sub_dataset: &str,
        mask: Option<PyReadonlyArrayDyn<'_, f32>>,
    ) -> PyResult<String> {
        guard(|| {
            let (v, _) = slot_values(&actions)?;
            let dataset = format!("{source}/{sub_dataset}");
            let maps = self.shared.maps.as_ref().map_err(msg)?;
            let map = maps.get(source, sub_dataset).ok_or_else(|| {
                msg(format!(
                    "{}: index.json records no index map for {dataset}",
                    self.shared.uri
                ))
            })?;
            let mask: Vec<f32> = match mask {
                Some(m) => m.as_array().iter().copied().collect(),
                None => {
                    let mut row = [0f32; ACTION_DIM];
                    for &s in map.action().slots() {
                        row[s] = 1.0;
                    }
                    row.repeat(v.len() / ACTION_DIM)
                }
            };
            if mask.len() != v.len() {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "the mask has another shape than the actions",
                ));
            }
            let rows: Vec<[f64; ACTION_DIM]> = v
                .chunks_exact(ACTION_DIM)
                .map(|c| {
                    let mut r = [0f64; ACTION_DIM];
                    r.copy_from_slice(c);
                    r
                })
                .collect();
            let chunk = to_native(map, &dataset, &rows, &mask).map_err(err)?;
            serde_json::to_string(&chunk).map_err(err)
        })
    }

    /// Benchmark: `n` windows of the epoch order `(seed, 0)` through the Rust reader
    /// (`WindowReader`, one decoding thread), GIL released. Returns `(windows, seconds)`.
    fn bench_reader(&self, py: Python<'_>, n: u64, seed: u64) -> PyResult<(u64, f64)> {
        guard(|| {
            let shared = self.shared.clone();
            py.detach(move || -> Result<(u64, f64), String> {
                let set = Arc::new(ShardSet::open(shared.set.root()).map_err(|e| e.to_string())?);
                let cfg = ReaderConfig {
                    seed,
                    epoch: 0,
                    threads: 1,
                    prefetch: 4,
                    rank: None,
                };
                let t0 = Instant::now();
                let mut k = 0;
                for s in WindowReader::new(set, cfg).map_err(|e| e.to_string())? {
                    s.map_err(|e| e.to_string())?;
                    k += 1;
                    if k == n {
                        break;
                    }
                }
                Ok((k, t0.elapsed().as_secs_f64()))
            })
            .map_err(msg)
        })
    }

    /// Benchmark: the decoder's own rate. Decodes every stored frame of the set's H.264 phase
    /// streams in order (runs from keyframes, no seeks, RGB out as a window read does) on one
    /// thread, up to `max_frames`. Returns `(frames, seconds, mean lead-in)`, the lead-in being
    /// the frames a window read decodes before its first (`q0 mod gop`), averaged over the
    /// windows of the set.
    fn bench_decode(&self, py: Python<'_>, max_frames: u64) -> PyResult<(u64, f64, f64)> {
        guard(|| {
            let shared = self.shared.clone();
            py.detach(move || decode_rate(&shared, max_frames))
                .map_err(msg)
        })
    }
}

fn decode_rate(shared: &Shared, max_frames: u64) -> Result<(u64, f64, f64), String> {
    use wamdata_shards::block::storage_index;
    let index = shared.set.index();
    let FrameCodecConfig::H264 { gop, .. } = &index.frame_codec else {
        return Err("the decode benchmark reads H.264 shard sets only".into());
    };
    let gop = u64::from(*gop);
    let phases = u64::from(index.frame_phases.max(1));
    let g = &index.geometry;
    let (w, h) = (index.canvas.width, index.canvas.height);
    let (mut lead, mut n_windows) = (0u64, 0u64);
    for r in shared.set.segments() {
        for j in 0..r.n_windows {
            let q0 = j * u64::from(g.window_stride) / phases;
            lead += q0 % gop;
            n_windows += 1;
        }
    }
    let mut out = Vec::new();
    let (mut frames, mut seconds) = (0u64, 0f64);
    'all: for r in shared.set.segments() {
        let path = shared.set.root().join(&index.shards[r.shard as usize].file);
        let file = File::open(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut block = vec![0u8; r.block_bytes as usize];
        file.read_exact_at(&mut block, r.block_offset)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let off = |i: u64| -> usize {
            let i = i as usize * 8;
            u64::from_le_bytes(block[i..i + 8].try_into().unwrap_or([0; 8])) as usize
        };
        let n = r.n_frames;
        for p in 0..phases.min(n) {
            let len = (n - p).div_ceil(phases);
            let first = storage_index(n, phases, p);
            // runs of whole GOPs, each from a keyframe
            let run = 16 * gop;
            let mut q = 0;
            while q < len {
                let end = (q + run).min(len);
                let packets: Vec<&[u8]> = (first + q..first + end)
                    .map(|si| &block[off(si)..off(si + 1)])
                    .collect();
                out.clear();
                let t0 = Instant::now();
                let k = wamdata_shards::h264::decode_run(&packets, 0, w, h, &mut out)?;
                seconds += t0.elapsed().as_secs_f64();
                frames += k as u64;
                if frames >= max_frames {
                    break 'all;
                }
                q = end;
            }
        }
    }
    Ok((frames, seconds, lead as f64 / n_windows.max(1) as f64))
}

/// The epoch order of `(seed, epoch)` over a set.
#[pyclass(name = "_Order", module = "wamdata._wamdata", frozen)]
pub struct PyOrder {
    order: Arc<EpochOrder>,
    shared: Arc<Shared>,
}

#[pymethods]
impl PyOrder {
    fn __len__(&self) -> usize {
        self.order.len() as usize
    }

    /// The order's set digest (what a position carries), 64 hex digits.
    fn set_digest(&self) -> String {
        self.order
            .set_digest()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// `(start, end)` of rank `rank` of `world_size` (`remainder`: "uneven" or "drop_last").
    fn rank_range(&self, rank: u32, world_size: u32, remainder: &str) -> PyResult<(u64, u64)> {
        let r = self
            .order
            .rank_slice(rank, world_size, policy(remainder)?)
            .map_err(err)?
            .range();
        Ok((r.start, r.end))
    }

    /// The flat window indices of positions `start..end`.
    fn flat_ids<'py>(
        &self,
        py: Python<'py>,
        start: u64,
        end: u64,
    ) -> PyResult<Bound<'py, PyArray1<u64>>> {
        guard(|| {
            let ids: Vec<u64> = self
                .order
                .iter_range(start..end)
                .map_err(err)?
                .map(|w| self.shared.flat(w))
                .collect();
            Ok(PyArray1::from_vec(py, ids))
        })
    }

    /// The resume record of position `k` (`Position`, JSON text).
    fn position(&self, k: u64) -> PyResult<String> {
        serde_json::to_string(&self.order.position(k)).map_err(err)
    }

    /// The position a resume record names, checked against this order (set, seed, epoch).
    fn check_position(&self, json: &str) -> PyResult<u64> {
        let p: Position =
            serde_json::from_str(json).map_err(|e| msg(format!("not a wamdata position: {e}")))?;
        self.order.check_position(&p).map_err(err)
    }
}

/// Which positions a part of a range holds: batches of `batch` consecutive positions of
/// `start..end`, every `n_parts`-th from batch `part`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Part {
    /// First position of the range.
    pub start: u64,
    /// End of the range.
    pub end: u64,
    /// Positions per batch (at least 1).
    pub batch: u64,
    /// This part.
    pub part: u64,
    /// Parts.
    pub n_parts: u64,
}

impl Part {
    /// The position of the part's `j`-th window.
    pub fn position(&self, j: u64) -> u64 {
        let b = self.part + (j / self.batch) * self.n_parts;
        self.start + b * self.batch + j % self.batch
    }

    /// Windows in the part.
    pub fn len(&self) -> u64 {
        let len = self.end.saturating_sub(self.start);
        let nb = len.div_ceil(self.batch);
        if self.part >= nb {
            return 0;
        }
        let kb = (nb - 1 - self.part) / self.n_parts + 1;
        let last = self.part + (kb - 1) * self.n_parts;
        (kb - 1) * self.batch + self.batch.min(len - last * self.batch)
    }

    /// True when the part holds no window.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One part of a range of the order, decoded ahead on Rust threads (thread `t` decodes the
/// part's windows `≡ t mod threads` into a bounded channel; they are taken in turn, so the
/// order is exact, as in `WindowReader`).
#[pyclass(name = "_Stream", module = "wamdata._wamdata")]
pub struct PyStream {
    next: u64,
    end: u64,
    turn: usize,
    normalize: bool,
    // a Mutex only to make the class Sync (pyo3); `__next__` has it exclusively
    rx: Mutex<Vec<Receiver<Result<Item, String>>>>,
    stop: Arc<AtomicBool>,
    workers: Vec<JoinHandle<()>>,
    /// The process that started the threads: a copy inherited by a forked `DataLoader` worker
    /// has no threads to join.
    pid: u32,
}

#[pymethods]
impl PyStream {
    /// The part `(start, end, batch, part, n_parts)` of `order`, from its `skip`-th window on.
    #[new]
    /// With `shuffle` false, position `k` is the window at flat index `k` (storage order).
    #[pyo3(signature = (order, start, end, batch, part, n_parts, skip = 0, threads = 2, prefetch = 4, normalize = true, shuffle = true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        order: &PyOrder,
        start: u64,
        end: u64,
        batch: u64,
        part: u64,
        n_parts: u64,
        skip: u64,
        threads: usize,
        prefetch: usize,
        normalize: bool,
        shuffle: bool,
    ) -> PyResult<Self> {
        if batch == 0 || n_parts == 0 || part >= n_parts || end > order.order.len() || start > end {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "invalid part: positions {start}..{end} of {}, batch {batch}, part {part} of \
                 {n_parts}",
                order.order.len()
            )));
        }
        let spec = Part {
            start,
            end,
            batch,
            part,
            n_parts,
        };
        let n = spec.len();
        if skip > n {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "skip {skip} is beyond the part's {n} windows"
            )));
        }
        let threads = threads.max(1);
        let stop = Arc::new(AtomicBool::new(false));
        let (mut rx, mut workers) = (Vec::new(), Vec::new());
        for t in 0..threads {
            let (tx, r) = sync_channel(prefetch.max(1));
            rx.push(r);
            let (ord, shared, stop) = (order.order.clone(), order.shared.clone(), stop.clone());
            workers.push(std::thread::spawn(move || {
                let mut j = skip + t as u64;
                while j < n && !stop.load(Ordering::Relaxed) {
                    let k = spec.position(j);
                    let item = catch_unwind(AssertUnwindSafe(|| {
                        let flat = if shuffle {
                            let w = ord
                                .window_at(k)
                                .map_err(|e| format!("{}: {e}", shared.uri))?;
                            shared.flat(w)
                        } else {
                            k
                        };
                        shared.read(flat, Some(k), normalize)
                    }))
                    .unwrap_or_else(|p| {
                        Err(format!(
                            "internal error in a decoding thread (a Rust panic, caught): {}",
                            panic_text(p.as_ref())
                        ))
                    });
                    let failed = item.is_err();
                    if tx.send(item).is_err() || failed {
                        return;
                    }
                    j += threads as u64;
                }
            }));
        }
        Ok(PyStream {
            next: skip,
            end: n,
            turn: 0,
            normalize,
            rx: Mutex::new(rx),
            stop,
            workers,
            pid: std::process::id(),
        })
    }

    /// Windows of the part yielded so far (the skip included).
    #[getter]
    fn yielded(&self) -> u64 {
        self.next
    }

    /// Windows of the part.
    fn __len__(&self) -> usize {
        self.end as usize
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        guard(|| {
            if self.next >= self.end {
                return Ok(None);
            }
            let slot = self.rx.get_mut().unwrap_or_else(|e| e.into_inner());
            let rx = std::mem::take(slot);
            let turn = self.turn;
            let (rx, got) = py.detach(move || {
                let got = rx[turn].recv();
                (rx, got)
            });
            let n = rx.len();
            *self.rx.get_mut().unwrap_or_else(|e| e.into_inner()) = rx;
            let item = match got {
                Ok(item) => item.map_err(msg)?,
                Err(_) => return Err(msg("a decoding thread stopped without a result")),
            };
            self.turn = (self.turn + 1) % n;
            self.next += 1;
            window_dict(py, item, self.normalize).map(Some)
        })
    }
}

impl Drop for PyStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if std::process::id() != self.pid {
            // inherited through fork: the threads (and their channels) live in the parent only
            std::mem::forget(std::mem::take(
                self.rx.get_mut().unwrap_or_else(|e| e.into_inner()),
            ));
            std::mem::forget(std::mem::take(&mut self.workers));
            return;
        }
        self.rx.get_mut().unwrap_or_else(|e| e.into_inner()).clear();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

/// Raises a Rust panic inside the extension (to test that it reaches Python as `ShardError`).
#[pyfunction]
fn _panic_for_test() -> PyResult<()> {
    guard(|| panic!("a test panic"))
}

/// The `wamdata._wamdata` module.
#[pymodule]
fn _wamdata(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ShardError", m.py().get_type::<ShardError>())?;
    m.add_class::<PyShardSet>()?;
    m.add_class::<PyOrder>()?;
    m.add_class::<PyStream>()?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add("ACTION_DIM", ACTION_DIM)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Part;

    #[test]
    fn parts_tile_the_range_in_batches() {
        for (start, end) in [(0u64, 0u64), (3, 4), (5, 29), (0, 100), (7, 8)] {
            for batch in 1..6 {
                for n_parts in 1..5 {
                    let mut seen: Vec<(u64, u64, u64)> = Vec::new();
                    for part in 0..n_parts {
                        let p = Part {
                            start,
                            end,
                            batch,
                            part,
                            n_parts,
                        };
                        for j in 0..p.len() {
                            let k = p.position(j);
                            assert!((start..end).contains(&k));
                            seen.push((k, part, j));
                        }
                    }
                    seen.sort();
                    let ks: Vec<u64> = seen.iter().map(|s| s.0).collect();
                    assert_eq!(ks, (start..end).collect::<Vec<_>>());
                    // batch b of the range is part b mod n_parts's batch b / n_parts
                    for (k, part, j) in seen {
                        let b = (k - start) / batch;
                        assert_eq!(part, b % n_parts);
                        assert_eq!(j, (b / n_parts) * batch + (k - start) % batch);
                    }
                }
            }
        }
    }
}
