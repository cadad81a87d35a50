"""The shard set as a PyTorch ``IterableDataset`` serving the project's epoch order.

``WindowDataset`` yields, for a given seed and epoch, the windows of the Rust ``EpochOrder``
(the order ``wamdata train`` trains in), split into torch.distributed ranks (the order's
contiguous rank slices) and, inside a rank, into ``DataLoader`` workers by batches: worker ``w``
of ``n`` decodes batches ``w, w + n, w + 2n, ...`` of the rank's slice, which is the order in
which a ``DataLoader`` collects them, so the loader yields the rank's slice in order. Every
window is served exactly once per epoch across ranks × workers. Decoding and prefetch run on
Rust threads with the GIL released. See docs/python.md.
"""

from __future__ import annotations

import os
import weakref
from typing import Any, Dict, Optional

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import IterableDataset, get_worker_info

from . import ShardSet, _Stream

__all__ = ["WindowDataset", "STATE_FORMAT"]

#: The ``format`` of a ``WindowDataset`` state dict.
STATE_FORMAT = "wamdata.torch.WindowDataset/1"

_TENSORS = ("frames", "actions", "action_mask", "state", "state_mask")


def _to_torch(d: Dict[str, Any]) -> Dict[str, Any]:
    d["action_mask"] = d["action_mask"].view(np.bool_)
    d["state_mask"] = d["state_mask"].view(np.bool_)
    for k in _TENSORS:
        d[k] = torch.from_numpy(d[k])  # shares the decoded buffer
    return d


class _Iter:
    """One pass over this process's part of the epoch; its own state for StatefulDataLoader."""

    def __init__(self, ds: "WindowDataset"):
        self._ds = ds
        self._stream: Optional[_Stream] = None
        self._plan = ds._plan()

    def __iter__(self):
        return self

    def __next__(self) -> Dict[str, Any]:
        if self._stream is None:
            p = self._plan
            self._stream = _Stream(
                self._ds._set_inner()._order_inner(),
                p["from"],
                p["end"],
                p["batch_size"],
                p["part"],
                p["n_parts"],
                p["yielded"],
                self._ds.threads,
                self._ds.prefetch,
                self._ds.normalize,
                self._ds.shuffle,
            )
        d = next(self._stream)
        self._plan["yielded"] = self._stream.yielded
        return _to_torch(d)

    def state_dict(self) -> Dict[str, Any]:
        return self._ds._state(self._plan)

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        self._ds.load_state_dict(state)
        self._stream = None
        self._plan = self._ds._plan()


class _Handle:
    """The opened set and its order in one process (re-opened after a fork or unpickling)."""

    def __init__(self, uri: str, seed: int, epoch: int):
        self.pid = os.getpid()
        self.set = ShardSet(uri)
        self.seed, self.epoch = seed, epoch
        self.order = self.set.order(seed, epoch)

    def _order_inner(self):
        return self.order._inner


class WindowDataset(IterableDataset):
    """The windows of a shard set in the epoch order of ``(seed, epoch)``.

    Each item is a dict: ``frames`` uint8 ``[T, H, W, 3]``, ``actions`` f32 ``[H, 80]``,
    ``action_mask`` bool ``[H, 80]``, ``state`` f32 ``[80]``, ``state_mask`` bool ``[80]``
    (torch tensors sharing the decoded buffers), ``language``, ``episode_id``, ``source``,
    ``sub_dataset``, ``embodiment``, ``window`` (the flat index), ``index`` (the position in the
    epoch order). With ``normalize`` (default) actions and state are normalised as the trainer
    does (q01 → −1, q99 → +1 per slot, clipped to ±5, invalid values 0).

    ``rank`` / ``world_size`` default to the torch.distributed process group (0 / 1 without
    one). ``remainder``: ``"uneven"`` (every window once; the first ``N mod R`` ranks read one
    more) or ``"drop_last"`` (equal slices, ``N mod R`` windows left out this epoch).
    ``batch_size`` should be the ``DataLoader``'s: workers split the rank's slice in batches of
    that size, so the loader yields the slice in order. ``shuffle=False`` reads positions as
    flat indices (storage order) instead of the epoch order. ``threads`` decoding threads and
    ``prefetch`` windows ahead per thread, in Rust, in each process.
    """

    def __init__(
        self,
        path_or_url,
        *,
        seed: int = 0,
        epoch: int = 0,
        rank: Optional[int] = None,
        world_size: Optional[int] = None,
        normalize: bool = True,
        shuffle: bool = True,
        batch_size: int = 1,
        remainder: str = "uneven",
        threads: int = 2,
        prefetch: int = 4,
    ):
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size {batch_size} is below 1")
        if remainder not in ("uneven", "drop_last"):
            raise ValueError(f"remainder '{remainder}' is not 'uneven' or 'drop_last'")
        self.uri = str(path_or_url)
        self.seed, self.epoch = int(seed), int(epoch)
        self._rank, self._world = rank, world_size
        self.normalize, self.shuffle = bool(normalize), bool(shuffle)
        self.batch_size, self.remainder = int(batch_size), remainder
        self.threads, self.prefetch = int(threads), int(prefetch)
        self._handle: Optional[_Handle] = None
        self._resume: Optional[Dict[str, Any]] = None
        self._iter = None  # weakref to the live _Iter
        s = self._set_inner().set
        self.set_digest, self.order_digest = s.set_digest, s.order_digest
        self.geometry = s.geometry
        self.n_windows = len(s)

    # -- process-local handles ---------------------------------------------------------------

    def _set_inner(self) -> _Handle:
        h = self._handle
        if h is None or h.pid != os.getpid() or h.epoch != self.epoch or h.seed != self.seed:
            h = self._handle = _Handle(self.uri, self.seed, self.epoch)
        return h

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_handle"] = None
        d["_iter"] = None
        return d

    @property
    def shard_set(self) -> ShardSet:
        return self._set_inner().set

    def rank_world(self):
        """``(rank, world_size)``: as given, else the process group's, else ``(0, 1)``."""
        rank, world = self._rank, self._world
        if rank is None or world is None:
            if dist.is_available() and dist.is_initialized():
                rank = dist.get_rank() if rank is None else rank
                world = dist.get_world_size() if world is None else world
            else:
                rank = 0 if rank is None else rank
                world = 1 if world is None else world
        return int(rank), int(world)

    @staticmethod
    def _worker():
        info = get_worker_info()
        return (0, 1) if info is None else (info.id, info.num_workers)

    def rank_range(self) -> range:
        """The positions of the epoch order this rank reads."""
        rank, world = self.rank_world()
        return self._set_inner().order.rank_range(rank, world, self.remainder)

    def __len__(self) -> int:
        """Windows this rank reads in the epoch."""
        return len(self.rank_range())

    def set_epoch(self, epoch: int) -> None:
        """Reads epoch ``epoch`` from its start next time (a pending resume is dropped)."""
        self.epoch = int(epoch)
        self._resume = None
        self._iter = None

    # -- iteration -----------------------------------------------------------------------------

    def _plan(self) -> Dict[str, Any]:
        rank, world = self.rank_world()
        part, n_parts = self._worker()
        r = self.rank_range()
        plan = {
            "from": r.start,
            "end": r.stop,
            "batch_size": self.batch_size,
            "part": part,
            "n_parts": n_parts,
            "yielded": 0,
        }
        s = self._resume
        if s is not None:
            if "part" in s and s.get("n_parts", 1) > 1:
                # a worker's own state (StatefulDataLoader): the same worker continues
                if (s["part"], s["n_parts"]) != (part, n_parts):
                    raise ValueError(
                        f"the state is of DataLoader worker {s['part']} of {s['n_parts']}, "
                        f"this is worker {part} of {n_parts}"
                    )
                plan["from"], plan["yielded"] = s["from"], s["yielded"]
            else:
                plan["from"] = s["next"]
        return plan

    def __iter__(self):
        it = _Iter(self)
        # a weak reference: the loader owns the iterator, and dropping it stops its threads
        self._iter = weakref.ref(it)
        return it

    def _live_iter(self) -> Optional[_Iter]:
        return None if self._iter is None else self._iter()

    # -- state -----------------------------------------------------------------------------------

    def _state(self, plan: Optional[Dict[str, Any]]) -> Dict[str, Any]:
        rank, world = self.rank_world()
        st = {
            "format": STATE_FORMAT,
            "set_digest": self.set_digest,
            "order_digest": self.order_digest,
            "geometry": self.geometry,
            "n_windows": self.n_windows,
            "seed": self.seed,
            "epoch": self.epoch,
            "rank": rank,
            "world_size": world,
            "remainder": self.remainder,
            "shuffle": self.shuffle,
            "batch_size": self.batch_size,
        }
        if plan is None:
            plan = self._plan()
        st.update(
            {k: plan[k] for k in ("from", "part", "n_parts", "yielded")},
        )
        if plan["n_parts"] == 1:
            st["next"] = plan["from"] + plan["yielded"]
        # the Rust resume record (seed, epoch, index, order digest) of where this part restarts
        pos = st.get("next", plan["from"])
        st["position"] = self._set_inner().order._inner.position(pos)
        return st

    def state_dict(self, last: Any = None) -> Dict[str, Any]:
        """Where this rank is in the epoch, to resume from with :meth:`load_state_dict`.

        Without ``last``: the progress of this process's iteration (what StatefulDataLoader
        records per worker, and exact with ``num_workers=0``). With a plain multi-worker
        ``DataLoader``, the main process never iterates the dataset: pass ``last``, the last
        batch (or window) the loop received, and the state is the position after it.
        """
        if last is None:
            it = self._live_iter()
            return self._state(it._plan if it is not None else None)
        idx = last["index"]
        nxt = int(torch.as_tensor(idx).max().item()) + 1
        st = self._state(None)
        st.update({"from": nxt, "part": 0, "n_parts": 1, "yielded": 0, "next": nxt})
        st["position"] = self._set_inner().order._inner.position(nxt)
        return st

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        """Continues from ``state`` (of :meth:`state_dict`). A state of another shard set or
        geometry, seed, rank split or batch size is refused (``ValueError``)."""
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a WindowDataset state (format {state.get('format')!r})")
        if state["set_digest"] != self.set_digest or state["order_digest"] != self.order_digest:
            raise ValueError(
                f"the state is of shard set {state['set_digest']} (order digest "
                f"{state['order_digest']}), this dataset reads shard set {self.set_digest} "
                f"(order digest {self.order_digest}) at {self.uri}: refusing to resume"
            )
        if state["geometry"] != self.geometry:
            raise ValueError(
                f"the state's clip geometry {state['geometry']} differs from this set's "
                f"{self.geometry} (shard set {state['set_digest']} vs {self.set_digest})"
            )
        rank, world = self.rank_world()
        for key, mine in (
            ("seed", self.seed),
            ("rank", rank),
            ("world_size", world),
            ("remainder", self.remainder),
            ("shuffle", self.shuffle),
            ("batch_size", self.batch_size),
        ):
            if state[key] != mine:
                raise ValueError(f"the state has {key} {state[key]!r}, this dataset {mine!r}")
        self.epoch = int(state["epoch"])
        # the position itself through the Rust order (set, seed, epoch, range)
        order = self._set_inner().order
        pos = state["from"] if state.get("n_parts", 1) > 1 else state["next"]
        if order._inner.check_position(state["position"]) != pos:
            raise ValueError(f"the state's position record does not name position {pos}")
        r = self.rank_range()
        if not (r.start <= pos <= r.stop):
            raise ValueError(f"position {pos} is outside this rank's slice {r.start}..{r.stop}")
        self._resume = dict(state)
        self._iter = None
