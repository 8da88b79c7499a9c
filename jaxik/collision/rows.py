"""The collision rows a solver adds to its residual: one signed distance per self-collision
pair of links and per (link, world object), the closest pair of spheres of each, with the
derivative in closed form (the two spheres' point Jacobians), for
:mod:`jaxik.solvers.collision_task`. The values are :mod:`.signed_distance`'s."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import FIXED, REVOLUTE, Chain
from ..kinematics import joint_frames_lane
from ..rotations import fsum_prod
from .model import CollisionModel
from .signed_distance import (layout, link_frames, norm, place, sphere_sphere, sphere_values,
                              to_objects, world_columns)
from .world import World

__all__ = ["row_distances_lane", "row_distances_jacobian_lane", "point_jacobians_lane"]


def point_jacobians_lane(chain: Chain, q, rows, points, frames=None):
    """Linear Jacobians ``(K, 3, dof)`` of world points ``points (K, 3)``, point ``k`` fixed
    to the child link frame of chain row ``rows[k]`` (static; ``-1``: the base, a zero
    Jacobian): column ``j`` is the sum over the joints of ``q_j`` on the row's path of
    ``z x (x - o)`` (revolute) or ``z`` (prismatic), times a mimic joint's multiplier, as in
    :func:`jaxik.kinematics.jacobian_lane`. ``frames`` from
    :func:`jaxik.kinematics.joint_frames_lane` avoids computing them again."""
    A = (frames if frames is not None else joint_frames_lane(chain, q))[0]
    K = points.shape[0]
    cols = [None] * chain.dof
    qi = chain.q_index
    paths = [set(chain.ancestors(r)) if r >= 0 else set() for r in rows]
    mult = jnp.asarray(chain.mimic_multiplier, q.dtype) if chain.has_mimic else None
    for i, kind in enumerate(chain.kinds):
        on = np.asarray([i in pth for pth in paths], bool)
        if kind == FIXED or not on.any():
            continue
        R, o = A[i]
        z = R[:, 2]
        if kind == REVOLUTE:
            v = points - o
            col = jnp.stack([z[1] * v[:, 2] - z[2] * v[:, 1], z[2] * v[:, 0] - z[0] * v[:, 2],
                             z[0] * v[:, 1] - z[1] * v[:, 0]], axis=-1)
        else:
            col = jnp.broadcast_to(z, points.shape)
        col = jnp.where(jnp.asarray(on)[:, None], col, 0.0)
        if chain.is_mimic(i):
            col = mult[i] * col
        j = qi[i]
        cols[j] = col if cols[j] is None else cols[j] + col
    zero = jnp.zeros((K, 3), points.dtype)
    if not cols:
        return jnp.zeros((K, 3, 0), points.dtype)
    return jnp.stack([zero if c is None else c for c in cols], axis=-1)


def _first_min(d, axis):
    """``(value, index)`` of the first minimum along a short ``axis``, as a chain of
    elementwise compare-and-selects (XLA's CPU reductions over a short inner axis are several
    times slower here, and a chain is the same bits in any batch)."""
    d = jnp.moveaxis(d, axis, 0)
    best, idx = d[0], jnp.zeros(d.shape[1:], jnp.int32)
    for k in range(1, d.shape[0]):
        take = d[k] < best
        best = jnp.where(take, d[k], best)
        idx = jnp.where(take, k, idx)
    return best, idx


def _pick(idx, table, axis):
    """``table`` taken at ``idx`` along ``axis`` (``idx`` has ``table``'s shape without that
    axis and its trailing ones, e.g. ``table (P, w, 3)``, ``axis=1``, ``idx (lanes..., P)``),
    as a chain of selects: entry ``k`` where ``idx == k``."""
    t = jnp.moveaxis(table, axis, 0)
    out = None
    for k in range(t.shape[0]):
        sel = (idx == k).reshape(idx.shape + (1,) * (t[k].ndim - idx.ndim))
        out = jnp.where(sel, t[k], 0.0 if out is None else out)
    return out


def _closest(model, q, world, lay, R, p):
    """The closest sphere of each row, chosen on values with no derivative: ``(self, world)``
    with ``self = (ca, ra, cb, rb)`` (local centres ``(P, 3)`` and radii of each pair's two
    spheres) and ``world = (cs (L, K, 3), rs (L, K))`` (each link's sphere closest to each
    object), None where the model has no pairs or the world no objects. A centre is picked
    in its link's frame (a chain of selects over constants), so it carries no derivative."""
    sg = jax.lax.stop_gradient
    (c, r), D, W = sg(sphere_values(sg(R), sg(p), sg(model), sg(world), lay))
    pair = obj = None
    if D is not None:
        a, b = lay.pair_a, lay.pair_b
        P, w = D.shape[0], D.shape[1]
        _, k = _first_min(D.reshape(P, w * w), 1)                     # (P,) in a * w + b
        ka, kb = k // w, k % w
        pair = (_pick(ka, c[a], 1), _pick(ka, r[a], 1), _pick(kb, c[b], 1), _pick(kb, r[b], 1))
    if W is not None:
        _, k = _first_min(W, 1)                                       # (L, K)
        obj = (_pick(k, c[:, :, None, :], 1), _pick(k, r[:, :, None], 1))
    return pair, obj


def _object_rows(world, X, rs, dtype):
    """``(L, K)``: sphere ``(X[l, k], rs[l, k])`` to object ``k``."""
    cols, o = [], 0
    for kind, arrays in world_columns(world, dtype):
        n = arrays[0].shape[0]
        cols.append(to_objects(kind, arrays, X[:, o:o + n], rs[:, o:o + n]))
        o += n
    return jnp.concatenate(cols, axis=1)


def row_distances_lane(chain: Chain, model: CollisionModel, q, world: World | None = None):
    """The distances of one configuration ``q (dof,)``, one per *row*: each self-collision
    pair (``model.pair_names`` order), then each (link, world object) (link-major), as
    ``(n_pairs + n_links * n_objects,)``; ``inf`` for a link without spheres. The values are
    :func:`distances_lane`'s. Derivatives follow only each row's closest pair of spheres
    (:func:`row_distances_jacobian_lane` gives them in closed form)."""
    lay = layout(chain, model)
    R, p = link_frames(chain, q, lay)
    pair, obj = _closest(model, q, world, lay, R, p)
    inf = jnp.asarray(jnp.inf, q.dtype)
    has = jnp.asarray(lay.lmask.any(axis=1))
    out = []
    if pair is not None:
        a, b = lay.pair_a, lay.pair_b
        ca, ra, cb, rb = pair
        d = sphere_sphere(place(R[a], p[a], ca), ra, place(R[b], p[b], cb), rb)
        out.append(jnp.where(has[a] & has[b], d, inf))
    if obj is not None:
        cs, rs = obj
        Wd = _object_rows(world, place(R, p, cs), rs, q.dtype)
        out.append(jnp.where(has[:, None], Wd, inf).reshape(-1))
    if not out:
        return jnp.zeros((0,), q.dtype)
    return jnp.concatenate(out)


def row_distances_jacobian_lane(chain: Chain, model: CollisionModel, q,
                                world: World | None = None):
    """:func:`row_distances_lane`'s values and their Jacobian ``(R, dof)`` with respect to
    ``q``, in closed form: a row's derivative is the gradient of its distance with respect
    to its sphere centres (the unit line of centres for a pair; one reverse pass through the
    sphere-object formulas for the world) times the centres' point Jacobians
    (:func:`point_jacobians_lane`). Zero rows where the distance is
    ``inf``."""
    lay = layout(chain, model)
    frames = joint_frames_lane(chain, q)
    R, p = link_frames(chain, q, lay, frames)
    pair, obj = _closest(model, q, world, lay, R, p)
    rows_of = np.asarray(lay.used, np.int32)[lay.link_slot]           # chain row per link
    inf = jnp.asarray(jnp.inf, q.dtype)
    has = jnp.asarray(lay.lmask.any(axis=1))
    out, jac = [], []
    if pair is not None:
        a, b = lay.pair_a, lay.pair_b
        ca, ra, cb, rb = pair
        Xa, Xb = place(R[a], p[a], ca), place(R[b], p[b], cb)
        v = Xa - Xb
        nv = norm(v)
        u = v / jnp.where(nv > 0, nv, 1.0)[:, None]                  # 0 at coincident centres
        Ja = point_jacobians_lane(chain, q, rows_of[a], Xa, frames)
        Jb = point_jacobians_lane(chain, q, rows_of[b], Xb, frames)
        ok = has[a] & has[b]
        out.append(jnp.where(ok, nv - ra - rb, inf))
        jac.append(jnp.where(ok[:, None], fsum_prod(u[..., None], Ja - Jb, axis=-2), 0.0))
    if obj is not None:
        cs, rs = obj
        X = place(R, p, cs)                                          # (L, K, 3)
        L, K = X.shape[0], X.shape[1]
        Wd, back = jax.vjp(lambda x: _object_rows(world, x, rs, q.dtype), X)
        gX = back(jnp.ones_like(Wd))[0].reshape(L * K, 3)             # each row's own centre
        J = point_jacobians_lane(chain, q, np.repeat(rows_of, K), X.reshape(L * K, 3), frames)
        ok = jnp.repeat(has, K)
        out.append(jnp.where(ok, Wd.reshape(-1), inf))
        jac.append(jnp.where(ok[:, None], fsum_prod(gX[..., None], J, axis=-2), 0.0))
    if not out:
        return jnp.zeros((0,), q.dtype), jnp.zeros((0, q.shape[0]), q.dtype)
    return jnp.concatenate(out), jnp.concatenate(jac)
