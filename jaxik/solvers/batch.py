"""Large target arrays: :func:`solve_batch`.

Under ``vmap`` a ``while_loop`` runs until its slowest lane ends, so a few hard targets would
hold a whole batch for the full MNI. ``solve_batch`` therefore keeps a working set of
``chunk`` lanes on the device and runs it in *rounds* of ``round_iters`` iterations; after
each round the host collects finished lanes (their results are final) and refills their
slots with new targets. The lane state is carried across rounds, so a target's answer is
exactly the one :func:`jaxik.solvers.solve` gives (tested). When no targets are left the
remaining lanes are compacted into a smaller working set (sizes are powers of two, so at
most a handful of shapes are ever compiled).

Optional restarts (thesis Test 8, "multiple starting point trials"): a target that ends
unsuccessfully is retried from a random in-limit configuration, up to ``restarts`` times;
``iterations`` then counts the iterations of all trials.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from .api import _final_core, _init_core, _run_core, check_targets, prepare
from .driver import IKResult

__all__ = ["solve_batch"]


def _pow2_at_least(n: int) -> int:
    p = 1
    while p < n:
        p *= 2
    return p


def ladder_size(C: int, n_running: int, floor: int) -> int:
    """Size of a compacted working set: ``C`` divided by 4 as often as the running lanes and
    ``floor`` allow. The sizes are ``C / 4^j`` whatever the data, so new targets of the same
    count reuse the compiled shapes of an earlier call."""
    newC = C
    while newC // 4 >= max(n_running, floor, 1):
        newC //= 4
    return newC


@jax.jit
def _merge(mask, new, old):
    def f(a, b):
        m = mask.reshape(mask.shape + (1,) * (a.ndim - 1))
        return jnp.where(m, a, b)
    return jax.tree_util.tree_map(f, new, old)


@jax.jit
def _mark_done(mask, state):
    return state._replace(done=state.done | mask)


@jax.jit
def _gather(idx, tree):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _random_q(chain: Chain, seed: int, idx: np.ndarray, attempt: np.ndarray) -> np.ndarray:
    """Deterministic per-(target, attempt) random start inside the nominal limits."""
    lo, hi = chain.nominal_limits()
    out = np.empty((len(idx), chain.dof))
    for r, (i, a) in enumerate(zip(idx, attempt)):
        rng = np.random.default_rng([int(seed), int(i), int(a)])
        out[r] = lo + (hi - lo) * rng.random(chain.dof)
    return out


def solve_batch(chain: Chain, T_target, q0=None, config=None, *, chunk_size: int = 4096,
                round_iters: int | None = None, min_chunk: int = 64, restarts: int = 0,
                seed: int = 0,
                progress=False, seeds: str | None = None, **overrides) -> IKResult:
    """Solve many targets (10^4 - 10^6) with a shape-stable compiled core.

    Arguments are those of :func:`jaxik.solvers.solve`, plus: ``chunk_size`` (lanes on the
    device at once, rounded to a power of two), ``round_iters`` (iterations per round before
    finished lanes are harvested and refilled), ``min_chunk`` (smallest working set when the
    tail is compacted), ``restarts`` / ``seed`` (random restarts of unsuccessful targets), and
    ``progress`` (True: a status line on stderr; a callable: called with a dict after each
    round). Returns an :class:`IKResult` of numpy arrays with the targets' leading shape.
    Must be called outside ``jit`` (it schedules work on the host).

    ``seeds``: a multi-start strategy of :func:`jaxik.multistart.multistart_solve`
    (``"serial:K"``, ``"kdtree:K"``, ``"kdtree:K:parallel"``, ``"parallel:K"``,
    ``"race:KEY1|KEY2"``, ``"stepwise:D"``, cascades ``"A,B"``); the result then also reports
    the winning ``trial`` and ``stage`` of each target (a
    :class:`jaxik.multistart.MultiStartResult`). The targets are then solved in chunks of
    ``chunk_size`` targets (each with its K trials), so memory stays bounded; ``round_iters``
    defaults to 10 iterations per round without ``seeds`` and to 5 with them.
    """
    if seeds is not None:
        if int(restarts):
            raise ValueError("restarts and seeds cannot be combined: the seeds strategy "
                             "decides the starting points")
        return _seeded_batch(chain, T_target, q0, config, seeds, chunk_size,
                             5 if round_iters is None else round_iters, seed, progress,
                             overrides)
    if round_iters is None:
        round_iters = 10
    T, q0, cfg, lead = prepare(chain, T_target, q0, config, overrides)
    if isinstance(T, jax.core.Tracer):
        raise ValueError("solve_batch schedules work on the host and cannot run under jit; "
                         "use jaxik.solvers.solve inside jitted code")
    if int(round_iters) < 1:
        raise ValueError(f"round_iters must be >= 1, got {round_iters}")
    if int(restarts) < 0:
        raise ValueError(f"restarts must be >= 0, got {restarts}")
    N = T.shape[0]
    dtype = T.dtype
    n = chain.dof
    T_np = np.asarray(T)
    q0_np = np.asarray(q0)
    out = dict(q=np.zeros((N, n), dtype), success=np.zeros(N, bool), reached=np.zeros(N, bool),
               in_range=np.zeros(N, bool), iterations=np.zeros(N, np.int32),
               pos_err=np.zeros(N, dtype), rot_err=np.zeros(N, dtype),
               residual_norm=np.zeros(N, dtype), status=np.zeros(N, np.int32))
    if N == 0:
        return _shape(out, lead)
    # working sets are powers of two and at least 8 lanes (see jaxik.solvers.api.pad_size)
    C = max(_pow2_at_least(min(max(int(chunk_size), 1), N)), 8)
    min_chunk = min(max(_pow2_at_least(max(int(min_chunk), 1)), 8), C)
    ri = jnp.asarray(int(round_iters), jnp.int32)
    next_i = 0
    slot = np.full(C, -1, np.int64)
    attempt = np.zeros(C, np.int64)
    iters_acc = np.zeros(N, np.int64)
    t_start = time.perf_counter()
    n_finished = 0
    n_success = 0

    def fill(T_slots, q_slots, slot, mask_np, state):
        """(Re)initialise the lanes of ``mask_np`` from ``T_slots`` / ``q_slots``."""
        Tj, qj = jnp.asarray(T_slots, dtype), jnp.asarray(q_slots, dtype)
        fresh = _init_core(chain, cfg, Tj, qj)
        if state is None:
            state = fresh
        else:
            state = _merge(jnp.asarray(mask_np), fresh, state)
        return state, Tj

    # initial fill
    take = min(C, N)
    slot[:take] = np.arange(take)
    next_i = take
    T_slots = np.repeat(T_np[:1], C, axis=0)
    q_slots = np.repeat(q0_np[:1], C, axis=0)
    T_slots[:take] = T_np[:take]
    q_slots[:take] = q0_np[:take]
    state, Tj = fill(T_slots, q_slots, slot, np.ones(C, bool), None)
    state = _mark_done(jnp.asarray(slot < 0), state)

    while True:
        state = _run_core(chain, cfg, Tj, state, ri)
        done = np.asarray(state.done)
        fin = done & (slot >= 0)
        if fin.any():
            res = _final_core(chain, cfg, Tj, state)
            res_np = {k: np.asarray(v) for k, v in res._asdict().items()}
            idx = slot[fin]
            iters_acc[idx] += res_np["iterations"][fin]
            retry = fin & ~res_np["success"] & (attempt < int(restarts))
            final = fin & ~retry
            fidx = slot[final]
            for k in out:
                if k != "iterations":
                    out[k][fidx] = res_np[k][final]
            out["iterations"][fidx] = iters_acc[fidx]
            n_finished += int(final.sum())
            n_success += int(res_np["success"][final].sum())
            # refill: retries keep their slot with a random start, other slots take new targets
            refill = np.zeros(C, bool)
            if retry.any():
                attempt[retry] += 1
                q_slots[retry] = _random_q(chain, seed, slot[retry], attempt[retry])
                refill |= retry
            free = np.flatnonzero(final)
            k_new = min(len(free), N - next_i)
            if k_new:
                s_new = free[:k_new]
                slot[s_new] = np.arange(next_i, next_i + k_new)
                attempt[s_new] = 0
                T_slots[s_new] = T_np[next_i:next_i + k_new]
                q_slots[s_new] = q0_np[next_i:next_i + k_new]
                next_i += k_new
                refill[s_new] = True
            slot[free[k_new:]] = -1
            if refill.any():
                state, Tj = fill(T_slots, q_slots, slot, refill, state)
            state = _mark_done(jnp.asarray(slot < 0), state)
        if progress:
            info = dict(finished=n_finished, total=N, solved=n_success,
                        elapsed=time.perf_counter() - t_start, chunk=C)
            if callable(progress):
                progress(info)
            else:
                rate = n_finished / max(info["elapsed"], 1e-9)
                print(f"\rsolve_batch: {n_finished}/{N} done, {n_success} solved, "
                      f"{rate:,.0f} targets/s, working set {C}   ", end="", file=sys.stderr)
        active = slot >= 0
        if not active.any() and next_i >= N:
            break
        # tail: compact the remaining lanes into a smaller working set
        n_active = int(active.sum())
        if next_i >= N and C > min_chunk and n_active <= C // 4:
            newC = ladder_size(C, n_active, min_chunk)
            keep = np.flatnonzero(active)
            pad = np.full(newC - len(keep), keep[0] if len(keep) else 0)
            gidx = np.concatenate([keep, pad]).astype(np.int32)
            state = _gather(jnp.asarray(gidx), state)
            T_slots, q_slots = T_slots[gidx], q_slots[gidx]
            slot = np.concatenate([slot[keep], np.full(len(pad), -1)])
            attempt = attempt[gidx]
            C = newC
            Tj = jnp.asarray(T_slots, dtype)
            state = _mark_done(jnp.asarray(slot < 0), state)
    if progress and not callable(progress):
        print(file=sys.stderr)
    return _shape(out, lead)


def _seeded_batch(chain, T_target, q0, config, seeds, chunk_size, round_iters, seed, progress,
                  overrides):
    """``solve_batch(seeds=...)``: the multi-start strategy over chunks of the targets."""
    from ..multistart import MultiStartResult, multistart_solve, parse_strategy

    parse_strategy(seeds)
    if isinstance(chunk_size, bool) or int(chunk_size) < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    T = check_targets(T_target)
    lead = T.shape[:-2]
    N = int(np.prod(lead)) if lead else 1
    T = np.asarray(T).reshape((N, 4, 4))
    q = None
    if q0 is not None:
        q = np.asarray(q0)
        if q.ndim == 0 or q.shape[-1] != chain.dof:
            raise ValueError(f"q0 must have shape (dof,) or (..., dof) with dof={chain.dof}, "
                             f"got shape {tuple(q.shape)}")
        try:
            q = np.broadcast_to(q, lead + (chain.dof,)).reshape((N, chain.dof))
        except ValueError:
            raise ValueError(f"q0 of shape {tuple(np.shape(q0))} does not broadcast to the "
                             f"targets' leading shape {lead} + ({chain.dof},)") from None
    step = max(int(chunk_size), 1)
    parts = []
    t0 = time.perf_counter()
    done = solved = 0
    for a in range(0, max(N, 1), step):
        b = min(a + step, N)
        parts.append(multistart_solve(chain, T[a:b], strategy=seeds,
                                      q0=None if q is None else q[a:b], config=config,
                                      seed=seed, round_iters=round_iters, **overrides))
        done, solved = b, solved + int(np.sum(parts[-1].success))
        if progress:
            info = dict(done=done, total=N, solved=solved,
                        elapsed=time.perf_counter() - t0)
            if callable(progress):
                progress(info)
            else:
                print(f"\rsolve_batch: {done}/{N} done, {solved} solved, "
                      f"{done / max(info['elapsed'], 1e-9):,.0f} targets/s   ", end="",
                      file=sys.stderr)
    if progress and not callable(progress):
        print(file=sys.stderr)
    first = parts[0]
    fields = {}
    for k in MultiStartResult._fields:
        if k == "strategy":
            continue
        v = np.concatenate([np.asarray(getattr(p, k)) for p in parts])  # chunks: (n, ...)
        fields[k] = v.reshape(lead + v.shape[1:])
    return MultiStartResult(**fields, strategy=first.strategy)


def _shape(out, lead):
    return IKResult(**{k: v.reshape(lead + v.shape[1:]) for k, v in out.items()})
