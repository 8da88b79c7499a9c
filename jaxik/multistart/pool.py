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
trial at random. A trial ends on success, after ``max_iters`` iterations, or when the config's stall exit
ends it (:class:`jaxik.solvers.SolverConfig`: ``stall_limit`` iterations in a row that do not
cut the merit by ``stall_ratio``, or the adaptive damping factor reaching ``damping_max``).

The pool is a runner of the one driver: every lane is a
:class:`jaxik.solvers.driver.LaneState` and advances by :func:`jaxik.solvers.driver.step_lane`,
so a trial here is exactly the driver's run of the same config from the same start (any
config; the default one ends stalled trials early through its stall exit). At most
:data:`MAX_LANES` lanes (measured: fewer lanes leave a shorter tail of idle lanes at the end;
:func:`jaxik.solve_batch` uses the other cores by running pieces on threads).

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
residual, ties by the lower trial) and that trial's status. ``iterations`` and ``n_trials`` count the trials up to the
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

from ..chain import Chain
from ..compile_options import jit
from ..memo import count_trace
from ..solvers import frames
from ..solvers.config import SolverConfig
from ..solvers.driver import init_lane, lane_result, run_lane, start_point
from ..solvers.result import IKResult, Status
from .hash_rng import random_start, target_hash
from .pool_bank import BANK_SIZE, bank_starts, collision_free_bank, make_bank, start_range
from .pool_lanes import ROUND_ITERS, empty_lanes, in_collision, judge_ends, run_round
from .pool_screen import chunk_size, screened_pool, screens, sparse_clearance

__all__ = ["pool_solve", "lanes_for", "MAX_LANES", "ROUND_ITERS", "TARGETS_PER_LANE"]

#: most lanes of one pool
MAX_LANES = 256
#: trials 0 .. BANK_TRIALS-1 start from seed-bank configurations (the nearest of each of
#: BANK_TRIALS slices of the bank, nearest first); measured on 8,192 targets per robot, one
#: core: mean iterations per target PUMA 18.5 -> 11.3, EXO 29.8 -> 17.3 against 1 bank trial
BANK_TRIALS = 8


#: a pool of ``n`` targets runs about ``n / TARGETS_PER_LANE`` lanes (see :func:`lanes_for`)
TARGETS_PER_LANE = 4
#: ... but at least this many (or ``n`` itself when smaller)
MIN_LANES = 8


def lanes_for(n: int) -> int:
    """Lanes of a pool for ``n`` targets: the next power of two of ``n /``
    :data:`TARGETS_PER_LANE`, at least ``min(n,`` :data:`MIN_LANES` ``)`` (rounded up to a
    power of two) and at most :data:`MAX_LANES` (a lone target runs its trials one after the
    other, the cheapest way to answer one pose).

    Fewer lanes than targets: a round's cost grows with its lanes, and most targets end
    after their first trial, so a pool as wide as its batch runs most rounds with idle lanes
    while the hard tail finishes. Measured here (2-core CPU, defaults, best of 3), 100
    targets: PUMA 4.8 ms with 32 lanes against 9.5 ms with 128, PA10 4.0 against 10.1 ms,
    EXO 18.4 against 20.6 ms; 30 PUMA targets 2.1 ms with 8 lanes against 2.6 ms with 32.
    The floor keeps a few targets that no trial solves (each runs all its trials) from
    queueing on one or two lanes. The lane count changes no answer (the pool's rules: the same
    trials and iterations per target; ``q`` up to the last bits of programs for other lane
    widths; tested)."""
    target = max(-(-int(n) // TARGETS_PER_LANE), min(int(n), MIN_LANES))
    p = 1
    while p < target and p < MAX_LANES:
        p *= 2
    return p


@jit(static_argnames=("max_trials", "lanes", "bank_size", "stats"))
def pool_solve(chain: Chain, cfg: SolverConfig, T, valid, seed, max_trials, q0=None, bank=None,
               *, lanes: int, bank_size: int = BANK_SIZE, stats: bool = False):
    """Solve targets ``T`` (N, 4, 4) (a whole-body task's stacks (N, F, 4, 4),
    :mod:`jaxik.solvers.frames`) (``valid`` (N,) marks the real ones) with the restart
    pool; see the module docstring. ``cfg``: any (dtype-cast) solver config. ``q0`` (N, dof):
    the starts of trial 0 (None: the seed-bank starts); ``bank``: :func:`make_bank` of this
    chain, seed and dtype (None: built here; ``bank_size=0``: random first starts). Returns an
    :class:`IKResult`; with ``stats=True`` also a dict with the number of loop iterations
    (``steps``) and of lane evaluations spent on targets (``lane_iters``).

    A collision constraint (``cfg.collision``) runs screening trials first, then
    constrained ones for the targets they leave (:mod:`jaxik.multistart.pool_screen`)."""
    task = getattr(cfg, "collision", None)
    if q0 is None and bank_size:
        if bank is None:
            bank = make_bank(chain, seed, T.dtype, cfg.ee, bank_size)
        bank = collision_free_bank(chain, cfg, bank)   # a collision constraint: free starts
    if task is None or not task.iterate or not task.retell or int(max_trials) < 2:
        return _pool(chain, cfg, T, valid, seed, max_trials, q0, bank, lanes, bank_size,
                     stats, None)
    return screened_pool(_pool, lanes_for, chain, cfg, T, valid, seed, max_trials, q0, bank,
                         lanes, bank_size, stats)


def _pool(chain, cfg, T, valid, seed, max_trials, q0, bank, lanes, bank_size, stats,
          start0):
    """One restart pool (:func:`pool_solve`) with ``cfg`` as it is (``bank``: ranked for
    its collision constraint already); ``start0 = (use (N,), q (N, dof))``: trial 0 of the
    targets of ``use`` starts at their ``q``."""
    count_trace("multistart.pool")
    dtype = T.dtype
    N = T.shape[0]
    n = chain.dof
    P = lanes
    slo, shi = start_range(chain, dtype)
    valid = valid & jnp.all(jnp.isfinite(T.reshape(N, -1)), axis=1)
    rows = (N,) + (1,) * (T.ndim - 1)     # a target's axes: (4, 4), or (F, 4, 4) (frames)
    Ts = jnp.where(valid.reshape(rows), T, frames.identity_target(cfg, dtype))
    hashes = jax.vmap(target_hash, in_axes=(0, None))(Ts, seed)
    near = None
    if q0 is not None:
        first = q0.astype(dtype)
    elif bank_size:
        near = bank_starts(bank, Ts, min(BANK_TRIALS, bank[0].shape[0]), valid)
        near = near if near.ndim == 3 else near[:, None]
        first = near[:, 0]
    else:
        first = jax.vmap(lambda h: random_start(h, jnp.zeros((), jnp.int32), slo,
                                                shi))(hashes)
    if start0 is not None:
        first = jnp.where(start0[0][:, None], start0[1].astype(dtype), first)
    starts = jax.vmap(random_start, in_axes=(0, 0, None, None))

    def trial_starts(g, trial):
        """Start configurations of trials ``trial`` of targets ``g`` (both (L,)): the driver
        clamps and wraps them (:func:`jaxik.solvers.driver.init_lane`)."""
        q = starts(hashes[g], trial, slo, shi)
        if near is not None:
            M = near.shape[1]
            q = jnp.where((trial < M)[:, None], near[g, jnp.clip(trial, 0, M - 1)], q)
        return jnp.where((trial == 0)[:, None], first[g], q)
    K = int(max_trials)
    big = jnp.iinfo(jnp.int32).max
    i32 = jnp.int32
    # a target no trial solves is reported at its best failed trial: NaN for invalid rows
    T_out = jnp.where(valid.reshape(rows), Ts, jnp.nan)

    if P == 1 and N == 1:
        return _one_target(chain, cfg, Ts[0], T_out[0], valid[0], trial_starts, K, stats)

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
        lanes=empty_lanes(chain, cfg, P, dtype), Tl=frames.identity_target(cfg, dtype, (P,)),
        fresh=jnp.zeros((P,), bool), qs=jnp.zeros((P, n), dtype),
        tid=jnp.full((P,), -1, i32), trial=jnp.zeros((P,), i32),
        order=order0, R=R0, items=R0, head=jnp.zeros((), i32), base=jnp.zeros((), i32),
        copies=jnp.ones((), i32),
        closed=jnp.concatenate([closed0, jnp.ones((1,), bool)]),
        win=jnp.full((N + 1,), big, i32),
        out_q=jnp.concatenate([first, jnp.zeros((1, n), dtype)]),
        out_m=jnp.full((N + 1,), jnp.inf, dtype), out_bt=jnp.full((N + 1,), big, i32),
        out_st=jnp.full((N + 1,), Status.MAX_ITERATIONS, i32),
        trial_it=jnp.zeros((N + 1, K), i32), steps=jnp.zeros((), i32), work=jnp.zeros((), i32))
    screen = screens(cfg)
    if screen:   # which lanes' trials are judged, and the winners' judged distances
        s0.update(judged=jnp.zeros((P,), bool), out_d=jnp.full((N + 1,), jnp.inf, dtype))

    def more_work(s):
        return (s["head"] < s["items"]) | ((s["base"] + s["copies"] < K) &
                                           ~jnp.all(s["closed"][:N]))

    def cond(s):
        return jnp.any(s["tid"] >= 0) | more_work(s)

    def body(s):
        L0 = s["lanes"]
        L = run_round(chain, cfg, L0, s["Tl"], s["fresh"], s["qs"])
        tid, trial = s["tid"], s["trial"]
        # lane evaluations this round (a new trial's first one is its start's)
        spent = jnp.where(s["fresh"], L.it + 1, L.it - L0.it)
        work = s["work"] + jnp.sum(jnp.where(tid >= 0, spent, 0), dtype=i32)
        g = jnp.where(tid >= 0, tid, N)
        active = (tid >= 0) & (trial < s["win"][g])
        extra = {}
        fin = active & L.done
        if screen:  # trials that reached the pose: judged on their clearance
            want = fin & L.ok & ~s["judged"]
            L, now, dist = judge_ends(chain, cfg, L, want, max(1, P // 4))
            fin = fin & ~(want & ~now)      # the rest are judged in a later round
            extra["judged"] = s["judged"] | now
        success = fin & L.ok
        ended = fin & ~L.ok
        # every trial that finished records its iteration count under its own number
        trial_it = s["trial_it"].at[jnp.where(fin, g, N), jnp.clip(trial, 0, K - 1)].set(
            L.it)
        # successes: the lowest successful trial of a target wins, whenever it finishes
        win = s["win"].at[jnp.where(success, g, N)].min(jnp.where(success, trial, big))
        winner = success & (win[g] == trial)
        out_q = s["out_q"].at[jnp.where(winner, g, N)].set(L.q)
        if screen:
            extra["out_d"] = s["out_d"].at[jnp.where(winner, g, N)].set(dist)
        won = win < big
        closed = s["closed"] | won
        closed = closed.at[N].set(True)
        # failed trials of a target not (yet) solved: the best configuration visited, ties
        # by the lower trial number
        lose = ended & ~won[g]
        ge = jnp.where(lose, g, N)
        out_m = s["out_m"].at[ge].min(jnp.where(lose, L.best_merit, jnp.inf))
        cand = lose & (L.best_merit == out_m[g])
        out_bt = jnp.where(out_m < s["out_m"], big, s["out_bt"])
        out_bt = out_bt.at[jnp.where(cand, g, N)].min(jnp.where(cand, trial, big))
        keep = cand & (out_bt[g] == trial)
        gk = jnp.where(keep, g, N)
        out_q = out_q.at[gk].set(L.best_q)
        out_st = s["out_st"].at[gk].set(L.status)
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
        # a new trial starts from a clean lane on the next round's first iteration; a freed
        # lane without work (or with a trial that can no longer win) stops
        return dict(s, lanes=L._replace(done=L.done | (free & ~take)),
                    Tl=jnp.where(take.reshape((P,) + rows[1:]), Ts[gt], s["Tl"]), fresh=take,
                    qs=jnp.where(take[:, None], jax.vmap(
                        lambda q: start_point(chain, cfg, q, dtype))(trial_starts(gt, trial)),
                        s["qs"]),
                    tid=tid, trial=trial,
                    order=order, R=R, items=items, head=head, base=base, copies=copies,
                    closed=closed, win=win, out_q=out_q, out_m=out_m, out_bt=out_bt,
                    out_st=out_st, trial_it=trial_it, steps=s["steps"] + 1, work=work,
                    **{k: (v & ~take if k == "judged" else v) for k, v in extra.items()})

    s = jax.lax.while_loop(cond, body, s0)
    win = s["win"][:N]
    won = win < big
    # the answer's bookkeeping counts the trials up to the winner (all K without one): what
    # a sequential run of the target's trials would spend, whatever ran beside it
    counted = jnp.where(won, win + 1, K)
    ks = jnp.arange(K, dtype=i32)
    iters = jnp.sum(jnp.where(ks[None, :] < counted[:, None], s["trial_it"][:N], 0), axis=1,
                    dtype=i32)
    status = jnp.where(won, Status.SUCCESS, s["out_st"][:N])
    dmin = None
    if screen:   # the winners' distances as judged; the others' computed here
        dmin = jnp.where(won, s["out_d"][:N], sparse_clearance(
            chain, cfg, s["out_q"][:N], valid & ~won, chunk_size(N)))
    res = _results(chain, cfg, T_out, s["out_q"][:N], status, iters, jnp.where(won, win, -1),
                   jnp.where(valid, counted, 0), dmin)
    if stats:
        return res, dict(steps=s["steps"], lane_iters=s["work"])
    return res


def _results(chain, cfg, T, q, status, iters, trial, n_trials, dmin=None) -> IKResult:
    """The driver's result of every target (:func:`jaxik.solvers.driver.lane_result`: true
    pose errors and the one success criterion at the returned configurations), with the
    winning trial and the number of trials counted (``dmin``: the collision constraint's
    distances at ``q`` where already known)."""
    if dmin is None:
        r = jax.vmap(lambda t, x, st, it: lane_result(chain, cfg, t, x, st, it))(
            T, q, status, iters)
    else:
        r = jax.vmap(lambda t, x, st, it, d: lane_result(chain, cfg, t, x, st, it, d))(
            T, q, status, iters, dmin)
    i32 = jnp.int32
    return r._replace(trial=jnp.where(r.success, trial, -1).astype(i32),
                      n_trials=n_trials.astype(i32))


def _one_target(chain, cfg, Tt, T_out, valid, trial_starts, K, stats):
    """The pool for one target on one lane, without the work list: its trials one after the
    other, each the driver's own loop (the same starts, iterations and trial order as
    :func:`pool_solve` with one lane, and none of its bookkeeping, which for a single pose
    costs more than the iterations)."""
    i32 = jnp.int32
    zero = jnp.zeros((), i32)

    def cond(c):
        return ~c["done"]

    def body(c):
        t = c["t"]
        q0 = trial_starts(jnp.zeros((1,), i32), t[None])[0]
        L = run_lane(chain, cfg, Tt, init_lane(chain, cfg, Tt, q0))
        if screens(cfg):   # a trial that reached the pose: judged on its clearance
            L = in_collision(cfg, L, L.ok, frames.clearance(chain, cfg, L.q))
        ok = L.ok
        better = ~ok & (L.best_merit < c["best_m"])
        return dict(t=t + 1, done=ok | (t + 1 >= K),
                    q=jnp.where(ok, L.q, jnp.where(better, L.best_q, c["q"])),
                    best_m=jnp.where(better, L.best_merit, c["best_m"]),
                    st=jnp.where(ok, Status.SUCCESS, jnp.where(better, L.status, c["st"])),
                    tot=c["tot"] + L.it, n=c["n"] + 1, win=jnp.where(ok, t, c["win"]),
                    work=c["work"] + L.it + 1)

    c0 = dict(t=zero, done=~valid, q=trial_starts(jnp.zeros((1,), i32), zero[None])[0],
              best_m=jnp.full((), jnp.inf, Tt.dtype),
              st=jnp.asarray(Status.MAX_ITERATIONS, i32), tot=zero, n=zero,
              win=jnp.full((), -1, i32), work=zero)
    c = jax.lax.while_loop(cond, body, c0)
    res = _results(chain, cfg, T_out[None], c["q"][None], c["st"][None], c["tot"][None],
                   c["win"][None], c["n"][None])
    if stats:
        return res, dict(steps=c["t"], lane_iters=c["work"])
    return res

