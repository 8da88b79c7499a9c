"""Shared helpers of :mod:`jaxik.rotations`: dtype handling, shape checks and a norm
with a finite gradient at the origin (not part of the public API)."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["as_float", "dtype_eps", "check_last", "safe_norm", "transpose"]


def as_float(x):
    """As a jax array of a floating dtype (integers become the default float)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def dtype_eps(x) -> float:
    return float(jnp.finfo(x.dtype).eps)


def check_last(x, shape: tuple, name: str):
    x = as_float(x)
    if x.ndim < len(shape) or tuple(x.shape[x.ndim - len(shape):]) != shape:
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(x.shape)}")
    return x


def safe_norm(v, axis=-1):
    """Euclidean norm with a finite (zero) gradient at the origin."""
    n2 = jnp.sum(v * v, axis=axis)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def transpose(R):
    return jnp.swapaxes(R, -1, -2)
