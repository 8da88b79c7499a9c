"""The one iteration driver: every solver config runs through the same lane functions.

A lane (one target) carries a :class:`LaneState`; :func:`init_lane` evaluates the start,
:func:`step_lane` makes one iteration (the configured rule's step from the accepted state,
the residual and Jacobian from the configured provider, :class:`~jaxik.solvers.problem.Problem`,
acceptance, damping, the stall exit), :func:`run_lane` iterates it in a ``lax.while_loop``
until the success criterion holds, the maximum number of iterations (MNI, thesis 6.1.9) is
used up, the stall exit ends the trial or a numerical failure occurs, and
:func:`finalize_lane` / :func:`lane_result` turn the state into an :class:`IKResult`. A lane
that has finished is frozen (its state is selected unchanged), so under ``vmap`` the result of
a target does not depend on the other targets of the batch. ``run_lane`` can also stop after
a given number of further iterations and be resumed later from the returned state (the
multi-start runners of :mod:`jaxik.multistart` advance lanes in rounds); the result is the
same as one uninterrupted run. The restart pool's lanes start new trials inside their rounds
through ``step_lane(..., restart=...)``: the same iterations as ``init_lane`` + ``run_lane``.

All functions here act on a single target and are ``vmap``-ed by the callers.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..chain import Chain
from . import frames
from .config import SolverConfig
from .linalg import dsum
from .problem import Problem
from .result import IKResult, Status

__all__ = ["IKResult", "LaneState", "Status", "init_lane", "start_point", "step_lane", "run_lane",
           "finalize_lane", "lane_result", "solve_lane"]


class LaneState(NamedTuple):
    x: Any           # iterated (virtual) joints (n,)
    q: Any           # actual joints (n,)
    e: Any           # residual (m,)
    J: Any           # error Jacobian w.r.t. x (m, n)
    a: Any           # joint-map multipliers (n,; empty unless objectives or GWPI read them)
    T: Any           # end-effector pose (4, 4); a whole-body task's frames (F, 4, 4)
    J6: Any          # geometric Jacobian (6, n); (F, 6, n)
    merit: Any       # |e|^2 (+ penalties for the optimisation-based methods)
    ok: Any          # success criterion holds at this state
    lam: Any         # current damping factor
    gprev: Any       # GWPI: previous |a dg/dq| (n,; empty without GWPI)
    opt: Any         # optax state (or ())
    it: Any          # iterations done (int32)
    done: Any
    status: Any
    best_q: Any      # best configuration visited (feasible first, then lowest merit)
    best_merit: Any
    best_feas: Any
    slow: Any        # stall exit: iterations in a row without enough progress (int32)


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


def _target(T_target):
    """Whether the target is finite, and the target to iterate on (identity if not)."""
    valid = jnp.all(jnp.isfinite(T_target))
    return valid, jnp.where(valid, T_target, jnp.broadcast_to(jnp.eye(4, dtype=T_target.dtype),
                                                              T_target.shape))


def _start_x(P: Problem, q0):
    """The iterated joints of a start configuration (thesis 6.1.11): non-finite entries 0,
    mapped, limited revolute joints wrapped to their in-range representative
    (:meth:`Problem.wrap`), then clamped into the limits (``joint_limits="clamp"``): the same
    map as every step's (:func:`_propose`)."""
    q0 = jnp.where(jnp.isfinite(q0), q0, jnp.zeros_like(q0))
    x0 = P.wrap(P.jm.from_q(q0))
    if P.cfg.joint_limits == "clamp":
        x0 = jnp.where(P.mask, jnp.clip(x0, P.lo, P.hi), x0)
    return x0


def _fresh(P: Problem, valid, x0, ev) -> LaneState:
    """The state of a trial that starts at ``x0`` (evaluated: ``ev``)."""
    cfg, dtype = P.cfg, P.dtype
    q, a, e, J, T, J6, merit, ok, inr = ev
    if not P.keeps_pose:  # only objectives look at the pose and geometric Jacobian
        T, J6 = jnp.zeros((0,), dtype), jnp.zeros((0,), dtype)
    if not P.keeps_a:
        a = jnp.zeros((0,), dtype)
    gprev = jnp.zeros((q.shape[0] if P.keeps_gprev else 0,), dtype)
    opt = P.tx.init(x0) if P.tx is not None else ()
    feas = inr | (not P.require)
    done = ok | ~valid | (cfg.max_iters <= 0)
    status = jnp.where(~valid, Status.INVALID_TARGET,
                       jnp.where(ok, Status.SUCCESS,
                                 jnp.where(done, Status.MAX_ITERATIONS, Status.RUNNING)))
    i32 = jnp.int32
    return LaneState(x=x0, q=q, e=e, J=J, a=a, T=T, J6=J6, merit=merit, ok=ok,
                     lam=jnp.asarray(cfg.damping_factor, dtype),
                     gprev=gprev, opt=opt, it=jnp.zeros((), i32),
                     done=done, status=jnp.asarray(status, i32), best_q=q, best_merit=merit,
                     best_feas=feas, slow=jnp.zeros((), i32))


def _propose(P: Problem, s: LaneState, Tt):
    """The candidate of the next iteration: the rule's step from the accepted state, mapped
    back, wrapped and clamped; plus the rule's updated state."""
    dx, gprev, opt = P.step(s, Tt)
    xc = P.wrap(P.jm.normalize(s.x + dx))
    if P.cfg.joint_limits == "clamp":
        xc = jnp.where(P.mask, jnp.clip(xc, P.lo, P.hi), xc)
    return xc, gprev, opt


#: the fields a step's acceptance decides (the candidate's or the previous ones)
_STEP_FIELDS = ("x", "q", "e", "J", "a", "T", "J6", "merit", "ok", "gprev", "opt")
#: the fields every iteration updates (damping, counters, status, the best visited)
_LOOP_FIELDS = ("lam", "it", "done", "status", "best_q", "best_merit", "best_feas", "slow")


def _advance(P: Problem, s: LaneState, xc, gprev, opt, ev, restart=None) -> LaneState:
    """The state after evaluating candidate ``xc`` (``ev``): acceptance, damping, the best
    configuration visited, the stall exit and the end of the iterations. A lane that is done
    comes back unchanged. ``restart = (fresh, valid)``: where ``fresh``, the state of a new
    trial at ``xc`` instead (:func:`_fresh`; ``valid``: its target and start are finite).
    The candidate's arrays are selected once (accepted, or a new trial), not once per case."""
    cfg = P.cfg
    q, a, e, J, T, J6, merit, ok, inr = ev
    if not P.keeps_pose:
        T, J6 = s.T, s.J6
    if not P.keeps_a:
        a = s.a
    mni = jnp.asarray(cfg.max_iters, jnp.int32)
    finite = jnp.isfinite(merit) & jnp.all(jnp.isfinite(xc)) & jnp.all(jnp.isfinite(J))
    adaptive = cfg.effective_damping == "adaptive"
    G = cfg.damping_gain
    if cfg.accepts_steps:
        accept = finite & ((merit < s.merit) | ok)
        fail = jnp.zeros((), bool)
        grow = ~accept
    else:
        accept = finite
        fail = ~finite
        grow = ~(merit < s.merit)  # ADF without rejection
    if adaptive:
        lam = jnp.where(grow, jnp.minimum(s.lam * G, cfg.damping_max),
                        jnp.maximum(s.lam / G, cfg.damping_min))
    else:
        lam = s.lam
    it = s.it + 1
    feas = inr | (not P.require)
    better = accept & ((feas & ~s.best_feas) | ((feas == s.best_feas) &
                                                  (merit < s.best_merit)))
    okn = jnp.where(accept, ok, s.ok)
    if cfg.stall_exit:
        progress = accept & (merit < cfg.stall_ratio * s.merit)
        slow = jnp.where(progress, 0, s.slow + 1).astype(jnp.int32)
        stalled = slow >= cfg.stall_limit
        if adaptive:
            stalled = stalled | (lam >= cfg.damping_max)
        stalled = stalled & ~okn
    else:
        slow, stalled = s.slow, jnp.zeros((), bool)
    done = okn | fail | (it >= mni) | stalled
    status = jnp.where(okn, Status.SUCCESS,
                       jnp.where(fail, Status.NUMERICAL_FAILURE,
                                 jnp.where(stalled, Status.STALLED,
                                           jnp.where(it >= mni, Status.MAX_ITERATIONS,
                                                     Status.RUNNING)))).astype(jnp.int32)
    cand = dict(x=xc, q=q, e=e, J=J, a=a, T=T, J6=J6, merit=merit, ok=ok, gprev=gprev, opt=opt)
    loop = dict(lam=lam, it=it, done=done, status=status,
                best_q=jnp.where(better, q, s.best_q),
                best_merit=jnp.where(better, merit, s.best_merit),
                best_feas=jnp.where(better, feas, s.best_feas), slow=slow)
    take = accept & ~s.done
    if restart is not None:
        fresh, valid = restart
        F = _fresh(P, valid, xc, ev)
        take = take | fresh
        # a new trial's step fields are the candidate's, but for its own rule state
        cand = dict(cand, gprev=F.gprev, opt=F.opt) if not (P.keeps_gprev or P.tx) else \
            dict(cand, gprev=jnp.where(fresh, F.gprev, gprev),
                 opt=_select(fresh, F.opt, opt))
    kept = {k: getattr(s, k) for k in _STEP_FIELDS}
    out = _select(take, cand, kept)
    loop = _select(s.done, {k: getattr(s, k) for k in _LOOP_FIELDS}, loop)
    if restart is not None:
        loop = _select(fresh, {k: getattr(F, k) for k in _LOOP_FIELDS}, loop)
    return LaneState(**out, **loop)


# ---------------------------------------------------------------------- lane functions
def init_lane(chain: Chain, cfg: SolverConfig, T_target, q0) -> LaneState:
    """Initial state of one lane (start configuration ``q0``, thesis 6.1.11)."""
    P = Problem(chain, cfg, T_target.dtype)
    valid, Tt = _target(T_target)
    x0 = _start_x(P, q0)
    return _fresh(P, valid & jnp.all(jnp.isfinite(q0)), x0, P.evaluate(x0, Tt))


def start_point(chain: Chain, cfg: SolverConfig, q0, dtype):
    """The iterated joints a trial from start configuration ``q0`` begins at (what
    :func:`init_lane` evaluates): for ``step_lane(..., restart=(fresh, x0))``."""
    return _start_x(Problem(chain, cfg, dtype), q0)


def step_lane(chain: Chain, cfg: SolverConfig, T_target, s: LaneState,
              restart=None) -> LaneState:
    """One iteration of one lane; a lane that is done comes back unchanged.

    ``restart = (fresh, x0)``: where ``fresh`` is True the lane instead starts a new trial at
    ``x0`` (:func:`start_point` of the start configuration), with the one evaluation this
    iteration makes (the state :func:`init_lane` gives): the lane-refill runner
    (:mod:`jaxik.multistart.pool`) starts trials this way inside its rounds, so its trials are
    exactly the driver's."""
    P = Problem(chain, cfg, T_target.dtype)
    valid, Tt = _target(T_target)
    xc, gprev, opt = _propose(P, s, Tt)
    if restart is None:
        return _advance(P, s, xc, gprev, opt, P.evaluate(xc, Tt))
    fresh, x0 = restart
    xc = jnp.where(fresh, x0, xc)
    return _advance(P, s, xc, gprev, opt, P.evaluate(xc, Tt),
                    (fresh, valid & jnp.all(jnp.isfinite(x0))))


def run_lane(chain: Chain, cfg: SolverConfig, T_target, state: LaneState, n_iters=None):
    """Iterate one lane until done, or for at most ``n_iters`` further iterations."""
    mni = jnp.asarray(cfg.max_iters, jnp.int32)
    stop_at = mni if n_iters is None else jnp.minimum(mni, state.it + jnp.asarray(n_iters,
                                                                                 jnp.int32))

    def cond(s):
        return (~s.done) & (s.it < stop_at)

    return jax.lax.while_loop(cond, lambda s: step_lane(chain, cfg, T_target, s), state)


def finalize_lane(chain: Chain, cfg: SolverConfig, T_target, s: LaneState) -> IKResult:
    """Result of one lane: the successful configuration, otherwise the best one visited
    (feasible first, then lowest residual); :func:`lane_result`."""
    return lane_result(chain, cfg, T_target, jnp.where(s.ok, s.q, s.best_q), s.status, s.it)


def lane_result(chain: Chain, cfg: SolverConfig, T_target, q, status, iterations,
                dmin=None) -> IKResult:
    """The result at configuration ``q`` of one target, judged anew from forward kinematics:
    true pose errors and the success criterion (:mod:`jaxik.metrics.success`); ``status`` is
    the iterations' own (a failure keeps it; a success claimed by the iterations that the
    final check does not confirm becomes ``MAX_ITERATIONS``; a reached pose with a joint out of
    range ``OUT_OF_RANGE``). Unlimited revolute joints are returned in (-pi, pi]. An invalid
    target (non-finite: the entry points turn non-rigid targets into NaN ones under jit) gives
    ``status = INVALID_TARGET``, ``success = False`` and zero error fields. Every runner
    (the driver's lanes, the multi-start runners, the restart pool) reports through it.
    ``dmin``: the collision constraint's smallest distance at ``q`` where the caller judged
    it already (a screening pool's winners, :func:`jaxik.multistart.pool_lanes.judge_ends`),
    otherwise computed here."""
    dtype = T_target.dtype
    P = Problem(chain, cfg, dtype)
    valid, Tt = _target(T_target)
    if cfg.collision is not None and cfg.collision.retell:
        q, status, iterations = _pose_only(chain, cfg, P, Tt, valid, q, status, iterations)
    q = P.wrap_unlimited(q)
    T = frames.pose(chain, cfg, q)
    e = frames.residual(chain, cfg, P.metric, q, Tt)
    pos, rot = frames.errors(cfg, T, Tt)
    reached = frames.reached(cfg, P.parts, T, Tt, dtype) & valid
    inr = P.in_range(q)
    posed = reached & (inr | (not P.require))
    free = P.clear(frames.clearance(chain, cfg, q) if dmin is None else dmin)
    success = posed & free
    status = jnp.where(success, Status.SUCCESS,
                       jnp.where(status == Status.SUCCESS, Status.MAX_ITERATIONS, status))
    status = jnp.where(~success & reached & ~inr & ((status == Status.MAX_ITERATIONS) |
                                                    (status == Status.STALLED)),
                       Status.OUT_OF_RANGE, status)
    status = jnp.where(posed & ~free, Status.IN_COLLISION, status)
    status = jnp.where(valid, status, Status.INVALID_TARGET).astype(jnp.int32)
    zero = jnp.zeros((), dtype)
    i32 = jnp.int32
    return IKResult(q=q, success=success, reached=reached, in_range=inr,
                    iterations=jnp.asarray(iterations, i32),
                    pos_err=jnp.where(valid, pos, zero), rot_err=jnp.where(valid, rot, zero),
                    residual_norm=jnp.where(valid, jnp.sqrt(dsum(e * e)), zero),
                    status=status, trial=jnp.where(success, 0, -1).astype(i32),
                    n_trials=jnp.ones((), i32), stage=jnp.where(success, 0, -1).astype(i32))


def _pose_only(chain, cfg, P, Tt, valid, q, status, iterations):
    """A collision-constrained lane: the same solver without the constraint, from ``q`` (one
    trial), so that a target whose pose is reachable only in collision is told apart
    (:func:`lane_result` judges ``Status.IN_COLLISION`` at that configuration) from one not
    reached at all. Its configuration is taken only where it reaches the pose (and may turn
    out collision-free: then a success); elsewhere ``q`` and ``status`` stay. A lane whose
    pose is already reached starts done (one evaluation, no iteration)."""
    free_cfg = cfg.replace(collision=None)
    s = init_lane(chain, free_cfg, Tt, q)
    s = run_lane(chain, free_cfg, Tt, s._replace(done=s.done | ~valid))
    take = valid & s.ok
    return (jnp.where(take, s.q, q), status,
            jnp.where(take, iterations + s.it, iterations))


def solve_lane(chain: Chain, cfg: SolverConfig, T_target, q0) -> IKResult:
    """init + run + finalize for one target."""
    s = init_lane(chain, cfg, T_target, q0)
    s = run_lane(chain, cfg, T_target, s)
    return finalize_lane(chain, cfg, T_target, s)
