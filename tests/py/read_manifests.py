"""Reads every Parquet file of a directory with pyarrow and with polars; prints what each saw.

Used by the e2e test `python_readers`: every manifest table the Rust code writes must open in
both, with the same rows, and carry its wamdata identity metadata.
"""
import json
import pathlib
import sys

import polars as pl
import pyarrow.parquet as pq

out = {}
for path in sorted(pathlib.Path(sys.argv[1]).glob("*.parquet")):
    table = pq.read_table(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    frame = pl.read_parquet(path)
    out[path.name] = {
        "rows": table.num_rows,
        "columns": table.column_names,
        "types": {f.name: str(f.type) for f in table.schema},
        "meta": {k: v for k, v in meta.items() if k.startswith("wamdata.")},
        "pyarrow_rows": table.to_pylist(),
        "polars_rows": frame.to_dicts(),
        "polars_columns": frame.columns,
    }
print(json.dumps(out, sort_keys=True))
