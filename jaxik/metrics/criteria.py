"""The success criteria of jaxik: judged on the true pose error, on exactly the parts of the
pose a :class:`~jaxik.metrics.masks.PoseMask` selects (what the metric declares).

Two criteria (``kind``, :data:`CRITERIA`):

* ``"thesis"`` (thesis 6.1.10): ``|x_a,c - x_d,c| <= pos_tol`` for each declared coordinate
  ``c`` and ``angle(a_k, d_k) <= rot_tol`` for each declared frame axis ``k`` (all three for
  the full rotation);
* ``"geodesic"``: the norm of the declared coordinate differences (the distance when all three
  are declared) ``<= pos_tol``, and the rotation angle of ``R_a R_d^T`` (full rotation) or the
  angle of the pointing axis ``<= rot_tol``.

Angles are computed as ``atan2(|sin|, cos)`` (accurate near 0 and pi; ``arccos`` of a dot
product or of the trace loses half the digits near 0). Comparisons are inclusive and against
the tolerance minus the dtype's rounding margin (:func:`jaxik.metrics.tolerances.error_margin`);
a non-finite actual pose is unsuccessful. :func:`evaluate` is the traced core (radians, no
validation); :func:`success_criterion`, :func:`thesis_criterion` and
:func:`geodesic_criterion` validate their inputs (the last two take degrees, as 6.1.10 states
its precision).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import rotations as rot
from .base import check_poses
from .masks import PoseMask, full_mask, mask_for, metric_frames
from .tolerances import error_margin

__all__ = ["CRITERIA", "Criterion", "axis_angles", "pose_errors", "evaluate",
           "success_criterion", "thesis_criterion", "thesis_success", "geodesic_criterion",
           "geodesic_success", "margined_tolerances"]

CRITERIA = ("thesis", "geodesic")


class Criterion(NamedTuple):
    """Result of a success criterion (a pytree): ``success`` (...,) booleans and the errors of
    the declared parts it was judged on (metres and radians; undeclared parts are 0).

    ``"thesis"``: ``position_error`` per coordinate (..., [n,] 3), ``orientation_error`` per
    axis (..., [n,] 3). ``"geodesic"``: ``position_error`` the distance over the declared
    coordinates (..., [n]), ``orientation_error`` the rotation angle (full rotation) or the
    pointing-axis angle (..., [n])."""

    success: jax.Array
    position_error: jax.Array
    orientation_error: jax.Array


def _safe_norm(x):
    n2 = rot.fsum(x * x, -1)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def axis_angles(R_actual, R_target):
    """Angles (..., 3) between corresponding frame axes (columns) of two rotations,
    ``atan2(|a_k x d_k|, a_k . d_k)`` (accurate near 0 and pi, unlike ``acos``)."""
    Ra = jnp.asarray(R_actual)
    Rt = jnp.asarray(R_target)
    a = jnp.swapaxes(Ra, -1, -2)  # rows = axes
    d = jnp.swapaxes(Rt, -1, -2)
    return jnp.arctan2(_safe_norm(jnp.cross(a, d)), rot.fsum(a * d, -1))


def pose_errors(T, T_target):
    """True pose error of ``(..., 4, 4)`` poses: position distance (m) and rotation angle of
    ``R R_d^T`` (rad), both robust (``atan2`` of the sine and cosine parts)."""
    T = jnp.asarray(T)
    T_target = jnp.asarray(T_target)
    dist = _safe_norm(T[..., :3, 3] - T_target[..., :3, 3])
    return dist, rot.angle_between(T[..., :3, :3], T_target[..., :3, :3])


def margined_tolerances(pos_tol, rot_tol, p_target, dtype):
    """The tolerances a computed pose error is compared with: ``pos_tol`` and ``rot_tol``
    less the rounding bound of ``dtype`` (:func:`jaxik.metrics.tolerances.error_margin`; the
    position margin grows with the target's distance ``p_target (..., 3)`` from the base
    beyond 1 m). The one place the margin is applied: :func:`evaluate` and the solvers'
    in-loop test (:class:`jaxik.solvers.problem.Problem`) both use it."""
    m_p, m_r = error_margin(dtype)
    p = jnp.asarray(p_target, dtype)
    scale = jnp.maximum(1.0, _safe_norm(jnp.where(jnp.isfinite(p), p, 0.0)))
    return pos_tol - m_p * scale, rot_tol - m_r


def evaluate(kind: str, T, T_target, pos_tol, rot_tol, mask: PoseMask | None = None):
    """The criterion ``kind`` (:data:`CRITERIA`) on poses ``(..., 4, 4)`` (``(..., n, 4, 4)``
    with an ``(n, 3)`` mask), tolerances in metres and radians (scalars or ``(...,)`` arrays),
    checking the parts in ``mask`` (default: the full pose). Traced core: no validation.
    Returns a :class:`Criterion`."""
    if kind not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {kind!r}")
    T = jnp.asarray(T)
    T_target = jnp.asarray(T_target)
    dtype = jnp.result_type(T.dtype, T_target.dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    T, T_target = T.astype(dtype), T_target.astype(dtype)
    if mask is None:
        mask = full_mask(1)
    cm, am = (jnp.asarray(m, bool) for m in mask)
    multi = cm.ndim == 2
    tol_p = jnp.asarray(pos_tol, dtype)
    tol_r = jnp.asarray(rot_tol, dtype)
    if multi:  # one more trailing axis: the frames
        tol_p, tol_r = tol_p[..., None], tol_r[..., None]
    finite = jnp.all(jnp.isfinite(T[..., :3, :]) & jnp.isfinite(T_target[..., :3, :]),
                     axis=(-2, -1))
    diff = T[..., :3, 3] - T_target[..., :3, 3]
    ang = axis_angles(T[..., :3, :3], T_target[..., :3, :3])
    zero = jnp.zeros((), dtype)
    tol_p, tol_r = margined_tolerances(tol_p, tol_r, T_target[..., :3, 3], dtype)
    if kind == "thesis":
        pos_err = jnp.where(cm, jnp.abs(diff), zero)
        rot_err = jnp.where(am, ang, zero)
        ok_p = jnp.all(pos_err <= tol_p[..., None], -1)
        ok_r = jnp.all(rot_err <= tol_r[..., None], -1)
    else:
        pos_err = _safe_norm(jnp.where(cm, diff, zero))
        full_rot = jnp.all(am, -1)
        geo = rot.angle_between(T[..., :3, :3], T_target[..., :3, :3])
        rot_err = jnp.where(full_rot, geo, jnp.max(jnp.where(am, ang, zero), -1))
        ok_p = pos_err <= tol_p
        ok_r = rot_err <= tol_r
    ok = finite & ok_p & ok_r
    if multi:
        ok = jnp.all(ok, -1)
    return Criterion(ok, pos_err, rot_err)


def _validate(T_actual, T_target, pos_tol, rot_tol, names, metric):
    n = metric_frames(metric)
    Ta, Tt = check_poses(T_actual, T_target, n)
    if not isinstance(Tt, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(Tt))):
        raise ValueError("T_target contains NaN or infinite entries")
    for name, v in zip(names, (pos_tol, rot_tol)):
        if not isinstance(v, jax.core.Tracer):
            a = np.asarray(v, dtype=np.float64)
            if np.any(np.isnan(a)) or np.any(a < 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")
    return Ta, Tt, mask_for(metric, n)


def success_criterion(kind, T_actual, T_target, pos_tol=0.01, rot_tol=math.radians(1.0),
                      metric=None) -> Criterion:
    """The criterion ``kind`` (``"thesis"`` or ``"geodesic"``) with tolerances in metres and
    radians, judged on what ``metric`` (key or object; None: the full pose) constrains.
    Validates the poses (shapes, a finite target when concrete) and the tolerances."""
    Ta, Tt, mask = _validate(T_actual, T_target, pos_tol, rot_tol, ("pos_tol", "rot_tol"),
                             metric)
    return evaluate(kind, Ta, Tt, pos_tol, rot_tol, mask)


def thesis_criterion(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0, metric=None):
    """Thesis 6.1.10: ``|x_a,c - x_d,c| <= pos_tol`` for the coordinates and
    ``angle(a_k, d_k) <= ang_tol_deg`` (degrees) for the frame axes that ``metric`` declares
    (default: all). Returns :class:`Criterion` (per-coordinate differences and per-axis angles
    in radians, (..., 3))."""
    Ta, Tt, mask = _validate(T_actual, T_target, pos_tol, ang_tol_deg,
                             ("pos_tol", "ang_tol_deg"), metric)
    tol_r = jnp.asarray(ang_tol_deg, Ta.dtype) * (math.pi / 180.0)
    return evaluate("thesis", Ta, Tt, pos_tol, tol_r, mask)


def thesis_success(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0, metric=None):
    """Per-target booleans (...,) of :func:`thesis_criterion` (thesis 6.1.10)."""
    return thesis_criterion(T_actual, T_target, pos_tol, ang_tol_deg, metric).success


def geodesic_criterion(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0, metric=None):
    """``|p_a - p_d| <= pos_tol`` and ``angle(R_a R_d^T) <= ang_tol_deg`` (degrees), on the
    parts ``metric`` declares (default: all). Returns :class:`Criterion` with the distance in
    metres and the angle in radians, (...,)."""
    Ta, Tt, mask = _validate(T_actual, T_target, pos_tol, ang_tol_deg,
                             ("pos_tol", "ang_tol_deg"), metric)
    tol_r = jnp.asarray(ang_tol_deg, Ta.dtype) * (math.pi / 180.0)
    return evaluate("geodesic", Ta, Tt, pos_tol, tol_r, mask)


def geodesic_success(T_actual, T_target, pos_tol=0.01, ang_tol_deg=1.0, metric=None):
    """Per-target booleans (...,) of :func:`geodesic_criterion`."""
    return geodesic_criterion(T_actual, T_target, pos_tol, ang_tol_deg, metric).success
