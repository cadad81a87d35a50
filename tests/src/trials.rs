//! Kill-and-rerun trials of one stage ([`run_trials`]): an uninterrupted reference run, then
//! per trial a fresh output directory, SIGKILLs at seeded moments (each after a kill, the same
//! command again — or the stage's resume command — is the next victim), the check that every
//! file under a final name is complete after each kill, a rerun to success, the check that no
//! temporary file is left, and the comparison with the reference.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::faults::{
    Completeness, Kill, Seeded, incomplete_files, kill_after, run_timed, temporary_paths,
};

/// The command of a run into an output directory.
pub type ArgsFn = Box<dyn Fn(&Path) -> Vec<String>>;
/// Compares a finished output with the reference: `Err(what differs)`.
pub type CompareFn = Box<dyn Fn(&Path, &Path) -> Result<(), String>>;

/// A stage under test.
pub struct Stage {
    /// Its name in the table (`curate`, `shard`, `train`).
    pub name: &'static str,
    /// The command of a first run into the directory.
    pub args: ArgsFn,
    /// The command a user reruns over a killed directory (the same command, or `--resume`).
    pub rerun: ArgsFn,
    /// Files whose bytes differ between runs (timings): format-checked only.
    pub volatile: Vec<String>,
    /// The final comparison with the uninterrupted run.
    pub compare: CompareFn,
}

/// The outcome of [`run_trials`].
#[derive(Debug, Clone, Default)]
pub struct TrialsReport {
    /// The stage.
    pub stage: String,
    /// Trials run.
    pub trials: usize,
    /// Trials where no kill left a partial file under a final name, the rerun succeeded and
    /// left no temporary file.
    pub survived: usize,
    /// Trials whose final output equals the uninterrupted run's.
    pub identical: usize,
    /// Kills sent (some may land after the process had finished).
    pub kills: usize,
    /// Kills that landed after the process had finished.
    pub kills_after_exit: usize,
    /// The uninterrupted run's wall time.
    pub clean: Duration,
    /// What went wrong, one line per problem (trial number first).
    pub failures: Vec<String>,
}

impl TrialsReport {
    /// One row of the table: stage, trials, survived, identical, kills (after exit), clean
    /// run's seconds.
    pub fn row(&self) -> String {
        format!(
            "| {:<7} | {:>6} | {:>8} | {:>9} | {:>5} ({:>2} after exit) | {:>8.2} |",
            self.stage,
            self.trials,
            self.survived,
            self.identical,
            self.kills,
            self.kills_after_exit,
            self.clean.as_secs_f64()
        )
    }

    /// The table's header lines.
    pub fn header() -> String {
        "| stage   | trials | survived | identical | kills                | clean, s |\n\
         |---------|--------|----------|-----------|----------------------|----------|"
            .to_string()
    }
}

/// Runs `trials` trials of `stage` under `work` (kept small: each trial's directory is removed
/// once judged). `kills_per_trial` SIGKILLs per trial, each after a seeded fraction in
/// `[0.02, 1.0)` of the reference run's time. The reference run goes to `work/clean`, which
/// the caller may use afterwards.
pub fn run_trials(
    stage: &Stage,
    work: &Path,
    trials: usize,
    kills_per_trial: usize,
    seed: u64,
) -> TrialsReport {
    let clean = work.join("clean");
    let (out, t_clean) = run_timed(&(stage.args)(&clean));
    assert!(
        out.status.success(),
        "the uninterrupted {} run failed ({}):\n{}",
        stage.name,
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let left = temporary_paths(&clean);
    assert!(
        left.is_empty(),
        "the uninterrupted {} run left temporary files: {left:?}",
        stage.name
    );
    let how = Completeness {
        reference: Some(clean.clone()),
        volatile: stage.volatile.clone(),
    };
    let mut rng = Seeded(seed);
    let mut rep = TrialsReport {
        stage: stage.name.to_string(),
        trials,
        clean: t_clean,
        ..TrialsReport::default()
    };
    for t in 0..trials {
        let dir: PathBuf = work.join(format!("trial-{t:02}"));
        let mut ok = true;
        for k in 0..kills_per_trial {
            let args = if k == 0 {
                (stage.args)(&dir)
            } else {
                (stage.rerun)(&dir)
            };
            let delay = t_clean.mul_f64(rng.fraction(0.02, 1.0));
            let Kill {
                had_finished,
                after,
            } = kill_after(&args, delay);
            rep.kills += 1;
            rep.kills_after_exit += usize::from(had_finished);
            let problems = incomplete_files(&dir, &how);
            if !problems.is_empty() {
                ok = false;
                rep.failures.push(format!(
                    "trial {t}, kill {k} after {:.3} s: {}",
                    after.as_secs_f64(),
                    problems.join("; ")
                ));
            }
        }
        let (out, _) = run_timed(&(stage.rerun)(&dir));
        if !out.status.success() {
            ok = false;
            rep.failures.push(format!(
                "trial {t}: the rerun failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        } else {
            let left = temporary_paths(&dir);
            if !left.is_empty() {
                ok = false;
                rep.failures.push(format!(
                    "trial {t}: temporary files left after the rerun: {left:?}"
                ));
            }
            match (stage.compare)(&dir, &clean) {
                Ok(()) => rep.identical += 1,
                Err(e) => rep
                    .failures
                    .push(format!("trial {t}: differs from the clean run: {e}")),
            }
        }
        rep.survived += usize::from(ok);
        if rep.failures.is_empty() {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    rep
}

/// A comparison of whole trees (`tree_digest`), leaving out the names `skip` says.
pub fn same_tree(dir: &Path, reference: &Path, skip: impl Fn(&str) -> bool) -> Result<(), String> {
    let a: Vec<_> = crate::tree_digest(dir)
        .into_iter()
        .filter(|(p, _)| !skip(p))
        .collect();
    let b: Vec<_> = crate::tree_digest(reference)
        .into_iter()
        .filter(|(p, _)| !skip(p))
        .collect();
    if a == b {
        return Ok(());
    }
    let only_a: Vec<_> = a.iter().filter(|x| !b.contains(x)).map(|x| &x.0).collect();
    let only_b: Vec<_> = b.iter().filter(|x| !a.contains(x)).map(|x| &x.0).collect();
    Err(format!(
        "files that differ or exist only here: {only_a:?}; only in the clean run or differing: {only_b:?}"
    ))
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// `wamdata curate` of the episode manifest `episodes` (rerun: the same command; the job
/// resumes from its `_job/` commits). Compared over the whole directory, `_job/` included.
pub fn curate_stage(episodes: &Path, threads: usize) -> Stage {
    let e = s(episodes);
    let args = move |out: &Path| {
        let mut a = strings(&["--quiet", "--threads", &threads.to_string(), "curate"]);
        a.extend(["--in".into(), e.clone(), "--out".into(), s(out)]);
        a
    };
    let rerun = args.clone();
    Stage {
        name: "curate",
        args: Box::new(args),
        rerun: Box::new(rerun),
        volatile: Vec::new(),
        compare: Box::new(|d: &Path, r: &Path| same_tree(d, r, |_| false)),
    }
}

/// `wamdata shard` of the plan `plan` (rerun: the same command; the writer starts over).
/// Compared over the whole directory.
pub fn shard_stage(plan: &Path, episodes: &Path, threads: usize) -> Stage {
    let (p, e) = (s(plan), s(episodes));
    let args = move |out: &Path| {
        let mut a = strings(&["--quiet", "--threads", &threads.to_string(), "shard"]);
        a.extend([
            "--plan".into(),
            p.clone(),
            "--episodes".into(),
            e.clone(),
            "--out".into(),
            s(out),
        ]);
        a
    };
    let rerun = args.clone();
    Stage {
        name: "shard",
        args: Box::new(args),
        rerun: Box::new(rerun),
        volatile: Vec::new(),
        compare: Box::new(|d: &Path, r: &Path| same_tree(d, r, |_| false)),
    }
}

/// The per-step numbers of `metrics.jsonl` that must repeat bit for bit (timings left out).
pub fn exact_metrics(run: &Path) -> Result<Vec<String>, String> {
    let p = run.join("metrics.jsonl");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    text.lines()
        .map(|l| {
            let v: serde_json::Value =
                serde_json::from_str(l).map_err(|e| format!("{}: {e}", p.display()))?;
            Ok([
                "step",
                "loss",
                "loss_video",
                "loss_action",
                "lr",
                "grad_norm",
                "position",
            ]
            .iter()
            .map(|k| v[k].to_string())
            .collect::<Vec<_>>()
            .join(" "))
        })
        .collect()
}

/// `wamdata train` on the shard set `shards` with the config file `config` for `max_steps`
/// steps (rerun: `--resume` once `latest.json` exists, as a user would; before the first
/// checkpoint the same fresh command). Compared: the loss sequence (every exact field of
/// `metrics.jsonl`) and every other file byte for byte (checkpoints, `latest.json`,
/// `config.toml`).
pub fn train_stage(shards: &Path, config: &Path, max_steps: u64) -> Stage {
    let (sh, cf) = (s(shards), s(config));
    let args = move |out: &Path| {
        let mut a = strings(&["--quiet", "train"]);
        a.extend([
            "--shards".into(),
            sh.clone(),
            "--out".into(),
            s(out),
            "--config".into(),
            cf.clone(),
            "--max-steps".into(),
            max_steps.to_string(),
        ]);
        a
    };
    let first = args.clone();
    let rerun = move |out: &Path| {
        let mut a = first(out);
        if out.join("latest.json").exists() {
            a.push("--resume".into());
        }
        a
    };
    Stage {
        name: "train",
        args: Box::new(args),
        rerun: Box::new(rerun),
        volatile: vec!["metrics.jsonl".into(), "latest.json".into()],
        compare: Box::new(|d: &Path, r: &Path| {
            let (a, b) = (exact_metrics(d)?, exact_metrics(r)?);
            if a != b {
                return Err(format!(
                    "the loss sequence differs:\n{}\nvs the clean run's\n{}",
                    a.join("\n"),
                    b.join("\n")
                ));
            }
            same_tree(d, r, |p| p == "metrics.jsonl")
        }),
    }
}

/// The tiny trainer config of the fault runs: a 1-layer model, a checkpoint every 2 steps,
/// the newest 2 kept (so pruning runs too).
pub const TRAIN_TOML: &str = r#"
batch_size = 2
checkpoint_every = 2
keep_checkpoints = 2
[model]
d_model = 32
n_layers = 1
n_heads = 4
mlp_ratio = 2
patch = [1, 4, 4]
[encoder]
channels = 4
[text]
dim = 16
[data]
holdout_fraction = 0.3
[optim]
lr = 1e-3
[inference]
steps = 4
"#;

/// How much of the sample the fault runs use (`None`: all of it).
#[derive(Debug, Clone, Copy, Default)]
pub struct Cut {
    /// Episodes per source kept in the episode table that curate reads (the first by id).
    pub episodes_per_source: Option<usize>,
    /// Planned episodes per source kept (those with clip windows, the first by id).
    pub plan_per_source: Option<usize>,
    /// Each kept plan segment shortened to at most this many clip windows (0 not allowed).
    pub windows_per_segment: Option<u64>,
}

/// The inputs of the fault runs, made from a sample: the episode manifest, the curated
/// manifest, a plan and its shard set.
pub struct Inputs {
    /// `ingest` output (cut per [`Cut::episodes_per_source`]).
    pub episodes: PathBuf,
    /// `curate` output.
    pub curated: PathBuf,
    /// `mix` output (cut per [`Cut`]).
    pub plan: PathBuf,
    /// `shard` output of the plan.
    pub shards: PathBuf,
}

/// Runs ingest (→ cut) → curate → mix (→ cut) → shard on the sample at `sample` into `dir`.
pub fn inputs(sample: &Path, dir: &Path, cut: Cut) -> Inputs {
    use wamdata_manifests::artifact::{ARTIFACT_FILE, ArtifactManifest};
    use wamdata_manifests::episode::{EPISODES_FILE, read_episodes, write_episodes};
    use wamdata_manifests::plan::{
        PLAN_FILE, PLAN_SUMMARY_FILE, PlanRecord, PlanSummary, read_plan, write_plan,
    };
    let p = |n: &str| dir.join(n);
    let (ingested, c, full, plan, sh) = (
        p("ingested"),
        p("curated"),
        p("plan_full"),
        p("plan"),
        p("shards"),
    );
    let cfg = sample.join("sources.toml");
    crate::wamdata_ok(&[
        "--quiet",
        "ingest",
        "--config",
        &s(&cfg),
        "--out",
        &s(&ingested),
    ]);
    let e = match cut.episodes_per_source {
        None => ingested,
        Some(k) => {
            // A copy of the manifest (signal tables are relative to it) with fewer rows.
            let e = p("episodes");
            crate::faults::copy_tree(&ingested, &e);
            let rows = read_episodes(
                bytes::Bytes::from(std::fs::read(e.join(EPISODES_FILE)).expect("episodes")),
                EPISODES_FILE,
            )
            .expect("an episode table");
            let mut keep: Vec<wamdata_manifests::episode::EpisodeRecord> = Vec::new();
            for r in rows {
                if keep.iter().filter(|x| x.source == r.source).count() < k {
                    keep.push(r);
                }
            }
            std::fs::write(
                e.join(EPISODES_FILE),
                write_episodes(&keep, EPISODES_FILE).expect("episode bytes"),
            )
            .expect("write episodes");
            // Its wamdata.json would list the whole table's digest.
            let _ = std::fs::remove_file(e.join(ARTIFACT_FILE));
            e
        }
    };
    crate::wamdata_ok(&["--quiet", "curate", "--in", &s(&e), "--out", &s(&c)]);
    crate::wamdata_ok(&["--quiet", "mix", "--in", &s(&c), "--out", &s(&full)]);
    let plan = if cut.plan_per_source.is_none() && cut.windows_per_segment.is_none() {
        full
    } else {
        let rows = read_plan(
            bytes::Bytes::from(std::fs::read(full.join(PLAN_FILE)).expect("plan.parquet")),
            PLAN_FILE,
        )
        .expect("a plan");
        let summary: PlanSummary = serde_json::from_slice(
            &std::fs::read(full.join(PLAN_SUMMARY_FILE)).expect("plan.json"),
        )
        .expect("a plan summary");
        let g = summary.geometry;
        let mut keep: Vec<PlanRecord> = Vec::new();
        for mut r in rows {
            let enough = cut
                .plan_per_source
                .is_some_and(|k| keep.iter().filter(|x| x.source == r.source).count() >= k);
            if r.windows() == 0 || enough {
                continue;
            }
            if let Some(w) = cut.windows_per_segment {
                for seg in &mut r.segments {
                    if seg.windows > w {
                        let mut len = 1;
                        while g.windows_in(len) < w {
                            len += 1;
                        }
                        seg.end = seg.start + len;
                        seg.windows = g.windows_in(len);
                    }
                }
            }
            keep.push(r);
        }
        std::fs::create_dir_all(&plan).expect("plan directory");
        let plan_bytes = write_plan(&keep, PLAN_FILE).expect("plan bytes");
        std::fs::write(plan.join(PLAN_FILE), &plan_bytes).expect("write plan");
        std::fs::copy(full.join(PLAN_SUMMARY_FILE), plan.join(PLAN_SUMMARY_FILE))
            .expect("copy plan.json");
        let mut m = ArtifactManifest::from_json_bytes(
            &std::fs::read(full.join(ARTIFACT_FILE)).expect("wamdata.json"),
            ARTIFACT_FILE,
        )
        .expect("a manifest");
        // the cut plan is another intact artifact: its manifest records the new table (a
        // stage refuses a file whose digest differs from the one recorded)
        for o in &mut m.outputs {
            if o.path == PLAN_FILE {
                *o = wamdata_manifests::artifact::OutputFile::of(PLAN_FILE, &plan_bytes)
                    .table(wamdata_manifests::plan::PLAN_TABLE, keep.len() as u64);
            }
        }
        std::fs::write(plan.join(ARTIFACT_FILE), m.to_json_bytes()).expect("write");
        plan
    };
    crate::wamdata_ok(&[
        "--quiet",
        "shard",
        "--plan",
        &s(&plan),
        "--episodes",
        &s(&e),
        "--out",
        &s(&sh),
    ]);
    Inputs {
        episodes: e,
        curated: c,
        plan,
        shards: sh,
    }
}

/// The outcome of one disk-full check ([`disk_full`]).
#[derive(Debug, Clone)]
pub struct DiskFull {
    /// `stage: scenario`.
    pub what: String,
    /// The per-file size limit, bytes.
    pub limit: u64,
    /// The exit code of the limited run (`None`: killed by a signal).
    pub code: Option<i32>,
    /// The last line of its stderr (the error).
    pub message: String,
    /// Problems found (empty: it failed cleanly, named the file, left the earlier output
    /// intact and no temporary or partial file).
    pub problems: Vec<String>,
}

impl DiskFull {
    /// One row of the disk-full table.
    pub fn row(&self) -> String {
        format!(
            "| {} | {} | {} | {} | {} |",
            self.what,
            self.limit,
            self.code.map_or("signal".into(), |c| c.to_string()),
            if self.problems.is_empty() {
                "yes".to_string()
            } else {
                format!("NO: {}", self.problems.join("; "))
            },
            self.message.replace('|', "\\|"),
        )
    }

    /// The table's header lines.
    pub fn header() -> String {
        "| stage: scenario | file limit, bytes | exit | clean failure, earlier output intact | message |\n\
         |---|---|---|---|---|"
            .to_string()
    }
}

/// The largest file below `dir` whose relative name satisfies `pick`, and its size.
pub fn largest_file(dir: &Path, pick: impl Fn(&str) -> bool) -> Option<(String, u64)> {
    crate::faults::walk(dir)
        .into_iter()
        .filter(|r| !r.ends_with('/') && pick(r))
        .filter_map(|r| {
            let n = std::fs::metadata(dir.join(&r)).ok()?.len();
            Some((r, n))
        })
        .max_by_key(|(_, n)| *n)
}

/// An extra check of an earlier output (`shard verify`, a checkpoint's digests).
pub type IntactCheck<'a> = &'a dyn Fn(&Path) -> Result<(), String>;

/// Runs `args` (which write into `out`) with every file limited to `limit` bytes and judges the
/// failure: a non-zero exit whose message names a file below `out` and says why; `out`'s files
/// under final names are complete — and, when `before` is given (`out` held a complete output
/// before the run), byte-identical to it apart from `volatile` names — and no temporary file
/// is left. `intact` is an extra check of the earlier output (`shard verify`, a checkpoint's
/// digests), run when given.
pub fn disk_full(
    what: &str,
    args: &[String],
    out: &Path,
    limit: u64,
    before: Option<&Path>,
    volatile: &[&str],
    intact: Option<IntactCheck<'_>>,
) -> DiskFull {
    let res = crate::faults::run_with_file_size_limit(args, limit);
    let err = String::from_utf8_lossy(&res.stderr).into_owned();
    let message = if res.status.success() {
        "succeeded: the output already held these bytes".to_string()
    } else {
        err.lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("")
            .trim()
            .to_string()
    };
    let mut problems = Vec::new();
    // A curate merge whose outputs already hold its bytes succeeds without writing
    // (`write_final`): allowed where `before` says the output was complete and stays unchanged.
    let ok_unchanged = res.status.success() && before.is_some();
    if res.status.success() && !ok_unchanged {
        problems.push("the run succeeded: the limit was not reached".into());
    }
    if res.status.code().is_none() {
        problems.push(format!("killed by a signal ({})", res.status));
    }
    let out_s = out.to_string_lossy();
    if !ok_unchanged && !err.contains(out_s.as_ref()) {
        problems.push(format!("the message does not name a file under {out_s}"));
    }
    if !ok_unchanged && !err.contains("File too large") && !err.contains("os error 27") {
        problems.push("the message does not say the file is too large (EFBIG)".into());
    }
    let how = Completeness {
        reference: None,
        volatile: volatile.iter().map(|v| v.to_string()).collect(),
    };
    problems.extend(incomplete_files(out, &how));
    if let Some(b) = before
        && let Err(e) = same_tree(out, b, |p| volatile.contains(&p))
    {
        problems.push(format!("the earlier output changed: {e}"));
    }
    let left = temporary_paths(out);
    if !left.is_empty() {
        problems.push(format!("temporary files left: {left:?}"));
    }
    if let Some(check) = intact
        && let Err(e) = check(out)
    {
        problems.push(format!("the earlier output does not verify: {e}"));
    }
    DiskFull {
        what: what.to_string(),
        limit,
        code: res.status.code(),
        message,
        problems,
    }
}

/// `wamdata shard verify DIR` passes.
pub fn shard_verifies(dir: &Path) -> Result<(), String> {
    let out = crate::wamdata(&["shard", "verify", &s(dir)]);
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

/// The checkpoint `latest.json` of the run `dir` names is complete: its files match the
/// digests in its `checkpoint.json`.
pub fn latest_checkpoint_verifies(dir: &Path) -> Result<(), String> {
    let latest: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("latest.json")).map_err(|e| format!("latest.json: {e}"))?,
    )
    .map_err(|e| format!("latest.json: {e}"))?;
    let ck = dir.join(
        latest["checkpoint"]
            .as_str()
            .ok_or("latest.json: no checkpoint")?,
    );
    let rec: serde_json::Value = serde_json::from_slice(
        &std::fs::read(ck.join("checkpoint.json")).map_err(|e| format!("checkpoint.json: {e}"))?,
    )
    .map_err(|e| format!("checkpoint.json: {e}"))?;
    for (f, k) in [
        ("model.safetensors", "model_blake3"),
        ("optimizer.safetensors", "optimizer_blake3"),
    ] {
        let b = std::fs::read(ck.join(f)).map_err(|e| format!("{f}: {e}"))?;
        if rec[k].as_str() != Some(blake3::hash(&b).to_hex().as_str()) {
            return Err(format!("{}: digest mismatch", ck.join(f).display()));
        }
    }
    Ok(())
}

/// The disk-full checks of shard, curate, mix and train (module docs of `docs/faults.md`): each
/// stage rerun over its complete output with a file limit below its largest file, and a fresh
/// run with such a limit; the train checks resume a 2-step run towards 4 steps with the limit
/// below the weights' size, then resume without the limit and compare with `reference_run` (an
/// uninterrupted 4-step run of `train_stage`'s command) when given.
pub fn disk_full_checks(
    inputs: &Inputs,
    work: &Path,
    train_cfg: &Path,
    reference_run: Option<&Path>,
) -> Vec<DiskFull> {
    let mut out = Vec::new();
    // shard: a complete set, rewritten by the same command with the largest shard too big
    let sh = shard_stage(&inputs.plan, &inputs.episodes, 2);
    let (_, big) = largest_file(&inputs.shards, |r| r.ends_with(".bin")).expect("a shard");
    let limit = big / 2;
    let dir = work.join("df-shard-over");
    crate::faults::copy_tree(&inputs.shards, &dir);
    let before = work.join("df-shard-before");
    crate::faults::copy_tree(&inputs.shards, &before);
    let verify: &dyn Fn(&Path) -> Result<(), String> = &shard_verifies;
    out.push(disk_full(
        "shard: rerun over a complete set",
        &(sh.args)(&dir),
        &dir,
        limit,
        Some(&before),
        &[],
        Some(verify),
    ));
    let fresh = work.join("df-shard-fresh");
    out.push(disk_full(
        "shard: fresh directory",
        &(sh.args)(&fresh),
        &fresh,
        limit,
        None,
        &[],
        None,
    ));

    // curate: a complete manifest, merged again with curated.parquet too big
    let cu = curate_stage(&inputs.episodes, 2);
    let (_, cbig) =
        largest_file(&inputs.curated, |r| r == "curated.parquet").expect("curated.parquet");
    let dir = work.join("df-curate-over");
    crate::faults::copy_tree(&inputs.curated, &dir);
    let before = work.join("df-curate-before");
    crate::faults::copy_tree(&inputs.curated, &before);
    out.push(disk_full(
        "curate: rerun over a complete manifest",
        &(cu.args)(&dir),
        &dir,
        cbig / 2,
        Some(&before),
        &[],
        None,
    ));
    let (_, mbig) = largest_file(&inputs.curated, |r| r.starts_with("metrics/")).expect("metrics");
    let fresh = work.join("df-curate-fresh");
    let mut r = disk_full(
        "curate: fresh job (a metrics table too big)",
        &(cu.args)(&fresh),
        &fresh,
        mbig / 2,
        None,
        &[],
        None,
    );
    // The job resumes once there is room, with the uninterrupted run's bytes.
    let (res, _) = run_timed(&(cu.rerun)(&fresh));
    if !res.status.success() {
        r.problems.push(format!(
            "the rerun without a limit failed: {}",
            String::from_utf8_lossy(&res.stderr).trim()
        ));
    } else if let Err(e) = same_tree(&fresh, &inputs.curated, |_| false) {
        r.problems.push(format!(
            "the rerun without a limit differs from the clean run: {e}"
        ));
    }
    out.push(r);

    // mix: a fresh plan, and a rerun over a complete one, with plan.parquet too big
    let mix_args = |d: &Path| -> Vec<String> {
        [
            "--quiet",
            "mix",
            "--in",
            s(&inputs.curated).as_str(),
            "--out",
            s(d).as_str(),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let clean = work.join("df-mix-clean");
    let (res, _) = run_timed(&mix_args(&clean));
    assert!(
        res.status.success(),
        "mix: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    let (_, pbig) = largest_file(&clean, |r| r == "plan.parquet").expect("plan.parquet");
    let dir = work.join("df-mix-over");
    crate::faults::copy_tree(&clean, &dir);
    out.push(disk_full(
        "mix: rerun over a complete plan",
        &mix_args(&dir),
        &dir,
        pbig / 2,
        Some(&clean),
        &[],
        None,
    ));
    let fresh = work.join("df-mix-fresh");
    out.push(disk_full(
        "mix: fresh directory",
        &mix_args(&fresh),
        &fresh,
        pbig / 2,
        None,
        &[],
        None,
    ));

    // train: a run with a checkpoint at step 2, resumed towards 4 with the weights too big
    let tr = train_stage(&inputs.shards, train_cfg, 4);
    let run = work.join("df-train");
    let two: Vec<String> = {
        let mut a = (tr.args)(&run);
        let i = a
            .iter()
            .position(|x| x == "--max-steps")
            .expect("--max-steps")
            + 1;
        a[i] = "2".into();
        a
    };
    let (res, _) = run_timed(&two);
    assert!(
        res.status.success(),
        "train 2 steps: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    let (_, wbig) =
        largest_file(&run, |r| r.ends_with("model.safetensors")).expect("model.safetensors");
    let before = work.join("df-train-before");
    crate::faults::copy_tree(&run, &before);
    let mut resume = (tr.args)(&run);
    resume.push("--resume".into());
    let ck: &dyn Fn(&Path) -> Result<(), String> = &latest_checkpoint_verifies;
    let mut r = disk_full(
        "train: resume, checkpoint weights too big",
        &resume,
        &run,
        wbig / 2,
        None,
        &["metrics.jsonl"],
        Some(ck),
    );
    // latest.json still names the step-2 checkpoint, unchanged
    for f in ["latest.json", "checkpoints/step-00000002/model.safetensors"] {
        if std::fs::read(run.join(f)).ok() != std::fs::read(before.join(f)).ok() {
            r.problems.push(format!("{f} changed"));
        }
    }
    let (res, _) = run_timed(&resume);
    if !res.status.success() {
        r.problems.push(format!(
            "the resume without a limit failed: {}",
            String::from_utf8_lossy(&res.stderr).trim()
        ));
    } else if let Some(reference) = reference_run {
        // The loss sequence and the final weights (the step-2 checkpoint.json records the
        // 2-step run's max_steps, so it legitimately differs).
        let last = |d: &Path| -> Option<Vec<u8>> {
            let l: serde_json::Value =
                serde_json::from_slice(&std::fs::read(d.join("latest.json")).ok()?).ok()?;
            let ck = d.join(l["checkpoint"].as_str()?);
            let mut b = std::fs::read(ck.join("model.safetensors")).ok()?;
            b.extend(std::fs::read(ck.join("optimizer.safetensors")).ok()?);
            Some(b)
        };
        if exact_metrics(&run) != exact_metrics(reference) {
            r.problems.push(
                "the resume without a limit gives another loss sequence than an uninterrupted run"
                    .into(),
            );
        }
        if last(&run).is_none() || last(&run) != last(reference) {
            r.problems.push(
                "the resume without a limit ends with other weights than an uninterrupted run"
                    .into(),
            );
        }
    }
    out.push(r);
    out
}
