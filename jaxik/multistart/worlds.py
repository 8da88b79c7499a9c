"""Per-target worlds: :func:`jaxik.solve` and :func:`jaxik.solve_batch` with a
:class:`jaxik.collision.World` whose arrays carry a leading batch shape ``B`` (a different
scene, or the same scene at a different base pose, per query).

The world's batch axes lead the targets' axes: ``T_target`` has shape ``B + rest`` (``rest``
``(4, 4)``, ``(M, 4, 4)`` for ``M`` targets per world, or a whole-body stack), and each of the
``prod(B)`` worlds is solved with its own targets by the one solve of a single world,
``jax.vmap``-ed over the worlds inside one compiled program (:func:`solve_per_world`). So a
target's answer is what ``jaxik.solve`` gives for it with its world alone: it depends on
nothing else in the batch. ``q0`` (``(dof,)`` or ``B + ...``) and ``com`` (``(3,)`` or
``B + ...``) follow the worlds the same way.

Speed: the worlds' solves run in lock step, so a call lasts as long as its slowest world's
solve (the restart pool of one world keeps its own lanes busy, but a world whose target needs
many trials holds the others' finished lanes idle). :func:`jaxik.solve_batch` splits the worlds
into pieces of :data:`WORLD_PIECE`, so one hard target stalls its piece only.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..collision.world import World
from ..solvers.collision_task import task_override
from ..solvers.inputs import check_targets, is_concrete

__all__ = ["batched_world", "solve_per_world", "WORLD_PIECE"]

#: worlds per compiled call in :func:`jaxik.solve_batch` (a piece runs as long as its slowest
#: world's solve)
WORLD_PIECE = 64


def batched_world(world) -> bool:
    """Whether ``world`` is a :class:`jaxik.collision.World` with a batch axis."""
    return isinstance(world, World) and world.batch_shape != ()


def _hashable(v) -> bool:
    try:
        hash(v)
    except TypeError:
        return False
    return not isinstance(v, (jax.Array, np.ndarray))


def _follow(x, B, name, tail_ndim):
    """``x`` with the worlds' batch shape ``B`` leading: broadcast when ``x`` has only its own
    ``tail_ndim`` axes, else checked to start with ``B``."""
    x = jnp.asarray(x)
    if x.ndim == tail_ndim:
        return jnp.broadcast_to(x, B + x.shape)
    if tuple(x.shape[:len(B)]) != B:
        raise ValueError(f"{name}: with a world of batch shape {B} its leading axes must be "
                         f"{B} (one per world) or absent, got shape {tuple(x.shape)}")
    return x


@partial(jax.jit, static_argnames=("solve_fn", "static"))
def _core(chain, T, W, q0, com, model, arrays, *, solve_fn, static):
    config_s, seeds, has_q0, has_com, ipt, over_s = static
    config = arrays["config"] if config_s == "array" else config_s

    def one(t, w, q, c):
        return solve_fn(chain, t, q if has_q0 else None, config, seeds=seeds,
                        bank=arrays["bank"], seed=arrays["seed"], round_iters=arrays["ri"],
                        iters_per_trial=ipt, com=c if has_com else None, collision=model,
                        world=w, margin=arrays["margin"], **dict(over_s), **arrays["over"])
    return jax.vmap(one)(T, W, q0, com)


def solve_per_world(solve_fn, chain, T_target, q0, config, *, seeds, bank, seed,
                    round_iters, iters_per_trial, com, collision, world, margin, overrides,
                    piece=None, progress=None):
    """``solve_fn`` (:func:`jaxik.solve`) of each world's targets with that world (module
    docstring; ``seed`` and ``round_iters`` checked by the caller); ``piece``: worlds per
    compiled call (None: all at once); ``progress``: None,
    or a callable receiving ``dict(done, total, solved)`` (worlds) after each piece.
    Returns the :class:`~jaxik.IKResult` with the targets' leading shape."""
    if collision is None:
        raise ValueError("world: a world needs a robot model; pass collision=model "
                         "(jaxik.collision.from_urdf) as well")
    task_override(chain, collision, None, margin)       # the model and the margin, checked
    B = tuple(world.batch_shape)
    T = check_targets(T_target)
    if tuple(T.shape[:len(B)]) != B or T.ndim < len(B) + 2:
        raise ValueError(f"world: a world of batch shape {B} gives each leading index of the "
                         f"targets its own world; T_target must have shape {B} + (..., 4, 4), "
                         f"got {tuple(T.shape)}")
    n = int(np.prod(B))
    flat = lambda x: x.reshape((n,) + x.shape[len(B):])  # noqa: E731
    Tf = flat(jnp.asarray(T))
    Wf = jax.tree_util.tree_map(lambda a: flat(jnp.asarray(a)), world)
    q = flat(_follow(q0, B, "q0", 1)) if q0 is not None else jnp.zeros((n,))
    c = flat(_follow(com, B, "com", 1)) if com is not None else jnp.zeros((n,))
    config_s = config if (config is None or isinstance(config, str)) else "array"
    over_s = tuple(sorted((k, v) for k, v in overrides.items() if _hashable(v)))
    arrays = dict(config=None if config_s != "array" else config, bank=bank,
                  seed=jnp.asarray(seed, jnp.int32), ri=jnp.asarray(round_iters, jnp.int32),
                  margin=jnp.asarray(margin, Tf.dtype),
                  over={k: v for k, v in overrides.items() if not _hashable(v)})
    static = (config_s, seeds, q0 is not None, com is not None, iters_per_trial, over_s)
    if not is_concrete(T) or piece is None or n <= piece:
        out = _core(chain, Tf, Wf, q, c, collision, arrays, solve_fn=solve_fn, static=static)
    else:
        parts, solved = [], 0
        for a in range(0, n, piece):
            b = min(a + piece, n)
            idx = np.r_[a:b, np.full(piece - (b - a), a)]      # the last piece padded
            take = lambda x: x[idx]  # noqa: E731
            r = _core(chain, take(Tf), jax.tree_util.tree_map(take, Wf), take(q), take(c),
                      collision, arrays, solve_fn=solve_fn, static=static)
            parts.append(jax.tree_util.tree_map(lambda x: x[:b - a], r))
            if progress is not None:    # this piece's count read back once
                solved += int(np.sum(np.asarray(parts[-1].success)))
                progress(dict(done=b, total=n, solved=solved))
        out = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)
    return jax.tree_util.tree_map(lambda x: x.reshape(B + x.shape[1:]), out)
