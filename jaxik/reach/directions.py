"""The orientations sampled in every voxel of a reachability map: ``directions`` approach
directions spread evenly over the sphere (a Fibonacci sphere), times ``rolls`` rotations about
each.

Approach directions (:func:`fibonacci_sphere`): point ``i`` of ``n`` has height
``z_i = 1 - (2 i + 1) / n`` and azimuth ``i * pi * (3 - sqrt(5))`` (the golden angle), so every
point stands for the same area ``4 pi / n`` of the sphere, and neighbours are about
``sqrt(4 pi / n)`` rad apart (0.50 rad, 29 deg, for 50 directions).

Orientation of sample ``(d, r)`` (:func:`sample_rotations`): as in Reuleaux, the
end-effector sits at the voxel centre with its approach axis (its ``z`` axis) pointing from the
sphere point ``d`` towards the centre, ``z = -d``; its ``x`` axis is the world ``z`` axis
projected on the plane normal to ``z`` (the world ``x`` axis where ``d`` is vertical), turned
about ``z`` by ``2 pi r / rolls``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fibonacci_sphere", "sample_rotations", "sample_poses", "check_count",
           "spacing"]

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def check_count(n, name: str) -> int:
    """``n`` as an integer >= 1; a ``ValueError`` naming ``name`` otherwise."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def spacing(n: int) -> float:
    """The typical angle (rad) between neighbouring directions of an ``n``-point Fibonacci
    sphere, ``sqrt(4 pi / n)`` (capped at pi)."""
    return float(min(np.pi, np.sqrt(4.0 * np.pi / n)))


def fibonacci_sphere(n) -> np.ndarray:
    """``n`` unit vectors ``(n, 3)`` spread evenly over the sphere (module docstring)."""
    n = check_count(n, "directions")
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * GOLDEN_ANGLE
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def sample_rotations(directions, rolls=1) -> np.ndarray:
    """Rotation matrices ``(D * rolls, 3, 3)`` of the samples, direction-major (sample
    ``d * rolls + r``): approach axis ``z = -direction``, ``x`` from the world ``z`` axis,
    turned by ``2 pi r / rolls`` about ``z`` (module docstring). ``directions``: an integer
    (a Fibonacci sphere of that many) or unit vectors ``(D, 3)``."""
    rolls = check_count(rolls, "rolls")
    if isinstance(directions, (int, np.integer)) and not isinstance(directions, bool):
        d = fibonacci_sphere(directions)
    else:
        d = np.asarray(directions, np.float64)
        if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
            raise ValueError(f"directions must be an integer >= 1 or unit vectors (D, 3), "
                             f"got {directions!r}")
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
    z = -d
    up = np.where(np.abs(z[:, 2:3]) > 1.0 - 1e-9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    x = up - np.sum(up * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R0 = np.stack([x, y, z], axis=-1)                      # columns: x, y, z axes
    a = 2.0 * np.pi * np.arange(rolls) / rolls
    c, s = np.cos(a), np.sin(a)
    Rz = np.zeros((rolls, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    return np.einsum("dij,rjk->drik", R0, Rz).reshape(-1, 3, 3)


def sample_poses(centers, rotations) -> np.ndarray:
    """Poses ``(V * S, 4, 4)``, voxel-major: pose ``v * S + s`` has rotation ``s`` at
    centre ``v``."""
    centers = np.asarray(centers, np.float64)
    rotations = np.asarray(rotations, np.float64)
    V, S = len(centers), len(rotations)
    T = np.zeros((V, S, 4, 4))
    T[:, :, :3, :3] = rotations[None]
    T[:, :, :3, 3] = centers[:, None]
    T[:, :, 3, 3] = 1.0
    return T.reshape(V * S, 4, 4)
