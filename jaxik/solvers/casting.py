"""Casting a solver config to the dtype of a solve, remembered for repeated calls.

:func:`cast_config` turns every array leaf of a :class:`~jaxik.solvers.SolverConfig` into an
array of the targets' dtype (``max_iters`` int32). Casts of configs whose leaves are plain
numbers (hashable: the defaults, thesis keys) are kept on the device and reused, so a call that
solves one pose pays neither the conversion nor a host-to-device copy of the config.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..memo import Memo
from . import validation as _validation

__all__ = ["cast_config"]

_MEMO = Memo(256)


def _concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _arr(x):
    if isinstance(x, jax.core.Tracer):
        return x
    a = np.array(x)
    a.flags.writeable = False
    return a


def cast_config(cfg, dtype):
    """``cfg`` with its array leaves cast to ``dtype`` (see the module docstring)."""
    def conv(x):
        a = _arr(x)
        if jnp.issubdtype(a.dtype, jnp.floating) or jnp.issubdtype(a.dtype, jnp.integer) \
                or a.dtype == jnp.bool_:
            return _arr(a.astype(dtype))
        return a

    def conv_metric(x):
        a = _arr(x)
        return _arr(a.astype(dtype)) if jnp.issubdtype(a.dtype, jnp.floating) else a

    try:
        key = (cfg, jnp.dtype(dtype).name)
        hit = _MEMO.get(key)
    except TypeError:  # array leaves: not hashable
        key, hit = None, None
    if hit is not None:
        return hit
    data = [f.name for f in dataclasses.fields(cfg) if not f.metadata.get("static")]
    changes = {name: jax.tree_util.tree_map(conv, getattr(cfg, name))
               for name in data if name not in ("max_iters", "metric")}
    _validation.CASTING[0] = True
    try:
        out = dataclasses.replace(cfg, max_iters=_arr(_arr(cfg.max_iters).astype(np.int32)),
                                  metric=jax.tree_util.tree_map(conv_metric, cfg.metric),
                                  **changes)
    finally:
        _validation.CASTING[0] = False
    if key is not None and _concrete(out):
        with jax.ensure_compile_time_eval():  # concrete even inside a caller's trace
            out = jax.device_put(out)
        _MEMO.put(key, out)
    return out
