"""The task of one lane: one end-effector pose, or several tips and the centre of mass at once.

A config whose ``ee`` is an index solves one end-effector: the lane's target is a pose
``(4, 4)``. A config whose ``ee`` is a tuple of indices (``com=False``) or that sets ``com=True``
solves a *whole-body* task: the lane's target is a stack ``(F, 4, 4)`` of the tips' poses, in
the order of ``ee``, followed (``com=True``) by one centre-of-mass frame

    [[diag(m), m * c_d], [0, 0, 0, 1]]

whose translation is the target ``c_d`` of :func:`jaxik.center_of_mass` and whose diagonal
``m`` (0 or 1 per axis) says which components are constrained (the entry points build it from
``com=[x, y, nan]``: NaN components are free). The residual stacks the metric's rows of every
tip (a :class:`~jaxik.metrics.MultiFrame`, one part per tip) and the three rows
``m * (c(q) - c_d)``; its Jacobian stacks the tips' Jacobians (by autodiff, or the closed
form of :mod:`jaxik.solvers.lm` part by part) and ``m * dc/dq`` (the closed form of
:func:`jaxik.com.com_and_jacobian_lane`). A pose is reached when every tip meets the criterion on what its part declares and the
distance over the constrained centre-of-mass components is within ``pos_tol``; the reported
``pos_err``/``rot_err`` are the largest over the tips (and the centre of mass).

Everything here acts on one lane (no batch axes); the driver and the runners ``vmap`` it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..com import com_and_jacobian_lane, com_lane
from ..kinematics import ee_pose_lane
from ..metrics.criteria import margined_tolerances
from . import collision_task, lm
from .linalg import dsum
from .residual import error_jacobian, pose_criterion, pose_errors

__all__ = ["WHOLE_BODY_DEFAULTS", "is_whole_body", "tips", "n_frames", "target_shape", "identity_target", "pose",
           "residual", "residual_of_frames", "residual_jacobian", "reached", "errors", "com_target_frame",
           "clearance"]


#: what the default solver changes for a whole-body task (``jaxik.solve(chain, T)`` with several
#: tips or ``com=``, no config given): trials of up to 60 iterations without the stall exit. A
#: stacked task of many frames cuts its merit more slowly than one pose, and the stall exit
#: (tuned on single arms) ended trials that were converging: on the Unitree G1 (floating base,
#: feet and hands, CoM xy; 64 targets, seed 123) 84 % succeeded with it and 100 % without it
WHOLE_BODY_DEFAULTS = {"stall_exit": False, "max_iters": 60}


def is_whole_body(cfg) -> bool:
    """Whether ``cfg`` solves a stack of frames (several tips and/or the centre of mass)."""
    return isinstance(cfg.ee, tuple) or bool(cfg.com)


def tips(cfg) -> tuple:
    """The end-effector indices of the task's tip frames, in target order."""
    return cfg.ee if isinstance(cfg.ee, tuple) else (cfg.ee,)


def n_frames(cfg) -> int:
    """Frames of one lane's target stack: the tips, plus one for the centre of mass."""
    return len(tips(cfg)) + int(bool(cfg.com))


def target_shape(cfg) -> tuple:
    """Shape of one lane's target: ``(4, 4)``, or ``(F, 4, 4)`` for a whole-body task."""
    return (n_frames(cfg), 4, 4) if is_whole_body(cfg) else (4, 4)


def identity_target(cfg, dtype, lead=()):
    """A finite placeholder target of ``lead + target_shape(cfg)`` (identity frames; for the
    centre-of-mass frame every component constrained at the origin)."""
    return jnp.broadcast_to(jnp.eye(4, dtype=dtype), tuple(lead) + target_shape(cfg))


def com_target_frame(c, dtype, xp=jnp):
    """The centre-of-mass frame of targets ``c (..., 3)`` (NaN components free; an
    infinite component makes the frame NaN: the target is invalid). ``xp``: ``jax.numpy``,
    or ``numpy`` for concrete host arrays (the same operations, no device dispatch)."""
    c = xp.asarray(c, dtype)
    with np.errstate(invalid="ignore"):
        m = xp.isfinite(c).astype(dtype)
    cd = xp.where(m > 0, c, 0.0).astype(dtype)
    top = xp.concatenate([m[..., :, None] * xp.eye(3, dtype=dtype), cd[..., :, None]], axis=-1)
    last = xp.broadcast_to(xp.asarray([0, 0, 0, 1], dtype), c.shape[:-1] + (1, 4))
    frame = xp.concatenate([top, last], axis=-2)
    return xp.where(xp.any(xp.isinf(c), axis=-1)[..., None, None], np.nan, frame).astype(dtype)


def _com_rows(c, frame):
    """The centre-of-mass rows ``m * (c - c_d)`` of a frame ``[diag(m), c_d]``."""
    return jnp.diagonal(frame[:3, :3]) * (c - frame[:3, 3])


def _com_pose(c):
    eye = jnp.eye(4, dtype=c.dtype)
    return eye.at[:3, 3].set(c)


def _parts(metric, k):
    if k == 1 and not getattr(metric, "wraps", False):   # one tip and the centre of mass
        return (metric,)
    parts = getattr(metric, "parts", None)
    if parts is None or len(parts) != k:  # validated in SolverConfig.validate
        raise ValueError(f"a task with {k} tips needs a MultiFrame metric of {k} parts, got "
                         f"{metric!r}")
    return parts


def pose(chain, cfg, q):
    """The lane's actual frames at ``q``: the end-effector pose (4, 4), or the stack of the
    tips' poses and (``com``) the centre of mass as a translation (F, 4, 4)."""
    if not is_whole_body(cfg):
        return ee_pose_lane(chain, q, cfg.ee)
    Ts = [ee_pose_lane(chain, q, e) for e in tips(cfg)]
    if cfg.com:
        Ts.append(_com_pose(com_lane(chain, q)))
    return jnp.stack(Ts)


def _task(cfg):
    """The config's collision constraint whose rows are part of the iterations
    (:mod:`.collision_task`), or None (none, or a screening trial's)."""
    task = getattr(cfg, "collision", None)
    return task if task is not None and task.iterate else None


def clearance(chain, cfg, q):
    """The smallest signed distance of the config's collision constraint at ``q`` (``inf``
    without one): success needs it ``>= margin``."""
    task = getattr(cfg, "collision", None)
    if task is None:
        return jnp.asarray(jnp.inf, q.dtype)
    return collision_task.clearance(chain, task, q)


def residual(chain, cfg, metric, q, Tt):
    """The residual at ``q`` (no Jacobian): for the optimisation-based methods' merit; a
    collision constraint's rows (:mod:`.collision_task`) follow the pose rows."""
    e = _pose_residual(chain, cfg, metric, q, Tt)
    task = _task(cfg)
    if task is None:
        return e
    return jnp.concatenate([e, collision_task.rows(chain, task, q, False)[0]])


def _pose_residual(chain, cfg, metric, q, Tt):
    if not is_whole_body(cfg):
        return metric(ee_pose_lane(chain, q, cfg.ee), Tt)
    return residual_of_frames(cfg, metric, pose(chain, cfg, q), Tt)


def residual_of_frames(cfg, metric, T, Tt):
    """A whole-body task's residual from its actual frames ``T`` (:func:`pose`, (F, 4, 4)):
    the metric's rows of every tip, then ``m * (c - c_d)``."""
    k = len(tips(cfg))
    rows = [p(T[i], Tt[i]) for i, p in enumerate(_parts(metric, k))]
    if cfg.com:
        rows.append(_com_rows(T[k, :3, 3], Tt[k]))
    return jnp.concatenate(rows)


def residual_jacobian(chain, cfg, metric, q, Tt, closed_form: bool, clearance: bool = False):
    """``(e, J_e, T, J6, pe2, th2)`` at ``q``: the residual, its Jacobian, the actual frames
    (:func:`pose`), the geometric Jacobians ((6, n), or (F, 6, n) with ``[dc/dq; 0]`` for the
    centre of mass) and, from the closed form, the squared position errors and rotation
    angles (scalars, or (F,) arrays; None from autodiff). A collision constraint's rows and
    their Jacobian follow the pose rows (:mod:`.collision_task`); ``clearance=True`` appends
    the smallest signed distance (:func:`clearance`, ``inf`` without a constraint)."""
    out = _pose_residual_jacobian(chain, cfg, metric, q, Tt, closed_form)
    task = _task(cfg)
    if task is None:
        return out + (jnp.asarray(jnp.inf, q.dtype),) if clearance else out
    r, Jr, dmin = collision_task.rows(chain, task, q, True)
    out = (jnp.concatenate([out[0], r]), jnp.concatenate([out[1], Jr.astype(out[1].dtype)])) \
        + tuple(out[2:])
    return out + (dmin,) if clearance else out


def _pose_residual_jacobian(chain, cfg, metric, q, Tt, closed_form: bool):
    if not is_whole_body(cfg):
        if closed_form:
            return lm.residual_jacobian(chain, q, Tt, cfg.ee)
        e, Je, T, J6 = error_jacobian(metric, chain, q, Tt, cfg.ee)
        return e, Je, T, J6, None, None
    k = len(tips(cfg))
    es, Js, Ts, J6s, pe2, th2 = [], [], [], [], [], []
    for i, (p, ee) in enumerate(zip(_parts(metric, k), tips(cfg))):
        if closed_form:
            e, Je, T, J6, a, b = lm.residual_jacobian(chain, q, Tt[i], ee)
            pe2.append(a)
            th2.append(b)
        else:
            e, Je, T, J6 = error_jacobian(p, chain, q, Tt[i], ee)
        es.append(e)
        Js.append(Je)
        Ts.append(T)
        J6s.append(J6)
    if cfg.com:
        frame = Tt[k]
        (r, c), (Jr, Jc) = _com_jac(chain, q, frame)
        es.append(r)
        Js.append(Jr)
        Ts.append(_com_pose(c))
        J6s.append(jnp.concatenate([Jc, jnp.zeros_like(Jc)]))
        if closed_form:
            pe2.append(dsum(r * r))
            th2.append(jnp.zeros((), q.dtype))
    out = (jnp.concatenate(es), jnp.concatenate(Js), jnp.stack(Ts), jnp.stack(J6s))
    if closed_form:
        return out + (jnp.stack(pe2), jnp.stack(th2))
    return out + (None, None)


def _com_jac(chain, q, frame):
    """``((r, c), (dr/dq, dc/dq))``: the centre of mass and its Jacobian in closed form
    (:func:`jaxik.com.com_and_jacobian_lane`)."""
    c, Jc = com_and_jacobian_lane(chain, q)
    return (_com_rows(c, frame), c), (jnp.diagonal(frame[:3, :3])[:, None] * Jc, Jc)


def reached(cfg, parts, T, Tt, dtype, closed=None):
    """Whether the frames ``T`` meet the success criterion for targets ``Tt`` (module
    docstring). ``closed = (pe2, th2)``: the closed form's squared errors, used by the geodesic
    criterion against the same margined tolerances (an exact shortcut of the full test)."""
    if not is_whole_body(cfg):
        if closed is not None and cfg.criterion == "geodesic":
            tp, tr = _margins(cfg, Tt[:3, 3], dtype)
            pe2, th2 = closed
            return (pe2 <= tp * tp) & (th2 <= tr * tr)
        return pose_criterion(cfg.criterion, T, Tt, cfg.pos_tol, cfg.rot_tol, parts)
    k = len(tips(cfg))
    if closed is not None and cfg.criterion == "geodesic":
        tp, tr = _margins(cfg, Tt[:, :3, 3], dtype)
        pe2, th2 = closed
        ok = jnp.all((pe2 <= tp * tp) & (th2 <= tr * tr))
    else:
        ok = jnp.all(pose_criterion(cfg.criterion, T[:k], Tt[:k], cfg.pos_tol, cfg.rot_tol,
                                    parts))
        if cfg.com:
            r = _com_rows(T[k, :3, 3], Tt[k])
            tp, _ = _margins(cfg, Tt[k, :3, 3], dtype)
            ok = ok & (dsum(r * r) <= tp * tp)
    return ok


def _margins(cfg, p_target, dtype):
    tp, tr = margined_tolerances(jnp.asarray(cfg.pos_tol, dtype),
                                 jnp.asarray(cfg.rot_tol, dtype), p_target, dtype)
    return jnp.maximum(tp, 0.0), jnp.maximum(tr, 0.0)


def errors(cfg, T, Tt):
    """``(pos_err, rot_err)``: the true pose errors, the largest over the tips (and the
    distance over the constrained centre-of-mass components) for a whole-body task."""
    if not is_whole_body(cfg):
        return pose_errors(T, Tt)
    k = len(tips(cfg))
    pos, rot = pose_errors(T[:k], Tt[:k])
    pos, rot = jnp.max(pos), jnp.max(rot)
    if cfg.com:
        r = _com_rows(T[k, :3, 3], Tt[k])
        pos = jnp.maximum(pos, jnp.sqrt(dsum(r * r)))
    return pos, rot
