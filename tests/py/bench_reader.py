"""Benchmark of the wamdata Python package (not a timed test): prints side by side, in one run,

- the Rust reader's single-thread rate (WindowReader, one decoding thread, no Python),
- the decoder's own limit: decode-only frames/s (every stored frame, in stream order) divided by
  the frames a window decodes (T + the mean lead-in from its keyframe),
- windows/s through a torch DataLoader over WindowDataset with W workers (one Rust decoding
  thread each), against W × the Rust single-thread rate.

Usage: bench_reader.py SHARDS [--windows N] [--workers 1,2] [--batch B] [--repeat R]
"""

import argparse
import os
import resource
import time

import torch
from torch.utils.data import DataLoader

import wamdata
from wamdata.torch import WindowDataset


def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime + c.ru_utime + c.ru_stime


def loader_rate(shards, workers, batch, limit):
    ds = WindowDataset(shards, batch_size=batch, threads=1, prefetch=4)
    dl = DataLoader(ds, batch_size=batch, num_workers=workers, prefetch_factor=4)
    it = iter(dl)
    next(it)  # workers started, first batch decoded
    t0, n = time.perf_counter(), 0
    for b in it:
        n += len(b["window"])
        if n >= limit:
            break
    dt = time.perf_counter() - t0
    del it
    return n, dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("shards")
    ap.add_argument("--windows", type=int, default=240)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(1)
    s = wamdata.ShardSet(a.shards)
    g = s.geometry
    print(f"shard set {a.shards}: {len(s)} windows, T={g['frames']}, canvas {g['width']}x{g['height']}, "
          f"codec {s.index['frame_codec']}; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    rust = []
    for _ in range(a.repeat):
        n, dt = s._inner.bench_reader(min(a.windows, len(s)), 0)
        rust.append(n / dt)
    r1 = max(rust)
    frames, dt, lead = s._inner.bench_decode(4000)
    fps = frames / dt
    limit = fps / (g["frames"] + lead)
    print(f"rust reader, 1 thread:          {r1:7.1f} windows/s  (runs: {', '.join(f'{x:.1f}' for x in rust)})")
    print(f"decode only, 1 thread:          {fps:7.0f} frames/s ({frames} frames); mean lead-in {lead:.2f} frames")
    print(f"reader limit = fps / (T+lead):  {limit:7.1f} windows/s  reader / limit = {r1 / limit:.2f} (goal >= 0.8)")
    for w in [int(x) for x in a.workers.split(",")]:
        best = 0.0
        for _ in range(a.repeat):
            n, dt = loader_rate(a.shards, w, a.batch, a.windows)
            best = max(best, n / dt)
        print(f"DataLoader, {w} worker(s), batch {a.batch}: {best:7.1f} windows/s  "
              f"/ ({w} x rust 1-thread) = {best / (w * r1):.2f} (goal >= 0.9)")


if __name__ == "__main__":
    main()
