"""Closed-form inverse kinematics of the PR2 arm with the shoulder-pan angle as redundant
parameter (thesis 4.2.2). The arm model and the wrist's forward kinematics are in
:mod:`jaxik.analytic.arm`, the choice among the branches in :mod:`jaxik.analytic.branches`
(both re-exported here).

Every function is pure jax, batched over leading axes of the target poses ``T (..., 4, 4)`` and
of ``phi (...)`` (broadcast against each other) and usable under ``jit`` and ``vmap``. The arm
model comes from ``chain`` (default :func:`jaxik.load_robot("pr2_right_arm")`): its DH lengths
``a0``, ``d2``, ``d4``, its joint limits (the range each returned angle is mapped into and the
in-range test), its base and tool. Left and right arms share the closed form; only their limits
differ.

Frames. ``frame="wrist"`` (default): ``T`` is the pose of the wrist frame (DH frame 7, the
intersection of the last three axes) relative to the arm base (the shoulder-pan frame), as the
thesis gives its Table 6.5 target. ``frame="gripper"``: ``T`` is the end-effector pose in the
chain's world frame (what :func:`jaxik.fk` returns); the wrist follows from the chain's base and
tool, ``T_W = base^-1 T tool^-1`` (eq. 4.23 for the tool ``Trans_z(d7)``).

Branches. For one ``phi = theta0`` there are up to eight solutions: ``theta3 = +-acos c3``
(4.36), ``theta2 in {asin s2, pi - asin s2}`` (4.40), ``theta1`` unique (4.42), ``theta5 =
+-acos M33`` with ``theta4``, ``theta6`` following (4.43-4.46, with the corrected sign of
4.46). Branch ``k`` uses bit 0 for the sign of ``theta3``, bit 1 for the ``theta2`` choice and
bit 2 for the sign of ``theta5``. Every angle is returned in the chain's range when a turn of
``2 pi`` puts it there, else in ``(-pi, pi]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..solvers.inputs import bucket_size
from .arm import (ArmParams, arm_params, check_chain, check_frame, fk_wrist, inv_transform,
                  rot_0k, wrist_position, wrist_target)
from .branches import (angle_diff, midrange_branch, midrange_weights, midrange_weights_from,
                       nearest_branch)

__all__ = ["ik", "ik_branch", "ik_single", "fk_wrist", "wrist_position", "nearest_branch",
           "midrange_branch", "midrange_weights", "midrange_weights_from", "angle_diff",
           "arm_params", "ArmParams", "wrist_target", "check_chain", "check_frame",
           "inv_transform", "bucket", "pad_rows", "N_BRANCHES", "BRANCH_SIGNS", "LIMIT_TOL"]

#: number of closed-form branches for one ``phi``
N_BRANCHES = 8
#: sign choices of branch ``k``: (theta3 sign, theta2 choice (+1: asin, -1: pi - asin),
#: theta5 sign)
BRANCH_SIGNS = np.array([[1 - 2 * ((k >> b) & 1) for b in range(3)] for k in range(8)],
                        dtype=np.int32)
#: tolerance (rad) of the in-range test at a joint limit
LIMIT_TOL = 1e-9
_EPS = 1e-12


# ---------------------------------------------------------------------- closed form
def _safe_acos(x, ok):
    xs = jnp.where(ok, jnp.clip(x, -1.0, 1.0), 0.0)
    return jnp.arccos(xs)


def _safe_asin(x, ok):
    xs = jnp.where(ok, jnp.clip(x, -1.0, 1.0), 0.0)
    return jnp.arcsin(xs)


def _to_range(q, lo, hi, limited):
    """Each angle moved by whole turns into ``[lo, hi]`` when possible, else into
    ``(-pi, pi]``; returns (q, in_range)."""
    two_pi = 2 * np.pi
    k = jnp.ceil((lo - LIMIT_TOL - q) / two_pi)
    qs = q + two_pi * k
    inside = qs <= hi + LIMIT_TOL
    wrapped = q - two_pi * jnp.floor((q + np.pi) / two_pi)
    wrapped = jnp.where(wrapped <= -np.pi, wrapped + two_pi, wrapped)
    out = jnp.where(inside, qs, wrapped)
    ok = inside | ~limited
    return out, jnp.all(ok, -1)


def _branch_core(R, p, phi, signs, a0, d2, d4):
    """One branch (``signs`` = (sign theta3, theta2 choice, sign theta5)) of the closed form
    for the wrist pose (R, p) at ``phi``: raw angles (7,) and whether the branch exists."""
    px, py, pz = p[0], p[1], p[2]
    r = jnp.sqrt(px * px + py * py)
    psi = jnp.arctan2(px, py)                                   # (4.37)
    rho2 = px * px + py * py + pz * pz
    l2 = d2 * d2 + d4 * d4 - a0 * a0
    c3 = ((rho2 - l2) / 2 - a0 * r * jnp.sin(phi + psi)) / (d2 * d4)    # (4.36)
    ok3 = jnp.abs(c3) <= 1 + 1e-10
    t3 = signs[0] * _safe_acos(c3, ok3)
    s3, c3 = jnp.sin(t3), jnp.cos(t3)
    ok_s3 = jnp.abs(s3) > _EPS
    s3_safe = jnp.where(ok_s3, s3, 1.0)
    s2 = r * jnp.cos(phi + psi) / (d4 * s3_safe)                 # (4.40)
    ok2 = ok3 & ok_s3 & (jnp.abs(s2) <= 1 + 1e-10)
    a2 = _safe_asin(s2, ok2)
    t2 = jnp.where(signs[1] > 0, a2, np.pi - a2)
    c2 = jnp.cos(t2)
    c0, s0 = jnp.cos(phi), jnp.sin(phi)
    u3 = c2 * s3 * d4
    u4 = d2 + c3 * d4
    p1x = c0 * px + s0 * py - a0
    p1y = -pz
    t1 = jnp.arctan2(u4 * p1x + u3 * p1y, u3 * p1x - u4 * p1y)  # (4.42)
    q4 = jnp.stack([phi, t1, t2, t3])
    R04 = rot_0k(q4, 4)
    M = R04.T @ R                                                # (4.43)
    ok5 = jnp.abs(M[2, 2]) < 1 - 1e-14
    t5 = signs[2] * _safe_acos(M[2, 2], ok5)                     # (4.44)
    sg = jnp.where(signs[2] > 0, 1.0, -1.0)
    t4 = jnp.arctan2(sg * M[1, 2], sg * M[0, 2])                 # (4.45)
    t6 = jnp.arctan2(sg * M[2, 1], -sg * M[2, 0])                # (4.46), corrected sign
    q = jnp.stack([phi, t1, t2, t3, t4, t5, t6])
    # the position equations hold by construction where the branch exists; check them anyway
    # (guards the clipping at |c3| = 1 and |s2| = 1)
    perr = jnp.max(jnp.abs(wrist_position(q, a0, d2, d4) - p))
    exists = ok2 & ok5 & (perr <= 1e-7 * (1 + d2 + d4))
    return q, exists


def ik_branch(R, p, phi, branch, params: ArmParams):
    """Branch ``branch`` (an integer 0..7, may be traced) of one problem: ``(q (7,) in the
    chain's ranges, exists, in_range)``. Differentiable in ``R``, ``p`` and ``phi`` where the
    branch exists (no NaN gradients elsewhere)."""
    signs = jnp.asarray(BRANCH_SIGNS, p.dtype)[branch]
    q, ex = _branch_core(R, p, phi, signs, params.a0, params.d2, params.d4)
    q, inr = _to_range(q, params.lower, params.upper, params.limited)
    return q, ex, ex & inr


def ik_single(R, p, phi, params: ArmParams):
    """All eight branches of one problem: ``(q (8, 7), exists (8,), valid (8,))`` (no input
    checks; ``valid`` = exists and in range)."""
    signs = jnp.asarray(BRANCH_SIGNS, p.dtype)
    q, ex = jax.vmap(lambda s: _branch_core(R, p, phi, s, params.a0, params.d2, params.d4))(signs)
    q, inr = _to_range(q, params.lower, params.upper, params.limited)
    return q, ex, ex & inr


def bucket(n: int) -> int:
    """Padded batch size: jaxik's padding rule (:func:`jaxik.solvers.inputs.bucket_size`),
    at least 8: a handful of compiled shapes."""
    return max(bucket_size(n), 8)


def pad_rows(x, B: int):
    """``x (N, ...)`` padded to ``B`` rows with copies of row 0 (``N >= 1``)."""
    n = x.shape[0]
    if n == B:
        return x
    return jnp.concatenate([x, jnp.broadcast_to(x[:1], (B - n,) + x.shape[1:])])


def _broadcast(R, p, phi):
    phi = jnp.asarray(phi)
    if phi.dtype == object or not (jnp.issubdtype(phi.dtype, jnp.floating)
                                   or jnp.issubdtype(phi.dtype, jnp.integer)):
        raise ValueError(f"phi must be an array of real numbers, got dtype {phi.dtype}")
    phi = phi.astype(p.dtype)
    try:
        lead = jnp.broadcast_shapes(p.shape[:-1], phi.shape)
    except ValueError:
        raise ValueError(f"phi of shape {phi.shape} does not broadcast against the targets' "
                         f"batch shape {p.shape[:-1]}") from None
    R = jnp.broadcast_to(R, lead + (3, 3)).reshape(-1, 3, 3)
    p = jnp.broadcast_to(p, lead + (3,)).reshape(-1, 3)
    phi = jnp.broadcast_to(phi, lead).reshape(-1)
    return R, p, phi, lead


def ik(T, phi, *, chain=None, frame: str = "wrist", check_limits: bool = True):
    """All closed-form solutions of the PR2 arm for wrist poses ``T (..., 4, 4)`` at shoulder
    pan angles ``phi (...)`` (radians; broadcast against the targets), thesis 4.2.2.

    Returns ``(q (..., 8, 7), valid (..., 8))``: the eight branches (see the module doc) and
    whether each one exists and, with ``check_limits`` (default), lies inside the chain's
    joint limits (its unlimited joints excepted; :data:`LIMIT_TOL` at a limit). A branch that
    does not exist holds finite but meaningless angles. Every valid branch reproduces the
    target to rounding (the position equations are also re-checked)."""
    R, p = wrist_target(T, chain=chain, frame=frame)
    P = arm_params(chain, p.dtype)
    R, p, phi, lead = _broadcast(R, p, phi)
    n = phi.shape[0]
    if n == 0:
        return jnp.zeros(lead + (8, 7), p.dtype), jnp.zeros(lead + (8,), bool)
    B = bucket(n)
    q, ex, inr = _ik_batch(pad_rows(R, B), pad_rows(p, B), pad_rows(phi, B), P)
    valid = (inr if check_limits else ex)[:n]
    return q[:n].reshape(lead + (8, 7)), valid.reshape(lead + (8,))


@jax.jit
def _ik_batch(R, p, phi, P: ArmParams):
    """:func:`ik` on flat batches ``R (N, 3, 3)``, ``p (N, 3)``, ``phi (N,)``."""
    return jax.vmap(lambda a, b, c: ik_single(a, b, c, P))(R, p, phi)
