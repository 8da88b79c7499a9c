"""The success criterion of jaxik: judged on the true pose, on exactly what the task constrains.

This is the one implementation used by the solvers (through ``jaxik.solvers.residual``), by the
metrics API and by the benchmarks' re-checks. It gathers four modules of one concern each:

* :mod:`jaxik.metrics.masks`: which parts of the pose are checked (:class:`PoseMask`,
  :func:`constraint_mask` from what a metric declares, :func:`full_mask`);
* :mod:`jaxik.metrics.criteria`: the true pose error (:func:`pose_errors`,
  :func:`axis_angles`) and the criteria on it (:func:`evaluate`, the traced core;
  :func:`success_criterion`, :func:`thesis_criterion` (thesis 6.1.10) and
  :func:`geodesic_criterion`, validating their inputs);
* :mod:`jaxik.metrics.rechecks`: :func:`recheck`, forward kinematics of returned
  configurations judged again;
* :mod:`jaxik.metrics.tolerances`: what a dtype can verify (:func:`error_margin`, subtracted
  from the tolerances, :func:`tolerance_floor` and :func:`check_tolerances`).

A metric that declares nothing, and ``metric=None``, mean the full pose; a
:class:`~jaxik.metrics.MultiFrame` metric is judged frame by frame (all must pass). Angles are
``atan2(|sin|, cos)``, comparisons inclusive, a non-finite actual pose unsuccessful.
"""

from __future__ import annotations

from .criteria import (CRITERIA, Criterion, axis_angles, evaluate, geodesic_criterion,
                       margined_tolerances,
                       geodesic_success, pose_errors, success_criterion, thesis_criterion,
                       thesis_success)
from .masks import PoseMask, constraint_mask, full_mask
from .rechecks import recheck
from .tolerances import (DISCREPANCY, FLOOR_FACTOR, check_tolerances, error_margin,
                         tolerance_floor)

__all__ = ["Criterion", "PoseMask", "CRITERIA", "constraint_mask", "full_mask", "evaluate",
           "pose_errors", "axis_angles", "success_criterion", "thesis_criterion",
           "thesis_success", "geodesic_criterion", "geodesic_success", "recheck",
           "check_tolerances", "tolerance_floor", "error_margin", "DISCREPANCY",
           "FLOOR_FACTOR", "margined_tolerances"]
