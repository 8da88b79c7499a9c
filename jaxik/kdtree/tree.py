"""The :class:`KDTree` pytree and its host-side (numpy) construction (thesis 3.2.2).

Layout: a *complete* binary tree of depth ``D`` in implicit heap order (node ``i`` has children
``2i+1`` and ``2i+2``; nodes ``0 .. 2^D-2`` are internal, the ``2^D`` nodes after them are
leaves). Every node splits its points at the median (left half gets ``ceil(n/2)``), so all
leaves are at depth ``D`` and hold ``floor(N/2^D)`` or ``ceil(N/2^D)`` points: the balanced
tree of the thesis ("each node has almost the same distance from the root"). A leaf is a
bucket of up to ``leaf_capacity`` points, padded with one sentinel slot where needed.

Stored as flat arrays (no pointers), so a tree is an ordinary pytree: it crosses ``jit``
boundaries as arguments, and a new tree with the same shapes reuses the compiled query.

* ``split_dim`` / ``split_value`` (internal nodes): the axis and median coordinate that decide
  which child a query visits first;
* ``lo`` / ``hi`` (all nodes): the tight bounding box of the node's points, used for pruning
  (a tighter bound than the splitting hyperplanes, and valid with duplicate coordinates);
* ``leaf_points`` ``(2^D, capacity, dim)`` and ``leaf_index`` ``(2^D, capacity)``: the points
  of each bucket and their row in the input array (``n_points`` marks an empty slot);
* ``data``: the input points in their original order.

Split rules: ``"cycle"`` cycles through the axes with the depth (the canonical method the
thesis uses), ``"widest"`` splits each node along the axis of largest spread of its points.
``benchmarks/bench_kdtree.py`` measures both.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

__all__ = ["KDTree", "build", "save", "load", "SPLIT_RULES"]

SPLIT_RULES = ("cycle", "widest")
_FORMAT = "jaxik.kdtree/1"


@dataclass(frozen=True)
class KDTree:
    """An array-based kd-tree. Build with :func:`build`; query with
    :func:`jaxik.kdtree.query`. Static fields are part of the jit cache key."""

    split_dim: Any
    split_value: Any
    lo: Any
    hi: Any
    leaf_points: Any
    leaf_index: Any
    data: Any
    n_points: int = field(metadata=dict(static=True))
    dim: int = field(metadata=dict(static=True))
    depth: int = field(metadata=dict(static=True))
    leaf_capacity: int = field(metadata=dict(static=True))
    split_rule: str = field(metadata=dict(static=True))

    @property
    def n_leaves(self) -> int:
        return 1 << self.depth

    @property
    def n_internal(self) -> int:
        return (1 << self.depth) - 1

    @property
    def n_nodes(self) -> int:
        return (2 << self.depth) - 1

    def __repr__(self) -> str:
        return (f"KDTree(n_points={self.n_points}, dim={self.dim}, depth={self.depth}, "
                f"leaf_capacity={self.leaf_capacity}, split_rule={self.split_rule!r})")

    def save(self, path) -> None:
        """Write the tree to ``path`` (``.npz``); see :func:`save`."""
        save(self, path)


jax.tree_util.register_dataclass(
    KDTree,
    data_fields=["split_dim", "split_value", "lo", "hi", "leaf_points", "leaf_index", "data"],
    meta_fields=["n_points", "dim", "depth", "leaf_capacity", "split_rule"],
)


def _check_points(points) -> np.ndarray:
    if isinstance(points, jax.core.Tracer):
        raise ValueError("points must be a concrete array: a kd-tree is built on the host, "
                         "not inside jit")
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] < 1:
        raise ValueError(f"points must have shape (N, k) with N >= 1 and k >= 1, "
                         f"got shape {p.shape}")
    if not np.issubdtype(p.dtype, np.floating):
        if not (np.issubdtype(p.dtype, np.integer) or p.dtype == bool):
            raise ValueError(f"points must be a real array, got dtype {p.dtype}")
        p = p.astype(np.float64)
    if not np.all(np.isfinite(p)):
        bad = np.argwhere(~np.isfinite(p))[0]
        raise ValueError(f"points contains NaN or infinite values (first at row {bad[0]}, "
                         f"column {bad[1]})")
    if p.shape[0] >= np.iinfo(np.int32).max:
        raise ValueError(f"points has too many rows ({p.shape[0]}) for int32 indices")
    return p


def build(points, *, leaf_size: int = 32, split: str = "widest") -> KDTree:
    """Build a balanced kd-tree over ``points`` ``(N, k)`` on the host (numpy).

    ``leaf_size``: target bucket size; the depth is the smallest ``D`` with
    ``ceil(N / 2^D) <= leaf_size``, so buckets hold between ``leaf_size/2`` and ``leaf_size``
    points. ``split``: ``"cycle"`` (thesis 3.2.2: the axis cycles with the depth) or
    ``"widest"`` (the axis of largest spread of the node's points). Splits are at the median
    (the split value is the largest coordinate of the left half; ties in the coordinate are
    broken by the row order, so the build is deterministic).

    The points keep their dtype (float32 or float64; integers become float64); the query
    computes distances in that dtype, or in float32 when jax runs without x64.
    """
    p = _check_points(points)
    if isinstance(leaf_size, bool) or not isinstance(leaf_size, (int, np.integer)) \
            or leaf_size < 1:
        raise ValueError(f"leaf_size must be a positive integer, got {leaf_size!r}")
    if split not in SPLIT_RULES:
        raise ValueError(f"split must be one of {SPLIT_RULES}, got {split!r}")
    n, k = p.shape
    depth = 0
    while -(-n // (1 << depth)) > leaf_size:
        depth += 1
    n_int = (1 << depth) - 1
    n_nodes = (2 << depth) - 1

    lo = np.empty((n_nodes, k), p.dtype)
    hi = np.empty((n_nodes, k), p.dtype)
    split_dim = np.zeros(max(n_int, 1), np.int32)
    split_value = np.zeros(max(n_int, 1), p.dtype)

    order = np.arange(n)
    bounds = np.array([0, n])  # segment boundaries of the nodes at the current level
    for level in range(depth + 1):
        first = (1 << level) - 1  # heap index of the level's first node
        count = 1 << level
        starts, ends = bounds[:-1], bounds[1:]
        pts = p[order]
        lo[first:first + count] = np.minimum.reduceat(pts, starts, axis=0)
        hi[first:first + count] = np.maximum.reduceat(pts, starts, axis=0)
        if level == depth:
            break
        if split == "cycle":
            dims = np.full(count, level % k, dtype=np.int64)
        else:
            dims = np.argmax(hi[first:first + count] - lo[first:first + count], axis=1)
        sizes = ends - starts
        seg = np.repeat(np.arange(count), sizes)
        key = pts[np.arange(n), dims[seg]]
        perm = np.lexsort((key, seg))  # stable: ties keep the current row order
        order = order[perm]
        key = key[perm]
        mids = starts + (sizes + 1) // 2
        split_dim[first:first + count] = dims
        split_value[first:first + count] = key[mids - 1]
        bounds = np.empty(2 * count + 1, dtype=np.int64)
        bounds[0:-1:2] = starts
        bounds[1::2] = mids
        bounds[-1] = n

    n_leaves = 1 << depth
    cap = -(-n // n_leaves)
    starts, ends = bounds[:-1], bounds[1:]
    slot = np.arange(cap)
    pos = starts[:, None] + slot[None, :]
    valid = pos < ends[:, None]
    pos = np.where(valid, pos, starts[:, None])  # empty slots repeat the first point
    leaf_index = np.where(valid, order[pos], n).astype(np.int32)
    leaf_points = p[order[pos]]
    return KDTree(split_dim=split_dim, split_value=split_value, lo=lo, hi=hi,
                  leaf_points=leaf_points, leaf_index=leaf_index, data=p,
                  n_points=int(n), dim=int(k), depth=int(depth), leaf_capacity=int(cap),
                  split_rule=split)


def save(tree: KDTree, path) -> None:
    """Write ``tree`` to an ``.npz`` file (arrays plus the static fields and a format tag)."""
    if not isinstance(tree, KDTree):
        raise ValueError(f"tree must be a KDTree, got {type(tree).__name__}")
    arrays = {f.name: np.asarray(getattr(tree, f.name)) for f in dataclasses.fields(tree)
              if not f.metadata.get("static")}
    meta = dict(n_points=tree.n_points, dim=tree.dim, depth=tree.depth,
                leaf_capacity=tree.leaf_capacity)
    path = os.fspath(path)
    tmp = path + ".tmp.npz" if not path.endswith(".npz") else path[:-4] + ".tmp.npz"
    with open(tmp, "wb") as fh:
        np.savez(fh, format=np.array(_FORMAT), split_rule=np.array(tree.split_rule),
                 **{f"meta_{k}": np.array(v, np.int64) for k, v in meta.items()}, **arrays)
    os.replace(tmp, path)


def load(path) -> KDTree:
    """Read a tree written by :func:`save`; checks the format tag and array shapes."""
    with np.load(os.fspath(path), allow_pickle=False) as z:
        if "format" not in z.files or str(z["format"]) != _FORMAT:
            raise ValueError(f"path {os.fspath(path)!r} is not a jaxik kd-tree file "
                             f"(expected format {_FORMAT!r})")
        meta = {k: int(z[f"meta_{k}"]) for k in ("n_points", "dim", "depth", "leaf_capacity")}
        arrays = {f.name: z[f.name] for f in dataclasses.fields(KDTree)
                  if not f.metadata.get("static")}
        rule = str(z["split_rule"])
    n, k, d, cap = meta["n_points"], meta["dim"], meta["depth"], meta["leaf_capacity"]
    expect = dict(split_dim=(max((1 << d) - 1, 1),), split_value=(max((1 << d) - 1, 1),),
                  lo=((2 << d) - 1, k), hi=((2 << d) - 1, k), leaf_points=(1 << d, cap, k),
                  leaf_index=(1 << d, cap), data=(n, k))
    for name, shape in expect.items():
        if arrays[name].shape != shape:
            raise ValueError(f"path {os.fspath(path)!r}: array {name!r} has shape "
                             f"{arrays[name].shape}, expected {shape}")
    if rule not in SPLIT_RULES:
        raise ValueError(f"path {os.fspath(path)!r}: unknown split rule {rule!r}")
    return KDTree(**arrays, **meta, split_rule=rule)
