"""Redundancy resolution objectives (thesis 3.3.1-3.3.2).

Each objective is a small pytree (array parameters, static structure) that supplies

* ``motion(ctx)``: the desired virtual-joint correction ``dtheta~`` that the gradient
  projection method projects onto the null space of the error Jacobian (eq. 3.34-3.35,
  and eq. 3.52 in the virtual joint space, where ``grad_theta g = A grad_q g``);
* ``gradient(ctx)``: ``dg/dq`` (used for the gradient-based weights of the GWPI, 3.3.2);
* ``value(chain, q)``: the scalar cost (used as a weighted penalty term by the
  optimisation-based solvers, section 3.1 "OBS": "feasibility constraints can be embedded as
  weighted terms in the objective function").

Objectives to *minimise* move along ``-gain * grad``; :class:`Manipulability` is *maximised*
and moves along ``+gain * grad`` (3.3.1.1, ``k_0 > 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics import ee_pose_lane, jacobian_lane
from .linalg import damped_solve, dsum, manipulability
from .residual import error_jacobian, resolve_metric

__all__ = [
    "JointMidrange",
    "ZghalCost",
    "Manipulability",
    "EllipsoidObstacles",
    "SecondaryTask",
    "Context",
    "gwpi_weights",
    "OBJECTIVES",
]


class Context(NamedTuple):
    """What an objective may look at for one lane at one iteration."""

    chain: Any
    q: Any          # actual joints (n,)
    a: Any          # VJM multipliers diag(A) (n,), ones without mapping
    T: Any          # end-effector pose (4, 4)
    J6: Any         # geometric Jacobian of the end-effector (6, n)
    lo: Any         # lower limits, 0 where not limited (n,)
    hi: Any         # upper limits, 0 where not limited (n,)
    mask: Any       # limited joints (n,) bool


def _register(cls, data, meta=()):
    jax.tree_util.register_dataclass(cls, data_fields=list(data), meta_fields=list(meta))
    return cls


def _limits(chain, dtype):
    lim = np.asarray(chain.limited, dtype=bool)
    m = jnp.asarray(lim)
    lo = jnp.where(m, jnp.asarray(chain.lower).astype(dtype), 0.0)
    hi = jnp.where(m, jnp.asarray(chain.upper).astype(dtype), 0.0)
    return lo, hi, m


# ---------------------------------------------------------------------- joint limits
class _JointLimitCost:
    """Shared part of the joint-limit costs: ``_grad(q, lo, hi, mask)`` gives dg/dq; the
    self-motion is ``-gain * a * grad`` (``a``: joint-map multipliers, 1 without mapping)."""

    def gradient(self, ctx: Context):
        return self._grad(ctx.q, ctx.lo, ctx.hi, ctx.mask)

    def motion(self, ctx: Context):
        return -self.gain * ctx.a * self.gradient(ctx)


@dataclass(frozen=True)
class JointMidrange(_JointLimitCost):
    """Liegeois' joint mid-range cost (eq. 3.36):
    ``g(q) = 1/(2n) sum_j ((q_j - qbar_j) / (q_hj - q_lj))^2`` over the limited joints."""

    gain: Any = 1.0
    kind = "midrange"

    def _grad(self, q, lo, hi, m):
        n = q.shape[0]
        rng = jnp.where(m, hi - lo, 1.0)
        rng = jnp.where(rng > 0, rng, 1.0)
        g = (q - 0.5 * (hi + lo)) / (n * rng * rng)
        return jnp.where(m, g, 0.0)


    def value(self, chain, q):
        lo, hi, m = _limits(chain, q.dtype)
        n = q.shape[0]
        rng = jnp.where(m & (hi > lo), hi - lo, 1.0)
        d = jnp.where(m, (q - 0.5 * (hi + lo)) / rng, 0.0)
        return dsum(d * d) / (2 * n)


@dataclass(frozen=True)
class ZghalCost(_JointLimitCost):
    """Zghal's joint-limit cost (eq. 3.37):
    ``g(q) = 1/4 sum_j (q_hj - q_lj)^2 / ((q_hj - q_j)(q_j - q_lj))``, infinite at the limits.

    The gradient is evaluated in closed form,
    ``dg/dq_j = (q_hj - q_lj)^2 (2 q_j - q_hj - q_lj) / (4 ((q_hj - q_j)(q_j - q_lj))^2)``,
    with the squared denominator bounded below, so that it stays finite at and beyond the
    limits and still points back into the range (the raw formula changes sign outside)."""

    gain: Any = 1.0
    kind = "zghal"

    def _grad(self, q, lo, hi, m):
        rng = jnp.where(m, hi - lo, 1.0)
        den = (hi - q) * (q - lo)
        floor = (1e-6 * rng * rng) ** 2
        g = rng * rng * (2.0 * q - hi - lo) / (4.0 * jnp.maximum(den * den, floor))
        return jnp.where(m, g, 0.0)


    def value(self, chain, q):
        lo, hi, m = _limits(chain, q.dtype)
        rng = jnp.where(m, hi - lo, 1.0)
        den = jnp.where(m, (hi - q) * (q - lo), 1.0)
        den = jnp.maximum(den, 1e-6 * rng * rng)
        return dsum(jnp.where(m, 0.25 * rng * rng / den, 0.0))


# ---------------------------------------------------------------------- singularities
def _manipulability(chain, q, ee):
    """``det(J J^T)`` of the geometric Jacobian (eq. 3.24; for n < 6 ``det(J^T J)``),
    computed as the squared product of the Cholesky pivots."""
    return manipulability(jacobian_lane(chain, q, ee)[0])


@dataclass(frozen=True)
class Manipulability:
    """Singularity avoidance by maximising the manipulability index (3.3.1.1, eq. 3.24)
    ``det(J J^T)``; its gradient (second derivatives of the kinematics) comes from autodiff."""

    gain: Any = 1.0
    ee: int = field(default=0, metadata=dict(static=True))
    kind = "manipulability"

    def gradient(self, ctx: Context):
        return -jax.grad(_manipulability, argnums=1)(ctx.chain, ctx.q, self.ee)

    def motion(self, ctx: Context):
        return -self.gain * ctx.a * self.gradient(ctx)  # = +gain * a * grad(det)

    def value(self, chain, q):
        return -_manipulability(chain, q, self.ee)


# ---------------------------------------------------------------------- obstacles
@dataclass(frozen=True)
class EllipsoidObstacles:
    """End-effector avoidance of ellipsoidal obstacles (3.3.1.3):
    ``f_k(q) = (x(q) - c_k)^T A_k (x(q) - c_k)`` (``f_k = 1`` on the ellipsoid) and
    ``g(q) = sum_{k in P} 1 / sqrt(ln(w_k f_k(q)))`` over the critical obstacles
    ``P = {k : f_k < threshold}``. ``w_k`` sets the safety margin (``w_k f_k = 1`` is the
    boundary where g is infinite); ``ln(w_k f_k)`` is bounded below by ``1e-6`` so that g and
    its gradient stay finite inside the margin, where the gradient still points outwards.

    ``centers`` (K, 3), ``shapes`` (K, 3, 3) symmetric positive definite, ``weights`` (K,),
    ``threshold`` scalar or (K,)."""

    centers: Any
    shapes: Any
    weights: Any = 1.0
    threshold: Any = 4.0
    gain: Any = 1.0
    kind = "obstacles"

    def _terms(self, x):
        c = jnp.asarray(self.centers, x.dtype).reshape(-1, 3)
        A = jnp.asarray(self.shapes, x.dtype).reshape(-1, 3, 3)
        d = x[None, :] - c                                    # (K, 3)
        Ad = dsum(A * d[:, None, :], axis=-1)
        f = dsum(d * Ad, axis=-1)                          # (K,)
        w = jnp.broadcast_to(jnp.asarray(self.weights, x.dtype), f.shape)
        crit = f < jnp.broadcast_to(jnp.asarray(self.threshold, x.dtype), f.shape)
        L = jnp.maximum(jnp.log(jnp.maximum(w * f, 1e-30)), 1e-6)
        return f, Ad, L, crit

    def gradient(self, ctx: Context):
        x = ctx.T[:3, 3]
        f, Ad, L, crit = self._terms(x)
        # d/dx [L^-1/2] = -1/2 L^-3/2 * (1/f) * 2 A d
        coef = jnp.where(crit, -(L ** -1.5) / jnp.maximum(f, 1e-30), 0.0)
        gx = dsum(coef[:, None] * Ad, axis=0)
        return dsum(ctx.J6[:3] * gx[:, None], axis=0)

    def motion(self, ctx: Context):
        return -self.gain * ctx.a * self.gradient(ctx)

    def value_at(self, x):
        f, Ad, L, crit = self._terms(x)
        return dsum(jnp.where(crit, L ** -0.5, 0.0))

    def value(self, chain, q):
        p = ee_pose_lane(chain, q, 0)[:3, 3]
        return self.value_at(jnp.stack(p))


# ---------------------------------------------------------------------- second task
@dataclass(frozen=True)
class SecondaryTask:
    """A second-priority task (3.3.1.4, eq. 3.38-3.39): ``dtheta~ = -gain (J_eC A)^+ e_C``
    for end-effector ``ee`` reaching ``target`` (4x4) under the residual ``metric``
    (default position only, ``"DiCaCo"``). With the gradient projection this gives eq. 3.39,
    ``dq = -k J^+ e - (I - J^+ J) J_eC^+ e_C``."""

    target: Any
    gain: Any = 1.0
    ee: int = field(default=0, metadata=dict(static=True))
    metric: str = field(default="DiCaCo", metadata=dict(static=True))
    kind = "task"

    def motion(self, ctx: Context):
        T_c = jnp.asarray(self.target, ctx.q.dtype)
        e, Je, _, _ = error_jacobian(self.metric, ctx.chain, ctx.q, T_c, self.ee)
        JA = Je * ctx.a[None, :]
        return -self.gain * damped_solve(JA, e, jnp.zeros((), e.dtype))

    def gradient(self, ctx: Context):
        T_c = jnp.asarray(self.target, ctx.q.dtype)
        e, Je, _, _ = error_jacobian(self.metric, ctx.chain, ctx.q, T_c, self.ee)
        return dsum(Je * e[:, None], axis=0)

    def value(self, chain, q):
        T = ee_pose_lane(chain, q, self.ee)
        e = resolve_metric(self.metric)(T, jnp.asarray(self.target, q.dtype))
        return 0.5 * dsum(e * e)


_register(JointMidrange, ["gain"])
_register(ZghalCost, ["gain"])
_register(Manipulability, ["gain"], ["ee"])
_register(EllipsoidObstacles, ["centers", "shapes", "weights", "threshold", "gain"])
_register(SecondaryTask, ["target", "gain"], ["ee", "metric"])

OBJECTIVES = (JointMidrange, ZghalCost, Manipulability, EllipsoidObstacles, SecondaryTask)


# ---------------------------------------------------------------------- GWPI weights
def gwpi_weights(grad_a, prev_abs):
    """Gradient-based weights of the weighted pseudo-inverse (3.3.2; in the virtual space
    eq. 3.51 uses ``a_j dg/dq_j``): ``w_j = 1 + |a_j dg/dq_j|`` when that magnitude is not
    decreasing (``Delta|.| >= 0``), else 1. Returns ``(w, |a dg/dq|)``."""
    cur = jnp.abs(grad_a)
    w = jnp.where(cur - prev_abs >= 0, 1.0 + cur, 1.0)
    return w, cur
