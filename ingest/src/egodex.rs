//! Egocentric human video in the EgoDex layout (FORMATS.md §2): `<part>/<task>/<k>.mp4` with
//! `<k>.hdf5` beside it, frame *i* of the mp4 ↔ row *i* of the HDF5.
//!
//! The root is the dataset root (`<part>/<task>/<k>.mp4` under it), a part folder
//! (`<task>/<k>.mp4`) or a task folder (`<k>.mp4`): the depth at which the episode files sit
//! says which. Native id `<part>/<task>/<k>` at every depth, so rooting at `…/part1` or
//! `…/part1/fold_towel` gives the episodes the ids (and the episode ids derived from them) that
//! rooting at the dataset root gives: below the dataset root, the missing part and task are the
//! last names of the root's path as written (made absolute, `..` resolved lexically, symlinks
//! not followed; for a staged remote root, the last segments of its URL). Sub-dataset the task
//! directory. A tree with no episode files at any of the three depths, or with them at more
//! than one depth, is a source error naming the root, as is a folder that cannot be listed
//! or an episode file or folder whose name is not UTF-8.
//!
//! The files carry no timestamps: frame *i* is at *i* / fps, fps the video's (30). Action and
//! state are fully masked (SPEC §3); for the cleaning stage (hands in view) the signal table
//! keeps, as native columns at the target fps: every `transforms/<joint>` (N,4,4) as width 16
//! (row-major 4×4, camera-to-world for `camera`, ARKit world frame), every
//! `confidences/<joint>` (N,) as width 1, and `camera/intrinsic` (3,3) repeated per frame as
//! width 9 (row-major). Language: with `llm_type == "reversible"`, `llm_description` or
//! `llm_description2` per `which_llm_description`; otherwise `llm_description`; empty when
//! absent (cleaning decides). Attributes are read as h5py writes them (`str` or `bytes`); one
//! whose bytes are not UTF-8 rejects the episode (`ingest.invalid_metadata`, the attribute as
//! the field).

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

/// What one directory of the tree holds: the episode stems (`<k>` of `<k>.mp4` / `<k>.hdf5`,
/// sorted, once each) and the subdirectories (sorted).
struct Listing {
    stems: Vec<String>,
    dirs: Vec<String>,
}

/// Lists `dir` (see [`Listing`]); a directory that cannot be listed, or an entry that matters
/// (a subdirectory, an `.mp4` or `.hdf5`) whose name is not UTF-8, is a source error naming it.
fn list(source: &str, dir: &Path) -> Result<Listing, SourceError> {
    let at = |p: &Path| p.display().to_string();
    let unlisted =
        |e: std::io::Error| SourceError::new(source, &at(dir), &format!("cannot list it ({e})"));
    let (mut stems, mut dirs) = (Vec::new(), Vec::new());
    for e in std::fs::read_dir(dir).map_err(unlisted)? {
        let e = e.map_err(unlisted)?;
        let path = e.path();
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        let episode_file = path.extension().is_some_and(|x| x == "mp4" || x == "hdf5");
        if !(is_dir || episode_file) {
            continue;
        }
        let Ok(name) = e.file_name().into_string() else {
            return Err(SourceError::new(
                source,
                &at(&path),
                "the name is not UTF-8 and cannot be part of an episode id; rename it",
            ));
        };
        if is_dir {
            dirs.push(name);
        } else if let Some(k) = name
            .strip_suffix(".mp4")
            .or_else(|| name.strip_suffix(".hdf5"))
            .filter(|k| !k.is_empty())
        {
            stems.push(k.to_string());
        }
    }
    stems.sort();
    stems.dedup();
    dirs.sort();
    Ok(Listing { stems, dirs })
}

/// The names of the root's path, outermost first, as the user gave it: made absolute, `.` and
/// `..` resolved lexically (symlinks are not followed, so a linked part folder keeps the name it
/// is linked under); `None` for a name that is not UTF-8. A remote root staged by
/// [`crate::stage`] (`<cache>/<key>/root`, its `stage.json` beside it) has the names of its URL's
/// path instead (`s3://bucket/egodex/part1` → `bucket`, `egodex`, `part1`), not the cache's.
fn root_names(root: &Path) -> Vec<Option<String>> {
    let abs = std::path::absolute(root).unwrap_or_else(|_| root.to_path_buf());
    let mut names: Vec<Option<String>> = Vec::new();
    for c in abs.components() {
        match c {
            std::path::Component::Normal(s) => names.push(s.to_str().map(str::to_string)),
            std::path::Component::ParentDir => {
                names.pop();
            }
            _ => {}
        }
    }
    if names.last().is_some_and(|n| n.as_deref() == Some("root"))
        && let Some(url) = abs.parent().and_then(staged_url)
    {
        let path = url.split_once("://").map_or(url.as_str(), |(_, p)| p);
        let path = path.split(['?', '#']).next().unwrap_or("");
        return path
            .split('/')
            .filter(|s| !s.is_empty() && *s != ".")
            .map(|s| Some(s.to_string()))
            .collect();
    }
    names
}

/// The URL that `stage.json` in `dir` records, when `dir` is a staged root's cache entry.
fn staged_url(dir: &Path) -> Option<String> {
    let bytes = std::fs::read(dir.join("stage.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    if v.get("format")?.as_str()? != crate::remote::STAGE_FORMAT {
        return None;
    }
    Some(v.get("url")?.as_str()?.to_string())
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
        let name = self.common.name.as_str();
        let root_at = self.root.display().to_string();
        // every folder holding episode files, by its path under the root: [] (the root is a
        // task folder), [task] (a part folder) or [part, task] (the dataset root)
        let mut found: Vec<(Vec<String>, Vec<String>)> = Vec::new();
        let top = list(name, &self.root)?;
        if !top.stems.is_empty() {
            found.push((Vec::new(), top.stems));
        }
        for a in &top.dirs {
            let mid = list(name, &self.root.join(a))?;
            if !mid.stems.is_empty() {
                found.push((vec![a.clone()], mid.stems));
            }
            for b in &mid.dirs {
                let low = list(name, &self.root.join(a).join(b))?;
                if !low.stems.is_empty() {
                    found.push((vec![a.clone(), b.clone()], low.stems));
                }
            }
        }
        let Some(depth) = found.first().map(|(rel, _)| rel.len()) else {
            return Err(SourceError::new(
                name,
                &root_at,
                "no <k>.mp4 or <k>.hdf5 in the root, in its task folders (<task>/<k>) or in its \
                 part folders (<part>/<task>/<k>); is it an EgoDex tree? Root the source at the \
                 dataset root, a part folder or a task folder",
            ));
        };
        if let Some((other, _)) = found.iter().find(|(rel, _)| rel.len() != depth) {
            let shown = |rel: &[String]| match rel {
                [] => "the root itself".to_string(),
                _ => format!("'{}'", rel.join("/")),
            };
            return Err(SourceError::new(
                name,
                &root_at,
                &format!(
                    "episode files at two depths, in {} and in {}: root the source at an EgoDex \
                     dataset root (<part>/<task>/<k>.mp4), a part folder (<task>/<k>.mp4) or a \
                     task folder (<k>.mp4)",
                    shown(&found[0].0),
                    shown(other)
                ),
            ));
        }
        // the part (and task) a shallower root stands for: the last names of its own path
        let above = 2 - depth;
        let outer: Vec<String> = if above == 0 {
            Vec::new()
        } else {
            let names = root_names(&self.root);
            let tail = names.len().checked_sub(above).map(|i| &names[i..]);
            match tail.and_then(|t| t.iter().cloned().collect::<Option<Vec<String>>>()) {
                Some(t) => t,
                None => {
                    let what = if depth == 1 {
                        "a part folder (it holds <task>/<k>.mp4), so its name is the part"
                    } else {
                        "a task folder (it holds <k>.mp4), so its name is the task and its \
                         parent's the part"
                    };
                    return Err(SourceError::new(
                        name,
                        &root_at,
                        &format!(
                            "the root is {what} of every episode id <part>/<task>/<k>, but its \
                             path has no such UTF-8 name; root the source at the dataset root"
                        ),
                    ));
                }
            }
        };
        let mut out = Vec::new();
        for (rel, stems) in found {
            let id_dirs: Vec<&String> = outer.iter().chain(&rel).collect();
            let task = id_dirs.last().map_or("", |t| t.as_str());
            let sub = sub_dataset(&self.common, task);
            let id_prefix = id_dirs
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join("/");
            for k in stems {
                let stem = rel
                    .iter()
                    .chain(std::iter::once(&k))
                    .map(String::as_str)
                    .collect::<Vec<_>>()
                    .join("/");
                out.push(EpisodeHandle {
                    native_id: format!("{id_prefix}/{k}"),
                    sub_dataset: sub.clone(),
                    locator: Locator::EgoDex { stem },
                });
            }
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
    let all =
        h5::datasets(&f).map_err(|e| rej("<file>", (Reason::UnreadableTable, e.to_string())))?;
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

    use wamdata_sample::h5::{H5Data, H5Tree, write_h5};

    const N: usize = 8;

    /// An EgoDex episode as the sample generator writes one: `<k>.mp4` (N frames, 30 fps) and
    /// `<k>.hdf5` beside it (camera transforms, one joint's transforms and confidences, the
    /// intrinsics, the language attributes).
    fn episode(dir: &Path, k: &str, text: &str) {
        std::fs::create_dir_all(dir).unwrap();
        wamdata_sample::sources::write_video(
            &dir.join(format!("{k}.mp4")),
            wamdata_media::video::VideoCodec::H264,
            (64, 48),
            30,
            N,
            |i, rgb| rgb.fill((i * 20) as u8),
        )
        .unwrap();
        let eye: Vec<f32> = (0..N)
            .flat_map(|_| {
                [
                    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                ]
            })
            .collect();
        let mut t = H5Tree::new();
        t.dataset(
            "camera/intrinsic",
            vec![3, 3],
            H5Data::F32(vec![736.6, 0.0, 960.0, 0.0, 736.6, 540.0, 0.0, 0.0, 1.0]),
        );
        t.dataset("transforms/camera", vec![N, 4, 4], H5Data::F32(eye.clone()));
        t.dataset("transforms/rightHand", vec![N, 4, 4], H5Data::F32(eye));
        t.dataset("confidences/rightHand", vec![N], H5Data::F32(vec![0.9; N]));
        t.attr("llm_description", text).attr("llm_type", "reset");
        write_h5(&dir.join(format!("{k}.hdf5")), &t).unwrap();
    }

    fn source(root: &Path) -> Box<dyn Source> {
        let toml = format!(
            "[[source]]\nname = \"ego\"\nkind = \"egodex\"\ntype = \"human\"\nroot = \"{}\"\n\
             target_fps = 30\nframe = \"arkit_world\"\nsub_dataset = \"task\"\n\
             cameras = {{ head = \"video\" }}\n",
            root.display()
        );
        crate::config::SourcesFile::parse(&toml, "sources.toml")
            .unwrap_or_else(|e| panic!("{e}"))
            .sources[0]
            .build(Path::new("/"))
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// `(native id, sub-dataset)` of every listed episode.
    fn listed(src: &dyn Source) -> Vec<(String, String)> {
        src.episodes()
            .unwrap_or_else(|e| panic!("{e}"))
            .map(|h| (h.native_id, h.sub_dataset))
            .collect()
    }

    fn ids(v: &[(&str, &str)]) -> Vec<(String, String)> {
        v.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    #[test]
    fn egodex_rooted_at_a_part_or_task_folder_gives_the_dataset_root_ids() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("egodex");
        episode(&data.join("part1/fold_towel"), "0", "Fold the towel.");
        episode(&data.join("part1/fold_towel"), "1", "Fold it again.");
        episode(&data.join("part1/pour"), "0", "Pour the water.");
        episode(&data.join("part2/fold_towel"), "0", "Fold another towel.");
        let full = listed(&*source(&data));
        assert_eq!(
            full,
            ids(&[
                ("part1/fold_towel/0", "fold_towel"),
                ("part1/fold_towel/1", "fold_towel"),
                ("part1/pour/0", "pour"),
                ("part2/fold_towel/0", "fold_towel"),
            ])
        );
        // a part folder: its name is the part; `..` is resolved on the path as written
        assert_eq!(listed(&*source(&data.join("part1"))), full[..3]);
        assert_eq!(
            listed(&*source(&data.join("part2/../part1"))),
            full[..3],
            "a root with .."
        );
        // a task folder: its name is the task, its parent's the part
        let task = data.join("part1/fold_towel");
        assert_eq!(listed(&*source(&task)), full[..2]);
        // every depth reads the same episode under the same episode id
        let mut read = Vec::new();
        for root in [data.clone(), data.join("part1"), task.clone()] {
            let src = source(&root);
            let h = src
                .episodes()
                .unwrap()
                .find(|h| h.native_id == "part1/fold_towel/1")
                .unwrap();
            let ep = src
                .read(&h)
                .unwrap_or_else(|e| panic!("{}: {e}", root.display()));
            assert_eq!(ep.record.language, "Fold it again.");
            assert_eq!(ep.record.num_frames, N as u64);
            assert_eq!(ep.record.sub_dataset, "fold_towel");
            read.push(ep.record.episode_id);
        }
        assert!(read.iter().all(|id| *id == read[0]), "{read:?}");
    }

    #[test]
    fn a_staged_remote_part_folder_takes_its_names_from_the_url() {
        // `<cache>/<key>/root` with the stage.json that staging writes beside it
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("0123456789abcdef");
        episode(&key.join("root/fold_towel"), "0", "Fold the towel.");
        std::fs::write(
            key.join("stage.json"),
            format!(
                r#"{{"format": "{}", "objects": {{}}, "url": "s3://bucket/egodex/part1/"}}"#,
                crate::remote::STAGE_FORMAT
            ),
        )
        .unwrap();
        assert_eq!(
            listed(&*source(&key.join("root"))),
            ids(&[("part1/fold_towel/0", "fold_towel")])
        );
    }

    #[test]
    fn an_empty_wrong_or_mixed_egodex_tree_is_a_source_error_naming_the_root() {
        let dir = tempfile::tempdir().unwrap();
        let err = |root: &Path| match source(root).episodes() {
            Ok(_) => panic!("{} listed", root.display()),
            Err(e) => e,
        };
        // empty
        let empty = dir.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = err(&empty);
        assert_eq!(e.at, empty.display().to_string());
        assert!(
            e.message.contains("EgoDex") && e.message.contains("part folder"),
            "{e}"
        );
        // another tree: files, but no mp4 or hdf5 at the three depths (a LeRobot dataset)
        let wrong = dir.path().join("lerobot");
        std::fs::create_dir_all(wrong.join("meta")).unwrap();
        std::fs::write(wrong.join("meta/info.json"), "{}").unwrap();
        std::fs::create_dir_all(wrong.join("videos/chunk-000/cam")).unwrap();
        std::fs::write(wrong.join("videos/chunk-000/cam/episode_000000.mp4"), "").unwrap();
        let e = err(&wrong);
        assert_eq!(e.at, wrong.display().to_string());
        assert!(e.message.contains("is it an EgoDex tree?"), "{e}");
        // episode files at two depths: a task folder's own files and a nested part/task
        let mixed = dir.path().join("part1/fold_towel");
        episode(&mixed, "0", "Fold the towel.");
        std::fs::create_dir_all(mixed.join("old/pour")).unwrap();
        std::fs::write(mixed.join("old/pour/3.hdf5"), "").unwrap();
        let e = err(&mixed);
        assert_eq!(e.at, mixed.display().to_string());
        assert!(
            e.message.contains("two depths")
                && e.message.contains("the root itself")
                && e.message.contains("'old/pour'"),
            "{e}"
        );
    }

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
