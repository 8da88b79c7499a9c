"""What a dtype can verify: the rounding margin the success criterion subtracts from its
tolerances (:func:`error_margin`) and the smallest tolerances a dtype can verify
(:func:`tolerance_floor`, enforced by :func:`check_tolerances`).

Pose errors computed in float32 differ from the float64 truth by up to ~1.5 eps per metre of
distance from the base and ~6.4 eps in angle (eps = 1.19e-7; measured on random poses of every
bundled robot, see :data:`DISCREPANCY`). So that a claim is never wrong by that rounding, the
criterion (:func:`jaxik.metrics.criteria.evaluate`) compares the computed errors with the
tolerance *minus* a bound on the discrepancy (:func:`error_margin`; about 1e-15 in float64,
~5e-7 m and ~1.4e-6 rad in float32), and :func:`check_tolerances` refuses tolerances the dtype
cannot verify (below four times that bound, :func:`tolerance_floor`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["DISCREPANCY", "FLOOR_FACTOR", "error_margin", "tolerance_floor",
           "check_tolerances"]

#: Bound on |computed - exact| pose error, in units of the dtype's machine epsilon:
#: ``(position [per metre of distance from the base, at least 1 m], rotation [rad])``.
#: Measured float32 vs float64 on 4000 random configurations (errors 1e-7..1e-3) of each
#: bundled robot (exo, iiwa14, pa10, panda, pr2 with its free base, the PR2 arms, puma, ur5,
#: ur5e; ``tests/test_success.py`` re-measures it): the largest discrepancies were 2.6 eps
#: (3.2e-7 m) for the arms within 1.3 m, 1.5 eps per metre for the PR2 free base at 14.6 m, and
#: 6.4 eps (7.6e-7 rad) in angle. The bound is about twice that: 4 eps per metre and 12 eps.
DISCREPANCY = (4.0, 12.0)
#: The smallest verifiable tolerances, as multiples of :data:`DISCREPANCY` (a tolerance at
#: the floor keeps three quarters of its value after the margin is subtracted).
FLOOR_FACTOR = 4.0


def _eps(dtype):
    dt = jnp.dtype(dtype)
    if not jnp.issubdtype(dt, jnp.floating):
        raise ValueError(f"dtype must be a floating dtype, got {dt}")
    return float(jnp.finfo(dt).eps)


def error_margin(dtype) -> tuple:
    """``(pos_margin [m per metre of distance from the base], rot_margin [rad])``: the bound
    on the rounding of computed pose errors in ``dtype`` (:data:`DISCREPANCY` times eps) that
    the criterion subtracts from the tolerances."""
    eps = _eps(dtype)
    return DISCREPANCY[0] * eps, DISCREPANCY[1] * eps


def tolerance_floor(dtype, scale: float = 1.0) -> tuple:
    """``(pos_floor [m], rot_floor [rad])``: the smallest tolerances ``dtype`` can verify for
    targets up to ``scale`` metres from the base (:data:`FLOOR_FACTOR` times
    :func:`error_margin`): 1.9e-6 m and 5.7e-6 rad in float32, 3.6e-15 m and 1.1e-14 rad in
    float64 (``scale <= 1``)."""
    m_p, m_r = error_margin(dtype)
    return FLOOR_FACTOR * m_p * max(1.0, float(scale)), FLOOR_FACTOR * m_r


def check_tolerances(dtype, pos_tol, rot_tol, name: str = "", scale: float = 1.0) -> None:
    """Raise ``ValueError`` when a concrete ``pos_tol`` (m) or ``rot_tol`` (rad) is NaN,
    negative or below what ``dtype`` can verify for targets up to ``scale`` metres from the
    base (:func:`tolerance_floor`); traced tolerances are not checked. ``name`` prefixes the
    argument names in the message (e.g. ``"config."`` gives ``config.pos_tol``). The message
    suggests float64 (``jax.config.update("jax_enable_x64", True)`` with float64 targets)."""
    args = (jnp.dtype(dtype).name, pos_tol, rot_tol, name, scale)
    try:
        hash(args)
    except TypeError:              # an array or a tracer: checked each time
        return _check_tolerances(*args)
    return _check_tolerances_once(*args)


def _check_tolerances(dtype, pos_tol, rot_tol, name, scale) -> None:
    floors = dict(zip(("pos_tol", "rot_tol"), tolerance_floor(dtype, scale)))
    units = {"pos_tol": "m", "rot_tol": "rad"}
    dt = jnp.dtype(dtype)
    for arg, v in (("pos_tol", pos_tol), ("rot_tol", rot_tol)):
        if isinstance(v, jax.core.Tracer):
            continue
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name}{arg} must be a number, got {v!r}") from err
        if np.any(np.isnan(a)) or np.any(a < 0):
            raise ValueError(f"{name}{arg} must be non-negative, got {v!r}")
        floor = floors[arg]
        if np.any(a < floor):
            hint = ("enable float64 with jax.config.update(\"jax_enable_x64\", True) and pass "
                    "float64 targets, or use a larger tolerance" if dt != jnp.float64 else
                    "use a larger tolerance")
            raise ValueError(
                f"{name}{arg}={float(np.min(a)):.3g} {units[arg]} is below {floor:.2g} "
                f"{units[arg]}, the smallest {arg} that {dt} can verify (computed pose errors "
                f"in {dt} differ from the exact ones by up to ~{floor / FLOOR_FACTOR:.1g} "
                f"{units[arg]}); {hint}")


#: :func:`_check_tolerances` remembered for hashable arguments (only passing checks are kept:
#: an error is raised every time)
_check_tolerances_once = functools.lru_cache(maxsize=256)(_check_tolerances)
