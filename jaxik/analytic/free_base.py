"""Free-base mode of the PR2 arm's optimal redundancy resolution (thesis 4.2.5, A.1, A.2,
A.9-A.12): the redundant parameters ``phi = (theta0, r, p_z, psi, tau)`` (shoulder pan, the
wrist's cylindrical coordinates relative to the shoulder, base rotation), the closed form of the
11 joints they give, and the descent with the optimal step (4.74).

Joint order ``q (11,)`` as the bundled ``pr2_right_arm_free_base`` chain: ``base_x, base_y,
base_rotation, torso_lift, 7 arm joints``. The shoulder sits at ``(b0, y0, h)`` in the base
frame (:class:`FreeBase`). The thesis's relative target (A.1, A.2) is this geometry written out
(its signs and its n/s/a names are inconsistent; the closed form here is checked against the
chain's forward kinematics). ``J = d theta / d phi (11, 5)`` comes from implicit
differentiation of the constraints (A.9) by autodiff (A.12 references an undefined term).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..solvers.inputs import check_targets
from .closed_form import (LIMIT_TOL, ArmParams, angle_diff, arm_params, check_frame, ik_branch,
                          inv_transform, midrange_weights_from, wrist_position)
from .jacobian import constraint_residuals
from .permission import step_interval
from .result import ORRHistory, ORRResult, ORRStatus, nearest, record, rot_z

__all__ = ["FreeBase", "free_base_joints", "free_base_jacobian", "free_base_start", "free_descent", "free_weights",
           "world_wrist"]


class FreeBase(NamedTuple):
    """Free-base geometry: shoulder at ``(b0, y0, h)`` in the base frame, spine height ``h`` in
    ``[h_lower, h_upper]``, base position within ``+-xy_limit`` (defaults: [MAGIKS] PR2
    right arm; the left arm has ``y0 = +0.188``)."""

    b0: float = 0.05
    y0: float = -0.188
    h_lower: float = 0.80
    h_upper: float = 1.14
    xy_limit: float = 10.0


def free_base_joints(phi, R_w, p_w, branch, P: ArmParams, fb: FreeBase):
    """The 11 joints ``(base_x, base_y, base_rotation, torso_lift, arm (7))`` of the
    free-base closed form at ``phi = (theta0, r, p_z, psi, tau)`` for the wrist pose
    ``(R_w, p_w)`` in the world frame, on arm branch ``branch``: ``(q (11,), exists,
    in_range)`` (single problem; differentiable in ``phi``)."""
    base, R_rel, p = _base_part(phi, R_w, p_w, fb)
    qa, ex, inr = ik_branch(R_rel, p, phi[0], branch, P)
    q = jnp.concatenate([base, qa])
    xy, h, r = base[:2], base[3], phi[1]
    base_ok = (jnp.abs(xy) <= fb.xy_limit).all() & (h >= fb.h_lower - LIMIT_TOL) & \
        (h <= fb.h_upper + LIMIT_TOL)
    return q, ex, inr & base_ok & (r > 0)


def _base_part(phi, R_w, p_w, fb: FreeBase):
    """``(base_x, base_y, base_rotation, torso_lift)`` and the arm's relative wrist pose
    ``(R_rel, p)`` at ``phi`` (smooth in ``phi``)."""
    r, pz, psi, tau = phi[1], phi[2], phi[3], phi[4]
    p = jnp.stack([r * jnp.sin(psi), r * jnp.cos(psi), pz])
    Rz = rot_z(tau)
    shoulder = p_w - Rz @ p
    off = Rz @ jnp.stack([jnp.asarray(fb.b0, p.dtype), jnp.asarray(fb.y0, p.dtype),
                          jnp.zeros((), p.dtype)])
    base = jnp.concatenate([shoulder[:2] - off[:2], tau[None], shoulder[2:3]])
    return base, Rz.T @ R_w, p


def free_base_jacobian(phi, q, R_w, p_w, P: ArmParams, fb: FreeBase):
    """``J = d q / d phi (11, 5)`` at the free-base solution ``q`` (A.9-A.12): the base rows
    by autodiff of their explicit form, the arm rows by implicit differentiation of the arm
    constraints (A.3) with ``theta0 = phi1`` and the relative wrist pose a function of
    ``phi``: ``J_arm = -E^-1 F``."""
    Jb = jax.jacfwd(lambda f: _base_part(f, R_w, p_w, fb)[0])(phi)

    def e(f, th):
        _, R_rel, p = _base_part(f, R_w, p_w, fb)
        return constraint_residuals(f[0], th, R_rel, p, P.a0, P.d2, P.d4)

    E = jax.jacfwd(e, argnums=1)(phi, q[5:])
    F = jax.jacfwd(e, argnums=0)(phi, q[5:])
    Ja = -jnp.linalg.solve(E, F)
    e1 = jnp.zeros((1, 5), phi.dtype).at[0, 0].set(1.0)
    return jnp.concatenate([Jb, e1, Ja])


def _free_limits(P: ArmParams, fb: FreeBase, dt):
    lo = jnp.concatenate([jnp.asarray([-fb.xy_limit, -fb.xy_limit, -np.pi, fb.h_lower], dt),
                          P.lower])
    hi = jnp.concatenate([jnp.asarray([fb.xy_limit, fb.xy_limit, np.pi, fb.h_upper], dt),
                          P.upper])
    lim = jnp.concatenate([jnp.asarray([True, True, False, True]), P.limited])
    return lo, hi, lim


def free_descent(R_w, p_w, phi0, q_ref, has_ref, P: ArmParams, fb: FreeBase, g, k, threshold,
                 max_step, *, max_iters, backtracks):
    dt = p_w.dtype
    lo_f, hi_f, lim_f = _free_limits(P, fb, dt)
    branches = jnp.arange(8)

    def solve_all(phi):
        return jax.vmap(lambda b: free_base_joints(phi, R_w, p_w, b, P, fb))(branches)

    qs, _, ok = solve_all(phi0)
    _, b_near, _ = nearest(qs[:, 4:], ok, q_ref, P.limited)
    gs = jnp.where(ok, jax.vmap(g)(qs), jnp.inf)
    b0 = jnp.where(has_ref, b_near, jnp.argmin(gs))
    q0 = qs[b0]
    start_ok = jnp.any(ok)
    g0 = g(q0)
    M = max_iters
    nan = jnp.asarray(jnp.nan, dt)
    hist = ORRHistory(phi=jnp.full((M + 1, 5), nan).at[0].set(phi0),
                      q=jnp.full((M + 1, 11), nan).at[0].set(q0),
                      g=jnp.full((M + 1,), nan).at[0].set(g0),
                      step=jnp.full((M + 1, 5), nan).at[0].set(0.0))
    ms = jnp.broadcast_to(max_step, (11,))

    def body(s):
        phi, q, gv, branch, it, done, status, hist = s
        J = free_base_jacobian(phi, q, R_w, p_w, P, fb)
        grad = jax.grad(g)(q)
        H = jax.hessian(g)(q)
        direction = -(J.T @ grad)                  # dphi = eta * direction
        v = J @ (J.T @ grad)                       # d theta = -eta v
        eta_star = jnp.dot(v, grad) / (v @ H @ v)  # (4.74)
        eta_star = jnp.where(jnp.isfinite(eta_star) & (eta_star > 0), eta_star, 0.0)
        direction = jnp.where(jnp.isfinite(direction), direction, 0.0)  # singular J: stop
        v = jnp.where(jnp.isfinite(v), v, 0.0)
        lo, hi = step_interval(q, -v, lo_f, hi_f, lim_f, max_step=ms)
        hi = jnp.maximum(hi, 0.0)
        eta = jnp.where(eta_star <= hi, eta_star, k * hi)
        etas = eta * 0.5 ** jnp.arange(backtracks + 1, dtype=dt)

        def trial(e):
            qs_t, _, ok_t = solve_all(phi + e * direction)
            qn, bn, found = nearest(qs_t, ok_t, q, lim_f)
            found = found & jnp.all(jnp.abs(angle_diff(qn, q, lim_f)) <= ms * (1 + 1e-9))
            return qn, bn, found

        qn_all, bn_all, found_all = jax.vmap(trial)(etas)
        j = jnp.argmax(found_all)
        found = found_all[j] & (eta > 0)
        qn, bn, st = qn_all[j], bn_all[j], etas[j] * direction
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

    init = (phi0, q0, g0, b0, jnp.int32(0), ~start_ok | (M == 0),
            jnp.where(start_ok, ORRStatus.MAX_ITERS, ORRStatus.INVALID_START).astype(jnp.int32),
            hist)
    phi, q, gv, _, it, _, status, hist = jax.lax.while_loop(lambda s: ~s[5], body, init)
    return ORRResult(phi=phi, q=q, g=gv, iterations=it, status=status, history=hist)


def free_weights(P: ArmParams, fb: FreeBase, dt):
    w, mid = midrange_weights_from(P)
    span = fb.h_upper - fb.h_lower
    wf = jnp.concatenate([jnp.asarray([0.0, 0.0, 0.0, 1.0 / span ** 2], dt), w])
    mf = jnp.concatenate([jnp.asarray([0.0, 0.0, 0.0, 0.5 * (fb.h_lower + fb.h_upper)], dt), mid])
    return wf, mf


def world_wrist(T, P: ArmParams, frame):
    """Free base: ``frame="gripper"`` (default) -> the wrist in the world frame."""
    if frame == "gripper":
        T = T @ inv_transform(P.tool)
    return T


def free_base_start(T, q_arm, tau, *, chain=None, base: FreeBase | None = None,
                    frame: str = "gripper"):
    """A start ``phi0 = (theta0, r, p_z, psi, tau) (..., 5)`` for the free-base mode (4.2.5
    steps 2-7): the arm posture ``q_arm (..., 7)`` gives ``theta0`` and the wrist's
    cylindrical coordinates relative to the shoulder; ``p_z`` is moved (if needed) so that the
    spine height ``h = z_wrist - p_z`` lies in its range (4.75); ``tau`` the base rotation."""
    fb = FreeBase() if base is None else base
    check_frame(frame)
    T = jnp.asarray(check_targets(T, "T"))
    P = arm_params(chain, T.dtype)
    q_arm = jnp.asarray(q_arm, T.dtype)
    if q_arm.shape[-1:] != (7,):
        raise ValueError(f"q_arm must have shape (..., 7), got {q_arm.shape}")
    Tw = world_wrist(T, P, frame)
    p = wrist_position(q_arm, P.a0, P.d2, P.d4)
    zw = Tw[..., 2, 3]
    h = jnp.clip(zw - p[..., 2], fb.h_lower, fb.h_upper)
    pz = zw - h
    r = jnp.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2)
    psi = jnp.arctan2(p[..., 0], p[..., 1])
    tau = jnp.asarray(tau, T.dtype)
    return jnp.stack(jnp.broadcast_arrays(q_arm[..., 0], r, pz, psi, tau), -1)
