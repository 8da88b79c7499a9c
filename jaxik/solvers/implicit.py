"""Derivatives of IK solutions by the implicit function theorem.

A solved target satisfies ``e(q*, T, chain) = 0`` with ``e = metric(fk(chain, q, ee), T)``,
the residual the solver drove to zero (for :data:`jaxik.DEFAULT_CONFIG` the pose residual
``(p - p_d, log(R R_d^T))``, ``DiCaCo+ReOrVe(IDTY)``). Differentiating that identity gives
(thesis eqs. 3.59-3.61)::

    J_e dq + J_t dT + J_c dchain = 0   =>   dq = -J_e^+ (J_t dT + J_c dchain)

with ``J_e = de/dq`` the error Jacobian, ``J_t = de/dT`` the task Jacobian and ``J_c`` the
derivative of the residual w.r.t. the chain's array parameters (base, tool, joint transforms),
all by autodiff through forward kinematics. For a non-redundant chain at a regular
configuration ``J_e`` is invertible and this is the exact derivative of the (locally unique)
solution. For a redundant chain the solutions form a manifold and ``J_e^+`` picks the
minimum-norm tangent: the joint motion a least-squares (pseudo-inverse) step would make to
follow the moving target, with no self-motion added.

:func:`implicit_solve` wraps any solve in a ``jax.custom_vjp`` with that rule, so
``jax.grad``, ``jax.vjp`` and ``jax.jacrev`` of the solve work, under ``jit`` and ``vmap``;
the iterations are never differentiated: the backward pass costs one error Jacobian, one small
SVD and one reverse pass of forward kinematics per lane. Forward mode (``jax.jvp``,
``jax.jacfwd``) is not defined for a ``custom_vjp``; :func:`solution_jacobian` gives the whole
derivative w.r.t. the target in closed form.

* Only ``q`` carries a derivative. The error fields (``pos_err``, ``rot_err``,
  ``residual_norm``) are about zero on solved lanes and count as constants (their cotangents
  are ignored); the integer and boolean fields have none.
* Unsolved lanes (``success`` False: not reached, out of range where required, invalid
  targets) get zero derivatives: ``result.success`` is the flag saying which lanes carry one.
  No NaN reaches the derivative of any lane (the unsolved lanes' inputs are replaced before
  differentiation, the "double where" guard).
* At a singular configuration the derivative does not exist in the directions ``J_e`` loses;
  singular values below :func:`rcond` times the largest are dropped (the least-squares
  minimum-norm answer, finite). :func:`solution_jacobian` returns the derivative together
  with a flag for lanes where it is exactly determined (solved and not singular).
* Joint limits are not part of the rule: a solution resting on a limit moves as if the limit
  were absent. The same holds for a collision constraint (``collision=``,
  :mod:`jaxik.solvers.collision_task`): where its hinge rows are zero at the solution (every
  pair ``activation`` past the margin) the derivative is exact; where a row is active, the
  derivative is still the pose task's, as if the obstacle were absent.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from typing import NamedTuple

from ..kinematics import ee_pose_lane, jacobian_lane
from ..memo import count_trace
from . import frames
from .config import make_config
from .lm import DEFAULT_CONFIG
from .residual import resolve_metric

__all__ = ["implicit_solve", "solution_jacobian", "rcond"]

#: incremented each time the backward pass's core is traced (tests assert no recompiles)


def rcond(dtype) -> float:
    """Relative cutoff of the singular values of ``J_e``: ``sqrt(eps)`` of ``dtype``
    (1.5e-8 in float64, 3.5e-4 in float32)."""
    return float(np.sqrt(np.finfo(np.dtype(dtype)).eps))


def _skew(w):
    z = jnp.zeros((), w.dtype)
    return jnp.stack([jnp.stack([z, -w[2], w[1]]), jnp.stack([w[2], z, -w[0]]),
                      jnp.stack([-w[1], w[0], z])])


def _twist(T, dT):
    """The world-frame twist ``(v, w)`` of a tangent ``dT`` of the pose ``T``: ``v = dp``,
    ``[w]x`` the skew part of ``dR R^T`` (exact for a tangent of a rigid motion; the
    projection onto those otherwise)."""
    A = dT[:3, :3] @ T[:3, :3].T
    S = 0.5 * (A - A.T)
    return jnp.concatenate([dT[:3, 3], jnp.stack([S[2, 1], S[0, 2], S[1, 0]])])


def _pose_sensitivities(metric, Ta, Tt):
    """``(M_a, M_t)`` (m, 6): how the residual ``metric(Ta, Tt)`` moves with a twist of the
    actual and of the target pose (``R -> (I + [w]x) R``, ``p -> p + v``: first order in the
    twist, the derivative of the exact motion at zero)."""
    def moved(T, d):
        R = T[:3, :3] + _skew(d[3:]) @ T[:3, :3]
        return T.at[:3, :3].set(R).at[:3, 3].add(d[:3])

    def f(d):
        return metric(moved(Ta, d[:6]), moved(Tt, d[6:]))
    M = jax.jacfwd(f)(jnp.zeros((12,), Ta.dtype))
    return M[:, :6], M[:, 6:]


def _lane_parts(metric, chain, q, T, ee):
    """``(J_e, M_t)`` of one lane: the error Jacobian ``M_a J`` (eq. 3.61, ``J`` the geometric
    Jacobian) and the task Jacobian w.r.t. a twist of the target (eq. 3.60)."""
    J6, Ta = jacobian_lane(chain, q, ee)
    Ma, Mt = _pose_sensitivities(metric, Ta, T)
    return Ma @ J6, Ma, Mt, Ta


def _guard(q, T, ok):
    """Unsolved lanes' inputs replaced by finite ones (zero q, identity target)."""
    eye = jnp.eye(4, dtype=T.dtype)
    Ts = jnp.where(ok[:, None, None], T, eye)
    qs = jnp.where(ok[:, None], q, jnp.zeros((), q.dtype))
    return qs, Ts


def _svd_parts(J, dtype):
    """``(U, 1/s (dropped: 0), V^T, kept)`` of ``J (m, n)``; ``J^+ = V diag(1/s) U^T``."""
    U, s, Vt = jnp.linalg.svd(J, full_matrices=False)
    cut = rcond(dtype) * s[0]
    keep = (s > cut) & (s > 0)
    sinv = jnp.where(keep, 1.0 / jnp.where(keep, s, 1.0), 0.0)
    return U, sinv, Vt, keep


@partial(jax.jit, static_argnames=("ee",))
def _cotangent_core(metric, chain, q, ok, T, g, *, ee: int):
    """``(g_chain, g_T)``: the transpose of ``(dchain, dT) -> dq = -J_e^+ (J_t dT + J_c
    dchain)`` applied to ``g (N, dof)``; zero from lanes where ``ok`` is False."""
    count_trace("solvers.implicit.cotangent")
    metric = resolve_metric(metric)
    qs, Ts = _guard(q, T, ok)
    g = jnp.where(ok[:, None], g, jnp.zeros((), g.dtype)).astype(q.dtype)

    def one(qi, Ti, gi):
        Je, Ma, Mt, Ta = _lane_parts(metric, chain, qi, Ti, ee)
        U, sinv, Vt, _ = _svd_parts(Je, q.dtype)
        u = U @ (sinv * (Vt @ gi))                  # (J_e^+)^T g
        zero = jnp.zeros((4, 4), Ti.dtype)
        cot_a = jax.vjp(lambda d: _twist(Ta, d), zero)[1](-(Ma.T @ u))[0]
        cot_t = jax.vjp(lambda d: _twist(Ti, d), zero)[1](-(Mt.T @ u))[0]
        return cot_a, cot_t
    cot_a, gT = jax.vmap(one)(qs, Ts, g)
    cot_a = jnp.where(ok[:, None, None], cot_a, jnp.zeros((), cot_a.dtype))
    gT = jnp.where(ok[:, None, None], gT, jnp.zeros((), gT.dtype))
    # the end-effector poses' cotangents pulled back to the chain (one reverse pass of FK)
    _, pull = jax.vjp(lambda c: jax.vmap(lambda qi: ee_pose_lane(c, qi, ee))(qs), chain)
    return pull(cot_a)[0], gT


class _Task(NamedTuple):
    """The static task of a whole-body solve (what :mod:`.frames` reads of a config)."""
    ee: object
    com: bool


def _moved_frames(task, Tt, d):
    """Targets ``Tt (F, 4, 4)`` moved by twists ``d (F, 6)`` (the centre-of-mass frame by
    its translation ``d[:3]`` only: its diagonal is the mask of the constrained axes)."""
    k = len(frames.tips(task))
    out = []
    for i in range(Tt.shape[0]):
        if i < k:
            R = Tt[i, :3, :3] + _skew(d[i, 3:]) @ Tt[i, :3, :3]
            out.append(Tt[i].at[:3, :3].set(R).at[:3, 3].add(d[i, :3]))
        else:
            out.append(Tt[i].at[:3, 3].add(d[i, :3]))
    return jnp.stack(out)


def _frame_cotangents(task, Ta, Tt, ga, gd):
    """The twists' cotangents ``ga``, ``gd`` (F, 6) of the actual and target frames as
    cotangents of the (F, 4, 4) arrays (:func:`_twist` transposed; the centre of mass by
    its translation)."""
    k = len(frames.tips(task))
    zero = jnp.zeros((4, 4), Tt.dtype)
    ca, ct = [], []
    for i in range(Tt.shape[0]):
        if i < k:
            ca.append(jax.vjp(lambda x: _twist(Ta[i], x), zero)[1](ga[i])[0])
            ct.append(jax.vjp(lambda x: _twist(Tt[i], x), zero)[1](gd[i])[0])
        else:
            ca.append(zero.at[:3, 3].set(ga[i, :3]))
            ct.append(zero.at[:3, 3].set(gd[i, :3]))
    return jnp.stack(ca), jnp.stack(ct)


def _frames_parts(metric, chain, task, q, Tt):
    """``(J_e, M_a, M_t, Ta)`` of one whole-body lane: the error Jacobian and how the
    residual moves with twists of the actual and target frames ((m, F, 6) each)."""
    Ta = frames.pose(chain, task, q)
    F = Tt.shape[0]

    def f(da, dt):
        return frames.residual_of_frames(task, metric, _moved_frames(task, Ta, da),
                                         _moved_frames(task, Tt, dt))
    z = jnp.zeros((F, 6), Tt.dtype)
    Ma, Mt = jax.jacfwd(f, argnums=(0, 1))(z, z)
    Je = jax.jacfwd(lambda x: frames.residual(chain, task, metric, x, Tt))(q)
    return Je, Ma, Mt, Ta


@partial(jax.jit, static_argnames=("task",))
def _frames_cotangent_core(metric, chain, q, ok, T, g, *, task):
    """:func:`_cotangent_core` of a whole-body task (targets ``T (N, F, 4, 4)``)."""
    count_trace("solvers.implicit.cotangent")
    metric = resolve_metric(metric)
    eye = frames.identity_target(task, T.dtype, (T.shape[0],))
    Ts = jnp.where(ok[:, None, None, None], T, eye)
    qs = jnp.where(ok[:, None], q, jnp.zeros((), q.dtype))
    g = jnp.where(ok[:, None], g, jnp.zeros((), g.dtype)).astype(q.dtype)

    def one(qi, Ti, gi):
        Je, Ma, Mt, Ta = _frames_parts(metric, chain, task, qi, Ti)
        U, sinv, Vt, _ = _svd_parts(Je, q.dtype)
        u = U @ (sinv * (Vt @ gi))
        ga = -jnp.tensordot(u, Ma, axes=1)
        gd = -jnp.tensordot(u, Mt, axes=1)
        return _frame_cotangents(task, Ta, Ti, ga, gd)
    cot_a, gT = jax.vmap(one)(qs, Ts, g)
    cot_a = jnp.where(ok[:, None, None, None], cot_a, jnp.zeros((), cot_a.dtype))
    gT = jnp.where(ok[:, None, None, None], gT, jnp.zeros((), gT.dtype))
    _, pull = jax.vjp(lambda c: jax.vmap(lambda qi: frames.pose(c, task, qi))(qs), chain)
    return pull(cot_a)[0], gT


def implicit_solve(forward, chain, T, aux, *, metric, ee, com: bool = False):
    """``forward(chain, T, aux)`` (an :class:`~jaxik.IKResult` over the lanes of ``T``
    (N, 4, 4)) with the implicit-function derivative of its ``q`` w.r.t. ``T`` and the
    chain's array leaves (module docstring), as a ``jax.custom_vjp``; ``aux`` (start
    configurations, config arrays, seeds, ...) gets a zero cotangent. ``metric``, ``ee``,
    ``com``: the residual the solve drove to zero (a tuple ``ee`` or ``com``: a whole-body
    task, :mod:`jaxik.solvers.frames`, whose targets are ``(N, F, 4, 4)`` stacks; the
    centre-of-mass target's cotangent is that of the stack's translation entries). The forward solve runs on primal values only (its
    iterations are never differentiated); the backward pass is one jitted program."""
    # aux and the metric travel as flat leaves: their cotangents are never rebuilt into a
    # config, whose constructor would check them as hyperparameters
    leaves, treedef = jax.tree_util.tree_flatten((aux, metric))
    whole = isinstance(ee, tuple) or bool(com)   # targets (N, F, 4, 4): mod:`.frames`

    def call(chain, T, leaves):
        return forward(chain, T, jax.tree_util.tree_unflatten(treedef, leaves)[0])

    def run_fwd(chain, T, leaves):
        res = call(chain, T, leaves)
        return res, (chain, T, res.q, res.success, leaves)

    def run_bwd(saved, ct):
        chain, T, q, ok, lv = saved
        met = jax.tree_util.tree_unflatten(treedef, lv)[1]
        if whole:
            g_chain, g_T = _frames_cotangent_core(met, chain, q, ok, T, ct.q,
                                                  task=_Task(ee, bool(com)))
        else:
            g_chain, g_T = _cotangent_core(met, chain, q, ok, T, ct.q, ee=ee)
        g_chain = jax.tree_util.tree_map(lambda c, x: c.astype(jnp.result_type(x)), g_chain,
                                         chain)
        return g_chain, g_T.astype(T.dtype), [None] * len(lv)

    run = jax.custom_vjp(call)
    run.defvjp(run_fwd, run_bwd)
    return run(chain, T, list(leaves))


@partial(jax.jit, static_argnames=("ee",))
def _jacobian_core(metric, chain, q, ok, T, *, ee: int):
    metric = resolve_metric(metric)
    qs, Ts = _guard(q, T, ok)

    def one(qi, Ti):
        Je, _, Mt, _ = _lane_parts(metric, chain, qi, Ti, ee)
        U, sinv, Vt, keep = _svd_parts(Je, q.dtype)
        D = -(Vt.T * sinv) @ (U.T @ Mt)
        # determined iff J_e keeps every direction the target can move the residual in
        st = jnp.linalg.svd(Mt, compute_uv=False)
        rank_t = jnp.sum(st > rcond(q.dtype) * st[0])
        return D, jnp.sum(keep) >= rank_t
    D, full = jax.vmap(one)(qs, Ts)
    return jnp.where(ok[:, None, None], D, 0.0), ok & full


def solution_jacobian(chain, result, T_target, config=None):
    """``(D, determined)``: ``D (..., dof, 6)`` the derivative of ``result.q`` w.r.t. a twist
    ``(v, w)`` of the target (linear part first, world frame: ``T -> [exp(w) R, p + v]``),
    ``-J_e^+ J_t`` (zero on unsolved lanes), and ``determined (...,)``: the lane is solved and
    ``J_e`` is not singular in any direction the target moves the residual in (elsewhere
    ``D`` is the least-squares minimum-norm answer). ``config``: the one the result was
    solved with (default :data:`jaxik.DEFAULT_CONFIG`); its metric and ``ee`` define the
    residual. ``T_target (..., 4, 4)`` as passed to the solve."""
    cfg = DEFAULT_CONFIG if config is None else make_config(config)
    if isinstance(cfg.ee, tuple) or cfg.com:
        raise ValueError("config: solution_jacobian takes a one-end-effector config; for a "
                         "whole-body task (several tips, com) use jax.jacrev of jaxik.solve")
    T = jnp.asarray(T_target)
    q = jnp.asarray(result.q)
    if T.shape[-2:] != (4, 4) or T.shape[:-2] != q.shape[:-1]:
        raise ValueError(f"T_target must have shape {q.shape[:-1] + (4, 4)} (the result's "
                         f"leading shape + (4, 4)), got {tuple(T.shape)}")
    lead = q.shape[:-1]
    n = int(np.prod(lead)) if lead else 1
    T = T.astype(q.dtype)
    D, full = _jacobian_core(cfg.metric, chain, q.reshape(n, -1), jnp.asarray(
        result.success).reshape(n), T.reshape(n, 4, 4), ee=cfg.ee)
    return D.reshape(lead + D.shape[1:]), full.reshape(lead)
