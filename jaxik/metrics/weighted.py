"""The weighted metric ``e = W f`` of thesis eq. 5.4 (:class:`Weighted`)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import rotations as rot
from .base import Metric
from .constraints import NOTHING

__all__ = ["Weighted"]


@dataclasses.dataclass(frozen=True, eq=False, repr=False, init=False)
class Weighted(Metric):
    """``e = W f`` (thesis eq. 5.4): a weighting matrix ``W`` (``m x p``) applied to the
    residual ``f`` of ``metric`` (size ``p``). A 1-D ``W`` of length ``p`` is a diagonal
    weighting. ``W`` is an array pytree leaf (changing its values never recompiles), so pass a
    ``Weighted`` metric to ``jit`` as an ordinary argument, not a static one (as a static
    argument it is hashed by identity).

    As the thesis notes, ``W f`` is an error vector (zero iff the poses are equal) only when
    ``W`` has full column rank (diagonal: no zero weight); ``partial`` reports that.

    Declared constraints: those of ``metric`` minus the groups every weight of which is zero
    (:mod:`jaxik.metrics.constraints`). The success criterion evaluates that rule on the weight
    values (also when they are traced); :attr:`constraints` applies it when ``W`` is concrete
    and reports the structural declaration of ``metric`` otherwise."""

    #: a Weighted metric cannot be a part of a Combined or MultiFrame (weight those instead)
    wraps = True

    metric: Metric
    W: jax.Array

    def __init__(self, metric: Metric, W):
        if not isinstance(metric, Metric) or isinstance(metric, Weighted):
            raise ValueError(f"metric must be an unweighted jaxik metric, got {metric!r}")
        if not isinstance(W, jax.core.Tracer):
            try:
                W = jnp.asarray(W)
            except TypeError as err:
                raise ValueError(f"W must be an array of weights, got {type(W).__name__}") \
                    from err
        if not jnp.issubdtype(W.dtype, jnp.floating):
            W = W.astype(jnp.result_type(float))
        if W.ndim == 1:
            if W.shape[0] != metric.size:
                raise ValueError(f"W (diagonal) must have length {metric.size} (the size of "
                                 f"{metric.key!r}), got shape {tuple(W.shape)}")
        elif W.ndim == 2:
            if W.shape[1] != metric.size or W.shape[0] < 1:
                raise ValueError(f"W must have shape (m, {metric.size}) for {metric.key!r}, "
                                 f"got shape {tuple(W.shape)}")
        else:
            raise ValueError(f"W must be a vector or a matrix, got shape {tuple(W.shape)}")
        if not isinstance(W, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(W))):
            raise ValueError("W contains NaN or infinite entries")
        object.__setattr__(self, "metric", metric)
        object.__setattr__(self, "W", W)

    @property
    def n_frames(self) -> int:
        return self.metric.n_frames

    @property
    def key(self) -> str:
        return f"W*({self.metric.key})"

    @property
    def size(self) -> int:
        return self.metric.size if self.W.ndim == 1 else int(self.W.shape[0])

    def constraint_groups(self) -> tuple:
        return self.metric.constraint_groups()

    def group_active(self, groups) -> tuple:
        """A group is in effect iff some weight acting on its entries is nonzero (for a matrix
        ``W``: some entry of its columns ``start:stop``)."""
        W = self.W
        out = []
        for _, a, b, _ in groups:
            cols = W[a:b] if W.ndim == 1 else W[:, a:b]
            out.append(jnp.any(cols != 0))
        return tuple(out)

    @property
    def frame_constraints(self) -> tuple:
        if isinstance(self.W, jax.core.Tracer):
            return self.metric.frame_constraints
        groups = self.constraint_groups()
        out = [NOTHING] * self.n_frames
        for (f, _, _, c), on in zip(groups, self.group_active(groups)):
            if bool(on):
                out[f] = out[f] | c
        return tuple(out)

    @property
    def partial(self) -> bool:
        if self.metric.partial:
            return True
        if isinstance(self.W, jax.core.Tracer):
            return False
        W = np.asarray(self.W, dtype=np.float64)
        if W.ndim == 1:
            return bool(np.any(W == 0))
        return bool(np.linalg.matrix_rank(W) < W.shape[1])

    def _evaluate(self, Ta, Tt):
        f = self.metric._evaluate(Ta, Tt)
        W = self.W.astype(f.dtype)
        if W.ndim == 1:
            return f * W
        return rot.fsum(W * f[..., None, :], -1)

    def _singular(self, Ta, Tt):
        return self.metric._singular(Ta, Tt)



def _weighted_unflatten(_, children):
    # rebuilt without validation: jax rebuilds pytrees with tracers or placeholders as leaves
    obj = object.__new__(Weighted)
    object.__setattr__(obj, "metric", children[0])
    object.__setattr__(obj, "W", children[1])
    return obj


jax.tree_util.register_pytree_with_keys(
    Weighted,
    lambda w: (((jax.tree_util.GetAttrKey("metric"), w.metric),
                (jax.tree_util.GetAttrKey("W"), w.W)), None),
    _weighted_unflatten,
    flatten_func=lambda w: ((w.metric, w.W), None),
)
