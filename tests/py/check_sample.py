"""Opens every file of a `wamdata sample-data` directory with the real third-party readers.

    check_sample.py SAMPLE_DIR

Prints one JSON object:
  parquet:  {path: rows}                      (pyarrow.parquet.read_table)
  hdf5:     {path: number of datasets read}   (h5py, every dataset read in full)
  tfrecord: {path: {"records": n, "steps": [...]}}  (the `tfrecord` package's iterator; both CRCs checked
            with its masked_crc since the iterator does not check them;
            each record parsed as tf.train.Example; steps = frames per episode record)
  mp4:      {path: {"frames": n} | {"error": "..."}}  (ffprobe -count_frames; decode errors
            reported by `ffmpeg -v error -f null` as {"frames": n, "decode_errors": k})
  expected_frames: {path: n}  the frame count each mp4 must have, from ground_truth.json and
            the layouts (v3.0 files: the sum of their episodes' lengths from meta/episodes)
A reader that raises fails the script, naming the file.
"""
import glob
import json
import os
import subprocess
import sys

import h5py
import pyarrow.parquet as pq
from tfrecord import example_pb2
from tfrecord.reader import tfrecord_iterator

sys.path.insert(0, os.path.dirname(__file__))
from read_tfrecord import check_crcs  # noqa: E402


def records(path):
    with open(path, "rb") as f:
        data = f.read()
    pos = 0
    while pos < len(data):
        (length,) = __import__("struct").unpack("<Q", data[pos : pos + 8])
        yield data[pos + 12 : pos + 12 + length]
        pos += 16 + length


def main(root):
    out = {"parquet": {}, "hdf5": {}, "tfrecord": {}, "mp4": {}, "expected_frames": {}}
    rel = lambda p: os.path.relpath(p, root)
    for p in sorted(glob.glob(f"{root}/**/*.parquet", recursive=True)):
        try:
            out["parquet"][rel(p)] = pq.read_table(p).num_rows
        except Exception as e:
            raise SystemExit(f"pyarrow cannot read {p}: {e}")
    for p in sorted(glob.glob(f"{root}/**/*.hdf5", recursive=True) + glob.glob(f"{root}/**/*.h5", recursive=True)):
        n = 0
        try:
            with h5py.File(p, "r") as f:
                def visit(name, obj):
                    nonlocal n
                    if isinstance(obj, h5py.Dataset):
                        obj[()]
                        n += 1
                f.visititems(visit)
                dict(f.attrs)
        except Exception as e:
            raise SystemExit(f"h5py cannot read {p}: {e}")
        out["hdf5"][rel(p)] = n
    for p in sorted(glob.glob(f"{root}/**/*.tfrecord-*", recursive=True)):
        n = check_crcs(p)
        # the package's own iterator walks the same records
        iterated = sum(1 for _ in tfrecord_iterator(p))
        if iterated != n:
            raise SystemExit(f"{p}: tfrecord_iterator yields {iterated} records, the framing holds {n}")
        steps = []
        for payload in records(p):
            ex = example_pb2.Example()
            ex.ParseFromString(payload)
            steps.append(len(ex.features.feature["steps/is_first"].int64_list.value))
        out["tfrecord"][rel(p)] = {"records": n, "steps": steps}
    for p in sorted(glob.glob(f"{root}/**/*.mp4", recursive=True)):
        r = subprocess.run(
            ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
             "-show_entries", "stream=nb_read_frames", "-of", "json", p],
            capture_output=True, text=True)
        if r.returncode != 0:
            out["mp4"][rel(p)] = {"error": r.stderr.strip()[:200]}
            continue
        frames = int(json.loads(r.stdout)["streams"][0]["nb_read_frames"])
        d = subprocess.run(["ffmpeg", "-v", "error", "-i", p, "-f", "null", "-"], capture_output=True, text=True)
        entry = {"frames": frames}
        errors = [l for l in d.stderr.splitlines() if l.strip()]
        if errors:
            entry["decode_errors"] = len(errors)
        out["mp4"][rel(p)] = entry
    # expected frame counts
    truth = json.load(open(f"{root}/ground_truth.json"))
    by = {(e["source"], e["native_id"]): e for e in truth["episodes"]}
    for path in out["mp4"]:
        parts = path.split("/")
        if parts[0] == "egocentric":
            nid = "/".join(parts[1:])[: -len(".mp4")]
            out["expected_frames"][path] = by[("egocentric", nid)]["native_frames"]
        elif parts[0] == "agibot":
            out["expected_frames"][path] = by[("agibot", f"{parts[2]}/{parts[3]}")]["native_frames"]
        elif parts[0] in ("robocoin", "so101"):
            idx = int(parts[-1][len("episode_") : -len(".mp4")])
            out["expected_frames"][path] = by[(parts[0], f"{parts[1]}/episode_{idx:06d}")]["native_frames"]
    for info in sorted(glob.glob(f"{root}/interndata/*/meta/info.json")):
        ds = os.path.dirname(os.path.dirname(info))
        eps = pq.read_table(glob.glob(f"{ds}/meta/episodes/*/*.parquet")).to_pylist()
        for key in [k for k, v in json.load(open(info))["features"].items() if v["dtype"] == "video"]:
            sums = {}
            for e in eps:
                f = f"videos/{key}/chunk-{e[f'videos/{key}/chunk_index']:03d}/file-{e[f'videos/{key}/file_index']:03d}.mp4"
                sums[f] = sums.get(f, 0) + e["length"]
            for f, n in sums.items():
                out["expected_frames"][rel(os.path.join(ds, f))] = n
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1])
