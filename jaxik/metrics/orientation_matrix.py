"""Orientation residuals based on rotation matrices (thesis 5.2.1).

``R = [s, n, a]`` (eq. 5.6): the columns are the frame axes i, j, k expressed in the world.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import rotations as rot
from .constraints import Constraints
from .base import OrientationMetric, register_metric

__all__ = ["AxisInnerProduct", "RelativeRotationMatrix", "RelativeRotationTrace",
           "RelativeRotationAngle", "RotationMatrixDifference", "AXIS_SELECTIONS"]

#: axis selections accepted by ``AxInPr(...)``; single axes are partial (pointing) tasks
AXIS_SELECTIONS = ("ijk", "ij", "jk", "ik", "i", "j", "k")
_IDX = {"i": 0, "j": 1, "k": 2}


def _frob(x):
    """Frobenius norm over the last two axes with a finite (zero) gradient at 0."""
    n2 = rot.fsum(rot.fsum(x * x, -1), -1)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


@dataclasses.dataclass(frozen=True, repr=False)
class AxisInnerProduct(OrientationMetric):
    """``AxInPr(axes)``: axis inner product, 5.2.1.1, ``e_k = a_k . d_k - 1`` for the selected
    frame axes (columns of R; offset -1 as in the thesis). Size ``len(axes)``.

    Zero iff the selected axes coincide; two axes of a right-handed frame fix the third, so
    every two- and three-axis selection is zero iff the orientations are equal. A single axis
    (``"i"``, ``"j"``, ``"k"``) is a partial, pointing task. Note ``e_k <= 0`` with a maximum at
    the target, so the Jacobian rows vanish there (the residual is quadratic in the angle)."""

    axes: str = "ijk"

    def __post_init__(self):
        if self.axes not in AXIS_SELECTIONS:
            raise ValueError(f"axes must be one of {list(AXIS_SELECTIONS)}, got {self.axes!r}")

    @property
    def key(self) -> str:
        return f"AxInPr({self.axes})"

    @property
    def size(self) -> int:
        return len(self.axes)

    def _groups(self) -> tuple:
        # one group per axis (the union of two axes is the full rotation)
        return tuple((i, i + 1, Constraints("", a)) for i, a in enumerate(self.axes))

    def _rot(self, Ra, Rt):
        dots = rot.fsum(Ra * Rt, axis=-2)  # column-wise inner products, (..., 3)
        return jnp.stack([dots[..., _IDX[c]] for c in self.axes], -1) - 1.0


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeRotationMatrix(OrientationMetric):
    """``ReRoMa``: relative rotation matrix, 5.2.1.2, ``R_a R_d^T - I`` flattened row-major
    (size 9); ``ReRoMa(norm)`` (``norm=True``): its Frobenius norm (size 1, gradient guarded
    to 0 at the target). Zero iff the orientations are equal."""

    norm: bool = False

    @property
    def key(self) -> str:
        return "ReRoMa(norm)" if self.norm else "ReRoMa"

    @property
    def size(self) -> int:
        return 1 if self.norm else 9

    def _rot(self, Ra, Rt):
        E = rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2)) - jnp.eye(3, dtype=Ra.dtype)
        if self.norm:
            return _frob(E)[..., None]
        return E.reshape(E.shape[:-2] + (9,))


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeRotationTrace(OrientationMetric):
    """``ReRoMaTr``: relative rotation matrix trace, 5.2.1.3, ``tr(R_a R_d^T) - 3``
    (``= 2 (cos phi - 1)``, size 1). Zero iff the orientations are equal; its gradient vanishes
    at the target and at the half turn."""

    @property
    def key(self) -> str:
        return "ReRoMaTr"

    @property
    def size(self) -> int:
        return 1

    def _rot(self, Ra, Rt):
        return (rot.fsum(rot.fsum(Ra * Rt, -1), -1) - 3.0)[..., None]


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeRotationAngle(OrientationMetric):
    """``ReRoAn``: relative rotation angle, 5.2.1.4, the angle ``phi_e`` in ``[0, pi]`` of
    ``R_a R_d^T`` (size 1), computed robustly as ``atan2(|vee(R_e - R_e^T)|, tr R_e - 1)``.
    Zero iff the orientations are equal; the gradient is guarded to 0 at the target (the
    angle has a cone-shaped minimum there)."""

    @property
    def key(self) -> str:
        return "ReRoAn"

    @property
    def size(self) -> int:
        return 1

    def _rot(self, Ra, Rt):
        return rot.rotation_angle(rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2)))[..., None]


@dataclasses.dataclass(frozen=True, repr=False)
class RotationMatrixDifference(OrientationMetric):
    """``DiRoMa``: algebraic difference of rotation matrices, 5.2.1.5, ``R_a - R_d`` flattened
    row-major (size 9); ``DiRoMa(norm)``: the Frobenius norm ``||R_a - R_d||_F`` (size 1). The
    thesis prints the norm as a sum of squares without the square root; the Frobenius norm
    (with root) is used here, and equals ``2 sqrt(2) sin(phi_e / 2)`` (left/right invariant)."""

    norm: bool = False

    @property
    def key(self) -> str:
        return "DiRoMa(norm)" if self.norm else "DiRoMa"

    @property
    def size(self) -> int:
        return 1 if self.norm else 9

    def _rot(self, Ra, Rt):
        D = Ra - Rt
        if self.norm:
            return _frob(D)[..., None]
        return D.reshape(D.shape[:-2] + (9,))


for _cls in (AxisInnerProduct, RelativeRotationMatrix, RelativeRotationTrace,
             RelativeRotationAngle, RotationMatrixDifference):
    register_metric(_cls)
