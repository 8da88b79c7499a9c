"""The restart pool: jaxik's default multi-start, one compiled loop over a fixed set of lanes.

``seeds="restart:K"``: every target gets up to ``K`` trials. Trials ``0 ..``
:data:`BANK_TRIALS` ``- 1`` start from a small seed bank
(:data:`jaxik.multistart.pool_bank.BANK_SIZE` random configurations, nearest by pose
features): the bank is cut into :data:`BANK_TRIALS` slices and each slice gives its nearest
configuration, nearest first, so trial 0 starts from the nearest of the whole bank and the next
trials from near but different configurations (other solution branches are often among them).
Later trials start from random in-limit configurations drawn from a hash of (``seed``, the
target's pose, the trial number), so a trial's path depends on its target alone
(:mod:`jaxik.multistart.hash_rng`). With ``q0`` given, trial 0 starts there and every later
trial at random. A trial ends on success, after ``max_iters`` iterations, or when it stalls
(:mod:`jaxik.multistart.pool_lanes`: ``SLOW_LIMIT`` iterations in a row that do not cut the
squared residual by ``SLOW_RATIO``, or the adaptive damping factor reaching ``damping_max``).

This is a second loop beside :mod:`jaxik.solvers.driver`, written for the one configuration
:mod:`jaxik.solvers.lm` computes: its lane state is what that configuration needs and no more
(every other solver runs in the driver). At most :data:`MAX_LANES` lanes (measured: fewer
lanes leave a shorter tail of idle lanes at the end; :func:`jaxik.solve_batch` uses the other
cores by running pieces on threads).

Scheduling. ``lanes`` lanes iterate at once. A lane whose trial ends takes the next item of
a work list: first every target's trial 0, then, round by round, the next trial of every
target still unsolved (targets not currently running first; when fewer targets are left than
lanes are free, each gets several consecutive trials in the round). So lanes never idle while
work is left, and the last hard targets get many trials in parallel.

One answer per target. A target's trials form a fixed sequence (trial ``t`` starts where the
target, ``seed`` and ``t`` say, and runs the same iterations wherever it runs), and the answer
is the lowest-numbered successful trial: a successful trial stops the target's higher trials,
but the target waits for its lower trials still running (one of them may win instead). A
target no trial solves returns the best configuration its ``K`` trials visited (lowest
residual, ties by the lower trial). ``iterations`` and ``n_trials`` count the trials up to the
winner (all ``K`` without one), what running the trials one after the other would spend. So
success, status, trial, iterations, n_trials and ``q`` do not depend on the other targets of
the call, the batch order, the lane count or how :func:`jaxik.solve_batch` splits the batch
(``q`` bitwise where the same program runs; across programs for other batch sizes, the last
bits of XLA's rounding may differ). Everything is fixed-shape, so the pool runs under ``jit``
and ``vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..compile_options import jit
from ..kinematics import ee_pose_lane
from ..memo import count_trace
from ..metrics import success as _success
from ..solvers import lm
from ..solvers.config import SolverConfig
from ..solvers.linalg import dsum
from ..solvers.result import IKResult, Status
from .hash_rng import random_start, target_hash
from .pool_bank import BANK_SIZE, bank_starts, limits, make_bank
from .pool_lanes import ROUND_ITERS, empty_lanes, lm_iteration, run_round

__all__ = ["pool_solve", "lanes_for", "MAX_LANES", "ROUND_ITERS"]

#: most lanes of one pool
MAX_LANES = 256
#: trials 0 .. BANK_TRIALS-1 start from seed-bank configurations (the nearest of each of
#: BANK_TRIALS slices of the bank, nearest first); measured on 8,192 targets per robot, one
#: core: mean iterations per target PUMA 18.5 -> 11.3, EXO 29.8 -> 17.3 against 1 bank trial
BANK_TRIALS = 8


def lanes_for(n: int) -> int:
    """Lanes of a pool for ``n`` targets: the next power of two, at most :data:`MAX_LANES`
    (a lone target runs its trials one after the other, the cheapest way to answer one pose)."""
    p = 1
    while p < n and p < MAX_LANES:
        p *= 2
    return p


@jit(static_argnames=("max_trials", "lanes", "bank_size", "stats"))
def pool_solve(chain: Chain, cfg: SolverConfig, T, valid, seed, max_trials, q0=None, bank=None,
               *, lanes: int, bank_size: int = BANK_SIZE, stats: bool = False):
    """Solve targets ``T`` (N, 4, 4) (``valid`` (N,) marks the real ones) with the restart
    pool; see the module docstring. ``q0`` (N, dof): the starts of trial 0 (None: the
    seed-bank starts); ``bank``: :func:`make_bank` of this chain, seed and
    dtype (None: built here; ``bank_size=0``: random first starts). ``cfg`` must be a
    configuration :mod:`jaxik.solvers.lm` computes. Returns an :class:`IKResult`; with ``stats=True`` also a dict with the number
    of loop iterations (``steps``) and of lane-iterations spent on targets (``lane_iters``)."""
    count_trace("multistart.pool")
    why = lm.unsupported(cfg)
    if why is not None:  # pragma: no cover - checked by the callers with a clear message
        raise ValueError(f"config: the restart strategy needs {why}")
    dtype = T.dtype
    N = T.shape[0]
    n = chain.dof
    P = lanes
    ee = cfg.ee
    lo, hi, slo, shi, wrap_mask, _ = limits(chain, dtype)
    valid = valid & jnp.all(jnp.isfinite(T.reshape(N, -1)), axis=1)
    Ts = jnp.where(valid[:, None, None], T, jnp.eye(4, dtype=dtype))
    hashes = jax.vmap(target_hash, in_axes=(0, None))(Ts, seed)
    near = None
    if q0 is not None:
        first = lm.project(jnp.where(jnp.isfinite(q0), q0, 0.0).astype(dtype), lo, hi,
                           wrap_mask)
    elif bank_size:
        if bank is None:
            bank = make_bank(chain, seed, dtype, ee, bank_size)
        near = bank_starts(bank, Ts, min(BANK_TRIALS, bank[0].shape[0]), valid)
        near = lm.project(near if near.ndim == 3 else near[:, None], lo, hi, wrap_mask)
        first = near[:, 0]
    else:
        first = lm.project(jax.vmap(lambda h: random_start(h, jnp.zeros((), jnp.int32), slo,
                                                           shi))(hashes), lo, hi, wrap_mask)
    starts = jax.vmap(random_start, in_axes=(0, 0, None, None))

    def trial_starts(g, trial):
        """Start configurations of trials ``trial`` of targets ``g`` (both (L,))."""
        q = lm.project(starts(hashes[g], trial, slo, shi), lo, hi, wrap_mask)
        if near is not None:
            M = near.shape[1]
            q = jnp.where((trial < M)[:, None], near[g, jnp.clip(trial, 0, M - 1)], q)
        return jnp.where((trial == 0)[:, None], first[g], q)
    K = int(max_trials)
    lam0 = jnp.asarray(cfg.damping_factor, dtype)
    big = jnp.iinfo(jnp.int32).max
    i32 = jnp.int32

    # the work list of a round: unsolved targets not running first, then running ones
    def rebuild(solved, running):
        """The stable order of (unsolved and idle, unsolved and running, solved) and the
        number of unsolved targets: a stable sort by that key, as three running counts and
        one scatter (linear in N; a sort of N keys per round measured several times slower)."""
        k0, k1 = ~solved & ~running, ~solved & running
        c0, c1, c2 = (jnp.cumsum(x.astype(i32)) for x in (k0, k1, solved))
        n0, n1 = c0[-1], c1[-1]
        pos = jnp.where(k0, c0 - 1, jnp.where(k1, n0 + c1 - 1, n0 + n1 + c2 - 1))
        order = jnp.zeros((N,), i32).at[pos].set(jnp.arange(N, dtype=i32),
                                                 unique_indices=True)
        return order, (n0 + n1).astype(i32)

    closed0 = ~valid
    order0, R0 = rebuild(closed0, jnp.zeros((N,), bool))
    s0 = dict(
        empty_lanes(P, n, dtype, lam0),
        tid=jnp.full((P,), -1, i32), trial=jnp.zeros((P,), i32),
        order=order0, R=R0, items=R0, head=jnp.zeros((), i32), base=jnp.zeros((), i32),
        copies=jnp.ones((), i32),
        closed=jnp.concatenate([closed0, jnp.ones((1,), bool)]),
        win=jnp.full((N + 1,), big, i32),
        out_q=jnp.concatenate([first, jnp.zeros((1, n), dtype)]),
        out_m=jnp.full((N + 1,), jnp.inf, dtype), out_bt=jnp.full((N + 1,), big, i32),
        trial_it=jnp.zeros((N + 1, K), i32), steps=jnp.zeros((), i32), work=jnp.zeros((), i32))

    def more_work(s):
        return (s["head"] < s["items"]) | ((s["base"] + s["copies"] < K) &
                                           ~jnp.all(s["closed"][:N]))

    def cond(s):
        return jnp.any(s["tid"] >= 0) | more_work(s)

    iterate = lm_iteration(chain, cfg, dtype, lo, hi, wrap_mask)

    if P == 1 and N == 1:
        return _one_target(s0, iterate, valid, first, trial_starts, Ts, K, lo, hi, chain,
                           cfg, stats)

    def body(s):
        it0 = s["it"]
        s = dict(s, **run_round(iterate, s))
        tid, trial = s["tid"], s["trial"]
        work = s["work"] + jnp.sum(jnp.where(tid >= 0, s["it"] - it0, 0), dtype=i32)
        g = jnp.where(tid >= 0, tid, N)
        active = (tid >= 0) & (trial < s["win"][g])
        success = active & s["succ"]
        ended = active & s["ended"]
        q, bq, bm = s["q"], s["bq"], s["bm"]
        # every trial that finished records its iteration count under its own number
        fin = success | ended
        trial_it = s["trial_it"].at[jnp.where(fin, g, N), jnp.clip(trial, 0, K - 1)].set(
            s["it"])
        # successes: the lowest successful trial of a target wins, whenever it finishes
        win = s["win"].at[jnp.where(success, g, N)].min(jnp.where(success, trial, big))
        winner = success & (win[g] == trial)
        out_q = s["out_q"].at[jnp.where(winner, g, N)].set(q)
        won = win < big
        closed = s["closed"] | won
        closed = closed.at[N].set(True)
        # failed trials of a target not (yet) solved: the best configuration visited, ties
        # by the lower trial number
        lose = ended & ~won[g]
        ge = jnp.where(lose, g, N)
        out_m = s["out_m"].at[ge].min(jnp.where(lose, bm, jnp.inf))
        cand = lose & (bm == out_m[g])
        out_bt = jnp.where(out_m < s["out_m"], big, s["out_bt"])
        out_bt = out_bt.at[jnp.where(cand, g, N)].min(jnp.where(cand, trial, big))
        keep = cand & (out_bt[g] == trial)
        out_q = out_q.at[jnp.where(keep, g, N)].set(bq)
        # lanes free: idle, finished, or running a trial above its target's winner (which
        # can no longer win); trials below a winner run on, one of them may win instead
        free = ~active | fin | (trial >= win[g])
        running = jnp.zeros((N + 1,), bool).at[jnp.where(free, N, g)].set(True)[:N]
        # a new round lists every unsolved target once, or several times (consecutive trial
        # numbers) when there are more free lanes than targets left
        n_free = jnp.sum(free).astype(i32)
        nxt = s["base"] + s["copies"]
        need = (n_free > 0) & (s["head"] >= s["items"]) & (nxt < K) & ~jnp.all(closed[:N])

        def new_round():
            order, R = rebuild(closed[:N], running)
            copies = jnp.clip(n_free // jnp.maximum(R, 1), 1, K - nxt).astype(i32)
            return order, R, R * copies, jnp.zeros((), i32), nxt, copies

        order, R, items, head, base, copies = jax.lax.cond(
            need, new_round,
            lambda: (s["order"], s["R"], s["items"], s["head"], s["base"], s["copies"]))
        rank = (jnp.cumsum(free.astype(i32)) - 1).astype(i32)
        pos = head + rank
        take = free & (pos < items)
        Rs = jnp.maximum(R, 1)
        new = order[jnp.clip(pos % Rs, 0, N - 1)]
        head = head + jnp.sum(take).astype(i32)
        take = take & ~closed[new]      # a target solved since its round was listed
        tid = jnp.where(free, jnp.where(take, new, -1), tid)
        trial = jnp.where(take, base + pos // Rs, trial).astype(i32)
        gt = jnp.where(tid >= 0, tid, 0)
        q_new = trial_starts(gt, trial)
        t2 = take[:, None]
        # a new trial starts from a clean lane (the damping and the stall count restart on
        # its first iteration): nothing of the previous trial is carried
        return dict(s, tid=tid, trial=trial, it=jnp.where(take, 0, s["it"]),
                    qc=jnp.where(t2, q_new, s["qc"]), q=jnp.where(t2, q_new, q),
                    e=jnp.where(t2, 0.0, s["e"]), J=jnp.where(take[:, None, None], 0.0, s["J"]),
                    m=jnp.where(take, jnp.inf, s["m"]),
                    Rt=jnp.where(take[:, None, None], Ts[gt, :3, :3], s["Rt"]),
                    pt=jnp.where(t2, Ts[gt, :3, 3], s["pt"]), bq=jnp.where(t2, q_new, bq),
                    bm=jnp.where(take, jnp.inf, bm), live=take | (s["live"] & ~free),
                    succ=s["succ"] & ~free, ended=s["ended"] & ~free,
                    order=order, R=R, items=items, head=head, base=base, copies=copies,
                    closed=closed, win=win, out_q=out_q, out_m=out_m, out_bt=out_bt,
                    trial_it=trial_it, steps=s["steps"] + 1, work=work)

    s = jax.lax.while_loop(cond, body, s0)
    q = s["out_q"][:N]
    win = s["win"][:N]
    won = win < big
    # the answer's bookkeeping counts the trials up to the winner (all K without one): what
    # a sequential run of the target's trials would spend, whatever ran beside it
    counted = jnp.where(won, win + 1, K)
    ks = jnp.arange(K, dtype=i32)
    iters = jnp.sum(jnp.where(ks[None, :] < counted[:, None], s["trial_it"][:N], 0), axis=1,
                    dtype=i32)
    res = _finalize(chain, cfg, Ts, valid, q, iters, jnp.where(won, win, -1),
                    jnp.where(valid, counted, 0), lo, hi)
    if stats:
        return res, dict(steps=s["steps"], lane_iters=s["work"])
    return res


def _one_target(s0, iterate, valid, first, trial_starts, Ts, K, lo, hi, chain, cfg, stats):
    """The pool for one target on one lane, without the work list: its trials one after the
    other (the same iterations, starts and trial order as :func:`pool_solve` with one lane,
    and none of its bookkeeping, which for a single pose costs more than the iterations)."""
    i32 = jnp.int32
    c0 = dict(s0, tid=jnp.zeros((1,), i32), qc=first, bq=first, live=valid,
              Rt=Ts[:, :3, :3], pt=Ts[:, :3, 3])
    extra = dict(done=~valid[0], best_q=first[0], best_m=jnp.full((), jnp.inf, first.dtype),
                 tot=jnp.zeros((), i32), n=jnp.where(valid[0], 1, 0).astype(i32),
                 win=jnp.full((), -1, i32), steps=jnp.zeros((), i32))

    def cond(st):
        return ~st[1]["done"]

    def body(st):
        c, x = st
        it0 = c["it"][0]
        c = dict(c, **run_round(iterate, c))
        spent = c["it"][0] - it0
        ok, ended = c["succ"][0], c["ended"][0]
        better = ended & (c["bm"][0] < x["best_m"])
        best_q = jnp.where(ok, c["q"][0], jnp.where(better, c["bq"][0], x["best_q"]))
        best_m = jnp.where(better, c["bm"][0], x["best_m"])
        trial = c["trial"][0]
        again = ended & (trial + 1 < K)
        nt = trial + 1
        qn = trial_starts(jnp.zeros((1,), i32), nt[None])[0]
        c = dict(c, trial=jnp.where(again, nt, c["trial"]).astype(i32),
                 it=jnp.where(again, 0, c["it"]), qc=jnp.where(again, qn[None], c["qc"]),
                 q=jnp.where(again, qn[None], c["q"]), e=jnp.where(again, 0.0, c["e"]),
                 J=jnp.where(again, 0.0, c["J"]), m=jnp.where(again, jnp.inf, c["m"]),
                 bq=jnp.where(again, qn[None], c["bq"]),
                 bm=jnp.where(again, jnp.inf, c["bm"]), live=c["live"] | again,
                 ended=c["ended"] & ~again)
        x = dict(done=ok | (ended & ~again), best_q=best_q, best_m=best_m,
                 tot=x["tot"] + spent, n=x["n"] + again.astype(i32),
                 win=jnp.where(ok, trial, x["win"]), steps=x["steps"] + 1)
        return c, x

    c, x = jax.lax.while_loop(cond, body, (c0, extra))
    res = _finalize(chain, cfg, Ts, valid, x["best_q"][None], x["tot"][None], x["win"][None],
                    x["n"][None], lo, hi)
    if stats:
        return res, dict(steps=x["steps"], lane_iters=x["tot"])
    return res


def _finalize(chain, cfg, T, valid, q, iters, trial, n_trials, lo, hi):
    """True pose errors and the one success criterion (:mod:`jaxik.metrics.success`) at the
    returned configurations; unlimited revolute joints reported in (-pi, pi]."""
    kinds = chain.active_kinds
    free = jnp.asarray(np.array([k == "revolute" for k in kinds], bool) &
                       ~np.asarray(chain.limited, bool))
    q = jnp.where(free, np.pi - jnp.mod(np.pi - q, 2.0 * np.pi), q)
    Ta = jax.vmap(lambda x: ee_pose_lane(chain, x, cfg.ee))(q)
    pos, rot = _success.pose_errors(Ta, T)
    reached = _success.evaluate(cfg.criterion, Ta, T, cfg.pos_tol, cfg.rot_tol).success & valid
    inr = jnp.all((q >= lo) & (q <= hi), axis=1)
    success = reached & inr
    e_p = Ta[:, :3, 3] - T[:, :3, 3]
    zero = jnp.zeros((), T.dtype)
    status = jnp.where(success, Status.SUCCESS,
                       jnp.where(reached & ~inr, Status.OUT_OF_RANGE, Status.MAX_ITERATIONS))
    status = jnp.where(valid, status, Status.INVALID_TARGET).astype(jnp.int32)
    i32 = jnp.int32
    return IKResult(q=q, success=success, reached=reached, in_range=inr, iterations=iters,
                    pos_err=jnp.where(valid, pos, zero), rot_err=jnp.where(valid, rot, zero),
                    residual_norm=jnp.where(valid, jnp.sqrt(dsum(e_p * e_p) + rot * rot), zero),
                    status=status, trial=jnp.where(success, trial, -1).astype(i32),
                    n_trials=n_trials.astype(i32),
                    stage=jnp.where(success, 0, -1).astype(i32))
