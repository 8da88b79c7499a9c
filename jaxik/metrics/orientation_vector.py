"""Orientation residuals based on vectorial parametrizations (thesis 5.2.3).

An orientation vector is ``p = p(phi) u`` (eq. 5.11) for a generating function ``p(phi)`` of
:data:`jaxik.rotations.PARAMETRIZATIONS` (``IDTY``, ``LIN``, ``RER``, ``CGR``, ``WM``, ``BaTr``,
``EXP``; see :func:`jaxik.rotations.vector_from_matrix`). The thesis builds two metrics from
each (end of 5.2.3.4):

* ``DiOrVe(p)``, differential: ``p(R_a) - p(R_d)``;
* ``ReOrVe(p)``, relative: ``p(R_a R_d^T)``.

Zero sets. For an injective generating function on ``[0, pi]`` (all but ``LIN``) both are zero
iff the orientations are equal. ``LIN`` (``sin phi``) is not injective: ``ReOrVe(LIN)``
(``= vee(R_a R_d^T)``, the sin-vector) also vanishes at a relative half turn and
``DiOrVe(LIN)`` vanishes for pairs ``phi_a = pi - phi_d`` about the same axis. Genuine
singularities: ``CGR`` is infinite at a half turn (clamped, see below). Branch cut: every
``p`` except ``LIN`` flips between ``+-p(pi) u`` at a half turn, so ``DiOrVe`` jumps when
``R_a`` or ``R_d`` crosses a half turn relative to the world frame (the zero set is still
exact).

``singular`` flags (guard band ``tol = sqrt(eps)`` of the dtype):

* ``CGR``: ``eta < tol`` (``eta = cos(phi/2)``, i.e. within ``~2 tol`` rad of a half turn) for the
  relative rotation (``ReOrVe``) or for either orientation (``DiOrVe``);
* ``ReOrVe(LIN)``: relative ``eta < tol`` (the spurious zero at the half turn);
* ``DiOrVe(LIN)``: either orientation with ``|cos phi| < tol`` (``dp/dphi = 0``, the Jacobian
  loses rank) or ``eta < tol`` (``p ~ 0`` at a half turn).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import rotations as rot
from .base import OrientationMetric, guard_tol, register_metric

__all__ = ["OrientationVectorDifference", "RelativeOrientationVector"]


def _eta(R):
    return rot.quat_from_matrix(R)[..., 0]


def _cos_phi(R):
    return 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)


def _validate(obj):
    object.__setattr__(obj, "param", rot.parametrization_name(obj.param))


@dataclasses.dataclass(frozen=True, repr=False)
class OrientationVectorDifference(OrientationMetric):
    """``DiOrVe(param)``: difference of orientation vectors, 5.2.3,
    ``p(R_a) - p(R_d)`` (size 3). See the module docstring for zero sets and flags."""

    param: str = "IDTY"

    def __post_init__(self):
        _validate(self)

    @property
    def key(self) -> str:
        return f"DiOrVe({self.param})"

    @property
    def size(self) -> int:
        return 3

    def _rot(self, Ra, Rt):
        return rot.vector_from_matrix(Ra, self.param) - rot.vector_from_matrix(Rt, self.param)

    def _rot_singular(self, Ra, Rt):
        tol = guard_tol(Ra)
        if self.param == "CGR":
            return (_eta(Ra) < tol) | (_eta(Rt) < tol)
        if self.param == "LIN":
            def one(R):
                return (jnp.abs(_cos_phi(R)) < tol) | (_eta(R) < tol)
            return one(Ra) | one(Rt)
        return jnp.zeros(Ra.shape[:-2], bool)


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeOrientationVector(OrientationMetric):
    """``ReOrVe(param)``: relative orientation vector, 5.2.3, ``p(R_a R_d^T)`` (size 3). For
    ``IDTY`` this is the rotation vector (log) of the relative rotation. See the module
    docstring for zero sets and flags."""

    param: str = "IDTY"

    def __post_init__(self):
        _validate(self)

    @property
    def key(self) -> str:
        return f"ReOrVe({self.param})"

    @property
    def size(self) -> int:
        return 3

    def _rot(self, Ra, Rt):
        return rot.vector_from_matrix(rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2)), self.param)

    def _rot_singular(self, Ra, Rt):
        if self.param in ("CGR", "LIN"):
            return _eta(rot.matmul(Ra, jnp.swapaxes(Rt, -1, -2))) < guard_tol(Ra)
        return jnp.zeros(Ra.shape[:-2], bool)


for _cls in (OrientationVectorDifference, RelativeOrientationVector):
    register_metric(_cls)
