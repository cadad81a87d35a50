//! `wamdata schema`: the data contract as printed tables or JSON.
//!
//! JSON schemas (stable):
//! - `action-space`: `{version, dim, blocks: [{name, start, end}], slots: [{index, block, part,
//!   name, unit, meaning}]}`
//! - `reasons`: `{reasons: [{code, stage, description}]}`
//! - `tables`: `{tables: [{name, version, file, columns: [{name, type, nullable}]}]}`

use clap::{Args, Subcommand};
use serde::Serialize;
use wamdata_manifests::action_space::{
    ACTION_DIM, ACTION_SPACE_VERSION, LEFT_ARM_START, RESERVED_START, RIGHT_ARM_START, Slot, slots,
};
use wamdata_manifests::reason::{Reason, Stage};
use wamdata_manifests::{curated, episode, plan, rejects, signals, table};

use crate::GlobalArgs;
use crate::output;

/// `wamdata schema` arguments.
#[derive(Debug, Args)]
pub(crate) struct SchemaArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// The 80 slots of the unified action/state space: index, block, name, unit.
    ActionSpace,
    /// The reason codes every removal, drop and reject carries.
    Reasons,
    /// The Parquet tables of the manifests: columns, types, nullability.
    Tables,
}

#[derive(Serialize)]
struct BlockJson {
    name: &'static str,
    start: usize,
    end: usize,
}

/// The `action-space` JSON document.
#[derive(Serialize)]
pub(crate) struct ActionSpaceJson {
    version: &'static str,
    dim: usize,
    blocks: Vec<BlockJson>,
    slots: Vec<Slot>,
}

/// The action space as its JSON document.
pub(crate) fn action_space_json() -> ActionSpaceJson {
    ActionSpaceJson {
        version: ACTION_SPACE_VERSION,
        dim: ACTION_DIM,
        blocks: vec![
            BlockJson {
                name: "left_arm",
                start: LEFT_ARM_START,
                end: RIGHT_ARM_START,
            },
            BlockJson {
                name: "right_arm",
                start: RIGHT_ARM_START,
                end: RESERVED_START,
            },
            BlockJson {
                name: "reserved",
                start: RESERVED_START,
                end: ACTION_DIM,
            },
        ],
        slots: slots(),
    }
}

#[derive(Serialize)]
struct ReasonJson {
    code: &'static str,
    stage: Stage,
    description: &'static str,
}

/// The reasons JSON document.
#[derive(Serialize)]
pub(crate) struct ReasonsJson {
    reasons: Vec<ReasonJson>,
}

/// The reason vocabulary as its JSON document.
pub(crate) fn reasons_json() -> ReasonsJson {
    ReasonsJson {
        reasons: Reason::ALL
            .iter()
            .map(|r| ReasonJson {
                code: r.code(),
                stage: r.stage(),
                description: r.description(),
            })
            .collect(),
    }
}

#[derive(Serialize)]
struct ColumnJson {
    name: String,
    #[serde(rename = "type")]
    data_type: String,
    nullable: bool,
}

#[derive(Serialize)]
struct TableJson {
    name: &'static str,
    version: u32,
    file: &'static str,
    columns: Vec<ColumnJson>,
}

/// The tables JSON document.
#[derive(Serialize)]
pub(crate) struct TablesJson {
    tables: Vec<TableJson>,
}

/// The manifest table schemas as their JSON document.
pub(crate) fn tables_json() -> TablesJson {
    let entry =
        |spec: table::TableSpec, file: &'static str, schema: arrow_schema::SchemaRef| TableJson {
            name: spec.name,
            version: spec.version,
            file,
            columns: schema
                .fields()
                .iter()
                .map(|f| ColumnJson {
                    name: f.name().clone(),
                    data_type: f.data_type().to_string(),
                    nullable: f.is_nullable(),
                })
                .collect(),
        };
    TablesJson {
        tables: table_schemas()
            .into_iter()
            .map(|(spec, file, schema)| entry(spec, file, schema))
            .collect(),
    }
}

fn table_schemas() -> Vec<(table::TableSpec, &'static str, arrow_schema::SchemaRef)> {
    vec![
        (
            episode::EPISODES_TABLE,
            episode::EPISODES_FILE,
            episode::episodes_schema(),
        ),
        (
            curated::CURATED_TABLE,
            curated::CURATED_FILE,
            curated::curated_schema(),
        ),
        (
            rejects::REJECTS_TABLE,
            rejects::REJECTS_FILE,
            rejects::rejects_schema(),
        ),
        (
            signals::SIGNALS_TABLE,
            "signals/<episode_id>.parquet",
            signals::signals_schema(
                &wamdata_manifests::EpisodeId::from_stored("<episode_id>"),
                &[],
            ),
        ),
        (plan::PLAN_TABLE, plan::PLAN_FILE, plan::plan_schema()),
    ]
}

/// One row per leaf column; list-of-struct children appear as `parent[].child`.
fn flatten(f: &arrow_schema::Field, prefix: &str, rows: &mut Vec<Vec<String>>) {
    use arrow_schema::DataType;
    let name = format!("{prefix}{}", f.name());
    let need = if f.is_nullable() {
        "nullable"
    } else {
        "required"
    }
    .to_string();
    match f.data_type() {
        DataType::List(item) => match item.data_type() {
            DataType::Struct(children) => {
                rows.push(vec![name.clone(), "list<struct>".into(), need]);
                for c in children {
                    flatten(c, &format!("{name}[]."), rows);
                }
            }
            t => rows.push(vec![name, format!("list<{}>", short(t)), need]),
        },
        t => rows.push(vec![name, short(t), need]),
    }
}

fn short(t: &arrow_schema::DataType) -> String {
    match t {
        arrow_schema::DataType::FixedSizeList(item, n) => {
            format!("{}[{n}]", short(item.data_type()))
        }
        t => t.to_string().to_lowercase().replace("utf8", "string"),
    }
}

pub(crate) fn run(args: SchemaArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    match args.what {
        What::ActionSpace => {
            let doc = action_space_json();
            if global.json {
                return output::print_json(&doc);
            }
            let rows: Vec<Vec<String>> = doc
                .slots
                .iter()
                .map(|s| {
                    vec![
                        s.index.to_string(),
                        serde_json::to_value(s.block)
                            .ok()
                            .and_then(|v| v.as_str().map(str::to_string))
                            .unwrap_or_default(),
                        s.name.clone(),
                        s.unit.to_string(),
                    ]
                })
                .collect();
            let mut text = format!("{} ({} slots)\n\n", doc.version, doc.dim);
            text.push_str(&output::table(
                &["index", "block", "name", "unit"],
                &rows,
                &[0],
            ));
            output::print(&text)?;
        }
        What::Reasons => {
            let doc = reasons_json();
            if global.json {
                return output::print_json(&doc);
            }
            let rows: Vec<Vec<String>> = doc
                .reasons
                .iter()
                .map(|r| vec![r.code.to_string(), r.description.to_string()])
                .collect();
            output::print(&output::table(&["code", "meaning"], &rows, &[]))?;
        }
        What::Tables => {
            let doc = tables_json();
            if global.json {
                return output::print_json(&doc);
            }
            let mut text = String::new();
            for (spec, file, schema) in table_schemas() {
                text.push_str(&format!(
                    "{} (schema version {}) — {file}\n",
                    spec.name, spec.version
                ));
                let mut rows = Vec::new();
                for f in schema.fields() {
                    flatten(f, "", &mut rows);
                }
                text.push_str(&output::table(&["column", "type", ""], &rows, &[]));
                text.push('\n');
            }
            output::print(&text)?;
        }
    }
    Ok(())
}
