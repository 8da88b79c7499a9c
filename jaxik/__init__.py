"""jaxik: batched inverse kinematics for serial and tree-structured manipulators in JAX."""

from . import (analytic, cache, collision, control, distributed, kdtree, metrics, multistart,
               reach, rotations, stream)
from .chain import Chain, JointSpec
from .robots import load_robot, robot_info, robot_names
from .multistart import (DEFAULT_SEEDS, RECOMMENDED_CONFIG, RECOMMENDED_SEEDS, multistart_solve,
                         solve_batch)
from .dispatch import solve
from .cache import enable_compilation_cache
from .solvers.lm import DEFAULT_CONFIG
from .solvers import IKResult, SolverConfig, Status
from .solvers.implicit import solution_jacobian
from .control import ControlConfig, Trajectory, generate, track
from .distributed import solve_batch_on_devices, solve_sharded
from .stream import solve_stream
from .com import center_of_mass, com_jacobian
from .kinematics import (
    ee_poses,
    fk,
    fk_and_jacobian,
    jacobian,
    jacobian_autodiff,
    link_poses,
    task_points,
)

__version__ = "0.1.0"

__all__ = [
    "analytic",
    "cache",
    "collision",
    "enable_compilation_cache",
    "control",
    "track",
    "generate",
    "Trajectory",
    "ControlConfig",
    "solution_jacobian",
    "distributed",
    "stream",
    "reach",
    "solve_sharded",
    "solve_batch_on_devices",
    "solve_stream",
    "kdtree",
    "metrics",
    "rotations",
    "multistart",
    "multistart_solve",
    "DEFAULT_CONFIG",
    "DEFAULT_SEEDS",
    "RECOMMENDED_CONFIG",
    "RECOMMENDED_SEEDS",
    "Chain",
    "JointSpec",
    "load_robot",
    "solve",
    "solve_batch",
    "SolverConfig",
    "IKResult",
    "Status",
    "robot_names",
    "robot_info",
    "fk",
    "ee_poses",
    "link_poses",
    "task_points",
    "jacobian",
    "fk_and_jacobian",
    "jacobian_autodiff",
    "center_of_mass",
    "com_jacobian",
]
