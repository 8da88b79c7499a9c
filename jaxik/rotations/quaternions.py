"""Unit quaternions ``(eta, eps_1, eps_2, eps_3)`` (scalar first, thesis 5.2.2): Shepperd's
extraction from a rotation matrix, the matrix of a quaternion, product, conjugate and the
sign-canonical representative."""

from __future__ import annotations

import jax.numpy as jnp

from ._util import check_last, fsum

__all__ = ["canonical_quat", "quat_from_matrix", "matrix_from_quat", "quat_multiply",
           "quat_conjugate"]


def canonical_quat(q):
    """The sign-canonical representative of ``+-q``: ``eta > 0``; when ``eta == 0`` (a half
    turn) the first non-zero vector component is made positive. Gradients pass through the
    (piecewise constant) sign."""
    q = check_last(q, (4,), "q")
    s = jnp.sign(q[..., 0])
    for i in (1, 2, 3):
        s = jnp.where(s == 0, jnp.sign(q[..., i]), s)
    s = jnp.where(s == 0, 1.0, s).astype(q.dtype)
    return q * s[..., None]


def quat_from_matrix(R, canonical: bool = True):
    """Unit quaternion ``(eta, eps)`` of a rotation matrix by Shepperd's method (thesis 5.2.2).

    The thesis pivots on the largest diagonal element; Shepperd's full method also considers
    the trace, i.e. it picks the largest of ``4 eta^2 = 1 + tr R`` and
    ``4 eps_u^2 = 1 + 2 r_uu - tr R`` so the division is always by a number ``>= 1``. All four
    candidates are computed branch-free with guarded square roots (double where), so values
    and gradients are finite for every rotation, including half turns.

    ``canonical=True`` returns the representative with ``eta >= 0`` (:func:`canonical_quat`).
    """
    R = check_last(R, (3, 3), "R")
    r = [[R[..., i, j] for j in range(3)] for i in range(3)]
    t = jnp.stack([1 + r[0][0] + r[1][1] + r[2][2],
                   1 + r[0][0] - r[1][1] - r[2][2],
                   1 - r[0][0] + r[1][1] - r[2][2],
                   1 - r[0][0] - r[1][1] + r[2][2]], -1)
    k = jnp.argmax(t, axis=-1)
    # The selected t is >= 1 (the four sum to 4); unselected ones get a harmless argument.
    s = jnp.sqrt(jnp.where(t > 0.25, t, 1.0))
    d = 0.5 / s
    s0, s1, s2, s3 = (s[..., i] for i in range(4))
    d0, d1, d2, d3 = (d[..., i] for i in range(4))
    a = r[2][1] - r[1][2]  # 4 eta eps_1
    b = r[0][2] - r[2][0]  # 4 eta eps_2
    c = r[1][0] - r[0][1]  # 4 eta eps_3
    xy = r[0][1] + r[1][0]
    xz = r[0][2] + r[2][0]
    yz = r[1][2] + r[2][1]
    cands = jnp.stack([
        jnp.stack([0.5 * s0, a * d0, b * d0, c * d0], -1),
        jnp.stack([a * d1, 0.5 * s1, xy * d1, xz * d1], -1),
        jnp.stack([b * d2, xy * d2, 0.5 * s2, yz * d2], -1),
        jnp.stack([c * d3, xz * d3, yz * d3, 0.5 * s3], -1),
    ], -2)
    q = jnp.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    return canonical_quat(q) if canonical else q


def matrix_from_quat(q):
    """Rotation matrix of a quaternion ``(eta, eps)``; a non-unit ``q`` is normalized
    implicitly (the homogeneous form divides by ``|q|^2``)."""
    q = check_last(q, (4,), "q")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 / fsum(q * q, -1)
    return jnp.stack([
        jnp.stack([1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)], -1),
        jnp.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)], -1),
        jnp.stack([s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)], -1),
    ], -2)


def quat_multiply(a, b):
    """Hamilton product ``a * b`` (scalar first); ``R(a * b) = R(a) @ R(b)``."""
    a = check_last(a, (4,), "a")
    b = check_last(b, (4,), "b")
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_conjugate(q):
    """``(eta, -eps)``: the inverse of a unit quaternion."""
    q = check_last(q, (4,), "q")
    return q * jnp.asarray([1, -1, -1, -1], q.dtype)
