"""The collision constraint of a solve: ``distance >= margin`` as extra residual rows.

A :class:`CollisionTask` (the robot's sphere model, the world, the margin) rides in
:attr:`jaxik.solvers.SolverConfig.collision` as array data: a new world, new radii or a new
margin never recompile; the model's structure (links, spheres, pairs) and the world's object
counts are the compiled shape. :mod:`jaxik.solvers.frames` appends :func:`rows` to the pose
residual of every lane, so every runner and strategy solves with the same constraint.

One row per self-collision pair of links and per (link, world object), with ``d`` the row's
signed distance (:func:`jaxik.collision.row_distances_lane`, the closest sphere pair)::

    r = sqrt(weight) * max(0, margin + activation - d)

a hinge: zero (with a zero Jacobian row) wherever the pair is ``activation`` clear of the
margin, so at such a solution the residual, its Jacobian and the pose precision are the pose
task's alone. Closer pairs push apart inside the same damped least-squares step. The
Jacobian row is ``-sqrt(weight) dd/dq`` where active, in closed form through the closest
sphere pair (:func:`jaxik.collision.row_distances_jacobian_lane`). Success is judged on the
distance itself (:func:`clearance` ``>= margin``), not on the rows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

import numpy as np

from ..collision.model import CollisionModel
from ..collision.rows import row_distances_jacobian_lane, row_distances_lane
from ..collision.signed_distance import layout
from ..collision.world import World

__all__ = ["CollisionTask", "ACTIVATION", "WEIGHT", "rows", "clearance", "n_rows", "screening",
           "constraining"]

#: metres past the margin at which a pair's row starts to push (the hinge's activation)
ACTIVATION = 0.01
#: weight of the collision rows against the pose residual's (metres and radians)
WEIGHT = 1.0


@dataclass(frozen=True, eq=False)
class CollisionTask:
    """The constraint of one solve: ``model`` (:class:`jaxik.collision.CollisionModel`),
    ``world`` (:class:`jaxik.collision.World` without a batch axis, or None), ``margin``
    (metres, >= 0), the hinge's ``activation`` (metres) and ``weight``. Two static flags
    (the compiled structure): ``iterate`` (the rows are part of every iteration's residual;
    False: a screening trial, :func:`screening`) and ``retell`` (a result that misses runs
    one pose-only trial from its configuration to tell ``Status.IN_COLLISION`` apart,
    :func:`jaxik.solvers.driver.lane_result`). Compared and hashed by identity (it holds
    arrays)."""

    model: Any
    world: Any
    margin: Any
    activation: Any = ACTIVATION
    weight: Any = WEIGHT
    iterate: bool = True
    retell: bool = True


jax.tree_util.register_dataclass(CollisionTask,
                                 data_fields=["model", "world", "margin", "activation",
                                              "weight"], meta_fields=["iterate", "retell"])


def screening(task: CollisionTask) -> CollisionTask:
    """The task of a screening trial: pose-only iterations (no rows), the clearance judged
    where the trial ends (the restart pool, :mod:`jaxik.multistart.pool`, and every result)."""
    return dataclasses.replace(task, iterate=False, retell=False)


def constraining(task: CollisionTask) -> CollisionTask:
    """The task of a constrained trial whose target a screening stage already ran: the rows
    in every iteration, and no pose-only retelling trial in its result (the screening
    stage's trials already tell a pose reached only in collision)."""
    return dataclasses.replace(task, retell=False)


def n_rows(task: CollisionTask) -> int:
    """Rows the task adds to the residual."""
    m, w = task.model, task.world
    return len(m.pairs) + (0 if w is None else m.n_links * w.n_objects)


def rows(chain, task: CollisionTask, q, jacobian: bool):
    """``(r (R,), J (R, dof) or None, d_min)`` at ``q (dof,)``: the hinge rows (module
    docstring), their Jacobian and the smallest distance (``inf`` with nothing to check)."""
    dt = q.dtype
    t = (jnp.asarray(task.margin) + jnp.asarray(task.activation)).astype(dt)
    sw = jnp.sqrt(jnp.asarray(task.weight).astype(dt))
    if jacobian:
        d, Jd = row_distances_jacobian_lane(chain, task.model, q, task.world)
    else:
        d, Jd = row_distances_lane(chain, task.model, q, task.world), None
    gap = t - d
    active = gap > 0
    r = sw * jnp.where(active, gap, 0.0)
    J = None if Jd is None else jnp.where(active[:, None], -sw * Jd, 0.0)
    dmin = jnp.min(d, initial=jnp.asarray(jnp.inf, dt))
    return r, J, dmin


def clearance(chain, task: CollisionTask, q):
    """The smallest signed distance at ``q (dof,)`` (the value success is judged on)."""
    d = row_distances_lane(chain, task.model, q, task.world)
    return jnp.min(d, initial=jnp.asarray(jnp.inf, q.dtype))


def task_override(chain, collision, world, margin) -> dict:
    """The config override ``{"collision": CollisionTask}`` of an entry point's
    ``collision=``, ``world=``, ``margin=`` arguments (``{}`` without a model), checked: a
    ``ValueError`` names the argument."""
    if collision is None:
        if world is not None:
            raise ValueError("world: a world needs a robot model; pass collision=model "
                             "(jaxik.collision.from_urdf) as well")
        if not (isinstance(margin, (int, float)) and margin == 0):
            raise ValueError("margin: a margin needs a robot model; pass collision=model")
        return {}
    if not isinstance(collision, CollisionModel):
        raise ValueError(f"collision must be a jaxik.collision.CollisionModel (from "
                         f"jaxik.collision.from_urdf or load), got {type(collision).__name__}")
    try:
        layout(chain, collision)
    except ValueError as exc:
        raise ValueError(f"collision: the model was not built for this chain: {exc}") from None
    if world is not None:
        if not isinstance(world, World):
            raise ValueError(f"world must be a jaxik.collision.World or None, got "
                             f"{type(world).__name__}")
        if world.batch_shape != ():
            raise ValueError(f"world: this call takes one world for all its targets or "
                             f"paths (no batch axis), got batch shape {world.batch_shape}; "
                             f"jaxik.solve and jaxik.solve_batch take one world per target")
        if world.n_objects == 0:
            world = None
    if isinstance(margin, jax.core.Tracer):
        m = margin
    else:
        try:
            m = float(margin)
        except (TypeError, ValueError):
            raise ValueError(f"margin must be a number of metres >= 0, got {margin!r}") \
                from None
        if isinstance(margin, bool) or not np.isfinite(m) or m < 0:
            raise ValueError(f"margin must be a finite number of metres >= 0, got {margin!r}")
    return {"collision": CollisionTask(collision, world, m)}
