"""Spheres per link that contain the link's collision geometry, and the fit's figures.

Primitives are covered exactly (the union contains the whole solid, not only samples):

* a sphere is itself;
* a box is cut into a grid of ``n1 x n2 x n3 <= n`` equal cells (the grid with the smallest
  cell diagonal), each cell inside its circumscribed sphere;
* a cylinder is cut into ``n`` equal slabs along its axis, each inside the sphere through its
  rims (radius ``sqrt(r^2 + (L / 2n)^2)``);
* a capsule gets ``n`` spheres along its segment, ends included, of radius
  ``sqrt(r^2 + (h / 2)^2)`` for spacing ``h`` (one sphere of radius ``L / 2 + r`` for n = 1).

A mesh is covered by :func:`jaxik.collision.cover.cover` over its vertices, surface samples and
interior grid points: every one of those points is inside the union.

A link's budget is shared by its shapes: one for each sphere, the rest in proportion to the
shapes' sizes (at least one each). The report gives per link the largest overshoot (the
largest distance from a point of the union's boundary, sampled on every sphere outside the
others, to the geometry: how far the spheres reach past the real surface) and the worst
containment margin over the check points (vertices and surface samples; <= 0: all inside).
"""

from __future__ import annotations

import itertools

import numpy as np

from .cover import cover, fibonacci_sphere_points, grow_to_contain, inscribed_cover
from .meshes import (box_mesh, interior_grid, load_mesh, point_triangle_distance, subdivide,
                     surface_samples, winding_number)

__all__ = ["fit_link", "load_shapes"]


def load_shapes(shapes, frame=np.eye(4)):
    """The shapes with ``origin`` moved into the frame (``frame @ origin``) and meshes read
    (``V``, ``F`` in the frame's coordinates)."""
    out = []
    for s in shapes:
        s = dict(s, origin=frame @ s["origin"])
        if s["kind"] == "mesh":
            V, F = load_mesh(s["path"], s["scale"])
            s["V"] = V @ s["origin"][:3, :3].T + s["origin"][:3, 3]
            s["F"] = F
        out.append(s)
    return out


def _size(s):
    if s["kind"] == "mesh":
        return float(np.linalg.norm(np.ptp(s["V"], axis=0)))
    if s["kind"] == "box":
        return float(np.linalg.norm(s["size"]))
    return float(s.get("length", 0.0) + 2 * s["radius"])


def _budgets(shapes, budget, link):
    fixed = [1 if s["kind"] == "sphere" else 0 for s in shapes]
    free = [i for i, s in enumerate(shapes) if s["kind"] != "sphere"]
    if sum(fixed) + len(free) > budget:
        raise ValueError(f"spheres_per_link: link {link!r} has {len(shapes)} collision shapes "
                         f"but a budget of {budget} spheres (at least one per shape)")
    n = list(fixed)
    left = budget - sum(fixed)
    if free:
        w = np.array([_size(shapes[i]) for i in free])
        w = w / w.sum() if w.sum() > 0 else np.full(len(free), 1.0 / len(free))
        alloc = np.maximum(1, np.floor(w * left).astype(int))
        while alloc.sum() > left:
            alloc[np.argmax(alloc)] -= 1
        while alloc.sum() < left:  # hand out the remainder by the largest shortfall
            alloc[np.argmax(w * left - alloc)] += 1
        for i, a in zip(free, alloc):
            n[i] = int(a)
    return n


def _apply(T, X):
    return X @ T[:3, :3].T + T[:3, 3]


def _box_spheres(size, n):
    best = None
    for g in itertools.product(range(1, n + 1), repeat=3):
        if np.prod(g) <= n:
            cell = np.asarray(size) / np.asarray(g)
            key = (np.linalg.norm(cell), np.prod(g))
            if best is None or key < best[0]:
                best = (key, g, cell)
    _, g, cell = best
    axes = [(np.arange(g[i]) + 0.5) * cell[i] - 0.5 * size[i] for i in range(3)]
    C = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return C, np.full(len(C), 0.5 * np.linalg.norm(cell))


def _primitive_spheres(s, n):
    if s["kind"] == "sphere":
        return np.zeros((1, 3)), np.array([s["radius"]])
    if s["kind"] == "box":
        return _box_spheres(s["size"], n)
    r, L = s["radius"], s["length"]
    if s["kind"] == "cylinder":
        z = (np.arange(n) + 0.5) * L / n - 0.5 * L
        return np.c_[np.zeros((n, 2)), z], np.full(n, np.hypot(r, L / (2 * n)))
    if n == 1:
        return np.zeros((1, 3)), np.array([0.5 * L + r])
    z = np.linspace(-0.5 * L, 0.5 * L, n)
    return np.c_[np.zeros((n, 2)), z], np.full(n, np.hypot(r, L / (2 * (n - 1))))


def _surface_points(s, n, rng):
    """Points on the shape's surface in the frame (the containment check's samples)."""
    if s["kind"] == "mesh":
        return np.vstack([s["V"], surface_samples(s["V"], s["F"], n, rng)])
    if s["kind"] == "box":
        V, F = box_mesh(s["size"])
        X = np.vstack([V, surface_samples(V, F, n, rng)])
    elif s["kind"] == "sphere":
        X = s["radius"] * fibonacci_sphere_points(n)
    else:
        r, L = s["radius"], s["length"]
        a = rng.random(n) * 2 * np.pi
        z = (rng.random(n) - 0.5) * L
        X = np.c_[r * np.cos(a), r * np.sin(a), z]
        if s["kind"] == "cylinder":  # rims and caps
            rho = r * np.sqrt(rng.random(n))
            cap = np.c_[rho * np.cos(a), rho * np.sin(a), np.sign(z + 1e-300) * 0.5 * L]
            rim = np.c_[r * np.cos(a), r * np.sin(a), np.sign(z + 1e-300) * 0.5 * L]
            X = np.vstack([X, cap, rim])
        else:
            u = fibonacci_sphere_points(n) * r
            X = np.vstack([X, u + np.where(u[:, 2:] >= 0, 0.5 * L, -0.5 * L) * [0, 0, 1]])
    return _apply(s["origin"], X)


def _distance_to_shape(s, Y):
    """Distance from points (N, 3) in the frame to the solid (0 inside)."""
    if s["kind"] == "mesh":
        d = point_triangle_distance(Y, s["V"], s["F"])
        return np.where(np.abs(winding_number(Y, s["V"], s["F"])) > 0.5, 0.0, d)
    T = s["origin"]
    P = (Y - T[:3, 3]) @ T[:3, :3]
    if s["kind"] == "sphere":
        return np.maximum(np.linalg.norm(P, axis=1) - s["radius"], 0.0)
    if s["kind"] == "box":
        q = np.abs(P) - 0.5 * np.asarray(s["size"])
        return np.linalg.norm(np.maximum(q, 0.0), axis=1)
    r, L = s["radius"], s["length"]
    if s["kind"] == "cylinder":
        dr = np.maximum(np.hypot(P[:, 0], P[:, 1]) - r, 0.0)
        dz = np.maximum(np.abs(P[:, 2]) - 0.5 * L, 0.0)
        return np.hypot(dr, dz)
    z = np.clip(P[:, 2], -0.5 * L, 0.5 * L)
    return np.maximum(np.linalg.norm(P - np.c_[np.zeros((len(P), 2)), z], axis=1) - r, 0.0)


def _mesh_spheres(V, F, n, samples, rng):
    T = subdivide(V, F, float(np.linalg.norm(np.ptp(V, axis=0))) / 60)
    corners = T.reshape(-1, 3)
    inner = interior_grid(V, F, samples)
    pick = rng.choice(len(corners), size=min(samples, len(corners)), replace=False)
    X = np.vstack([V, corners[pick], inner])
    got = inscribed_cover(X, inner, point_triangle_distance(inner, V, F), n)
    C, r = got if got is not None else cover(X, n, rng)
    return C, grow_to_contain(C, r, T)


def fit_link(shapes, budget: int, link: str, samples: int, rng: np.random.Generator,
             boundary_points: int = 256):
    """``(centres (k, 3), radii (k,), report dict)`` for one link's loaded shapes
    (:func:`load_shapes`), ``k <= budget``."""
    Cs, Rs, checks = [], [], []
    for s, n in zip(shapes, _budgets(shapes, budget, link)):
        if s["kind"] == "mesh":
            C, r = _mesh_spheres(s["V"], s["F"], n, samples, rng)
        else:
            C, r = _primitive_spheres(s, n)
            C = _apply(s["origin"], C)
        Cs.append(C)
        Rs.append(r)
        checks.append(_surface_points(s, samples, rng))
    C, r = np.vstack(Cs), np.concatenate(Rs)
    X = np.vstack(checks)
    margin = float(np.max(np.min(np.linalg.norm(X[:, None] - C[None], axis=-1) - r, axis=1)))
    # the union's boundary: points on each sphere outside every other sphere
    U = fibonacci_sphere_points(boundary_points)
    Y = (C[:, None, :] + r[:, None, None] * U[None]).reshape(-1, 3)
    owner = np.repeat(np.arange(len(r)), boundary_points)
    D = np.linalg.norm(Y[:, None] - C[None], axis=-1) - r[None]
    D[np.arange(len(Y)), owner] = np.inf
    Y = Y[np.all(D > 0, axis=1)]
    over = np.min([_distance_to_shape(s, Y) for s in shapes], axis=0) if len(Y) else np.zeros(1)
    report = dict(link=link, spheres=len(r), shapes=",".join(s["kind"] for s in shapes),
                  max_overshoot=float(over.max()), mean_overshoot=float(over.mean()),
                  containment_margin=margin, check_points=len(X))
    return C, r, report
