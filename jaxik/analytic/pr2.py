"""Closed-form inverse kinematics of the PR2 arm with the shoulder-pan angle as redundant
parameter (thesis 4.2.2), its permission set (4.2.3, Algorithm 1), the feasible step interval
(4.64-4.66) and the redundancy Jacobian (4.5, A.3-A.6).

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

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import REVOLUTE, Chain
from ..solvers.inputs import check_targets, is_concrete, orthonormalize

__all__ = ["ik", "ik_branch", "fk_wrist", "wrist_position", "nearest_branch",
           "midrange_branch", "permission_set", "IntervalSet", "feasible_step",
           "redundancy_jacobian", "constraint_residuals", "arm_params", "wrist_target",
           "check_chain", "N_BRANCHES", "BRANCH_SIGNS", "LIMIT_TOL"]

#: number of closed-form branches for one ``phi``
N_BRANCHES = 8
#: sign choices of branch ``k``: (theta3 sign, theta2 choice (+1: asin, -1: pi - asin),
#: theta5 sign)
BRANCH_SIGNS = np.array([[1 - 2 * ((k >> b) & 1) for b in range(3)] for k in range(8)],
                        dtype=np.int32)
#: tolerance (rad) of the in-range test at a joint limit
LIMIT_TOL = 1e-9
#: DH twist angles of the PR2 arm (Table 4.1), degrees
_ALPHAS = (-90.0, 90.0, -90.0, 90.0, -90.0, 90.0, 0.0)
_EPS = 1e-12
#: intervals of the permission set closer than this (rad) are merged: where two arcs of (4.61)
#: meet at ``sin = 1`` the rounding of ``asin`` near 1 leaves gaps of ~1e-7 rad
MERGE_GAP = 1e-6


# ---------------------------------------------------------------------- the arm model
class ArmParams(NamedTuple):
    """The numbers the closed form needs, as arrays (``a0``, ``d2``, ``d4`` in metres,
    ``lower``/``upper`` in radians, ``limited`` a boolean mask, ``base``/``tool`` 4x4)."""

    a0: jax.Array
    d2: jax.Array
    d4: jax.Array
    lower: jax.Array
    upper: jax.Array
    limited: jax.Array
    base: jax.Array
    tool: jax.Array


@functools.lru_cache(maxsize=8)
def _default_chain(name: str = "pr2_right_arm") -> Chain:
    from ..robots import load_robot

    return load_robot(name)


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def check_chain(chain) -> Chain:
    """``chain`` (None: the bundled ``pr2_right_arm``) checked to be a PR2 arm: 7 revolute
    joints in series with the DH structure of Table 4.1 (twists -90, 90, -90, 90, -90, 90, 0
    degrees, ``a0``, ``d2``, ``d4`` the only non-zero lengths; the values of those lengths are
    free). The values are checked when they are concrete; a ValueError names ``chain``."""
    if chain is None:
        return _default_chain()
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain (a PR2 arm), got {type(chain).__name__}")
    if chain.n_rows != 7 or chain.dof != 7 or any(k != REVOLUTE for k in chain.kinds) \
            or not chain.is_serial or chain.n_ee < 1:
        raise ValueError(f"chain must be a PR2 arm (7 revolute joints in series), got {chain!r}")
    if is_concrete(chain.pre, chain.post):
        pre = np.asarray(chain.pre, np.float64)
        post = np.asarray(chain.post, np.float64)
        bad = []
        for i, al in enumerate(_ALPHAS):
            if np.abs(pre[i] - np.eye(4)).max() > 1e-9:
                bad.append(f"row {i} has a fixed transform before the joint")
                continue
            if np.abs(post[i][:3, :3] - _rot_x(np.deg2rad(al))).max() > 1e-9:
                bad.append(f"row {i} twist is not {al:g} deg (or a theta offset is not 0)")
            t = post[i][:3, 3]
            want_a, want_d = i == 0, i in (2, 4)
            if abs(t[1]) > 1e-12 or (not want_a and abs(t[0]) > 1e-12) or \
                    (not want_d and abs(t[2]) > 1e-12):
                bad.append(f"row {i} has lengths {t.tolist()}")
        if not bad:
            a0, d2, d4 = post[0][0, 3], post[2][2, 3], post[4][2, 3]
            if not (a0 > 0 and d2 > 0 and d4 > 0):
                bad.append(f"lengths a0={a0}, d2={d2}, d4={d4} must be positive")
        if bad:
            raise ValueError(f"chain {chain.name!r} is not a PR2 arm (Table 4.1 DH structure): "
                             + "; ".join(bad))
    return chain


def arm_params(chain, dtype=None) -> ArmParams:
    """The closed form's numbers of a PR2 arm ``chain`` (see :func:`check_chain`)."""
    chain = check_chain(chain)
    dtype = dtype or jnp.result_type(float)
    post = jnp.asarray(chain.post, dtype)
    return ArmParams(a0=post[0, 0, 3], d2=post[2, 2, 3], d4=post[4, 2, 3],
                     lower=jnp.asarray(chain.lower, dtype), upper=jnp.asarray(chain.upper, dtype),
                     limited=jnp.asarray(chain.limited, bool),
                     base=jnp.asarray(chain.base, dtype), tool=jnp.asarray(chain.tools[0], dtype))


def _inv_T(T):
    R = jnp.swapaxes(T[..., :3, :3], -1, -2)
    p = -jnp.einsum("...ij,...j->...i", R, T[..., :3, 3])
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], T.dtype), T.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def _check_frame(frame):
    if frame not in ("wrist", "gripper"):
        raise ValueError(f"frame must be 'wrist' or 'gripper', got {frame!r}")


def wrist_target(T, *, chain=None, frame: str = "wrist"):
    """Validated targets -> (R_W (..., 3, 3), p_W (..., 3)): the wrist pose relative to the arm
    base (``frame="gripper"``: ``base^-1 T tool^-1``, eq. 4.23). ``R`` is replaced by the
    nearest rotation (the check allows :data:`jaxik.solvers.inputs.ORTHONORMAL_TOL`)."""
    _check_frame(frame)
    T = jnp.asarray(check_targets(T, "T"))
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(jnp.result_type(float))
    if frame == "gripper":
        P = arm_params(chain, T.dtype)
        T = _inv_T(P.base) @ T @ _inv_T(P.tool)
    return orthonormalize(T[..., :3, :3]), T[..., :3, 3]


# ---------------------------------------------------------------------- forward kinematics
def _dh_rot(theta, alpha_deg):
    c, s = jnp.cos(theta), jnp.sin(theta)
    ca, sa = np.cos(np.deg2rad(alpha_deg)), np.sin(np.deg2rad(alpha_deg))
    ca, sa = round(ca), round(sa)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s * ca, s * sa], -1),
                      jnp.stack([s, c * ca, -c * sa], -1),
                      jnp.stack([z, sa * o, ca * o], -1)], -2)


def wrist_position(q, a0, d2, d4):
    """Wrist position relative to the arm base, eqs. (4.28)-(4.30) (the spec's verified form;
    the printed 4.30 is garbled): only ``q[..., :4]`` matter."""
    c0, s0 = jnp.cos(q[..., 0]), jnp.sin(q[..., 0])
    c1, s1 = jnp.cos(q[..., 1]), jnp.sin(q[..., 1])
    c2, s2 = jnp.cos(q[..., 2]), jnp.sin(q[..., 2])
    c3, s3 = jnp.cos(q[..., 3]), jnp.sin(q[..., 3])
    px = c0 * a0 + c0 * s1 * d2 + (c3 * c0 * s1 + c2 * c1 * c0 * s3 - s3 * s2 * s0) * d4
    py = s0 * a0 + s1 * s0 * d2 + (c3 * s1 * s0 + c0 * s3 * s2 + c2 * c1 * s3 * s0) * d4
    pz = c1 * d2 + (c3 * c1 - c2 * s3 * s1) * d4
    return jnp.stack([px, py, pz], -1)


def _rot_0k(q, k):
    R = _dh_rot(q[..., 0], _ALPHAS[0])
    for i in range(1, k):
        R = R @ _dh_rot(q[..., i], _ALPHAS[i])
    return R


def fk_wrist(q, *, chain=None):
    """Wrist pose relative to the arm base (DH frame 7) of ``q (..., 7)``: ``(..., 4, 4)``."""
    P = arm_params(chain, jnp.result_type(q, float))
    q = jnp.asarray(q, P.a0.dtype)
    if q.shape[-1:] != (7,):
        raise ValueError(f"q must have shape (..., 7), got {q.shape}")
    return _fk_wrist(q, P)


@jax.jit
def _fk_wrist(q, P: ArmParams):
    R = _rot_0k(q, 7)
    p = wrist_position(q, P.a0, P.d2, P.d4)
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], R.dtype), R.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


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
    R04 = _rot_0k(q4, 4)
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


def _ik_single(R, p, phi, params: ArmParams):
    signs = jnp.asarray(BRANCH_SIGNS, p.dtype)
    q, ex = jax.vmap(lambda s: _branch_core(R, p, phi, s, params.a0, params.d2, params.d4))(signs)
    q, inr = _to_range(q, params.lower, params.upper, params.limited)
    return q, ex, ex & inr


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
    q, ex, inr = _ik_batch(R, p, phi, P)
    valid = inr if check_limits else ex
    return q.reshape(lead + (8, 7)), valid.reshape(lead + (8,))


@jax.jit
def _ik_batch(R, p, phi, P: ArmParams):
    """:func:`ik` on flat batches ``R (N, 3, 3)``, ``p (N, 3)``, ``phi (N,)``."""
    return jax.vmap(lambda a, b, c: _ik_single(a, b, c, P))(R, p, phi)


# ---------------------------------------------------------------------- branch selection
def _angle_diff(a, b, limited):
    d = a - b
    wrapped = d - 2 * np.pi * jnp.round(d / (2 * np.pi))
    return jnp.where(limited, d, wrapped)


def nearest_branch(q, valid, q_ref, *, weights=None, chain=None):
    """The valid branch nearest ``q_ref (..., 7)``: ``(q (..., 7), index (...), found (...))``
    from :func:`ik`'s ``q (..., 8, 7)`` / ``valid (..., 8)``; distance
    ``sum_i w_i d_i^2`` (default weights 1; unlimited joints by their wrapped difference).
    Where no branch is valid, ``found`` is False and branch 0 is returned."""
    P = arm_params(chain, jnp.result_type(q))
    w = jnp.ones(7, q.dtype) if weights is None else jnp.asarray(weights, q.dtype)
    d = _angle_diff(q, jnp.asarray(q_ref, q.dtype)[..., None, :], P.limited)
    cost = jnp.where(valid, jnp.sum(w * d * d, -1), jnp.inf)
    idx = jnp.argmin(cost, -1)
    out = jnp.take_along_axis(q, idx[..., None, None], -2)[..., 0, :]
    return out, idx, jnp.any(valid, -1)


def midrange_weights(chain=None, dtype=None):
    """Weights of the thesis's mid-range objective (4.67): ``(hi - lo)^-2`` for limited
    joints, 0 for unlimited ones; and the mid-range ``theta_m``."""
    P = arm_params(chain, dtype)
    span = P.upper - P.lower
    w = jnp.where(P.limited & jnp.isfinite(span) & (span > 0), 1.0 / jnp.where(span > 0, span, 1)
                  ** 2, 0.0)
    mid = jnp.where(jnp.isfinite(P.lower + P.upper), 0.5 * (P.lower + P.upper), 0.0)
    return w, mid


def midrange_branch(q, valid, *, chain=None):
    """The valid branch with the smallest weighted mid-range distance (4.67, the [MAGIKS]
    choice): ``(q (..., 7), index (...), found (...))``."""
    w, mid = midrange_weights(chain, jnp.result_type(q))
    P = arm_params(chain, jnp.result_type(q))
    d = _angle_diff(q, mid, P.limited)
    cost = jnp.where(valid, jnp.sum(w * d * d, -1), jnp.inf)
    idx = jnp.argmin(cost, -1)
    out = jnp.take_along_axis(q, idx[..., None, None], -2)[..., 0, :]
    return out, idx, jnp.any(valid, -1)


# ---------------------------------------------------------------------- interval sets
class IntervalSet(NamedTuple):
    """Disjoint closed intervals in a fixed number of slots: ``bounds (..., K, 2)`` sorted by
    lower bound, unused slots NaN; ``count (...)`` the number in use."""

    bounds: jax.Array
    count: jax.Array

    def to_numpy(self) -> np.ndarray:
        """One set (no batch axes) as a ``(count, 2)`` numpy array."""
        b = np.asarray(self.bounds)
        if b.ndim != 2:
            raise ValueError(f"to_numpy needs a single set, got bounds of shape {b.shape}")
        return b[: int(self.count)]

    def contains(self, x):
        """Whether ``x (...)`` lies in the set (broadcast against the set's batch shape)."""
        x = jnp.asarray(x)[..., None]
        lo, hi = self.bounds[..., 0], self.bounds[..., 1]
        return jnp.any((x >= lo) & (x <= hi), -1)


def _norm(lo, hi, K, gap=0.0):
    """Sort, merge overlapping or touching intervals (and those closer than ``gap``), keep
    ``K`` slots (empty: inf, -inf)."""
    lo, hi = lo.ravel(), hi.ravel()
    empty = ~(lo <= hi)
    lo = jnp.where(empty, jnp.inf, lo)
    hi = jnp.where(empty, -jnp.inf, hi)
    order = jnp.argsort(lo)
    lo, hi, empty = lo[order], hi[order], empty[order]
    cm = jax.lax.cummax(hi)
    prev = jnp.concatenate([jnp.full((1,), -jnp.inf, lo.dtype), cm[:-1]])
    start = (lo > prev + gap) & ~empty
    n = lo.size
    gid = jnp.where(empty, n, jnp.cumsum(start) - 1)
    glo = jax.ops.segment_min(lo, gid, num_segments=n)
    ghi = jax.ops.segment_max(hi, gid, num_segments=n)
    if n < K:
        glo = jnp.concatenate([glo, jnp.full((K - n,), jnp.inf, lo.dtype)])
        ghi = jnp.concatenate([ghi, jnp.full((K - n,), -jnp.inf, lo.dtype)])
    return glo[:K], ghi[:K]


def _inter(A, B, K, gap=0.0):
    lo = jnp.maximum(A[0][:, None], B[0][None, :])
    hi = jnp.minimum(A[1][:, None], B[1][None, :])
    return _norm(lo, hi, K, gap)


def _box(lo, hi, dtype):
    return jnp.asarray([lo], dtype), jnp.asarray([hi], dtype)


def _sqi(a, b, c):
    """``{x : a x^2 + b x + c >= 0}`` as two intervals (thesis SQI)."""
    inf = jnp.inf
    disc = b * b - 4 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    a_s = jnp.where(a == 0, 1.0, a)
    r1 = (-b - sq) / (2 * a_s)
    r2 = (-b + sq) / (2 * a_s)
    rl, rh = jnp.minimum(r1, r2), jnp.maximum(r1, r2)
    b_s = jnp.where(b == 0, 1.0, b)
    x0 = -c / b_s
    # linear
    lin_lo = jnp.where(b > 0, x0, jnp.where(b < 0, -inf, jnp.where(c >= 0, -inf, inf)))
    lin_hi = jnp.where(b > 0, inf, jnp.where(b < 0, x0, jnp.where(c >= 0, inf, -inf)))
    # a > 0: everything when disc < 0, else (-inf, rl] | [rh, inf)
    pos = (jnp.where(disc < 0, -inf, -inf), jnp.where(disc < 0, inf, rl),
           jnp.where(disc < 0, inf, rh), jnp.where(disc < 0, -inf, inf))
    # a < 0: empty when disc < 0, else [rl, rh]
    neg = (jnp.where(disc < 0, inf, rl), jnp.where(disc < 0, -inf, rh), inf, -inf)
    lin = (lin_lo, lin_hi, inf, -inf)
    sel = [jnp.where(a > 0, pp, jnp.where(a < 0, nn, ll)) for pp, nn, ll in zip(pos, neg, lin)]
    return jnp.stack([sel[0], sel[2]]), jnp.stack([sel[1], sel[3]])


def _contains_mod(lo, hi, x0, period):
    k = jnp.ceil((lo - x0) / period)
    return x0 + k * period <= hi


def _cos_image(lo, hi):
    """Image of cos over [lo, hi]."""
    full = hi - lo >= 2 * np.pi
    cl, ch = jnp.cos(lo), jnp.cos(hi)
    mx = jnp.where(full | _contains_mod(lo, hi, 0.0, 2 * np.pi), 1.0, jnp.maximum(cl, ch))
    mn = jnp.where(full | _contains_mod(lo, hi, np.pi, 2 * np.pi), -1.0, jnp.minimum(cl, ch))
    return mn, mx


def _imul(c, lo, hi):
    return jnp.minimum(c * lo, c * hi), jnp.maximum(c * lo, c * hi)


def _iadd(*ivs):
    return sum(i[0] for i in ivs), sum(i[1] for i in ivs)


def _sa(x):
    """Map into (-pi, pi] (Algorithm 1's SA)."""
    y = x - 2 * np.pi * jnp.floor((x + np.pi) / (2 * np.pi))
    return jnp.where(y <= -np.pi, y + 2 * np.pi, y)


def _arc(x, y):
    """[x, y] (0 <= y - x <= 2 pi) on the circle as two intervals in [-pi, pi] (SI)."""
    X = _sa(x)
    Y = X + (y - x)
    wraps = Y > np.pi
    lo = jnp.stack([X, jnp.where(wraps, -np.pi, jnp.inf)])
    hi = jnp.stack([jnp.minimum(Y, np.pi), jnp.where(wraps, Y - 2 * np.pi, -jnp.inf)])
    return lo, hi


def _permission_single(R, p, P: ArmParams, K: int):
    dt = p.dtype
    a0, d2, d4 = P.a0, P.d2, P.d4
    px, py, z = p[0], p[1], p[2]
    r = jnp.sqrt(px * px + py * py)
    psi = jnp.arctan2(px, py)
    rho2 = jnp.dot(p, p)
    l2 = d2 * d2 + d4 * d4 - a0 * a0
    r_s = jnp.where(r > _EPS, r, 1.0)
    alpha = -(d2 / a0) ** 2
    beta = (rho2 - l2) * d2 / (d4 * a0 * a0)
    gamma = (r / d4) ** 2 - ((rho2 - l2) / (2 * a0 * d4)) ** 2
    A = jnp.array([[alpha * d4 ** 2, d4 * (d4 * beta - 2 * d2), -d2 ** 2 + d4 ** 2 * (gamma - 1)],
                   [0.0 * z, 2 * z * d4, 2 * z * d2],
                   [-d4 ** 2 * (1 + alpha), -beta * d4 ** 2, -z * z - d4 ** 2 * (gamma - 1)]])
    lo, hi = P.lower, P.upper
    lam = _cos_image(lo[1], hi[1])                          # cos over Theta1
    c2l, c2h = _cos_image(2 * lo[1], 2 * hi[1])
    lam2 = (0.5 * (1 + c2l), 0.5 * (1 + c2h))               # cos^2 over Theta1
    cols = [_iadd(_imul(A[0, j], *lam2), _imul(A[1, j], *lam), (A[2, j], A[2, j]))
            for j in range(3)]
    (al, ah), (bl, bh), (gl, gh) = cols
    # V1 (4.57)
    v1a = _inter(_inter(_sqi(-al, -bl, -gl), _sqi(ah, bh, gh), 4), _box(0.0, 1.0, dt), 4)
    v1b = _inter(_inter(_sqi(-al, -bh, -gl), _sqi(ah, bl, gh), 4), _box(-1.0, 0.0, dt), 4)
    V1 = _norm(jnp.concatenate([v1a[0], v1b[0]]), jnp.concatenate([v1a[1], v1b[1]]), 8)
    # V2 (4.58-4.60): sin^2 over Theta2
    c22l, c22h = _cos_image(2 * lo[2], 2 * hi[2])
    wl, wh = 0.5 * (1 - c22h), 0.5 * (1 - c22l)
    V2 = _inter(_inter(_sqi(alpha + wl, beta, gamma - wl), _sqi(-alpha - wh, -beta, wh - gamma), 4),
                _box(-1.0, 1.0, dt), 4)
    V3 = _cos_image(lo[3], hi[3])
    V = _inter(_inter(V1, V2, 8), (V3[0][None], V3[1][None]), 8)
    # U_i = [a - b v_h, a - b v_l] (b > 0), clipped to [-1, 1]; zeta = asin
    a = (rho2 - l2) / (2 * a0 * r_s)
    b = d2 * d4 / (a0 * r_s)
    ul, uh = a - b * V[1], a - b * V[0]
    nonempty = (V[0] <= V[1]) & (ul <= 1) & (uh >= -1)
    zl = jnp.arcsin(jnp.clip(ul, -1, 1))
    zh = jnp.arcsin(jnp.clip(uh, -1, 1))
    arcs_lo, arcs_hi = [], []
    for x, y in ((zl - psi, zh - psi), (np.pi - zh - psi, np.pi - zl - psi)):
        alo, ahi = jax.vmap(_arc)(x, y)
        arcs_lo.append(jnp.where(nonempty[:, None], alo, jnp.inf))
        arcs_hi.append(jnp.where(nonempty[:, None], ahi, -jnp.inf))
    clo = jnp.concatenate([a.ravel() for a in arcs_lo])
    chi = jnp.concatenate([a.ravel() for a in arcs_hi])
    # copies one turn up and down: Theta0 may extend beyond [-pi, pi]
    slo = jnp.concatenate([clo - 2 * np.pi, clo, clo + 2 * np.pi])
    shi = jnp.concatenate([chi - 2 * np.pi, chi, chi + 2 * np.pi])
    circle = _norm(slo, shi, 3 * clo.size)
    # target on the shoulder-pan axis (r = 0): phi does not enter c3; keep Theta0 when V is
    # not empty
    anyv = jnp.any(V[0] <= V[1])
    circle = (jnp.where(r > _EPS, circle[0], jnp.where(anyv, -jnp.inf, jnp.inf)),
              jnp.where(r > _EPS, circle[1], jnp.where(anyv, jnp.inf, -jnp.inf)))
    out = _inter(circle, (lo[0][None], hi[0][None]), K, MERGE_GAP)
    lo_o, hi_o = out
    used = lo_o <= hi_o
    bounds = jnp.stack([jnp.where(used, lo_o, jnp.nan), jnp.where(used, hi_o, jnp.nan)], -1)
    return bounds, jnp.sum(used).astype(jnp.int32)


def permission_set(T, *, chain=None, frame: str = "wrist", max_intervals: int = 8) -> IntervalSet:
    """The permission set ``Phi`` of the shoulder-pan angle for targets ``T (..., 4, 4)``
    (thesis 4.2.3, eqs. 4.53-4.63, Algorithm 1, with the spec's corrections: the sign choice
    ``x if z > 0 else y``, the swapped bounds of the printed ``alpha_h`` and of ``U_i``).

    A necessary condition: for ``phi`` outside the set no solution has ``theta0 .. theta3``
    inside the chain's limits; inside it a solution may exist (the exactly feasible set is a
    subset). Returns an :class:`IntervalSet` with at most ``max_intervals`` intervals (radians,
    inside ``Theta0``) per target."""
    if isinstance(max_intervals, bool) or not isinstance(max_intervals, (int, np.integer)) \
            or max_intervals < 1:
        raise ValueError(f"max_intervals must be a positive integer, got {max_intervals!r}")
    R, p = wrist_target(T, chain=chain, frame=frame)
    P = arm_params(chain, p.dtype)
    lead = p.shape[:-1]
    b, c = _permission_batch(R.reshape(-1, 3, 3), p.reshape(-1, 3), P, K=int(max_intervals))
    return IntervalSet(b.reshape(lead + (int(max_intervals), 2)), c.reshape(lead))


@functools.partial(jax.jit, static_argnames=("K",))
def _permission_batch(R, p, P: ArmParams, *, K: int):
    return jax.vmap(lambda a, x: _permission_single(a, x, P, K))(R, p)


# ---------------------------------------------------------------------- redundancy Jacobian
def constraint_residuals(phi, theta, R, p, a0, d2, d4):
    """The kinematic constraints ``e(phi, theta) (6,)`` of (A.3) as corrected in the spec
    (``theta = (theta1 .. theta6)``): zero exactly at the closed-form solutions."""
    px, py, pz = p[0], p[1], p[2]
    r = jnp.sqrt(px * px + py * py)
    psi = jnp.arctan2(px, py)
    rho2 = px * px + py * py + pz * pz
    l2 = d2 * d2 + d4 * d4 - a0 * a0
    alpha = -(d2 / a0) ** 2
    beta = (rho2 - l2) * d2 / (d4 * a0 * a0)
    gamma = (r / d4) ** 2 - ((rho2 - l2) / (2 * a0 * d4)) ** 2
    t1, t2, t3, t4, t5, t6 = [theta[i] for i in range(6)]
    c0, s0 = jnp.cos(phi), jnp.sin(phi)
    c1, s1 = jnp.cos(t1), jnp.sin(t1)
    c2, s2 = jnp.cos(t2), jnp.sin(t2)
    c3, s3 = jnp.cos(t3), jnp.sin(t3)
    c4, s4 = jnp.cos(t4), jnp.sin(t4)
    c5, s5 = jnp.cos(t5), jnp.sin(t5)
    c6 = jnp.cos(t6)
    z3 = jnp.stack([-s3 * s2 * s0 + c2 * c1 * c0 * s3 + c3 * c0 * s1,
                    c0 * s3 * s2 + c2 * c1 * s3 * s0 + c3 * s1 * s0,
                    c3 * c1 - c2 * s3 * s1])
    y3 = jnp.stack([-c2 * s0 - c1 * c0 * s2, c2 * c0 - c1 * s2 * s0, s2 * s1])
    a, n = R[:, 2], R[:, 0]
    e1 = 2 * d2 * d4 * c3 + 2 * a0 * r * jnp.sin(phi + psi) - rho2 + l2
    e2 = alpha * c3 ** 2 + beta * c3 - s2 ** 2 * s3 ** 2 + gamma
    e3 = d2 * c1 + d4 * (c3 * c1 - c2 * s3 * s1) - pz
    e4 = c5 - jnp.dot(z3, a)
    e5 = s5 * s4 - jnp.dot(y3, a)
    e6 = c6 * s5 + jnp.dot(z3, n)
    return jnp.stack([e1, e2, e3, e4, e5, e6])


def _jacobian_single(R, p, q, P: ArmParams):
    f = lambda ph, th: constraint_residuals(ph, th, R, p, P.a0, P.d2, P.d4)  # noqa: E731
    E = jax.jacfwd(f, argnums=1)(q[0], q[1:])
    F = jax.jacfwd(f, argnums=0)(q[0], q[1:])
    J = -jnp.linalg.solve(E, F)
    return jnp.concatenate([jnp.ones((1,), q.dtype), J])


def redundancy_jacobian(T, q, *, chain=None, frame: str = "wrist"):
    """The redundancy Jacobian ``J = d theta / d phi = -E^-1 F`` (4.5) of the solution
    ``q (..., 7)`` (``q[..., 0] = phi``) for targets ``T (..., 4, 4)``: ``(..., 7)`` with
    ``J[..., 0] = 1``. ``E`` and ``F`` are the autodiff derivatives of the constraints
    (A.3), so this is (A.4-A.6) with the corrected ``e51``. Undefined (inf/NaN) at the
    singularities ``theta2 = 0``, ``theta3 = 0``, ``theta5 = 0`` (4.2.2.4)."""
    R, p = wrist_target(T, chain=chain, frame=frame)
    P = arm_params(chain, p.dtype)
    q = jnp.asarray(q, p.dtype)
    if q.shape[-1:] != (7,):
        raise ValueError(f"q must have shape (..., 7), got {q.shape}")
    try:
        lead = jnp.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    except ValueError:
        raise ValueError(f"q of shape {q.shape} does not broadcast against the targets' batch "
                         f"shape {p.shape[:-1]}") from None
    Rb = jnp.broadcast_to(R, lead + (3, 3)).reshape(-1, 3, 3)
    pb = jnp.broadcast_to(p, lead + (3,)).reshape(-1, 3)
    qb = jnp.broadcast_to(q, lead + (7,)).reshape(-1, 7)
    return _jacobian_batch(Rb, pb, qb, P).reshape(lead + (7,))


@jax.jit
def _jacobian_batch(R, p, q, P: ArmParams):
    return jax.vmap(lambda a, b, c: _jacobian_single(a, b, c, P))(R, p, q)


# ---------------------------------------------------------------------- feasible step
def step_interval(q, J, lower, upper, limited, *, max_step=None):
    """Feasible interval of ``dphi`` (4.64-4.66) from the linearisation ``q + J dphi``:
    ``Delta_i = [(lo_i - q_i) / J_i, (hi_i - q_i) / J_i]`` (swapped when ``J_i < 0``) for limited
    joints, and ``|J_i dphi| <= max_step_i`` (speed limit times the time step; unlimited
    joints get only this one) when given. Returns ``(lo, hi)``; single problem, ``q`` / ``J``
    of the same shape ``(n,)`` or ``(n, r)`` with ``dphi`` along a direction (see orr)."""
    Js = jnp.where(J == 0, 1.0, J)
    a = (lower - q) / Js
    b = (upper - q) / Js
    lo_i = jnp.where(J > 0, a, b)
    hi_i = jnp.where(J > 0, b, a)
    use = limited & (J != 0)
    lo = jnp.max(jnp.where(use, lo_i, -jnp.inf))
    hi = jnp.min(jnp.where(use, hi_i, jnp.inf))
    if max_step is not None:
        ms = jnp.broadcast_to(jnp.asarray(max_step, q.dtype), q.shape)
        aj = jnp.abs(J)
        lim = jnp.where(aj > 0, ms / jnp.where(aj > 0, aj, 1.0), jnp.inf)
        lo = jnp.maximum(lo, -jnp.min(lim))
        hi = jnp.minimum(hi, jnp.min(lim))
    return lo, hi


def feasible_step(T, q, *, chain=None, frame: str = "wrist", max_step=None, permission=None):
    """The feasible step interval ``Delta = Delta_{1-6} & Delta_0`` (4.64-4.66) of ``dphi``
    at the solution ``q (..., 7)`` for targets ``T``: ``(lo (...), hi (...))``. ``Delta_0`` is
    the permission-set interval holding ``phi = q[..., 0]`` (computed when ``permission`` is
    None); ``max_step``: per-joint speed limit times time step (rad), optional."""
    P = arm_params(chain, jnp.result_type(q, float))
    J = redundancy_jacobian(T, q, chain=chain, frame=frame)
    q = jnp.asarray(q, J.dtype)
    if permission is None:
        permission = permission_set(T, chain=chain, frame=frame)
    lead = J.shape[:-1]
    bounds = jnp.broadcast_to(permission.bounds, lead + permission.bounds.shape[-2:])
    ms = jnp.full((7,), jnp.inf, J.dtype) if max_step is None else \
        jnp.broadcast_to(jnp.asarray(max_step, J.dtype), (7,))
    lo, hi = _delta_batch(jnp.broadcast_to(q, lead + (7,)).reshape(-1, 7), J.reshape(-1, 7),
                          bounds.reshape(-1, bounds.shape[-2], 2), ms, P)
    return lo.reshape(lead), hi.reshape(lead)


@jax.jit
def _delta_batch(q, J, b, ms, P: ArmParams):
    fn = lambda qq, jj: step_interval(qq, jj, P.lower, P.upper, P.limited,  # noqa: E731
                                      max_step=ms)
    lo, hi = jax.vmap(fn)(q, J)
    phi = q[:, 0]
    inside = (phi[:, None] >= b[..., 0]) & (phi[:, None] <= b[..., 1])
    l0 = jnp.max(jnp.where(inside, b[..., 0], -jnp.inf), -1) - phi
    h0 = jnp.min(jnp.where(inside, b[..., 1], jnp.inf), -1) - phi
    none = ~jnp.any(inside, -1)
    lo = jnp.where(none, 0.0, jnp.maximum(lo, l0))
    hi = jnp.where(none, 0.0, jnp.minimum(hi, h0))
    return lo, hi
