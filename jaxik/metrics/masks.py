"""Which parts of a pose the success criterion checks: :class:`PoseMask`, built from what a
metric declares (:func:`constraint_mask`).

A metric declares, per task frame, the position coordinates and frame axes it pins down
(:mod:`jaxik.metrics.constraints`); :func:`constraint_mask` turns the declaration (with the
weights of :class:`~jaxik.metrics.Weighted`, traced or not) into boolean masks, and the
criterion (:mod:`jaxik.metrics.criteria`) checks those parts of the true pose error. A metric
that declares nothing, and ``metric=None``, mean the full pose. For a
:class:`~jaxik.metrics.MultiFrame` metric the masks are ``(n, 3)``, one row per frame.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .base import Metric
from .registry import get

__all__ = ["PoseMask", "full_mask", "constraint_mask", "mask_for", "metric_frames"]


class PoseMask(NamedTuple):
    """Which position coordinates (``coords``, x y z) and frame axes (``axes``, i j k) the
    criterion checks: boolean arrays ``(3,)`` for one frame, ``(n, 3)`` for ``n`` frames.
    ``axes`` has zero, one (a pointing axis) or three (the full rotation) entries set."""

    coords: jax.Array
    axes: jax.Array


def full_mask(n_frames: int = 1) -> PoseMask:
    """Check the full pose (of every frame)."""
    shape = (3,) if n_frames == 1 else (n_frames, 3)
    return PoseMask(jnp.ones(shape, bool), jnp.ones(shape, bool))


def _any(terms):
    out = jnp.asarray(False)
    for t in terms:
        out = out | t
    return out


def constraint_mask(metric) -> PoseMask:
    """The :class:`PoseMask` of what ``metric`` (a key, a metric object or None) constrains.

    Groups of a :class:`~jaxik.metrics.Weighted` metric whose weights are all zero are dropped,
    evaluated on the weight values (a traced ``W`` gives traced masks, so new weights never
    recompile). Two or more axes become the full rotation. A metric that declares nothing, a
    user-defined metric that is not a :class:`~jaxik.metrics.Metric`, and ``None`` give the
    full pose."""
    if metric is None:
        return full_mask(1)
    if isinstance(metric, str):
        metric = get(metric)
    if not isinstance(metric, Metric):
        return full_mask(int(getattr(metric, "n_frames", 1)))
    n = metric.n_frames
    groups = metric.constraint_groups()
    active = metric.group_active(groups)
    coords, axes = [], []
    for f in range(n):
        mine = [(c, on) for (g, _, _, c), on in zip(groups, active) if g == f]
        coords.append(jnp.stack([_any(on for c, on in mine if c.coord_mask()[k])
                                 for k in range(3)]))
        axes.append(jnp.stack([_any(on for c, on in mine if c.axis_mask()[k])
                               for k in range(3)]))
    cm, am = jnp.stack(coords), jnp.stack(axes)
    am = am | (jnp.sum(am.astype(jnp.int32), -1, keepdims=True) >= 2)      # two axes fix the third
    declared = jnp.any(cm) | jnp.any(am)
    cm, am = cm | ~declared, am | ~declared                # nothing declared: full pose
    if n == 1:
        cm, am = cm[0], am[0]
    return PoseMask(cm, am)


def metric_frames(metric) -> int:
    """The number of task frames ``metric`` (a key, a metric object or None) is judged on:
    its ``n_frames`` (1 for ``None`` and for metrics that do not say)."""
    if metric is None:
        return 1
    metric = get(metric) if isinstance(metric, str) else metric
    return int(getattr(metric, "n_frames", 1))


def mask_for(metric, n_frames: int) -> PoseMask:
    """The :class:`PoseMask` of ``metric`` for poses of ``n_frames`` frames (``None``: the full
    pose of every frame). Raises ``ValueError`` when the metric has another number of frames."""
    if metric is None:
        return full_mask(n_frames)
    metric = get(metric) if isinstance(metric, str) else metric
    if int(getattr(metric, "n_frames", 1)) != n_frames:
        raise ValueError(f"metric {getattr(metric, 'key', metric)!r} has "
                         f"{getattr(metric, 'n_frames', 1)} frames, the poses have {n_frames}")
    return constraint_mask(metric)
