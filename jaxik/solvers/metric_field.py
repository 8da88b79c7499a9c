"""How a :class:`~jaxik.solvers.SolverConfig` holds its metric: a key string goes through the
key language's metric rule, a jaxik metric is kept, and a user's callable that is not a pytree
is wrapped in :class:`CallableMetric` (static structure, hashed by identity)."""

from __future__ import annotations

import jax

from .. import metrics as _metrics
from . import tokens as _tokens

__all__ = ["CallableMetric", "metric_value"]


class CallableMetric:
    """A user's metric callable that is not a pytree (a function or object with ``.size``),
    held as static structure: hashed and compared by identity, so a new callable compiles
    anew. Other attributes (``constrains``, ``key``, ...) are those of the callable."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, T_actual, T_target):
        return self.fn(T_actual, T_target)

    def __getattr__(self, name):
        if name == "fn":
            raise AttributeError(name)
        return getattr(self.fn, name)

    def __eq__(self, other):
        return isinstance(other, CallableMetric) and other.fn is self.fn

    def __hash__(self):
        return hash(id(self.fn))

    def __repr__(self):
        return f"CallableMetric({self.fn!r})"


jax.tree_util.register_static(CallableMetric)


def metric_value(m):
    """The metric as held by a config: a key string goes through the key language's metric
    rule (:func:`jaxik.solvers.tokens.metric_from_text`: a key with no position part means
    ``DiCaCo+<key>``), a jaxik metric is kept, a non-pytree callable is wrapped in
    :class:`CallableMetric`. Anything else that jax puts there while rebuilding the pytree
    (placeholders) is kept as is."""
    if isinstance(m, str):
        return _tokens.metric_from_text(m)
    if isinstance(m, (_metrics.Metric, CallableMetric)):
        return m
    if isinstance(m, (bool, int, float, complex, list, tuple, dict)):
        raise ValueError(f"metric must be a metric key string or a metric object, got {m!r}")
    if callable(m) and jax.tree_util.treedef_is_leaf(jax.tree_util.tree_structure(m)):
        if not hasattr(m, "size"):
            raise ValueError("a metric object must declare its residual size as `.size`")
        return CallableMetric(m)
    return m
