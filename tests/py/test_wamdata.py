"""The wamdata Python package against the Rust reader (pytest; driven by the e2e test
tests/tests/e2e/python_torch.rs, which writes the Rust side's windows and orders).

Environment: WAMDATA_SHARDS (the shard set), WAMDATA_RUST_DUMP (the Rust reader's windows, one
directory per flat index, and order_seed3.json), WAMDATA_TMP (scratch).
"""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader
from torchdata.stateful_dataloader import StatefulDataLoader

import wamdata
from wamdata.torch import WindowDataset

SHARDS = os.environ["WAMDATA_SHARDS"]
DUMP = Path(os.environ["WAMDATA_RUST_DUMP"])
TMP = Path(os.environ["WAMDATA_TMP"])


@pytest.fixture(scope="module")
def s():
    return wamdata.ShardSet(SHARDS)


def index_json():
    return json.loads((Path(SHARDS) / "index.json").read_text())


def test_a_window_equals_the_rust_readers_bit_for_bit(s):
    dirs = [d for d in DUMP.iterdir() if d.is_dir()]
    assert len(dirs) >= 10
    for d in dirs:
        k = int(d.name)
        w = s.window(k)
        meta = json.loads((d / "meta.json").read_text())
        assert w["window"] == k
        assert w["frames"].dtype == np.uint8 and list(w["frames"].shape) == meta["shape"]
        assert w["frames"].tobytes() == (d / "frames").read_bytes()
        assert w["actions"].dtype == np.float32 and w["actions"].shape == (32, 80)
        assert w["actions"].astype("<f4").tobytes() == (d / "actions").read_bytes()
        assert w["action_mask"].dtype == np.bool_ and w["action_mask"].shape == (32, 80)
        assert w["action_mask"].view(np.uint8).tobytes() == (d / "action_mask").read_bytes()
        assert w["state"].dtype == np.float32 and w["state"].shape == (80,)
        assert w["state"].astype("<f4").tobytes() == (d / "state").read_bytes()
        assert w["state_mask"].view(np.uint8).tobytes() == (d / "state_mask").read_bytes()
        for key in ("language", "episode_id", "source", "sub_dataset", "embodiment"):
            assert w[key] == meta[key], key


def test_arrays_own_the_decoded_buffers_without_a_copy(s):
    w = s.window(0)
    # the frames array is a view of the buffer the Rust reader decoded into (no copy made)
    assert not w["frames"].flags["OWNDATA"] and w["frames"].base is not None
    assert w["frames"].flags["C_CONTIGUOUS"]
    assert np.shares_memory(w["action_mask"], w["action_mask"].view(np.uint8))


def test_the_set_and_its_index(s):
    idx = index_json()
    assert len(s) == idx["n_windows"] == sum(sh["n_windows"] for sh in idx["shards"])
    assert s.set_digest == idx["set_digest"]
    assert s.order_digest == idx["order"]["set_digest"]
    g = s.geometry
    assert (g["frames"], g["action_horizon"], g["height"], g["width"]) == (33, 32, 320, 384)
    assert set(s.stats) == {(d["source"], d["sub_dataset"]) for d in idx["stats"]}
    with pytest.raises(wamdata.ShardError, match="out of range"):
        s.window(len(s))
    assert s.window(-1)["window"] == len(s) - 1


def ids(loader):
    return [int(k) for b in loader for k in b["window"]]


def test_the_epoch_order_is_the_rust_order(s):
    orders = json.loads((DUMP / "order_seed3.json").read_text())
    for epoch in (0, 1):
        assert s.order(3, epoch).windows().tolist() == orders[str(epoch)]
    assert orders["0"] != orders["1"] and sorted(orders["0"]) == list(range(len(s)))
    # WindowDataset, single process: the same windows in the same order
    ds = WindowDataset(SHARDS, seed=3, epoch=1, normalize=False)
    assert [int(x["window"]) for x in ds] == orders["1"]


def test_a_dataloader_with_workers_yields_the_order(s):
    want = s.order(0, 0).windows().tolist()
    ds = WindowDataset(SHARDS, batch_size=4, normalize=False)
    assert ids(DataLoader(ds, batch_size=4, num_workers=2)) == want
    # another split: 3 ranks, the middle one, batches of 5, 2 workers
    ds = WindowDataset(SHARDS, rank=1, world_size=3, batch_size=5, normalize=False)
    r = ds.rank_range()
    assert ids(DataLoader(ds, batch_size=5, num_workers=2)) == want[r.start : r.stop]


def test_ranks_and_workers_cover_the_epoch_exactly_once(s):
    seen = []
    for rank in range(3):
        ds = WindowDataset(SHARDS, rank=rank, world_size=3, batch_size=4, normalize=False)
        r = ds.rank_range()
        got = ids(DataLoader(ds, batch_size=4, num_workers=2))
        assert got == s.order(0, 0).windows(r.start, r.stop).tolist()
        seen += got
    assert sorted(seen) == list(range(len(s)))


def test_normalisation_is_the_trainers(s):
    w = s.window(3)
    ds = (w["source"], w["sub_dataset"])
    stats = {x["slot"]: x for x in s.stats[ds]["action"]}
    a, m = w["actions"].astype(np.float64), w["action_mask"]
    want = np.zeros_like(a)
    for i in range(a.shape[0]):
        for slot in range(80):
            if m[i, slot] and slot in stats:
                st = stats[slot]
                c, k = 0.5 * (st["q01"] + st["q99"]), max(0.5 * (st["q99"] - st["q01"]), 1e-2)
                want[i, slot] = np.clip((a[i, slot] - c) / k, -5, 5)
    got = s.normalize(w["actions"], ds, mask=m)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    # the normalised window (what WindowDataset serves) is the same function
    np.testing.assert_array_equal(s.window(3, normalize=True)["actions"], got)
    back = s.denormalize(got, "/".join(ds), mask=m)
    inside = m & (np.abs(want) < 5)
    np.testing.assert_allclose(back[inside], a[inside], rtol=1e-5, atol=1e-5)
    st = s.normalize(w["state"], ds, kind="state", mask=w["state_mask"])
    assert st.shape == (80,) and np.all(st[~w["state_mask"]] == 0)


def test_to_native_goes_through_the_index_maps(s):
    idx = index_json()
    assert idx.get("index_maps"), "the tiny set records its index maps"
    for k in (0, len(s) - 1):
        w = s.window(k)
        nat = s.to_native(w["actions"], (w["source"], w["sub_dataset"]), mask=w["action_mask"])
        assert nat["index_map"] and nat["fields"]
        for arr in nat["fields"].values():
            assert arr.shape[0] == 32


# Resume tests read one rank of three (108 windows) to keep the decoding short; the
# uninterrupted run is the Rust order's slice (the loader yields it, tested above).
SPLIT = dict(rank=2, world_size=3)


def rank_order(s, seed, epoch):
    r = WindowDataset(SHARDS, seed=seed, epoch=epoch, **SPLIT).rank_range()
    return s.order(seed, epoch).windows(r.start, r.stop).tolist()


@pytest.mark.parametrize("workers", [0, 2])
def test_resume_from_a_state_dict_equals_the_uninterrupted_run(s, workers):
    kw = dict(seed=5, epoch=2, batch_size=4, normalize=False, **SPLIT)
    full = rank_order(s, 5, 2)
    ds = WindowDataset(SHARDS, **kw)
    it = iter(DataLoader(ds, batch_size=4, num_workers=workers))
    head = [next(it) for _ in range(7)]
    state = ds.state_dict(last=head[-1])
    if workers == 0:
        # single process: the dataset knows its own progress
        assert ds.state_dict()["next"] == state["next"]
    del it
    state = json.loads(json.dumps(state))  # a state survives JSON
    ds2 = WindowDataset(SHARDS, **kw)
    ds2.load_state_dict(state)
    rest = ids(DataLoader(ds2, batch_size=4, num_workers=workers))
    assert [int(x) for b in head for x in b["window"]] + rest == full


@pytest.mark.parametrize("workers", [0, 2])
def test_resume_through_stateful_dataloader(s, workers):
    kw = dict(seed=1, epoch=0, batch_size=3, **SPLIT)
    full = rank_order(s, 1, 0)
    dl = StatefulDataLoader(WindowDataset(SHARDS, **kw), batch_size=3, num_workers=workers)
    it = iter(dl)
    head = [next(it) for _ in range(9)]
    sd = dl.state_dict()
    del it, dl
    dl2 = StatefulDataLoader(WindowDataset(SHARDS, **kw), batch_size=3, num_workers=workers)
    dl2.load_state_dict(sd)
    rest = ids(dl2)
    assert [int(x) for b in head for x in b["window"]] + rest == full


def test_a_state_of_another_set_or_geometry_is_refused(s):
    ds = WindowDataset(SHARDS, batch_size=2)
    it = iter(DataLoader(ds, batch_size=2))
    state = ds.state_dict(last=next(it))
    other = dict(state, set_digest="ab" * 32)
    with pytest.raises(ValueError) as e:
        WindowDataset(SHARDS, batch_size=2).load_state_dict(other)
    assert "ab" * 32 in str(e.value) and s.set_digest in str(e.value)
    g = dict(state["geometry"], frames=17)
    with pytest.raises(ValueError, match="geometry") as e:
        WindowDataset(SHARDS, batch_size=2).load_state_dict(dict(state, geometry=g))
    assert s.set_digest in str(e.value)
    with pytest.raises(ValueError, match="seed"):
        WindowDataset(SHARDS, seed=9, batch_size=2).load_state_dict(state)
    with pytest.raises(ValueError, match="world_size"):
        WindowDataset(SHARDS, rank=0, world_size=2, batch_size=2).load_state_dict(state)


def _damaged_copy(name):
    dst = TMP / name
    shutil.copytree(SHARDS, dst)
    return dst


def test_a_damaged_shard_raises_a_shard_error_naming_it(s):
    idx = index_json()
    shard = idx["shards"][1]["file"]
    first1 = idx["shards"][0]["n_windows"]
    # truncated
    d = _damaged_copy("truncated")
    p = d / shard
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    t = wamdata.ShardSet(d)
    with pytest.raises(wamdata.ShardError, match=shard.replace("/", ".")) as e:
        t.window(first1)
    assert str(p) in str(e.value)
    t.window(0)  # the other shards still read
    # through a DataLoader worker: the same exception type, naming the shard
    dl = DataLoader(WindowDataset(d, shuffle=False, normalize=False), batch_size=1, num_workers=1)
    with pytest.raises(wamdata.ShardError, match="shard-00001"):
        for _ in dl:
            pass
    # missing
    d = _damaged_copy("missing")
    (d / shard).unlink()
    with pytest.raises(wamdata.ShardError) as e:
        wamdata.ShardSet(d).window(first1)
    assert str(d / shard) in str(e.value)
    # a damaged index.parquet: the set does not open
    d = _damaged_copy("parquet")
    q = d / "index.parquet"
    b = bytearray(q.read_bytes())
    b[len(b) // 2] ^= 0xFF
    q.write_bytes(bytes(b))
    with pytest.raises(wamdata.ShardError, match="index.parquet"):
        wamdata.ShardSet(d)
    with pytest.raises(wamdata.ShardError, match="index.json"):
        wamdata.ShardSet(TMP / "no-such-set")


def test_a_rust_panic_is_a_shard_error_not_a_crash():
    with pytest.raises(wamdata.ShardError, match="panic"):
        wamdata._wamdata._panic_for_test()


def test_set_epoch_changes_the_order(s):
    ds = WindowDataset(SHARDS, normalize=False, batch_size=8, rank=0, world_size=4)
    e0 = ids(DataLoader(ds, batch_size=8))
    ds.set_epoch(1)
    e1 = ids(DataLoader(ds, batch_size=8))
    assert e0 == s.order(0, 0).windows(0, 81).tolist()
    assert e1 == s.order(0, 1).windows(0, 81).tolist()


def test_items_are_torch_tensors_and_normalised(s):
    x = next(iter(WindowDataset(SHARDS)))
    assert x["frames"].dtype == torch.uint8 and tuple(x["frames"].shape) == (33, 320, 384, 3)
    assert x["action_mask"].dtype == torch.bool and x["actions"].dtype == torch.float32
    assert x["normalized"] and float(x["actions"].abs().max()) <= 5.0
    assert x["index"] == 0 and x["window"] == s.order(0, 0).windows(0, 1)[0]
