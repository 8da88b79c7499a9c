"""Starting configurations: random in-limit starts (from a traced ``seed``), seed-bank
(kd-tree) starts, closed-form starts of PR2 arms, and the half-way pose of the binary stepwise
approach."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..memo import Memo
from ..analytic import closed_form as pr2
from ..chain import Chain
from ..kdtree import SeedBank, SeedIndex, build_seed_index, chain_key, lookup, seed_bank
from .. import rotations as rot
from ..solvers import frames
from ..solvers.inputs import check_targets, is_concrete

__all__ = ["random_starts", "kdtree_starts", "free_first", "FREE_DRAW", "analytic_starts",
           "default_seed_index", "as_index", "midpose", "midpose_core", "ANALYTIC_GRID"]

#: shoulder-pan angles of the ``analytic`` strategy's grid (evenly across the joint's range)
ANALYTIC_GRID = 32


def nominal_limits(chain: Chain, dtype):
    """Joint limits with unbounded joints at +-pi (jax expression of possibly traced limits)."""
    lo = jnp.asarray(chain.lower, dtype)
    hi = jnp.asarray(chain.upper, dtype)
    return (jnp.where(jnp.isfinite(lo), lo, -np.pi), jnp.where(jnp.isfinite(hi), hi, np.pi))


def random_starts(chain: Chain, k: int, seed, stage: int, dtype):
    """``k`` random configurations ``lo + (hi - lo) u`` inside the nominal limits, ``u``
    uniform from ``jax.random`` with the key ``fold_in(PRNGKey(seed), stage)``: ``seed`` may
    be traced (a new seed never recompiles); every target of a call shares them, so a
    target's answer does not depend on its batch."""
    if k <= 0:
        return jnp.zeros((0, chain.dof), dtype)
    key = jax.random.fold_in(jax.random.PRNGKey(jnp.asarray(seed, jnp.uint32)), stage)
    u = jax.random.uniform(key, (k, chain.dof), dtype=dtype)
    lo, hi = nominal_limits(chain, dtype)
    return lo + (hi - lo) * u


#: with a collision constraint, candidates drawn (random) or looked up (kd-tree) per start kept
FREE_DRAW = 4


@partial(jax.jit, static_argnames=("k",))
def free_first(chain: Chain, cfg, cand, k: int):
    """The first ``k`` of the candidate starts ``cand (..., M, dof)`` after a stable ranking
    that puts those in collision (the config's constraint, world included: clearance below
    the margin) behind every collision-free one: ``(..., k, dof)``. Without a constraint,
    the first ``k``. Each row of candidates is ranked on its own."""
    if getattr(cfg, "collision", None) is None or k <= 0:
        return cand[..., :k, :]
    lead, M = cand.shape[:-2], cand.shape[-2]
    flat = cand.reshape((-1, cand.shape[-1]))
    d = jax.vmap(lambda q: frames.clearance(chain, cfg, q))(flat).reshape(lead + (M,))
    bad = (d < jnp.asarray(cfg.collision.margin).astype(d.dtype)).astype(jnp.int32)
    order = jnp.argsort(bad, axis=-1, stable=True)[..., :k]
    return jnp.take_along_axis(cand, order[..., None], axis=-2)


_INDEX_CACHE = Memo(64)


def default_seed_index(chain: Chain, ee: int = 0, *, n: int = 10_000, seed: int = 0,
                       cache_path=None) -> SeedIndex:
    """The kd-tree index over the thesis's RND10000 bank (random in-limit configurations,
    cached on disk by :func:`jaxik.kdtree.seed_bank`), kept in memory per chain and
    settings. Needs a concrete chain; inside a caller's ``jit`` it is built eagerly at trace
    time (so ``jaxik.solve(chain, T, seeds="kdtree:1")`` works under ``jit`` when the chain
    is a constant; pass ``bank=`` when the chain itself is a traced argument)."""
    if not is_concrete(chain):
        raise ValueError(
            "bank: the kdtree strategy with a traced chain needs a seed index built outside "
            "jit: pass bank=jaxik.multistart.default_seed_index(chain) (or a "
            "jaxik.kdtree.SeedIndex / SeedBank)")
    key = (chain_key(chain), int(ee), int(n), int(seed), str(cache_path),
           str(jnp.result_type(float)))
    hit = _INDEX_CACHE.get(key)
    if hit is None:
        with jax.ensure_compile_time_eval():
            bank = seed_bank(chain, "random", n=n, seed=seed, ee=ee, cache_path=cache_path)
            hit = _INDEX_CACHE.put(key, build_seed_index(bank, cache_path=cache_path))
    return hit


def as_index(chain: Chain, bank, ee: int) -> SeedIndex:
    """``bank`` (None: the default RND10000 index, a SeedBank or a SeedIndex) -> SeedIndex."""
    if bank is None:
        return default_seed_index(chain, ee)
    if isinstance(bank, SeedIndex):
        return bank
    if isinstance(bank, SeedBank):
        with jax.ensure_compile_time_eval():
            return build_seed_index(bank)
    raise ValueError(f"bank must be None, a jaxik.kdtree.SeedBank or SeedIndex, got "
                     f"{type(bank).__name__}")


def kdtree_starts(index: SeedIndex, T, k: int, dtype):
    """The ``k`` bank configurations nearest each target ``T (N, 4, 4)``: ``(N, k, dof)``.
    Invalid (NaN) targets look up the identity pose (their lanes report INVALID_TARGET)."""
    if k > index.tree.n_points:
        raise ValueError(f"seeds: k must be at most the bank size {index.tree.n_points}, "
                         f"got {k}")
    ok = jnp.all(jnp.isfinite(T), axis=(-2, -1))
    Tq = jnp.where(ok[:, None, None], T, jnp.eye(4, dtype=T.dtype))
    return lookup(index, Tq, k)[0].astype(dtype)


def midpose_core(Ta, Tb):
    """The pose halfway between ``Ta`` and ``Tb``: positions averaged, orientation by slerp
    ``R_a exp(log(R_a^T R_b) / 2)`` (no input checks)."""
    Ra, Rb = Ta[..., :3, :3], Tb[..., :3, :3]
    dR = rot.matmul(jnp.swapaxes(Ra, -1, -2), Rb)
    R = rot.matmul(Ra, rot.exp(0.5 * rot.log(dR)))
    p = 0.5 * (Ta[..., :3, 3] + Tb[..., :3, 3])
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], Ta.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def midpose(T_a, T_b):
    """The pose halfway between ``T_a`` and ``T_b`` (``(..., 4, 4)``): positions averaged,
    orientation by slerp, ``R_a exp(log(R_a^T R_b) / 2)``."""
    Ta = check_targets(T_a, "T_a")
    Tb = check_targets(T_b, "T_b")
    return midpose_core(Ta, Tb.astype(Ta.dtype))


def analytic_starts(chain: Chain, T, k: int, dtype, q0=None):
    """``k`` closed-form solutions per target of a PR2 arm chain (:mod:`jaxik.analytic.pr2`)
    as starts, ``(N, k, dof)`` for end-effector targets ``T (N, 4, 4)``: the in-range branches
    at :data:`ANALYTIC_GRID` shoulder-pan angles evenly across the joint's range, ordered by
    the weighted mid-range distance (4.67), best first; slots without an in-range solution get
    ``q0 (N, dof)`` (default the thesis's ``q_l + 0.3 (q_h - q_l)``). Fixed shapes, pure jax:
    works under ``jit``. A chain that is not a PR2 arm is a ValueError naming ``chain``."""
    pr2.check_chain(chain)
    n_cand = ANALYTIC_GRID * pr2.N_BRANCHES
    if not 1 <= k <= n_cand:
        raise ValueError(f"seeds: 'analytic:K' needs 1 <= K <= {n_cand}, got {k}")
    P = pr2.arm_params(chain, dtype)
    if q0 is None:
        lo, hi = nominal_limits(chain, dtype)
        q0 = jnp.broadcast_to(lo + 0.3 * (hi - lo), (T.shape[0], chain.dof))
    return _analytic_core(jnp.asarray(T, dtype), jnp.asarray(q0, dtype), P, k=int(k))


def _analytic_lane(T, P, k):
    Tw = pr2.inv_transform(P.base) @ T @ pr2.inv_transform(P.tool)
    R, p = Tw[:3, :3], Tw[:3, 3]
    phis = P.lower[0] + (P.upper[0] - P.lower[0]) * (jnp.arange(ANALYTIC_GRID) + 0.5) \
        / ANALYTIC_GRID
    q, _, ok = jax.vmap(lambda ph: pr2.ik_single(R, p, ph, P))(phis)
    w, mid = pr2.midrange_weights_from(P)
    d = q - mid
    cost = jnp.where(ok, jnp.sum(w * d * d, -1), jnp.inf).reshape(-1)
    order = jnp.argsort(cost)[:k]
    return q.reshape(-1, 7)[order], jnp.isfinite(cost[order])


@partial(jax.jit, static_argnames=("k",))
def _analytic_core(T, q0, P, *, k):
    ok_t = jnp.all(jnp.isfinite(T), axis=(-2, -1))
    Tq = jnp.where(ok_t[:, None, None], T, jnp.eye(4, dtype=T.dtype))
    q, ok = jax.vmap(lambda t: _analytic_lane(t, P, k))(Tq)
    ok = ok & ok_t[:, None]
    return jnp.where(ok[..., None], q, q0[:, None, :])
