"""The choice among the closed form's solutions: the branch nearest a reference
configuration, or nearest the middle of the joint ranges (thesis 4.67)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .arm import ArmParams, arm_params

__all__ = ["angle_diff", "nearest_branch", "midrange_branch", "midrange_weights",
           "midrange_weights_from"]


def angle_diff(a, b, limited):
    """``a - b``, for unlimited joints (``limited`` False) wrapped into ``[-pi, pi]``."""
    d = a - b
    wrapped = d - 2 * np.pi * jnp.round(d / (2 * np.pi))
    return jnp.where(limited, d, wrapped)


def nearest_branch(q, valid, q_ref, *, weights=None, chain=None):
    """The valid branch nearest ``q_ref (..., 7)``: ``(q (..., 7), index (...), found (...))``
    from :func:`ik`'s ``q (..., 8, 7)`` / ``valid (..., 8)``; distance
    ``sum_i w_i d_i^2`` (default weights 1; unlimited joints by their wrapped difference).
    Where no branch is valid, ``found`` is False and branch 0 is returned."""
    P = arm_params(chain, jnp.result_type(q))
    w = jnp.ones(7, q.dtype) if weights is None else jnp.asarray(weights, q.dtype)
    d = angle_diff(q, jnp.asarray(q_ref, q.dtype)[..., None, :], P.limited)
    cost = jnp.where(valid, jnp.sum(w * d * d, -1), jnp.inf)
    idx = jnp.argmin(cost, -1)
    out = jnp.take_along_axis(q, idx[..., None, None], -2)[..., 0, :]
    return out, idx, jnp.any(valid, -1)


def midrange_weights_from(P: ArmParams):
    """Weights of the thesis's mid-range objective (4.67): ``(hi - lo)^-2`` for limited
    joints, 0 for unlimited ones; and the mid-range ``theta_m`` (0 for unbounded joints)."""
    span = P.upper - P.lower
    ok = P.limited & jnp.isfinite(span) & (span > 0)
    w = jnp.where(ok, 1.0 / jnp.where(ok, span, 1.0) ** 2, 0.0)
    mid = jnp.where(jnp.isfinite(P.lower + P.upper), 0.5 * (P.lower + P.upper), 0.0)
    return w, mid


def midrange_weights(chain=None, dtype=None):
    """``(w (7,), theta_m (7,))`` of the mid-range objective (4.67) for ``chain``."""
    return midrange_weights_from(arm_params(chain, dtype))


def midrange_branch(q, valid, *, chain=None):
    """The valid branch with the smallest weighted mid-range distance (4.67, the [MAGIKS]
    choice): ``(q (..., 7), index (...), found (...))``."""
    w, mid = midrange_weights(chain, jnp.result_type(q))
    P = arm_params(chain, jnp.result_type(q))
    d = angle_diff(q, mid, P.limited)
    cost = jnp.where(valid, jnp.sum(w * d * d, -1), jnp.inf)
    idx = jnp.argmin(cost, -1)
    out = jnp.take_along_axis(q, idx[..., None, None], -2)[..., 0, :]
    return out, idx, jnp.any(valid, -1)
