//! The artifact manifest: a small JSON file (`wamdata.json`) in every artifact directory (episode
//! manifest, curated manifest, plan, shard set, run, card) saying what it is and how it was made:
//! format version, producing command and tool version, the fully resolved config, digests of the
//! inputs, the files written (rows, bytes, digest) and headline counts.
//!
//! It holds no timestamps, host names or absolute output paths, so the same inputs, config and seed
//! give a byte-identical file. Keys are sorted (BTreeMap) and the JSON is pretty-printed with a
//! trailing newline.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The file name of the artifact manifest.
pub const ARTIFACT_FILE: &str = "wamdata.json";
/// The `format` value of every artifact manifest.
pub const ARTIFACT_FORMAT: &str = "wamdata.artifact";
/// The current version of the artifact-manifest format.
pub const ARTIFACT_FORMAT_VERSION: u32 = 1;

/// What kind of artifact a directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArtifactKind {
    /// `wamdata sample-data` output.
    SampleData,
    /// `wamdata ingest` output: episode table, rejects, signal tables.
    Episodes,
    /// `wamdata curate` output: curated table, metrics, report.
    Curated,
    /// `wamdata mix` output: the mixture plan.
    Plan,
    /// `wamdata shard` output: shards and index.
    Shards,
    /// `wamdata train` output: checkpoints and metrics.
    Run,
    /// `wamdata card` output.
    Card,
    /// `wamdata demo` output directory.
    Demo,
    /// `wamdata schema` exports.
    Schema,
}

/// Who made the artifact.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Producer {
    /// Always `wamdata`.
    pub tool: String,
    /// The tool's version (`CARGO_PKG_VERSION` of the CLI).
    pub version: String,
    /// The subcommand (`ingest`, `curate`, ...), not the argv (which holds local paths).
    pub command: String,
}

/// The digest of an input file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputDigest {
    /// The input as given (path or URL).
    pub uri: String,
    /// Size in bytes.
    pub bytes: u64,
    /// BLAKE3 of the content, hex.
    pub blake3: String,
}

impl InputDigest {
    /// The digest of the input `uri` whose content is `bytes`.
    pub fn of(uri: impl Into<String>, bytes: &[u8]) -> InputDigest {
        InputDigest {
            uri: uri.into(),
            bytes: bytes.len() as u64,
            blake3: digest(bytes),
        }
    }

    /// The digest of a config file (`sources.toml`, `curate.toml`, a recipe) whose text is
    /// `text`, recorded under its file name: the artifact does not depend on where the config
    /// was read from.
    pub fn of_config_file(path: &std::path::Path, text: &str) -> InputDigest {
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into());
        InputDigest::of(name, text.as_bytes())
    }
}

/// A file the artifact holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputFile {
    /// Path relative to the artifact directory.
    pub path: String,
    /// Table name and schema version (`episodes/1`), for table files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table: Option<String>,
    /// Rows, for table files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rows: Option<u64>,
    /// Size in bytes.
    pub bytes: u64,
    /// BLAKE3 of the content, hex.
    pub blake3: String,
}

impl OutputFile {
    /// Describes `content` stored at `path`.
    pub fn of(path: &str, content: &[u8]) -> OutputFile {
        OutputFile {
            path: path.to_string(),
            table: None,
            rows: None,
            bytes: content.len() as u64,
            blake3: blake3::hash(content).to_hex().to_string(),
        }
    }

    /// Marks the file as a table with `rows` rows.
    pub fn table(mut self, spec: crate::table::TableSpec, rows: u64) -> OutputFile {
        self.table = Some(format!("{}/{}", spec.name, spec.version));
        self.rows = Some(rows);
        self
    }
}

/// The artifact manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArtifactManifest {
    /// Always [`ARTIFACT_FORMAT`].
    pub format: String,
    /// [`ARTIFACT_FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// What the directory holds.
    pub kind: ArtifactKind,
    /// Who made it.
    pub producer: Producer,
    /// The fully resolved config (every default filled in).
    pub config: serde_json::Value,
    /// Inputs and their digests.
    pub inputs: Vec<InputDigest>,
    /// Files written.
    pub outputs: Vec<OutputFile>,
    /// Headline counts (`episodes`, `rejects`, `frames`, ...).
    pub counts: BTreeMap<String, u64>,
}

/// An artifact manifest that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// Not JSON or not this shape.
    #[error("{file}: invalid artifact manifest: {source}")]
    Parse {
        /// The file.
        file: String,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// Another format or a newer version.
    #[error(
        "{file}: artifact format '{format}' version {version} is not supported (this build reads '{ARTIFACT_FORMAT}' up to version {ARTIFACT_FORMAT_VERSION})"
    )]
    Unsupported {
        /// The file.
        file: String,
        /// Format found.
        format: String,
        /// Version found.
        version: u32,
    },
}

impl ArtifactManifest {
    /// A new manifest for `command` with the given kind and resolved config.
    pub fn new(
        kind: ArtifactKind,
        command: &str,
        version: &str,
        config: serde_json::Value,
    ) -> Self {
        ArtifactManifest {
            format: ARTIFACT_FORMAT.to_string(),
            format_version: ARTIFACT_FORMAT_VERSION,
            kind,
            producer: Producer {
                tool: "wamdata".into(),
                version: version.into(),
                command: command.into(),
            },
            config,
            inputs: vec![],
            outputs: vec![],
            counts: BTreeMap::new(),
        }
    }

    /// The canonical JSON bytes (pretty, sorted keys, trailing newline).
    pub fn to_json_bytes(&self) -> Vec<u8> {
        // serde_json::Value objects are BTreeMap-backed (no preserve_order), so keys are sorted.
        let value = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        let mut out = serde_json::to_vec_pretty(&value).unwrap_or_default();
        out.push(b'\n');
        out
    }

    /// Parses and checks the format and version.
    pub fn from_json_bytes(bytes: &[u8], file: &str) -> Result<Self, ArtifactError> {
        let m: ArtifactManifest =
            serde_json::from_slice(bytes).map_err(|source| ArtifactError::Parse {
                file: file.into(),
                source,
            })?;
        if m.format != ARTIFACT_FORMAT || m.format_version > ARTIFACT_FORMAT_VERSION {
            return Err(ArtifactError::Unsupported {
                file: file.into(),
                format: m.format,
                version: m.format_version,
            });
        }
        Ok(m)
    }
}

/// BLAKE3 of `content`, hex.
pub fn digest(content: &[u8]) -> String {
    blake3::hash(content).to_hex().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_determinism() {
        let mut m = ArtifactManifest::new(
            ArtifactKind::Episodes,
            "ingest",
            "0.1.0",
            serde_json::json!({"z": 1, "a": {"y": 2, "b": 3}}),
        );
        m.inputs.push(InputDigest {
            uri: "sources.toml".into(),
            bytes: 3,
            blake3: digest(b"abc"),
        });
        m.outputs.push(OutputFile::of("episodes.parquet", b"xyz"));
        m.counts.insert("episodes".into(), 7);
        let a = m.to_json_bytes();
        assert_eq!(a, m.clone().to_json_bytes());
        let text = String::from_utf8(a.clone()).unwrap();
        assert!(
            text.find("\"a\"").unwrap() < text.find("\"z\"").unwrap(),
            "keys sorted"
        );
        assert!(text.ends_with("}\n"));
        assert_eq!(ArtifactManifest::from_json_bytes(&a, "x").unwrap(), m);
        let newer = text.replace("\"format_version\": 1", "\"format_version\": 99");
        let err = ArtifactManifest::from_json_bytes(newer.as_bytes(), "dir/wamdata.json")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("dir/wamdata.json") && err.contains("99"),
            "{err}"
        );
    }
}
