"""Pose residuals, error Jacobians and the success criteria used by the solvers.

The residual is any metric ``metric(T_actual, T_target) -> (m,)`` with a declared ``size``
(``jaxik.metrics``, selected by the thesis keys such as ``"DiCaCo+AxInPr(ijk)"``). The error
Jacobian ``J_e = d e / d q`` (thesis eq. 2.7) is obtained by forward-mode autodiff of the
metric along the exact pose derivatives ``dT/dq_j = ([w_j]x R, v_j)`` given by the geometric
Jacobian, i.e. the chain rule applied to ``metric(fk(q), T_target)`` without differentiating
through the kinematics a second time. ``tests/test_solvers.py`` checks it against
``jax.jacfwd`` of the composed function.

Success is never judged by the residual: :func:`pose_criterion` uses the true pose error of
the parts the metric declares (:func:`constrained_parts`), as DESIGN.md requires. Both are thin
wrappers around :mod:`jaxik.metrics.success`, the one success criterion of jaxik.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .. import metrics as _metrics
from ..metrics import success as _success
from ..kinematics import jacobian_lane

__all__ = [
    "resolve_metric",
    "metric_size",
    "error_jacobian",
    "pose_errors",
    "pose_criterion",
    "constrained_parts",
    "CRITERIA",
]

CRITERIA = _success.CRITERIA


@functools.lru_cache(maxsize=None)
def _resolve_key(key: str):
    return _metrics.get(key)


def resolve_metric(metric):
    """A metric key (``"DiCaCo+AxInPr(ijk)"``) or metric object -> a callable with ``.size``."""
    if isinstance(metric, str):
        return _resolve_key(metric)
    if callable(metric):
        if not hasattr(metric, "size"):
            raise ValueError("a metric object must declare its residual size as `.size`")
        return metric
    raise ValueError(f"metric must be a key string or a metric callable, got {metric!r}")


def metric_size(metric) -> int:
    return int(resolve_metric(metric).size)


# ---------------------------------------------------------------------- error Jacobian
def pose_tangents(T, J6):
    """``dT/dq_j`` (4, 4, n) from a pose ``T`` (4, 4) and its geometric Jacobian (6, n)."""
    R = T[:3, :3]
    v, w = J6[:3], J6[3:]
    # column c of [w]x R is w x R[:, c]
    r = R[:, :, None]            # (3, 3, 1): component, column
    wx, wy, wz = w[0][None, :], w[1][None, :], w[2][None, :]
    rx, ry, rz = r[0], r[1], r[2]  # (3(col), 1)
    dR = jnp.stack([wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx])  # (3, 3, n)
    n = J6.shape[1]
    top = jnp.concatenate([dR, v[:, None, :]], axis=1)  # (3, 4, n)
    return jnp.concatenate([top, jnp.zeros((1, 4, n), T.dtype)], axis=0)


def error_jacobian(metric, chain, q, T_target, ee: int = 0):
    """Residual, error Jacobian and pose at one configuration.

    Returns ``(e (m,), J_e (m, n), T (4, 4), J6 (6, n))`` where ``J_e = d metric(fk(q), T_d)/dq``
    (thesis eq. 2.7) and ``J6`` is the geometric Jacobian (eq. 2.4-2.5)."""
    metric = resolve_metric(metric)
    J6, T = jacobian_lane(chain, q, ee)
    f = lambda X: metric(X, T_target)  # noqa: E731
    e = f(T)
    dT = pose_tangents(T, J6)
    # one jvp per joint, unrolled: a vmap over the joint axis nested inside the caller's
    # vmap compiles to a pathological loop on CPU (measured ~100x slower)
    cols = [jax.jvp(f, (T,), (dT[:, :, j],))[1] for j in range(dT.shape[2])]
    Je = jnp.stack(cols, axis=1) if cols else jnp.zeros(e.shape + (0,), e.dtype)
    return e, Je, T, J6


# ---------------------------------------------------------------------- success criteria
def pose_errors(T, T_target):
    """True pose error: position distance (m) and rotation angle of ``R R_d^T`` (rad), both
    computed robustly (``atan2`` of the sine and cosine parts, accurate near 0 and pi);
    :func:`jaxik.metrics.success.pose_errors`."""
    return _success.pose_errors(T, T_target)


def constrained_parts(metric):
    """What the success criterion checks for ``metric`` (key or object): a
    :class:`jaxik.metrics.success.PoseMask` of the declared position coordinates and frame
    axes (:func:`jaxik.metrics.success.constraint_mask`; boolean arrays, traced when the
    metric's weights are). A metric that declares nothing, or a user-defined callable without
    a declaration, is judged on the full pose."""
    m = resolve_metric(metric)
    return _success.constraint_mask(m)


def _as_mask(parts):
    if isinstance(parts, _success.PoseMask):
        return parts
    try:
        check_p, check_r = (bool(p) for p in parts)
    except (TypeError, ValueError) as err:
        raise ValueError(f"parts must be a PoseMask (constrained_parts) or a pair of booleans "
                         f"(position, orientation), got {parts!r}") from err
    if not check_p and not check_r:  # never judged on nothing
        check_p = check_r = True
    return _success.PoseMask(jnp.full((3,), check_p), jnp.full((3,), check_r))


def pose_criterion(kind: str, T, T_target, pos_tol, rot_tol, parts=(True, True)):
    """Whether a pose meets the success criterion (``(...,)`` booleans).

    * ``"thesis"`` (section 6.1.10): every declared position coordinate within ``pos_tol`` (m)
      and the angle between each pair of declared frame axes within ``rot_tol`` (rad);
    * ``"geodesic"``: distance over the declared coordinates <= ``pos_tol`` and rotation (or
      pointing-axis) angle <= ``rot_tol`` (with 1e-6 / 1e-6 this is the strict criterion).

    ``parts``: the :class:`~jaxik.metrics.success.PoseMask` of :func:`constrained_parts`, or
    a pair ``(position, orientation)`` of booleans (``(False, False)`` means the full pose).
    :func:`jaxik.metrics.success.evaluate` does the work."""
    return _success.evaluate(kind, T, T_target, pos_tol, rot_tol, _as_mask(parts)).success
