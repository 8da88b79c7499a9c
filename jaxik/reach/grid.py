"""The voxel grid of a reachability map: the arm's reach estimated from forward kinematics,
voxel centres on the lattice ``resolution * Z^3`` of the chain's world frame, and the voxels
farther than the reach dropped before any IK is run.

The lattice is anchored at the world origin (a centre is ``resolution * (i, j, k)`` for
integers ``i, j, k``), so maps of one robot at one resolution share their voxels whatever the
bounds, and a point's voxel is ``round(p / resolution)`` (:func:`lattice_index`).
"""

from __future__ import annotations

import numpy as np

from ..chain import Chain
from ..kinematics import fk

__all__ = ["estimate_reach", "voxel_centers", "lattice_index", "check_resolution",
           "check_bounds", "REACH_SAMPLES", "REACH_MARGIN"]

#: random configurations whose forward kinematics estimate the reach (:func:`estimate_reach`)
REACH_SAMPLES = 4096
#: the sampled reach is enlarged by this factor: random samples fall short of the stretched
#: arm, whose configurations are a set of measure zero
REACH_MARGIN = 1.05


def check_resolution(resolution) -> float:
    """``resolution`` as a finite float > 0 (m); a ``ValueError`` naming it otherwise."""
    try:
        r = float(resolution)
    except (TypeError, ValueError):
        raise ValueError(f"resolution must be a number of metres > 0, got {resolution!r}") \
            from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"resolution must be a number of metres > 0, got {resolution!r}")
    return r


def check_bounds(bounds):
    """``bounds`` as a ``(2, 3)`` float array ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``
    (m), or None; a ``ValueError`` naming it for another shape, non-finite values or an
    inverted (or empty) range."""
    if bounds is None:
        return None
    try:
        b = np.asarray(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got "
                         f"{bounds!r}") from None
    if b.shape != (2, 3):
        raise ValueError(f"bounds must have shape (2, 3) ([[xmin, ymin, zmin], [xmax, ymax, "
                         f"zmax]]), got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"bounds must be finite, got {b.tolist()}")
    bad = [a for a, lo, hi in zip("xyz", b[0], b[1]) if not lo < hi]
    if bad:
        raise ValueError(f"bounds are inverted or empty along {', '.join(bad)}: min must be "
                         f"< max, got {b.tolist()}")
    return b


def estimate_reach(chain: Chain, *, samples: int = REACH_SAMPLES, seed: int = 0, ee=0):
    """``(center (3,), radius)``: a sphere holding every end-effector position the arm can
    reach. The centre is the chain's base origin; the radius is :data:`REACH_MARGIN` times the
    largest distance from it over the forward kinematics of ``samples`` random in-limit
    configurations (:meth:`jaxik.Chain.random_q`)."""
    center = np.asarray(chain.base, np.float64)[:3, 3]
    q = chain.random_q((int(samples),), seed=seed)
    p = np.asarray(fk(chain, q, ee), np.float64)[:, :3, 3]
    radius = float(np.max(np.linalg.norm(p - center, axis=1))) * REACH_MARGIN
    return center, radius


def lattice_index(points, resolution: float) -> np.ndarray:
    """Integer lattice coordinates ``(..., 3)`` of the voxels holding ``points (..., 3)``
    (the nearest centre ``resolution * index``)."""
    return np.rint(np.asarray(points, np.float64) / resolution).astype(np.int64)


def voxel_centers(resolution: float, center, radius: float, bounds=None) -> np.ndarray:
    """Voxel centres ``(V, 3)``: the lattice points ``resolution * (i, j, k)`` within
    ``bounds`` (default the cube around the reach sphere) whose voxel can hold a reachable
    point, i.e. whose centre lies within ``radius + resolution * sqrt(3) / 2`` of ``center``
    (a voxel is dropped only when all of it is out of reach). Ordered by ``x``, then ``y``,
    then ``z`` (C order of the lattice box)."""
    resolution = check_resolution(resolution)
    center = np.asarray(center, np.float64)
    slack = radius + resolution * np.sqrt(3.0) / 2.0
    lo, hi = center - slack, center + slack
    b = check_bounds(bounds)
    if b is not None:
        lo, hi = np.maximum(lo, b[0]), np.minimum(hi, b[1])
    i_lo = np.ceil(lo / resolution - 1e-9).astype(np.int64)
    i_hi = np.floor(hi / resolution + 1e-9).astype(np.int64)
    if np.any(i_hi < i_lo):
        return np.zeros((0, 3))
    axes = [np.arange(a, b_ + 1) for a, b_ in zip(i_lo, i_hi)]
    idx = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    c = idx * resolution
    keep = np.linalg.norm(c - center, axis=1) <= slack
    return c[keep]
