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

__all__ = ["distance", "distances", "distances_lane", "sphere_centres", "layout", "Layout",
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


def norm(v):
    # fixed-order sums (jaxik.rotations.fsum): a lane's distances do not depend on the batch
    s = fsum_prod(v, v, axis=-1)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def sphere_sphere(c1, r1, c2, r2):
    """Signed distance between spheres (broadcasting)."""
    return norm(c1 - c2) - r1 - r2


def sphere_box(c, r, centre, half, R):
    """Signed distance from spheres ``(c (..., 3), r)`` to boxes (broadcasting)."""
    p = fsum_prod(R, (c - centre)[..., :, None], axis=-2)      # R^T (c - centre)
    u = jnp.abs(p) - half
    return norm(jnp.maximum(u, 0.0)) + jnp.minimum(jnp.max(u, axis=-1), 0.0) - r


def sphere_capsule(c, r, a, b, rc):
    """Signed distance from spheres to capsules (segment ``a -> b``, radius ``rc``)."""
    ab = b - a
    L2 = fsum_prod(ab, ab, axis=-1)
    t = fsum_prod(c - a, ab, axis=-1) / jnp.where(L2 > 0, L2, 1.0)
    t = jnp.clip(jnp.where(L2 > 0, t, 0.0), 0.0, 1.0)
    return norm(c - (a + t[..., None] * ab)) - rc - r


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


class Layout(NamedTuple):
    """Numpy index arrays of a (chain, model) pair, built at trace time from static data.

    ``used``: the chain rows whose frames hold spheres (``-1``: the base); ``link_slot``
    ``(L,)``: each model link's index in ``used``; ``il, lmask`` ``(L, w)``: each link's
    sphere indices, padded to the largest link's count ``w``; ``pair_a, pair_b`` ``(P,)``:
    the model links of each self-collision pair."""

    used: list
    link_slot: np.ndarray
    il: np.ndarray
    lmask: np.ndarray
    pair_a: np.ndarray
    pair_b: np.ndarray


def layout(chain: Chain, model: CollisionModel) -> Layout:
    """The :class:`Layout` of a model on a chain; ``ValueError`` when a link's frame is not a
    link of the chain."""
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
    link_slot = np.asarray([used.index(r) for r in rows], np.int32)
    per_link = [[s for s, l in enumerate(model.sphere_link) if l == i]
                for i in range(model.n_links)]
    il, lmask = _padded(per_link)
    pa = np.asarray([i for i, _ in model.pairs], np.int32)
    pb = np.asarray([j for _, j in model.pairs], np.int32)
    return Layout(used, link_slot, il, lmask, pa, pb)


def link_frames(chain, q, lay, joint_frames=None):
    """``(R (L, 3, 3), p (L, 3))``: the frame of each model link."""
    frames = link_frames_lane(chain, q, lay.used, joint_frames)
    R = jnp.stack([frames[i][0] for i in lay.link_slot])
    p = jnp.stack([frames[i][1] for i in lay.link_slot])
    return R, p


def _local_spheres(model, lay, dtype):
    """``(c (L, w, 3), r (L, w))``: each link's sphere centres in its frame and radii, padded
    (padding: centre 0, radius 0, masked by ``lay.lmask``)."""
    m = jnp.asarray(lay.lmask)
    c = jnp.where(m[..., None], jnp.asarray(model.centres).astype(dtype)[lay.il], 0.0)
    r = jnp.where(m, jnp.asarray(model.radii).astype(dtype)[lay.il], 0.0)
    return c, r


def place(R, p, c):
    """World positions of local points ``c (L, ..., 3)`` on frames ``(R (L, 3, 3), p (L, 3))``."""
    extra = c.ndim - 2
    Rb = R.reshape(R.shape[:1] + (1,) * extra + (3, 3))
    pb = p.reshape(p.shape[:1] + (1,) * extra + (3,))
    return fsum_prod(Rb, c[..., None, :], axis=-1) + pb


def _sphere_centres_lane(chain, model, q, lay):
    R, p = link_frames(chain, q, lay)
    c, _ = _local_spheres(model, lay, q.dtype)
    X = place(R, p, c)[lay.lmask]               # (S, 3), link by link
    return X[np.argsort(lay.il[lay.lmask], kind="stable")]           # in the model's order


def world_columns(world: World, dtype):
    """The world's objects by kind, in column order: ``[(kind, arrays), ...]``."""
    cast = lambda t: tuple(jnp.asarray(v).astype(dtype) for v in t)  # noqa: E731
    out = []
    for kind in ("spheres", "boxes", "capsules", "planes"):
        part = getattr(world, kind)
        if part is not None:
            out.append((kind, cast(part)))
    return out


def to_objects(kind, arrays, X, r):
    """Signed distances of spheres ``(X (..., n, 3), r (..., n))`` to the ``n`` objects of
    one kind, sphere ``[..., k]`` to object ``k``."""
    if kind == "spheres":
        return sphere_sphere(X, r, arrays[0], arrays[1])
    if kind == "boxes":
        return sphere_box(X, r, *arrays)
    if kind == "capsules":
        return sphere_capsule(X, r, *arrays)
    return sphere_plane(X, r, *arrays)


def _world_lane(X, r, world: World, dtype):
    """Distances (..., K) of the world-frame spheres ``(X (..., 3), r (...))`` to the world's
    objects (every sphere to every object)."""
    cols = [to_objects(kind, tuple(a[None] if a.ndim else a for a in arrays),
                        X[..., None, :], r[..., None])
            for kind, arrays in world_columns(world, dtype)]
    return jnp.concatenate(cols, axis=-1) if cols else jnp.zeros(X.shape[:-1] + (0,), dtype)


def sphere_values(R, p, model, world, lay):
    """The values pass on the links' frames ``(R (L, 3, 3), p (L, 3))``: ``(local spheres
    (c (L, w, 3), r (L, w)), self (P, w, w), world (L, w, K))``, padding at ``inf``."""
    c, r = _local_spheres(model, lay, p.dtype)
    X = place(R, p, c)                                               # (L, w, 3)
    m = jnp.asarray(lay.lmask)
    inf = jnp.asarray(jnp.inf, p.dtype)
    D = W = None
    if len(lay.pair_a):
        a, b = lay.pair_a, lay.pair_b
        D = sphere_sphere(X[a][:, :, None], r[a][:, :, None], X[b][:, None], r[b][:, None])
        D = jnp.where(m[a][:, :, None] & m[b][:, None], D, inf)       # (P, w, w)
    if world is not None and world.n_objects:
        W = jnp.where(m[..., None], _world_lane(X, r, world, p.dtype), inf)   # (L, w, K)
    return (c, r), D, W


def distances_lane(chain: Chain, model: CollisionModel, q, world: World | None = None):
    """:class:`Distances` of one configuration ``q (dof,)`` and one world (no batch axes, no
    input checks): the building block a solver ``vmap``s over its lanes."""
    lay = layout(chain, model)
    _, D, W = sphere_values(*link_frames(chain, q, lay), model, world, lay)
    inf = jnp.asarray(jnp.inf, q.dtype)
    self_d = (jnp.zeros((0,), q.dtype) if D is None
              else _fmin(D.reshape(D.shape[0], -1), 1))
    world_d = jnp.zeros((model.n_links, 0), q.dtype) if W is None else _fmin(W, 1)
    low = jnp.minimum(jnp.min(self_d, initial=inf), jnp.min(world_d, initial=inf))
    return Distances(low, self_d, world_d)


def _fmin(d, axis):
    """The minimum along a short ``axis`` (a chain of elementwise minima)."""
    d = jnp.moveaxis(d, axis, 0)
    best = d[0]
    for k in range(1, d.shape[0]):
        best = jnp.minimum(best, d[k])
    return best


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
