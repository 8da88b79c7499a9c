"""Closed-form kinematics: the PR2 arm's analytic inverse kinematics with the shoulder-pan angle
as redundant parameter, its permission set and the optimal redundancy resolution (thesis
chapter 4).

* :mod:`~jaxik.analytic.pr2`: closed-form IK (4.2.2), branch selection, permission set
  (4.2.3), feasible step interval and redundancy Jacobian (4.5, A.3-A.6);
* :mod:`~jaxik.analytic.orr`: optimal redundancy resolution in fixed-base and free-base modes
  (4.1, 4.2.4, 4.2.5).
"""

from . import pr2
from .pr2 import IntervalSet, feasible_step, ik, midrange_branch, nearest_branch, permission_set
from .pr2 import redundancy_jacobian

__all__ = ["pr2", "ik", "permission_set", "IntervalSet", "feasible_step", "redundancy_jacobian",
           "nearest_branch", "midrange_branch"]
