"""Spheres that contain a mesh link (numpy, seeded).

The cover a mesh link gets (``inscribed_cover``): candidate centres inside the solid (a grid
filtered by the winding number), each sphere of radius ``depth + delta`` (depth: the centre's
distance to the surface), which reaches at most ``delta`` past the solid; the smallest
``delta`` with which a greedy set cover of the points needs no more than the budget; then
``grow_to_contain`` makes every small triangle of the surface lie inside one sphere, so the
whole surface is contained, not only its samples.

The fallback where no interior point exists (an open or very thin mesh), ``cover``:

1. ``k`` centres by k-means++ seeding and Lloyd iterations over the points (surface samples,
   vertices and interior grid points of the solid, so the balls fill the volume);
2. each cluster's smallest enclosing ball (Badoiu-Clarkson iterations for the centre, then the
   exact radius: the distance to the cluster's farthest point, so every point is inside);
3. a few rounds of reassignment, each point to the ball it sits deepest in
   (``argmin_j |x - c_j| - r_j``), and new enclosing balls; the round with the smallest total
   volume ``sum r^3`` is kept;
4. shrinking: largest ball first, each radius falls to the farthest point that no other ball
   covers (a ball left with none is dropped).

Every input point is inside the union after each step (radii are always the exact distance to
the farthest point a ball must cover), so containment of the points holds by construction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cover", "inscribed_cover", "grow_to_contain", "enclosing_balls",
           "fibonacci_sphere_points"]


def _kmeans(X, k, rng, iters=25):
    C = [X[rng.integers(len(X))]]
    d2 = np.sum((X - C[0]) ** 2, axis=1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else None
        C.append(X[rng.choice(len(X), p=p)])
        d2 = np.minimum(d2, np.sum((X - C[-1]) ** 2, axis=1))
    C = np.asarray(C)
    for _ in range(iters):
        lab = np.argmin(((X[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
        for j in range(k):
            if np.any(lab == j):
                C[j] = X[lab == j].mean(axis=0)
    return np.argmin(((X[:, None, :] - C[None]) ** 2).sum(-1), axis=1)


def enclosing_balls(X, labels, k, iters=300):
    """``(centres (k, 3), radii (k,))``: per label a near-smallest ball holding all its
    points (Badoiu-Clarkson: move the centre towards the farthest point by 1 / (t + 1)), the
    radius exact; labels with no points get radius 0."""
    member = labels[None, :] == np.arange(k)[:, None]                 # (k, N)
    cnt = member.sum(axis=1)
    C = (member @ X) / np.maximum(cnt, 1)[:, None]
    for t in range(1, iters + 1):
        d = np.where(member, np.linalg.norm(X[None] - C[:, None], axis=-1), -1.0)
        far = X[np.argmax(d, axis=1)]
        C = np.where(cnt[:, None] > 0, C + (far - C) / (t + 1), C)
    d = np.where(member, np.linalg.norm(X[None] - C[:, None], axis=-1), 0.0)
    return C, d.max(axis=1)


def _shrink(X, C, r):
    D = np.linalg.norm(X[:, None, :] - C[None], axis=-1)              # (N, k)
    r = r.copy()
    for j in np.argsort(-r):
        others = np.delete(np.arange(len(r)), j)
        covered = np.any(D[:, others] <= r[others][None], axis=1) if len(others) else \
            np.zeros(len(X), bool)
        need = ~covered
        r[j] = D[need, j].max() if need.any() else 0.0
    keep = r > 0
    return C[keep], r[keep]


def cover(X, k: int, rng: np.random.Generator, rounds: int = 6):
    """At most ``k`` spheres ``(centres, radii)`` whose union contains every point of
    ``X (N, 3)`` (see the module's method)."""
    X = np.asarray(X, np.float64)
    k = int(max(1, min(k, len(X))))
    lab = _kmeans(X, k, rng)
    best = None
    for _ in range(rounds):
        C, r = enclosing_balls(X, lab, k)
        if best is None or np.sum(r ** 3) < np.sum(best[1] ** 3):
            best = (C, r)
        lab = np.argmin(np.linalg.norm(X[:, None, :] - C[None], axis=-1) - r[None], axis=1)
    C, r = _shrink(X, *best)
    return C, r


def _greedy(covers, k):
    """Greedy set cover: up to ``k`` candidate rows of ``covers (M, N)`` covering every
    column, or None when ``k`` are not enough."""
    left = np.ones(covers.shape[1], bool)
    chosen = []
    while left.any():
        if len(chosen) == k:
            return None
        gain = covers[:, left].sum(axis=1)
        j = int(np.argmax(gain))
        if gain[j] == 0:
            return None
        chosen.append(j)
        left &= ~covers[j]
    return chosen


def inscribed_cover(X, centres, depth, k: int, iters: int = 24):
    """At most ``k`` spheres containing every point of ``X (N, 3)``, centred at candidate
    points ``centres (M, 3)`` inside the solid with ``depth (M,)`` their distance to its
    surface, each of radius ``depth + delta`` for the smallest ``delta`` (bisection) with which
    a greedy set cover needs at most ``k``. Such a sphere reaches at most ``delta`` past the
    solid (the ball of radius ``depth`` is inside it). Radii then shrink to the farthest point
    each sphere alone covers. None when no candidate exists."""
    if len(centres) == 0:
        return None
    D = np.linalg.norm(centres[:, None, :] - X[None], axis=-1)        # (M, N)
    lo, hi = 0.0, float(np.max(np.min(D - depth[:, None], axis=0).clip(0)) + np.ptp(X, 0).max())
    best = _greedy(D <= depth[:, None] + hi, k)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        got = _greedy(D <= depth[:, None] + mid, k)
        if got is None:
            lo = mid
        else:
            hi, best = mid, got
    C, r = centres[best], depth[best] + hi
    return _shrink(X, C, r)


def grow_to_contain(C, r, T):
    """Radii grown so every triangle ``T (n, 3, 3)`` lies inside one sphere (a triangle is
    inside a ball exactly when its three corners are): each triangle not yet inside one goes
    to the sphere that needs the least growth to hold it."""
    need = np.max(np.linalg.norm(T[:, :, None, :] - C[None, None], axis=-1), axis=1)  # (n, k)
    short = need - r[None]
    out = short.min(axis=1) > 0
    r = r.copy()
    if out.any():
        j = np.argmin(short[out], axis=1)
        np.maximum.at(r, j, need[out][np.arange(out.sum()), j])
    return r


def fibonacci_sphere_points(n: int):
    """``n`` nearly even unit vectors (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    s = np.sqrt(1 - z ** 2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)
