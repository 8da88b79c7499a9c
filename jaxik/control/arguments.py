"""The checks of :func:`jaxik.control.track` and :func:`jaxik.control.generate`'s arguments:
the path or goal poses (checked as :func:`jaxik.solve` checks its targets), the start
configuration, positive limits, the config, the end-effector and the relative mode."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..kinematics import check_q
from ..solvers.inputs import check_targets, is_concrete
from .config import ControlConfig

__all__ = ["RELATIVE", "Q0_LIMIT_TOL", "is_tracer", "positive", "as_config", "check_poses",
           "check_start", "ee_index", "relative_mode", "batch_lead", "limits_arg"]

RELATIVE = (False, True, "base", "tool")

#: how far (rad for revolute, m for prismatic joints) a start configuration may lie outside a
#: joint limit, as a reading rounded when it was written down does: such a joint is moved onto
#: its limit; a start farther out is refused (an arm cannot be there)
Q0_LIMIT_TOL = 1e-3

def is_tracer(x):
    return isinstance(x, jax.core.Tracer)


def positive(value, name, allow_none=True):
    if value is None:
        if allow_none:
            return None
        raise ValueError(f"{name} is required")
    if is_tracer(value):
        return value
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


def as_config(config, default):
    if config is None:
        return default
    if isinstance(config, ControlConfig):
        return config
    if isinstance(config, dict):
        return ControlConfig(**config)
    raise ValueError(f"config must be a jaxik.control.ControlConfig, a dict of its fields or "
                     f"None, got {type(config).__name__}")


def check_poses(poses, name, min_samples=0):
    """Target poses checked as :func:`jaxik.solve` checks its targets
    (:func:`~jaxik.solvers.inputs.check_targets`: shape, real numbers and, when concrete,
    finite rigid transforms: an orthonormal right-handed rotation block within
    :data:`~jaxik.solvers.inputs.ORTHONORMAL_TOL` and last row ``(0, 0, 0, 1)``, else a
    ValueError naming ``name`` and the first bad sample). The compiled cores then clean them
    with :func:`~jaxik.solvers.inputs.sanitize_targets` (the nearest rotation, an exact last
    row; under a caller's ``jit`` a bad pose becomes NaN, and the arm holds still there), on
    the device, where it costs little next to the host's numpy for a large batch."""
    P = check_targets(poses, name)
    if P.ndim < 2 + (min_samples > 0):
        want = "(..., S, 4, 4)" if min_samples else "(..., 4, 4)"
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(P.shape)}")
    if min_samples and P.shape[-3] < min_samples:
        raise ValueError(f"{name} needs at least {min_samples} samples along axis -3, got "
                         f"{P.shape[-3]}")
    return jnp.asarray(P)


def check_start(chain: Chain, q0, name: str = "q0"):
    """A start configuration ``q0 (..., dof)`` of :func:`track` / :func:`generate`, checked:
    shape and finite values (:func:`jaxik.kinematics.check_q`), and every limited joint
    within its limits. The controller starts from where the arm is, and an arm is never
    outside its joint limits: a joint more than :data:`Q0_LIMIT_TOL` outside raises a
    ValueError naming ``name``, the joint and its limits; one within that tolerance (a
    rounded reading) is moved onto the limit. Values traced under a caller's ``jit`` cannot
    be checked and are clipped into the limits. Returns ``q0`` as a jax array."""
    q0 = check_q(chain, q0, name)
    lim = np.asarray(chain.limited, bool)
    if not lim.any():
        return q0
    if is_concrete(q0, chain.lower, chain.upper):
        q = np.asarray(q0, np.float64)
        lo = np.where(lim, np.asarray(chain.lower, np.float64), -np.inf)
        hi = np.where(lim, np.asarray(chain.upper, np.float64), np.inf)
        excess = np.maximum(lo - q, q - hi)
        bad = excess > Q0_LIMIT_TOL
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            j = idx[-1]
            where = f" (start {idx[:-1]} of the batch)" if len(idx) > 1 else ""
            raise ValueError(
                f"{name} is outside the joint limits of chain {chain.name!r}{where}: joint "
                f"{chain.active_joint_names[j]!r} (index {j}) is {q[idx]:.6g}, its limits are "
                f"[{lo[j]:.6g}, {hi[j]:.6g}] ({excess[idx]:.3g} outside; up to "
                f"{Q0_LIMIT_TOL:g} is accepted and moved onto the limit). The trajectory "
                f"starts from the arm's current configuration, which is within its limits")
        if not np.any(excess > 0):
            return q0
    lo = jnp.asarray(chain.lower).astype(q0.dtype)
    hi = jnp.asarray(chain.upper).astype(q0.dtype)
    return jnp.where(jnp.asarray(lim), jnp.clip(q0, lo, hi), q0)


def ee_index(chain, ee):
    """An end-effector given by index or name (:meth:`jaxik.Chain.ee_index`, the lookup of
    :func:`jaxik.fk`) as its index; a ValueError naming ``ee`` otherwise."""
    try:
        return chain.ee_index(ee)
    except ValueError as exc:
        raise ValueError(f"ee: {exc}") from None


def relative_mode(relative):
    if relative is False or relative is None:
        return "absolute"
    if relative is True or relative == "base":
        return "base"
    if relative == "tool":
        return "tool"
    raise ValueError(f"relative must be False, True ('base') or 'tool', got {relative!r}")


def batch_lead(P_lead, q0, chain):
    try:
        return tuple(np.broadcast_shapes(tuple(P_lead), tuple(q0.shape[:-1])))
    except ValueError as err:
        raise ValueError(f"the batch shapes of the path {tuple(P_lead)} and q0 "
                         f"{tuple(q0.shape[:-1])} do not broadcast") from err


def limits_arg(v, name, dtype):
    v = positive(v, name)
    return jnp.asarray(jnp.inf if v is None else v, dtype)
