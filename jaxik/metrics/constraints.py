"""What a metric pins down: the declared constraints that success is judged on.

Every metric declares, per task frame, which position coordinates (``x``, ``y``, ``z``) and
which frame axes it constrains (:class:`Constraints`). The declaration is exact in the sense
that matters for a success flag: the metric's zero set, restricted to the declared parts, is
"those parts equal", and the success criterion (:mod:`jaxik.metrics.success`) checks exactly
those parts of the true pose.

* Position: a subset of ``"xyz"``. ``DiCaCo(xy)`` declares ``"xy"``; ``EuDi`` / ``EuDi(norm)``
  (the distance) declare ``"xyz"``: a zero distance is a zero difference in every coordinate.
  The ``"geodesic"`` criterion judges the declared coordinates by the norm of their
  differences (the distance when all three are declared), the ``"thesis"`` criterion (6.1.10)
  each declared coordinate on its own.
* Orientation: ``""`` (nothing), one pointing axis ``"i"``, ``"j"`` or ``"k"`` (the columns of
  ``R``: ``AxInPr(k)`` constrains where the frame's k axis points, not the roll about it), or
  ``"ijk"``, the full rotation. Two axes of a right-handed frame fix the third, so any
  declaration of two or more axes is normalised to ``"ijk"``. Every orientation metric other
  than single-axis ``AxInPr`` declares the full rotation (its zero set is "rotations equal";
  where a metric also vanishes elsewhere, e.g. ``LIN``'s sin-vector at a half turn, the true
  pose error decides, so such a spurious zero is reported as a failure).

A metric's residual is split into *groups* of entries (:meth:`Metric.constraint_groups`), each
declaring what its entries constrain together: one group per coordinate for ``DiCaCo``, one per
axis for ``AxInPr``, one group for every other metric. :class:`~jaxik.metrics.Weighted` drops a
group only when every weight acting on its entries is zero (so ``W = [1, 0, 1]`` on ``DiCaCo``
declares ``"xz"``, while a zero weight on one entry of ``ReRoMa`` keeps the full rotation
declared: the criterion may then be stricter than the task, never looser).

A metric that declares nothing (every group weighted by zero, or a user-defined metric without a
declaration) is judged on the full pose, never on nothing.
"""

from __future__ import annotations

import dataclasses

__all__ = ["Constraints", "FULL_POSE", "POSITION", "ROTATION", "NOTHING"]

_COORDS = "xyz"
_AXES = "ijk"


def _canon(text, alphabet, name):
    if not isinstance(text, str):
        raise ValueError(f"{name} must be a string of letters from {alphabet!r}, got {text!r}")
    bad = set(text) - set(alphabet)
    if bad:
        raise ValueError(f"{name} must contain only letters of {alphabet!r}, got {text!r}")
    return "".join(c for c in alphabet if c in text)


@dataclasses.dataclass(frozen=True)
class Constraints:
    """The parts of one frame's pose that a metric pins down (see the module docstring).

    ``coords``: subset of ``"xyz"`` (normalised to that order); ``axes``: ``""``, ``"i"``,
    ``"j"``, ``"k"`` or ``"ijk"`` (two or more axes are normalised to ``"ijk"``). Hashable,
    compared by value; ``a | b`` is the union."""

    coords: str = ""
    axes: str = ""

    def __post_init__(self):
        coords = _canon(self.coords, _COORDS, "coords")
        axes = _canon(self.axes, _AXES, "axes")
        if len(axes) >= 2:
            axes = _AXES
        object.__setattr__(self, "coords", coords)
        object.__setattr__(self, "axes", axes)

    def __or__(self, other: "Constraints") -> "Constraints":
        if not isinstance(other, Constraints):
            return NotImplemented
        return Constraints(self.coords + other.coords, self.axes + other.axes)

    @property
    def empty(self) -> bool:
        """Nothing declared (the criterion then judges the full pose)."""
        return not self.coords and not self.axes

    @property
    def full_position(self) -> bool:
        return self.coords == _COORDS

    @property
    def full_rotation(self) -> bool:
        return self.axes == _AXES

    @property
    def full(self) -> bool:
        """The whole pose: all three coordinates and the full rotation."""
        return self.full_position and self.full_rotation

    @property
    def pointing_axis(self):
        """The single constrained frame axis (``"i"``, ``"j"``, ``"k"``), else None."""
        return self.axes if len(self.axes) == 1 else None

    def coord_mask(self) -> tuple:
        """``(bool, bool, bool)``: which of x, y, z are declared."""
        return tuple(c in self.coords for c in _COORDS)

    def axis_mask(self) -> tuple:
        """``(bool, bool, bool)``: which of the axes i, j, k are declared."""
        return tuple(a in self.axes for a in _AXES)

    def __repr__(self) -> str:
        return f"Constraints(coords={self.coords!r}, axes={self.axes!r})"


FULL_POSE = Constraints(_COORDS, _AXES)
POSITION = Constraints(_COORDS, "")
ROTATION = Constraints("", _AXES)
NOTHING = Constraints("", "")
