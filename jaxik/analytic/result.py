"""Result types of the optimal redundancy resolution (:func:`jaxik.analytic.pr2.orr`) and the
small helpers its fixed-base and free-base loops share."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .closed_form import angle_diff

__all__ = ["ORRStatus", "ORRHistory", "ORRResult", "nearest", "objective_parts", "rot_z",
           "record"]


class ORRStatus:
    """Why :func:`orr` stopped (``ORRResult.status``)."""

    CONVERGED = 0        #: the objective fell by less than ``threshold`` in the last step
    MAX_ITERS = 1        #: ``max_iters`` steps taken
    NO_DESCENT = 2       #: the clamped step did not lower the objective (a minimum in reach)
    NO_FEASIBLE_STEP = 3  #: no step inside the limits (even after halving)
    INVALID_START = 4    #: ``phi0`` has no in-range solution


class ORRHistory(NamedTuple):
    """Per-iteration record: row 0 is the start, row ``i`` iteration ``i``; rows after
    ``iterations`` are NaN. ``phi (..., M+1[, 5])``, ``q (..., M+1, n)``, ``g (..., M+1)``,
    ``step (..., M+1[, 5])`` (the step that led to the row; 0 in row 0)."""

    phi: jax.Array
    q: jax.Array
    g: jax.Array
    step: jax.Array


class ORRResult(NamedTuple):
    """Result of :func:`orr`: the final ``phi``, joints ``q``, objective ``g``, the number of
    steps taken, :class:`ORRStatus` code and the :class:`ORRHistory`."""

    phi: jax.Array
    q: jax.Array
    g: jax.Array
    iterations: jax.Array
    status: jax.Array
    history: ORRHistory


def nearest(qs, ok, q_ref, limited):
    """The row of ``qs (B, n)`` with ``ok`` nearest ``q_ref``: ``(q, index, any ok)``."""
    d = angle_diff(qs, q_ref[None], limited)
    cost = jnp.where(ok, jnp.sum(d * d, -1), jnp.inf)
    i = jnp.argmin(cost)
    return qs[i], i, jnp.any(ok)


def objective_parts(g, q):
    """``(g(q), grad g(q), hess g(q))``."""
    return g(q), jax.grad(g)(q), jax.hessian(g)(q)


def rot_z(t):
    """Rotation about z by ``t`` (3x3)."""
    c, s = jnp.cos(t), jnp.sin(t)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def record(hist: ORRHistory, accept, i, row: ORRHistory) -> ORRHistory:
    """``hist`` with row ``i`` set to ``row`` where ``accept``."""
    return jax.tree_util.tree_map(lambda h, v: jnp.where(accept, h.at[i].set(v), h), hist, row)
