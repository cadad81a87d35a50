//! `wamdata mix` on a curated manifest written with the manifests API: outputs, determinism,
//! third-party readers, recipe errors.

use serde_json::Value;
use wamdata_manifests::EpisodeId;
use wamdata_manifests::curated::{CuratedRecord, write_curated};
use wamdata_manifests::episode::SourceType;
use wamdata_tests::{run_python, wamdata, wamdata_ok};

fn curated_dir() -> tempfile::TempDir {
    let mut rows = Vec::new();
    let sources = [
        ("egocentric", SourceType::Human, 30.0, 1, 300),
        ("robocoin", SourceType::Real, 30.0, 3, 120),
        ("droid", SourceType::Real, 10.0, 1, 80),
        ("interndata", SourceType::Sim, 30.0, 2, 400),
    ];
    for (source, t, fps, subs, n) in sources {
        for i in 0..n {
            let len = 200 + (i * 37) % 400;
            let sub = format!("{source}_{}", i % subs);
            let id = EpisodeId::derive(source, &format!("ep{i}")).unwrap();
            rows.push(CuratedRecord::kept_whole(
                id, source, &sub, &sub, t, fps, len,
            ));
        }
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("curated.parquet"),
        write_curated(&rows, "curated.parquet").unwrap(),
    )
    .unwrap();
    dir
}

#[test]
fn mix_writes_a_deterministic_plan_that_pyarrow_reads() {
    let input = curated_dir();
    let work = tempfile::tempdir().unwrap();
    let (a, b) = (work.path().join("a"), work.path().join("b"));
    let inp = input.path().to_str().unwrap();
    let text = wamdata_ok(&["mix", "--in", inp, "--out", a.to_str().unwrap()]);
    assert!(
        text.contains("sample %") && text.contains("egocentric") && text.contains("total"),
        "{text}"
    );
    let summary: Value = serde_json::from_str(&wamdata_ok(&[
        "mix",
        "--in",
        inp,
        "--out",
        b.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    for f in ["plan.parquet", "plan.json", "wamdata.json"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    let on_disk: Value =
        serde_json::from_slice(&std::fs::read(a.join("plan.json")).unwrap()).unwrap();
    assert_eq!(summary, on_disk);
    // Frame shares by type: 30 / 40 / 30.
    let share = |t: &str| -> f64 {
        on_disk["sources"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["source_type"] == t)
            .map(|s| s["frame_share_pct"].as_f64().unwrap())
            .sum()
    };
    assert!((share("human") - 30.0).abs() < 0.5, "{}", share("human"));
    assert!((share("real") - 40.0).abs() < 0.5, "{}", share("real"));

    let seen: Value =
        serde_json::from_str(&run_python("read_manifests.py", &[a.to_str().unwrap()])).unwrap();
    let t = &seen["plan.parquet"];
    assert_eq!(t["meta"]["wamdata.table"], "plan");
    assert_eq!(t["rows"], on_disk["sampled_episodes"]);
    assert_eq!(t["pyarrow_rows"], t["polars_rows"]);
    let windows: u64 = t["pyarrow_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["windows"].as_u64().unwrap())
        .sum();
    assert_eq!(windows, on_disk["sampled_windows"].as_u64().unwrap());

    // Another seed: another selection, same files otherwise well-formed.
    let c = work.path().join("c");
    wamdata_ok(&[
        "mix",
        "--in",
        inp,
        "--out",
        c.to_str().unwrap(),
        "--seed",
        "9",
        "--quiet",
    ]);
    assert_ne!(
        std::fs::read(a.join("plan.parquet")).unwrap(),
        std::fs::read(c.join("plan.parquet")).unwrap()
    );
}

#[test]
fn bad_recipes_and_inputs_are_clear_errors() {
    let input = curated_dir();
    let work = tempfile::tempdir().unwrap();
    let recipe = work.path().join("recipe.toml");
    let head = "name = \"x\"\nseed = 0\nshares = { human = 0.3, sim = 0.3, real = 0.4 }\n";
    // Runs `wamdata mix` with a recipe of `body`; returns its stderr after checking exit code 1.
    let fails_with = |body: &str| -> String {
        std::fs::write(&recipe, format!("{head}{body}")).unwrap();
        let out = wamdata(&[
            "mix",
            "--in",
            input.path().to_str().unwrap(),
            "--recipe",
            recipe.to_str().unwrap(),
            "--out",
            work.path().join("p").to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(1));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = fails_with("budget = { kind = \"max\" }\ncolour = 1\n");
    assert!(
        err.contains("recipe.toml") && err.contains("colour"),
        "{err}"
    );
    let err = fails_with("budget = { kind = \"frames\", value = 1e12 }\n");
    assert!(err.contains("infeasible recipe"), "{err}");

    let out = wamdata(&[
        "mix",
        "--in",
        work.path().to_str().unwrap(),
        "--out",
        work.path().join("p").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("curated.parquet") && err.contains("not found"),
        "{err}"
    );
}
