"""Checks of the numeric hyperparameters of a :class:`~jaxik.solvers.SolverConfig`, of its
``ee`` field and of a whole-body task (several tips, the centre of mass).

Every concrete value (a Python number, a numpy array, a jax array outside a trace) is checked
when the config is built; traced values are skipped, so under a caller's ``jit`` nothing is
checked (pass concrete configs, or build them outside the trace, to get the errors). Each error
is a ``ValueError`` naming the field.
"""

from __future__ import annotations

import numbers

import jax
import numpy as np

from .choices import CLOSED_FORM_METRIC

#: True while :func:`jaxik.solvers.casting.cast_config` rebuilds an already checked config
CASTING = [False]

__all__ = ["check_hyperparameters", "concrete", "normalize_ee", "check_whole_body"]

#: fields that must be finite and > 0
_POSITIVE_FINITE = ("step_size", "damping_factor", "damping_min", "manip_threshold", "pos_tol",
                    "rot_tol", "stiffness", "learning_rate", "sdls_gamma_max")
#: fields that must be > 0, +inf allowed (no bound)
_POSITIVE_OR_INF = ("damping_max", "max_step")
_WHY = {
    "pos_tol": " (a tolerance must be a positive finite number of metres)",
    "rot_tol": " (a tolerance must be a positive finite number of radians)",
    "damping_factor": " (lambda of eq. 3.27; use method='jpi' for no damping)",
    "max_step": " (inf means no bound)",
    "damping_max": " (inf means no bound)",
}


def concrete(x):
    """``x`` as a float64/int numpy array when it is a concrete number or array; None for
    tracers, None and anything that is not numeric (placeholders jax uses when it rebuilds a
    pytree). Booleans raise: they are never a valid hyperparameter."""
    if x is None or isinstance(x, jax.core.Tracer):
        return None
    if isinstance(x, (bool, np.bool_)):
        raise TypeError("bool")
    if isinstance(x, (str, bytes)):
        raise TypeError("a string")
    if isinstance(x, (numbers.Number, np.ndarray, np.generic, jax.Array)):
        a = np.asarray(x)
        if a.dtype == np.bool_:
            raise TypeError("bool")
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise TypeError(str(a.dtype))
        return a
    return None


def _get(cfg, name):
    try:
        return concrete(getattr(cfg, name))
    except TypeError as err:
        raise ValueError(f"config: {name} must be a number, got {getattr(cfg, name)!r} "
                         f"({err})") from None


def check_hyperparameters(cfg) -> None:
    """Raise ``ValueError`` naming the field for a concrete hyperparameter out of its range:
    ``max_iters`` not a whole number >= 0 (never truncated); step size, damping factor,
    minimum damping, manipulability threshold, tolerances, stiffness, learning rate and SDLS
    clamp not finite and > 0; damping gain not finite and > 1; maximum damping and maximum step
    not > 0 (inf allowed); ``damping_min > damping_max``; GPM gain not finite and >= 0;
    ``lbfgs_memory`` not an integer >= 1."""
    a = _get(cfg, "max_iters")
    if a is not None:
        if a.ndim != 0:
            raise ValueError(f"config: max_iters must be a scalar, got shape {a.shape}")
        v = float(a)
        if not np.isfinite(v) or v != np.floor(v):
            raise ValueError(f"config: max_iters must be a whole number of iterations (MNI), "
                             f"got {cfg.max_iters!r}")
        if v < 0:
            raise ValueError(f"config: max_iters must be >= 0, got {cfg.max_iters!r}")
    for name in _POSITIVE_FINITE:
        a = _get(cfg, name)
        if a is not None and not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise ValueError(f"config: {name} must be finite and > 0, got "
                             f"{getattr(cfg, name)!r}{_WHY.get(name, '')}")
    for name in _POSITIVE_OR_INF:
        a = _get(cfg, name)
        if a is not None and not np.all(a > 0):  # NaN fails the comparison
            raise ValueError(f"config: {name} must be > 0, got {getattr(cfg, name)!r}"
                             f"{_WHY.get(name, '')}")
    a = _get(cfg, "damping_gain")
    if a is not None and not (np.all(np.isfinite(a)) and np.all(a > 1)):
        raise ValueError(f"config: damping_gain must be finite and > 1 (G of 3.2.1.1 divides "
                         f"and multiplies lambda), got {cfg.damping_gain!r}")
    a = _get(cfg, "gpm_gain")
    if a is not None and not (np.all(np.isfinite(a)) and np.all(a >= 0)):
        raise ValueError(f"config: gpm_gain must be finite and >= 0, got {cfg.gpm_gain!r}")
    lo, hi = _get(cfg, "damping_min"), _get(cfg, "damping_max")
    if lo is not None and hi is not None and np.any(lo > hi):
        raise ValueError(f"config: damping_min ({cfg.damping_min!r}) must not exceed "
                         f"damping_max ({cfg.damping_max!r})")
    a = _get(cfg, "stall_ratio")
    if a is not None and not (np.all(a > 0) and np.all(a <= 1)):
        raise ValueError(f"config: stall_ratio must be in (0, 1] (a trial stalls when the "
                         f"merit does not fall below stall_ratio times its value), got "
                         f"{cfg.stall_ratio!r}")
    a = _get(cfg, "stall_limit")
    if a is not None and not (a.ndim == 0 and np.isfinite(a) and float(a) == np.floor(a)
                              and a >= 1):
        raise ValueError(f"config: stall_limit must be a whole number >= 1 of iterations, "
                         f"got {cfg.stall_limit!r}")
    m = cfg.lbfgs_memory
    if isinstance(m, bool) or not isinstance(m, numbers.Integral) or m < 1:
        raise ValueError(f"config: lbfgs_memory must be an integer >= 1, got {m!r}")
    for e in (cfg.ee if isinstance(cfg.ee, tuple) else (cfg.ee,)):
        if isinstance(e, bool) or not isinstance(e, numbers.Integral) or e < 0:
            raise ValueError(f"config: ee must be an end-effector index >= 0 (or a tuple of "
                             f"them), got {cfg.ee!r}")


def normalize_ee(ee):
    """``ee`` normalised: an index, or a tuple of distinct indices (a list becomes one)."""
    def index(v):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"config: ee must be an end-effector index or a sequence of "
                             f"them, got {ee!r}")
        return int(v)
    if isinstance(ee, (tuple, list)):
        out = tuple(index(v) for v in ee)
        if not out or len(set(out)) != len(out):
            raise ValueError(f"config: ee must list distinct end-effectors, got {ee!r}")
        return out
    return index(ee)


def check_whole_body(cfg, chain) -> None:
    """The checks of a config's whole-body task (several tips, the centre of mass) on
    ``chain`` (:mod:`jaxik.solvers.frames`)."""
    k = len(cfg.ee) if isinstance(cfg.ee, tuple) else 1
    frames = getattr(cfg.metric, "n_frames", 1) if isinstance(cfg.ee, tuple) else 1
    if isinstance(cfg.ee, tuple) and (not getattr(cfg.metric, "wraps", False) or
                                       frames != k):
        raise ValueError(f"config: ee={cfg.ee!r} solves {k} tips at once and needs a "
                         f"MultiFrame metric with {k} parts, got {cfg.metric!r} (the "
                         f"entry points repeat a single-frame metric for every tip)")
    if cfg.all_objectives or cfg.weighting == "gwpi":
        raise ValueError("config: objectives, GPM and GWPI act on one end-effector; a "
                         "whole-body task (several tips or com=True) takes neither")
    if cfg.jacobian == "closed_form" and isinstance(cfg.ee, tuple) and any(
            getattr(p, "key", None) != CLOSED_FORM_METRIC for p in cfg.metric.parts):
        raise ValueError(f"config: jacobian='closed_form' needs the metric "
                         f"{CLOSED_FORM_METRIC!r} on every tip, got {cfg.metric!r}; use "
                         f"jacobian='autodiff'")
    if cfg.com and not chain.body_rows:
        raise ValueError(f"config: com=True needs link masses, and chain {chain.name!r} "
                         f"has none (a URDF with <inertial> elements, or "
                         f"Chain.from_joints(..., bodies=...))")
