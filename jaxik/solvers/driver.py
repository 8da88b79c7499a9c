"""The one iteration driver: every update rule runs inside the same ``lax.while_loop``.

A lane (one target) carries a :class:`LaneState`; :func:`init_lane` evaluates the start,
:func:`run_lane` iterates until the success criterion holds, the maximum number of iterations
(MNI, thesis 6.1.9) is used up, or a numerical failure occurs, and :func:`finalize_lane`
turns the state into an :class:`IKResult`. A lane that has finished is frozen (its state is
selected unchanged), so under ``vmap`` the result of a target does not depend on the other
targets of the batch. ``run_lane`` can also stop after a given number of further iterations
and be resumed later from the returned state (used by :func:`jaxik.solvers.solve_batch` for
rounds with host-side compaction); the result is the same as one uninterrupted run.

All functions here act on a single target and are ``vmap``-ed by the callers.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from .config import SolverConfig
from .joint_maps import JointMap
from .redundancy import Context, gwpi_weights
from .residual import (constrained_parts, error_jacobian, pose_criterion, pose_errors,
                       resolve_metric)
from .update_rules import (clamp_step, halley_step, inverse_step, least_squares_step,
                           manipulability_damping, newton_step, sdls_step, transpose_step)

__all__ = ["IKResult", "LaneState", "Status", "init_lane", "run_lane", "finalize_lane",
           "solve_lane"]


class Status:
    """Status codes of :attr:`IKResult.status`."""

    RUNNING = -1
    SUCCESS = 0            #: success criterion met (and joints in range where required)
    MAX_ITERATIONS = 1     #: MNI used up without reaching the target
    OUT_OF_RANGE = 2       #: target pose reached, but a limited joint is out of range
    NUMERICAL_FAILURE = 3  #: a step produced non-finite values; last finite state returned
    INVALID_TARGET = 4     #: non-finite target or start (seen only under a caller's jit)

    names = {0: "success", 1: "max_iterations", 2: "out_of_range", 3: "numerical_failure",
             4: "invalid_target", -1: "running"}


class IKResult(NamedTuple):
    """Result of :func:`jaxik.solvers.solve`; every field has the targets' leading shape.

    q: joint values (..., dof); success: pose criterion met and (where the config requires it)
    every limited joint in range; reached: pose criterion met; in_range: every limited joint
    within its limits; iterations: update steps taken (int32); pos_err: position error (m);
    rot_err: rotation angle error (rad); residual_norm: |e| of the metric; status: see
    :class:`Status`."""

    q: Any
    success: Any
    reached: Any
    in_range: Any
    iterations: Any
    pos_err: Any
    rot_err: Any
    residual_norm: Any
    status: Any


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


# ---------------------------------------------------------------------- problem context
class _Problem:
    """Static per-(chain, config) helpers, built at trace time."""

    def __init__(self, chain: Chain, cfg: SolverConfig, dtype):
        self.chain = chain
        self.cfg = cfg
        self.dtype = dtype
        self.metric = resolve_metric(cfg.metric)
        self.parts = constrained_parts(cfg.metric)
        self.jm = JointMap(cfg.joint_map, chain, dtype)
        lim = np.asarray(chain.limited, dtype=bool)
        self.mask = jnp.asarray(lim)
        self.lo = jnp.where(self.mask, jnp.asarray(chain.lower).astype(dtype), 0.0)
        self.hi = jnp.where(self.mask, jnp.asarray(chain.upper).astype(dtype), 0.0)
        kinds = chain.active_kinds
        rev = np.array([k == "revolute" for k in kinds], dtype=bool) & lim
        # limited revolute joints are kept at the representative angle q + 2 pi k that lies
        # in (or closest to) their range: the
        # standard-angle convention of the thesis (Algorithm 1), without which a solution at
        # 200 deg of a +-177 deg joint would be reported out of range
        self.wrap_any = bool(rev.any())
        self.wrap_mask = jnp.asarray(rev)
        self.objectives = cfg.all_objectives
        self.obs = cfg.method in ("newton", "lbfgs", "adam")
        self.keeps_pose = bool(self.objectives) or cfg.weighting == "gwpi"
        self.require = cfg.in_range_required
        if cfg.method in ("lbfgs", "adam"):
            import optax

            if cfg.method == "adam":
                self.tx = optax.adam(cfg.learning_rate)
            else:
                self.tx = optax.lbfgs(memory_size=cfg.lbfgs_memory)
        else:
            self.tx = None

    # -------------------------------------------------------------- pieces
    def q_of(self, x):
        q = self.jm.to_q(x)
        if self.cfg.joint_limits == "clamp":
            q = jnp.where(self.mask, jnp.clip(q, self.lo, self.hi), q)
        return q

    def wrap(self, x):
        """Identity map only: each wrapped revolute joint to its best representative angle."""
        if self.jm.mapped or not self.wrap_any:
            return x
        two_pi = 2.0 * np.pi
        lo, hi = self.lo, self.hi
        w = lo + jnp.mod(x - lo, two_pi)            # in [lo, lo + 2 pi)
        below = w - two_pi                          # the representative just below lo
        use_below = (w > hi) & ((w - hi) > (lo - below))
        w = jnp.where(use_below, below, w)
        return jnp.where(self.wrap_mask, w, x)

    def in_range(self, q):
        return jnp.all(jnp.where(self.mask, (q >= self.lo) & (q <= self.hi), True))

    def penalty(self, q):
        if not self.obs or not self.objectives:
            return jnp.zeros((), q.dtype)
        return sum(o.gain * o.value(self.chain, q) for o in self.objectives)

    def merit_of_x(self, x, T_target):
        """Scalar objective of the optimisation-based methods, ``1/2 |e|^2 + penalties``."""
        from ..kinematics import _ee_single, _to_matrix

        q = self.q_of(x)
        T = _to_matrix(_ee_single(self.chain, q, self.cfg.ee))
        e = self.metric(T, T_target)
        return 0.5 * jnp.sum(e * e) + self.penalty(q)

    def jac_of_x(self, x, T_target):
        q = self.q_of(x)
        _, Je, _, _ = error_jacobian(self.metric, self.chain, q, T_target, self.cfg.ee)
        return Je * self.jm.multipliers(x)[None, :]

    def evaluate(self, x, T_target):
        """Everything the loop needs at a (virtual) configuration ``x``."""
        q = self.q_of(x)
        a = self.jm.multipliers(x)
        e, Je, T, J6 = error_jacobian(self.metric, self.chain, q, T_target, self.cfg.ee)
        J = Je * a[None, :]
        if self.obs:
            merit = 0.5 * jnp.sum(e * e) + self.penalty(q)
        else:
            merit = jnp.sum(e * e)
        reached = pose_criterion(self.cfg.criterion, T, T_target, self.cfg.pos_tol,
                                 self.cfg.rot_tol, self.parts)
        inr = self.in_range(q)
        ok = reached & (inr | (not self.require))
        return q, a, e, J, T, J6, merit, ok, inr

    def context(self, s: LaneState):
        return Context(self.chain, s.q, s.a, s.T, s.J6, self.lo, self.hi, self.mask)

    def self_motion(self, s: LaneState):
        """Sum of the objectives' desired corrections (eq. 3.35 / 3.38), or None."""
        if self.obs or not self.objectives:
            return None
        ctx = self.context(s)
        v = None
        for o in self.objectives:
            m = o.motion(ctx)
            v = m if v is None else v + m
        return v

    def damping2(self, s: LaneState):
        d = self.cfg.effective_damping
        if d == "none":
            return jnp.zeros((), self.dtype)
        if d == "manipulability":
            lam = manipulability_damping(s.J, self.cfg.damping_factor, self.cfg.manip_threshold)
            return lam * lam
        return s.lam * s.lam

    # -------------------------------------------------------------- one step
    def step(self, s: LaneState, T_target):
        """The correction ``dx`` from the accepted state, plus updated rule state."""
        cfg = self.cfg
        k = cfg.step_size
        method = cfg.method
        gprev, opt = s.gprev, s.opt
        if method == "jt":
            dx = transpose_step(s.J, s.e, k, cfg.stiffness, cfg.step_rule == "optimal")
            v = self.self_motion(s)
            if v is not None:
                dx = dx + least_squares_step(s.J, jnp.zeros_like(s.e), k,
                                             jnp.zeros((), s.e.dtype), v)
        elif method == "ji":
            dx = inverse_step(s.J, s.e, k)
        elif method in ("jpi", "dls"):
            lam2 = self.damping2(s) if method == "dls" or cfg.damping not in (None, "none") \
                else jnp.zeros((), self.dtype)
            winv = None
            if cfg.weighting == "gwpi":
                grad = cfg.gwpi_cost.gradient(self.context(s))
                w, gprev = gwpi_weights(s.a * grad, s.gprev)
                winv = 1.0 / w
            v = self.self_motion(s)
            if cfg.step_rule == "optimal":
                d = least_squares_step(s.J, s.e, jnp.ones((), self.dtype), lam2, None, winv)
                from .update_rules import optimal_step_size

                k = optimal_step_size(s.J, s.e, d)
            dx = least_squares_step(s.J, s.e, k, lam2, v, winv, cfg.projector)
        elif method == "sdls":
            dx = sdls_step(s.J, s.e, k, cfg.sdls_gamma_max)
            v = self.self_motion(s)
            if v is not None:
                from .update_rules import null_space_projection

                dx = dx + null_space_projection(s.J, v, jnp.zeros((), self.dtype))
        elif method == "halley":
            lam2 = self.damping2(s)
            dx, _, _ = halley_step(lambda x: self.jac_of_x(x, T_target), s.x, s.J, s.e, k, lam2)
            v = self.self_motion(s)
            if v is not None:
                from .update_rules import null_space_projection

                proj = lam2 if cfg.projector == "dls" else jnp.zeros_like(lam2)
                dx = dx + null_space_projection(s.J, v, proj)
        elif method == "newton":
            lam2 = self.damping2(s)
            dx = newton_step(lambda x: self.merit_of_x(x, T_target), s.x, k, lam2)
        elif method in ("lbfgs", "adam"):
            import optax

            f = lambda x: self.merit_of_x(x, T_target)  # noqa: E731
            value, grad = jax.value_and_grad(f)(s.x)
            if method == "adam":
                upd, opt = self.tx.update(grad, s.opt, s.x)
            else:
                upd, opt = self.tx.update(grad, s.opt, s.x, value=value, grad=grad, value_fn=f)
            dx = upd
            del optax
        else:  # pragma: no cover - validated in config
            raise ValueError(method)
        dx = clamp_step(dx, cfg.max_step)
        return dx, gprev, opt


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


# ---------------------------------------------------------------------- lane functions
def init_lane(chain: Chain, cfg: SolverConfig, T_target, q0):
    """Initial state of one lane (start configuration ``q0``, thesis 6.1.11)."""
    dtype = T_target.dtype
    P = _Problem(chain, cfg, dtype)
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
    P = _Problem(chain, cfg, dtype)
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
    (feasible first, then lowest residual), with its true pose errors."""
    from ..kinematics import _ee_single, _to_matrix

    dtype = T_target.dtype
    P = _Problem(chain, cfg, dtype)
    valid = jnp.all(jnp.isfinite(T_target))
    Tt = jnp.where(valid, T_target, jnp.eye(4, dtype=dtype))
    q = jnp.where(s.ok, s.q, s.best_q)
    T = _to_matrix(_ee_single(chain, q, cfg.ee))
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
    nan = jnp.asarray(jnp.nan, dtype)
    return IKResult(q=q, success=success, reached=reached, in_range=inr, iterations=s.it,
                    pos_err=jnp.where(valid, pos, nan), rot_err=jnp.where(valid, rot, nan),
                    residual_norm=jnp.where(valid, jnp.sqrt(jnp.sum(e * e)), nan),
                    status=status)


def solve_lane(chain: Chain, cfg: SolverConfig, T_target, q0) -> IKResult:
    """init + run + finalize for one target."""
    s = init_lane(chain, cfg, T_target, q0)
    s = run_lane(chain, cfg, T_target, s)
    return finalize_lane(chain, cfg, T_target, s)
