"""The PR2 arm's analytic kinematics in one namespace (thesis chapter 4):

* closed-form IK with the shoulder pan ``phi = theta0`` as redundant parameter, all eight
  branches with validity (:func:`ik`, 4.2.2), branch selection (:func:`nearest_branch`,
  :func:`midrange_branch`), the wrist FK (4.28-4.30);
* the permission set of ``phi`` (:func:`permission_set`, 4.2.3) and the feasible step interval
  (:func:`feasible_step`, 4.64-4.66);
* the redundancy Jacobian (:func:`redundancy_jacobian`, 4.5, A.3-A.6);
* optimal redundancy resolution in fixed-base and free-base modes (:func:`orr`, 4.1, 4.2.4,
  4.2.5).

Example::

    import jaxik
    from jaxik.analytic import pr2
    q, valid = pr2.ik(T_wrist, phi=-0.5)          # (8, 7), (8,)
    res = pr2.orr(T_wrist, -1.04, chain=jaxik.load_robot("pr2_right_arm_magiks"))
"""

from .closed_form import (BRANCH_SIGNS, LIMIT_TOL, N_BRANCHES, ArmParams, arm_params,
                          check_chain, fk_wrist, ik, ik_branch, midrange_branch,
                          midrange_weights, nearest_branch, wrist_position, wrist_target)
from .free_base import FreeBase, free_base_joints, free_base_start
from .jacobian import constraint_residuals, redundancy_jacobian
from .resolution import midrange_objective, orr
from .permission import IntervalSet, feasible_step, permission_set, step_interval
from .result import ORRHistory, ORRResult, ORRStatus

__all__ = ["ik", "ik_branch", "fk_wrist", "wrist_position", "wrist_target", "nearest_branch",
           "midrange_branch", "midrange_weights", "permission_set", "IntervalSet",
           "feasible_step", "step_interval", "redundancy_jacobian", "constraint_residuals",
           "orr", "ORRResult", "ORRHistory", "ORRStatus", "FreeBase", "free_base_start",
           "free_base_joints", "midrange_objective", "arm_params", "ArmParams", "check_chain",
           "N_BRANCHES", "BRANCH_SIGNS", "LIMIT_TOL"]
