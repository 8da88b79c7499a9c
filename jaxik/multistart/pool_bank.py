"""The restart pool's seed bank and limits (:mod:`jaxik.multistart.pool`).

The first trials start from near configurations (by pose features) of a small bank of random
configurations (:func:`bank_starts`), drawn with the hash of :mod:`.hash_rng`; the bank
is built once per chain object, seed and dtype (:func:`cached_bank`, on the host in numpy:
nothing to compile), or inside the trace when the chain or seed is traced (:func:`make_bank`,
the same hash and forward kinematics in jax).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import PRISMATIC, REVOLUTE, Chain
from ..kinematics import ee_pose_lane
from ..memo import ObjectMemo
from ..solvers import frames
from ..solvers.problem import inward_limits
from .hash_rng import mix, mix_np, random_start

__all__ = ["BANK_SIZE", "ROT_WEIGHT", "make_bank", "host_bank", "cached_bank", "bank_starts",
           "start_range", "collision_free_bank"]

#: configurations in the seed bank of trial 0
BANK_SIZE = 1024
#: weight of the rotation-matrix features against positions (m) in the bank distance
ROT_WEIGHT = 0.3


def _features(T):
    return jnp.concatenate([T[..., :3, 3], ROT_WEIGHT * T[..., :3, :3].reshape(
        T.shape[:-2] + (9,))], axis=-1)


def _tip_features(T, n_tips):
    """Features of targets ``T (N, 4, 4)``, or of the first ``n_tips`` frames of whole-body
    stacks ``(N, F, 4, 4)`` side by side (``(N, 12 n_tips)``; the centre-of-mass frame, when
    there is one, is not a pose and is left out)."""
    if T.ndim == 3:
        return _features(T)
    return _features(T[:, :n_tips]).reshape(T.shape[0], 12 * n_tips)


def _ees(ee):
    return ee if isinstance(ee, tuple) else (ee,)


def make_bank(chain: Chain, seed, dtype, ee: int = 0, bank_size: int = BANK_SIZE):
    """The seed bank of trial 0: ``bank_size`` random in-limit configurations drawn from
    ``seed`` and their pose features, ``(q (B, dof), features (B, 12), |features|^2 (B,))``;
    ``ee`` a tuple (several tips): the tips' features side by side, ``(B, 12 n_tips)``."""
    slo, shi = start_range(chain, dtype)
    hb = mix(jnp.asarray(seed).astype(jnp.uint32) + jnp.uint32(0x5BD1E995))
    idx = jnp.arange(bank_size, dtype=jnp.int32)
    qb = jax.vmap(lambda i: random_start(hb, i, slo, shi))(idx)
    Tb = jax.vmap(lambda q: jnp.stack([ee_pose_lane(chain, q, e) for e in _ees(ee)]))(qb)
    Fb = _features(Tb).reshape(bank_size, -1)
    return qb, Fb, jnp.sum(Fb * Fb, axis=1)


def _np_ee_poses(chain: Chain, q, ee: int):
    """End-effector poses (B, 4, 4) of configurations ``q`` (B, dof) in float64 numpy, the
    row recursion of :mod:`jaxik.kinematics` (``X_i = X_parent post_parent pre_i M_i(q)``)."""
    pre, post = np.asarray(chain.pre, np.float64), np.asarray(chain.post, np.float64)
    base = np.asarray(chain.base, np.float64)
    B = q.shape[0]
    frames = []
    qi = chain.q_index
    if chain.has_mimic:
        mult = np.asarray(chain.mimic_multiplier, np.float64)
        off = np.asarray(chain.mimic_offset, np.float64)

    def value(i):
        """The joint value of row ``i``: its variable, or (a mimic row) its leader's through
        the coupling, as :mod:`jaxik.kinematics` drives it."""
        v = q[:, qi[i]]
        return v * mult[i] + off[i] if chain.is_mimic(i) else v

    for i, (kind, parent) in enumerate(zip(chain.kinds, chain.parents)):
        A = np.broadcast_to(base @ pre[i], (B, 4, 4)) if parent < 0 else \
            frames[parent] @ (post[parent] @ pre[i])
        if kind == REVOLUTE:
            v = value(i)
            c, s = np.cos(v), np.sin(v)
            M = np.array(A)
            M[:, :, 0] = c[:, None] * A[:, :, 0] + s[:, None] * A[:, :, 1]
            M[:, :, 1] = c[:, None] * A[:, :, 1] - s[:, None] * A[:, :, 0]
        elif kind == PRISMATIC:
            M = np.array(A)
            M[:, :, 3] = A[:, :, 3] + value(i)[:, None] * A[:, :, 2]
        else:
            M = A
        frames.append(M)
    tools = np.asarray(chain.tools, np.float64)
    row = chain.ee_rows[ee]
    if row < 0:
        return np.broadcast_to(base @ tools[ee], (B, 4, 4))
    return frames[row] @ (post[row] @ tools[ee])


def host_bank(chain: Chain, seed: int, dtype, ee: int = 0, bank_size: int = BANK_SIZE):
    """:func:`make_bank` computed on the host with numpy (the same integer hash, so the same
    configurations up to the last bit of the float arithmetic; the features by a float64
    numpy forward kinematics): no program to compile, which is most of a first call's bank
    cost."""
    dt = np.dtype(jnp.dtype(dtype).name)
    slo, shi = _np_start_range(chain, dt)
    with np.errstate(over="ignore"):
        hb = mix_np(np.uint32((int(seed) + 0x5BD1E995) % 2 ** 32))
        idx = np.arange(bank_size, dtype=np.uint32)
        g = mix_np(hb ^ (idx * np.uint32(0x85EBCA6B)))
        j = np.arange(slo.shape[0], dtype=np.uint32)
        u = (mix_np(g[:, None] ^ (j[None, :] * np.uint32(0xC2B2AE35) + np.uint32(1)))
             >> np.uint32(8)).astype(dt)
    qb = (slo + (u * dt.type(1.0 / 16777216.0)) * (shi - slo)).astype(dt)
    Fb = np.concatenate([np.concatenate([T[:, :3, 3], ROT_WEIGHT * T[:, :3, :3].reshape(-1, 9)],
                                        axis=1)
                         for T in (_np_ee_poses(chain, qb.astype(np.float64), e)
                                   for e in _ees(ee))], axis=1).astype(dt)
    # device_put: no copy program to compile per shape, as jnp.asarray of a host array has
    return tuple(jax.device_put((qb, Fb, np.sum(Fb * Fb, axis=1))))


_BANKS = ObjectMemo(64)


def cached_bank(chain: Chain, seed: int, dtype, ee: int = 0, bank_size: int = BANK_SIZE):
    """:func:`make_bank` computed once per (chain object, seed, dtype, ee) and kept (a few
    hundred kB); None when the chain or seed is traced (the pool then builds it in-trace)."""
    if isinstance(seed, jax.core.Tracer):
        return None
    key = (int(seed), jnp.dtype(dtype).name, ee, bank_size)
    hit = _BANKS.get(chain, key)
    if hit is not None:   # only concrete chains are ever stored
        return hit
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(chain)):
        return None
    with jax.ensure_compile_time_eval():  # concrete arrays, even inside a caller's trace
        bank = host_bank(chain, seed, dtype, ee, bank_size)
    return _BANKS.put(chain, key, bank)


#: added to the squared feature norm of a bank configuration in collision: it is never the
#: nearest while a collision-free one exists (features are O(1))
COLLIDING = 1e6


def collision_free_bank(chain: Chain, cfg, bank):
    """The bank with its configurations in collision (the config's collision constraint,
    world included: :func:`jaxik.solvers.frames.clearance` below the margin) ranked behind
    every collision-free one, so the first trials start collision-free. The same bank and
    world for every target of a call: no target's starts depend on the others."""
    if getattr(cfg, "collision", None) is None:
        return bank
    qb, Fb, nb = bank
    dmin = jax.vmap(lambda q: frames.clearance(chain, cfg, q))(qb.astype(Fb.dtype))
    free = dmin >= jnp.asarray(cfg.collision.margin).astype(dmin.dtype)
    return qb, Fb, jnp.where(free, nb, nb + COLLIDING)


def bank_starts(bank, T, k: int = 1, valid=None):
    """For each target (N, 4, 4), the nearest bank configuration by pose features (N, dof);
    with ``k > 1`` the nearest of each of ``k`` slices of the bank, nearest first
    (N, k, dof). ``valid`` (N,): blocks of 512 targets with no valid one are skipped (their
    rows get bank configuration 0; a padded batch pays nothing for its padding)."""
    qb, Fb, nb = bank
    n_tips = Fb.shape[1] // 12
    idx = jnp.arange(qb.shape[0], dtype=jnp.int32)
    # distances in float32 (half the cost of float64 here; a seed needs no more precision)
    Fb32, nb32 = Fb.astype(jnp.float32), nb.astype(jnp.float32)

    def nearest(Tc):
        F = _tip_features(Tc, n_tips).astype(jnp.float32)
        d = nb32[None, :] - 2.0 * F @ Fb32.T
        if k > 1:   # the nearest of each of k slices of the bank, nearest first
            B = d.shape[1] // k
            ds = d[:, :k * B].reshape(d.shape[0], k, B)
            m = jnp.min(ds, axis=2, keepdims=True)
            sub = jnp.min(jnp.where(ds <= m, idx[None, None, :B], B), axis=2)
            cand = sub + (jnp.arange(k, dtype=jnp.int32) * B)[None, :]
            # nearest first: each slice's rank among the k minima (ties by slice number, a
            # stable sort), then the candidates placed by rank; k x k comparisons, where
            # XLA's CPU sort of k keys per row measured 3 % of the whole pool
            mm = m[:, :, 0]
            j = jnp.arange(k, dtype=jnp.int32)
            before = (mm[:, None, :] < mm[:, :, None]) | \
                ((mm[:, None, :] == mm[:, :, None]) & (j[None, :] < j[:, None])[None])
            rank = jnp.sum(before, axis=2, dtype=jnp.int32)            # (rows, k)
            return jnp.sum(jnp.where(rank[:, :, None] == j[None, None, :], cand[:, :, None], 0),
                           axis=1, dtype=jnp.int32)
        # the first index of the minimum, as two plain reductions (XLA's CPU argmin, a
        # reduction over (value, index) pairs, measured 5x slower here)
        m = jnp.min(d, axis=1, keepdims=True)
        return jnp.min(jnp.where(d <= m, idx[None, :], qb.shape[0]), axis=1)

    N = T.shape[0]
    blk = 512
    if N <= blk:
        nk = nearest(T)
    else:
        pad = (-N) % blk
        Tp = jnp.concatenate([T, jnp.broadcast_to(T[:1], (pad,) + T.shape[1:])]) if pad else T
        Tb = Tp.reshape((-1, blk) + T.shape[1:])
        if valid is None:
            nk = jax.lax.map(nearest, Tb)
        else:
            vb = jnp.concatenate([valid, jnp.zeros((pad,), bool)]).reshape(-1, blk)
            shape = (blk,) if k == 1 else (blk, k)
            nk = jax.lax.map(lambda a: jax.lax.cond(
                jnp.any(a[1]), nearest, lambda _: jnp.zeros(shape, jnp.int32), a[0]), (Tb, vb))
        nk = nk.reshape((-1,) + nk.shape[2:])[:N]
    return qb[nk]


# ---------------------------------------------------------------------- limits
def _np_start_range(chain: Chain, dt):
    """The range of random starts of :func:`limits` in numpy (``dt``), limits rounded
    inwards as :func:`jaxik.solvers.problem.inward_limits` does."""
    limited = np.asarray(chain.limited, bool)
    lower, upper = np.asarray(chain.lower), np.asarray(chain.upper)
    lo, hi = lower.astype(dt), upper.astype(dt)
    if lower.dtype.itemsize > dt.itemsize:
        lo = np.where(lo.astype(lower.dtype) < lower, np.nextafter(lo, dt.type(np.inf)), lo)
        hi = np.where(hi.astype(upper.dtype) > upper, np.nextafter(hi, dt.type(-np.inf)), hi)
    # an unlimited joint: its nominal range where finite (a floating base's +-1 m), else +-pi
    nlo = np.where(np.isfinite(lower), lower, -np.pi).astype(dt)
    nhi = np.where(np.isfinite(upper), upper, np.pi).astype(dt)
    slo = np.where(limited & np.isfinite(lo), lo, nlo).astype(dt)
    shi = np.where(limited & np.isfinite(hi), hi, nhi).astype(dt)
    return slo, shi


def start_range(chain: Chain, dtype):
    """``(lo, hi)``: the range of random starts, the limits (rounded inwards in a narrower
    dtype, :func:`jaxik.solvers.problem.inward_limits`); for unlimited joints their nominal
    range where it is finite (as :meth:`jaxik.Chain.nominal_limits`), else +-pi."""
    limited = np.asarray(chain.limited, bool)
    lower, upper = inward_limits(chain.lower, chain.upper, dtype)
    nlo, nhi = jnp.asarray(chain.lower).astype(dtype), jnp.asarray(chain.upper).astype(dtype)
    nlo = jnp.where(jnp.isfinite(nlo), nlo, -np.pi)
    nhi = jnp.where(jnp.isfinite(nhi), nhi, np.pi)
    return (jnp.where(limited & jnp.isfinite(lower), lower, nlo),
            jnp.where(limited & jnp.isfinite(upper), upper, nhi))
