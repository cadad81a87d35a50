//! `meta/episodes.jsonl` and `meta/tasks.jsonl` of the real fixtures, and broken lists.

use std::path::PathBuf;

use wamdata_ingest::lerobot::meta::{read_episodes_jsonl, read_tasks_jsonl};
use wamdata_manifests::Reason;

fn fixture(rel: &str) -> Vec<u8> {
    std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/third_party")
            .join(rel),
    )
    .unwrap()
}

#[test]
fn real_lists_read() {
    let eps = read_episodes_jsonl(
        &fixture("lerobot_v21_g1/meta/episodes.jsonl"),
        "episodes.jsonl",
    )
    .unwrap();
    assert_eq!(eps.len(), 100);
    assert_eq!((eps[0].episode_index, eps[0].length), (0, 479));
    assert_eq!(
        eps[0].tasks,
        vec!["Pick up the yellow bottle on the table."]
    );
    let tasks =
        read_tasks_jsonl(&fixture("lerobot_v21_g1/meta/tasks.jsonl"), "tasks.jsonl").unwrap();
    assert_eq!(tasks[&0], "Pick up the yellow bottle on the table.");
    let realman = read_episodes_jsonl(
        &fixture("robocoin/early_realman_example/meta/episodes.jsonl"),
        "e",
    )
    .unwrap();
    assert!(!realman.is_empty());
    assert!(
        read_tasks_jsonl(
            &fixture("robocoin/early_realman_example/meta/tasks.jsonl"),
            "t"
        )
        .is_ok()
    );
}

#[test]
fn broken_lists_name_the_line() {
    let e = read_episodes_jsonl(
        b"{\"episode_index\":0,\"length\":5}\n\nnot json\n",
        "meta/episodes.jsonl",
    )
    .unwrap_err();
    assert_eq!(e.reason, Reason::InvalidMetadata);
    assert!(
        e.to_string().starts_with("meta/episodes.jsonl: line 3:"),
        "{e}"
    );
    let e = read_episodes_jsonl(
        b"{\"episode_index\":0,\"length\":5}\n{\"episode_index\":0,\"length\":6}\n",
        "e",
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("line 2: episode_index 0 appears twice"),
        "{e}"
    );
    let e = read_episodes_jsonl(b"{\"episode_index\":-1,\"length\":5}\n", "e").unwrap_err();
    assert!(e.to_string().contains("'episode_index'"), "{e}");
    let e = read_tasks_jsonl(b"{\"task_index\":0}\n", "t").unwrap_err();
    assert!(e.to_string().contains("'task'"), "{e}");
    let e = read_tasks_jsonl(b"[1,2]\n", "t").unwrap_err();
    assert!(e.to_string().contains("not a JSON object"), "{e}");
}
