"""Pictures of a reachability map and of a base placement (matplotlib, the ``plot`` extra,
imported inside the functions so the package needs it only to draw).

:func:`plot_map`: horizontal slices of the reachability index (a row of panels, one per
chosen voxel layer ``z``) next to a 3D scatter of the voxels that hold a reachable pose,
coloured by index. :func:`plot_placement`: the base-placement score over the floor (the best
yaw's vote count per cell), with the task positions and the chosen base and its heading.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_map", "plot_placement", "PLOT_MISSING"]

PLOT_MISSING = "plotting needs matplotlib: pip install 'jaxik[plot]'"


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ImportError(PLOT_MISSING) from None
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def _layers(rmap, z, n):
    zs = np.unique(np.rint(rmap.centers[:, 2] / rmap.resolution).astype(np.int64))
    if z is not None:
        want = np.rint(np.atleast_1d(np.asarray(z, np.float64)) / rmap.resolution)
        bad = [float(v) for v, k in zip(np.atleast_1d(z), want) if k not in zs]
        if bad:
            raise ValueError(f"z {bad}: no voxel layer of the map at that height (layers "
                             f"{zs.min() * rmap.resolution:.3f} .. "
                             f"{zs.max() * rmap.resolution:.3f} m)")
        return want.astype(np.int64)
    pick = np.linspace(0, len(zs) - 1, min(n, len(zs)) + 2)[1:-1] if len(zs) > 2 else \
        np.arange(len(zs))
    return zs[np.unique(np.rint(pick).astype(np.int64))]


def plot_map(rmap, path=None, *, z=None, slices: int = 3, dpi: int = 100):
    """Draw ``rmap``'s index: ``slices`` horizontal layers spread over its height (or the
    layers at heights ``z``, m) and a 3D view. Writes a PNG to ``path`` (default
    ``<chain>_reach.png``) and returns the path."""
    plt = _pyplot()
    if isinstance(slices, bool) or not isinstance(slices, (int, np.integer)) or slices < 1:
        raise ValueError(f"slices must be an integer >= 1, got {slices!r}")
    path = os.fspath(path) if path is not None else f"{rmap.chain_name}_reach.png"
    res = rmap.resolution
    layers = _layers(rmap, z, slices)
    k = np.rint(rmap.centers / res).astype(np.int64)
    fig = plt.figure(figsize=(4.2 * (len(layers) + 1), 4.2))
    ext = (k[:, 0].min() - 0.5, k[:, 0].max() + 0.5, k[:, 1].min() - 0.5, k[:, 1].max() + 0.5)
    for n, h in enumerate(layers):
        ax = fig.add_subplot(1, len(layers) + 1, n + 1)
        img = np.full((k[:, 1].max() - k[:, 1].min() + 1, k[:, 0].max() - k[:, 0].min() + 1),
                      np.nan)
        sel = k[:, 2] == h
        img[k[sel, 1] - k[:, 1].min(), k[sel, 0] - k[:, 0].min()] = rmap.index[sel]
        im = ax.imshow(img, origin="lower", extent=[e * res for e in ext], vmin=0, vmax=100,
                       cmap="viridis")
        ax.set_title(f"z = {h * res:.3f} m")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=fig.axes, label="reachability index [%]", shrink=0.8)
    ax = fig.add_subplot(1, len(layers) + 1, len(layers) + 1, projection="3d")
    hit = rmap.index > 0
    c = rmap.centers[hit]
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=rmap.index[hit], vmin=0, vmax=100, s=4,
               cmap="viridis")
    ax.set_title(f"{rmap.chain_name}: {int(hit.sum())} of {rmap.n_voxels} voxels reached")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_placement(placement, path=None, *, dpi: int = 100):
    """Draw a :class:`jaxik.reach.BasePlacement`'s score over the floor, the task positions
    and the chosen base (an arrow along its heading). Writes a PNG to ``path`` (default
    ``placement.png``) and returns the path."""
    plt = _pyplot()
    path = os.fspath(path) if path is not None else "placement.png"
    p = placement
    fig, ax = plt.subplots(figsize=(6, 5))
    dx = (p.xs[1] - p.xs[0]) if len(p.xs) > 1 else 0.05
    dy = (p.ys[1] - p.ys[0]) if len(p.ys) > 1 else 0.05
    im = ax.imshow(p.score.T, origin="lower", cmap="magma",
                   extent=[p.xs[0] - dx / 2, p.xs[-1] + dx / 2, p.ys[0] - dy / 2,
                           p.ys[-1] + dy / 2])
    fig.colorbar(im, ax=ax, label="tasks voting (best yaw)")
    t = p.task_poses[:, :3, 3]
    ax.scatter(t[:, 0], t[:, 1], marker="x", c="cyan", s=12, label="tasks")
    ax.quiver([p.x], [p.y], [np.cos(p.yaw)], [np.sin(p.yaw)], color="lime", scale=12)
    ax.plot([p.x], [p.y], "o", c="lime",
            label=f"base: {p.n_solved}/{len(p.success)} solved")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
