//! `meta/info.json` of a LeRobot dataset, read leniently (FORMATS.md §1 quirks): `names` as null,
//! a list, a nested list, `{"motors": [...]}` or `{"axes": [...]}`, or under the older key `name`;
//! `shape` that disagrees with the names (kept, and reported by [`Feature::names_match_shape`]);
//! `robot_type: null`; odd `chunks_size`; video details under `info` or the older `video_info`;
//! unknown top-level keys ignored. Paths come only from the `data_path` / `video_path`
//! templates ([`LeRobotInfo::data_path`], [`LeRobotInfo::video_path`]), formatted with the
//! Python-style `{name}` / `{name:03d}` fields LeRobot writes and resolved under the dataset root.

use std::collections::BTreeMap;

use serde_json::Value;
use wamdata_manifests::Reason;
use wamdata_manifests::safe_path::DatasetRoot;

/// The largest `info.json` read (real ones are a few KB; a bound against hostile input).
pub const MAX_INFO_BYTES: usize = 16 << 20;
/// The largest episode count accepted from `total_episodes`.
pub const MAX_EPISODES: u64 = 100_000_000;

/// A dataset layout version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum CodebaseVersion {
    /// v2.0 (global stats.json, one file per episode).
    V20,
    /// v2.1 (one parquet and one mp4 per camera per episode).
    V21,
    /// v3.0 (many episodes per file; boundaries in the episodes parquet).
    V30,
}

/// A feature's dtype.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dtype {
    /// float32.
    Float32,
    /// float64.
    Float64,
    /// int64.
    Int64,
    /// int32.
    Int32,
    /// bool.
    Bool,
    /// string.
    String,
    /// An mp4 per camera.
    Video,
    /// Images stored in the parquet.
    Image,
    /// Anything else, kept verbatim.
    Other(String),
}

/// Video details of a `video` feature.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    /// Height in pixels.
    pub height: Option<u32>,
    /// Width in pixels.
    pub width: Option<u32>,
    /// Codec (`av1`, `h264`).
    pub codec: Option<String>,
    /// Pixel format (`yuv420p`).
    pub pix_fmt: Option<String>,
    /// Frame rate.
    pub fps: Option<f64>,
}

/// One feature of `info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    /// dtype.
    pub dtype: Dtype,
    /// shape.
    pub shape: Vec<u64>,
    /// Component names, flattened (empty when the file gives none).
    pub names: Vec<String>,
    /// Video details, for `video` features.
    pub video: Option<VideoInfo>,
}

impl Feature {
    /// The width of a vector feature: the product of its shape.
    pub fn width(&self) -> u64 {
        self.shape.iter().product()
    }

    /// Whether the names (if any) cover the shape exactly (RoboCOIN G1edu: shape 30, 28 names).
    pub fn names_match_shape(&self) -> bool {
        self.names.is_empty() || self.names.len() as u64 == self.width()
    }
}

/// A parsed `meta/info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotInfo {
    /// Layout version.
    pub codebase_version: CodebaseVersion,
    /// Robot type (null in some RoboCOIN releases).
    pub robot_type: Option<String>,
    /// Frame rate.
    pub fps: f64,
    /// Episodes the metadata declares.
    pub total_episodes: u64,
    /// Frames the metadata declares.
    pub total_frames: u64,
    /// Episodes per chunk (v2.x).
    pub chunks_size: u64,
    /// The data file template.
    pub data_path: String,
    /// The video file template (`None`: no videos).
    pub video_path: Option<String>,
    /// Features by key.
    pub features: BTreeMap<String, Feature>,
}

/// `info.json` that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {message}")]
pub struct InfoError {
    /// The file.
    pub file: String,
    /// The reason code this maps to.
    pub reason: Reason,
    /// The field at fault and what is wrong.
    pub message: String,
}

fn as_u64(v: &Value) -> Option<u64> {
    v.as_u64().or_else(|| {
        v.as_f64()
            .filter(|f| *f >= 0.0 && f.fract() == 0.0)
            .map(|f| f as u64)
    })
}

fn flatten_names(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) => out.push(s.clone()),
        Value::Array(items) => items.iter().for_each(|i| flatten_names(i, out)),
        Value::Object(map) => {
            // {"motors": [...]}, {"axes": [...]}: the values (keys in sorted order).
            map.values().for_each(|i| flatten_names(i, out));
        }
        _ => {}
    }
}

impl LeRobotInfo {
    /// Parses `info.json` bytes; `file` names it in errors.
    pub fn parse(bytes: &[u8], file: &str) -> Result<LeRobotInfo, InfoError> {
        let err = |reason, message: String| InfoError {
            file: file.to_string(),
            reason,
            message,
        };
        if bytes.len() > MAX_INFO_BYTES {
            return Err(err(
                Reason::AbsurdSize,
                format!(
                    "{} bytes is beyond the {MAX_INFO_BYTES}-byte bound",
                    bytes.len()
                ),
            ));
        }
        let root: Value = serde_json::from_slice(bytes)
            .map_err(|e| err(Reason::InvalidMetadata, format!("not JSON: {e}")))?;
        let obj = root
            .as_object()
            .ok_or_else(|| err(Reason::InvalidMetadata, "not a JSON object".into()))?;
        let field = |k: &str| obj.get(k).filter(|v| !v.is_null());
        let need_str = |k: &str| {
            field(k)
                .and_then(Value::as_str)
                .map(str::to_string)
                .ok_or_else(|| {
                    err(
                        Reason::InvalidMetadata,
                        format!("'{k}' is missing or not a string"),
                    )
                })
        };
        let need_u64 = |k: &str| {
            field(k).and_then(as_u64).ok_or_else(|| {
                err(
                    Reason::InvalidMetadata,
                    format!("'{k}' is missing or not a count"),
                )
            })
        };
        let version = need_str("codebase_version")?;
        let codebase_version = match version.trim_start_matches('v') {
            "2.0" => CodebaseVersion::V20,
            "2.1" => CodebaseVersion::V21,
            "3.0" => CodebaseVersion::V30,
            other => {
                return Err(err(
                    Reason::UnsupportedType,
                    format!("codebase_version '{other}' is not supported (2.0, 2.1, 3.0 are)"),
                ));
            }
        };
        let fps = field("fps")
            .and_then(Value::as_f64)
            .filter(|f| f.is_finite() && *f > 0.0)
            .ok_or_else(|| {
                err(
                    Reason::InvalidMetadata,
                    "'fps' is missing or not positive".into(),
                )
            })?;
        let total_episodes = need_u64("total_episodes")?;
        if total_episodes > MAX_EPISODES {
            return Err(err(
                Reason::AbsurdSize,
                format!("total_episodes {total_episodes} is beyond the bound {MAX_EPISODES}"),
            ));
        }
        let chunks_size = match field("chunks_size") {
            None => 1000,
            Some(v) => as_u64(v).filter(|c| *c > 0).ok_or_else(|| {
                err(
                    Reason::InvalidMetadata,
                    "'chunks_size' must be a positive count".into(),
                )
            })?,
        };
        let features_obj = field("features")
            .and_then(Value::as_object)
            .ok_or_else(|| {
                err(
                    Reason::InvalidMetadata,
                    "'features' is missing or not an object".into(),
                )
            })?;
        let mut features = BTreeMap::new();
        for (key, spec) in features_obj {
            features.insert(key.clone(), feature(key, spec, &err)?);
        }
        Ok(LeRobotInfo {
            codebase_version,
            robot_type: field("robot_type")
                .and_then(Value::as_str)
                .map(str::to_string),
            fps,
            total_episodes,
            total_frames: field("total_frames").and_then(as_u64).unwrap_or(0),
            chunks_size,
            data_path: need_str("data_path")?,
            video_path: field("video_path")
                .and_then(Value::as_str)
                .map(str::to_string),
            features,
        })
    }

    /// The camera keys (features of dtype `video`), sorted.
    pub fn video_keys(&self) -> Vec<&str> {
        self.features
            .iter()
            .filter(|(_, f)| f.dtype == Dtype::Video)
            .map(|(k, _)| k.as_str())
            .collect()
    }

    /// The v2.x data file of `episode_index`, resolved under `root`.
    pub fn data_path(&self, root: &DatasetRoot, episode_index: u64) -> Result<String, InfoError> {
        let vars = self.episode_vars(episode_index, None);
        self.resolve(root, &self.data_path, &vars)
    }

    /// The v2.x video file of `episode_index` for camera `video_key`, resolved under `root`.
    pub fn video_path(
        &self,
        root: &DatasetRoot,
        episode_index: u64,
        video_key: &str,
    ) -> Result<String, InfoError> {
        let template = self.video_path.as_deref().ok_or_else(|| InfoError {
            file: "meta/info.json".into(),
            reason: Reason::MissingField,
            message: "'video_path' is null: the dataset has no videos".into(),
        })?;
        let vars = self.episode_vars(episode_index, Some(video_key));
        self.resolve(root, template, &vars)
    }

    fn episode_vars<'a>(
        &self,
        episode_index: u64,
        video_key: Option<&'a str>,
    ) -> Vec<(&'static str, TemplateValue<'a>)> {
        let mut vars = vec![
            (
                "episode_chunk",
                TemplateValue::Int(episode_index / self.chunks_size),
            ),
            ("episode_index", TemplateValue::Int(episode_index)),
        ];
        if let Some(k) = video_key {
            vars.push(("video_key", TemplateValue::Str(k)));
        }
        vars
    }

    fn resolve(
        &self,
        root: &DatasetRoot,
        template: &str,
        vars: &[(&str, TemplateValue)],
    ) -> Result<String, InfoError> {
        let rel = format_template(template, vars).map_err(|e| InfoError {
            file: "meta/info.json".into(),
            reason: Reason::InvalidMetadata,
            message: e.to_string(),
        })?;
        root.resolve(&rel).map_err(|e| InfoError {
            file: "meta/info.json".into(),
            reason: Reason::PathEscape,
            message: e.to_string(),
        })
    }
}

/// One entry of `features` in `info.json`; `err` makes an error of the file.
fn feature(
    key: &str,
    spec: &Value,
    err: &impl Fn(Reason, String) -> InfoError,
) -> Result<Feature, InfoError> {
    let ferr = |m: &str| err(Reason::InvalidMetadata, format!("features.{key}: {m}"));
    let spec = spec.as_object().ok_or_else(|| ferr("not an object"))?;
    let dtype = match spec
        .get("dtype")
        .and_then(Value::as_str)
        .ok_or_else(|| ferr("'dtype' missing"))?
    {
        "float32" => Dtype::Float32,
        "float64" => Dtype::Float64,
        "int64" => Dtype::Int64,
        "int32" => Dtype::Int32,
        "bool" => Dtype::Bool,
        "string" => Dtype::String,
        "video" => Dtype::Video,
        "image" => Dtype::Image,
        other => Dtype::Other(other.to_string()),
    };
    let shape = match spec.get("shape") {
        Some(Value::Array(dims)) => dims
            .iter()
            .map(|d| as_u64(d).ok_or_else(|| ferr("'shape' holds a non-count")))
            .collect::<Result<Vec<_>, _>>()?,
        _ => return Err(ferr("'shape' missing or not a list")),
    };
    if shape
        .iter()
        .try_fold(1u64, |acc, d| acc.checked_mul(*d))
        .is_none_or(|w| w > 1 << 32)
    {
        return Err(err(
            Reason::AbsurdSize,
            format!("features.{key}: shape {shape:?} is beyond any sane size"),
        ));
    }
    let mut names = Vec::new();
    if let Some(v) = spec.get("names").or_else(|| spec.get("name")) {
        flatten_names(v, &mut names);
    }
    let video = (dtype == Dtype::Video).then(|| {
        let info = spec.get("info").or_else(|| spec.get("video_info"));
        let get = |k: &str| {
            info.and_then(|i| i.get(k))
                .or_else(|| info.and_then(|i| i.get(k.trim_start_matches("video."))))
        };
        VideoInfo {
            height: get("video.height")
                .and_then(as_u64)
                .and_then(|v| u32::try_from(v).ok()),
            width: get("video.width")
                .and_then(as_u64)
                .and_then(|v| u32::try_from(v).ok()),
            codec: get("video.codec")
                .and_then(Value::as_str)
                .map(str::to_string),
            pix_fmt: get("video.pix_fmt")
                .and_then(Value::as_str)
                .map(str::to_string),
            fps: get("video.fps").and_then(Value::as_f64),
        }
    });
    Ok(Feature {
        dtype,
        shape,
        names,
        video,
    })
}

/// A path template of `info.json` that [`format_template`] cannot format.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("template '{template}': {kind}")]
pub struct TemplateError {
    /// The template as written.
    pub template: String,
    /// What is wrong with it.
    pub kind: TemplateErrorKind,
}

/// What is wrong with a path template.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TemplateErrorKind {
    /// A `}` that closes nothing.
    #[error("unmatched '}}'")]
    UnmatchedClose,
    /// A `{` that is never closed.
    #[error("unclosed '{{'")]
    Unclosed,
    /// A field the caller does not provide.
    #[error("unknown field '{{{0}}}'")]
    UnknownField(String),
    /// A `d` spec whose width is not a number.
    #[error("unsupported format '{0}'")]
    UnsupportedSpec(String),
    /// A zero-padding width beyond 32.
    #[error("width {0} is absurd")]
    AbsurdWidth(usize),
    /// A field with a spec other than `d`/`0Nd` (or a spec on a string field).
    #[error("unsupported format '{{{0}}}'")]
    UnsupportedField(String),
}

/// A value substituted into a path template.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TemplateValue<'a> {
    /// An integer (`{episode_index:06d}`).
    Int(u64),
    /// A string (`{video_key}`).
    Str(&'a str),
}

/// Formats a Python `str.format` template with `{name}` and `{name:0Nd}` fields (the only forms
/// LeRobot writes); `{{` and `}}` are literal braces. Unknown fields and other format specs are
/// errors naming the template.
pub fn format_template(
    template: &str,
    vars: &[(&str, TemplateValue)],
) -> Result<String, TemplateError> {
    let fail = |kind| TemplateError {
        template: template.to_string(),
        kind,
    };
    let mut out = String::with_capacity(template.len() + 16);
    let mut rest = template;
    while let Some(i) = rest.find(['{', '}']) {
        out.push_str(&rest[..i]);
        let tail = &rest[i..];
        if tail.starts_with("{{") || tail.starts_with("}}") {
            out.push(tail.as_bytes()[0] as char);
            rest = &tail[2..];
            continue;
        }
        if tail.starts_with('}') {
            return Err(fail(TemplateErrorKind::UnmatchedClose));
        }
        let close = tail
            .find('}')
            .ok_or_else(|| fail(TemplateErrorKind::Unclosed))?;
        let inner = &tail[1..close];
        let (name, spec) = inner.split_once(':').unwrap_or((inner, ""));
        let value = vars
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .ok_or_else(|| fail(TemplateErrorKind::UnknownField(name.to_string())))?;
        match (value, spec) {
            (TemplateValue::Str(s), "") => out.push_str(s),
            (TemplateValue::Int(n), "") | (TemplateValue::Int(n), "d") => {
                out.push_str(&n.to_string())
            }
            (TemplateValue::Int(n), spec) if spec.ends_with('d') => {
                let width: usize = spec[..spec.len() - 1]
                    .trim_start_matches('0')
                    .parse()
                    .map_err(|_| fail(TemplateErrorKind::UnsupportedSpec(spec.to_string())))?;
                if width > 32 {
                    return Err(fail(TemplateErrorKind::AbsurdWidth(width)));
                }
                out.push_str(&format!("{n:0width$}"));
            }
            _ => {
                return Err(fail(TemplateErrorKind::UnsupportedField(inner.to_string())));
            }
        }
        rest = &tail[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}
