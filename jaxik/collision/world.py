"""The world the robot must not touch: spheres, oriented boxes, capsules and planes, a pytree.

Every part is optional. All arrays of a world share one leading batch shape (``()`` for one
world for every configuration, ``(N,)`` for one world per target, broadcast against ``q``'s
leading axes by :func:`jaxik.collision.distance`):

* ``spheres=(centres (..., S, 3), radii (..., S))``;
* ``boxes=(centres (..., B, 3), half_extents (..., B, 3), rotations (..., B, 3, 3))``: a box's
  axes are the rotation's columns in the world frame;
* ``capsules=(a (..., C, 3), b (..., C, 3), radii (..., C))``: the points within ``radius`` of
  the segment ``a -> b``;
* ``planes=(normals (..., P, 3), offsets (..., P))``: the obstacle is the half-space
  ``n . x < offset`` (free side where ``n . x >= offset``; normals are normalised here).

The objects are numbered in that order (spheres, boxes, capsules, planes) in
:func:`jaxik.collision.distances`' ``world`` values. Values are checked where they are concrete
(not inside a caller's ``jit``): shapes, finite numbers, radii and half extents >= 0,
rotations orthonormal with determinant +1 (to 1e-5), normals non-zero.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np

from .files import read_json

__all__ = ["World", "load_world", "WORLD_FORMAT"]

#: the ``"format"`` of a saved world (:meth:`World.save`)
WORLD_FORMAT = "jaxik-world"

_PARTS = {"spheres": (("centres", 1), ("radii", 0)),
          "boxes": (("centres", 1), ("half_extents", 1), ("rotations", 2)),
          "capsules": (("a", 1), ("b", 1), ("radii", 0)),
          "planes": (("normals", 1), ("offsets", 0))}


def _concrete(x):
    return not isinstance(x, jax.core.Tracer)


def _part(name, value):
    """``value`` as a tuple of arrays, shapes checked; None stays None."""
    if value is None:
        return None
    fields = _PARTS[name]
    if not isinstance(value, (tuple, list)) or len(value) != len(fields):
        raise ValueError(f"{name} must be a tuple ({', '.join(f for f, _ in fields)}), got "
                         f"{type(value).__name__}")
    arrs = []
    for (f, nd), v in zip(fields, value):
        a = v if isinstance(v, jax.Array) else np.asarray(v, np.float64) \
            if not isinstance(v, np.ndarray) else v
        if np.dtype(a.dtype).kind not in "biuf":
            raise ValueError(f"{name} {f} must hold real numbers, got dtype {a.dtype}")
        tail = (3,) * nd
        if a.ndim < 1 + nd or tuple(a.shape[a.ndim - nd:]) != tail:
            want = "(..., n" + "".join(f", {t}" for t in tail) + ")"
            raise ValueError(f"{name} {f} must have shape {want}, got {tuple(a.shape)}")
        arrs.append(a)
    lead = [a.shape[:a.ndim - nd] for a, (_, nd) in zip(arrs, fields)]
    if any(s != lead[0] for s in lead):
        raise ValueError(f"{name}: {', '.join(f for f, _ in fields)} must agree in their "
                         f"leading shape (..., n), got {[tuple(s) for s in lead]}")
    for a, (f, nd) in zip(arrs, fields):
        if not _concrete(a):
            continue
        x = np.asarray(a, np.float64)
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} {f} contains NaN or infinite values")
        if f in ("radii", "half_extents") and np.any(x < 0):
            raise ValueError(f"{name} {f} must be >= 0, got a minimum of {x.min()}")
        if f == "rotations":
            err = np.abs(np.swapaxes(x, -1, -2) @ x - np.eye(3)).max(initial=0.0)
            det = np.linalg.det(x) if x.size else np.ones(1)
            if err > 1e-5 or np.any(det < 0):
                raise ValueError(f"{name} rotations must be orthonormal with determinant +1 "
                                 f"(largest |R^T R - I| = {err:.2g})")
        if f == "normals" and x.size and np.min(np.linalg.norm(x, axis=-1)) < 1e-12:
            raise ValueError(f"{name} normals must be non-zero vectors")
    return tuple(arrs)


class World:
    """Obstacles (see the module docstring). ``World(spheres=..., boxes=..., capsules=...,
    planes=...)``; ``world.batch_shape`` is the leading shape shared by its arrays."""

    __slots__ = ("spheres", "boxes", "capsules", "planes")

    def __init__(self, spheres=None, boxes=None, capsules=None, planes=None):
        parts = dict(spheres=_part("spheres", spheres), boxes=_part("boxes", boxes),
                     capsules=_part("capsules", capsules), planes=_part("planes", planes))
        if parts["planes"] is not None:
            n, d = parts["planes"]
            norm = jnp.linalg.norm(jnp.asarray(n), axis=-1, keepdims=True)
            parts["planes"] = (jnp.asarray(n) / norm, d) if not _concrete(n) else \
                (np.asarray(n, np.float64) / np.asarray(norm), d)
        shapes = {k: tuple(v[0].shape[:-2]) for k, v in parts.items() if v is not None}
        if len(set(shapes.values())) > 1:
            raise ValueError(f"the world's parts must share one leading batch shape, got "
                             f"{shapes}")
        for k, v in parts.items():
            object.__setattr__(self, k, v)

    def __setattr__(self, name, value):
        raise AttributeError("a World is immutable; build a new one")

    @property
    def batch_shape(self) -> tuple:
        for k in _PARTS:
            v = getattr(self, k)
            if v is not None:
                return tuple(v[0].shape[:-2])
        return ()

    def counts(self) -> dict:
        """Number of objects of each kind."""
        return {k: (0 if getattr(self, k) is None else int(getattr(self, k)[0].shape[-2]))
                for k in _PARTS}

    @property
    def n_objects(self) -> int:
        return sum(self.counts().values())

    def __repr__(self) -> str:
        c = ", ".join(f"{k}={n}" for k, n in self.counts().items() if n)
        return f"World({c or 'empty'}, batch_shape={self.batch_shape})"

    def save(self, path) -> None:
        """Write the world as a small JSON file (one object per line, editable by hand; read
        back by :func:`load_world`): ``{"format": "jaxik-world", "version": 1, "boxes":
        {"centres": [...], "half_extents": [...], "rotations": [...]}, ...}`` with the kinds
        and field names of the constructor (module docstring)."""
        lines = ["{", f'  "format": {json.dumps(WORLD_FORMAT)},', '  "version": 1']
        for kind, fields in _PARTS.items():
            part = getattr(self, kind)
            if part is None:
                continue
            if not all(_concrete(a) for a in part):
                raise ValueError("world: a traced world cannot be saved")
            body = ",\n".join(f'    {json.dumps(f)}: ' + json.dumps(np.asarray(a, np.float64)
                                                                    .tolist())
                               for (f, _), a in zip(fields, part))
            lines[-1] += ","
            lines.append(f'  {json.dumps(kind)}: {{\n{body}\n  }}')
        lines.append("}")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")


def load_world(path) -> World:
    """Read a world written by :meth:`World.save` (or by hand). Each kind is an object of
    its constructor's fields; a box's ``rotations`` may be left out (axis-aligned boxes).
    A ``ValueError`` names the file and the key that is wrong."""
    data = read_json(path, WORLD_FORMAT, "world")
    unknown = set(data) - set(_PARTS) - {"format", "version"}
    if unknown:
        raise ValueError(f"{path!r}: unknown key(s) {sorted(unknown)} (a world has "
                         f"{', '.join(_PARTS)})")
    parts = {}
    for kind, fields in _PARTS.items():
        if kind not in data:
            continue
        el = data[kind]
        names = [f for f, _ in fields]
        if not isinstance(el, dict):
            raise ValueError(f"{path!r}: {kind!r} must be an object with {names}")
        if kind == "boxes" and "rotations" not in el and "centres" in el:
            el = dict(el, rotations=np.broadcast_to(
                np.eye(3), np.shape(el["centres"])[:-1] + (3, 3)).tolist())
        bad = set(el) - set(names)
        missing = [f for f in names if f not in el]
        if bad or missing:
            raise ValueError(f"{path!r}: {kind!r} needs the fields {names}"
                             + (f"; unknown {sorted(bad)}" if bad else "")
                             + (f"; missing {missing}" if missing else ""))
        try:
            parts[kind] = tuple(np.asarray(el[f], np.float64) for f in names)
        except (TypeError, ValueError):
            raise ValueError(f"{path!r}: {kind!r} fields must be (nested lists of) "
                             f"numbers") from None
    try:
        return World(**parts)
    except ValueError as exc:
        raise ValueError(f"{path!r}: {exc}") from None


def _flatten(w: World):
    present = tuple(k for k in _PARTS if getattr(w, k) is not None)
    return tuple(getattr(w, k) for k in present), present


def _unflatten(present, children):
    w = object.__new__(World)
    for k in _PARTS:
        object.__setattr__(w, k, None)
    for k, v in zip(present, children):
        object.__setattr__(w, k, tuple(v))
    return w


jax.tree_util.register_pytree_node(World, _flatten, _unflatten)
