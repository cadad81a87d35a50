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
//! (N,2,4) is width 8, left quaternion xyzw then right); empty `(0,)` datasets are skipped; a
//! split `state/{left,right}_effector/position` (N,1) pair is joined into
//! `state/effector/position` (N,2). An action dataset with fewer rows than the state is scattered
//! by `action/<group>/index` (falling back to `action/joint/index`) into a copy of the
//! same-named state dataset; the state gripper runs 0..120 while the action runs 0..1, so the
//! copy of `state/effector/position` is divided by 120 when that brings it closer to the
//! recorded commands on their frames (not when it merely exceeds 1: an idle gripper's 0..120
//! state stays below 1, and dexterous-hand values are not on that scale). More action rows than
//! state rows ("dirty tasks") is a reject. Timestamps are int64 nanoseconds, jittery: native
//! fps is the mean rate over the episode, and resampling to the target fps is on the
//! timestamps.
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

impl Source for AgiBotSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let mut out = Vec::new();
        for (task, path) in self.task_files()? {
            let sub = sub_name(&self.common, &task);
            let file = path.display().to_string();
            let parsed: Result<Vec<serde_json::Value>, String> = std::fs::metadata(&path)
                .map_err(|e| e.to_string())
                .and_then(|m| {
                    if m.len() > MAX_TASK_JSON {
                        Err(format!("{} bytes is beyond the bound", m.len()))
                    } else {
                        std::fs::read(&path).map_err(|e| e.to_string())
                    }
                })
                .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()));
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

/// The divisor that brings `state/effector/position` onto the scale of the recorded
/// `action/effector/position` rows (`at[k]` is the frame of action row `k`):
/// [`STATE_GRIPPER_MAX`] when the state divided by it is closer to the commands on those frames
/// than the raw state is (the 0..120 state gripper of the examined file), else 1 (a state
/// already on the commands' scale, dexterous-hand DoF in the commands' units). Decided from how
/// state and commands relate, not from the state's magnitude alone, so an episode whose gripper
/// stays open (a 0..120 state below 1 throughout) is still rescaled, and values above 1 that
/// are not on the gripper's scale are not.
fn effector_state_scale(state: &Field, action: &Field, at: &[usize]) -> f64 {
    let misfit = |k: f64| -> f64 {
        at.iter()
            .enumerate()
            .flat_map(|(r, &i)| state.frame(i).iter().zip(action.frame(r)))
            .map(|(s, a)| (s / k - a).abs())
            .sum()
    };
    if misfit(STATE_GRIPPER_MAX) < misfit(1.0) {
        STATE_GRIPPER_MAX
    } else {
        1.0
    }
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

    let all = h5::datasets(&f).map_err(|m| rej("<file>", (Reason::UnreadableTable, m)))?;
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
    // split effector groups → state/effector/position (N,2)
    if !fields.contains_key("state/effector/position")
        && let (Some(l), Some(r)) = (
            fields.get("state/left_effector/position"),
            fields.get("state/right_effector/position"),
        )
        && l.width == r.width
    {
        let w = l.width;
        let mut values = Vec::with_capacity(2 * w * n);
        for i in 0..n {
            values.extend_from_slice(l.frame(i));
            values.extend_from_slice(r.frame(i));
        }
        fields.insert(
            "state/effector/position".into(),
            Field {
                width: 2 * w,
                values,
            },
        );
    }
    for (name, action, rows) in short_actions {
        let rest = &name["action/".len()..];
        let group = rest.split('/').next().unwrap_or("");
        let own = indices
            .get(&format!("action/{group}/index"))
            .filter(|v| v.len() == rows);
        let index = own
            .or_else(|| indices.get("action/joint/index").filter(|v| v.len() == rows))
            .ok_or_else(|| {
                h.reject(
                    Reason::MissingField,
                    &file_s,
                    &format!("action/{group}/index"),
                    format!("'{name}' has {rows} of {n} rows but no index of that length says which frames"),
                )
            })?;
        let mut at = Vec::with_capacity(index.len());
        for (k, &i) in index.iter().enumerate() {
            let iu = usize::try_from(i).ok().filter(|&iu| iu < n);
            let Some(iu) = iu.filter(|&iu| at.last().is_none_or(|&p| iu > p)) else {
                return Err(h.reject(
                    Reason::SchemaMismatch,
                    &file_s,
                    &format!("action/{group}/index"),
                    format!("entry {k} = {i} is out of 0..{n} or not increasing"),
                ));
            };
            at.push(iu);
        }
        let state_name = format!("state/{rest}");
        let mut values = match fields.get(&state_name).filter(|s| s.width == action.width) {
            Some(s) => {
                let mut v = s.values.clone();
                if state_name == "state/effector/position" {
                    let k = effector_state_scale(s, &action, &at);
                    if k != 1.0 {
                        v.iter_mut().for_each(|x| *x /= k);
                    }
                }
                v
            }
            None => vec![f64::NAN; action.width * n],
        };
        for (k, &iu) in at.iter().enumerate() {
            values[iu * action.width..(iu + 1) * action.width].copy_from_slice(action.frame(k));
        }
        if values.iter().any(|v| v.is_nan()) {
            // no same-shaped state to fill from: hold the last command (the first before it)
            let w = action.width;
            let first = index.first().map_or(0, |&i| i as usize);
            for i in 0..n {
                if values[i * w].is_nan() {
                    let src = if i < first { first } else { i - 1 };
                    let row: Vec<f64> = values[src * w..(src + 1) * w].to_vec();
                    values[i * w..(i + 1) * w].copy_from_slice(&row);
                }
            }
        }
        fields.insert(
            name,
            Field {
                width: action.width,
                values,
            },
        );
    }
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

    #[test]
    fn language_joins_task_and_scene() {
        assert_eq!(join_sentences("Pack it", "A bag."), "Pack it. A bag.");
        assert_eq!(join_sentences("Pack it.", "A bag."), "Pack it. A bag.");
        assert_eq!(join_sentences("", "A bag."), "A bag.");
        assert_eq!(join_sentences("Pack it", ""), "Pack it");
    }
}
