//! `croissant.json`: Croissant 1.0 JSON-LD (https://docs.mlcommons.org/croissant/docs/croissant-spec.html)
//! describing the shard set: `distribution` holds a `cr:FileObject` for `index.json`,
//! `index.parquet` and every shard file, each with its size and `sha256` (Croissant's checksum;
//! the BLAKE3 the index records is in the description); `recordSet` holds the stored segments
//! (the columns of `index.parquet`, one field each) and the shard files (from `index.json`). The
//! normalisation statistics stay in `index.json` (described there): mlcroissant reads every
//! JSONPath field of one file into one table, so a second record set of another length over
//! `index.json` would not load. Keys are sorted (serde_json's map), so the same
//! inputs give the same bytes.

use serde_json::{Value, json};

use super::inputs::Inputs;
use super::licenses::{self, LicenseEntry};

/// The JSON-LD context of Croissant 1.0, as the reference validator (mlcroissant 1.1) expects it
/// (with `equivalentProperty` and `samplingRate`).
fn context() -> Value {
    json!({
        "@language": "en",
        "@vocab": "https://schema.org/",
        "citeAs": "cr:citeAs",
        "column": "cr:column",
        "conformsTo": "dct:conformsTo",
        "cr": "http://mlcommons.org/croissant/",
        "rai": "http://mlcommons.org/croissant/RAI/",
        "data": {"@id": "cr:data", "@type": "@json"},
        "dataType": {"@id": "cr:dataType", "@type": "@vocab"},
        "dct": "http://purl.org/dc/terms/",
        "equivalentProperty": "cr:equivalentProperty",
        "examples": {"@id": "cr:examples", "@type": "@json"},
        "extract": "cr:extract",
        "field": "cr:field",
        "fileProperty": "cr:fileProperty",
        "fileObject": "cr:fileObject",
        "fileSet": "cr:fileSet",
        "format": "cr:format",
        "includes": "cr:includes",
        "isLiveDataset": "cr:isLiveDataset",
        "jsonPath": "cr:jsonPath",
        "key": "cr:key",
        "md5": "cr:md5",
        "parentField": "cr:parentField",
        "path": "cr:path",
        "recordSet": "cr:recordSet",
        "references": "cr:references",
        "regex": "cr:regex",
        "repeated": "cr:repeated",
        "replace": "cr:replace",
        "samplingRate": "cr:samplingRate",
        "sc": "https://schema.org/",
        "separator": "cr:separator",
        "source": "cr:source",
        "subField": "cr:subField",
        "transform": "cr:transform"
    })
}

/// The columns of `index.parquet` (table `shard_segments/1`) with their Croissant types and
/// meanings (docs/shard-format.md).
const SEGMENT_FIELDS: [(&str, &str, &str); 18] = [
    (
        "shard",
        "sc:Integer",
        "index into index.json shards (the shard file holding the segment)",
    ),
    (
        "segment_in_shard",
        "sc:Integer",
        "position of the segment in its shard",
    ),
    (
        "first_window",
        "sc:Integer",
        "shard-local index of the segment's window 0",
    ),
    (
        "n_windows",
        "sc:Integer",
        "clip windows in the segment: window j starts at segment frame j * window_stride",
    ),
    ("n_frames", "sc:Integer", "frames stored (end - start)"),
    (
        "episode_id",
        "sc:Text",
        "the episode (stable id from source and native id)",
    ),
    ("source", "sc:Text", "the source"),
    ("source_type", "sc:Text", "human, real or sim"),
    ("sub_dataset", "sc:Text", "the sub-dataset"),
    ("embodiment", "sc:Text", "the embodiment"),
    ("language", "sc:Text", "the language instruction"),
    ("target_fps", "sc:Float", "frame rate of the target grid"),
    (
        "start",
        "sc:Integer",
        "first episode frame of the segment (target grid)",
    ),
    (
        "end",
        "sc:Integer",
        "one past the segment's last episode frame",
    ),
    (
        "layout",
        "sc:Text",
        "the canvas layout (single or head_wrists)",
    ),
    (
        "block_offset",
        "sc:Integer",
        "byte offset of the segment block in the shard file",
    ),
    ("block_bytes", "sc:Integer", "bytes of the segment block"),
    (
        "signals_offset",
        "sc:Integer",
        "absolute byte offset of the block's action/state/mask arrays",
    ),
];

/// The fields of a record set read from `index.json` with a JSONPath per field.
fn json_fields(set: &str, base: &str, fields: &[(&str, &str, &str)]) -> Vec<Value> {
    fields
        .iter()
        .map(|(name, ty, desc)| {
            json!({
                "@type": "cr:Field",
                "@id": format!("{set}/{name}"),
                "name": name,
                "description": desc,
                "dataType": ty,
                "source": {
                    "fileObject": {"@id": "index.json"},
                    "extract": {"jsonPath": format!("{base}.{name}")}
                }
            })
        })
        .collect()
}

/// `croissant.json` of the inputs: `name` and `description` as in the card, `licenses` per
/// source, `base_url` prefixing every `contentUrl` (relative paths when `None`).
pub(super) fn build(
    inputs: &Inputs,
    name: &str,
    description: &str,
    licenses: &[(String, LicenseEntry)],
    base_url: Option<&str>,
) -> Vec<u8> {
    let url = |path: &str| match base_url {
        Some(b) => format!("{}/{path}", b.trim_end_matches('/')),
        None => path.to_string(),
    };
    let mut distribution = Vec::new();
    for f in &inputs.files {
        let (format, desc) = match f.path.as_str() {
            "index.json" => (
                "application/json",
                "the shard-set index: format, clip geometry, canvas layouts, frame codec, normalisation statistics, shards with sizes and BLAKE3".to_string(),
            ),
            "index.parquet" => (
                "application/x-parquet",
                "one row per stored segment (table shard_segments/1)".to_string(),
            ),
            _ => (
                "application/octet-stream",
                "a shard file: WAMSHRD1 header, then segment blocks (frame table, encoded canvas frames, 80-D action/state f32 and masks u8; docs/shard-format.md)".to_string(),
            ),
        };
        distribution.push(json!({
            "@type": "cr:FileObject",
            "@id": f.path,
            "name": f.path,
            "description": format!("{desc}; BLAKE3 {}", f.blake3),
            "contentUrl": url(&f.path),
            "contentSize": format!("{} B", f.bytes),
            "encodingFormat": format,
            "sha256": f.sha256,
        }));
    }

    let segment_fields: Vec<Value> = SEGMENT_FIELDS
        .iter()
        .map(|(name, ty, desc)| {
            json!({
                "@type": "cr:Field",
                "@id": format!("segments/{name}"),
                "name": name,
                "description": desc,
                "dataType": ty,
                "source": {
                    "fileObject": {"@id": "index.parquet"},
                    "extract": {"column": name}
                }
            })
        })
        .collect();
    let shard_fields = json_fields(
        "shards",
        "$.shards[*]",
        &[
            ("file", "sc:Text", "path of the shard file in the set"),
            ("source", "sc:Text", "the source all its segments come from"),
            ("n_segments", "sc:Integer", "segments stored"),
            ("n_frames", "sc:Integer", "frames stored"),
            ("n_windows", "sc:Integer", "clip windows (samples)"),
            ("bytes", "sc:Integer", "file size"),
            ("blake3", "sc:Text", "BLAKE3 of the file, hex"),
        ],
    );
    let g = &inputs.index.geometry;
    let mut license_urls: Vec<String> = licenses.iter().map(|(_, e)| licenses::url(e)).collect();
    license_urls.retain(|u| !u.is_empty());
    license_urls.sort();
    license_urls.dedup();
    let doc = json!({
        "@context": context(),
        "@type": "sc:Dataset",
        "conformsTo": "http://mlcommons.org/croissant/1.0",
        "name": name,
        "description": description,
        "license": license_urls,
        "url": base_url.unwrap_or("https://example.invalid/wamdata-card"),
        "version": format!("{}.0.0", inputs.index.format_version),
        "keywords": ["robotics", "embodied AI", "world-action model", "clip windows", "wamdata"],
        "isAccessibleForFree": true,
        "creator": {"@type": "sc:Organization", "name": "wamdata"},
        "citeAs": "See the sources' own citations (the card's license table lists each source).",
        "distribution": distribution,
        "recordSet": [
            {
                "@type": "cr:RecordSet",
                "@id": "segments",
                "name": "segments",
                "description": format!(
                    "one record per stored segment; a sample (clip window) is (segment, j) for 0 <= j < n_windows: frames start + j*{ws} + i*{vs} (i < {t}), actions from frame start + j*{ws} + h*{as_} (h < {h}), state at its first frame",
                    ws = g.window_stride, vs = g.video_stride, t = g.frames, as_ = g.action_stride, h = g.action_horizon
                ),
                "key": [{"@id": "segments/episode_id"}, {"@id": "segments/start"}],
                "field": segment_fields
            },
            {
                "@type": "cr:RecordSet",
                "@id": "shards",
                "name": "shards",
                "description": "one record per shard file, in epoch-order index",
                "field": shard_fields
            }
        ]
    });
    let mut out = serde_json::to_vec_pretty(&doc).unwrap_or_default();
    out.push(b'\n');
    out
}
