"""The restart pool under a collision constraint: screening trials, then constrained ones.

:func:`jaxik.multistart.pool.pool_solve` with a collision constraint (``cfg.collision``,
:mod:`jaxik.solvers.collision_task`) runs ``max_trials`` trials per target in two pools over
the same trial starts:

1. ``max_trials - k2`` *screening* trials (:func:`~jaxik.solvers.collision_task.screening`;
   ``k2 = min(`` :data:`CONSTRAINED_TRIALS` ``, max_trials // 2)``, so ``restart:128`` runs
   120 and 8):
   pose-only iterations, as cheap as a plain solve's; a trial that reaches the pose is judged
   on its clearance where it ends (:func:`jaxik.multistart.pool_lanes.judge_ends`) and fails
   with ``Status.IN_COLLISION`` below the margin, so the next trial starts elsewhere. Most
   targets have collision-free solutions among their first starts'.
2. ``k2`` *constrained* trials (the rows in every iteration,
   :func:`~jaxik.solvers.collision_task.constraining`) for the targets no screening trial
   solved: the targets whose solutions near the starts collide. They are gathered into
   chunks of a fixed size (:func:`chunk_size`) and solved chunk after chunk on
   :data:`CONSTRAINED_TRIALS` lanes, so this stage costs what its few targets need, not a
   pass over the batch. Trial 0 of a target whose screening reached the pose only in
   collision starts from that configuration (the constrained iterations push it clear along
   the pose's solutions).

Measured (``benchmarks/bench_collision.py``, 2-core CPU, 10,000 targets): 0.51-0.63 of the
plain solve's rate on the Panda, UR5 and self-collision scenes, where one constrained pool
for every target ran at 0.04-0.09.

A target's answer is a function of the target: its trials, their starts and iterations are
the target's own, and a pool's result does not depend on the other targets it runs with
(:mod:`jaxik.multistart.pool`). Trial numbers go on across the two stages (constrained trial
``t`` is reported as ``max_trials - k2 + t``), and iterations and trials add up.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..solvers import frames
from ..solvers.collision_task import constraining, screening
from ..solvers.result import Status
from .pick import merge_stage, select_rows

__all__ = ["CONSTRAINED_TRIALS", "screens", "screened_pool", "chunk_size", "sparse_clearance"]

#: constrained trials per target after its screening trials (at most half of them)
CONSTRAINED_TRIALS = 8


def screens(cfg) -> bool:
    """Whether ``cfg`` runs screening trials (a collision task with ``iterate=False``)."""
    task = getattr(cfg, "collision", None)
    return task is not None and not task.iterate


def chunk_size(n: int) -> int:
    """Targets per chunk of the constrained stage for a batch of ``n``: a 64th of the batch,
    at least 8 (``n`` itself when smaller)."""
    return max(1, min(int(n), max(8, -(-int(n) // 64))))


def sparse_clearance(chain, cfg, q, need, capacity: int):
    """The collision constraint's smallest distance at the rows of ``q`` (N, dof) that
    ``need`` (N,) marks (``inf`` elsewhere): gathered into ``capacity`` rows when that many
    or fewer are needed, else evaluated on every row (the same values either way)."""
    N = q.shape[0]
    i32 = jnp.int32
    one = jax.vmap(lambda x: frames.clearance(chain, cfg, x))
    rank = (jnp.cumsum(need.astype(i32)) - 1).astype(i32)

    def few():
        slot = jnp.zeros((capacity,), i32).at[jnp.where(need, rank, capacity)].set(
            jnp.arange(N, dtype=i32), mode="drop")
        return one(q[slot])[jnp.clip(rank, 0, capacity - 1)]

    d = jax.lax.cond(jnp.sum(need, dtype=i32) <= capacity, few, lambda: one(q))
    return jnp.where(need, d, jnp.inf)


def screened_pool(run, lanes_for, chain, cfg, T, valid, seed, max_trials, q0, bank, lanes,
                  bank_size, stats):
    """The two stages (module docstring). ``run(chain, cfg, T, valid, seed, K, q0, bank,
    lanes, bank_size, stats, start0)`` is one restart pool; ``lanes_for(n)`` its lane count
    for ``n`` targets."""
    task = cfg.collision
    K = int(max_trials)
    k2 = min(CONSTRAINED_TRIALS, K // 2)
    k1 = K - k2
    out1 = run(chain, cfg.replace(collision=screening(task)), T, valid, seed, k1, q0, bank,
               lanes, bank_size, stats, None)
    r1 = out1[0] if stats else out1
    left = valid & ~r1.success
    N = T.shape[0]
    C = chunk_size(N)
    i32 = jnp.int32
    count = jnp.sum(left, dtype=i32)
    pos = jnp.cumsum(left.astype(i32)) - 1
    order = jnp.zeros((N,), i32).at[jnp.where(left, pos, N)].set(jnp.arange(N, dtype=i32),
                                                                mode="drop")
    cfg2 = cfg.replace(collision=constraining(task))
    collided = r1.status == Status.IN_COLLISION
    # few lanes: a round costs every lane's iteration, and few targets are left
    lanes2 = min(lanes_for(C), CONSTRAINED_TRIALS)

    def chunk(c):
        k = c * C + jnp.arange(C, dtype=i32)
        real = k < count
        g = order[jnp.clip(k, 0, N - 1)]
        out = run(chain, cfg2, T[g], real, seed, k2, None if q0 is None else q0[g], bank,
                  lanes2, bank_size, stats, (collided[g], r1.q[g]))
        return g, real, out

    def body(carry):
        c, r2, st = carry
        g, real, out = chunk(c)
        rc = out[0] if stats else out
        gs = jnp.where(real, g, N)     # padding rows write nowhere
        r2 = jax.tree_util.tree_map(lambda a, b: a.at[gs].set(b, mode="drop"), r2, rc)
        if stats:
            st = {k: st[k] + out[1][k] for k in st}
        return c + 1, r2, st

    shapes = jax.eval_shape(lambda c: chunk(c)[2], jnp.zeros((), i32))
    r_shape = shapes[0] if stats else shapes
    r2 = jax.tree_util.tree_map(lambda a: jnp.zeros((N,) + a.shape[1:], a.dtype), r_shape)
    st0 = {k: jnp.zeros(v.shape, v.dtype) for k, v in shapes[1].items()} if stats else {}
    _, r2, st = jax.lax.while_loop(lambda x: x[0] * C < count, body,
                                   (jnp.zeros((), i32), r2, st0))
    r2 = select_rows(left, r2, r1)
    r2 = r2._replace(trial=jnp.where(left & (r2.trial >= 0), r2.trial + k1, -1).astype(i32))
    tol = (cfg.pos_tol, cfg.rot_tol)
    res = merge_stage(merge_stage(None, r1, valid, 0, *tol), r2, left, 0, *tol)
    if stats:
        return res, {k: out1[1][k] + st[k] for k in st}
    return res
