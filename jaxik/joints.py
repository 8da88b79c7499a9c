"""Joint kinds, :class:`JointSpec` (the host-side description of one chain row) and the helper
that names the nearest valid choices in error messages.

Every chain constructor (:meth:`jaxik.Chain.from_dh`, :meth:`jaxik.Chain.from_urdf`,
:func:`jaxik.load_robot`) produces a list of :class:`JointSpec` rows and hands it to
:meth:`jaxik.Chain.from_joints`.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from . import transforms as tf

__all__ = ["JointSpec", "REVOLUTE", "PRISMATIC", "FIXED", "KINDS", "nearest_first",
           "check_joint", "as_transform", "as_point", "entries"]

REVOLUTE = "revolute"
PRISMATIC = "prismatic"
FIXED = "fixed"
KINDS = (REVOLUTE, PRISMATIC, FIXED)


@dataclass
class JointSpec:
    """Host-side description of one row, used to assemble a :class:`jaxik.Chain`.

    ``parent`` is the index of the parent row in the list being assembled (``-1``: base).
    ``lower``/``upper`` are in radians (revolute) or metres (prismatic); ``limited=False``
    marks a joint whose range is nominal only (continuous joints, or joints the thesis leaves
    unlimited): solvers then do not enforce it, sampling and default starts still use it.

    ``mimic``: the name of another moving row this row follows (``""``: an independent joint);
    its value is ``multiplier * q_leader + offset`` and it is not a variable of the chain. Its
    limits, where finite, are intersected into the leader's at assembly.
    """

    name: str
    kind: str
    parent: int
    pre: np.ndarray
    post: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf
    limited: bool = True
    link_name: str = ""
    mimic: str = ""
    multiplier: float = 1.0
    offset: float = 0.0


def nearest_first(word, choices: Iterable[str]) -> list[str]:
    """``choices`` sorted by similarity to ``word`` (most similar first, ties alphabetical)."""
    w = str(word).lower()
    return sorted(set(choices), key=lambda c: (-difflib.SequenceMatcher(None, w, c.lower()).ratio(), c))


def as_transform(T, name: str) -> np.ndarray:
    """``T`` as a validated float64 4x4 rigid transform (``ValueError`` naming ``name``)."""
    try:
        A = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 4x4 array of numbers, got {T!r}") from None
    return tf.check_homogeneous(A, name)


def as_point(name, xyz) -> np.ndarray:
    """``xyz`` as a finite float64 3-vector (``ValueError`` naming task point ``name``)."""
    try:
        v = np.asarray(xyz, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"task point {name!r} must be a finite 3-vector, got {xyz!r}")
    return v


def entries(items, what: str, fields: str) -> list[tuple]:
    """``items`` as a list of 3-tuples (``ValueError`` naming ``what`` otherwise)."""
    if items is None or isinstance(items, (str, bytes)):
        raise ValueError(f"{what} must be a sequence of ({fields}) tuples, got {items!r}")
    out = []
    for it in items:
        if isinstance(it, (str, bytes)) or not hasattr(it, "__len__") or len(it) != 3:
            raise ValueError(f"each entry of {what} must be a ({fields}) tuple, got {it!r}")
        out.append(tuple(it))
    return out


def check_joint(i: int, j: "JointSpec"):
    """Validate row ``i`` of a chain: a :class:`JointSpec` with a name, a known kind, an
    earlier parent and (for a moving joint) numeric, ordered limits. Returns ``(lower, upper,
    limited)`` for a moving joint, None for a fixed row; ValueError naming the joint."""
    if not isinstance(j, JointSpec):
        raise ValueError(f"joints[{i}] must be a JointSpec, got {type(j).__name__}")
    if not isinstance(j.name, str) or not j.name:
        raise ValueError(f"joints[{i}]: name must be a non-empty string, got {j.name!r}")
    if j.kind not in KINDS:
        raise ValueError(f"joint {j.name!r}: kind must be one of "
                         f"{nearest_first(j.kind, KINDS)} (nearest first), got {j.kind!r}")
    if (isinstance(j.parent, bool) or not isinstance(j.parent, (int, np.integer))
            or not -1 <= int(j.parent) < i):
        raise ValueError(f"joint {j.name!r}: parent index {j.parent!r} must refer to an "
                         f"earlier row (or -1 for the base)")
    if j.kind == FIXED:
        return None
    try:
        lo, hi = float(j.lower), float(j.upper)
    except (TypeError, ValueError):
        raise ValueError(f"joint {j.name!r}: limits must be numbers, got lower="
                         f"{j.lower!r}, upper={j.upper!r}") from None
    if np.isnan(lo) or np.isnan(hi):
        raise ValueError(f"joint {j.name!r}: limits must not be NaN "
                         f"(use -inf/inf for an unlimited joint)")
    if lo > hi:
        raise ValueError(f"joint {j.name!r}: lower limit {lo} is greater than upper "
                         f"limit {hi}")
    if lo == np.inf or hi == -np.inf:
        raise ValueError(f"joint {j.name!r}: limits [{lo}, {hi}] leave no value")
    if not isinstance(j.limited, (bool, np.bool_)):
        raise ValueError(f"joint {j.name!r}: limited must be True or False, got "
                         f"{j.limited!r}")
    return lo, hi, bool(j.limited) and bool(np.isfinite(lo)) and bool(np.isfinite(hi))
