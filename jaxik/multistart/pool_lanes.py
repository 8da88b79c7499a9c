"""The lanes of the restart pool (:mod:`jaxik.multistart.pool`): a batch of the driver's lane
states (:class:`jaxik.solvers.driver.LaneState`) and one round of iterations of every lane,
apart from the scheduling that decides which trial a lane runs.

A lane runs one trial with :func:`jaxik.solvers.driver.step_lane`, the iteration every runner
uses: a lane the scheduler gave a new trial starts it at its first iteration of the next round
(the evaluation of the start, as :func:`~jaxik.solvers.driver.init_lane` does), then iterates
until the trial ends (success, ``max_iters``, the config's stall exit, a numerical failure);
a lane that is done stays unchanged. A lane's arithmetic depends on its own arrays only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..solvers import frames
from ..solvers.driver import LaneState, init_lane, step_lane
from ..solvers.result import Status

__all__ = ["ROUND_ITERS", "empty_lanes", "run_round", "judge_ends", "in_collision"]

#: iterations between two refills of the lanes
ROUND_ITERS = 3


def empty_lanes(chain, cfg, P: int, dtype) -> LaneState:
    """``P`` idle lanes (done, all zeros) of the driver's state for ``chain`` and ``cfg``:
    the shapes of :func:`~jaxik.solvers.driver.init_lane`, nothing evaluated."""
    n = chain.dof
    shapes = jax.eval_shape(lambda T, q: init_lane(chain, cfg, T, q),
                            jax.ShapeDtypeStruct(frames.target_shape(cfg), dtype),
                            jax.ShapeDtypeStruct((n,), dtype))
    lanes = jax.tree_util.tree_map(lambda a: jnp.zeros((P,) + a.shape, a.dtype), shapes)
    return lanes._replace(done=jnp.ones((P,), bool))


def run_round(chain, cfg, lanes: LaneState, T, fresh, x_start) -> LaneState:
    """:data:`ROUND_ITERS` iterations of every lane (targets ``T`` (P, 4, 4)); lanes with
    ``fresh`` (P,) start a new trial at ``x_start`` (P, dof; the driver's
    :func:`~jaxik.solvers.driver.start_point` of its start) on the round's first iteration."""
    step = jax.vmap(lambda t, s, f, x: step_lane(chain, cfg, t, s, (f, x)))

    def body(i, L):
        return step(T, L, fresh & (i == 0), x_start)

    return jax.lax.fori_loop(0, ROUND_ITERS, body, lanes)


def judge_ends(chain, cfg, lanes: LaneState, want, capacity: int):
    """A screening pool's check (a collision task with ``iterate=False``,
    :func:`jaxik.solvers.collision_task.screening`): the lanes of ``want`` (P,), trials that
    ended with the pose reached and are not judged yet, get their clearance
    (:func:`jaxik.solvers.frames.clearance`) at most ``capacity`` at a time, lowest lane
    first, so a round pays for the trials that ended rather than for every lane. A judged
    lane below the margin ends failed with ``Status.IN_COLLISION``. Returns the lanes, the
    mask of those judged and their distances (``inf`` elsewhere); the rest of ``want`` waits
    for the next round's check (the trial's outcome is the same whenever it is judged)."""
    P = want.shape[0]
    i32 = jnp.int32
    rank = (jnp.cumsum(want.astype(i32)) - 1).astype(i32)
    judged = want & (rank < capacity)
    slot = jnp.zeros((capacity,), i32).at[jnp.where(judged, rank, capacity)].set(
        jnp.arange(P, dtype=i32), mode="drop")
    d = jax.vmap(lambda q: frames.clearance(chain, cfg, q))(lanes.q[slot])
    dist = jnp.where(judged, d[jnp.clip(rank, 0, capacity - 1)], jnp.inf)
    return in_collision(cfg, lanes, judged, dist), judged, dist


def in_collision(cfg, lanes: LaneState, judged, dist) -> LaneState:
    """The lanes (or one lane) of ``judged`` whose clearance ``dist`` is below the collision
    constraint's margin end failed, with ``Status.IN_COLLISION``."""
    hit = judged & (dist < jnp.asarray(cfg.collision.margin).astype(dist.dtype))
    return lanes._replace(ok=lanes.ok & ~hit,
                          status=jnp.where(hit, Status.IN_COLLISION, lanes.status))
