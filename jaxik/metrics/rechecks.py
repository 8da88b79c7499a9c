"""Re-judging returned configurations: :func:`recheck` recomputes the pose of ``q`` by forward
kinematics and applies the success criterion (:mod:`jaxik.metrics.criteria`) to it, so that a
claimed success can be verified independently of the solver that claimed it."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..kinematics import fk
from .criteria import evaluate
from .masks import mask_for, metric_frames

__all__ = ["recheck"]


def recheck(chain, q, T_target, kind="thesis", pos_tol=0.01, rot_tol=math.radians(1.0),
            metric=None, ee=0, require_in_range=False, range_tol=1e-12) -> np.ndarray:
    """Re-judge returned configurations: forward kinematics of ``q`` (..., dof) at end-effector
    ``ee`` (a sequence of them for a multi-frame metric), then :func:`evaluate` against
    ``T_target`` on what ``metric`` declares; with ``require_in_range``, every limited joint
    must also lie within its limits (+- ``range_tol``). Runs in the dtype of ``q`` and
    ``T_target`` (float64 when x64 is enabled and they are float64). Returns numpy booleans.
    Use it to verify claimed successes: ``claimed & ~recheck(...)`` must be empty."""
    n = metric_frames(metric)
    q = jnp.asarray(q)
    Tt = jnp.asarray(T_target)
    if n == 1:
        T = fk(chain, q, ee)
    else:
        ees = tuple(range(n)) if ee in (None, 0) else tuple(ee)
        T = jnp.stack([fk(chain, q, e) for e in ees], -3)
    ok = np.asarray(evaluate(kind, T, Tt, pos_tol, rot_tol, mask_for(metric, n)).success)
    if require_in_range:
        qn = np.asarray(q, np.float64)
        lim = np.asarray(chain.limited, bool)
        lo = np.asarray(chain.lower, np.float64)
        hi = np.asarray(chain.upper, np.float64)
        ok = ok & np.all(~lim | ((qn >= lo - range_tol) & (qn <= hi + range_tol)), -1)
    return ok
