"""Centre of mass of a chain's links, as a pure, batched jax function of ``q``.

The chain's bodies (static ``body_rows``/``body_names``, array fields ``masses`` and ``coms``)
are point masses fixed in the frames of their rows' links (row -1: the chain base). A chain
built from a URDF has one body per link with an ``<inertial>`` among the links that move with
it: the base link itself (static in the base frame), every row's child link and the links
hanging from those through fixed joints off the chain. Links past a moving joint that is not
part of the chain are not counted (lock such a joint with ``locked=`` to count them).

    c(q) = sum_b m_b X_{row(b)}(q) c_b / sum_b m_b

in the world frame (``chain.base`` included), so its Jacobian comes from ``jax.jacfwd``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .chain import Chain
from .kinematics import check_q, link_frames_lane, weighted_points_lane

__all__ = ["center_of_mass", "com_jacobian", "com_lane", "com_and_jacobian_lane", "total_mass"]


def _check_bodies(chain: Chain):
    if not isinstance(chain, Chain):
        raise TypeError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if not chain.body_rows or chain.masses is None:
        raise ValueError(f"chain {chain.name!r} has no link masses: the centre of mass needs a "
                         f"chain built from a URDF whose links have <inertial> elements (or "
                         f"Chain.from_joints(..., bodies=[(name, link, mass, xyz), ...]))")
    m = chain.masses
    if not isinstance(m, jax.core.Tracer) and not float(np.sum(np.asarray(m))) > 0:
        raise ValueError(f"chain {chain.name!r}: the link masses sum to "
                         f"{float(np.sum(np.asarray(m)))}, not a positive total mass")


def total_mass(chain: Chain):
    """Sum of the chain's link masses (kg)."""
    _check_bodies(chain)
    return jnp.sum(jnp.asarray(chain.masses))


def com_lane(chain: Chain, q):
    """Centre of mass ``(3,)`` in the world frame for one configuration ``q (dof,)`` (no
    batch axes, no input checks)."""
    c = jnp.asarray(chain.coms).astype(q.dtype)
    m = jnp.asarray(chain.masses).astype(q.dtype)
    # bodies grouped by row (static): per row the mass and the first moment m c in its frame,
    # then one rotation per row instead of one per body
    rows = sorted(set(chain.body_rows))
    S = np.asarray([[rb == r for rb in chain.body_rows] for r in rows], np.float64)
    m_r = jnp.asarray(S, q.dtype) @ m                      # (n_rows_with_bodies,)
    mc_r = jnp.asarray(S, q.dtype) @ (m[:, None] * c)      # (n_rows_with_bodies, 3)
    moment = jnp.zeros(3, q.dtype)
    for k, (R, p) in enumerate(link_frames_lane(chain, q, rows)):
        moment = moment + R[:, 0] * mc_r[k, 0] + R[:, 1] * mc_r[k, 1] + R[:, 2] * mc_r[k, 2] \
            + m_r[k] * p
    return moment / jnp.sum(m)


def com_and_jacobian_lane(chain: Chain, q):
    """``(c (3,), dc/dq (3, dof))`` for one configuration, the Jacobian in closed form
    (:func:`jaxik.kinematics.weighted_points_lane` with the mass fractions of the rows at
    their mass centres): one pass of the joint frames, no forward-mode sweep over the joints
    (the solvers' centre-of-mass task uses it)."""
    c = jnp.asarray(chain.coms).astype(q.dtype)
    m = jnp.asarray(chain.masses).astype(q.dtype)
    rows = sorted(set(chain.body_rows))
    S = jnp.asarray(np.asarray([[rb == r for rb in chain.body_rows] for r in rows],
                               np.float64), q.dtype)
    m_r = S @ m
    centre = (S @ (m[:, None] * c)) / jnp.where(m_r > 0, m_r, 1.0)[:, None]
    return weighted_points_lane(chain, q, rows, m_r / jnp.sum(m), centre)


def _map(fn, q):
    if q.ndim == 1:
        return fn(q)
    out = jax.vmap(fn)(q.reshape((-1, q.shape[-1])))
    return out.reshape(q.shape[:-1] + out.shape[1:])


@jax.jit
def _com_core(chain, q):
    return _map(lambda x: com_lane(chain, x), q)


@jax.jit
def _com_jac_core(chain, q):
    return _map(lambda x: jax.jacfwd(lambda y: com_lane(chain, y))(x), q)


def center_of_mass(chain: Chain, q):
    """Centre of mass of the chain's links in the world frame (the chain base frame moved by
    ``chain.base``), ``(..., 3)`` for ``q`` of shape ``(..., dof)``. ``ValueError`` for a chain
    without link masses (e.g. a DH robot)."""
    _check_bodies(chain)
    return _com_core(chain, check_q(chain, q))


def com_jacobian(chain: Chain, q):
    """``d center_of_mass / d q``, ``(..., 3, dof)``, by ``jax.jacfwd``."""
    _check_bodies(chain)
    return _com_jac_core(chain, check_q(chain, q))
