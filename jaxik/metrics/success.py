"""Success criteria judged by the true pose error, never by a residual (thesis 6.1.10).

* :func:`thesis_criterion` / :func:`thesis_success`: every position coordinate within
  ``pos_tol`` (default 10 mm) and the angle between each pair of corresponding frame axes
  (``i, j, k``: the columns of the rotation matrices) within ``ang_tol_deg`` (default 1 degree);
* :func:`geodesic_criterion` / :func:`geodesic_success`: position error norm within ``pos_tol``
  and relative rotation angle (geodesic distance on SO(3)) within ``ang_tol_deg``.

Both broadcast over leading axes of ``(..., 4, 4)`` poses and return ``(...,)`` booleans;
tolerances may be arrays (they are traced under ``jit``, so changing them never recompiles).
Comparisons are inclusive ("should not exceed"). A NaN actual pose is simply unsuccessful; a
NaN target (when values are concrete) or a negative tolerance is a ``ValueError``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import rotations as rot
from .base import check_poses

__all__ = ["Criterion", "thesis_criterion", "thesis_success", "geodesic_criterion",
           "geodesic_success", "axis_angles"]


class Criterion(NamedTuple):
    """Result of a success criterion (a pytree): ``success`` (...,) booleans and the error
    values it was judged on (position in metres, angles in radians)."""

    success: jax.Array
    position_error: jax.Array
    orientation_error: jax.Array


def _check(T_actual, T_target, pos_tol, ang_tol_deg):
    Ta, Tt = check_poses(T_actual, T_target)
    if not isinstance(Tt, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(Tt))):
        raise ValueError("T_target contains NaN or infinite entries")
    for name, v in (("pos_tol", pos_tol), ("ang_tol_deg", ang_tol_deg)):
        if not isinstance(v, jax.core.Tracer):
            a = np.asarray(v, dtype=np.float64)
            if np.any(np.isnan(a)) or np.any(a < 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")
    return Ta, Tt


def axis_angles(R_actual, R_target):
    """Angles (..., 3) between corresponding frame axes (columns) of two rotations,
    ``atan2(|a_k x d_k|, a_k . d_k)`` (accurate near 0 and pi, unlike ``acos``)."""
    Ra = jnp.asarray(R_actual)
    Rt = jnp.asarray(R_target)
    a = jnp.swapaxes(Ra, -1, -2)  # rows = axes
    d = jnp.swapaxes(Rt, -1, -2)
    cr = jnp.cross(a, d)
    n2 = jnp.sum(cr * cr, -1)
    pos = n2 > 0
    s = jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    return jnp.arctan2(s, jnp.sum(a * d, -1))


def thesis_criterion(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0) -> Criterion:
    """Thesis 6.1.10: ``|x_a,k - x_d,k| <= pos_tol`` for k = x, y, z and
    ``angle(a_k, d_k) <= ang_tol_deg`` for the frame axes k = i, j, k.

    Returns :class:`Criterion` with ``position_error`` = per-coordinate absolute differences
    (..., 3) and ``orientation_error`` = per-axis angles (..., 3) in radians."""
    Ta, Tt = _check(T_actual, T_target, pos_tol, ang_tol_deg)
    dp = jnp.abs(Ta[..., :3, 3] - Tt[..., :3, 3])
    ang = axis_angles(Ta[..., :3, :3], Tt[..., :3, :3])
    tol_r = jnp.asarray(ang_tol_deg, Ta.dtype) * (math.pi / 180.0)
    ok = jnp.all(dp <= jnp.asarray(pos_tol, Ta.dtype)[..., None], -1) & \
        jnp.all(ang <= tol_r[..., None], -1)
    return Criterion(ok, dp, ang)


def thesis_success(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0):
    """Per-target booleans (...,) of :func:`thesis_criterion` (thesis 6.1.10)."""
    return thesis_criterion(T_actual, T_target, pos_tol, ang_tol_deg).success


def geodesic_criterion(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0) -> Criterion:
    """``|p_a - p_d| <= pos_tol`` and ``angle(R_a R_d^T) <= ang_tol_deg``. Returns
    :class:`Criterion` with ``position_error`` (...,) the distance in metres and
    ``orientation_error`` (...,) the relative rotation angle in radians."""
    Ta, Tt = _check(T_actual, T_target, pos_tol, ang_tol_deg)
    d = Ta[..., :3, 3] - Tt[..., :3, 3]
    d2 = jnp.sum(d * d, -1)
    pos = d2 > 0
    dist = jnp.where(pos, jnp.sqrt(jnp.where(pos, d2, 1.0)), 0.0)
    ang = rot.angle_between(Ta[..., :3, :3], Tt[..., :3, :3])
    tol_r = jnp.asarray(ang_tol_deg, Ta.dtype) * (math.pi / 180.0)
    ok = (dist <= jnp.asarray(pos_tol, Ta.dtype)) & (ang <= tol_r)
    return Criterion(ok, dist, ang)


def geodesic_success(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0):
    """Per-target booleans (...,) of :func:`geodesic_criterion`."""
    return geodesic_criterion(T_actual, T_target, pos_tol, ang_tol_deg).success
