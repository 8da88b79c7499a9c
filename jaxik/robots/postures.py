"""Named PR2 arm postures of the thesis's experiments (sections 6.3 and 6.4), in the bundled
models' joint convention.

The thesis prints the postures in the ROS sign convention of the PR2 (elbow and wrist flex
negative), which violates the ranges of its own Table 4.1. The configuration with the same
forward kinematics in the Table 4.1 convention of the bundled ``pr2_left_arm`` /
``pr2_right_arm`` models is ``q' = (q0, q1, q2 + pi, -q3, q4, -q5, q6 + pi)`` (the two roll
joints wrapped into ``(-pi, pi]`` where they are continuous, and into the model's range for the
upper-arm roll). For the left arm (the arm of the experiments):

* ``writing`` (6.4: rad ``[0.401, 2.446, 0.710, -1.308, 1.1536, -0.449, -2.469]``, the start of
  the S-figure in 6.3): wrist centre at ``(0.622, 0.044, -0.220)`` m from the shoulder-pan
  centre, quaternion ``(0.567, 0.008, 0.620, -0.541)``;
* ``praying`` (6.4: rad ``[0.000, 1.591, 0.001, -0.249, -0.003, -0.335, -0.002]``): wrist centre at
  ``(0.812, 0.000, 0.065)``, quaternion ``(0.876, -0.001, 0.482, -0.001)``.

The right arm is the mirror image in the base's x-z plane: pan, upper-arm roll, forearm roll and
wrist roll change sign (the FK of the mirrored configuration is the mirrored pose, tested).
"""

from __future__ import annotations

import numpy as np

__all__ = ["posture", "posture_names", "ROS_POSTURES", "ros_to_model"]

#: the thesis's printed values (rad, ROS sign convention, left arm)
ROS_POSTURES = {
    "writing": (0.401, 2.446, 0.710, -1.308, 1.1536, -0.449, -2.469),
    "praying": (0.000, 1.591, 0.001, -0.249, -0.003, -0.335, -0.002),
}

_ARMS = {"pr2_left_arm": "left", "pr2_l_arm": "left", "pr2_right_arm": "right",
         "pr2_r_arm": "right", "pr2_arm": "right", "pr2arm": "right"}


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def ros_to_model(q_ros) -> np.ndarray:
    """A left-arm configuration in the ROS sign convention -> the bundled model's convention
    (same forward kinematics): ``(q0, q1, q2 + pi, -q3, q4, -q5, q6 + pi)``; the upper-arm roll
    is kept in ``[-pi/4, 5 pi/4]`` (the left model's range), the wrist roll wrapped."""
    q = np.asarray(q_ros, float)
    if q.shape[-1:] != (7,):
        raise ValueError(f"q_ros must have shape (..., 7), got {q.shape}")
    out = np.stack([q[..., 0], q[..., 1], q[..., 2] + np.pi, -q[..., 3], q[..., 4],
                    -q[..., 5], _wrap(q[..., 6] + np.pi)], -1)
    return out


def posture_names() -> list[str]:
    return sorted(ROS_POSTURES)


def posture(robot, name: str) -> np.ndarray:
    """Joint values (rad, ``(7,)``) of the named posture (``'writing'``, ``'praying'``) for
    ``robot`` ``'pr2_left_arm'`` or ``'pr2_right_arm'`` (a name or a loaded chain of one of
    them), in the bundled model's convention."""
    key = getattr(robot, "name", robot)
    if not isinstance(key, str) or key.strip().lower() not in _ARMS:
        raise ValueError(f"robot must be 'pr2_left_arm' or 'pr2_right_arm', got {robot!r}")
    if not isinstance(name, str) or name.strip().lower() not in ROS_POSTURES:
        raise ValueError(f"name must be one of {posture_names()}, got {name!r}")
    q = ros_to_model(ROS_POSTURES[name.strip().lower()])
    if _ARMS[key.strip().lower()] == "right":
        q = q * np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    return q
