"""The metric protocol and the ways to combine metrics (thesis 5, eq. 5.2 and 5.4).

A metric is a pure function ``metric(T_actual, T_target) -> (..., m)`` on ``(..., 4, 4)`` poses
with a declared size ``m`` (``metric.size``) and a declaration of what it pins down
(``metric.constraints``, :mod:`jaxik.metrics.constraints`), which is what success is judged on.

Metric objects are frozen dataclasses registered as pytrees (:func:`register_metric`): their
structure (keys, coordinate and axis selections, powers, parametrizations) is static pytree
metadata, hashed and compared by value; their numbers (the weights ``W`` of :class:`Weighted`)
are array leaves. So a metric can be an ordinary argument of a jitted function (or a pytree
child of a solver config), and a new weight array of the same shape never recompiles. A metric
without array leaves (every unweighted metric) is also hashable and can be a static argument.

Composites:

* :class:`Combined` (``"DiCaCo+AxInPr(ijk)"``): the separated pose metric of eq. 5.2, the parts'
  residuals concatenated in order;
* :class:`Weighted`: ``e = W f`` (eq. 5.4) with ``W`` an array pytree leaf, so changing the
  weights never recompiles (pass it as a normal, not a static, argument);
* :class:`MultiFrame`: several task frames / task points (multiple end-effectors) stacked into
  one residual: part ``i`` is applied to frame ``i`` of ``(..., n, 4, 4)`` inputs.

Every metric also has ``singular(T_actual, T_target) -> (...,) bool``: True where the residual
is at (or within a ``sqrt(eps)`` guard band of) a configuration where the metric is genuinely
singular (its value or Jacobian is clamped there) or vanishes although the poses differ. It is
False everywhere for metrics without such points. Success must still be judged by the true pose
error (:mod:`jaxik.metrics.success`), never by a small residual.
"""

from __future__ import annotations

import abc

import dataclasses
import math
from typing import Tuple

import jax
import jax.numpy as jnp
import numpy as np

from .constraints import NOTHING, POSITION, ROTATION

__all__ = ["Metric", "PositionMetric", "OrientationMetric", "Combined",
           "MultiFrame", "check_poses", "guard_tol", "register_metric"]


def register_metric(cls, data_fields=()):
    """Register the metric dataclass ``cls`` as a pytree: ``data_fields`` are children (arrays
    or sub-metrics), every other field is static metadata (hashed by value). Returns ``cls``."""
    names = [f.name for f in dataclasses.fields(cls)]
    meta = [n for n in names if n not in data_fields]
    return jax.tree_util.register_dataclass(cls, data_fields=list(data_fields),
                                            meta_fields=meta)


def guard_tol(x) -> float:
    """The guard band used by the singularity flags: ``sqrt(eps)`` of ``x``'s dtype."""
    return math.sqrt(float(jnp.finfo(x.dtype).eps))


def _as_float(x, name):
    try:
        x = jnp.asarray(x)
    except TypeError as err:
        raise ValueError(f"{name} must be an array of poses, got {type(x).__name__}") from err
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def check_poses(T_actual, T_target, n_frames: int = 1):
    """Validate a pair of pose arrays and broadcast them to a common shape and dtype.

    ``n_frames == 1``: shapes ``(..., 4, 4)``; otherwise ``(..., n_frames, 4, 4)``. Leading axes
    broadcast against each other. Raises ``ValueError`` naming the offending argument."""
    tail = (4, 4) if n_frames == 1 else (n_frames, 4, 4)
    want = "(..., " + ", ".join(str(s) for s in tail) + ")"
    Ta = _as_float(T_actual, "T_actual")
    Tt = _as_float(T_target, "T_target")
    for name, T in (("T_actual", Ta), ("T_target", Tt)):
        if T.ndim < len(tail) or tuple(T.shape[T.ndim - len(tail):]) != tail:
            raise ValueError(f"{name} must have shape {want}, got shape {tuple(T.shape)}")
    try:
        lead = np.broadcast_shapes(Ta.shape[:Ta.ndim - len(tail)], Tt.shape[:Tt.ndim - len(tail)])
    except ValueError as err:
        raise ValueError(f"the batch shapes of T_actual {tuple(Ta.shape)} and T_target "
                         f"{tuple(Tt.shape)} do not broadcast") from err
    dtype = jnp.result_type(Ta.dtype, Tt.dtype)
    Ta = jnp.broadcast_to(Ta.astype(dtype), lead + tail)
    Tt = jnp.broadcast_to(Tt.astype(dtype), lead + tail)
    return Ta, Tt


class Metric(abc.ABC):
    """Base class. Subclasses are frozen dataclasses implementing ``key``, ``size``,
    ``_evaluate(Ta, Tt)`` on validated ``(..., [n,] 4, 4)`` arrays and optionally
    ``_singular``."""

    #: frames consumed from the pose arrays (1, or n for :class:`MultiFrame`)
    n_frames = 1
    #: True for the wrappers (MultiFrame, Weighted) that cannot be parts of a Combined or
    #: MultiFrame
    wraps = False

    def _groups(self) -> tuple:
        """``((start, stop, Constraints), ...)`` over the residual entries of a single-frame
        metric (see :meth:`constraint_groups`); the base class declares nothing."""
        return ()

    def constraint_groups(self) -> tuple:
        """``((frame, start, stop, Constraints), ...)``: residual entries ``start:stop``
        constrain the declared parts of task frame ``frame`` (together, not one by one).
        Structural (independent of weight values); see :mod:`jaxik.metrics.constraints`."""
        return tuple((0, a, b, c) for a, b, c in self._groups())

    def group_active(self, groups) -> tuple:
        """Per group of :meth:`constraint_groups`: whether it is in effect (Python ``True``, or
        for :class:`Weighted` a boolean array: some weight acting on it is nonzero)."""
        return (True,) * len(groups)

    @property
    def frame_constraints(self) -> tuple:
        """One :class:`Constraints` per task frame: the union of the groups on that frame
        (structural: a zero weight of :class:`Weighted` is taken into account only by the
        success criterion, :func:`jaxik.metrics.success.constraint_mask`, and by
        :attr:`Weighted.constraints` when its weights are concrete)."""
        out = [NOTHING] * self.n_frames
        for f, _, _, c in self.constraint_groups():
            out[f] = out[f] | c
        return tuple(out)

    @property
    def constraints(self):
        """What the metric pins down: a :class:`Constraints` (a tuple of them, one per frame,
        for a multi-frame metric). An empty declaration means the criterion judges the full
        pose."""
        fc = self.frame_constraints
        return fc[0] if self.n_frames == 1 else fc

    @property
    def partial(self) -> bool:
        """True when the zero set is larger than "poses equal" by design (a partial task:
        position only, orientation only, a subset of coordinates or of axes)."""
        return not all(c.full for c in self.frame_constraints)

    @property
    @abc.abstractmethod
    def key(self) -> str:
        """The thesis key of this metric, e.g. ``"AxInPr(ijk)"``."""

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """Number of residual entries m."""

    def __call__(self, T_actual, T_target):
        """Residual ``(..., size)``; shapes broadcast over leading axes."""
        Ta, Tt = check_poses(T_actual, T_target, self.n_frames)
        return self._evaluate(Ta, Tt)

    def singular(self, T_actual, T_target):
        """``(...,)`` booleans: near a singular point or spurious zero of this metric."""
        Ta, Tt = check_poses(T_actual, T_target, self.n_frames)
        return self._singular(Ta, Tt)

    def _singular(self, Ta, Tt):
        lead = Ta.shape[:Ta.ndim - (2 if self.n_frames == 1 else 3)]
        return jnp.zeros(lead, bool)

    def __add__(self, other):
        if not isinstance(other, Metric):
            return NotImplemented
        return Combined(_parts(self) + _parts(other))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.key!r}, size={self.size})"


def _parts(m: Metric) -> tuple:
    return m.parts if isinstance(m, Combined) else (m,)


class PositionMetric(Metric):
    """A metric on the translation parts only (thesis 5.1). ``on_points(p_actual, p_target)``
    evaluates it on ``(..., 3)`` points (task points)."""

    def _groups(self) -> tuple:
        return ((0, self.size, POSITION),)

    def on_points(self, p_actual, p_target):
        pa = _as_float(p_actual, "p_actual")
        pt = _as_float(p_target, "p_target")
        for name, p in (("p_actual", pa), ("p_target", pt)):
            if p.ndim < 1 or p.shape[-1] != 3:
                raise ValueError(f"{name} must have shape (..., 3), got shape {tuple(p.shape)}")
        dtype = jnp.result_type(pa.dtype, pt.dtype)
        return self._points(pa.astype(dtype), pt.astype(dtype))

    def _evaluate(self, Ta, Tt):
        return self._points(Ta[..., :3, 3], Tt[..., :3, 3])


class OrientationMetric(Metric):
    """A metric on the rotation parts only (thesis 5.2). ``on_rotations(R_actual, R_target)``
    evaluates it on ``(..., 3, 3)`` rotation matrices."""

    def _groups(self) -> tuple:
        return ((0, self.size, ROTATION),)

    def on_rotations(self, R_actual, R_target):
        Ra = _as_float(R_actual, "R_actual")
        Rt = _as_float(R_target, "R_target")
        for name, R in (("R_actual", Ra), ("R_target", Rt)):
            if R.ndim < 2 or tuple(R.shape[-2:]) != (3, 3):
                raise ValueError(f"{name} must have shape (..., 3, 3), got shape "
                                 f"{tuple(R.shape)}")
        dtype = jnp.result_type(Ra.dtype, Rt.dtype)
        lead = np.broadcast_shapes(Ra.shape[:-2], Rt.shape[:-2])
        Ra = jnp.broadcast_to(Ra.astype(dtype), lead + (3, 3))
        Rt = jnp.broadcast_to(Rt.astype(dtype), lead + (3, 3))
        return self._rot(Ra, Rt)

    def _evaluate(self, Ta, Tt):
        return self._rot(Ta[..., :3, :3], Tt[..., :3, :3])

    def _singular(self, Ta, Tt):
        return self._rot_singular(Ta[..., :3, :3], Tt[..., :3, :3])

    def _rot_singular(self, Ra, Rt):
        return jnp.zeros(Ra.shape[:-2], bool)


@dataclasses.dataclass(frozen=True, repr=False)
class Combined(Metric):
    """Separated pose metric (eq. 5.2): the residuals of ``parts`` concatenated. Built by
    ``"DiCaCo+AxInPr(ijk)"`` keys, by ``metric_a + metric_b`` or by
    :func:`jaxik.metrics.pose_metric`."""

    parts: Tuple[Metric, ...]

    def __post_init__(self):
        parts = tuple(self.parts)
        if not parts:
            raise ValueError("parts must contain at least one metric")
        for p in parts:
            if not isinstance(p, Metric) or p.wraps:
                raise ValueError(f"parts must be single-frame metrics, got {p!r} (wrap a "
                                 f"Combined in Weighted or MultiFrame instead)")
        object.__setattr__(self, "parts", parts)

    @property
    def key(self) -> str:
        return "+".join(p.key for p in self.parts)

    @property
    def size(self) -> int:
        return sum(p.size for p in self.parts)

    def _groups(self) -> tuple:
        out, off = [], 0
        for p in self.parts:
            out += [(off + a, off + b, c) for a, b, c in p._groups()]
            off += p.size
        return tuple(out)

    def _evaluate(self, Ta, Tt):
        return jnp.concatenate([p._evaluate(Ta, Tt) for p in self.parts], -1)

    def _singular(self, Ta, Tt):
        out = self.parts[0]._singular(Ta, Tt)
        for p in self.parts[1:]:
            out = out | p._singular(Ta, Tt)
        return out


@dataclasses.dataclass(frozen=True, repr=False)
class MultiFrame(Metric):
    """Several task frames (end-effectors or task points) in one residual: ``parts[i]`` is
    applied to frame ``i`` of ``(..., n, 4, 4)`` pose arrays and the results are concatenated
    (thesis 5: an end-effector is an ensemble of task points and task frames). Use position
    metrics for task points (their rotation blocks are ignored)."""

    wraps = True

    parts: Tuple[Metric, ...]

    def __post_init__(self):
        parts = tuple(self.parts)
        if not parts:
            raise ValueError("parts must contain at least one metric")
        for p in parts:
            if not isinstance(p, Metric) or p.wraps:
                raise ValueError(f"parts must be single-frame metrics, got {p!r}")
        object.__setattr__(self, "parts", parts)

    @classmethod
    def repeat(cls, metric: Metric, n: int) -> "MultiFrame":
        """The same metric on each of ``n`` frames."""
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, got {n!r}")
        return cls((metric,) * int(n))

    @property
    def n_frames(self) -> int:
        return len(self.parts)

    @property
    def key(self) -> str:
        return "[" + ", ".join(p.key for p in self.parts) + "]"

    @property
    def size(self) -> int:
        return sum(p.size for p in self.parts)

    def constraint_groups(self) -> tuple:
        """Groups of every part, on that part's frame (see :meth:`Metric.constraint_groups`).
        The criterion checks each frame on what its part declares; every frame whose part
        declares something is checked, and all of them must pass."""
        out, off = [], 0
        for i, p in enumerate(self.parts):
            out += [(i, off + a, off + b, c) for _, a, b, c in p.constraint_groups()]
            off += p.size
        return tuple(out)

    def _evaluate(self, Ta, Tt):
        return jnp.concatenate([p._evaluate(Ta[..., i, :, :], Tt[..., i, :, :])
                                for i, p in enumerate(self.parts)], -1)

    def _singular(self, Ta, Tt):
        out = self.parts[0]._singular(Ta[..., 0, :, :], Tt[..., 0, :, :])
        for i, p in enumerate(self.parts[1:], 1):
            out = out | p._singular(Ta[..., i, :, :], Tt[..., i, :, :])
        return out


register_metric(Combined, data_fields=("parts",))
register_metric(MultiFrame, data_fields=("parts",))
