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

__all__ = ["ROUND_ITERS", "empty_lanes", "run_round"]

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
