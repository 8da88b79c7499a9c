"""One time step of first- and second-order kinematic control for one lane (no batch axes).

First order (thesis 3.4.1, eq. 3.53-3.59): ``qdot = -J_e^+ (k e + J_t ydot)`` plus, with a
redundancy objective, the null-space motion ``(I - J_e^+ J_e) qdot_0`` (eq. 3.34/3.52). The
task term ``J_t ydot`` is the directional derivative of ``e(x, y)`` w.r.t. the target along the
target's velocity (``jax.jvp``), i.e. the task Jacobian of eq. 3.60 applied to ``ydot`` without
forming it. With the virtual joint map VJM(TM) (eq. 3.50) the inverse acts on ``J_e A`` and
``qdot = A thetadot``.

Second order (3.4.2, eq. 3.68): ``qddot = -J_e^+ [(Jdot_e + K_d J_e) qdot + (Jdot_t + K_d J_t)
ydot + J_t yddot + K_p e]``; the ``Jdot`` terms are the second directional derivative of
``e(q, y)`` along ``(qdot, ydot)`` (nested ``jax.jvp``). Integrated semi-implicitly
(``qdot += dt qddot``, then ``q += dt qdot``).

Every step is then made feasible (:func:`feasible_step`, the feasibility interval of thesis
4.8-4.11): one factor ``eta in [0, 1]`` for all joints keeps ``q + eta dq`` within the limits and
``|eta dq_j| <= qdot_max dt``; an acceleration limit clips the change of each joint's step to
``qddot_max dt^2``. A step whose pose residual w.r.t. the next target is larger than that of
standing still, or that is not finite, is rejected: the lane keeps its configuration ("locks",
3.2) and tries again at the next sample.

With a collision model (``Lane.task``, a :class:`jaxik.solvers.collision_task.CollisionTask`)
the hinge rows ``r = sqrt(w) max(0, margin + activation - d)`` of the solvers are stacked under
the pose error with their Jacobian and driven to zero by the same law (first order: gain
``k``; second order: ``Kp r + Kd dr/dt``), so a pair closer than the activation distance is
pushed apart in the task's null space, or against the task when the two conflict (least
squares). A step that ends closer than the margin and closer than where it started is
rejected as a divergent one is: the arm holds still. Inside the margin (an arm that starts
there) the step is the collision rows' alone, the pose rows left out, and it is taken when
it gains clearance, until the arm is clear.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..kinematics import ee_pose_lane
from ..solvers import collision_task
from ..solvers.joint_maps import JointMap
from ..solvers.linalg import damped_solve, dot
from ..solvers.redundancy import Context, JointMidrange, ZghalCost
from ..solvers.residual import error_jacobian, resolve_metric

__all__ = ["Lane", "Carry", "setup", "first_order", "second_order", "feasible_step",
           "clearance_rows"]


class Lane(NamedTuple):
    """Per-chain constants of one lane (built at trace time)."""

    chain: object
    metric: object
    jm: JointMap
    lo: jnp.ndarray
    hi: jnp.ndarray
    mask: jnp.ndarray
    dt: jnp.ndarray
    vmax: jnp.ndarray     # per-joint speed limit (inf: none)
    amax: jnp.ndarray     # per-joint acceleration limit (inf: none)
    ee: int = 0           # the end-effector that follows the targets (static)
    task: object = None   # the collision constraint (CollisionTask) or None


class Carry(NamedTuple):
    q: jnp.ndarray        # joints (n,)
    dq: jnp.ndarray       # previous step (n,) (second order: dt * qdot)
    lam2: jnp.ndarray     # squared damping (DLS(ADF) state)


def setup(chain, cfg, dt, qdot_max, qddot_max, dtype, ee: int = 0, task=None):
    jm = JointMap(cfg.joint_map, chain, dtype)
    n = chain.dof
    vmax = jnp.broadcast_to(jnp.asarray(jnp.inf if qdot_max is None else qdot_max, dtype), (n,))
    amax = jnp.broadcast_to(jnp.asarray(jnp.inf if qddot_max is None else qddot_max, dtype), (n,))
    return Lane(chain, resolve_metric(cfg.metric), jm, jm.lo, jm.hi, jm.mask,
                jnp.asarray(dt, dtype), vmax, amax, int(ee), task)


def _lam2(cfg, carry, dtype):
    if cfg.inverse == "pinv":
        return jnp.zeros((), dtype)
    if cfg.inverse == "dls":
        return jnp.asarray(cfg.damping, dtype) ** 2
    return carry.lam2


def _objective(cfg):
    if cfg.objective == "zghal":
        return ZghalCost(gain=cfg.objective_gain)
    if cfg.objective == "midrange":
        return JointMidrange(gain=cfg.objective_gain)
    return None


def _resolve(lane, cfg, carry, q, T, Je, J6, rhs, free=None):
    """``thetadot = -(J_e A)^+ rhs + (I - (J_e A)^+ J_e A) thetadot_0``; returns ``A thetadot``
    (joint rates, or joint accelerations when ``rhs`` is an acceleration). ``free`` (0/1 per
    joint): joints with 0 are left out (their columns removed)."""
    a = lane.jm.multipliers(lane.jm.from_q(q))
    if free is not None:
        a = a * free
    JA = Je * a[None, :]
    lam2 = _lam2(cfg, carry, q.dtype)
    obj = _objective(cfg)
    if obj is None:
        th = damped_solve(JA, -rhs, lam2)
    else:
        ctx = Context(lane.chain, q, a, T, J6, lane.lo, lane.hi, lane.mask)
        v = obj.motion(ctx)
        th, pv = damped_solve(JA, -rhs, lam2, extra=v)
        th = th + v - pv
    return a * th


def feasible_step(lane, q, dq, dq_prev):
    """The feasibility interval (thesis 4.8-4.11) for a step ``dq`` from ``q``: joints at a
    limit that push outwards do not move; then one ``eta in [0, 1]`` scales the whole step so
    that ``lo <= q + eta dq <= hi`` and ``|eta dq_j| <= qdot_max dt``; the acceleration limit
    clips each joint's change of step to ``qddot_max dt^2``; the result is clipped into the
    limits (a safeguard against rounding). Returns the new step."""
    dt = lane.dt
    sg = jax.lax.stop_gradient
    at_hi = lane.mask & (q >= lane.hi) & (dq > 0)
    at_lo = lane.mask & (q <= lane.lo) & (dq < 0)
    dq = jnp.where(at_hi | at_lo, 0.0, dq)
    big = jnp.asarray(jnp.inf, q.dtype)
    # the factors are piecewise constant in the inputs: no gradient flows through them
    # (an infinite limit would otherwise turn a zero cotangent into 0 * inf = nan)
    safe = sg(jnp.where(dq == 0, 1.0, dq))
    qs, dps = sg(q), sg(dq_prev)
    up = jnp.where(lane.mask & (dq > 0), (lane.hi - qs) / safe, big)
    dn = jnp.where(lane.mask & (dq < 0), (lane.lo - qs) / safe, big)
    sp = jnp.where(dq != 0, lane.vmax * dt / jnp.abs(safe), big)
    eta = jnp.clip(jnp.min(jnp.minimum(jnp.minimum(up, dn), sp)), 0.0, 1.0)
    # acceleration: |eta dq_j - dq_prev_j| <= lim_j for every j is an interval of eta
    lim = lane.amax * dt * dt
    # from rest, a constant acceleration a covers a dt^2 / 2 in the first step (the clamped
    # spline through the samples sees the step as a second difference of 2 dq / dt^2)
    lim = jnp.where(jnp.all(dq_prev == 0), 0.5 * lim, lim)
    a1 = (dps - lim) / safe
    a2 = (dps + lim) / safe
    e_lo = jnp.where(dq != 0, jnp.minimum(a1, a2), -big)
    e_hi = jnp.where(dq != 0, jnp.maximum(a1, a2), big)
    still_ok = (dq != 0) | (jnp.abs(dps) <= lim)
    lo_eta = jnp.maximum(jnp.max(e_lo), 0.0)
    hi_eta = jnp.minimum(jnp.min(e_hi), eta)
    same_dir = jnp.all(still_ok) & (lo_eta <= hi_eta)
    eta, hi_eta = sg(eta), sg(hi_eta)
    # one factor for all joints when one exists; otherwise (braking from a different
    # direction) each joint's change of step is clipped on its own
    step = jnp.where(same_dir, hi_eta * dq, dq_prev + jnp.clip(eta * dq - dq_prev, -lim, lim))
    qn = jnp.where(lane.mask, jnp.clip(q + step, lane.lo, lane.hi), q + step)
    return qn - q


def clearance_rows(lane, q, gain_r, gain_v=None, qd=None):
    """The collision rows at ``q``: ``(J_r (R, n), rhs_r (R,), d)`` with ``rhs_r = gain_r r``
    (plus ``gain_v J_r qd`` for the second order law) and ``d`` the smallest distance; None
    without a collision model."""
    if lane.task is None:
        return None
    r, Jr, d = collision_task.rows(lane.chain, lane.task, q, jacobian=True)
    rhs = gain_r * r
    if gain_v is not None:
        rhs = rhs + gain_v * (Jr @ qd)
    return Jr, rhs, d


def _stacked(lane, Je, rhs, col):
    """The pose rows and the collision rows in one system; inside the margin the pose rows
    are left out (weight 0), so the step is the escape alone."""
    if col is None:
        return Je, rhs
    inside = col[2] < jnp.asarray(lane.task.margin, Je.dtype)
    w = jnp.where(jax.lax.stop_gradient(inside), 0.0, 1.0).astype(Je.dtype)
    return (jnp.concatenate([w * Je, col[0]], 0),
            jnp.concatenate([w * rhs, col[1]], 0))


def _accept(lane, cfg, carry, q_new, dq_new, T_next, e_stay, col=None):
    """Divergence lock: accept the step when its residual w.r.t. the next target does not
    exceed that of standing still (and everything is finite). With a collision model, a step
    must end at least the margin clear or no closer than it started; from inside the margin,
    a step that gains clearance is accepted even when the pose residual grows."""
    sg = jax.lax.stop_gradient
    e_new = lane.metric(ee_pose_lane(lane.chain, sg(q_new), lane.ee), sg(T_next))
    n_new, n_old = dot(e_new, e_new), dot(e_stay, e_stay)
    tiny = (64 * jnp.finfo(q_new.dtype).eps) ** 2
    finite = jnp.isfinite(n_new) & jnp.all(jnp.isfinite(q_new))
    ok = finite & (n_new <= n_old * (1 + 1e-9) + tiny)
    if col is not None:
        d_new = collision_task.clearance(lane.chain, lane.task, sg(q_new))
        d_old = sg(col[2])
        margin = jnp.asarray(lane.task.margin, q_new.dtype)
        # inside the margin, a step that gains clearance is taken even at the task's cost
        ok = (ok | (finite & (d_old < margin) & (d_new > d_old))) & \
            ((d_new >= margin) | (d_new >= d_old))
    q_out = jnp.where(ok, q_new, carry.q)
    dq_out = jnp.where(ok, dq_new, jnp.zeros_like(dq_new))
    lam2 = carry.lam2
    if cfg.inverse == "dls_adf":
        lo2 = jnp.asarray(cfg.damping_min, q_new.dtype) ** 2
        hi2 = jnp.asarray(cfg.damping_max, q_new.dtype) ** 2
        lam2 = jnp.clip(jnp.where(ok, 0.25 * lam2, 4.0 * lam2), lo2, hi2)
    return Carry(q_out, dq_out, lam2), ~ok


def _gain(cfg, lane):
    return (1.0 / lane.dt) if cfg.gain is None else jnp.asarray(cfg.gain, lane.dt.dtype)


_ACTIVE_SET_PASSES = 2


def _with_limits(lane, cfg, carry, q, T, Je, J6, rhs):
    """Joint step ``dt qdot`` of the first-order law with an active set at the joint limits:
    a joint whose step would leave its range is moved exactly onto the limit and the other
    joints are solved again for the remaining rate (``J_free qdot_free = -(rhs + J_b qdot_b)``),
    so the task is kept whenever the free joints can keep it."""
    dt = lane.dt
    n = q.shape[0]
    blocked = jnp.zeros((n,), bool)
    edge = jnp.zeros_like(q)
    dq = dt * _resolve(lane, cfg, carry, q, T, Je, J6, rhs)
    for _ in range(_ACTIVE_SET_PASSES):
        over_hi = lane.mask & ~blocked & (q + dq > lane.hi)
        over_lo = lane.mask & ~blocked & (q + dq < lane.lo)
        edge = jnp.where(over_hi, lane.hi, jnp.where(over_lo, lane.lo, edge))
        blocked = blocked | over_hi | over_lo
        dqb = jnp.where(blocked, edge - q, 0.0)
        rhs_b = rhs + jnp.sum(Je * (dqb / dt)[None, :], axis=1)
        free = jnp.where(blocked, 0.0, 1.0).astype(q.dtype)
        dq = dt * _resolve(lane, cfg, carry, q, T, Je, J6, rhs_b, free) * free + dqb
    return dq


def first_order(lane, cfg, carry, T_now, T_next, T_dot):
    """One step of eq. 3.59 towards ``T_next`` (target moving from ``T_now`` at ``T_dot``);
    returns ``(carry, locked)``."""
    q = carry.q
    e, Je, T, J6 = error_jacobian(lane.metric, lane.chain, q, T_now, lane.ee)
    k = _gain(cfg, lane)
    ff = jnp.asarray(cfg.feedforward, q.dtype)
    rhs = k * e + ff * jax.jvp(lambda Y: lane.metric(T, Y), (T_now,), (T_dot,))[1]
    col = clearance_rows(lane, q, k)
    Ja, rhs_a = _stacked(lane, Je, rhs, col)
    dq = feasible_step(lane, q, _with_limits(lane, cfg, carry, q, T, Ja, J6, rhs_a), carry.dq)
    e_stay = lane.metric(jax.lax.stop_gradient(T), jax.lax.stop_gradient(T_next))
    return _accept(lane, cfg, carry, q + dq, dq, T_next, e_stay, col)


def second_order(lane, cfg, carry, T_now, T_next, T_dot, T_ddot):
    """One step of eq. 3.68 (3.69 for a constant target, ``T_dot = T_ddot = 0``); the carry's
    ``dq`` is ``dt * qdot``. Returns ``(carry, locked)``."""
    q = carry.q
    dt = lane.dt
    qd = carry.dq / dt
    e, Je, T, J6 = error_jacobian(lane.metric, lane.chain, q, T_now, lane.ee)
    f = lambda x, Y: lane.metric(ee_pose_lane(lane.chain, x, lane.ee), Y)  # noqa: E731
    ff = jnp.asarray(cfg.feedforward, q.dtype)
    ydot = ff * T_dot
    edot_fn = lambda x, Y: jax.jvp(f, (x, Y), (qd, ydot))[1]  # noqa: E731
    edot, jdot = jax.jvp(edot_fn, (q, T_now), (qd, ydot))      # J_e qd + J_t yd, Jdot terms
    Kp = jnp.asarray(cfg.Kp, q.dtype)
    Kd = 2.0 * jnp.sqrt(Kp) if cfg.Kd is None else jnp.asarray(cfg.Kd, q.dtype)
    rhs = jdot + Kd * edot + Kp * e + ff * jax.jvp(lambda Y: lane.metric(T, Y), (T_now,),
                                                     (T_ddot,))[1]
    col = clearance_rows(lane, q, Kp, Kd, qd)
    Ja, rhs_a = _stacked(lane, Je, rhs, col)
    qdd = _resolve(lane, cfg, carry, q, T, Ja, J6, rhs_a)
    dq = feasible_step(lane, q, dt * (qd + dt * qdd), carry.dq)
    e_stay = lane.metric(jax.lax.stop_gradient(T), jax.lax.stop_gradient(T_next))
    return _accept(lane, cfg, carry, q + dq, dq, T_next, e_stay, col)
