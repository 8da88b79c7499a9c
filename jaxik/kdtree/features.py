"""Pose feature vectors for nearest-neighbour lookup of starting points (thesis 3.2.2).

A kd-tree measures Euclidean distance, so a pose ``T`` (4x4) is mapped to a vector whose
distances mean something: the position in metres, followed by an orientation feature scaled
by ``weight``, the length (metres) that should count like one radian of rotation. For a
rotation of small angle ``theta`` between two poses the feature distance is approximately
``sqrt(|dp|^2 + (weight * theta)^2)`` in both orientation encodings:

* ``"matrix"`` (default, 12-D): the three rotation-matrix columns times ``weight / sqrt(2)``.
  ``||R1 - R2||_F = 2 sqrt(2) sin(theta/2)``, so the orientation distance is exactly
  ``2 weight sin(theta/2)``: continuous, monotone in the angle on ``[0, pi]`` and invariant
  under rotating both poses (left or right) by the same rotation.
* ``"quaternion"`` (7-D): the unit quaternion ``(w, x, y, z)`` made sign-canonical (first
  non-zero component positive, i.e. ``w >= 0``) times ``2 weight``. For two rotations in the
  same hemisphere the distance is ``4 weight sin(theta/4)``. The encoding is compact but
  discontinuous where ``w`` changes sign (rotations near a half-turn), where a near neighbour
  in rotation can be far in features; prefer ``"matrix"`` unless memory matters.
* ``"none"`` (3-D): position only, for position-only tasks.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ORIENTATIONS", "feature_dim", "pose_features", "canonical_quaternion"]

ORIENTATIONS = ("matrix", "quaternion", "none")
_DIMS = {"matrix": 12, "quaternion": 7, "none": 3}


def feature_dim(orientation: str = "matrix") -> int:
    """Length of the feature vector for ``orientation``."""
    check_orientation(orientation)
    return _DIMS[orientation]


def check_orientation(orientation):
    if orientation not in ORIENTATIONS:
        raise ValueError(f"orientation must be one of {ORIENTATIONS}, got {orientation!r}")


def check_weight(weight):
    w = jnp.asarray(weight)
    if w.ndim != 0:
        raise ValueError(f"weight must be a scalar, got shape {tuple(w.shape)}")
    if not isinstance(w, jax.core.Tracer):
        v = float(w)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"weight must be a positive finite number (metres per radian), "
                             f"got {v}")
    return w


def canonical_quaternion(R):
    """Unit quaternion ``(w, x, y, z)`` of rotation matrices ``R`` ``(..., 3, 3)``, with the
    sign chosen so that the first non-zero component is positive (``q`` and ``-q`` are the
    same rotation; this picks one). Shepperd's method: the branch with the largest diagonal
    term, so the result is accurate for every rotation, half-turns included."""
    R = jnp.asarray(R)
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    # four candidate (unnormalized) quaternions, each well conditioned in its own branch
    cands = jnp.stack([
        jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                   R[..., 1, 0] - R[..., 0, 1]], -1),
        jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + r00 - r11 - r22,
                   R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
        jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                   1 - r00 + r11 - r22, R[..., 1, 2] + R[..., 2, 1]], -1),
        jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                   R[..., 1, 2] + R[..., 2, 1], 1 - r00 - r11 + r22], -1),
    ], -2)  # (..., 4, 4)
    pick = jnp.argmax(jnp.stack([tr, r00, r11, r22], -1), axis=-1)
    q = jnp.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    # sign: first non-zero component positive
    nz = q != 0
    first = jnp.argmax(nz, axis=-1)
    lead = jnp.take_along_axis(q, first[..., None], axis=-1)
    return jnp.where(lead < 0, -q, q)


def pose_features(T, orientation: str = "matrix", weight=0.1):
    """Feature vectors ``(..., feature_dim(orientation))`` of poses ``T`` ``(..., 4, 4)``:
    ``[x, y, z, weight * orientation feature]`` (see the module notes for the encodings and
    the meaning of ``weight``: metres that count like one radian; default 0.1 m).

    Pure jax: broadcasts over leading axes, works under ``jit``/``vmap``; ``weight`` is an
    array argument, so changing it does not recompile.
    """
    check_orientation(orientation)
    T = jnp.asarray(T)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T must have shape (..., 4, 4), got shape {tuple(T.shape)}")
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(jnp.result_type(float))
    w = check_weight(weight).astype(T.dtype)
    p = T[..., :3, 3]
    if orientation == "none":
        return p
    R = T[..., :3, :3]
    if orientation == "matrix":
        cols = jnp.swapaxes(R, -1, -2).reshape(R.shape[:-2] + (9,))  # column-major: c0, c1, c2
        o = cols * (w / np.sqrt(2.0)).astype(T.dtype)
    else:
        o = canonical_quaternion(R) * (2 * w)
    return jnp.concatenate([p, o], axis=-1)
