"""Numerical IK solvers: update rules, convergence control, redundancy resolution and joint
limit handling of thesis chapters 2-3, run by one batched, jittable driver.

Public API: :func:`solve`, :func:`solve_batch`, :class:`SolverConfig`, :func:`parse_config`,
:class:`IKResult`, :class:`Status` and the redundancy objectives.
"""

from .api import default_q0, solve
from .batch import solve_batch
from .config import SolverConfig, make_config, parse_config
from .driver import IKResult, Status
from .redundancy import (EllipsoidObstacles, JointMidrange, Manipulability, SecondaryTask,
                         ZghalCost)

__all__ = [
    "solve",
    "solve_batch",
    "default_q0",
    "SolverConfig",
    "parse_config",
    "make_config",
    "IKResult",
    "Status",
    "JointMidrange",
    "ZghalCost",
    "Manipulability",
    "EllipsoidObstacles",
    "SecondaryTask",
]
