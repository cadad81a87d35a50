//! The shard writer: mixture plan + episode manifest → shard set (docs/shard-format.md).
//!
//! For every selected episode, each camera the canvas uses is decoded once, front to back,
//! through `wamdata_media::frames` (a video range — reached by seeking when it starts inside a
//! shared file —, the JPEGs of a DROID-style TFRecord record, or a bag's image topic), resized
//! to the view's cover size on the way, and for every target frame `k` of every
//! kept segment the image of each camera that frame shows is composed into the canvas
//! ([`crate::canvas`]) and encoded by the configured frame codec (by default H.264, one stream per
//! phase of the video stride, [`crate::h264`]; or one JPEG per frame), next to the frame's 80-D
//! action, state and masks.
//! The image is the native frame `native_index[k]`, or, for a camera that keeps its own images
//! (a ROS bag on a signal or rate clock: the signal table's `<camera>/frame_index`), image
//! `frame_index[k]` — one [`CameraFrames`] per camera, made once per episode.
//! Segments too short for one clip window are not stored (they yield no sample).
//!
//! Episodes are encoded in parallel (rayon, in batches) and written in plan order, so the
//! output is byte-identical whatever the thread count. Each source has its own open shard (a
//! shard holds one source: the epoch order interleaves sources by shard); a shard is closed
//! before a segment would take it past `max_shard_bytes`. Shards are written under temporary
//! names (`shards/.shard-<k>.bin.tmp`) and renamed together once all are complete, then the
//! index is written: a write that fails or is killed before that leaves an earlier set in the
//! directory whole, and the next write sweeps the temporary files. Shard files of an earlier
//! write that the new set does not name are removed.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use wamdata_manifests::action_space::{ACTION_DIM, ACTION_SPACE_VERSION};
use wamdata_manifests::clip::ClipGeometry;
use wamdata_manifests::episode::{CameraRef, CameraRole, EpisodeRecord, StreamRef};
use wamdata_manifests::index_map::{INDEX_MAPS_FILE, IndexMapCatalog};
use wamdata_manifests::plan::{PlanRecord, PlanSegment};
use wamdata_manifests::progress::{Phase, Progress};
use wamdata_manifests::signals::{CameraFrames, read_signals};
use wamdata_manifests::stats::{StatsAccumulator, StatsConfig};
use wamdata_manifests::store::Location;
use wamdata_media::frames::{FrameOptions, FrameSize, FrameSource, StillFilter, StreamDesc};

use crate::block::{SegmentSignals, encode_block};
use crate::canvas::{Placement, blit, place};
use crate::config::{FrameCodecConfig, ShardConfig};
use crate::error::{ErrorKind, ShardError};
use crate::h264::PhaseEncoder;
use crate::index::{
    CanvasSpec, DatasetIndexMap, DatasetStats, FORMAT, FORMAT_VERSION, INDEX_JSON, INDEX_PARQUET,
    IndexFile, OrderInfo, SHARD_DIR, SHARD_HEADER_LEN, SHARD_MAGIC, SegmentRecord, ShardEntry,
    ShardSetIndex, SourceEntry, compute_set_digest, write_segments,
};
use crate::order::{ORDER_VERSION, ShardSpec, set_digest};

/// What a shard set is written from.
#[derive(Debug, Clone, Copy)]
pub struct WriteInputs<'a> {
    /// The plan rows (any order; written sorted by episode id).
    pub plan: &'a [PlanRecord],
    /// The plan's clip geometry (`plan.json`).
    pub geometry: ClipGeometry,
    /// The episode table rows (at least every planned episode).
    pub episodes: &'a [EpisodeRecord],
    /// The episode manifest directory (`signals_uri` is relative to it).
    pub episodes_dir: &'a Location,
    /// The declarations of the index maps the episode rows name (`index_maps.json` of the
    /// episode manifest), when it has them: recorded per dataset in `index.json`.
    pub index_maps: Option<&'a IndexMapCatalog>,
}

/// What a write produced besides the files.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteSummary {
    /// The index as written to `index.json`.
    pub index: ShardSetIndex,
    /// Episodes read.
    pub n_episodes: u64,
    /// Planned segments not stored because they hold no clip window.
    pub n_skipped_segments: u64,
    /// Frames those segments hold.
    pub n_skipped_frames: u64,
    /// Bytes of the source videos of the episodes read, counted per frame used: for every
    /// camera used, its file size × (frames of the episode used / frames in the file); the
    /// figure "bytes per frame vs the source video's" compares with it.
    pub source_bytes_estimate: f64,
}

/// One segment encoded in memory.
struct EncodedSegment {
    seg: PlanSegment,
    windows: u64,
    /// The encoded frame payloads in storage order (H.264 packets or JPEGs, by the codec).
    frames: Vec<Vec<u8>>,
    signals: SegmentSignals,
    layout: String,
}

struct EncodedEpisode {
    segments: Vec<EncodedSegment>,
    source_bytes: f64,
}

struct Job<'a> {
    plan: &'a PlanRecord,
    episode: &'a EpisodeRecord,
    segments: Vec<(PlanSegment, u64)>,
}

/// Writes the shard set of `inputs` into the local directory `out` (created if needed).
pub fn write_shard_set(
    inputs: &WriteInputs<'_>,
    cfg: &ShardConfig,
    out: &Path,
    progress: &dyn Progress,
) -> Result<WriteSummary, ShardError> {
    let out_s = out.display().to_string();
    cfg.validate()
        .map_err(|m| ShardError::new("shard config", m.to_string()))?;
    inputs
        .geometry
        .validate()
        .map_err(|m| ShardError::new("plan.json", format!("geometry: {m}")))?;
    let by_id: BTreeMap<&str, &EpisodeRecord> = inputs
        .episodes
        .iter()
        .map(|e| (e.episode_id.as_str(), e))
        .collect();
    let mut plan: Vec<&PlanRecord> = inputs.plan.iter().collect();
    plan.sort_by(|a, b| a.episode_id.as_str().cmp(b.episode_id.as_str()));
    let g = inputs.geometry;
    let mut jobs = Vec::new();
    let (mut n_skipped_segments, mut n_skipped_frames) = (0u64, 0u64);
    for p in plan {
        let id = p.episode_id.as_str();
        let episode = by_id.get(id).copied().ok_or_else(|| {
            ShardError::episode(
                inputs.episodes_dir.uri(),
                id,
                "planned episode is not in the episode table (is --episodes the manifest the plan was made from?)",
            )
        })?;
        let mut segments = Vec::new();
        for s in &p.segments {
            let w = g.windows_in(s.end - s.start);
            if w != s.windows {
                return Err(ShardError::episode(
                    "plan.parquet",
                    id,
                    format!(
                        "segment [{}, {}) claims {} windows, the geometry gives {w}",
                        s.start, s.end, s.windows
                    ),
                ));
            }
            if w == 0 {
                n_skipped_segments += 1;
                n_skipped_frames += s.end - s.start;
            } else {
                segments.push((*s, w));
            }
        }
        if !segments.is_empty() {
            jobs.push(Job {
                plan: p,
                episode,
                segments,
            });
        }
    }
    if jobs.is_empty() {
        return Err(ShardError::new(
            "plan.parquet",
            "the plan selects no clip window: nothing to shard",
        ));
    }

    let index_maps = dataset_index_maps(&jobs, inputs.index_maps)?;
    let shard_dir = out.join(SHARD_DIR);
    std::fs::create_dir_all(&shard_dir)
        .map_err(|e| ShardError::new(shard_dir.display().to_string(), e.to_string()))?;
    // Temporary shards a killed write left (one writer per directory).
    sweep_temporary(&shard_dir);
    let sources: Vec<String> = {
        let mut s: Vec<String> = jobs.iter().map(|j| j.plan.source.clone()).collect();
        s.sort();
        s.dedup();
        s
    };
    let mut w = SetWriter::new(out, cfg, &sources);
    let total_frames: u64 = jobs
        .iter()
        .flat_map(|j| &j.segments)
        .map(|(s, _)| s.end - s.start)
        .sum();
    progress.start(Phase::new("frames", "frames", total_frames));
    let batch = (rayon::current_num_threads() * 2).max(2);
    let mut source_bytes = 0.0;
    for chunk in jobs.chunks(batch) {
        let encoded: Vec<Result<EncodedEpisode, ShardError>> = chunk
            .par_iter()
            .map(|j| {
                let r = encode_episode(j, &g, cfg, inputs.episodes_dir);
                if let Ok(e) = &r {
                    progress.advance(e.segments.iter().map(|s| s.frames.len() as u64).sum());
                }
                r
            })
            .collect();
        for (job, e) in chunk.iter().zip(encoded) {
            let e = e?;
            source_bytes += e.source_bytes;
            for seg in e.segments {
                w.add(job, seg)?;
            }
        }
    }
    progress.finish();
    let index = w.finish(&g, cfg, index_maps)?;
    // Remove shard files of an earlier write into the same directory that this set does not name.
    if let Ok(rd) = std::fs::read_dir(&shard_dir) {
        let keep: std::collections::BTreeSet<String> =
            index.shards.iter().map(|s| s.file.clone()).collect();
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let rel = format!("{SHARD_DIR}/{name}");
            if name.starts_with("shard-") && name.ends_with(".bin") && !keep.contains(&rel) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    tracing::info!(
        out = %out_s,
        shards = index.shards.len(),
        windows = index.n_windows,
        "shard set written"
    );
    Ok(WriteSummary {
        n_episodes: jobs.len() as u64,
        n_skipped_segments,
        n_skipped_frames,
        source_bytes_estimate: source_bytes,
        index,
    })
}

// ---- decoding and composing one episode ----------------------------------------------------

struct View<'a> {
    camera: &'a CameraRef,
    /// Which image each target frame shows.
    map: CameraFrames,
    /// The camera's frames, at the size its placement asks for, moved forward to the image a
    /// target frame takes.
    frames: FrameSource,
    rect: crate::canvas::Rect,
    fit: crate::canvas::Fit,
    /// Where the frame in `buf` goes (a video's is fixed; a still image's follows its size).
    placement: Option<Placement>,
    still: bool,
    cur: Option<u64>,
    buf: Vec<u8>,
}

impl View<'_> {
    /// Makes `buf` hold frame `n` of the camera's episode (placed-size RGB). Frames only move
    /// forward.
    fn seek(&mut self, n: u64) -> Result<(), String> {
        if self.cur == Some(n) {
            return Ok(());
        }
        if let Some(c) = self.cur
            && c > n
        {
            let (frame, map) = match self.map {
                CameraFrames::Native => ("native frame", "native_index"),
                CameraFrames::Own { .. } => ("image", "the camera's frame_index"),
            };
            return Err(format!(
                "{frame} {n} asked after frame {c} ({map} decreases)"
            ));
        }
        match self.frames.frame_into(n, &mut self.buf) {
            Ok(Some(m)) => {
                if self.still {
                    self.placement =
                        Some(place(self.fit, m.source_width, m.source_height, self.rect));
                }
                self.cur = Some(n);
                Ok(())
            }
            Ok(None) => Err(format!(
                "the stream ends after {} frames of the episode, frame {n} is needed",
                self.frames.position()
            )),
            Err(e) => Err(e.to_string()),
        }
    }
}

/// Where the frames of `camera` are, for `wamdata_media::frames`: the manifest's stream
/// reference in media's terms (the TFRecord framing and the bag clock are worked out there).
/// A video camera whose `end_s` is not after its `start_s` is read to the end of the file.
fn stream_desc(camera: &CameraRef) -> Result<StreamDesc, String> {
    match &camera.stream {
        StreamRef::Video { .. } => {
            let end_s = if camera.end_s > camera.start_s {
                camera.end_s
            } else {
                f64::INFINITY
            };
            Ok(StreamDesc::video(&camera.uri, camera.start_s, end_s))
        }
        StreamRef::ImageSequence {
            container,
            byte_offset,
            byte_len,
            feature,
            ..
        } => StreamDesc::image_sequence(
            &camera.uri,
            container,
            *byte_offset,
            *byte_len,
            feature,
            camera.start_s,
            camera.end_s,
        ),
    }
}

/// Opens the frames of `camera` for the rectangle `rect`; `map` says which image each target
/// frame shows. Also returns the source bytes the camera's episode accounts for: a video's
/// file size × the episode's share of its duration; a TFRecord record's JPEG bytes; a bag
/// topic's decoded RGB size (a bag holds many topics, so its file size says little, and the
/// compressed sizes are not known before reading).
fn open_view<'a>(
    camera: &'a CameraRef,
    map: CameraFrames,
    rect: crate::canvas::Rect,
    cfg: &ShardConfig,
) -> Result<(View<'a>, f64), String> {
    let desc = stream_desc(camera)?;
    let fit = cfg.canvas.fit;
    let still = desc.is_image_sequence();
    let (size, placement) = if still {
        let size = FrameSize::Fit(std::sync::Arc::new(move |w, h| {
            place(fit, w, h, rect).resize
        }));
        (size, None)
    } else {
        let p = place(fit, camera.width, camera.height, rect);
        (FrameSize::Exact(p.resize.0, p.resize.1), Some(p))
    };
    let opts = FrameOptions {
        threads: cfg.decoder_threads.max(1),
        strict: false,
        size,
        filter: StillFilter::Triangle,
    };
    let frames = FrameSource::open(&desc, &opts).map_err(|e| e.to_string())?;
    let bytes = if let Some(info) = frames.video_info() {
        let file_bytes = std::fs::metadata(desc.path()).map(|m| m.len()).unwrap_or(0) as f64;
        let dur = info.duration_s;
        let part = if dur > 0.0 {
            ((camera.end_s - camera.start_s) / dur).clamp(0.0, 1.0)
        } else {
            1.0
        };
        file_bytes * part
    } else if let Some(b) = frames.encoded_image_bytes() {
        b as f64
    } else {
        f64::from(camera.width) * f64::from(camera.height) * 3.0 * camera.num_frames as f64
    };
    Ok((
        View {
            camera,
            map,
            frames,
            rect,
            fit,
            placement,
            still,
            cur: None,
            buf: Vec::new(),
        },
        bytes,
    ))
}

fn encode_episode(
    job: &Job<'_>,
    g: &ClipGeometry,
    cfg: &ShardConfig,
    episodes_dir: &Location,
) -> Result<EncodedEpisode, ShardError> {
    let ep = job.episode;
    let id = ep.episode_id.as_str();
    let sig_loc = episodes_dir
        .join(&ep.signals_uri)
        .map_err(|e| ShardError::episode(episodes_dir.uri(), id, format!("signals_uri: {e}")))?;
    let sig_err = |m: String| ShardError::episode(sig_loc.uri(), id, m);
    let bytes = sig_loc.read().map_err(|e| sig_err(e.to_string()))?;
    let sig = read_signals(bytes, sig_loc.uri()).map_err(|e| sig_err(e.to_string()))?;
    let last = job.segments.last().map_or(0, |(s, _)| s.end);
    if (sig.len() as u64) < last {
        return Err(sig_err(format!(
            "the signal table has {} frames, the plan's segments reach frame {last}",
            sig.len()
        )));
    }

    let find = |role: CameraRole| ep.cameras.iter().find(|c| c.role == role);
    let head = find(CameraRole::Head).ok_or_else(|| {
        ShardError::episode(
            "episodes.parquet",
            id,
            "cameras: no head view (it is required)",
        )
    })?;
    let (left, right) = (find(CameraRole::LeftWrist), find(CameraRole::RightWrist));
    let layout = cfg.canvas.layout_for(left.is_some() || right.is_some());
    let mut views = Vec::new();
    let mut source_bytes = 0.0;
    for slot in &layout.views {
        let cam = match slot.role {
            CameraRole::Head => Some(head),
            CameraRole::LeftWrist => left,
            CameraRole::RightWrist => right,
            CameraRole::Other => None,
        };
        if let Some(cam) = cam {
            let map = sig
                .camera_frames(&cam.name, cam.num_frames)
                .map_err(|m| sig_err(format!("camera {}: {m}", cam.name)))?;
            let (v, b) = open_view(cam, map, slot.rect, cfg).map_err(|m| {
                ShardError::episode(&cam.uri, id, format!("camera {}: {m}", cam.name))
            })?;
            source_bytes += b;
            views.push(v);
        }
    }
    let used_frames: u64 = job.segments.iter().map(|(s, _)| s.end - s.start).sum();
    let source_bytes = if sig.is_empty() {
        0.0
    } else {
        source_bytes * used_frames as f64 / sig.len() as f64
    };

    let (cw, ch) = (cfg.canvas.width, cfg.canvas.height);
    let mut canvas = vec![0u8; cfg.canvas.frame_bytes()];
    let mut segments = Vec::new();
    for (seg, windows) in &job.segments {
        let n = (seg.end - seg.start) as usize;
        let mut sink = FrameSink::new(&cfg.frame_codec, cw, ch, phases_of(&cfg.frame_codec, g));
        let mut signals = SegmentSignals::default();
        for k in seg.start..seg.end {
            let k = k as usize;
            canvas.fill(0);
            for v in &mut views {
                let image = v.map.image(&sig, k);
                v.seek(image).map_err(|m| {
                    ShardError::episode(
                        &v.camera.uri,
                        id,
                        format!("camera {} at target frame {k}: {m}", v.camera.name),
                    )
                })?;
                if let Some(p) = &v.placement {
                    blit(&mut canvas, cw, &v.buf, p);
                }
            }
            sink.push(k - seg.start as usize, &canvas).map_err(|m| {
                ShardError::episode(&head.uri, id, format!("target frame {k}: {m}"))
            })?;
            signals.action.push(sig.action[k]);
            signals.state.push(sig.state[k]);
            signals.action_mask.push(sig.action_mask[k].to_bytes());
            signals.state_mask.push(sig.state_mask[k].to_bytes());
        }
        let frames = sink
            .finish(n as u64)
            .map_err(|m| ShardError::episode(&head.uri, id, m))?;
        segments.push(EncodedSegment {
            seg: *seg,
            windows: *windows,
            frames,
            signals,
            layout: layout.name.clone(),
        });
    }
    Ok(EncodedEpisode {
        segments,
        source_bytes,
    })
}

/// Phases of the storage order for `codec` under geometry `g`.
pub(crate) fn phases_of(codec: &FrameCodecConfig, g: &ClipGeometry) -> u32 {
    match codec {
        FrameCodecConfig::Jpeg { .. } => 1,
        FrameCodecConfig::H264 { .. } => g.video_stride.max(1),
    }
}

/// Encodes the canvases of one segment, as they come, into its stored frames.
enum FrameSink {
    Jpeg {
        quality: u8,
        width: u32,
        height: u32,
        frames: Vec<Vec<u8>>,
    },
    H264 {
        crf: u8,
        preset: String,
        gop: u32,
        width: u32,
        height: u32,
        phases: Vec<Option<PhaseEncoder>>,
    },
}

impl FrameSink {
    fn new(codec: &FrameCodecConfig, width: u32, height: u32, phases: u32) -> FrameSink {
        match codec {
            FrameCodecConfig::Jpeg { quality } => FrameSink::Jpeg {
                quality: *quality,
                width,
                height,
                frames: Vec::new(),
            },
            FrameCodecConfig::H264 { crf, preset, gop } => FrameSink::H264 {
                crf: *crf,
                preset: preset.clone(),
                gop: *gop,
                width,
                height,
                phases: (0..phases).map(|_| None).collect(),
            },
        }
    }

    /// Adds the canvas of segment frame `i` (frames come in order).
    fn push(&mut self, i: usize, canvas: &[u8]) -> Result<(), String> {
        match self {
            FrameSink::Jpeg {
                quality,
                width,
                height,
                frames,
            } => {
                let j = wamdata_media::jpeg::encode_jpeg(canvas, *width, *height, *quality)
                    .map_err(|e| e.to_string())?;
                frames.push(j);
                Ok(())
            }
            FrameSink::H264 {
                crf,
                preset,
                gop,
                width,
                height,
                phases,
            } => {
                let n = phases.len();
                let slot = &mut phases[i % n];
                if slot.is_none() {
                    *slot = Some(PhaseEncoder::new(*width, *height, *crf, preset, *gop)?);
                }
                match slot {
                    Some(e) => e.push(canvas),
                    None => Err("no encoder".into()),
                }
            }
        }
    }

    /// The stored frames of a segment of `n` frames, in storage order.
    fn finish(self, n: u64) -> Result<Vec<Vec<u8>>, String> {
        let out = match self {
            FrameSink::Jpeg { frames, .. } => frames,
            FrameSink::H264 { phases, .. } => {
                let mut out = Vec::new();
                for e in phases.into_iter().flatten() {
                    out.extend(e.finish()?);
                }
                out
            }
        };
        if out.len() as u64 != n {
            return Err(format!("{} frames encoded for a segment of {n}", out.len()));
        }
        Ok(out)
    }
}

// ---- writing shards ------------------------------------------------------------------------

struct OpenShard {
    idx: u32,
    tmp: PathBuf,
    path: PathBuf,
    rel: String,
    w: BufWriter<File>,
    hasher: blake3::Hasher,
    bytes: u64,
    n_segments: u64,
    n_frames: u64,
    n_windows: u64,
}

#[derive(Default)]
struct DatasetAcc {
    n_frames: u64,
    action: Vec<Option<StatsAccumulator>>,
    state: Vec<Option<StatsAccumulator>>,
}

struct SetWriter<'a> {
    out: &'a Path,
    cfg: &'a ShardConfig,
    sources: &'a [String],
    open: BTreeMap<String, OpenShard>,
    done: Vec<Option<ShardEntry>>,
    /// Closed shards under their temporary names, with their final names.
    staged: Vec<(PathBuf, PathBuf)>,
    rows: Vec<SegmentRecord>,
    stats: BTreeMap<(String, String), DatasetAcc>,
}

fn io_err(p: &Path, what: &str, e: std::io::Error) -> ShardError {
    ShardError::caused(p.display().to_string(), ErrorKind::Io, what, e)
}

impl<'a> SetWriter<'a> {
    fn new(out: &'a Path, cfg: &'a ShardConfig, sources: &'a [String]) -> Self {
        SetWriter {
            out,
            cfg,
            sources,
            open: BTreeMap::new(),
            done: Vec::new(),
            staged: Vec::new(),
            rows: Vec::new(),
            stats: BTreeMap::new(),
        }
    }

    fn open_shard(&mut self) -> Result<OpenShard, ShardError> {
        let idx = u32::try_from(self.done.len())
            .map_err(|_| ShardError::new(self.out.display().to_string(), "too many shards"))?;
        self.done.push(None);
        let rel = format!("{SHARD_DIR}/shard-{idx:05}.bin");
        let path = self.out.join(&rel);
        let tmp = self
            .out
            .join(format!("{SHARD_DIR}/.shard-{idx:05}.bin.tmp"));
        let f = File::create(&tmp).map_err(|e| io_err(&tmp, "creating the shard", e))?;
        let mut s = OpenShard {
            idx,
            tmp,
            path,
            rel,
            w: BufWriter::with_capacity(1 << 20, f),
            hasher: blake3::Hasher::new(),
            bytes: 0,
            n_segments: 0,
            n_frames: 0,
            n_windows: 0,
        };
        let mut header = Vec::with_capacity(SHARD_HEADER_LEN as usize);
        header.extend_from_slice(SHARD_MAGIC);
        header.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        header.extend_from_slice(&[0u8; 4]);
        write_all(&mut s, &header)?;
        Ok(s)
    }

    /// Flushes and syncs `s` and stages it for `finish` to rename; a shard that fails to close
    /// removes its temporary file.
    fn close(&mut self, s: OpenShard, source: &str) -> Result<(), ShardError> {
        let tmp = s.tmp.clone();
        let r = self.close_inner(s, source);
        if r.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        r
    }

    fn close_inner(&mut self, mut s: OpenShard, source: &str) -> Result<(), ShardError> {
        s.w.flush()
            .map_err(|e| io_err(&s.tmp, "writing the shard", e))?;
        let f =
            s.w.into_inner()
                .map_err(|e| io_err(&s.tmp, "writing the shard", e.into_error()))?;
        f.sync_all()
            .map_err(|e| io_err(&s.tmp, "syncing the shard", e))?;
        drop(f);
        // renamed into place by `finish`, all together, once every shard is complete
        self.staged.push((s.tmp, s.path));
        self.done[s.idx as usize] = Some(ShardEntry {
            file: s.rel,
            source: source.to_string(),
            n_segments: s.n_segments,
            n_frames: s.n_frames,
            n_windows: s.n_windows,
            bytes: s.bytes,
            blake3: s.hasher.finalize().to_hex().to_string(),
        });
        Ok(())
    }

    fn add(&mut self, job: &Job<'_>, seg: EncodedSegment) -> Result<(), ShardError> {
        let source = job.plan.source.as_str();
        let (block, signals_rel) = encode_block(&seg.frames, &seg.signals);
        let full = self.open.get(source).is_some_and(|s| {
            s.n_segments > 0 && s.bytes + block.len() as u64 > self.cfg.max_shard_bytes
        });
        if full && let Some(s) = self.open.remove(source) {
            self.close(s, source)?;
        }
        if !self.open.contains_key(source) {
            let s = self.open_shard()?;
            self.open.insert(source.to_string(), s);
        }
        let Some(s) = self.open.get_mut(source) else {
            return Err(ShardError::new(
                self.out.display().to_string(),
                "no open shard",
            ));
        };
        let block_offset = s.bytes;
        let n_frames = seg.frames.len() as u64;
        self.rows.push(SegmentRecord {
            shard: s.idx,
            segment_in_shard: u32::try_from(s.n_segments).unwrap_or(u32::MAX),
            first_window: s.n_windows,
            n_windows: seg.windows,
            n_frames,
            episode_id: job.episode.episode_id.to_string(),
            source: source.to_string(),
            source_type: job.plan.source_type.code().to_string(),
            sub_dataset: job.plan.sub_dataset.clone(),
            embodiment: job.plan.embodiment.clone(),
            language: job.episode.language.clone(),
            target_fps: job.plan.target_fps,
            start: seg.seg.start,
            end: seg.seg.end,
            layout: seg.layout,
            block_offset,
            block_bytes: block.len() as u64,
            signals_offset: block_offset + signals_rel,
        });
        s.n_segments += 1;
        s.n_frames += n_frames;
        s.n_windows += seg.windows;
        write_all(s, &block)?;

        let acc = self
            .stats
            .entry((source.to_string(), job.plan.sub_dataset.clone()))
            .or_default();
        if acc.action.is_empty() {
            acc.action = (0..ACTION_DIM).map(|_| None).collect();
            acc.state = (0..ACTION_DIM).map(|_| None).collect();
        }
        acc.n_frames += n_frames;
        let sc = self.cfg.stats;
        let id = job.episode.episode_id.as_str();
        for f in 0..seg.frames.len() {
            push_stats(
                &mut acc.action,
                &seg.signals.action[f],
                &seg.signals.action_mask[f],
                sc,
            )
            .map_err(|m| ShardError::episode("signals", id, format!("action: {m}")))?;
            push_stats(
                &mut acc.state,
                &seg.signals.state[f],
                &seg.signals.state_mask[f],
                sc,
            )
            .map_err(|m| ShardError::episode("signals", id, format!("state: {m}")))?;
        }
        Ok(())
    }

    fn finish(
        mut self,
        g: &ClipGeometry,
        cfg: &ShardConfig,
        index_maps: Vec<DatasetIndexMap>,
    ) -> Result<ShardSetIndex, ShardError> {
        // one at a time, so the shards not yet closed stay where `Drop` removes them on failure
        while let Some((source, s)) = self.open.pop_first() {
            self.close(s, &source)?;
        }
        let shards: Vec<ShardEntry> = self.done.iter().flatten().cloned().collect();
        if shards.len() != self.done.len() {
            return Err(ShardError::new(
                self.out.display().to_string(),
                "a shard was not closed",
            ));
        }
        self.rows.sort_by_key(|r| (r.shard, r.segment_in_shard));
        let parquet = write_segments(&self.rows, INDEX_PARQUET).map_err(|e| {
            ShardError::caused(
                INDEX_PARQUET,
                ErrorKind::Io,
                "cannot write the segment table",
                e,
            )
        })?;
        let segments = IndexFile {
            file: INDEX_PARQUET.into(),
            rows: self.rows.len() as u64,
            bytes: parquet.len() as u64,
            blake3: blake3::hash(&parquet).to_hex().to_string(),
        };
        let source_index = |s: &str| self.sources.iter().position(|x| x == s).unwrap_or(0);
        let specs: Vec<ShardSpec> = shards
            .iter()
            .map(|s| ShardSpec {
                n_windows: s.n_windows,
                source: u16::try_from(source_index(&s.source)).unwrap_or(u16::MAX),
            })
            .collect();
        let sources = self
            .sources
            .iter()
            .map(|src| {
                let of = shards.iter().filter(|s| &s.source == src);
                SourceEntry {
                    source: src.clone(),
                    n_shards: of.clone().count() as u64,
                    n_segments: of.clone().map(|s| s.n_segments).sum(),
                    n_frames: of.clone().map(|s| s.n_frames).sum(),
                    n_windows: of.clone().map(|s| s.n_windows).sum(),
                    bytes: of.map(|s| s.bytes).sum(),
                }
            })
            .collect();
        let stats = self
            .stats
            .iter()
            .map(|((source, sub), acc)| DatasetStats {
                source: source.clone(),
                sub_dataset: sub.clone(),
                n_frames: acc.n_frames,
                action: acc
                    .action
                    .iter()
                    .flatten()
                    .flat_map(|a| a.finish())
                    .collect(),
                state: acc
                    .state
                    .iter()
                    .flatten()
                    .flat_map(|a| a.finish())
                    .collect(),
            })
            .collect();
        let index = ShardSetIndex {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            geometry: *g,
            canvas: CanvasSpec::of(&cfg.canvas),
            frame_codec: cfg.frame_codec.clone(),
            frame_phases: phases_of(&cfg.frame_codec, g),
            action_space: ACTION_SPACE_VERSION.into(),
            action_dim: ACTION_DIM as u32,
            sources,
            n_segments: self.rows.len() as u64,
            n_frames: shards.iter().map(|s| s.n_frames).sum(),
            n_windows: shards.iter().map(|s| s.n_windows).sum(),
            shard_bytes: shards.iter().map(|s| s.bytes).sum(),
            order: OrderInfo {
                version: ORDER_VERSION,
                set_digest: hex(&set_digest(&specs)),
            },
            set_digest: compute_set_digest(&shards, &segments),
            shards,
            segments,
            stats,
            stats_config: cfg.stats,
            index_maps,
        };
        let loc = |rel: &str| {
            Location::parse(&self.out.join(rel).display().to_string())
                .map_err(|e| ShardError::new(rel, e.to_string()))
        };
        // Publish. Up to here an earlier set in this directory is untouched (a failed or killed
        // write leaves it whole); it stops being one (its index and manifest go) before any of
        // its shard files is replaced, so no index ever describes files it did not write.
        for name in [INDEX_JSON, wamdata_manifests::artifact::ARTIFACT_FILE] {
            let p = self.out.join(name);
            if p.exists() {
                std::fs::remove_file(&p)
                    .map_err(|e| io_err(&p, "removing the earlier set's index", e))?;
            }
        }
        for (tmp, path) in &self.staged {
            // on failure `Drop` removes the temporary files not yet renamed
            std::fs::rename(tmp, path)
                .map_err(|e| io_err(path, "renaming the shard into place", e))?;
        }
        self.staged.clear();
        loc(INDEX_PARQUET)?.write(parquet).map_err(|e| {
            ShardError::caused(
                INDEX_PARQUET,
                ErrorKind::Io,
                "cannot write the segment table",
                e,
            )
        })?;
        loc(INDEX_JSON)?
            .write(index_json_bytes(&index))
            .map_err(|e| ShardError::new(INDEX_JSON, e.to_string()))?;
        Ok(index)
    }
}

impl Drop for SetWriter<'_> {
    /// A write that failed part-way leaves no temporary shard behind.
    fn drop(&mut self) {
        for s in self.open.values() {
            let _ = std::fs::remove_file(&s.tmp);
        }
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// The index map of every dataset the jobs write, from the episode rows' `index_map_id`: none
/// without a catalog; an id the catalog lacks, or two maps in one dataset, is an error naming
/// the episode.
fn dataset_index_maps(
    jobs: &[Job<'_>],
    catalog: Option<&IndexMapCatalog>,
) -> Result<Vec<DatasetIndexMap>, ShardError> {
    let Some(catalog) = catalog else {
        return Ok(Vec::new());
    };
    let mut by_dataset: BTreeMap<(String, String), &str> = BTreeMap::new();
    for j in jobs {
        let e = j.episode;
        let id = e.index_map_id.as_str();
        if !catalog.maps.contains_key(id) {
            return Err(ShardError::episode(
                INDEX_MAPS_FILE,
                e.episode_id.as_str(),
                format!(
                    "index_map_id '{id}' is not declared in the episode manifest's {INDEX_MAPS_FILE}"
                ),
            ));
        }
        let key = (e.source.clone(), e.sub_dataset.clone());
        match by_dataset.get(&key) {
            Some(other) if *other != id => {
                return Err(ShardError::episode(
                    "episodes.parquet",
                    e.episode_id.as_str(),
                    format!(
                        "index_map_id '{id}', while dataset {}/{} also has episodes mapped by '{other}' (one map per dataset)",
                        key.0, key.1
                    ),
                ));
            }
            Some(_) => {}
            None => {
                by_dataset.insert(key, id);
            }
        }
    }
    Ok(by_dataset
        .into_iter()
        .map(|((source, sub_dataset), id)| DatasetIndexMap {
            source,
            sub_dataset,
            index_map: catalog.maps[id].clone(),
        })
        .collect())
}

/// Whether `name` (a file in `shards/`) is a temporary shard (`.shard-<k>.bin.tmp`).
fn is_temporary_shard(name: &str) -> bool {
    name.starts_with(".shard-") && name.ends_with(".tmp")
}

/// Removes the temporary shards in `shard_dir` (best effort).
fn sweep_temporary(shard_dir: &Path) {
    if let Ok(rd) = std::fs::read_dir(shard_dir) {
        for e in rd.flatten() {
            if is_temporary_shard(&e.file_name().to_string_lossy()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// `index.json` as written: pretty JSON with a trailing newline.
pub(crate) fn index_json_bytes(index: &ShardSetIndex) -> Vec<u8> {
    let mut b = serde_json::to_vec_pretty(index).unwrap_or_default();
    b.push(b'\n');
    b
}

fn write_all(s: &mut OpenShard, bytes: &[u8]) -> Result<(), ShardError> {
    s.w.write_all(bytes)
        .map_err(|e| io_err(&s.tmp, "writing the shard", e))?;
    s.hasher.update(bytes);
    s.bytes += bytes.len() as u64;
    Ok(())
}

fn push_stats(
    accs: &mut [Option<StatsAccumulator>],
    values: &[f32; ACTION_DIM],
    mask: &[u8; ACTION_DIM],
    cfg: StatsConfig,
) -> Result<(), String> {
    for slot in 0..ACTION_DIM {
        if mask[slot] == 1 {
            accs[slot]
                .get_or_insert_with(|| StatsAccumulator::new(vec![slot], cfg))
                .push(&[f64::from(values[slot])])
                .map_err(|e| format!("slot {slot}: {e}"))?;
        }
    }
    Ok(())
}

/// Lowercase hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
