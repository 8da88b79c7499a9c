"""Multi-start strategies as pure jax: ``jaxik.solve(..., seeds="kdtree:10")``.

The same strategies as :mod:`jaxik.multistart` (``single``, ``serial:K``, ``kdtree:K``,
``kdtree:K:parallel``, ``parallel:K``, ``race:KEY1|KEY2``, ``stepwise:D`` and cascades of
them, ``"kdtree:1,parallel:8"``) written as one
traced computation, so they run inside a caller's ``jit`` (a training step, a control loop)
and compose with ``vmap``. :mod:`jaxik.multistart` schedules the same lanes on the host and
compacts finished ones away, which is faster for large batches on CPU; this module keeps every
shape fixed, as ``jit`` requires.

Schedule (identical to the host version, so both give the same answers up to last-bit
differences): a *lane* is one (target, trial) pair; all lanes of a strategy advance in
rounds of ``round_iters`` iterations (``lax.while_loop`` over rounds); after each round
every lane of a target that has a successful lane is stopped ("spend no iterations on a
target once one of its trials has succeeded", thesis 6.5). Serial trials run one after the
other, a trial's lanes starting only for the targets still unsolved. The winner of a target
is its lowest-index successful trial, else the trial with the smallest normalised error
``pos_err / pos_tol + rot_err / rot_tol``; ``iterations`` sums over the target's trials.

Starting points: random starts are ``lo + (hi - lo) u`` with ``u`` drawn on the host from
``seed`` (the values of ``chain.random_q((K - 1,), seed)``), shared by all targets; kd-tree
starts come from :func:`jaxik.kdtree.lookup` on a :class:`jaxik.kdtree.SeedIndex` (a
pytree: pass ``bank=`` when the chain itself is a traced argument, since the default RND10000
bank is built on the host from concrete link parameters).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .chain import Chain
from .kinematics import fk
from .solvers.config import SolverConfig
from .solvers.driver import IKResult, finalize_lane, init_lane, run_lane

__all__ = ["seeded_solve", "SeededResult"]

_FIELDS = IKResult._fields


class SeededResult(NamedTuple):
    """An :class:`jaxik.IKResult` (jax arrays, the targets' leading shape) of each target's
    winning trial, plus ``trial`` (int32: winning trial index, -1 where none succeeded; for
    ``stepwise`` the number of waypoint poses used), ``n_trials`` (int32: trials started) and
    ``stage`` (int32: the stage of a cascade ``"A,B"`` that solved the target, 0 for other
    strategies, -1 where none succeeded). ``iterations`` sums over all trials."""

    q: Any
    success: Any
    reached: Any
    in_range: Any
    iterations: Any
    pos_err: Any
    rot_err: Any
    residual_norm: Any
    status: Any
    trial: Any
    n_trials: Any
    stage: Any = None


# ---------------------------------------------------------------------- lanes
def _init(chain, cfg, T, q):
    return jax.vmap(lambda t, x: init_lane(chain, cfg, t, x))(T, q)


def _final(chain, cfg, T, s):
    return jax.vmap(lambda t, x: finalize_lane(chain, cfg, t, x))(T, s)


def _stop(state, mask):
    return state._replace(done=state.done | mask)


def _run_sets(chain, sets, n_groups, ri, stop_groups=True):
    """Advance lane sets ``[(cfg, T (L,4,4), state, group (L,))]`` round by round until every
    lane is done; with ``stop_groups`` a group with a successful lane stops all its lanes."""
    cfgs = [c for c, _, _, _ in sets]
    Ts = [T for _, T, _, _ in sets]
    groups = [g for _, _, _, g in sets]

    def cond(states):
        return jnp.any(jnp.stack([jnp.any(~s.done) for s in states]))

    def body(states):
        states = [jax.vmap(lambda t, x, c=c: run_lane(chain, c, t, x, ri))(T, s)
                  for c, T, s in zip(cfgs, Ts, states)]
        if stop_groups:
            solved = jnp.zeros((n_groups,), bool)
            for g, s in zip(groups, states):
                solved = solved.at[g].max(s.ok)
            states = [_stop(s, solved[g]) for g, s in zip(groups, states)]
        return states

    return jax.lax.while_loop(cond, body, [s for _, _, s, _ in sets])


def _score(res, cfg):
    pt = jnp.maximum(jnp.asarray(cfg.pos_tol, res.pos_err.dtype), 1e-300)
    rt = jnp.maximum(jnp.asarray(cfg.rot_tol, res.pos_err.dtype), 1e-300)
    s = res.pos_err / pt + res.rot_err / rt
    return jnp.where(jnp.isfinite(s), s, jnp.inf)


def _pick(res: IKResult, started, cfg) -> SeededResult:
    """``res`` fields (N, K, ...) and ``started`` (N, K) -> the winner of each target."""
    N, K = started.shape
    succ = res.success & started
    trial = jnp.arange(K, dtype=res.pos_err.dtype)
    key = jnp.where(succ, trial, jnp.where(started, K + _score(res, cfg), jnp.inf))
    win = jnp.argmin(key, axis=1)
    rows = jnp.arange(N)
    out = {f: getattr(res, f)[rows, win] for f in _FIELDS}
    out["success"] = succ[rows, win]
    out["iterations"] = jnp.sum(jnp.where(started, res.iterations, 0), axis=1).astype(jnp.int32)
    w_ok = succ[rows, win]
    return SeededResult(**out, trial=jnp.where(w_ok, win, -1).astype(jnp.int32),
                        n_trials=jnp.sum(started, axis=1).astype(jnp.int32))


def _stack(results):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=1), *results)


# ---------------------------------------------------------------------- strategies
def _parallel(chain, cfg, T, starts, ri, active):
    """All K starts of every ``active`` target at once; (N, K, dof) starts."""
    N, K, n = starts.shape
    Tl = jnp.repeat(T, K, axis=0)
    ql = starts.reshape(N * K, n)
    g = jnp.repeat(jnp.arange(N), K)
    s0 = _stop(_init(chain, cfg, Tl, ql), ~active[g])
    (s,) = _run_sets(chain, [(cfg, Tl, s0, g)], N, ri)
    res = _final(chain, cfg, Tl, s)
    res = jax.tree_util.tree_map(lambda a: a.reshape((N, K) + a.shape[1:]), res)
    return _pick(res, jnp.broadcast_to(active[:, None], (N, K)), cfg)


def _serial(chain, cfg, T, starts, ri, active):
    """Trial k runs only for the (active) targets that trials 0 .. k-1 left unsolved."""
    N, K, n = starts.shape
    solved = ~active
    results, started = [], []
    g = jnp.arange(N)
    for k in range(K):
        s = _stop(_init(chain, cfg, T, starts[:, k]), solved)
        run = ~solved
        (s,) = _run_sets(chain, [(cfg, T, s, g)], N, ri, stop_groups=False)
        r = _final(chain, cfg, T, s)
        results.append(r)
        started.append(run)
        solved = solved | (r.success & run)
    return _pick(_stack(results), jnp.stack(started, axis=1), cfg)


def _race(chain, cfgs, cfg, T, q0, ri, active):
    N = T.shape[0]
    g = jnp.arange(N)
    sets = [(c, T, _stop(_init(chain, c, T, q0), ~active), g) for c in cfgs]
    states = _run_sets(chain, sets, N, ri)
    res = _stack([_final(chain, c, T, s) for c, s in zip(cfgs, states)])
    return _pick(res, jnp.broadcast_to(active[:, None], (N, len(cfgs))), cfg)


def _midpose(Ta, Tb):
    from .multistart import _midpose_core

    return _midpose_core(Ta, Tb)


def _stepwise(chain, cfg, T, q, active, depth, ri):
    """Binary stepwise (6.5) over the lanes of ``active``: as
    :func:`jaxik.multistart.stepwise`. Returns (IKResult, waypoints (N,), iterations)."""
    N = T.shape[0]
    s = _stop(_init(chain, cfg, T, q), ~active)
    (s,) = _run_sets(chain, [(cfg, T, s, jnp.arange(N))], N, ri, stop_groups=False)
    r = _final(chain, cfg, T, s)
    succ = r.success & active
    r = r._replace(success=succ, iterations=jnp.where(active, r.iterations, 0))
    wp = jnp.where(succ, 0, -1)
    if depth == 0:
        return r, wp
    fail = active & ~succ
    Tm = _midpose(fk(chain, q, cfg.ee), T)
    rm, wpm = _stepwise(chain, cfg, Tm, q, fail, depth - 1, ri)
    r2, wp2 = _stepwise(chain, cfg, T, rm.q, fail, depth - 1, ri)
    s2 = r2.success & fail
    better = fail & (s2 | (_score(r2, cfg) < _score(r, cfg)))
    merged = jax.tree_util.tree_map(
        lambda a, b: jnp.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), b, a), r, r2)
    spent = r.iterations + jnp.where(fail, rm.iterations + r2.iterations, 0)
    merged = merged._replace(iterations=spent)
    wp = jnp.where(s2, 1 + jnp.maximum(wpm, 0) + wp2, wp)
    return merged, wp


def _nominal_limits(chain, dtype):
    lo = jnp.asarray(chain.lower, dtype)
    hi = jnp.asarray(chain.upper, dtype)
    return (jnp.where(jnp.isfinite(lo), lo, -np.pi), jnp.where(jnp.isfinite(hi), hi, np.pi))


def _random_starts(chain, k, seed, dtype):
    """The ``k`` configurations of ``chain.random_q((k,), seed)``, as a jax expression of
    the (possibly traced) limits."""
    u = np.random.default_rng(seed).random((k, chain.dof))
    lo, hi = _nominal_limits(chain, dtype)
    return lo + (hi - lo) * jnp.asarray(u, dtype)


def _default_index(chain, ee, seed):
    leaves = jax.tree_util.tree_leaves(chain)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        raise ValueError(
            "bank: the kdtree strategy with a traced chain needs a seed index built outside "
            "jit: pass bank=jaxik.multistart.default_seed_index(chain) (or a "
            "jaxik.kdtree.SeedIndex / SeedBank)")
    from .multistart import default_seed_index

    return default_seed_index(chain, ee, seed=seed)


def _as_index(chain, bank, ee, seed):
    from .kdtree import SeedBank, SeedIndex, build_seed_index

    if bank is None:
        return _default_index(chain, ee, seed)
    if isinstance(bank, SeedIndex):
        return bank
    if isinstance(bank, SeedBank):
        return build_seed_index(bank)
    raise ValueError(f"bank must be None, a jaxik.kdtree.SeedBank or SeedIndex, got "
                     f"{type(bank).__name__}")


def seeded_solve(chain: Chain, cfg: SolverConfig, T, q0, strategy: str, *, bank=None,
                 seed: int = 0, round_iters: int = 5,
                 iters_per_trial: int | None = None) -> SeededResult:
    """Run ``strategy`` on prepared inputs ``T`` (N, 4, 4) and ``q0`` (N, dof) with the
    (dtype-cast) config ``cfg``; traceable. Called by :func:`jaxik.solve` with ``seeds=``.
    A cascade ``"A,B"`` runs stage B on the targets stage A left unsolved (see
    :func:`jaxik.multistart.cascade`)."""
    from .multistart import _check_iters, _nonneg_int, _round_iters, parse_strategy

    name, kw = parse_strategy(strategy)
    ri = jnp.asarray(_round_iters(round_iters), jnp.int32)
    ipt = _check_iters(iters_per_trial)
    seed = _nonneg_int(seed, "seed")
    N = T.shape[0]
    stages = kw["stages"] if name == "cascade" else [strategy]
    active = jnp.ones((N,), bool)
    out, stage = None, jnp.full((N,), -1, jnp.int32)
    for i, st in enumerate(stages):
        r = _one_strategy(chain, cfg, T, q0, st, bank, seed, ri, ipt, active)
        succ = r.success & active
        if out is None:
            out = r
        else:
            better = active & (succ | (_score(r, cfg) < _score(out, cfg)))
            merged = jax.tree_util.tree_map(
                lambda a, b: jnp.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), b, a),
                out, r)
            out = merged._replace(iterations=out.iterations + r.iterations,
                                  n_trials=out.n_trials + r.n_trials)
        stage = jnp.where(succ, i, stage)
        active = active & ~succ
    return out._replace(trial=jnp.where(stage >= 0, out.trial, -1).astype(jnp.int32),
                        stage=stage)


def _one_strategy(chain, cfg, T, q0, strategy, bank, seed, ri, ipt, active):
    from .kdtree import lookup
    from .multistart import _race_configs, _with_iters, parse_strategy
    from .solvers.api import prepare

    name, kw = parse_strategy(strategy)
    dtype = T.dtype
    N = T.shape[0]
    if name == "single":
        return _parallel(chain, cfg, T, q0[:, None, :], ri, active)
    if name == "race":
        cfgs = _race_configs(list(kw["configs"]), cfg)
        cfgs = [prepare(chain, T[:1], q0[:1], c, {})[2] for c in cfgs]
        return _race(chain, cfgs, cfg, T, q0, ri, active)
    if name == "stepwise":
        r, wp = _stepwise(chain, cfg, T, q0, active, kw["depth"], ri)
        return SeededResult(**r._asdict(), trial=wp.astype(jnp.int32),
                            n_trials=active.astype(jnp.int32))
    k = kw["k"]
    parallel = kw.get("parallel", name == "parallel")
    if name == "kdtree":
        index = _as_index(chain, bank, cfg.ee, seed)
        if k > index.tree.n_points:
            raise ValueError(f"k must be at most the bank size {index.tree.n_points}, got {k}")
        starts = lookup(index, T, k)[0].astype(dtype)
    else:
        rnd = _random_starts(chain, k - 1, seed, dtype)
        starts = jnp.concatenate([q0[:, None, :], jnp.broadcast_to(rnd, (N,) + rnd.shape)], 1)
    if parallel:
        c = cfg if ipt is None else _with_iters(cfg, ipt)
        return _parallel(chain, c, T, starts, ri, active)
    if ipt is None:
        c = cfg.replace(max_iters=jnp.maximum(jnp.asarray(cfg.max_iters, jnp.int32) // k, 1))
    else:
        c = _with_iters(cfg, ipt)
    return _serial(chain, c, T, starts, ri, active)
