"""Trajectory projection (:func:`track`, thesis 1.3.2 / 3.4.1.2 / 6.3) and trajectory generation
(:func:`generate`, 1.3.3 / 3.4.1.1 / 6.4): one ``lax.scan`` over time per trajectory, ``vmap``
over a batch of trajectories, all in one compiled call.

Both return a :class:`~jaxik.control.trajectory.Trajectory`. Gains, limits, tolerances, ``dt``
and the paths are traced arrays: new values of the same shapes never recompile. Both work
under the caller's ``jit`` and ``vmap``, and ``jax.grad`` of a function of ``Trajectory.q``
w.r.t. the path (or ``q0``) is defined (the lock decision, the feasibility factor and the
reported errors are piecewise constant in the inputs and carry no gradient).
"""

from __future__ import annotations

import functools
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..kinematics import ee_pose_lane
from ..metrics.success import constraint_mask
from ..solvers.collision_task import clearance, task_override
from ..solvers.inputs import sanitize_targets
from ..solvers.residual import pose_errors, resolve_metric
from . import law, spline
from .arguments import (Q0_LIMIT_TOL, RELATIVE, as_config, batch_lead, check_poses, check_start,
                        ee_index, is_tracer, limits_arg, positive, relative_mode)
from .config import ControlConfig
from .trajectory import Trajectory, TrajectoryStatus

__all__ = ["track", "generate", "check_start", "RELATIVE", "Q0_LIMIT_TOL"]

#: default of :func:`generate`: arrival within 0.1 mm and 1 mrad
GENERATE_CONFIG = ControlConfig(pos_tol=1e-4, rot_tol=1e-3)


def _apply_relative(mode, T0, P):
    """Targets from a relative path: ``'base'``: positions added to the start position and
    rotations applied before the start orientation, both in base axes (``p0 + p_k``,
    ``R_k R0``); ``'tool'``: ``T0 @ P_k`` (the path expressed in the start end-effector
    frame)."""
    if mode == "tool":
        return jnp.einsum("ij,sjk->sik", T0, P)
    R = jnp.einsum("sij,jk->sik", P[:, :3, :3], T0[:3, :3])
    p = P[:, :3, 3] + T0[:3, 3]
    top = jnp.concatenate([R, p[:, :, None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 0.0, 1.0], P.dtype), (P.shape[0], 1, 4))
    return jnp.concatenate([top, bottom], -2)


def _judged_parts(cfg):
    """(position?, orientation?): the parts of the pose the success criterion checks, those the
    metric constrains (a position-only metric is not judged on the orientation)."""
    return _parts_of(cfg.metric)


@functools.lru_cache(maxsize=None)
def _parts_of(key: str):
    with jax.ensure_compile_time_eval():  # concrete even under a caller's jit
        m = constraint_mask(resolve_metric(key))
        pos, rot = bool(np.any(np.asarray(m.coords))), bool(np.any(np.asarray(m.axes)))
    return (True, True) if not (pos or rot) else (pos, rot)


def _within(parts, cfg, pe, re):
    pos, rot = parts
    ok = jnp.ones(pe.shape, bool)
    if pos:
        ok = ok & (pe <= cfg.pos_tol)
    if rot:
        ok = ok & (re <= cfg.rot_tol)
    return ok


def _in_limits(chain, q):
    lim = jnp.asarray(np.asarray(chain.limited, bool))
    lo = jnp.asarray(chain.lower).astype(q.dtype)
    hi = jnp.asarray(chain.upper).astype(q.dtype)
    slack = 64 * jnp.finfo(q.dtype).eps
    ok = (q >= lo - slack) & (q <= hi + slack)
    return jnp.all(jnp.where(lim, ok, True), axis=-1)


def _run(lane, cfg, q0, order, T_now, T_next, T_dot, T_ddot):
    lam0 = jnp.asarray(cfg.damping, q0.dtype) ** 2
    carry0 = law.Carry(q0, jnp.zeros_like(q0), lam0)

    def body(carry, x):
        Tn, Tx, Td, Tdd = x
        if order == 1:
            carry, locked = law.first_order(lane, cfg, carry, Tn, Tx, Td)
        else:
            carry, locked = law.second_order(lane, cfg, carry, Tn, Tx, Td, Tdd)
        return carry, (carry.q, locked)

    _, (qs, locked) = jax.lax.scan(body, carry0, (T_now, T_next, T_dot, T_ddot))
    qs = jnp.concatenate([q0[None], qs], 0)
    locked = jnp.concatenate([jnp.zeros((1,), bool), locked], 0)
    return qs, locked


def _errors(chain, qs, Ys, ee):
    sg = jax.lax.stop_gradient
    T = jax.vmap(lambda x: ee_pose_lane(chain, x, ee))(sg(qs))
    return pose_errors(T, sg(Ys))


def _status(success_path, in_limits, locked, reached=None, clear=True):
    code = jnp.where(jnp.any(locked), TrajectoryStatus.LOCKED, TrajectoryStatus.OK)
    if reached is not None:    # generate: success_path is whether the goal was reached
        code = jnp.where(reached, code, TrajectoryStatus.NOT_REACHED)
    else:
        code = jnp.where(success_path, code, TrajectoryStatus.OUT_OF_TOLERANCE)
    code = jnp.where(clear, code, TrajectoryStatus.IN_COLLISION)
    return jnp.where(in_limits, code, TrajectoryStatus.OUT_OF_LIMITS).astype(jnp.int32)


def _clearance(chain, task, qs):
    """``(d (S,), clear)``: the smallest distance at every sample and whether all are at
    least the margin clear (``inf`` and True without a collision model)."""
    if task is None:
        return jnp.full(qs.shape[:1], jnp.inf, qs.dtype), jnp.asarray(True)
    d = jax.vmap(lambda x: clearance(chain, task, x))(jax.lax.stop_gradient(qs))
    return d, jnp.all(d >= jnp.asarray(task.margin, qs.dtype))


def _task(chain, collision, world, margin):
    return task_override(chain, collision, world, margin).get("collision")


def _commanded_rates(qs, dt, vmax):
    """What a rate controller sends along the samples ``qs (S, dof)`` taken every ``dt``:
    ``qdot[k] = (q[k+1] - q[k]) / dt``, the joint rate held from sample ``k`` to ``k + 1``
    (the control law's step after the feasibility scaling, so within ``vmax``; clipped to it
    against the last bit of rounding), zero at the last sample (the path ends, the arm stops),
    and ``qddot[k] = (qdot[k] - qdot[k-1]) / dt`` the change of rate at sample ``k`` (from
    rest before the first sample)."""
    zero = jnp.zeros_like(qs[:1])
    rate = jnp.concatenate([(qs[1:] - qs[:-1]) / dt, zero], 0)
    rate = jnp.clip(rate, -vmax, vmax)
    change = (rate - jnp.concatenate([zero, rate[:-1]], 0)) / dt
    return rate, change


@partial(jax.jit, static_argnames=("mode", "order", "parts", "ee"))
def _track_core(chain, cfg, P, q0, dt, vmax, amax, task, mode, order, parts, ee):
    def one(Pi, qi):
        Pi, _ = sanitize_targets(Pi)
        lane = law.setup(chain, cfg, dt, vmax, amax, qi.dtype, ee, task)
        if mode == "absolute":
            Y = Pi
        else:
            Y = _apply_relative(mode, ee_pose_lane(chain, qi, ee), Pi)
        T_dot = (Y[1:] - Y[:-1]) / dt
        acc = (Y[2:] - 2.0 * Y[1:-1] + Y[:-2]) / (dt * dt)
        T_ddot = jnp.concatenate([jnp.zeros_like(Y[:1]), acc], 0)
        qs, locked = _run(lane, cfg, qi, order, Y[:-1], Y[1:], T_dot, T_ddot)
        pe, re = _errors(chain, qs, Y, ee)
        vel, chg = _commanded_rates(qs, dt, lane.vmax)
        S = qs.shape[0]
        t = jnp.arange(S, dtype=qi.dtype) * dt
        ok_path = jnp.all(_within(parts, cfg, pe, re))
        in_lim = jnp.all(_in_limits(chain, qs))
        d, clear = _clearance(chain, task, qs)
        return Trajectory(
            t=t, q=qs, qdot=vel, qddot=chg, pos_err=pe, rot_err=re, locked=locked,
            success=ok_path & in_lim & clear,
            status=_status(ok_path, in_lim, locked, clear=clear),
            steps=jnp.asarray(S - 1, jnp.int32), duration=t[-1],
            max_speed=jnp.max(jnp.abs(vel), 0), max_acceleration=jnp.max(jnp.abs(chg), 0),
            clearance=d, joint_names=tuple(chain.active_joint_names), interpolation="linear")

    return jax.vmap(one)(P, q0)


def _unflatten(tr, lead):
    return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), tr)


def track(chain: Chain, poses, q0, *, dt, config=None, qdot_max=None, qddot_max=None,
          relative=False, order: int = 1, ee=0, collision=None, world=None,
          margin=0.0) -> Trajectory:
    """Trajectory projection: follow the end-effector path ``poses`` from the joints ``q0``.

    * ``poses``: ``(S, 4, 4)`` or ``(..., S, 4, 4)`` targets sampled every ``dt`` seconds (a
      batch of paths), checked as :func:`jaxik.solve` checks its targets: rigid transforms
      (orthonormal, right-handed rotation blocks within 1e-4, re-orthonormalised; a reflected
      or scaled sample raises a ValueError naming its index);
    * ``q0``: ``(dof,)`` or ``(..., dof)``, broadcast against the batch: the arm's start,
      within the joint limits (:func:`check_start`: up to :data:`Q0_LIMIT_TOL` outside is
      moved onto the limit, farther raises a ValueError);
    * ``ee``: the end-effector that follows the path, by index or name (as :func:`jaxik.fk`);
    * ``relative``: ``False`` (poses in the base frame; the first should be the current
      end-effector pose), ``True``/``'base'`` (thesis 1.3.2.3: the path is an offset from the
      start pose, ``p0 + p_k`` and ``R_k R0`` in base axes; the first sample should be the
      identity) or ``'tool'`` (``T0 @ P_k``, the path in the start end-effector frame).
    * ``order``: 1 (eq. 3.59: ``qdot = -J_e^+ (k e + J_t ydot)``, one step per sample) or 2
      (eq. 3.68, ``Kp``/``Kd`` of the config).
    * ``qdot_max`` (rad/s, scalar or per joint), ``qddot_max`` (rad/s^2): every step is scaled
      into the feasibility interval (same factor for all joints) and the joint limits.
    * ``config``: :class:`ControlConfig` (metric, JPI/DLS/DLS(ADF), VJM(TM), GPM objective,
      gains, tolerances); default JPI, ``DiCaCo+AxInPr(ijk)``, ``k = 1/dt``, 10 mm / 1 deg.
    * ``collision`` (a :class:`jaxik.collision.CollisionModel` of this chain), ``world`` (one
      :class:`jaxik.collision.World` for every path, or None) and ``margin`` (metres >= 0):
      the spheres' hinge rows of the solvers join the pose error in the law, a step that ends
      closer than the margin (and closer than it started) is rejected, and a path succeeds
      only with every sample the margin clear (``Trajectory.clearance``,
      ``TrajectoryStatus.IN_COLLISION``).

    A step that would increase the pose residual (the target left the workspace, a
    singularity) is rejected: the arm holds still (``Trajectory.locked``) and resumes when the
    target comes back within reach. Never returns NaN for finite inputs.

    The result reports what a rate controller sends: ``qdot[k]`` is the joint rate applied
    from sample ``k`` to ``k + 1`` (the law's step after the feasibility scaling divided by
    ``dt``, so within ``qdot_max``; zero at the last sample, where the path ends and the arm
    stops), ``qddot[k]`` its change at sample ``k`` (within ``qddot_max``, except where a
    step was rejected and at the final stop of a path that ends in motion, which the law does
    not shape: end the path at rest for a smooth stop) and ``max_speed`` /
    ``max_acceleration`` their maxima; between the samples the joints move on straight lines
    at those rates (``Trajectory.sample``). The samples are not smoothed: a curve with a
    continuous velocity through them can exceed the limit (at full speed into a reversal it
    must)."""
    cfg = as_config(config, ControlConfig())
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    mode = relative_mode(relative)
    q0 = check_start(chain, q0, "q0")
    ee = ee_index(chain, ee)
    task = _task(chain, collision, world, margin)
    P = check_poses(poses, "poses", min_samples=2)
    positive(dt, "dt", allow_none=False)
    dtype = jnp.result_type(P.dtype, q0.dtype)
    lead = batch_lead(P.shape[:-3], q0, chain)
    S = P.shape[-3]
    B = int(np.prod(lead)) if lead else 1
    Pf = jnp.broadcast_to(P.astype(dtype), lead + P.shape[-3:]).reshape((B, S, 4, 4))
    qf = jnp.broadcast_to(q0.astype(dtype), lead + (chain.dof,)).reshape((B, chain.dof))
    tr = _track_core(chain, cfg, Pf, qf, jnp.asarray(dt, dtype),
                     limits_arg(qdot_max, "qdot_max", dtype),
                     limits_arg(qddot_max, "qddot_max", dtype), task, mode=mode, order=order,
                     parts=_judged_parts(cfg), ee=ee)
    return _unflatten(tr, lead)


@partial(jax.jit, static_argnames=("order", "n_samples", "parts", "ee"))
def _generate_core(chain, cfg, T, q0, dt, vmax, amax, frac, task, order, n_samples, parts, ee):
    def one(Ti, qi):
        Ti, _ = sanitize_targets(Ti)
        lane = law.setup(chain, cfg, dt, vmax, frac * amax, qi.dtype, ee, task)
        n = n_samples - 1
        Ys = jnp.broadcast_to(Ti, (n, 4, 4))
        zero = jnp.zeros_like(Ys)
        qs, locked = _run(lane, cfg, qi, order, Ys, Ys, zero, zero)
        pe, re = _errors(chain, qs, jnp.broadcast_to(Ti, (n_samples, 4, 4)), ee)
        within = _within(parts, cfg, pe, re)
        reached = jnp.any(within)
        steps = jnp.where(reached, jnp.argmax(within), n).astype(jnp.int32)
        # holding still at the goal is not a lock
        locked = locked & (jnp.arange(n_samples) <= steps)
        M = spline.moments(qs, dt)
        v_all = spline.max_speed(qs, M, dt)
        a_all = spline.max_acceleration(M)
        stretch = jnp.maximum(jnp.max(v_all / vmax), jnp.sqrt(jnp.max(a_all / amax)))
        f = jnp.maximum(1.0, jax.lax.stop_gradient(stretch))
        h = dt * f
        # within the limits by the stretch; the clip removes the last bit of rounding
        vel = jnp.clip(spline.knot_velocities(qs, M, dt) / f, -vmax, vmax)
        t = jnp.arange(n_samples, dtype=qi.dtype) * h
        in_lim = jnp.all(_in_limits(chain, qs))
        d, clear = _clearance(chain, task, qs)
        return Trajectory(
            t=t, q=qs, qdot=vel, qddot=M / (f * f), pos_err=pe, rot_err=re, locked=locked,
            success=reached & in_lim & clear,
            status=_status(reached, in_lim, locked, reached, clear),
            steps=steps, duration=steps * h, max_speed=jnp.minimum(v_all / f, vmax),
            max_acceleration=a_all / (f * f), clearance=d,
            joint_names=tuple(chain.active_joint_names))

    return jax.vmap(one)(T, q0)


def generate(chain: Chain, T_target, q0, *, dt, qdot_max, qddot_max, config=None,
             order: int = 1, n_samples: int | None = None,
             max_duration: float = 10.0, accel_fraction=0.5, ee=0, collision=None,
             world=None, margin=0.0) -> Trajectory:
    """Trajectory generation: a feasible joint trajectory from ``q0`` (at rest) to the goal
    pose ``T_target`` ``(4, 4)`` or ``(..., 4, 4)`` (thesis 1.3.3, law 3.55 for ``order=1``,
    3.69 for ``order=2``).

    Every step is scaled into the joint limits and the speed limit ``qdot_max`` (one factor for
    all joints, the feasibility interval of 4.8-4.11) and each joint's change of speed is
    clipped to ``accel_fraction * qddot_max * dt``. The samples are then joined by a clamped cubic spline (zero
    velocity at both ends); its speed and acceleration are evaluated exactly at and between the
    samples, and when they exceed the limits the time axis is stretched by the smallest factor
    that brings them within (so ``Trajectory.t`` may be spaced wider than ``dt``). The spline
    through a bang-bang acceleration profile overshoots it at the switches, so the samples are
    generated with ``accel_fraction`` (default 0.5) of the limit, which leaves the stretch
    small; ``accel_fraction=1`` asks the samples for the full limit and stretches more.

    ``T_target`` is checked as the poses of :func:`track`, ``q0`` by :func:`check_start`;
    ``ee`` selects the end-effector by index or name; ``collision``, ``world`` and ``margin``
    keep the spheres the margin apart as in :func:`track` (the samples are checked; the
    spline between them is not).

    ``n_samples`` (static) fixes the number of samples (default ``max_duration / dt + 1``);
    ``Trajectory.steps`` is the first sample within the config's tolerance (default
    :data:`GENERATE_CONFIG`: 0.1 mm / 1 mrad) and ``Trajectory.duration`` its time; the samples
    after it keep converging on the goal."""
    cfg = as_config(config, GENERATE_CONFIG)
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    q0 = check_start(chain, q0, "q0")
    ee = ee_index(chain, ee)
    task = _task(chain, collision, world, margin)
    T = check_poses(T_target, "T_target")
    positive(dt, "dt", allow_none=False)
    positive(qdot_max, "qdot_max", allow_none=False)
    positive(qddot_max, "qddot_max", allow_none=False)
    positive(accel_fraction, "accel_fraction", allow_none=False)
    if n_samples is None:
        if is_tracer(dt):
            raise ValueError("n_samples is required when dt is traced")
        n_samples = int(math.ceil(float(max_duration) / float(dt))) + 1
    if not isinstance(n_samples, (int, np.integer)) or n_samples < 2:
        raise ValueError(f"n_samples must be an integer >= 2, got {n_samples!r}")
    dtype = jnp.result_type(T.dtype, q0.dtype)
    lead = batch_lead(T.shape[:-2], q0, chain)
    B = int(np.prod(lead)) if lead else 1
    Tf = jnp.broadcast_to(T.astype(dtype), lead + (4, 4)).reshape((B, 4, 4))
    qf = jnp.broadcast_to(q0.astype(dtype), lead + (chain.dof,)).reshape((B, chain.dof))
    tr = _generate_core(chain, cfg, Tf, qf, jnp.asarray(dt, dtype),
                        jnp.asarray(qdot_max, dtype), jnp.asarray(qddot_max, dtype),
                        jnp.asarray(accel_fraction, dtype), task, order=order,
                        n_samples=int(n_samples),
                        parts=_judged_parts(cfg), ee=ee)
    return _unflatten(tr, lead)
