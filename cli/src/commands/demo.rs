//! `wamdata demo`: every stage end to end on the embedded sample: the data contract (the action
//! space, the reason vocabulary and the table schemas, as `wamdata schema ... --json` prints
//! them, with its artifact manifest), the `small` sample with its ground truth (`sample/`), its
//! episode manifest (`episodes/`, from the sample's `sources.toml`), the curated manifest with
//! its report (`curated/`, the built-in curate config), the mixture plan (`plan/`, the sample's
//! `recipe.toml`), the shard set (`shards/`), one epoch of the default small model (`run/`),
//! the held-out evaluation of its predicted action chunks against the mean-action baseline
//! (`run/eval.json`), one held-out window's predicted chunk in slot and native units through
//! the index maps the shard index records (`run/predict.json`) and the dataset card (`card/`). `--scale tiny`
//! runs the same on the tiny sample, `--sample DIR` on a copy of a sample `wamdata sample-data`
//! wrote before (the tests pass the tiny sample they share), `--max-steps` stops training early
//! and `--eval N` evaluates N held-out windows instead of 64.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use wamdata_manifests::artifact::{ArtifactKind, ArtifactManifest};
use wamdata_manifests::artifact_io::{ArtifactWriter, Staging};
use wamdata_manifests::ground_truth::{GROUND_TRUTH_FILE, GroundTruth};
use wamdata_manifests::store::Location;

use crate::GlobalArgs;
use crate::commands::{card, curate, ingest, mix, predict, sample_data, schema, shard, train};
use crate::output::{self, thousands};
use wamdata_sample::Scale;

/// `wamdata demo` arguments.
#[derive(Debug, Args)]
pub(crate) struct DemoArgs {
    /// Output directory (created; existing files of a previous demo are replaced).
    #[arg(long, default_value = "wamdata-demo")]
    out: PathBuf,
    /// Stop training after N steps (the schedule still spans the epoch): a quick check of the
    /// whole pipeline; the default trains the full epoch.
    #[arg(long, value_name = "N")]
    max_steps: Option<u64>,
    /// The sample's scale: small (the demo), tiny (a quick check of the pipeline, as the tests
    /// run it) or medium.
    #[arg(long, default_value = "small", value_parser = ["tiny", "small", "medium"])]
    scale: String,
    /// Use the sample `wamdata sample-data` wrote into DIR (copied into `sample/`) instead of
    /// generating one; the stages after it are the same.
    #[arg(long, value_name = "DIR", conflicts_with = "scale")]
    sample: Option<PathBuf>,
    /// Held-out windows the predict stage evaluates, the model against the mean-action
    /// baseline (spread evenly over the held-out episodes).
    #[arg(long, value_name = "N", default_value_t = 64)]
    eval: usize,
}

#[derive(Debug, Serialize)]
struct StageJson {
    stage: &'static str,
    status: String,
    /// Wall-clock seconds the stage took.
    seconds: f64,
    outputs: Vec<String>,
}

#[derive(Debug, Serialize)]
struct DemoJson {
    out: String,
    stages: Vec<StageJson>,
}

pub(crate) fn run(args: DemoArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let out_str = args.out.to_string_lossy().to_string();
    let out = Location::parse(&out_str).with_context(|| format!("demo output '{out_str}'"))?;
    let mut clock = std::time::Instant::now();
    let manifest = ArtifactManifest::new(
        ArtifactKind::Demo,
        "demo",
        env!("CARGO_PKG_VERSION"),
        serde_json::json!({}),
    );
    let docs: [(&str, Vec<u8>); 3] = [
        ("action_space.json", to_json(&schema::action_space_json())?),
        ("reasons.json", to_json(&schema::reasons_json())?),
        ("tables.json", to_json(&schema::tables_json())?),
    ];
    // the demo's own wamdata.json covers the contract files; each stage's directory has its own
    let w = ArtifactWriter::create(&out, manifest, Staging::InPlace, false)?;
    let mut written = Vec::new();
    for (name, bytes) in docs {
        let path = format!("contract/{name}");
        w.put(&path, bytes)?;
        written.push(path);
    }
    w.finish([
        ("action_slots", 80),
        ("reason_codes", wamdata_manifests::Reason::ALL.len() as u64),
    ])?;
    tracing::info!(out = %out, "demo outputs written");

    let mut stages = vec![StageJson {
        seconds: lap(&mut clock),
        stage: "contract",
        status: "done".into(),
        outputs: written,
    }];

    // sample-data: the small sample, in native layouts, with its ground truth (or a copy of
    // the one `--sample` names)
    let sample_dir = args.out.join("sample");
    let status = match &args.sample {
        None => {
            if !global.quiet {
                eprintln!("writing the sample (scale {}, seed 0) …", args.scale);
            }
            let scale = Scale::parse(&args.scale).context("clap checked the scale")?;
            let report = sample_data::write(&sample_dir, 0, scale, true)?;
            let n_episodes: usize = report.sources.iter().map(|s| s.n_episodes).sum();
            format!(
                "done: {n_episodes} episodes of {} sources, {} files",
                report.sources.len(),
                report.n_files
            )
        }
        Some(from) => {
            if !global.quiet {
                eprintln!("copying the sample {} …", from.display());
            }
            copy_sample(from, &sample_dir)?
        }
    };
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "sample-data",
        status,
        outputs: vec!["sample/".into(), "sample/ground_truth.json".into()],
    });

    // ingest: the sample's sources.toml → the episode manifest
    let episodes_dir = args.out.join("episodes");
    let (ingested, episodes_uri) = ingest::write(
        &sample_dir.join("sources.toml"),
        &episodes_dir.to_string_lossy(),
        global.quiet,
    )?;
    ingest::refuse_empty(&ingested, &episodes_uri)?;
    let skipped: Vec<String> = ingested
        .skipped_sources
        .iter()
        .map(|s| s.source.clone())
        .collect();
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "ingest",
        status: format!(
            "done: {} episodes, {} rejected{}",
            ingested.episodes,
            ingested.rejects,
            if skipped.is_empty() {
                String::new()
            } else {
                format!(" (skipped, no reader yet: {})", skipped.join(", "))
            }
        ),
        outputs: vec![
            "episodes/episodes.parquet".into(),
            "episodes/rejects.parquet".into(),
            "episodes/signals/".into(),
        ],
    });

    // curate: the episode manifest → the curated manifest and its report (one task)
    let curated_dir = args.out.join("curated");
    if curated_dir.is_dir() {
        // a previous demo's job state would be resumed, not replaced
        std::fs::remove_dir_all(&curated_dir)
            .with_context(|| format!("cannot replace {}", curated_dir.display()))?;
    }
    let curated_str = curated_dir.to_string_lossy().to_string();
    let outcome = curate::write(
        &episodes_dir.to_string_lossy(),
        &curated_str,
        None,
        wamdata_curate::job::Task::SINGLE,
        1,
        global.quiet,
    )?;
    let report = outcome
        .report
        .as_ref()
        .context("the curation job of the demo did not merge")?;
    let t = &report.total;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "curate",
        status: format!(
            "done: {} episodes, {} kept, {} trimmed, {} dropped; accounting {}",
            t.input_episodes,
            t.kept,
            t.trimmed,
            t.dropped,
            if report.accounting_ok { "ok" } else { "FAILED" }
        ),
        outputs: vec![
            "curated/curated.parquet".into(),
            "curated/report.md".into(),
            "curated/report.json".into(),
            "curated/calibration.json".into(),
            "curated/metrics/".into(),
        ],
    });

    // mix: the curated manifest and the sample's recipe → the mixture plan
    let (planned, _) = mix::write(
        &curated_str,
        Some(&sample_dir.join("recipe.toml")),
        None,
        &args.out.join("plan").to_string_lossy(),
        false,
    )?;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "mix",
        status: format!(
            "done: {} episodes, {} frames, {} clip windows sampled",
            thousands(planned.sampled_episodes),
            thousands(planned.sampled_frames),
            thousands(planned.sampled_windows)
        ),
        outputs: vec!["plan/plan.parquet".into(), "plan/plan.json".into()],
    });

    // shard: the plan → the shard set (the episode manifest found through the lineage)
    let shards_dir = args.out.join("shards");
    let shards_str = shards_dir.to_string_lossy().to_string();
    let plan_str = args.out.join("plan").to_string_lossy().to_string();
    if !global.quiet {
        eprintln!("writing the shard set …");
    }
    let sharded = shard::write(
        &plan_str,
        &shards_str,
        None,
        Some(&episodes_dir.to_string_lossy()),
        &crate::progress::Bar::new(global.quiet),
    )?;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "shard",
        status: format!(
            "done: {} segments, {} frames, {} windows in {} shards, {:.0} bytes/frame",
            thousands(sharded.n_segments),
            thousands(sharded.n_frames),
            thousands(sharded.n_windows),
            sharded.n_shards,
            sharded.bytes_per_frame
        ),
        outputs: vec!["shards/index.json".into(), "shards/index.parquet".into()],
    });

    // train: one epoch of the small CPU model on the shard set, with the demo's settings
    // (`wamdata_train::config::DEMO_TOML`: lr 1e-3, a quarter of the episodes held out)
    let run_dir = args.out.join("run");
    if run_dir.is_dir() {
        // a previous demo's run would be refused (a fresh run needs an empty directory)
        std::fs::remove_dir_all(&run_dir)
            .with_context(|| format!("cannot replace {}", run_dir.display()))?;
    }
    if !global.quiet {
        eprintln!("training one epoch of the default model …");
    }
    let train_toml = args.out.join("train.toml");
    Location::parse(&train_toml.to_string_lossy())?
        .write(wamdata_train::config::DEMO_TOML.as_bytes().to_vec())?;
    let trained = train::write(
        &shards_dir,
        &run_dir,
        Some(&train_toml),
        false,
        None,
        args.max_steps,
        global.quiet,
    )?;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "train",
        status: format!(
            "done: {} steps, {} parameters, loss {} → {} (first/last tenth), {:.1} windows/s",
            trained.step,
            thousands(trained.n_params as u64),
            trained
                .loss_first_tenth
                .map_or_else(|| "-".into(), |l| format!("{l:.4}")),
            trained
                .loss_last_tenth
                .map_or_else(|| "-".into(), |l| format!("{l:.4}")),
            trained.samples_per_s
        ),
        outputs: vec![
            "train.toml".into(),
            "run/metrics.jsonl".into(),
            "run/checkpoints/".into(),
        ],
    });

    // predict: the held-out windows, model against the mean-action baseline
    let mut predictor = wamdata_train::Predictor::load(&run_dir)?;
    let set = wamdata_shards::ShardSet::open(&shards_dir)
        .with_context(|| format!("opening the shard set {}", shards_dir.display()))?;
    // the index maps the shard index recorded: the example chunk comes back in native units
    predictor.set_index_maps(wamdata_train::native::IndexMaps::of_shard_set(set.index())?);
    let eval = predictor.evaluate(&set, args.eval, 0, 1)?;
    let eval_bytes = to_json(&eval)?;
    let eval_path = run_dir.join("eval.json");
    Location::parse(&eval_path.to_string_lossy())?.write(eval_bytes)?;
    // one held-out window in full, as `wamdata predict --window K --sources …` prints it
    let example = predictor
        .held_out_windows(&set)
        .first()
        .map(|r| wamdata_train::predict::flat_index(&set, r))
        .context("no held-out window for the example prediction")?;
    let doc = predict::window_output(&predictor, &set, example, 0, 1)?;
    let example_path = run_dir.join("predict.json");
    Location::parse(&example_path.to_string_lossy())?.write(to_json(&doc)?)?;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "predict",
        status: format!(
            "done: {} held-out windows of {} episodes, action MSE {:.4} vs mean-action baseline {:.4}; window {example} in native units",
            eval.n_windows, eval.n_episodes, eval.model_mse, eval.baseline_mse
        ),
        outputs: vec!["run/eval.json".into(), "run/predict.json".into()],
    });

    // card: the dataset card of the plan and shard set
    let card_dir = args.out.join("card");
    let carded = card::write(&card::CardRequest {
        plan: &plan_str,
        shards: &shards_str,
        out: &card_dir.to_string_lossy(),
        quiet: global.quiet,
        ..Default::default()
    })?;
    stages.push(StageJson {
        seconds: lap(&mut clock),
        stage: "card",
        status: format!(
            "done: {} files, {} sources, {} windows",
            carded.files.len(),
            carded.sources.len(),
            thousands(carded.n_windows)
        ),
        outputs: vec![
            "card/README.md".into(),
            "card/croissant.json".into(),
            "card/plots/".into(),
        ],
    });

    let doc = DemoJson {
        out: out.uri().to_string(),
        stages,
    };
    if global.json {
        return output::print_json(&doc);
    }
    let rows: Vec<Vec<String>> = doc
        .stages
        .iter()
        .map(|s| {
            vec![
                s.stage.to_string(),
                format!("{:.0} s", s.seconds),
                s.status.clone(),
                s.outputs.join(", "),
            ]
        })
        .collect();
    let mut text = format!("wamdata demo → {}\n\n", doc.out);
    text.push_str(&output::table(
        &["stage", "time", "status", "outputs"],
        &rows,
        &[1],
    ));
    let total: f64 = doc.stages.iter().map(|s| s.seconds).sum();
    text.push_str(&format!(
        "\ntotal {:.0} s ({:.1} min)\n",
        total,
        total / 60.0
    ));
    output::print(&text)?;
    Ok(())
}

/// Copies the sample `wamdata sample-data` wrote into `from` to `to` (replacing a previous
/// demo's sample; nothing to do when both name the same directory); the stage's status line.
fn copy_sample(from: &Path, to: &Path) -> anyhow::Result<String> {
    let truth_path = from.join(GROUND_TRUTH_FILE);
    let bytes = std::fs::read(&truth_path).with_context(|| {
        format!(
            "--sample {}: no readable {GROUND_TRUTH_FILE}; pass a directory `wamdata sample-data` wrote",
            from.display()
        )
    })?;
    let truth = GroundTruth::from_json(&bytes, &truth_path.to_string_lossy())?;
    for name in ["sources.toml", "recipe.toml"] {
        anyhow::ensure!(
            from.join(name).is_file(),
            "--sample {}: no {name}; pass a directory `wamdata sample-data` wrote",
            from.display()
        );
    }
    let same = match (from.canonicalize(), to.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    let inside = match (from.canonicalize(), std::path::absolute(to)) {
        (Ok(a), Ok(b)) => !same && b.starts_with(&a),
        _ => false,
    };
    anyhow::ensure!(
        !inside,
        "--sample {}: the demo's output {} lies inside it; choose another --out",
        from.display(),
        to.display()
    );
    let n_files = if same {
        count_files(to)?
    } else {
        if to.exists() {
            std::fs::remove_dir_all(to)
                .with_context(|| format!("cannot replace {}", to.display()))?;
        }
        copy_dir(from, to)?
    };
    let mut sources: Vec<&str> = truth.episodes.iter().map(|e| e.source.as_str()).collect();
    sources.sort_unstable();
    sources.dedup();
    Ok(format!(
        "done: {} episodes of {} sources, {n_files} files (copied from {}, scale {}, seed {})",
        truth.episodes.len(),
        sources.len(),
        from.display(),
        truth.scale,
        truth.seed
    ))
}

/// Copies the tree `from` into `to` (created); the number of files.
fn copy_dir(from: &Path, to: &Path) -> anyhow::Result<usize> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    let mut n = 0;
    for entry in
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?
    {
        let entry = entry.with_context(|| format!("cannot read {}", from.display()))?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if entry.file_type()?.is_dir() {
            n += copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst)
                .with_context(|| format!("cannot copy {} to {}", src.display(), dst.display()))?;
            n += 1;
        }
    }
    Ok(n)
}

/// The number of files under `dir`.
fn count_files(dir: &Path) -> anyhow::Result<usize> {
    let mut n = 0;
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        n += if entry.file_type()?.is_dir() {
            count_files(&entry.path())?
        } else {
            1
        };
    }
    Ok(n)
}

/// Seconds since `clock`, which restarts.
fn lap(clock: &mut std::time::Instant) -> f64 {
    let s = clock.elapsed().as_secs_f64();
    *clock = std::time::Instant::now();
    (s * 10.0).round() / 10.0
}

fn to_json<T: Serialize>(v: &T) -> anyhow::Result<Vec<u8>> {
    let mut b = serde_json::to_vec_pretty(v)?;
    b.push(b'\n');
    Ok(b)
}
