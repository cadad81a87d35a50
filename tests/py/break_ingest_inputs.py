"""Plants one defect per file for the ingest bad-input test (tests/tests/e2e/ingest.rs).

Usage: break_ingest_inputs.py KIND PATH
  nan PARQUET        frame 5 of eef_sim_pose_action becomes NaN (pyarrow rewrite)
  backwards PARQUET  timestamps of frames 10 and 11 swapped
  drop_h5 H5 KEY     the dataset KEY is removed (h5py)
"""

import sys

import numpy as np


def rewrite(path, fn):
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    name, arr = fn(t)
    i = t.schema.get_field_index(name)
    t = t.set_column(i, t.schema.field(i), arr)
    pq.write_table(t, path)


def nan(path):
    import pyarrow as pa

    def fn(t):
        col = t.column("eef_sim_pose_action").combine_chunks()
        vals = np.array(col.values.to_numpy(zero_copy_only=False), dtype=np.float32).reshape(len(col), -1)
        vals[5, 1] = np.nan
        arr = pa.FixedSizeListArray.from_arrays(pa.array(vals.reshape(-1), pa.float32()), vals.shape[1])
        return "eef_sim_pose_action", arr

    rewrite(path, fn)


def backwards(path):
    import pyarrow as pa

    def fn(t):
        ts = t.column("timestamp").to_numpy().copy()
        ts[10], ts[11] = ts[11], ts[10]
        return "timestamp", pa.array(ts, t.schema.field("timestamp").type)

    rewrite(path, fn)


def drop_h5(path, key):
    import h5py

    with h5py.File(path, "a") as f:
        del f[key]


if __name__ == "__main__":
    kind = sys.argv[1]
    if kind == "nan":
        nan(sys.argv[2])
    elif kind == "backwards":
        backwards(sys.argv[2])
    elif kind == "drop_h5":
        drop_h5(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(f"unknown kind {kind}")
    print("ok")
