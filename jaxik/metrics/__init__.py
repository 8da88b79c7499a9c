"""Pose metrics of thesis chapter 5 as pure jax functions, selectable by the thesis's keys.

>>> import jaxik.metrics as M
>>> metric = M.get("DiCaCo+AxInPr(ijk)")       # position (5.1) + orientation (5.2.1.1)
>>> e = metric(T_actual, T_target)              # (..., metric.size)
>>> J = M.error_jacobian(metric, chain, q, T_target)   # (..., m, dof), jax.jacfwd through FK
>>> ok = M.thesis_success(T_actual, T_target)   # 6.1.10: 10 mm per coordinate, 1 deg per axis

A metric is a dataclass pytree (static structure hashed by value, weights as array leaves) with
``.key``, ``.size``, ``.constraints`` (what it pins down: position coordinates and frame axes,
:mod:`jaxik.metrics.constraints`), ``.singular(T_actual, T_target)`` and
``__call__(T_actual, T_target) -> (..., m)``. Unweighted metrics have no leaves and can also be
static ``jit`` arguments.
Combine with ``+`` or a ``"+"`` key (:class:`Combined`, eq. 5.2), weight with
:class:`Weighted` (eq. 5.4, ``W`` is a traced array) and stack task frames with
:class:`MultiFrame`. ``names()`` lists every key.

A residual's zero set is the target pose except where a docstring says otherwise (``LIN``'s
sin-vector at a half turn, ``DiNoQu`` for two half turns, single-axis ``AxInPr``, partial
``DiCaCo``); success is always judged by the true pose error of the declared parts (:mod:`.success`:
:func:`thesis_success`, :func:`geodesic_success`, ``metric=`` selects what is checked).
"""

from __future__ import annotations

from .weighted import Weighted
from .base import (Combined, Metric, MultiFrame, OrientationMetric, PositionMetric,
                   check_poses)
from .jacobians import (error_and_jacobian, error_jacobian, pose_jacobian, residual,
                        task_jacobian)
from .orientation_euler import EulerAngleDifference, RelativeEulerAngles
from .orientation_matrix import (AxisInnerProduct, RelativeRotationAngle,
                                 RelativeRotationMatrix, RelativeRotationTrace,
                                 RotationMatrixDifference)
from .orientation_quaternion import (NormalizedQuaternionDifference, QuaternionAngle,
                                     QuaternionDifference, QuaternionInnerProduct,
                                     RelativeQuaternion)
from .orientation_vector import OrientationVectorDifference, RelativeOrientationVector
from .position import CartesianDifference, EuclideanDistance
from .registry import get, names, orientation_names, position_names
from .constraints import FULL_POSE, NOTHING, POSITION, ROTATION, Constraints
from .success import (Criterion, PoseMask, axis_angles, check_tolerances, constraint_mask,
                      geodesic_criterion, geodesic_success, recheck, success_criterion,
                      thesis_criterion, thesis_success, tolerance_floor)

__all__ = [
    # registry
    "names", "get", "position_names", "orientation_names",
    # protocol and composition
    "Metric", "PositionMetric", "OrientationMetric", "Combined", "Weighted", "MultiFrame",
    "pose_metric", "check_poses",
    # position (5.1)
    "CartesianDifference", "EuclideanDistance",
    # orientation (5.2)
    "AxisInnerProduct", "RelativeRotationMatrix", "RelativeRotationTrace",
    "RelativeRotationAngle", "RotationMatrixDifference",
    "NormalizedQuaternionDifference", "RelativeQuaternion", "QuaternionDifference",
    "QuaternionInnerProduct", "QuaternionAngle",
    "OrientationVectorDifference", "RelativeOrientationVector",
    "EulerAngleDifference", "RelativeEulerAngles",
    # declared constraints and success (6.1.10)
    "Constraints", "FULL_POSE", "POSITION", "ROTATION", "NOTHING", "PoseMask",
    "constraint_mask", "Criterion", "success_criterion", "thesis_criterion", "thesis_success",
    "geodesic_criterion", "geodesic_success", "axis_angles", "recheck", "check_tolerances",
    "tolerance_floor",
    # Jacobians (3.59-3.61)
    "residual", "error_jacobian", "error_and_jacobian", "task_jacobian", "pose_jacobian",
]


def pose_metric(position="DiCaCo", orientation="AxInPr(ijk)", W=None) -> Metric:
    """A pose metric ``W [e_P; e_O]`` (eq. 5.2 and 5.4) from a position part and an orientation
    part (keys or metric objects; either may be ``None``). ``W`` (``m x p`` matrix, or a
    length-``p`` diagonal) gives a :class:`Weighted` metric."""
    parts = [get(p) for p in (position, orientation) if p is not None]
    if not parts:
        raise ValueError("pose_metric needs a position or an orientation part (both are None)")
    for name, p, cls in (("position", position, PositionMetric),
                         ("orientation", orientation, OrientationMetric)):
        if p is not None:
            m = get(p)
            ok = isinstance(m, cls) or (isinstance(m, Combined)
                                        and all(isinstance(x, cls) for x in m.parts))
            if not ok:
                raise ValueError(f"{name} must be a {name} metric, got {m.key!r}")
    metric = parts[0] if len(parts) == 1 else parts[0] + parts[1]
    return metric if W is None else Weighted(metric, W)
