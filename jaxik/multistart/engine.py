"""The one multi-start engine: a :class:`~jaxik.multistart.plan.Plan` run stage by stage.

The logic here (which starts each stage uses, the serial order of trials, the stepwise
recursion, picking winners and merging stages) is written once, over masks of *active*
targets, and calls a *runner* for the two things that differ between compiled code and host
scheduling:

* ``runner.run_trials(cfgs, T (N,4,4), starts (N,K,dof), active (N,), stop_groups)`` -> an
  :class:`IKResult` with fields ``(N, K, ...)``: one lane per (active target, trial), trial
  ``t`` run with ``cfgs[t]``; all lanes advance in rounds of ``round_iters`` iterations and,
  with ``stop_groups``, every lane of a target stops after the round in which one of its
  trials succeeded. Lanes of inactive targets are not part of the answer.
* ``runner.kdtree_starts(index, T, k, active)`` -> ``(N, k, dof)`` bank starts.
* ``runner.restart(cfg, T, q0, active, k, seed)`` -> an :class:`IKResult` (N, ...): the
  restart pool (:mod:`jaxik.multistart.pool`) on the active targets, ``K`` trials each (trial
  0 from ``q0``, or from the seed bank where ``q0`` is None).

:class:`~jaxik.multistart.traced.TracedRunner` keeps every shape fixed (usable under ``jit``);
:class:`~jaxik.multistart.host.HostRunner` schedules only the active lanes and compacts
finished ones away. Both follow the same round schedule and a lane's sums run in a fixed
order, so both give the same answer: identical discrete fields, and ``q`` equal up to the
last-bit rounding of separately compiled programs.
"""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp

from ..chain import Chain
from ..kinematics import ee_pose_lane
from ..solvers.config import SolverConfig, make_config
from ..solvers.residual import metric_size
from ..solvers.result import IKResult
from .pick import merge_stage, pick, score, select_rows, stack_trials
from .plan import Plan, Stage
from .starts import FREE_DRAW, analytic_starts, free_first, midpose_core, random_starts

__all__ = ["run_plan", "race_configs"]

_HAS_MNI = re.compile(r"(?i)(^|-)MNI\d+($|-)")
_HAS_CRIT = re.compile(r"(?i)(^|-)(STRICT|THESIS)($|-)")


def race_configs(chain: Chain, keys, base: SolverConfig, dtype):
    """The configs of a ``race`` stage: each key's solver, for the end-effector of ``base``
    (a key names no end-effector); a key without ``MNI..`` / ``STRICT`` / ``THESIS`` takes the
    iteration limit and success criterion of ``base``."""
    out = []
    for i, c in enumerate(keys):
        if isinstance(c, SolverConfig):
            cc = c
        else:
            cc = make_config(c)
            ch = {} if cc.ee == base.ee else {"ee": base.ee}
            if not _HAS_MNI.search(c):
                ch["max_iters"] = base.max_iters
            if not _HAS_CRIT.search(c):
                ch.update(criterion=base.criterion, pos_tol=base.pos_tol, rot_tol=base.rot_tol)
            cc = cc.replace(**ch) if ch else cc
        cc.validate(chain, metric_size(cc.metric))
        out.append(cc.cast(dtype))
    return out


def _with_iters(cfg: SolverConfig, n) -> SolverConfig:
    return cfg.replace(max_iters=jnp.asarray(n, jnp.int32))


class _Run:
    def __init__(self, runner, chain, cfg, index, seed, ipt, restart_q0):
        self.runner, self.chain, self.cfg = runner, chain, cfg
        self.index, self.seed, self.ipt = index, seed, ipt
        self.restart_q0 = restart_q0
        self.tol = (cfg.pos_tol, cfg.rot_tol)

    # iteration limits: iters_per_trial > 0 overrides the defaults (full MNI for parallel
    # trials, MNI // K for serial ones)
    def parallel_cfg(self):
        return _with_iters(self.cfg, jnp.where(self.ipt > 0, self.ipt, self.cfg.max_iters))

    def serial_cfg(self, k):
        d = jnp.maximum(jnp.asarray(self.cfg.max_iters, jnp.int32) // k, 1)
        return _with_iters(self.cfg, jnp.where(self.ipt > 0, self.ipt, d))

    def trials(self, cfg, T, starts, active, parallel):
        """K trials per target from ``starts (N, K, dof)``, at once or one after the other."""
        N, K = starts.shape[:2]
        if parallel:
            r = self.runner.run_trials([cfg] * K, T, starts, active, True)
            return pick(r, jnp.broadcast_to(active[:, None], (N, K)), *self.tol)
        solved = ~active
        results, started = [], []
        for k in range(K):
            run = ~solved
            r = jax.tree_util.tree_map(
                lambda a: a[:, 0], self.runner.run_trials([cfg], T, starts[:, k:k + 1], run,
                                                          False))
            results.append(r)
            started.append(run)
            solved = solved | (r.success & run)
        return pick(stack_trials(results), jnp.stack(started, axis=1), *self.tol)

    def stepwise(self, T, q, active, depth):
        """Binary stepwise approach (6.5) on the targets of ``active``: (result, waypoints)."""
        r = jax.tree_util.tree_map(
            lambda a: a[:, 0], self.runner.run_trials([self.cfg], T, q[:, None], active, False))
        succ = r.success & active
        r = r._replace(success=succ, iterations=jnp.where(active, r.iterations, 0))
        wp = jnp.where(succ, 0, -1)
        if depth == 0:
            return r, wp
        fail = active & ~succ
        Ts = jax.vmap(lambda x: ee_pose_lane(self.chain, x, self.cfg.ee))(q)
        Tm = midpose_core(Ts, T)
        rm, wpm = self.stepwise(Tm, q, fail, depth - 1)
        r2, wp2 = self.stepwise(T, rm.q, fail, depth - 1)
        s2 = r2.success & fail
        better = fail & (s2 | (score(r2, *self.tol) < score(r, *self.tol)))
        merged = select_rows(better, r2, r)
        spent = r.iterations + jnp.where(fail, rm.iterations + r2.iterations, 0)
        wp = jnp.where(s2, 1 + jnp.maximum(wpm, 0) + wp2, wp)
        return merged._replace(iterations=spent.astype(jnp.int32)), wp

    def stage(self, st: Stage, i: int, T, q0, active) -> IKResult:
        N = T.shape[0]
        dtype = T.dtype
        i32 = jnp.int32
        if st.kind == "single":
            return self.trials(self.cfg, T, q0[:, None], active, True)
        if st.kind == "restart":
            return self.runner.restart(self.cfg, T, q0 if self.restart_q0 else None, active,
                                       st.k, self.seed)
        if st.kind == "race":
            cfgs = race_configs(self.chain, st.configs, self.cfg, dtype)
            r = self.runner.run_trials(cfgs, T, jnp.repeat(q0[:, None], len(cfgs), 1), active,
                                       True)
            return pick(r, jnp.broadcast_to(active[:, None], (N, len(cfgs))), *self.tol)
        if st.kind == "stepwise":
            r, wp = self.stepwise(T, q0, active, st.depth)
            ok = r.success & active
            return r._replace(success=ok, trial=jnp.where(ok, wp, -1).astype(i32),
                              n_trials=active.astype(i32), stage=jnp.where(ok, 0, -1).astype(i32))
        if st.kind == "analytic":  # closed-form solutions at K redundancy values (PR2 arms)
            starts = analytic_starts(self.chain, T, st.k, dtype, q0)
            return self.trials(self.parallel_cfg(), T, starts, active, True)
        # with a collision constraint, FREE_DRAW candidates per start, the free ones first
        free = self.cfg.collision is not None
        if st.kind == "kdtree":
            if free:
                m = max(st.k, min(FREE_DRAW * st.k, self.index.tree.n_points))
                starts = free_first(self.chain, self.cfg,
                                    self.runner.kdtree_starts(self.index, T, m, active), st.k)
            else:
                starts = self.runner.kdtree_starts(self.index, T, st.k, active)
        else:
            if free:
                rnd = free_first(self.chain, self.cfg, random_starts(
                    self.chain, FREE_DRAW * (st.k - 1), self.seed, i, dtype), st.k - 1)
            else:
                rnd = random_starts(self.chain, st.k - 1, self.seed, i, dtype)
            starts = jnp.concatenate([q0[:, None], jnp.broadcast_to(rnd, (N,) + rnd.shape)], 1)
        cfg = self.parallel_cfg() if st.parallel else self.serial_cfg(st.k)
        return self.trials(cfg, T, starts, active, st.parallel)


def run_plan(runner, chain: Chain, cfg: SolverConfig, T, q0, plan: Plan, *, index=None,
             seed=0, iters_per_trial=-1, restart_q0=True) -> IKResult:
    """Run ``plan`` on prepared targets ``T (N, 4, 4)`` / starts ``q0 (N, dof)`` with the
    (dtype-cast) ``cfg``: stage ``i + 1`` only on the targets stages ``0 .. i`` left
    unsolved. ``iters_per_trial <= 0`` means the default iteration limits. ``restart_q0``:
    whether a restart stage starts trial 0 from ``q0`` (False: from its seed bank, as when
    the caller gave no ``q0``)."""
    run = _Run(runner, chain, cfg, index, seed, jnp.asarray(iters_per_trial, jnp.int32),
               restart_q0)
    N = T.shape[0]
    active = jnp.ones((N,), bool)
    out = None
    for i, st in enumerate(plan.stages):
        r = run.stage(st, i, T, q0, active)
        out = merge_stage(out, r, active, i, *run.tol)
        active = active & ~(r.success & active)
    return out
