"""wamdata shard sets in Python.

``ShardSet(path_or_url)`` opens a shard set written by ``wamdata shard`` and reads its clip
windows as NumPy arrays; ``wamdata.torch.WindowDataset`` serves the project's epoch order to
PyTorch. Everything is the Rust code of the ``wamdata`` workspace (the ``wamdata._wamdata``
extension): the reader, the epoch order and the trainer's normalisation; nothing is
re-implemented here. See docs/python.md.
"""

from __future__ import annotations

import json
from typing import Any, Dict, Iterable, Optional, Tuple, Union

import numpy as np

from ._wamdata import ACTION_DIM, ShardError, _Order, _ShardSet, _Stream

__all__ = ["ACTION_DIM", "ShardError", "ShardSet", "Order"]

Dataset = Union[str, Tuple[str, str]]


def _dataset(dataset: Dataset) -> Tuple[str, str]:
    """``"source/sub_dataset"`` or ``(source, sub_dataset)`` as a pair."""
    if isinstance(dataset, str):
        source, sep, sub = dataset.partition("/")
        if not sep:
            raise ValueError(f"dataset '{dataset}' is not 'source/sub_dataset'")
        return source, sub
    source, sub = dataset
    return str(source), str(sub)


def _as_bool(d: Dict[str, Any]) -> Dict[str, Any]:
    # The extension hands masks over as uint8 0/1 arrays; a bool view shares their memory.
    d["action_mask"] = d["action_mask"].view(np.bool_)
    d["state_mask"] = d["state_mask"].view(np.bool_)
    return d


class Order:
    """The epoch order of ``(seed, epoch)`` over a shard set (``EpochOrder`` in Rust)."""

    def __init__(self, inner: _Order, seed: int, epoch: int):
        self._inner = inner
        self.seed = seed
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self._inner)

    @property
    def set_digest(self) -> str:
        """The order's digest of the set (what a resume position carries)."""
        return self._inner.set_digest()

    def rank_range(self, rank: int, world_size: int, remainder: str = "uneven") -> range:
        """The positions rank ``rank`` of ``world_size`` reads (a contiguous slice)."""
        a, b = self._inner.rank_range(rank, world_size, remainder)
        return range(a, b)

    def windows(self, start: int = 0, end: Optional[int] = None) -> np.ndarray:
        """The flat window indices at positions ``start..end`` (uint64)."""
        return self._inner.flat_ids(start, len(self) if end is None else end)


class ShardSet:
    """An opened shard set: ``len(s)`` windows, ``s.window(k)`` the window at flat index ``k``.

    Windows are numbered shard by shard in ``index.json`` order (flat index = the shard's first
    window + the window's index in its shard). ``ShardError`` is raised, naming the file, for a
    missing or damaged set.
    """

    def __init__(self, path_or_url: Union[str, "os.PathLike[str]"]):
        self.uri = str(path_or_url)
        self._inner = _ShardSet(self.uri)
        self._index = json.loads(self._inner.index_json())

    def __len__(self) -> int:
        return len(self._inner)

    def __repr__(self) -> str:
        return f"ShardSet({self.uri!r}, windows={len(self)}, set_digest={self.set_digest[:12]}...)"

    def window(self, k: int, *, normalize: bool = False) -> Dict[str, Any]:
        """The window at flat index ``k``: ``frames`` uint8 ``[T, H, W, 3]``, ``actions`` f32
        ``[H, 80]``, ``action_mask`` bool ``[H, 80]``, ``state`` f32 ``[80]``, ``state_mask``
        bool ``[80]``, ``language``, ``episode_id``, ``source``, ``sub_dataset``,
        ``embodiment``, ``window`` (= ``k``), plus ``shard``, ``local`` and ``start`` (the
        episode frame of its first frame). Arrays own the decoded buffers (no copy). With
        ``normalize`` the actions and state are normalised as the trainer does."""
        if k < 0:
            k += len(self)
        return _as_bool(self._inner.window(k, normalize))

    def __getitem__(self, k: int) -> Dict[str, Any]:
        return self.window(k)

    def __iter__(self) -> Iterable[Dict[str, Any]]:
        for k in range(len(self)):
            yield self.window(k)

    @property
    def index(self) -> Dict[str, Any]:
        """``index.json`` as a dict."""
        return self._index

    @property
    def root(self) -> str:
        return self._inner.root()

    @property
    def geometry(self) -> Dict[str, int]:
        """The clip geometry: ``frames`` (T), ``video_stride``, ``window_stride``,
        ``action_horizon`` (H), ``action_stride``; plus the canvas ``height`` and ``width``."""
        g = dict(self._index["geometry"])
        g["height"] = self._index["canvas"]["height"]
        g["width"] = self._index["canvas"]["width"]
        return g

    @property
    def set_digest(self) -> str:
        """The content digest of the set (``index.json`` ``set_digest``)."""
        return self._index["set_digest"]

    @property
    def order_digest(self) -> str:
        """The digest a resume position carries (``index.json`` ``order.set_digest``)."""
        return self._index["order"]["set_digest"]

    @property
    def stats(self) -> Dict[Tuple[str, str], Dict[str, Any]]:
        """Normalisation statistics per dataset ``(source, sub_dataset)``: ``n_frames`` and
        ``action`` / ``state`` lists of per-slot statistics (``slot``, ``name``, ``count``,
        ``mean``, ``std``, ``min``, ``max``, ``q01``, ``q99``, ...)."""
        return {(d["source"], d["sub_dataset"]): d for d in self._index["stats"]}

    @property
    def datasets(self) -> list:
        return sorted(self.stats)

    def order(self, seed: int = 0, epoch: int = 0) -> Order:
        """The epoch order of ``(seed, epoch)`` (the trainer's: ``order_seed``, epoch)."""
        return Order(self._inner.order(seed, epoch), seed, epoch)

    def _norm(self, values, dataset, kind, mask, inverse):
        source, sub = _dataset(dataset)
        v = np.ascontiguousarray(values, dtype=np.float64)
        m = None if mask is None else np.ascontiguousarray(mask, dtype=np.uint8)
        return self._inner.normalize(v, source, sub, kind, m, inverse)

    def normalize(self, values, dataset: Dataset, *, kind: str = "action", mask=None) -> np.ndarray:
        """The trainer's normalisation of ``values`` ``[..., 80]`` (slot units) of a dataset
        (``"source/sub_dataset"`` or a pair): q01 → −1, q99 → +1 per slot, clipped to ±5;
        slots without statistics, and values ``mask`` marks invalid, are 0. float32."""
        return self._norm(values, dataset, kind, mask, False)

    def denormalize(self, values, dataset: Dataset, *, kind: str = "action", mask=None) -> np.ndarray:
        """The inverse of :meth:`normalize` (Norm⁻¹), back to slot units. float32."""
        return self._norm(values, dataset, kind, mask, True)

    def to_native(self, actions, dataset: Dataset, mask=None) -> Dict[str, Any]:
        """A chunk in slot units (``[H, 80]``) back to the dataset's native units through its
        index map in ``index.json`` (Gather, C⁻¹; what ``wamdata predict`` does). ``mask``
        (``[H, 80]``) defaults to every slot the map writes. Returns ``{"index_map", "frame",
        "fields": {name: float64 [H, components] (NaN where not valid)}, "steps"}``."""
        source, sub = _dataset(dataset)
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.ndim == 1:
            a = a[None, :]
        m = None if mask is None else np.ascontiguousarray(mask, dtype=np.float32)
        chunk = json.loads(self._inner.to_native(a, source, sub, m))
        fields: Dict[str, np.ndarray] = {}
        for k, step in enumerate(chunk["steps"]):
            for name, comps in step.items():
                arr = fields.get(name)
                if arr is None:
                    arr = fields[name] = np.full((len(chunk["steps"]), len(comps)), np.nan)
                arr[k] = [np.nan if c is None else c for c in comps]
        return {
            "index_map": chunk["index_map_id"],
            "frame": chunk["frame"],
            "fields": fields,
            "steps": chunk["steps"],
        }
