"""The restart pool's entry: targets padded to their bucket (:func:`bucket_size`; on the host
when they are concrete, so every batch size of a bucket shares one compiled program), the pool
(:mod:`jaxik.multistart.pool`) run on them, the result cut and reshaped; traced inputs get the
implicit-function derivative (:mod:`jaxik.solvers.implicit`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..compile_options import jit
from ..memo import ObjectMemo, count_trace
from ..solvers import frames
from ..solvers.implicit import implicit_solve
from ..solvers.inputs import bucket_size, is_concrete, sanitize_targets
from ..solvers.result import IKResult
from .pool import lanes_for, pool_solve
from .pool_bank import cached_bank

__all__ = ["pool_call", "differentiable", "shape_result", "bucket_size", "on_device"]



def shape_result(res: IKResult, lead) -> IKResult:
    """Every field of ``res`` (leading axis N) reshaped to ``lead + trailing axes``; fields
    already of that shape are returned as they are (an eager reshape costs a dispatch each,
    about 8 us per field of a single pose's result)."""
    lead = tuple(lead)

    def shaped(x):
        shape = lead + tuple(x.shape[1:])
        return x if tuple(x.shape) == shape else jnp.reshape(x, shape)
    return jax.tree_util.tree_map(shaped, res)


#: device copies of concrete chains, per chain object; and the copies made, by themselves
DEVICE_CHAINS = ObjectMemo(64)
_MADE = ObjectMemo(64)


def on_device(chain: Chain) -> Chain:
    """The chain with its arrays on the device, kept per chain object (its numpy arrays would
    otherwise be copied to the device on every call)."""
    hit = DEVICE_CHAINS.get(chain)
    if hit is not None:     # only concrete chains are ever stored
        return hit
    if not is_concrete(chain):
        return chain
    with jax.ensure_compile_time_eval():  # concrete even inside a caller's trace
        dev = jax.device_put(chain)
    _MADE.put(dev, (), True)
    return DEVICE_CHAINS.put(chain, (), dev)


@jit(static_argnames=("trials", "lanes", "bucket", "lead", "clean"))
def pool_entry(chain, cfg, T, q, bank, seed, n, *, trials: int, lanes: int, bucket: int,
               lead: tuple, clean: bool = False):
    """Pad the targets to ``bucket``, run the pool on the first ``n`` (the rest are padding),
    cut to ``T``'s length and reshape to ``lead``: one program per call. ``clean``: the
    targets are checked but not yet cleaned (:func:`jaxik.solvers.inputs.sanitize_targets`
    runs here, first)."""
    count_trace("multistart.entry")
    if clean:
        T = sanitize_targets(T)[0]
    N = T.shape[0]
    valid = jnp.arange(bucket) < n
    if bucket != N:
        T = jnp.concatenate([T, frames.identity_target(cfg, T.dtype, (bucket - N,))])
        if q is not None:
            q = jnp.concatenate([q, jnp.zeros((bucket - N, q.shape[1]), q.dtype)])
    res = pool_solve(chain, cfg, T, valid, seed, trials, q, bank, lanes=lanes)
    return jax.tree_util.tree_map(lambda x: jnp.reshape(x[:N], lead + x.shape[1:]), res)


@jit(static_argnames=("n", "lead"))
def cut_rows(res, *, n: int, lead: tuple):
    """The first ``n`` rows of a padded result, reshaped to ``lead`` (a tiny program)."""
    return jax.tree_util.tree_map(lambda x: jnp.reshape(x[:n], lead + x.shape[1:]), res)


def _stored(dev) -> bool:
    """Whether ``dev`` is a device chain :func:`on_device` made (and so concrete)."""
    return _MADE.get(dev) is not None


def pad_rows(a, rows: int, fill):
    """A host array padded with copies of ``fill`` to ``rows`` rows."""
    a = np.asarray(a)
    pad = np.broadcast_to(np.asarray(fill, a.dtype), (rows - a.shape[0],) + a.shape[1:])
    return np.concatenate([a, pad])


def pool_call(chain, cfg, T, q, seed, trials: int, lead=None, clean: bool = False) -> IKResult:
    """The restart pool (``trials`` per target) on ``T`` (N, 4, 4), padded to a power of
    two, results shaped ``lead`` (default ``(N,)``). ``clean``: concrete targets checked but
    not yet cleaned, cleaned inside the compiled program. Concrete targets are padded on the host,
    so every batch size of a bucket runs the bucket's one compiled program; traced inputs are
    padded inside the caller's trace and go through :func:`differentiable`."""
    N = T.shape[0]
    B = bucket_size(N)
    bank = cached_bank(chain, seed, T.dtype, cfg.ee) if q is None else None
    chain = on_device(chain)
    seed = seed if isinstance(seed, jax.core.Tracer) else np.int32(seed)
    k = int(trials)
    lead = (N,) if lead is None else tuple(lead)
    # nothing to differentiate: the fast path (a chain from on_device's store is concrete)
    if (_stored(chain) or is_concrete(chain)) and is_concrete(T, q, cfg, seed):
        if B == N:
            return pool_entry(chain, cfg, T, q, bank, seed, np.int32(N), trials=k,
                              lanes=lanes_for(B), bucket=B, lead=lead, clean=clean)
        T = pad_rows(T, B, np.asarray(frames.identity_target(cfg, T.dtype)))
        q = None if q is None else pad_rows(q, B, 0.0)
        res = pool_entry(chain, cfg, T, q, bank, seed, np.int32(N), trials=k,
                         lanes=lanes_for(B), bucket=B, lead=(B,), clean=clean)
        return cut_rows(res, n=N, lead=lead)

    if clean:   # the implicit derivative reads the cleaned targets
        T = sanitize_targets(T)[0]

    def forward(ch, TT, aux):
        c, qq, bk, sd = aux
        return pool_entry(ch, c, TT, qq, bk, sd, np.int32(N), trials=k, lanes=lanes_for(B),
                          bucket=B, lead=(N,))
    return shape_result(differentiable(forward, chain, T, (cfg, q, bank, seed), cfg), lead)


def differentiable(forward, chain, T, aux, cfg) -> IKResult:
    """``forward(chain, T, aux)`` with the implicit-function derivative of ``q`` w.r.t. the
    targets and the chain (:mod:`jaxik.solvers.implicit`); ``aux`` gets none."""
    return implicit_solve(forward, chain, T, aux, metric=cfg.metric, ee=cfg.ee,
                          com=cfg.com)
