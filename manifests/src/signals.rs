//! The per-episode signal table (`signals/<episode>.parquet`, written by ingest): one row per
//! frame of the target-fps grid with the unified 80-D action and state in physical units (the
//! slot representation of SPEC §3, scattered; never normalised — normalisation happens on the
//! model side with the statistics stored alongside), their per-frame validity masks, and the native
//! fields they came from.
//!
//! Columns: `frame_index` (int64), `timestamp_s` (float64, strictly increasing, the target grid),
//! `native_index` (int64: the native sample — signal row and, for the sources whose video frame
//! *i* is recorded with signal row *i*, video frame — that target frame takes; non-decreasing),
//! `native_time_s` (float64: that sample's own recorded time, same origin as `timestamp_s`, so
//! the integrity check can compare the signal clock with the video clock), `action` and
//! `state` (fixed_size_list<float32>[80]), `action_mask` and `state_mask`
//! (fixed_size_list<bool>[80]), then one `native/<field>` column (fixed_size_list<float32>[w])
//! per native field. Masks are per frame because some sources record no action on some frames
//! (AgiBot's action arrays shorter than the state); a masked slot holds 0. The episode id is in the
//! schema metadata (`wamdata.episode_id`).

use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    RecordBatch,
};
use arrow_schema::{ArrowError, DataType, Field, FieldRef, Schema, SchemaRef};
use bytes::Bytes;

use crate::action_space::{ACTION_DIM, ACTION_SPACE_VERSION, SlotMask};
use crate::id::EpisodeId;
use crate::table::{self, InvalidRecord, TableError, TableErrorKind, TableSpec};

/// Identity of the signal table.
pub const SIGNALS_TABLE: TableSpec = TableSpec {
    name: "signals",
    version: 2,
};
/// Schema metadata key holding the episode id.
pub const META_EPISODE: &str = "wamdata.episode_id";
/// Schema metadata key holding the action-space version.
pub const META_ACTION_SPACE: &str = "wamdata.action_space";
/// Prefix of native field columns.
pub const NATIVE_PREFIX: &str = "native/";

/// A native field carried next to the unified vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct NativeColumn {
    /// The source's field name.
    pub name: String,
    /// Values per frame.
    pub width: usize,
    /// `frames × width` values, row-major.
    pub values: Vec<f32>,
}

/// The signals of one episode on its target-fps grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalTable {
    /// The episode.
    pub episode_id: EpisodeId,
    /// Time of each frame, seconds from the episode start.
    pub timestamps_s: Vec<f64>,
    /// For each frame, the native sample (row) it takes.
    pub native_index: Vec<u64>,
    /// For each frame, the recorded time of that native sample, seconds from the episode start.
    pub native_time_s: Vec<f64>,
    /// Unified action per frame (physical units, masked slots 0).
    pub action: Vec<[f32; ACTION_DIM]>,
    /// Action validity per frame.
    pub action_mask: Vec<SlotMask>,
    /// Unified proprioceptive state per frame.
    pub state: Vec<[f32; ACTION_DIM]>,
    /// State validity per frame.
    pub state_mask: Vec<SlotMask>,
    /// Native fields.
    pub native: Vec<NativeColumn>,
}

impl SignalTable {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.timestamps_s.len()
    }

    /// Whether the table has no frame.
    pub fn is_empty(&self) -> bool {
        self.timestamps_s.is_empty()
    }

    /// Checks lengths, timestamps, finiteness of valid slots and zeros in masked ones.
    pub fn validate(&self) -> Result<(), InvalidRecord> {
        let n = self.len();
        if [
            self.native_index.len(),
            self.native_time_s.len(),
            self.action.len(),
            self.action_mask.len(),
            self.state.len(),
            self.state_mask.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return Err(format!("every column needs {n} rows").into());
        }
        for (i, w) in self.timestamps_s.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(format!(
                    "timestamp_s is not strictly increasing at frame {} ({} then {})",
                    i + 1,
                    w[0],
                    w[1]
                )
                .into());
            }
        }
        if let Some(i) = self.timestamps_s.iter().position(|t| !t.is_finite()) {
            return Err(format!("timestamp_s of frame {i} is not finite").into());
        }
        if let Some(i) = self.native_time_s.iter().position(|t| !t.is_finite()) {
            return Err(format!("native_time_s of frame {i} is not finite").into());
        }
        if let Some(i) = self.native_index.windows(2).position(|w| w[1] < w[0]) {
            return Err(format!("native_index decreases at frame {}", i + 1).into());
        }
        for (what, vals, masks) in [
            ("action", &self.action, &self.action_mask),
            ("state", &self.state, &self.state_mask),
        ] {
            for (f, (v, m)) in vals.iter().zip(masks).enumerate() {
                for (s, x) in v.iter().enumerate() {
                    if m.get(s) && !x.is_finite() {
                        return Err(
                            format!("{what} slot {s} of frame {f} is not finite ({x})").into()
                        );
                    }
                    if !m.get(s) && *x != 0.0 {
                        return Err(format!(
                            "{what} slot {s} of frame {f} is masked but holds {x}"
                        )
                        .into());
                    }
                }
            }
        }
        for c in &self.native {
            if c.width == 0 || c.values.len() != c.width * n {
                return Err(format!(
                    "native field '{}' needs {n} rows of width {} ({} values), has {}",
                    c.name,
                    c.width,
                    c.width * n,
                    c.values.len()
                )
                .into());
            }
        }
        Ok(())
    }
}

/// Suffix of the native field `<camera name>/frame_index`: for a camera that keeps its own
/// images (a ROS bag clocked on a signal topic or a rate), the episode-local index of the image
/// each target frame shows.
pub const CAMERA_FRAME_INDEX: &str = "frame_index";
/// Suffix of the native field `<camera name>/skew_s` beside [`CAMERA_FRAME_INDEX`]: per target
/// frame, the distance in seconds from its native frame's time to the image shown.
pub const CAMERA_SKEW: &str = "skew_s";

/// Which of a camera's images each target frame of an episode shows
/// ([`SignalTable::camera_frames`]).
#[derive(Debug, Clone, PartialEq)]
pub enum CameraFrames {
    /// Camera image *i* is native frame *i*: target frame *k* shows image `native_index[k]`
    /// (every source but a ROS bag on a signal or rate clock).
    Native,
    /// The camera keeps its own images at its own rate: target frame *k* shows image
    /// `image[k]`, recorded `skew_s[k]` seconds from the frame's native time.
    Own {
        /// Per target frame, the episode-local image index (0 … `num_frames` − 1,
        /// non-decreasing).
        image: Vec<u64>,
        /// Per target frame, the recorded distance to the image, seconds (finite, ≥ 0).
        skew_s: Vec<f64>,
    },
}

impl CameraFrames {
    /// The image target frame `k` of `table` shows.
    pub fn image(&self, table: &SignalTable, k: usize) -> u64 {
        match self {
            CameraFrames::Native => table.native_index[k],
            CameraFrames::Own { image, .. } => image[k],
        }
    }

    /// The image every target frame of `table` shows.
    pub fn images(&self, table: &SignalTable) -> Vec<u64> {
        match self {
            CameraFrames::Native => table.native_index.clone(),
            CameraFrames::Own { image, .. } => image.clone(),
        }
    }
}

impl SignalTable {
    /// How the camera named `camera` (its `CameraRef::name`), holding `num_frames` images in
    /// the episode, maps onto the target frames: [`CameraFrames::Own`] when the table has the
    /// native field `<camera>/frame_index`, which then needs `<camera>/skew_s` beside it (both
    /// one value wide), whole image indices below `num_frames` that never decrease and finite
    /// skews ≥ 0; [`CameraFrames::Native`] (the identity: image = native frame) without it.
    /// The error names the field and the target frame.
    pub fn camera_frames(
        &self,
        camera: &str,
        num_frames: u64,
    ) -> Result<CameraFrames, InvalidRecord> {
        let field = |suffix: &str| format!("{camera}/{suffix}");
        let column = |name: &str| self.native.iter().find(|c| c.name == name);
        let index_name = field(CAMERA_FRAME_INDEX);
        let Some(index) = column(&index_name) else {
            return Ok(CameraFrames::Native);
        };
        let skew_name = field(CAMERA_SKEW);
        let skew = column(&skew_name).ok_or_else(|| {
            format!(
                "native field '{index_name}' has no '{skew_name}' beside it (the camera's \
                 distance to the image shown)"
            )
        })?;
        for c in [index, skew] {
            if c.width != 1 || c.values.len() != self.len() {
                return Err(format!(
                    "native field '{}' must hold one value per target frame ({} frames), has \
                     width {} and {} values",
                    c.name,
                    self.len(),
                    c.width,
                    c.values.len()
                )
                .into());
            }
        }
        let mut image = Vec::with_capacity(self.len());
        for (k, &v) in index.values.iter().enumerate() {
            let whole = v.is_finite() && v >= 0.0 && v.fract() == 0.0;
            if !whole || f64::from(v) >= num_frames as f64 {
                return Err(format!(
                    "native field '{index_name}' at target frame {k} is {v}, not an image \
                     index of the camera's {num_frames} images (0 … {})",
                    num_frames.saturating_sub(1)
                )
                .into());
            }
            let i = v as u64;
            if let Some(&prev) = image.last()
                && i < prev
            {
                return Err(format!(
                    "native field '{index_name}' decreases at target frame {k} ({prev} then {i})"
                )
                .into());
            }
            image.push(i);
        }
        let mut skew_s = Vec::with_capacity(self.len());
        for (k, &v) in skew.values.iter().enumerate() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "native field '{skew_name}' at target frame {k} is {v}, not a distance in \
                     seconds (finite, ≥ 0)"
                )
                .into());
            }
            skew_s.push(f64::from(v));
        }
        Ok(CameraFrames::Own { image, skew_s })
    }
}

fn item(dt: DataType) -> FieldRef {
    Arc::new(Field::new("item", dt, false))
}

fn fixed(dt: DataType, width: usize) -> DataType {
    DataType::FixedSizeList(item(dt), i32::try_from(width).unwrap_or(i32::MAX))
}

/// The Arrow schema of a signal table with the given native fields.
pub fn signals_schema(episode: &EpisodeId, native: &[(&str, usize)]) -> SchemaRef {
    let mut fields = vec![
        Field::new("frame_index", DataType::Int64, false),
        Field::new("timestamp_s", DataType::Float64, false),
        Field::new("native_index", DataType::Int64, false),
        Field::new("native_time_s", DataType::Float64, false),
        Field::new("action", fixed(DataType::Float32, ACTION_DIM), false),
        Field::new("action_mask", fixed(DataType::Boolean, ACTION_DIM), false),
        Field::new("state", fixed(DataType::Float32, ACTION_DIM), false),
        Field::new("state_mask", fixed(DataType::Boolean, ACTION_DIM), false),
    ];
    for (name, w) in native {
        fields.push(Field::new(
            format!("{NATIVE_PREFIX}{name}"),
            fixed(DataType::Float32, *w),
            false,
        ));
    }
    let base = table::versioned_schema(SIGNALS_TABLE, fields);
    let mut meta = base.metadata().clone();
    meta.insert(META_EPISODE.to_string(), episode.to_string());
    meta.insert(
        META_ACTION_SPACE.to_string(),
        ACTION_SPACE_VERSION.to_string(),
    );
    Arc::new(Schema::new(base.fields().clone()).with_metadata(meta))
}

fn f32_list(values: Vec<f32>, width: usize) -> Result<ArrayRef, ArrowError> {
    FixedSizeListArray::try_new(
        item(DataType::Float32),
        i32::try_from(width).unwrap_or(i32::MAX),
        Arc::new(Float32Array::from(values)),
        None,
    )
    .map(|a| Arc::new(a) as ArrayRef)
}

fn mask_list(masks: &[SlotMask]) -> Result<ArrayRef, ArrowError> {
    let bits: BooleanArray = masks
        .iter()
        .flat_map(|m| (0..ACTION_DIM).map(move |s| Some(m.get(s))))
        .collect();
    FixedSizeListArray::try_new(
        item(DataType::Boolean),
        ACTION_DIM as i32,
        Arc::new(bits),
        None,
    )
    .map(|a| Arc::new(a) as ArrayRef)
}

/// Serialises a signal table (validated) to Parquet bytes.
pub fn write_signals(t: &SignalTable, file: &str) -> Result<Vec<u8>, TableError> {
    t.validate().map_err(|e| {
        TableError::new(
            file,
            TableErrorKind::Invalid {
                row: 0,
                episode: t.episode_id.to_string(),
                message: e.message,
            },
        )
    })?;
    let arrow = |e: ArrowError| TableError::new(file, TableErrorKind::Arrow(e.to_string()));
    let natives: Vec<(&str, usize)> = t
        .native
        .iter()
        .map(|c| (c.name.as_str(), c.width))
        .collect();
    let flat = |v: &[[f32; ACTION_DIM]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from_iter_values(0..t.len() as i64)),
        Arc::new(Float64Array::from(t.timestamps_s.clone())),
        Arc::new(Int64Array::from_iter_values(
            t.native_index
                .iter()
                .map(|&i| i64::try_from(i).unwrap_or(i64::MAX)),
        )),
        Arc::new(Float64Array::from(t.native_time_s.clone())),
        f32_list(flat(&t.action), ACTION_DIM).map_err(arrow)?,
        mask_list(&t.action_mask).map_err(arrow)?,
        f32_list(flat(&t.state), ACTION_DIM).map_err(arrow)?,
        mask_list(&t.state_mask).map_err(arrow)?,
    ];
    for c in &t.native {
        columns.push(f32_list(c.values.clone(), c.width).map_err(arrow)?);
    }
    let batch =
        RecordBatch::try_new(signals_schema(&t.episode_id, &natives), columns).map_err(arrow)?;
    table::write_parquet(&batch, file)
}

/// Reads a signal table back.
pub fn read_signals(bytes: Bytes, file: &str) -> Result<SignalTable, TableError> {
    let (schema, batches) = table::read_parquet_with_schema(bytes, SIGNALS_TABLE, file, None)?;
    let err = |kind| TableError::new(file, kind);
    let episode = schema
        .metadata()
        .get(META_EPISODE)
        .cloned()
        .ok_or_else(|| {
            err(TableErrorKind::MissingColumn(format!(
                "schema metadata {META_EPISODE}"
            )))
        })?;
    let batch = arrow_select::concat::concat_batches(&batches_schema(&schema, &batches), &batches)
        .map_err(|e| err(TableErrorKind::Arrow(e.to_string())))?;
    let cols = table::Columns::of_batch(&batch, file);
    let ts = cols.float64("timestamp_s")?;
    let native_index = cols.int64("native_index")?;
    let native_time = cols.float64("native_time_s")?;
    if let Some(row) = native_index.values().iter().position(|&v| v < 0) {
        return Err(err(TableErrorKind::Invalid {
            row,
            episode: episode.clone(),
            message: "native_index is negative".into(),
        }));
    }
    let list = |name: &str, dt: DataType, width: usize| -> Result<FixedSizeListArray, TableError> {
        Ok(table::downcast(&cols.get(
            name,
            &fixed(dt, width),
            false,
        )?))
    };
    // The flattened f32 values of a fixed-width float column.
    let floats = |name: &str, width: usize| -> Result<Float32Array, TableError> {
        Ok(table::downcast(
            list(name, DataType::Float32, width)?.values(),
        ))
    };
    let vectors = |name: &str| -> Result<Vec<[f32; ACTION_DIM]>, TableError> {
        Ok(floats(name, ACTION_DIM)?
            .values()
            .chunks_exact(ACTION_DIM)
            .map(|c| {
                let mut a = [0.0f32; ACTION_DIM];
                a.copy_from_slice(c);
                a
            })
            .collect())
    };
    let masks = |name: &str| -> Result<Vec<SlotMask>, TableError> {
        let l = list(name, DataType::Boolean, ACTION_DIM)?;
        let v: BooleanArray = table::downcast(l.values());
        Ok((0..l.len())
            .map(|r| {
                let mut m = SlotMask::EMPTY;
                for s in 0..ACTION_DIM {
                    if v.value(r * ACTION_DIM + s) {
                        m.set(s);
                    }
                }
                m
            })
            .collect())
    };
    let mut native = Vec::new();
    for f in schema.fields() {
        if let Some(name) = f.name().strip_prefix(NATIVE_PREFIX) {
            let DataType::FixedSizeList(_, w) = f.data_type() else {
                return Err(err(TableErrorKind::ColumnType {
                    column: f.name().clone(),
                    expected: "fixed_size_list<float32>".into(),
                    found: f.data_type().to_string(),
                }));
            };
            let width = usize::try_from(*w).unwrap_or(0);
            native.push(NativeColumn {
                name: name.to_string(),
                width,
                values: floats(f.name(), width)?.values().to_vec(),
            });
        }
    }
    let t = SignalTable {
        episode_id: EpisodeId::from_stored(episode),
        timestamps_s: ts.values().to_vec(),
        native_index: native_index.values().iter().map(|&v| v as u64).collect(),
        native_time_s: native_time.values().to_vec(),
        action: vectors("action")?,
        action_mask: masks("action_mask")?,
        state: vectors("state")?,
        state_mask: masks("state_mask")?,
        native,
    };
    t.validate().map_err(|e| {
        err(TableErrorKind::Invalid {
            row: 0,
            episode: t.episode_id.to_string(),
            message: e.message,
        })
    })?;
    Ok(t)
}

/// The schema the batches carry (the file's fields, without requiring equal metadata).
fn batches_schema(file_schema: &SchemaRef, batches: &[RecordBatch]) -> SchemaRef {
    batches
        .first()
        .map_or_else(|| file_schema.clone(), RecordBatch::schema)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample(n: usize) -> SignalTable {
        let mut am = SlotMask::EMPTY;
        for s in 34..44 {
            am.set(s);
        }
        let mut action = vec![[0.0f32; ACTION_DIM]; n];
        for (f, a) in action.iter_mut().enumerate() {
            for s in 34..44 {
                a[s] = (f * 100 + s) as f32 * 0.001;
            }
        }
        SignalTable {
            episode_id: EpisodeId::derive("droid", "ep").unwrap(),
            timestamps_s: (0..n).map(|i| i as f64 / 10.0).collect(),
            native_index: (0..n as u64).map(|i| i * 3 / 2).collect(),
            native_time_s: (0..n).map(|i| (i * 3 / 2) as f64 / 15.0).collect(),
            action,
            action_mask: vec![am; n],
            state: vec![[0.0; ACTION_DIM]; n],
            state_mask: vec![SlotMask::EMPTY; n],
            native: vec![NativeColumn {
                name: "steps/action_dict/cartesian_position".into(),
                width: 6,
                values: (0..n * 6).map(|i| i as f32).collect(),
            }],
        }
    }

    #[test]
    fn round_trip_and_checks() {
        let t = sample(300);
        let bytes = write_signals(&t, "s.parquet").unwrap();
        assert_eq!(read_signals(Bytes::from(bytes), "s.parquet").unwrap(), t);
        let mut bad = sample(5);
        bad.timestamps_s[3] = bad.timestamps_s[2];
        assert!(
            write_signals(&bad, "s")
                .unwrap_err()
                .to_string()
                .to_string()
                .contains("strictly increasing at frame 3")
        );
        let mut bad = sample(5);
        bad.state[1][0] = 1.0;
        assert!(
            write_signals(&bad, "s")
                .unwrap_err()
                .to_string()
                .to_string()
                .contains("masked but holds")
        );
        let mut bad = sample(5);
        bad.action[2][35] = f32::NAN;
        assert!(
            write_signals(&bad, "s")
                .unwrap_err()
                .to_string()
                .to_string()
                .contains("not finite")
        );
        let mut bad = sample(5);
        bad.native[0].values.pop();
        assert!(write_signals(&bad, "s").is_err());
    }

    #[test]
    fn camera_frames_read_the_frame_index_or_are_the_identity() {
        let mut t = sample(6);
        // no `<camera>/frame_index`: image i is native frame i
        let cam = "/camera/head/compressed";
        let native = t.camera_frames(cam, 3).unwrap();
        assert_eq!(native, CameraFrames::Native);
        assert_eq!(native.images(&t), t.native_index);
        assert_eq!(native.image(&t, 5), 7);
        // a camera at half the clock rate
        let col = |name: &str, values: Vec<f32>| NativeColumn {
            name: name.into(),
            width: 1,
            values,
        };
        t.native.push(col(
            &format!("{cam}/frame_index"),
            vec![0.0, 0.0, 1.0, 1.0, 2.0, 2.0],
        ));
        let err = t.camera_frames(cam, 3).unwrap_err().to_string();
        assert!(err.contains("/camera/head/compressed/skew_s"), "{err}");
        t.native.push(col(
            &format!("{cam}/skew_s"),
            vec![0.0, 0.033, 0.0, 0.033, 0.0, 0.033],
        ));
        let own = t.camera_frames(cam, 3).unwrap();
        assert_eq!(own.images(&t), vec![0, 0, 1, 1, 2, 2]);
        assert_eq!(own.image(&t, 3), 1);
        let CameraFrames::Own { skew_s, .. } = &own else {
            panic!("{own:?}")
        };
        assert!((skew_s[1] - 0.033).abs() < 1e-7);
        // another camera of the same episode has no column: the identity
        assert_eq!(
            t.camera_frames("/camera/wrist", 9).unwrap(),
            CameraFrames::Native
        );
        // an index past the camera's images, a fraction, a decrease, a negative skew
        let err = t.camera_frames(cam, 2).unwrap_err().to_string();
        assert!(
            err.contains("frame_index' at target frame 4 is 2") && err.contains("2 images"),
            "{err}"
        );
        let mut bad = t.clone();
        bad.native[1].values[2] = 0.5;
        assert!(
            bad.camera_frames(cam, 3)
                .unwrap_err()
                .to_string()
                .contains("target frame 2")
        );
        let mut bad = t.clone();
        bad.native[1].values[4] = 0.0;
        let err = bad.camera_frames(cam, 3).unwrap_err().to_string();
        assert!(
            err.contains("decreases at target frame 4 (1 then 0)"),
            "{err}"
        );
        let mut bad = t.clone();
        bad.native[2].values[0] = -1.0;
        assert!(
            bad.camera_frames(cam, 3)
                .unwrap_err()
                .to_string()
                .contains("skew_s' at target frame 0")
        );
        let mut bad = t;
        bad.native[2].width = 2;
        bad.native[2].values.extend([0.0; 6]);
        assert!(
            bad.camera_frames(cam, 3)
                .unwrap_err()
                .to_string()
                .contains("width 2")
        );
    }
}
