//! LeRobot v3.0 metadata written by pyarrow, read by the ingest readers.

use bytes::Bytes;
use wamdata_ingest::lerobot::meta::read_tasks_parquet;
use wamdata_manifests::Reason;
use wamdata_tests::run_python;

#[test]
fn tasks_parquet_with_a_task_column_or_a_pandas_index() {
    let dir = tempfile::tempdir().unwrap();
    run_python("write_tasks_parquet.py", &[dir.path().to_str().unwrap()]);
    let read = |name: &str| {
        let p = dir.path().join(name);
        read_tasks_parquet(
            Bytes::from(std::fs::read(&p).unwrap()),
            &p.display().to_string(),
        )
    };
    for name in ["task_column.parquet", "index_column.parquet"] {
        let tasks = read(name).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(tasks.len(), 2, "{name}");
        assert_eq!(tasks[&0], "pick up the cup");
        assert_eq!(tasks[&1], "open the drawer — slowly");
    }
    let e = read("no_text.parquet").unwrap_err();
    assert_eq!(e.reason, Reason::MissingField);
    assert!(
        e.to_string().contains("no_text.parquet") && e.to_string().contains("__index_level_0__"),
        "{e}"
    );
}
