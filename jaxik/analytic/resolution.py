"""Optimal redundancy resolution (ORR) of the PR2 arm (thesis 4.1, 4.2.4, 4.2.5).

The end-effector stays at the target while the redundant parameters move to minimise a
joint-space objective ``g(theta)`` (default the weighted mid-range distance of eq. 4.67):

* **fixed base** (``mode="fixed"``, 4.2.4.1): ``phi = theta0`` (the shoulder pan); each
  iteration takes the optimal step (4.72) ``dphi* = -sum w_i b_i (theta_i - theta_mi) /
  sum w_i b_i^2`` along the redundancy Jacobian ``b = d theta / d phi`` (for any other
  objective the same step from its gradient and Hessian, ``-b.grad g / b^T H b``), or with
  ``method="newton"`` the exact Newton step on ``h(phi) = g(theta(phi))`` (4.15-4.22, the
  second derivative by autodiff of the closed form);
* **free base** (``mode="free"``, 4.2.5): ``phi = (theta0, r, p_z, psi, tau)``: the wrist's
  cylindrical coordinates relative to the arm base and the base rotation; the joints are the
  arm's seven plus spine height, base x, y and rotation; the step is steepest descent with the
  optimal length (4.74) ``eta* = v^T W (theta - theta_m) / v^T W v``, ``v = 2 J J^T W (theta -
  theta_m)``.

Both clamp the step to the feasible interval of the joint position limits and, when
``max_step`` is given, of the speed limits (``|d theta_i| <= qdot_max_i dt``), 4.68-4.71, with
the safety factor ``k`` (4.14), re-solve the closed form at the new ``phi`` on the branch
nearest the current joints and stop when the objective falls by less than ``threshold``
(thesis 1e-4). Where the linearised step still leaves the limits (or the new ``phi`` has no
in-range solution), it is halved up to ``backtracks`` times; a step that does not lower the
objective is not taken. At the singularity ``theta2 = 0`` (where ``J`` is undefined) the thesis
moves ``phi`` by one degree; so does :func:`orr`.

Free-base joint order (``q (..., 11)``), as the bundled ``pr2_right_arm_free_base`` chain:
``base_x, base_y, base_rotation, torso_lift, 7 arm joints``; the shoulder sits at
``(b0, y0, h)`` in the base frame (:class:`FreeBase`: [MAGIKS] ``b0 = 0.05 m``, ``y0 = -l0 =
-0.188 m`` for the right arm, spine 0.80-1.14 m).
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..solvers.inputs import check_targets, orthonormalize
from .closed_form import (ArmParams, angle_diff, arm_params, bucket, check_frame, ik_branch,
                          midrange_weights_from, pad_rows, wrist_target)
from .free_base import (FreeBase, free_base_joints, free_base_start, free_descent, free_weights,
                        world_wrist)
from .jacobian import jacobian_single
from .permission import permission_set, step_interval
from .result import ORRHistory, ORRResult, ORRStatus, nearest, objective_parts, record

__all__ = ["orr", "ORRResult", "ORRHistory", "ORRStatus", "FreeBase", "free_base_start",
           "free_base_joints", "midrange_objective"]


def midrange_objective(lower, upper, weights):
    """``g(theta) = sum_i w_i (theta_i - theta_mi)^2`` (4.67) as a callable."""
    mid = 0.5 * (lower + upper)

    def g(theta):
        return jnp.sum(weights * (theta - mid) ** 2)
    return g


# ---------------------------------------------------------------------- fixed base
def _fixed_single(R, p, phi0, q_ref, has_ref, pbounds, P: ArmParams, g, k, threshold,
                  max_step, *, method, max_iters, backtracks):
    dt = p.dtype
    signs = jnp.arange(8)
    lim = P.limited

    def solve_all(phi):
        return jax.vmap(lambda b: ik_branch(R, p, phi, b, P))(signs)

    qs, _, ok = solve_all(phi0)
    w, mid = midrange_weights_from(P)
    d = angle_diff(qs, mid[None], lim)
    mid_cost = jnp.where(ok, jnp.sum(w * d * d, -1), jnp.inf)
    q_near, b_near, _ = nearest(qs, ok, q_ref, lim)
    b0 = jnp.where(has_ref, b_near, jnp.argmin(mid_cost))
    q0 = qs[b0]
    start_ok = jnp.any(ok)
    g0 = g(q0)
    M = max_iters
    nan = jnp.asarray(jnp.nan, dt)
    hist = ORRHistory(phi=jnp.full((M + 1,), nan).at[0].set(phi0),
                      q=jnp.full((M + 1, 7), nan).at[0].set(q0),
                      g=jnp.full((M + 1,), nan).at[0].set(g0),
                      step=jnp.full((M + 1,), nan).at[0].set(0.0))
    ms = jnp.broadcast_to(max_step, (7,))

    def jac(q):
        return jacobian_single(R, p, q, P)

    def h_of_phi(phi, branch):
        return g(ik_branch(R, p, phi, branch, P)[0])

    def body(s):
        phi, q, gv, branch, it, done, status, hist = s
        J = jac(q)
        gv_, grad, H = objective_parts(g, q)
        slope = jnp.dot(J, grad)
        curv = J @ H @ J
        if method == "newton":
            h1 = jax.grad(h_of_phi)(phi, branch)
            h2 = jax.grad(jax.grad(h_of_phi))(phi, branch)
            dstar = jnp.where(h2 > 0, -h1 / jnp.where(h2 > 0, h2, 1.0), -slope / curv)
        else:
            dstar = -slope / curv                                        # (4.72)
        singular = ~jnp.isfinite(dstar) | ~jnp.all(jnp.isfinite(J))
        Jf = jnp.where(jnp.isfinite(J), J, 0.0)
        dstar = jnp.where(singular, jnp.deg2rad(1.0), dstar)
        lo, hi = step_interval(q, Jf, P.lower, P.upper, lim, max_step=ms)  # (4.68)-(4.71)
        inside = (phi >= pbounds[:, 0]) & (phi <= pbounds[:, 1])
        lo = jnp.maximum(lo, jnp.max(jnp.where(inside, pbounds[:, 0], -jnp.inf)) - phi)
        hi = jnp.minimum(hi, jnp.min(jnp.where(inside, pbounds[:, 1], jnp.inf)) - phi)
        step = jnp.where((dstar >= lo) & (dstar <= hi), dstar,
                         jnp.where(dstar > hi, k * hi, k * lo))          # (4.14)
        steps = step * 0.5 ** jnp.arange(backtracks + 1, dtype=dt)

        def trial(st):
            qs_t, _, ok_t = solve_all(phi + st)
            qn, bn, found = nearest(qs_t, ok_t, q, lim)
            found = found & jnp.all(jnp.abs(angle_diff(qn, q, lim)) <= ms * (1 + 1e-9))
            return qn, bn, found

        qn_all, bn_all, found_all = jax.vmap(trial)(steps)
        j = jnp.argmax(found_all)
        found = found_all[j]
        qn, bn, st = qn_all[j], bn_all[j], steps[j]
        gn = g(qn)
        accept = found & (gn < gv)
        red = gv - gn
        it1 = it + 1
        phi_n = jnp.where(accept, phi + st, phi)
        q_n = jnp.where(accept, qn, q)
        g_n = jnp.where(accept, gn, gv)
        b_n = jnp.where(accept, bn, branch)
        new_status = jnp.where(~found, ORRStatus.NO_FEASIBLE_STEP,
                               jnp.where(~accept, ORRStatus.NO_DESCENT,
                                         jnp.where(red < threshold, ORRStatus.CONVERGED,
                                                   ORRStatus.MAX_ITERS)))
        stop = ~accept | (red < threshold) | (it1 >= M)
        n_taken = jnp.where(accept, it1, it)
        hist = record(hist, accept, it1, ORRHistory(phi=phi_n, q=q_n, g=g_n, step=st))
        return (phi_n, q_n, g_n, b_n, n_taken, stop, new_status.astype(jnp.int32), hist)

    def cond(s):
        return ~s[5]

    init = (phi0, q0, g0, b0, jnp.int32(0), ~start_ok | (M == 0),
            jnp.where(start_ok, ORRStatus.MAX_ITERS, ORRStatus.INVALID_START).astype(jnp.int32),
            hist)
    phi, q, gv, _, it, _, status, hist = jax.lax.while_loop(cond, body, init)
    return ORRResult(phi=phi, q=q, g=gv, iterations=it, status=status, history=hist)


# ---------------------------------------------------------------------- entry point
@partial(jax.jit, static_argnames=("mode", "objective", "method", "max_iters", "backtracks",
                                   "fb"))
def _orr_core(R, p, phi0, q_ref, has_ref, pbounds, P, k, threshold, max_step, *, mode,
              objective, method, max_iters, backtracks, fb):
    dt = p.dtype
    ms = max_step
    if mode == "fixed":
        if objective is None:
            w, mid = midrange_weights_from(P)
            g = lambda th: jnp.sum(w * angle_diff(th, mid, P.limited) ** 2)  # noqa: E731
        else:
            g = objective
        fn = lambda a, b, c, d, e, f: _fixed_single(  # noqa: E731
            a, b, c, d, e, f, P, g, k, threshold, ms, method=method, max_iters=max_iters,
            backtracks=backtracks)
        return jax.vmap(fn)(R, p, phi0, q_ref, has_ref, pbounds)
    if objective is None:
        w, mid = free_weights(P, fb, dt)
        lim = jnp.concatenate([jnp.asarray([True, True, False, True]), P.limited])
        g = lambda th: jnp.sum(w * angle_diff(th, mid, lim) ** 2)  # noqa: E731
    else:
        g = objective
    fn = lambda a, b, c, d, e: free_descent(  # noqa: E731
        a, b, c, d, e, P, fb, g, k, threshold, ms, max_iters=max_iters, backtracks=backtracks)
    return jax.vmap(fn)(R, p, phi0, q_ref, has_ref)


def _check_pos(v, name, allow_zero=False):
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not np.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return f


def orr(T, phi0, *, chain=None, mode: str = "fixed", objective: Callable | None = None,
        method: str = "steepest", q0=None, k: float = 0.9, threshold: float = 1e-4,
        max_iters: int = 20, max_speed=None, dt: float = 1.0, backtracks: int = 8,
        frame: str | None = None, base: FreeBase | None = None) -> ORRResult:
    """Optimal redundancy resolution of the PR2 arm (thesis 4.1, 4.2.4, 4.2.5; see the module
    doc).

    ``T (..., 4, 4)``: fixed base: the target pose (default ``frame="wrist"``, relative to the
    arm base, as :func:`jaxik.analytic.pr2.ik`); free base: the target in the world frame
    (default ``frame="gripper"``: the gripper pose; ``"wrist"``: the wrist pose). ``phi0``:
    fixed base the start shoulder-pan angle ``(...)`` (radians); free base ``(..., 5)`` =
    ``(theta0, r, p_z, psi, tau)`` (see :func:`free_base_start`). ``q0``: the joints whose
    nearest branch at ``phi0`` starts the descent (default the in-range branch with the
    smallest objective). ``objective``: a differentiable ``g(theta) -> scalar`` (default the
    mid-range distance (4.67) with ``w_i = (hi_i - lo_i)^-2``, 0 for unlimited joints and,
    free base, for the base position and rotation). ``method``: ``"steepest"`` (4.72 / 4.74)
    or ``"newton"`` (fixed base). ``k``: safety factor (4.14); ``threshold``: stop when the
    objective falls by less; ``max_speed`` (scalar or per joint, rad/s or m/s) with ``dt``:
    speed limits. Returns an :class:`ORRResult` (pure jax; the arrays carry the batch
    shape)."""
    if mode not in ("fixed", "free"):
        raise ValueError(f"mode must be 'fixed' or 'free', got {mode!r}")
    if method not in ("steepest", "newton") or (mode == "free" and method != "steepest"):
        raise ValueError(f"method must be 'steepest' or 'newton' (fixed base), got {method!r}")
    if objective is not None and not callable(objective):
        raise ValueError(f"objective must be a callable g(theta) -> scalar, got {objective!r}")
    for nm, v in (("max_iters", max_iters), ("backtracks", backtracks)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{nm} must be a non-negative integer, got {v!r}")
    k = _check_pos(k, "k")
    if k > 1:
        raise ValueError(f"k must be in (0, 1], got {k!r}")
    threshold = _check_pos(threshold, "threshold", allow_zero=True)
    dt_step = _check_pos(dt, "dt")
    fb = FreeBase() if base is None else base
    if not isinstance(fb, FreeBase):
        raise ValueError(f"base must be a jaxik.analytic.pr2.FreeBase, got {base!r}")
    frame = ("wrist" if mode == "fixed" else "gripper") if frame is None else frame
    check_frame(frame)
    n = 7 if mode == "fixed" else 11
    if mode == "fixed":
        R, p = wrist_target(T, chain=chain, frame=frame)
    else:
        Tj = jnp.asarray(check_targets(T, "T"))
        P0 = arm_params(chain, Tj.dtype)
        Tw = world_wrist(Tj, P0, frame)
        R, p = orthonormalize(Tw[..., :3, :3]), Tw[..., :3, 3]
    P = arm_params(chain, p.dtype)
    phi0 = jnp.asarray(phi0)
    if not (jnp.issubdtype(phi0.dtype, jnp.floating) or jnp.issubdtype(phi0.dtype, jnp.integer)):
        raise ValueError(f"phi0 must be real numbers, got dtype {phi0.dtype}")
    phi0 = phi0.astype(p.dtype)
    tail = () if mode == "fixed" else (5,)
    if phi0.shape[len(phi0.shape) - len(tail):] != tail:
        raise ValueError(f"phi0 must have shape (...{', 5' if tail else ''}) in {mode}-base "
                         f"mode, got {phi0.shape}")
    try:
        lead = jnp.broadcast_shapes(p.shape[:-1], phi0.shape[:phi0.ndim - len(tail)])
    except ValueError:
        raise ValueError(f"phi0 of shape {phi0.shape} does not broadcast against the targets' "
                         f"batch shape {p.shape[:-1]}") from None
    if q0 is None:
        q_ref = jnp.zeros(lead + (7,), p.dtype)
        has_ref = jnp.zeros(lead, bool)
    else:
        q_ref = jnp.asarray(q0, p.dtype)
        if q_ref.shape[-1:] != (7,):
            raise ValueError(f"q0 must have shape (..., 7) (arm joints), got {q_ref.shape}")
        q_ref = jnp.broadcast_to(q_ref, lead + (7,))
        has_ref = jnp.ones(lead, bool)
    if max_speed is None:
        ms = jnp.full((n,), jnp.inf, p.dtype)
    else:
        ms = jnp.asarray(max_speed, p.dtype)
        if ms.shape not in ((), (n,)) or not bool(jnp.all(ms > 0)):
            raise ValueError(f"max_speed must be a positive scalar or shape ({n},), got "
                             f"{max_speed!r}")
        ms = jnp.broadcast_to(ms * dt_step, (n,))
    Rb = jnp.broadcast_to(R, lead + (3, 3)).reshape(-1, 3, 3)
    pb = jnp.broadcast_to(p, lead + (3,)).reshape(-1, 3)
    phib = jnp.broadcast_to(phi0, lead + tail).reshape((-1,) + tail)
    if mode == "fixed":
        Tw = jnp.concatenate([jnp.concatenate([Rb, pb[..., None]], -1),
                              jnp.broadcast_to(jnp.asarray([[0, 0, 0, 1.0]], p.dtype),
                                               (Rb.shape[0], 1, 4))], -2)
        pbounds = permission_set(Tw, chain=chain).bounds
    else:
        pbounds = jnp.zeros((Rb.shape[0], 1, 2), p.dtype)
    n = Rb.shape[0]
    if n == 0:
        raise ValueError("T: no targets (empty batch)")
    B = bucket(n)
    args = [pad_rows(a, B) for a in (Rb, pb, phib, q_ref.reshape(-1, 7), has_ref.reshape(-1),
                                      pbounds)]
    res = _orr_core(*args, P, jnp.asarray(k, p.dtype), jnp.asarray(threshold, p.dtype), ms,
                    mode=mode, objective=objective, method=method, max_iters=int(max_iters),
                    backtracks=int(backtracks), fb=fb)
    res = jax.tree_util.tree_map(lambda a: a[:n], res)
    return jax.tree_util.tree_map(lambda a: a.reshape(lead + a.shape[1:]), res)

