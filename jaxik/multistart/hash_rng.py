"""The restart pool's random numbers: a 32-bit integer hash of (``seed``, a target pose's bits,
a trial number) and the uniform in-limit configuration it gives, so a trial's start depends on
its target, the seed and the trial number alone, whatever batch the target is in.
:func:`mix_np` is the same mixing in numpy (the seed bank is built on the host with it)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["mix", "mix_np", "target_hash", "random_start"]


def mix(x):
    """One round of a 32-bit integer mixing function (xor-shift-multiply)."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def target_hash(T, seed):
    """A 32-bit hash of one target pose's bits and ``seed``."""
    bits = jax.lax.bitcast_convert_type(T.reshape(-1).astype(jnp.float32), jnp.uint32)
    h = mix(jnp.asarray(seed).astype(jnp.uint32) + jnp.uint32(0x9E3779B9))
    for k in range(bits.shape[0]):
        h = mix(h ^ bits[k])
    return h


def random_start(h, trial, lo, hi):
    """A configuration uniform in ``[lo, hi]`` from hash ``h`` and trial number."""
    n = lo.shape[0]
    j = jnp.arange(n, dtype=jnp.uint32)
    g = mix(h ^ (trial.astype(jnp.uint32) * jnp.uint32(0x85EBCA6B)))
    u = (mix(g ^ (j * jnp.uint32(0xC2B2AE35) + jnp.uint32(1))) >> 8).astype(lo.dtype)
    return lo + (u * (1.0 / 16777216.0)) * (hi - lo)


def mix_np(x):
    """:func:`mix` in numpy (``uint32`` arrays)."""
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))
