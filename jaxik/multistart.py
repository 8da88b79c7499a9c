"""Multi-start strategies over arrays of targets (thesis Tests 8-10, Tables 6.15-6.20, and the
future-work ideas of 6.5: parallel trials, a race of settings, the binary stepwise approach).

Every strategy is host-side scheduling around the jitted lane core of
:mod:`jaxik.solvers` (``init / run / finalize``, each ``vmap``-ed over lanes). A *lane* is one
(target, trial) pair. Lanes run in *rounds* of ``round_iters`` iterations; the lane state (joint
values, damping factor, best configuration visited ...) is carried across rounds, so a lane's
answer equals one uninterrupted :func:`jaxik.solvers.solve` of that start. Between rounds the
host

* stops every lane of a target as soon as one of its trials has met the success criterion
  ("spend no iterations on a target once one of its trials has succeeded", 6.5): the other
  lanes are marked done and take no further iterations;
* compacts the remaining lanes into a smaller working set once at most a quarter of the lanes
  are still running (sizes ``C / 4^j`` of the initial power-of-two size ``C``, never below
  ``MIN_LANES`` = 64 by compaction: the shapes depend on the number of lanes only, not on
  the data, so new targets of the same count compile nothing, and every lane stays on
  vector code, see :func:`jaxik.solvers.api.pad_size`).

Strategies (:func:`multistart_solve` with ``strategy=``):

``"single"``
    one start (``q0``, default the thesis's ``q_l + 0.3 (q_h - q_l)``), the baseline.
``"serial:K"`` (Test 8, MSPT-K)
    up to ``K`` trials of ``MNI // K`` iterations each, trial 0 from ``q0`` and trials
    ``1 .. K-1`` from random in-limit configurations; only the targets still unsolved go on to
    the next trial.
``"kdtree:K"`` (Tests 9-10), ``"kdtree:K:parallel"``
    the ``K`` seed-bank configurations whose poses are nearest the target
    (:func:`jaxik.kdtree.lookup`), nearest first, tried serially (``MNI // K`` each) or all at
    once (full MNI each).
``"parallel:K"``
    ``q0`` and ``K - 1`` random starts iterated at once, full MNI each.
``"race:KEY1|KEY2|..."``
    one lane per target and setting (configs that differ in solver and/or metric, thesis keys
    as in :func:`jaxik.solvers.parse_config`), run round by round side by side; the first
    setting to succeed stops the others. A key without ``MNI..`` / ``STRICT`` / ``THESIS`` takes
    the iteration limit and success criterion of ``config``.
``"stepwise:D"`` (6.5, binary stepwise)
    solve from ``q0``; on failure aim at the pose halfway between the start pose ``fk(q0)`` and
    the target (position linear, orientation by slerp), solve that (recursively), then resume
    towards the real target from the configuration found, recursively to depth ``D``.

``"A,B,..."`` (cascade)
    the strategies one after the other: stage B runs only on the targets stage A left
    unsolved, so a cheap first stage (``kdtree:1``: the nearest bank configuration, full MNI)
    can solve most targets and the costly ones (``kdtree:10:parallel``) run only where needed.

Winner of a target: the lowest trial index among its successful trials (with the round
schedule, "first" means "succeeded in the earliest round"; ties go to the lower index);
when none succeeded, the trial with the smallest normalised pose error
``pos_err / pos_tol + rot_err / rot_tol``. ``iterations`` counts the iterations of *all*
trials of the target (the work spent); ``trial`` is the winning trial index where the target
was solved and ``-1`` where it was not (the returned ``q`` is then the best one found).
For ``stepwise`` ``trial`` is the number of intermediate waypoint poses used (0: solved
directly).

Random starts are drawn once per call from ``seed`` (``chain.random_q((K - 1,), seed)``) and
shared by all targets, so a target's answer does not depend on the other targets of the batch
or on its position in it; with the fixed round schedule a target solved alone and inside a
batch takes the same path (up to last-bit differences of XLA's code for different working-set
sizes, which the chaotic iterations of a non-converging lane may amplify; the tests compare
success and winning trial exactly and ``q`` to 1e-9 on converged targets).
"""

from __future__ import annotations

import re
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .chain import Chain
from .kinematics import fk
from .rotations import exp as so3_exp
from .rotations import log as so3_log
from .solvers.api import _final_core, _init_core, _run_core, prepare
from .solvers.batch import _gather, _mark_done, _pow2_at_least, ladder_size
from .solvers.config import SolverConfig, make_config

__all__ = ["MultiStartResult", "STRATEGIES", "RECOMMENDED_CONFIG", "RECOMMENDED_SEEDS", "parse_strategy", "multistart_solve",
           "single_start", "serial_trials", "kdtree_trials", "parallel_trials", "race",
           "stepwise", "cascade", "midpose", "default_seed_index"]

STRATEGIES = ("single", "serial", "kdtree", "parallel", "race", "stepwise")

#: jaxik's recommended settings for pose projection (position and orientation of one
#: end-effector). The rotation-vector residual ReOrVe(IDTY) (log of the relative rotation)
#: is linear in the angle, so the iterations converge quadratically to any tolerance, where
#: AxInPr(ijk) (the thesis's choice, quadratic in the angle) only halves the angle per step.
RECOMMENDED_CONFIG = "DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI60"
#: the multi-start strategy that goes with :data:`RECOMMENDED_CONFIG`: a cascade. Each target
#: first starts from the nearest configuration of the RND10000 seed bank (most converge in a
#: few iterations from there); the few left unsolved get eight parallel starts (the thesis's
#: q0 and seven random ones), those still left the ten nearest bank entries at once, and the
#: last few (2 in 10,000 PUMA targets, near wrist singularities) 32 parallel starts.
RECOMMENDED_SEEDS = "kdtree:1,parallel:8,kdtree:10:parallel,parallel:32"

_FIELDS = ("q", "success", "reached", "in_range", "iterations", "pos_err", "rot_err",
           "residual_norm", "status")


class MultiStartResult(NamedTuple):
    """The :class:`jaxik.IKResult` fields (numpy arrays with the targets' leading shape) of
    the winning trial of each target, plus ``trial`` (int32: winning trial, -1 where no trial
    succeeded), ``n_trials`` (int32: trials started for the target) and ``strategy`` (the
    normalised strategy string) and ``stage`` (int32: for a cascade ``"A,B"`` the stage that
    solved the target, -1 where none did; 0 / -1 otherwise). ``iterations`` sums over all
    trials of the target."""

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
    strategy: str
    stage: Any = None

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success)) if np.size(self.success) else 0.0


# ---------------------------------------------------------------------- helpers
#: the working set is never compacted below this many lanes (fewer shapes to compile)
MIN_LANES = 64


def _bucket(n: int) -> int:
    return max(8, _pow2_at_least(n))


def _positive_int(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def _nonneg_int(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
    return int(v)


def _mni(cfg: SolverConfig) -> int:
    return int(np.asarray(cfg.max_iters))


def _with_iters(cfg: SolverConfig, n: int) -> SolverConfig:
    return cfg.replace(max_iters=jnp.asarray(int(n), jnp.int32))


def _score(pos, rot, cfg: SolverConfig):
    """Normalised pose error used to pick the best of unsuccessful trials."""
    pt = float(np.asarray(cfg.pos_tol))
    rt = float(np.asarray(cfg.rot_tol))
    return np.asarray(pos, np.float64) / max(pt, 1e-300) + \
        np.asarray(rot, np.float64) / max(rt, 1e-300)


class _Lanes:
    """One working set: lanes sharing a config (a static structure -> one compiled core)."""

    def __init__(self, chain, cfg, T, q0, group, trial, dtype):
        self.chain, self.cfg, self.dtype = chain, cfg, dtype
        self.L = len(group)
        self.group = np.asarray(group, np.int64)
        self.trial = np.asarray(trial, np.int64)
        C = 8 if self.L <= 8 else max(_bucket(self.L), MIN_LANES)
        self.slot = np.full(C, -1, np.int64)
        self.slot[:self.L] = np.arange(self.L)
        Tp = np.repeat(np.asarray(T[:1]), C, axis=0)
        qp = np.repeat(np.asarray(q0[:1]), C, axis=0)
        Tp[:self.L], qp[:self.L] = T, q0
        self.T = jnp.asarray(Tp, dtype)
        self.state = _init_core(chain, cfg, self.T, jnp.asarray(qp, dtype))
        self.state = _mark_done(jnp.asarray(self.slot < 0), self.state)
        self.out = {k: None for k in _FIELDS}
        self.active = True

    def _harvest(self, lanes_mask):
        """Store the final results of the (done) slots in ``lanes_mask``."""
        if not lanes_mask.any():
            return
        res = _final_core(self.chain, self.cfg, self.T, self.state)
        idx = self.slot[lanes_mask]
        for k in _FIELDS:
            v = np.asarray(getattr(res, k))
            if self.out[k] is None:
                self.out[k] = np.zeros((self.L,) + v.shape[1:], v.dtype)
            self.out[k][idx] = v[lanes_mask]

    def run(self, ri):
        self.state = _run_core(self.chain, self.cfg, self.T, self.state, ri)

    def lane_ok(self):
        ok = np.asarray(self.state.ok) & (self.slot >= 0)
        return self.group[self.slot[ok]]

    def stop_and_compact(self, solved_group):
        done = np.asarray(self.state.done)
        live = self.slot >= 0
        kill = live & ~done & solved_group[self.group[np.where(live, self.slot, 0)]]
        if kill.any():
            self.state = _mark_done(jnp.asarray(kill), self.state)
            done = done | kill
        running = live & ~done
        C = len(self.slot)
        if not running.any():
            self._harvest(live)
            self.active = False
            return
        n_run = int(running.sum())
        newC = ladder_size(C, n_run, MIN_LANES)
        if newC < C:
            self._harvest(live & done)
            keep = np.flatnonzero(running)
            gidx = np.concatenate([keep, np.full(newC - len(keep), keep[0])]).astype(np.int32)
            self.state = _gather(jnp.asarray(gidx), self.state)
            self.T = self.T[jnp.asarray(gidx)]
            self.slot = np.concatenate([self.slot[keep], np.full(newC - len(keep), -1)])
            self.state = _mark_done(jnp.asarray(self.slot < 0), self.state)


#: largest working set: more lanes are split into blocks of this size, so that a few shapes
#: (BLOCK_LANES / 4^j and the small sizes of small batches) are compiled whatever the batch
BLOCK_LANES = 2048


def _blocks(chain, cfg, T, q0, group, trial, dtype):
    """Working sets of at most :data:`BLOCK_LANES` lanes for the given lanes, in order."""
    L = len(group)
    return [_Lanes(chain, cfg, T[a:a + BLOCK_LANES], q0[a:a + BLOCK_LANES],
                   group[a:a + BLOCK_LANES], trial[a:a + BLOCK_LANES], dtype)
            for a in range(0, max(L, 1), BLOCK_LANES)]


def _outs(sets):
    """Per-lane results of working sets, concatenated in lane order."""
    return {k: np.concatenate([s.out[k] for s in sets]) for k in _FIELDS}


def _run_lane_sets(chain, sets, n_groups, round_iters, stop_groups=True):
    """Run working sets round by round; a target (group) solved in any set stops all of its
    lanes in every set. Returns the sets with ``out`` filled (per-lane numpy results)."""
    ri = jnp.asarray(int(round_iters), jnp.int32)
    solved = np.zeros(n_groups, bool)
    while any(s.active for s in sets):
        for s in sets:
            if s.active:
                s.run(ri)
        if stop_groups:
            for s in sets:
                if s.active:
                    g = s.lane_ok()
                    solved[g] = True
        for s in sets:
            if s.active:
                s.stop_and_compact(solved)
    return sets


def _pick(sets, n_groups, cfg_score):
    """Per target: the winning lane over all sets -> (fields dict, trial, n_trials)."""
    group = np.concatenate([s.group for s in sets])
    trial = np.concatenate([s.trial for s in sets])
    f = {k: np.concatenate([s.out[k] for s in sets]) for k in _FIELDS}
    succ = f["success"].astype(bool)
    score = _score(f["pos_err"], f["rot_err"], cfg_score)
    score = np.where(np.isfinite(score), score, np.inf)
    # sort key: group, then successful first, then (trial if successful else score)
    key2 = np.where(succ, trial.astype(np.float64), score)
    order = np.lexsort((key2, ~succ, group))
    g_sorted = group[order]
    first = np.ones(len(order), bool)
    first[1:] = g_sorted[1:] != g_sorted[:-1]
    win = order[first]
    wg = group[win]
    out = {k: np.empty((n_groups,) + v.shape[1:], v.dtype) for k, v in f.items()}
    for k in _FIELDS:
        out[k][wg] = f[k][win]
    iters = np.zeros(n_groups, np.int64)
    np.add.at(iters, group, f["iterations"].astype(np.int64))
    out["iterations"] = iters.astype(np.int32)
    win_trial = np.full(n_groups, -1, np.int64)
    win_trial[wg] = np.where(succ[win], trial[win], -1)
    n_tr = np.bincount(group, minlength=n_groups).astype(np.int32)
    return out, win_trial.astype(np.int32), n_tr


def _finish(out, trial, n_trials, lead, name) -> MultiStartResult:
    shaped = {k: v.reshape(lead + v.shape[1:]) for k, v in out.items()}
    stage = np.where(np.asarray(out["success"], bool), 0, -1).astype(np.int32)
    return MultiStartResult(**shaped, trial=trial.reshape(lead),
                            n_trials=np.asarray(n_trials, np.int32).reshape(lead),
                            strategy=name, stage=stage.reshape(lead))


def _prep(chain, T_target, q0, config, overrides):
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    T, q, cfg, lead = prepare(chain, T_target, q0, config, overrides)
    if isinstance(T, jax.core.Tracer) or isinstance(q, jax.core.Tracer):
        raise ValueError("T_target: multi-start strategies schedule work on the host and "
                         "cannot run under jit; use jaxik.solvers.solve inside jitted code")
    return np.asarray(T), np.asarray(q), cfg, lead


def _round_iters(v):
    return _positive_int(v, "round_iters")


def _random_starts(chain, n, seed, dtype):
    seed = _nonneg_int(seed, "seed")
    if n <= 0:
        return np.zeros((0, chain.dof), dtype)
    return np.asarray(chain.random_q((n,), seed=seed), dtype)


def _solve_starts(chain, cfg, T, starts, round_iters, parallel, iters_per_trial):
    """Core of serial / parallel / kdtree trials. ``starts``: (N, K, dof)."""
    N, K = starts.shape[:2]
    dtype = T.dtype
    if parallel:
        it = _mni(cfg) if iters_per_trial is None else iters_per_trial
        c = _with_iters(cfg, it)
        group = np.repeat(np.arange(N), K)
        trial = np.tile(np.arange(K), N)
        sets = _blocks(chain, c, np.repeat(T, K, axis=0), starts.reshape(N * K, -1), group,
                       trial, dtype)
        _run_lane_sets(chain, sets, N, round_iters)
        return _pick(sets, N, cfg)
    it = max(1, _mni(cfg) // K) if iters_per_trial is None else iters_per_trial
    c = _with_iters(cfg, it)
    sets = []
    todo = np.arange(N)
    for k in range(K):
        if len(todo) == 0:
            break
        b = _blocks(chain, c, T[todo], starts[todo, k], todo, np.full(len(todo), k), dtype)
        _run_lane_sets(chain, b, N, round_iters, stop_groups=False)
        sets.extend(b)
        todo = todo[~_outs(b)["success"].astype(bool)]
    return _pick(sets, N, cfg)


def _check_iters(v):
    return None if v is None else _positive_int(v, "iters_per_trial")


# ---------------------------------------------------------------------- strategies
def single_start(chain: Chain, T_target, q0=None, config=None, *, round_iters: int = 5,
                 **overrides) -> MultiStartResult:
    """The baseline: one start ``q0`` per target, the config's MNI (= :func:`jaxik.solve`)."""
    T, q, cfg, lead = _prep(chain, T_target, q0, config, overrides)
    out, tr, nt = _solve_starts(chain, cfg, T, q[:, None, :], _round_iters(round_iters),
                                True, None)
    return _finish(out, tr, nt, lead, "single")


def _random_trials(chain, T_target, k, q0, config, seed, iters_per_trial, round_iters,
                   overrides, parallel):
    k = _positive_int(k, "k")
    T, q, cfg, lead = _prep(chain, T_target, q0, config, overrides)
    rnd = _random_starts(chain, k - 1, seed, T.dtype)
    starts = np.concatenate([q[:, None, :], np.broadcast_to(rnd, (len(T),) + rnd.shape)], 1)
    out, tr, nt = _solve_starts(chain, cfg, T, starts, _round_iters(round_iters), parallel,
                                _check_iters(iters_per_trial))
    return _finish(out, tr, nt, lead, f"{'parallel' if parallel else 'serial'}:{k}")


def serial_trials(chain: Chain, T_target, k: int = 3, q0=None, config=None, *, seed: int = 0,
                  iters_per_trial: int | None = None, round_iters: int = 5,
                  **overrides) -> MultiStartResult:
    """Test 8 (MSPT-k): up to ``k`` trials of ``MNI // k`` iterations (or
    ``iters_per_trial``), trial 0 from ``q0``, the others from random in-limit configurations
    (drawn from ``seed``); only unsolved targets go on to the next trial."""
    return _random_trials(chain, T_target, k, q0, config, seed, iters_per_trial, round_iters,
                          overrides, parallel=False)


def parallel_trials(chain: Chain, T_target, k: int = 8, q0=None, config=None, *,
                    seed: int = 0, iters_per_trial: int | None = None, round_iters: int = 5,
                    **overrides) -> MultiStartResult:
    """``q0`` and ``k - 1`` random starts iterated at once (full MNI each, or
    ``iters_per_trial``); a target's trials stop after the round in which one succeeded."""
    return _random_trials(chain, T_target, k, q0, config, seed, iters_per_trial, round_iters,
                          overrides, parallel=True)


_INDEX_CACHE: dict = {}


def default_seed_index(chain: Chain, ee: int = 0, *, n: int = 10_000, seed: int = 0,
                       cache_path=None):
    """The kd-tree index over the thesis's RND10000 bank (random in-limit configurations,
    cached on disk by :func:`jaxik.kdtree.seed_bank`), kept in memory per chain/settings."""
    from .kdtree import build_seed_index, chain_key, seed_bank

    key = (chain_key(chain), int(ee), int(n), int(seed), str(cache_path),
           str(jnp.result_type(float)))
    if key not in _INDEX_CACHE:
        bank = seed_bank(chain, "random", n=n, seed=seed, ee=ee, cache_path=cache_path)
        _INDEX_CACHE[key] = build_seed_index(bank, cache_path=cache_path)
    return _INDEX_CACHE[key]


def _as_index(chain, bank, ee, seed):
    from .kdtree import SeedBank, SeedIndex, build_seed_index

    if bank is None:
        return default_seed_index(chain, ee, seed=seed)
    if isinstance(bank, SeedIndex):
        return bank
    if isinstance(bank, SeedBank):
        return build_seed_index(bank)
    raise ValueError(f"bank must be None, a jaxik.kdtree.SeedBank or SeedIndex, got "
                     f"{type(bank).__name__}")


def kdtree_trials(chain: Chain, T_target, k: int = 10, config=None, *, bank=None,
                  parallel: bool = False, seed: int = 0, iters_per_trial: int | None = None,
                  round_iters: int = 5, **overrides) -> MultiStartResult:
    """Tests 9-10: the ``k`` bank configurations nearest each target (pose features, exact
    k-NN, :func:`jaxik.kdtree.lookup`) as starting points, nearest first; serially with
    ``MNI // k`` iterations each or, ``parallel=True``, all at once with the full MNI.
    ``bank``: a SeedBank / SeedIndex, or None for the RND10000 bank of ``seed``."""
    from .kdtree import lookup

    k = _positive_int(k, "k")
    T, q, cfg, lead = _prep(chain, T_target, None, config, overrides)
    index = _as_index(chain, bank, cfg.ee, _nonneg_int(seed, "seed"))
    if k > index.tree.n_points:
        raise ValueError(f"k must be at most the bank size {index.tree.n_points}, got {k}")
    # queries padded to a power of two, so that a varying number of targets (the later
    # stages of a cascade) reuses a few compiled query shapes
    n = len(T)
    Tp = np.concatenate([T, np.repeat(T[:1], _bucket(n) - n, axis=0)]) if n else T
    starts = np.asarray(lookup(index, jnp.asarray(Tp), k)[0], T.dtype)[:n]
    out, tr, nt = _solve_starts(chain, cfg, T, starts, _round_iters(round_iters),
                                bool(parallel), _check_iters(iters_per_trial))
    return _finish(out, tr, nt, lead, f"kdtree:{k}" + (":parallel" if parallel else ""))


_HAS_MNI = re.compile(r"(?i)(^|-)MNI\d+($|-)")
_HAS_CRIT = re.compile(r"(?i)(^|-)(STRICT|THESIS)($|-)")


def _race_configs(configs, base: SolverConfig):
    out = []
    for i, c in enumerate(configs):
        if isinstance(c, str):
            if not c.strip():
                raise ValueError(f"configs[{i}] is an empty config key")
            cc = make_config(c)
            ch = {}
            if not _HAS_MNI.search(c):
                ch["max_iters"] = base.max_iters
            if not _HAS_CRIT.search(c):
                ch.update(criterion=base.criterion, pos_tol=base.pos_tol, rot_tol=base.rot_tol)
            cc = cc.replace(**ch) if ch else cc
        elif isinstance(c, SolverConfig):
            cc = c
        else:
            raise ValueError(f"configs[{i}] must be a thesis key string or a SolverConfig, "
                             f"got {type(c).__name__}")
        out.append(cc)
    return out


def race(chain: Chain, T_target, configs, q0=None, config=None, *, round_iters: int = 5,
         **overrides) -> MultiStartResult:
    """A race of settings (6.5, "Parallel Computation"): every target is solved from ``q0``
    by each config of ``configs`` (keys or SolverConfigs), all advanced round by round in one
    schedule; the first setting to succeed stops the others (ties: the lower index). ``trial``
    is the index of the winning config."""
    if isinstance(configs, (str, SolverConfig)) or not hasattr(configs, "__len__") \
            or len(configs) == 0:
        raise ValueError("configs must be a non-empty sequence of config keys / SolverConfigs")
    T, q, cfg, lead = _prep(chain, T_target, q0, config, overrides)
    cfgs = _race_configs(list(configs), cfg)
    N = len(T)
    sets = []
    for i, c in enumerate(cfgs):
        _, _, ci, _ = prepare(chain, T[:1], q[:1], c, {})
        sets.extend(_blocks(chain, ci, T, q, np.arange(N), np.full(N, i), T.dtype))
    _run_lane_sets(chain, sets, N, _round_iters(round_iters))
    out, tr, nt = _pick(sets, N, cfg)
    return _finish(out, tr, nt, lead, "race:" + "|".join(c.name for c in cfgs))


@jax.jit
def _midpose_core(Ta, Tb):
    Ra, Rb = Ta[..., :3, :3], Tb[..., :3, :3]
    dR = jnp.swapaxes(Ra, -1, -2) @ Rb
    R = Ra @ so3_exp(0.5 * so3_log(dR))
    p = 0.5 * (Ta[..., :3, 3] + Tb[..., :3, 3])
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], Ta.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def midpose(T_a, T_b):
    """The pose halfway between ``T_a`` and ``T_b`` (``(..., 4, 4)``): positions averaged,
    orientation by slerp, ``R_a exp(log(R_a^T R_b) / 2)``."""
    from .solvers.api import check_targets

    Ta = check_targets(T_a, "T_a")
    Tb = check_targets(T_b, "T_b")
    return _midpose_core(Ta, Tb.astype(Ta.dtype))


def _stepwise_rec(chain, cfg, T, qs, depth, ri):
    b = _blocks(chain, cfg, T, qs, np.arange(len(T)), np.zeros(len(T)), T.dtype)
    _run_lane_sets(chain, b, len(T), ri, stop_groups=False)
    r = _outs(b)
    r["iterations"] = r["iterations"].astype(np.int64)
    succ = r["success"].astype(bool)
    wp = np.where(succ, 0, -1).astype(np.int64)
    if depth == 0 or succ.all():
        return r, wp
    idx = np.flatnonzero(~succ)
    Ts = np.asarray(fk(chain, jnp.asarray(qs[idx]), cfg.ee), T.dtype)
    Tm = np.asarray(_midpose_core(jnp.asarray(Ts), jnp.asarray(T[idx])), T.dtype)
    rm, wpm = _stepwise_rec(chain, cfg, Tm, qs[idx], depth - 1, ri)
    r2, wp2 = _stepwise_rec(chain, cfg, T[idx], rm["q"].astype(T.dtype), depth - 1, ri)
    s2 = r2["success"].astype(bool)
    better = s2 | (_score(r2["pos_err"], r2["rot_err"], cfg)
                   < _score(r["pos_err"][idx], r["rot_err"][idx], cfg))
    spent = r["iterations"][idx] + rm["iterations"] + r2["iterations"]
    for k in _FIELDS:
        r[k][idx[better]] = r2[k][better]
    r["iterations"][idx] = spent
    wp[idx[s2]] = 1 + np.maximum(wpm[s2], 0) + wp2[s2]
    return r, wp


def stepwise(chain: Chain, T_target, depth: int = 2, q0=None, config=None, *,
             round_iters: int = 5, **overrides) -> MultiStartResult:
    """The binary stepwise approach of 6.5: solve from ``q0``; where that fails, solve (this
    way, recursively) the pose halfway between ``fk(q0)`` and the target (:func:`midpose`),
    then resume towards the target from the configuration reached, up to ``depth`` levels of
    halving (at most ``2^(depth+1) - 1`` solves per target). ``trial`` is the number of
    intermediate waypoint poses on the path that solved the target (-1: unsolved)."""
    depth = _nonneg_int(depth, "depth")
    if depth > 8:
        raise ValueError(f"depth must be at most 8 (2^(depth+1) - 1 solves), got {depth}")
    T, q, cfg, lead = _prep(chain, T_target, q0, config, overrides)
    r, wp = _stepwise_rec(chain, cfg, T, q, depth, _round_iters(round_iters))
    r["iterations"] = np.minimum(r["iterations"], np.iinfo(np.int32).max).astype(np.int32)
    n_tr = np.ones(len(T), np.int32)
    return _finish(r, wp.astype(np.int32), n_tr, lead, f"stepwise:{depth}")


def cascade(chain: Chain, T_target, stages, q0=None, config=None, *, bank=None,
            seed: int = 0, round_iters: int = 5, iters_per_trial: int | None = None,
            **overrides) -> MultiStartResult:
    """Strategies one after the other (``"kdtree:1,parallel:8"``): every target is solved
    by the first stage; the targets it leaves unsolved go on to the next stage, and so on.
    A cheap first stage solves most targets in a few iterations, so the expensive ones
    (many parallel trials) only run where they are needed. Per target: the answer of the
    stage that solved it (else the best of all stages by normalised error), ``stage`` its
    index, ``trial`` the winning trial within that stage, ``iterations`` and ``n_trials``
    summed over the stages. ``q0`` is used by the stages that take one (not ``kdtree``)."""
    if isinstance(stages, str) or not hasattr(stages, "__len__") or len(stages) == 0:
        raise ValueError("stages must be a non-empty sequence of strategy strings")
    for st in stages:
        if parse_strategy(st)[0] == "cascade":
            raise ValueError(f"stages: a cascade stage cannot itself be a cascade, got {st!r}")
    T, q, cfg, lead = _prep(chain, T_target, q0, config, overrides)
    N = len(T)
    out = None
    stage = np.full(N, -1, np.int32)
    todo = np.arange(N)
    for i, st in enumerate(stages):
        if len(todo) == 0:
            break
        is_kd = parse_strategy(st)[0] == "kdtree"
        r = multistart_solve(chain, T[todo], st, q0=None if is_kd else q[todo], config=cfg,
                             bank=bank if is_kd else None, seed=seed, round_iters=round_iters,
                             iters_per_trial=iters_per_trial)
        if out is None:
            out = {k: np.asarray(getattr(r, k)).copy() for k in _FIELDS + ("trial", "n_trials")}
            out["iterations"] = out["iterations"].astype(np.int64)
            out["n_trials"] = out["n_trials"].astype(np.int64)
        else:
            succ = np.asarray(r.success, bool)
            better = succ | (_score(r.pos_err, r.rot_err, cfg)
                             < _score(out["pos_err"][todo], out["rot_err"][todo], cfg))
            for k in _FIELDS + ("trial",):
                if k != "iterations":
                    out[k][todo[better]] = np.asarray(getattr(r, k))[better]
            out["iterations"][todo] += np.asarray(r.iterations, np.int64)
            out["n_trials"][todo] += np.asarray(r.n_trials, np.int64)
        ok = np.asarray(r.success, bool)
        stage[todo[ok]] = i
        todo = todo[~ok]
    out["trial"] = np.where(stage >= 0, out["trial"], -1).astype(np.int32)
    out["iterations"] = np.minimum(out["iterations"], np.iinfo(np.int32).max).astype(np.int32)
    trial, n_tr = out.pop("trial"), out.pop("n_trials")
    res = _finish(out, trial, n_tr, lead, ",".join(stages))
    return res._replace(stage=stage.reshape(lead))


# ---------------------------------------------------------------------- entry point
def parse_strategy(strategy: str):
    """``"serial:6"`` -> ``("serial", {"k": 6})``, ``"kdtree:10:parallel"``,
    ``"race:KEY1|KEY2"`` -> ``("race", {"configs": [...]})``, ``"stepwise:3"``, ``"single"``,
    ``"kdtree:1,parallel:8"`` -> ``("cascade", {"stages": ["kdtree:1", "parallel:8"]})``.
    Raises ValueError naming ``strategy`` for anything else."""
    if not isinstance(strategy, str):
        raise ValueError(f"strategy must be a string such as 'kdtree:10', got "
                         f"{type(strategy).__name__}")
    if "," in strategy:
        stages = [t.strip() for t in strategy.split(",")]
        if any(not t for t in stages):
            raise ValueError(f"strategy: a cascade is 'A,B' with non-empty stages, got "
                             f"{strategy!r}")
        for t in stages:
            parse_strategy(t)
        return "cascade", {"stages": stages}
    s = strategy.strip()
    name, _, rest = s.partition(":")
    name = name.strip().lower()
    if name not in STRATEGIES:
        raise ValueError(f"strategy must start with one of {list(STRATEGIES)}, got "
                         f"{strategy!r}")
    if name == "race":
        keys = [t.strip() for t in rest.split("|")]
        if not rest.strip() or any(not t for t in keys):
            raise ValueError(f"strategy 'race' needs configs: 'race:KEY1|KEY2', got "
                             f"{strategy!r}")
        return name, {"configs": keys}
    parts = [p.strip().lower() for p in rest.split(":")] if rest else []
    if name == "single":
        if parts:
            raise ValueError(f"strategy 'single' takes no count, got {strategy!r}")
        return name, {}
    if not parts or not re.fullmatch(r"\d+", parts[0]):
        raise ValueError(f"strategy {name!r} needs a count, e.g. '{name}:4', got {strategy!r}")
    n = int(parts[0])
    extra = parts[1:]
    if name == "stepwise":
        if extra or n > 8:
            raise ValueError(f"strategy must be 'stepwise:D' with 0 <= D <= 8, got "
                             f"{strategy!r}")
        return name, {"depth": n}
    if n < 1:
        raise ValueError(f"strategy count must be >= 1, got {strategy!r}")
    if name == "kdtree":
        if extra not in ([], ["serial"], ["parallel"]):
            raise ValueError(f"strategy must be 'kdtree:K', 'kdtree:K:serial' or "
                             f"'kdtree:K:parallel', got {strategy!r}")
        return name, {"k": n, "parallel": extra == ["parallel"]}
    if extra:
        raise ValueError(f"strategy {name!r} takes one count, got {strategy!r}")
    return name, {"k": n}


def multistart_solve(chain: Chain, T_target, strategy: str = "kdtree:10", q0=None,
                     config=None, *, bank=None, seed: int = 0, round_iters: int = 5,
                     iters_per_trial: int | None = None, **overrides) -> MultiStartResult:
    """Solve IK for ``T_target`` ``(..., 4, 4)`` with a multi-start ``strategy`` (see the
    module docstring: ``"single"``, ``"serial:K"``, ``"kdtree:K"``, ``"kdtree:K:parallel"``,
    ``"parallel:K"``, ``"race:KEY1|KEY2"``, ``"stepwise:D"``). ``config`` / ``overrides`` as
    in :func:`jaxik.solvers.solve`; ``bank`` (kdtree) a SeedBank / SeedIndex or None;
    ``seed`` for the random starts and the default bank. Host-side (not under ``jit``)."""
    name, kw = parse_strategy(strategy)
    ri = _round_iters(round_iters)
    if name == "cascade":
        return cascade(chain, T_target, kw["stages"], q0, config, bank=bank, seed=seed,
                       round_iters=ri, iters_per_trial=iters_per_trial, **overrides)
    if name == "single":
        return single_start(chain, T_target, q0, config, round_iters=ri, **overrides)
    if name == "race":
        return race(chain, T_target, kw["configs"], q0, config, round_iters=ri, **overrides)
    if name == "stepwise":
        return stepwise(chain, T_target, kw["depth"], q0, config, round_iters=ri, **overrides)
    if name == "kdtree":
        if q0 is not None:
            raise ValueError("q0: the kdtree strategy takes its starts from the seed bank; "
                             "pass q0=None")
        return kdtree_trials(chain, T_target, kw["k"], config, bank=bank,
                             parallel=kw["parallel"], seed=seed, iters_per_trial=iters_per_trial,
                             round_iters=ri, **overrides)
    fn = serial_trials if name == "serial" else parallel_trials
    return fn(chain, T_target, kw["k"], q0, config, seed=seed, iters_per_trial=iters_per_trial,
              round_iters=ri, **overrides)
