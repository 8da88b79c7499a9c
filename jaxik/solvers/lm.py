"""The Levenberg-Marquardt lane of jaxik's default solver, written for speed.

The default configuration (:data:`jaxik.DEFAULT_CONFIG`) is damped least squares with
adaptive damping that rejects residual-increasing steps (a Levenberg-Marquardt scheme,
3.2.1.1), joints clamped into their limits, and the pose residual
``e = (p - p_d, log(R R_d^T))`` (``DiCaCo+ReOrVe(IDTY)``, 5.2.3). For that one configuration the
residual's Jacobian is taken in task space instead of per joint: the position rows are the
linear rows of the geometric Jacobian, and the rotation rows are ``D omega`` with ``omega`` its
angular rows and ``D = d log((I + [w]x) R R_d^T) / dw`` at ``w = 0`` (3x3, by autodiff: three
forward-mode passes through the log instead of one per joint; analytically it is the inverse
left Jacobian of SO(3) at the rotation vector). One iteration is then one pass of forward
kinematics with the geometric Jacobian, a 3x3 product and a 6x6 Cholesky solve.
``tests/test_pool.py`` checks :func:`evaluate` against the generic autodiff error Jacobian of
:mod:`jaxik.solvers.residual` and against finite differences, and :func:`step` against the
DLS formula in numpy.

All functions act on one lane (no batch axes); :mod:`jaxik.multistart.pool` maps them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..chain import Chain
from ..kinematics import jacobian_lane
from ..rotations import quat_from_matrix
from ..rotations.so3 import log_from_quat
from .config import SolverConfig
from .linalg import damped_solve, dsum

__all__ = ["unsupported", "evaluate", "step", "bounded_step", "project", "LM_METRIC_KEY",
           "DEFAULT_CONFIG",
           "FLOAT32_TOLERANCES"]

#: the metric key of the residual this module computes
LM_METRIC_KEY = "DiCaCo+ReOrVe(IDTY)"

#: jaxik's default solver (``config=None``): Levenberg-Marquardt (DLS with adaptive damping
#: that rejects residual-increasing steps) on the rotation-vector pose residual, joints clamped
#: into their limits, success at 1e-6 m and 1e-6 rad of true pose error (geodesic criterion).
#: ``max_iters`` is the iteration limit of one trial of the default ``"restart:128"`` strategy;
#: reaching ``damping_max`` ends a trial as stalled. The thesis's settings are one key away:
#: ``config="THESIS"`` (or any thesis key).
DEFAULT_CONFIG = SolverConfig(method="dls", reject_divergent=True, joint_limits="clamp",
                              metric="ReOrVe(IDTY)", criterion="geodesic", pos_tol=1e-6,
                              rot_tol=1e-6, max_iters=25, damping_factor=0.05,
                              damping_max=1e3)

#: the default tolerances (m, rad) for float32 targets: float32 cannot verify 1e-6
#: (:func:`jaxik.metrics.success.tolerance_floor`), so the default config uses these there
FLOAT32_TOLERANCES = (2e-6, 6e-6)


def unsupported(cfg: SolverConfig) -> str | None:
    """Why ``cfg`` is not the configuration this lane computes (None: it is)."""
    key = getattr(cfg.metric, "key", None)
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


def _log(R):
    return log_from_quat(quat_from_matrix(R))


def _dlog(Re):
    """``d log((I + [w]x) Re) / dw`` at ``w = 0`` (3x3), by forward-mode autodiff: how the
    rotation-vector residual moves with an angular velocity ``w`` of the end-effector."""
    def f(w):
        W = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]],
                      dtype=Re.dtype)
        return _log(Re + W @ Re)
    return jax.jacfwd(f)(jnp.zeros((3,), Re.dtype))


def evaluate(chain: Chain, q, R_target, p_target, ee: int = 0):
    """Residual ``e`` (6,), its Jacobian ``J`` (6, dof), the merit ``|e|^2`` and the squared
    position error and rotation angle at ``q``."""
    J6, T = jacobian_lane(chain, q, ee)
    R, p = T[:3, :3], T[:3, 3]
    ep = p - p_target
    Re = (R[:, None, :] * R_target[None, :, :]).sum(-1)        # R R_d^T
    phi = _log(Re)
    Jr = _dlog(Re) @ J6[3:]
    e = jnp.concatenate([ep, phi])
    J = jnp.concatenate([J6[:3], Jr])
    pe2 = dsum(ep * ep)
    th2 = dsum(phi * phi)
    return e, J, pe2 + th2, pe2, th2


def step(J, e, lam):
    """The damped least-squares correction ``-J^T (J J^T + lam^2 I)^-1 e`` (eq. 3.28)."""
    return -damped_solve(J, e, lam * lam)


def bounded_step(J, e, lam, q, lo, hi):
    """:func:`step` with the joints that sit at a limit and that the residual's gradient
    ``J^T e`` pushes further out held fixed (their Jacobian columns removed): the active set of
    the box constraints. Without it a clamped joint keeps absorbing its share of every step, so
    the free joints never take the whole correction and the iteration stalls at the limit."""
    g = dsum(J * e[:, None], axis=0)                    # J^T e: descent is -g
    hold = ((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0))
    return jnp.where(hold, 0.0, step(jnp.where(hold[None, :], 0.0, J), e, lam))


def project(x, lo, hi, wrap_mask):
    """Limited revolute joints (``wrap_mask``) to the representative ``x + 2 pi k`` nearest
    the middle of their range (the one in range whenever one is), then every joint clamped
    into ``[lo, hi]`` (unlimited joints have infinite bounds)."""
    two_pi = 2.0 * math.pi
    mid = jnp.where(wrap_mask, 0.5 * (lo + hi), 0.0)
    w = x - two_pi * jnp.round((x - mid) * (1.0 / two_pi))
    return jnp.clip(jnp.where(wrap_mask, w, x), lo, hi)
