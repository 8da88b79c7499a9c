"""Numerical IK solvers: update rules, convergence control, redundancy resolution and joint
limit handling of thesis chapters 2-3, run lane by lane by one jittable driver.

The entry points that run them over batches of targets (:func:`jaxik.solve`,
:func:`jaxik.solve_batch`) live one floor up, in :mod:`jaxik.multistart`. Here:
:class:`SolverConfig`, :func:`parse_config`, :class:`IKResult`, :class:`Status`, the lane
functions of :mod:`~jaxik.solvers.driver` and the redundancy objectives.
"""

from .config import SolverConfig, make_config, parse_config
from .inputs import default_q0
from .redundancy import (EllipsoidObstacles, JointMidrange, Manipulability, SecondaryTask,
                         ZghalCost)
from .result import IKResult, Status

__all__ = [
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
