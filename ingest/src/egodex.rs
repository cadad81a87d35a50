//! Egocentric human video in the EgoDex layout (FORMATS.md §2): `<part>/<task>/<k>.mp4` with
//! `<k>.hdf5` beside it, frame *i* of the mp4 ↔ row *i* of the HDF5.
//!
//! Native id `<part>/<task>/<k>`, sub-dataset the task directory. The files carry no
//! timestamps: frame *i* is at *i* / fps, fps the video's (30). Action and state are fully
//! masked (SPEC §3); for the cleaning stage (hands in view) the signal table keeps, as native
//! columns at the target fps: every `transforms/<joint>` (N,4,4) as width 16 (row-major 4×4,
//! camera-to-world for `camera`, ARKit world frame), every `confidences/<joint>` (N,) as width 1,
//! and `camera/intrinsic` (3,3) repeated per frame as width 9 (row-major). Language: with
//! `llm_type == "reversible"`, `llm_description` or `llm_description2` per
//! `which_llm_description`; otherwise `llm_description`; empty when absent (cleaning decides).
//! Attributes are read as h5py writes them (`str` or `bytes`); one whose bytes are not UTF-8
//! rejects the episode (`ingest.invalid_metadata`, the attribute as the field).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use wamdata_manifests::episode::CameraRole;
use wamdata_manifests::index_map::IndexMap;
use wamdata_manifests::reason::Reason;

use crate::config::Common;
use crate::h5;
use crate::source::{
    EpisodeHandle, EpisodeParts, EpisodeReject, Field, IngestedEpisode, Locator, NativeSignals,
    Source, SourceError, assemble, camera_ref, probe, sub_dataset,
};

/// The egocentric source (see the module docs).
pub struct EgoDexSource {
    pub(crate) common: Common,
    pub(crate) root: PathBuf,
    pub(crate) index_map: IndexMap,
    pub(crate) cameras: Vec<(CameraRole, String, String)>,
}

fn dirs(p: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(p)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                .filter_map(|e| e.file_name().into_string().ok())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The language instruction from the file attributes (see the module docs).
pub fn language(attrs: &dyn Fn(&str) -> Option<String>) -> String {
    let d1 = attrs("llm_description").unwrap_or_default();
    if attrs("llm_type").as_deref() == Some("reversible")
        && attrs("which_llm_description").as_deref().map(str::trim) == Some("2")
    {
        return attrs("llm_description2").unwrap_or_default();
    }
    d1
}

impl Source for EgoDexSource {
    fn name(&self) -> &str {
        &self.common.name
    }

    fn episodes(&self) -> Result<Box<dyn Iterator<Item = EpisodeHandle> + Send + '_>, SourceError> {
        let mut out = Vec::new();
        for part in dirs(&self.root) {
            for task in dirs(&self.root.join(&part)) {
                let tdir = self.root.join(&part).join(&task);
                let mut stems: Vec<String> = std::fs::read_dir(&tdir)
                    .map(|rd| {
                        rd.filter_map(|e| e.ok())
                            .filter_map(|e| e.file_name().into_string().ok())
                            .filter_map(|n| {
                                n.strip_suffix(".mp4")
                                    .or_else(|| n.strip_suffix(".hdf5"))
                                    .map(str::to_string)
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                stems.sort();
                stems.dedup();
                let sub = sub_dataset(&self.common, &task);
                for k in stems {
                    let stem = format!("{part}/{task}/{k}");
                    out.push(EpisodeHandle {
                        native_id: stem.clone(),
                        sub_dataset: sub.clone(),
                        locator: Locator::EgoDex { stem },
                    });
                }
            }
        }
        if out.is_empty() {
            return Err(SourceError::new(
                &self.common.name,
                &self.root.display().to_string(),
                "no <part>/<task>/<k>.mp4 or .hdf5 under the root; is it an EgoDex tree?",
            ));
        }
        Ok(Box::new(out.into_iter()))
    }

    fn read(&self, h: &EpisodeHandle) -> Result<IngestedEpisode, EpisodeReject> {
        let Locator::EgoDex { stem } = &h.locator else {
            return Err(h.broken_reject().unwrap_or_else(|| {
                h.reject(
                    Reason::InvalidMetadata,
                    "<handle>",
                    "<handle>",
                    "not an EgoDex episode handle".into(),
                )
            }));
        };
        let mp4 = crate::source::resolve_under(h, &self.root, &format!("{stem}.mp4"), "video")?;
        let hdf = crate::source::resolve_under(h, &self.root, &format!("{stem}.hdf5"), "<file>")?;
        let mut cameras = Vec::new();
        let mut fps = 30.0;
        for (role, _, name) in &self.cameras {
            let v = probe(h, &mp4, name)?;
            if v.fps.is_finite() && v.fps > 0.0 {
                fps = v.fps;
            }
            cameras.push(camera_ref(
                *role,
                name,
                &mp4,
                &v,
                0.0,
                v.frames as f64 / fps,
                v.frames,
            ));
        }
        let (native, language) = hdf5::sync::sync(|| read_hdf5(h, &hdf, fps))?;
        let file = hdf.display().to_string();
        assemble(
            EpisodeParts {
                common: &self.common,
                handle: h,
                embodiment: "human".into(),
                native_fps: fps,
                language,
                cameras,
                native_signal_uri: file.clone(),
                index_map: &self.index_map,
                signal_file: file,
            },
            native,
        )
    }
}

fn read_hdf5(
    h: &EpisodeHandle,
    path: &Path,
    fps: f64,
) -> Result<(NativeSignals, String), EpisodeReject> {
    let file_s = path.display().to_string();
    let rej = |field: &str, (reason, m): (Reason, String)| h.reject(reason, &file_s, field, m);
    let f = h5::open(path).map_err(|e| rej("<file>", e))?;
    let cam = h5::dataset(&f, "transforms/camera").map_err(|e| rej("transforms/camera", e))?;
    let n = cam.shape().first().copied().unwrap_or(0);
    if n == 0 {
        return Err(h.reject(
            Reason::TooShort,
            &file_s,
            "transforms/camera",
            "no frames".into(),
        ));
    }
    if n > crate::agibot::MAX_FRAMES {
        return Err(h.reject(
            Reason::AbsurdSize,
            &file_s,
            "transforms/camera",
            format!("{n} frames is beyond the bound"),
        ));
    }
    let all = h5::datasets(&f).map_err(|m| rej("<file>", (Reason::UnreadableTable, m)))?;
    let mut fields = BTreeMap::new();
    for (name, ds) in &all {
        let (want_tail, is_transform) = if name.starts_with("transforms/") {
            (vec![4usize, 4], true)
        } else if name.starts_with("confidences/") {
            (vec![], false)
        } else {
            continue;
        };
        let (shape, values) = h5::read_f64(ds).map_err(|e| rej(name, e))?;
        if shape.first() != Some(&n) || shape[1..] != want_tail[..] {
            return Err(h.reject(
                Reason::SchemaMismatch,
                &file_s,
                name,
                format!(
                    "shape {shape:?}, ({n}{}) expected",
                    if is_transform { ",4,4" } else { "" }
                ),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(h.reject(
                Reason::NonFiniteValue,
                &file_s,
                name,
                format!("value {i} is {}", values[i]),
            ));
        }
        let width = if is_transform { 16 } else { 1 };
        fields.insert(name.clone(), Field { width, values });
    }
    if let Ok(k) = f.dataset("camera/intrinsic") {
        let (shape, values) = h5::read_f64(&k).map_err(|e| rej("camera/intrinsic", e))?;
        if shape != [3, 3] {
            return Err(h.reject(
                Reason::SchemaMismatch,
                &file_s,
                "camera/intrinsic",
                format!("shape {shape:?}, (3,3) expected"),
            ));
        }
        fields.insert(
            "camera/intrinsic".to_string(),
            Field {
                width: 9,
                values: values.repeat(n),
            },
        );
    }
    // an attribute that is there but not text rejects the episode, naming it (an empty or
    // absent one is left to the cleaning stage's InvalidLanguage)
    let bad_attr: std::cell::RefCell<Option<EpisodeReject>> = std::cell::RefCell::new(None);
    let language = language(&|k| match h5::attr_text(&f, k) {
        Ok(v) => v,
        Err(e) => {
            bad_attr.borrow_mut().get_or_insert_with(|| rej(k, e));
            None
        }
    });
    if let Some(r) = bad_attr.into_inner() {
        return Err(r);
    }
    let timestamps = (0..n).map(|i| i as f64 / fps).collect();
    Ok((NativeSignals { timestamps, fields }, language))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn language_follows_which_llm_description() {
        let attrs = |t: &'static str, w: &'static str| {
            move |k: &str| match k {
                "llm_description" => Some("one".to_string()),
                "llm_description2" => Some("two".to_string()),
                "llm_type" => Some(t.to_string()),
                "which_llm_description" => Some(w.to_string()),
                _ => None,
            }
        };
        assert_eq!(language(&attrs("reversible", "2")), "two");
        assert_eq!(language(&attrs("reversible", "1")), "one");
        assert_eq!(language(&attrs("reset", "2")), "one");
        assert_eq!(language(&|_| None), "");
    }
}
