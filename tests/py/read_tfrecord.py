"""Reads and writes TFRecord files of tf.train.Example with the `tfrecord` package.

Used by the e2e test `media_formats`:

    read_tfrecord.py read FILE    prints {"records": [...]} for every Example in FILE
    read_tfrecord.py write FILE   writes three Examples with tfrecord.TFRecordWriter and prints
                                  what it wrote, in the same JSON shape

The package's reader (`tfrecord.reader.tfrecord_iterator`, 1.14.6) does not check CRCs, so
`read` checks both CRCs of every record itself with the package's own helper
(`TFRecordWriter.masked_crc`) and fails on a mismatch. Each record is parsed with the package's
`example_pb2`, and also loaded through `tfrecord.reader.example_loader` (its numpy view), which
must agree. Bytes are printed as hex, floats as float32 values widened to float64.
"""
import json
import struct
import sys

import numpy as np
from tfrecord import example_pb2
from tfrecord.reader import example_loader, tfrecord_iterator
from tfrecord.writer import TFRecordWriter


def check_crcs(path):
    """Walks the framing; returns the number of records whose CRCs both match."""
    n = 0
    with open(path, "rb") as f:
        data = f.read()
    pos = 0
    while pos < len(data):
        length_bytes = data[pos : pos + 8]
        if len(length_bytes) != 8:
            raise SystemExit(f"{path}: truncated length at byte {pos}")
        if data[pos + 8 : pos + 12] != TFRecordWriter.masked_crc(length_bytes):
            raise SystemExit(f"{path}: bad length crc at byte {pos}")
        (length,) = struct.unpack("<Q", length_bytes)
        payload = data[pos + 12 : pos + 12 + length]
        if len(payload) != length:
            raise SystemExit(f"{path}: truncated payload at byte {pos}")
        if data[pos + 12 + length : pos + 16 + length] != TFRecordWriter.masked_crc(payload):
            raise SystemExit(f"{path}: bad payload crc at byte {pos}")
        pos += 16 + length
        n += 1
    return n


def feature_json(feature):
    kind = feature.WhichOneof("kind")
    if kind == "bytes_list":
        return {"bytes": [v.hex() for v in feature.bytes_list.value]}
    if kind == "float_list":
        return {"floats": [float(v) for v in feature.float_list.value]}
    if kind == "int64_list":
        return {"ints": [int(v) for v in feature.int64_list.value]}
    return {"empty": True}


def read(path):
    crc_checked = check_crcs(path)
    records = []
    for raw in tfrecord_iterator(path):
        ex = example_pb2.Example()
        ex.ParseFromString(bytes(raw))
        records.append({k: feature_json(v) for k, v in sorted(ex.features.feature.items())})
    # The package's numpy loader sees the same values.
    for loaded, rec in zip(example_loader(path, None), records):
        assert sorted(loaded) == sorted(rec), (sorted(loaded), sorted(rec))
        for key, value in rec.items():
            if "floats" in value:
                np.testing.assert_array_equal(loaded[key], np.array(value["floats"], np.float32))
            elif "ints" in value:
                np.testing.assert_array_equal(loaded[key], np.array(value["ints"], np.int64))
    print(json.dumps({"crc_checked": crc_checked, "records": records}, sort_keys=True))


def write(path):
    examples = [
        {
            "image": (b"\x00\x01jpeg\xff", "byte"),
            "action": ([0.5, -1.25, 3.0e-8], "float"),
            "frame_index": ([0, 1, -7, 2**62], "int"),
        },
        {
            "image": ([b"a", b"", b"ccc"], "byte"),
            "action": ([1.0], "float"),
            "frame_index": ([42], "int"),
        },
        {"only_ints": (list(range(100)), "int")},
    ]
    writer = TFRecordWriter(path)
    for ex in examples:
        writer.write(ex)
    writer.close()
    records = []
    for ex in examples:
        rec = {}
        for key, (value, dtype) in sorted(ex.items()):
            values = value if isinstance(value, list) else [value]
            if dtype == "byte":
                rec[key] = {"bytes": [v.hex() for v in values]}
            elif dtype == "float":
                rec[key] = {"floats": [float(np.float32(v)) for v in values]}
            else:
                rec[key] = {"ints": values}
        records.append(rec)
    print(json.dumps({"records": records}, sort_keys=True))


if __name__ == "__main__":
    mode, path = sys.argv[1], sys.argv[2]
    {"read": read, "write": write}[mode](path)
