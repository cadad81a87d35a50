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

/// The demo's directories, one per stage, under `--out`.
struct Dirs {
    sample: PathBuf,
    episodes: PathBuf,
    curated: PathBuf,
    plan: PathBuf,
    shards: PathBuf,
    run: PathBuf,
    card: PathBuf,
}

impl Dirs {
    fn under(out: &Path) -> Dirs {
        Dirs {
            sample: out.join("sample"),
            episodes: out.join("episodes"),
            curated: out.join("curated"),
            plan: out.join("plan"),
            shards: out.join("shards"),
            run: out.join("run"),
            card: out.join("card"),
        }
    }
}

/// The stages done so far, each with the seconds it took.
struct Stages {
    clock: std::time::Instant,
    done: Vec<StageJson>,
}

impl Stages {
    /// Records the stage that just ended (its time is the time since the previous one ended).
    fn push(&mut self, stage: &'static str, status: String, outputs: &[&str]) {
        self.done.push(StageJson {
            seconds: lap(&mut self.clock),
            stage,
            status,
            outputs: outputs.iter().map(|o| o.to_string()).collect(),
        });
    }
}

fn str_of(p: &Path) -> String {
    p.to_string_lossy().to_string()
}

pub(crate) fn run(args: DemoArgs, global: &GlobalArgs) -> anyhow::Result<()> {
    let out_str = str_of(&args.out);
    let out = Location::parse(&out_str).with_context(|| format!("demo output '{out_str}'"))?;
    let mut stages = Stages {
        clock: std::time::Instant::now(),
        done: Vec::new(),
    };
    let written = write_contract(&out)?;
    stages.done.push(StageJson {
        seconds: lap(&mut stages.clock),
        stage: "contract",
        status: "done".into(),
        outputs: written,
    });
    let dirs = Dirs::under(&args.out);
    let status = sample_stage(&args, global, &dirs)?;
    stages.push(
        "sample-data",
        status,
        &["sample/", "sample/ground_truth.json"],
    );
    let status = ingest_stage(global, &dirs)?;
    stages.push(
        "ingest",
        status,
        &[
            "episodes/episodes.parquet",
            "episodes/rejects.parquet",
            "episodes/signals/",
        ],
    );
    let status = curate_stage(global, &dirs)?;
    stages.push(
        "curate",
        status,
        &[
            "curated/curated.parquet",
            "curated/report.md",
            "curated/report.json",
            "curated/calibration.json",
            "curated/metrics/",
        ],
    );
    let status = mix_stage(&dirs)?;
    stages.push("mix", status, &["plan/plan.parquet", "plan/plan.json"]);
    let status = shard_stage(global, &dirs)?;
    stages.push(
        "shard",
        status,
        &["shards/index.json", "shards/index.parquet"],
    );
    let status = train_stage(&args, global, &dirs)?;
    stages.push(
        "train",
        status,
        &["train.toml", "run/metrics.jsonl", "run/checkpoints/"],
    );
    let status = predict_stage(&args, &dirs)?;
    stages.push("predict", status, &["run/eval.json", "run/predict.json"]);
    let status = card_stage(global, &dirs)?;
    stages.push(
        "card",
        status,
        &["card/README.md", "card/croissant.json", "card/plots/"],
    );
    let doc = DemoJson {
        out: out.uri().to_string(),
        stages: stages.done,
    };
    if global.json {
        return output::print_json(&doc);
    }
    output::print(&render(&doc))?;
    Ok(())
}

/// The contract files (the action space, the reason vocabulary, the table schemas) and the
/// demo's own `wamdata.json`, which covers them (each stage's directory has its own); the paths
/// written.
fn write_contract(out: &Location) -> anyhow::Result<Vec<String>> {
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
    let w = ArtifactWriter::create(out, manifest, Staging::InPlace, false)?;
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
    Ok(written)
}

/// sample-data: the sample, in native layouts, with its ground truth (or a copy of the one
/// `--sample` names).
fn sample_stage(args: &DemoArgs, global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    match &args.sample {
        None => {
            if !global.quiet {
                eprintln!("writing the sample (scale {}, seed 0) …", args.scale);
            }
            let scale = Scale::parse(&args.scale).context("clap checked the scale")?;
            let report = sample_data::write(&dirs.sample, 0, scale, true)?;
            let n_episodes: usize = report.sources.iter().map(|s| s.n_episodes).sum();
            Ok(format!(
                "done: {n_episodes} episodes of {} sources, {} files",
                report.sources.len(),
                report.n_files
            ))
        }
        Some(from) => {
            if !global.quiet {
                eprintln!("copying the sample {} …", from.display());
            }
            copy_sample(from, &dirs.sample)
        }
    }
}

/// ingest: the sample's sources.toml → the episode manifest.
fn ingest_stage(global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    let (ingested, episodes_uri) = ingest::write(
        &dirs.sample.join("sources.toml"),
        &str_of(&dirs.episodes),
        global.quiet,
    )?;
    ingest::refuse_empty(&ingested, &episodes_uri)?;
    let skipped: Vec<String> = ingested
        .skipped_sources
        .iter()
        .map(|s| s.source.clone())
        .collect();
    Ok(format!(
        "done: {} episodes, {} rejected{}",
        ingested.episodes,
        ingested.rejects,
        if skipped.is_empty() {
            String::new()
        } else {
            format!(" (skipped, no reader yet: {})", skipped.join(", "))
        }
    ))
}

/// curate: the episode manifest → the curated manifest and its report (one task).
fn curate_stage(global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    if dirs.curated.is_dir() {
        // a previous demo's job state would be resumed, not replaced
        std::fs::remove_dir_all(&dirs.curated)
            .with_context(|| format!("cannot replace {}", dirs.curated.display()))?;
    }
    let outcome = curate::write(
        &str_of(&dirs.episodes),
        &str_of(&dirs.curated),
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
    Ok(format!(
        "done: {} episodes, {} kept, {} trimmed, {} dropped; accounting {}",
        t.input_episodes,
        t.kept,
        t.trimmed,
        t.dropped,
        if report.accounting_ok { "ok" } else { "FAILED" }
    ))
}

/// mix: the curated manifest and the sample's recipe → the mixture plan.
fn mix_stage(dirs: &Dirs) -> anyhow::Result<String> {
    let (planned, _) = mix::write(
        &str_of(&dirs.curated),
        Some(&dirs.sample.join("recipe.toml")),
        None,
        &str_of(&dirs.plan),
        false,
    )?;
    Ok(format!(
        "done: {} episodes, {} frames, {} clip windows sampled",
        thousands(planned.sampled_episodes),
        thousands(planned.sampled_frames),
        thousands(planned.sampled_windows)
    ))
}

/// shard: the plan → the shard set (the episode manifest found through the lineage).
fn shard_stage(global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    if !global.quiet {
        eprintln!("writing the shard set …");
    }
    let sharded = shard::write(
        &str_of(&dirs.plan),
        &str_of(&dirs.shards),
        None,
        Some(&str_of(&dirs.episodes)),
        &crate::progress::Bar::new(global.quiet),
    )?;
    Ok(format!(
        "done: {} segments, {} frames, {} windows in {} shards, {:.0} bytes/frame",
        thousands(sharded.n_segments),
        thousands(sharded.n_frames),
        thousands(sharded.n_windows),
        sharded.n_shards,
        sharded.bytes_per_frame
    ))
}

/// train: one epoch of the small CPU model on the shard set, with the demo's settings
/// (`wamdata_train::config::DEMO_TOML`: lr 1e-3, a quarter of the episodes held out), written
/// beside the stages as `train.toml`.
fn train_stage(args: &DemoArgs, global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    if dirs.run.is_dir() {
        // a previous demo's run would be refused (a fresh run needs an empty directory)
        std::fs::remove_dir_all(&dirs.run)
            .with_context(|| format!("cannot replace {}", dirs.run.display()))?;
    }
    if !global.quiet {
        eprintln!("training one epoch of the default model …");
    }
    let train_toml = args.out.join("train.toml");
    Location::parse(&str_of(&train_toml))?
        .write(wamdata_train::config::DEMO_TOML.as_bytes().to_vec())?;
    let trained = train::write(
        &dirs.shards,
        &dirs.run,
        Some(&train_toml),
        false,
        None,
        args.max_steps,
        global.quiet,
    )?;
    let loss = |l: Option<f32>| l.map_or_else(|| "-".into(), |l| format!("{l:.4}"));
    Ok(format!(
        "done: {} steps, {} parameters, loss {} → {} (first/last tenth), {:.1} windows/s",
        trained.step,
        thousands(trained.n_params as u64),
        loss(trained.loss_first_tenth),
        loss(trained.loss_last_tenth),
        trained.samples_per_s
    ))
}

/// predict: the held-out windows, model against the mean-action baseline (`run/eval.json`),
/// and one held-out window in full, as `wamdata predict --window K --sources …` prints it, in
/// native units through the index maps the shard index recorded (`run/predict.json`).
fn predict_stage(args: &DemoArgs, dirs: &Dirs) -> anyhow::Result<String> {
    let mut predictor = wamdata_train::Predictor::load(&dirs.run)?;
    let set = wamdata_shards::ShardSet::open(&dirs.shards)
        .with_context(|| format!("opening the shard set {}", dirs.shards.display()))?;
    predictor.set_index_maps(wamdata_train::native::IndexMaps::of_shard_set(set.index())?);
    let eval = predictor.evaluate(&set, args.eval, 0, 1)?;
    Location::parse(&str_of(&dirs.run.join("eval.json")))?.write(to_json(&eval)?)?;
    let example = predictor
        .held_out_windows(&set)
        .first()
        .map(|r| wamdata_train::predict::flat_index(&set, r))
        .context("no held-out window for the example prediction")?;
    let doc = predict::window_output(&predictor, &set, example, 0, 1)?;
    Location::parse(&str_of(&dirs.run.join("predict.json")))?.write(to_json(&doc)?)?;
    Ok(format!(
        "done: {} held-out windows of {} episodes, action MSE {:.4} vs mean-action baseline {:.4}; window {example} in native units",
        eval.n_windows, eval.n_episodes, eval.model_mse, eval.baseline_mse
    ))
}

/// card: the dataset card of the plan and shard set.
fn card_stage(global: &GlobalArgs, dirs: &Dirs) -> anyhow::Result<String> {
    let carded = card::write(&card::CardRequest {
        plan: &str_of(&dirs.plan),
        shards: &str_of(&dirs.shards),
        out: &str_of(&dirs.card),
        quiet: global.quiet,
        ..Default::default()
    })?;
    Ok(format!(
        "done: {} files, {} sources, {} windows",
        carded.files.len(),
        carded.sources.len(),
        thousands(carded.n_windows)
    ))
}

/// The stage table the demo prints.
fn render(doc: &DemoJson) -> String {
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
    text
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
