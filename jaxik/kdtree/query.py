"""Exact k-nearest-neighbour queries on a :class:`~jaxik.kdtree.tree.KDTree`, in jax.

One query is a depth-first branch-and-bound search (thesis 3.2.2) written as a
``lax.while_loop`` over an explicit stack of fixed size ``depth + 1``. Each iteration pops the
deepest pending node, descends from it to a leaf (at each split taking the child on the query's
side of the median), makes the far children along that path pending when their bounding box may
still hold a better point, then scans the leaf's bucket and merges it into the running best
``k``. A node is pruned when the squared distance from the query to its bounding box exceeds the
current ``k``-th best distance.

The pending nodes hold at most one node per level (every push is deeper than the popped node,
and the deepest is popped first), so the stack is stored *by level*: slot ``j`` holds a node of
level ``j``. Pushing the siblings of a whole path is then one vectorized write, and an iteration
costs a fixed, small number of operations whatever the depth: what matters for XLA on CPU,
where a loop body's cost is dominated by the number of operations, not their size.

Exactness: results equal brute force (:func:`brute_force`) exactly, indices and distances.

* Distances are computed by the same kernel (:func:`_sqdist`: a fixed left-to-right sum over
  the axes) in both, and the best ``k`` are ordered by ``(distance, index)``: equal distances
  (duplicate points, symmetric configurations) are broken by the lower index, the order
  ``lax.top_k`` uses for brute force.
* Pruning must never discard a point that brute force would keep, including ties. A node is
  discarded only when its box bound, shrunk by a relative margin of ``4 (dim+2)`` units of
  roundoff, is *strictly* larger than the current ``k``-th distance. The margin absorbs the
  different rounding (and the fused multiply-adds XLA may emit) of box bound and point
  distance, so the bound stays a true lower bound of every computed distance in the node.

Shapes are static (``k``, the tree's sizes), so queries run inside ``jit``, under ``vmap``, and
a second call with new query values does not compile again. Under ``vmap`` a loop runs until
the slowest query of the batch is done; :func:`query` therefore runs a *pool* of ``lanes``
searches in one vectorized loop and hands a finished lane the next query (persistent-thread
style), so the loop runs about ``total iterations / lanes`` times instead of
``max iterations``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .tree import KDTree

__all__ = ["query", "query_one", "brute_force", "DEFAULT_LANES"]

# Searches run side by side by :func:`query` (see its docstring); chosen by the ``lanes``
# sweep of benchmarks/bench_kdtree.py.
DEFAULT_LANES = 256
# Up to this k the running best list is merged by k rounds of a minimum, above by ranks.
SELECT_MAX_K = 5


# ---------------------------------------------------------------------- kernels
def _sqdist(P, x):
    """Squared Euclidean distance from rows of ``P`` ``(..., d)`` to ``x`` ``(d,)``, summed
    over the axes in a fixed order (the same expression for tree and brute force)."""
    t = P[..., 0] - x[0]
    acc = t * t
    for a in range(1, P.shape[-1]):
        t = P[..., a] - x[a]
        acc = acc + t * t
    return acc


def _box_sqdist(lo, hi, x):
    """Squared distance from ``x`` to the boxes ``[lo, hi]`` ``(..., d)`` (0 inside). Its
    rounding may differ from :func:`_sqdist`; the pruning margin covers that."""
    t = jnp.maximum(jnp.maximum(lo - x, x - hi), 0)
    return jnp.sum(t * t, axis=-1)


def _merge(best_d, best_i, d, idx, k: int, sentinel: int):
    """The ``k`` smallest of the union of ``(best_d, best_i)`` and the candidates
    ``(d, idx)``, ordered by ``(distance, index)`` (indices are unique except the sentinel,
    which only comes with an infinite distance). Small tiles of elementwise ops instead of a
    sort, which is slow for tiny arrays on CPU: ``k`` rounds of a lexicographic minimum for
    small ``k``, rank counting (``(k+m)^2`` compares) for large ``k``."""
    # one materialised copy of the distances: the equality tests below compare values with
    # their own minimum, and XLA may otherwise recompute a fused distance expression per
    # consumer with different rounding (seen with LLVM at optimisation level 0), so that no
    # entry equals the minimum any more
    cd, ci = lax.optimization_barrier((jnp.concatenate([best_d, d]),
                                       jnp.concatenate([best_i, idx])))
    m = cd.shape[0]
    if k <= SELECT_MAX_K:
        big = jnp.iinfo(ci.dtype).max
        out_d, out_i = [], []
        for _ in range(k):
            dmin = jnp.min(cd)
            imin = jnp.min(jnp.where(cd == dmin, ci, big))
            out_d.append(dmin)
            out_i.append(imin)
            # remove the chosen entry (all copies of the sentinel at once: they are equal)
            taken = (cd == dmin) & (ci == imin)
            cd = jnp.where(taken, jnp.inf, cd)
            ci = jnp.where(taken, big, ci)
        out_i = jnp.stack(out_i)
        return jnp.stack(out_d), jnp.where(out_i == big, sentinel, out_i)
    pos = jnp.arange(m)
    a_d, b_d = cd[:, None], cd[None, :]
    a_i, b_i = ci[:, None], ci[None, :]
    before = (a_d < b_d) | ((a_d == b_d) & ((a_i < b_i) | ((a_i == b_i)
                                                          & (pos[:, None] < pos[None, :]))))
    rank = jnp.sum(before, axis=0)  # position of each candidate in the merged order
    onehot = rank[None, :] == jnp.arange(k)[:, None]  # (k, m), one True per row
    out_d = jnp.sum(jnp.where(onehot, cd[None, :], 0), axis=1).astype(cd.dtype)
    out_i = jnp.sum(jnp.where(onehot, ci[None, :], 0), axis=1).astype(ci.dtype)
    return out_d, out_i


def _dtype(tree: KDTree):
    return jnp.asarray(tree.leaf_points).dtype


def _shrink(dtype, dim: int):
    return 1.0 - 4.0 * (dim + 2) * float(jnp.finfo(dtype).eps)


# ---------------------------------------------------------------------- one search
class _Arrays:
    """The tree's arrays as jax arrays in the query dtype, plus its static sizes."""

    def __init__(self, tree: KDTree):
        self.dt = dt = _dtype(tree)
        self.split_dim = jnp.asarray(tree.split_dim)
        self.split_value = jnp.asarray(tree.split_value, dt)
        self.lo = jnp.asarray(tree.lo, dt)
        self.hi = jnp.asarray(tree.hi, dt)
        self.leaf_points = jnp.asarray(tree.leaf_points, dt)
        self.leaf_index = jnp.asarray(tree.leaf_index)
        self.data = jnp.asarray(tree.data, dt)
        self.n = tree.n_points
        self.n_int = tree.n_internal
        self.depth = tree.depth
        self.shrink = jnp.asarray(_shrink(dt, tree.dim), dt)
        self.levels = jnp.arange(tree.depth + 1, dtype=jnp.int32)

    def pruned(self, bound, worst):
        return bound * self.shrink > worst


def _init(A: _Arrays, x, k: int, live=True):
    """Search state for query ``x``: the root pending (when ``live``), no neighbours yet.
    The pending nodes hold at most one node per level, so they are stored by level."""
    pend_node = jnp.zeros(A.depth + 1, jnp.int32)
    pend_bound = jnp.zeros(A.depth + 1, A.dt).at[0].set(_box_sqdist(A.lo[0], A.hi[0], x))
    pend_valid = (A.levels == 0) & live
    best_d = jnp.full(k, jnp.inf, A.dt)
    best_i = jnp.full(k, A.n, jnp.int32)
    return pend_node, pend_bound, pend_valid, best_d, best_i


def _step(A: _Arrays, x, state, k: int):
    """One iteration: pop the deepest pending node, descend to a leaf, push the far siblings
    along the way that may hold better points, scan the leaf. A no-op once nothing is
    pending (then ``lvl`` is -1 and nothing is active)."""
    pend_node, pend_bound, pend_valid, best_d, best_i = state
    depth, n_int, levels = A.depth, A.n_int, A.levels
    lvl = jnp.max(jnp.where(pend_valid, levels, -1))
    slot = jnp.maximum(lvl, 0)
    node = pend_node[slot]
    worst = best_d[k - 1]
    active = (lvl >= 0) & ~A.pruned(pend_bound[slot], worst)
    pend_valid = pend_valid & (levels != lvl)

    def down(step, node):  # the child on the query's side of the split
        nc = jnp.minimum(node, n_int - 1)
        right = (x[A.split_dim[nc]] > A.split_value[nc]).astype(jnp.int32)
        return jnp.where(step >= lvl, 2 * node + 1 + right, node)

    node = lax.fori_loop(0, depth, down, node)
    if depth:
        h = node + 1  # 1-based heap index of the leaf; its ancestor at level j is h >> (D-j)
        j = levels[1:]
        sib = ((h >> (depth - j)) ^ 1) - 1
        b = _box_sqdist(A.lo[sib], A.hi[sib], x)
        push = active & (j > lvl) & ~A.pruned(b, worst)
        pend_node = pend_node.at[1:].set(jnp.where(push, sib, pend_node[1:]))
        pend_bound = pend_bound.at[1:].set(jnp.where(push, b, pend_bound[1:]))
        pend_valid = pend_valid.at[1:].set(pend_valid[1:] | push)
    leaf = node - n_int
    idx = A.leaf_index[leaf]
    keep = active & (idx != A.n)
    d = jnp.where(keep, _sqdist(A.leaf_points[leaf], x), jnp.inf)
    idx = jnp.where(keep, idx, A.n)
    best_d, best_i = _merge(best_d, best_i, d, idx, k, A.n)
    return pend_node, pend_bound, pend_valid, best_d, best_i


def _finish(A: _Arrays, x_in, best_d, best_i):
    """Euclidean distances, with a gradient w.r.t. ``x`` for the (fixed) neighbours: the
    recomputed distance minus itself is exactly 0 in value, so the returned distances stay
    bitwise those of the search; at distance 0 the gradient is 0 (double-where guard)."""
    re = _sqdist(A.data[best_i], x_in)
    pos = re > 0
    r = jnp.where(pos, jnp.sqrt(jnp.where(pos, re, 1)), 0)
    return jnp.sqrt(best_d) + (r - lax.stop_gradient(r)), best_i


def query_one(tree: KDTree, x, k: int):
    """k nearest neighbours of a single point ``x`` ``(dim,)``: ``(distances (k,),
    indices (k,) int32)``, nearest first. No input checks (use :func:`query` for those);
    meant for use inside a caller's ``jit``/``vmap``. ``k`` must be a Python int."""
    A = _Arrays(tree)
    x_in = jnp.asarray(x, A.dt)
    x = lax.stop_gradient(x_in)  # the search itself is not differentiated
    state = lax.while_loop(lambda s: jnp.any(s[2]), lambda s: _step(A, x, s, k),
                           _init(A, x, k))
    return _finish(A, x_in, state[3], state[4])


def _query_pool(tree: KDTree, xs, k: int, lanes: int):
    """All queries ``xs`` ``(M, dim)`` through a pool of ``lanes`` searches that run in one
    vmapped loop; a lane whose search ends takes the next query at once. Under a plain
    ``vmap`` every iteration would cost as much as the slowest query's; here the loop runs
    about ``sum(iterations) / lanes`` times."""
    A = _Arrays(tree)
    x_in = jnp.asarray(xs, A.dt)
    X = lax.stop_gradient(x_in)
    m = X.shape[0]
    L = min(lanes, m)
    init = jax.vmap(lambda x, live: _init(A, x, k, live))
    step = jax.vmap(lambda x, s: _step(A, x, s, k))
    qid = jnp.arange(L, dtype=jnp.int32)
    out_d = jnp.full((m, k), jnp.inf, A.dt)
    out_i = jnp.full((m, k), A.n, jnp.int32)
    state = (qid, X[qid], init(X[qid], jnp.ones(L, bool)), jnp.int32(L), out_d, out_i)

    def cond(c):
        return jnp.any(c[0] < m)

    def body(c):
        qid, x, s, nxt, out_d, out_i = c
        s = step(x, s)
        done = (qid < m) & ~jnp.any(s[2], axis=1)
        dst = jnp.where(done, qid, m)  # rows of finished searches; m: dropped
        out_d = out_d.at[dst].set(s[3], mode="drop")
        out_i = out_i.at[dst].set(s[4], mode="drop")
        new = nxt + jnp.cumsum(done, dtype=jnp.int32) - 1
        new_qid = jnp.where(done, jnp.minimum(new, m), qid)
        nxt = nxt + jnp.sum(done, dtype=jnp.int32)
        x_new = X[jnp.minimum(new_qid, m - 1)]
        fresh = init(x_new, new_qid < m)
        s = jax.tree_util.tree_map(
            lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), fresh, s)
        x = jnp.where(done[:, None], x_new, x)
        return new_qid, x, s, nxt, out_d, out_i

    out_d, out_i = lax.while_loop(cond, body, state)[4:]
    return jax.vmap(lambda x, d, i: _finish(A, x, d, i))(x_in, out_d, out_i)


@partial(jax.jit, static_argnames=("k", "lanes"))
def _query_flat(tree, xs, k, lanes):
    if lanes is None:
        return jax.vmap(lambda x: query_one(tree, x, k))(xs)
    return _query_pool(tree, xs, k, lanes)


# ---------------------------------------------------------------------- checks
def check_k(k, n: int, what: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"{what} must be a Python int (static), got {k!r}")
    if not 1 <= int(k) <= n:
        raise ValueError(f"{what} must satisfy 1 <= {what} <= {n} (the number of points), "
                         f"got {k}")
    return int(k)


def _check_x(x, dim: int, dtype, name: str = "x"):
    x = jnp.asarray(x)
    if x.ndim == 0 or x.shape[-1] != dim:
        raise ValueError(f"{name} must have shape (..., {dim}), got shape {tuple(x.shape)}")
    if not isinstance(x, jax.core.Tracer):
        if not np.all(np.isfinite(np.asarray(x))):
            raise ValueError(f"{name} contains NaN or infinite values")
    return x.astype(dtype)


def _check_count(v, name: str):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be a positive int or None, got {v!r}")
    return int(v)


# ---------------------------------------------------------------------- public
def query(tree: KDTree, x, k: int = 1, *, lanes: int | None = DEFAULT_LANES):
    """Exact ``k`` nearest neighbours of each row of ``x`` ``(..., dim)`` among the tree's
    points: ``(distances (..., k), indices (..., k) int32)``, nearest first, Euclidean
    distances, ties broken by the lower index. Equals :func:`brute_force` exactly.

    ``k`` is static (a Python int, ``1 <= k <= N``). Works under ``jit`` and ``vmap``; new
    query values of the same shape reuse the compiled code.

    ``lanes``: how many searches run side by side in one vectorized loop; a lane that finishes
    takes the next query, so no lane idles while a slow query ends (``None``: one ``vmap``
    of :func:`query_one` over all queries, whose loop runs as long as the slowest query).
    Results do not depend on ``lanes``.
    """
    if not isinstance(tree, KDTree):
        raise ValueError(f"tree must be a jaxik.kdtree.KDTree, got {type(tree).__name__}")
    k = check_k(k, tree.n_points)
    lanes = _check_count(lanes, "lanes")
    x = _check_x(x, tree.dim, _dtype(tree))
    lead = x.shape[:-1]
    flat = x.reshape((-1, tree.dim))
    if flat.shape[0] == 0:
        return jnp.zeros(lead + (k,), x.dtype), jnp.zeros(lead + (k,), jnp.int32)
    if lanes is not None:
        lanes = min(lanes, flat.shape[0])
    d, i = _query_flat(tree, flat, k, lanes)
    return d.reshape(lead + (k,)), i.reshape(lead + (k,))


@partial(jax.jit, static_argnames=("k", "batch_size"))
def _brute_flat(points, xs, k, batch_size):
    def one(x):
        neg, idx = lax.top_k(-_sqdist(points, x), k)
        return jnp.sqrt(-neg), idx.astype(jnp.int32)
    return lax.map(one, xs, batch_size=batch_size)


def brute_force(points, x, k: int = 1, *, batch_size: int | None = None):
    """Exact ``k`` nearest neighbours by scanning all points (``lax.top_k`` over the squared
    distances): the reference for :func:`query`, same signature and outputs. ``points``
    ``(N, dim)`` (or a :class:`KDTree`, whose original points are used).

    ``batch_size``: queries per vectorized group (default: as many as fit ~16M distances)."""
    if isinstance(points, KDTree):
        dt = _dtype(points)
        points = points.data
    else:
        dt = None
    p = jnp.asarray(points)
    if p.ndim != 2 or p.shape[0] < 1:
        raise ValueError(f"points must have shape (N, dim), got shape {tuple(p.shape)}")
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    if dt is not None:
        p = p.astype(dt)
    k = check_k(k, p.shape[0])
    batch_size = _check_count(batch_size, "batch_size")
    x = _check_x(x, p.shape[1], p.dtype)
    lead = x.shape[:-1]
    flat = x.reshape((-1, p.shape[1]))
    if flat.shape[0] == 0:
        return jnp.zeros(lead + (k,), p.dtype), jnp.zeros(lead + (k,), jnp.int32)
    if batch_size is None:
        batch_size = max(1, min(flat.shape[0], (1 << 24) // p.shape[0]))
    d, i = _brute_flat(p, flat, k, batch_size)
    return d.reshape(lead + (k,)), i.reshape(lead + (k,))
