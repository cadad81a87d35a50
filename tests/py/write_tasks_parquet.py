"""Writes LeRobot v3.0 `meta/tasks.parquet` files the two ways seen in the wild (FORMATS.md §1):
the task string as a `task` column, and as the pandas index column `__index_level_0__`
(with pandas metadata, as `DataFrame.to_parquet` writes it)."""
import json
import pathlib
import sys

import pyarrow as pa
import pyarrow.parquet as pq

out = pathlib.Path(sys.argv[1])
tasks = ["pick up the cup", "open the drawer — slowly"]
pq.write_table(pa.table({"task_index": pa.array([0, 1], pa.int64()), "task": tasks}), out / "task_column.parquet")
pandas_meta = {
    "index_columns": ["__index_level_0__"],
    "column_indexes": [],
    "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
    ],
    "creator": {"library": "pyarrow", "version": pa.__version__},
    "pandas_version": "2.2.0",
}
table = pa.table({"task_index": pa.array([0, 1], pa.int64()), "__index_level_0__": tasks})
table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
pq.write_table(table, out / "index_column.parquet")
pq.write_table(pa.table({"task_index": pa.array([0], pa.int64())}), out / "no_text.parquet")
