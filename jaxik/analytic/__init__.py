"""Closed-form kinematics: the PR2 arm's analytic inverse kinematics with the shoulder-pan angle
as redundant parameter, its permission set and the optimal redundancy resolution (thesis
chapter 4). :mod:`jaxik.analytic.pr2` holds the whole API; the parts live in

* :mod:`~jaxik.analytic.closed_form`: closed-form IK (4.2.2) and branch selection;
* :mod:`~jaxik.analytic.permission`: permission set (4.2.3) and feasible step interval;
* :mod:`~jaxik.analytic.jacobian`: redundancy Jacobian (4.5, A.3-A.6);
* :mod:`~jaxik.analytic.resolution` / :mod:`~jaxik.analytic.free_base` /
  :mod:`~jaxik.analytic.result`: optimal redundancy resolution, fixed and free base (4.1,
  4.2.4, 4.2.5).
"""

from . import pr2
from .pr2 import (FreeBase, IntervalSet, ORRResult, ORRStatus, feasible_step, ik,
                  midrange_branch, nearest_branch, orr, permission_set, redundancy_jacobian)

__all__ = ["pr2", "ik", "permission_set", "IntervalSet", "feasible_step", "redundancy_jacobian",
           "nearest_branch", "midrange_branch", "orr", "ORRResult", "ORRStatus", "FreeBase"]
