"""Task-space paths used by the thesis's experiments: the S-figure of eq. 6.2 (section 6.3)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["s_figure", "s_figure_path", "S_FIGURE_DURATION"]

#: the S-figure's parameter runs over [0, 8 pi / 3] (t in seconds in the thesis's experiment)
S_FIGURE_DURATION = 8.0 * math.pi / 3.0


def s_figure(t, a=0.05, b=0.05):
    """Points ``(..., 3)`` of the S-figure (eq. 6.2), width ``2a``, height ``4b``, in the
    board's y-z plane (x = 0):

    * ``0 <= t < 4 pi/3``: ``y = a cos(t + pi/6)``, ``z = b + b sin(t + pi/6)``;
    * ``4 pi/3 <= t <= 8 pi/3``: ``y = a cos(11 pi/6 - t)``, ``z = b sin(11 pi/6 - t) - b``.
    """
    t = np.asarray(t, float)
    first = t < 4.0 * math.pi / 3.0
    y = np.where(first, a * np.cos(t + math.pi / 6), a * np.cos(11 * math.pi / 6 - t))
    z = np.where(first, b + b * np.sin(t + math.pi / 6), b * np.sin(11 * math.pi / 6 - t) - b)
    return np.stack([np.zeros_like(t), y, z], -1)


def s_figure_path(n_samples=839, a=0.05, b=0.05, board=None, origin_at_start=True):
    """The S-figure as ``n_samples`` poses ``(n, 4, 4)`` at equal phase steps over
    ``[0, 8 pi/3]`` (the thesis's 839 samples, about 10 ms apart) and the sample spacing
    ``dt`` (s): ``(poses, dt)``.

    ``board`` (3x3 rotation, default identity) maps board coordinates to base axes: with the
    identity the board is the base's y-z plane (the figure drawn facing the robot). The
    orientation is constant (identity rotations). ``origin_at_start=True`` subtracts ``S(0)``
    so the path starts at zero, as a relative projection (``track(..., relative=True)``)
    needs: ``S(0) = (0, 0.866 a, 1.5 b)`` is not the origin."""
    if int(n_samples) < 2:
        raise ValueError(f"n_samples must be >= 2, got {n_samples!r}")
    t = np.linspace(0.0, S_FIGURE_DURATION, int(n_samples))
    p = s_figure(t, a, b)
    if origin_at_start:
        p = p - p[:1]
    R = np.eye(3) if board is None else np.asarray(board, float)
    if R.shape != (3, 3):
        raise ValueError(f"board must be a 3x3 rotation, got shape {R.shape}")
    P = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
    P[:, :3, 3] = p @ R.T
    return P, float(t[1] - t[0])
