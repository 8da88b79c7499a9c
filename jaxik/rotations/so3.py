"""SO(3) log / exp, angle-axis, rotation angles and the skew / vee maps (thesis 5.2.1-5.2.3:
the Euler-Rodrigues formula, eq. 5.10)."""

from __future__ import annotations

import jax.numpy as jnp

from ._util import as_float, check_last, dtype_eps, fsum, matmul, safe_norm, transpose
from .quaternions import quat_from_matrix

__all__ = ["skew", "vee", "sin_vector", "log_from_quat", "log", "exp",
           "angle_axis_from_matrix", "matrix_from_angle_axis", "rotation_angle", "angle_between"]


def skew(v):
    """The skew-symmetric matrix ``(v x)`` of a 3-vector, ``(..., 3) -> (..., 3, 3)``."""
    v = check_last(v, (3,), "v")
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1),
                      jnp.stack([z, o, -x], -1),
                      jnp.stack([-y, x, o], -1)], -2)


def vee(S):
    """Inverse of :func:`skew` applied to the skew part of ``S``: ``vee((S - S^T) / 2)``."""
    S = check_last(S, (3, 3), "S")
    return 0.5 * jnp.stack([S[..., 2, 1] - S[..., 1, 2],
                            S[..., 0, 2] - S[..., 2, 0],
                            S[..., 1, 0] - S[..., 0, 1]], -1)


def sin_vector(R):
    """``axial(R) = sin(phi) u`` (thesis 5.2.3, the relation below eq. 5.10): the linear
    parametrization vector. Smooth everywhere, but it vanishes at a half-turn as well as at
    the identity."""
    return vee(check_last(R, (3, 3), "R"))


def log_from_quat(q):
    """Rotation vector ``phi u`` (``phi`` in ``[0, pi]``) of a canonical unit quaternion."""
    w, v = q[..., 0], q[..., 1:]
    n2 = fsum(v * v, -1)
    small = n2 < dtype_eps(q)
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    w_s = jnp.where(small, w, 1.0)
    # 2 atan2(n, w) / n; Taylor 2/w (1 - n^2 / (3 w^2)) near the identity (w ~ 1 there).
    f = jnp.where(small, 2.0 / w_s * (1.0 - n2 / (3.0 * w_s * w_s)),
                  2.0 * jnp.arctan2(n, w) / n)
    return f[..., None] * v


def log(R):
    """Matrix logarithm as a rotation vector ``phi u`` with ``phi`` in ``[0, pi]`` (the
    identity parametrization of 5.2.3.1). Computed from the canonical Shepperd quaternion,
    ``phi = 2 atan2(|eps|, eta)``, with a Taylor branch at the identity; finite with finite
    gradients everywhere. At a half turn ``u`` and ``-u`` describe the same rotation; the
    canonical quaternion sign picks one (this is the genuine branch cut of the log)."""
    return log_from_quat(quat_from_matrix(R))


def exp(omega):
    """Rotation matrix of a rotation vector (Euler-Rodrigues formula, eq. 5.10):
    ``R = I + sin(phi)/phi (w x) + (1 - cos phi)/phi^2 (w x)^2`` with ``phi = |w|``; the
    coefficients use Taylor branches near zero and the cancellation-free form
    ``(1 - cos phi) / phi^2 = (sin(phi/2) / (phi/2))^2 / 2``."""
    omega = check_last(omega, (3,), "omega")
    t2 = fsum(omega * omega, -1)
    small = t2 < dtype_eps(omega)
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    h = 0.5 * t
    A = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - t2 / 24.0, 0.5 * (jnp.sin(h) / h) ** 2)
    K = skew(omega)
    eye = jnp.eye(3, dtype=omega.dtype)
    return eye + A[..., None, None] * K + B[..., None, None] * matmul(K, K)


def angle_axis_from_matrix(R):
    """``(phi, u)`` with ``phi`` in ``[0, pi]`` and ``|u| = 1``. At the identity the axis is
    undefined and ``u = (1, 0, 0)`` is returned (with a zero gradient)."""
    q = quat_from_matrix(R)
    v = q[..., 1:]
    n = safe_norm(v)
    phi = 2.0 * jnp.arctan2(n, q[..., 0])
    ok = n > 0
    ex = jnp.zeros_like(v).at[..., 0].set(1.0)
    u = jnp.where(ok[..., None], v / jnp.where(ok, n, 1.0)[..., None], ex)
    return phi, u


def matrix_from_angle_axis(phi, u):
    """Euler-Rodrigues formula (eq. 5.10) for angle ``phi`` (...,) and axis ``u`` (..., 3)
    (normalized here; a zero axis gives the identity)."""
    phi = as_float(phi)
    u = check_last(u, (3,), "u")
    n = safe_norm(u)
    un = u / jnp.where(n > 0, n, 1.0)[..., None]
    return exp(phi[..., None] * un)


def rotation_angle(R):
    """Rotation angle ``phi`` in ``[0, pi]`` of ``R``, robustly
    ``atan2(|vee(R - R^T)|, tr(R) - 1)`` (``2 sin phi`` and ``2 cos phi``, from eq. 5.10): no
    ``acos`` loss of accuracy near 0 or pi; the gradient is finite (zero at the identity,
    where the angle has a cone-shaped minimum)."""
    R = check_last(R, (3, 3), "R")
    s = safe_norm(2.0 * vee(R))
    c = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0
    return jnp.arctan2(s, c)


def angle_between(R_a, R_b):
    """Angle of the relative rotation ``R_a R_b^T`` (the geodesic distance on SO(3))."""
    R_a = check_last(R_a, (3, 3), "R_a")
    R_b = check_last(R_b, (3, 3), "R_b")
    return rotation_angle(matmul(R_a, transpose(R_b)))
