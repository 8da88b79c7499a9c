"""The :class:`Trajectory` result of :func:`jaxik.control.track` and
:func:`jaxik.control.generate`: a pytree of arrays (so it passes through ``jit``, ``vmap`` and
``grad``) with host-side helpers to export and plot it."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import spline as _spline

__all__ = ["Trajectory", "TrajectoryStatus", "interpolate"]


class TrajectoryStatus(enum.IntEnum):
    """``Trajectory.status``: the first condition that applies, in this order."""

    OK = 0               # every sample within tolerance and limits (generate: goal reached)
    NOT_REACHED = 1      # generate: the goal was not reached within the samples
    LOCKED = 2           # some step was rejected (the arm held still), yet all samples in tol.
    OUT_OF_TOLERANCE = 3  # some sample outside the tolerance
    OUT_OF_LIMITS = 4    # some sample outside the joint limits
    IN_COLLISION = 5     # some sample closer than the margin (a collision model was given);
    #                      applies before OUT_OF_LIMITS and after every other condition


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A sampled joint trajectory with its cubic spline.

    Fields (``...`` is the batch shape of the call, ``S`` samples):

    * ``t (..., S)``: sample times in seconds (``generate`` may stretch its time axis so that
      the spline respects the speed and acceleration limits, hence the batch axes);
    * ``q (..., S, dof)``: joint values at the samples;
    * ``qdot``, ``qddot (..., S, dof)``: joint speeds (within the speed limit the call was
      given) and accelerations at the samples. ``track`` (``interpolation="linear"``): what a rate
      controller sends, ``qdot[k] = (q[k+1] - q[k]) / dt`` held from sample ``k`` to ``k+1``
      (zero at the last sample: the path ends) and ``qddot[k]`` its change at sample ``k``.
      ``generate`` (``interpolation="cubic"``): velocity and acceleration of the clamped cubic
      spline through the samples (``qddot`` are the spline's moments: with ``q`` and ``t`` they
      fix the spline, see :func:`interpolate`);
    * ``pos_err``, ``rot_err (..., S)``: distance (m) and rotation angle (rad) between the
      end-effector pose and the target of each sample;
    * ``locked (..., S)``: samples where a step was rejected and the arm held still (3.2);
    * ``clearance (..., S)``: the collision model's smallest signed distance (m) at each
      sample (self pairs and the world), ``inf`` when the call had no model;
    * ``success (...)``: every sample within tolerance and the joint limits (``generate``: the
      goal pose reached within tolerance, every sample within limits); the tolerance applies
      to the parts of the pose the metric constrains (a position-only metric is not judged on
      the orientation); with a collision model, every sample at least the margin clear;
    * ``status (...)``: a :class:`TrajectoryStatus` code;
    * ``steps (...)``: number of steps taken until the goal was reached (``generate``; ``S-1``
      for ``track``), ``duration (...)``: ``t`` at that sample;
    * ``max_speed``, ``max_acceleration (..., dof)``: exact maxima of ``|q'|`` and ``|q''|``
      over the whole trajectory (the spline's at and between the samples for ``generate``,
      ``max |qdot|`` and ``max |qddot|`` for ``track``);
    * ``joint_names``, ``interpolation`` (``"linear"`` or ``"cubic"``, see above): static.
    """

    t: Any
    q: Any
    qdot: Any
    qddot: Any
    pos_err: Any
    rot_err: Any
    locked: Any
    success: Any
    status: Any
    steps: Any
    duration: Any
    max_speed: Any
    max_acceleration: Any
    clearance: Any = None
    joint_names: tuple = ()
    interpolation: str = "cubic"

    @property
    def batch_shape(self) -> tuple:
        return tuple(np.shape(self.q)[:-2])

    @property
    def dt(self):
        """Sample spacing ``(...)`` in seconds."""
        return self.t[..., 1] - self.t[..., 0]

    def __getitem__(self, idx) -> "Trajectory":
        """Select trajectories of a batch (``traj[3]``, ``traj[:10]``)."""
        if not self.batch_shape:
            raise IndexError("a single trajectory cannot be indexed; use its fields")
        return jax.tree_util.tree_map(lambda x: x[idx], self)

    def sample(self, times):
        """Joint values, speeds and accelerations at ``times`` (T,) for a single trajectory:
        three ``(T, dof)`` arrays (:func:`interpolate`)."""
        return interpolate(self, times)

    def to_dataframe(self, *, until_reached: bool = False, degrees: bool = False):
        """A time-stamped joint table (pandas) a controller can take: columns ``t``, then
        ``<joint>``, ``<joint>_dot``, ``<joint>_ddot`` per joint, ``pos_err``, ``rot_err``,
        ``locked`` (and ``clearance`` after a call with a collision model); with a batch, a leading ``trajectory`` column (flat index).
        ``until_reached=True`` keeps the samples up to ``steps`` (the goal of ``generate``)."""
        import pandas as pd

        q = np.asarray(self.q)
        S, n = q.shape[-2:]
        B = int(np.prod(q.shape[:-2])) if q.ndim > 2 else 1
        names = list(self.joint_names) or [f"q{j}" for j in range(n)]

        def flat(x, tail):
            return np.asarray(x).reshape((B, S) + tail)

        t = np.broadcast_to(np.asarray(self.t), q.shape[:-1]).reshape(B, S)
        parts = dict(q=flat(self.q, (n,)), qdot=flat(self.qdot, (n,)),
                     qddot=flat(self.qddot, (n,)))
        if degrees:
            parts = {k: np.degrees(v) for k, v in parts.items()}
        steps = np.asarray(self.steps).reshape(B)
        frames = []
        for b in range(B):
            end = int(steps[b]) + 1 if until_reached else S
            cols = {}
            if q.ndim > 2:
                cols["trajectory"] = np.full(end, b)
            cols["t"] = t[b, :end]
            for j, name in enumerate(names):
                cols[name] = parts["q"][b, :end, j]
            for j, name in enumerate(names):
                cols[f"{name}_dot"] = parts["qdot"][b, :end, j]
            for j, name in enumerate(names):
                cols[f"{name}_ddot"] = parts["qddot"][b, :end, j]
            cols["pos_err"] = flat(self.pos_err, ())[b, :end]
            cols["rot_err"] = flat(self.rot_err, ())[b, :end]
            cols["locked"] = flat(self.locked, ())[b, :end]
            if self.clearance is not None and np.isfinite(np.asarray(self.clearance)).any():
                cols["clearance"] = flat(self.clearance, ())[b, :end]
            frames.append(pd.DataFrame(cols))
        return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)

    def plot(self, index=None, *, fig=None, degrees=True):
        """Joint values, joint speeds and pose errors over time (like thesis Figs. 6.18-6.24)
        for one trajectory (``index`` selects it from a batch). Needs matplotlib (the ``plot``
        extra); returns the figure."""
        try:
            import matplotlib.pyplot as plt
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError("Trajectory.plot needs matplotlib: pip install 'jaxik[plot]'") from err
        tr = self if index is None else self[index]
        if tr.batch_shape:
            raise ValueError("plot draws one trajectory: pass index= to pick one of the batch "
                             f"{tr.batch_shape}")
        t = np.asarray(tr.t)
        q, qd = np.asarray(tr.q), np.asarray(tr.qdot)
        names = list(tr.joint_names) or [f"q{j}" for j in range(q.shape[-1])]
        if fig is None:
            fig = plt.figure(figsize=(9, 8))
        ax = fig.subplots(3, 1, sharex=True)
        k = np.degrees if degrees else (lambda x: x)
        # a tracked path's rates are held from one sample to the next: drawn as steps
        style = "steps-post" if tr.interpolation == "linear" else "default"
        for j, name in enumerate(names):
            ax[0].plot(t, k(q[:, j]), label=name)
            ax[1].plot(t, k(qd[:, j]), label=name, drawstyle=style)
        ax[0].set_ylabel("joint (deg)" if degrees else "joint (rad)")
        ax[1].set_ylabel("speed (deg/s)" if degrees else "speed (rad/s)")
        ax[0].legend(fontsize=7, ncol=4)
        ax[2].semilogy(t, np.maximum(np.asarray(tr.pos_err), 1e-16), label="position (m)")
        ax[2].semilogy(t, np.maximum(np.asarray(tr.rot_err), 1e-16), label="rotation (rad)")
        ax[2].set_ylabel("pose error")
        ax[2].set_xlabel("t (s)")
        ax[2].legend(fontsize=7)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        return fig


jax.tree_util.register_dataclass(
    Trajectory,
    data_fields=["t", "q", "qdot", "qddot", "pos_err", "rot_err", "locked", "success", "status",
                 "steps", "duration", "max_speed", "max_acceleration", "clearance"],
    meta_fields=["joint_names", "interpolation"])


def interpolate(traj: Trajectory, times):
    """Evaluate a single :class:`Trajectory` at ``times (T,)`` seconds: ``(q, qdot, qddot)``,
    each ``(T, dof)``; times outside the trajectory are clamped to it.

    ``interpolation="cubic"`` (``generate``): the clamped cubic spline through the samples.
    ``"linear"`` (``track``): the motion a rate controller makes, the joints on the straight
    line from sample ``k`` to ``k + 1`` at the rate ``qdot[k]``; ``qdot`` and ``qddot`` are
    those of the sample at or before the time (a time within 1e-9 of a sample counts as that
    sample)."""
    if traj.batch_shape:
        raise ValueError(f"interpolate takes one trajectory; select one of the batch "
                         f"{traj.batch_shape} first (traj[i])")
    t = jnp.asarray(traj.t)
    h = t[1] - t[0]
    rel = jnp.asarray(times, t.dtype) - t[0]
    if traj.interpolation == "cubic":
        return _spline.evaluate(traj.q, traj.qddot, h, rel)
    if traj.interpolation != "linear":
        raise ValueError(f"interpolation must be 'cubic' or 'linear', got "
                         f"{traj.interpolation!r}")
    q = jnp.asarray(traj.q)
    n = q.shape[0]
    x = jnp.clip(rel / h, 0.0, n - 1.0)
    k = jnp.floor(x)
    k = jnp.where(x - k > 1.0 - 1e-9, k + 1.0, k)
    k = jnp.clip(k, 0, n - 1).astype(jnp.int32)
    s = jnp.clip(x - k, 0.0, 1.0)[:, None]
    nxt = jnp.minimum(k + 1, n - 1)
    val = q[k] + s * (q[nxt] - q[k])
    return val, jnp.asarray(traj.qdot)[k], jnp.asarray(traj.qddot)[k]
