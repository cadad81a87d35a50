//! DROID as RLDS (FORMATS.md §5): TFRecord shards (`droid-train.tfrecord-00000-of-02048`, …)
//! directly under the root, one `tf.train.Example` per episode, read without TensorFlow
//! (`wamdata_media::tfrecord` for the framing with both masked CRC-32Cs checked,
//! `wamdata_media::example` for the message).
//!
//! - **Listing** walks each shard's framing: it reads the 12-byte header of every record (length
//!   and its CRC) and seeks over the payload, so it never reads an episode's data. A record whose
//!   length CRC fails is listed as a reject (`ingest.bad_checksum`) and the listing resumes at
//!   the next intact record (`wamdata_media::tfrecord::resync`: a valid length CRC and a valid
//!   payload CRC), so one damaged length field hides no other episode; a record whose length is
//!   over the bound or that runs past the end of the file ends the shard's framing
//!   (`ingest.absurd_size`, `ingest.truncated_file`). Each reject names the file and the record,
//!   and the records before it still read. Handles carry the native id `<shard file>#<record index>`
//!   until the record is read.
//! - **Reading** one record checks its payload CRC (`ingest.bad_checksum` naming the file and
//!   the record; the other records of the file are unaffected), parses the Example and takes the
//!   native id from `episode_metadata/file_path`. The step count is the length of `steps/is_first`
//!   (which must mark step 0; `steps/is_last`, when present, the last step). Every per-step
//!   numeric feature under `steps/` (float and int64 lists whose length is a multiple of the step
//!   count) becomes a native field under its flattened key (`steps/observation/cartesian_position`
//!   width 6, `steps/action_dict/gripper_position` width 1, `steps/is_first`, …). DROID RLDS has
//!   no per-step timestamp: step `i` is at `i / native_fps` (15 Hz unless the config says
//!   otherwise), resampled on those times to the target fps. `episode_metadata/success` (1 when
//!   the file path holds `/success/`, 0 for `/failure/`, absent otherwise) is added as a
//!   constant field, since the episode table has no column for it.
//! - **Language**: the first non-empty value of `steps/language_instruction`, else `_2`, else
//!   `_3` (constant within an episode in DROID).
//! - **Cameras** are the JPEG bytes lists `steps/observation/<name>` (one image per step): the
//!   first JPEG's header gives the size and the image is decoded once as a probe. The episode
//!   table references the record in place (`StreamRef::ImageSequence`, container `tfrecord`,
//!   `byte_offset` the record's first byte, `byte_len` the framed record, `feature` the full key),
//!   so curation decodes the images without a copy.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use wamdata_manifests::episode::{CameraRef, CameraRole, StreamRef};
use wamdata_manifests::index_map::IndexMap;
use wamdata_manifests::reason::Reason;
use wamdata_media::example::{Example, feature::Kind};
use wamdata_media::tfrecord::{
    FOOTER_LEN, HEADER_LEN, RecordSpan, TfRecordErrorKind, masked_crc32c, read_record_at,
};

use crate::config::Common;
use crate::source::{
    EpisodeHandle, EpisodeParts, EpisodeReject, Field, IngestedEpisode, Locator, NativeSignals,
    Source, SourceError, assemble,
};

/// DROID's native control rate.
pub const NATIVE_FPS: f64 = 15.0;
/// The most steps one episode may hold (DROID episodes have hundreds to a few thousand).
pub const MAX_STEPS: usize = 1_000_000;
/// The largest record (one episode) read: 1 GiB.
pub const MAX_RECORD_LEN: u64 = wamdata_media::tfrecord::DEFAULT_MAX_RECORD_LEN;
/// The largest width or height of a camera image probed (DROID's are 320×180).
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// The native field derived from `episode_metadata/file_path` (1 success, 0 failure).
pub const SUCCESS_FIELD: &str = "episode_metadata/success";
/// The feature whose length is the step count.
const STEP_COUNT_FEATURE: &str = "steps/is_first";
/// The episode's native id.
const FILE_PATH_FEATURE: &str = "episode_metadata/file_path";
/// The language features, in order of preference.
const LANGUAGE_FEATURES: [&str; 3] = [
    "steps/language_instruction",
    "steps/language_instruction_2",
    "steps/language_instruction_3",
];

/// The DROID RLDS source (see the module docs).
pub struct DroidRldsSource {
    pub(crate) common: Common,
    pub(crate) root: PathBuf,
    pub(crate) index_map: IndexMap,
    pub(crate) cameras: Vec<(CameraRole, String, String)>,
    pub(crate) embodiment: String,
    pub(crate) native_fps: f64,
    pub(crate) sub_dataset: String,
}

/// Is `name` a TFRecord shard (`*.tfrecord`, `*.tfrecord-00000-of-02048`)?
fn is_shard(name: &str) -> bool {
    name.contains(".tfrecord") && !name.ends_with(".tmp") && !name.starts_with('.')
}

/// The handle id of record `index` of shard `file`.
fn record_id(file: &str, index: u64) -> String {
    format!("{file}#{index}")
}

impl DroidRldsSource {
    /// The shard files directly under the root, sorted by name.
    fn shards(&self) -> Result<Vec<String>, SourceError> {
        let rd = std::fs::read_dir(&self.root).map_err(|e| {
            SourceError::new(
                &self.common.name,
                &self.root.display().to_string(),
                &format!("cannot list the root ({e}); it should hold the RLDS *.tfrecord-* shards"),
            )
        })?;
        let mut out: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| is_shard(n))
            .collect();
        out.sort();
        if out.is_empty() {
            return Err(SourceError::new(
                &self.common.name,
                &self.root.display().to_string(),
                "no TFRecord shards (*.tfrecord*) in the root; point 'root' at the RLDS version \
                 directory (droid/1.0.1)",
            ));
        }
        Ok(out)
    }

    /// The handles of one shard, by walking its framing (headers only).
    fn list_shard(&self, file: &str, out: &mut Vec<EpisodeHandle>) {
        let path = self.root.join(file);
        let path_s = path.display().to_string();
        let broken = |index: u64, reason: Reason, field: String, message: String| {
            EpisodeHandle::broken(
                record_id(file, index),
                self.sub_dataset.clone(),
                reason,
                &path_s,
                &field,
                message,
            )
        };
        let opened = File::open(&path).and_then(|f| Ok((f.metadata()?.len(), f)));
        let (file_len, mut f) = match opened {
            Ok(x) => x,
            Err(e) => {
                out.push(broken(
                    0,
                    Reason::UnreadableTable,
                    "<file>".into(),
                    format!("cannot open the shard: {e}"),
                ));
                return;
            }
        };
        let mut pos: u64 = 0;
        let mut index: u64 = 0;
        while pos < file_len {
            let field = format!("record {index}");
            let mut header = [0u8; HEADER_LEN as usize];
            let got = f
                .seek(SeekFrom::Start(pos))
                .and_then(|_| read_full(&mut f, &mut header));
            let got = match got {
                Ok(n) => n as u64,
                Err(e) => {
                    out.push(broken(
                        index,
                        Reason::UnreadableTable,
                        field,
                        format!("reading the record header at byte {pos}: {e}"),
                    ));
                    return;
                }
            };
            if got < HEADER_LEN {
                out.push(broken(
                    index,
                    Reason::TruncatedFile,
                    field,
                    format!(
                        "the file ends {got} bytes into the record header at byte {pos}; the \
                         records before it are listed"
                    ),
                ));
                return;
            }
            let len_bytes: [u8; 8] = header[..8].try_into().unwrap_or_default();
            let stored = u32::from_le_bytes(header[8..].try_into().unwrap_or_default());
            let computed = masked_crc32c(&len_bytes);
            if stored != computed {
                // the framing is lost here: look for the next intact record, so that one damaged
                // length field does not hide the rest of the shard
                let next =
                    wamdata_media::tfrecord::resync(&mut f, pos + 1, file_len, MAX_RECORD_LEN)
                        .ok()
                        .flatten();
                let after = match next {
                    Some(q) => format!(
                        "the next intact record starts at byte {q}: the records from there are \
                         listed (the damaged bytes count as this one record)"
                    ),
                    None => "no intact record follows: the rest of the shard cannot be read".into(),
                };
                out.push(broken(
                    index,
                    Reason::BadChecksum,
                    field,
                    format!(
                        "record {index} at byte {pos}: length crc mismatch (stored {stored:#010x}, \
                         computed {computed:#010x}); {after}"
                    ),
                ));
                match next {
                    Some(q) => {
                        pos = q;
                        index += 1;
                        continue;
                    }
                    None => return,
                }
            }
            let len = u64::from_le_bytes(len_bytes);
            if len > MAX_RECORD_LEN {
                out.push(broken(
                    index,
                    Reason::AbsurdSize,
                    field,
                    format!(
                        "record {index} at byte {pos} declares {len} bytes, beyond the bound of \
                         {MAX_RECORD_LEN}; the rest of the shard cannot be read"
                    ),
                ));
                return;
            }
            let end = pos + HEADER_LEN + len + FOOTER_LEN;
            if end > file_len {
                out.push(broken(
                    index,
                    Reason::TruncatedFile,
                    field,
                    format!(
                        "record {index} at byte {pos} needs {} bytes but the file ends after {}",
                        HEADER_LEN + len + FOOTER_LEN,
                        file_len - pos
                    ),
                ));
                return;
            }
            out.push(EpisodeHandle {
                native_id: record_id(file, index),
                sub_dataset: self.sub_dataset.clone(),
                locator: Locator::DroidRlds {
                    file: file.to_string(),
                    record_index: index,
                    span: RecordSpan {
                        offset: pos + HEADER_LEN,
                        len,
                    },
                },
            });
            pos = end;
            index += 1;
        }
    }
}

/// Reads until `buf` is full or EOF; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

impl Source for DroidRldsSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let mut out = Vec::new();
        for file in self.shards()? {
            self.list_shard(&file, &mut out);
        }
        Ok(Box::new(out.into_iter()))
    }

    fn read(&self, h: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject> {
        if let Some(r) = h.broken_reject() {
            return Err(r);
        }
        let Locator::DroidRlds {
            file,
            record_index,
            span,
        } = &h.locator
        else {
            return Err(h.reject(
                Reason::InvalidMetadata,
                "<handle>",
                "<handle>",
                "not a DROID RLDS episode handle".into(),
            ));
        };
        let path = crate::source::resolve_under(h, &self.root, file, "<file>")?;
        let ex = read_example(h, &path, *record_index, *span)?;
        let file_s = path.display().to_string();
        // from here on the episode is named by its own file path
        let native_id = native_id(h, &ex, &file_s)?;
        let h = &EpisodeHandle {
            native_id,
            ..h.clone()
        };
        let native = native_signals(h, &ex, &file_s, self.native_fps)?;
        crate::source::check_required(h, &file_s, &self.index_map, &native)?;
        let n = native.timestamps.len();
        let language = language(h, &ex, &file_s)?;
        let mut cameras = Vec::with_capacity(self.cameras.len());
        for (role, _role_name, name) in &self.cameras {
            let feature = camera_feature(name);
            let (width, height) = probe_images(h, &ex, &file_s, &feature, n)?;
            cameras.push(CameraRef {
                role: *role,
                name: name.clone(),
                uri: file_s.clone(),
                stream: StreamRef::ImageSequence {
                    container: "tfrecord".into(),
                    record_index: *record_index,
                    byte_offset: span.record_start(),
                    byte_len: HEADER_LEN + span.len + FOOTER_LEN,
                    feature,
                },
                codec: "jpeg".into(),
                width,
                height,
                num_frames: n as u64,
                start_s: 0.0,
                end_s: n as f64 / self.native_fps,
            });
        }
        drop(ex);
        assemble(
            EpisodeParts {
                common: &self.common,
                handle: h,
                embodiment: self.embodiment.clone(),
                native_fps: self.native_fps,
                language,
                cameras,
                native_signal_uri: file_s.clone(),
                index_map: &self.index_map,
                signal_file: file_s,
            },
            native,
        )
    }
}

/// The full feature key of a configured camera name (`exterior_image_1_left` →
/// `steps/observation/exterior_image_1_left`; a name starting with `steps/` is the key).
pub fn camera_feature(name: &str) -> String {
    if name.starts_with("steps/") {
        name.to_string()
    } else {
        format!("steps/observation/{name}")
    }
}

/// Reads record `index` of `path` at `span` (both CRCs checked) and parses it.
fn read_example(
    h: &EpisodeHandle,
    path: &Path,
    index: u64,
    span: RecordSpan,
) -> Result<Example, EpisodeReject> {
    let file_s = path.display().to_string();
    let field = format!("record {index}");
    let mut f = File::open(path).map_err(|e| {
        let reason = if e.kind() == std::io::ErrorKind::NotFound {
            Reason::MissingFile
        } else {
            Reason::UnreadableTable
        };
        h.reject(
            reason,
            &file_s,
            "<file>",
            format!("cannot open the shard: {e}"),
        )
    })?;
    let payload = read_record_at(&mut f, span).map_err(|e| {
        let reason = match &e.kind {
            TfRecordErrorKind::BadLengthCrc { .. } | TfRecordErrorKind::BadPayloadCrc { .. } => {
                Reason::BadChecksum
            }
            TfRecordErrorKind::Truncated { .. } => Reason::TruncatedFile,
            TfRecordErrorKind::TooLong { .. } => Reason::AbsurdSize,
            TfRecordErrorKind::SpanMismatch { .. } => Reason::SchemaMismatch,
            _ => Reason::UnreadableTable,
        };
        h.reject(
            reason,
            &file_s,
            &field,
            format!(
                "record {index} at byte {}: {}; the other records of the shard are unaffected",
                e.offset, e.kind
            ),
        )
    })?;
    Example::parse(&payload).map_err(|e| {
        h.reject(
            Reason::UnreadableTable,
            &file_s,
            &field,
            format!("record {index} is not a tf.train.Example: {e}"),
        )
    })
}

/// The episode's native id: `episode_metadata/file_path`.
fn native_id(h: &EpisodeHandle, ex: &Example, file: &str) -> Result<String, EpisodeReject> {
    let values = match ex.feature(FILE_PATH_FEATURE).map(|f| f.kind.as_ref()) {
        None => {
            return Err(h.reject(
                Reason::MissingField,
                file,
                FILE_PATH_FEATURE,
                "the record has no file path, which names the episode".into(),
            ));
        }
        Some(Some(Kind::BytesList(b))) => &b.value,
        Some(_) => {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                FILE_PATH_FEATURE,
                "is not a bytes list".into(),
            ));
        }
    };
    let first = values.first().map(Vec::as_slice).unwrap_or_default();
    match std::str::from_utf8(first).map(str::trim) {
        Ok(s) if !s.is_empty() => Ok(s.to_string()),
        Ok(_) => Err(h.reject(
            Reason::InvalidMetadata,
            file,
            FILE_PATH_FEATURE,
            "is empty; it names the episode".into(),
        )),
        Err(e) => Err(h.reject(
            Reason::InvalidMetadata,
            file,
            FILE_PATH_FEATURE,
            format!("is not UTF-8: {e}"),
        )),
    }
}

/// The per-step values of a numeric feature as `f64`, or `None` for bytes / empty features.
fn numeric(kind: Option<&Kind>) -> Option<Vec<f64>> {
    match kind? {
        Kind::FloatList(l) if !l.value.is_empty() => {
            Some(l.value.iter().map(|&v| f64::from(v)).collect())
        }
        Kind::Int64List(l) if !l.value.is_empty() => {
            Some(l.value.iter().map(|&v| v as f64).collect())
        }
        _ => None,
    }
}

/// The step count, the fixed-rate timestamps and every per-step numeric feature.
fn native_signals(
    h: &EpisodeHandle,
    ex: &Example,
    file: &str,
    native_fps: f64,
) -> Result<NativeSignals, EpisodeReject> {
    let first = match ex.feature(STEP_COUNT_FEATURE).map(|f| f.kind.as_ref()) {
        None => {
            return Err(h.reject(
                Reason::MissingField,
                file,
                STEP_COUNT_FEATURE,
                "the record has no step markers (an RLDS episode has one per step)".into(),
            ));
        }
        Some(Some(Kind::Int64List(l))) => &l.value,
        Some(_) => {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                STEP_COUNT_FEATURE,
                "is not an int64 list".into(),
            ));
        }
    };
    let n = first.len();
    if n == 0 {
        return Err(h.reject(
            Reason::TooShort,
            file,
            STEP_COUNT_FEATURE,
            "the episode has no steps".into(),
        ));
    }
    if n > MAX_STEPS {
        return Err(h.reject(
            Reason::AbsurdSize,
            file,
            STEP_COUNT_FEATURE,
            format!("{n} steps is beyond the bound of {MAX_STEPS}"),
        ));
    }
    if first[0] != 1 {
        return Err(h.reject(
            Reason::SchemaMismatch,
            file,
            STEP_COUNT_FEATURE,
            format!("step 0 has is_first = {}, 1 expected", first[0]),
        ));
    }
    if let Some(k) = first.iter().skip(1).position(|&v| v != 0) {
        return Err(h.reject(
            Reason::SchemaMismatch,
            file,
            STEP_COUNT_FEATURE,
            format!(
                "step {} is marked first too; a record holds one episode",
                k + 1
            ),
        ));
    }
    let mut fields: BTreeMap<String, Field> = BTreeMap::new();
    for (key, feature) in ex.features.iter().flat_map(|f| &f.feature) {
        if !key.starts_with("steps/") {
            continue;
        }
        let Some(values) = numeric(feature.kind.as_ref()) else {
            continue;
        };
        if !values.len().is_multiple_of(n) {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                key,
                format!(
                    "has {} values, not a whole number per step of the episode's {n} steps",
                    values.len()
                ),
            ));
        }
        fields.insert(
            key.clone(),
            Field {
                width: values.len() / n,
                values,
            },
        );
    }
    for marker in [STEP_COUNT_FEATURE, "steps/is_last", "steps/is_terminal"] {
        if let Some(f) = fields.get(marker)
            && f.width != 1
        {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                marker,
                format!("has {} values per step, 1 expected", f.width),
            ));
        }
    }
    if let Some(last) = fields.get("steps/is_last")
        && last.values[n - 1] != 1.0
    {
        return Err(h.reject(
            Reason::SchemaMismatch,
            file,
            "steps/is_last",
            format!(
                "the last step ({}) has is_last = {}, 1 expected",
                n - 1,
                last.values[n - 1]
            ),
        ));
    }
    let path = ex
        .get_bytes(FILE_PATH_FEATURE)
        .and_then(|v| v.first())
        .map(|b| String::from_utf8_lossy(b).into_owned())
        .unwrap_or_default();
    let success = if path.contains("/success/") {
        Some(1.0)
    } else if path.contains("/failure/") {
        Some(0.0)
    } else {
        None
    };
    if let Some(s) = success {
        fields.insert(
            SUCCESS_FIELD.into(),
            Field {
                width: 1,
                values: vec![s; n],
            },
        );
    }
    let timestamps = (0..n).map(|i| i as f64 / native_fps).collect();
    Ok(NativeSignals { timestamps, fields })
}

/// The first non-empty language instruction.
fn language(h: &EpisodeHandle, ex: &Example, file: &str) -> Result<String, EpisodeReject> {
    for key in LANGUAGE_FEATURES {
        let Some(values) = ex.get_bytes(key) else {
            continue;
        };
        for v in values {
            let s = std::str::from_utf8(v).map_err(|e| {
                h.reject(
                    Reason::InvalidMetadata,
                    file,
                    key,
                    format!("is not UTF-8: {e}"),
                )
            })?;
            let s = s.trim();
            if !s.is_empty() {
                return Ok(s.to_string());
            }
        }
    }
    Ok(String::new())
}

/// Checks a camera's images (one JPEG per step) and returns the first one's size.
fn probe_images(
    h: &EpisodeHandle,
    ex: &Example,
    file: &str,
    feature: &str,
    n: usize,
) -> Result<(u32, u32), EpisodeReject> {
    let images = match ex.feature(feature).map(|f| f.kind.as_ref()) {
        None => {
            return Err(h.reject(
                Reason::MissingField,
                file,
                feature,
                "the camera's image feature is not in the record".into(),
            ));
        }
        Some(Some(Kind::BytesList(b))) => &b.value,
        Some(_) => {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                feature,
                "is not a bytes list of JPEG images".into(),
            ));
        }
    };
    if images.len() != n {
        return Err(h.reject(
            Reason::SchemaMismatch,
            file,
            feature,
            format!("has {} images for {n} steps", images.len()),
        ));
    }
    let first = &images[0];
    let Some((w, hgt)) = jpeg_size(first) else {
        return Err(h.reject(
            Reason::UnprobeableVideo,
            file,
            feature,
            "the first image is not a JPEG (no SOI and frame header)".into(),
        ));
    };
    if w == 0 || hgt == 0 || w > MAX_IMAGE_SIDE || hgt > MAX_IMAGE_SIDE {
        return Err(h.reject(
            Reason::AbsurdSize,
            file,
            feature,
            format!("the first image declares {w}x{hgt}; each side must be 1..={MAX_IMAGE_SIDE}"),
        ));
    }
    let (dw, dh, _) = wamdata_media::jpeg::decode_jpeg(first).map_err(|e| {
        h.reject(
            Reason::UnprobeableVideo,
            file,
            feature,
            format!("the first image does not decode: {e}"),
        )
    })?;
    if (dw, dh) != (w, hgt) {
        return Err(h.reject(
            Reason::UnprobeableVideo,
            file,
            feature,
            format!("the first image's header says {w}x{hgt} but it decodes to {dw}x{dh}"),
        ));
    }
    Ok((w, hgt))
}

/// The `(width, height)` a JPEG's frame header (SOF0–SOF15 but DHT, JPG, DAC) declares, read
/// from the markers without decoding anything; `None` if the bytes are not a JPEG.
pub fn jpeg_size(b: &[u8]) -> Option<(u32, u32)> {
    if b.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut i = 2usize;
    loop {
        if *b.get(i)? != 0xFF {
            return None;
        }
        while *b.get(i)? == 0xFF {
            i += 1;
        }
        let marker = *b.get(i)?;
        i += 1;
        match marker {
            0x01 | 0xD0..=0xD8 => continue,
            0xD9 | 0xDA => return None, // end of image or start of scan before any frame header
            _ => {}
        }
        let len = usize::from(u16::from_be_bytes([*b.get(i)?, *b.get(i + 1)?]));
        if len < 2 {
            return None;
        }
        if matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC) {
            let seg = b.get(i + 2..i + len)?;
            let height = u16::from_be_bytes([*seg.get(1)?, *seg.get(2)?]);
            let width = u16::from_be_bytes([*seg.get(3)?, *seg.get(4)?]);
            return Some((u32::from(width), u32::from(height)));
        }
        i = i.checked_add(len)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SubDatasetRule;
    use wamdata_manifests::episode::SourceType;
    use wamdata_manifests::rotation::{self, EulerConvention};
    use wamdata_media::example::ExampleBuilder;
    use wamdata_media::jpeg::encode_jpeg;
    use wamdata_media::tfrecord::TfRecordWriter;

    fn jpeg(w: u32, h: u32, shade: u8) -> Vec<u8> {
        let px: Vec<u8> = (0..w * h * 3)
            .map(|i| (i as u8).wrapping_mul(7) ^ shade)
            .collect();
        encode_jpeg(&px, w, h, 80).unwrap()
    }

    /// The pose of step `i` of episode `k` (xyz + extrinsic Euler xyz).
    fn pose(k: usize, i: usize) -> [f32; 6] {
        let t = i as f32 / 15.0;
        [
            0.4 + 0.01 * k as f32 + 0.05 * t,
            -0.1 + 0.02 * t,
            0.3 - 0.01 * t,
            0.1 + 0.2 * t,
            -0.3 + 0.1 * t,
            0.5 * t,
        ]
    }

    fn path_of(k: usize) -> String {
        let outcome = if k.is_multiple_of(2) {
            "success"
        } else {
            "failure"
        };
        format!("/nfs/droid/raw/LAB/{outcome}/2023-07-07/ep_{k}/trajectory.h5")
    }

    fn example(k: usize, n: usize) -> ExampleBuilder {
        let img = jpeg(32, 18, k as u8);
        let cart: Vec<f32> = (0..n).flat_map(|i| pose(k, i)).collect();
        let grip: Vec<f32> = (0..n).map(|i| i as f32 / n as f32).collect();
        let mut b = ExampleBuilder::new()
            .bytes(FILE_PATH_FEATURE, vec![path_of(k).into_bytes()])
            .ints(
                "steps/is_first",
                (0..n).map(|i| i64::from(i == 0)).collect(),
            )
            .ints(
                "steps/is_last",
                (0..n).map(|i| i64::from(i + 1 == n)).collect(),
            )
            .bytes("steps/language_instruction", vec![Vec::new(); n])
            .bytes(
                "steps/language_instruction_2",
                vec![b"Put the marker in the cup".to_vec(); n],
            )
            .floats("steps/observation/cartesian_position", cart.clone())
            .floats("steps/action_dict/cartesian_position", cart)
            .floats("steps/observation/gripper_position", grip.clone())
            .floats("steps/action_dict/gripper_position", grip)
            .floats("steps/action", vec![0.0; 7 * n])
            .floats("episode_metadata/extrinsics_exterior_cam_1", vec![0.0; 6]);
        for c in [
            "exterior_image_1_left",
            "exterior_image_2_left",
            "wrist_image_left",
        ] {
            b = b.bytes(format!("steps/observation/{c}"), vec![img.clone(); n]);
        }
        b
    }

    fn shard(records: &[Vec<u8>]) -> Vec<u8> {
        let mut w = TfRecordWriter::new(Vec::new());
        for r in records {
            w.write_record(r).unwrap();
        }
        w.finish().unwrap()
    }

    fn source(root: &Path) -> DroidRldsSource {
        DroidRldsSource {
            common: Common {
                name: "droid".into(),
                source_type: SourceType::Real,
                root: root.display().to_string(),
                target_fps: 10.0,
                frame: "droid_robot_base".into(),
                sub_dataset: SubDatasetRule::Fixed("droid".into()),
            },
            root: root.to_path_buf(),
            index_map: crate::presets::preset("droid.rlds.v1").unwrap().unwrap(),
            cameras: vec![
                (
                    CameraRole::Head,
                    "head".into(),
                    "exterior_image_1_left".into(),
                ),
                (
                    CameraRole::Other,
                    "exterior_2".into(),
                    "exterior_image_2_left".into(),
                ),
                (
                    CameraRole::RightWrist,
                    "wrist_right".into(),
                    "wrist_image_left".into(),
                ),
            ],
            embodiment: "franka".into(),
            native_fps: NATIVE_FPS,
            sub_dataset: "droid".into(),
        }
    }

    type Outcome = Result<IngestedEpisode, EpisodeReject>;

    fn ingest_all(src: &DroidRldsSource) -> Vec<(EpisodeHandle, Outcome)> {
        src.episodes()
            .unwrap()
            .map(|h| {
                let r = src.read(&h);
                (h, r)
            })
            .collect()
    }

    const SHARD: &str = "droid-train.tfrecord-00000-of-00001";

    fn write_shard(dir: &Path, records: &[Vec<u8>]) -> PathBuf {
        let p = dir.join(SHARD);
        std::fs::write(&p, shard(records)).unwrap();
        p
    }

    #[test]
    fn episodes_read_with_slots_cameras_and_language() {
        let dir = tempfile::tempdir().unwrap();
        let n = 30;
        let records: Vec<Vec<u8>> = (0..3).map(|k| example(k, n).encode_to_vec()).collect();
        write_shard(dir.path(), &records);
        let src = source(dir.path());
        let got = ingest_all(&src);
        assert_eq!(got.len(), 3);
        let mut offset = 0u64;
        for (k, (h, r)) in got.iter().enumerate() {
            assert_eq!(h.native_id, format!("{SHARD}#{k}"));
            let ep = r.as_ref().unwrap_or_else(|e| panic!("{e}"));
            let rec = &ep.record;
            assert_eq!(rec.native_id, path_of(k));
            assert_eq!(
                rec.episode_id,
                wamdata_manifests::id::EpisodeId::derive("droid", &path_of(k)).unwrap()
            );
            assert_eq!(rec.num_frames, n as u64);
            assert_eq!(rec.num_target_frames, 20); // 2 s at 10 Hz
            assert_eq!(rec.native_fps, 15.0);
            assert_eq!(rec.language, "Put the marker in the cup");
            assert_eq!(rec.embodiment, "franka");
            assert_eq!(rec.cameras.len(), 3);
            let head = &rec.cameras[0];
            assert_eq!(head.role, CameraRole::Head);
            assert_eq!(head.name, "exterior_image_1_left");
            assert_eq!((head.width, head.height), (32, 18));
            assert_eq!(head.codec, "jpeg");
            assert_eq!(head.end_s, 2.0);
            let len = records[k].len() as u64 + HEADER_LEN + FOOTER_LEN;
            assert_eq!(
                head.stream,
                StreamRef::ImageSequence {
                    container: "tfrecord".into(),
                    record_index: k as u64,
                    byte_offset: offset,
                    byte_len: len,
                    feature: "steps/observation/exterior_image_1_left".into(),
                }
            );
            offset += len;
            assert!(rec.native_fields.contains(&SUCCESS_FIELD.to_string()));
            assert!(
                !rec.native_fields
                    .iter()
                    .any(|f| f.starts_with("episode_metadata/extrinsics"))
            );
            let s = &ep.signals;
            for (f, &i) in s.native_index.iter().enumerate() {
                assert_eq!(i as usize, 3 * f / 2, "15 → 10 Hz, ties to the earlier");
                let p = pose(k, i as usize);
                let st = &s.state[f];
                for c in 0..3 {
                    assert!((st[34 + c] - p[c]).abs() < 1e-6);
                }
                let m = rotation::euler_to_matrix(
                    [f64::from(p[3]), f64::from(p[4]), f64::from(p[5])],
                    EulerConvention::EXTRINSIC_XYZ,
                )
                .unwrap();
                let r6 = rotation::matrix_to_rot6(&m);
                for c in 0..6 {
                    assert!((f64::from(st[37 + c]) - r6[c]).abs() < 1e-5);
                }
                assert!((st[43] - i as f32 / n as f32).abs() < 1e-6);
                assert_eq!(
                    s.action_mask[f].indices().collect::<Vec<_>>(),
                    (34..44).collect::<Vec<_>>()
                );
            }
            let success = s.native.iter().find(|c| c.name == SUCCESS_FIELD).unwrap();
            assert_eq!(
                success.values[0],
                if k.is_multiple_of(2) { 1.0 } else { 0.0 }
            );
        }
    }

    #[test]
    fn a_bad_payload_crc_rejects_that_record_only() {
        let dir = tempfile::tempdir().unwrap();
        let records: Vec<Vec<u8>> = (0..3).map(|k| example(k, 15).encode_to_vec()).collect();
        let p = write_shard(dir.path(), &records);
        let mut bytes = std::fs::read(&p).unwrap();
        let second = (records[0].len() as u64 + HEADER_LEN + FOOTER_LEN + HEADER_LEN) as usize;
        bytes[second + 40] ^= 0x10;
        std::fs::write(&p, &bytes).unwrap();
        let got = ingest_all(&source(dir.path()));
        assert_eq!(got.len(), 3);
        assert!(got[0].1.is_ok() && got[2].1.is_ok());
        let e = got[1].1.as_ref().unwrap_err();
        assert_eq!(e.reason, Reason::BadChecksum, "{e}");
        assert_eq!(e.native_id, format!("{SHARD}#1"));
        assert_eq!(e.field, "record 1");
        assert!(e.file.ends_with(SHARD), "{e}");
        assert!(e.message.contains("payload crc mismatch"), "{e}");
    }

    #[test]
    fn broken_framing_lists_the_good_records_then_one_reject() {
        let dir = tempfile::tempdir().unwrap();
        let records: Vec<Vec<u8>> = (0..2).map(|k| example(k, 15).encode_to_vec()).collect();
        let p = write_shard(dir.path(), &records);
        let good = std::fs::read(&p).unwrap();
        let second = records[0].len() + 16;
        // a flipped length byte of record 1
        let mut bytes = good.clone();
        bytes[second] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let got = ingest_all(&source(dir.path()));
        assert_eq!(got.len(), 2);
        assert!(got[0].1.is_ok());
        let e = got[1].1.as_ref().unwrap_err();
        assert_eq!(
            (e.reason, e.field.as_str()),
            (Reason::BadChecksum, "record 1")
        );
        // cut inside record 1
        std::fs::write(&p, &good[..good.len() - 5]).unwrap();
        let got = ingest_all(&source(dir.path()));
        let e = got[1].1.as_ref().unwrap_err();
        assert_eq!(e.reason, Reason::TruncatedFile, "{e}");
        assert!(got[0].1.is_ok());
    }

    fn check(example: ExampleBuilder, reason: Reason, field: &str) {
        let dir = tempfile::tempdir().unwrap();
        write_shard(dir.path(), &[example.encode_to_vec()]);
        let got = ingest_all(&source(dir.path()));
        let e = got[0].1.as_ref().unwrap_err();
        assert_eq!((e.reason, e.field.as_str()), (reason, field), "{e}");
        assert!(!e.message.is_empty() && e.file.ends_with(SHARD));
    }

    #[test]
    fn broken_records_are_rejects_with_one_reason_each() {
        let n = 15;
        check(
            example(0, n).bytes(FILE_PATH_FEATURE, vec![]),
            Reason::InvalidMetadata,
            FILE_PATH_FEATURE,
        );
        check(
            example(0, n).floats("steps/observation/cartesian_position", vec![0.0; 6 * n + 1]),
            Reason::SchemaMismatch,
            "steps/observation/cartesian_position",
        );
        check(
            example(0, n).floats("steps/action_dict/cartesian_position", vec![0.0; 3 * n]),
            Reason::SchemaMismatch,
            "steps/action_dict/cartesian_position",
        );
        check(
            example(0, n).floats("steps/action_dict/gripper_position", vec![f32::NAN; n]),
            Reason::NonFiniteValue,
            "steps/action_dict/gripper_position",
        );
        check(
            example(0, n).bytes(
                "steps/observation/wrist_image_left",
                vec![b"nope".to_vec(); n],
            ),
            Reason::UnprobeableVideo,
            "steps/observation/wrist_image_left",
        );
        check(
            example(0, n).bytes(
                "steps/observation/exterior_image_1_left",
                vec![jpeg(8, 8, 0); n - 1],
            ),
            Reason::SchemaMismatch,
            "steps/observation/exterior_image_1_left",
        );
        check(
            example(0, n).ints("steps/is_first", vec![0; n]),
            Reason::SchemaMismatch,
            "steps/is_first",
        );
        check(
            example(0, n).ints("steps/is_first", vec![]),
            Reason::TooShort,
            "steps/is_first",
        );
        check(
            example(0, n).bytes("steps/language_instruction", vec![vec![0xff, 0xfe]; n]),
            Reason::InvalidMetadata,
            "steps/language_instruction",
        );
        let dir = tempfile::tempdir().unwrap();
        write_shard(dir.path(), &[b"not an example \xff\xff\xff".to_vec()]);
        let got = ingest_all(&source(dir.path()));
        assert_eq!(
            got[0].1.as_ref().unwrap_err().reason,
            Reason::UnreadableTable
        );
    }

    #[test]
    fn an_empty_root_is_a_source_error() {
        let dir = tempfile::tempdir().unwrap();
        let e = source(dir.path()).episodes().err().unwrap().to_string();
        assert!(e.contains("no TFRecord shards"), "{e}");
    }

    #[test]
    fn jpeg_size_reads_the_frame_header() {
        assert_eq!(jpeg_size(&jpeg(40, 24, 3)), Some((40, 24)));
        assert_eq!(jpeg_size(b""), None);
        assert_eq!(jpeg_size(&[0xFF, 0xD8, 0xFF]), None);
        assert_eq!(jpeg_size(&[0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x01]), None);
        let j = jpeg(16, 16, 0);
        for cut in 0..j.len() {
            let _ = jpeg_size(&j[..cut]);
        }
    }

    /// Every handle of a shard with flipped or cut bytes ends as an episode or a reject, and
    /// nothing panics.
    #[test]
    fn flipped_and_truncated_bytes_never_panic() {
        let dir = tempfile::tempdir().unwrap();
        let records: Vec<Vec<u8>> = (0..2).map(|k| example(k, 6).encode_to_vec()).collect();
        let good = shard(&records);
        let p = dir.path().join(SHARD);
        let src = source(dir.path());
        let mut rng: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let run = |bytes: &[u8]| {
            std::fs::write(&p, bytes).unwrap();
            let got = ingest_all(&src);
            for (_, r) in &got {
                if let Err(e) = r {
                    assert!(!e.message.is_empty() && !e.field.is_empty());
                }
            }
        };
        for _ in 0..300 {
            let mut bytes = good.clone();
            for _ in 0..(next() % 4 + 1) {
                let i = (next() % bytes.len() as u64) as usize;
                bytes[i] ^= 1 << (next() % 8);
            }
            run(&bytes);
        }
        // flipped payload bytes with the CRCs recomputed: the parser sees the damage
        for _ in 0..300 {
            let mut rec = records[0].clone();
            for _ in 0..(next() % 4 + 1) {
                let i = (next() % rec.len() as u64) as usize;
                rec[i] ^= 1 << (next() % 8);
            }
            run(&shard(&[rec, records[1].clone()]));
        }
        for cut in (0..good.len()).step_by(97).chain([good.len() - 1]) {
            run(&good[..cut]);
        }
    }
}
