"""Kinematic control: trajectory projection and trajectory generation (thesis 1.3.2-1.3.3, 3.4).

>>> import jaxik
>>> from jaxik import control
>>> arm = jaxik.load_robot("pr2_left_arm")
>>> q0 = jaxik.robots.posture("pr2_left_arm", "writing")
>>> tr = control.track(arm, path, q0, dt=0.01, relative=True, qdot_max=1.0)   # path (S, 4, 4)
>>> tr.pos_err.max(), tr.success, tr.to_dataframe()
>>> g = control.generate(arm, T_goal, q0, dt=0.01, qdot_max=1.0, qddot_max=100.0)
>>> g.duration, g.sample(times)

* :func:`track` follows a task-space path (``(..., S, 4, 4)``: a batch of paths in one call):
  first order ``qdot = -J_e^+ (k e + J_t ydot)`` (eq. 3.59) or second order (eq. 3.68), any pose
  metric, JPI / DLS / DLS(ADF), VJM(TM), GPM with the Zghal or mid-range cost; steps scaled into
  the joint limits and ``qdot_max dt``; divergent steps rejected (the arm holds still);
* :func:`generate` drives the arm to a goal pose (law 3.55 / 3.69) within speed and acceleration
  limits and joins the samples with a clamped cubic spline checked at and between the samples;
* both take ``collision=``, ``world=``, ``margin=`` (a :class:`jaxik.collision.CollisionModel`):
  the spheres are kept the margin apart at every sample (``Trajectory.clearance``);
* :class:`Trajectory`: the result pytree, with ``to_dataframe()``, ``plot()`` and ``sample(t)``.
"""

from .api import GENERATE_CONFIG, generate, track
from .config import ControlConfig
from .paths import s_figure, s_figure_path
from .trajectory import Trajectory, TrajectoryStatus, interpolate

__all__ = ["track", "generate", "ControlConfig", "GENERATE_CONFIG", "Trajectory",
           "TrajectoryStatus", "interpolate", "s_figure", "s_figure_path"]
