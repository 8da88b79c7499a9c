"""The one iteration driver: every update rule runs inside the same ``lax.while_loop``.

A lane (one target) carries a :class:`LaneState`; :func:`init_lane` evaluates the start,
:func:`run_lane` iterates until the success criterion holds, the maximum number of iterations
(MNI, thesis 6.1.9) is used up, or a numerical failure occurs, and :func:`finalize_lane`
turns the state into an :class:`IKResult`. A lane that has finished is frozen (its state is
selected unchanged), so under ``vmap`` the result of a target does not depend on the other
targets of the batch. ``run_lane`` can also stop after a given number of further iterations
and be resumed later from the returned state (the multi-start runners of
:mod:`jaxik.multistart` advance lanes in rounds); the result is the same as one uninterrupted run.

All functions here act on a single target and are ``vmap``-ed by the callers.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..chain import Chain
from ..kinematics import ee_pose_lane
from .config import SolverConfig
from .linalg import dsum
from .problem import Problem
from .residual import pose_criterion, pose_errors
from .result import IKResult, Status

__all__ = ["IKResult", "LaneState", "Status", "init_lane", "run_lane", "finalize_lane",
           "solve_lane"]


class LaneState(NamedTuple):
    x: Any           # iterated (virtual) joints (n,)
    q: Any           # actual joints (n,)
    e: Any           # residual (m,)
    J: Any           # error Jacobian w.r.t. x (m, n)
    a: Any           # joint-map multipliers (n,)
    T: Any           # end-effector pose (4, 4)
    J6: Any          # geometric Jacobian (6, n)
    merit: Any       # |e|^2 (+ penalties for the optimisation-based methods)
    ok: Any          # success criterion holds at this state
    lam: Any         # current damping factor
    gprev: Any       # GWPI: previous |a dg/dq| (n,)
    opt: Any         # optax state (or ())
    it: Any          # iterations done (int32)
    done: Any
    status: Any
    best_q: Any      # best configuration visited (feasible first, then lowest merit)
    best_merit: Any
    best_feas: Any


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


# ---------------------------------------------------------------------- lane functions
def init_lane(chain: Chain, cfg: SolverConfig, T_target, q0):
    """Initial state of one lane (start configuration ``q0``, thesis 6.1.11)."""
    dtype = T_target.dtype
    P = Problem(chain, cfg, dtype)
    valid = jnp.all(jnp.isfinite(T_target)) & jnp.all(jnp.isfinite(q0))
    Tt = jnp.where(valid, T_target, jnp.eye(4, dtype=dtype))
    q0 = jnp.where(jnp.isfinite(q0), q0, jnp.zeros_like(q0))
    if cfg.joint_limits == "clamp":
        q0 = jnp.where(P.mask, jnp.clip(q0, P.lo, P.hi), q0)
    x0 = P.wrap(P.jm.from_q(q0))
    q, a, e, J, T, J6, merit, ok, inr = P.evaluate(x0, Tt)
    if not P.keeps_pose:  # only objectives look at the pose and geometric Jacobian
        T, J6 = jnp.zeros((0,), dtype), jnp.zeros((0,), dtype)
    opt = P.tx.init(x0) if P.tx is not None else ()
    n = q0.shape[0]
    feas = inr | (not P.require)
    done = ok | ~valid | (cfg.max_iters <= 0)
    status = jnp.where(~valid, Status.INVALID_TARGET,
                       jnp.where(ok, Status.SUCCESS,
                                 jnp.where(done, Status.MAX_ITERATIONS, Status.RUNNING)))
    return LaneState(x=x0, q=q, e=e, J=J, a=a, T=T, J6=J6, merit=merit, ok=ok,
                     lam=jnp.asarray(cfg.damping_factor, dtype), gprev=jnp.zeros((n,), dtype),
                     opt=opt, it=jnp.zeros((), jnp.int32), done=done,
                     status=jnp.asarray(status, jnp.int32), best_q=q, best_merit=merit,
                     best_feas=feas)


def run_lane(chain: Chain, cfg: SolverConfig, T_target, state: LaneState, n_iters=None):
    """Iterate one lane until done, or for at most ``n_iters`` further iterations."""
    dtype = T_target.dtype
    P = Problem(chain, cfg, dtype)
    valid = jnp.all(jnp.isfinite(T_target))
    Tt = jnp.where(valid, T_target, jnp.eye(4, dtype=dtype))
    mni = jnp.asarray(cfg.max_iters, jnp.int32)
    stop_at = mni if n_iters is None else jnp.minimum(mni, state.it + jnp.asarray(n_iters,
                                                                                 jnp.int32))
    accepts = cfg.accepts_steps

    def cond(s):
        return (~s.done) & (s.it < stop_at)

    def body(s):
        dx, gprev, opt = P.step(s, Tt)
        xc = P.wrap(P.jm.normalize(s.x + dx))
        if cfg.joint_limits == "clamp":
            xc = jnp.where(P.mask, jnp.clip(xc, P.lo, P.hi), xc)
        q, a, e, J, T, J6, merit, ok, inr = P.evaluate(xc, Tt)
        if not P.keeps_pose:
            T, J6 = s.T, s.J6
        finite = jnp.isfinite(merit) & jnp.all(jnp.isfinite(xc)) & jnp.all(jnp.isfinite(J))
        if accepts:
            accept = finite & ((merit < s.merit) | ok)
            G = cfg.damping_gain
            if cfg.effective_damping == "adaptive":
                lam = jnp.where(accept, jnp.maximum(s.lam / G, cfg.damping_min),
                                jnp.minimum(s.lam * G, cfg.damping_max))
            else:
                lam = s.lam
            fail = jnp.zeros((), bool)
        else:
            accept = finite
            fail = ~finite
            if cfg.effective_damping == "adaptive":  # ADF without rejection
                G = cfg.damping_gain
                lam = jnp.where(merit < s.merit, jnp.maximum(s.lam / G, cfg.damping_min),
                                jnp.minimum(s.lam * G, cfg.damping_max))
            else:
                lam = s.lam
        cand = s._replace(x=xc, q=q, e=e, J=J, a=a, T=T, J6=J6, merit=merit, ok=ok,
                          gprev=gprev, opt=opt)
        new = _select(accept, cand, s)
        it = s.it + 1
        feas = inr | (not P.require)
        better = accept & ((feas & ~s.best_feas) | ((feas == s.best_feas) &
                                                      (merit < s.best_merit)))
        best_q = jnp.where(better, q, s.best_q)
        best_merit = jnp.where(better, merit, s.best_merit)
        best_feas = jnp.where(better, feas, s.best_feas)
        okn = new.ok
        done = okn | fail | (it >= mni)
        status = jnp.where(okn, Status.SUCCESS,
                           jnp.where(fail, Status.NUMERICAL_FAILURE,
                                     jnp.where(it >= mni, Status.MAX_ITERATIONS,
                                               Status.RUNNING))).astype(jnp.int32)
        # a finished lane never changes: without vmap the body does not run once cond is
        # False, and under vmap jax's while_loop batching selects the old carry for lanes
        # whose cond is False, so no explicit freeze is needed here
        return new._replace(lam=lam, it=it, done=done, status=status, best_q=best_q,
                            best_merit=best_merit, best_feas=best_feas)

    return jax.lax.while_loop(cond, body, state)


def finalize_lane(chain: Chain, cfg: SolverConfig, T_target, s: LaneState) -> IKResult:
    """Result of one lane: the successful configuration, otherwise the best one visited
    (feasible first, then lowest residual), with its true pose errors. Unlimited revolute
    joints are returned in (-pi, pi]. An invalid target (non-finite: the entry points turn
    non-rigid targets into NaN ones under jit) gives ``status = INVALID_TARGET``,
    ``success = False`` and zero error fields."""
    dtype = T_target.dtype
    P = Problem(chain, cfg, dtype)
    valid = jnp.all(jnp.isfinite(T_target))
    Tt = jnp.where(valid, T_target, jnp.eye(4, dtype=dtype))
    q = P.wrap_unlimited(jnp.where(s.ok, s.q, s.best_q))
    T = ee_pose_lane(chain, q, cfg.ee)
    e = P.metric(T, Tt)
    pos, rot = pose_errors(T, Tt)
    reached = pose_criterion(cfg.criterion, T, Tt, cfg.pos_tol, cfg.rot_tol, P.parts) & valid
    inr = P.in_range(q)
    success = reached & (inr | (not P.require))
    status = jnp.where(success, Status.SUCCESS,
                       jnp.where(s.status == Status.SUCCESS, Status.MAX_ITERATIONS, s.status))
    status = jnp.where(~success & reached & ~inr & (status == Status.MAX_ITERATIONS),
                       Status.OUT_OF_RANGE, status)
    status = jnp.where(valid, status, Status.INVALID_TARGET).astype(jnp.int32)
    zero = jnp.zeros((), dtype)
    i32 = jnp.int32
    return IKResult(q=q, success=success, reached=reached, in_range=inr, iterations=s.it,
                    pos_err=jnp.where(valid, pos, zero), rot_err=jnp.where(valid, rot, zero),
                    residual_norm=jnp.where(valid, jnp.sqrt(dsum(e * e)), zero),
                    status=status, trial=jnp.where(success, 0, -1).astype(i32),
                    n_trials=jnp.ones((), i32), stage=jnp.where(success, 0, -1).astype(i32))


def solve_lane(chain: Chain, cfg: SolverConfig, T_target, q0) -> IKResult:
    """init + run + finalize for one target."""
    s = init_lane(chain, cfg, T_target, q0)
    s = run_lane(chain, cfg, T_target, s)
    return finalize_lane(chain, cfg, T_target, s)
