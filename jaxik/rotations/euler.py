"""Euler angles (thesis 5.2.4): the 12 axis sequences, intrinsic (upper case) and extrinsic
(lower case), to and from rotation matrices, with the gimbal-lock flag."""

from __future__ import annotations

import math

import jax.numpy as jnp

from ._util import check_last, dtype_eps, matmul, safe_norm

__all__ = ["EULER_SEQUENCES", "matrix_from_euler", "euler_from_matrix", "euler_singular"]


_AX = {"x": 0, "y": 1, "z": 2}
#: The 12 axis sequences; upper case = intrinsic (rotating axes), lower case = extrinsic
#: (fixed axes), the convention of ``scipy.spatial.transform.Rotation``.
EULER_SEQUENCES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX",
                   "XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")


def _parse_seq(seq: str):
    if not isinstance(seq, str) or len(seq) != 3 or not (seq.isupper() or seq.islower()) \
            or seq.upper() not in EULER_SEQUENCES:
        raise ValueError(f"seq must be one of {list(EULER_SEQUENCES)} (intrinsic) or their "
                         f"lower-case forms (extrinsic), got {seq!r}")
    return seq.isupper(), tuple(_AX[c] for c in seq.lower())


def _elementary(axis: int, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, l = jnp.zeros_like(angle), jnp.ones_like(angle)
    if axis == 0:
        rows = [[l, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        rows = [[c, o, s], [o, l, o], [-s, o, c]]
    else:
        rows = [[c, -s, o], [s, c, o], [o, o, l]]
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def matrix_from_euler(angles, seq: str):
    """Rotation matrix of three Euler angles (..., 3) for axis sequence ``seq`` (5.2.4):
    intrinsic ``"ABC"``: ``R_A(a) R_B(b) R_C(c)``; extrinsic ``"abc"``: ``R_c(c) R_b(b) R_a(a)``."""
    intrinsic, axes = _parse_seq(seq)
    angles = check_last(angles, (3,), "angles")
    Rs = [_elementary(ax, angles[..., k]) for k, ax in enumerate(axes)]
    return matmul(matmul(Rs[0], Rs[1]), Rs[2]) if intrinsic else matmul(matmul(Rs[2], Rs[1]), Rs[0])


def _euler_intrinsic(R, axes, tol):
    """Intrinsic angles and the gimbal-lock mask for R = R_i(a) R_j(b) R_k(c)."""
    i, j, k = axes
    proper = i == k
    l = 3 - i - j  # the axis not in {i, j}
    # parity of (i, j, l): e_i x e_j = par e_l
    par = 1.0 if (j - i) % 3 == 1 else -1.0
    Rm = lambda a, b: R[..., a, b]  # noqa: E731
    if proper:
        sb = safe_norm(jnp.stack([Rm(i, j), Rm(i, l)], -1))
        cb = Rm(i, i)
        b = jnp.arctan2(sb, cb)
        lock = sb < tol
        a_num, a_den = Rm(j, i), -par * Rm(l, i)
        c_num, c_den = Rm(i, j), par * Rm(i, l)
        # lock: c = 0, R[:, j] = R_i(a) e_j = cos a e_j + par sin a e_l
        la_num, la_den = par * Rm(l, j), Rm(j, j)
    else:
        sb = par * Rm(i, k)
        cb = safe_norm(jnp.stack([Rm(i, i), Rm(i, j)], -1))
        b = jnp.arctan2(sb, cb)
        lock = cb < tol
        a_num, a_den = -par * Rm(j, k), Rm(k, k)
        c_num, c_den = -par * Rm(i, j), Rm(i, i)
        # lock: c = 0, R[:, j] = R_i(a) e_j = cos a e_j + par sin a e_k
        la_num, la_den = par * Rm(k, j), Rm(j, j)
    one = jnp.ones_like(b)
    zero = jnp.zeros_like(b)
    a = jnp.where(lock, jnp.arctan2(la_num, la_den),
                  jnp.arctan2(jnp.where(lock, zero, a_num), jnp.where(lock, one, a_den)))
    c = jnp.where(lock, zero,
                  jnp.arctan2(jnp.where(lock, zero, c_num), jnp.where(lock, one, c_den)))
    return jnp.stack([a, b, c], -1), lock


def _lock_tol(R):
    return math.sqrt(dtype_eps(R))


def euler_from_matrix(R, seq: str):
    """Euler angles (..., 3) of ``R`` for axis sequence ``seq`` (5.2.4), the inverse of
    :func:`matrix_from_euler`: first and last angle in ``(-pi, pi]``, the middle one in
    ``[-pi/2, pi/2]`` (Tait-Bryan) or ``[0, pi]`` (proper Euler).

    Singular at gimbal lock (middle angle at ``+-pi/2`` for Tait-Bryan, at ``0`` or ``pi`` for
    proper Euler sequences): the first and last axes align and only their sum (or
    difference) is defined. Within ``sqrt(eps)`` of the lock the last angle is set to 0 and the
    first one absorbs the rotation (values and gradients stay finite, but the map is
    discontinuous there); :func:`euler_singular` flags that region."""
    intrinsic, axes = _parse_seq(seq)
    R = check_last(R, (3, 3), "R")
    if intrinsic:
        return _euler_intrinsic(R, axes, _lock_tol(R))[0]
    ang, _ = _euler_intrinsic(R, axes[::-1], _lock_tol(R))
    return ang[..., ::-1]


def euler_singular(R, seq: str, tol=None):
    """Boolean mask (...,): ``R`` is within ``tol`` (default ``sqrt(eps)``, measured as
    ``|cos b|`` / ``|sin b|`` of the middle angle) of gimbal lock for ``seq``."""
    intrinsic, axes = _parse_seq(seq)
    R = check_last(R, (3, 3), "R")
    tol = _lock_tol(R) if tol is None else tol
    return _euler_intrinsic(R, axes if intrinsic else axes[::-1], tol)[1]
