"""Clamped cubic splines through uniformly sampled joint trajectories (thesis 1.3.1: "the
projected points can be then connected via a spline ... the feasibility of the middle points in
the generated path must be considered").

A cubic spline on knots ``t_k = k h`` is fixed by the knot values ``q_k`` and its second
derivatives ``M_k`` (the "moments"): on ``[t_k, t_k+1]`` with ``s = t - t_k``

    q(t)   = M_k (h-s)^3/(6h) + M_k+1 s^3/(6h) + (q_k/h - M_k h/6)(h-s) + (q_k+1/h - M_k+1 h/6) s
    q'(t)  = -M_k (h-s)^2/(2h) + M_k+1 s^2/(2h) + (q_k+1 - q_k)/h - (M_k+1 - M_k) h/6
    q''(t) = (M_k (h-s) + M_k+1 s) / h

The moments solve the tridiagonal system ``M_k-1 + 4 M_k + M_k+1 = 6 (q_k+1 - 2 q_k + q_k-1)/h^2``
with the clamped end conditions ``q'(t_0) = v0``, ``q'(t_N) = vN``. The system's matrix depends
on the number of knots only, so the Thomas algorithm's elimination coefficients are computed
once in numpy and the data-dependent sweeps are two ``lax.scan`` (differentiable, batched by
``vmap``).

Because ``q''`` is linear on each interval, ``max |q''|`` over the whole spline is ``max |M_k|``
(checked at the samples exactly); ``q'`` is quadratic on each interval, so its maximum is at an
end or at the vertex ``q''(s*) = 0``: :func:`max_speed` evaluates all three (the samples, and the
extremum between them), not just a grid.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["moments", "evaluate", "max_speed", "max_acceleration"]


@functools.lru_cache(maxsize=64)
def _sweep_coefficients(n: int):
    """Thomas-algorithm coefficients for the clamped system of ``n`` knots (n >= 2):
    diagonal (2, 4, ..., 4, 2), off-diagonals 1. Returns ``(cp, den)`` with
    ``d'_k = (d_k - d'_k-1) / den_k`` and ``x_k = d'_k - cp_k x_k+1``."""
    b = np.full(n, 4.0)
    b[0] = b[-1] = 2.0
    cp = np.zeros(n)
    den = np.zeros(n)
    den[0] = b[0]
    cp[0] = 1.0 / b[0]
    for k in range(1, n):
        den[k] = b[k] - cp[k - 1]
        cp[k] = 1.0 / den[k] if k < n - 1 else 0.0
    return cp, den


def moments(q, h, v0=None, vN=None):
    """Second derivatives ``M (N, ...)`` at the knots of the clamped cubic spline through
    ``q (N, ...)`` (knot spacing ``h``, end velocities ``v0``, ``vN`` of shape ``q[0]``,
    default zero). Needs N >= 2."""
    q = jnp.asarray(q)
    n = q.shape[0]
    if n < 2:
        raise ValueError(f"a spline needs at least 2 samples, got {n}")
    zero = jnp.zeros_like(q[0])
    v0 = zero if v0 is None else jnp.asarray(v0, q.dtype)
    vN = zero if vN is None else jnp.asarray(vN, q.dtype)
    d = jnp.zeros_like(q)
    inner = 6.0 * (q[2:] - 2.0 * q[1:-1] + q[:-2]) / (h * h)
    d = d.at[1:-1].set(inner)
    d = d.at[0].set(6.0 / h * ((q[1] - q[0]) / h - v0))
    d = d.at[-1].set(6.0 / h * (vN - (q[-1] - q[-2]) / h))
    cp_np, den_np = _sweep_coefficients(n)
    cp = jnp.asarray(cp_np, q.dtype)
    den = jnp.asarray(den_np, q.dtype)
    bshape = (n,) + (1,) * (q.ndim - 1)
    cp = cp.reshape(bshape)
    den = den.reshape(bshape)

    def fwd(prev, x):
        dk, dn = x
        cur = (dk - prev) / dn
        return cur, cur

    first = d[0] / den[0]
    _, rest = jax.lax.scan(fwd, first, (d[1:], den[1:]))
    dp = jnp.concatenate([first[None], rest], 0)

    def bwd(nxt, x):
        dpk, cpk = x
        cur = dpk - cpk * nxt
        return cur, cur

    last = dp[-1]
    _, xs = jax.lax.scan(bwd, last, (dp[:-1], cp[:-1]), reverse=True)
    return jnp.concatenate([xs, last[None]], 0)


def evaluate(q, M, h, t):
    """Value, first and second derivative of the spline ``(q, M)`` (knots ``k h``) at the times
    ``t (T,)``; returns three ``(T, ...)`` arrays. Times outside ``[0, (N-1) h]`` are clamped."""
    q = jnp.asarray(q)
    n = q.shape[0]
    t = jnp.clip(jnp.asarray(t, q.dtype), 0.0, (n - 1) * h)
    k = jnp.clip(jnp.floor(t / h).astype(jnp.int32), 0, n - 2)
    s = (t - k * h).reshape((-1,) + (1,) * (q.ndim - 1))
    qk, qn, Mk, Mn = q[k], q[k + 1], M[k], M[k + 1]
    r = h - s
    val = (Mk * r ** 3 + Mn * s ** 3) / (6 * h) + (qk / h - Mk * h / 6) * r + (qn / h - Mn * h / 6) * s
    vel = (-Mk * r * r + Mn * s * s) / (2 * h) + (qn - qk) / h - (Mn - Mk) * h / 6
    acc = (Mk * r + Mn * s) / h
    return val, vel, acc


def knot_velocities(q, M, h):
    """``q'(t_k)`` at every knot ``(N, ...)``."""
    dq = (q[1:] - q[:-1]) / h
    left = dq - (2 * M[:-1] + M[1:]) * h / 6        # q'(t_k) from interval k
    last = dq[-1:] + (M[-2:-1] + 2 * M[-1:]) * h / 6  # q'(t_N) from the last interval
    return jnp.concatenate([left, last], 0)


def max_speed(q, M, h):
    """Exact ``max |q'(t)|`` over the whole spline, per joint ``(...)``: at the knots and at
    the vertex of each interval's quadratic, where ``q''`` changes sign."""
    v = knot_velocities(q, M, h)
    Mk, Mn = M[:-1], M[1:]
    diff = Mk - Mn
    safe = jnp.where(diff == 0, 1.0, diff)
    sv = jnp.clip(h * Mk / safe, 0.0, h)                      # vertex s* (clamped to the interval)
    sv = jnp.where((Mk * Mn < 0), sv, 0.0)
    r = h - sv
    dq = (q[1:] - q[:-1]) / h
    vv = (-Mk * r * r + Mn * sv * sv) / (2 * h) + dq - (Mn - Mk) * h / 6
    return jnp.maximum(jnp.max(jnp.abs(v), 0), jnp.max(jnp.abs(vv), 0))


def max_acceleration(M):
    """Exact ``max |q''(t)|`` over the spline per joint: ``max_k |M_k|``."""
    return jnp.max(jnp.abs(M), 0)
