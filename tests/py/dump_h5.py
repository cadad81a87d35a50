"""Dumps an HDF5 file as h5py sees it, as JSON on stdout.

Used by the e2e test `h5_python`: what `wamdata_sample::h5::write_h5` writes must read in h5py
like a file h5py wrote itself (native dtypes, str attributes, (0,) datasets).

Output: {"datasets": {path: {...}}, "groups": [path, ...], "attrs": {object path: {name: {...}}}}
where a dataset entry has dtype, shape, size, sum, first (up to 8 flattened values), last,
compression, chunks; an attribute entry has the Python type name of the value, its numpy dtype
where it has one, the value as JSON, and for arrays the Python type names of the elements.
"""
import json
import sys

import h5py
import numpy as np


def plain(v):
    """A numpy or h5py value as JSON-friendly Python."""
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()] if v.dtype != object else [plain(x) for x in v]
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, bytes):
        return {"bytes": v.decode("utf-8", "replace")}
    return v


def attrs_of(obj):
    out = {}
    for name in obj.attrs:
        v = obj.attrs[name]
        entry = {"type": type(v).__name__, "value": plain(v)}
        if hasattr(v, "dtype"):
            entry["dtype"] = str(v.dtype)
        if isinstance(v, np.ndarray):
            entry["shape"] = list(v.shape)
            entry["element_types"] = sorted({type(x).__name__ for x in v.flat})
        out[name] = entry
    return out


def main():
    out = {"datasets": {}, "groups": [], "attrs": {}}
    with h5py.File(sys.argv[1], "r") as f:
        out["attrs"]["/"] = attrs_of(f)

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                data = obj[:] if obj.ndim else obj[()]
                arr = np.asarray(data)
                flat = arr.reshape(-1)
                out["datasets"][name] = {
                    "dtype": str(obj.dtype),
                    "shape": list(obj.shape),
                    "size": int(arr.size),
                    "read_type": type(data).__name__,
                    "sum": float(flat.astype(np.float64).sum()) if arr.size else 0.0,
                    "first": plain(flat[:8]),
                    "last": plain(flat[-1]) if arr.size else None,
                    "compression": obj.compression,
                    "chunks": list(obj.chunks) if obj.chunks else None,
                }
            else:
                out["groups"].append(name)
            if obj.attrs:
                out["attrs"][name] = attrs_of(obj)

        f.visititems(visit)
    print(json.dumps(out, sort_keys=True))


main()
