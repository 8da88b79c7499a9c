"""The permission set of the PR2 arm's shoulder-pan angle (thesis 4.2.3, eqs. 4.53-4.63,
Algorithm 1) and the feasible step interval ``Delta`` (4.64-4.66).

Sets of intervals have a fixed number of slots (:class:`IntervalSet`) so that everything is
pure jax, batched over targets and usable under ``jit``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .closed_form import ArmParams, arm_params, bucket, pad_rows, wrist_target
from .jacobian import redundancy_jacobian

__all__ = ["permission_set", "IntervalSet", "step_interval", "feasible_step", "MERGE_GAP"]

_EPS = 1e-12
#: intervals of the permission set closer than this (rad) are merged: where two arcs of (4.61)
#: meet at ``sin = 1`` the rounding of ``asin`` near 1 leaves gaps of ~1e-7 rad
MERGE_GAP = 1e-6


class IntervalSet(NamedTuple):
    """Disjoint closed intervals in a fixed number of slots: ``bounds (..., K, 2)`` sorted by
    lower bound, unused slots NaN; ``count (...)`` the number in use."""

    bounds: jax.Array
    count: jax.Array

    def to_numpy(self) -> np.ndarray:
        """One set (no batch axes) as a ``(count, 2)`` numpy array."""
        b = np.asarray(self.bounds)
        if b.ndim != 2:
            raise ValueError(f"to_numpy needs a single set, got bounds of shape {b.shape}")
        return b[: int(self.count)]

    def contains(self, x):
        """Whether the points ``x (..., M)`` lie in the set (the leading axes broadcast
        against the set's batch shape): ``(..., M)``."""
        x = jnp.asarray(x)[..., :, None]
        lo, hi = self.bounds[..., None, :, 0], self.bounds[..., None, :, 1]
        return jnp.any((x >= lo) & (x <= hi), -1)


def _norm(lo, hi, K, gap=0.0):
    """Sort, merge overlapping or touching intervals (and those closer than ``gap``), keep
    ``K`` slots (empty: inf, -inf)."""
    lo, hi = lo.ravel(), hi.ravel()
    empty = ~(lo <= hi)
    lo = jnp.where(empty, jnp.inf, lo)
    hi = jnp.where(empty, -jnp.inf, hi)
    order = jnp.argsort(lo)
    lo, hi, empty = lo[order], hi[order], empty[order]
    cm = jax.lax.cummax(hi)
    prev = jnp.concatenate([jnp.full((1,), -jnp.inf, lo.dtype), cm[:-1]])
    start = ((lo > prev + gap) | (jnp.arange(lo.size) == 0)) & ~empty   # lo may be -inf
    n = lo.size
    gid = jnp.where(empty, n, jnp.cumsum(start) - 1)
    glo = jax.ops.segment_min(lo, gid, num_segments=n)
    ghi = jax.ops.segment_max(hi, gid, num_segments=n)
    if n < K:
        glo = jnp.concatenate([glo, jnp.full((K - n,), jnp.inf, lo.dtype)])
        ghi = jnp.concatenate([ghi, jnp.full((K - n,), -jnp.inf, lo.dtype)])
    return glo[:K], ghi[:K]


def _inter(A, B, K, gap=0.0):
    lo = jnp.maximum(A[0][:, None], B[0][None, :])
    hi = jnp.minimum(A[1][:, None], B[1][None, :])
    return _norm(lo, hi, K, gap)


def _xr(A, B):
    """Pairwise intersections of two unions of intervals, unsorted (empty: lo > hi)."""
    lo = jnp.maximum(A[0][:, None], B[0][None, :])
    hi = jnp.minimum(A[1][:, None], B[1][None, :])
    return lo.ravel(), hi.ravel()


def _box(lo, hi, dtype):
    return jnp.asarray([lo], dtype), jnp.asarray([hi], dtype)


def _sqi(a, b, c):
    """``{x : a x^2 + b x + c >= 0}`` as two intervals (thesis SQI)."""
    inf = jnp.inf
    disc = b * b - 4 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    a_s = jnp.where(a == 0, 1.0, a)
    r1 = (-b - sq) / (2 * a_s)
    r2 = (-b + sq) / (2 * a_s)
    rl, rh = jnp.minimum(r1, r2), jnp.maximum(r1, r2)
    b_s = jnp.where(b == 0, 1.0, b)
    x0 = -c / b_s
    # linear
    lin_lo = jnp.where(b > 0, x0, jnp.where(b < 0, -inf, jnp.where(c >= 0, -inf, inf)))
    lin_hi = jnp.where(b > 0, inf, jnp.where(b < 0, x0, jnp.where(c >= 0, inf, -inf)))
    # a > 0: everything when disc < 0, else (-inf, rl] | [rh, inf)
    pos = (jnp.where(disc < 0, -inf, -inf), jnp.where(disc < 0, inf, rl),
           jnp.where(disc < 0, inf, rh), jnp.where(disc < 0, -inf, inf))
    # a < 0: empty when disc < 0, else [rl, rh]
    neg = (jnp.where(disc < 0, inf, rl), jnp.where(disc < 0, -inf, rh), inf, -inf)
    lin = (lin_lo, lin_hi, inf, -inf)
    sel = [jnp.where(a > 0, pp, jnp.where(a < 0, nn, ll)) for pp, nn, ll in zip(pos, neg, lin)]
    return jnp.stack([sel[0], sel[2]]), jnp.stack([sel[1], sel[3]])


def _contains_mod(lo, hi, x0, period):
    k = jnp.ceil((lo - x0) / period)
    return x0 + k * period <= hi


def _cos_image(lo, hi):
    """Image of cos over [lo, hi]."""
    full = hi - lo >= 2 * np.pi
    cl, ch = jnp.cos(lo), jnp.cos(hi)
    mx = jnp.where(full | _contains_mod(lo, hi, 0.0, 2 * np.pi), 1.0, jnp.maximum(cl, ch))
    mn = jnp.where(full | _contains_mod(lo, hi, np.pi, 2 * np.pi), -1.0, jnp.minimum(cl, ch))
    return mn, mx


def _imul(c, lo, hi):
    return jnp.minimum(c * lo, c * hi), jnp.maximum(c * lo, c * hi)


def _iadd(*ivs):
    return sum(i[0] for i in ivs), sum(i[1] for i in ivs)


def _sa(x):
    """Map into (-pi, pi] (Algorithm 1's SA)."""
    y = x - 2 * np.pi * jnp.floor((x + np.pi) / (2 * np.pi))
    return jnp.where(y <= -np.pi, y + 2 * np.pi, y)


def _arc(x, y):
    """[x, y] (0 <= y - x <= 2 pi) on the circle as two intervals in [-pi, pi] (SI)."""
    X = _sa(x)
    Y = X + (y - x)
    wraps = Y > np.pi
    lo = jnp.stack([X, jnp.where(wraps, -np.pi, jnp.inf)])
    hi = jnp.stack([jnp.minimum(Y, np.pi), jnp.where(wraps, Y - 2 * np.pi, -jnp.inf)])
    return lo, hi


def _permission_single(R, p, P: ArmParams, K: int):
    dt = p.dtype
    a0, d2, d4 = P.a0, P.d2, P.d4
    px, py, z = p[0], p[1], p[2]
    r = jnp.sqrt(px * px + py * py)
    psi = jnp.arctan2(px, py)
    rho2 = jnp.dot(p, p)
    l2 = d2 * d2 + d4 * d4 - a0 * a0
    r_s = jnp.where(r > _EPS, r, 1.0)
    alpha = -(d2 / a0) ** 2
    beta = (rho2 - l2) * d2 / (d4 * a0 * a0)
    gamma = (r / d4) ** 2 - ((rho2 - l2) / (2 * a0 * d4)) ** 2
    A = jnp.array([[alpha * d4 ** 2, d4 * (d4 * beta - 2 * d2), -d2 ** 2 + d4 ** 2 * (gamma - 1)],
                   [0.0 * z, 2 * z * d4, 2 * z * d2],
                   [-d4 ** 2 * (1 + alpha), -beta * d4 ** 2, -z * z - d4 ** 2 * (gamma - 1)]])
    lo, hi = P.lower, P.upper
    lam = _cos_image(lo[1], hi[1])                          # cos over Theta1
    c2l, c2h = _cos_image(2 * lo[1], 2 * hi[1])
    lam2 = (0.5 * (1 + c2l), 0.5 * (1 + c2h))               # cos^2 over Theta1
    cols = [_iadd(_imul(A[0, j], *lam2), _imul(A[1, j], *lam), (A[2, j], A[2, j]))
            for j in range(3)]
    (al, ah), (bl, bh), (gl, gh) = cols
    # every set below is a union of (possibly overlapping) intervals; intersections distribute
    # over the unions, so only the final result is sorted and merged (one sort per target)
    # V1 (4.57)
    v1a = _xr(_xr(_sqi(-al, -bl, -gl), _sqi(ah, bh, gh)), _box(0.0, 1.0, dt))
    v1b = _xr(_xr(_sqi(-al, -bh, -gl), _sqi(ah, bl, gh)), _box(-1.0, 0.0, dt))
    V1 = (jnp.concatenate([v1a[0], v1b[0]]), jnp.concatenate([v1a[1], v1b[1]]))
    # V2 (4.58-4.60): sin^2 over Theta2
    c22l, c22h = _cos_image(2 * lo[2], 2 * hi[2])
    wl, wh = 0.5 * (1 - c22h), 0.5 * (1 - c22l)
    V2 = _xr(_xr(_sqi(alpha + wl, beta, gamma - wl), _sqi(-alpha - wh, -beta, wh - gamma)),
             _box(-1.0, 1.0, dt))
    V3 = _cos_image(lo[3], hi[3])
    V = _xr(_xr(V1, V2), (V3[0][None], V3[1][None]))
    # U_i = [a - b v_h, a - b v_l] (b > 0), clipped to [-1, 1]; zeta = asin
    a = (rho2 - l2) / (2 * a0 * r_s)
    b = d2 * d4 / (a0 * r_s)
    ul, uh = a - b * V[1], a - b * V[0]
    nonempty = (V[0] <= V[1]) & (ul <= 1) & (uh >= -1)
    zl = jnp.arcsin(jnp.clip(ul, -1, 1))
    zh = jnp.arcsin(jnp.clip(uh, -1, 1))
    arcs_lo, arcs_hi = [], []
    for x, y in ((zl - psi, zh - psi), (np.pi - zh - psi, np.pi - zl - psi)):
        alo, ahi = jax.vmap(_arc)(x, y)
        arcs_lo.append(jnp.where(nonempty[:, None], alo, jnp.inf))
        arcs_hi.append(jnp.where(nonempty[:, None], ahi, -jnp.inf))
    clo = jnp.concatenate([a.ravel() for a in arcs_lo])
    chi = jnp.concatenate([a.ravel() for a in arcs_hi])
    # copies one turn up and down: Theta0 may extend beyond [-pi, pi]
    slo = jnp.concatenate([clo - 2 * np.pi, clo, clo + 2 * np.pi])
    shi = jnp.concatenate([chi - 2 * np.pi, chi, chi + 2 * np.pi])
    circle = (slo, shi)
    # target on the shoulder-pan axis (r = 0): phi does not enter c3; keep Theta0 when V is
    # not empty
    anyv = jnp.any(V[0] <= V[1])
    circle = (jnp.where(r > _EPS, circle[0], jnp.where(anyv, -jnp.inf, jnp.inf)),
              jnp.where(r > _EPS, circle[1], jnp.where(anyv, jnp.inf, -jnp.inf)))
    out = _inter(circle, (lo[0][None], hi[0][None]), K, MERGE_GAP)
    lo_o, hi_o = out
    used = lo_o <= hi_o
    bounds = jnp.stack([jnp.where(used, lo_o, jnp.nan), jnp.where(used, hi_o, jnp.nan)], -1)
    return bounds, jnp.sum(used).astype(jnp.int32)


def permission_set(T, *, chain=None, frame: str = "wrist", max_intervals: int = 8) -> IntervalSet:
    """The permission set ``Phi`` of the shoulder-pan angle for targets ``T (..., 4, 4)``
    (thesis 4.2.3, eqs. 4.53-4.63, Algorithm 1, with the spec's corrections: the sign choice
    ``x if z > 0 else y``, the swapped bounds of the printed ``alpha_h`` and of ``U_i``).

    A necessary condition: for ``phi`` outside the set no solution has ``theta0 .. theta3``
    inside the chain's limits; inside it a solution may exist (the exactly feasible set is a
    subset). Returns an :class:`IntervalSet` with at most ``max_intervals`` intervals (radians,
    inside ``Theta0``) per target."""
    if isinstance(max_intervals, bool) or not isinstance(max_intervals, (int, np.integer)) \
            or max_intervals < 1:
        raise ValueError(f"max_intervals must be a positive integer, got {max_intervals!r}")
    R, p = wrist_target(T, chain=chain, frame=frame)
    P = arm_params(chain, p.dtype)
    lead = p.shape[:-1]
    Rf, pf = R.reshape(-1, 3, 3), p.reshape(-1, 3)
    n, K = pf.shape[0], int(max_intervals)
    if n == 0:
        return IntervalSet(jnp.zeros(lead + (K, 2), p.dtype), jnp.zeros(lead, jnp.int32))
    B = bucket(n)
    b, c = _permission_batch(pad_rows(Rf, B), pad_rows(pf, B), P, K=K)
    return IntervalSet(b[:n].reshape(lead + (K, 2)), c[:n].reshape(lead))


@functools.partial(jax.jit, static_argnames=("K",))
def _permission_batch(R, p, P: ArmParams, *, K: int):
    return jax.vmap(lambda a, x: _permission_single(a, x, P, K))(R, p)


# ---------------------------------------------------------------------- feasible step
def step_interval(q, J, lower, upper, limited, *, max_step=None):
    """Feasible interval of ``dphi`` (4.64-4.66) from the linearisation ``q + J dphi``:
    ``Delta_i = [(lo_i - q_i) / J_i, (hi_i - q_i) / J_i]`` (swapped when ``J_i < 0``) for limited
    joints, and ``|J_i dphi| <= max_step_i`` (speed limit times the time step; unlimited
    joints get only this one) when given. Returns ``(lo, hi)``; single problem, ``q`` / ``J``
    of the same shape ``(n,)`` or ``(n, r)`` with ``dphi`` along a direction (see orr)."""
    Js = jnp.where(J == 0, 1.0, J)
    a = (lower - q) / Js
    b = (upper - q) / Js
    lo_i = jnp.where(J > 0, a, b)
    hi_i = jnp.where(J > 0, b, a)
    use = limited & (J != 0)
    lo = jnp.max(jnp.where(use, lo_i, -jnp.inf))
    hi = jnp.min(jnp.where(use, hi_i, jnp.inf))
    if max_step is not None:
        ms = jnp.broadcast_to(jnp.asarray(max_step, q.dtype), q.shape)
        aj = jnp.abs(J)
        lim = jnp.where(aj > 0, ms / jnp.where(aj > 0, aj, 1.0), jnp.inf)
        lo = jnp.maximum(lo, -jnp.min(lim))
        hi = jnp.minimum(hi, jnp.min(lim))
    return lo, hi


def feasible_step(T, q, *, chain=None, frame: str = "wrist", max_step=None, permission=None):
    """The feasible step interval ``Delta = Delta_{1-6} & Delta_0`` (4.64-4.66) of ``dphi``
    at the solution ``q (..., 7)`` for targets ``T``: ``(lo (...), hi (...))``. ``Delta_0`` is
    the permission-set interval holding ``phi = q[..., 0]`` (computed when ``permission`` is
    None); ``max_step``: per-joint speed limit times time step (rad), optional."""
    P = arm_params(chain, jnp.result_type(q, float))
    J = redundancy_jacobian(T, q, chain=chain, frame=frame)
    q = jnp.asarray(q, J.dtype)
    if permission is None:
        permission = permission_set(T, chain=chain, frame=frame)
    lead = J.shape[:-1]
    bounds = jnp.broadcast_to(permission.bounds, lead + permission.bounds.shape[-2:])
    ms = jnp.full((7,), jnp.inf, J.dtype) if max_step is None else \
        jnp.broadcast_to(jnp.asarray(max_step, J.dtype), (7,))
    lo, hi = _delta_batch(jnp.broadcast_to(q, lead + (7,)).reshape(-1, 7), J.reshape(-1, 7),
                          bounds.reshape(-1, bounds.shape[-2], 2), ms, P)
    return lo.reshape(lead), hi.reshape(lead)


@jax.jit
def _delta_batch(q, J, b, ms, P: ArmParams):
    fn = lambda qq, jj: step_interval(qq, jj, P.lower, P.upper, P.limited,  # noqa: E731
                                      max_step=ms)
    lo, hi = jax.vmap(fn)(q, J)
    phi = q[:, 0]
    inside = (phi[:, None] >= b[..., 0]) & (phi[:, None] <= b[..., 1])
    l0 = jnp.max(jnp.where(inside, b[..., 0], -jnp.inf), -1) - phi
    h0 = jnp.min(jnp.where(inside, b[..., 1], jnp.inf), -1) - phi
    none = ~jnp.any(inside, -1)
    lo = jnp.where(none, 0.0, jnp.maximum(lo, l0))
    hi = jnp.where(none, 0.0, jnp.minimum(hi, h0))
    return lo, hi
