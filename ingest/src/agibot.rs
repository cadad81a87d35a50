//! AgiBot World (Beta) native layout (FORMATS.md §3):
//!
//! ```text
//! task_info/task_<task_id>.json                          JSON list, one dict per episode
//! observations/<task_id>/<episode_id>/videos/<cam>_color.mp4
//! proprio_stats/<task_id>/<episode_id>/proprio_stats.h5
//! ```
//!
//! Native id `<task_id>/<episode_id>`, sub-dataset `task_<task_id>`. Language = `task_name` then
//! `init_scene_text`. From `proprio_stats.h5` every non-empty numeric dataset under `state/` and
//! `action/` becomes a native field (trailing dimensions flattened: `state/end/orientation`
//! (N,2,4) is width 8, left quaternion xyzw then right); empty `(0,)` datasets are skipped. An
//! action dataset with fewer rows than the state is scattered by `action/<group>/index` (for a
//! side of a split effector `action/effector/index` next; then `action/joint/index`: the first
//! with one entry per row) into a copy of the same-named state dataset; the state gripper runs
//! 0..120 while the action runs 0..1, so the copy of the state effector is divided by 120 when
//! that brings it closer to the recorded commands on their frames (not when it merely exceeds 1:
//! an idle gripper's 0..120 state stays below 1, and dexterous-hand values are not on that
//! scale), decided once for both sides of a split effector.
//!
//! Split effectors: real files may store the grippers per side, `state/left_effector/position`
//! and `state/right_effector/position` (N,1), and likewise under `action/`. Each split pair is
//! joined into `<state|action>/effector/position` (N,2w), left then right, so an index map
//! reads one layout; the action sides are joined after each is scattered by its own index, so
//! left and right may be recorded on different frames (each side keeps its own frames, none is
//! dropped or shifted). A file that already has the joined dataset keeps it. One side without
//! the other (absent or empty) rejects the episode (`ingest.missing_field`, the missing side);
//! sides of different widths too (`ingest.schema_mismatch`).
//!
//! More action rows than state rows ("dirty tasks") is a reject. Timestamps are int64
//! nanoseconds, jittery: native fps is the mean rate over the episode, and resampling to the
//! target fps is on the timestamps.
//!
//! Sub-task segments: each entry's `label_info.action_config` list (`start_frame`, `end_frame`,
//! `action_text`, `skill`) becomes the episode's [`SubTask`]s ([`episode_sub_tasks`]), the native
//! range as labelled (half-open: consecutive segments share the boundary value) and the same range
//! on the target-fps grid (the target frames whose native sample lies in it). An entry without
//! `label_info` or `action_config` has none; a list that is not a list of segments with
//! non-negative integer frames inside the episode is an `ingest.invalid_metadata` reject naming
//! the task file and the segment's field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use wamdata_manifests::episode::{CameraRole, MAX_SUB_TASKS, SubTask};
use wamdata_manifests::index_map::IndexMap;
use wamdata_manifests::reason::Reason;

use crate::config::{Common, SubDatasetRule};
use crate::h5;
use crate::source::{
    EpisodeHandle, EpisodeParts, EpisodeReject, Field, IngestedEpisode, Locator, NativeSignals,
    Source, SourceError, assemble, camera_ref, probe,
};

/// The most frames one episode may declare.
pub const MAX_FRAMES: usize = 10_000_000;
/// The state gripper's full scale (FORMATS.md §3: 0..120 in the state, 0..1 in the action).
pub const STATE_GRIPPER_MAX: f64 = 120.0;
/// The largest task_info JSON read.
const MAX_TASK_JSON: u64 = 256 << 20;

/// The AgiBot source (see the module docs).
pub struct AgiBotSource {
    pub(crate) common: Common,
    pub(crate) root: PathBuf,
    pub(crate) index_map: IndexMap,
    pub(crate) cameras: Vec<(CameraRole, String, String)>,
    pub(crate) embodiment: String,
}

fn sub_name(common: &Common, task: &str) -> String {
    match &common.sub_dataset {
        SubDatasetRule::Fixed(s) => s.clone(),
        _ => format!("task_{task}"),
    }
}

fn json_id(v: &serde_json::Value) -> Option<String> {
    match v {
        serde_json::Value::Number(n) => Some(n.to_string()),
        serde_json::Value::String(s) if !s.is_empty() && !s.contains(['/', '\\']) && s != ".." => {
            Some(s.clone())
        }
        _ => None,
    }
}

impl AgiBotSource {
    fn task_files(&self) -> Result<Vec<(String, PathBuf)>, SourceError> {
        let dir = self.root.join("task_info");
        let rd = std::fs::read_dir(&dir).map_err(|e| {
            SourceError::new(
                &self.common.name,
                &dir.display().to_string(),
                &format!("cannot list task_info ({e}); is the root an AgiBot World tree?"),
            )
        })?;
        let mut out: Vec<(String, PathBuf)> = rd
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let id = name
                    .strip_prefix("task_")?
                    .strip_suffix(".json")?
                    .to_string();
                Some((id, e.path()))
            })
            .collect();
        out.sort();
        Ok(out)
    }
}

/// A task_info JSON that cannot be read.
#[derive(Debug, thiserror::Error)]
enum TaskJsonError {
    /// The file cannot be read.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// It is larger than [`MAX_TASK_JSON`].
    #[error("{0} bytes is beyond the bound")]
    TooLarge(u64),
    /// It is not a JSON list of objects.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
}

/// The entries of the task_info JSON at `path`.
fn read_task_json(path: &Path) -> Result<Vec<serde_json::Value>, TaskJsonError> {
    let m = std::fs::metadata(path)?;
    if m.len() > MAX_TASK_JSON {
        return Err(TaskJsonError::TooLarge(m.len()));
    }
    Ok(serde_json::from_slice(&std::fs::read(path)?)?)
}

impl Source for AgiBotSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let mut out = Vec::new();
        for (task, path) in self.task_files()? {
            let sub = sub_name(&self.common, &task);
            let file = path.display().to_string();
            let parsed = read_task_json(&path);
            match parsed {
                Ok(entries) => {
                    let mut eps = Vec::new();
                    for (i, e) in entries.into_iter().enumerate() {
                        match e.get("episode_id").and_then(json_id) {
                            Some(id) => eps.push((id, e)),
                            None => {
                                out.push(EpisodeHandle::broken(
                                    format!("{task}/<entry {i}>"),
                                    sub.clone(),
                                    Reason::InvalidMetadata,
                                    &file,
                                    "episode_id",
                                    format!("entry {i} has no usable episode_id"),
                                ));
                            }
                        }
                    }
                    eps.sort_by(|a, b| a.0.cmp(&b.0));
                    for (id, e) in eps {
                        out.push(EpisodeHandle {
                            native_id: format!("{task}/{id}"),
                            sub_dataset: sub.clone(),
                            locator: Locator::AgiBot {
                                task_id: task.clone(),
                                episode_id: id,
                                task_entry: Some(e),
                            },
                        });
                    }
                }
                Err(m) => {
                    // the task list is unreadable: the episodes on disk are named by directory
                    let mut ids: Vec<String> =
                        std::fs::read_dir(self.root.join("proprio_stats").join(&task))
                            .map(|rd| {
                                rd.filter_map(|e| e.ok())
                                    .filter_map(|e| e.file_name().into_string().ok())
                                    .collect()
                            })
                            .unwrap_or_default();
                    ids.sort();
                    for id in ids {
                        out.push(EpisodeHandle::broken(
                            format!("{task}/{id}"),
                            sub.clone(),
                            Reason::InvalidMetadata,
                            &file,
                            "<file>",
                            format!("the task_info JSON cannot be read: {m}"),
                        ));
                    }
                }
            }
        }
        Ok(Box::new(out.into_iter()))
    }

    fn read(&self, h: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject> {
        if let Some(r) = h.broken_reject() {
            return Err(r);
        }
        let Locator::AgiBot {
            task_id,
            episode_id,
            task_entry,
        } = &h.locator
        else {
            return Err(h.reject(
                Reason::InvalidMetadata,
                "<handle>",
                "<handle>",
                "not an AgiBot episode handle".into(),
            ));
        };
        let h5_path = crate::source::resolve_under(
            h,
            &self.root,
            &format!("proprio_stats/{task_id}/{episode_id}/proprio_stats.h5"),
            "<file>",
        )?;
        let file = h5_path.display().to_string();
        let native = hdf5::sync::sync(|| read_proprio(h, &h5_path))?;
        crate::source::check_required(h, &file, &self.index_map, &native)?;
        let language = task_entry
            .as_ref()
            .map(|e| {
                let s = |k: &str| e.get(k).and_then(|v| v.as_str()).unwrap_or("").trim();
                join_sentences(s("task_name"), s("init_scene_text"))
            })
            .unwrap_or_default();
        let native_fps = mean_rate(&native.timestamps).unwrap_or(30.0);
        let mut cameras = Vec::new();
        for (role, _role_name, cam) in &self.cameras {
            let p = crate::source::resolve_under(
                h,
                &self.root,
                &format!("observations/{task_id}/{episode_id}/videos/{cam}_color.mp4"),
                cam,
            )?;
            let v = probe(h, &p, cam)?;
            let end = if v.duration_s > 0.0 {
                v.duration_s
            } else {
                v.frames as f64 / native_fps
            };
            cameras.push(camera_ref(*role, cam, &p, &v, 0.0, end, v.frames));
        }
        let episode = assemble(
            EpisodeParts {
                common: &self.common,
                handle: h,
                embodiment: self.embodiment.clone(),
                native_fps,
                language,
                cameras,
                native_signal_uri: file.clone(),
                index_map: &self.index_map,
                signal_file: file,
            },
            native,
        )?;
        // malformed sub-task labels reject the episode here, where a caller of `read` sees it
        episode_sub_tasks(h, &episode)?;
        Ok(episode)
    }
}

/// The sub-task segments of an episode this source read (see the module docs); other sources'
/// episodes have none. `episode` is what [`Source::read`] returned for `handle`: its signal
/// table's `native_index` puts the labelled native ranges on the target-fps grid. A reject names
/// the task_info JSON beside the episode's `proprio_stats/` tree.
pub fn episode_sub_tasks(
    handle: &EpisodeHandle,
    episode: &IngestedEpisode,
) -> Result<Vec<SubTask>, EpisodeReject> {
    let Locator::AgiBot {
        task_id,
        task_entry: Some(entry),
        ..
    } = &handle.locator
    else {
        return Ok(Vec::new());
    };
    // native_signal_uri = <root>/proprio_stats/<task>/<episode>/proprio_stats.h5
    let task_file = Path::new(&episode.record.native_signal_uri)
        .ancestors()
        .nth(4)
        .map(|root| root.join("task_info").join(format!("task_{task_id}.json")))
        .map_or_else(
            || format!("task_info/task_{task_id}.json"),
            |p| p.display().to_string(),
        );
    let task_file = task_file.as_str();
    let Some(config) = entry.get("label_info").and_then(|l| l.get("action_config")) else {
        return Ok(Vec::new());
    };
    if config.is_null() {
        return Ok(Vec::new());
    }
    let bad = |field: String, message: String| {
        handle.reject(Reason::InvalidMetadata, task_file, &field, message)
    };
    let list = config.as_array().ok_or_else(|| {
        bad(
            "label_info.action_config".into(),
            "is not a list of segments".into(),
        )
    })?;
    if list.len() > MAX_SUB_TASKS {
        return Err(handle.reject(
            Reason::AbsurdSize,
            task_file,
            "label_info.action_config",
            format!(
                "{} segments is beyond the bound {MAX_SUB_TASKS}",
                list.len()
            ),
        ));
    }
    let n = episode.record.num_frames;
    let native_index = &episode.signals.native_index;
    let mut out = Vec::with_capacity(list.len());
    for (i, seg) in list.iter().enumerate() {
        let at = |k: &str| format!("label_info.action_config[{i}].{k}");
        let frame = |k: &str| -> Result<u64, EpisodeReject> {
            seg.get(k).and_then(|v| v.as_u64()).ok_or_else(|| {
                bad(
                    at(k),
                    format!(
                        "is {}, a non-negative integer frame index is needed",
                        seg.get(k).map_or("missing".to_string(), |v| v.to_string())
                    ),
                )
            })
        };
        let text = |k: &str| -> Result<String, EpisodeReject> {
            match seg.get(k) {
                None | Some(serde_json::Value::Null) => Ok(String::new()),
                Some(serde_json::Value::String(s)) => Ok(s.trim().to_string()),
                Some(v) => Err(bad(at(k), format!("is {v}, a string is needed"))),
            }
        };
        let (start, end) = (frame("start_frame")?, frame("end_frame")?);
        if start > end {
            return Err(bad(
                at("end_frame"),
                format!("{end} is before the segment's start_frame {start}"),
            ));
        }
        if end > n {
            return Err(bad(
                at("end_frame"),
                format!("{end} is beyond the episode's {n} frames"),
            ));
        }
        out.push(SubTask {
            native_start_frame: start,
            native_end_frame: end,
            start_frame: native_index.partition_point(|&k| k < start) as u64,
            end_frame: native_index.partition_point(|&k| k < end) as u64,
            text: text("action_text")?,
            skill: text("skill")?,
        });
    }
    Ok(out)
}

/// `a` then `b` as one text, a full stop between them when `a` has no final punctuation.
fn join_sentences(a: &str, b: &str) -> String {
    match (a.is_empty(), b.is_empty()) {
        (true, _) => b.to_string(),
        (false, true) => a.to_string(),
        (false, false) if a.ends_with(['.', '!', '?']) => format!("{a} {b}"),
        _ => format!("{a}. {b}"),
    }
}

/// The mean sample rate over the episode, snapped to a whole number within 2 % of one (the
/// timestamps jitter by tens of milliseconds, so single steps say little).
fn mean_rate(ts: &[f64]) -> Option<f64> {
    let span = ts.last()? - ts.first()?;
    if ts.len() < 2 || span <= 0.0 {
        return None;
    }
    let r = (ts.len() - 1) as f64 / span;
    let whole = r.round();
    Some(if whole >= 1.0 && (r - whole).abs() <= 0.02 * whole {
        whole
    } else {
        (r * 100.0).round() / 100.0
    })
}

/// The joined effector group, under `state/` and `action/`.
const JOINED_EFFECTOR: &str = "effector/position";
/// The two sides of a split effector group, left then right, under `state/` and `action/`.
const SPLIT_EFFECTOR: [&str; 2] = ["left_effector/position", "right_effector/position"];

/// The divisor that brings a state effector copy onto the scale of the recorded effector
/// commands, decided over `pairs` of (state, command rows, the frame of each command row: `at[k]`
/// for row `k`) together — the joined `state/effector/position`, or both sides of a split one:
/// [`STATE_GRIPPER_MAX`] when the state divided by it is closer to the commands on those frames
/// than the raw state is (the 0..120 state gripper of the examined file), else 1 (a state
/// already on the commands' scale, dexterous-hand DoF in the commands' units). Decided from how
/// state and commands relate, not from the state's magnitude alone, so an episode whose gripper
/// stays open (a 0..120 state below 1 throughout) is still rescaled, and values above 1 that
/// are not on the gripper's scale are not.
fn effector_state_scale(pairs: &[(&Field, &Field, &[usize])]) -> f64 {
    let misfit = |k: f64| -> f64 {
        pairs
            .iter()
            .flat_map(|(state, action, at)| {
                at.iter()
                    .enumerate()
                    .flat_map(|(r, &i)| state.frame(i).iter().zip(action.frame(r)))
            })
            .map(|(s, a)| (s / k - a).abs())
            .sum()
    };
    if misfit(STATE_GRIPPER_MAX) < misfit(1.0) {
        STATE_GRIPPER_MAX
    } else {
        1.0
    }
}

/// The frames the `rows` rows of the short action dataset `name` were recorded on, from the
/// first index dataset with one entry per row among `action/<group>/index`, for a side of a
/// split effector `action/effector/index`, then `action/joint/index`. Its entries must be
/// increasing frames in `0..n`; a reject names the index read, or the group's own index when
/// none fits.
fn action_frames(
    h: &EpisodeHandle,
    file: &str,
    name: &str,
    rows: usize,
    n: usize,
    indices: &BTreeMap<String, Vec<i64>>,
) -> Result<Vec<usize>, EpisodeReject> {
    let group = name["action/".len()..].split('/').next().unwrap_or("");
    let own = format!("action/{group}/index");
    let mut candidates = vec![own.clone()];
    if matches!(group, "left_effector" | "right_effector") {
        candidates.push("action/effector/index".into());
    }
    candidates.push("action/joint/index".into());
    candidates.dedup();
    let Some((index_name, index)) = candidates
        .iter()
        .find_map(|c| indices.get(c).filter(|v| v.len() == rows).map(|v| (c, v)))
    else {
        return Err(h.reject(
            Reason::MissingField,
            file,
            &own,
            format!(
                "'{name}' has {rows} of {n} rows but no index of that length ({}) says which \
                 frames",
                candidates.join(", ")
            ),
        ));
    };
    let mut at: Vec<usize> = Vec::with_capacity(index.len());
    for (k, &i) in index.iter().enumerate() {
        let iu = usize::try_from(i).ok().filter(|&iu| iu < n);
        let Some(iu) = iu.filter(|&iu| at.last().is_none_or(|&p| iu > p)) else {
            return Err(h.reject(
                Reason::SchemaMismatch,
                file,
                index_name,
                format!("entry {k} = {i} is out of 0..{n} or not increasing"),
            ));
        };
        at.push(iu);
    }
    Ok(at)
}

/// Joins a split effector, `<stream>/left_effector/position` and
/// `<stream>/right_effector/position` (each (N,w), on every frame), into
/// `<stream>/effector/position` (N,2w), left then right, when the file has no joined dataset
/// (the sides stay as native fields too). One side without the other (absent or empty) is an
/// `ingest.missing_field` reject naming the missing side; sides of different widths an
/// `ingest.schema_mismatch` naming the right side.
fn join_split_effector(
    h: &EpisodeHandle,
    file: &str,
    fields: &mut BTreeMap<String, Field>,
    stream: &str,
) -> Result<(), EpisodeReject> {
    let joined = format!("{stream}/{JOINED_EFFECTOR}");
    if fields.contains_key(&joined) {
        return Ok(());
    }
    let [left, right] = SPLIT_EFFECTOR.map(|s| format!("{stream}/{s}"));
    let (l, r) = match (fields.get(&left), fields.get(&right)) {
        (None, None) => return Ok(()),
        (Some(l), Some(r)) => (l, r),
        (l, _) => {
            let (have, missing) = if l.is_some() {
                (&left, &right)
            } else {
                (&right, &left)
            };
            return Err(h.reject(
                Reason::MissingField,
                file,
                missing,
                format!(
                    "the effector is split and '{have}' is there but '{missing}' is missing or \
                     empty, so '{joined}' (left then right) cannot be made"
                ),
            ));
        }
    };
    if l.width != r.width {
        return Err(h.reject(
            Reason::SchemaMismatch,
            file,
            &right,
            format!(
                "width {} where '{left}' has width {}: the sides of a split effector are joined \
                 left then right into '{joined}' and need one width",
                r.width, l.width
            ),
        ));
    }
    let w = l.width;
    let rows = l.values.len() / w.max(1);
    let mut values = Vec::with_capacity(2 * w * rows);
    for i in 0..rows {
        values.extend_from_slice(l.frame(i));
        values.extend_from_slice(r.frame(i));
    }
    fields.insert(
        joined,
        Field {
            width: 2 * w,
            values,
        },
    );
    Ok(())
}

/// Reads the proprio file (under the hdf5 lock) into checked native signals.
fn read_proprio(h: &EpisodeHandle, path: &Path) -> Result<NativeSignals, EpisodeReject> {
    let file_s = path.display().to_string();
    let rej = |field: &str, (reason, m): (Reason, String)| h.reject(reason, &file_s, field, m);
    let f = h5::open(path).map_err(|e| rej("<file>", e))?;
    let ts = h5::dataset(&f, "timestamp").map_err(|e| rej("timestamp", e))?;
    let (shape, ns) = h5::read_i64(&ts).map_err(|e| rej("timestamp", e))?;
    if shape.len() != 1 {
        return Err(h.reject(
            Reason::SchemaMismatch,
            &file_s,
            "timestamp",
            format!("shape {shape:?}, (N,) expected"),
        ));
    }
    let n = ns.len();
    if n > MAX_FRAMES {
        return Err(h.reject(
            Reason::AbsurdSize,
            &file_s,
            "timestamp",
            format!("{n} frames is beyond the bound"),
        ));
    }
    for (i, w) in ns.windows(2).enumerate() {
        if w[1] == w[0] {
            return Err(h.reject(
                Reason::DuplicateTimestamps,
                &file_s,
                "timestamp",
                format!("frames {i} and {} share {} ns", i + 1, w[0]),
            ));
        }
        if w[1] < w[0] {
            return Err(h.reject(
                Reason::NonMonotonicTimestamps,
                &file_s,
                "timestamp",
                format!("goes back from {} to {} ns at frame {}", w[0], w[1], i + 1),
            ));
        }
    }
    let t0 = ns.first().copied().unwrap_or(0);
    // in i128: a corrupt file can hold stamps more than i64::MAX apart
    let timestamps: Vec<f64> = ns
        .iter()
        .map(|&t| (i128::from(t) - i128::from(t0)) as f64 / 1e9)
        .collect();

    let all =
        h5::datasets(&f).map_err(|e| rej("<file>", (Reason::UnreadableTable, e.to_string())))?;
    let mut fields: BTreeMap<String, Field> = BTreeMap::new();
    let mut indices: BTreeMap<String, Vec<i64>> = BTreeMap::new();
    let mut short_actions: Vec<(String, Field, usize)> = Vec::new();
    for (name, ds) in &all {
        if !(name.starts_with("state/") || name.starts_with("action/")) {
            continue;
        }
        if name.starts_with("action/") && name.ends_with("/index") {
            let (_, v) = h5::read_i64(ds).map_err(|e| rej(name, e))?;
            indices.insert(name.clone(), v);
            continue;
        }
        let shape = ds.shape();
        if shape.first().copied().unwrap_or(0) == 0 {
            continue; // empty (0,) datasets are common and carry nothing
        }
        let (shape, values) = h5::read_f64(ds).map_err(|e| rej(name, e))?;
        let rows = shape[0];
        let width: usize = shape[1..].iter().product::<usize>().max(1);
        let field = Field { width, values };
        if rows == n {
            fields.insert(name.clone(), field);
        } else if name.starts_with("action/") && rows < n {
            short_actions.push((name.clone(), field, rows));
        } else {
            return Err(h.reject(
                Reason::SchemaMismatch,
                &file_s,
                name,
                format!("{rows} rows where the timestamps have {n} (action rows > state rows: a dirty task)"),
            ));
        }
    }
    // a split state effector → state/effector/position (N,2w), before its copies fill actions
    join_split_effector(h, &file_s, &mut fields, "state")?;
    // the frames of every short action, resolved before any is filled: the state gripper's
    // scale is decided from all the commands of one effector layout together
    let mut short = Vec::with_capacity(short_actions.len());
    for (name, action, rows) in short_actions {
        let at = action_frames(h, &file_s, &name, rows, n, &indices)?;
        short.push((name, action, at));
    }
    let scale_for = |rests: &[&str]| -> f64 {
        let pairs: Vec<(&Field, &Field, &[usize])> = short
            .iter()
            .filter_map(|(name, action, at)| {
                let rest = &name["action/".len()..];
                let state = fields
                    .get(&format!("state/{rest}"))
                    .filter(|s| rests.contains(&rest) && s.width == action.width)?;
                Some((state, action, at.as_slice()))
            })
            .collect();
        effector_state_scale(&pairs)
    };
    let joined_scale = scale_for(&[JOINED_EFFECTOR]);
    let split_scale = scale_for(&SPLIT_EFFECTOR);
    for (name, action, at) in short {
        let rest = &name["action/".len()..];
        let scale = if rest == JOINED_EFFECTOR {
            joined_scale
        } else if SPLIT_EFFECTOR.contains(&rest) {
            split_scale
        } else {
            1.0
        };
        let w = action.width;
        let state = fields
            .get(&format!("state/{rest}"))
            .filter(|s| s.width == w);
        let mut values = match state {
            Some(s) if scale != 1.0 => s.values.iter().map(|x| x / scale).collect(),
            Some(s) => s.values.clone(),
            None => vec![0.0; w * n],
        };
        let mut recorded = vec![false; n];
        for (k, &iu) in at.iter().enumerate() {
            values[iu * w..(iu + 1) * w].copy_from_slice(action.frame(k));
            recorded[iu] = true;
        }
        if let (None, Some(&first)) = (state, at.first()) {
            // no same-shaped state to fill from: hold the last command (the first before it)
            for i in (0..n).filter(|&i| !recorded[i]) {
                let src = if i < first { first } else { i - 1 };
                values.copy_within(src * w..(src + 1) * w, i * w);
            }
        }
        fields.insert(name, Field { width: w, values });
    }
    // a split action effector, every side now on every frame → action/effector/position
    join_split_effector(h, &file_s, &mut fields, "action")?;
    Ok(NativeSignals { timestamps, fields })
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 12;

    /// A proprio file: `state/effector/position` of width `w` from `state(i, c)`, and
    /// `action/effector/position` recorded on every frame but 3 and 8 from `action(i, c)`.
    fn effector_file(
        path: &Path,
        w: usize,
        state: impl Fn(usize, usize) -> f64,
        action: impl Fn(usize, usize) -> f64,
    ) {
        let f = hdf5::File::create(path).unwrap();
        let ts: Vec<i64> = (0..N as i64).map(|i| i * 33_333_333).collect();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(ts))
            .create("timestamp")
            .unwrap();
        let put = |name: &str, rows: usize, v: Vec<f64>| {
            f.new_dataset_builder()
                .with_data(&ndarray::Array2::from_shape_vec((rows, w), v).unwrap())
                .create(name)
                .unwrap();
        };
        let idx: Vec<i64> = (0..N as i64).filter(|i| *i != 3 && *i != 8).collect();
        put(
            "state/effector/position",
            N,
            (0..N * w).map(|k| state(k / w, k % w)).collect(),
        );
        put(
            "action/effector/position",
            idx.len(),
            idx.iter()
                .flat_map(|&i| (0..w).map(move |c| (i as usize, c)))
                .map(|(i, c)| action(i, c))
                .collect(),
        );
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(idx))
            .create("action/effector/index")
            .unwrap();
    }

    fn handle() -> EpisodeHandle {
        EpisodeHandle {
            native_id: "7/1".into(),
            sub_dataset: "task_7".into(),
            locator: Locator::AgiBot {
                task_id: "7".into(),
                episode_id: "1".into(),
                task_entry: None,
            },
        }
    }

    fn filled(w: usize, state: fn(usize, usize) -> f64, action: fn(usize, usize) -> f64) -> Field {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("proprio_stats.h5");
        effector_file(&p, w, state, action);
        let native = read_proprio(&handle(), &p).unwrap_or_else(|e| panic!("{e}"));
        native.fields["action/effector/position"].clone()
    }

    #[test]
    fn an_idle_state_gripper_on_the_0_120_scale_fills_the_action_divided_by_120() {
        // The gripper stays open: the state (0..120) jitters below 1, the recorded commands
        // are 0 (open). The frames without a command get the state on the action's 0..1
        // scale, not the raw value (0.9 would read as 90 % closed).
        let a = filled(2, |i, c| 0.3 + 0.05 * (i + c) as f64, |_, _| 0.0);
        for i in [3, 8] {
            for c in 0..2 {
                let want = (0.3 + 0.05 * (i + c) as f64) / STATE_GRIPPER_MAX;
                assert!(
                    (a.frame(i)[c] - want).abs() < 1e-12,
                    "frame {i} arm {c}: {} (want {want})",
                    a.frame(i)[c]
                );
            }
        }
        assert_eq!(a.frame(2), &[0.0, 0.0]);
    }

    #[test]
    fn a_gripper_state_already_on_the_action_scale_is_copied_as_is() {
        // state == command on the recorded frames, both on 0..1: nothing to rescale
        let f = |i: usize, c: usize| 0.1 * ((i + c) % 8) as f64;
        let a = filled(2, f, f);
        for i in [3, 8] {
            for c in 0..2 {
                assert!((a.frame(i)[c] - f(i, c)).abs() < 1e-12, "frame {i}");
            }
        }
    }

    #[test]
    fn a_closing_gripper_on_the_0_120_scale_is_divided_by_120() {
        let a = filled(2, |i, _| 10.0 * i as f64, |i, _| 10.0 * i as f64 / 120.0);
        assert!(
            (a.frame(3)[0] - 0.25).abs() < 1e-12 && (a.frame(8)[1] - 80.0 / 120.0).abs() < 1e-12
        );
    }

    #[test]
    fn timestamps_spanning_more_than_i64_are_read_without_overflow() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("proprio_stats.h5");
        let f = hdf5::File::create(&p).unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(vec![i64::MIN + 1, 0, i64::MAX]))
            .create("timestamp")
            .unwrap();
        drop(f);
        let native = read_proprio(&handle(), &p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(native.timestamps[0], 0.0);
        assert!((native.timestamps[2] - 2.0 * i64::MAX as f64 / 1e9).abs() < 1e3);
    }

    #[test]
    fn dexhand_effector_values_are_not_rescaled_by_the_gripper_range() {
        // (N,12) dexhand DoF in the same units as the commands: the 0..120 gripper scale does
        // not apply, whatever the magnitudes (here up to 1.5 rad)
        let f = |i: usize, c: usize| 0.1 * c as f64 + 0.02 * i as f64;
        let a = filled(12, f, f);
        for i in [3, 8] {
            for c in 0..12 {
                assert!(
                    (a.frame(i)[c] - f(i, c)).abs() < 1e-12,
                    "frame {i} dof {c}: {} (want {})",
                    a.frame(i)[c],
                    f(i, c)
                );
            }
        }
    }

    /// A proprio file of `N` frames holding `timestamp` and every `(name, shape, values)`
    /// float dataset and `(name, frames)` index dataset given.
    fn proprio_file(
        path: &Path,
        floats: &[(&str, Vec<usize>, Vec<f64>)],
        index: &[(&str, &[i64])],
    ) {
        let f = hdf5::File::create(path).unwrap();
        let ts: Vec<i64> = (0..N as i64).map(|i| i * 33_333_333).collect();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::from(ts))
            .create("timestamp")
            .unwrap();
        for (name, shape, v) in floats {
            f.new_dataset_builder()
                .with_data(&ndarray::ArrayD::from_shape_vec(shape.clone(), v.clone()).unwrap())
                .create(*name)
                .unwrap();
        }
        for (name, v) in index {
            f.new_dataset_builder()
                .with_data(&ndarray::Array1::from(v.to_vec()))
                .create(*name)
                .unwrap();
        }
    }

    /// A `(frames,1)` dataset, the row of frame `i` holding `v(i)`.
    fn side<'a>(
        name: &'a str,
        frames: &[i64],
        v: impl Fn(usize) -> f64,
    ) -> (&'a str, Vec<usize>, Vec<f64>) {
        (
            name,
            vec![frames.len(), 1],
            frames.iter().map(|&i| v(i as usize)).collect(),
        )
    }

    fn all_frames() -> Vec<i64> {
        (0..N as i64).collect()
    }

    fn frames_but(skip: &[i64]) -> Vec<i64> {
        (0..N as i64).filter(|i| !skip.contains(i)).collect()
    }

    fn read_file(
        floats: &[(&str, Vec<usize>, Vec<f64>)],
        index: &[(&str, &[i64])],
    ) -> (Result<NativeSignals, EpisodeReject>, String) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("proprio_stats.h5");
        proprio_file(&p, floats, index);
        (read_proprio(&handle(), &p), p.display().to_string())
    }

    fn close(got: &[f64], want: &[f64], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{what}: {got:?}, want {want:?}");
        }
    }

    // commands on 0..1 and a state on 0..120 that follows them, distinct per side
    fn left_cmd(i: usize) -> f64 {
        0.05 * i as f64
    }
    fn right_cmd(i: usize) -> f64 {
        0.9 - 0.03 * i as f64
    }

    #[test]
    fn split_action_effectors_on_every_frame_are_joined_left_then_right() {
        let all = all_frames();
        let (native, _) = read_file(
            &[
                side("state/left_effector/position", &all, |i| {
                    120.0 * left_cmd(i)
                }),
                side("state/right_effector/position", &all, |i| {
                    120.0 * right_cmd(i)
                }),
                side("action/left_effector/position", &all, left_cmd),
                side("action/right_effector/position", &all, right_cmd),
            ],
            &[],
        );
        let native = native.unwrap_or_else(|e| panic!("{e}"));
        let a = &native.fields["action/effector/position"];
        assert_eq!(a.width, 2);
        for i in 0..N {
            close(
                a.frame(i),
                &[left_cmd(i), right_cmd(i)],
                &format!("action frame {i}"),
            );
        }
        let s = &native.fields["state/effector/position"];
        close(
            s.frame(4),
            &[120.0 * left_cmd(4), 120.0 * right_cmd(4)],
            "state frame 4",
        );
        // the sides stay as native fields
        assert!(native.fields.contains_key("action/left_effector/position"));
    }

    #[test]
    fn short_split_action_sides_are_scattered_by_their_own_index_then_joined() {
        // left recorded on every frame but 3 and 8, right on every frame but 5: each side's
        // missing frames get that side's state on the commands' 0..1 scale
        let all = all_frames();
        let (l, r) = (frames_but(&[3, 8]), frames_but(&[5]));
        let (native, _) = read_file(
            &[
                side("state/left_effector/position", &all, |i| {
                    120.0 * left_cmd(i) + 1.2
                }),
                side("state/right_effector/position", &all, |i| {
                    120.0 * right_cmd(i) - 2.4
                }),
                side("action/left_effector/position", &l, left_cmd),
                side("action/right_effector/position", &r, right_cmd),
            ],
            &[
                ("action/left_effector/index", &l),
                ("action/right_effector/index", &r),
            ],
        );
        let native = native.unwrap_or_else(|e| panic!("{e}"));
        let a = &native.fields["action/effector/position"];
        for i in 0..N {
            let want_l = if l.contains(&(i as i64)) {
                left_cmd(i)
            } else {
                left_cmd(i) + 0.01
            };
            let want_r = if r.contains(&(i as i64)) {
                right_cmd(i)
            } else {
                right_cmd(i) - 0.02
            };
            close(a.frame(i), &[want_l, want_r], &format!("frame {i}"));
        }
    }

    #[test]
    fn split_sides_without_their_own_index_use_the_effector_index() {
        let all = all_frames();
        let idx = frames_but(&[0, 6]);
        let (native, _) = read_file(
            &[
                side("state/left_effector/position", &all, left_cmd),
                side("state/right_effector/position", &all, right_cmd),
                side("action/left_effector/position", &idx, left_cmd),
                side("action/right_effector/position", &idx, right_cmd),
            ],
            &[
                ("action/effector/index", &idx),
                ("action/joint/index", &all),
            ],
        );
        let native = native.unwrap_or_else(|e| panic!("{e}"));
        let a = &native.fields["action/effector/position"];
        // a state already on the commands' scale is copied as is
        for i in 0..N {
            close(
                a.frame(i),
                &[left_cmd(i), right_cmd(i)],
                &format!("frame {i}"),
            );
        }
    }

    #[test]
    fn an_idle_split_gripper_on_the_0_120_scale_is_divided_by_120_on_both_sides() {
        // both grippers stay open: commands 0, the 0..120 states jitter below 1; the scale is
        // decided over both sides together, and each side's gap is filled on 0..1
        let all = all_frames();
        let idx = frames_but(&[3, 8]);
        let ls = |i: usize| 0.3 + 0.05 * i as f64;
        let rs = |i: usize| 0.6 - 0.02 * i as f64;
        let (native, _) = read_file(
            &[
                side("state/left_effector/position", &all, ls),
                side("state/right_effector/position", &all, rs),
                side("action/left_effector/position", &idx, |_| 0.0),
                side("action/right_effector/position", &idx, |_| 0.0),
            ],
            &[
                ("action/left_effector/index", &idx),
                ("action/right_effector/index", &idx),
            ],
        );
        let a = native.unwrap_or_else(|e| panic!("{e}")).fields["action/effector/position"].clone();
        for i in [3, 8] {
            close(
                a.frame(i),
                &[ls(i) / STATE_GRIPPER_MAX, rs(i) / STATE_GRIPPER_MAX],
                &format!("frame {i}"),
            );
        }
        close(a.frame(2), &[0.0, 0.0], "frame 2");
    }

    #[test]
    fn a_split_effector_with_one_side_missing_is_a_reject_naming_the_file_and_side() {
        let all = all_frames();
        let idx = frames_but(&[3]);
        // the right action side absent; then present but empty (0,)
        for right in [
            None,
            Some(("action/right_effector/position", vec![0], vec![])),
        ] {
            let mut floats = vec![
                side("state/left_effector/position", &all, left_cmd),
                side("state/right_effector/position", &all, right_cmd),
                side("action/left_effector/position", &idx, left_cmd),
            ];
            floats.extend(right);
            let (got, file) = read_file(&floats, &[("action/left_effector/index", &idx)]);
            let e = got.unwrap_err();
            assert_eq!(e.reason, Reason::MissingField, "{e}");
            assert_eq!(e.field, "action/right_effector/position", "{e}");
            assert_eq!(e.file, file);
            assert!(
                e.message.contains("action/left_effector/position")
                    && e.message.contains("action/effector/position"),
                "{e}"
            );
        }
        // the state's left side absent
        let (got, file) = read_file(
            &[side("state/right_effector/position", &all, right_cmd)],
            &[],
        );
        let e = got.unwrap_err();
        assert_eq!(
            (e.reason, e.field.as_str()),
            (Reason::MissingField, "state/left_effector/position")
        );
        assert_eq!(e.file, file);
    }

    #[test]
    fn split_sides_of_different_widths_are_a_reject() {
        let all = all_frames();
        let (got, _) = read_file(
            &[
                side("action/left_effector/position", &all, left_cmd),
                (
                    "action/right_effector/position",
                    vec![N, 2],
                    (0..2 * N).map(|k| k as f64 / 100.0).collect(),
                ),
            ],
            &[],
        );
        let e = got.unwrap_err();
        assert_eq!(e.reason, Reason::SchemaMismatch, "{e}");
        assert_eq!(e.field, "action/right_effector/position");
    }

    #[test]
    fn a_short_action_without_a_fitting_index_names_the_indices_tried() {
        let idx = frames_but(&[3]);
        let all = all_frames();
        let (got, _) = read_file(
            &[side("action/left_effector/position", &idx, left_cmd)],
            &[("action/joint/index", &all)],
        );
        let e = got.unwrap_err();
        assert_eq!(
            (e.reason, e.field.as_str()),
            (Reason::MissingField, "action/left_effector/index")
        );
        assert!(e.message.contains("action/effector/index"), "{e}");
    }

    #[test]
    fn the_shipped_agibot_map_reads_a_file_with_split_action_effectors() {
        // the sample's AgiBot source (sample/assets/sources.toml, index map
        // agibot.end_effector.sample) over a real-layout file whose effectors are split on
        // both sides, the action recorded on every frame but 3 and 8
        let dir = tempfile::tempdir().unwrap();
        let cfg = crate::config::SourcesFile::parse(wamdata_sample::SOURCES_TOML, "sources.toml")
            .unwrap_or_else(|e| panic!("{e}"));
        let agibot = cfg
            .sources
            .iter()
            .find(|s| s.common().name == "agibot")
            .unwrap();
        let root = dir.path().join("agibot");
        std::fs::create_dir_all(root.join("task_info")).unwrap();
        std::fs::write(
            root.join("task_info/task_7.json"),
            r#"[{"episode_id": 1, "task_name": "Pick", "init_scene_text": "A cup."}]"#,
        )
        .unwrap();
        let h5 = root.join("proprio_stats/7/1/proprio_stats.h5");
        std::fs::create_dir_all(h5.parent().unwrap()).unwrap();
        let all = all_frames();
        let idx = frames_but(&[3, 8]);
        let rows = |frames: &[i64], row: &[f64]| -> Vec<f64> {
            frames.iter().flat_map(|_| row.iter().copied()).collect()
        };
        let pose = |name: &'static str, frames: &[i64]| {
            (
                name,
                vec![frames.len(), 2, 3],
                rows(frames, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
            )
        };
        let quat = |name: &'static str, frames: &[i64]| {
            (
                name,
                vec![frames.len(), 2, 4],
                rows(frames, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            )
        };
        let pair = |name: &'static str| (name, vec![N, 2], rows(&all, &[0.1, 0.2]));
        proprio_file(
            &h5,
            &[
                pose("state/end/position", &all),
                quat("state/end/orientation", &all),
                side("state/left_effector/position", &all, |i| {
                    120.0 * left_cmd(i)
                }),
                side("state/right_effector/position", &all, |i| {
                    120.0 * right_cmd(i)
                }),
                pair("state/head/position"),
                pair("state/waist/position"),
                pose("action/end/position", &idx),
                quat("action/end/orientation", &idx),
                side("action/left_effector/position", &idx, left_cmd),
                side("action/right_effector/position", &idx, right_cmd),
                pair("action/head/position"),
                pair("action/waist/position"),
                pair("action/robot/velocity"),
            ],
            &[
                ("action/end/index", &idx),
                ("action/left_effector/index", &idx),
                ("action/right_effector/index", &idx),
            ],
        );
        for cam in ["head", "hand_left", "hand_right"] {
            let video = root.join(format!("observations/7/1/videos/{cam}_color.mp4"));
            std::fs::create_dir_all(video.parent().unwrap()).unwrap();
            let c = wamdata_media::video::EncodeConfig::new(
                wamdata_media::video::VideoCodec::H264,
                64,
                48,
                30,
            );
            let mut w = wamdata_media::video::VideoWriter::create(&video, &c).unwrap();
            for i in 0..N {
                w.push_rgb(&vec![(i * 10) as u8; 64 * 48 * 3]).unwrap();
            }
            w.finish().unwrap();
        }
        let src = agibot.build(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        let handles: Vec<_> = src.episodes().unwrap().collect();
        assert_eq!(handles.len(), 1);
        let ep = src.read(&handles[0]).unwrap_or_else(|e| panic!("{e}"));
        let t = &ep.signals;
        assert!(!t.action.is_empty());
        for (k, &i) in t.native_index.iter().enumerate() {
            let i = i as usize;
            // slots 9 / 43: left / right gripper; a frame without a command gets the state /120
            let (l, r) = (t.action[k][9], t.action[k][43]);
            assert!(
                (f64::from(l) - left_cmd(i)).abs() < 1e-6,
                "frame {i}: left {l}"
            );
            assert!(
                (f64::from(r) - right_cmd(i)).abs() < 1e-6,
                "frame {i}: right {r}"
            );
            assert!(
                (f64::from(t.state[k][9]) - left_cmd(i)).abs() < 1e-6,
                "state frame {i}"
            );
            assert!(t.action_mask[k].get(9) && t.action_mask[k].get(43));
        }
    }

    #[test]
    fn language_joins_task_and_scene() {
        assert_eq!(join_sentences("Pack it", "A bag."), "Pack it. A bag.");
        assert_eq!(join_sentences("Pack it.", "A bag."), "Pack it. A bag.");
        assert_eq!(join_sentences("", "A bag."), "A bag.");
        assert_eq!(join_sentences("Pack it", ""), "Pack it");
    }
}
