"""Signed distances between the robot's spheres, and to the world, as pure batched jax.

Negative values are penetration depths along the line of centres (sphere-sphere), or the
sphere's depth in the obstacle (box, capsule, plane). Every formula is the exact signed
distance between a sphere and the primitive:

* sphere-sphere: ``|c1 - c2| - r1 - r2``;
* sphere-box (centre ``b``, half extents ``h``, axes ``R``): with ``p = R^T (c - b)`` and
  ``u = |p| - h``, ``|max(u, 0)| + min(max_k u_k, 0) - r``;
* sphere-capsule: ``|c - closest point of the segment| - r_capsule - r``;
* sphere-plane: ``n . c - offset - r`` (``n`` unit).

The smallest value is a ``min`` over the pairs, differentiable where that minimum is unique
(its gradient is the active pair's); norms use the double-``where`` guard so that coincident
centres give a finite gradient.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..kinematics import check_q, link_frames_lane
from ..rotations import fsum_prod
from .model import CollisionModel
from .world import World

__all__ = ["distance", "distances", "distances_lane", "row_distances_lane", "sphere_centres",
           "Distances",
           "sphere_sphere", "sphere_box", "sphere_capsule", "sphere_plane"]


class Distances(NamedTuple):
    """``minimum (...)``: the smallest of all; ``self (..., n_pairs)``: per self-collision
    pair of links (``model.pair_names`` order), the smallest over their sphere pairs;
    ``world (..., n_links, n_objects)``: per model link and world object (spheres, boxes,
    capsules, planes, in that order), the smallest over the link's spheres."""

    minimum: jax.Array
    self: jax.Array
    world: jax.Array


def _norm(v):
    # fixed-order sums (jaxik.rotations.fsum): a lane's distances do not depend on the batch
    s = fsum_prod(v, v, axis=-1)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def sphere_sphere(c1, r1, c2, r2):
    """Signed distance between spheres (broadcasting)."""
    return _norm(c1 - c2) - r1 - r2


def sphere_box(c, r, centre, half, R):
    """Signed distance from spheres ``(c (..., 3), r)`` to boxes (broadcasting)."""
    p = fsum_prod(R, (c - centre)[..., :, None], axis=-2)      # R^T (c - centre)
    u = jnp.abs(p) - half
    return _norm(jnp.maximum(u, 0.0)) + jnp.minimum(jnp.max(u, axis=-1), 0.0) - r


def sphere_capsule(c, r, a, b, rc):
    """Signed distance from spheres to capsules (segment ``a -> b``, radius ``rc``)."""
    ab = b - a
    L2 = fsum_prod(ab, ab, axis=-1)
    t = fsum_prod(c - a, ab, axis=-1) / jnp.where(L2 > 0, L2, 1.0)
    t = jnp.clip(jnp.where(L2 > 0, t, 0.0), 0.0, 1.0)
    return _norm(c - (a + t[..., None] * ab)) - rc - r


def sphere_plane(c, r, n, offset):
    """Signed distance from spheres to the half-spaces ``n . x < offset`` (``n`` unit)."""
    return fsum_prod(c, n, axis=-1) - offset - r


# ---------------------------------------------------------------------- static layout
def _padded(groups):
    """Index matrix (G, width) and mask of variable-length integer groups (pad: index 0)."""
    width = max([len(g) for g in groups] + [1])
    idx = np.zeros((len(groups), width), np.int32)
    mask = np.zeros((len(groups), width), bool)
    for i, g in enumerate(groups):
        idx[i, :len(g)] = g
        mask[i, :len(g)] = True
    return idx, mask


def layout(chain: Chain, model: CollisionModel):
    """Numpy index arrays of a (chain, model) pair, built at trace time from static data."""
    rows = []
    for link, frame in zip(model.link_names, model.frames):
        if frame == "base":
            rows.append(-1)
            continue
        if frame not in chain.link_names:
            raise ValueError(f"model: link {link!r} is held by frame {frame!r}, which is not a "
                             f"link of chain {chain.name!r} (links: {list(chain.link_names)}); "
                             f"fit the model for this chain")
        rows.append(chain.link_names.index(frame))
    used = sorted(set(rows))
    slot = np.asarray([used.index(rows[l]) for l in model.sphere_link], np.int32)
    per_link = [[s for s, l in enumerate(model.sphere_link) if l == i]
                for i in range(model.n_links)]
    a, b = [], []
    for i, j in model.pairs:
        pa = [(x, y) for x in per_link[i] for y in per_link[j]]
        a.append([x for x, _ in pa])
        b.append([y for _, y in pa])
    ia, mask = _padded(a)
    ib, _ = _padded(b)
    il, lmask = _padded(per_link)
    return used, slot, ia, ib, mask, il, lmask


def _sphere_centres_lane(chain, model, q, lay):
    used, slot = lay[0], lay[1]
    frames = link_frames_lane(chain, q, used)
    R = jnp.stack([F[0] for F in frames])[slot]
    p = jnp.stack([F[1] for F in frames])[slot]
    c = jnp.asarray(model.centres).astype(q.dtype)
    return fsum_prod(R, c[:, None, :], axis=-1) + p


def _world_lane(X, r, world: World, dtype):
    """Distances (S, K) of the world-frame spheres to the world's objects."""
    cols = []
    cast = lambda t: tuple(jnp.asarray(v).astype(dtype) for v in t)  # noqa: E731
    Xc, rc = X[:, None, :], r[:, None]
    if world.spheres is not None:
        c, rad = cast(world.spheres)
        cols.append(sphere_sphere(Xc, rc, c[None], rad[None]))
    if world.boxes is not None:
        c, h, R = cast(world.boxes)
        cols.append(sphere_box(Xc, rc, c[None], h[None], R[None]))
    if world.capsules is not None:
        a, b, rad = cast(world.capsules)
        cols.append(sphere_capsule(Xc, rc, a[None], b[None], rad[None]))
    if world.planes is not None:
        n, d = cast(world.planes)
        cols.append(sphere_plane(Xc, rc, n[None], d[None]))
    return jnp.concatenate(cols, axis=1) if cols else jnp.zeros((X.shape[0], 0), dtype)


def distances_lane(chain: Chain, model: CollisionModel, q, world: World | None = None):
    """:class:`Distances` of one configuration ``q (dof,)`` and one world (no batch axes, no
    input checks): the building block a solver ``vmap``s over its lanes."""
    lay = layout(chain, model)
    _, _, ia, ib, mask, il, lmask = lay
    X = _sphere_centres_lane(chain, model, q, lay)
    r = jnp.asarray(model.radii).astype(q.dtype)
    inf = jnp.asarray(jnp.inf, q.dtype)
    if model.pairs:
        d = sphere_sphere(X[ia], r[ia], X[ib], r[ib])
        self_d = jnp.min(jnp.where(mask, d, inf), axis=1)
    else:
        self_d = jnp.zeros((0,), q.dtype)
    if world is not None and world.n_objects:
        W = _world_lane(X, r, world, q.dtype)                         # (S, K)
        world_d = jnp.min(jnp.where(lmask[..., None], W[il], inf), axis=1)
    else:
        world_d = jnp.zeros((model.n_links, 0), q.dtype)
    low = jnp.minimum(jnp.min(self_d, initial=inf), jnp.min(world_d, initial=inf))
    return Distances(low, self_d, world_d)


def _first_min(d, axis):
    """Index of the first minimum along ``axis`` (two plain reductions)."""
    m = jnp.min(d, axis=axis, keepdims=True)
    idx = jax.lax.broadcasted_iota(jnp.int32, d.shape, axis % d.ndim)
    return jnp.min(jnp.where(d <= m, idx, d.shape[axis]), axis=axis)


def row_distances_lane(chain: Chain, model: CollisionModel, q, world: World | None = None):
    """The distances of one configuration ``q (dof,)``, one per *row*: each self-collision
    pair (``model.pair_names`` order), then each (link, world object) (link-major), as
    ``(n_pairs + n_links * n_objects,)``; ``inf`` for a link without spheres. The values are
    :func:`distances_lane`'s; derivatives follow only each row's closest pair of spheres
    (the choice is made on values with no derivative), so forward-mode autodiff costs a few
    point distances per row, not the whole sphere-pair matrix: the rows a solver adds to its
    residual (:mod:`jaxik.solvers.collision_task`)."""
    lay = layout(chain, model)
    _, _, ia, ib, mask, il, lmask = lay
    X = _sphere_centres_lane(chain, model, q, lay)
    Xs = jax.lax.stop_gradient(X)
    r = jnp.asarray(model.radii).astype(q.dtype)
    inf = jnp.asarray(jnp.inf, q.dtype)
    out = []
    if model.pairs:
        d = jnp.where(mask, sphere_sphere(Xs[ia], r[ia], Xs[ib], r[ib]), inf)
        k = _first_min(d, 1)[:, None]
        sa = jnp.take_along_axis(jnp.asarray(ia), k, axis=1)[:, 0]
        sb = jnp.take_along_axis(jnp.asarray(ib), k, axis=1)[:, 0]
        out.append(sphere_sphere(X[sa], r[sa], X[sb], r[sb]))
    if world is not None and world.n_objects:
        W = _world_lane(Xs, r, world, q.dtype)                        # (S, K)
        K = W.shape[1]
        Wl = jnp.where(lmask[..., None], W[il], inf)                  # (L, w, K)
        k = _first_min(Wl, 1)                                         # (L, K)
        s = jnp.take_along_axis(jnp.asarray(il), k, axis=1).reshape(-1)
        Ws = _world_lane(X[s], r[s], world, q.dtype).reshape(model.n_links, K, K)
        sel = jnp.asarray(np.eye(K, dtype=bool))
        Wd = jnp.max(jnp.where(sel[None], Ws, -inf), axis=2)          # sphere (l, k) to k
        has = jnp.asarray(lmask.any(axis=1))[:, None]
        out.append(jnp.where(has, Wd, inf).reshape(-1))
    if not out:
        return jnp.zeros((0,), q.dtype)
    return jnp.concatenate(out)


def _check(chain, model, world):
    if not isinstance(chain, Chain):
        raise TypeError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if not isinstance(model, CollisionModel):
        raise ValueError(f"model must be a jaxik.collision.CollisionModel, got "
                         f"{type(model).__name__}")
    if world is not None and not isinstance(world, World):
        raise ValueError(f"world must be a jaxik.collision.World or None, got "
                         f"{type(world).__name__}")
    layout(chain, model)   # the model's frames are links of the chain


@jax.jit
def _distances_core(chain, model, q, world):
    wb = () if world is None else world.batch_shape
    lead = jnp.broadcast_shapes(q.shape[:-1], wb)
    one = lambda x, w: distances_lane(chain, model, x, w)  # noqa: E731
    if not wb:
        flat = jnp.broadcast_to(q, lead + q.shape[-1:]).reshape((-1, q.shape[-1]))
        out = jax.vmap(one, in_axes=(0, None))(flat, world)
    else:
        flat = jnp.broadcast_to(q, lead + q.shape[-1:]).reshape((-1, q.shape[-1]))
        k = len(wb)
        wflat = jax.tree_util.tree_map(
            lambda a: jnp.broadcast_to(a, lead + a.shape[k:]).reshape((-1,) + a.shape[k:]), world)
        out = jax.vmap(one)(flat, wflat)
    return jax.tree_util.tree_map(lambda a: a.reshape(lead + a.shape[1:]), out)


def distances(chain: Chain, model: CollisionModel, q, world: World | None = None) -> Distances:
    """Per-pair signed distances of configurations ``q (..., dof)`` (:class:`Distances`), the
    world's batch shape broadcast against ``q``'s leading axes. Metres; negative:
    penetration."""
    _check(chain, model, world)
    q = check_q(chain, q)
    if world is not None:
        try:
            np.broadcast_shapes(q.shape[:-1], world.batch_shape)
        except ValueError:
            raise ValueError(f"world: its batch shape {world.batch_shape} does not broadcast "
                             f"against q's leading shape {tuple(q.shape[:-1])}") from None
    return _distances_core(chain, model, q, world)


def distance(chain: Chain, model: CollisionModel, q, world: World | None = None):
    """The smallest signed distance ``(...)`` over the model's self-collision pairs and the
    world's objects for ``q (..., dof)``; ``inf`` when there is nothing to check. Smooth in
    ``q`` (and in the world's arrays) where the closest pair is unique."""
    return distances(chain, model, q, world).minimum


@jax.jit
def _centres_core(chain, model, q):
    lay = layout(chain, model)
    flat = q.reshape((-1, q.shape[-1]))
    X = jax.vmap(lambda x: _sphere_centres_lane(chain, model, x, lay))(flat)
    return X.reshape(q.shape[:-1] + X.shape[1:])


def sphere_centres(chain: Chain, model: CollisionModel, q):
    """World positions ``(..., n_spheres, 3)`` of the model's sphere centres."""
    _check(chain, model, None)
    return _centres_core(chain, model, check_q(chain, q))
