"""Orientation residuals based on unit quaternions (thesis 5.2.2).

Quaternions are scalar first, ``Q = (eta, eps)``, extracted from the rotation matrices by
Shepperd's method in the sign-canonical form ``eta >= 0``
(:func:`jaxik.rotations.quat_from_matrix`), so every metric here is a function of the
orientations, not of an arbitrary quaternion sign.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import rotations as rot
from .base import OrientationMetric, guard_tol, register_metric

__all__ = ["NormalizedQuaternionDifference", "RelativeQuaternion", "QuaternionDifference",
           "QuaternionInnerProduct", "QuaternionAngle"]


def _safe_norm(v):
    n2 = rot.fsum(v * v, -1)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def _quats(Ra, Rt):
    return rot.quat_from_matrix(Ra), rot.quat_from_matrix(Rt)


@dataclasses.dataclass(frozen=True, repr=False)
class NormalizedQuaternionDifference(OrientationMetric):
    """``DiNoQu``: difference of normalized quaternions in the singularity-free form of
    eq. 5.8, ``e = eta_d eps_a - eta_a eps_d`` (size 3; eq. 5.7's ``qbar_a - qbar_d`` multiplied
    by ``eta_a eta_d``).

    Zero iff ``Q_a = +-Q_d`` (orientations equal) **or** both ``eta_a = eta_d = 0``: any two
    half turns (relative to the world frame) give ``e = 0`` although they may differ. That
    spurious zero set is flagged by ``singular`` (both ``|eta| < sqrt(eps)``). ``e`` also flips
    sign when an orientation crosses a half turn (the canonical sign of ``eta``)."""

    @property
    def key(self) -> str:
        return "DiNoQu"

    @property
    def size(self) -> int:
        return 3

    def _rot(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        return qd[..., :1] * qa[..., 1:] - qa[..., :1] * qd[..., 1:]

    def _rot_singular(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        tol = guard_tol(qa)
        return (jnp.abs(qa[..., 0]) < tol) & (jnp.abs(qd[..., 0]) < tol)


@dataclasses.dataclass(frozen=True, repr=False)
class RelativeQuaternion(OrientationMetric):
    """``ReUnQu``: relative unit quaternion, eq. 5.9, ``Q_a Q_d^{-1} - (1, 0, 0, 0)`` (size 4).
    The relative quaternion is taken in its canonical sign (real part ``>= 0``), without which
    ``Q_a = -Q_d`` (the same orientation) would give a non-zero error; with it the residual is
    zero iff the orientations are equal. (The thesis's scalar variant, "real part equal to
    one", is ``InPrUnQu``.)"""

    @property
    def key(self) -> str:
        return "ReUnQu"

    @property
    def size(self) -> int:
        return 4

    def _rot(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        qe = rot.canonical_quat(rot.quat_multiply(qa, rot.quat_conjugate(qd)))
        return qe - jnp.asarray([1.0, 0.0, 0.0, 0.0], qe.dtype)


@dataclasses.dataclass(frozen=True, repr=False)
class QuaternionDifference(OrientationMetric):
    """``DiUnQu``: algebraic difference of unit quaternions, 5.2.2.3, in the sign-invariant
    form: ``Q_a - s Q_d`` with ``s = +-1`` the sign of ``Q_a . Q_d`` (size 4), i.e. the
    difference to the nearer of ``+-Q_d``; ``DiUnQu(norm)``:
    ``min(||Q_a - Q_d||, ||Q_a + Q_d||)`` (size 1). Zero iff the orientations are equal."""

    norm: bool = False

    @property
    def key(self) -> str:
        return "DiUnQu(norm)" if self.norm else "DiUnQu"

    @property
    def size(self) -> int:
        return 1 if self.norm else 4

    def _rot(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        dot = rot.fsum(qa * qd, -1)
        s = jnp.where(dot < 0, -1.0, 1.0).astype(qa.dtype)
        d = qa - s[..., None] * qd
        if self.norm:
            return _safe_norm(d)[..., None]
        return d


@dataclasses.dataclass(frozen=True, repr=False)
class QuaternionInnerProduct(OrientationMetric):
    """``InPrUnQu``: inner product of unit quaternions (cosine dissimilarity), 5.2.2.4,
    ``1 - |Q_a . Q_d|`` (size 1, ``= 1 - cos(phi_e / 2)``). Zero iff the orientations are
    equal; its gradient vanishes at the target."""

    @property
    def key(self) -> str:
        return "InPrUnQu"

    @property
    def size(self) -> int:
        return 1

    def _rot(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        return (1.0 - jnp.abs(rot.fsum(qa * qd, -1)))[..., None]


@dataclasses.dataclass(frozen=True, repr=False)
class QuaternionAngle(OrientationMetric):
    """``AnUnQu``: angle of unit quaternions, 5.2.2.5, ``arccos(|Q_a . Q_d|)`` (size 1,
    ``= phi_e / 2``), evaluated as ``atan2(|vec(Q_a Q_d^*)|, |Q_a . Q_d|)``, which equals the
    ``arccos`` for unit quaternions but has no infinite derivative at the target (guarded to
    0 there). Zero iff the orientations are equal."""

    @property
    def key(self) -> str:
        return "AnUnQu"

    @property
    def size(self) -> int:
        return 1

    def _rot(self, Ra, Rt):
        qa, qd = _quats(Ra, Rt)
        qe = rot.quat_multiply(qa, rot.quat_conjugate(qd))
        return jnp.arctan2(_safe_norm(qe[..., 1:]), jnp.abs(qe[..., 0]))[..., None]


for _cls in (NormalizedQuaternionDifference, RelativeQuaternion, QuaternionDifference,
             QuaternionInnerProduct, QuaternionAngle):
    register_metric(_cls)
