"""Small host-side (numpy, float64) helpers for building constant homogeneous transforms.

These run once, when a chain is constructed; nothing here is traced by jax. The traced,
batched kinematics live in :mod:`jaxik.kinematics`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "trans",
    "rpy_matrix",
    "align_z_to",
    "homogeneous",
    "check_homogeneous",
]


def rot_x(angle: float) -> np.ndarray:
    """4x4 rotation about x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=np.float64)


def rot_y(angle: float) -> np.ndarray:
    """4x4 rotation about y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], dtype=np.float64)


def rot_z(angle: float) -> np.ndarray:
    """4x4 rotation about z by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)


def trans(x: float, y: float, z: float) -> np.ndarray:
    """4x4 pure translation."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` as a 4x4 matrix."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def align_z_to(axis) -> np.ndarray:
    """A 4x4 rotation whose z column is the unit vector ``axis``.

    Used to turn a joint about an arbitrary axis ``a`` into a joint about z:
    ``Rot(a, q) = A @ Rot_z(q) @ A.T`` with ``A = align_z_to(a)``.
    """
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"joint axis {axis!r} must be a finite non-zero 3-vector")
    a = a / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, a))
    T = np.eye(4)
    if c > 1.0 - 1e-15:
        return T
    if c < -1.0 + 1e-15:
        return rot_x(np.pi)
    v = np.cross(z, a)
    s = np.linalg.norm(v)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    angle = np.arctan2(s, c)
    T[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)
    return T


def homogeneous(R=None, p=None) -> np.ndarray:
    """Assemble a 4x4 homogeneous matrix from a rotation and a translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=np.float64)
    if p is not None:
        T[:3, 3] = np.asarray(p, dtype=np.float64)
    return T


def check_homogeneous(T, name: str, tol: float = 1e-4) -> np.ndarray:
    """Validate a single 4x4 rigid transform given by a user; returns it as float64 numpy,
    its rotation replaced by the nearest rotation matrix (SVD) and its last row made exact, so
    a transform written with 6 decimals is accepted; off by more than ``tol`` is an error."""
    try:
        A = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 4x4 matrix of numbers, got {T!r}") from None
    if A.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 homogeneous matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    R = A[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > tol or np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation block is not orthonormal with determinant +1")
    if np.max(np.abs(A[3] - np.array([0, 0, 0, 1.0]))) > tol:
        raise ValueError(f"{name} last row must be [0, 0, 0, 1]")
    A = A.copy()
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-14:
        U, _, Vt = np.linalg.svd(R)
        A[:3, :3] = U @ Vt
    A[3] = [0, 0, 0, 1.0]
    return A
