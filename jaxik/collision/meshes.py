"""Collision shapes as triangle meshes in numpy: mesh files read through ``trimesh`` (an
optional dependency: ``pip install 'jaxik[collision]'``), exact point-to-surface distances and
an inside test (the generalized winding number), used by the sphere fit and its report.

A solid here is ``(vertices (V, 3), faces (F, 3))``, closed where the file is; primitives are
handled exactly elsewhere (:mod:`jaxik.collision.fit`) and only meet this module as boxes
(twelve triangles, exact) in the fit's report.
"""

from __future__ import annotations

import numpy as np

__all__ = ["load_mesh", "box_mesh", "surface_samples", "point_triangle_distance",
           "winding_number", "interior_grid", "subdivide"]

_NEEDS = ("reading collision meshes needs the optional dependency trimesh: pip install "
          "'jaxik[collision]' (or pip install trimesh)")


def load_mesh(path: str, scale=(1.0, 1.0, 1.0)):
    """``(vertices, faces)`` of a mesh file (STL, OBJ, DAE, PLY, ...; every part of a scene
    merged), vertices multiplied by ``scale``. ``ImportError`` naming the extra when trimesh
    is missing."""
    try:
        import trimesh
    except ImportError:
        raise ImportError(_NEEDS) from None
    try:
        m = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise ValueError(f"cannot read mesh {path!r}: {exc}") from None
    V = np.asarray(m.vertices, np.float64) * np.asarray(scale, np.float64)
    F = np.asarray(m.faces, np.int64)
    if len(V) == 0 or len(F) == 0:
        raise ValueError(f"mesh {path!r} has no triangles")
    return V, F


def box_mesh(size):
    """The box of edge lengths ``size`` centred at the origin, as 8 vertices, 12 triangles
    (outward normals)."""
    h = 0.5 * np.asarray(size, np.float64)
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * h
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


def surface_samples(V, F, n: int, rng: np.random.Generator):
    """``n`` points uniformly distributed over the surface (area-weighted triangles)."""
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if n <= 0 or area.sum() <= 0:
        return np.zeros((0, 3))
    k = rng.choice(len(F), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    t = tri[k]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def _segment_distance(P, a, b):
    """Distances (N, F) from points (N, 3) to segments a (F, 3) -> b (F, 3)."""
    ab = b - a
    t = np.einsum("nfk,fk->nf", P[:, None, :] - a[None], ab) / np.maximum(
        np.einsum("fk,fk->f", ab, ab), 1e-300)
    t = np.clip(t, 0.0, 1.0)
    c = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(P[:, None, :] - c, axis=-1)


def point_triangle_distance(P, V, F, chunk: int = 2048):
    """Exact distance from each point (N, 3) to the surface ``(V, F)``: the distance to the
    plane where the point projects inside a triangle, else to the nearest edge; the minimum
    over the triangles."""
    P = np.asarray(P, np.float64)
    out = np.empty(len(P))
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(B - A, C - A)
    nn = np.linalg.norm(n, axis=1)
    ok = nn > 1e-300
    n = n / np.where(ok, nn, 1.0)[:, None]
    for s in range(0, len(P), chunk):
        X = P[s:s + chunk]
        d = np.einsum("nfk,fk->nf", X[:, None, :] - A[None], n)     # signed plane distance
        Y = X[:, None, :] - d[..., None] * n[None]                   # projection on the plane
        inside = ok[None]
        for U, W in ((A, B), (B, C), (C, A)):
            side = np.einsum("nfk,fk->nf", np.cross(W - U, Y - U[None]), n)
            inside = inside & (side >= 0)
        edge = np.minimum(np.minimum(_segment_distance(X, A, B), _segment_distance(X, B, C)),
                          _segment_distance(X, C, A))
        out[s:s + chunk] = np.where(inside, np.abs(d), edge).min(axis=1)
    return out


def winding_number(P, V, F, chunk: int = 2048):
    """Generalized winding number of the closed surface ``(V, F)`` at each point (N,):
    about +-1 inside, 0 outside (the solid angle of each triangle, Van Oosterom and Strackee,
    summed over 4 pi)."""
    P = np.asarray(P, np.float64)
    out = np.empty(len(P))
    for s in range(0, len(P), chunk):
        X = P[s:s + chunk][:, None, :]
        a, b, c = V[F[:, 0]][None] - X, V[F[:, 1]][None] - X, V[F[:, 2]][None] - X
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("nfk,nfk->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfk,nfk->nf", a, b) * lc
               + np.einsum("nfk,nfk->nf", a, c) * lb + np.einsum("nfk,nfk->nf", b, c) * la)
        out[s:s + chunk] = 2.0 * np.arctan2(num, den).sum(axis=1) / (4 * np.pi)
    return out


def interior_grid(V, F, n_target: int):
    """About ``n_target`` points of a regular grid over the bounding box that lie inside the
    solid (winding number above one half): the fit covers the volume, not only the surface."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    step = (np.prod(ext) / max(n_target, 1)) ** (1.0 / 3.0)
    axes = [lo[i] + step * (np.arange(max(int(ext[i] / step), 1)) + 0.5) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return G[np.abs(winding_number(G, V, F)) > 0.5]


def subdivide(V, F, h: float):
    """The surface as small triangles ``(n, 3, 3)``: each triangle cut into ``m^2`` similar
    ones, ``m = ceil(longest edge / h)``, so no edge is longer than ``h``."""
    tri = V[F]
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=-1), axis=1)
    out = []
    for m in np.unique(np.maximum(np.ceil(edge / h), 1).astype(int)):
        t = tri[np.maximum(np.ceil(edge / h), 1).astype(int) == m]
        # barycentric corners of the m^2 sub-triangles (upright and inverted)
        ij = [(i, j) for i in range(m) for j in range(m - i)]
        up = [((i, j), (i + 1, j), (i, j + 1)) for i, j in ij]
        down = [((i + 1, j), (i + 1, j + 1), (i, j + 1)) for i, j in ij if i + j < m - 1]
        B = np.asarray(up + down, np.float64) / m                   # (s, 3 corners, 2)
        W = np.concatenate([1 - B.sum(-1, keepdims=True), B], axis=-1)  # (s, 3, 3 weights)
        out.append(np.einsum("scw,twk->tsck", W, t).reshape(-1, 3, 3))
    return np.concatenate(out)
