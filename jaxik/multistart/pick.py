"""The pieces that decide, shared by both runners: score a trial, pick a target's winning
trial, merge a later stage into the answer so far. Jitted jax functions of result arrays (one
compiled program each for the host runner; inlined into the traced runner's program)."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ..solvers.result import IKResult

__all__ = ["score", "pick", "merge_stage", "select_rows", "stack_trials"]


def score(res: IKResult, pos_tol, rot_tol):
    """Normalised pose error ``pos_err / pos_tol + rot_err / rot_tol`` (inf where not
    finite): how the best of unsuccessful trials is chosen."""
    dt = res.pos_err.dtype
    tiny = jnp.asarray(jnp.finfo(dt).tiny, dt)
    pt = jnp.maximum(jnp.asarray(pos_tol, dt), tiny)
    rt = jnp.maximum(jnp.asarray(rot_tol, dt), tiny)
    s = res.pos_err / pt + res.rot_err / rt
    return jnp.where(jnp.isfinite(s), s, jnp.inf)


def select_rows(pred, a: IKResult, b: IKResult) -> IKResult:
    """Per target (leading axis): ``a`` where ``pred`` else ``b``."""
    return jax.tree_util.tree_map(
        lambda u, v: jnp.where(pred.reshape(pred.shape + (1,) * (u.ndim - pred.ndim)), u, v),
        a, b)


def stack_trials(results) -> IKResult:
    """Per-trial results (each (N, ...)) -> one result with fields (N, K, ...)."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=1), *results)


@jax.jit
def pick(res: IKResult, started, pos_tol, rot_tol) -> IKResult:
    """``res`` with fields (N, K, ...) and ``started`` (N, K) -> each target's winner: its
    lowest-index successful trial, else the started trial of smallest :func:`score`.
    ``iterations`` and ``n_trials`` sum over the started trials; ``trial`` is the winner's
    index where it succeeded, -1 otherwise."""
    N, K = started.shape
    succ = res.success & started
    dt = res.pos_err.dtype
    trial = jnp.arange(K, dtype=dt)
    key = jnp.where(succ, trial, jnp.where(started, K + score(res, pos_tol, rot_tol), jnp.inf))
    win = jnp.argmin(key, axis=1)
    take = jax.tree_util.tree_map(
        lambda a: jnp.take_along_axis(
            a, win.reshape((N, 1) + (1,) * (a.ndim - 2)), axis=1)[:, 0], res)
    ok = jnp.take_along_axis(succ, win[:, None], axis=1)[:, 0]
    i32 = jnp.int32
    return take._replace(
        success=ok,
        iterations=jnp.sum(jnp.where(started, res.iterations, 0), axis=1).astype(i32),
        trial=jnp.where(ok, win, -1).astype(i32),
        n_trials=jnp.sum(started, axis=1).astype(i32),
        stage=jnp.where(ok, 0, -1).astype(i32))


@partial(jax.jit, static_argnames=("index",))
def merge_stage(out: IKResult | None, r: IKResult, active, index: int, pos_tol,
                rot_tol) -> IKResult:
    """Merge stage ``index``'s result ``r`` (run on the targets of ``active``) into ``out``
    (None for the first stage): a target takes ``r`` where that stage solved it or came
    closer (:func:`score`); iterations and trials add up; ``stage`` is the solving stage."""
    i32 = jnp.int32
    solved = r.success & active
    if out is None:
        return r._replace(stage=jnp.where(solved, index, -1).astype(i32),
                          trial=jnp.where(solved, r.trial, -1).astype(i32))
    better = active & (solved | (score(r, pos_tol, rot_tol) < score(out, pos_tol, rot_tol)))
    m = select_rows(better, r, out)
    return m._replace(
        iterations=(out.iterations + jnp.where(active, r.iterations, 0)).astype(i32),
        n_trials=(out.n_trials + jnp.where(active, r.n_trials, 0)).astype(i32),
        stage=jnp.where(solved, index, out.stage).astype(i32),
        trial=jnp.where(solved, r.trial, jnp.where(better, -1, out.trial)).astype(i32))
