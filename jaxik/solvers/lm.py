"""The closed-form Jacobian of the rotation-vector pose residual, and jaxik's default solver.

The default configuration (:data:`DEFAULT_CONFIG`) is damped least squares with adaptive
damping that rejects residual-increasing steps (a Levenberg-Marquardt scheme, 3.2.1.1), joints
clamped into their limits with the active-set step, the stall exit, and the pose residual
``e = (p - p_d, log(R R_d^T))`` (``DiCaCo+ReOrVe(IDTY)``, 5.2.3). It runs in the one driver
(:mod:`jaxik.solvers.driver`) like every other configuration; what this module adds is the
residual's Jacobian in closed form (``SolverConfig(jacobian="closed_form")``), taken in task
space instead of per joint: the position rows are the linear rows of the geometric Jacobian,
and the rotation rows are ``D omega`` with ``omega`` its angular rows and
``D = d log((I + [w]x) R R_d^T) / dw`` at ``w = 0``, the inverse left Jacobian of SO(3) at
the rotation vector ``phi`` (angle ``theta``):

    ``D = I - [phi]x / 2 + c(theta) [phi]x^2``,  ``c = 1/theta^2 - cot(theta/2) / (2 theta)``

in closed form from the quaternion the log already computed (``cot(theta/2) = eta/|eps|``;
a Taylor series below ``theta = 0.1``). One evaluation is then one pass of forward kinematics
with the geometric Jacobian and a 3x3 product. ``tests/test_pool.py`` checks
:func:`residual_jacobian` against the generic autodiff error Jacobian of
:mod:`jaxik.solvers.residual`, against finite differences and ``D`` against forward-mode
autodiff of the log.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..chain import Chain
from ..kinematics import jacobian_lane
from ..memo import ObjectMemo
from ..rotations import quat_from_matrix
from ..rotations.so3 import log_from_quat
from .choices import CLOSED_FORM_METRIC
from .config import SolverConfig
from .linalg import dsum

__all__ = ["differs_from_default", "residual_jacobian", "log_and_dlog", "LM_METRIC_KEY",
           "DEFAULT_CONFIG", "FLOAT32_TOLERANCES"]

#: the metric key of the residual this module computes
LM_METRIC_KEY = CLOSED_FORM_METRIC

#: jaxik's default solver (``config=None``): Levenberg-Marquardt (DLS with adaptive damping
#: that rejects residual-increasing steps) on the rotation-vector pose residual, joints clamped
#: into their limits with the active-set step, success at 1e-6 m and 1e-6 rad of true pose
#: error (geodesic criterion), the closed-form Jacobian of this module. ``max_iters`` is the
#: iteration limit of one trial of the default ``"restart:128"`` strategy (24 steps: 25
#: evaluations with the start's); the stall exit (3 iterations in a row that do not cut the
#: merit by 0.8, or the damping reaching ``damping_max``) ends a trial early. The thesis's
#: settings are one key away: ``config="THESIS"`` (or any thesis key).
DEFAULT_CONFIG = SolverConfig(method="dls", reject_divergent=True, joint_limits="clamp",
                              metric="ReOrVe(IDTY)", criterion="geodesic", pos_tol=1e-6,
                              rot_tol=1e-6, max_iters=24, damping_factor=0.05,
                              damping_max=1e3, jacobian="closed_form", active_set=True,
                              stall_exit=True, stall_ratio=0.8, stall_limit=3)

#: the default tolerances (m, rad) for float32 targets: float32 cannot verify 1e-6
#: (:func:`jaxik.metrics.success.tolerance_floor`), so the default config uses these there
FLOAT32_TOLERANCES = (2e-6, 6e-6)


def differs_from_default(cfg: SolverConfig) -> str | None:
    """Why ``cfg`` is not of the default solver's family (None: it is): a config of that
    family gets the default strategy ``"restart:128"`` when ``seeds=None``, every other config
    one start (the thesis's setting). Any config runs under any strategy. Remembered for
    hashable configs."""
    try:
        hash(cfg)
    except TypeError:   # array leaves (a cast config): remembered per config object
        hit = _DIFFERS.get(cfg, (), _MISSING)
        return _DIFFERS.put(cfg, (), _differs(cfg)) if hit is _MISSING else hit
    return _differs_once(cfg)


def _differs(cfg: SolverConfig) -> str | None:
    key = getattr(cfg.metric, "key", None)
    parts = getattr(cfg.metric, "parts", None)
    if isinstance(cfg.ee, tuple) and parts:   # a whole-body task: the metric on every tip
        keys = {getattr(p, "key", None) for p in parts}
        key = keys.pop() if len(keys) == 1 else None
    checks = (
        (cfg.method == "dls", "method must be 'dls'"),
        (cfg.effective_damping == "adaptive", "damping must be 'adaptive' (ADF)"),
        (cfg.accepts_steps, "reject_divergent must be True"),
        (cfg.joint_limits == "clamp", "joint_limits must be 'clamp'"),
        (key == LM_METRIC_KEY, f"metric must be {LM_METRIC_KEY!r}"),
        (not cfg.all_objectives, "no redundancy objectives"),
        (cfg.weighting == "none", "weighting must be 'none'"),
        (cfg.step_rule == "constant", "step_rule must be 'constant'"),
    )
    bad = [msg for ok, msg in checks if not ok]
    return "; ".join(bad) if bad else None


_differs_once = functools.lru_cache(maxsize=256)(_differs)
_DIFFERS = ObjectMemo(64)
_MISSING = object()


def _log(R):
    return log_from_quat(quat_from_matrix(R))


def log_and_dlog(Re, W):
    """``phi = log(Re)`` (3,) and ``D @ W`` for ``W`` (3, k), with ``D = d log((I + [w]x) Re)
    / dw`` at ``w = 0`` in closed form (module docstring): how the rotation-vector residual
    moves with angular velocities ``W`` of the end-effector."""
    qt = quat_from_matrix(Re)
    phi = log_from_quat(qt)
    eta, v = qt[0], qt[1:]
    t2 = dsum(phi * phi)
    small = t2 < 0.01
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    s = jnp.sqrt(jnp.where(small, 1.0, dsum(v * v)))            # sin(theta/2)
    series = 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 / 1209600.0))
    c = jnp.where(small, series, 1.0 / (t * t) - eta / (2.0 * t * s))
    x, y, z = phi[0], phi[1], phi[2]
    d = 1.0 - c * t2
    D = jnp.stack([jnp.stack([d + c * x * x, 0.5 * z + c * x * y, -0.5 * y + c * x * z]),
                   jnp.stack([-0.5 * z + c * y * x, d + c * y * y, 0.5 * x + c * y * z]),
                   jnp.stack([0.5 * y + c * z * x, -0.5 * x + c * z * y, d + c * z * z])])
    return phi, D[:, 0, None] * W[0] + D[:, 1, None] * W[1] + D[:, 2, None] * W[2]


def residual_jacobian(chain: Chain, q, T_target, ee: int = 0):
    """At ``q``: the residual ``e`` (6,), its Jacobian ``J`` (6, dof) in closed form, the
    end-effector pose ``T`` (4, 4) and geometric Jacobian ``J6`` (6, dof), and the squared
    position error and rotation angle (``|e[:3]|^2``, ``|e[3:]|^2``)."""
    J6, T = jax.lax.optimization_barrier(jacobian_lane(chain, q, ee))
    R, p = T[:3, :3], T[:3, 3]
    R_target = T_target[:3, :3]
    ep = p - T_target[:3, 3]
    # R R_d^T as element-wise products and adds (a reduction here becomes a batched dot)
    Re = R[:, None, 0] * R_target[None, :, 0] + R[:, None, 1] * R_target[None, :, 1] + \
        R[:, None, 2] * R_target[None, :, 2]
    phi, Jr = log_and_dlog(Re, J6[3:])
    e = jnp.concatenate([ep, phi])
    J = jnp.concatenate([J6[:3], Jr])
    return e, J, T, J6, dsum(ep * ep), dsum(phi * phi)
