"""Metric lookup by the thesis's keys (6.1.6, Table 6.12): ``names()`` and ``get(key)``.

A key is a base key (``"DiCaCo"``, ``"AxInPr(ijk)"``, ``"ReOrVe(CGR)"``, ...) or several base
keys joined by ``+`` (``"DiCaCo+AxInPr(ijk)"``), which gives a :class:`Combined` metric with the
parts' residuals concatenated in the order written. Lookup ignores whitespace and, failing an
exact match, letter case (except in Euler sequences, which are intrinsic and upper case).
"""

from __future__ import annotations

import difflib
from typing import Dict

from .. import rotations as rot
from .base import Combined, Metric, OrientationMetric
from .orientation_euler import EulerAngleDifference, RelativeEulerAngles
from .orientation_matrix import (AXIS_SELECTIONS, AxisInnerProduct, RelativeRotationAngle,
                                 RelativeRotationMatrix, RelativeRotationTrace,
                                 RotationMatrixDifference)
from .orientation_quaternion import (NormalizedQuaternionDifference, QuaternionAngle,
                                     QuaternionDifference, QuaternionInnerProduct,
                                     RelativeQuaternion)
from .orientation_vector import OrientationVectorDifference, RelativeOrientationVector
from .position import COORD_SELECTIONS, CartesianDifference, EuclideanDistance

__all__ = ["names", "get", "position_names", "orientation_names"]


def _build() -> Dict[str, Metric]:
    table: Dict[str, Metric] = {}
    table["DiCaCo"] = CartesianDifference()
    for c in COORD_SELECTIONS:
        table[f"DiCaCo({c})"] = CartesianDifference(c)
    table["EuDi"] = EuclideanDistance()
    table["EuDi(norm)"] = EuclideanDistance(squared=False)
    for a in AXIS_SELECTIONS:
        table[f"AxInPr({a})"] = AxisInnerProduct(a)
    table["ReRoMa"] = RelativeRotationMatrix()
    table["ReRoMa(norm)"] = RelativeRotationMatrix(norm=True)
    table["ReRoMaTr"] = RelativeRotationTrace()
    table["ReRoAn"] = RelativeRotationAngle()
    table["DiRoMa"] = RotationMatrixDifference()
    table["DiRoMa(norm)"] = RotationMatrixDifference(norm=True)
    table["DiNoQu"] = NormalizedQuaternionDifference()
    table["ReUnQu"] = RelativeQuaternion()
    table["DiUnQu"] = QuaternionDifference()
    table["DiUnQu(norm)"] = QuaternionDifference(norm=True)
    table["InPrUnQu"] = QuaternionInnerProduct()
    table["AnUnQu"] = QuaternionAngle()
    for p in rot.PARAMETRIZATIONS:
        table[f"DiOrVe({p})"] = OrientationVectorDifference(p)
        table[f"ReOrVe({p})"] = RelativeOrientationVector(p)
    for s in rot.EULER_SEQUENCES:
        table[f"DiEuAn({s})"] = EulerAngleDifference(s)
        table[f"ReEuAn({s})"] = RelativeEulerAngles(s)
    return table


_TABLE = _build()
_LOWER = {k.lower(): k for k in _TABLE}


def names(include_combined: bool = False) -> list:
    """Every base key, in a stable order (position keys first). With
    ``include_combined=True`` also ``"DiCaCo+<o>"`` for every orientation key ``<o>`` (the
    pose metrics of thesis Test 5); any ``+``-joined list of base keys is accepted by
    :func:`get`."""
    out = list(_TABLE)
    if include_combined:
        out += [f"DiCaCo+{k}" for k in orientation_names()]
    return out


def position_names() -> list:
    return [k for k, m in _TABLE.items() if not isinstance(m, OrientationMetric)]


def orientation_names() -> list:
    return [k for k, m in _TABLE.items() if isinstance(m, OrientationMetric)]


def _lookup(part: str) -> Metric:
    if part in _TABLE:
        return _TABLE[part]
    low = part.lower()
    if low in _LOWER and not low.startswith(("dieuan(", "reeuan(")):
        return _TABLE[_LOWER[low]]
    if low.startswith(("dieuan(", "reeuan(")) and low in _LOWER:
        raise ValueError(f"unknown metric key {part!r}: Euler-angle metric sequences are "
                         f"intrinsic and upper case, e.g. {_LOWER[low]!r}")
    close = difflib.get_close_matches(part, list(_TABLE), n=3, cutoff=0.6)
    hint = f" Did you mean {close}?" if close else ""
    raise ValueError(f"unknown metric key {part!r}.{hint} Known keys (combine with '+'): "
                     f"{names()}")


def get(key) -> Metric:
    """The metric for a thesis key (``"DiCaCo"``, ``"AxInPr(ijk)"``, ``"ReOrVe(CGR)"``,
    ``"DiCaCo+AxInPr(ijk)"``, ...); a :class:`Metric` object is returned unchanged.

    Raises ``ValueError`` for an unknown key, listing the known ones."""
    if isinstance(key, Metric):
        return key
    if not isinstance(key, str):
        raise ValueError(f"key must be a metric key string or a jaxik metric, got "
                         f"{type(key).__name__}")
    text = "".join(key.split())
    if not text:
        raise ValueError(f"key must not be empty; known keys: {names()}")
    parts = text.split("+")
    if any(not p for p in parts):
        raise ValueError(f"key {key!r} has an empty part between '+' signs")
    metrics = tuple(_lookup(p) for p in parts)
    return metrics[0] if len(metrics) == 1 else Combined(metrics)
