"""The PR2 arm model of the closed form (thesis 4.2.2, Table 4.1): the arm's numbers
(:class:`ArmParams`) from a chain checked to have the PR2 structure, the wrist target of a
pose (``frame="wrist"`` or ``"gripper"``) and the forward kinematics of the wrist."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import REVOLUTE, Chain
from ..robots import load_robot
from ..solvers.inputs import check_targets, is_concrete, orthonormalize

__all__ = ["ArmParams", "arm_params", "check_chain", "check_frame", "inv_transform",
           "wrist_target", "fk_wrist", "wrist_position", "rot_0k"]

#: DH twist angles of the PR2 arm (Table 4.1), degrees
_ALPHAS = (-90.0, 90.0, -90.0, 90.0, -90.0, 90.0, 0.0)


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


def inv_transform(T):
    """Inverse of rigid transforms ``T (..., 4, 4)``."""
    R = jnp.swapaxes(T[..., :3, :3], -1, -2)
    p = -jnp.einsum("...ij,...j->...i", R, T[..., :3, 3])
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], T.dtype), T.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def check_frame(frame):
    if frame not in ("wrist", "gripper"):
        raise ValueError(f"frame must be 'wrist' or 'gripper', got {frame!r}")


def wrist_target(T, *, chain=None, frame: str = "wrist"):
    """Validated targets -> (R_W (..., 3, 3), p_W (..., 3)): the wrist pose relative to the arm
    base (``frame="gripper"``: ``base^-1 T tool^-1``, eq. 4.23). ``R`` is replaced by the
    nearest rotation (the check allows :data:`jaxik.solvers.inputs.ORTHONORMAL_TOL`)."""
    check_frame(frame)
    T = jnp.asarray(check_targets(T, "T"))
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(jnp.result_type(float))
    if frame == "gripper":
        P = arm_params(chain, T.dtype)
        T = inv_transform(P.base) @ T @ inv_transform(P.tool)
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


def rot_0k(q, k):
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
    R = rot_0k(q, 7)
    p = wrist_position(q, P.a0, P.d2, P.d4)
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], R.dtype), R.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)
