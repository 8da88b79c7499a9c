"""Orientation residuals based on Euler angles (thesis 5.2.4).

Angles for an intrinsic axis sequence (``"ZYX"``: ``R = R_z(a) R_y(b) R_x(c)``; all 12
sequences of :data:`jaxik.rotations.EULER_SEQUENCES`), extracted by
:func:`jaxik.rotations.euler_from_matrix`.

Genuinely singular at gimbal lock (middle angle ``+-pi/2`` for Tait-Bryan sequences, ``0`` or
``pi`` for proper Euler sequences such as ``ZYZ``): the first and last axes align, the angles
are not unique, and the analytic Jacobian loses rank (thesis 5.2.4). Within the guard band
(``|cos b|`` resp. ``|sin b|`` below ``sqrt(eps)``) the last angle is set to 0: values and
gradients stay finite but jump, and ``singular`` flags the pair. Note that for proper Euler
sequences the identity itself is a gimbal lock, so ``ReEuAn(ZYZ)`` is singular at its own
target; prefer Tait-Bryan sequences.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import rotations as rot
from .base import OrientationMetric, register_metric

__all__ = ["EulerAngleDifference", "RelativeEulerAngles"]


def _validate(seq):
    if not isinstance(seq, str) or seq not in rot.EULER_SEQUENCES:
        raise ValueError(f"seq must be an intrinsic (upper-case) axis sequence, one of "
                         f"{list(rot.EULER_SEQUENCES)}, got {seq!r}")


def _wrap(x):
    """Angle difference wrapped to ``(-pi, pi]`` (smooth away from the wrap point)."""
    return jnp.arctan2(jnp.sin(x), jnp.cos(x))


@dataclasses.dataclass(frozen=True, repr=False)
class EulerAngleDifference(OrientationMetric):
    """``DiEuAn(seq)``: difference of Euler angles, 5.2.4, wrapped to ``(-pi, pi]`` (size 3).
    Zero iff the orientations are equal (outside the gimbal-lock band). Flagged where either
    orientation is at gimbal lock."""

    seq: str = "ZYX"

    def __post_init__(self):
        _validate(self.seq)

    @property
    def key(self) -> str:
        return f"DiEuAn({self.seq})"

    @property
    def size(self) -> int:
        return 3

    def _rot(self, Ra, Rt):
        return _wrap(rot.euler_from_matrix(Ra, self.seq) - rot.euler_from_matrix(Rt, self.seq))

    def _rot_singular(self, Ra, Rt):
        return rot.euler_singular(Ra, self.seq) | rot.euler_singular(Rt, self.seq)


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeEulerAngles(OrientationMetric):
    """``ReEuAn(seq)``: Euler angles of the relative rotation ``R_a R_d^T``, 5.2.4 (size 3).
    Zero iff the orientations are equal. Flagged where the relative rotation is at gimbal
    lock (always at the target for proper Euler sequences)."""

    seq: str = "ZYX"

    def __post_init__(self):
        _validate(self.seq)

    @property
    def key(self) -> str:
        return f"ReEuAn({self.seq})"

    @property
    def size(self) -> int:
        return 3

    def _rot(self, Ra, Rt):
        return rot.euler_from_matrix(rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2)), self.seq)

    def _rot_singular(self, Ra, Rt):
        return rot.euler_singular(rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2)), self.seq)


for _cls in (EulerAngleDifference, RelativeEulerAngles):
    register_metric(_cls)
