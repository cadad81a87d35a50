"""Checks a LeRobot dataset written by `wamdata_sample::lerobot` the way pyarrow (and so LeRobot
and HF `datasets`) sees it: column types against meta/info.json, the `huggingface` schema
metadata, the index columns, the v3.0 episodes and tasks tables and meta/stats.json, the v2.1
jsonl metadata. Fails (an AssertionError) on the first mismatch; prints a JSON summary (per data
file its rows, per episode its table and video bounds) for the Rust side to compare with what the
writer reported.

usage: check_sample_lerobot.py <dataset root>"""
import json
import pathlib
import sys

import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

root = pathlib.Path(sys.argv[1])
info = json.loads((root / "meta/info.json").read_text())
version = info["codebase_version"]
assert version in ("v2.1", "v3.0"), version
v30 = version == "v3.0"
fps = info["fps"]
features = info["features"]
video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
columns = [k for k, f in features.items() if f["dtype"] != "video"]
assert columns[-5:] == ["timestamp", "frame_index", "episode_index", "index", "task_index"], columns
ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "int32": pa.int32()}
HF_LIST = "List" if v30 else "Sequence"


def expected_type(f):
    t = ARROW[f["dtype"]]
    (w,) = f["shape"]
    return t if w == 1 else pa.list_(pa.field("element", t), w)


def hf_feature(f):
    v = {"dtype": f["dtype"], "_type": "Value"}
    (w,) = f["shape"]
    return v if w == 1 else {"feature": v, "length": w, "_type": HF_LIST}


summary = {"version": version, "files": {}, "episodes": []}
data_files = sorted((root / "data").rglob("*.parquet"))
assert data_files, "no data files"
for path in data_files:
    rel = path.relative_to(root).as_posix()
    assert not path.name.startswith("."), f"temporary file left: {rel}"
    pf = pq.ParquetFile(path)
    schema = pf.schema_arrow
    assert schema.names == columns, (rel, schema.names)
    for k in columns:
        assert schema.field(k).type == expected_type(features[k]), (rel, k, schema.field(k).type)
        assert schema.field(k).nullable, (rel, k)
    assert set(schema.metadata) == {b"huggingface"}, (rel, schema.metadata.keys())
    raw = pq.read_metadata(path).metadata
    assert raw[b"huggingface"] == schema.metadata[b"huggingface"], "plain key-value copy"
    hf = json.loads(schema.metadata[b"huggingface"])
    assert list(hf["info"]["features"]) == columns, rel
    for k in columns:
        assert hf["info"]["features"][k] == hf_feature(features[k]), (rel, k, hf["info"]["features"][k])
    assert pf.metadata.row_group(0).column(0).compression == "SNAPPY"
    t = pf.read()
    summary["files"][rel] = {"rows": t.num_rows, "row_groups": pf.num_row_groups}
    idx = t["index"].to_pylist()
    assert idx == list(range(idx[0], idx[0] + len(idx))), f"{rel}: index not contiguous"
    eps = t["episode_index"].to_pylist()
    fi = t["frame_index"].to_pylist()
    for r in range(len(eps)):
        first = r == 0 or eps[r] != eps[r - 1]
        assert fi[r] == (0 if first else fi[r - 1] + 1), (rel, r)
    if not v30:
        assert len(set(eps)) == 1, f"{rel}: one episode per v2.1 file"
    else:
        assert pf.num_row_groups == len(set(eps)), f"{rel}: one row group per episode"

# The whole data directory as one pyarrow dataset, as HF datasets loads it.
whole = pads.dataset(root / "data", format="parquet").to_table()
assert whole.num_rows == info["total_frames"], (whole.num_rows, info["total_frames"])
assert sorted(whole["index"].to_pylist()) == list(range(info["total_frames"]))


def rows_of(table, e):
    """(first index, last index + 1) of episode e in a frame table."""
    sel = [i for i, x in zip(table["index"].to_pylist(), table["episode_index"].to_pylist()) if x == e]
    return (min(sel), max(sel) + 1)


if v30:
    for k in ("total_chunks", "total_videos"):
        assert k not in info, k
    for k in columns:
        assert features[k]["fps"] == fps, k
    ep_path = root / "meta/episodes/chunk-000/file-000.parquet"
    ept = pq.read_table(ep_path)
    want = ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
            "dataset_from_index", "dataset_to_index"]
    for v in video_keys:
        want += [f"videos/{v}/{s}" for s in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
    stat_names = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
    want += [f"stats/{k}/{s}" for k in features for s in stat_names]
    want += ["meta/episodes/chunk_index", "meta/episodes/file_index"]
    assert ept.column_names == want, ept.column_names
    s = ept.schema
    assert s.field("tasks").type == pa.list_(pa.field("element", pa.string())), s.field("tasks").type
    for k in want:
        if k.endswith("_timestamp"):
            assert s.field(k).type == pa.float64(), k
        elif k == "tasks" or k.startswith("stats/"):
            pass
        else:
            assert s.field(k).type == pa.int64(), (k, s.field(k).type)
    for k in features:
        img = features[k]["dtype"] == "video"
        for st in stat_names:
            t = s.field(f"stats/{k}/{st}").type
            leaf = t
            depth = 0
            while pa.types.is_list(leaf):
                leaf = leaf.value_type
                depth += 1
            if st == "count":
                assert (depth, leaf) == (1, pa.int64()), (k, st, t)
            elif st in ("min", "max") and features[k]["dtype"] in ("int64", "int32"):
                assert (depth, leaf) == (1, pa.int64()), (k, st, t)
            else:
                assert (depth, leaf) == (3 if img else 1, pa.float64()), (k, st, t)
    hf = json.loads(ept.schema.metadata[b"huggingface"])
    assert list(hf["info"]["features"]) == want
    eps = ept.to_pylist()
    assert [e["episode_index"] for e in eps] == list(range(info["total_episodes"]))
    for e in eps:
        path = root / info["data_path"].format(chunk_index=e["data/chunk_index"], file_index=e["data/file_index"])
        t = pq.read_table(path, columns=["index", "episode_index"])
        assert rows_of(t, e["episode_index"]) == (e["dataset_from_index"], e["dataset_to_index"])
        assert e["length"] == e["dataset_to_index"] - e["dataset_from_index"]
        assert e[f"stats/index/count"] == [e["length"]]
        assert e[f"stats/index/min"] == [e["dataset_from_index"]]
        assert e[f"stats/index/max"] == [e["dataset_to_index"] - 1]
        for v in video_keys:
            vp = root / info["video_path"].format(
                video_key=v, chunk_index=e[f"videos/{v}/chunk_index"], file_index=e[f"videos/{v}/file_index"])
            assert vp.exists(), vp
            mn = e[f"stats/{v}/min"]
            assert len(mn) == 3 and all(len(c) == 1 and len(c[0]) == 1 for c in mn), mn
        summary["episodes"].append({
            "episode_index": e["episode_index"],
            "length": e["length"],
            "tasks": e["tasks"],
            "rows": [e["dataset_from_index"], e["dataset_to_index"]],
            "data": [e["data/chunk_index"], e["data/file_index"]],
            "videos": {v: [e[f"videos/{v}/chunk_index"], e[f"videos/{v}/file_index"],
                           e[f"videos/{v}/from_timestamp"], e[f"videos/{v}/to_timestamp"]] for v in video_keys},
        })
    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.column_names == ["task_index", "__index_level_0__"], tasks.column_names
    assert tasks.schema.field("task_index").type == pa.int64()
    assert tasks.schema.field("__index_level_0__").type == pa.string()
    pandas = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas["index_columns"] == ["__index_level_0__"], pandas
    assert [c["field_name"] for c in pandas["columns"]] == ["task_index", "__index_level_0__"]
    assert tasks["task_index"].to_pylist() == list(range(info["total_tasks"]))
    summary["tasks"] = tasks["__index_level_0__"].to_pylist()
    stats = json.loads((root / "meta/stats.json").read_text())
    assert list(stats) == list(features), list(stats)
    for k, st in stats.items():
        assert list(st) == stat_names, (k, list(st))
    assert stats["index"]["count"] == [info["total_frames"]]
    assert stats["index"]["min"] == [0] and stats["index"]["max"] == [info["total_frames"] - 1]
else:
    assert info["total_chunks"] == -(-info["total_episodes"] // info["chunks_size"])
    assert info["total_videos"] == info["total_episodes"] * len(video_keys)
    lines = lambda name: [json.loads(l) for l in (root / "meta" / name).read_text().splitlines()]
    tasks = lines("tasks.jsonl")
    assert [t["task_index"] for t in tasks] == list(range(info["total_tasks"]))
    summary["tasks"] = [t["task"] for t in tasks]
    stats = lines("episodes_stats.jsonl")
    eps = lines("episodes.jsonl")
    assert len(eps) == len(stats) == info["total_episodes"]
    start = 0
    for e, st in zip(eps, stats):
        i = e["episode_index"]
        assert st["episode_index"] == i
        assert list(st["stats"]) == list(features), list(st["stats"])
        for k, s in st["stats"].items():
            assert list(s) == ["min", "max", "mean", "std", "count"], (k, list(s))
        chunk = i // info["chunks_size"]
        path = root / info["data_path"].format(episode_chunk=chunk, episode_index=i)
        t = pq.read_table(path)
        assert t.num_rows == e["length"] == st["stats"]["index"]["count"][0]
        assert rows_of(t, i) == (start, start + e["length"])
        assert st["stats"]["index"]["min"] == [start]
        for k in columns[:-5]:
            vals = t[k].to_pylist()
            flat = [x for row in vals for x in (row if isinstance(row, list) else [row])]
            w = features[k]["shape"][0]
            comp0 = flat[0::w]
            assert abs(st["stats"][k]["min"][0] - min(comp0)) < 1e-6, k
            assert abs(st["stats"][k]["max"][0] - max(comp0)) < 1e-6, k
        videos = {}
        for v in video_keys:
            vp = root / info["video_path"].format(episode_chunk=chunk, video_key=v, episode_index=i)
            assert vp.exists(), vp
            videos[v] = vp.relative_to(root).as_posix()
        summary["episodes"].append({
            "episode_index": i, "length": e["length"], "tasks": e["tasks"],
            "rows": [start, start + e["length"]],
            "data": path.relative_to(root).as_posix(), "videos": videos,
        })
        start += e["length"]

print(json.dumps(summary))
